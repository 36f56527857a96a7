"""The estimator's prediction (DESIGN §4): the yaw and roll models run ``horizon_s`` ahead
from the current state under an input hypothesis (held, extrapolated, or the route's
curvature ahead); max |LTR|, the time to the limit and a band over the hypotheses. A
mixin of :class:`~estimator.ltr.LTREstimator` (its observer state)."""

from __future__ import annotations

import math

from . import models as M
from .params import VehicleParams

try:                        # the compiled rollout (estimator/_rollout.c); optional at install
    from . import _rollout as _compiled
except ImportError:         # pragma: no cover - a build without a C compiler
    _compiled = None

U_MIN = 1.0                 # [m/s] observer and prediction frozen below this speed
STEER_LIMIT_RAD = 0.7       # [rad] bound of the extrapolated steering (prediction)


def yaw_substeps(p: VehicleParams, u: float, Cf: float, Cr: float, step_s: float) -> int:
    """Explicit Euler on the yaw model (``models.yaw_model``): sub-steps of ``step_s`` so
    that h |lambda| <= 0.5, with the fastest eigenvalue ~ (C_f + C_r)/(m u) + (C_f L_f^2 +
    C_r L_r^2)/(u I_z) (also the driver's line's, ``controllers.driver_line``)."""
    lam = (Cf + Cr) / (p.m * u) + (Cf * p.L_f ** 2 + Cr * p.L_r ** 2) / (u * p.I_z)
    return max(1, int(math.ceil(step_s * lam / 0.5)))


def clip_ltr(v: float) -> float:
    """LTR is physically within [-1, 1] (one side fully unloaded); the model's value is
    clipped there (beyond +-1 the model's wheel would pull on the ground)."""
    if v != v:      # NaN guard: never propagate
        return 0.0
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


INPUT_MODES = ("hold", "extrapolate", "preview")
PREVIEW_STEP_M = 1.0        # [m] spacing of the curvature preview the env hands over


