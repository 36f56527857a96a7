"""The estimator's online CoG-height correction from the suspension (issue 13: the seed's
Figure 12 offset; estimator/offset.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from estimator.ltr import LTREstimator
from estimator.measurement import suspension_angles
from estimator.offset import (RATE_MAX, REF_MIN, SCALE_RANGE, TAU_S, HeightCorrector,
                              suspension_ltr)
from estimator.params import ParamMaps
from rollover_gym.envs.config import EstimatorConfig
from rollover_gym.params import ParameterError
from rollover_gym.sim import Command, SimConfig, SprayerSim, TerrainConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from estimator_report import ScaledMaps  # noqa: E402

MAPS = ParamMaps.load()


def _model_ltr(true_ltr: float, h_factor: float, scale: float) -> float:
    """A model whose LTR grows as H^2 with H = map (h_factor x true) x scale."""
    return true_ltr * (h_factor * scale) ** 2


@pytest.mark.parametrize("h_factor", [0.9, 1.1])
def test_the_correction_converges_to_the_h_that_agrees(h_factor):
    """Synthetic: the suspension reads the true 0.4, the model's H is 10 % off. After
    4 TAU_S of quasi-static load transfer the scale is within 1 % of 1 / h_factor, and it
    approached it as a first-order lag (63 % after ~TAU_S)."""
    hc = HeightCorrector()
    dt, n = 0.05, int(4 * TAU_S / 0.05)
    after_tau = None
    for i in range(n):
        hc.update(_model_ltr(0.4, h_factor, hc.scale), 0.4, dt, trusted=True)
        if after_tau is None and i * dt >= TAU_S + 0.5:      # + the filters' start
            after_tau = hc.scale
    target = 1.0 / h_factor
    assert abs(hc.scale - target) < 0.01 * target, hc.scale
    frac = (after_tau - 1.0) / (target - 1.0)
    assert 0.5 < frac < 0.8, frac


@pytest.mark.parametrize("case", ["untrusted", "small", "sign", "none"])
def test_the_correction_learns_only_from_quasi_static_trusted_samples(case):
    hc = HeightCorrector()
    dt = 0.05
    for _ in range(400):
        ref = 0.4
        if case == "small":
            ref = 0.8 * REF_MIN
        model = 0.3 if case != "sign" else -0.3
        hc.update(model, None if case == "none" else ref, dt, trusted=case != "untrusted")
    assert hc.scale == 1.0 and hc.gated_s == 0.0


def test_a_fast_changing_load_transfer_is_not_learnt_from(monkeypatch):
    """The suspension rings (heave and roll modes ~1.2 Hz, bumps): only samples that change
    slower than RATE_MAX count. A 0.25 x sin(8 t) swing around 0.4 (0.49/s after the
    0.5 s low-pass) is learnt from near its peaks only (43 % of the time); without the
    gate, all the time."""
    def gated(rate_max):
        monkeypatch.setattr("estimator.offset.RATE_MAX", rate_max)
        hc = HeightCorrector()
        for i in range(400):
            ref = 0.4 + 0.25 * math.sin(8.0 * i * 0.05)
            hc.update(0.9 * ref, ref, 0.05, trusted=True)
        return hc.gated_s
    assert gated(RATE_MAX) < 0.5 * 20.0
    assert gated(1e9) > 0.9 * 20.0


def test_the_correction_is_bounded_and_its_start_checked():
    hc = HeightCorrector()
    for _ in range(20000):                   # the model reads 4x the suspension for ever
        hc.update(0.6, 0.15, 0.05, trusted=True)
    assert hc.scale == SCALE_RANGE[0]
    with pytest.raises(ValueError, match=r"height_scale = 2.0 is outside the allowed range"):
        HeightCorrector(2.0)
    with pytest.raises(ValueError, match="offset_correction = 'bellows' is unknown"):
        LTREstimator(MAPS, offset_correction="bellows")
    with pytest.raises(ValueError, match="height_scale = 0.5 is outside"):
        LTREstimator(MAPS, height_scale=0.5)
    with pytest.raises(ParameterError, match="estimator.offset_correction"):
        EstimatorConfig(offset_correction="on")
    with pytest.raises(ParameterError, match=r"estimator.height_scale = 1.5 is outside"):
        EstimatorConfig(height_scale=1.5)


@pytest.mark.parametrize("fill,folded,roll_deg", [(0.0, True, 8.0), (1.0, False, 8.0),
                                                  (1.0, True, 14.0)])
def test_the_suspension_reads_the_tilt_tables_load_transfer(fill, folded, roll_deg):
    """The H-free reading the correction learns from, against the simulator's strain
    gauges on the tilt table (3 deg pitch), noise on, both averaged over the same 8 s (the
    full tank's slosh still swings LTR_La by +-0.02 after 8 s). With the exact channels it
    follows the truth within 0.001 through the slosh; the bound 0.01 is the bellows' noise
    averaged. At 14 deg (25 %) without the cos(bank) the reading was 0.968 of the truth
    (-0.014): the bound fails there without it. (In motion on the campaign: ratio
    0.97-1.01, RMS 0.02-0.03.)"""
    sim = SprayerSim(SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=1.3,
                               settle_s=0.0, ctrl_hz=40), seed=3)
    sim.set_platform_tilt(math.radians(roll_deg), math.radians(3.0))
    refs, truth = [], []
    for i in range(40 * 16):
        tr = sim.step(Command(0.0, 0.0, 1.3))
        if i >= 40 * 8:
            m = sim.read_sensors()
            p = MAPS.at(m["tank_fill"], folded, m["cylinder_output_m"])
            roll, _ = suspension_angles([m[f"bellows_{c}_m"] for c in ("fl", "fr", "rl", "rr")],
                                        p.T_l + p.T_r, p.L_f + p.L_r)
            refs.append(suspension_ltr(roll, p.lean_body, p.lean_tyre,
                                       math.radians(roll_deg)))
            truth.append(tr.ltr_la)
    sim.close()
    assert np.mean(np.abs(truth)) > 0.2
    assert abs(np.mean(refs) - np.mean(truth)) < 0.01, (np.mean(refs), np.mean(truth))
    assert suspension_ltr(roll, 0.04, 0.04) is None      # no suspension compliance mapped


def _contour(h_factor: float, correction: str, bellows: bool = True, seconds: float = 30.0):
    """Contour drive at 8 km/h on a smooth 25 % cross-slope, full tank, boom unfolded,
    with the maps' H off by h_factor: (mean |est| / mean |true| over the last 10 s, the
    estimator)."""
    cfg = SimConfig(terrain=TerrainConfig(kind="plane", cross_slope_pct=25.0), tank_fill=1.0,
                    boom_folded=False, boom_height_m=1.0, ctrl_hz=20)
    sim = SprayerSim(cfg, seed=1)
    maps = MAPS if h_factor == 1.0 else ScaledMaps(MAPS, "H", h_factor)
    est = LTREstimator(maps, boom_folded=False, offset_correction=correction)
    e_la, t_la = [], []
    for _ in range(int(seconds * 20)):
        tr = sim.step(Command(8 / 3.6, 0.0, 1.0))
        m = sim.read_sensors()
        if not bellows:
            m = {k: v for k, v in m.items() if not k.startswith("bellows_")}
        e = est.update(m)
        if tr.t_s > seconds - 10.0:
            e_la.append(e.ltr_la)
            t_la.append(tr.ltr_la)
    sim.close()
    return float(np.mean(np.abs(e_la)) / np.mean(np.abs(t_la))), est


@pytest.mark.parametrize("h_factor", [0.9, 1.1])
def test_a_wrong_cog_height_is_corrected_online(h_factor):
    """Measured (2026-12-17): maps' H x0.9 read 0.816 of the truth, x1.1 1.187; with the
    correction 0.989 / 1.006 over the last 10 s of 30 s, the scale 1.110 / 0.912 (ideal
    1.111 / 0.909). Bound: within 3 %, and at least 5x closer than without."""
    off, _ = _contour(h_factor, "off")
    on, est = _contour(h_factor, "suspension")
    assert abs(on - 1.0) < 0.03, on
    assert abs(est.height.scale * h_factor - 1.0) < 0.01, est.height.scale
    assert abs(on - 1.0) < abs(off - 1.0) / 5.0, (on, off)
    assert (est.height.scale - 1.0) * (h_factor - 1.0) < 0          # the right direction
    assert est.last.height_scale == est.height.scale


def test_the_correction_leaves_a_calibrated_machine_and_a_stream_without_bellows():
    """Calibrated maps: the ratio stays within 1.5 % and the scale within 1 % (measured
    0.998 with, 0.995 without, scale 1.001; 0.969 / 0.985 before the cos(bank) of the
    suspension's reading); without bellows nothing is learnt."""
    on, est = _contour(1.0, "suspension", seconds=20.0)
    assert abs(on - 1.0) < 0.015 and abs(est.height.scale - 1.0) < 0.01
    off_b, est_b = _contour(0.9, "suspension", bellows=False, seconds=10.0)
    assert est_b.height.scale == 1.0 and est_b.height.gated_s == 0.0


def test_the_estimate_command_corrects_a_logs_offset(tmp_path, capsys):
    """Offline (the seed's Figure 12 offset is a log's): the demo's log (bellows columns)
    on maps whose H is 10 % low. With --offset-correction the height_scale column rises
    above 1 and the scale learnt is logged; a start out of range is refused by name."""
    import json

    from rollover_gym.cli import main
    log = tmp_path / "demo.csv"
    assert main(["demo", "--out", str(tmp_path / "d.png"), "--log", str(log)]) == 0
    data = json.loads(Path(MAPS.source).read_text())
    for c in data["configurations"]:
        c["H_poly"] = [0.9 * v for v in c["H_poly"]]
    low = tmp_path / "low_h.json"
    low.write_text(json.dumps(data))
    outs = {}
    for mode in ("off", "suspension"):
        out = tmp_path / f"{mode}.csv"
        assert main(["estimate", str(log), "--out", str(out), "--params", str(low),
                     "--offset-correction", mode, "--no-progress"]) == 0
        cols = out.read_text().splitlines()
        k = cols[0].split(",").index("height_scale")
        outs[mode] = [float(r.split(",")[k]) for r in cols[1:]]
    assert set(outs["off"]) == {1.0}
    assert outs["suspension"][-1] > 1.02, outs["suspension"][-1]    # measured 1.111
    assert "CoG-height scale learnt: " in capsys.readouterr().out
    assert main(["estimate", str(log), "--out", str(tmp_path / "x.csv"),
                 "--height-scale", "2", "--no-progress"]) == 2
    assert "--height-scale = 2.0 is outside the allowed range" in capsys.readouterr().err
