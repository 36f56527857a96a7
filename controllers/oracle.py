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

By default (``completion=True``) it searches "the fastest safe way *through*" (issue 16.1):
the fastest safe cap's episode may still not be a safe completion (it leaves the tramline,
``tramline_m``, the bench's ``--tramline-m``, or its time runs out before the end). Then
the caps below it are tried in steps of ``COMPLETION_STEP_MPS`` down to the minimum; the
highest whose episode is a safe completion is refined upwards by bisection (to ``tol_mps``,
against the lowest failing cap above it: completion is not monotone in the cap, too slow
runs out of time, too fast leaves the line) and driven. Where none completes it drives the
fastest safe cap and ``oracle_completes`` is false. ``oracle(completion=false)`` is the
search before 2026-12-24 (the fastest safe cap only): on the 59 tuning episodes it
completed 20 where the fastest safe way through exists on 35 (docs/controllers.md).
"""

from __future__ import annotations

import math

import numpy as np

from rollover_gym.checks import check_range

from .base import DriverOnly, run_episode

MIN_SPEED_MPS = 0.5          # the slowest cap tried (1.8 km/h: a crawl, still moving)
TOL_MPS = 0.1                # bisection resolution of the cap
COMPLETION_STEP_MPS = 0.5    # completion=True: the scan's step below the fastest safe cap
TRAMLINE_M = 1.0             # "on the path": within this of it throughout (bench's default)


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

    def __init__(self, env, min_speed_mps: float = MIN_SPEED_MPS, tol_mps: float = TOL_MPS,
                 completion: bool = True, tramline_m: float = TRAMLINE_M):
        check_oracle_options(min_speed_mps=min_speed_mps, tol_mps=tol_mps,
                             tramline_m=tramline_m)
        super().__init__(env, math.inf)
        self.min_speed_mps, self.tol_mps = min_speed_mps, tol_mps
        self.completion, self.tramline_m = bool(completion), tramline_m
        self.result: dict = {}

    def reset(self, *, seed: int | None = None, env_info: dict | None = None) -> None:
        super().reset(seed=seed, env_info=env_info)
        u = self.env.unwrapped
        key = (u.scenario.name, repr(u.scenario), seed, repr(u.cfg), self.min_speed_mps,
               self.tol_mps, self.completion, self.tramline_m)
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
        verdicts: dict[float, tuple[bool, bool]] = {}    # cap -> (safe, safe completion)

        def verdict(cap: float) -> tuple[bool, bool]:
            if cap not in verdicts:
                t = run_episode(probe, _Capped(probe, cap), seed=seed)
                ok = episode_is_safe(t, limit)     # (the line only matters for completion)
                verdicts[cap] = ok, (ok and self.completion and bool(t[-1]["is_success"])
                                     and self._on_path(probe, t))
            return verdicts[cap]

        def safe(cap: float) -> bool:
            return verdict(cap)[0]

        def completes(cap: float) -> bool:
            return verdict(cap)[1]
        try:
            top = float(np.max([p[1] for p in u.scenario.speed_points]))
            if safe(math.inf):
                cap, uncapped, feasible = math.inf, True, True
            elif not safe(self.min_speed_mps):
                cap, uncapped, feasible = self.min_speed_mps, False, False
            else:
                # safe at the minimum, unsafe at (or above) the top
                cap = highest_passing(self.min_speed_mps, top, safe, self.tol_mps)
                uncapped, feasible = False, True
            done = None
            if self.completion and feasible:
                done = self._completing_cap(cap, top, completes)
                cap = cap if done is None else done
            return self._result(cap, uncapped and done in (None, math.inf), feasible,
                                len(verdicts), completes(cap) if self.completion else None)
        finally:
            probe.close()

    def _completing_cap(self, fastest: float, top: float, completes) -> float | None:
        """completion=True: the highest cap <= ``fastest`` (the fastest safe one) whose
        episode is a safe completion, or None: ``fastest`` itself, else a scan down in steps
        of COMPLETION_STEP_MPS, the first completing cap refined upwards by bisection."""
        if completes(fastest):
            return fastest
        hi = top if math.isinf(fastest) else fastest       # fails (not a safe completion)
        cap = hi - COMPLETION_STEP_MPS
        while cap >= self.min_speed_mps - 1e-9:
            if completes(cap):                             # completes at cap, not at hi
                return highest_passing(cap, hi, completes, self.tol_mps)
            hi, cap = cap, cap - COMPLETION_STEP_MPS
        return None

    def _on_path(self, probe, trace: list) -> bool:
        """The episode stayed within ``tramline_m`` of the path throughout."""
        d = probe.unwrapped.route.distances([t["x_m"] for t in trace],
                                            [t["y_m"] for t in trace])
        return bool(d.max() <= self.tramline_m)

    @staticmethod
    def _result(cap: float, uncapped: bool, feasible: bool, runs: int,
                completes: bool | None = None) -> dict:
        return {"cap_mps": cap, "uncapped": uncapped, "feasible": feasible, "runs": runs,
                "completes": completes}

    def stats(self) -> dict:
        s = super().stats()
        r = self.result
        s.update(oracle_cap_mps=(float("nan") if not r or math.isinf(r["cap_mps"])
                                 else float(r["cap_mps"])),
                 oracle_uncapped=bool(r.get("uncapped", False)),
                 oracle_feasible=bool(r.get("feasible", False)),
                 oracle_search_episodes=int(r.get("runs", 0)))
        if self.completion:
            s["oracle_completes"] = bool(r.get("completes", False))
        return s


def highest_passing(lo: float, hi: float, passes, tol: float) -> float:
    """Bisection: ``passes(lo)`` holds and ``passes(hi)`` does not; the highest cap found
    that passes, within ``tol`` of the first that does not."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if passes(mid) else (lo, mid)
    return lo


def check_oracle_options(*, min_speed_mps: float | None = None, tol_mps: float | None = None,
                         tramline_m: float | None = None) -> None:
    """The ranges of the oracle's options (``oracle(...)`` in a bench spec, or the class)."""
    for name, value, lo, hi in (("min_speed_mps", min_speed_mps, 0.1, 5.0),
                                ("tol_mps", tol_mps, 0.01, 1.0),
                                ("tramline_m", tramline_m, 0.1, 50.0)):
        if value is not None:
            check_range(f"oracle.{name}", value, lo, hi)
