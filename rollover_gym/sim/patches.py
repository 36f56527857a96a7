"""Surface patches (issue 16.5): a strip of another surface, e.g. a wet strip across a dry
field or a grass verge beside the road.

A patch is a rectangle, ``length_m`` along its heading and ``width_m`` across it, centred on
(``x_m``, ``y_m``), whose tyre coefficients are those of ``surface``
(:data:`rollover_gym.surfaces.SURFACES`). Each tyre takes the coefficients of the ground
under its contact point (the last patch listed that contains it, else the terrain's own
surface), so one side of the machine can be on a wet strip while the other is not. The
edge is sharp: friction changes within one physics step as a wheel crosses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..checks import dataclass_from_mapping
from ..params import ParameterError, check_range, surface


@dataclass(frozen=True)
class SurfacePatch:
    """One patch: ``surface`` (a name in SURFACES), centre (m), ``length_m`` along
    ``heading_deg`` and ``width_m`` across it (0.5..1000 m)."""

    surface: str
    x_m: float
    y_m: float
    length_m: float
    width_m: float
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        surface(self.surface)
        check_range("x_m", self.x_m, -1000.0, 1000.0)
        check_range("y_m", self.y_m, -1000.0, 1000.0)
        check_range("length_m", self.length_m, 0.5, 1000.0)
        check_range("width_m", self.width_m, 0.5, 1000.0)
        check_range("heading_deg", self.heading_deg, -360.0, 360.0)
        th = math.radians(self.heading_deg)
        object.__setattr__(self, "_axes", (math.cos(th), math.sin(th)))

    @classmethod
    def from_spec(cls, spec, index: int) -> "SurfacePatch":
        """A patch from a mapping (a scenario's YAML); errors name ``patches[i].field``."""
        return dataclass_from_mapping(cls, spec, f"patches[{index}]",
                                      set(cls.__dataclass_fields__) - {"heading_deg"})

    def contains(self, x: float, y: float) -> bool:
        ct, st = self._axes
        dx, dy = x - self.x_m, y - self.y_m
        return (abs(ct * dx + st * dy) <= 0.5 * self.length_m
                and abs(-st * dx + ct * dy) <= 0.5 * self.width_m)


MAX_PATCHES = 63    # the compiled tyres hold 64 surfaces: the terrain's own and 63 patches


def check_patches(specs) -> tuple[SurfacePatch, ...]:
    """``terrain.patches`` as a tuple of SurfacePatch (mappings converted)."""
    if not isinstance(specs, (list, tuple)):
        raise ParameterError(f"terrain.patches must be a list, got {type(specs).__name__}")
    if len(specs) > MAX_PATCHES:
        raise ParameterError(f"terrain.patches has {len(specs)} patches; at most "
                             f"{MAX_PATCHES} (merge neighbouring strips of one surface)")
    try:
        return tuple(SurfacePatch.from_spec(p, i) for i, p in enumerate(specs))
    except ParameterError as e:
        raise ParameterError(f"terrain.{e}") from None


def pack_patches(patches) -> list[tuple[float, ...]]:
    """The patches as the compiled tyres read them (``_substep.c::surface_at``): centre,
    the heading's cosine and sine, half the length and the width, the floats
    :meth:`SurfacePatch.contains` compares with."""
    return [(q.x_m, q.y_m, *q._axes, 0.5 * q.length_m, 0.5 * q.width_m) for q in patches]


def surface_index_at(patches, x: float, y: float) -> int:
    """0 for the terrain's own surface, i + 1 for patches[i] (the last that contains the
    point wins)."""
    for i in range(len(patches) - 1, -1, -1):
        if patches[i].contains(x, y):
            return i + 1
    return 0
