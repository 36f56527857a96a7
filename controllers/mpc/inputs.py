"""The MPC's inputs made finite: every non-finite observation or info value replaced by its
last finite one, counted in ``stats()["sanitised_steps"]`` (a sensor dropout must not
reach CasADi)."""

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
