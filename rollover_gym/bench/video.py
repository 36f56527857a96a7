"""Episode videos for ``rollover-gym bench --video``: frames of the env's chase camera with
the overlay (:mod:`rollover_gym.envs.render`), encoded by imageio-ffmpeg (H.264 MP4).

One video per accident scenario and controller (the first seed), in ``<out>/videos/``, named
like the episode's trace. Rendering does not touch the physics: the episode is bit-identical
with and without video (tested).
"""

from __future__ import annotations

import importlib
import tempfile
from pathlib import Path

import numpy as np

VIDEO_SIZE = (480, 320)        # width, height [px]: the boom readable, ~0.2-0.5 MB a video
VIDEO_FPS = 10                 # every 2nd control step at 20 Hz (real time)
VIDEO_SUITES = ("accident",)   # the suites whose episodes are filmed


class VideoError(RuntimeError):
    """Videos were asked for but cannot be written (the encoder is missing)."""


def check_encoder() -> None:
    """Raise :class:`VideoError` (naming the extra to install) without an H.264 encoder."""
    try:
        importlib.import_module("imageio.v2")
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as e:
        raise VideoError(f"--video needs imageio and imageio-ffmpeg (pip install "
                         f"'rollover-gym[video]'): {e}") from None


class FrameRecorder:
    """An ``observe(env, info)`` hook of :func:`controllers.run_episode`: keeps every
    ``every``-th frame (the first and the last always)."""

    def __init__(self, every: int = 2):
        self.every = max(1, int(every))
        self.frames: list[np.ndarray] = []
        self._n = 0
        self._env = None

    def __call__(self, env, info) -> None:
        self._env = env
        if self._n % self.every == 0:
            self.frames.append(env.render())
            self._env = None          # the last call's state is in the video already
        self._n += 1

    def finish(self) -> list[np.ndarray]:
        """The frames, with the episode's final state (rendered now if it was skipped)."""
        if self._env is not None:
            self.frames.append(self._env.render())
            self._env = None
        return self.frames


def write_video(path: Path, frames: list[np.ndarray], fps: int = VIDEO_FPS) -> Path:
    """Encode the frames as an H.264 MP4 (ffmpeg writes a scratch file), then put it in
    place with the project's atomic writer (the umask's mode, no partial file)."""
    import imageio.v2 as imageio

    from estimator.atomic import atomic_writer
    if not frames:
        raise VideoError(f"no frames to write to {path}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rollover_gym_video_") as scratch:
        tmp = Path(scratch) / path.name
        # yuv420p: what browsers and the README's players decode; macro_block_size 16 pads
        with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                quality=6, pixelformat="yuv420p", macro_block_size=16,
                                ffmpeg_log_level="error") as w:
            for f in frames:
                w.append_data(np.asarray(f, dtype=np.uint8))
        with atomic_writer(path, "wb") as out:
            out.write(tmp.read_bytes())
    return path


def read_first_frame(path: Path) -> np.ndarray:
    """The first decoded frame of a video (what the tests check videos with)."""
    import imageio.v2 as imageio
    with imageio.get_reader(str(path), format="FFMPEG") as r:
        return np.asarray(r.get_data(0))


def list_videos(out: Path) -> list[Path]:
    d = Path(out) / "videos"
    return sorted(d.glob("*.mp4")) if d.is_dir() else []
