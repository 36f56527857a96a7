"""Generated accident scenarios: an unseen, held-out distribution (issue 16.3).

``generated:accident:N:S`` (a suite name the bench and :func:`~rollover_gym.scenarios.
list_scenarios` accept) is the N scenarios ``gen_acc_s<S>_<i>``, i = 0..N-1, each drawn
from ``numpy.random.default_rng([GENERATOR_TAG, S, i])``: a name is its own recipe, so
:func:`~rollover_gym.scenarios.load` rebuilds it anywhere (workers, Ray, a later run)
bit for bit, and no file is needed (``rollover-gym scenarios generate`` writes them out
for reading).

Seven families, drawn with equal probability; the danger drawn directly (a lateral
acceleration v^2 / R, a slope), so that the driver alone tips up in a good share of them:

| family | terrain | path | danger (speed, then R = v² / a_lat) |
|---|---|---|---|
| road_bend | asphalt plane, cross-slope ±6 % | lead-in, arc 45-120° | 20-25 km/h, a_lat 6-9 m/s² |
| roundabout | asphalt plane, ±3 % | entry 30°, 240-300° around, exit | 18-25 km/h, a_lat 5-7.5 m/s² |
| lane_change | asphalt plane | double lane change (4 arcs of 15-30°) | 22-25 km/h, a_lat 5.5-8.5 m/s² |
| slope_into_side_slope | field, grade 25-35 % | a 90° turn: the fall line becomes a side slope | 12-18 km/h, a_lat 2.5-4.5 m/s² |
| side_slope_bumps | field, cross 20-30 %, bumps 12-20 cm | straight, then a gentle arc | 11-15 km/h |
| low_friction_slope | wet-grass field (μ 0.3), cross 20-30 % | a U-turn | 12-16 km/h, a_lat 2-3.5 m/s² |
| boom_moves_mid_turn | dry-grass field, cross 18-28 % | a U-turn, boom raised to 2.6-3.15 m in it | 12-18 km/h, a_lat 3.5-5.5 m/s² |

R is kept within 6-40 m (the machine turns at 5.14 m). 30 % of them (every family alike, on
their own random stream) add a disturbance where the danger begins: a steering pull of
0.04-0.10 rad or a lateral gust of 3-8 kN, by path position (``sim.disturbances``); 30 %
of the field ones, on another stream, a terrain feature where the lead-in ends: a wet strip
across the path (``sim.patches``), a change of slope (an incline of ±5-15 %) or a single
bump under one side (``sim.features``). Tank 70-100 %; boom folded at 2.2-3.15 m on the
road families, unfolded at 1.5-3 m on the field ones.

Disjointness: the training distribution (``train/distribution.py``) draws its field
terrains from seeds 1000-1003 and names ``train_<draw>``; the shipped suites use terrain
seeds < 100. Generated scenarios use terrain seeds 2000 + (S * 7919 + i) mod 1000 and their own
names and families; :data:`HELD_OUT_SEED_MIN` is the smallest generator seed for
evaluation (tuning and training never use a generated seed at or above it: ``tune-mpc``
runs the shipped suites; a user who tunes on ``generated:accident:N:S`` should take S
below it, tested).
"""

from __future__ import annotations

import functools
import re

import numpy as np

GENERATOR_TAG = 16_003             # separates this generator's streams from any other rng
HELD_OUT_SEED_MIN = 1000           # evaluation seeds: >= this; tuning: below it
FAMILIES = ("road_bend", "roundabout", "lane_change", "slope_into_side_slope",
            "side_slope_bumps", "low_friction_slope", "boom_moves_mid_turn")
NAME_RE = re.compile(r"^gen_acc_s(\d+)_(\d+)$")
SUITE_RE = re.compile(r"^generated:accident:(\d+):(\d+)$")
MAX_N = 10_000


def suite_names(suite: str) -> list[str] | None:
    """The names of ``generated:accident:N:S`` (None if ``suite`` is not of that form)."""
    m = SUITE_RE.match(suite)
    if m is None:
        return None
    n, seed = int(m.group(1)), int(m.group(2))
    if not 1 <= n <= MAX_N:
        raise ValueError(f"suite {suite!r}: N = {n} must be in [1, {MAX_N}]")
    return [scenario_name(seed, i) for i in range(n)]


