"""Exactness on a linear time-invariant Gaussian system: the EKF is the Kalman filter, the MBF smoother is RTS.

The reference is a textbook discrete Kalman filter and Rauch-Tung-Striebel smoother written here,
on the exact discretisation (matrix exponential, Van Loan's method for the process noise).
"""
import numpy as np
import pytest
from scipy.linalg import expm

from ebm.ekf import EKFModel, FilterError, ekf
from ebm.smoother import mbf_smoother

DT = 0.05


def _system():
    """6 states: two damped oscillators and a drifting bias pair; 3 measurements."""
    A = np.zeros((6, 6))
    A[0:2, 0:2] = [[0.0, 1.0], [-4.0, -0.6]]
    A[2:4, 2:4] = [[0.0, 1.0], [-9.0, -0.3]]
    A[0, 4] = 0.5
    A[4, 5] = 1.0
    A[5, 5] = -0.2
    Q = np.diag([1e-4, 0.05, 1e-4, 0.08, 1e-5, 0.01])
    C = np.array([[1.0, 0.0, 0.3, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.5, 0.0, 0.0]])
    R = np.diag([0.01, 0.02, 0.05])
    return A, Q, C, R


def _simulate(A, Q, C, R, N, rng):
    Phi, Qd = _discretise(A, Q)
    x = rng.normal(size=6)
    xs, zs = [], []
    for _ in range(N):
        xs.append(x)
        zs.append(C @ x + rng.multivariate_normal(np.zeros(3), R))
        x = Phi @ x + rng.multivariate_normal(np.zeros(6), Qd)
    return np.array(xs), np.array(zs)


def _discretise(A, Q):
    """Phi = expm(A dt); Qd by Van Loan's method."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Q
    M[n:, n:] = A.T
    E = expm(M * DT)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def _textbook_kf(Phi, Qd, C, R, z, x0, P0):
    N = z.shape[0]
    n = x0.size
    xp, Pp, xf, Pf = (np.empty((N, n)), np.empty((N, n, n)), np.empty((N, n)), np.empty((N, n, n)))
    x, P = x0, P0
    for k in range(N):
        if k:
            x, P = Phi @ x, Phi @ P @ Phi.T + Qd
        xp[k], Pp[k] = x, P
        used = np.isfinite(z[k])
        if used.any():
            Cu = C[used]
            S = Cu @ P @ Cu.T + R[np.ix_(used, used)]
            K = P @ Cu.T @ np.linalg.inv(S)
            x = x + K @ (z[k, used] - Cu @ x)
            P = (np.eye(n) - K @ Cu) @ P
        xf[k], Pf[k] = x, P
    return xp, Pp, xf, Pf


def _textbook_rts(Phi_list, xp, Pp, xf, Pf):
    N = xf.shape[0]
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(N - 2, -1, -1):
        Phi = Phi_list[k + 1]
        G = Pf[k] @ Phi.T @ np.linalg.inv(Pp[k + 1])
        xs[k] = xf[k] + G @ (xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + G @ (Ps[k + 1] - Pp[k + 1]) @ G.T
    return xs, Ps


def _model(A, Q, C, R, substeps):
    return EKFModel(f=lambda x: A @ x, F=lambda x: A, h=lambda x: C @ x, H=lambda x: C, Q=Q, R=R, substeps=substeps)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def case():
    A, Q, C, R = _system()
    rng = np.random.default_rng(42)
    _, z = _simulate(A, Q, C, R, 200, rng)
    z[rng.random(z.shape) < 0.05] = np.nan  # missing values in every channel
    z[17] = np.nan  # and one sample with none
    x0, P0 = np.zeros(6), np.eye(6)
    return A, Q, C, R, z, x0, P0


def test_ekf_equals_the_kalman_filter_on_a_linear_system(case):
    """Priors and posteriors (means and covariances) equal the textbook KF's to 1e-8 relative."""
    A, Q, C, R, z, x0, P0 = case
    res = ekf(_model(A, Q, C, R, substeps=4), DT * np.arange(len(z)), z, x0, P0)
    Phi, Qd = _discretise(A, Q)
    xp, Pp, xf, Pf = _textbook_kf(Phi, Qd, C, R, z, x0, P0)
    assert _rel(res.x_prior, xp) < 1e-8 and _rel(res.P_prior, Pp) < 1e-8
    assert _rel(res.x_post, xf) < 1e-8 and _rel(res.P_post, Pf) < 1e-8
    assert _rel(res.Phi[1:], np.broadcast_to(Phi, res.Phi[1:].shape)) < 1e-8
    assert np.isnan(res.innovation[17]).all() and not res.used[17].any()


