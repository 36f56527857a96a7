"""Calibrated scenarios: YAML files shipped in the package, validated on load (DESIGN §6).

Python API: :func:`list_scenarios` (optionally one suite) and :func:`load` (a name or a
YAML path). Suites: ``static`` (tilt tests, seed §2.4.1), ``campaign`` (the seed's dynamic
test design §2.4.2), ``accident`` (situations where the driver alone tips up or rolls
over), ``smoke`` (short, for tests).

Schema (every key is checked; unknown keys, wrong types and impossible values raise
:class:`ScenarioError` naming the file and the field)::

    name: str                    # unique, = file stem
    suite: static | campaign | accident | smoke
    description: str
    seed_design: str             # which part of the seed's test design it implements
    danger: str                  # accident only: why it is dangerous
    mechanism: [str]             # accident only: lateral | longitudinal | boom_height |
                                 #   slosh | slope | bump | speed
    configuration: {tank_fill: 0..1, boom_folded: bool, boom_height_m: 0.5..3.15}
    terrain: {kind, surface, slope_pct, cross_slope_pct, bump_amplitude_m,
              bump_wavelength_m, size_m, seed,            # rollover_gym.terrain.TerrainConfig
              features: [{kind: bump|ridge|ditch|kerb, x_m, y_m, height_m, width_m,
                          heading_deg, length_m}       # optional (sim.features)
                         | {kind: incline, x_m, y_m, grade_pct, width_m, heading_deg}],
              patches: [{surface, x_m, y_m, length_m, width_m, heading_deg}]}
                                 # optional: strips of another surface (sim.patches)
    start: {x_m, y_m, heading_deg}
    path: [{straight: L_m} | {arc: {radius_m, angle_deg}} | {uturn: {radius_m, direction}}]
    speed_kmh: float | [{s_m: float, speed_kmh: float}, ...]   # by arc length, stepwise
    boom: {schedule: [{t_s | s_m, height_m}, ...]} | {cycle: {low_m, high_m, period_s}}
                                 # optional; a schedule by time (t_s) or by path position
                                 #   (s_m, arc length: a slower machine raises it where a
                                 #   faster one did), the same key in every point
    noise: bool                  # sensor noise on/off
    sensor_faults: [{kind, channels, start_s, duration_s, value}]   # optional, what the
                                 #   estimator is fed (rollover_gym.sim.faults.SensorFault)
    disturbances: [{kind: steer_offset | lateral_force, value, start_s, duration_s}
                   | {kind, value, s_m, length_m}]   # optional, by time or path position
                                 #   (rollover_gym.sim.disturbances.Disturbance)
    duration_s: float            # time limit (truncation), at least TIME_LIMIT_SLACK x the
                                 #   driver's time to the end of the path (Scenario.time_limit_s)
    seed: int
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .route import Path as RoutePath
from .route import Segment
from ..params import MachineParams, ParameterError, read_yaml_text
from ..sim.terrain import TerrainConfig

TIME_LIMIT_SLACK = 2.0      # a preventer may take twice the driver's time to the end
SUITES = ("static", "campaign", "accident", "smoke", "train")   # train: generated, not shipped
MECHANISMS = ("lateral", "longitudinal", "boom_height", "slosh", "slope", "bump", "speed")
DATA_DIR = Path(__file__).resolve().parent / "data"


class ScenarioError(ValueError):
    """A scenario is unknown or malformed; the message names the file and the field."""


@dataclass(frozen=True)
class Scenario:
    name: str
    suite: str
    description: str
    seed_design: str
    tank_fill: float
    boom_folded: bool
    boom_height_m: float
    terrain: TerrainConfig
    x_m: float
    y_m: float
    heading_rad: float
    segments: tuple
    speed_points: tuple            # ((s_m, speed_mps), ...) stepwise by arc length
    boom_schedule: tuple           # ((t_s or s_m, height_m), ...) piecewise linear, or ()
    boom_cycle: tuple              # (low, high, period) or ()
    noise: bool
    duration_s: float
    seed: int
    danger: str = ""
    mechanism: tuple = ()
    source: str = ""
    sensor_faults: tuple = ()      # SensorFault schedule (issue 13)
    boom_by: str = "time"          # the schedule's abscissa: "time" (t_s) or "position" (s_m)
    disturbances: tuple = ()       # Disturbance schedule (issue 16.5, sim.disturbances)
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    def route(self) -> RoutePath:
        return RoutePath(list(self.segments), x0=self.x_m, y0=self.y_m,
                         heading0=self.heading_rad)

    def driver_time_s(self) -> float:
        """Time [s] to the end of the path at the driver's speed intent, integral of
        ds / v(s) (inf where the intent is to stand still)."""
        length = self.route().length_m
        s = np.linspace(0.0, length, 2001)
        v = np.asarray(self.speed_at(s), dtype=float)
        if length <= 0 or np.any(v <= 0.0):
            return math.inf
        return float(np.sum(0.5 * (1 / v[1:] + 1 / v[:-1]) * np.diff(s)))

    def time_limit_s(self) -> float:
        """The env's truncation time: ``duration_s``, or :data:`TIME_LIMIT_SLACK` times the
        driver's time to the end if longer, so that a preventer which slows down is not
        cut short (issue 18: 14.1 s of 15 s left no room)."""
        t = self.driver_time_s()
        return max(self.duration_s, TIME_LIMIT_SLACK * t) if math.isfinite(t) else self.duration_s

    def speed_at(self, s_m):
        """Driver's speed intent [m/s] at arc length(s) s (stepwise: the value of the last
        point at or before s; before the first point, the first value). Scalar in, float
        out; array in, array out."""
        starts = [p[0] for p in self.speed_points]
        if np.ndim(s_m) == 0:       # the env's per-step call: bisect_right = searchsorted's
            i = bisect.bisect_right(starts, float(s_m)) - 1          # side="right" on floats
            return float(self.speed_points[min(max(i, 0), len(starts) - 1)][1])
        values = np.array([p[1] for p in self.speed_points])
        return values[np.clip(np.searchsorted(starts, s_m, side="right") - 1, 0, len(values) - 1)]

    def boom_at(self, t_s: float, s_m: float = 0.0) -> float:
        """Driver's boom height command [m] at time t [s] and path position s [m] (arc
        length; what a schedule by position reads)."""
        if self.boom_cycle:
            lo, hi, period = self.boom_cycle
            ph = (t_s % period) / period
            return lo + (hi - lo) * (2 * ph if ph < 0.5 else 2 - 2 * ph)
        if self.boom_schedule:
            ts = [p[0] for p in self.boom_schedule]
            hs = [p[1] for p in self.boom_schedule]
            return float(np.interp(s_m if self.boom_by == "position" else t_s, ts, hs))
        return self.boom_height_m


# --------------------------------------------------------------------------------------
_TOP_KEYS = {"name", "suite", "description", "seed_design", "danger", "mechanism",
             "configuration", "terrain", "start", "path", "speed_kmh", "boom", "noise",
             "sensor_faults", "disturbances", "duration_s", "seed"}
_REQUIRED = {"name", "suite", "description", "configuration", "terrain", "path", "speed_kmh",
             "duration_s"}


def _err(src: str, fieldname: str, msg: str) -> ScenarioError:
    return ScenarioError(f"{src}: {fieldname}: {msg}")


def _num(src, name, v, lo=None, hi=None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise _err(src, name, f"{v!r} must be a finite number")
    v = float(v)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise _err(src, name, f"{v:g} is outside the allowed range [{lo}, {hi}]")
    return v


def _keys(src, name, d, allowed, required=()):
    if not isinstance(d, dict):
        raise _err(src, name, f"must be a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise _err(src, name, f"unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(set(required) - set(d))
    if missing:
        raise _err(src, name, f"missing key(s) {missing}")


def parse(data: Any, src: str) -> Scenario:
    """Validate a scenario mapping (from YAML) and build a :class:`Scenario`."""
    _keys(src, "<top>", data, _TOP_KEYS, _REQUIRED)
    mp = MachineParams()
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise _err(src, "name", "must be a non-empty string")
    suite = data["suite"]
    if suite not in SUITES:
        raise _err(src, "suite", f"{suite!r} is unknown; allowed: {list(SUITES)}")
    for k in ("description", "seed_design", "danger"):
        if k in data and not isinstance(data[k], str):
            raise _err(src, k, "must be a string")
    mech = data.get("mechanism", [])
    if not isinstance(mech, list) or any(m not in MECHANISMS for m in mech):
        raise _err(src, "mechanism", f"{mech!r}: a list of {list(MECHANISMS)}")
    if suite == "accident" and (not data.get("danger") or not mech):
        raise _err(src, "danger/mechanism", "an accident scenario must say why it is "
                                            "dangerous and by which mechanism")
    conf = data["configuration"]
    _keys(src, "configuration", conf, {"tank_fill", "boom_folded", "boom_height_m"},
          {"tank_fill", "boom_folded", "boom_height_m"})
    fill = _num(src, "configuration.tank_fill", conf["tank_fill"], 0.0, 1.0)
    if not isinstance(conf["boom_folded"], bool):
        raise _err(src, "configuration.boom_folded", "must be true or false")
    h0 = _num(src, "configuration.boom_height_m", conf["boom_height_m"], mp.boom_height_min_m,
              mp.boom_height_max_m)
    terr = data["terrain"]
    tnames = set(TerrainConfig.__dataclass_fields__)
    _keys(src, "terrain", terr, tnames)
    try:
        terrain = TerrainConfig(**terr)
    except (ParameterError, TypeError) as e:
        raise _err(src, "terrain", str(e)) from None
    start = data.get("start", {})
    _keys(src, "start", start, {"x_m", "y_m", "heading_deg"})
    x0 = _num(src, "start.x_m", start.get("x_m", 0.0))
    y0 = _num(src, "start.y_m", start.get("y_m", 0.0))
    hd = math.radians(_num(src, "start.heading_deg", start.get("heading_deg", 0.0), -360, 360))
    segs = _segments(src, data["path"])
    speed = _speed(src, data["speed_kmh"], mp)
    sched, cycle, boom_by = _boom(src, data.get("boom"), mp)
    noise = data.get("noise", True)
    if not isinstance(noise, bool):
        raise _err(src, "noise", "must be true or false")
    dur = _num(src, "duration_s", data["duration_s"], 1.0, 3600.0)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _err(src, "seed", f"{seed!r} must be an integer >= 0")
    sc = Scenario(name, suite, data["description"], data.get("seed_design", ""), fill,
                  conf["boom_folded"], h0, terrain, x0, y0, hd, segs, speed, sched, cycle,
                  noise, dur, seed, data.get("danger", ""), tuple(mech), src,
                  _faults(src, data.get("sensor_faults", [])), boom_by,
                  _disturbances(src, data.get("disturbances", [])), data)
    _check_path_on_terrain(src, sc)
    return sc


def _faults(src, faults) -> tuple:
    from ..sim.faults import SensorFault
    return _schedule(src, "sensor_faults", faults, SensorFault.from_dict)


def _disturbances(src, items) -> tuple:
    from ..sim.disturbances import Disturbance
    return _schedule(src, "disturbances", items, Disturbance.from_dict)


def _schedule(src, key: str, items, from_dict) -> tuple:
    """A list of mappings -> a tuple of ``from_dict`` objects, errors naming key[i]."""
    if not isinstance(items, list):
        raise _err(src, key, f"must be a list of {key.replace('_', ' ')}")
    out = []
    for i, f in enumerate(items):
        try:
            out.append(from_dict(f, f"{key}[{i}]"))
        except (ParameterError, TypeError) as e:
            raise _err(src, f"{key}[{i}]", str(e)) from None
    return tuple(out)


def _segments(src, path) -> tuple:
    if not isinstance(path, list) or not path:
        raise _err(src, "path", "must be a non-empty list of segments")
    out = []
    for i, seg in enumerate(path):
        where = f"path[{i}]"
        if not isinstance(seg, dict) or len(seg) != 1:
            raise _err(src, where, "each segment is one of {straight: L}, {arc: {...}}, "
                                   "{uturn: {...}}")
        (kind, val), = seg.items()
        try:
            if kind == "straight":
                out.append(Segment("straight", length_m=_num(src, f"{where}.straight", val,
                                                             0.1, 5000)))
            elif kind == "arc":
                _keys(src, f"{where}.arc", val, {"radius_m", "angle_deg"},
                      {"radius_m", "angle_deg"})
                out.append(Segment("arc", radius_m=_num(src, f"{where}.arc.radius_m",
                                                        val["radius_m"], 2.0, 5000),
                                   angle_deg=_num(src, f"{where}.arc.angle_deg",
                                                  val["angle_deg"], -720, 720)))
            elif kind == "uturn":
                _keys(src, f"{where}.uturn", val, {"radius_m", "direction"},
                      {"radius_m", "direction"})
                if val["direction"] not in ("left", "right"):
                    raise _err(src, f"{where}.uturn.direction", "must be 'left' or 'right'")
                ang = 180.0 if val["direction"] == "left" else -180.0
                out.append(Segment("arc", radius_m=_num(src, f"{where}.uturn.radius_m",
                                                        val["radius_m"], 2.0, 5000),
                                   angle_deg=ang))
            else:
                raise _err(src, where, f"unknown segment kind {kind!r}; allowed: "
                                       "['straight', 'arc', 'uturn']")
        except ParameterError as e:
            raise _err(src, where, str(e)) from None
    mp = MachineParams()
    r_min = mp.wheelbase_m / math.tan(mp.steer_max_rad)
    for i, s in enumerate(out):
        if s.kind == "arc" and s.radius_m < r_min:
            raise _err(src, f"path[{i}]", f"radius {s.radius_m:g} m is below the machine's "
                                         f"turning radius {r_min:.2f} m (impossible path)")
    return tuple(out)


def _speed(src, sp, mp: MachineParams) -> tuple:
    vmax = mp.speed_max_mps * 3.6
    if isinstance(sp, (int, float)) and not isinstance(sp, bool):
        return ((0.0, _num(src, "speed_kmh", sp, 0.0, vmax) / 3.6),)
    if not isinstance(sp, list) or not sp:
        raise _err(src, "speed_kmh", "a number or a list of {s_m, speed_kmh}")
    pts = []
    for i, p in enumerate(sp):
        _keys(src, f"speed_kmh[{i}]", p, {"s_m", "speed_kmh"}, {"s_m", "speed_kmh"})
        pts.append((_num(src, f"speed_kmh[{i}].s_m", p["s_m"], 0.0),
                    _num(src, f"speed_kmh[{i}].speed_kmh", p["speed_kmh"], 0.0, vmax) / 3.6))
    if pts[0][0] != 0.0 or any(b[0] <= a[0] for a, b in zip(pts, pts[1:])):
        raise _err(src, "speed_kmh", "s_m must start at 0 and increase")
    return tuple(pts)


def _boom(src, b, mp: MachineParams) -> tuple[tuple, tuple, str]:
    if b is None:
        return (), (), "time"
    _keys(src, "boom", b, {"schedule", "cycle"})
    if len(b) != 1:
        raise _err(src, "boom", "give either schedule or cycle")
    lo_h, hi_h = mp.boom_height_min_m, mp.boom_height_max_m
    if "cycle" in b:
        c = b["cycle"]
        _keys(src, "boom.cycle", c, {"low_m", "high_m", "period_s"}, {"low_m", "high_m", "period_s"})
        return (), (_num(src, "boom.cycle.low_m", c["low_m"], lo_h, hi_h),
                    _num(src, "boom.cycle.high_m", c["high_m"], lo_h, hi_h),
                    _num(src, "boom.cycle.period_s", c["period_s"], 1.0, 600.0)), "time"
    pts = []
    if not isinstance(b["schedule"], list) or not b["schedule"]:
        raise _err(src, "boom.schedule", f"must be a non-empty list of {{t_s, height_m}} or "
                                         f"{{s_m, height_m}} points, got {b['schedule']!r}")
    first = b["schedule"][0]
    key = "s_m" if isinstance(first, dict) and "s_m" in first else "t_s"
    for i, p in enumerate(b["schedule"]):
        if isinstance(p, dict) and ({"t_s", "s_m"} & set(p)) - {key}:
            raise _err(src, f"boom.schedule[{i}]", "mixes t_s and s_m: a schedule is by "
                                                   "time (t_s) or by path position (s_m), "
                                                   "the same in every point")
        _keys(src, f"boom.schedule[{i}]", p, {key, "height_m"}, {key, "height_m"})
        pts.append((_num(src, f"boom.schedule[{i}].{key}", p[key], 0.0),
                    _num(src, f"boom.schedule[{i}].height_m", p["height_m"], lo_h, hi_h)))
    if any(b2[0] <= a[0] for a, b2 in zip(pts, pts[1:])):
        raise _err(src, "boom.schedule", f"{key} must increase")
    return tuple(pts), (), ("position" if key == "s_m" else "time")


def _check_path_on_terrain(src, sc: Scenario) -> None:
    if sc.terrain.kind != "field":
        return
    half = 0.5 * sc.terrain.size_m - 10.0
    xy = sc.route().xy
    if np.abs(xy).max() > half:
        raise _err(src, "path", f"leaves the field: |x|, |y| up to {np.abs(xy).max():.0f} m, "
                                f"the {sc.terrain.size_m:g} m field allows {half:.0f} m")


# --------------------------------------------------------------------------------------
def _files() -> dict[str, Path]:
    out = {}
    for suite in SUITES:
        d = DATA_DIR / suite
        if d.is_dir():
            for f in sorted(d.glob("*.yaml")):
                out[f.stem] = f
    return out


def is_generated_suite(suite: str) -> bool:
    """``generated:accident:N:S`` (:mod:`.generate`)."""
    return isinstance(suite, str) and suite.startswith("generated:")


def list_scenarios(suite: str | None = None) -> list[str]:
    """Names of the shipped scenarios (all, or one suite), or of a generated suite
    ``generated:accident:N:S`` (:mod:`.generate`)."""
    if suite is not None and is_generated_suite(suite):
        from .generate import suite_names
        try:
            names = suite_names(suite)
        except ValueError as e:
            raise ScenarioError(str(e)) from None
        if names is None:
            raise ScenarioError(f"suite {suite!r}: a generated suite is "
                                "'generated:accident:N:S' (N scenarios of generator seed S)")
        return names
    if suite is not None and suite not in SUITES:
        raise ScenarioError(f"suite {suite!r} is unknown; allowed: {list(SUITES)}")
    files = _files()
    if suite is None:
        return sorted(files)
    return sorted(n for n, f in files.items() if f.parent.name == suite)


def load_file(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        data = yaml.safe_load(read_yaml_text(p, "scenario file"))
    except ParameterError as e:
        raise ScenarioError(str(e)) from None
    except yaml.YAMLError as e:
        raise ScenarioError(f"{p}: invalid YAML ({e})") from None
    sc = parse(data, str(p))
    if p.parent.parent == DATA_DIR and (sc.name != p.stem or sc.suite != p.parent.name):
        raise ScenarioError(f"{p}: name/suite must match the file ({p.parent.name}/{p.stem})")
    return sc


def load(name_or_path: str | Path | Scenario) -> Scenario:
    """A scenario by name (shipped) or by YAML path."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    s = str(name_or_path)
    if s.endswith((".yaml", ".yml")) or Path(s).is_file():
        return load_file(s)
    files = _files()
    if s not in files:
        from .generate import generated
        sc = generated(s)
        if sc is not None:
            return sc
        raise ScenarioError(f"unknown scenario {s!r}; available: {sorted(files)} or a "
                            "generated name gen_acc_s<S>_<i>")
    return load_file(files[s])
