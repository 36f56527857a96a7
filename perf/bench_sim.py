"""Simulator throughput: physics steps/s and real-time factor (240 Hz), asphalt and field,
sensors on and off. Run: ``python perf/bench_sim.py [--seconds 20]``."""

from __future__ import annotations

import argparse
import math
import platform
import time

from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.sim import SensorConfig

CASES = {
    "asphalt": TerrainConfig(kind="plane", surface="asphalt"),
    "field": TerrainConfig(kind="field", surface="natural_soil", cross_slope_pct=5.0,
                           bump_amplitude_m=0.05, bump_wavelength_m=8.0, size_m=200.0, seed=0),
}


def bench(terrain: TerrainConfig, sensors: bool, sim_seconds: float) -> tuple[float, float]:
    cfg = SimConfig(terrain=terrain, sensors=SensorConfig(noise=sensors), boom_height_m=1.5,
                    x_m=-60.0 if terrain.kind == "field" else 0.0, settle_s=0.5)
    sim = SprayerSim(cfg, seed=0)
    n = int(sim_seconds * cfg.ctrl_hz)
    t0 = time.perf_counter()
    for i in range(n):
        sim.step(Command(12 / 3.6, 0.08 * math.sin(0.02 * i), 1.5))
        if sensors:
            sim.read_sensors()
    wall = time.perf_counter() - t0
    sim.close()
    steps = n * sim.n_sub
    return steps / wall, sim_seconds / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per case")
    ap.add_argument("--repeats", type=int, default=3, help="runs per case (best and median)")
    args = ap.parse_args()
    print(f"# bench_sim  {time.strftime('%Y-%m-%d')}  {platform.processor() or platform.machine()}"
          f"  python {platform.python_version()}  (one core, 240 Hz physics, 20 Hz control)")
    print("# best and median of", args.repeats, "runs (this VM's clock varies +-30 % run to run)")
    print(f"{'terrain':<8} {'sensors':<8} {'steps/s best':>13} {'median':>8} "
          f"{'x real time best':>17} {'median':>8}")
    for name, terr in CASES.items():
        for sensors in (False, True):
            runs = sorted(bench(terr, sensors, args.seconds) for _ in range(args.repeats))
            best, med = runs[-1], runs[len(runs) // 2]
            print(f"{name:<8} {'on' if sensors else 'off':<8} {best[0]:13.0f} {med[0]:8.0f} "
                  f"{best[1]:17.1f} {med[1]:8.1f}")


if __name__ == "__main__":
    main()
