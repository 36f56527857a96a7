"""The Gymnasium layer: the env, its action contract, observation, rewards, driver, config.

Rooms::

    env.py          SprayerRolloverEnv (SprayerRollover-v0): the step template
    actions.py      ActionMap: the one [-1, 1] <-> units and residual <-> absolute contract
    context.py      ControlContext: what a controller may know about the env
    observation.py  the observation table and its assembly
    rewards.py      named reward and cost terms
    driver.py       the pure-pursuit driver (the "no preventer" human)
    config.py       EnvConfig and its YAML/dict loading
    render.py       frames;  vector.py  vector envs

Imports the simulator, the scenarios and the estimator; never controllers/ or train/.
"""

from .actions import ACTION_MODES, ActionMap
from .config import EnvConfig, load_config
from .context import ControlContext
from .driver import PurePursuitDriver
from .env import SprayerRolloverEnv
from .observation import OBS_MODES
from .rewards import COST_TERMS, REWARD_TERMS

__all__ = ["ACTION_MODES", "ActionMap", "COST_TERMS", "ControlContext", "EnvConfig",
           "OBS_MODES", "PurePursuitDriver", "REWARD_TERMS", "SprayerRolloverEnv",
           "load_config"]
