"""INRAE-style active device: cap the speed to the maximal admissible one.

("Vehicle rollover prevention by speed limitation", notes.md.) From the estimator's
quasi-static roll model (the same equations, :mod:`controllers.speed_profile`), the steady-state
load transfer at speed u on curvature kappa and bank alpha_r is

    forcing = u^2 kappa cos(alpha_r) + g sin(alpha_r),  phi = roll_static_phi(forcing, ...),
    LTR_La(u) = (F_Le - F_Ri)/(F_Le + F_Ri) from roll_normal_forces(phi, ...);

the admissible speed is the largest u <= the driver's with |LTR_La(u)| <= target
(bisection), for the worst curvature ahead (the path preview and the current steering),
further capped by the estimator's predicted LTR (``ltr_pred_max``): when it exceeds the
target, u_adm = u sqrt((target - LTR_bank)/(LTR_pred - LTR_bank)) (the turn's share of
the load transfer grows with u^2). Steering and boom stay the driver's (the boom guard,
:mod:`controllers.boom_guard`, on request).
"""

from __future__ import annotations

import math

import numpy as np

from estimator.models import terrain_bank_roll
from rollover_gym.checks import check_range
from rollover_gym.envs.actions import ActionMap
from rollover_gym.params import ParameterError

from .base import TimedController
from .boom_guard import check_guard_m, guarded_boom_action
from .driver_line import LINE_KEEPING_RANGE_M, LineKeeping
from .line_exit import LineExit
from .mpc.roughness import GAIN, SPEED_SOFTENING_MPS, RoughnessMonitor, angle_noise_std
from .mpc.speed_cap import (EXIT_CORRECTION, EXIT_MODELS, PROFILE_BISECTION_ITERATIONS,
                            line_bound, speed_caps)
from .speed_profile import admissible_speed, steady_turn_ltr

# the bank allowance's ceiling below the cost's LTR limit (0.8 - 0.1 = 0.7): beyond it the
# machine stops even with an allowance
BANK_CEILING_MARGIN = 0.1
# the profile's correction of a bend already passed (decision 83) is the MPC's only: in the
# policy's speed shield it lost 3 held-out safe completions by the clock (25 -> 23 of the
# oracle's 41, accident + generated:accident:50:1000, 2026-12-24), the policy slowed at
# every bend's exit for the driver's counter-steer, which its own steering does not make
PASSED_EXIT = False


