"""Tyres: the tyre law (radial spring-damper, brush-like deflections with relaxation) and
the ray-cast contact geometry that applies it to the four wheels (:class:`TyreMixin`).

Scalar Python on purpose: it runs for 4 wheels at every 240 Hz physics step, where plain
floats are several times faster than numpy on arrays of four.

Per wheel, in the contact frame (heading h along the ground, lateral l = n x h):

* radial force       F_z = max(0, k_t c + c_t dc/dt)  for compression c > 0          (T1)
* deflections        de/dt = v_slip - |v_x| e / sigma                                  (T2)
  (first-order relaxation; steady state e/sigma = v_slip/|v_x| = slip, at standstill a
  spring on the contact patch, so a parked machine holds on a slope without creeping)
  discretised implicitly: e <- (e + v_slip dt) / (1 + |v_x| dt / sigma)
* forces             F_x = -C_x F_z e_x / sigma_x,  F_y = -C_a F_z e_y / sigma_y        (T3)
  with C_a = cornering coefficient [1/rad] (cornering stiffness proportional to load),
  plus a standstill damping -d F_z v_slip (1 - |v_x|/v_low)+ that fades out by v_low
* drive              hydrostatic motors in parallel: equal torque, so each wheel gets the
  same demanded F_x (an open differential: no scrubbing in turns); parked (speed
  command 0 at a standstill) the rims are held and F_x comes from the deflection e_x  (T4)
* friction ellipse   |(F_x, F_y)| <= mu F_z; the deflections are scaled with the forces
  so they do not wind up while the tyre slides                                           (T5)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pybullet as pb

from .patches import surface_index_at
from .truth import SimulationDivergedError
from .world import GROUND_GROUP

RAY_ABOVE_M = 0.3          # ray starts this far above the wheel centre (below the chassis box)
RAY_BELOW_M = 1.0          # and ends this far below the tyre's unloaded radius
LOW_SPEED_MPS = 1.0        # below this the tyre's standstill damping fades in
NORMAL_UPDATE_M = 0.05     # field: analytic normal re-evaluated every 5 cm of travel


@dataclass(frozen=True)
class TyreCoefficients:
    """Per-episode constants of the tyre model (machine and surface)."""

    long_coeff: float          # C_x [-/unit slip]
    corner_coeff: float        # C_a [1/rad]
    mu: float                  # peak friction [-]
    sigma_x_m: float           # longitudinal relaxation length [m]
    sigma_y_m: float           # lateral relaxation length [m]
    low_damping_s_per_m: float  # standstill damping per unit load [s/m]
    low_speed_mps: float       # speed at which the standstill damping has faded out [m/s]


def radial_force(k_npm: float, c_nspm: float, compression_m: float, rate_mps: float) -> float:
    """(T1) Normal force of the tyre; zero when the tyre is off the ground, never pulling."""
    if compression_m <= 0.0:
        return 0.0
    f = k_npm * compression_m + c_nspm * rate_mps
    return f if f > 0.0 else 0.0


def horizontal_forces(tc: TyreCoefficients, fz: float, vx: float, vy: float,
                      fx_demand: float | None, ex: float, ey: float,
                      dt: float) -> tuple[float, float, float, float]:
    """(T2)-(T5): longitudinal and lateral force and the updated deflections.

    ``vx``, ``vy``: contact-point velocity along the heading and laterally [m/s];
    ``fx_demand``: the drive's force on this wheel [N], or ``None`` when parked (rims
    held: the longitudinal deflection spring holds the machine). Returns (F_x, F_y, e_x, e_y).
    """
    if fz <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    avx = vx if vx >= 0.0 else -vx
    ey = (ey + vy * dt) / (1.0 + avx * dt / tc.sigma_y_m)           # (T2)
    low = 1.0 - avx / tc.low_speed_mps
    low = low * tc.low_damping_s_per_m if low > 0.0 else 0.0
    fy = -fz * (tc.corner_coeff * ey / tc.sigma_y_m + low * vy)     # (T3)
    if fx_demand is None:                                           # (T4) parked
        ex = (ex + vx * dt) / (1.0 + avx * dt / tc.sigma_x_m)
        fx = -fz * (tc.long_coeff * ex / tc.sigma_x_m + low * vx)
    else:
        fx, ex = fx_demand, 0.0
    fmax = tc.mu * fz                                                # (T5)
    ftot = math.sqrt(fx * fx + fy * fy)
    if ftot > fmax:
        s = fmax / ftot
        fx *= s
        fy *= s
        ex *= s
        ey *= s
    return fx, fy, ex, ey


class TyreMixin:
    """Ray-cast contact geometry and tyre forces of :class:`SprayerSim`."""

    def _cast_wheel_rays(self):
        """Wheel link states (with velocities), each wheel's x and z axes in the world,
        and one ray per wheel along its -z axis against the ground (one batch call)."""
        st = self._pb_link_states(self.robot, self.wheel_links, computeLinkVelocity=1)
        r_wheel = self.mp.wheel_radius_m
        starts, ends, axes = [], [], []
        for s in st:
            (px, py, pz), (qx, qy, qz, qw) = s[0], s[1]
            zx = 2 * (qx * qz + qy * qw)
            zy = 2 * (qy * qz - qx * qw)
            zz = 1 - 2 * (qx * qx + qy * qy)
            xx = 1 - 2 * (qy * qy + qz * qz)
            xy = 2 * (qx * qy + qz * qw)
            xz = 2 * (qx * qz - qy * qw)
            axes.append((xx, xy, xz, zx, zy, zz))
            a, b = RAY_ABOVE_M, r_wheel + RAY_BELOW_M
            starts.append((px + a * zx, py + a * zy, pz + a * zz))
            ends.append((px - b * zx, py - b * zy, pz - b * zz))
        return st, axes, self._pb_rays(starts, ends, collisionFilterMask=GROUND_GROUP)

    def _apply_tyre_forces(self) -> None:  # noqa: C901 - the 240 Hz hot loop
        """Ray-cast contact geometry per wheel, then the tyre law above.

        For wheel k: a ray along the wheel's -z axis gives the distance d to the ground
        and the ground normal n; the perpendicular distance d_perp = d (z_w . n) gives the
        radial compression c = R - d_perp (T1). The heading h is the wheel's x axis
        projected on the ground plane, l = n x h. The contact point is the foot of the
        perpendicular; its velocity v + w x (p_c - p) gives the slip velocities (T2).
        The force F_z n + F_x h + F_y l is applied there.
        """
        # One loop over the four wheels, inline on purpose: it runs at every physics
        # step, where a function call per wheel costs more than the tyre law itself
        # (the allowed exception to the package's 60-line rule, tests/test_layout.py).
        m, dt = self.mp, self.dt
        st, axes, hits = self._cast_wheel_rays()
        r_wheel = m.wheel_radius_m
        ray_len = RAY_ABOVE_M + r_wheel + RAY_BELOW_M
        tcs = self._tyre_coeffs
        patches = self.terrain.patches
        tc = tcs[0]
        fx_demand = self._drive_force_per_wheel()
        v_sum = 0.0
        n_contact = 0
        kt, ct = m.tyre_stiffness_npm, m.tyre_damping_nspm
        loads, lifts, ex_l, ey_l = self._loads, self._lifts, self._ex, self._ey
        apply = self._pb_force
        for k in range(4):
            hit = hits[k]
            if hit[0] < 0:
                loads[k], lifts[k], ex_l[k], ey_l[k] = 0.0, RAY_BELOW_M, 0.0, 0.0
                continue
            s = st[k]
            if patches:     # the surface under this tyre's ray hit (rollover_gym.sim.patches)
                tc = tcs[surface_index_at(patches, hit[3][0], hit[3][1])]
            (px, py, pz), (vx_, vy_, vz_), (wx, wy, wz) = s[0], s[6], s[7]
            xx, xy, xz, zx, zy, zz = axes[k]
            if self._smooth_normals:
                # field: the analytic terrain normal (C1), not the facet normal of the
                # triangle hit, which jumps at every edge (2.6x the 240 Hz LTR jitter);
                # re-evaluated when the contact has moved NORMAL_UPDATE_M (the held
                # normal then moves the load by < 1e-3 of LTR per update)
                hx_, hy_, _ = hit[3]
                cx, cy, cn = self._normal_cache[k]
                if (hx_ - cx) ** 2 + (hy_ - cy) ** 2 > NORMAL_UPDATE_M ** 2:
                    cn = self.terrain.normal(hx_, hy_)
                    self._normal_cache[k] = (hx_, hy_, cn)
                nx, ny, nz = cn
            else:
                nx, ny, nz = hit[4]
            cosang = zx * nx + zy * ny + zz * nz
            d_perp = (hit[2] * ray_len - RAY_ABOVE_M) * (cosang if cosang > 1e-3 else 1e-3)
            comp = r_wheel - d_perp
            if comp <= 0.0:
                loads[k], lifts[k], ex_l[k], ey_l[k] = 0.0, -comp, 0.0, 0.0
                continue
            lifts[k] = 0.0
            fz = radial_force(kt, ct, comp, -(vx_ * nx + vy_ * ny + vz_ * nz))     # (T1)
            loads[k] = fz
            if fz <= 0.0:
                ex_l[k] = ey_l[k] = 0.0
                continue
            # contact point p_c = p - d_perp n and its velocity v + w x (p_c - p)
            rx, ry, rz = -d_perp * nx, -d_perp * ny, -d_perp * nz
            cvx = vx_ + wy * rz - wz * ry
            cvy = vy_ + wz * rx - wx * rz
            cvz = vz_ + wx * ry - wy * rx
            # heading h: wheel x axis projected on the ground plane; lateral l = n x h
            xn = xx * nx + xy * ny + xz * nz
            hx, hy, hz = xx - xn * nx, xy - xn * ny, xz - xn * nz
            inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
            hx, hy, hz = hx * inv, hy * inv, hz * inv
            lx, ly, lz = ny * hz - nz * hy, nz * hx - nx * hz, nx * hy - ny * hx
            v_long = cvx * hx + cvy * hy + cvz * hz
            v_lat = cvx * lx + cvy * ly + cvz * lz
            v_sum += v_long
            n_contact += 1
            fx, fy, ex_l[k], ey_l[k] = horizontal_forces(tc, fz, v_long, v_lat, fx_demand,
                                                         ex_l[k], ey_l[k], dt)
            force = (fz * nx + fx * hx + fy * lx, fz * ny + fx * hy + fy * ly,
                     fz * nz + fx * hz + fy * lz)
            if not (math.isfinite(force[0]) and math.isfinite(force[1])
                    and math.isfinite(force[2])):
                raise SimulationDivergedError(f"non-finite tyre force at t = {self.t_s:.3f} s")
            pc = (px + rx, py + ry, pz + rz)
            self._contact_pts[k] = pc
            apply(self.robot, self.wheel_links[k], force, pc, pb.WORLD_FRAME)
        if n_contact:
            self._wheel_speed_mps = v_sum / n_contact     # what the drive's speed loop sees
