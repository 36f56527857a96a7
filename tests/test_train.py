"""Learned preventers: training smoke runs, the shipped policy, errors (issue 6)."""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from rollover_gym.scenarios import list_scenarios, load

pytest.importorskip("stable_baselines3")

from train.distribution import TRAIN_TERRAIN_SEEDS, sample_training_scenario  # noqa: E402
from controllers.sb3 import PolicyFileError, SB3Controller, shipped_policy_path  # noqa: E402
from train.train import load_hyperparams, main, train  # noqa: E402

from helpers import controller_actions  # noqa: E402

ID = "rollover_gym:SprayerRollover-v0"


def test_training_distribution_is_disjoint_and_seeded():
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    a = [sample_training_scenario(rng_a, i) for i in range(30)]
    b = [sample_training_scenario(rng_b, i) for i in range(30)]
    assert [s.raw for s in a] == [s.raw for s in b]            # seeded
    eval_names = set(list_scenarios("campaign")) | set(list_scenarios("accident"))
    eval_terrain_seeds = {load(n).terrain.seed for n in eval_names
                          if load(n).terrain.kind == "field"}
    assert not eval_terrain_seeds & set(TRAIN_TERRAIN_SEEDS)
    for s in a:
        assert s.suite == "train" and s.name not in eval_names
        assert s.terrain.kind == "plane" or s.terrain.seed in TRAIN_TERRAIN_SEEDS
    # the distribution covers what it claims: fills, boom states, terrains, surfaces
    assert {s.boom_folded for s in a} == {True, False}
    assert {s.terrain.kind for s in a} == {"plane", "field"}
    assert len({s.terrain.surface for s in a}) >= 2
    kinds = [s.description.split()[1] for s in a]
    assert set(kinds) == {"calm", "danger"}
    calm_fills = [s.tank_fill for s, k in zip(a, kinds) if k == "calm"]
    assert min(calm_fills) < 0.5 and all(s.tank_fill >= 0.7 for s, k in zip(a, kinds)
                                         if k == "danger")


def test_imitation_draws_generated_accidents_below_the_held_out_seeds():
    """Issue 16.8: ``--generated-share p`` mixes generated accidents into the expert's
    episodes, from the generator seed 100 + the run's seed, never a held-out seed (>= 1000)
    nor the MPC's tuning seed 7; share 0 is the training draw itself (old runs unchanged)."""
    from rollover_gym.scenarios.generate import HELD_OUT_SEED_MIN, NAME_RE
    from train.distribution import sample_mixed_scenario, training_generator_seed
    from train.imitation import main as bc_main
    plain = [sample_training_scenario(np.random.default_rng(s), i)
             for i, s in enumerate(range(500, 520))]
    assert [sample_mixed_scenario(s, i, 0, 0.0).raw for i, s in enumerate(range(500, 520))] \
        == [p.raw for p in plain]
    mixed = [sample_mixed_scenario(s, i, 2, 0.5) for i, s in enumerate(range(500, 540))]
    assert [m.raw for m in mixed] == [sample_mixed_scenario(s, i, 2, 0.5).raw
                                      for i, s in enumerate(range(500, 540))]     # seeded
    gen = [m for m in mixed if NAME_RE.match(m.name)]
    assert 8 <= len(gen) <= 32                   # about half (binomial 40, 0.5: 5 sigma)
    assert {int(NAME_RE.match(m.name).group(1)) for m in gen} == {102}
    assert all(sample_mixed_scenario(s, 3, 0, 1.0).name == "gen_acc_s100_003"
               for s in (1, 2))
    assert training_generator_seed(HELD_OUT_SEED_MIN - 101) == HELD_OUT_SEED_MIN - 1
    with pytest.raises(ValueError, match="held out"):
        training_generator_seed(HELD_OUT_SEED_MIN - 100)
    with pytest.raises(ValueError, match="generated_share"):
        sample_mixed_scenario(1, 0, 0, 1.5)
    with pytest.raises(SystemExit):
        bc_main(["--generated-share", "1.5"])
    with pytest.raises(SystemExit):               # a seed whose accidents are held out
        bc_main(["--generated-share", "0.5", "--seed", "950", "--episodes", "1"])


