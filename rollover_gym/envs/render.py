"""Rendering of the env, headless on PyBullet's TinyRenderer.

Three cameras (``render_camera``):

| camera  | where it looks from                                          | shows best            |
|---------|--------------------------------------------------------------|-----------------------|
| chase   | behind and above the machine, along its heading, distance    | the boom, the path    |
|         | chosen so the boom's span fills ~75 % of the frame width     | ahead, the cross-slope|
| top     | straight above, heading up the frame                         | path tracking         |
| side    | behind-left, low, 20 m away                                  | roll and wheel lift   |

The picture is taken in a separate PyBullet client (:mod:`.render_world`: the machine's URDF
posed like the simulated one over a coarse two-tone ground), so rendering never touches the
physics. The path is drawn on the ground (projected through the camera's matrices, hidden where the
depth buffer says the machine or the terrain is in front of it); the overlay
(:mod:`.overlay`: LTR gauges true vs estimated, wheel loads, speed, events) is optional.
"""

from __future__ import annotations

import math

import numpy as np

from .overlay import FrameOverlay, draw_overlay
from .render_world import RenderWorld

WINDOW_TITLE = "SprayerRollover-v0"
CAMERAS = ("chase", "top", "side")
FOV_DEG = 50.0                  # vertical field of view of every camera
NEAR_M, FAR_M = 0.5, 400.0
BOOM_FILL = 0.75                # chase/top: fraction of the frame width the boom's span takes
FOLDED_SPAN_M = 20.0            # what "the span" is with the boom folded: the machine and around
PATH_RGB = (250, 230, 40)       # the path: yellow, like a tramline marker
PATH_DEPTH_MARGIN_M = 0.6       # a heightfield facet may lie this far above its samples


class Renderer:
    """``rgb_array`` frames and a matplotlib window for ``human`` mode."""

    def __init__(self, camera: str = "chase", overlay: bool = True):
        if camera not in CAMERAS:
            raise ValueError(f"render_camera = {camera!r}; allowed: {list(CAMERAS)}")
        self.camera = camera
        self.overlay = bool(overlay)
        self._fig = None
        self._im = None
        self._world = RenderWorld()
        self._path_key = self._path_xyz = None

    def render(self, sim, mode: str, width: int = 320, height: int = 240, path_xy=None,
               overlay: FrameOverlay | None = None):
        frame = self.frame(sim, width, height, path_xy, overlay)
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

    def frame(self, sim, width: int = 320, height: int = 240, path_xy=None,
              overlay: FrameOverlay | None = None) -> np.ndarray:
        """One RGB frame (height, width, 3) uint8 of the machine, the path and the overlay."""
        import pybullet as pb
        client = self._world.sync(sim)
        view, proj = camera_matrices(sim, self.camera, width / height)
        img = client.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                    flags=pb.ER_NO_SEGMENTATION_MASK)
        rgb = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))[:, :, :3].copy()
        if path_xy is not None and len(path_xy) > 1:
            depth = np.reshape(np.asarray(img[3], dtype=np.float32), (height, width))
            draw_path(rgb, depth, self._path_points(sim, path_xy), view, proj)
        if self.overlay and overlay is not None:
            rgb = draw_overlay(rgb, overlay)
        return np.ascontiguousarray(rgb)

    def _path_points(self, sim, path_xy) -> np.ndarray:
        # the objects themselves are kept (not their ids, which a new episode may reuse)
        if self._path_key is None or self._path_key[0] is not path_xy \
                or self._path_key[1] is not sim.terrain:
            self._path_key, self._path_xyz = (path_xy, sim.terrain), path_points(sim.terrain,
                                                                               path_xy)
        return self._path_xyz

    def close(self) -> None:
        self._world.close()
        if self._fig is not None:
            import matplotlib.pyplot as plt
            plt.close(self._fig)
            self._fig = None


def boom_span_m(sim) -> float:
    """The width the camera has to fit: the boom's working width unfolded, else the machine."""
    return FOLDED_SPAN_M if sim.config.boom_folded else float(sim.mp.boom_width_m)