def scenario_name(seed: int, index: int) -> str:
    return f"gen_acc_s{int(seed)}_{int(index):03d}"


MIN_RADIUS_M = 6.0          # above the machine's 5.14 m turning radius
MAX_RADIUS_M = 40.0


def _speed_and_radius(rng, speed_kmh: tuple, a_lat_mps2: tuple) -> tuple[float, float]:
    """The danger drawn directly: a speed, then the bend radius giving a lateral
    acceleration v^2 / R in ``a_lat_mps2`` (R within [6, 40] m)."""
    v = float(rng.uniform(*speed_kmh))
    r = (v / 3.6) ** 2 / float(rng.uniform(*a_lat_mps2))
    return v, float(np.clip(r, MIN_RADIUS_M, MAX_RADIUS_M))


def _field(rng, surface: str, slope: float = 0.0, cross: float = 0.0, bumps: float = 0.02,
           seed: int = 2000) -> dict:
    return {"kind": "field", "surface": surface, "size_m": 200.0, "seed": seed,
            "slope_pct": slope, "cross_slope_pct": cross, "bump_amplitude_m": bumps,
            "bump_wavelength_m": float(rng.uniform(5.0, 9.0))}


def _road(rng, cross_max: float = 6.0) -> dict:
    return {"kind": "plane", "surface": "asphalt",
            "cross_slope_pct": float(rng.uniform(-cross_max, cross_max))}


def _family(rng, fam: str, sign: float, terrain_seed: int) -> dict:
    """Terrain, path, speed, configuration, danger and mechanism of one family draw."""
    if fam in ("road_bend", "roundabout", "lane_change"):
        return _road_family(rng, fam, sign)
    return _field_family(rng, fam, sign, terrain_seed)


def _road_family(rng, fam: str, sign: float) -> dict:
    if fam == "road_bend":
        v, r = _speed_and_radius(rng, (20.0, 25.0), (6.0, 9.0))
        return dict(terrain=_road(rng), speed=v,
                    path=[{"straight": 40.0}, {"arc": {"radius_m": r, "angle_deg":
                                                       sign * float(rng.uniform(45, 120))}},
                          {"straight": 20.0}], folded=True,
                    danger="a road bend taken too fast with a high load", mech=["lateral", "speed"])
    if fam == "roundabout":
        v, r = _speed_and_radius(rng, (18.0, 25.0), (5.0, 7.5))
        around = float(rng.uniform(240.0, 300.0))
        return dict(terrain=_road(rng, 3.0), speed=v,
                    path=[{"straight": 35.0}, {"arc": {"radius_m": r, "angle_deg": -30.0}},
                          {"arc": {"radius_m": r, "angle_deg": around}},
                          {"arc": {"radius_m": r, "angle_deg": -30.0}}, {"straight": 15.0}],
                    folded=True, danger="a roundabout: a long turn, then the opposite one",
                    mech=["lateral", "slosh"])
    if fam == "lane_change":
        v, r = _speed_and_radius(rng, (22.0, 25.0), (5.5, 8.5))
        a = float(rng.uniform(15.0, 30.0))
        return dict(terrain=_road(rng), speed=v,
                    path=[{"straight": 45.0}] + [{"arc": {"radius_m": r, "angle_deg": sign * d}}
                                                 for d in (a, -a, -a, a)] + [{"straight": 20.0}],
                    folded=True, danger="an evasive double lane change at road speed",
                    mech=["lateral", "slosh", "speed"])
    raise ValueError(f"not a road family: {fam!r}")


