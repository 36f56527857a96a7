"""The generated held-out accident distribution (issue 16.3)."""

import subprocess
import sys

import numpy as np
import pytest

from rollover_gym.scenarios import ScenarioError, list_scenarios, load
from rollover_gym.scenarios.generate import (FAMILIES, HELD_OUT_SEED_MIN, family_of,
                                             scenario_dict, scenario_name)


def test_a_generated_name_is_its_own_recipe_in_any_process():
    """Deterministic: the same name gives the same scenario here and in a fresh process."""
    names = list_scenarios("generated:accident:20:1000")
    assert names[0] == "gen_acc_s1000_000" and len(names) == 20 == len(set(names))
    a = load(names[7])
    assert a == load(names[7]) and a.name == names[7] and a.suite == "accident"
    code = ("from rollover_gym.scenarios import load; import sys; "
            "sys.stdout.write(repr(load('gen_acc_s1000_007')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out == repr(a)
    assert scenario_dict(1000, 7) != scenario_dict(1001, 7)           # the seed matters


def test_generated_accidents_cover_the_families_and_stay_disjoint():
    """Every family is drawn; every draw parses (on the field, radius >= the machine's);
    terrain seeds and names never those of the training distribution or the suites."""
    from train.distribution import TRAIN_TERRAIN_SEEDS
    shipped = set(list_scenarios())
    fams, seeds = set(), set()
    for i in range(100):
        d = scenario_dict(1000, i)
        sc = load(scenario_name(1000, i))
        fams.add(family_of(d))
        assert sc.danger and sc.mechanism and sc.name not in shipped
        assert not sc.name.startswith("train_")
        if sc.terrain.kind == "field":
            seeds.add(sc.terrain.seed)
    assert fams == set(FAMILIES)
    assert seeds and all(2000 <= s < 3000 for s in seeds)
    assert not seeds & set(TRAIN_TERRAIN_SEEDS) and min(seeds) > 100


def test_generated_suite_errors_and_the_cli(tmp_path, capsys):
    from rollover_gym.cli import main
    for bad in ("generated:accident:0:1000", "generated:campaign:5:1", "generated:accident"):
        with pytest.raises(ScenarioError):
            list_scenarios(bad)
    assert main(["scenarios", "generate", "--n", "3", "--seed", "1000", "--out",
                 str(tmp_path)]) == 0
    printed = [w for w in capsys.readouterr().out.split() if w.startswith("gen_acc_")]
    assert printed == list_scenarios("generated:accident:3:1000")
    written = sorted(p.stem for p in tmp_path.glob("*.yaml"))
    assert written == list_scenarios("generated:accident:3:1000")
    import dataclasses
    from_file = load(str(tmp_path / "gen_acc_s1000_001.yaml"))
    assert dataclasses.replace(from_file, source="") == \
        dataclasses.replace(load("gen_acc_s1000_001"), source="")   # only where it came from
    assert main(["scenarios", "generate", "--n", "0"]) == 2
    # tuning refuses the held-out seeds (>= 1000), evaluation takes them
    assert main(["tune-mpc", "--suite", f"generated:accident:2:{HELD_OUT_SEED_MIN}"]) == 2
    assert "held out" in capsys.readouterr().err
    assert main(["bench", "--suite", "generated:accident:0:1", "--out", str(tmp_path / "b")]) == 2


def test_the_bench_runs_a_generated_suite(tmp_path):
    """One closed-loop episode of a generated accident through the bench's job path."""
    from rollover_gym.bench import make_jobs, run_job
    jobs = make_jobs(["generated:accident:2:1000"], ["driver"], [0])
    assert [j.scenario for j in jobs] == ["gen_acc_s1000_000", "gen_acc_s1000_001"]
    row = run_job(jobs[0])
    assert row["error"] == "" and row["suite"] == "generated:accident:2:1000"
    assert np.isfinite(row["max_abs_ltr_la_true"]) and row["episode_time_s"] > 5


def test_a_third_of_the_field_accidents_get_a_terrain_feature_on_their_own_stream(
        monkeypatch):
    """Wet strips, inclines and single bumps (issue 16.5) on ~30 % of the field families
    (binomial: 10-50 % of ~70 field draws), none on the road; every kind drawn, every draw
    loads, no wet strip on a wet field; the rest of each scenario is what it is with the
    share at 0 (their own random stream)."""
    from rollover_gym.scenarios import generate as G
    with_extra, kinds, n_field = {}, set(), 0
    for i in range(100):
        d = scenario_dict(1000, i)
        t = d["terrain"]
        n_field += t["kind"] == "field"
        extra = [("patch", p["surface"]) for p in t.get("patches", [])] + \
            [(f["kind"], None) for f in t.get("features", [])]
        if extra:
            assert t["kind"] == "field" and len(extra) == 1
            assert not (extra[0][0] == "patch" and t["surface"] == "wet_grass")
            kinds.add(extra[0][0])
            with_extra[i] = d
            load(d["name"])
    assert kinds == {"patch", "incline", "bump"}
    assert 0.1 * n_field <= len(with_extra) <= 0.5 * n_field
    monkeypatch.setattr(G, "TERRAIN_EXTRA_SHARE", 0.0)
    for i, d in with_extra.items():
        plain = scenario_dict(1000, i)
        assert "patches" not in plain["terrain"] and "features" not in plain["terrain"]
        d = dict(d, terrain={k: v for k, v in d["terrain"].items()
                             if k not in ("patches", "features")},
                 danger=d["danger"].split("; ")[0])
        plain["danger"] = plain["danger"].split("; ")[0]
        assert d == plain


def test_a_start_the_machine_cannot_stand_at_is_redrawn():
    """Every generated start is one the machine stands at: static |LTR_La| at rest on the
    ground plane under its wheels <= START_LTR_MAX (0.6) by the estimator's model. The first
    draws of gen_acc_s101_008 (0.76: it rolled over in its settle) and gen_acc_s1000_007
    (0.74: every preventer tipped up) are redrawn under their names, on their own stream;
    every other held-out scenario of generated:accident:50:1000 is its first draw."""
    from rollover_gym.scenarios import generate as G
    for seed, index in ((101, 8), (1000, 7)):
        first = G._draw(np.random.default_rng([G.GENERATOR_TAG, seed, index]), seed, index)
        assert G.start_ltr_at_rest(first) > 0.7
        d = scenario_dict(seed, index)
        assert d["name"] == first["name"] and d != first
        assert G.start_ltr_at_rest(d) <= G.START_LTR_MAX
        assert d == G._draw(np.random.default_rng([G.GENERATOR_TAG, seed, index, 1]),
                            seed, index) or G.start_ltr_at_rest(
            G._draw(np.random.default_rng([G.GENERATOR_TAG, seed, index, 1]), seed, index)
        ) > G.START_LTR_MAX
    for i in range(50):
        d = scenario_dict(1000, i)
        assert G.start_ltr_at_rest(d) <= G.START_LTR_MAX
        if i != 7:
            assert d == G._draw(np.random.default_rng([G.GENERATOR_TAG, 1000, i]), 1000, i)
