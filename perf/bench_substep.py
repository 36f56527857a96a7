"""The compiled physics step (issue 15.1) against the Python reference, in one run.

Prints, alternating the variants so that they share the minutes of this VM's clock:

* physics steps/s of the simulator alone (field with bumps, asphalt), compiled kernel
  (rollover_gym/sim/_substep.c) and Python reference (``compiled_substep = False``);
* env steps/s of one env (the bench_env scenario, residual actions 0), and the share of its
  step spent in the physics substeps (the bound on what any cheaper physics can give one
  env: Amdahl's law);
* the limits of the design: ``stepSimulation`` alone on the same world (no Python per
  physics step: the raw PyBullet limit), and ``stepSimulation`` plus the physics step's
  PyBullet calls with their arguments prepared (the floor of any design that goes through
  pybullet's Python API);
* with ``--baseline-tree PATH`` (a checkout of the code before, e.g. ``git worktree add``)
  the one-env rate and PPO's training rate of that tree, each run in a subprocess in turn
  with this tree's.

Run: ``python perf/bench_substep.py [--seconds 10] [--baseline-tree ../old]``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pybullet as pb

import rollover_gym
from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.sim.compiled import compiled_available
from rollover_gym.sim.world import GROUND_GROUP

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_trees import ENV_RATE  # noqa: E402 (one env in a subprocess: the same snippet)

SCENARIO = "field_uturn_6kmh_full_boom_high"
CASES = {
    "field": TerrainConfig(kind="field", surface="natural_soil", cross_slope_pct=5.0,
                           bump_amplitude_m=0.05, bump_wavelength_m=8.0, size_m=200.0, seed=0),
    "asphalt": TerrainConfig(kind="plane", surface="asphalt"),
}
PPO_RATE = """
import tempfile, time
from train.train import train
with tempfile.TemporaryDirectory() as d:
    t0 = time.perf_counter()
    train("ppo", seed=0, n_timesteps={steps}, vec_env="dummy", out_dir=d,
          overrides={{"eval_freq": 10 ** 9, "n_envs": 2}})
    print({steps} / (time.perf_counter() - t0))
