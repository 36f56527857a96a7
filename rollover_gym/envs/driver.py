"""The pure-pursuit driver: the "no preventer" human model.

The driver follows the scenario's route with its speed profile and does not slow down for
danger.
"""

from __future__ import annotations

import math

from ..params import MachineParams
from ..scenarios.route import Path

MIN_WINDOW_M = 5.0     # the least arc length the nearest path point may advance per call
LOOKAHEAD_MIN_M = 4.0  # the look-ahead's floor l_min [m]
LOOKAHEAD_TIME_S = 1.2  # ... and its time k [s]: l_d = max(l_min, k |v|)


class PurePursuitDriver:
    """Pure pursuit (Coulter 1992): delta = atan(2 L sin(alpha) / l_d), l_d = max(l_min, k v)."""

    def __init__(self, machine: MachineParams, path: Path,
                 lookahead_min_m: float = LOOKAHEAD_MIN_M,
                 lookahead_time_s: float = LOOKAHEAD_TIME_S, ctrl_dt_s: float = 0.05):
        self.m = machine
        self.path = path
        self.l_min = lookahead_min_m
        self.k = lookahead_time_s
        # how far along the path the nearest point may move in one call: twice what the
        # machine can drive in a control period, at least 5 m (issue 16: a 100 m window
        # jumped to the next lap of a spiral whose laps pass 0.4 m apart)
        self.window_m = max(MIN_WINDOW_M, 2.0 * machine.speed_max_mps * ctrl_dt_s)
        self._idx = 0

    def reset(self) -> None:
        self._idx = 0

    def lookahead_m(self, speed_mps: float) -> float:
        """The look-ahead distance l_d = max(l_min, k |v|) [m]."""
        return max(self.l_min, self.k * abs(speed_mps))

    def steer(self, x: float, y: float, yaw: float, speed_mps: float) -> tuple[float, float]:
        """(steering angle [rad], arc length progress [m]) for the rear-axle pose."""
        self._idx = self.path.nearest(x, y, self._idx, ahead_m=self.window_m)
        s = float(self.path.s[self._idx])
        ld = self.lookahead_m(speed_mps)
        tx, ty = self.path.point_at(s + ld)
        alpha = math.atan2(ty - y, tx - x) - yaw
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        d = math.hypot(tx - x, ty - y)
        delta = math.atan2(2.0 * self.m.wheelbase_m * math.sin(alpha), max(d, 1e-3))
        lim = self.m.steer_max_rad
        return min(lim, max(-lim, delta)), s

    def path_errors(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(lateral error [m], left of the path > 0; heading error [rad]) of the rear-axle
        pose against the path segment at the driver's last nearest point."""
        xy = self.path.xy
        j = min(self._idx + 1, len(xy) - 1)
        i0 = max(0, j - 1)
        tx, ty = xy[j] - xy[i0]
        heading = math.atan2(ty, tx)
        dx, dy = x - xy[i0][0], y - xy[i0][1]
        e_lat = -math.sin(heading) * dx + math.cos(heading) * dy
        e_head = math.atan2(math.sin(yaw - heading), math.cos(yaw - heading))
        return e_lat, e_head
