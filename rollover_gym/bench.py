"""The benchmark: preventers x calibrated scenarios x seeds -> a table, plots, a manifest.

One episode is one *job* (controller spec, scenario, seed); jobs are independent and
deterministic, so the process and Ray backends give identical rows. A job that raises is
reported in the ``error`` column (never swallowed) and makes the command exit non-zero.

Controllers are named (``driver``, ``speed_limiter``, ``mpc``, ``mpc_filter``, and the
shipped learned policy ``ppo`` when installed) or given by import path
``package.module:Class`` (anything implementing :class:`controllers.Controller`,
constructed as ``Class(env)``). A user's estimator (``--estimator package.module:Class``)
is constructed as ``Class(env)`` and fed every step's sensor readings
(``update(measurement: dict)`` returning an object or dict with ``ltr_la`` and
``ltr_lo``); it is scored against the simulated truth beside the built-in one.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.util
import json
import math
import os
import platform
import re
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from estimator.atomic import (atomic_write_text, atomic_writer, check_writable_dir, real_dir,
                              save_figure)

ENV_ID = "rollover_gym:SprayerRollover-v0"
DEFAULT_SUITES = ("campaign", "accident")
BUILTIN_CONTROLLERS = ("driver", "speed_limiter", "mpc", "mpc_filter", "ppo")
COLUMNS = ("controller", "suite", "scenario", "seed", "tip_up", "rollover",
           "max_abs_ltr_la_true", "max_abs_ltr_lo_true", "time_above_limit_s",
           "completion_time_s", "reached_end", "episode_time_s", "path_rms_m", "mean_speed_mps",
           "est_rmse_la", "est_rmse_lo", "user_est_rmse_la", "user_est_rmse_lo",
           "user_est_invalid",
           "step_ms_p50", "step_ms_p95", "step_ms_max", "fallbacks", "error")
TRACE_KEYS = ("t_s", "x_m", "y_m", "ltr_la_true", "ltr_lo_true", "ltr_la", "ltr_lo",
              "speed_mps", "boom_height_m")


class BenchError(ValueError):
    """A bad benchmark request (unknown controller, suite, estimator...)."""


class BenchInterrupted(Exception):
    """The run was interrupted (Ctrl-C); the finished episodes are written and the
    manifest says ``interrupted``: ``rollover-gym bench --resume DIR`` completes it."""

    def __init__(self, out: Path, finished: int, total: int):
        super().__init__(f"interrupted: {finished} of {total} episodes finished and written "
                         f"to {out}; complete the run with: rollover-gym bench --resume {out}")
        self.out, self.finished, self.total = out, finished, total


PARTIAL = "episodes.partial.jsonl"   # one JSON row per finished episode, appended as it ends
OWNED_FILES = ("episodes.csv", "summary.md", "manifest.json", PARTIAL)


@dataclass(frozen=True)
class Job:
    controller: str
    suite: str
    scenario: str
    seed: int
    estimator: str | None = None
    config: dict = field(default_factory=dict)
    episode_timeout_s: float | None = None   # wall clock for the whole episode
    step_timeout_s: float | None = None      # wall clock for one controller.act


class EpisodeTimeout(Exception):
    """An episode (or one controller step) ran past its wall-clock budget."""


@contextlib.contextmanager
def _episode_alarm(seconds: float | None):
    """Raise :class:`EpisodeTimeout` in this thread after ``seconds`` of wall clock
    (SIGALRM: the main thread of a Unix process, as the process backend's workers and a
    serial run are; elsewhere no alarm, the step budget still applies)."""
    import signal
    import threading
    usable = (seconds is not None and hasattr(signal, "setitimer")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield
        return

    def fire(signum, frame):
        raise EpisodeTimeout(f"the episode ran past --episode-timeout {seconds:g} s")
    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _timed_act(ctl, obs, info, budget_s: float | None):
    t0 = time.perf_counter()
    a = ctl.act(obs, info)
    dt = time.perf_counter() - t0
    if budget_s is not None and dt > budget_s:
        raise EpisodeTimeout(f"one controller step took {dt:.2f} s, past --step-timeout "
                             f"{budget_s:g} s")
    return a


def _import(spec: str, what: str):
    if ":" not in spec:
        raise BenchError(f"{what} {spec!r}: expected a built-in name or 'package.module:Class'")
    mod, _, name = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError) as e:
        raise BenchError(f"{what} {spec!r} cannot be imported: {e}") from None


def available_controllers() -> list[str]:
    """The built-in controller names usable here (``ppo`` only when its policy ships)."""
    names = ["driver", "speed_limiter", "mpc", "mpc_filter"]
    try:
        from train.sb3_controller import shipped_policy_path
        if shipped_policy_path("ppo").is_file():
            names.append("ppo")
    except ImportError:
        pass
    return names


def parse_mpc_spec(spec: str) -> tuple[str, dict]:
    """``mpc(horizon_s=3,margin=0.1,steer=500,solver=ipopt)`` -> ("mpc", kwargs); weight
    names (speed, steer, boom, path, rate, slack) go to ``weights``."""
    from controllers.mpc import MPCWeights
    name, _, rest = spec.partition("(")
    if not rest.endswith(")"):
        raise BenchError(f"controller {spec!r}: expected name(key=value,...)")
    kw: dict = {}
    weights: dict = {}
    for item in filter(None, rest[:-1].split(",")):
        k, eq, v = item.partition("=")
        if not eq:
            raise BenchError(f"controller {spec!r}: {item!r} is not key=value")
        k = k.strip()
        flags = ("terrain_preview", "path_preview", "disturbance_feedback")
        try:
            if k in ("solver", "qpsol"):
                val = v.strip()
            elif k in flags:
                if v.strip().lower() not in ("true", "false"):
                    raise ValueError
                val = v.strip().lower() == "true"
            else:
                val = float(v)
        except ValueError:
            raise BenchError(f"controller {spec!r}: {k} = {v!r} is not a "
                             f"{'boolean' if k in flags else 'number'}") from None
        if k == "max_iter":
            val = int(val)
        (weights if k in MPCWeights.__dataclass_fields__ else kw)[k] = val
    if weights:
        kw["weights"] = weights
    import inspect

    from controllers.mpc import MPCController
    allowed = set(inspect.signature(MPCController).parameters) - {"env", "wrap",
                                                                  "ipopt_options"}
    unknown = set(kw) - allowed
    if unknown:
        raise BenchError(f"controller {spec!r}: unknown parameter(s) {sorted(unknown)}; "
                         f"allowed: {sorted(allowed - {'weights'})} and the weights "
                         f"{sorted(MPCWeights.__dataclass_fields__)}")
    return name, kw


def sb3_spec_paths(spec: str) -> tuple[Path, Path | None]:
    """``sb3(RUN_DIR)`` or ``sb3(model.zip)`` -> (model zip, obs_norm.npz or None): a policy
    trained by ``train.train`` / ``train.imitation`` (its run directory)."""
    inner = spec[len("sb3("):-1].strip()
    if not spec.endswith(")") or not inner:
        raise BenchError(f"controller {spec!r}: expected sb3(RUN_DIR) or sb3(MODEL.zip)")
    p = Path(inner)
    model = p / "final_model.zip" if p.is_dir() else p
    if not model.is_file():
        raise BenchError(f"controller {spec!r}: no model file {model}")
    norm = model.parent / "obs_norm.npz"
    return model, norm if norm.is_file() else None


def check_controller(spec: str) -> None:
    if spec.startswith("sb3("):
        sb3_spec_paths(spec)
        if importlib.util.find_spec("stable_baselines3") is None:
            raise BenchError(f"controller {spec!r}: stable-baselines3 is not installed "
                             "(pip install 'rollover_gym[train]')")
        return
    if "(" in spec:
        name, kw = parse_mpc_spec(spec)
        if name not in ("mpc", "mpc_filter"):
            raise BenchError(f"controller {spec!r}: parameters are for mpc / mpc_filter only")
        from controllers.mpc import MPCController
        from .config import EnvConfig
        from .params import MachineParams
        try:     # the ranges, before any episode (the run's config may change the limit)
            MPCController.check_options(EnvConfig().cost.ltr_limit, MachineParams(), **kw)
        except ValueError as e:
            raise BenchError(f"controller {spec!r}: {e}") from None
        return
    if spec in BUILTIN_CONTROLLERS:
        if spec not in available_controllers():
            raise BenchError(f"controller {spec!r} is not available here (no shipped policy "
                             "or stable-baselines3 missing)")
        return
    if ":" not in spec:
        raise BenchError(f"controller {spec!r} is unknown; built-in: "
                         f"{available_controllers()}, or 'package.module:Class'")
    _import(spec, "controller")


def make_controller(spec: str, env):
    """A Controller for ``env`` from a built-in name or an import path."""
    from controllers import DriverOnly, MPCController, SpeedLimiter
    if spec.startswith("sb3("):
        from train.sb3_controller import SB3Controller
        return SB3Controller(env, *sb3_spec_paths(spec))
    if "(" in spec:
        name, kw = parse_mpc_spec(spec)
        wrap = DriverOnly(env) if name == "mpc_filter" else None
        return MPCController(env, wrap=wrap, **kw)
    if spec == "driver":
        return DriverOnly(env)
    if spec == "speed_limiter":
        return SpeedLimiter(env)
    if spec == "mpc":
        return MPCController(env)
    if spec == "mpc_filter":
        return MPCController(env, wrap=DriverOnly(env))
    if spec == "ppo":
        from train.sb3_controller import SB3Controller
        return SB3Controller.from_pretrained(env, "ppo")
    return _import(spec, "controller")(env)


def _path_rms(route, xs, ys) -> float:
    """RMS distance [m] of the trajectory to the path polyline (nearest sample)."""
    xy = route.xy
    d = [float(np.min(np.hypot(xy[:, 0] - x, xy[:, 1] - y))) for x, y in zip(xs, ys)]
    return float(np.sqrt(np.mean(np.square(d))))


def _est_value(out, key):
    return float(out[key] if isinstance(out, dict) else getattr(out, key))


def run_job(job: Job, trace_dir: str | None = None) -> dict[str, Any]:
    """Run one episode; returns its row (the ``error`` column set if it raised or ran
    past its time budget: ``timeout: ...``)."""
    row: dict[str, Any] = {k: float("nan") for k in COLUMNS}
    row.update(controller=job.controller, suite=job.suite, scenario=job.scenario,
               seed=job.seed, error="")
    envs: list = []
    try:
        with _episode_alarm(job.episode_timeout_s):
            row.update(_run_episode(job, trace_dir, envs))
    except EpisodeTimeout as e:
        row["error"] = f"timeout: {e}"
    except Exception as e:  # reported, never swallowed: the command exits non-zero
        row["error"] = f"{type(e).__name__}: {e}".replace("\n", " ")[:500]
        row["traceback"] = traceback.format_exc()
    finally:
        for env in envs:
            env.close()
    return row


def _run_episode(job: Job, trace_dir: str | None, envs: list) -> dict[str, Any]:
    """The episode's metrics (and its trace file); the env is put in ``envs`` for the
    caller to close whatever happens."""
    import gymnasium as gym

    import rollover_gym  # noqa: F401  (registers the env)
    env = gym.make(ENV_ID, scenario=job.scenario, config=job.config or None)
    envs.append(env)
    ctl = make_controller(job.controller, env)
    user_est = _import(job.estimator, "estimator")(env) if job.estimator else None
    obs, info = env.reset(seed=job.seed)
    ctl.reset(seed=job.seed, env_info=info)
    if user_est is not None and hasattr(user_est, "reset"):
        user_est.reset()
    trace, user = [info], []
    if user_est is not None:
        out = user_est.update(dict(env.unwrapped.last_measurement))
        user.append((_est_value(out, "ltr_la"), _est_value(out, "ltr_lo")))
    while True:
        obs, _, term, trunc, info = env.step(_timed_act(ctl, obs, info, job.step_timeout_s))
        trace.append(info)
        if user_est is not None:
            out = user_est.update(dict(env.unwrapped.last_measurement))
            user.append((_est_value(out, "ltr_la"), _est_value(out, "ltr_lo")))
        if term or trunc:
            break
    metrics = _metrics(env.unwrapped, trace, user, ctl.stats())
    if trace_dir is not None:
        cols = {k: np.array([t[k] for t in trace], dtype=float) for k in TRACE_KEYS}
        if user:
            cols["user_ltr_la"], cols["user_ltr_lo"] = np.array(user).T
        Path(trace_dir).mkdir(parents=True, exist_ok=True)
        with atomic_writer(Path(trace_dir) / trace_name(job), "wb") as f:
            np.savez_compressed(f, **cols)
    return metrics


def trace_name(job: Job) -> str:
    """A file name for the episode's trace; the controller spec may hold any path."""
    safe = re.sub(r"[^A-Za-z0-9_-]", "_", job.controller)
    if len(safe) > 80:      # a long run-directory path: its tail and a stable digest
        safe = safe[-60:] + "_" + hashlib.sha1(job.controller.encode()).hexdigest()[:10]
    return f"{job.scenario}__{safe}__s{job.seed}.npz"


