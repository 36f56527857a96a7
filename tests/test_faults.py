"""Sensor faults on a schedule (issue 13): the estimator never raises or emits NaN, says
which channel is at fault, and recovers within 1 s after the fault ends."""

import math

import numpy as np
import pytest

from rollover_gym.envs.env import SprayerRolloverEnv
from rollover_gym.params import ParameterError
from rollover_gym.scenarios import ScenarioError, load
from rollover_gym.sim import SensorConfig
from rollover_gym.sim.faults import FaultInjector, SensorFault

SCENARIO = "smoke_uturn"          # 10 km/h into a U-turn: the estimate moves
START_S, DURATION_S = 6.0, 2.0
RECOVERY_S = 1.0                   # the bound


def _run(faults=()):
    """(t, LTR_La estimate, quality, faults) over the first 14 s, driver only."""
    env = SprayerRolloverEnv(scenario=SCENARIO,
                             config={"sensors": {"faults": [f.__dict__ for f in faults]}})
    _, info = env.reset(seed=3)
    rows = []
    while env.unwrapped.sim.t_s < 14.0:
        _, _, term, trunc, info = env.step(info["driver_action"])
        rows.append((env.unwrapped.sim.t_s, info["ltr_la"], info["estimate_quality"],
                     info["estimate_faults"]))
        assert not (term or trunc)
    env.close()
    return rows


@pytest.fixture(scope="module")
def clean():
    return _run()


@pytest.mark.parametrize("fault,flagged", [
    (SensorFault("nan", ("yaw_rate_radps", "acc_y_mps2"), START_S, DURATION_S), True),
    (SensorFault("dropout", ("roll_rad",), START_S, DURATION_S), True),
    (SensorFault("stuck", ("yaw_rate_radps",), START_S, DURATION_S), True),
    (SensorFault("bias", ("roll_rad",), START_S, DURATION_S, value=0.05), False),
    (SensorFault("outage", (), START_S, DURATION_S), True),
])
def test_each_fault_kind_is_survived_flagged_and_recovered(clean, fault, flagged):
    rows = _run([fault])
    t = np.array([r[0] for r in rows])
    la = np.array([r[1] for r in rows])
    la0 = np.array([r[1] for r in clean])
    assert np.all(np.isfinite(la)), "the estimate never reads NaN"
    during = (t >= START_S + 1.05) & (t < START_S + DURATION_S)
    if flagged:            # past the stuck detector's 1 s, every kind but a bias is seen
        assert all(r[2] < 1.0 and r[3] for r, d in zip(rows, during) if d), fault.kind
        assert set(rows[int(np.argmax(during))][3].split(",")) & set(fault.affected)
    after = t >= START_S + DURATION_S + RECOVERY_S
    assert np.abs(la[after] - la0[after]).max() < 0.03, fault.kind
    assert all(r[2] == 1.0 for r, a in zip(rows, after) if a)
    before = t < START_S
    assert np.array_equal(la[before], la0[before])      # nothing happens before


def test_a_bias_step_moves_the_estimate_while_it_lasts(clean):
    """A bias step is not detectable from one IMU (no redundancy): it degrades the
    estimate for its duration (0.05 rad on the roll: ~0.04 of LTR_La), then recovers."""
    rows = _run([SensorFault("bias", ("roll_rad",), START_S, DURATION_S, value=0.05)])
    t = np.array([r[0] for r in rows])
    d = np.abs(np.array([r[1] for r in rows]) - np.array([r[1] for r in clean]))
    assert d[(t > START_S + 0.5) & (t < START_S + DURATION_S)].mean() > 0.02


def test_fault_schedule_is_validated_by_name():
    with pytest.raises(ParameterError, match="kind = 'smoke' is unknown"):
        SensorFault("smoke", ("roll_rad",))
    with pytest.raises(ParameterError, match=r"unknown channel\(s\) \['roll'\]"):
        SensorFault("nan", ("roll",))
    with pytest.raises(ParameterError, match="duration_s = 0 must be a finite number > 0"):
        SensorFault("nan", ("roll_rad",), 1.0, 0)
    with pytest.raises(ParameterError, match="unknown key"):
        SensorConfig(faults=[{"kind": "nan", "channels": ["roll_rad"], "when": 3}])


