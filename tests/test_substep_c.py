"""The compiled physics step (rollover_gym/sim/_substep.c) against the Python reference.

The kernel mirrors the Python methods operation for operation and is built without
floating-point contraction, so the same episode must come out bit for bit: every
physics-step LTR, wheel load, lift, tyre deflection, joint position and the chassis
state, on configurations that between them take every branch of the kernel (field waves
and features, facet normals, patches, each slant mode, slosh free/held/open, parking,
braking and reverse, the lateral push, sensor noise, spraying, another physics rate).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym
from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.sim import SensorConfig
from rollover_gym.sim.compiled import compiled_available
from rollover_gym.sim.truth import SimulationDivergedError

pytestmark = pytest.mark.skipif(not compiled_available(),
                                reason="the C extension is not built (no compiler)")

FIELD = TerrainConfig(kind="field", surface="natural_soil", cross_slope_pct=8.0,
                      bump_amplitude_m=0.06, bump_wavelength_m=6.0, size_m=120.0, seed=3)
FEATURES = [dict(kind="bump", x_m=6.0, y_m=0.0, height_m=0.15, length_m=1.5, width_m=3.0),
            dict(kind="ridge", x_m=14.0, y_m=0.0, height_m=0.1, width_m=2.0, heading_deg=80.0)]
PATCHES = [dict(surface="wet_grass", x_m=10.0, y_m=0.0, length_m=6.0, width_m=20.0)]

CASES = {
    "field_active_full": SimConfig(terrain=FIELD, x_m=-40.0, boom_height_m=1.5, settle_s=0.5),
    "plane_passive_half": SimConfig(terrain=TerrainConfig(kind="plane", surface="asphalt",
                                                          cross_slope_pct=15.0),
                                    boom_levelling="passive", tank_fill=0.5, settle_s=0.6),
    "folded_locked_empty": SimConfig(terrain=TerrainConfig(kind="plane", slope_pct=10.0),
                                     boom_folded=True, tank_fill=0.0, settle_s=0.4),
    "features_patches_open_tank": SimConfig(
        terrain=TerrainConfig(kind="field", size_m=80.0, cross_slope_pct=5.0,
                              features=FEATURES, patches=PATCHES),
        x_m=-5.0, tank_model="open", tank_fill=0.7, settle_s=0.5),
    "noise_spraying_120hz": SimConfig(terrain=FIELD, x_m=-40.0, sim_hz=120, ctrl_hz=20,
                                      sensors=SensorConfig(noise=True), tank_fill=0.3,
                                      spray_rate_l_per_ha=400.0, settle_s=0.37),
    "no_slosh_settle_uneven": SimConfig(terrain=TerrainConfig(kind="plane",
                                                              cross_slope_pct=25.0),
                                        slosh=False, settle_s=0.1 + 1.0 / 240),
}


def _commands(n: int):
    """Accelerate, weave, move the boom, brake to a stop and park, reverse a little."""
    for i in range(n):
        t = i / 20.0
        if t < 4.0:
            yield Command(3.5, 0.35 * math.sin(1.3 * t), 1.0 + 0.6 * math.sin(0.8 * t))
        elif t < 6.0:
            yield Command(0.0, -0.2, 0.8)
        elif t < 7.0:
            yield Command(-1.0, 0.1, 1.2)
        else:
            yield Command(0.0, 0.0, 1.2)


def _episode(compiled: bool, cfg: SimConfig, steps: int, push_at=None) -> np.ndarray:
    sim = SprayerSim.__new__(SprayerSim)
    sim.compiled_substep = compiled
    SprayerSim.__init__(sim, cfg, seed=7)
    assert (sim._kernel is not None) == compiled
    rows = []
    for i, cmd in enumerate(_commands(steps)):
        if push_at is not None:
            sim.lateral_force_n = 30e3 if push_at[0] <= i < push_at[1] else 0.0
        tr = sim.step(cmd)
        origin, R, v, w = sim.base_state
        rows.append(np.concatenate([
            sim.substep_ltr_la, sim.substep_ltr_lo, tr.wheel_loads_n, tr.wheel_lift_m,
            sim._ex, sim._ey, sim._spring_q, np.ravel(sim._contact_pts), origin, R.ravel(),
            v, w, sim.axle_acc_world, tr.boom_tip_clearance_m,
            [sim.steer_rad, sim.boom_height_m, sim.drive_ref_mps, sim._wheel_speed_mps,
             sim._drive_int, sim.t_s, sim._slant_anchor, sim._slant_anchor_rate,
             sim._boom_roll_ref, sim.tank_fill, float(sim._sub_i), float(sim._level_count)],
            sim._steer_targets, sim._boom_reading]))
    sim.close()
    return np.array(rows)


@pytest.mark.parametrize("name", sorted(CASES))
def test_compiled_step_is_bit_identical_to_python(name):
    cfg = CASES[name]
    steps = 170 if name != "field_active_full" else 200
    ref = _episode(False, cfg, steps)
    out = _episode(True, cfg, steps)
    assert np.all(np.isfinite(ref[:, :8]))
    assert np.array_equal(ref, out, equal_nan=True), (
        f"{name}: first difference at step {np.argwhere(ref != out)[0]}")


def test_compiled_features_and_patches_equal_the_numpy_reference(monkeypatch):
    """The kernel evaluates the features (contact normals) and the patches (tyre
    coefficients) in C; the Python reference with the numpy features gives the same
    episode bit for bit."""
    from rollover_gym.sim import features
    cfg = CASES["features_patches_open_tank"]
    out = _episode(True, cfg, 170)
    monkeypatch.setattr(features, "_features_at_c", None)
    ref = _episode(False, cfg, 170)
    assert np.array_equal(ref, out, equal_nan=True), (
        f"first difference at step {np.argwhere(ref != out)[0]}")


def test_compiled_step_with_a_lateral_push():
    """The disturbance's push (a Python call from the kernel) in the middle of a weave."""
    cfg = CASES["plane_passive_half"]
    assert np.array_equal(_episode(False, cfg, 100, (30, 45)), _episode(True, cfg, 100, (30, 45)))


