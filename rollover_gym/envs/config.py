"""Typed environment configuration: one object, given as an object, a dict or a YAML path.

Nested dicts are deep-merged onto the defaults and validated: an unknown key or a wrong
type raises :class:`~rollover_gym.params.ParameterError` naming the full key path
(``config.reward.w_progress``); ranges are checked by each dataclass.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import yaml

from estimator.ltr import DEFAULT_LTR_LIMIT
from estimator.offset import OFFSET_MODES, SCALE_RANGE

from ..params import MachineParams, ParameterError, check_range, read_yaml_text
from ..sim.config import SensorChannel, SensorConfig


@dataclass(frozen=True)
class SimRates:
    """Physics/control rates and the boom levelling mode (see :class:`~rollover_gym.sim.SimConfig`)."""

    sim_hz: int = 240
    ctrl_hz: int = 20
    solver_iterations: int = 20
    boom_levelling: str = "active"
    tank_model: str = "closed"
    heightfield: str = "fresh"    # "replace": faster resets on new fields (training)


PREVIEW_FILTERS = ("anticipate", "pure_pursuit")


@dataclass(frozen=True)
class EstimatorConfig:
    """The online LTR estimator the observation carries (``estimator.LTREstimator``)."""

    variant: str = "corrected"
    horizon_s: float = 2.0
    predict_every: int = 2        # at the 20 Hz control rate: a 10 Hz prediction
    inputs: str = "preview"       # the route's curvature ahead (issue 13.4)
    offset_correction: str = "off"    # "suspension": H corrected online (estimator.offset)
    height_scale: float = 1.0         # the correction's start value (a learnt one carried over)
    # the preview's curvature: the route's from half the driver's look-ahead on
    # ("anticipate"), or what a pure-pursuit driver steers on it ("pure_pursuit")
    preview_filter: str = "anticipate"

    def __post_init__(self) -> None:
        if self.variant not in ("corrected", "seed"):
            raise ParameterError(f"estimator.variant = {self.variant!r}; allowed: "
                                 "['corrected', 'seed']")
        if self.inputs not in ("hold", "extrapolate", "preview"):
            raise ParameterError(f"estimator.inputs = {self.inputs!r}; allowed: "
                                 "['hold', 'extrapolate', 'preview']")
        if self.preview_filter not in PREVIEW_FILTERS:
            raise ParameterError(f"estimator.preview_filter = {self.preview_filter!r}; "
                                 f"allowed: {list(PREVIEW_FILTERS)}")
        if self.offset_correction not in OFFSET_MODES:
            raise ParameterError(f"estimator.offset_correction = {self.offset_correction!r}; "
                                 f"allowed: {list(OFFSET_MODES)}")
        check_range("estimator.height_scale", self.height_scale, *SCALE_RANGE)
        check_range("estimator.horizon_s", self.horizon_s, 0.1, 10.0)
        check_range("estimator.predict_every", self.predict_every, 1, 100)


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (HighwayEnv style: ``reward_<name> = w_<name> x``).

    =============  =========================================================  =========
    term           per control step                                            default w
    =============  =========================================================  =========
    progress       arc length gained along the path / (v_max dt)               1.0
    tracking       -min((lateral path error / 2 m)^2, 1)                       0.5
    intent         -(|a - a_driver|^2 / 3): deviation from the driver's intent  0.2
    smoothness     -(|a - a_prev|^2 / 3): action rate                          0.05
    =============  =========================================================  =========
    """

    w_progress: float = 1.0
    w_tracking: float = 0.5
    w_intent: float = 0.2
    w_smoothness: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            check_range(f"reward.{f.name}", getattr(self, f.name), 0.0, 100.0)