def _field_family(rng, fam: str, sign: float, terrain_seed: int) -> dict:
    left = "left" if sign > 0 else "right"
    if fam == "slope_into_side_slope":
        v, r = _speed_and_radius(rng, (12.0, 18.0), (2.5, 4.5))
        return dict(terrain=_field(rng, "natural_soil", slope=float(rng.uniform(25.0, 35.0)),
                                   seed=terrain_seed),
                    speed=v,
                    path=[{"straight": 25.0}, {"arc": {"radius_m": r, "angle_deg": sign * 90.0}},
                          {"straight": 30.0}], folded=False,
                    danger="driving up the fall line, then turning across it",
                    mech=["lateral", "slope"])
    if fam == "side_slope_bumps":
        return dict(terrain=_field(rng, "natural_soil", cross=sign * float(rng.uniform(20.0, 30.0)),
                                   bumps=float(rng.uniform(0.12, 0.20)), seed=terrain_seed),
                    speed=float(rng.uniform(11.0, 15.0)),
                    path=[{"straight": 40.0}, {"arc": {"radius_m": 40.0, "angle_deg":
                                                       -sign * float(rng.uniform(10, 30))}}],
                    folded=False, danger="a side slope with bumps under the wheels",
                    mech=["lateral", "slope", "bump"])
    if fam == "low_friction_slope":
        v, r = _speed_and_radius(rng, (12.0, 16.0), (2.0, 3.5))
        return dict(terrain=_field(rng, "wet_grass", cross=sign * float(rng.uniform(20.0, 30.0)),
                                   seed=terrain_seed),
                    speed=v,
                    path=[{"straight": 25.0}, {"uturn": {"radius_m": r, "direction": left}},
                          {"straight": 15.0}], folded=False,
                    danger="a U-turn on a wet-grass slope: it slides before it tips",
                    mech=["lateral", "slope"])
    v, r = _speed_and_radius(rng, (12.0, 18.0), (3.5, 5.5))  # boom_moves_mid_turn
    return dict(terrain=_field(rng, "dry_grass", cross=sign * float(rng.uniform(18.0, 28.0)),
                               seed=terrain_seed),
                speed=v,
                path=[{"straight": 25.0}, {"uturn": {"radius_m": r, "direction": left}},
                      {"straight": 15.0}], folded=False, boom_raise=True,
                danger="the boom raised in the middle of a headland turn",
                mech=["lateral", "boom_height"])


# The start must be a place the machine stands at: its static |LTR_La| at rest on the
# ground plane under its wheels at most this (the MPC's constraint at rest was 0.65 = the
# cost limit 0.8 - its margin 0.15 when this was chosen, 0.70 since decision 69; a start
# beyond it makes the accident one about the start, not the danger ahead). Measured (2026-12-21): gen_acc_s101_008, 29 % with 18 cm
# bumps, 0.76 by this model: the machine rolled over in its settle and the simulation
# diverged; gen_acc_s1000_007 0.74: every preventer tipped up there. The next largest of
# the 50 held-out (seed 1000) 0.52, of the 20 tuning (seed 7) 0.55.
START_LTR_MAX = 0.6
START_ATTEMPTS = 20


def scenario_dict(seed: int, index: int) -> dict:
    """The YAML mapping of ``gen_acc_s<seed>_<index>`` (validated by ``parse``): the first
    draw whose start the machine stands at (:data:`START_LTR_MAX`); the first draw's
    stream is ``[GENERATOR_TAG, seed, index]``, a redraw k's ``[..., k]``."""
    return _standing_draw(seed, index)[0]


def _standing_draw(seed: int, index: int):
    """(mapping, parsed Scenario) of :func:`scenario_dict` (parsed once: the start check
    and :func:`generated` share it)."""
    from . import parse
    for attempt in range(START_ATTEMPTS):
        key = [GENERATOR_TAG, int(seed), int(index)] + ([attempt] if attempt else [])
        d = _draw(np.random.default_rng(key), int(seed), int(index))
        sc = parse(d, f"<generated {d['name']}>")
        if _start_ltr(sc) <= START_LTR_MAX:
            return d, sc
    raise RuntimeError(f"{scenario_name(seed, index)}: no start the machine stands at in "
                       f"{START_ATTEMPTS} draws")


