"""The benchmark command (issue 7): outputs, errors, plug-ins, backends."""

import csv
import json
import math
import os
import sys
import time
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
               "driver,speed_limiter", "--out", str(out), "--no-progress", "--video"])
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
    assert man["git"]["commit"] is None or len(man["git"]["commit"]) == 40
    assert man["dependencies"]["pybullet"] and man["arguments"]["video"] is True
    _check_videos_and_report(out, rows, summary)


def _check_videos_and_report(out, rows, summary):
    """--video (issue 18): one decodable MP4 per accident scenario x controller, linked from
    summary.md; report.html self-contained (every image and video a data URI that decodes),
    every other link resolving inside out/."""
    import base64
    from html.parser import HTMLParser

    from rollover_gym.bench.video import read_first_frame
    acc = {(r["scenario"], r["controller"]) for r in rows if r["suite"] == "accident"}
    videos = sorted((out / "videos").glob("*.mp4"))
    assert len(videos) == len(acc) == 4                  # smoke episodes are not filmed
    for v in videos:
        frame = read_first_frame(v)
        assert frame.shape == (320, 480, 3) and frame.std() > 10   # a picture, not a blank
        assert f"(videos/{v.name})" in summary

    class Collect(HTMLParser):
        def __init__(self):
            super().__init__()
            self.refs, self.stack, self.tables = [], [], 0

        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            self.refs += [(tag, a[k]) for k in ("src", "href") if k in a]
            self.tables += tag == "table"
            if tag not in ("meta", "img", "br"):
                self.stack.append(tag)

        def handle_endtag(self, tag):
            assert self.stack and self.stack.pop() == tag, f"unbalanced </{tag}>"
    page = (out / "report.html").read_text(encoding="utf-8")
    parser = Collect()
    parser.feed(page)
    assert page.startswith("<!DOCTYPE html>") and parser.stack == []
    assert parser.tables >= 3                           # two suites + the accident table
    kinds = {"img": 0, "video": 0}
    for tag, ref in parser.refs:
        if ref.startswith("data:"):
            head, data = ref.split(",", 1)
            blob = base64.b64decode(data, validate=True)
            if tag == "img":
                assert head == "data:image/png;base64" and blob[:8] == b"\x89PNG\r\n\x1a\n"
            else:
                assert head == "data:video/mp4;base64" and blob[4:8] == b"ftyp"
            kinds[tag] += 1
        else:
            assert (out / ref).is_file(), ref
    assert kinds["img"] == len(list((out / "plots").glob("*.png"))) and kinds["video"] == 4


def test_filming_does_not_change_the_episode():
    """The frames come from a second PyBullet client: same row with and without video."""
    from rollover_gym.bench import Job, run_job
    job = Job("driver", "accident", "acc_road_90deg_25kmh_full", 0)
    plain = run_job(job)
    filmed = run_job(Job(**{**job.__dict__, "video": True}), trace_dir=None)
    assert not plain["error"] and plain["tip_up"]
    assert _comparable([plain]) == _comparable([filmed])


