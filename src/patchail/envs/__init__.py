"""Pixel environments: the paper's DeepMind Control tasks behind one small interface.

Importing this package needs no environment variables: a headless OpenGL backend
is chosen automatically (see :mod:`patchail.envs.rendering`).
"""

from patchail.envs.dmc import (
    DEFAULT_CAMERA,
    PAPER_TASKS,
    DMCEnv,
    UnknownTaskError,
    known_tasks,
    split_task,
)
from patchail.envs.atari import AtariEnv
from patchail.domains import check_task, make_env
from patchail.envs.rendering import RenderingUnavailableError, ensure_gl_backend

__all__ = [
    "AtariEnv",
    "check_task",
    "DEFAULT_CAMERA",
    "PAPER_TASKS",
    "DMCEnv",
    "RenderingUnavailableError",
    "UnknownTaskError",
    "ensure_gl_backend",
    "known_tasks",
    "make_env",
    "split_task",
]
