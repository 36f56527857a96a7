"""SprayerRollover-v0: a self-propelled sprayer that must not roll over (Gymnasium env).

The step is a short template -- act (:mod:`.actions`) -> simulate (:mod:`rollover_gym.sim`)
-> observe (:mod:`.observation`, the estimator) -> reward and cost (:mod:`.rewards`) ->
episode end -> info; rendering is in :mod:`.render`, the previews of the plan ahead in
:mod:`.preview`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from estimator import LTREstimator, ParamMaps, VehicleParams
from estimator.models import G_MPS2

from ..params import ParameterError
from ..scenarios import Scenario, load
from ..sim import SimConfig, SprayerSim
from ..sim.disturbances import disturbance_inputs
from ..sim.faults import FaultInjector
from .actions import ACTION_MODES, ActionMap
from .config import EnvConfig, load_config
from .context import ControlContext
from .driver import PurePursuitDriver
from .observation import OBS_MODES, ObservationBuilder
from .overlay import FrameOverlay
from .preview import PlanPreview
from .render import Renderer
from .rewards import COST_TERMS, REWARD_TERMS, CostTerms, reward_terms, zero_terms


class SprayerRolloverEnv(PlanPreview, gym.Env):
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

    ## Cost (in ``info``; the step stays Gymnasium's 5-tuple)
    safety-gymnasium's 6-tuple ``(obs, reward, cost, terminated, truncated, info)`` is
    :class:`rollover_gym.wrappers.SafetyGymnasiumStep` around this env.
    ``info["cost"] = cost_ltr + cost_tip_up + cost_rollover + cost_boom_strike`` from the
    true LTR: an indicator of max(|LTR_La|, |LTR_Lo|) > ``config.cost.ltr_limit`` (default
    0.8) or its normalised excess (``mode="excess"``), plus weighted one-off event costs.
    0 at reset.

    ## Episode End
    ``terminated``: rollover (tilt to the terrain > 45 deg or body on the ground), a wheel at
    the edge of the field (``info["left_field"]``; not a tip-up or rollover) or the
    end of the path reached (``info["is_success"]``). ``truncated``: the scenario's time
    limit only, ``Scenario.time_limit_s()``: its ``duration_s`` or twice the driver's time
    to the end of the path, whichever is longer.

    ## Controller interface
    What a controller may use besides ``obs`` and ``info`` (all public, documented here):
    :meth:`control_context` (machine, :class:`~.actions.ActionMap`, action mode,
    observation names, LTR limit, control rate), :meth:`path_preview` and
    :meth:`boom_preview` (the driver's plan), :meth:`vehicle_params` (the estimator's
    calibrated parameters at a fill and boom position), :meth:`current_observation` and
    :attr:`last_measurement`. Reach them through wrappers with ``env.unwrapped``.

    ## Arguments
    ``gymnasium.make("rollover_gym:SprayerRollover-v0", scenario="smoke_uturn",
    config=None, render_mode=None, action_mode="absolute", obs_mode="estimator",
    render_width=320, render_height=240, render_camera="chase", render_overlay=True)``;
    ``render_camera``: ``"chase"`` (behind and above, the boom's span fills ~75 % of the
    width), ``"top"`` or ``"side"`` (:mod:`.render`); ``render_overlay``: LTR gauges (true
    bar, estimated tick, limit), wheel loads, speed and latched events drawn on the frame
    (:mod:`.overlay`); ``env.unwrapped.render_label`` adds a label (e.g. the controller);
    ``scenario``: a name of :func:`rollover_gym.scenarios.list_scenarios` or a YAML path;
    ``config``: an :class:`~rollover_gym.envs.config.EnvConfig`, a (partial, deep-merged) dict
    or a YAML path. ``reset(options={"scenario": ..., "config": {...}})`` changes them for
    the next episode (a change that would alter the spaces raises).

    ## Version History
    * v0: initial version (rollover-gym 0.1); before the first release the tracking term
      was made to saturate at 2 m off the path (it was unbounded). 2026-12-16, still v0
      (no release yet): the boom-tip height sensors were added as observations 19-20
      (the estimator's entries moved by two; a policy trained on the older layout is
      fed its own entries by name, see ``train.sb3_controller``), optional active boom
      levelling (``config.sim.boom_levelling``) and a closed tank
      (``config.sim.tank_model``); ``info["boom_clearance_m"]`` added. 2026-12-25:
      ``info["boom_gap_m"]``, the whole boom's least distance to the ground among
      PyBullet's contact points (inf beyond their ~0.08 m threshold; <= 0 is a strike),
      where ``boom_clearance_m`` is the two tips' nozzle line only.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, scenario: str | Scenario = "smoke_uturn", config=None,
                 render_mode: str | None = None, action_mode: str = "absolute",
                 obs_mode: str = "estimator", render_width: int = 320,
                 render_height: int = 240, render_camera: str = "chase",
                 render_overlay: bool = True):
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode = {action_mode!r}; allowed: {list(ACTION_MODES)}")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode = {obs_mode!r}; allowed: {list(OBS_MODES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; allowed: "
                             f"{self.metadata['render_modes']}")
        for name, v in (("render_width", render_width), ("render_height", render_height)):
            if isinstance(v, bool) or not isinstance(v, int) or not 64 <= v <= 1920:
                raise ValueError(f"{name} = {v!r} must be an integer in [64, 1920] (pixels)")
        self.render_mode = render_mode
        self.render_size = (render_width, render_height)
        self.action_mode = action_mode
        self.obs_mode = obs_mode
        self.cfg: EnvConfig = load_config(config)
        self.scenario: Scenario = load(scenario)
        self._horizon = self.cfg.estimator.horizon_s
        self._obs = ObservationBuilder(obs_mode, self._horizon)
        self.obs_names = self._obs.names
        self.observation_space = self._obs.space()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": self.cfg.sim.ctrl_hz}
        self._maps = ParamMaps.load()
        self.sim: SprayerSim | None = None
        self._done = False
        self._renderer = Renderer(render_camera, render_overlay)
        self.render_label = ""      # shown after the scenario name on the overlay (a controller)

    # ---- episode ----------------------------------------------------------------------
    def _sim_config(self) -> SimConfig:
        sc, c = self.scenario, self.cfg
        sensors = c.sensors if sc.noise else dataclasses.replace(c.sensors, noise=False)
        return SimConfig(machine=c.machine, terrain=sc.terrain, sensors=sensors,
                         sim_hz=c.sim.sim_hz, ctrl_hz=c.sim.ctrl_hz,
                         solver_iterations=c.sim.solver_iterations, tank_fill=sc.tank_fill,
                         boom_levelling=c.sim.boom_levelling, tank_model=c.sim.tank_model,
                         heightfield=c.sim.heightfield,
                         boom_folded=sc.boom_folded, boom_height_m=sc.boom_height_m,
                         x_m=sc.x_m, y_m=sc.y_m, heading_rad=sc.heading_rad)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        new_cfg, new_scenario = self._checked_options(options)
        sim_seed = int(self.np_random.integers(0, 2 ** 31 - 1))
        self._reset_sim(new_cfg, new_scenario, sim_seed)
        self._done = False
        self.actions = ActionMap.for_machine(self.sim.mp, self.cfg.speed_max_kmh)
        self.route = self.scenario.route()
        self._time_limit_s = self.scenario.time_limit_s()
        self.driver = PurePursuitDriver(self.sim.mp, self.route,
                                        ctrl_dt_s=1.0 / self.cfg.sim.ctrl_hz)
        e = self.cfg.estimator
        self.estimator = LTREstimator(self._maps, boom_folded=self.scenario.boom_folded,
                                      variant=e.variant, horizon_s=e.horizon_s,
                                      ltr_limit=self.cfg.cost.ltr_limit,
                                      predict_every=e.predict_every, inputs=e.inputs,
                                      offset_correction=e.offset_correction,
                                      height_scale=e.height_scale,
                                      on_invalid="hold")    # a faulty sensor: never raises
        self._meas = self.sim.read_sensors()
        self._s = 0.0
        self._faults = FaultInjector(self.cfg.sensors.faults + self.scenario.sensor_faults)
        self._est = self.estimator.update(self._faults.apply(self._meas),
                                          self._curvature_ahead())
        self._prev_action = np.zeros(3)
        self._costs = CostTerms(self.cfg.cost)
        self._driver_action = self._driver_command()
        obs = self._observation()
        info = self._info(zero_terms(REWARD_TERMS), zero_terms(COST_TERMS))
        return obs, info

    def _checked_options(self, options: dict | None) -> tuple[EnvConfig, Scenario]:
        """The config and scenario of the next episode (checked; nothing kept yet)."""
        options = dict(options or {})
        unknown = set(options) - {"scenario", "config"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; allowed: "
                             "['config', 'scenario']")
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
        return new_cfg, new_scenario

    def _reset_sim(self, new_cfg: EnvConfig, new_scenario: Scenario, sim_seed: int) -> None:
        """Atomic: the simulator is reset before the new config and scenario are kept; a
        failure leaves the env as it was (a plain reset works)."""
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

    # ---- driver -------------------------------------------------------------------------
    def _driver_command(self) -> np.ndarray:
        meas = self._meas
        steer, s = self.driver.steer(meas["rtk_x_m"], meas["rtk_y_m"], meas["yaw_rad"],
                                     meas["speed_mps"])
        self._s = max(self._s, s)
        return self.actions.from_units(self.scenario.speed_at(self._s), steer,
                                       self.scenario.boom_at(self.sim.t_s, self._s))

    # ---- step ---------------------------------------------------------------------------
    def step(self, action):
        a = self._checked_action(action)
        driver = self._driver_action
        applied = ActionMap.to_absolute(a, driver, self.action_mode)           # act
        s_before = self._s
        truth = self.sim.step(self._disturbed(self.actions.to_command(applied)))  # simulate
        self._meas = self.sim.read_sensors()                                  # observe
        self._driver_action = self._driver_command()     # (the progress, for the preview)
        self._est = self.estimator.update(self._faults.apply(self._meas),
                                          self._curvature_ahead())
        errors = self._path_errors()          # once a step: the reward and the observation
        r = reward_terms(self.cfg.reward, self._s - s_before,                 # reward
                         self.actions.speed_max_mps * (1.0 / self.cfg.sim.ctrl_hz), errors[0],
                         applied, driver, self._prev_action)
        self._prev_action = applied
        c = self._costs(truth)                                                # cost
        reward = float(sum(r.values()))
        success = self._s >= self.route.length_m - 1.0                        # episode end
        terminated = bool(truth.rollover or truth.left_field or success)
        truncated = bool(not terminated and self.sim.t_s >= self._time_limit_s - 1e-9)
        info = self._info(r, c, success)
        self._done = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return self._observation(errors), reward, terminated, truncated, info

    def _disturbed(self, cmd):
        """The command with the scenario's active disturbances (:mod:`..sim.disturbances`):
        a steering offset (the wheels still stop at the lock) and the chassis push."""
        if not self.scenario.disturbances:
            return cmd
        steer, force = disturbance_inputs(self.scenario.disturbances, self.sim.t_s, self._s)
        self.sim.lateral_force_n = force
        lock = self.sim.mp.steer_max_rad
        return dataclasses.replace(cmd, steer_rad=min(max(cmd.steer_rad + steer, -lock), lock))

    def _checked_action(self, action) -> np.ndarray:
        """The action as float64 (3,), clipped to the box; NaN, a wrong shape or a step
        outside an episode raise."""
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
        return np.minimum(np.maximum(a, -1.0), 1.0)     # (np.clip's values, ~3 us less)

    # ---- observation / info -------------------------------------------------------------
    def _path_errors(self) -> tuple[float, float]:
        meas = self._meas
        return self.driver.path_errors(meas["rtk_x_m"], meas["rtk_y_m"], meas["yaw_rad"])

    def _curvature(self, s: float) -> float:
        return float(self.route.curvature_at(s))

    def _observation(self, path_errors: tuple[float, float] | None = None) -> np.ndarray:
        la, s = self.cfg.lookahead_m, self._s
        return self._obs.build(
            self._meas, self._driver_action,
            self._path_errors() if path_errors is None else path_errors,
            (self._curvature(s), self._curvature(s + la / 2), self._curvature(s + la)),
            self.scenario.speed_at(s), self.scenario.boom_folded, estimate=self._est,
            total_mass_kg=self.sim.total_mass_kg, truth=self.sim.truth())

    def _info(self, r: dict, c: dict, success: bool = False) -> dict[str, Any]:
        t = self.sim.truth()
        info = {"ltr_la": self._est.ltr_la, "ltr_lo": self._est.ltr_lo,
                "ltr_la_true": t.ltr_la, "ltr_lo_true": t.ltr_lo,
                "ltr_abs_max": max(abs(t.ltr_la), abs(t.ltr_lo)),
                "cost": float(sum(c.values())), "tip_up": t.tip_up, "rollover": t.rollover,
                "boom_strike": t.boom_strike, "left_field": t.left_field,
                "is_success": bool(success),
                "boom_clearance_m": float(np.min(t.boom_tip_clearance_m)),
                "boom_gap_m": float(t.boom_gap_m),
                "speed_mps": t.speed_mps, "boom_height_m": t.boom_height_m,
                "tank_fill": t.tank_fill, "t_s": t.t_s,
                "driver_action": self._driver_action.astype(np.float32),
                "x_m": float(t.position_m[0]), "y_m": float(t.position_m[1]),
                "yaw_rad": t.yaw_rad, "yaw_rate_radps": t.yaw_rate_radps,
                "lat_acc_mps2": t.lat_acc_mps2, "roll_rad": t.roll_rad, "pitch_rad": t.pitch_rad,
                "steer_rad": t.steer_rad, "progress_m": self._s, "scenario": self.scenario.name,
                "estimate_held": bool(self._est.held),
                "estimate_quality": float(self._est.quality), "estimate_sliding": self._est.sliding,
                "estimate_faults": ",".join(self._est.faults)}
        for k in REWARD_TERMS:
            info[f"reward_{k}"] = float(r[k])
        for k in COST_TERMS:
            info[f"cost_{k}"] = float(c[k])
        return info

    # ---- the controller interface (documented above) -------------------------------------
    def control_context(self) -> ControlContext:
        """What a controller may know about this env (see ``## Controller interface``)."""
        machine = self.sim.mp if self.sim is not None else self.cfg.machine
        return ControlContext(machine=machine,
                              actions=ActionMap.for_machine(machine, self.cfg.speed_max_kmh),
                              action_mode=self.action_mode, obs_names=tuple(self.obs_names),
                              ltr_limit=self.cfg.cost.ltr_limit, ctrl_hz=self.cfg.sim.ctrl_hz)

    def vehicle_params(self, tank_fill: float, cylinder_output_m: float) -> VehicleParams:
        """The estimator's calibrated vehicle parameters (seed §2.2 maps) of this episode's
        boom configuration at a tank fill [-] and boom-cylinder output [m]."""
        return self.estimator.vehicle_params(tank_fill, cylinder_output_m)

    @property
    def has_episode(self) -> bool:
        """True once ``reset`` has started an episode (until ``close``)."""
        return self.sim is not None

    @property
    def last_measurement(self) -> dict:
        """The sensor readings of the current step (what the estimator was fed)."""
        return self._meas

    def current_observation(self) -> np.ndarray:
        """The observation of the current state (what the last reset/step returned)."""
        return self._observation()

    # ---- rendering ----------------------------------------------------------------------
    def render(self):
        if self.render_mode is None or self.sim is None:
            return None
        return self._renderer.render(self.sim, self.render_mode, *self.render_size,
                                     path_xy=self.route.xy, overlay=self._overlay())

    def _frame(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        w, h = self.render_size
        return self._renderer.frame(self.sim, width or w, height or h, self.route.xy,
                                    self._overlay())

    def _overlay(self) -> FrameOverlay:
        t = self.sim.truth()
        events = tuple(n for n, on in (("tip-up", t.tip_up), ("rollover", t.rollover),
                                       ("boom strike", t.boom_strike)) if on)
        static_n = self.sim.total_mass_kg * G_MPS2 / 4.0
        return FrameOverlay(t.t_s, t.speed_mps, t.ltr_la, self._est.ltr_la, t.ltr_lo,
                            self._est.ltr_lo, self.cfg.cost.ltr_limit,
                            tuple(float(f) for f in t.wheel_loads_n), static_n, events,
                            f"{self.scenario.name}  {self.render_label}".strip())

    def close(self):
        if self.sim is not None:
            self.sim.close()
            self.sim = None
        self._renderer.close()
