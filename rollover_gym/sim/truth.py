"""The simulated strain gauges (seed §2.3.2): wheel loads, LTR, events, chassis kinematics.

:class:`TruthMixin` reads the chassis state once per control period (``_read_base``,
with the divergence bounds) and assembles :class:`Truth`; ``ltr`` is seed §2.1's ratio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .frames import euler_zyx, rotmat

TIP_UP_LIFT_M = 0.05       # NHTSA two-wheel-lift criterion: 2 in (50.8 mm), rounded (DESIGN §3)
ROLLOVER_TILT_RAD = math.radians(45.0)   # rollover: tilt relative to the terrain > 45 deg
# a contact point counts as touching at a distance <= this [m]: PyBullet also reports the
# points of a pair within its contact threshold, still apart (contactDistance > 0, up to
# ~0.08 m between a wing and the heightfield: gen_acc_s7_019's MPC "strike", a wing 2-80 mm
# above the ground that never touched it)
TOUCH_DISTANCE_M = 0.0
FIELD_EDGE_MARGIN_M = 1.5   # left_field: a wheel this close to the edge of the field's square
                            # (0.55 m per 20 Hz step at 40 km/h: latched before it drops off)
DIVERGED_SPEED_MPS = 50.0    # 4x the machine's top speed; a tumbling chassis stays < 15
DIVERGED_RATE_RADPS = 30.0   # a rolling-over chassis turns at 2-5 rad/s


class SimulationDivergedError(RuntimeError):
    """The physics produced a non-finite or impossible state (a chassis faster than
    ``DIVERGED_SPEED_MPS`` or spinning faster than ``DIVERGED_RATE_RADPS``); the episode
    cannot continue."""


def ltr(a: float, b: float) -> float:
    """(a - b) / (a + b), 0 when no load at all (airborne)."""
    s = a + b
    return float((a - b) / s) if s > 1e-6 else 0.0


@dataclass
class Truth:
    """Ground truth (the simulated strain gauges, seed §2.3.2) at the current time."""

    t_s: float
    wheel_loads_n: np.ndarray          # (4,) fl, fr, rl, rr: normal force on each tyre
    ltr_la: float                      # (F_Le - F_Ri) / (F_Le + F_Ri), seed §2.1
    ltr_lo: float                      # (F_Fr - F_Re) / (F_Fr + F_Re), seed §2.1
    wheel_lift_m: np.ndarray           # (4,) tyre-to-ground gap (0 when in contact)
    tip_up: bool                       # latched: two wheels of a side or an axle >= 50 mm up
    rollover: bool                     # latched: tilt to terrain > 45 deg or body on ground
    boom_strike: bool                  # latched: a boom part touched the ground
    tip_up_now: bool
    body_contact: bool
    position_m: np.ndarray             # rear-axle centre, world
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    tilt_to_terrain_rad: float
    speed_mps: float                   # longitudinal speed at the rear axle (body frame)
    lat_speed_mps: float
    yaw_rate_radps: float
    lat_acc_mps2: float                # body-frame lateral acceleration (kinematic, no g)
    lon_acc_mps2: float
    steer_rad: float
    boom_height_m: float
    cylinder_output_m: float
    tank_fill: float
    total_mass_kg: float
    events: list[tuple[str, float]]
    boom_tip_clearance_m: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    #: (2,) left, right wing tip (nozzle line) height above the terrain below it
    boom_slant_rad: float = 0.0        # slant joint angle, boom relative to the chassis
    boom_gap_m: float = math.inf       # the least distance between any boom link's collision
    #: shape and the ground among PyBullet's contact points (<= 0: touching, a strike; inf:
    #: no part of the boom within the pairs' contact threshold, ~0.08 m, of the ground).
    #: The tips' clearance above is the nozzle line's only: a link between the tips can be
    #: lower, and the default machine's nozzles hang 0.04 m below the wings' collision
    #: boxes (decision 91)
    left_field: bool = False           # latched: a wheel reached the field's edge (no tip-up
    #: or rollover is latched after it: falling off the edge is not a rollover)


def least_distance(contact_points) -> float:
    """The least contact distance [m] of PyBullet's ``getContactPoints`` tuples ([8]); inf
    for none."""
    return min((c[8] for c in contact_points), default=math.inf)


def touching(contact_points) -> bool:
    """Whether any of PyBullet's contact points (``getContactPoints`` tuples, [8] the
    contact distance, < 0 penetrating) is at or within TOUCH_DISTANCE_M: a body or boom
    on the ground, not one still apart inside the pair's contact threshold."""
    return least_distance(contact_points) <= TOUCH_DISTANCE_M


