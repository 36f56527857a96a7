"""A vector env whose workers each step several envs per message (issue 15.4).

Lock-step vector envs pay one pipe round trip per env step and worker, and on a 2-vCPU
VM a round trip costs about as much as an env step (``docs/benchmarks.md``: two workers
that only burn 1.5 ms per message reach x1.59 at best). :class:`BatchedVectorEnv` splits
the envs into ``num_workers`` slices (default: one per core), each a Gymnasium
``SyncVectorEnv``: the first stepped by the calling process itself (``main_slice``, the
default), the others by worker processes, ONE message per worker and step for its whole
slice; with 16 envs on 2 cores the main process steps 8 while the one worker steps 8.
``info_keys`` keeps only the named ``info`` entries (filtered in each env before the
slice's vector info is built: an env's info has ~40 entries, training needs few). On 2
cores, 16 envs with ``info_keys=("cost",)`` step ×1.81 and ×1.84 of one env at the median
of 12 and 6 rounds (two worker processes and a waiting main process ×1.74 / ×1.78 in the
same rounds; the 2-process ceiling ×1.98; ``docs/benchmarks.md``, 2026-12-24).

Same episodes as ``SyncVectorEnv`` with the same seeds, bit for bit (test): the workers
run Gymnasium's own ``SyncVectorEnv`` and its autoreset (``NEXT_STEP``), and env ``i``
of the batch is env ``i`` of a ``SyncVectorEnv`` of the same ``env_fns``.

Example (the workers are spawned: guard the script, as for :func:`make_vector_env`)::

    from rollover_gym.envs.batched import make_batched_vector_env

    if __name__ == "__main__":
        venv = make_batched_vector_env(4, num_workers=2, info_keys=("cost",))
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import traceback
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import CloudpickleWrapper

from .. import ENV_ID
from .vector import DEFAULT_SPIN_S, _check_not_bootstrapping, _make_env, _SpinningPipe


class WorkerError(RuntimeError):
    """A :class:`BatchedVectorEnv` worker died, or raised an error that cannot be rebuilt
    as its own type in the main process."""


class _LeanInfo(gym.Wrapper):
    """An env whose ``info`` holds only ``keys``: filtered before ``SyncVectorEnv`` turns
    each entry of each env into a vector entry (~80 arrays and masks for the full info,
    then cut: ~10 % of a worker's step with 8 envs in a profile under load, ×1.03 end to
    end at 16 envs, 2026-12-24)."""

    def __init__(self, env: gym.Env, keys: frozenset) -> None:
        super().__init__(env)
        self._keys = keys

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {k: v for k, v in info.items()
                                                    if k in self._keys}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, {k: v for k, v in info.items() if k in self._keys}


def _lean_env_fn(env_fn: Callable[[], gym.Env], keys: frozenset | None):
    """``env_fn`` whose env reports only ``keys`` (``None``: ``env_fn`` itself)."""
    if keys is None:
        return env_fn
    return lambda: _LeanInfo(env_fn(), keys)


def _execute(envs: gym.vector.SyncVectorEnv, cmd: str, data) -> Any:
    """One command on a slice of envs (in a worker, or in the main process for
    ``main_slice``): what goes back to the main process (the infos already lean: the
    slice's envs are :class:`_LeanInfo`, and the autoreset's ``final_info`` is theirs)."""
    if cmd == "step":
        return envs.step(data)
    if cmd == "reset":
        return envs.reset(seed=data[0], options=data[1])
    if cmd == "call":
        name, args, kwargs = data
        return envs.call(name, *args, **kwargs)
    if cmd == "apply":            # fn(env, *args) on each env of the slice
        fn, args = data
        return [fn(env.env if isinstance(env, _LeanInfo) else env, *args) for env in envs.envs]
    raise ValueError(f"unknown command {cmd!r}")


def _slice_envs(env_fns, info_keys, autoreset_mode) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([_lean_env_fn(f, info_keys) for f in env_fns],
                                    autoreset_mode=autoreset_mode)


def _worker(pipe, parent_pipe, env_fns, info_keys, spin_s, autoreset_mode) -> None:
    parent_pipe.close()
    recv_pipe = _SpinningPipe(pipe, spin_s) if spin_s > 0 else pipe
    envs = None
    try:
        envs = _slice_envs(env_fns, info_keys, autoreset_mode)
        while True:
            cmd, data = recv_pipe.recv()
            if cmd == "close":
                pipe.send(("ok", None))
                break
            try:
                pipe.send(("ok", _execute(envs, cmd, data)))
            except Exception as e:          # noqa: BLE001 - re-raised in the main process
                pipe.send(("error", (type(e), str(e), traceback.format_exc())))
    finally:
        if envs is not None:
            envs.close()
        pipe.close()


def merge_infos(parts: Sequence[dict], sizes: Sequence[int]) -> dict:
    """One vector ``info`` from the workers' vector infos (Gymnasium's layout: an array per
    key and a ``_key`` mask; a key some worker lacks is masked False there)."""
    n = sum(sizes)
    keys = [k for k in dict.fromkeys(k for p in parts for k in p) if k[:1] != "_"]
    out: dict[str, Any] = {}
    for key in keys:
        vals = [p.get(key) for p in parts]
        if any(isinstance(v, dict) for v in vals):
            out[key] = merge_infos([v if isinstance(v, dict) else {} for v in vals], sizes)
            out["_" + key] = np.concatenate([
                p.get("_" + key, np.zeros(s, bool)) for p, s in zip(parts, sizes)])
            continue
        template = next(np.asarray(v) for v in vals if v is not None)
        filled = [np.asarray(v) if v is not None else
                  (np.zeros(s, template.dtype) if template.dtype != object
                   else np.full(s, None, object)) for v, s in zip(vals, sizes)]
        dtype = object if any(f.dtype == object for f in filled) else None
        out[key] = np.concatenate(filled).astype(dtype) if dtype else np.concatenate(filled)
        out["_" + key] = np.concatenate([
            p.get("_" + key, np.zeros(s, bool)) for p, s in zip(parts, sizes)])
        assert out[key].shape[0] == n
    return out


class BatchedVectorEnv(gym.vector.VectorEnv):
    """``len(env_fns)`` envs in ``num_workers`` processes, one message per worker and step.

    ``num_workers``: default ``min(len(env_fns), os.cpu_count())``; the envs are split
    into contiguous slices as evenly as possible. ``info_keys``: the ``info`` entries the
    workers send back (``None``: all). ``spin_s``: how long a waiting worker polls its pipe
    before it blocks (0 = block at once), 0..0.1 s. ``autoreset_mode``: Gymnasium's
    (``NEXT_STEP`` default, ``SAME_STEP`` for Stable-Baselines3's semantics).
    ``main_slice``: the calling process steps the first slice itself while the
    ``num_workers - 1`` worker processes step theirs (one process per core, none of them
    waiting on a pipe for half the envs; same episodes).
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], num_workers: int | None = None,
                 *, info_keys: Sequence[str] | None = None, spin_s: float = DEFAULT_SPIN_S,
                 context: str = "spawn",
                 autoreset_mode: gym.vector.AutoresetMode = gym.vector.AutoresetMode.NEXT_STEP,
                 main_slice: bool = True) -> None:
        n = len(env_fns)
        if n < 1:
            raise ValueError("env_fns must hold at least one env constructor")
        if num_workers is None:
            num_workers = min(n, os.cpu_count() or 1)
        if not isinstance(num_workers, int) or not 1 <= num_workers <= n:
            raise ValueError(f"num_workers must be an integer within [1, {n}] (the number "
                             f"of envs), got {num_workers!r}")
        if not 0.0 <= spin_s <= 0.1:
            raise ValueError(f"spin_s must be within [0, 0.1] s, got {spin_s!r}")
        _check_not_bootstrapping()
        self.num_envs = n
        base, extra = divmod(n, num_workers)
        self.sizes = [base + (1 if w < extra else 0) for w in range(num_workers)]
        probe = env_fns[0]()
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        self.metadata = dict(probe.metadata, autoreset_mode=autoreset_mode)
        self.render_mode = probe.render_mode
        self.spec = probe.spec
        probe.close()
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)
        keys = None if info_keys is None else frozenset(info_keys)
        ctx = mp.get_context(context)
        self._pipes, self._procs = [], []
        self._local = (_slice_envs(env_fns[:self.sizes[0]], keys, autoreset_mode)
                       if main_slice else None)
        start = self.sizes[0] if main_slice else 0
        for size in self.sizes[1 if main_slice else 0:]:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, daemon=True, args=(
                child, parent, [CloudpickleWrapper(f) for f in env_fns[start:start + size]],
                keys, spin_s,
                autoreset_mode))
            proc.start()
            child.close()
            self._pipes.append(parent)
            self._procs.append(proc)
            start += size
        self.closed = False

    def _gather(self) -> list:
        """Every worker's answer; the first error is raised as its own type (as
        ``AsyncVectorEnv`` does), after all workers have answered."""
        results, error = [], None
        for w, pipe in enumerate(self._pipes, start=int(self._local is not None)):
            try:
                status, payload = pipe.recv()
            except (EOFError, ConnectionResetError) as e:
                status, payload = "error", (WorkerError, f"worker {w} died "
                                            f"({type(e).__name__})", "")
            if status == "error" and error is None:
                error = (w, *payload)
            results.append(payload)
        if error is not None:
            w, etype, msg, tb = error
            try:
                exc = etype(msg)
            except Exception:               # noqa: BLE001 - a type that takes other args
                exc = WorkerError(f"{etype.__name__}: {msg}")
            raise exc from WorkerError(f"in worker {w}:\n{tb}")
        return results

    def _send(self, cmd: str, per_worker: Sequence) -> list:
        """``cmd`` on every slice: sent to the workers, then run on the main process's
        slice (``main_slice``) while they work; its error wins over theirs (slice 0)."""
        if self.closed:
            raise RuntimeError("the BatchedVectorEnv is closed")
        if self._local is None:
            for pipe, data in zip(self._pipes, per_worker):
                pipe.send((cmd, data))
            return self._gather()
        for pipe, data in zip(self._pipes, per_worker[1:]):
            pipe.send((cmd, data))
        local, local_error = None, None
        try:
            local = _execute(self._local, cmd, per_worker[0])
        except Exception as e:              # noqa: BLE001 - raised once the workers answered
            local_error = e
        try:
            rest = self._gather()
        except Exception:
            if local_error is None:
                raise
        if local_error is not None:
            raise local_error
        return [local] + rest

    def _split(self, values) -> list:
        out, start = [], 0
        for size in self.sizes:
            out.append(values[start:start + size])
            start += size
        return out

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict | None = None):
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None] * self.num_envs if seed is None else [int(seed) + i for i in
                                                                   range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: {len(seeds)} seeds for {self.num_envs} envs")
        parts = self._send("reset", [(s, options) for s in self._split(seeds)])
        obs = np.concatenate([p[0] for p in parts])
        return obs, merge_infos([p[1] for p in parts], self.sizes)

    def step(self, actions):
        actions = np.asarray(actions)
        parts = self._send("step", self._split(actions))
        obs, rew, term, trunc, infos = zip(*parts)
        return (np.concatenate(obs), np.concatenate(rew), np.concatenate(term),
                np.concatenate(trunc), merge_infos(list(infos), self.sizes))

    def call(self, name: str, *args, **kwargs) -> tuple:
        parts = self._send("call", [(name, args, kwargs)] * len(self.sizes))
        return tuple(x for p in parts for x in p)

    def get_attr(self, name: str) -> tuple:
        return self.call(name)

    def apply(self, fn: Callable, *args) -> list:
        """``[fn(env, *args) for env in envs]`` in the processes that hold them (``fn``
        picklable: the workers' slices get it through their pipes)."""
        parts = self._send("apply", [(fn, args)] * len(self.sizes))
        return [x for p in parts for x in p]

    def close_extras(self, **kwargs) -> None:
        if getattr(self, "closed", True):
            return
        if self._local is not None:
            self._local.close()
        for pipe, proc in zip(self._pipes, self._procs):
            try:
                if proc.is_alive():
                    pipe.send(("close", None))
                    pipe.recv()
            except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
                pass
        for pipe, proc in zip(self._pipes, self._procs):
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
            pipe.close()
        self.closed = True


def make_batched_vector_env(num_envs: int, env_id: str = ENV_ID, *,
                            num_workers: int | None = None,
                            info_keys: Sequence[str] | None = None,
                            spin_s: float = DEFAULT_SPIN_S, context: str = "spawn",
                            main_slice: bool = True, **env_kwargs) -> BatchedVectorEnv:
    """:class:`BatchedVectorEnv` of ``num_envs`` copies of ``gym.make(env_id, **env_kwargs)``."""
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    fns = [functools.partial(_make_env, env_id, dict(env_kwargs)) for _ in range(num_envs)]
    return BatchedVectorEnv(fns, num_workers, info_keys=info_keys, spin_s=spin_s,
                            context=context, main_slice=main_slice)
