"""The baseline a user would otherwise write: the same estimation done with filterpy.

filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` does the predict and update steps with ebm's
model (the same f, F, h, H, Q, R, prior and measurements: :func:`ebm.estimation.estimation_problem`)
and ebm's discretisation (the RK4 state, transition matrix and Simpson process noise of each interval,
:func:`ebm.ekf.discretize`, set as filterpy's ``F`` and ``Q``); its update is filterpy's own (explicit
inverse of S, Joseph form), over the channels present at each sample, with angle channels' residuals
wrapped and the quaternion renormalised after each update (Eq. 22) as in ebm.  The smoother is a
Rauch-Tung-Striebel pass over the stored priors, posteriors and transition matrices, written as
filterpy's ``rts_smoother`` is but with the filter's nonlinear prediction ``x_{k+1}(-)`` in place of
``F x_k`` (filterpy's own is for linear models: with a nonlinear f, ``F x_k`` is not the prediction).

For a linear model the RTS smoother equals ebm's modified Bryson-Frazier smoother of the same
discretisation exactly; here they agree to the linearisation's round-off (``max_sigma_difference``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from ebm.ekf import discretize, substeps_for
from ebm.estimation import EstimationProblem

__all__ = ["BaselineResult", "filterpy_smooth"]


@dataclass(frozen=True)
class BaselineResult:
    """Filtered and smoothed states (N, n) and smoothed covariances (N, n, n) of the baseline."""

    x_filter: np.ndarray
    x: np.ndarray
    P: np.ndarray


class _Prediction(ExtendedKalmanFilter):
    """filterpy's EKF with the state prediction replaced by ebm's RK4 (``predict_x``'s documented use)."""

    x_next: np.ndarray

    def predict_x(self, u=0):
        self.x = self.x_next


def filterpy_smooth(problem: EstimationProblem) -> BaselineResult:
    """Filter (filterpy EKF) and smooth (RTS) ``problem`` as the module docstring says."""
    model, t, z = problem.model, problem.t, problem.z
    N, m = z.shape
    n = problem.x0.size
    kf = _Prediction(dim_x=n, dim_z=m)
    kf.x = problem.x0.reshape(n, 1).copy()
    kf.P = problem.P0.copy()
    wrapped = model.wrapped if model.wrapped is not None else np.zeros(m, bool)
    dt_nominal = float(np.median(np.diff(t))) if N > 1 else 1.0
    xs_prior, xs_post = np.empty((N, n)), np.empty((N, n))
    Ps_prior, Ps_post, Phis = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n, n))
    Phis[0] = np.eye(n)
    for k in range(N):
        if k > 0:
            dt = t[k] - t[k - 1]
            x_next, kf.F, kf.Q = discretize(model, kf.x[:, 0], dt, substeps_for(model, dt, dt_nominal))
            kf.x_next = x_next.reshape(n, 1)
            kf.predict()
            Phis[k] = kf.F
        xs_prior[k], Ps_prior[k] = kf.x[:, 0], kf.P
        used = np.isfinite(z[k])
        if used.any():
            wrap = wrapped[used]

            def residual(a, b, wrap=wrap):
                d = a - b
                d[wrap] = np.angle(np.exp(1j * d[wrap]))
                return d

            kf.update(z[k, used].reshape(-1, 1),
                      HJacobian=lambda x, used=used: model.H(x[:, 0])[used],
                      Hx=lambda x, used=used: model.h(x[:, 0])[used].reshape(-1, 1),
                      R=model.R[np.ix_(used, used)], residual=residual)
            if model.normalize is not None:
                kf.x = model.normalize(kf.x[:, 0]).reshape(n, 1)
        xs_post[k], Ps_post[k] = kf.x[:, 0], kf.P
    # Rauch-Tung-Striebel, backwards over the stored matrices
    x, P = xs_post.copy(), Ps_post.copy()
    for k in range(N - 2, -1, -1):
        F = Phis[k + 1]
        C = P[k] @ F.T @ np.linalg.inv(Ps_prior[k + 1])
        x[k] = x[k] + C @ (x[k + 1] - xs_prior[k + 1])
        P[k] = P[k] + C @ (P[k + 1] - Ps_prior[k + 1]) @ C.T
    if model.normalize is not None:  # on the output only, as ebm's smoother does
        x = np.array([model.normalize(xk) for xk in x])
    return BaselineResult(x_filter=xs_post, x=x, P=P)


def max_sigma_difference(a: np.ndarray, b: np.ndarray, sigma: np.ndarray) -> float:
    """The largest |a - b| in units of the smoothed standard deviation, over all samples and states."""
    return float(np.max(np.abs(a - b) / np.maximum(sigma, 1e-300)))
