"""The boom: slant joint (locked / passive trapeze / active levelling), boom-height
sensors and tip clearance."""

from __future__ import annotations

import math

import numpy as np

from ..params import MachineParams
from .frames import rotmat
from .urdf import BOOM_SECTION_M, boom_slant_pivot_z_m, wing_sections
from .world import GROUND_GROUP

SLANT_GYRO_KP = 24.0               # [1/s] active levelling: valve rate per rad of boom roll error
SLANT_COMPLIANCE_ZETA = 1.0       # damping ratio of the slant cylinder's compliance (assumption)
SLANT_GYRO_KD = 24.0               # [-] and per rad/s of boom roll rate (assumption, tuned here)
BOOM_SENSOR_RANGE_M = 5.0          # ultrasonic boom-height sensor range (reads this beyond)


class BoomMixin:
    """Slant torque, levelling loops and boom-height sensing of :class:`SprayerSim`."""

    def _slant_torque(self, q: float, qd: float) -> float:
        """Torque on the slant (boom_roll) joint, boom relative to the chassis.

        * locked: the transport lock's spring-damper to the chassis;
        * passive: the trapeze damper only (the pendulum's restoring moment comes from
          gravity about the raised pivot);
        * active: a valve-controlled slant cylinder: the hydraulic compliance is a
          spring-damper (``boom_slant_servo_hz``, zeta 0.5 on the boom's roll inertia)
          from the boom to the cylinder's anchor angle q_0, and the valve moves q_0 at a
          rate set by the gyro loop on the boom's own roll (see :meth:`_move_slant_anchor`).
        Past the slant range (active, passive) the lock's spring acts as an end stop.
        """
        m = self.mp
        mode = self._slant_mode
        if mode == "locked":
            return -m.boom_roll_stiffness_nm_per_rad * q - m.boom_roll_damping_nms_per_rad * qd
        if mode == "active":
            w = 2.0 * math.pi * m.boom_slant_servo_hz
            tau = -self._boom_roll_inertia * (w * w * (q - self._slant_anchor) + 2.0
                                              * SLANT_COMPLIANCE_ZETA * w
                                              * (qd - self._slant_anchor_rate))
        else:
            tau = -m.boom_trapeze_damping_nms_per_rad * qd
        over = abs(q) - m.boom_slant_range_rad
        if over > 0.0:
            tau -= m.boom_roll_stiffness_nm_per_rad * math.copysign(over, q)
        return tau

    def _move_slant_anchor(self) -> None:
        """The valve of the active levelling (every physics step): gyro-stabilised.

        q_0' = clip(-K_p (phi_b - phi_ref) - K_d phi_b', +/- slant rate), with phi_b the
        boom centre frame's roll to gravity and phi_b' its roll rate (its gyro); q_0 stays
        within the slant range. Holding the boom on phi_ref while the chassis sways on its
        suspension moves q_0 against the chassis roll, so little torque reaches the boom.
        """
        if self._kernel is not None:        # the same in C (rollover_gym.sim.compiled)
            self._slant_anchor, self._slant_anchor_rate = self._kernel.slant_anchor(
                self._boom_roll_ref, self._slant_anchor)
            return
        m = self.mp
        st = self._pb_link_state(self.robot, self._boom_centre_link, computeLinkVelocity=1)
        R = rotmat(st[5])
        phi_b = math.atan2(R[2, 1], R[2, 2])
        w = st[7]
        rate_b = w[0] * R[0, 0] + w[1] * R[1, 0] + w[2] * R[2, 0]
        r_max, lim = m.boom_slant_rate_radps, m.boom_slant_range_rad
        rate = -SLANT_GYRO_KP * (phi_b - self._boom_roll_ref) - SLANT_GYRO_KD * rate_b
        rate = min(r_max, max(-r_max, rate))
        q0 = min(lim, max(-lim, self._slant_anchor + rate * self.dt))
        self._slant_anchor_rate = (q0 - self._slant_anchor) / self.dt
        self._slant_anchor = q0

    def _level_boom(self) -> None:
        """Boom-height sensors at their rate; the ground-line loop of the active levelling.

        At each ultrasonic sample the boom's angle to the ground line under it,
        e = atan((h_L - h_R) / span), gives the desired absolute boom roll
        phi_d = phi_boom - e; the gyro loop's reference phi_ref follows phi_d as a
        first-order lag of ``boom_levelling_time_constant_s`` (see :meth:`_slant_torque`).
        """
        self._level_count += 1
        if self._level_count >= self._level_every:
            self._level_count = 0
            self._sample_levelling()
        if self._slant_mode == "active":
            self._boom_roll_ref += ((self._boom_roll_desired - self._boom_roll_ref)
                                    * self.dt / self.mp.boom_levelling_time_constant_s)
            self._move_slant_anchor()

    def _sample_levelling(self) -> None:
        """One sample of the boom-height sensors and, active, the desired boom roll."""
        self._boom_reading = self._sample_boom_heights()
        if self._slant_mode == "active":
            h_l, h_r = self._boom_reading
            e = math.atan2(h_l - h_r, self._sensor_span_m)
            self._boom_roll_desired = self._boom_roll_now() - e

    # The levelling's and the truth's link frames are read without PyBullet's forward
    # kinematics (computeForwardKinematics=1 rewrites the colliders' transforms, which
    # perturbs the next contact solve at 1e-5): the collision gating runs FK once after a
    # reset, and every physics step updates the frames.
    def _boom_roll_now(self) -> float:
        """The boom centre frame's roll to gravity [rad] (its gyro/inclinometer)."""
        st = self._pb_link_state(self.robot, self._boom_centre_link)
        R = rotmat(st[5])
        return math.atan2(R[2, 1], R[2, 2])

    def _boom_sensor_distances(self) -> np.ndarray:
        """Exact distances [m] from the two ultrasonic sensors to the ground along the
        boom's -z axis (left, right); ``BOOM_SENSOR_RANGE_M`` when nothing is in range."""
        st = self._pb_link_states(self.robot, self._boom_tip_links)
        starts, ends = [], []
        for s_, pt in zip(st, self._boom_sensor_pts):
            R = rotmat(s_[5])
            p0 = np.asarray(s_[4]) + R @ pt
            starts.append((p0 + 0.5 * R[:, 2]).tolist())      # from 0.5 m above the sensor
            ends.append((p0 - BOOM_SENSOR_RANGE_M * R[:, 2]).tolist())
        hits = self._pb_rays(starts, ends, collisionFilterMask=GROUND_GROUP)
        span = BOOM_SENSOR_RANGE_M + 0.5
        return np.array([min(BOOM_SENSOR_RANGE_M, max(0.0, h[2] * span - 0.5))
                         if h[0] >= 0 else BOOM_SENSOR_RANGE_M for h in hits])

    def _sample_boom_heights(self) -> np.ndarray:
        """One sample of the boom-height sensors (noise, bias, resolution when on)."""
        d = self._boom_sensor_distances()
        sc = self.config.sensors
        if not sc.noise:
            return d
        return np.clip(sc.boom_height.apply(d, self._boom_rng), 0.0, BOOM_SENSOR_RANGE_M)

    def _start_boom_clear(self) -> None:
        """A boom placed in the ground starts levelled (after the placement, before the
        settle). The machine is placed on the plane of its four contact points with the
        slant at 0; on a rough side slope that plane can be several degrees flatter than
        the ground under the 18 m wings (gen_acc_s101_008: 29 % with 18 cm bumps, a tip
        1.3 m in the ground), and the contact solver then throws the machine over and
        diverges. Only where a tip is in the ground (so every other start is unchanged):
        the slant turns the boom to the ground line between its tips, within the slant
        range (the active levelling's end position; its anchor with it); two passes, the
        pivot being above the tips. Raises ``ValueError`` where the boom still cannot clear
        the ground (the start is not one a machine could stand at)."""
        if self.config.boom_folded:
            return
        m, p = self.mp, self._client
        clear = self.boom_tip_clearance_m()
        if float(np.min(clear)) >= 0.0:
            return
        if self._slant_mode != "locked":        # (a locked slant would spring back to 0)
            j, span = self.joint["boom_roll"], m.boom_width_m             # tip to tip
            q = float(p.getJointState(self.robot, j)[0])
            for _ in range(2):
                q += math.atan2(float(clear[1] - clear[0]), span)    # + raises the left tip
                q = min(m.boom_slant_range_rad, max(-m.boom_slant_range_rad, q))
                p.resetJointState(self.robot, j, q, 0.0)
                self._update_collision_gating()                       # (forward kinematics)
                clear = self.boom_tip_clearance_m()
            self._slant_anchor = q
        if float(np.min(clear)) < 0.0:
            raise ValueError(
                f"the boom at {self.boom_height_m:.2f} m cannot clear the ground at the start "
                f"(x_m = {self.config.x_m:.1f}, y_m = {self.config.y_m:.1f}): a tip "
                f"{-float(np.min(clear)):.2f} m in the ground with the slant "
                f"{self._slant_mode} (range {math.degrees(m.boom_slant_range_rad):.0f} deg); "
                f"raise boom_height_m, fold the boom or start elsewhere")

    def boom_tip_points_m(self) -> np.ndarray:
        """(2, 3) world positions [m] of the left and right wing tip on the nozzle line (the
        outer wings' frames as the last physics step left them)."""
        st = self._pb_link_states(self.robot, self._boom_tip_links)
        return np.array([np.asarray(s_[4]) + rotmat(s_[5]) @ pt
                         for s_, pt in zip(st, self._boom_tip_pts)])

    def boom_tip_clearance_m(self) -> np.ndarray:
        """(2,) exact height of the left and right wing tip (nozzle line) above the terrain
        straight below it [m] (negative: the tip is in the ground)."""
        tips = self.boom_tip_points_m()
        return tips[:, 2] - self.terrain.height_m(tips[:, 0], tips[:, 1])  # (both at once)


def boom_roll_inertia(m: MachineParams, tank_fill: float, boom_height_m: float,
                      boom_folded: bool) -> float:
    """Roll inertia [kg m^2] of the boom (centre + wings) about the slant pivot axis
    (parallel axes over the parts of :func:`~rollover_gym.massprops.point_masses`, each
    with its own box inertia about x)."""
    from .massprops import point_masses
    dx, dz = BOOM_SECTION_M
    _, tz = m.boom_tip_position_m(boom_height_m)
    z_pivot = tz + boom_slant_pivot_z_m(m)
    (li, _), (lo, _) = wing_sections(m)
    own_y = {"boom_centre": m.boom_centre_width_m, "wing_inner_l": li, "wing_inner_r": li,
             "wing_outer_l": lo, "wing_outer_r": lo}
    inertia = 0.0
    for pm in point_masses(m, tank_fill, boom_height_m, boom_folded):
        if pm.name in own_y:
            _, y, z = pm.position_m
            ly = 0.0 if boom_folded and pm.name != "boom_centre" else own_y[pm.name]
            inertia += pm.mass_kg * (y * y + (z - z_pivot) ** 2 + (ly * ly + dz * dz) / 12.0)
    return inertia
