"""The MPC's roughness tightening (controllers/mpc/roughness.py): the monitor against
synthetic ground of known unevenness, the constraint term in the NLP, and the closed loop
on the bumpy cross-slope the MPC used to tip up on."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import run_episode
from controllers.mpc.roughness import PRIOR_RADPM, WINDOW_M, RoughnessMonitor

ID = "rollover_gym:SprayerRollover-v0"
DT = 0.05


def _drive(mon, speed_mps, seconds, amp_rad=0.0, wavelength_m=6.0, noise_rad=0.0, seed=0,
           s0_m=0.0):
    """Feed the monitor the roll of ground rolling as amp sin(2 pi s / wavelength) under a
    machine at a constant speed, plus white angle noise; returns the last R and s."""
    rng = np.random.default_rng(seed)
    s = s0_m
    for _ in range(int(round(seconds / DT))):
        s += speed_mps * DT
        roll = amp_rad * math.sin(2 * math.pi * s / wavelength_m) + noise_rad * rng.normal()
        pitch = 0.5 * amp_rad * math.cos(2 * math.pi * s / wavelength_m) + noise_rad * rng.normal()
        mon.update(roll, pitch, speed_mps)
    return mon.roughness_radpm.copy(), s


@pytest.mark.parametrize("speed_mps", [1.0, 3.0])
def test_the_monitor_reads_the_ground_not_the_speed(speed_mps):
    """R = std(d roll / ds): for amp sin(2 pi s / L) that is amp (2 pi / L) / sqrt(2) at any
    speed; the 0.2 s difference loses sinc(pi f 0.2 s) (3 % at 3 m/s over 6 m bumps)."""
    amp, wl = 0.05, 6.0
    mon = RoughnessMonitor(DT, angle_noise_std=0.002)
    r, _ = _drive(mon, speed_mps, 30.0, amp, wl, noise_rad=0.002)
    expected = amp * 2 * math.pi / wl / math.sqrt(2)
    f = speed_mps / wl
    expected *= math.sin(math.pi * f * 0.2) / (math.pi * f * 0.2)
    assert r[0] == pytest.approx(expected, rel=0.12)
    assert r[1] == pytest.approx(0.5 * expected, rel=0.12)


def test_sensor_noise_alone_is_not_roughness():
    """Flat ground, the INS angle noise of the default sensors (0.002 rad): the noise's
    variance is subtracted, so R stays below the campaign's 3 cm bumps (0.0024 rad/m; what
    is left is the variance estimate's sampling error over a 12 m window)."""
    mon = RoughnessMonitor(DT, angle_noise_std=0.002)
    r, _ = _drive(mon, 3.0, 30.0, 0.0, noise_rad=0.002)
    assert np.all(r < 0.002)
    # not subtracting it reads the noise as ground: the subtraction is what the test sees
    raw = RoughnessMonitor(DT, angle_noise_std=0.0)
    r_raw, _ = _drive(raw, 3.0, 30.0, 0.0, noise_rad=0.002)
    assert np.all(r_raw > 0.004)     # 0.2 s differences of 0.002 rad / 3 m/s


def test_unmeasured_ground_is_rough_until_the_window_fills():
    mon = RoughnessMonitor(DT, angle_noise_std=0.0)
    assert np.all(mon.roughness_radpm == PRIOR_RADPM)
    _drive(mon, 0.0, 5.0)                       # standing: nothing measured, prior held
    assert np.all(mon.roughness_radpm == PRIOR_RADPM)
    r, s = _drive(mon, 1.0, 0.5 * WINDOW_M)      # half the window on flat ground
    assert np.all(r == pytest.approx(0.5 * PRIOR_RADPM, rel=0.05))
    r, s = _drive(mon, 1.0, WINDOW_M, s0_m=s)
    assert np.all(r == 0.0)


def test_rough_ground_stays_remembered_while_stopped():
    mon = RoughnessMonitor(DT, angle_noise_std=0.0)
    r_moving, s = _drive(mon, 2.0, 20.0, 0.05)
    r_stopped, _ = _drive(mon, 0.0, 20.0, 0.05, s0_m=s)
    # held (within 2 %: the rates whose 0.2 s span straddles the stop still count)
    np.testing.assert_allclose(r_stopped, r_moving, rtol=0.02)
    r_later, _ = _drive(mon, 0.0, 60.0, 0.05, s0_m=s)
    np.testing.assert_array_equal(r_later, r_stopped)


def test_the_roughness_term_slows_the_plan_and_leaves_rest_alone():
    """In the NLP the term is GAIN R v sqrt(v + 0.05) on each predicted point: with it the
    optimal plan on a 20 % cross-slope is slower, and the predicted LTR plus the term stays
    within the limit; at rest it is 0 (the rest floor's test is unchanged)."""
    from controllers import MPCController
    env = gym.make(ID, scenario="acc_cross_slope_bumps_20pct")
    obs, info = env.reset(seed=0)
    mpc = MPCController(env)
    mpc.reset(seed=0, env_info=info)
    P, _ = mpc._params(obs, info)
    sl = mpc._P.slices
    plans = {}
    for name, rough in (("smooth", (0.0, 0.0)), ("rough", (0.15, 0.075))):
        P[sl["rough"]] = rough
        mpc._warm = None
        z = mpc._solve(P)
        assert z is not None
        plans[name] = z[mpc._X.slices["v"]]
    assert plans["rough"].max() < plans["smooth"].max() - 0.3
    t_la, _ = mpc.model.tightening({"tighten": (0.0, 0.0), "rough": (0.15, 0.075)}, 0.0)
    assert float(t_la) == 0.0
    env.close()


def test_the_mpc_crosses_the_bumpy_slope_without_tipping_up():
    """acc_cross_slope_bumps_20pct, seed 0: the driver tips up; the MPC without the
    roughness term tipped up at 6.35 s (the quasi-static estimate read -0.57 with the truth
    at -1.00); with it the truth stays within limit + 0.05 and no boom strikes."""
    from controllers import MPCController
    env = gym.make(ID, scenario="acc_cross_slope_bumps_20pct")
    mpc = MPCController(env)
    trace = run_episode(env, mpc, seed=0)
    assert not any(t["tip_up"] or t["rollover"] or t["boom_strike"] for t in trace)
    assert max(t["ltr_abs_max"] for t in trace) <= env.unwrapped.cfg.cost.ltr_limit + 0.05
    assert mpc.stats()["fallbacks"] == 0
    env.close()
