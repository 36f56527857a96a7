"""The seed's §2.1 equations, written once for any math backend (numpy or CasADi).

Every function takes the backend module ``bk`` first (``numpy`` or ``casadi``) and uses
only ``bk.sin``, ``bk.cos`` and arithmetic, so the estimator (numpy, floats) and the MPC
(CasADi symbols) evaluate the same expressions. Symbols as in the seed:

u speed at the roll centre, psi_d yaw rate, beta sideslip at O', delta front steering,
alpha_r / alpha_p bank angles (roll / pitch projections), phi_r / phi_p roll and pitch
angles of the suspended mass, H CoG height above the roll (pitch) centre, L_f / L_r CoG to
front / rear axle, T_l / T_r CoG to left / right wheels, I_x, I_y, I_z inertias,
k_r, b_r, k_p, b_p restoring stiffness and damping, C_f = C_r = C cornering stiffness.

Frames: ISO 8855 (x forward, y left, z up). Sign conventions are the seed's where they are
physical; the one correction (the pitch moment arm, variant "corrected") is documented in
:func:`pitch_normal_forces`.
"""

from __future__ import annotations

import math

G_MPS2 = 9.81   # gravitational acceleration [m/s^2]: the project's one value
G = G_MPS2      # short name inside the seed's equations


def yaw_model(bk, u, psi_d, beta, delta, Cf, Cr, m, Lf, Lr, Iz, alpha_r):
    """Seed §2.1 yaw (bicycle) model: returns (psi_dd, beta_d).

    psi_dd = (-C Lf^2 cos d - C Lr^2)/(u Iz cos a_r) psi_d + (-C Lf cos d + C Lr)/(Iz cos a_r) beta
             + C Lf cos d/(Iz cos a_r) delta
    beta_d = ((-C Lf cos(d-b) + C Lr cos b)/(u^2 m) - cos a_r) psi_d
             + (-C cos(d-b) - C cos b)/(u m) beta + C cos(d-b)/(u m) delta - g/u cos b sin a_r
    ``u`` must be bounded away from 0 by the caller (see ``estimator.ltr.U_MIN``).
    """
    cd, car = bk.cos(delta), bk.cos(alpha_r)
    cdb, cb = bk.cos(delta - beta), bk.cos(beta)
    psi_dd = ((-Cf * Lf * Lf * cd - Cr * Lr * Lr) / (u * Iz * car) * psi_d
              + (-Cf * Lf * cd + Cr * Lr) / (Iz * car) * beta
              + Cf * Lf * cd / (Iz * car) * delta)
    beta_d = (((-Cf * Lf * cdb + Cr * Lr * cb) / (u * u * m) - car) * psi_d
              + (-Cf * cdb - Cr * cb) / (u * m) * beta
              + Cf * cdb / (u * m) * delta
              - G / u * cb * bk.sin(alpha_r))
    return psi_dd, beta_d


def yaw_model_saturated(bk, u, psi_d, beta, delta, Cf, Cr, m, Lf, Lr, Iz, alpha_r, mu):
    """:func:`yaw_model` with each axle's side force C alpha held within mu N, N its static
    load on the bank (m g L_other / L cos a_r): the axle's slip angles alpha_f = delta -
    beta - L_f psi_d / u and alpha_r = L_r psi_d / u - beta, the forces F = clip(C alpha,
    +-mu N), then (F_f and F_r expanded, this is yaw_model exactly where neither clips)
        psi_dd = (L_f cos d F_f - L_r F_r) / (I_z cos a_r)
        beta_d = (F_f cos(d - b) + F_r cos b) / (u m) - cos a_r psi_d - g / u cos b sin a_r.
    The simulator's tyres (rollover_gym.sim.tyres, T3-T5) are linear in the load per wheel
    up to mu F_z each, so both wheels of an axle reach the limit at the same slip: the
    axle's limit is mu N whatever the load transfer (less the drive's share, not modelled
    here). ``bk``: math, numpy or casadi."""
    car = bk.cos(alpha_r)
    cap_f, cap_r = mu * m * G * Lr / (Lf + Lr) * car, mu * m * G * Lf / (Lf + Lr) * car
    f_f = _clip(bk, Cf * (delta - beta - Lf * psi_d / u), cap_f)
    f_r = _clip(bk, Cr * (Lr * psi_d / u - beta), cap_r)
    psi_dd = (Lf * bk.cos(delta) * f_f - Lr * f_r) / (Iz * car)
    beta_d = ((f_f * bk.cos(delta - beta) + f_r * bk.cos(beta)) / (u * m) - car * psi_d
              - G / u * bk.cos(beta) * bk.sin(alpha_r))
    return psi_dd, beta_d


