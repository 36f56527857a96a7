"""What a controller may know about the env it acts on, as one documented value.

Controllers get it from ``env.unwrapped.control_context()`` (at construction and at each
reset); the env's other public methods (``path_preview``, ``boom_preview``,
``vehicle_params``, ``current_observation``) complete the interface. Nothing else of the
env's internals is part of the contract.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..params import MachineParams
from .actions import ActionMap


@dataclass(frozen=True)
class ControlContext:
    """=============  =====  ==================================================
    field          unit   meaning
    =============  =====  ==================================================
    machine        -      the machine's parameters (limits, geometry)
    actions        -      the action contract (normalised <-> units)
    action_mode    -      ``"absolute"`` or ``"residual"``
    obs_names      -      the observation's layout, by name
    ltr_limit      -      the run's |LTR| limit of the safety cost
    ctrl_hz        Hz     control rate (one ``step`` = 1 / ctrl_hz)
    =============  =====  ==================================================
    """

    machine: MachineParams
    actions: ActionMap
    action_mode: str
    obs_names: tuple[str, ...]
    ltr_limit: float
    ctrl_hz: int

    @property
    def obs_index(self) -> dict[str, int]:
        """Observation name -> position."""
        return {n: i for i, n in enumerate(self.obs_names)}

    @property
    def dt_s(self) -> float:
        """One control period [s]."""
        return 1.0 / self.ctrl_hz
