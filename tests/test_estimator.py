"""The LTR estimator against the simulator's truth, its backends, inputs and files."""

import math

import numpy as np
import pytest

from estimator import LTREstimator, MeasurementError, ParamMaps, ParameterFileError
from estimator import models as M
from estimator.offline import estimate_log
from rollover_gym import Command, SimConfig, SprayerSim
from rollover_gym.lab.estimator_eval import manoeuvre, run, scores
from rollover_gym.sim import SensorConfig, TerrainConfig

MAPS = ParamMaps.load()


# --------------------------------------------------------------------------------------
# equations written once: numpy and CasADi agree
# --------------------------------------------------------------------------------------
def test_numpy_and_casadi_backends_agree():
    ca = pytest.importorskip("casadi")
    rng = np.random.default_rng(0)
    for _ in range(20):
        u, r, b, d = rng.uniform(1, 8), rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.1), rng.uniform(-0.5, 0.5)
        phi, phid, ar, ap = rng.uniform(-0.2, 0.2, 4)
        args_yaw = (u, r, b, d, 4e5, 3e5, 15000.0, 2.0, 1.6, 1.6e5, ar)
        args_roll = (phi, phid, u, 0.3, r, b, 0.05, ar, 1.8, 15000.0, 2.6e5, 1e5)
        for fn, args in ((M.yaw_model, args_yaw), (M.roll_accel, args_roll)):
            syms = [ca.SX.sym(f"a{i}") for i in range(len(args))]
            out = fn(ca, *syms)
            out = out if isinstance(out, tuple) else (out,)
            f = ca.Function("f", syms, list(out))
            num = fn(np, *args)
            num = num if isinstance(num, tuple) else (num,)
            res = f(*args)
            res = res if isinstance(res, tuple) else (res,)
            for a, c in zip(num, res):
                assert float(c) == pytest.approx(float(a), abs=1e-9, rel=1e-12)
        # quasi-static roll / pitch and the normal forces
        sym = [ca.SX.sym(f"s{i}") for i in range(6)]
        vals = (1.2, r, ar, 1.8, 15000.0, 2.6e5)
        cas = ca.Function("h", sym[:6], [M.roll_static_phi(ca, *sym[:6])])
        assert float(cas(*vals)) == pytest.approx(float(M.roll_static_phi(np, *vals)), abs=1e-9)
        pf = ca.Function("p", sym[:6], [M.pitch_static_phi(ca, *sym[:6])])
        assert float(pf(*vals)) == pytest.approx(float(M.pitch_static_phi(np, *vals)), abs=1e-9)
        nf = M.roll_normal_forces(np, phi, phid, 0.1, u, r, ar, 1.8, 15000.0, 2.6e5, 1e5, 1.3e5,
                                  5e4, 1.6e5, 1.0, 1.0)
        sy = [ca.SX.sym(f"n{i}") for i in range(3)]
        nc = ca.Function("n", sy, list(M.roll_normal_forces(ca, sy[0], sy[1], sy[2], u, r, ar,
                                                             1.8, 15000.0, 2.6e5, 1e5, 1.3e5,
                                                             5e4, 1.6e5, 1.0, 1.0)))
        for a, c in zip(nf, nc(phi, phid, 0.1)):
            assert float(c) == pytest.approx(float(a), abs=1e-9, rel=1e-12)


# --------------------------------------------------------------------------------------
# static: the tilt table (seed §2.4.1) with the estimator online
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("fill,folded", [(f, fo) for f in (0.0, 0.5, 1.0) for fo in (True, False)])
def test_static_tilts_within_005(fill, folded):
    for roll_deg, pitch_deg in ((5.0, 0.0), (0.0, 4.0), (8.0, 3.0)):
        sim = SprayerSim(SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=1.3,
                                   settle_s=0.0, ctrl_hz=80))
        sim.set_platform_tilt(math.radians(roll_deg), math.radians(pitch_deg))
        est = LTREstimator(MAPS, boom_folded=folded)
        for _ in range(80 * 8):                         # 8 s: the slosh has settled
            tr = sim.step(Command(0.0, 0.0, 1.3))
            e = est.update(sim.read_sensors())
        sim.close()
        # issue: static cases |error| < 0.05 (noise on: sensor noise adds ~0.01 per sample)
        assert abs(e.ltr_la - tr.ltr_la) < 0.05, (roll_deg, pitch_deg, e.ltr_la, tr.ltr_la)
        assert abs(e.ltr_lo - tr.ltr_lo) < 0.05, (roll_deg, pitch_deg, e.ltr_lo, tr.ltr_lo)


