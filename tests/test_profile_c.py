"""The compiled steered speed profile (controllers/_profile.c on the CasADi-generated steady
turn of estimator/codegen.py) against the numpy function, its reference
(``controllers.speed_profile.COMPILED_PROFILE = False``): the same speeds.

The tolerance is 1e-9 m/s: on this project's machine the two are identical (== in every
draw below); numpy's vectorised trigonometry may differ from the C library's by an ulp on
other CPUs, which moves a speed by ~1e-15 m/s (the result is continuous in the margins:
a grid speed that flips at a margin of 0 gives the same chord's crossing). A wrong branch
(a bend's relaxation, the exit's counter-steer, the scan's stop) moves speeds by >= 1e-3.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import speed_profile
from controllers.mpc import speed_cap
from estimator.params import ParamMaps

MAPS = ParamMaps.load()
RATE = math.radians(20.0)           # the machine's steering rate (params: steer_rate_radps)
STEER_MAX = math.radians(35.0)
KW = dict(step_m=1.0, wheelbase_m=3.6, steer_max_rad=STEER_MAX, rate_radps=RATE)
TOL_MPS = 1e-9


def _both(monkeypatch, *args, **kw):
    """(compiled, numpy) steered admissible speeds of the same call."""
    out = []
    for compiled in (True, False):
        monkeypatch.setattr(speed_profile, "COMPILED_PROFILE", compiled)
        out.append(speed_profile.steered_admissible_speeds(*args, **kw))
    return out


def _random_path(rng, n: int) -> np.ndarray:
    """Straights with up to three arcs (R >= 3.3 m, either sign, 1-30 m long, overlapping)."""
    kappa = np.zeros(n)
    for _ in range(int(rng.integers(0, 4))):
        a = int(rng.integers(0, n))
        kappa[a:a + int(rng.integers(1, 30))] += rng.uniform(-0.3, 0.3)
    return kappa


def test_the_extension_is_built():
    """An install with a C compiler builds it (optional in pyproject: without one the numpy
    profile runs); this project's CI has one."""
    assert speed_profile._compiled is not None


def test_random_profiles_equal_the_numpy_reference(monkeypatch):
    """400 draws: machine states of the calibrated maps, paths of 1-90 points, banks held or
    changing along the path, the steering now, the offset's bias, the roughness term, the
    exit's correction off / half / full."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(400):
        p = MAPS.at(float(rng.uniform(0.0, 1.0)), False,
                    float(rng.uniform(*MAPS.x_range(False))))
        n = int(rng.integers(1, 90))
        kappa = _random_path(rng, n)
        bank = (float(rng.uniform(-0.3, 0.3)) if rng.random() < 0.3
                else rng.uniform(-0.3, 0.3) + np.cumsum(rng.normal(0.0, 0.01, n)))
        kw = dict(KW, steer0_rad=float(rng.uniform(-0.6, 0.6)), bias=float(rng.normal(0, 0.05)),
                  rough=float(rng.uniform(0.0, 0.05)) * int(rng.integers(0, 2)),
                  counter_steer=float(rng.choice([0.0, 0.5, 1.0])))
        c, ref = _both(monkeypatch, p, float(rng.uniform(0.5, 8.0)), kappa, bank,
                       float(rng.uniform(0.3, 0.8)), **kw)
        worst = max(worst, float(np.max(np.abs(c - ref))))
    assert worst <= TOL_MPS


def test_each_branch_equals_the_reference(monkeypatch):
    """The lane change's unreached arcs (relaxed: above the path's steady turn), a 90 deg
    bend's exit with the counter-steer (below the speeds without it), a scalar bank, one
    point, a bank beyond the target (0 everywhere) and a straight (v_max everywhere)."""
    p = MAPS.at(1.0, False, 0.6)
    lane = np.r_[np.zeros(10), np.full(3, -1 / 6), np.full(6, 1 / 6), np.full(3, -1 / 6),
                 np.zeros(20)]
    c, ref = _both(monkeypatch, p, 6.94, lane, 0.0, 0.6, steer0_rad=0.0, **KW)
    assert np.max(np.abs(c - ref)) <= TOL_MPS
    assert c.min() > speed_profile.admissible_speeds(p, 6.94, lane, 0.0, 0.6).min() + 1.0
    bend = np.r_[np.zeros(5), np.full(12, 0.12), np.zeros(30)]
    bank = np.full(bend.size, -0.15)
    exit_c, ref = _both(monkeypatch, p, 6.94, bend, bank, 0.6, steer0_rad=0.0,
                        counter_steer=1.0, **KW)
    plain, _ = _both(monkeypatch, p, 6.94, bend, bank, 0.6, steer0_rad=0.0, **KW)
    assert np.max(np.abs(exit_c - ref)) <= TOL_MPS
    assert np.any(exit_c[17:] < plain[17:] - 0.1)          # the counter-steer bound them
    for args in ((6.94, np.array([0.05]), 0.1, 0.6), (6.94, bend, 0.45, 0.3),
                 (6.94, np.zeros(20), 0.0, 0.6)):
        c, ref = _both(monkeypatch, p, *args, steer0_rad=0.1, **KW)
        assert np.max(np.abs(c - ref)) <= TOL_MPS
    assert np.all(c == 6.94)
    c, _ = _both(monkeypatch, p, 6.94, bend, 0.45, 0.3, steer0_rad=0.1, **KW)
    assert np.all(c == 0.0)


def test_non_finite_inputs_give_the_references_speeds(monkeypatch):
    """A NaN or inf curvature or bank (a corrupt preview) gives what the numpy reference
    gives, element for element (the C propagates NaN as numpy's maximum, minimum and clip
    do): the NaN point admits 0 m/s in both (a NaN margin is not kept: the safe side); a
    bank beyond the machine's capacity, 0 everywhere."""
    p = MAPS.at(0.8, False, 0.5)
    bend = np.r_[np.zeros(5), np.full(8, 0.1), np.zeros(10)]
    cases = ((np.r_[np.zeros(5), np.nan, bend[6:]], 0.1),
             (bend, np.r_[np.zeros(10), np.nan, np.zeros(12)]),
             (np.r_[np.zeros(5), np.inf, np.zeros(10)], 0.0), (np.zeros(10), 1.5))
    with np.errstate(all="ignore"):
        for kappa, bank in cases:
            c, ref = _both(monkeypatch, p, 6.94, kappa, bank, 0.6, steer0_rad=0.1,
                           counter_steer=1.0, **KW)
            assert np.array_equal(c, ref, equal_nan=True)
            if np.isnan(np.sum(kappa) + np.sum(bank)):
                assert c[np.isnan(kappa + bank)] == pytest.approx(0.0)
    assert np.all(c == 0.0)


