"""Print the simulator's validation tables for docs/simulator.md (deterministic numbers).

Tilt table (ISO 16231-2 style) for the six configurations of seed §2.4.1 at two boom
heights, and steady turns on asphalt. Run: ``python tools/simulator_report.py``.
"""

import math

from rollover_gym import SimConfig, TerrainConfig
from rollover_gym.sim.massprops import mass_and_cog, static_stability_factor
from rollover_gym.sim import SensorConfig
from rollover_gym.lab.validation import lift_angle_deg, steady_turn, tilt_test

QUIET = SensorConfig(noise=False)


def main() -> None:
    print("| tank | boom | height m | mass kg | H m | SSF | LTR(5°) sim | rigid (2H/T)tanθ | sim/rigid "
          "| statics | lift ° rigid | lift ° corrected | lift ° sim |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for fill in (0.0, 0.5, 1.0):
        for folded in (True, False):
            for h in (1.0, 3.15):
                cfg = SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=h, sensors=QUIET)
                m, cog = mass_and_cog(cfg.machine, fill, h, folded)
                pt = tilt_test(cfg, [5.0], settle_s=15.0)[0]
                ratio = pt.ltr_la / pt.ltr_rigid
                rigid = math.degrees(math.atan(cfg.machine.track_m / (2 * cog[2])))
                corr = math.degrees(math.atan(cfg.machine.track_m / (2 * cog[2] * ratio)))
                lift = lift_angle_deg(cfg)
                print(f"| {fill:.0%} | {'folded' if folded else 'unfolded'} | {h:.2f} | {m:.0f} | "
                      f"{cog[2]:.3f} | {static_stability_factor(cfg.machine, fill, h, folded):.3f} | "
                      f"{pt.ltr_la:.4f} | {pt.ltr_rigid:.4f} | {ratio:.3f} | {pt.ltr_statics:.4f} | "
                      f"{rigid:.2f} | {corr:.2f} | {lift:.2f} |")
    print()
    print("| surface | v km/h | steer ° | R m | a_y m/s² | v²/R m/s² | LTR_La | tip-up |")
    print("|---|---|---|---|---|---|---|---|")
    for surf, v, d in (("asphalt", 13, 12), ("asphalt", 25, 10), ("asphalt", 25, 30),
                       ("wet_grass", 25, 30)):
        cfg = SimConfig(terrain=TerrainConfig(surface=surf), tank_fill=1.0, boom_folded=True,
                        boom_height_m=1.0, sensors=QUIET)
        r = steady_turn(cfg, v / 3.6, math.radians(d), duration_s=20.0, measure_s=5.0)
        if r.tip_up and r.radius_m < 1.0:     # rolled over: no circle left to measure
            print(f"| {surf} | {v} | {d} | rolled over | | | | yes |")
            continue
        print(f"| {surf} | {v} | {d} | {r.radius_m:.1f} | {r.lat_acc_mps2:.2f} | "
              f"{r.v2_over_r_mps2:.2f} | {r.ltr_la:.3f} | {'yes' if r.tip_up else 'no'} |")


if __name__ == "__main__":
    main()
