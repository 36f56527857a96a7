"""`rollover-gym demo` end to end and the sensor-log format (writer and validating reader)."""

import numpy as np
import pytest

from estimator.logformat import REQUIRED_COLUMNS, LogFormatError, read_log, write_log
from rollover_gym.cli import main


def test_demo_writes_png_log_and_summary(tmp_path, capsys):
    png, log = tmp_path / "demo.png", tmp_path / "demo.csv"
    assert main(["demo", "--out", str(png), "--log", str(log)]) == 0
    assert png.stat().st_size > 20_000                        # a real figure, not a stub
    line = capsys.readouterr().out.splitlines()[0]
    assert line.startswith("demo:") and "max |LTR_La|" in line and "tip-up:" in line
    cols = read_log(log)
    assert set(REQUIRED_COLUMNS) <= set(cols)
    assert len(cols["t_s"]) > 200 and np.all(np.diff(cols["t_s"]) > 0)
    # the U-turn turns the machine round: yaw sweeps ~180 deg, |LTR| is non-trivial
    assert np.ptp(np.unwrap(cols["yaw_rad"])) > np.radians(150)
    assert 0.2 < np.max(np.abs(cols["ltr_la_true"])) < 1.0


def test_demo_bad_argument_exits_2():
    with pytest.raises(SystemExit) as e:
        main(["demo", "--speed-kmh", "-3"])
    assert e.value.code == 2


def _cols(n=5):
    c = {k: np.linspace(0, 1, n) for k in REQUIRED_COLUMNS}
    c["t_s"] = np.arange(n) * 0.01
    return c


def test_log_round_trip(tmp_path):
    c = _cols()
    write_log(tmp_path / "a.csv", c)
    back = read_log(tmp_path / "a.csv")
    for k in REQUIRED_COLUMNS:
        assert np.array_equal(back[k], c[k])                 # repr() floats: exact


@pytest.mark.parametrize("mutate,needle", [
    (lambda t: t.replace("yaw_rate_radps", "yaw_rate"), r"missing column\(s\) \['yaw_rate_radps'\]"),
    (lambda t: t.replace("\n0.02,", "\nabc,", 1), r"column 't_s', row 4: 'abc' is not a number"),
    (lambda t: t.replace("\n0.02,", "\nnan,", 1), r"column 't_s', row 4: non-finite"),
    (lambda t: t.replace("\n0.02,", "\n0.0,", 1), r"column 't_s', row 4: time stamp"),
])
def test_bad_log_names_column_and_row(tmp_path, mutate, needle):
    p = tmp_path / "a.csv"
    write_log(p, _cols())
    p.write_text(mutate(p.read_text()))
    with pytest.raises(LogFormatError, match=needle):
        read_log(p)


def test_replay_reproduces_the_logged_drive(tmp_path, capsys):
    """A log recorded by the simulator, replayed from its measured speed / steering / boom:
    the replayed strain-gauge LTR follows the log's reference (RMS < 0.08, correlation
    > 0.9; the replay is open-loop on the commands, so the path drifts a little and the
    bumps are met slightly elsewhere), and the outputs are written."""
    log = tmp_path / "demo.csv"
    assert main(["demo", "--out", str(tmp_path / "d.png"), "--log", str(log)]) == 0
    out = tmp_path / "rep"
    assert main(["replay", str(log), "--out", str(out)]) == 0
    assert "replay vs log reference RMS" in capsys.readouterr().out
    res = read_log_columns(out / "replay.csv")
    d = res["log_ltr_la_true"] - res["ltr_la_true"]
    assert np.sqrt(np.mean(d ** 2)) < 0.08
    assert np.corrcoef(res["log_ltr_la_true"], res["ltr_la_true"])[0, 1] > 0.9
    assert (out / "ltr_replay.png").stat().st_size > 10_000
    assert (out / "trajectory_replay.png").is_file()
    # the logged path is carried along (drawn under the replay): within a few metres
    drift = np.hypot(res["log_x_m"] - res["x_m"], res["log_y_m"] - res["y_m"])
    assert drift[0] < 0.5 and drift.max() < 5.0


