"""Analytic mass properties of the machine from the parameter table (no PyBullet).

This is the "what the parameter table implies" side of the tests: total mass and centre of
gravity for a configuration (tank fill, boom height, folded or not), computed from
:class:`~rollover_gym.params.MachineParams` alone, in the vehicle frame. The simulator's
link states must reproduce it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import MachineParams
from .urdf import BOOM_SECTION_M, CORNERS, DUMMY_MASS_KG, corner_position, wing_sections


@dataclass(frozen=True)
class PointMass:
    name: str
    mass_kg: float
    position_m: tuple[float, float, float]


def point_masses(p: MachineParams, tank_fill: float, boom_height_m: float,
                 boom_folded: bool) -> list[PointMass]:
    """Every rigid part as (mass, CoG) in the vehicle frame at the design pose (q = 0)."""
    out = [PointMass("chassis", p.chassis_mass_kg, (p.chassis_cog_x_m, 0.0, p.chassis_cog_z_m))]
    for c in CORNERS:
        out.append(PointMass(f"wheel_{c}", p.wheel_mass_kg, corner_position(p, c)))
    m_liq = max(p.liquid_mass_kg(tank_fill), 2 * DUMMY_MASS_KG)
    out.append(PointMass("liquid", m_liq, (p.tank_x_m, 0.0, p.liquid_cog_z_m(tank_fill))))
    th = p.boom_arm_angle_rad(boom_height_m)
    la = p.boom_arm_length_m
    out.append(PointMass("lift_arm", p.boom_lift_arm_mass_kg,
                         (p.boom_pivot_x_m - 0.5 * la * math.cos(th), 0.0,
                          p.boom_pivot_z_m + 0.5 * la * math.sin(th))))
    tx, tz = p.boom_tip_position_m(boom_height_m)
    zc = tz - p.boom_nozzle_drop_m + 0.5 * BOOM_SECTION_M[1]
    out.append(PointMass("boom_centre", p.boom_centre_mass_kg, (tx, 0.0, zc)))
    (li, mi), (lo, mo) = wing_sections(p)
    yh = 0.5 * p.boom_centre_width_m
    for side, s in (("l", 1.0), ("r", -1.0)):
        if boom_folded:
            # inner section points forward (+x), outer folded back onto it (-x)
            inner = (tx + 0.5 * li, s * yh, zc)
            outer = (tx + li - 0.5 * lo, s * yh, zc)
        else:
            inner = (tx, s * (yh + 0.5 * li), zc)
            outer = (tx, s * (yh + li + 0.5 * lo), zc)
        out.append(PointMass(f"wing_inner_{side}", mi, inner))
        out.append(PointMass(f"wing_outer_{side}", mo, outer))
    return out


def mass_and_cog(p: MachineParams, tank_fill: float, boom_height_m: float,
                 boom_folded: bool) -> tuple[float, np.ndarray]:
    """Total mass [kg] and CoG [m, vehicle frame] implied by the parameter table."""
    pm = point_masses(p, tank_fill, boom_height_m, boom_folded)
    m = np.array([q.mass_kg for q in pm])
    r = np.array([q.position_m for q in pm])
    return float(m.sum()), (m[:, None] * r).sum(0) / m.sum()


def static_axle_loads_n(p: MachineParams, tank_fill: float, boom_height_m: float,
                        boom_folded: bool, g: float = 9.81) -> tuple[float, float]:
    """(front, rear) axle loads at rest on flat ground: moment balance about the rear axle."""
    m, cog = mass_and_cog(p, tank_fill, boom_height_m, boom_folded)
    front = m * g * cog[0] / p.wheelbase_m
    return front, m * g - front


def static_stability_factor(p: MachineParams, tank_fill: float, boom_height_m: float,
                            boom_folded: bool) -> float:
    """SSF = T / (2 H) for the rigid machine (H above the ground under unloaded tyres)."""
    _, cog = mass_and_cog(p, tank_fill, boom_height_m, boom_folded)
    return p.track_m / (2.0 * cog[2])