def test_keep_calm_replaces_danger_draws_only():
    """``--keep-calm``: every calm training draw stays what it was; the danger draws are
    replaced at the share (the same stream as without it, so a danger draw replaced
    without keep_calm is replaced with it)."""
    from rollover_gym.scenarios.generate import NAME_RE
    from train.distribution import is_calm_draw, sample_mixed_scenario
    seeds = range(700, 800)
    calm = [s for s in seeds if is_calm_draw(s)]
    assert 10 <= len(calm) <= 45                    # P_CALM 0.25 of 100 (5 sigma)
    for i, s in enumerate(seeds):
        kept = sample_mixed_scenario(s, i, 0, 0.6, keep_calm=True)
        plain = sample_training_scenario(np.random.default_rng(s), i)
        if s in calm:
            assert kept.raw == plain.raw and plain.description.split()[1] == "calm"
        else:
            assert kept.raw == sample_mixed_scenario(s, i, 0, 0.6).raw
    mixed = [sample_mixed_scenario(s, i, 0, 0.6) for i, s in enumerate(seeds)]
    assert any(NAME_RE.match(m.name) for m, s in zip(mixed, seeds) if s in calm)  # (without)


def test_road_share_draws_the_campaigns_road_gap_seeded_and_disjoint():
    """``--road-share``: road transport draws (asphalt, 15-25 km/h, R 12-40 m) on their own
    stream; they cover the on-road bends that neither the danger draws (R <= 14 m) nor the
    calm ones (v^2/R <= 2 m/s^2) do, such as the campaign's 25 km/h U-turn (R 18 m,
    2.7 m/s^2); share 0 leaves the draws of before; with keep_calm a calm draw stays."""
    from train.distribution import is_calm_draw, sample_mixed_scenario
    from train.imitation import main as bc_main
    seeds = range(900, 1000)
    mixed = [sample_mixed_scenario(s, i, 0, 0.0, road_share=0.3) for i, s in enumerate(seeds)]
    assert [m.raw for m in mixed] == [sample_mixed_scenario(s, i, 0, 0.0, road_share=0.3).raw
                                      for i, s in enumerate(seeds)]          # seeded
    road = [m for m in mixed if m.description.split()[1] == "road"]
    assert 10 <= len(road) <= 55                   # binomial(100, 0.3): 5 sigma
    eval_names = set(list_scenarios("campaign")) | set(list_scenarios("accident"))
    gap = 0
    for m in road:
        assert m.suite == "train" and m.name not in eval_names
        assert m.terrain.kind == "plane" and m.terrain.surface == "asphalt"
        v_mps = m.raw["speed_kmh"] / 3.6
        assert 15.0 / 3.6 <= v_mps <= 25.0 / 3.6
        radii = [seg["arc"]["radius_m"] if "arc" in seg else seg["uturn"]["radius_m"]
                 for seg in m.raw["path"] if "arc" in seg or "uturn" in seg]
        assert radii and all(12.0 <= r <= 40.0 for r in radii)
        gap += any(r > 14.0 and v_mps ** 2 / r > 2.0 for r in radii)
    assert gap >= 3                                 # the gap is drawn
    assert [sample_mixed_scenario(s, i, 0, 0.0).raw for i, s in enumerate(seeds)] == \
        [sample_training_scenario(np.random.default_rng(s), i).raw for i, s in enumerate(seeds)]
    for i, s in enumerate(seeds):
        if is_calm_draw(s):
            assert sample_mixed_scenario(s, i, 0, 0.0, keep_calm=True, road_share=1.0).raw \
                == sample_training_scenario(np.random.default_rng(s), i).raw
    with pytest.raises(ValueError, match="road_share"):
        sample_mixed_scenario(1, 0, 0, 0.0, road_share=-0.1)
    with pytest.raises(SystemExit):
        bc_main(["--road-share", "1.5"])


