"""Headless OpenGL backend selection for MuJoCo.

MuJoCo picks its OpenGL backend from the ``MUJOCO_GL`` environment variable when
``mujoco`` is first imported. Users should not have to know that, so
:func:`ensure_gl_backend` chooses one before the import: EGL (Mesa's software
device works without a GPU), then OSMesa. A user-set ``MUJOCO_GL`` is respected.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

from patchail.errors import PatchailError


#: Debian packages that provide the backends, named in the error message.
DEBIAN_GL_PACKAGES = "libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libosmesa6"

_LIBRARIES = {
    "egl": ("EGL", "libEGL.so.1"),
    "osmesa": ("OSMesa", "libOSMesa.so.8"),
}


class RenderingUnavailableError(PatchailError, RuntimeError):
    """No headless OpenGL backend could be loaded."""


def _can_load(backend: str) -> bool:
    name, soname = _LIBRARIES[backend]
    for candidate in (soname, ctypes.util.find_library(name)):
        if not candidate:
            continue
        try:
            ctypes.CDLL(candidate)
            return True
        except OSError:
            continue
    return False


def ensure_gl_backend() -> str:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) to a loadable backend; return it.

    Raises:
        RenderingUnavailableError: naming the Debian packages to install.
    """
    chosen = os.environ.get("MUJOCO_GL")
    if not chosen and "mujoco" in sys.modules:
        raise RenderingUnavailableError(
            "mujoco was imported before patchail.envs with MUJOCO_GL unset, so it picked a windowed "
            "OpenGL backend; import patchail.envs first, or set MUJOCO_GL=egl (or osmesa)")
    if not chosen:
        for backend in ("egl", "osmesa"):
            if _can_load(backend):
                chosen = backend
                break
        else:
            raise RenderingUnavailableError(
                "no headless OpenGL backend found (tried EGL and OSMesa); install them with "
                f"`apt-get install {DEBIAN_GL_PACKAGES}`"
            )
        os.environ["MUJOCO_GL"] = chosen
    if chosen in _LIBRARIES:
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen
