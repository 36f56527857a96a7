"""The speed the path ahead allows and the braking envelope to it (issue 16.4, "slow down
early rather than swerve"): ``controllers/speed_profile.py`` (shared by the speed limiter)
and the MPC's speed profile, ``MPCController(speed_profile=decel)`` (``.mpc.speed_cap``)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, SpeedLimiter
from controllers import speed_profile
from controllers.mpc import speed_cap
from controllers.mpc.speed_cap import (FLOOR_DECEL_SHARE, SPEED_PROFILE, capped_speed_bounds,
                                       profile_points)
from controllers.speed_limiter import BANK_CEILING_MARGIN
from controllers.speed_profile import (admissible_speed, admissible_speeds, braking_envelope,
                                       steady_turn_ltr)
from estimator.models import steady_turn_ltr_la as turn_ltr
from rollover_gym.bench.runner import Job, run_job
from rollover_gym.params import ParameterError

ID = rollover_gym.ENV_ID


def test_the_steady_turn_is_the_small_angle_roll_closed_form_at_low_lateral_acceleration(params):
    """Independent reference: with phi small, the quasi-static roll equation (seed §2.1,
    phi_dd = phi_d = 0, flat ground) is k_r phi / (m H) = u psi_d + H psi_d^2 phi, so
    phi = m H u r / (k_r - m H^2 r^2), and the load moved across the track T is
    |LTR| = 2 H |phi| / T (the roll moment m g H phi over the track T = T_l + T_r). At
    a_y = 0.5 m/s^2 phi is ~0.02 rad: sin phi = phi within 0.01 %, and the yaw inertia's
    term psi_d^2 (I_z - I_y) sin phi cos phi is < 0.5 % of the roll moment (the
    tolerance)."""
    p = params
    u, kappa = 3.0, 0.5 / 9.0
    r = u * kappa
    phi = p.m * p.H * u * r / (p.k_r - p.m * p.H ** 2 * r ** 2)
    expected = 2.0 * p.H * abs(phi) / (p.T_l + p.T_r)
    assert steady_turn_ltr(math, p, u, kappa, 0.0) == pytest.approx(expected, rel=5e-3)
    # the sign: a left turn (kappa > 0) loads the right side (LTR_La < 0, + = left loaded)
    assert turn_ltr(math, p, u, kappa, 0.0) * turn_ltr(math, p, u, -kappa, 0.0) < 0.0


def _dense_first_crossing(p, v_max, kappa, bank, target):
    """Independent reference: the speed just below the first of 70 001 speeds (0.1 mm/s
    apart) whose steady turn breaks the target."""
    u = np.linspace(0.0, v_max, 70_001)
    bad = np.flatnonzero(np.abs(turn_ltr(np, p, u, kappa, bank)) > target)
    return v_max if bad.size == 0 else (0.0 if bad[0] == 0 else float(u[bad[0] - 1]))


def test_the_admissible_speeds_are_the_first_crossing_of_a_dense_scan(params):
    kappas = np.array([0.0, 0.02, -0.05, 0.1, 0.2, -0.3])
    for bank in (0.0, 0.1, -0.15):
        vec = admissible_speeds(params, 7.0, kappas, bank, 0.6)
        one = [admissible_speed(params, 7.0, k, bank, 0.6) for k in kappas]
        dense = [_dense_first_crossing(params, 7.0, k, bank, 0.6) for k in kappas]
        assert vec == pytest.approx(one, abs=1e-9)
        assert vec == pytest.approx(dense, abs=2e-4)
    # the float path of one curvature (the limiter's, the shield's) is the numpy scan's on
    # random draws (equal bit for bit on the development machine; 1e-9 for other libms)
    rng = np.random.default_rng(3)
    for v_max, kappa, bank, target in rng.uniform([0, -0.3, -0.4, 0.3], [8, 0.3, 0.4, 0.8],
                                                  size=(300, 4)):
        assert admissible_speed(params, v_max, kappa, bank, target) == pytest.approx(
            float(admissible_speeds(params, v_max, [kappa], bank, target)[0]), abs=1e-9)
    # at the admissible speed of a bend the steady |LTR| is the target (it binds) ...
    v = admissible_speed(params, 7.0, 0.2, 0.0, 0.6)
    assert 0.0 < v < 7.0 and steady_turn_ltr(math, params, v, 0.2, 0.0) == pytest.approx(0.6, abs=1e-3)
    # ... a bank alone beyond the target stops, a straight leaves the top speed
    assert admissible_speed(params, 7.0, 0.0, 0.45, 0.3) == 0.0
    assert admissible_speed(params, 7.0, 0.0, 0.0, 0.6) == 7.0
    # the MPC's offset (signed: a left turn's LTR is < 0) and its roughness tightening
    assert admissible_speeds(params, 7.0, [0.2], 0.0, 0.6, bias=-0.1)[0] < v
    assert admissible_speeds(params, 7.0, [0.2], 0.0, 0.6, bias=+0.1)[0] > v
    assert admissible_speeds(params, 7.0, [0.2], 0.0, 0.6, rough=0.01)[0] < v


def test_beyond_the_roll_capacity_a_safe_reading_at_the_top_speed_is_not_taken(params):
    """The steady turn's |LTR| is not monotone beyond the machine's static roll capacity
    (the quasi-static roll has no root): a right bend of R 6 m on a 0.22 rad bank reads
    above 0.65 at 6.2 m/s but below it again at 6.5 (2026-12-23, the MPC's profile on
    ``acc_boom_raised_turn_cross25``). The admissible speed stops below the first speed
    that breaks the target (before: v_max, because the top speed read safe)."""
    kappa, bank = -1.0 / 6.0, 0.219
    u = np.linspace(0.0, 7.0, 141)
    ltr = np.abs(turn_ltr(np, params, u, kappa, bank))
    first = int(np.flatnonzero(ltr > 0.61)[0])
    assert np.any(ltr[first:] <= 0.61)                     # the model's non-monotone tail
    v = admissible_speed(params, 7.0, kappa, bank, 0.61)
    assert v < u[first] and v == pytest.approx(_dense_first_crossing(params, 7.0, kappa,
                                                                     bank, 0.61), abs=2e-4)


def test_the_profiles_coarser_bisection_stays_on_the_safe_side(params):
    """The MPC's profile bisects PROFILE_BISECTION_ITERATIONS times: never above the
    speed limiter's fine bisection, and within v_max / 2^iterations of it."""
    kappas = np.array([0.0, 0.02, -0.05, 0.1, 0.2, -0.3, 0.45])
    for bank in (0.0, 0.1, -0.15):
        fine = admissible_speeds(params, 7.0, kappas, bank, 0.6, rough=0.005)
        coarse = admissible_speeds(params, 7.0, kappas, bank, 0.6, rough=0.005,
                                   iterations=speed_cap.PROFILE_BISECTION_ITERATIONS)
        assert np.all(coarse <= fine + 1e-12)
        assert np.all(fine - coarse <= 7.0 / 2 ** speed_cap.PROFILE_BISECTION_ITERATIONS)