# --------------------------------------------------------------------------------------
# driving: the manoeuvre set of docs/estimator.md
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def traces():
    return {}


def _trace(traces, name):
    if name not in traces:
        traces[name] = run(manoeuvre(name), MAPS)
    return traces[name]


@pytest.mark.parametrize("name", ["turn_13kmh", "turn_25kmh"])
def test_steady_turns_within_005(traces, name):
    tr = _trace(traces, name)
    k = len(tr.t_s) // 2                                 # the steady part of the circle
    # issue: steady-state |error| < 0.05, on the mean over the steady part
    assert abs(np.mean(tr.ltr_la[k:] - tr.ltr_la_true[k:])) < 0.05
    assert abs(np.mean(tr.ltr_lo[k:] - tr.ltr_lo_true[k:])) < 0.05
    assert np.mean(np.abs(tr.ltr_la_true[k:])) > 0.05     # it is a real turn


@pytest.mark.parametrize("name", ["uturn_full", "uturn_half", "uturn_empty", "slalom",
                                  "turn_25kmh"])
def test_dynamic_manoeuvres_corr_and_rmse(traces, name):
    sc = scores(_trace(traces, name))
    # issue: dynamic manoeuvres correlation > 0.9 and RMSE < 0.10 (LTR_La: the rollover
    # risk; LTR_Lo varies by < 0.2 here and is held to the RMSE bound)
    assert sc["la"]["corr"] > 0.9 and sc["la"]["rmse"] < 0.10, sc["la"]
    assert sc["lo"]["rmse"] < 0.10, sc["lo"]


@pytest.mark.parametrize("name", ["cross_slope", "boom_moving"])
def test_field_manoeuvres_rmse(traces, name):
    tr = _trace(traces, name)
    sc = scores(tr)
    # bumps excite the suspension's own heave/pitch/roll modes, which a quasi-static
    # rigid-body model does not reproduce (correlation 0.65-0.95, docs/estimator.md);
    # the error stays within the dynamic bound and the mean within the static one
    assert sc["la"]["rmse"] < 0.10 and sc["lo"]["rmse"] < 0.10, sc
    assert abs(sc["la"]["offset"]) < 0.05 and abs(sc["lo"]["offset"]) < 0.05, sc


def test_seed_variant_pitch_sign_is_wrong(traces):
    """Evidence for the corrected pitch arm: the seed's printed one anti-correlates."""
    tr = run(manoeuvre("turn_25kmh"), MAPS, variant="seed")
    sc = scores(tr)
    assert sc["lo"]["corr"] < -0.5
    assert scores(_trace(traces, "turn_25kmh"))["lo"]["corr"] > 0.9


def test_observer_converges_on_steady_turn(traces):
    tr = _trace(traces, "turn_25kmh")
    m = manoeuvre("turn_25kmh")
    # the simulator's tyres: C_alpha = 6 /rad x F_z on asphalt; per axle with C_f = C_r,
    # the effective C is 6 x m g / 2
    c_eff = 6.0 * m.config.machine.total_mass_kg(m.config.tank_fill) * 9.81 / 2.0
    k = len(tr.t_s) // 2
    assert np.mean(tr.C[k:]) == pytest.approx(c_eff, rel=0.20)
    assert abs(np.degrees(np.mean(tr.beta[k:] - tr.beta_true[k:]))) < 0.5


