"""Rotations and sample geometry shared by the simulator's rooms (pure numpy/math)."""

from __future__ import annotations

import math

import numpy as np


def rotmat(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) for R = Rz(yaw) Ry(pitch) Rx(roll) (ISO 8855 Tait-Bryan)."""
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def quat_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) quaternion of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x = 0.25 * s, (R[2, 1] - R[1, 2]) / s
        y, z = (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x = (R[2, 1] - R[1, 2]) / s, 0.25 * s
        y, z = (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s
        y, z = 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s
        y, z = (R[1, 2] + R[2, 1]) / s, 0.25 * s
    return (x, y, z, w)


def box_samples(size, centre, step_m: float = 1.0) -> np.ndarray:
    """Corners of a box and points every <= step_m along its edges (link frame)."""
    size, centre = np.asarray(size, float), np.asarray(centre, float)
    pts = []
    for ax in range(3):
        n = max(2, int(math.ceil(size[ax] / step_m)) + 1)
        t = np.linspace(-0.5, 0.5, n)
        o1, o2 = [a for a in range(3) if a != ax]
        for s1 in (-0.5, 0.5):
            for s2 in (-0.5, 0.5):
                e = np.zeros((n, 3))
                e[:, ax] = t * size[ax]
                e[:, o1] = s1 * size[o1]
                e[:, o2] = s2 * size[o2]
                pts.append(e)
    return np.unique(np.vstack(pts), axis=0) + centre
