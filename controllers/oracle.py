"""The oracle: a privileged reference for "how much slower is safe" (issue 16.1).

Not a preventer a machine could run: before its episode it *searches offline*, on copies of
the very episode (same scenario, config and seed, so the same noise and terrain), the
highest constant speed cap under which the driver's own steering and boom stay safe:

    safe(cap)  <=>  no tip-up, no rollover, no boom strike, not left the field,
                    and the true max(|LTR_La|, |LTR_Lo|) <= the run's LTR limit

by bisection on ``cap`` in [``min_speed_mps``, the scenario's top intent] to ``tol_mps``
(safety is monotone in a constant cap for the accidents here, not in general: the search
reports the cap it found, and the episode that follows is the searched one, bit for bit).
It then drives ``min(intent, cap)`` with the driver's steering and boom. ``stats()``
reports the cap (``oracle_cap_mps``), whether the driver alone was already safe
(``oracle_uncapped``), whether any cap down to the minimum is safe (``oracle_feasible``;
if none is, it drives at the minimum and its row shows what happens) and the episodes the
search took.
"""

from __future__ import annotations

import math

import numpy as np

from .base import DriverOnly, run_episode

MIN_SPEED_MPS = 0.5          # the slowest cap tried (1.8 km/h: a crawl, still moving)
TOL_MPS = 0.1                # bisection resolution of the cap


def episode_is_safe(trace: list[dict], ltr_limit: float) -> bool:
    """The oracle's rule on one episode's info trace."""
    last = trace[-1]
    if last["tip_up"] or last["rollover"] or last["boom_strike"] or last.get("left_field"):
        return False
    worst = max(max(abs(t["ltr_la_true"]), abs(t["ltr_lo_true"])) for t in trace)
    return worst <= ltr_limit


class _Capped(DriverOnly):
    """The driver's command with the speed capped (absolute [m/s]), in the env's mode."""

    def __init__(self, env, cap_mps: float):
        super().__init__(env)
        self.cap_mps = cap_mps

    def _act(self, obs, info):
        ctx = self.ctx
        driver = np.asarray(info["driver_action"], dtype=np.float64)
        a = driver.copy()
        a[0] = min(a[0], ctx.actions.norm_speed(self.cap_mps))
        return ctx.actions.from_absolute(a, driver, ctx.action_mode)


class OracleController(_Capped):
    """Searches its cap at ``reset`` (privileged: it replays its own episode), then drives."""

    _cache: dict = {}        # (scenario, seed, config) -> search result, per process

    def __init__(self, env, min_speed_mps: float = MIN_SPEED_MPS, tol_mps: float = TOL_MPS):
        if not 0.1 <= min_speed_mps <= 5.0:
            raise ValueError(f"min_speed_mps = {min_speed_mps!r} must be in [0.1, 5] m/s")
        if not 0.01 <= tol_mps <= 1.0:
            raise ValueError(f"tol_mps = {tol_mps!r} must be in [0.01, 1] m/s")
        super().__init__(env, math.inf)
        self.min_speed_mps, self.tol_mps = min_speed_mps, tol_mps
        self.result: dict = {}

    def reset(self, *, seed: int | None = None, env_info: dict | None = None) -> None:
        super().reset(seed=seed, env_info=env_info)
        u = self.env.unwrapped
        key = (u.scenario.name, repr(u.scenario), seed, repr(u.cfg))
        if key not in self._cache:
            self._cache[key] = self._search(seed)
        self.result = self._cache[key]
        self.cap_mps = self.result["cap_mps"]

    def _search(self, seed) -> dict:
        import gymnasium as gym

        from rollover_gym import ENV_ID
        u = self.env.unwrapped
        probe = gym.make(ENV_ID, scenario=u.scenario, config=u.cfg, action_mode=u.action_mode)
        limit = self.ctx.ltr_limit
        runs = [0]

        def safe(cap: float) -> bool:
            runs[0] += 1
            return episode_is_safe(run_episode(probe, _Capped(probe, cap), seed=seed), limit)
        try:
            top = float(np.max([p[1] for p in u.scenario.speed_points]))
            if safe(math.inf):
                return self._result(math.inf, True, True, runs[0])
            if not safe(self.min_speed_mps):
                return self._result(self.min_speed_mps, False, False, runs[0])
            lo, hi = self.min_speed_mps, top          # safe at lo, unsafe at (or above) hi
            while hi - lo > self.tol_mps:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if safe(mid) else (lo, mid)
            return self._result(lo, False, True, runs[0])
        finally:
            probe.close()

    @staticmethod
    def _result(cap: float, uncapped: bool, feasible: bool, runs: int) -> dict:
        return {"cap_mps": cap, "uncapped": uncapped, "feasible": feasible, "runs": runs}

    def stats(self) -> dict:
        s = super().stats()
        r = self.result
        s.update(oracle_cap_mps=(float("nan") if not r or math.isinf(r["cap_mps"])
                                 else float(r["cap_mps"])),
                 oracle_uncapped=bool(r.get("uncapped", False)),
                 oracle_feasible=bool(r.get("feasible", False)),
                 oracle_search_episodes=int(r.get("runs", 0)))
        return s
