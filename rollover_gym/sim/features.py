"""Single terrain features at a position (issue 16.5): a bump, a ridge, a ditch, a kerb,
an incline (the slope changes along the field).

Each feature adds a C¹ height z_f(x, y) to the terrain (the tyres use the analytic
normal, so the height must have a continuous gradient); heights and gradients are
evaluated together, vectorised, and summed over the features.

=============  ==========================================================================
kind           shape (d: distance to the feature's line, left of its heading > 0;
               s: distance along it from (x_m, y_m); w = width_m, h = height_m)
=============  ==========================================================================
bump           round: h (1 + cos(2 pi r / w)) / 2 for r < w / 2 (r from the centre)
ridge          a long bump: h (1 + cos(2 pi d / w)) / 2 for |d| < w / 2
ditch          the ridge upside down (h is its depth)
kerb           a raised side: h (1 - cos(pi (d / w + 1/2))) / 2 across |d| < w / 2, h for
               d >= w / 2 (left of the heading), 0 right of it
incline        a change of slope: left of the line the ground rises by ``grade_pct`` more,
               g ramp(d) with ramp = 0 for d <= -w/2, (d + w/2)^2 / (2 w) across the
               line, d beyond (C¹: the grade blends in over w); ``height_m`` unused
=============  ==========================================================================

Ridge, ditch, kerb and incline run ``length_m`` along their heading, centred on (x_m, y_m), and
taper to 0 over w / 2 beyond each end (cosine, C¹). The heightfield samples the sum every
``resolution_m``: a feature must be at least two cells wide (``width_m >= 2 resolution_m``,
checked by :class:`~rollover_gym.sim.terrain.TerrainConfig`).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import numpy as np

from ..checks import dataclass_from_mapping
from ..params import ParameterError, check_range

FEATURE_KINDS = ("bump", "ridge", "ditch", "kerb", "incline")

try:                        # the scalar path in C (rollover_gym/sim/_features.h), optional
    from ._substep import features_at as _features_at_c
except ImportError:         # pragma: no cover - exercised where no compiler was found
    _features_at_c = None


@dataclass(frozen=True)
class TerrainFeature:
    """One feature: ``kind``, position (m), ``heading_deg`` of its line (ridge, ditch,
    kerb, incline), ``height_m`` (ditch: depth, 0..1; incline: unused), ``width_m`` (bump
    diameter / cross-section / the incline's blend, 0.2..50), ``length_m`` along the line
    (1..1000; bump: unused), ``grade_pct`` (incline only: the added grade, -100..100)."""

    kind: str
    x_m: float
    y_m: float
    height_m: float
    width_m: float
    heading_deg: float = 0.0
    length_m: float = 1000.0
    grade_pct: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in FEATURE_KINDS:
            raise ParameterError(f"kind = {self.kind!r} is unknown; allowed: "
                                 f"{list(FEATURE_KINDS)}")
        check_range("x_m", self.x_m, -1000.0, 1000.0)
        check_range("y_m", self.y_m, -1000.0, 1000.0)
        check_range("height_m", self.height_m, 0.0, 1.0)
        check_range("width_m", self.width_m, 0.2, 50.0)
        check_range("heading_deg", self.heading_deg, -360.0, 360.0)
        check_range("length_m", self.length_m, 1.0, 1000.0)
        check_range("grade_pct", self.grade_pct, -100.0, 100.0)
        if (self.kind == "incline") != (self.grade_pct != 0.0):
            raise ParameterError(
                f"grade_pct = {self.grade_pct:g}: an incline needs a grade_pct != 0, and "
                f"only an incline takes one (kind = {self.kind!r})")

    @classmethod
    def from_spec(cls, spec, index: int) -> "TerrainFeature":
        """A feature from a mapping (a scenario's YAML); errors name ``features[i].field``."""
        kind = spec.get("kind") if isinstance(spec, dict) else None
        required = {"kind", "x_m", "y_m", "width_m",
                    "grade_pct" if kind == "incline" else "height_m"}
        return dataclass_from_mapping(cls, spec, f"features[{index}]", required,
                                      defaults={"height_m": 0.0})


def _cosine_bump(u: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """(1 + cos(pi u / half)) / 2 for |u| < half, else 0; and its derivative in u."""
    inside = np.abs(u) < half
    a = np.pi * u / half
    return (np.where(inside, 0.5 * (1.0 + np.cos(a)), 0.0),
            np.where(inside, -0.5 * np.pi / half * np.sin(a), 0.0))


def _kerb_step(u: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """0 for u <= -half, 1 for u >= half, a half cosine between; and its derivative."""
    t = np.clip((u + half) / (2.0 * half), 0.0, 1.0)
    inside = (t > 0.0) & (t < 1.0)
    return (0.5 * (1.0 - np.cos(np.pi * t)),
            np.where(inside, 0.5 * np.pi / (2.0 * half) * np.sin(np.pi * t), 0.0))


def _ramp(u: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """0 for u <= -half, u for u >= half, (u + half)^2 / (4 half) between (C¹); and d/du."""
    t = np.clip(u + half, 0.0, 2.0 * half)
    quad = t * t / (4.0 * half)
    return (np.where(u >= half, u, quad), np.where(u >= half, 1.0, t / (2.0 * half)))


def _along_window(s: np.ndarray, length: float, taper: float) -> tuple[np.ndarray, np.ndarray]:
    """1 within |s| <= length / 2, a cosine taper over ``taper`` beyond; and d/ds."""
    over = np.abs(s) - 0.5 * length
    t = np.clip(over / taper, 0.0, 1.0)
    inside = (t > 0.0) & (t < 1.0)
    return (0.5 * (1.0 + np.cos(np.pi * t)),
            np.where(inside, -0.5 * np.pi / taper * np.sin(np.pi * t) * np.sign(s), 0.0))


def feature_height_and_gradient(features, x, y):
    """(z, dz/dx, dz/dy) of the sum of ``features`` at points (x, y) (arrays, broadcast)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    z = np.zeros(np.broadcast(x, y).shape)
    gx, gy = z.copy(), z.copy()
    for f in features:
        dx, dy = x - f.x_m, y - f.y_m
        half = 0.5 * f.width_m
        if f.kind == "bump":
            r = np.hypot(dx, dy)
            c, dc = _cosine_bump(r, half)
            rs = np.where(r > 1e-12, r, 1.0)
            z = z + f.height_m * c
            gx = gx + f.height_m * dc * dx / rs
            gy = gy + f.height_m * dc * dy / rs
            continue
        th = math.radians(f.heading_deg)
        ct, st = math.cos(th), math.sin(th)
        s, d = ct * dx + st * dy, -st * dx + ct * dy        # along, left of the line
        profile = {"kerb": _kerb_step, "incline": _ramp}.get(f.kind, _cosine_bump)
        prof, dprof = profile(d, half)
        win, dwin = _along_window(s, f.length_m, half)
        h = {"ditch": -f.height_m, "incline": f.grade_pct / 100.0}.get(f.kind, f.height_m)
        z = z + h * prof * win
        dz_dd, dz_ds = h * dprof * win, h * prof * dwin
        gx = gx + dz_ds * ct - dz_dd * st
        gy = gy + dz_ds * st + dz_dd * ct
    return z, gx, gy


def pack_features(features) -> bytes:
    """The features as the C path reads them (``_features.h``): per feature its kind's
    index, x, y, the height factor (height, -depth, grade / 100), half the width, the
    heading's cosine and sine, the length; the same floats the numpy path computes."""
    out = array("d")
    for f in features:
        th = math.radians(f.heading_deg)
        h = {"ditch": -f.height_m, "incline": f.grade_pct / 100.0}.get(f.kind, f.height_m)
        out.extend((float(FEATURE_KINDS.index(f.kind)), f.x_m, f.y_m, h, 0.5 * f.width_m,
                    math.cos(th), math.sin(th), f.length_m))
    return out.tobytes()


def features_at(features, pack: bytes, x: float, y: float) -> tuple[float, float, float]:
    """:func:`feature_height_and_gradient` at one point, (z, dz/dx, dz/dy) as floats: in C
    where the extension is built (bit for bit the numpy values; ~40 -> ~1 us), else numpy.
    ``pack`` is :func:`pack_features` of ``features``."""
    if _features_at_c is not None:
        return _features_at_c(pack, x, y)
    z, gx, gy = feature_height_and_gradient(features, x, y)
    return float(z), float(gx), float(gy)
