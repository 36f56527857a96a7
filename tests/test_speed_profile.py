"""The speed the path ahead allows and the braking envelope to it (issue 16.4, "slow down
early rather than swerve"): ``controllers/speed_profile.py`` (shared by the speed limiter)
and the MPC's speed profile, ``MPCController(speed_profile=decel)`` (``.mpc.speed_cap``)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, SpeedLimiter
from controllers.mpc import speed_cap
from controllers.mpc.speed_cap import (FLOOR_DECEL_SHARE, SPEED_PROFILE, capped_speed_bounds,
                                       profile_points)
from controllers.speed_profile import (admissible_speed, admissible_speeds, braking_envelope,
                                       steady_turn_ltr)
from estimator.models import steady_turn_ltr_la as turn_ltr
from rollover_gym.bench.runner import Job, run_job
from rollover_gym.params import ParameterError

ID = rollover_gym.ENV_ID


@pytest.fixture(scope="module")
def params():
    env = gym.make(ID, scenario="smoke_uturn")
    env.reset(seed=0)
    u = env.unwrapped
    p = u.vehicle_params(1.0, u.control_context().machine.cylinder_output_m(1.5))   # full, 1.5 m
    env.close()
    return p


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


def test_the_vectorised_admissible_speeds_are_the_speed_limiters_bisection(params):
    kappas = np.array([0.0, 0.02, -0.05, 0.1, 0.2, -0.3])
    for bank in (0.0, 0.1, -0.15):
        vec = admissible_speeds(params, 7.0, kappas, bank, 0.6)
        one = [admissible_speed(params, 7.0, k, bank, 0.6) for k in kappas]
        assert vec == pytest.approx(one, abs=1e-4)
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
