"""PPO training throughput (env steps/s, learning included) with the training
distribution: one process (DummyVecEnv), one process per env (SubprocVecEnv) and two
workers with several envs each (vec_env "batched", issue 15.4), with 2 and 4 envs.

    python perf/bench_train.py [--steps 8192]
    python perf/bench_train.py --envs 16 --steps 32768 --rounds 2   # DummyVecEnv against the
        batched workers at one env count, alternated (16 envs on 2 workers: x1.8 of one env
        in perf/bench_env.py; steps >= n_steps 1024 x envs, one rollout at least)
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time

from train.train import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=8192)
    ap.add_argument("--envs", type=int, default=0,
                    help="only DummyVecEnv and the batched workers with this many envs")
    ap.add_argument("--rounds", type=int, default=1, help="repeats of --envs, alternated")
    a = ap.parse_args()
    print(f"# bench_train  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  python "
          f"{platform.python_version()}  PPO, {a.steps} steps, n_steps 1024")
    cases = (("dummy", 2), ("subproc", 2), ("batched", 2), ("dummy", 4), ("batched", 4))
    if a.envs:
        cases = (("dummy", a.envs), ("batched", a.envs)) * a.rounds
    for vec, n_envs in cases:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            train("ppo", seed=0, n_timesteps=a.steps, vec_env=vec, out_dir=d,
                  overrides={"eval_freq": 10 ** 9, "n_envs": n_envs})
            dt = time.perf_counter() - t0
        procs = {"dummy": "1 process", "subproc": f"{n_envs} worker processes",
                 "batched": "the main process + 1 worker"}[vec]
        print(f"{vec:8s} x {n_envs} envs ({procs}): "
              f"{a.steps / dt:7.0f} env steps/s  ({dt:.1f} s)")


if __name__ == "__main__":
    main()
