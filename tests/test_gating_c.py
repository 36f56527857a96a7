"""The collision gating's geometry in C (``_substep.gate_clearance``) against its numpy
form (``SprayerSim._gate_clearance(compiled=False)``), and the gating it decides.

The C path writes the frame products out where numpy's matmul sums them in its own order,
so the clearances agree to ~1e-15 m, not bit for bit; the gating compares them with a
threshold of 0.25 m (plus the rate), so its decisions are the same. Measured over the
shipped accidents and 20 generated ones (6 480 checks, 2026-12-24): 0 decisions differ,
the largest difference 7e-15 m, the closest a clearance came to its threshold 2.7 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.sim import world

pytestmark = pytest.mark.skipif(world._gate_clearance_c is None,
                                reason="the C extension is not built (no compiler)")

FIELD = TerrainConfig(kind="field", size_m=80.0, cross_slope_pct=12.0, bump_amplitude_m=0.1,
                      bump_wavelength_m=5.0, seed=2,
                      features=[dict(kind="ridge", x_m=4.0, y_m=0.0, height_m=0.2,
                                     width_m=2.0, heading_deg=85.0)])


def test_gate_clearance_matches_numpy_over_an_episode():
    sim = SprayerSim(SimConfig(terrain=FIELD, x_m=-10.0, boom_height_m=0.9, settle_s=0.3),
                     seed=1)
    worst, seen = 0.0, []
    for i in range(120):
        sim.step(Command(3.0, 0.3 * np.sin(0.1 * i), 1.0 + 0.45 * np.sin(0.05 * i)))
        states = sim._client.getLinkStates(sim.robot, sim._gate_links[1:],
                                           computeForwardKinematics=1)
        c = sim._gate_clearance(states)
        ref = sim._gate_clearance(states, compiled=False)
        assert c.shape == ref.shape == (len(sim._gate_links),)
        worst = max(worst, float(np.max(np.abs(c - ref))))
        seen.append(ref)
    sim.close()
    assert worst < 1e-12
    seen = np.array(seen)
    assert seen.min() < 0.5 < seen.max()          # bodies near the ground and far from it


def test_gate_clearance_rejects_bad_input():
    sim = SprayerSim(SimConfig(terrain=FIELD, settle_s=0.0), seed=0)
    origin, R, _, _ = sim._base
    x0, res, n, flat = sim.terrain.heightfield()
    states = sim._client.getLinkStates(sim.robot, sim._gate_links[1:])
    args = [sim._gate_points, sim._gate_counts, origin.tolist(), R.ravel().tolist(), states,
            flat, x0, res, n]
    ok = world._gate_clearance_c(*args)
    assert len(ok) == len(sim._gate_links) and all(np.isfinite(ok))
    with pytest.raises(ValueError, match="do not match"):
        world._gate_clearance_c(*args[:4], states[:-1], *args[5:])
    with pytest.raises(ValueError, match="counts"):
        world._gate_clearance_c(args[0], [len(args[0])] + args[1][1:], *args[2:])
    with pytest.raises(TypeError, match="float64"):
        world._gate_clearance_c(args[0].astype(np.float32), *args[1:])
    with pytest.raises(TypeError, match="gate_clearance"):
        world._gate_clearance_c(*args[:5])
    sim.close()
