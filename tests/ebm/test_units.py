"""Tests of ebm.units: the fixed list of accepted units and their conversions to SI.

Truth values are the exact definitions of the units (international foot and
pound, knot = 1852 m / h, standard gravity), not the module's own constants.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ebm.units import SI_UNIT, UNITS, UnitError, from_si, lookup, to_si, units_of

# (unit, quantity, SI value of one unit) from the unit definitions.
KNOWN = [
    ("kt", "speed", 1852.0 / 3600.0),
    ("ft", "length", 0.3048),
    ("g", "acceleration", 9.80665),
    ("deg", "angle", math.pi / 180.0),
    ("ft/s", "speed", 0.3048),
    ("ft/s^2", "acceleration", 0.3048),
    ("mph", "speed", 0.44704),
    ("km/h", "speed", 1.0 / 3.6),
    ("km", "length", 1000.0),
    ("ms", "time", 0.001),
    ("deg/s", "angular_rate", math.pi / 180.0),
    ("deg/s^2", "angular_acceleration", math.pi / 180.0),
    ("rpm", "angular_rate", 2.0 * math.pi / 60.0),
    ("lb", "mass", 0.45359237),
    ("lbf", "force", 0.45359237 * 9.80665),
    ("slug", "mass", 14.593902937206364),  # lbf / (ft/s^2) = 0.45359237 * 9.80665 / 0.3048
    ("lbf*ft", "moment", 0.45359237 * 9.80665 * 0.3048),
    ("hPa", "pressure", 100.0),
    ("%", "dimensionless", 0.01),
]


def test_knot_is_exactly_1852_over_3600():
    """1 kt converts to exactly 1852/3600 m/s, and 100 kt to 51.444... m/s."""
    assert lookup("kt", "speed").factor == 1852.0 / 3600.0
    assert float(to_si(1.0, "kt")) == 1852.0 / 3600.0
    assert float(to_si(100.0, "kt")) == pytest.approx(51.444444444444444, rel=1e-15)


def test_foot_g_and_degree_exact():
    """1 ft = 0.3048 m, 1 g = 9.80665 m/s^2 and 1 deg = pi/180 rad exactly."""
    assert float(to_si(1.0, "ft")) == 0.3048
    assert float(to_si(1.0, "g")) == 9.80665
    assert float(to_si(1.0, "deg")) == math.pi / 180.0
    assert float(to_si(180.0, "deg")) == pytest.approx(math.pi, rel=1e-15)


@pytest.mark.parametrize("name, quantity, si", KNOWN, ids=[k[0] for k in KNOWN])
def test_known_factor(name, quantity, si):
    """Each unit's SI value matches its definition and the unit belongs to the expected quantity."""
    u = lookup(name, quantity)
    assert u.name == name
    assert u.quantity == quantity
    assert u.factor == pytest.approx(si, rel=1e-12)


def test_si_units_have_factor_one():
    """The SI unit of every quantity is accepted, belongs to that quantity and converts with factor 1."""
    for quantity, name in SI_UNIT.items():
        u = lookup(name, quantity)
        assert u.factor == 1.0
        assert units_of(quantity)[0] == name


def test_to_si_and_from_si_arrays():
    """to_si and from_si work elementwise on arrays: 0, 1000, -2000 ft <-> m."""
    m = to_si([0.0, 1000.0, -2000.0], "ft")
    np.testing.assert_allclose(m, [0.0, 304.8, -609.6], rtol=1e-15)
    np.testing.assert_allclose(from_si([0.0, 304.8, -609.6], "ft"), [0.0, 1000.0, -2000.0], rtol=1e-15)


def test_lookup_unknown_unit_lists_accepted_units():
    """An unknown unit raises UnitError naming it and listing every accepted unit."""
    with pytest.raises(UnitError) as ei:
        lookup("furlong/s")
    msg = str(ei.value)
    assert "'furlong/s'" in msg
    for name in ("m/s", "kt", "deg", "ft"):
        assert name in msg


def test_lookup_unknown_unit_for_quantity_lists_that_quantitys_units():
    """An unknown unit asked for a quantity lists that quantity's units (m/s, ft/s, kt for speed)."""
    with pytest.raises(UnitError) as ei:
        lookup("furlong/s", "speed")
    msg = str(ei.value)
    assert "'furlong/s'" in msg and "speed" in msg
    for name in ("m/s", "ft/s", "kt"):
        assert name in msg


def test_lookup_wrong_quantity_names_both_quantities():
    """A unit of another quantity (m/s for an angle) raises UnitError listing rad and deg."""
    with pytest.raises(UnitError) as ei:
        lookup("m/s", "angle")
    msg = str(ei.value)
    assert "'m/s'" in msg and "speed" in msg and "angle" in msg
    assert "rad" in msg and "deg" in msg


def test_conversion_refuses_unknown_unit():
    """to_si and from_si raise UnitError for a unit that is not in the table (no silent factor 1)."""
    with pytest.raises(UnitError):
        to_si(1.0, "degC")
    with pytest.raises(UnitError):
        from_si(1.0, "knots")
    with pytest.raises(UnitError):
        to_si(1.0, "deg", "speed")


def test_unit_error_is_value_error():
    """UnitError is a ValueError, so callers that catch ValueError see it."""
    assert issubclass(UnitError, ValueError)


_sane = st.one_of(
    st.just(0.0),
    st.floats(min_value=1e-100, max_value=1e100, allow_nan=False, allow_infinity=False),
    st.floats(min_value=-1e100, max_value=-1e-100, allow_nan=False, allow_infinity=False),
)


@pytest.mark.parametrize("name", sorted(UNITS))
@settings(derandomize=True, database=None, max_examples=60, deadline=None)
@given(x=_sane)
def test_round_trip_property(name, x):
    """from_si(to_si(x, u), u) equals x within 1e-12 relative for every unit u and finite x."""
    y = float(from_si(to_si(x, name), name))
    assert math.isclose(y, x, rel_tol=1e-12, abs_tol=0.0)
