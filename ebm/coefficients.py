"""Aerodynamic coefficients and regressors from a smoothed history (paper, "Multivariate Regression ...").

"Time histories of C_X, C_Y, C_Z, C_l, C_m, C_n are derived from the smoothed
estimates of X, Y, Z, L, M, and N with V computed from the smoothed estimates
of (u, v, w) and air density rho computed from the smoothed estimates of h."

* ``CX..Cn``: the inverse of the definitions under Eq. (2)
  (:func:`ebm.dynamics.coefficients_from_specific`), moments about the
  aircraft's ``aero_reference``; their standard deviations from those of X..N.
* ``alpha = atan2(w, u)``, ``beta = asin(v / V)`` (the usual definition, used
  in the model's tables) and ``beta_vane = atan2(v, u)`` (the paper's vane
  definition, Eq. 17).
* ``p_hat = p b / 2V``, ``q_hat = q c / 2V``, ``r_hat = r b / 2V`` from the
  smoothed rates, ``alpha_dot`` from the smoothed u_dot, w_dot of Eq. (2),
  ``alpha_dot_hat = alpha_dot c / 2V``.
* ``CL``, ``CD``, ``CC`` (lift, drag, side force) through the body-to-wind
  transformation ``(-CD, CC, -CL) = C_wb (CX, CY, CZ)``.
* the controls, as logged.

Engines (an extension of the paper, for powered aircraft): where the aircraft file lists engines,
their thrust (the log channels they name, :func:`engine_thrust`) is taken out of the smoothed forces
and moments before the coefficients are formed (:func:`ebm.dynamics.engine_loads`), so that the
coefficients are the airframe's alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .aircraft import Aircraft
from .atmosphere import density
from .dynamics import DynamicsParams, coefficients_from_specific, engine_loads, f, specific_moments_from_rates
from .frozen import FrozenMap
from .units import UnitError, to_si

__all__ = ["CoefficientHistory", "coefficient_history", "body_to_wind", "wind_to_body", "engine_thrust", "engine_load_history",
           "COEFFICIENTS", "LATERAL_ODD"]

#: The six body-axis coefficients.
COEFFICIENTS: tuple[str, ...] = ("CX", "CY", "CZ", "Cl", "Cm", "Cn")
#: Quantities that change sign with sideslip (mirrored when negative beta is folded onto |beta|).
LATERAL_ODD: tuple[str, ...] = ("beta", "beta_vane", "p_hat", "r_hat", "da", "dr", "CY", "Cl", "Cn", "CC")


def body_to_wind(CX, CY, CZ, alpha, beta):
    """Wind-axis lift, drag and side-force coefficients ``(CL, CD, CC)`` of body-axis ``CX, CY, CZ``.

    Inverse of :func:`wind_to_body`: ``(-CD, CC, -CL) = C_wb (CX, CY, CZ)``,
    wind axes rotated from body by alpha about y, then beta about z.
    """
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    xw = CX * ca * cb + CY * sb + CZ * sa * cb
    yw = -CX * ca * sb + CY * cb - CZ * sa * sb
    zw = -CX * sa + CZ * ca
    return -zw, -xw, yw


def wind_to_body(CL, CD, CC, alpha, beta):
    """Body-axis force coefficients from wind-axis lift, drag and side force.

    ``F_b = C_bw (-D, C, -L)`` with the wind axes rotated from body by alpha
    about y then beta about z (the transpose of :func:`body_to_wind`).
    """
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    CX = -CD * ca * cb - CC * ca * sb + CL * sa
    CY = -CD * sb + CC * cb
    CZ = -CD * sa * cb - CC * sa * sb - CL * ca
    return CX, CY, CZ


class ThrustError(ValueError):
    """A log that lacks, or gives in no force unit, the thrust of an engine its aircraft file lists."""


def engine_thrust(maneuver, aircraft: Aircraft) -> np.ndarray | None:
    """The thrust of each of ``aircraft``'s engines over ``maneuver``, shape (N, n_engines) [N], from the log
    channels the engines name (a force unit, or none: newtons); None for an aircraft without engines.

    Raises
    ------
    ThrustError
        A channel missing, in a unit that is not a force, or with missing samples.
    """
    if not aircraft.engines:
        return None
    cols = []
    for e in aircraft.engines:
        ch = e.thrust_channel
        if ch not in maneuver.channels:
            raise ThrustError(f"{maneuver.name}: no channel '{ch}', the thrust of engine '{e.name}' of "
                              f"'{aircraft.name}' (the aircraft file's engines[].thrust_channel)")
        unit = maneuver.units.get(ch, "") or "N"
        try:
            values = to_si(maneuver[ch], unit, "force")
        except UnitError as err:
            raise ThrustError(f"{maneuver.name}: thrust channel '{ch}' of engine '{e.name}': {err}") from None
        if not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise ThrustError(f"{maneuver.name}: thrust channel '{ch}' of engine '{e.name}' has no value at "
                              f"t = {maneuver.t[bad]:.3f} s (sample {bad + 1}); thrust is needed at every sample")
        cols.append(values)
    return np.stack(cols, axis=-1)


def engine_load_history(maneuver, aircraft: Aircraft) -> np.ndarray | None:
    """The engines' force [N] and moment about the centre of mass [N m] over ``maneuver``, shape (N, 6)
    (:func:`ebm.dynamics.engine_loads` of :func:`engine_thrust`); None without engines."""
    T = engine_thrust(maneuver, aircraft)
    return None if T is None else engine_loads(aircraft, T)


@dataclass(frozen=True)
class CoefficientHistory:
    """Coefficients and regressors of one maneuver, time first: every entry of ``data`` has shape (N,).

    ``data`` keys: t, alpha, beta, sigma_alpha, sigma_beta (their smoothed standard deviations [rad]), beta_vane, V, qbar, rho, p_hat, q_hat, r_hat, alpha_dot,
    alpha_dot_hat, CX..Cn, sigma_CX..sigma_Cn, CL, CD, CC, and one entry per control.
    """

    maneuver: str
    data: FrozenMap
    controls: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    @property
    def n(self) -> int:
        return len(self.data["t"])


def coefficient_history(sh, aircraft: Aircraft, mass_properties: Aircraft | None = None,
                        inputs: tuple[str, ...] = ()) -> CoefficientHistory:
    """The :class:`CoefficientHistory` of a smoothed history ``sh`` (:class:`ebm.estimation.SmoothedHistory`).

    ``aircraft`` is the one the filter ran with.  ``mass_properties``, when given, is an aircraft that
    differs from it in mass properties only (inertia, engine angular momentum, moment reference): the
    moments are then recomputed from the smoothed rates and angular accelerations (which do not depend
    on the inertia the filter assumed) with its Eq. (2), without filtering again.

    ``inputs`` are further log channels (not controls: a thrust or flap channel, in its logged unit) that
    become regressors beside the controls.
    """
    S = sh.layout
    x = sh.x
    u, v, w = x[:, S.VEL].T
    p, q, r = x[:, S.RATES].T
    V = np.sqrt(u * u + v * v + w * w)
    rho = density(-x[:, S.ZPOS], check=False)
    qbar = 0.5 * rho * V * V
    alpha = np.arctan2(w, u)
    beta = np.arcsin(np.clip(v / V, -1.0, 1.0))
    xdot = f(0.0, x, None, DynamicsParams.from_aircraft(aircraft, S))
    udot, _, wdot = xdot[:, S.VEL].T
    alpha_dot = (u * wdot - w * udot) / (u * u + w * w)
    fm = x[:, S.FM]
    if mass_properties is not None:
        omega = x[:, S.RATES]
        omega_dot = xdot[:, S.RATES]
        fm = np.concatenate([fm[:, :3], specific_moments_from_rates(
            omega, omega_dot, DynamicsParams.from_aircraft(mass_properties, S))], axis=1)
        aircraft = mass_properties
    loads = engine_load_history(sh.maneuver, aircraft)
    C = coefficients_from_specific(fm, qbar, aircraft, loads)
    # standard deviations: through the linear map fm -> C at fixed qbar (independent states assumed)
    sig_fm = sh.sigma[:, S.FM]
    J = np.stack([coefficients_from_specific(np.eye(6)[k] * np.ones((x.shape[0], 1)), qbar, aircraft) for k in range(6)], -1)
    sigma_C = np.sqrt(np.einsum("nij,nj->ni", J**2, sig_fm**2))
    # alpha's and beta's standard deviations, to first order from u, v, w's (independent states assumed):
    # the regression's excitation check compares each variable's spread in a subspace with them
    su, sv, sw = sh.sigma[:, S.VEL].T
    sigma_alpha = np.sqrt((u * sw) ** 2 + (w * su) ** 2) / (u * u + w * w)
    uw = np.sqrt(u * u + w * w)
    sigma_beta = np.sqrt((uw * sv) ** 2 + (v * u * su / uw) ** 2 + (v * w * sw / uw) ** 2) / (V * V)
    half = 0.5 / V
    data = {
        "t": sh.t, "alpha": alpha, "beta": beta, "sigma_alpha": sigma_alpha, "sigma_beta": sigma_beta, "beta_vane": np.arctan2(v, u), "V": V, "qbar": qbar, "rho": rho,
        "p_hat": p * aircraft.span * half, "q_hat": q * aircraft.chord * half, "r_hat": r * aircraft.span * half,
        "alpha_dot": alpha_dot, "alpha_dot_hat": alpha_dot * aircraft.chord * half,
    }
    for k, name in enumerate(COEFFICIENTS):
        data[name] = C[:, k]
        data[f"sigma_{name}"] = sigma_C[:, k]
    data["CL"], data["CD"], data["CC"] = body_to_wind(C[:, 0], C[:, 1], C[:, 2], alpha, beta)
    controls = tuple(c for c in tuple(aircraft.controls) + tuple(inputs) if c in sh.maneuver)
    for c in controls:
        data[c] = np.asarray(sh.maneuver[c], dtype=float)
    return CoefficientHistory(maneuver=sh.name, data=FrozenMap(data), controls=controls)
