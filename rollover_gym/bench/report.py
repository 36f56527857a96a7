"""The benchmark's outputs: episodes.csv and the plots (the Markdown summary is in
:mod:`.summary`, the HTML report in :mod:`.html`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from estimator.atomic import atomic_write_text, real_dir, save_figure

from .runner import COLUMNS, Job, trace_name


def write_csv(rows: list[dict], path: Path) -> None:
    import csv
    import io
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k)) for k in COLUMNS})
    atomic_write_text(path, buf.getvalue())


def _fmt(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


def plot_outputs(rows: list[dict], trace_dir: Path, out_dir: Path,
                 ltr_limit: float | None = None) -> list[Path]:
    """Estimated vs true LTR per scenario (seed Figure 12 style, first controller, first
    seed), trajectories on the terrain, and the LTR traces of all controllers on each
    accident scenario against the run's ``ltr_limit`` (default: the default config's)."""
    import matplotlib
    matplotlib.use("Agg")

    from ..envs.config import CostConfig
    limit = CostConfig().ltr_limit if ltr_limit is None else ltr_limit
    written = []
    real_dir(out_dir)
    ok = [r for r in rows if not r["error"]]
    scenarios = list(dict.fromkeys((r["suite"], r["scenario"]) for r in ok))
    for suite, name in scenarios:
        rs = [r for r in ok if r["scenario"] == name]
        seed = min(r["seed"] for r in rs)
        rs = [r for r in rs if r["seed"] == seed]
        tr = {r["controller"]: np.load(trace_dir / trace_name(Job(r["controller"], suite, name, seed)))
              for r in rs}
        written.append(_plot_ltr(tr, name, seed, out_dir / f"ltr_{name}.png"))
        written.append(_plot_trajectories(tr, name, out_dir / f"trajectory_{name}.png"))
        if suite == "accident":
            written.append(_plot_accident(tr, name, limit, out_dir / f"accident_{name}.png"))
    return written


def _plot_ltr(tr: dict, name: str, seed: int, path: Path) -> Path:
    """Estimated (and the user's) vs true LTR of the first controller."""
    import matplotlib.pyplot as plt
    first = next(iter(tr))
    d = tr[first]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, k in zip(axs, ("la", "lo")):
        ax.plot(d["t_s"], d[f"ltr_{k}_true"], "k-", lw=1.2, label="true (strain gauges)")
        ax.plot(d["t_s"], d[f"ltr_{k}"], "r--", lw=1.0, label="estimated")
        if "user_ltr_la" in d:
            ax.plot(d["t_s"], d[f"user_ltr_{k}"], "b:", lw=1.0, label="user estimator")
        ax.set_ylabel(f"LTR_{'La' if k == 'la' else 'Lo'} [-]")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axs[0].set_title(f"{name}: estimated vs true LTR ({first}, seed {seed})", fontsize=9)
    axs[1].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
    return path


STYLES = ("-", "--", "-.", ":")        # per controller, so that overlapping runs stay visible
FLAT_TERRAIN_M = 0.05                  # below this height range the terrain is not coloured


def _styles(tr: dict) -> dict[str, dict]:
    """Line style per controller; a run identical to an earlier one says so in its label."""
    out, seen = {}, []
    for i, (c, t) in enumerate(tr.items()):
        same = next((s for s, u in seen if len(u["x_m"]) == len(t["x_m"])
                     and np.array_equal(u["x_m"], t["x_m"]) and np.array_equal(u["y_m"], t["y_m"])),
                    None)
        out[c] = dict(ls=STYLES[i % len(STYLES)], lw=2.4 - 0.4 * (i % 4),
                      label=c if same is None else f"{c} (= {same})")
        seen.append((c, t))
    return out


def _plot_trajectories(tr: dict, name: str, path: Path) -> Path:
    """Every controller's trajectory over the scenario's terrain (coloured by height only
    where it is not flat), legend outside the axes."""
    import matplotlib.pyplot as plt

    from ..scenarios import load
    from ..sim.terrain import Terrain
    sc = load(name)
    xy = sc.route().xy
    allx = np.concatenate([xy[:, 0]] + [t["x_m"] for t in tr.values()])
    ally = np.concatenate([xy[:, 1]] + [t["y_m"] for t in tr.values()])
    X, Y = np.meshgrid(np.linspace(allx.min() - 10, allx.max() + 10, 100),
                       np.linspace(ally.min() - 10, ally.max() + 10, 100))
    Z = Terrain(sc.terrain).height_m(X, Y)
    fig, ax = plt.subplots(figsize=(7, 6))
    if float(np.ptp(Z)) > FLAT_TERRAIN_M:
        cs = ax.contourf(X, Y, Z, levels=16, cmap="terrain")
        fig.colorbar(cs, ax=ax, label="terrain height [m]", fraction=0.04)
    ax.plot(xy[:, 0], xy[:, 1], color="0.3", ls=(0, (1, 1)), lw=1, label="path")
    styles = _styles(tr)
    for c, t in tr.items():
        st = styles[c]
        ax.plot(t["x_m"], t["y_m"], ls=st["ls"], lw=st["lw"], label=st["label"])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
              frameon=False)
    ax.set_title(f"{name}: trajectories", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
    return path


def _plot_accident(tr: dict, name: str, ltr_limit: float, path: Path) -> Path:
    """max(|LTR_La|, |LTR_Lo|) of every controller against the limit."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 3.5))
    styles = _styles(tr)
    for c, t in tr.items():
        ax.plot(t["t_s"], np.maximum(np.abs(t["ltr_la_true"]), np.abs(t["ltr_lo_true"])),
                ls=styles[c]["ls"], lw=styles[c]["lw"] * 0.6, label=styles[c]["label"])
    ax.axhline(ltr_limit, color="r", ls=":", lw=1, label=f"limit {ltr_limit:g}")
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max(|LTR_La|, |LTR_Lo|) true [-]")
    ax.set_title(f"{name}: all preventers", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
    return path
