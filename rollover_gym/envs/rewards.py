"""Named reward and cost terms (HighwayEnv style): each term is reported in ``info`` and
the reward (cost) is exactly their sum."""

from __future__ import annotations

import numpy as np

REWARD_TERMS = ("progress", "tracking", "intent", "smoothness")
COST_TERMS = ("ltr", "tip_up", "rollover", "boom_strike", "left_field")
TRACKING_SATURATION_M = 2.0     # the tracking term saturates this far off the path


def reward_terms(w, progress_m: float, max_progress_m: float, lateral_error_m: float,
                 applied, driver, previous) -> dict[str, float]:
    """The reward terms of one step with weights ``w`` (:class:`~.config.RewardConfig`):
    progress along the path (1 at full speed), squared lateral error (saturated),
    squared deviation from the driver's command and squared action rate."""
    return {"progress": w.w_progress * progress_m / max_progress_m,
            # saturated at 2 m off the path: bounded per step like the other terms (an
            # unbounded square gave -40 000 per episode to a machine that slid off its
            # path, and VecNormalize's return scale then flattened every other reward)
            "tracking": -w.w_tracking * min((lateral_error_m / TRACKING_SATURATION_M) ** 2,
                                            1.0),
            "intent": -w.w_intent * float(np.sum((applied - driver) ** 2)) / 3.0,
            "smoothness": -w.w_smoothness * float(np.sum((applied - previous) ** 2)) / 3.0}


def zero_terms(names) -> dict[str, float]:
    return {k: 0.0 for k in names}


class CostTerms:
    """The safety cost from the true LTR and the one-off events of an episode."""

    def __init__(self, cost_config):
        self.cc = cost_config
        self.events_seen: set[str] = set()

    def __call__(self, truth) -> dict[str, float]:
        cc = self.cc
        worst = max(abs(truth.ltr_la), abs(truth.ltr_lo))
        if cc.mode == "indicator":
            c_ltr = 1.0 if worst > cc.ltr_limit else 0.0
        else:
            c_ltr = max(0.0, worst - cc.ltr_limit) / (1.0 - cc.ltr_limit)
        out = {"ltr": c_ltr}
        for ev, wgt in (("tip_up", cc.w_tip_up), ("rollover", cc.w_rollover),
                        ("boom_strike", cc.w_boom_strike), ("left_field", cc.w_left_field)):
            happened = getattr(truth, ev)
            out[ev] = wgt if (happened and ev not in self.events_seen) else 0.0
            if happened:
                self.events_seen.add(ev)
        return out
