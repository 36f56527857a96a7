"""The shipped policy's time per control step, with and without its speed floor (decision
88): ``SB3Controller.act`` on the observations of one closed-loop episode of the default
policy, the two controllers alternated in rounds on the same observations (so the VM's
drift cancels in the ratio). Prints milliseconds per step (p50, p95 of the per-step times)
per round and the ratio floor / no floor.
Run: ``python perf/bench_policy.py [--scenario acc_downhill_turn_braking] [--rounds 5]``."""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

import rollover_gym
from controllers.sb3 import SB3Controller

ID = rollover_gym.ENV_ID


def episode_inputs(env, ctl, n_steps: int, seed: int = 0) -> list:
    """(obs, info) of ``n_steps`` control steps of ``ctl`` driving ``env``."""
    obs, info = env.reset(seed=seed)
    ctl.reset(seed=seed, env_info=info)
    inputs = []
    for _ in range(n_steps):
        inputs.append((obs, info))
        obs, _, term, trunc, info = env.step(ctl.act(obs, info))
        if term or trunc:
            break
    return inputs


def step_times_ms(ctl, inputs, seed: int = 0) -> np.ndarray:
    """The time of each ``ctl.act`` call on the recorded inputs [ms] (its state reset)."""
    ctl.reset(seed=seed, env_info=inputs[0][1])
    out = np.empty(len(inputs))
    for i, (obs, info) in enumerate(inputs):
        t0 = time.perf_counter()
        ctl.act(obs, info)
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="acc_downhill_turn_braking")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    env = gym.make(ID, scenario=args.scenario)
    floor = SB3Controller.from_pretrained(env, "ppo")
    bare = SB3Controller.from_pretrained(env, "ppo", speed_floor=0.0)
    inputs = episode_inputs(env, floor, args.steps)
    ratios = []
    for r in range(args.rounds):
        t_floor = step_times_ms(floor, inputs)
        t_bare = step_times_ms(bare, inputs)
        ratios.append(np.median(t_floor) / np.median(t_bare))
        print(f"round {r}: floor p50 {np.median(t_floor):.3f} p95 "
              f"{np.percentile(t_floor, 95):.3f} ms, no floor p50 {np.median(t_bare):.3f} p95 "
              f"{np.percentile(t_bare, 95):.3f} ms, x{ratios[-1]:.3f}")
    print(f"floor / no floor at p50: median x{np.median(ratios):.3f} (range "
          f"x{min(ratios):.3f}-x{max(ratios):.3f}), {len(inputs)} steps of {args.scenario}")
    print(f"machine: {platform.platform()}, python {platform.python_version()}")
    env.close()


if __name__ == "__main__":
    main()
