"""The estimator's input: the channels, their checks, and the per-channel fault status
(issue 13): a required channel that is missing, not a number, non-finite, out of range or
stuck makes the sample unusable; an optional one (INS lateral velocity, bellows) that drops
out only degrades the estimate."""

from __future__ import annotations

import math
import sys

import numpy as np

REQUIRED = ("t_s", "speed_mps", "acc_x_mps2", "acc_y_mps2", "yaw_rate_radps", "roll_rad",
            "pitch_rad", "steer_rad", "cylinder_output_m", "tank_fill")
LIMITS = {"speed_mps": (-30.0, 30.0), "acc_x_mps2": (-50.0, 50.0), "acc_y_mps2": (-50.0, 50.0),
          "yaw_rate_radps": (-5.0, 5.0), "roll_rad": (-1.4, 1.4), "pitch_rad": (-1.4, 1.4),
          "steer_rad": (-1.0, 1.0), "cylinder_output_m": (-0.5, 3.0), "tank_fill": (0.0, 1.0)}
BELLOWS = tuple(f"bellows_{c}_m" for c in ("fl", "fr", "rl", "rr"))
# the inertial channels a live sensor never repeats bit for bit (noise, vibration)
STUCK_CHANNELS = ("speed_mps", "acc_x_mps2", "acc_y_mps2", "yaw_rate_radps", "roll_rad",
                  "pitch_rad")
STUCK_S = 1.0               # [s] identical for this long while the others move: stuck
STUCK_SPEED_MIN_MPS = 0.5   # [m/s] the speed is only "stuck" at a moving reading


class MeasurementError(ValueError):
    """A rejected measurement (the estimator's state is left untouched)."""


def suspension_angles(bellows, track_m: float, wheelbase_m: float) -> tuple[float, float]:
    """The body's own roll and pitch on its bellows [rad] from the four heights (fl, fr,
    rl, rr) [m]: left higher -> roll > 0; front lower -> pitch > 0 (ISO 8855)."""
    fl, fr, rl, rr = bellows
    return ((fl + rl) - (fr + rr)) / (2.0 * track_m), ((rl + rr) - (fl + fr)) / (2.0 * wheelbase_m)


def checked_preview(curvature_ahead):
    """The curvature preview as a tuple of finite floats (None: no route)."""
    if curvature_ahead is None:
        return None
    try:
        if isinstance(curvature_ahead, np.ndarray):     # (the env's: one conversion)
            if curvature_ahead.ndim != 1:
                raise TypeError
            k = tuple(curvature_ahead.astype(float).tolist())
        else:
            k = tuple(float(v) for v in curvature_ahead)
    except (TypeError, ValueError):
        raise ValueError("curvature_ahead must be a sequence of numbers [1/m]") from None
    if not k or not all(math.isfinite(v) and abs(v) <= 2.0 for v in k):
        raise ValueError("curvature_ahead: every value must be finite and within [-2, 2] 1/m "
                         f"(got {len(k)} values)")
    return k


def _required_problem(meas, k: str) -> tuple[str | None, float]:
    """(what is wrong with required channel k or None, its value)."""
    if k not in meas:
        return f"measurement lacks field {k!r} (required: {list(REQUIRED)})", math.nan
    v = meas[k]
    try:
        v = float(v)
    except (TypeError, ValueError):
        return f"measurement field {k!r} = {v!r} is not a number", math.nan
    if not math.isfinite(v):
        return f"measurement field {k!r} = {v!r} is not finite", v
    lo_hi = LIMITS.get(k)
    if lo_hi and not (lo_hi[0] <= v <= lo_hi[1]):
        return (f"measurement field {k!r} = {v:g} is outside the allowed range "
                f"[{lo_hi[0]:g}, {lo_hi[1]:g}]"), v
    return None, v


def invalid_channels(meas) -> tuple[str, ...]:
    """Every required channel of ``meas`` that makes it unusable."""
    return tuple(k for k in REQUIRED if _required_problem(meas, k)[0] is not None)


# (channel, lowest, highest) of every required channel: the finite float range where no
# limit is set, so that one chained comparison also refuses NaN and +-inf
_BOUNDS = tuple((k, *LIMITS.get(k, (-sys.float_info.max, sys.float_info.max)))
                for k in REQUIRED)


def _required_channels(meas) -> dict[str, float]:
    """The required channels as floats; on any problem the first one's message (the
    slow path, :func:`_required_problem`, only when the fast one fails)."""
    out = {}
    try:
        for k, lo, hi in _BOUNDS:
            v = float(meas[k])
            if not lo <= v <= hi:
                break
            out[k] = v
        else:
            return out
    except (KeyError, TypeError, ValueError):
        pass
    for k in REQUIRED:
        problem, _ = _required_problem(meas, k)
        if problem:
            raise MeasurementError(problem)
    raise AssertionError("unreachable: the fast path refused what the slow one accepts")


def validate(meas, t_prev: float | None) -> tuple[dict[str, float], tuple[str, ...]]:
    """(the checked channels, the optional channels that dropped out) or
    :class:`MeasurementError` naming the first bad required channel. An optional channel
    that is non-finite is a dropout: not used for this sample."""
    out = _required_channels(meas)
    if t_prev is not None and out["t_s"] <= t_prev:
        raise MeasurementError(f"measurement field 't_s' = {out['t_s']:g} is not after the "
                               f"previous update ({t_prev:g})")
    dropped = []
    if "vel_lat_mps" in meas:
        v = float(meas["vel_lat_mps"])
        if not math.isfinite(v):
            dropped.append("vel_lat_mps")
        elif abs(v) > 30.0:
            raise MeasurementError(f"measurement field 'vel_lat_mps' = {v!r} is outside "
                                   "the allowed range [-30, 30]")
        else:
            out["vel_lat_mps"] = v
    present = [b for b in BELLOWS if b in meas]
    if len(present) == 4:
        bell = [float(meas[b]) for b in BELLOWS]
        if all(math.isfinite(b) for b in bell):
            out["bellows"] = bell
        else:
            dropped += [b for b, v in zip(BELLOWS, bell) if not math.isfinite(v)]
    elif present:                         # some bellows missing: a dropout of the rest
        dropped += [b for b in BELLOWS if b not in meas]
    return out, tuple(dropped)


class StuckDetector:
    """A channel of :data:`STUCK_CHANNELS` is stuck when it has read the same value for
    :data:`STUCK_S` while another of them changed (a live stream whose one sensor froze;
    a synthetic constant stream is not flagged)."""

    def __init__(self):
        self._last: dict[str, float] = {}
        self._since: dict[str, float] = {}
        self._moved_at = -math.inf          # the last time any channel changed

    def update(self, z: dict[str, float]) -> tuple[str, ...]:
        t = z["t_s"]
        for k in STUCK_CHANNELS:
            v = z[k]
            if self._last.get(k) != v:
                self._last[k], self._since[k] = v, t
                self._moved_at = t
        # a speed reading of exactly 0 is a standstill (a wheel-speed encoder), not stuck
        return tuple(k for k in STUCK_CHANNELS
                     if t - self._since[k] >= STUCK_S and self._moved_at > self._since[k]
                     and (k != "speed_mps" or abs(z[k]) >= STUCK_SPEED_MIN_MPS))
