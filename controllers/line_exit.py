"""A bend's exit at the speed whose driver's line keeps the constraint (decision 86, issue
16.4: "keep the path ... slow down early rather than swerve").

Decision 70 bounds the metres after a bend by the steady turn of a counter-steer of
``exit_correction`` x the curvature the steering reached in the bend (full lock after a
tight bend), over a zone computed at the speed the driver asks for; decision 83 does the
same for a bend already passed. Both are rules of thumb for a line the pure-pursuit driver
only drives at speed: he overshoots a tight bend and steers back. At a crawl he follows the
path, and the rule still assumed full lock: on ``gen_acc_s1000_045`` (an R 6 m bend off the
fall line of a 33 % slope onto the side slope, rest |LTR| 0.67 against the profile's 0.70)
the rule's full-lock counter-steer admits 1.0 m/s on the exit and held the MPC at ~1 m/s
for 12 s after the bend, while the driver's simulated line there (``controllers.
driver_line.line_trace``, its tyres saturating, decision 86) reads 0.67 at 1 m/s, 0.68 at
2 m/s, 0.69 at 2.5 m/s and 0.77 at 3 m/s.

:class:`LineExit` simulates that line through each bend of the route at constant speeds a
grid apart (decision 84's model: the driver's own pure pursuit, the steering's rate, the
seed's bicycle with saturating tyres on the bank previewed), and scores the steady turn of
the line's yaw rate (curvature r / u) on the bank at the line's heading, wherever the path
itself is not in a bend (the exits of every arc of a manoeuvre; the bends are the steered profile's), against
the profile's constraint (its target, bias and roughness term, :func:`controllers.
speed_profile.constraint_room`), each line at its speed + the line keeping's margin (the
machine overshoots its cap: ``driver_line.SPEED_MARGIN_MPS``). The exit's cap is the
highest speed below which every grid speed keeps it (the linear interpolation of the least
margin to the next), over the metres where the next grid speed breaks it; each line is
simulated again once REFRESH_STEPS calls old (the bank measured changes as the machine
turns), a share of them per call.
"""

from __future__ import annotations

import numpy as np

from estimator import models as M

from .driver_line import (LINE_CORNERING_COEFF, SPEED_MARGIN_MPS, bend_span_m, line_trace,
                          manoeuvres)
from .speed_profile import BEND_CURVATURE, admissible_speeds, constraint_room

GRID_MPS = 0.25              # the lines' speeds this far apart [m/s] ...
FIRST_SPEED_MPS = 0.5        # ... from this one (below it the line is the crawl's)
REFRESH_STEPS = 20           # each line simulated again after this many calls (1 s), at
#                              most a REFRESH_STEPS-th of a bend's lines per call
SPAN_PAD_M = 1.0             # the cap covers the violated metres and this much either side
POINT_STEP_M = 0.2           # the lines' points scored this far apart at least (the profile's
#                              points are 1 m apart; a line has one per command: 4 cm at a crawl)


