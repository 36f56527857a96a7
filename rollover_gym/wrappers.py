"""Safe-RL conventions around ``SprayerRollover-v0``.

The env keeps Gymnasium's 5-tuple and reports the safety cost in ``info["cost"]`` (the
safety-gymnasium convention inside a 5-tuple). Safe-RL libraries in the safety-gymnasium
shape (OmniSafe, FSRL, ...) step a 6-tuple instead::

    obs, reward, cost, terminated, truncated, info = env.step(action)

=========================  ==============================================================
wrapper                    what it does
=========================  ==============================================================
``SafetyGymnasiumStep``    5-tuple with ``info["cost"]`` -> the 6-tuple (cost also kept in
                           ``info``)
``FromSafetyGymnasium``    the 6-tuple -> 5-tuple with ``info["cost"]`` (for tools that
                           expect Gymnasium's API, e.g. SB3 on a safety-gymnasium env)
``LagrangianCostWrapper``  reward - lambda * cost, the multiplier set from outside (dual
                           ascent: ``train.callbacks.LagrangianCallback``)
=========================  ==============================================================

A recipe for a Lagrangian safe-RL loop in the 6-tuple shape is in docs/training.md
("Safe-RL conventions"); ``tests/test_env.py`` runs it.
"""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np


class SafetyGymnasiumStep(gym.Wrapper):
    """``step`` returns ``(obs, reward, cost, terminated, truncated, info)``."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, float(info["cost"]), terminated, truncated, info


class FromSafetyGymnasium(gym.Wrapper):
    """A 6-tuple env seen through Gymnasium's 5-tuple: the cost goes to ``info["cost"]``."""

    def step(self, action):
        obs, reward, cost, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "cost": float(cost)}


class LagrangianCostWrapper(gym.Wrapper):
    """reward - lambda * info["cost"]; keeps the recent episode costs for the dual update

        lambda <- max(0, lambda + lr (mean episode cost - d))      (Altman 1999; Ray et al. 2019)

    done by ``train.callbacks.LagrangianCallback``; ``lr = 0`` is plain reward shaping."""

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
