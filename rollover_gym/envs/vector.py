"""Vector environments with a low-latency worker for machines with few cores.

Gymnasium's ``AsyncVectorEnv`` steps its workers in lock-step: the main process sends the
actions, each worker blocks in ``pipe.recv()`` until they arrive, steps, and blocks again.
On a 2-vCPU virtual machine every such wake-up of a sleeping process costs 0.1–1 ms
(measured in ``perf/bench_env.py``: two workers in lock-step each burning 1.4 ms
per step take 1.9–2.1 ms per round trip). With a ~1.3 ms env step that halves the
throughput of ``AsyncVectorEnv`` × 2 (× 0.6–0.7 of one env on this VM).

:func:`low_latency_worker` is Gymnasium's own worker (``worker=`` argument of
``AsyncVectorEnv``) with one change: before it blocks on the pipe it polls it for up to
``spin_s`` seconds, yielding the CPU between polls (``os.sched_yield``), so the next
command is picked up without a wake-up. Spinning costs CPU time while the worker waits, so
:func:`make_vector_env` enables it only when there are no more workers than cores.

Example (the guard is required: the workers are *spawned*, and a spawned worker imports
the main script again; without the guard that import would start workers of its own.
:func:`make_vector_env` detects that case and raises a :class:`RuntimeError` saying so)::

    from rollover_gym.envs.vector import make_vector_env

    if __name__ == "__main__":
        venv = make_vector_env(2, scenario="field_uturn_6kmh_full_boom_high")

There is no native (batched) vector env, so no ``vector_entry_point`` is registered:
``gymnasium.make_vec(ENV_ID, n, vectorization_mode="async")`` works and equals
``make_vector_env(n, low_latency=False)``.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import time
from typing import Any

import gymnasium as gym

from .. import ENV_ID

DEFAULT_SPIN_S = 0.005      # > one env step (~1-1.5 ms): a worker never sleeps in steady stepping
WORKER_EXIT_WAIT_S = 10.0    # how long a failed start waits for the other workers to exit

try:    # the worker loop Gymnasium documents as the base for custom workers
    from gymnasium.vector.async_vector_env import _async_worker as _GYM_WORKER
except ImportError:         # pragma: no cover - a Gymnasium without it: default worker
    _GYM_WORKER = None


class _SpinningPipe:
    """A worker's end of the pipe whose ``recv`` polls before it blocks."""

    def __init__(self, pipe, spin_s: float) -> None:
        self._pipe, self._spin_s = pipe, spin_s

    def recv(self):
        pipe = self._pipe
        if not pipe.poll(0):
            t_end = time.perf_counter() + self._spin_s
            while not pipe.poll(0) and time.perf_counter() < t_end:
                os.sched_yield()
        return pipe.recv()

    def __getattr__(self, name: str) -> Any:      # send, close, poll, ... unchanged
        return getattr(self._pipe, name)


def low_latency_worker(index, env_fn, pipe, parent_pipe, *args, spin_s: float = DEFAULT_SPIN_S):
    """Gymnasium's ``AsyncVectorEnv`` worker with a polling ``recv`` (see module doc)."""
    _GYM_WORKER(index, env_fn, _SpinningPipe(pipe, spin_s), parent_pipe, *args)


def _make_env(env_id: str, kwargs: dict) -> gym.Env:
    return gym.make(env_id, **kwargs)


def _check_not_bootstrapping() -> None:
    """A spawned worker re-imports ``__main__``; a script that calls this at import time
    (no ``if __name__ == "__main__":``) would recurse. Say so instead of multiprocessing's
    bootstrapping error."""
    import multiprocessing as mp
    if getattr(mp.current_process(), "_inheriting", False):
        raise RuntimeError(
            "make_vector_env was called while a worker process was starting: the script "
            "that creates the vector env must do it under `if __name__ == \"__main__\":` "
            "(its workers are spawned and import the script again)")


def make_vector_env(num_envs: int, env_id: str = ENV_ID, *, low_latency: bool | None = None,
                    spin_s: float = DEFAULT_SPIN_S, context: str = "spawn",
                    **env_kwargs) -> gym.vector.AsyncVectorEnv:
    """``AsyncVectorEnv`` of ``num_envs`` copies of ``gym.make(env_id, **env_kwargs)``.

    ``low_latency``: use :func:`low_latency_worker`; ``None`` (default) = when
    ``num_envs`` is at most the number of CPU cores (spinning workers on shared cores would
    take time from each other). ``spin_s``: how long a waiting worker polls [s], 0..0.1.
    """
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    _check_not_bootstrapping()
    if not 0.0 <= spin_s <= 0.1:
        raise ValueError(f"spin_s must be within [0, 0.1] s, got {spin_s!r}")
    if low_latency is None:
        low_latency = num_envs <= (os.cpu_count() or 1)
    worker = None
    if low_latency and _GYM_WORKER is not None and spin_s > 0:
        worker = functools.partial(low_latency_worker, spin_s=spin_s)
    fns = [functools.partial(_make_env, env_id, dict(env_kwargs)) for _ in range(num_envs)]
    try:
        return gym.vector.AsyncVectorEnv(fns, context=context, worker=worker)
    except (EOFError, ConnectionResetError, BrokenPipeError) as e:
        # the other workers are dying of the same error: let them finish writing their
        # tracebacks, so that this error is the last thing on stderr (on a loaded machine
        # a worker's traceback came after it, CI 2026-12-21)
        for proc in multiprocessing.active_children():
            proc.join(timeout=WORKER_EXIT_WAIT_S)
        raise RuntimeError(
            f"a vector-env worker died while starting ({type(e).__name__}); if the script "
            "has no `if __name__ == \"__main__\":` guard around make_vector_env, add it "
            "(the workers' own error above says so)") from e
