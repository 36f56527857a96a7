"""Which of the MPC's inputs it may use first (issue 16.4: "slow down early rather than
swerve"): ``MPCController(steering=...)``.

* ``"free"``: speed, steering and boom are decided together in one NLP (the MPC of issues
  5-13). Where the |LTR| constraint binds, a smaller steering angle is usually the cheaper
  move than braking, so the plan widens the bend: on 50 held-out accidents the MPC
  reached the end of 35 but kept the 1 m tramline in 5, where the oracle (the driver's
  steering under a constant speed cap) completed 24 safely.
* ``"speed_first"``: two priorities, lexicographic. First the NLP is solved with the
  steering commands pinned to the driver's line (his steering now plus the feed-forward
  of the curvature he steers by, :func:`anticipated_steering`, made rate-feasible by
  :func:`feasible_steering_plan`): only speed and boom move. Only if that
  plan cannot keep the |LTR| constraint (its LTR slack above :data:`SWERVE_SLACK`, or
  the solve fails) is the NLP solved again with the steering free, from the same warm
  start. The steering then leaves the driver's only as far as safety requires, and is
  back on the driver's at the first step where slowing suffices. The pinned warm solve
  has its own iteration cap (``pin_max_iter``, :data:`PIN_MAX_ITER`): one that has not
  converged by then counts as unable (and fatrop does not retry it cold: the free solve
  follows from the same warm start). ``pin_margin``: the
  pinned solve plans to a constraint tightened by it (and is kept while its slack is
  within ``pin_margin + swerve_slack``, i.e. the constraint itself is kept): a buffer
  against planning at the constraint's edge, where the next measured state leaves no
  pinned plan and the free solve takes over late.

The path preview of ``speed_first`` is taken at the last plan's speeds (as with path
keeping, :func:`.path_keeping.positions_ahead`): a plan that slows reaches the bend later,
and with the steering pinned, a bend previewed too early would be steered into too early.
"""

from __future__ import annotations

import numpy as np

from rollover_gym.envs.preview import PREVIEW_ANTICIPATION

from .model import STEER_LAG_S
from .solvers import make_solvers
from .speed_cap import capped_speed_bounds

STEERING_MODES = ("free", "speed_first")
# the LTR slack (a fraction of the wheel load: the constraint's excess) above which a plan
# with the driver's steering counts as unable to keep the constraint, and the steering is
# freed; below it the excess is left to the slack's penalty (the constraint is the
# limit minus the margin, 0.10 below the cost's limit since decision 69)
SWERVE_SLACK = 0.01
# the pinned warm solve's iteration cap: a pinned problem that needs more is one the
# driver's line keeps barely or not (on the swerve accident the pinned solves that kept the
# constraint took 7 iterations median, 13 at p95; those that could not, 24 and 43), and
# the free solve decides (MPCController(pin_max_iter=...)). 15 on the tuning seeds
# (accident + generated:accident:20:7, 2026-12-21): the same 7 safe completions (6 of the
# oracle's 10), 14 on the tramline, 0 events, time x1.093 of the oracle's (x1.097 without
# the cap), 16 ends (17); the solver iterations per step at p95 23 against 39 on the swerve
# accident and 24 against 46 on the slalom (docs/benchmarks.md)
PIN_MAX_ITER = 15
# fatrop's interior point needs lb < ub: the pinned steering gets this band [rad]
PIN_BAND_RAD = {"fatrop": 1e-5}
OPEN_CORRIDOR_M = 1e3      # a path corridor that never binds


def steering_feedforward(kappa, d_cmd_rad: float, wheelbase_m: float,
                         steer_max_rad: float) -> np.ndarray:
    """The driver's steering ``d_cmd_rad`` now plus the feed-forward change of the path
    curvature ``kappa`` over the plan's points, atan(L kappa) - atan(L kappa_0), within the
    steering range: the MPC's steering reference (``d_ref``)."""
    dff = np.arctan(wheelbase_m * np.asarray(kappa, dtype=float))
    return np.clip(d_cmd_rad + dff - dff[0], -steer_max_rad, steer_max_rad)


def anticipated_steering(env, ahead_m, d_cmd_rad: float, v_hi_mps: float, wheelbase_m: float,
                         steer_max_rad: float) -> np.ndarray:
    """The driver's steering over the plan's points ``ahead_m`` [m along the path]: his
    steering now plus the feed-forward change of the curvature he steers by, PREVIEW_
    ANTICIPATION x his look-ahead beyond each point (pure pursuit turns in before a bend;
    the estimator's preview uses the same lead). Without it the pinned plan steered ~1 s
    later than the driver did on the 90 deg bend at 25 km/h (the bend's error 6.6 m; with
    it 6.1 m: the lead alone does not make the plan brake early, docs/controllers.md)."""
    early_m = PREVIEW_ANTICIPATION * env.driver.lookahead_m(v_hi_mps)
    kappa, _ = env.path_preview(np.asarray(ahead_m, dtype=float) + early_m)
    return steering_feedforward(kappa, d_cmd_rad, wheelbase_m, steer_max_rad)


def feasible_steering_plan(d_ref, d0_rad: float, dt_s: float, lag_s: float,
                           rate_radps: float) -> np.ndarray:
    """The steering commands closest to ``d_ref`` that the prediction's steering loop can
    follow within its rate bound: the state obeys d' = (dc - d) / lag (.model), so the
    rate bound |d'| <= rate holds iff |dc - d| <= rate x lag. A raw ``d_ref`` (a bend's
    feed-forward steps 0.4 rad within one step) makes the pinned NLP infeasible."""
    reach = rate_radps * lag_s * (1.0 - 1e-6)
    d, out = float(d0_rad), np.empty(len(d_ref))
    for k, r in enumerate(np.asarray(d_ref, dtype=float)):
        out[k] = min(max(r, d - reach), d + reach)
        d += dt_s * (out[k] - d) / lag_s
    return out


