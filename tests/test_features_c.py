"""The terrain features at one point in C (rollover_gym/sim/_features.h) against the numpy
reference (:func:`rollover_gym.sim.features.feature_height_and_gradient`).

The C path mirrors the numpy expressions operation for operation with the libm functions
numpy's float64 loops call, so the values agree bit for bit where numpy's sin/cos are libm's
(checked first: a numpy built with its own SIMD sin/cos is held to 1e-12 instead).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollover_gym import TerrainConfig
from rollover_gym.sim import features as F
from rollover_gym.sim.terrain import Terrain

pytestmark = pytest.mark.skipif(F._features_at_c is None,
                                reason="the C extension is not built (no compiler)")

FEATURES = [
    F.TerrainFeature("bump", 2.0, -1.0, 0.18, 2.5),
    F.TerrainFeature("ridge", -3.0, 0.5, 0.12, 2.0, heading_deg=80.0, length_m=30.0),
    F.TerrainFeature("ditch", 1.0, 3.0, 0.15, 1.5, heading_deg=-95.0, length_m=8.0),
    F.TerrainFeature("kerb", 0.0, -2.5, 0.12, 1.0, heading_deg=3.0, length_m=25.0),
    F.TerrainFeature("incline", 5.0, 0.0, 0.0, 6.0, heading_deg=90.0, length_m=60.0,
                     grade_pct=12.0),
    F.TerrainFeature("incline", -4.0, 2.0, 0.0, 4.0, heading_deg=210.0, length_m=5.0,
                     grade_pct=-30.0),
]


def _libm_numpy() -> bool:
    x = np.random.default_rng(1).uniform(-40.0, 40.0, 2000)
    return all(np.sin(x) == [math.sin(v) for v in x]) and all(
        np.cos(x) == [math.cos(v) for v in x])


def _assert_same(c, ref):
    if _libm_numpy():
        np.testing.assert_array_equal(c, ref)
    else:                                   # pragma: no cover - numpy's own SIMD sin/cos
        np.testing.assert_allclose(c, ref, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("which", [[k] for k in range(len(FEATURES))] + [list(range(6))])
def test_features_at_equals_numpy(which):
    feats = [FEATURES[k] for k in which]
    pack = F.pack_features(feats)
    rng = np.random.default_rng(len(which) * 7 + which[0])
    # points over the features, their edges (|u| = half, the taper's ends) and far away
    xy = np.concatenate([rng.uniform(-12.0, 12.0, (3000, 2)),
                         rng.uniform(-1000.0, 1000.0, (200, 2)),
                         [[f.x_m + 0.5 * f.width_m, f.y_m] for f in feats]])
    c = np.array([F._features_at_c(pack, float(x), float(y)) for x, y in xy])
    ref = np.stack(F.feature_height_and_gradient(feats, xy[:, 0], xy[:, 1]), axis=1)
    assert np.any(c[:, 0] != 0.0) and np.any(c[:, 1] != 0.0)      # (the features are hit)
    _assert_same(c, ref)


def test_features_at_non_finite_and_bad_input():
    pack = F.pack_features(FEATURES)
    for x, y in ((math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)):
        c = np.array(F._features_at_c(pack, x, y))
        with np.errstate(invalid="ignore"):
            ref = np.array([float(v) for v in F.feature_height_and_gradient(FEATURES, x, y)])
        assert np.array_equal(np.isnan(c), np.isnan(ref)), (x, y, c, ref)
    assert F._features_at_c(b"", 1.0, 2.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="whole features"):
        F._features_at_c(pack[:-8], 0.0, 0.0)
    with pytest.raises(TypeError, match="pack: bytes"):
        F._features_at_c([1.0] * 8, 0.0, 0.0)
    with pytest.raises(TypeError):
        F._features_at_c(pack, "x", 0.0)


def test_terrain_scalar_paths_equal_the_numpy_ones(monkeypatch):
    """Terrain.normal / height_m on one point through C equal the same calls with the
    numpy features (waves, slopes and features together; height_m also on arrays)."""
    t = Terrain(TerrainConfig(kind="field", size_m=60.0, cross_slope_pct=6.0, slope_pct=-3.0,
                              bump_amplitude_m=0.05, bump_wavelength_m=5.0, seed=4,
                              features=tuple(FEATURES)))
    xy = np.random.default_rng(3).uniform(-15.0, 15.0, (500, 2))

    def scalar_paths():
        return (np.array([float(t.height_m(x, y)) for x, y in xy]),
                np.array([t.normal(x, y) for x, y in xy]))

    h, n = scalar_paths()
    monkeypatch.setattr(F, "_features_at_c", None)
    h_ref, n_ref = scalar_paths()
    _assert_same(h, h_ref)
    _assert_same(n, n_ref)
    _assert_same(h, t.height_m(xy[:, 0], xy[:, 1]))
