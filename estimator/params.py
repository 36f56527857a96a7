"""Vehicle parameters of the estimator and their maps over the implement position.

Seed §2.2 / §3.1: the CoG height ``H`` and the rear half-wheelbase ``L_r`` are functions of
the implement-cylinder output x, one map per load level, for the boom folded and unfolded
(six sets). Inertias come from the "CAD model" (the URDF, exported by the calibration),
restoring stiffness from the tilt tests, damping from "expert feedback" (a damping ratio).

The default maps are ``estimator/data/calibration.json``, written by
``rollover-gym calibrate`` (the virtual static campaign of seed §2.4.1). numpy only.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path


DEFAULT_MAPS = Path(__file__).resolve().parent / "data" / "calibration.json"
TANK_LEVELS = (0.0, 0.5, 1.0)
MAPS_VERSION = 2            # 2: + the lean maps (issue 13.1); version 1 files are refused


class ParameterFileError(ValueError):
    """A calibration file is missing, malformed or incomplete (message names file, field)."""


@dataclass(frozen=True)
class VehicleParams:
    """Parameters of the seed's yaw, roll and pitch models (SI units)."""

    m: float      # mass incl. implement and liquid [kg]
    H: float      # CoG height above the roll / pitch centre (ground) [m]
    L_f: float    # CoG to front axle [m]
    L_r: float    # CoG to rear axle [m]
    T_l: float    # CoG to left wheels [m]
    T_r: float    # CoG to right wheels [m]
    I_x: float    # roll inertia about the CoG [kg m^2]
    I_y: float    # pitch inertia [kg m^2]
    I_z: float    # yaw inertia [kg m^2]
    k_r: float    # roll restoring stiffness [N m/rad]
    b_r: float    # roll restoring damping [N m s/rad]
    k_p: float    # pitch restoring stiffness [N m/rad]
    b_p: float    # pitch restoring damping [N m s/rad]
    # the body's roll on its tyres / on tyres + suspension per unit LTR_La [rad]: removed
    # from the IMU roll to leave the terrain's bank (k_r already holds this compliance)
    lean_tyre: float = 0.0
    lean_body: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _MAY_BE_ZERO:
                if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ValueError(f"VehicleParams.{f.name} = {v!r} must be a finite "
                                     "number >= 0")
            elif not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"VehicleParams.{f.name} = {v!r} must be a finite number > 0")

    @classmethod
    def _trusted(cls, values: dict[str, float]) -> "VehicleParams":
        """Build without re-validating (values from a validated map, on the hot path);
        still refuses non-finite or non-positive values cheaply."""
        if not all((v > 0 or (k in _MAY_BE_ZERO and v == 0)) and v < math.inf
                   for k, v in values.items()):
            return cls(**values)           # let the validating constructor name the field
        obj = cls.__new__(cls)
        for k, v in values.items():
            object.__setattr__(obj, k, v)
        return obj

    def scaled(self, **factors: float) -> "VehicleParams":
        """A copy with some fields multiplied (sensitivity studies): scaled(H=1.1)."""
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})

    def with_height(self, H_m: float) -> "VehicleParams":
        """A copy with another CoG height (the online correction's hot path, once per
        update: no re-validation of the other fields)."""
        if not (H_m > 0 and math.isfinite(H_m)):
            raise ValueError(f"VehicleParams.H = {H_m!r} must be a finite number > 0")
        obj = self.__class__.__new__(self.__class__)
        obj.__dict__.update(self.__dict__)
        object.__setattr__(obj, "H", H_m)
        return obj

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


_MAY_BE_ZERO = ("lean_tyre", "lean_body")
# the order of ParamMaps._eval's values (the fields of VehicleParams)
_EVAL_KEYS = ("m", "H", "L_r", "L_f", "T_l", "T_r", "I_x", "I_y", "I_z", "k_r", "k_p",
              "lean_tyre", "lean_body", "b_r", "b_p")
_CONFIG_KEYS = ("tank_fill", "boom_folded", "m", "T_l", "T_r", "wheelbase_m", "x_range",
                "H_poly", "L_r_poly", "I_x_poly", "I_y_poly", "I_z_poly", "k_r_poly",
                "k_p_poly", "lean_tyre_poly", "lean_body_poly", "damping_ratio")


