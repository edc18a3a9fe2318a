"""Tests of ebm.aircraft and ebm.builtin_aircraft (Aircraft file v1 of DESIGN.md).

Also the inertia constants C1..C11 of ebm.dynamics (Eq. 2, ERRATA.md) against
Euler's equations solved directly with the inertia matrix.
"""
from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from ebm.aircraft import (
    Aircraft,
    AircraftError,
    Inertia,
    aircraft_from_dict,
    aircraft_to_dict,
)
from ebm.builtin_aircraft import (
    BUILTIN_AIRCRAFT,
    builtin_aircraft,
    builtin_aircraft_dict,
)
from ebm.dynamics import DynamicsParams, angular_acceleration, inertia_constants
from ebm.states import StateLayout

# The example of DESIGN.md, "Aircraft file v1", verbatim.
DESIGN_EXAMPLE = r"""
{
  "name": "Schweizer 2-32",
  "mass": 607.8,
  "inertia": {"Ixx": 2508.0, "Iyy": 1491.0, "Izz": 3932.0, "Ixz": 68.0},
  "wing_area": 16.72, "span": 17.37, "chord": 1.0,
  "aero_reference": [0.0, 0.0, 0.0],
  "engine_angular_momentum": [0.0, 0.0, 0.0],
  "controls": ["de", "da", "dr", "dsp"],
  "sensors": {
    "accelerometer": {"position": [0.3, 0.0, 0.1], "sigma": 0.1},
    "angular_accelerometer": {"sigma": 0.05},
    "gyro": {"sigma": 0.003},
    "airspeed": {"position": [4.0, 0.0, 0.0], "sigma": 0.2},
    "vanes": {
      "alpha_r": {"kind": "alpha", "position": [1.0, 7.0, 0.0], "sigma": 0.004},
      "alpha_l": {"kind": "alpha", "position": [1.0, -7.0, 0.0], "sigma": 0.004},
      "beta_r":  {"kind": "beta",  "position": [1.0, 7.0, 0.0], "sigma": 0.004}
    },
    "altimeter": {"sigma": 1.0}
  },
  "filter": {},
  "subspaces": {
    "alpha_edges_deg": [-2, 2, 5, 8, 11, 14, 17, 20, 23, 26, 30],
    "beta_edges_deg": [0, 2, 5, 8, 12, 17],
    "fold_sideslip": true
  }
}
"""

G0 = 9.80665  # [m/s^2]
LB = 0.45359237  # [kg]
FT = 0.3048  # [m]


def example() -> dict:
    """A fresh parsed copy of the DESIGN.md example."""
    return json.loads(DESIGN_EXAMPLE)


def refused(d: dict, *words: str) -> str:
    """Assert that ``d`` is refused with an AircraftError whose message holds every one of ``words``."""
    with pytest.raises(AircraftError) as ei:
        aircraft_from_dict(d, source="plane.json")
    msg = str(ei.value)
    assert msg.startswith("plane.json: "), msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return msg


# ---------------------------------------------------------------------------
# built-ins and the DESIGN.md example


@pytest.mark.parametrize("name", ["schweizer-2-32", "navion"])
def test_builtins_validate(name):
    """Each built-in aircraft validates and is listed in BUILTIN_AIRCRAFT."""
    assert name in BUILTIN_AIRCRAFT
    ac = builtin_aircraft(name)
    assert isinstance(ac, Aircraft)
    assert ac.mass > 0 and ac.wing_area > 0 and ac.span > 0 and ac.chord > 0


def test_schweizer_geometry_and_mass():
    """The 2-32 weighs 1340 lbf (607.8 kg), has 180 ft^2 (16.72 m^2) wing area and 57 ft (17.37 m) span."""
    ac = builtin_aircraft("schweizer-2-32")
    assert ac.mass == pytest.approx(607.8, abs=0.1)
    assert ac.mass == pytest.approx(1340.0 * LB, rel=1e-9)  # 1 lbf / g0 = 1 lb exactly
    assert ac.wing_area == pytest.approx(16.72, abs=0.005)
    assert ac.wing_area == pytest.approx(180.0 * FT**2, rel=1e-12)
    assert ac.span == pytest.approx(17.37, abs=0.005)
    assert ac.span == pytest.approx(57.0 * FT, rel=1e-12)
    assert ac.engine_angular_momentum == (0.0, 0.0, 0.0)  # sailplane: C3 = C7 = C10 = 0
    assert {v.name for v in ac.sensors.vanes} == {"alpha_r", "alpha_l", "beta_r"}


