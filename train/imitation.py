"""Behaviour cloning of the MPC safety filter into a Stable-Baselines3 policy.

    python -m train.imitation --episodes 100 --seed 0 --dagger-iterations 2 --out runs/bc_mpc_s0

The expert is ``MPCController(env, wrap=DriverOnly(env))`` (the safety filter around the
driver) on the random training scenarios of :mod:`train.distribution` (disjoint from the
evaluation suites), with ``--generated-share p`` a share p of them generated accidents
(``generated:accident`` of a generator seed below the held-out ones, issue 16.8); the learner is the PPO ``MlpPolicy`` of ``hyperparams/ppo.yml`` in
residual mode, whose mean action is regressed on the expert's residual (MSE, Adam). The
result is a normal SB3 PPO zip (``final_model.zip``) plus ``obs_norm.npz``, loadable by
:class:`controllers.sb3.SB3Controller`, and a starting point for PPO fine-tuning
(``python -m train.train --init-from RUN``). Why: the learned preventer then acts in
~0.3 ms instead of the MPC's ~6 ms, and PPO starts from a policy that already slows down
for danger instead of discovering it from a sparse cost.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from rollover_gym import ENV_ID, ENV_NAME


def _env_obs_names() -> list[str]:
    """The observation layout the imitation learner sees (the default env's)."""
    import gymnasium as gym

    import rollover_gym  # noqa: F401
    env = gym.make(ENV_ID, scenario="smoke_uturn", action_mode="residual")
    try:
        return list(env.unwrapped.obs_names)
    finally:
        env.close()


def _collect_one(args) -> tuple[np.ndarray, np.ndarray, dict]:
    (seed, draw, learner, beta, run_seed, generated_share, keep_calm, road_share,
     learner_shield) = args
    import gymnasium as gym

    import rollover_gym  # noqa: F401
    from controllers import DriverOnly, MPCController
    from rollover_gym.sim.truth import SimulationDivergedError

    from .distribution import sample_mixed_scenario
    sc = sample_mixed_scenario(seed, draw, run_seed, generated_share, keep_calm, road_share)
    env = gym.make(ENV_ID, scenario=sc, action_mode="residual")
    expert = MPCController(env, wrap=DriverOnly(env))
    obs, info = env.reset(seed=seed)
    expert.reset(seed=seed, env_info=info)
    pol = None
    if learner is not None:           # DAgger: the learner drives (with prob. 1 - beta),
        from controllers.sb3 import SB3Controller          # the expert labels every state
        # the deployed shields as v6's rounds had them (decision 87: before decision 88's
        # speed floor, kept out so that the shipped recipe repeats bit for bit); else bare
        shield = {"speed_floor": 0.0} if learner_shield else {"speed_shield_margin": 0.0}
        pol = SB3Controller(env, Path(learner) / "final_model.zip",
                            Path(learner) / "obs_norm.npz", **shield)
        pol.reset(seed=seed, env_info=info)
    mix = np.random.default_rng(seed + 7)
    X, Y = [], []
    tip = diverged = False
    try:
        while True:
            a = expert.act(obs, info)
            X.append(obs)
            Y.append(a)
            if pol is not None:
                a_l = pol.act(obs, info)
                if mix.random() >= beta:
                    a = a_l
            obs, _, term, trunc, info = env.step(a)
            tip |= bool(info["tip_up"])
            if term or trunc:
                break
    except SimulationDivergedError:     # its states are not the machine's: the episode is
        diverged, X, Y = True, [], []   # dropped (counted), the run goes on
    n_obs, n_act = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    return (np.array(X, np.float32).reshape(-1, n_obs), np.array(Y, np.float32).reshape(-1, n_act),
            {"tip_up": tip, "steps": len(X), "scenario": sc.name, "diverged": diverged,
             "road": sc.description.split()[1] == "road"})


def collect(episodes: int, seed: int, workers: int = 2, learner: str | None = None,
            beta: float = 0.5, generated_share: float = 0.0, keep_calm: bool = False,
            road_share: float = 0.0, learner_shield: bool = False):
    """(observations, expert residual actions, per-episode info); with ``learner`` (a run
    directory) the states are those the learner visits (DAgger, Ross et al. 2011); a
    ``generated_share`` of the episodes are generated accidents of the generator seed
    ``train.distribution.training_generator_seed(seed)`` (below the held-out seeds);
    ``road_share``: road transport draws; ``keep_calm``: both of the danger draws only
    (``sample_mixed_scenario``); ``learner_shield``: the learner drives with its default
    shields (the speed shield and the boom guard, as deployed, without decision 88's speed
    floor), else with the boom guard only."""
    if generated_share > 0.0:
        from .distribution import training_generator_seed
        training_generator_seed(seed)            # (the error before any worker starts)
    jobs = [(seed * 100_000 + i, i, learner, beta, seed, generated_share, keep_calm,
             road_share, learner_shield)
            for i in range(episodes)]
    if workers > 1:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(workers) as pool:
            res = pool.map(_collect_one, jobs)
    else:
        res = [_collect_one(j) for j in jobs]
    X = np.concatenate([r[0] for r in res])
    Y = np.concatenate([r[1] for r in res])
    return X, Y, [r[2] for r in res]


def fit(X: np.ndarray, Y: np.ndarray, seed: int, epochs: int = 30, lr: float = 1e-3,
        net_arch: list[int] | None = None):
    """A PPO model whose policy mean imitates Y; returns (model, obs mean, obs var, losses);
    ``net_arch``: the hidden layers (None: ``hyperparams/ppo.yml``'s)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    import rollover_gym  # noqa: F401
    from .train import load_hyperparams
    hp = load_hyperparams("ppo", ENV_NAME)
    kwargs = dict(hp["policy_kwargs"], **({} if net_arch is None else {"net_arch": net_arch}))
    env = gym.make(ENV_ID, scenario="smoke_uturn", action_mode="residual")
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                policy_kwargs=kwargs, learning_rate=hp["learning_rate"],
                n_steps=hp["n_steps"], batch_size=hp["batch_size"])
    mean, var = X.mean(axis=0), X.var(axis=0)
    Xn = np.clip((X - mean) / np.sqrt(var + 1e-8), -10, 10).astype(np.float32)
    torch.manual_seed(seed)
    xt, yt = torch.as_tensor(Xn), torch.as_tensor(np.clip(Y, -1, 1))
    pol = model.policy
    params = list(pol.mlp_extractor.policy_net.parameters()) + list(pol.action_net.parameters()) \
        + list(pol.features_extractor.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    n = len(xt)
    losses = []
    g = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(n, generator=g)
        tot = 0.0
        for i in range(0, n, 256):
            idx = perm[i:i + 256]
            feats = pol.extract_features(xt[idx], pol.pi_features_extractor)
            latent = pol.mlp_extractor.forward_actor(feats)
            pred = pol.action_net(latent)
            loss = torch.mean((pred - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += loss.item() * len(idx)
        losses.append(tot / n)
    env.close()
    return model, mean, var, losses


def _save(d: Path, model, mean, var) -> None:
    d.mkdir(parents=True, exist_ok=True)
    model.save(d / "final_model.zip")
    from controllers.sb3 import write_obs_names
    write_obs_names(d, _env_obs_names())
    np.savez(d / "obs_norm.npz", mean=mean, var=var, clip_obs=np.float64(10.0),
             epsilon=np.float64(1e-8))


def _arguments(argv) -> argparse.Namespace:
    """The command line, checked: each bad value named with its allowed range."""
    ap = argparse.ArgumentParser(prog="python -m train.imitation", description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/bc_mpc_s0")
    ap.add_argument("--dagger-iterations", type=int, default=2,
                    help="DAgger rounds after the first fit (the learner drives, the expert "
                         "labels; data aggregated)")
    ap.add_argument("--generated-share", type=float, default=0.0,
                    help="the share of episodes that are generated accidents (generator "
                         "seed 100 + the round's seed, always below the held-out 1000)")
    ap.add_argument("--road-share", type=float, default=0.0,
                    help="the share of episodes that are road transport draws (asphalt, "
                         "15-25 km/h, R 12-40 m: train.distribution.road_scenario_dict)")
    ap.add_argument("--keep-calm", action="store_true",
                    help="generated and road draws replace danger draws only")
    ap.add_argument("--learner-shield", action="store_true",
                    help="DAgger's learner drives with its default shields (the speed shield "
                         "and the boom guard, as deployed, without decision 88's speed "
                         "floor); else with the boom guard only")
    ap.add_argument("--resume", metavar="RUN",
                    help="more DAgger rounds on an earlier run: its aggregated data "
                         "(data.npz) and final policy are the start, its rounds' seeds "
                         "are not drawn again; with --dagger-iterations 0 a new fit of "
                         "its data (e.g. with another --net-arch)")
    ap.add_argument("--net-arch", default=None,
                    help="the policy's hidden layers, e.g. 256,256 (default: "
                         "hyperparams/ppo.yml's)")
    args = ap.parse_args(argv)
    if (args.episodes < 1 or args.seed < 0 or args.epochs < 1 or args.workers < 1
            or args.dagger_iterations < 0):
        ap.error("--episodes, --epochs, --workers must be >= 1, --seed and "
                 "--dagger-iterations >= 0")
    check_net_arch(ap, args)
    for flag, share in (("--generated-share", args.generated_share),
                        ("--road-share", args.road_share)):
        if not 0.0 <= share <= 1.0:
            ap.error(f"{flag} = {share}: allowed [0, 1]")
    check_resume(ap, args)
    return args


def check_net_arch(ap, args) -> None:
    """``--net-arch 256,256`` -> [256, 256] in ``args``, else the parser's error."""
    if args.net_arch is not None:
        raw = args.net_arch
        try:
            args.net_arch = [int(x) for x in raw.split(",")]
        except ValueError:
            args.net_arch = []
        if not args.net_arch or min(args.net_arch) < 1:
            ap.error(f"--net-arch {raw!r}: comma-separated layer widths >= 1")


def check_resume(ap, args) -> None:
    """``--resume RUN``: RUN holds an imitation run; every round's generated accidents
    (numbered on from RUN's rounds) below the held-out seeds; else the parser's error."""
    last_round = args.dagger_iterations
    if args.resume is not None:
        run = Path(args.resume)
        missing = [f for f in ("data.npz", "train_stats.json", "final_model.zip", "obs_norm.npz")
                   if not (run / f).is_file()]
        if missing:
            ap.error(f"--resume {run}: not an imitation run (missing {', '.join(missing)})")
        try:
            last_round += json.loads((run / "train_stats.json").read_text())["history"][-1][
                "iteration"]
        except (ValueError, KeyError, IndexError, TypeError):
            ap.error(f"--resume {run}: its train_stats.json has no rounds' history")
    if args.generated_share > 0.0:
        from .distribution import training_generator_seed
        try:                        # every round's seed: its accidents never held out
            training_generator_seed(args.seed + last_round)
        except ValueError as e:
            ap.error(str(e))


def _first_round(args, out: Path, mix: dict):
    """(X, Y, per-episode info, history, the first DAgger round's number, its learner's
    directory, the fit (model, mean, var, losses) or None): the expert's own episodes and
    their fit, or with ``--resume`` the earlier run's aggregated data, history and final
    policy."""
    if args.resume is None:
        X, Y, meta = collect(args.episodes, args.seed, args.workers, **mix)
        model, mean, var, losses = fit(X, Y, args.seed, args.epochs, net_arch=args.net_arch)
        _save(out / "iter0", model, mean, var)
        return (X, Y, meta, [{"iteration": 0, "samples": int(len(X)), "loss_last": losses[-1]}],
                1, out / "iter0", (model, mean, var, losses))
    run = Path(args.resume)
    data = np.load(run / "data.npz")
    history = json.loads((run / "train_stats.json").read_text())["history"]
    fitted = None if args.dagger_iterations else fit(data["X"], data["Y"], args.seed, args.epochs,
                                                      net_arch=args.net_arch)
    return data["X"], data["Y"], [], history, history[-1]["iteration"] + 1, run, fitted


def main(argv=None) -> int:
    args = _arguments(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    mix = {"generated_share": args.generated_share, "keep_calm": args.keep_calm,
           "road_share": args.road_share}
    X, Y, meta, history, first, learner, fitted = _first_round(args, out, mix)
    diverged = sum(m["diverged"] for m in meta)
    for it in range(first, first + args.dagger_iterations):
        # DAgger: the states the latest learner visits, labelled by the expert, aggregated
        X2, Y2, meta2 = collect(args.episodes, args.seed + it, args.workers,
                                learner=str(learner), learner_shield=args.learner_shield, **mix)
        diverged += sum(m["diverged"] for m in meta2)
        X, Y = np.concatenate([X, X2]), np.concatenate([Y, Y2])
        fitted = fit(X, Y, args.seed, args.epochs, net_arch=args.net_arch)
        learner = out / f"iter{it}"
        _save(learner, *fitted[:3])
        history.append({"iteration": it, "samples": int(len(X)), "loss_last": fitted[3][-1]})
    t2 = time.perf_counter()
    _save(out, *fitted[:3])
    losses = fitted[3]
    np.savez_compressed(out / "data.npz", X=X, Y=Y)
    stats = {"episodes": args.episodes, "samples": int(len(X)),
             "dagger_iterations": args.dagger_iterations, "history": history,
             "resumed_from": args.resume, "learner_shield": args.learner_shield,
             "expert_tip_ups_first_collection": int(sum(m["tip_up"] for m in meta)),
             # which draws (the distribution's names: its seed and kind), to rerun them
             "expert_tip_up_scenarios": [m["scenario"] for m in meta if m["tip_up"]],
             **mix, "diverged_episodes_dropped": diverged,
             "generated_episodes_first_collection": sum(
                 m["scenario"].startswith("gen_acc_") for m in meta),
             "road_episodes_first_collection": sum(m["road"] for m in meta),
             "wall_s": round(t2 - t0, 1), "loss_first": losses[0], "loss_last": losses[-1],
             "residual_std_expert": Y.std(axis=0).tolist()}
    (out / "train_stats.json").write_text(json.dumps(stats, indent=1))
    (out / "config.yml").write_text(f"imitation: {vars(args)}\n")
    print(json.dumps(stats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
