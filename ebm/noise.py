"""Noise statistics from the recordings themselves: expectation-maximisation over filter and smoother passes.

A datasheet sigma describes a sensor on a bench.  In flight the same channel carries quantisation,
vibration, buffet, probe dynamics and boom flexibility, and the forces and moments change as fast
as the maneuver makes them: a filter tuned from the datasheet is inconsistent on real data (its
innovations leave their chi-square bounds and it is judged diverged).  This module estimates, per
maneuver and by maximum likelihood, the measurement-noise variance ``r_i`` of each channel and the
spectral density ``q_b`` of the white noise driving each Gauss-Markov force or moment (the
``X_ddot .. N_ddot`` states of Eq. 6), with the expectation-maximisation algorithm of Shumway &
Stoffer (J. Time Series Anal. 3, 1982) written in the adjoint variables of the modified
Bryson-Frazier smoother (Bierman, *Factorization Methods for Discrete Sequential Estimation*,
1977, ch. X).  Each iteration is one filter and smoother pass (E-step) and the closed-form
updates below (M-step); the innovation likelihood never decreases (up to the linearisation of the
extended filter).

Measurement noise.  With ``v_k = z_k - h(x_k)`` the noise of sample k, its smoothed mean and
variance are ``eps_k = z_k - h(x_k|N)`` and ``h_i^T P_k|N h_i`` (H at the filter's linearisation
point), so::

    r_i <- mean_k ( eps_ki^2 + h_i^T P_k|N h_i )          over the samples where channel i is used

Process noise.  Between samples k-1 and k the white noise of density ``q_b`` on the third state of
Gauss-Markov block b (value, rate, acceleration) adds ``w_k`` with covariance ``q_b M(h)``, the
triple integrator's noise shape over the interval h (:func:`gm_noise_shape`).  Given all the data,
``E[w_k] = -q_b M lambda_b`` and ``Cov[w_k] = q_b M - q_b^2 M Lambda_bb M`` with the smoother's
adjoints after sample k's update (``lambda_k(-)``, ``Lambda_k(-)``, Eqs. 33-34; ``x_k|N = x_k(-) -
P_k(-) lambda_k(-)``), so that the M-step ``q_b <- (1 / 3K) sum_k tr(M^-1 E[w_k w_k^T])`` is::

    q_b <- q_b + q_b^2 / (3K) sum_k ( lambda_b^T M lambda_b - tr(M Lambda_bb) )    over the K intervals

The kinematic states' small model-noise densities (:data:`ebm.estimation.DEFAULT_MODEL_NOISE`)
and the calibrations' (none) are kept as they are.

The compiled smoother computes ``h_i^T P_k|N h_i`` and the bracket of the q update per sample
(:mod:`ebm.fastfilter`); :func:`statistics` computes the same from the reference smoother's full
matrices (``mbf_smoother(..., adjoints=True)``), and the tests hold the two equal.

Starting values.  A channel whose sigma the aircraft file gives starts there; one marked ``"auto"``
(or given none) starts from the white-noise level of its own samples, the robust scale of the
second differences (:func:`white_noise_sigma`).  The densities ``q_b`` start from the filter's
bandwidth rule (:mod:`ebm.estimation`).

Guards.  EM converges linearly, slowly where a parameter is weakly determined (a density heading
for zero, on a force the maneuver does not move, changes the likelihood ever less): iterations
stop when a cycle gains less than ``likelihood_tolerance`` in log-likelihood and changes no
measurement sigma by more than ``tolerance``, when no EM step gains any more (the extended
filter's likelihood is EM's only up to its linearisation: a step that loses is halved once), or
after ``max_iterations``.  A variance is kept above a floor: the quantisation of its channel
where the samples show one (``LSB^2 / 12``), and ``min_sigma_fraction`` of its starting sigma; a
density above ``min_bandwidth_fraction^6`` of its start (a hundredth of the starting bandwidth).  A
pass that fails numerically, or an iteration that lowers the likelihood by more than rounding,
ends the iteration with the best values found.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .ekf import FilterError
from .states import GM_QUANTITIES

__all__ = [
    "NoiseConfig", "NoiseEstimate", "estimate_noise", "statistics", "m_step", "gm_noise_shape",
    "white_noise_sigma", "quantisation_step", "innovation_nll", "process_indices", "WALK_STATES",
]


@dataclass(frozen=True)
class NoiseConfig:
    """Settings of the noise estimation (module docstring).

    ``max_iterations`` filter and smoother passes at most (besides the first, with the starting values);
    the iteration stops when a cycle raises the log-likelihood by less than ``likelihood_tolerance`` (1:
    what moving every parameter by a fraction of its standard error would) and changes no measurement
    sigma by more than ``tolerance`` (relative), or when no EM step raises it any more;
    ``accelerator`` "qn1" (the default) or "squarem" (:func:`estimate_noise`);
    ``estimate_process`` whether the process densities are estimated; ``min_sigma_fraction`` the
    floor of every estimated measurement sigma relative to its starting value; ``min_bandwidth_fraction``
    that of every density's bandwidth (a density scales with the sixth power of the bandwidth it gives
    the filter, :mod:`ebm.estimation`).
    """

    max_iterations: int = 20
    tolerance: float = 0.05
    likelihood_tolerance: float = 1.0
    accelerator: str = "qn1"
    estimate_process: bool = True
    min_sigma_fraction: float = 0.05
    min_bandwidth_fraction: float = 0.01

    def __post_init__(self):
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise ValueError(f"NoiseConfig.max_iterations = {self.max_iterations!r}: must be an integer >= 1")
        if not (0.0 < self.tolerance < 1.0):
            raise ValueError(f"NoiseConfig.tolerance = {self.tolerance!r}: must be in (0, 1)")
        if self.accelerator not in ("qn1", "squarem"):
            raise ValueError(f"NoiseConfig.accelerator = {self.accelerator!r}: must be 'qn1' or 'squarem'")
        if not (0.0 <= self.min_sigma_fraction < 1.0):
            raise ValueError(f"NoiseConfig.min_sigma_fraction = {self.min_sigma_fraction!r}: must be in [0, 1)")


@dataclass(frozen=True)
class NoiseEstimate:
    """What the noise estimation found for one maneuver.

    Attributes
    ----------
    channels : measurement channels, in the filter's order
    sigma_start, sigma : (m,)  starting and estimated noise standard deviation per channel (SI)
    estimated : (m,) bool      which channels' sigmas were estimated (the others kept as given)
    process_states : the states with a process-noise density the estimation may set: ``X_ddot .. N_ddot``,
                     then ``u v w z`` (:data:`WALK_STATES`) and any random-walk calibration
    q_start, q :               starting and estimated spectral densities of their driving noise
                               [m^2/s^9 for X..Z, rad^2/s^9 for L..N; m^2/s^3 for u v w, m^2/s for z]
    nll : (iterations + 1,)    innovation negative log-likelihood of each pass (the last with the final values)
    iterations : M-steps made
    converged : bool           the last M-step changed no sigma by more than the tolerance
    message : str              how the iteration ended
    """

    channels: tuple[str, ...]
    sigma_start: np.ndarray
    sigma: np.ndarray
    estimated: np.ndarray
    process_states: tuple[str, ...]
    q_start: np.ndarray
    q: np.ndarray
    nll: np.ndarray
    iterations: int
    converged: bool
    message: str

    def sigma_of(self, channel: str) -> float:
        """The estimated sigma of ``channel`` (SI)."""
        return float(self.sigma[self.channels.index(channel)])


#: the largest step of QN1 in a measurement variance's logarithm (a factor of 3) and in a density's (10): the
#: measurement noise starts near its answer, a density may be orders of magnitude from it
_MAX_LOG_STEP_R = float(np.log(3.0))
_MAX_LOG_STEP_Q = float(np.log(10.0))


def gm_noise_shape(h: float) -> np.ndarray:
    """The covariance, per unit spectral density, that white noise on the third state of a triple
    integrator (value, rate, acceleration) adds over an interval ``h`` [s]: ``int_0^h a(s) a(s)^T ds``
    with ``a(s) = (s^2/2, s, 1)``, shape (3, 3)."""
    h2 = h * h
    return np.array([[h2 * h2 * h / 20.0, h2 * h2 / 8.0, h2 * h / 6.0],
                     [h2 * h2 / 8.0, h2 * h / 3.0, h2 / 2.0],
                     [h2 * h / 6.0, h2 / 2.0, h]])


def white_noise_sigma(z: np.ndarray) -> float:
    """The standard deviation of white noise in the samples ``z`` (N,) (NaN skipped), from their second
    differences: ``var(d2 z) = 6 sigma^2`` for white noise on a signal smooth over three samples, with
    the median absolute deviation as the robust scale (a maneuver's own motion adds little at flight-test
    sampling rates).  NaN when fewer than 10 second differences are finite."""
    z = np.asarray(z, dtype=float)
    d2 = z[2:] - 2.0 * z[1:-1] + z[:-2]
    d2 = d2[np.isfinite(d2)]
    if d2.size < 10:
        return float("nan")
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    if mad == 0.0:  # a channel mostly constant at the resolution: its quantisation is its noise
        return quantisation_step(z) / np.sqrt(12.0)
    return mad / 0.6744897501960817 / np.sqrt(6.0)


def quantisation_step(z: np.ndarray) -> float:
    """The resolution of ``z``'s samples where they are quantised (every difference a multiple of one step
    within 1 %), else 0."""
    z = np.asarray(z, dtype=float)
    d = np.abs(np.diff(z[np.isfinite(z)]))
    d = d[d > 0]
    if d.size < 10:
        return 0.0
    step = float(np.min(d))
    ratio = d / step
    if np.all(np.abs(ratio - np.round(ratio)) < 0.01):
        return step
    return 0.0


def innovation_nll(fr) -> float:
    """The innovation negative log-likelihood of a filter run (constants dropped; :func:`ebm.hypotheses.filter_nll`)."""
    from .hypotheses import filter_nll

    return filter_nll(fr)


def _gm_indices(layout) -> list[int]:
    return [layout.index(f"{qty}_ddot") for qty in GM_QUANTITIES]


#: The kinematic states whose model-noise density the estimation sets besides the Gauss-Markov ones: the
#: velocities (gusts, which a calm-air model leaves out) and the altitude (static-pressure errors that vary
#: with angle of attack, sideslip and speed).
WALK_STATES: tuple[str, ...] = ("u", "v", "w", "z")


def process_indices(problem) -> list[int]:
    """The states whose process-noise density the estimation may set: the six Gauss-Markov noise states
    ``X_ddot .. N_ddot``, then those of :data:`WALK_STATES` and the calibrations that have a density (a
    random walk) in the problem's Q."""
    S = problem.layout
    q = np.diag(problem.model.Q)
    walks = [S.index(n) for n in WALK_STATES] + list(range(S.n)[S.CAL])
    return _gm_indices(S) + [i for i in walks if q[i] > 0]


