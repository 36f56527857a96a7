"""The online LTR estimator of the seed (§2.1-2.2): observer, roll and pitch models, prediction.

Pipeline per update (seed Figure 4): implement position x and tank level -> vehicle
parameters (:class:`~estimator.params.ParamMaps`); speed, steering, yaw rate, bank angles
-> yaw observer (Richier et al. 2011) -> sideslip beta, lateral force F, cornering
stiffness C; roll model integrated for phi_r -> F_Le +- F_Ri -> LTR_La; steady-state pitch
model -> LTR_Lo; every ``predict_every`` updates, the same models run ``horizon_s`` ahead
under an input hypothesis (the route ahead by default) -> ``ltr_pred_max``, its band and
``time_to_limit_s``.

Variants (``variant=``):

``"seed"``
    the seed's equations as printed: the yaw-rate-only observer (lateral force adapted on
    the yaw-rate error, stiffness fitted to it), bank angles = IMU angles, the printed
    pitch moment arm.
``"corrected"`` (default)
    the same roll equation; the lateral force taken from the IMU's lateral specific force
    (F = m a_y, turned into the terrain's frame: the yaw rate alone cannot identify C on a
    machine whose understeer differs from the C_f = C_r model's); bank angles = the
    terrain's: IMU angles minus the body's own lean on its bellows and tyres (the tyres'
    from the calibrated lean per unit LTR_La), since k_r already holds that compliance;
    the pitch moment arm with the physical sign. The evidence is in docs/estimator.md.

Standstill and reversing: below ``U_MIN`` m/s the dynamic observer is frozen (no division
by u -> 0) and the sideslip is the kinematic one, beta = atan(L_r tan(delta) / L); between
``U_MIN`` and ``U_BLEND`` the observer's sideslip blends linearly into it (continuous).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from . import models as M
from .params import ParamMaps, VehicleParams
from .measurement import (LIMITS, REQUIRED, MeasurementError, StuckDetector,  # noqa: F401
                          checked_preview, invalid_channels, suspension_angles, validate)
from .observer import S_MIN, U_BLEND, ObserverMixin  # noqa: F401 (re-exported)
from .offset import OFFSET_MODES, HeightCorrector, check_scale, suspension_ltr
from .prediction import (INPUT_MODES, STEER_LIMIT_RAD, U_MIN, PredictionMixin,  # noqa: F401
                         clip_ltr)

DEFAULT_LTR_LIMIT = 0.8      # |LTR| limit of the warning and of the env's safety cost (DESIGN §5)
SLIDE_EXCESS_MPS2 = 0.5    # [m/s^2] model forcing beyond the measured: the tyres saturate
SLIDE_TAU_S = 0.5           # [s] low-pass of the sliding indicator
VARIANTS = ("seed", "corrected")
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
    ltr_pred_low: float = 0.0     # the band of ltr_pred_max over the input hypotheses
    ltr_pred_high: float = 0.0
    quality: float = 1.0          # 1 all channels fine, 0.5 an optional one dropped out
    #                               (degraded), 0 held (a required channel unusable)
    faults: tuple = ()            # the channels at fault in this sample (names)
    sliding: bool = False         # the tyres saturate (the roll forcing is the measured
    #                               one) or the rear axle slides sideways (INS)
    height_scale: float = 1.0     # H used / H of the maps (offset_correction, estimator.offset)


class LTREstimator(ObserverMixin, PredictionMixin):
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
    inputs                 prediction inputs: ``"preview"`` (default: the steering the
                           route's curvature ahead asks for, given to :meth:`update`,
                           and the speed trend; without a route as ``"extrapolate"``),
                           ``"extrapolate"`` (steering and speed continue at their
                           current rates, Richier et al. 2012) or ``"hold"`` (DESIGN §4);
                           the band ``ltr_pred_low/high`` spans it and ``"hold"``
    gains                  observer gains (K < 0, G < 0, R > 0), see :meth:`reset`
    on_invalid             a required channel non-finite or out of range: ``"raise"``
                           (:class:`MeasurementError`, the default: a log is checked
                           strictly) or ``"hold"`` (online: the state is kept, the last
                           estimate returned with ``held=True``, counted in
                           ``held_samples``; never an exception, never NaN); in
                           "hold" mode an inertial channel frozen for 1 s while the
                           others move is held too (``stuck_samples``). Every estimate
                           carries ``quality`` (1 / 0.5 degraded / 0 held) and ``faults``
    offset_correction      ``"off"`` (default) or ``"suspension"``: the CoG height
                           corrected online from the bellows' roll, an H-free reading
                           of the load transfer (:mod:`estimator.offset`, the seed's
                           Figure 12 offset); without bellows in the stream, off
    height_scale           the correction's start value (default 1: the maps), e.g.
                           ``est.height.scale`` saved from an earlier drive
    =====================  ========================================================
    """

    def __init__(self, params: ParamMaps | VehicleParams | None = None, boom_folded: bool = False,
                 variant: str = "corrected", horizon_s: float = 2.0,
                 ltr_limit: float = DEFAULT_LTR_LIMIT,
                 predict_every: int = 10, track_m: float | None = None,
                 gains: dict | None = None, c0_per_newton: float = 5.0,
                 inputs: str = "preview", on_invalid: str = "raise",
                 offset_correction: str = "off", height_scale: float = 1.0):
        if variant not in VARIANTS:
            raise ValueError(f"variant = {variant!r} is unknown; allowed: {list(VARIANTS)}")
        if not (0.1 <= horizon_s <= 10.0):
            raise ValueError(f"horizon_s = {horizon_s!r} is outside the allowed range [0.1, 10]")
        if not (0.05 <= ltr_limit <= 1.0):
            raise ValueError(f"ltr_limit = {ltr_limit!r} is outside the allowed range [0.05, 1]")
        if not (isinstance(predict_every, int) and predict_every >= 1):
            raise ValueError(f"predict_every = {predict_every!r} must be an integer >= 1")
        if inputs not in INPUT_MODES:
            raise ValueError(f"inputs = {inputs!r} is unknown; allowed: {list(INPUT_MODES)}")
        if on_invalid not in ("raise", "hold"):
            raise ValueError(f"on_invalid = {on_invalid!r} is unknown; allowed: ['raise', 'hold']")
        if offset_correction not in OFFSET_MODES:
            raise ValueError(f"offset_correction = {offset_correction!r} is unknown; allowed: "
                             f"{list(OFFSET_MODES)}")
        check_scale(height_scale)
        self.offset_correction = offset_correction
        self.height_scale0 = float(height_scale)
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
        self._beta = 0.0              # observer state: sideslip at the CoG [rad]
        self._beta_d = 0.0            # its model rate, low-passed [rad/s]
        self._beta_out = 0.0          # the sideslip the roll model uses (blended, below)
        self._beta_d_out = 0.0
        self._beta_kin = None         # kinematic sideslip and its low-passed rate
        self._beta_kin_d = 0.0
        self._C = None
        self._F = 0.0
        self._phi = None
        self._phi_d = 0.0
        self._n = 0
        self._pred = (0.0, math.inf, 0.0, 0.0)
        self._curv_ahead = None      # the route's curvature ahead (preview), per update
        self._steer_prev = None
        self._steer_d = 0.0
        self._vy = None
        self.dropout_samples = 0     # updates with an optional channel dropped out (NaN)
        self.held_samples = 0        # rejected measurements answered by the last estimate
        self.stuck_samples = 0       # of which a required channel was stuck
        self._stuck = StuckDetector()
        self._slide = 0.0            # 0..1: the tyres saturate (low friction), see _slide_blend
        self._rear_slide = 0.0       # 0..1: the rear axle slides sideways, see _rear_slip
        self.height = HeightCorrector(self.height_scale0)   # online H correction
        self.last: Estimate | None = None

    def vehicle_params(self, tank_fill: float, cylinder_x_m: float) -> VehicleParams:
        src = self.params_source
        if isinstance(src, VehicleParams):
            return src
        return src.at(tank_fill, self.boom_folded, cylinder_x_m)

    def _bank_angles(self, z: dict, p: VehicleParams) -> tuple[float, float]:
        """Terrain bank angles in the roll and pitch projections (alpha_r, alpha_p).

        corrected: the IMU angles minus the body's own lean, so that each compliance is
        counted once (issue 13.1): k_r, calibrated from the tilt table's angle to LTR_La,
        already holds the roll on the suspension and the tyres. The suspension's roll and
        pitch come from the bellows; the tyres' roll (not measured) from the calibrated
        lean per unit LTR_La times the last estimate, and without bellows the whole lean
        the same way. seed: the IMU angles as printed.
        """
        roll, pitch = z["roll_rad"], z["pitch_rad"]
        if self.variant != "corrected":
            return roll, pitch
        ltr_prev = self.last.ltr_la if self.last is not None else 0.0
        if "bellows" in z:
            track = self._track if self._track else p.T_l + p.T_r
            susp_roll, susp_pitch = suspension_angles(z["bellows"], track, p.L_f + p.L_r)
            self._susp_roll = susp_roll           # also read by _correct_height
            return roll - susp_roll + p.lean_tyre * ltr_prev, pitch - susp_pitch
        return M.terrain_bank_roll(roll, p.lean_body, ltr_prev), pitch

    @staticmethod
    def _terrain_lateral_force(z: dict, alpha_r: float) -> float:
        """The IMU's lateral specific force turned from the body into the terrain's frame
        by the lean lambda = roll - alpha_r: f_y' = f_y cos(lambda) - f_z sin(lambda), with
        f_z ~ g cos(roll) cos(pitch) (at rest exactly g sin(alpha_r)), so that the roll
        forcing holds the lean once, through k_r (issue 13.1)."""
        lean = z["roll_rad"] - alpha_r
        f_z = M.G * math.cos(z["roll_rad"]) * math.cos(z["pitch_rad"])
        return z["acc_y_mps2"] * math.cos(lean) - f_z * math.sin(lean)

    def update(self, measurement, curvature_ahead=None) -> Estimate:
        """Advance the estimator to the measurement's time stamp; returns the estimate
        (a rejected measurement: see ``on_invalid``). ``curvature_ahead``: optional, the
        route's curvature [1/m, + left] at 0, 1, 2, ... m ahead of the machine
        (:data:`~estimator.prediction.PREVIEW_STEP_M`), for ``inputs="preview"``."""
        self._curv_ahead = checked_preview(curvature_ahead)
        try:
            z, dropped = validate(measurement, self._t)   # raises before any state changes
        except MeasurementError:
            if self.on_invalid == "raise":
                raise
            return self._hold(invalid_channels(measurement))
        stuck = self._stuck.update(z) if self.on_invalid == "hold" else ()
        if stuck:                       # online: a frozen sensor is not believed
            self.stuck_samples += 1
            return self._hold(stuck)
        self.dropout_samples += bool(dropped)
        p = self.vehicle_params(z["tank_fill"], z["cylinder_output_m"])
        correcting = self.offset_correction != "off" and "bellows" in z
        if self.offset_correction != "off" and self.height.scale != 1.0:
            p = p.with_height(p.H * self.height.scale)
        t = z["t_s"]
        dt = 0.01 if self._t is None else min(t - self._t, 0.2)
        g = self.gains
        self._input_rates(z, dt)
        self._rear_slip(z, dt)
        alpha_r, alpha_p = self._bank_angles(z, p)
        a_y = (self._terrain_lateral_force(z, alpha_r) if self.variant == "corrected"
               else z["acc_y_mps2"])
        a = dt / (g["tau_f_s"] + dt)
        self._ay += a * (a_y - self._ay)
        self._ax += a * (z["acc_x_mps2"] - self._ax)
        if self._C is None:
            # initial guess: C = c0 * (m g / 2), the mean axle load times a cornering
            # coefficient c0 [1/rad] (4-8 for agricultural tyres)
            self._C0 = M.axle_cornering_stiffness(self.c0_per_newton, p.m)
            self._C = self._C0
            self._r_hat = z["yaw_rate_radps"]
            self._ax, self._ay = z["acc_x_mps2"], a_y
        self._observer(z, p, alpha_r, dt)
        la, phi = self._roll(z, p, alpha_r, dt)
        lo = self._pitch(z, p, alpha_p)
        if correcting:
            self._correct_height(z, p, la, alpha_r, dt,
                                 trusted=not dropped and self._slide < 0.5)
        self._n += 1
        if self._n % self.predict_every == 1 or self.predict_every == 1:
            self._pred = self._predict(z, p, alpha_r, alpha_p, la, lo)
        self._t = t
        now = max(abs(la), abs(lo))
        pred, ttl, low, high = self._pred
        sliding = self._slide > 0.5 or self._rear_slide > 0.5
        est = Estimate(t, la, lo, phi, self._beta_out, self._F, self._C, max(pred, now),
                       ttl if now < self.ltr_limit else 0.0, ltr_pred_low=max(low, now),
                       ltr_pred_high=max(high, now),
                       quality=0.5 if (dropped or sliding) else 1.0,
                       faults=dropped, sliding=sliding,
                       height_scale=self.height.scale)
        self.last = est
        return est

    def _input_rates(self, z: dict, dt: float) -> None:
        """The filtered speed derivative (u_d of the roll and pitch equations) and steering
        rate (the prediction's extrapolation)."""
        a = dt / (self.gains["tau_u_s"] + dt)
        if self._u_prev is not None:
            self._u_d += a * ((z["speed_mps"] - self._u_prev) / dt - self._u_d)
        self._u_prev = z["speed_mps"]
        if self._steer_prev is not None:
            self._steer_d += a * ((z["steer_rad"] - self._steer_prev) / dt - self._steer_d)
        self._steer_prev = z["steer_rad"]

    def _correct_height(self, z, p: VehicleParams, la: float, alpha_r: float, dt: float,
                        trusted: bool) -> None:
        """One sample of the online H correction: the model's LTR_La against the
        suspension's (:func:`~estimator.offset.suspension_ltr`), on the bellows' roll
        that :meth:`_bank_angles` read for this sample (the seed variant reads it here)."""
        if self.variant != "corrected":
            track = self._track if self._track else p.T_l + p.T_r
            self._susp_roll, _ = suspension_angles(z["bellows"], track, p.L_f + p.L_r)
        self.height.update(la, suspension_ltr(self._susp_roll, p.lean_body, p.lean_tyre,
                                              alpha_r), dt, trusted)

    def _hold(self, faults: tuple = ()) -> Estimate:
        """The answer to a rejected measurement in ``on_invalid="hold"`` mode: the last
        estimate (before any: the at-rest prior, LTR 0), marked ``held``, quality 0 and the
        channels at fault."""
        self.held_samples += 1
        last = self.last or Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.inf)
        return dataclasses.replace(last, held=True, quality=0.0, faults=tuple(faults))

    # ---- roll model ---------------------------------------------------------------------
    def _roll(self, z, p: VehicleParams, alpha_r: float, dt: float) -> tuple[float, float]:
        """Roll angle phi_r, then F_Le +- F_Ri and LTR_La = (F_Le - F_Ri) / (F_Le + F_Ri).

        seed: integrate the phi_r equation (semi-implicit Euler, <= 5 ms sub-steps).
        corrected: quasi-static phi_r (phi_dd = phi_d = 0) with the model's roll forcing
        u psi_d cos b cos a_r + u_d b + u b_d + g sin a_r on the observer's sideslip (itself
        pulled towards the INS one) and the terrain bank. With k_r calibrated on the tilt
        table (k_r ~ m g H) the integrated equation is a ~0.37 Hz pendulum that lags the
        machine by ~0.7 s (docs/estimator.md), whose own roll mode is above 1 Hz. (The
        IMU's lateral specific force as the forcing was measured too: 2-4x larger steps
        before tip-up on the accidents, from the bumps and the IMU's lever arm.)
        """
        u = z["speed_mps"]
        r = z["yaw_rate_radps"]
        if self.variant == "seed":
            if self._phi is None:   # start at the quasi-static roll angle
                f = M.roll_forcing(math, u, 0.0, r, self._beta_out, 0.0, alpha_r)
                self._phi = M.roll_static_phi(math, f, r, alpha_r, p.H, p.m, p.k_r)
                self._phi_d = 0.0
            n_sub = max(1, int(math.ceil(dt / 0.005)))
            h = dt / n_sub
            phi, phi_d = self._phi, self._phi_d
            phi_dd = 0.0
            for _ in range(n_sub):
                phi_dd = M.roll_accel(math, phi, phi_d, u, self._u_d, r, self._beta_out,
                                      self._beta_d_out, alpha_r, p.H, p.m, p.k_r, p.b_r)
                phi_d += h * phi_dd
                phi += h * phi_d
        else:
            f = self._slide_blend(M.roll_forcing(math, u, self._u_d, r, self._beta_out,
                                                 self._beta_d_out, alpha_r), dt)
            phi = M.roll_static_phi(math, f, r, alpha_r, p.H, p.m, p.k_r)
            phi_d = phi_dd = 0.0
        self._phi, self._phi_d = phi, phi_d
        total, diff = M.roll_normal_forces(math, phi, phi_d, phi_dd, u, r, alpha_r, p.H, p.m,
                                           p.k_r, p.b_r, p.I_x, p.I_y, p.I_z, p.T_l, p.T_r)
        return clip_ltr(M.ltr_lateral(total, diff)), phi

    def _slide_blend(self, model_forcing: float, dt: float) -> float:
        """The roll forcing when the tyres saturate (issue 13, low friction): the model's
        forcing assumes the tyres deliver what the kinematics ask; a machine sliding down a
        wet slope gets less, and the IMU's lateral specific force (terrain frame) says how
        much. While the model's exceeds the measured one by more than SLIDE_EXCESS_MPS2
        (same sign), a 0.5 s low-pass moves the forcing to the measured one (25 % wet-grass
        slope: RMSE 0.19 -> 0.021; dry grass and the campaign unchanged)."""
        excess = abs(model_forcing) - abs(self._ay)
        target = 1.0 if (excess > SLIDE_EXCESS_MPS2 and model_forcing * self._ay > 0) else 0.0
        self._slide += dt / (SLIDE_TAU_S + dt) * (target - self._slide)
        return (1.0 - self._slide) * model_forcing + self._slide * self._ay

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