def test_builtin_default_is_schweizer():
    """builtin_aircraft() with no name gives the paper's Schweizer 2-32."""
    assert builtin_aircraft() == builtin_aircraft("schweizer-2-32")


def test_builtin_unknown_name():
    """An unknown built-in name raises KeyError listing the built-ins."""
    with pytest.raises(KeyError) as ei:
        builtin_aircraft_dict("cessna-172")
    assert "cessna-172" in str(ei.value) and "schweizer-2-32" in str(ei.value) and "navion" in str(ei.value)


def test_design_example_validates():
    """The DESIGN.md example validates and its values come through unchanged."""
    ac = aircraft_from_dict(example())
    assert ac.name == "Schweizer 2-32"
    assert ac.mass == 607.8
    assert ac.inertia == Inertia(2508.0, 1491.0, 3932.0, 68.0)
    assert (ac.wing_area, ac.span, ac.chord) == (16.72, 17.37, 1.0)
    assert ac.controls == ("de", "da", "dr", "dsp")
    assert ac.sensors.accelerometer_position == (0.3, 0.0, 0.1)
    assert ac.sensors.accelerometer_sigma == 0.1
    assert ac.sensors.airspeed_position == (4.0, 0.0, 0.0)
    assert ac.sensors.vane("alpha_l").position == (1.0, -7.0, 0.0)
    assert ac.sensors.vane("beta_r").kind == "beta"
    assert ac.subspaces.alpha_edges_deg == (-2, 2, 5, 8, 11, 14, 17, 20, 23, 26, 30)
    assert ac.subspaces.beta_edges_deg == (0, 2, 5, 8, 12, 17)
    assert ac.subspaces.fold_sideslip is True


def test_optional_sections_take_defaults():
    """Without the optional sections an aircraft gets zero reference/momentum, de/da/dr and Table 1 edges."""
    d = example()
    for k in ("aero_reference", "engine_angular_momentum", "controls", "filter", "subspaces"):
        del d[k]
    for k in ("angular_accelerometer", "gyro", "altimeter"):
        del d["sensors"][k]
    ac = aircraft_from_dict(d)
    assert ac.aero_reference == (0.0, 0.0, 0.0)
    assert ac.engine_angular_momentum == (0.0, 0.0, 0.0)
    assert ac.controls == ("de", "da", "dr")
    assert ac.subspaces.alpha_edges_deg == (-2, 2, 5, 8, 11, 14, 17, 20, 23, 26, 30)  # Table 1, ERRATA.md
    assert ac.subspaces.beta_edges_deg == (0, 2, 5, 8, 12, 17)
    assert dict(ac.filter) == {}


@pytest.mark.parametrize("name", ["schweizer-2-32", "navion"])
def test_to_dict_from_dict_round_trip_builtins(name):
    """aircraft_to_dict then aircraft_from_dict gives an equal Aircraft (and survives JSON)."""
    ac = builtin_aircraft(name)
    assert aircraft_from_dict(aircraft_to_dict(ac)) == ac
    assert aircraft_from_dict(json.loads(json.dumps(aircraft_to_dict(ac)))) == ac