@pytest.mark.parametrize("inputs,lead_s", [("hold", 0.0), ("extrapolate", 0.4)])
def test_prediction_warns_before_the_limit(inputs, lead_s):
    """Steering into full lock at road speed: the predicted time to |LTR| = 0.8 comes
    before the truth crosses it; extrapolating the steering rate warns earlier."""
    cfg = SimConfig(tank_fill=1.0, boom_folded=True, boom_height_m=3.15, ctrl_hz=80,
                    settle_s=0.5, sensors=SensorConfig(noise=False))
    sim = SprayerSim(cfg)
    est = LTREstimator(MAPS, boom_folded=True, predict_every=1, inputs=inputs)
    warned_at = crossed_at = None
    for i in range(80 * 12):
        steer = 0.0 if i < 80 * 6 else sim.mp.steer_max_rad
        tr = sim.step(Command(25 / 3.6, steer, 3.15))
        e = est.update(sim.read_sensors())
        if warned_at is None and e.time_to_limit_s < est.horizon_s:
            warned_at = tr.t_s
        if crossed_at is None and abs(tr.ltr_la) >= 0.8:
            crossed_at = tr.t_s
            break
    sim.close()
    assert crossed_at is not None and warned_at is not None
    assert warned_at <= crossed_at - lead_s               # a warning, not a report


# --------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------
def _meas(t, **kw):
    m = {"t_s": t, "speed_mps": 3.0, "acc_x_mps2": 0.0, "acc_y_mps2": 0.5,
         "yaw_rate_radps": 0.15, "roll_rad": 0.01, "pitch_rad": 0.0, "steer_rad": 0.15,
         "cylinder_output_m": 0.3, "tank_fill": 0.5, "vel_lat_mps": -0.03}
    m.update(kw)
    return m


@pytest.mark.parametrize("bad,needle", [
    (dict(yaw_rate_radps=float("nan")), "'yaw_rate_radps' = nan is not finite"),
    (dict(tank_fill=1.5), r"'tank_fill' = 1.5 is outside the allowed range \[0, 1\]"),
    (dict(steer_rad="left"), "'steer_rad' = 'left' is not a number"),
    (dict(t_s=0.05), "'t_s' = 0.05 is not after the previous update"),
])
def test_bad_measurement_rejected_without_corrupting_state(bad, needle):
    a, b = LTREstimator(MAPS), LTREstimator(MAPS)
    for i in range(10):
        a.update(_meas(0.01 * i))
        b.update(_meas(0.01 * i))
    with pytest.raises(MeasurementError, match=needle):
        a.update(_meas(0.1, **bad) if "t_s" not in bad else _meas(bad["t_s"]))
    assert a.update(_meas(0.1)) == b.update(_meas(0.1))


@pytest.mark.parametrize("bad", [dict(yaw_rate_radps=float("nan")), dict(roll_rad=float("inf")),
                                 dict(acc_y_mps2=1e300), dict(t_s=0.05)])
def test_hold_mode_answers_a_bad_sample_with_the_last_estimate(bad):
    """``on_invalid="hold"`` (the env's): a rejected sample returns the last estimate,
    marked held and counted; the state is untouched (the next good sample gives exactly
    what it gives without the bad one); never an exception, never NaN."""
    a, b = LTREstimator(MAPS, on_invalid="hold"), LTREstimator(MAPS)
    for i in range(10):
        a.update(_meas(0.01 * i))
        last = b.update(_meas(0.01 * i))
    held = a.update(_meas(0.095, **bad) if "t_s" not in bad else _meas(bad["t_s"]))
    assert held.held and a.held_samples == 1 and held.ltr_la == last.ltr_la
    assert all(math.isfinite(v) for v in (held.ltr_la, held.ltr_lo, held.beta))
    assert a.update(_meas(0.1)) == b.update(_meas(0.1))
    first = LTREstimator(MAPS, on_invalid="hold").update(_meas(0.0, yaw_rate_radps=math.nan))
    assert first.held and first.ltr_la == 0.0 and first.ltr_lo == 0.0     # the at-rest prior
    with pytest.raises(ValueError, match="on_invalid"):
        LTREstimator(MAPS, on_invalid="ignore")


