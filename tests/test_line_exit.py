"""A bend's exit at the speed whose driver's line keeps the constraint (decision 86,
``controllers/line_exit.py``): the line's trace against closed forms, the exit's cap, its
option, and the slope-into-side-slope episode it was built for."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode
from controllers import driver_line as DL
from controllers import line_exit as LX
from controllers.speed_profile import admissible_speeds, constraint_margin
from estimator.models import axle_cornering_stiffness, steady_turn_ltr_la
from rollover_gym.envs.driver import PurePursuitDriver
from rollover_gym.params import MachineParams, ParameterError
from rollover_gym.scenarios.route import Path, Segment

ID = rollover_gym.ENV_ID
DT = 0.05
SOFTENING, ITERATIONS = 0.05, 10


class _Env:
    """What LineExit reads of the env: the driver, the route and the progress."""

    def __init__(self, segments, progress_m=0.0):
        self.route = Path([Segment(**s) for s in segments])
        self.driver = PurePursuitDriver(MachineParams(), self.route)
        self.progress_m = progress_m


TURN_ONTO_SLOPE = [dict(kind="straight", length_m=30.0),
                   dict(kind="arc", radius_m=20.0, angle_deg=90.0),
                   dict(kind="straight", length_m=40.0)]


def _stiffness(p):
    return axle_cornering_stiffness(DL.LINE_CORNERING_COEFF, p.m)


def test_on_a_flat_circle_the_traces_yaw_rate_is_u_over_r(params):
    """Independent reference: on a circle of radius R the steady line turns at r = u / R
    (the pure pursuit's steady offset changes the radius by its crab of < 0.1 m on R 20 m,
    0.5 %). Tolerance 1 %: the last 10 m of a 100 m arc, after ~8 look-aheads to settle."""
    env = _Env([dict(kind="arc", radius_m=20.0, angle_deg=300.0)])
    u = 1.5
    rows = DL.line_trace(env.driver, params, _stiffness(params), 0.0, 100.0, u, (0.0, 0.0),
                         0.0, env.driver.m.steer_rate_radps, DT)
    tail = rows[rows[:, 0] >= 90.0]
    assert tail.size and np.allclose(tail[:, 1] / u, 1.0 / 20.0, rtol=0.01)
    # the steps' budget is the span at u: the line, cutting inside the arc, ends within 1 %
    assert rows[-1, 0] >= 99.0 and np.all(np.diff(rows[:, 0]) >= 0.0)


def test_after_a_quarter_turn_off_the_fall_line_the_bank_is_the_grade(params):
    """Independent reference: on a planar slope of grade angle a met along the fall line
    (roll 0, pitch a), after a 90 deg turn the machine stands across it: |bank| = a. The
    line's heading differs from the path's by its crab angle beta ~ m g sin(a) / (C_f +
    C_r) = sin(0.3) / 4 at the line's tyres (DESIGN's c = 4), so |bank| = asin(sin(a)
    cos(beta)) = 0.2992: tolerance 0.003."""
    env = _Env(TURN_ONTO_SLOPE)
    lx = LX.LineExit(SOFTENING, ITERATIONS)
    (b0, b1), = lx._route_bends(env.route)
    line = lx.exit_line(env, params, b0, b1, 1.0, (0.0, 0.3), 0.0, DT)
    assert line[:, 0].min() >= b1 - 1.0                 # the straight after the bend only
    settled = line[line[:, 0] >= line[:, 0].max() - 5.0]
    assert np.allclose(np.abs(settled[:, 2]), 0.3, atol=0.003)


@pytest.mark.skipif(DL._compiled is None, reason="the C extension is not built")
@pytest.mark.parametrize("u", [0.7, 2.0, 4.0])
def test_the_compiled_trace_is_the_python_trace(params, u, monkeypatch):
    """``_profile.c: line_error`` with a trace buffer against the Python loop: the same
    steps, arc lengths and headings; the yaw rate within 1e-15 rad/s (the generated C of
    the yaw model rounds a few of ~2 000 steps differently from the Python expression, by
    one ulp: 1e-17, not carried on)."""
    env = _Env(TURN_ONTO_SLOPE)
    args = (env.driver, params, _stiffness(params), 10.0, 90.0, u, (0.05, 0.3), 0.2,
            env.driver.m.steer_rate_radps, DT)
    monkeypatch.setattr(DL, "COMPILED_LINE", False)
    reference = DL.line_trace(*args)
    monkeypatch.setattr(DL, "COMPILED_LINE", True)
    compiled = DL.line_trace(*args)
    assert compiled.shape == reference.shape
    assert np.array_equal(compiled[:, [0, 2]], reference[:, [0, 2]])
    assert np.allclose(compiled[:, 1], reference[:, 1], rtol=0.0, atol=1e-15)


def _rest_ltr(p, bank_rad):
    return abs(float(steady_turn_ltr_la(np, p, 0.0, 0.0, bank_rad)))


def test_an_exit_whose_rest_is_above_the_target_is_capped_at_zero(params):
    """Across the grade after the turn the machine at rest reads |LTR| = the bank's: with
    the target below it no speed keeps the exit (cap 0 over its metres), above it by 0.1
    a crawl does."""
    env = _Env(TURN_ONTO_SLOPE)
    rest = _rest_ltr(params, 0.3)
    (b0, b1), = LX.LineExit(SOFTENING, ITERATIONS)._route_bends(env.route)
    cap, lo, hi = LX.LineExit(SOFTENING, ITERATIONS).exit_cap(
        env, params, 0, b0, b1, (0.0, 0.3), 0.0, 7.0, DT, rest - 0.02, 0.0, 0.0)
    # over the simulated exit (two of decision 70's zones at the crawl, ~10 m; the steady
    # profile caps the straight beyond it on its own)
    assert cap == 0.0 and lo <= b1 and hi >= b1 + 8.0
    found = LX.LineExit(SOFTENING, ITERATIONS).exit_cap(
        env, params, 0, b0, b1, (0.0, 0.3), 0.0, 7.0, DT, rest + 0.1, 0.0, 0.0)
    assert found is None or found[0] >= LX.FIRST_SPEED_MPS


def test_the_exit_cap_keeps_the_lines_margin_and_the_next_speed_breaks_it(params):
    """The cap lies between the last grid speed u whose line (simulated at u + the margin
    the machine overshoots its cap by) keeps every exit point and the first that breaks
    one; the span covers the broken points. Target: the rest plus 0.03 (a crawl keeps it,
    the overshoot at speed does not). Decision 70's rule (a full-lock counter-steer after
    the bend) would cap the same exit lower: its steady turn on the bank."""
    env = _Env(TURN_ONTO_SLOPE)
    target = _rest_ltr(params, 0.3) + 0.03
    lx = LX.LineExit(SOFTENING, ITERATIONS)
    (b0, b1), = lx._route_bends(env.route)
    cap, lo, hi = lx.exit_cap(env, params, 0, b0, b1, (0.0, 0.3), 0.0, 7.0, DT, target,
                              0.0, 0.0)
    below = LX.FIRST_SPEED_MPS + LX.GRID_MPS * math.floor((cap - LX.FIRST_SPEED_MPS)
                                                           / LX.GRID_MPS + 1e-9)
    for u, keeps in ((below, True), (below + LX.GRID_MPS, False)):
        w = u + lx.margin_mps
        line = lx.exit_line(env, params, b0, b1, w, (0.0, 0.3), 0.0, DT)
        room = constraint_margin(params, w, line[:, 1], line[:, 2], target, 0.0, 0.0,
                                 SOFTENING)
        assert (room.min() >= 0.0) == keeps
        if not keeps:
            assert lo <= line[room < 0.0, 0].min() and hi >= line[room < 0.0, 0].max()
    assert below <= cap <= below + LX.GRID_MPS
    full_lock = math.tan(MachineParams().steer_max_rad) / MachineParams().wheelbase_m
    rule = admissible_speeds(params, 7.0, np.array([-full_lock, full_lock]),
                             np.array([0.3, 0.3]), target).min()
    assert cap > rule


def test_the_lines_are_simulated_again_after_the_refresh_period(params, monkeypatch):
    """The first call simulates a line at every grid speed; each is simulated again once
    REFRESH_STEPS calls old, at most ceil(n / REFRESH_STEPS) per call (no call pays for
    them all again): over 2 x REFRESH_STEPS calls, every line twice."""
    env = _Env(TURN_ONTO_SLOPE)
    calls = []
    trace = DL.line_trace
    monkeypatch.setattr(LX, "line_trace", lambda *a: calls.append(a[5]) or trace(*a))
    lx = LX.LineExit(SOFTENING, ITERATIONS)
    at = np.arange(0.0, 120.0)
    free = np.full(at.size, 7.0)
    target = _rest_ltr(params, 0.3) + 0.03
    n = len(np.arange(LX.FIRST_SPEED_MPS, 7.0 + 1e-9, LX.GRID_MPS))
    quota = -(-n // LX.REFRESH_STEPS)
    per_call = []
    for _ in range(2 * LX.REFRESH_STEPS):
        before = len(calls)
        out = lx.bounded(env, params, at, free, (0.0, 0.3), 0.0, 7.0, DT, target, 0.0, 0.0)
        per_call.append(len(calls) - before)
    assert per_call[0] == n and max(per_call[1:]) == quota
    assert sum(per_call[:LX.REFRESH_STEPS]) == n and len(calls) == 2 * n
    assert out.min() < 7.0 and np.all(out[:30] == 7.0)    # capped after the bend only


def test_a_route_without_bends_is_not_capped(params):
    env = _Env([dict(kind="straight", length_m=80.0)])
    free = np.full(60, 5.0)
    out = LX.LineExit(SOFTENING, ITERATIONS).bounded(
        env, params, np.arange(60.0), free, (0.3, 0.0), 0.0, 7.0, DT, 0.1, 0.0, 0.0)
    assert np.array_equal(out, free)


def test_the_exit_model_option_is_checked():
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.exit_model"):
        MPCController(env, exit_model="swerve")
    with pytest.raises(ParameterError, match="mpc.exit_correction .* applies to "
                                             "exit_model='rule' only"):
        MPCController(env, exit_correction=0.5)      # (the line's exit has no share)
    assert MPCController(env, exit_model="rule", exit_correction=0.5).counter_steer == 0.5
    assert MPCController(env).line_exit is not None
    assert MPCController(env, exit_model="rule").line_exit is None
    env.close()


def test_the_lines_exit_completes_a_turn_onto_a_side_slope_sooner_than_the_rule():
    """Closed loop, gen_acc_s3_011 (a tuning seed, seed 0): a bend off the fall line onto the
    side slope. Decision 70/83's full-lock counter-steer after the bend slowed the machine
    on the exit where the driver's line (at that speed) hardly counter-steers; with the
    line's exit the same safe completion (the end within the tramline, no tip-up, |LTR| <=
    0.8) at least 5 % sooner (24.7 -> 22.0 s measured)."""
    env = gym.make(ID, scenario="gen_acc_s3_011")
    out = {}
    for model in ("rule", "line"):
        t = run_episode(env, MPCController(env, exit_model=model), seed=0)
        off = env.unwrapped.route.distances([x["x_m"] for x in t], [x["y_m"] for x in t])
        out[model] = (bool(t[-1]["is_success"]), float(off.max()),
                      any(x["tip_up"] for x in t), max(x["ltr_abs_max"] for x in t),
                      float(t[-1]["t_s"]))
    for model in ("rule", "line"):
        reached, off, tipped, ltr, _ = out[model]
        assert reached and off <= 1.0 and not tipped and ltr <= 0.8, (model, out[model])
    assert out["line"][4] <= 0.95 * out["rule"][4]
    env.close()
