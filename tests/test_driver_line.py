"""The driver's line through a bend at a speed (decision 84, ``controllers/driver_line.py``):
the pure-pursuit driver on the seed's bicycle model, checked against closed forms and the
simulator, and the MPC's speed profile that keeps it on the tramline."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode
from controllers import driver_line as DL
from controllers.oracle import _Capped
from estimator.models import G, axle_cornering_stiffness
from rollover_gym.envs.driver import PurePursuitDriver
from rollover_gym.params import MachineParams, ParameterError
from rollover_gym.scenarios.route import Path, Segment

ID = rollover_gym.ENV_ID
DT = 0.05


def _driver(segments):
    return PurePursuitDriver(MachineParams(), Path([Segment(**s) for s in segments]))


def _stiffness(p, coeff=DL.LINE_CORNERING_COEFF):
    return axle_cornering_stiffness(coeff, p.m)


def test_across_a_side_slope_the_line_settles_at_the_pure_pursuit_crab_offset(params):
    """Independent reference: on a straight across a slope of bank a_r, with the axle
    stiffnesses split by the loads (C_f L_f = C_r L_r) the steady state of the yaw model
    has delta = 0 and a sideslip beta = -m g sin(a_r) / (C_f + C_r); the rear axle moves
    along the path, so the heading is -beta, and pure pursuit commands delta = 0 only when
    its goal point l_d ahead lies on the heading: the offset is e = l_d tan(beta) (downhill).
    With c = 4 /rad (C = c m g / 2), a_r = 0.1 rad, l_d = 4 m: beta = -sin(0.1) / 4, e =
    -0.100 m. Tolerance 2 mm: the line is scored over its last 20 m, after 100 m to settle
    (the transient decays over ~2 look-aheads)."""
    p, drv = params, _driver([dict(kind="straight", length_m=160.0)])
    bank = 0.1
    e = DL.line_error_m(drv, p, _stiffness(p), 0.0, 120.0, 140.0, 2.0, (bank, 0.0), 0.0,
                        drv.m.steer_rate_radps, DT)
    beta = -math.sin(bank) * p.m * G / (2.0 * _stiffness(p))
    assert e == pytest.approx(abs(drv.lookahead_m(2.0) * math.tan(beta)), abs=0.002)


def test_on_a_flat_circle_at_a_crawl_the_line_converges_to_the_path(params):
    """Independent reference: a kinematic pure pursuit on a circle of radius R has no
    steady-state error (the arc through the machine, tangent to its heading, through a goal
    point on the circle is the circle itself when r = R: 2 r (r - R cos t) = r^2 + R^2 -
    2 r R cos t gives r = R). At 1 m/s the bicycle is near kinematic (slip angles of
    ~0.01 rad): over the last quarter of a 360 deg R 20 m arc, within 3 cm."""
    p = params
    drv = _driver([dict(kind="straight", length_m=20.0),
                   dict(kind="arc", radius_m=20.0, angle_deg=360.0),
                   dict(kind="straight", length_m=20.0)])
    arc_end = 20.0 + 2 * math.pi * 20.0
    e = DL.line_error_m(drv, p, _stiffness(p), 0.0, arc_end - 30.0, arc_end - 5.0, 1.0,
                        (0.0, 0.0), 0.0, drv.m.steer_rate_radps, DT)
    assert e < 0.03


def test_the_line_against_the_simulator_on_an_r6_bend_onto_a_side_slope():
    """The simulator's ground truth: the driver at a constant speed cap through
    gen_acc_s3_021's R 6 m bend onto a 16 deg side slope leaves the line by 0.51 m at
    2.5 m/s and 5.5 m at 3.3 m/s (measured, 2026-12-24); the line simulated from on the path
    with the bank the machine measures at the start: within the 0.8 m budget at 2.5 m/s,
    beyond the 1.0 m tramline at 3.3, and the line-keeping speed between them."""
    env = gym.make(ID, scenario="gen_acc_s3_021")
    env.reset(seed=0)
    real = {}
    for cap in (2.5, 3.3):
        t = run_episode(env, _Capped(env, cap), seed=0)
        real[cap] = env.unwrapped.route.distances([x["x_m"] for x in t],
                                                  [x["y_m"] for x in t]).max()
    env.reset(seed=0)
    e = env.unwrapped
    meas, m = e.last_measurement, e.driver.m
    p = e.vehicle_params(meas["tank_fill"], meas["cylinder_output_m"])
    (b0, b1), = DL.manoeuvres(e.route, 0.01)
    bank = (meas["roll_rad"], meas["pitch_rad"])

    def line(u):
        span = DL.bend_span_m(e.driver, b0, b1, u, m.steer_max_rad, m.steer_rate_radps)
        return DL.line_error_m(e.driver, p, _stiffness(p), *span, u, bank, meas["yaw_rad"],
                               m.steer_rate_radps, DT)

    assert real[2.5] < 0.8 and real[3.3] > 1.0
    assert line(2.5) < 0.8 and line(3.3) > 1.0
    u = DL.line_keeping_speed(e.driver, p, _stiffness(p), b0, b1, m.speed_max_mps, bank,
                              meas["yaw_rad"], m.steer_max_rad, m.steer_rate_radps, DT)
    assert 2.5 < u < 3.3
    env.close()


def test_a_gentle_bend_keeps_the_top_speed_and_a_lane_change_its_plateau(params):
    """An R 100 m bend: the line keeps at the top speed (no cap). A lane change whose line
    is worse at 3-4 m/s than at 5-6 (the pure pursuit's resonance with its arcs, measured in
    the simulator on gen_acc_s1000_044: 1.7 and 4.1 m off against 0.91 and 0.84): the
    plateau's speed, not a crawl below the hole."""
    p = params
    gentle = _driver([dict(kind="straight", length_m=30.0),
                      dict(kind="arc", radius_m=100.0, angle_deg=30.0),
                      dict(kind="straight", length_m=60.0)])
    m = gentle.m
    args = (0.0, 0.0), 0.0, m.steer_max_rad, m.steer_rate_radps, DT
    assert DL.line_keeping_speed(gentle, p, _stiffness(p), 30.0, 82.0, m.speed_max_mps,
                                 *args) == m.speed_max_mps
    env = gym.make(ID, scenario="gen_acc_s1000_044")
    env.reset(seed=0)
    e = env.unwrapped
    (b0, b1), = DL.manoeuvres(e.route, 0.01)
    speeds = [DL.line_error_m(e.driver, p, _stiffness(p),
                              *DL.bend_span_m(e.driver, b0, b1, u, m.steer_max_rad,
                                              m.steer_rate_radps),
                              u, (0.0, 0.0), 0.0, m.steer_rate_radps, DT) for u in (3.5, 5.5)]
    assert speeds[0] > speeds[1] + DL.HOLE_RISE_M           # the hole is there
    assert DL.line_keeping_speed(e.driver, p, _stiffness(p), b0, b1, m.speed_max_mps,
                                 *args) > 4.5
    env.close()


