"""The Controller protocol, the driver-only baseline and an episode runner."""

from __future__ import annotations

import time
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """What a rollover preventer implements (constructed from the env: ``C(env)``)."""

    def reset(self, *, seed: int | None, env_info: dict) -> None: ...

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray: ...

    def stats(self) -> dict: ...


class TimedController:
    """Shared bookkeeping: per-step wall time percentiles and a fallback counter."""

    def __init__(self, env):
        self.env = env
        #: what the controller may know about the env (:class:`~rollover_gym.envs.ControlContext`)
        self.ctx = env.unwrapped.control_context()
        self._times: list[float] = []
        self.fallbacks = 0

    def reset(self, *, seed: int | None = None, env_info: dict | None = None) -> None:
        self.ctx = self.env.unwrapped.control_context()    # the episode's (config may change)
        self._times = []
        self.fallbacks = 0

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        t0 = time.perf_counter()
        a = self._act(obs, info)
        self._times.append((time.perf_counter() - t0) * 1e3)
        return np.asarray(a, dtype=np.float32)

    @property
    def step_times_ms(self) -> list[float]:
        """Wall time of each ``act`` of the episode so far [ms]."""
        return list(self._times)

    def _act(self, obs, info):  # pragma: no cover - abstract
        raise NotImplementedError

    def stats(self) -> dict:
        t = np.asarray(self._times) if self._times else np.zeros(1)
        return {"step_ms_p50": float(np.percentile(t, 50)),
                "step_ms_p95": float(np.percentile(t, 95)),
                "step_ms_max": float(t.max()), "fallbacks": int(self.fallbacks),
                "steps": len(self._times)}


class DriverOnly(TimedController):
    """No preventer: returns the driver's command (``info["driver_action"]``), in the
    env's action mode (zero correction in residual mode)."""

    def _act(self, obs, info):
        if self.ctx.action_mode == "residual":
            return np.zeros(3, np.float32)
        return np.asarray(info["driver_action"], dtype=np.float32)


def run_episode(env, controller: Controller, seed: int | None = None,
                options: dict | None = None,
                observe: Callable[[Any, dict], None] | None = None,
                act: Callable[[Controller, np.ndarray, dict], np.ndarray] | None = None,
                ) -> list[dict[str, Any]]:
    """Run one episode: the project's one drive loop; returns the ``info`` trace (reset's
    info first). ``observe(env, info)`` is called after the reset and after every step
    (e.g. a user's estimator on ``env.unwrapped.last_measurement``); ``act(controller,
    obs, info)`` replaces ``controller.act`` (e.g. a timed call). A controller with a
    ``step_info()`` method (the MPC: ``infeasible``) has its diagnostics of the action
    that led to a step in that step's ``info["controller"]``."""
    obs, info = env.reset(seed=seed, options=options)
    controller.reset(seed=seed, env_info=info)
    act = act or (lambda c, o, i: c.act(o, i))
    diagnostics = getattr(controller, "step_info", None)
    trace = [info]
    if observe is not None:
        observe(env, info)
    while True:
        obs, _, terminated, truncated, info = env.step(act(controller, obs, info))
        if callable(diagnostics):
            info["controller"] = diagnostics()
        trace.append(info)
        if observe is not None:
            observe(env, info)
        if terminated or truncated:
            return trace
