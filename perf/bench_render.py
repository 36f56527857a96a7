"""Frame cost of the env's renderer: ms per rgb_array frame (median of N), the picture-only
client (what the env uses) against rendering the physics client's own world (the
heightfield / plane body as the physics sees it), on one field and one road scenario.

    python perf/bench_render.py [--frames 10] [--size 480x320]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

from rollover_gym import ENV_ID
from rollover_gym.envs.render import camera_matrices


def ms(fn, n: int) -> float:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(1000 * (time.perf_counter() - t))
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--size", default="480x320")
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    import pybullet as pb
    for sc in ("acc_cross_slope_bumps_20pct", "acc_road_90deg_25kmh_full"):
        env = gym.make(ENV_ID, scenario=sc, render_mode="rgb_array", render_width=w,
                       render_height=h)
        env.reset(seed=0)
        for _ in range(5):
            env.step(np.zeros(3, np.float32))
        sim = env.unwrapped.sim
        view, proj = camera_matrices(sim, "chase", w / h)
        physics = ms(lambda: sim.client.getCameraImage(w, h, view, proj,
                                                       renderer=pb.ER_TINY_RENDERER), a.frames)
        picture = ms(env.render, a.frames)
        step = ms(lambda: env.step(np.zeros(3, np.float32)), a.frames)
        print(f"{sc:32s} {w}x{h}: env.render {picture:6.1f} ms (path + overlay included), "
              f"physics client's own world {physics:6.1f} ms (x{physics / picture:.2f}), "
              f"env.step {step:5.1f} ms")
        env.close()


if __name__ == "__main__":
    main()
