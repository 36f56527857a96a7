"""When no move satisfies the MPC's |LTR| constraint: detection and recovery (issue 16.7).

The soft constraint keeps the NLP feasible whatever the state, so "infeasible" has to be
decided outside it. The test is the **rest floor**: the prediction model's load transfer
of the machine standing where it is, boom at the safe height, plus the estimator's offset
``bias`` (as in the constraint). Standing still with the boom down is the least load
transfer a plan on this ground can reach without leaving the path; if even that exceeds
the limit, no plan that keeps the path satisfies it, and the optimiser only trades path
error against slack: on a 35 % traverse it turned 51° downhill, parked 7.3 m off the
tramline at full lock with the boom still at 2.8 m, and never finished (constraint active
in 1 053 of 1 080 steps).

Two parts:

* the **tightening** (2 sigma of the model error while moving, ``.feedback``)
  is capped so that it never makes the rest floor infeasible (:func:`cap_tightening`): it
  measures the error of the dynamic prediction, which standing still removes, and
  uncapped it had the optimiser swerve for slack on ground where stopping is safe;
* where the floor itself exceeds the limit, the **recovery** is the least-violation plan
  that keeps the path: brake to a stop at :data:`RECOVERY_DECEL_MPS2` (half the braking
  limit: less pitch transfer on the slope), the driver's steering (who follows the path),
  the boom lowered to the safe height; the machine waits there for the operator. It
  starts after the floor has been above the limit for :data:`ENTER_S` (one noisy offset
  estimate must not stop the machine) and ends only when the floor has been
  :data:`EXIT_MARGIN` below it for :data:`EXIT_S`.
"""

from __future__ import annotations

ENTER_S = 0.5              # rest floor above the limit this long before the recovery starts
EXIT_MARGIN = 0.05         # ... and this far below the limit ...
EXIT_S = 1.0               # ... this long before it ends
RECOVERY_DECEL_MPS2 = 1.5  # the stop's deceleration (the machine's limit is 3 m/s^2)


def rest_floor_excess(la: float, lo: float, limit: float, diagonal_limit: float) -> float:
    """How far the rest floor ``la``/``lo`` (the model's LTR at rest, boom at the safe
    height, offset included) exceeds the tightest of the MPC's untightened constraints
    (> 0: no plan that keeps the path satisfies them; ``MPCModel._build``'s forms)."""
    return max(abs(la) - limit, abs(lo) - limit, abs(la) + abs(lo) - diagonal_limit)


def cap_tightening(la: float, lo: float, tighten, limit: float,
                   diagonal_limit: float) -> tuple[float, float, float, float]:
    """The tightening (t_la, t_lo, t_sum, t_diff) reduced so that the rest floor ``la``/
    ``lo`` still meets every tightened constraint (never below 0): |la| + t_la <= limit,
    |lo| + t_lo <= limit, |la + lo| + t_sum and |la - lo| + t_diff <= diagonal_limit
    (``MPCModel.ltr_rows``)."""
    t_la = min(float(tighten[0]), max(0.0, limit - abs(la)))
    t_lo = min(float(tighten[1]), max(0.0, limit - abs(lo)))
    t_sum = min(float(tighten[2]), max(0.0, diagonal_limit - abs(la + lo)))
    t_diff = min(float(tighten[3]), max(0.0, diagonal_limit - abs(la - lo)))
    return t_la, t_lo, t_sum, t_diff


class InfeasibleRecovery:
    """The recovery's state machine: ``update(excess)`` once per control step returns
    whether the recovery is active; ``steps`` and ``entries`` count it over an episode."""

    def __init__(self, ctrl_dt_s: float):
        self.enter_steps = max(1, round(ENTER_S / ctrl_dt_s))
        self.exit_steps = max(1, round(EXIT_S / ctrl_dt_s))
        self.reset()

    def reset(self) -> None:
        self.active = False
        self.steps = self.entries = 0
        self._above = self._below = 0
        self.last_excess = float("nan")

    def update(self, excess: float) -> bool:
        self.last_excess = float(excess)
        if not self.active:
            self._above = self._above + 1 if excess > 0.0 else 0
            if self._above >= self.enter_steps:
                self.active, self._below = True, 0
                self.entries += 1
        else:
            self._below = self._below + 1 if excess < -EXIT_MARGIN else 0
            if self._below >= self.exit_steps:
                self.active, self._above = False, 0
        self.steps += int(self.active)
        return self.active
