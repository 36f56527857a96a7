"""The MPC's speed profile, ``MPCController(speed_profile=decel_mps2)`` (issue 16.4:
"slow down early rather than swerve"; 0: off; the default :data:`SPEED_PROFILE` since
decision 64).

The plan sees 3 s ahead (20 m at 25 km/h); braking from 25 km/h to a bend's speed takes
longer than that at a comfortable rate, so a plan that keeps the driver's steering
(``steering="speed_first"``) met the bend at the constraint's edge and swerved late
(docs/controllers.md). The profile looks as far as braking to a stop needs: at every
metre ahead the steady-turn admissible speed of the path's curvature (the curvature the
driver steers by, PREVIEW_ANTICIPATION x his look-ahead early; at the machine the sharper
of it and the steering now) on the bank measured now turned with the path's heading (the
terrain preview's planar slope), to the constraint the plan is held to (``limit -
profile_margin`` minus the offset's tightening, with its bias and roughness term), :func:`controllers.speed_profile.admissible_speeds`;
since decision 68 (``steered_profile``, the default) a short bend the steering cannot follow
at speed is taken at the curvature it reaches, :func:`controllers.speed_profile.
steered_admissible_speeds`, and since decision 70 (``exit_correction``, the default 1.0) the
metres beyond each bend also at the steady turn of the driver's counter-steer there
(:func:`controllers.speed_profile.exit_counter_curvature`; since decision 83 also for
the bend the profile's first point has just passed, :func:`passed_exit_speeds`); then
the braking envelope at ``decel_mps2`` (:func:`controllers.speed_profile.braking_envelope`)
bounds the plan's predicted speeds v_1..v_N. The bound never goes below the speed that
braking at half the machine's limit reaches from the speed now (:data:`FLOOR_DECEL_SHARE`),
so the box stays feasible under the model's own braking constraint (v' >= -3 m/s^2, Euler).
"""

from __future__ import annotations

import math

import numpy as np

from estimator import models as M
from rollover_gym.envs.preview import PREVIEW_ANTICIPATION

from ..speed_profile import (BEND_CURVATURE, admissible_speeds, braking_envelope,
                             exit_zone_m, passed_bend_counter_curvature,
                             steered_admissible_speeds)
from ..driver_line import LineKeeping
from ..line_exit import LineExit
from .roughness import SPEED_SOFTENING_MPS

PROFILE_STEP_M = 1.0          # the profile's points along the path [m]
FLOOR_DECEL_SHARE = 0.5       # the bound's floor: braking at this share of the machine's limit
FLOOR_EPS_MPS = 0.05          # ... plus this (fatrop's interior point needs lb < ub)
# the default braking of the profile [m/s^2]: on the tuning seeds (accident +
# generated:accident:20:7) 0.6 gave 7/29 safe completions, 1.0 gave 6 (docs/controllers.md)
SPEED_PROFILE = 0.6
# the path profile's (``steered_profile=False``) bisection steps within the scan's 0.25 m/s
# cell: 0.25 / 2^10 m/s, far below what a plan's speed bound needs; 18 (the speed
# limiter's) cost 16 % of the MPC's act before the scan (docs/benchmarks.md)
PROFILE_BISECTION_ITERATIONS = 10
# the driver's correction after a bend, a counter-steer of this share of the curvature his
# steering reached in it (decision 70; :func:`controllers.speed_profile.exit_counter_
# curvature`): the driver alone counter-steered to full lock after the 0.54 rad bend of
# gen_acc_s7_005 (docs/controllers.md "The exit's correction"); on the tuning seeds 1.0
# gave 22 safe completions of 59, 0.5 and 0.3 none more on the slope family, 0 (off) 18
EXIT_CORRECTION = 1.0
# the exit's model (decision 86): "line", the driver's simulated line through the bend at
# each speed (controllers.line_exit); "rule", decision 70's and 83's counter-steer of
# exit_correction x the bend's steering
EXIT_MODELS = ("line", "rule")
EXIT_MODEL = "line"


