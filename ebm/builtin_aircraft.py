"""Built-in aircraft: the Schweizer SGS 2-32 sailplane of the paper (default) and the Navion.

Values come from ``reference/aircraft.md`` and ``aircraft_params.json`` of the
project; each carries its source in a comment.  Ref. 3 of the paper (the
thesis with the real inertia and sensor data) was not found, so the 2-32's
inertia and all sensor installations are estimates, flagged as such.

``builtin_aircraft(name)`` returns a validated :class:`~ebm.aircraft.Aircraft`;
``BUILTIN_AIRCRAFT`` lists the names.
"""
from __future__ import annotations

import copy
import math

from .aircraft import Aircraft, aircraft_from_dict
from .units import FT, G0, LBF, SLUG

__all__ = ["BUILTIN_AIRCRAFT", "DEFAULT_AIRCRAFT", "builtin_aircraft", "builtin_aircraft_dict"]

_DEG = math.pi / 180.0

_SCHWEIZER_2_32 = {
    "version": 1,
    "name": "Schweizer SGS 2-32",
    # 1,340 lbf max gross weight of the early 2-32 (MS Flight Simulator Handbook, J. Stern,
    # "Glider Checkout" spec list); the EBM test weight is unknown.
    "mass": 1340.0 * LBF / G0,  # 607.8 kg
    "inertia": {
        # Estimated by component build-up (Hoff, Gratton & Gee, Technical Soaring), cross-checked
        # with the SGS 1-36 of JSBSim scaled by wing mass x span^2 (reference/aircraft.md, section 1).
        "Ixx": 1850.0 * SLUG * FT**2,  # 1,850 slug ft^2 = 2,508 kg m^2 (estimated)
        "Iyy": 1100.0 * SLUG * FT**2,  # 1,100 slug ft^2 = 1,491 kg m^2 (estimated)
        "Izz": 2900.0 * SLUG * FT**2,  # 2,900 slug ft^2 = 3,932 kg m^2, ~Ixx + Iyy of a flat planform (estimated)
        "Ixz": 50.0 * SLUG * FT**2,  # 50 slug ft^2 = 68 kg m^2, principal axis ~2 deg off body x (estimated)
    },
    "wing_area": 180.0 * FT**2,  # 180 ft^2 = 16.72 m^2 (Wikipedia "Schweizer SGS 2-32"; MSFS Handbook)
    "span": 57.0 * FT,  # 57 ft = 17.37 m (Wikipedia; MSFS Handbook)
    "chord": 3.3 * FT,  # mean aerodynamic chord 3.3 ft = 1.006 m, straight taper 0.45 assumed (estimated)
    # Moment reference at 25 % MAC with the centre of mass at 30 % MAC (cg_station 0.3, estimated):
    # the reference lies 0.05 MAC ahead of the centre of mass.
    "aero_reference": [0.05 * 3.3 * FT, 0.0, 0.0],
    # Sailplane: no rotating engine parts, C3 = C7 = C10 = 0 (paper, Eq. 2).
    "engine_angular_momentum": [0.0, 0.0, 0.0],
    "controls": ["de", "da", "dr"],
    "sensors": {
        # Accelerometer cluster 0.5 ft ahead and 0.5 ft below the cg (placeholder, reference/aircraft.md);
        # sigma 0.3 ft/s^2 (placeholder).
        "accelerometer": {"position": [0.5 * FT, 0.0, 0.5 * FT], "sigma": 0.3 * FT},
        # Angular accelerometers: sigma of the DESIGN.md example.
        "angular_accelerometer": {"sigma": 0.05},
        "gyro": {"sigma": 0.003},  # 0.003 rad/s (placeholder, reference/aircraft.md)
        # Air-data probe on a boom 13 ft ahead of the cg (placeholder); sigma 0.5 ft/s (placeholder).
        "airspeed": {"position": [13.0 * FT, 0.0, 0.0], "sigma": 0.5 * FT},
        # The paper's vanes: alpha on the right and left wing, beta on the right wing (paper, Eqs. 14-17);
        # positions of the DESIGN.md example, sigma 0.25 deg (placeholder).
        "vanes": {
            "alpha_r": {"kind": "alpha", "position": [1.0, 7.0, 0.0], "sigma": 0.25 * _DEG},
            "alpha_l": {"kind": "alpha", "position": [1.0, -7.0, 0.0], "sigma": 0.25 * _DEG},
            "beta_r": {"kind": "beta", "position": [1.0, 7.0, 0.0], "sigma": 0.25 * _DEG},
        },
        "altimeter": {"sigma": 1.0},  # [m] DESIGN.md example
        # Attitude reference (used only with filter.use_attitude_reference): 0.2 deg (reference/aircraft.md).
        "attitude": {"sigma": 0.2 * _DEG},
    },
    "filter": {},
    "notes": {
        "source": "reference/aircraft.md and aircraft_params.json; Ref. 3 of the paper not found",
        "estimated": "inertia, chord (MAC), cg and all sensor positions and sigmas",
    },
}

