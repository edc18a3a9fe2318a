"""International Standard Atmosphere (ISO 2533 / ICAO), troposphere and lower stratosphere.

Used for the air density in the dynamic pressure of Eq. (2) and the
coefficient history ("density computed from the smoothed estimates of h").
Valid from -2 km to 20 km geopotential altitude; altitude is taken as
geopotential (the difference is below 0.2 % in density up to 6 km).
"""
from __future__ import annotations

import numpy as np

__all__ = ["isa", "density", "RHO0", "G0_ISA", "R_AIR"]

T0 = 288.15  # [K] sea-level temperature
P0 = 101325.0  # [Pa] sea-level pressure
RHO0 = 1.225  # [kg/m^3] sea-level density
G0_ISA = 9.80665  # [m/s^2]
R_AIR = 287.05287  # [J/(kg K)] specific gas constant of air
LAPSE = -0.0065  # [K/m] troposphere lapse rate
H_TROPOPAUSE = 11000.0  # [m]
T11 = T0 + LAPSE * H_TROPOPAUSE  # 216.65 K
P11 = P0 * (T11 / T0) ** (-G0_ISA / (LAPSE * R_AIR))


def isa(h_m, check: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Temperature [K], pressure [Pa] and density [kg/m^3] at altitude ``h_m`` [m].

    ``check=False`` skips the range check (inner loops that checked once).

    Raises
    ------
    ValueError
        Any altitude outside -2,000 m .. 20,000 m (or not finite).
    """
    h = np.asarray(h_m, dtype=float)
    if check and (not np.all(np.isfinite(h)) or np.any(h < -2000.0) or np.any(h > 20000.0)):
        bad = h[~(np.isfinite(h) & (h >= -2000.0) & (h <= 20000.0))].ravel()[0]
        raise ValueError(f"altitude {bad} m is outside the ISA range -2000 m .. 20000 m")
    tropo = h <= H_TROPOPAUSE
    T = np.where(tropo, T0 + LAPSE * h, T11)
    p_tropo = P0 * (np.where(tropo, T, T0) / T0) ** (-G0_ISA / (LAPSE * R_AIR))
    p_strato = P11 * np.exp(-G0_ISA * (h - H_TROPOPAUSE) / (R_AIR * T11))
    p = np.where(tropo, p_tropo, p_strato)
    return T, p, p / (R_AIR * T)


def density(h_m, check: bool = True) -> np.ndarray:
    """ISA air density [kg/m^3] at altitude ``h_m`` [m]."""
    return isa(h_m, check)[2]
