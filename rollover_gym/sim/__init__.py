"""The PyBullet sprayer: ray-cast tyres, air bellows, boom, tank slosh, sensors, true LTR.

Split after panda-gym: :class:`SprayerSim` owns its own PyBullet client (DIRECT), the
terrain (:mod:`.terrain`) and the machine loaded from ``assets/sprayer.urdf`` (generated
from :mod:`rollover_gym.params` by :mod:`.urdf`). The Gymnasium environment
(:mod:`rollover_gym.envs`) sits on top; nothing here imports it.

Why tyres by ray cast (DESIGN §3): PyBullet's contact normal forces are far too noisy to be
a ground truth (LTR std 0.19 per step at rest on a plane, measured on a prototype). Each
wheel casts one ray along its own -z axis; the tyre is a radial spring-damper; lateral and
longitudinal forces come from a brush-like tyre model with relaxation (:mod:`.tyres`) and
are applied at the contact point with ``applyExternalForce``. Wheels do not collide;
chassis and boom do.

Rooms (one module each)::

    config.py     SimConfig, SensorConfig, SensorChannel, Command (data + range checks)
    simulator.py  SprayerSim: lifecycle (reset, step) and the physics step's order
    world.py      PyBullet client, bound hot calls, model index, collision gating, tilt table
    tyres.py      the tyre law (T1-T5) and the ray-cast contact geometry
    chassis.py    bellows + roll stabiliser, slosh, liquid level, folds, steering, drive
    boom.py       slant joint (locked / passive / active levelling), boom-height sensors
    sensors.py    the sensor channel table, exact and noisy readings
    truth.py      Truth, LTR, events, divergence bounds
    terrain.py    plane / field heightfield, analytic heights and normals
    urdf.py       the URDF generator;  massprops.py  closed-form mass properties
    frames.py     rotations and sample geometry

Units SI, angles in rad, frames ISO 8855 (x forward, y left, z up).
"""

from . import quiet  # noqa: F401  (first: imports PyBullet without its banner)
from .config import (BOOM_LEVELLING_MODES, SIM_HZ_MIN, TANK_MODELS, Command, SensorChannel,
                     SensorConfig, SimConfig)
from .sensors import MEASUREMENT_CHANNELS
from .simulator import MAX_BODY_REUSE, SprayerSim
from .terrain import Terrain, TerrainConfig
from .truth import TIP_UP_LIFT_M, SimulationDivergedError, Truth

__all__ = ["BOOM_LEVELLING_MODES", "Command", "MAX_BODY_REUSE", "MEASUREMENT_CHANNELS",
           "SIM_HZ_MIN", "SensorChannel", "SensorConfig", "SimConfig", "SimulationDivergedError",
           "SprayerSim", "TANK_MODELS", "TIP_UP_LIFT_M", "Terrain", "TerrainConfig", "Truth"]