_NAVION = {
    "version": 1,
    "name": "Ryan Navion",
    # 2,750 lbf (Teper 1969, NASA CR-96008, via Nelson, Flight Stability and Automatic Control).
    "mass": 2750.0 * LBF / G0,  # 1,247 kg
    "inertia": {
        # Teper 1969 via Nelson; two transcriptions agree within 1 % (reference/aircraft.md, section 2).
        "Ixx": 1048.0 * SLUG * FT**2,  # 1,421 kg m^2
        "Iyy": 3000.0 * SLUG * FT**2,  # 4,067 kg m^2
        "Izz": 3530.0 * SLUG * FT**2,  # 4,786 kg m^2
        "Ixz": 0.0,  # Teper 1969
    },
    "wing_area": 184.0 * FT**2,  # 184 ft^2 = 17.09 m^2 (Teper 1969 / Nelson)
    "span": 33.4 * FT,  # 33.4 ft = 10.18 m (Teper 1969 / Nelson)
    "chord": 5.7 * FT,  # 5.7 ft = 1.74 m (Teper 1969 / Nelson)
    "aero_reference": [0.0, 0.0, 0.0],  # Nelson's derivatives are about the cg
    # Continental E-185 at 2,300 rpm with ~5 kg m^2 rotating inertia (estimated): H = I * Omega
    # = 5.0 * 240.9 = 1,205 kg m^2/s along +x_b (clockwise seen from the cockpit).
    "engine_angular_momentum": [1205.0, 0.0, 0.0],
    "controls": ["de", "da", "dr"],
    "sensors": {
        # No published flight-test installation: placeholders (cluster near the cg, a right
        # wing-tip boom with one alpha and one beta vane and the air-data probe).
        "accelerometer": {"position": [0.3, 0.0, 0.1], "sigma": 0.3 * FT},
        "angular_accelerometer": {"sigma": 0.05},
        "gyro": {"sigma": 0.003},
        "airspeed": {"position": [1.8, 5.1, 0.0], "sigma": 0.5 * FT},
        "vanes": {
            "alpha_boom": {"kind": "alpha", "position": [1.5, 5.1, 0.0], "sigma": 0.25 * _DEG},
            "beta_boom": {"kind": "beta", "position": [1.5, 5.1, 0.0], "sigma": 0.25 * _DEG},
        },
        "altimeter": {"sigma": 1.0},
        "attitude": {"sigma": 0.2 * _DEG},
    },
    "filter": {},
    "notes": {
        "source": "Teper 1969 (NASA CR-96008) via Nelson; reference/aircraft.md section 2",
        "estimated": "engine angular momentum and all sensor positions and sigmas",
    },
}

_BUILTIN = {"schweizer-2-32": _SCHWEIZER_2_32, "navion": _NAVION}
#: Names accepted by :func:`builtin_aircraft` (and ``--aircraft NAME``).
BUILTIN_AIRCRAFT: tuple[str, ...] = tuple(_BUILTIN)
#: The paper's sailplane.
DEFAULT_AIRCRAFT = "schweizer-2-32"


def builtin_aircraft_dict(name: str = DEFAULT_AIRCRAFT) -> dict:
    """The Aircraft file v1 object of a built-in aircraft (a fresh copy)."""
    try:
        return copy.deepcopy(_BUILTIN[name])
    except KeyError:
        raise KeyError(f"no built-in aircraft '{name}' (built-in: {', '.join(BUILTIN_AIRCRAFT)})") from None


def builtin_aircraft(name: str = DEFAULT_AIRCRAFT) -> Aircraft:
    """A validated built-in :class:`~ebm.aircraft.Aircraft`: 'schweizer-2-32' (default) or 'navion'."""
    return aircraft_from_dict(builtin_aircraft_dict(name), source=f"built-in aircraft '{name}'")
