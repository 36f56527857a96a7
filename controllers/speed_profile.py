"""The speed the path ahead allows, and the braking envelope to it (issue 16.4: "slow down
early rather than swerve"). Shared by the speed limiter (one point) and the MPC's speed
profile (the path ahead, ``MPCController(speed_profile=...)``).

Steady-state load transfer at speed u on curvature kappa and bank alpha_r, from the
estimator's quasi-static roll model (``estimator.models``, seed §2.1 with phi_dd = phi_d = 0):

    psi_d = u kappa,  forcing = u psi_d cos(alpha_r) + g sin(alpha_r),
    phi = roll_static_phi(forcing, ...),  LTR_La(u) = (F_Le - F_Ri) / (F_Le + F_Ri).

The admissible speed is the largest u <= v_max below which every speed keeps |LTR_La(u)| <=
target (a scan upwards, then a bisection in the first cell that breaks it; 0 where the bank
alone exceeds the target). Braking at ``decel`` from s to a point s_j
beyond it meets the admissible v_j there iff v(s)^2 <= v_j^2 + 2 decel (s_j - s): the
envelope is the minimum of that over the points ahead (the classic velocity profile of a
path, backward pass).

The curvature a machine drives is not the path's where its steering cannot follow it: the
steering moves at most ``rate`` [rad/s], i.e. rate / u per metre at speed u, so a short arc
(a lane change's 3 m arcs at R 6 m) is driven at a fraction of its curvature at speed and
never reaches its steady turn. :func:`steered_admissible_speeds` takes the steady turn of
the curvature the rate-limited steering reaches (:func:`reachable_steering`) at each speed
of a grid, from the steering now: at a low speed it is the path's, at speed less. Only a
bend the steering never reaches at that speed (a run of points with |kappa| >= 0.01 1/m,
either sign, where the steering stays more than 0.02 rad short of the bend's largest demand) is
relaxed so, and never below the path's own steady turn: a bend whose curvature the steering
reaches keeps the path's steady turn at every point (relaxing a long bend's entry, where the
steering has not yet turned in, let the plan enter a U-turn 0.4 m/s faster, brake in it and
swerve off the tramline, ``acc_field_uturn_transport_speed``; holding each bend to its
slowest point instead slowed the turns on slopes, whose bank changes along them, until two
accidents ran out of time).
"""

from __future__ import annotations

import math

import numpy as np

from estimator import models as M
from rollover_gym.envs.driver import LOOKAHEAD_MIN_M, LOOKAHEAD_TIME_S

try:                    # the steered profile in C (controllers/_profile.c); optional at install
    from . import _profile as _compiled
except ImportError:     # pragma: no cover - a build without a C compiler
    _compiled = None

# :func:`steered_admissible_speeds` in C where the extension is built (the same speeds to
# ~1e-15, tests/test_profile_c.py; ~2 ms less per MPC step, docs/benchmarks.md); False runs
# the numpy function below, the reference
COMPILED_PROFILE = True

BISECTION_ITERATIONS = 18        # within a grid cell: 0.25 / 2^18 m/s
STEERED_GRID_MPS = 0.25          # the speed scan's grid [m/s] (the admissible speeds)


def steady_turn_ltr(bk, p, u, kappa, alpha):
    """|LTR_La| of the steady turn (:func:`estimator.models.steady_turn_ltr_la`; ``bk``
    ``math`` for floats, ``np`` for arrays)."""
    return abs(M.steady_turn_ltr_la(bk, p, u, kappa, alpha))


def admissible_speed(p, v_max: float, kappa: float, alpha: float, target: float,
                     iterations: int = BISECTION_ITERATIONS, *, rough: float = 0.0,
                     softening_mps: float = 0.05) -> float:
    """The largest speed [m/s] <= ``v_max`` below which every speed's steady turn keeps
    |LTR_La| <= ``target`` (0: the bank alone is beyond it): :func:`admissible_speeds` at
    one curvature, the same scan and bisection on floats (``math``: one steady turn costs
    ~4 us against ~140 us on a one-element numpy array; the speed limiter and the speed
    shield call it every control step). Equal to the numpy one (bit for bit on the
    development machine, ``tests/test_speed_profile.py``); ``rough`` its roughness
    tightening."""
    kappa, alpha, target, rough = float(kappa), float(alpha), float(target), float(rough)

    def kept(u):
        return constraint_margin(p, u, kappa, alpha, target, 0.0, rough, softening_mps,
                                 bk=math) >= 0.0
    grid = _speed_grid(v_max, None).tolist()
    last = -1
    while last + 1 < len(grid) and kept(grid[last + 1]):
        last += 1
    if last < 0:
        return 0.0
    if last == len(grid) - 1:
        return float(v_max)
    lo, hi = grid[last], grid[last + 1]
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if kept(mid):
            lo = mid
        else:
            hi = mid
    return hi if kept(hi) else lo


