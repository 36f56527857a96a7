"""CasADi MPC on speed, steering and boom height with soft |LTR| constraints (first version).

Prediction model (built once, parameters per step), written with the estimator's
backend-agnostic equations (``estimator.models`` with ``casadi``):

* kinematic bicycle for the motion: psi' = v tan(delta) / L;
* actuators: v' = (v_cmd - v)/tau_v, delta' = clip-free first order with the steering
  rate bounded as a constraint, h' = (h_cmd - h)/tau_h;
* LTR_La: quasi-static roll (``roll_static_phi`` on the forcing v psi' cos a_r + g sin a_r)
  and ``roll_normal_forces``; LTR_Lo: steady-state pitch on the forcing -v' + g sin a_p and
  ``pitch_normal_forces`` (corrected arm); H follows the boom height linearly around the
  current point (dH/dh from the calibrated maps).

Objective: change the reference commands (the driver's; in safety-filter mode,
``wrap=controller``, that controller's action) as little as possible, penalise input
rates; soft constraints |LTR| <= limit - s with s >= 0 penalised (do-mpc style), so the
problem is always feasible. With the constraints inactive the optimum is the reference. Solver: ipopt, warm-started from the shifted
previous solution. On failure: the shifted previous plan, then a safe stop; counted.

First version (issue 5): no path-following objective, no tune-mpc yet.
"""

from __future__ import annotations


import casadi as ca
import numpy as np

from estimator import models as M

from .base import TimedController



