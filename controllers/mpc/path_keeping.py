"""Path keeping in the MPC (issue 16.4): what the controller feeds the NLP's corridor and
terminal set (``MPCModel.corridor_constraints``, ``terminal_corridor``,
``terminal_constraints``) with ``MPCController(path_keeping=True)``.

* **the corridor** |e_y| <= half-width + se, soft (weight ``MPCWeights.corridor`` on
  se + se^2): a sprayer that leaves its tramline drives over the crop, so where the LTR
  constraint binds the plan should slow down rather than widen the bend;
* **the terminal set**: at the horizon's end the machine must be able to take the
  sharpest bend just beyond it at its terminal speed, and may not point off the path;
* **the preview at the plan's speeds**: the curvature at the points the plan will reach,
  not at a constant speed.
"""

from __future__ import annotations

import numpy as np

# the deceleration over which the terminal set looks beyond the horizon (half the
# machine's braking limit: the plan beyond is not optimised, it should be comfortable)
TERMINAL_DECEL_MPS2 = 1.5
PREVIEW_MIN_SPEED_MPS = 0.5   # the slowest speed the path is previewed at (a crawl)
CORRIDOR_WIDENING = 3.0       # outside the corridor it widens by 3 x the excess


def corridor_half_widths(N: int, corridor_m: float, lateral_error_m: float) -> np.ndarray:
    """The corridor's half-width at each predicted point [m]: ``corridor_m``, widened by
    CORRIDOR_WIDENING x the present excess where the machine is already outside it. The
    corridor prevents leaving the path; getting back is the path weight's job: outside a
    fixed corridor every move first widens the error (heading out, at full lock on a
    U-turn), so standing still was the cheapest plan and the MPC parked 2.3 m off the
    path for good."""
    excess = max(0.0, abs(float(lateral_error_m)) - corridor_m)
    return np.full(N, corridor_m + CORRIDOR_WIDENING * excess)


def positions_ahead(N: int, dt: float, v_hi: float, plan_speeds=None) -> np.ndarray:
    """Where along the path [m from now] the plan's N points will be: at the last plan's
    shifted speeds ``plan_speeds`` (at least PREVIEW_MIN_SPEED_MPS) where given, else at
    the constant ``v_hi`` (the higher of the measured and commanded speed: the default
    MPC's preview, conservative: a slower plan meets the bends later than predicted).
    Previewing at ``v_hi`` had a plan at 5.7 m/s believe a 7 m bend began 1.2 s earlier
    than it would, and steer in early."""
    if plan_speeds is None:
        return np.cumsum(np.full(N, dt * v_hi)) - dt * v_hi
    v = np.maximum(np.asarray(plan_speeds, dtype=float)[:N], PREVIEW_MIN_SPEED_MPS)
    return np.concatenate(([0.0], np.cumsum(dt * v[:-1])))


def sharpest_bend_beyond(env, start_m: float, speed_mps: float) -> float:
    """The signed curvature [1/m] of the sharpest bend within the braking distance (at
    TERMINAL_DECEL_MPS2, + 2 m) beyond ``start_m`` along the path (the terminal set's)."""
    reach_m = speed_mps ** 2 / (2.0 * TERMINAL_DECEL_MPS2) + 2.0
    kappa, _ = env.path_preview(start_m + np.arange(0.0, reach_m + 1.0, 1.0))
    return float(kappa[int(np.argmax(np.abs(kappa)))])


STALL_SPEED_MPS = 0.2   # below this (measured and commanded) the machine is standing
CRAWL_SPEED_MPS = 1.0   # below this and 0.3 x the driver's intent it crawls ...
CRAWL_LTR_ROOM = 0.2    # ... which is a stall too while the plan's |LTR| is this far below
STALL_S = 2.0           # standing this long while the driver wants to go: a stall
RELEASE_M = 8.0         # the path terms are off until the machine has moved this far


