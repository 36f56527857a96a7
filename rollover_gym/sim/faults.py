"""Sensor faults on a schedule (issue 13): what the on-board estimator is fed when a sensor
misbehaves. A :class:`SensorFault` names a kind, the channels and a time window; the
:class:`FaultInjector` applies the active ones to a measurement dict.

=========  ==================================================================  =========
kind       effect on each named channel while active                           ``value``
=========  ==================================================================  =========
nan        reads NaN (a burst of invalid samples)                              -
dropout    missing from the measurement (the sample never arrives)             -
stuck      holds the value it had when the fault began                         -
bias       reads value + ``value`` (a bias step)                               unit of ch.
outage     GNSS/INS outage: the RTK position and the INS lateral velocity      -
           read NaN (``channels`` empty: those four; else the ones named)
=========  ==================================================================  =========

The faults act on what the estimator sees (the env's ``estimator`` input), not on the
driver, who does not need the GNSS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import ParameterError
from .channels import MEASUREMENT_CHANNELS

FAULT_KINDS = ("nan", "dropout", "stuck", "bias", "outage")
OUTAGE_CHANNELS = ("rtk_x_m", "rtk_y_m", "rtk_z_m", "vel_lat_mps")


@dataclass(frozen=True)
class SensorFault:
    """One fault: ``kind`` on ``channels`` from ``start_s`` for ``duration_s`` [s]."""

    kind: str
    channels: tuple = ()
    start_s: float = 0.0
    duration_s: float = 1.0
    value: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ParameterError(f"sensor fault kind = {self.kind!r} is unknown; allowed: "
                                 f"{list(FAULT_KINDS)}")
        chans = tuple(self.channels) if not isinstance(self.channels, str) else (self.channels,)
        object.__setattr__(self, "channels", chans)
        if not chans and self.kind != "outage":
            raise ParameterError(f"sensor fault {self.kind!r}: channels must name at least one "
                                 f"of {list(MEASUREMENT_CHANNELS)}")
        bad = [c for c in chans if c not in MEASUREMENT_CHANNELS or c == "t_s"]
        if bad:
            raise ParameterError(f"sensor fault {self.kind!r}: unknown channel(s) {bad}; "
                                 f"allowed: {[c for c in MEASUREMENT_CHANNELS if c != 't_s']}")
        for name, lo in (("start_s", 0.0), ("duration_s", 0.0)):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo or \
                    (name == "duration_s" and v == 0):
                raise ParameterError(f"sensor fault {self.kind!r}: {name} = {v!r} must be a "
                                     f"finite number {'> 0' if name == 'duration_s' else '>= 0'}")
        if not isinstance(self.value, (int, float)) or not math.isfinite(self.value):
            raise ParameterError(f"sensor fault {self.kind!r}: value = {self.value!r} must be "
                                 "a finite number")

    @property
    def affected(self) -> tuple:
        return self.channels or OUTAGE_CHANNELS

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s

    @classmethod
    def from_dict(cls, d: dict, where: str = "sensor_faults") -> "SensorFault":
        if not isinstance(d, dict):
            raise ParameterError(f"{where}: each fault must be a mapping, got {d!r}")
        unknown = set(d) - {"kind", "channels", "start_s", "duration_s", "value"}
        if unknown:
            raise ParameterError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: kind, "
                                 "channels, start_s, duration_s, value")
        if "kind" not in d:
            raise ParameterError(f"{where}: a fault needs 'kind' ({list(FAULT_KINDS)})")
        return cls(**d)


class FaultInjector:
    """Applies a fault schedule to measurement dicts; counts the faulty samples."""

    def __init__(self, faults=()):
        self.faults = tuple(faults)
        self._stuck: dict[tuple[int, str], float] = {}
        self.faulty_samples = 0

    def __bool__(self) -> bool:
        return bool(self.faults)

    def apply(self, meas: dict) -> dict:
        """A copy of ``meas`` with the faults active at its ``t_s`` applied."""
        if not self.faults:
            return meas
        t = meas["t_s"]
        out, hit = dict(meas), False
        for i, f in enumerate(self.faults):
            if not f.active(t):
                for c in f.affected:
                    self._stuck.pop((i, c), None)
                continue
            hit = True
            for c in f.affected:
                if c not in out:
                    continue
                if f.kind in ("nan", "outage"):
                    out[c] = math.nan
                elif f.kind == "dropout":
                    del out[c]
                elif f.kind == "stuck":
                    out[c] = self._stuck.setdefault((i, c), out[c])
                else:
                    out[c] = out[c] + f.value
        self.faulty_samples += hit
        return out
