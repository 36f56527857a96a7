"""Single terrain features at a position (issue 16.5): bump, ridge, ditch, kerb.

The analytic surface (heights and the gradient the tyres' normals use) and the physics
of driving over each feature."""

import numpy as np
import pytest
import yaml

from rollover_gym import Command, SimConfig, SprayerSim, TerrainConfig
from rollover_gym.params import ParameterError
from rollover_gym.scenarios import ScenarioError, load
from rollover_gym.sim import SensorConfig
from rollover_gym.sim.terrain import Terrain

FEATURES = [dict(kind="bump", x_m=5.0, y_m=1.0, height_m=0.2, width_m=3.0),
            dict(kind="ridge", x_m=10.0, y_m=0.0, height_m=0.15, width_m=2.0,
                 heading_deg=90.0, length_m=6.0),
            dict(kind="ditch", x_m=20.0, y_m=0.0, height_m=0.3, width_m=3.0,
                 heading_deg=30.0),
            dict(kind="kerb", x_m=0.0, y_m=-5.0, height_m=0.15, width_m=1.0, length_m=20.0)]


def test_feature_gradients_match_finite_differences():
    """The tyres use the analytic normal: its gradient must be the height's. Central
    differences with e = 1e-5 m are exact to ~1e-9 on these C^1 cosine shapes (the
    second derivative is <= h (2 pi / w)^2 ~ 1.4 /m); tolerance 1e-6."""
    t = Terrain(TerrainConfig(kind="field", cross_slope_pct=5.0, bump_amplitude_m=0.05,
                              features=FEATURES))
    rng = np.random.default_rng(0)
    x, y, e = rng.uniform(-20, 30, 20000), rng.uniform(-10, 10, 20000), 1e-5
    gx, gy = t.gradient(x, y)
    np.testing.assert_allclose(gx, (t.height_m(x + e, y) - t.height_m(x - e, y)) / (2 * e),
                               atol=1e-6)
    np.testing.assert_allclose(gy, (t.height_m(x, y + e) - t.height_m(x, y - e)) / (2 * e),
                               atol=1e-6)
    # the scalar and batched normals (the per-wheel hot paths) agree with the gradient
    n = np.array(t.normals(np.c_[x[:50], y[:50]]))
    np.testing.assert_allclose(n, [t.normal(a, b) for a, b in zip(x[:50], y[:50])],
                               atol=1e-12)
    g = np.hypot(gx[:50], gy[:50])
    np.testing.assert_allclose(n[:, 2], 1 / np.sqrt(1 + g ** 2), atol=1e-12)


def test_feature_shapes():
    """Peak heights, the kerb's two sides and the ends of a finite ridge (exact
    geometry: these are the defining values of the shapes)."""
    one = {f["kind"]: Terrain(TerrainConfig(kind="field", features=[f])) for f in FEATURES}
    assert one["bump"].height_m(5.0, 1.0) == pytest.approx(0.2)
    assert one["bump"].height_m(5.0, 2.5) == pytest.approx(0.0)        # r = w / 2
    assert one["ridge"].height_m(10.0, 2.9) == pytest.approx(0.15)     # within the length
    assert one["ridge"].height_m(10.0, 4.1) == pytest.approx(0.0)      # past L/2 + w/2
    assert one["ridge"].height_m(11.0, 0.0) == pytest.approx(0.0)      # d = w / 2
    assert one["ditch"].height_m(20.0, 0.0) == pytest.approx(-0.3)
    k = one["kerb"]
    assert k.height_m(0.0, -4.0) == pytest.approx(0.15)     # left of the heading: raised
    assert k.height_m(0.0, -6.0) == pytest.approx(0.0)
    assert k.height_m(0.0, -5.0) == pytest.approx(0.075)    # half way up the ramp