class SpeedLimiter(TimedController):
    """Speed cap from the predicted LTR; ``margin`` below the cost's LTR limit;
    ``boom_guard_m`` the boom guard's threshold [m], off (0: the driver's boom) by default:
    on the accident suite and 20 held-out accidents (2026-12-17) it removed none of the
    speed limiter's boom strikes (each came with a wheel lift on bumps or a slope) and the
    raised boom tipped one held-out accident up (``speed_limiter(boom_guard_m=1)``:
    docs/controllers.md). ``profile_decel`` > 0: the MPC's speed profile at the machine
    instead of the steady turn at the worst curvature, with decision 84's ``line_keeping``
    [m] (0: off) and decision 86's ``exit_model="line"`` on request (:func:`profile_lines`;
    for the shipped policy's shield both measured worse, docs/training.md)."""

    def __init__(self, env, margin: float = 0.12, iterations: int = 18,
                 boom_guard_m: float = 0.0, bank_allowance: float = 0.0,
                 roughness_scale: float = 0.0, lean_correction: float = 0.0,
                 profile_decel: float = 0.0, prediction_feedback: bool = True,
                 line_keeping: float = 0.0, exit_model: str = "rule",
                 margin_name: str = "margin"):
        super().__init__(env)
        self.profile_decel = check_profile_decel(profile_decel)
        self.line_keeping, self.line_exit = profile_lines(self.profile_decel, line_keeping,
                                                          exit_model)
        self.prediction_feedback = check_prediction_feedback(prediction_feedback)
        self.boom_guard_m = check_guard_m(boom_guard_m)
        self.limit = self.ctx.ltr_limit - margin
        if not 0.05 < self.limit < 1.0:
            raise ValueError(f"{margin_name} = {margin!r} leaves no admissible LTR below the limit "
                             f"{self.ctx.ltr_limit}")
        self.bank_allowance = check_bank_allowance(bank_allowance)
        self.bank_ceiling = self.ctx.ltr_limit - BANK_CEILING_MARGIN
        self.iterations = iterations
        self._idx = self.ctx.obs_index
        self.last_v_adm = math.inf
        self.min_v_adm = math.inf
        self.last_bank_ltr = 0.0
        self.roughness = None if check_roughness_scale(roughness_scale) == 0.0 else (
            RoughnessMonitor(self.ctx.dt_s, np.multiply(GAIN, roughness_scale),
                             angle_noise_std(env)))
        self.last_rough = 0.0
        self.lean_correction = check_lean_correction(lean_correction)
        if self.lean_correction > 0.0 and "ltr_la_est" not in self._idx:
            raise ValueError("lean_correction > 0 needs the estimator's ltr_la_est in the "
                             "observation")

    def reset(self, *, seed=None, env_info=None) -> None:
        super().reset(seed=seed, env_info=env_info)
        self.last_v_adm = self.min_v_adm = math.inf
        self.last_rough = 0.0
        for monitor in (self.roughness, self.line_keeping, self.line_exit):
            if monitor is not None:
                monitor.reset()

    def _ltr(self, p, u, kappa, alpha):
        return steady_turn_ltr(math, p, u, kappa, alpha)

    def admissible_speed(self, p, v_max: float, kappa: float, alpha: float,
                         target: float | None = None, rough: float = 0.0) -> float:
        target = self.limit if target is None else target
        return admissible_speed(p, v_max, kappa, alpha, target, self.iterations, rough=rough)

    def target_on_bank(self, bank_ltr: float) -> float:
        """The |LTR| target on a bank whose machine at rest reads ``bank_ltr`` (the
        module's docstring: the bank allowance)."""
        if self.bank_allowance == 0.0:
            return self.limit
        return max(self.limit, min(bank_ltr + self.bank_allowance, self.bank_ceiling))

    def _act(self, obs, info):
        acts = self.ctx.actions
        driver = np.asarray(info["driver_action"], dtype=np.float64)
        v_drv = acts.speed_mps(driver[0])
        v_adm = self.admissible_speed_now(obs, v_drv)
        a = driver.copy()
        a[0] = acts.norm_speed(min(v_drv, v_adm))
        a[2] = guarded_boom_action(a[2], obs, self._idx, self.ctx, self.boom_guard_m)
        return ActionMap.from_absolute(a, driver, self.ctx.action_mode)

    def admissible_speed_now(self, obs, v_max_mps: float) -> float:
        """The admissible speed [m/s] (at most ``v_max_mps``) in the state ``obs``: the
        steady turn at the worst curvature ahead on the measured bank, then the estimator's
        prediction (the module's docstring); kept in ``last_v_adm`` / ``min_v_adm``. Also
        the speed shield of a learned policy (``SB3Controller(speed_shield_margin=...)``)."""
        env, ix = self.env.unwrapped, self._idx
        v_drv = float(v_max_mps)
        p = env.vehicle_params(float(obs[ix["tank_fill"]]),
                                         float(obs[ix["cylinder_output_m"]]))
        alpha = float(obs[ix["roll_rad"]])
        if self.lean_correction > 0.0:     # the bank without the body's lean (counted in k_r)
            alpha = terrain_bank_roll(alpha, self.lean_correction * p.lean_body,
                                      float(obs[ix["ltr_la_est"]]))
        bank = self.last_bank_ltr = self._ltr(p, 0.0, 0.0, alpha)     # the machine at rest
        target = self.target_on_bank(bank)
        if self.roughness is not None:     # the MPC's roughness tightening (.mpc.roughness)
            self.last_rough = float(self.roughness.update(
                obs[ix["roll_rad"]], obs[ix["pitch_rad"]], obs[ix["speed_mps"]],
                obs[ix["yaw_rate_radps"]])[0])
        if self.profile_decel > 0.0:       # the MPC's speed profile at the machine
            v_adm = self.profile_speed(obs, p, v_drv, alpha, target)
        else:                              # the steady turn at the worst curvature ahead
            v_adm = self.admissible_speed(p, v_drv, self.worst_curvature(obs), alpha, target,
                                          self.last_rough)
        # feedback from the estimator's own prediction: the turn's share of the LTR scales
        # with u^2, so u_adm = u sqrt((target - LTR_bank) / (LTR_pred - LTR_bank))
        if self.prediction_feedback and "ltr_pred_max" in ix:
            pred = float(obs[ix["ltr_pred_max"]])
            u_now = max(float(obs[ix["speed_mps"]]), 0.0)
            if pred > target and pred > bank + 1e-3 and target > bank:
                v_adm = min(v_adm, u_now * math.sqrt((target - bank) / (pred - bank)))
        self.last_v_adm = v_adm
        self.min_v_adm = min(self.min_v_adm, v_adm)
        return v_adm

    def worst_curvature(self, obs) -> float:
        """The sharpest of the path preview's three curvatures and the steering's [1/m]."""
        ix = self._idx
        steer_kappa = math.tan(obs[ix["steer_rad"]]) / self.ctx.machine.wheelbase_m
        kappas = [obs[ix["curvature_now_1pm"]], obs[ix["curvature_ahead_1pm"]],
                  obs[ix["curvature_far_1pm"]], steer_kappa]
        return float(max(kappas, key=abs))

    def profile_speed(self, obs, p, v_max_mps: float, alpha: float, target: float) -> float:
        """The speed profile's bound at the machine [m/s] (``profile_decel``, the module's
        docstring), at most ``v_max_mps``."""
        ix, m, env = self._idx, self.ctx.machine, self.env.unwrapped
        v_hi = max(float(obs[ix["speed_mps"]]), v_max_mps)
        bank = (alpha, float(obs[ix["pitch_rad"]]))
        line = line_bound(env, p, self.line_keeping, self.line_exit, bank, m.speed_max_mps,
                          self.ctx.dt_s, target, 0.0, self.last_rough)
        caps = speed_caps(env, p, np.zeros(1), v_hi, float(obs[ix["steer_rad"]]), bank, target,
                          self.profile_decel, max(v_max_mps, 0.0), m.wheelbase_m,
                          rough=self.last_rough, steer_max_rad=m.steer_max_rad,
                          steer_rate_radps=m.steer_rate_radps,
                          counter_steer=EXIT_CORRECTION if self.line_exit is None else 0.0,
                          passed_exit=PASSED_EXIT, line=line)
        return min(float(caps[0]), v_max_mps)