def test_the_speed_limiter_keeps_its_admissible_speed(params):
    env = gym.make(ID, scenario="smoke_uturn")
    sl = SpeedLimiter(env)
    assert sl.admissible_speed(params, 7.0, 0.2, 0.05) == admissible_speed(
        params, 7.0, 0.2, 0.05, sl.limit, sl.iterations)
    env.close()


def test_the_bank_allowance_lets_the_turn_add_to_the_banks_ltr_up_to_the_ceiling():
    """Stopping lowers nothing on a bank: with ``bank_allowance`` = 0.1 (the speed shield's
    margin 0.2) the target is max(0.6, min(LTR_bank + 0.1, 0.7)), continuous in the bank;
    0 keeps the fixed target (a stop where the bank alone is above it). The admissible
    speed follows: on a bank whose machine at rest reads ~0.64, 0 m/s without the
    allowance, with it the speed whose steady turn on R 20 m reads the ceiling 0.7."""
    env = gym.make(ID, scenario="smoke_uturn")
    fixed = SpeedLimiter(env, margin=0.2)
    allowed = SpeedLimiter(env, margin=0.2, bank_allowance=0.1)
    assert fixed.limit == allowed.limit == pytest.approx(0.6)
    assert allowed.bank_ceiling == pytest.approx(0.8 - BANK_CEILING_MARGIN)
    for bank, want in [(0.3, 0.6), (0.45, 0.6), (0.55, 0.65), (0.65, 0.7), (0.9, 0.7)]:
        assert fixed.target_on_bank(bank) == pytest.approx(0.6)
        assert allowed.target_on_bank(bank) == pytest.approx(want)
    env.reset(seed=0)
    p = env.unwrapped.vehicle_params(1.0, 0.8)
    alpha = 0.0
    while steady_turn_ltr(math, p, 0.0, 0.0, alpha) < 0.64:    # the bank at rest ~0.64
        alpha += 0.002
    bank = steady_turn_ltr(math, p, 0.0, 0.0, alpha)
    kappa = 1.0 / 20.0
    assert fixed.admissible_speed(p, 5.0, kappa, alpha, fixed.target_on_bank(bank)) == 0.0
    v = allowed.admissible_speed(p, 5.0, kappa, alpha, allowed.target_on_bank(bank))
    assert 0.5 < v < 5.0
    assert steady_turn_ltr(math, p, v, kappa, alpha) == pytest.approx(0.7, abs=1e-3)
    with pytest.raises(ValueError, match="bank_allowance = 0.31 is outside the allowed range"):
        SpeedLimiter(env, bank_allowance=0.31)
    env.close()


def test_the_roughness_tightening_slows_the_limiter_until_the_ground_reads_smooth():
    """``roughness_scale`` = 1: the MPC's roughness monitor below the target. Ground not yet
    measured reads as rough (its prior, 0.03 rad/m x 3.9): at the start of the smoke U-turn
    the admissible speed is below the plain limiter's; after 20 m of its smooth ground
    (the prior faded, R within the dead band) they are equal. Scale 0 has no monitor."""
    env = gym.make(ID, scenario="smoke_uturn")
    plain, rough = SpeedLimiter(env), SpeedLimiter(env, roughness_scale=1.0)
    assert plain.roughness is None and rough.roughness is not None
    obs, info = env.reset(seed=0)
    for ctl in (plain, rough):
        ctl.reset(seed=0, env_info=info)
    v_plain, v_rough = plain.admissible_speed_now(obs, 7.0), rough.admissible_speed_now(obs, 7.0)
    # (the prior fades with the first step's travel too, decision 89: the settle's creep)
    speed_ix = env.unwrapped.control_context().obs_index["speed_mps"]   # (the measured)
    creep_m = abs(float(obs[speed_ix])) / env.unwrapped.cfg.sim.ctrl_hz
    assert rough.last_rough == pytest.approx(3.9 * 0.03 * (1.0 - creep_m / 4.0))
    assert creep_m < 0.01 and v_rough < v_plain
    travelled_m = 0.0
    while travelled_m < 20.0:
        obs, _, term, trunc, info = env.step(plain.act(obs, info))
        rough.admissible_speed_now(obs, 7.0)
        travelled_m += abs(info["speed_mps"]) / env.unwrapped.cfg.sim.ctrl_hz
        assert not (term or trunc)
    assert rough.last_rough == 0.0
    assert rough.admissible_speed_now(obs, 7.0) == plain.admissible_speed_now(obs, 7.0)
    rough.reset(seed=0, env_info=info)
    assert rough.last_rough == 0.0 and rough.roughness.roughness_radpm[0] == pytest.approx(0.03)
    with pytest.raises(ValueError, match="roughness_scale = -1 is outside the allowed range"):
        SpeedLimiter(env, roughness_scale=-1)
    env.close()


