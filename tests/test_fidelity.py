"""Boom levelling and the closed tank (issue 12): the done-when checks, with tolerances.

Each physical reference is stated where it is used. Runs ~1 min on 2 cores.
"""

import math

import numpy as np
import pytest

from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.params import G_MPS2, MachineParams, ParameterError
from rollover_gym.sim import SensorConfig
from rollover_gym.lab.validation import damped_modes, roll_release_modes

QUIET = SensorConfig(noise=False)


def _parked_on_bumpy_slope(levelling: str, seed: int) -> SprayerSim:
    """The issue's case: 20 % cross-slope, 5 cm bumps, boom unfolded at 1.0 m, 2 s settle."""
    return SprayerSim(SimConfig(
        terrain=TerrainConfig(kind="field", cross_slope_pct=20, bump_amplitude_m=0.05,
                              surface="natural_soil", seed=seed),
        tank_fill=0.5, boom_folded=False, boom_height_m=1.0, settle_s=2.0,
        boom_levelling=levelling, tank_model="closed"))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_active_levelling_keeps_the_boom_parallel_to_a_bumpy_cross_slope(seed):
    # issue 12 done-when: no boom strike; uphill-downhill tip clearance difference <= 0.10 m
    # after 3 s (the ground under the two tips differs by the bumps, <= 2 x 5 cm, and the
    # sensors sit 1 m inboard of the tips: 0.10 m is the bumps' own scale)
    sim = _parked_on_bumpy_slope("active", seed)
    diffs = []
    for i in range(100):
        tr = sim.step(Command(0.0, 0.0, 1.0))
        if i >= 59:
            diffs.append(float(tr.boom_tip_clearance_m[0] - tr.boom_tip_clearance_m[1]))
    assert not tr.boom_strike, tr.events
    assert max(abs(d) for d in diffs) <= 0.10, diffs
    assert 0.6 < float(tr.boom_tip_clearance_m.mean()) < 1.3     # still at its 1.0 m height
    sim.close()


def test_the_tips_lie_on_the_nozzle_line_one_boom_width_apart():
    """``SprayerSim.boom_tip_points_m()`` (the truth's and the fidelity report's reading):
    on flat ground with the boom unfolded and levelled the two tips are the boom's width
    apart in plan (36 m; the URDF's nozzle line within 1 mm), and their heights over the
    terrain straight below are ``boom_tip_clearance_m()`` exactly, near the commanded
    1.0 m (the nozzle drop below the wings' frames included; within 0.1 m of settling)."""
    sim = SprayerSim(SimConfig(tank_fill=0.5, boom_folded=False, boom_height_m=1.0,
                               settle_s=1.0))
    p, clear = sim.boom_tip_points_m(), sim.boom_tip_clearance_m()
    assert p.shape == (2, 3)
    assert abs(float(np.hypot(*(p[0, :2] - p[1, :2]))) - sim.mp.boom_width_m) < 1e-3
    assert p[0, 1] > 0 > p[1, 1]                                  # left, then right
    assert np.array_equal(clear, p[:, 2] - sim.terrain.height_m(p[:, 0], p[:, 1]))
    assert np.all(np.abs(clear - 1.0) < 0.1)
    sim.close()


def test_locked_boom_keeps_todays_behaviour():
    # 'locked' is the slant held to the chassis (the behaviour before levelling): the
    # chassis leans ~3 deg on its bellows and the bumps under the wheels, and the 17 m
    # wings follow it: before levelling 1.75 m between the tips and 0.03 m left downhill
    # (a strike at t = 0)
    sim = _parked_on_bumpy_slope("locked", 1)
    for _ in range(60):
        tr = sim.step(Command(0.0, 0.0, 1.0))
    c = tr.boom_tip_clearance_m
    assert c[0] - c[1] > 1.2 and c.min() < 0.2, c
    assert abs(tr.boom_slant_rad) < 0.01
    sim.close()