def test_mbf_equals_rts_on_a_linear_system(case):
    """Smoothed means and covariances equal the textbook RTS smoother's to 1e-8 relative."""
    A, Q, C, R, z, x0, P0 = case
    res = ekf(_model(A, Q, C, R, substeps=8), DT * np.arange(len(z)), z, x0, P0)
    sm = mbf_smoother(res)
    Phi, Qd = _discretise(A, Q)
    xp, Pp, xf, Pf = _textbook_kf(Phi, Qd, C, R, z, x0, P0)
    xs, Ps = _textbook_rts([Phi] * len(z), xp, Pp, xf, Pf)
    assert _rel(sm.x, xs) < 1e-8 and _rel(sm.P, Ps) < 1e-8
    # with the filter's own discretisation the identity is algebraic
    xs2, Ps2 = _textbook_rts(res.Phi, res.x_prior, res.P_prior, res.x_post, res.P_post)
    assert _rel(sm.x, xs2) < 1e-10 and _rel(sm.P, Ps2) < 1e-10


def test_smoothing_reduces_the_error_and_the_covariance(case):
    """On simulated truth the smoother's error is lower than the filter's, and P_smooth <= P_filter."""
    A, Q, C, R, _, x0, P0 = case
    rng = np.random.default_rng(3)
    truth, z = _simulate(A, Q, C, R, 400, rng)
    res = ekf(_model(A, Q, C, R, substeps=4), DT * np.arange(len(z)), z, x0, P0)
    sm = mbf_smoother(res)
    assert np.mean((sm.x - truth) ** 2) < 0.8 * np.mean((res.x_post - truth) ** 2)
    gap = res.P_post - sm.P
    assert np.min(np.linalg.eigvalsh(gap)) > -1e-12
    # and the smoother is consistent: normalised errors have unit variance
    nees = np.einsum("ki,kij,kj->k", sm.x - truth, np.linalg.inv(sm.P), sm.x - truth)
    assert 0.8 * 6 < nees[50:].mean() < 1.2 * 6


def test_joseph_form_keeps_the_covariance_positive_where_the_simple_update_cancels():
    """A huge prior and a nearly noise-free sensor: (I - K H) P rounds to 0 or below, the Joseph form keeps ~R."""
    P0 = np.diag([1e8, 1.0])
    model = EKFModel(f=lambda x: np.zeros(2), F=lambda x: np.zeros((2, 2)), h=lambda x: x[:1], H=lambda x: np.array([[1.0, 0.0]]),
                     Q=np.zeros((2, 2)), R=np.array([[1e-10]]), substeps=1)
    res = ekf(model, np.array([0.0]), np.array([[0.3]]), np.zeros(2), P0)
    exact = 1.0 / (1.0 / 1e8 + 1.0 / 1e-10)  # information form, no cancellation
    K = P0[0, 0] / (P0[0, 0] + 1e-10)
    simple = (1.0 - K) * P0[0, 0]  # the textbook update in floating point
    assert simple <= 0.5 * exact  # it has lost the variance
    assert res.P_post[0, 0, 0] == pytest.approx(exact, rel=1e-3)
    assert np.min(np.linalg.eigvalsh(res.P_post[0])) > 0


def test_a_long_data_gap_keeps_the_covariance_positive_definite(case):
    """A 2 s gap with every channel missing and a 1 s hole in the time axis: P stays positive definite."""
    A, Q, C, R, z, x0, P0 = case
    z = z.copy()
    z[60:100] = np.nan
    t = DT * np.arange(len(z))
    t[130:] += 1.0  # samples dropped
    res = ekf(_model(A, Q, C, R, substeps=2), t, z, x0, P0)
    assert np.min(np.linalg.eigvalsh(res.P_prior)) > 0 and np.min(np.linalg.eigvalsh(res.P_post)) > 0
    assert np.isnan(res.nis[60:100]).all() and np.isfinite(res.nis[100:]).all()
    sm = mbf_smoother(res)
    assert np.min(np.linalg.eigvalsh(sm.P)) > -1e-12


def test_a_diverging_model_is_reported_with_the_time():
    """A state that overflows stops the filter with an error naming the sample time."""
    model = EKFModel(f=lambda x: x**3, F=lambda x: np.diag(3 * x**2), h=lambda x: x, H=lambda x: np.eye(1),
                     Q=np.eye(1), R=np.eye(1), substeps=1)
    z = np.full((400, 1), np.nan)
    with pytest.raises(FilterError, match=r"not finite at t = \d"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ekf(model, np.arange(400) * 0.5, z, np.array([2.0]), np.eye(1))


def test_wrapped_channels_take_the_short_way_round():
    """An angle measured at -179 deg of a state at +179 deg gives an innovation of -2 deg, not +358."""
    model = EKFModel(f=lambda x: np.zeros(1), F=lambda x: np.zeros((1, 1)), h=lambda x: x, H=lambda x: np.eye(1),
                     Q=np.zeros((1, 1)), R=np.eye(1) * 1e-4, substeps=1, wrapped=np.array([True]))
    z = np.radians([[-179.0]])
    res = ekf(model, np.array([0.0]), z, np.radians([179.0]), np.eye(1) * 1e-2)
    assert np.degrees(res.innovation[0, 0]) == pytest.approx(2.0)
