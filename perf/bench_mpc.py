"""MPC time per step (solve included) over the accident suite at the default horizon
(3 s, N = 20 x 0.15 s): p50 / p95 / max, ipopt iterations, fallbacks; also the steps over
the 20 Hz budget of 50 ms. Run: python perf/bench_mpc.py [--solver ipopt|sqp]"""

from __future__ import annotations

import platform
import time

import gymnasium as gym
import numpy as np

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode
from rollover_gym.scenarios import list_scenarios


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--solver", default="ipopt", choices=["ipopt", "sqp"])
    a = ap.parse_args()
    kw = {"solver": a.solver} if a.solver == "ipopt" else {"solver": "sqp", "max_iter": 1}
    probe = MPCController(gym.make(rollover_gym.ENV_ID, scenario="smoke_uturn"), **kw)
    print(f"# bench_mpc  {time.strftime('%Y-%m-%d')}  {platform.machine()}  python "
          f"{platform.python_version()}  {a.solver}, N = {probe.N} x {probe.dt} s, warm start")
    all_ms, fallbacks, iters = [], 0, []
    print(f"{'scenario':36s} {'p50 ms':>7s} {'p95 ms':>7s} {'max ms':>7s} {'iter p50':>8s} "
          f"{'fallbacks':>9s}")
    for name in list_scenarios("accident"):
        env = gym.make(rollover_gym.ENV_ID, scenario=name)
        mpc = MPCController(env, **kw)
        run_episode(env, mpc, seed=0)
        st = mpc.stats()
        all_ms += mpc.step_times_ms
        iters += mpc.solver_iterations
        fallbacks += st["fallbacks"]
        print(f"{name:36s} {st['step_ms_p50']:7.2f} {st['step_ms_p95']:7.2f} "
              f"{st['step_ms_max']:7.1f} {st['iter_p50']:8.0f} {st['fallbacks']:9d}")
        env.close()
    t = np.asarray(all_ms)
    print(f"{'all':36s} {np.percentile(t, 50):7.2f} {np.percentile(t, 95):7.2f} {t.max():7.1f} "
          f"{np.median(iters):8.0f} {fallbacks:9d}   ({len(t)} steps; "
          f"{(t > 50).sum()} over 50 ms)")


if __name__ == "__main__":
    main()
