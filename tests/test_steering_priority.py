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
    assert make_controller("mpc(steering=free)", env).steering == "free"
    assert MPCController(env).steering == "speed_first"        # the default (decision 64)
    env.close()


def test_speed_first_steers_as_the_driver_until_slowing_cannot_do():
    """``acc_road_90deg_25kmh_full`` (R 7 m at 25 km/h), seed 0. On every step whose plan
    kept the driver's steering, the command is the driver's steering (to float precision);
    the steps that swerved are counted, and some do (the bend cannot be taken at the
    limit on the driver's line from where the plan began braking: measured 2026-12-21,
    docs/controllers.md; without the speed profile, which brakes early enough that it
    rarely has to); the episode is safe (no event, true |LTR| <= the cost limit)."""
    env = gym.make(ID, scenario="acc_road_90deg_25kmh_full")
    ctl = MPCController(env, steering="speed_first", speed_profile=0.0)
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


class _FakeMPC:
    """The mixin's contract with MPCController, without a solver: ``_solve`` records the
    parameters and bounds it was called with and returns a plan with a chosen slack."""

    from controllers.mpc.steering import SteeringPriorityMixin as _Mixin

    def __init__(self, steering, slacks, pin_margin=0.0, fail_first=False):
        from controllers.mpc.model import Layout
        self.steering, self.pin_margin, self.swerve_slack = steering, pin_margin, SWERVE_SLACK
        self._X = Layout(dc=3, s=3)
        self._P = Layout(x0=5, d_ref=3, w_path=1, corridor=3, tighten=4)
        self._lbz, self._ubz = np.full(6, -0.6), np.full(6, 0.6)
        self._lb_now, self._ub_plan = self._lbz, None      # (no speed caps: the box)
        self._warm, self._failed_in_row, self.fallbacks, self.swerve_steps = "warm", 0, 0, 0
        self.solver_name, self.dt, self.slacks, self.fail_first = "ipopt", 0.15, slacks, fail_first
        self.mp = type("M", (), {"steer_rate_radps": 0.35})()
        self.calls = []

    _solver_pinned = "pinned solver"
    swerve_decel = 0.0                  # (off: the free solve keeps the plain bounds)
    _braking_bounds = _Mixin._braking_bounds

    def _solve(self, P, warm_solver=None):
        self.calls.append((P.copy(), self._lb_now.copy(), self._ub_now.copy(), self._warm))
        self.solvers_used = getattr(self, "solvers_used", []) + [warm_solver]
        self._warm = "shifted"
        if self.fail_first and len(self.calls) == 1:
            self.fallbacks += 1
            return np.zeros(6)              # a reused plan: not a plan of this step
        z = np.zeros(6)
        z[3:] = self.slacks[len(self.calls) - 1]
        return z

    def solve(self, P):
        return self._Mixin._solve_prioritised(self, P)


def _params():
    P = np.zeros(18)
    P[5:8] = [0.0, 0.0, 0.3]        # d_ref: a bend begins
    P[8], P[9:12], P[12:16] = 0.5, 0.3, [0.02, 0.03, 0.04, 0.05]   # tighten: la, lo, sum, diff
    return P


def test_free_steering_is_one_solve_with_the_plain_bounds():
    m = _FakeMPC("free", [0.0])
    m.solve(_params())
    assert len(m.calls) == 1 and np.array_equal(m.calls[0][2], m._ubz) and not m.pinned


def test_the_pinned_solve_has_no_path_terms_and_the_margin():
    m = _FakeMPC("speed_first", [0.05 + SWERVE_SLACK], pin_margin=0.05)
    m.solve(_params())
    (P, lb, ub, _), = m.calls                          # kept: within margin + swerve_slack
    assert m.pinned and m.swerve_steps == 0
    assert P[8] == 0.0 and np.all(P[9:12] >= 1e2)      # w_path 0, corridor open
    # tightening + pin_margin (the diagonal rows: + twice it, both axes', as before decision 85)
    assert P[12:16] == pytest.approx([0.07, 0.08, 0.14, 0.15])
    assert np.array_equal(lb[:3], ub[:3]) and ub[2] < 0.3   # pinned, rate-feasible


