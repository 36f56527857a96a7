"""Train a learned rollover preventer with Stable-Baselines3.

    python -m train.train --algo ppo --env SprayerRollover-v0 --seed 0 --n-timesteps 200000 \
        [--env-kwargs action_mode:residual] [--vec-env subproc|batched] [--progress] [--no-lagrangian]

A thin script over :func:`train`. Hyperparameters: ``train/hyperparams/{ppo,sac}.yml`` keyed
by env id. The run directory (``--out``, default ``runs/<algo>_<env>_s<seed>``) receives
``config.yml`` (the resolved settings), ``checkpoints/``, ``best_model.zip`` and
``evaluations.npz`` (SB3's EvalCallback), ``final_model.zip``, ``obs_norm.npz`` (the
VecNormalize observation statistics, numpy only), ``progress.csv`` (return, cost,
multiplier), and TensorBoard logs when ``tensorboard`` is installed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .optimize import add_optimize_arguments, optimize

import numpy as np
import yaml

from rollover_gym import ENV_NAME

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac")
_RUN_KEYS = {"n_envs", "normalize", "lagrangian", "env_kwargs", "eval_freq", "eval_episodes"}
_KNOWN_WRAPPERS = {"train.wrappers.RandomScenarioWrapper",
                   "rollover_gym.wrappers.LagrangianCostWrapper"}
_LAGRANGIAN_CALLBACK = "train.callbacks.LagrangianCallback"
# hyperparameters a loaded model takes from the yml/--hyperparams (the rest is the saved one's)
_FINE_TUNE_KEYS = {"learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda",
                   "clip_range", "ent_coef", "target_kl", "vf_coef", "max_grad_norm"}


def load_hyperparams(algo: str, env_id: str) -> dict:
    """The run's hyperparameters from ``hyperparams/<algo>.yml`` (rl-zoo3's format, keyed by
    the env id with or without the ``rollover_gym:`` namespace), with rl-zoo's
    ``env_wrapper`` / ``callback`` entries turned into this trainer's ``lagrangian`` dict."""
    if algo not in ALGOS:
        raise ValueError(f"algo {algo!r} is unknown; allowed: {list(ALGOS)}")
    table = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())
    key = env_id if env_id in table else env_id.split(":")[-1]
    if key not in table:
        raise ValueError(f"no hyperparameters for env {key!r} in {algo}.yml; "
                         f"available: {sorted(table)}")
    return from_rl_zoo(dict(table[key]))


def _entries(items) -> list[tuple[str, dict]]:
    """rl-zoo's wrapper/callback list: names or {name: kwargs} -> (name, kwargs)."""
    out = []
    for item in [items] if isinstance(items, (str, dict)) else list(items or []):
        if isinstance(item, str):
            out.append((item, {}))
        else:
            (name, kw), = item.items()
            out.append((name, dict(kw or {})))
    return out


def from_rl_zoo(hp: dict) -> dict:
    """An rl-zoo3 entry as this trainer's hyperparameters: ``n_timesteps`` dropped (the
    command line's), the env wrappers checked, the Lagrangian callback's arguments as
    ``lagrangian``."""
    hp = dict(hp)
    hp.pop("n_timesteps", None)
    wrappers = _entries(hp.pop("env_wrapper", []))
    unknown = [w for w, _ in wrappers if w not in _KNOWN_WRAPPERS]
    if unknown:
        raise ValueError(f"env_wrapper {unknown}: this trainer applies only "
                         f"{sorted(_KNOWN_WRAPPERS)}")
    callbacks = dict(_entries(hp.pop("callback", [])))
    unknown = sorted(set(callbacks) - {_LAGRANGIAN_CALLBACK})
    if unknown:
        raise ValueError(f"callback {unknown}: this trainer adds only {_LAGRANGIAN_CALLBACK}")
    if _LAGRANGIAN_CALLBACK in callbacks:
        hp["lagrangian"] = callbacks[_LAGRANGIAN_CALLBACK]
    return hp


