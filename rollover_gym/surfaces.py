"""Tyre-ground coefficients per surface (DESIGN §9, Noon 1994), looked up by name."""

from __future__ import annotations

from dataclasses import dataclass

from .checks import ParameterError


@dataclass(frozen=True)
class SurfaceParams:
    """Tyre-ground coefficients of one surface.

    ``cornering_coeff_per_rad``: cornering stiffness per unit load, C_alpha = coeff * Fz
    (DESIGN §9: 6 /rad asphalt, 4 /rad soil and grass; assumption within 4-8 /rad).
    ``longitudinal_coeff``: longitudinal slip stiffness per unit load (assumption).
    ``mu_peak``: peak friction coefficient (Noon 1994 ranges; assumption).
    """

    name: str
    mu_peak: float
    cornering_coeff_per_rad: float
    longitudinal_coeff: float


#: Per-surface tyre coefficients. Sources: DESIGN §9, Noon (1994) friction tables.
SURFACES: dict[str, SurfaceParams] = {
    "asphalt": SurfaceParams("asphalt", 0.80, 6.0, 10.0),
    "natural_soil": SurfaceParams("natural_soil", 0.60, 4.0, 7.0),
    "dry_grass": SurfaceParams("dry_grass", 0.50, 4.0, 6.0),
    "wet_grass": SurfaceParams("wet_grass", 0.30, 4.0, 5.0),
}


def surface(name: str) -> SurfaceParams:
    """Look up a surface by name; unknown names raise ``ValueError`` listing the allowed ones."""
    if name not in SURFACES:
        raise ParameterError(f"surface = {name!r} is unknown; allowed: {sorted(SURFACES)}")
    return SURFACES[name]