def test_bends_closer_than_the_gap_are_one_manoeuvre():
    route = Path([Segment("straight", 20.0), Segment("arc", radius_m=10.0, angle_deg=30.0),
                  Segment("straight", 4.0), Segment("arc", radius_m=10.0, angle_deg=-30.0),
                  Segment("straight", 30.0), Segment("arc", radius_m=10.0, angle_deg=30.0),
                  Segment("straight", 20.0)])
    bends = DL.manoeuvres(route, 0.01)
    assert len(bends) == 2                          # the S (4 m apart), then the last arc
    assert bends[0][0] == pytest.approx(20.0, abs=1.5)
    assert bends[1][0] - bends[0][1] > DL.MERGE_GAP_M


def test_the_mpc_keeps_the_tramline_through_the_r6_bend_with_line_keeping():
    """Closed loop, gen_acc_s3_021 (seed 0): without the line's cap the MPC entered the bend
    at 3.15 m/s and left the line by 1.5 m; with it (the default) within the 1.0 m
    tramline, reaching the end, no tip-up."""
    env = gym.make(ID, scenario="gen_acc_s3_021")
    out = {}
    for budget in (0.0, DL.LINE_ERROR_M):
        ctl = MPCController(env, line_keeping=budget)
        t = run_episode(env, ctl, seed=0)
        out[budget] = (env.unwrapped.route.distances([x["x_m"] for x in t],
                                                     [x["y_m"] for x in t]).max(),
                       bool(t[-1]["is_success"]), any(x["tip_up"] for x in t))
    assert out[0.0][0] > 1.0
    err, reached, tipped = out[DL.LINE_ERROR_M]
    assert err <= 1.0 and reached and not tipped
    env.close()


def test_the_line_keeping_option_is_checked():
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.line_keeping"):
        MPCController(env, line_keeping=-0.1)
    with pytest.raises(ParameterError, match="mpc.line_keeping"):
        MPCController(env, line_keeping=float("nan"))
    env.close()


@pytest.mark.skipif(DL._compiled is None, reason="the C extension is not built")
@pytest.mark.parametrize("scenario", ["gen_acc_s3_021", "gen_acc_s1000_044",
                                      "acc_field_uturn_downhill_cross30"])
def test_the_compiled_line_is_the_python_line_bit_for_bit(scenario, monkeypatch):
    """``controllers/_profile.c: line_error`` against the Python loop (the reference) at
    speeds from a crawl to the top, where the line keeps and where it leaves by metres."""
    env = gym.make(ID, scenario=scenario)
    env.reset(seed=0)
    e = env.unwrapped
    meas, m = e.last_measurement, e.driver.m
    p = e.vehicle_params(meas["tank_fill"], meas["cylinder_output_m"])
    bank = (meas["roll_rad"], meas["pitch_rad"])
    for b0, b1 in DL.manoeuvres(e.route, 0.01):
        for u in (0.75, 1.0, 2.5, 3.15, 4.0, 6.9):
            args = (e.driver, p, _stiffness(p), *DL.bend_span_m(
                e.driver, b0, b1, u, m.steer_max_rad, m.steer_rate_radps), u, bank,
                meas["yaw_rad"], m.steer_rate_radps, DT)
            monkeypatch.setattr(DL, "COMPILED_LINE", False)
            reference = DL.line_error_m(*args)
            monkeypatch.setattr(DL, "COMPILED_LINE", True)
            assert DL.line_error_m(*args) == reference
    env.close()


