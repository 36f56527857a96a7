"""The MPC's prediction model and NLP.

Prediction model (built once; everything that changes per step is a parameter), written
with the estimator's backend-agnostic equations (``estimator.models`` evaluated on CasADi
symbols, never copied):

* motion: kinematic bicycle psi' = v tan(delta) / L, with the path errors to the planned
  path e_psi' = psi' - v kappa_ref(s), e_y' = v sin(e_psi) (kappa_ref previewed along the
  path, ``env.path_preview``);
* actuators: first-order speed, steering and boom loops (time constants of the machine),
  with the steering rate, boom rate and acceleration/braking bounded as constraints;
* terrain preview without a map: the bank angles rotate with the predicted yaw on a
  locally planar slope (``models.bank_after_yaw``), so a turn off the fall line is seen
  becoming a side slope;
* LTR_La: quasi-static roll (``roll_static_phi`` on the forcing v psi' cos a_r + g sin a_r)
  and ``roll_normal_forces``; LTR_Lo: quasi-static pitch on -v' + g sin a_p and
  ``pitch_normal_forces`` (corrected arm). H(x) follows the boom height linearly around
  the current point (dH/dh from the calibrated maps), the tank load is the estimator's
  current one.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from estimator import models as M

from . import boom_clearance as BC
from .roughness import SPEED_SOFTENING_MPS

# First-order lags of the actuators in the prediction (assumptions, fitted by eye to the
# simulator's step responses: the steering is rate limited at steer_rate_radps and held by
# an 8 Hz PD, ~0.15 s to 63 %; the boom lift servo reaches 63 % of a small step in ~0.3 s).
# The speed loop uses the machine's own drive_time_constant_s.
STEER_LAG_S = 0.15
BOOM_LAG_S = 0.3
# the travel over which a heading error at the horizon's end is projected (the steering,
# rate limited at 20 deg/s, takes ~1 s to turn a 0.3 rad error away: 3 m at 3 m/s)
TERMINAL_HEADING_M = 3.0


@dataclass(frozen=True)
class MPCWeights:
    """Objective weights (SI units: m/s, rad, m)."""

    speed: float = 1.0       # (v_cmd - v_intent)^2: productivity
    steer: float = 20.0      # (delta_cmd - delta_ref)^2: the driver's steering intent
    boom: float = 0.5        # (h_cmd - h_plan)^2
    path: float = 0.5        # e_y^2 + 10 e_psi^2
    rate: float = 0.5        # input rates (steering x 10)
    slack: float = 1e4       # LTR slack s + s^2
    corridor: float = 300.0  # path-corridor slack e + e^2 [m]: leaving the tramline costs
    #                          more than slowing down (a 4 m/s slower bend costs ~16 a step)


class Layout:
    """Named slices of a flat CasADi vector."""

    def __init__(self, **sizes: int):
        self.slices, i = {}, 0
        for name, n in sizes.items():
            self.slices[name] = slice(i, i + n)
            i += n
        self.size = i
        # the warm start's shift as one gather: each entry takes its next step's value
        self._shift = np.arange(i)
        for sl in self.slices.values():
            idx = np.arange(sl.start, sl.stop)
            self._shift[idx] = np.r_[idx[1:], idx[-1]]

    def split(self, vec) -> dict:
        return {k: vec[s] for k, s in self.slices.items()}

    def shifted(self, z: np.ndarray) -> np.ndarray:
        """Every slice moved one step ahead, its last value repeated (a warm start)."""
        return np.asarray(z)[self._shift]


class MPCModel:
    """The NLP of one MPC configuration: decision layout ``X`` (states v, d, h, psi, e_y,
    e_psi over N + 1 points; commands vc, dc, hc and LTR slack s over N), parameter layout
    ``P`` (x0, references, curvature, bank, vehicle, weights, bias, tightening,
    roughness), the
    constraint bounds ``lbg``/``ubg``, the box ``lbz``/``ubz``, ``nlp`` for ``nlpsol`` and
    the functions ``predicted_ltr(z, p)`` and ``model_ltr_now(v, d, h, vdot, p)``."""

    def __init__(self, machine, N: int, dt: float, weights: MPCWeights, limit: float,
                 diagonal_limit: float, terrain_preview: bool = True,
                 path_keeping: bool = False, boom_clearance: bool = False):
        self.mp, self.N, self.dt, self.weights = machine, N, dt, weights
        self.limit, self.diagonal_limit = limit, diagonal_limit
        self.terrain_preview, self.path_keeping = terrain_preview, path_keeping
        self.boom_clearance = boom_clearance
        self._build()

    def _build(self) -> None:  # noqa: C901 - the NLP in one place, in the order it is read
        # (the allowed exception to the package's 60-line rule, tests/test_layout.py: the
        # constraints and the objective of one stage are easiest to check side by side)
        m, N, dt = self.mp, self.N, self.dt
        corridor_slack = {"se": N} if self.path_keeping else {}
        X = Layout(v=N + 1, d=N + 1, h=N + 1, psi=N + 1, ey=N + 1, epsi=N + 1,
                   vc=N, dc=N, hc=N, s=N, **corridor_slack)
        P = self._parameter_layout()
        self.X, self.P = X, P
        z, p = ca.SX.sym("z", X.size), ca.SX.sym("p", P.size)
        x, q = X.split(z), P.split(p)
        mass, H0, dHdh, k_r, k_p, Lf, Lr, h0, T = (q["veh"][i] for i in range(9))
        L = Lf + Lr
        tau_v, tau_d, tau_h = m.drive_time_constant_s, STEER_LAG_S, BOOM_LAG_S
        w = self.weights
        g, lbg, ubg = [], [], []

        def eq(e):
            g.append(e)
            lbg.append(0.0)
            ubg.append(0.0)

        for i, name in enumerate(("v", "d", "h", "ey", "epsi")):
            eq(x[name][0] - q["x0"][i])
        eq(x["psi"][0])
        J = 0
        las, los = [], []
        lag = q["boom"][1]             # the boom's roll lag (.boom_clearance), an expression
        for k in range(N):
            v, d = x["v"][k], x["d"][k]
            vdot = (x["vc"][k] - v) / tau_v
            yaw_rate = self._path_yaw_rate(q, v, d, L)
            eq(x["v"][k + 1] - (v + dt * vdot))
            eq(x["d"][k + 1] - (d + dt * (x["dc"][k] - d) / tau_d))
            eq(x["h"][k + 1] - (x["h"][k] + dt * (x["hc"][k] - x["h"][k]) / tau_h))
            eq(x["psi"][k + 1] - (x["psi"][k] + dt * yaw_rate))
            eq(x["epsi"][k + 1] - (x["epsi"][k] + dt * (yaw_rate - v * q["kappa"][k])))
            eq(x["ey"][k + 1] - (x["ey"][k] + dt * v * ca.sin(x["epsi"][k])))
            # actuator rate limits
            g += [(x["d"][k + 1] - d) / dt, (x["h"][k + 1] - x["h"][k]) / dt, vdot]
            lbg += [-m.steer_rate_radps, -m.boom_lift_rate_mps, -m.brake_decel_max_mps2]
            ubg += [m.steer_rate_radps, m.boom_lift_rate_mps, m.drive_accel_max_mps2]
            # load transfer at the end of the step, soft-constrained
            la, lo = self.ltr(x["v"][k + 1], x["d"][k + 1], x["h"][k + 1], x["psi"][k + 1],
                               vdot, q, (mass, H0, dHdh, k_r, k_p, Lf, Lr, h0, T))
            # offset-free MPC: the estimator's LTR minus the model's, held over the horizon
            la, lo = la + q["bias"][0], lo + q["bias"][1]
            las.append(la)
            los.append(lo)
            s = x["s"][k]
            # constraint tightening by the observed spread of the model error (tube-style)
            # plus the ground's roughness times the predicted speed (.roughness)
            g += self.ltr_rows(la, lo, *self.tightening(q, x["v"][k + 1]), s)
            lbg += [-ca.inf] * 8
            ubg += [self.limit] * 4 + [self.diagonal_limit] * 4
            if self.boom_clearance:     # the lower tip above the ground (.boom_clearance)
                lag = BC.lag_step(ca, lag, self.bank_roll(q, x["psi"][k]),
                                  self.bank_roll(q, x["psi"][k + 1]), dt)
                g += BC.clearance_rows(x["h"][k + 1], h0, lag, q, 0.5 * m.boom_width_m, s)
                lbg += [-ca.inf] * 2
                ubg += [0.0] * 2
            if self.path_keeping:   # the path corridor |e_y| <= half-width + se, soft
                g += self.corridor_constraints(x["ey"][k + 1], x["se"][k], q["corridor"][k])
                lbg += [-ca.inf] * 2
                ubg += [0.0] * 2
                J += w.corridor * (x["se"][k] ** 2 + x["se"][k])
            J += (w.speed * (x["vc"][k] - q["v_ref"][k]) ** 2
                  + w.steer * (x["dc"][k] - q["d_ref"][k]) ** 2
                  + w.boom * (x["hc"][k] - q["h_ref"][k]) ** 2
                  + q["w_path"][0] * (x["ey"][k + 1] ** 2 + 10.0 * x["epsi"][k + 1] ** 2)
                  + w.slack * (s ** 2 + s))
            if k > 0:
                J += w.rate * ((x["vc"][k] - x["vc"][k - 1]) ** 2
                               + 10.0 * (x["dc"][k] - x["dc"][k - 1]) ** 2
                               + (x["hc"][k] - x["hc"][k - 1]) ** 2)
        if self.path_keeping:
            rows = self.terminal_constraints(x["v"][N], x["h"][N], x["psi"][N], x["s"][N - 1],
                                             q, (mass, H0, dHdh, k_r, k_p, Lf, Lr, h0, T))
            rows += self.terminal_corridor(x["ey"][N], x["epsi"][N], x["se"][N - 1], q)
            g += rows
            lbg += [-ca.inf] * len(rows)
            ubg += [self.limit] * 4 + [self.diagonal_limit] * 4 + [0.0] * 2
        self._bounds(X)
        # the predicted load transfer of a plan (diagnostics, tests)
        self.predicted_ltr = ca.Function("predicted_ltr", [z, p],
                                         [ca.vertcat(*las), ca.vertcat(*los)])
        self.model_ltr_now = self._model_ltr_now_function(
            q, (mass, H0, dHdh, k_r, k_p, Lf, Lr, h0, T), p)
        self.lbg, self.ubg = np.array(lbg, float), np.array(ubg, float)
        self.nlp = {"x": z, "p": p, "f": J, "g": ca.vertcat(*g)}

    def initial_guess(self, P) -> np.ndarray:
        """A cold start: the measured state held, the references as the commands."""
        X, q = self.X, self.P.split(P)
        z = np.zeros(X.size)
        for i, name in enumerate(("v", "d", "h", "ey", "epsi")):
            z[X.slices[name]] = q["x0"][i]
        z[X.slices["vc"]], z[X.slices["dc"]] = q["v_ref"], q["d_ref"]
        z[X.slices["hc"]] = q["h_ref"]
        return z

    def _parameter_layout(self) -> Layout:
        N = self.N
        return Layout(x0=5, v_ref=N, d_ref=N, h_ref=N, kappa=N, bank=2, veh=9, w_path=1,
                      bias=2, tighten=4, rough=2, corridor=N, kappa_term=1, boom=3, yaw_gain=1)

    def bank_roll(self, q, psi):
        """The ground's roll under the machine after yawing by psi (the terrain preview;
        held without it)."""
        if not self.terrain_preview:
            return q["bank"][0]
        return M.bank_after_yaw(ca, q["bank"][0], q["bank"][1], psi)[0]

    @classmethod
    def terminal_corridor(cls, ey, epsi, se, q) -> list:
        """The terminal corridor: the lateral error the end point's heading error makes
        over TERMINAL_HEADING_M more of travel, ``e_y + D sin(e_psi)``, within the corridor
        (soft, the last point's ``se``): a plan may not end pointing off the path. A
        distance, not ``v T``: with ``v T`` stopping cancelled the term, and the MPC
        parked 2.3 m off the path in a U-turn rather than steer back."""
        return cls.corridor_constraints(ey + TERMINAL_HEADING_M * ca.sin(epsi), se,
                                        q["corridor"][-1])

    def terminal_constraints(self, v, h, psi, s, q, veh) -> list:
        """The terminal set: at the horizon's end the machine must be able to take the
        sharpest bend of the path just beyond it (``q["kappa_term"]``, signed, over the
        braking distance) at its terminal speed on the path's own steering, within the
        same |LTR| limits (rows ``<= limit`` x 4, then ``<= diagonal_limit`` x 4, soft by
        the last point's slack ``s``). Without it a plan entered a 7 m bend at 6.9 m/s
        under-steering inside the 3 s horizon and left the consequence beyond it."""
        L = veh[5] + veh[6]
        d_path = ca.atan(L * q["kappa_term"][0])
        la, lo = self.ltr(v, d_path, h, psi, 0.0, q, veh)
        la, lo = la + q["bias"][0], lo + q["bias"][1]
        return self.ltr_rows(la, lo, *self.tightening(q, v), s)

    @staticmethod
    def ltr_rows(la, lo, t_la, t_lo, t_sum, t_diff, s) -> list:
        """The soft |LTR| rows at a point: |LTR_La|, |LTR_Lo| + tightening <= ``limit`` + s
        (4 rows), then the diagonal: one wheel lifts when |LTR_La| + |LTR_Lo| reaches 1
        (F_wheel ~ F/4 (1 +- la +- lo) on a rigid four-wheel machine), 4 sign combinations
        <= ``diagonal_limit`` + s, each tightened by its own error's spread (``t_sum`` for
        +-(la + lo), ``t_diff`` for +-(la - lo); :mod:`.feedback`, decision 85)."""
        return ([la + t_la - s, -la + t_la - s, lo + t_lo - s, -lo + t_lo - s]
                + [la + lo + t_sum - s, la - lo + t_diff - s, -la + lo + t_diff - s,
                   -la - lo + t_sum - s])

    @staticmethod
    def corridor_constraints(ey, se, half_width) -> list:
        """The soft path corridor |e_y| <= ``half_width`` + se as two ``<= 0`` rows: a
        sprayer that leaves its tramline drives over the crop (issue 16.4), so where the
        LTR constraint binds the plan slows down rather than widening the bend."""
        return [ey - half_width - se, -ey - half_width - se]

    @staticmethod
    def tightening(q, v):
        """(t_la, t_lo, t_sum, t_diff) at a predicted point of speed v: the offset's spread
        (per axis and per diagonal row, :mod:`.feedback`) plus the roughness term,
        ``q["rough"]`` (GAIN x R, :mod:`.roughness`) times v sqrt(v + 0.05): 0 at rest,
        with a finite curvature there; the diagonal rows take both axes' roughness."""
        speed_term = v * ca.sqrt(v + SPEED_SOFTENING_MPS)
        r_la, r_lo = q["rough"][0] * speed_term, q["rough"][1] * speed_term
        r_diagonal, t = r_la + r_lo, q["tighten"]
        return t[0] + r_la, t[1] + r_lo, t[2] + r_diagonal, t[3] + r_diagonal

    def _path_yaw_rate(self, q, v, d, L):
        """The yaw rate the path geometry is predicted with (psi, e_psi): kinematic, times
        the measured ratio ``q["yaw_gain"]`` with ``path_keeping`` (:mod:`.path_keeping`:
        the machine turns less than the kinematic bicycle on soft ground and at speed, and
        a plan that ignores it drifts out of the bend). The LTR keeps the kinematic rate
        (it over-estimates the load transfer where the machine under-steers: safe)."""
        r = M.kinematic_yaw_rate(ca, v, d, L)
        return r * q["yaw_gain"][0] if self.path_keeping else r

    def _model_ltr_now_function(self, q, veh, p) -> ca.Function:
        """The model's LTR at the current state (no bias): the disturbance estimate."""
        v_, d_, h_, a_ = (ca.SX.sym(n) for n in ("v", "d", "h", "a"))
        la0, lo0 = self.ltr(v_, d_, h_, 0.0, a_, q, veh)
        return ca.Function("model_ltr_now", [v_, d_, h_, a_, p], [la0, lo0])

    def ltr(self, v, d, h, psi, vdot, q, veh):
        """(LTR_La, LTR_Lo) predicted by the estimator's quasi-static equations."""
        mass, H0, dHdh, k_r, k_p, Lf, Lr, h0, T = veh
        a_r0, a_p0 = q["bank"][0], q["bank"][1]
        if self.terrain_preview:
            a_r, a_p = M.bank_after_yaw(ca, a_r0, a_p0, psi)
        else:
            a_r, a_p = a_r0, a_p0
        H = H0 + dHdh * (h - h0)
        r = M.kinematic_yaw_rate(ca, v, d, Lf + Lr)
        forcing = M.roll_forcing(ca, v, 0.0, r, 0.0, 0.0, a_r)
        # small-angle statics (iterations=0): the estimator's Newton steps can leave the
        # domain while the optimiser explores large v*delta. It reads low where phi is
        # large: at rest on a 30 % cross slope (phi 0.29 rad) 0.494 against the full
        # solution's 0.517 of LTR_La (-4 %; tests/test_speed_profile.py), which the
        # one-sided offset (.feedback) makes up from the estimator at the current state
        phi = M.roll_static_phi(ca, forcing, r, a_r, H, mass, k_r, iterations=0)
        tot, diff = M.roll_normal_forces(ca, phi, 0, 0, v, r, a_r, H, mass, k_r, 0.0,
                                         1.0, 1.0, 1.0, 0.5 * T, 0.5 * T)
        phip = M.pitch_static_phi(ca, M.pitch_forcing(ca, vdot, a_p), r, a_p, H, mass, k_p,
                                  iterations=0)
        totp, rmf = M.pitch_normal_forces(ca, phip, r, a_p, H, mass, k_p, 1.0, 1.0, Lf, Lr)
        return M.ltr_lateral(tot, diff), M.ltr_longitudinal(totp, rmf)

    def _bounds(self, X: Layout) -> None:
        m = self.mp
        lb, ub = np.empty(X.size), np.empty(X.size)
        box = {"v": (0.0, m.speed_max_mps), "d": (-m.steer_max_rad, m.steer_max_rad),
               "h": (m.boom_height_min_m, m.boom_height_max_m), "psi": (-np.inf, np.inf),
               "ey": (-np.inf, np.inf), "epsi": (-np.inf, np.inf)}
        box.update(vc=box["v"], dc=box["d"], hc=box["h"], s=(0.0, np.inf), se=(0.0, np.inf))
        for k, sl in X.slices.items():
            lb[sl], ub[sl] = box[k]
        self.lbz, self.ubz = lb, ub
