"""Controller protocol, driver-only baseline, speed limiter in closed loop."""

import gymnasium as gym
import numpy as np
import pytest

import rollover_gym  # noqa: F401
from controllers import Controller, DriverOnly, SpeedLimiter, run_episode
from helpers import controller_actions

ID = "rollover_gym:SprayerRollover-v0"


@pytest.mark.parametrize("cls", [DriverOnly, SpeedLimiter])
def test_protocol_and_stats(cls):
    env = gym.make(ID, scenario="smoke_uturn")
    c = cls(env)
    assert isinstance(c, Controller)
    trace = run_episode(env, c, seed=0)
    st = c.stats()
    assert {"step_ms_p50", "step_ms_p95", "step_ms_max", "fallbacks"} <= set(st)
    assert st["steps"] == len(trace) - 1 and st["step_ms_p50"] <= st["step_ms_p95"] <= st["step_ms_max"]
    env.close()


@pytest.mark.parametrize("mode", ["absolute", "residual"])
def test_driver_only_is_the_driver(mode):
    env = gym.make(ID, scenario="smoke_uturn", action_mode=mode)
    obs, info = env.reset(seed=0)
    a = DriverOnly(env).act(obs, info)
    expect = np.zeros(3) if mode == "residual" else info["driver_action"]
    np.testing.assert_allclose(a, expect, atol=1e-7)


def test_speed_limiter_prevents_the_road_uturn_rollover():
    """Closed loop on an accident scenario: driver alone rolls over; limited, it does not."""
    env = gym.make(ID, scenario="acc_road_uturn_25kmh_full_high")
    base = run_episode(env, DriverOnly(env), seed=0)
    lim = SpeedLimiter(env)
    safe = run_episode(env, lim, seed=0)
    assert base[-1]["rollover"]
    assert not safe[-1]["tip_up"] and not safe[-1]["rollover"]
    assert max(t["ltr_abs_max"] for t in safe) <= env.unwrapped.cfg.cost.ltr_limit + 0.05
    assert safe[-1]["is_success"]                      # it still gets round
    # steering and boom are the driver's; only the speed is capped
    assert lim.min_v_adm < 0.75 * 25 / 3.6
    env.close()


def test_speed_limiter_is_deterministic():
    env = gym.make(ID, scenario="smoke_field")
    a = [t["x_m"] for t in run_episode(env, SpeedLimiter(env), seed=3)]
    b = [t["x_m"] for t in run_episode(env, SpeedLimiter(env), seed=3)]
    assert a == b


def test_mpc_keeps_the_road_uturn_below_the_limit():
    from controllers import MPCController
    env = gym.make(ID, scenario="acc_road_uturn_25kmh_full_high")
    mpc = MPCController(env)
    trace = run_episode(env, mpc, seed=0)
    assert not trace[-1]["tip_up"] and not trace[-1]["rollover"]
    # soft constraint at limit - 0.1 in the model; the truth stays within limit + 0.05
    assert max(t["ltr_abs_max"] for t in trace) <= env.unwrapped.cfg.cost.ltr_limit + 0.05
    st = mpc.stats()
    assert st["fallbacks"] == 0 and st["steps"] == len(trace) - 1
    # a feasible accident: the infeasible recovery never starts (step_info in the trace)
    assert st["infeasible_steps"] == 0
    assert not any(t["controller"]["infeasible"] for t in trace[1:])
    env.close()


def test_mpc_solver_failure_is_caught_counted_and_safe():
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_uturn")
    mpc = MPCController(env)
    obs, info = env.reset(seed=0)
    mpc.reset(seed=0, env_info=info)
    a_ok = mpc.act(obs, info)
    mpc._solver = mpc._solver_pinned = None    # any exception inside the solve
    a = mpc.act(obs, info)                 # shifted previous plan
    assert mpc.stats()["fallbacks"] == 1 and np.all(np.isfinite(a)) and a.shape == (3,)
    mpc._solver = mpc._solver_cold = None  # the warm-up solve at reset fails too
    mpc.reset(seed=0, env_info=info)
    a = mpc.act(obs, info)                 # no previous plan: a safe stop
    v_max = env.unwrapped.cfg.speed_max_kmh / 3.6
    v_expect = max(0.0, info["speed_mps"] - 3.0 * 0.05)    # braking limit from the speed
    assert (a[0] + 1) / 2 * v_max == pytest.approx(v_expect, abs=1e-5)
    assert env.action_space.contains(a) and mpc.stats()["safe_stop_steps"] == 1
    assert np.all(np.isfinite(a_ok))


