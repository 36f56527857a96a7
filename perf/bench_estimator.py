"""Estimator throughput: updates per second on one core, on a recorded manoeuvre's sensor
stream (noise on, cylinder and tank varying). Run: ``python perf/bench_estimator.py``."""

from __future__ import annotations

import platform
import time

from estimator.ltr import LTREstimator
from estimator.params import ParamMaps
from rollover_gym.lab.estimator_eval import manoeuvre
from rollover_gym.envs.driver import PurePursuitDriver
from rollover_gym.scenarios.route import Path
from rollover_gym.sim import Command, SprayerSim


def record(name: str = "boom_moving", seconds: float = 20.0) -> list[dict]:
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


def main() -> None:
    stream = record()
    maps = ParamMaps.load()
    print(f"# bench_estimator  {time.strftime('%Y-%m-%d')}  {platform.machine()}  python "
          f"{platform.python_version()}  ({len(stream)} samples, best of 5)")
    for variant in ("corrected", "seed"):
        for every in (10, 1):
            best = 0.0
            for _ in range(5):
                est = LTREstimator(maps, boom_folded=False, variant=variant, predict_every=every)
                t0 = time.perf_counter()
                for s in stream:
                    est.update(s)
                best = max(best, len(stream) / (time.perf_counter() - t0))
            print(f"variant {variant:9s} prediction every {every:2d} updates: "
                  f"{best:8.0f} updates/s")


if __name__ == "__main__":
    main()