#: vectorisations: one process; one process per env (SB3); one worker per core with several
#: envs each and one message per step (train/batched_vec_env.py)
VEC_ENVS = ("dummy", "subproc", "batched")
#: the info entries SB3 reads during training (Monitor's "episode" is always kept)
TRAINING_INFO_KEYS = ("is_success",)


def make_training_env(env_id: str, env_kwargs: dict, lagrangian: dict | None, seed: int,
                      n_envs: int, vec_env: str, normalize: bool, training: bool = True):
    """The vectorised training env: random training scenarios, the Lagrangian wrapper,
    Monitor, and VecNormalize."""
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    import rollover_gym  # noqa: F401
    from .wrappers import LagrangianCostWrapper, RandomScenarioWrapper

    gym_id = env_id if ":" in env_id else f"rollover_gym:{env_id}"

    def make():
        env = RandomScenarioWrapper(gym.make(gym_id, **env_kwargs))
        return LagrangianCostWrapper(env, multiplier=(lagrangian or {}).get("init", 0.0))

    cls = {"subproc": SubprocVecEnv, "dummy": DummyVecEnv}.get(vec_env)
    kw = {"start_method": "spawn"} if vec_env == "subproc" else {}
    if vec_env == "batched":          # several envs per worker, lean infos (issue 15.4)
        from .batched_vec_env import BatchedSubprocVecEnv
        cls, kw = BatchedSubprocVecEnv, {"info_keys": TRAINING_INFO_KEYS}
    venv = make_vec_env(make, n_envs=n_envs, seed=seed, vec_env_cls=cls, vec_env_kwargs=kw)
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=training, training=training)
    return venv


