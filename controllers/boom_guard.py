"""The boom guard (issue 16.4): a reactive rule on the boom command, shared by every
preventer (the MPC's plan bounds, the speed limiter, the learned policy's shield, the
MPC's safe stop), written once here.

While the lower wing tip is less than ``guard_m`` above the ground (the ultrasonic
boom-height sensors now, ``boom_tip_left_m`` / ``boom_tip_right_m``), the boom command
may not go below the boom's height now; below :data:`CLEARANCE_MIN_M` it must rise by the
tip's deficit:

    h_cmd >= h_now + max(0, CLEARANCE_MIN_M - c_0)       when c_0 < guard_m

It acts on a control only (always feasible) and never lowers a command. A folded boom
(no tips out), ``guard_m = 0`` or an observation without the tip sensors: no guard. The
MPC's safe stop lowers the boom only as far as the lower tip's clearance allows
(:func:`stop_boom_height_m`).

Why a guard and not only a prediction: the boom's levelling follows the ground line with
a lag, so in a turn on a slope the lower tip falls by up to ~1.3 m in 1 s
(`acc_field_uturn_downhill_cross30`: 1.28 → 0.02 m in the MPC's U-turn), and a preventer
that lowers the boom to cut |LTR| there strikes it. With the guard at 1.0 m the MPC kept
the boom off that slope at the same max |LTR| (docs/controllers.md, decision 60).
"""

from __future__ import annotations

import math

from rollover_gym.params import ParameterError

CLEARANCE_MIN_M = 0.3     # the lower tip's clearance kept (a strike: <= 0)
BOOM_GUARD_M = 1.0        # below this clearance of the lower tip the boom is not lowered
BOOM_GUARD_MAX_M = 10.0   # the largest threshold accepted (0: the guard off)
TIP_KEYS = ("boom_tip_left_m", "boom_tip_right_m")


def check_guard_m(value, name: str = "boom_guard_m") -> float:
    """``value`` as a guard threshold [m] within [0, BOOM_GUARD_MAX_M]; else a
    :class:`~rollover_gym.params.ParameterError` (a ``ValueError``) naming ``name``."""
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and 0.0 <= value <= BOOM_GUARD_MAX_M)
    if not ok:
        raise ParameterError(f"{name} = {value!r} is outside [0, {BOOM_GUARD_MAX_M:g}] m")
    return float(value)


def lower_tip_clearance_m(obs, index: dict) -> float | None:
    """The lower tip's sensor reading [m], or None when there is none to guard (a folded
    boom, or an observation without the tip sensors)."""
    if not all(k in index for k in TIP_KEYS):
        return None
    if "boom_folded" in index and obs[index["boom_folded"]] > 0.5:
        return None
    return min(float(obs[index[TIP_KEYS[0]]]), float(obs[index[TIP_KEYS[1]]]))


def boom_floor_m(obs, index: dict, h_now_m: float, guard_m: float) -> float | None:
    """The lowest boom command the guard allows [m] (module docstring), or None when the
    guard does not act (the lower tip at or above ``guard_m``, or nothing to guard)."""
    c0 = lower_tip_clearance_m(obs, index)
    if c0 is None or not c0 < guard_m:
        return None
    return float(h_now_m) + max(0.0, CLEARANCE_MIN_M - c0)


def stop_boom_height_m(previous_m: float | None, obs, index: dict, h_now_m: float,
                       h_safe_m: float, h_max_m: float) -> float:
    """The boom height of a safe stop: down to ``h_safe_m`` (a boom below it stays), but at
    its start no lower than keeps the lower tip CLEARANCE_MIN_M above the ground if the
    boom went down rigidly (h_now - (c_0 - CLEARANCE_MIN_M)); then held (not chasing the
    noisy readings), raised by the deficit only if the tip comes below CLEARANCE_MIN_M.
    ``previous_m``: this stop's height so far (None at its start)."""
    c0 = lower_tip_clearance_m(obs, index)
    if previous_m is None:
        h = min(h_now_m, h_safe_m)
        if c0 is not None:
            h = max(h, h_now_m - (c0 - CLEARANCE_MIN_M))
    else:
        h = previous_m
        if c0 is not None and c0 < CLEARANCE_MIN_M:
            h = max(h, h_now_m + (CLEARANCE_MIN_M - c0))
    return min(h, max(h_max_m, min(h_now_m, h_safe_m)))


def guard_boom_command(h_cmd_m: float, obs, index: dict, h_now_m: float, guard_m: float,
                       h_max_m: float) -> float:
    """``h_cmd_m`` raised to the guard's floor where it acts (never above ``h_max_m``)."""
    floor = boom_floor_m(obs, index, h_now_m, guard_m)
    if floor is None:
        return float(h_cmd_m)
    return min(max(float(h_cmd_m), floor), max(float(h_cmd_m), float(h_max_m)))


def guarded_boom_action(boom_action: float, obs, index: dict, ctx, guard_m: float) -> float:
    """A normalised boom action through the boom guard (the height now from the boom
    cylinder's reading; unchanged where the guard does not act)."""
    if guard_m <= 0.0 or "cylinder_output_m" not in index:
        return float(boom_action)
    m, acts = ctx.machine, ctx.actions
    h_now = m.boom_height_from_cylinder_m(float(obs[index["cylinder_output_m"]]))
    h_cmd = acts.boom_height_m(float(boom_action))
    h = guard_boom_command(h_cmd, obs, index, h_now, guard_m, m.boom_height_max_m)
    return float(boom_action) if h == h_cmd else float(acts.norm_boom(h))