def start_ltr_at_rest(d: dict) -> float:
    """|LTR_La| of the machine at rest at the start of the scenario mapping ``d``: the
    estimator's quasi-static roll model (``estimator.models.steady_turn_ltr_la`` at u = 0,
    its calibrated parameters of the tank fill and boom) on the bank of the plane through
    the ground under the wheels where the simulator places the machine
    (``rollover_gym.sim.world.contact_plane``)."""
    from . import parse
    return _start_ltr(parse(d, f"<generated {d['name']}>"))


def _start_ltr(sc) -> float:
    """:func:`start_ltr_at_rest` of a parsed Scenario."""
    import math

    from estimator import models as M
    from ..params import MachineParams
    from ..sim.terrain import Terrain
    from ..sim.world import contact_plane, wheel_corners_xy
    mp = MachineParams()
    _, bx, by = contact_plane(Terrain(sc.terrain), wheel_corners_xy(mp), sc.x_m, sc.y_m,
                              sc.heading_rad)
    c, s = math.cos(sc.heading_rad), math.sin(sc.heading_rad)
    bank_rad = math.atan(-s * bx + c * by)        # the ground's rise to the machine's left
    p = _param_maps().at(sc.tank_fill, sc.boom_folded, mp.cylinder_output_m(sc.boom_height_m))
    return abs(M.steady_turn_ltr_la(math, p, 0.0, 0.0, bank_rad))


@functools.lru_cache(maxsize=1)
def _param_maps():
    from estimator.params import ParamMaps
    return ParamMaps.load()


def _draw(rng, seed: int, index: int) -> dict:
    """One draw of the scenario ``gen_acc_s<seed>_<index>`` from ``rng``."""
    fam = FAMILIES[int(rng.integers(len(FAMILIES)))]
    sign = float(rng.choice([-1.0, 1.0]))
    terrain_seed = 2000 + (int(seed) * 7919 + int(index)) % 1000
    f = _family(rng, fam, sign, terrain_seed)
    fill = float(rng.uniform(0.7, 1.0))
    h0 = float(rng.uniform(2.2, 3.15) if f["folded"] else rng.uniform(1.5, 3.0))
    d = {"name": scenario_name(seed, index), "suite": "accident",
         "description": f"generated {fam.replace('_', ' ')} (rollover_gym.scenarios.generate, "
                        f"seed {seed}, index {index})",
         "seed_design": f"generated held-out accident, family {fam}", "danger": f["danger"],
         "mechanism": f["mech"],
         "configuration": {"tank_fill": fill, "boom_folded": f["folded"], "boom_height_m": h0},
         "terrain": f["terrain"], "start": {"x_m": -40.0, "y_m": 0.0, "heading_deg": 0.0},
         "path": f["path"], "speed_kmh": f["speed"], "noise": True, "duration_s": 30.0,
         "seed": int(index)}
    if f.get("boom_raise"):     # by path position: raised in the turn however slow
        v = f["speed"] / 3.6
        d["boom"] = {"schedule": [{"s_m": 0.0, "height_m": h0},
                                  {"s_m": 25.0 + 1.0 * v, "height_m": h0},  # the lead-in's end
                                  {"s_m": 25.0 + 3.0 * v,
                                   "height_m": float(rng.uniform(2.6, 3.15))}]}
    extra = _terrain_extra(seed, index, f["terrain"], f["path"], sign)
    if extra:
        key, item, what = extra
        d["terrain"] = dict(d["terrain"], **{key: [item]})
        d["danger"] += f"; {what}"
    disturbance = _disturbance(seed, index, f["path"])
    if disturbance:
        d["disturbances"] = [disturbance]
        d["danger"] += f"; {disturbance['kind'].replace('_', ' ')} where the danger begins"
    return d


DISTURBANCE_SHARE = 0.3


