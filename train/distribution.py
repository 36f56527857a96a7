"""The training distribution: random scenarios, disjoint from the evaluation suites.

Each training scenario is drawn from a seeded ``numpy`` generator (suite ``train``, name
``train_<draw>``). Two kinds, so that a learned preventer sees both where it must act and
where it must not:

* **danger** (p = 0.75): boom folded with p = 0.5, else unfolded; boom height U(2, 3.15) m,
  with p = 0.3 a raise/lower schedule when unfolded; tank fill U(0.7, 1); terrain a tilted
  plane (p = 0.6; grade U(-12, 12) %, cross-grade U(-15, 15) %; asphalt with p = 0.6, else
  natural soil or dry grass) or a field (grade U(-25, 25) %, cross-grade U(-30, 30) %,
  bumps U(0, 0.08) m, natural soil or dry grass); path: a straight lead-in of 30-60 m (to
  reach the speed), then an arc (R U(6, 14) m, +-U(30, 180) deg), a U-turn or an S-bend of
  that radius, then a straight; speed intent sqrt(a R) with a ~ U(2.5, 7) m/s^2 (the danger
  drawn directly), within 4-25 km/h on asphalt and 4-20 km/h elsewhere, with p = 0.3 a
  change after 10-40 m.
* **calm** (p = 0.25), the conditions of the seed's field campaign that the driver alone
  drives safely: tank fill U(0, 1), boom folded with p = 0.4, else unfolded at U(0.5, 3.15) m
  (p = 0.3 a schedule); grades and cross-grades within +-12 %; bend radius U(6, 30) m and
  speed sqrt(a R) with a ~ U(0.3, 2.0) m/s^2, within 4-25 km/h (asphalt) / 4-12 km/h
  (elsewhere). Without these the cloned policy slowed down on the campaign's slow, empty,
  low-boom runs, where its expert never had to act (second session: 3 of 48 not completed).

Mixed in on request (:func:`sample_mixed_scenario`, each choice on its own stream): the
generated accidents (``--generated-share``) and **road transport** draws
(``--road-share``, :func:`road_scenario_dict`: asphalt, R 12-40 m, 15-25 km/h, the
campaign's on-road bends that neither kind above covers).

The field terrains use the seeds 1000..1003, so never an evaluation terrain (the suites use
seeds < 100).

Disjointness from ``campaign`` and ``accident``: by construction the training scenarios use
other terrain seeds and continuous random parameters (a draw coinciding with an evaluation
scenario has probability zero); ``test_training_distribution_is_disjoint`` checks the
names and terrain seeds. Evaluation uses the shipped suites with the episode seeds 1000 and
1001, which no training script draws (PPO/SAC: the run seed < 1000 and its offsets;
imitation: 0-99, then 100000+ per DAgger iteration).
"""

from __future__ import annotations

import numpy as np

from rollover_gym.scenarios import Scenario, parse

TRAIN_TERRAIN_SEEDS = (1000, 1001, 1002, 1003)


def _path(rng: np.random.Generator, r: float) -> list[dict]:
    lead = float(rng.uniform(30.0, 60.0))       # long enough to reach the intended speed
    kind = rng.choice(["arc", "uturn", "sbend"], p=[0.5, 0.25, 0.25])
    sign = float(rng.choice([-1.0, 1.0]))
    if kind == "arc":
        mid = [{"arc": {"radius_m": r, "angle_deg": sign * float(rng.uniform(30.0, 180.0))}}]
    elif kind == "uturn":
        mid = [{"uturn": {"radius_m": r,
                          "direction": "left" if sign > 0 else "right"}}]
    else:
        a = float(rng.uniform(20.0, 60.0))
        mid = [{"arc": {"radius_m": r, "angle_deg": sign * a}},
               {"arc": {"radius_m": r, "angle_deg": -2 * sign * a}},
               {"arc": {"radius_m": r, "angle_deg": sign * a}}]
    return [{"straight": lead}] + mid + [{"straight": float(rng.uniform(10.0, 25.0))}]


P_CALM = 0.25


def _terrain(rng: np.random.Generator, calm: bool) -> dict:
    plane = rng.random() < 0.6       # a field reset builds a heightfield (~1 s): kept rarer
    surface = str(rng.choice(["asphalt", "natural_soil", "dry_grass"], p=[0.6, 0.2, 0.2])
                  if plane else rng.choice(["natural_soil", "dry_grass"]))
    grade, cross = (12.0, 12.0) if calm else ((12.0, 15.0) if plane else (25.0, 30.0))
    terrain = {"kind": "plane" if plane else "field", "surface": surface,
               "slope_pct": float(rng.uniform(-grade, grade)),
               "cross_slope_pct": float(rng.uniform(-cross, cross))}
    if not plane:
        terrain.update({"size_m": 240.0, "seed": int(rng.choice(TRAIN_TERRAIN_SEEDS)),
                        "bump_amplitude_m": float(rng.uniform(0.0, 0.08)),
                        "bump_wavelength_m": 8.0})
    return terrain


