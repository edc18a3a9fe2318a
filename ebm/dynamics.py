"""The EBM estimation model: Eqs. (1)-(7) and their analytic Jacobian (Eq. 21).

The state is the layout of :mod:`ebm.states` (38 states with the paper's
sensors).  The kinetic equations, Eq. (2), with the inertia constants
C1..C11, act on the *specific* forces and moments X..N, which are themselves
states: third-order Gauss-Markov blocks, Eq. (6), driven only by process
noise.  Sensor calibrations are random constants, Eq. (7).

The relation between aerodynamic coefficients and the specific forces and
moments (the definitions under Eq. 2, ERRATA.md) is
:func:`specific_forces_moments`, and its inverse
:func:`coefficients_from_specific`.  The paper prints the transfer of the
aerodynamic force from the moment reference point to the centre of mass for
the pitching moment only, ``m (X l_z - Z l_x) / Iyy``; we apply the whole
``r x F`` so that all three moment coefficients refer to ``aero_reference``.
With the reference on the x axis this adds ``l_x Y`` to the yawing moment,
which the paper's text leaves out.

Engine angular momentum H (body axes) adds the gyroscopic moment ``H x omega``;
with H along x it gives exactly the paper's ``q C3``, ``-r C7``, ``q C10``
(zero for the sailplane).

Conventions: quaternion as in :mod:`ebm.frames`; ``x`` has shape
``(..., n_x)`` (one sample or a time-first history) and the Jacobian
``(..., n_x, n_x)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .aircraft import Aircraft, Inertia
from .frames import quat_omega_matrix, skew
from .states import StateLayout
from .units import G0

__all__ = [
    "InertiaConstants",
    "inertia_constants",
    "DynamicsParams",
    "f",
    "jacobian",
    "angular_acceleration",
    "angular_acceleration_jacobian",
    "specific_moments_from_rates",
    "specific_forces_moments",
    "coefficients_from_specific",
    "engine_loads",
]


@dataclass(frozen=True)
class InertiaConstants:
    """The constants C1..C11 of Eq. (2) and the gyroscopic matrix of the engine.

    ``gyro`` (3, 3) [1/s] is ``I^-1 [H]x``: the angular acceleration the engine's
    angular momentum H adds is ``gyro @ omega``.  For H along body x,
    ``C3 = gyro[0, 1]``, ``C7 = -gyro[1, 2]``, ``C10 = gyro[2, 1]`` and the
    other entries vanish; :attr:`C3`, :attr:`C7`, :attr:`C10` report those.
    """

    C1: float
    C2: float
    C4: float
    C5: float
    C6: float
    C8: float
    C9: float
    C11: float
    gyro: np.ndarray

    @property
    def C3(self) -> float:
        return float(self.gyro[0, 1])

    @property
    def C7(self) -> float:
        return float(-self.gyro[1, 2])

    @property
    def C10(self) -> float:
        return float(self.gyro[2, 1])


def inertia_constants(inertia: Inertia, engine_angular_momentum=(0.0, 0.0, 0.0)) -> InertiaConstants:
    """C1..C11 of Eq. (2) from the inertia [kg m^2] and engine angular momentum [kg m^2/s].

    ``I^2`` of the paper is ``Gamma = Ixx Izz - Ixz^2``.  C3, C7, C10 are zero
    when there are no rotating engine parts.
    """
    A, B, C, E = inertia.Ixx, inertia.Iyy, inertia.Izz, inertia.Ixz
    G = inertia.gamma
    H = np.asarray(engine_angular_momentum, dtype=float)
    gyro = np.linalg.solve(inertia.matrix, skew(H))
    return InertiaConstants(
        C1=E * (C + A - B) / G,
        C2=(C * (B - C) - E * E) / G,
        C4=E / A,
        C5=(C - A) / B,
        C6=E / B,
        C8=(A * (A - B) + E * E) / G,
        C9=E * (B - C - A) / G,
        C11=E / C,
        gyro=gyro,
    )


@dataclass(frozen=True)
class DynamicsParams:
    """What :func:`f` needs: the state layout, the inertia constants and gravity [m/s^2]."""

    layout: StateLayout
    constants: InertiaConstants
    g: float = G0

    def __post_init__(self):
        # the state-independent entries of F (Gauss-Markov shifts, force and moment couplings, gyroscopic
        # terms), filled once: the filter evaluates F thousands of times per maneuver
        S, c = self.layout, self.constants
        T = np.zeros((S.n, S.n))
        T[S.IU, S.IX] = T[S.IV, S.IY] = T[S.IW, S.IZ] = 1.0
        T[S.RATES, S.RATES] = c.gyro
        T[S.IP, S.IL], T[S.IP, S.IN] = 1.0, c.C4
        T[S.IQ, S.IM] = 1.0
        T[S.IR, S.IL], T[S.IR, S.IN] = c.C11, 1.0
        gm = np.arange(S.n)[S.GM]
        T[gm[0::3], gm[1::3]] = 1.0
        T[gm[1::3], gm[2::3]] = 1.0
        T.setflags(write=False)
        object.__setattr__(self, "_F_template", T)

    @classmethod
    def from_aircraft(cls, aircraft: Aircraft, layout: StateLayout | None = None, g: float = G0) -> "DynamicsParams":
        """Parameters of ``aircraft`` (layout from its vanes unless given)."""
        return cls(
            layout=aircraft.layout if layout is None else layout,
            constants=inertia_constants(aircraft.inertia, aircraft.engine_angular_momentum),
            g=g,
        )


def _check_x(x, layout: StateLayout) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape[-1:] != (layout.n,):
        raise ValueError(f"state must have shape (..., {layout.n}), got {x.shape}")
    return x


def _unpack(x, S: StateLayout):
    """(u, v, w), (p, q, r), (q0, q1, q2, q3) as arrays of shape (...)."""
    return (
        np.moveaxis(x[..., S.VEL], -1, 0),
        np.moveaxis(x[..., S.RATES], -1, 0),
        np.moveaxis(x[..., S.QUAT], -1, 0),
    )


def angular_acceleration(x, params: DynamicsParams) -> np.ndarray:
    """The right-hand sides of p_dot, q_dot, r_dot in Eq. (2) [rad/s^2], shape ``(..., 3)``."""
    S = params.layout
    c = params.constants
    omega = x[..., S.RATES]
    p, q, r = np.moveaxis(omega, -1, 0)
    L, M, N = np.moveaxis(x[..., S.MOMENTS], -1, 0)
    return np.stack(
        [
            c.C1 * p * q + c.C2 * q * r + L + c.C4 * N,
            c.C5 * p * r + c.C6 * (r * r - p * p) + M,
            c.C8 * p * q + c.C9 * q * r + c.C11 * L + N,
        ],
        axis=-1,
    ) + omega @ c.gyro.T


def specific_moments_from_rates(omega, omega_dot, params: DynamicsParams) -> np.ndarray:
    """Invert the rotational part of Eq. (2): the L, M, N that give ``omega_dot`` at ``omega``.

    Parameters
    ----------
    omega, omega_dot : ndarray, shape (..., 3)  [rad/s], [rad/s^2]

    Returns
    -------
    ndarray, shape (..., 3)
        Specific moments L, M, N [rad/s^2] in the sense of Eq. (2) for ``params``' inertia.
    """
    c = params.constants
    omega = np.asarray(omega, dtype=float)
    omega_dot = np.asarray(omega_dot, dtype=float)
    p, q, r = np.moveaxis(omega, -1, 0)
    rest = omega_dot - omega @ c.gyro.T
    rhs_p = rest[..., 0] - c.C1 * p * q - c.C2 * q * r
    rhs_r = rest[..., 2] - c.C8 * p * q - c.C9 * q * r
    det = 1.0 - c.C4 * c.C11  # [[1, C4], [C11, 1]] (L, N) = (rhs_p, rhs_r)
    L = (rhs_p - c.C4 * rhs_r) / det
    N = (rhs_r - c.C11 * rhs_p) / det
    M = rest[..., 1] - c.C5 * p * r - c.C6 * (r * r - p * p)
    return np.stack([L, M, N], axis=-1)


def angular_acceleration_jacobian(x, params: DynamicsParams) -> np.ndarray:
    """d(p_dot, q_dot, r_dot)/dx, shape ``(..., 3, n_x)``; non-zero in the rate and L, M, N columns."""
    S = params.layout
    c = params.constants
    p, q, r = np.moveaxis(x[..., S.RATES], -1, 0)
    J = np.zeros(x.shape[:-1] + (3, S.n))
    J[..., 0, S.IP] = c.C1 * q
    J[..., 0, S.IQ] = c.C1 * p + c.C2 * r
    J[..., 0, S.IR] = c.C2 * q
    J[..., 1, S.IP] = c.C5 * r - 2.0 * c.C6 * p
    J[..., 1, S.IR] = c.C5 * p + 2.0 * c.C6 * r
    J[..., 2, S.IP] = c.C8 * q
    J[..., 2, S.IQ] = c.C8 * p + c.C9 * r
    J[..., 2, S.IR] = c.C9 * q
    J[..., S.RATES] += c.gyro
    J[..., 0, S.IL] = 1.0
    J[..., 0, S.IN] = c.C4
    J[..., 1, S.IM] = 1.0
    J[..., 2, S.IL] = c.C11
    J[..., 2, S.IN] = 1.0
    return J


def _gravity_direction(q0, q1, q2, q3):
    """Third column of C_bn (gravity direction in body axes) and its quaternion gradients."""
    c = (2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
    dc = (
        2.0 * np.stack([-q2, q3, -q0, q1], axis=-1),
        2.0 * np.stack([q1, q0, q3, q2], axis=-1),
        2.0 * np.stack([q0, -q1, -q2, q3], axis=-1),
    )
    return c, dc


def f(t, x, u, params: DynamicsParams) -> np.ndarray:
    """State derivative of the estimation model, Eqs. (1)-(7), without process noise.

    Parameters
    ----------
    t : float  [s]
        Time (the model is time-invariant; kept for the fixed signature).
    x : ndarray, shape (..., n_x)
        State in the layout ``params.layout``.
    u : ignored
        Controls do not enter the estimation model (the paper uses them only in modeling).
    params : DynamicsParams

    Returns
    -------
    ndarray, shape (..., n_x)
        ``x_dot``: Eq. (2) kinetics, Eq. (3) quaternion kinematics, Eq. (5)
        altitude, Eq. (6b) Gauss-Markov shifts, Eq. (7) zero for the constants.
    """
    S = params.layout
    x = _check_x(x, S)
    if x.ndim == 1:
        return _f_one(x, params)
    g = params.g
    (u_, v, w), (p, q, r), (q0, q1, q2, q3) = _unpack(x, S)
    X, Y, Z = np.moveaxis(x[..., S.FORCES], -1, 0)
    (c13, c23, c33), _ = _gravity_direction(q0, q1, q2, q3)
    xdot = np.zeros_like(x)
    xdot[..., S.IU] = r * v - q * w + g * c13 + X  # Eq. (2)
    xdot[..., S.IV] = p * w - r * u_ + g * c23 + Y
    xdot[..., S.IW] = q * u_ - p * v + g * c33 + Z
    xdot[..., S.RATES] = angular_acceleration(x, params)
    xdot[..., S.IQ0] = 0.5 * (-p * q1 - q * q2 - r * q3)  # Eq. (3)
    xdot[..., S.IQ1] = 0.5 * (p * q0 + r * q2 - q * q3)
    xdot[..., S.IQ2] = 0.5 * (q * q0 - r * q1 + p * q3)
    xdot[..., S.IQ3] = 0.5 * (r * q0 + q * q1 - p * q2)
    xdot[..., S.ZPOS] = c13 * u_ + c23 * v + c33 * w  # Eq. (5)
    # Eq. (6b): value' = rate, rate' = acceleration, acceleration' = 0 (+ noise)
    xdot[..., S.GM] = _gm_shift(x[..., S.GM])
    return xdot  # calibrations (Eq. 7) and augmented states stay zero here


def _f_one(x: np.ndarray, params: DynamicsParams) -> np.ndarray:
    """:func:`f` of one sample (n_x,) in floats (the filter's inner loop)."""
    S, c, g = params.layout, params.constants, params.g
    u_, v, w, p, q, r, q0, q1, q2, q3 = x[: S.ZPOS].tolist()
    X, Y, Z, L, M, N = x[S.FM].tolist()
    G = c.gyro
    c13 = 2.0 * (q1 * q3 - q0 * q2)
    c23 = 2.0 * (q2 * q3 + q0 * q1)
    c33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    xdot = np.zeros(S.n)
    xdot[: S.ZPOS + 1] = [
        r * v - q * w + g * c13 + X,  # Eq. (2)
        p * w - r * u_ + g * c23 + Y,
        q * u_ - p * v + g * c33 + Z,
        c.C1 * p * q + c.C2 * q * r + L + c.C4 * N + G[0, 0] * p + G[0, 1] * q + G[0, 2] * r,
        c.C5 * p * r + c.C6 * (r * r - p * p) + M + G[1, 0] * p + G[1, 1] * q + G[1, 2] * r,
        c.C8 * p * q + c.C9 * q * r + c.C11 * L + N + G[2, 0] * p + G[2, 1] * q + G[2, 2] * r,
        0.5 * (-p * q1 - q * q2 - r * q3),  # Eq. (3)
        0.5 * (p * q0 + r * q2 - q * q3),
        0.5 * (q * q0 - r * q1 + p * q3),
        0.5 * (r * q0 + q * q1 - p * q2),
        c13 * u_ + c23 * v + c33 * w,  # Eq. (5)
    ]
    xdot[S.GM] = _gm_shift(x[S.GM])  # Eq. (6b)
    return xdot


def _gm_shift(gm: np.ndarray) -> np.ndarray:
    out = np.zeros_like(gm)
    out[..., 0::3] = gm[..., 1::3]
    out[..., 1::3] = gm[..., 2::3]
    return out


def _jacobian_one(x: np.ndarray, params: DynamicsParams) -> np.ndarray:
    """:func:`jacobian` of one sample (n_x,): the constant template plus the state-dependent entries in floats."""
    S, c, g = params.layout, params.constants, params.g
    u_, v, w, p, q, r, q0, q1, q2, q3 = x[: S.ZPOS].tolist()
    F = params._F_template.copy()
    # kinetic equations
    F[S.IU, S.IV], F[S.IU, S.IW], F[S.IU, S.IQ], F[S.IU, S.IR] = r, -q, -w, v
    F[S.IV, S.IU], F[S.IV, S.IW], F[S.IV, S.IP], F[S.IV, S.IR] = -r, p, w, -u_
    F[S.IW, S.IU], F[S.IW, S.IV], F[S.IW, S.IP], F[S.IW, S.IQ] = q, -p, -v, u_
    d13 = (-2 * q2, 2 * q3, -2 * q0, 2 * q1)
    d23 = (2 * q1, 2 * q0, 2 * q3, 2 * q2)
    d33 = (2 * q0, -2 * q1, -2 * q2, 2 * q3)
    F[S.IU, S.QUAT] = [g * a for a in d13]
    F[S.IV, S.QUAT] = [g * a for a in d23]
    F[S.IW, S.QUAT] = [g * a for a in d33]
    F[S.IP, S.IP] += c.C1 * q
    F[S.IP, S.IQ] += c.C1 * p + c.C2 * r
    F[S.IP, S.IR] += c.C2 * q
    F[S.IQ, S.IP] += c.C5 * r - 2.0 * c.C6 * p
    F[S.IQ, S.IR] += c.C5 * p + 2.0 * c.C6 * r
    F[S.IR, S.IP] += c.C8 * q
    F[S.IR, S.IQ] += c.C8 * p + c.C9 * r
    F[S.IR, S.IR] += c.C9 * q
    # quaternion kinematics
    hp, hq, hr = 0.5 * p, 0.5 * q, 0.5 * r
    F[S.QUAT, S.QUAT] = [[0.0, -hp, -hq, -hr], [hp, 0.0, hr, -hq], [hq, -hr, 0.0, hp], [hr, hq, -hp, 0.0]]
    F[S.QUAT, S.RATES] = [[-0.5 * q1, -0.5 * q2, -0.5 * q3], [0.5 * q0, -0.5 * q3, 0.5 * q2],
                          [0.5 * q3, 0.5 * q0, -0.5 * q1], [-0.5 * q2, 0.5 * q1, 0.5 * q0]]
    # altitude rate
    F[S.ZPOS, S.IU] = 2.0 * (q1 * q3 - q0 * q2)
    F[S.ZPOS, S.IV] = 2.0 * (q2 * q3 + q0 * q1)
    F[S.ZPOS, S.IW] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    F[S.ZPOS, S.QUAT] = [u_ * a + v * b + w * d for a, b, d in zip(d13, d23, d33)]
    return F


def jacobian(t, x, u, params: DynamicsParams) -> np.ndarray:
    """Analytic ``F = df/dx`` of :func:`f`, Eq. (21), shape ``(..., n_x, n_x)``."""
    S = params.layout
    x = _check_x(x, S)
    if x.ndim == 1:
        return _jacobian_one(x, params)
    g = params.g
    (u_, v, w), (p, q, r), (q0, q1, q2, q3) = _unpack(x, S)
    (c13, c23, c33), (dc13, dc23, dc33) = _gravity_direction(q0, q1, q2, q3)
    F = np.zeros(x.shape[:-1] + (S.n, S.n))
    # u_dot = r v - q w + g c13 + X
    F[..., S.IU, S.IV] = r
    F[..., S.IU, S.IW] = -q
    F[..., S.IU, S.IQ] = -w
    F[..., S.IU, S.IR] = v
    F[..., S.IU, S.QUAT] = g * dc13
    F[..., S.IU, S.IX] = 1.0
    # v_dot = p w - r u + g c23 + Y
    F[..., S.IV, S.IU] = -r
    F[..., S.IV, S.IW] = p
    F[..., S.IV, S.IP] = w
    F[..., S.IV, S.IR] = -u_
    F[..., S.IV, S.QUAT] = g * dc23
    F[..., S.IV, S.IY] = 1.0
    # w_dot = q u - p v + g c33 + Z
    F[..., S.IW, S.IU] = q
    F[..., S.IW, S.IV] = -p
    F[..., S.IW, S.IP] = -v
    F[..., S.IW, S.IQ] = u_
    F[..., S.IW, S.QUAT] = g * dc33
    F[..., S.IW, S.IZ] = 1.0
    # p_dot, q_dot, r_dot
    F[..., S.RATES, :] = angular_acceleration_jacobian(x, params)
    # quaternion: q_dot = 1/2 Omega(omega) q = 1/2 Xi(q) omega
    F[..., S.QUAT, S.QUAT] = 0.5 * quat_omega_matrix(x[..., S.RATES])
    F[..., S.QUAT, S.RATES] = 0.5 * np.stack(
        [
            np.stack([-q1, -q2, -q3], axis=-1),
            np.stack([q0, -q3, q2], axis=-1),
            np.stack([q3, q0, -q1], axis=-1),
            np.stack([-q2, q1, q0], axis=-1),
        ],
        axis=-2,
    )
    # z_dot = c13 u + c23 v + c33 w, Eq. (5)
    F[..., S.ZPOS, S.IU] = c13
    F[..., S.ZPOS, S.IV] = c23
    F[..., S.ZPOS, S.IW] = c33
    F[..., S.ZPOS, S.QUAT] = u_[..., None] * dc13 + v[..., None] * dc23 + w[..., None] * dc33
    # Gauss-Markov shift blocks, Eq. (6b)
    gm = np.arange(S.n)[S.GM]
    F[..., gm[0::3], gm[1::3]] = 1.0
    F[..., gm[1::3], gm[2::3]] = 1.0
    return F


# ---------------------------------------------------------------------------
# coefficients <-> specific forces and moments (definitions under Eq. 2)


def _moment_arms(aircraft: Aircraft):
    I = aircraft.inertia
    return np.array([aircraft.span, aircraft.chord, aircraft.span]), np.array(
        [I.Izz / I.gamma, 1.0 / I.Iyy, I.Ixx / I.gamma]
    )


def engine_loads(aircraft: Aircraft, thrust) -> np.ndarray:
    """The force [N] and the moment about the centre of mass [N m] of ``aircraft``'s engines, body axes,
    shape ``(..., 6)``, from their thrust ``(..., n_engines)`` [N] (in the order of ``aircraft.engines``):
    ``F = sum T_e d_e`` and ``M = sum r_e x T_e d_e`` with each engine's thrust line d_e at r_e."""
    T = np.asarray(thrust, dtype=float)
    n = len(aircraft.engines)
    if T.shape[-1:] != (n,):
        raise ValueError(f"thrust must have shape (..., {n}) for the {n} engines of '{aircraft.name}', got {T.shape}")
    d = np.array([e.direction for e in aircraft.engines], dtype=float).reshape(n, 3)
    r = np.array([e.position for e in aircraft.engines], dtype=float).reshape(n, 3)
    force = T @ d
    moment = T @ np.cross(r, d)
    return np.concatenate([force, moment], axis=-1)


def specific_forces_moments(coefficients, qbar, aircraft: Aircraft, loads=None) -> np.ndarray:
    """Specific forces X, Y, Z [m/s^2] and specific moments L, M, N [rad/s^2] of Eq. (2).

    Parameters
    ----------
    coefficients : ndarray, shape (..., 6)
        Body-axis ``CX CY CZ Cl Cm Cn``; moments about ``aircraft.aero_reference``.
    qbar : ndarray, shape (...)  [Pa]
        Dynamic pressure ``rho V^2 / 2``.
    loads : ndarray, shape (..., 6), optional
        Forces [N] and moments about the centre of mass [N m] that are not aerodynamic (the engines'
        thrust: :func:`engine_loads`), added to the aerodynamic ones.

    Returns
    -------
    ndarray, shape (..., 6)
        ``X = (qbar S CX + F_x) / m`` (likewise Y, Z); ``L = Izz/Gamma * L_cg``,
        ``M = M_cg / Iyy``, ``N = Ixx/Gamma * N_cg`` with the moments about the
        centre of mass ``M_cg = qbar S (b Cl, c Cm, b Cn) + r_ref x F_aero + M_loads``.
    """
    C = np.asarray(coefficients, dtype=float)
    if C.shape[-1:] != (6,):
        raise ValueError(f"coefficients must have shape (..., 6), got {C.shape}")
    qS = np.asarray(qbar, dtype=float)[..., None] * aircraft.wing_area
    force = qS * C[..., :3]  # [N]
    lengths, scale = _moment_arms(aircraft)
    moment_cg = qS * lengths * C[..., 3:] + np.cross(np.asarray(aircraft.aero_reference), force)
    if loads is not None:
        loads = np.asarray(loads, dtype=float)
        force, moment_cg = force + loads[..., :3], moment_cg + loads[..., 3:]
    return np.concatenate([force / aircraft.mass, moment_cg * scale], axis=-1)


def coefficients_from_specific(fm, qbar, aircraft: Aircraft, loads=None) -> np.ndarray:
    """Inverse of :func:`specific_forces_moments`: ``CX..Cn`` from X..N, shape ``(..., 6)``; the non-aerodynamic
    ``loads`` (..., 6) [N, N m about the centre of mass] taken out first."""
    fm = np.asarray(fm, dtype=float)
    if fm.shape[-1:] != (6,):
        raise ValueError(f"specific forces and moments must have shape (..., 6), got {fm.shape}")
    qS = np.asarray(qbar, dtype=float)[..., None] * aircraft.wing_area
    force = fm[..., :3] * aircraft.mass
    lengths, scale = _moment_arms(aircraft)
    moment_cg = fm[..., 3:] / scale
    if loads is not None:
        loads = np.asarray(loads, dtype=float)
        force, moment_cg = force - loads[..., :3], moment_cg - loads[..., 3:]
    moment_ref = moment_cg - np.cross(np.asarray(aircraft.aero_reference), force)
    return np.concatenate([force / qS, moment_ref / (qS * lengths)], axis=-1)
