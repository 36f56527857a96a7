"""Single terrain features at a position (issue 16.5): bump, ridge, ditch, kerb, incline;
and surface patches (a wet strip).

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
            dict(kind="kerb", x_m=0.0, y_m=-5.0, height_m=0.15, width_m=1.0, length_m=20.0),
            dict(kind="incline", x_m=25.0, y_m=0.0, grade_pct=10.0, width_m=4.0,
                 heading_deg=-90.0)]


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
    inc = one["incline"]                 # heading -90 deg: the ground left of it is x > 25
    assert inc.height_m(20.0, 3.0) == 0.0 and inc.height_m(23.0, 0.0) == 0.0   # d <= -w/2
    assert inc.height_m(25.0, 0.0) == pytest.approx(0.1 * 4.0 / 8.0)   # (w/2)^2 / (2 w)
    assert inc.height_m(37.0, -2.0) - inc.height_m(30.0, 5.0) == pytest.approx(0.7)


def _drive_over(feature, steps=160, **terrain):
    terrain = dict(dict(kind="field", surface="natural_soil", size_m=60.0), **terrain)
    if feature is not None:
        terrain["features"] = [feature]
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(**terrain),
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


def test_an_incline_is_the_slope_it_adds():
    """From flat ground up an incline of +12 % at x = 4 m (blend 2 m): 8 s later the
    machine stands on the added grade, and its pitch and longitudinal load transfer are
    those of a field tilted by 12 % everywhere (the same grade, the same stance: within
    0.005 rad and 0.01 of LTR_Lo, what the drive's speed loop leaves)."""
    inc = dict(kind="incline", x_m=4.0, y_m=0.0, grade_pct=12.0, width_m=2.0,
               heading_deg=-90.0)
    _, _, on_incline = _drive_over(inc, steps=240)
    _, _, on_slope = _drive_over(None, steps=240, slope_pct=12.0)
    assert abs(on_slope.pitch_rad) == pytest.approx(np.arctan(0.12), abs=0.02)
    assert on_incline.pitch_rad == pytest.approx(on_slope.pitch_rad, abs=0.005)
    assert on_incline.ltr_lo == pytest.approx(on_slope.ltr_lo, abs=0.01)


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


def _traverse_strip(patch_surface, steps=200):
    """Straight at 2 m/s along x across a 35 % cross-slope (asphalt, 10 s); a
    6 m strip of ``patch_surface`` across the path at x = 8 m (None: no strip). Returns the
    lateral drift [m] of the rear axle over the run and the last truth."""
    patches = [] if patch_surface is None else [
        dict(surface=patch_surface, x_m=8.0, y_m=0.0, length_m=6.0, width_m=20.0)]
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(kind="plane", cross_slope_pct=35.0,
                                                     patches=patches),
                               sensors=SensorConfig(noise=False), tank_fill=0.5,
                               boom_folded=True), seed=0)
    y0 = sim.truth().position_m[1]
    trace = [sim.step(Command(2.0, 0.0, sim.boom_height_m)) for _ in range(steps)]
    sim.close()
    return trace[-1].position_m[1] - y0, trace


def test_a_wet_strip_lets_the_machine_slide_down_a_slope():
    """mu 0.3 (wet grass) is below the 35 % slope's tan 0.35: on the strip the tyres cannot
    hold the machine; it slews round (|yaw| > 0.3 rad; 0.66 measured, the front wheels
    reach the strip first) and slides further downhill (> 0.3 m more; 0.49 measured).
    On dry asphalt (mu 0.8) it keeps its heading (|yaw| < 0.05 rad) and crabs at the
    tyres' slip angle (1.07 m over 18 m, no steering correction). A strip of the
    terrain's own surface changes nothing, bit for bit: the per-wheel lookup is the only
    difference of the code path."""
    dry, dry_trace = _traverse_strip(None)
    same, same_trace = _traverse_strip("asphalt")
    wet, wet_trace = _traverse_strip("wet_grass")
    assert abs(dry_trace[-1].yaw_rad) < 0.05
    assert abs(wet_trace[-1].yaw_rad) > 0.3
    assert wet < dry - 0.3                     # downhill: the ground falls towards -y
    assert [t.position_m.tolist() for t in same_trace] == \
        [t.position_m.tolist() for t in dry_trace]