def admissible_speeds(p, v_max: float, kappa, alpha, target: float, *,
                      bias: float = 0.0, rough: float = 0.0, softening_mps: float = 0.05,
                      iterations: int = BISECTION_ITERATIONS,
                      grid_mps: float | None = None) -> np.ndarray:
    """:func:`admissible_speed` at every curvature of ``kappa`` at once (numpy), to the
    MPC's constraint where given: |LTR_La(u) + bias| <= target - rough u sqrt(u +
    softening) (its offset and its roughness tightening, :mod:`controllers.mpc.model`).

    The steady turn's |LTR| is not monotone in u beyond the machine's static roll capacity
    (the quasi-static roll has no root there, :func:`estimator.models.roll_static_phi`:
    a 6 m bend on a 25 % bank reads 0.70 at 6.2 m/s, 0.20 at 6.5 and 0.52 at 7), so a
    bisection over [0, v_max] can land beyond a speed that tips (before 2026-12-23 it
    returned v_max where the top speed read safe). The speeds are scanned upwards on a grid
    (``grid_mps`` apart, :data:`STEERED_GRID_MPS`) to the first that breaks the constraint,
    and bisected ``iterations`` times within that cell."""
    kappa = np.asarray(kappa, dtype=float)
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), kappa.shape)

    def margin(u):
        return constraint_margin(p, u, kappa, alpha, target, bias, rough, softening_mps)
    u = _speed_grid(v_max, grid_mps)
    last, n_grid = _last_kept(margin(u[:, None])), u.size
    lo = u[np.maximum(last, 0)]
    hi = u[np.minimum(last + 1, n_grid - 1)]
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        safe = margin(mid) >= 0.0
        lo, hi = np.where(safe, mid, lo), np.where(safe, hi, mid)
    out = np.where(margin(hi) >= 0.0, hi, lo)
    out[last == n_grid - 1] = float(v_max)
    out[last < 0] = 0.0
    return out


def constraint_margin(p, u, kappa, alpha, target: float, bias: float, rough: float,
                      softening_mps: float, bk=np):
    """The steady turn's room below the MPC's constraint (numpy, broadcast; ``bk=math``
    floats): target - rough u sqrt(u + softening) - |LTR_La(u) + bias|; >= 0 keeps it."""
    return constraint_room(u, M.steady_turn_ltr_la(bk, p, u, kappa, alpha), target, bias,
                           rough, softening_mps, bk)


def constraint_room(u, ltr_la, target: float, bias: float, rough: float,
                    softening_mps: float, bk=np):
    """:func:`constraint_margin` of a steady turn whose LTR_La at ``u`` is ``ltr_la``."""
    return target - rough * u * bk.sqrt(u + softening_mps) - abs(ltr_la + bias)


def _speed_grid(v_max: float, grid_mps: float | None) -> np.ndarray:
    """The scan's speeds [m/s]: 0 to ``v_max``, at most ``grid_mps`` apart."""
    step = STEERED_GRID_MPS if grid_mps is None else grid_mps
    return np.linspace(0.0, float(v_max), max(2, int(math.ceil(v_max / step)) + 1))


def _last_kept(margin: np.ndarray) -> np.ndarray:
    """Per column of a (grid speeds x points) ``margin``: the index of the highest grid
    speed at and below which every one keeps the constraint (margin >= 0; -1: not u = 0)."""
    return np.logical_and.accumulate(margin >= 0.0, axis=0).sum(axis=0) - 1


