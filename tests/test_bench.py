"""The benchmark command (issue 7): outputs, errors, plug-ins, backends."""

import csv
import json
import math
import sys
from pathlib import Path

import pytest

from rollover_gym.bench import COLUMNS, make_jobs, run_jobs
from rollover_gym.cli import main

sys.path.insert(0, str(Path(__file__).parent))   # the plug-in module for in-process runs
from helpers import quick_smoke_bench  # noqa: E402


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_quick_bench_writes_all_outputs(tmp_path):
    out = tmp_path / "b"
    rc = main(["bench", "--quick", "--suite", "smoke,accident", "--controllers",
               "driver,speed_limiter", "--out", str(out), "--no-progress"])
    assert rc == 0
    rows = _rows(out / "episodes.csv")
    assert list(rows[0]) == list(COLUMNS)
    assert len(rows) == 2 * 2 * 2                       # suites x 2 scenarios x controllers
    acc = [r for r in rows if r["suite"] == "accident" and r["controller"] == "driver"]
    assert all(r["tip_up"] == "True" for r in acc)     # the driver alone tips up there
    assert all(r["error"] == "" for r in rows)
    summary = (out / "summary.md").read_text()
    assert "### smoke" in summary and "### accident" in summary and "±" in summary
    man = json.loads((out / "manifest.json").read_text())
    assert man["jobs"] == 8 and man["seeds"] == [0] and "machine" in man
    plots = {p.name for p in (out / "plots").glob("*.png")}
    names = {r["scenario"] for r in rows}
    for n in names:
        assert f"ltr_{n}.png" in plots and f"trajectory_{n}.png" in plots
    assert any(p.startswith("accident_") for p in plots)


@pytest.mark.parametrize("argv", [
    ["bench", "--controllers", "nosuch"],
    ["bench", "--suite", "nosuch"],
    ["bench", "--seeds", "3-1"],
    ["bench", "--seeds", "a"],
    ["bench", "--workers", "0"],
    ["bench", "--backend", "spark"],
    ["bench", "--controllers", "nosuchpkg.mod:Cls"],
    ["bench", "--controllers", "sb3(no/such/run)"],
    ["bench", "--controllers", "sb3()"],
])
def test_bad_arguments_are_usage_errors(argv, tmp_path, capsys):
    argv = argv + ["--out", str(tmp_path / "x")]
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    assert "error" in capsys.readouterr().err


def test_an_episode_that_raises_is_reported_and_fails_the_command(tmp_path, capsys):
    out = tmp_path / "b"
    rc = quick_smoke_bench(main, out, "driver,plugins_for_bench:Exploding")
    assert rc == 1
    rows = _rows(out / "episodes.csv")
    bad = [r for r in rows if r["controller"].endswith("Exploding")]
    assert bad and all("boom: this controller always fails" in r["error"] for r in bad)
    assert all(r["error"] == "" for r in rows if r["controller"] == "driver")
    assert "raised" in capsys.readouterr().err


def test_user_controller_and_estimator_plug_in(tmp_path):
    out = tmp_path / "b"
    rc = quick_smoke_bench(main, out, "driver,plugins_for_bench:HalfSpeed",
                           "--estimator", "plugins_for_bench:ZeroEstimator")
    assert rc == 0
    rows = _rows(out / "episodes.csv")
    for r in rows:
        # scored against the truth: the zero estimator's RMSE is the RMS of the true LTR
        assert float(r["user_est_rmse_la"]) > float(r["est_rmse_la"]) > 0
    half = {r["scenario"]: float(r["mean_speed_mps"]) for r in rows
            if r["controller"].endswith("HalfSpeed")}
    drv = {r["scenario"]: float(r["mean_speed_mps"]) for r in rows if r["controller"] == "driver"}
    moving = [k for k in half if drv[k] > 0.5]          # smoke_static stands still
    assert moving and all(half[k] < 0.75 * drv[k] for k in moving)


def _comparable(rows):
    timing = {"step_ms_p50", "step_ms_p95", "step_ms_max"}
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v)
             for k, v in r.items() if k not in timing and k != "traceback"} for r in rows]


def test_process_and_ray_backends_agree_exactly(tmp_path):
    pytest.importorskip("ray")
    jobs = make_jobs(["smoke"], ["driver", "mpc"], [0])
    proc = run_jobs(jobs, workers=2, backend="process", progress=False)
    ray_rows = run_jobs(jobs, workers=2, backend="ray", progress=False)
    assert all(not r["error"] for r in proc)
    assert _comparable(proc) == _comparable(ray_rows)


def test_the_readme_worked_example_runs(tmp_path):
    """examples/my_preventer.py, as the README shows it (in-process here)."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "examples"))
    out = tmp_path / "ex"
    rc = quick_smoke_bench(main, out, "driver,my_preventer:CautiousDriver",
                           "--estimator", "my_preventer:RigidLTREstimator")
    assert rc == 0
    rows = _rows(out / "episodes.csv")
    assert all(r["error"] == "" and 0 <= float(r["user_est_rmse_la"]) < 0.3 for r in rows)
    assert "your estimator RMSE La" in (out / "summary.md").read_text()


def test_sb3_run_directory_as_controller(tmp_path):
    """``sb3(RUN_DIR)``: a trained policy's run directory (here: the shipped policy's files
    copied into one) is benchmarked like a built-in controller, same rows as ``ppo``."""
    import shutil

    from train.sb3_controller import shipped_policy_path
    run = tmp_path / "run"
    run.mkdir()
    zip_path = shipped_policy_path("ppo")
    shutil.copy(zip_path, run / "final_model.zip")
    shutil.copy(zip_path.with_name("ppo_obs_norm.npz"), run / "obs_norm.npz")
    out = tmp_path / "b"
    rc = quick_smoke_bench(main, out, f"ppo,sb3({run})")
    assert rc == 0
    rows = _rows(out / "episodes.csv")
    ppo = [r for r in rows if r["controller"] == "ppo"]
    mine = [r for r in rows if r["controller"].startswith("sb3(")]
    assert ppo and len(ppo) == len(mine)
    for a, b in zip(ppo, mine):
        assert a["max_abs_ltr_la_true"] == b["max_abs_ltr_la_true"]
        assert a["episode_time_s"] == b["episode_time_s"]