def _clip(bk, x, limit):
    """x within +-limit (math: min/max; numpy and casadi: fmin/fmax)."""
    if bk is math:
        return max(-limit, min(limit, x))
    return bk.fmax(-limit, bk.fmin(limit, x))


def axle_cornering_stiffness(coeff_per_rad, m):
    """The seed's cornering stiffness C of an axle [N/rad] from a cornering coefficient
    [1/rad per unit load] and the mass: coeff x the mean axle load m g / 2."""
    return coeff_per_rad * m * G / 2.0


def axle_stiffness(C, Lf, Lr, split: str = "equal"):
    """(C_f, C_r) from the global cornering stiffness C.

    ``equal``: the seed's C_f = C_r = C. ``load``: proportional to the static axle loads,
    C_f = 2 C L_r / L, C_r = 2 C L_f / L (same sum 2C; a tyre's cornering stiffness is
    nearly proportional to its load, so this is neutral steer for a load-proportional tyre).
    """
    if split == "equal":
        return C, C
    L = Lf + Lr
    return 2.0 * C * Lr / L, 2.0 * C * Lf / L


def roll_forcing(bk, u, u_d, psi_d, beta, beta_d, alpha_r):
    """The roll equation's lateral forcing u psi_d cos b cos a_r + u_d b + u b_d + g sin a_r:
    the lateral specific force an IMU at the CoG would read (the corrected variant uses the
    measured one)."""
    return u * psi_d * bk.cos(beta) * bk.cos(alpha_r) + u_d * beta + u * beta_d + G * bk.sin(alpha_r)


def pitch_forcing(bk, u_d, alpha_p):
    """The pitch equation's forcing -u_d + g sin a_p, i.e. minus the longitudinal specific
    force (the corrected variant uses the measured one)."""
    return -u_d + G * bk.sin(alpha_p)


def slip_sum(u, psi_d, beta, delta, Lf, Lr):
    """s = beta_f + beta_r, the axle sideslips of the linear tyre law F = C s (C_f = C_r):
    beta_f = delta - beta - Lf psi_d / u,  beta_r = -beta + Lr psi_d / u."""
    return delta - 2.0 * beta + (Lr - Lf) * psi_d / u


def roll_accel(bk, phi, phi_d, u, u_d, psi_d, beta, beta_d, alpha_r, H, m, k_r, b_r):
    """Seed §2.1 roll equation: phi_dd.

    phi_dd = 1/(H cos phi) (H phi_d^2 sin phi + H psi_d^2 sin(phi + a_r) cos a_r
             + u psi_d cos b cos a_r + u_d b + u b_d - F_ar/m cos phi + g sin a_r),
    F_ar = (k_r phi + b_r phi_d) / H.
    """
    F_ar = (k_r * phi + b_r * phi_d) / H
    s, c = bk.sin(phi), bk.cos(phi)
    return (H * phi_d * phi_d * s + H * psi_d * psi_d * bk.sin(phi + alpha_r) * bk.cos(alpha_r)
            + u * psi_d * bk.cos(beta) * bk.cos(alpha_r) + u_d * beta + u * beta_d
            - F_ar / m * c + G * bk.sin(alpha_r)) / (H * c)


def roll_normal_forces(bk, phi, phi_d, phi_dd, u, psi_d, alpha_r, H, m, k_r, b_r, Ix, Iy, Iz,
                       Tl, Tr):
    """Seed §2.1: (F_Le + F_Ri, F_Le - F_Ri).

    F_Le + F_Ri = m(-H phi_dd sin phi - H phi_d^2 cos phi + g cos a_r - F_ar/m sin phi
                    - H psi_d^2 sin(phi + a_r) sin a_r - u psi_d sin a_r)
    F_Le - F_Ri = 2/(Tl + Tr) (Ix phi_dd + psi_d^2 (Iz - Iy) sin(phi + a_r) cos(phi + a_r)
                    - (H sin phi + (Tl - Tr)/2)(F_Le + F_Ri))
    """
    F_ar = (k_r * phi + b_r * phi_d) / H
    s, c = bk.sin(phi), bk.cos(phi)
    sa = bk.sin(alpha_r)
    total = m * (-H * phi_dd * s - H * phi_d * phi_d * c + G * bk.cos(alpha_r) - F_ar / m * s
                 - H * psi_d * psi_d * bk.sin(phi + alpha_r) * sa - u * psi_d * sa)
    pa = phi + alpha_r
    diff = 2.0 / (Tl + Tr) * (Ix * phi_dd + psi_d * psi_d * (Iz - Iy) * bk.sin(pa) * bk.cos(pa)
                              - (H * s + 0.5 * (Tl - Tr)) * total)
    return total, diff


