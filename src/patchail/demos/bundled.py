"""Demonstrations shipped inside the package (``patchail/assets/demos/<task>.npz``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from patchail.demos.format import DemoFormatError


def bundled_tasks() -> list[str]:
    root = resources.files("patchail") / "assets" / "demos"
    return sorted(p.name[:-4] for p in root.iterdir() if p.name.endswith(".npz"))


def bundled_demos_path(task: str) -> Path:
    """Path of the bundled demo file of ``task``; one-line error if there is none."""
    path = Path(str(resources.files("patchail") / "assets" / "demos" / f"{task}.npz"))
    if not path.is_file():
        raise DemoFormatError(f"no bundled demos for {task!r}; bundled: {', '.join(bundled_tasks()) or 'none'}")
    return path
