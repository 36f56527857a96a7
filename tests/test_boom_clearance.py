"""The MPC's boom-ground clearance (issue 16.4, ``controllers/mpc/boom_clearance.py``):
the lag observer, the rows in both NLP layouts, and the closed loop on the U-turn across
30 % where the MPC with path keeping struck the boom without them."""

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController
from controllers.base import run_episode
from controllers.mpc.boom_clearance import (BOOM_LAG_TAU_S, CLEARANCE_MIN_M,
                                            BoomLagObserver, lag_step)
from test_mpc_solvers import _active_problem, _solve
from test_path_keeping import _episode

ID = rollover_gym.ENV_ID


def test_the_lag_observer_settles_at_rate_times_tau():
    """The ground's roll falling at a constant rate r: the lag settles at r tau (the
    first-order lag's steady state), as the prediction's recursion."""
    dt, rate = 0.05, -0.14
    obs = BoomLagObserver(dt)
    for k in range(200):
        lag = obs.update(rate * dt * k)
    assert lag == pytest.approx(-rate * BOOM_LAG_TAU_S, rel=0.05)
    assert lag_step(np, lag, 0.0, rate * dt, dt) == pytest.approx(lag, rel=0.01)
    obs.reset()
    assert obs.update(0.3) == 0.0               # the first reading sets the reference


def _low_tip_problem(mpc, env):
    """A plan that wants the boom down (reference 0.5 m) while the lower tip reads 0.5 m
    at a boom height h0, on a 20 % bank in a bend."""
    P = _active_problem(mpc, env)
    sl = mpc.model.P.slices
    P[sl["h_ref"]] = 0.5
    P[sl["boom"]] = [0.5, 0.0, 0.0]
    return P, float(P[sl["veh"]][7])


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_the_plan_keeps_the_lower_tip_above_the_minimum(solver):
    """Without the rows the plan lowers the boom towards 0.5 m; with them the predicted
    lower tip, 0.5 + (h - h0) - half-span x the lag change, stays >= 0.3 m (to 0.02 m:
    soft, the slack's weight), so the boom stays within 0.2 m of h0 or above."""
    env = gym.make(ID, scenario="acc_field_uturn_downhill_cross30")
    env.reset(seed=0)
    plain = MPCController(env, solver=solver)
    kept = MPCController(env, solver=solver, boom_clearance=True)
    P, h0 = _low_tip_problem(kept, env)
    z_k, _ = _solve(kept.model, kept._solver_cold, P)
    z_p, _ = _solve(plain.model, plain._solver_cold, _low_tip_problem(plain, env)[0])
    h_kept, h_plain = z_k[kept.model.X.slices["h"]], z_p[plain.model.X.slices["h"]]
    assert h_plain.min() < h0 - 0.4                      # it does want to lower it
    assert h_kept.min() >= h0 - (0.5 - CLEARANCE_MIN_M) - 0.02
    env.close()


def test_boom_clearance_stops_the_strike_of_the_path_keeping_mpc():
    """``acc_field_uturn_downhill_cross30``, seed 0: the MPC with path keeping (path
    weight 2) lowered the boom to ~1.2 m and struck it in the U-turn (true |LTR| 1.00,
    measured 2026-12-17); with the clearance rows: no strike, max |LTR| 0.64."""
    last, _, worst = _episode("mpc(path_keeping=true,path=2,boom_clearance=true)",
                              "acc_field_uturn_downhill_cross30")
    assert not (last["boom_strike"] or last["tip_up"] or last["rollover"])
    assert worst <= 0.8


def test_the_boom_guard_bounds_the_boom_command():
    """Below boom_guard_m of tip clearance the plan's boom command may not go below the
    height now; below CLEARANCE_MIN_M it must rise by the deficit (within the machine's
    range); above the guard, with a folded boom or the guard off, the bounds are as built."""
    from controllers.mpc.boom_clearance import guard_bounds
    idx = {"boom_tip_left_m": 0, "boom_tip_right_m": 1, "boom_folded": 2}
    lbz, ubz = np.zeros(6), np.full(6, 3.0)
    hc = np.array([2, 3, 4])

    def floor(tips, folded=0.0, guard=1.0, h_now=1.5):
        return guard_bounds(lbz, ubz, hc, np.array([*tips, folded]), idx, h_now, guard)
    assert floor((1.2, 1.5)) is lbz                     # the lower tip above the guard
    assert np.all(floor((0.6, 1.5))[hc] == 1.5)         # hold: never lower
    np.testing.assert_allclose(floor((1.5, 0.1))[hc], 1.5 + CLEARANCE_MIN_M - 0.1)
    assert np.all(floor((0.0, 0.0), h_now=2.9)[hc] == 3.0)   # within the range
    assert floor((0.1, 0.1), folded=1.0) is lbz
    assert floor((0.1, 0.1), guard=0.0) is lbz
    assert np.all(floor((0.6, 1.5))[[0, 1, 5]] == 0.0)   # only the boom command moves


def test_the_default_mpc_keeps_the_boom_off_the_30pct_slope():
    """acc_field_uturn_downhill_cross30 on the recalibrated maps: without the guard
    (boom_guard_m=0) the MPC lowered the boom to cut |LTR| while the lower tip fell 1.26 m
    in 1 s, struck and reached 0.86; with it (the default): no strike, 0.62 (0.79 since
    decision 84's line keeping, 2026-12-24: the machine brakes harder on the slope after
    the U-turn; still within the cost's limit 0.80, which is the bound here)."""
    env = gym.make(rollover_gym.ENV_ID, scenario="acc_field_uturn_downhill_cross30")
    trace = run_episode(env, MPCController(env), seed=0)
    env.close()
    assert not any(t["boom_strike"] or t["tip_up"] or t["rollover"] for t in trace)
    assert max(t["ltr_abs_max"] for t in trace) < 0.80