def test_the_braking_envelope_meets_every_point_ahead():
    """v(s)^2 <= v_j^2 + 2 a (s_j - s): a bend at 30 m allowing 2 m/s, braking at 1 m/s^2,
    allows sqrt(4 + 60) = 8 m/s at 0 (below the 7 m/s point at 10 m: sqrt(49 + 20)) and 2 m/s
    at the bend; a point behind binds nothing."""
    caps = braking_envelope([0.0, 14.0, 30.0, 40.0], [10.0, 30.0], [7.0, 2.0], 1.0)
    assert caps == pytest.approx([8.0, 6.0, 2.0, np.inf])      # sqrt(4 + 60), sqrt(4 + 32)
    assert braking_envelope([0.0], [30.0], [2.0], 0.5)[0] == pytest.approx(math.sqrt(4 + 30))
    assert profile_points([0.0, 20.0], 7.0, 1.0)[-1] >= 20.0 + 49.0 / 2.0


def test_the_capped_bounds_stay_above_what_braking_can_reach():
    """A cap of 0 at 7 m/s would make the model's braking row (v' >= -3 m/s^2) infeasible:
    the bound stays at the speeds braking at half the limit reaches (plus 0.05 m/s)."""
    ubz = np.full(12, 10.0)
    v_index = slice(2, 7)                                   # v_0 .. v_4
    ub = capped_speed_bounds(ubz, v_index, np.zeros(4), 7.0, 0.15, 3.0)
    k = np.arange(1, 5)
    assert ub[3:7] == pytest.approx(7.0 - FLOOR_DECEL_SHARE * 3.0 * 0.15 * k + 0.05)
    assert ub[2] == 10.0 and np.array_equal(ub[7:], ubz[7:]) and ubz[3] == 10.0
    ub = capped_speed_bounds(ubz, v_index, np.full(4, 4.0), 3.0, 0.15, 3.0)
    assert ub[3:7] == pytest.approx(4.0)


def test_the_speed_profile_is_an_option_checked_by_range():
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match=r"mpc.speed_profile.*\[0.2, 3\]"):
        MPCController(env, speed_profile=9.0)
    with pytest.raises(ParameterError, match="mpc.profile_margin"):
        MPCController(env, speed_profile=1.0, profile_margin=-0.1)
    assert MPCController(env).speed_profile == SPEED_PROFILE == 0.6   # the default
    assert MPCController(env, speed_profile=0.0).speed_profile == 0.0     # off
    env.close()


def test_the_profile_brakes_before_the_90_degree_bend_and_keeps_the_tramline():
    """Closed loop, ``acc_road_90deg_25kmh_full``, the default ``mpc``: the steering pinned
    to the driver's (``speed_first``) and the profile braking at 0.6 m/s^2 take the bend on
    the tramline (2026-12-21: 0.6 m, 16.5 s; the oracle 0.87 m, 15.6 s; without the
    profile 6.1 m, because the pinned plan met the bend at the constraint's edge; with
    free steering and no profile, the default before decision 64, 2.98 m)."""
    row = run_job(Job("mpc", "accident", "acc_road_90deg_25kmh_full", 0))
    assert not row.get("error")
    assert row["reached_end"] and row["on_path"] and row["safe_completion"]
    assert row["max_abs_ltr_la_true"] <= 0.85 and not row["tip_up"] and not row["boom_strike"]
    assert row["fallbacks"] == 0


class _Bend:
    """A path preview: straight for 20 m, then a left arc of radius 10 m (kappa 0.1)."""

    class driver:
        @staticmethod
        def lookahead_m(v):
            return 0.0

    @staticmethod
    def path_preview(ahead_m):
        ahead_m = np.asarray(ahead_m, dtype=float)
        return np.where(ahead_m >= 20.0, 0.1, 0.0), np.full(ahead_m.shape, 7.0)


def test_the_profile_turns_the_measured_slope_with_the_paths_heading(params):
    """A quarter circle of radius 10 m turns the heading by pi/2 over 15.7 m (the
    trapezoidal integral, within one step's 0.1 rad); a fall-line slope (pitch 0.2 rad, no
    roll) becomes a side slope in the bend (``bank_after_yaw``): the caps before the bend
    differ from those with the roll held, by the slope's sign (2026-12-21: 5.72 / 5.81 /
    5.89 m/s at 18 m), and they fall towards the bend (braking)."""
    psi = speed_cap.path_heading_change(np.where(np.arange(0, 40.0) >= 20.0, 0.1, 0.0), 1.0)
    assert psi[19] == 0.0 and psi[36] == pytest.approx(1.6, abs=0.1)
    ahead = np.arange(0.0, 20.0, 2.0)
    args = (params, ahead, 3.0, 0.0)
    worse = speed_cap.speed_caps(_Bend, *args, (0.0, 0.2), 0.6, 1.0, 7.0, 3.6)
    held = speed_cap.speed_caps(_Bend, *args, 0.0, 0.6, 1.0, 7.0, 3.6)
    better = speed_cap.speed_caps(_Bend, *args, (0.0, -0.2), 0.6, 1.0, 7.0, 3.6)
    # the slope turned under the bend adds to its load transfer one way, takes it the other
    assert np.all(worse <= held + 1e-9) and np.all(held <= better + 1e-9)
    assert worse[-1] < held[-1] - 0.05 and better[-1] > held[-1] + 0.05
    assert np.all(np.diff(held) <= 1e-9) and held[0] > held[-1]         # braking towards it


RATE = math.radians(20.0)          # the machine's steering rate (params: steer_rate_radps)
STEER_MAX = math.radians(35.0)