def test_a_pinned_plan_beyond_the_slack_or_failed_gives_way_to_the_free_solve():
    for fail in (False, True):
        m = _FakeMPC("speed_first", [0.2, 0.0], fail_first=fail)
        P = _params()
        m.solve(P)
        assert len(m.calls) == 2 and not m.pinned and m.swerve_steps == 1
        P2, lb2, ub2, warm2 = m.calls[1]
        assert np.array_equal(P2, P) and np.array_equal(ub2, m._ubz)   # the free problem
        assert warm2 == "warm" and m.fallbacks == 0     # same warm start, not a fallback
        assert m.solvers_used == ["pinned solver", None]   # the pinned cap, then the warm one


def test_a_swerve_brakes_at_the_swerve_decel_and_never_below_what_braking_reaches():
    """``swerve_decel=a`` (opt-in): the free solve's speed bounds v_k <= v0 - a t_k along
    the plan (the profile's caps and the box kept where lower), never below the speeds
    braking at half the machine's limit reaches (speed_cap's floor); 0 keeps the plan's
    bounds; checked by name and range."""
    from controllers.mpc.model import Layout
    from controllers.mpc.speed_cap import FLOOR_EPS_MPS
    m = _FakeMPC("speed_first", [0.2, 0.0])
    m.N, m._X = 4, Layout(v=5, dc=3)
    m.mp = type("M", (), {"brake_decel_max_mps2": 3.0})()
    ub_plan = np.full(8, 9.0)
    ub_plan[3] = 2.0                                        # a profile's cap at v_3
    assert m._braking_bounds(ub_plan, 4.0) is ub_plan       # off
    m.swerve_decel = 1.0
    ub = m._braking_bounds(ub_plan, 4.0)
    t = 0.15 * np.arange(1, 5)
    assert ub[1:5] == pytest.approx(np.minimum([9.0, 9.0, 2.0, 9.0], 4.0 - 1.0 * t))
    assert ub[0] == 9.0 and np.array_equal(ub[5:], ub_plan[5:])    # v_0 and the rest kept
    m.swerve_decel = 3.0                  # beyond half the brake: the floor binds
    floor = 4.0 - 1.5 * t + FLOOR_EPS_MPS
    assert m._braking_bounds(ub_plan, 4.0)[[1, 2, 4]] == pytest.approx(floor[[0, 1, 3]])
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.swerve_decel"):
        MPCController(env, swerve_decel=3.5)
    assert MPCController(env, swerve_decel=0.5).swerve_decel == 0.5
    env.close()


def test_the_pinned_solve_has_its_own_iteration_cap():
    """``pin_max_iter`` caps the pinned warm solve only (its own solver instance; the
    cap at the solver's ``max_iter`` shares the warm one): on the smoke U-turn with a
    cap of 2 iterations every warm pinned solve stops at 2 or gives way to the free one,
    which swerves on more steps than with the default; checked by name and range."""
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.pin_max_iter"):
        MPCController(env, pin_max_iter=0)
    plain = MPCController(env, pin_max_iter=100)
    assert plain._solver_pinned is plain._solver
    default = MPCController(env)
    assert default._solver_pinned is not default._solver             # the default's cap
    free = MPCController(env, steering="free", pin_max_iter=5)
    assert free._solver_pinned is free._solver                  # (no pinned solve)
    capped = make_controller("mpc(pin_max_iter=2)", env)
    assert capped._solver_pinned is not capped._solver
    counts = []

    def act(c, obs, info):
        n = len(c._iters)
        a = c.act(obs, info)
        counts.append((c.pinned, c._iters[n:]))
        return a
    run_episode(env, capped, seed=0, act=act)
    run_episode(env, plain, seed=0)
    assert all(its[0] <= 2 for pinned, its in counts if pinned)   # kept within the cap
    assert capped.stats()["swerve_steps"] > plain.stats()["swerve_steps"]
    env.close()
