"""The estimator's yaw observer (Richier et al. 2011, seed Figure 3): sideslip, lateral
force and cornering stiffness, frozen at standstill and blended into the kinematic sideslip
at low speed. A mixin of :class:`~estimator.ltr.LTREstimator` (its state)."""

from __future__ import annotations

import math

from . import models as M
from .params import VehicleParams
from .prediction import U_MIN, _compiled

S_MIN = 0.004               # [rad] stiffness fit frozen below this axle-slip sum
U_BLEND = 2.0               # [m/s] below: the sideslip blends into the kinematic one
# the rear axle slides sideways: |v_y| (INS, rear axle) above the larger of a floor and a
# slip of tan 7 deg of the speed, held 0.2 s (a low-pass): a rolling rear axle has v_y = u
# tan(beta_r), |beta_r| of 1-3 deg in the campaign's turns (max 0.47 of this bound, driver)
REAR_SLIP_VY_MIN_MPS = 0.3
REAR_SLIP_RATIO = 0.12
REAR_SLIP_TAU_S = 0.2


def _kinematic_beta(p: VehicleParams, delta: float, wheelbase_m: float) -> float:
    """Kinematic sideslip at the CoG, beta = atan(L_r tan(delta) / L) (no tyre slip)."""
    return math.atan(p.L_r * math.tan(delta) / wheelbase_m)



