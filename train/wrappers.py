"""Training wrappers: random scenarios per episode, and the Lagrangian cost penalty
(``rollover_gym.wrappers.LagrangianCostWrapper``, re-exported here).

``LagrangianCostWrapper`` turns the constrained problem max E[R] s.t. E[C] <= d (C the
episode cost from ``info["cost"]``, d the budget) into max E[R - lambda C] with the
multiplier lambda >= 0 updated by dual ascent (``LagrangianCallback``, after each rollout
for PPO, every ``update_every`` steps for SAC):

    lambda <- max(0, lambda + lr (mean episode cost - d))          (Altman 1999; Ray et al. 2019)

With ``lr = 0`` it is plain reward shaping with a fixed penalty weight, the alternative
compared in docs/training.md.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from rollover_gym.wrappers import LagrangianCostWrapper  # noqa: F401  (re-exported)

from .distribution import sample_training_scenario


class RandomScenarioWrapper(gym.Wrapper):
    """Each reset draws a new training scenario (``train.distribution``) from the env's
    seeded generator: the same seed gives the same sequence of scenarios."""

    def __init__(self, env):
        super().__init__(env)
        self._draws = 0
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed=None, options=None):
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        sc = sample_training_scenario(self._rng, self._draws)
        self._draws += 1
        return self.env.reset(seed=seed if seed is not None else int(self._rng.integers(2**31)),
                              options={**(options or {}), "scenario": sc})
