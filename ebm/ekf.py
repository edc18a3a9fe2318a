"""Continuous-discrete extended Kalman filter, Eqs. (19)-(26) of the paper.

Between samples the state and the transition matrix,

    x_dot = f(x)                          (19)
    Phi_dot = F Phi,                      F = df/dx at the estimate (21)

are integrated by fourth-order Runge-Kutta, ``substeps`` steps per nominal
sample interval (more over a longer gap).  The Riccati equation (20),
``P_dot = F P + P F^T + Q``, is solved over each step in its exact form
``P <- Phi P Phi^T + Q_d`` with ``Q_d = int Phi(h, s) Q Phi(h, s)^T ds`` by
Simpson's rule (the half-step transition from the step's midpoint Jacobian).
Unlike Runge-Kutta on Eq. (20) itself, this keeps P symmetric positive
definite by construction, through long data gaps too, and makes the
smoother's adjoint exact for the covariance as well as the mean.  At a sample the gain comes from a Cholesky solve (no
explicit inverse),

    D = H P(-) H^T + R,   K = P(-) H^T D^-1               (23), (29)
    x(+) = x(-) + K (z - h(x(-)))                         (25)
    P(+) = (I - K H) P(-) (I - K H)^T + K R K^T           (Joseph form of 26)

and ``normalize`` (e.g. the quaternion renormalisation of Eq. 22) is applied
to x(+).  A missing value (NaN) in a channel at a sample skips that channel
there; a sample with every channel missing is a pure prediction.

The filter is generic: :class:`EKFModel` holds the callbacks, and
:mod:`ebm.estimation` builds the EBM model from the physics core.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import linalg

__all__ = ["EKFModel", "FilterResult", "ekf", "FilterError", "discretize", "substeps_for"]


class FilterError(RuntimeError):
    """The filter could not continue (non-finite state, innovation covariance not positive definite)."""


@dataclass(frozen=True)
class EKFModel:
    """A continuous-time model with discrete measurements.

    Attributes
    ----------
    f : callable ``f(x) -> (n,)``          state derivative, Eq. (19)
    F : callable ``F(x) -> (n, n)``        its Jacobian, Eq. (21)
    h : callable ``h(x) -> (m,)``          measurement model, Eq. (8)
    H : callable ``H(x) -> (m, n)``        its Jacobian, Eq. (24)
    Q : ndarray (n, n)                     process-noise spectral density [unit^2 / s]
    R : ndarray (m, m)                     measurement-noise covariance [unit^2]
    normalize : callable ``x -> x`` or None  applied after every update (Eq. 22)
    substeps : int                         RK4 steps per sample interval
    wrapped : ndarray (m,) bool or None    channels whose innovations are angles wrapped to (-pi, pi]
    """

    f: Callable[[np.ndarray], np.ndarray]
    F: Callable[[np.ndarray], np.ndarray]
    h: Callable[[np.ndarray], np.ndarray]
    H: Callable[[np.ndarray], np.ndarray]
    Q: np.ndarray
    R: np.ndarray
    normalize: Callable[[np.ndarray], np.ndarray] | None = None
    substeps: int = 2
    wrapped: np.ndarray | None = None


@dataclass(frozen=True)
class FilterResult:
    """What the filter computed, time first (N samples, n states, m channels).

    :func:`ekf` fills every field but the last three.  The compiled filter (:mod:`ebm.fastfilter`)
    keeps only what its users need: ``t``, ``x_post``, ``innovation``, ``used``, ``nis`` and the
    optional ``variance_post``, ``innovation_variance`` and ``log_det_D``; its matrix fields are None
    (``method`` says which ran).

    Attributes
    ----------
    t : (N,)  [s]
    x_prior, x_post : (N, n)         x_k(-), x_k(+)
    P_prior, P_post : (N, n, n)      P_k(-), P_k(+)
    Phi : (N, n, n)                  transition t_{k-1}(+) -> t_k(-); Phi[0] = I
    innovation : (N, m)              z_k - h(x_k(-)); NaN where the channel was missing
    D : (N, m, m)                    H P(-) H^T + R over all channels (Eq. 29)
    H : (N, m, n)                    measurement Jacobian at x_k(-) (Eq. 24)
    K : (N, n, m)                    gain; zero columns for missing channels (Eq. 23)
    used : (N, m) bool               channels used in each update
    HtDinv_dz : (N, n)               H^T D^-1 dz over the used channels (smoother, Eq. 33)
    HtDinvH : (N, n, n)              H^T D^-1 H over the used channels (smoother, Eq. 34)
    nis : (N,)                       dz^T D^-1 dz over the used channels; NaN where none was used
    variance_post : (N, n) or None   diag P_k(+), where ``P_post`` is not kept
    innovation_variance : (N, m) or None  diag D over all channels, where ``D`` is not kept
    log_det_D : (N,) or None         log det D over the used channels (NaN where none was used)
    method : str                     'reference' (:func:`ekf`) or 'compiled' (:mod:`ebm.fastfilter`)
    """

    t: np.ndarray
    x_prior: np.ndarray | None = None
    x_post: np.ndarray | None = None
    P_prior: np.ndarray | None = None
    P_post: np.ndarray | None = None
    Phi: np.ndarray | None = None
    innovation: np.ndarray | None = None
    D: np.ndarray | None = None
    H: np.ndarray | None = None
    K: np.ndarray | None = None
    used: np.ndarray | None = None
    HtDinv_dz: np.ndarray | None = None
    HtDinvH: np.ndarray | None = None
    nis: np.ndarray | None = None
    variance_post: np.ndarray | None = None
    innovation_variance: np.ndarray | None = None
    log_det_D: np.ndarray | None = None
    method: str = "reference"

    def __post_init__(self):
        missing = [k for k in ("x_post", "innovation", "used", "nis") if getattr(self, k) is None]
        if missing:
            raise ValueError(f"a FilterResult needs {', '.join(missing)}")
        if self.P_post is None and self.variance_post is None:
            raise ValueError("a FilterResult needs P_post or variance_post")
        if self.D is None and self.innovation_variance is None:
            raise ValueError("a FilterResult needs D or innovation_variance")

    @property
    def innovation_sigma(self) -> np.ndarray:
        """Predicted standard deviation of each innovation, sqrt(diag D), shape (N, m)."""
        if self.D is None:
            return np.sqrt(self.innovation_variance)
        return np.sqrt(np.diagonal(self.D, axis1=1, axis2=2))

    @property
    def sigma_post(self) -> np.ndarray:
        """Standard deviation of each filtered state, sqrt(diag P_k(+)), shape (N, n)."""
        if self.P_post is None:
            return np.sqrt(self.variance_post)
        return np.sqrt(np.diagonal(self.P_post, axis1=1, axis2=2))


def _rk4_step(model: EKFModel, x: np.ndarray, h: float):
    """One RK4 step of length ``h``: the state, its transition matrix Phi and the process noise
    ``Q_d = int_0^h Phi(h, s) Q Phi(h, s)^T ds`` (Simpson) over the step."""
    I = np.eye(x.size)
    Q = model.Q
    F1 = model.F(x)
    k1 = model.f(x)
    x2 = x + 0.5 * h * k1
    F2 = model.F(x2)
    k2 = model.f(x2)
    x3 = x + 0.5 * h * k2
    F3 = model.F(x3)
    k3 = model.f(x3)
    x4 = x + h * k3
    F4 = model.F(x4)
    k4 = model.f(x4)
    x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    # RK4 for Phi_dot = F Phi from I over the step, with the stages' Jacobians
    L1 = F1
    L2 = F2 @ (I + 0.5 * h * L1)
    L3 = F3 @ (I + 0.5 * h * L2)
    L4 = F4 @ (I + h * L3)
    Phi = I + (h / 6.0) * (L1 + 2.0 * L2 + 2.0 * L3 + L4)
    # Q_d = int_0^h Phi(h, s) Q Phi(h, s)^T ds by Simpson; Phi(h, h/2) from the midpoint Jacobian
    A = 0.25 * h * (F2 + F3)
    A2 = A @ A
    Phi_half = I + A + 0.5 * A2 + (A2 @ A) / 6.0
    Qd = (h / 6.0) * (Phi @ Q @ Phi.T + 4.0 * (Phi_half @ Q @ Phi_half.T) + Q)
    return x, Phi, Qd


def _propagate(model: EKFModel, x: np.ndarray, P: np.ndarray, dt: float, steps: int):
    """x by RK4, Phi by RK4 and P by Phi P Phi^T + Q_d (Simpson) over ``dt`` in ``steps`` steps."""
    h = dt / steps
    Phi_total = np.eye(x.size)
    for _ in range(steps):
        x, Phi, Qd = _rk4_step(model, x, h)
        P = Phi @ P @ Phi.T + Qd
        P = 0.5 * (P + P.T)
        Phi_total = Phi @ Phi_total
    return x, P, Phi_total


def discretize(model: EKFModel, x: np.ndarray, dt: float, steps: int):
    """The filter's discretisation over one interval ``dt`` in ``steps`` RK4 steps, as one linear map:
    ``(x(t + dt), Phi, Q_d)`` such that ``Phi P Phi^T + Q_d`` is the covariance the filter propagates
    (for a discrete-time filter built on the same model, e.g. a benchmark's baseline)."""
    h = dt / steps
    Phi_total = np.eye(x.size)
    Qd_total = np.zeros((x.size, x.size))
    for _ in range(steps):
        x, Phi, Qd = _rk4_step(model, x, h)
        Qd_total = Phi @ Qd_total @ Phi.T + Qd
        Phi_total = Phi @ Phi_total
    return x, Phi_total, 0.5 * (Qd_total + Qd_total.T)


def substeps_for(model: EKFModel, dt: float, dt_nominal: float) -> int:
    """RK4 steps over an interval ``dt``: ``model.substeps`` per nominal interval, more over a longer gap."""
    return max(model.substeps, int(np.ceil(model.substeps * dt / dt_nominal - 1e-9)))


def ekf(model: EKFModel, t: np.ndarray, z: np.ndarray, x0: np.ndarray, P0: np.ndarray) -> FilterResult:
    """Run the filter over the samples ``z`` (N, m) at times ``t`` (N,), starting at ``t[0]`` from ``x0``, ``P0``.

    ``x0``, ``P0`` are the prior at the first sample (x_0(-), P_0(-)).  An
    interval longer than the median sample interval gets proportionally more
    RK4 steps.

    Raises
    ------
    FilterError
        The state or covariance became non-finite, or an innovation covariance
        was not positive definite; the message gives the sample time.
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    N, m = z.shape
    n = x0.size
    if t.shape != (N,):
        raise ValueError(f"t must have shape ({N},) like z's first axis, got {t.shape}")
    if P0.shape != (n, n) or model.Q.shape != (n, n) or model.R.shape != (m, m):
        raise ValueError(f"shapes: x0 ({n},), P0 {P0.shape}, Q {model.Q.shape}, R {model.R.shape}, z (N, {m})")
    out = {
        "x_prior": np.empty((N, n)), "x_post": np.empty((N, n)),
        "P_prior": np.empty((N, n, n)), "P_post": np.empty((N, n, n)), "Phi": np.empty((N, n, n)),
        "innovation": np.full((N, m), np.nan), "D": np.empty((N, m, m)), "H": np.empty((N, m, n)),
        "K": np.zeros((N, n, m)), "used": np.zeros((N, m), bool),
        "HtDinv_dz": np.zeros((N, n)), "HtDinvH": np.zeros((N, n, n)), "nis": np.full(N, np.nan),
    }
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(P0))):
        raise FilterError("the initial state or covariance is not finite")
    dt_nominal = float(np.median(np.diff(t))) if N > 1 else 1.0
    x, P = np.array(x0, dtype=float), np.array(P0, dtype=float)
    I = np.eye(n)
    R = model.R
    for k in range(N):
        if k == 0:
            Phi = I.copy()
        else:
            dt = t[k] - t[k - 1]
            x, P, Phi = _propagate(model, x, P, dt, substeps_for(model, dt, dt_nominal))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise FilterError(f"state or covariance is not finite at t = {t[k]:.3f} s")
        out["x_prior"][k], out["P_prior"][k], out["Phi"][k] = x, P, Phi
        Hk = model.H(x)
        D_all = Hk @ P @ Hk.T + R
        out["H"][k], out["D"][k] = Hk, D_all
        used = np.isfinite(z[k])
        out["used"][k] = used
        if used.any():
            Hu = Hk[used]
            dz = z[k] - model.h(x)
            if model.wrapped is not None:
                dz = np.where(model.wrapped, np.angle(np.exp(1j * dz)), dz)
            dz = dz[used]
            Du = D_all[np.ix_(used, used)]
            try:
                cho = linalg.cho_factor(Du, lower=True, check_finite=False)
            except linalg.LinAlgError:
                raise FilterError(f"innovation covariance is not positive definite at t = {t[k]:.3f} s") from None
            Dinv_H = linalg.cho_solve(cho, Hu, check_finite=False)  # D^-1 H
            K = (P @ Dinv_H.T)  # P H^T D^-1 (D, P symmetric), Eq. (23)
            x = x + K @ dz  # Eq. (25)
            IKH = I - K @ Hu
            P = IKH @ P @ IKH.T + K @ R[np.ix_(used, used)] @ K.T  # Joseph form of Eq. (26)
            P = 0.5 * (P + P.T)
            if model.normalize is not None:
                x = model.normalize(x)  # Eq. (22)
            out["innovation"][k, used] = dz
            out["K"][k][:, used] = K
            out["HtDinv_dz"][k] = Dinv_H.T @ dz
            out["HtDinvH"][k] = Hu.T @ Dinv_H
            out["nis"][k] = float(dz @ linalg.cho_solve(cho, dz, check_finite=False))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise FilterError(f"state or covariance is not finite after the update at t = {t[k]:.3f} s")
        out["x_post"][k], out["P_post"][k] = x, P
    return FilterResult(t=t, **out)
