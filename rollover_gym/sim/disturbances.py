"""Disturbances on a schedule (issue 16.5): what pushes the machine that no controller
commanded. A :class:`Disturbance` names a kind, a value and a window: by time
(``start_s``, ``duration_s``) or by path position (``s_m``, ``length_m``: the same stretch
of the path for a slow and a fast controller).

=============  ==============================================================  ==========
kind           effect while active                                             ``value``
=============  ==============================================================  ==========
steer_offset   added to the steering command (a pull of the hydrostatic        rad, + left
               steering, a driver's jerk of the wheel; a step if long);
               the wheels still stop at the machine's lock
lateral_force  a horizontal force on the chassis at its centre of mass,        N, + left
               square to the heading (a gust on the tank and cab, a pull on
               the hitch)
=============  ==============================================================  ==========
"""

from __future__ import annotations

from dataclasses import dataclass

from ..params import ParameterError, check_range

DISTURBANCE_KINDS = ("steer_offset", "lateral_force")
VALUE_LIMITS = {"steer_offset": 0.6, "lateral_force": 1e5}    # |value| (rad, N)
_KEYS = ("kind", "value", "start_s", "duration_s", "s_m", "length_m")


@dataclass(frozen=True)
class Disturbance:
    """One disturbance: ``kind`` of ``value`` during a time window (``start_s``,
    ``duration_s`` [s]) or a stretch of the path (``s_m``, ``length_m`` [m])."""

    kind: str
    value: float
    start_s: float | None = None
    duration_s: float | None = None
    s_m: float | None = None
    length_m: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCE_KINDS:
            raise ParameterError(f"disturbance kind = {self.kind!r} is unknown; allowed: "
                                 f"{list(DISTURBANCE_KINDS)}")
        lim = VALUE_LIMITS[self.kind]
        check_range(f"disturbance {self.kind!r}: value", self.value, -lim, lim)
        by_time = self.start_s is not None or self.duration_s is not None
        by_path = self.s_m is not None or self.length_m is not None
        if by_time == by_path:
            raise ParameterError(f"disturbance {self.kind!r}: give a time window (start_s, "
                                 "duration_s) or a stretch of path (s_m, length_m), not both "
                                 "and not neither")
        pair = ("start_s", "duration_s") if by_time else ("s_m", "length_m")
        for name in pair:
            if getattr(self, name) is None:
                raise ParameterError(f"disturbance {self.kind!r}: {name} is missing "
                                     f"(with {' and '.join(pair)})")
        check_range(f"disturbance {self.kind!r}: {pair[0]}", getattr(self, pair[0]), 0.0)
        check_range(f"disturbance {self.kind!r}: {pair[1]}", getattr(self, pair[1]), 0.0,
                    lo_open=True)

    def active(self, t_s: float, s_m: float) -> bool:
        """Whether it acts at time t [s] and path progress s [m]."""
        if self.start_s is not None:
            return self.start_s <= t_s < self.start_s + self.duration_s
        return self.s_m <= s_m < self.s_m + self.length_m

    @classmethod
    def from_dict(cls, d, where: str = "disturbances") -> "Disturbance":
        if not isinstance(d, dict):
            raise ParameterError(f"{where}: each disturbance must be a mapping, got {d!r}")
        unknown = set(d) - set(_KEYS)
        if unknown:
            raise ParameterError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: "
                                 f"{', '.join(_KEYS)}")
        for key in ("kind", "value"):
            if key not in d:
                raise ParameterError(f"{where}: {key} is missing")
        try:
            return cls(**d)
        except ParameterError as e:
            raise ParameterError(f"{where}: {e}") from None


def disturbance_inputs(disturbances, t_s: float, s_m: float) -> tuple[float, float]:
    """(steering offset [rad], lateral force [N]) of the disturbances active at t and s
    (summed where several overlap)."""
    steer = force = 0.0
    for d in disturbances:
        if d.active(t_s, s_m):
            if d.kind == "steer_offset":
                steer += d.value
            else:
                force += d.value
    return steer, force
