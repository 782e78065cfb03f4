"""Video of a simulated run: a fixed camera (the scene's ``build.camera``, 640x480 by default)
renders a frame every 1/fps s of *simulated* time; frames are encoded to mp4 (H.264, imageio +
ffmpeg) into a temporary file that is renamed onto the target only when the run finishes
(:func:`pbd_bt.fileio.atomic_path`), so an interrupted run leaves no half-written video.

Rendering needs Vulkan (software lavapipe works, see :mod:`pbd_bt.execute.sim.vulkan`); the first frame
takes a few seconds (shader compilation), later ones ~0.05-0.1 s.
"""

from __future__ import annotations

import math
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from pbd_bt.fileio import atomic_path


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """A sapien.Pose for a camera at ``eye`` looking at ``target`` (SAPIEN cameras look along +x,
    with +z up)."""
    import sapien

    eye = np.asarray(eye, dtype=float)
    fwd = np.asarray(target, dtype=float) - eye
    fwd /= np.linalg.norm(fwd)
    left = np.cross(up, fwd)
    left /= np.linalg.norm(left)
    upv = np.cross(fwd, left)
    from pbd_bt.execute.sim.geometry import mat_to_quat
    return sapien.Pose(eye, mat_to_quat(np.stack([fwd, left, upv], axis=1)))


class VideoRecorder:
    """Records ``env`` (a :class:`pbd_bt.execute.sim.env.SimEnv` built with ``render=True``) to ``path``."""

    def __init__(self, env, path: str | Path, *, fps: float = 12.0, width: int | None = None,
                 height: int | None = None):
        import imageio.v2 as imageio

        if not env.render:
            raise ValueError("VideoRecorder needs an environment built with render=True")
        cam = env.spec.camera
        self.env = env
        self.fps = float(fps)
        self.width = int(width or cam.width)
        self.height = int(height or cam.height)
        self.camera = env.scene.add_camera("pbd_bt_video", self.width, self.height,
                                           math.radians(cam.fov_deg), 0.01, 10.0)
        self.camera.entity.set_pose(look_at(cam.eye, cam.target))
        self._stack = ExitStack()
        self.path = Path(path)
        self._tmp = self._stack.enter_context(atomic_path(self.path))
        self._writer = imageio.get_writer(str(self._tmp), format="FFMPEG", fps=self.fps, codec="libx264",
                                          quality=7, macro_block_size=8, pixelformat="yuv420p")
        self._next_t = 0.0
        self.frames = 0

    def capture(self) -> None:
        self.env.scene.update_render()
        self.camera.take_picture()
        rgba = self.camera.get_picture("Color")  # (H, W, 4) float in 0..1
        img = (np.clip(rgba[..., :3], 0.0, 1.0) * 255).astype(np.uint8)
        self._writer.append_data(img)
        self.frames += 1
        self._next_t += 1.0 / self.fps

    def on_step(self, env) -> None:
        if env.time + 1e-9 >= self._next_t:
            self.capture()

    def close(self) -> None:
        """Finish the file and rename it into place."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self._stack.close()

    def abort(self) -> None:
        """Drop the video (the temporary file is deleted)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            try:
                self._stack.__exit__(RuntimeError, RuntimeError("aborted"), None)
            except RuntimeError:
                pass
