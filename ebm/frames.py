"""Reference frames and the attitude quaternion: the one place that says which way it rotates.

Frames
------
``_b``  body axes: x forward, y right wing, z down (origin at the centre of mass).
``_n``  north-east-down (NED), flat non-rotating earth.
``_w``  wind axes: x along the air-relative velocity, z in the plane of symmetry.

Quaternion convention
---------------------
``q = (q0, q1, q2, q3)``, scalar first, Hamilton product.  ``q`` rotates body
vectors into NED: ``v_n = q (0, v_b) q*``; equivalently :func:`dcm_body_from_ned`
returns ``C_bn`` with ``v_b = C_bn v_n``.  The paper's quaternion (e1..e4,
scalar e1) maps onto it as ``(q0, q1, q2, q3) = (e1, e4, e3, e2)``
(ERRATA.md), which makes the paper's gravity terms of Eq. (2) and the altitude
rate of Eq. (5) read::

    g_b = g [2(q1 q3 - q0 q2), 2(q2 q3 + q0 q1), q0^2 - q1^2 - q2^2 + q3^2]

The kinematic equation, Eq. (3) (lost in the paper's extraction), is
``q_dot = 1/2 q (0, omega_b)``, see :func:`quat_derivative`.

Euler angles are the aerospace 3-2-1 sequence (yaw psi, pitch theta, roll phi),
singular at theta = +-90 deg; the product never integrates them.

All functions accept a leading batch (time-first) shape: ``q`` is ``(..., 4)``.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "quat_normalize",
    "quat_multiply",
    "quat_derivative",
    "quat_omega_matrix",
    "dcm_body_from_ned",
    "gravity_body",
    "quat_from_euler",
    "euler_from_quat",
    "skew",
]


def _check_quat(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternion must have shape (..., 4), got {q.shape}")
    return q


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Eq. (22): ``q / |q|`` (shape ``(..., 4)``)."""
    q = _check_quat(q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of scalar-first quaternions, shape ``(..., 4)``."""
    a = _check_quat(a)
    b = _check_quat(b)
    a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
    b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ],
        axis=-1,
    )


def quat_omega_matrix(omega_b: np.ndarray) -> np.ndarray:
    """The 4x4 matrix ``Omega`` with ``q_dot = 1/2 Omega(omega) q`` (Eq. 3).

    Parameters
    ----------
    omega_b : ndarray, shape (..., 3)  [rad/s]
        Body angular rates (p, q, r).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    omega_b = np.asarray(omega_b, dtype=float)
    p, q, r = np.moveaxis(omega_b, -1, 0)
    z = np.zeros_like(p)
    rows = [
        [z, -p, -q, -r],
        [p, z, r, -q],
        [q, -r, z, p],
        [r, q, -p, z],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def quat_derivative(q: np.ndarray, omega_b: np.ndarray) -> np.ndarray:
    """Eq. (3): ``q_dot = 1/2 q (0, omega_b)`` for body rates ``omega_b`` [rad/s]."""
    q = _check_quat(q)
    omega_b = np.asarray(omega_b, dtype=float)
    w = np.concatenate([np.zeros(omega_b.shape[:-1] + (1,)), omega_b], axis=-1)
    return 0.5 * quat_multiply(q, w)


def dcm_body_from_ned(q: np.ndarray) -> np.ndarray:
    """Direction cosine matrix ``C_bn`` (NED to body), shape ``(..., 3, 3)``."""
    q = _check_quat(q)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    rows = [
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)],
        [2 * (q1 * q2 - q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 + q0 * q1)],
        [2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def gravity_body(q: np.ndarray, g: float) -> np.ndarray:
    """Gravity in body axes (Eq. 2 terms) [m/s^2], shape ``(..., 3)``; ``g`` > 0 points down."""
    q = _check_quat(q)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return g * np.stack(
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
        axis=-1,
    )


def quat_from_euler(phi, theta, psi) -> np.ndarray:
    """Quaternion of the 3-2-1 Euler angles (roll phi, pitch theta, yaw psi) [rad].

    Returns the representative with ``q0 >= 0``, shape ``broadcast(phi, theta, psi) + (4,)``.
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (phi, theta, psi)))
    cf, sf = np.cos(phi / 2), np.sin(phi / 2)
    ct, st = np.cos(theta / 2), np.sin(theta / 2)
    cp, sp = np.cos(psi / 2), np.sin(psi / 2)
    q = np.stack(
        [
            cf * ct * cp + sf * st * sp,
            sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp,
            cf * ct * sp - sf * st * cp,
        ],
        axis=-1,
    )
    return np.where(q[..., :1] < 0, -q, q)


def euler_from_quat(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """3-2-1 Euler angles ``(phi, theta, psi)`` [rad] of ``q``; psi in (-pi, pi]."""
    q = quat_normalize(q)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    phi = np.arctan2(2 * (q0 * q1 + q2 * q3), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
    theta = np.arcsin(np.clip(2 * (q0 * q2 - q1 * q3), -1.0, 1.0))
    psi = np.arctan2(2 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)
    return phi, theta, psi


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]x`` with ``[v]x w = v x w``, shape ``(..., 3, 3)``."""
    v = np.asarray(v, dtype=float)
    x, y, z = np.moveaxis(v, -1, 0)
    o = np.zeros_like(x)
    return np.stack(
        [np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)],
        axis=-2,
    )
