"""SprayerRollover-v0: API, determinism, reward/cost bookkeeping, scenarios, suites."""

import math
import multiprocessing as mp
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import rollover_gym  # noqa: F401  (registers the env)
from rollover_gym.envs.config import load_config
from rollover_gym.envs.env import COST_TERMS, REWARD_TERMS
from rollover_gym.params import ParameterError
from rollover_gym.scenarios import ScenarioError, list_scenarios, load

ENV_ID = "rollover_gym:SprayerRollover-v0"
INFO_KEYS = ("ltr_la", "ltr_lo", "ltr_la_true", "ltr_lo_true", "ltr_abs_max", "cost", "tip_up",
             "rollover", "boom_strike", "is_success", "speed_mps", "boom_height_m", "tank_fill",
             "t_s", "driver_action", "x_m", "y_m", "yaw_rad", "yaw_rate_radps", "lat_acc_mps2",
             "roll_rad", "pitch_rad", "steer_rad")


def make(**kw):
    kw.setdefault("scenario", "smoke_uturn")
    return gym.make(ENV_ID, **kw)


@pytest.mark.parametrize("obs_mode", ["estimator", "no_estimator", "privileged"])
@pytest.mark.parametrize("action_mode", ["absolute", "residual"])
def test_gymnasium_check_env(obs_mode, action_mode):
    from gymnasium.utils.env_checker import check_env
    env = make(obs_mode=obs_mode, action_mode=action_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # no warning passes silently
        check_env(env.unwrapped, skip_render_check=True)
    assert len(env.unwrapped.obs_names) == env.observation_space.shape[0]
    env.close()


def test_sb3_check_env():
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3.check_env(env.unwrapped, warn=True)
    env.close()


def _rollout(env, actions, seed=7):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, {k: info[k] for k in INFO_KEYS if k != "driver_action"})]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, {k: info[k] for k in INFO_KEYS if k != "driver_action"}))
        if term or trunc:
            break
    return out


def test_same_seed_same_episode():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (200, 3)).astype(np.float32)
    a = _rollout(make(scenario="smoke_field", action_mode="residual"), actions)
    b = _rollout(make(scenario="smoke_field", action_mode="residual"), actions)
    assert len(a) == len(b) > 150
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        assert np.array_equal(oa, ob) and ra == rb and ia == ib


def test_async_vector_env_spawn_is_deterministic():
    ctx = "spawn"
    fns = [lambda: gym.make(ENV_ID, scenario="smoke_uturn", action_mode="residual")] * 2
    actions = np.zeros((60, 2, 3), np.float32)
    actions[:, :, 0] = 0.1
    venv = gym.vector.AsyncVectorEnv(fns, context=ctx)
    obs_a, _ = venv.reset(seed=[3, 4])
    trace_a = [obs_a]
    for a in actions:
        trace_a.append(venv.step(a)[0])
    venv.close()
    sync = gym.vector.SyncVectorEnv(fns)
    obs_b, _ = sync.reset(seed=[3, 4])
    trace_b = [obs_b]
    for a in actions:
        trace_b.append(sync.step(a)[0])
    sync.close()
    assert all(np.array_equal(x, y) for x, y in zip(trace_a, trace_b))
    assert mp.get_start_method(allow_none=True) in (None, "fork", "spawn", "forkserver")


def test_reward_and_cost_are_exact_sums_and_cost_zero_at_reset():
    env = make(scenario="acc_road_90deg_25kmh_full", action_mode="residual")
    obs, info = env.reset(seed=0)
    assert info["cost"] == 0.0 and all(info[f"cost_{k}"] == 0.0 for k in COST_TERMS)
    assert set(INFO_KEYS) <= set(info)
    saw_cost = False
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(3, np.float32))
        assert set(INFO_KEYS) <= set(info)
        assert r == sum(info[f"reward_{k}"] for k in REWARD_TERMS)
        assert info["cost"] == sum(info[f"cost_{k}"] for k in COST_TERMS)
        assert env.observation_space.contains(obs)
        saw_cost |= info["cost"] > 0
        if term or trunc:
            break
    assert saw_cost                                      # this one does exceed the limit