def profile_points(ahead_m, speed_max_mps: float, decel_mps2: float) -> np.ndarray:
    """The profile's points [m from now]: beyond the plan's last point by the distance
    braking from the top speed to a stop takes."""
    reach_m = float(ahead_m[-1]) + speed_max_mps ** 2 / (2.0 * decel_mps2) + PROFILE_STEP_M
    return np.arange(0.0, reach_m + PROFILE_STEP_M, PROFILE_STEP_M)


def path_heading_change(kappa, step_m: float) -> np.ndarray:
    """The path's heading change [rad, left > 0] from the first point to each, the
    trapezoidal integral of its curvature ``kappa`` sampled every ``step_m``."""
    kappa = np.asarray(kappa, dtype=float)
    return np.concatenate(([0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * step_m)))


def speed_caps(env, p, ahead_m, v_hi_mps: float, steer_rad: float, bank_rad, target_ltr: float,
               decel_mps2: float, speed_max_mps: float, wheelbase_m: float, bias: float = 0.0,
               rough: float = 0.0, steer_max_rad: float = math.pi / 2,
               steer_rate_radps: float | None = None, counter_steer: float = 0.0,
               passed_exit: bool = True, line=None) -> np.ndarray:
    """The profile's speed bound [m/s] at the distances ``ahead_m`` (module docstring);
    ``bank_rad`` the measured (roll, pitch) [rad], turned with the path's heading as the
    MPC's terrain preview does (``estimator.models.bank_after_yaw``: a bend onto a side
    slope is seen before it), or the roll alone (held). ``passed_exit``: the correction of
    a bend already passed too (decision 83; the MPC's, not the speed limiter's). ``line``:
    a callable (points [m from now], v_adm) -> v_adm bounding it further (decision 84's
    line keeping, :class:`controllers.driver_line.LineKeeping`)."""
    points = profile_points(ahead_m, speed_max_mps, decel_mps2)
    early_m = PREVIEW_ANTICIPATION * env.driver.lookahead_m(v_hi_mps)
    kappa, _ = env.path_preview(points + early_m)
    kappa = np.array(kappa, dtype=float)
    if np.ndim(bank_rad):
        alpha = M.bank_after_yaw(np, bank_rad[0], bank_rad[1],
                                 path_heading_change(kappa, PROFILE_STEP_M))[0]
    else:
        alpha = np.full_like(kappa, float(bank_rad))
    if steer_rate_radps is None:            # the path's curvature, reached at any speed
        kappa[0] = max(kappa[0], math.tan(steer_rad) / wheelbase_m, key=abs)
        v_adm = admissible_speeds(p, speed_max_mps, kappa, alpha, target_ltr, bias=bias,
                                  rough=rough, softening_mps=SPEED_SOFTENING_MPS,
                                  iterations=PROFILE_BISECTION_ITERATIONS)
    else:                                   # the curvature the steering reaches at speed
        v_adm = steered_admissible_speeds(
            p, speed_max_mps, kappa, alpha, target_ltr, steer0_rad=steer_rad,
            step_m=PROFILE_STEP_M, wheelbase_m=wheelbase_m, steer_max_rad=steer_max_rad,
            rate_radps=steer_rate_radps, bias=bias, rough=rough,
            softening_mps=SPEED_SOFTENING_MPS, counter_steer=counter_steer,
            lookahead=(env.driver.l_min, env.driver.k))
        if passed_exit and counter_steer > 0.0:
            v_adm = passed_exit_speeds(env, p, v_adm, kappa, alpha, early_m, v_hi_mps,
                                       steer_rad, target_ltr, speed_max_mps, wheelbase_m,
                                       steer_max_rad, steer_rate_radps, counter_steer,
                                       bias, rough)
    if line is not None:
        v_adm = line(points, v_adm)
    return braking_envelope(ahead_m, points, v_adm, decel_mps2)


