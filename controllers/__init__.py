"""Rollover preventers acting on speed, steering and boom height (DESIGN §7).

Every preventer implements :class:`Controller`: ``reset(*, seed, env_info)``,
``act(obs, info) -> action`` (the env's normalised action), ``stats() -> dict``.
"""

from .base import Controller, DriverOnly, run_episode
from .mpc import MPCController
from .speed_limiter import SpeedLimiter

__all__ = ["Controller", "DriverOnly", "MPCController", "SpeedLimiter", "run_episode"]
