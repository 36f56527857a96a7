"""Generate ``assets/sprayer.urdf`` from :class:`~rollover_gym.params.MachineParams`.

The URDF is a derived artefact: ``rollover-gym urdf`` rewrites it and
``tests/test_params.py`` checks that the committed file is current. Link and joint names
are the interface to the simulator (looked up by name, never by index).

Kinematic tree (parent -> joint(type) -> child)::

    chassis -> susp_{fl,fr,rl,rr}(prismatic z, air bellows) -> hub_{..}
    hub_fl/fr -> steer_{fl,fr}(revolute z, Ackermann) -> wheel_{fl,fr}
    chassis -> liquid_level(prismatic z) -> liquid -> slosh_x(prismatic x) -> slosh_x_link
            -> slosh_y(prismatic y) -> slosh_mass
    chassis -> boom_lift(revolute y, parallelogram arm) -> lift_arm
            -> boom_level(revolute y, keeps the frame level) -> boom_frame
            -> boom_roll(revolute x, slant: levelling) -> boom_centre
            -> wing_inner_{l,r}(revolute z, fold) -> wing_inner_{l,r}
            -> wing_outer_{l,r}(revolute z, fold) -> wing_outer_{l,r}

Wheels, liquid and the lift arm have no collision shape (tyre forces come from ray casts);
chassis, boom centre and wings collide with the ground.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from ..params import MachineParams

DUMMY_MASS_KG = 1e-3  # mass of the intermediate links of two-axis joints (negligible)

CORNERS = ("fl", "fr", "rl", "rr")


@dataclass(frozen=True)
class Body:
    """One rigid part of the machine as the URDF places it (for the analytic CoG check)."""

    link: str
    mass_kg: float
    # CoG in the link frame
    cog: tuple[float, float, float]
    inertia: tuple[float, float, float]


def _fmt(v: float) -> str:
    return f"{v:.9g}"


def _xyz(v) -> str:
    return " ".join(_fmt(x) for x in v)


def box_inertia(m: float, lx: float, ly: float, lz: float) -> tuple[float, float, float]:
    """Solid box about its centre: I_x = m(ly^2+lz^2)/12, etc."""
    return (m * (ly * ly + lz * lz) / 12.0, m * (lx * lx + lz * lz) / 12.0,
            m * (lx * lx + ly * ly) / 12.0)


def wheel_inertia(m: float, r: float, w: float) -> tuple[float, float, float]:
    """Solid cylinder with its axis along y: I_y = m r^2/2, I_x = I_z = m(3r^2+w^2)/12."""
    side = m * (3 * r * r + w * w) / 12.0
    return (side, 0.5 * m * r * r, side)


def wing_sections(p: MachineParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """(length, mass) of the inner and outer section of one wing (mass pro rata length)."""
    lw = p.wing_length_m
    li = p.boom_inner_wing_length_m
    lo = lw - li
    return (li, p.boom_wing_mass_kg * li / lw), (lo, p.boom_wing_mass_kg * lo / lw)


BOOM_SECTION_M = (0.6, 0.4)  # boom truss cross-section (depth x, height z) [m], assumption


def boom_truss_z_m(p: MachineParams) -> float:
    """Height of the boom truss centre (= the boom's CoG) above the arm tip: the truss
    bottom is on the nozzle line."""
    return -p.boom_nozzle_drop_m + 0.5 * BOOM_SECTION_M[1]


def boom_slant_pivot_z_m(p: MachineParams) -> float:
    """Height of the slant (boom_roll) pivot above the arm tip (boom_frame origin)."""
    return round(boom_truss_z_m(p) + p.boom_pendulum_length_m, 9) + 0.0   # exact 0 at 0.1 m


def boom_height_sensor_points(p: MachineParams) -> tuple[tuple[float, float, float], ...]:
    """Ultrasonic height sensors (left, right) in the wing_outer_{l,r} link frames: on the
    nozzle line, ``boom_height_sensor_inset_m`` inboard of each tip."""
    (_, _), (lo, _) = wing_sections(p)
    y = lo - p.boom_height_sensor_inset_m
    return ((0.0, y, -p.boom_nozzle_drop_m), (0.0, -y, -p.boom_nozzle_drop_m))


def _inertial(link: ET.Element, mass: float, cog, inertia) -> None:
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=_xyz(cog), rpy="0 0 0")
    ET.SubElement(el, "mass", value=_fmt(mass))
    ET.SubElement(el, "inertia", ixx=_fmt(inertia[0]), iyy=_fmt(inertia[1]),
                  izz=_fmt(inertia[2]), ixy="0", ixz="0", iyz="0")


def _shape(link: ET.Element, kind: str, geom: str, size, xyz, rpy=(0, 0, 0),
           color: str | None = None) -> None:
    el = ET.SubElement(link, kind)
    ET.SubElement(el, "origin", xyz=_xyz(xyz), rpy=_xyz(rpy))
    g = ET.SubElement(ET.SubElement(el, "geometry"), geom)
    if geom == "box":
        g.set("size", _xyz(size))
    elif geom == "cylinder":
        g.set("radius", _fmt(size[0]))
        g.set("length", _fmt(size[1]))
    if color is not None and kind == "visual":
        m = ET.SubElement(el, "material", name=color)
        ET.SubElement(m, "color", rgba=COLORS[color])


COLORS = {
    "green": "0.20 0.45 0.20 1", "grey": "0.35 0.35 0.38 1", "black": "0.08 0.08 0.08 1",
    "white": "0.85 0.85 0.80 0.6", "blue": "0.15 0.30 0.75 1", "orange": "0.90 0.45 0.10 1",
}


def _joint(robot, name, jtype, parent, child, xyz, axis, lower=None, upper=None,
           effort=1e9, velocity=100.0) -> None:
    j = ET.SubElement(robot, "joint", name=name, type=jtype)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=_xyz(xyz), rpy="0 0 0")
    ET.SubElement(j, "axis", xyz=_xyz(axis))
    if lower is not None:
        ET.SubElement(j, "limit", lower=_fmt(lower), upper=_fmt(upper), effort=_fmt(effort),
                      velocity=_fmt(velocity))


def corner_position(p: MachineParams, corner: str) -> tuple[float, float, float]:
    """Wheel-centre position of a corner in the vehicle frame (unloaded tyres)."""
    x = p.wheelbase_m if corner[0] == "f" else 0.0
    y = 0.5 * p.track_m if corner[1] == "l" else -0.5 * p.track_m
    return (x, y, p.wheel_radius_m)


def chassis_collision_box(p: MachineParams) -> tuple[tuple[float, float, float], tuple]:
    """(size, centre) of the chassis/cab collision box: from the clearance to the cab roof."""
    z0, z1 = p.ground_clearance_m, 3.4
    x0, x1 = -0.6, p.wheelbase_m + 1.0
    return ((x1 - x0, 2.2, z1 - z0), (0.5 * (x0 + x1), 0.0, 0.5 * (z0 + z1)))


def build_urdf(p: MachineParams) -> str:
    """The URDF text for the machine (full tank; masses of the liquid set at run time)."""
    robot = ET.Element("robot", name="sprayer")
    for name, rgba in COLORS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=rgba)

    # --- chassis (base link) ---------------------------------------------------------
    ch = ET.SubElement(robot, "link", name="chassis")
    _inertial(ch, p.chassis_mass_kg, (p.chassis_cog_x_m, 0.0, p.chassis_cog_z_m),
              box_inertia(p.chassis_mass_kg, p.chassis_length_m, p.chassis_width_m,
                          p.chassis_height_m))
    size, centre = chassis_collision_box(p)
    _shape(ch, "collision", "box", size, centre)
    _shape(ch, "visual", "box", (p.wheelbase_m + 1.2, 1.2, 0.4),
           (0.5 * p.wheelbase_m, 0, p.ground_clearance_m + 0.2), color="grey")
    _shape(ch, "visual", "box", (p.tank_length_m, p.tank_width_m, p.tank_height_m),
           (p.tank_x_m, 0, p.tank_bottom_z_m + 0.5 * p.tank_height_m), color="white")
    _shape(ch, "visual", "box", (1.2, 1.8, 1.6),
           (p.wheelbase_m + 0.3, 0, p.ground_clearance_m + 1.2), color="green")
    _add_wheels(robot, p)
    _add_tank(robot, p)
    _add_boom(robot, p)
    ET.indent(robot, space="  ")
    header = ("<?xml version=\"1.0\"?>\n<!-- GENERATED by `rollover-gym urdf` from "
              "rollover_gym/params.py: do not edit by hand. -->\n")
    return header + ET.tostring(robot, encoding="unicode") + "\n"


def _add_wheels(robot: ET.Element, p: MachineParams) -> None:
    """The URDF's suspension, steering, wheels."""
    stop = 1.25 * p.bellows_stroke_m
    w_inertia = wheel_inertia(p.wheel_mass_kg, p.wheel_radius_m, p.wheel_width_m)
    for c in CORNERS:
        hub = f"hub_{c}"
        _joint(robot, f"susp_{c}", "prismatic", "chassis", hub, corner_position(p, c),
               (0, 0, 1), -stop, stop)
        link = ET.SubElement(robot, "link", name=hub)
        if c[0] == "r":
            _inertial(link, p.wheel_mass_kg, (0, 0, 0), w_inertia)
            wheel_link = link
        else:
            km = p.knuckle_mass_kg
            _inertial(link, km, (0, 0, 0), box_inertia(km, 0.3, 0.3, 0.3))
            wm = p.wheel_mass_kg - km
            _joint(robot, f"steer_{c}", "revolute", hub, f"wheel_{c}", (0, 0, 0), (0, 0, 1),
                   -math.radians(60), math.radians(60))
            wheel_link = ET.SubElement(robot, "link", name=f"wheel_{c}")
            _inertial(wheel_link, wm, (0, 0, 0),
                      wheel_inertia(wm, p.wheel_radius_m, p.wheel_width_m))
        _shape(wheel_link, "visual", "cylinder", (p.wheel_radius_m, p.wheel_width_m),
               (0, 0, 0), (math.pi / 2, 0, 0), color="black")


def _add_tank(robot: ET.Element, p: MachineParams) -> None:
    """The URDF's tank liquid."""
    _joint(robot, "liquid_level", "prismatic", "chassis", "liquid", (p.tank_x_m, 0, 0),
           (0, 0, 1), 0.0, p.tank_bottom_z_m + p.tank_height_m)
    liq = ET.SubElement(robot, "link", name="liquid")
    m_full = p.liquid_mass_full_kg
    _inertial(liq, m_full, (0, 0, 0),
              box_inertia(m_full, p.tank_length_m, p.tank_width_m, p.tank_height_m))
    _joint(robot, "slosh_x", "prismatic", "liquid", "slosh_x_link", (0, 0, 0), (1, 0, 0),
           -0.5 * p.tank_length_m, 0.5 * p.tank_length_m)
    sx = ET.SubElement(robot, "link", name="slosh_x_link")
    _inertial(sx, DUMMY_MASS_KG, (0, 0, 0), (1e-6, 1e-6, 1e-6))
    _joint(robot, "slosh_y", "prismatic", "slosh_x_link", "slosh_mass", (0, 0, 0), (0, 1, 0),
           -0.5 * p.tank_width_m, 0.5 * p.tank_width_m)
    sm = ET.SubElement(robot, "link", name="slosh_mass")
    _inertial(sm, DUMMY_MASS_KG, (0, 0, 0), (1e-6, 1e-6, 1e-6))


def _add_boom(robot: ET.Element, p: MachineParams) -> None:
    """The URDF's boom."""
    la = p.boom_arm_length_m
    _joint(robot, "boom_lift", "revolute", "chassis", "lift_arm",
           (p.boom_pivot_x_m, 0, p.boom_pivot_z_m), (0, 1, 0), -1.4, 1.4)
    arm = ET.SubElement(robot, "link", name="lift_arm")
    ma = p.boom_lift_arm_mass_kg
    _inertial(arm, ma, (-0.5 * la, 0, 0), (1e-2 * ma, ma * la * la / 12, ma * la * la / 12))
    _shape(arm, "visual", "box", (la, 0.8, 0.12), (-0.5 * la, 0, 0), color="orange")
    _joint(robot, "boom_level", "revolute", "lift_arm", "boom_frame", (-la, 0, 0), (0, 1, 0),
           -1.4, 1.4)
    bf = ET.SubElement(robot, "link", name="boom_frame")
    _inertial(bf, DUMMY_MASS_KG, (0, 0, 0), (1e-6, 1e-6, 1e-6))
    # slant joint: the pivot sits boom_pendulum_length_m above the boom's CoG, so the
    # boom centre frame hangs as a pendulum (the passive trapeze; the active slant
    # cylinder and the transport lock act on this joint too)
    z_pivot = boom_slant_pivot_z_m(p)
    _joint(robot, "boom_roll", "revolute", "boom_frame", "boom_centre", (0, 0, z_pivot),
           (1, 0, 0), -0.35, 0.35)
    bc = ET.SubElement(robot, "link", name="boom_centre")
    dx, dz = BOOM_SECTION_M
    zc = boom_truss_z_m(p) - z_pivot      # truss centre in the boom_centre frame
    mc = p.boom_centre_mass_kg
    _inertial(bc, mc, (0, 0, zc), box_inertia(mc, dx, p.boom_centre_width_m, dz))
    _shape(bc, "collision", "box", (dx, p.boom_centre_width_m, dz), (0, 0, zc))
    _shape(bc, "visual", "box", (dx, p.boom_centre_width_m, dz), (0, 0, zc), color="blue")
    (li, mi), (lo, mo) = wing_sections(p)
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        inner, outer = f"wing_inner_{side}", f"wing_outer_{side}"
        _joint(robot, inner, "revolute", "boom_centre", inner,
               (0, sgn * 0.5 * p.boom_centre_width_m, 0.0 - z_pivot + 0.0), (0, 0, 1), -math.pi, math.pi)
        zc = boom_truss_z_m(p)                # wing frames sit on the boom_frame's level
        for name, length, mass in ((inner, li, mi), (outer, lo, mo)):
            link = ET.SubElement(robot, "link", name=name)
            cy = sgn * 0.5 * length
            _inertial(link, mass, (0, cy, zc), box_inertia(mass, dx, length, dz))
            # collision slightly thinner than the visual so folded sections don't overlap
            _shape(link, "collision", "box", (0.8 * dx, length, 0.8 * dz), (0, cy, zc))
            _shape(link, "visual", "box", (0.7 * dx, length, 0.7 * dz), (0, cy, zc),
                   color="blue")
            if name == inner:
                _joint(robot, outer, "revolute", inner, outer, (0, sgn * length, 0), (0, 0, 1),
                       -math.pi, math.pi)


def default_urdf_path() -> Path:
    """The repository's ``assets/sprayer.urdf`` (source tree location, for the generator)."""
    return Path(__file__).resolve().parents[2] / "assets" / "sprayer.urdf"


@functools.lru_cache(maxsize=16)
def machine_urdf_path(p: MachineParams) -> Path:
    """The URDF of the machine ``p``: the packaged file for the default table, else one
    generated from ``p`` (so that a geometry override such as ``boom_pendulum_length_m``
    reaches the multibody, not only the Python-side models). Generated files live in the
    temp folder under the hash of their text and are written atomically (parallel
    workers may build the same machine)."""
    from ..paths import urdf_path
    if p == MachineParams():
        return urdf_path()
    text = build_urdf(p)
    folder = Path(tempfile.gettempdir()) / "rollover_gym_urdf"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"sprayer_{hashlib.sha1(text.encode()).hexdigest()[:16]}.urdf"
    if not out.is_file() or out.read_text() != text:
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".urdf.tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, out)
    return out