class MPCController(TimedController):
    """Receding-horizon preventer. ``MPCController(env, horizon_s=2.0, dt_s=0.1)``."""

    def __init__(self, env, horizon_s: float = 2.0, dt_s: float = 0.1, margin: float = 0.1,
                 w_speed: float = 1.0, w_steer: float = 20.0, w_boom: float = 0.5,
                 w_rate: float = 0.5, w_slack: float = 1e4, max_iter: int = 200,
                 wrap=None):
        super().__init__(env)
        self.wrap = wrap         # safety-filter mode: filter this controller's action
        u = env.unwrapped
        m = u.sim.mp if u.sim is not None else u.cfg.machine
        self.mp = m
        self.limit = u.cfg.cost.ltr_limit - margin
        self.N = int(round(horizon_s / dt_s))
        self.dt = dt_s
        self.w = dict(speed=w_speed, steer=w_steer, boom=w_boom, rate=w_rate, slack=w_slack)
        self._idx = {n: i for i, n in enumerate(u.obs_names)}
        self._build(max_iter)
        self._warm = None
        self.last_status = ""
        self._iters: list[int] = []

    # ---- the optimisation problem, built once ---------------------------------------------
    def _build(self, max_iter: int) -> None:
        m, N, dt = self.mp, self.N, self.dt
        v = ca.SX.sym("v", N + 1)
        d = ca.SX.sym("d", N + 1)
        h = ca.SX.sym("h", N + 1)
        vc = ca.SX.sym("vc", N)
        dc = ca.SX.sym("dc", N)
        hc = ca.SX.sym("hc", N)
        s = ca.SX.sym("s", N)
        # parameters: initial state, driver's intent, bank angles, vehicle parameters
        P = ca.SX.sym("P", 16)
        v0, d0, h0, v_ref, d_ref, h_ref, a_r, a_p = (P[i] for i in range(8))
        mass, H0, dHdh, k_r, k_p, Lf, Lr, T = (P[i] for i in range(8, 16))
        tau_v, tau_d, tau_h = m.drive_time_constant_s, 0.15, 0.3
        g, lbg, ubg = [], [], []
        g += [v[0] - v0, d[0] - d0, h[0] - h0]
        lbg += [0, 0, 0]
        ubg += [0, 0, 0]
        J = 0
        for k in range(N):
            vdot = (vc[k] - v[k]) / tau_v
            g += [v[k + 1] - (v[k] + dt * vdot),
                  d[k + 1] - (d[k] + dt * (dc[k] - d[k]) / tau_d),
                  h[k + 1] - (h[k] + dt * (hc[k] - h[k]) / tau_h)]
            lbg += [0, 0, 0]
            ubg += [0, 0, 0]
            # actuator rate limits
            g += [(d[k + 1] - d[k]) / dt, (h[k + 1] - h[k]) / dt, vdot]
            lbg += [-m.steer_rate_radps, -m.boom_lift_rate_mps, -m.brake_decel_max_mps2]
            ubg += [m.steer_rate_radps, m.boom_lift_rate_mps, m.drive_accel_max_mps2]
            # load transfer at the end of the step (the estimator's equations, CasADi)
            vv, dd, hh = v[k + 1], d[k + 1], h[k + 1]
            H = H0 + dHdh * (hh - h0)
            r = vv * ca.tan(dd) / (Lf + Lr)
            forcing = vv * r * ca.cos(a_r) + M.G * ca.sin(a_r)
            # small-angle roll (iterations=0: the Newton steps of the estimator can leave
            # the domain while the optimiser explores large v delta; in the feasible region
            # |phi| < 0.3 rad and the difference to the full solution is < 1 % of LTR)
            phi = M.roll_static_phi(ca, forcing, r, a_r, H, mass, k_r, iterations=0)
            tot, diff = M.roll_normal_forces(ca, phi, 0, 0, vv, r, a_r, H, mass, k_r, 0.0,
                                             1.0, 1.0, 1.0, T / 2, T / 2)
            la = diff / tot
            phip = M.pitch_static_phi(ca, -vdot + M.G * ca.sin(a_p), r, a_p, H, mass, k_p,
                                      iterations=0)
            totp, rmf = M.pitch_normal_forces(ca, phip, r, a_p, H, mass, k_p, 1.0, 1.0, Lf, Lr)
            lo = -rmf / totp
            # soft constraints |LTR| <= limit + s, s >= 0
            g += [la - s[k], -la - s[k], lo - s[k], -lo - s[k]]
            lbg += [-ca.inf] * 4
            ubg += [self.limit] * 4
            w = self.w
            # minimal change of the reference commands (the driver's, or the wrapped
            # controller's): with the constraints inactive the optimum is the reference
            J += (w["speed"] * (vc[k] - v_ref) ** 2 + w["steer"] * (dc[k] - d_ref) ** 2
                  + w["boom"] * (hc[k] - h_ref) ** 2 + w["slack"] * (s[k] ** 2 + s[k]))
            if k > 0:
                J += w["rate"] * ((vc[k] - vc[k - 1]) ** 2 + 10 * (dc[k] - dc[k - 1]) ** 2
                                  + (hc[k] - hc[k - 1]) ** 2)
        z = ca.vertcat(v, d, h, vc, dc, hc, s)
        self._nz = z.shape[0]
        lb = np.concatenate([np.full(N + 1, 0.0), np.full(N + 1, -m.steer_max_rad),
                             np.full(N + 1, m.boom_height_min_m), np.full(N, 0.0),
                             np.full(N, -m.steer_max_rad), np.full(N, m.boom_height_min_m),
                             np.zeros(N)])
        ub = np.concatenate([np.full(N + 1, m.speed_max_mps), np.full(N + 1, m.steer_max_rad),
                             np.full(N + 1, m.boom_height_max_m), np.full(N, m.speed_max_mps),
                             np.full(N, m.steer_max_rad), np.full(N, m.boom_height_max_m),
                             np.full(N, np.inf)])
        self._lbz, self._ubz = lb, ub
        self._lbg, self._ubg = np.array(lbg, float), np.array(ubg, float)
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.max_iter": max_iter,
                "ipopt.sb": "yes", "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": 1e-3, "ipopt.tol": 1e-5}
        self._solver = ca.nlpsol("mpc", "ipopt", {"x": z, "p": P, "f": J, "g": ca.vertcat(*g)},
                                 opts)

    # ---- per step -------------------------------------------------------------------------
    def reset(self, *, seed=None, env_info=None) -> None:
        super().reset(seed=seed, env_info=env_info)
        if self.wrap is not None:
            self.wrap.reset(seed=seed, env_info=env_info)
        self._iters = []
        self._warm = None
        self.last_status = ""

    def _reference(self, obs, info) -> np.ndarray:
        """The command to follow, absolute and normalised: the driver's, or in safety-filter
        mode the wrapped controller's (converted from residual if needed)."""
        driver = np.asarray(info["driver_action"], dtype=float)
        if self.wrap is None:
            return driver
        a = np.asarray(self.wrap.act(obs, info), dtype=float)
        if self.env.unwrapped.action_mode == "residual":
            a = a + driver
        return np.clip(a, -1.0, 1.0)

    def _params(self, obs, info):
        env = self.env.unwrapped
        ix, m = self._idx, self.mp
        driver = self._reference(obs, info)
        v_max = env.cfg.speed_max_kmh / 3.6
        v_ref = (driver[0] + 1) * 0.5 * v_max
        d_ref = driver[1] * m.steer_max_rad
        h_ref = m.boom_height_min_m + (driver[2] + 1) * 0.5 * (m.boom_height_max_m - m.boom_height_min_m)
        fill, x = float(obs[ix["tank_fill"]]), float(obs[ix["cylinder_output_m"]])
        p = env.estimator.vehicle_params(fill, x)
        h_now = m.boom_height_from_cylinder_m(x)
        x2 = m.cylinder_output_m(min(m.boom_height_max_m, h_now + 0.1)) if h_now < 3.0 else x
        p2 = env.estimator.vehicle_params(fill, x2)
        dh = m.boom_height_from_cylinder_m(x2) - h_now
        dHdh = (p2.H - p.H) / dh if dh > 1e-6 else 0.0
        # measured initial state, inside the bounds (sensor noise can put it a hair outside)
        v0 = min(max(0.0, float(obs[ix["speed_mps"]])), m.speed_max_mps)
        d0 = min(max(float(obs[ix["steer_rad"]]), -m.steer_max_rad), m.steer_max_rad)
        h_now = min(max(h_now, m.boom_height_min_m), m.boom_height_max_m)
        return np.array([v0, d0, h_now, v_ref, d_ref, h_ref,
                         float(obs[ix["roll_rad"]]), float(obs[ix["pitch_rad"]]), p.m, p.H, dHdh,
                         p.k_r, p.k_p, p.L_f, p.L_r, p.T_l + p.T_r]), v_max

    def _act(self, obs, info):
        env = self.env.unwrapped
        P, v_max = self._params(obs, info)
        N = self.N
        if self._warm is None:
            z0 = np.concatenate([np.full(N + 1, P[0]), np.full(N + 1, P[1]),
                                 np.full(N + 1, P[2]), np.full(N, P[3]), np.full(N, P[4]),
                                 np.full(N, P[5]), np.zeros(N)])
            lam = {}
        else:
            z0, lam = self._warm
        z0 = np.clip(z0, self._lbz, self._ubz)
        try:
            sol = self._solver(x0=z0, p=P, lbx=self._lbz, ubx=self._ubz, lbg=self._lbg,
                               ubg=self._ubg, **lam)
            stats = self._solver.stats()
            self.last_status = stats.get("return_status", "")
            self._iters.append(int(stats.get("iter_count", 0)))
            ok = stats.get("success", False) or self.last_status in (
                "Solve_Succeeded", "Solved_To_Acceptable_Level")
            z = np.asarray(sol["x"]).ravel()
            if not ok or not np.all(np.isfinite(z)):
                raise RuntimeError(self.last_status or "solver failed")
            self._warm = (self._shift(z), {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]})
        except Exception:  # never out of act(): fall back, count it
            self.fallbacks += 1
            if self._warm is not None:
                z = self._warm[0]
                self._warm = (self._shift(z), {})
            else:
                z = None
        m = self.mp
        if z is None:          # safe stop with the driver's steering
            vc, dc, hc = 0.0, P[4], P[2]
        else:
            off = 3 * (N + 1)
            vc, dc, hc = z[off], z[off + N], z[off + 2 * N]
        a = np.array([2 * vc / v_max - 1, dc / m.steer_max_rad,
                      2 * (hc - m.boom_height_min_m) / (m.boom_height_max_m - m.boom_height_min_m) - 1])
        a = np.clip(a, -1, 1)
        if env.action_mode == "residual":
            return a - np.asarray(info["driver_action"], dtype=float)
        return a

    def stats(self) -> dict:
        out = super().stats()
        it = np.asarray(self._iters) if self._iters else np.zeros(1)
        out.update(iter_p50=float(np.percentile(it, 50)), iter_max=int(it.max()))
        return out

    def _shift(self, z: np.ndarray) -> np.ndarray:
        N = self.N
        parts = np.split(z, np.cumsum([N + 1] * 3 + [N] * 3))
        out = []
        for q in parts:
            if len(q):
                out.append(np.r_[q[1:], q[-1]])
        return np.concatenate(out)
