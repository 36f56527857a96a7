"""The driver's line through a bend at a speed (decision 84, issue 16.4: "keep the path").

The speed profile (:mod:`controllers.speed_profile`) bounds a bend's speed by its steady
turn's load transfer; it does not ask whether the pure-pursuit driver, whose steering the
MPC keeps, can follow the bend at that speed. On a bend near the machine's minimum radius
he cannot above a speed that no steady turn shows: the steering (20 deg/s) reaches lock
late, the machine's yaw lags it (the tyres' slip), and with the steering at lock nothing
is left to take back the heading lost; he runs wide, and at the exit his pure pursuit
(look-ahead 4 m on a 3.6 m wheelbase) overshoots the line. Measured with the driver at a
constant speed cap (``gen_acc_s3_021``, an R 6 m bend onto a 16 deg side slope): 2.97 m/s
0.79 m off the line at most, 3.15 m/s 3.6 m, 3.3 m/s 5.5 m.

:func:`line_error_m` simulates that driver on the path: his pure pursuit
(``rollover_gym.envs.driver.PurePursuitDriver`` itself, on a copy), the steering rate
limited at ``steer_rate_radps`` towards his command every control period, and the seed's
bicycle model with each axle's side force within LINE_FRICTION x its load (decision 86,
``estimator.models.yaw_model_saturated``; the cornering stiffness split by the axle loads)
on the bank the MPC previews (the bank measured now, turned with the heading on a planar
slope, ``estimator.models.bank_after_yaw``), at a constant speed, from on the path a few
look-aheads before the bend to beyond its exit. Against the simulator with the driver
capped at a constant speed (the line's largest error, predicted from the measured state
1.5 s before the bend with the saturated tyres / the linear ones (decision 84's) / real;
a kinematic bicycle predicts 0.27 m at every speed on the first): ``gen_acc_s3_021``
2.97 m/s 1.01 / 0.47 / 0.79, 3.15 m/s 2.28 / 0.76 / 3.6, 3.3 m/s 4.02 / 1.40 / 5.5;
``gen_acc_s3_022`` 2.81 m/s 1.78 / 0.56 / 0.90, 3.2 m/s 3.23 / 0.66 / 2.6;
``acc_boom_raised_turn_cross25`` (no axle at its limit: the two models alike) 2.8 m/s
0.99 / 0.60 real, 3.21 m/s 1.16 / 1.00, 3.6 m/s 1.48 / 1.56. The linear tyres never slide,
so beyond the knee they under-predicted by 2.8-4.1 m; the saturated ones by 0.6-1.5 m, and
below it they are the cautious ones.

:func:`line_keeping_speed` is the highest speed (bisection) whose line stays within
``LINE_ERROR_M``; the MPC's profile takes it as a cap over the bend (``controllers.mpc.
speed_cap``).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from estimator import models as M
from estimator.prediction import yaw_substeps

from .speed_profile import bend_runs, exit_zone_m

try:                    # the line's loop in C (controllers/_profile.c); optional at install
    from . import _profile as _compiled
except ImportError:     # pragma: no cover - a build without a C compiler
    _compiled = None
if not hasattr(_compiled, "line_error"):    # (a build from before decision 84)
    _compiled = None

COMPILED_LINE = True     # False runs the Python loop of line_error_m, the reference

# the line's tyres' friction: each axle's side force within this x its load (decision 86:
# the linear tyres never slide, and beyond the knee the line under-predicted by metres, on
# gen_acc_s3_021 3.15 m/s 0.76 m against the simulator's 3.6). 0.5: dry grass, the lowest
# of the dry surfaces; on natural soil (0.6) the drive's share up a 32 % grade leaves about
# as much (sqrt(0.6^2 - 0.31^2) = 0.51)
LINE_FRICTION = 0.5
LINE_ERROR_M = 0.8           # the line's budget: the 1.0 m tramline less the model's ~0.2-0.3 m ...
SPEED_MARGIN_MPS = 0.25      # ... at this much above the speed (the machine overshoots its cap
#                              downhill; near the knee 0.2 m/s more is 1-3 m more off the line)
LINE_EXCESS_M = 0.15         # ... or the crawl's own line plus this, where that is larger
LINE_KEEPING_RANGE_M = (0.2, 3.0)   # the budgets accepted (0: off), the MPC's and the shield's
CRAWL_SPEED_MPS = 1.0        # the crawl whose line is the driver's own (pure pursuit cuts a
#                              bend near the minimum radius by 0.3-0.8 m at any speed)
LEAD_LOOKAHEADS = 3.0        # the simulation starts this many look-aheads before the bend ...
SCORED_LOOKAHEADS = 1.0      # ... and scores the error from this many before it on
EXIT_LOOKAHEADS = 2.0        # it ends this many exit zones beyond the bend's end
GRID_MPS = 0.5               # the speeds scanned downwards this far apart ...
BISECTIONS = 3               # ... then bisected within the cell: to 0.06 m/s
HOLE_RISE_M = 0.1            # slowing by a grid cell makes the line this much worse: a hole
TRAMLINE_M = 1.0             # ... and above it the best line kept if within the tramline
MERGE_GAP_M = 8.0            # bends closer than this are one manoeuvre (a lane change)
MIN_SPEED_MPS = 0.5          # the slowest speed searched (a crawl)


def path_heading(route, s_m: float) -> float:
    """The path's heading [rad] at arc length ``s_m`` (the chord over +-0.5 m)."""
    a, b = route.point_at(max(0.0, s_m - 0.5)), route.point_at(s_m + 0.5)
    return math.atan2(b[1] - a[1], b[0] - a[0])