def _stat_columns(stats: Any) -> dict[str, float]:
    """The controller's optional ``stats()`` keys as columns: a missing or non-numeric
    key is a blank (NaN) cell, never a failed episode."""
    stats = stats if isinstance(stats, dict) else {}
    out = {}
    for key in ("step_ms_p50", "step_ms_p95", "step_ms_max", "fallbacks"):
        try:
            out[key] = float(stats[key])
        except (KeyError, TypeError, ValueError):
            out[key] = float("nan")
    return out


def count_total(values) -> int:
    """Sum of a count column, blanks (NaN) skipped."""
    return int(sum(v for v in (float(x) for x in values) if math.isfinite(v)))


def _metrics(env, trace, user, stats) -> dict[str, Any]:
    la = np.array([t["ltr_la_true"] for t in trace])
    lo = np.array([t["ltr_lo_true"] for t in trace])
    est_la = np.array([t["ltr_la"] for t in trace])
    est_lo = np.array([t["ltr_lo"] for t in trace])
    dt = 1.0 / env.cfg.sim.ctrl_hz
    limit = env.cfg.cost.ltr_limit
    last = trace[-1]
    out = {"tip_up": bool(last["tip_up"]), "rollover": bool(last["rollover"]),
           "max_abs_ltr_la_true": float(np.abs(la).max()),
           "max_abs_ltr_lo_true": float(np.abs(lo).max()),
           "time_above_limit_s": float(dt * np.sum(np.maximum(np.abs(la), np.abs(lo)) > limit)),
           "reached_end": bool(last["is_success"]),
           "completion_time_s": float(last["t_s"]) if last["is_success"] else float("nan"),
           "episode_time_s": float(last["t_s"]),
           "path_rms_m": _path_rms(env.route, [t["x_m"] for t in trace],
                                   [t["y_m"] for t in trace]),
           "mean_speed_mps": float(np.mean([t["speed_mps"] for t in trace])),
           "est_rmse_la": float(np.sqrt(np.mean((est_la - la) ** 2))),
           "est_rmse_lo": float(np.sqrt(np.mean((est_lo - lo) ** 2))),
           **_stat_columns(stats)}
    if user:
        u = np.array(user)
        # a non-finite output is counted, not hidden: the RMSE is over the finite ones
        ok = np.isfinite(u)
        out["user_est_invalid"] = int(np.sum(~ok.all(axis=1)))
        for k, col, true in ((0, "user_est_rmse_la", la), (1, "user_est_rmse_lo", lo)):
            e = (u[:, k] - true)[ok[:, k]]
            out[col] = float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")
    return out


