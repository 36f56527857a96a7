"""Boom levelling and closed-tank slosh: the numbers of docs/simulator.md (issue 12).

Run: ``python tools/fidelity_report.py`` (29 s on this 2-vCPU VM, 2026-12-25). Prints markdown
tables: the boom's clearance parked on a bumpy 20 % cross-slope and driving a 15 %
cross-slope at 12 km/h over 10 cm bumps (with the levelling lag), the closed tank's
free-surface effect on a 30 % cross-slope, tilt lift angles, roll release modes and a
steady turn. ``locked`` levelling and the ``open`` tank are the models before issue 12
(the "before" columns); ``passive-0.6`` is the pendulum with its pivot raised to 0.6 m
(a machine with its own generated URDF). Every run is seeded (terrain and sensor noise):
two runs print the same tables (before 2026-12-25 the sensors' noise was not, and the
active levelling's clearances differed in the third decimal).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.params import MachineParams
from rollover_gym.sim import SensorConfig
from rollover_gym.lab.validation import lift_angle_deg, roll_release_modes, steady_turn, tilt_test

QUIET = SensorConfig(noise=False)
LEVELLING = ("active", "passive", "passive-0.6", "locked")


def levelling_kw(levelling: str) -> dict:
    if levelling == "passive-0.6":
        return {"boom_levelling": "passive",
                "machine": MachineParams(boom_pendulum_length_m=0.6)}
    return {"boom_levelling": levelling}


def parked(levelling: str, seed: int) -> tuple[list, float, float]:
    kw = levelling_kw(levelling)
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(
        kind="field", cross_slope_pct=20, bump_amplitude_m=0.05, surface="natural_soil",
        seed=seed), tank_fill=0.5, boom_folded=False, boom_height_m=1.0, settle_s=2.0, **kw),
        seed=seed)      # the sensors' noise seeded too (the active levelling reads them)
    for _ in range(60):
        tr = sim.step(Command(0.0, 0.0, 1.0))
    c = sim.boom_tip_clearance_m()
    sim.close()
    return tr.events, float(c[0]), float(c[1])


def driving(levelling: str) -> dict:
    """15 % cross-slope, 12 km/h, 10 cm bumps, boom 1.0 m: clearance and levelling lag."""
    kw = levelling_kw(levelling)
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(
        kind="field", cross_slope_pct=15, bump_amplitude_m=0.10, surface="natural_soil",
        seed=4), x_m=-80.0, tank_fill=0.5, boom_folded=False, boom_height_m=1.0,
        settle_s=2.0, **kw), seed=4)
    boom, ground, mins = [], [], []
    for _ in range(int(40 * 20)):
        tr = sim.step(Command(12 / 3.6, 0.0, 1.0))
        p = sim.boom_tip_points_m()
        zg = sim.terrain.height_m(p[:, 0], p[:, 1])
        span = float(np.hypot(*(p[0, :2] - p[1, :2])))
        boom.append(math.atan2(p[0, 2] - p[1, 2], span))
        ground.append(math.atan2(zg[0] - zg[1], span))
        mins.append(float(np.min(p[:, 2] - zg)))
    sim.close()
    b, g = np.array(boom[40:]), np.array(ground[40:])
    bd, gd = b - b.mean(), g - g.mean()
    lags = np.arange(0, 41)                       # 0..2 s at 20 Hz
    xc = [float(np.dot(bd[k:], gd[:len(gd) - k])) for k in lags]
    return {"events": tr.events, "min_clearance_m": min(mins),
            "rms_error_deg": math.degrees(float(np.sqrt(np.mean((b - g) ** 2)))),
            "ground_std_deg": math.degrees(float(np.std(g))),
            "lag_s": float(lags[int(np.argmax(xc))]) / 20.0}


def slope_ltr(fill: float, slosh: bool, tank_model: str) -> float:
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(cross_slope_pct=30), tank_fill=fill,
                               boom_folded=True, slosh=slosh, settle_s=3.0, sensors=QUIET,
                               tank_model=tank_model))
    # parked on a 30 % slope the machine rocks slowly on its tyres' brush deflections
    # (a ~4 s settling): average the last 5 s of 20 s
    ltr = [sim.step(Command(0.0, 0.0, sim.boom_height_m)).ltr_la for _ in range(400)]
    sim.close()
    return float(np.mean(ltr[-100:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args()
    modes = LEVELLING
    print("| levelling | seed | events | clearance left m | right m | left − right m |")
    print("|---|---|---|---|---|---|")
    for lev in modes:
        for seed in (1, 2, 3):
            ev, cl, cr = parked(lev, seed)
            print(f"| {lev} | {seed} | {ev or '—'} | {cl:.3f} | {cr:.3f} | {cl - cr:+.3f} |")
    print()
    print("| levelling | events | min clearance m | boom-to-ground-line RMS ° | ground line std ° | lag s |")
    print("|---|---|---|---|---|---|")
    for lev in modes:
        d = driving(lev)
        print(f"| {lev} | {d['events'] or '—'} | {d['min_clearance_m']:.3f} | "
              f"{d['rms_error_deg']:.2f} | {d['ground_std_deg']:.2f} | {d['lag_s']:.2f} |")
    print()
    print("| tank | fill | LTR_La 30 % slope, slosh on | off | on − off |")
    print("|---|---|---|---|---|")
    for tank in ("closed", "open"):
        for fill in (0.25, 0.5, 0.75, 0.9, 1.0):
            on, off = slope_ltr(fill, True, tank), slope_ltr(fill, False, tank)
            print(f"| {tank} | {fill:.0%} | {on:.4f} | {off:.4f} | {on - off:+.4f} |")
    print()
    print("| tank | full, boom folded 1 m: slosh | lift angle ° | LTR_La at 20° tilt | roll modes (f Hz, ζ, amplitude rad) |")
    print("|---|---|---|---|---|")
    for tank in ("closed", "open"):
        for slosh in (True, False):
            cfg = SimConfig(tank_fill=1.0, boom_folded=True, boom_height_m=1.0, slosh=slosh,
                            sensors=QUIET, tank_model=tank)
            pt = tilt_test(cfg, [20.0], settle_s=8.0)[0]
            ms = roll_release_modes(cfg)
            txt = "; ".join(f"{m.freq_hz:.2f}, {m.damping_ratio:.3f}, {m.amplitude:.4f}"
                            for m in ms if m.amplitude > 1e-4)
            print(f"| {tank} | {'on' if slosh else 'off'} | {lift_angle_deg(cfg):.2f} | "
                  f"{pt.ltr_la:.4f} | {txt} |")
    print()
    for tank in ("closed", "open"):
        half = roll_release_modes(SimConfig(tank_fill=0.5, boom_folded=True, sensors=QUIET,
                                            tank_model=tank))
        print(f"{tank} tank, half, slosh on, roll modes: " + "; ".join(
            f"{m.freq_hz:.2f} Hz ζ {m.damping_ratio:.3f} amplitude {m.amplitude:.4f}"
            for m in half if m.amplitude > 1e-4))
        r = steady_turn(SimConfig(tank_fill=1.0, boom_folded=True, boom_height_m=1.0,
                                  sensors=QUIET, tank_model=tank),
                        25 / 3.6, math.radians(10), duration_s=20.0, measure_s=5.0)
        print(f"{tank} tank, full, steady turn 25 km/h 10°: a_y {r.lat_acc_mps2:.2f} m/s², "
              f"LTR_La {r.ltr_la:.3f}")


if __name__ == "__main__":
    main()
