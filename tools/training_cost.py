"""Mean episode cost and return of controllers on the training distribution.

    python tools/training_cost.py driver mpc_filter "sb3(runs/shipped_v3_s0)" [--episodes 24] [--seed 7]

The training cost (``hyperparams/ppo.yml``: LTR above 0.7 plus the event weights) and the
env reward, summed per episode, over ``--episodes`` draws of ``train.distribution`` from
generator seed ``--seed`` (the imitation uses seeds 0..3 x 100 000, PPO/SAC seeds < 1000:
use another one). What a Lagrangian cost budget is chosen from (docs/training.md).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp

import numpy as np


def _episode(args) -> tuple[str, float, float, bool]:
    spec, seed, draw = args
    import gymnasium as gym

    import rollover_gym  # noqa: F401
    from controllers.registry import make_controller
    from train.distribution import sample_training_scenario
    from train.train import load_hyperparams
    ekw = load_hyperparams("ppo", rollover_gym.ENV_NAME)["env_kwargs"]
    rng = np.random.default_rng([seed, draw])
    env = gym.make(rollover_gym.ENV_ID, scenario=sample_training_scenario(rng, draw),
                   **ekw)
    ctl = make_controller(spec, env)
    obs, info = env.reset(seed=seed * 1000 + draw)
    ctl.reset(seed=seed * 1000 + draw, env_info=info)
    cost = ret = 0.0
    while True:
        obs, r, term, trunc, info = env.step(ctl.act(obs, info))
        cost += info["cost"]
        ret += r
        if term or trunc:
            break
    env.close()
    return spec, cost, ret, bool(info["tip_up"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("controllers", nargs="+", help="bench controller specs")
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write the per-controller results here")
    a = ap.parse_args()
    from controllers.registry import check_controller
    from rollover_gym.bench import mean_ci
    for c in a.controllers:
        check_controller(c)
    jobs = [(c, a.seed, d) for c in a.controllers for d in range(a.episodes)]
    with mp.get_context("spawn").Pool(a.workers) as pool:
        res = pool.map(_episode, jobs)
    print("| controller | episodes | episode cost (mean ± 95 %) | episode return | tip-ups |")
    print("|---|---|---|---|---|")
    table = {}
    for c in a.controllers:
        rows = [r for r in res if r[0] == c]
        (cm, cci), (rm, rci) = mean_ci([r[1] for r in rows]), mean_ci([r[2] for r in rows])
        table[c] = {"episodes": len(rows), "cost_mean": cm, "cost_ci95": cci,
                    "return_mean": rm, "return_ci95": rci, "tip_ups": sum(r[3] for r in rows)}
        print(f"| `{c}` | {len(rows)} | {cm:.3f} ± {cci:.3f} | {rm:.1f} ± {rci:.1f} | "
              f"{sum(r[3] for r in rows)} |")
    if a.json:
        import json
        from pathlib import Path
        Path(a.json).write_text(json.dumps({"seed": a.seed, "episodes": a.episodes,
                                            "controllers": table}, indent=1))


if __name__ == "__main__":
    main()