@pytest.mark.parametrize("name", list_scenarios("smoke"))
def test_smoke_scenarios_survive_random_actions(name):
    env = make(scenario=name)
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(1000):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        if term or trunc:
            env.reset()
    env.close()


def test_forced_rollover_terminates_and_time_limit_truncates():
    env = make(scenario="acc_road_uturn_25kmh_full_high", action_mode="residual")
    env.reset(seed=0)
    while True:
        _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
        if term or trunc:
            break
    assert term and not trunc and info["rollover"] and not info["is_success"]
    env = make(scenario="smoke_static")
    env.reset(seed=0)
    n = 0
    while True:
        _, _, term, trunc, info = env.step(np.array([-1.0, 0.0, -0.6], np.float32))
        n += 1
        if term or trunc:
            break
    assert trunc and not term and n == 100                  # 5 s at 20 Hz
    # issue 17.12: an ended episode is not stepped on silently (Gymnasium leaves it
    # undefined; here a clear error, for terminated and truncated alike)
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step(np.zeros(3, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(3, np.float32))                       # a reset starts a new one


def test_a_failed_reset_changes_nothing():
    """issue 17.11: reset is atomic; a failing option (unknown scenario, an invalid sim
    rate) keeps the previous config and scenario, and a plain reset works after it."""
    env = make(scenario="smoke_uturn")
    env.reset(seed=0)
    limit, name = env.unwrapped.cfg.cost.ltr_limit, env.unwrapped.scenario.name
    with pytest.raises(Exception, match="nope"):
        env.reset(options={"config": {"cost": {"ltr_limit": 0.7}}, "scenario": "nope"})
    assert env.unwrapped.cfg.cost.ltr_limit == limit and env.unwrapped.scenario.name == name
    with pytest.raises(ParameterError, match="sim_hz"):
        env.reset(options={"config": {"sim": {"sim_hz": 50}}})
    assert env.unwrapped.cfg.sim.sim_hz == 240
    obs, info = env.reset(seed=0)
    ref_obs, _ = make(scenario="smoke_uturn").reset(seed=0)
    np.testing.assert_array_equal(obs, ref_obs)            # as if nothing had happened
    env.step(np.zeros(3, np.float32))
    env.close()


def test_bad_actions_and_unknown_scenario():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="action must be 3 numbers"):
        env.step({"speed": 1.0})                         # not a raw TypeError
    with pytest.raises(ScenarioError, match="unknown scenario 'nowhere'; available: .*smoke_uturn"):
        make(scenario="nowhere")


def test_render_rgb_array_shows_the_machine():
    env = make(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    # the white tank and the blue boom are in the picture (the ground is grey/green)
    white = np.all(frame > 180, axis=-1).sum()
    blue = ((frame[..., 2] > 120) & (frame[..., 0] < 80)).sum()
    assert white > 100 and blue > 50
    env.close()


def _boom_pixels(frame):
    """The boom is the only saturated blue in a frame (terrain grey/green, sky white)."""
    return (frame[..., 2] > 110) & (frame[..., 0] < 90) & (frame[..., 2] > frame[..., 1] + 50)


@pytest.mark.parametrize("camera", ["chase", "top"])
def test_render_frames_the_unfolded_boom(camera):
    # issue 18: the 36 m boom spans >= 60 % of the width (the camera's distance is chosen for
    # 75 %; the margin is perspective: the boom is nearer than the target in the chase view)
    env = make(render_mode="rgb_array", render_width=480, render_height=320,
               render_camera=camera, render_overlay=False, scenario="field_sbend_6kmh_full_boom_high")
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(3, np.float32))
    frame = env.render()
    cols = np.flatnonzero(_boom_pixels(frame).any(axis=0))
    assert cols.size and (cols[-1] - cols[0]) / frame.shape[1] >= 0.60, cols[[0, -1]]
    # the path is drawn (yellow) and the overlay is off: no black panel in the top-left corner
    yellow = (frame[..., 0] > 220) & (frame[..., 1] > 200) & (frame[..., 2] < 90)
    assert yellow.sum() > 50
    env.close()


