"""Rendering of the env: a chase camera on PyBullet's TinyRenderer (headless)."""

from __future__ import annotations

import math

import numpy as np

WINDOW_TITLE = "SprayerRollover-v0"


class Renderer:
    """``rgb_array`` frames and a matplotlib window for ``human`` mode."""

    def __init__(self):
        self._fig = None
        self._im = None

    def render(self, sim, mode: str, width: int = 320, height: int = 240):
        frame = self.frame(sim, width, height)
        if mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt            # "human": a window (needs a display)
        if self._fig is None:
            self._fig = plt.figure(WINDOW_TITLE)
            self._im = plt.imshow(frame)
            plt.axis("off")
        else:
            self._im.set_data(frame)
        plt.pause(0.001)
        return None

    @staticmethod
    def frame(sim, width: int = 320, height: int = 240) -> np.ndarray:
        import pybullet as pb
        p = sim.client
        t = sim.truth()
        x, y, z = t.position_m
        yaw = math.degrees(t.yaw_rad)
        view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=(x + 1.5 * math.cos(t.yaw_rad), y + 1.5 * math.sin(t.yaw_rad), z + 1.5),
            distance=22.0, yaw=yaw - 140.0, pitch=-25.0, roll=0.0, upAxisIndex=2)
        proj = p.computeProjectionMatrixFOV(fov=50.0, aspect=width / height, nearVal=0.5,
                                            farVal=200.0)
        img = p.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER)
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
        return np.ascontiguousarray(rgba[:, :, :3])

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt
            plt.close(self._fig)
            self._fig = None