def train(algo: str = "ppo", env_id: str = ENV_NAME, seed: int = 0,
          n_timesteps: int = 100_000, env_kwargs: dict | None = None, vec_env: str = "dummy",
          progress: bool = False, out_dir: str | None = None, lagrangian: bool = True,
          overrides: dict | None = None, init_from: str | None = None,
          critic_warmup_steps: int = 0, init_log_std: float | None = None) -> Path:
    """Train and write the run directory; returns its path."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import CallbackList

    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env {vec_env!r} is unknown; allowed: {list(VEC_ENVS)}")
    if n_timesteps < 1:
        raise ValueError(f"n_timesteps = {n_timesteps} must be >= 1")
    if init_log_std is not None and init_from is None:
        raise ValueError("init_log_std is for --init-from (a new policy takes "
                         "policy_kwargs.log_std_init of the yml)")
    hp = load_hyperparams(algo, env_id)
    hp.update(overrides or {})
    run = {k: hp.pop(k) for k in list(hp) if k in _RUN_KEYS}
    ekw = {**run.get("env_kwargs", {}), **(env_kwargs or {})}
    lag = run.get("lagrangian") if lagrangian else None
    out = Path(out_dir or f"runs/{algo}_{env_id.split(':')[-1]}_s{seed}")
    out.mkdir(parents=True, exist_ok=True)
    resolved = {"algo": algo, "env_id": env_id, "seed": seed, "n_timesteps": n_timesteps,
                "vec_env": vec_env, "env_kwargs": ekw, "lagrangian": lag,
                "critic_warmup_steps": critic_warmup_steps, "init_log_std": init_log_std,
                "hyperparams": hp, "run": {k: v for k, v in run.items() if k != "env_kwargs"},
                "sb3_version": sb3.__version__}
    (out / "config.yml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    n_envs = int(run.get("n_envs", 1))
    venv = make_training_env(env_id, ekw, lag, seed, n_envs, vec_env, run.get("normalize", True))
    eval_env = make_training_env(env_id, ekw, lag, seed + 500, 1, "dummy",
                                 run.get("normalize", True), training=False)
    try:
        import tensorboard  # noqa: F401
        tb = str(out / "tb")
    except ImportError:
        tb = None
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    policy = hp.pop("policy", "MlpPolicy")
    if init_from is not None:
        model = _fine_tune_start(cls, init_from, hp, venv, eval_env, seed, tb,
                                 run.get("normalize", True), init_log_std)
        resolved["init_from"] = str(Path(init_from))
        (out / "config.yml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    else:
        model = cls(policy, venv, seed=seed, verbose=0, tensorboard_log=tb, device="cpu", **hp)
    from stable_baselines3.common.logger import configure
    model.set_logger(configure(str(out), ["csv"] + (["tensorboard"] if tb else [])))
    cbs, lag_cb = _callbacks(algo, out, eval_env, run, lag, n_timesteps, n_envs,
                             critic_warmup_steps)
    t0 = time.perf_counter()
    model.learn(n_timesteps, callback=CallbackList(cbs), progress_bar=progress)
    wall = time.perf_counter() - t0
    _write_outputs(model, venv, out, run.get("normalize", True), wall, lag_cb)
    venv.close()
    eval_env.close()
    return out


def _fine_tune_start(cls, init_from, hp: dict, venv, eval_env, seed: int, tb, normalize: bool,
                     init_log_std):
    """Fine-tune a policy (e.g. the behaviour-cloned MPC of train.imitation): its weights,
    and its observation statistics as the VecNormalize starting point."""
    src = Path(init_from)
    if not (src / "final_model.zip").is_file():
        raise FileNotFoundError(f"--init-from {src}: no final_model.zip there")
    loadable = {k: v for k, v in hp.items() if k in _FINE_TUNE_KEYS}
    model = cls.load(src / "final_model.zip", env=venv, device="cpu", seed=seed,
                     tensorboard_log=tb, custom_objects=loadable)
    norm = src / "obs_norm.npz"
    if norm.is_file() and normalize:
        d = np.load(norm)
        for v in (venv, eval_env):
            v.obs_rms.mean, v.obs_rms.var = d["mean"].copy(), d["var"].copy()
            v.obs_rms.count = 1e5
    if init_log_std is not None:
        # the exploration noise of the fine-tuning rollouts: behaviour cloning fits the
        # mean only, and its initial std (0.2 per action) tipped the machine in the
        # rollouts a deterministic policy drives safely (episode cost 2-8 vs 0.04)
        if not hasattr(model.policy, "log_std"):
            raise ValueError("init_log_std needs a Gaussian policy with a log_std (PPO)")
        import torch
        with torch.no_grad():
            model.policy.log_std.fill_(float(init_log_std))
    return model


def _callbacks(algo: str, out: Path, eval_env, run: dict, lag, n_timesteps: int, n_envs: int,
               critic_warmup_steps: int):
    """Checkpoints, evaluation, the critic warm-up and the Lagrangian multiplier."""
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback

    from .callbacks import CriticWarmupCallback, LagrangianCallback
    cbs = [CheckpointCallback(max(1000, n_timesteps // 4 // n_envs), str(out / "checkpoints")),
           EvalCallback(eval_env, n_eval_episodes=int(run.get("eval_episodes", 4)),
                        eval_freq=max(500, int(run.get("eval_freq", 10000)) // n_envs),
                        best_model_save_path=str(out), log_path=str(out), deterministic=True,
                        verbose=0)]
    if critic_warmup_steps:
        if algo != "ppo":
            raise ValueError("critic_warmup_steps is for PPO (an actor-critic with a "
                             "shared optimiser); SAC's critic warms up from its buffer")
        cbs.append(CriticWarmupCallback(critic_warmup_steps))
    lag_cb = None
    if lag is not None:
        lag_cb = LagrangianCallback(**lag)
        cbs.append(lag_cb)
    return cbs, lag_cb


def _write_outputs(model, venv, out: Path, normalize: bool, wall: float, lag_cb) -> None:
    """The final model, its observation names and statistics, and the run's numbers."""
    model.save(out / "final_model.zip")
    from controllers.sb3 import write_obs_names
    write_obs_names(out, venv.get_attr("obs_names")[0])
    if normalize:
        rms = venv.obs_rms
        np.savez(out / "obs_norm.npz", mean=rms.mean, var=rms.var,
                 clip_obs=np.float64(venv.clip_obs), epsilon=np.float64(venv.epsilon))
    stats = {"wall_s": round(wall, 1), "env_steps": int(model.num_timesteps),
             "steps_per_s": round(model.num_timesteps / wall, 1),
             "multiplier_history": lag_cb.history if lag_cb else []}
    (out / "train_stats.json").write_text(json.dumps(stats, indent=1))