def test_to_dict_from_dict_round_trip_with_filter_and_notes():
    """An aircraft with every filter key, notes, unfolded sideslip and engine momentum round-trips equal."""
    d = example()
    d["engine_angular_momentum"] = [1205.0, 0.0, 0.0]
    d["aero_reference"] = [0.05, 0.0, -0.01]
    d["filter"] = {
        "initial_sigma": {"u": 1.0, "alpha_r_bias": 0.01},
        "process_noise": {"L_ddot": 0.1},
        "measurement_sigma": {"V": 0.3},
        "rk4_substeps": 2,
        "trim_seconds": 1.5,
    }
    d["notes"] = {"source": "test"}
    d["subspaces"] = {"alpha_edges_deg": [-4, 0, 10, 20], "beta_edges_deg": [-10, 0, 10], "fold_sideslip": False}
    ac = aircraft_from_dict(d)
    back = aircraft_from_dict(json.loads(json.dumps(aircraft_to_dict(ac))))
    assert back == ac
    assert back.filter["initial_sigma"]["alpha_r_bias"] == 0.01
    assert back.filter["rk4_substeps"] == 2
    assert back.notes["source"] == "test"
    assert back.subspaces.fold_sideslip is False and back.subspaces.beta_edges_deg == (-10, 0, 10)


def test_layout_size_follows_vanes():
    """The state vector has 38 states with the paper's three vanes and 36 with the Navion's two."""
    assert builtin_aircraft("schweizer-2-32").layout.n == 38
    assert aircraft_from_dict(example()).layout.n == 38
    assert builtin_aircraft("navion").layout.n == 36


# ---------------------------------------------------------------------------
# refusals: each names the key and the value


def test_unknown_top_level_key_with_hint():
    """A misspelt top-level key (wing_aera) is refused with a did-you-mean hint for wing_area."""
    d = example()
    d["wing_aera"] = d.pop("wing_area")
    msg = refused(d, "unknown key 'wing_aera'", "did you mean 'wing_area'")
    assert "missing" not in msg  # the typo is reported, not the key it hides


def test_unknown_top_level_key_lists_allowed():
    """An unknown top-level key without a close match is refused listing the allowed keys."""
    d = example()
    d["colour"] = "white"
    refused(d, "unknown key 'colour'", "allowed:", "wing_area", "sensors")


def test_unknown_nested_key():
    """An unknown key inside a section is refused with its dotted path."""
    d = example()
    d["sensors"]["gyro"]["bias"] = 0.001
    refused(d, "unknown key 'sensors.gyro.bias'")
    d = example()
    d["inertia"]["Iyz"] = 1.0
    refused(d, "unknown key 'inertia.Iyz'")


def test_missing_inertia_ixz():
    """An inertia without Ixz is refused naming inertia.Ixz."""
    d = example()
    del d["inertia"]["Ixz"]
    refused(d, "missing required key 'inertia.Ixz'")


def test_sensor_without_position():
    """An airspeed sensor without a position is refused naming sensors.airspeed.position."""
    d = example()
    del d["sensors"]["airspeed"]["position"]
    refused(d, "missing required key 'sensors.airspeed.position'")


def test_vane_without_position():
    """A vane without a position is refused naming sensors.vanes.<name>.position."""
    d = example()
    del d["sensors"]["vanes"]["alpha_l"]["position"]
    refused(d, "missing required key 'sensors.vanes.alpha_l.position'")


@pytest.mark.parametrize("key", ["name", "mass", "inertia", "wing_area", "span", "chord", "sensors"])
def test_missing_required_top_level_key(key):
    """Each required top-level key, when missing, is refused by name."""
    d = example()
    del d[key]
    refused(d, f"missing required key '{key}'")


def test_negative_mass():
    """A negative mass is refused naming mass and the value."""
    d = example()
    d["mass"] = -607.8
    refused(d, "mass = -607.8", "> 0")


def test_zero_span():
    """A zero span is refused naming span and the value."""
    d = example()
    d["span"] = 0.0
    refused(d, "span = 0.0", "> 0")


@pytest.mark.parametrize("value", ["heavy", True, None, [607.8]])
def test_mass_not_a_number(value):
    """A mass that is a string, a boolean, null or a list is refused as not a number."""
    d = example()
    d["mass"] = value
    refused(d, f"mass = {value!r}", "must be a number")


def test_non_finite_number():
    """A NaN inertia is refused naming the key."""
    d = example()
    d["inertia"]["Iyy"] = float("nan")
    refused(d, "inertia.Iyy = nan", "finite")


