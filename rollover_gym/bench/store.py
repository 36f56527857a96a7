"""The run folder: manifest, the append-only partial rows, resume and what a run owns."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

from estimator.atomic import atomic_write_text

from .errors import BenchError
from .report import write_csv
from .summary import summarise
from .video import list_videos
from .runner import Job

PARTIAL = "episodes.partial.jsonl"   # one JSON row per finished episode, appended as it ends
OWNED_FILES = ("episodes.csv", "summary.md", "report.html", "manifest.json", PARTIAL)


DEPENDENCIES = ("numpy", "pybullet", "gymnasium", "casadi", "matplotlib", "pyyaml",
                "stable-baselines3", "torch", "ray", "optuna", "imageio-ffmpeg")


def dependency_versions() -> dict[str, str | None]:
    """The installed version of each dependency that can change a result (None: absent)."""
    import importlib.metadata as md
    out: dict[str, str | None] = {}
    for name in DEPENDENCIES:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out


def git_state() -> dict[str, str | bool | None]:
    """The source's git commit and whether the tree had uncommitted changes (None outside
    a git checkout, e.g. an installed wheel)."""
    import subprocess
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": bool(dirty)}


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
            "git": git_state(), "dependencies": dependency_versions(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "duration_s": round(duration_s, 1)}


def job_key(j: Job | dict) -> tuple:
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
    for sub, pattern in (("traces", "*.npz"), ("plots", "*.png"), ("videos", "*.mp4")):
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


def resume_state(out: Path, args: dict) -> list[dict]:
    """Check that ``out`` holds a run with the same options; its finished rows."""
    try:
        old = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        raise BenchError(f"--resume {str(out)!r}: no readable manifest.json of an earlier "
                         "run there") from None
    keys = ("suites", "controllers", "seeds", "quick", "estimator", "video", "sensor_faults",
            "env_config")
    old_args = old.get("arguments", {})
    # recorded before the option existed
    defaults = {"video": False, "sensor_faults": [], "env_config": {}}
    diff = [k for k in keys if old_args.get(k, defaults.get(k)) != args.get(k)]
    if diff:
        raise BenchError(f"--resume {str(out)!r}: the run there had other options "
                         f"({', '.join(f'{k}={old_args.get(k)!r}' for k in diff)}); "
                         "resume with the same suites, controllers, seeds, quick, estimator, video, "
                         "tramline, sensor faults, env config")
    return read_partial(out)


def write_tables(out: Path, rows: list[dict]) -> None:
    write_csv(rows, out / "episodes.csv")
    atomic_write_text(out / "summary.md",
                      f"# rollover_gym benchmark\n\n{summarise(rows, list_videos(out))}\n")


def record_earlier_run(out: Path, kept: int) -> None:
    """On ``--resume``: the earlier run's manifest lists itself under ``earlier_runs``
    (date, commit, duration, how many of its rows are kept), which every later manifest of
    the folder carries on (:func:`write_manifest`): a resumed run's results name the runs
    their rows came from (``tools/results_doc.py``)."""
    p = out / "manifest.json"
    old = json.loads(p.read_text(encoding="utf-8"))      # (resume_state has read it)
    run = {"date": old.get("date"), "commit": (old.get("git") or {}).get("commit"),
           "duration_s": old.get("duration_s"), "episodes_kept": int(kept)}
    old["earlier_runs"] = list(old.get("earlier_runs", [])) + [run]
    atomic_write_text(p, json.dumps(old, indent=2))


def write_manifest(out: Path, args: dict, jobs: list[Job], t0: float, status: str,
                    finished: int = 0) -> None:
    m = manifest(args, jobs, time.perf_counter() - t0)
    m.update(status=status, finished=finished)
    try:                       # the earlier runs of a resumed folder (a fresh run has none)
        earlier = json.loads((out / "manifest.json").read_text(encoding="utf-8")).get(
            "earlier_runs", [])
    except (OSError, json.JSONDecodeError):
        earlier = []
    if earlier:
        m["earlier_runs"] = earlier
    atomic_write_text(out / "manifest.json", json.dumps(m, indent=2))
