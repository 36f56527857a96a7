"""Deprecated alias (one release): the env's config lives in :mod:`rollover_gym.envs.config`."""

import warnings

from .envs.config import *  # noqa: F401,F403
from .envs.config import EnvConfig, load_config  # noqa: F401

warnings.warn("rollover_gym.config moved to rollover_gym.envs.config (this alias goes in 0.2)",
              DeprecationWarning, stacklevel=2)
