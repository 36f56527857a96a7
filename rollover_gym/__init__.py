"""rollover_gym: a PyBullet self-propelled sprayer with a mobile boom, its LTR estimator and
rollover preventers (see README).

Layers (each imports only those below it; ``tests/test_layout.py`` checks it)::

    estimator/             the LTR estimator (imports nothing of the project)
    rollover_gym.params    machine parameters, checks     rollover_gym.sim        the simulator
    rollover_gym.scenarios the scenario suites            rollover_gym.envs       the Gymnasium env
    controllers/           preventers (MPC, speed limiter, SB3 policies)
    train/                 training of learned preventers
    rollover_gym.lab       experiments on the simulator   rollover_gym.bench      the benchmark
    rollover_gym.cli       the ``rollover-gym`` command
"""

__version__ = "0.1.0"

ENV_NAME = "SprayerRollover-v0"
ENV_ID = f"rollover_gym:{ENV_NAME}"     # what gymnasium.make takes

from .params import MachineParams, ParameterError  # noqa: E402
from .sim import Command, SimConfig, SimulationDivergedError, SprayerSim, TerrainConfig  # noqa: E402

__all__ = ["Command", "ENV_ID", "ENV_NAME", "MachineParams", "ParameterError", "SimConfig",
           "SimulationDivergedError", "SprayerSim", "TerrainConfig", "__version__"]

import gymnasium as _gym  # noqa: E402

# the id, and the namespaced id as an alias: gymnasium.make resolves "rollover_gym:<name>"
# by importing the module, but rl-zoo3 checks its --env against the registry's keys literally
# (`python -m rl_zoo3.train --env rollover_gym:SprayerRollover-v0 --gym-packages rollover_gym`)
for _id in (ENV_NAME, ENV_ID):
    if _id not in _gym.registry:
        _gym.register(id=_id, entry_point="rollover_gym.envs.env:SprayerRolloverEnv")
