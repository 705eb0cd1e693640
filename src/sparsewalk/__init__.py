"""sparsewalk: learning to walk over risky sparse footholds (MuJoCo)."""

from sparsewalk._gl import select_gl_backend

# MuJoCo reads MUJOCO_GL once, at import: choose the offscreen backend (videos, the depth oracle) first.
select_gl_backend()

__version__ = "0.1.0"
