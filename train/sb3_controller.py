"""Deprecated alias (one release): the SB3 policy wrapper is a preventer and lives in
:mod:`controllers.sb3` (DESIGN §2/§7)."""

import warnings

from controllers.sb3 import *  # noqa: F401,F403
from controllers.sb3 import (POLICY_DIR, PolicyFileError, SB3Controller,  # noqa: F401
                             obs_names_path, observation_index, shipped_policy_path,
                             write_obs_names)

warnings.warn("train.sb3_controller moved to controllers.sb3 (this alias goes in 0.2)",
              DeprecationWarning, stacklevel=2)