class ParamMaps:
    """The six calibrated configurations; evaluates :class:`VehicleParams` at (fill, x)."""

    def __init__(self, data: dict, source: str = "<dict>"):
        self.source = source
        version = data.get("version") if isinstance(data, dict) else None
        if version != MAPS_VERSION:
            raise ParameterFileError(
                f"{source}: field 'version' = {version!r}, this estimator reads version "
                f"{MAPS_VERSION} (version 2 added the lean maps); re-run `rollover-gym "
                "calibrate --out FILE`")
        try:
            configs = data["configurations"]
        except (KeyError, TypeError):
            raise ParameterFileError(f"{source}: missing field 'configurations'") from None
        self._by_fold: dict[bool, list[dict]] = {True: [], False: []}
        for i, c in enumerate(configs):
            for k in _CONFIG_KEYS:
                if k not in c:
                    raise ParameterFileError(f"{source}: configurations[{i}] lacks field {k!r}")
            self._by_fold[bool(c["boom_folded"])].append(c)
        for folded, lst in self._by_fold.items():
            fills = sorted(c["tank_fill"] for c in lst)
            if fills != list(TANK_LEVELS):
                raise ParameterFileError(
                    f"{source}: boom_folded={folded} needs tank_fill levels {list(TANK_LEVELS)},"
                    f" found {fills}")
            lst.sort(key=lambda c: c["tank_fill"])
        # each configuration's polynomials as (name, coefficients), found once
        self._polys = {id(c): tuple((k[:-5], tuple(c[k])) for k in c if k.endswith("_poly"))
                       for lst in self._by_fold.values() for c in lst}
        self.data = data
        self._last_key: tuple | None = None
        self._last_params: VehicleParams | None = None

    @classmethod
    def load(cls, path: str | Path | None = None) -> "ParamMaps":
        path = Path(path) if path is not None else DEFAULT_MAPS
        try:
            data = json.loads(path.read_text())
        except OSError as e:
            raise ParameterFileError(f"{path}: cannot read ({e.strerror})") from None
        except json.JSONDecodeError as e:
            raise ParameterFileError(f"{path}: not valid JSON ({e.msg}, line {e.lineno})") from None
        return cls(data, str(path))

    def _eval(self, c: dict, x: float) -> tuple[float, ...]:
        """The configuration's parameters at cylinder output x, in :data:`_EVAL_KEYS` order."""
        lo, hi = c["x_range"]
        xc = min(max(x, lo), hi)            # outside the calibrated range: hold the edge
        ev = {name: _horner(coef, xc) for name, coef in self._polys[id(c)]}
        H, L_r = ev["H"], ev["L_r"]
        k_r, k_p = ev["k_r"], ev["k_p"]
        zeta, m = c["damping_ratio"], c["m"]
        # damping from a damping ratio of the roll / pitch pendulum: b = 2 zeta H sqrt(k m)
        return (m, H, L_r, c["wheelbase_m"] - L_r, c["T_l"], c["T_r"], ev["I_x"], ev["I_y"],
                ev["I_z"], k_r, k_p, max(0.0, ev["lean_tyre"]), max(0.0, ev["lean_body"]),
                2 * zeta * H * math.sqrt(k_r * m), 2 * zeta * H * math.sqrt(k_p * m))

    def at(self, tank_fill: float, boom_folded: bool, cylinder_x_m: float) -> VehicleParams:
        """Parameters at a tank level (linear between the three levels) and cylinder output."""
        key = (tank_fill, bool(boom_folded), cylinder_x_m)
        if key == self._last_key:
            return self._last_params
        self._last_params = self._at(tank_fill, boom_folded, cylinder_x_m)
        self._last_key = key
        return self._last_params

    def _at(self, tank_fill: float, boom_folded: bool, cylinder_x_m: float) -> VehicleParams:
        if not (0.0 <= tank_fill <= 1.0):
            raise ValueError(f"tank_fill = {tank_fill!r} is outside the allowed range [0, 1]")
        lst = self._by_fold[bool(boom_folded)]
        j = 0 if tank_fill <= 0.5 else 1
        f0, f1 = lst[j]["tank_fill"], lst[j + 1]["tank_fill"]
        w = (tank_fill - f0) / (f1 - f0)
        # at a tank level one side's weight is 0: (1 - 0) a + 0 b = a and 0 a + 1 b = b,
        # bit for bit, so that side is not evaluated
        if w == 0.0 or w == 1.0:
            c = lst[j] if w == 0.0 else lst[j + 1]
            return VehicleParams._trusted(dict(zip(_EVAL_KEYS, self._eval(c, cylinder_x_m))))
        a, b = self._eval(lst[j], cylinder_x_m), self._eval(lst[j + 1], cylinder_x_m)
        return VehicleParams._trusted({k: (1 - w) * va + w * vb
                                       for k, va, vb in zip(_EVAL_KEYS, a, b)})

    def x_range(self, boom_folded: bool) -> tuple[float, float]:
        lo, hi = self._by_fold[bool(boom_folded)][0]["x_range"]
        return float(lo), float(hi)


def _horner(coef, x: float) -> float:
    """Polynomial (highest power first, numpy.polyfit order) at x, in plain floats."""
    y = 0.0
    for c in coef:
        y = y * x + c
    return float(y)