class TruthMixin:
    """Chassis kinematics, divergence bounds and the ground truth of :class:`SprayerSim`."""

    def _read_base(self, finite_difference: bool) -> None:
        com, quat = self._pb_base_pose(self.robot)
        v_com, w = self._pb_base_vel(self.robot)
        R = rotmat(quat)
        r = R @ self._chassis_com_local
        origin = np.asarray(com) - r
        # v_axle = v_com + w x (-r), the cross product written out (bit for bit np.cross's
        # products and differences, without its ~10 us of array handling)
        wx, wy, wz = w
        rx, ry, rz = -r
        v_axle = np.array((v_com[0] + (wy * rz - wz * ry), v_com[1] + (wz * rx - wx * rz),
                           v_com[2] + (wx * ry - wy * rx)))
        if not all(map(math.isfinite, (*origin, *v_axle))):
            raise SimulationDivergedError(f"non-finite chassis state at t = {self.t_s:.3f} s")
        speed = math.sqrt(v_axle[0] ** 2 + v_axle[1] ** 2 + v_axle[2] ** 2)   # the bounds'
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        if speed > DIVERGED_SPEED_MPS or rate > DIVERGED_RATE_RADPS:
            raise SimulationDivergedError(
                f"the simulation diverged at t = {self.t_s:.3f} s: chassis speed {speed:.1f} "
                f"m/s (bound {DIVERGED_SPEED_MPS:g}), rate {rate:.1f} rad/s (bound "
                f"{DIVERGED_RATE_RADPS:g}); check sim_hz and the machine parameters")
        if finite_difference and self._prev_axle_vel is not None:
            # the IMU's acceleration: the mean over its sample interval (one control
            # period), as its anti-aliasing filter gives; a one-physics-step difference
            # aliases the servos' per-step corrections into offsets of ~1 m/s^2
            self.axle_acc_world = (v_axle - self._prev_axle_vel) / (self.n_sub * self.dt)
        self._prev_axle_vel = v_axle
        self._base = (origin, R, v_axle, np.asarray(w))
        self._update_hill_hold(R[:, 0])         # (ChassisMixin) for the next period

    def _truth_speed(self) -> float:
        origin, R, v, w = self._base
        return float(R[:, 0] @ v)

    def _update_truth(self) -> None:
        p, m = self._client, self.mp
        origin, R, v, w = self._base
        fz, lift = np.array(self._loads), np.array(self._lifts)
        up = lift >= TIP_UP_LIFT_M
        tip_now = bool((up[0] and up[2]) or (up[1] and up[3]) or (up[0] and up[1])
                       or (up[2] and up[3]))
        n_t = self.terrain.normal(origin[0], origin[1])
        tilt = math.acos(max(-1.0, min(1.0, float(R[:, 2] @ np.asarray(n_t)))))
        # a pair whose collision is gated off cannot be in contact (see the gating)
        body = self._gate_on[-1] and touching(p.getContactPoints(self.robot, self.ground, -1))
        gap = min((least_distance(p.getContactPoints(self.robot, self.ground, k))
                   for k in self.boom_links if self._gate_on[k]), default=math.inf)
        boom = gap <= TOUCH_DISTANCE_M         # touching()'s rule, on all the boom's links
        if not self._left_field and self._off_field(origin, R):
            self._left_field = True
            self.events.append(("left_field", self.t_s))
        if tip_now and not self._tip_up and not self._left_field:
            self._tip_up = True
            self.events.append(("tip_up", self.t_s))
        if (tilt > ROLLOVER_TILT_RAD or body) and not self._rollover and not self._left_field:
            self._rollover = True
            self.events.append(("rollover", self.t_s))
        if boom and not self._boom_strike:
            self._boom_strike = True
            self.events.append(("boom_strike", self.t_s))
        roll, pitch, yaw = euler_zyx(self._platform_R @ R)   # attitude to gravity
        vb = R.T @ v
        ab = R.T @ self.axle_acc_world
        self._truth = Truth(
            t_s=self.t_s, wheel_loads_n=fz.copy(),
            ltr_la=ltr(fz[0] + fz[2], fz[1] + fz[3]), ltr_lo=ltr(fz[0] + fz[1], fz[2] + fz[3]),
            wheel_lift_m=lift.copy(), tip_up=self._tip_up, rollover=self._rollover,
            boom_strike=self._boom_strike, tip_up_now=tip_now, body_contact=body,
            position_m=origin.copy(), roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
            tilt_to_terrain_rad=tilt, speed_mps=float(vb[0]), lat_speed_mps=float(vb[1]),
            yaw_rate_radps=float((R.T @ w)[2]), lat_acc_mps2=float(ab[1]),
            lon_acc_mps2=float(ab[0]), steer_rad=self.steer_rad,
            boom_height_m=self.boom_height_m,
            cylinder_output_m=m.cylinder_output_m(self.boom_height_m), tank_fill=self.tank_fill,
            total_mass_kg=m.total_mass_kg(self.tank_fill), events=list(self.events),
            boom_tip_clearance_m=self.boom_tip_clearance_m(), boom_slant_rad=self._spring_q[4],
            left_field=self._left_field, boom_gap_m=gap)

    def _off_field(self, origin: np.ndarray, R: np.ndarray) -> bool:
        """A wheel (rear-axle pose + wheelbase/track) within the margin of the field's edge;
        a plane has no edge."""
        if self.terrain.cfg.kind != "field":
            return False
        m = self.mp
        half = 0.5 * self.terrain.cfg.size_m - FIELD_EDGE_MARGIN_M
        for dx in (0.0, m.wheelbase_m):
            for dy in (-0.5 * m.track_m, 0.5 * m.track_m):
                x = origin[0] + R[0, 0] * dx + R[0, 1] * dy
                y = origin[1] + R[1, 0] * dx + R[1, 1] * dy
                if abs(x) > half or abs(y) > half:
                    return True
        return False

    def truth(self) -> Truth:
        return self._truth