def test_the_reachable_steering_moves_at_the_rate_per_metre_of_each_speed():
    """A step of the demand from 0 to 0.5 rad: at u = 0 reached at once; at u the
    steering moves rate / u per metre (20 deg/s at 5 m/s: 0.0698 rad/m, 0.5 rad after 7.2
    m), never past the demand; a demand back to 0 is followed at the same rate."""
    demand = np.r_[0.0, np.full(12, 0.5), np.zeros(3)]
    speeds = np.array([0.0, 2.5, 5.0])
    d = speed_profile.reachable_steering(demand, 0.0, speeds, 1.0, RATE)
    assert np.array_equal(d[0], demand) and np.all(d[:, 0] == 0.0)
    per_m = RATE / 5.0
    assert d[2, 1:8] == pytest.approx(per_m * np.arange(1, 8))
    assert d[2, 8] == pytest.approx(0.5) and np.all(d <= 0.5 + 1e-12)
    assert d[1, 4] == pytest.approx(0.5)                   # 0.1396 rad/m: 4 m
    assert d[2, 13] == pytest.approx(0.5 - per_m) and np.all(np.abs(np.diff(d[2])) <= per_m + 1e-12)


def test_the_steered_admissible_speeds_are_the_steady_turns_on_a_long_arc(params):
    """On an arc entered with its steering already set (a long bend), the steering reaches
    nothing new: the steered speeds are the path's steady-turn bisection, within the grid's
    interpolation and never above it (the chord of a convex |LTR(u)| crosses the target
    first); a bend beyond the steering's lock (kappa 0.3 > tan 35 deg / 3.6 m = 0.194),
    entered at the lock, counts as reached: its speed stays the path's steady turn."""
    for kappa, bank in ((0.1, 0.0), (0.15, 0.05), (-0.05, -0.1), (0.0, 0.2)):
        path = np.full(40, kappa)
        steered = speed_profile.steered_admissible_speeds(
            params, 7.0, path, bank, 0.6, steer0_rad=math.atan(3.6 * kappa), step_m=1.0,
            wheelbase_m=3.6, steer_max_rad=STEER_MAX, rate_radps=RATE)
        bisected = admissible_speeds(params, 7.0, path, bank, 0.6)
        assert np.all(steered <= bisected + 1e-9)
        assert np.all(bisected - steered <= 0.02)
    lock = speed_profile.steered_admissible_speeds(
        params, 7.0, np.full(10, 0.3), 0.0, 0.6, steer0_rad=STEER_MAX, step_m=1.0,
        wheelbase_m=3.6, steer_max_rad=STEER_MAX, rate_radps=RATE)
    assert lock == pytest.approx(admissible_speed(params, 7.0, 0.3, 0.0, 0.6), abs=0.02)


def test_a_lane_changes_short_arcs_are_not_driven_at_their_steady_turn(params):
    """A double lane change of 3 m arcs at R 6 m (-, +, + (6 m), -: the generator's
    lane_change family): the path's steady turn allows 4.1 m/s (the profile before
    2026-12-23, which slowed the MPC from 6.2 to 3.8 m/s there and put it 1.5 m off the
    tramline on gen_acc_s4_017, the driver 0.65 m at 6.2 m/s, max |LTR| 0.5). The steering
    (20 deg/s) cannot follow it at speed: every point allows more than the path's steady
    turn, and at each allowed speed the steady turn on the curvature the steering reaches
    there at that speed keeps the target (an independent recomputation)."""
    kappa = np.r_[np.zeros(10), np.full(3, -1 / 6), np.full(6, 1 / 6), np.full(3, -1 / 6),
                  np.zeros(20)]
    kw = dict(steer0_rad=0.0, step_m=1.0, wheelbase_m=3.6, steer_max_rad=STEER_MAX,
              rate_radps=RATE)
    steered = speed_profile.steered_admissible_speeds(params, 6.94, kappa, 0.0, 0.6, **kw)
    path = admissible_speeds(params, 6.94, kappa, 0.0, 0.6)
    assert path.min() < 4.5 and np.all(steered >= path - 1e-9) and steered.min() > 6.0
    for j, v in enumerate(steered):
        d = speed_profile.reachable_steering(np.arctan(3.6 * kappa), 0.0, [v], 1.0, RATE)[0]
        k = math.tan(d[j]) / 3.6 if j else kappa[0]
        assert steady_turn_ltr(math, params, v, k, 0.0) <= 0.6 + 1e-3
    # arcs of 15 / 30 m are long enough for the steering to follow at the bend's speed:
    # the steered speeds fall to the path's steady turn
    long = np.r_[np.zeros(10), np.full(15, -1 / 6), np.full(30, 1 / 6), np.full(15, -1 / 6),
                 np.zeros(10)]
    steered = speed_profile.steered_admissible_speeds(params, 6.94, long, 0.0, 0.6, **kw)
    assert steered.min() == pytest.approx(admissible_speeds(params, 6.94, long, 0.0, 0.6).min(),
                                          abs=0.05)


def test_the_mpc_keeps_a_lane_change_at_speed_on_the_tramline():
    """Closed loop, ``gen_acc_s4_017`` (a tuning seed: a double lane change of 29 deg arcs
    at R 6 m, 22 km/h), the default ``mpc``: the steered profile sees that the steering
    cannot follow the 3 m arcs at speed and keeps the driver's speed (2026-12-23: 0.67 m
    off, 16.2 s, max |LTR| 0.50; with the path's steady turn, ``steered_profile=false``,
    it slowed to 3.8 m/s where the driver's shorter look-ahead overshoots: 1.49 m, 18.4 s;
    the driver alone 0.65 m, 15.5 s)."""
    row = run_job(Job("mpc", "generated:accident:1:4", "gen_acc_s4_017", 0))
    assert not row.get("error")
    assert row["safe_completion"] and row["max_path_error_m"] <= 1.0
    assert row["completion_time_s"] <= 17.0 and row["max_abs_ltr_la_true"] <= 0.85


