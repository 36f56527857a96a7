"""One env side by side on several checkouts of the code, in turn, round after round.

This VM's speed drifts by ±30 % over minutes and by up to ×1.5 for seconds, so a ratio of
two trees means something only when both ran within seconds of each other: each round runs
every tree once (a subprocess on that tree's code: best of 2 × ``--steps`` env steps on
``--scenario``, residual actions 0), and the ratios to the first tree and to the tree
before are taken per round; their median and range over the rounds are printed.

Run: ``python perf/bench_trees.py --trees ../old,../start,. [--scenario NAME ...]
[--rounds 16] [--steps 400]``; each tree needs its C extensions built in place
(``pip install -e .`` there, or ``python setup.py build_ext --inplace``-style builds).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

ENV_RATE = """
import time, numpy as np, gymnasium as gym, rollover_gym
env = gym.make(rollover_gym.ENV_ID, scenario={scenario!r}, action_mode="residual")
env.reset(seed=0)
a = np.zeros(3, np.float32)
for _ in range(20):
    env.step(a)
best = 0.0
for _ in range(2):
    t0 = time.perf_counter()
    for _ in range({steps}):
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset(seed=0)
    best = max(best, {steps} / (time.perf_counter() - t0))
print(best)
"""


def tree_rate(tree: str, scenario: str, steps: int) -> float:
    """Env steps/s of one env on ``tree``'s code (a subprocess with the tree first on the
    path)."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
    code = ENV_RATE.format(scenario=scenario, steps=steps)
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True,
                         text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def compare(trees: list[str], scenario: str, rounds: int, steps: int) -> dict[str, list]:
    """Per tree, its rate in each round (all trees once per round, in the given order)."""
    rates: dict[str, list] = {t: [] for t in trees}
    for r in range(rounds):
        for t in trees:
            rates[t].append(tree_rate(t, scenario, steps))
        print(f"  round {r}: " + "  ".join(f"{t} {rates[t][-1]:.0f}" for t in trees),
              flush=True)
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trees", required=True, help="comma-separated checkouts; the first is "
                                                  "the baseline of the ratios")
    ap.add_argument("--scenario", action="append",
                    help="scenario name (repeatable; default: bench_env's)")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    trees = [t for t in args.trees.split(",") if t]
    if len(trees) < 2:
        sys.exit("--trees needs at least two checkouts")
    for t in trees:
        if not os.path.isdir(os.path.join(t, "rollover_gym")):
            sys.exit(f"--trees: {t!r} is not a checkout of this project")
    print(f"# bench_trees  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  python "
          f"{platform.python_version()}  ({args.rounds} rounds, best of 2 x {args.steps} "
          f"env steps per tree and round)")
    for scenario in args.scenario or ["field_uturn_6kmh_full_boom_high"]:
        print(scenario)
        rates = compare(trees, scenario, args.rounds, args.steps)
        pairs = [(t, trees[0]) for t in trees[1:]] + [
            (t, prev) for prev, t in zip(trees[1:], trees[2:])]     # and each on the one before
        for t, ref in pairs:
            ratios = [a / b for a, b in zip(rates[t], rates[ref])]
            print(f"  {t} / {ref}: x{statistics.median(ratios):.3f} median "
                  f"(x{min(ratios):.2f}-{max(ratios):.2f}); {statistics.median(rates[t]):.0f} "
                  f"env steps/s median")


if __name__ == "__main__":
    main()