def test_passive_trapeze_hangs_towards_gravity():
    # a pendulum suspension levels to gravity, not to the ground: on a plane 20 % cross-
    # slope (11.3 deg) the boom's slant turns it back towards the horizontal, i.e. against
    # the chassis' roll, while an active boom stays parallel to the slope
    out = {}
    for lev in ("passive", "active"):
        sim = SprayerSim(SimConfig(terrain=TerrainConfig(cross_slope_pct=20), tank_fill=0.5,
                                   boom_folded=False, boom_height_m=3.0, settle_s=1.0,
                                   boom_levelling=lev, sensors=QUIET, tank_model="closed",
                                   machine=MachineParams(boom_pendulum_length_m=0.6)))
        for _ in range(200):
            tr = sim.step(Command(0.0, 0.0, 3.0))
        out[lev] = tr
        sim.close()
    assert out["passive"].boom_slant_rad < -0.03          # swung towards the vertical
    assert abs(out["active"].boom_slant_rad) < 0.05
    c = out["active"].boom_tip_clearance_m
    assert abs(c[0] - c[1]) < 0.10


@pytest.mark.slow
def test_driving_a_bumpy_cross_slope_with_active_levelling_has_no_boom_strike():
    # issue 12 done-when: 15 % cross-slope at 12 km/h over 10 cm bumps, boom at 1.0 m
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(
        kind="field", cross_slope_pct=15, bump_amplitude_m=0.10, surface="natural_soil",
        seed=4), x_m=-80.0, tank_fill=0.5, boom_folded=False, boom_height_m=1.0,
        settle_s=2.0, boom_levelling="active", tank_model="closed"))
    clear = []
    for _ in range(40 * 20):
        tr = sim.step(Command(12 / 3.6, 0.0, 1.0))
        clear.append(float(tr.boom_tip_clearance_m.min()))
    assert not tr.boom_strike and min(clear) > 0.2, (tr.events, min(clear))
    sim.close()


def test_boom_height_sensor_channels():
    # parked on flat asphalt with the boom at 1.0 m the nozzle line is 1.0 m up (less the
    # tyres' static sink, ~2 cm); the noisy reading is quantised to the 2 cm resolution
    sim = SprayerSim(SimConfig(tank_fill=0.5, boom_folded=False, boom_height_m=1.0,
                               settle_s=1.0, boom_levelling="active"))
    sim.step(Command(0.0, 0.0, 1.0))
    exact, noisy = sim.exact_measurement(), sim.read_sensors()
    for side in ("left", "right"):
        assert abs(exact[f"boom_tip_{side}_m"] - 1.0) < 0.06      # 5 cm tyre+bellows sink
        v = noisy[f"boom_tip_{side}_m"]
        assert abs(v - exact[f"boom_tip_{side}_m"]) < 0.06
        assert abs(v / 0.02 - round(v / 0.02)) < 1e-6
    assert np.all(np.abs(sim.truth().boom_tip_clearance_m - 1.0) < 0.06)
    sim.close()


def test_boom_levelling_and_tank_model_are_validated():
    with pytest.raises(ParameterError, match="boom_levelling"):
        SimConfig(boom_levelling="auto")
    with pytest.raises(ParameterError, match="tank_model"):
        SimConfig(tank_model="baffled")


def test_tank_volume_at_fill_one_is_the_rated_capacity():
    m = MachineParams()
    # integrate the cross-section w(z) = w0 (1 + a z/H) over the height, times the length
    z = np.linspace(0.0, m.tank_height_m, 20001)
    width = m.tank_bottom_width_m * (1.0 + m.tank_flare * z / m.tank_height_m)
    volume = m.tank_length_m * float(np.sum(0.5 * (width[1:] + width[:-1]) * np.diff(z)))
    assert volume == pytest.approx(5.2, rel=1e-6)              # 5200 L (seed §2.4.1)
    assert m.liquid_volume_m3(1.0) == pytest.approx(volume, rel=1e-9)
    assert m.liquid_mass_kg(0.5) == pytest.approx(2300.0, abs=30)   # seed: 14.1 t half
    assert m.tank_width_at_m(1.0) < 2.2                       # inside the chassis envelope