def test_replay_of_a_malformed_log_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,speed_mps\n0,1\n")
    assert main(["replay", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert "missing" in capsys.readouterr().err


def read_log_columns(path):
    import csv
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _demo_log(tmp_path):
    log = tmp_path / "demo.csv"
    assert main(["demo", "--out", str(tmp_path / "demo.png"), "--log", str(log)]) == 0
    return log


def test_estimate_refuses_bad_paths_before_any_work(tmp_path, capsys):
    """issue 17.15 and the small ones: --out = the input log (it used to be overwritten),
    --out a folder, --plot with a non-image suffix: exit 2, the log untouched."""
    log = _demo_log(tmp_path)
    before = log.read_bytes()
    capsys.readouterr()
    for argv, needle in (
            (["--out", str(log)], "is the input log"),
            (["--out", str(tmp_path / "." / log.name)], "is the input log"),
            (["--out", str(tmp_path)], "is a folder"),
            (["--out", str(tmp_path / "e.csv"), "--plot", str(tmp_path / "x.csv")],
             "unknown image type")):
        assert main(["estimate", str(log), *argv]) == 2
        assert needle in capsys.readouterr().err
    assert log.read_bytes() == before


def test_estimate_reports_bad_files_with_exit_2(tmp_path, capsys):
    """issue 17.16: binary input and out-of-range values name the file (and the row), no
    traceback; a duplicated header column is an error, not a silent winner."""
    binary = tmp_path / "bin.csv"
    binary.write_bytes(bytes(range(256)) * 4)
    assert main(["estimate", str(binary), "--out", str(tmp_path / "o.csv")]) == 2
    assert "not a UTF-8 CSV" in capsys.readouterr().err
    p = tmp_path / "a.csv"
    c = _cols(5)
    c["roll_rad"] = np.array([0.0, 0.0, 2.0, 0.0, 0.0])      # 2 rad: outside the range
    write_log(p, c)
    # issue 13: a faulty sensor row is reported by row and channel, held over (quality 0),
    # and the estimate still written (was exit 2, issue 17.16)
    assert main(["estimate", str(p), "--out", str(tmp_path / "o.csv")]) == 0
    err = capsys.readouterr().err
    assert "1 faulty row(s)" in err and "data row 3 (roll_rad)" in err
    assert "Traceback" not in err
    res = read_log_columns(tmp_path / "o.csv")
    assert list(res["quality"]) == [1.0, 1.0, 0.0, 1.0, 1.0]
    assert res["ltr_la"][2] == res["ltr_la"][1]                  # held
    text = p.read_text().splitlines()
    text[0] = text[0].replace("yaw_rad", "roll_rad")
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(LogFormatError, match=r"duplicated column\(s\) \['roll_rad'\]"):
        read_log(p)


def test_outputs_get_the_umask_mode_not_0600(tmp_path):
    """issue 17 small ones: mkstemp alone makes 0600 files; outputs follow the umask."""
    import os
    from estimator.logformat import write_csv_atomic
    old = os.umask(0o022)
    try:
        p = write_csv_atomic(tmp_path / "o.csv", ["a"], [np.arange(3.0)])
    finally:
        os.umask(old)
    assert (p.stat().st_mode & 0o777) == 0o644
    assert not [q for q in tmp_path.iterdir() if q.name.endswith(".tmp")]   # no temp left


def test_a_nan_burst_in_an_optional_channel_is_tolerated_and_reported(tmp_path, capsys):
    """issue 17.18: a dropout of vel_lat_mps and the bellows (empty cells, nan) used to
    reject the whole log; now those samples run without the channel, the output stays
    finite and close to the full log's, and the dropout is reported."""
    log = _demo_log(tmp_path)
    lines = log.read_text().splitlines()
    header = lines[0].split(",")
    drop = [header.index(c) for c in ("vel_lat_mps", "bellows_fl_m", "bellows_fr_m",
                                      "bellows_rl_m", "bellows_rr_m")]
    for i in range(100, 130):                                # a 0.3 s burst at 100 Hz
        cells = lines[i].split(",")
        for j in drop:
            cells[j] = "" if i % 2 else "nan"
        lines[i] = ",".join(cells)
    bad = tmp_path / "burst.csv"
    bad.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["estimate", str(log), "--out", str(tmp_path / "full.csv")]) == 0
    assert main(["estimate", str(bad), "--out", str(tmp_path / "burst_est.csv")]) == 0
    assert "vel_lat_mps 30" in capsys.readouterr().err
    import csv

    def col(p):
        with open(p) as f:
            return np.array([float(r["ltr_la"]) for r in csv.DictReader(f)])
    a, b = {"ltr_la": col(tmp_path / "full.csv")}, {"ltr_la": col(tmp_path / "burst_est.csv")}
    assert np.all(np.isfinite(b["ltr_la"]))
    assert np.max(np.abs(a["ltr_la"] - b["ltr_la"])) < 0.1
    # a burst in a required channel: the estimate command holds over it and says so
    cells_burst = [ln.split(",") for ln in lines]
    for i in range(200, 210):
        cells_burst[i][header.index("speed_mps")] = "nan" if i % 2 else ""
    req = tmp_path / "req_burst.csv"
    req.write_text("\n".join(",".join(c) for c in cells_burst) + "\n")
    assert main(["estimate", str(req), "--out", str(tmp_path / "req_est.csv")]) == 0
    err = capsys.readouterr().err
    assert "10 faulty row(s)" in err and "data row 200 (speed_mps)" in err
    assert np.all(np.isfinite(col(tmp_path / "req_est.csv")))
    with pytest.raises(LogFormatError, match="column 'speed_mps'"):   # read_log: strict
        cells = lines[1].split(",")
        cells[header.index("speed_mps")] = "nan"
        lines[1] = ",".join(cells)
        bad.write_text("\n".join(lines) + "\n")
        read_log(bad)


def test_the_streamed_estimate_equals_the_whole_file_one(tmp_path):
    """issue 17.17: the log is streamed in chunks (constant memory); any chunk size gives
    the same numbers as the whole-file estimate, and the checks span chunk boundaries."""
    import csv
    from estimator.logformat import iter_log
    from estimator.offline import estimate_columns, estimate_to_csv
    log = _demo_log(tmp_path)
    whole = estimate_columns(read_log(log))
    n, dropped, kept = estimate_to_csv(log, tmp_path / "s.csv", chunk_rows=37, keep=True)
    assert n == len(whole["t_s"]) and dropped == {}
    for k in whole:
        np.testing.assert_array_equal(kept[k], whole[k])
    with open(tmp_path / "s.csv") as f:
        back = np.array([float(r["ltr_la"]) for r in csv.DictReader(f)])
    np.testing.assert_array_equal(back, whole["ltr_la"])      # repr floats: exact
    assert [len(c["t_s"]) for c in iter_log(log, 100)][0] == 100
    lines = log.read_text().splitlines()
    lines[101] = lines[100]                                    # a repeated time stamp at
    log.write_text("\n".join(lines) + "\n")                    # the 100-row boundary
    with pytest.raises(LogFormatError, match=r"column 't_s', row 102: time stamp"):
        list(iter_log(log, 100))


def test_quiet_and_verbose_flags(tmp_path, capsys):
    """Our progress messages go through logging: shown by default, hidden by -q (issue
    18.1); the command's result (the scenario's YAML) is printed either way."""
    png = tmp_path / "s.png"
    assert main(["scenarios", "show", "smoke_uturn", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "name: smoke_uturn" in out and f"wrote {png}" in out
    assert main(["-q", "scenarios", "show", "smoke_uturn", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "name: smoke_uturn" in out and "wrote" not in out
    assert main(["-v", "scenarios", "list", "--suite", "smoke"]) == 0
    assert "smoke_uturn" in capsys.readouterr().out


def test_small_cli_fixes_of_issue_18(capsys):
    """calibrate writes to a user path by default (the shipped maps only when named);
    `scenarios show` prints the section sign, not a YAML escape; --suite help lists every
    suite the command accepts."""
    from rollover_gym.cli import build_parser, main
    from rollover_gym.scenarios import SUITES
    args = build_parser().parse_args(["calibrate"])
    assert args.out == "out/calibration.json"
    import json

    from rollover_gym.scenarios import list_scenarios, load
    name = next(n for n in list_scenarios("campaign")
                if "§" in json.dumps(load(n).raw, ensure_ascii=False))
    assert main(["scenarios", "show", name]) == 0
    out = capsys.readouterr().out
    assert "§" in out and "\\xA7" not in out
    helps = {a.dest: a.help for a in build_parser()._subparsers._group_actions[0].choices["bench"]._actions}
    assert all(s in helps["suite"] for s in SUITES)


def test_bench_plots_tell_identical_runs_apart():
    """Issue 18: overlapping runs get different line styles, and an identical one says so."""
    from rollover_gym.bench.report import _styles
    a = {"x_m": np.arange(5.0), "y_m": np.zeros(5)}
    b = {"x_m": np.arange(5.0) + 1, "y_m": np.zeros(5)}
    st = _styles({"driver": a, "speed_limiter": dict(a), "mpc": b})
    assert st["speed_limiter"]["label"] == "speed_limiter (= driver)"
    assert st["mpc"]["label"] == "mpc"
    assert len({s["ls"] for s in st.values()}) == 3
