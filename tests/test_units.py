"""Unit tests of pieces below the simulator and the env: the tyre law (T1-T5 of
:mod:`rollover_gym.sim.tyres`), the chassis forces and actuators of
:mod:`rollover_gym.sim.chassis` / :mod:`rollover_gym.sim.boom` on a stand-in machine state
(no PyBullet), and the action contract :class:`rollover_gym.envs.ActionMap`.

The references are closed forms: the steady-state brush slip, the friction ellipse, the
spring-damper laws the docstrings state, the rate limits of the actuators.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollover_gym.envs.actions import ActionMap
from rollover_gym.params import G_MPS2, MachineParams
from rollover_gym.sim import Command
from rollover_gym.sim.boom import BoomMixin
from rollover_gym.sim.chassis import (DRIVE_KI, DRIVE_KP, FOLD_OMEGA, HOLD_OMEGA,
                                      STEER_2ZW, STEER_W2, ChassisMixin, ground_heading,
                                      hill_hold_integral, holding_gains)
from rollover_gym.sim.tyres import TyreCoefficients, horizontal_forces, radial_force

TC = TyreCoefficients(long_coeff=10.0, corner_coeff=6.0, mu=0.8, sigma_x_m=0.3,
                      sigma_y_m=0.6, low_damping_s_per_m=1.0, low_speed_mps=1.0)


# ---- the tyre law --------------------------------------------------------------------------
def test_radial_force_is_a_spring_damper_that_never_pulls():
    assert radial_force(8e5, 5e3, 0.01, 0.0) == pytest.approx(8e3)            # k c
    assert radial_force(8e5, 5e3, 0.01, 0.2) == pytest.approx(8e3 + 1e3)      # + c dc/dt
    assert radial_force(8e5, 5e3, 0.001, -1.0) == 0.0       # rebounding faster than k/c: 0
    assert radial_force(8e5, 5e3, -0.01, 5.0) == 0.0        # off the ground


def test_lateral_force_reaches_the_steady_brush_slip():
    """(T2)-(T3): at constant slip velocities the deflection settles at e/sigma =
    v_y/|v_x|, so F_y = -C_a F_z v_y / v_x (above the standstill-damping speed)."""
    fz, vx, vy, dt = 2e4, 5.0, 0.05, 1 / 240
    ex = ey = 0.0
    for _ in range(2000):
        fx, fy, ex, ey = horizontal_forces(TC, fz, vx, vy, 100.0, ex, ey, dt)
    assert fy == pytest.approx(-TC.corner_coeff * fz * vy / vx, rel=1e-6)
    assert ey / TC.sigma_y_m == pytest.approx(vy / vx, rel=1e-6)
    assert fx == 100.0                                  # (T4) the drive's demand, unsaturated


def test_relaxation_length_sets_the_lag():
    """First-order relaxation: after travelling one relaxation length the deflection has
    reached 1 - 1/e of its steady value (within the implicit discretisation's 1 %)."""
    fz, vx, vy, dt = 2e4, 5.0, 0.05, 1 / 2400
    ex = ey = 0.0
    steps = int(round(TC.sigma_y_m / vx / dt))
    for _ in range(steps):
        _, _, ex, ey = horizontal_forces(TC, fz, vx, vy, 0.0, ex, ey, dt)
    steady = TC.sigma_y_m * vy / vx
    assert ey / steady == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_friction_ellipse_caps_the_force_and_the_deflections():
    """(T5): |(F_x, F_y)| <= mu F_z; the deflection is scaled with the force."""
    fz, dt = 2e4, 1 / 240
    fx, fy, ex, ey = horizontal_forces(TC, fz, 3.0, 2.0, 5e4, 0.0, 0.0, dt)
    assert math.hypot(fx, fy) == pytest.approx(TC.mu * fz, rel=1e-12)
    unclipped_ey = 2.0 * dt / (1 + 3.0 * dt / TC.sigma_y_m)
    assert abs(ey) < unclipped_ey


def test_parked_rims_hold_by_the_longitudinal_deflection():
    """(T4) parked (no drive demand): F_x = -C_x F_z e_x / sigma_x (+ standstill damping)."""
    fz, dt = 2e4, 1 / 240
    fx, _, ex, _ = horizontal_forces(TC, fz, 0.01, 0.0, None, 0.0, 0.0, dt)
    low = (1 - 0.01 / TC.low_speed_mps) * TC.low_damping_s_per_m
    assert fx == pytest.approx(-fz * (TC.long_coeff * ex / TC.sigma_x_m + low * 0.01))
    assert ex > 0 and fx < 0                             # the spring opposes the creep


def test_an_unloaded_tyre_has_no_force_and_forgets_its_deflection():
    assert horizontal_forces(TC, 0.0, 5.0, 1.0, 1e3, 0.1, 0.1, 1 / 240) == (0.0, 0.0, 0.0, 0.0)


# ---- the chassis forces (a stand-in machine state, no PyBullet) ------------------------------
class _Chassis(ChassisMixin, BoomMixin):
    """The attributes the chassis and boom laws read, set by hand; PyBullet calls recorded."""

    def __init__(self, q, qd, slant_mode="locked", slosh=True):
        m = self.mp = MachineParams()
        self.config = type("Cfg", (), {"slosh": slosh})()
        self._slosh_free = slosh
        self.dt = 1 / 240
        self.robot = 0
        self.spring_joints = list(range(14))
        self._q, self._qd = list(q), list(qd)
        self.bellows_preload_n = np.array([3e4, 3e4, 4e4, 4e4])
        self.m_slosh, self.m_liquid_links = 800.0, 5200.0
        self.slosh_omega_x, self.slosh_omega_y = 3.0, 4.0
        self.slosh_travel_m = (0.2, 0.1)
        self._liquid_target = 2.0
        self._fold_inertia = [1e4, 2e3, 1e4, 2e3]
        self._fold_targets = [0.0] * 4
        self._hold_gains = holding_gains(HOLD_OMEGA, 240)
        self._fold_gains = holding_gains(FOLD_OMEGA, 240)
        self._steer_inertia = 20.0
        self._steer_targets = (0.1, 0.08)
        self._slant_mode = slant_mode
        self._boom_roll_inertia = 3e4
        self._slant_anchor = self._slant_anchor_rate = 0.0
        self.torques = None
        self.total_mass_kg = 17000.0
        assert m.track_m > 0

    def _pb_joint_states(self, robot, joints):
        return [(self._q[j], self._qd[j]) for j in joints]

    def _pb_joint_control(self, robot, joints, mode, forces):
        self.torques = list(forces)


def _torques(q, qd, **kw):
    c = _Chassis(q, qd, **kw)
    c._spring_forces()
    return c, c.torques


def test_bellows_force_is_preload_plus_spring_damper_plus_roll_stabiliser():
    q = [0.01, 0.0, 0.02, 0.02] + [0.0] * 10
    qd = [0.1, 0.0, 0.0, 0.0] + [0.0] * 10
    c, tau = _torques(q, qd)
    m = c.mp
    k, d = m.bellows_stiffness_npm, m.bellows_damping_nspm
    arb = m.anti_roll_stiffness_nm_per_rad / m.track_m ** 2
    expected_fl = c.bellows_preload_n[0] + k * 0.01 + d * 0.1 + arb * 0.01
    expected_fr = c.bellows_preload_n[1] - arb * 0.01
    assert -tau[0] == pytest.approx(expected_fl)
    assert -tau[1] == pytest.approx(expected_fr)
    # the rear axle is compressed evenly: no roll-stabiliser force
    assert -tau[2] == pytest.approx(c.bellows_preload_n[2] + k * 0.02)


def test_bump_stop_acts_beyond_the_stroke():
    m = MachineParams()
    over = 0.01
    q = [m.bellows_stroke_m + over, m.bellows_stroke_m + over, 0.0, 0.0] + [0.0] * 10
    c, tau = _torques(q, [0.0] * 14)
    base = c.bellows_preload_n[0] + m.bellows_stiffness_npm * q[0]
    assert -tau[0] == pytest.approx(base + m.bump_stop_stiffness_npm * over)


def test_slosh_is_the_first_mode_spring_mass_and_stops_at_the_roof():
    c, tau = _torques([0.0] * 5 + [0.05, 0.0] + [0.0] * 7, [0.0] * 5 + [0.0, 0.2] + [0.0] * 7)
    ms, zeta = c.m_slosh, c.mp.slosh_damping_ratio
    assert tau[5] == pytest.approx(-ms * 3.0 ** 2 * 0.05)                      # k = m w^2
    assert tau[6] == pytest.approx(-2 * zeta * ms * 4.0 * 0.2)                 # c = 2 zeta m w
    # past the lateral free travel (0.1 m) the stiff roof stop adds its force
    _, tau2 = _torques([0.0] * 6 + [0.15] + [0.0] * 7, [0.0] * 14)
    free = -ms * 4.0 ** 2 * 0.15
    assert tau2[6] == pytest.approx(free - ms * HOLD_OMEGA ** 2 * 0.05)


def test_liquid_level_holds_the_weight_and_folds_and_steering_are_pd():
    q = [0.0] * 7 + [2.0, 0.01, 0.0, 0.0, 0.0, 0.1, 0.0]
    qd = [0.0] * 7 + [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]
    c, tau = _torques(q, qd)
    assert tau[7] == pytest.approx(c.m_liquid_links * G_MPS2)     # at the target: its weight
    assert tau[8] == pytest.approx(-1e4 * FOLD_OMEGA ** 2 * 0.01)  # fold PD, position error
    assert tau[12] == pytest.approx(0.0, abs=1e-9)                 # steering on its target
    assert tau[13] == pytest.approx(-20.0 * (STEER_W2 * (0.0 - 0.08) + STEER_2ZW * 0.5))


def test_holding_gains_are_nominal_from_240_hz_and_keep_omega_dt_below():
    """At and above the rate they were tuned at, the holding PDs use their nominal
    frequency (the 240 Hz physics is unchanged); below it omega dt stays that of 240 Hz,
    the explicit PD's stability bound (issue 15.2)."""
    for hz in (240, 480, 1000):
        assert holding_gains(HOLD_OMEGA, hz) == pytest.approx((HOLD_OMEGA ** 2, 1.4 * HOLD_OMEGA))
    for hz in (120, 160, 200):
        w2, two_zw = holding_gains(FOLD_OMEGA, hz)
        assert math.sqrt(w2) / hz == pytest.approx(FOLD_OMEGA / 240)
        assert two_zw == pytest.approx(1.4 * math.sqrt(w2))


def test_locked_and_passive_slant_torques():
    m = MachineParams()
    locked = _Chassis([0.0] * 14, [0.0] * 14, slant_mode="locked")
    assert locked._slant_torque(0.01, 0.1) == pytest.approx(
        -m.boom_roll_stiffness_nm_per_rad * 0.01 - m.boom_roll_damping_nms_per_rad * 0.1)
    passive = _Chassis([0.0] * 14, [0.0] * 14, slant_mode="passive")
    assert passive._slant_torque(0.01, 0.1) == pytest.approx(
        -m.boom_trapeze_damping_nms_per_rad * 0.1)           # no spring: the pendulum's own
    over = 0.02
    assert passive._slant_torque(m.boom_slant_range_rad + over, 0.0) == pytest.approx(
        -m.boom_roll_stiffness_nm_per_rad * over)            # the end stop


def test_ground_heading_is_the_rear_to_front_contact_midline():
    """chassis.ground_heading: the unit vector from the rear axle's contact midpoint to the
    front's (fl, fr, rl, rr); the hill hold takes gravity along it."""
    grade = math.atan(0.32)
    c, s = math.cos(grade), math.sin(grade)
    # a machine 3.9 m long, 2.25 m track, facing +x up a 32 % fall line
    pts = [(3.9 * c, 1.125, 3.9 * s), (3.9 * c, -1.125, 3.9 * s), (0.0, 1.125, 0.0),
           (0.0, -1.125, 0.0)]
    h = ground_heading(pts)
    assert h == pytest.approx([c, 0.0, s])
    assert np.array([0.0, 0.0, -G_MPS2]) @ h == pytest.approx(-G_MPS2 * s)
    assert ground_heading([(0.0, 0.0, 0.0)] * 4) is None      # before the first contact


def test_drive_force_pi_loop_parking_and_saturation():
    c = _Chassis([0.0] * 14, [0.0] * 14)
    m = c.mp
    c.drive_ref_mps, c._wheel_speed_mps, c._drive_int = 0.0, 0.1, 0.3
    c._drive_hold_int = 0.7
    assert c._drive_force_per_wheel() is None and c._drive_int == 0.7     # parked: hill hold
    # released at zero speed error, the preset integral pushes m g sin(grade) up the grade
    # (gravity along a nose-up heading of 32 % is -g sin(grade))
    c._drive_hold_int = c._drive_int = hill_hold_integral(-G_MPS2 * math.sin(math.atan(0.32)))
    c.drive_ref_mps, c._wheel_speed_mps = 0.05, 0.05
    assert 4 * c._drive_force_per_wheel() == pytest.approx(
        c.total_mass_kg * G_MPS2 * math.sin(math.atan(0.32)))
    c.drive_ref_mps, c._wheel_speed_mps, c._drive_int = 3.0, 2.9, 0.0
    f = c._drive_force_per_wheel()
    assert f == pytest.approx(c.total_mass_kg * DRIVE_KP * 0.1 / 4)
    assert c._drive_int == pytest.approx(0.1 * c.dt)                      # integrating
    c.drive_ref_mps, c._wheel_speed_mps = 6.0, 0.5
    c._drive_int = 0.0
    assert c._drive_force_per_wheel() == pytest.approx(m.drive_force_max_n / 4)
    assert c._drive_int == 0.0                            # saturated: no wind-up
    assert DRIVE_KI > 0


def test_actuators_respect_their_rate_limits():
    c = _Chassis([0.0] * 14, [0.0] * 14)
    m = c.mp
    c.steer_rad, c.boom_height_m, c.drive_ref_mps = 0.0, 1.0, 0.0
    c._last_steer = c._last_boom = None
    c.joint = {"boom_lift": 0, "boom_level": 1}
    c._pb_joint_control = lambda *a, **k: None
    c._actuators(Command(speed_mps=5.0, steer_rad=0.5, boom_height_m=3.0))
    assert c.steer_rad == pytest.approx(m.steer_rate_radps * c.dt)
    assert c.boom_height_m == pytest.approx(1.0 + m.boom_lift_rate_mps * c.dt)
    assert c.drive_ref_mps == pytest.approx(m.drive_accel_max_mps2 * c.dt)   # accel limit
    assert c._steer_targets == m.ackermann_angles_rad(c.steer_rad)


# ---- the action contract --------------------------------------------------------------------
AM = ActionMap.for_machine(MachineParams(), speed_max_kmh=25.0)


def test_action_map_endpoints_match_the_env_table():
    m = MachineParams()
    assert AM.speed_mps(-1.0) == 0.0 and AM.speed_mps(1.0) == pytest.approx(25 / 3.6)
    assert AM.steer_rad(1.0) == m.steer_max_rad and AM.steer_rad(-1.0) == -m.steer_max_rad
    assert AM.boom_height_m(-1.0) == m.boom_height_min_m
    assert AM.boom_height_m(1.0) == pytest.approx(m.boom_height_max_m)
    cmd = AM.to_command(np.array([0.0, 0.0, 0.0]))
    assert cmd.speed_mps == pytest.approx(12.5 / 3.6) and cmd.steer_rad == 0.0


@pytest.mark.parametrize("seed", range(5))
def test_action_map_round_trip(seed):
    a = np.random.default_rng(seed).uniform(-1, 1, 3)
    back = AM.from_units(AM.speed_mps(a[0]), AM.steer_rad(a[1]), AM.boom_height_m(a[2]))
    assert np.allclose(back, a, atol=1e-12)


def test_residual_and_absolute_are_inverse():
    driver = np.array([0.2, -0.1, 0.4])
    a = np.array([0.3, 0.05, -0.2])
    applied = ActionMap.to_absolute(a, driver, "residual")
    assert np.allclose(applied, driver + a)
    assert np.allclose(ActionMap.from_absolute(applied, driver, "residual"), a)
    assert np.all(ActionMap.to_absolute(np.array([1.0, 1.0, 1.0]), driver, "residual") <= 1.0)
    assert ActionMap.to_absolute(a, driver, "absolute") is a
    assert np.allclose(ActionMap.convert(a, driver, "residual", "absolute"), driver + a)
    assert np.allclose(ActionMap.convert(driver + a, driver, "absolute", "residual"), a)
    with pytest.raises(ValueError, match="action_mode"):
        ActionMap.to_absolute(a, driver, "relative")
