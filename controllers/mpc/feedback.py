"""Offset-free MPC: the estimator-minus-model LTR offset and the tightening by its spread.

The estimator's LTR (dynamic roll/pitch, seed §2.1) minus the prediction model's
quasi-static one at the current state is low-passed (tau 0.5 s), bounded to +-bias_max and
held over the horizon (``bias``); the spread of the raw offset over the last 2 s tightens
the constraint by 2 sigma (``tighten``, <= tighten_max; tube-style).

``mode="one_sided"`` (the default since 2026-12-17) applies the offset only where the
estimator reads more load transfer than the model: in a U-turn across a 30 % slope
(``acc_field_uturn_downhill_cross30``) the estimate lagged the truth by 0.3-0.4 (0.58 at a
true 1.00) while the model read 0.16 more; two-sided, the offset pulled the prediction
down to the estimate, a wheel lifted and the boom struck the ground. One-sided, the worse
of the two is planned against (max |LTR| 0.62, no strike). ``"two_sided"``: the model
always follows the estimator (the design before).

``spread_mode="excess"`` (opt-in) tightens by 2 x the RMS of the estimator's excess over
the model, max(0, |est| - |model|), instead of 2 sigma of the raw offset: at a bend's
entry the kinematic model leads the machine's yaw and reads more than the estimate, and
that spread (0.09 -> 0.17 in 0.25 s on the transport U-turn) tightened a model that was
already the conservative one.

``spread_mode="denoised"`` (opt-in) tightens by 2 x the raw offset's spread less its white
part (:func:`denoised_spread`): on a 32 % uphill start the estimate's LTR_Lo jitters by
sigma ~0.03 from the sensors' noise alone, and the default spread tightened by 0.06 a
constraint that the machine's static load transfer already held at 0.46 of 0.65.
"""

from __future__ import annotations

import numpy as np

BIAS_MODES = ("one_sided", "two_sided")
SPREAD_MODES = ("spread", "excess", "denoised")
BIAS_TAU_S = 0.5            # low-pass of the offset
SPREAD_WINDOW_S = 2.0       # the raw offset's window for the 2 sigma tightening


def denoised_spread(resid) -> np.ndarray:
    """The spread of the offsets ``resid`` (rows: control steps) less their white part:
    sqrt(max(0, var(r) - var(diff r) / 2)) per column. White noise e of variance s^2 has
    var(diff e) = 2 s^2, while an offset that drifts over many steps (a model error)
    hardly changes from one step to the next (the difference-based noise variance of von
    Neumann, 1941)."""
    r = np.asarray(resid, dtype=float)
    noise_var = 0.5 * np.var(np.diff(r, axis=0), axis=0)
    return np.sqrt(np.maximum(0.0, np.var(r, axis=0) - noise_var))


class OffsetFeedback:
    """``update(est, model_now)`` once per control step -> (bias, tightening), each a
    (LTR_La, LTR_Lo) pair."""

    def __init__(self, ctrl_dt_s: float, bias_max: float, tighten_max: float,
                 mode: str = "one_sided", spread_mode: str = "spread"):
        self.dt, self.bias_max, self.tighten_max = float(ctrl_dt_s), bias_max, tighten_max
        self.mode, self.spread_mode = mode, spread_mode
        self.reset()

    def reset(self) -> None:
        self.bias = np.zeros(2)
        self._resid: list[np.ndarray] = []

    def update(self, est, model_now) -> tuple[np.ndarray, np.ndarray]:
        est, model_now = np.asarray(est, dtype=float), np.asarray(model_now, dtype=float)
        raw = np.clip(est - model_now, -self.bias_max, self.bias_max)
        a = self.dt / (BIAS_TAU_S + self.dt)
        self.bias = (1 - a) * self.bias + a * raw
        # "excess": only the estimator's excess over the model counts (the one-sided
        # offset's view: where the model reads more, it is already the conservative one)
        self._resid.append(raw if self.spread_mode == "spread"
                           else np.maximum(0.0, np.abs(est) - np.abs(model_now)))
        del self._resid[:-int(round(SPREAD_WINDOW_S / self.dt))]
        r = np.asarray(self._resid)
        if len(self._resid) <= 4:
            sigma = np.zeros(2)
        elif self.spread_mode == "spread":
            sigma = np.std(r, axis=0)
        elif self.spread_mode == "denoised":
            sigma = denoised_spread(r)
        else:
            sigma = np.sqrt(np.mean(r ** 2, axis=0))
        bias = self.bias.copy()
        if self.mode == "one_sided":
            # off at once where the estimate falls below the model (a low-pass of only the
            # excess, fading in and out over tau, was measured too: it let the bumpy
            # cross-slope and the U-turn on 30 % reach 1.00 again)
            bias = np.where(np.abs(est) > np.abs(model_now), bias, 0.0)
        return bias, np.minimum(self.tighten_max, 2.0 * sigma)
