"""Running benchmark episodes: one job = (controller, suite, scenario, seed); serial, a
process pool or Ray; per-episode and per-step wall-clock budgets; the episode's metrics."""

from __future__ import annotations

import contextlib
import hashlib
import math
import re
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from controllers import run_episode
from controllers.oracle import OracleController, episode_is_safe
from controllers.registry import import_spec, make_controller
from estimator.atomic import atomic_writer

from .. import ENV_ID
from .video import VIDEO_FPS, VIDEO_SIZE, VIDEO_SUITES, FrameRecorder, write_video

COLUMNS = ("controller", "suite", "scenario", "seed", "tip_up", "rollover", "boom_strike",
           "left_field",
           "max_abs_ltr_la_true", "max_abs_ltr_lo_true", "time_above_limit_s",
           "completion_time_s", "reached_end", "truncated", "episode_time_s", "path_rms_m",
           "max_path_error_m", "on_path", "min_boom_clearance_m", "min_boom_gap_m",
           "mean_speed_mps",
           "est_rmse_la", "est_rmse_lo", "user_est_rmse_la", "user_est_rmse_lo",
           "user_est_invalid",
           "step_ms_p50", "step_ms_p95", "step_ms_max", "fallbacks", "infeasible_steps",
           "safe_completion", "oracle_cap_mps", "oracle_feasible", "error")
TRAMLINE_M = 1.0        # "on the path": within this of it all the way (a tramline's tolerance)
TRACE_KEYS = ("t_s", "x_m", "y_m", "ltr_la_true", "ltr_lo_true", "ltr_la", "ltr_lo",
              "speed_mps", "boom_height_m")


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
    video: bool = False                      # film it into <trace_dir>/../videos/
    tramline_m: float = TRAMLINE_M           # "on the path": within this of it throughout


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
    render = dict(render_mode="rgb_array", render_width=VIDEO_SIZE[0],
                  render_height=VIDEO_SIZE[1]) if job.video else {}
    env = gym.make(ENV_ID, scenario=job.scenario, config=job.config or None, **render)
    envs.append(env)
    env.unwrapped.render_label = job.controller if len(job.controller) <= 40 else "user policy"
    ctl = make_controller(job.controller, env)
    if isinstance(ctl, OracleController) and "tramline_m" not in job.controller:
        ctl.tramline_m = job.tramline_m       # the oracle's completion check: the run's line
    user_est = import_spec(job.estimator, "estimator")(env) if job.estimator else None
    user: list[tuple[float, float]] = []
    observe = None
    if user_est is not None:
        if hasattr(user_est, "reset"):
            user_est.reset()

        def observe(env_, info):     # the user's estimator on the step's sensor readings
            out = user_est.update(dict(env_.unwrapped.last_measurement))
            user.append((_est_value(out, "ltr_la"), _est_value(out, "ltr_lo")))
    recorder = FrameRecorder(every=max(1, round(env.unwrapped.cfg.sim.ctrl_hz / VIDEO_FPS))) \
        if job.video else None
    trace = run_episode(env, ctl, seed=job.seed, observe=_both(observe, recorder),
                        act=lambda c, obs, info: _timed_act(c, obs, info, job.step_timeout_s))
    if recorder is not None and trace_dir is not None:
        write_video(Path(trace_dir).parent / "videos" / video_name(job), recorder.finish())
    metrics = _metrics(env.unwrapped, trace, user, ctl.stats(), job.tramline_m)
    if trace_dir is not None:
        cols = {k: np.array([t[k] for t in trace], dtype=float) for k in TRACE_KEYS}
        if user:
            cols["user_ltr_la"], cols["user_ltr_lo"] = np.array(user).T
        Path(trace_dir).mkdir(parents=True, exist_ok=True)
        with atomic_writer(Path(trace_dir) / trace_name(job), "wb") as f:
            np.savez_compressed(f, **cols)
    return metrics


def _both(first, second):
    """One observe hook calling both (either may be None)."""
    hooks = [h for h in (first, second) if h is not None]
    if not hooks:
        return None

    def observe(env, info) -> None:
        for h in hooks:
            h(env, info)
    return observe


def video_name(job: Job) -> str:
    return trace_name(job)[:-len(".npz")] + ".mp4"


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
    for key in ("step_ms_p50", "step_ms_p95", "step_ms_max", "fallbacks", "infeasible_steps",
                "oracle_cap_mps", "oracle_feasible"):
        try:
            out[key] = float(stats[key])
        except (KeyError, TypeError, ValueError):
            out[key] = float("nan")
    return out