def _mpc_actions(scenario, n, poison=None, seed=0):
    """(actions, stats) of the MPC over n steps; poison(k, obs, info) may corrupt inputs."""
    from controllers import MPCController
    env = gym.make(ID, scenario=scenario)
    mpc = MPCController(env)
    obs, info = env.reset(seed=seed)
    mpc.reset(seed=seed, env_info=info)
    acts = []
    for k in range(n):
        o, i = (obs, dict(info)) if poison is None else poison(k, obs.copy(), dict(info))
        a = mpc.act(o, i)
        acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    env.close()
    return np.array(acts), mpc.stats()


def test_mpc_survives_one_nan_in_its_inputs():
    """issue 17.1: one NaN in info["ltr_la"] used to poison the offset-free estimate and
    fail every later solve (the command froze). Sanitised: no fallback, the commands
    stay with the clean run's."""
    clean, _ = _mpc_actions("smoke_uturn", 60)

    def nan_ltr(k, obs, info):
        if k == 10:
            info["ltr_la"] = float("nan")
        return obs, info
    acts, st = _mpc_actions("smoke_uturn", 60, nan_ltr)
    assert np.all(np.isfinite(acts)) and st["fallbacks"] == 0 and st["sanitised_steps"] == 1
    assert np.abs(acts - clean).max() < 0.05


def test_mpc_act_never_raises_on_a_nan_observation():
    """issue 17.2: a NaN in any observation entry (tank_fill, speed, ...) is an action,
    not an exception."""
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_field")
    mpc = MPCController(env)
    obs, info = env.reset(seed=0)
    mpc.reset(seed=0, env_info=info)
    names = env.unwrapped.obs_names
    for name in ("tank_fill", "speed_mps", "cylinder_output_m", "roll_rad", "lateral_error_m"):
        bad = obs.copy()
        bad[names.index(name)] = np.nan
        a = mpc.act(bad, info)
        assert env.action_space.contains(a), name
    bad = np.full_like(obs, np.nan)
    assert env.action_space.contains(mpc.act(bad, {**info, "driver_action": [np.nan] * 3}))
    assert mpc.stats()["sanitised_steps"] == 6
    env.close()


def test_mpc_persistent_failure_is_a_real_safe_stop():
    """issue 17.1: with every solve failing, the shifted plan serves max_plan_reuse steps,
    then the machine brakes at <= 3 m/s^2 to a stop, the boom goes down to the safe
    height and the steering is the driver's."""
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_field")
    mpc = MPCController(env, max_plan_reuse=3)
    obs, info = env.reset(seed=0)
    mpc.reset(seed=0, env_info=info)
    mpc._solver = mpc._solver_cold = mpc._solver_pinned = None
    u, m = env.unwrapped, mpc.mp
    v_max = u.cfg.speed_max_kmh / 3.6
    cmds, speeds = [], []
    for _ in range(80):
        a = mpc.act(obs, info)
        cmds.append(((a[0] + 1) / 2 * v_max, a[1], a[2], info["driver_action"][1]))
        obs, _, term, trunc, info = env.step(a)
        speeds.append(info["speed_mps"])
        if term or trunc:
            break
    c = np.array(cmds)
    st = mpc.stats()
    assert st["fallbacks"] == len(c) and st["safe_stop_steps"] == len(c) - 3
    stop = c[3:]
    assert np.all(np.diff(stop[:, 0]) >= -3.0 * 0.05 - 1e-6) and stop[-1, 0] == 0.0
    np.testing.assert_allclose(stop[:, 1], stop[:, 3], atol=1e-6)     # the driver's steering
    h_cmd = m.boom_height_min_m + (stop[:, 2] + 1) / 2 * (m.boom_height_max_m - m.boom_height_min_m)
    assert np.all(h_cmd <= mpc.safe_boom_height_m + 1e-6)
    assert speeds[-1] < 0.3 and not info["tip_up"]
    env.close()


