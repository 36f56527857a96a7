"""What the simulator is told: :class:`SimConfig` (one episode), :class:`SensorConfig`
(the sensor suite's noise models) and :class:`Command` (the actuator commands per control
period). Pure data with range checks; imports no PyBullet."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..params import MachineParams, ParameterError, check_range
from .faults import SensorFault
from .terrain import TerrainConfig

SIM_HZ_MIN = 120             # measured: stable on all 63 shipped scenarios from 120 Hz (issue 15.2)
BOOM_LEVELLING_MODES = ("active", "passive", "locked")
TANK_MODELS = ("open", "closed")
HEIGHTFIELD_MODES = ("fresh", "replace")
REVERSE_SPEED_MAX_MPS = 2.5  # hydrostatic drive in reverse (command bound)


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
    # a fault schedule (:class:`~rollover_gym.sim.faults.SensorFault`, or mappings with its
    # fields): applied to what the env's estimator is fed (issue 13)
    faults: tuple = ()

    def __post_init__(self) -> None:
        if not isinstance(self.noise, bool):
            raise ParameterError(f"sensors.noise = {self.noise!r} must be true or false")
        if isinstance(self.faults, (str, bytes)) or not hasattr(self.faults, "__iter__"):
            raise ParameterError(f"sensors.faults = {self.faults!r} must be a list of faults")
        object.__setattr__(self, "faults", tuple(
            f if isinstance(f, SensorFault) else SensorFault.from_dict(f, "sensors.faults")
            for f in self.faults))
        for f in fields(self):
            if f.name not in ("noise", "faults"):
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
    sim_hz                   Hz     physics rate (120..2000), a multiple of ``ctrl_hz``;
                                    240 is the validated default (below 240 the holding
                                    PDs soften with the rate, see ``holding_gains``)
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
    settle_s                 s      damped physics time to settle at rest before t = 0 (0..10)
    solver_iterations        -      PyBullet constraint-solver iterations (1..200)
    heightfield              -      a field's PyBullet body: ``"fresh"`` (default: built for
                                    each new field in a fresh world, ~0.45 s at 240 m / 0.5
                                    m) or ``"replace"`` (within +/- 1024 m: one heightfield
                                    of a fixed height range, its heights replaced when the
                                    field changes, ~0.1 s; the same episode whatever came
                                    before, equal to ``"fresh"`` to float32 rounding of the
                                    ground; for training, where every episode is a new field)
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
    settle_s: float = 2.0
    solver_iterations: int = 20
    heightfield: str = "fresh"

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
        if self.heightfield not in HEIGHTFIELD_MODES:
            raise ParameterError(f"heightfield = {self.heightfield!r} is unknown; allowed: "
                                 f"{list(HEIGHTFIELD_MODES)}")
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
