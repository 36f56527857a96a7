"""PyBullet plumbing: the client's bound hot calls, the model index, placement on the
terrain, collision gating, the tilt table and introspection."""

from __future__ import annotations

import functools
import math

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from ..params import G_MPS2, MachineParams, check_range
from .frames import box_samples, quat_from_matrix, rotmat
from .massprops import static_axle_loads_n
from .urdf import (BOOM_SECTION_M, CORNERS, boom_slant_pivot_z_m, boom_truss_z_m,
                   chassis_collision_box, wing_sections)

try:                        # the gating's geometry in C (rollover_gym/sim/_substep.c)
    from ._substep import gate_clearance as _gate_clearance_c
except ImportError:         # pragma: no cover - exercised where no compiler was found
    _gate_clearance_c = None

GROUND_GROUP, ROBOT_GROUP = 2, 1   # collision groups: tyre rays only see the ground
GATE_PERIOD_S = 0.1                # collision-gating check period (>= one control period)



def wheel_corners_xy(m: MachineParams) -> np.ndarray:
    """(4, 2) the wheels' contact points [m] in the frame of the rear axle's centre, in
    the order of ``CORNERS`` (x forward, y left)."""
    return np.array([[m.wheelbase_m if c[0] == "f" else 0.0,
                      0.5 * m.track_m * (1.0 if c[1] == "l" else -1.0)] for c in CORNERS])


