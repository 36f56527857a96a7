"""The MPC's solver variants (issue 15.5): the stage-wise NLP for fatrop has the flat NLP's
optimum, fatrop closes the loop on an accident, and the compiled NLP is built once per
machine and solves as the symbolic one."""

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode
from rollover_gym.params import ParameterError

ID = rollover_gym.ENV_ID


def _active_problem(mpc, env):
    """The MPC's parameters at reset, pushed into a bend on a side slope fast enough that
    the |LTR| constraint binds: 6 m/s, the driver's steering 0.25 rad, a 0.25 rad (26 %) bank."""
    obs, info = env.reset(seed=0)
    P, _ = mpc._params(obs, info, reference=np.asarray(info["driver_action"]))
    sl = mpc.model.P.slices
    P[sl["x0"]][0] = 6.0
    P[sl["v_ref"]] = 6.0
    P[sl["d_ref"]] = 0.25
    P[sl["bank"]] = [0.25, 0.0]
    P[sl["rough"]] = [0.0, 0.0]     # smooth ground: the |LTR| bound itself binds
    return P


def _solve(model, solver, P):
    z0 = np.zeros(model.X.size)
    q = model.P.split(P)
    for i, name in enumerate(("v", "d", "h", "ey", "epsi")):
        z0[model.X.slices[name]] = q["x0"][i]
    sol = solver(x0=np.clip(z0, model.lbz, model.ubz), p=P, lbx=model.lbz, ubx=model.ubz,
                 lbg=model.lbg, ubg=model.ubg)
    assert solver.stats()["success"]
    return np.asarray(sol["x"]).ravel(), float(sol["f"])


def test_the_stagewise_nlp_has_the_flat_nlps_optimum():
    """Same problem, other layout: ipopt on the flat NLP and fatrop on the stage-wise one
    (cold, tolerance 1e-5) reach the same commands and objective on a problem whose LTR
    constraint binds (slack > 0). 1e-3 rad / m/s / m: ~100x the solvers' tolerance in the
    commands, far below what moves the machine (the steering loop resolves ~0.01 rad)."""
    env = gym.make(ID, scenario="smoke_uturn")
    flat, stage = MPCController(env), MPCController(env, solver="fatrop")
    P = _active_problem(flat, env)
    z_f, J_f = _solve(flat.model, flat._solver_cold, P)
    z_s, J_s = _solve(stage.model, stage._solver_cold, P)
    la_f = np.asarray(flat.predicted_ltr(z_f, P)[0]).ravel()
    assert np.abs(la_f).max() >= flat.limit - 1e-3          # the constraint binds
    for name in ("vc", "dc", "hc", "v", "d", "h", "ey", "epsi", "s"):
        a, b = z_f[flat.model.X.slices[name]], z_s[stage.model.X.slices[name]]
        assert a.shape == b.shape
        assert np.abs(a - b).max() < 1e-3, name
    assert J_s == pytest.approx(J_f, rel=1e-4, abs=1e-4)
    la_s = np.asarray(stage.predicted_ltr(z_s, P)[0]).ravel()
    assert np.abs(la_s - la_f).max() < 1e-3
    env.close()


def test_fatrop_mpc_keeps_the_road_90deg_bend_below_the_limit():
    """fatrop in closed loop. Its warm solves fail more often than ipopt's: with the
    one-sided offset (whose switching moves a parameter in a step) 2 of 314 steps fell
    back here (0 with the two-sided one), each served by the shifted plan: never a safe
    stop, and at most 1 % of the steps."""
    env = gym.make(ID, scenario="acc_road_90deg_25kmh_full")
    mpc = MPCController(env, solver="fatrop")
    trace = run_episode(env, mpc, seed=0)
    assert not trace[-1]["tip_up"] and not trace[-1]["rollover"]
    assert max(t["ltr_abs_max"] for t in trace) <= env.unwrapped.cfg.cost.ltr_limit + 0.05
    st = mpc.stats()
    assert st["fallbacks"] <= 0.01 * st["steps"] and st["safe_stop_steps"] == 0
    assert st["constraint_active_steps"] > 0          # the bend needed the MPC
    env.close()