def pinned_steering_bounds(lbz: np.ndarray, ubz: np.ndarray, dc_index, d_plan,
                           solver: str) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) bounds with the steering commands ``dc`` pinned to ``d_plan`` (within
    their box; ipopt treats lb = ub as a fixed variable, fatrop gets a band)."""
    lb, ub = lbz.copy(), ubz.copy()
    band = PIN_BAND_RAD.get(solver, 0.0)
    d = np.clip(np.asarray(d_plan, dtype=float), lbz[dc_index] + band, ubz[dc_index] - band)
    lb[dc_index], ub[dc_index] = d - band, d + band
    return lb, ub


def keeps_constraint(z, s_index, threshold: float = SWERVE_SLACK) -> bool:
    """Whether the plan ``z`` (None: the solve failed) keeps the |LTR| constraint within
    ``threshold`` of slack at every predicted point."""
    return z is not None and float(np.max(z[s_index])) <= threshold


def without_path_terms(P: np.ndarray, slices: dict) -> np.ndarray:
    """The parameters with the path weight 0 and the corridor open: with the steering
    pinned, speed is the only input that changes the predicted path error, and a path
    term would reward slowing for it (with path keeping the pinned plan crawled: 1 of 9
    accidents reached the end, 8 on the tramline)."""
    P = P.copy()
    P[slices["w_path"]] = 0.0
    P[slices["corridor"]] = OPEN_CORRIDOR_M
    return P


class SteeringPriorityMixin:
    """``_solve_prioritised(P)`` for ``MPCController``: one solve (``"free"``) or the two
    priorities of ``"speed_first"`` (module docstring). Counts ``swerve_steps``; sets
    ``pinned`` (this step's plan kept the driver's steering: its command is the driver's,
    ``d_ref[0]``, which the machine's own steering loop rate-limits)."""

    steering = "free"
    swerve_slack = SWERVE_SLACK
    pin_margin = 0.0
    swerve_steps = 0
    swerve_decel = 0.0  # the free solve's braking while it swerves [m/s^2]; 0: off
    pinned = False
    _ub_plan = None     # this step's upper bounds before the pin (.speed_cap)
    _solver_pinned = None   # the pinned warm solve's solver (its iteration cap; None: warm)

    def set_steering(self, steering: str, swerve_slack: float, pin_margin: float,
                     swerve_decel: float = 0.0) -> None:
        """The priority's options (``MPCController``'s steering, swerve_slack, pin_margin,
        swerve_decel; checked by ``.options``)."""
        self.steering, self.swerve_slack, self.pin_margin, self.swerve_decel = (
            steering, float(swerve_slack), float(pin_margin), float(swerve_decel))

    def _pinned_solver(self, max_iter: int, pin_max_iter: int):
        """The pinned warm solve's solver: one of its own with ``pin_max_iter`` iterations,
        or the warm one (free steering, the cap not below ``max_iter``, or sqpmethod)."""
        if self.steering == "free" or pin_max_iter >= max_iter or self.solver_name == "sqp":
            return self._solver
        return make_solvers(self.model, self.solver_name, self.qpsol, pin_max_iter,
                            self.ipopt_options, self.compiled)[0]

    def _solve_prioritised(self, P):
        X, sl = self._X, self._P.slices
        ub_plan = self._ubz if self._ub_plan is None else self._ub_plan
        self._ub_now, self.pinned = ub_plan, False
        if self.steering == "free":
            return self._solve(P)
        warm, failed_in_row, fallbacks, lb_free = (self._warm, self._failed_in_row,
                                                   self.fallbacks, self._lb_now)
        d_plan = feasible_steering_plan(P[sl["d_ref"]], P[sl["x0"]][1], self.dt,
                                        STEER_LAG_S, self.mp.steer_rate_radps)
        self._lb_now, self._ub_now = pinned_steering_bounds(
            lb_free, ub_plan, X.slices["dc"], d_plan, self.solver_name)
        Pp = without_path_terms(P, sl)
        Pp[sl["tighten"]] += self.pin_margin * np.array([1.0, 1.0, 2.0, 2.0])   # (diagonal: both)
        z = self._solve(Pp, self._solver_pinned)
        if self.fallbacks == fallbacks and keeps_constraint(z, X.slices["s"],
                                                            self.swerve_slack + self.pin_margin):
            self.pinned = True
            return z
        # a failed pinned solve is not a fallback (nor is its reused plan a plan): the
        # free solve below decides, from the same warm start
        self.fallbacks, self._failed_in_row, self._warm = fallbacks, failed_in_row, warm
        self._lb_now, self._ub_now = lb_free, self._braking_bounds(ub_plan, P[sl["x0"]][0])
        self.swerve_steps += 1
        return self._solve(P)

    def _braking_bounds(self, ub_plan: np.ndarray, v0_mps: float) -> np.ndarray:
        """The free solve's upper bounds: with ``swerve_decel`` > 0 its speeds at most
        v0 - swerve_decel x t along the plan (a swerve brakes, it never speeds up:
        "slow down early rather than swerve"), never below what braking can reach."""
        if self.swerve_decel <= 0.0:
            return ub_plan
        t_s = self.dt * np.arange(1, self.N + 1)
        return capped_speed_bounds(ub_plan, self._X.slices["v"],
                                   v0_mps - self.swerve_decel * t_s, v0_mps, self.dt,
                                   self.mp.brake_decel_max_mps2)
