"""Ship a trained PPO run and write docs/training.md (learning curves + evaluation).

    python tools/training_doc.py runs/ppo_shipped_s0 [--ship] [--no-eval]

--ship copies final_model.zip / obs_norm.npz of the run into train/policies/ppo.zip and
ppo_obs_norm.npz (the policy SB3Controller.from_pretrained loads). The evaluation runs
the benchmark on the accident suite with held-out seeds 1000-1001 (training used seeds
< 1000 and other scenarios) for driver, mpc and ppo, and on the campaign suite (seed 1000)
for driver and ppo.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def curves(run: Path, png: Path) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = list(csv.DictReader(open(run / "progress.csv")))

    def col(k):
        x = [float(r["time/total_timesteps"]) for r in rows if r.get(k)]
        y = [float(r[k]) for r in rows if r.get(k)]
        return np.array(x), np.array(y)
    fig, axs = plt.subplots(1, 3, figsize=(13, 3.5))
    for ax, (k, lab) in zip(axs, (("rollout/ep_rew_mean", "episode return (reward - lambda cost)"),
                                  ("lagrangian/episode_cost", "episode cost"),
                                  ("lagrangian/multiplier", "Lagrange multiplier lambda"))):
        x, y = col(k)
        ax.plot(x, y, lw=1)
        if k == "lagrangian/episode_cost" and len(y) > 5:
            ax.plot(x, np.convolve(y, np.ones(5) / 5, mode="same"), lw=2, label="5-pt mean")
            ax.legend(fontsize=7)
        ax.set_xlabel("env steps")
        ax.set_title(lab, fontsize=9)
        ax.grid(alpha=0.3)
    ev = run / "evaluations.npz"
    if ev.is_file():
        d = np.load(ev)
        axs[0].plot(d["timesteps"], d["results"].mean(axis=1), "o-", ms=3, label="eval (deterministic)")
        axs[0].legend(fontsize=7)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)
    x, c = col("lagrangian/episode_cost")
    return {"rollouts": len(rows), "final_cost_mean_last5": float(np.mean(c[-5:])) if len(c) else None}


def dagger_curves(run: Path, validation: Path, png: Path) -> list[dict]:
    """The shipped (imitation) policy's learning curves: per DAgger iteration the samples,
    the imitation loss, and the episode return and cost on validation draws of the training
    distribution (``tools/training_cost.py --json``; the controller specs
    ``sb3(RUN/iterK)``, the last iteration being ``sb3(RUN)``)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    hist = json.loads((run / "train_stats.json").read_text())["history"]
    val = json.loads(validation.read_text())["controllers"]
    rows = []
    for h in hist:
        it = h["iteration"]
        key = f"sb3({run})" if it == len(hist) - 1 else f"sb3({run}/iter{it})"
        v = val.get(key)
        if v is None:
            raise SystemExit(f"{validation}: no validation result for {key}")
        rows.append({**h, **v})
    it = [r["iteration"] for r in rows]
    fig, axs = plt.subplots(1, 3, figsize=(13, 3.5))
    axs[0].semilogy(it, [r["loss_last"] for r in rows], "o-")
    axs[0].set_title("imitation loss (MSE of the residual, normalised)", fontsize=9)
    for ax, k, lab in ((axs[1], "return", "validation episode return (mean ± 95 %)"),
                       (axs[2], "cost", "validation episode cost (mean ± 95 %)")):
        ax.errorbar(it, [r[f"{k}_mean"] for r in rows], [r[f"{k}_ci95"] for r in rows],
                    fmt="o-", capsize=3)
        ax.set_title(lab, fontsize=9)
    for r in rows:
        axs[2].annotate(f"{r['tip_ups']} tip-up(s)", (r["iteration"], r["cost_mean"]),
                        fontsize=7, textcoords="offset points", xytext=(4, 6))
    for ax in axs:
        ax.set_xlabel("DAgger iteration (0 = behaviour cloning)")
        ax.set_xticks(it)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--ship", action="store_true")
    ap.add_argument("--png", default="training_ppo.png", help="figure name in docs/figures")
    ap.add_argument("--no-eval", action="store_true")
    ap.add_argument("--validation", default=None,
                    help="tools/training_cost.py --json output: draw the DAgger curves")
    args = ap.parse_args()
    run = Path(args.run)
    if args.ship:
        dst = ROOT / "train" / "policies"
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy(run / "final_model.zip", dst / "ppo.zip")
        shutil.copy(run / "obs_norm.npz", dst / "ppo_obs_norm.npz")
        cfg = (run / "config.yml").read_text()
        (dst / "ppo_config.json").write_text(json.dumps({"config_yml": cfg}, indent=1))
        print(f"shipped {dst / 'ppo.zip'} ({(dst / 'ppo.zip').stat().st_size} bytes)")
    info = curves(run, ROOT / "docs" / "figures" / args.png) if (run / "progress.csv").is_file() else {}
    if args.validation:
        for r in dagger_curves(run, Path(args.validation), ROOT / "docs" / "figures" / args.png):
            print(f"iteration {r['iteration']}: {r['samples']} samples, loss "
                  f"{r['loss_last']:.2e}, return {r['return_mean']:.1f} ± {r['return_ci95']:.1f}"
                  f", cost {r['cost_mean']:.3f} ± {r['cost_ci95']:.3f}, {r['tip_ups']} tip-ups")
    stats = json.loads((run / "train_stats.json").read_text())
    eval_md = "(evaluation not run)"
    if not args.no_eval:
        from rollover_gym.bench import bench, summarise
        # held-out seeds; the MPC beside it on the accident suite (its campaign numbers
        # are in docs/results.md: 2 x 48 MPC episodes would take ~10 min more)
        acc, _ = bench(["accident"], ["driver", "mpc", "ppo"], [1000, 1001], workers=2,
                       out_dir=str(ROOT / "out" / "training_eval_accident"), plots=False,
                       progress=False)
        camp, _ = bench(["campaign"], ["driver", "ppo"], [1000], workers=2,
                        out_dir=str(ROOT / "out" / "training_eval_campaign"), plots=False,
                        progress=False)
        eval_md = summarise(acc) + "\n" + summarise(camp)
    (ROOT / "out").mkdir(exist_ok=True)
    (ROOT / "out" / "training_doc.json").write_text(json.dumps({**info, **stats}, indent=1))
    print(json.dumps({k: v for k, v in {**info, **stats}.items() if k != "multiplier_history"}))
    print(eval_md)
    (ROOT / "out" / f"training_eval_{run.name}.md").write_text(eval_md)


if __name__ == "__main__":
    sys.exit(main())