def test_mpc_infeasible_start_still_acts():
    """Starting beyond the LTR limit (a 40 % side slope at rest): the slack keeps the
    problem feasible and the action valid."""
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_static")
    obs, info = env.reset(seed=0)
    mpc = MPCController(env, margin=0.75)   # limit 0.05: already exceeded at rest
    mpc.reset(seed=0, env_info=info)
    a = mpc.act(obs, info)
    assert env.action_space.contains(a) and mpc.stats()["fallbacks"] == 0
    assert mpc.last_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def test_mpc_same_seed_same_actions():
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_field")
    runs = [controller_actions(env, MPCController(env), 5, 40) for _ in range(2)]
    assert len(runs[0]) == 40
    assert np.array_equal(runs[0], runs[1])


def test_safety_filter_leaves_safe_driving_alone():
    """Around the driver on a safe scenario the filter changes the action by < 5 % of
    the action range on average (issue 5's criterion)."""
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_uturn")
    filt = MPCController(env, wrap=DriverOnly(env))
    obs, info = env.reset(seed=0)
    filt.reset(seed=0, env_info=info)
    diffs = []
    while True:
        a = filt.act(obs, info)
        diffs.append(np.abs(a - info["driver_action"]).mean() / 2.0)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert np.mean(diffs) < 0.05 and not info["tip_up"]


def _downhill_bend_trace():
    from controllers import MPCController
    env = gym.make(ID, scenario="acc_downhill_turn_braking")
    trace = run_episode(env, MPCController(env), seed=0)
    off_m = env.unwrapped.route.distances([t["x_m"] for t in trace], [t["y_m"] for t in trace])
    limit = env.unwrapped.cfg.cost.ltr_limit
    env.close()
    return trace, off_m, limit


def test_mpc_terrain_preview_saves_the_downhill_bend():
    """acc_downhill_turn_braking: the bend turns the machine off the fall line of a 25 %
    slope. Bank held over the horizon (the first MPC) tipped up; with the map-free
    terrain preview, the diagonal constraint and the estimator feedback it does not and
    stays within limit + 0.05, and reaches the end (true |LTR| 0.60, 2026-12-24)."""
    from controllers.oracle import episode_is_safe
    trace, _, limit = _downhill_bend_trace()
    assert not any(t["tip_up"] or t["rollover"] for t in trace)
    assert max(t["ltr_abs_max"] for t in trace) <= limit + 0.05
    assert trace[-1]["is_success"] and episode_is_safe(trace, limit)


@pytest.mark.xfail(strict=True, reason="decision 84 (2026-12-24): the line keeping's slower "
                   "approach meets a momentary zero cap at the bend's entry (the offset "
                   "feedback's tightening 0.25 with a bias of -0.18 on the 8.9 deg bank there "
                   "leaves no admissible speed at the first profile points); the MPC brakes "
                   "to a stop in the bend and the driver's restart leaves the line by 1.21 m")
def test_mpc_completes_the_downhill_bend_on_the_tramline():
    """Since the margin 0.10 (decision 69) it completed the bend on the 1 m tramline
    (0.85 m at most, 2026-12-23; 1.11 m with the margin 0.15; 0.84 m before decision 84)."""
    from rollover_gym.bench.runner import TRAMLINE_M
    trace, off_m, _ = _downhill_bend_trace()
    assert trace[-1]["is_success"] and off_m.max() <= TRAMLINE_M


def test_safety_filter_around_the_driver_prevents_an_accident():
    from controllers import MPCController
    env = gym.make(ID, scenario="acc_road_uturn_25kmh_full_high")
    drv = run_episode(env, DriverOnly(env), seed=0)
    assert drv[-1]["tip_up"]
    filt = run_episode(env, MPCController(env, wrap=DriverOnly(env)), seed=0)
    assert not filt[-1]["tip_up"] and not filt[-1]["rollover"]
    assert max(t["ltr_abs_max"] for t in filt) <= env.unwrapped.cfg.cost.ltr_limit + 0.05


def test_mpc_bad_parameters_name_the_field():
    from controllers import MPCController
    from rollover_gym.params import ParameterError
    env = gym.make(ID, scenario="smoke_uturn")
    for kw, field in (({"horizon_s": 0.1}, "mpc.horizon_s"), ({"solver": "cplex"}, "mpc.solver"),
                      ({"weights": {"steering": 1.0}}, "mpc.weights"),
                      ({"margin": 0.9}, "mpc.margin"), ({"qpsol": "x"}, "mpc.qpsol")):
        with pytest.raises(ParameterError, match=field):
            MPCController(env, **kw)


