"""The estimator's prediction (DESIGN §4): the yaw and roll models run ``horizon_s`` ahead
from the current state, inputs held (default) or extrapolated; max |LTR| and the time to
the limit. A mixin of :class:`~estimator.ltr.LTREstimator` (its observer state)."""

from __future__ import annotations

import math

from . import models as M
from .params import VehicleParams

U_MIN = 1.0                 # [m/s] observer and prediction frozen below this speed
STEER_LIMIT_RAD = 0.7       # [rad] bound of the extrapolated steering (prediction)


def clip_ltr(v: float) -> float:
    """LTR is physically within [-1, 1] (one side fully unloaded); the model's value is
    clipped there (beyond +-1 the model's wheel would pull on the ground)."""
    if v != v:      # NaN guard: never propagate
        return 0.0
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


class PredictionMixin:
    """``_predict`` of :class:`~estimator.ltr.LTREstimator`."""

    def _predict(self, z, p: VehicleParams, alpha_r, alpha_p, la0, lo0,
                 step_s: float = 0.1) -> tuple[float, float]:
        """Run the yaw and roll models ``horizon_s`` ahead with speed, steering, bank and
        implement held (DESIGN §4); returns (max |LTR| over the horizon, time to the limit)."""
        u = z["speed_mps"]
        lo = abs(lo0)
        worst = max(abs(la0), lo)
        if worst >= self.ltr_limit:
            return worst, 0.0
        if abs(u) < U_MIN or u < 0:
            return worst, math.inf
        delta = z["steer_rad"]
        r, beta = self._r_hat, self._beta
        phi, phi_d = self._phi, self._phi_d
        Cf, Cr = self._split(self._C, p)
        n = int(round(self.horizon_s / step_s))
        sub = self._prediction_substeps(p, u, Cf, Cr, step_s)
        h = step_s / sub
        prev_t, prev_v = 0.0, worst
        t_hit = math.inf
        seed = self.variant == "seed"
        extrapolate = self.inputs == "extrapolate"
        u_d = self._u_d if extrapolate else 0.0
        d_d = self._steer_d if extrapolate else 0.0
        u0, delta0 = u, delta
        for i in range(1, n + 1):
            if extrapolate:
                tt = (i - 0.5) * step_s
                u = max(U_MIN, u0 + u_d * tt)
                delta = min(STEER_LIMIT_RAD, max(-STEER_LIMIT_RAD, delta0 + d_d * tt))
            for _ in range(sub):
                psi_dd, beta_d = M.yaw_model(math, u, r, beta, delta, Cf, Cr, p.m, p.L_f,
                                             p.L_r, p.I_z, alpha_r)
                if seed:
                    phi_dd = M.roll_accel(math, phi, phi_d, u, 0.0, r, beta, beta_d, alpha_r,
                                          p.H, p.m, p.k_r, p.b_r)
                    phi_d += h * phi_dd
                    phi += h * phi_d
                r += h * psi_dd
                beta += h * beta_d
            if not seed:
                f = M.roll_forcing(math, u, 0.0, r, beta, beta_d, alpha_r)
                phi = M.roll_static_phi(math, f, r, alpha_r, p.H, p.m, p.k_r)
                phi_d = phi_dd = 0.0
            if not (abs(phi) < 1.5 and math.isfinite(r) and math.isfinite(beta)):
                break                                  # the model left its domain: stop
            total, diff = M.roll_normal_forces(math, phi, phi_d, phi_dd, u, r, alpha_r, p.H,
                                               p.m, p.k_r, p.b_r, p.I_x, p.I_y, p.I_z, p.T_l,
                                               p.T_r)
            v = max(abs(clip_ltr(M.ltr_lateral(total, diff))), lo)
            if v >= self.ltr_limit and t_hit == math.inf:
                f = (self.ltr_limit - prev_v) / max(v - prev_v, 1e-9)
                t_hit = prev_t + f * step_s
            worst = max(worst, v)
            prev_t, prev_v = i * step_s, v
        return worst, t_hit



    def _prediction_substeps(self, p: VehicleParams, u: float, Cf: float, Cr: float,
                             step_s: float) -> int:
        """Explicit Euler on the yaw model: sub-steps so that h |lambda| <= 0.5, with the
        fastest eigenvalue ~ (C_f + C_r)/(m u) + (C_f L_f^2 + C_r L_r^2)/(u I_z)."""
        lam = (Cf + Cr) / (p.m * u) + (Cf * p.L_f ** 2 + Cr * p.L_r ** 2) / (u * p.I_z)
        sub = max(1, int(math.ceil(step_s * lam / 0.5)))
        if self.variant == "seed":
            sub = max(sub, int(math.ceil(step_s / 0.01)))    # the roll pendulum too
        return sub