class ObserverMixin:
    """``_observer`` and its helpers of :class:`~estimator.ltr.LTREstimator`.
    ``compiled_observer``: the sub-steps in C where the extension is built (the same
    numbers, bit for bit, ``tests/test_rollout_c.py``); False runs the Python loop, the
    reference."""

    compiled_observer = True

    # ---- yaw observer (Richier et al. 2011, Figure 3 of the seed) -----------------------
    def _split(self, C: float, p: VehicleParams) -> tuple[float, float]:
        return M.axle_stiffness(C, p.L_f, p.L_r, "equal" if self.variant == "seed" else "load")

    def _observer(self, z, p: VehicleParams, alpha_r: float, dt: float) -> None:
        """Reconstructed after DESIGN §4 (the seed gives only the signs of the gains):

        eps = psi_d_hat - psi_d                                        output error
        psi_d_hat' = psi_dd(model, C_hat) + K eps                       K < 0
        beta_hat'  = beta_d(model, C_hat)              (seed)
                   = beta_d(model, C_hat) + K_b (beta_hat - beta_ins)   (corrected) K_b < 0
        F_hat'     = G (d psi_dd / d F) eps / |d psi_dd / d F|^2  (seed)   G < 0
        F_hat      = m a_y (filtered IMU lateral specific force, terrain frame) (corrected)
        C_hat'     = R s (F_hat - C_hat s) / s^2                         R > 0
        s = beta_f + beta_r (seed: from the model state; corrected: 2 beta_r with the rear
        slip beta_r = -atan(v_y / u) measured by the INS, Figure 11's lateral velocity);
        the fit is frozen for |s| < S_MIN and for u < U_MIN.
        """
        g, u, delta, r_meas = self.gains, z["speed_mps"], z["steer_rad"], z["yaw_rate_radps"]
        L = p.L_f + p.L_r
        corrected = self.variant == "corrected" and "vel_lat_mps" in z
        beta_kin = self._kinematic(p, delta, L, dt)
        if abs(u) < U_MIN or u < 0:
            self._observer_frozen(beta_kin, r_meas, p)
            return
        s_meas = beta_ins = 0.0
        if corrected:
            vy = z["vel_lat_mps"]
            beta_ins = math.atan2(vy + r_meas * p.L_r, u)     # sideslip at the CoG
            s_meas = -2.0 * math.atan2(vy, u)                  # 2 beta_r (rear axle)
            self._F = p.m * self._ay
        n_sub = max(1, int(math.ceil(dt / 0.005)))
        inputs = (u, delta, r_meas, alpha_r, dt / n_sub, n_sub, corrected, s_meas, beta_ins)
        if self.compiled_observer and _compiled is not None:
            self._r_hat, self._beta, self._beta_d, self._F, self._C = _compiled.observer(
                *inputs, self.variant != "seed", g["K"], g["K_beta"], g["G"], g["R"],
                g["tau_f_s"], S_MIN, 0.2 * self._C0, 5.0 * self._C0, p.m, p.L_f, p.L_r,
                p.I_z, self._r_hat, self._beta, self._beta_d, self._F, self._C)
        else:
            self._observer_substeps(p, *inputs)
        self._blend(u, beta_kin)

    def _observer_substeps(self, p: VehicleParams, u, delta, r_meas, alpha_r, h, n_sub,
                           corrected, s_meas, beta_ins) -> None:
        """The observer's explicit Euler sub-steps of h (the reference of the C loop)."""
        g = self.gains
        c_lo, c_hi = 0.2 * self._C0, 5.0 * self._C0
        C = self._C
        for _ in range(n_sub):
            eps = self._r_hat - r_meas
            Cf, Cr = self._split(C, p)
            psi_dd, beta_d = M.yaw_model(math, u, self._r_hat, self._beta, delta, Cf, Cr, p.m,
                                         p.L_f, p.L_r, p.I_z, alpha_r)
            if corrected:
                s = s_meas
                beta_d_obs = beta_d + g["K_beta"] * (self._beta - beta_ins)
            else:
                s = M.slip_sum(u, self._r_hat, self._beta, delta, p.L_f, p.L_r)
                beta_d_obs = beta_d
                # d psi_dd / d F at fixed slips: psi_dd is linear in C and F = C s, so
                # d psi_dd / d F = (psi_dd / C) / s; normalised gradient step (G [1/s^2])
                if abs(s) >= S_MIN:
                    b = psi_dd / C / s
                    self._F += h * g["G"] * b * eps / (b * b + 1e-14)
                else:
                    self._F = C * s
            if abs(s) >= S_MIN:
                C += h * g["R"] * s * (self._F - C * s) / (s * s)
                C = min(max(C, c_lo), c_hi)
            self._r_hat += h * (psi_dd + g["K"] * eps)
            self._beta += h * beta_d_obs
            # beta_d feeds the roll forcing (u beta_d): low-passed like the accelerations,
            # since the model's beta_d amplifies the INS noise by (C_f + C_r)/(m u)
            self._beta_d += h / (g["tau_f_s"] + h) * (beta_d - self._beta_d)
        self._C = C

    def _rear_slip(self, z, dt: float) -> None:
        """The kinematic sliding indicator (``_rear_slide``, 0..1): the INS's lateral
        velocity of the rear axle beyond :data:`REAR_SLIP_VY_MIN_MPS` or
        :data:`REAR_SLIP_RATIO` of the speed. It sees what the forcing comparison of
        ``_slide_blend`` cannot: a machine standing or crawling across a slope steeper
        than the grip slides at a steady speed, and a steady slide leaves the IMU's lateral
        specific force where it was (gen_acc_s4000_005: 21.0 s against 23.4 s)."""
        if "vel_lat_mps" not in z:
            return
        bound = max(REAR_SLIP_VY_MIN_MPS, REAR_SLIP_RATIO * abs(z["speed_mps"]))
        target = 1.0 if abs(z["vel_lat_mps"]) > bound else 0.0
        self._rear_slide += dt / (REAR_SLIP_TAU_S + dt) * (target - self._rear_slide)

    def _blend(self, u: float, beta_kin: float) -> None:
        """Between U_MIN and U_BLEND the roll model's sideslip and its rate blend linearly
        from the kinematic ones to the observer's: continuous where the observer freezes
        (the switch made beta jump by degrees and u beta_d spike the roll forcing, issue
        13.3); the observer's own state is not touched."""
        w = min(1.0, (u - U_MIN) / (U_BLEND - U_MIN))
        self._beta_out = w * self._beta + (1.0 - w) * beta_kin
        self._beta_d_out = w * self._beta_d + (1.0 - w) * self._beta_kin_d

    def _kinematic(self, p: VehicleParams, delta: float, L: float, dt: float) -> float:
        """The kinematic sideslip at the CoG; its rate low-passed like the observer's."""
        beta = _kinematic_beta(p, delta, L)
        if self._beta_kin is not None:
            a = dt / (self.gains["tau_f_s"] + dt)
            self._beta_kin_d += a * ((beta - self._beta_kin) / dt - self._beta_kin_d)
        self._beta_kin = beta
        return beta

    def _observer_frozen(self, beta_kin: float, r_meas: float, p: VehicleParams) -> None:
        """Standstill / reversing: the observer frozen at the kinematic sideslip (it
        restarts from there), the roll model on the kinematic sideslip and rate."""
        self._beta = self._beta_out = beta_kin
        self._beta_d = self._beta_d_out = self._beta_kin_d
        self._r_hat = r_meas
        self._F = p.m * self._ay
