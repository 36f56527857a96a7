"""The speed limiter's admissible speed per control step (also the learned policy's speed
shield, ``controllers.sb3.make_speed_shield``): the float path of one curvature
(``controllers.speed_profile.admissible_speed``, ``math``) against the numpy scan on a
one-element array (``admissible_speeds``, what it called before 2026-12-24), on the same
random states, alternated in rounds; and ``SpeedLimiter.admissible_speed_now`` on the
observations of a closed-loop episode. Prints microseconds per call, the ratio per round
(median and range) and whether both paths gave equal speeds.
Run: ``python perf/bench_speed_limiter.py [--states 2000] [--rounds 5]``."""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

import rollover_gym
from controllers import SpeedLimiter
from controllers.speed_profile import admissible_speed, admissible_speeds

ID = rollover_gym.ENV_ID


def random_states(n: int, seed: int = 0) -> np.ndarray:
    """(v_max [m/s], kappa [1/m], bank [rad], target) rows within the suites' ranges."""
    rng = np.random.default_rng(seed)
    return rng.uniform([0.5, -0.3, -0.4, 0.3], [7.0, 0.3, 0.4, 0.8], size=(n, 4))


def time_per_call_us(fn, states) -> tuple[float, list[float]]:
    t0 = time.perf_counter()
    out = [fn(*row) for row in states]
    return (time.perf_counter() - t0) / len(states) * 1e6, out


def episode_observations(scenario: str, steps: int):
    env = gym.make(ID, scenario=scenario)
    obs, info = env.reset(seed=0)
    limiter = SpeedLimiter(env, margin=0.2)
    limiter.reset(seed=0, env_info=info)
    observations = []
    for _ in range(steps):
        observations.append(obs)
        obs, _, term, trunc, info = env.step(limiter.act(obs, info))
        if term or trunc:
            break
    return env, limiter, observations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    env = gym.make(ID, scenario="smoke_uturn")
    env.reset(seed=0)
    p = env.unwrapped.vehicle_params(1.0, 0.8)
    states = random_states(args.states)
    ratios, equal = [], True
    for r in range(args.rounds):
        t_float, a = time_per_call_us(lambda v, k, b, t: admissible_speed(p, v, k, b, t), states)
        t_np, b = time_per_call_us(
            lambda v, k, b_, t: float(admissible_speeds(p, v, [k], b_, t)[0]), states)
        equal &= a == b
        ratios.append(t_np / t_float)
        print(f"round {r}: float {t_float:.0f} us, numpy {t_np:.0f} us per call, x{t_np / t_float:.2f}")
    print(f"numpy / float: median x{np.median(ratios):.2f} (range x{min(ratios):.2f}-"
          f"x{max(ratios):.2f}); equal speeds on all {len(states)} states: {equal}")
    env2, limiter, observations = episode_observations("acc_field_uturn_downhill_cross30", 400)
    t0 = time.perf_counter()
    for obs in observations:
        limiter.admissible_speed_now(obs, 5.0)
    per_step = (time.perf_counter() - t0) / len(observations) * 1e3
    print(f"SpeedLimiter.admissible_speed_now: {per_step:.3f} ms per step "
          f"({len(observations)} observations of acc_field_uturn_downhill_cross30)")
    print(f"machine: {platform.platform()}, python {platform.python_version()}")
    env.close()
    env2.close()


if __name__ == "__main__":
    main()
