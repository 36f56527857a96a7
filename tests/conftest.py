"""Fixtures shared by the test modules."""

import gymnasium as gym
import pytest

import rollover_gym


@pytest.fixture(scope="session")
def params():
    """The estimator's vehicle parameters of the default machine with a full tank and the
    boom at 1.5 m (``RolloverEnv.vehicle_params``), read once from a smoke scenario."""
    env = gym.make(rollover_gym.ENV_ID, scenario="smoke_uturn")
    env.reset(seed=0)
    u = env.unwrapped
    p = u.vehicle_params(1.0, u.control_context().machine.cylinder_output_m(1.5))
    env.close()
    return p
