"""Controller protocol, driver-only baseline, speed limiter in closed loop."""

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import Controller, DriverOnly, SpeedLimiter, run_episode

ID = "rollover_gym:SprayerRollover-v0"


@pytest.mark.parametrize("cls", [DriverOnly, SpeedLimiter])
def test_protocol_and_stats(cls):
    env = gym.make(ID, scenario="smoke_uturn")
    c = cls(env)
    assert isinstance(c, Controller)
    trace = run_episode(env, c, seed=0)
    st = c.stats()
    assert {"step_ms_p50", "step_ms_p95", "step_ms_max", "fallbacks"} <= set(st)
    assert st["steps"] == len(trace) - 1 and st["step_ms_p50"] <= st["step_ms_p95"] <= st["step_ms_max"]
    env.close()


@pytest.mark.parametrize("mode", ["absolute", "residual"])
def test_driver_only_is_the_driver(mode):
    env = gym.make(ID, scenario="smoke_uturn", action_mode=mode)
    obs, info = env.reset(seed=0)
    a = DriverOnly(env).act(obs, info)
    expect = np.zeros(3) if mode == "residual" else info["driver_action"]
    np.testing.assert_allclose(a, expect, atol=1e-7)


def test_speed_limiter_prevents_the_road_uturn_rollover():
    """Closed loop on an accident scenario: driver alone rolls over; limited, it does not."""
    env = gym.make(ID, scenario="acc_road_uturn_25kmh_full_high")
    base = run_episode(env, DriverOnly(env), seed=0)
    lim = SpeedLimiter(env)
    safe = run_episode(env, lim, seed=0)
    assert base[-1]["rollover"]
    assert not safe[-1]["tip_up"] and not safe[-1]["rollover"]
    assert max(t["ltr_abs_max"] for t in safe) <= env.unwrapped.cfg.cost.ltr_limit + 0.05
    assert safe[-1]["is_success"]                      # it still gets round
    # steering and boom are the driver's; only the speed is capped
    assert lim.min_v_adm < 0.75 * 25 / 3.6
    env.close()


def test_speed_limiter_is_deterministic():
    env = gym.make(ID, scenario="smoke_field")
    a = [t["x_m"] for t in run_episode(env, SpeedLimiter(env), seed=3)]
    b = [t["x_m"] for t in run_episode(env, SpeedLimiter(env), seed=3)]
    assert a == b