def test_the_mpc_speed_caps_in_an_episode_equal_the_reference(monkeypatch):
    """:func:`controllers.mpc.speed_cap.speed_caps` as the MPC calls it (the path's
    preview, the bank turned with its heading, the exit's correction) 2 s before the lane
    change of ``gen_acc_s3_001`` and in it."""
    env = gym.make(rollover_gym.ENV_ID, scenario="gen_acc_s3_001", action_mode="absolute")
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    m = u.control_context().machine
    ix = u.control_context().obs_index
    for t in range(200):
        obs, _, _, _, info = env.step(np.asarray(info["driver_action"], dtype=np.float32))
        if t not in (120, 160, 199):
            continue
        p = u.vehicle_params(float(obs[ix["tank_fill"]]), float(obs[ix["cylinder_output_m"]]))
        caps = []
        for compiled in (True, False):
            monkeypatch.setattr(speed_profile, "COMPILED_PROFILE", compiled)
            caps.append(speed_cap.speed_caps(
                u, p, np.arange(1, 21) * 0.15 * 6.0, 6.26, float(obs[ix["steer_rad"]]),
                (float(obs[ix["roll_rad"]]), float(obs[ix["pitch_rad"]])), 0.6, 0.6, 6.94,
                m.wheelbase_m, steer_max_rad=m.steer_max_rad,
                steer_rate_radps=m.steer_rate_radps, counter_steer=speed_cap.EXIT_CORRECTION))
        assert np.max(np.abs(caps[0] - caps[1])) <= TOL_MPS
    env.close()


def test_bad_buffers_are_refused_by_name():
    """The extension's own checks (the wrapper always hands it float64 arrays)."""
    f = speed_profile._compiled.steered_speeds
    u, k, out = np.linspace(0.0, 7.0, 29), np.zeros(5), np.empty(5)
    rest = [7.0, 0.6, 0.0, 1.0, 3.6, STEER_MAX, RATE, 0.0, 0.0, 0.05, 0.0, 4.0, 1.2, 0.01, 0.02]
    rest += [2.0, 9000.0, 4e6, 1e5, 2e4, 6e4, 7e4, 2.1, 2.1]
    with pytest.raises(TypeError, match="kappa must be a contiguous float64"):
        f(u, k.astype(np.float32), k, out, *rest)
    with pytest.raises(ValueError, match="alpha and out the length of kappa"):
        f(u, k, np.zeros(4), out, *rest)
    with pytest.raises(ValueError, match="u_grid needs >= 2 speeds"):
        f(u[:1], k, k, out, *rest)
