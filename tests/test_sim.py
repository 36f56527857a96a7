"""Physics validations of the simulator against closed forms and its own statics.

Every tolerance is justified where it is asserted.
"""

import copy
import math
import re

import numpy as np
import pytest

from rollover_gym import Command, SimConfig, SimulationDivergedError, SprayerSim, TerrainConfig
from rollover_gym.sim.massprops import mass_and_cog
from rollover_gym.params import G_MPS2, MachineParams
from rollover_gym.sim import SensorConfig
from rollover_gym.lab.validation import lift_angle_deg, steady_turn, tilt_test

SIX = [(fill, folded) for fill in (0.0, 0.5, 1.0) for folded in (True, False)]
QUIET = SensorConfig(noise=False)


def hold(sim):
    return Command(0.0, 0.0, sim.boom_height_m)


@pytest.mark.parametrize("fill,folded", SIX)
@pytest.mark.parametrize("boom_h", [0.5, 3.15])
def test_mass_and_cog_match_table(fill, folded, boom_h):
    sim = SprayerSim(SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=boom_h,
                               settle_s=0.0))
    m, cog = sim.link_mass_and_cog()
    m_ref, cog_ref = mass_and_cog(sim.mp, fill, boom_h, folded)
    expected = {0.0: 11800.0, 0.5: 14100.0, 1.0: 17000.0}[fill]
    assert m == pytest.approx(expected, abs=1.0)          # issue: +-1 kg
    assert m_ref == pytest.approx(expected, abs=1.0)
    # +-1 cm (issue). Before any step the joints sit at the design pose, so only
    # PyBullet's float32-free link kinematics separate the two: ~1e-6 m.
    np.testing.assert_allclose(cog, cog_ref, atol=0.01)
    sim.close()


def test_rest_on_flat_asphalt():
    sim = SprayerSim(SimConfig(tank_fill=1.0, boom_height_m=1.0, settle_s=3.0))
    m, cog = mass_and_cog(sim.mp, 1.0, 1.0, False)
    la, lo, total = [], [], []
    for _ in range(40):                                   # 2 s of 240 Hz steps
        tr = sim.step(hold(sim))
        la.extend(sim.substep_ltr_la)
        lo.extend(sim.substep_ltr_lo)
        total.append(tr.wheel_loads_n.sum())
    # sum of wheel loads = m g within 0.5 % (issue); at rest only the residual suspension
    # motion (< 1e-3 of m g after 3 s settling) separates them
    assert np.mean(total) == pytest.approx(m * G_MPS2, rel=0.005)
    assert abs(np.mean(la)) < 0.01                        # symmetric machine
    # LTR_Lo = (F_Fr - F_Re)/(sum) = 2 x_G / L - 1 (moment balance about the rear axle)
    assert np.mean(lo) == pytest.approx(2 * cog[0] / sim.mp.wheelbase_m - 1, abs=0.01)
    assert np.std(la) < 0.005                             # the ray-cast tyres are smooth
    sim.close()


@pytest.mark.parametrize("fill,folded", SIX)
def test_tilt_table_small_angle(fill, folded):
    """ISO 16231-2 style: 5 deg lateral tilt; LTR_La vs rigid (2H/T) tan(theta)."""
    cfg = SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=1.0, sensors=QUIET)
    pt = tilt_test(cfg, [5.0], settle_s=15.0)[0]
    # rigid body: the rest (<= ~10 % here) is suspension and tyre roll compliance,
    # which moves the CoG downhill; issue tolerance 15 %
    assert pt.ltr_la == pytest.approx(pt.ltr_rigid, rel=0.15)
    assert abs(pt.ltr_la) >= abs(pt.ltr_rigid) * 0.98     # compliance only adds transfer
    # exact statics on the deformed machine (CoG from the link states, contact points
    # from the rays): 0.003 absolute covers the residual slosh after 15 s (zeta = 0.1)
    assert pt.ltr_la == pytest.approx(pt.ltr_statics, abs=0.003)


