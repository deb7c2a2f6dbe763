"""Choosing MuJoCo's headless OpenGL backend.

`MUJOCO_GL` is read once, when `mujoco` is first imported, so it must be set
before that: `toolkit.sim` calls `select_gl_backend()` when it is imported.
This module itself imports nothing heavy.
"""

from __future__ import annotations

import ctypes.util
import os

from toolkit.errors import RenderError

_INSTALL_HINT = (
    "install libegl1 libgl1 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa), e.g. by running `bash .ci/setup`"
)


def select_gl_backend(*, strict: bool = False) -> str | None:
    """Set MUJOCO_GL to egl, else osmesa, unless the user chose one; returns the choice.

    With `strict`, a machine with neither library raises RenderError.
    """
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return chosen
    for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            return backend
    if strict:
        raise RenderError(f"no headless OpenGL library found: {_INSTALL_HINT}")
    return None
