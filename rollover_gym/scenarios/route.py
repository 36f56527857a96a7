"""Routes: paths made of straight and arc segments, resampled, with curvature and a
nearest-point search (the geometry of a scenario; the driver follows it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import ParameterError, check_range


@dataclass(frozen=True)
class Segment:
    """``straight`` (length_m) or ``arc`` (radius_m, angle_deg > 0 left, < 0 right)."""

    kind: str
    length_m: float = 0.0
    radius_m: float = 0.0
    angle_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.kind == "straight":
            check_range("segment.length_m", self.length_m, 0.0, 5000.0, lo_open=True)
        elif self.kind == "arc":
            check_range("segment.radius_m", self.radius_m, 2.0, 5000.0)
            check_range("segment.angle_deg", self.angle_deg, -720.0, 720.0)
            if self.angle_deg == 0:
                raise ParameterError("segment.angle_deg must be non-zero for an arc")
        else:
            raise ParameterError(f"segment.kind = {self.kind!r} is unknown; allowed: "
                                 "['straight', 'arc']")


class Path:
    """A polyline sampled every ``ds`` metres from segments, starting at the origin pose."""

    def __init__(self, segments: list[Segment], x0: float = 0.0, y0: float = 0.0,
                 heading0: float = 0.0, ds: float = 0.25,
                 curvature_base_m: float = 1.0):
        pts = [(x0, y0)]
        x, y, h = x0, y0, heading0
        for seg in segments:
            if seg.kind == "straight":
                n = max(1, int(math.ceil(seg.length_m / ds)))
                step = seg.length_m / n
                for _ in range(n):
                    x += step * math.cos(h)
                    y += step * math.sin(h)
                    pts.append((x, y))
            else:
                sweep = math.radians(seg.angle_deg)
                length = abs(sweep) * seg.radius_m
                n = max(1, int(math.ceil(length / ds)))
                dh = sweep / n
                step = length / n
                for _ in range(n):
                    # chord of the arc step: heading at the mid-angle
                    x += step * math.cos(h + 0.5 * dh)
                    y += step * math.sin(h + 0.5 * dh)
                    h += dh
                    pts.append((x, y))
        self.xy = np.array(pts)
        seglen = np.hypot(*np.diff(self.xy, axis=0).T)
        self.s = np.r_[0.0, np.cumsum(seglen)]
        self.length_m = float(self.s[-1])
        self.curvature = self._menger_curvature(curvature_base_m)

    def _menger_curvature(self, ds: float) -> np.ndarray:
        """Signed curvature [1/m] (+ = left) at every sample, from the Menger curvature of
        the points at s - ds, s, s + ds: 2 (a x b) / (|a| |b| |a + b|)."""
        s = self.s
        p0 = np.stack([np.interp(np.clip(s - ds, 0, self.length_m), s, self.xy[:, i])
                       for i in (0, 1)], axis=1)
        p2 = np.stack([np.interp(np.clip(s + ds, 0, self.length_m), s, self.xy[:, i])
                       for i in (0, 1)], axis=1)
        a, b = self.xy - p0, p2 - self.xy
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        den = np.hypot(*a.T) * np.hypot(*b.T) * np.hypot(*(a + b).T)
        out = np.zeros_like(s)
        ok = den > 1e-9
        out[ok] = 2.0 * cross[ok] / den[ok]
        return out

    def curvature_at(self, s_m):
        """Path curvature [1/m] at arc length(s) ``s_m`` (scalar or array), interpolated."""
        return np.interp(s_m, self.s, self.curvature)

    def nearest(self, x: float, y: float, hint: int = 0, window: int = 400,
                ahead_m: float | None = None) -> int:
        """Index of the path sample nearest to (x, y) among those from ``hint`` - 10 up to
        ``window`` samples (or ``ahead_m`` metres of arc length) ahead: progress follows the
        path in order, it cannot jump to a later part that passes close by."""
        lo = max(0, hint - 10)
        if ahead_m is not None:
            hi = int(np.searchsorted(self.s, self.s[hint] + ahead_m, side="right")) + 1
        else:
            hi = hint + window
        hi = min(len(self.xy), max(hi, lo + 1))
        d = np.hypot(self.xy[lo:hi, 0] - x, self.xy[lo:hi, 1] - y)
        return lo + int(np.argmin(d))

    def distances(self, xs, ys) -> np.ndarray:
        """Distance [m] of each trajectory point (xs[i], ys[i]) to the path polyline (its
        nearest sample): the bench's path error and the oracle's tramline check."""
        xy = self.xy
        return np.array([float(np.min(np.hypot(xy[:, 0] - x, xy[:, 1] - y)))
                         for x, y in zip(xs, ys)])

    def point_at(self, s: float) -> np.ndarray:
        """The path point at arc length ``s`` [m]; beyond the end, on the straight line that
        continues the last sample's direction (a look-ahead point clamped to the end point
        closes in on the machine, and pure pursuit then steers ever harder at a lateral
        offset: 0.28 rad over the last 2 m of a 35 % traverse, from 0.3 m off the line)."""
        if s > self.length_m and len(self.xy) > 1:
            d = self.xy[-1] - self.xy[-2]
            return self.xy[-1] + (s - self.length_m) * d / max(float(np.hypot(*d)), 1e-12)
        s = max(s, 0.0)
        return np.array([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])])