@pytest.mark.parametrize("fill,folded", SIX)
def test_tilt_table_lift_angle(fill, folded):
    """Wheel-lift angle within 3 deg of atan(T/2H), corrected for compliance."""
    m = MachineParams()
    angles = {}
    for h in (1.0, 3.15):
        cfg = SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=h, sensors=QUIET)
        _, cog = mass_and_cog(m, fill, h, folded)
        rigid = math.degrees(math.atan(m.track_m / (2 * cog[2])))
        # compliance correction: the 5 deg tilt gives the effective height
        # H_eff = H * LTR_sim / LTR_rigid; lift at tan(theta) = T / (2 H_eff)
        pt = tilt_test(cfg, [5.0], settle_s=15.0)[0]
        h_eff = cog[2] * pt.ltr_la / pt.ltr_rigid
        corrected = math.degrees(math.atan(m.track_m / (2 * h_eff)))
        lift = lift_angle_deg(cfg)
        assert lift == pytest.approx(corrected, abs=3.0)
        assert lift <= rigid + 0.5                        # compliance never stabilises
        angles[h] = lift
    assert angles[3.15] < angles[1.0]                     # boom high lifts earlier


def test_steady_turn_asphalt_matches_closed_forms():
    cfg = SimConfig(tank_fill=1.0, boom_folded=True, boom_height_m=1.0, sensors=QUIET)
    res = steady_turn(cfg, speed_mps=13 / 3.6, steer_rad=math.radians(12.0))
    # kinematics: a_y = v^2 / R within 5 % (issue); the rest is the circle fit of a
    # slowly drifting path and the rear-axle vs CoG offset
    assert res.lat_acc_mps2 == pytest.approx(res.v2_over_r_mps2, rel=0.05)
    # quasi-static load transfer with roll compliance: LTR = (2 H_eff / T) a_y / g, the
    # compliance H_eff from the 5 deg tilt test of the same configuration (a steady
    # lateral acceleration is a tilt of atan(a_y/g) for the body); issue tolerance 15 %
    pt = tilt_test(cfg, [5.0], settle_s=15.0)[0]
    h_eff_ratio = pt.ltr_la / math.tan(pt.angle_rad)      # = -2 H_eff / T
    expected = h_eff_ratio * res.lat_acc_mps2 / G_MPS2
    assert res.ltr_la == pytest.approx(expected, rel=0.15)
    # left turn (steer > 0): the centrifugal force points right, so F_Ri > F_Le and
    # LTR_La < 0 in the seed's convention
    assert res.ltr_la < -0.05


def test_turn_sign_convention():
    cfg = SimConfig(tank_fill=0.5, boom_folded=True, sensors=QUIET, settle_s=0.5)
    sim = SprayerSim(cfg)
    for _ in range(120):
        tr = sim.step(Command(3.0, math.radians(15), sim.boom_height_m))
    assert tr.yaw_rate_radps > 0          # steer left (+) -> yaw left (ISO 8855)
    assert tr.ltr_la < -0.05              # load moves to the right (outer) wheels
    sim.close()


def test_wet_grass_slides_instead_of_tipping():
    turn = dict(speed_mps=25 / 3.6, steer_rad=math.radians(30.0), duration_s=10.0,
                measure_s=3.0)
    base = dict(tank_fill=1.0, boom_folded=False, boom_height_m=3.15, sensors=QUIET)
    asphalt = steady_turn(SimConfig(**base), **turn)
    wet = steady_turn(SimConfig(terrain=TerrainConfig(surface="wet_grass"), **base), **turn)
    assert asphalt.tip_up                                   # mu 0.8 > SSF: tips
    assert not wet.tip_up                                   # mu 0.3 < SSF ~0.54: slides
    assert abs(wet.lat_acc_mps2) <= 0.3 * G_MPS2 * 1.1      # saturated at mu g (+10 % slope
    # of the friction ellipse and heave)
    # kinematic radius L / tan(delta) ~ 6.2 m; a sliding machine runs much wider
    assert wet.radius_m > 1.5 * MachineParams().wheelbase_m / math.tan(math.radians(30.0))


def test_field_drive_has_no_ltr_spikes():
    # a working field: 5 % cross-slope, 5 cm bumps of 8 m wavelength, boom at 1.5 m
    terr = TerrainConfig(kind="field", surface="natural_soil", cross_slope_pct=5.0,
                         bump_amplitude_m=0.05, bump_wavelength_m=8.0, seed=3)
    sim = SprayerSim(SimConfig(terrain=terr, tank_fill=0.5, boom_height_m=1.5, x_m=-40.0))
    la = []
    for _ in range(200):                                  # 10 s at 12 km/h
        tr = sim.step(Command(12 / 3.6, 0.05, 1.5))
        la.extend(sim.substep_ltr_la)
        assert not tr.wheel_lift_m.any()  # (a wheel hopping off and landing is a real
        # impact, not a spike of the measurement: keep this field gentle enough)
    la = np.array(la)
    assert np.max(np.abs(np.diff(la))) < 0.05              # issue: no spikes at 240 Hz
    assert np.ptp(la) > 0.05                               # and the bumps do show
    sim.close()


