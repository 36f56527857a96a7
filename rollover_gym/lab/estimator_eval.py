"""The estimator against the simulator's true LTR on a manoeuvre set (seed Figure 12).

Each manoeuvre drives the machine with the pure-pursuit driver; the estimator runs online
on the noisy sensors at ``EST_HZ``; the truth is the simulated strain gauges. Used by
``tests/test_estimator.py`` and ``tools/estimator_report.py`` (docs/estimator.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from estimator.ltr import LTREstimator
from estimator.offline import score
from estimator.params import ParamMaps, VehicleParams

from ..scenarios.route import Path, Segment
from ..sim import SimConfig, SprayerSim, TerrainConfig
from .drive import drive_route

SIM_HZ, EST_HZ = 240, 80          # the estimator sees every 3rd physics step (80 Hz)


@dataclass(frozen=True)
class Manoeuvre:
    name: str
    description: str
    config: SimConfig
    segments: tuple
    speed_mps: float
    duration_s: float
    boom: Callable[[float], float] | None = None     # boom height schedule h(t)
    seed: int = 0


def _asphalt(**kw) -> SimConfig:
    return SimConfig(sim_hz=SIM_HZ, ctrl_hz=EST_HZ, **kw)


def _field(cross_pct: float, bumps: float = 0.03, **kw) -> SimConfig:
    terr = TerrainConfig(kind="field", surface="natural_soil", cross_slope_pct=cross_pct,
                         bump_amplitude_m=bumps, bump_wavelength_m=8.0, size_m=200.0, seed=5)
    return SimConfig(sim_hz=SIM_HZ, ctrl_hz=EST_HZ, terrain=terr, x_m=-70.0, **kw)


def _boom_cycle(t: float) -> float:
    """Boom up and down between 0.6 and 3.1 m, period 24 s (at the 0.25 m/s lift rate)."""
    ph = (t % 24.0) / 24.0
    return 0.6 + 2.5 * (2 * ph if ph < 0.5 else 2 - 2 * ph)


def manoeuvres() -> list[Manoeuvre]:
    circle = (Segment("straight", 15.0), Segment("arc", radius_m=20.0, angle_deg=300.0))
    uturn = (Segment("straight", 20.0), Segment("arc", radius_m=9.0, angle_deg=180.0),
             Segment("straight", 20.0))
    slalom = (Segment("straight", 10.0),) + tuple(
        Segment("arc", radius_m=18.0, angle_deg=a) for a in (30, -60, 60, -60, 60, -30))
    return [
        Manoeuvre("turn_13kmh", "steady circle R 20 m at 13 km/h, asphalt, full, folded",
                  _asphalt(tank_fill=1.0, boom_folded=True, boom_height_m=1.0), circle,
                  13 / 3.6, 35.0),
        Manoeuvre("turn_25kmh", "steady circle R 20 m at 25 km/h, asphalt, half, folded",
                  _asphalt(tank_fill=0.5, boom_folded=True, boom_height_m=1.0), circle,
                  25 / 3.6, 16.0),
        *(Manoeuvre(f"uturn_{tank}", f"U-turn R 9 m at 13 km/h, asphalt, {tank}, folded",
                    _asphalt(tank_fill=fill, boom_folded=True, boom_height_m=1.0), uturn,
                    13 / 3.6, 20.0)
          for tank, fill in (("full", 1.0), ("half", 0.5), ("empty", 0.0))),
        Manoeuvre("slalom", "slalom of R 18 m arcs at 13 km/h, asphalt, half, folded",
                  _asphalt(tank_fill=0.5, boom_folded=True, boom_height_m=1.0), slalom,
                  13 / 3.6, 22.0),
        Manoeuvre("cross_slope", "12 % cross-slope traverse with a bend, field, 12 km/h, "
                  "full, unfolded at 1.5 m",
                  _field(12.0, tank_fill=1.0, boom_folded=False, boom_height_m=1.5),
                  (Segment("straight", 30.0), Segment("arc", radius_m=40.0, angle_deg=40.0),
                   Segment("straight", 30.0)), 12 / 3.6, 25.0),
        Manoeuvre("boom_moving", "boom up and down while driving a bend on a 6 % cross-slope, "
                  "6 km/h, full, unfolded",
                  _field(6.0, tank_fill=1.0, boom_folded=False, boom_height_m=0.6),
                  (Segment("straight", 10.0), Segment("arc", radius_m=25.0, angle_deg=60.0),
                   Segment("straight", 30.0)), 6 / 3.6, 30.0, boom=_boom_cycle),
    ]


def manoeuvre(name: str) -> Manoeuvre:
    for m in manoeuvres():
        if m.name == name:
            return m
    raise ValueError(f"unknown manoeuvre {name!r}; allowed: {[m.name for m in manoeuvres()]}")


@dataclass
class Trace:
    t_s: np.ndarray
    ltr_la: np.ndarray
    ltr_lo: np.ndarray
    ltr_la_true: np.ndarray
    ltr_lo_true: np.ndarray
    beta: np.ndarray
    beta_true: np.ndarray
    C: np.ndarray
    extra: dict = field(default_factory=dict)


def record_stream(name: str, seconds: float) -> list[dict]:
    """The sensor stream of a manoeuvre driven by the pure-pursuit driver for ``seconds``
    (noise on, seed 0): the input of the estimator's benchmark and bit-identity tests."""
    from ..envs.driver import PurePursuitDriver
    from ..sim import Command
    m = manoeuvre(name)
    sim = SprayerSim(m.config, seed=0)
    drv = PurePursuitDriver(sim.mp, Path(list(m.segments), x0=m.config.x_m, y0=m.config.y_m))
    out = []
    for _ in range(int(seconds * m.config.ctrl_hz)):
        s = sim.read_sensors()
        steer, _ = drv.steer(s["rtk_x_m"], s["rtk_y_m"], s["yaw_rad"], s["speed_mps"])
        sim.step(Command(m.speed_mps, steer, m.boom(sim.t_s) if m.boom else 1.0))
        out.append(sim.read_sensors())
    sim.close()
    return out


