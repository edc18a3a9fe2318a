"""Units: the one fixed list of unit names the product accepts at its edges.

Inside ``ebm`` every quantity is SI with angles in radians.  Files may carry
other units, written in brackets after a column name (``V [kt]``); this
module converts them.  Conversions are linear (``si = value * factor``);
affine units such as degrees Celsius are deliberately absent.

Each unit belongs to one *quantity* (angle, rate, length, ...).  A canonical
log channel accepts only units of its quantity, so ``alpha_r [m/s]`` is an
error rather than a silent mix-up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Unit",
    "UNITS",
    "SI_UNIT",
    "UnitError",
    "lookup",
    "to_si",
    "from_si",
    "units_of",
    "FT",
    "KT",
    "G0",
    "LBF",
    "SLUG",
    "MPH",
    "display",
]

# Exact conversion constants (international foot, knot, standard gravity).
FT = 0.3048  # [m]
KT = 1852.0 / 3600.0  # [m/s]
MPH = 1609.344 / 3600.0  # [m/s]
G0 = 9.80665  # [m/s^2] standard gravity (also the unit "g")
LBF = 4.4482216152605  # [N]
SLUG = LBF / FT  # [kg] = 14.5939...


class UnitError(ValueError):
    """A unit name that is unknown or belongs to another quantity."""


@dataclass(frozen=True)
class Unit:
    """One accepted unit: ``si = value * factor`` in :data:`SI_UNIT` of its quantity."""

    name: str
    quantity: str
    factor: float


#: SI unit of each quantity (what ``ebm`` uses inside).
SI_UNIT: dict[str, str] = {
    "time": "s",
    "length": "m",
    "speed": "m/s",
    "acceleration": "m/s^2",
    "angle": "rad",
    "angular_rate": "rad/s",
    "angular_acceleration": "rad/s^2",
    "force": "N",
    "moment": "N*m",
    "mass": "kg",
    "pressure": "Pa",
    "temperature": "K",
    "frequency": "Hz",
    "density": "kg/m^3",
    "dimensionless": "-",
}

_TABLE: tuple[Unit, ...] = (
    Unit("s", "time", 1.0),
    Unit("ms", "time", 1e-3),
    Unit("m", "length", 1.0),
    Unit("km", "length", 1e3),
    Unit("ft", "length", FT),
    Unit("m/s", "speed", 1.0),
    Unit("ft/s", "speed", FT),
    Unit("kt", "speed", KT),
    Unit("km/h", "speed", 1e3 / 3600.0),
    Unit("mph", "speed", MPH),
    Unit("m/s^2", "acceleration", 1.0),
    Unit("ft/s^2", "acceleration", FT),
    Unit("g", "acceleration", G0),
    Unit("rad", "angle", 1.0),
    Unit("deg", "angle", np.pi / 180.0),
    Unit("rad/s", "angular_rate", 1.0),
    Unit("deg/s", "angular_rate", np.pi / 180.0),
    Unit("rpm", "angular_rate", 2.0 * np.pi / 60.0),
    Unit("rad/s^2", "angular_acceleration", 1.0),
    Unit("deg/s^2", "angular_acceleration", np.pi / 180.0),
    Unit("N", "force", 1.0),
    Unit("kN", "force", 1e3),
    Unit("lbf", "force", LBF),
    Unit("N*m", "moment", 1.0),
    Unit("lbf*ft", "moment", LBF * FT),
    Unit("kg", "mass", 1.0),
    Unit("lb", "mass", 0.45359237),
    Unit("slug", "mass", SLUG),
    Unit("Pa", "pressure", 1.0),
    Unit("hPa", "pressure", 100.0),
    Unit("kPa", "pressure", 1e3),
    Unit("K", "temperature", 1.0),
    Unit("Hz", "frequency", 1.0),
    Unit("kg/m^3", "density", 1.0),
    Unit("slug/ft^3", "density", SLUG / FT**3),
    Unit("-", "dimensionless", 1.0),
    Unit("1", "dimensionless", 1.0),
    Unit("%", "dimensionless", 0.01),
)

#: Every accepted unit by name.
UNITS: dict[str, Unit] = {u.name: u for u in _TABLE}


def units_of(quantity: str) -> list[str]:
    """Names of the accepted units of ``quantity``, SI first."""
    return [u.name for u in _TABLE if u.quantity == quantity]


def lookup(name: str, quantity: str | None = None) -> Unit:
    """The :class:`Unit` called ``name``; checks its quantity when given.

    Raises
    ------
    UnitError
        ``name`` is not in the table, or is a unit of another quantity.  The
        message lists the accepted alternatives.
    """
    unit = UNITS.get(name)
    if unit is None:
        if quantity is not None:
            accepted = ", ".join(units_of(quantity))
            raise UnitError(f"unknown unit '{name}' (accepted for {quantity.replace('_', ' ')}: {accepted})")
        raise UnitError(f"unknown unit '{name}' (accepted: {', '.join(UNITS)})")
    if quantity is not None and unit.quantity != quantity:
        accepted = ", ".join(units_of(quantity))
        raise UnitError(
            f"unit '{name}' is a {unit.quantity.replace('_', ' ')} unit, "
            f"expected {quantity.replace('_', ' ')} ({accepted})"
        )
    return unit


def to_si(values, name: str, quantity: str | None = None) -> np.ndarray:
    """Convert ``values`` given in unit ``name`` to SI (float array)."""
    return np.asarray(values, dtype=float) * lookup(name, quantity).factor


def from_si(values, name: str, quantity: str | None = None) -> np.ndarray:
    """Convert SI ``values`` to unit ``name`` (float array)."""
    return np.asarray(values, dtype=float) / lookup(name, quantity).factor


#: SI units a flight-test engineer reads in others (terminal and report page): SI unit -> (factor, shown unit)
_DISPLAY = {"rad": (180 / np.pi, "deg"), "rad/s": (180 / np.pi, "deg/s"), "rad/s^2": (180 / np.pi, "deg/s^2"),
            "-": (100.0, "%")}


def display(value, unit: str) -> tuple[float | None, str]:
    """``value`` (SI, ``unit``) in the unit it is shown in (degrees for radians, percent for a ratio) and that
    unit; None stays None."""
    factor, shown = _DISPLAY.get(unit, (1.0, unit))
    return (None if value is None else float(value) * factor), shown
