"""The parameter table is the one source of truth: URDF current, every value sourced, masses."""

import dataclasses
import xml.etree.ElementTree as ET

import pytest

from rollover_gym.sim.massprops import mass_and_cog
from rollover_gym.params import PARAMETER_SOURCES, MachineParams, ParameterError
from rollover_gym.paths import urdf_path
from rollover_gym.sim.urdf import build_urdf


def test_committed_urdf_is_generated_from_the_table():
    assert urdf_path().read_text() == build_urdf(MachineParams()), \
        "assets/sprayer.urdf is stale: run `rollover-gym urdf`"


def test_every_parameter_has_a_source():
    for f in dataclasses.fields(MachineParams):
        assert PARAMETER_SOURCES.get(f.name), f"{f.name} has no source"


def test_urdf_masses_match_table():
    root = ET.parse(urdf_path()).getroot()
    masses = {link.get("name"): float(link.find("inertial/mass").get("value"))
              for link in root.iter("link")}
    p = MachineParams()
    assert masses["chassis"] == p.chassis_mass_kg
    assert masses["hub_rl"] == p.wheel_mass_kg
    assert masses["hub_fl"] + masses["wheel_fl"] == pytest.approx(p.wheel_mass_kg)
    assert masses["wing_inner_l"] + masses["wing_outer_l"] == pytest.approx(p.boom_wing_mass_kg)


@pytest.mark.parametrize("fill,total", [(0.0, 11800.0), (0.5, 14100.0), (1.0, 17000.0)])
def test_table_totals(fill, total):
    # seed §2.4.1: 11.8 / 14.1 / 17 t for empty / half / full (the flared tank makes the
    # half level hold 2 300 kg). Tolerance: the 2 g of massless-link placeholders.
    m, _ = mass_and_cog(MachineParams(), fill, 1.0, False)
    assert m == pytest.approx(total, abs=0.01)


def test_design_rough_check_cog():
    # DESIGN §9: full tank, boom at 1 m -> CoG ~1.67 m high, ~1.62 m ahead of the rear axle;
    # boom at 3.15 m -> H ~1.85 m. Our boom sits 1.0-1.3 m behind the axle (tolerance 5 cm).
    _, cog = mass_and_cog(MachineParams(), 1.0, 1.0, False)
    assert cog[2] == pytest.approx(1.67, abs=0.03)  # flared tank lifts the liquid ~2 cm
    assert cog[0] == pytest.approx(1.62, abs=0.05)
    _, cog_hi = mass_and_cog(MachineParams(), 1.0, 3.15, False)
    assert cog_hi[2] == pytest.approx(1.85, abs=0.03)


@pytest.mark.parametrize("field,value,needle", [
    ("chassis_mass_kg", -1.0, "machine.chassis_mass_kg"),
    ("track_m", float("nan"), "machine.track_m"),
    ("boom_height_max_m", 9.0, "machine.boom_height_max_m"),
])
def test_bad_machine_parameter_names_field(field, value, needle):
    with pytest.raises(ValueError, match=needle):
        MachineParams(**{field: value})


def test_cylinder_output_inverts():
    p = MachineParams()
    for h in (0.5, 1.0, 2.0, 3.15):
        x = p.cylinder_output_m(h)
        assert p.boom_height_from_cylinder_m(x) == pytest.approx(h, abs=1e-9)
    assert p.cylinder_output_m(0.5) == pytest.approx(0.0)
    assert p.cylinder_output_m(3.15) > p.cylinder_output_m(1.0) > 0


def test_ackermann_inner_wheel_steers_more():
    p = MachineParams()
    dl, dr = p.ackermann_angles_rad(0.3)  # left turn: left wheel inner
    assert dl > 0.3 > dr > 0
    with pytest.raises(ParameterError):
        p.boom_arm_angle_rad(0.2)