def test_the_speed_shield_stops_the_policy_where_the_bank_alone_is_above_its_target(tmp_path):
    """``ppo(speed_shield_margin=m)`` (0.2 by default, 0 off): the policy's speed no faster
    than the speed limiter admits. On a 20 % traverse with a full tank and the boom high the
    machine at rest loads the downhill side to LTR ~ 0.39 (measured), about the target
    0.8 - 0.4: the shielded policy stops within a few seconds on the path, where the bare
    policy drives on at 2 m/s (it stops by itself from 25 %) — decision 73's shield, without
    the allowance and the roughness term. With the bank allowance 0.05 (default since
    decision 76) the straight's steady LTR, the bank's, is within the target: it drives on
    as the bare one does; the roughness term (default since decision 76) slows it on ground
    not yet measured (its prior fades over the first 4 m since decision 85: ~1.0 m/s at 6 s;
    over 12 m it was below 1.0). On a flat straight the default shield's cap never binds:
    without its floor (decision 88) the actions are the bare policy's, bit for bit."""
    import yaml
    from test_controllers import STEEP_TRAVERSE
    if not shipped_policy_path("ppo").is_file():
        pytest.skip("no shipped policy")
    path = tmp_path / "steep_traverse.yaml"
    path.write_text(yaml.safe_dump({**STEEP_TRAVERSE, "terrain": {
        **STEEP_TRAVERSE["terrain"], "cross_slope_pct": 20.0}}))
    env = gym.make(ID, scenario=str(path), action_mode="residual")
    shields = {"bare": dict(speed_shield_margin=0.0),
               "stop": dict(speed_shield_margin=0.4, bank_allowance=0.0, roughness_scale=0.0),
               "allowance": dict(speed_shield_margin=0.4, bank_allowance=0.05,
                                 roughness_scale=0.0),
               "rough": dict(speed_shield_margin=0.4, bank_allowance=0.05,
                             roughness_scale=1.0)}
    speeds = {}
    for name, kw in shields.items():
        ctl = SB3Controller.from_pretrained(env, "ppo", **kw)
        obs, info = env.reset(seed=0)
        ctl.reset(seed=0, env_info=info)
        for _ in range(120):                                       # 6 s
            obs, _, term, trunc, info = env.step(ctl.act(obs, info))
            assert not (term or trunc)
        speeds[name] = abs(info["speed_mps"])
        if name == "stop":
            assert ctl.speed_shield.last_v_adm == 0.0 and abs(info["y_m"]) < 1.0
    assert speeds["stop"] < 0.05 < 0.3 < speeds["rough"] < 1.5 < speeds["bare"]
    assert speeds["allowance"] == pytest.approx(speeds["bare"], abs=0.05)
    flat_path = tmp_path / "flat_straight.yaml"
    flat_path.write_text(yaml.safe_dump({**STEEP_TRAVERSE, "name": "flat_straight",
                                         "terrain": {"kind": "plane", "surface": "asphalt"}}))
    flat = gym.make(ID, scenario=str(flat_path), action_mode="residual")
    bare = controller_actions(flat, SB3Controller.from_pretrained(
        flat, "ppo", speed_shield_margin=0.0), 0, 200)
    shielded = controller_actions(flat, SB3Controller.from_pretrained(
        flat, "ppo", speed_floor=0.0), 0, 200)
    assert np.array_equal(bare, shielded)
    with pytest.raises(ValueError, match="speed_shield_margin"):
        SB3Controller.from_pretrained(flat, "ppo", speed_shield_margin=float("nan"))
    with pytest.raises(ValueError, match="^bank_allowance = 0.5 is outside the allowed range"):
        SB3Controller.from_pretrained(flat, "ppo", bank_allowance=0.5)   # its own name
    env.close()
    flat.close()