def test_position_not_a_vector():
    """A position with two components is refused naming the key and the value."""
    d = example()
    d["sensors"]["accelerometer"]["position"] = [0.3, 0.0]
    refused(d, "sensors.accelerometer.position = [0.3, 0.0]", "3 numbers")


def test_inertia_not_positive_definite():
    """Ixz^2 >= Ixx Izz is refused as a non-positive-definite inertia naming Ixz and its value."""
    d = example()
    d["inertia"] = {"Ixx": 100.0, "Iyy": 150.0, "Izz": 100.0, "Ixz": 100.0}  # Gamma = 0
    refused(d, "inertia.Ixz = 100.0", "positive definite")
    d["inertia"]["Ixz"] = -120.0
    refused(d, "inertia.Ixz = -120.0", "positive definite")


def test_inertia_triangle_inequality():
    """Izz > Ixx + Iyy is refused naming Izz and its value."""
    d = example()
    d["inertia"]["Izz"] = 4100.0  # > 2508 + 1491 = 3999
    refused(d, "inertia.Izz = 4100.0", "triangle")


def test_inertia_ixz_cauchy_schwarz_bound():
    """An Ixz above sqrt(int x^2 dm * int z^2 dm) is refused even though the matrix is positive definite."""
    # int x^2 dm = (Iyy + Izz - Ixx)/2 = 1457.5, int z^2 dm = (Ixx + Iyy - Izz)/2 = 33.5: bound 220.97 kg m^2
    d = example()
    d["inertia"]["Ixz"] = 300.0
    assert 2508.0 * 3932.0 - 300.0**2 > 0
    refused(d, "inertia.Ixz = 300.0", "too large")
    d["inertia"]["Ixz"] = 220.0  # just inside the bound
    aircraft_from_dict(d)


def test_vane_name_inconsistent_with_kind():
    """A vane called alpha_* of kind beta is refused naming the vane and its kind."""
    d = example()
    d["sensors"]["vanes"]["alpha_l"]["kind"] = "beta"
    refused(d, "sensors.vanes.alpha_l", "beta", "'alpha_l'")


def test_vane_unknown_kind():
    """A vane kind other than alpha or beta is refused naming the key and the value."""
    d = example()
    d["sensors"]["vanes"]["alpha_l"]["kind"] = "gamma"
    refused(d, "sensors.vanes.alpha_l.kind = 'gamma'")


def test_no_beta_vane():
    """Vanes without a beta vane are refused."""
    d = example()
    del d["sensors"]["vanes"]["beta_r"]
    refused(d, "sensors.vanes", "beta vane")


def test_controls_without_rudder():
    """A controls list without dr is refused naming controls, the list and dr."""
    d = example()
    d["controls"] = ["de", "da", "dsp"]
    refused(d, "controls = ['de', 'da', 'dsp']", "'dr'")


def test_controls_bad_name():
    """A control not named d<name> is refused naming it."""
    d = example()
    d["controls"] = ["de", "da", "dr", "spoiler"]
    refused(d, "controls", "'spoiler'")


def test_subspace_edges_not_increasing():
    """Alpha band edges that repeat are refused naming the edge index and value."""
    d = example()
    d["subspaces"]["alpha_edges_deg"] = [-2, 2, 5, 5, 11]
    refused(d, "subspaces.alpha_edges_deg[3] = 5.0", "increase")
    d = example()
    d["subspaces"]["beta_edges_deg"] = [0, 5, 2]
    refused(d, "subspaces.beta_edges_deg[2] = 2.0", "increase")


def test_folded_beta_edges_negative():
    """With fold_sideslip a negative first beta edge is refused."""
    d = example()
    d["subspaces"]["beta_edges_deg"] = [-5, 0, 5]
    refused(d, "subspaces.beta_edges_deg[0] = -5.0", "fold_sideslip")


def test_filter_unknown_state_name():
    """A filter initial_sigma for a state that does not exist is refused naming it."""
    d = example()
    d["filter"] = {"initial_sigma": {"alpha_x_scale": 0.1}}
    refused(d, "unknown key 'filter.initial_sigma.alpha_x_scale'")


