"""Calibrate the MPC's roughness tightening (controllers/mpc/roughness.py).

For each scenario @ speed cap, the driver's steering and boom with the speed capped drive
the episode (seed 0); the monitor reads the noisy INS angles and speed as the MPC does,
and the miss is |true LTR| - |estimated LTR| (what the quasi-static estimate does not see).
Prints, per axis, the median roughness R [rad/m], the 95th and 99th percentiles of the miss
while moving (> 0.5 m/s) and c = p / (R v sqrt(v + 0.05)) at the median speed; the GAIN is
the 99th's (a 95th let a wheel lift in a 30 s crawl over the 15 cm bumps: 5 % of the steps
beyond it is ~30 steps a crawl).

    python tools/roughness_calibration.py [scenario@cap_mps ...]
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

import rollover_gym
from controllers.base import run_episode
from controllers.mpc.roughness import SPEED_SOFTENING_MPS, RoughnessMonitor, angle_noise_std
from controllers.oracle import _Capped

DEFAULT = ("acc_cross_slope_bumps_20pct@1.0", "acc_cross_slope_bumps_20pct@2.0",
           "acc_cross_slope_bumps_20pct@3.3", "acc_boom_raised_turn_cross25@9",
           "acc_field_uturn_downhill_cross30@9", "acc_road_90deg_25kmh_full@9",
           "field_sbend_12kmh_full_boom_high@9", "field_sbend_6kmh_full_boom_high@9")


def calibrate(item: str) -> str:
    scenario, cap = item.split("@")
    env = gym.make(rollover_gym.ENV_ID, scenario=scenario)
    mon = RoughnessMonitor(1.0 / env.unwrapped.cfg.sim.ctrl_hz, (1.0, 1.0),
                           angle_noise_std(env))
    rows = []

    def observe(e, info):
        z = e.unwrapped.last_measurement
        r = mon.update(z["roll_rad"], z["pitch_rad"], z["speed_mps"],
                       z["yaw_rate_radps"]).copy()
        rows.append((z["speed_mps"], *r,
                     abs(info["ltr_la_true"]) - abs(info["ltr_la"]),
                     abs(info["ltr_lo_true"]) - abs(info["ltr_lo"])))

    run_episode(env, _Capped(env, float(cap)), seed=0, observe=observe)
    env.close()
    a = np.asarray(rows)
    moving = a[:, 0] > 0.5
    v = float(np.median(a[moving, 0]))
    cells = [item]
    for r_col, miss_col in ((1, 3), (2, 4)):
        R = float(np.median(a[moving, r_col]))
        scale = R * v * np.sqrt(v + SPEED_SOFTENING_MPS)
        cells.append(f"{R:.4f}")
        for pct in (95, 99):
            p = float(np.percentile(a[moving, miss_col], pct))
            cells += [f"{p:.3f}", f"{p / scale:.2f}" if scale > 1e-6 else "— (R 0)"]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str]) -> None:
    print("| scenario @ cap | R roll [rad/m] | p95 miss LTR_La | c95 | p99 | c99 | R pitch | "
          "p95 miss LTR_Lo | c95 | p99 | c99 |\n|---|---|---|---|---|---|---|---|---|---|---|")
    for item in argv or DEFAULT:
        print(calibrate(item), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