def test_full_lock_at_road_speed_tips_then_rolls_over():
    # road speed means road transport: boom folded (an unfolded 36 m boom strikes the
    # ground first and props the machine up, see test_unfolded_boom_strikes_first)
    cfg = SimConfig(tank_fill=1.0, boom_folded=True, boom_height_m=3.15, sensors=QUIET,
                    settle_s=0.5)
    sim = SprayerSim(cfg)
    v = 25 / 3.6
    for _ in range(int(8 * cfg.ctrl_hz)):                 # get to speed
        sim.step(Command(v, 0.0, 3.15))
    for _ in range(int(8 * cfg.ctrl_hz)):
        tr = sim.step(Command(v, sim.mp.steer_max_rad, 3.15))
    for _ in range(int(3 * cfg.ctrl_hz)):                 # let it come to rest
        tr = sim.step(Command(0.0, sim.mp.steer_max_rad, 3.15))
    names = [e[0] for e in tr.events]
    assert names.count("tip_up") == 1 and names.count("rollover") == 1
    t_tip = dict(tr.events)["tip_up"]
    assert t_tip < dict(tr.events)["rollover"]
    assert tr.body_contact or tr.tilt_to_terrain_rad > math.radians(60)   # on its side
    sim.close()


def test_same_seed_same_commands_bit_identical():
    terr = TerrainConfig(kind="field", surface="dry_grass", cross_slope_pct=5.0,
                         bump_amplitude_m=0.05, seed=1)

    def run():
        sim = SprayerSim(SimConfig(terrain=terr, settle_s=0.2), seed=42)
        rows = []
        for i in range(167):                              # 2 004 physics steps
            tr = sim.step(Command(2.0 + 0.01 * i, 0.2 * math.sin(0.05 * i), 1.0 + 0.005 * i))
            rows.append(np.r_[tr.position_m, tr.wheel_loads_n, list(sim.read_sensors().values())])
        sim.close()
        return np.array(rows)

    a, b = run(), run()
    assert np.array_equal(a, b)


def test_sensors_noise_off_is_exact_and_noise_on_is_noisy():
    sim = SprayerSim(SimConfig(sensors=QUIET, settle_s=0.5))
    sim.step(Command(2.0, 0.1, 1.0))
    assert sim.read_sensors() == sim.exact_measurement()
    tr = sim.truth()
    meas = sim.read_sensors()
    assert meas["yaw_rate_radps"] == tr.yaw_rate_radps
    assert meas["cylinder_output_m"] == pytest.approx(sim.mp.cylinder_output_m(tr.boom_height_m))
    assert meas["steer_rad"] == pytest.approx(tr.steer_rad, abs=1e-12)
    sim.close()
    noisy = SprayerSim(SimConfig(settle_s=0.5), seed=0)
    vals = []
    for _ in range(200):
        noisy.step(Command(0.0, 0.0, 1.0))
        vals.append(noisy.read_sensors()["yaw_rate_radps"] - noisy.exact_measurement()["yaw_rate_radps"])
    assert np.std(vals) == pytest.approx(noisy.config.sensors.imu_gyro.noise_std, rel=0.2)
    noisy.close()