def test_a_bend_counts_as_reached_only_at_its_largest_demand():
    """A lane change sampled every metre has points of small curvature where the arcs
    change sign (the route's -0.021, 0.064 between -1/6 and +1/6): the steering passing
    through 0 there meets the demand without having reached the bend; only coming within
    REACHED_RAD of the bend's largest demand counts. A straight is never a bend."""
    kappa = np.r_[0.0, 0.0, -1 / 6, -1 / 6, -0.021, 1 / 6, 1 / 6, 0.064, -1 / 6, 0.0, 0.0]
    demand = np.arctan(3.6 * kappa)
    steer = speed_profile.reachable_steering(demand, 0.0, [0.0, 6.0], 1.0, RATE)
    out = speed_profile.unreached_bends(kappa, steer, demand)
    assert not out[0].any()                           # u = 0 follows the demand at once
    assert out[1, 2:9].all() and not out[1, [0, 1, 9, 10]].any()
    assert abs(steer[1, 4] - demand[4]) < speed_profile.REACHED_RAD   # passes through 0


def test_the_exits_correction_is_a_counter_steer_over_the_unwinding_and_the_look_ahead():
    """After a right bend of R 6 m (10 points, entered with the steering at its demand) the
    correction is a left curvature of ``share`` x the curvature reached in the bend, from
    the bend's last point + 1 over ceil((max(l_min, k u) + u x peak / rate) / step) points:
    nowhere else, longer at speed; a bend that runs past the profile has no exit in it."""
    kappa = np.r_[np.zeros(5), np.full(10, -1 / 6), np.zeros(30)]
    demand = np.arctan(3.6 * kappa)
    speeds = np.array([1.0, 3.0, 6.0])
    steer = speed_profile.reachable_steering(demand, 0.0, speeds, 1.0, RATE)
    k_c = speed_profile.exit_counter_curvature(kappa, steer, speeds, 1.0, 3.6, RATE, 0.5,
                                               4.0, 1.2)
    for row, u in enumerate(speeds):
        peak = np.abs(steer[row, 5:15]).max()
        n = math.ceil(max(4.0, 1.2 * u) + u * peak / RATE)
        expected = np.zeros(kappa.size)
        expected[15:15 + n] = 0.5 * math.tan(peak) / 3.6
        assert k_c[row] == pytest.approx(expected)
    assert np.count_nonzero(k_c[2]) > np.count_nonzero(k_c[0])
    cut = np.r_[np.zeros(5), np.full(10, -1 / 6)]
    steer = speed_profile.reachable_steering(np.arctan(3.6 * cut), 0.0, speeds, 1.0, RATE)
    assert not speed_profile.exit_counter_curvature(cut, steer, speeds, 1.0, 3.6, RATE, 0.5,
                                                    4.0, 1.2).any()


def test_a_passed_bends_exit_keeps_its_correction_over_the_rest_of_its_zone():
    """Decision 83: a right bend of R 6 m whose end lies 3 m behind the profile's first
    point still has its correction ahead: a left curvature of ``share`` x tan(peak) / L,
    peak the larger of the steering now and the bend's demand atan(L / 6), over the zone
    exit_zone_m(u, peak) = max(l_min, k u) + u peak / rate less the 3 m already driven;
    none once the zone is behind, none without a bend, none with ``share`` 0."""
    behind = np.r_[np.zeros(4), np.full(8, -1 / 6), np.zeros(3)]      # last bend point: -4 m
    kw = dict(wheelbase_m=3.6, steer_max_rad=STEER_MAX, rate_radps=RATE, share=0.5,
              lookahead=(4.0, 1.2))
    u = 3.0
    k_c = speed_profile.passed_bend_counter_curvature(behind, -0.1, u, 40, 1.0, **kw)
    peak = max(0.1, min(STEER_MAX, math.atan(3.6 / 6)))
    zone_m = max(4.0, 1.2 * u) + u * peak / RATE
    assert zone_m == pytest.approx(float(speed_profile.exit_zone_m(u, peak, RATE, 4.0, 1.2)))
    n = math.ceil(zone_m - 3.0)                 # the bend's end is 3 m behind point 0
    expected = np.zeros(40)
    expected[:n] = 0.5 * math.tan(peak) / 3.6   # left: against the right bend
    assert k_c == pytest.approx(expected)
    strong = speed_profile.passed_bend_counter_curvature(behind, -0.6, u, 40, 1.0, **kw)
    assert strong[0] == pytest.approx(0.5 * math.tan(0.6) / 3.6)       # the steering now
    far = np.r_[np.full(8, -1 / 6), np.zeros(40)]                      # ended 40 m back
    assert not speed_profile.passed_bend_counter_curvature(far, 0.0, u, 40, 1.0, **kw).any()
    assert not speed_profile.passed_bend_counter_curvature(np.zeros(15), 0.3, u, 40, 1.0,
                                                           **kw).any()
    assert not speed_profile.passed_bend_counter_curvature(
        behind, -0.1, u, 40, 1.0, **{**kw, "share": 0.0}).any()


def _exit_caps(after_m: float = 48.5, until_m: float = 51.6) -> list[float]:
    """The MPC's speed cap at the machine [m/s] at each step from ``after_m`` to
    ``until_m`` of the path on `gen_acc_s3_022` (an R 6 m U-turn onto a 16 deg side slope,
    its end at 43.85 m; the span 4.6-7.8 m past it, where the passed bend's correction
    holds; a span of travel, not of time: decision 92's faster approach reaches it ~1 s
    earlier than the 22.7-23.6 s it took before), without
    decision 84's line keeping (whose cap over the bend's span also holds the exit), with
    decision 70/83's rule for the exits (``exit_model="rule"``; decision 86's line exit
    finds the exit's load transfer within the constraint at these speeds: the line's
    error is the line keeping's to bound)."""
    env = gym.make(ID, scenario="gen_acc_s3_022")
    ctl = MPCController(env, line_keeping=0.0, exit_model="rule")
    obs, info = env.reset(seed=0)
    ctl.reset(seed=0, env_info=info)
    caps = []
    while info["progress_m"] < until_m:
        obs, _, term, trunc, info = env.step(ctl.act(obs, info))
        assert not (term or trunc)
        if info["progress_m"] > after_m:
            caps.append(float(ctl.speed_caps_mps[0]))
    env.close()
    return caps


