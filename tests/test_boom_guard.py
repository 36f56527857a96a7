"""The boom guard shared by every preventer (controllers/boom_guard.py): the rule, the
speed limiter's and the policy's boom through it, the MPC's safe stop, the spec strings."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym
from controllers import MPCController, SpeedLimiter
from controllers.boom_guard import CLEARANCE_MIN_M, boom_floor_m, guard_boom_command
from controllers.registry import (ControllerSpecError, check_controller, make_controller,
                                  parse_simple_spec)

IDX = {"boom_tip_left_m": 0, "boom_tip_right_m": 1, "boom_folded": 2}


def _obs(left, right, folded=0.0):
    return np.array([left, right, folded])


def test_the_rule():
    """Above the guard, folded, off or without tip sensors: no floor; below it: hold the
    height now; below CLEARANCE_MIN_M: rise by the deficit; never lower, never above the
    machine's range (unless the command already is)."""
    assert boom_floor_m(_obs(1.2, 1.5), IDX, 1.5, 1.0) is None
    assert boom_floor_m(_obs(0.1, 0.1, 1.0), IDX, 1.5, 1.0) is None
    assert boom_floor_m(_obs(0.1, 0.1), IDX, 1.5, 0.0) is None
    assert boom_floor_m(_obs(0.1, 0.1), {"boom_folded": 2}, 1.5, 1.0) is None
    assert boom_floor_m(_obs(0.6, 1.5), IDX, 1.5, 1.0) == 1.5
    assert boom_floor_m(_obs(1.5, 0.1), IDX, 1.5, 1.0) == pytest.approx(1.5 + CLEARANCE_MIN_M - 0.1)
    assert guard_boom_command(0.8, _obs(0.6, 1.5), IDX, 1.5, 1.0, 3.0) == 1.5
    assert guard_boom_command(2.0, _obs(0.6, 1.5), IDX, 1.5, 1.0, 3.0) == 2.0   # never lowered
    assert guard_boom_command(0.8, _obs(0.0, 0.0), IDX, 2.9, 1.0, 3.0) == 3.0   # the range
    assert guard_boom_command(0.8, _obs(2.0, 2.0), IDX, 1.5, 1.0, 3.0) == 0.8


def _low_tips(env, obs, clearance_m):
    ix = env.unwrapped.control_context().obs_index
    out = np.array(obs, dtype=np.float64)
    out[ix["boom_tip_left_m"]] = clearance_m
    return out, ix


def _boom_m(env, a, info):
    from rollover_gym.envs.actions import ActionMap
    ctx = env.unwrapped.control_context()
    absolute = ActionMap.to_absolute(np.asarray(a, float), np.asarray(info["driver_action"]),
                                     ctx.action_mode)
    return ctx.actions.boom_height_m(absolute[2])


@pytest.mark.parametrize("spec", ["speed_limiter(boom_guard_m=1)", "ppo"])
def test_speed_limiter_and_policy_boom_through_the_guard(spec):
    """With the lower tip reading 0.1 m the boom command is at least the height now plus
    the deficit (0.2 m); with the guard off (boom_guard_m=0) it is the unguarded one. (The
    policy's shield is on by default, the speed limiter's on request.)"""
    if spec == "ppo" and "ppo" not in __import__("controllers.registry").registry.available_controllers():
        pytest.skip("no shipped policy")
    env = gym.make(rollover_gym.ENV_ID, scenario="acc_boom_raised_turn_cross25")
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = env.step(np.zeros(3, np.float32))
    low, ix = _low_tips(env, obs, 0.1)
    m = env.unwrapped.sim.mp
    h_now = m.boom_height_from_cylinder_m(float(obs[ix["cylinder_output_m"]]))
    name = spec.partition("(")[0]
    guarded, free = make_controller(spec, env), make_controller(f"{name}(boom_guard_m=0)", env)
    for c in (guarded, free):
        c.reset(seed=0, env_info=info)
    h_guarded = _boom_m(env, guarded.act(low, info), info)
    h_free = _boom_m(env, free.act(low, info), info)
    assert h_guarded >= h_now + (CLEARANCE_MIN_M - 0.1) - 1e-6
    assert h_guarded >= h_free - 1e-9
    # high tips: the guard does not act, the two are the same
    high, _ = _low_tips(env, obs, 3.0)
    high[ix["boom_tip_right_m"]] = 3.0
    assert np.array_equal(guarded.act(high, info), free.act(high, info))
    env.close()


