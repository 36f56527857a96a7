"""CasADi MPC on speed, steering and boom height with soft |LTR| constraints.

Prediction model: see :mod:`controllers.mpc.model` (built once, every per-step value a
parameter, the estimator's equations evaluated on CasADi symbols).

Objective (HighwayEnv-style named terms, weights in ``MPCWeights``): follow the driver's
intent (previewed speed plan and steering, boom plan), the path (e_y, e_psi; off in
safety-filter mode), penalise input rates; soft constraints |LTR| <= limit + s, s >= 0,
penalised linearly and quadratically (do-mpc style), so the problem is always feasible.
With the constraints inactive and the path terms off the optimum is the reference.

Safety-filter mode (``wrap=controller``): the first step's reference is the wrapped
controller's action, changed only as much as the constraint requires.

Solver: ipopt (exact Hessian, warm-started from the shifted primal and dual solution;
the default, see docs/controllers.md for the comparison), ``solver="fatrop"`` (the same
problem stage-wise, :mod:`.stagewise`, solved by a Riccati recursion; faster, see
docs/benchmarks.md) or ``solver="sqp"`` (CasADi ``sqpmethod``; ``max_iter=1`` is a
real-time iteration). ``compiled=True`` evaluates the NLP's functions from C compiled
once per machine and problem (:mod:`.compiled`). On failure: the shifted previous plan
(at most ``max_plan_reuse`` steps in a row), then a **safe stop**: the speed command ramps
down at 3 m/s^2, the boom goes to ``safe_boom_height_m`` (never raised by the stop), the
steering is the driver's. Never an exception out of ``act``; counted in
``stats()["fallbacks"]`` and ``stats()["safe_stop_steps"]``. The boom guard: below
``boom_guard_m`` of tip clearance the boom is never lowered (:func:`.boom_clearance.guard_bounds`).

When even standing still cannot satisfy the constraint (the rest floor, :mod:`.recovery`),
the MPC stops on the path (``stats()["infeasible_steps"]``, ``step_info()["infeasible"]``).

Inputs are sanitised before CasADi (a non-finite entry: its last finite value, counted).
"""

import numpy as np

from estimator.models import terrain_bank_roll
from rollover_gym.envs.actions import ActionMap

from ..base import TimedController
from ..boom_guard import BOOM_GUARD_M, stop_boom_height_m
from ..driver_line import LINE_ERROR_M
from .inputs import SanitiseMixin, cog_height_slope
from .boom_clearance import BoomLagObserver, clearance_parameters, guard_bounds
from .feedback import OffsetFeedback
from .model import MPCModel, MPCWeights
from .recovery import (RECOVERY_DECEL_MPS2, InfeasibleRecovery, cap_tightening,
                       rest_floor_excess)
from .roughness import GAIN, RoughnessMonitor, angle_noise_std
from .options import LEAN_CORRECTION, MARGIN, check_options
from .path_keeping import (StallGuard, YawGainObserver, path_term_parameters,
                           plan_ltr_room, positions_ahead, sharpest_bend_beyond)
from .solvers import make_solvers
from .speed_cap import EXIT_CORRECTION, EXIT_MODEL, SPEED_PROFILE, SpeedProfileMixin
from .stagewise import StagewiseMPCModel
from .steering import (PIN_MAX_ITER, SWERVE_SLACK, SteeringPriorityMixin,
                       anticipated_steering, steering_feedforward)