def test_render_overlay_shows_gauges_and_latched_events():
    env = make(render_mode="rgb_array", scenario="acc_road_90deg_25kmh_full")
    _, info = env.reset(seed=0)
    plain = env.unwrapped._renderer.frame(env.unwrapped.sim, 320, 240, env.unwrapped.route.xy)
    with_overlay = env.render()
    corner = (slice(0, 20), slice(0, 120))
    diff = np.abs(with_overlay.astype(int) - plain.astype(int))
    assert diff[corner].mean() > 15                                     # the gauge panel
    assert diff[100:180, 130:190].max() == 0                            # the machine untouched
    red_rows = lambda f: (((f[..., 0] > 150) & (f[..., 1] < 60) & (f[..., 2] < 60)).mean(axis=1) > 0.6).sum()
    assert red_rows(with_overlay) == 0                                  # no event yet
    while not info["tip_up"]:                                           # the driver tips it
        _, _, term, trunc, info = env.step(info["driver_action"])
        assert not trunc
    assert red_rows(env.render()) >= 5                                  # the TIP-UP banner
    env.close()
    with pytest.raises(ValueError, match="render_camera = 'fisheye'; allowed"):
        make(render_mode="rgb_array", render_camera="fisheye")


def test_render_size_is_the_users_and_checked():
    env = make(render_mode="rgb_array", render_width=640, render_height=360)
    env.reset(seed=0)
    assert env.render().shape == (360, 640, 3)
    env.close()
    for kw in ({"render_width": 10}, {"render_height": 5000}, {"render_width": 320.5}):
        with pytest.raises(ValueError, match="render_"):
            make(render_mode="rgb_array", **kw)


def test_record_video_writes_mp4(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo
    env = RecordVideo(make(render_mode="rgb_array", scenario="smoke_static"), str(tmp_path / "videos"),
                      episode_trigger=lambda i: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(30):
        env.step(np.zeros(3, np.float32))
    env.close()
    files = list((tmp_path / "videos").glob("*.mp4"))
    assert files and files[0].stat().st_size > 1000


# --------------------------------------------------------------------------------------
# config
# --------------------------------------------------------------------------------------
def test_config_dict_yaml_and_errors(tmp_path):
    c = load_config({"reward": {"w_tracking": 2.0}, "cost": {"ltr_limit": 0.7}})
    assert c.reward.w_tracking == 2.0 and c.reward.w_progress == 1.0   # deep merge
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"sensors": {"imu_gyro": {"noise_std": 0.01}}}))
    assert load_config(p).sensors.imu_gyro.noise_std == 0.01
    with pytest.raises(ParameterError, match=r"config.reward: unknown key\(s\) \['w_speed'\]"):
        load_config({"reward": {"w_speed": 1.0}})
    with pytest.raises(ParameterError, match=r"cost.ltr_limit = 1.5 is outside the allowed range"):
        load_config({"cost": {"ltr_limit": 1.5}})
    with pytest.raises(ParameterError, match=r"config.machine.track_m"):
        load_config({"machine": {"track_m": -2.0}})
    # issue 17 small ones: /dev/zero used to be read until MemoryError; binary content
    if Path("/dev/zero").exists():
        with pytest.raises(ParameterError, match="larger than 1000000 bytes"):
            load_config("/dev/zero")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ParameterError, match="not UTF-8"):
        load_config(tmp_path / "bin.yaml")
    with pytest.raises(ParameterError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_reset_options_change_config_and_scenario():
    env = make()
    env.reset(seed=0, options={"config": {"cost": {"ltr_limit": 0.5}}, "scenario": "smoke_field"})
    assert env.unwrapped.cfg.cost.ltr_limit == 0.5
    assert env.unwrapped.scenario.name == "smoke_field"
    with pytest.raises(ParameterError, match="horizon_s cannot change"):
        env.reset(options={"config": {"estimator": {"horizon_s": 3.0}}})
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"scnario": "smoke_uturn"})