def start_state(route, p, start_m: float, speed_mps: float) -> tuple[int, float, float,
                                                                      float, float]:
    """(the driver's nearest index, CoG x, y [m], heading [rad], yaw rate [rad/s]) on the
    path at arc length ``start_m``: its heading, the steady yaw rate u kappa."""
    idx = int(min(len(route.s) - 1, max(0, route.s.searchsorted(start_m))))
    psi = path_heading(route, start_m)
    xr, yr = (float(v) for v in route.point_at(start_m))
    return (idx, xr + p.L_r * math.cos(psi), yr + p.L_r * math.sin(psi), psi,
            float(speed_mps) * float(route.curvature_at(start_m)))


def line_error_m(driver, p, cornering_stiffness: float, start_m: float, scored_m: float,
                 end_m: float, speed_mps: float, bank_rad: tuple[float, float],
                 yaw_now_rad: float, steer_rate_radps: float, dt_s: float,
                 friction: float | None = None) -> float:
    """The largest lateral error [m] of the pure-pursuit ``driver``'s line (a copy; his
    path, look-ahead and machine) at a constant ``speed_mps`` from on the path at arc length
    ``start_m`` (:func:`start_state`, straight wheels), scored from ``scored_m`` until the
    rear axle passes ``end_m``. ``p``: the estimator's vehicle parameters;
    ``cornering_stiffness``: its C [N/rad], split by the axle loads; ``bank_rad``: (roll,
    pitch) of the ground now, at heading ``yaw_now_rad``; the driver's command every
    ``dt_s``, the bicycle in explicit Euler sub-steps (``estimator.prediction.
    yaw_substeps``) with each axle's side force within ``friction`` x its load
    (``estimator.models.yaw_model_saturated``; None: LINE_FRICTION). In C where the
    extension is built (``controllers/_profile.c``, the same numbers, tests/
    test_driver_line.py); ``COMPILED_LINE = False``: this loop."""
    return _simulate(driver, p, cornering_stiffness, start_m, scored_m, end_m, speed_mps,
                     bank_rad, yaw_now_rad, steer_rate_radps, dt_s, False, friction)[0]


