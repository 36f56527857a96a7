"""The online LTR estimator of the seed (§2.1-2.2): observer, roll and pitch models, prediction.

Pipeline per update (seed Figure 4): implement position x and tank level -> vehicle
parameters (:class:`~estimator.params.ParamMaps`); speed, steering, yaw rate, bank angles
-> yaw observer (Richier et al. 2011) -> sideslip beta, lateral force F, cornering
stiffness C; roll model integrated for phi_r -> F_Le +- F_Ri -> LTR_La; steady-state pitch
model -> LTR_Lo; every ``predict_every`` updates, the same models run ``horizon_s`` ahead
with the inputs held -> ``ltr_pred_max`` and ``time_to_limit_s``.

Variants (``variant=``):

``"seed"``
    the seed's equations as printed: the yaw-rate-only observer (lateral force adapted on
    the yaw-rate error, stiffness fitted to it), bank angles = IMU angles, the printed
    pitch moment arm.
``"corrected"`` (default)
    the same roll equation; the lateral force taken from the IMU's lateral specific force
    (F = m a_y: the yaw rate alone cannot identify C on a machine whose understeer differs
    from the C_f = C_r model's); bank angles = IMU angles minus the suspension's own roll
    and pitch from the bellows heights; the pitch moment arm with the physical sign. The
    evidence is in docs/estimator.md.

Standstill and reversing: below ``U_MIN`` m/s the dynamic observer is frozen (no division
by u -> 0) and the sideslip is the kinematic one, beta = atan(L_r tan(delta) / L).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from . import models as M
from .params import ParamMaps, VehicleParams
from .prediction import STEER_LIMIT_RAD, U_MIN, PredictionMixin, clip_ltr  # noqa: F401

DEFAULT_LTR_LIMIT = 0.8      # |LTR| limit of the warning and of the env's safety cost (DESIGN §5)
S_MIN = 0.004               # [rad] stiffness fit frozen below this axle-slip sum
VARIANTS = ("seed", "corrected")
REQUIRED = ("t_s", "speed_mps", "acc_x_mps2", "acc_y_mps2", "yaw_rate_radps", "roll_rad",
            "pitch_rad", "steer_rad", "cylinder_output_m", "tank_fill")
LIMITS = {"speed_mps": (-30.0, 30.0), "acc_x_mps2": (-50.0, 50.0), "acc_y_mps2": (-50.0, 50.0),
          "yaw_rate_radps": (-5.0, 5.0), "roll_rad": (-1.4, 1.4), "pitch_rad": (-1.4, 1.4),
          "steer_rad": (-1.0, 1.0), "cylinder_output_m": (-0.5, 3.0), "tank_fill": (0.0, 1.0)}


class MeasurementError(ValueError):
    """A rejected measurement (the estimator's state is left untouched)."""


@dataclass(frozen=True)
class Estimate:
    """One estimator output (angles in rad, forces in N, stiffness in N/rad)."""

    t_s: float
    ltr_la: float
    ltr_lo: float
    roll_phi: float
    beta: float
    lateral_force: float
    cornering_stiffness: float
    ltr_pred_max: float
    time_to_limit_s: float        # inf when the limit is not reached within the horizon
    held: bool = False            # the measurement was rejected and this is the last estimate


class LTREstimator(PredictionMixin):
    """Online LTR estimator. ``update(measurement)`` takes a mapping with the log channels
    (:data:`REQUIRED`, plus optional ``bellows_{fl,fr,rl,rr}_m``) and returns an
    :class:`Estimate`. Default rate 100 Hz (any increasing time stamps are accepted).

    =====================  ========================================================
    argument               meaning
    =====================  ========================================================
    params                 :class:`ParamMaps` (default file) or a fixed
                           :class:`VehicleParams`
    boom_folded            which of the six configurations' maps to use
    variant                ``"corrected"`` (default) or ``"seed"``
    horizon_s              prediction horizon (default 2 s, Bouton et al. 2007)
    ltr_limit              limit for ``time_to_limit_s`` (default 0.8)
    predict_every          run the prediction every n updates (default 10: 10 Hz)
    inputs                 prediction inputs: ``"hold"`` (DESIGN §4) or ``"extrapolate"``
                           (steering and speed continue at their current rates, the
                           driver's action extrapolated as in Richier et al. 2012)
    gains                  observer gains (K < 0, G < 0, R > 0), see :meth:`reset`
    on_invalid             a required channel non-finite or out of range: ``"raise"``
                           (:class:`MeasurementError`, the default: a log is checked
                           strictly) or ``"hold"`` (online: the state is kept, the last
                           estimate returned with ``held=True``, counted in
                           ``held_samples``; never an exception, never NaN)
    =====================  ========================================================
    """

    def __init__(self, params: ParamMaps | VehicleParams | None = None, boom_folded: bool = False,
                 variant: str = "corrected", horizon_s: float = 2.0,
                 ltr_limit: float = DEFAULT_LTR_LIMIT,
                 predict_every: int = 10, track_m: float | None = None,
                 gains: dict | None = None, c0_per_newton: float = 5.0,
                 inputs: str = "hold", on_invalid: str = "raise"):
        if variant not in VARIANTS:
            raise ValueError(f"variant = {variant!r} is unknown; allowed: {list(VARIANTS)}")
        if not (0.1 <= horizon_s <= 10.0):
            raise ValueError(f"horizon_s = {horizon_s!r} is outside the allowed range [0.1, 10]")
        if not (0.05 <= ltr_limit <= 1.0):
            raise ValueError(f"ltr_limit = {ltr_limit!r} is outside the allowed range [0.05, 1]")
        if not (isinstance(predict_every, int) and predict_every >= 1):
            raise ValueError(f"predict_every = {predict_every!r} must be an integer >= 1")
        if inputs not in ("hold", "extrapolate"):
            raise ValueError(f"inputs = {inputs!r} is unknown; allowed: ['hold', 'extrapolate']")
        if on_invalid not in ("raise", "hold"):
            raise ValueError(f"on_invalid = {on_invalid!r} is unknown; allowed: ['raise', 'hold']")
        self.inputs = inputs
        self.on_invalid = on_invalid
        self.variant = variant
        self.horizon_s = horizon_s
        self.ltr_limit = ltr_limit
        self.predict_every = predict_every
        self.c0_per_newton = c0_per_newton
        self.gains = {"K": -4.0, "K_beta": -4.0, "G": -2.0, "R": 1.0, "tau_u_s": 0.1,
                      "tau_f_s": 0.1}
        if gains:
            unknown = set(gains) - set(self.gains)
            if unknown:
                raise ValueError(f"unknown observer gain(s) {sorted(unknown)}; allowed: "
                                 f"{sorted(self.gains)}")
            self.gains.update(gains)
        if not (self.gains["K"] < 0 and self.gains["K_beta"] < 0 and self.gains["G"] < 0
                and self.gains["R"] > 0):
            raise ValueError("observer gains must satisfy K < 0, G < 0, R > 0 "
                             f"(Richier et al. 2011); got {self.gains}")
        self._track = track_m
        self.reset(params if params is not None else ParamMaps.load(), boom_folded)

    # ------------------------------------------------------------------------------------
    def reset(self, params: ParamMaps | VehicleParams | None = None,
              boom_folded: bool | None = None) -> None:
        """Forget the state; optionally change the parameters or the boom configuration."""
        if params is not None:
            if not isinstance(params, (ParamMaps, VehicleParams)):
                raise TypeError("params must be a ParamMaps or a VehicleParams")
            self.params_source = params
        if boom_folded is not None:
            self.boom_folded = bool(boom_folded)
        self._t = None
        self._u_prev = None
        self._u_d = 0.0
        self._ay = 0.0
        self._ax = 0.0
        self._C0 = 1.0
        self._r_hat = 0.0
        self._beta = 0.0
        self._beta_d = 0.0
        self._C = None
        self._F = 0.0
        self._phi = None
        self._phi_d = 0.0
        self._n = 0
        self._pred = (0.0, math.inf)
        self._steer_prev = None
        self._steer_d = 0.0
        self._vy = None
        self.dropout_samples = 0     # updates with an optional channel dropped out (NaN)
        self.held_samples = 0        # rejected measurements answered by the last estimate
        self.last: Estimate | None = None

    def vehicle_params(self, tank_fill: float, cylinder_x_m: float) -> VehicleParams:
        src = self.params_source
        if isinstance(src, VehicleParams):
            return src
        return src.at(tank_fill, self.boom_folded, cylinder_x_m)

    # ------------------------------------------------------------------------------------
    def _validate(self, meas) -> dict[str, float]:
        out = {}
        for k in REQUIRED:
            if k not in meas:
                raise MeasurementError(f"measurement lacks field {k!r} (required: {list(REQUIRED)})")
            v = meas[k]
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise MeasurementError(f"measurement field {k!r} = {v!r} is not a number") from None
            if not math.isfinite(v):
                raise MeasurementError(f"measurement field {k!r} = {v!r} is not finite")
            lo_hi = LIMITS.get(k)
            if lo_hi and not (lo_hi[0] <= v <= lo_hi[1]):
                raise MeasurementError(f"measurement field {k!r} = {v:g} is outside the allowed "
                                       f"range [{lo_hi[0]:g}, {lo_hi[1]:g}]")
            out[k] = v
        if self._t is not None and out["t_s"] <= self._t:
            raise MeasurementError(f"measurement field 't_s' = {out['t_s']:g} is not after the "
                                   f"previous update ({self._t:g})")
        # optional channels: a non-finite value is a dropout, the channel is not used for
        # this sample (the estimator falls back as if it were absent; counted)
        dropped = False
        if "vel_lat_mps" in meas:
            v = float(meas["vel_lat_mps"])
            if not math.isfinite(v):
                dropped = True
            elif abs(v) > 30.0:
                raise MeasurementError(f"measurement field 'vel_lat_mps' = {v!r} is outside "
                                       "the allowed range [-30, 30]")
            else:
                out["vel_lat_mps"] = v
        bell = [meas.get(f"bellows_{c}_m") for c in ("fl", "fr", "rl", "rr")]
        if all(b is not None for b in bell):
            bell = [float(b) for b in bell]
            if all(math.isfinite(b) for b in bell):
                out["bellows"] = bell
            else:
                dropped = True
        self.dropout_samples += dropped
        return out

    def _bank_angles(self, z: dict, p: VehicleParams) -> tuple[float, float]:
        """Terrain bank angles in the roll and pitch projections (alpha_r, alpha_p)."""
        roll, pitch = z["roll_rad"], z["pitch_rad"]
        if self.variant == "corrected" and "bellows" in z:
            fl, fr, rl, rr = z["bellows"]
            track = self._track if self._track else p.T_l + p.T_r
            wheelbase = p.L_f + p.L_r
            # the body's own roll / pitch on its bellows (left higher -> roll > 0; front
            # lower -> pitch > 0, ISO 8855), removed to leave the terrain's bank
            roll -= ((fl + rl) - (fr + rr)) / (2.0 * track)
            pitch -= ((rl + rr) - (fl + fr)) / (2.0 * wheelbase)
        return roll, pitch

    def update(self, measurement) -> Estimate:
        """Advance the estimator to the measurement's time stamp; returns the estimate
        (a rejected measurement: see ``on_invalid``)."""
        try:
            z = self._validate(measurement)       # raises before any state changes
        except MeasurementError:
            if self.on_invalid == "raise":
                raise
            return self._hold()
        p = self.vehicle_params(z["tank_fill"], z["cylinder_output_m"])
        t = z["t_s"]
        dt = 0.01 if self._t is None else min(t - self._t, 0.2)
        g = self.gains
        u_meas = z["speed_mps"]
        # filtered speed derivative (u_d of the roll and pitch equations)
        if self._u_prev is not None:
            a = dt / (g["tau_u_s"] + dt)
            self._u_d += a * ((u_meas - self._u_prev) / dt - self._u_d)
        self._u_prev = u_meas
        if self._steer_prev is not None:
            a = dt / (g["tau_u_s"] + dt)
            self._steer_d += a * ((z["steer_rad"] - self._steer_prev) / dt - self._steer_d)
        self._steer_prev = z["steer_rad"]
        a = dt / (g["tau_f_s"] + dt)
        self._ay += a * (z["acc_y_mps2"] - self._ay)
        self._ax += a * (z["acc_x_mps2"] - self._ax)
        alpha_r, alpha_p = self._bank_angles(z, p)
        if self._C is None:
            # initial guess: C = c0 * (m g / 2), the mean axle load times a cornering
            # coefficient c0 [1/rad] (4-8 for agricultural tyres)
            self._C0 = self.c0_per_newton * p.m * M.G / 2.0
            self._C = self._C0
            self._r_hat = z["yaw_rate_radps"]
            self._ax, self._ay = z["acc_x_mps2"], z["acc_y_mps2"]
        self._observer(z, p, alpha_r, dt)
        la, phi = self._roll(z, p, alpha_r, dt)
        lo = self._pitch(z, p, alpha_p)
        self._n += 1
        if self._n % self.predict_every == 1 or self.predict_every == 1:
            self._pred = self._predict(z, p, alpha_r, alpha_p, la, lo)
        self._t = t
        est = Estimate(t, la, lo, phi, self._beta, self._F, self._C, max(self._pred[0], abs(la),
                                                                         abs(lo)),
                       self._pred[1] if max(abs(la), abs(lo)) < self.ltr_limit else 0.0)
        self.last = est
        return est

    def _hold(self) -> Estimate:
        """The answer to a rejected measurement in ``on_invalid="hold"`` mode: the last
        estimate (before any: the at-rest prior, LTR 0), marked ``held``."""
        self.held_samples += 1
        last = self.last or Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.inf)
        return dataclasses.replace(last, held=True)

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
        F_hat      = m a_y (filtered IMU lateral specific force)   (corrected)
        C_hat'     = R s (F_hat - C_hat s) / s^2                         R > 0
        s = beta_f + beta_r (seed: from the model state; corrected: 2 beta_r with the rear
        slip beta_r = -atan(v_y / u) measured by the INS, Figure 11's lateral velocity);
        the fit is frozen for |s| < S_MIN and for u < U_MIN.
        """
        g = self.gains
        u = z["speed_mps"]
        delta = z["steer_rad"]
        r_meas = z["yaw_rate_radps"]
        L = p.L_f + p.L_r
        corrected = self.variant == "corrected" and "vel_lat_mps" in z
        if abs(u) < U_MIN or u < 0:
            self._observer_frozen(p, delta, r_meas, L, dt)
            return
        if corrected:
            vy = z["vel_lat_mps"]
            beta_ins = math.atan2(vy + r_meas * p.L_r, u)     # sideslip at the CoG
            s_meas = -2.0 * math.atan2(vy, u)                  # 2 beta_r (rear axle)
            self._F = p.m * self._ay
        n_sub = max(1, int(math.ceil(dt / 0.005)))
        h = dt / n_sub
        C = self._C
        c_lo, c_hi = 0.2 * self._C0, 5.0 * self._C0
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

    def _observer_frozen(self, p: VehicleParams, delta: float, r_meas: float, L: float,
                         dt: float) -> None:
        """Standstill / reversing: kinematic sideslip at the CoG, observer frozen."""
        beta = math.atan(p.L_r * math.tan(delta) / L)
        self._beta_d = (beta - self._beta) / dt
        self._beta = beta
        self._r_hat = r_meas
        self._F = p.m * self._ay

    # ---- roll model ---------------------------------------------------------------------
    def _roll(self, z, p: VehicleParams, alpha_r: float, dt: float) -> tuple[float, float]:
        """Roll angle phi_r, then F_Le +- F_Ri and LTR_La = (F_Le - F_Ri) / (F_Le + F_Ri).

        seed: integrate the phi_r equation (semi-implicit Euler, <= 5 ms sub-steps).
        corrected: quasi-static phi_r (phi_dd = phi_d = 0) with the roll forcing
        u psi_d cos b cos a_r + u_d b + u b_d + g sin a_r taken from the IMU's lateral
        specific force, which measures exactly that sum. With k_r calibrated on the tilt
        table (k_r ~ m g H) the integrated equation is a ~0.37 Hz pendulum that lags the
        machine by ~0.7 s (docs/estimator.md), whose own roll mode is above 1 Hz.
        """
        u = z["speed_mps"]
        r = z["yaw_rate_radps"]
        if self.variant == "seed":
            if self._phi is None:   # start at the quasi-static roll angle
                f = M.roll_forcing(math, u, 0.0, r, self._beta, 0.0, alpha_r)
                self._phi = M.roll_static_phi(math, f, r, alpha_r, p.H, p.m, p.k_r)
                self._phi_d = 0.0
            n_sub = max(1, int(math.ceil(dt / 0.005)))
            h = dt / n_sub
            phi, phi_d = self._phi, self._phi_d
            phi_dd = 0.0
            for _ in range(n_sub):
                phi_dd = M.roll_accel(math, phi, phi_d, u, self._u_d, r, self._beta,
                                      self._beta_d, alpha_r, p.H, p.m, p.k_r, p.b_r)
                phi_d += h * phi_dd
                phi += h * phi_d
        else:
            f = M.roll_forcing(math, u, self._u_d, r, self._beta, self._beta_d, alpha_r)
            phi = M.roll_static_phi(math, f, r, alpha_r, p.H, p.m, p.k_r)
            phi_d = phi_dd = 0.0
        self._phi, self._phi_d = phi, phi_d
        total, diff = M.roll_normal_forces(math, phi, phi_d, phi_dd, u, r, alpha_r, p.H, p.m,
                                           p.k_r, p.b_r, p.I_x, p.I_y, p.I_z, p.T_l, p.T_r)
        return clip_ltr(M.ltr_lateral(total, diff)), phi

    # ---- pitch model --------------------------------------------------------------------
    def _pitch(self, z, p: VehicleParams, alpha_p: float) -> float:
        """Steady-state pitch (phi_p_d = phi_p_dd = 0, beta = 0): LTR_Lo from measured
        variables only (seed §2.1). corrected: the forcing -u_d + g sin a_p is minus the
        IMU's longitudinal specific force (filtered), not a differentiated speed."""
        r = z["yaw_rate_radps"]
        if self.variant == "seed":
            forcing = M.pitch_forcing(math, self._u_d, alpha_p)
        else:
            # -u_d + g sin(a_p) = -f_x - g sin(theta_susp): the IMU's specific force
            # f_x = u_d - g sin(theta_body), theta_body = a_p + theta_susp (bellows)
            forcing = -self._ax - M.G * math.sin(z["pitch_rad"] - alpha_p)
        phi_p = M.pitch_static_phi(math, forcing, r, alpha_p, p.H, p.m, p.k_p)
        total, rear_minus_front = M.pitch_normal_forces(
            math, phi_p, r, alpha_p, p.H, p.m, p.k_p, p.I_x, p.I_z, p.L_f, p.L_r,
            corrected=self.variant == "corrected")
        return clip_ltr(M.ltr_longitudinal(total, rear_minus_front))