def braking_envelope(at_m, points_m, v_adm_mps, decel_mps2: float) -> np.ndarray:
    """The highest speed [m/s] at each distance ``at_m`` from which braking at
    ``decel_mps2`` meets the admissible speed ``v_adm_mps`` at every point ``points_m``
    beyond it (points behind a distance do not bind it)."""
    at = np.asarray(at_m, dtype=float)[:, None]
    s, v = np.asarray(points_m, dtype=float)[None, :], np.asarray(v_adm_mps, dtype=float)[None, :]
    reach = np.where(s >= at, np.sqrt(v * v + 2.0 * decel_mps2 * np.maximum(s - at, 0.0)),
                     np.inf)
    return reach.min(axis=1)


BEND_CURVATURE = 0.01            # a bend: contiguous points with |kappa| >= this [1/m] (R 100 m)
REACHED_RAD = 0.02               # the steering reaches a bend within this of its demand [rad]


def reachable_steering(demand_rad, steer0_rad: float, speeds_mps, step_m: float,
                       rate_radps: float) -> np.ndarray:
    """The steering angle [rad] at each point of ``demand_rad`` (every ``step_m`` [m] from
    the machine) when the steering follows the demand from ``steer0_rad`` at most
    ``rate_radps`` fast, i.e. rate x step / u per point at each speed u of ``speeds_mps``
    (rows; u = 0 reaches the demand at once). Point 0 is the machine: its steering now."""
    demand = np.asarray(demand_rad, dtype=float)
    speeds = np.asarray(speeds_mps, dtype=float)
    with np.errstate(divide="ignore"):
        reach = np.where(speeds > 0.0, rate_radps * step_m / np.maximum(speeds, 1e-12), np.inf)
    out = np.empty((speeds.size, demand.size))
    d = np.full(speeds.size, float(steer0_rad))
    out[:, 0] = d
    for j in range(1, demand.size):
        d = d + np.clip(demand[j] - d, -reach, reach)
        out[:, j] = d
    return out


