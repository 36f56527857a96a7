"""The estimator's warning on the shipped suites, driver only (issue 13): campaign fidelity
(LTR_La RMSE and correlation after the first 3 s), false alarms (the prediction reaches
0.8 on an episode whose truth stays below 0.6), and on the accidents the largest 20 Hz
step of the estimate beyond the truth's own before tip-up and the warning lead (the true
max(|LTR_La|, |LTR_Lo|) reaches 0.8, after the first second's settling, minus the time
the prediction first does).

    python tools/warning_report.py [--inputs preview|extrapolate|hold] [--suite all|campaign|accident]
    python tools/warning_report.py --mismatch     # H, L_r, k_r, m off by +-10 % (seed §3.3)
    python tools/warning_report.py [--mismatch] --offset-correction suspension
                                                  # the online H correction (estimator.offset)
    python tools/warning_report.py --preview-filter pure_pursuit
                                                  # the preview as the driver steers it
The campaign table also gives the prediction's bias: the mean over the steps (after 3 s)
of ltr_pred_max minus the true max(|LTR_La|, |LTR_Lo|) over the next horizon (2 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

SETTLE_S = 1.0        # the truth's start transient on steep slopes (0.87 at t = 0.05 s); the
#                       simulator starts at rest since the damped settle (2026-12-16), kept so
#                       the tables stay comparable with docs/estimator.md until regenerated
SKIP_S = 3.0          # the "after the first 3 s" for RMSE / correlation


MISMATCH = [(k, f) for k in ("H", "L_r", "k_r", "m") for f in (0.9, 1.1)]
WARM_UP = "field_sbend_12kmh_full_boom_high"   # the earlier drive the correction learns on


def episode(args: tuple) -> tuple[str, np.ndarray]:
    """(t, est LTR_La, est LTR_Lo, true LTR_La, true LTR_Lo, ltr_pred_max, tip_up, H scale)
    rows;
    ``args`` = (scenario, inputs[, (parameter, factor)[, offset_correction[, scale0[,
    preview_filter]]]]): with a parameter the estimator runs on maps with that parameter
    off by the factor (a calibration error); scale0 the H correction's start value."""
    name, inputs = args[:2]
    correction = args[3] if len(args) > 3 else "off"
    scale0 = args[4] if len(args) > 4 else 1.0
    pfilter = args[5] if len(args) > 5 else "anticipate"
    from rollover_gym.envs.config import EnvConfig
    from rollover_gym.envs.env import SprayerRolloverEnv
    cfg = EnvConfig()
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(
        cfg.estimator, inputs=inputs, offset_correction=correction, height_scale=scale0,
        preview_filter=pfilter))
    env = SprayerRolloverEnv(scenario=name, config=cfg)
    _, info = env.reset(seed=0)
    if len(args) > 2 and args[2] is not None:
        from estimator_report import ScaledMaps
        est = env.unwrapped.estimator
        est.params_source = ScaledMaps(est.params_source, *args[2])
    rows, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(info["driver_action"])
        e = env.unwrapped._est
        rows.append((env.unwrapped.sim.t_s, e.ltr_la, e.ltr_lo, info["ltr_la_true"],
                     info["ltr_lo_true"], e.ltr_pred_max, float(info["tip_up"]),
                     e.height_scale))
        done = term or trunc or info["tip_up"]
    env.close()
    return name, np.array(rows)


def campaign_row(a: np.ndarray) -> tuple[float, float, bool, float]:
    k = a[:, 0] >= SKIP_S
    e, t = a[k, 1], a[k, 3]
    truth = np.maximum(np.abs(a[:, 3]), np.abs(a[:, 4]))
    false_alarm = bool(truth[a[:, 0] > SETTLE_S].max() < 0.6 and np.any(a[:, 5] >= 0.8))
    return (float(np.sqrt(np.mean((e - t) ** 2))), float(np.corrcoef(e, t)[0, 1]), false_alarm,
            prediction_bias(a))


