"""The MPC's path keeping (issue 16.4, ``controllers/mpc/path_keeping.py``): the soft
corridor, the terminal set and the preview at the plan's speeds. Off by default (it
changes nothing then, bit for bit); on, the MPC keeps a 90 deg bend it used to widen."""

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode
from controllers.mpc.path_keeping import (CORRIDOR_WIDENING, PREVIEW_MIN_SPEED_MPS,
                                          corridor_half_widths, positions_ahead)
from controllers.registry import make_controller
from rollover_gym.params import ParameterError
from test_mpc_solvers import _active_problem, _solve

ID = rollover_gym.ENV_ID


def test_the_corridor_widens_only_outside_it():
    assert np.all(corridor_half_widths(5, 0.3, -0.2) == 0.3)
    w = corridor_half_widths(5, 0.3, -1.3)      # 1 m outside: 0.3 + 3 x 1.0
    assert w.shape == (5,) and w[0] == pytest.approx(0.3 + CORRIDOR_WIDENING * 1.0)


def test_the_preview_points_follow_the_plans_speeds():
    """At a constant speed the old formula (the default MPC's); with a plan, its speeds,
    floored at a crawl; a stop does not freeze the preview."""
    const = positions_ahead(4, 0.15, 6.0)
    assert np.array_equal(const, np.cumsum(np.full(4, 0.15 * 6.0)) - 0.15 * 6.0)
    plan = positions_ahead(4, 0.15, 6.0, [6.0, 4.0, 0.0, 0.0, 0.0])
    assert plan == pytest.approx([0.0, 0.9, 0.9 + 0.6, 1.5 + 0.15 * PREVIEW_MIN_SPEED_MPS])


def test_path_keeping_is_an_option_checked_by_name():
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.corridor_m"):
        MPCController(env, path_keeping=True, corridor_m=0.0)
    ctl = make_controller("mpc(path_keeping=true,corridor_m=0.4,corridor=100)", env)
    assert ctl.path_keeping and ctl.corridor_m == 0.4 and ctl.weights.corridor == 100
    assert "se" not in MPCController(env).model.X.slices      # off: the old problem
    env.close()


def test_the_stagewise_nlp_has_the_flat_nlps_optimum_with_path_keeping():
    """The corridor and terminal rows are the same problem in both layouts (as
    test_mpc_solvers' check without them, same tolerances), on a plan that uses them:
    the terminal set binds (slack or a slower end than without it)."""
    env = gym.make(ID, scenario="smoke_uturn")
    flat = MPCController(env, path_keeping=True)
    stage = MPCController(env, solver="fatrop", path_keeping=True)
    P = _active_problem(flat, env)
    sl = flat.model.P.slices
    P[sl["kappa_term"]] = 0.12                   # a tight bend beyond the horizon
    z_f, J_f = _solve(flat.model, flat._solver_cold, P)
    z_s, J_s = _solve(stage.model, stage._solver_cold, P)
    for name in ("vc", "dc", "hc", "v", "ey", "epsi", "s", "se"):
        a, b = z_f[flat.model.X.slices[name]], z_s[stage.model.X.slices[name]]
        assert np.abs(a - b).max() < 1e-3, name
    assert J_s == pytest.approx(J_f, rel=1e-4, abs=1e-4)
    plain = MPCController(env)
    z_p, _ = _solve(plain.model, plain._solver_cold, _active_problem(plain, env))
    v_end = z_f[flat.model.X.slices["v"]][-1]
    assert v_end < z_p[plain.model.X.slices["v"]][-1] - 0.3    # slows for the bend ahead
    env.close()


def _episode(spec, scenario="acc_road_90deg_25kmh_full"):
    env = gym.make(ID, scenario=scenario)
    tr = run_episode(env, make_controller(spec, env), seed=0)
    d = env.unwrapped.route.distances([t["x_m"] for t in tr], [t["y_m"] for t in tr])
    worst = max(max(abs(t["ltr_la_true"]), abs(t["ltr_lo_true"])) for t in tr)
    env.close()
    return tr[-1], float(d.max()), worst


