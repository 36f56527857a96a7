"""Deprecated alias (one release): the env lives in :mod:`rollover_gym.envs.env`."""

import warnings

from .envs.env import *  # noqa: F401,F403
from .envs.env import SprayerRolloverEnv  # noqa: F401

warnings.warn("rollover_gym.env moved to rollover_gym.envs (this alias goes in 0.2)",
              DeprecationWarning, stacklevel=2)