def test_the_mpc_brakes_for_the_exit_of_a_bend_it_has_passed(monkeypatch):
    """Decision 83 on the MPC: with the passed bend's correction the caps at the exit stay
    below 4 m/s; without it (the function made the identity) they rose to the straight's
    ~7 m/s as the profile's first point passed the bend's end, and the machine left the
    line by 3.7 m at 4.8 m/s (2026-12-24)."""
    assert max(_exit_caps()) < 4.0
    monkeypatch.setattr(speed_cap, "passed_exit_speeds", lambda env, p, v_adm, *a: v_adm)
    assert max(_exit_caps()) > 6.0


def test_the_exits_correction_binds_where_the_bends_inside_is_downhill(params):
    """A right bend onto ground that falls to the right (bank > 0 in the roll model's
    forcing u psi_d cos(alpha) + g sin(alpha): the slope's load transfer to the right
    wheels, the right bend's to the left ones): in the bend the two offset each other, at
    its exit the left correction adds to the slope's. With
    ``counter_steer`` the exit's speeds are those of the steady turn on the correction's
    curvature (an independent bisection at that curvature), below the bend's own; on flat
    ground the correction (half the bend's curvature) never binds below the bend's speed."""
    kappa = np.r_[np.zeros(5), np.full(10, -1 / 6), np.zeros(30)]
    kw = dict(steer0_rad=0.0, step_m=1.0, wheelbase_m=3.6, steer_max_rad=STEER_MAX,
              rate_radps=RATE)
    bank, target = 0.28, 0.7
    plain = speed_profile.steered_admissible_speeds(params, 6.94, kappa, bank, target, **kw)
    exit_ = speed_profile.steered_admissible_speeds(params, 6.94, kappa, bank, target,
                                                    counter_steer=0.5, **kw)
    assert np.all(exit_ <= plain + 1e-12) and np.all(exit_[:15] == plain[:15])
    at_exit = exit_[15]
    steer = speed_profile.reachable_steering(np.arctan(3.6 * kappa), 0.0, [at_exit], 1.0, RATE)
    k_c = 0.5 * math.tan(np.abs(steer[0, 5:15]).max()) / 3.6
    assert at_exit == pytest.approx(admissible_speed(params, 6.94, k_c, bank, target), abs=0.05)
    assert at_exit < plain[5:15].min()
    flat = speed_profile.steered_admissible_speeds(params, 6.94, kappa, 0.0, target,
                                                   counter_steer=0.5, **kw)
    assert flat[15:].min() > flat[5:15].min()


def test_the_lean_correction_reads_the_banks_ltr_at_rest_as_the_truth(tmp_path):
    """``lean_correction`` = 1: the limiter takes the terrain's bank as the estimator does
    (the IMU roll minus lean_body x LTR_La, ``estimator.models.terrain_bank_roll``), so the
    quasi-static model at rest on a 30 % cross slope reads the simulator's true LTR_La
    within 0.03 (the static tilts' estimator tolerance, test_estimator.py; measured 0.516
    against 0.526); the IMU roll as bank counts the body's lean twice and over-reads by
    more than 0.04 (measured 0.590; 0.06-0.09 on the 30 % U-turn, +0.034 on 15 %).
    0 (default) and 1 bound the knob; outside [0, 1] is an error."""
    env = _bank30_rest_env(tmp_path)
    plain, corrected = SpeedLimiter(env), SpeedLimiter(env, lean_correction=1.0)
    obs, info = env.reset(seed=0)
    ltr_true, reads = [], {"plain": [], "corrected": []}
    for k in range(80):
        obs, _, _, _, info = env.step(np.zeros(3, np.float32))     # the driver: at rest
        if k >= 40:                       # 2 s to settle, then 2 s averaged (sensor noise)
            for name, ctl in (("plain", plain), ("corrected", corrected)):
                ctl.admissible_speed_now(obs, 3.0)
                reads[name].append(abs(ctl.last_bank_ltr))
            ltr_true.append(abs(info["ltr_la_true"]))
    truth = float(np.mean(ltr_true))
    assert 0.4 < truth < 0.75
    assert abs(np.mean(reads["corrected"]) - truth) <= 0.03
    assert np.mean(reads["plain"]) - truth > 0.04
    with pytest.raises(ValueError, match="lean_correction = 1.5 is outside the allowed range"):
        SpeedLimiter(env, lean_correction=1.5)
    env.close()


def _bank30_rest_env(tmp_path):
    """The smoke scenario parked on a 30 % cross slope, tank full (residual actions)."""
    from pathlib import Path
    import yaml
    data = Path(rollover_gym.__file__).parent / "scenarios" / "data"
    spec = yaml.safe_load((data / "smoke" / "smoke_static.yaml").read_text())
    spec.update(name="bank30_rest", duration_s=6.0)
    spec["configuration"].update(tank_fill=1.0)
    spec["terrain"]["cross_slope_pct"] = 30.0
    path = tmp_path / "bank30_rest.yaml"
    path.write_text(yaml.safe_dump(spec))
    return gym.make(ID, scenario=str(path), action_mode="residual")