def test_path_keeping_keeps_the_90deg_bend_free_steering_widens():
    """``acc_road_90deg_25kmh_full`` (R 7 m at 25 km/h), seed 0: the MPC with free steering
    and no speed profile (the default before decision 64) widens the bend to 2.9 m off the
    path; with path keeping (path weight 2) 1.4 m (measured 2026-12-17). Asserted: at most
    0.75 x the free MPC's error, the end reached, no event, the true |LTR| within the cost
    limit 0.8. (The default MPC keeps this bend by slowing, not by a path term:
    tests/test_speed_profile.py.)"""
    free = "steering=free,speed_profile=0"
    last_d, err_d, _ = _episode(f"mpc({free})")
    last_k, err_k, worst_k = _episode(f"mpc(path_keeping=true,path=2,{free})")
    assert err_k <= 0.75 * err_d, (err_k, err_d)
    assert last_k["is_success"] and worst_k <= 0.8
    assert not (last_k["tip_up"] or last_k["rollover"] or last_k["boom_strike"])


def test_the_stall_guard_releases_a_standing_machine_once_it_should():
    """Standing (measured and commanded < 0.2 m/s) for 2 s while the driver wants > 1 m/s
    releases the path terms for 8 m of travel; a recovery stop (``held``) or a driver who
    wants to stop never does; the release ends after the distance."""
    from controllers.mpc.path_keeping import (RELEASE_M, RELEASED_PATH_WEIGHT, STALL_S,
                                              StallGuard, path_term_parameters)
    dt = 0.05
    g = StallGuard(dt)
    steps = int(round(STALL_S / dt))
    assert not any(g.update(0.0, 0.0, 5.0, held=True) for _ in range(3 * steps))
    assert not any(g.update(0.0, 0.0, 0.5, held=False) for _ in range(3 * steps))
    out = [g.update(0.0, 0.0, 5.0, held=False) for _ in range(steps)]
    assert out[-1] and not any(out[:-1]) and g.releases == 1
    moving = [g.update(2.0, 2.0, 5.0, held=False) for _ in range(int(RELEASE_M / (2.0 * dt)) + 2)]
    assert moving[0] and not moving[-1]
    w, corridor = path_term_parameters(StallGuard(dt), 4, 0.3, 2.0, 0.1, 3.0, 3.0, 5.0, False)
    assert w == [2.0] and np.all(corridor == 0.3)
    g2 = StallGuard(dt)
    for _ in range(steps - 1):
        g2.update(0.0, 0.0, 5.0, False)
    w, corridor = path_term_parameters(g2, 4, 0.3, 2.0, 1.5, 0.0, 0.0, 5.0, False)
    assert w == [RELEASED_PATH_WEIGHT] and corridor.min() > 100


def test_the_yaw_gain_follows_the_measured_ratio_while_turning():
    """Turning at 5 m/s on 0.2 rad while yawing 0.8 x the kinematic rate: the gain settles
    at 0.8 (1 s low-pass); standing, or driving straight, it relaxes back to 1; a ratio
    beyond YAW_GAIN_RANGE is clipped."""
    from controllers.mpc.path_keeping import YAW_GAIN_RANGE, YawGainObserver
    L, dt = 3.6, 0.05
    obs = YawGainObserver(dt, L)
    r_kin = 5.0 * np.tan(0.2) / L
    for _ in range(200):
        g = obs.update(5.0, 0.2, 0.8 * r_kin)
    assert g == pytest.approx(0.8, abs=0.01)
    for _ in range(400):
        g = obs.update(5.0, 0.0, 0.0)
    assert g == pytest.approx(1.0, abs=0.01)
    for _ in range(200):
        g = obs.update(5.0, 0.2, 3.0 * r_kin)
    assert g == pytest.approx(YAW_GAIN_RANGE[1], abs=0.01)