def test_mpc_refuses_a_linear_solver_ipopt_cannot_load():
    """ipopt with an HSL solver and no HSL library crashed the process (SIGSEGV inside the
    first solve): refused at construction, naming the option and what works here."""
    from controllers import MPCController
    from controllers.mpc.solvers import hsl_available
    from rollover_gym.params import ParameterError
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ParameterError, match="ipopt.linear_solver = 'pardiso' is unknown"):
        MPCController(env, ipopt_options={"ipopt.linear_solver": "pardiso"})
    with pytest.raises(ParameterError, match="needs the HSL library"):
        MPCController(env, ipopt_options={"ipopt.linear_solver": "ma97",
                                          "ipopt.hsllib": "/nonexistent/libhsl.so"})
    if not hsl_available():
        with pytest.raises(ParameterError, match="allowed here: \\['mumps'\\]"):
            MPCController(env, ipopt_options={"ipopt.linear_solver": "ma97"})
    MPCController(env, ipopt_options={"ipopt.linear_solver": "mumps"})     # the default one


def test_mpc_real_time_iteration_variant_acts():
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_uturn")
    mpc = MPCController(env, solver="sqp", max_iter=1)
    acts = controller_actions(env, mpc, 0, 20)
    assert len(acts) == 20 and all(env.action_space.contains(a) for a in acts)
    assert mpc.stats()["fallbacks"] == 0


