"""Expert demonstrations: the file format, recording, and rendering into learner observations."""

from patchail.demos.format import FORMAT_VERSION, Demos, DemoFormatError, load_demos, save_demos
from patchail.demos.record import Expert, record_demos
from patchail.demos.render import RendererMismatchWarning, check_renderer, demo_replay

__all__ = ["FORMAT_VERSION", "DemoFormatError", "Demos", "Expert", "RendererMismatchWarning",
           "check_renderer", "demo_replay", "load_demos", "record_demos", "save_demos"]