def test_the_compiled_nlp_is_built_once_and_solves_as_the_symbolic_one(tmp_path, monkeypatch):
    from controllers.mpc.compiled import cache_dir, compiled_library
    monkeypatch.setenv("ROLLOVER_GYM_CACHE_DIR", str(tmp_path))
    assert cache_dir() == tmp_path / "mpc"
    env = gym.make(ID, scenario="smoke_uturn")
    obs, info = env.reset(seed=0)
    kw = {"solver": "fatrop", "horizon_s": 0.6, "dt_s": 0.2}   # N = 3: a quick build
    symbolic = MPCController(env, **kw)
    compiled = MPCController(env, compiled=True, **kw)
    libs = sorted(cache_dir().glob("*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    MPCController(env, compiled=True, **kw)                  # found, not rebuilt
    assert sorted(cache_dir().glob("*.so")) == libs and libs[0].stat().st_mtime_ns == stamp
    assert compiled_library(symbolic._solver) == (libs[0], False)   # the same hash
    assert not list(cache_dir().glob("tmp*"))                # no build folder left behind
    P = _active_problem(symbolic, env)
    z_a, J_a = _solve(symbolic.model, symbolic._solver_cold, P)
    z_b, J_b = _solve(compiled.model, compiled._solver_cold, P)
    assert np.abs(z_a - z_b).max() < 1e-9 and J_a == pytest.approx(J_b, rel=1e-12)
    # the limits are bounds, not code: another margin shares the library; another weight
    # is another problem, another library
    MPCController(env, compiled=True, margin=0.2, **kw)
    assert sorted(cache_dir().glob("*.so")) == libs
    MPCController(env, compiled=True, weights={"speed": 2.0}, **kw)
    assert len(list(cache_dir().glob("*.so"))) == 2
    env.close()


def test_solver_options_are_checked_by_name(monkeypatch):
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="mpc.ipopt_options apply to solver='ipopt'"):
        MPCController(env, solver="fatrop", ipopt_options={"ipopt.linear_solver": "mumps"})
    with pytest.raises(ParameterError, match="mpc.compiled = 'yes' must be True or False"):
        MPCController(env, compiled="yes")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(ParameterError, match="mpc.compiled = True needs a C compiler"):
        MPCController(env, compiled=True)
    with pytest.raises(ParameterError, match="mpc.solver = 'acados' is unknown"):
        MPCController(env, solver="acados")
    env.close()


def test_the_bench_spec_takes_the_solver_and_the_compile_flag():
    from controllers.registry import parse_mpc_spec
    name, kw = parse_mpc_spec("mpc(solver=fatrop,compiled=true,margin=0.1)")
    assert name == "mpc" and kw == {"solver": "fatrop", "compiled": True, "margin": 0.1}


class _Failing:
    """A solver whose result is reported as failed (fatrop's status 1); counts its calls."""

    def __init__(self, real, iter_count: int):
        self.real, self.iter_count, self.calls = real, iter_count, 0

    def __call__(self, **kw):
        self.calls += 1
        return self.real(**kw)

    def stats(self):
        return {"success": False, "return_status": 1, "iter_count": self.iter_count}


def test_a_failed_warm_fatrop_solve_is_retried_cold_in_the_same_step():
    from helpers import controller_actions
    env = gym.make(ID, scenario="smoke_uturn")
    mpc = MPCController(env, solver="fatrop")
    failing = _Failing(mpc._solver, 100)
    mpc._solver = mpc._solver_pinned = failing          # (both warm instances)
    acts = controller_actions(env, mpc, 0, 10)
    st = mpc.stats()
    assert len(acts) == 10 and failing.calls >= 9
    assert st["cold_retries"] == failing.calls and st["fallbacks"] == 0
    env.close()


def test_a_capped_pinned_fatrop_solve_that_fails_gives_way_without_a_cold_retry():
    """The pinned warm solve's own (capped) instance: when it fails, the free solve follows
    from the same warm start (a swerve step, not a fallback) and fatrop's cold retry is
    spent only on the warm solve it was made for."""
    from helpers import controller_actions
    env = gym.make(ID, scenario="smoke_uturn")
    mpc = MPCController(env, solver="fatrop")
    assert mpc._solver_pinned is not mpc._solver            # the default's cap: its own
    failing = mpc._solver_pinned = _Failing(mpc._solver_pinned, 15)
    acts = controller_actions(env, mpc, 0, 10)
    st = mpc.stats()
    assert len(acts) == 10 and failing.calls >= 9
    assert st["cold_retries"] == 0 and st["fallbacks"] == 0
    assert st["swerve_steps"] >= failing.calls             # each failed pin: a free solve
    env.close()