# ---- running many jobs --------------------------------------------------------------------
def make_jobs(suites, controllers, seeds, estimator=None, quick=False, config=None,
              episode_timeout_s=None, step_timeout_s=None) -> list[Job]:
    from .scenarios import list_scenarios
    jobs = []
    for suite in suites:
        names = list_scenarios(suite)
        if quick:
            names = names[:2]
        for name in names:
            for ctl in controllers:
                for seed in seeds:
                    jobs.append(Job(ctl, suite, name, int(seed), estimator, dict(config or {}),
                                    episode_timeout_s, step_timeout_s))
    return jobs


def _worker_init(parent_pid: int) -> None:
    """In each worker: Ctrl-C is the parent's to handle (it stops the workers), and a
    worker whose parent died (SIGKILL) exits within a second instead of running on."""
    import os
    import signal
    import threading
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)
    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def run_jobs(jobs: list[Job], workers: int = 1, backend: str = "process",
             trace_dir: str | None = None, progress: bool = True,
             on_row: Callable[[int, dict], None] | None = None) -> list[dict]:
    """Rows in the order of ``jobs`` (whatever the order of completion); ``on_row(i, row)``
    is called as each episode finishes. On Ctrl-C the workers are stopped at once (queued
    jobs cancelled, running ones terminated) and ``KeyboardInterrupt`` propagates."""
    bar = _progress(len(jobs), progress)
    rows: list[dict | None] = [None] * len(jobs)

    def done(i: int, row: dict) -> None:
        rows[i] = row
        if on_row is not None:
            on_row(i, row)
        bar.update(1)
    try:
        if backend == "ray":
            _run_ray(jobs, workers, trace_dir, done)
        elif workers <= 1:
            for i, j in enumerate(jobs):
                done(i, run_job(j, trace_dir))
        else:
            _run_pool(jobs, workers, trace_dir, done)
    finally:
        bar.close()
    return rows  # type: ignore[return-value]


