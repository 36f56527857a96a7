"""The PyBullet sprayer: ray-cast tyres, air bellows, boom, tank slosh, sensors, true LTR.

Split after panda-gym: :class:`SprayerSim` owns its own PyBullet client (DIRECT), the
terrain (:mod:`rollover_gym.terrain`) and the machine loaded from ``assets/sprayer.urdf``
(generated from :mod:`rollover_gym.params`). The Gymnasium environment sits on top.

Why tyres by ray cast (DESIGN §3): PyBullet's contact normal forces are far too noisy to be
a ground truth (LTR std 0.19 per step at rest on a plane, measured on a prototype). Each
wheel casts one ray along its own -z axis; the tyre is a radial spring-damper; lateral and
longitudinal forces come from a brush-like tyre model with relaxation (see
:meth:`SprayerSim._tyre_forces`) and are applied at the contact point with
``applyExternalForce``. Wheels do not collide; chassis and boom do.

Units SI, angles in rad, frames ISO 8855 (x forward, y left, z up).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from .massprops import static_axle_loads_n
from .params import G_MPS2, MachineParams, ParameterError, check_range
from .terrain import Terrain, TerrainConfig
from .tyre import TyreCoefficients, horizontal_forces, radial_force
from .urdf import (BOOM_SECTION_M, CORNERS, DUMMY_MASS_KG, boom_height_sensor_points,
                   boom_slant_pivot_z_m, boom_truss_z_m, box_inertia, chassis_collision_box,
                   machine_urdf_path, wheel_inertia, wing_sections)

TIP_UP_LIFT_M = 0.05       # NHTSA two-wheel-lift criterion: 2 in (50.8 mm), rounded (DESIGN §3)
ROLLOVER_TILT_RAD = math.radians(45.0)   # rollover: tilt relative to the terrain > 45 deg
RAY_ABOVE_M = 0.3          # ray starts this far above the wheel centre (below the chassis box)
RAY_BELOW_M = 1.0          # and ends this far below the tyre's unloaded radius
LOW_SPEED_MPS = 1.0        # below this the tyre's standstill damping fades in
REVERSE_SPEED_MAX_MPS = 2.5
GROUND_GROUP, ROBOT_GROUP = 2, 1   # collision groups: tyre rays only see the ground
DRIVE_KP, DRIVE_KI = 3.0, 2.0      # hydrostatic speed loop gains [1/s], [1/s^2] (assumption)
GATE_PERIOD_S = 0.1                # collision-gating check period (>= one control period)
NORMAL_UPDATE_M = 0.05             # field: analytic normal re-evaluated every 5 cm of travel
HOLD_OMEGA = 2 * math.pi * 15.0    # holding PD joints (liquid level, folds): 15 Hz ...
HOLD_W2 = HOLD_OMEGA ** 2
HOLD_2ZW = 2 * 0.7 * HOLD_OMEGA    # ... damping ratio 0.7 (explicit: omega dt = 0.39 at 240 Hz)
FOLD_OMEGA = 2 * math.pi * 3.0     # wing folds: 3 Hz on the wing's own inertia; the coupled
FOLD_W2 = FOLD_OMEGA ** 2          # two-section chain has faster modes, which went unstable
FOLD_2ZW = 2 * 0.7 * FOLD_OMEGA    # at 15 Hz (explicit PD); deflection < 1 mrad under braking
STEER_OMEGA = 2 * math.pi * 8.0    # steering PD: 8 Hz, zeta 0.7 on the wheel's kingpin inertia
STEER_W2 = STEER_OMEGA ** 2        # (omega dt = 0.21); the tyre forces act below the kingpin,
STEER_2ZW = 2 * 0.7 * STEER_OMEGA  # so they apply no moment about it
BOOM_LEVELLING_MODES = ("active", "passive", "locked")
TANK_MODELS = ("open", "closed")
SLANT_GYRO_KP = 24.0               # [1/s] active levelling: valve rate per rad of boom roll error
SLANT_COMPLIANCE_ZETA = 1.0       # damping ratio of the slant cylinder's compliance (assumption)
SLANT_GYRO_KD = 24.0               # [-] and per rad/s of boom roll rate (assumption, tuned here)
BOOM_SENSOR_RANGE_M = 5.0          # ultrasonic boom-height sensor range (reads this beyond)


class SimulationDivergedError(RuntimeError):
    """The physics produced a non-finite or impossible state (a chassis faster than
    ``DIVERGED_SPEED_MPS`` or spinning faster than ``DIVERGED_RATE_RADPS``); the episode
    cannot continue."""


MAX_BODY_REUSE = 256        # resets on one world before it is rebuilt (memory bound)
SIM_HZ_MIN = 160             # measured: 60-140 Hz blow up within 0.1 s (unfolded boom)
DIVERGED_SPEED_MPS = 50.0    # 4x the machine's top speed; a tumbling chassis stays < 15
DIVERGED_RATE_RADPS = 30.0   # a rolling-over chassis turns at 2-5 rad/s


# --------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorChannel:
    """Noise model of one sensor channel: value + bias + N(0, noise_std), sampled at rate_hz."""

    noise_std: float = 0.0
    bias: float = 0.0
    rate_hz: float = 100.0
    resolution: float = 0.0     # quantisation step of the reading (0: none)

    def validate(self, name: str) -> None:
        check_range(f"{name}.noise_std", self.noise_std, 0.0, None)
        check_range(f"{name}.bias", self.bias, None, None)
        check_range(f"{name}.rate_hz", self.rate_hz, 0.0, 1000.0, lo_open=True)
        check_range(f"{name}.resolution", self.resolution, 0.0, 1.0)

    def apply(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Bias, noise N(0, noise_std), then quantisation to the resolution."""
        out = values + self.bias
        if self.noise_std > 0:
            out = out + rng.normal(0.0, self.noise_std, len(values))
        if self.resolution > 0:
            out = np.round(out / self.resolution) * self.resolution
        return out


def _ch(std: float = 0.0, bias: float = 0.0, rate: float = 100.0, res: float = 0.0):
    return field(default_factory=lambda: SensorChannel(std, bias, rate, res))


@dataclass(frozen=True)
class SensorConfig:
    """Sensor suite of seed §2.3 (defaults: typical automotive-grade MEMS IMU, RTK GNSS).

    ``noise=False`` returns the exact state for every channel (bias and noise ignored,
    sampled at every read).
    """

    noise: bool = True
    imu_velocity: SensorChannel = _ch(0.02, 0.0, 100.0)      # m/s
    imu_accel: SensorChannel = _ch(0.05, 0.0, 100.0)         # m/s^2
    imu_gyro: SensorChannel = _ch(0.002, 0.0, 100.0)         # rad/s
    imu_angle: SensorChannel = _ch(0.002, 0.0, 100.0)        # rad
    rtk_position: SensorChannel = _ch(0.02, 0.0, 10.0)       # m
    boom_cylinder: SensorChannel = _ch(0.001, 0.0, 100.0)    # m (wire sensor)
    steer_cylinder: SensorChannel = _ch(0.0005, 0.0, 100.0)  # m (wire sensor)
    bellows: SensorChannel = _ch(0.001, 0.0, 100.0)          # m (wire sensor)
    # ultrasonic boom-height sensors near the wing tips (commercial boom-height control:
    # ~1 cm noise, a 2 cm reading step, 10 Hz); they also feed the active levelling
    boom_height: SensorChannel = _ch(0.01, 0.0, 10.0, 0.02)  # m

    def __post_init__(self) -> None:
        if not isinstance(self.noise, bool):
            raise ParameterError(f"sensors.noise = {self.noise!r} must be true or false")
        for f in fields(self):
            if f.name != "noise":
                ch = getattr(self, f.name)
                if not isinstance(ch, SensorChannel):
                    raise ParameterError(f"sensors.{f.name} must be a SensorChannel")
                ch.validate(f"sensors.{f.name}")


