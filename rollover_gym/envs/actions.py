"""The one action contract: normalised [-1, 1] actions <-> physical commands, and residual
<-> absolute actions. Every client (env, controllers, policies, examples) uses this class;
nobody rewrites the mapping.

==========  ================================  ======================================
index       normalised [-1, 1] maps to         unit
==========  ================================  ======================================
0 speed     [0, speed_max_mps]                 m/s (speed_max = config.speed_max_kmh)
1 steering  [-steer_max_rad, steer_max_rad]    rad (bicycle angle, + = left)
2 boom      [boom_height_min_m, ..._max_m]     m
==========  ================================  ======================================

``residual`` mode: the env adds the action to the driver's normalised command and clips
the sum to [-1, 1]; ``absolute`` mode: the action is the command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import MachineParams
from ..sim import Command

ACTION_MODES = ("absolute", "residual")


@dataclass(frozen=True)
class ActionMap:
    """Normalised action <-> physical units for one machine and speed limit."""

    speed_max_mps: float
    steer_max_rad: float
    boom_height_min_m: float
    boom_height_max_m: float

    @classmethod
    def for_machine(cls, machine: MachineParams, speed_max_kmh: float) -> "ActionMap":
        return cls(speed_max_kmh / 3.6, machine.steer_max_rad, machine.boom_height_min_m,
                   machine.boom_height_max_m)

    # ---- normalised -> units ------------------------------------------------------------
    def speed_mps(self, a_speed):
        return (a_speed + 1.0) * 0.5 * self.speed_max_mps

    def steer_rad(self, a_steer):
        return a_steer * self.steer_max_rad

    def boom_height_m(self, a_boom):
        lo, hi = self.boom_height_min_m, self.boom_height_max_m
        return lo + (a_boom + 1.0) * 0.5 * (hi - lo)

    def to_command(self, a) -> Command:
        """The simulator's command for a normalised absolute action ``a`` (3,)."""
        return Command(speed_mps=float(self.speed_mps(a[0])),
                       steer_rad=float(self.steer_rad(a[1])),
                       boom_height_m=float(self.boom_height_m(a[2])))

    # ---- units -> normalised ------------------------------------------------------------
    def norm_speed(self, speed_mps):
        return 2.0 * speed_mps / self.speed_max_mps - 1.0

    def norm_steer(self, steer_rad):
        return steer_rad / self.steer_max_rad

    def norm_boom(self, boom_height_m):
        lo, hi = self.boom_height_min_m, self.boom_height_max_m
        return 2.0 * (boom_height_m - lo) / (hi - lo) - 1.0

    def from_units(self, speed_mps: float, steer_rad: float, boom_height_m: float) -> np.ndarray:
        """The normalised absolute action (3,) for physical commands (not clipped)."""
        return np.array([self.norm_speed(speed_mps), self.norm_steer(steer_rad),
                         self.norm_boom(boom_height_m)])

    # ---- residual <-> absolute ----------------------------------------------------------
    @staticmethod
    def to_absolute(a, driver, mode: str) -> np.ndarray:
        """The absolute normalised action the env applies for action ``a`` in ``mode``."""
        _check_mode(mode)
        return np.clip(driver + a, -1.0, 1.0) if mode == "residual" else a

    @staticmethod
    def from_absolute(a_abs, driver, mode: str) -> np.ndarray:
        """The action to hand the env in ``mode`` for a wanted absolute action ``a_abs``
        (residual: the difference to the driver's command)."""
        _check_mode(mode)
        return a_abs - driver if mode == "residual" else a_abs

    @classmethod
    def convert(cls, a, driver, from_mode: str, to_mode: str) -> np.ndarray:
        """An action produced for ``from_mode`` expressed for ``to_mode``."""
        if from_mode == to_mode:
            _check_mode(from_mode)
            return a
        return cls.from_absolute(cls.to_absolute(a, driver, from_mode), driver, to_mode)


def _check_mode(mode: str) -> None:
    if mode not in ACTION_MODES:
        raise ValueError(f"action_mode = {mode!r}; allowed: {list(ACTION_MODES)}")