def _run_pool(jobs, workers, trace_dir, done) -> None:
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed
    ex = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                             initializer=_worker_init, initargs=(os.getpid(),))
    try:
        futs = {ex.submit(run_job, j, trace_dir): i for i, j in enumerate(jobs)}
        for f in as_completed(futs):
            done(futs[f], f.result())
    except BaseException:
        for f in futs:
            f.cancel()
        for proc in list(getattr(ex, "_processes", {}).values()):   # running episodes
            proc.terminate()
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _run_ray(jobs, workers, trace_dir, done) -> None:
    import ray
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
    remote = ray.remote(run_job)
    refs = {remote.remote(j, trace_dir): i for i, j in enumerate(jobs)}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            done(refs[ready[0]], ray.get(ready[0]))
    except BaseException:
        for r in pending:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _progress(total: int, enabled: bool):
    try:
        from tqdm import tqdm
        return tqdm(total=total, disable=not enabled, desc="episodes", unit="ep")
    except ImportError:  # pragma: no cover - tqdm is a dependency
        class _Null:
            def update(self, n): ...
            def close(self): ...
        return _Null()


# ---- outputs ------------------------------------------------------------------------------
def write_csv(rows: list[dict], path: Path) -> None:
    import csv
    import io
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k)) for k in COLUMNS})
    atomic_write_text(path, buf.getvalue())


