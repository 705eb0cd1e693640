"""Offscreen rendering of env 0 with MuJoCo's renderer (EGL, or OSMesa where EGL is missing)."""

from __future__ import annotations

import os

from sparsewalk._gl import select_gl_backend


class Recorder:
    """Renders the state of one env of a backend into RGB frames, with a camera that follows the base."""

    def __init__(self, model, width: int = 640, height: int = 360) -> None:
        select_gl_backend()
        import mujoco

        self.mujoco = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        try:
            self.renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as e:
            raise RuntimeError(
                f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')} ({e}). Install the "
                "EGL/OSMesa libraries with `bash scripts/setup.sh` (Debian: libegl1 libegl-mesa0 "
                "libgl1-mesa-dri libosmesa6), or set MUJOCO_GL=osmesa"
            ) from None
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = 1.6
        self.camera.elevation = -20.0
        self.camera.azimuth = 135.0

    def frame(self, qpos, qvel):
        m = self.mujoco
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        m.mj_forward(self.model, self.data)
        self.camera.lookat[:] = self.data.qpos[:3]
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()
