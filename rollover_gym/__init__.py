"""rollover_gym: a PyBullet self-propelled sprayer with a mobile boom, its LTR estimator and
rollover preventers (see README)."""

__version__ = "0.1.0"

from .params import MachineParams, ParameterError  # noqa: E402
from .sim import Command, SimConfig, SimulationDivergedError, SprayerSim  # noqa: E402
from .terrain import TerrainConfig  # noqa: E402

__all__ = ["Command", "MachineParams", "ParameterError", "SimConfig", "SimulationDivergedError",
           "SprayerSim", "TerrainConfig", "__version__"]

import gymnasium as _gym  # noqa: E402

if "SprayerRollover-v0" not in _gym.registry:
    _gym.register(id="SprayerRollover-v0", entry_point="rollover_gym.env:SprayerRolloverEnv")