def run(man: Manoeuvre, params: ParamMaps | VehicleParams | None = None,
        variant: str = "corrected", estimator: LTREstimator | None = None,
        c0_per_newton: float = 5.0) -> Trace:
    """Drive a manoeuvre and run the estimator online on the sensors."""
    cfg = man.config
    sim = SprayerSim(cfg, seed=man.seed)
    est = estimator or LTREstimator(params if params is not None else ParamMaps.load(),
                                    boom_folded=cfg.boom_folded, variant=variant,
                                    c0_per_newton=c0_per_newton)
    route = Path(list(man.segments), x0=cfg.x_m, y0=cfg.y_m, heading0=cfg.heading_rad)
    rows = []

    def record(tr) -> None:
        e = est.update(sim.read_sensors())
        # true sideslip at the CoG: rear-axle velocity + yaw rate x lever arm
        lr = est.vehicle_params(tr.tank_fill, tr.cylinder_output_m).L_r
        beta_true = math.atan2(tr.lat_speed_mps + tr.yaw_rate_radps * lr,
                               max(tr.speed_mps, 0.1))
        rows.append((tr.t_s, e.ltr_la, e.ltr_lo, tr.ltr_la, tr.ltr_lo, e.beta, beta_true,
                     e.cornering_stiffness, tr.speed_mps))
    try:
        drive_route(sim, route, man.speed_mps,
                    man.boom if man.boom else (lambda t: cfg.boom_height_m),
                    int(man.duration_s * cfg.ctrl_hz), record)
    finally:
        sim.close()
    a = np.array(rows)
    return Trace(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], a[:, 7],
                 {"speed_mps": a[:, 8]})


def scores(trace: Trace, skip_s: float = 3.0) -> dict[str, dict[str, float]]:
    """RMSE / offset / correlation / lag for LTR_La and LTR_Lo after the start transient."""
    dt = float(np.median(np.diff(trace.t_s)))
    k = int(skip_s / dt)
    return {"la": score(trace.ltr_la[k:], trace.ltr_la_true[k:], dt),
            "lo": score(trace.ltr_lo[k:], trace.ltr_lo_true[k:], dt)}
