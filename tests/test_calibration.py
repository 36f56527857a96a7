"""The virtual static campaign reproduces the committed parameter maps."""

import json

import numpy as np
import pytest

from estimator.params import DEFAULT_MAPS, ParamMaps
from rollover_gym.lab.calibrate import fit_maps, run_campaign, static_point
from rollover_gym.sim.massprops import mass_and_cog
from rollover_gym.params import MachineParams

COMMITTED = json.loads(DEFAULT_MAPS.read_text())


def _committed_point(fill, folded, h):
    for q in COMMITTED["points"]:
        if q["tank_fill"] == fill and q["boom_folded"] == folded and q["boom_height_m"] == h:
            return q
    raise KeyError((fill, folded, h))


def test_one_static_point_reproduces_the_committed_file():
    q = static_point((1.0, False, 1.6))
    ref = _committed_point(1.0, False, 1.6)
    # deterministic simulator: the same numbers up to float summation order
    for k in ("L_r", "H", "k_r", "k_p"):
        assert getattr(q, k) == pytest.approx(ref[k], rel=1e-6)


def test_calibrated_cog_matches_the_parameter_table():
    """The tilt-table L_r is the table's CoG (within 1 cm); H from the axle-load method
    comes out above the table's CoG height by the pitch compliance: the liquid's
    longitudinal shift and the bellows (measured +0-2 % empty, +10-13 % with liquid)."""
    mp = MachineParams()
    for q in COMMITTED["points"]:
        _, cog = mass_and_cog(mp, q["tank_fill"], q["boom_height_m"], q["boom_folded"])
        assert q["L_r"] == pytest.approx(cog[0], abs=0.01)
        assert 0.99 * cog[2] <= q["H"] <= 1.14 * cog[2]


def test_maps_are_smooth_fits():
    maps = ParamMaps.load()
    lo, hi = maps.x_range(False)
    xs = np.linspace(lo, hi, 20)
    H = [maps.at(1.0, False, x).H for x in xs]
    assert np.all(np.diff(H) > 0)                  # the boom goes up, so does the CoG


@pytest.mark.slow
def test_full_campaign_reproduces_committed_maps():
    data, report = fit_maps(run_campaign(workers=2))
    for new, old in zip(data["configurations"], COMMITTED["configurations"]):
        for k in ("H_poly", "L_r_poly", "k_r_poly", "k_p_poly", "I_x_poly"):
            np.testing.assert_allclose(new[k], old[k], rtol=1e-4, atol=1e-6)


def test_every_calibrated_point_lies_on_its_fit():
    """The tilt-table points of H, k_r and k_p are within 0.5 % of their polynomial in
    the cylinder output (measured <= 0.02 %). With 10 s settles the full tank's slosh and
    the unfolded boom's slant levelling had not settled: k_r scattered by 2.2-3.2 % about
    the fit and the estimate read 3-4 % low on a 25 % contour (issue 13); 30 s now."""
    for c in COMMITTED["configurations"]:
        pts = [q for q in COMMITTED["points"] if q["tank_fill"] == c["tank_fill"]
               and q["boom_folded"] == c["boom_folded"]]
        assert len(pts) == 6
        for k in ("H", "k_r", "k_p"):
            for q in pts:
                fit = np.polyval(c[k + "_poly"], q["x_m"])
                assert fit == pytest.approx(q[k], rel=0.005), (c["tank_fill"],
                                                               c["boom_folded"], k, q)
