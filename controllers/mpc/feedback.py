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

**The diagonal rows' own tube** (decision 85, ``diagonal_tube="row"``, the default). A
wheel lifts where s1 LTR_La + s2 LTR_Lo reaches 1 (``MPCModel.ltr_rows``); that row's model
error is s1 e_La + s2 e_Lo, whose spread is sqrt(var_La + var_Lo + 2 s1 s2 cov), not
sigma_La + sigma_Lo (the sum assumed the two errors perfectly correlated with the row's
signs). So the sum rows (+,+)/(-,-) are tightened by 2 x the spread of e_La + e_Lo, the
difference rows by that of e_La - e_Lo, each at most t_La + t_Lo (never more than before).
Braking downhill into a bend (``acc_downhill_turn_braking``) the two errors ran with
correlation -0.7 to -0.9: where t_La + t_Lo exceeded 0.3, the active row's own spread was
0.27 on average against 0.44, and the sum, at both bounds (0.25 + 0.25 of the diagonal's
0.9), had left no plan but a stop in the bend. ``"sum"``: t_La + t_Lo on every diagonal
row (the design before, except that the rest floor's cap, ``.recovery.cap_tightening``,
now caps each row by its own room instead of scaling both axes' tightenings down).
"""

from __future__ import annotations

import numpy as np

BIAS_MODES = ("one_sided", "two_sided")
SPREAD_MODES = ("spread", "excess", "denoised")
DIAGONAL_TUBES = ("row", "sum")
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
    """``update(est, model_now)`` once per control step -> (bias, tightening): the bias a
    (LTR_La, LTR_Lo) pair, the tightening (t_La, t_Lo, t_sum, t_diff), the last two of the
    diagonal rows s1 = s2 and s1 = -s2 (``MPCModel.ltr_rows``)."""

    def __init__(self, ctrl_dt_s: float, bias_max: float, tighten_max: float,
                 mode: str = "one_sided", spread_mode: str = "spread",
                 diagonal_tube: str = "row"):
        self.dt, self.bias_max, self.tighten_max = float(ctrl_dt_s), bias_max, tighten_max
        self.mode, self.spread_mode, self.diagonal_tube = mode, spread_mode, diagonal_tube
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
        sigma = self._spreads(np.asarray(self._resid))
        t_axes = np.minimum(self.tighten_max, 2.0 * sigma[:2])
        t_diagonal = np.minimum(t_axes.sum(), 2.0 * sigma[2:])
        if self.diagonal_tube == "sum":
            t_diagonal[:] = t_axes.sum()
        bias = self.bias.copy()
        if self.mode == "one_sided":
            # off at once where the estimate falls below the model (a low-pass of only the
            # excess, fading in and out over tau, was measured too: it let the bumpy
            # cross-slope and the U-turn on 30 % reach 1.00 again)
            bias = np.where(np.abs(est) > np.abs(model_now), bias, 0.0)
        return bias, np.concatenate([t_axes, t_diagonal])

    def _spreads(self, r) -> np.ndarray:
        """The spread of the residual rows ``r`` (LTR_La, LTR_Lo) by ``spread_mode``, of
        each axis and of their sum and difference (the diagonal rows' errors): 4 values,
        0 with too few rows. "excess" (magnitudes, >= 0) counts the sum for both."""
        if len(r) <= 4:
            return np.zeros(4)
        both = r[:, 0] + r[:, 1]
        r4 = np.column_stack([r, both, both if self.spread_mode == "excess" else r[:, 0] - r[:, 1]])
        if self.spread_mode == "spread":
            return np.std(r4, axis=0)
        if self.spread_mode == "denoised":
            return denoised_spread(r4)
        return np.sqrt(np.mean(r4 ** 2, axis=0))