def test_the_speed_floor_keeps_a_stopping_policy_moving_only_where_the_machine_is_calm(tmp_path):
    """``ppo(speed_floor=f, speed_floor_ltr=L)``: the policy's speed at least f of the
    shield's admissible speed while the estimated and predicted |LTR| are 0.1 below L. A
    policy that always brakes (its residual speed -1: 0 m/s) is held at the driver's 8 km/h
    by f = 1 on a flat straight (the shield admits the driver's speed there); on the 20 %
    traverse (the machine at rest ~0.39, above L - 0.1 = 0.3) the gate closes and it
    stops as the bare policy does (decision 88's default: 1.0, 0.4). The gate's ramp is
    checked on observations made up."""
    import yaml
    from test_controllers import STEEP_TRAVERSE
    if not shipped_policy_path("ppo").is_file():
        pytest.skip("no shipped policy")
    scenarios = {"flat": {"kind": "plane", "surface": "asphalt"},
                 "traverse": {**STEEP_TRAVERSE["terrain"], "cross_slope_pct": 20.0}}
    speeds = {}
    for name, terrain in scenarios.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump({**STEEP_TRAVERSE, "name": name, "terrain": terrain}))
        env = gym.make(ID, scenario=str(path), action_mode="residual")
        for floor in (0.0, 1.0):
            ctl = SB3Controller.from_pretrained(env, "ppo", speed_floor=floor,
                                                speed_floor_ltr=0.4)
            ctl.model.predict = lambda o, deterministic=True: (np.array([-1.0, 0.0, 0.0]), None)
            obs, info = env.reset(seed=0)
            ctl.reset(seed=0, env_info=info)
            for _ in range(200):                                   # 10 s
                obs, _, term, trunc, info = env.step(ctl.act(obs, info))
                assert not (term or trunc)
            speeds[name, floor] = abs(info["speed_mps"])
        ix, o = ctl.ctx.obs_index, np.zeros(len(ctl.ctx.obs_names))
        for est, pred, share in [(0.1, 0.2, 1.0), (-0.35, 0.2, 0.5), (0.1, 0.45, 0.0)]:
            o[ix["ltr_la_est"]], o[ix["ltr_pred_max"]] = est, pred
            assert ctl._floor_share(o) == pytest.approx(share, abs=1e-9)
        env.close()
    assert speeds["flat", 0.0] < 0.05 and speeds["traverse", 0.0] < 0.05
    assert speeds["flat", 1.0] == pytest.approx(8.0 / 3.6, abs=0.15)
    assert speeds["traverse", 1.0] < 0.3
    flat = gym.make(ID, scenario=str(tmp_path / "flat.yaml"), action_mode="residual")
    with pytest.raises(ValueError, match="^speed_floor_ltr = 2 is outside the allowed range"):
        SB3Controller.from_pretrained(flat, "ppo", speed_floor_ltr=2)
    flat.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_smoke_training_runs_saves_loads_and_acts(algo, tmp_path):
    over = {"eval_freq": 600, "eval_episodes": 1}
    if algo == "ppo":
        over.update(n_steps=256, batch_size=128, n_epochs=2)
    else:
        over.update(learning_starts=200, buffer_size=5000,
                    lagrangian={"budget": 0.05, "lr": 0.5, "init": 2.0, "update_every": 300})
    out = train(algo, seed=1, n_timesteps=1200, out_dir=str(tmp_path / algo), overrides=over)
    for f in ("config.yml", "final_model.zip", "best_model.zip", "evaluations.npz",
              "obs_norm.npz", "progress.csv", "train_stats.json"):
        assert (out / f).is_file(), f
    stats = json.loads((out / "train_stats.json").read_text())
    assert stats["env_steps"] >= 1200 and stats["multiplier_history"]
    assert "lagrangian/multiplier" in (out / "progress.csv").read_text().splitlines()[0]
    env = gym.make(ID, scenario="smoke_uturn")
    acts = controller_actions(env, SB3Controller(env, out / "final_model.zip",
                                                 out / "obs_norm.npz"), 0, 5)
    assert len(acts) == 5 and all(env.action_space.contains(a) for a in acts)


def test_lagrangian_multiplier_rises_with_cost():
    from train.wrappers import LagrangianCostWrapper
    env = LagrangianCostWrapper(gym.make(ID, scenario="smoke_uturn"), multiplier=3.0)
    env.reset(seed=0)
    _, r, *_, info = env.step(np.zeros(3, np.float32))
    assert info["lagrangian_multiplier"] == 3.0
    assert r == pytest.approx(sum(info[f"reward_{k}"] for k in
                                  ("progress", "tracking", "intent", "smoothness"))
                              - 3.0 * info["cost"])
    with pytest.raises(ValueError, match="multiplier"):
        LagrangianCostWrapper(gym.make(ID, scenario="smoke_uturn"), multiplier=-1.0)


def test_missing_or_broken_model_file_gives_a_clear_error(tmp_path):
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(PolicyFileError, match="does not exist"):
        SB3Controller(env, tmp_path / "nope.zip")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyFileError, match="not a Stable-Baselines3 zip"):
        SB3Controller(env, bad)