def statistics(problem, fr, sm) -> tuple[np.ndarray, np.ndarray]:
    """The E-step's sums per sample (module docstring): ``hph`` (N, m), ``h_i^T P_k|N h_i`` of every used
    channel (NaN where unused), and ``qs`` (N, len(process_indices)): per Gauss-Markov block
    ``lambda_b^T M lambda_b - tr(M Lambda_bb)``, per other state ``h (lambda_i^2 - Lambda_ii)``
    (NaN at the first sample).  From the compiled smoother's own sums, or from the reference's full
    matrices (``fr`` from :func:`ebm.ekf.ekf`, ``sm`` from ``mbf_smoother(..., adjoints=True)``)."""
    S = problem.layout
    walks = process_indices(problem)[len(GM_QUANTITIES):]
    if sm.measurement_variance is not None and sm.gm_statistic is not None:
        return sm.measurement_variance, np.concatenate([sm.gm_statistic, sm.walk_statistic[:, walks]], axis=1)
    if fr.H is None or sm.P is None or sm.lam_prior is None:
        raise ValueError("statistics need the compiled smoother's sums, or the reference filter's H with "
                         "the reference smoother's P and adjoints (mbf_smoother(..., adjoints=True))")
    N, m = fr.used.shape
    hph = np.full((N, m), np.nan)
    HP = np.einsum("kin,knj->kij", fr.H, sm.P)
    both = np.einsum("kij,kij->ki", HP, fr.H)
    hph[fr.used] = both[fr.used]
    qs = np.full((N, len(GM_QUANTITIES) + len(walks)), np.nan)
    for k in range(1, N):
        h = float(fr.t[k] - fr.t[k - 1])
        M = gm_noise_shape(h)
        for b, qty in enumerate(GM_QUANTITIES):
            blk = S.gm_block(qty)
            lam = sm.lam_prior[k, blk]
            qs[k, b] = float(lam @ M @ lam - np.sum(M * sm.Lam_prior[k, blk, blk]))
        for j, i in enumerate(walks):
            qs[k, len(GM_QUANTITIES) + j] = h * (sm.lam_prior[k, i] ** 2 - sm.Lam_prior[k, i, i])
    return hph, qs