def _draws_calm(rng: np.random.Generator) -> bool:
    """The draw's first number: calm (P_CALM) or danger."""
    return bool(rng.random() < P_CALM)


def training_scenario_dict(rng: np.random.Generator, draw: int) -> dict:
    """One random training scenario as a YAML-like mapping (validated by ``parse``)."""
    calm = _draws_calm(rng)
    terrain = _terrain(rng, calm)
    asphalt = terrain["surface"] == "asphalt"
    folded = bool(rng.random() < (0.4 if calm else 0.5))
    h0 = float(rng.uniform(0.5, 3.15) if calm else rng.uniform(2.0, 3.15))
    v_hi = 25.0 if asphalt else (12.0 if calm else 20.0)
    # the danger is drawn directly: the bend's radius, then the speed from a lateral
    # acceleration v^2/R (danger: U(2.5, 7) m/s^2, the driver alone then tips up in about
    # a third of the episodes; calm: U(0.3, 2) m/s^2), within 4 km/h .. v_hi
    radius = float(rng.uniform(6.0, 30.0) if calm else rng.uniform(6.0, 14.0))
    a_lat = float(rng.uniform(0.3, 2.0) if calm else rng.uniform(2.5, 7.0))
    v0 = float(np.clip(3.6 * np.sqrt(a_lat * radius), 4.0, v_hi))
    speed: float | list = v0
    if rng.random() < 0.3:
        speed = [{"s_m": 0.0, "speed_kmh": v0},
                 {"s_m": float(rng.uniform(10, 40)), "speed_kmh": float(rng.uniform(4.0, v_hi))}]
    fill = float(rng.uniform(0.0, 1.0) if calm else rng.uniform(0.7, 1.0))
    d = {"name": f"train_{draw}", "suite": "train",
         "description": f"random {'calm' if calm else 'danger'} training scenario "
                        "(train.distribution)",
         "configuration": {"tank_fill": fill, "boom_folded": folded, "boom_height_m": h0},
         "terrain": terrain, "start": {"x_m": -80.0, "y_m": 0.0, "heading_deg": 0.0},
         "path": _path(rng, radius), "speed_kmh": speed, "noise": True, "duration_s": 40.0,
         "seed": int(draw)}
    if not folded and rng.random() < 0.3:
        d["boom"] = {"schedule": [{"t_s": 0.0, "height_m": h0},
                                  {"t_s": float(rng.uniform(3, 15)),
                                   "height_m": float(rng.uniform(0.8, 3.15))}]}
    return d


def road_scenario_dict(rng: np.random.Generator, draw: int) -> dict:
    """One random **road transport** draw (``--road-share``): the on-road conditions of the
    seed's campaign (section 2.4.2: asphalt, 15-25 km/h, L and U turns) that neither the
    danger draws (R <= 14 m) nor the calm ones (v^2/R <= 2 m/s^2) cover: the campaign's
    25 km/h U-turn (R 18 m, 2.7 m/s^2) fell into that gap and a cloned policy cut its
    corners (docs/training.md, third try). Asphalt plane, grades within +-6 %; tank
    U(0, 1); boom folded (p 0.7) or unfolded at U(0.8, 3.15) m; a 40-80 m lead-in, then an
    arc (R U(12, 40) m, +-U(45, 180) deg), a U-turn or an L (two opposite 90 deg arcs with
    a 20-60 m straight between), then a straight; the speed from a lateral acceleration
    v^2/R ~ U(1, 4) m/s^2 (as the danger draws), within 15-25 km/h. Continuous parameters:
    a campaign scenario is drawn with probability 0."""
    r = float(rng.uniform(12.0, 40.0))
    speed_kmh = float(np.clip(3.6 * np.sqrt(rng.uniform(1.0, 4.0) * r), 15.0, 25.0))
    sign = float(rng.choice([-1.0, 1.0]))
    kind = rng.choice(["arc", "uturn", "L"], p=[0.4, 0.3, 0.3])
    if kind == "arc":
        mid = [{"arc": {"radius_m": r, "angle_deg": sign * float(rng.uniform(45.0, 180.0))}}]
    elif kind == "uturn":
        mid = [{"uturn": {"radius_m": r, "direction": "left" if sign > 0 else "right"}}]
    else:
        mid = [{"arc": {"radius_m": r, "angle_deg": sign * 90.0}},
               {"straight": float(rng.uniform(20.0, 60.0))},
               {"arc": {"radius_m": r, "angle_deg": -sign * 90.0}}]
    folded = bool(rng.random() < 0.7)
    h0 = 1.0 if folded else float(rng.uniform(0.8, 3.15))
    return {"name": f"train_{draw}", "suite": "train",
            "description": "random road training scenario (train.distribution)",
            "configuration": {"tank_fill": float(rng.uniform(0.0, 1.0)),
                              "boom_folded": folded, "boom_height_m": h0},
            "terrain": {"kind": "plane", "surface": "asphalt",
                        "slope_pct": float(rng.uniform(-6.0, 6.0)),
                        "cross_slope_pct": float(rng.uniform(-6.0, 6.0))},
            "start": {"x_m": -80.0, "y_m": 0.0, "heading_deg": 0.0},
            "path": [{"straight": float(rng.uniform(40.0, 80.0))}] + mid
            + [{"straight": float(rng.uniform(10.0, 25.0))}],
            "speed_kmh": speed_kmh, "noise": True,
            "duration_s": 60.0, "seed": int(draw)}


