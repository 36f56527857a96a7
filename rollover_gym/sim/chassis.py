"""Chassis forces: air bellows with roll stabiliser, slosh, liquid level, wing folds,
steering PD, boom lift servo, hydrostatic drive and liquid consumption."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from ..params import G_MPS2
from .boom import boom_roll_inertia
from .config import Command
from .frames import rotmat
from .massprops import static_axle_loads_n
from .urdf import DUMMY_MASS_KG, box_inertia, wing_sections

DRIVE_KP, DRIVE_KI = 3.0, 2.0      # hydrostatic speed loop gains [1/s], [1/s^2] (assumption)
HOLD_OMEGA = 2 * math.pi * 15.0    # holding PDs (liquid level, slosh stops): 15 Hz
FOLD_OMEGA = 2 * math.pi * 3.0     # wing folds: 3 Hz on the wing's own inertia (the coupled
                                   # two-section chain has faster modes: 15 Hz went unstable)
HOLD_ZETA = 0.7                    # damping ratio of both
HOLD_TUNED_HZ = 240                # both explicit, stable as tuned at 240 Hz (holding_gains)
STEER_OMEGA = 2 * math.pi * 8.0    # steering PD: 8 Hz, zeta 0.7 on the wheel's kingpin inertia
STEER_W2 = STEER_OMEGA ** 2        # (omega dt = 0.21); the tyre forces act below the kingpin,
STEER_2ZW = 2 * 0.7 * STEER_OMEGA  # so they apply no moment about it
# the boom lift's position servo (PyBullet POSITION_CONTROL on the lift and level joints)
BOOM_SERVO = {"forces": [5e5, 5e5], "positionGains": [0.3, 0.3], "velocityGains": [1.0, 1.0]}


def hill_hold_integral(gravity_along_heading_mps2: float) -> float:
    """The speed loop's integral [m] that holds the machine on its grade at zero speed
    error: m k_i int = -m (g . h), the pull of gravity along the ground's heading h
    (:func:`ground_heading`; < 0 nose up). A hydrostatic drive holds a fall line when the
    brake is released (its pump sets the wheel speed); without the preset the PI rolled
    back 0.65 m/s and 1.0 m on 32 % before its integral caught up."""
    return -gravity_along_heading_mps2 / DRIVE_KI


def ground_heading(contact_pts) -> np.ndarray | None:
    """The unit vector from the rear axle's tyre contact midpoint to the front's (corner
    order fl, fr, rl, rr): the ground's heading under the machine, which the parked tyres
    hold against. Not the chassis x axis: on 32 % the bellows pitch the chassis 2.4°
    further downhill than the ground, and a hold by the chassis axis pushed 12 % too hard
    (57.0 kN against the parked tyres' 50.8 kN). None before the first contact."""
    p = np.asarray(contact_pts, dtype=float)
    d = 0.5 * (p[0] + p[1] - p[2] - p[3])
    n = float(np.linalg.norm(d))
    return d / n if n > 1e-6 else None


def holding_gains(omega_radps: float, sim_hz: int) -> tuple[float, float]:
    """(omega^2, 2 zeta omega) of a holding PD at physics rate ``sim_hz``: the nominal
    frequency at and above :data:`HOLD_TUNED_HZ`, below it scaled with the rate so that
    omega dt stays what it is at 240 Hz. The explicit PD is stable only up to an omega dt
    set by the joint's fastest coupled mode: with the nominal gains the liquid level
    diverged below ~140 Hz and the folds below ~200 Hz (issue 15.2). A softer hold only
    lets the liquid and the wings sit a little lower/further back: at 120 Hz 7.5 Hz on the
    liquid level (2 mm more sag per g), 1.5 Hz on the folds (< 4 mrad under braking)."""
    omega = omega_radps * min(1.0, sim_hz / HOLD_TUNED_HZ)
    return omega * omega, 2.0 * HOLD_ZETA * omega


class ChassisMixin:
    """Masses, joints, actuators and the joint forces of :class:`SprayerSim`."""

    def _configure_masses(self) -> None:
        """Liquid mass and CoG follow the fill; slosh as the first sloshing mode (§ slosh)."""
        cfg, m, p = self.config, self.mp, self._client
        m_liq = m.liquid_mass_kg(self.tank_fill)
        # one slosh mass on two prismatic joints: the lateral mode's mass (the one that
        # matters for LTR_La), each direction with its own frequency and roof-limited travel
        if cfg.tank_model == "closed":
            modes = m.slosh_modes(self.tank_fill)
            frac = modes.frac_y
            self.slosh_omega_x, self.slosh_omega_y = modes.omega_x_radps, modes.omega_y_radps
            self.slosh_travel_m = (modes.travel_x_m, modes.travel_y_m)
            width = m.tank_width_at_m(0.5 * self.tank_fill)
        else:
            frac, self.slosh_omega_y = m.open_slosh_model(self.tank_fill, m.tank_width_m)
            _, self.slosh_omega_x = m.open_slosh_model(self.tank_fill, m.tank_length_m)
            self.slosh_travel_m = (math.inf, math.inf)
            width = m.tank_width_m
        if not cfg.slosh:
            frac = 0.0
        # an empty tank has no slosh mode: its 1 g placeholder is held at the centre (left
        # free on the empty tank's 0.1 rad/s "mode" it drifted 55 m during the settle and,
        # with the settle's velocity damping, diverged at 160 Hz)
        self._slosh_free = frac * m_liq > DUMMY_MASS_KG
        m_slosh = max(frac * m_liq, DUMMY_MASS_KG)
        m_rigid = max(m_liq - frac * m_liq, DUMMY_MASS_KG)
        h = max(self.tank_fill * m.tank_height_m, 1e-3)
        p.changeDynamics(self.robot, self.link["liquid"], mass=m_rigid,
                         localInertiaDiagonal=box_inertia(m_rigid, m.tank_length_m, width, h))
        p.changeDynamics(self.robot, self.link["slosh_mass"], mass=m_slosh,
                         localInertiaDiagonal=(1e-6, 1e-6, 1e-6))
        self.m_slosh = m_slosh
        self.m_liquid_links = m_rigid + m_slosh + DUMMY_MASS_KG
        self._liquid_target = m.liquid_cog_z_m(self.tank_fill)
        self.total_mass_kg = m.total_mass_kg(self.tank_fill)
        self._kernel_dirty = True          # the compiled substep's constants (.compiled)

    def _configure_joints(self) -> None:
        cfg, m, p = self.config, self.mp, self._client
        th = m.boom_arm_angle_rad(self.boom_height_m)
        zl = m.liquid_cog_z_m(self.tank_fill)
        fold_i, fold_o = (math.pi / 2, math.pi) if cfg.boom_folded else (0.0, 0.0)
        init = {"boom_lift": th, "boom_level": -th, "liquid_level": zl,
                "wing_inner_l": -fold_i, "wing_outer_l": fold_o,
                "wing_inner_r": fold_i, "wing_outer_r": -fold_o}
        if self._slosh_free:
            # start the slosh mass at its static offset on the slope: q = g_axis / omega^2
            _, quat = p.getBasePositionAndOrientation(self.robot)
            g_body = rotmat(quat).T @ np.array([0.0, 0.0, -G_MPS2])
            for name, g_i, om, travel in (("slosh_x", g_body[0], self.slosh_omega_x,
                                           self.slosh_travel_m[0]),
                                          ("slosh_y", g_body[1], self.slosh_omega_y,
                                           self.slosh_travel_m[1])):
                init[name] = min(travel, max(-travel, float(g_i) / om ** 2))
        for name, q in init.items():
            p.resetJointState(self.robot, self.joint[name], q, 0.0)
        # wing folds held by PD joint torques (3 Hz, zeta 0.7) on the distal inertia
        (li, mi), (lo, mo) = wing_sections(m)
        hinge_y = mi * li * li / 3 + mo * ((li + 0.5 * lo) ** 2 + lo * lo / 12)
        outer_y = mo * lo * lo / 3
        self._fold_targets = [init["wing_inner_l"], init["wing_outer_l"], init["wing_inner_r"],
                              init["wing_outer_r"]]
        self._fold_inertia = [hinge_y, outer_y, hinge_y, outer_y]
        self._hold_gains = holding_gains(HOLD_OMEGA, cfg.sim_hz)
        self._fold_gains = holding_gains(FOLD_OMEGA, cfg.sim_hz)
        self._boom_roll_inertia = boom_roll_inertia(m, self.tank_fill, self.boom_height_m,
                                                    cfg.boom_folded)
        # bellows preload = static sprung corner load (air bellows levelled at the start)
        front, rear = static_axle_loads_n(m, self.tank_fill, self.boom_height_m,
                                          cfg.boom_folded)
        unsprung = m.wheel_mass_kg * G_MPS2
        self.bellows_preload_n = np.array([0.5 * front - unsprung, 0.5 * front - unsprung,
                                           0.5 * rear - unsprung, 0.5 * rear - unsprung])
        self._kernel_dirty = True
        self._actuate_positions(force_update=True)

    def _actuate_positions(self, force_update: bool = False) -> None:
        """Position servos: Ackermann steering and the parallelogram boom lift."""
        m = self.mp
        if force_update or self.steer_rad != self._last_steer:
            # steering: Ackermann targets for the PD joint torques of _spring_forces
            self._last_steer = self.steer_rad
            self._steer_targets = m.ackermann_angles_rad(self.steer_rad)
        if force_update or self.boom_height_m != self._last_boom:
            self._last_boom = self.boom_height_m
            th = m.boom_arm_angle_rad(self.boom_height_m)
            ids = [self.joint["boom_lift"], self.joint["boom_level"]]
            self._pb_joint_control(self.robot, ids, pb.POSITION_CONTROL,
                                   targetPositions=[th, -th], **BOOM_SERVO)

    def _actuators(self, cmd: Command) -> None:
        """Rate-limited steering and boom, first-order hydrostatic speed loop."""
        m, dt = self.mp, self.dt
        ds = m.steer_rate_radps * dt
        self.steer_rad += min(ds, max(-ds, cmd.steer_rad - self.steer_rad))
        db = m.boom_lift_rate_mps * dt
        self.boom_height_m += min(db, max(-db, cmd.boom_height_m - self.boom_height_m))
        # hydrostatic drive: dv/dt = (v_cmd - v)/tau, limited by the acceleration limits
        acc = (cmd.speed_mps - self.drive_ref_mps) / m.drive_time_constant_s
        speeding_up = self.drive_ref_mps * acc >= 0.0
        lim = m.drive_accel_max_mps2 if speeding_up else m.brake_decel_max_mps2
        acc = min(lim, max(-lim, acc))
        self.drive_ref_mps += acc * dt
        if abs(self.drive_ref_mps - cmd.speed_mps) < 1e-3:
            self.drive_ref_mps = cmd.speed_mps     # reached: exactly (0 engages parking)
        self._actuate_positions()

    def _update_hill_hold(self, chassis_x_axis) -> None:
        """The hill hold's integral for the next control period (``_drive_hold_int``, read
        by the Python path and the C kernel while parked): gravity along the ground's
        heading, the chassis x axis before the first tyre contact. ``self.gravity`` is the
        world's, tilted on a platform."""
        h = ground_heading(self._contact_pts)
        self._drive_hold_int = hill_hold_integral(
            float(self.gravity @ (h if h is not None else chassis_x_axis)))

    def _drive_force_per_wheel(self) -> float | None:
        """Hydrostatic drive: a PI speed loop on the mean wheel speed towards the lagged
        command, F = m (k_p e + k_i int e), within the traction / braking limits, shared
        equally by the four wheel motors (parallel motors: equal pressure, equal torque).
        ``None`` (rims held) when parked: command 0 and below 0.3 m/s. While parked the
        integral is preset to hold the grade (hill hold, :func:`hill_hold_integral`), so a
        crawl command released on a fall line does not roll back."""
        m = self.mp
        v = self._wheel_speed_mps
        if self.drive_ref_mps == 0.0 and abs(v) < 0.3:
            self._drive_int = self._drive_hold_int
            return None
        e = self.drive_ref_mps - v
        mass = self.total_mass_kg
        f = mass * (DRIVE_KP * e + DRIVE_KI * self._drive_int)
        lim_hi = m.drive_force_max_n if v >= 0 else m.brake_force_max_n
        lim_lo = -m.brake_force_max_n if v >= 0 else -m.drive_force_max_n
        if lim_lo < f < lim_hi:
            self._drive_int += e * self.dt            # anti-windup: integrate only unsaturated
        return min(lim_hi, max(lim_lo, f)) / 4.0

    def _spring_forces(self) -> None:
        """Air bellows (with bump stops), boom trapeze and slosh spring-dampers as joint
        forces: F = F0 + k q + c dq/dt on each bellows (q > 0: compression, hub up)."""
        m = self.mp
        js = self._pb_joint_states(self.robot, self.spring_joints)
        q = [s[0] for s in js]
        qd = [s[1] for s in js]
        self._spring_q = q
        k, c, stroke = m.bellows_stiffness_npm, m.bellows_damping_nspm, m.bellows_stroke_m
        # roll stabiliser per axle: dF = K_arb (q_l - q_r) / T^2 on each side, i.e. a roll
        # moment K_arb * phi with phi = (q_l - q_r) / T
        arb = m.anti_roll_stiffness_nm_per_rad / (m.track_m * m.track_m)
        d_front, d_rear = arb * (q[0] - q[1]), arb * (q[2] - q[3])
        extra = (d_front, -d_front, d_rear, -d_rear)
        tau = []
        for i in range(4):
            f = self.bellows_preload_n[i] + k * q[i] + c * qd[i] + extra[i]
            over = abs(q[i]) - stroke
            if over > 0.0:
                f += m.bump_stop_stiffness_npm * over * (1.0 if q[i] > 0 else -1.0)
            tau.append(-f)      # force on the hub along -z: the bellows push hub and body apart
        tau.append(self._slant_torque(q[4], qd[4]))
        ms = self.m_slosh
        hold_w2, hold_2zw = self._hold_gains
        if self._slosh_free:
            # equivalent spring-mass of the first sloshing mode: k = m1 w^2, c = 2 zeta m1 w;
            # past its free travel the surface meets the roof of the closed tank and the
            # liquid moves with it (a stiff, well-damped stop: see MachineParams.slosh_modes)
            zeta = m.slosh_damping_ratio
            for i, om, travel in ((5, self.slosh_omega_x, self.slosh_travel_m[0]),
                                  (6, self.slosh_omega_y, self.slosh_travel_m[1])):
                f = -ms * om * om * q[i] - 2.0 * zeta * ms * om * qd[i]
                over = abs(q[i]) - travel
                if over > 0.0:
                    f -= ms * (hold_w2 * math.copysign(over, q[i]) + hold_2zw * qd[i])
                tau.append(f)
        else:   # slosh off or tank empty: the (placeholder) slosh mass is held at the centre
            for i in (5, 6):
                tau.append(-ms * hold_w2 * q[i] - ms * hold_2zw * qd[i])
        # liquid level: stiff PD on the liquid CoG height plus its weight as feed-forward
        ml = self.m_liquid_links
        tau.append(ml * (G_MPS2 - hold_w2 * (q[7] - self._liquid_target)
                         - hold_2zw * qd[7]))
        fold_w2, fold_2zw = self._fold_gains
        for j in range(4):
            inertia = self._fold_inertia[j]
            tau.append(-inertia * (fold_w2 * (q[8 + j] - self._fold_targets[j])
                                   + fold_2zw * qd[8 + j]))
        steer_i, (tl, tr) = self._steer_inertia, self._steer_targets
        tau.append(-steer_i * (STEER_W2 * (q[12] - tl) + STEER_2ZW * qd[12]))
        tau.append(-steer_i * (STEER_W2 * (q[13] - tr) + STEER_2ZW * qd[13]))
        self._pb_joint_control(self.robot, self.spring_joints, pb.TORQUE_CONTROL, forces=tau)

    def _consume_liquid(self) -> None:
        """Optional consumption while spraying: dV/dt = rate [L/ha] * width * speed."""
        cfg, m = self.config, self.mp
        if cfg.spray_rate_l_per_ha <= 0 or cfg.boom_folded or self.tank_fill <= 0:
            return
        v = max(self._truth_speed(), 0.0)
        ha_per_s = m.boom_width_m * v / 1e4
        dm = cfg.spray_rate_l_per_ha * ha_per_s * cfg.liquid_density_kg_per_l / cfg.ctrl_hz
        self.tank_fill = max(0.0, self.tank_fill - dm / m.liquid_mass_full_kg)
        self._configure_masses()