def test_unknown_algo_and_bad_cli_arguments():
    with pytest.raises(ValueError, match="allowed"):
        load_hyperparams("dqn", "SprayerRollover-v0")
    with pytest.raises(SystemExit) as e:
        main(["--algo", "ppo", "--n-timesteps", "0"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["--algo", "ppo", "--shaping-weight", "-1"])
    assert e.value.code == 2


@pytest.mark.skipif(not shipped_policy_path("ppo").is_file(), reason="no shipped policy")
def test_shipped_policy_loads_and_acts_deterministically():
    assert shipped_policy_path("ppo").stat().st_size < 2 * 1024 * 1024
    runs = []
    for _ in range(2):
        env = gym.make(ID, scenario="smoke_field")
        runs.append(controller_actions(env, SB3Controller.from_pretrained(env, "ppo"), 1001, 60))
    assert np.array_equal(runs[0], runs[1])


def test_imitation_resume_needs_a_run_and_its_history(tmp_path, capsys):
    from train.imitation import main as bc_main
    with pytest.raises(SystemExit):
        bc_main(["--resume", str(tmp_path), "--out", str(tmp_path / "o")])
    assert "not an imitation run (missing data.npz" in capsys.readouterr().err
    for f in ("data.npz", "train_stats.json", "final_model.zip", "obs_norm.npz"):
        (tmp_path / f).write_text("{}")
    with pytest.raises(SystemExit):
        bc_main(["--resume", str(tmp_path), "--out", str(tmp_path / "o")])
    assert "its train_stats.json has no rounds' history" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bc_main(["--net-arch", "256,x", "--out", str(tmp_path / "o")])
    assert "--net-arch '256,x': comma-separated layer widths >= 1" in capsys.readouterr().err


def test_imitation_then_fine_tuning(tmp_path):
    """Behaviour cloning of the MPC filter (1 episode, one DAgger round) gives a loadable
    PPO policy whose imitation loss falls; PPO fine-tunes from it."""
    from train.imitation import collect, main as bc_main
    X, Y, meta = collect(1, seed=3, workers=1)
    assert X.shape[0] == Y.shape[0] > 50 and X.shape[1] == 27 and Y.shape[1] == 3
    out = tmp_path / "bc"
    assert bc_main(["--episodes", "1", "--workers", "1", "--epochs", "30", "--seed", "3",
                    "--dagger-iterations", "1", "--out", str(out)]) == 0
    stats = json.loads((out / "train_stats.json").read_text())
    assert stats["loss_last"] < stats["loss_first"]
    assert len(stats["expert_tip_up_scenarios"]) == stats["expert_tip_ups_first_collection"]
    # one DAgger round: the learner's states added to the expert's
    assert [h["iteration"] for h in stats["history"]] == [0, 1]
    assert stats["history"][1]["samples"] > stats["history"][0]["samples"]
    assert (out / "iter0" / "final_model.zip").is_file()
    # one more round on that run (--resume), its learner shielded as deployed: the data
    # aggregated onto the run's, the round numbered after its rounds (seed 3 + 2)
    more = tmp_path / "bc_more"
    assert bc_main(["--episodes", "1", "--workers", "1", "--epochs", "5", "--seed", "3",
                    "--dagger-iterations", "1", "--resume", str(out), "--learner-shield",
                    "--out", str(more)]) == 0
    stats2 = json.loads((more / "train_stats.json").read_text())
    assert [h["iteration"] for h in stats2["history"]] == [0, 1, 2]
    assert stats2["history"][2]["samples"] > stats["samples"]
    assert stats2["resumed_from"] == str(out) and stats2["learner_shield"] is True
    assert (more / "iter2" / "final_model.zip").is_file() and (more / "final_model.zip").is_file()
    env = gym.make(ID, scenario="smoke_uturn", action_mode="residual")
    ctl = SB3Controller(env, out / "final_model.zip", out / "obs_norm.npz")
    obs, info = env.reset(seed=0)
    ctl.reset(seed=0, env_info=info)
    assert env.action_space.contains(ctl.act(obs, info))
    ft = train("ppo", seed=2, n_timesteps=300, out_dir=str(tmp_path / "ft"), init_from=str(out),
               overrides={"n_steps": 128, "batch_size": 64, "n_epochs": 1, "eval_freq": 100000})
    assert (ft / "final_model.zip").is_file()
    assert "init_from" in (ft / "config.yml").read_text()
    # the critic warm-up: with the actor frozen for the whole run, the actor (policy net,
    # action head, log std set by init_log_std) comes out exactly as loaded; the critic learns
    import torch
    from stable_baselines3 import PPO
    frozen = train("ppo", seed=2, n_timesteps=300, out_dir=str(tmp_path / "frozen"),
                   init_from=str(out), critic_warmup_steps=10_000, init_log_std=-3.0,
                   overrides={"n_steps": 128, "batch_size": 64, "n_epochs": 2,
                              "eval_freq": 100000})
    before = PPO.load(out / "final_model.zip", device="cpu").policy
    after = PPO.load(frozen / "final_model.zip", device="cpu").policy
    for name in ("mlp_extractor.policy_net", "action_net"):
        for p0, p1 in zip(before.get_submodule(name).parameters(),
                          after.get_submodule(name).parameters()):
            assert torch.equal(p0, p1)
    assert torch.all(after.log_std == -3.0)
    assert not all(torch.equal(p0, p1) for p0, p1 in zip(before.value_net.parameters(),
                                                         after.value_net.parameters()))
    with pytest.raises(ValueError, match="init_log_std"):
        train("ppo", n_timesteps=10, out_dir=str(tmp_path / "x"), init_log_std=-3.0)


@pytest.mark.skipif(not shipped_policy_path("ppo").is_file(), reason="no shipped policy")
def test_evaluation_of_the_shipped_policy_with_a_fixed_seed_is_reproducible():
    """The benchmark's episode of the shipped policy, run twice with seed 1000 on an
    accident scenario: the same row (all but the wall-clock columns)."""
    from rollover_gym.bench import Job, run_job
    job = Job("ppo", "accident", "acc_road_90deg_25kmh_full", 1000)
    a, b = run_job(job), run_job(job)
    assert a["error"] == "" and b["error"] == ""
    timing = {"step_ms_p50", "step_ms_p95", "step_ms_max"}
    for k in a:
        if k not in timing:
            assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), k     # NaN == NaN


