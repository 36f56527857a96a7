"""The soak run of docs/reliability.md (issue 17): long, boring, hostile use.

    python tools/soak.py resets   [--n 10000]      # env resets + short episodes: RSS growth
    python tools/soak.py random   [--n 1000]       # random-action episodes over every suite
    python tools/soak.py faults   [--seeds 0-1]    # bench with corrupted MPC inputs
    python tools/soak.py biglog   [--mb 800]       # stream a large log through `estimate`

Each prints its numbers (and exits 1 on an exception or a violated bound). The fault
plug-ins below are importable by the bench: ``PYTHONPATH=tools rollover-gym bench
--controllers soak:FaultyMPC``.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    """Resident set size of this process now [MB] (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


# ---- 1. resets ------------------------------------------------------------------------------
def soak_resets(n: int, steps: int = 5) -> int:
    import gymnasium as gym

    import rollover_gym
    env = gym.make(rollover_gym.ENV_ID, scenario="smoke_uturn")
    warm = 300 if n >= 1000 else 10  # past the first world rebuild (MAX_BODY_REUSE = 256)
    t0 = time.perf_counter()
    marks = []
    for i in range(n + warm):
        env.reset(seed=i)
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(env.action_space.sample() * 0.0)
            if term or trunc:
                break
        if i == warm:
            base = rss_mb()
        if i >= warm and (i - warm) % 1000 == 0:
            marks.append((i - warm, round(rss_mb(), 1)))
    wall = time.perf_counter() - t0
    growth = rss_mb() - base
    env.close()
    print(f"resets: {n} resets + {steps}-step episodes after {warm} warm-up ones in "
          f"{wall:.0f} s; RSS {base:.1f} -> {base + growth:.1f} MB (growth {growth:+.1f} MB); "
          f"every 1000: {marks}")
    return 0 if growth < 5.0 else 1


# ---- 2. random actions ----------------------------------------------------------------------
def _random_worker(args) -> tuple[int, int, int, list[str]]:
    import gymnasium as gym

    import rollover_gym
    from rollover_gym.scenarios import SUITES, list_scenarios
    names = [s for suite in SUITES for s in list_scenarios(suite)]
    worker, n, max_steps = args
    rng = np.random.default_rng(1000 + worker)
    env = gym.make(rollover_gym.ENV_ID, scenario=names[0])
    steps = events = 0
    errors = []
    for k in range(n):
        name = names[(worker + 2 * k) % len(names)]
        mode_residual = bool(k % 2)
        try:
            env.unwrapped.action_mode = "residual" if mode_residual else "absolute"
            env.reset(seed=int(rng.integers(1 << 30)), options={"scenario": name})
            for _ in range(max_steps):
                _, r, term, trunc, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
                steps += 1
                if not (np.isfinite(r) and np.isfinite(info["cost"])):
                    raise ValueError(f"non-finite reward/cost {r} {info['cost']}")
                if term or trunc:
                    events += bool(info["tip_up"] or info["rollover"])
                    break
        except Exception as e:  # noqa: BLE001 - counted and reported, the soak goes on
            errors.append(f"{name}: {type(e).__name__}: {e}"[:300])
    env.close()
    return n, steps, events, errors


def soak_random(n: int, max_steps: int = 300, workers: int = 2) -> int:
    from concurrent.futures import ProcessPoolExecutor
    t0 = time.perf_counter()
    per = [n // workers + (1 if w < n % workers else 0) for w in range(workers)]
    with ProcessPoolExecutor(workers) as ex:
        results = list(ex.map(_random_worker, [(w, per[w], max_steps) for w in range(workers)]))
    episodes = sum(r[0] for r in results)
    steps = sum(r[1] for r in results)
    events = sum(r[2] for r in results)
    errors = [e for r in results for e in r[3]]
    print(f"random: {episodes} random-action episodes (absolute and residual, every suite's "
          f"scenarios in turn, <= {max_steps} steps) in {time.perf_counter() - t0:.0f} s: "
          f"{steps} steps, {events} ended by a tip-up or rollover, {len(errors)} exceptions")
    for e in errors[:20]:
        print("  ", e)
    return 0 if not errors else 1


# ---- 3. fault injection into the preventers' inputs ------------------------------------------
class _Faults:
    """Corrupts what a controller is given: NaN bursts in info's LTR estimates and in the
    driver's command, NaN and inf in observation entries, a stuck observation."""

    def __init__(self, seed: int = 0, rate: float = 0.03):
        self.rng = np.random.default_rng(seed)
        self.rate, self.burst, self.injected, self.stuck = rate, 0, 0, None

    def __call__(self, obs, info):
        obs, info = np.array(obs, dtype=np.float32), dict(info)
        if self.burst == 0 and self.rng.random() < self.rate:
            self.burst = int(self.rng.integers(1, 12))            # 1-11 steps (0.05-0.55 s)
            self.kind = int(self.rng.integers(4))
            self.stuck = obs.copy()
        if self.burst:
            self.burst -= 1
            self.injected += 1
            if self.kind == 0:
                info["ltr_la"] = info["ltr_lo"] = float("nan")
            elif self.kind == 1:
                obs[self.rng.integers(len(obs), size=3)] = np.nan
            elif self.kind == 2:
                obs[int(self.rng.integers(len(obs)))] = np.inf
                info["driver_action"] = np.full(3, np.nan, np.float32)
            else:
                obs = self.stuck.copy()                            # a frozen sensor frame
        return obs, info


class _SensorFaults:
    """Faults of the simulated sensors the estimator reads: dropouts (NaN) of the optional
    channels, NaN bursts in required ones (gyro, lateral accelerometer, roll: the env's
    estimator holds its last estimate), a stuck gyro or inclinometer, a bias step of the
    lateral accelerometer or the roll angle. The driver's own channels (RTK, yaw, speed)
    are left alone: the pure-pursuit driver has no fault handling."""

    OPTIONAL = ("vel_lat_mps", "bellows_fl_m", "bellows_fr_m", "bellows_rl_m", "bellows_rr_m",
                "boom_tip_left_m", "boom_tip_right_m")

    def __init__(self, seed: int = 0, rate: float = 0.02):
        self.rng = np.random.default_rng(10_000 + seed)
        self.rate, self.left, self.injected, self.held = rate, 0, 0, {}

    def __call__(self, meas: dict) -> dict:
        meas = dict(meas)
        if self.left == 0 and self.rng.random() < self.rate:
            self.left = int(self.rng.integers(4, 21))                 # 0.2-1 s at 20 Hz
            self.kind = int(self.rng.integers(4))
            self.held = {k: meas[k] for k in ("yaw_rate_radps", "roll_rad")}
        if self.left:
            self.left -= 1
            self.injected += 1
            if self.kind == 0:
                for k in self.OPTIONAL:
                    meas[k] = float("nan")
            elif self.kind == 1:
                meas.update(self.held)                                 # stuck channels
            elif self.kind == 2:
                for k in ("yaw_rate_radps", "acc_y_mps2", "roll_rad"):
                    meas[k] = float("nan")                             # required: held
            else:
                meas["acc_y_mps2"] += 0.5                               # bias steps
                meas["roll_rad"] += 0.02
        return meas


class FaultyMPC:
    """The MPC behind a fault injector (a bench plug-in): its own inputs corrupted, and
    the simulated sensors the env's estimator reads."""

    wrap_filter = False

    def __init__(self, env):
        from controllers import DriverOnly, MPCController
        self.env = env
        self.inner = MPCController(env, wrap=DriverOnly(env) if self.wrap_filter else None)
        self.faults, self.sensor_faults = _Faults(), _SensorFaults()

    def reset(self, *, seed=None, env_info=None):
        self.faults, self.sensor_faults = _Faults(seed or 0), _SensorFaults(seed or 0)
        sim = self.env.unwrapped.sim        # a soak tool may reach in: the sensors' output
        if not hasattr(sim, "_soak_read_sensors"):
            sim._soak_read_sensors = sim.read_sensors
        sim.read_sensors = lambda: self.sensor_faults(sim._soak_read_sensors())
        self.inner.reset(seed=seed, env_info=env_info)

    def act(self, obs, info):
        a = self.inner.act(*self.faults(obs, info))
        if not np.all(np.isfinite(a)):
            raise RuntimeError(f"non-finite action {a} out of the MPC")
        return a

    def stats(self):
        out = self.inner.stats()
        out["faults_injected_steps"] = self.faults.injected
        out["sensor_fault_steps"] = self.sensor_faults.injected
        log = os.environ.get("SOAK_STATS")        # the bench calls stats() once per episode
        if log:
            import json
            with open(log, "a") as f:
                f.write(json.dumps({k: out[k] for k in ("faults_injected_steps",
                        "sensor_fault_steps", "sanitised_steps", "safe_stop_steps", "fallbacks", "steps")}) + "\n")
        return out


class FaultyMPCFilter(FaultyMPC):
    """The MPC safety filter behind a fault injector."""

    wrap_filter = True


def soak_faults(seeds: str, out: str) -> int:
    stats_log = Path(out) / "fault_stats.jsonl"
    stats_log.parent.mkdir(parents=True, exist_ok=True)
    stats_log.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tools") + os.pathsep
               + os.environ.get("PYTHONPATH", ""), SOAK_STATS=str(stats_log))
    cmd = [sys.executable, "-m", "rollover_gym.cli", "bench", "--suite", "accident",
           "--controllers", "soak:FaultyMPC,soak:FaultyMPCFilter", "--seeds", seeds,
           "--out", out, "--no-progress"]
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, env=env, stdout=subprocess.DEVNULL)
    import csv
    rows = list(csv.DictReader(open(Path(out) / "episodes.csv")))
    errors = [r for r in rows if r["error"]]
    tips = sum(r["tip_up"] == "True" for r in rows)
    fb = sum(int(float(r["fallbacks"] or 0)) for r in rows)
    import json
    st = [json.loads(line) for line in stats_log.read_text().splitlines()]
    tot = {k: sum(x[k] for x in st) for k in st[0]} if st else {}
    print(f"faults: {len(rows)} accident episodes with corrupted MPC inputs in "
          f"{time.perf_counter() - t0:.0f} s: {len(errors)} errors, {tips} tip-ups, "
          f"{fb} fallbacks counted; bench exit {rc}; totals over the episodes: {tot}")
    for r in errors[:10]:
        print("  ", r["controller"], r["scenario"], r["error"])
    return 0 if not errors and rc == 0 else 1


