"""The README's GIF: one accident driven by the driver alone and with a preventer, side by side.

    python tools/readme_gif.py [--scenario acc_road_90deg_25kmh_full] [--preventer mpc]

Frames from the env's chase camera with the overlay (``render_mode="rgb_array"``), every
``--every``-th control step; encoded by imageio (Pillow's GIF writer), written to
docs/figures/readme_accident.gif.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

from controllers import run_episode
from controllers.registry import make_controller
from rollover_gym import ENV_ID
from rollover_gym.bench.video import FrameRecorder

ROOT = Path(__file__).resolve().parents[1]


def frames_of(scenario: str, controller: str, every: int, size: tuple[int, int]) -> list:
    env = gym.make(ENV_ID, scenario=scenario, render_mode="rgb_array", render_width=size[0],
                   render_height=size[1])
    env.unwrapped.render_label = controller
    ctl = make_controller(controller, env)
    film = FrameRecorder(every)
    run_episode(env, ctl, seed=0, observe=film)
    frames = film.finish()
    env.close()
    return frames


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="acc_road_90deg_25kmh_full")
    ap.add_argument("--preventer", default="mpc")
    ap.add_argument("--every", type=int, default=4, help="control steps per frame (20 Hz)")
    ap.add_argument("--start-s", type=float, default=5.0, help="first second shown")
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "readme_accident.gif"))
    args = ap.parse_args()
    import imageio.v2 as imageio
    size = (320, 224)
    left = frames_of(args.scenario, "driver", args.every, size)
    right = frames_of(args.scenario, args.preventer, args.every, size)
    first = int(args.start_s * 20 / args.every)
    n = max(len(left), len(right))
    pad = lambda fs, i: fs[min(i, len(fs) - 1)]            # the shorter run holds its end
    out = [np.concatenate([pad(left, i), np.full((size[1], 4, 3), 255, np.uint8), pad(right, i)],
                          axis=1) for i in range(first, n)]
    imageio.mimsave(args.out, out, duration=1000 * args.every / 20 / 1.0, loop=0)
    print(f"wrote {args.out}: {len(out)} frames, {Path(args.out).stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