def passed_exit_speeds(env, p, v_adm, kappa, alpha, early_m: float, v_hi_mps: float,
                       steer_rad: float, target_ltr: float, speed_max_mps: float,
                       wheelbase_m: float, steer_max_rad: float, rate_radps: float,
                       share: float, bias: float, rough: float) -> np.ndarray:
    """The admissible speeds ``v_adm`` at most the steady turn of the correction after a
    bend the profile's first point has passed (decision 83, :func:`controllers.
    speed_profile.passed_bend_counter_curvature`; the path looked back over the longest
    zone, at full lock, at ``v_hi_mps``)."""
    if abs(kappa[0]) >= BEND_CURVATURE:      # still in the profile: its exit's zone is there
        return v_adm
    look = (env.driver.l_min, env.driver.k)
    back_m = math.ceil(float(exit_zone_m(v_hi_mps, steer_max_rad, rate_radps, *look)))
    behind, _ = env.path_preview(early_m - PROFILE_STEP_M * np.arange(back_m, 0, -1))
    k_c = passed_bend_counter_curvature(
        behind, steer_rad, v_hi_mps, kappa.size, PROFILE_STEP_M, wheelbase_m=wheelbase_m,
        steer_max_rad=steer_max_rad, rate_radps=rate_radps, share=share, lookahead=look)
    zone = np.flatnonzero(k_c)          # (the first points: admissible_speeds is pointwise)
    if zone.size == 0:
        return v_adm
    v_exit = admissible_speeds(p, speed_max_mps, k_c[zone],
                               np.broadcast_to(alpha, k_c.shape)[zone], target_ltr, bias=bias,
                               rough=rough, softening_mps=SPEED_SOFTENING_MPS,
                               iterations=PROFILE_BISECTION_ITERATIONS)
    out = np.array(v_adm, dtype=float)
    out[zone] = np.minimum(out[zone], v_exit)
    return out


def line_bound(env, p, line_keeping, line_exit, bank_rad, speed_max_mps: float, dt_s: float,
               target: float, bias: float, rough: float):
    """``speed_caps``' ``line``: the admissible speeds at most decision 84's line keeping
    (:class:`controllers.driver_line.LineKeeping`) and decision 86's exit caps
    (:class:`controllers.line_exit.LineExit`) to the constraint (``target``, ``bias``,
    ``rough``), on the measured (roll, pitch) ``bank_rad``; None where both are None. The
    MPC's and the speed shield's (``SpeedLimiter(line_keeping=..., exit_model="line")``)."""
    if line_keeping is None and line_exit is None:
        return None
    yaw = float(env.last_measurement["yaw_rad"])

    def bound(points, v_adm):
        if line_keeping is not None:
            v_adm = line_keeping.bounded(env, p, points, v_adm, bank_rad, yaw, speed_max_mps,
                                         BEND_CURVATURE, dt_s)
        if line_exit is not None:
            v_adm = line_exit.bounded(env, p, points, v_adm, bank_rad, yaw, speed_max_mps,
                                      dt_s, target, bias, rough)
        return v_adm
    return bound


def capped_speed_bounds(ubz: np.ndarray, v_index, caps, v0_mps: float, dt_s: float,
                        brake_decel_mps2: float) -> np.ndarray:
    """The upper bounds ``ubz`` with the predicted speeds v_1..v_N (``v_index`` over the
    N + 1 points) at most ``caps`` (at v_1..v_N), never below the speeds that braking at
    FLOOR_DECEL_SHARE x ``brake_decel_mps2`` from ``v0_mps`` reaches."""
    ub = ubz.copy()
    idx = np.arange(ubz.size)[v_index][1:]        # (a slice or an index array)
    k = np.arange(1, len(idx) + 1)
    floor = np.maximum(v0_mps - FLOOR_DECEL_SHARE * brake_decel_mps2 * dt_s * k, 0.0)
    ub[idx] = np.minimum(ubz[idx], np.maximum(np.asarray(caps, dtype=float),
                                              floor + FLOOR_EPS_MPS))
    return ub