# ---- 4. a large log -------------------------------------------------------------------------
def soak_biglog(mb: float, folder: str) -> int:
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    small, big = d / "demo.csv", d / "big.csv"
    subprocess.check_call([sys.executable, "-m", "rollover_gym.cli", "demo", "--out",
                           str(d / "demo.png"), "--log", str(small)], stdout=subprocess.DEVNULL)
    header, *rows = small.read_text().splitlines()
    t_col = header.split(",").index("t_s")
    span = float(rows[-1].split(",")[t_col]) + 0.05
    with open(big, "w") as f:
        f.write(header + "\n")
        k = 0
        while f.tell() < mb * 1e6:
            for line in rows:         # the demo repeated, its time shifted to stay monotonic
                cells = line.split(",")
                cells[t_col] = f"{float(cells[t_col]) + k * span:.4f}"
                f.write(",".join(cells) + "\n")
            k += 1
    size = big.stat().st_size / 1e6
    t0 = time.perf_counter()
    res = subprocess.run(["/usr/bin/time", "-v", sys.executable, "-m", "rollover_gym.cli",
                          "estimate", str(big), "--out", str(d / "big_ltr.csv"), "--no-progress"],
                         capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak = next((int(line.split()[-1]) / 1024 for line in res.stderr.splitlines()
                 if "Maximum resident set size" in line), float("nan"))
    print(f"biglog: {size:.0f} MB log ({k} repeats of the demo) estimated in {wall:.0f} s, "
          f"peak RSS {peak:.0f} MB, exit {res.returncode}; {res.stdout.strip()}")
    for p in (big, d / "big_ltr.csv"):
        p.unlink(missing_ok=True)
    return res.returncode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["resets", "random", "faults", "biglog"])
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--mb", type=float, default=800.0)
    ap.add_argument("--out", default="out/soak")
    a = ap.parse_args(argv)
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if a.what == "resets":
        return soak_resets(a.n or 10_000)
    if a.what == "random":
        return soak_random(a.n or 1000)
    if a.what == "faults":
        return soak_faults(a.seeds, str(Path(a.out) / "faults"))
    return soak_biglog(a.mb, str(Path(a.out) / "biglog"))


if __name__ == "__main__":
    raise SystemExit(main())