@dataclass(frozen=True)
class SimConfig:
    """Everything the simulator needs for one episode.

    =======================  =====  ===========================================================
    field                    unit   meaning (allowed range)
    =======================  =====  ===========================================================
    sim_hz                   Hz     physics rate (160..2000), a multiple of ``ctrl_hz``:
                                    below 160 Hz the liquid-level and wing-fold holding
                                    loops (tuned for 240 Hz) diverge
    ctrl_hz                  Hz     control rate (1..sim_hz)
    tank_fill                -      liquid fill fraction (0..1)
    boom_folded              -      wings folded for transport (True) or unfolded (36 m)
    boom_height_m            m      initial boom height (machine's 0.50..3.15)
    slosh                    -      liquid slosh as an equivalent spring-mass (on/off)
    boom_levelling           -      slant joint: ``"active"`` (levelled to the ground line by
                                    the two tip height sensors), ``"passive"`` (trapeze
                                    pendulum with a damper) or ``"locked"`` (held to the
                                    chassis); a folded boom is always locked. Default
                                    ``"active"`` (``"locked"``: the model before 2026-12-16)
    tank_model               -      ``"closed"`` (default: the closed flared tank of the
                                    rated capacity, the free surface meets the roof, no
                                    slosh when full) or ``"open"`` (the earlier open-tank
                                    model, kept for comparison)
    spray_rate_l_per_ha      L/ha   consumption while spraying (0 = off; 0..1000)
    liquid_density_kg_per_l  kg/L   spray liquid density (0.8..1.5)
    x_m, y_m, heading_rad    m,rad  initial pose on the terrain
    settle_s                 s      physics time to settle at rest before t = 0 (0..10)
    solver_iterations        -      PyBullet constraint-solver iterations (1..200)
    =======================  =====  ===========================================================
    """

    machine: MachineParams = field(default_factory=MachineParams)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    sim_hz: int = 240
    ctrl_hz: int = 20
    tank_fill: float = 1.0
    boom_folded: bool = False
    boom_height_m: float = 1.0
    slosh: bool = True
    boom_levelling: str = "active"
    tank_model: str = "closed"
    spray_rate_l_per_ha: float = 0.0
    liquid_density_kg_per_l: float = 1.0
    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0
    settle_s: float = 1.0
    solver_iterations: int = 20

    def __post_init__(self) -> None:
        for name in ("sim_hz", "ctrl_hz", "solver_iterations"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ParameterError(f"{name} = {v!r} must be an integer")
        check_range("sim_hz", self.sim_hz, SIM_HZ_MIN, 2000)
        check_range("ctrl_hz", self.ctrl_hz, 1, self.sim_hz)
        if self.sim_hz % self.ctrl_hz:
            raise ParameterError(f"sim_hz = {self.sim_hz} must be a multiple of ctrl_hz = "
                                 f"{self.ctrl_hz} (allowed ctrl_hz: divisors of sim_hz)")
        check_range("solver_iterations", self.solver_iterations, 1, 200)
        check_range("tank_fill", self.tank_fill, 0.0, 1.0)
        m = self.machine
        check_range("boom_height_m", self.boom_height_m, m.boom_height_min_m, m.boom_height_max_m)
        for name in ("boom_folded", "slosh"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be true or false")
        if self.boom_levelling not in BOOM_LEVELLING_MODES:
            raise ParameterError(f"boom_levelling = {self.boom_levelling!r} is unknown; "
                                 f"allowed: {list(BOOM_LEVELLING_MODES)}")
        if self.tank_model not in TANK_MODELS:
            raise ParameterError(f"tank_model = {self.tank_model!r} is unknown; allowed: "
                                 f"{list(TANK_MODELS)}")
        check_range("spray_rate_l_per_ha", self.spray_rate_l_per_ha, 0.0, 1000.0)
        check_range("liquid_density_kg_per_l", self.liquid_density_kg_per_l, 0.8, 1.5)
        half = 0.5 * self.terrain.size_m - 10.0 if self.terrain.kind == "field" else 1e4
        check_range("x_m", self.x_m, -half, half)
        check_range("y_m", self.y_m, -half, half)
        check_range("heading_rad", self.heading_rad, -2 * math.pi, 2 * math.pi)
        check_range("settle_s", self.settle_s, 0.0, 10.0)
        for name, typ in (("machine", MachineParams), ("terrain", TerrainConfig),
                          ("sensors", SensorConfig)):
            if not isinstance(getattr(self, name), typ):
                raise ParameterError(f"{name} must be a {typ.__name__}")

    def replace(self, **kw: Any) -> "SimConfig":
        return replace(self, **kw)


@dataclass(frozen=True)
class Command:
    """Actuator commands: hydrostatic speed, bicycle-model steering angle, boom height."""

    speed_mps: float
    steer_rad: float
    boom_height_m: float


# --------------------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------------------
@dataclass
class Truth:
    """Ground truth (the simulated strain gauges, seed §2.3.2) at the current time."""

    t_s: float
    wheel_loads_n: np.ndarray          # (4,) fl, fr, rl, rr: normal force on each tyre
    ltr_la: float                      # (F_Le - F_Ri) / (F_Le + F_Ri), seed §2.1
    ltr_lo: float                      # (F_Fr - F_Re) / (F_Fr + F_Re), seed §2.1
    wheel_lift_m: np.ndarray           # (4,) tyre-to-ground gap (0 when in contact)
    tip_up: bool                       # latched: two wheels of a side or an axle >= 50 mm up
    rollover: bool                     # latched: tilt to terrain > 45 deg or body on ground
    boom_strike: bool                  # latched: a boom part touched the ground
    tip_up_now: bool
    body_contact: bool
    position_m: np.ndarray             # rear-axle centre, world
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    tilt_to_terrain_rad: float
    speed_mps: float                   # longitudinal speed at the rear axle (body frame)
    lat_speed_mps: float
    yaw_rate_radps: float
    lat_acc_mps2: float                # body-frame lateral acceleration (kinematic, no g)
    lon_acc_mps2: float
    steer_rad: float
    boom_height_m: float
    cylinder_output_m: float
    tank_fill: float
    total_mass_kg: float
    events: list[tuple[str, float]]
    boom_tip_clearance_m: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    #: (2,) left, right wing tip (nozzle line) height above the terrain below it
    boom_slant_rad: float = 0.0        # slant joint angle, boom relative to the chassis


MEASUREMENT_CHANNELS = (
    "t_s", "speed_mps", "vel_lat_mps", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2",
    "yaw_rate_radps", "roll_rad", "pitch_rad", "yaw_rad", "rtk_x_m", "rtk_y_m", "rtk_z_m",
    "steer_cylinder_m", "steer_rad", "cylinder_output_m", "bellows_fl_m", "bellows_fr_m",
    "bellows_rl_m", "bellows_rr_m", "tank_fill", "boom_tip_left_m", "boom_tip_right_m",
)


# --------------------------------------------------------------------------------------
# the simulator
# --------------------------------------------------------------------------------------
class SprayerSim:
    """One simulated sprayer on one terrain, with its own PyBullet client.

    Use::

        sim = SprayerSim(SimConfig(...), seed=0)
        sim.step(Command(speed_mps=3.0, steer_rad=0.1, boom_height_m=1.0))
        sim.truth().ltr_la, sim.read_sensors()["yaw_rate_radps"]

    ``step`` advances one control period (``sim_hz / ctrl_hz`` physics steps). The 240 Hz
    truth of the last control period is in ``substep_ltr_la`` / ``substep_ltr_lo``.
    """

    def __init__(self, config: SimConfig | None = None, seed: int | None = None):
        self.config = config or SimConfig()
        self._client: BulletClient | None = None
        self.reset(self.config, seed=seed)

    # ---- lifecycle ----------------------------------------------------------------------
    def close(self) -> None:
        self._terrain_cfg = None
        if self._client is not None:
            try:
                self._client.disconnect()
            except pb.error:
                pass
            self._client = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def reset(self, config: SimConfig | None = None, seed: int | None = None) -> None:
        """Rebuild the world for ``config`` (a fresh physics world: bit-for-bit repeatable)."""
        if config is not None:
            if not isinstance(config, SimConfig):
                raise ParameterError("config must be a SimConfig")
            self.config = config
        cfg = self.config
        self.rng = np.random.default_rng(seed)
        self.mp = cfg.machine
        if self._client is None:
            self._client = BulletClient(connection_mode=pb.DIRECT)
            self._bind_hot_calls()
        p = self._client
        # same terrain as the last episode: keep its body (building a 240 m heightfield
        # takes ~0.8 s) and replace only the machine; otherwise a fresh world
        # ... but at most MAX_BODY_REUSE times: PyBullet keeps per-body-id storage that grows
        # with every body ever loaded (~12 kB per removeBody + loadURDF, measured) until a
        # resetSimulation; rebuilding the world now and then bounds that (< 3.1 MB)
        reuse = (getattr(self, "_terrain_cfg", None) == cfg.terrain
                 and getattr(self, "ground", None) is not None
                 and getattr(self, "_reuses", 0) < MAX_BODY_REUSE)
        if reuse:
            p.removeBody(self.robot)
            self._reuses += 1
        else:
            p.resetSimulation()
            self._reuses = 0
        self.dt = 1.0 / cfg.sim_hz
        self.n_sub = cfg.sim_hz // cfg.ctrl_hz
        p.setTimeStep(self.dt)
        self.gravity = np.array([0.0, 0.0, -G_MPS2])
        self._platform_R = np.eye(3)
        p.setGravity(*self.gravity)
        p.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations,
                                    deterministicOverlappingPairs=1)
        if not reuse:
            self.terrain = Terrain(cfg.terrain)
            self.ground = self.terrain.build(p)
            self._terrain_cfg = cfg.terrain
        self.robot = p.loadURDF(str(machine_urdf_path(self.mp)), (0, 0, 3), (0, 0, 0, 1),
                                flags=pb.URDF_USE_INERTIA_FROM_FILE)
        self._index_model()
        self._init_state()
        self._place_on_terrain()
        self._configure_masses()
        self._configure_joints()
        self._read_base(finite_difference=False)
        self._update_collision_gating()
        # joint states for the levelling: read only (setting joint torques here would add
        # them to the first physics step's: PyBullet accumulates TORQUE_CONTROL forces)
        self._spring_q = [s_[0] for s_ in self._pb_joint_states(self.robot, self.spring_joints)]
        self._boom_reading = self._sample_boom_heights()
        self._boom_roll_desired = self._boom_roll_ref = self._boom_roll_now()
        if cfg.settle_s > 0:
            hold = Command(0.0, 0.0, self.boom_height_m)
            for i in range(int(round(cfg.settle_s * cfg.sim_hz))):
                self._sub_i = i % self.n_sub
                self._substep(hold)
                if self._sub_i == self.n_sub - 1:
                    self._update_collision_gating()
        self.t_s = 0.0
        self._read_base(finite_difference=False)
        self.events: list[tuple[str, float]] = []
        self._tip_up = self._rollover = self._boom_strike = False
        self._update_truth()
        self._sensor_hold: dict[str, tuple[float, np.ndarray]] = {}

    def _bind_hot_calls(self) -> None:
        """PyBullet functions used at every physics step, bound to this client once
        (BulletClient builds a new partial on every attribute access, ~1 us each)."""
        cid = self._client._client
        self._pb_step = functools.partial(pb.stepSimulation, physicsClientId=cid)
        self._pb_link_states = functools.partial(pb.getLinkStates, physicsClientId=cid)
        self._pb_link_state = functools.partial(pb.getLinkState, physicsClientId=cid)
        self._pb_rays = functools.partial(pb.rayTestBatch, physicsClientId=cid)
        self._pb_force = functools.partial(pb.applyExternalForce, physicsClientId=cid)
        self._pb_joint_states = functools.partial(pb.getJointStates, physicsClientId=cid)
        self._pb_joint_control = functools.partial(pb.setJointMotorControlArray,
                                                   physicsClientId=cid)
        self._pb_base_pose = functools.partial(pb.getBasePositionAndOrientation,
                                               physicsClientId=cid)
        self._pb_base_vel = functools.partial(pb.getBaseVelocity, physicsClientId=cid)

    # ---- model bookkeeping --------------------------------------------------------------
    def _index_model(self) -> None:
        p = self._client
        self.joint = {}
        self.link = {"chassis": -1}
        for j in range(p.getNumJoints(self.robot)):
            info = p.getJointInfo(self.robot, j)
            self.joint[info[1].decode()] = j
            self.link[info[12].decode()] = j
        self.susp_joints = [self.joint[f"susp_{c}"] for c in CORNERS]
        self.wheel_links = [self.link[f"wheel_{c}"] if c[0] == "f" else self.link[f"hub_{c}"]
                            for c in CORNERS]
        self.boom_links = [self.link[n] for n in ("boom_centre", "wing_inner_l", "wing_outer_l",
                                                  "wing_inner_r", "wing_outer_r")]
        self._boom_tip_links = [self.link["wing_outer_l"], self.link["wing_outer_r"]]
        self._boom_centre_link = self.link["boom_centre"]
        # joints driven by forces computed here (no PyBullet servo: each servo is a solver
        # constraint and the five holding servos cost ~8 us of a ~30 us physics step):
        # 0-3 bellows, 4 boom trapeze, 5-6 slosh, 7 liquid level, 8-11 wing folds,
        # 12-13 steering (PD on the Ackermann targets)
        self.spring_joints = list(self.susp_joints) + [
            self.joint[n] for n in ("boom_roll", "slosh_x", "slosh_y", "liquid_level",
                                    "wing_inner_l", "wing_outer_l", "wing_inner_r",
                                    "wing_outer_r", "steer_fl", "steer_fr")]
        # all revolute/prismatic joints: disable PyBullet's default velocity motors
        all_j = list(self.joint.values())
        p.setJointMotorControlArray(self.robot, all_j, pb.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * len(all_j), forces=[0.0] * len(all_j))
        for link in self.link.values():
            p.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0)
        # chassis and boom against the ground: the body does slide and stop on its side
        p.changeDynamics(self.ground, -1, lateralFriction=self.terrain.surface.mu_peak)
        p.setCollisionFilterGroupMask(self.ground, -1, GROUND_GROUP, ROBOT_GROUP)
        for link in self.link.values():
            p.setCollisionFilterGroupMask(self.robot, link, ROBOT_GROUP, GROUND_GROUP)
        samples = collision_sample_points(self.mp, self.link)
        self._gate_links = [-1] + [k for k in samples if k >= 0]   # chassis first
        self._gate_samples = [samples[k] for k in self._gate_links]
        self._gate_offsets = np.cumsum([0] + [len(x) for x in self._gate_samples[:-1]])
        self._gate_on = {link: True for link in self._gate_links}
        # gating check every GATE_PERIOD_S (at least every control step)
        self._gate_every = max(1, int(round(GATE_PERIOD_S * self.config.ctrl_hz)))
        self._gate_count = 0
        self._last_clearance = np.full(len(self._gate_links), np.inf)

    def _init_state(self) -> None:
        cfg, m = self.config, self.mp
        self.steer_rad = 0.0
        self.drive_ref_mps = 0.0       # the drive's lagged speed command [m/s]
        self._wheel_speed_mps = 0.0
        self._drive_int = 0.0
        self.boom_height_m = cfg.boom_height_m
        self.tank_fill = cfg.tank_fill
        self._last_steer = self._last_boom = None
        self._steer_targets = (0.0, 0.0)
        # steering PD on the steered wheel's inertia about the kingpin (URDF wheel)
        wm = m.wheel_mass_kg - m.knuckle_mass_kg
        self._steer_inertia = wheel_inertia(wm, m.wheel_radius_m, m.wheel_width_m)[2]
        self._ex = [0.0] * 4        # longitudinal tyre deflection states [m] (T2)
        self._ey = [0.0] * 4        # lateral tyre deflection states [m] (T2)
        self._loads = [0.0] * 4     # normal force per wheel [N], fl fr rl rr
        self._lifts = [0.0] * 4     # tyre-to-ground gap per wheel [m]
        self._contact_pts = [(0.0, 0.0, 0.0)] * 4
        self._smooth_normals = self.config.terrain.kind == "field"
        # boom levelling: the slant mode in force (a folded boom rests in its cradles)
        self._slant_mode = "locked" if cfg.boom_folded else cfg.boom_levelling
        self._boom_roll_desired = self._boom_roll_ref = 0.0   # set once the machine is placed
        self._slant_anchor = self._slant_anchor_rate = 0.0
        self._level_every = max(1, int(round(cfg.sim_hz / cfg.sensors.boom_height.rate_hz)))
        self._level_count = 0
        self._boom_rng = self.rng.spawn(1)[0]     # own stream: other sensors' noise unchanged
        self._boom_sensor_pts = [np.array(q) for q in boom_height_sensor_points(m)]
        (_, _), (lo, _) = wing_sections(m)
        self._boom_tip_pts = [np.array((0.0, lo, -m.boom_nozzle_drop_m)),
                              np.array((0.0, -lo, -m.boom_nozzle_drop_m))]
        self._sensor_span_m = 2.0 * (0.5 * m.boom_width_m - m.boom_height_sensor_inset_m)
        self._normal_cache = [(math.inf, math.inf, (0.0, 0.0, 1.0))] * 4
        sf = self.terrain.surface
        self._tyre_coeffs = TyreCoefficients(
            long_coeff=sf.longitudinal_coeff, corner_coeff=sf.cornering_coeff_per_rad,
            mu=sf.mu_peak, sigma_x_m=m.longitudinal_relaxation_m,
            sigma_y_m=m.lateral_relaxation_m, low_damping_s_per_m=m.low_speed_damping_s_per_m,
            low_speed_mps=LOW_SPEED_MPS)
        self._prev_axle_vel = None
        self.axle_acc_world = np.zeros(3)
        self._chassis_com_local = np.array([m.chassis_cog_x_m, 0.0, m.chassis_cog_z_m])
        self.substep_ltr_la = np.zeros(self.n_sub)
        self.substep_ltr_lo = np.zeros(self.n_sub)
        self._sub_i = 0
        sgn_y = np.array([1.0 if c[1] == "l" else -1.0 for c in CORNERS])
        self._corner_xy = np.array([[m.wheelbase_m if c[0] == "f" else 0.0, 0.5 * m.track_m * s]
                                    for c, s in zip(CORNERS, sgn_y)])

    def _place_on_terrain(self) -> None:
        """Put the machine on the terrain at (x, y, heading), aligned with the ground plane."""
        cfg, m, p = self.config, self.mp, self._client
        c, s = math.cos(cfg.heading_rad), math.sin(cfg.heading_rad)
        wx = cfg.x_m + c * self._corner_xy[:, 0] - s * self._corner_xy[:, 1]
        wy = cfg.y_m + s * self._corner_xy[:, 0] + c * self._corner_xy[:, 1]
        wz = self.terrain.height_m(wx, wy)
        # plane through the 4 contact points (least squares): z = a + b x + c y
        A = np.c_[np.ones(4), wx, wy]
        a, bx, by = np.linalg.lstsq(A, wz, rcond=None)[0]
        n = np.array([-bx, -by, 1.0])
        n /= np.linalg.norm(n)
        fwd = np.array([c, s, bx * c + by * s])
        fwd /= np.linalg.norm(fwd)
        left = np.cross(n, fwd)
        R = np.c_[fwd, left, n]
        quat = _quat_from_matrix(R)
        front, rear = static_axle_loads_n(m, self.tank_fill, self.boom_height_m,
                                          cfg.boom_folded)
        sink = 0.5 * (front + rear) / 2 / m.tyre_stiffness_npm  # mean static tyre deflection
        origin = np.array([cfg.x_m, cfg.y_m, a + bx * cfg.x_m + by * cfg.y_m]) - sink * n
        com_local = np.array([m.chassis_cog_x_m, 0.0, m.chassis_cog_z_m])
        com = origin + R @ com_local
        p.resetBasePositionAndOrientation(self.robot, com.tolist(), quat)
        p.resetBaseVelocity(self.robot, [0, 0, 0], [0, 0, 0])

    def _configure_masses(self) -> None:
        """Liquid mass and CoG follow the fill; slosh as the first sloshing mode (§ slosh)."""
        cfg, m, p = self.config, self.mp, self._client
        m_liq = m.liquid_mass_kg(self.tank_fill)
        # one slosh mass on two prismatic joints: the lateral mode's mass (the one that
        # matters for LTR_La), each direction with its own frequency and roof-limited travel
        if cfg.tank_model == "closed":
            modes = m.slosh_modes(self.tank_fill)
            frac = modes.frac_y
            self.slosh_omega_x, self.slosh_omega_y = modes.omega_x_radps, modes.omega_y_radps
            self.slosh_travel_m = (modes.travel_x_m, modes.travel_y_m)
            width = m.tank_width_at_m(0.5 * self.tank_fill)
        else:
            frac, self.slosh_omega_y = m.open_slosh_model(self.tank_fill, m.tank_width_m)
            _, self.slosh_omega_x = m.open_slosh_model(self.tank_fill, m.tank_length_m)
            self.slosh_travel_m = (math.inf, math.inf)
            width = m.tank_width_m
        if not cfg.slosh:
            frac = 0.0
        m_slosh = max(frac * m_liq, DUMMY_MASS_KG)
        m_rigid = max(m_liq - frac * m_liq, DUMMY_MASS_KG)
        h = max(self.tank_fill * m.tank_height_m, 1e-3)
        p.changeDynamics(self.robot, self.link["liquid"], mass=m_rigid,
                         localInertiaDiagonal=box_inertia(m_rigid, m.tank_length_m, width, h))
        p.changeDynamics(self.robot, self.link["slosh_mass"], mass=m_slosh,
                         localInertiaDiagonal=(1e-6, 1e-6, 1e-6))
        self.m_slosh = m_slosh
        self.m_liquid_links = m_rigid + m_slosh + DUMMY_MASS_KG
        self._liquid_target = m.liquid_cog_z_m(self.tank_fill)
        self.total_mass_kg = m.total_mass_kg(self.tank_fill)

    def _configure_joints(self) -> None:
        cfg, m, p = self.config, self.mp, self._client
        th = m.boom_arm_angle_rad(self.boom_height_m)
        zl = m.liquid_cog_z_m(self.tank_fill)
        fold_i, fold_o = (math.pi / 2, math.pi) if cfg.boom_folded else (0.0, 0.0)
        init = {"boom_lift": th, "boom_level": -th, "liquid_level": zl,
                "wing_inner_l": -fold_i, "wing_outer_l": fold_o,
                "wing_inner_r": fold_i, "wing_outer_r": -fold_o}
        if cfg.slosh:
            # start the slosh mass at its static offset on the slope: q = g_axis / omega^2
            _, quat = p.getBasePositionAndOrientation(self.robot)
            g_body = _rotmat(quat).T @ np.array([0.0, 0.0, -G_MPS2])
            for name, g_i, om, travel in (("slosh_x", g_body[0], self.slosh_omega_x,
                                           self.slosh_travel_m[0]),
                                          ("slosh_y", g_body[1], self.slosh_omega_y,
                                           self.slosh_travel_m[1])):
                init[name] = min(travel, max(-travel, float(g_i) / om ** 2))
        for name, q in init.items():
            p.resetJointState(self.robot, self.joint[name], q, 0.0)
        # wing folds held by PD joint torques (3 Hz, zeta 0.7) on the distal inertia
        (li, mi), (lo, mo) = wing_sections(m)
        hinge_y = mi * li * li / 3 + mo * ((li + 0.5 * lo) ** 2 + lo * lo / 12)
        outer_y = mo * lo * lo / 3
        self._fold_targets = [init["wing_inner_l"], init["wing_outer_l"], init["wing_inner_r"],
                              init["wing_outer_r"]]
        self._fold_inertia = [hinge_y, outer_y, hinge_y, outer_y]
        self._boom_roll_inertia = boom_roll_inertia(m, self.tank_fill, self.boom_height_m,
                                                    cfg.boom_folded)
        # bellows preload = static sprung corner load (air bellows levelled at the start)
        front, rear = static_axle_loads_n(m, self.tank_fill, self.boom_height_m,
                                          cfg.boom_folded)
        unsprung = m.wheel_mass_kg * G_MPS2
        self.bellows_preload_n = np.array([0.5 * front - unsprung, 0.5 * front - unsprung,
                                           0.5 * rear - unsprung, 0.5 * rear - unsprung])
        self._actuate_positions(force_update=True)

    def _actuate_positions(self, force_update: bool = False) -> None:
        """Position servos: Ackermann steering and the parallelogram boom lift."""
        m = self.mp
        if force_update or self.steer_rad != self._last_steer:
            # steering: Ackermann targets for the PD joint torques of _spring_forces
            self._last_steer = self.steer_rad
            self._steer_targets = m.ackermann_angles_rad(self.steer_rad)
        if force_update or self.boom_height_m != self._last_boom:
            self._last_boom = self.boom_height_m
            th = m.boom_arm_angle_rad(self.boom_height_m)
            ids = [self.joint["boom_lift"], self.joint["boom_level"]]
            self._pb_joint_control(self.robot, ids, pb.POSITION_CONTROL,
                                   targetPositions=[th, -th], forces=[5e5, 5e5],
                                   positionGains=[0.3, 0.3], velocityGains=[1.0, 1.0])

    # ---- commands -----------------------------------------------------------------------
    def check_command(self, cmd: Command) -> None:
        """Raise ``ValueError`` for a non-finite or out-of-range command (before any step)."""
        m = self.mp
        check_range("command.speed_mps", cmd.speed_mps, -REVERSE_SPEED_MAX_MPS, m.speed_max_mps)
        check_range("command.steer_rad", cmd.steer_rad, -m.steer_max_rad, m.steer_max_rad)
        check_range("command.boom_height_m", cmd.boom_height_m, m.boom_height_min_m,
                    m.boom_height_max_m)

    def step(self, cmd: Command) -> Truth:
        """Advance one control period with ``cmd`` held; returns the truth at its end."""
        self.check_command(cmd)
        for i in range(self.n_sub):
            self._sub_i = i
            self._substep(cmd)
            self.t_s += self.dt
        self._consume_liquid()
        self._gate_count += 1
        if self._gate_count >= self._gate_every:
            self._gate_count = 0
            self._update_collision_gating()
        self._update_truth()
        return self._truth

    def _actuators(self, cmd: Command) -> None:
        """Rate-limited steering and boom, first-order hydrostatic speed loop."""
        m, dt = self.mp, self.dt
        ds = m.steer_rate_radps * dt
        self.steer_rad += min(ds, max(-ds, cmd.steer_rad - self.steer_rad))
        db = m.boom_lift_rate_mps * dt
        self.boom_height_m += min(db, max(-db, cmd.boom_height_m - self.boom_height_m))
        # hydrostatic drive: dv/dt = (v_cmd - v)/tau, limited by the acceleration limits
        acc = (cmd.speed_mps - self.drive_ref_mps) / m.drive_time_constant_s
        speeding_up = self.drive_ref_mps * acc >= 0.0
        lim = m.drive_accel_max_mps2 if speeding_up else m.brake_decel_max_mps2
        acc = min(lim, max(-lim, acc))
        self.drive_ref_mps += acc * dt
        if abs(self.drive_ref_mps - cmd.speed_mps) < 1e-3:
            self.drive_ref_mps = cmd.speed_mps     # reached: exactly (0 engages parking)
        self._actuate_positions()

    def _substep(self, cmd: Command) -> None:
        self._actuators(cmd)
        self._apply_tyre_forces()
        self._spring_forces()
        self._pb_step()
        self._after_substep()
        self._level_boom()

    def _drive_force_per_wheel(self) -> float | None:
        """Hydrostatic drive: a PI speed loop on the mean wheel speed towards the lagged
        command, F = m (k_p e + k_i int e), within the traction / braking limits, shared
        equally by the four wheel motors (parallel motors: equal pressure, equal torque).
        ``None`` (rims held) when parked: command 0 and below 0.3 m/s."""
        m = self.mp
        v = self._wheel_speed_mps
        if self.drive_ref_mps == 0.0 and abs(v) < 0.3:
            self._drive_int = 0.0
            return None
        e = self.drive_ref_mps - v
        mass = self.total_mass_kg
        f = mass * (DRIVE_KP * e + DRIVE_KI * self._drive_int)
        lim_hi = m.drive_force_max_n if v >= 0 else m.brake_force_max_n
        lim_lo = -m.brake_force_max_n if v >= 0 else -m.drive_force_max_n
        if lim_lo < f < lim_hi:
            self._drive_int += e * self.dt            # anti-windup: integrate only unsaturated
        return min(lim_hi, max(lim_lo, f)) / 4.0

    # ---- tyres --------------------------------------------------------------------------
    def _apply_tyre_forces(self) -> None:
        """Ray-cast contact geometry per wheel, then the tyre model of :mod:`.tyre`.

        For wheel k: a ray along the wheel's -z axis gives the distance d to the ground
        and the ground normal n; the perpendicular distance d_perp = d (z_w . n) gives the
        radial compression c = R - d_perp (T1). The heading h is the wheel's x axis
        projected on the ground plane, l = n x h. The contact point is the foot of the
        perpendicular; its velocity v + w x (p_c - p) gives the slip velocities (T2).
        The force F_z n + F_x h + F_y l is applied there.
        """
        m, dt = self.mp, self.dt
        st = self._pb_link_states(self.robot, self.wheel_links, computeLinkVelocity=1)
        r_wheel = m.wheel_radius_m
        starts, ends, axes = [], [], []
        for s in st:
            (px, py, pz), (qx, qy, qz, qw) = s[0], s[1]
            zx = 2 * (qx * qz + qy * qw)
            zy = 2 * (qy * qz - qx * qw)
            zz = 1 - 2 * (qx * qx + qy * qy)
            xx = 1 - 2 * (qy * qy + qz * qz)
            xy = 2 * (qx * qy + qz * qw)
            xz = 2 * (qx * qz - qy * qw)
            axes.append((xx, xy, xz, zx, zy, zz))
            a, b = RAY_ABOVE_M, r_wheel + RAY_BELOW_M
            starts.append((px + a * zx, py + a * zy, pz + a * zz))
            ends.append((px - b * zx, py - b * zy, pz - b * zz))
        hits = self._pb_rays(starts, ends, collisionFilterMask=GROUND_GROUP)
        ray_len = RAY_ABOVE_M + r_wheel + RAY_BELOW_M
        tc = self._tyre_coeffs
        fx_demand = self._drive_force_per_wheel()
        v_sum = 0.0
        n_contact = 0
        kt, ct = m.tyre_stiffness_npm, m.tyre_damping_nspm
        loads, lifts, ex_l, ey_l = self._loads, self._lifts, self._ex, self._ey
        apply = self._pb_force
        for k in range(4):
            hit = hits[k]
            if hit[0] < 0:
                loads[k], lifts[k], ex_l[k], ey_l[k] = 0.0, RAY_BELOW_M, 0.0, 0.0
                continue
            s = st[k]
            (px, py, pz), (vx_, vy_, vz_), (wx, wy, wz) = s[0], s[6], s[7]
            xx, xy, xz, zx, zy, zz = axes[k]
            if self._smooth_normals:
                # field: the analytic terrain normal (C1), not the facet normal of the
                # triangle hit, which jumps at every edge (2.6x the 240 Hz LTR jitter);
                # re-evaluated when the contact has moved NORMAL_UPDATE_M (the held
                # normal then moves the load by < 1e-3 of LTR per update)
                hx_, hy_, _ = hit[3]
                cx, cy, cn = self._normal_cache[k]
                if (hx_ - cx) ** 2 + (hy_ - cy) ** 2 > NORMAL_UPDATE_M ** 2:
                    cn = self.terrain.normal(hx_, hy_)
                    self._normal_cache[k] = (hx_, hy_, cn)
                nx, ny, nz = cn
            else:
                nx, ny, nz = hit[4]
            cosang = zx * nx + zy * ny + zz * nz
            d_perp = (hit[2] * ray_len - RAY_ABOVE_M) * (cosang if cosang > 1e-3 else 1e-3)
            comp = r_wheel - d_perp
            if comp <= 0.0:
                loads[k], lifts[k], ex_l[k], ey_l[k] = 0.0, -comp, 0.0, 0.0
                continue
            lifts[k] = 0.0
            fz = radial_force(kt, ct, comp, -(vx_ * nx + vy_ * ny + vz_ * nz))     # (T1)
            loads[k] = fz
            if fz <= 0.0:
                ex_l[k] = ey_l[k] = 0.0
                continue
            # contact point p_c = p - d_perp n and its velocity v + w x (p_c - p)
            rx, ry, rz = -d_perp * nx, -d_perp * ny, -d_perp * nz
            cvx = vx_ + wy * rz - wz * ry
            cvy = vy_ + wz * rx - wx * rz
            cvz = vz_ + wx * ry - wy * rx
            # heading h: wheel x axis projected on the ground plane; lateral l = n x h
            xn = xx * nx + xy * ny + xz * nz
            hx, hy, hz = xx - xn * nx, xy - xn * ny, xz - xn * nz
            inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
            hx, hy, hz = hx * inv, hy * inv, hz * inv
            lx, ly, lz = ny * hz - nz * hy, nz * hx - nx * hz, nx * hy - ny * hx
            v_long = cvx * hx + cvy * hy + cvz * hz
            v_lat = cvx * lx + cvy * ly + cvz * lz
            v_sum += v_long
            n_contact += 1
            fx, fy, ex_l[k], ey_l[k] = horizontal_forces(tc, fz, v_long, v_lat, fx_demand,
                                                         ex_l[k], ey_l[k], dt)
            force = (fz * nx + fx * hx + fy * lx, fz * ny + fx * hy + fy * ly,
                     fz * nz + fx * hz + fy * lz)
            if not (math.isfinite(force[0]) and math.isfinite(force[1])
                    and math.isfinite(force[2])):
                raise SimulationDivergedError(f"non-finite tyre force at t = {self.t_s:.3f} s")
            pc = (px + rx, py + ry, pz + rz)
            self._contact_pts[k] = pc
            apply(self.robot, self.wheel_links[k], force, pc, pb.WORLD_FRAME)
        if n_contact:
            self._wheel_speed_mps = v_sum / n_contact     # what the drive's speed loop sees

    def _spring_forces(self) -> None:
        """Air bellows (with bump stops), boom trapeze and slosh spring-dampers as joint
        forces: F = F0 + k q + c dq/dt on each bellows (q > 0: compression, hub up)."""
        m = self.mp
        js = self._pb_joint_states(self.robot, self.spring_joints)
        q = [s[0] for s in js]
        qd = [s[1] for s in js]
        self._spring_q = q
        k, c, stroke = m.bellows_stiffness_npm, m.bellows_damping_nspm, m.bellows_stroke_m
        # roll stabiliser per axle: dF = K_arb (q_l - q_r) / T^2 on each side, i.e. a roll
        # moment K_arb * phi with phi = (q_l - q_r) / T
        arb = m.anti_roll_stiffness_nm_per_rad / (m.track_m * m.track_m)
        d_front, d_rear = arb * (q[0] - q[1]), arb * (q[2] - q[3])
        extra = (d_front, -d_front, d_rear, -d_rear)
        tau = []
        for i in range(4):
            f = self.bellows_preload_n[i] + k * q[i] + c * qd[i] + extra[i]
            over = abs(q[i]) - stroke
            if over > 0.0:
                f += m.bump_stop_stiffness_npm * over * (1.0 if q[i] > 0 else -1.0)
            tau.append(-f)      # force on the hub along -z: the bellows push hub and body apart
        tau.append(self._slant_torque(q[4], qd[4]))
        ms = self.m_slosh
        if self.config.slosh:
            # equivalent spring-mass of the first sloshing mode: k = m1 w^2, c = 2 zeta m1 w;
            # past its free travel the surface meets the roof of the closed tank and the
            # liquid moves with it (a stiff, well-damped stop: see MachineParams.slosh_modes)
            zeta = m.slosh_damping_ratio
            for i, om, travel in ((5, self.slosh_omega_x, self.slosh_travel_m[0]),
                                  (6, self.slosh_omega_y, self.slosh_travel_m[1])):
                f = -ms * om * om * q[i] - 2.0 * zeta * ms * om * qd[i]
                over = abs(q[i]) - travel
                if over > 0.0:
                    f -= ms * (HOLD_W2 * math.copysign(over, q[i]) + HOLD_2ZW * qd[i])
                tau.append(f)
        else:   # slosh off: the (placeholder) slosh mass is held at the centre
            for i in (5, 6):
                tau.append(-ms * HOLD_W2 * q[i] - ms * HOLD_2ZW * qd[i])
        # liquid level: stiff PD on the liquid CoG height plus its weight as feed-forward
        ml = self.m_liquid_links
        tau.append(ml * (G_MPS2 - HOLD_W2 * (q[7] - self._liquid_target)
                         - HOLD_2ZW * qd[7]))
        for j in range(4):
            inertia = self._fold_inertia[j]
            tau.append(-inertia * (FOLD_W2 * (q[8 + j] - self._fold_targets[j])
                                   + FOLD_2ZW * qd[8 + j]))
        steer_i, (tl, tr) = self._steer_inertia, self._steer_targets
        tau.append(-steer_i * (STEER_W2 * (q[12] - tl) + STEER_2ZW * qd[12]))
        tau.append(-steer_i * (STEER_W2 * (q[13] - tr) + STEER_2ZW * qd[13]))
        self._pb_joint_control(self.robot, self.spring_joints, pb.TORQUE_CONTROL, forces=tau)

    def _slant_torque(self, q: float, qd: float) -> float:
        """Torque on the slant (boom_roll) joint, boom relative to the chassis.

        * locked: the transport lock's spring-damper to the chassis;
        * passive: the trapeze damper only (the pendulum's restoring moment comes from
          gravity about the raised pivot);
        * active: a valve-controlled slant cylinder: the hydraulic compliance is a
          spring-damper (``boom_slant_servo_hz``, zeta 0.5 on the boom's roll inertia)
          from the boom to the cylinder's anchor angle q_0, and the valve moves q_0 at a
          rate set by the gyro loop on the boom's own roll (see :meth:`_move_slant_anchor`).
        Past the slant range (active, passive) the lock's spring acts as an end stop.
        """
        m = self.mp
        mode = self._slant_mode
        if mode == "locked":
            return -m.boom_roll_stiffness_nm_per_rad * q - m.boom_roll_damping_nms_per_rad * qd
        if mode == "active":
            w = 2.0 * math.pi * m.boom_slant_servo_hz
            tau = -self._boom_roll_inertia * (w * w * (q - self._slant_anchor) + 2.0
                                              * SLANT_COMPLIANCE_ZETA * w
                                              * (qd - self._slant_anchor_rate))
        else:
            tau = -m.boom_trapeze_damping_nms_per_rad * qd
        over = abs(q) - m.boom_slant_range_rad
        if over > 0.0:
            tau -= m.boom_roll_stiffness_nm_per_rad * math.copysign(over, q)
        return tau

    def _move_slant_anchor(self) -> None:
        """The valve of the active levelling (every physics step): gyro-stabilised.

        q_0' = clip(-K_p (phi_b - phi_ref) - K_d phi_b', +/- slant rate), with phi_b the
        boom centre frame's roll to gravity and phi_b' its roll rate (its gyro); q_0 stays
        within the slant range. Holding the boom on phi_ref while the chassis sways on its
        suspension moves q_0 against the chassis roll, so little torque reaches the boom.
        """
        m = self.mp
        st = self._pb_link_state(self.robot, self._boom_centre_link, computeLinkVelocity=1)
        R = _rotmat(st[5])
        phi_b = math.atan2(R[2, 1], R[2, 2])
        w = st[7]
        rate_b = w[0] * R[0, 0] + w[1] * R[1, 0] + w[2] * R[2, 0]
        r_max, lim = m.boom_slant_rate_radps, m.boom_slant_range_rad
        rate = -SLANT_GYRO_KP * (phi_b - self._boom_roll_ref) - SLANT_GYRO_KD * rate_b
        rate = min(r_max, max(-r_max, rate))
        q0 = min(lim, max(-lim, self._slant_anchor + rate * self.dt))
        self._slant_anchor_rate = (q0 - self._slant_anchor) / self.dt
        self._slant_anchor = q0

    def _level_boom(self) -> None:
        """Boom-height sensors at their rate; the ground-line loop of the active levelling.

        At each ultrasonic sample the boom's angle to the ground line under it,
        e = atan((h_L - h_R) / span), gives the desired absolute boom roll
        phi_d = phi_boom - e; the gyro loop's reference phi_ref follows phi_d as a
        first-order lag of ``boom_levelling_time_constant_s`` (see :meth:`_slant_torque`).
        """
        self._level_count += 1
        active = self._slant_mode == "active"
        if self._level_count >= self._level_every:
            self._level_count = 0
            self._boom_reading = self._sample_boom_heights()
            if active:
                h_l, h_r = self._boom_reading
                e = math.atan2(h_l - h_r, self._sensor_span_m)
                self._boom_roll_desired = self._boom_roll_now() - e
        if active:
            self._boom_roll_ref += ((self._boom_roll_desired - self._boom_roll_ref)
                                    * self.dt / self.mp.boom_levelling_time_constant_s)
            self._move_slant_anchor()

    # The levelling's and the truth's link frames are read without PyBullet's forward
    # kinematics (computeForwardKinematics=1 rewrites the colliders' transforms, which
    # perturbs the next contact solve at 1e-5): the collision gating runs FK once after a
    # reset, and every physics step updates the frames.
    def _boom_roll_now(self) -> float:
        """The boom centre frame's roll to gravity [rad] (its gyro/inclinometer)."""
        st = self._pb_link_state(self.robot, self._boom_centre_link)
        R = _rotmat(st[5])
        return math.atan2(R[2, 1], R[2, 2])

    def _boom_sensor_distances(self) -> np.ndarray:
        """Exact distances [m] from the two ultrasonic sensors to the ground along the
        boom's -z axis (left, right); ``BOOM_SENSOR_RANGE_M`` when nothing is in range."""
        st = self._pb_link_states(self.robot, self._boom_tip_links)
        starts, ends = [], []
        for s_, pt in zip(st, self._boom_sensor_pts):
            R = _rotmat(s_[5])
            p0 = np.asarray(s_[4]) + R @ pt
            starts.append((p0 + 0.5 * R[:, 2]).tolist())      # from 0.5 m above the sensor
            ends.append((p0 - BOOM_SENSOR_RANGE_M * R[:, 2]).tolist())
        hits = self._pb_rays(starts, ends, collisionFilterMask=GROUND_GROUP)
        span = BOOM_SENSOR_RANGE_M + 0.5
        return np.array([min(BOOM_SENSOR_RANGE_M, max(0.0, h[2] * span - 0.5))
                         if h[0] >= 0 else BOOM_SENSOR_RANGE_M for h in hits])

    def _sample_boom_heights(self) -> np.ndarray:
        """One sample of the boom-height sensors (noise, bias, resolution when on)."""
        d = self._boom_sensor_distances()
        sc = self.config.sensors
        if not sc.noise:
            return d
        return np.clip(sc.boom_height.apply(d, self._boom_rng), 0.0, BOOM_SENSOR_RANGE_M)

    def boom_tip_clearance_m(self) -> np.ndarray:
        """(2,) exact height of the left and right wing tip (nozzle line) above the terrain
        straight below it [m] (negative: the tip is in the ground)."""
        st = self._pb_link_states(self.robot, self._boom_tip_links)
        out = np.empty(2)
        for k, (s_, pt) in enumerate(zip(st, self._boom_tip_pts)):
            p = np.asarray(s_[4]) + _rotmat(s_[5]) @ pt
            out[k] = p[2] - float(self.terrain.height_m(p[0], p[1]))
        return out

    def _after_substep(self) -> None:
        """Per physics step: the 240 Hz LTR trace; rear-axle kinematics (IMU) at the end
        of the control period."""
        fz = self._loads
        i = self._sub_i
        self.substep_ltr_la[i] = _ltr(fz[0] + fz[2], fz[1] + fz[3])
        self.substep_ltr_lo[i] = _ltr(fz[0] + fz[1], fz[2] + fz[3])
        if i == self.n_sub - 1:
            self._read_base(finite_difference=True)

    def _read_base(self, finite_difference: bool) -> None:
        com, quat = self._pb_base_pose(self.robot)
        v_com, w = self._pb_base_vel(self.robot)
        R = _rotmat(quat)
        r = R @ self._chassis_com_local
        origin = np.asarray(com) - r
        v_axle = np.asarray(v_com) + np.cross(w, -r)
        if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(v_axle))):
            raise SimulationDivergedError(f"non-finite chassis state at t = {self.t_s:.3f} s")
        speed, rate = float(np.linalg.norm(v_axle)), float(np.linalg.norm(w))
        if speed > DIVERGED_SPEED_MPS or rate > DIVERGED_RATE_RADPS:
            raise SimulationDivergedError(
                f"the simulation diverged at t = {self.t_s:.3f} s: chassis speed {speed:.1f} "
                f"m/s (bound {DIVERGED_SPEED_MPS:g}), rate {rate:.1f} rad/s (bound "
                f"{DIVERGED_RATE_RADPS:g}); check sim_hz and the machine parameters")
        if finite_difference and self._prev_axle_vel is not None:
            # the IMU's acceleration: the mean over its sample interval (one control
            # period), as its anti-aliasing filter gives; a one-physics-step difference
            # aliases the servos' per-step corrections into offsets of ~1 m/s^2
            self.axle_acc_world = (v_axle - self._prev_axle_vel) / (self.n_sub * self.dt)
        self._prev_axle_vel = v_axle
        self._base = (origin, R, v_axle, np.asarray(w))

    def _update_collision_gating(self) -> None:
        """Body-ground collision only where a body is near the ground (per control step).

        Chassis and boom keep their collision shapes, but PyBullet's narrow phase against a
        large plane or heightfield costs ~3x the rest of the physics step even with no
        contact. Each collision body's sample points (box corners and long edges every
        <= 1 m) are compared with the analytic terrain; the pair is enabled when the
        smallest clearance is below 0.25 m + 4 x its change since the last check (every
        ``GATE_PERIOD_S``), i.e. well before the body can reach the ground in one period.
        """
        p = self._client
        origin, R, _, _ = self._base
        frames = [(origin, R)]
        for st in p.getLinkStates(self.robot, self._gate_links[1:], computeForwardKinematics=1):
            frames.append((np.asarray(st[4]), _rotmat(st[5])))
        pts = np.vstack([S @ Rk.T + ok for S, (ok, Rk) in zip(self._gate_samples, frames)])
        gap = pts[:, 2] - self.terrain.height_fast_m(pts[:, 0], pts[:, 1])
        clearance = np.minimum.reduceat(gap, self._gate_offsets)
        last = self._last_clearance
        rate = np.where(np.isfinite(last), np.abs(clearance - last), 0.0)
        self._last_clearance = clearance
        on = clearance < 0.25 + 4.0 * rate
        for k, link in enumerate(self._gate_links):
            if bool(on[k]) != self._gate_on[link]:
                p.setCollisionFilterPair(self.robot, self.ground, link, -1, int(on[k]))
                self._gate_on[link] = bool(on[k])

    def _consume_liquid(self) -> None:
        """Optional consumption while spraying: dV/dt = rate [L/ha] * width * speed."""
        cfg, m = self.config, self.mp
        if cfg.spray_rate_l_per_ha <= 0 or cfg.boom_folded or self.tank_fill <= 0:
            return
        v = max(self._truth_speed(), 0.0)
        ha_per_s = m.boom_width_m * v / 1e4
        dm = cfg.spray_rate_l_per_ha * ha_per_s * cfg.liquid_density_kg_per_l / cfg.ctrl_hz
        self.tank_fill = max(0.0, self.tank_fill - dm / m.liquid_mass_full_kg)
        self._configure_masses()

    def _truth_speed(self) -> float:
        origin, R, v, w = self._base
        return float(R[:, 0] @ v)

    # ---- ground truth ---------------------------------------------------------------------
    def _update_truth(self) -> None:
        p, m = self._client, self.mp
        origin, R, v, w = self._base
        fz, lift = np.array(self._loads), np.array(self._lifts)
        up = lift >= TIP_UP_LIFT_M
        tip_now = bool((up[0] and up[2]) or (up[1] and up[3]) or (up[0] and up[1])
                       or (up[2] and up[3]))
        n_t = self.terrain.normal(origin[0], origin[1])
        tilt = math.acos(max(-1.0, min(1.0, float(R[:, 2] @ np.asarray(n_t)))))
        # a pair whose collision is gated off cannot be in contact (see the gating)
        body = self._gate_on[-1] and bool(p.getContactPoints(self.robot, self.ground, -1))
        boom = any(self._gate_on[k] and p.getContactPoints(self.robot, self.ground, k)
                   for k in self.boom_links)
        if tip_now and not self._tip_up:
            self._tip_up = True
            self.events.append(("tip_up", self.t_s))
        if (tilt > ROLLOVER_TILT_RAD or body) and not self._rollover:
            self._rollover = True
            self.events.append(("rollover", self.t_s))
        if boom and not self._boom_strike:
            self._boom_strike = True
            self.events.append(("boom_strike", self.t_s))
        roll, pitch, yaw = _euler_zyx(self._platform_R @ R)   # attitude to gravity
        vb = R.T @ v
        ab = R.T @ self.axle_acc_world
        self._truth = Truth(
            t_s=self.t_s, wheel_loads_n=fz.copy(),
            ltr_la=_ltr(fz[0] + fz[2], fz[1] + fz[3]), ltr_lo=_ltr(fz[0] + fz[1], fz[2] + fz[3]),
            wheel_lift_m=lift.copy(), tip_up=self._tip_up, rollover=self._rollover,
            boom_strike=self._boom_strike, tip_up_now=tip_now, body_contact=body,
            position_m=origin.copy(), roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
            tilt_to_terrain_rad=tilt, speed_mps=float(vb[0]), lat_speed_mps=float(vb[1]),
            yaw_rate_radps=float((R.T @ w)[2]), lat_acc_mps2=float(ab[1]),
            lon_acc_mps2=float(ab[0]), steer_rad=self.steer_rad,
            boom_height_m=self.boom_height_m,
            cylinder_output_m=m.cylinder_output_m(self.boom_height_m), tank_fill=self.tank_fill,
            total_mass_kg=m.total_mass_kg(self.tank_fill), events=list(self.events),
            boom_tip_clearance_m=self.boom_tip_clearance_m(), boom_slant_rad=self._spring_q[4])

    def truth(self) -> Truth:
        return self._truth

    # ---- sensors (seed §2.3) --------------------------------------------------------------
    def exact_measurement(self) -> dict[str, float]:
        """Noise-free sensor readings (the state the sensors measure)."""
        m = self.mp
        origin, R, v, w = self._base
        roll, pitch, yaw = _euler_zyx(self._platform_R @ R)   # attitude to gravity
        vb = R.T @ v
        f = R.T @ (self.axle_acc_world - self.gravity)  # specific force (what an IMU reads)
        q = self._spring_q
        bell = [m.bellows_nominal_height_m - qi for qi in q[:4]]
        steer_cyl = m.steer_cylinder_length_m(self.steer_rad)
        tips = self._boom_sensor_distances()
        return {
            "t_s": self.t_s, "speed_mps": float(vb[0]), "vel_lat_mps": float(vb[1]),
            "acc_x_mps2": float(f[0]), "acc_y_mps2": float(f[1]), "acc_z_mps2": float(f[2]),
            "yaw_rate_radps": float((R.T @ w)[2]), "roll_rad": roll, "pitch_rad": pitch,
            "yaw_rad": yaw, "rtk_x_m": float(origin[0]), "rtk_y_m": float(origin[1]),
            "rtk_z_m": float(origin[2]), "steer_cylinder_m": steer_cyl,
            "steer_rad": m.steer_from_cylinder_rad(steer_cyl),
            "cylinder_output_m": m.cylinder_output_m(self.boom_height_m),
            "bellows_fl_m": float(bell[0]), "bellows_fr_m": float(bell[1]),
            "bellows_rl_m": float(bell[2]), "bellows_rr_m": float(bell[3]),
            "tank_fill": self.tank_fill,
            "boom_tip_left_m": float(tips[0]), "boom_tip_right_m": float(tips[1]),
        }

    _GROUPS = {
        "imu_velocity": ("speed_mps", "vel_lat_mps"),
        "imu_accel": ("acc_x_mps2", "acc_y_mps2", "acc_z_mps2"),
        "imu_gyro": ("yaw_rate_radps",),
        "imu_angle": ("roll_rad", "pitch_rad", "yaw_rad"),
        "rtk_position": ("rtk_x_m", "rtk_y_m", "rtk_z_m"),
        "steer_cylinder": ("steer_cylinder_m",),
        "boom_cylinder": ("cylinder_output_m",),
        "bellows": ("bellows_fl_m", "bellows_fr_m", "bellows_rl_m", "bellows_rr_m"),
    }

    def read_sensors(self) -> dict[str, float]:
        """Sensor readings with noise, bias and sample-and-hold at each channel's rate."""
        exact = self.exact_measurement()
        sc = self.config.sensors
        if not sc.noise:
            return exact
        out = dict(exact)
        for group, keys in self._GROUPS.items():
            ch: SensorChannel = getattr(sc, group)
            last = self._sensor_hold.get(group)
            if last is None or self.t_s - last[0] >= 1.0 / ch.rate_hz - 1e-9:
                vals = ch.apply(np.array([exact[k] for k in keys]), self.rng)
                last = (self.t_s, vals)
                self._sensor_hold[group] = last
            for k, v in zip(keys, last[1]):
                out[k] = float(v)
        # the boom-height sensors: the levelling controller's own samples (same sensors)
        out["boom_tip_left_m"], out["boom_tip_right_m"] = (float(v) for v in self._boom_reading)
        out["steer_rad"] = self.mp.steer_from_cylinder_rad(out["steer_cylinder_m"])
        return out

    # ---- introspection for tests and calibration ------------------------------------------
    def link_mass_and_cog(self) -> tuple[float, np.ndarray]:
        """Total mass and CoG in the vehicle frame, read from PyBullet's link states."""
        p = self._client
        origin, R, _, _ = self._base
        com, _ = p.getBasePositionAndOrientation(self.robot)
        masses = [p.getDynamicsInfo(self.robot, -1)[0]]
        pts = [np.asarray(com)]
        for j in range(p.getNumJoints(self.robot)):
            masses.append(p.getDynamicsInfo(self.robot, j)[0])
            pts.append(np.asarray(p.getLinkState(self.robot, j, computeForwardKinematics=1)[0]))
        mass = np.array(masses)
        cog_w = (mass[:, None] * np.array(pts)).sum(0) / mass.sum()
        return float(mass.sum()), R.T @ (cog_w - origin)

    def set_platform_tilt(self, roll_rad: float, pitch_rad: float = 0.0) -> None:
        """Tilt-table mode (ISO 16231-2): tilt the platform (the terrain) by roll and pitch.

        Implemented by rotating gravity into the platform frame, g_p = R_y(pitch)^T
        R_x(roll)^T (0, 0, -g), which is the same physics as tilting a flat platform and
        lets the tilt change smoothly (quasi-static) within one world. Positive roll lifts
        the left side; positive pitch lowers the front (ISO 8855). Platform frame = world.
        """
        check_range("roll_rad", roll_rad, -math.pi / 2, math.pi / 2)
        check_range("pitch_rad", pitch_rad, -math.pi / 2, math.pi / 2)
        cr, sr = math.cos(roll_rad), math.sin(roll_rad)
        cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
        g0 = np.array([0.0, -sr * G_MPS2, -cr * G_MPS2])          # R_x(roll)^T (0,0,-g)
        self.gravity = np.array([cp * g0[0] - sp * g0[2], g0[1], sp * g0[0] + cp * g0[2]])
        # the platform's attitude: rotating the world by it makes gravity vertical again,
        # so attitudes (IMU angles, truth roll/pitch) stay relative to gravity
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        self._platform_R = Rx @ Ry
        self._client.setGravity(*self.gravity)

    def contact_points(self) -> np.ndarray:
        """(4, 3) world positions of the tyre contact points at the last physics step."""
        return np.array(self._contact_pts)

    @property
    def client(self) -> BulletClient:
        return self._client