def _disturbance(seed: int, index: int, path: list) -> dict | None:
    """With probability DISTURBANCE_SHARE, a steering pull (0.04-0.10 rad over 2-6 m of
    path) or a lateral gust (3-8 kN over 4-12 m), either side, from 5 m before to 10 m
    after the lead-in's end: by path position, drawn on its own stream ([..., 1]) so that
    the rest of the scenario is what it was without it."""
    rng = np.random.default_rng([GENERATOR_TAG, int(seed), int(index), 1])
    if rng.uniform() >= DISTURBANCE_SHARE:
        return None
    lead_m = float(path[0].get("straight", 10.0))
    s_m = max(0.0, lead_m + float(rng.uniform(-5.0, 10.0)))
    side = float(rng.choice([-1.0, 1.0]))
    if rng.uniform() < 0.5:
        return {"kind": "steer_offset", "value": side * float(rng.uniform(0.04, 0.10)),
                "s_m": s_m, "length_m": float(rng.uniform(2.0, 6.0))}
    return {"kind": "lateral_force", "value": side * float(rng.uniform(3e3, 8e3)),
            "s_m": s_m, "length_m": float(rng.uniform(4.0, 12.0))}


TERRAIN_EXTRA_SHARE = 0.3


def _terrain_extra(seed: int, index: int, terrain: dict, path: list, sign: float):
    """On field families, with probability TERRAIN_EXTRA_SHARE, one of (equally likely):
    a wet strip (not on a wet-grass field) (wet grass, 4-10 m long) across the path, a change of slope (an incline
    of +-5-15 % beginning on a line across the path) or a single bump (10-20 cm, 1.5-3 m
    wide) under one side's wheels; placed where the lead-in ends (the machine starts at
    x = -40 m heading +x), drawn on its own stream ([..., 2]). Returns (terrain key, item,
    what it adds to the danger) or None."""
    rng = np.random.default_rng([GENERATOR_TAG, int(seed), int(index), 2])
    if terrain["kind"] != "field" or rng.uniform() >= TERRAIN_EXTRA_SHARE:
        return None
    x_m = -40.0 + float(path[0].get("straight", 10.0)) + float(rng.uniform(-8.0, 4.0))
    kinds = ("incline", "bump") if terrain["surface"] == "wet_grass" else (
        "wet_strip", "incline", "bump")               # a wet field has no wetter strip
    kind = kinds[int(rng.integers(len(kinds)))]
    if kind == "wet_strip":
        return "patches", {"surface": "wet_grass", "x_m": x_m, "y_m": 0.0,
                           "length_m": float(rng.uniform(4.0, 10.0)), "width_m": 80.0,
                           "heading_deg": 0.0}, "a wet strip across the path"
    if kind == "incline":
        grade = float(rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 15.0))
        return "features", {"kind": "incline", "x_m": x_m, "y_m": 0.0, "grade_pct": grade,
                            "width_m": float(rng.uniform(2.0, 6.0)), "heading_deg": -90.0,
                            "length_m": 1000.0}, "the slope changes along the path"
    return "features", {"kind": "bump", "x_m": x_m + 8.0, "y_m": sign * 1.0,
                        "height_m": float(rng.uniform(0.10, 0.20)),
                        "width_m": float(rng.uniform(1.5, 3.0))}, "a bump under one side"


def family_of(d: dict) -> str:
    return d["seed_design"].rsplit("family ", 1)[-1]


def generated(name: str):
    """The scenario of a generated name (None if ``name`` is not one)."""
    m = NAME_RE.match(name)
    if m is None:
        return None
    return _standing_draw(int(m.group(1)), int(m.group(2)))[1]


def write_generated(n: int, seed: int, out=None) -> list[str]:
    """The names of ``generated:accident:n:seed``; with ``out`` (a folder) also one YAML
    file per scenario, loadable by path (``load(out / (name + ".yaml"))``)."""
    from pathlib import Path

    import yaml

    from estimator.atomic import atomic_write_text
    if not 1 <= int(n) <= MAX_N or int(seed) < 0:
        raise ValueError(f"n = {n} must be in [1, {MAX_N}] and seed = {seed} >= 0")
    names = [scenario_name(seed, i) for i in range(int(n))]
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        for i, name in enumerate(names):
            atomic_write_text(Path(out) / f"{name}.yaml",
                              yaml.safe_dump(scenario_dict(seed, i), sort_keys=False,
                                             allow_unicode=True))
    return names
