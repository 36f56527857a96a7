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

``sampler="random"`` draws the same ranges at random (a baseline for TPE). ``backend="ray"``
(:func:`search_ray`) runs the same objective as Ray Tune trials with Optuna's TPE as Ray's
search algorithm: trials in parallel on every core of a Ray cluster (``ray start`` on
several machines; here: one machine), each stopped at its first tip-up like a pruned trial;
the experiment folder (``storage``, a directory) is restored by the same command.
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


SAMPLERS = ("tpe", "random")


def optuna_sampler(name: str, seed: int):
    """The seeded Optuna sampler of ``name`` (:data:`SAMPLERS`), for both backends."""
    import optuna
    if name not in SAMPLERS:
        raise ValueError(f"sampler = {name!r}; allowed: {list(SAMPLERS)}")
    return (optuna.samplers.TPESampler(seed=seed) if name == "tpe"
            else optuna.samplers.RandomSampler(seed=seed))


def mpc_spec(horizon_s: float, margin: float, steer: float) -> str:
    return f"mpc(horizon_s={horizon_s:.3g},margin={margin:.3g},steer={steer:.3g})"


def run_trial(spec: str, suite: str, seeds, quick: bool, base: dict, ltr_limit: float,
              report) -> tuple[float, str | None]:
    """The suite's episodes of one MPC configuration in turn; ``report(mean, k)`` after each
    (it returns True to stop: the median pruner). Returns the mean score and where the
    trial stopped early (``None`` when it ran every episode)."""
    scores = []
    for k, job in enumerate(make_jobs([suite], [spec], seeds, quick=quick)):
        row = run_job(job)
        scores.append(episode_score(row, base.get((row["scenario"], row["seed"])), ltr_limit))
        stop = report(sum(scores) / len(scores), k)
        if row["tip_up"] or row["rollover"] or row["error"]:
            return sum(scores) / len(scores), (f"{row['scenario']} seed {row['seed']}"
                                               + (f": {row['error']}" if row["error"]
                                                  else ": tip-up"))
        if stop:
            return sum(scores) / len(scores), "the median"
    return sum(scores) / len(scores), None


def search(suite: str = "accident", trials: int = 20, seeds=(0,), quick: bool = False,
           storage: str | None = None, study_name: str = "tune-mpc", seed: int = 0,
           workers: int = 2, progress: bool = True, ltr_limit: float = CostConfig().ltr_limit,
           sampler: str = "tpe"):
    """Run (or resume) the study; returns it. ``workers`` is for the driver's baseline
    episodes; the trials run their episodes in turn (pruning needs the order)."""
    import optuna
    optuna_sampler(sampler, seed)                # checked before the baseline episodes
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = _driver_times(suite, seeds, quick, workers, progress)

    def objective(trial):
        spec = mpc_spec(trial.suggest_float("horizon_s", *RANGES["horizon_s"]),
                        trial.suggest_float("margin", *RANGES["margin"]),
                        trial.suggest_float("steer", *RANGES["steer"], log=True))
        trial.set_user_attr("spec", spec)

        def report(value, k):
            trial.report(value, k)
            return trial.should_prune()
        value, stopped = run_trial(spec, suite, seeds, quick, base, ltr_limit, report)
        if stopped is not None:
            trial.set_user_attr("pruned_at", stopped)
            raise optuna.TrialPruned()
        return value

    study = optuna.create_study(
        study_name=study_name, storage=storage, direction="minimize", load_if_exists=True,
        sampler=optuna_sampler(sampler, seed),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=3))
    study.optimize(objective, n_trials=trials)
    return study


def search_ray(suite: str = "accident", trials: int = 20, seeds=(0,), quick: bool = False,
               storage: str = "out/ray_tune", study_name: str = "tune-mpc", seed: int = 0,
               workers: int = 2, progress: bool = True,
               ltr_limit: float = CostConfig().ltr_limit, sampler: str = "tpe") -> list[dict]:
    """The same search as Ray Tune trials (Optuna TPE as the search algorithm), ``workers``
    trials at a time; restores the experiment in ``storage/study_name`` when one is there.
    Returns one dict per trial: spec, score, stopped_at (None: ran every episode)."""
    import os
    from pathlib import Path
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")     # no experiment boxes on the console
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")   # no tensorboard files

    import ray
    from ray import tune
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch
    base = _driver_times(suite, seeds, quick, workers, progress)

    def trainable(config):
        spec = mpc_spec(config["horizon_s"], config["margin"], config["steer"])

        def report(value, k) -> bool:        # Ray stops a trial only through the searcher
            tune.report({"score": value, "episodes": k + 1, "spec": spec, "stopped_at": ""})
            return False
        value, stopped = run_trial(spec, suite, seeds, quick, base, ltr_limit, report)
        tune.report({"score": value, "episodes": -1, "spec": spec, "stopped_at": stopped or ""})

    root = Path(storage).resolve()
    path = root / study_name
    if not ray.is_initialized():
        if os.environ.get("RAY_ADDRESS"):       # a running cluster (`ray start`): join it
            ray.init(log_to_driver=False, logging_level="ERROR", configure_logging=False)
        else:                                   # this machine, `workers` CPUs
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     logging_level="ERROR", configure_logging=False)
    if tune.Tuner.can_restore(str(path)):
        tuner = tune.Tuner.restore(str(path), trainable, resume_unfinished=True,
                                   resume_errored=True)
    else:
        space = {"horizon_s": tune.uniform(*RANGES["horizon_s"]),
                 "margin": tune.uniform(*RANGES["margin"]),
                 "steer": tune.loguniform(*RANGES["steer"])}
        algo = ConcurrencyLimiter(OptunaSearch(sampler=optuna_sampler(sampler, seed)),
                                  max_concurrent=workers)
        tuner = tune.Tuner(
            tune.with_resources(trainable, {"cpu": 1}), param_space=space,
            tune_config=tune.TuneConfig(metric="score", mode="min", search_alg=algo,
                                        num_samples=trials),
            run_config=tune.RunConfig(name=study_name, storage_path=str(root), verbose=0))
    results = tuner.fit()
    out = []
    for r in results:
        m = r.metrics or {}
        out.append({"spec": m.get("spec", ""), "score": m.get("score", math.nan),
                    "stopped_at": m.get("stopped_at") or None, "error": str(r.error or "")})
    return out


def ray_table(results: list[dict]) -> str:
    """Markdown: the Ray Tune trials, best complete ones first."""
    done = sorted((r for r in results if not r["stopped_at"] and not r["error"]),
                  key=lambda r: r["score"])
    rest = [r for r in results if r["stopped_at"] or r["error"]]
    out = ["| MPC configuration | score (lower is better) | state |", "|---|---|---|"]
    out += [f"| `{r['spec']}` | {r['score']:.3f} | complete |" for r in done]
    out += [f"| `{r['spec']}` | {r['score']:.3f} (partial) | "
            + (f"error: {r['error'][:80]}" if r["error"] else f"stopped at {r['stopped_at']}")
            + " |" for r in rest]
    return "\n".join(out)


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
