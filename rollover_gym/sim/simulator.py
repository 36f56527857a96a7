"""SprayerSim: one simulated sprayer on one terrain, with its own PyBullet client.

The class is composed of one mixin per physical room, each in its own module:
:mod:`.world` (PyBullet plumbing, collision gating), :mod:`.tyres` (ray-cast tyres),
:mod:`.chassis` (bellows, slosh, folds, steering, drive), :mod:`.boom` (slant joint and
levelling), :mod:`.sensors` and :mod:`.truth`; :mod:`.compiled` runs the physics step's
arithmetic in C (the Python methods are its reference). This module holds the lifecycle
(reset, step) and the physics step's order.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from ..params import G_MPS2, ParameterError, check_range
from .boom import BoomMixin
from .chassis import ChassisMixin
from .compiled import KernelMixin
from .config import REVERSE_SPEED_MAX_MPS, Command, SimConfig
from .quiet import quiet_c_output
from .sensors import SensorMixin
from .terrain import Terrain
from .truth import Truth, TruthMixin, ltr
from .tyres import LOW_SPEED_MPS, TyreCoefficients, TyreMixin
from .urdf import (boom_height_sensor_points, machine_urdf_path, wheel_inertia,
                   wing_sections)
from .world import WorldMixin, wheel_corners_xy

MAX_BODY_REUSE = 256        # resets on one world before it is rebuilt (memory bound)
# what one PyBullet world holds between episodes (SprayerSim._select_world)
WORLD_STATE = ("_client", "terrain", "_terrain_cfg", "ground", "robot", "_reuses")
# velocity damping of every link while settling [1/s]: the machine is placed with even
# tyre and bellows deflections and the liquid and boom at their centres, so on a slope it
# is released out of equilibrium; undamped, the roll/sway mode (~1 Hz, lightly damped at
# standstill) still swung by +-0.4 in LTR after 1 s on a 35 % slope (wheels off at t = 0,
# tip-up latched). 5/s is ~critical for that mode (2 zeta omega = 2 x 1 x 2 pi x 0.4 Hz);
# after 2 s the LTR is within 0.003 of the equilibrium of a 30 s settle (docs/simulator.md)
SETTLE_DAMPING_PER_S = 5.0


class SprayerSim(WorldMixin, TyreMixin, ChassisMixin, BoomMixin, SensorMixin, TruthMixin,
                 KernelMixin):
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
        self._worlds: dict[str, dict] = {}     # the worlds not in use (heightfield="replace")
        self._world_kind: str | None = None
        self.reset(self.config, seed=seed)

    def close(self) -> None:
        self._terrain_cfg = None
        clients = [self._client] + [w["_client"] for w in self._worlds.values()]
        self._worlds, self._world_kind, self.ground = {}, None, None   # (a reset: new worlds)
        for c in clients:
            if c is not None:
                try:
                    c.disconnect()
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
        self._build_world(cfg)
        self._index_model()
        self._make_kernel()
        self._init_state()
        # a disturbance's horizontal force on the chassis, square to the heading [N, + left]
        # (rollover_gym.sim.disturbances), held until changed
        self.lateral_force_n = 0.0
        self._place_on_terrain()
        self._configure_masses()
        self._configure_joints()
        self._read_base(finite_difference=False)
        self._update_collision_gating()
        self._start_boom_clear()
        # joint states for the levelling: read only (setting joint torques here would add
        # them to the first physics step's: PyBullet accumulates TORQUE_CONTROL forces)
        self._spring_q = [s_[0] for s_ in self._pb_joint_states(self.robot, self.spring_joints)]
        self._boom_reading = self._sample_boom_heights()
        self._boom_roll_desired = self._boom_roll_ref = self._boom_roll_now()
        self.t_s = -cfg.settle_s        # the settle runs before t = 0 (errors name its time)
        self._settle(cfg)
        self.t_s = 0.0
        self._read_base(finite_difference=False)
        self.events: list[tuple[str, float]] = []
        self._tip_up = self._rollover = self._boom_strike = self._left_field = False
        self._update_truth()
        self._sensor_hold: dict[str, tuple[float, list]] = {}
        self._sample_plans: dict[tuple, tuple] = {}    # (sensors.py: per set of due groups)

    def _select_world(self, cfg: SimConfig) -> None:
        """The PyBullet world of this episode: one for all (``heightfield="fresh"``), or one
        per terrain kind (``"replace"``: a road episode on a plane then does not discard the
        field world's heightfield, whose heights the next field replaces)."""
        kind = cfg.terrain.kind if cfg.heightfield == "replace" else "any"
        if kind == self._world_kind:
            return
        if self._world_kind is not None:
            self._worlds[self._world_kind] = {k: getattr(self, k, None) for k in WORLD_STATE}
        state = self._worlds.pop(kind, dict.fromkeys(WORLD_STATE))
        for k, v in state.items():
            setattr(self, k, v)
        self._world_kind = kind
        if self._client is not None:
            self._bind_hot_calls()

    def _build_world(self, cfg: SimConfig) -> None:
        """The client, physics settings, terrain body (kept when unchanged) and machine body."""
        self._select_world(cfg)
        if self._client is None:
            with quiet_c_output():       # PyBullet prints "argv[0]=" at every connect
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
        if not reuse and self._replace_heights(cfg):     # heightfield="replace"
            reuse = True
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
            self.ground = self.terrain.build(p, envelope=cfg.heightfield == "replace")
            self._terrain_cfg = cfg.terrain
        self.robot = p.loadURDF(str(machine_urdf_path(self.mp)), (0, 0, 3), (0, 0, 0, 1),
                                flags=pb.URDF_USE_INERTIA_FROM_FILE)

    def _replace_heights(self, cfg: SimConfig) -> bool:
        """``heightfield="replace"``: a new field's heights written into the enveloped
        heightfield of the last episode (kept with its body, as a kept terrain is) instead
        of a fresh world; False where that cannot be done (first episode, a plane, another
        grid size, heights outside the envelope, the reuse bound reached): a fresh world."""
        old = getattr(self, "terrain", None)
        if (cfg.heightfield != "replace" or old is None or getattr(self, "ground", None) is None
                or getattr(self, "_reuses", 0) >= MAX_BODY_REUSE):
            return False
        new = Terrain(cfg.terrain)
        if not new.replace_heights(self._client, old):
            return False
        self.terrain, self._terrain_cfg = new, cfg.terrain
        return True

    def _settle(self, cfg: SimConfig) -> None:
        """``settle_s`` of damped physics at rest (commands held) before t = 0: every link's
        velocity damped at :data:`SETTLE_DAMPING_PER_S` (PyBullet's multibody damping, one
        setting for all links), then set back to none, so t = 0 starts at rest in the
        static equilibrium on the slope."""
        if cfg.settle_s <= 0:
            return
        p = self._client
        p.changeDynamics(self.robot, -1, linearDamping=SETTLE_DAMPING_PER_S,
                         angularDamping=SETTLE_DAMPING_PER_S)
        hold = Command(0.0, 0.0, self.boom_height_m)
        total, i = int(round(cfg.settle_s * cfg.sim_hz)), 0
        while i < total:               # period by period, the gating at each period's end
            first = i % self.n_sub
            last = min(self.n_sub, first + total - i)
            self._run_substeps(hold, first, last)
            i += last - first
            if last == self.n_sub:
                self._update_collision_gating()
        p.changeDynamics(self.robot, -1, linearDamping=0.0, angularDamping=0.0)

    def _init_state(self) -> None:
        cfg, m = self.config, self.mp
        self.steer_rad = 0.0
        self.drive_ref_mps = 0.0       # the drive's lagged speed command [m/s]
        self._wheel_speed_mps = 0.0
        self._drive_int = 0.0
        self._drive_hold_int = 0.0     # the integral that holds the grade (hill_hold_integral)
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
        # the tyre coefficients of the terrain's surface, then of each surface patch's
        self._tyre_coeffs = tuple(self._tyre_coefficients(sf) for sf in self.terrain.surfaces)
        self._prev_axle_vel = None
        self.axle_acc_world = np.zeros(3)
        self._chassis_com_local = np.array([m.chassis_cog_x_m, 0.0, m.chassis_cog_z_m])
        self.substep_ltr_la = np.zeros(self.n_sub)
        self.substep_ltr_lo = np.zeros(self.n_sub)
        self._sub_i = 0
        self._corner_xy = wheel_corners_xy(m)

    def _tyre_coefficients(self, sf) -> TyreCoefficients:
        m = self.mp
        return TyreCoefficients(
            long_coeff=sf.longitudinal_coeff, corner_coeff=sf.cornering_coeff_per_rad,
            mu=sf.mu_peak, sigma_x_m=m.longitudinal_relaxation_m,
            sigma_y_m=m.lateral_relaxation_m, low_damping_s_per_m=m.low_speed_damping_s_per_m,
            low_speed_mps=LOW_SPEED_MPS)

    @property
    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Read-only chassis state at the last control step: (rear-axle origin (3,) [m],
        body-to-world rotation (3, 3), rear-axle velocity (3,) [m/s], angular velocity
        (3,) [rad/s]), world frame."""
        origin, R, v, w = self._base
        return origin.copy(), R.copy(), v.copy(), np.array(w)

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
        self._run_substeps(cmd, 0, self.n_sub)
        self._consume_liquid()
        self._gate_count += 1
        if self._gate_count >= self._gate_every:
            self._gate_count = 0
            self._update_collision_gating()
        self._update_truth()
        return self._truth

    def _substep(self, cmd: Command) -> None:
        self._actuators(cmd)
        if self._kernel is None:        # the Python reference (rollover_gym.sim.compiled)
            self._apply_tyre_forces()
            self._spring_forces()
        else:
            self._compiled_forces()
        if self.lateral_force_n:
            self._push_chassis(self.lateral_force_n)
        self._pb_step()
        self._after_substep()
        self._level_boom()

    def _push_chassis(self, force_n: float) -> None:
        """A horizontal force at the chassis' centre of mass, square to its heading."""
        p = self._client
        pos, (qx, qy, qz, qw) = p.getBasePositionAndOrientation(self.robot)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        p.applyExternalForce(self.robot, -1, (-force_n * math.sin(yaw),
                                              force_n * math.cos(yaw), 0.0),
                             pos, pb.WORLD_FRAME)

    def _after_substep(self) -> None:
        """Per physics step: the 240 Hz LTR trace; rear-axle kinematics (IMU) at the end
        of the control period."""
        fz = self._loads
        i = self._sub_i
        self.substep_ltr_la[i] = ltr(fz[0] + fz[2], fz[1] + fz[3])
        self.substep_ltr_lo[i] = ltr(fz[0] + fz[1], fz[2] + fz[3])
        if i == self.n_sub - 1:
            self._read_base(finite_difference=True)