def test_the_qpoases_variant_prints_no_licence_banner():
    """qpOASES printed its banner twice per MPC construction (issue 18.1). Checked in a
    subprocess, as a user's console sees it (stdout to a pipe)."""
    import subprocess
    import sys
    code = ("import gymnasium as gym, rollover_gym\n"
            "from controllers import MPCController\n"
            f"env = gym.make({ID!r}, scenario='smoke_uturn')\n"
            "obs, info = env.reset(seed=0)\n"
            "mpc = MPCController(env, solver='sqp', qpsol='qpoases', max_iter=1)\n"
            "mpc.reset(seed=0, env_info=info)\n"
            "env.step(mpc.act(obs, info))\n"
            "print('ours')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout == "ours\n" and "qpOASES" not in r.stderr


def test_tune_mpc_prints_a_table(capsys):
    from rollover_gym.cli import main
    rc = main(["tune-mpc", "--suite", "smoke", "--quick", "--horizons", "2", "--margins", "0.1",
               "--steer-weights", "500", "--no-progress", "--workers", "1"])
    out = capsys.readouterr().out
    assert rc == 0 and "mpc(horizon_s=2,margin=0.1,steer=500,solver=ipopt)" in out
    assert "tip-ups" in out and "step ms p50" in out
    assert main(["tune-mpc", "--suite", "nosuch"]) == 2
    assert main(["tune-mpc", "--solvers", "cplex"]) == 2


def test_tune_mpc_optuna_search_resumes_after_a_kill(tmp_path, capsys):
    """``tune-mpc --sampler optuna --trials N`` (issue 18.5): a seeded TPE study over the MPC's
    settings kept in an SQLite storage. The sweep is SIGKILLed after its first finished
    trial; the same command resumes the study: the finished trials are kept and N more run
    (the trial cut by the kill stays RUNNING in the storage, visible, not rerun)."""
    pytest.importorskip("optuna")
    import signal
    import sqlite3
    import subprocess
    import sys
    import time

    import optuna

    from rollover_gym.cli import main
    db = f"sqlite:///{tmp_path / 'tune.db'}"
    argv = ["tune-mpc", "--suite", "smoke", "--quick", "--sampler", "optuna", "--storage", db,
            "--workers", "1", "--no-progress", "--out", str(tmp_path / "t.md")]
    err_log = open(tmp_path / "sweep.err", "w")
    proc = subprocess.Popen([sys.executable, "-m", "rollover_gym.cli", *argv, "--trials", "8"],
                            stdout=subprocess.DEVNULL, stderr=err_log)
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    t_end = time.monotonic() + 300
    done_before = 0
    try:
        while time.monotonic() < t_end and proc.poll() is None and done_before < 1:
            time.sleep(1.0)
            # read the storage with sqlite3, not optuna: optuna.load_study creates and
            # migrates the schema on connecting, and racing the sweep's own creation made
            # the sweep die on a duplicate alembic version row (seen in CI, 2026-12-17)
            try:
                with sqlite3.connect(f"file:{tmp_path / 'tune.db'}?mode=ro", uri=True) as c:
                    done_before = c.execute("SELECT COUNT(*) FROM trials WHERE state IN "
                                            "('COMPLETE', 'PRUNED')").fetchone()[0]
            except sqlite3.Error:      # the storage is not created yet (or is being written)
                pass
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        err_log.close()
    assert done_before >= 1, (proc.returncode, (tmp_path / "sweep.err").read_text()[-2000:])
    assert main(argv + ["--trials", "2"]) == 0
    out = capsys.readouterr().out
    assert "| trial | MPC configuration |" in out and "mpc(horizon_s=" in out
    trials = optuna.load_study(study_name="tune-mpc", storage=db).trials
    done_after = sum(t.state in finished for t in trials)
    assert done_after >= done_before + 2
    assert (tmp_path / "t.md").read_text().count("mpc(horizon_s=") == done_after


def test_tune_mpc_on_ray_tune_runs_and_restores(tmp_path, capsys):
    """``tune-mpc --backend ray`` (issue 18.5): the search as Ray Tune trials (Optuna's TPE
    as Ray's search algorithm); the same command restores the finished experiment."""
    pytest.importorskip("ray.tune")
    import ray

    from rollover_gym.cli import main
    argv = ["tune-mpc", "--suite", "smoke", "--quick", "--trials", "2", "--backend", "ray",
            "--storage", str(tmp_path / "rt"), "--workers", "2", "--no-progress"]
    try:
        assert main(argv) == 0
        first = capsys.readouterr().out
        assert first.count("mpc(horizon_s=") == 2 and "| MPC configuration |" in first
        assert (tmp_path / "rt" / "tune-mpc").is_dir()
        assert main(argv) == 0                     # restored: the same two trials
        again = capsys.readouterr().out
        assert sorted(first.splitlines()) == sorted(again.splitlines()[-len(first.splitlines()):])
    finally:
        ray.shutdown()


def test_episode_score_prefers_safe_and_fast():
    from rollover_gym.bench.search import episode_score
    ok = {"error": "", "tip_up": False, "rollover": False, "max_abs_ltr_la_true": 0.5,
          "max_abs_ltr_lo_true": 0.2, "reached_end": True, "completion_time_s": 22.0}
    assert episode_score(ok, 20.0, 0.8) == pytest.approx(1.1)
    assert episode_score({**ok, "max_abs_ltr_la_true": 0.9}, 20.0, 0.8) == pytest.approx(2.1)
    assert episode_score({**ok, "tip_up": True}, 20.0, 0.8) == pytest.approx(11.1)
    assert episode_score({**ok, "reached_end": False}, 20.0, 0.8) == pytest.approx(2.0)
    assert episode_score({**ok, "error": "boom"}, 20.0, 0.8) == 12.0


def test_controller_lists_split_outside_parentheses():
    """Issue 18: the README's `--controllers 'mpc(horizon_s=2,margin=0.15,steer=20)'` and
    what tune-mpc prints can be pasted; unbalanced parentheses are a clear error."""
    from controllers.registry import ControllerSpecError, check_controller, split_specs
    specs = split_specs("driver, mpc(horizon_s=2,margin=0.15,steer=20),ppo,")
    assert specs == ["driver", "mpc(horizon_s=2,margin=0.15,steer=20)", "ppo"]
    check_controller(specs[1])
    for bad in ("mpc(horizon_s=2", "driver),mpc"):
        with pytest.raises(ControllerSpecError, match="without its"):
            split_specs(bad)


def test_oracle_finds_the_highest_safe_speed_cap():
    """Issue 16.1: the oracle's offline search on one smoke scenario. With a 0.12 LTR limit
    the driver alone is unsafe on the U-turn; the oracle's cap makes its own episode safe,
    and a cap one resolution step above it is not (the bisection found the boundary)."""
    import gymnasium as gym

    from controllers.oracle import OracleController, _Capped, episode_is_safe
    from rollover_gym import ENV_ID
    env = gym.make(ENV_ID, scenario="smoke_uturn", config={"cost": {"ltr_limit": 0.12}})
    oracle = OracleController(env, tol_mps=0.2)
    trace = run_episode(env, oracle, seed=0)
    st = oracle.stats()
    assert st["oracle_feasible"] and not st["oracle_uncapped"]
    top = max(p[1] for p in env.unwrapped.scenario.speed_points)
    assert 0.5 <= st["oracle_cap_mps"] < top
    assert episode_is_safe(trace, 0.12) and trace[-1]["is_success"]
    above = run_episode(env, _Capped(env, st["oracle_cap_mps"] + 0.2), seed=0)
    assert not episode_is_safe(above, 0.12)
    assert max(t["speed_mps"] for t in trace) <= st["oracle_cap_mps"] + 0.3   # the cap held
    assert not episode_is_safe(run_episode(env, DriverOnly(env), seed=0), 0.12)
    env.close()
    with pytest.raises(ValueError, match="min_speed_mps"):
        OracleController(gym.make(ENV_ID, scenario="smoke_uturn"), min_speed_mps=0.0)


FAST_SBEND = {
    "name": "fast_sbend", "suite": "smoke", "seed_design": "the oracle's completion search",
    "description": "tight S-bend (R 12 m) at 20 km/h on asphalt, empty tank, boom folded",
    "configuration": {"tank_fill": 0.0, "boom_folded": True, "boom_height_m": 1.0},
    "terrain": {"kind": "plane", "surface": "asphalt"},
    "start": {"x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0},
    "path": [{"straight": 5.0}, {"arc": {"radius_m": 12.0, "angle_deg": 90.0}},
             {"arc": {"radius_m": 12.0, "angle_deg": -90.0}}, {"straight": 5.0}],
    "speed_kmh": 20.0, "noise": True, "duration_s": 14.0, "seed": 0}


def test_oracle_completion_search_finds_the_fastest_cap_that_keeps_the_line(tmp_path):
    """The oracle's default (completion=True): the fastest safe way *through*. On a tight S-bend the
    uncapped driver is safe (max |LTR| 0.58 < 0.8) but cuts the bends 0.73 m off the path,
    beyond a 0.4 m tramline; too slow (3 m/s) and the scenario's time runs out. The plain
    search (completion=False) drives uncapped (not a safe completion); the completion search scans down from
    the top speed and bisects between the first completing cap and the failing one above
    it: its episode ends on the line, and 0.1 m/s faster does not."""
    import yaml

    from controllers.oracle import OracleController, _Capped, episode_is_safe
    from controllers.registry import ControllerSpecError, check_controller, make_controller
    path = tmp_path / "fast_sbend.yaml"
    path.write_text(yaml.safe_dump(FAST_SBEND))
    env = gym.make(ID, scenario=str(path))

    def on_line(trace, tramline_m=0.4):
        d = env.unwrapped.route.distances([t["x_m"] for t in trace], [t["y_m"] for t in trace])
        return bool(trace[-1]["is_success"] and d.max() <= tramline_m
                    and episode_is_safe(trace, 0.8))
    plain = OracleController(env, completion=False, tramline_m=0.4)
    assert not on_line(run_episode(env, plain, seed=0)) and plain.stats()["oracle_uncapped"]
    oracle = OracleController(env, tramline_m=0.4)                   # completion=True
    trace = run_episode(env, oracle, seed=0)
    st = oracle.stats()
    assert st["oracle_completes"] and not st["oracle_uncapped"] and st["oracle_feasible"]
    assert 3.5 <= st["oracle_cap_mps"] <= 5.0 and on_line(trace)
    assert not on_line(run_episode(env, _Capped(env, st["oracle_cap_mps"] + 0.1), seed=0))
    assert not on_line(run_episode(env, _Capped(env, 3.0), seed=0))       # too slow: time
    env.close()
    with pytest.raises(ControllerSpecError, match="tramline_m"):
        check_controller("oracle(completion=true,tramline_m=0)")
    with pytest.raises(ControllerSpecError, match="completion"):
        check_controller("oracle(completion=maybe)")
    assert isinstance(make_controller("oracle(completion=true)", env), OracleController)


STEEP_TRAVERSE = {
    "name": "steep_traverse", "suite": "accident", "seed_design": "issue 16.7",
    "description": "straight traverse of a 35 % cross-slope at 8 km/h, full tank, boom high",
    "danger": "the slope alone uses the margin", "mechanism": ["slope"],
    "configuration": {"tank_fill": 1.0, "boom_folded": False, "boom_height_m": 2.8},
    "terrain": {"kind": "field", "surface": "natural_soil", "size_m": 200.0, "seed": 3,
                "cross_slope_pct": 35.0},
    "start": {"x_m": -30.0, "y_m": 0.0, "heading_deg": 0.0}, "path": [{"straight": 60.0}],
    "speed_kmh": 8.0, "noise": True, "duration_s": 30.0, "seed": 0}


def test_mpc_infeasible_traverse_stops_on_the_path_and_says_so(tmp_path):
    """issue 16.7: on a 35 % traverse with margin 0.3 (constraint 0.5) even the machine at
    rest with the boom at 1 m loads the downhill side to LTR ~ 0.6. Before the recovery
    the MPC turned 51 deg downhill, parked 7.3 m off the path at full lock with the boom
    still at 2.8 m (constraint active in 1 053 of 1 080 steps). Now it stops on the path
    (within the 1 m tramline), the boom at the safe height, and flags it."""
    import yaml
    from controllers import MPCController
    path = tmp_path / "steep_traverse.yaml"
    path.write_text(yaml.safe_dump(STEEP_TRAVERSE))
    env = gym.make(ID, scenario=str(path))
    mpc = MPCController(env, margin=0.3)
    obs, info = env.reset(seed=0)
    mpc.reset(seed=0, env_info=info)
    flags = []
    for _ in range(200):                      # 10 s: stopped after ~2 s
        obs, _, term, trunc, info = env.step(mpc.act(obs, info))
        flags.append(mpc.step_info()["infeasible"])
        assert not (term or trunc)
    st = mpc.stats()
    assert st["infeasible_entries"] == 1 and st["infeasible_steps"] == sum(flags)
    first = flags.index(True)
    assert 9 <= first < 40 and all(flags[first:])    # after ENTER_S = 0.5 s, and held
    assert mpc.step_info()["rest_floor_excess"] > 0.0
    assert abs(info["speed_mps"]) < 0.05 and abs(info["y_m"]) < 1.0
    assert abs(info["yaw_rad"]) < 0.05
    assert info["boom_height_m"] <= mpc.safe_boom_height_m + 0.05 and not info["tip_up"]
    env.close()


def test_infeasible_recovery_hysteresis():
    """Enter after ENTER_S above the limit; a single step below does not end it; EXIT_S
    at EXIT_MARGIN below does."""
    from controllers.mpc.recovery import EXIT_MARGIN, InfeasibleRecovery
    r = InfeasibleRecovery(0.05)                      # 10 steps in, 20 steps out
    assert not any(r.update(0.01) for _ in range(9)) and r.update(0.01)
    assert r.update(-1.0) and r.update(0.0)           # one step below resets the count
    assert all(r.update(-EXIT_MARGIN / 2) for _ in range(50))      # inside the margin
    states = [r.update(-2 * EXIT_MARGIN) for _ in range(20)]
    assert all(states[:19]) and not states[19]
    assert r.entries == 1 and not r.update(-1.0)


def test_the_tightening_never_makes_standing_still_infeasible():
    """The tightening (2 sigma of the moving model's error) is capped to what the rest
    floor leaves, each row by its own room (axes to ``limit``, the diagonal rows +-(la + lo)
    and +-(la - lo) to ``diagonal_limit``); where the floor exceeds a limit, no room."""
    from controllers.mpc.recovery import cap_tightening, rest_floor_excess
    assert cap_tightening(0.60, 0.0, (0.2, 0.1, 0.3, 0.3), 0.65, 0.85) == pytest.approx(
        (0.05, 0.1, 0.25, 0.25))
    t = cap_tightening(0.40, 0.30, (0.2, 0.2, 0.4, 0.4), 0.65, 0.85)   # la + lo: 0.15 left
    assert t == pytest.approx((0.2, 0.2, 0.15, 0.4))
    t = cap_tightening(0.40, -0.30, (0.2, 0.2, 0.4, 0.4), 0.65, 0.85)  # la - lo: 0.15 left
    assert t == pytest.approx((0.2, 0.2, 0.4, 0.15))
    assert cap_tightening(-0.70, 0.0, (0.2, 0.0, 0.2, 0.2), 0.65, 0.85) == pytest.approx(
        (0.0, 0.0, 0.15, 0.15))
    assert rest_floor_excess(-0.70, 0.0, 0.65, 0.85) == pytest.approx(0.05)
    assert rest_floor_excess(0.40, -0.30, 0.65, 0.85) == pytest.approx(-0.15)


def test_each_diagonal_row_is_tightened_by_its_own_errors_spread():
    """Decision 85: the row s1 LTR_La + s2 LTR_Lo has the error s1 e_La + s2 e_Lo, whose
    2 sigma is 2 sqrt(var_La + var_Lo + 2 s1 s2 cov). Errors that run against each other
    (correlation -1: braking downhill into a bend) leave the sum rows untightened and the
    difference rows at t_La + t_Lo; ``"sum"`` tightens every diagonal row by t_La + t_Lo;
    a row's tightening never exceeds t_La + t_Lo (tighten_max bounds each axis)."""
    from controllers.mpc.feedback import OffsetFeedback
    rng = np.random.default_rng(2)
    row, old = (OffsetFeedback(0.05, 0.3, 0.25, "two_sided", "spread", m) for m in ("row", "sum"))
    for _ in range(40):
        e = 0.05 * rng.standard_normal()
        _, t_row = row.update((0.3 + e, 0.2 - e), (0.3, 0.2))     # e_Lo = -e_La
        _, t_old = old.update((0.3 + e, 0.2 - e), (0.3, 0.2))
    sigma = np.std(np.asarray(row._resid)[:, 0])
    np.testing.assert_allclose(t_row[:2], 2 * sigma, rtol=1e-9)
    assert t_row[2] == pytest.approx(0.0, abs=1e-12)
    assert t_row[3] == pytest.approx(4 * sigma, rel=1e-9)
    axes = t_row[0] + t_row[1]
    np.testing.assert_array_equal(t_old, [t_row[0], t_row[1], axes, axes])
    big = OffsetFeedback(0.05, 0.3, 0.1, "two_sided")
    for _ in range(40):
        e = 0.2 * rng.standard_normal()
        _, t_big = big.update((e, e), (0.0, 0.0))              # correlation +1, 2 sigma > 0.1
    assert t_big[:2] == pytest.approx([0.1, 0.1]) and t_big[2] == pytest.approx(0.2)
    assert t_big[3] == pytest.approx(0.0, abs=1e-12)
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ValueError, match=r"mpc.diagonal_tube = 'max' is unknown; allowed: "
                                         r"\['row', 'sum'\]"):
        MPCController(env, diagonal_tube="max")
    env.close()


def test_the_one_sided_offset_never_lowers_the_prediction():
    """The offset-free feedback (controllers/mpc/feedback.py): one-sided (the default), the
    estimator-minus-model offset applies only where the estimate reads more |LTR| than the
    model, so the planned LTR is the worse of the two; two-sided it always applies. The
    tightening is the same 2 sigma of the raw offset either way; a bad mode is named."""
    from controllers.mpc.feedback import OffsetFeedback
    one, two = OffsetFeedback(0.05, 0.3, 0.25), OffsetFeedback(0.05, 0.3, 0.25, "two_sided")
    for _ in range(60):       # estimate 0.58 where the model reads 0.74; LTR_Lo the reverse
        b1, t1 = one.update((0.58, -0.30), (0.74, -0.10))
        b2, t2 = two.update((0.58, -0.30), (0.74, -0.10))
    assert b1[0] == 0.0 and b1[1] == pytest.approx(-0.2, abs=1e-3)
    assert b2 == pytest.approx([-0.16, -0.2], abs=1e-3)
    np.testing.assert_array_equal(t1, t2)
    from controllers import MPCController
    env = gym.make(ID, scenario="smoke_uturn")
    with pytest.raises(ValueError, match=r"mpc.bias_mode = 'both' is unknown; allowed: "
                                         r"\['one_sided', 'two_sided'\]"):
        MPCController(env, bias_mode="both")
    env.close()
