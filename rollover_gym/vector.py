"""Deprecated alias (one release): vector envs live in :mod:`rollover_gym.envs.vector`."""

import warnings

from .envs.vector import *  # noqa: F401,F403
from .envs.vector import make_vector_env  # noqa: F401

warnings.warn("rollover_gym.vector moved to rollover_gym.envs.vector (this alias goes in 0.2)",
              DeprecationWarning, stacklevel=2)