PHI_STATIC_MAX = 0.8   # [rad] bound of the quasi-static roll / pitch angle (see below)


def clamp(bk, x, lo, hi):
    """min(max(x, lo), hi) in any backend (CasADi/numpy: fmin/fmax; math: min/max)."""
    if bk is math:                          # the estimator's hot path: plain floats
        return lo if x < lo else (hi if x > hi else x)
    return bk.fmin(bk.fmax(x, lo), hi)


def roll_static_phi(bk, forcing, psi_d, alpha_r, H, m, k_r, iterations: int = 3):
    """Quasi-static roll angle: the roll equation with phi_dd = phi_d = 0, solved by Newton
    from the small-angle guess (the "corrected" estimator variant, the MPC):

    0 = H psi_d^2 sin(phi + a_r) cos a_r + forcing - k_r phi/(m H) cos phi,
    forcing = :func:`roll_forcing` (u psi_d cos b cos a_r + u_d b + u b_d + g sin a_r)

    The restoring term k_r phi cos(phi) peaks at phi = 0.86 rad: a forcing beyond the
    machine's static roll capacity has no root, and Newton from the small-angle guess
    then jumped between branches (phi = -7.6, +20.4, +45 rad: LTR_La flipping between
    +1 and -1 while the wheels lifted, issue 13.2). Every iterate is therefore kept within
    +-PHI_STATIC_MAX (0.8 rad), where the residual is monotone; any |phi| there beyond
    asin(T / 2H) (~0.5 rad) already means one side unloaded, |LTR_La| = 1 with the
    forcing's sign.
    """
    ca = bk.cos(alpha_r)
    rhs0 = forcing
    phi = clamp(bk, rhs0 * m * H / k_r, -PHI_STATIC_MAX, PHI_STATIC_MAX)
    for _ in range(iterations):
        f = (H * psi_d * psi_d * bk.sin(phi + alpha_r) * ca + rhs0
             - k_r * phi / (m * H) * bk.cos(phi))
        df = (H * psi_d * psi_d * bk.cos(phi + alpha_r) * ca
              - k_r / (m * H) * (bk.cos(phi) - phi * bk.sin(phi)))
        phi = clamp(bk, phi - f / df, -PHI_STATIC_MAX, PHI_STATIC_MAX)
    return phi


def pitch_static_phi(bk, forcing, psi_d, alpha_p, H, m, k_p, iterations: int = 3):
    """Seed §2.1 pitch model in steady state (phi_p_d = phi_p_dd = 0, beta = 0):

    0 = H psi_d^2 sin(phi + a_p) cos a_p - u_d + F_ap/m cos phi + g sin a_p,  F_ap = k_p phi/H

    with forcing = -u_d + g sin a_p (:func:`pitch_forcing`), solved for phi_p by Newton
    from the small-angle guess (measured variables only).
    """
    ca = bk.cos(alpha_p)
    rhs0 = forcing
    phi = clamp(bk, -rhs0 * m * H / k_p, -PHI_STATIC_MAX, PHI_STATIC_MAX)
    for _ in range(iterations):
        f = H * psi_d * psi_d * bk.sin(phi + alpha_p) * ca + rhs0 + k_p * phi / (m * H) * bk.cos(phi)
        df = (H * psi_d * psi_d * bk.cos(phi + alpha_p) * ca
              + k_p / (m * H) * (bk.cos(phi) - phi * bk.sin(phi)))
        phi = clamp(bk, phi - f / df, -PHI_STATIC_MAX, PHI_STATIC_MAX)   # as the roll's
    return phi


