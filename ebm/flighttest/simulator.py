"""The 6-DOF truth simulator: rigid body, quaternion attitude, truth aerodynamics, actuators, effects.

Written independently of the estimation model (:mod:`ebm.dynamics`): vector
form of Newton-Euler for a rigid body with a spinning rotor,

    v_dot     = F/m + C_bn g_n - omega x v
    omega_dot = I^-1 (M - omega x (I omega + H))
    q_dot     = 1/2 q (0, omega)                      (frames.py convention)
    pos_n_dot = C_bn^T v                              (calm air: air-relative = inertial)

with the aerodynamic force and moment of :class:`~ebm.flighttest.aero.SeparatedFlowAero`
(moments about the aero reference, transferred to the centre of mass by
``r_ref x F``), first-order actuators, and the hooks of concealed effects.
Integrated by fixed-step 4th-order Runge-Kutta at ``SimConfig.rate_hz``
(independent of the 20 Hz sampling, at least 100 Hz), commands held over
each step, the quaternion renormalised after every step.

Many maneuvers are integrated together: every array has a leading batch axis.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from math import radians
from ..frozen import FrozenMap

import numpy as np
from scipy import optimize

from ..aircraft import Aircraft
from ..atmosphere import density
from ..frames import quat_from_euler
from ..states import TruthLayout
from ..units import G0
from .aero import SeparatedFlowAero, wind_to_body
from .effects import AeroContext, Effect

__all__ = ["SimConfig", "TruthModel", "Trim", "SimulationError", "DEFAULT_CONTROL_LIMITS"]

#: Control deflection limits [rad] (estimated; reference/aircraft.md gives de -20..15 deg,
#: widened to -25 deg so that post-stall trim near 28 deg alpha stays within reach).
DEFAULT_CONTROL_LIMITS: Mapping[str, tuple[float, float]] = FrozenMap(
    {"de": (radians(-25.0), radians(15.0)), "da": (radians(-15.0), radians(15.0)), "dr": (radians(-25.0), radians(25.0))}
)


class SimulationError(RuntimeError):
    """The truth simulation left the physical envelope (names maneuver and time)."""


@dataclass(frozen=True)
class SimConfig:
    """Truth-simulation settings.

    Parameters
    ----------
    rate_hz : float
        RK4 step rate [Hz]; at least 100 and a multiple of the sample rate.
    actuator_tau : float
        Time constant of the first-order control actuators [s].
    control_limits : mapping
        Deflection limits per control [rad]; controls not listed: +-30 deg.
    renormalize_quaternion : bool
        Renormalise the quaternion after every step (off only to measure the integrator's drift).
    """

    rate_hz: float = 100.0
    actuator_tau: float = 0.08
    renormalize_quaternion: bool = True
    control_limits: Mapping[str, tuple[float, float]] = field(default_factory=lambda: DEFAULT_CONTROL_LIMITS)

    def __post_init__(self):
        if self.rate_hz < 100.0:
            raise ValueError(f"rate_hz = {self.rate_hz}: the truth simulator runs at 100 Hz or more")

    def limits(self, control: str) -> tuple[float, float]:
        return self.control_limits.get(control, (radians(-30.0), radians(30.0)))


@dataclass(frozen=True)
class Trim:
    """A steady wings-level glide: angles [rad], controls [rad], state in the truth layout."""

    V: float
    h: float
    alpha: float
    theta: float
    gamma: float
    controls: Mapping[str, float]
    state: np.ndarray
    residual: float


class TruthModel:
    """The true airframe (file aircraft with effects applied), truth aerodynamics and effects.

    Parameters
    ----------
    aircraft : Aircraft
        The aircraft file's airframe; effects may change it into the true one.
    aero : SeparatedFlowAero
    effects : sequence of Effect
    config : SimConfig
    """

    def __init__(self, aircraft: Aircraft, aero: SeparatedFlowAero, effects: Sequence[Effect] = (), config: SimConfig = SimConfig(), g: float = G0):
        true = aircraft
        for e in effects:
            try:
                true = e.true_aircraft(true)
            except ValueError as err:
                raise ValueError(f"effect {e!r} makes an impossible airframe: {err}") from None
        self.file_aircraft = aircraft
        self.aircraft = true
        self.aero = aero
        self.effects = tuple(effects)
        self.config = config
        self.g = g
        extra: list[str] = []
        self._effect_slices = []
        start = 13 + len(true.controls)
        for e in self.effects:
            names = tuple(f"{e.name}.{s}" for s in e.state_names)
            self._effect_slices.append(slice(start + len(extra), start + len(extra) + len(names)))
            extra.extend(names)
        self.layout = TruthLayout(controls=true.controls, extra=tuple(extra))
        self._I = true.inertia.matrix
        self._I_solve = np.linalg.solve(self._I, np.eye(3))  # I^-1 once; 3x3 and well conditioned
        self._H = np.asarray(true.engine_angular_momentum, dtype=float)
        self._r_ref = np.asarray(true.aero_reference, dtype=float)

    # ------------------------------------------------------------------
    def context(self, t, X) -> AeroContext:
        """The flight condition of states ``X`` (B, n)."""
        L = self.layout
        ac = self.aircraft
        Xt = X.T
        u, v, w = Xt[L.VEL]
        p, q, r = Xt[L.RATES]
        V = np.sqrt(u * u + v * v + w * w)
        rho = density(-Xt[L.IDOWN], check=False)
        half_V = 0.5 / V
        return AeroContext(
            t=t, alpha=np.arctan2(w, u), beta=np.arcsin(np.clip(v / V, -1.0, 1.0)), V=V, rho=rho,
            qbar=0.5 * rho * V * V, p_hat=p * ac.span * half_V, q_hat=q * ac.chord * half_V,
            r_hat=r * ac.span * half_V,
            controls={c: Xt[L.control_index(c)] for c in ac.controls}, alpha_dot=None, aircraft=ac, aero=self.aero,
        )

    def derivative(self, t: float, X: np.ndarray, cmd: np.ndarray, aux: bool = False):
        """State derivative (B, n) for actuator commands ``cmd`` (B, n_controls); with ``aux`` also a dict of outputs.

        Written component by component on the rows of ``X.T``: this is the
        simulator's inner loop, and per-call overhead dominates for small batches.
        """
        L = self.layout
        ac = self.aircraft
        aero = self.aero
        ctx = self.context(t, X)
        Xt = X.T
        states = [X[:, s] for s in self._effect_slices]
        x_sep = None
        for e, st in zip(self.effects, states):
            s = e.separation(ctx, st)
            if s is not None:
                x_sep = s
        ctrl = ctx.controls
        co = aero.coefficients(ctx.alpha, ctx.beta, ctx.p_hat, ctx.q_hat, ctx.r_hat, 0.0,
                               ctrl["de"], ctrl["da"], ctrl["dr"], x=x_sep)
        CL, CD, CC, Cl, Cm, Cn = co.CL, co.CD, co.CC, co.Cl, co.Cm, co.Cn
        Fx_e = Fy_e = Fz_e = Mx_e = My_e = Mz_e = 0.0
        for e, st in zip(self.effects, states):
            inc = e.aero_increment(ctx, st)
            if inc:
                CL = CL + inc.get("CL", 0.0)
                CD = CD + inc.get("CD", 0.0)
                CC = CC + inc.get("CC", 0.0)
                Cl = Cl + inc.get("Cl", 0.0)
                Cm = Cm + inc.get("Cm", 0.0)
                Cn = Cn + inc.get("Cn", 0.0)
            fm = e.body_force_moment(ctx, st)
            if fm is not None:
                Fx_e, Fy_e, Fz_e = Fx_e + fm[0][:, 0], Fy_e + fm[0][:, 1], Fz_e + fm[0][:, 2]
                Mx_e, My_e, Mz_e = Mx_e + fm[1][:, 0], My_e + fm[1][:, 1], Mz_e + fm[1][:, 2]
        CX, CY, CZ = wind_to_body(CL, CD, CC, ctx.alpha, ctx.beta)
        qS = ctx.qbar * ac.wing_area
        Fx, Fy, Fz = qS * CX, qS * CY, qS * CZ  # aerodynamic force [N]
        m = ac.mass
        fx, fy, fz = (Fx + Fx_e) / m, (Fy + Fy_e) / m, (Fz + Fz_e) / m  # specific non-gravitational force
        u, v, w = Xt[L.VEL]
        p, q, r = Xt[L.RATES]
        q0, q1, q2, q3 = Xt[L.QUAT]
        g = self.g
        c13 = 2 * (q1 * q3 - q0 * q2)
        c23 = 2 * (q2 * q3 + q0 * q1)
        c33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
        # v_dot = f + C_bn g_n - omega x v
        udot = fx + g * c13 - (q * w - r * v)
        vdot = fy + g * c23 - (r * u - p * w)
        wdot = fz + g * c33 - (p * v - q * u)
        alpha_dot = (u * wdot - w * udot) / (u * u + w * w)
        ctx.alpha_dot = alpha_dot
        Cm = Cm + aero.Cm_alphadot * alpha_dot * ac.chord / (2.0 * ctx.V)
        # moment about the centre of mass: aerodynamic moment about the reference + r_ref x F + effects
        rx, ry, rz = self._r_ref
        Mx = qS * ac.span * Cl + (ry * Fz - rz * Fy) + Mx_e
        My = qS * ac.chord * Cm + (rz * Fx - rx * Fz) + My_e
        Mz = qS * ac.span * Cn + (rx * Fy - ry * Fx) + Mz_e
        # omega_dot = I^-1 (M - omega x (I omega + H))
        I, Ii, H = self._I, self._I_solve, self._H
        hx = I[0, 0] * p + I[0, 2] * r + H[0]
        hy = I[1, 1] * q + H[1]
        hz = I[2, 0] * p + I[2, 2] * r + H[2]
        ex = Mx - (q * hz - r * hy)
        ey = My - (r * hx - p * hz)
        ez = Mz - (p * hy - q * hx)
        out = np.empty((L.n, X.shape[0]))
        out[L.VEL] = udot, vdot, wdot
        out[L.RATES] = (Ii[0, 0] * ex + Ii[0, 1] * ey + Ii[0, 2] * ez,
                        Ii[1, 0] * ex + Ii[1, 1] * ey + Ii[1, 2] * ez,
                        Ii[2, 0] * ex + Ii[2, 1] * ey + Ii[2, 2] * ez)
        out[L.QUAT] = (0.5 * (-p * q1 - q * q2 - r * q3), 0.5 * (p * q0 + r * q2 - q * q3),
                       0.5 * (q * q0 - r * q1 + p * q3), 0.5 * (r * q0 + q * q1 - p * q2))
        # NED velocity C_bn^T v
        out[L.POS] = (
            (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * u + 2 * (q1 * q2 - q0 * q3) * v + 2 * (q1 * q3 + q0 * q2) * w,
            2 * (q1 * q2 + q0 * q3) * u + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * v + 2 * (q2 * q3 - q0 * q1) * w,
            c13 * u + c23 * v + c33 * w,
        )
        out[L.ACT] = (cmd.T - Xt[L.ACT]) / self.config.actuator_tau
        for e, st, sl in zip(self.effects, states, self._effect_slices):
            if sl.stop > sl.start:
                out[sl] = e.state_derivative(ctx, st).T
        Xdot = out.T
        if not aux:
            return Xdot
        extra = {
            "alpha": ctx.alpha, "beta": ctx.beta, "V": ctx.V, "rho": ctx.rho, "qbar": ctx.qbar,
            "p_hat": ctx.p_hat, "q_hat": ctx.q_hat, "r_hat": ctx.r_hat, "alpha_dot": alpha_dot,
            "CL": CL, "CD": CD, "CC": CC, "CX": CX, "CY": CY, "CZ": CZ, "Cl": Cl, "Cm": Cm, "Cn": Cn,
            "x_sep": co.x if x_sep is None else np.clip(x_sep, 0.0, 1.0),
            "f_cg": np.stack([fx, fy, fz], axis=-1), "omega_dot": Xdot[:, L.RATES].copy(),
            "moment_cg": np.stack([Mx, My, Mz], axis=-1),
        }
        return Xdot, extra

    # ------------------------------------------------------------------
    def initial_effect_states(self, X: np.ndarray) -> np.ndarray:
        """``X`` with every effect state at its steady value for the flight condition."""
        X = X.copy()
        ctx = self.context(0.0, X)
        for e, sl in zip(self.effects, self._effect_slices):
            if sl.stop > sl.start:
                X[:, sl] = e.initial_state(ctx)
        return X

    def state_at(self, V: float, h: float, alpha: float, theta: float, psi: float, controls: Mapping[str, float]) -> np.ndarray:
        """Truth state (n,) of wings-level flight at the given condition, no rates, effects steady."""
        L = self.layout
        X = np.zeros((1, L.n))
        X[0, L.VEL] = [V * np.cos(alpha), 0.0, V * np.sin(alpha)]
        X[0, L.QUAT] = quat_from_euler(0.0, theta, psi)
        X[0, L.IDOWN] = -h
        for c in self.aircraft.controls:
            X[0, L.control_index(c)] = controls.get(c, 0.0)
        return self.initial_effect_states(X)[0]

    def trim(self, V: float | None = None, h: float = 1000.0, psi: float = 0.0, alpha: float | None = None) -> Trim:
        """Steady wings-level glide at true airspeed ``V`` [m/s] (or at angle of attack ``alpha`` [rad]).

        Solves the other two of (alpha or V), elevator and pitch attitude for
        zero u_dot, w_dot, q_dot at altitude ``h`` [m].  Given ``alpha``, the
        glide exists through and past the stall (the speed has a minimum there).

        Raises
        ------
        SimulationError
            No steady glide (below the stall speed, or elevator out of range).
        """
        if (V is None) == (alpha is None):
            raise ValueError("give exactly one of V and alpha")
        L = self.layout
        ac = self.aircraft
        rho = float(density(h))
        lo, hi = self.config.limits("de")

        def build(z):
            a, v, de, theta = (z[0], V, z[1], z[2]) if alpha is None else (alpha, z[0], z[1], z[2])
            return self.state_at(v, h, a, theta, psi, {"de": de}), a, v, de, theta

        def residual(z):
            X = build(z)[0][None, :]
            d = self.derivative(0.0, X, X[:, L.ACT])[0]
            udot, _, wdot = d[L.VEL]
            return np.array([udot / self.g, wdot / self.g, d[L.RATES][1]])

        if alpha is None:
            CL_req = ac.mass * self.g / (0.5 * rho * V * V * ac.wing_area)
            a0 = self.aero.alpha0 + CL_req / self.aero.CL_alpha
            guess = np.array([a0, 0.0, a0 - 0.05])
        else:
            CL = max(float(self.aero.coefficients(alpha, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).CL), 0.05)
            guess = np.array([np.sqrt(ac.mass * self.g / (0.5 * rho * ac.wing_area * CL)), 0.0, alpha - 0.1])
        sol = optimize.root(residual, guess, method="hybr", options={"xtol": 1e-12})
        res = float(np.max(np.abs(residual(sol.x))))
        state, a, v, de, theta = build(sol.x)
        if not sol.success or res > 1e-8 or not (lo <= de <= hi) or (alpha is None and a > self.aero.alpha_star + 0.1):
            what = f"V = {V:.1f} m/s" if alpha is None else f"alpha = {np.degrees(alpha):.1f} deg"
            raise SimulationError(
                f"no steady glide of '{ac.name}' at {what}, h = {h:.0f} m "
                f"(solver: {sol.message.strip()}; alpha {np.degrees(a):.1f} deg, de {np.degrees(de):.1f} deg)"
            )
        controls = {c: 0.0 for c in ac.controls}
        controls["de"] = float(de)
        return Trim(V=float(v), h=h, alpha=float(a), theta=float(theta), gamma=float(theta - a),
                    controls=controls, state=state, residual=res)

    def stall_speed(self, h: float) -> float:
        """Lowest true airspeed [m/s] of a steady wings-level glide at altitude ``h`` [m]."""
        res = optimize.minimize_scalar(
            lambda a: self.trim(h=h, alpha=a).V, bounds=(radians(4.0), radians(24.0)), method="bounded",
            options={"xatol": 1e-5},
        )
        return float(res.fun)


@dataclass(frozen=True)
class SimHistory:
    """One maneuver's truth at the simulation rate.

    ``t`` (n,) [s]; ``X`` (n, n_truth) states in ``layout``; ``aux`` outputs of
    :meth:`TruthModel.derivative` at each grid point; ``cmd`` (n, n_controls)
    actuator commands [rad]; ``trim`` the initial steady glide.
    """

    name: str
    t: np.ndarray
    X: np.ndarray
    aux: Mapping[str, np.ndarray]
    cmd: np.ndarray
    trim: Trim
    layout: TruthLayout


def simulate(model: TruthModel, programs, progress=None) -> list[SimHistory]:
    """Fly ``programs`` (ManeuverProgram list) together; one :class:`SimHistory` each.

    Raises
    ------
    SimulationError
        A trim that does not exist, or a maneuver that leaves the envelope
        (airspeed below 5 m/s, alpha beyond +-85 deg, non-finite state): the
        message names the maneuver and the time.
    """
    from .maneuvers import Pilot

    L = model.layout
    rate = model.config.rate_hz
    dt = 1.0 / rate
    trims = []
    for p in programs:
        try:
            trims.append(model.trim(p.V_trim, p.h0, p.psi0))
        except SimulationError as e:
            raise SimulationError(f"maneuver '{p.name}': {e}") from None
    n_steps = [int(round(p.duration * rate)) for p in programs]
    N = max(n_steps)
    t_grid = np.arange(N + 1) * dt
    pilot = Pilot(programs, trims, L, model.config.limits, t_grid)
    X = np.stack([tr.state for tr in trims])
    B = X.shape[0]
    Xh = np.empty((N + 1, B, L.n))
    cmdh = np.empty((N + 1, B, len(model.aircraft.controls)))
    auxh: dict[str, np.ndarray] = {}
    for k in range(N + 1):
        t = t_grid[k]
        ctx = model.context(t, X)
        cmd = pilot.command(k, X, ctx)
        k1, aux = model.derivative(t, X, cmd, aux=True)
        Xh[k], cmdh[k] = X, cmd
        if k == 0:
            auxh = {name: np.empty((N + 1,) + np.shape(v)) for name, v in aux.items()}
        for name, v in aux.items():
            auxh[name][k] = v
        bad = ~np.isfinite(X).all(axis=1) | (aux["V"] < 5.0) | (np.abs(aux["alpha"]) > np.radians(85.0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise SimulationError(
                f"maneuver '{programs[i].name}' left the envelope at t = {t:.2f} s "
                f"(V {aux['V'][i]:.1f} m/s, alpha {np.degrees(aux['alpha'][i]):.1f} deg)"
            )
        if k == N:
            break
        k2 = model.derivative(t + dt / 2, X + (dt / 2) * k1, cmd)
        k3 = model.derivative(t + dt / 2, X + (dt / 2) * k2, cmd)
        k4 = model.derivative(t + dt, X + dt * k3, cmd)
        X = X + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if model.config.renormalize_quaternion:
            X[:, L.QUAT] /= np.linalg.norm(X[:, L.QUAT], axis=1, keepdims=True)
        if progress is not None:
            progress(k + 1, N)
    out = []
    for i, p in enumerate(programs):
        n = n_steps[i] + 1
        out.append(SimHistory(
            name=p.name, t=t_grid[:n].copy(), X=Xh[:n, i].copy(),
            aux=FrozenMap({k: v[:n, i].copy() for k, v in auxh.items()}),
            cmd=cmdh[:n, i].copy(), trim=trims[i], layout=L,
        ))
    return out