def test_sensor_groups_resampled_in_one_draw_equal_each_channel_applied_in_turn():
    """read_sensors draws the noise of every due group at once; the readings equal
    SensorChannel.apply of each group in turn on a copy of the generator (bias, noise off
    on one channel, reading steps, channels at 10, 20, 40 and 100 Hz)."""
    from rollover_gym.sim import SensorChannel
    from rollover_gym.sim.sensors import SensorMixin
    sensors = SensorConfig(imu_accel=SensorChannel(0.05, 0.2, 100.0, 0.01),
                           imu_gyro=SensorChannel(0.0, -0.01, 20.0),
                           rtk_position=SensorChannel(0.02, 0.5, 10.0, 0.05),
                           bellows=SensorChannel(0.001, 0.0, 40.0))
    sim = SprayerSim(SimConfig(sensors=sensors, settle_s=0.2), seed=3)
    ref_rng, hold = copy.deepcopy(sim.rng), {}
    for i in range(12):
        sim.step(Command(2.0, 0.1 * (i % 3), 1.0))
        exact = sim.exact_measurement()
        for group, keys in SensorMixin._GROUPS.items():        # the definition, in turn
            ch = getattr(sensors, group)
            if group not in hold or sim.t_s - hold[group][0] >= 1.0 / ch.rate_hz - 1e-9:
                hold[group] = (sim.t_s, ch.apply(np.array([exact[k] for k in keys]), ref_rng))
        got = sim.read_sensors()
        for group, keys in SensorMixin._GROUPS.items():
            assert [got[k] for k in keys] == hold[group][1].tolist(), (i, group)
    assert got["acc_x_mps2"] == pytest.approx(round(got["acc_x_mps2"] / 0.01) * 0.01)
    sim.close()


def test_rtk_sample_and_hold_rate():
    sim = SprayerSim(SimConfig(settle_s=0.0), seed=0)      # RTK at 10 Hz, control 20 Hz
    reads = []
    for _ in range(4):
        sim.step(Command(3.0, 0.0, 1.0))
        reads.append(sim.read_sensors()["rtk_x_m"])
    assert reads[0] == reads[1] and reads[2] == reads[3] and reads[1] != reads[2]
    sim.close()


def test_static_accelerometer_reads_gravity():
    sim = SprayerSim(SimConfig(sensors=QUIET, settle_s=3.0))
    sim.step(hold(sim))
    m = sim.read_sensors()
    assert m["acc_z_mps2"] == pytest.approx(G_MPS2, abs=0.05)
    assert abs(m["acc_x_mps2"]) < 0.05 and abs(m["acc_y_mps2"]) < 0.05
    sim.close()


def test_slosh_switch_and_consumption():
    a = SprayerSim(SimConfig(slosh=True, settle_s=0.0))
    b = SprayerSim(SimConfig(slosh=False, settle_s=0.0))
    assert a.m_slosh > 1000 and b.m_slosh < 1e-2
    a.close(), b.close()
    sim = SprayerSim(SimConfig(spray_rate_l_per_ha=200.0, tank_fill=0.5, settle_s=0.0))
    for _ in range(200):
        tr = sim.step(Command(12 / 3.6, 0.0, 1.0))
    # 200 L/ha x 36 m x ~3.3 m/s ~ 2.4 L/s over ~10 s (incl. acceleration)
    used = sim.mp.liquid_mass_kg(0.5) - sim.mp.liquid_mass_kg(tr.tank_fill)
    assert 15 < used < 26
    assert tr.total_mass_kg == pytest.approx(14100 - used, abs=1.0)
    sim.close()


def test_standstill_on_slope_holds():
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(slope_pct=20.0), sensors=QUIET,
                               settle_s=2.0))
    x0 = sim.truth().position_m.copy()
    z = []
    for _ in range(100):
        tr = sim.step(hold(sim))
        z.append(tr.position_m[2])
    # relaxation springs hold: no creep down the slope (horizontal displacement); the
    # pitch on the bellows may still settle by ~2 cm in the first second (a full closed
    # tank on a 20 % slope), then oscillates by a few mm about its level (no drift)
    assert np.linalg.norm(tr.position_m[:2] - x0[:2]) < 0.01
    assert np.ptp(z[40:]) < 0.01
    sim.close()


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("heading_rad", [0.0, math.pi], ids=["uphill", "downhill"])
def test_a_crawl_released_from_parking_on_a_fall_line_does_not_roll_back(compiled, heading_rad):
    """Hill hold (chassis.hill_hold_integral): a 0.2 m/s command released from parking on a
    32 % fall line with a full tank, facing up and down it. Without the preset the PI
    rolled back to -0.65 m/s and 1.0 m before its integral caught up; a preset from the
    chassis x axis (pitched 2.4 deg beyond the ground by the bellows) pushed 12 % too hard
    and the machine facing downhill crept 14 mm backwards, up the hill, at -0.05 m/s. With
    the ground's heading it moves off forward either way."""
    sim = SprayerSim(SimConfig(tank_fill=1.0, sensors=QUIET, settle_s=3.0, heading_rad=heading_rad,
                               terrain=TerrainConfig(slope_pct=32.0, surface="natural_soil")))
    sim.compiled_substep = compiled
    sim.reset()
    forward = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    p0 = sim.step(hold(sim)).position_m[:2]
    speeds, travel = [], []
    for _ in range(100):                                  # 5 s
        tr = sim.step(Command(0.2, 0.0, sim.boom_height_m))
        speeds.append(tr.speed_mps)
        travel.append(float(forward @ (tr.position_m[:2] - p0)))
    # the bellows and tyres settle by a few mm as the drive takes the load from the
    # parked rims; a roll-back would be centimetres to tenths of a metre
    assert min(speeds) > -0.01
    assert min(travel) > -0.005
    # the command is tracked: 5 s at 0.2 m/s less the drive's lag (tau, accel limit)
    assert 0.75 < travel[-1] < 1.0
    assert speeds[-1] == pytest.approx(0.2, abs=0.02)
    sim.close()