def prediction_bias(a: np.ndarray, horizon_s: float = 2.0) -> float:
    """Mean of ltr_pred_max minus the truth it predicts, the max of max(|LTR_La|, |LTR_Lo|)
    over the next ``horizon_s`` (as the warning lead's truth; after SKIP_S, while a full
    horizon remains); > 0: the prediction reads high."""
    t, pred, true = a[:, 0], a[:, 5], np.maximum(np.abs(a[:, 3]), np.abs(a[:, 4]))
    dt = float(np.median(np.diff(t)))
    k = int(round(horizon_s / dt))
    idx = [i for i in range(len(t) - k) if t[i] >= SKIP_S]
    if not idx:
        return math.nan
    return float(np.mean([pred[i] - true[i:i + k + 1].max() for i in idx]))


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
    ap.add_argument("--mismatch", action="store_true",
                    help="the lead on the accidents and the false alarms on the road "
                         "campaign with H, L_r, k_r, m off by +-10 %%")
    ap.add_argument("--offset-correction", default="off", choices=["off", "suspension"],
                    help="the estimator's online H correction (estimator.offset)")
    ap.add_argument("--preview-filter", default="anticipate",
                    choices=["anticipate", "pure_pursuit"],
                    help="the preview's curvature (EstimatorConfig.preview_filter)")
    ap.add_argument("--scenarios", default="",
                    help="a suite name (e.g. generated:accident:20:7) run as the campaign "
                         "table instead of the shipped suites")
    args = ap.parse_args()
    if args.mismatch:
        return mismatch(args.inputs, args.workers, args.offset_correction)
    camp = list_scenarios("campaign") if args.suite in ("all", "campaign") else []
    acc = list_scenarios("accident") if args.suite in ("all", "accident") else []
    if args.scenarios:
        camp, acc = list_scenarios(args.scenarios), []
    with ProcessPoolExecutor(args.workers) as ex:
        res = dict(ex.map(episode, [(n, args.inputs, None, args.offset_correction, 1.0,
                                     args.preview_filter) for n in camp + acc]))
    if camp:
        rows = [(n, *campaign_row(res[n])) for n in camp]
        print("| campaign scenario | LTR_La RMSE | corr | false alarm | H scale at the end | "
              "prediction bias |\n|---|---|---|---|---|---|")
        for n, rmse, corr, fa, bias in rows:
            print(f"| {n} | {rmse:.3f} | {corr:.3f} | {'yes' if fa else 'no'} | "
                  f"{res[n][-1, 7]:.3f} | {bias:+.3f} |")
        print(f"\nworst RMSE {max(r[1] for r in rows):.3f}, worst corr "
              f"{min(r[2] for r in rows):.3f}, false alarms {sum(r[3] for r in rows)}, "
              f"prediction bias mean {np.nanmean([r[4] for r in rows]):+.3f}, max "
              f"{np.nanmax([r[4] for r in rows]):+.3f}\n")
    if acc:
        print("| accident | tip-up s | step beyond truth | warning lead s |\n|---|---|---|---|")
        for n in acc:
            excess, lead, tip = accident_row(res[n])
            print(f"| {n} | {tip:.2f} | {excess:.3f} | {lead:+.2f} |")


def mismatch(inputs: str, workers: int, correction: str = "off") -> None:
    """Seed §3.3's next step in closed loop: how the warning moves with a wrong parameter."""
    from rollover_gym.scenarios import list_scenarios
    acc = list_scenarios("accident")
    road = [n for n in list_scenarios("campaign") if n.startswith("road_")]
    cases = [None] + MISMATCH
    with ProcessPoolExecutor(workers) as ex:
        # with the correction on, each case starts from the scale learnt on one earlier
        # drive of the same (mis-parametrised) machine, as a user who keeps est.height.scale
        warm = {c: 1.0 for c in cases}
        if correction != "off":
            learnt = ex.map(episode, [(WARM_UP, inputs, c, correction) for c in cases])
            warm = {c: float(r[1][-1, 7]) for c, r in zip(cases, learnt)}
        jobs = [(n, inputs, c, correction, warm[c]) for c in cases for n in acc + road]
        res = list(ex.map(episode, jobs))
    by = {(j[0], j[2]): r[1] for j, r in zip(jobs, res)}
    print("| parameter | factor | lead on the 3 road accidents s | accidents warned >= 1 s "
          "ahead | false alarms (12 road campaign) | max prediction, road campaign | "
          "RMSE LTR_La, road campaign (worst) | H scale: start / end (road campaign) |")
    print("|---|---|---|---|---|---|---|---|")
    roads = ("acc_road_90deg_25kmh_full", "acc_road_uturn_25kmh_full_high",
             "acc_swerve_25kmh_half")
    for c in cases:
        leads = [accident_row(by[(n, c)])[1] for n in acc]
        road_leads = [accident_row(by[(n, c)])[1] for n in roads]
        fa = sum(campaign_row(by[(n, c)])[2] for n in road)
        pmax = max(float(by[(n, c)][:, 5].max()) for n in road)
        rmse = max(campaign_row(by[(n, c)])[0] for n in road)
        scales = [float(by[(n, c)][-1, 7]) for n in road]
        name, f = c if c else ("nominal", 1.0)
        print(f"| {name} | ×{f:g} | {' / '.join(f'{v:+.2f}' for v in road_leads)} | "
              f"{sum(1 for v in leads if v >= 1.0)}/9 | {fa} | {pmax:.2f} | {rmse:.3f} | "
              f"{warm[c]:.3f} / {min(scales):.3f}-{max(scales):.3f} |")


if __name__ == "__main__":
    main()
