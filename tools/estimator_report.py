"""Regenerate the numbers and figures of docs/estimator.md.

Run: ``python tools/estimator_report.py [--out docs]`` (about 4 minutes on 2 cores).
Prints markdown tables; writes docs/figures/est_*.png and docs/figures/tornado.png.
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from estimator import LTREstimator, ParamMaps
from estimator.offline import plot_estimate
from rollover_gym import Command, SimConfig, SprayerSim
from rollover_gym.lab.estimator_eval import manoeuvre, manoeuvres, run, scores

PERTURB = [("H", 0.9), ("H", 1.1), ("L_r", 0.9), ("L_r", 1.1), ("T", 0.95), ("T", 1.05),
           ("m", 0.9), ("m", 1.1), ("k_r", 0.7), ("k_r", 1.3), ("b_r", 0.5), ("b_r", 1.5),
           ("I_x", 0.7), ("I_x", 1.3), ("C0", 0.5), ("C0", 2.0)]


class ScaledMaps(ParamMaps):
    """The shipped maps with one parameter off by a factor (a parameter error)."""

    def __init__(self, base: ParamMaps, name: str, factor: float):
        super().__init__(base.data, base.source)
        self.name, self.factor = name, factor

    def at(self, tank_fill, boom_folded, cylinder_x_m):
        p = super().at(tank_fill, boom_folded, cylinder_x_m)
        if self.name == "L_r":
            L = p.L_f + p.L_r
            return type(p)(**{**p.to_dict(), "L_r": p.L_r * self.factor,
                              "L_f": L - p.L_r * self.factor})
        if self.name == "T":
            return p.scaled(T_l=self.factor, T_r=self.factor)
        return p.scaled(**{self.name: self.factor})


def _run(args):
    name, variant, pert = args
    base = ParamMaps.load()
    c0 = 5.0
    maps = base
    if pert is not None:
        if pert[0] == "C0":
            c0 *= pert[1]
        else:
            maps = ScaledMaps(base, *pert)
    tr = run(manoeuvre(name), maps, variant=variant, c0_per_newton=c0)
    return name, variant, pert, scores(tr), tr


def static_table() -> list[str]:
    maps = ParamMaps.load()
    rows = ["| tank | boom | tilt roll / pitch ° | LTR_La true | est | LTR_Lo true | est |",
            "|---|---|---|---|---|---|---|"]
    for fill in (0.0, 0.5, 1.0):
        for folded in (True, False):
            for r, p in ((5.0, 0.0), (0.0, 4.0), (8.0, 3.0)):
                sim = SprayerSim(SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=1.3,
                                           settle_s=0.0, ctrl_hz=80))
                sim.set_platform_tilt(math.radians(r), math.radians(p))
                est = LTREstimator(maps, boom_folded=folded)
                for _ in range(80 * 8):
                    tr = sim.step(Command(0.0, 0.0, 1.3))
                    e = est.update(sim.read_sensors())
                sim.close()
                rows.append(f"| {fill:.0%} | {'folded' if folded else 'unfolded'} | {r:g} / {p:g} | "
                            f"{tr.ltr_la:.3f} | {e.ltr_la:.3f} | {tr.ltr_lo:.3f} | {e.ltr_lo:.3f} |")
    return rows


def convergence(tr, c_eff: float) -> float:
    """First time after which |C - C_eff| <= 20 % of C_eff for the rest of the run."""
    ok = np.abs(tr.C - c_eff) <= 0.2 * c_eff
    if not ok[-1]:
        return math.inf
    bad = np.nonzero(~ok)[0]
    return float(tr.t_s[bad[-1] + 1]) if len(bad) else float(tr.t_s[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="docs", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    fig = args.out / "figures"
    names = [m.name for m in manoeuvres()]
    jobs = [(n, v, None) for v in ("corrected", "seed") for n in names]
    jobs += [(n, "corrected", p) for p in PERTURB for n in names]
    jobs += [(n, "seed", ("b_r", f)) for f in (0.5, 1.5) for n in names]
    with ProcessPoolExecutor(args.workers) as ex:
        results = list(ex.map(_run, jobs))
    nominal = {(n, v): (sc, tr) for n, v, p, sc, tr in results if p is None}

    print("## Manoeuvre set (noise on, estimator at 80 Hz)\n")
    print("| manoeuvre | variant | LTR_La RMSE | offset | corr | lag s | LTR_Lo RMSE | offset | corr |"
          " lag s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in names:
        for v in ("corrected", "seed"):
            sc = nominal[(n, v)][0]
            la, lo = sc["la"], sc["lo"]
            print(f"| {n} | {v} | {la['rmse']:.3f} | {la['offset']:+.3f} | {la['corr']:.3f} | "
                  f"{la['lag_s']:.2f} | {lo['rmse']:.3f} | {lo['offset']:+.3f} | {lo['corr']:.3f} | "
                  f"{lo['lag_s']:.2f} |")
        tr = nominal[(n, "corrected")][1]
        plot_estimate({"t_s": tr.t_s, "ltr_la": tr.ltr_la, "ltr_lo": tr.ltr_lo,
                       "ltr_la_true": tr.ltr_la_true, "ltr_lo_true": tr.ltr_lo_true},
                      fig / f"est_{n}.png", f"{n}: {manoeuvre(n).description}")

    print("\n## Observer on the steady turns\n")
    print("| manoeuvre | C_eff kN/rad | C estimated (2nd half) | error | beta error ° | "
          "convergence s |")
    print("|---|---|---|---|---|---|")
    for n in ("turn_13kmh", "turn_25kmh"):
        m = manoeuvre(n)
        tr = nominal[(n, "corrected")][1]
        c_eff = 6.0 * m.config.machine.total_mass_kg(m.config.tank_fill) * 9.81 / 2
        k = len(tr.t_s) // 2
        c = float(np.mean(tr.C[k:]))
        db = float(np.degrees(np.mean(tr.beta[k:] - tr.beta_true[k:])))
        print(f"| {n} | {c_eff / 1e3:.0f} | {c / 1e3:.0f} | {c / c_eff - 1:+.1%} | {db:+.2f} | "
              f"{convergence(tr, c_eff):.1f} |")

    print("\n## Sensitivity (mean LTR_La RMSE over the manoeuvre set)\n")
    base = {v: np.mean([nominal[(n, v)][0]["la"]["rmse"] for n in names]) for v in ("corrected", "seed")}
    base_lo = np.mean([nominal[(n, "corrected")][0]["lo"]["rmse"] for n in names])
    print(f"nominal: corrected {base['corrected']:.4f} (LTR_Lo {base_lo:.4f}), seed {base['seed']:.4f}\n")
    print("| parameter | factor | variant | LTR_La RMSE | change | LTR_Lo RMSE | change |")
    print("|---|---|---|---|---|---|---|")
    tornado = {}
    for pert in PERTURB:
        for v in ("corrected", "seed"):
            rs = [sc for n, vv, p, sc, _ in results if p == pert and vv == v]
            if not rs:
                continue
            la = np.mean([s["la"]["rmse"] for s in rs])
            lo = np.mean([s["lo"]["rmse"] for s in rs])
            b_lo = base_lo if v == "corrected" else np.mean([nominal[(n, v)][0]["lo"]["rmse"] for n in names])
            print(f"| {pert[0]} | ×{pert[1]:g} | {v} | {la:.4f} | {la - base[v]:+.4f} | {lo:.4f} | "
                  f"{lo - b_lo:+.4f} |")
            tornado.setdefault((pert[0], v), []).append((pert[1], la - base[v]))
    _tornado(tornado, fig / "tornado.png")


def _tornado(data, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = sorted(data, key=lambda k: max(abs(d) for _, d in data[k]))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, k in enumerate(keys):
        for f, d in data[k]:
            ax.barh(i, d, color="tab:red" if f > 1 else "tab:blue", alpha=0.8)
    ax.set_yticks(range(len(keys)))
    labels = {"H": "H ±10 %", "L_r": "L_r ±10 %", "T": "T ±5 %", "m": "m ±10 %",
              "k_r": "k_r ±30 %", "b_r": "b_r ±50 %", "I_x": "I_x ±30 %", "C0": "C init ×0.5/×2"}
    ax.set_yticklabels([f"{labels[k[0]]} ({k[1]})" for k in keys], fontsize=8)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("change of the mean LTR_La RMSE (blue: factor < 1, red: > 1)")
    ax.set_title("Sensitivity of the LTR_La error to parameter errors")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
    print("\n## Static tilts (seed §2.4.1 configurations, boom at 1.3 m, noise on)\n")
    print("\n".join(static_table()))
