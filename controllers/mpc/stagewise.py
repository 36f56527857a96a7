"""The MPC's NLP written stage by stage, for a structure-exploiting solver (fatrop).

The same optimal-control problem as :class:`controllers.mpc.model.MPCModel` (same
prediction model, constraints, objective and optimum), laid out as a multiple-shooting OCP
``[x_0, u_0, x_1, u_1, ..., x_N]`` whose constraints are, stage by stage, the gap-closing
dynamics and then the stage's path constraints: ``x_{k+1} = F(x_k, u_k)``. fatrop solves it
with a Riccati recursion over the stages instead of a sparse factorisation of the whole KKT
matrix (ipopt + MUMPS redoes its symbolic analysis on every call).

Everything the flat NLP couples across stages becomes a state:

==========  ====================================================================
state       meaning
==========  ====================================================================
v d h       speed (m/s), steering (rad), boom height (m): first-order actuators
psi ey epsi yaw since now (rad), lateral (m) and heading (rad) error to the path
a           the acceleration of the step that ended here (m/s^2): LTR_Lo's forcing
s           the LTR slack of the constraint at this point (>= 0), set by ``sc``
se          the path corridor's slack at this point (m, >= 0), set by ``sec``
pv pd ph    the previous step's commands: their rates are penalised
==========  ====================================================================

controls ``vc dc hc`` (speed, steering, boom commands), ``sc`` and ``sec`` (the next
point's slacks).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import boom_clearance as BC
from .model import BOOM_LAG_S, STEER_LAG_S, MPCModel

STATES = ("v", "d", "h", "psi", "ey", "epsi", "a", "s", "pv", "pd", "ph")
CONTROLS = ("vc", "dc", "hc", "sc")


def stage_variables(path_keeping: bool, boom_clearance: bool = False) -> tuple[tuple, tuple]:
    """(states, controls) of a stage: the corridor's slack ``se``/``sec`` (after the
    LTR slack) only with ``path_keeping``, the boom's roll lag ``bd`` (last) only with
    ``boom_clearance``."""
    states, controls = STATES, CONTROLS
    if path_keeping:
        states, controls = STATES[:8] + ("se",) + STATES[8:], CONTROLS + ("sec",)
    if boom_clearance:
        states = states + ("bd",)
    return states, controls


class StageLayout:
    """Named index sets of the interleaved vector ``[x_0, u_0, ..., x_N]``: ``slices[name]``
    holds the indices of one variable over its stages (states N + 1, controls N; the
    slack ``s`` over the constrained points 1..N), used like :class:`.model.Layout`."""

    def __init__(self, N: int, path_keeping: bool = False, boom_clearance: bool = False):
        self.states, self.controls = stage_variables(path_keeping, boom_clearance)
        nx, nu = len(self.states), len(self.controls)
        self.N, self.nx, self.nu = N, nx, nu
        self.size = (N + 1) * nx + N * nu
        start = np.arange(N + 1) * (nx + nu)
        self.state_index = {n: start + i for i, n in enumerate(self.states)}
        self.control_index = {n: start[:N] + nx + i for i, n in enumerate(self.controls)}
        self.slices = {**{n: self.state_index[n] for n in STATES[:6]},
                       "vc": self.control_index["vc"], "dc": self.control_index["dc"],
                       "hc": self.control_index["hc"], "s": self.state_index["s"][1:]}
        if path_keeping:
            self.slices["se"] = self.state_index["se"][1:]
        # the warm start's shift as one gather: each entry takes its next stage's value
        self._shift = np.arange(self.size)
        for idx in list(self.state_index.values()) + list(self.control_index.values()):
            self._shift[idx] = np.r_[idx[1:], idx[-1]]

    def stage(self, z, k: int):
        """(x_k, u_k) of the vector z as dicts of names (u_N is empty)."""
        x = {n: z[int(self.state_index[n][k])] for n in self.states}
        u = {n: z[int(self.control_index[n][k])] for n in self.controls} if k < self.N else {}
        return x, u

    def split(self, vec) -> dict:
        return {k: vec[idx] for k, idx in self.slices.items()}

    def shifted(self, z: np.ndarray) -> np.ndarray:
        """Every variable moved one stage ahead, its last value repeated (a warm start)."""
        return np.asarray(z)[self._shift]


class StagewiseMPCModel(MPCModel):
    """:class:`.model.MPCModel`'s problem, stage-wise (module docstring). Same attributes
    (``X``, ``P``, ``nlp``, bounds, ``predicted_ltr``, ``model_ltr_now``), plus
    ``structure``: the per-stage sizes fatrop's manual structure detection takes."""

    def _build(self) -> None:  # noqa: C901 - the OCP in one place, stage by stage
        N, w = self.N, self.weights
        X = StageLayout(N, self.path_keeping, self.boom_clearance)
        P = self._parameter_layout()
        self.X, self.P = X, P
        z, p = ca.SX.sym("z", X.size), ca.SX.sym("p", P.size)
        q = P.split(p)
        veh = tuple(q["veh"][i] for i in range(9))
        L = veh[5] + veh[6]
        g, lbg, ubg, equality, ng = [], [], [], [], []
        J, las, los = 0, [], []

        def add(e, lo, hi):
            g.append(e)
            lbg.append(lo)
            ubg.append(hi)
            equality.append(lo == hi)

        for k in range(N + 1):
            x, u = X.stage(z, k)
            if k < N:       # gap closing first (fatrop's order): x_{k+1} - F(x_k, u_k) = 0
                nxt, _ = X.stage(z, k + 1)
                f = self._dynamics(x, u, q, k, L)
                for n in X.states:
                    add(nxt[n] - f[n], 0.0, 0.0)
            n_before = len(g)
            if k == 0:      # the measured state; the auxiliary states start at zero
                x0 = dict(zip(("v", "d", "h", "ey", "epsi"), (q["x0"][i] for i in range(5))))
                x0["bd"] = q["boom"][1]
                for n in X.states:
                    add(x[n] - x0.get(n, 0.0), 0.0, 0.0)
            else:           # load transfer at this point, soft-constrained (as MPCModel)
                la, lo = self.ltr(x["v"], x["d"], x["h"], x["psi"], x["a"], q, veh)
                la, lo = la + q["bias"][0], lo + q["bias"][1]
                las.append(la)
                los.append(lo)
                rows = self.ltr_rows(la, lo, *self.tightening(q, x["v"]), x["s"])
                for i, e in enumerate(rows):     # 4 axis rows, then the 4 diagonal ones
                    add(e, -ca.inf, self.limit if i < 4 else self.diagonal_limit)
                J += (q["w_path"][0] * (x["ey"] ** 2 + 10.0 * x["epsi"] ** 2)
                      + w.slack * (x["s"] ** 2 + x["s"]))
                J += self._path_keeping_rows(k, x, q, veh, add)
                if self.boom_clearance:     # (MPCModel's rows, on the state bd)
                    for e in BC.clearance_rows(x["h"], veh[7], x["bd"], q,
                                               0.5 * self.mp.boom_width_m, x["s"]):
                        add(e, -ca.inf, 0.0)
            if k < N:
                J += self._input_constraints_and_cost(k, x, u, q, add)
            ng.append(len(g) - n_before)
        self._bounds(X)
        self.predicted_ltr = ca.Function("predicted_ltr", [z, p],
                                         [ca.vertcat(*las), ca.vertcat(*los)])
        self.model_ltr_now = self._model_ltr_now_function(q, veh, p)
        self.lbg, self.ubg = np.array(lbg, float), np.array(ubg, float)
        self.nlp = {"x": z, "p": p, "f": J, "g": ca.vertcat(*g)}
        self.equality = equality
        self.structure = {"nx": [X.nx] * (N + 1), "nu": [X.nu] * N + [0], "ng": ng, "N": N}

    def _path_keeping_rows(self, k, x, q, veh, add):
        """Point k's corridor rows and their cost, and at k = N the terminal set (as
        MPCModel, ``path_keeping`` only; 0 and no rows without it)."""
        if not self.path_keeping:
            return 0
        for e in self.corridor_constraints(x["ey"], x["se"], q["corridor"][k - 1]):
            add(e, -ca.inf, 0.0)
        if k == self.N:
            rows = self.terminal_constraints(x["v"], x["h"], x["psi"], x["s"], q, veh)
            for i, e in enumerate(rows):
                add(e, -ca.inf, self.limit if i < 4 else self.diagonal_limit)
            for e in self.terminal_corridor(x["ey"], x["epsi"], x["se"], q):
                add(e, -ca.inf, 0.0)
        return self.weights.corridor * (x["se"] ** 2 + x["se"])

    def _input_constraints_and_cost(self, k, x, u, q, add):
        """Stage k's actuator rate limits (MPCModel's (x_{k+1} - x_k) / dt: the same
        numbers) and its input cost, the rates against the previous commands' states."""
        m, w = self.mp, self.weights
        vdot = (u["vc"] - x["v"]) / m.drive_time_constant_s
        add((u["dc"] - x["d"]) / STEER_LAG_S, -m.steer_rate_radps, m.steer_rate_radps)
        add((u["hc"] - x["h"]) / BOOM_LAG_S, -m.boom_lift_rate_mps, m.boom_lift_rate_mps)
        add(vdot, -m.brake_decel_max_mps2, m.drive_accel_max_mps2)
        J = (w.speed * (u["vc"] - q["v_ref"][k]) ** 2
             + w.steer * (u["dc"] - q["d_ref"][k]) ** 2
             + w.boom * (u["hc"] - q["h_ref"][k]) ** 2)
        if k > 0:
            J += w.rate * ((u["vc"] - x["pv"]) ** 2 + 10.0 * (u["dc"] - x["pd"]) ** 2
                           + (u["hc"] - x["ph"]) ** 2)
        return J

    def _dynamics(self, x, u, q, k, L):
        """F(x_k, u_k) by state name (explicit Euler, as MPCModel)."""
        dt, tau_v, kappa = self.dt, self.mp.drive_time_constant_s, q["kappa"][k]
        vdot = (u["vc"] - x["v"]) / tau_v
        yaw_rate = self._path_yaw_rate(q, x["v"], x["d"], L)
        psi_next = x["psi"] + dt * yaw_rate
        bd = (BC.lag_step(ca, x["bd"], self.bank_roll(q, x["psi"]),
                          self.bank_roll(q, psi_next), dt) if "bd" in x else None)
        return {"bd": bd,"v": x["v"] + dt * vdot,
                "d": x["d"] + dt * (u["dc"] - x["d"]) / STEER_LAG_S,
                "h": x["h"] + dt * (u["hc"] - x["h"]) / BOOM_LAG_S,
                "psi": psi_next,
                "ey": x["ey"] + dt * x["v"] * ca.sin(x["epsi"]),
                "epsi": x["epsi"] + dt * (yaw_rate - x["v"] * kappa),
                "a": vdot, "s": u["sc"], "se": u.get("sec"),
                "pv": u["vc"], "pd": u["dc"], "ph": u["hc"]}

    def _bounds(self, X: StageLayout) -> None:
        m = self.mp
        lb, ub = np.full(X.size, -np.inf), np.full(X.size, np.inf)
        box = {"v": (0.0, m.speed_max_mps), "d": (-m.steer_max_rad, m.steer_max_rad),
               "h": (m.boom_height_min_m, m.boom_height_max_m), "s": (0.0, np.inf),
               "se": (0.0, np.inf)}
        box.update(vc=box["v"], dc=box["d"], hc=box["h"], sc=box["s"], sec=box["se"])
        for name, (lo, hi) in box.items():
            idx = X.state_index.get(name, X.control_index.get(name))
            if idx is not None:         # (se, sec: with path keeping only)
                lb[idx], ub[idx] = lo, hi
        self.lbz, self.ubz = lb, ub