def _fmt(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201,
         2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069,
         2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def mean_ci(values) -> tuple[float, float]:
    """Mean and the half-width of its 95 % confidence interval (Student t, NaNs dropped)."""
    v = np.asarray([x for x in values if x is not None and not
                    (isinstance(x, float) and math.isnan(x))], dtype=float)
    if len(v) == 0:
        return float("nan"), float("nan")
    if len(v) == 1:
        return float(v[0]), float("nan")
    t = _T975[len(v) - 2] if len(v) - 1 <= len(_T975) else 1.96
    return float(v.mean()), float(t * v.std(ddof=1) / math.sqrt(len(v)))


def _is_number(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _invalid_note(rows: list[dict]) -> str:
    n = count_total(r.get("user_est_invalid", float("nan")) for r in rows)
    return f" ({n} non-finite outputs)" if n else ""


def invalid_user_outputs(rows: list[dict]) -> int:
    """Steps at which the user's estimator returned a non-finite LTR, over all rows."""
    return count_total(r.get("user_est_invalid", float("nan")) for r in rows)


def summarise(rows: list[dict]) -> str:
    """Markdown: one table per suite, one line per controller (mean +- 95 % CI)."""
    out = []
    suites = list(dict.fromkeys(r["suite"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    user = any(_is_number(r.get("user_est_invalid")) for r in rows)
    for suite in suites:
        base = {(r["scenario"], r["seed"]): r for r in rows
                if r["suite"] == suite and r["controller"] == "driver" and not r["error"]}
        out += [f"### {suite}", "",
                "| controller | episodes | errors | tip-ups | rollovers | max abs LTR_La | "
                "max abs LTR_Lo | time above limit s | reached end | completion time vs "
                "driver | path RMS m | mean speed m/s | estimator RMSE La | step ms p95 | "
                "fallbacks |" + (" your estimator RMSE La |" if user else ""),
                "|" + "---|" * (16 if user else 15)]
        for c in ctls:
            rs = [r for r in rows if r["suite"] == suite and r["controller"] == c]
            ok = [r for r in rs if not r["error"]]
            ratio = [r["completion_time_s"] / base[(r["scenario"], r["seed"])]["completion_time_s"]
                     for r in ok if (r["scenario"], r["seed"]) in base
                     and r["reached_end"] and base[(r["scenario"], r["seed"])]["reached_end"]]

            def mc(key, fmt="{:.2f}", src=ok):
                m, h = mean_ci([r[key] for r in src])
                return "–" if math.isnan(m) else (fmt.format(m) + ("" if math.isnan(h) else
                                                                    " ± " + fmt.format(h)))
            rm, rh = mean_ci(ratio)
            out.append(
                f"| {c} | {len(rs)} | {len(rs) - len(ok)} | {sum(bool(r['tip_up']) for r in ok)} "
                f"| {sum(bool(r['rollover']) for r in ok)} | {mc('max_abs_ltr_la_true')} | "
                f"{mc('max_abs_ltr_lo_true')} | {mc('time_above_limit_s')} | "
                f"{sum(bool(r['reached_end']) for r in ok)}/{len(ok)} | "
                + ("–" if math.isnan(rm) else f"{rm:.3f}" + ("" if math.isnan(rh) else f" ± {rh:.3f}"))
                + f" | {mc('path_rms_m')} | {mc('mean_speed_mps')} | {mc('est_rmse_la', '{:.3f}')} "
                f"| {mc('step_ms_p95')} | {count_total(r['fallbacks'] for r in ok)} |"
                + (f" {mc('user_est_rmse_la', '{:.3f}')}{_invalid_note(ok)} |" if user else ""))
        out.append("")
    errs = [r for r in rows if r["error"]]
    if errs:
        out += ["### errors", ""] + [f"- {r['controller']} / {r['scenario']} / seed {r['seed']}: "
                                     f"{r['error']}" for r in errs] + [""]
    return "\n".join(out)


def plot_outputs(rows: list[dict], trace_dir: Path, out_dir: Path) -> list[Path]:
    """Estimated vs true LTR per scenario (seed Figure 12 style, first controller, first
    seed), trajectories on the terrain, and the LTR traces of all controllers on each
    accident scenario."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .config import EnvConfig
    from .scenarios import load
    from .terrain import Terrain
    written = []
    real_dir(out_dir)
    ok = [r for r in rows if not r["error"]]
    scenarios = list(dict.fromkeys((r["suite"], r["scenario"]) for r in ok))
    for suite, name in scenarios:
        rs = [r for r in ok if r["scenario"] == name]
        seed = min(r["seed"] for r in rs)
        rs = [r for r in rs if r["seed"] == seed]
        tr = {r["controller"]: np.load(trace_dir / trace_name(Job(r["controller"], suite, name, seed)))
              for r in rs}
        first = next(iter(tr))
        d = tr[first]
        fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for ax, k in zip(axs, ("la", "lo")):
            ax.plot(d["t_s"], d[f"ltr_{k}_true"], "k-", lw=1.2, label="true (strain gauges)")
            ax.plot(d["t_s"], d[f"ltr_{k}"], "r--", lw=1.0, label="estimated")
            if "user_ltr_la" in d:
                ax.plot(d["t_s"], d[f"user_ltr_{k}"], "b:", lw=1.0, label="user estimator")
            ax.set_ylabel(f"LTR_{'La' if k == 'la' else 'Lo'}")
            ax.grid(alpha=0.3)
        axs[0].legend(fontsize=7, loc="best")
        axs[0].set_title(f"{name}: estimated vs true LTR ({first}, seed {seed})", fontsize=9)
        axs[1].set_xlabel("t [s]")
        fig.tight_layout()
        p = out_dir / f"ltr_{name}.png"
        save_figure(fig, p, dpi=90)
        plt.close(fig)
        written.append(p)
        sc = load(name)
        xy = sc.route().xy
        allx = np.concatenate([xy[:, 0]] + [t["x_m"] for t in tr.values()])
        ally = np.concatenate([xy[:, 1]] + [t["y_m"] for t in tr.values()])
        X, Y = np.meshgrid(np.linspace(allx.min() - 10, allx.max() + 10, 100),
                           np.linspace(ally.min() - 10, ally.max() + 10, 100))
        fig, ax = plt.subplots(figsize=(6.5, 5))
        cs = ax.contourf(X, Y, Terrain(sc.terrain).height_m(X, Y), levels=16, cmap="terrain")
        fig.colorbar(cs, ax=ax, label="terrain height [m]")
        ax.plot(xy[:, 0], xy[:, 1], "k--", lw=1, label="path")
        for c, t in tr.items():
            ax.plot(t["x_m"], t["y_m"], lw=1.3, label=c)
        ax.set_aspect("equal")
        ax.legend(fontsize=7)
        ax.set_title(f"{name}: trajectories", fontsize=9)
        fig.tight_layout()
        p = out_dir / f"trajectory_{name}.png"
        save_figure(fig, p, dpi=90)
        plt.close(fig)
        written.append(p)
        if suite == "accident":
            fig, ax = plt.subplots(figsize=(8, 3.5))
            for c, t in tr.items():
                ax.plot(t["t_s"], np.maximum(np.abs(t["ltr_la_true"]), np.abs(t["ltr_lo_true"])),
                        lw=1.2, label=c)
            ax.axhline(EnvConfig().cost.ltr_limit, color="r", ls=":", lw=1, label="limit")
            ax.set_ylim(0, 1.05)
            ax.set_xlabel("t [s]")
            ax.set_ylabel("max(|LTR_La|, |LTR_Lo|) true")
            ax.set_title(f"{name}: all preventers", fontsize=9)
            ax.legend(fontsize=7, ncol=3)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            p = out_dir / f"accident_{name}.png"
            save_figure(fig, p, dpi=90)
            plt.close(fig)
            written.append(p)
    return written


def manifest(args: dict, jobs: list[Job], duration_s: float) -> dict:
    import importlib.metadata as md
    try:
        version = md.version("rollover_gym")
    except md.PackageNotFoundError:  # pragma: no cover
        version = "unknown"
    import os
    return {"package": "rollover_gym", "version": version, "arguments": args,
            "jobs": len(jobs), "seeds": sorted({j.seed for j in jobs}),
            "suites": sorted({j.suite for j in jobs}),
            "controllers": list(dict.fromkeys(j.controller for j in jobs)),
            "machine": {"platform": platform.platform(), "python": platform.python_version(),
                        "cpus": os.cpu_count(), "processor": platform.processor()},
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "duration_s": round(duration_s, 1)}


def _job_key(j: Job | dict) -> tuple:
    get = j.get if isinstance(j, dict) else lambda k: getattr(j, k)
    return (get("controller"), get("suite"), get("scenario"), int(get("seed")))


def clear_owned(out: Path) -> None:
    """Remove what an earlier run wrote into ``out`` (the files named in OWNED_FILES, its
    traces and plots), so that a fresh run never mixes with old results; nothing else in
    the folder is touched and links are removed, not followed."""
    for name in OWNED_FILES:
        p = out / name
        if p.is_symlink() or p.is_file():
            p.unlink()
    for sub, pattern in (("traces", "*.npz"), ("plots", "*.png")):
        d = out / sub
        if d.is_dir() and not d.is_symlink():
            for p in d.glob(pattern):
                if p.is_symlink() or p.is_file():
                    p.unlink()


def read_partial(out: Path) -> list[dict]:
    """The rows of the finished episodes of an interrupted or killed run (a line cut by
    a kill mid-write is skipped: that episode runs again)."""
    rows = []
    p = out / PARTIAL
    if not p.is_file():
        return rows
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def _resume_state(out: Path, args: dict) -> list[dict]:
    """Check that ``out`` holds a run with the same options; its finished rows."""
    try:
        old = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        raise BenchError(f"--resume {str(out)!r}: no readable manifest.json of an earlier "
                         "run there") from None
    keys = ("suites", "controllers", "seeds", "quick", "estimator")
    old_args = old.get("arguments", {})
    diff = [k for k in keys if old_args.get(k) != args.get(k)]
    if diff:
        raise BenchError(f"--resume {str(out)!r}: the run there had other options "
                         f"({', '.join(f'{k}={old_args.get(k)!r}' for k in diff)}); "
                         "resume with the same suites, controllers, seeds, quick, estimator")
    return read_partial(out)


def bench(suites=DEFAULT_SUITES, controllers=None, seeds=(0,), workers=1, backend="process",
          out_dir="out/bench", quick=False, estimator=None, progress=True,
          plots=True, resume=False, episode_timeout_s=None,
          step_timeout_s=None) -> tuple[list[dict], Path]:
    """Run the benchmark and write episodes.csv, summary.md, plots/ and manifest.json.

    Every finished episode is appended to ``episodes.partial.jsonl`` as it ends. Ctrl-C
    stops the workers at once, writes ``episodes.csv``/``summary.md`` of the finished
    episodes and a manifest with ``"status": "interrupted"``, then raises
    :class:`BenchInterrupted`. ``resume=True`` runs only the episodes missing from the
    run in ``out_dir`` (same options, else :class:`BenchError`); a fresh run first
    clears what an earlier run wrote there (:func:`clear_owned`)."""
    from .scenarios import SUITES
    for s in suites:
        if s not in SUITES:
            raise BenchError(f"suite {s!r} is unknown; allowed: {list(SUITES)}")
    controllers = list(controllers or available_controllers())
    for c in controllers:
        check_controller(c)
    if estimator is not None:
        _import(estimator, "estimator")
    if backend not in ("process", "ray"):
        raise BenchError(f"backend {backend!r} is unknown; allowed: ['process', 'ray']")
    out = Path(out_dir)
    try:             # before any episode runs: an unwritable folder loses nothing
        check_writable_dir(out)
    except OSError as e:
        raise BenchError(str(e)) from e
    t0 = time.perf_counter()
    for name, v in (("--episode-timeout", episode_timeout_s), ("--step-timeout", step_timeout_s)):
        if v is not None and not (isinstance(v, (int, float)) and 0 < v < 1e6):
            raise BenchError(f"{name} = {v!r}: a number of seconds in (0, 1e6)")
    jobs = make_jobs(suites, controllers, seeds, estimator, quick,
                     episode_timeout_s=episode_timeout_s, step_timeout_s=step_timeout_s)
    args = dict(suites=list(suites), controllers=controllers, seeds=[int(x) for x in seeds],
                workers=workers, backend=backend, quick=quick, estimator=estimator,
                episode_timeout_s=episode_timeout_s, step_timeout_s=step_timeout_s)
    if resume:
        finished = {_job_key(r): r for r in _resume_state(out, args)}
    else:
        clear_owned(out)
        finished = {}
    _write_manifest(out, args, jobs, t0, "running")
    trace_dir = real_dir(out / "traces")
    todo = [j for j in jobs if _job_key(j) not in finished]
    fd = os.open(out / PARTIAL, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    with os.fdopen(fd, "a", encoding="utf-8") as partial:
        def keep(i: int, row: dict) -> None:
            finished[_job_key(todo[i])] = row
            partial.write(json.dumps(row) + "\n")
            partial.flush()
        try:
            run_jobs(todo, workers, backend, str(trace_dir), progress, on_row=keep)
        except KeyboardInterrupt:
            rows = [finished[_job_key(j)] for j in jobs if _job_key(j) in finished]
            _write_tables(out, rows)
            _write_manifest(out, args, jobs, t0, "interrupted", len(rows))
            raise BenchInterrupted(out, len(rows), len(jobs)) from None
    rows = [finished[_job_key(j)] for j in jobs]
    _write_tables(out, rows)
    if plots:
        plot_outputs(rows, trace_dir, out / "plots")
    _write_manifest(out, args, jobs, t0, "complete", len(rows))
    (out / PARTIAL).unlink()
    return rows, out


def _write_tables(out: Path, rows: list[dict]) -> None:
    write_csv(rows, out / "episodes.csv")
    atomic_write_text(out / "summary.md", f"# rollover_gym benchmark\n\n{summarise(rows)}\n")


def _write_manifest(out: Path, args: dict, jobs: list[Job], t0: float, status: str,
                    finished: int = 0) -> None:
    m = manifest(args, jobs, time.perf_counter() - t0)
    m.update(status=status, finished=finished)
    atomic_write_text(out / "manifest.json", json.dumps(m, indent=2))