# --------------------------------------------------------------------------------------
# small math helpers
# --------------------------------------------------------------------------------------
def _ltr(a: float, b: float) -> float:
    """(a - b) / (a + b), 0 when no load at all (airborne)."""
    s = a + b
    return float((a - b) / s) if s > 1e-6 else 0.0


def _rotmat(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) for R = Rz(yaw) Ry(pitch) Rx(roll) (ISO 8855 Tait-Bryan)."""
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def _quat_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) quaternion of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x = 0.25 * s, (R[2, 1] - R[1, 2]) / s
        y, z = (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x = (R[2, 1] - R[1, 2]) / s, 0.25 * s
        y, z = (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s
        y, z = 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s
        y, z = (R[1, 2] + R[2, 1]) / s, 0.25 * s
    return (x, y, z, w)


def _box_samples(size, centre, step_m: float = 1.0) -> np.ndarray:
    """Corners of a box and points every <= step_m along its edges (link frame)."""
    size, centre = np.asarray(size, float), np.asarray(centre, float)
    pts = []
    for ax in range(3):
        n = max(2, int(math.ceil(size[ax] / step_m)) + 1)
        t = np.linspace(-0.5, 0.5, n)
        o1, o2 = [a for a in range(3) if a != ax]
        for s1 in (-0.5, 0.5):
            for s2 in (-0.5, 0.5):
                e = np.zeros((n, 3))
                e[:, ax] = t * size[ax]
                e[:, o1] = s1 * size[o1]
                e[:, o2] = s2 * size[o2]
                pts.append(e)
    return np.unique(np.vstack(pts), axis=0) + centre


def collision_sample_points(m: MachineParams, link: dict[str, int]) -> dict[int, np.ndarray]:
    """Sample points of every collision shape, keyed by link index (URDF geometry)."""
    dx, dz = BOOM_SECTION_M
    zc = boom_truss_z_m(m)
    size, centre = chassis_collision_box(m)
    out = {link["chassis"]: _box_samples(size, centre),
           link["boom_centre"]: _box_samples((dx, m.boom_centre_width_m, dz),
                                             (0, 0, zc - boom_slant_pivot_z_m(m)))}
    (li, _), (lo, _) = wing_sections(m)
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        for name, length in ((f"wing_inner_{side}", li), (f"wing_outer_{side}", lo)):
            out[link[name]] = _box_samples((0.8 * dx, length, 0.8 * dz), (0, sgn * 0.5 * length, zc))
    return out


def boom_roll_inertia(m: MachineParams, tank_fill: float, boom_height_m: float,
                      boom_folded: bool) -> float:
    """Roll inertia [kg m^2] of the boom (centre + wings) about the slant pivot axis
    (parallel axes over the parts of :func:`~rollover_gym.massprops.point_masses`, each
    with its own box inertia about x)."""
    from .massprops import point_masses
    dx, dz = BOOM_SECTION_M
    _, tz = m.boom_tip_position_m(boom_height_m)
    z_pivot = tz + boom_slant_pivot_z_m(m)
    (li, _), (lo, _) = wing_sections(m)
    own_y = {"boom_centre": m.boom_centre_width_m, "wing_inner_l": li, "wing_inner_r": li,
             "wing_outer_l": lo, "wing_outer_r": lo}
    inertia = 0.0
    for pm in point_masses(m, tank_fill, boom_height_m, boom_folded):
        if pm.name in own_y:
            _, y, z = pm.position_m
            ly = 0.0 if boom_folded and pm.name != "boom_centre" else own_y[pm.name]
            inertia += pm.mass_kg * (y * y + (z - z_pivot) ** 2 + (ly * ly + dz * dz) / 12.0)
    return inertia