@pytest.mark.parametrize("folded", [False, True])
def test_the_episode_starts_at_rest_in_equilibrium_on_a_steep_slope(folded):
    """Placed with even deflections, the machine is released out of equilibrium on a
    slope; the damped settle must bring it to rest before t = 0. 35 % cross-slope, full
    tank, boom 2.8 m (the hardest start that still stands: LTR ~ -0.67). The old 1 s
    undamped settle started at LTR -1.0 with a tip-up latched and swung by +-0.4 for 5 s.
    Tolerance: 0.01 of LTR between t = 0 and 5 s of standstill (the slow creep of the
    tyres' relaxation states at rest is < 0.003, measured)."""
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(kind="field", surface="natural_soil",
                                                     cross_slope_pct=35.0),
                               tank_fill=1.0, boom_folded=folded, boom_height_m=2.8,
                               sensors=QUIET), seed=0)
    t0 = sim.truth()
    assert not t0.tip_up and -0.75 < t0.ltr_la < -0.55
    ltr = [sim.step(hold(sim)).ltr_la for _ in range(100)]
    assert max(abs(x - t0.ltr_la) for x in ltr) < 0.01
    assert not sim.truth().tip_up
    sim.close()


def _field_bend_ltr(sim_hz: int, tank_fill: float) -> np.ndarray:
    """Truth LTR (lateral, longitudinal) of a 10 s bend at 3 m/s on a bumpy 8 % / 5 %
    field, boom unfolded: the case whose settle diverged at 120-160 Hz."""
    terr = TerrainConfig(kind="field", surface="natural_soil", slope_pct=8.0,
                         cross_slope_pct=5.0, bump_amplitude_m=0.03, bump_wavelength_m=8.0,
                         size_m=120.0, seed=11)
    sim = SprayerSim(SimConfig(terrain=terr, tank_fill=tank_fill, boom_folded=False,
                               boom_height_m=1.5, sim_hz=sim_hz, x_m=-20.0,
                               sensors=QUIET), seed=0)
    out = []
    for i in range(200):
        t = sim.step(Command(3.0, 0.15 * min(1.0, i / 40), 1.5))
        out.append((t.ltr_la, t.ltr_lo))
    sim.close()
    return np.array(out)


@pytest.mark.parametrize("tank_fill", [0.0, 1.0])
def test_low_physics_rates_are_stable_and_close_to_240_hz(tank_fill):
    """Issue 15.2: 120 and 160 Hz diverged in the settle (the explicit holding PDs of the
    liquid level and the folds; an empty tank's free 1 g slosh placeholder). With the
    holding gains scaled below 240 Hz they run. Tolerance 0.05 of LTR against 240 Hz:
    the largest difference measured against 480 Hz on the 48 campaign drives was 0.039
    at 120 Hz (5 cm bumps, under-resolved wheel hop) and 0.021 at 160 Hz."""
    ref = _field_bend_ltr(240, tank_fill)
    for hz in (120, 160):
        ltr = _field_bend_ltr(hz, tank_fill)
        assert np.all(np.isfinite(ltr))
        assert np.max(np.abs(ltr - ref)) < 0.05, hz


