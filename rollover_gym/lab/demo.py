"""The demo: the pure-pursuit driver through a U-turn on a cross-slope (``rollover-gym demo``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator.atomic import save_figure

from ..envs.config import CostConfig
from ..scenarios.route import Path as RoutePath
from ..scenarios.route import Segment
from ..sim import SimConfig, SprayerSim, TerrainConfig
from .drive import drive_route


def demo_config() -> SimConfig:
    """Field with a 12 % cross-slope and gentle bumps, full tank, boom unfolded at 1.5 m."""
    terr = TerrainConfig(kind="field", surface="natural_soil", cross_slope_pct=12.0,
                         bump_amplitude_m=0.04, bump_wavelength_m=8.0, size_m=160.0, seed=7)
    return SimConfig(terrain=terr, tank_fill=1.0, boom_folded=False, boom_height_m=1.5,
                     x_m=-30.0, y_m=0.0, heading_rad=0.0)


def run_demo(speed_kmh: float = 12.0, seed: int = 0) -> dict[str, np.ndarray]:
    """Drive the demo U-turn with the pure-pursuit driver; returns the recorded channels."""
    cfg = demo_config()
    sim = SprayerSim(cfg, seed=seed)
    route = RoutePath([Segment("straight", 30.0), Segment("arc", radius_m=9.0, angle_deg=180.0),
                       Segment("straight", 30.0)], x0=cfg.x_m, y0=cfg.y_m)
    rec: dict[str, list[float]] = {}

    def record(tr) -> None:
        meas = sim.read_sensors()
        row = {"t_s": tr.t_s, "speed_mps": meas["speed_mps"], "acc_x_mps2": meas["acc_x_mps2"],
               "acc_y_mps2": meas["acc_y_mps2"], "acc_z_mps2": meas["acc_z_mps2"],
               "yaw_rate_radps": meas["yaw_rate_radps"], "roll_rad": meas["roll_rad"],
               "pitch_rad": meas["pitch_rad"], "yaw_rad": meas["yaw_rad"],
               "steer_rad": meas["steer_rad"], "cylinder_output_m": meas["cylinder_output_m"],
               "tank_fill": meas["tank_fill"], "x_m": meas["rtk_x_m"], "y_m": meas["rtk_y_m"],
               "vel_lat_mps": meas["vel_lat_mps"],
               **{f"bellows_{c}_m": meas[f"bellows_{c}_m"] for c in ("fl", "fr", "rl", "rr")},
               "ltr_la_true": tr.ltr_la, "ltr_lo_true": tr.ltr_lo,
               "tip_up": float(tr.tip_up), "rollover": float(tr.rollover)}
        for k, val in row.items():
            rec.setdefault(k, []).append(val)
    try:
        drive_route(sim, route, speed_kmh / 3.6, lambda t: cfg.boom_height_m,
                    int(60 * cfg.ctrl_hz), record, stop_at_end=True)
    finally:
        sim.close()
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["path_xy"] = route.xy
    return out


def plot_demo(rec: dict[str, np.ndarray], out_png: Path,
              ltr_limit: float = CostConfig().ltr_limit) -> None:
    """Trajectory coloured by |LTR_La| and the two LTR traces against the limit."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    ax = axes[0]
    ax.plot(rec["path_xy"][:, 0], rec["path_xy"][:, 1], "k--", lw=1, label="path")
    sc = ax.scatter(rec["x_m"], rec["y_m"], c=np.abs(rec["ltr_la_true"]), s=6, cmap="inferno_r",
                    vmin=0, vmax=1)
    fig.colorbar(sc, ax=ax, label="|LTR_La| (true)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (uphill +y, 12 % cross-slope)")
    ax.set_title("Trajectory (RTK)")
    ax.legend(loc="lower left")
    for ax, key, name in ((axes[1], "ltr_la_true", "LTR_La"), (axes[2], "ltr_lo_true", "LTR_Lo")):
        ax.plot(rec["t_s"], rec[key], "r", label=f"{name} (simulated strain gauges)")
        ax.axhline(ltr_limit, color="grey", ls=":", lw=1)
        ax.axhline(-ltr_limit, color="grey", ls=":", lw=1)
        ax.set_ylim(-1.05, 1.05)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left")
    fig.suptitle("rollover-gym demo: U-turn (R = 9 m, 12 km/h) on a 12 % cross-slope, "
                 "tank full, boom unfolded 36 m at 1.5 m")
    fig.tight_layout()
    save_figure(fig, out_png, dpi=110)
    plt.close(fig)


def summary_line(rec: dict[str, np.ndarray]) -> str:
    return (f"demo: {rec['t_s'][-1]:.1f} s, max |LTR_La| = {np.max(np.abs(rec['ltr_la_true'])):.3f}, "
            f"max |LTR_Lo| = {np.max(np.abs(rec['ltr_lo_true'])):.3f}, "
            f"tip-up: {'yes' if rec['tip_up'].any() else 'no'}, "
            f"rollover: {'yes' if rec['rollover'].any() else 'no'}")
