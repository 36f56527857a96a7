"""Disturbances (issue 16.5): a steering offset and a lateral force on a schedule by time
or path position, checked by name; the force's load transfer against the closed form."""

import gymnasium as gym
import numpy as np
import pytest
import yaml

import rollover_gym
from controllers import DriverOnly, run_episode
from rollover_gym.scenarios import ScenarioError, load
from rollover_gym.sim.disturbances import Disturbance, disturbance_inputs


def _straight(tmp_path, disturbances, name="straight_push", length_m=70.0):
    data = yaml.safe_load(open(load("smoke_uturn").source))
    data.update(name=name, path=[{"straight": length_m}], speed_kmh=10.0, noise=False,
                duration_s=40.0)
    if disturbances is not None:
        data["disturbances"] = disturbances
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _trace(path):
    """The driver's episode, and the machine's total mass [kg] and chassis CoM height [m]
    (the plane is at z = 0) at its end."""
    env = gym.make(rollover_gym.ENV_ID, scenario=str(path))
    trace = run_episode(env, DriverOnly(env), seed=0)
    sim = env.unwrapped.sim
    p = sim._client
    mass = sum(p.getDynamicsInfo(sim.robot, j)[0] for j in range(-1, p.getNumJoints(sim.robot)))
    machine = {"mass_kg": mass, "h_m": p.getBasePositionAndOrientation(sim.robot)[0][2],
               "track_m": sim.mp.track_m}
    env.close()
    return trace, machine


def _window(trace, s0, s1):
    return [t for t in trace if s0 <= t["progress_m"] < s1]


def test_windows_by_time_and_by_path_position():
    by_t = Disturbance("steer_offset", 0.1, start_s=2.0, duration_s=1.0)
    by_s = Disturbance("lateral_force", 5e3, s_m=10.0, length_m=5.0)
    assert [by_t.active(t, 0.0) for t in (1.9, 2.0, 2.9, 3.0)] == [False, True, True, False]
    assert [by_s.active(0.0, s) for s in (9.9, 10.0, 14.9, 15.0)] == [False, True, True, False]
    assert disturbance_inputs((by_t, by_s), 2.5, 12.0) == (0.1, 5e3)
    assert disturbance_inputs((by_t, by_s, by_t), 2.5, 0.0) == (pytest.approx(0.2), 0.0)


def test_a_lateral_force_transfers_load_as_the_closed_form_says(tmp_path):
    """Straight on asphalt at 10 km/h, 10 kN to the left at the chassis' centre of mass
    over 30 m: the driver holds the line, so the tyres carry the force at the ground and
    the roll moment F h_F changes LTR_La by 2 F h_F / (m g T) (rigid machine). Tolerance
    25 %: the machine rolls under the moment (~1-2 deg here), which moves the whole CoG
    sideways and adds to the transfer, and the unsprung wheels take part of the force at
    their own height."""
    force = 1e4
    trace, sim = _trace(_straight(tmp_path, [{"kind": "lateral_force", "value": force,
                                              "s_m": 15.0, "length_m": 35.0}]))
    base, _ = _trace(_straight(tmp_path, None, name="straight_calm"))
    before = np.mean([t["ltr_la_true"] for t in _window(base, 35.0, 50.0)])
    during = np.mean([t["ltr_la_true"] for t in _window(trace, 35.0, 50.0)])
    expected = 2 * force * sim["h_m"] / (sim["mass_kg"] * 9.81 * sim["track_m"])
    print(f"LTR_La {before:+.4f} -> {during:+.4f}, closed form {expected:.4f}")
    assert abs(during - before) == pytest.approx(expected, rel=0.25)
    # the same force to the right transfers the same load the other way
    right, _ = _trace(_straight(tmp_path, [{"kind": "lateral_force", "value": -force,
                                            "s_m": 15.0, "length_m": 35.0}], name="push_r"))
    during_r = np.mean([t["ltr_la_true"] for t in _window(right, 35.0, 50.0)])
    assert np.sign(during_r - before) == -np.sign(during - before)
    assert abs(during_r - before) == pytest.approx(abs(during - before), rel=0.1)
    # after the stretch the push is gone
    after = np.mean([t["ltr_la_true"] for t in _window(trace, 60.0, 68.0)])
    assert after == pytest.approx(before, abs=0.02)