def test_closed_tank_slosh_modes_vanish_at_the_roof_and_follow_abramson_in_between():
    m = MachineParams()
    full, half = m.slosh_modes(1.0), m.slosh_modes(0.5)
    assert full.travel_x_m == full.travel_y_m == 0.0          # no ullage: no free surface
    # half: the lateral first mode of the equivalent rectangle (Abramson SP-106)
    w, h = m.tank_width_at_m(0.5), 0.5 * m.tank_height_m * (1 + 0.25 * m.tank_flare) / (1 + 0.5 * m.tank_flare)
    t = math.tanh(math.pi * h / w)
    assert half.omega_y_radps == pytest.approx(math.sqrt(math.pi * G_MPS2 / w * t), rel=1e-9)
    assert half.frac_y == pytest.approx(8 * t / (math.pi ** 3 * h / w), rel=1e-9)
    # the free travel lets the surface tilt until it meets the roof: 2u/w
    assert half.travel_y_m * half.omega_y_radps ** 2 / G_MPS2 == pytest.approx(
        2 * 0.5 * m.tank_height_m / w, rel=1e-9)
    # baffles split the free surface: a higher frequency, less sloshing mass
    baffled = m.replace(tank_baffles_longitudinal=1).slosh_modes(0.5)
    assert baffled.omega_y_radps > half.omega_y_radps and baffled.frac_y < half.frac_y
    with pytest.raises(ParameterError, match="tank_baffles_longitudinal"):
        m.replace(tank_baffles_longitudinal=1.5)


def _slope_ltr(fill: float, slosh: bool) -> float:
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(cross_slope_pct=30), tank_fill=fill,
                               boom_folded=True, slosh=slosh, settle_s=3.0, sensors=QUIET,
                               tank_model="closed"))
    # parked on a 30 % slope the machine rocks slowly on its tyres' brush deflections
    # (a ~4 s settling): average the last 5 s of 20 s
    ltr = [sim.step(Command(0.0, 0.0, sim.boom_height_m)).ltr_la for _ in range(400)]
    sim.close()
    return float(np.mean(ltr[-100:]))


def test_full_closed_tank_has_no_free_surface_effect_and_half_tank_has_one():
    # issue 12 done-when: full tank on a 30 % cross-slope, slosh on vs off within 0.01
    assert abs(_slope_ltr(1.0, True) - _slope_ltr(1.0, False)) <= 0.01
    # half tank: the quasi-static free-surface effect of the equivalent model, the slosh
    # mass offset by q = g sin(theta)/omega^2 (less than its roof-limited travel here):
    # dLTR = (2/T) m1 q / m_total (the lean it adds is second order); within 30 %
    m = MachineParams()
    modes = m.slosh_modes(0.5)
    theta = math.atan(0.30)
    q = min(G_MPS2 * math.sin(theta) / modes.omega_y_radps ** 2, modes.travel_y_m)
    m1 = modes.frac_y * m.liquid_mass_kg(0.5)
    predicted = 2.0 / m.track_m * m1 * q / m.total_mass_kg(0.5)
    effect = _slope_ltr(0.5, False) - _slope_ltr(0.5, True)
    assert effect == pytest.approx(predicted, rel=0.3), (effect, predicted)


def test_roll_release_at_full_fill_shows_one_dominant_mode():
    # the closed full tank moves with the chassis: one roll mode (the 0.83 Hz of the
    # rigid machine on its suspension), no slosh mode beside it
    modes = [m_ for m_ in roll_release_modes(SimConfig(tank_fill=1.0, boom_folded=True,
                                                       sensors=QUIET, tank_model="closed"))
             if m_.amplitude > 1e-4]
    assert 0.6 < modes[0].freq_hz < 1.1
    # a slosh mode would be a lightly damped oscillation (zeta ~0.1) near 0.5 Hz; what
    # else the fit finds is an overdamped decay of the release (zeta > 0.5)
    oscillating = [m_ for m_ in modes[1:] if m_.damping_ratio < 0.5]
    assert all(m_.amplitude < 0.1 * modes[0].amplitude for m_ in oscillating), modes


def test_damped_modes_recovers_a_known_signal():
    # Prony on two synthetic damped sines: frequencies within 1 %, damping within 5 %
    # (frequencies are the damped ones, f sqrt(1 - zeta^2), as the poles give them)
    dt, t = 0.05, np.arange(0, 8, 0.05)
    x = (0.01 * np.exp(-0.05 * 2 * np.pi * 0.8 * t) * np.cos(2 * np.pi * 0.8 * t)
         + 0.004 * np.exp(-0.1 * 2 * np.pi * 2.0 * t) * np.cos(2 * np.pi * 2.0 * t) + 0.002)
    modes = damped_modes(x, dt, order=4)
    assert modes[0].freq_hz == pytest.approx(0.8, rel=0.01)
    assert modes[0].damping_ratio == pytest.approx(0.05, rel=0.05)
    assert modes[1].freq_hz == pytest.approx(2.0, rel=0.01)