def test_rl_zoo3_trains_from_the_shipped_yaml(tmp_path):
    """rl-zoo3 conventions (issue 18.4): its trainer reads train/hyperparams/ppo.yml as it
    is (wrappers, the Lagrangian callback, env kwargs) with the namespaced env id, and runs
    one short PPO update; `python -m train.train` reads the same file."""
    pytest.importorskip("rl_zoo3")
    import subprocess
    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env",
           "rollover_gym:SprayerRollover-v0", "--gym-packages", "rollover_gym", "--conf-file",
           str(root / "train" / "hyperparams" / "ppo.yml"), "-n", "1024", "--eval-freq", "-1",
           "--save-freq", "-1", "-params", "n_steps:64", "batch_size:64", "n_envs:1",
           "-f", str(tmp_path), "--seed", "0", "--device", "cpu"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=root)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert "rollover_gym.wrappers.LagrangianCostWrapper" in r.stdout
    assert list(tmp_path.glob("ppo/*/*.zip")), r.stdout[-2000:]
    hp = load_hyperparams("ppo", "rollover_gym:SprayerRollover-v0")
    assert hp["lagrangian"]["init"] == 2.0 and "env_wrapper" not in hp
    with pytest.raises(ValueError, match="env_wrapper"):
        from train.train import from_rl_zoo
        from_rl_zoo({"env_wrapper": ["my.Wrapper"]})


def test_train_optimize_is_rl_zoo3s_search_on_the_shipped_yaml():
    """`python -m train.train --optimize` (issue 18.5) hands the search to rl-zoo3's Optuna
    integration: its own parser accepts the command line, the file is the shipped YAML."""
    pytest.importorskip("rl_zoo3")
    import argparse

    from train.optimize import optimize_argv
    ns = argparse.Namespace(algo="sac", n_trials=3, n_evaluations=2, n_timesteps=10_000, seed=1,
                            out=None, storage="sqlite:///x.db", study_name="s", env_kwargs=[])
    argv = optimize_argv(ns)
    conf = Path(argv[argv.index("--conf-file") + 1])
    assert conf.is_file() and conf.name == "sac.yml"
    assert argv[argv.index("--env") + 1] == "rollover_gym:SprayerRollover-v0"
    assert "-optimize" in argv and argv[argv.index("--storage") + 1] == "sqlite:///x.db"
    with pytest.raises(argparse.ArgumentTypeError, match="--n-trials"):
        optimize_argv(argparse.Namespace(**{**vars(ns), "n_trials": 0}))
    with pytest.raises(argparse.ArgumentTypeError, match=">= 4096"):     # not a 10-min stall
        optimize_argv(argparse.Namespace(**{**vars(ns), "n_timesteps": 64}))