def line_trace(driver, p, cornering_stiffness: float, start_m: float, end_m: float,
               speed_mps: float, bank_rad: tuple[float, float], yaw_now_rad: float,
               steer_rate_radps: float, dt_s: float, friction: float | None = None
               ) -> np.ndarray:
    """(control steps, 3): the line of :func:`line_error_m` as (the driver's arc length
    [m], the yaw rate [rad/s], the heading [rad]) at each of his commands."""
    return _simulate(driver, p, cornering_stiffness, start_m, end_m, end_m, speed_mps,
                     bank_rad, yaw_now_rad, steer_rate_radps, dt_s, True, friction)[1]


def _simulate(driver, p, cornering_stiffness, start_m, scored_m, end_m, speed_mps, bank_rad,
              yaw_now_rad, steer_rate_radps, dt_s, record: bool, friction):
    """(the line's largest error [m], its trace or None): :func:`line_error_m`'s loop."""
    mu = LINE_FRICTION if friction is None else float(friction)
    u = float(speed_mps)
    c_f, c_r = M.axle_stiffness(cornering_stiffness, p.L_f, p.L_r, "load")
    idx, x, y, psi, r = start_state(driver.path, p, start_m, u)
    n_sub = yaw_substeps(p, u, c_f, c_r, dt_s)       # the estimator's prediction's rule
    h, rate = dt_s / n_sub, steer_rate_radps * dt_s / n_sub
    n_max = int(math.ceil((end_m - start_m) / max(u * dt_s, 1e-3))) + 1
    if COMPILED_LINE and _compiled is not None:
        route, m = driver.path, driver.m
        args = (route.xy, route.s, idx, x, y, psi, r, u, n_max, n_sub, h, rate, scored_m, end_m,
                driver.window_m, driver.l_min, driver.k, m.wheelbase_m, m.steer_max_rad, c_f,
                c_r, p.m, p.L_f, p.L_r, p.I_z, bank_rad[0], bank_rad[1], yaw_now_rad, mu)
        if not record:
            return _compiled.line_error(*args), None
        rows = np.empty((n_max, 3))
        worst, n = _compiled.line_error(*args, rows)
        return worst, rows[:n]
    drv = copy.copy(driver)
    drv._idx = idx
    beta = steer = worst = 0.0
    rows = []
    for _ in range(n_max):
        xr, yr = x - p.L_r * math.cos(psi), y - p.L_r * math.sin(psi)
        cmd, s = drv.steer(xr, yr, psi, u)
        rows.append((s, r, psi))
        if s >= scored_m:
            worst = max(worst, abs(drv.path_errors(xr, yr, psi)[0]))
        if s >= end_m:
            break
        for _ in range(n_sub):
            steer += min(rate, max(-rate, cmd - steer))
            a_r = M.bank_after_yaw(math, bank_rad[0], bank_rad[1], psi - yaw_now_rad)[0]
            psi_dd, beta_d = M.yaw_model_saturated(math, u, r, beta, steer, c_f, c_r, p.m,
                                                   p.L_f, p.L_r, p.I_z, a_r, mu)
            x += u * math.cos(psi + beta) * h
            y += u * math.sin(psi + beta) * h
            psi += r * h
            r += psi_dd * h
            beta += beta_d * h
    return worst, (np.array(rows, dtype=float).reshape(-1, 3) if record else None)


def exit_zone(driver, speed_mps: float, steer_max_rad: float, steer_rate_radps: float) -> float:
    """Decision 70's exit zone [m] of the ``driver`` at ``speed_mps`` from full lock
    (``controllers.speed_profile.exit_zone_m``)."""
    return float(exit_zone_m(speed_mps, steer_max_rad, steer_rate_radps, driver.l_min,
                             driver.k))