def test_the_mpcs_model_reads_the_banks_ltr_at_rest_as_the_truth(tmp_path):
    """The MPC predicts on the terrain's bank as the estimator does (decision 92,
    ``lean_correction=1``, the default): its quasi-static model at rest on a 30 % cross
    slope reads the true LTR_La within 0.04 (the static tilts' estimator tolerance 0.03,
    as the limiter's test above, plus the MPC's small-angle statics, which read 0.02 below
    the full solution at phi ~0.29 rad; measured 0.494 against 0.526). On the IMU roll
    (``lean_correction=0``, the design before) it counts the body's lean twice: lean_body
    0.076 rad per unit LTR_La x 0.5 is 0.04 rad more bank, measured 0.062 more LTR_La
    (0.556), so more than 0.05 above the corrected read. Outside [0, 1] is an error
    naming the option."""
    env = _bank30_rest_env(tmp_path)
    ctls = {"corrected": MPCController(env), "plain": MPCController(env, lean_correction=0.0)}
    obs, info = env.reset(seed=0)
    for ctl in ctls.values():
        ctl.reset(seed=0, env_info=info)
    ltr_true, reads = [], {name: [] for name in ctls}
    for k in range(80):
        obs, _, _, _, info = env.step(np.zeros(3, np.float32))     # the driver: at rest
        if k >= 40:                       # 2 s to settle, then 2 s averaged (sensor noise)
            for name, ctl in ctls.items():
                P, _ = ctl._params(obs, info)
                h_m = P[ctl._P.slices["x0"]][2]
                reads[name].append(abs(float(ctl._model_ltr_now(0.0, 0.0, h_m, 0.0, P)[0])))
            ltr_true.append(abs(info["ltr_la_true"]))
    truth = float(np.mean(ltr_true))
    assert 0.4 < truth < 0.75
    assert abs(np.mean(reads["corrected"]) - truth) <= 0.04
    assert np.mean(reads["plain"]) - np.mean(reads["corrected"]) > 0.05
    with pytest.raises(ParameterError, match="mpc.lean_correction = 1.5 is outside"):
        MPCController(env, lean_correction=1.5)
    env.close()


def _driven_to(env, t_s: float):
    """(obs, info) of ``env`` driven by its driver for ``t_s`` [s] from reset(seed=0)."""
    obs, info = env.reset(seed=0)
    for _ in range(int(round(t_s / 0.05))):
        obs, _, _, _, info = env.step(np.asarray(info["driver_action"], dtype=np.float32))
    return obs, info


def test_the_limiters_profile_is_the_mpc_speed_profile_at_the_machine():
    """``SpeedLimiter(profile_decel=d)``: its admissible speed is the MPC's speed profile
    (:func:`controllers.mpc.speed_cap.speed_caps`) at the machine, recomputed here from the
    observation; 2 s before the lane change of ``gen_acc_s3_001`` (a tuning seed: R 6 m arcs
    of 27 deg at 22.5 km/h) the worst curvature ahead (1/6 m^-1) allows 4.5 m/s, the profile
    (the curvature the rate-limited steering reaches there) the driver's speed."""
    env = gym.make(ID, scenario="gen_acc_s3_001", action_mode="absolute")
    worst = SpeedLimiter(env, margin=0.2)
    prof = SpeedLimiter(env, margin=0.2, profile_decel=0.6, prediction_feedback=False)
    obs, _ = _driven_to(env, 6.0)
    ix, m = prof.ctx.obs_index, prof.ctx.machine
    v_max = 6.26
    v_prof = prof.admissible_speed_now(obs, v_max)
    p = env.unwrapped.vehicle_params(float(obs[ix["tank_fill"]]),
                                     float(obs[ix["cylinder_output_m"]]))
    alpha = float(obs[ix["roll_rad"]])
    want = speed_cap.speed_caps(
        env.unwrapped, p, np.zeros(1), max(float(obs[ix["speed_mps"]]), v_max),
        float(obs[ix["steer_rad"]]), (alpha, float(obs[ix["pitch_rad"]])),
        prof.target_on_bank(steady_turn_ltr(math, p, 0.0, 0.0, alpha)), 0.6, v_max,
        m.wheelbase_m, steer_max_rad=m.steer_max_rad, steer_rate_radps=m.steer_rate_radps,
        counter_steer=speed_cap.EXIT_CORRECTION)[0]
    assert v_prof == pytest.approx(min(want, v_max), abs=1e-12)
    kappa, _ = env.unwrapped.path_preview(np.arange(0.0, 30.0))
    assert np.abs(kappa).max() == pytest.approx(1 / 6, rel=0.05)   # the lane change in view
    v_worst = worst.admissible_speed(p, v_max, 1 / 6, alpha, worst.limit)
    assert v_worst < 5.0 < 6.0 < v_prof
    env.close()


def test_the_limiters_profile_brakes_before_a_bend_the_steering_reaches():
    """On the smoke U-turn (a long arc the steering follows at any speed), far before the
    arc the profile's bound is the braking envelope sqrt(v_arc^2 + 2 d s) to the arc's
    steady turn, so it rises with the distance and with the braking ``profile_decel``."""
    env = gym.make(ID, scenario="smoke_uturn", action_mode="absolute")
    obs, _ = _driven_to(env, 1.0)
    slow, fast = (SpeedLimiter(env, margin=0.2, profile_decel=d, prediction_feedback=False)
                  for d in (0.3, 2.0))
    v_slow, v_fast = slow.admissible_speed_now(obs, 6.9), fast.admissible_speed_now(obs, 6.9)
    kappa, _ = env.unwrapped.path_preview(np.arange(0.0, 80.0))
    assert np.abs(kappa).max() > 0.05 and np.abs(kappa[:3]).max() < 1e-9   # an arc ahead
    assert v_slow < v_fast <= 6.9
    env.close()


def test_the_limiters_profile_and_feedback_options_are_checked():
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ValueError, match=r"profile_decel = 3.5 is outside the allowed range \[0, 3\]"):
        SpeedLimiter(env, profile_decel=3.5)
    with pytest.raises(ValueError, match="prediction_feedback = 1 must be true or false"):
        SpeedLimiter(env, prediction_feedback=1)
    from controllers.registry import ControllerSpecError, parse_simple_spec
    assert parse_simple_spec("ppo(profile_decel=0.6,prediction_feedback=false)") == (
        "ppo", {"profile_decel": 0.6, "prediction_feedback": False})
    with pytest.raises(ControllerSpecError, match="prediction_feedback = 'no' is not a boolean"):
        parse_simple_spec("speed_limiter(prediction_feedback=no)")
    with pytest.raises(ControllerSpecError, match="profile_decel = -1 is outside"):
        parse_simple_spec("speed_limiter(profile_decel=-1)")
    env.close()