def test_surface_at_and_bad_patches():
    t = Terrain(TerrainConfig(surface="dry_grass", patches=[
        dict(surface="wet_grass", x_m=10.0, y_m=0.0, length_m=4.0, width_m=2.0,
             heading_deg=90.0),
        dict(surface="asphalt", x_m=10.0, y_m=1.5, length_m=1.0, width_m=1.0)]))
    assert t.surface_at(0.0, 0.0).name == "dry_grass"
    assert t.surface_at(10.9, 1.9).name == "wet_grass"       # heading 90: 2 m across x
    assert t.surface_at(11.1, 0.0).name == "dry_grass"
    assert t.surface_at(10.2, 1.6).name == "asphalt"         # the last patch wins
    for patches, needle in [
            ([dict(surface="ice", x_m=0, y_m=0, length_m=2, width_m=2)],
             r"terrain.patches\[0\].surface = 'ice' is unknown"),
            ([dict(surface="wet_grass", x_m=0, y_m=0, length_m=2)],
             r"terrain.patches\[0\]: missing key\(s\) \['width_m'\]"),
            ([dict(surface="wet_grass", x_m=0, y_m=0, length_m=0.1, width_m=2)],
             r"terrain.patches\[0\].length_m = 0.1 is outside the allowed range"),
            ("wet", "terrain.patches must be a list"),
            ([dict(surface="wet_grass", x_m=float(i), y_m=0, length_m=1, width_m=1)
              for i in range(64)], "terrain.patches has 64 patches; at most 63")]:
        with pytest.raises(ParameterError, match=needle):
            TerrainConfig(patches=patches)


def test_patches_and_inclines_load_from_a_scenario(tmp_path):
    data = dict(load("smoke_field").raw)
    data["terrain"] = dict(data["terrain"], features=[FEATURES[-1]], patches=[
        dict(surface="wet_grass", x_m=5.0, y_m=0.0, length_m=3.0, width_m=10.0)])
    data["name"] = "with_strip"
    path = tmp_path / "with_strip.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load(str(path))
    assert sc.terrain.patches[0].surface == "wet_grass"
    assert sc.terrain.features[0].grade_pct == 10.0
    data["terrain"]["features"] = [dict(FEATURES[-1], grade_pct=0.0)]
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r"features\[0\].*needs a grade_pct"):
        load(str(path))


def test_a_boom_placed_in_the_ground_starts_levelled_or_the_start_is_refused():
    """The machine is placed on the plane of its four contact points with the slant at 0.
    On a 29 % side slope with 18 cm bumps (the first draw of gen_acc_s101_008) that plane
    is flatter than the ground under the 18 m wings: a tip started 1.3 m in the ground, the
    contact solver threw the machine over in its settle and the simulation diverged at
    t = 0.4 s (measured 2026-12-21). Now the slant starts levelled to the ground line between
    the tips: both clear, no strike, and the machine stands (no event in 1 s at rest). Where
    no slant within its range clears the ground (a 1 m ridge under the whole boom line at
    0.5 m), the start is refused with the field to change."""
    terrain = TerrainConfig(kind="field", size_m=200.0, seed=2827, surface="natural_soil",
                            cross_slope_pct=-29.44363652672066, bump_amplitude_m=0.1778907769,
                            bump_wavelength_m=5.610400929957271)
    sim = SprayerSim(SimConfig(terrain=terrain, sensors=SensorConfig(noise=False),
                               tank_fill=0.806, boom_folded=False, boom_height_m=1.5765,
                               x_m=-40.0), seed=0)
    t0 = sim.truth()
    assert np.all(t0.boom_tip_clearance_m > 0.5) and not t0.boom_strike
    assert abs(t0.boom_slant_rad) > 0.1                 # levelled, not at the chassis' 0
    for _ in range(20):
        t = sim.step(Command(0.0, 0.0, sim.boom_height_m))
    assert not (t.boom_strike or t.tip_up or t.rollover) and np.all(t.boom_tip_clearance_m > 0)
    sim.close()
    ridge = dict(kind="ridge", x_m=-41.2, y_m=0.0, height_m=1.0, width_m=3.0,
                 heading_deg=90.0, length_m=60.0)
    with pytest.raises(ValueError, match=r"boom at 0.50 m cannot clear.*boom_height_m"):
        SprayerSim(SimConfig(terrain=TerrainConfig(kind="field", size_m=200.0, seed=3,
                                                   bump_amplitude_m=0.0, features=[ridge]),
                             sensors=SensorConfig(noise=False), tank_fill=0.5,
                             boom_folded=False, boom_height_m=0.5, x_m=-40.0), seed=0)
    # a locked slant cannot be levelled (its lock would spring it back): refused
    with pytest.raises(ValueError, match=r"slant locked.*boom_height_m"):
        SprayerSim(SimConfig(terrain=terrain, sensors=SensorConfig(noise=False),
                             boom_levelling="locked", tank_fill=0.806, boom_folded=False,
                             boom_height_m=1.5765, x_m=-40.0), seed=0)