def test_a_bends_cap_is_never_raised_while_ahead_and_kept_inside(params, monkeypatch):
    """LineKeeping searches a bend ahead again every REFRESH_STEPS calls (the measured bank
    changes) but keeps the lower of the searches (a cap that comes and goes brakes and
    accelerates the machine), and once the machine is in the bend's simulated span it
    searches no more. Searches stubbed: 3.0, then 4.0, then 2.0 m/s."""
    env = gym.make(ID, scenario="gen_acc_s3_021")
    env.reset(seed=0)
    e, m = env.unwrapped, env.unwrapped.driver.m
    speeds = iter([3.0, 4.0, 2.0])
    monkeypatch.setattr(DL, "line_keeping_speed", lambda *a, **k: next(speeds))
    lk = DL.LineKeeping()
    (b0, _), = DL.manoeuvres(e.route, 0.01)
    at = np.arange(0.0, 80.0)
    free = np.full(at.size, m.speed_max_mps)

    def cap():
        out = lk.bounded(e, params, at, free, (0.0, 0.0), 0.0, m.speed_max_mps, 0.01, DT)
        return float(out[int(b0)])                  # the machine at 0 m, the bend at b0

    assert cap() == 3.0
    for _ in range(DL.REFRESH_STEPS - 1):
        assert cap() == 3.0                         # not searched again yet
    assert cap() == 3.0                             # searched (4.0), not raised
    monkeypatch.setattr(type(e), "progress_m", property(lambda self: b0))   # in the span
    for _ in range(DL.REFRESH_STEPS + 1):
        lk.bounded(e, params, at, free, (0.0, 0.0), 0.0, m.speed_max_mps, 0.01, DT)
    assert next(speeds) == 2.0                      # the third search never ran
    env.close()


def test_the_saturated_yaw_model_is_the_linear_one_below_the_limit():
    """estimator.models.yaw_model_saturated expands the axle forces of yaw_model: where
    neither axle reaches mu N the two agree to rounding (1e-12 relative), on random states."""
    from estimator.models import yaw_model, yaw_model_saturated
    rng = np.random.default_rng(0)
    for _ in range(200):
        u, r, beta, delta = rng.uniform(0.5, 7), rng.uniform(-0.3, 0.3), rng.uniform(-0.05, 0.05), rng.uniform(-0.5, 0.5)
        a_r = rng.uniform(-0.3, 0.3)
        args = (u, r, beta, delta, 3e5, 3.4e5, 17000.0, 1.9, 1.7, 9e4, a_r)
        lin = yaw_model(math, *args)
        sat = yaw_model_saturated(math, *args, 1e6)
        assert np.allclose(sat, lin, rtol=1e-12, atol=1e-12)


def test_beyond_the_friction_limit_the_bicycle_turns_at_mu_g_cos_delta():
    """Independent reference: the bicycle at a fixed steering delta and speed u on flat
    ground, integrated to its steady state. Where the front axle reaches mu N_f (delta 0.4
    rad at 8 m/s; its linear demand is > 1.3 mu g) the steady yaw balance L_r F_r = L_f
    cos(delta) F_f and side balance m u r = F_f cos(delta - beta) + F_r cos(beta) give
    u r = mu g cos(delta) (beta ~ 0.01: its cosines' error < 1e-3): tolerance 0.5 %. At 0.1
    rad neither axle clips and the saturated and linear models agree (1e-9)."""
    from estimator.models import yaw_model, yaw_model_saturated
    m, l_f, l_r, i_z, mu = 17000.0, 1.9, 1.7, 9e4, DL.LINE_FRICTION
    c = axle_cornering_stiffness(4.0, m)
    c_f, c_r = 2 * c * l_r / (l_f + l_r), 2 * c * l_f / (l_f + l_r)

    def steady_lateral(delta, u, model):
        r = beta = 0.0
        for _ in range(30000):                      # 30 s in 1 ms steps
            psi_dd, beta_d = model(u, r, beta, delta, c_f, c_r, m, l_f, l_r, i_z, 0.0)
            r, beta = r + psi_dd * 1e-3, beta + beta_d * 1e-3
        return u * r
    sat = lambda *a: yaw_model_saturated(math, *a, mu)
    lin = lambda *a: yaw_model(math, *a)
    assert steady_lateral(0.4, 8.0, sat) == pytest.approx(mu * G * math.cos(0.4), rel=0.005)
    assert steady_lateral(0.4, 8.0, lin) > 1.3 * mu * G
    assert steady_lateral(0.1, 4.0, sat) == pytest.approx(steady_lateral(0.1, 4.0, lin),
                                                          rel=0.0, abs=1e-9)
