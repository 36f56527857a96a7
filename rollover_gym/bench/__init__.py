"""``rollover-gym bench``: compare rollover preventers on the calibrated scenario suites.

Rooms: :mod:`.runner` (jobs, episodes, metrics, backends), :mod:`.report` (CSV, summary,
plots), :mod:`.store` (manifest, partial rows, resume), :mod:`.tune` (MPC sweeps). This
package is the only one below the CLI that imports ``controllers`` and ``train``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from controllers.registry import (BUILTIN_CONTROLLERS, ControllerSpecError,
                                  available_controllers, check_controller, import_spec,
                                  make_controller)
from estimator.atomic import check_writable_dir, real_dir

from .errors import BenchError, BenchInterrupted
from .report import plot_outputs, write_csv
from .summary import accident_table, invalid_user_outputs, mean_ci, summarise
from .runner import (COLUMNS, TRACE_KEYS, TRAMLINE_M, EpisodeTimeout, Job, count_total, make_jobs, run_job,
                     run_jobs, trace_name)
from .html import write_report
from .video import VideoError, check_encoder
from .store import (OWNED_FILES, PARTIAL, clear_owned, job_key, manifest, read_partial,
                    record_earlier_run, resume_state, write_manifest, write_tables)

DEFAULT_SUITES = ("campaign", "accident")

__all__ = ["BUILTIN_CONTROLLERS", "accident_table", "BenchError", "BenchInterrupted", "COLUMNS", "DEFAULT_SUITES",
           "EpisodeTimeout", "Job", "OWNED_FILES", "PARTIAL", "TRACE_KEYS", "available_controllers",
           "bench", "check_controller", "clear_owned", "count_total", "invalid_user_outputs",
           "make_controller", "make_jobs", "manifest", "mean_ci", "plot_outputs", "read_partial",
           "run_job", "run_jobs", "summarise", "trace_name", "write_csv"]


def bench(suites=DEFAULT_SUITES, controllers=None, seeds=(0,), workers=1, backend="process",
          out_dir="out/bench", quick=False, estimator=None, progress=True,
          plots=True, resume=False, episode_timeout_s=None,
          step_timeout_s=None, video=False, tramline_m=TRAMLINE_M,
          sensor_faults=None, env_config=None) -> tuple[list[dict], Path]:
    """Run the benchmark and write episodes.csv, summary.md, report.html, plots/ and
    manifest.json (and videos/ with ``video``: each accident scenario x controller, the
    first seed, :mod:`.video`). ``sensor_faults``: a list of fault mappings
    (:class:`~rollover_gym.sim.faults.SensorFault`) fed to every episode's estimator.
    ``env_config``: a partial :class:`~rollover_gym.envs.config.EnvConfig` (a mapping)
    merged onto the defaults for every episode (checked first, recorded in the manifest).

    Every finished episode is appended to ``episodes.partial.jsonl`` as it ends. Ctrl-C
    stops the workers at once, writes ``episodes.csv``/``summary.md`` of the finished
    episodes and a manifest with ``"status": "interrupted"``, then raises
    :class:`BenchInterrupted`. ``resume=True`` runs only the episodes missing from the
    run in ``out_dir`` (same options, else :class:`BenchError`); a fresh run first
    clears what an earlier run wrote there (:func:`clear_owned`)."""
    controllers = list(controllers or available_controllers())
    out = Path(out_dir)
    _check_request(suites, controllers, estimator, backend, out, episode_timeout_s,
                   step_timeout_s)
    if not (isinstance(tramline_m, (int, float)) and 0.1 <= tramline_m <= 20.0):
        raise BenchError(f"--tramline-m = {tramline_m!r}: metres in [0.1, 20]")
    if video:
        try:
            check_encoder()
        except VideoError as e:
            raise BenchError(str(e)) from None
    faults = check_sensor_faults(sensor_faults)
    env_config = check_env_config(env_config, faults)
    t0 = time.perf_counter()
    config = dict(env_config)
    if faults:
        config["sensors"] = {**config.get("sensors", {}), "faults": faults}
    jobs = make_jobs(suites, controllers, seeds, estimator, quick, config=config or None,
                     episode_timeout_s=episode_timeout_s, step_timeout_s=step_timeout_s,
                     video=video, tramline_m=tramline_m)
    args = dict(suites=list(suites), controllers=controllers, seeds=[int(x) for x in seeds],
                workers=workers, backend=backend, quick=quick, estimator=estimator,
                episode_timeout_s=episode_timeout_s, step_timeout_s=step_timeout_s,
                video=bool(video), tramline_m=float(tramline_m), sensor_faults=faults,
                env_config=env_config)
    if resume:
        finished = {job_key(r): r for r in resume_state(out, args)}
        record_earlier_run(out, len(finished))
    else:
        clear_owned(out)
        finished = {}
    write_manifest(out, args, jobs, t0, "running")
    trace_dir = real_dir(out / "traces")
    _run_missing(jobs, finished, out, trace_dir, workers, backend, progress, args, t0)
    rows = [finished[job_key(j)] for j in jobs]
    write_tables(out, rows)
    if plots:
        plot_outputs(rows, trace_dir, out / "plots", ltr_limit=_run_ltr_limit(jobs))
    write_manifest(out, args, jobs, t0, "complete", len(rows))
    write_report(out, rows)
    (out / PARTIAL).unlink()
    return rows, out


def check_env_config(env_config, faults: list) -> dict:
    """The partial environment config as a plain mapping, built once onto the defaults so
    that a wrong field or value is named before any episode runs."""
    from ..envs.config import load_config
    from ..params import ParameterError
    if not env_config:
        return {}
    if not isinstance(env_config, dict):
        raise BenchError(f"env config must be a mapping of config sections, got {env_config!r}")
    try:
        load_config(env_config)
    except (ParameterError, TypeError) as e:
        raise BenchError(f"env config: {e}") from None
    if faults and (env_config.get("sensors") or {}).get("faults"):
        raise BenchError("sensor faults given twice: in the env config's sensors.faults and "
                         "as --sensor-faults; give them once")
    return json.loads(json.dumps(env_config))        # plain JSON for the manifest


def check_sensor_faults(faults) -> list[dict]:
    """The fault schedule as plain mappings (JSON for the manifest), each validated."""
    from ..params import ParameterError
    from ..sim.faults import SensorFault
    if not faults:
        return []
    if not isinstance(faults, list):
        raise BenchError(f"sensor faults must be a list of faults, got {faults!r}")
    out = []
    for i, f in enumerate(faults):
        try:
            fault = SensorFault.from_dict(f, f"sensor_faults[{i}]")
        except (ParameterError, TypeError) as e:
            raise BenchError(f"sensor_faults[{i}]: {e}") from None
        out.append({"kind": fault.kind, "channels": list(fault.channels),
                    "start_s": fault.start_s, "duration_s": fault.duration_s,
                    "value": fault.value})
    return out


def _check_request(suites, controllers, estimator, backend, out: Path, episode_timeout_s,
                   step_timeout_s) -> None:
    """Every option checked before any episode runs (:class:`BenchError` names it)."""
    from ..scenarios import SUITES, ScenarioError, is_generated_suite, list_scenarios
    for s in suites:
        if is_generated_suite(s):
            try:
                list_scenarios(s)
            except ScenarioError as e:
                raise BenchError(str(e)) from None
        elif s not in SUITES:
            raise BenchError(f"suite {s!r} is unknown; allowed: {list(SUITES)} or "
                             "generated:accident:N:S")
    try:
        for c in controllers:
            check_controller(c)
        if estimator is not None:
            import_spec(estimator, "estimator")
    except ControllerSpecError as e:
        raise BenchError(str(e)) from None
    if backend not in ("process", "ray"):
        raise BenchError(f"backend {backend!r} is unknown; allowed: ['process', 'ray']")
    try:             # before any episode runs: an unwritable folder loses nothing
        check_writable_dir(out)
    except OSError as e:
        raise BenchError(str(e)) from e
    for name, v in (("--episode-timeout", episode_timeout_s), ("--step-timeout", step_timeout_s)):
        if v is not None and not (isinstance(v, (int, float)) and 0 < v < 1e6):
            raise BenchError(f"{name} = {v!r}: a number of seconds in (0, 1e6)")


def _run_missing(jobs, finished: dict, out: Path, trace_dir: Path, workers, backend, progress,
                 args: dict, t0: float) -> None:
    """Run the jobs not in ``finished``, appending each row to the partial file as it
    ends; on Ctrl-C write what finished and raise :class:`BenchInterrupted`."""
    todo = [j for j in jobs if job_key(j) not in finished]
    fd = os.open(out / PARTIAL, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    with os.fdopen(fd, "a", encoding="utf-8") as partial:
        def keep(i: int, row: dict) -> None:
            finished[job_key(todo[i])] = row
            partial.write(json.dumps(row) + "\n")
            partial.flush()
        try:
            run_jobs(todo, workers, backend, str(trace_dir), progress, on_row=keep)
        except KeyboardInterrupt:
            rows = [finished[job_key(j)] for j in jobs if job_key(j) in finished]
            write_tables(out, rows)
            write_manifest(out, args, jobs, t0, "interrupted", len(rows))
            raise BenchInterrupted(out, len(rows), len(jobs)) from None


def _run_ltr_limit(jobs) -> float:
    """The run's |LTR| limit (from the jobs' env config, not the default)."""
    from ..envs.config import load_config
    return load_config(jobs[0].config or None).cost.ltr_limit if jobs else \
        load_config(None).cost.ltr_limit