def test_the_excess_spread_ignores_a_model_that_reads_more():
    """``spread_mode="excess"``: where the model reads more |LTR| than the estimate (a
    bend's entry: the kinematic yaw leads the machine's) the constraint is not tightened;
    the default spread tightens by 2 sigma of any offset."""
    from controllers.mpc.feedback import OffsetFeedback
    rng = np.random.default_rng(0)
    spread, excess = (OffsetFeedback(0.05, 0.3, 0.25, "one_sided", m) for m in ("spread", "excess"))
    for _ in range(40):
        model = 0.5 + 0.05 * np.clip(rng.standard_normal(), -3, 3)
        est = (0.3, 0.0)                            # the model reads 0.05-0.35 more
        _, t_spread = spread.update(est, (model, 0.0))
        _, t_excess = excess.update(est, (model, 0.0))
    assert t_spread[0] > 0.05 and t_excess[0] == 0.0
    for _ in range(40):                             # the estimate reads 0.1 more
        _, t_excess = excess.update((0.6, 0.0), (0.5, 0.0))
    assert t_excess[0] == pytest.approx(0.2, abs=0.01)


def test_mpc_keep_is_the_named_opt_in_variant():
    env = gym.make(ID, scenario="smoke_uturn")
    ctl = make_controller("mpc_keep", env)
    assert ctl.path_keeping and ctl.boom_clearance and ctl.feedback.spread_mode == "excess"
    assert ctl.weights.path == 2.0
    with pytest.raises(ParameterError, match="mpc.spread_mode"):
        MPCController(env, spread_mode="wide")
    from controllers.registry import OPT_IN_CONTROLLERS, available_controllers
    assert "mpc_keep" in OPT_IN_CONTROLLERS and "mpc_keep" not in available_controllers()
    env.close()


def test_mpc_keep_completes_the_road_uturn_on_the_tramline():
    """``acc_road_uturn_25kmh_full_high`` (R 8 m at 25 km/h, full tank, boom high), seed 0:
    the default MPC is safe but 2.6 m off the path; ``mpc_keep`` a safe completion (the end
    reached within 1 m of the path, no event, true |LTR| <= 0.8): measured 0.54 m, 0.71,
    18.4 s (the oracle 18.2 s), 2026-12-17."""
    last, err, worst = _episode("mpc_keep", "acc_road_uturn_25kmh_full_high")
    assert last["is_success"] and err <= 1.0 and worst <= 0.8
    assert not (last["tip_up"] or last["rollover"] or last["boom_strike"])


def test_a_crawl_with_room_below_the_limit_is_a_stall_too():
    """Crawling (< 1 m/s and < 0.3 x the intent) for 2 s releases the path terms while the
    plan's |LTR| is > 0.2 below the limit; a crawl the load transfer asks for (room 0.1)
    never does."""
    from controllers.mpc.path_keeping import STALL_S, StallGuard
    dt = 0.05
    steps = int(round(STALL_S / dt))
    tight, roomy = StallGuard(dt), StallGuard(dt)
    assert not any(tight.update(0.5, 0.5, 5.0, False, ltr_room=0.1) for _ in range(3 * steps))
    out = [roomy.update(0.5, 0.5, 5.0, False, ltr_room=0.4) for _ in range(steps)]
    assert out[-1] and not any(out[:-1])


def test_the_denoised_spread_drops_white_noise_and_keeps_a_drifting_offset():
    """``spread_mode="denoised"``: sensor noise on the estimate (white, sigma 0.03: a 32 %
    uphill start's LTR_Lo jitter) tightened the default by 2 sigma = 0.06 with no model
    error at all; the denoised spread removes the white part (var(diff)/2) and keeps an
    offset that drifts over the window (a ramp of 0.2 over 2 s: its std 0.058)."""
    from controllers.mpc.feedback import OffsetFeedback, denoised_spread
    rng = np.random.default_rng(1)
    spread, den = (OffsetFeedback(0.05, 0.3, 0.25, "two_sided", m) for m in ("spread", "denoised"))
    for _ in range(40):
        est = (0.3 + 0.03 * rng.standard_normal(), 0.0)
        _, t_spread = spread.update(est, (0.3, 0.0))
        _, t_den = den.update(est, (0.3, 0.0))
    assert t_spread[0] > 0.045 and t_den[0] < 0.02
    ramp = np.linspace(0.0, 0.2, 40)[:, None]
    assert denoised_spread(ramp)[0] == pytest.approx(np.std(ramp), rel=0.01)
    noisy_ramp = ramp + 0.01 * rng.standard_normal(ramp.shape)
    assert denoised_spread(noisy_ramp)[0] == pytest.approx(np.std(ramp), rel=0.1)
