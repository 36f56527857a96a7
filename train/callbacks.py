"""Dual ascent on the Lagrange multiplier (works with PPO and SAC, any VecEnv)."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class LagrangianCallback(BaseCallback):
    """lambda <- clip(lambda + lr (mean episode cost - budget), 0, max); logged as
    ``lagrangian/multiplier`` and ``lagrangian/episode_cost``.

    PPO: updated at the end of each rollout. SAC (off-policy, no rollouts of fixed length):
    every ``update_every`` environment steps. ``lr = 0``: a fixed penalty (reward shaping).
    """

    def __init__(self, budget: float = 0.0, lr: float = 0.05, init: float = 1.0,
                 max_multiplier: float = 100.0, update_every: int = 2048, verbose: int = 0):
        super().__init__(verbose)
        if budget < 0 or lr < 0 or init < 0 or max_multiplier <= 0:
            raise ValueError("budget, lr, init must be >= 0 and max_multiplier > 0")
        self.budget, self.lr, self.multiplier = budget, lr, init
        self.max_multiplier = max_multiplier
        self.update_every = update_every
        self.history: list[tuple[int, float, float]] = []   # (steps, multiplier, mean cost)
        self._last = 0

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_multiplier", self.multiplier)

    def _update(self) -> None:
        costs = [c for lst in self.training_env.env_method("pop_episode_costs") for c in lst]
        if not costs:
            return
        mean_cost = float(np.mean(costs))
        self.multiplier = float(np.clip(self.multiplier + self.lr * (mean_cost - self.budget),
                                        0.0, self.max_multiplier))
        self.training_env.env_method("set_multiplier", self.multiplier)
        self.logger.record("lagrangian/multiplier", self.multiplier)
        self.logger.record("lagrangian/episode_cost", mean_cost)
        self.history.append((self.num_timesteps, self.multiplier, mean_cost))

    def _on_rollout_end(self) -> None:
        if not hasattr(self.model, "replay_buffer"):      # on-policy (PPO)
            self._update()

    def _on_step(self) -> bool:
        if hasattr(self.model, "replay_buffer") and self.num_timesteps - self._last >= self.update_every:
            self._last = self.num_timesteps
            self._update()
        return True
