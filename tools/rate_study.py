"""Issue 15.2: the driver alone on every shipped scenario at several physics rates, the
truth's max |dLTR| against the highest rate up to wheel lift, events and wall time.

    python tools/rate_study.py --rates 120,160,240,480 [--workers 2] [--out out/rates.json]

Each scenario is run with ``options={"config": {"sim": {"sim_hz": r}}}``, seed 0. The
window ends at the first step where either run reaches max(|LTR_La|, |LTR_Lo|) >= 0.9
(wheel lift follows; after it the traces part chaotically). Prints one line per rate and
suite; docs/benchmarks.md has the 2026-12-16 table.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np

LIFT_LTR = 0.9
EVENTS = ("tip_up", "rollover", "boom_strike", "left_field", "is_success")


def run(name: str, hz: int, seed: int = 0) -> dict:
    import rollover_gym
    env = gym.make(rollover_gym.ENV_ID, scenario=name, action_mode="residual")
    t0 = time.perf_counter()
    env.reset(seed=seed, options={"config": {"sim": {"sim_hz": hz}}})
    a = np.zeros(3, np.float32)
    la, lo, ev = [], [], {}
    while True:
        _, _, term, trunc, info = env.step(a)
        la.append(info["ltr_la_true"])
        lo.append(info["ltr_lo_true"])
        for k in EVENTS:
            if info[k] and k not in ev:
                ev[k] = round(info["t_s"], 2)
        if term or trunc:
            break
    env.close()
    return dict(name=name, hz=hz, la=la, lo=lo, ev=ev, wall=time.perf_counter() - t0)


def max_difference(x: dict, ref: dict) -> float:
    a = np.maximum(np.abs(ref["la"]), np.abs(ref["lo"]))
    b = np.maximum(np.abs(x["la"]), np.abs(x["lo"]))
    n = min(len(a), len(b))
    lift = np.nonzero((a[:n] >= LIFT_LTR) | (b[:n] >= LIFT_LTR))[0]
    m = int(lift[0]) if len(lift) else n
    if m == 0:
        return 0.0
    d = np.maximum(np.abs(np.subtract(x["la"][:m], ref["la"][:m])),
                   np.abs(np.subtract(x["lo"][:m], ref["lo"][:m])))
    return float(d.max())


def main() -> None:
    from rollover_gym.scenarios import list_scenarios
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rates", default="120,160,240,480")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rates = [int(r) for r in args.rates.split(",")]
    ref_hz = max(rates)
    suites = {"accident": list_scenarios("accident"), "campaign": list_scenarios("campaign"),
              "static": [s for s in list_scenarios(None) if s.startswith("static")]}
    jobs = [(n, r) for names in suites.values() for n in names for r in rates]
    with ProcessPoolExecutor(args.workers) as ex:
        res = {(d["name"], d["hz"]): d for d in ex.map(run, *zip(*jobs))}
    if args.out:
        with open(args.out, "w") as f:
            json.dump([res[k] for k in jobs], f)
    for r in rates:
        if r == ref_hz:
            continue
        for suite, names in suites.items():
            diffs = {n: max_difference(res[n, r], res[n, ref_hz]) for n in names}
            worst = max(diffs, key=diffs.get)
            changed = [n for n in names if set(res[n, r]["ev"]) != set(res[n, ref_hz]["ev"])]
            print(f"{r:4d} Hz {suite:9s} max |dLTR| {diffs[worst]:.4f} ({worst}); "
                  f"event kinds changed: {changed or 'none'}")
        wall = sum(res[n, r]["wall"] for n, _ in jobs if _ == r)
        wall_ref = sum(res[n, 240]["wall"] for n, _ in jobs if _ == 240) if 240 in rates else wall
        print(f"{r:4d} Hz wall {wall:.0f} s (x{wall_ref / wall:.2f} vs 240 Hz)")


if __name__ == "__main__":
    main()