class SpeedProfileMixin:
    """``_profile_bounds(env, p, ahead, ...)`` for ``MPCController``: this step's upper
    bounds ``_ub_plan`` (the box, or the box with the profile's speed caps); the last
    caps in ``speed_caps_mps`` (None: off)."""

    speed_profile = 0.0         # the profile's braking deceleration [m/s^2]; 0: off
    profile_margin = 0.0        # its LTR target below the MPC's constraint
    speed_caps_mps = None
    steered_profile = True      # the curvature the steering reaches at speed (else the path's)
    counter_steer = 0.0         # the exit's correction, a share of the bend's (0: off)
    line_keeping = None         # decision 84: the driver's line's speed per bend (None: off)
    line_exit = None            # decision 86: the exits' speeds from that line (None: the rule)

    def set_profile(self, decel_mps2: float, margin: float, steered: bool,
                    exit_correction: float, line_keeping: float = 0.0,
                    exit_model: str = EXIT_MODEL) -> None:
        """The profile's options (``MPCController``'s speed_profile, profile_margin,
        steered_profile, exit_correction, line_keeping, exit_model; checked by
        ``.options``)."""
        self.speed_profile, self.profile_margin = float(decel_mps2), float(margin)
        self.steered_profile, self.counter_steer = bool(steered), float(exit_correction)
        self.line_keeping = LineKeeping(line_keeping) if line_keeping > 0.0 else None
        self.line_exit = (LineExit(SPEED_SOFTENING_MPS, PROFILE_BISECTION_ITERATIONS)
                          if exit_model == "line" else None)

    def _line_bound(self, env, p, q, target: float):
        """Decisions 84's and 86's bounds of the admissible speeds (None: both off); a new
        episode (a new route) starts its bends afresh."""
        return line_bound(env, p, self.line_keeping, self.line_exit,
                          (float(q["bank"][0]), float(q["bank"][1])), self.mp.speed_max_mps,
                          self.ctx.dt_s, target, float(q["bias"][0]), float(q["rough"][0]))

    def _profile_bounds(self, env, p, ahead_m, v_hi_mps: float, P) -> None:
        """This step's ``_ub_plan`` from the parameters ``P`` (the measured state, bank,
        the offset's bias and the tightening: the profile is taken to the constraint the
        plan is held to, not to the bare limit, else the pinned plan still meets it)."""
        self._ub_plan = self._ubz
        if self.speed_profile <= 0.0 or ahead_m is None:     # off, or no path preview
            return
        m, q = self.mp, self._P.split(P)
        v0, d0 = float(q["x0"][0]), float(q["x0"][1])
        at_m = np.append(ahead_m[1:], ahead_m[-1] + self.dt * v_hi_mps)   # v_1 .. v_N
        target = self.limit - self.profile_margin - float(q["tighten"][0])
        bank = q["bank"][:2] if self.terrain_preview else float(q["bank"][0])
        caps = speed_caps(env, p, at_m, v_hi_mps, d0, bank, target,
                          self.speed_profile, m.speed_max_mps, m.wheelbase_m,
                          bias=float(q["bias"][0]), rough=float(q["rough"][0]),
                          steer_max_rad=m.steer_max_rad,
                          steer_rate_radps=m.steer_rate_radps if self.steered_profile else None,
                          counter_steer=self.counter_steer if self.line_exit is None else 0.0,
                          passed_exit=self.line_exit is None,
                          line=self._line_bound(env, p, q, target))
        self.speed_caps_mps = caps
        self._ub_plan = capped_speed_bounds(self._ubz, self._X.slices["v"], caps, v0,
                                            self.dt, m.brake_decel_max_mps2)
