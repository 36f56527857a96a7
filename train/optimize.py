"""``python -m train.train --optimize``: a hyperparameter search by rl-zoo3's Optuna
integration (sampler, pruner, storage, report: a kept library) on the very YAML
``train.train`` reads (``train/hyperparams/<algo>.yml``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_optimize_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--optimize", action="store_true",
                    help="hyperparameter search instead of one run: rl-zoo3's Optuna "
                         "integration on train/hyperparams/<algo>.yml (TPE, median pruner), "
                         "--n-timesteps per trial")
    ap.add_argument("--n-trials", type=int, default=20, help="--optimize: trials")
    ap.add_argument("--n-evaluations", type=int, default=2,
                    help="--optimize: evaluations per trial (the pruner's checkpoints)")
    ap.add_argument("--storage", default=None,
                    help="--optimize: Optuna storage (e.g. sqlite:///out/ppo_opt.db; resumable)")
    ap.add_argument("--study-name", default=None, help="--optimize: the study's name")


MIN_STEPS_PER_EVALUATION = 4096


def optimize_argv(args: argparse.Namespace) -> list[str]:
    """rl-zoo3's command line for a search over the shipped hyperparameter file."""
    from rollover_gym import ENV_ID
    if args.n_trials < 1 or args.n_evaluations < 1 or args.n_timesteps < 1:
        raise argparse.ArgumentTypeError("--n-trials, --n-evaluations and --n-timesteps must be >= 1")
    if args.n_timesteps / args.n_evaluations < MIN_STEPS_PER_EVALUATION:
        # rl-zoo3 evaluates every n_timesteps / n_evaluations / n_envs steps, also inside a
        # rollout: with fewer steps than one rollout it evaluates dozens of times per rollout
        raise argparse.ArgumentTypeError(
            f"--n-timesteps / --n-evaluations = {args.n_timesteps / args.n_evaluations:g} must "
            f"be >= {MIN_STEPS_PER_EVALUATION} (one rollout of rl-zoo3's largest n_steps, 2048, "
            "x the YAML's n_envs, 2)")
    conf = Path(__file__).resolve().parent / "hyperparams" / f"{args.algo}.yml"
    argv = ["--algo", args.algo, "--env", ENV_ID, "--gym-packages", "rollover_gym",
            "--conf-file", str(conf), "-n", str(args.n_timesteps), "-optimize",
            "--n-trials", str(args.n_trials), "--n-evaluations", str(args.n_evaluations),
            "--sampler", "tpe", "--pruner", "median", "--n-jobs", "1", "--seed", str(args.seed),
            "--device", "cpu", "-f", str(args.out or "out/train_optimize")]
    if args.storage:
        argv += ["--storage", args.storage]
    if args.study_name:
        argv += ["--study-name", args.study_name]
    if args.env_kwargs:
        argv += ["--env-kwargs", *args.env_kwargs]
    return argv


def optimize(args: argparse.Namespace) -> int:
    """rl-zoo3's trainer with ``-optimize``, in this process."""
    try:
        import rl_zoo3.train as zoo
    except ImportError:
        print("python -m train.train: error: --optimize needs rl_zoo3 (pip install -e '.[zoo]')",
              file=sys.stderr)
        return 2
    try:
        argv = optimize_argv(args)
    except argparse.ArgumentTypeError as e:
        print(f"python -m train.train: error: {e}", file=sys.stderr)
        return 2
    old = sys.argv
    sys.argv = ["rl_zoo3.train", *argv]
    try:
        zoo.train()
    finally:
        sys.argv = old
    return 0
