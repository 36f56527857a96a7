"""Driver-only vs SpeedLimiter on a suite: python scripts/controllers_report.py [suite]"""

import sys

import gymnasium as gym

import rollover_gym  # noqa: F401
from controllers import DriverOnly, MPCController, SpeedLimiter, run_episode
from rollover_gym.scenarios import list_scenarios


def main(suite: str = "accident") -> None:
    print("| scenario | controller | tip-up | rollover | max abs LTR (true) | time s | reached end |"
          " step ms p50 / p95 / max | fallbacks |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in list_scenarios(suite):
        for cls in (DriverOnly, SpeedLimiter, MPCController):
            env = gym.make("rollover_gym:SprayerRollover-v0", scenario=name)
            ctl = cls(env)
            tr = run_episode(env, ctl, seed=0)
            last = tr[-1]
            st = ctl.stats()
            print(f"| {name} | {cls.__name__} | {'yes' if last['tip_up'] else 'no'} | "
                  f"{'yes' if last['rollover'] else 'no'} | "
                  f"{max(t['ltr_abs_max'] for t in tr):.2f} | {last['t_s']:.1f} | "
                  f"{'yes' if last['is_success'] else 'no'} | {st['step_ms_p50']:.2f} / "
                  f"{st['step_ms_p95']:.2f} / {st['step_ms_max']:.1f} | {st['fallbacks']} |")
            env.close()


if __name__ == "__main__":
    main(*sys.argv[1:])
