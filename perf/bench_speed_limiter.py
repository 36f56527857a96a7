"""The speed limiter's admissible speed per control step (also the learned policy's speed
shield, ``controllers.sb3.make_speed_shield``): the float path of one curvature
(``controllers.speed_profile.admissible_speed``, ``math``) against the numpy scan on a
one-element array (``admissible_speeds``, what it called before 2026-12-24), on the same
random states, alternated in rounds; and ``SpeedLimiter.admissible_speed_now`` on the
observations of a closed-loop episode. Then the steered speed profile (the MPC's
``speed_profile`` and, at the machine, the policy's shield since decision 77) in C
(``controllers/_profile.c``) against its numpy reference (``COMPILED_PROFILE = False``):
per call on random paths of the MPC's profile length, and the shield's
``admissible_speed_now`` on the same episode's observations. Prints microseconds per call,
the ratio per round (median and range) and whether both paths gave equal speeds.
Run: ``python perf/bench_speed_limiter.py [--states 2000] [--rounds 5]``."""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

import rollover_gym
from controllers import SpeedLimiter, speed_profile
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


def random_profiles(n: int, seed: int = 0) -> list[tuple]:
    """(v_max, kappa, bank, target, steer0, counter_steer) of the MPC's profile: ~65 points
    (3 s ahead at 25 km/h and the braking distance at 0.6 m/s^2), straights with up to
    three arcs of R >= 3.3 m, a bank that changes along the path."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        kappa = np.zeros(65)
        for _ in range(int(rng.integers(0, 4))):
            a = int(rng.integers(0, 65))
            kappa[a:a + int(rng.integers(1, 30))] += rng.uniform(-0.3, 0.3)
        bank = rng.uniform(-0.3, 0.3) + np.cumsum(rng.normal(0.0, 0.01, 65))
        out.append((float(rng.uniform(2.0, 6.94)), kappa, bank, float(rng.uniform(0.4, 0.7)),
                    float(rng.uniform(-0.3, 0.3)), float(rng.choice([0.0, 1.0]))))
    return out


def compare_profiles(p, rounds: int, observations, env) -> None:
    """The steered profile in C against numpy: per call, and the shield's step."""
    m = env.unwrapped.control_context().machine
    kw = dict(step_m=1.0, wheelbase_m=m.wheelbase_m, steer_max_rad=m.steer_max_rad,
              rate_radps=m.steer_rate_radps)
    profiles = random_profiles(300)
    shield = SpeedLimiter(env, margin=0.2, profile_decel=0.4, prediction_feedback=False)
    ratios, shield_ratios, equal = [], [], True
    for r in range(rounds):
        per_mode, speeds = {}, {}
        for compiled in (True, False):
            speed_profile.COMPILED_PROFILE = compiled
            per_mode[compiled], speeds[compiled] = time_per_call_us(
                lambda v, k, b, t, d0, cs: speed_profile.steered_admissible_speeds(
                    p, v, k, b, t, steer0_rad=d0, counter_steer=cs, **kw), profiles)
            t0 = time.perf_counter()
            speeds[compiled].append([shield.admissible_speed_now(o, 5.0) for o in observations])
            per_mode[compiled, "shield"] = (time.perf_counter() - t0) / len(observations) * 1e3
        speed_profile.COMPILED_PROFILE = True
        equal &= all(np.array_equal(a, b) for a, b in zip(speeds[True], speeds[False]))
        ratios.append(per_mode[False] / per_mode[True])
        shield_ratios.append(per_mode[False, "shield"] / per_mode[True, "shield"])
        print(f"round {r}: steered profile C {per_mode[True]:.0f} us, numpy {per_mode[False]:.0f} "
              f"us per call (x{ratios[-1]:.2f}); shield step C {per_mode[True, 'shield']:.3f} "
              f"ms, numpy {per_mode[False, 'shield']:.3f} ms (x{shield_ratios[-1]:.2f})")
    print(f"steered profile numpy / C: median x{np.median(ratios):.2f} (x{min(ratios):.2f}-"
          f"x{max(ratios):.2f}); the shield's step x{np.median(shield_ratios):.2f} "
          f"(x{min(shield_ratios):.2f}-x{max(shield_ratios):.2f}); equal speeds on "
          f"{len(profiles)} profiles and {len(observations)} shield steps: {equal}")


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
    compare_profiles(p, args.rounds, observations, env2)
    print(f"machine: {platform.platform()}, python {platform.python_version()}")
    env.close()
    env2.close()


if __name__ == "__main__":
    main()
