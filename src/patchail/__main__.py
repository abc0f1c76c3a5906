"""``python -m patchail``: the command line (the same as the ``patchail`` command)."""

from patchail.cli import main

raise SystemExit(main())
