"""The validation simulation (paper, "Model Validation"): a 6-DOF flight of the identified model.

"The simulation model starts with the measured initial condition and is
driven by the measured input.  The ensuing state vector time history is
transformed into a measurement vector history so that it can be compared with
the flight data."

The rigid body is Eqs. (2)-(5) of :mod:`ebm.dynamics` (u, v, w, p, q, r, the
quaternion and z), with the specific forces and moments X..N given at every
instant by the identified model (:class:`ebm.model.AeroModel`) through the
definitions under Eq. (2), instead of by the Gauss-Markov states.  It starts
from the smoothed state at the first sample and is driven by the logged
controls (linear between samples); fourth-order Runge-Kutta with
``substeps`` steps per sample.  An ``alpha_dot_hat`` term is resolved by one
fixed-point pass (alpha_dot from the forces without it, then again).

The predicted measurements are ``h`` of :mod:`ebm.measurements` at the
simulated states, with the smoothed sensor calibrations.  A flight that
leaves the envelope (airspeed below 3 m/s, |alpha| beyond 90 deg, a
non-finite state) stops there, and the result says when.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dynamics, measurements
from .aircraft import Aircraft
from .atmosphere import density
from .coefficients import COEFFICIENTS, engine_load_history
from .frames import quat_from_euler, quat_normalize
from .model import AeroModel

__all__ = ["Simulation", "simulate_model", "fly_model", "trim_model", "ModelTrim"]


@dataclass(frozen=True)
class Simulation:
    """A validation flight: ``t`` (N,), ``x`` (N, n) estimation-layout states (X..N from the model),
    ``y`` (N, m) predicted measurements in ``channels``; ``stopped_at`` the time it left the envelope, or None."""

    name: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    channels: tuple[str, ...]
    stopped_at: float | None
    message: str


def _with_model_forces(model: AeroModel, aircraft: Aircraft, S, x_base, xk, control_values, alpha_dot,
                       loads=None) -> np.ndarray:
    """``x_base`` with the kinematic states ``xk`` and X..N from the model there (controls [rad], alpha_dot [rad/s];
    ``loads`` (6,) the engines' force [N] and moment about the centre of mass [N m], added)."""
    b, c_ = aircraft.span, aircraft.chord
    x = x_base.copy()  # calibrations (random constants) carried through
    x[0:S.ZPOS + 1] = xk
    u, v, w = xk[S.VEL]
    p, q, r = xk[S.RATES]
    V = float(np.sqrt(u * u + v * v + w * w))
    rho = float(density(-xk[S.ZPOS], check=False))
    pts = {"alpha": np.arctan2(w, u), "beta": np.arcsin(np.clip(v / V, -1, 1)),
           "p_hat": p * b / (2 * V), "q_hat": q * c_ / (2 * V), "r_hat": r * b / (2 * V),
           "alpha_dot_hat": alpha_dot * c_ / (2 * V)}
    pts.update(control_values)
    C = model.evaluate_one({k: float(v_) for k, v_ in pts.items()})
    coeffs = np.array([C[k] for k in COEFFICIENTS])
    x[S.FM] = dynamics.specific_forces_moments(coeffs, 0.5 * rho * V * V, aircraft, loads)
    x[S.GM.start:S.GM.stop][1::3] = 0.0  # the derivative states play no part here
    x[S.GM.start:S.GM.stop][2::3] = 0.0
    return x


@dataclass(frozen=True)
class ModelTrim:
    """A steady wings-level straight flight of an identified model: ``x`` the estimation-layout state
    (calibrations zero), ``controls`` [rad], ``alpha``, ``theta`` [rad], ``V`` [m/s], ``h`` [m];
    ``residual`` the largest |u_dot|, |w_dot| [m/s^2] or |q_dot| [rad/s^2] left."""

    x: np.ndarray
    controls: dict
    alpha: float
    theta: float
    V: float
    h: float
    residual: float


def trim_model(model: AeroModel, aircraft: Aircraft, V: float, h: float, layout=None, guess_alpha: float = 0.08) -> ModelTrim:
    """Trim ``model`` for steady wings-level flight at true airspeed ``V`` [m/s] and altitude ``h`` [m].

    Solves alpha, elevator and pitch attitude for zero u_dot, w_dot, q_dot with
    zero sideslip, rates and other controls (no thrust: a glide, or level
    flight where the model's CX holds the thrust).  The lateral equations are
    not trimmed: a folded model's lateral coefficients need not vanish at zero
    sideslip, so a small lateral drift may remain.

    Raises
    ------
    ValueError
        The solver found no trim (names V, h and where it stopped); the model has no 'de'.
    """
    from scipy import optimize

    S = aircraft.layout if layout is None else layout
    if "de" not in model.variables:
        raise ValueError("the model does not use 'de': it cannot be trimmed in pitch")
    params = dynamics.DynamicsParams.from_aircraft(aircraft, S)
    zero = {c: 0.0 for c in model.controls if c in model.variables}

    def state(z):
        alpha, de, theta = z
        xk = np.zeros(S.ZPOS + 1)
        xk[S.VEL] = V * np.cos(alpha), 0.0, V * np.sin(alpha)
        xk[S.QUAT] = quat_from_euler(0.0, theta, 0.0)
        xk[S.ZPOS] = -h
        return _with_model_forces(model, aircraft, S, np.zeros(S.n), xk, {**zero, "de": float(de)}, 0.0)

    def residual(z):
        xd = dynamics.f(0.0, state(z), None, params)
        return np.array([xd[S.IU], xd[S.IW], xd[S.IQ]])

    sol = optimize.root(residual, np.array([guess_alpha, 0.0, guess_alpha - 0.05]), method="hybr",
                        options={"xtol": 1e-13})
    res = float(np.max(np.abs(residual(sol.x))))
    alpha, de, theta = (float(v) for v in sol.x)
    if not sol.success or res > 1e-8:
        raise ValueError(f"no trim of the model at V = {V:.2f} m/s, h = {h:.0f} m (solver: {sol.message.strip()}; "
                         f"alpha {np.degrees(alpha):.2f} deg, de {np.degrees(de):.2f} deg, residual {res:.2g})")
    return ModelTrim(state(sol.x), {**zero, "de": de}, alpha, theta, float(V), float(h), res)


def left_envelope(at: float) -> str:
    """The message of a validation flight that left the envelope after ``at`` [s]."""
    return f"the simulated flight left the envelope (V < 3 m/s, |alpha| > 90 deg or not finite) after t = {at:.2f} s"


def fly_model(model: AeroModel, aircraft: Aircraft, x0, t, controls, control_t=None, layout=None,
              substeps: int = 2, reference: bool = False, loads=None) -> tuple[np.ndarray, float | None, str]:
    """Fly ``model`` from state ``x0`` through the sample times ``t`` [s] with the given control histories.

    Parameters
    ----------
    x0 : ndarray, shape (n,)
        Estimation-layout state at ``t[0]`` (``layout``, default the aircraft's);
        its kinematic part (u, v, w, p, q, r, quaternion, z) starts the flight,
        the rest (calibrations) is carried into every output state unchanged.
    controls : mapping of name -> ndarray
        Control histories [rad] sampled at ``control_t`` (default ``t``), linear between samples.
    substeps : int
        Fourth-order Runge-Kutta steps per interval of ``t``.
    loads : ndarray, shape (len(control_t), 6), optional
        The engines' force [N] and moment about the centre of mass [N m] at ``control_t``
        (:func:`ebm.coefficients.engine_load_history`), linear between samples, added to the model's.

    Returns
    -------
    xs : ndarray, shape (N, n)
        The states at ``t`` with X..N from the model (the Gauss-Markov derivative
        states zero); NaN rows after the flight left the envelope.
    stopped_at : float or None
        The last time inside the envelope (V >= 3 m/s, |alpha| <= 90 deg, finite), or None.
        A model without a fit for some coefficient in every subspace is not flown: all rows NaN,
        ``stopped_at`` the first time, and the message names the coefficients.
    message : str

    The loop runs compiled (:mod:`ebm.fastsim`); ``reference=True`` runs it in Python, step for step
    the same (the tests hold the two equal).
    """
    unfitted = model.unfitted()
    if unfitted:  # nothing to fly with: a coefficient the model cannot give anywhere
        t = np.asarray(t, dtype=float)
        reasons = sorted({r for why in unfitted.values() for r in why})
        return (np.full((t.size, np.asarray(x0).size), np.nan), float(t[0]),
                f"not flown: no subspace has a fit for {', '.join(unfitted)} ({', '.join(reasons)}; "
                f"see the fits' messages)")
    if not reference:
        from .fastsim import fly_compiled

        return fly_compiled(model, aircraft, x0, t, controls, control_t=control_t, layout=layout, substeps=substeps,
                            loads=loads)
    S = aircraft.layout if layout is None else layout
    params = dynamics.DynamicsParams.from_aircraft(aircraft, S)
    t = np.asarray(t, dtype=float)
    tc = t if control_t is None else np.asarray(control_t, dtype=float)
    ctrl = {c: np.asarray(v, dtype=float) for c, v in controls.items()}
    x_base = np.asarray(x0, dtype=float)
    kin = slice(0, S.ZPOS + 1)

    load_hist = None if loads is None else np.asarray(loads, dtype=float)

    def full_state(xk, tk, alpha_dot):
        """The estimation-layout state with X..N from the model at (xk, tk)."""
        at = None if load_hist is None else np.array([np.interp(tk, tc, load_hist[:, j]) for j in range(6)])
        return _with_model_forces(model, aircraft, S, x_base, xk,
                                  {k: float(np.interp(tk, tc, v_)) for k, v_ in ctrl.items()}, alpha_dot, at)

    uses_alpha_dot = "alpha_dot_hat" in model.variables

    def rates(xk, tk):
        x = full_state(xk, tk, 0.0)
        xd = dynamics.f(0.0, x, None, params)
        if uses_alpha_dot:
            u, _, w = xk[S.VEL]
            ud, _, wd = xd[S.VEL]
            x = full_state(xk, tk, (u * wd - w * ud) / (u * u + w * w))
            xd = dynamics.f(0.0, x, None, params)
        return xd[kin], x

    def inside(xk) -> bool:
        u, v, w = xk[S.VEL]
        V = np.sqrt(u * u + v * v + w * w)
        return bool(np.all(np.isfinite(xk)) and V >= 3.0 and abs(np.arctan2(w, u)) <= np.pi / 2)

    N = t.size
    xs = np.full((N, S.n), np.nan)
    xk = x_base[kin].copy()
    stopped, message = None, "flew the whole maneuver"
    with np.errstate(all="ignore"):  # a model that blows up is detected below and reported, not warned about
        for k in range(N):
            if inside(xk):
                d, x_full = rates(xk, t[k])
            if not inside(xk) or not np.all(np.isfinite(x_full)):
                stopped = float(t[k - 1] if k else t[0])
                message = left_envelope(stopped)
                break
            xs[k] = x_full
            if k == N - 1:
                break
            h = (t[k + 1] - t[k]) / substeps
            tt = t[k]
            for step in range(substeps):
                k1 = d if step == 0 else rates(xk, tt)[0]
                k2 = rates(xk + 0.5 * h * k1, tt + 0.5 * h)[0]
                k3 = rates(xk + 0.5 * h * k2, tt + 0.5 * h)[0]
                k4 = rates(xk + h * k3, tt + h)[0]
                xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
                if not inside(xk):
                    break
                xk[S.QUAT] = quat_normalize(xk[S.QUAT])
                tt += h
    return xs, stopped, message


def simulate_model(model: AeroModel, aircraft: Aircraft, sh, substeps: int = 2, reference: bool = False) -> Simulation:
    """Fly ``model`` through the controls of smoothed history ``sh``'s maneuver, from its first smoothed state
    (``reference``: the Python loop of :func:`fly_model`)."""
    S = sh.layout
    mm = measurements.measurement_model(aircraft, sh.channels, S)
    m = sh.maneuver
    controls = {c: m[c] for c in model.controls if c in m}
    t = sh.t
    N = t.size
    xs, stopped, message = fly_model(model, aircraft, sh.x[0], t, controls, control_t=m.t, layout=S, substeps=substeps,
                                     reference=reference, loads=engine_load_history(m, aircraft))
    good = np.isfinite(xs).all(axis=1)
    y = np.full((N, mm.n), np.nan)
    if good.any():
        y[good] = measurements.h(0.0, xs[good], None, mm)
    return Simulation(sh.name, t, xs, y, mm.channels, stopped, message)