def test_the_mpc_safe_stop_lowers_the_boom_only_as_far_as_the_tips_allow():
    """The safe stop goes down to the safe height where the lower tip is high (3 m), only
    to the tip's clearance less CLEARANCE_MIN_M where it is lower (0.6 m), and rises by the
    deficit where it is below it (0.1 m); then it holds that height, raised again only if
    the tip comes below CLEARANCE_MIN_M. boom_guard_m=0: the safe height regardless."""
    env = gym.make(rollover_gym.ENV_ID, scenario="acc_boom_raised_turn_cross25")
    obs, info = env.reset(seed=0)
    for guard in (1.0, 0.0):
        mpc = MPCController(env, safe_boom_height_m=0.6, boom_guard_m=guard)
        mpc.reset(seed=0, env_info=info)
        ix, m = mpc._idx, mpc.mp
        h = m.boom_height_from_cylinder_m(float(obs[ix["cylinder_output_m"]]))
        assert h > 0.6 + 0.3
        expected = ((3.0, 0.6), (0.6, max(0.6, h - 0.3)), (0.1, h + CLEARANCE_MIN_M - 0.1))
        for tip, h_stop in expected:
            low, _ = _low_tips(env, obs, tip)
            mpc._remember(low, info)
            mpc._stop_boom_m = None
            assert mpc._safe_stop(info)[2] == pytest.approx(h_stop if guard else 0.6), tip
        low, _ = _low_tips(env, obs, 0.5)           # held once the stop is on
        mpc._remember(low, info)
        assert mpc._safe_stop(info)[2] == pytest.approx(h + CLEARANCE_MIN_M - 0.1 if guard else 0.6)
    env.close()


def test_specs_with_parameters():
    assert parse_simple_spec("speed_limiter(margin=0.1,iterations=12,boom_guard_m=0)") == (
        "speed_limiter", {"margin": 0.1, "iterations": 12, "boom_guard_m": 0.0})
    check_controller("ppo(boom_guard_m=0.5)")
    check_controller("ppo(speed_shield_margin=0.12)")
    check_controller("ppo(bank_allowance=0.1,speed_shield_margin=0.2)")
    check_controller("speed_limiter(bank_allowance=0.1)")
    check_controller("ppo(roughness_scale=1)")
    check_controller("ppo(lean_correction=1)")
    check_controller("speed_limiter(lean_correction=0.5)")
    for bad, needle in [("ppo(margin=0.1)", "allowed: \\['bank_allowance', 'boom_guard_m', "
                         "'exit_model', 'lean_correction', 'line_keeping', "
                         "'prediction_feedback', 'profile_decel', 'roughness_scale', "
                         "'speed_floor', 'speed_floor_ltr', 'speed_shield_margin'\\]"),
                        ("ppo(speed_floor=1.5)", "speed_floor = 1.5 is outside the allowed range \\[0, 1\\]"),
                        ("ppo(lean_correction=2)", "lean_correction = 2 is outside the allowed range \\[0, 1\\]"),
                        ("speed_limiter(roughness_scale=11)", "roughness_scale = 11 is outside the allowed range"),
                        ("ppo(bank_allowance=0.5)", "bank_allowance = 0.5 is outside the allowed range \\[0, 0.3\\]"),
                        ("speed_limiter(bank_allowance=-1)", "bank_allowance = -1 is outside the allowed range"),
                        ("ppo(speed_shield_margin=-0.1)", "speed_shield_margin = -0.1: allowed 0"),
                        ("ppo(speed_shield_margin=0.76)", "speed_shield_margin = 0.76: allowed 0"),
                        ("speed_limiter(iterations=1.5)", "is not an integer"),
                        ("speed_limiter(boom_guard_m=x)", "is not a number"),
                        ("speed_limiter(boom_guard_m=20)", "outside \\[0, 10\\] m"),
                        ("driver(x=1)", "parameters are for mpc, mpc_filter and speed_limiter, ppo, oracle only")]:
        with pytest.raises(ControllerSpecError, match=needle):
            check_controller(bad)
    with pytest.raises(ValueError, match="boom_guard_m"):
        SpeedLimiter(gym.make(rollover_gym.ENV_ID, scenario="smoke_field"), boom_guard_m=-1)
