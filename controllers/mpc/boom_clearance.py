"""Boom-ground clearance in the MPC (issue 16.4): a soft constraint from the tip heights
and the terrain preview, with ``MPCController(boom_clearance=True)``.

The boom's levelling follows the ground line under the machine with a lag, so when the
ground's roll under the machine changes (a turn on a slope: the bank swings by up to
2 x the slope over a U-turn, ``models.bank_after_yaw``), one tip comes down. A first-order
lag of the boom's roll behind the ground's, D' = -D / tau - d(alpha_r)/dt, gives the tip's
drop half_span x D. The constraint at each predicted point (both signs of D, soft by the
LTR slack in metres):

    c_0 + (h_k - h_0) - half_span (+-D_k - |D_0|) >= CLEARANCE_MIN_M

with c_0 the lower tip's measured clearance now (the ultrasonic sensors) and D_0 the lag
now (:class:`BoomLagObserver`, on the INS roll). Measured on the MPC's U-turn across 30 %
(`acc_field_uturn_downhill_cross30`, path keeping on, 17-19.5 s): the ground's roll fell
at ~0.14 rad/s and the lower tip from 1.28 m to 0.02 m while the boom was held at
~1.2 m; a lag of tau = 0.5 s predicts a steady D of 0.077 rad, a drop of 1.4 m (the
actual 1.26 m): conservative by ~0.1-0.4 m over those 2.5 s. A folded boom has no row.
"""

from __future__ import annotations

import numpy as np

# the clearance kept and the boom guard's threshold (on by default,
# ``MPCController(boom_guard_m=...)``): the rule shared by every preventer
# (controllers/boom_guard.py)
from ..boom_guard import CLEARANCE_MIN_M, boom_floor_m

BOOM_LAG_TAU_S = 0.5      # the boom's roll behind the ground's (fitted, module docstring)
INACTIVE_CLEARANCE_M = 100.0   # c_0 of a folded boom: the rows never bind


class BoomLagObserver:
    """D, the boom's roll lag behind the ground's [rad], from the INS roll at the
    control rate (the same recursion as the MPC's prediction)."""

    def __init__(self, dt_s: float):
        self.dt_s = float(dt_s)
        self.reset()

    def reset(self) -> None:
        self.lag_rad, self._roll_prev = 0.0, None

    def update(self, roll_rad: float) -> float:
        roll = float(roll_rad)
        if self._roll_prev is not None:
            self.lag_rad += -self.dt_s * self.lag_rad / BOOM_LAG_TAU_S - (roll - self._roll_prev)
        self._roll_prev = roll
        return self.lag_rad


def lag_step(bk, lag, bank_now, bank_next, dt: float):
    """D after one prediction step of dt, the ground's bank going from ``bank_now`` to
    ``bank_next`` (explicit Euler, as the observer)."""
    return lag - dt * lag / BOOM_LAG_TAU_S - (bank_next - bank_now)


def clearance_rows(h, h0, lag, q, half_span_m: float, slack) -> list:
    """The two ``<= 0`` rows at a predicted point (module docstring); ``q["boom"]`` =
    (c_0, D_0, |D_0|)."""
    base = q["boom"][0] + (h - h0) + half_span_m * q["boom"][2] - CLEARANCE_MIN_M
    return [-(base - half_span_m * lag) - slack, -(base + half_span_m * lag) - slack]


def clearance_parameters(obs, index: dict, observer: BoomLagObserver, enabled: bool) -> list:
    """(c_0, D_0, |D_0|) of the clearance rows at this control step: the lower tip's
    sensor reading and the boom's roll lag (``observer`` updated on the INS roll); a
    folded boom's rows (or all, when not ``enabled``) never bind."""
    lag = observer.update(obs[index["roll_rad"]])
    if obs[index["boom_folded"]] > 0.5 or not enabled:
        return [INACTIVE_CLEARANCE_M, 0.0, 0.0]
    c0 = min(float(obs[index["boom_tip_left_m"]]), float(obs[index["boom_tip_right_m"]]))
    return [c0, lag, abs(lag)]


def guard_bounds(lbz: np.ndarray, ubz: np.ndarray, hc_index, obs, index: dict, h_now: float,
                 guard_m: float) -> np.ndarray:
    """The plan's lower bounds with the boom guard (:func:`~controllers.boom_guard.boom_floor_m`:
    while the lower tip is less than ``guard_m`` above the ground, the boom command stays
    at or above the height now, raised by the tip's deficit below CLEARANCE_MIN_M);
    otherwise the bounds unchanged. A hard bound on a control, so always feasible; the
    clearance rows (``boom_clearance=True``) anticipate."""
    floor = boom_floor_m(obs, index, h_now, guard_m)
    if floor is None:
        return lbz
    out = lbz.copy()
    out[hc_index] = np.minimum(np.maximum(out[hc_index], floor), ubz[hc_index])
    return out