def test_filter_unknown_key():
    """An unknown key in the filter section is refused with a did-you-mean hint."""
    d = example()
    d["filter"] = {"process_nois": {"u": 0.1}}
    refused(d, "unknown key 'filter.process_nois'", "did you mean 'process_noise'")


def test_filter_bad_rk4_substeps():
    """rk4_substeps = 0 is refused naming the key and the value."""
    d = example()
    d["filter"] = {"rk4_substeps": 0}
    refused(d, "filter.rk4_substeps = 0", "integer >= 1")


@pytest.mark.parametrize("version", [2, "1", True])
def test_version_other_than_1(version):
    """A version other than the integer 1 is refused naming version and the value."""
    d = example()
    d["version"] = version
    refused(d, f"version = {version!r}")


def test_version_1_accepted():
    """version 1 is accepted."""
    d = example()
    d["version"] = 1
    aircraft_from_dict(d)


def test_not_an_object():
    """A JSON array instead of an object is refused."""
    with pytest.raises(AircraftError) as ei:
        aircraft_from_dict([1, 2, 3], source="plane.json")
    assert "plane.json" in str(ei.value) and "JSON object" in str(ei.value)


def test_refusal_does_not_mutate_input():
    """Validation leaves the caller's dict unchanged."""
    d = example()
    before = copy.deepcopy(d)
    aircraft_from_dict(d)
    assert d == before


# ---------------------------------------------------------------------------
# inertia constants C1..C11 (Eq. 2, ERRATA.md) against Euler's equations


def random_inertia(rng: np.random.Generator) -> Inertia:
    """Inertia of random point masses mirrored in the x-z plane (so Ixy = Iyz = 0); always physical."""
    k = 6
    m = rng.uniform(1.0, 50.0, k)
    x, y, z = rng.normal(0.0, [3.0, 6.0, 0.8], (k, 3)).T
    # each mass at (x, y, z) and (x, -y, z)
    Ixx = 2 * np.sum(m * (y**2 + z**2))
    Iyy = 2 * np.sum(m * (x**2 + z**2))
    Izz = 2 * np.sum(m * (x**2 + y**2))
    Ixz = 2 * np.sum(m * x * z)
    return Inertia(float(Ixx), float(Iyy), float(Izz), float(Ixz))


def euler_direct(I: Inertia, omega, moment, H) -> np.ndarray:
    """omega_dot = I^-1 (M - omega x (I omega + H)) with the full inertia matrix."""
    J = np.array([[I.Ixx, 0.0, -I.Ixz], [0.0, I.Iyy, 0.0], [-I.Ixz, 0.0, I.Izz]])
    return np.linalg.solve(J, moment - np.cross(omega, J @ omega + H))


def state_with(layout: StateLayout, I: Inertia, omega, moment) -> np.ndarray:
    """A state with rates ``omega`` and specific moments L, M, N of ERRATA.md from the moment [N m]."""
    gamma = I.Ixx * I.Izz - I.Ixz**2
    x = np.zeros(layout.n)
    x[layout.RATES] = omega
    x[layout.MOMENTS] = [I.Izz / gamma * moment[0], moment[1] / I.Iyy, I.Ixx / gamma * moment[2]]
    return x


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("with_engine", [False, True], ids=["no-engine", "engine"])
def test_angular_acceleration_matches_euler_equations(seed, with_engine):
    """The paper's C1..C11 form of p_dot, q_dot, r_dot equals solve(I, M - omega x (I omega + H))."""
    rng = np.random.default_rng(seed)
    I = random_inertia(rng)
    aircraft_from_dict({**example(), "inertia": {"Ixx": I.Ixx, "Iyy": I.Iyy, "Izz": I.Izz, "Ixz": I.Ixz}})
    H = rng.normal(0.0, 500.0, 3) if with_engine else np.zeros(3)
    layout = StateLayout()
    params = DynamicsParams(layout=layout, constants=inertia_constants(I, H))
    for _ in range(5):
        omega = rng.normal(0.0, 0.5, 3)
        moment = rng.normal(0.0, 2000.0, 3)
        got = angular_acceleration(state_with(layout, I, omega, moment), params)
        want = euler_direct(I, omega, moment, H)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())


