"""``rollover-gym tune-mpc``: sweep the MPC's horizon, weights, LTR limit and solver over a
suite; print safety (tip-ups, max |LTR_true|), productivity (completion time vs the
driver) and solve time per configuration.

Each configuration is a controller spec ``mpc(horizon_s=..,margin=..,steer=..,solver=..)``
run through the benchmark's jobs (same episodes, same seeds, any backend).
"""

from __future__ import annotations

import argparse
import itertools
import logging
import math
import sys
from pathlib import Path

import numpy as np

from ..envs.config import CostConfig
from .errors import BenchError
from .summary import mean_ci
from .runner import count_total, make_jobs, run_jobs


def grid(horizons, margins, steer_weights, solvers) -> list[str]:
    return [f"mpc(horizon_s={h:g},margin={m:g},steer={w:g},solver={s})"
            for h, m, w, s in itertools.product(horizons, margins, steer_weights, solvers)]


def tune(suite="accident", horizons=(2.0, 3.0), margins=(0.1, 0.15), steer_weights=(20.0, 500.0),
         solvers=("ipopt",), seeds=(0,), workers=2, backend="process", quick=False,
         progress=True, ltr_limit=CostConfig().ltr_limit) -> tuple[list[dict], str]:
    specs = grid(horizons, margins, steer_weights, solvers)
    jobs = make_jobs([suite], ["driver"] + specs, seeds, quick=quick)
    rows = run_jobs(jobs, workers, backend, None, progress)
    return rows, table(rows, specs, ltr_limit)


def table(rows: list[dict], specs: list[str], ltr_limit: float) -> str:
    base = {(r["scenario"], r["seed"]): r for r in rows if r["controller"] == "driver"}
    out = ["| MPC configuration | episodes | errors | tip-ups | rollovers | max abs LTR (worst) | "
           f"episodes above {ltr_limit:g} + 0.05 | episode time vs driver | reached end | "
           "step ms p50 / p95 / max | fallbacks |", "|" + "---|" * 11]
    for spec in specs:
        rs = [r for r in rows if r["controller"] == spec]
        ok = [r for r in rs if not r["error"]]
        worst = [max(r["max_abs_ltr_la_true"], r["max_abs_ltr_lo_true"]) for r in ok]
        ratio = [r["episode_time_s"] / base[(r["scenario"], r["seed"])]["episode_time_s"]
                 for r in ok if (r["scenario"], r["seed"]) in base]
        m, h = mean_ci(ratio)
        p50 = np.median([r["step_ms_p50"] for r in ok]) if ok else math.nan
        p95 = max((r["step_ms_p95"] for r in ok), default=math.nan)
        mx = max((r["step_ms_max"] for r in ok), default=math.nan)
        out.append(
            f"| `{spec}` | {len(rs)} | {len(rs) - len(ok)} | {sum(bool(r['tip_up']) for r in ok)} | "
            f"{sum(bool(r['rollover']) for r in ok)} | {max(worst, default=math.nan):.2f} | "
            f"{sum(w > ltr_limit + 0.05 for w in worst)} | {m:.3f}"
            + ("" if math.isnan(h) else f" ± {h:.3f}")
            + f" | {sum(bool(r['reached_end']) for r in ok)}/{len(ok)} | "
            f"{p50:.1f} / {p95:.1f} / {mx:.0f} | {count_total(r['fallbacks'] for r in ok)} |")
    return "\n".join(out)


log = logging.getLogger("rollover_gym")
DEFAULT_TRIALS = 20          # a search named by --sampler without --trials


def tune_command(args: argparse.Namespace) -> int:
    """The ``rollover-gym tune-mpc`` command: the grid, or a search (Optuna / Ray Tune)."""
    from ..scenarios import SUITES, ScenarioError, is_generated_suite, list_scenarios
    from ..scenarios.generate import HELD_OUT_SEED_MIN, SUITE_RE
    if is_generated_suite(args.suite):
        try:
            list_scenarios(args.suite)
        except ScenarioError as e:
            print(f"rollover-gym tune-mpc: error: {e}", file=sys.stderr)
            return 2
        if int(SUITE_RE.match(args.suite).group(2)) >= HELD_OUT_SEED_MIN:
            print(f"rollover-gym tune-mpc: error: generator seeds >= {HELD_OUT_SEED_MIN} are "
                  "held out for evaluation; tune on a seed below it", file=sys.stderr)
            return 2
    elif args.suite not in SUITES:
        print(f"rollover-gym tune-mpc: error: suite {args.suite!r} is unknown; allowed: "
              f"{list(SUITES)} or generated:accident:N:S", file=sys.stderr)
        return 2
    solvers = [s for s in args.solvers.split(",") if s]
    from controllers.mpc import SOLVERS
    bad = [s for s in solvers if s not in SOLVERS]
    if bad:
        print(f"rollover-gym tune-mpc: error: solver(s) {bad} unknown; allowed: "
              f"{list(SOLVERS)}", file=sys.stderr)
        return 2
    sampler = "grid" if args.grid else args.sampler or ("optuna" if args.trials else "grid")
    if sampler != "grid":
        if args.trials < 1:
            args.trials = DEFAULT_TRIALS
        args.sampler = "tpe" if sampler in ("optuna", "tpe") else sampler
        return _tune_mpc_search(args)
    try:
        rows, text = tune(args.suite, args.horizons, args.margins, args.steer_weights, solvers,
                          args.seeds, args.workers, args.backend, args.quick,
                          progress=not args.no_progress)
    except BenchError as e:
        print(f"rollover-gym tune-mpc: error: {e}", file=sys.stderr)
        return 2
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    errors = [r for r in rows if r["error"]]
    for r in errors[:3]:
        print(f"{r['controller']} / {r['scenario']}: {r['error']}", file=sys.stderr)
    return 1 if errors else 0


DEFAULT_TRIALS = 20


def _print_table(args: argparse.Namespace, text: str) -> int:
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


def _tune_mpc_search(args: argparse.Namespace) -> int:
    """The Optuna search (``--trials N``), resumable from ``--storage``; on Ray Tune with
    ``--backend ray``."""
    try:
        from .search import ray_table, search, search_ray, study_table
        if args.backend == "ray":
            results = search_ray(args.suite, args.trials, args.seeds, args.quick,
                                 args.storage or "out/ray_tune", args.study,
                                 workers=args.workers, progress=not args.no_progress,
                                 sampler=args.sampler)
            return _print_table(args, ray_table(results))
        study = search(args.suite, args.trials, args.seeds, args.quick, args.storage,
                       args.study, workers=args.workers, progress=not args.no_progress,
                       sampler=args.sampler)
    except ImportError as e:
        need = "ray[tune]" if args.backend == "ray" else "optuna"
        print(f"rollover-gym tune-mpc: error: the search needs {need} ({e.name} is missing; "
              "pip install -e '.[tune]')", file=sys.stderr)
        return 2
    _print_table(args, study_table(study))
    try:
        log.info(f"best: {study.best_trial.user_attrs['spec']} (score {study.best_value:.3f})")
    except ValueError:                  # every trial pruned: no best one
        log.warning("every trial was pruned (a tip-up in each): no configuration is safe here")
    return 0