@pytest.mark.slow
def test_train_optimize_runs_one_trial(tmp_path):
    """End to end (slow). rl-zoo3 evaluates every n_timesteps / n_evaluations / n_envs steps
    and samples n_steps up to 2048: with a small -n it evaluates dozens of times inside one
    rollout (64 steps took > 10 min), so -n is one full rollout of the largest n_steps."""
    pytest.importorskip("rl_zoo3")
    import subprocess
    root = Path(__file__).resolve().parents[1]
    db = f"sqlite:///{tmp_path / 'opt.db'}"
    r = subprocess.run([sys.executable, "-m", "train.train", "--optimize", "--n-trials", "1",
                        "--n-evaluations", "1", "--n-timesteps", "4096", "--out", str(tmp_path),
                        "--storage", db, "--study-name", "t"], capture_output=True, text=True,
                       timeout=3000, cwd=root)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    import optuna
    assert len(optuna.load_study(study_name="t", storage=db).trials) == 1


def test_batched_subproc_vec_env_matches_dummy_vec_env_across_an_episode_end():
    """Issue 15.4: SB3's VecEnv on the batched workers (3 envs, 2 workers) gives what
    DummyVecEnv gives, bit for bit: observations, rewards, dones, the terminal
    observation and TimeLimit.truncated of the env that ends, Monitor's episode entry."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.batched_vec_env import BatchedSubprocVecEnv

    def make():
        return Monitor(gym.make(rollover_gym.ENV_ID, scenario="smoke_static",
                                action_mode="residual"))

    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.3, 0.3, (105, 3, 3)).astype(np.float32)
    traces = []
    for venv in (BatchedSubprocVecEnv([make] * 3, num_workers=2, info_keys=("cost",)),
                 DummyVecEnv([make] * 3)):
        venv.seed(7)
        out = [venv.reset()]
        for a in actions:
            obs, rew, done, infos = venv.step(a)
            ends = [(i["terminal_observation"], i["TimeLimit.truncated"], i["episode"]["r"])
                    for i in infos if "terminal_observation" in i]
            out.append((obs, rew, done, ends, [i["cost"] for i in infos]))
        assert venv.env_is_wrapped(Monitor) == [True] * 3
        assert venv.get_attr("scenario")[2].name == "smoke_static"
        venv.close()
        traces.append(out)
    fast, ref = traces
    assert any(len(step[3]) for step in ref[1:]), "no episode ended"
    assert _same(fast, ref)


def _same(x, y) -> bool:
    """Bit-for-bit equality of nested lists/tuples of arrays and scalars."""
    if isinstance(x, (list, tuple)):
        return len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y))
    return np.array_equal(x, y)


@pytest.mark.skipif(not shipped_policy_path("ppo").is_file(), reason="no shipped policy")
def test_the_shield_on_the_speed_profile_keeps_a_lane_change_on_the_tramline():
    """Closed loop, ``gen_acc_s3_001`` (a tuning seed: a lane change of R 6 m arcs at
    22.5 km/h). Decision 76's shield (the steady turn at the worst curvature ahead and the
    estimator's prediction, ``ppo(profile_decel=0,prediction_feedback=true)``) slowed the
    policy to ~3.5 m/s, where the driver's rate-limited pure pursuit overshoots: 2.55 m off
    (2026-12-24, v4; v6 1.05 m, 2026-12-25). The default shield (decision 77: the MPC's speed profile, which sees that
    the steering cannot follow the 3 m arcs at speed) keeps it within the 1 m tramline
    (v4 0.58 m, 17.4 s; v6 with the roughness term doubled 19.3 s, |LTR| 0.45), no event,
    max |LTR| <= 0.6."""
    from rollover_gym.bench.runner import Job, run_job
    new = run_job(Job("ppo", "generated:accident:1:3", "gen_acc_s3_001", 0))
    old = run_job(Job("ppo(profile_decel=0,prediction_feedback=true)", "generated:accident:1:3",
                      "gen_acc_s3_001", 0))
    assert not new.get("error") and not old.get("error")
    assert new["safe_completion"] and new["max_path_error_m"] <= 1.0
    assert new["max_abs_ltr_la_true"] <= 0.6 and new["completion_time_s"] <= 20.0
    assert not new["tip_up"] and not new["boom_strike"] and new["min_boom_clearance_m"] > 0.0
    assert old["max_path_error_m"] > 1.0 and not old["safe_completion"]
