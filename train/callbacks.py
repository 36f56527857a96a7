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


class CriticWarmupCallback(BaseCallback):
    """Freeze the actor (policy network, action head, log std) for the first ``steps``
    environment steps, so that PPO first fits its value function to a policy it did not
    train (e.g. the behaviour-cloned one of ``train.imitation``, whose critic is untrained:
    its first advantages are noise and the first updates undo the cloning)."""

    def __init__(self, steps: int, verbose: int = 0):
        super().__init__(verbose)
        if steps < 0:
            raise ValueError(f"critic warm-up steps must be >= 0, got {steps}")
        self.steps = steps
        self.frozen = False

    def _actor_params(self):
        import torch
        pol = self.model.policy
        params = list(pol.mlp_extractor.policy_net.parameters()) + list(pol.action_net.parameters())
        if isinstance(getattr(pol, "log_std", None), torch.nn.Parameter):   # Gaussian policy
            params.append(pol.log_std)
        return params

    def _set(self, frozen: bool) -> None:
        for p in self._actor_params():
            p.requires_grad_(not frozen)
        self.frozen = frozen
        self.logger.record("train/actor_frozen", float(frozen))

    def _on_training_start(self) -> None:
        if self.steps > 0:
            self._set(True)

    def _on_rollout_end(self) -> None:
        if self.frozen and self.num_timesteps >= self.steps:
            self._set(False)

    def _on_step(self) -> bool:
        return True