def test_a_divergence_during_the_settle_is_a_simulation_diverged_error(monkeypatch):
    """The settle runs before t = 0; when it diverges (here: the nominal holding gains at
    120 Hz, which the rate scaling removed) the error names the settle's negative time,
    not an AttributeError on a missing clock."""
    from rollover_gym.sim import chassis
    monkeypatch.setattr(chassis, "holding_gains",
                        lambda omega, hz: (omega * omega, 2 * chassis.HOLD_ZETA * omega))
    with pytest.raises(SimulationDivergedError, match=r"diverged at t = -[0-9.]+ s"):
        SprayerSim(SimConfig(sim_hz=120, tank_fill=1.0, sensors=QUIET), seed=0)


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,needle", [
    (dict(tank_fill=1.2), r"tank_fill = 1.2 is outside the allowed range \[0, 1\]"),
    (dict(tank_fill=-0.1), "tank_fill"),
    (dict(boom_height_m=4.0), r"boom_height_m = 4 is outside the allowed range \[0.5, 3.15\]"),
    (dict(sim_hz=240, ctrl_hz=7), "sim_hz = 240 must be a multiple of ctrl_hz = 7"),
    (dict(settle_s=-1.0), "settle_s"),
    # issue 17.9: 60-140 Hz were in the documented range but blew up; 15.2 made 120 stable
    (dict(sim_hz=100, ctrl_hz=20), r"sim_hz = 100 is outside the allowed range \[120, 2000\]"),
])
def test_bad_config_raises_value_error(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        SimConfig(**kwargs)


def test_negative_mass_and_unknown_surface():
    with pytest.raises(ValueError, match=r"machine.wheel_mass_kg = -1 is outside the allowed range \[35"):
        MachineParams(wheel_mass_kg=-1.0)
    with pytest.raises(ValueError, match="surface = 'ice' is unknown; allowed"):
        TerrainConfig(surface="ice")


@pytest.mark.parametrize("kw", [dict(chassis_mass_kg=1e9), dict(tyre_stiffness_npm=1.0),
                                dict(tyre_stiffness_npm=1e12), dict(track_m=0.1),
                                dict(wheel_radius_m=10.0)])
def test_machine_parameters_are_bounded(kw):
    """issue 17.10: values that made the physics diverge are refused: every parameter
    within a factor 10 of the reference machine's (a sprayer of this class)."""
    (name, value), = kw.items()
    with pytest.raises(ValueError, match=re.escape(f"machine.{name} = {value:g} is outside "
                                                   "the allowed range [")):
        MachineParams(**kw)


def test_nan_command_raises_before_any_step():
    sim = SprayerSim(SimConfig(settle_s=0.0))
    t0, pos0 = sim.t_s, sim.truth().position_m.copy()
    with pytest.raises(ValueError, match="command.steer_rad"):
        sim.step(Command(1.0, float("nan"), 1.0))
    with pytest.raises(ValueError, match="command.speed_mps"):
        sim.step(Command(99.0, 0.0, 1.0))
    assert sim.t_s == t0 and np.array_equal(sim.truth().position_m, pos0)
    sim.close()


def test_non_finite_state_raises_dedicated_error():
    sim = SprayerSim(SimConfig(settle_s=0.0))
    sim.client.resetBaseVelocity(sim.robot, [float("nan")] * 3, [0, 0, 0])
    with pytest.raises(SimulationDivergedError):
        sim.step(Command(0.0, 0.0, 1.0))
    sim.close()


def test_an_impossible_state_raises_instead_of_returning_garbage():
    """issue 17.9: a chassis at 200 m/s or spinning at 100 rad/s is a diverged
    simulation, reported as such (the finite garbage used to come back silently)."""
    for lin, ang in (([200.0, 0, 0], [0, 0, 0]), ([0, 0, 0], [100.0, 0, 0])):
        sim = SprayerSim(SimConfig(settle_s=0.0))
        sim.client.resetBaseVelocity(sim.robot, lin, ang)
        with pytest.raises(SimulationDivergedError, match="diverged"):
            sim.step(Command(0.0, 0.0, 1.0))
        sim.close()


def test_terrain_fast_paths_agree_with_the_analytic_surface():
    from rollover_gym.sim.terrain import Terrain
    terr = Terrain(TerrainConfig(kind="field", cross_slope_pct=7.0, slope_pct=-3.0,
                                 bump_amplitude_m=0.06, bump_wavelength_m=8.0, size_m=60.0))
    sim = SprayerSim(SimConfig(terrain=terr.cfg, settle_s=0.0))
    t = sim.terrain
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-25, 25, 200), rng.uniform(-25, 25, 200)
    # bilinear on the 0.5 m grid vs the analytic function: error <= a (k h)^2 / 8 with
    # k = 2 pi / (0.7 lambda) -> ~4 mm for 6 cm bumps; 1 cm tolerance
    np.testing.assert_allclose(t.height_fast_m(x, y), t.height_m(x, y), atol=0.01)
    batch = np.array(t.normals(np.c_[x, y]))
    single = np.array([t.normal(a, b) for a, b in zip(x, y)])
    np.testing.assert_allclose(batch, single, atol=1e-12)
    # and the PyBullet heightfield is where the analytic surface says (ray at the origin)
    hit = sim.client.rayTest((3.0, 2.0, 10.0), (3.0, 2.0, -10.0))[0]
    assert hit[3][2] == pytest.approx(float(t.height_m(3.0, 2.0)), abs=0.01)
    sim.close()


