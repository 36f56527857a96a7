"""The MPC's inputs made finite: every non-finite observation or info value replaced by its
last finite one, counted in ``stats()["sanitised_steps"]`` (a sensor dropout must not
reach CasADi); and the centre of gravity's slope with the boom height (``cog_height_slope``)."""

from __future__ import annotations

import numpy as np


class SanitiseMixin:
    """``_sanitise`` of :class:`~controllers.mpc.controller.MPCController` (needs
    ``self._last_good`` (dict) and ``self.sanitised_steps``)."""

    _INFO_KEYS = ("ltr_la", "ltr_lo", "driver_action")

    def _remember(self, obs, info) -> None:
        """Keep the last finite value of every input the MPC reads."""
        obs = np.asarray(obs, dtype=float)
        if "obs" not in self._last_good:
            self._last_good["obs"] = np.where(np.isfinite(obs), obs, 0.0)
        good = self._last_good["obs"]
        ok = np.isfinite(obs)
        good[ok] = obs[ok]
        for k in self._INFO_KEYS:
            v = np.asarray(info.get(k, np.nan), dtype=float)
            if np.all(np.isfinite(v)):
                self._last_good[k] = v

    def _sanitise(self, obs, info):
        """obs and info with every non-finite input replaced by its last finite value."""
        obs = np.asarray(obs, dtype=float)
        bad = not np.all(np.isfinite(obs))
        self._remember(obs, info)
        clean = dict(info)
        for k in self._INFO_KEYS:
            v = np.asarray(info.get(k, np.nan), dtype=float)
            if not np.all(np.isfinite(v)):
                bad = True
                fallback = np.zeros(3) if k == "driver_action" else 0.0
                clean[k] = self._last_good.get(k, fallback)
        if bad:
            self.sanitised_steps += 1
        return (self._last_good["obs"].copy() if bad else obs), clean


def cog_height_slope(env, machine, tank_fill: float, boom_height_m: float) -> float:
    """dH/dh: the centre of gravity's height per metre of boom height at ``boom_height_m``,
    by a finite difference of 0.2 m on the calibrated maps (``env.vehicle_params``;
    one-sided at the ends of the boom's range): the MPC's H(h) is linear around it."""
    lo, hi = machine.boom_height_min_m, machine.boom_height_max_m
    h_a = min(max(boom_height_m - 0.1, lo), hi - 0.2)
    pa = env.vehicle_params(tank_fill, machine.cylinder_output_m(h_a))
    pb = env.vehicle_params(tank_fill, machine.cylinder_output_m(h_a + 0.2))
    return (pb.H - pa.H) / 0.2