def profile_lines(profile_decel: float, line_keeping: float, exit_model: str):
    """(LineKeeping or None, LineExit or None) of the profile at the machine: decision 84's
    line keeping (``line_keeping`` [m], 0: off) and decision 86's exit (``exit_model``
    "line"; "rule": decision 70's counter-steer), both on ``profile_decel`` > 0 only."""
    line_keeping, exit_model = check_line_keeping(line_keeping), check_exit_model(exit_model)
    if profile_decel == 0.0 and (line_keeping != 0.0 or exit_model != "rule"):
        raise ParameterError("speed_limiter.line_keeping and exit_model='line' act on the "
                             "speed profile at the machine: they need profile_decel > 0 "
                             f"(profile_decel = {profile_decel!r})")
    return (LineKeeping(line_keeping) if line_keeping != 0.0 else None,
            LineExit(SPEED_SOFTENING_MPS, PROFILE_BISECTION_ITERATIONS)
            if exit_model == "line" else None)


def check_line_keeping(error_m: float) -> float:
    """The line keeping's budget [m]: 0 (off) or within the MPC's range."""
    if error_m != 0.0:
        check_range("speed_limiter.line_keeping", error_m, *LINE_KEEPING_RANGE_M)
    return float(error_m)


def check_exit_model(exit_model: str) -> str:
    if exit_model not in EXIT_MODELS:
        raise ParameterError(f"speed_limiter.exit_model = {exit_model!r}: allowed "
                             f"{', '.join(EXIT_MODELS)}")
    return exit_model


def check_profile_decel(decel_mps2: float) -> float:
    """``profile_decel``: 0 (off: the steady turn at the worst curvature ahead) to 3 m/s^2
    (the speed profile's braking)."""
    return check_range("profile_decel", decel_mps2, 0.0, 3.0)


def check_prediction_feedback(value) -> bool:
    """``prediction_feedback``: a boolean (the cap from the estimator's predicted LTR)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"prediction_feedback = {value!r} must be true or false")
    return bool(value)


def check_bank_allowance(allowance: float) -> float:
    """``bank_allowance``: 0 (off) to 0.3 (the turn's share above the bank's LTR)."""
    return check_range("bank_allowance", allowance, 0.0, 0.3)


def check_lean_correction(fraction: float) -> float:
    """``lean_correction``: 0 (off: the IMU roll is the bank) to 1 (the estimator's bank)."""
    return check_range("lean_correction", fraction, 0.0, 1.0)


def check_roughness_scale(scale: float) -> float:
    """``roughness_scale``: 0 (off) to 10 (x the MPC's calibrated roughness gain)."""
    return check_range("roughness_scale", scale, 0.0, 10.0)
