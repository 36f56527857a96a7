"""The MPC's roughness tightening (controllers/mpc/roughness.py): the monitor against
synthetic ground of known unevenness, the constraint term in the NLP, and the closed loop
on the bumpy cross-slope the MPC used to tip up on."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import run_episode
from controllers.mpc.roughness import (DEADBAND_RADPM, PRIOR_FADE_M, PRIOR_RADPM, WINDOW_M,
                                       RoughnessMonitor)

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
    """R = std(d roll / ds) less the dead band: for amp sin(2 pi s / L) that is
    amp (2 pi / L) / sqrt(2) - 0.01 rad/m at any speed; the 0.2 s difference loses
    sinc(pi f 0.2 s) (3 % at 3 m/s over 6 m bumps)."""
    amp, wl = 0.05, 6.0
    mon = RoughnessMonitor(DT, angle_noise_std=0.002)
    r, _ = _drive(mon, speed_mps, 30.0, amp, wl, noise_rad=0.002)
    expected = amp * 2 * math.pi / wl / math.sqrt(2)
    f = speed_mps / wl
    expected *= math.sin(math.pi * f * 0.2) / (math.pi * f * 0.2)
    assert r[0] == pytest.approx(expected - DEADBAND_RADPM, rel=0.15)
    assert r[1] == pytest.approx(0.5 * expected - DEADBAND_RADPM, rel=0.15)


def test_sensor_noise_alone_is_not_roughness():
    """Flat ground at 1 m/s, the INS angle noise of the default sensors (0.002 rad): its
    0.2 s differences read as 0.014 rad/m, above the dead band; their variance is
    subtracted, so R is 0 (what is left, the variance estimate's sampling error over a
    12 m window, ~0.005 rad/m, is within the dead band)."""
    mon = RoughnessMonitor(DT, angle_noise_std=0.002)
    r, _ = _drive(mon, 1.0, 40.0, 0.0, noise_rad=0.002)
    assert np.all(r == 0.0)
    # not subtracting it reads the noise as ground: the subtraction is what the test sees
    raw = RoughnessMonitor(DT, angle_noise_std=0.0)
    r_raw, _ = _drive(raw, 1.0, 40.0, 0.0, noise_rad=0.002)
    assert np.all(r_raw > 0.002)


def test_a_u_turn_across_a_slope_is_not_uneven_ground(monkeypatch):
    """A straight, a U-turn (0.5 rad/s at 5 m/s) and a straight across a 30 % plane: the
    bank swings from +0.29 to -0.29 rad as the heading turns (``bank_after_yaw``), a roll
    rate of up to 0.15 rad/s that starts and stops with the turn. With the yaw rate the
    monitor removes the turn's share and reads 0 all the way; without it the same angles
    read as rough ground."""
    def worst(with_yaw):
        mon, psi, out = RoughnessMonitor(DT), 0.0, np.zeros(2)
        a_r0, a_p0 = math.atan(0.3), 0.0
        for k in range(int(round((8.0 + math.pi / 0.5) / DT))):
            r = 0.5 if 4.0 <= k * DT < 4.0 + math.pi / 0.5 else 0.0
            psi += r * DT
            roll = math.atan(math.tan(a_r0) * math.cos(psi) + math.tan(a_p0) * math.sin(psi))
            pitch = math.atan(math.tan(a_p0) * math.cos(psi) - math.tan(a_r0) * math.sin(psi))
            mon.update(roll, pitch, 5.0, r if with_yaw else 0.0)
            if k * DT > 3.0:              # the prior has faded (4 m at 5 m/s)
                out = np.maximum(out, mon.roughness_radpm)
        return out
    assert np.all(worst(True) == 0.0)
    # below the dead band: what is left with the yaw rate is the small-angle residual of
    # d(bank)/dpsi (< 0.001 rad/m); without it the turn reads 0.008 (roll), 0.014 (pitch)
    from controllers.mpc import roughness
    monkeypatch.setattr(roughness, "DEADBAND_RADPM", 0.0)
    assert np.all(worst(True) < 0.001)
    assert np.all(worst(False) > 0.007)


def test_unmeasured_ground_is_rough_until_the_first_metres_are_measured():
    """The prior fades over PRIOR_FADE_M of travel (decision 85: 4 m, the recent span;
    it was the whole 12 m window), not over time: standing holds it."""
    assert PRIOR_FADE_M == pytest.approx(4.0) and PRIOR_FADE_M < WINDOW_M
    mon = RoughnessMonitor(DT, angle_noise_std=0.0)
    assert np.all(mon.roughness_radpm == PRIOR_RADPM)
    _drive(mon, 0.0, 5.0)                       # standing: nothing measured, prior held
    assert np.all(mon.roughness_radpm == PRIOR_RADPM)
    r, s = _drive(mon, 1.0, 0.5 * PRIOR_FADE_M)  # half the fade on flat ground
    assert np.all(r == pytest.approx(0.5 * PRIOR_RADPM, rel=0.05))     # fading out
    r, s = _drive(mon, 1.0, PRIOR_FADE_M, s0_m=s)
    assert np.all(r == 0.0)
    # starting on bumps (roll 0.07 rad over 6 m: R 0.052 - 0.01 dead band, the 15 cm bumps'
    # range) the measurement takes over as the prior fades: the first metres (a part of a
    # wavelength) read low, R dips to 0.56 x the prior at 1.5 m, and is above it by 2.5 m
    mon, s, seen = RoughnessMonitor(DT, angle_noise_std=0.0), 0.0, []
    for _ in range(48):                         # 12 m at 1 m/s, looked at every 0.25 m
        r, s = _drive(mon, 1.0, 0.25, amp_rad=0.07, s0_m=s)
        seen.append(r[0])
    assert min(seen) >= 0.5 * PRIOR_RADPM
    assert min(seen[10:]) >= PRIOR_RADPM        # from 2.75 m on


def test_the_prior_fades_with_the_travel_at_a_crawl_too():
    """Decision 89: below MIN_SPEED_MPS no rate is measured; the prior still fades over
    PRIOR_FADE_M of travel, so a machine the prior holds at a crawl (0.32 m/s on a 30 %
    side slope) is not held there for good. Held instead (the design before), it stayed
    at the full prior after 3 x that travel."""
    fading = RoughnessMonitor(DT, angle_noise_std=0.0)
    r, s = _drive(fading, 0.3, 0.5 * PRIOR_FADE_M / 0.3)
    assert np.all(r == pytest.approx(0.5 * PRIOR_RADPM, rel=0.02))
    r, s = _drive(fading, 0.3, PRIOR_FADE_M / 0.3, s0_m=s)
    assert np.all(r == 0.0)
    held = RoughnessMonitor(DT, angle_noise_std=0.0)
    held.prior_fades_unmeasured = False
    r, _ = _drive(held, 0.3, 3.0 * PRIOR_FADE_M / 0.3)
    assert np.all(r == PRIOR_RADPM)
    # what was measured at speed is held at a crawl as before (only the prior fades)
    for crawl_s in (10.0, 60.0):
        now, before = RoughnessMonitor(DT), RoughnessMonitor(DT)
        before.prior_fades_unmeasured = False
        for mon in (now, before):
            r_moving, s = _drive(mon, 2.0, 20.0, 0.05)
            assert r_moving[0] > 0.02
            _drive(mon, 0.3, crawl_s, 0.05, s0_m=s)
        np.testing.assert_array_equal(now.roughness_radpm, before.roughness_radpm)


def test_rough_ground_stays_remembered_while_stopped():
    mon = RoughnessMonitor(DT, angle_noise_std=0.0)
    r_moving, s = _drive(mon, 2.0, 20.0, 0.05)
    r_stopped, _ = _drive(mon, 0.0, 20.0, 0.05, s0_m=s)
    # held (within 0.002 rad/m: the rates whose 0.2 s span straddles the stop still count)
    np.testing.assert_allclose(r_stopped, r_moving, atol=0.002)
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
    t = mpc.model.tightening({"tighten": (0.0,) * 4, "rough": (0.15, 0.075)}, 0.0)
    assert [float(x) for x in t] == [0.0] * 4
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