def _kv(items: list[str]) -> dict:
    out = {}
    for it in items:
        if ":" not in it:
            raise argparse.ArgumentTypeError(f"--env-kwargs {it!r}: expected key:value")
        k, v = it.split(":", 1)
        out[k] = yaml.safe_load(v)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m train.train", description=__doc__.split("\n")[0])
    ap.add_argument("--algo", choices=ALGOS, default="ppo")
    ap.add_argument("--env", default=ENV_NAME)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-timesteps", type=int, default=100_000)
    ap.add_argument("--env-kwargs", nargs="*", default=[], help="key:value pairs")
    ap.add_argument("--vec-env", choices=list(VEC_ENVS), default="dummy")
    ap.add_argument("--progress", action="store_true", help="SB3's progress bar")
    ap.add_argument("--no-lagrangian", action="store_true",
                    help="plain reward (no cost penalty)")
    ap.add_argument("--out", default=None, help="run directory")
    ap.add_argument("--shaping-weight", type=float, default=None,
                    help="plain reward shaping: a fixed cost weight (the Lagrangian wrapper "
                         "with a frozen multiplier) instead of dual ascent")
    ap.add_argument("--init-from", default=None,
                    help="run directory to start from (final_model.zip, obs_norm.npz)")
    ap.add_argument("--critic-warmup-steps", type=int, default=0,
                    help="PPO: keep the actor frozen for this many steps (fit the critic "
                         "of an --init-from policy first)")
    ap.add_argument("--init-log-std", type=float, default=None,
                    help="with --init-from: the policy's log std for the fine-tuning "
                         "rollouts (exploration noise), e.g. -3 (std 0.05)")
    ap.add_argument("--hyperparams", nargs="*", default=[],
                    help="key:value overrides of the yml, e.g. learning_rate:1e-4 "
                         "lagrangian:{budget:1.0,lr:0.5,init:2.0,max_multiplier:50.0}")
    add_optimize_arguments(ap)
    args = ap.parse_args(argv)
    if args.optimize:
        return optimize(args)
    if args.n_timesteps < 1 or args.seed < 0:
        ap.error("--n-timesteps must be >= 1 and --seed >= 0")
    try:
        ekw = _kv(args.env_kwargs)
    except argparse.ArgumentTypeError as e:
        ap.error(str(e))
    if args.critic_warmup_steps < 0:
        ap.error("--critic-warmup-steps must be >= 0")
    try:
        over = _kv(args.hyperparams)
    except argparse.ArgumentTypeError as e:
        ap.error(str(e).replace("--env-kwargs", "--hyperparams"))
    if args.shaping_weight is not None:
        if not args.shaping_weight >= 0:
            ap.error("--shaping-weight must be >= 0")
        lag = dict(over.get("lagrangian")
                   or load_hyperparams(args.algo, args.env).get("lagrangian", {}))
        lag.update(init=args.shaping_weight, lr=0.0)
        over["lagrangian"] = lag
    out = train(args.algo, args.env, args.seed, args.n_timesteps, ekw, args.vec_env,
                args.progress, args.out, not args.no_lagrangian, overrides=over,
                init_from=args.init_from, critic_warmup_steps=args.critic_warmup_steps,
                init_log_std=args.init_log_std)
    print(f"wrote {out}: " + (out / "train_stats.json").read_text().split("\"multiplier")[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