class MPCController(SpeedProfileMixin, SteeringPriorityMixin, SanitiseMixin, TimedController):
    """Receding-horizon rollover preventer, ``MPCController(env, horizon_s=3.0, dt_s=0.15)``.

    ==================  =====  =========================================================
    argument            unit   meaning
    ==================  =====  =========================================================
    horizon_s           s      prediction horizon (0.5..10)
    dt_s                s      prediction step (0.05..0.5); N = horizon / dt
    margin              -      the constraint is |LTR| <= cost.ltr_limit - margin (>= 0; 0.10)
    weights             -      ``MPCWeights`` or a dict of its fields
    solver              -      ``"ipopt"``, ``"fatrop"`` or ``"sqp"``
    compiled            -      the NLP's functions compiled to C, cached (needs ``cc``)
    max_iter            -      solver iteration cap (1..1000)
    terrain_preview     -      rotate the bank with the predicted yaw (else held)
    path_preview        -      previewed curvature/speed plan (else held at the driver's)
    disturbance_feedback -     add the estimator-minus-model LTR offset (offset-free MPC)
    bias_max            -      bound of that offset (0..1)
    bias_mode           -      ``"one_sided"``: the offset only where it raises |LTR|;
                               ``"two_sided"``: always (the model follows the estimator)
    tighten_max         -      bound of the constraint tightening (2 sigma of the offset)
    roughness_scale     -      x the calibrated roughness tightening (0: off; .roughness)
    path_keeping        -      path corridor, terminal set, preview at the plan's speeds
    corridor_m          m      that corridor's half-width |e_y| (weight ``corridor``)
    boom_clearance      -      the lower boom tip >= 0.3 m above ground (.boom_clearance)
    boom_guard_m        m      below this tip clearance the boom is never lowered (0: off)
    spread_mode         -      the offset's tightening: ``"spread"``, ``"excess"``, ``"denoised"``
    diagonal_tube       -      ``"row"``: each diagonal row its own spread; ``"sum"``: t_La + t_Lo
    steering            -      ``"free"``, or ``"speed_first"``: the driver's steering first
    swerve_slack        -      speed_first: the LTR slack beyond which it swerves (0..0.3)
    pin_margin          -      speed_first: the pinned plan's extra tightening (0..0.3)
    pin_max_iter        -      speed_first: the pinned warm solve's iteration cap (1..1000)
    swerve_decel        m/s^2  speed_first: a swerve brakes at least at it (0: off; 0..3)
    speed_profile       m/s^2  the speeds bounded by braking at it to the path's bends (0: off)
    profile_margin      -      that profile's LTR target below the constraint (0..0.5)
    steered_profile     -      that profile on the curvature the steering can reach
    exit_model          -      that profile's bend exits: "line" (the driver's simulated
                               line, decision 86) or "rule" (the counter-steer below)
    exit_correction     -      "rule": the correction after a bend, x its curvature (0..2)
    line_keeping        m      that profile: each bend at most the speed whose driver's line
                               stays within this (0: off; 0.2..3; decision 84)
    lean_correction     -      the bank without the body's lean: 0 (the IMU roll) .. 1 (the
                               estimator's bank, ``terrain_bank_roll``; decision 92)
    safe_boom_height_m  m      boom height the safe stop lowers to (machine's range)
    max_plan_reuse      -      failed solves in a row served by the shifted plan (0..20)
    wrap                -      a Controller to filter (safety-filter mode)
    ==================  =====  =========================================================
    """

    def __init__(self, env, horizon_s: float = 3.0, dt_s: float = 0.15, margin: float = MARGIN,
                 weights: MPCWeights | dict | None = None, solver: str = "ipopt",
                 max_iter: int = 100, terrain_preview: bool = True, path_preview: bool = True,
                 disturbance_feedback: bool = True, bias_max: float = 0.3,
                 tighten_max: float = 0.25, qpsol: str = "osqp",
                 ipopt_options: dict | None = None, safe_boom_height_m: float = 1.0,
                 max_plan_reuse: int = 5, wrap=None, compiled: bool = False,
                 roughness_scale: float = 1.0, bias_mode: str = "one_sided",
                 path_keeping: bool = False, corridor_m: float = 0.3,
                 boom_clearance: bool = False, spread_mode: str = "spread",
                 boom_guard_m: float = BOOM_GUARD_M, steering: str = "speed_first",
                 swerve_slack: float = SWERVE_SLACK, pin_margin: float = 0.0,
                 speed_profile: float = SPEED_PROFILE, profile_margin: float = 0.0,
                 pin_max_iter: int = PIN_MAX_ITER, steered_profile: bool = True,
                 exit_correction: float = EXIT_CORRECTION, swerve_decel: float = 0.0,
                 line_keeping: float = LINE_ERROR_M, diagonal_tube: str = "row",
                 exit_model: str = EXIT_MODEL, lean_correction: float = LEAN_CORRECTION):
        options = {k: v for k, v in locals().items() if k not in ("self", "env", "wrap",
                                                                 "__class__")}
        super().__init__(env)
        ctx, self.mp = self.ctx, self.ctx.machine
        self.weights = self.check_options(ctx.ltr_limit, self.mp, **options)   # (the table)
        self.wrap, self.safe_boom_height_m, self.max_plan_reuse = (
            wrap, float(safe_boom_height_m), int(max_plan_reuse))
        self.lean_correction = float(lean_correction)
        self.corridor_m, self.path_keeping, self.boom_clearance, self.boom_guard_m = (
            float(corridor_m), bool(path_keeping), bool(boom_clearance), float(boom_guard_m))
        self.boom_lag, self.stall = BoomLagObserver(ctx.dt_s), StallGuard(ctx.dt_s)
        self.yaw_gain = YawGainObserver(ctx.dt_s, self.mp.wheelbase_m)
        self.limit, self.diagonal_limit = ctx.ltr_limit - margin, 1.0 - margin
        self.N, self.dt = max(2, int(round(horizon_s / dt_s))), dt_s
        self.solver_name, self.qpsol, self.compiled = solver, qpsol, bool(compiled)
        self.ipopt_options = dict(ipopt_options or {})
        self.terrain_preview, self.path_preview, self.disturbance_feedback = (
            terrain_preview, path_preview, disturbance_feedback)
        self.feedback = OffsetFeedback(ctx.dt_s, bias_max, tighten_max, bias_mode, spread_mode,
                                       diagonal_tube)
        self.roughness = RoughnessMonitor(ctx.dt_s, np.multiply(GAIN, roughness_scale),
                                          angle_noise_std(env))
        self._monitors = (self.feedback, self.roughness, self.boom_lag, self.stall, self.yaw_gain)
        self._last_v_cmd, self._last_good, self._idx = 0.0, {}, ctx.obs_index
        self._failed_in_row = self.safe_stop_steps = self.sanitised_steps = self.cold_retries = 0
        model_cls = StagewiseMPCModel if solver == "fatrop" else MPCModel
        self.model = model_cls(self.mp, self.N, self.dt, self.weights, self.limit,
                               self.diagonal_limit, terrain_preview, self.path_keeping,
                               self.boom_clearance)
        self._X, self._P, self._lbz, self._ubz = (mdl := self.model).X, mdl.P, mdl.lbz, mdl.ubz
        self._lb_now = self._lbz         # this step's lower bounds (the boom guard's)
        self._ub_now = self._ub_plan = self._ubz   # upper (the pin's, the speed caps')
        self.set_steering(steering, swerve_slack, pin_margin, swerve_decel)
        self.set_profile(speed_profile, profile_margin, steered_profile, exit_correction,
                         line_keeping, exit_model)
        self._monitors += tuple(m for m in (self.line_keeping, self.line_exit) if m is not None)
        self._lbg, self._ubg = mdl.lbg, mdl.ubg
        self.predicted_ltr, self._model_ltr_now = mdl.predicted_ltr, mdl.model_ltr_now
        self._make_solvers(max_iter, pin_max_iter)
        self._warm, self.last_plan, self.last_status = None, (None, None), ""
        self._iters, self.constraint_active_steps = [], 0
        self.recovery, self._stop_boom_m = InfeasibleRecovery(ctx.dt_s), None   # (a stop's boom)

    def _make_solvers(self, max_iter: int, pin_max_iter: int) -> None:
        self._solver, self._solver_cold = make_solvers(
            self.model, self.solver_name, self.qpsol, max_iter, self.ipopt_options,
            self.compiled)
        self._solver_pinned = self._pinned_solver(max_iter, pin_max_iter)   # (.steering)

    # every option's range (the table above), without building the solver: the bench
    # checks a spec with it before any episode runs; returns the weights
    check_options = staticmethod(check_options)

    def reset(self, *, seed=None, env_info=None) -> None:
        super().reset(seed=seed, env_info=env_info)
        if self.wrap is not None:
            self.wrap.reset(seed=seed, env_info=env_info)
        self._iters, self._warm, self.last_status, self.last_plan = [], None, "", (None, None)
        self.constraint_active_steps, self._stop_boom_m = 0, None
        self.recovery = InfeasibleRecovery(self.ctx.dt_s)
        for monitor in self._monitors:
            monitor.reset()
        self._last_v_cmd = float(env_info["speed_mps"]) if env_info else 0.0
        self._failed_in_row = 0
        self.safe_stop_steps = self.sanitised_steps = self.cold_retries = 0
        self.swerve_steps = 0
        self._lb_now, self._ub_now = self._lbz, self._ubz   # (not the last episode's)
        self._last_good = {}
        # warm the solver on the initial state (not timed, not counted): the first timed
        # step then starts from a converged plan instead of a cold guess
        env = self.env.unwrapped
        if env_info is not None and env.has_episode:
            obs = env.current_observation()
            P, _ = self._params(obs, env_info, reference=np.asarray(env_info["driver_action"]))
            self._solve(P)
            self._iters, self.fallbacks, self.cold_retries = [], 0, 0
            for monitor in self._monitors:      # (the warm-up solve updated them)
                monitor.reset()
            self._failed_in_row = 0
            self._remember(obs, env_info)

    def _reference(self, obs, info) -> np.ndarray:
        """The command to follow at the first step, absolute and normalised: the driver's,
        or in safety-filter mode the wrapped controller's (converted from residual)."""
        driver = np.asarray(info["driver_action"], dtype=float)
        if self.wrap is None:
            return driver
        a = np.asarray(self.wrap.act(obs, info), dtype=float)
        return np.clip(ActionMap.to_absolute(a, driver, self.ctx.action_mode), -1.0, 1.0)

    def _params(self, obs, info, reference=None):
        env, acts = self.env.unwrapped, self.ctx.actions
        ix, m, N, dt = self._idx, self.mp, self.N, self.dt
        ref = self._reference(obs, info) if reference is None else reference
        v_max, h_lo, h_hi = acts.speed_max_mps, m.boom_height_min_m, m.boom_height_max_m
        v_cmd, d_cmd, h_cmd = acts.speed_mps(ref[0]), acts.steer_rad(ref[1]), acts.boom_height_m(ref[2])
        v0 = min(max(0.0, float(obs[ix["speed_mps"]])), m.speed_max_mps)
        if self.path_preview:
            v_hi = max(v0, v_cmd, 0.5)
            warm = self._warm is not None and (self.path_keeping or self.steering != "free")
            ahead = positions_ahead(N, dt, v_hi, self._warm[0][self._X.slices["v"]] if warm else None)
            kappa, v_plan = env.path_preview(ahead)
            kappa_term = (sharpest_bend_beyond(env, ahead[-1] + dt * v_hi, v_hi)
                          if self.path_keeping else 0.0)
            if self.steering == "free":   # the driver's steering + the curvature's feed-forward
                d_ref = steering_feedforward(kappa, d_cmd, m.wheelbase_m, m.steer_max_rad)
            else:                           # ... of the curvature he steers by (.steering)
                d_ref = anticipated_steering(env, ahead, d_cmd, v_hi, m.wheelbase_m,
                                             m.steer_max_rad)
            v_ref = np.minimum(v_plan, v_max)
            v_ref[0] = v_cmd
            v_ref[:] = v_cmd if self.wrap is not None else v_ref   # (the wrapped one's speed)
            h_ref = np.clip(env.boom_preview(dt * np.arange(N), ahead), h_lo, h_hi)
            h_ref[0] = h_cmd
        else:
            kappa = np.full(N, float(obs[ix["curvature_now_1pm"]]))
            kappa_term, ahead, v_hi = kappa[-1], None, v0      # (no preview: no speed caps)
            d_ref, v_ref, h_ref = np.full(N, d_cmd), np.full(N, v_cmd), np.full(N, h_cmd)
        fill, x = float(obs[ix["tank_fill"]]), float(obs[ix["cylinder_output_m"]])
        p = env.vehicle_params(fill, x)
        h_now = m.boom_height_from_cylinder_m(x)
        dHdh = cog_height_slope(env, m, fill, h_now)
        # measured initial state, inside the bounds (sensor noise can put it a hair outside)
        d0 = min(max(float(obs[ix["steer_rad"]]), -m.steer_max_rad), m.steer_max_rad)
        h_now = min(max(h_now, h_lo), h_hi)
        P = np.empty(self._P.size)
        bank_roll = float(terrain_bank_roll(float(obs[ix["roll_rad"]]), self.lean_correction
                                            * p.lean_body, float(info["ltr_la"])))
        rough = self.roughness.update(bank_roll, obs[ix["pitch_rad"]], v0,
                                      obs[ix["yaw_rate_radps"]])
        vals = dict(bias=[0.0, 0.0], tighten=[0.0] * 4, rough=rough, x0=[v0, d0, h_now, float(obs[ix["lateral_error_m"]]),
                        float(obs[ix["heading_error_rad"]])],
                    v_ref=v_ref, d_ref=d_ref, h_ref=h_ref, kappa=kappa,
                    bank=[bank_roll, float(obs[ix["pitch_rad"]])],
                    veh=[p.m, p.H, dHdh, p.k_r, p.k_p, p.L_f, p.L_r, h_now, p.T_l + p.T_r],
                    yaw_gain=[self.yaw_gain.update(v0, d0, obs[ix["yaw_rate_radps"]])],
                    kappa_term=[kappa_term], boom=clearance_parameters(
                        obs, ix, self.boom_lag, self.boom_clearance))
        vals["w_path"], vals["corridor"] = path_term_parameters(
            self.stall if self.path_keeping else None, N, self.corridor_m, self.weights.path,
            obs[ix["lateral_error_m"]], v0, self._last_v_cmd, v_cmd, self.recovery.active,
            plan_ltr_room(self.predicted_ltr, self.last_plan, self.limit) if self.path_keeping else 0.0)
        for k, sl in self._P.slices.items():
            P[sl] = vals[k]
        if self.disturbance_feedback:
            P[self._P.slices["bias"]], P[self._P.slices["tighten"]] = self._update_bias(P, info)
        self._profile_bounds(env, p, ahead, v_hi, P)       # this step's speed caps (.speed_cap)
        return P, v_max

    def _update_bias(self, P, info) -> tuple[np.ndarray, np.ndarray]:
        """(bias, tightening) of the offset-free feedback (:mod:`.feedback`) at the current
        state: the estimator's LTR against the model's."""
        x0 = P[self._P.slices["x0"]]
        m = self.mp
        vdot = np.clip((self._last_v_cmd - x0[0]) / m.drive_time_constant_s,
                       -m.brake_decel_max_mps2, m.drive_accel_max_mps2)
        model_now = [float(v) for v in self._model_ltr_now(x0[0], x0[1], x0[2], vdot, P)]
        return self.feedback.update((info["ltr_la"], info["ltr_lo"]), model_now)

    def _solve(self, P, warm_solver=None):
        """Solve from the warm start (by ``warm_solver``, default the warm one); the plan z
        or None (and counts a fallback). fatrop retries a failed warm solve once, cold from
        the same guess (its warm instance fails more often than ipopt's: 9 against 1
        fallbacks on the accidents without it), counted in ``stats()["cold_retries"]``."""
        if self._warm is None or not self._warm[1]:
            z0 = self.model.initial_guess(P) if self._warm is None else self._warm[0]
            lam, solver = {}, self._solver_cold
        else:
            (z0, lam), solver = self._warm, warm_solver or self._solver
        z0 = np.clip(z0, self._lb_now, self._ub_now)
        try:
            try:
                z = self._attempt(solver, z0, P, lam)
            except RuntimeError:
                if self.solver_name != "fatrop" or solver is not self._solver:
                    raise               # (the cold one, or the capped pinned one: .steering)
                self.cold_retries += 1
                z = self._attempt(self._solver_cold, z0, P, {})
            self._failed_in_row = 0
            return z
        except Exception:  # never out of act(): fall back, count it
            self.fallbacks += 1
            self._failed_in_row += 1
            if self._warm is not None and self._failed_in_row <= self.max_plan_reuse:
                z = self._warm[0]
                self._warm = (self._X.shifted(z), {})
                return z
            self._warm = None          # the next solve starts cold from the measured state
            return None

    def _attempt(self, solver, z0, P, lam) -> np.ndarray:
        """One solve; the plan, or RuntimeError naming the status (the warm start kept)."""
        sol = solver(x0=z0, p=P, lbx=self._lb_now, ubx=self._ub_now, lbg=self._lbg,
                     ubg=self._ubg, **lam)
        st = solver.stats()
        self.last_status = str(st.get("return_status", ""))
        self._iters.append(int(st.get("iter_count", 0)))
        ok = st.get("success", False) or self.last_status in (
            "Solve_Succeeded", "Solved_To_Acceptable_Level") or (
            self.solver_name == "sqp" and self.last_status == "Maximum_Iterations_Exceeded")
        z = np.asarray(sol["x"]).ravel()
        if not ok or not np.all(np.isfinite(z)):
            raise RuntimeError(self.last_status or "solver failed")
        self._warm = (self._X.shifted(z), {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]})
        return z

    def _safe_stop(self, info, decel_mps2: float | None = None) -> tuple[float, float, float]:
        """(speed, steering, boom) commands of a stop on the path: brake from the last
        command (at the machine's limit unless ``decel_mps2``), steer as the reference (the
        driver's on the path), lower the boom to the safe height (a boom below it stays
        where it was when the stop began: held, not chasing the noisy reading), no lower
        than the lower tip's clearance allows (:func:`~controllers.boom_guard.stop_boom_height_m`;
        ``boom_guard_m=0``: regardless of it). Counted in
        ``safe_stop_steps`` when braking at the limit."""
        m = self.mp
        if decel_mps2 is None:
            self.safe_stop_steps += 1
            decel_mps2 = m.brake_decel_max_mps2
        vc = max(0.0, self._last_v_cmd - decel_mps2 * self.ctx.dt_s)
        ref = np.asarray(info.get("driver_action", np.zeros(3)), dtype=float)
        dc = self.ctx.actions.steer_rad(float(np.clip(ref[1], -1.0, 1.0)))
        ix, obs = self._idx, self._last_good.get("obs")
        h_now = (m.boom_height_from_cylinder_m(float(obs[ix["cylinder_output_m"]]))
                 if obs is not None else self.safe_boom_height_m)
        if obs is None or self.boom_guard_m <= 0.0:
            if self._stop_boom_m is None:
                self._stop_boom_m = min(h_now, self.safe_boom_height_m)
        else:      # lowered only as far as the lower tip's clearance allows (boom_guard)
            self._stop_boom_m = stop_boom_height_m(self._stop_boom_m, obs, ix, h_now,
                                                   self.safe_boom_height_m, m.boom_height_max_m)
        return vc, dc, self._stop_boom_m

    def _rest_floor_excess(self, P) -> float:
        """The rest floor's excess over the constraint (:mod:`.recovery`); caps the
        tightening in ``P`` (in place) so that it never makes the rest floor infeasible."""
        la, lo = (float(v) for v in self._model_ltr_now(0.0, 0.0, self.safe_boom_height_m,
                                                        0.0, P))
        sl = self._P.slices
        la, lo = la + P[sl["bias"]][0], lo + P[sl["bias"]][1]
        P[sl["tighten"]] = cap_tightening(la, lo, P[sl["tighten"]], self.limit,
                                          self.diagonal_limit)
        return rest_floor_excess(la, lo, self.limit, self.diagonal_limit)

    def _act(self, obs, info):
        obs, info = self._sanitise(obs, info)
        try:
            return self._plan_action(obs, info)
        except Exception:  # never out of act(): a safe stop, counted
            self.fallbacks += 1
            self.last_plan = (None, None)
            return self._command(*self._safe_stop(info), info)

    def _plan_action(self, obs, info):
        P, _ = self._params(obs, info)
        self._lb_now = guard_bounds(self._lbz, self._ubz, self._X.slices["hc"], obs, self._idx,
                                    P[self._P.slices["x0"]][2], self.boom_guard_m)
        if self.recovery.update(self._rest_floor_excess(P)):
            self._warm = None           # a plan made for moving on; solve cold afterwards
            self.last_plan = (None, P)
            return self._command(*self._safe_stop(info, RECOVERY_DECEL_MPS2), info)
        z = self._solve_prioritised(P)
        self.last_plan = (z, P)
        if z is not None:
            self._stop_boom_m = None
        X = self._X
        if z is None:
            vc, dc, hc = self._safe_stop(info)
        else:
            vc, dc, hc = (z[X.slices[n]][0] for n in ("vc", "dc", "hc"))
            dc = P[self._P.slices["d_ref"]][0] if self.pinned else dc   # (.steering)
            if z[X.slices["s"]].max() > 1e-4 or z[X.slices["vc"]][0] < P[self._P.slices["v_ref"]][0] - 0.05:
                self.constraint_active_steps += 1
        return self._command(vc, dc, hc, info)

    def _command(self, vc: float, dc: float, hc: float, info) -> np.ndarray:
        """Physical commands as the env's action (normalised; residual to the driver)."""
        self._last_v_cmd = float(vc)
        a = np.clip(self.ctx.actions.from_units(vc, dc, hc), -1, 1)
        return ActionMap.from_absolute(a, np.asarray(info["driver_action"], dtype=float),
                                       self.ctx.action_mode)

    @property
    def solver_iterations(self) -> list[int]:
        """Solver iterations of each solve of the episode so far."""
        return list(self._iters)

    def stats(self) -> dict:
        out = super().stats()
        it = np.asarray(self._iters) if self._iters else np.zeros(1)
        out.update(iter_p50=float(np.percentile(it, 50)), iter_max=int(it.max()),
                   constraint_active_steps=int(self.constraint_active_steps),
                   safe_stop_steps=int(self.safe_stop_steps),
                   sanitised_steps=int(self.sanitised_steps), cold_retries=int(self.cold_retries),
                   infeasible_steps=int(self.recovery.steps),
                   infeasible_entries=int(self.recovery.entries),
                   stall_releases=int(self.stall.releases), swerve_steps=int(self.swerve_steps))
        return out

    def step_info(self) -> dict:
        """This step's diagnostics (``run_episode`` puts them in ``info["controller"]``):
        ``infeasible`` (the recovery stop is on) and the rest floor's excess over the
        (untightened) constraint, > 0 where no plan that keeps the path satisfies it."""
        return {"infeasible": bool(self.recovery.active),
                "rest_floor_excess": float(self.recovery.last_excess)}