# --------------------------------------------------------------------------------------
# scenarios and suites
# --------------------------------------------------------------------------------------
def test_suites_sizes():
    assert len(list_scenarios("campaign")) >= 40
    assert len(list_scenarios("accident")) >= 8
    assert len(list_scenarios("static")) == 6
    for name in list_scenarios("accident"):
        sc = load(name)
        assert sc.danger and sc.mechanism


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d.update(colour="red"), r"unknown key\(s\) \['colour'\]"),
    (lambda d: d["configuration"].update(tank_fill="full"), "configuration.tank_fill"),
    (lambda d: d["path"].append({"arc": {"radius_m": 3.0, "angle_deg": 90}}),
     "below the machine's turning radius"),
    (lambda d: d["terrain"].update(surface="ice"), "terrain"),
    (lambda d: d.update(speed_kmh=80), "speed_kmh"),
    (lambda d: d.update(boom={"schedule": 5}), "boom.schedule: must be a non-empty list"),
])
def test_malformed_scenario_names_file_and_field(tmp_path, mutate, needle):
    data = yaml.safe_load(open(load("smoke_uturn").source))
    mutate(data)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=needle) as e:
        load(p)
    assert str(p) in str(e.value)


def _drive(name):
    env = make(scenario=name, action_mode="residual")
    env.reset(seed=0)
    while True:
        _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
        if term or trunc:
            env.close()
            return info


@pytest.mark.parametrize("name", list_scenarios("accident"))
def test_driver_alone_tips_on_every_accident(name):
    info = _drive(name)
    assert info["tip_up"] or info["rollover"]


@pytest.mark.parametrize("name", list_scenarios("campaign"))
def test_driver_alone_completes_every_campaign_scenario(name):
    info = _drive(name)
    assert not info["tip_up"] and not info["rollover"]
    assert info["is_success"]                                # reached the end of the path


def test_tracking_reward_is_bounded_when_the_machine_leaves_its_path():
    """reward_tracking = -w min((e/2 m)^2, 1): a machine that circles off its path gets
    -w per step at most, not a square that grows without bound."""
    env = make(scenario="smoke_uturn", action_mode="absolute")
    env.reset(seed=0)
    terms = []
    for _ in range(300):
        _, _, term, trunc, info = env.step(np.array([-0.6, 1.0, 0.0], np.float32))  # full lock
        terms.append(info["reward_tracking"])
        if term or trunc:
            break
    w = env.unwrapped.cfg.reward.w_tracking
    assert min(terms) == -w                     # saturated: far (> 2 m) off the path
    assert all(-w <= t <= 0.0 for t in terms)
    assert any(-w < t < 0.0 for t in terms)     # and quadratic on the way there


def test_safe_rl_six_tuple_recipe_and_round_trip():
    """The safety-gymnasium step shape (issue 18.3): a Lagrangian loop on the 6-tuple (the
    recipe of docs/training.md), the 6-tuple -> 5-tuple round trip bit-identical to the
    plain env, and the Lagrangian wrapper's reward - lambda * cost."""
    from rollover_gym.wrappers import (FromSafetyGymnasium, LagrangianCostWrapper,
                                       SafetyGymnasiumStep)
    # on a 20 % cross-slope |LTR_La| > 0.1 from the start: with that limit every step costs 1
    tight, slope = {"cost": {"ltr_limit": 0.1}}, "acc_cross_slope_bumps_20pct"
    env = SafetyGymnasiumStep(make(scenario=slope, action_mode="residual", config=tight))
    lam, lr, budget = 0.0, 0.05, 5.0
    for episode in range(2):                         # the recipe: rollouts, then dual ascent
        obs, info = env.reset(seed=episode)
        ep_cost = 0.0
        for _ in range(20):
            obs, reward, cost, terminated, truncated, info = env.step(np.zeros(3, np.float32))
            assert cost == info["cost"] and np.isfinite(reward)
            ep_cost += cost
            if terminated or truncated:
                break
        lam = max(0.0, lam + lr * (ep_cost - budget))
    assert ep_cost == 20.0 and lam == pytest.approx(2 * 0.05 * 15.0)
    plain = make(scenario="smoke_uturn")
    wrapped = FromSafetyGymnasium(SafetyGymnasiumStep(make(scenario="smoke_uturn")))
    a0, b0 = plain.reset(seed=3), wrapped.reset(seed=3)
    assert np.array_equal(a0[0], b0[0])
    rng = np.random.default_rng(0)
    for _ in range(10):
        act = rng.uniform(-1, 1, 3).astype(np.float32)
        a, b = plain.step(act), wrapped.step(act)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4] and a[4]["cost"] == b[4]["cost"]
    lag = LagrangianCostWrapper(make(scenario=slope, config=tight), multiplier=2.0)
    lag.reset(seed=0)
    _, r, _, _, info = lag.step(np.zeros(3, np.float32))
    assert r == pytest.approx(info["reward_progress"] + info["reward_tracking"]
                              + info["reward_intent"] + info["reward_smoothness"] - 2.0 * 1.0)