def test_injector_kinds_on_one_sample():
    meas = {"t_s": 1.0, "roll_rad": 0.1, "yaw_rate_radps": 0.2, "rtk_x_m": 5.0,
            "vel_lat_mps": 0.1}
    inj = FaultInjector([SensorFault("stuck", ("roll_rad",), 0.5, 2.0),
                         SensorFault("bias", ("yaw_rate_radps",), 0.0, 5.0, 0.5),
                         SensorFault("outage", (), 1.0, 1.0)])
    out = inj.apply(meas)
    assert out["roll_rad"] == 0.1 and out["yaw_rate_radps"] == 0.7
    assert math.isnan(out["rtk_x_m"]) and math.isnan(out["vel_lat_mps"])
    assert inj.apply(dict(meas, t_s=1.5, roll_rad=0.3))["roll_rad"] == 0.1     # stuck
    assert inj.apply(dict(meas, t_s=2.6, roll_rad=0.3))["roll_rad"] == 0.3     # over
    assert meas["roll_rad"] == 0.1                                  # the input untouched


def test_scenario_files_carry_a_fault_schedule(tmp_path):
    base = load(SCENARIO).raw
    import yaml
    p = tmp_path / "faulty.yaml"
    p.write_text(yaml.safe_dump(dict(base, name="faulty", sensor_faults=[
        {"kind": "nan", "channels": ["yaw_rate_radps"], "start_s": 2.0, "duration_s": 0.5}])))
    sc = load(str(p))
    assert sc.sensor_faults == (SensorFault("nan", ("yaw_rate_radps",), 2.0, 0.5),)
    p.write_text(yaml.safe_dump(dict(base, name="faulty", sensor_faults=[{"kind": "x"}])))
    with pytest.raises(ScenarioError, match=r"sensor_faults\[0\]"):
        load(str(p))


def test_bench_feeds_a_fault_schedule_and_refuses_a_bad_one(tmp_path, capsys):
    import json

    from rollover_gym.cli import main
    faults = tmp_path / "faults.yaml"
    faults.write_text("- {kind: nan, channels: [yaw_rate_radps], start_s: 1.0, duration_s: 0.5}\n")
    out = tmp_path / "b"
    args = ["bench", "--suite", "smoke", "--quick", "--controllers", "driver", "--workers", "1",
            "--no-progress", "--out", str(out)]
    assert main(args + ["--sensor-faults", str(faults)]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["arguments"]["sensor_faults"] == [
        {"kind": "nan", "channels": ["yaw_rate_radps"], "start_s": 1.0, "duration_s": 0.5,
         "value": 0.0}]
    faults.write_text("- {kind: nan, channels: [yaw], start_s: 1.0}\n")
    assert main(args + ["--sensor-faults", str(faults)]) == 2
    assert "sensor_faults[0]" in capsys.readouterr().err


def test_a_standstill_speed_of_exactly_zero_is_not_stuck():
    """A wheel-speed encoder reads exactly 0 when parked while the IMU noise moves the
    other channels: not a stuck sensor; a frozen moving reading is."""
    from estimator.measurement import StuckDetector
    det = StuckDetector()
    rng = np.random.default_rng(0)
    base = {"acc_x_mps2": 0.0, "acc_y_mps2": 0.0, "yaw_rate_radps": 0.0, "roll_rad": 0.0,
            "pitch_rad": 0.0}
    flagged = set()
    for i in range(40):
        z = {k: float(rng.normal(0, 0.01)) for k in base} | {"t_s": 0.05 * i, "speed_mps": 0.0}
        flagged |= set(det.update(z))
    assert not flagged
    det = StuckDetector()
    for i in range(40):
        z = {k: float(rng.normal(0, 0.01)) for k in base} | {"t_s": 0.05 * i, "speed_mps": 3.0}
        flagged |= set(det.update(z))
    assert flagged == {"speed_mps"}