def test_missing_field_rejected():
    m = _meas(0.0)
    del m["pitch_rad"]
    with pytest.raises(MeasurementError, match="lacks field 'pitch_rad'"):
        LTREstimator(MAPS).update(m)


def test_standstill_and_reversing_never_nan():
    est = LTREstimator(MAPS)
    t = 0.0
    for u in [0.0] * 50 + [-1.5] * 50 + list(np.linspace(-1, 4, 100)) + [1e-9] * 20:
        t += 0.01
        e = est.update(_meas(t, speed_mps=float(u), yaw_rate_radps=0.05 * u))
        assert all(math.isfinite(v) for v in (e.ltr_la, e.ltr_lo, e.beta, e.roll_phi,
                                               e.cornering_stiffness, e.ltr_pred_max))


def test_bad_gains_and_variant():
    with pytest.raises(ValueError, match="K < 0, G < 0, R > 0"):
        LTREstimator(MAPS, gains={"K": 1.0})
    with pytest.raises(ValueError, match="variant = 'x' is unknown"):
        LTREstimator(MAPS, variant="x")


def test_old_map_version_refused(tmp_path):
    """A version-1 file (no lean maps) would count the lean twice: refused by name."""
    p = tmp_path / "v1.json"
    p.write_text('{"version": 1, "configurations": []}')
    with pytest.raises(ParameterFileError, match=r"'version' = 1.*re-run `rollover-gym calibrate"):
        ParamMaps.load(p)


def test_parameter_file_errors(tmp_path):
    p = tmp_path / "m.json"
    p.write_text("{not json")
    with pytest.raises(ParameterFileError, match="not valid JSON"):
        ParamMaps.load(p)
    p.write_text('{"version": 2, "configurations": [{"tank_fill": 0.0}]}')
    with pytest.raises(ParameterFileError, match=r"configurations\[0\] lacks field"):
        ParamMaps.load(p)


def test_maps_follow_the_implement():
    lo, hi = MAPS.x_range(False)
    low, high = MAPS.at(1.0, False, lo), MAPS.at(1.0, False, hi)
    assert high.H > low.H + 0.2                            # boom up: CoG up (Figure 10)
    assert MAPS.at(1.0, False, 0.3).m == pytest.approx(17000, abs=1)
    assert MAPS.at(0.5, True, 0.3).m == pytest.approx(14100, abs=1)


# --------------------------------------------------------------------------------------
# offline: the simulator writes the log format, the estimator reads it
# --------------------------------------------------------------------------------------
def test_offline_round_trip_and_cli(tmp_path):
    from rollover_gym.cli import main
    log = tmp_path / "demo.csv"
    assert main(["demo", "--out", str(tmp_path / "d.png"), "--log", str(log)]) == 0
    online = estimate_log(log)
    assert np.corrcoef(online["ltr_la"], online["ltr_la_true"])[0, 1] > 0.9
    out = tmp_path / "ltr.csv"
    assert main(["estimate", str(log), "--out", str(out), "--plot", str(tmp_path / "e.png")]) == 0
    assert out.read_text().splitlines()[0].startswith("t_s,ltr_la,ltr_lo")
    bad = tmp_path / "bad.csv"
    bad.write_text(log.read_text().replace("cylinder_output_m", "cyl", 1))
    out2 = tmp_path / "never.csv"
    assert main(["estimate", str(bad), "--out", str(out2)]) == 2
    assert not out2.exists()                                # nothing written half