def test_a_faulty_required_sensor_does_not_stop_the_episode():
    """NaN bursts in the gyro / accelerometer / roll channels (a faulty sensor): the env's
    estimator holds its last estimate (info["estimate_held"]), the episode goes on, the LTR
    it reports stays finite."""
    env = make(scenario="smoke_uturn", action_mode="residual")
    env.reset(seed=0)
    sim = env.unwrapped.sim
    clean = sim.read_sensors
    bad_steps = set(range(5, 12))
    step = {"i": 0}

    def faulty():
        m = clean()
        if step["i"] in bad_steps:
            m = {**m, "yaw_rate_radps": float("nan"), "roll_rad": float("nan")}
        return m
    sim.read_sensors = faulty
    held = []
    for i in range(20):
        step["i"] = i
        _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
        held.append(info["estimate_held"])
        assert math.isfinite(info["ltr_la"]) and math.isfinite(info["ltr_lo"])
    assert held == [i in bad_steps for i in range(20)]
    assert env.unwrapped.estimator.held_samples == len(bad_steps)


def test_time_limit_leaves_a_slow_preventer_room():
    """Issue 18: truncation at max(duration_s, 2 x the driver's time to the end of the
    path); a machine standing still is truncated there, not at duration_s."""
    from rollover_gym.scenarios import TIME_LIMIT_SLACK, load
    sc = load("acc_road_90deg_25kmh_full")
    length = sc.route().length_m
    # the driver's time: the arc length over the stepwise intent (closed form here)
    starts = [p[0] for p in sc.speed_points] + [length]
    expect = sum((b - a) / v for (a, v), b in zip(sc.speed_points, starts[1:]))
    assert sc.driver_time_s() == pytest.approx(expect, rel=1e-3)
    limit = sc.time_limit_s()
    assert limit == pytest.approx(max(sc.duration_s, TIME_LIMIT_SLACK * expect), rel=1e-3)
    assert limit > sc.duration_s                              # 15 s was too short
    assert load("smoke_static").time_limit_s() == load("smoke_static").duration_s
    env = make(scenario="acc_road_90deg_25kmh_full", config={"sim": {"ctrl_hz": 10}})
    env.reset(seed=0)
    stop = np.array([-1.0, 0.0, 0.0], np.float32)            # brake and stand
    for k in range(10_000):
        _, _, term, trunc, info = env.step(stop)
        if term or trunc:
            break
    assert trunc and not term and info["t_s"] == pytest.approx(limit, abs=0.1 + 1e-9)
    env.close()


