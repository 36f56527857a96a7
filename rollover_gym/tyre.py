"""Tyre model: radial spring-damper and brush-like deflections with relaxation.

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
