"""``rollover-gym tune-mpc --trials N``: an Optuna search over the MPC's settings.

TPE (seeded) proposes ``horizon_s``, ``margin`` and the steering weight; each trial runs the
suite's episodes one by one through the benchmark's :func:`~.runner.run_job` and reports the
running mean of the per-episode score, so that a trial is **pruned at its first tip-up**
(or by the median pruner when it is already worse than the median of earlier trials at the
same episode). The score of an episode, lower is better::

    10 [tip-up] + 10 [rollover] + 10 max(0, max |LTR| - limit) + time / driver's time

(the time ratio over the episodes both completed; 2 when the MPC did not reach the end).
With ``storage="sqlite:///out/tune.db"`` the study is kept in a file: the same command resumes
it (``load_if_exists``), and ``optuna-dashboard sqlite:///out/tune.db`` shows it.
"""

from __future__ import annotations

import math

from ..envs.config import CostConfig
from .runner import make_jobs, run_job, run_jobs

RANGES = {"horizon_s": (1.5, 4.0), "margin": (0.05, 0.25), "steer": (5.0, 1000.0)}
UNFINISHED_RATIO = 2.0        # the time ratio of an episode that did not reach the end


def episode_score(row: dict, driver_time_s: float | None, ltr_limit: float) -> float:
    """The per-episode score above (an episode that raised scores like a tip-up)."""
    if row["error"]:
        return 10.0 + UNFINISHED_RATIO
    worst = max(row["max_abs_ltr_la_true"], row["max_abs_ltr_lo_true"])
    ratio = UNFINISHED_RATIO
    if row["reached_end"] and driver_time_s:
        ratio = row["completion_time_s"] / driver_time_s
    return (10.0 * bool(row["tip_up"]) + 10.0 * bool(row["rollover"])
            + 10.0 * max(0.0, worst - ltr_limit) + ratio)


def _driver_times(suite, seeds, quick, workers, progress) -> dict:
    rows = run_jobs(make_jobs([suite], ["driver"], seeds, quick=quick), workers, "process",
                    None, progress)
    return {(r["scenario"], r["seed"]): (r["completion_time_s"] if r["reached_end"] else None)
            for r in rows}


def search(suite: str = "accident", trials: int = 20, seeds=(0,), quick: bool = False,
           storage: str | None = None, study_name: str = "tune-mpc", seed: int = 0,
           workers: int = 2, progress: bool = True, ltr_limit: float = CostConfig().ltr_limit):
    """Run (or resume) the study; returns it. ``workers`` is for the driver's baseline
    episodes; the trials run their episodes in turn (pruning needs the order)."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = _driver_times(suite, seeds, quick, workers, progress)

    def objective(trial):
        spec = (f"mpc(horizon_s={trial.suggest_float('horizon_s', *RANGES['horizon_s']):.3g},"
                f"margin={trial.suggest_float('margin', *RANGES['margin']):.3g},"
                f"steer={trial.suggest_float('steer', *RANGES['steer'], log=True):.3g})")
        trial.set_user_attr("spec", spec)
        scores = []
        for k, job in enumerate(make_jobs([suite], [spec], seeds, quick=quick)):
            row = run_job(job)
            scores.append(episode_score(row, base.get((row["scenario"], row["seed"])),
                                        ltr_limit))
            trial.report(sum(scores) / len(scores), k)
            if row["tip_up"] or row["rollover"] or row["error"]:
                trial.set_user_attr("pruned_at", f"{row['scenario']} seed {row['seed']}"
                                    + (f": {row['error']}" if row["error"] else ": tip-up"))
                raise optuna.TrialPruned()
            if trial.should_prune():
                raise optuna.TrialPruned()
        return sum(scores) / len(scores)

    study = optuna.create_study(
        study_name=study_name, storage=storage, direction="minimize", load_if_exists=True,
        sampler=optuna.samplers.TPESampler(seed=seed),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=3))
    study.optimize(objective, n_trials=trials)
    return study


def study_table(study) -> str:
    """Markdown: every trial, best first (pruned ones last, with where they were pruned)."""
    import optuna
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    pruned = [t for t in study.trials if t.state == optuna.trial.TrialState.PRUNED]
    out = ["| trial | MPC configuration | score (lower is better) | state |", "|---|---|---|---|"]
    for t in sorted(done, key=lambda t: t.value):
        out.append(f"| {t.number} | `{t.user_attrs.get('spec', '')}` | {t.value:.3f} | complete |")
    for t in pruned:
        last = max(t.intermediate_values.values(), default=math.nan)
        out.append(f"| {t.number} | `{t.user_attrs.get('spec', '')}` | {last:.3f} (partial) | "
                   f"pruned at {t.user_attrs.get('pruned_at', 'the median')} |")
    return "\n".join(out)