def test_angular_acceleration_batched():
    """angular_acceleration on a (n, n_x) history equals the per-sample result."""
    rng = np.random.default_rng(7)
    I = random_inertia(rng)
    H = np.array([800.0, 0.0, 0.0])
    layout = StateLayout()
    params = DynamicsParams(layout=layout, constants=inertia_constants(I, H))
    omegas = rng.normal(0.0, 0.5, (4, 3))
    moments = rng.normal(0.0, 2000.0, (4, 3))
    X = np.stack([state_with(layout, I, o, m) for o, m in zip(omegas, moments)])
    got = angular_acceleration(X, params)
    assert got.shape == (4, 3)
    for k in range(4):
        np.testing.assert_allclose(got[k], euler_direct(I, omegas[k], moments[k], H), rtol=1e-10)


def test_engine_constants_c3_c7_c10():
    """With H along body x, C3 = Ixz H/Gamma, C7 = H/Iyy, C10 = Ixx H/Gamma; the other gyro terms vanish."""
    I = Inertia(Ixx=1421.0, Iyy=4067.0, Izz=4786.0, Ixz=120.0)
    H = 1205.0
    gamma = 1421.0 * 4786.0 - 120.0**2
    c = inertia_constants(I, (H, 0.0, 0.0))
    assert c.C3 == pytest.approx(120.0 * H / gamma, rel=1e-12)
    assert c.C7 == pytest.approx(H / 4067.0, rel=1e-12)
    assert c.C10 == pytest.approx(1421.0 * H / gamma, rel=1e-12)
    # q_dot = ... - r C7; p_dot = ... + q C3; r_dot = ... + q C10: nothing else from H along x
    mask = np.ones((3, 3), bool)
    mask[0, 1] = mask[1, 2] = mask[2, 1] = False
    np.testing.assert_allclose(c.gyro[mask], 0.0, atol=1e-15)
    assert c.gyro[1, 2] == pytest.approx(-H / 4067.0, rel=1e-12)


def test_no_engine_constants_vanish():
    """Without rotating parts C3 = C7 = C10 = 0 (the sailplane)."""
    c = inertia_constants(builtin_aircraft("schweizer-2-32").inertia)
    assert c.C3 == 0.0 and c.C7 == 0.0 and c.C10 == 0.0
    assert not np.any(c.gyro)


def test_inertia_constants_printed_values():
    """C1..C11 equal the formulas printed under Eq. (2) of the paper for the DESIGN.md inertia."""
    A, B, C, E = 2508.0, 1491.0, 3932.0, 68.0
    G = A * C - E * E
    c = inertia_constants(Inertia(A, B, C, E))
    assert c.C1 == pytest.approx(E * (C + A - B) / G, rel=1e-14)
    assert c.C2 == pytest.approx((C * (B - C) - E * E) / G, rel=1e-14)
    assert c.C8 == pytest.approx((A * (A - B) + E * E) / G, rel=1e-14)
    assert c.C9 == pytest.approx(E * (B - C - A) / G, rel=1e-14)
    assert c.C4 == pytest.approx(68.0 / 2508.0, rel=1e-14)
    assert c.C5 == pytest.approx((3932.0 - 2508.0) / 1491.0, rel=1e-14)
    assert c.C6 == pytest.approx(68.0 / 1491.0, rel=1e-14)
    assert c.C11 == pytest.approx(68.0 / 3932.0, rel=1e-14)
    assert math.isclose(Inertia(2508.0, 1491.0, 3932.0, 68.0).gamma, 2508.0 * 3932.0 - 68.0**2)


def test_angular_accelerometers_are_present_only_when_declared():
    """No sensors.angular_accelerometer section: none installed (sigma None); the section round-trips."""
    d = aircraft_to_dict(builtin_aircraft())
    assert d["sensors"]["angular_accelerometer"] == {"sigma": 0.05}
    del d["sensors"]["angular_accelerometer"]
    ac = aircraft_from_dict(d)
    assert ac.sensors.angular_accelerometer_sigma is None
    assert "angular_accelerometer" not in aircraft_to_dict(ac)["sensors"]
