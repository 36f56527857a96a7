"""The ``rollover-gym`` command line.

``rollover-gym demo [--out PNG] [--log LOG.csv]``: a U-turn on a cross-slope with the boom
unfolded; writes a picture (trajectory, LTR_La and LTR_Lo against time) and prints a
one-line summary.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger("rollover_gym")



def cmd_demo(args: argparse.Namespace) -> int:
    from .lab.demo import plot_demo, run_demo, summary_line
    rec = run_demo(speed_kmh=args.speed_kmh)
    plot_demo(rec, Path(args.out))
    if args.log:
        from estimator.logformat import write_log
        write_log(args.log, {k: v for k, v in rec.items() if k not in ("path_xy", "tip_up", "rollover")})
    print(summary_line(rec))
    log.info(f"wrote {args.out}" + (f" and {args.log}" if args.log else ""))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .lab.calibrate import fit_maps, plot_figure10, run_campaign, write_maps
    points = run_campaign(workers=args.workers, progress=not args.no_progress)
    data, report = fit_maps(points)
    for line in report:
        print(line)
    path = write_maps(data, Path(args.out))
    log.info(f"wrote {path}")
    if args.plot:
        plot_figure10(data, Path(args.plot))
        log.info(f"wrote {args.plot}")
    return 0


def cmd_estimate(args: argparse.Namespace) -> int:
    from estimator.command import run_estimate
    return run_estimate(args.log, args.out, args.plot, args.params, args.boom_folded,
                        args.variant, not args.no_progress, args.offset_correction,
                        args.height_scale)


def _write_generated(args: argparse.Namespace) -> int:
    """``scenarios generate``: the names (and the YAML files with ``--out``)."""
    from .scenarios.generate import write_generated
    for name in write_generated(args.n, args.seed, Path(args.out) if args.out else None):
        print(name)
    if args.out:
        log.info(f"wrote {args.n} scenarios to {args.out}/ (bench --suite "
                 f"generated:accident:{args.n}:{args.seed} runs them without the files)")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenarios import ScenarioError, list_scenarios, load
    try:
        if args.action == "generate":
            if args.suite != "accident" or not 1 <= args.n <= 10_000 or args.seed < 0:
                raise ScenarioError(f"scenarios generate: --suite accident (got {args.suite!r}), "
                                    f"--n in [1, 10000] (got {args.n}), --seed >= 0 "
                                    f"(got {args.seed})")
            sc = None
        elif args.action == "list":
            for name in list_scenarios(args.suite):
                print(name)
            return 0
        if args.action == "show":
            sc = load(args.name)
    except ScenarioError as e:
        print(f"rollover-gym scenarios: error: {e}", file=sys.stderr)
        return 2
    import yaml
    if args.action == "generate":
        return _write_generated(args)
    print(yaml.safe_dump(sc.raw, sort_keys=False, allow_unicode=True), end="")
    if args.png:
        from .scenarios.plot import plot_scenario
        plot_scenario(sc, Path(args.png))
        log.info(f"wrote {args.png}")
    return 0


MAX_SEEDS = 10_000      # a sweep larger than this is a mistake (a 1e8 range took 2.2 GB)


def _seeds(text: str) -> list[int]:
    """'0-2' -> [0, 1, 2]; '0,3,5' -> [0, 3, 5]; at most MAX_SEEDS seeds."""
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = part.split("-")
                if int(b) < int(a):
                    raise ValueError
                if int(b) - int(a) + 1 + len(out) > MAX_SEEDS:
                    raise argparse.ArgumentTypeError(
                        f"--seeds {text!r}: at most {MAX_SEEDS} seeds per run")
                out += list(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: expected e.g. 0-2 or 0,3,5 "
                                         "(non-negative integers)") from None
    if any(s < 0 for s in out):
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: seeds must be >= 0")
    if len(out) > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: at most {MAX_SEEDS} seeds per run")
    return out


def cmd_bench(args: argparse.Namespace) -> int:
    from controllers.registry import ControllerSpecError, split_specs

    from .bench import BenchError, BenchInterrupted, bench, invalid_user_outputs, summarise
    from .bench.cli_args import read_env_config, read_faults, resume_arguments
    from .bench.video import list_videos
    try:
        if args.resume:        # the recorded run's options; --workers/--backend may change
            old = resume_arguments(args.resume)
            suites, controllers, seeds = old["suites"], old["controllers"], old["seeds"]
            quick, estimator, out_dir = old["quick"], old["estimator"], args.resume
            ep_to, step_to = old.get("episode_timeout_s"), old.get("step_timeout_s")
            video = bool(old.get("video", False))
            tramline = float(old.get("tramline_m", 1.0))
            faults, env_config = old.get("sensor_faults", []), old.get("env_config", {})
        else:
            suites = [s for s in args.suite.split(",") if s]
            if not suites:
                raise BenchError(f"--suite {args.suite!r} names no suite")
            controllers = split_specs(args.controllers) if args.controllers else None
            seeds, quick, estimator, out_dir = args.seeds, args.quick, args.estimator, args.out
            ep_to, step_to, video = args.episode_timeout, args.step_timeout, args.video
            tramline = args.tramline_m
            faults = read_faults(args.sensor_faults) if args.sensor_faults else []
            env_config = read_env_config(args.env_config) if args.env_config else {}
        rows, out = bench(suites, controllers, seeds, args.workers, args.backend, out_dir,
                          quick, estimator, progress=not args.no_progress,
                          resume=bool(args.resume), episode_timeout_s=ep_to,
                          step_timeout_s=step_to, video=video, tramline_m=tramline,
                          sensor_faults=faults, env_config=env_config)
    except (BenchError, ControllerSpecError) as e:
        print(f"rollover-gym bench: error: {e}", file=sys.stderr)
        return 2
    except BenchInterrupted as e:
        print(f"rollover-gym bench: {e}", file=sys.stderr)
        return 130
    print(summarise(rows, list_videos(out)))
    log.info(f"wrote {out}/episodes.csv, summary.md, report.html, plots/, manifest.json"
             + (", videos/" if list_videos(out) else ""))
    errors = [r for r in rows if r["error"]]
    bad_est = invalid_user_outputs(rows)
    if bad_est:
        print(f"rollover-gym bench: your estimator returned a non-finite LTR at {bad_est} "
              "step(s); see the user_est_invalid column", file=sys.stderr)
    if errors:
        print(f"rollover-gym bench: {len(errors)} episode(s) raised; see the error column",
              file=sys.stderr)
        for r in errors[:3]:
            print(r.get("traceback", r["error"]), file=sys.stderr)
    return 1 if errors or bad_est else 0


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None


def cmd_tune_mpc(args: argparse.Namespace) -> int:
    from .bench.tune import tune_command
    return tune_command(args)


def cmd_replay(args: argparse.Namespace) -> int:
    from estimator.logformat import LogFormatError
    from .lab.replay import replay_log, write_replay
    from .scenarios import ScenarioError
    try:
        res = replay_log(args.log, args.scenario)
    except (LogFormatError, ScenarioError) as e:
        print(f"rollover-gym replay: error: {e}", file=sys.stderr)
        return 2
    paths = write_replay(res, Path(args.out))
    rmse = float(np.sqrt(np.mean((res["ltr_la"] - res["ltr_la_true"]) ** 2)))
    line = (f"replay: {res['t_s'][-1]:.1f} s, max |LTR_La| true {np.abs(res['ltr_la_true']).max():.3f}, "
            f"estimator RMSE {rmse:.3f}")
    if "log_ltr_la_true" in res:
        d = float(np.sqrt(np.mean((res["log_ltr_la_true"] - res["ltr_la_true"]) ** 2)))
        line += f", replay vs log reference RMS {d:.3f}"
    print(line)
    log.info("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _add_demo(sub) -> None:
    d = sub.add_parser("demo", help="U-turn on a cross-slope, boom unfolded: plot and summary")
    d.add_argument("--out", default="out/demo.png", help="picture to write (PNG)")
    d.add_argument("--log", default=None, help="also write the sensor log (CSV, estimator format)")
    d.add_argument("--speed-kmh", type=float, default=12.0, help="driving speed [km/h]")
    d.set_defaults(func=cmd_demo)


def _add_calibrate(sub) -> None:
    c = sub.add_parser("calibrate", help="virtual static tests -> the estimator's parameter maps")
    c.add_argument("--out", default="out/calibration.json",
                   help="parameter file to write (JSON; default out/calibration.json — the "
                        "shipped maps, estimator/data/calibration.json, change only when "
                        "named here); use it with `rollover-gym estimate --params FILE`")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--plot", default=None, help="also draw the Figure-10 plot (PNG)")
    c.add_argument("--workers", type=int, default=2, help="processes")
    c.set_defaults(func=cmd_calibrate)


def _add_estimate(sub) -> None:
    e = sub.add_parser("estimate", help="run the LTR estimator on a log (CSV)")
    e.add_argument("log", help="input log (the estimator's CSV format)")
    e.add_argument("--out", required=True, help="output CSV with the LTR series")
    e.add_argument("--plot", default=None, help="also plot the estimate (PNG)")
    e.add_argument("--params", default=None, help="parameter file (default: the shipped one)")
    e.add_argument("--boom-folded", action="store_true", help="use the folded-boom maps")
    e.add_argument("--variant", default="corrected", choices=["corrected", "seed"])
    e.add_argument("--offset-correction", default="off", choices=["off", "suspension"],
                   help="correct the CoG height online from the bellows columns")
    e.add_argument("--height-scale", type=float, default=1.0, help="its start value")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_estimate)


def _add_scenarios(sub) -> None:
    from .scenarios import SUITES
    s = sub.add_parser("scenarios", help="list, show or generate scenarios")
    ssub = s.add_subparsers(dest="action", required=True)
    sl = ssub.add_parser("list", help="scenario names")
    sl.add_argument("--suite", default=None, choices=list(SUITES))
    ss = ssub.add_parser("show", help="print a scenario (and draw it)")
    ss.add_argument("name", help="scenario name or YAML path")
    ss.add_argument("--png", default=None, help="draw the path on the terrain (PNG)")
    sg = ssub.add_parser("generate", help="held-out generated accidents (names; YAML with --out)")
    sg.add_argument("--suite", default="accident", help="accident (the only generated suite)")
    sg.add_argument("--n", type=int, default=50, help="how many (default 50)")
    sg.add_argument("--seed", type=int, default=1000,
                    help="generator seed (evaluation: >= 1000; tuning: below)")
    sg.add_argument("--out", default=None, help="folder for the YAML files")
    s.set_defaults(func=cmd_scenarios)


def _add_bench(sub) -> None:
    from .scenarios import SUITES
    b = sub.add_parser("bench", help="compare preventers on the calibrated suites (the main job)")
    b.add_argument("--suite", default="campaign,accident",
                   help=f"comma-separated suites ({', '.join(SUITES)}; default "
                        "campaign,accident)")
    b.add_argument("--controllers", default=None,
                   help="comma-separated (commas inside parentheses belong to the spec): driver, speed_limiter, mpc, mpc_filter, ppo, "
                        "mpc(key=value,...), sb3(RUN_DIR) (a trained policy), or "
                        "package.module:Class (default: every built-in one available)")
    b.add_argument("--seeds", type=_seeds, default=[0], help="e.g. 0-2 or 0,3 (default 0)")
    b.add_argument("--workers", type=int, default=2, help="parallel episodes (default 2)")
    b.add_argument("--backend", default="process", choices=["process", "ray"])
    b.add_argument("--out", default="out/bench", help="output folder")
    b.add_argument("--quick", action="store_true", help="two scenarios per suite (< 2 min)")
    b.add_argument("--estimator", default=None,
                   help="package.module:Class, your LTR estimator scored against the truth")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.add_argument("--episode-timeout", type=float, default=None, metavar="S",
                   help="wall-clock seconds per episode; past it the episode's row says "
                        "'timeout' (default: none)")
    b.add_argument("--step-timeout", type=float, default=None, metavar="S",
                   help="wall-clock seconds per controller step (default: none)")
    b.add_argument("--tramline-m", type=float, default=1.0, metavar="M",
                   help="on the path = within M metres of it all the way (safe completion; "
                        "default 1.0, a tramline)")
    b.add_argument("--sensor-faults", default=None, metavar="YAML",
                   help="a fault schedule fed to every episode's estimator: a YAML list of "
                        "{kind: nan|dropout|stuck|bias|outage, channels, start_s, "
                        "duration_s, value}")
    b.add_argument("--env-config", default=None, metavar="YAML",
                   help="a partial environment config merged onto the defaults for every "
                        "episode, e.g. 'estimator: {offset_correction: suspension}'")
    b.add_argument("--video", action="store_true",
                   help="film each accident scenario x controller (first seed) into "
                        "OUT/videos/*.mp4, linked from summary.md and report.html")
    b.add_argument("--resume", default=None, metavar="DIR",
                   help="complete an interrupted or killed run in DIR (its recorded options; "
                        "only the missing episodes run)")
    b.set_defaults(func=cmd_bench)


def _add_tune_mpc(sub) -> None:
    t = sub.add_parser("tune-mpc", help="sweep MPC horizon, weights, LTR limit, solver")
    t.add_argument("--suite", default="accident")
    t.add_argument("--horizons", type=_floats, default=[2.0, 3.0], help="s, e.g. 2,3")
    t.add_argument("--margins", type=_floats, default=[0.1, 0.15],
                   help="LTR limit = cost limit - margin, e.g. 0.1,0.15")
    t.add_argument("--steer-weights", type=_floats, default=[20.0, 500.0],
                   help="weight on the steering change, e.g. 20,500")
    t.add_argument("--solvers", default="ipopt", help="ipopt,fatrop,sqp")
    t.add_argument("--seeds", type=_seeds, default=[0])
    t.add_argument("--workers", type=int, default=2)
    t.add_argument("--quick", action="store_true", help="two scenarios of the suite")
    t.add_argument("--out", default=None, help="also write the table (Markdown)")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument("--trials", type=int, default=0, metavar="N",
                   help="an Optuna (TPE) search of N trials over horizon, margin and the "
                        "steering weight, pruned at the first tip-up (default: the grid)")
    t.add_argument("--storage", default=None, metavar="URL",
                   help="Optuna storage, e.g. sqlite:///out/tune.db: the study is kept there "
                        "and resumed by the same command (optuna-dashboard reads it)")
    t.add_argument("--study", default="tune-mpc", help="the study's name in the storage")
    t.add_argument("--grid", action="store_true",
                   help="the exhaustive grid of --horizons x --margins x --steer-weights x "
                        "--solvers (the default without --trials)")
    t.add_argument("--sampler", default=None, choices=["grid", "optuna", "tpe", "random"],
                   help="grid (default without --trials), optuna = tpe (default with "
                        "--trials), random; a sampler without --trials runs "
                        "rollover_gym.bench.tune.DEFAULT_TRIALS (20)")
    t.add_argument("--backend", default="process", choices=["process", "ray"],
                   help="ray: the grid's episodes on the bench's Ray backend, a search as Ray "
                        "Tune trials (--storage is then the experiment folder, default "
                        "out/ray_tune; the same command restores it)")
    t.set_defaults(func=cmd_tune_mpc)


def _add_replay(sub) -> None:
    r = sub.add_parser("replay", help="replay a log's commands in the simulator + estimator")
    r.add_argument("log", help="input log (the estimator's CSV format)")
    r.add_argument("--scenario", default=None,
                   help="terrain and boom state from this scenario (default: the demo field)")
    r.add_argument("--out", default="out/replay", help="output folder")
    r.set_defaults(func=cmd_replay)


def cmd_urdf(args: argparse.Namespace) -> int:
    from .params import MachineParams
    from .sim.urdf import build_urdf, default_urdf_path
    out = Path(args.out) if args.out else default_urdf_path()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(build_urdf(MachineParams()))
    log.info(f"wrote {out}")
    return 0


def _add_urdf(sub) -> None:
    u = sub.add_parser("urdf", help="regenerate assets/sprayer.urdf from the parameter table")
    u.add_argument("--out", default=None, help="file to write (default: the source tree's "
                   "assets/sprayer.urdf)")
    u.set_defaults(func=cmd_urdf)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rollover-gym", description="rollover_gym command line")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more messages")
    ap.add_argument("-q", "--quiet", action="count", default=0,
                    help="only results, warnings and errors")
    sub = ap.add_subparsers(dest="command", required=True)
    for add in (_add_demo, _add_calibrate, _add_estimate, _add_scenarios, _add_bench,
                _add_tune_mpc, _add_replay, _add_urdf):
        add(sub)
    return ap


class _StdoutHandler(logging.Handler):
    """Our messages to the current ``sys.stdout`` (looked up at each record, so a
    redirected or captured stdout gets them); warnings and errors to ``sys.stderr``."""

    def emit(self, record: logging.LogRecord) -> None:
        stream = sys.stderr if record.levelno >= logging.WARNING else sys.stdout
        stream.write(self.format(record) + "\n")


def configure_logging(verbosity: int) -> None:
    """-q: warnings and errors only; default: our progress messages; -v: debug."""
    logger = logging.getLogger("rollover_gym")
    if not any(isinstance(h, _StdoutHandler) for h in logger.handlers):
        handler = _StdoutHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.propagate = False
    logger.setLevel({-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose - args.quiet)
    if args.command == "demo" and not (0 < args.speed_kmh <= 25):
        build_parser().error("--speed-kmh must be in (0, 25]")
    if args.command in ("bench", "tune-mpc") and not (1 <= args.workers <= 64):
        build_parser().error("--workers must be in [1, 64]")
    if args.command == "tune-mpc" and not (0 <= args.trials <= 10_000):
        build_parser().error("--trials must be in [0, 10000]")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