class PredictionMixin:
    """``_predict`` of :class:`~estimator.ltr.LTREstimator`. ``compiled_rollout``: the
    corrected variant's rollout in C where the extension is built (the same numbers, bit
    for bit, ``tests/test_rollout_c.py``); False runs the Python loop, the reference."""

    compiled_rollout = True

    def _predict(self, z, p: VehicleParams, alpha_r, alpha_p, la0, lo0,
                 step_s: float = 0.1) -> tuple[float, float, float, float]:
        """The yaw and roll models ``horizon_s`` ahead from the observer's state under the
        configured input hypothesis, and under inputs held for the band (DESIGN §4,
        issue 13.4); returns (max |LTR| over the horizon, time to the limit, band low,
        band high): the band is the spread of max |LTR| over the input hypotheses."""
        worst, t_hit = self._rollout(z, p, alpha_r, alpha_p, la0, lo0, self.inputs, step_s)
        if self.inputs == "hold":
            return worst, t_hit, worst, worst
        held, _ = self._rollout(z, p, alpha_r, alpha_p, la0, lo0, "hold", step_s)
        return worst, t_hit, min(worst, held), max(worst, held)

    def _input_schedule(self, z, p: VehicleParams, mode: str, step_s: float):
        """(speed [m/s], steering [rad]) at each prediction step i = 1..n:
        hold: as measured; extrapolate: speed and steering continue at their filtered
        rates (Richier et al. 2012); preview: the speed trend, and the steering the route
        asks for, delta_now + atan(L kappa(s)) - atan(L kappa(0)) at the distance s driven
        (the curvature ahead, :meth:`update`'s ``curvature_ahead``; without it: extrapolate)."""
        u0, delta0 = z["speed_mps"], z["steer_rad"]
        n = int(round(self.horizon_s / step_s))
        if mode == "preview" and self._curv_ahead is None:
            mode = "extrapolate"
        if mode == "hold":
            return [(u0, delta0)] * n
        out, s = [], 0.0
        L = p.L_f + p.L_r
        kappa0 = self._curv_ahead[0] if mode == "preview" else 0.0
        for i in range(1, n + 1):
            tt = (i - 0.5) * step_s
            u = max(U_MIN, u0 + self._u_d * tt)
            if mode == "preview":
                s += u * step_s
                k = self._curvature_at(s - 0.5 * u * step_s)
                delta = delta0 + math.atan(L * k) - math.atan(L * kappa0)
            else:
                delta = delta0 + self._steer_d * tt
            out.append((u, min(STEER_LIMIT_RAD, max(-STEER_LIMIT_RAD, delta))))
        return out

    def _curvature_at(self, s_m: float) -> float:
        """The route's curvature at ``s_m`` ahead (linear between the preview samples,
        held beyond the last)."""
        k = self._curv_ahead
        x = s_m / PREVIEW_STEP_M
        i = int(x)
        if i >= len(k) - 1:
            return k[-1]
        f = x - i
        return (1.0 - f) * k[i] + f * k[i + 1]

    def _rollout(self, z, p: VehicleParams, alpha_r, alpha_p, la0, lo0, mode: str,
                 step_s: float) -> tuple[float, float]:
        """One prediction under an input hypothesis: (max |LTR|, time to the limit). Away
        from "hold" the bank follows the predicted yaw on the local plane
        (:func:`~estimator.models.bank_after_yaw`): a turn on a slope changes it."""
        u = z["speed_mps"]
        lo = abs(lo0)
        worst = max(abs(la0), lo)
        if worst >= self.ltr_limit:
            return worst, 0.0
        if abs(u) < U_MIN or u < 0:
            return worst, math.inf
        r, beta = self._r_hat, self._beta
        phi, phi_d = self._phi, self._phi_d
        Cf, Cr = self._split(self._C, p)
        schedule = self._input_schedule(z, p, mode, step_s)
        if self.variant != "seed" and self.compiled_rollout and _compiled is not None:
            return _compiled.rollout(schedule, r, beta, alpha_r, alpha_p, worst, lo,
                                     self.ltr_limit, step_s, mode != "hold", Cf, Cr, p.m,
                                     p.L_f, p.L_r, p.I_x, p.I_y, p.I_z, p.H, p.k_r, p.b_r,
                                     p.T_l, p.T_r)
        prev_t, prev_v, t_hit = 0.0, worst, math.inf
        seed = self.variant == "seed"
        yaw, a_r = 0.0, alpha_r
        last_u, sub = None, 1
        for i, (u, delta) in enumerate(schedule, start=1):
            if u != last_u:          # the stable sub-step depends on the speed
                sub = self._prediction_substeps(p, u, Cf, Cr, step_s)
                h, last_u = step_s / sub, u
            for _ in range(sub):
                psi_dd, beta_d = M.yaw_model(math, u, r, beta, delta, Cf, Cr, p.m, p.L_f,
                                             p.L_r, p.I_z, a_r)
                if seed:
                    phi_dd = M.roll_accel(math, phi, phi_d, u, 0.0, r, beta, beta_d, a_r,
                                          p.H, p.m, p.k_r, p.b_r)
                    phi_d += h * phi_dd
                    phi += h * phi_d
                yaw += h * r
                r += h * psi_dd
                beta += h * beta_d
            if mode != "hold":
                a_r, _ = M.bank_after_yaw(math, alpha_r, alpha_p, yaw)
            if not seed:
                f = M.roll_forcing(math, u, 0.0, r, beta, beta_d, a_r)
                phi = M.roll_static_phi(math, f, r, a_r, p.H, p.m, p.k_r)
                phi_d = phi_dd = 0.0
            if not (abs(phi) < 1.5 and math.isfinite(r) and math.isfinite(beta)):
                break                                  # the model left its domain: stop
            total, diff = M.roll_normal_forces(math, phi, phi_d, phi_dd, u, r, a_r, p.H,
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
        """:func:`yaw_substeps`, and for the seed variant the roll pendulum's too."""
        sub = yaw_substeps(p, u, Cf, Cr, step_s)
        if self.variant == "seed":
            sub = max(sub, int(math.ceil(step_s / 0.01)))    # the roll pendulum too
        return sub
