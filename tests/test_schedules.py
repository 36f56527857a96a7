"""Boom schedules by path position (issue 16.5): a slower machine raises the boom where a
faster one did, not earlier along the path; the MPC previews it along the path; the file
format is checked by name; the generator's boom-raised-in-the-turn family uses it."""

import gymnasium as gym
import numpy as np
import pytest
import yaml

import rollover_gym
from rollover_gym.scenarios import ScenarioError, load


def make(**kw):
    return gym.make(rollover_gym.ENV_ID, **kw)


def _scenario_file(tmp_path, schedule, name="pos_boom"):
    data = yaml.safe_load(open(load("smoke_uturn").source))
    data["name"] = name
    data["boom"] = {"schedule": schedule}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


BY_POSITION = [{"s_m": 0.0, "height_m": 1.0}, {"s_m": 10.0, "height_m": 1.0},
               {"s_m": 20.0, "height_m": 2.5}]


def test_a_schedule_by_position_is_read_at_the_path_position(tmp_path):
    sc = load(_scenario_file(tmp_path, BY_POSITION))
    assert sc.boom_by == "position"
    assert sc.boom_at(t_s=100.0, s_m=5.0) == pytest.approx(1.0)
    assert sc.boom_at(t_s=0.0, s_m=15.0) == pytest.approx(1.75)
    assert sc.boom_at(t_s=0.0, s_m=30.0) == pytest.approx(2.5)
    by_time = load(_scenario_file(tmp_path, [{"t_s": 0.0, "height_m": 1.0},
                                             {"t_s": 10.0, "height_m": 2.0}], "t_boom"))
    assert by_time.boom_by == "time"
    assert by_time.boom_at(t_s=5.0, s_m=100.0) == pytest.approx(1.5)


def _boom_command_where(env, speed_scale, s_marks):
    """Drive with the driver's speed scaled (residual action) and return the driver's
    boom command (m) when the progress first passes each mark."""
    obs, info = env.reset(seed=0)
    acts = env.unwrapped.actions
    out = {}
    while len(out) < len(s_marks):
        drv = np.asarray(info["driver_action"], dtype=float)
        v = acts.speed_mps(drv[0]) * speed_scale
        a = np.array([acts.from_units(v, 0.0, 0.0)[0] - drv[0], 0.0, 0.0], np.float32)
        obs, _, term, trunc, info = env.step(a)
        for s in s_marks:
            if s not in out and info["progress_m"] >= s:
                out[s] = acts.boom_height_m(float(info["driver_action"][2]))
        assert not (term or trunc)
    return out


def test_a_slower_machine_raises_the_boom_at_the_same_place(tmp_path):
    path = _scenario_file(tmp_path, BY_POSITION)
    env = make(scenario=str(path), action_mode="residual")
    fast = _boom_command_where(env, 1.0, (8.0, 15.0, 21.0))
    slow = _boom_command_where(env, 0.5, (8.0, 15.0, 21.0))
    env.close()
    for s, h in fast.items():           # the same heights at the same places (within the
        assert slow[s] == pytest.approx(h, abs=0.1)   # 20 Hz step's drive: <= 0.15 m/step)
    assert fast[8.0] == pytest.approx(1.0) and fast[21.0] == pytest.approx(2.5)


def test_the_boom_preview_follows_the_path_for_a_position_schedule(tmp_path):
    env = make(scenario=str(_scenario_file(tmp_path, BY_POSITION)))
    env.reset(seed=0)
    u = env.unwrapped
    plan = u.boom_preview([0.0, 1.0, 2.0], ahead_m=[0.0, 12.0, 25.0])
    assert plan == pytest.approx([1.0, u.scenario.boom_at(0, u._s + 12.0), 2.5])
    env.close()


@pytest.mark.parametrize("schedule,needle", [
    ([{"s_m": 0.0, "height_m": 1.0}, {"t_s": 3.0, "height_m": 2.0}], r"boom.schedule\[1\]: "
     "mixes t_s and s_m"),
    ([{"s_m": 0.0, "height_m": 1.0}, {"s_m": 0.0, "height_m": 2.0}], "s_m must increase"),
    ([{"s_m": -1.0, "height_m": 1.0}], r"boom.schedule\[0\].s_m"),
    ([{"s_m": 0.0, "t_s": 1.0, "height_m": 1.0}], r"boom.schedule\[0\]: mixes"),
])
def test_a_malformed_position_schedule_names_the_field(tmp_path, schedule, needle):
    p = _scenario_file(tmp_path, schedule)
    with pytest.raises(ScenarioError, match=needle):
        load(p)


def test_the_generators_boom_raise_is_by_position():
    from rollover_gym.scenarios.generate import family_of, generated, scenario_dict
    dicts = [scenario_dict(1000, k) for k in range(40)]
    raised = [d for d in dicts if family_of(d) == "boom_moves_mid_turn"]
    assert raised, "no boom_moves_mid_turn among 40 generated accidents"
    for d in raised:
        assert all("s_m" in p and "t_s" not in p for p in d["boom"]["schedule"])
        assert generated(d["name"]).boom_by == "position"


def test_the_speed_schedules_scalar_lookup_equals_the_array_lookup(tmp_path):
    """``Scenario.speed_at`` on a float (the env's per-step call, by ``bisect``) gives what
    its array lookup (``searchsorted``, side="right") gives: at every step point, between
    them, before the path's start, beyond its end and at NaN / inf, on every shipped
    scenario of the campaign and the accidents, on generated ones and on a schedule of
    four steps (the step's own point takes the new speed)."""
    from rollover_gym.scenarios import list_scenarios
    data = yaml.safe_load(open(load("smoke_uturn").source))
    data["name"] = "four_steps"
    data["speed_kmh"] = [{"s_m": 0.0, "speed_kmh": 8.0}, {"s_m": 5.0, "speed_kmh": 12.0},
                         {"s_m": 12.5, "speed_kmh": 4.0}, {"s_m": 20.0, "speed_kmh": 10.0}]
    (tmp_path / "four_steps.yaml").write_text(yaml.safe_dump(data))
    four = load(tmp_path / "four_steps.yaml")
    assert four.speed_at(12.5) == pytest.approx(4.0 / 3.6) and four.speed_at(12.4) == (
        pytest.approx(12.0 / 3.6))
    names = list_scenarios("campaign") + list_scenarios("accident") + [
        "gen_acc_s3_001", "gen_acc_s3_010", "gen_acc_s7_005", four]
    checked = 0
    for name in names:
        sc = load(name)
        length = sc.route().length_m
        steps = [p[0] for p in sc.speed_points]
        probes = list(np.linspace(-5.0, length + 5.0, 97)) + steps + [
            s + 1e-9 for s in steps] + [s - 1e-9 for s in steps] + [np.nan, np.inf, -np.inf]
        table = np.asarray(sc.speed_at(np.asarray(probes, dtype=float)), dtype=float)
        for s, want in zip(probes, table):
            got = sc.speed_at(float(s))
            assert isinstance(got, float) and got == want, (name, s, got, want)
            checked += 1
    assert checked > 5000
