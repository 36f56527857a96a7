"""``SimConfig.heightfield = "replace"``: one enveloped heightfield per simulator whose heights
a new field replaces (faster resets for training), the same episode whatever came before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollover_gym.params import ParameterError
from rollover_gym.sim import Command, SimConfig, SprayerSim, TerrainConfig

FIELD_A = TerrainConfig(kind="field", cross_slope_pct=6.0, bump_amplitude_m=0.05, seed=2,
                        size_m=60.0)
FIELD_B = TerrainConfig(kind="field", slope_pct=-4.0, cross_slope_pct=9.0,
                        bump_amplitude_m=0.08, seed=5, size_m=60.0)
ROAD = TerrainConfig(kind="plane", cross_slope_pct=3.0)


def _cfg(terrain: TerrainConfig, heightfield: str = "replace") -> SimConfig:
    return SimConfig(terrain=terrain, settle_s=0.3, heightfield=heightfield)


def _episode(sim: SprayerSim, cfg: SimConfig, seed: int, steps: int = 80) -> np.ndarray:
    sim.reset(cfg, seed=seed)
    return np.array([np.r_[sim.step(Command(3.0, 0.25 * math.sin(0.06 * i), 1.2)).wheel_loads_n,
                           sim.truth().ltr_la, list(sim.read_sensors().values())]
                     for i in range(steps)])


def test_unknown_heightfield_mode_names_the_field_and_the_choices():
    with pytest.raises(ParameterError, match=r"heightfield = 'cached'.*'fresh', 'replace'"):
        SimConfig(heightfield="cached")


def test_replaced_heights_give_the_fresh_worlds_episode_bit_for_bit():
    """Field B after field A and a road (the heights replaced in the kept field world, the
    road in a world of its own) is the episode a new simulator gives on field B."""
    fresh = SprayerSim(_cfg(FIELD_B), seed=0)
    ref = _episode(fresh, _cfg(FIELD_B), 7)
    fresh.close()
    sim = SprayerSim(_cfg(FIELD_A), seed=0)
    _episode(sim, _cfg(FIELD_A), 1, steps=20)
    ground, shape = sim.ground, sim.terrain.shape_id
    _episode(sim, _cfg(ROAD), 2, steps=20)               # a plane: the other world
    got = _episode(sim, _cfg(FIELD_B), 7)
    assert (sim.ground, sim.terrain.shape_id) == (ground, shape)   # heights replaced
    assert sim._reuses == 2          # A kept once, B replaced (the road's world is apart)
    assert np.array_equal(ref, got)
    # and the analytic surface is where the replaced heightfield says (ray at a point)
    hit = sim.client.rayTest((3.0, 2.0, 10.0), (3.0, 2.0, -10.0))[0]
    assert hit[3][2] == pytest.approx(float(sim.terrain.height_m(3.0, 2.0)), abs=0.01)
    sim.close()


def test_replace_is_the_fresh_default_to_the_grounds_float32_rounding():
    """The enveloped heightfield (placed at z = 0, a fixed height range) and the default one
    (at its own mid-height) hold the same float32 heights; what differs is the last bits of
    the ground's geometry (~1e-7 m, x the tyre stiffness ~5e5 N/m: ~0.05 N). Over 2 s on a
    bumpy side slope: the true LTR within 1e-6, the wheel loads within 1 N of ~42 kN
    (measured 2e-8 and 0.006 N)."""
    a = _episode(SprayerSim(_cfg(FIELD_B, "fresh"), seed=0), _cfg(FIELD_B, "fresh"), 3, 40)
    b = _episode(SprayerSim(_cfg(FIELD_B), seed=0), _cfg(FIELD_B), 3, 40)
    assert not np.array_equal(a, b)              # (two builds, not the same one twice)
    np.testing.assert_allclose(a[:, 4], b[:, 4], atol=1e-6)
    np.testing.assert_allclose(a[:, :4], b[:, :4], atol=1.0)


def test_another_grid_or_outside_the_envelope_builds_a_fresh_world(monkeypatch):
    import rollover_gym.sim.terrain as T
    sim = SprayerSim(_cfg(FIELD_A), seed=0)
    shape = sim.terrain.shape_id
    bigger = TerrainConfig(kind="field", cross_slope_pct=6.0, seed=2, size_m=70.0)
    sim.reset(_cfg(bigger), seed=0)                     # another grid size: fresh world
    assert sim._reuses == 0 and sim.terrain.shape_id is not None
    assert sim.terrain.cfg == bigger and shape is not None
    monkeypatch.setattr(T, "HEIGHTFIELD_ENVELOPE_M", 1.0)     # 6 % over 35 m: 2.1 m > 1 m
    sim.reset(_cfg(FIELD_A), seed=0)
    assert sim._reuses == 0 and sim.terrain.shape_id is None   # the default build
    t = sim.step(Command(2.0, 0.0, 1.2))
    assert np.all(np.isfinite(t.wheel_loads_n)) and min(t.wheel_loads_n) > 0
    sim.close()


def test_close_disconnects_every_world():
    sim = SprayerSim(_cfg(FIELD_A), seed=0)
    sim.reset(_cfg(ROAD), seed=0)
    clients = [sim._client] + [w["_client"] for w in sim._worlds.values()]
    assert len(clients) == 2 and clients[0] is not clients[1]
    sim.close()
    for c in clients:
        assert not c.isConnected()
    sim.reset(_cfg(FIELD_B), seed=0)                   # after close: new worlds, no stale ids
    assert sim._reuses == 0 and sim.terrain.cfg == FIELD_B
    t = sim.step(Command(2.0, 0.0, 1.2))
    assert np.all(np.isfinite(t.wheel_loads_n))
    sim.close()