def test_reset_reuses_the_terrain_and_stays_bit_identical():
    """A reset on the same terrain keeps the heightfield body (fast) and replays exactly
    the episode a fresh world gives."""
    terr = TerrainConfig(kind="field", cross_slope_pct=6.0, bump_amplitude_m=0.04, seed=2,
                         size_m=80.0)
    cfg = SimConfig(terrain=terr, settle_s=0.3)

    def episode(sim, seed):
        sim.reset(cfg, seed=seed)
        return np.array([np.r_[sim.step(Command(3.0, 0.2 * math.sin(0.05 * i), 1.2)).wheel_loads_n,
                               list(sim.read_sensors().values())] for i in range(120)])

    fresh = SprayerSim(cfg)
    a = episode(fresh, 9)
    fresh.close()
    reused = SprayerSim(cfg)
    episode(reused, 1)
    ground = reused.ground
    b = episode(reused, 9)
    assert reused.ground == ground                       # the terrain body was kept
    assert np.array_equal(a, b)
    reused.close()


def test_memory_does_not_grow_with_resets(monkeypatch):
    """issue 17.14: PyBullet's per-body-id storage grew ~12 kB per reset (removeBody +
    loadURDF) without bound; the world is rebuilt every MAX_BODY_REUSE resets. With the
    bound at 16: after a warm-up, 300 more resets add < 1 MB (unbounded: ~3.6 MB)."""
    import gc
    import rollover_gym.sim.simulator as S
    monkeypatch.setattr(S, "MAX_BODY_REUSE", 16)

    def rss_mb():
        return int(open("/proc/self/statm").read().split()[1]) * 4096 / 1e6
    cfg = SimConfig(settle_s=0.0, sensors=QUIET)
    sim = SprayerSim(cfg)
    for i in range(100):
        sim.reset(cfg, seed=i)
    gc.collect()
    r0 = rss_mb()
    for i in range(300):
        sim.reset(cfg, seed=i)
    gc.collect()
    assert rss_mb() - r0 < 1.0
    sim.close()


@pytest.mark.parametrize("kind", ["plane", "field"])
def test_an_impossible_cross_slope_starts_and_reports_the_tip_up(kind):
    """A 100 % (45 deg) cross-slope is beyond the machine's tilt-table angle (~30 deg):
    reset does not raise, the truth at t = 0 reports the tip-up (the documented behaviour of
    docs/reliability.md), and stepping stays finite."""
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(kind=kind, cross_slope_pct=100.0)), seed=0)
    t0 = sim.truth()
    assert t0.tip_up and ("tip_up", 0.0) in t0.events
    assert t0.ltr_la == pytest.approx(-1.0)          # the downhill (right) side carries all
    for _ in range(10):
        t = sim.step(Command(0.0, 0.0, 1.0))
    assert np.all(np.isfinite(t.wheel_loads_n)) and t.tip_up
    sim.close()


def test_pybullet_is_quiet_at_import_and_connect():
    """PyBullet's C banner (stderr at import) and its "argv[0]=" line (stdout at every
    connect) are silenced at the source (issue 18.1); our own prints still get through."""
    import subprocess
    import sys
    code = ("import gymnasium as gym, rollover_gym\n"
            "from rollover_gym import SimConfig, SprayerSim\n"
            "SprayerSim(SimConfig(settle_s=0.0)).close()\n"
            "e = gym.make(rollover_gym.ENV_ID); e.reset(seed=0); e.close()\n"
            "print('ours')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "ours\n"
    assert "pybullet build time" not in r.stderr and "argv[0]" not in r.stderr + r.stdout