def count_total(values) -> int:
    """Sum of a count column, blanks (NaN) skipped."""
    return int(sum(v for v in (float(x) for x in values) if math.isfinite(v)))


def _nanmin(values) -> float:
    """The least finite value of ``values`` (inf and NaN skipped); NaN when there is none."""
    v = np.asarray(values, dtype=float)
    return float(np.nanmin(v)) if np.isfinite(v).any() else float("nan")


def _metrics(env, trace, user, stats, tramline_m: float = TRAMLINE_M) -> dict[str, Any]:
    la = np.array([t["ltr_la_true"] for t in trace])
    lo = np.array([t["ltr_lo_true"] for t in trace])
    est_la = np.array([t["ltr_la"] for t in trace])
    est_lo = np.array([t["ltr_lo"] for t in trace])
    dt = 1.0 / env.cfg.sim.ctrl_hz
    limit = env.cfg.cost.ltr_limit
    last = trace[-1]
    path_d = env.route.distances([t["x_m"] for t in trace], [t["y_m"] for t in trace])
    clearance = np.array([t["boom_clearance_m"] for t in trace], dtype=float)
    ended = bool(last["is_success"]) or bool(last["rollover"]) or bool(last["left_field"])
    out = {"tip_up": bool(last["tip_up"]), "rollover": bool(last["rollover"]),
           "boom_strike": bool(last["boom_strike"]), "left_field": bool(last["left_field"]),
           "max_abs_ltr_la_true": float(np.abs(la).max()),
           "max_abs_ltr_lo_true": float(np.abs(lo).max()),
           "time_above_limit_s": float(dt * np.sum(np.maximum(np.abs(la), np.abs(lo)) > limit)),
           "reached_end": bool(last["is_success"]),
           "completion_time_s": float(last["t_s"]) if last["is_success"] else float("nan"),
           "truncated": not ended,          # the scenario's time ran out before the end
           "episode_time_s": float(last["t_s"]),
           "path_rms_m": float(np.sqrt(np.mean(path_d ** 2))),
           "max_path_error_m": float(path_d.max()),
           "min_boom_clearance_m": _nanmin(clearance),
           # the whole boom's (any link within PyBullet's contact threshold; blank: never)
           "min_boom_gap_m": _nanmin([t["boom_gap_m"] for t in trace]),
           "mean_speed_mps": float(np.mean([t["speed_mps"] for t in trace])),
           "est_rmse_la": float(np.sqrt(np.mean((est_la - la) ** 2))),
           "est_rmse_lo": float(np.sqrt(np.mean((est_lo - lo) ** 2))),
           **_stat_columns(stats)}
    # safe completion (issue 16.2): the end reached on the path (a tramline: <= tramline_m
    # from it throughout), with no event and the true |LTR| within the limit
    out["on_path"] = bool(out["max_path_error_m"] <= tramline_m)
    out["safe_completion"] = bool(out["reached_end"] and out["on_path"]
                                  and episode_is_safe(trace, limit))   # the oracle's rule
    if user:
        u = np.array(user)
        # a non-finite output is counted, not hidden: the RMSE is over the finite ones
        ok = np.isfinite(u)
        out["user_est_invalid"] = int(np.sum(~ok.all(axis=1)))
        for k, col, true in ((0, "user_est_rmse_la", la), (1, "user_est_rmse_lo", lo)):
            e = (u[:, k] - true)[ok[:, k]]
            out[col] = float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")
    return out


def make_jobs(suites, controllers, seeds, estimator=None, quick=False, config=None,
              episode_timeout_s=None, step_timeout_s=None, video=False,
              tramline_m=TRAMLINE_M) -> list[Job]:
    """One job per suite scenario x controller x seed; with ``video``, the first seed of
    each scenario of the :data:`~.video.VIDEO_SUITES` is filmed."""
    from ..scenarios import list_scenarios
    jobs = []
    for suite in suites:
        names = list_scenarios(suite)
        if quick:
            names = names[:2]
        for name in names:
            for ctl in controllers:
                for seed in seeds:
                    film = bool(video) and suite in VIDEO_SUITES and seed == seeds[0]
                    jobs.append(Job(ctl, suite, name, int(seed), estimator, dict(config or {}),
                                    episode_timeout_s, step_timeout_s, film,
                                    float(tramline_m)))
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
