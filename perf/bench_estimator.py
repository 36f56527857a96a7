"""Estimator throughput: updates per second on one core, on a recorded manoeuvre's sensor
stream (noise on, cylinder and tank varying). Run: ``python perf/bench_estimator.py``."""

from __future__ import annotations

import platform
import time

from estimator.ltr import LTREstimator
from estimator.params import ParamMaps
from rollover_gym.lab.estimator_eval import record_stream


def record(name: str = "boom_moving", seconds: float = 20.0) -> list[dict]:
    return record_stream(name, seconds)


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
