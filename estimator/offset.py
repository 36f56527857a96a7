"""Online correction of the CoG height H from the suspension (issue 13, the seed's §3.3 and
Figure 12 offset: "the numerical values of the load transfers ... show an offset").

The closed-loop sensitivity study (docs/estimator.md, ``tools/warning_report.py
--mismatch``) found H the parameter that moves the warning: 10 % low, the road accidents
are warned 0.4 s after the truth. H cannot be seen from the inertial channels alone (the
static periods on a known slope identify k_r / H only together), but the four bellows
heights that the Raptor's campaign measured (seed §3.1, Figure 6a) hold a second,
H-free reading of the lateral load transfer:

    LTR_susp = -roll_susp / (lean_susp cos alpha_r),   lean_susp = lean_body - lean_tyre

The body's roll on its bellows and roll stabiliser is the sprung mass's roll moment over
the suspension's roll stiffness, and that moment is the load transfer's sprung share:
lean_susp (calibrated on the tilt table with the other maps, per configuration) does not
depend on where the CoG is (cos alpha_r: :func:`suspension_ltr`). A CoG 10 % higher
moves the sprung share of the moment by < 1 % (the axles are low and light). On the
shipped campaign LTR_susp / LTR_true is 0.97-1.01 (least squares over |LTR| 0.15-0.7),
RMS 0.02-0.03; on the tilt table at 3-14 deg within 0.5 %.

LTR_susp is not used as the estimate: it is quasi-static, the suspension's heave and
roll modes (~1.2 Hz) and the bumps ring in it, and a real air suspension's levelling
valves re-centre it within tens of seconds (the simulator has none). It corrects the
model's H slowly, in quasi-static samples only: both readings low-passed alike
(``FILTER_TAU_S``), |LTR_susp| in [``REF_MIN``, ``REF_MAX``] (a clear load transfer
below wheel lift), the same sign as the model's, changing slower than ``RATE_MAX``, the
tyres gripping (not sliding) and every channel fine. The model's LTR grows as ~H^2
(phi ~ m H f / k_r, the arm H sin phi), hence the update of the scale c = H_used / H_map

    c <- c * exp(dt / TAU_S * 0.5 * ln(LTR_susp / LTR_model)),   c in SCALE_RANGE,

a first-order approach to agreement with a time constant of TAU_S seconds of
quasi-static load transfer (not of wall time: a straight on flat ground teaches nothing
and forgets nothing).
"""

from __future__ import annotations

import math

OFFSET_MODES = ("off", "suspension")
TAU_S = 8.0                  # [s] of gated samples for 63 % of a correction
FILTER_TAU_S = 0.5           # [s] low-pass of both LTR readings (suspension modes ~1.2 Hz)
REF_MIN, REF_MAX = 0.15, 0.75    # |LTR_susp| where it is believed (a clear transfer, no lift)
MODEL_MIN = 0.05             # |LTR_model| below this: no ratio
RATE_MAX = 0.3               # [1/s] |d LTR_susp / dt| (filtered): quasi-static only
SCALE_RANGE = (0.75, 1.33)   # the correction stays a correction (H within -25 % ... +33 %)


def check_scale(scale: float, name: str = "height_scale") -> None:
    """A start value of the correction must lie within SCALE_RANGE (named error)."""
    lo, hi = SCALE_RANGE
    if not (isinstance(scale, (int, float)) and lo <= scale <= hi):
        raise ValueError(f"{name} = {scale!r} is outside the allowed range [{lo}, {hi}]")


def suspension_ltr(roll_susp_rad: float, lean_body: float, lean_tyre: float,
                   bank_rad: float = 0.0) -> float | None:
    """The lateral load transfer read from the body's roll on its suspension (left higher:
    roll > 0, the right side loaded: LTR_La < 0); None where the maps hold no suspension
    compliance (lean_body <= lean_tyre).

    The suspension deflects with the load *difference* F_Le - F_Ri, and LTR_La is that over
    the total, m g cos(alpha_r) at rest on a bank: the lean per unit LTR_La calibrated at
    3-6 deg (cos ~ 1) is therefore divided by cos(alpha_r). Without it the reading fell to
    0.968 of the truth at 14 deg on the tilt table (0.999 at 6 deg), the cos ratio."""
    lean_susp = lean_body - lean_tyre
    if not lean_susp > 1e-4:
        return None
    return -roll_susp_rad / (lean_susp * math.cos(bank_rad))


class HeightCorrector:
    """The scale c of the CoG height (``scale``), learnt from :func:`suspension_ltr`.

    ``update(ltr_model, ltr_susp, dt, trusted)`` once per estimator update; ``ltr_susp``
    None (no bellows in this sample) skips it. ``gated_s`` is the time the correction has
    learnt from. ``scale`` starts at ``scale0`` (1: the maps; a value learnt on an earlier
    drive of the same machine carries the correction over) at every :meth:`reset`.
    """

    def __init__(self, scale0: float = 1.0):
        check_scale(scale0)
        self.scale0 = float(scale0)
        self.reset()

    def reset(self) -> None:
        self.scale = self.scale0
        self.gated_s = 0.0
        self._ref: float | None = None
        self._model = 0.0

    def update(self, ltr_model: float, ltr_susp: float | None, dt: float,
               trusted: bool) -> float:
        """One sample; returns the scale for the next update."""
        if ltr_susp is None or not (math.isfinite(ltr_susp) and math.isfinite(ltr_model)):
            return self.scale
        if self._ref is None:
            self._ref, self._model = ltr_susp, ltr_model
            return self.scale
        a = dt / (FILTER_TAU_S + dt)
        ref_prev = self._ref
        self._ref += a * (ltr_susp - self._ref)
        self._model += a * (ltr_model - self._model)
        ref, model = self._ref, self._model
        ref_rate = (ref - ref_prev) / max(dt, 1e-6)      # of the low-passed reading
        if (trusted and REF_MIN <= abs(ref) <= REF_MAX and abs(model) >= MODEL_MIN
                and ref * model > 0 and abs(ref_rate) <= RATE_MAX):
            step = dt / TAU_S * 0.5 * math.log(ref / model)
            lo, hi = SCALE_RANGE
            self.scale = min(hi, max(lo, self.scale * math.exp(step)))
            self.gated_s += dt
        return self.scale