def camera_matrices(sim, camera: str, aspect: float) -> tuple[list, list]:
    """PyBullet view and projection matrices (column-major, 16 floats each)."""
    p = sim.client
    t = sim.truth()
    x, y, z = (float(v) for v in t.position_m)
    heading_deg = math.degrees(t.yaw_rad)
    # half the horizontal field of view; the distance at which the span fills BOOM_FILL
    tan_half_h = aspect * math.tan(math.radians(FOV_DEG / 2))
    fit_m = 0.5 * boom_span_m(sim) / BOOM_FILL / tan_half_h
    c, s = math.cos(t.yaw_rad), math.sin(t.yaw_rad)
    if camera == "chase":
        # PyBullet's camera yaw: 0 looks along +y, so heading h is seen from behind at h - 90
        target = (x + 4.0 * c, y + 4.0 * s, z + 1.0)
        view = p.computeViewMatrixFromYawPitchRoll(target, fit_m, heading_deg - 90.0, -28.0,
                                                   0.0, 2)
    elif camera == "top":
        target = (x + 1.5 * c, y + 1.5 * s, z)
        view = p.computeViewMatrixFromYawPitchRoll(target, fit_m, heading_deg - 90.0, -89.0,
                                                   0.0, 2)
    else:  # side
        target = (x + 1.5 * c, y + 1.5 * s, z + 1.5)
        view = p.computeViewMatrixFromYawPitchRoll(target, 20.0, heading_deg - 140.0, -18.0,
                                                   0.0, 2)
    proj = p.computeProjectionMatrixFOV(fov=FOV_DEG, aspect=aspect, nearVal=NEAR_M, farVal=FAR_M)
    return view, proj


def project(points_xyz: np.ndarray, view, proj, width: int, height: int):
    """World points (N, 3) -> pixel columns, rows, depth-buffer values and an in-front mask.

    OpenGL convention (what PyBullet's matrices follow): clip = P V [x y z 1]^T,
    ndc = clip[:3] / clip[3], the depth buffer holds (ndc_z + 1) / 2.
    """
    V = np.asarray(view, dtype=float).reshape(4, 4).T          # column-major -> row-major
    P = np.asarray(proj, dtype=float).reshape(4, 4).T
    hom = np.c_[points_xyz, np.ones(len(points_xyz))]
    clip = hom @ (P @ V).T
    w = clip[:, 3]
    front = w > NEAR_M
    w = np.where(front, w, 1.0)
    ndc = clip[:, :3] / w[:, None]
    u = (ndc[:, 0] + 1.0) * 0.5 * width
    v = (1.0 - ndc[:, 1]) * 0.5 * height
    return u, v, (ndc[:, 2] + 1.0) * 0.5, front


def eye_distance_m(depth_buffer):
    """Depth-buffer value -> distance along the view axis (inverse of the perspective map)."""
    d = np.asarray(depth_buffer, dtype=float)
    return FAR_M * NEAR_M / (FAR_M - (FAR_M - NEAR_M) * d)


def path_points(terrain, path_xy: np.ndarray) -> np.ndarray:
    """The path (a route polyline, sampled every 0.25 m) as 3-D points 5 cm above the
    terrain: computed once per route (the renderer keeps them), not per frame."""
    xy = np.asarray(path_xy, dtype=float)
    z = np.asarray(terrain.height_fast_m(xy[:, 0], xy[:, 1]), dtype=float) + 0.05
    return np.c_[xy, z]


def draw_path(rgb: np.ndarray, depth: np.ndarray, points: np.ndarray, view, proj) -> None:
    """Paint the path (a 2-px polyline at 480 px width) where it is not hidden by what the
    camera sees first."""
    h, w = depth.shape
    u, v, d, front = project(points, view, proj, w, h)
    inside = front & (u >= -w) & (u < 2 * w) & (v >= -h) & (v < 2 * h)
    ui = np.clip(u, 0, w - 1).astype(int)
    vi = np.clip(v, 0, h - 1).astype(int)
    on_screen = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    # visible when no closer surface: the eye distance of the depth buffer's value at that
    # pixel is not shorter, within a margin for the line lying on the terrain's facets
    visible = inside & (~on_screen | (eye_distance_m(d) <= eye_distance_m(depth[vi, ui])
                                      + PATH_DEPTH_MARGIN_M))
    from PIL import Image, ImageDraw
    img = Image.fromarray(rgb)
    draw = ImageDraw.Draw(img)
    lw = max(2, w // 240)
    # polylines through the runs of consecutive visible samples
    edges = np.flatnonzero(np.diff(np.r_[0, visible.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= 2:
            draw.line(list(zip(u[a:b].tolist(), v[a:b].tolist())), fill=PATH_RGB, width=lw)
    rgb[...] = np.asarray(img)