def test_bank_after_yaw_matches_the_simulator():
    """The MPC's map-free terrain preview: the bank angles at heading psi predicted from
    those at heading 0 on a 20 % x 10 % plane agree with the simulator's IMU attitude at
    rest within 0.01 in tan (the suspension's own deflection differs a little between
    headings; the whole effect is up to 0.23)."""
    import math

    from estimator.models import bank_after_yaw
    from rollover_gym import SimConfig, SprayerSim
    from rollover_gym.sim import SensorConfig
    from rollover_gym.sim.terrain import TerrainConfig

    def attitude(heading_deg):
        sim = SprayerSim(SimConfig(terrain=TerrainConfig(slope_pct=20.0, cross_slope_pct=10.0),
                                   heading_rad=math.radians(heading_deg), settle_s=2.0,
                                   sensors=SensorConfig(noise=False)))
        m = sim.read_sensors()
        sim.close()
        return m["roll_rad"], m["pitch_rad"]

    r0, p0 = attitude(0.0)
    for hd in (30.0, 90.0, 180.0):
        r, p = attitude(hd)
        rp, pp = bank_after_yaw(math, r0, p0, math.radians(hd))
        assert abs(math.tan(rp) - math.tan(r)) < 0.01, hd
        assert abs(math.tan(pp) - math.tan(p)) < 0.01, hd
    import casadi as ca
    import numpy as np
    a, b = bank_after_yaw(np, np.array([r0]), np.array([p0]), np.array([0.5]))
    c, d = bank_after_yaw(ca, r0, p0, 0.5)
    assert abs(float(a[0]) - float(c)) < 1e-12 and abs(float(b[0]) - float(d)) < 1e-12


# --------------------------------------------------------------------------------------
# issue 13: each compliance counted once, no flips, no spike at the observer switch
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("folded", [True, False])
def test_contour_drive_on_25pct_cross_slope_has_no_lean_bias(folded):
    """Contour drive (8 km/h) on a smooth 25 % cross-slope, full tank: within the issue's
    3 %. The lean on the tyres and bellows was counted in the bank and again in k_r: +6 %
    (unfolded) to +9 % (folded) before issue 13. Measured (2026-12-17): -0.5 % folded and
    unfolded. Unfolded read -3.3 % on maps calibrated with 10 s settles (the slosh and the
    boom's slant levelling still moving: its k_r points scattered by 3 %); 30 s now."""
    tol = 0.03
    cfg = SimConfig(terrain=TerrainConfig(kind="plane", cross_slope_pct=25.0), tank_fill=1.0,
                    boom_folded=folded, boom_height_m=1.0, ctrl_hz=20)
    sim = SprayerSim(cfg, seed=1)
    est = LTREstimator(MAPS, boom_folded=folded)
    e_la, t_la = [], []
    for _ in range(20 * 20):
        tr = sim.step(Command(8 / 3.6, 0.0, 1.0))
        e = est.update(sim.read_sensors())
        if tr.t_s > 5.0:                              # after the start transient
            e_la.append(e.ltr_la)
            t_la.append(tr.ltr_la)
    sim.close()
    ratio = np.mean(np.abs(e_la)) / np.mean(np.abs(t_la))
    assert abs(ratio - 1.0) < tol, ratio
    assert np.mean(np.abs(t_la)) > 0.4                 # it is the steep case


def test_static_roll_never_leaves_its_branch():
    """Beyond the static roll capacity the Newton iterates jumped branches (phi = -7.6,
    +20, +45 rad: LTR_La flipping +-1 while the wheels lifted). Bounded now: the sign
    follows the forcing and |phi| <= PHI_STATIC_MAX, monotone in the forcing."""
    from estimator.models import PHI_STATIC_MAX, roll_static_phi
    p = MAPS.at(1.0, False, 0.3)
    phis = [roll_static_phi(math, f, 0.8, -0.1, p.H, p.m, p.k_r) for f in np.linspace(-12, 12, 97)]
    assert all(abs(v) <= PHI_STATIC_MAX for v in phis)
    assert np.all(np.diff(phis) >= 0)
    assert phis[0] < 0 < phis[-1]