def bend_span_m(driver, bend_start_m: float, bend_end_m: float, speed_mps: float,
                steer_max_rad: float, steer_rate_radps: float) -> tuple[float, float, float]:
    """(start, scored from, end) [m of arc length] of the line simulated for a bend (the
    end within the route: beyond it the driver steers for a line that is not there)."""
    look = driver.lookahead_m(speed_mps)
    zone = exit_zone(driver, speed_mps, steer_max_rad, steer_rate_radps)
    return (max(0.0, bend_start_m - LEAD_LOOKAHEADS * look),
            bend_start_m - SCORED_LOOKAHEADS * look,
            min(driver.path.length_m, bend_end_m + EXIT_LOOKAHEADS * zone))


def line_keeping_speed(driver, p, cornering_stiffness: float, bend_start_m: float,
                       bend_end_m: float, speed_hi_mps: float, bank_rad, yaw_now_rad: float,
                       steer_max_rad: float, steer_rate_radps: float, dt_s: float,
                       error_m: float = LINE_ERROR_M, excess_m: float = LINE_EXCESS_M) -> float:
    """The highest speed [m/s] <= ``speed_hi_mps`` at which the driver's line through the
    bend from ``bend_start_m`` to ``bend_end_m`` (arc length) stays within ``error_m``, or
    within the line at CRAWL_SPEED_MPS plus ``excess_m`` where that is more (the driver's
    own cut of a tight bend is not the speed's doing): :func:`line_error_m`, a bisection of
    BISECTIONS steps down to MIN_SPEED_MPS, which is returned where even that leaves the
    budget; ``speed_hi_mps`` where it keeps it."""
    def error(u: float, margin_mps: float = SPEED_MARGIN_MPS) -> float:
        u = u + margin_mps
        start, scored, end = bend_span_m(driver, bend_start_m, bend_end_m, u, steer_max_rad,
                                         steer_rate_radps)
        return line_error_m(driver, p, cornering_stiffness, start, scored, end, u, bank_rad,
                            yaw_now_rad, steer_rate_radps, dt_s)

    e_hi = error(speed_hi_mps) if speed_hi_mps > MIN_SPEED_MPS else 0.0
    if e_hi <= error_m:
        return float(speed_hi_mps)
    budget = max(error_m, error(min(CRAWL_SPEED_MPS, speed_hi_mps), 0.0) + excess_m)
    if e_hi <= budget:
        return float(speed_hi_mps)
    # the error is not monotonic in the speed: the pure pursuit through a lane change's arcs
    # resonates at 3-4 m/s (gen_acc_s1000_044, the driver at a constant cap: 3 m/s 1.7 m
    # off the line, 4 m/s 4.1 m, 5 m/s 0.91, 6 m/s 0.84). Scanned from the top: the first
    # grid speed within the budget, bisected; but where slowing makes the line worse (a
    # hole below a plateau) the plateau's best speed, if its line keeps the tramline
    hi, e_prev = float(speed_hi_mps), e_hi
    best_u, best_e = hi, e_hi
    lo = hi - GRID_MPS
    while lo > MIN_SPEED_MPS:
        e_lo = error(lo)
        if e_lo <= budget:
            break
        if e_lo > e_prev + HOLE_RISE_M and best_e <= TRAMLINE_M:
            return best_u
        if e_lo < best_e:
            best_u, best_e = lo, e_lo
        hi, lo, e_prev = lo, lo - GRID_MPS, e_lo
    if lo <= MIN_SPEED_MPS:
        return MIN_SPEED_MPS
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if error(mid) <= budget else (lo, mid)
    return lo


# the cornering coefficient of the line's tyres [1/rad per unit load]: the low end of the
# 4-8 of agricultural tyres (DESIGN §9; this simulator's soil and grass, asphalt 6): softer
# tyres lag more, so the line is the more cautious one. Not the estimator's online C: on
# gen_acc_s3_021 it read 0.97 m g (C_f + C_r = 1.9 m g against the tyres' 4 m g), and the
# line it gives leaves the tramline at every speed above a crawl.
LINE_CORNERING_COEFF = 4.0
REFRESH_STEPS = 20           # a bend ahead is searched again after this many calls (1 s)