def m_step(problem, sm, hph: np.ndarray, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The M-step (module docstring): new measurement variances ``r`` (m,) and process-noise densities ``q``
    of :func:`process_indices` from the smoothed states of ``sm`` and the E-step's sums of :func:`statistics`
    (a Gauss-Markov block's three-dimensional noise, ``q + q^2 / (3K) sum``; the white noise on another
    state, ``q + q^2 / K sum``, the interval's noise taken as ``q h`` on that state alone)."""
    model = problem.model
    z = problem.z
    eps = z - model.h(sm.x)
    if model.wrapped is not None:
        w = np.asarray(model.wrapped, bool)
        eps[:, w] = np.angle(np.exp(1j * eps[:, w]))
    used = np.isfinite(z) & np.isfinite(hph)
    r_old = np.diag(model.R)
    r = r_old.copy()
    for i in range(z.shape[1]):
        u = used[:, i]
        if u.any():
            r[i] = float(np.mean(eps[u, i] ** 2 + hph[u, i]))
    q_old = np.diag(model.Q)[process_indices(problem)]
    dims = np.array([3.0] * len(GM_QUANTITIES) + [1.0] * (q_old.size - len(GM_QUANTITIES)))
    ok = np.isfinite(qs)
    K = ok.sum(axis=0)
    sums = np.where(ok, qs, 0.0).sum(axis=0)
    q = np.where(K > 0, q_old + q_old**2 * sums / (dims * np.maximum(K, 1)), q_old)
    return r, q


def _with_noise(problem, r: np.ndarray, q: np.ndarray):
    """``problem`` with measurement variances ``r`` and the densities ``q`` of :func:`process_indices` (the six
    Gauss-Markov ones first: a (6,) ``q`` sets those alone)."""
    Q = np.array(problem.model.Q, dtype=float)
    qi = process_indices(problem)[:len(q)]
    Q[qi, qi] = q
    return replace(problem, model=replace(problem.model, R=np.diag(r), Q=Q))


def estimate_noise(problem, estimate_channels, config: NoiseConfig = NoiseConfig(), *, estimate_blocks=None,
                   reference: bool = False):
    """Estimate the noise of ``problem`` (an :class:`~ebm.estimation.EstimationProblem`) by EM.

    The EM map M works on the logarithms of the estimated variances and densities, and is accelerated:

    * ``qn1`` (default): Jamshidian & Jennrich's QN1 (J. R. Statist. Soc. B 59, 1997), Broyden's method
      for the fixed point ``M(theta) - theta = 0``: the step ``-A (M(theta) - theta)`` with A updated by
      Broyden's inverse rank-one formula from each pass, starting at ``-I`` (a plain EM step); a step
      of more than a factor 3 in a measurement variance or 10 in a density is shortened, and one that
      lowers the likelihood sends A back to ``-I``;
    * ``squarem``: SQUAREM (Varadhan & Roland, Scand. J. Statist. 35, 2008, scheme S3): two EM steps
      from theta_0 give r and v, the step ``theta' = theta_0 - 2 alpha r + alpha^2 v`` with ``alpha =
      -|r| / |v|`` (at most -1, plain EM) is kept where its likelihood beats the second EM step's.

    QN1 is the default: near the answer it converges superlinearly, where EM, and SQUAREM less so,
    crawl along a weakly determined density (the altitude's model noise is one: an altimeter's slow
    error seen through its white noise; tests/ebm/test_noise.py).  Each filter and smoother pass counts
    as an iteration.

    Parameters
    ----------
    problem : EstimationProblem
        The filter's problem with the starting values in its R and Q.
    estimate_channels : array of bool, shape (m,)
        Which channels' variances to estimate; the others are kept.
    config : NoiseConfig
    estimate_blocks : array of bool, shape (len(process_indices),), optional
        Which process-noise densities to estimate (the Gauss-Markov blocks X..N, then the random-walk
        calibrations); by default all when ``config.estimate_process``, else none.
    reference : bool
        Run the reference filter and smoother instead of the compiled ones.

    Returns
    -------
    (problem, fr, sm, estimate)
        The problem with the final noise values, the filter and smoother results of its pass, and the
        :class:`NoiseEstimate`.

    Raises
    ------
    FilterError
        The first pass (with the starting values) failed numerically; later failures end the iteration.
    """
    from .estimation import filter_and_smooth  # estimation imports this module

    est = np.asarray(estimate_channels, dtype=bool)
    m = len(problem.channels)
    if est.shape != (m,):
        raise ValueError(f"estimate_channels must have shape ({m},), got {est.shape}")
    r0 = np.diag(problem.model.R).copy()
    gi = process_indices(problem)
    q0 = np.diag(problem.model.Q)[gi].copy()
    floor_r = (config.min_sigma_fraction**2) * r0
    for i in range(m):
        step = quantisation_step(problem.z[:, i])
        floor_r[i] = max(floor_r[i], step * step / 12.0)
    floor_q = (config.min_bandwidth_fraction**6) * q0
    n_r = int(est.sum())
    if estimate_blocks is None:
        est_q = np.full(len(gi), bool(config.estimate_process))
    else:
        est_q = np.asarray(estimate_blocks, dtype=bool)
        if est_q.shape != (len(gi),):
            raise ValueError(f"estimate_blocks must have shape ({len(gi)},) (process_indices), got {est_q.shape}")
    est_q = est_q & (q0 > 0)  # a state without noise stays without

    def pack(r, q):
        return np.concatenate([np.log(r[est]), np.log(q[est_q])])

    def unpack(theta):
        r, q = r0.copy(), q0.copy()
        r[est] = np.exp(theta[:n_r])
        q[est_q] = np.exp(theta[n_r:])
        return np.where(est, np.maximum(r, floor_r), r), np.where(est_q, np.maximum(q, floor_q), q)

    history = []
    compiled = [False]
    dims = np.array([3.0] * len(GM_QUANTITIES) + [1.0] * (len(gi) - len(GM_QUANTITIES)))

    class Pass:
        """One filter and smoother pass at ``theta``: its problem, results, likelihood and EM image."""

        def __init__(self, theta):
            self.theta = pack(*unpack(theta))  # on the floors
            self.problem = _with_noise(problem, *unpack(self.theta))
            self.fr, self.sm = filter_and_smooth(self.problem, reference=reference, adjoints=reference,
                                                 supported=compiled[0])
            compiled[0] = self.fr.method == "compiled"  # the model is the same in every pass: checked once
            self.nll = innovation_nll(self.fr)
            history.append(self.nll)
            hph, qs = statistics(self.problem, self.fr, self.sm)
            r_new, q_new = m_step(self.problem, self.sm, hph, qs)
            self.image = pack(*unpack(pack(r_new, q_new)))
            # the log-likelihood's gradient in theta (Fisher's identity through the M-step): d L / d log v =
            # (d N / 2) (v_new / v - 1) for a variance v seen d-dimensionally in N samples or intervals
            counts = np.concatenate([(np.isfinite(problem.z) & np.isfinite(hph)).sum(axis=0)[est],
                                     (dims * np.isfinite(qs).sum(axis=0))[est_q]])
            self.grad = 0.5 * counts * np.expm1(pack(r_new, q_new) - pack(*unpack(self.theta)))

    def change(a, b):
        """Largest relative change of a sigma between log-variance vectors ``a`` and ``b``."""
        return float(np.max(np.abs(np.expm1(0.5 * (b - a))))) if a.size else 0.0

    current = Pass(pack(r0, q0))  # a failure here is the caller's (FilterError)
    best = current
    converged, message = False, ""
    if current.theta.size == 0:
        message = "nothing to estimate"
    n_sig = n_r  # the measurement sigmas: their change is one of the stopping rules

    def sigma_change(a):
        return change(a.theta[:n_sig], a.image[:n_sig])

    tol_gain = config.likelihood_tolerance * max(1.0, current.theta.size / 4.0)
    identity = -np.eye(current.theta.size)
    A = identity  # QN1's approximation of -(J - I)^-1, J the EM map's Jacobian: EM to start
    cap = np.concatenate([np.full(n_r, _MAX_LOG_STEP_R), np.full(current.theta.size - n_r, _MAX_LOG_STEP_Q)])

    def qn1_step(cur):
        """QN1's step from ``cur`` (capped), else the EM step where the secant model misled, else half of it;
        None where none raises the likelihood.  Updates A by Broyden's (good) inverse update."""
        nonlocal A
        g = cur.image - cur.theta
        step = -A @ g
        big = float(np.max(np.abs(step) / cap))
        if big > 1.0:
            step /= big
        trial = Pass(cur.theta + step)
        if not trial.nll < cur.nll and not np.allclose(A, identity):
            A = identity  # the secant model misled: back to EM
            trial = Pass(cur.image)
        if not trial.nll < cur.nll:
            trial = Pass(cur.theta + 0.5 * (cur.image - cur.theta))
        if not trial.nll < cur.nll:
            return None
        dtheta = trial.theta - cur.theta
        dg = (trial.image - trial.theta) - g
        denom = float(dtheta @ A @ dg)
        if abs(denom) > 1e-12 * float(np.linalg.norm(dtheta) * np.linalg.norm(A @ dg)) and abs(denom) > 0:
            A = A + np.outer(dtheta - A @ dg, dtheta @ A) / denom
        return trial

    def squarem_step(cur):
        """The EM step from ``cur`` (half of it where the extended filter's likelihood fell), then SQUAREM's
        extrapolation where it raises the likelihood further; None where no EM step raises it."""
        first = Pass(cur.image)
        if not first.nll < cur.nll:
            first = Pass(cur.theta + 0.5 * (cur.image - cur.theta))
        if not first.nll < cur.nll:
            return None
        r = first.theta - cur.theta
        v = first.image - first.theta - r
        nv = float(np.linalg.norm(v))
        alpha = min(-float(np.linalg.norm(r)) / nv, -1.0) if nv > 0 else -1.0
        if alpha < -1.0 and len(history) <= config.max_iterations:
            jump = Pass(cur.theta - 2.0 * alpha * r + alpha * alpha * v)
            if np.isfinite(jump.nll) and jump.nll < first.nll:
                return jump
        return first

    qn1 = config.accelerator == "qn1"
    step = qn1_step if qn1 else squarem_step
    gain = float("nan")  # no step taken yet
    while not message:
        if len(history) > config.max_iterations:
            message = (f"not converged in {len(history) - 1} iterations (last likelihood gain {gain:.3g}, largest "
                       f"change of a measurement sigma {100 * sigma_change(current):.2g} %)")
            break
        previous = current
        try:
            following = step(current)
        except FilterError as e:
            message = (f"stopped after {len(history) - 1} iterations: the filter failed with the next values ({e}); "
                       f"the best values kept")
            break
        if following is None:
            converged = True
            message = (f"converged in {len(history) - 1} iterations (no EM step raises the likelihood any more; "
                       f"largest change of a measurement sigma {100 * sigma_change(current):.2g} %)")
            break
        current = following
        if current.nll < best.nll:
            best = current
        gain = previous.nll - current.nll
        # QN1: the gain the next step promises on the secant model, 1/2 g^T (-A (M(theta) - theta))
        promised = 0.5 * float(current.grad @ (-A @ (current.image - current.theta))) if qn1 else -np.inf
        if gain < tol_gain and promised < tol_gain and sigma_change(current) < config.tolerance:
            converged = True
            message = (f"converged in {len(history) - 1} iterations (likelihood gain {gain:.3g}"
                       + (f", next step's {promised:.3g};" if qn1 else ",")
                       + f" largest change of a measurement sigma {100 * sigma_change(current):.2g} %)")
    estimate = NoiseEstimate(
        channels=tuple(problem.channels), sigma_start=np.sqrt(r0), sigma=np.sqrt(np.diag(best.problem.model.R)),
        estimated=est, process_states=tuple(problem.layout.names[i] for i in gi), q_start=q0,
        q=np.diag(best.problem.model.Q)[gi].copy(), nll=np.array(history), iterations=len(history) - 1,
        converged=converged, message=message,
    )
    return best.problem, best.fr, best.sm, estimate