def _drive_over(feature, steps=160):
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(kind="field", surface="natural_soil",
                                                     size_m=60.0, features=[feature]),
                               sensors=SensorConfig(noise=False), tank_fill=0.5,
                               boom_folded=True), seed=0)
    z0 = sim.truth().position_m[2]
    dz, la = [], []
    for _ in range(steps):                       # 8 s at 2 m/s: x 0 -> 14 m
        t = sim.step(Command(2.0, 0.0, sim.boom_height_m))
        dz.append(t.position_m[2] - z0)
        la.append(t.ltr_la)
    sim.close()
    return np.array(dz), np.array(la), t


def test_driving_over_each_feature():
    """Straight at 2 m/s, half tank, boom folded, the features across the path at x = 8 m
    (ridge/ditch/kerb along y, 20-30 m long; the bump under the left wheels). Chassis
    (CoM) height: a 0.2 m ridge lifts it by more than h/2 (one axle on the crest) and less
    than 1.5 h (the tyres' and bellows' bounce; 0.26 measured); a ditch lowers it alike;
    down a 0.15 m kerb it ends 0.15 m lower (+-0.01: the static deflections are the same
    on both levels). Symmetric features leave LTR_La at 0 (< 0.01); a bump under one side
    does not (|LTR_La| > 0.2; 0.43 measured)."""
    ridge = dict(kind="ridge", x_m=8.0, y_m=0.0, height_m=0.2, width_m=2.0,
                 heading_deg=90.0, length_m=20.0)
    dz, la, t = _drive_over(ridge)
    assert 0.1 < dz.max() < 0.3 and abs(dz[-1]) < 0.01 and np.abs(la).max() < 0.01
    dz, la, t = _drive_over(dict(ridge, kind="ditch"))
    assert -0.3 < dz.min() < -0.1 and abs(dz[-1]) < 0.01 and np.abs(la).max() < 0.01
    kerb = dict(ridge, kind="kerb", height_m=0.15, width_m=1.0, length_m=30.0)
    dz, la, t = _drive_over(kerb)         # heading 90 deg: raised at x < 8, the start
    assert dz[-1] == pytest.approx(-0.15, abs=0.01) and not t.tip_up
    dz, la, t = _drive_over(dict(kind="bump", x_m=8.0, y_m=1.0, height_m=0.2, width_m=2.0))
    assert np.abs(la).max() > 0.2 and not t.tip_up


@pytest.mark.parametrize("features,needle", [
    ([dict(kind="crater", x_m=0, y_m=0, height_m=0.1, width_m=2)],
     r"terrain.features\[0\].kind = 'crater' is unknown; allowed: \['bump'"),
    ([dict(kind="bump", x_m=0, y_m=0, height_m=2.0, width_m=2)],
     r"terrain.features\[0\].height_m = 2 is outside the allowed range \[0, 1\]"),
    ([dict(kind="bump", x_m=0, y_m=0, height_m=0.1)], r"features\[0\]: missing key\(s\) \['width_m'\]"),
    ([dict(kind="bump", x_m=0, y_m=0, height_m=0.1, width_m=2, radius=1)],
     r"features\[0\]: unknown key\(s\) \['radius'\]"),
    ([dict(kind="bump", x_m=0, y_m=0, height_m=0.1, width_m=0.6)],
     r"terrain.features\[0\].width_m = 0.6 must be at least two heightfield cells"),
    ("bump", "terrain.features must be a list"),
])
def test_bad_features_name_the_field(features, needle):
    with pytest.raises(ParameterError, match=needle):
        TerrainConfig(kind="field", features=features)


def test_features_need_a_field_and_load_from_a_scenario(tmp_path):
    with pytest.raises(ParameterError, match="kind='field'"):
        TerrainConfig(kind="plane", features=[FEATURES[0]])
    data = dict(load("smoke_field").raw)
    data["terrain"] = dict(data["terrain"], features=[FEATURES[0]])
    data["name"] = "with_bump"
    path = tmp_path / "with_bump.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load(str(path))
    assert sc.terrain.features[0].kind == "bump" and sc.terrain.features[0].height_m == 0.2
    data["terrain"]["features"] = [dict(FEATURES[0], kind="crater")]
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r"terrain.*features\[0\].kind"):
        load(str(path))
