"""The speed the path ahead allows, and the braking envelope to it (issue 16.4: "slow down
early rather than swerve"). Shared by the speed limiter (one point) and the MPC's speed
profile (the path ahead, ``MPCController(speed_profile=...)``).

Steady-state load transfer at speed u on curvature kappa and bank alpha_r, from the
estimator's quasi-static roll model (``estimator.models``, seed §2.1 with phi_dd = phi_d = 0):

    psi_d = u kappa,  forcing = u psi_d cos(alpha_r) + g sin(alpha_r),
    phi = roll_static_phi(forcing, ...),  LTR_La(u) = (F_Le - F_Ri) / (F_Le + F_Ri).

The admissible speed is the largest u <= v_max with |LTR_La(u)| <= target (bisection; 0
where the bank alone exceeds the target). Braking at ``decel`` from s to a point s_j
beyond it meets the admissible v_j there iff v(s)^2 <= v_j^2 + 2 decel (s_j - s): the
envelope is the minimum of that over the points ahead (the classic velocity profile of a
path, backward pass).
"""

from __future__ import annotations

import math

import numpy as np

from estimator import models as M

BISECTION_ITERATIONS = 18        # v_max / 2^18: < 0.1 mm/s


def steady_turn_ltr(bk, p, u, kappa, alpha):
    """|LTR_La| of the steady turn (:func:`estimator.models.steady_turn_ltr_la`; ``bk``
    ``math`` for floats, ``np`` for arrays)."""
    return abs(M.steady_turn_ltr_la(bk, p, u, kappa, alpha))


def admissible_speed(p, v_max: float, kappa: float, alpha: float, target: float,
                     iterations: int = BISECTION_ITERATIONS) -> float:
    """The largest speed [m/s] <= ``v_max`` whose steady turn keeps |LTR_La| <= ``target``
    (0: the bank alone is beyond it)."""
    if steady_turn_ltr(math, p, v_max, kappa, alpha) <= target:
        return v_max
    if steady_turn_ltr(math, p, 0.0, kappa, alpha) > target:
        return 0.0
    lo, hi = 0.0, v_max
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if steady_turn_ltr(math, p, mid, kappa, alpha) <= target else (lo, mid)
    return lo


def admissible_speeds(p, v_max: float, kappa, alpha: float, target: float, *,
                      bias: float = 0.0, rough: float = 0.0, softening_mps: float = 0.05,
                      iterations: int = BISECTION_ITERATIONS) -> np.ndarray:
    """:func:`admissible_speed` at every curvature of ``kappa`` at once (numpy), to the
    MPC's constraint where given: |LTR_La(u) + bias| <= target - rough u sqrt(u +
    softening) (its offset and its roughness tightening, :mod:`controllers.mpc.model`)."""
    kappa = np.asarray(kappa, dtype=float)

    def ok(u):
        return (np.abs(M.steady_turn_ltr_la(np, p, u, kappa, alpha) + bias)
                <= target - rough * u * np.sqrt(u + softening_mps))
    lo, hi = np.zeros_like(kappa), np.full_like(kappa, float(v_max))
    at_top = ok(hi)                  # as the scalar one: the top speed where it is safe
    if at_top.all():                 # (a straight: no bisection)
        return hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        safe = ok(mid)
        lo, hi = np.where(safe, mid, lo), np.where(safe, hi, mid)
    out = np.where(ok(hi), hi, lo)
    out[~ok(np.zeros_like(kappa))] = 0.0
    out[at_top] = float(v_max)
    return out


def braking_envelope(at_m, points_m, v_adm_mps, decel_mps2: float) -> np.ndarray:
    """The highest speed [m/s] at each distance ``at_m`` from which braking at
    ``decel_mps2`` meets the admissible speed ``v_adm_mps`` at every point ``points_m``
    beyond it (points behind a distance do not bind it)."""
    at = np.asarray(at_m, dtype=float)[:, None]
    s, v = np.asarray(points_m, dtype=float)[None, :], np.asarray(v_adm_mps, dtype=float)[None, :]
    reach = np.where(s >= at, np.sqrt(v * v + 2.0 * decel_mps2 * np.maximum(s - at, 0.0)),
                     np.inf)
    return reach.min(axis=1)
