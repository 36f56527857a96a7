"""A scenario's path over its terrain's height map (``rollover-gym scenarios show --png``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_scenario(sc, out_png: Path) -> None:
    """The path over the terrain's height map."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..sim.terrain import Terrain
    xy = sc.route().xy
    pad = 15.0
    x0, x1 = xy[:, 0].min() - pad, xy[:, 0].max() + pad
    y0, y1 = xy[:, 1].min() - pad, xy[:, 1].max() + pad
    X, Y = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(y0, y1, 120))
    Z = Terrain(sc.terrain).height_m(X, Y)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    cs = ax.contourf(X, Y, Z, levels=20, cmap="terrain")
    fig.colorbar(cs, ax=ax, label="terrain height [m]")
    ax.plot(xy[:, 0], xy[:, 1], "k-", lw=2, label="path")
    ax.plot(xy[0, 0], xy[0, 1], "go", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{sc.name} ({sc.suite})\n{sc.description}", fontsize=8)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
