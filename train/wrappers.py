"""Training wrappers: random scenarios per episode, and the Lagrangian cost penalty.

``LagrangianCostWrapper`` turns the constrained problem max E[R] s.t. E[C] <= d (C the
episode cost from ``info["cost"]``, d the budget) into max E[R - lambda C] with the
multiplier lambda >= 0 updated by dual ascent (``LagrangianCallback``, after each rollout
for PPO, every ``update_every`` steps for SAC):

    lambda <- max(0, lambda + lr (mean episode cost - d))          (Altman 1999; Ray et al. 2019)

With ``lr = 0`` it is plain reward shaping with a fixed penalty weight, the alternative
compared in docs/training.md.
"""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np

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


class LagrangianCostWrapper(gym.Wrapper):
    """reward - lambda * info["cost"]; keeps the recent episode costs for the dual update."""

    def __init__(self, env, multiplier: float = 1.0, window: int = 50):
        super().__init__(env)
        if not np.isfinite(multiplier) or multiplier < 0:
            raise ValueError(f"multiplier = {multiplier!r} must be finite and >= 0")
        self.multiplier = float(multiplier)
        self.episode_costs: deque = deque(maxlen=window)
        self._ep_cost = 0.0

    def set_multiplier(self, value: float) -> None:
        self.multiplier = float(value)

    def pop_episode_costs(self) -> list[float]:
        out = list(self.episode_costs)
        self.episode_costs.clear()
        return out

    def reset(self, **kw):
        self._ep_cost = 0.0
        return self.env.reset(**kw)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        c = float(info["cost"])
        self._ep_cost += c
        if term or trunc:
            self.episode_costs.append(self._ep_cost)
        info = {**info, "lagrangian_multiplier": self.multiplier}
        return obs, float(r) - self.multiplier * c, term, trunc, info
