"""The MPC's options checked by name and range (``MPCController``'s table), without
building anything: the bench checks a controller spec before any episode runs."""

from __future__ import annotations

from dataclasses import asdict

from rollover_gym.params import ParameterError, check_range

from ..boom_guard import check_guard_m
from ..driver_line import LINE_ERROR_M, LINE_KEEPING_RANGE_M
from .feedback import BIAS_MODES, DIAGONAL_TUBES, SPREAD_MODES
from .model import MPCWeights
from .speed_cap import EXIT_CORRECTION, EXIT_MODEL, EXIT_MODELS, SPEED_PROFILE
from .solvers import check_linear_solver, check_solver_choice
from .steering import PIN_MAX_ITER, STEERING_MODES

# the default margin of the |LTR| constraint below the cost's limit (decision 69, 2026-12-23:
# 0.10; 0.15 since decision 28): with the speed profile and the driver's steering first, on
# the tuning seeds (accident + generated:accident:20:7 + :30:3, 59 episodes) 0.10 gave 18
# safe completions against 16 for the MPC and for the filter, 0 events, max |LTR| <= 0.81
MARGIN = 0.10
# the share of the body's lean taken out of the IMU roll to give the terrain's bank (decision
# 92, 2026-12-25; 0 before): the estimator's own bank (``estimator.models.terrain_bank_roll``),
# so that the lean is counted once, through k_r. With the IMU roll the model read 0.05-0.08
# of LTR_La above the truth and the estimator through the 30 % U-turn (0.556 against the
# truth's 0.526 at rest on 30 %, less its small-angle statics' -0.02: a margin that grew with
# the slope); on the 59 tuning episodes 1.0 completes 33 of the oracle's 35 safely against
# 31, x1.072 of its time against x1.088, 0 tip-ups, 0 strikes (docs/controllers.md)
LEAN_CORRECTION = 1.0


def check_options(ltr_limit: float, machine, *, horizon_s=3.0, dt_s=0.15, margin=MARGIN,
                  weights=None, solver="ipopt", max_iter=100, bias_max=0.3,
                  tighten_max=0.25, qpsol="osqp", safe_boom_height_m=1.0,
                  max_plan_reuse=5, ipopt_options=None, compiled=False, roughness_scale=1.0,
                  bias_mode="one_sided", corridor_m=0.3, path_keeping=False,
                  boom_clearance=False, spread_mode="spread", boom_guard_m=1.0,
                  steering="speed_first", swerve_slack=0.01, pin_margin=0.0, speed_profile=SPEED_PROFILE,
                  profile_margin=0.0, pin_max_iter=PIN_MAX_ITER, exit_correction=EXIT_CORRECTION,
                  swerve_decel=0.0, line_keeping=LINE_ERROR_M, diagonal_tube="row",
                  exit_model=EXIT_MODEL, lean_correction=LEAN_CORRECTION,
                  **_flags) -> MPCWeights:
    """Every option's range (``MPCController``'s table); returns the weights."""
    check_linear_solver(ipopt_options)
    check_solver_choice(solver, qpsol, ipopt_options, compiled)
    check_range("mpc.horizon_s", horizon_s, 0.5, 10.0)
    check_range("mpc.dt_s", dt_s, 0.05, 0.5)
    check_range("mpc.margin", margin, 0.0, ltr_limit, hi_open=True)
    check_range("mpc.max_iter", max_iter, 1, 1000)
    if isinstance(weights, dict):
        unknown = set(weights) - set(MPCWeights.__dataclass_fields__)
        if unknown:
            raise ParameterError(f"mpc.weights: unknown key(s) {sorted(unknown)}; allowed: "
                                 f"{sorted(MPCWeights.__dataclass_fields__)}")
        weights = MPCWeights(**weights)
    weights = weights or MPCWeights()
    for k, v in asdict(weights).items():
        check_range(f"mpc.weights.{k}", v, 0.0, 1e8)
    check_range("mpc.bias_max", bias_max, 0.0, 1.0)
    check_range("mpc.tighten_max", tighten_max, 0.0, 1.0)
    check_range("mpc.safe_boom_height_m", safe_boom_height_m, machine.boom_height_min_m,
                machine.boom_height_max_m)
    check_range("mpc.max_plan_reuse", max_plan_reuse, 0, 20)
    check_range("mpc.roughness_scale", roughness_scale, 0.0, 10.0)
    check_range("mpc.corridor_m", corridor_m, 0.05, 50.0)
    check_guard_m(boom_guard_m, "mpc.boom_guard_m")
    check_range("mpc.swerve_slack", swerve_slack, 0.0, 0.3)
    check_range("mpc.pin_margin", pin_margin, 0.0, 0.3)
    check_range("mpc.pin_max_iter", pin_max_iter, 1, 1000)
    check_range("mpc.swerve_decel", swerve_decel, 0.0, 3.0)
    check_range("mpc.lean_correction", lean_correction, 0.0, 1.0)
    if speed_profile != 0.0:
        check_range("mpc.speed_profile", speed_profile, 0.2, 3.0)
    check_range("mpc.profile_margin", profile_margin, 0.0, 0.5)
    check_range("mpc.exit_correction", exit_correction, 0.0, 2.0)
    if line_keeping != 0.0:
        check_range("mpc.line_keeping", line_keeping, *LINE_KEEPING_RANGE_M)
    for name, value, allowed in (("spread_mode", spread_mode, SPREAD_MODES),
                                 ("exit_model", exit_model, EXIT_MODELS),
                                 ("diagonal_tube", diagonal_tube, DIAGONAL_TUBES),
                                 ("steering", steering, STEERING_MODES),
                                 ("bias_mode", bias_mode, BIAS_MODES)):
        if value not in allowed:
            raise ParameterError(f"mpc.{name} = {value!r} is unknown; allowed: "
                                 f"{list(allowed)}")
    if exit_model != "rule" and exit_correction != EXIT_CORRECTION:
        raise ParameterError(f"mpc.exit_correction = {exit_correction!r} applies to "
                             f"exit_model='rule' only (exit_model = {exit_model!r})")
    return weights