def pitch_normal_forces(bk, phi, psi_d, alpha_p, H, m, k_p, Ix, Iz, Lf, Lr,
                        corrected: bool = True):
    """Seed §2.1 pitch model, steady state: (F_Re + F_Fr, F_Re - F_Fr).

    F_Re + F_Fr = m(g cos a_p + F_ap/m sin phi - H psi_d^2 sin(phi + a_p) sin a_p)
    F_Re - F_Fr = 2/(Lf + Lr) (psi_d^2 (Iz - Ix) sin(phi + a_p) cos(phi + a_p)
                  - (H sin phi + (Lr - Lf)/2)(F_Re + F_Fr))

    ``corrected``: the seed's printed moment arm ``H sin phi + (Lr - Lf)/2`` gives the
    wrong sign of the load transfer under acceleration with its own pitch equation (an
    acceleration u_d > 0 gives phi_p > 0 and unloads the rear, the opposite of physics and
    of the simulator's strain gauges, see docs/estimator.md). The corrected variant uses
    ``-H sin phi + (Lr - Lf)/2``, the arm of a CoG that moves rearward when phi_p > 0.
    """
    F_ap = k_p * phi / H
    s = bk.sin(phi)
    pa = phi + alpha_p
    total = m * (G * bk.cos(alpha_p) + F_ap / m * s - H * psi_d * psi_d * bk.sin(pa) * bk.sin(alpha_p))
    arm = (-H * s if corrected else H * s) + 0.5 * (Lr - Lf)
    diff = 2.0 / (Lf + Lr) * (psi_d * psi_d * (Iz - Ix) * bk.sin(pa) * bk.cos(pa) - arm * total)
    return total, diff


def ltr_lateral(total, diff):
    """LTR_La = (F_Le - F_Ri) / (F_Le + F_Ri)."""
    return diff / total


def ltr_longitudinal(total, rear_minus_front):
    """LTR_Lo = (F_Fr - F_Re) / (F_Re + F_Fr)."""
    return -rear_minus_front / total


def steady_turn_ltr_la(bk, p, u, kappa, alpha_r):
    """LTR_La (signed, + = left side loaded) of the steady turn at speed ``u`` on the
    curvature ``kappa`` and bank ``alpha_r``: the quasi-static roll model (phi_dd = phi_d =
    0, psi_d = u kappa) with the parameters ``p`` (a VehicleParams); ``u = 0`` is the
    machine at rest on the bank. Shared by the speed limiter, the MPC's speed profile
    and the generator's start check."""
    r = u * kappa
    forcing = roll_forcing(bk, u, 0.0, r, 0.0, 0.0, alpha_r)
    phi = roll_static_phi(bk, forcing, r, alpha_r, p.H, p.m, p.k_r)
    total, diff = roll_normal_forces(bk, phi, 0.0, 0.0, u, r, alpha_r, p.H, p.m, p.k_r,
                                     p.b_r, p.I_x, p.I_y, p.I_z, p.T_l, p.T_r)
    return diff / total


def terrain_bank_roll(roll_rad, lean_body, ltr_la):
    """The terrain's bank in the roll projection (alpha_r) from the IMU roll: the roll minus
    the body's own lean on its tyres and suspension, which the calibrated ``lean_body`` [rad
    per unit LTR_La] times the LTR_La gives (issue 13.1: k_r already holds this compliance,
    so a model fed the IMU roll as bank counts the lean twice). Shared by the estimator
    (no bellows), the MPC (decision 92) and the speed limiter (opt-in)."""
    return roll_rad + lean_body * ltr_la


def bank_after_yaw(bk, alpha_r, alpha_p, dpsi):
    """Bank angles (alpha_r', alpha_p') after the machine yaws by ``dpsi`` (left > 0) on a
    locally planar slope (the MPC's terrain preview, no map needed).

    The terrain gradient g is fixed in the world; in the body frame (x forward, y left) the
    attitude conventions of the simulator/IMU give g.x = -tan(alpha_p), g.y = tan(alpha_r).
    Rotating the frame by dpsi: g.x' = g.x cos + g.y sin, g.y' = -g.x sin + g.y cos, so

        tan(alpha_r') = tan(alpha_r) cos(dpsi) + tan(alpha_p) sin(dpsi)
        tan(alpha_p') = tan(alpha_p) cos(dpsi) - tan(alpha_r) sin(dpsi)

    (checked against the simulator at four headings on a 20 % x 10 % plane:
    tests/test_estimator.py::test_bank_after_yaw_matches_the_simulator).
    """
    atan = getattr(bk, "arctan", None) or bk.atan      # numpy/casadi: arctan, math: atan
    tr, tp = bk.tan(alpha_r), bk.tan(alpha_p)
    c, s = bk.cos(dpsi), bk.sin(dpsi)
    return atan(tr * c + tp * s), atan(tp * c - tr * s)


def kinematic_yaw_rate(bk, u, delta, L):
    """Kinematic bicycle yaw rate psi_d = u tan(delta) / L (no tyre slip)."""
    return u * bk.tan(delta) / L