def test_a_geometry_override_reaches_the_multibody():
    # MachineParams(boom_pendulum_length_m=0.6) must move the slant pivot in the loaded
    # multibody (a generated URDF), not only in the Python-side models; the default table
    # loads the packaged file
    from rollover_gym.paths import urdf_path
    from rollover_gym.sim.urdf import boom_slant_pivot_z_m, machine_urdf_path
    assert machine_urdf_path(MachineParams()) == urdf_path()
    mp = MachineParams(boom_pendulum_length_m=0.6)
    path = machine_urdf_path(mp)
    assert path != urdf_path() and path.is_file()
    sim = SprayerSim(SimConfig(tank_fill=0.5, boom_folded=False, settle_s=0.0, sensors=QUIET,
                               machine=mp))
    info = sim.client.getJointInfo(sim.robot, sim.joint["boom_roll"])
    assert info[14][2] == pytest.approx(boom_slant_pivot_z_m(mp), abs=1e-9)   # parentFramePos z
    assert boom_slant_pivot_z_m(mp) == pytest.approx(0.5, abs=1e-9)
    sim.close()


def _boom_contact_distances(sim) -> list[float]:
    """PyBullet's reported contact distances [m] of the boom links with the ground now."""
    p = sim._client
    return [c[8] for k in sim.boom_links for c in p.getContactPoints(sim.robot, sim.ground, k)]


def test_a_wing_inside_the_contact_threshold_but_apart_is_not_a_strike():
    """PyBullet reports a pair's contact points from within its contact threshold, still
    apart (contact distance > 0). Parked on a 25 % cross slope with the boom passive at its
    0.5 m minimum, the downhill wing hangs 21-90 mm above the ground: points are reported,
    none touching, so no strike (before 2026-12-25 any reported point was one:
    gen_acc_s7_019's MPC "strike", a wing 2-80 mm above the ground). A point at or below
    0 m is touching."""
    from rollover_gym.sim.truth import touching
    assert not touching([]) and not touching([(0,) * 8 + (0.02,)])
    assert touching([(0,) * 8 + (0.02,), (0,) * 8 + (-0.001,)])
    assert touching([(0,) * 8 + (0.0,)])
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(
        kind="field", cross_slope_pct=25, bump_amplitude_m=0.05, surface="natural_soil",
        seed=1), tank_fill=0.5, boom_folded=False, boom_height_m=1.0, settle_s=2.0,
        boom_levelling="passive", tank_model="closed"))
    seen, gaps = [], []
    for _ in range(80):
        tr = sim.step(Command(0.0, 0.0, 0.5))
        seen += _boom_contact_distances(sim)
        gaps.append(tr.boom_gap_m)
    assert seen and min(seen) > 0.0, seen[:5]
    assert not tr.boom_strike, tr.events
    # the truth's whole-boom gap is the least of those points (inf at a step with none)
    assert min(gaps) == min(seen) and 0.0 < min(gaps) < 0.1
    sim.close()


def test_a_boom_on_the_ground_is_a_strike():
    """The driver alone on `acc_cross_slope_bumps_20pct` tips up and puts the boom on the
    ground: the strike is declared at a step with a contact point at or below 0 m, and the
    lower tip's clearance has reached 0.05 m or less by then."""
    import gymnasium as gym

    import rollover_gym
    env = gym.make(rollover_gym.ENV_ID, scenario="acc_cross_slope_bumps_20pct")
    obs, info = env.reset(seed=0)
    sim, lowest_tip = env.unwrapped.sim, np.inf
    assert info["boom_gap_m"] == np.inf          # at reset the boom is well clear
    while not info["boom_strike"]:
        # before the strike no part of the boom touches
        assert info["boom_gap_m"] > 0.0, info["t_s"]
        obs, _, term, trunc, info = env.step(np.asarray(info["driver_action"]))
        lowest_tip = min(lowest_tip, info["boom_clearance_m"])
        assert not trunc, "no strike in the episode"
    assert min(_boom_contact_distances(sim)) <= 0.0
    assert info["boom_gap_m"] == min(_boom_contact_distances(sim)) <= 0.0
    assert lowest_tip <= 0.05
    env.close()
