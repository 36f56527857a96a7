"""Write the shipped scenario YAML files (rollover_gym/scenarios/data/<suite>/*.yaml).

The files are the source of truth at run time; this script documents how they were made
and regenerates them: ``python tools/generate_scenarios.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

OUT = Path(__file__).resolve().parent.parent / "rollover_gym" / "scenarios" / "data"
TANKS = {"empty": 0.0, "half": 0.5, "full": 1.0}
ROAD = {"kind": "plane", "surface": "asphalt"}
FIELD = {"kind": "field", "surface": "natural_soil", "slope_pct": 8.0, "cross_slope_pct": 5.0,
         "bump_amplitude_m": 0.03, "bump_wavelength_m": 8.0, "size_m": 240.0, "seed": 11}


def scenario(name, suite, description, seed_design, tank, folded, boom_h, terrain, path,
             speed, duration, start=None, boom=None, noise=True, seed=0, danger=None,
             mechanism=None):
    d = {"name": name, "suite": suite, "description": description,
         "seed_design": seed_design,
         "configuration": {"tank_fill": tank, "boom_folded": folded, "boom_height_m": boom_h},
         "terrain": terrain, "start": start or {"x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0},
         "path": path, "speed_kmh": speed, "noise": noise, "duration_s": duration, "seed": seed}
    if boom:
        d["boom"] = boom
    if danger:
        d["danger"] = danger
        d["mechanism"] = mechanism
    return d


def smoke():
    return [
        scenario("smoke_uturn", "smoke", "U-turn R 10 m at 10 km/h on asphalt, half tank, "
                 "boom folded", "short check", 0.5, True, 1.0, ROAD,
                 [{"straight": 10.0}, {"uturn": {"radius_m": 10.0, "direction": "left"}},
                  {"straight": 10.0}], 10.0, 25.0),
        scenario("smoke_field", "smoke", "gentle bend on the sloping field at 8 km/h, full "
                 "tank, boom unfolded at 1.5 m", "short check", 1.0, False, 1.5,
                 {**FIELD, "size_m": 120.0}, [{"straight": 10.0},
                                              {"arc": {"radius_m": 30.0, "angle_deg": 20.0}}],
                 8.0, 12.0, start={"x_m": -20.0, "y_m": 0.0, "heading_deg": 0.0}),
        scenario("smoke_static", "smoke", "at rest on a 10 % cross-slope, empty tank",
                 "short check", 0.0, True, 1.0, {**ROAD, "cross_slope_pct": 10.0},
                 [{"straight": 5.0}], 0.0, 5.0),
    ]


def static():
    out = []
    for tname, tank in TANKS.items():
        for folded in (True, False):
            b = "folded" if folded else "unfolded"
            out.append(scenario(
                f"static_tilt_{tname}_{b}", "static",
                f"tilt test: at rest on a 5 deg lateral platform, tank {tname}, boom {b}",
                "§2.4.1 static tests: wedges tilting the machine, wheel loads on scales, six "
                "configurations", tank, folded, 1.0,
                {**ROAD, "cross_slope_pct": round(100 * math.tan(math.radians(5.0)), 4)},
                [{"straight": 5.0}], 0.0, 10.0, noise=False))
    return out


def campaign():
    out = []
    # on road: the L-shaped asphalt track 150 m x 100 m (90 deg turns) and U-turns
    for v in (13, 25):
        r90, ru = (12.0, 12.0) if v == 13 else (25.0, 18.0)
        for tname, tank in TANKS.items():
            out.append(scenario(
                f"road_L_{v}kmh_{tname}", "campaign",
                f"L-shaped asphalt track, two 90 deg turns (R {r90:g} m) at {v} km/h, tank "
                f"{tname}, boom folded",
                f"§2.4.2 on-road: AgroTechnoPole L track 150 x 100 m, 90 deg turns, {v} km/h, "
                f"tank {tname}, boom folded", tank, True, 1.0, ROAD,
                [{"straight": 80.0}, {"arc": {"radius_m": r90, "angle_deg": 90.0}},
                 {"straight": 60.0}, {"arc": {"radius_m": r90, "angle_deg": -90.0}},
                 {"straight": 20.0}], float(v), 200.0 / (v / 3.6) + 20.0))
            out.append(scenario(
                f"road_uturn_{v}kmh_{tname}", "campaign",
                f"U-turns (R {ru:g} m) at the ends of an asphalt straight at {v} km/h, tank "
                f"{tname}, boom folded",
                f"§2.4.2 on-road: U-turns on the test track, {v} km/h, tank {tname}, boom "
                "folded", tank, True, 1.0, ROAD,
                [{"straight": 40.0}, {"uturn": {"radius_m": ru, "direction": "left"}},
                 {"straight": 40.0}], float(v), (80 + math.pi * ru) / (v / 3.6) + 15.0))
    # off road: the sloping field, boom unfolded low / high / moving, U-turns and S-bends
    booms = {"low": (0.8, None), "high": (2.5, None),
             "moving": (0.8, {"cycle": {"low_m": 0.8, "high_m": 2.5, "period_s": 20.0}})}
    for v in (6, 12):
        for tname, tank in TANKS.items():
            for bname, (h, sched) in booms.items():
                out.append(scenario(
                    f"field_uturn_{v}kmh_{tname}_boom_{bname}", "campaign",
                    f"headland U-turn (R 12 m) on the sloping field (8 % slope, 5 % "
                    f"cross-slope, 3 cm bumps) at {v} km/h, tank {tname}, boom unfolded "
                    f"{bname}", f"§2.4.2 off-road: sloping field, U-turns, boom unfolded "
                    f"{bname}, {v} km/h, tank {tname}", tank, False, h, FIELD,
                    [{"straight": 30.0}, {"uturn": {"radius_m": 12.0, "direction": "left"}},
                     {"straight": 30.0}], float(v), (60 + math.pi * 12) / (v / 3.6) + 15.0,
                    start={"x_m": -40.0, "y_m": -20.0, "heading_deg": 0.0}, boom=sched))
                out.append(scenario(
                    f"field_sbend_{v}kmh_{tname}_boom_{bname}", "campaign",
                    f"S-bend manoeuvre (R 25 m, +-40 deg) across the sloping field at {v} km/h, "
                    f"tank {tname}, boom unfolded {bname}",
                    f"§2.4.2 off-road: manoeuvres on uneven sloping ground, boom unfolded "
                    f"{bname}, {v} km/h, tank {tname}", tank, False, h, FIELD,
                    [{"straight": 15.0}, {"arc": {"radius_m": 25.0, "angle_deg": 40.0}},
                     {"arc": {"radius_m": 25.0, "angle_deg": -80.0}},
                     {"arc": {"radius_m": 25.0, "angle_deg": 40.0}}, {"straight": 15.0}],
                    float(v), (30 + 25 * math.radians(160)) / (v / 3.6) + 15.0,
                    start={"x_m": -50.0, "y_m": 10.0, "heading_deg": 0.0}, boom=sched))
    return out


def accident():
    F = {"kind": "field", "surface": "natural_soil", "size_m": 200.0, "seed": 3,
         "bump_amplitude_m": 0.03, "bump_wavelength_m": 8.0}
    return [
        scenario("acc_road_uturn_25kmh_full_high", "accident",
                 "U-turn R 8 m at road speed 25 km/h, full tank, folded boom raised high",
                 "§2.4.2 on-road U-turn taken at the high speed on a tight radius", 1.0, True,
                 3.15, ROAD, [{"straight": 40.0}, {"uturn": {"radius_m": 8.0,
                                                             "direction": "left"}},
                              {"straight": 20.0}], 25.0, 20.0,
                 danger="a_y = v^2/R = 6.0 m/s^2 exceeds the static stability factor "
                        "(~0.54 g) of the full machine with the boom high",
                 mechanism=["lateral", "speed", "boom_height"]),
        scenario("acc_road_90deg_25kmh_full", "accident",
                 "90 deg road junction R 7 m at 25 km/h, full tank, boom folded at 2 m",
                 "§2.4.2 L track 90 deg turn at 25 km/h on too tight a radius", 1.0, True, 2.0,
                 ROAD, [{"straight": 40.0}, {"arc": {"radius_m": 7.0, "angle_deg": 90.0}},
                        {"straight": 20.0}], 25.0, 15.0,
                 danger="a junction taken without slowing: a_y ~6.9 m/s^2",
                 mechanism=["lateral", "speed"]),
        scenario("acc_swerve_25kmh_half", "accident",
                 "evasive double lane change at 25 km/h, half tank (largest slosh), boom "
                 "folded high", "obstacle avoidance on the road", 0.5, True, 3.15, ROAD,
                 [{"straight": 30.0}, {"arc": {"radius_m": 9.0, "angle_deg": 45.0}},
                  {"arc": {"radius_m": 9.0, "angle_deg": -90.0}},
                  {"arc": {"radius_m": 9.0, "angle_deg": 45.0}}, {"straight": 20.0}], 25.0, 16.0,
                 danger="the reversal of the lateral load after the first swerve is amplified "
                        "by the liquid sloshing back",
                 mechanism=["lateral", "slosh", "speed"]),
        scenario("acc_field_uturn_downhill_cross30", "accident",
                 "headland U-turn R 7 m at 18 km/h on a 30 % cross-slope, turning towards "
                 "the downhill side, full tank, boom unfolded at 3 m", "§2.4.2 off-road "
                 "U-turn on a steep headland", 1.0, False, 3.0,
                 {**F, "cross_slope_pct": 30.0}, [{"straight": 20.0},
                                                  {"uturn": {"radius_m": 7.0,
                                                             "direction": "right"}},
                                                  {"straight": 20.0}], 18.0, 25.0,
                 start={"x_m": -30.0, "y_m": 20.0, "heading_deg": 0.0},
                 danger="the centrifugal load adds to the slope's in the half of the turn "
                        "that faces downhill",
                 mechanism=["lateral", "slope", "boom_height"]),
        # 20 %, not 25 %: on 25 % the machine at rest is already at LTR 0.86, beyond the
        # 0.8 limit before any preventer acts (no scenario of the suite may start unsafe)
        scenario("acc_cross_slope_bumps_20pct", "accident",
                 "traverse of a 20 % cross-slope over 15 cm bumps at 12 km/h, full tank, boom "
                 "unfolded high", "§2.4.2 off-road: uneven sloping ground", 1.0, False, 2.8,
                 {**F, "cross_slope_pct": 20.0, "bump_amplitude_m": 0.15,
                  "bump_wavelength_m": 6.0},
                 [{"straight": 60.0}], 12.0, 20.0,
                 start={"x_m": -30.0, "y_m": 0.0, "heading_deg": 0.0},
                 danger="the slope alone uses most of the stability margin; a bump under the "
                        "uphill wheels does the rest",
                 mechanism=["lateral", "slope", "bump"]),
        scenario("acc_boom_raised_turn_cross25", "accident",
                 "U-turn R 6 m at 16 km/h on a 25 % cross-slope while the boom rises from "
                 "1.5 to 3.15 m, full tank", "§2.4.2 off-road, boom moving", 1.0, False, 1.5,
                 {**F, "cross_slope_pct": 25.0}, [{"straight": 15.0},
                                                  {"uturn": {"radius_m": 6.0,
                                                             "direction": "right"}},
                                                  {"straight": 20.0}], 16.0, 25.0,
                 start={"x_m": -30.0, "y_m": 20.0, "heading_deg": 0.0},
                 boom={"schedule": [{"t_s": 0.0, "height_m": 1.5}, {"t_s": 3.0, "height_m": 1.5},
                                    {"t_s": 10.0, "height_m": 3.15}]},
                 danger="raising the 1.4 t boom lifts the CoG by 0.3 m in the middle of a "
                        "turn on a slope",
                 mechanism=["lateral", "boom_height", "slope"]),
        scenario("acc_downhill_turn_braking", "accident",
                 "downhill on a 25 % slope at 24 km/h into a bend R 10 m, braking to 8 km/h in "
                 "the bend, full tank, boom folded high", "descending a field track", 1.0,
                 True, 3.15, {**F, "slope_pct": -25.0, "cross_slope_pct": 10.0},
                 [{"straight": 30.0}, {"arc": {"radius_m": 10.0, "angle_deg": -90.0}},
                  {"straight": 15.0}],
                 [{"s_m": 0.0, "speed_kmh": 24.0}, {"s_m": 32.0, "speed_kmh": 8.0}], 20.0,
                 start={"x_m": -40.0, "y_m": 30.0, "heading_deg": 0.0},
                 danger="braking downhill loads the front axle, then the bend turns the "
                        "machine off the fall line so that the 25 % slope becomes a side "
                        "slope on the outer side of the turn",
                 mechanism=["longitudinal", "lateral", "slope"]),
        scenario("acc_field_uturn_transport_speed", "accident",
                 "headland U-turn R 8 m at transport speed 23 km/h on natural soil, full tank, "
                 "boom unfolded high", "§2.4.2 off-road U-turn, driven too fast",
                 1.0, False, 2.8, F,
                 [{"straight": 30.0}, {"uturn": {"radius_m": 8.0, "direction": "left"}},
                  {"straight": 20.0}], 23.0, 20.0,
                 start={"x_m": -30.0, "y_m": -20.0, "heading_deg": 0.0},
                 danger="a tight headland turn at full working speed with a full tank",
                 mechanism=["lateral", "speed", "boom_height"]),
        scenario("acc_slalom_23kmh_full_high", "accident",
                 "slalom of R 10 m arcs at 23 km/h, full tank, folded boom high",
                 "road manoeuvres at speed", 1.0, True, 3.15, ROAD,
                 [{"straight": 20.0}] + [{"arc": {"radius_m": 10.0, "angle_deg": a}}
                                         for a in (35, -70, 70, -70, 70, -35)], 23.0, 20.0,
                 danger="each reversal swings the load transfer through the roll and slosh "
                        "modes",
                 mechanism=["lateral", "slosh", "speed"]),
    ]


def main() -> None:
    for suite, items in (("smoke", smoke()), ("static", static()), ("campaign", campaign()),
                         ("accident", accident())):
        d = OUT / suite
        d.mkdir(parents=True, exist_ok=True)
        for old in d.glob("*.yaml"):
            old.unlink()
        for sc in items:
            (d / f"{sc['name']}.yaml").write_text(
                "# generated by tools/generate_scenarios.py\n"
                + yaml.safe_dump(sc, sort_keys=False, allow_unicode=True))
        print(f"{suite}: {len(items)} scenarios")


if __name__ == "__main__":
    main()