def test_compiled_env_episode_is_bit_identical(monkeypatch):
    """A whole env episode (driver, sensors, estimator, observation) through both paths."""
    def run(compiled: bool):
        monkeypatch.setattr(SprayerSim, "compiled_substep", compiled)
        env = gym.make(rollover_gym.ENV_ID, scenario="acc_slalom_23kmh_full_high",
                       action_mode="residual")
        obs, _ = env.reset(seed=3)
        assert (env.unwrapped.sim._kernel is not None) == compiled
        trace = [obs.astype(np.float64)]
        for _ in range(120):
            obs, reward, term, trunc, info = env.step(np.zeros(3, np.float32))
            # float64 throughout (np.r_ would cast the info floats down to the obs' float32)
            trace.append(np.array([*obs.astype(np.float64), reward, info["cost"],
                                   info["ltr_la_true"], info["ltr_lo_true"]]))
            if term or trunc:
                break
        env.close()
        return np.concatenate([np.ravel(x) for x in trace])
    assert np.array_equal(run(False), run(True))


def test_non_finite_tyre_force_raises_the_same_error_in_both():
    """A NaN reaching the tyres (here through the lateral push) is a SimulationDivergedError
    with the Python path's message, not a crash."""
    messages = []
    for compiled in (False, True):
        sim = SprayerSim.__new__(SprayerSim)
        sim.compiled_substep = compiled
        SprayerSim.__init__(sim, SimConfig(settle_s=0.1), seed=0)
        sim.step(Command(1.0, 0.0, 1.0))
        sim.lateral_force_n = float("nan")
        with pytest.raises(SimulationDivergedError) as err:
            for _ in range(3):
                sim.step(Command(1.0, 0.0, 1.0))
        messages.append(str(err.value))
        sim.close()
    assert messages[0] == messages[1]


def test_kernel_rejects_bad_constants():
    sim = SprayerSim(SimConfig(settle_s=0.0), seed=0)
    k = sim._kernel
    constants = sim._tyre_constants()
    del constants["kt"]
    with pytest.raises(KeyError, match="'kt'"):
        k.configure_tyres(constants)
    constants = sim._spring_constants()
    constants["preload"] = [1.0, 2.0]
    with pytest.raises(ValueError, match="'preload' needs 4 values"):
        k.configure_springs(constants)
    with pytest.raises(TypeError, match="takes 6 arguments"):
        k.run(sim, 1.0, 0.0)
    sim.close()
