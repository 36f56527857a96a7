"""The machine's parameters: one source of truth, with units and sources.

Style after CommonRoad's ``vehicle_parameters.py``: every value carries its unit in its
name and a source (or "assumption") in :data:`PARAMETER_SOURCES`. The URDF in
``assets/sprayer.urdf`` is *generated* from :class:`MachineParams` by
``rollover-gym urdf`` and a test checks that the committed file is current.

Frames (ISO 8855): x forward, y left, z up. The **vehicle frame** has its origin at the
centre of the rear axle projected onto the ground under unloaded tyres (wheel centres are
at ``z = wheel_radius_m``). All positions below are in that frame.

Reference values (DESIGN §9, seed §2.4.1):

=========================================  ==============  ===================================
quantity                                   value           source
=========================================  ==============  ===================================
total mass empty / half / full             11800/14100/    seed §2.4.1
                                           17000 kg
liquid mass empty / half / full            0/2300/5200 kg  derived from the totals above
boom working width                         36 m            seed §2.3
boom height range                          0.50-3.15 m     Berthoud Raptor brochure (2009)
wheelbase, track                           3.6 m, 2.0 m    assumption
wheel radius, mass                         0.90 m, 350 kg  assumption (380/90R46 class)
boom mass                                  2x500 + 400 kg  assumption
chassis                                    9000 kg @       assumption (closes 11800 kg)
                                           (1.9, 0, 1.5) m
tank (closed, flared: w0 (1 + 0.6 z/H))     centre 1.8 m    assumption; bottom width
                                           ahead, bottom   derived so that the volume
                                           1.6 m, 1.4 m    to the roof is the rated
                                           tall, 2.6 m     5200 L (seed §2.4.1)
                                           long
bellows stiffness / damping (each)         200 kN/m,       assumption (~1.2 Hz, zeta~0.3)
                                           16 kN s/m
anti-roll stiffness (per axle)             3.0 MN m/rad    assumption (added: DESIGN's bellows
                                                           alone are near roll-unstable)
tyre radial stiffness / damping            800 kN/m,       assumption
                                           5 kN s/m
steering max / rate                        35 deg, 20 deg/s assumption
boom lift rate                             0.25 m/s        assumption
=========================================  ==============  ===================================
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from estimator.models import G_MPS2  # noqa: F401  (the one gravity constant [m/s^2])

from .checks import MAX_YAML_BYTES, ParameterError, check_range, read_yaml_text  # noqa: F401
from .surfaces import SURFACES, SurfaceParams, surface  # noqa: F401

WATER_DENSITY_KG_PER_M3 = 1000.0  # the rated tank capacity is stated in water

#: Source of every field of :class:`MachineParams` (checked by a test: no field without one).
PARAMETER_SOURCES: dict[str, str] = {}


PARAM_FACTOR = 10.0   # MachineParams bounds: [reference / 10, reference x 10]


def _p(default: float, source: str, **kw: Any) -> Any:
    """A dataclass field with its source recorded in the field metadata."""
    return field(default=default, metadata={"source": source, **kw})


@dataclass(frozen=True)
class SloshModes:
    """First sloshing mode along x (fore-aft) and y (lateral) of the closed tank.

    ``frac_*``: sloshing mass / liquid mass; ``omega_*_radps``: natural frequency;
    ``travel_*_m``: free travel of the slosh mass before the surface meets the roof.
    """

    frac_x: float
    omega_x_radps: float
    travel_x_m: float
    frac_y: float
    omega_y_radps: float
    travel_y_m: float


@dataclass(frozen=True)
class MachineParams:
    """Geometry, masses and actuator limits of the self-propelled sprayer (vehicle frame)."""

    # --- geometry -------------------------------------------------------------------
    wheelbase_m: float = _p(3.6, "assumption (DESIGN §9)")
    track_m: float = _p(2.0, "assumption (DESIGN §9; Raptor track adjustable 1.8-2.25 m)")
    wheel_radius_m: float = _p(0.90, "assumption (380/90R46 class, DESIGN §9)")
    wheel_width_m: float = _p(0.40, "assumption (380 mm section)")
    ground_clearance_m: float = _p(1.40, "Berthoud Raptor 2009 press data")
    # --- masses ---------------------------------------------------------------------
    chassis_mass_kg: float = _p(9000.0, "assumption: frame, cab, engine, empty tank (DESIGN §9)")
    chassis_cog_x_m: float = _p(1.9, "assumption (DESIGN §9)")
    chassis_cog_z_m: float = _p(1.50, "assumption (DESIGN §9)")
    chassis_length_m: float = _p(6.0, "assumption: envelope for the box inertia")
    chassis_width_m: float = _p(2.4, "assumption: envelope for the box inertia")
    chassis_height_m: float = _p(1.6, "assumption: envelope for the box inertia")
    wheel_mass_kg: float = _p(350.0, "assumption (DESIGN §9), unsprung, per wheel")
    knuckle_mass_kg: float = _p(50.0, "assumption: part of the front wheel mass on the hub")
    boom_wing_mass_kg: float = _p(500.0, "assumption (DESIGN §9), per wing")
    boom_centre_mass_kg: float = _p(250.0, "assumption: 400 kg centre+lift split 250/150")
    boom_lift_arm_mass_kg: float = _p(150.0, "assumption: parallelogram arms")
    boom_width_m: float = _p(36.0, "seed §2.3 (working width)")
    boom_centre_width_m: float = _p(2.0, "assumption")
    boom_inner_wing_length_m: float = _p(8.0, "assumption: each wing folds in two sections")
    # --- boom lift (parallelogram, seed §2.3.1) -------------------------------------
    boom_pivot_x_m: float = _p(0.3, "assumption: mast pivot; boom 1.0-1.3 m behind the rear axle")
    boom_pivot_z_m: float = _p(2.125, "assumption: puts mid-stroke at mid-height")
    boom_arm_length_m: float = _p(1.6, "assumption: parallelogram arm length")
    boom_nozzle_drop_m: float = _p(0.30, "assumption: arm tip to nozzle line")
    boom_height_min_m: float = _p(0.50, "Berthoud Raptor brochure (2009 press)")
    boom_height_max_m: float = _p(3.15, "Berthoud Raptor brochure (2009 press)")
    boom_lift_rate_mps: float = _p(0.25, "assumption (DESIGN §9)")
    cylinder_mast_offset_m: float = _p(0.6, "assumption: cylinder anchor below the pivot")
    cylinder_arm_offset_m: float = _p(0.8, "assumption: cylinder anchor along the arm")
    boom_roll_stiffness_nm_per_rad: float = _p(
        4.0e5, "assumption: slant lock (boom_levelling='locked', and a folded boom in its "
               "transport cradles): stiffness to the chassis")
    boom_roll_damping_nms_per_rad: float = _p(1.5e5, "assumption: slant lock damping")
    # --- boom levelling (slant joint on the centre frame; DESIGN §3) ---------------------
    boom_pendulum_length_m: float = _p(
        0.1, "assumption: the slant pivot sits this far above the boom's CoG (at the lift "
             "arm's tip; a pendulum suspension of the centre frame would raise it to 0.4-0.8 "
             "m: passive levelling then hangs faster)")
    boom_trapeze_damping_nms_per_rad: float = _p(
        2.0e4, "assumption: trapeze damper (boom_levelling='passive': zeta ~0.3 on the "
               "unfolded boom's pendulum mode)")
    boom_slant_range_rad: float = _p(
        math.radians(12.0), "assumption: slant-cylinder range +/-12 deg (commercial boom "
                            "levelling systems: +/-10-15 deg)")
    boom_slant_rate_radps: float = _p(
        math.radians(10.0), "assumption: slant-cylinder rate 10 deg/s (valve-limited)")
    boom_levelling_time_constant_s: float = _p(
        1.0, "assumption: ground-line loop time constant (ultrasonic heights -> boom roll "
             "reference); the boom's roll is gyro-stabilised faster than this")
    boom_slant_servo_hz: float = _p(
        0.5, "assumption: hydraulic compliance of the slant cylinder and its accumulator "
             "springs as a 0.5 Hz, zeta 0.5 mode of the boom's roll inertia")
    boom_height_sensor_inset_m: float = _p(
        1.0, "assumption: ultrasonic height sensors 1 m inboard of each wing tip")
    # --- tank and liquid ------------------------------------------------------------
    tank_x_m: float = _p(1.8, "assumption (DESIGN §9)")
    tank_bottom_z_m: float = _p(1.6, "assumption (DESIGN §9)")
    tank_height_m: float = _p(1.4, "assumption (DESIGN §9)")
    tank_length_m: float = _p(2.6, "assumption: longitudinal inner length")
    tank_width_m: float = _p(2.2, "assumption: lateral width of the open-tank slosh model "
                                  "(tank_model='open', the model before the closed tank)")
    liquid_mass_full_kg: float = _p(
        5200.0, "seed §2.4.1: 17000 - 11800 kg; the rated capacity is this mass of water "
                "(5200 L) and fills the closed tank to its roof")
    tank_flare: float = _p(0.6, "derived: tank width grows as w0 (1 + a z/H) so that half the "
                                "level holds 2300 kg (seed §2.4.1: 14.1 t half-filled)",)
    tank_baffles_transverse: float = _p(
        0.0, "assumption: full-height transverse (anti-surge) baffles; 0 = none. Each "
             "splits the fore-aft free surface (integer)")
    tank_baffles_longitudinal: float = _p(
        0.0, "assumption: full-height longitudinal baffles; 0 = none (integer)")
    slosh_damping_ratio: float = _p(0.10, "assumption: first-mode damping of a tank with "
                                          "internal fittings (Abramson SP-106: 0.01-0.1)")
    # --- suspension (air bellows) and tyres -----------------------------------------
    bellows_stiffness_npm: float = _p(2.0e5, "assumption (DESIGN §9)")
    bellows_damping_nspm: float = _p(1.6e4, "assumption (DESIGN §9)")
    bellows_stroke_m: float = _p(0.12, "assumption: +/- stroke to the bump stops")
    anti_roll_stiffness_nm_per_rad: float = _p(
        3.0e6, "assumption, per axle: roll stabiliser; without it 200 kN/m bellows give "
               "~58 deg/g of body roll (see docs/decisions.md)")
    bump_stop_stiffness_npm: float = _p(5.0e6, "assumption: rubber bump stop")
    bellows_nominal_height_m: float = _p(0.30, "assumption: bellows height at ride height")
    tyre_stiffness_npm: float = _p(8.0e5, "assumption (DESIGN §9)")
    tyre_damping_nspm: float = _p(5.0e3, "assumption (DESIGN §9)")
    lateral_relaxation_m: float = _p(0.6, "assumption: ~0.7 R for a large agricultural tyre")
    longitudinal_relaxation_m: float = _p(0.3, "assumption")
    low_speed_damping_s_per_m: float = _p(1.0, "assumption: standstill damping per unit load")
    # --- steering and drive ---------------------------------------------------------
    steer_max_rad: float = _p(math.radians(35.0), "assumption (DESIGN §9)")
    steer_rate_radps: float = _p(math.radians(20.0), "assumption (DESIGN §9)")
    steer_arm_m: float = _p(0.20, "assumption: steering cylinder lever arm")
    steer_cylinder_mid_m: float = _p(0.50, "assumption: cylinder length at straight ahead")
    speed_max_mps: float = _p(25.0 / 3.6, "seed §2.4.2 (25 km/h road speed)")
    drive_time_constant_s: float = _p(0.6, "assumption: hydrostatic speed loop")
    drive_accel_max_mps2: float = _p(1.0, "assumption: hydrostatic acceleration limit")
    brake_decel_max_mps2: float = _p(3.0, "assumption: hydrostatic + service brake")
    drive_force_max_n: float = _p(60.0e3, "assumption: total tractive force limit (4WD)")
    brake_force_max_n: float = _p(120.0e3, "assumption: total braking force limit")

    def __post_init__(self) -> None:
        # every parameter within a factor PARAM_FACTOR of the reference machine's value (a
        # self-propelled sprayer of this class; a mass of 1e9 kg, a tyre stiffness of 1 or
        # 1e12 N/m, a 0.1 m track or a 10 m wheel made the physics diverge); parameters that
        # may be zero keep [0, factor x reference]
        for f in fields(self):
            v, ref = getattr(self, f.name), f.default
            may_be_zero = f.name in ("boom_nozzle_drop_m", "slosh_damping_ratio",
                                     "low_speed_damping_s_per_m", "tyre_damping_nspm",
                                     "bellows_damping_nspm", "boom_roll_damping_nms_per_rad",
                                     "boom_pivot_x_m", "knuckle_mass_kg", "tank_flare",
                                     "tank_baffles_transverse", "tank_baffles_longitudinal")
            if f.name == "boom_pivot_x_m":       # a signed position
                check_range(f"machine.{f.name}", v, -5.0, 5.0)
            elif may_be_zero or not ref:
                check_range(f"machine.{f.name}", v, 0.0,
                            PARAM_FACTOR * ref if ref else None)
            else:
                check_range(f"machine.{f.name}", v, ref / PARAM_FACTOR, PARAM_FACTOR * ref)
        if self.boom_height_min_m >= self.boom_height_max_m:
            raise ParameterError(
                f"machine.boom_height_min_m = {self.boom_height_min_m:g} must be below "
                f"machine.boom_height_max_m = {self.boom_height_max_m:g}")
        reach = self.boom_arm_length_m
        for name in ("boom_height_min_m", "boom_height_max_m"):
            s = (getattr(self, name) + self.boom_nozzle_drop_m - self.boom_pivot_z_m) / reach
            if abs(s) >= 0.99:
                raise ParameterError(
                    f"machine.{name} = {getattr(self, name):g} is out of the parallelogram's "
                    f"reach: allowed ({self.boom_pivot_z_m - self.boom_nozzle_drop_m - 0.99 * reach:g},"
                    f" {self.boom_pivot_z_m - self.boom_nozzle_drop_m + 0.99 * reach:g})")
        for name in ("tank_baffles_transverse", "tank_baffles_longitudinal"):
            v = getattr(self, name)
            if v != int(v) or v > 10:
                raise ParameterError(f"machine.{name} = {v:g} must be an integer in [0, 10]")
        if self.boom_slant_range_rad > 0.34:
            raise ParameterError(f"machine.boom_slant_range_rad = {self.boom_slant_range_rad:g}"
                                 " is outside the allowed range (0, 0.34] (the slant joint's "
                                 "travel)")
        if self.knuckle_mass_kg >= self.wheel_mass_kg:
            raise ParameterError("machine.knuckle_mass_kg must be below machine.wheel_mass_kg")
        if self.boom_inner_wing_length_m >= self.wing_length_m:
            raise ParameterError(
                f"machine.boom_inner_wing_length_m = {self.boom_inner_wing_length_m:g} must be "
                f"in (0, {self.wing_length_m:g}) (the wing length)")

    # --- derived quantities ---------------------------------------------------------
    @property
    def wing_length_m(self) -> float:
        """Length of one wing: (working width - centre section) / 2."""
        return 0.5 * (self.boom_width_m - self.boom_centre_width_m)

    @property
    def boom_mass_kg(self) -> float:
        return 2 * self.boom_wing_mass_kg + self.boom_centre_mass_kg + self.boom_lift_arm_mass_kg

    @property
    def empty_mass_kg(self) -> float:
        return self.chassis_mass_kg + 4 * self.wheel_mass_kg + self.boom_mass_kg

    @property
    def tank_capacity_m3(self) -> float:
        """Rated capacity [m^3]: the full liquid mass as water (5200 L)."""
        return self.liquid_mass_full_kg / WATER_DENSITY_KG_PER_M3

    @property
    def tank_bottom_width_m(self) -> float:
        """Inner width at the tank bottom, w0, such that the closed tank (length L, height
        H, width w(z) = w0 (1 + a z/H)) holds exactly the rated capacity at fill 1:
        V = L H w0 (1 + a/2)  =>  w0 = V / (L H (1 + a/2))."""
        return self.tank_capacity_m3 / (self.tank_length_m * self.tank_height_m
                                        * (1.0 + 0.5 * self.tank_flare))

    def tank_width_at_m(self, tank_fill: float) -> float:
        """Inner tank width at the level fraction f (the free-surface width): w0 (1 + a f)."""
        return self.tank_bottom_width_m * (1.0 + self.tank_flare * tank_fill)

    def liquid_volume_m3(self, tank_fill: float) -> float:
        """Liquid volume at the level fraction f, integrated over the tank geometry."""
        return self.tank_capacity_m3 * self.liquid_volume_fraction(tank_fill)

    def liquid_volume_fraction(self, tank_fill: float) -> float:
        """Volume fraction at level fraction f of a tank whose width grows linearly with
        height, w(z) = w0 (1 + a z/H):  V(f) = (f + a f^2 / 2) / (1 + a / 2)."""
        check_range("tank_fill", tank_fill, 0.0, 1.0)
        a = self.tank_flare
        return (tank_fill + 0.5 * a * tank_fill ** 2) / (1.0 + 0.5 * a)

    def liquid_mass_kg(self, tank_fill: float) -> float:
        """Liquid mass for a level fraction in [0, 1] (0 / 0.5 / 1 -> 0 / 2300 / 5200 kg)."""
        return self.liquid_mass_full_kg * self.liquid_volume_fraction(tank_fill)

    def total_mass_kg(self, tank_fill: float) -> float:
        return self.empty_mass_kg + self.liquid_mass_kg(tank_fill)

    def liquid_cog_z_m(self, tank_fill: float) -> float:
        """Liquid CoG height above the vehicle frame for a level fraction f.

        For w(z) = w0 (1 + a z/H) filled to h = f H: z_c = (h^2/2 + a h^3/(3H)) /
        (h + a h^2/(2H)), above the tank bottom (DESIGN §9's 1.6 + 0.7 f for a = 0).
        """
        check_range("tank_fill", tank_fill, 0.0, 1.0)
        H, a = self.tank_height_m, self.tank_flare
        h = max(tank_fill, 1e-6) * H
        return self.tank_bottom_z_m + (0.5 * h * h + a * h ** 3 / (3 * H)) / (h + a * h * h / (2 * H))

    def boom_arm_angle_rad(self, boom_height_m: float) -> float:
        """Parallelogram arm angle (up from horizontal, pointing rearward) for a boom height.

        Nozzle height h = z_pivot + l*sin(theta) - drop  =>  theta = asin((h + drop - z_pivot)/l).
        """
        check_range("boom_height_m", boom_height_m, self.boom_height_min_m, self.boom_height_max_m)
        return math.asin((boom_height_m + self.boom_nozzle_drop_m - self.boom_pivot_z_m)
                         / self.boom_arm_length_m)

    def boom_tip_position_m(self, boom_height_m: float) -> tuple[float, float]:
        """(x, z) of the arm tip (boom centre frame origin) in the vehicle frame."""
        th = self.boom_arm_angle_rad(boom_height_m)
        return (self.boom_pivot_x_m - self.boom_arm_length_m * math.cos(th),
                self.boom_pivot_z_m + self.boom_arm_length_m * math.sin(th))

    def cylinder_length_m(self, arm_angle_rad: float) -> float:
        """Lift-cylinder length by the law of cosines (anchor a below the pivot, b on the arm).

        The angle between the downward mast and the arm is pi/2 + theta, so
        l_c^2 = a^2 + b^2 - 2ab cos(pi/2 + theta) = a^2 + b^2 + 2ab sin(theta).
        """
        a, b = self.cylinder_mast_offset_m, self.cylinder_arm_offset_m
        return math.sqrt(a * a + b * b + 2 * a * b * math.sin(arm_angle_rad))

    def cylinder_output_m(self, boom_height_m: float) -> float:
        """The paper's implement measurement x: cylinder stroke out from its shortest length."""
        x_min = self.cylinder_length_m(self.boom_arm_angle_rad(self.boom_height_min_m))
        return self.cylinder_length_m(self.boom_arm_angle_rad(boom_height_m)) - x_min

    def boom_height_from_cylinder_m(self, cylinder_output_m: float) -> float:
        """Inverse of :meth:`cylinder_output_m` (closed form)."""
        a, b = self.cylinder_mast_offset_m, self.cylinder_arm_offset_m
        x_min = self.cylinder_length_m(self.boom_arm_angle_rad(self.boom_height_min_m))
        lc = cylinder_output_m + x_min
        s = (lc * lc - a * a - b * b) / (2 * a * b)
        s = min(1.0, max(-1.0, s))
        return self.boom_pivot_z_m + self.boom_arm_length_m * s - self.boom_nozzle_drop_m

    def steer_cylinder_length_m(self, steer_rad: float) -> float:
        """Steering-cylinder length: l = l_mid + r_arm * sin(delta) (lever linkage)."""
        return self.steer_cylinder_mid_m + self.steer_arm_m * math.sin(steer_rad)

    def steer_from_cylinder_rad(self, cylinder_length_m: float) -> float:
        """Inverse of :meth:`steer_cylinder_length_m` (the laser-tracker calibration, §2.3.1)."""
        s = (cylinder_length_m - self.steer_cylinder_mid_m) / self.steer_arm_m
        return math.asin(min(1.0, max(-1.0, s)))

    def ackermann_angles_rad(self, steer_rad: float) -> tuple[float, float]:
        """Left and right front-wheel angles for a bicycle-model angle (Ackermann geometry).

        tan(delta_L) = L / (L/tan(delta) - T/2), tan(delta_R) = L / (L/tan(delta) + T/2).
        """
        if abs(steer_rad) < 1e-9:
            return 0.0, 0.0
        L, half_t = self.wheelbase_m, 0.5 * self.track_m
        r = L / math.tan(steer_rad)
        return math.atan(L / (r - half_t)), math.atan(L / (r + half_t))

    def slosh_modes(self, tank_fill: float) -> "SloshModes":
        """First sloshing modes of the closed, flared tank (equivalent spring-mass model).

        Open-tank first mode of a rectangular container of free-surface length D along the
        slosh direction and depth h (Abramson, NASA SP-106, ch. 6; Ibrahim 2005, §1.3):

            omega^2 = (pi g / D) tanh(pi h / D),   m1 / m = 8 tanh(pi h / D) / (pi^3 h / D),

        applied to the equivalent rectangle of the flared section (free-surface width
        w(f), depth = area / w(f)). Full-height baffles split D into n = baffles + 1
        compartments (same formula with D / n, the masses add up).

        The tank is **closed**: the free surface can tilt only until it meets the roof.
        Quasi-statically the mode's displacement is q = g tan(theta) / omega^2 for a
        surface tilt theta, and the surface touches the roof at the wall when
        (D/n) tan(theta) / 2 = ullage, so the slosh mass moves freely only within

            q_max = 2 g u / ((D / n) omega^2),   u = H (1 - f),

        beyond which the liquid moves with the tank (a stiff stop in the simulator). At
        the rated capacity (f = 1) u = 0: no free surface, the liquid is rigid; the
        sloshing mass also vanishes with the liquid at very low fill.
        """
        check_range("tank_fill", tank_fill, 0.0, 1.0)
        h_level = max(tank_fill * self.tank_height_m, 1e-3)
        w_s = self.tank_width_at_m(tank_fill)
        area = self.tank_bottom_width_m * h_level * (1.0 + 0.5 * self.tank_flare * tank_fill)
        depth = area / w_s                      # depth of the equivalent rectangle
        ullage = self.tank_height_m * (1.0 - tank_fill)
        out = []
        for dim, baffles in ((self.tank_length_m, self.tank_baffles_transverse),
                             (w_s, self.tank_baffles_longitudinal)):
            d = dim / (int(baffles) + 1)
            t = math.tanh(math.pi * depth / d)
            omega2 = math.pi * G_MPS2 / d * t
            frac = min(1.0, 8.0 * t / (math.pi ** 3 * depth / d))
            out.append((frac, math.sqrt(omega2), 2.0 * G_MPS2 * ullage / (d * omega2)))
        (fx, wx, qx), (fy, wy, qy) = out
        return SloshModes(fx, wx, qx, fy, wy, qy)

    def open_slosh_model(self, tank_fill: float, tank_length_m: float) -> tuple[float, float]:
        """The open-tank first mode (``tank_model='open'``): a rectangle of the given length
        and depth fill x H, no roof (Housner / Abramson, NASA SP-106). Returns (sloshing-
        mass fraction, natural frequency [rad/s]). Kept as the default until the closed
        tank's recalibration (docs/simulator.md)."""
        h = max(tank_fill * self.tank_height_m, 1e-3)
        t = math.tanh(math.pi * h / tank_length_m)
        omega = math.sqrt(math.pi * G_MPS2 / tank_length_m * t)
        return min(1.0, 8.0 * t / (math.pi ** 3 * h / tank_length_m)), omega

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def replace(self, **kw: Any) -> "MachineParams":
        unknown = set(kw) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f"unknown machine parameter(s): {sorted(unknown)}")
        return replace(self, **kw)


for _f in fields(MachineParams):
    PARAMETER_SOURCES[_f.name] = _f.metadata["source"]
