"""Offscreen OpenGL selection; it must run before the first ``import mujoco``."""

from __future__ import annotations

import os


def select_gl_backend() -> str:
    """Pick MUJOCO_GL before mujoco creates a context: keep the user's choice, else EGL, else OSMesa."""
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"]
    import ctypes.util

    choice = "egl" if ctypes.util.find_library("EGL") else "osmesa"
    os.environ["MUJOCO_GL"] = choice
    os.environ.setdefault("PYOPENGL_PLATFORM", choice)
    return choice
