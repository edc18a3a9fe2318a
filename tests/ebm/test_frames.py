"""Quaternion conventions checked against scipy.spatial.transform.Rotation."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ebm.frames import (
    dcm_body_from_ned,
    euler_from_quat,
    gravity_body,
    quat_derivative,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    quat_omega_matrix,
    skew,
)

RNG = np.random.default_rng(7)


def _random_quats(n):
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _scipy(q):
    """scipy Rotation of our scalar-first quaternion (scipy is scalar-last)."""
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], axis=-1))


def test_dcm_is_the_transpose_of_scipys_body_to_ned_matrix():
    """Our q rotates body vectors into NED, so C_bn is scipy's matrix transposed."""
    q = _random_quats(50)
    assert np.allclose(dcm_body_from_ned(q), np.transpose(_scipy(q).as_matrix(), (0, 2, 1)), atol=1e-14)


def test_euler_angles_match_scipy_zyx():
    """quat_from_euler / euler_from_quat are scipy's intrinsic yaw-pitch-roll ('ZYX')."""
    psi, theta, phi = RNG.uniform(-np.pi, np.pi, 40), RNG.uniform(-1.5, 1.5, 40), RNG.uniform(-np.pi, np.pi, 40)
    q = quat_from_euler(phi, theta, psi)
    r = Rotation.from_euler("ZYX", np.stack([psi, theta, phi], axis=1))
    ours = _scipy(q)
    assert np.allclose((ours.inv() * r).magnitude(), 0.0, atol=1e-12)
    back = euler_from_quat(q)
    assert np.allclose(back, (phi, theta, psi), atol=1e-12)
    assert np.all(q[:, 0] >= 0)


def test_gravity_terms_are_the_papers():
    """g_b equals C_bn (0, 0, g) and the ERRATA's component form."""
    q = _random_quats(20)
    g = 9.80665
    expected = np.einsum("bij,j->bi", dcm_body_from_ned(q), [0.0, 0.0, g])
    q0, q1, q2, q3 = q.T
    errata = g * np.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0**2 - q1**2 - q2**2 + q3**2], axis=1)
    assert np.allclose(gravity_body(q, g), expected, atol=1e-12)
    assert np.allclose(gravity_body(q, g), errata, atol=1e-12)


def test_kinematics_match_a_finite_rotation():
    """Eq. (3): q(t + h) from q_dot agrees with rotating by omega h in body axes (scipy)."""
    q = _random_quats(10)
    omega = RNG.normal(size=(10, 3))
    h = 1e-6
    exact = (_scipy(q) * Rotation.from_rotvec(omega * h)).as_quat()
    exact = np.concatenate([exact[:, 3:], exact[:, :3]], axis=1)
    exact *= np.sign(np.sum(exact * q, axis=1, keepdims=True))
    numeric = (exact - q) / h
    assert np.allclose(quat_derivative(q, omega), numeric, atol=1e-5)
    omega_form = 0.5 * np.einsum("bij,bj->bi", quat_omega_matrix(omega), q)
    assert np.allclose(quat_derivative(q, omega), omega_form, atol=1e-14)


def test_quaternion_product_and_normalisation():
    """Hamilton product matches scipy composition; Eq. (22) gives unit norm."""
    a, b = _random_quats(5), _random_quats(5)
    ab = quat_multiply(a, b)
    ref = (_scipy(a) * _scipy(b)).as_quat()
    ref = np.concatenate([ref[:, 3:], ref[:, :3]], axis=1)
    assert np.allclose(np.abs(np.sum(ab * ref, axis=1)), 1.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(quat_normalize(3.0 * a), axis=1), 1.0)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 4\)"):
        quat_normalize(np.ones(3))


def test_skew_is_the_cross_product():
    """[v]x w = v x w."""
    v, w = RNG.normal(size=(6, 3)), RNG.normal(size=(6, 3))
    assert np.allclose(np.einsum("bij,bj->bi", skew(v), w), np.cross(v, w))
