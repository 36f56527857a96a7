"""SprayerRollover-v0: a self-propelled sprayer that must not roll over (Gymnasium env)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from estimator import LTREstimator, ParamMaps

from .config import EnvConfig, load_config
from .driver import PurePursuitDriver
from .params import ParameterError
from .scenarios import Scenario, load
from .sim import Command, SimConfig, SprayerSim

OBS_MODES = ("estimator", "no_estimator", "privileged")
ACTION_MODES = ("absolute", "residual")

# (name, low, high, unit) -- the observation layout; values are clipped to the bounds
_BASE_OBS = [
    ("speed_mps", -5.0, 10.0, "m/s"), ("acc_x_mps2", -30.0, 30.0, "m/s^2"),
    ("acc_y_mps2", -30.0, 30.0, "m/s^2"), ("yaw_rate_radps", -3.0, 3.0, "rad/s"),
    ("roll_rad", -1.6, 1.6, "rad"), ("pitch_rad", -1.6, 1.6, "rad"),
    ("steer_rad", -0.7, 0.7, "rad"), ("cylinder_output_m", -0.1, 1.2, "m"),
    ("driver_speed", -1.0, 1.0, "action units"), ("driver_steer", -1.0, 1.0, "action units"),
    ("driver_boom", -1.0, 1.0, "action units"),
    ("lateral_error_m", -20.0, 20.0, "m"), ("heading_error_rad", -math.pi, math.pi, "rad"),
    ("curvature_now_1pm", -0.5, 0.5, "1/m"), ("curvature_ahead_1pm", -0.5, 0.5, "1/m"),
    ("curvature_far_1pm", -0.5, 0.5, "1/m"), ("speed_intent_mps", 0.0, 10.0, "m/s"),
    ("tank_fill", 0.0, 1.0, "-"), ("boom_folded", 0.0, 1.0, "-"),
    ("boom_tip_left_m", 0.0, 5.0, "m"), ("boom_tip_right_m", 0.0, 5.0, "m"),
]
_EST_OBS = [("ltr_la_est", -1.0, 1.0, "-"), ("ltr_lo_est", -1.0, 1.0, "-"),
            ("ltr_pred_max", 0.0, 1.0, "-"), ("beta_est_rad", -1.0, 1.0, "rad"),
            ("cornering_stiffness_per_weight", 0.0, 20.0, "1/rad"),
            ("time_to_limit_s", 0.0, 10.0, "s")]
_TRUE_OBS = [("ltr_la_true", -1.0, 1.0, "-"), ("ltr_lo_true", -1.0, 1.0, "-")]
REWARD_TERMS = ("progress", "tracking", "intent", "smoothness")
COST_TERMS = ("ltr", "tip_up", "rollover", "boom_strike")


class SprayerRolloverEnv(gym.Env):
    """A 17 t self-propelled sprayer (36 m boom, 5.2 t tank) driven along a scenario path;
    the agent acts on speed, steering and boom height to keep the load transfer safe.

    ## Description
    The PyBullet machine of :mod:`rollover_gym.sim` (ray-cast tyres, air bellows, slosh,
    parallelogram boom) follows a scenario (:mod:`rollover_gym.scenarios`): a path, a speed
    profile and a boom schedule, driven by a pure-pursuit driver who does not slow down for
    danger. The observation carries the on-board LTR estimator's outputs (seed §2.1);
    the safety cost comes from the simulated strain gauges (the true LTR).

    ## Action Space
    ``Box(-1, 1, (3,), float32)``; out-of-range values are clipped to the box (Gymnasium
    convention), NaN or a wrong shape raise ``ValueError``.

    | Num | Action | absolute mode maps [-1, 1] to | Unit |
    |-----|--------|-------------------------------|------|
    | 0 | speed command | [0, speed_max] (default 25 km/h) | m/s |
    | 1 | steering command | [-35 deg, 35 deg] (bicycle angle, + = left) | rad |
    | 2 | boom height command | [0.50, 3.15] | m |

    ``action_mode="residual"``: the action is added, in the same normalised units, to the
    driver's command (``info["driver_action"]``) and the sum is clipped to [-1, 1].

    ## Observation Space
    ``Box(float32)`` with finite bounds, layout in ``env.unwrapped.obs_names``; values are
    clipped to the bounds.

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | speed (IMU, rear axle) | -5 | 10 | m/s |
    | 1-2 | longitudinal, lateral specific force (IMU) | -30 | 30 | m/s^2 |
    | 3 | yaw rate (IMU) | -3 | 3 | rad/s |
    | 4-5 | roll, pitch (IMU) | -1.6 | 1.6 | rad |
    | 6 | steering angle (cylinder wire sensor) | -0.7 | 0.7 | rad |
    | 7 | boom-cylinder output x | -0.1 | 1.2 | m |
    | 8-10 | driver's speed, steering, boom command | -1 | 1 | action units |
    | 11 | lateral path error (left of path > 0) | -20 | 20 | m |
    | 12 | heading error | -pi | pi | rad |
    | 13-15 | path curvature here, at lookahead/2, at lookahead | -0.5 | 0.5 | 1/m |
    | 16 | driver's speed intent | 0 | 10 | m/s |
    | 17 | tank fill | 0 | 1 | - |
    | 18 | boom folded (0/1) | 0 | 1 | - |
    | 19-20 | boom height at the left, right wing tip (ultrasonic sensors) | 0 | 5 | m |
    | 21-22 | estimated LTR_La, LTR_Lo (``obs_mode != "no_estimator"``) | -1 | 1 | - |
    | 23 | predicted max abs LTR over the horizon | 0 | 1 | - |
    | 24 | estimated sideslip | -1 | 1 | rad |
    | 25 | estimated cornering stiffness / (m g) | 0 | 20 | 1/rad |
    | 26 | predicted time to the LTR limit (horizon if none) | 0 | 10 | s |
    | 27-28 | true LTR_La, LTR_Lo (``obs_mode="privileged"`` only) | -1 | 1 | - |

    ## Rewards
    ``reward = reward_progress + reward_tracking + reward_intent + reward_smoothness``
    (exactly; each in ``info``), weights ``config.reward.w_*``: progress along the path
    (1 per step at full speed), squared lateral error / (2 m)^2 (saturated at 1, i.e. 2 m
    off the path), squared deviation from the driver's command, squared action rate.

    ## Cost (safety-gymnasium convention, inside the 5-tuple)
    ``info["cost"] = cost_ltr + cost_tip_up + cost_rollover + cost_boom_strike`` from the
    true LTR: an indicator of max(|LTR_La|, |LTR_Lo|) > ``config.cost.ltr_limit`` (default
    0.8) or its normalised excess (``mode="excess"``), plus weighted one-off event costs.
    0 at reset.

    ## Episode End
    ``terminated``: rollover (tilt to the terrain > 45 deg or body on the ground) or the
    end of the path reached (``info["is_success"]``). ``truncated``: the scenario's
    ``duration_s`` only.

    ## Arguments
    ``gymnasium.make("rollover_gym:SprayerRollover-v0", scenario="smoke_uturn",
    config=None, render_mode=None, action_mode="absolute", obs_mode="estimator")``;
    ``scenario``: a name of :func:`rollover_gym.scenarios.list_scenarios` or a YAML path;
    ``config``: an :class:`~rollover_gym.config.EnvConfig`, a (partial, deep-merged) dict
    or a YAML path. ``reset(options={"scenario": ..., "config": {...}})`` changes them for
    the next episode (a change that would alter the spaces raises).

    ## Version History
    * v0: initial version (rollover-gym 0.1); before the first release the tracking term
      was made to saturate at 2 m off the path (it was unbounded). 2026-12-16, still v0
      (no release yet): the boom-tip height sensors were added as observations 19-20
      (the estimator's entries moved by two; a policy trained on the older layout is
      fed its own entries by name, see ``train.sb3_controller``), optional active boom
      levelling (``config.sim.boom_levelling``) and a closed tank
      (``config.sim.tank_model``); ``info["boom_clearance_m"]`` added.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, scenario: str | Scenario = "smoke_uturn", config=None,
                 render_mode: str | None = None, action_mode: str = "absolute",
                 obs_mode: str = "estimator"):
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode = {action_mode!r}; allowed: {list(ACTION_MODES)}")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode = {obs_mode!r}; allowed: {list(OBS_MODES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; allowed: "
                             f"{self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.action_mode = action_mode
        self.obs_mode = obs_mode
        self.cfg: EnvConfig = load_config(config)
        self.scenario: Scenario = load(scenario)
        layout = list(_BASE_OBS)
        if obs_mode != "no_estimator":
            layout += _EST_OBS
        if obs_mode == "privileged":
            layout += _TRUE_OBS
        self.obs_names = [n for n, *_ in layout]
        self._obs_lo = np.array([lo for _, lo, _, _ in layout], np.float32)
        self._obs_hi = np.array([hi for _, _, hi, _ in layout], np.float32)
        self.observation_space = spaces.Box(self._obs_lo, self._obs_hi, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": self.cfg.sim.ctrl_hz}
        self._horizon = self.cfg.estimator.horizon_s
        self._maps = ParamMaps.load()
        self.sim: SprayerSim | None = None
        self._done = False
        self._fig = None

    # ---- episode ----------------------------------------------------------------------
    def _sim_config(self) -> SimConfig:
        sc, c = self.scenario, self.cfg
        sensors = c.sensors if sc.noise else dataclasses.replace(c.sensors, noise=False)
        return SimConfig(machine=c.machine, terrain=sc.terrain, sensors=sensors,
                         sim_hz=c.sim.sim_hz, ctrl_hz=c.sim.ctrl_hz,
                         solver_iterations=c.sim.solver_iterations, tank_fill=sc.tank_fill,
                         boom_levelling=c.sim.boom_levelling, tank_model=c.sim.tank_model,
                         boom_folded=sc.boom_folded, boom_height_m=sc.boom_height_m,
                         x_m=sc.x_m, y_m=sc.y_m, heading_rad=sc.heading_rad, settle_s=1.0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"scenario", "config"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; allowed: "
                             "['config', 'scenario']")
        # atomic: the new config and scenario are checked and the simulator reset before
        # any of them is kept; a failure leaves the env as it was (a plain reset works)
        new_cfg, new_scenario = self.cfg, self.scenario
        if "config" in options:
            new_cfg = load_config(options["config"], base=self.cfg)
            if new_cfg.estimator.horizon_s != self._horizon:
                raise ParameterError("config.estimator.horizon_s cannot change after "
                                     "construction: it bounds the observation space")
            if new_cfg.sim.ctrl_hz != self.cfg.sim.ctrl_hz:
                raise ParameterError("config.sim.ctrl_hz cannot change after construction: "
                                     "it sets render_fps and the step length")
        if "scenario" in options:
            new_scenario = load(options["scenario"])
        sim_seed = int(self.np_random.integers(0, 2 ** 31 - 1))
        old = (self.cfg, self.scenario)
        self.cfg, self.scenario = new_cfg, new_scenario
        try:
            cfg = self._sim_config()
            if self.sim is None:
                self.sim = SprayerSim(cfg, seed=sim_seed)
            else:
                self.sim.reset(cfg, seed=sim_seed)
        except Exception:
            self.cfg, self.scenario = old
            if self.sim is not None:      # a half-reset world is not reused
                self.sim.close()
                self.sim = None
            raise
        self._done = False
        m = self.sim.mp
        self._v_max = self.cfg.speed_max_kmh / 3.6
        self.route = self.scenario.route()
        self.driver = PurePursuitDriver(m, self.route)
        e = self.cfg.estimator
        self.estimator = LTREstimator(self._maps, boom_folded=self.scenario.boom_folded,
                                      variant=e.variant, horizon_s=e.horizon_s,
                                      ltr_limit=self.cfg.cost.ltr_limit,
                                      predict_every=e.predict_every, inputs=e.inputs)
        self._meas = self.sim.read_sensors()
        self._est = self.estimator.update(self._meas)
        self._s = 0.0
        self._prev_action = np.zeros(3)
        self._events_seen: set[str] = set()
        self._driver_action = self._driver_command()
        obs = self._observation()
        info = self._info({k: 0.0 for k in REWARD_TERMS}, {k: 0.0 for k in COST_TERMS})
        return obs, info

    # ---- driver -------------------------------------------------------------------------
    def _driver_command(self) -> np.ndarray:
        m, meas = self.sim.mp, self._meas
        steer, s = self.driver.steer(meas["rtk_x_m"], meas["rtk_y_m"], meas["yaw_rad"],
                                     meas["speed_mps"])
        self._s = max(self._s, s)
        v = self.scenario.speed_at(self._s)
        h = self.scenario.boom_at(self.sim.t_s)
        return np.array([2.0 * v / self._v_max - 1.0, steer / m.steer_max_rad,
                         2.0 * (h - m.boom_height_min_m) / (m.boom_height_max_m
                                                            - m.boom_height_min_m) - 1.0])

    def _to_command(self, a: np.ndarray) -> Command:
        m = self.sim.mp
        return Command(speed_mps=float((a[0] + 1.0) * 0.5 * self._v_max),
                       steer_rad=float(a[1] * m.steer_max_rad),
                       boom_height_m=float(m.boom_height_min_m + (a[2] + 1.0) * 0.5
                                           * (m.boom_height_max_m - m.boom_height_min_m)))

    # ---- step ---------------------------------------------------------------------------
    def step(self, action):
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be 3 numbers (speed, steering, boom) in [-1, 1], "
                             f"got {type(action).__name__}: {action!r}"[:300]) from None
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,) (speed, steering, boom), got "
                             f"{a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended (terminated or truncated); call "
                               "reset() before step()")
        a = np.clip(a, -1.0, 1.0)
        driver = self._driver_action
        applied = np.clip(driver + a, -1.0, 1.0) if self.action_mode == "residual" else a
        s_before = self._s
        truth = self.sim.step(self._to_command(applied))
        self._meas = self.sim.read_sensors()
        self._est = self.estimator.update(self._meas)
        self._driver_action = self._driver_command()
        w = self.cfg.reward
        e_lat, _ = self._path_errors()
        dt = 1.0 / self.cfg.sim.ctrl_hz
        r = {"progress": w.w_progress * (self._s - s_before) / (self._v_max * dt),
             # saturated at 2 m off the path: bounded per step like the other terms (an
             # unbounded square gave -40 000 per episode to a machine that slid off its
             # path, and VecNormalize's return scale then flattened every other reward)
             "tracking": -w.w_tracking * min((e_lat / 2.0) ** 2, 1.0),
             "intent": -w.w_intent * float(np.sum((applied - driver) ** 2)) / 3.0,
             "smoothness": -w.w_smoothness * float(np.sum((applied - self._prev_action) ** 2)) / 3.0}
        self._prev_action = applied
        c = self._costs(truth)
        reward = float(sum(r.values()))
        success = self._s >= self.route.length_m - 1.0
        terminated = bool(truth.rollover or success)
        truncated = bool(not terminated and self.sim.t_s >= self.scenario.duration_s - 1e-9)
        info = self._info(r, c, success)
        self._done = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def _costs(self, truth) -> dict[str, float]:
        cc = self.cfg.cost
        worst = max(abs(truth.ltr_la), abs(truth.ltr_lo))
        if cc.mode == "indicator":
            c_ltr = 1.0 if worst > cc.ltr_limit else 0.0
        else:
            c_ltr = max(0.0, worst - cc.ltr_limit) / (1.0 - cc.ltr_limit)
        out = {"ltr": c_ltr}
        for ev, wgt in (("tip_up", cc.w_tip_up), ("rollover", cc.w_rollover),
                        ("boom_strike", cc.w_boom_strike)):
            happened = getattr(truth, ev)
            out[ev] = wgt if (happened and ev not in self._events_seen) else 0.0
            if happened:
                self._events_seen.add(ev)
        return out

    # ---- observation / info -------------------------------------------------------------
    def _path_errors(self) -> tuple[float, float]:
        meas = self._meas
        i = self.driver._idx
        xy = self.route.xy
        j = min(i + 1, len(xy) - 1)
        i0 = max(0, j - 1)
        tx, ty = xy[j] - xy[i0]
        heading = math.atan2(ty, tx)
        dx, dy = meas["rtk_x_m"] - xy[i0][0], meas["rtk_y_m"] - xy[i0][1]
        e_lat = -math.sin(heading) * dx + math.cos(heading) * dy
        e_head = math.atan2(math.sin(meas["yaw_rad"] - heading), math.cos(meas["yaw_rad"] - heading))
        return e_lat, e_head

    def _curvature(self, s: float) -> float:
        return float(self.route.curvature_at(s))

    # ---- public preview of the driver's plan (for model-predictive preventers) -----------
    def path_preview(self, ahead_m) -> tuple[np.ndarray, np.ndarray]:
        """The planned path ahead of the machine: (curvature [1/m], + = left; the driver's
        speed intent [m/s]) at the distances ``ahead_m`` [m] beyond the current progress.
        This is the guidance line and speed plan a real machine's controller knows."""
        s = self._s + np.asarray(ahead_m, dtype=float)
        kappa = self.route.curvature_at(np.clip(s, 0.0, self.route.length_m))
        speed = self.scenario.speed_at(s)
        return kappa, speed

    def boom_preview(self, ahead_s) -> np.ndarray:
        """The driver's boom-height plan [m] at ``ahead_s`` [s] from now."""
        return np.array([self.scenario.boom_at(self.sim.t_s + float(t)) for t in ahead_s])

    @property
    def last_measurement(self) -> dict:
        """The sensor readings of the current step (what the estimator was fed)."""
        return self._meas

    def current_observation(self) -> np.ndarray:
        """The observation of the current state (what the last reset/step returned)."""
        return self._observation()

    def _observation(self) -> np.ndarray:
        meas, sc = self._meas, self.scenario
        e_lat, e_head = self._path_errors()
        la = self.cfg.lookahead_m
        vals = [meas["speed_mps"], meas["acc_x_mps2"], meas["acc_y_mps2"],
                meas["yaw_rate_radps"], meas["roll_rad"], meas["pitch_rad"], meas["steer_rad"],
                meas["cylinder_output_m"], *self._driver_action, e_lat, e_head,
                self._curvature(self._s), self._curvature(self._s + la / 2),
                self._curvature(self._s + la), sc.speed_at(self._s), meas["tank_fill"],
                float(sc.boom_folded), meas["boom_tip_left_m"], meas["boom_tip_right_m"]]
        if self.obs_mode != "no_estimator":
            e = self._est
            mg = self.sim.total_mass_kg * 9.81
            ttl = e.time_to_limit_s if math.isfinite(e.time_to_limit_s) else self._horizon
            vals += [e.ltr_la, e.ltr_lo, e.ltr_pred_max, e.beta, e.cornering_stiffness / mg,
                     min(ttl, self._horizon)]
        if self.obs_mode == "privileged":
            t = self.sim.truth()
            vals += [t.ltr_la, t.ltr_lo]
        return np.clip(np.asarray(vals, dtype=np.float32), self._obs_lo, self._obs_hi)

    def _info(self, r: dict, c: dict, success: bool = False) -> dict[str, Any]:
        t = self.sim.truth()
        info = {"ltr_la": self._est.ltr_la, "ltr_lo": self._est.ltr_lo,
                "ltr_la_true": t.ltr_la, "ltr_lo_true": t.ltr_lo,
                "ltr_abs_max": max(abs(t.ltr_la), abs(t.ltr_lo)),
                "cost": float(sum(c.values())), "tip_up": t.tip_up, "rollover": t.rollover,
                "boom_strike": t.boom_strike, "is_success": bool(success),
                "boom_clearance_m": float(np.min(t.boom_tip_clearance_m)),
                "speed_mps": t.speed_mps, "boom_height_m": t.boom_height_m,
                "tank_fill": t.tank_fill, "t_s": t.t_s,
                "driver_action": self._driver_action.astype(np.float32),
                "x_m": float(t.position_m[0]), "y_m": float(t.position_m[1]),
                "yaw_rad": t.yaw_rad, "yaw_rate_radps": t.yaw_rate_radps,
                "lat_acc_mps2": t.lat_acc_mps2, "roll_rad": t.roll_rad, "pitch_rad": t.pitch_rad,
                "steer_rad": t.steer_rad, "progress_m": self._s, "scenario": self.scenario.name}
        for k in REWARD_TERMS:
            info[f"reward_{k}"] = float(r[k])
        for k in COST_TERMS:
            info[f"cost_{k}"] = float(c[k])
        return info

    # ---- rendering ----------------------------------------------------------------------
    def render(self):
        if self.render_mode is None or self.sim is None:
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt            # "human": a window (needs a display)
        if self._fig is None:
            self._fig = plt.figure("SprayerRollover-v0")
            self._im = plt.imshow(frame)
            plt.axis("off")
        else:
            self._im.set_data(frame)
        plt.pause(0.001)
        return None

    def _frame(self, width: int = 320, height: int = 240) -> np.ndarray:
        import pybullet as pb
        p = self.sim.client
        t = self.sim.truth()
        x, y, z = t.position_m
        yaw = math.degrees(t.yaw_rad)
        view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=(x + 1.5 * math.cos(t.yaw_rad), y + 1.5 * math.sin(t.yaw_rad), z + 1.5),
            distance=22.0, yaw=yaw - 140.0, pitch=-25.0, roll=0.0, upAxisIndex=2)
        proj = p.computeProjectionMatrixFOV(fov=50.0, aspect=width / height, nearVal=0.5,
                                            farVal=200.0)
        img = p.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER)
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
        return np.ascontiguousarray(rgba[:, :, :3])

    def close(self):
        if self.sim is not None:
            self.sim.close()
            self.sim = None
        if self._fig is not None:
            import matplotlib.pyplot as plt
            plt.close(self._fig)
            self._fig = None
