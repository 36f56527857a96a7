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

    def path_preview(self, ahead_m) -> tuple[np.ndarray, np.ndarray]:
        """The planned path ahead of the machine: (curvature [1/m], + = left; the driver's
        speed intent [m/s]) at the distances ``ahead_m`` [m] beyond the current progress.
        This is the guidance line and speed plan a real machine's controller knows."""
        s = self._s + np.asarray(ahead_m, dtype=float)
        kappa = self.route.curvature_at(np.clip(s, 0.0, self.route.length_m))
        speed = self.scenario.speed_at(s)
        return kappa, speed

    def _curvature_ahead(self) -> tuple | None:
        """The route's curvature every metre for ``estimator.inputs="preview"`` (horizon)."""
        if self.estimator.inputs != "preview":
            return None
        n = int(math.ceil(self.actions.speed_max_mps * self._horizon / PREVIEW_STEP_M)) + 2
        early_m = PREVIEW_ANTICIPATION * self.driver.lookahead_m(self._meas["speed_mps"])
        s = np.clip(self._s + early_m + np.arange(n) * PREVIEW_STEP_M, 0.0, self.route.length_m)
        return tuple(self.route.curvature_at(s))       # (path_preview adds the speed plan)

    def boom_preview(self, ahead_s, ahead_m=None) -> np.ndarray:
        """The driver's boom-height plan [m] at ``ahead_s`` [s] from now; a schedule by
        path position reads it ``ahead_m`` [m] along the path (default: at the measured
        speed, at least 0.5 m/s, as the MPC previews the path)."""
        if ahead_m is None:
            ahead_m = max(float(self._meas["speed_mps"]), 0.5) * np.asarray(ahead_s, float)
        sc, t0, s0 = self.scenario, self.sim.t_s, self._s
        return np.array([sc.boom_at(t0 + float(t), s0 + float(d))
                         for t, d in zip(ahead_s, ahead_m)])
