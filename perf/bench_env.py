"""Env throughput at 20 Hz control: one env, AsyncVectorEnv x 2 (Gymnasium's worker and
:func:`rollover_gym.vector.low_latency_worker`), the ceiling of 2 cores (two independent
processes stepping at the same time), and Gymnasium's ``benchmark_step``.
Run: ``python perf/bench_env.py [--steps 2000]``; ``--alternate K``: K rounds of one env,
the batched and the low-latency vector env and the 2-process ceiling back to back, each
ratio taken within its round (this VM's clock drifts by +-30 % over minutes), median and
range printed (issue 15.4)."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import time

import gymnasium as gym
import numpy as np
from gymnasium.utils.performance import benchmark_step

import rollover_gym  # noqa: F401
from rollover_gym.envs.batched import make_batched_vector_env
from rollover_gym.envs.vector import make_vector_env

ID, SCENARIO = rollover_gym.ENV_ID, "field_uturn_6kmh_full_boom_high"


def single(steps: int) -> float:
    env = gym.make(ID, scenario=SCENARIO, action_mode="residual")
    env.reset(seed=0)
    rate = single_env_rate(env, steps)
    env.close()
    return rate


def vector_env_rate(venv, steps: int) -> float:
    """Env steps/s of a vector env (10 warm-up steps; autoreset handles episode ends)."""
    n = venv.num_envs
    venv.reset(seed=list(range(n)))
    a = np.zeros((n, 3), np.float32)
    for _ in range(10):
        venv.step(a)
    t0 = time.perf_counter()
    for _ in range(steps // n):
        venv.step(a)
    rate = (steps // n) * n / (time.perf_counter() - t0)
    venv.close()
    return rate


def vector(steps: int, low_latency: bool, n: int = 2) -> float:
    return vector_env_rate(make_vector_env(n, ID, low_latency=low_latency, scenario=SCENARIO,
                                           action_mode="residual"), steps)


def batched(steps: int, n: int, workers: int = 2, info_keys=None,
            main_slice: bool = False) -> float:
    """:class:`BatchedVectorEnv`: ``n`` envs on ``workers`` processes, one message each
    (``main_slice``: the main process one of them)."""
    return vector_env_rate(make_batched_vector_env(n, ID, num_workers=workers,
                                                   info_keys=info_keys, main_slice=main_slice,
                                                   scenario=SCENARIO, action_mode="residual"),
                           steps)


def single_at(steps: int, sim_hz: int) -> float:
    """One env at physics rate ``sim_hz`` (issue 15.2: 120-160 Hz are stable, not default)."""
    env = gym.make(ID, scenario=SCENARIO, action_mode="residual")
    env.reset(seed=0, options={"config": {"sim": {"sim_hz": sim_hz}}})
    rate = single_env_rate(env, steps)
    env.close()
    return rate


def _independent(barrier, queue, steps: int) -> None:
    env = gym.make(ID, scenario=SCENARIO, action_mode="residual")
    env.reset(seed=0)
    barrier.wait()
    queue.put(single_env_rate(env, steps))


def single_env_rate(env, steps: int) -> float:
    a = np.zeros(3, np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def two_independent(steps: int) -> float:
    """The ceiling of any vector env on 2 cores: two processes that start stepping at the
    same instant (a barrier) and never wait for each other; the sum of their rates."""
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_independent, args=(barrier, queue, steps)) for _ in range(2)]
    for p in procs:
        p.start()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def _busy_worker(conn, work_s: float) -> None:
    while (msg := conn.recv()) is not None:
        t_end = time.perf_counter() + work_s
        while time.perf_counter() < t_end:
            pass
        conn.send(msg)


def lockstep_round_trip_ms(work_s: float, n: int = 2, rounds: int = 500) -> float:
    """Lock-step cost without any env: n workers that each burn ``work_s`` per message."""
    ctx = mp.get_context("spawn")
    pipes = [ctx.Pipe() for _ in range(n)]
    procs = [ctx.Process(target=_busy_worker, args=(c, work_s)) for _, c in pipes]
    for p in procs:
        p.start()
    for parent, _ in pipes:                      # wait until all are up
        parent.send(0)
        parent.recv()
    t0 = time.perf_counter()
    for i in range(rounds):
        for parent, _ in pipes:
            parent.send(i)
        for parent, _ in pipes:
            parent.recv()
    dt = (time.perf_counter() - t0) / rounds
    for (parent, _), p in zip(pipes, procs):
        parent.send(None)
        p.join()
    return 1e3 * dt


def alternate(rounds: int, steps: int) -> None:
    """Ratios over one env measured within each of ``rounds`` back-to-back rounds."""
    cases = {"BatchedVectorEnv 16 envs, main process + 1 worker, info_keys=('cost',)":
             lambda: batched(steps, 16, info_keys=("cost",), main_slice=True),
             "BatchedVectorEnv 16 envs / 2 worker processes, info_keys=('cost',)":
             lambda: batched(steps, 16, info_keys=("cost",)),
             "BatchedVectorEnv 8 envs, main process + 1 worker, info_keys=('cost',)":
             lambda: batched(steps, 8, info_keys=("cost",), main_slice=True),
             "AsyncVectorEnv x 2, low_latency_worker": lambda: vector(steps, low_latency=True),
             "ceiling: 2 independent processes": lambda: two_independent(steps // 2)}
    ratios: dict[str, list[float]] = {k: [] for k in cases}
    for i in range(rounds):
        one = single(steps)
        line = [f"round {i + 1}: one env {one:5.0f}"]
        for name, run in cases.items():
            r = run() / one
            ratios[name].append(r)
            line.append(f"x{r:.2f}")
        print("  ".join(line), flush=True)
    for name, rs in ratios.items():
        print(f"{name:58s} median x{np.median(rs):.2f}  (range x{min(rs):.2f}-x{max(rs):.2f}, "
              f"{sum(r >= 1.8 for r in rs)}/{len(rs)} rounds >= x1.8)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=1000, help="< one episode (1186 steps)")
    ap.add_argument("--alternate", type=int, default=0, metavar="K",
                    help="K alternated rounds of the vector envs against one env, then stop")
    args = ap.parse_args()
    if args.alternate:
        print(f"# bench_env --alternate {args.alternate}  {time.strftime('%Y-%m-%d %H:%M')}  "
              f"{platform.machine()}  scenario {SCENARIO}, {args.steps} steps per measure")
        alternate(args.alternate, args.steps)
        return
    print(f"# bench_env  {time.strftime('%Y-%m-%d')}  {platform.machine()}  python "
          f"{platform.python_version()}  scenario {SCENARIO}, 20 Hz control, best of 3")
    s = max(single(args.steps) for _ in range(3))
    print(f"one env:               {s:7.0f} env steps/s  ({s / 20:5.1f}x real time)")
    v = max(vector(args.steps, low_latency=False) for _ in range(3))
    print(f"AsyncVectorEnv x 2, Gymnasium's worker:  {v:7.0f} env steps/s  (x{v / s:.2f} over one env)")
    w = max(vector(args.steps, low_latency=True) for _ in range(3))
    print(f"AsyncVectorEnv x 2, low_latency_worker:  {w:7.0f} env steps/s  (x{w / s:.2f} over one env)")
    for n, keys in ((2, None), (4, None), (4, ("cost",)), (8, ("cost",))):
        b = max(batched(args.steps, n, info_keys=keys) for _ in range(3))
        lean = "all info" if keys is None else "info_keys=('cost',)"
        print(f"BatchedVectorEnv {n} envs / 2 workers, {lean:20s}: {b:7.0f} env steps/s  "
              f"(x{b / s:.2f} over one env)")
    for hz in (160, 120):
        r = max(single_at(args.steps, hz) for _ in range(3))
        print(f"one env at {hz} Hz physics: {r:7.0f} env steps/s  (x{r / s:.2f} over 240 Hz)")
    c = max(two_independent(args.steps // 2) for _ in range(3))
    print(f"ceiling: 2 independent processes at once: {c:7.0f} env steps/s  (x{c / s:.2f})")
    work_ms = 1e3 / s
    rt = min(lockstep_round_trip_ms(work_ms / 1e3) for _ in range(3))
    print(f"lock-step without an env: 2 workers burning {work_ms:.2f} ms each -> {rt:.2f} ms "
          f"per round trip (x{2 * work_ms / rt:.2f} at best)")
    env = gym.make(ID, scenario=SCENARIO)
    t0 = time.perf_counter()
    env.reset(seed=0)
    t1 = time.perf_counter()
    for i in range(3):
        env.reset(seed=i + 1)
    t2 = time.perf_counter()
    print(f"reset: first {1e3 * (t1 - t0):.0f} ms (builds the 240 m heightfield), then "
          f"{1e3 * (t2 - t1) / 3:.0f} ms (same terrain kept; 1 s settling)")
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ID, scenario=SCENARIO, action_mode="residual")] * 2)
    sync.reset(seed=[0, 1])
    t0 = time.perf_counter()
    for _ in range(args.steps // 4):
        sync.step(np.zeros((2, 3), np.float32))
    print(f"SyncVectorEnv x 2 (one process): {(args.steps // 4) * 2 / (time.perf_counter() - t0):.0f}"
          " env steps/s (the vector wrapper's info merging of ~45 keys)")
    print(f"benchmark_step (random actions, 5 s): {benchmark_step(env, target_duration=5):.0f} "
          "steps/s")
    env.close()


if __name__ == "__main__":
    main()