@pytest.mark.parametrize("argv", [
    ["bench", "--controllers", "nosuch"],
    ["bench", "--suite", "nosuch"],
    ["bench", "--seeds", "3-1"],
    ["bench", "--seeds", "a"],
    ["bench", "--workers", "0"],
    ["bench", "--backend", "spark"],
    ["bench", "--controllers", "nosuchpkg.mod:Cls"],
    # issue 17 small ones: no suite, an out-of-range MPC option, a huge seed range
    ["bench", "--suite", ""],
    ["bench", "--controllers", "mpc(horizon_s=100)"],
    ["bench", "--seeds", "0-100000000"],
    ["bench", "--controllers", "sb3(no/such/run)"],
    ["bench", "--controllers", "sb3()"],
    ["bench", "--controllers", "driver,mpc(horizon_s=2"],
    ["bench", "--tramline-m", "0"],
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

    from controllers.sb3 import shipped_policy_path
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


def test_a_controller_without_stats_keys_gets_blank_columns(tmp_path):
    """issue 17.3: stats() returning {} used to fail every episode (KeyError)."""
    out = tmp_path / "b"
    rc = quick_smoke_bench(main, out, "driver,plugins_for_bench:NoStats")
    assert rc == 0
    rows = [r for r in _rows(out / "episodes.csv") if r["controller"].endswith("NoStats")]
    assert rows and all(r["error"] == "" and r["step_ms_p95"] in ("", "nan") and
                        r["fallbacks"] in ("", "nan") for r in rows)
    assert "NoStats" in (out / "summary.md").read_text()


def test_an_unwritable_out_fails_before_any_episode(tmp_path, capsys):
    """issue 17.6: checked up front (exit 2 naming the folder), not after every episode:
    a read-only folder (not for root, who writes anyway), /proc, a file."""
    unwritable = [Path("/proc/rollover_gym_out")] if Path("/proc").is_dir() else []
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o500)
        unwritable.append(ro / "b")
    try:
        for out in unwritable:
            t0 = time.perf_counter()
            rc = quick_smoke_bench(main, out, "driver")
            assert rc == 2 and time.perf_counter() - t0 < 5.0
            err = capsys.readouterr().err
            assert "not writable" in err and str(out) in err
    finally:
        ro.chmod(0o700)
    f = tmp_path / "afile"
    f.write_text("x")
    assert quick_smoke_bench(main, f, "driver") == 2
    assert "not a folder" in capsys.readouterr().err


def test_links_inside_out_are_replaced_not_followed(tmp_path):
    """issue 17.8: pre-existing links at the output names (summary.md, manifest.json,
    episodes.csv, a trace, a plot) and a linked traces/ folder must not have their
    targets overwritten."""
    out, victim = tmp_path / "b", tmp_path / "victim"
    victim.mkdir()
    (out / "plots").mkdir(parents=True)
    targets = {}
    for rel in ("summary.md", "manifest.json", "episodes.csv",
                "plots/ltr_smoke_field.png"):
        t = victim / rel.replace("/", "_")
        t.write_text("keep")
        (out / rel).symlink_to(t)
        targets[rel] = t
    (victim / "traces").mkdir()
    (out / "traces").symlink_to(victim / "traces")
    assert quick_smoke_bench(main, out, "driver") == 0
    assert all(t.read_text() == "keep" for t in targets.values())
    assert not any((victim / "traces").iterdir())
    for rel in targets:
        assert (out / rel).is_file() and not (out / rel).is_symlink()
    assert not (out / "traces").is_symlink() and any((out / "traces").iterdir())


# ---- interrupts, kills and resume (issue 17.4-5) -----------------------------------------
BENCH_CMD = [sys.executable, "-c", "import sys; from rollover_gym.cli import main; "
             "sys.exit(main(sys.argv[1:]))", "bench", "--suite", "smoke", "--controllers",
             "driver,speed_limiter", "--seeds", "0-3", "--workers", "2", "--no-progress"]
# smoke scenarios x controllers x seeds: 4 seeds, so that on a loaded machine the bench is
# still running when the first row shows (with 2 seeds, 12 short episodes, the bench's main
# process sometimes took every row in one burst and finished before the SIGINT: exit 0)
N_JOBS = 3 * 2 * 4


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = _children(todo.pop())
        out += kids
        todo += kids
    return out


def _default_sigint() -> None:
    """In the bench's process before exec: SIGINT handled and unblocked, as from a shell.
    A child inherits an ignored or blocked SIGINT from the pytest worker, and Python then
    never raises KeyboardInterrupt. Both Ctrl-C tests failed so in full runs (exit 0, the
    bench ran to its end) although they pass alone."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _signal_state(pid: int) -> str:
    """The process's ignored / blocked / caught signal masks (for a failure message)."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return "?"
    return " ".join(line.replace("\t", "") for line in lines
                    if line.startswith(("SigIgn", "SigBlk", "SigCgt")))


def _start_and_wait_for_a_row(out: Path, extra=()):
    import subprocess
    proc = subprocess.Popen(BENCH_CMD + ["--out", str(out), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=Path(__file__).parent,
                            preexec_fn=_default_sigint)
    partial = out / "episodes.partial.jsonl"
    t0 = time.monotonic()
    while time.monotonic() - t0 < 300:
        if partial.is_file() and partial.read_text().count("\n") >= 1:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    workers = _descendants(proc.pid)
    assert workers, "the bench runs its episodes in worker processes"
    return proc, workers


def _rows_by_key(path):
    return {(r["controller"], r["scenario"], r["seed"]): r for r in _rows(path)}


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_ctrl_c_stops_within_seconds_and_resume_completes(tmp_path):
    import signal
    out = tmp_path / "b"
    proc, workers = _start_and_wait_for_a_row(out)
    state = _signal_state(proc.pid)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.monotonic() - t0 < 20, (state, err)
    assert "--resume" in err and "Traceback" not in err
    time.sleep(1.0)
    assert not [w for w in workers if _alive(w)]              # no orphan keeps running
    man = json.loads((out / "manifest.json").read_text())
    done = _rows(out / "episodes.csv")
    assert man["status"] == "interrupted" and man["finished"] == len(done)
    assert 1 <= len(done) < N_JOBS
    assert main(["bench", "--resume", str(out), "--workers", "2", "--no-progress"]) == 0
    rows = _rows_by_key(out / "episodes.csv")
    assert len(rows) == N_JOBS and all(r["error"] == "" for r in rows.values())
    for r in done:                                           # finished episodes kept, not rerun
        assert rows[(r["controller"], r["scenario"], r["seed"])]["step_ms_p50"] == r["step_ms_p50"]
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert not (out / "episodes.partial.jsonl").exists()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_ctrl_c_on_the_ray_backend_stops_and_keeps_the_finished_episodes(tmp_path):
    """The same contract on ``--backend ray``: Ctrl-C cancels the remote episodes, shuts
    Ray down (its raylet, GCS and workers exit), writes the finished rows, exit 130."""
    pytest.importorskip("ray")
    import signal
    out = tmp_path / "b"
    proc, workers = _start_and_wait_for_a_row(out, ["--backend", "ray"])
    state = _signal_state(proc.pid)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 130 and time.monotonic() - t0 < 60, (state, err[-2000:])
    assert "--resume" in err and "Traceback" not in err
    deadline = time.monotonic() + 20
    while [w for w in workers if _alive(w)] and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not [w for w in workers if _alive(w)], "Ray processes outlived the bench"
    man = json.loads((out / "manifest.json").read_text())
    done = _rows(out / "episodes.csv")
    assert man["status"] == "interrupted" and man["finished"] == len(done) >= 1


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_sigkill_leaves_no_orphans_and_the_finished_episodes(tmp_path):
    out = tmp_path / "b"
    proc, workers = _start_and_wait_for_a_row(out)
    proc.kill()
    proc.communicate(timeout=30)
    t0 = time.monotonic()
    while [w for w in workers if _alive(w)] and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    assert not [w for w in workers if _alive(w)], "workers outlived a killed bench"
    n_done = (out / "episodes.partial.jsonl").read_text().count("\n")
    assert n_done >= 1
    assert main(["bench", "--resume", str(out), "--workers", "1", "--no-progress"]) == 0
    assert len(_rows_by_key(out / "episodes.csv")) == N_JOBS
    man = json.loads((out / "manifest.json").read_text())
    earlier = man["earlier_runs"]                # the killed run, and how many rows it gave
    assert len(earlier) == 1 and earlier[0]["episodes_kept"] == n_done
    assert earlier[0]["commit"] == man["git"]["commit"] and man["status"] == "complete"


def test_resume_refuses_other_options_and_a_fresh_run_clears_old_results(tmp_path, capsys):
    out = tmp_path / "b"
    assert quick_smoke_bench(main, out, "driver") == 0
    assert main(["bench", "--resume", str(tmp_path / "nothing"), "--no-progress"]) == 2
    assert "no readable manifest" in capsys.readouterr().err
    from rollover_gym.bench import BenchError, bench
    with pytest.raises(BenchError, match="other options"):
        bench(["smoke"], ["speed_limiter"], out_dir=str(out), quick=True, progress=False,
              plots=False, resume=True)
    stale = out / "traces" / "stale__driver__s9.npz"
    stale.write_bytes(b"old")
    (out / "mine.txt").write_text("not the bench's")
    assert quick_smoke_bench(main, out, "speed_limiter") == 0
    assert not stale.exists() and (out / "mine.txt").exists()    # only what it owns
    assert "earlier_runs" not in json.loads((out / "manifest.json").read_text())   # fresh
    assert {r["controller"] for r in _rows(out / "episodes.csv")} == {"speed_limiter"}


@pytest.mark.parametrize("flag,budget", [("--episode-timeout", "10"), ("--step-timeout", "1.5")])
def test_a_hanging_controller_gets_a_timeout_row(tmp_path, flag, budget):
    """issue 17.7: a plug-in that sleeps 5 s per step used to block the run; with a
    budget its episodes end with a 'timeout' error row and the others complete."""
    out = tmp_path / "b"
    t0 = time.perf_counter()
    rc = quick_smoke_bench(main, out, "driver,plugins_for_bench:Sleepy", flag, budget)
    assert rc == 1 and time.perf_counter() - t0 < 120      # two Sleepy episodes, cut
    rows = _rows(out / "episodes.csv")
    slow = [r for r in rows if r["controller"].endswith("Sleepy")]
    assert slow and all(r["error"].startswith("timeout:") for r in slow)
    assert all(r["error"] == "" for r in rows if r["controller"] == "driver")


def test_a_user_estimator_returning_nan_is_counted_and_fails_the_command(tmp_path, capsys):
    """issue 17.19: NaN outputs used to give exit 0, a blank RMSE and no column."""
    out = tmp_path / "b"
    rc = quick_smoke_bench(main, out, "driver", "--estimator",
                           "plugins_for_bench:SometimesNaNEstimator")
    assert rc == 1
    assert "non-finite LTR" in capsys.readouterr().err
    rows = _rows(out / "episodes.csv")
    for r in rows:
        assert int(float(r["user_est_invalid"])) > 0
        assert float(r["user_est_rmse_la"]) > 0                 # over the finite outputs
    assert "non-finite outputs" in (out / "summary.md").read_text()


def test_bench_quick_prints_only_the_progress_bar_and_the_summary(tmp_path):
    """Issue 18.1 done-when: a real `rollover-gym bench --quick` subprocess (PyBullet per
    episode, the MPC on its qpOASES variant: the one with a licence banner): stdout is the
    summary, stderr the progress bar; no argv[0]=, no banner, no per-step warning."""
    import subprocess
    cmd = [sys.executable, "-m", "rollover_gym.cli", "bench", "--quick", "--suite", "smoke",
           "--controllers", "driver,mpc(solver=sqp)", "--out", str(tmp_path / "q")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("### smoke") and "| mpc(solver=sqp) |" in r.stdout
    for noise in ("argv[0]", "pybullet build time", "qpOASES", "EXIT:", "Ipopt", "CasADi",
                  "WARNING", "Warning"):
        assert noise not in r.stdout + r.stderr, noise
    bar = [ln for ln in r.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    assert bar and all(ln.startswith("episodes:") for ln in bar), bar[:5]


def test_summary_ranks_by_safe_completions_and_compares_with_the_oracle():
    """Issue 16.2: preventers ranked by safe completions, then time vs the driver; the time
    vs the oracle over the episodes both completed; the oracle's cap per accident."""
    from rollover_gym.bench.summary import summarise

    def row(c, sc, t, safe, **kw):
        r = {"controller": c, "suite": "accident", "scenario": sc, "seed": 0, "error": "",
             "tip_up": not safe, "rollover": False, "boom_strike": False, "left_field": False,
             "max_abs_ltr_la_true": 0.7, "max_abs_ltr_lo_true": 0.2, "time_above_limit_s": 0.0,
             "reached_end": True, "truncated": False, "completion_time_s": t,
             "path_rms_m": 0.2, "max_path_error_m": 0.5, "on_path": True,
             "min_boom_clearance_m": 0.5,
             "mean_speed_mps": 5.0, "est_rmse_la": 0.03, "step_ms_p95": 1.0, "fallbacks": 0,
             "safe_completion": safe, "oracle_cap_mps": float("nan"), "oracle_feasible": ""}
        r.update(kw)
        return r
    rows = [row("driver", "a", 10.0, False), row("speed_limiter", "a", 11.0, False),
            row("mpc", "a", 12.0, True),
            row("oracle", "a", 13.0, True, oracle_cap_mps=5.0, oracle_feasible=True)]
    text = summarise(rows)
    order = [ln.split("|")[1].strip() for ln in text.splitlines()
             if ln.startswith("| ") and ln.split("|")[1].strip() in {"driver", "mpc", "oracle",
                                                                    "speed_limiter"}][:4]
    assert order == ["mpc", "oracle", "driver", "speed_limiter"]
    mpc = next(ln for ln in text.splitlines() if ln.startswith("| mpc |"))
    assert "| 1/1 |" in mpc and "0.923 (1)" in mpc                       # 12 s / 13 s
    assert "cap 18.0 km/h" in text


def test_the_tramline_decides_on_path_and_safe_completion():
    """Issue 16.2: "on the path" is configurable (--tramline-m); the driver's U-turn is on a
    20 m tramline and not on a 0.1 m one; safe completion follows."""
    from rollover_gym.bench import Job, run_job
    wide = run_job(Job("driver", "smoke", "smoke_uturn", 0, tramline_m=20.0))
    narrow = run_job(Job("driver", "smoke", "smoke_uturn", 0, tramline_m=0.1))
    assert wide["error"] == narrow["error"] == ""
    assert 0.1 < wide["max_path_error_m"] < 20.0 and wide["reached_end"]
    assert wide["on_path"] and wide["safe_completion"]
    assert not narrow["on_path"] and not narrow["safe_completion"]


def test_the_whole_boom_gap_column_agrees_with_the_strike():
    """``min_boom_gap_m``: the least distance of any boom link to the ground among PyBullet's
    contact points (the tips' ``min_boom_clearance_m`` is the nozzle line only). A strike is
    a gap <= 0; the U-turn on flat ground never brings the boom within the threshold
    (blank); the driver alone on the bumpy 20 % slope strikes, and its gap says so."""
    from rollover_gym.bench import Job, run_job
    clear = run_job(Job("driver", "smoke", "smoke_uturn", 0))
    struck = run_job(Job("driver", "accident", "acc_cross_slope_bumps_20pct", 0))
    assert clear["error"] == struck["error"] == ""
    assert not clear["boom_strike"] and math.isnan(clear["min_boom_gap_m"])
    assert clear["min_boom_clearance_m"] > 0.3
    assert struck["boom_strike"] and struck["min_boom_gap_m"] <= 0.0


def test_an_env_config_reaches_every_episode_and_is_checked_first(tmp_path, capsys):
    """`bench --env-config YAML`: a partial EnvConfig for every episode, recorded in the
    manifest and part of what --resume must match. A lower cost limit makes the same
    driver episodes spend more time above it; a wrong field or value is refused by name
    before any episode runs; faults given twice are refused."""
    base = ["bench", "--suite", "smoke", "--quick", "--controllers", "driver", "--workers",
            "1", "--no-progress"]
    cfg = tmp_path / "env.yaml"
    cfg.write_text("cost: {ltr_limit: 0.2}\nestimator: {offset_correction: suspension}\n")
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    assert main(base + ["--out", str(tmp_path / "b"), "--env-config", str(cfg)]) == 0
    a, b = _rows(tmp_path / "a" / "episodes.csv"), _rows(tmp_path / "b" / "episodes.csv")
    above = [sum(float(r["time_above_limit_s"]) for r in rows) for rows in (a, b)]
    assert above[1] > above[0], above
    man = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert man["arguments"]["env_config"] == {"cost": {"ltr_limit": 0.2},
                                              "estimator": {"offset_correction": "suspension"}}
    assert main(["bench", "--resume", str(tmp_path / "b"), "--no-progress"]) == 0
    capsys.readouterr()
    cfg.write_text("estimator: {offset_correction: bellows}\n")
    assert main(base + ["--out", str(tmp_path / "c"), "--env-config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "estimator.offset_correction = 'bellows'" in err
    assert not (tmp_path / "c" / "episodes.csv").exists()
    cfg.write_text("- just a list\n")
    assert main(base + ["--out", str(tmp_path / "c"), "--env-config", str(cfg)]) == 2
    assert "must hold a YAML mapping" in capsys.readouterr().err
    faults = tmp_path / "faults.yaml"
    faults.write_text("- {kind: nan, channels: [yaw_rate_radps], start_s: 1.0, duration_s: 0.5}\n")
    cfg.write_text("sensors: {faults: [{kind: nan, channels: [roll_rad], start_s: 1.0}]}\n")
    assert main(base + ["--out", str(tmp_path / "c"), "--env-config", str(cfg),
                        "--sensor-faults", str(faults)]) == 2
    assert "sensor faults given twice" in capsys.readouterr().err