"""


def make_sim(terrain: TerrainConfig, compiled: bool) -> SprayerSim:
    sim = SprayerSim.__new__(SprayerSim)
    sim.compiled_substep = compiled
    SprayerSim.__init__(sim, SimConfig(terrain=terrain, boom_height_m=1.5, settle_s=0.5,
                                       x_m=-60.0 if terrain.kind == "field" else 0.0), seed=0)
    return sim


def sim_rate(sim: SprayerSim, seconds: float) -> float:
    """Physics steps/s over ``seconds`` simulated (from a fresh reset, weaving at 12 km/h)."""
    sim.reset(seed=0)
    n = int(seconds * sim.config.ctrl_hz)
    t0 = time.perf_counter()
    for i in range(n):
        sim.step(Command(12 / 3.6, 0.08 * math.sin(0.02 * i), 1.5))
    return n * sim.n_sub / (time.perf_counter() - t0)


def env_rate(compiled: bool, steps: int, physics_share: list | None = None) -> float:
    """One env's steps/s; ``physics_share``: appended with the share of the env step's wall
    time spent in the physics substeps (``_run_substeps``: the kernel or the Python loop)."""
    SprayerSim.compiled_substep = compiled
    env = gym.make(rollover_gym.ENV_ID, scenario=SCENARIO, action_mode="residual")
    env.reset(seed=0)
    a = np.zeros(3, np.float32)
    for _ in range(20):
        env.step(a)
    spent = [0.0]
    run, own = SprayerSim._run_substeps, "_run_substeps" in vars(SprayerSim)

    def timed(self, *args, **kw):
        t = time.perf_counter()
        out = run(self, *args, **kw)
        spent[0] += time.perf_counter() - t
        return out
    SprayerSim._run_substeps = timed
    t0 = time.perf_counter()
    try:
        for _ in range(steps):
            _, _, te, tr, _ = env.step(a)
            if te or tr:
                env.reset()
        wall = time.perf_counter() - t0
    finally:
        if own:
            SprayerSim._run_substeps = run
        else:
            del SprayerSim._run_substeps        # the mixin's again
    env.close()
    SprayerSim.compiled_substep = True
    if physics_share is not None:
        physics_share.append(spent[0] / wall)
    return steps / wall


def pybullet_limits(n: int = 3000) -> tuple[float, float]:
    """(stepSimulation alone, stepSimulation + the physics step's PyBullet calls) in
    physics steps/s, on the field world after 2 s of driving."""
    sim = make_sim(CASES["field"], True)
    for _ in range(40):
        sim.step(Command(3.0, 0.0, 1.5))
    cid, r = sim._client._client, sim.robot
    st = pb.getLinkStates(r, sim.wheel_links, computeLinkVelocity=1, physicsClientId=cid)
    starts = [s[0] for s in st]
    ends = [(s[0][0], s[0][1], s[0][2] - 2.0) for s in st]
    tau = [0.0] * len(sim.spring_joints)
    t0 = time.perf_counter()
    for _ in range(n):
        pb.stepSimulation(physicsClientId=cid)
    raw = n / (time.perf_counter() - t0)
    sim.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(n):
        pb.getLinkStates(r, sim.wheel_links, computeLinkVelocity=1, physicsClientId=cid)
        pb.rayTestBatch(starts, ends, collisionFilterMask=GROUND_GROUP, physicsClientId=cid)
        for link, s in zip(sim.wheel_links, st):
            pb.applyExternalForce(r, link, (0.0, 0.0, 1.0), s[0], pb.WORLD_FRAME,
                                  physicsClientId=cid)
        pb.getJointStates(r, sim.spring_joints, physicsClientId=cid)
        pb.setJointMotorControlArray(r, sim.spring_joints, pb.TORQUE_CONTROL, forces=tau,
                                     physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)
        pb.getLinkState(r, sim._boom_centre_link, computeLinkVelocity=1, physicsClientId=cid)
    calls = n / (time.perf_counter() - t0)
    sim.close()
    return raw, calls


def tree_rate(tree: str, code: str) -> float:
    """The last line a snippet prints, run in a subprocess on ``tree``'s code."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True,
                         text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def side_by_side(baseline: str, code: str, repeats: int) -> tuple[float, float]:
    """Best rates of the baseline tree and this one, run in turn."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    old = new = 0.0
    for _ in range(repeats):
        old = max(old, tree_rate(baseline, code))
        new = max(new, tree_rate(here, code))
    return old, new


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per sim run")
    ap.add_argument("--steps", type=int, default=800, help="env steps per env run")
    ap.add_argument("--repeats", type=int, default=3, help="alternations (the best is kept)")
    ap.add_argument("--baseline-tree", help="a checkout of the code before (one env, in turn)")
    ap.add_argument("--ppo-steps", type=int, default=4096,
                    help="PPO steps per tree with --baseline-tree (0: skip)")
    args = ap.parse_args()
    if not compiled_available():
        sys.exit("the C extension rollover_gym.sim._substep is not built (pip install -e .)")
    print(f"# bench_substep  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  python "
          f"{platform.python_version()}  (one core, 240 Hz physics, 20 Hz control; best of "
          f"{args.repeats}, variants alternated)")
    for name, terrain in CASES.items():
        sims = {c: make_sim(terrain, c) for c in (False, True)}
        best = {c: max(sim_rate(sims[c], args.seconds) for _ in range(1)) for c in (False, True)}
        for _ in range(args.repeats - 1):
            for c in (False, True):
                best[c] = max(best[c], sim_rate(sims[c], args.seconds))
        print(f"sim {name:8s} physics steps/s: python {best[False]:7.0f}  compiled "
              f"{best[True]:7.0f}  (x{best[True] / best[False]:.2f})")
        for s in sims.values():
            s.close()
    env_best, share = {False: 0.0, True: 0.0}, []
    for _ in range(args.repeats):
        for c in (False, True):
            env_best[c] = max(env_best[c], env_rate(c, args.steps, share if c else None))
    print(f"one env, env steps/s:          python {env_best[False]:7.0f}  compiled "
          f"{env_best[True]:7.0f}  (x{env_best[True] / env_best[False]:.2f})")
    rest = 1.0 - float(np.median(share))
    print(f"one env, compiled: the physics substeps {100 * (1 - rest):.0f} % of the env step "
          f"(median of {len(share)}), the rest {100 * rest:.0f} %: physics at no cost at all "
          f"(issue 15.3's reduced model at best) gives one env x{1 / rest:.2f}")
    raw, calls = pybullet_limits()
    print(f"limits, physics steps/s: stepSimulation alone {raw:7.0f}; with the step's PyBullet "
          f"calls {calls:7.0f} (= {12 / calls * 1e3:.2f} ms per env step of 12)")
    if args.baseline_tree:
        old, new = side_by_side(args.baseline_tree,
                                ENV_RATE.format(scenario=SCENARIO, steps=args.steps), args.repeats)
        print(f"one env, subprocess per tree:  baseline {old:7.0f}  this tree {new:7.0f}  "
              f"(x{new / old:.2f})")
        if args.ppo_steps:
            old, new = side_by_side(args.baseline_tree, PPO_RATE.format(steps=args.ppo_steps),
                                    max(1, args.repeats - 1))
            print(f"PPO training (2 envs, DummyVecEnv, {args.ppo_steps} steps, learning "
                  f"included), env steps/s: baseline {old:6.0f}  this tree {new:6.0f}  "
                  f"(x{new / old:.2f})")


if __name__ == "__main__":
    main()
