"""Env throughput at 20 Hz control: one env, AsyncVectorEnv x 2, and Gymnasium's
``benchmark_step``. Run: ``python benchmarks/bench_env.py [--steps 2000]``."""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np
from gymnasium.utils.performance import benchmark_step

import rollover_gym  # noqa: F401

ID, SCENARIO = "rollover_gym:SprayerRollover-v0", "field_uturn_6kmh_full_boom_high"


def single(steps: int) -> float:
    env = gym.make(ID, scenario=SCENARIO, action_mode="residual")
    env.reset(seed=0)
    a = np.zeros(3, np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def vector(steps: int, n: int = 2) -> float:
    venv = gym.vector.AsyncVectorEnv(
        [lambda: gym.make(ID, scenario=SCENARIO, action_mode="residual")] * n)
    venv.reset(seed=list(range(n)))
    a = np.zeros((n, 3), np.float32)
    t0 = time.perf_counter()
    for _ in range(steps // n):
        venv.step(a)                         # autoreset handles episode ends
    rate = (steps // n) * n / (time.perf_counter() - t0)
    venv.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=1000, help="< one episode (1186 steps)")
    args = ap.parse_args()
    print(f"# bench_env  {time.strftime('%Y-%m-%d')}  {platform.machine()}  python "
          f"{platform.python_version()}  scenario {SCENARIO}, 20 Hz control, best of 3")
    s = max(single(args.steps) for _ in range(3))
    print(f"one env:               {s:7.0f} env steps/s  ({s / 20:5.1f}x real time)")
    v = max(vector(args.steps) for _ in range(3))
    print(f"AsyncVectorEnv x 2:    {v:7.0f} env steps/s  (x{v / s:.2f} over one env)")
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
