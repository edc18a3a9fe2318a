"""The modified Bryson-Frazier smoother, Eqs. (27)-(36) of the paper.

The adjoint variables start after the last sample at zero, which with the
update below gives Eqs. (27)-(28) at the last sample.  At each sample k,
going backwards (Eqs. 33-34, as restored in ERRATA.md; Bierman's form)::

    lambda_k(-) = (I - K_k H_k)^T lambda_k(+) - H_k^T D_k^-1 dz_k
    Lambda_k(-) = (I - K_k H_k)^T Lambda_k(+) (I - K_k H_k) + H_k^T D_k^-1 H_k

and between samples the adjoint equations ``lambda_dot = -F^T lambda`` and
``Lambda_dot = -F^T Lambda - Lambda F`` (Eqs. 31-32) are integrated backwards
from t_k(-) to t_{k-1}(+).  Their exact solution over the interval is
``lambda_{k-1}(+) = Phi_k^T lambda_k(-)`` and
``Lambda_{k-1}(+) = Phi_k^T Lambda_k(-) Phi_k`` with the transition matrix
``Phi_k`` that the filter integrated (RK4, the same substeps) alongside the
Riccati equation; using it makes the smoother the exact adjoint of the
filter's discretisation, so for a linear system it equals the
Rauch-Tung-Striebel smoother of that discretisation.  The smoothed estimates
correct the filter's (Eqs. 35-36)::

    x_k = x_k(+) - P_k(+) lambda_k(+)
    P_k = P_k(+) - P_k(+) Lambda_k(+) P_k(+)

and ``normalize`` (the quaternion renormalisation, Eq. 22) is applied to x_k.
Only the channels used by the filter at a sample enter its update.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .ekf import FilterResult

__all__ = ["SmootherResult", "mbf_smoother"]


@dataclass(frozen=True)
class SmootherResult:
    """Smoothed states ``x`` (N, n) and covariances ``P`` (N, n, n) at the sample times ``t`` (N,).

    The compiled smoother (:mod:`ebm.fastfilter`) keeps only the diagonal: ``P`` is None and
    ``variance`` (N, n) holds diag P; it also computes the noise statistics of :mod:`ebm.noise`,
    ``measurement_variance`` (N, m), ``gm_statistic`` (N, 6) and ``walk_statistic`` (N, n).  The reference
    (:func:`mbf_smoother` with ``adjoints=True``) keeps instead the adjoint variables after each
    sample's update, ``lam_prior`` (N, n) and ``Lam_prior`` (N, n, n): lambda_k(-) and Lambda_k(-),
    from which :mod:`ebm.noise` computes the same statistics.
    """

    t: np.ndarray
    x: np.ndarray
    P: np.ndarray | None = None
    variance: np.ndarray | None = None
    measurement_variance: np.ndarray | None = None
    gm_statistic: np.ndarray | None = None
    walk_statistic: np.ndarray | None = None
    lam_prior: np.ndarray | None = None
    Lam_prior: np.ndarray | None = None

    def __post_init__(self):
        if self.P is None and self.variance is None:
            raise ValueError("a SmootherResult needs P or variance")

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviation of each smoothed state, shape (N, n)."""
        var = np.diagonal(self.P, axis1=1, axis2=2) if self.P is not None else self.variance
        return np.sqrt(np.clip(var, 0.0, None))


def mbf_smoother(result: FilterResult, normalize: Callable[[np.ndarray], np.ndarray] | None = None,
                 adjoints: bool = False) -> SmootherResult:
    """Smooth a :class:`~ebm.ekf.FilterResult` backwards (Eqs. 27-36); ``adjoints`` keeps lambda_k(-) and
    Lambda_k(-) (after each sample's update, Eqs. 33-34) in the result."""
    N, n = result.x_post.shape
    I = np.eye(n)
    lam = np.zeros(n)  # lambda_N(+): nothing after the last sample
    Lam = np.zeros((n, n))
    xs = np.empty((N, n))
    Ps = np.empty((N, n, n))
    lams = np.empty((N, n)) if adjoints else None
    Lams = np.empty((N, n, n)) if adjoints else None
    for k in range(N - 1, -1, -1):
        Pk = result.P_post[k]
        x = result.x_post[k] - Pk @ lam  # Eq. (35)
        Ps[k] = Pk - Pk @ Lam @ Pk  # Eq. (36)
        Ps[k] = 0.5 * (Ps[k] + Ps[k].T)
        xs[k] = x if normalize is None else normalize(x)
        A = (I - result.K[k] @ result.H[k]).T  # (I - K H)^T over the used channels (K is zero elsewhere)
        lam = A @ lam - result.HtDinv_dz[k]  # Eq. (33)
        Lam = A @ Lam @ A.T + result.HtDinvH[k]  # Eq. (34)
        Lam = 0.5 * (Lam + Lam.T)
        if adjoints:
            lams[k], Lams[k] = lam, Lam
        if k > 0:
            Phi = result.Phi[k]
            lam = Phi.T @ lam  # Eq. (31), exact over the interval
            Lam = Phi.T @ Lam @ Phi  # Eq. (32)
    return SmootherResult(t=result.t, x=xs, P=Ps, lam_prior=lams, Lam_prior=Lams)