@dataclass(frozen=True)
class CostConfig:
    """Safety cost from the *true* LTR (the simulated strain gauges).

    ``mode="indicator"``: cost_ltr = 1 when max(|LTR_La|, |LTR_Lo|) > ltr_limit;
    ``mode="excess"``: cost_ltr = max(0, max |LTR| - ltr_limit) / (1 - ltr_limit).
    cost_tip_up and cost_rollover are 1 at the step the event first happens, times their
    weights; cost_boom_strike and cost_left_field (a wheel at the field's edge: the episode
    ends there) likewise.
    """

    ltr_limit: float = DEFAULT_LTR_LIMIT      # the estimator's default too (one value)
    mode: str = "indicator"
    w_tip_up: float = 1.0
    w_rollover: float = 1.0
    w_boom_strike: float = 0.5
    w_left_field: float = 1.0                 # as a rollover: leaving is never an escape

    def __post_init__(self) -> None:
        check_range("cost.ltr_limit", self.ltr_limit, 0.1, 0.99)
        if self.mode not in ("indicator", "excess"):
            raise ParameterError(f"cost.mode = {self.mode!r}; allowed: ['indicator', 'excess']")
        for n in ("w_tip_up", "w_rollover", "w_boom_strike", "w_left_field"):
            check_range(f"cost.{n}", getattr(self, n), 0.0, 100.0)


@dataclass(frozen=True)
class EnvConfig:
    """Everything configurable about :class:`~rollover_gym.env.SprayerRolloverEnv`."""

    machine: MachineParams = field(default_factory=MachineParams)
    sim: SimRates = field(default_factory=SimRates)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    speed_max_kmh: float = 25.0
    lookahead_m: float = 10.0

    def __post_init__(self) -> None:
        check_range("speed_max_kmh", self.speed_max_kmh, 1.0, self.machine.speed_max_mps * 3.6)
        check_range("lookahead_m", self.lookahead_m, 1.0, 50.0)


# --------------------------------------------------------------------------------------
def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def build(cls, data: Any, path: str):
    """Build dataclass ``cls`` from a (nested) dict, naming ``path.key`` in every error."""
    if is_dataclass(data) and isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ParameterError(f"{path} must be a mapping, got {type(data).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ParameterError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(names)}")
    hints = _hints(cls)
    kw = {}
    for k, v in data.items():
        t = hints[k]
        if is_dataclass(t):
            kw[k] = build(t, v, f"{path}.{k}")
        else:
            kw[k] = _coerce(t, v, f"{path}.{k}")
    try:
        return cls(**kw)
    except ParameterError as e:
        msg = str(e)
        if msg.startswith(path):
            raise
        head, _, last = path.rpartition(".")
        # the dataclass names its own fields (e.g. "machine.track_m" or "cost.ltr_limit")
        prefix = head if msg.startswith(f"{last}.") and head else path
        raise ParameterError(f"{prefix}.{msg}") from None


def _coerce(t, v, path: str):
    if t is bool:
        if not isinstance(v, bool):
            raise ParameterError(f"{path} = {v!r} must be true or false")
        return v
    if t is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ParameterError(f"{path} = {v!r} must be an integer")
        return v
    if t is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"{path} = {v!r} must be a number")
        if not math.isfinite(float(v)):
            raise ParameterError(f"{path} = {v!r} must be finite")
        return float(v)
    if t is str:
        if not isinstance(v, str):
            raise ParameterError(f"{path} = {v!r} must be a string")
        return v
    return v


def to_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def deep_merge(base: dict, override: dict) -> dict:
    """Recursive merge: nested mappings merge key by key, everything else replaces."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_config(config: EnvConfig | dict | str | Path | None,
                base: EnvConfig | None = None) -> EnvConfig:
    """An :class:`EnvConfig` from an object, a (partial) dict or a YAML file path,
    deep-merged onto ``base`` (default: the defaults)."""
    base = base or EnvConfig()
    if config is None:
        return base
    if isinstance(config, EnvConfig):
        return config
    if isinstance(config, (str, Path)):
        p = Path(config)
        try:
            data = yaml.safe_load(read_yaml_text(p, "config file"))
        except yaml.YAMLError as e:
            raise ParameterError(f"config file {p}: invalid YAML ({e})") from None
        data = data or {}
        src = f"config[{p.name}]"
    elif isinstance(config, dict):
        data, src = config, "config"
    else:
        raise ParameterError(f"config must be an EnvConfig, a dict or a YAML path, got "
                             f"{type(config).__name__}")
    return build(EnvConfig, deep_merge(to_dict(base), data), src)


__all__ = ["EnvConfig", "EstimatorConfig", "RewardConfig", "CostConfig", "SimRates",
           "SensorConfig", "SensorChannel", "load_config", "deep_merge", "build"]