class StallGuard:
    """Breaks the path terms' deadlock. Off the path and pointing away from a bend tighter
    than it can turn back into, every move widens the error, so a plan that keeps the path
    stands still for good (`gen_acc_s1000_000`: 17 s at 1.5 m off the path, heading 0.75
    rad away, full lock). When the machine has stood STALL_S while the driver's speed
    intent is above 1 m/s, and no recovery stop holds it, the path terms are dropped
    until it has travelled RELEASE_M: it follows the driver (who loops back) within the
    same |LTR| limits, as the MPC without path keeping does (its path weight,
    RELEASED_PATH_WEIGHT, and no corridor). Crawling counts too where the load transfer
    is not the reason: below CRAWL_SPEED_MPS and 0.3 x the intent while the last plan's
    max |LTR| stays CRAWL_LTR_ROOM below the limit. `acc_boom_raised_turn_cross25` crawled
    at 0.1-0.6 m/s for 15 s at full lock, |LTR| <= 0.35, until the time ran out; released,
    it ends at 23.9 s on the tramline (0.81 m), max 0.62."""

    def __init__(self, dt_s: float):
        self.dt_s = float(dt_s)
        self.reset()

    def reset(self) -> None:
        self.stood_s, self.release_left_m, self.releases = 0.0, 0.0, 0

    def update(self, speed_mps: float, last_cmd_mps: float, intent_mps: float,
               held: bool, ltr_room: float = 0.0) -> bool:
        """True while the path terms are off (call once a control step); ``ltr_room``:
        the limit minus the last plan's max |LTR|."""
        if self.release_left_m > 0.0:
            self.release_left_m -= self.dt_s * max(0.0, speed_mps)
            return self.release_left_m > 0.0
        crawling = (speed_mps < CRAWL_SPEED_MPS and speed_mps < 0.3 * intent_mps
                    and ltr_room > CRAWL_LTR_ROOM)
        standing = ((speed_mps < STALL_SPEED_MPS and last_cmd_mps < STALL_SPEED_MPS)
                    or crawling) and intent_mps > 1.0 and not held
        self.stood_s = self.stood_s + self.dt_s if standing else 0.0
        if self.stood_s >= STALL_S:
            self.stood_s, self.release_left_m = 0.0, RELEASE_M
            self.releases += 1
            return True
        return False


def path_term_parameters(guard: StallGuard | None, N: int, corridor_m: float, w_path: float,
                         lateral_error_m: float, speed_mps: float, last_cmd_mps: float,
                         intent_mps: float, held: bool, ltr_room: float = 0.0
                         ) -> tuple[list, np.ndarray]:
    """(``w_path``, ``corridor``) of the NLP this step: the path weight and the corridor's
    half-widths, both off while ``guard`` releases a stall; without a guard (no path
    keeping: the NLP has no corridor rows) the weight as it is."""
    if guard is None:
        return [w_path], np.full(N, corridor_m)
    if guard.update(speed_mps, last_cmd_mps, intent_mps, held, ltr_room):
        return [min(w_path, RELEASED_PATH_WEIGHT)], np.full(N, RELEASED_CORRIDOR_M)
    return [w_path], corridor_half_widths(N, corridor_m, lateral_error_m)


RELEASED_CORRIDOR_M = 1e3     # a corridor that never binds
# the path weight while released: the default MPC's (which does not stall there; with
# 0 the machine slid 25-32 m off the path on wet grass, against 7-8 m by default)
RELEASED_PATH_WEIGHT = 0.5


YAW_GAIN_RANGE = (0.5, 1.3)   # the measured/kinematic yaw-rate ratio is clipped to this
YAW_GAIN_TAU_S = 1.0          # its low-pass while turning (> 1 m/s, |r_kin| > 0.05 rad/s)
YAW_GAIN_RELAX_S = 3.0        # ... and back to 1 when not turning


class YawGainObserver:
    """The machine's yaw rate over the kinematic bicycle's, r / (v tan(delta) / L), low-passed
    while it turns: the path prediction's ``yaw_gain``. On the 7 m bend at 25 km/h the
    machine yawed 0.83 x the kinematic rate at 5.8 m/s, 0.95 x at 4.6 m/s."""

    def __init__(self, dt_s: float, wheelbase_m: float):
        self.dt_s, self.wheelbase_m = float(dt_s), float(wheelbase_m)
        self.reset()

    def reset(self) -> None:
        self.gain = 1.0

    def update(self, speed_mps: float, steer_rad: float, yaw_rate_radps: float) -> float:
        r_kin = float(speed_mps) * np.tan(float(steer_rad)) / self.wheelbase_m
        if speed_mps > 1.0 and abs(r_kin) > 0.05:
            ratio = float(np.clip(float(yaw_rate_radps) / r_kin, *YAW_GAIN_RANGE))
            tau = YAW_GAIN_TAU_S
        else:
            ratio, tau = 1.0, YAW_GAIN_RELAX_S
        self.gain += self.dt_s / tau * (ratio - self.gain)
        return self.gain


def plan_ltr_room(predicted_ltr, last_plan, limit: float) -> float:
    """The limit minus the max |LTR_La|, |LTR_Lo| of the last plan (0 without one)."""
    if last_plan is None or last_plan[0] is None:
        return 0.0
    la, lo = (float(np.abs(np.asarray(a)).max()) for a in predicted_ltr(*last_plan))
    return limit - max(la, lo)
