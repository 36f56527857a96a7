"""What the machine's controller knows of the plan ahead (the env's previews): the path's
curvature and the driver's speed plan at distances along the path, the route's curvature
for the estimator's ``inputs="preview"``, and the driver's boom plan. A mixin of
:class:`~rollover_gym.envs.env.SprayerRolloverEnv` (it reads the env's progress ``_s``,
route, scenario, driver and last measurement)."""

from __future__ import annotations

import math

import numpy as np

from estimator.prediction import PREVIEW_STEP_M

# the route's curvature from half the driver's look-ahead on (he steers before a bend); lead
# on the road accidents 0.9 s at 0, 1.6 at 0.5, 2.0 at 1.0; no campaign false alarm at 0.5
PREVIEW_ANTICIPATION = 0.5


class PlanPreview:
    """The env's previews of the plan ahead (module docstring)."""

    @property
    def progress_m(self) -> float:
        """The machine's progress along the route [m of arc length] (the previews' origin)."""
        return self._s

    def path_preview(self, ahead_m) -> tuple[np.ndarray, np.ndarray]:
        """The planned path ahead of the machine: (curvature [1/m], + = left; the driver's
        speed intent [m/s]) at the distances ``ahead_m`` [m] beyond the current progress.
        This is the guidance line and speed plan a real machine's controller knows."""
        s = self._s + np.asarray(ahead_m, dtype=float)
        kappa = self.route.curvature_at(np.clip(s, 0.0, self.route.length_m))
        speed = self.scenario.speed_at(s)
        return kappa, speed

    def _curvature_ahead(self):
        """The curvature [1/m] every metre, an (n,) array, for ``estimator.inputs="preview"``
        (horizon; None otherwise): the route's from half the driver's look-ahead on
        (``preview_filter="anticipate"``), or the curvature a pure-pursuit driver steers on
        it (``"pure_pursuit"``, :func:`pure_pursuit_curvature`)."""
        if self.estimator.inputs != "preview":
            return None
        n = int(math.ceil(self.actions.speed_max_mps * self._horizon / PREVIEW_STEP_M)) + 2
        look_m = self.driver.lookahead_m(self._meas["speed_mps"])
        if self.cfg.estimator.preview_filter == "pure_pursuit":
            return np.asarray(pure_pursuit_curvature(self.route, self._s, n, look_m))
        early_m = PREVIEW_ANTICIPATION * look_m
        s = np.clip(self._s + early_m + np.arange(n) * PREVIEW_STEP_M, 0.0, self.route.length_m)
        return self.route.curvature_at(s)       # an array (path_preview adds the speed plan)

    def boom_preview(self, ahead_s, ahead_m=None) -> np.ndarray:
        """The driver's boom-height plan [m] at ``ahead_s`` [s] from now; a schedule by
        path position reads it ``ahead_m`` [m] along the path (default: at the measured
        speed, at least 0.5 m/s, as the MPC previews the path)."""
        if ahead_m is None:
            ahead_m = max(float(self._meas["speed_mps"]), 0.5) * np.asarray(ahead_s, float)
        sc, t0, s0 = self.scenario, self.sim.t_s, self._s
        return np.array([sc.boom_at(t0 + float(t), s0 + float(d))
                         for t, d in zip(ahead_s, ahead_m)])


PURE_PURSUIT_GRID_M = 0.25      # [m] the route's curvature is sampled this fine for the filter


def pure_pursuit_curvature(route, s0_m: float, n: int, lookahead_m: float) -> np.ndarray:
    """The curvature a pure-pursuit driver with look-ahead l steers at s0 + i metres
    (i = 0 .. n-1) on a route of curvature kappa(s): near the path, the look-ahead point's
    lateral offset from the tangent is y(l) = int_0^l (l - x) kappa(s + x) dx, and pure
    pursuit steers 2 y / l^2 (Coulter 1992), so

        kappa_pp(s) = (2 / l^2) int_0^l (l - x) kappa(s + x) dx,

    a triangular average of the curvature ahead (weights summing to 1, centroid l/3 ahead):
    it turns in before a bend and cuts a short one (a lane change's 23 deg arcs of R 6 m).
    Trapezoidal rule on a PURE_PURSUIT_GRID_M grid; the route's end curvature held beyond
    it."""
    ell = max(float(lookahead_m), PURE_PURSUIT_GRID_M)
    h = ell / max(1, math.ceil(ell / PURE_PURSUIT_GRID_M))
    x = np.arange(0.0, ell + 0.5 * h, h)                        # 0 .. l
    w = (ell - x) * h
    w[0] *= 0.5                                                 # trapezoid ends (w[-1] = 0)
    w /= w.sum()
    s = s0_m + np.arange(n) * PREVIEW_STEP_M
    grid = np.clip(s[:, None] + x[None, :], 0.0, route.length_m)
    return route.curvature_at(grid) @ w
