"""The estimator's warning on the shipped suites, driver only (issue 13): campaign fidelity
(LTR_La RMSE and correlation after the first 3 s), false alarms (the prediction reaches
0.8 on an episode whose truth stays below 0.6), and on the accidents the largest 20 Hz
step of the estimate beyond the truth's own before tip-up and the warning lead (the true
max(|LTR_La|, |LTR_Lo|) reaches 0.8, after the first second's settling, minus the time
the prediction first does).

    python tools/warning_report.py [--inputs preview|extrapolate|hold] [--suite all|campaign|accident]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

SETTLE_S = 1.0        # the truth's start transient on steep slopes (0.87 at t = 0.05 s)
SKIP_S = 3.0          # the "after the first 3 s" for RMSE / correlation


def episode(args: tuple[str, str]) -> tuple[str, np.ndarray]:
    """(t, est LTR_La, est LTR_Lo, true LTR_La, true LTR_Lo, ltr_pred_max, tip_up) rows."""
    name, inputs = args
    from rollover_gym.envs.config import EnvConfig
    from rollover_gym.envs.env import SprayerRolloverEnv
    cfg = EnvConfig()
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, inputs=inputs))
    env = SprayerRolloverEnv(scenario=name, config=cfg)
    _, info = env.reset(seed=0)
    rows, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(info["driver_action"])
        e = env.unwrapped._est
        rows.append((env.unwrapped.sim.t_s, e.ltr_la, e.ltr_lo, info["ltr_la_true"],
                     info["ltr_lo_true"], e.ltr_pred_max, float(info["tip_up"])))
        done = term or trunc or info["tip_up"]
    env.close()
    return name, np.array(rows)


def campaign_row(a: np.ndarray) -> tuple[float, float, bool]:
    k = a[:, 0] >= SKIP_S
    e, t = a[k, 1], a[k, 3]
    truth = np.maximum(np.abs(a[:, 3]), np.abs(a[:, 4]))
    false_alarm = bool(truth[a[:, 0] > SETTLE_S].max() < 0.6 and np.any(a[:, 5] >= 0.8))
    return float(np.sqrt(np.mean((e - t) ** 2))), float(np.corrcoef(e, t)[0, 1]), false_alarm


def accident_row(a: np.ndarray) -> tuple[float, float, float]:
    """(largest step beyond the truth's before tip-up, warning lead [s], tip-up time [s])."""
    t = a[:, 0]
    tip = np.nonzero(a[:, 6] > 0)[0]
    end = tip[0] if tip.size else len(t)
    excess = float(np.max(np.abs(np.diff(a[:end, 1])) - np.abs(np.diff(a[:end, 3])))) \
        if end > 1 else 0.0
    truth = np.maximum(np.abs(a[:, 3]), np.abs(a[:, 4]))
    it = np.nonzero((truth >= 0.8) & (t > SETTLE_S))[0]
    ip = np.nonzero(a[:, 5] >= 0.8)[0]
    lead = t[it[0]] - t[ip[0]] if it.size and ip.size else math.nan
    return excess, lead, (t[tip[0]] if tip.size else math.nan)


def main() -> None:
    from rollover_gym.scenarios import list_scenarios
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", default="preview", choices=["preview", "extrapolate", "hold"])
    ap.add_argument("--suite", default="all", choices=["all", "campaign", "accident"])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    camp = list_scenarios("campaign") if args.suite in ("all", "campaign") else []
    acc = list_scenarios("accident") if args.suite in ("all", "accident") else []
    with ProcessPoolExecutor(args.workers) as ex:
        res = dict(ex.map(episode, [(n, args.inputs) for n in camp + acc]))
    if camp:
        rows = [(n, *campaign_row(res[n])) for n in camp]
        print("| campaign scenario | LTR_La RMSE | corr | false alarm |\n|---|---|---|---|")
        for n, rmse, corr, fa in rows:
            print(f"| {n} | {rmse:.3f} | {corr:.3f} | {'yes' if fa else 'no'} |")
        print(f"\nworst RMSE {max(r[1] for r in rows):.3f}, worst corr "
              f"{min(r[2] for r in rows):.3f}, false alarms {sum(r[3] for r in rows)}\n")
    if acc:
        print("| accident | tip-up s | step beyond truth | warning lead s |\n|---|---|---|---|")
        for n in acc:
            excess, lead, tip = accident_row(res[n])
            print(f"| {n} | {tip:.2f} | {excess:.3f} | {lead:+.2f} |")


if __name__ == "__main__":
    main()