def manoeuvres(route, bend_curvature: float, gap_m: float = MERGE_GAP_M):
    """The route's bends as (start, end) [m of arc length], those less than ``gap_m``
    apart merged (the line through a lane change's arcs is one: its second arc starts
    from where the first left the machine, not from on the path)."""
    out: list[list[float]] = []
    for a, b in bend_runs(route.curvature, bend_curvature):
        s0, s1 = float(route.s[a]), float(route.s[b - 1])
        if out and s0 - out[-1][1] < gap_m:
            out[-1][1] = s1
        else:
            out.append([s0, s1])
    return [tuple(x) for x in out]


class LineKeeping:
    """The line-keeping speed of each bend of the route, for the speed profile: searched
    (:func:`line_keeping_speed`) while the bend is ahead, every REFRESH_STEPS calls (the bank
    measured changes), kept once the machine is in its simulated span."""

    def __init__(self, error_m: float = LINE_ERROR_M, excess_m: float = LINE_EXCESS_M):
        self.error_m, self.excess_m = float(error_m), float(excess_m)
        self.reset()

    def reset(self) -> None:
        self._route, self._bends, self._found, self._calls = None, [], {}, 0

    def _route_bends(self, route, bend_curvature: float) -> list[tuple[float, float]]:
        if route is not self._route:
            self._route, self._found = route, {}
            self._bends = manoeuvres(route, bend_curvature)
        return self._bends

    def _bend_speed(self, env, p, c: float, i: int, b0: float, b1: float, now: float,
                    bank_rad, yaw_now_rad: float, speed_max_mps: float, dt_s: float) -> float:
        """Bend ``i``'s line-keeping speed: searched again every REFRESH_STEPS calls while
        the machine has not reached its simulated span, never raised (a cap that comes and
        goes brakes and accelerates), then kept."""
        m, found = env.driver.m, self._found.get(i)
        if found is not None and (now >= found[1] or self._calls - found[2] < REFRESH_STEPS):
            return found[0]
        u = line_keeping_speed(env.driver, p, c, b0, b1, speed_max_mps, bank_rad, yaw_now_rad,
                               m.steer_max_rad, m.steer_rate_radps, dt_s, self.error_m,
                               self.excess_m)
        start, _, _ = bend_span_m(env.driver, b0, b1, u, m.steer_max_rad, m.steer_rate_radps)
        u = u if found is None else min(u, found[0])
        self._found[i] = (u, start, self._calls)
        return u

    def bounded(self, env, p, at_m, v_adm, bank_rad, yaw_now_rad: float, speed_max_mps: float,
                bend_curvature: float, dt_s: float):
        """``v_adm`` (at the machine's distances ``at_m`` from now) at most each bend's
        line-keeping speed over its span: from SCORED_LOOKAHEADS look-aheads before the
        bend to decision 70's exit zone beyond it."""
        self._calls += 1
        m, now = env.driver.m, float(env.progress_m)
        at = now + np.asarray(at_m, dtype=float)
        out = np.array(v_adm, dtype=float)
        c = M.axle_cornering_stiffness(LINE_CORNERING_COEFF, p.m)
        for i, (b0, b1) in enumerate(self._route_bends(env.route, bend_curvature)):
            reach = EXIT_LOOKAHEADS * exit_zone(env.driver, speed_max_mps, m.steer_max_rad,
                                                m.steer_rate_radps)
            if b1 + reach < at[0] or b0 > at[-1]:
                continue                                # (not in the profile's reach)
            u = self._bend_speed(env, p, c, i, b0, b1, now, bank_rad, yaw_now_rad,
                                 speed_max_mps, dt_s)
            if u >= speed_max_mps:
                continue
            zone = exit_zone(env.driver, u, m.steer_max_rad, m.steer_rate_radps)
            span = ((at >= b0 - SCORED_LOOKAHEADS * env.driver.lookahead_m(u))
                    & (at <= b1 + zone))
            out[span] = np.minimum(out[span], u)
        return out
