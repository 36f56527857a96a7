"""The compiled prediction rollout (estimator/_rollout.c on the CasADi-generated model steps
of estimator/codegen.py) against the Python loop, its reference: the same numbers, bit for
bit (issue 13: the estimator's speed, >= 20 000 updates/s with the two-hypothesis
prediction)."""

from __future__ import annotations

import dataclasses
import math
import random

import casadi as ca
import pytest

from estimator import codegen, prediction
from estimator.ltr import LTREstimator
from estimator.params import ParamMaps
from rollover_gym.lab.estimator_eval import manoeuvre
from rollover_gym.sim import Command, SprayerSim

MAPS = ParamMaps.load()


def test_the_extension_is_built():
    """An install with a C compiler builds it (pyproject: optional, so a machine without
    one still installs and runs the Python loop); this project's CI has one."""
    assert prediction._compiled is not None


def _stream(name: str, seconds: float):
    m = manoeuvre(name)
    sim = SprayerSim(m.config, seed=0)
    from rollover_gym.envs.driver import PurePursuitDriver
    from rollover_gym.scenarios.route import Path
    drv = PurePursuitDriver(sim.mp, Path(list(m.segments), x0=m.config.x_m, y0=m.config.y_m))
    out = []
    for _ in range(int(seconds * m.config.ctrl_hz)):
        s = sim.read_sensors()
        steer, _ = drv.steer(s["rtk_x_m"], s["rtk_y_m"], s["yaw_rad"], s["speed_mps"])
        sim.step(Command(m.speed_mps, steer, m.boom(sim.t_s) if m.boom else 1.0))
        out.append(sim.read_sensors())
    sim.close()
    return out


@pytest.mark.parametrize("name,inputs", [("boom_moving", "extrapolate"), ("slalom", "hold"),
                                         ("cross_slope", "extrapolate")])
def test_estimates_are_bit_identical_on_a_recorded_stream(name, inputs, monkeypatch):
    """Every field of every estimate, prediction at every update: == between the two."""
    stream = _stream(name, 12.0)
    runs = []
    for compiled in (True, False):
        monkeypatch.setattr(prediction.PredictionMixin, "compiled_rollout", compiled)
        est = LTREstimator(MAPS, boom_folded=False, predict_every=1, inputs=inputs)
        runs.append([dataclasses.astuple(est.update(s)) for s in stream])
    assert runs[0] == runs[1]
    assert max(r[7] for r in runs[0]) > 0.2          # the prediction was exercised


def test_an_env_episode_with_the_route_preview_is_bit_identical(monkeypatch):
    """The env's default (inputs="preview", the route's curvature ahead) on a road
    accident up to its bend: every observation and the warning, ==."""
    from rollover_gym.envs.env import SprayerRolloverEnv
    runs = []
    for compiled in (True, False):
        monkeypatch.setattr(prediction.PredictionMixin, "compiled_rollout", compiled)
        env = SprayerRolloverEnv(scenario="acc_road_90deg_25kmh_full")
        obs, info = env.reset(seed=0)
        rows = []
        for _ in range(200):                             # 10 s: into the bend
            obs, _, term, trunc, info = env.step(info["driver_action"])
            rows.append((obs.tobytes(), env.unwrapped._est.ltr_pred_max,
                         env.unwrapped._est.time_to_limit_s))
            if term or trunc:
                break
        env.close()
        runs.append(rows)
    assert runs[0] == runs[1]
    assert max(r[1] for r in runs[0]) >= 0.8             # it warned


def test_rollouts_are_bit_identical_on_random_states():
    """Random observer states, banks, speeds and schedules (turning bank on and off), the
    limit crossed or not: (max |LTR|, time to the limit) ==."""
    rng = random.Random(7)
    est = LTREstimator(MAPS, boom_folded=False, inputs="preview")
    p = MAPS.at(0.6, False, 0.3)
    crossed = 0
    for _ in range(300):
        est._r_hat, est._beta = rng.uniform(-0.4, 0.4), rng.uniform(-0.1, 0.1)
        est._C = rng.uniform(0.5, 2.0) * 5.0 * p.m * 9.81 / 2.0
        est._phi, est._phi_d = 0.0, 0.0
        est._u_d, est._steer_d = rng.uniform(-1.5, 1.0), rng.uniform(-0.3, 0.3)
        est._curv_ahead = tuple(rng.uniform(-0.15, 0.15) for _ in range(40))
        z = {"speed_mps": rng.uniform(1.0, 9.0), "steer_rad": rng.uniform(-0.5, 0.5)}
        a_r, a_p = rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)
        la0, lo0 = rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)
        mode = rng.choice(prediction.INPUT_MODES)
        out = []
        for compiled in (True, False):
            est.compiled_rollout = compiled
            out.append(est._rollout(z, p, a_r, a_p, la0, lo0, mode, 0.1))
        assert out[0] == out[1], (out, mode)
        crossed += out[0][1] < math.inf
    assert 20 < crossed < 280                            # both branches of the limit


def test_bad_schedules_are_refused_by_name():
    ext = prediction._compiled
    p = MAPS.at(0.6, False, 0.3)
    args = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.8, 0.1, False, 1e5, 1e5, p.m, p.L_f, p.L_r, p.I_x,
            p.I_y, p.I_z, p.H, p.k_r, p.b_r, p.T_l, p.T_r)
    with pytest.raises(TypeError, match="schedule must be a sequence"):
        ext.rollout(3.0, *args)
    with pytest.raises(TypeError):
        ext.rollout([(1.0,)], *args)
    with pytest.raises(ValueError, match="eigenvalue bound is not finite"):
        ext.rollout([(0.0, 0.1)], *args)               # u = 0: 1/u
    assert ext.rollout([], *args) == (0.0, math.inf)


def test_the_generated_code_is_the_one_models_py_gives():
    """_rollout_gen.h is regenerated by `python -m estimator.codegen` whenever models.py
    changes; on the CasADi version that wrote it, the text must match."""
    text = codegen.GENERATED.read_text()
    if f"CasADi {ca.__version__}." not in text.splitlines()[0]:
        pytest.skip(f"the file was generated with another CasADi than {ca.__version__}")
    assert codegen.source() == text, "run `python -m estimator.codegen`"