def test_the_prediction_feedback_caps_only_when_it_is_on():
    """The limiter's cap from the estimator's prediction, u sqrt((target - bank) / (pred -
    bank)): with a prediction of 0.99 above the target 0.6 it lowers the admissible speed
    below the speed now; ``prediction_feedback=False`` leaves the steady turn's (or the
    profile's) bound as it is."""
    env = gym.make(ID, scenario="smoke_uturn", action_mode="absolute")
    obs, _ = _driven_to(env, 3.0)
    ix = SpeedLimiter(env).ctx.obs_index
    alarmed = np.array(obs, copy=True)
    alarmed[ix["ltr_pred_max"]] = 0.99
    u_now = float(obs[ix["speed_mps"]])
    assert u_now > 1.0
    for decel in (0.0, 0.4):
        on = SpeedLimiter(env, margin=0.2, profile_decel=decel)
        off = SpeedLimiter(env, margin=0.2, profile_decel=decel, prediction_feedback=False)
        free = off.admissible_speed_now(alarmed, 6.9)
        assert free == off.admissible_speed_now(obs, 6.9) > u_now
        capped = on.admissible_speed_now(alarmed, 6.9)
        bank = on.last_bank_ltr
        assert capped == pytest.approx(u_now * math.sqrt((0.6 - bank) / (0.99 - bank)))
    env.close()


def test_the_limiters_profile_takes_the_drivers_line_on_request():
    """``SpeedLimiter(profile_decel=d, line_keeping=e, exit_model="line")``: the profile at
    the machine bounded by decisions 84's and 86's simulated line, the MPC's own function
    (:func:`controllers.mpc.speed_cap.line_bound`), recomputed here from the observation;
    ``gen_acc_s3_011`` (a tuning seed) driven by the driver alone 9 s into its bend off the
    fall line onto the side slope: there the rule's full-lock counter-steer (decision 70,
    the default "rule") admits 2.70 m/s, the line's exit 3.10, with the line keeping's
    0.8 m 2.82 (2026-12-25)."""
    from controllers.driver_line import LineKeeping
    from controllers.line_exit import LineExit
    env = gym.make(ID, scenario="gen_acc_s3_011", action_mode="absolute")
    shields = {(e, k): SpeedLimiter(env, margin=0.2, profile_decel=0.4, prediction_feedback=False,
                                    line_keeping=k, exit_model=e)
               for e, k in (("rule", 0.0), ("line", 0.0), ("line", 0.8))}
    obs, _ = _driven_to(env, 9.0)
    ix, m, u = shields["rule", 0.0].ctx.obs_index, shields["rule", 0.0].ctx.machine, env.unwrapped
    v_max = 6.26
    got = {key: lim.admissible_speed_now(obs, v_max) for key, lim in shields.items()}
    p = u.vehicle_params(float(obs[ix["tank_fill"]]), float(obs[ix["cylinder_output_m"]]))
    alpha = float(obs[ix["roll_rad"]])
    bank = (alpha, float(obs[ix["pitch_rad"]]))
    for (exit_model, keeping), lim in shields.items():
        target = lim.target_on_bank(steady_turn_ltr(math, p, 0.0, 0.0, alpha))
        bound = speed_cap.line_bound(u, p, LineKeeping(keeping) if keeping else None,
                                     LineExit(0.05, 10) if exit_model == "line" else None,
                                     bank, m.speed_max_mps, 0.05, target, 0.0, lim.last_rough)
        rule = exit_model == "rule"
        want = speed_cap.speed_caps(
            u, p, np.zeros(1), max(float(obs[ix["speed_mps"]]), v_max),
            float(obs[ix["steer_rad"]]), bank, target, 0.4, v_max, m.wheelbase_m,
            rough=lim.last_rough, steer_max_rad=m.steer_max_rad,
            steer_rate_radps=m.steer_rate_radps,
            counter_steer=speed_cap.EXIT_CORRECTION if rule else 0.0, passed_exit=False,
            line=bound)[0]
        assert got[exit_model, keeping] == min(want, v_max)
    assert got["rule", 0.0] + 0.2 < got["line", 0.0] < v_max
    assert got["line", 0.8] < got["line", 0.0]
    assert speed_cap.line_bound(u, p, None, None, bank, 7.0, 0.05, 0.6, 0.0, 0.0) is None
    env.close()


def test_the_limiters_line_options_are_checked():
    from controllers.registry import ControllerSpecError, parse_simple_spec
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ValueError, match="need profile_decel > 0"):
        SpeedLimiter(env, exit_model="line")                  # (the steady turn has no exit)
    with pytest.raises(ValueError, match="need profile_decel > 0"):
        SpeedLimiter(env, line_keeping=0.8)
    with pytest.raises(ValueError, match="exit_model = 'curve': allowed line, rule"):
        SpeedLimiter(env, profile_decel=0.4, exit_model="curve")
    with pytest.raises(ValueError, match=r"line_keeping = 5 is outside the allowed range \[0.2, 3"):
        SpeedLimiter(env, profile_decel=0.4, line_keeping=5)
    lim = SpeedLimiter(env, profile_decel=0.4, exit_model="line", line_keeping=0.8)
    assert lim.line_exit is not None and lim.line_keeping.error_m == 0.8
    assert SpeedLimiter(env, profile_decel=0.4).line_exit is None
    assert parse_simple_spec("ppo(exit_model=line,line_keeping=0.8)") == (
        "ppo", {"exit_model": "line", "line_keeping": 0.8})
    with pytest.raises(ControllerSpecError, match="exit_model = 'swerve': allowed"):
        parse_simple_spec("ppo(exit_model=swerve)")
    env.close()
