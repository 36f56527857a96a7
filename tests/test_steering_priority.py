"""The MPC's steering priority (issue 16.4, ``controllers/mpc/steering.py``): with
``steering="speed_first"`` the plan keeps the driver's steering and slows down; the
steering is freed only where slowing cannot keep the |LTR| constraint."""

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode
from controllers.mpc.model import STEER_LAG_S
from controllers.mpc.steering import (SWERVE_SLACK, feasible_steering_plan, keeps_constraint,
                                      pinned_steering_bounds)
from controllers.registry import make_controller
from rollover_gym.params import ParameterError

ID = rollover_gym.ENV_ID


def test_the_pinned_plan_is_the_reference_where_the_steering_loop_can_follow_it():
    """A slow reference comes back unchanged; a bend's step (0.4 rad in one step) is
    followed at the loop's reach rate x lag per step, so the prediction's rate rows
    (|d_k+1 - d_k| / dt <= rate) hold on the pinned plan."""
    rate, dt = 0.35, 0.15
    slow = np.linspace(0.0, 0.02, 10)
    assert feasible_steering_plan(slow, 0.0, dt, STEER_LAG_S, rate) == pytest.approx(slow)
    step = np.r_[np.zeros(3), np.full(12, 0.43)]
    dc = feasible_steering_plan(step, 0.0, dt, STEER_LAG_S, rate)
    d = [0.0]
    for c in dc:
        d.append(d[-1] + dt * (c - d[-1]) / STEER_LAG_S)
    assert np.max(np.abs(np.diff(d))) / dt <= rate * (1 + 1e-9)
    assert dc[-1] == pytest.approx(0.43) and dc[3] < 0.43       # it gets there, later


def test_the_pinned_bounds_fix_the_steering_only():
    lb, ub = np.full(6, -1.0), np.full(6, 1.0)
    lo, hi = pinned_steering_bounds(lb, ub, slice(2, 4), [0.2, 5.0], "ipopt")
    assert list(lo[2:4]) == [0.2, 1.0] and list(hi[2:4]) == [0.2, 1.0]   # boxed, lb = ub
    assert np.array_equal(lo[[0, 1, 4, 5]], lb[[0, 1, 4, 5]])
    lo, hi = pinned_steering_bounds(lb, ub, slice(2, 4), [0.2, 5.0], "fatrop")
    assert np.all(hi[2:4] > lo[2:4]) and hi[3] <= 1.0                    # a band


def test_a_plan_keeps_the_constraint_within_the_swerve_slack():
    s = slice(0, 3)
    assert keeps_constraint(np.array([0.0, SWERVE_SLACK, 0.0]), s)
    assert not keeps_constraint(np.array([0.0, 2 * SWERVE_SLACK, 0.0]), s)
    assert not keeps_constraint(None, s)


def test_the_steering_mode_is_an_option_checked_by_name():
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.steering.*speed_first"):
        MPCController(env, steering="swerve")
    assert make_controller("mpc(steering=speed_first)", env).steering == "speed_first"
    assert MPCController(env).steering == "free"
    env.close()


def test_speed_first_steers_as_the_driver_until_slowing_cannot_do():
    """``acc_road_90deg_25kmh_full`` (R 7 m at 25 km/h), seed 0. On every step whose plan
    kept the driver's steering, the command is the driver's steering (to float precision);
    the steps that swerved are counted, and some do (the bend cannot be taken at the
    limit on the driver's line from where the plan began braking: measured 2026-12-21,
    docs/controllers.md); the episode is safe (no event, true |LTR| <= the cost limit)."""
    env = gym.make(ID, scenario="acc_road_90deg_25kmh_full")
    ctl = MPCController(env, steering="speed_first")
    pinned_ok = []

    def act(c, obs, info):
        a = c.act(obs, info)
        if c.pinned:
            pinned_ok.append(abs(a[1] - np.asarray(info["driver_action"])[1]) < 1e-6)
        return a
    trace = run_episode(env, ctl, seed=0, act=act)
    worst = max(max(abs(i["ltr_la_true"]), abs(i["ltr_lo_true"])) for i in trace[1:])
    last, stats = trace[-1], ctl.stats()
    assert pinned_ok and all(pinned_ok)
    steps = len(trace) - 1          # each planned step either kept the line or swerved
    assert 0 < stats["swerve_steps"] and len(pinned_ok) + stats["swerve_steps"] <= steps
    assert len(pinned_ok) > stats["swerve_steps"]
    assert not (last["tip_up"] or last["rollover"] or last["boom_strike"]) and worst <= 0.8
    env.close()