def test_no_sideslip_spike_at_the_observer_switch():
    """Braking to a stop across a 25 % slope: the observer froze at 1 m/s and beta jumped
    -3.4 -> 0 deg in one step (estimate -0.62 against -0.52 true). Blended now: the
    largest 20 Hz step of the estimate is 0.023 (0.21 before)."""
    cfg = SimConfig(terrain=TerrainConfig(kind="plane", cross_slope_pct=25.0), tank_fill=1.0,
                    ctrl_hz=20)
    sim = SprayerSim(cfg, seed=0)
    est = LTREstimator(MAPS)
    la, errs = [], []
    for i in range(20 * 16):
        tr = sim.step(Command(4.0 if i < 20 * 10 else 0.0, 0.0, 1.0))
        e = est.update(sim.read_sensors())
        if tr.t_s > 5.0:
            la.append(e.ltr_la)
            errs.append(abs(e.ltr_la - tr.ltr_la))
    sim.close()
    assert np.abs(np.diff(la)).max() < 0.06
    assert max(errs) < 0.12


def test_no_flip_before_tip_up_in_the_downhill_braking_accident():
    """acc_downhill_turn_braking, driver only: the estimate read -1.0 against +0.11..+0.82
    true at 9.4-9.8 s (steps of 1.93 beyond the truth's). Now the largest step beyond the
    truth's own before tip-up is 0.07 (issue: <= 0.3)."""
    from rollover_gym.envs.env import SprayerRolloverEnv
    env = SprayerRolloverEnv(scenario="acc_downhill_turn_braking")
    _, info = env.reset(seed=0)
    est, true = [info["ltr_la"]], [info["ltr_la_true"]]
    while not info["tip_up"]:
        _, _, term, trunc, info = env.step(info["driver_action"])
        est.append(info["ltr_la"])
        true.append(info["ltr_la_true"])
        assert not trunc, "the driver no longer tips: the scenario changed"
    env.close()
    excess = np.abs(np.diff(est[:-1])) - np.abs(np.diff(true[:-1]))
    assert excess.max() <= 0.3, excess.max()


def _lead_s(scenario: str) -> tuple[float, float]:
    """(warning lead [s], the true max(|LTR_La|, |LTR_Lo|) over the episode) for the
    driver on a scenario: the time the true max first reaches 0.8 (after the first
    second's settling) minus the time the default prediction first does."""
    from rollover_gym.envs.env import SprayerRolloverEnv
    env = SprayerRolloverEnv(scenario=scenario)
    _, info = env.reset(seed=0)
    t_pred = t_true = None
    true_max = 0.0
    done = False
    while not done:
        _, _, term, trunc, info = env.step(info["driver_action"])
        e, t = env.unwrapped._est, env.unwrapped.sim.t_s
        truth = max(abs(info["ltr_la_true"]), abs(info["ltr_lo_true"]))
        true_max = max(true_max, truth if t > 1.0 else 0.0)
        if t_pred is None and e.ltr_pred_max >= 0.8:
            t_pred = t
        if t_true is None and t > 1.0 and truth >= 0.8:
            t_true = t
        done = term or trunc or info["tip_up"]
    env.close()
    lead = (t_true - t_pred) if (t_true is not None and t_pred is not None) else float("nan")
    return lead, true_max


def test_route_preview_warns_a_second_ahead_on_a_road_accident():
    """acc_road_90deg_25kmh_full, driver: with inputs held the prediction reached 0.8 only
    0.1 s before the truth; with the route's curvature ahead 1.6 s (issue: >= 1.0 s)."""
    lead, true_max = _lead_s("acc_road_90deg_25kmh_full")
    assert true_max >= 0.8
    assert lead >= 1.0, lead


def test_route_preview_raises_no_false_alarm_on_a_fast_campaign_turn():
    """road_uturn_25kmh_full (campaign): the truth stays below 0.6, so no prediction of 0.8
    (0 false alarms on all 48 campaign scenarios, docs/estimator.md)."""
    lead, true_max = _lead_s("road_uturn_25kmh_full")
    assert true_max < 0.6
    assert math.isnan(lead)          # the prediction never reached 0.8


