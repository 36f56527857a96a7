"""Evaluate trained policies (run directories) on a suite with held-out seeds.

    python scripts/eval_policy.py runs/bc_mpc_s0 runs/ppo_scratch_s0 [--suite accident] [--seeds 1000,1001]

Prints one line per run: tip-ups, rollovers, worst max |LTR_true|, reached end.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from pathlib import Path


def _one(args):
    run, scenario, seed = args
    import gymnasium as gym

    import rollover_gym  # noqa: F401
    from controllers import run_episode
    from train.sb3_controller import SB3Controller
    env = gym.make("rollover_gym:SprayerRollover-v0", scenario=scenario)
    p = Path(run)
    model = p / "final_model.zip" if (p / "final_model.zip").is_file() else p
    norm = p / "obs_norm.npz"
    ctl = SB3Controller(env, model, norm if norm.is_file() else None)
    tr = run_episode(env, ctl, seed=seed)
    worst = max(t["ltr_abs_max"] for t in tr)
    return run, scenario, seed, tr[-1]["tip_up"], tr[-1]["rollover"], worst, tr[-1]["is_success"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--suite", default="accident")
    ap.add_argument("--seeds", default="1000,1001")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    from rollover_gym.scenarios import list_scenarios
    seeds = [int(s) for s in a.seeds.split(",")]
    jobs = [(r, s, sd) for r in a.runs for s in list_scenarios(a.suite) for sd in seeds]
    with mp.get_context("spawn").Pool(a.workers) as pool:
        res = pool.map(_one, jobs)
    print(f"| run | episodes | tip-ups | rollovers | worst max abs LTR | scenarios with a tip-up | reached end |")
    print("|---|---|---|---|---|---|---|")
    for r in a.runs:
        rs = [x for x in res if x[0] == r]
        tipped = sorted({x[1] for x in rs if x[3]})
        print(f"| `{r}` | {len(rs)} | {sum(x[3] for x in rs)} | {sum(x[4] for x in rs)} | "
              f"{max(x[5] for x in rs):.2f} | {', '.join(tipped) or '–'} | "
              f"{sum(x[6] for x in rs)}/{len(rs)} |")


if __name__ == "__main__":
    main()