class LineExit:
    """Each bend's exit speed for the MPC's speed profile (module docstring)."""

    def __init__(self, softening_mps: float, iterations: int,
                 margin_mps: float = SPEED_MARGIN_MPS):
        self.softening_mps, self.iterations = float(softening_mps), int(iterations)
        self.margin_mps = float(margin_mps)
        self.reset()

    def reset(self) -> None:
        self._route, self._bends, self._lines, self._calls = None, [], {}, 0

    def _route_bends(self, route) -> list[tuple[float, float]]:
        if route is not self._route:
            self._route, self._lines = route, {}
            self._bends = manoeuvres(route, BEND_CURVATURE)
        return self._bends

    def exit_line(self, env, p, b0: float, b1: float, u: float, bank_rad, yaw_now_rad: float,
                  dt_s: float) -> np.ndarray:
        """(points, 4): the line through the bend from ``b0`` to ``b1`` [m of arc length] at
        ``u`` [m/s] where the path is straight beyond the bend's start: (arc length [m], the
        line's curvature r / u [1/m], the bank at its heading [rad], the steady turn's LTR_La
        there, ``estimator.models.steady_turn_ltr_la``)."""
        m, route = env.driver.m, env.route
        start, _, end = bend_span_m(env.driver, b0, b1, u, m.steer_max_rad, m.steer_rate_radps)
        c = M.axle_cornering_stiffness(LINE_CORNERING_COEFF, p.m)
        rows = line_trace(env.driver, p, c, start, end, u, bank_rad, yaw_now_rad,
                          m.steer_rate_radps, dt_s)
        rows = rows[::max(1, int(POINT_STEP_M / (u * dt_s)))]
        s = rows[:, 0]
        straight = (s >= b0) & (np.abs(np.interp(s, route.s, route.curvature)) < BEND_CURVATURE)
        alpha = M.bank_after_yaw(np, bank_rad[0], bank_rad[1], rows[:, 2] - yaw_now_rad)[0]
        kappa = rows[:, 1] / u
        ltr = M.steady_turn_ltr_la(np, p, u, kappa, alpha)
        return np.column_stack((s, kappa, alpha, ltr))[straight]

    def grid_lines(self, env, p, i: int, b0: float, b1: float, bank_rad, yaw_now_rad: float,
                   speed_max_mps: float, dt_s: float):
        """(grid speeds u [m/s], each line's speed u + the margin, the lines' points stacked
        (:meth:`exit_line`), each line's first row, its size): bend ``i``'s lines at every
        grid speed to ``speed_max_mps``; each is simulated again once REFRESH_STEPS calls
        old, the oldest first, at most a REFRESH_STEPS-th of them per call."""
        u = np.arange(FIRST_SPEED_MPS, speed_max_mps + 1e-9, GRID_MPS)
        w = u + self.margin_mps             # (the machine overshoots its cap, as in the line's)
        lines, stamps, stack = self._lines.setdefault(
            i, ([None] * u.size, np.zeros(u.size, int), {}))
        age = self._calls - stamps
        stale = [k for k in np.argsort(-age, kind="stable") if age[k] >= REFRESH_STEPS]
        due = [k for k in range(u.size) if lines[k] is None]
        due += [k for k in stale if lines[k] is not None][:-(-u.size // REFRESH_STEPS)]
        for k in due:
            lines[k] = self.exit_line(env, p, b0, b1, float(w[k]), bank_rad, yaw_now_rad, dt_s)
            stamps[k] = self._calls
        if due or not stack:                # (stacked again only when a line changed)
            sizes = np.array([len(x) for x in lines], dtype=int)
            stack["pts"] = np.concatenate(lines) if sizes.sum() else np.zeros((0, 4))
            stack["first"] = np.concatenate(([0], np.cumsum(sizes)[:-1]))
            stack["sizes"] = sizes
        return u, w, stack["pts"], stack["first"], stack["sizes"]

    def exit_cap(self, env, p, i: int, b0: float, b1: float, bank_rad, yaw_now_rad: float,
                 speed_max_mps: float, dt_s: float, target: float, bias: float,
                 rough: float) -> tuple[float, float, float] | None:
        """(cap [m/s], from, to [m of arc length]) of bend ``i``'s exits, None where every
        grid speed to ``speed_max_mps`` keeps the constraint (all lines' margins in one
        numpy evaluation)."""
        u, w, pts, first, sizes = self.grid_lines(env, p, i, b0, b1, bank_rad, yaw_now_rad,
                                                  speed_max_mps, dt_s)
        room = constraint_room(np.repeat(w, sizes), pts[:, 3], target, bias, rough,
                               self.softening_mps)
        least = np.zeros(u.size)            # (a line with no straight point keeps it)
        has = sizes > 0
        if has.any():
            least[has] = np.minimum.reduceat(room, first[has])
        broken = np.flatnonzero(least < 0.0)
        if broken.size == 0:
            return None
        j = int(broken[0])
        seg = slice(first[j], first[j] + sizes[j])
        bad = room[seg] < 0.0
        line = pts[seg]
        if j == 0:                          # the first grid speed breaks it: the crawl's line
            cap = max(0.0, float(admissible_speeds(
                p, float(w[0]), line[bad, 1], line[bad, 2], target, bias=bias, rough=rough,
                softening_mps=self.softening_mps, iterations=self.iterations).min())
                - self.margin_mps)
        else:                               # the least margin interpolated to its zero
            kept = float(least[j - 1])
            cap = float(u[j - 1]) + GRID_MPS * kept / (kept - float(least[j]))
        return cap, float(line[bad, 0].min()) - SPAN_PAD_M, float(line[bad, 0].max()) + SPAN_PAD_M

    def bounded(self, env, p, at_m, v_adm, bank_rad, yaw_now_rad: float, speed_max_mps: float,
                dt_s: float, target: float, bias: float, rough: float) -> np.ndarray:
        """``v_adm`` (at the machine's distances ``at_m`` from now) at most each bend's exit
        cap over its metres, for the bends whose simulated span reaches the profile."""
        self._calls += 1
        m, now = env.driver.m, float(env.progress_m)
        at = now + np.asarray(at_m, dtype=float)
        out = np.array(v_adm, dtype=float)
        for i, (b0, b1) in enumerate(self._route_bends(env.route)):
            _, _, end = bend_span_m(env.driver, b0, b1, speed_max_mps, m.steer_max_rad,
                                    m.steer_rate_radps)
            if end < at[0] or b0 > at[-1]:
                continue                                # (not in the profile's reach)
            found = self.exit_cap(env, p, i, b0, b1, bank_rad, yaw_now_rad, speed_max_mps,
                                  dt_s, target, bias, rough)
            if found is not None:
                cap, lo, hi = found
                span = (at >= lo) & (at <= hi)
                out[span] = np.minimum(out[span], cap)
        return out