def sample_training_scenario(rng: np.random.Generator, draw: int) -> Scenario:
    """A validated random training scenario (redrawn if the path leaves the terrain)."""
    for attempt in range(20):
        d = training_scenario_dict(rng, draw)
        try:
            return parse(d, f"<training draw {draw}>")
        except ValueError:
            if attempt == 19:
                raise
    raise AssertionError("unreachable")


# Generated accidents in training (issue 16.8: the policy trained on the generated
# distribution, never on its evaluation seeds): the run seed R draws its accidents from
# the generator seed TRAIN_GENERATED_SEED_BASE + R, which must stay below the held-out
# seeds (rollover_gym.scenarios.generate.HELD_OUT_SEED_MIN) and above the MPC's tuning
# seeds (7: generated:accident:20:7).
TRAIN_GENERATED_SEED_BASE = 100
_MIX_TAG = 16_008                 # the draw's own stream: share 0 leaves the old draws alone
_ROAD_TAG = 16_009                # the road draws' choice and their parameters: their own


def training_generator_seed(run_seed: int) -> int:
    """The generator seed of a training run's generated accidents (checked < held out)."""
    from rollover_gym.scenarios.generate import HELD_OUT_SEED_MIN
    s = TRAIN_GENERATED_SEED_BASE + int(run_seed)
    if not TRAIN_GENERATED_SEED_BASE <= s < HELD_OUT_SEED_MIN:
        raise ValueError(f"run seed {run_seed}: its generated accidents would use generator "
                         f"seed {s}; allowed run seeds: [0, "
                         f"{HELD_OUT_SEED_MIN - TRAIN_GENERATED_SEED_BASE}) (seeds >= "
                         f"{HELD_OUT_SEED_MIN} are held out for evaluation)")
    return s


def is_calm_draw(episode_seed: int) -> bool:
    """Whether the training draw of ``episode_seed`` is a calm one (:func:`_draws_calm` on
    its stream, as :func:`training_scenario_dict` draws it)."""
    return _draws_calm(np.random.default_rng(episode_seed))


def sample_mixed_scenario(episode_seed: int, draw: int, run_seed: int,
                          generated_share: float, keep_calm: bool = False,
                          road_share: float = 0.0) -> Scenario:
    """With probability ``road_share`` (its own stream of ``episode_seed``) a road
    transport draw (:func:`road_scenario_dict`); else with probability ``generated_share``
    (another stream) the generated accident
    ``gen_acc_s<training_generator_seed(run_seed)>_<draw>``; else the training draw
    :func:`sample_training_scenario` (with both shares 0: exactly it).
    ``keep_calm``: a calm training draw is never replaced (the road draws and the generated
    accidents take the share of the danger draws only, so P_CALM of the episodes stay
    calm: with half of all draws replaced the cloned policy crawled on the campaign,
    docs/training.md)."""
    for field, share in (("generated_share", generated_share), ("road_share", road_share)):
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"{field} = {share} must be in [0, 1]")
    if keep_calm and is_calm_draw(episode_seed):
        return sample_training_scenario(np.random.default_rng(episode_seed), draw)
    if road_share > 0.0 and \
            np.random.default_rng([_ROAD_TAG, episode_seed]).random() < road_share:
        return parse(road_scenario_dict(np.random.default_rng([_ROAD_TAG, episode_seed, 1]),
                                        draw), f"<road training draw {draw}>")
    if generated_share > 0.0 and \
            np.random.default_rng([_MIX_TAG, episode_seed]).random() < generated_share:
        from rollover_gym.scenarios.generate import generated, scenario_name
        return generated(scenario_name(training_generator_seed(run_seed), draw))
    return sample_training_scenario(np.random.default_rng(episode_seed), draw)