def test_a_steering_pull_moves_the_machine_off_the_line_and_the_driver_brings_it_back(
        tmp_path):
    trace, _ = _trace(_straight(tmp_path, [{"kind": "steer_offset", "value": 0.15,
                                            "start_s": 4.0, "duration_s": 1.0}]))
    calm, _ = _trace(_straight(tmp_path, None, name="calm"))
    ey = lambda tr: np.array([t["y_m"] for t in tr])            # noqa: E731 - path on y = 0
    assert np.abs(ey(calm)).max() < 0.05
    pulled = ey(trace)
    assert pulled.max() > 0.15                                  # + left: off to the left
    assert abs(pulled[-1]) < 0.1                                # and back on the line
    # the steering reached the offset beyond what the driver asked
    during = [t for t in trace if 4.5 <= t["t_s"] < 5.0]
    assert max(t["steer_rad"] for t in during) > 0.1


@pytest.mark.parametrize("item,needle", [
    ({"kind": "gust", "value": 1.0, "start_s": 0, "duration_s": 1}, "kind = 'gust' is unknown"),
    ({"kind": "steer_offset", "value": 0.1, "start_s": 0, "duration_s": 1, "s_m": 3,
      "length_m": 2}, "not both"),
    ({"kind": "steer_offset", "value": 0.1}, "not both and not neither"),
    ({"kind": "steer_offset", "value": 0.1, "s_m": 3}, "length_m is missing"),
    ({"kind": "steer_offset", "value": 0.9, "start_s": 0, "duration_s": 1}, r"value = 0.9 is outside the allowed range \[-0.6, 0.6\]"),
    ({"kind": "lateral_force", "value": 1e3, "start_s": 0, "duration_s": 0},
     r"duration_s = 0 is outside the allowed range \(0, inf\]"),
    ({"kind": "lateral_force", "value": 1e3, "start_s": 0, "duration_s": 1, "at": 2},
     r"unknown key\(s\) \['at'\]"),
    ({"value": 1e3, "start_s": 0, "duration_s": 1}, "kind is missing"),
])
def test_a_malformed_disturbance_names_the_field(tmp_path, item, needle):
    with pytest.raises(ScenarioError, match=r"disturbances\[0\].*" + needle):
        load(_straight(tmp_path, [item]))
    with pytest.raises(ScenarioError, match="disturbances: must be a list"):
        load(_straight(tmp_path, {"kind": "steer_offset"}, name="not_a_list"))


def test_the_generator_adds_disturbances_on_their_own_stream():
    """A share of the generated accidents carries a disturbance; the rest of each scenario
    is drawn as without it (its own random stream), and a name still rebuilds it."""
    from rollover_gym.scenarios import generate as G
    dicts = [G.scenario_dict(1000, i) for i in range(60)]
    with_d = [d for d in dicts if "disturbances" in d]
    assert 0.15 * 60 <= len(with_d) <= 0.45 * 60
    assert {d["disturbances"][0]["kind"] for d in with_d} == {"steer_offset", "lateral_force"}
    for d in with_d[:3]:
        sc = G.generated(d["name"])
        assert sc.disturbances and sc.disturbances[0].s_m is not None
        assert G.scenario_dict(1000, int(d["name"].rsplit("_", 1)[1])) == d
    old_share = G.DISTURBANCE_SHARE
    try:
        G.DISTURBANCE_SHARE = 0.0
        plain = [G.scenario_dict(1000, i) for i in range(60)]
    finally:
        G.DISTURBANCE_SHARE = old_share
    for a, b in zip(dicts, plain):
        a = {k: v for k, v in a.items() if k not in ("disturbances", "danger")}
        assert a == {k: v for k, v in b.items() if k != "danger"}