def test_prediction_band_spans_the_input_hypotheses():
    """The band holds the prediction under the configured inputs and under inputs held;
    a curvature preview must be finite numbers."""
    est = LTREstimator(MAPS, inputs="preview", predict_every=1)
    for i in range(100):
        e = est.update(_meas(0.01 * (i + 1)), curvature_ahead=[0.0] * 5 + [0.12] * 20)
    assert e.ltr_pred_low <= e.ltr_pred_max <= e.ltr_pred_high
    assert e.ltr_pred_high > e.ltr_pred_low          # the bend ahead differs from holding
    with pytest.raises(ValueError, match="curvature_ahead"):
        est.update(_meas(2.0), curvature_ahead=[0.0, float("nan")])
    from estimator.measurement import checked_preview
    ahead = np.array([0.0] * 5 + [0.12] * 20)     # the env hands an array: the same tuple
    assert checked_preview(ahead) == checked_preview(ahead.tolist())
    assert all(type(v) is float for v in checked_preview(ahead))
    for bad in (np.zeros((2, 3)), np.array([0.1, np.inf]), np.array([3.0]), np.array([]),
                np.array(["a"])):
        with pytest.raises(ValueError, match="curvature_ahead"):
            checked_preview(bad)


@pytest.mark.parametrize("surface,slides", [("wet_grass", True), ("dry_grass", False)])
def test_a_sliding_machine_raises_no_rollover_alarm(surface, slides):
    """Across a 25 % slope with a bend at 8 km/h, full tank: on wet grass (mu 0.3) the
    machine slides (sideslip 12 deg) and the model's forcing asked for lateral force the
    tyres did not deliver: RMSE 0.19 (0.26 with the old bank), estimate down to -0.72
    against -0.47. Detected now (sliding, quality 0.5): RMSE 0.021, no prediction of 0.8.
    Dry grass is unchanged (RMSE 0.018, never flagged)."""
    from rollover_gym.lab.drive import drive_route
    from rollover_gym.scenarios.route import Path, Segment
    cfg = SimConfig(terrain=TerrainConfig(kind="field", surface=surface, cross_slope_pct=25.0,
                                          size_m=200.0), tank_fill=1.0, ctrl_hz=20, x_m=-70.0)
    sim = SprayerSim(cfg, seed=0)
    est = LTREstimator(MAPS)
    route = Path([Segment("straight", 20.0), Segment("arc", radius_m=25.0, angle_deg=60.0),
                  Segment("straight", 30.0)], x0=-70.0, y0=0.0, heading0=0.0)
    rows = []

    def record(tr):
        e = est.update(sim.read_sensors())
        rows.append((tr.t_s, e.ltr_la, tr.ltr_la, e.ltr_pred_max, e.sliding))
    drive_route(sim, route, 8 / 3.6, lambda t: 1.0, 20 * 25, record)
    sim.close()
    a = np.array(rows, dtype=float)
    k = a[:, 0] > 3.0
    assert np.sqrt(np.mean((a[k, 1] - a[k, 2]) ** 2)) < 0.05
    assert a[k, 3].max() < 0.8                                   # no alarm
    assert bool(a[:, 4].any()) == slides


@pytest.mark.parametrize("surface,slides", [("wet_grass", True), ("dry_grass", False)])
def test_a_machine_sliding_at_standstill_is_flagged_by_its_rear_axle(surface, slides):
    """Parked across a 35 % slope, full tank: on wet grass (mu 0.3 < tan 19 deg) the
    machine slides sideways at up to 3 m/s, which leaves the IMU's lateral specific force
    where it was; the rear axle's lateral velocity (INS) flags it 0.15 s after the slide
    passes 0.3 m/s (the forcing comparison alone: 0.75 s). Dry grass holds: never flagged."""
    sim = SprayerSim(SimConfig(terrain=TerrainConfig(kind="field", surface=surface,
                                                     cross_slope_pct=35.0, size_m=120.0),
                               tank_fill=1.0, settle_s=0.3), seed=0)
    est = LTREstimator(MAPS)
    slide_t = flag_t = None
    for _ in range(60):
        tr = sim.step(Command(0.0, 0.0, 1.0))
        e = est.update(sim.read_sensors())
        if slide_t is None and abs(tr.lat_speed_mps) > 0.3:
            slide_t = tr.t_s
        if flag_t is None and e.sliding:
            flag_t = tr.t_s
            assert e.quality == 0.5
    sim.close()
    assert (slide_t is not None) == slides and (flag_t is not None) == slides
    if slides:
        assert flag_t - slide_t <= 0.3


