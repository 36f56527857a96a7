"""Replay a recorded log in the simulator (seed, Abstract: "recorded displacements replayed
by simulation") and run the estimator on the replayed sensors.

The log (the estimator's CSV format, :mod:`estimator.logformat`) gives the commands: the
recorded speed, steering angle and boom cylinder output (converted to the boom height by
the parallelogram, ``MachineParams.boom_height_from_cylinder_m``), read one control
period ahead (the steering and boom servos lag the command by about that much) and the
speed one drive time constant ahead (the first-order speed loop's lag), and the initial pose
(first row of ``x_m``, ``y_m``, ``yaw_rad`` when present) and tank fill. The terrain and
the boom state come from a scenario (``--scenario``) or the demo's field (default), since
a log does not carry them. Outputs: the replayed truth (simulated strain gauges), the
estimator's LTR on the replayed sensors, and the log's own reference channels when it
has them.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from estimator import LTREstimator, ParamMaps
from estimator.atomic import real_dir, save_figure
from estimator.logformat import LogFormatError, read_log, write_csv_atomic

from ..sim import Command, SimConfig, SprayerSim


def _config(cols: dict, scenario: str | None) -> SimConfig:
    if scenario in (None, "demo"):
        from .demo import demo_config
        cfg = demo_config()
    else:
        from ..scenarios import load
        sc = load(scenario)
        cfg = SimConfig(terrain=sc.terrain, boom_folded=sc.boom_folded,
                        boom_height_m=sc.boom_height_m, x_m=sc.x_m, y_m=sc.y_m,
                        heading_rad=sc.heading_rad)
    m = cfg.machine
    h0 = m.boom_height_from_cylinder_m(float(cols["cylinder_output_m"][0]))
    upd = dict(tank_fill=float(np.clip(cols["tank_fill"][0], 0.0, 1.0)),
               boom_height_m=float(np.clip(h0, m.boom_height_min_m, m.boom_height_max_m)),
               settle_s=1.0)
    if "x_m" in cols and "y_m" in cols:
        upd.update(x_m=float(cols["x_m"][0]), y_m=float(cols["y_m"][0]),
                   heading_rad=float(cols["yaw_rad"][0]))
    return dataclasses.replace(cfg, **upd)


def replay_log(path, scenario: str | None = None, seed: int = 0) -> dict[str, np.ndarray]:
    """Replay ``path``; returns the columns t_s, x_m, y_m, ltr_la_true, ltr_lo_true (the
    replay's truth), ltr_la, ltr_lo (the estimator on the replay), and log_ltr_la_true /
    log_ltr_lo_true / log_x_m / log_y_m when the log has those channels."""
    cols = read_log(path)
    cfg = _config(cols, scenario)
    m = cfg.machine
    t_log = cols["t_s"] - cols["t_s"][0]
    dt = 1.0 / cfg.ctrl_hz
    n = int(math.floor(t_log[-1] / dt))
    if n < 1:
        raise LogFormatError(f"{path}: shorter than one control period ({dt} s)")
    sim = SprayerSim(cfg, seed=seed)
    est = LTREstimator(ParamMaps.load(), boom_folded=cfg.boom_folded)
    out: dict[str, list] = {k: [] for k in ("t_s", "x_m", "y_m", "ltr_la_true", "ltr_lo_true",
                                            "ltr_la", "ltr_lo", "tip_up")}
    try:
        for k in range(n):
            t_cmd = min((k + 1) * dt, t_log[-1])        # one control period ahead (lag)
            # the speed loop lags its command by its time constant: lead it by as much
            t_v = min((k + 1) * dt + m.drive_time_constant_s, t_log[-1])
            v = float(np.interp(t_v, t_log, cols["speed_mps"]))
            d = float(np.interp(t_cmd, t_log, cols["steer_rad"]))
            x = float(np.interp(t_cmd, t_log, cols["cylinder_output_m"]))
            h = float(np.clip(m.boom_height_from_cylinder_m(x), m.boom_height_min_m,
                              m.boom_height_max_m))
            tr = sim.step(Command(float(np.clip(v, 0.0, m.speed_max_mps)),
                                  float(np.clip(d, -m.steer_max_rad, m.steer_max_rad)), h))
            e = est.update(sim.read_sensors())
            for key, val in (("t_s", tr.t_s), ("x_m", tr.position_m[0]),
                             ("y_m", tr.position_m[1]), ("ltr_la_true", tr.ltr_la),
                             ("ltr_lo_true", tr.ltr_lo), ("ltr_la", e.ltr_la),
                             ("ltr_lo", e.ltr_lo), ("tip_up", float(tr.tip_up))):
                out[key].append(float(val))
            if tr.rollover:
                break
    finally:
        sim.close()
    res = {k: np.asarray(v) for k, v in out.items()}
    for key in ("ltr_la_true", "ltr_lo_true", "x_m", "y_m"):
        if key in cols and np.all(np.isfinite(cols[key])):
            res[f"log_{key}"] = np.interp(res["t_s"], t_log, cols[key])
    return res


def write_replay(res: dict[str, np.ndarray], out_dir: Path) -> list[Path]:
    """replay.csv, ltr_replay.png (the seed's Figure 12 style) and trajectory_replay.png."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    real_dir(out_dir)
    names = list(res)
    paths = [write_csv_atomic(out_dir / "replay.csv", names, [res[k] for k in names])]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, k in zip(axs, ("la", "lo")):
        ax.plot(res["t_s"], res[f"ltr_{k}_true"], "k-", lw=1.2, label="replay: true")
        ax.plot(res["t_s"], res[f"ltr_{k}"], "r--", lw=1, label="replay: estimated")
        if f"log_ltr_{k}_true" in res:
            ax.plot(res["t_s"], res[f"log_ltr_{k}_true"], "b:", lw=1, label="log: reference")
        ax.set_ylabel(f"LTR_{'La' if k == 'la' else 'Lo'}")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=7)
    axs[1].set_xlabel("t [s]")
    fig.tight_layout()
    p = out_dir / "ltr_replay.png"
    save_figure(fig, p, dpi=90)
    plt.close(fig)
    paths.append(p)
    fig, ax = plt.subplots(figsize=(6, 5))
    if "log_x_m" in res:      # the logged path under the replay: where they part is visible
        ax.plot(res["log_x_m"], res["log_y_m"], "-", color="tab:blue", lw=3, alpha=0.4,
                label="log")
    ax.plot(res["x_m"], res["y_m"], "k-", lw=1.2, label="replay")
    ax.legend(fontsize=7, loc="best")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("replayed trajectory")
    fig.tight_layout()
    p = out_dir / "trajectory_replay.png"
    save_figure(fig, p, dpi=90)
    plt.close(fig)
    paths.append(p)
    return paths