def _spiral_scenario(tmp_path, radii=(10.0, 9.6)):
    """Full circles of shrinking radius: the laps pass 0.4-0.8 m apart."""
    sc = {"name": "spiral", "suite": "smoke", "description": "laps 0.4 m apart",
          "seed_design": "test", "configuration": {"tank_fill": 0.0, "boom_folded": True,
                                                   "boom_height_m": 1.0},
          "terrain": {"kind": "plane", "surface": "asphalt"},
          "start": {"x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0},
          "path": [{"arc": {"radius_m": r, "angle_deg": 360.0}} for r in radii],
          "speed_kmh": 10.0, "noise": False, "duration_s": 200.0, "seed": 0}
    path = tmp_path / "spiral.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def test_progress_follows_the_path_in_order(tmp_path):
    """Issue 16.6: on a spiral whose laps pass 0.4 m apart, progress can grow only by what
    the machine drove (it cannot skip a lap), and the episode ends at the true end."""
    env = make(scenario=str(_spiral_scenario(tmp_path)))
    _, info = env.reset(seed=0)
    driven, last_xy, last_s = 0.0, (info["x_m"], info["y_m"]), info["progress_m"]
    while True:
        _, _, term, trunc, info = env.step(info["driver_action"])
        driven += math.hypot(info["x_m"] - last_xy[0], info["y_m"] - last_xy[1])
        last_xy = (info["x_m"], info["y_m"])
        # the nearest sample is 0.25 m apart; a path inside the machine's arc is shorter
        assert info["progress_m"] - last_s <= 1.0, (info["t_s"], info["progress_m"], last_s)
        last_s = info["progress_m"]
        if term or trunc:
            break
    length = env.unwrapped.route.length_m
    assert info["is_success"] and driven > 0.9 * length, (driven, length)
    env.close()


def test_leaving_the_field_is_its_own_event(tmp_path):
    """Issue 16.6: driving off the field's edge ends the episode as `left_field` (with its
    cost), not as a tip-up plus rollover from falling off the heightfield."""
    sc = yaml.safe_load((Path(rollover_gym.__file__).parent / "scenarios" / "data" / "smoke"
                         / "smoke_field.yaml").read_text())
    sc.update(name="off_the_edge", path=[{"straight": 3.0}, {"uturn": {"radius_m": 6.0,
                                                                       "direction": "left"}}],
              speed_kmh=12.0, duration_s=30.0, start={"x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0})
    sc["terrain"]["size_m"] = 50.0                     # the edge 25 m ahead of the start
    path = tmp_path / "edge.yaml"
    path.write_text(yaml.safe_dump(sc))
    env = make(scenario=str(path))
    _, info = env.reset(seed=0)
    costs = 0.0
    while True:           # the driver's speed, but straight on instead of into the U-turn
        action = np.array(info["driver_action"], np.float32)
        action[1] = 0.0                                  # zero steering (symmetric range)
        _, _, term, trunc, info = env.step(action)
        costs += info["cost_left_field"]
        if term or trunc:
            break
    assert term and info["left_field"] and not info["is_success"]
    assert not info["tip_up"] and not info["rollover"] and costs == 1.0
    # latched in the substep a front wheel comes within 1.5 m of the edge at x = 25 m; the
    # step ends <= 0.17 m later at 12 km/h
    wheelbase = env.unwrapped.sim.mp.wheelbase_m
    assert 25.0 - 1.5 - 0.6 <= info["x_m"] + wheelbase <= 25.0 - 1.5 + 0.25   # + one step
    env.close()


def test_the_driver_does_not_swerve_at_the_end_of_the_path():
    """Pure pursuit's look-ahead point continues the path's last direction beyond its end;
    clamped to the end point it closed in on the machine and the steering grew to 0.28 rad
    over the last 2 m of a straight traverse from 0.3 m off the line. Held 0.3 m off a
    straight path, the driver's steering over the last 4 m stays what it is mid-path
    (within 10 %: progress is the nearest 0.25 m path sample, which moves the look-ahead
    point by up to 0.25 m of its 4 m, +-6 % of the steering)."""
    from rollover_gym.envs.driver import PurePursuitDriver
    from rollover_gym.params import MachineParams
    from rollover_gym.scenarios.route import Path as RoutePath, Segment
    path = RoutePath([Segment("straight", length_m=20.0)])
    drv = PurePursuitDriver(MachineParams(), path)
    xs = np.arange(0.0, 20.01, 0.1)
    steer = np.array([drv.steer(x, -0.3, 0.0, 2.2)[0] for x in xs])
    mid = steer[np.argmin(abs(xs - 10.0))]
    assert mid > 0.05                                  # it steers back towards the line
    np.testing.assert_allclose(steer[xs >= 16.0], mid, rtol=0.1)
    assert path.point_at(25.0) == pytest.approx([25.0, 0.0])