def bend_runs(kappa, bend_curvature: float = BEND_CURVATURE) -> list[tuple[int, int]]:
    """The bends of ``kappa``: (start, stop) index pairs of the runs of |kappa| >=
    ``bend_curvature`` (stop exclusive)."""
    in_bend = np.abs(np.asarray(kappa, dtype=float)) >= bend_curvature
    edges = np.flatnonzero(np.diff(np.r_[0, in_bend.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def unreached_bends(kappa, steer_rad, demand_rad, bend_curvature: float = BEND_CURVATURE,
                    reached_rad: float = REACHED_RAD) -> np.ndarray:
    """(rows of ``steer_rad`` x points) True at the points of a bend (a run of |kappa| >=
    ``bend_curvature``) in which that row's steering never comes within ``reached_rad`` of
    the bend's largest demand |atan(L kappa)| (a sign change passes the demand at 0: that
    is not reaching the bend)."""
    demand = np.abs(np.asarray(demand_rad, dtype=float))
    out = np.zeros(steer_rad.shape, dtype=bool)
    for start, stop in bend_runs(kappa, bend_curvature):
        peak = np.abs(steer_rad[:, start:stop]).max(axis=1, keepdims=True)
        out[:, start:stop] = peak < demand[start:stop].max() - reached_rad
    return out


def exit_zone_m(speeds_mps, peak_rad, rate_radps: float, lookahead_min_m: float,
                lookahead_time_s: float):
    """The metres beyond a bend's end that the driver's correction covers at speed u
    (decision 70): his look-ahead max(l_min, k u) plus the steering's unwinding from the
    bend's ``peak_rad``, u x peak / rate."""
    speeds = np.asarray(speeds_mps, dtype=float)
    return np.maximum(lookahead_min_m, lookahead_time_s * speeds) + speeds * peak_rad / rate_radps


def passed_bend_counter_curvature(kappa_behind, steer_rad: float, speed_mps: float,
                                  n_points: int, step_m: float, *, wheelbase_m: float,
                                  steer_max_rad: float, rate_radps: float, share: float,
                                  lookahead: tuple[float, float],
                                  bend_curvature: float = BEND_CURVATURE) -> np.ndarray:
    """(``n_points``,) the correction after a bend whose end lies *behind* the profile's
    first point (decision 83): :func:`exit_counter_curvature` sees a bend's exit only while
    the bend is in the profile, so its zone vanished as the profile's first point passed
    the bend's end, just when the machine reached the exit at speed with its steering still
    unwinding (`gen_acc_s3_022`: an R 6 m bend onto a 16 deg side slope, the exit's speed
    caps 3.9 m/s, then 7.0 m/s from the bend's end on; the machine at 4.8 m/s, the driver's
    counter-steer beyond the constraint, 3.7 m off the line). ``kappa_behind``: the path's
    curvature at the points ``step_m`` apart behind the first (the last one ``step_m``
    behind it). The last bend in it (a run of |kappa| >= ``bend_curvature``) gives the
    counter-steer of ``share`` x tan(peak) / L, opposite to the bend, peak the larger of
    the steering now and the bend's demand atan(L max |kappa|) (within ``steer_max_rad``),
    over what is left of its zone :func:`exit_zone_m` at ``speed_mps`` beyond its end;
    zeros elsewhere and where no bend's zone reaches the first point."""
    out = np.zeros(n_points)
    k = np.asarray(kappa_behind, dtype=float)
    in_bend = np.flatnonzero(np.abs(k) >= bend_curvature)
    if share <= 0.0 or in_bend.size == 0:
        return out
    last = first = int(in_bend[-1])
    while first > 0 and abs(k[first - 1]) >= bend_curvature:
        first -= 1
    demand = min(steer_max_rad, math.atan(wheelbase_m * float(np.abs(k[first:last + 1]).max())))
    peak = max(abs(float(steer_rad)), demand)
    end_m = (last + 1 - k.size) * step_m            # the bend's end from the first point (<= 0)
    zone_m = float(exit_zone_m(float(speed_mps), peak, rate_radps, *lookahead))
    n = min(n_points, int(math.ceil((end_m + zone_m) / step_m)))
    if n > 0:
        out[:n] = -np.sign(k[last]) * share * math.tan(peak) / wheelbase_m
    return out


def exit_counter_curvature(kappa, steer_rad, speeds_mps, step_m: float, wheelbase_m: float,
                           rate_radps: float, share: float, lookahead_min_m: float,
                           lookahead_time_s: float,
                           bend_curvature: float = BEND_CURVATURE) -> np.ndarray:
    """(rows of ``steer_rad`` x points) the driver's correction after each bend: a
    counter-steer of ``share`` x the curvature that row's steering reached in the bend, of
    the opposite sign, over the points beyond the bend's end that the steering's unwinding
    (u x peak / rate) and his look-ahead (max(l_min, k u)) cover; 0 elsewhere. Where the
    bend's inside is downhill its own load transfer offsets the bank's, and the
    correction at its exit adds to it (the 90 deg turns onto a side slope, docs/
    controllers.md "The exit's correction")."""
    kappa = np.asarray(kappa, dtype=float)
    speeds = np.asarray(speeds_mps, dtype=float)
    out = np.zeros(steer_rad.shape)
    n = kappa.size
    cols = np.arange(n)[None, :]
    for start, stop in bend_runs(kappa, bend_curvature):
        if stop >= n:                                   # its end beyond the profile
            continue
        sign = np.sign(kappa[start + int(np.argmax(np.abs(kappa[start:stop])))])
        peak = np.abs(steer_rad[:, start:stop]).max(axis=1)
        reach_m = exit_zone_m(speeds, peak, rate_radps, lookahead_min_m, lookahead_time_s)
        zone = (cols >= stop) & (cols < stop + np.ceil(reach_m / step_m)[:, None])
        k_c = -sign * share * np.tan(peak) / wheelbase_m
        out = np.where(zone & (np.abs(k_c)[:, None] > np.abs(out)), k_c[:, None], out)
    return out


def steered_admissible_speeds(p, v_max: float, kappa, alpha, target: float, *, steer0_rad: float,
                              step_m: float, wheelbase_m: float, steer_max_rad: float,
                              rate_radps: float, bias: float = 0.0, rough: float = 0.0,
                              softening_mps: float = 0.05,
                              grid_mps: float | None = None, counter_steer: float = 0.0,
                              lookahead: tuple[float, float] = (LOOKAHEAD_MIN_M,
                                                                LOOKAHEAD_TIME_S)) -> np.ndarray:
    """The largest speed [m/s] <= ``v_max`` at each point of the path's curvature ``kappa``
    (every ``step_m`` from the machine; point 0 the sharper of it and the steering now) that
    keeps the constraint of :func:`admissible_speeds` in the steady turn on the path's
    curvature, or, in a bend the steering does not reach at that speed
    (:func:`unreached_bends`), on the curvature it reaches there (:func:`reachable_steering`
    of atan(L kappa)) where that allows more. The highest speed of a grid (``grid_mps``
    apart) below which every grid speed keeps it, then the margin's linear interpolation to
    the next (the steady turn's |LTR| is convex in u: the chord crosses the target below
    it, on the safe side). ``counter_steer`` > 0: also the steady turn of the correction
    after each bend (:func:`exit_counter_curvature`, ``lookahead`` the driver's (l_min [m],
    k [s]))."""
    kappa = np.asarray(kappa, dtype=float)
    if COMPILED_PROFILE and _compiled is not None:
        return _steered_compiled(p, v_max, kappa, alpha, target, steer0_rad, step_m,
                                 wheelbase_m, steer_max_rad, rate_radps, bias, rough,
                                 softening_mps, grid_mps, counter_steer, lookahead)
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), kappa.shape)[None, :]
    u = _speed_grid(v_max, grid_mps)[:, None]
    n_grid = u.shape[0]
    demand = np.clip(np.arctan(wheelbase_m * kappa), -steer_max_rad, steer_max_rad)
    steer = reachable_steering(demand, steer0_rad, u[:, 0], step_m, rate_radps)
    k_path = kappa.copy()
    k_path[0] = max(float(kappa[0]), math.tan(steer0_rad) / wheelbase_m, key=abs)
    k_drv = np.tan(steer) / wheelbase_m
    k_drv[:, 0] = k_path[0]
    margin = constraint_margin(p, u, k_path[None, :], alpha, target, bias, rough, softening_mps)
    unreached = unreached_bends(kappa, steer, demand)
    if unreached.any():                     # (a straight or a long bend: nothing to relax)
        relaxed = constraint_margin(p, u, k_drv, alpha, target, bias, rough, softening_mps)
        margin = np.where(unreached, np.maximum(margin, relaxed), margin)
    if counter_steer > 0.0:
        k_c = exit_counter_curvature(kappa, steer, u[:, 0], step_m, wheelbase_m, rate_radps,
                                     counter_steer, *lookahead)
        if k_c.any():
            margin = np.where(k_c != 0.0, np.minimum(margin, constraint_margin(
                p, u, k_c, alpha, target, bias, rough, softening_mps)), margin)
    last = _last_kept(margin)                           # the last grid speed kept (-1: none)
    lo, hi, cols = np.maximum(last, 0), np.minimum(last + 1, n_grid - 1), np.arange(kappa.size)
    m0, m1 = margin[lo, cols], margin[hi, cols]
    drop = m0 - m1
    share = np.clip(np.where(drop > 0.0, m0 / np.where(drop > 0.0, drop, 1.0), 0.0), 0.0, 1.0)
    out = u[lo, 0] + share * (u[hi, 0] - u[lo, 0])
    out[last == n_grid - 1] = float(v_max)
    out[last < 0] = 0.0
    return out


def _steered_compiled(p, v_max, kappa, alpha, target, steer0_rad, step_m, wheelbase_m,
                      steer_max_rad, rate_radps, bias, rough, softening_mps, grid_mps,
                      counter_steer, lookahead) -> np.ndarray:
    """:func:`steered_admissible_speeds` by the C extension (the same steps)."""
    kappa = np.ascontiguousarray(kappa, dtype=float)
    alpha = np.ascontiguousarray(np.broadcast_to(np.asarray(alpha, dtype=float), kappa.shape))
    out = np.empty_like(kappa)
    _compiled.steered_speeds(
        _speed_grid(v_max, grid_mps), kappa, alpha, out, float(v_max), float(target),
        float(steer0_rad), float(step_m), float(wheelbase_m), float(steer_max_rad),
        float(rate_radps), float(bias), float(rough), float(softening_mps), float(counter_steer),
        float(lookahead[0]), float(lookahead[1]), BEND_CURVATURE, REACHED_RAD,
        p.H, p.m, p.k_r, p.b_r, p.I_x, p.I_y, p.I_z, p.T_l, p.T_r)
    return out