def contact_plane(terrain, corner_xy, x_m: float, y_m: float, heading_rad: float):
    """(a, b_x, b_y) of the plane z = a + b_x x + b_y y through the ground under the
    wheels (least squares over the 4 contact points ``corner_xy`` [m, body frame of the
    rear axle's centre] of a machine at (x_m, y_m, heading_rad)): where the machine is
    placed, and the start check of the generated scenarios."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    wx = x_m + c * corner_xy[:, 0] - s * corner_xy[:, 1]
    wy = y_m + s * corner_xy[:, 0] + c * corner_xy[:, 1]
    wz = terrain.height_m(wx, wy)
    A = np.c_[np.ones(4), wx, wy]
    return np.linalg.lstsq(A, wz, rcond=None)[0]

class WorldMixin:
    """The PyBullet side of :class:`SprayerSim`."""

    def _bind_hot_calls(self) -> None:
        """PyBullet functions used at every physics step, bound to this client once
        (BulletClient builds a new partial on every attribute access, ~1 us each)."""
        cid = self._client._client
        self._pb_step = functools.partial(pb.stepSimulation, physicsClientId=cid)
        self._pb_link_states = functools.partial(pb.getLinkStates, physicsClientId=cid)
        self._pb_link_state = functools.partial(pb.getLinkState, physicsClientId=cid)
        self._pb_rays = functools.partial(pb.rayTestBatch, physicsClientId=cid)
        self._pb_force = functools.partial(pb.applyExternalForce, physicsClientId=cid)
        self._pb_joint_states = functools.partial(pb.getJointStates, physicsClientId=cid)
        self._pb_joint_control = functools.partial(pb.setJointMotorControlArray,
                                                   physicsClientId=cid)
        self._pb_base_pose = functools.partial(pb.getBasePositionAndOrientation,
                                               physicsClientId=cid)
        self._pb_base_vel = functools.partial(pb.getBaseVelocity, physicsClientId=cid)

    def _index_model(self) -> None:
        p = self._client
        self.joint = {}
        self.link = {"chassis": -1}
        for j in range(p.getNumJoints(self.robot)):
            info = p.getJointInfo(self.robot, j)
            self.joint[info[1].decode()] = j
            self.link[info[12].decode()] = j
        self.susp_joints = [self.joint[f"susp_{c}"] for c in CORNERS]
        self.wheel_links = [self.link[f"wheel_{c}"] if c[0] == "f" else self.link[f"hub_{c}"]
                            for c in CORNERS]
        self.boom_links = [self.link[n] for n in ("boom_centre", "wing_inner_l", "wing_outer_l",
                                                  "wing_inner_r", "wing_outer_r")]
        self._boom_tip_links = [self.link["wing_outer_l"], self.link["wing_outer_r"]]
        self._boom_centre_link = self.link["boom_centre"]
        # joints driven by forces computed here (no PyBullet servo: each servo is a solver
        # constraint and the five holding servos cost ~8 us of a ~30 us physics step):
        # 0-3 bellows, 4 boom trapeze, 5-6 slosh, 7 liquid level, 8-11 wing folds,
        # 12-13 steering (PD on the Ackermann targets)
        self.spring_joints = list(self.susp_joints) + [
            self.joint[n] for n in ("boom_roll", "slosh_x", "slosh_y", "liquid_level",
                                    "wing_inner_l", "wing_outer_l", "wing_inner_r",
                                    "wing_outer_r", "steer_fl", "steer_fr")]
        # all revolute/prismatic joints: disable PyBullet's default velocity motors
        all_j = list(self.joint.values())
        p.setJointMotorControlArray(self.robot, all_j, pb.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * len(all_j), forces=[0.0] * len(all_j))
        for link in self.link.values():
            p.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0)
        # chassis and boom against the ground: the body does slide and stop on its side
        p.changeDynamics(self.ground, -1, lateralFriction=self.terrain.surface.mu_peak)
        p.setCollisionFilterGroupMask(self.ground, -1, GROUND_GROUP, ROBOT_GROUP)
        for link in self.link.values():
            p.setCollisionFilterGroupMask(self.robot, link, ROBOT_GROUP, GROUND_GROUP)
        samples = collision_sample_points(self.mp, self.link)
        self._gate_links = [-1] + [k for k in samples if k >= 0]   # chassis first
        self._gate_samples = [samples[k] for k in self._gate_links]
        self._gate_counts = [len(x) for x in self._gate_samples]
        self._gate_offsets = np.cumsum([0] + self._gate_counts[:-1])
        self._gate_points = np.ascontiguousarray(np.vstack(self._gate_samples))   # (C path)
        self._gate_on = {link: True for link in self._gate_links}
        # gating check every GATE_PERIOD_S (at least every control step)
        self._gate_every = max(1, int(round(GATE_PERIOD_S * self.config.ctrl_hz)))
        self._gate_count = 0
        self._last_clearance = np.full(len(self._gate_links), np.inf)

    def _place_on_terrain(self) -> None:
        """Put the machine on the terrain at (x, y, heading), aligned with the ground plane."""
        cfg, m, p = self.config, self.mp, self._client
        c, s = math.cos(cfg.heading_rad), math.sin(cfg.heading_rad)
        a, bx, by = contact_plane(self.terrain, self._corner_xy, cfg.x_m, cfg.y_m,
                                  cfg.heading_rad)
        n = np.array([-bx, -by, 1.0])
        n /= np.linalg.norm(n)
        fwd = np.array([c, s, bx * c + by * s])
        fwd /= np.linalg.norm(fwd)
        left = np.cross(n, fwd)
        R = np.c_[fwd, left, n]
        quat = quat_from_matrix(R)
        front, rear = static_axle_loads_n(m, self.tank_fill, self.boom_height_m,
                                          cfg.boom_folded)
        sink = 0.5 * (front + rear) / 2 / m.tyre_stiffness_npm  # mean static tyre deflection
        origin = np.array([cfg.x_m, cfg.y_m, a + bx * cfg.x_m + by * cfg.y_m]) - sink * n
        com_local = np.array([m.chassis_cog_x_m, 0.0, m.chassis_cog_z_m])
        com = origin + R @ com_local
        p.resetBasePositionAndOrientation(self.robot, com.tolist(), quat)
        p.resetBaseVelocity(self.robot, [0, 0, 0], [0, 0, 0])

    def _update_collision_gating(self) -> None:
        """Body-ground collision only where a body is near the ground (per control step).

        Chassis and boom keep their collision shapes, but PyBullet's narrow phase against a
        large plane or heightfield costs ~3x the rest of the physics step even with no
        contact. Each collision body's sample points (box corners and long edges every
        <= 1 m) are compared with the analytic terrain; the pair is enabled when the
        smallest clearance is below 0.25 m + 4 x its change since the last check (every
        ``GATE_PERIOD_S``), i.e. well before the body can reach the ground in one period.
        """
        p = self._client
        states = p.getLinkStates(self.robot, self._gate_links[1:], computeForwardKinematics=1)
        clearance = self._gate_clearance(states)
        last = self._last_clearance
        rate = np.where(np.isfinite(last), np.abs(clearance - last), 0.0)
        self._last_clearance = clearance
        on = clearance < 0.25 + 4.0 * rate
        for k, link in enumerate(self._gate_links):
            if bool(on[k]) != self._gate_on[link]:
                p.setCollisionFilterPair(self.robot, self.ground, link, -1, int(on[k]))
                self._gate_on[link] = bool(on[k])

    def _gate_clearance(self, states, compiled: bool = True) -> np.ndarray:
        """The smallest clearance [m] of each collision body's sample points above the
        ground (the heightfield's bilinear height, or the plane), chassis first; in C on a
        heightfield where the extension is built (~150 -> ~23 us), else numpy."""
        origin, R, _, _ = self._base
        grid = self.terrain.heightfield()
        if compiled and _gate_clearance_c is not None and grid is not None:
            x0, res, n, flat = grid
            return np.array(_gate_clearance_c(
                self._gate_points, self._gate_counts, origin.tolist(), R.ravel().tolist(),
                states, flat, x0, res, n))
        frames = [(origin, R)] + [(np.asarray(st[4]), rotmat(st[5])) for st in states]
        pts = np.vstack([S @ Rk.T + ok for S, (ok, Rk) in zip(self._gate_samples, frames)])
        gap = pts[:, 2] - self.terrain.height_fast_m(pts[:, 0], pts[:, 1])
        return np.minimum.reduceat(gap, self._gate_offsets)

    def link_mass_and_cog(self) -> tuple[float, np.ndarray]:
        """Total mass and CoG in the vehicle frame, read from PyBullet's link states."""
        p = self._client
        origin, R, _, _ = self._base
        com, _ = p.getBasePositionAndOrientation(self.robot)
        masses = [p.getDynamicsInfo(self.robot, -1)[0]]
        pts = [np.asarray(com)]
        for j in range(p.getNumJoints(self.robot)):
            masses.append(p.getDynamicsInfo(self.robot, j)[0])
            pts.append(np.asarray(p.getLinkState(self.robot, j, computeForwardKinematics=1)[0]))
        mass = np.array(masses)
        cog_w = (mass[:, None] * np.array(pts)).sum(0) / mass.sum()
        return float(mass.sum()), R.T @ (cog_w - origin)

    def set_platform_tilt(self, roll_rad: float, pitch_rad: float = 0.0) -> None:
        """Tilt-table mode (ISO 16231-2): tilt the platform (the terrain) by roll and pitch.

        Implemented by rotating gravity into the platform frame, g_p = R_y(pitch)^T
        R_x(roll)^T (0, 0, -g), which is the same physics as tilting a flat platform and
        lets the tilt change smoothly (quasi-static) within one world. Positive roll lifts
        the left side; positive pitch lowers the front (ISO 8855). Platform frame = world.
        """
        check_range("roll_rad", roll_rad, -math.pi / 2, math.pi / 2)
        check_range("pitch_rad", pitch_rad, -math.pi / 2, math.pi / 2)
        cr, sr = math.cos(roll_rad), math.sin(roll_rad)
        cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
        g0 = np.array([0.0, -sr * G_MPS2, -cr * G_MPS2])          # R_x(roll)^T (0,0,-g)
        self.gravity = np.array([cp * g0[0] - sp * g0[2], g0[1], sp * g0[0] + cp * g0[2]])
        # the platform's attitude: rotating the world by it makes gravity vertical again,
        # so attitudes (IMU angles, truth roll/pitch) stay relative to gravity
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        self._platform_R = Rx @ Ry
        self._client.setGravity(*self.gravity)

    def contact_points(self) -> np.ndarray:
        """(4, 3) world positions of the tyre contact points at the last physics step."""
        return np.array(self._contact_pts)

    @property
    def client(self) -> BulletClient:
        return self._client


def collision_sample_points(m: MachineParams, link: dict[str, int]) -> dict[int, np.ndarray]:
    """Sample points of every collision shape, keyed by link index (URDF geometry)."""
    dx, dz = BOOM_SECTION_M
    zc = boom_truss_z_m(m)
    size, centre = chassis_collision_box(m)
    out = {link["chassis"]: box_samples(size, centre),
           link["boom_centre"]: box_samples((dx, m.boom_centre_width_m, dz),
                                             (0, 0, zc - boom_slant_pivot_z_m(m)))}
    (li, _), (lo, _) = wing_sections(m)
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        for name, length in ((f"wing_inner_{side}", li), (f"wing_outer_{side}", lo)):
            out[link[name]] = box_samples((0.8 * dx, length, 0.8 * dz), (0, sgn * 0.5 * length, zc))
    return out