class _Route:
    """A route of given curvature (the part of :class:`Route` the preview uses)."""

    def __init__(self, kappa, length_m=200.0):
        self.kappa, self.length_m = kappa, length_m

    def curvature_at(self, s):
        return self.kappa(np.asarray(s, dtype=float))


def test_the_pure_pursuit_preview_keeps_an_arcs_curvature_and_cuts_a_short_one():
    """kappa_pp = (2 / l^2) int_0^l (l - x) kappa(s + x) dx (envs/preview.py): its weights sum
    to 1 (a constant curvature comes back exactly), it keeps the integral of the curvature
    (the heading change of a bend: 0.16 x 2.5 m = 0.4 rad, within the trapezoid's 2 %), it
    turns in before the bend (from s = 10 - l on, l = 6 m) and a 2.5 m arc shorter than the
    look-ahead is cut to < 2/3 of its curvature."""
    from rollover_gym.envs.preview import pure_pursuit_curvature
    arc = pure_pursuit_curvature(_Route(lambda s: 0.0 * s + 0.1), 0.0, 5, 6.0)
    assert np.allclose(arc, 0.1, rtol=0, atol=1e-15)
    short = pure_pursuit_curvature(
        _Route(lambda s: np.where((s >= 10.0) & (s < 12.5), 0.16, 0.0)), 0.0, 30, 6.0)
    assert short.sum() * 1.0 == pytest.approx(0.4, rel=0.02)       # 1 m samples
    assert short[3] == 0.0 and short[5] > 0.0                      # turns in from 4 m on
    assert short.max() < 0.16 * 2 / 3


def test_the_pure_pursuit_preview_is_closer_to_the_drivers_steering():
    """The simulator's own driver (pure pursuit, look-ahead max(l_min, k u)) on a generated
    lane change and a road bend: the curvature it steers, tan(delta)/L, against the preview's
    at the machine's progress. RMS over the moving steps, measured 0.020 against 0.050 (lane
    change: it steers at most 0.054 1/m through arcs of 0.164) and 0.007 against 0.011 (the
    road bend): the pure-pursuit preview is the closer one by > 25 % on both; and
    ``estimator.preview_filter`` names its values."""
    from rollover_gym.envs.env import SprayerRolloverEnv
    from rollover_gym.envs.preview import PREVIEW_ANTICIPATION, pure_pursuit_curvature
    from rollover_gym.params import ParameterError
    for name in ("gen_acc_s7_008", "road_L_13kmh_empty"):
        env = SprayerRolloverEnv(scenario=name, action_mode="residual")
        env.reset(seed=0)
        err = {"anticipate": [], "pure_pursuit": []}
        for _ in range(600):
            _, _, term, trunc, _ = env.step(np.zeros(3, np.float32))
            if term or trunc:
                break
            v = env._meas["speed_mps"]
            if v < 1.0:
                continue
            ld = env.driver.lookahead_m(v)
            steered = math.tan(env.sim.steer_rad) / env.sim.mp.wheelbase_m
            ahead = min(env._s + PREVIEW_ANTICIPATION * ld, env.route.length_m)
            err["anticipate"].append(float(env.route.curvature_at(ahead)) - steered)
            err["pure_pursuit"].append(
                float(pure_pursuit_curvature(env.route, env._s, 1, ld)[0]) - steered)
        env.close()
        rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
        assert len(err["anticipate"]) > 200
        assert rms["pure_pursuit"] < 0.75 * rms["anticipate"], (name, rms)
    with pytest.raises(ParameterError, match="preview_filter = 'x'; allowed"):
        SprayerRolloverEnv(scenario="smoke_uturn", config={"estimator": {"preview_filter": "x"}})
