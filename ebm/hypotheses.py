"""A library of physical hypotheses for a mismatch: each a signature, a model augmentation with physically
meaningful parameters, and a fit.

A hypothesis ``H`` with parameters ``theta`` (``theta = 0`` is the baseline the
aircraft file describes) has a criterion ``J(theta)``: a negative
log-likelihood, so that ``LR = 2 (J(0) - J(theta_hat)) / tau`` is
asymptotically chi-square with ``k = len(theta)`` degrees of freedom under "no
such effect" (``tau`` corrects for autocorrelated residuals,
:func:`ebm.discrepancy.effective_factor`).

* Hypotheses that change the **estimation model** (sensor dynamics and
  positions) take the filter's innovation likelihood,
  ``J = sum_k 1/2 (nu_k^T D_k^-1 nu_k + log det D_k)`` (Eqs. 23-29), with the
  filter and smoother re-run on the augmented aircraft and logs.
* A **structural mode** in the accelerometer is fitted to the spectrum of
  the recorded az (a debiased Whittle likelihood, no filtering) and judged by
  re-estimating with the mode's Wiener estimate removed.
* Hypotheses about **mass properties** that the filter absorbs into the
  moment states (engine angular momentum, the product of inertia Ixz)
  recompute the coefficients from the
  smoothed rates and angular accelerations (no re-filtering,
  :func:`ebm.coefficients.coefficient_history` with ``mass_properties``) and
  take the equation-error likelihood of a symmetric-airframe regression:
  ``J = 1/2 sum (C - C_fit)^2 / sigma_C^2``, where ``Cm`` may not depend
  linearly on the lateral rates and ``Cl``, ``Cn`` not on ``q`` (an airframe
  symmetric about its x-z plane cannot produce those couplings
  aerodynamically; a rotating mass can).

* An **unlogged input** takes a force and pitching moment per unit of a log
  channel the model does not use out of the coefficients, with the same
  equation-error likelihood.
* The **separation lag** is a global lift model (Goman-Khrabrov separation
  point, Kirchhoff lift) fitted by nonlinear least squares with and without
  the lag; its likelihood ratio is ``n_eff ln(RSS_0 / RSS_1)``.

``theta_hat`` and its covariance come from a quadratic response surface of
``J`` around the estimate (up to ``max_iterations`` Newton steps inside a
trust region of ``trust_steps`` steps), the covariance being ``tau`` times the inverse
Hessian.

Each hypothesis is judged on held-out maneuvers by :meth:`Hypothesis.judge`
(:meth:`Hypothesis.held_out` without and with the augmentation): the smoothed
residuals of its channels (vanes), or the equation error of the coefficients
it changes against fixed-design subspace fits of the other maneuvers
(:func:`equation_error`), each with the noise the model assumes.  The
mass-property and unlogged-input hypotheses are judged where their signature
shows (the samples it changes by more than half their noise, where the other
maneuvers' fit interpolates) and also by a cross-validation over folds of the
modeled maneuvers (``cv_folds``, :mod:`ebm.diagnosis`).

The centre of mass has no hypothesis: an offset d moves the moment reference
(absorbed exactly by Cm_0 and Cm_alpha, as a static-margin change is) and the
accelerometer's lever arm by -d, which ``accel-lever-arm`` tests (at the
default campaign's excitation its standard error is about 0.1 m).
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from .aircraft import Aircraft
from .coefficients import body_to_wind, coefficient_history, wind_to_body
from .discrepancy import effective_factor, normalised_innovations
from .estimation import EstimationError, estimate, tuning_for
from .frozen import FrozenMap
from .maneuver import Maneuver, channel_quantity, is_vane
from .measurements import h, measurement_model
from .regression import Term, design
from .subspaces import SubspaceGrid, partition

__all__ = ["Hypothesis", "HypothesisFit", "LIBRARY", "filter_nll", "VaneLag", "AccelLeverArm", "StructuralMode",
           "EngineGyro", "IxzError", "UnloggedInput", "StepInput", "SeparationLag", "make_hypothesis", "advance", "affected",
           "explaining", "Context"]


def affected(channel: str, affects) -> bool:
    """Whether ``channel`` is among ``affects`` (where ``"vanes"`` stands for every vane channel)."""
    return any(channel == a or (a == "vanes" and is_vane(channel)) for a in affects)


def filter_nll(fr) -> float:
    """Negative log-likelihood of a filter run's innovations (constant terms dropped):
    ``sum_k 1/2 (nu_k^T D_k^-1 nu_k + log det D_k)`` over the channels used at each sample, from D itself
    or, for the compiled filter's lean result (no D), from its NIS and log det D."""
    if fr.D is None:
        some = fr.used.any(axis=1)
        return float(0.5 * np.sum(fr.nis[some] + fr.log_det_D[some]))
    total = 0.0
    for k in range(fr.t.size):
        used = fr.used[k]
        if not used.any():
            continue
        L = np.linalg.cholesky(fr.D[k][np.ix_(used, used)])
        y = np.linalg.solve(L, fr.innovation[k][used])
        total += 0.5 * float(y @ y) + float(np.log(np.diag(L)).sum())
    return total


@dataclass(frozen=True)
class HypothesisFit:
    """The fitted augmentation: parameters with standard errors, the likelihood-ratio statistic, p-value."""

    hypothesis: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    values: np.ndarray
    se: np.ndarray
    lr: float
    p_value: float
    tau: float
    evaluations: int
    message: str = ""
    #: keyword arguments that set the hypothesis up as it was fitted (the channel of an unlogged input)
    setup: dict = field(default_factory=dict)
    #: degrees of freedom the fit spent beyond its named parameters (the change points of a step input)
    extra_dof: int = 0

    @property
    def dof(self) -> int:
        """Degrees of freedom of the likelihood-ratio test: the parameters and what else was fitted."""
        return len(self.names) + self.extra_dof

    def parameters(self) -> dict:
        return {n: {"value": float(v), "se": float(s), "unit": u}
                for n, u, v, s in zip(self.names, self.units, self.values, self.se)}


@dataclass(frozen=True)
class HeldOut:
    """A held-out fit: RMS per channel or coefficient [SI], the noise the model assumes for it (sensor sigma,
    or the smoother's sigma of the coefficient), and the first maneuver's residual histories
    ``{channel: (maneuver, t, residual)}``."""

    rms: dict
    noise: dict
    series: dict = field(default_factory=dict, compare=False, repr=False)
    #: samples behind each RMS (pooling several held-out sets weights by it)
    count: dict = field(default_factory=dict)
    #: hysteresis loops of the first maneuver, {coefficient: (maneuver, alpha [rad], recorded, model)}
    loops: dict = field(default_factory=dict, compare=False, repr=False)


class Hypothesis:
    """Base class: ``name`` (the effect it explains), ``layer``, ``params`` (name, unit, step, lower, upper)."""

    name: str = ""
    layer: str = ""
    description: str = ""
    params: tuple[tuple[str, str, float, float, float], ...] = ()
    #: the channels (estimation/output) or coefficients (modeling) the effect shows in
    affects: tuple[str, ...] = ()
    #: the simulator effects (ebm.flighttest.effects) it stands for; default: the one of its own name
    explains: tuple[str, ...] = ()
    #: whether the run can be repeated with the augmentation (an aircraft-file or log change, or a regressor);
    #: an augmentation with internal states (the separation point) is reported by its fitted model only
    augments_run: bool = True
    #: whether :meth:`apply` changes the aircraft or the logs the filter runs on (then a claim means
    #: re-estimating the maneuvers before the other hypotheses are tested again)
    changes_estimation: bool = True
    #: estimation hypotheses judged on the equation error of these coefficients instead of the channels
    coefficients: tuple[str, ...] = ()
    max_iterations: int = 5
    #: the trust region of a Newton step, in parameter steps (a criterion known to be quadratic takes a larger one)
    trust_steps: float = 4.0
    #: folds of a cross-validation by maneuver over the modeled maneuvers, beside the held-out ones (0: none)
    cv_folds: int = 0
    #: an estimation hypothesis fitted on every maneuver not held out (not only the most affected few)
    fit_all: bool = False
    #: whether :meth:`correct` changes the coefficient histories (an input taken out of them): a claim then
    #: means testing the other hypotheses again on the corrected coefficients
    corrects_coefficients: bool = False

    def correct(self, ctx: "Context", name: str, history, theta):
        """Maneuver ``name``'s coefficient ``history`` with the augmentation ``theta`` taken out of it."""
        return history

    def apply(self, aircraft: Aircraft, maneuvers: list[Maneuver], theta) -> tuple[Aircraft, list[Maneuver]]:
        """The aircraft and logs with the augmentation ``theta`` (what the estimation runs on)."""
        return aircraft, maneuvers

    def run_options(self) -> dict:
        """Further arguments of :func:`ebm.pipeline.run` for the augmented run."""
        return {}

    def criterion(self, ctx: "Context", theta) -> float:
        raise NotImplementedError

    def tau(self, ctx: "Context") -> float:
        return 1.0

    def judge(self, ctx: "Context", theta) -> tuple["HeldOut", "HeldOut"]:
        """The held-out fit without and with the augmentation ``theta`` (:meth:`held_out` of each)."""
        return self.held_out(ctx, np.zeros(len(self.params))), self.held_out(ctx, theta)

    # --- fit ----------------------------------------------------------------

    def fit(self, ctx: "Context", start=None) -> HypothesisFit:
        k = len(self.params)
        lo = np.array([p[3] for p in self.params])
        hi = np.array([p[4] for p in self.params])
        step = np.array([p[2] for p in self.params])
        cache: dict[tuple, float] = {}

        def J(theta):
            key = tuple(np.round(theta, 10))
            if key not in cache:
                cache[key] = self.criterion(ctx, np.clip(theta, lo, hi))
            return cache[key]

        zero = np.zeros(k)
        j0 = J(zero)
        centre = np.clip(np.zeros(k) if start is None else np.asarray(start, float), lo, hi)
        Hm = None
        for _ in range(self.max_iterations):
            # a stencil inside the bounds: one-sided (c, c+s, c+2s) where c-s would leave them
            base = centre.copy()
            for i in range(k):
                base[i] = min(max(base[i], lo[i] + step[i]), hi[i] - step[i])
            pts = [base] + [base + sgn * step * e for e in np.eye(k) for sgn in (-1.0, 1.0)]
            pts += [base + step * (np.eye(k)[i] + np.eye(k)[j]) for i, j in itertools.combinations(range(k), 2)]
            X, y = _quadratic_design(np.array(pts) - base, step), np.array([J(p) for p in pts])
            coef = np.linalg.lstsq(X, y, rcond=None)[0]
            g, Hm = _gradient_hessian(coef, k, step)
            try:
                w = np.linalg.eigvalsh(Hm)
            except np.linalg.LinAlgError:
                w = np.array([-1.0])
            if np.all(w > 0):
                delta = -np.linalg.solve(Hm, g)
                delta = np.clip(delta, -self.trust_steps * step, self.trust_steps * step)  # trust region
                new = np.clip(base + delta, lo, hi)
            else:  # not convex here: move to the best point seen
                new = np.array(min(cache, key=cache.get))
            moved = np.abs(new - centre) / step
            centre = new
            step = np.maximum(step * np.where(moved < 1.0, 0.5, 1.0), 1e-9)
            if np.all(moved < 0.2):
                break
        tau = self.tau(ctx)
        jhat = min(J(centre), min(cache.values()))
        if jhat < J(centre):
            centre = np.array(min(cache, key=cache.get))
        lr = max(2.0 * (j0 - jhat) / tau, 0.0)
        try:
            cov = tau * np.linalg.inv(Hm)
            var = np.diag(cov)
            se = np.where(var > 0.0, np.sqrt(np.abs(var)), np.nan)  # NaN: not convex along that parameter
        except (np.linalg.LinAlgError, TypeError):
            se = np.full(k, np.nan)
        return HypothesisFit(self.name, tuple(p[0] for p in self.params), tuple(p[1] for p in self.params),
                             centre, se, float(lr), float(stats.chi2.sf(lr, k)), float(tau), len(cache))


def _quadratic_design(d: np.ndarray, step: np.ndarray) -> np.ndarray:
    z = d / step
    k = z.shape[1]
    cols = [np.ones(len(z))] + [z[:, i] for i in range(k)] + [0.5 * z[:, i] ** 2 for i in range(k)]
    cols += [z[:, i] * z[:, j] for i, j in itertools.combinations(range(k), 2)]
    return np.column_stack(cols)


def _gradient_hessian(coef, k, step):
    g = coef[1:1 + k] / step
    H = np.diag(coef[1 + k:1 + 2 * k])
    for n, (i, j) in enumerate(itertools.combinations(range(k), 2)):
        H[i, j] = H[j, i] = coef[1 + 2 * k + n]
    H = H / np.outer(step, step)
    return g, H


@dataclass
class Context:
    """What the hypotheses work on: the aircraft, the maneuvers fitted and those judged on."""

    aircraft: Aircraft
    fit_maneuvers: list[Maneuver]
    eval_maneuvers: list[Maneuver]
    smoothed: dict = field(default_factory=dict)  # name -> SmoothedHistory of the baseline
    #: the maneuvers a held-out equation error is fitted on (default: the fit maneuvers)
    reference_maneuvers: list = field(default_factory=list)
    #: claimed augmentations that change the coefficients, ``(hypothesis, theta)`` in the order claimed:
    #: every history is corrected by them (:meth:`Hypothesis.correct`)
    corrections: list = field(default_factory=list)
    _histories: dict = field(default_factory=dict, repr=False)

    def history(self, name: str):
        """The baseline coefficient history of maneuver ``name``, with the ``corrections`` (computed once)."""
        if name not in self._histories:
            h = coefficient_history(self.smoothed[name], self.aircraft)
            for H, theta in self.corrections:
                h = H.correct(self, name, h, theta)
            self._histories[name] = h
        return self._histories[name]


# --------------------------------------------------------------------------------------------------------
# estimation-model hypotheses: re-run the filter


class _FilterHypothesis(Hypothesis):
    layer = "estimation"

    def criterion(self, ctx, theta):
        ac, mans = self.apply(ctx.aircraft, list(ctx.fit_maneuvers), theta)
        total = 0.0
        for m in mans:
            try:
                sh = estimate(m, ac, tuning_for(ac), keep_filter=True)
            except EstimationError:
                return float("inf")
            total += filter_nll(sh.filter_result)
        return total

    def tau(self, ctx):
        taus = []
        for m in ctx.fit_maneuvers:
            sh = ctx.smoothed.get(m.name)
            if sh is None:
                continue
            z = normalised_innovations(sh)
            taus += [effective_factor(z[c]) for c in self.affects if c in z] or [effective_factor(v) for v in z.values()]
        return float(np.mean(taus)) if taus else 1.0

    def held_out(self, ctx, theta) -> "HeldOut":
        """RMS [SI] per affected channel of the *smoothed* residuals ``z - h(x_smoothed)`` over the evaluation
        maneuvers with the augmentation ``theta`` (this layer's held-out fit), and the first maneuver's
        residual histories ``{channel: (maneuver, t, residual)}``.

        Smoothed, not filtered: the filter's one-step predictions lag a fast-moving state a little, and an
        advanced or re-placed sensor can then shrink the innovations without being closer to the truth.
        """
        if self.coefficients:
            return self._held_out_equation_error(ctx, theta)
        ac, mans = self.apply(ctx.aircraft, list(ctx.eval_maneuvers), theta)
        sums: dict[str, list] = {}
        noise, series = {}, {}
        for m in mans:
            sh = estimate(m, ac, tuning_for(ac))
            mm = measurement_model(ac, sh.channels, sh.layout)
            yhat = h(0.0, sh.x, None, mm)
            for j, ch in enumerate(mm.channels):
                if affected(ch, self.affects):
                    v = np.asarray(m[ch], dtype=float) - yhat[:, j]
                    sums.setdefault(ch, []).append(v[np.isfinite(v)])
                    series.setdefault(ch, (m.name, sh.t, v))
                    noise[ch] = float(mm.sigma[j])
        rms = {ch: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for ch, v in sums.items()}
        return HeldOut(rms, noise, series, {ch: sum(x.size for x in v) for ch, v in sums.items()})

    def _held_out_equation_error(self, ctx, theta):
        """Re-estimate the fit and evaluation maneuvers with ``theta`` and compare their coefficients."""
        eval_names = {m.name for m in ctx.eval_maneuvers}
        reference = [m for m in (ctx.reference_maneuvers or ctx.fit_maneuvers) if m.name not in eval_names]
        ac, fit_m = self.apply(ctx.aircraft, reference or list(ctx.fit_maneuvers), theta)
        _, eval_m = self.apply(ctx.aircraft, list(ctx.eval_maneuvers), theta)

        def histories(mans):
            return [coefficient_history(estimate(m, ac, tuning_for(ac)), ac) for m in mans]

        return equation_error(ac, histories(fit_m), histories(eval_m), self.coefficients)


class VaneLag(_FilterHypothesis):
    """Air-data vanes that lag the flow: the vane reads alpha a time ``tau`` late (a first-order lag of time
    constant tau acts as that delay at the frequencies of flight).  Augmentation: the vane channels
    advanced by ``tau`` before filtering."""

    name = "vane-lag"
    description = "air-data vanes respond late (first-order lag or delay)"
    params = (("tau", "s", 0.03, 0.0, 0.5),)
    affects = ("vanes",)

    def apply(self, aircraft, maneuvers, theta):
        tau = float(theta[0])
        if tau == 0.0:
            return aircraft, maneuvers
        out = []
        for m in maneuvers:
            ch = dict(m.channels)
            for k, v in m.channels.items():
                if is_vane(k):
                    ch[k] = advance(m.t, v, tau)
            out.append(dataclasses.replace(m, channels=ch))
        return aircraft, out


def advance(t: np.ndarray, v: np.ndarray, tau: float) -> np.ndarray:
    """``v(t + tau)`` by an ideal fractional delay (a phase shift in the frequency domain).

    All-pass: the noise keeps its variance and spectrum (interpolating between samples would average the
    noise down and reward any shift).  The linear trend between the ends is removed first and the record
    mirrored, so the periodic extension has no jump; missing samples are bridged linearly and stay missing.
    """
    return spectral_filter(t, v, lambda f: np.exp(2j * np.pi * f * tau), tau)


def spectral_filter(t: np.ndarray, v: np.ndarray, response, shift: float = 0.0) -> np.ndarray:
    """``v`` through the frequency response ``response(f [Hz])`` (non-causal, in the frequency domain).

    The linear trend between the ends is removed first (and put back moved by ``shift`` [s], for a
    delay) and the record mirrored, so the periodic extension has no jump; missing samples are bridged
    linearly and stay missing.  A log not sampled uniformly can only be shifted (``np.interp``).
    """
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    if ok.sum() < 4:
        return v.copy()
    x = np.interp(t, t[ok], v[ok])
    dt = float(np.median(np.diff(t)))
    if np.max(np.abs(np.diff(t) - dt)) > 1e-6 * max(dt, 1e-12):
        return np.where(ok, np.interp(t + shift, t, x), np.nan)  # not uniform: the best a log allows
    trend = x[0] + (x[-1] - x[0]) * (t - t[0]) / (t[-1] - t[0])
    y = np.concatenate([x - trend, (x - trend)[::-1]])
    f = np.fft.rfftfreq(y.size, dt)
    out = np.fft.irfft(np.fft.rfft(y) * response(f), n=y.size)[: x.size]
    trend_moved = x[0] + (x[-1] - x[0]) * (t + shift - t[0]) / (t[-1] - t[0])
    return np.where(ok, out + trend_moved, np.nan)


class StructuralMode(_FilterHypothesis):
    """A lightly damped structural mode (wing bending) in the accelerometer's z channel: a random modal
    acceleration of band-pass spectrum ``S_m(f) = rms^2 B(f) / int B``, ``B = |2 zeta w s / (s^2 + 2 zeta w s
    + w^2)|^2`` at ``s = 2 pi i f``, ``w = 2 pi f_n``.  A rigid-body model has no motion at ``f_n``; the filter
    takes part of it into the force states, where it passes for aerodynamics.

    Signature: a narrow peak in the spectrum of the az innovations (where it starts the fit).  Fit: the
    debiased Whittle likelihood (Sykulski et al. 2019) of the Hann-tapered periodogram of the recorded az
    of the fit maneuvers, in a band around the peak: each ordinate is exponential with mean
    ``(S_m * K)(f) + c0 + c1 (f - f_0)``, ``K`` the taper's spectral window (so the taper's smearing does
    not pass for damping) and a straight floor per maneuver for the noise and the rigid body's tail.  The
    likelihood ratio against the floor alone tests the mode (``tau``: the taper's equivalent noise bandwidth
    of 1.5 bins; ``f_n`` is not defined without a mode, so the chi-square law is approximate, and the
    held-out test guards the claim).  ``rms`` is the mode as the data system records it (after its
    presampling filter).  Augmentation: az with the mode's Wiener estimate removed, ``az (S_n / (S_n +
    S_m))``, ``S_n = 2 sigma^2 / f_s`` the sensor's white noise; judged on the held-out equation error of
    CZ after re-estimating with it, where the mode otherwise lands.
    """

    name = "structural-mode"
    description = "a lightly damped structural mode (wing bending) in the accelerometers"
    params = (("f_n", "Hz", 0.05, 0.3, 9.7), ("zeta", "-", 0.01, 0.003, 0.5), ("rms", "m/s^2", 0.03, 0.0, 5.0))
    affects = ("az",)
    coefficients = ("CZ",)
    #: half-width [Hz] of the band around the peak the likelihood uses, at least
    band_hz = 1.0
    #: the fit is cheap (no filtering) and the damping needs long records: every modeled maneuver is fitted
    fit_all = True

    @staticmethod
    def spectra(f, theta, sigma, fs):
        """(S_m, S_n): one-sided densities [(m/s^2)^2/Hz] at ``f`` [Hz] for ``theta = (f_n, zeta, rms)``; ``rms``
        is the mode's over all frequencies."""
        fn, zeta, rms = (float(v) for v in theta)
        Sn = 2.0 * sigma**2 / fs
        if rms <= 0.0 or fn <= 0.0:
            return np.zeros_like(np.asarray(f, float)), Sn

        nu, w = 2.0 * np.pi * np.asarray(f, float), 2.0 * np.pi * fn
        B = (2.0 * zeta * w * nu) ** 2 / ((w * w - nu * nu) ** 2 + (2.0 * zeta * w * nu) ** 2)
        return rms**2 * B / (np.pi * zeta * fn), Sn  # int_0^inf B df = pi zeta f_n

    def apply(self, aircraft, maneuvers, theta):
        if len(theta) < 3 or float(theta[2]) <= 0.0:
            return aircraft, maneuvers
        sigma = aircraft.sensors.accelerometer_sigma
        out = []
        for m in maneuvers:
            if "az" not in m.channels:
                out.append(m)
                continue
            fs = 1.0 / float(np.median(np.diff(m.t)))
            ch = dict(m.channels)
            ch["az"] = spectral_filter(m.t, m["az"], functools.partial(self.wiener, theta=theta, sigma=sigma, fs=fs))
            out.append(dataclasses.replace(m, channels=ch))
        return aircraft, out

    @classmethod
    def wiener(cls, f, theta, sigma, fs):
        """The Wiener filter ``S_n / (S_n + S_m)`` that takes the mode out of az."""
        Sm, Sn = cls.spectra(f, theta, sigma, fs)
        return Sn / (Sn + Sm)

    def start(self, ctx) -> np.ndarray:
        """The signature: the peak of the pooled az innovation spectrum; its half-power width and the power
        above the median level give zeta and the modal RMS to start from."""
        from scipy import signal as sps

        psd, freq = [], None
        for m in ctx.fit_maneuvers:
            sh = ctx.smoothed.get(m.name)
            if sh is None or "az" not in sh.channels:
                continue
            nu = sh.innovation[:, list(sh.channels).index("az")]
            nu = nu[np.isfinite(nu)]
            if nu.size < 64:
                continue
            freq, P = sps.welch(nu, fs=1.0 / float(np.median(np.diff(sh.t))), nperseg=min(256, nu.size))
            psd.append(P)
        if not psd:
            return np.zeros(3)
        P = np.mean(psd, axis=0)
        band = (freq > 0.5) & (freq < freq[-1] - 0.5)
        k = int(np.flatnonzero(band)[np.argmax(P[band])])
        floor = float(np.median(P))
        half = floor + 0.5 * (P[k] - floor)
        lo, hi = k, k
        while lo > 0 and P[lo - 1] > half:
            lo -= 1
        while hi < P.size - 1 and P[hi + 1] > half:
            hi += 1
        df = freq[1] - freq[0]
        zeta = float(np.clip((hi - lo + 1) * df / (2.0 * max(freq[k], df)), 0.01, 0.3))
        rms = float(np.sqrt(max(np.sum(P[lo:hi + 1] - floor) * df, 0.0)))
        return np.array([float(freq[k]), zeta, max(rms, 0.05)])

    def _records(self, ctx, f0, zeta0):
        """Per fit maneuver: the band's frequencies, the tapered periodogram there, and the taper's spectral
        window on a fine grid of offsets (for the expected periodogram)."""
        from scipy import signal as sps

        out = []
        for m in ctx.fit_maneuvers:
            if "az" not in m.channels:
                continue
            v = np.asarray(m["az"], float)
            v = v[np.isfinite(v)]
            if v.size < 128:
                continue
            fs = 1.0 / float(np.median(np.diff(m.t)))
            freq, I = sps.periodogram(v, fs=fs, window="hann", detrend="linear")
            half = max(self.band_hz, 8.0 * zeta0 * f0)
            sel = (np.abs(freq - f0) <= half) & (freq > 0.3) & (freq < fs / 2.0 - 0.3)
            if sel.sum() < 8:
                continue
            w = sps.get_window("hann", v.size)
            d = fs / (8.0 * v.size)
            offsets = np.arange(-half, half + d / 2, d)
            W = np.exp(-2j * np.pi * np.outer(offsets, np.arange(v.size)) / fs) @ w
            K = np.abs(W) ** 2 / (fs * float(w @ w))
            # records of one length share their smeared mode spectrum (key "grid")
            out.append({"f": freq[sel], "I": I[sel], "fs": fs, "offsets": offsets, "K": K * d,
                        "grid": (float(freq[sel][0]), int(sel.sum()), fs, offsets.size)})
        return out

    def _whittle(self, recs, theta, floors, f0):
        # the mode's smeared spectrum depends on theta and the record's grid only: computed once per theta
        # (the floors' finite differences reuse it)
        key = tuple(float(v) for v in theta)
        if getattr(self, "_mode_cache", (None,))[0] != key:
            grids = {}
            for rec in recs:
                if rec["grid"] not in grids:
                    Sm, _ = self.spectra(rec["f"][:, None] - rec["offsets"][None, :], theta, 0.0, rec["fs"])
                    grids[rec["grid"]] = Sm @ rec["K"]
            self._mode_cache = (key, grids)
        grids = self._mode_cache[1]
        total = 0.0
        for rec, (c0, c1) in zip(recs, floors):
            mode = grids[rec["grid"]]
            E = np.maximum(mode + c0 + c1 * (rec["f"] - f0), 1e-12 * float(np.median(rec["I"])) + 1e-300)
            total += float(np.sum(np.log(E) + rec["I"] / E))
        return total

    def _solve(self, recs, f0, theta0, with_mode: bool):
        from scipy.optimize import minimize

        n = len(recs)
        fl0 = np.concatenate([[np.log(np.median(r["I"])), 0.0] for r in recs])

        def unpack(q):
            floors = [(np.exp(q[2 * i]), q[2 * i + 1] * np.exp(q[2 * i])) for i in range(n)]
            theta = (q[2 * n], np.exp(q[2 * n + 1]), np.exp(q[2 * n + 2])) if with_mode else (0.0, 0.0, 0.0)
            return theta, floors

        def nll(q):
            theta, floors = unpack(q)
            return self._whittle(recs, theta, floors, f0)

        q0 = np.concatenate([fl0, [theta0[0], np.log(theta0[1]), np.log(theta0[2])]]) if with_mode else fl0
        bounds = [(None, None), (-5.0, 5.0)] * n
        if with_mode:
            bounds += [(max(0.3, f0 - 1.0), f0 + 1.0), (np.log(0.003), np.log(0.5)), (np.log(1e-4), np.log(5.0))]
        sol = minimize(nll, q0, method="L-BFGS-B", bounds=bounds)
        return sol, unpack(sol.x)

    def fit(self, ctx, start=None):
        theta0 = self.start(ctx) if start is None else np.asarray(start, float)
        names, units = tuple(p[0] for p in self.params), tuple(p[1] for p in self.params)
        recs = self._records(ctx, theta0[0], theta0[1]) if theta0[2] > 0 else []
        if not recs:
            return HypothesisFit(self.name, names, units, np.zeros(3), np.full(3, np.nan), 0.0, 1.0, 1.0, 0,
                                 "no az record long enough for a spectrum")
        f0 = float(theta0[0])
        null, _ = self._solve(recs, f0, theta0, False)
        full, (theta, floors) = self._solve(recs, f0, theta0, True)
        tau = 1.5  # the Hann taper's equivalent noise bandwidth, in bins
        lr = max(2.0 * (null.fun - full.fun) / tau, 0.0)
        theta = np.array(theta, float)
        # standard errors: the numerical Hessian of the likelihood in (f_n, zeta, rms), the floors held
        h = np.maximum(np.abs(theta) * 1e-3, 1e-6)
        H = np.empty((3, 3))
        for i, j in itertools.combinations_with_replacement(range(3), 2):  # symmetric: six entries
            J = [self._whittle(recs, theta + di * h[i] * np.eye(3)[i] + dj * h[j] * np.eye(3)[j], floors, f0)
                 for di, dj in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
            H[i, j] = H[j, i] = (J[0] - J[1] - J[2] + J[3]) / (4.0 * h[i] * h[j])
        try:
            var = np.diag(tau * np.linalg.inv(H))
            se = np.where(var > 0, np.sqrt(np.abs(var)), np.nan)
        except np.linalg.LinAlgError:
            se = np.full(3, np.nan)
        return HypothesisFit(self.name, names, units, theta, se, float(lr), float(stats.chi2.sf(lr, 3)), tau,
                             int(null.nfev + full.nfev),
                             f"debiased Whittle fit of the az spectrum within {max(self.band_hz, 8 * theta0[1] * f0):.2g} "
                             f"Hz of {f0:.2f} Hz over {len(recs)} maneuvers")


class AccelLeverArm(_FilterHypothesis):
    """The accelerometer cluster is not where the aircraft file puts it: offset ``(dx, dy, dz)`` [m]
    (Eq. 9's lever-arm terms then mismatch the angular rates and accelerations)."""

    name = "accel-lever-arm"
    description = "accelerometer position differs from the aircraft file"
    params = (("dx", "m", 0.15, -3.0, 3.0), ("dy", "m", 0.15, -3.0, 3.0), ("dz", "m", 0.15, -3.0, 3.0))
    affects = ("ax", "ay", "az")
    #: judged on the force coefficients: the smoother fits the accelerometers either way, but the wrong
    #: lever arm leaves rate and angular-acceleration terms in CX, CY, CZ that no aerodynamic term explains
    coefficients = ("CX", "CY", "CZ")
    max_iterations = 3

    def apply(self, aircraft, maneuvers, theta):
        if not np.any(theta):
            return aircraft, maneuvers
        s = aircraft.sensors
        pos = tuple(np.add(s.accelerometer_position, np.asarray(theta, float)).tolist())
        return aircraft.replace(sensors=dataclasses.replace(s, accelerometer_position=pos)), maneuvers


# --------------------------------------------------------------------------------------------------------
# mass-property hypotheses: recompute the coefficients, refit a symmetric-airframe regression

_LONGITUDINAL = ("q_hat", "alpha_dot_hat", "alpha*alpha", "beta*beta", "alpha*q_hat")
_LATERAL = ("p_hat", "r_hat", "alpha*beta", "alpha*p_hat", "alpha*r_hat", "beta*beta")
#: candidate terms a symmetric airframe allows: longitudinal coefficients even in the lateral motion
_SYMMETRIC = {"CX": _LONGITUDINAL, "CZ": _LONGITUDINAL, "Cm": _LONGITUDINAL,
              "CY": _LATERAL, "Cl": _LATERAL, "Cn": _LATERAL}


class _MassHypothesis(Hypothesis):
    layer = "modeling"
    #: also judged by cross-validation over this many folds of the modeled maneuvers (the signature of a
    #: mass property or an unlogged input shows only in the maneuvers that excite it, which a run's one
    #: held-out maneuver need not be)
    cv_folds = 4

    def mass_properties(self, aircraft, theta) -> Aircraft:
        raise NotImplementedError

    def apply(self, aircraft, maneuvers, theta):
        return (self.mass_properties(aircraft, theta) if np.any(theta) else aircraft), maneuvers

    def histories(self, ctx, theta, names):
        if not np.any(theta):
            return [ctx.history(n) for n in names if n in ctx.smoothed]
        trial = self.mass_properties(ctx.aircraft, theta)
        return [coefficient_history(ctx.smoothed[n], ctx.aircraft, trial) for n in names if n in ctx.smoothed]

    #: regressors the augmentation adds to the fixed design
    extra: tuple[str, ...] = ()

    def _fixed_fits(self, ctx, hs, coef):
        return fixed_fits(ctx.aircraft, hs, coef, self.extra)

    def criterion(self, ctx, theta):
        # a fixed design makes J a smooth function of theta (exactly quadratic where the coefficients are
        # linear in it, as they are in the angular momentum and the inertia)
        hs = self.histories(ctx, theta, [m.name for m in ctx.fit_maneuvers])
        total = 0.0
        for coef in self.affects:
            for terms, b, ss in self._fixed_fits(ctx, hs, coef).values():
                d = ss.data
                r = (np.asarray(d[coef]) - design(terms, d) @ b) / np.asarray(d[f"sigma_{coef}"])
                total += 0.5 * float(r @ r)
        return total

    def tau(self, ctx):
        hs = self.histories(ctx, np.zeros(len(self.params)), [m.name for m in ctx.fit_maneuvers])
        taus = []
        for coef in self.affects:
            for terms, b, ss in self._fixed_fits(ctx, hs, coef).values():
                if ss.n > 40:
                    d = ss.data  # samples in maneuver and time order
                    taus.append(effective_factor((np.asarray(d[coef]) - design(terms, d) @ b) / d[f"sigma_{coef}"]))
        return float(np.median(taus)) if taus else 1.0

    def held_out(self, ctx, theta) -> "HeldOut":
        """Equation error of the evaluation maneuvers (:func:`equation_error`) with the augmentation ``theta``."""
        return _held_out_from(self._residuals(ctx, theta), self._first(ctx))

    def _residuals(self, ctx, theta, interpolate_only=False):
        eval_names = [m.name for m in ctx.eval_maneuvers]
        fit_names = [m.name for m in ctx.fit_maneuvers if m.name not in eval_names] or eval_names
        fit_h, eval_h = self.histories(ctx, theta, fit_names), self.histories(ctx, theta, eval_names)
        return {c: _equation_residuals(ctx.aircraft, fit_h, eval_h, c, self.extra, interpolate_only)
                for c in self.affects}

    @staticmethod
    def _first(ctx):
        return ctx.eval_maneuvers[0].name if ctx.eval_maneuvers else ""

    #: the change, in units of the coefficient's noise, that makes a sample part of the held-out judgement
    signature_threshold = 0.5

    def judge(self, ctx, theta):
        """The equation error before and after over the evaluation samples where the augmentation changes the
        coefficient by more than ``signature_threshold`` times its noise and the reference fit interpolates
        (every regressor within the other maneuvers' range in that subspace): where the hypothesis predicts
        a visible signature, does taking it out bring the data closer to the aerodynamics of the other
        maneuvers?  (Over all samples, the aerodynamic lack of fit of the high-alpha subspaces would swamp
        an effect that shows only in the maneuvers and instants that excite it; an extrapolated fit, which
        is where a signature in the rates often lies, would swamp it too.)"""
        r0 = self._residuals(ctx, np.zeros(len(self.params)), True)
        r1 = self._residuals(ctx, theta, True)
        k = self.signature_threshold
        mask = {c: {sid: np.abs(r1[c][sid][4] - v) > k * s for sid, (_, s, _, _, v) in r0[c].items() if sid in r1[c]}
                for c in r0}
        r0 = {c: {sid: v for sid, v in parts.items() if sid in mask[c]} for c, parts in r0.items()}
        r1 = {c: {sid: v for sid, v in parts.items() if sid in mask[c]} for c, parts in r1.items()}
        return _held_out_from(r0, self._first(ctx), mask), _held_out_from(r1, self._first(ctx), mask)


def fixed_fits(aircraft, histories, coef, extra: tuple[str, ...] = ()) -> dict:
    """Per subspace a weighted least-squares fit of ``coef`` on a fixed design (forced terms, the whole
    symmetric-airframe pool, the controls, ``extra`` regressors): {subspace: (terms, parameters, samples)};
    subspaces too small or ill-conditioned for it are left out."""
    parts = partition(histories, SubspaceGrid.from_config(aircraft.subspaces))
    names = ("alpha", "beta") + _SYMMETRIC[coef] + tuple(aircraft.controls) + tuple(extra)
    fits = {}
    for sid, ss in parts.items():
        d = ss.data
        terms = [Term.build(n, d) for n in names if all(f in d for f in n.split("*"))]
        terms = [t for t in terms if np.ptp(t(d)) > 0]  # a regressor that stays zero here (no lag) drops out
        X = design(terms, d)
        # well determined fits only (10 samples per parameter, the regression's condition limit): the held-out
        # comparison must not hinge on a barely determined subspace's extrapolation
        if ss.n < 10 * X.shape[1] or np.linalg.cond(X / np.maximum(np.linalg.norm(X, axis=0), 1e-300)) > 1e4:
            continue
        w = 1.0 / np.asarray(d[f"sigma_{coef}"])
        b = np.linalg.lstsq(X * w[:, None], np.asarray(d[coef]) * w, rcond=None)[0]
        fits[sid] = (terms, b, ss)
    return fits


def _equation_residuals(aircraft, fit_histories, eval_histories, coef, extra=(), interpolate_only=False) -> dict:
    """{subspace: (residual, sigma, maneuver, t, value)} of the evaluation histories' ``coef`` against the
    :func:`fixed_fits` of the fit histories, over the subspaces fitted (with ``interpolate_only``, over the
    evaluation samples whose every regressor lies within the fit samples' range: no extrapolation)."""
    held = partition(eval_histories, SubspaceGrid.from_config(aircraft.subspaces))
    out = {}
    for sid, (terms, b, ss) in fixed_fits(aircraft, fit_histories, coef, extra).items():
        if sid in held:
            d = held[sid].data
            keep = np.ones(held[sid].maneuver.size, bool)
            if interpolate_only:
                for f in {f for t in terms for f in t.factors}:
                    ref = np.asarray(ss.data[f], float)
                    keep &= (np.asarray(d[f]) >= ref.min()) & (np.asarray(d[f]) <= ref.max())
            out[sid] = tuple(np.asarray(v)[keep] for v in (
                np.asarray(d[coef]) - design(terms, d) @ b, d[f"sigma_{coef}"], held[sid].maneuver, d["t"], d[coef]))
    return out


def _held_out_from(residuals: dict, first_name: str, mask: dict | None = None) -> HeldOut:
    """A :class:`HeldOut` of {coefficient: {subspace: (residual, sigma, maneuver, t, value)}}, over the samples of
    ``mask`` ({coefficient: {subspace: bool array}}) where given; the series are the whole first maneuver."""
    out, noise, series, count = {}, {}, {}, {}
    for coef, parts in residuals.items():
        res, sig, first = [], [], []
        for sid, (e, s, man, t, _) in parts.items():
            keep = mask[coef][sid] if mask is not None else np.ones(e.size, bool)
            res.append(e[keep])
            sig.append(s[keep])
            sel = man == first_name
            first.append(np.column_stack([t[sel], e[sel]]))
        r, g = (np.concatenate(res), np.concatenate(sig)) if res else (np.zeros(0), np.zeros(0))
        out[coef] = float(np.sqrt(np.mean(r**2))) if r.size else float("nan")
        noise[coef] = float(np.sqrt(np.mean(g**2))) if g.size else float("nan")
        count[coef] = int(r.size)
        if first:
            te = np.concatenate(first)
            te = te[np.argsort(te[:, 0])]
            series[coef] = (first_name, te[:, 0], te[:, 1])
    return HeldOut(out, noise, series, count)


def equation_error(aircraft, fit_histories, eval_histories, coefficients, extra: tuple[str, ...] = ()) -> "HeldOut":
    """RMS of the evaluation histories' coefficients minus the :func:`fixed_fits` of the fit histories, over
    the evaluation samples that fall in fitted subspaces, per coefficient; and the first evaluation
    maneuver's residual histories ``{coefficient: (maneuver, t, residual)}``."""
    first_name = eval_histories[0].maneuver if eval_histories else ""
    return _held_out_from({c: _equation_residuals(aircraft, fit_histories, eval_histories, c, extra)
                           for c in coefficients}, first_name)


class EngineGyro(_MassHypothesis):
    """A rotating engine/propeller the aircraft file leaves out: angular momentum ``H`` [kg m^2/s] along
    +x_b adds the gyroscopic moments ``(0, -H r, H q)`` (the C3, C7, C10-type terms of Eq. 2), which the
    estimated moments then carry as a Cm linear in r and a Cn linear in q."""

    name = "engine-gyro"
    description = "engine/propeller angular momentum (gyroscopic moments)"
    params = (("H", "kg m^2/s", 300.0, -20000.0, 20000.0),)
    affects = ("Cm", "Cn")

    def mass_properties(self, aircraft, theta):
        H = np.add(aircraft.engine_angular_momentum, [float(theta[0]), 0.0, 0.0])
        return aircraft.replace(engine_angular_momentum=tuple(H.tolist()))


class IxzError(_MassHypothesis):
    """The product of inertia differs from the aircraft file's by ``dIxz`` [kg m^2].

    Moments are estimated as ``I omega_dot + omega x (I omega)`` with the file's ``I`` (Eq. 2), so an Ixz
    error (the true Ixz larger by dIxz) puts ``dIxz (r_dot + p q)`` into L, ``dIxz (r^2 - p^2)`` into M and
    ``dIxz (p_dot - q r)`` into N.  The angular-acceleration parts follow the aerodynamic moments
    themselves: they are absorbed by Cl and Cn derivatives rescaled by a few per cent and cannot be told from them (nor can Cl, Cn, whose
    subspace fits show lack of fit at high alpha, be trusted to tell).  What only an inertia error
    produces is the pitching moment quadratic in the lateral rates, ``dIxz (r^2 - p^2)``, which a
    symmetric airframe's Cm (even in the lateral motion, but with no rate-squared terms in the model)
    does not have: the hypothesis is tested and judged on Cm.  Bounds: the Ixz a rigid body with the
    file's diagonal moments can have (Cauchy-Schwarz, as the aircraft file is checked).
    """

    name = "ixz-error"
    description = "product of inertia Ixz differs from the aircraft file (pitching moment in r^2 - p^2)"
    params = (("dIxz", "kg m^2", 30.0, -5000.0, 5000.0),)
    affects = ("Cm",)

    def mass_properties(self, aircraft, theta):
        from .aircraft import Inertia

        I = aircraft.inertia
        return aircraft.replace(inertia=Inertia(I.Ixx, I.Iyy, I.Izz, I.Ixz + float(theta[0])))

    def fit(self, ctx, start=None):
        from .aircraft import ixz_limit

        I = ctx.aircraft.inertia
        limit = 0.999 * ixz_limit(I)
        self.params = (("dIxz", "kg m^2", 30.0, -limit - I.Ixz, limit - I.Ixz),)
        return super().fit(ctx, start)


class _InputHypothesis(_MassHypothesis):
    """An input the model does not know, taken out of the force and pitching-moment coefficients by
    :meth:`correct` (no change to the aircraft or the estimation); the augmented run fits its log channel
    ``channel`` as a regressor."""

    changes_estimation = False
    corrects_coefficients = True
    affects = ("CX", "CZ", "Cm")
    channel: str | None = None

    def mass_properties(self, aircraft, theta):
        return aircraft

    def apply(self, aircraft, maneuvers, theta):
        return aircraft, maneuvers

    def histories(self, ctx, theta, names):
        return [self.correct(ctx, n, ctx.history(n), theta) for n in names if n in ctx.smoothed]

    def run_options(self) -> dict:
        return {"inputs": (self.channel,)}


class UnloggedInput(_InputHypothesis):
    """A force or moment that follows a log channel the model does not use (thrust, a flap, a spoiler).

    For each extra numeric channel ``u`` of the logs (neither a measurement nor a control) the body-axis
    force and pitching moment ``(X, Z, M) = (kX, kZ, kM) u`` are taken out of the coefficients
    (``CX - kX u / (qbar S)``, ``CZ - kZ u / (qbar S)``, ``Cm - kM u / (qbar S c)``); the channel with
    the best likelihood is the finding.  ``kX, kZ`` [N per unit of u], ``kM`` [N m per unit]: a thrust
    logged in newtons along x_b has kX = 1.  The augmented run uses the channel as a regressor beside the
    controls.
    """

    name = "unlogged-input"
    explains = ("thrust",)
    description = "a force or moment following a log channel the model does not use"

    def __init__(self, channel: str | None = None, unit: str = ""):
        self.channel, self.unit = channel, unit
        self.params = (("kX", f"N/{unit or '-'}", 0.1, -1e6, 1e6), ("kZ", f"N/{unit or '-'}", 0.1, -1e6, 1e6),
                       ("kM", f"N m/{unit or '-'}", 0.1, -1e6, 1e6))

    @staticmethod
    def candidates(maneuvers, aircraft) -> list[tuple[str, str]]:
        """Extra numeric channels every maneuver carries and that vary: (name, unit)."""
        if not maneuvers:
            return []
        names = [c for c in maneuvers[0].channels if channel_quantity(c, aircraft.controls) is None]
        out = []
        for c in names:
            if all(c in m for m in maneuvers) and np.nanstd(np.concatenate([m[c] for m in maneuvers])) > 0:
                out.append((c, maneuvers[0].units.get(c, "")))
        return out

    def correct(self, ctx, name, history, theta):
        kX, kZ, kM = (float(v) for v in theta)
        u = np.asarray(ctx.smoothed[name].maneuver[self.channel], dtype=float)
        qS = np.asarray(history["qbar"]) * ctx.aircraft.wing_area
        data = dict(history.data)
        data["CX"] = data["CX"] - kX * u / qS
        data["CZ"] = data["CZ"] - kZ * u / qS
        data["Cm"] = data["Cm"] - kM * u / (qS * ctx.aircraft.chord)
        return dataclasses.replace(history, data=FrozenMap(data))

    def fit(self, ctx, start=None):
        best = None
        mans = [ctx.smoothed[m.name].maneuver for m in ctx.fit_maneuvers if m.name in ctx.smoothed]
        for channel, unit in self.candidates(mans, ctx.aircraft):
            trial = UnloggedInput(channel, unit)
            f = Hypothesis.fit(trial, ctx, start)
            f = dataclasses.replace(f, message=f"channel '{channel}' [{unit or '-'}]",
                                    setup={"channel": channel, "unit": unit})
            if best is None or f.lr > best[0].lr:
                best = (f, trial)
        if best is None:
            return HypothesisFit(self.name, (), (), np.zeros(0), np.zeros(0), 0.0, 1.0, 1.0, 0,
                                 "the logs carry no channel beyond the measurements and controls")
        self.channel, self.unit, self.params = best[1].channel, best[1].unit, best[1].params
        return best[0]


def switching_states(cost: np.ndarray, penalty: float) -> np.ndarray:
    """The 0/1 sequence ``s`` that minimises ``sum_t cost[t, s_t] + penalty * (number of switches)``, for
    ``cost`` of shape (n, 2): the Viterbi path of a two-state chain whose every switch costs ``penalty``."""
    cost = np.asarray(cost, float)
    n = cost.shape[0]
    s = np.zeros(n, int)
    if n == 0:
        return s
    came_across = np.zeros((n, 2), bool)  # whether state j at sample k was reached by a switch
    V = cost[0].copy()
    for k in range(1, n):
        across = V[::-1] + penalty
        came_across[k] = across < V
        V = np.minimum(V, across) + cost[k]
    s[-1] = int(np.argmin(V))
    for k in range(n - 1, 0, -1):
        s[k - 1] = 1 - s[k] if came_across[k, s[k]] else s[k]
    return s


def windows_of(t: np.ndarray, s: np.ndarray) -> tuple[tuple[float, float], ...]:
    """The intervals ``[on, off)`` [s] where the 0/1 sequence ``s`` at the times ``t`` is 1 (``off`` one
    sample interval past the end where it stays 1 to the last sample)."""
    t, s = np.asarray(t, float), np.asarray(s, int)
    if t.size == 0:
        return ()
    edges = np.diff(np.concatenate([[0], s, [0]]))
    ons, offs = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    end = np.append(t, t[-1] + (t[-1] - t[-2]) if t.size > 1 else np.nextafter(t[-1], np.inf))
    return tuple((float(end[a]), float(end[b])) for a, b in zip(ons, offs))


def _indicator(t, windows) -> np.ndarray:
    """1 at the times ``t`` [s] inside one of the intervals ``[on, off)`` of ``windows``, else 0."""
    t = np.asarray(t, float)
    s = np.zeros(t.size)
    for on, off in windows:
        s[(t >= on) & (t < off)] = 1.0
    return s


class StepInput(_InputHypothesis):
    """An input no log channel records, switched in steps: a spoiler, airbrake or flap deployed and retracted
    (the other kind of unlogged input beside :class:`UnloggedInput`, which follows a channel).

    While deployed (``s(t) = 1``) it adds the wind-axis increments ``dCL``, ``dCD`` and ``dCm``; in body
    axes ``(dCX, dCY, dCZ) = C_bw (-dCD, 0, -dCL)`` at each sample's alpha and beta
    (:func:`ebm.coefficients.wind_to_body`).  The schedule ``s(t)`` of each maneuver is a change-point
    estimate: given the increments and the fixed-design subspace fits, the 0/1 sequence minimising the
    squared equation error of CX, CZ and Cm (each in units of its residuals' robust spread, the lack of
    fit included) plus a cost per switch of ``tau ln n`` (``n`` samples, ``tau`` the residuals'
    autocorrelation factor: by chance the residuals line up with the increments over some window for a
    gain of about ``tau ln n`` / 2 per switch), solved exactly by dynamic programming
    (:func:`switching_states`).  Increments (solved exactly, :meth:`_increments`) and schedules are
    estimated in turn, starting from the largest mean shift in any fitted maneuver's residuals; "deployed"
    is the state with more drag.  While the subspace fits still absorb the steps not yet found, the
    residuals' spread is inflated by them and the clearer deployments must be found first: the switch
    cost rises through ``continuation`` (shares of ``tau ln n``) to its full value, which decides the
    final schedules.  Each switch counts two degrees of freedom in the likelihood-ratio test (a change
    point's likelihood ratio is heavier-tailed than chi-square with one, Hinkley 1970).  Because the lack
    of fit exceeds the smoother's sigma the test is significant on almost any campaign: the held-out
    judgement decides.

    A held-out maneuver's schedule is not known, so it is judged channel by channel: each coefficient's
    schedule is inferred from the *other two* with the fitted increments, and its error is compared before
    and after where that schedule says deployed and the increment is visible: above half the larger of
    the coefficient's noise and its residuals' spread (a step smaller than the lack of fit cannot be told
    from it), and so is the increment of an independent witness, one of ``witnesses`` (the moment for
    the force, the force for the moment; where no witness's step is visible, the schedule follows the
    lack of fit, not the input).
    The augmented run adds the schedules as the log channel ``step_input`` [-] and fits it as a regressor.
    """

    name = "step-input"
    explains = ("spoiler",)
    description = "an unlogged input switched in steps (spoiler, airbrake, flap): lift, drag, pitching moment"
    params = (("dCL", "-", 0.005, -2.0, 2.0), ("dCD", "-", 0.002, -1.0, 1.0), ("dCm", "-", 0.001, -0.5, 0.5))
    #: J is quadratic in the increments for given schedules: the Newton step is exact, let it go far
    trust_steps = 100.0
    #: the log channel the augmented run carries the schedules in
    channel = "step_input"
    max_rounds = 6
    #: the switch cost's share of ``tau ln n`` in successive searches (each up to ``max_rounds`` rounds)
    continuation = (0.1, 0.3, 1.0)
    #: segments shorter than this [s] are not searched for a first mean shift
    min_seconds = 1.0
    #: whose increment must be visible too where a coefficient is judged: the moment's for the force's and
    #: the force's for the moment's (rate gyros against accelerometers: CX and CZ are two projections of
    #: one aerodynamic force, whose lack of fit shows in both at once and is no witness for the other)
    witnesses = {"CX": ("Cm",), "CZ": ("Cm",), "Cm": ("CX", "CZ")}

    def __init__(self, schedule: dict | None = None):
        self.schedule = {n: tuple((float(a), float(b)) for a, b in ws) for n, ws in (schedule or {}).items()}

    def deployed(self, name: str, t) -> np.ndarray:
        """``s(t)``: 1 where maneuver ``name`` has the input deployed at the times ``t`` [s], else 0."""
        return _indicator(t, self.schedule.get(name, ()))

    @staticmethod
    def increments(theta, alpha, beta) -> dict:
        """The coefficient increments while deployed at the samples' ``alpha``, ``beta`` [rad]."""
        dCL, dCD, dCm = (float(v) for v in theta)
        one = np.ones(np.shape(alpha))
        dCX, dCY, dCZ = wind_to_body(dCL * one, dCD * one, 0.0 * one, alpha, beta)
        return {"CX": dCX, "CY": dCY, "CZ": dCZ, "Cm": dCm * one, "CL": dCL * one, "CD": dCD * one}

    def correct(self, ctx, name, history, theta):
        s = self.deployed(name, history["t"])
        if not (np.any(theta) and s.any()):
            return history
        data = dict(history.data)
        for c, d in self.increments(theta, np.asarray(history["alpha"]), np.asarray(history["beta"])).items():
            if c in data:
                data[c] = np.asarray(data[c]) - d * s
        return dataclasses.replace(history, data=FrozenMap(data))

    def apply(self, aircraft, maneuvers, theta):
        out = []
        for m in maneuvers:
            if self.channel in m:
                raise ValueError(f"{m.name}: the log already has a channel '{self.channel}'")
            out.append(dataclasses.replace(m, channels={**m.channels, self.channel: self.deployed(m.name, m.t)},
                                           units={**m.units, self.channel: "-"}))
        return aircraft, out

    def _increments(self, ctx, names) -> np.ndarray:
        """The increments that minimise the criterion for the current schedules, solved directly: per subspace
        and coefficient the fixed design is projected out of the data and of the deployed samples' unit
        increments, whose normal equations are summed over subspaces (the profile likelihood, exact
        because the coefficients are linear in the increments)."""
        hs = []
        for hist in self.histories(ctx, np.zeros(3), names):
            data = dict(hist.data)
            data["_deployed"] = self.deployed(hist.maneuver, hist["t"])
            hs.append(dataclasses.replace(hist, data=FrozenMap(data)))
        G, g = np.zeros((3, 3)), np.zeros(3)
        for c in self.affects:
            for terms, _, ss in self._fixed_fits(ctx, hs, c).values():
                d = ss.data
                w = 1.0 / np.asarray(d[f"sigma_{c}"])
                Q = np.linalg.qr(design(terms, d) * w[:, None])[0]
                unit = [self.increments(e, np.asarray(d["alpha"]), np.asarray(d["beta"]))[c] for e in np.eye(3)]
                A = np.column_stack(unit) * (np.asarray(d["_deployed"]) * w)[:, None]
                z = np.asarray(d[c]) * w
                A, z = A - Q @ (Q.T @ A), z - Q @ (Q.T @ z)
                G += A.T @ A
                g += A.T @ z
        return np.linalg.lstsq(G, g, rcond=None)[0]

    # --- the schedules -------------------------------------------------------------------------------

    def _on_grid(self, ctx, fit_h, eval_h, interpolate_only=False) -> dict:
        """{maneuver: (t, {coef: residual}, {coef: sigma})} of ``eval_h`` against the fixed fits of
        ``fit_h``, on each maneuver's own time grid (NaN where no fit covers the sample)."""
        out = {h.maneuver: (np.asarray(h["t"]), {}, {}) for h in eval_h}
        for c in self.affects:
            for e, sg, man, t, _ in _equation_residuals(ctx.aircraft, fit_h, eval_h, c, (), interpolate_only).values():
                for n in np.unique(man):
                    T, R, S = out[n]
                    sel = man == n
                    idx = np.searchsorted(T, t[sel])
                    R.setdefault(c, np.full(T.size, np.nan))[idx] = e[sel]
                    S.setdefault(c, np.full(T.size, np.nan))[idx] = sg[sel]
        return out

    def _spread(self, grid: dict) -> tuple[dict, float]:
        """Per coefficient the residuals' robust spread (1.4826 median |r|), and their autocorrelation factor."""
        scale, taus = {}, []
        for c in self.affects:
            r = np.concatenate([R[c] for _, R, _ in grid.values() if c in R] or [np.zeros(0)])
            r = r[np.isfinite(r)]
            scale[c] = max(1.4826 * float(np.median(np.abs(r))), 1e-12) if r.size else 1.0
            for _, R, _ in grid.values():
                if c in R and np.isfinite(R[c]).sum() > 40:
                    taus.append(effective_factor(R[c][np.isfinite(R[c])] / scale[c]))
        return scale, float(np.median(taus)) if taus else 1.0

    def _infer(self, ctx, name, grid, theta, scale, tau, channels=None) -> tuple[tuple[float, float], ...]:
        """The deployment windows of maneuver ``name`` given the increments ``theta`` (from ``channels``)."""
        t, R, _ = grid[name]
        h = ctx.history(name)
        inc = self.increments(theta, np.asarray(h["alpha"]), np.asarray(h["beta"]))
        chans = [c for c in (channels or self.affects) if c in R]
        # the level the retracted state sits at: while the subspace fits still absorb part of the steps,
        # their constants put it off zero (first guess: the median, the input being retracted most of the time)
        level = {c: float(np.nanmedian(R[c])) for c in chans}
        s = np.zeros(t.size, int)
        for _ in range(3):
            cost = np.zeros((t.size, 2))
            for c in chans:
                ok = np.isfinite(R[c])
                e = R[c][ok] - level[c]
                cost[ok, 0] += 0.5 * (e / scale[c]) ** 2
                cost[ok, 1] += 0.5 * ((e - inc[c][ok]) / scale[c]) ** 2
            s = switching_states(cost, tau * np.log(max(t.size, 2)))
            level = {c: float(np.nanmean(R[c] - inc[c] * s)) for c in chans}
        return windows_of(t, s)

    def _first_shift(self, ctx, grid, scale):
        """Increments from the largest mean shift (two-segment CUSUM) of any maneuver's residuals, with the
        sign that adds drag; None when no maneuver has residuals in every coefficient."""
        best = None
        for name, (t, R, _) in grid.items():
            if not all(c in R for c in self.affects):
                continue
            Z = np.column_stack([R[c] / scale[c] for c in self.affects])
            ok = np.all(np.isfinite(Z), axis=1)
            Z, tk = Z[ok], t[ok]
            n = len(Z)
            m = int(np.searchsorted(tk, tk[0] + self.min_seconds)) if n else 0
            if n < 2 * m + 2 or m < 1:
                continue
            cs = np.cumsum(Z, axis=0)
            k = np.arange(m, n - m)
            before, after = cs[k - 1] / k[:, None], (cs[-1] - cs[k - 1]) / (n - k)[:, None]
            stat = k * (n - k) / n * np.sum((after - before) ** 2, axis=1)
            i = int(np.argmax(stat))
            if best is None or stat[i] > best[0]:
                h = ctx.history(name)
                a = float(np.mean(np.asarray(h["alpha"])[ok]))
                jump = (after[i] - before[i]) * np.array([scale[c] for c in self.affects])
                best = (stat[i], jump, a)
        if best is None:
            return None
        dCX, dCZ, dCm = best[1]
        dCL, dCD, _ = body_to_wind(dCX, 0.0, dCZ, best[2], 0.0)
        theta = np.array([dCL, dCD, dCm])
        return theta if dCD >= 0 else -theta

    def fit(self, ctx, start=None):
        fit_names = [m.name for m in ctx.fit_maneuvers if m.name in ctx.smoothed]
        zero = np.zeros(3)
        raw = self.histories(ctx, zero, fit_names)
        theta = None if start is None else np.asarray(start, float)
        # from a start (a cross-validation fold), the schedules it came with are the first guess
        self.schedule, solved = ({} if start is None else self.schedule), False
        for share in self.continuation:
            for _ in range(self.max_rounds):
                grid = self._on_grid(ctx, self.histories(ctx, zero if theta is None else theta, fit_names), raw)
                scale, tau = self._spread(grid)
                if theta is None:
                    theta = self._first_shift(ctx, grid, scale)
                    if theta is None:
                        break
                schedule = {n: w for n in fit_names if (w := self._infer(ctx, n, grid, theta, scale, share * tau))}
                if solved and schedule == self.schedule:
                    break
                self.schedule = schedule
                if not schedule:
                    break
                theta, solved = self._increments(ctx, fit_names), True
        if not (solved and self.schedule):
            self.schedule = {}
            return HypothesisFit(self.name, tuple(p[0] for p in self.params), tuple(p[1] for p in self.params),
                                 zero, np.full(3, np.nan), 0.0, 1.0, 1.0, 0, "no step found in the residuals")
        found = Hypothesis.fit(self, ctx, start=theta)  # the likelihood ratio and standard errors
        theta = found.values
        windows = sum(len(w) for w in self.schedule.values())  # deployments in the fit maneuvers
        # the schedules of the other maneuvers (held out, or left out of this fit) from the final increments
        every = [n for n in ctx.smoothed if n not in self.schedule]
        if every:
            grid = self._on_grid(ctx, self.histories(ctx, theta, fit_names), self.histories(ctx, zero, every))
            for n in every:
                if w := self._infer(ctx, n, grid, theta, scale, tau):
                    self.schedule[n] = w
        deployed = sum(b - a for n in fit_names for a, b in self.schedule.get(n, ()))
        extra = 4 * windows  # two switches each, two degrees of freedom per switch
        message = (f"{windows} deployments in {sum(1 for n in fit_names if n in self.schedule)} of "
                   f"{len(fit_names)} maneuvers, {deployed / max(windows, 1):.1f} s each on average")
        return dataclasses.replace(found, p_value=float(stats.chi2.sf(found.lr, len(self.params) + extra)),
                                   extra_dof=extra,
                                   message=message, setup={"schedule": {n: [list(w) for w in ws]
                                                                        for n, ws in self.schedule.items()}})

    def judge(self, ctx, theta):
        """Each coefficient before and after over the held-out samples that its schedule inferred from the
        other two coefficients says deployed, where its increment and one of its ``witnesses``' exceed
        ``signature_threshold`` times the larger of the coefficient's noise and its residuals' spread and
        the reference fit interpolates (the class docstring)."""
        eval_names = [m.name for m in ctx.eval_maneuvers if m.name in ctx.smoothed]
        fit_names = [m.name for m in ctx.fit_maneuvers if m.name not in eval_names] or eval_names
        zero = np.zeros(3)
        raw = self.histories(ctx, zero, eval_names)
        fits_0, fits_1 = self.histories(ctx, zero, fit_names), self.histories(ctx, theta, fit_names)
        scale, tau = self._spread(self._on_grid(ctx, fits_1, fits_1))
        every = self._on_grid(ctx, fits_1, raw)
        before, after = self._on_grid(ctx, fits_0, raw, True), self._on_grid(ctx, fits_1, raw, True)
        r0, r1, mask = {}, {}, {}
        for c in self.affects:
            r0[c], r1[c], mask[c] = {}, {}, {}
        for n in eval_names:
            t, R0, S = before[n]
            R1 = after[n][1]
            h = ctx.history(n)
            inc = self.increments(theta, np.asarray(h["alpha"]), np.asarray(h["beta"]))
            # visible: above half the larger of the noise and the residuals' spread (the lack of fit)
            seen = {c: np.abs(inc[c]) > self.signature_threshold * np.maximum(S[c], scale[c])
                    for c in self.affects if c in S}
            for c in self.affects:
                if c not in R0 or c not in R1:
                    continue
                others = tuple(x for x in self.affects if x != c)
                s = _indicator(t, self._infer(ctx, n, every, theta, scale, tau, others))
                d = inc[c] * s
                ok = np.isfinite(R0[c]) & np.isfinite(R1[c])
                man = np.full(t.size, n, dtype=object)
                r0[c][n] = (R0[c][ok], S[c][ok], man[ok], t[ok], np.asarray(h[c])[ok])
                r1[c][n] = (R1[c][ok] - d[ok], S[c][ok], man[ok], t[ok], np.asarray(h[c])[ok])
                # judged where its own step is visible and so is that of a coefficient its schedule came from
                # (where the others' steps are not, that schedule follows their lack of fit, not the input)
                witnesses = [seen[o] for o in self.witnesses[c] if o in seen]
                by_others = np.any(witnesses, axis=0) if witnesses else np.zeros(t.size, bool)
                mask[c][n] = (seen[c] & by_others & (s > 0))[ok]
        first = self._first(ctx)
        return _held_out_from(r0, first, mask), _held_out_from(r1, first, mask)


class SeparationLag(Hypothesis):
    """Unsteady aerodynamics: the flow separation lags alpha (dynamic-stall hysteresis in lift and pitching
    moment).

    The separation point ``x`` (1 attached, 0 separated) follows Goman and Khrabrov's
    ``tau1 (c/V) x' + x = x0(alpha - tau2 (c/V) alpha_dot)``, ``x0 = (1 - tanh(a1 (alpha - alpha*))) / 2``,
    and lift follows Kirchhoff: ``CL = CL_alpha ((1 + sqrt x) / 2)^2 (alpha - alpha0) + CL_q q_hat +
    CL_de de``.  Fitted by nonlinear least squares to the smoothed CL of all modeled samples twice: with
    the lag (tau1, tau2 free) and without it (x = x0); the likelihood ratio of the two (Gaussian, variance
    unknown: ``n_eff ln(RSS_0 / RSS_1)``) tests the lag.  tau1, tau2 in units of c/V (the chord's transit
    time).  The pitching moment then follows the same separation point: ``Cm`` is fitted by linear least
    squares on ``1, alpha, alpha^2, beta^2, q_hat, alpha_dot_hat, de`` and the separated share ``1 - x``
    alone and times ``q_hat`` and ``de`` (the break at stall, the pitch damping and elevator power lost),
    once with the static and once with the lagged ``x``, no parameter more for the lag.  Judged on the
    held-out maneuvers' CL and Cm.

    A claim takes the hysteresis (the lagged model minus the same model without the lag) out of CL, CX, CZ
    and Cm before the other modeling hypotheses are tested again; the fitted lift and pitching-moment
    models are the finding's ``setup`` (``lift`` in SI units, angles in rad; ``pitch`` per column above).
    """

    name = "separation-lag"
    layer = "modeling"
    augments_run = False
    changes_estimation = False
    corrects_coefficients = True
    description = "flow separation lags alpha (dynamic-stall hysteresis in lift and pitching moment)"
    params = (("tau1", "c/V", 3.0, 0.0, 80.0), ("tau2", "c/V", 1.0, 0.0, 30.0))
    affects = ("CL", "Cm")

    # CL_alpha, alpha0, a1, alpha*, k_beta (alpha* + k_beta beta^2), CL_q, CL_de
    _START = np.array([5.0, np.radians(-2.0), 15.0, np.radians(14.0), 0.0, 5.0, 0.3])
    _LO = np.array([1.0, np.radians(-10.0), 2.0, np.radians(5.0), -20.0, -50.0, -5.0])
    _HI = np.array([10.0, np.radians(5.0), 80.0, np.radians(30.0), 20.0, 50.0, 5.0])
    _NP = 7
    #: the names of the lift parameters (then tau1, tau2) and of the pitching-moment columns in ``setup``
    LIFT = ("CL_alpha_per_rad", "alpha0_rad", "a1_per_rad", "alpha_star_rad", "k_beta_per_rad2", "CL_q",
            "CL_de_per_rad", "tau1", "tau2")
    PITCH = ("Cm_0", "Cm_alpha", "Cm_alpha2", "Cm_beta2", "Cm_q", "Cm_alphadot", "Cm_de", "Cm_sep", "Cm_q_sep",
             "Cm_de_sep")

    def __init__(self, lift: dict | None = None, pitch: dict | None = None):
        self.lift, self.pitch = dict(lift or {}), dict(pitch or {})

    @staticmethod
    def _run(ctx, h) -> dict:
        d = {k: np.asarray(h[k]) for k in ("t", "alpha", "beta", "alpha_dot", "V", "q_hat", "alpha_dot_hat",
                                           "CL", "sigma_CZ", "Cm", "sigma_Cm")}
        d["de"] = np.asarray(h["de"]) if "de" in h.data else np.zeros_like(d["t"])
        d["tc"] = ctx.aircraft.chord / np.maximum(d["V"], 1.0)
        return d

    def _samples(self, ctx, names):
        return [self._run(ctx, ctx.history(n)) for n in names if n in ctx.smoothed]

    def correct(self, ctx, name, history, theta):
        if not (self.lift and self.pitch and np.any(theta)):
            return history
        p = np.array([self.lift[k] for k in self.LIFT[:self._NP]])
        b = np.array([self.pitch[k] for k in self.PITCH])
        runs = [self._run(ctx, history)]
        dCL = self._predict(p, theta, runs) - self._predict(p, (0.0, 0.0), runs)
        dCm = (self._cm_design(p, theta, runs) - self._cm_design(p, (0.0, 0.0), runs)) @ b
        zero = np.zeros_like(dCL)
        dCX, dCY, dCZ = wind_to_body(dCL, zero, zero, runs[0]["alpha"], runs[0]["beta"])
        data = dict(history.data)
        for c, d in (("CL", dCL), ("CX", dCX), ("CY", dCY), ("CZ", dCZ), ("Cm", dCm)):
            if c in data:
                data[c] = np.asarray(data[c]) - d
        return dataclasses.replace(history, data=FrozenMap(data))

    @staticmethod
    def _separation(p, tau, runs) -> list:
        """The separation point of each run for the lift parameters ``p`` and the lag ``tau``."""
        _, _, a1, astar, kb = p[:5]
        tau1, tau2 = tau
        out = []
        for d in runs:
            a = d["alpha"]
            target = _x0(a - tau2 * d["tc"] * d["alpha_dot"], a1, astar + kb * d["beta"] ** 2)
            if tau1 > 0:
                w = np.exp(-np.diff(d["t"]) / np.maximum(tau1 * d["tc"][1:], 1e-6))
                x = np.empty_like(a)
                x[0] = target[0]
                for k in range(1, a.size):  # exact step of the first-order lag, input held over the step
                    x[k] = target[k] + (x[k - 1] - target[k]) * w[k - 1]
            else:
                x = target
            out.append(x)
        return out

    @classmethod
    def _predict(cls, p, tau, runs):
        CLa, a0, _, _, _, CLq, CLde = p
        return np.concatenate([_kirchhoff(d["alpha"], x, CLa, a0) + CLq * d["q_hat"] + CLde * d["de"]
                               for d, x in zip(runs, cls._separation(p, tau, runs))])

    @classmethod
    def _cm_design(cls, p, tau, runs) -> np.ndarray:
        rows = []
        for d, x in zip(runs, cls._separation(p, tau, runs)):
            sep = 1.0 - x
            a = d["alpha"]
            rows.append(np.column_stack([np.ones_like(a), a, a * a, d["beta"] ** 2, d["q_hat"], d["alpha_dot_hat"],
                                         d["de"], sep, sep * d["q_hat"], sep * d["de"]]))
        return np.concatenate(rows)

    @classmethod
    def _cm_fit(cls, p, tau, runs) -> np.ndarray:
        X = cls._cm_design(p, tau, runs)
        w = 1.0 / np.concatenate([d["sigma_Cm"] for d in runs])
        return np.linalg.lstsq(X * w[:, None], np.concatenate([d["Cm"] for d in runs]) * w, rcond=None)[0]

    def _solve(self, runs, with_lag: bool, start=None):
        from scipy.optimize import least_squares

        y = np.concatenate([d["CL"] for d in runs])
        if with_lag:
            x0 = np.concatenate([self._START, [5.0, 1.0]]) if start is None else start
            lo = np.concatenate([self._LO, [0.0, 0.0]])
            hi = np.concatenate([self._HI, [80.0, 30.0]])

            def resid(q):
                return self._predict(q[:self._NP], q[self._NP:], runs) - y
        else:
            x0, lo, hi = self._START, self._LO, self._HI

            def resid(q):
                return self._predict(q, (0.0, 0.0), runs) - y
        sol = least_squares(resid, np.clip(x0, lo, hi), bounds=(lo, hi), x_scale="jac")
        return sol, y

    def fit(self, ctx, start=None) -> HypothesisFit:
        runs = self._samples(ctx, [m.name for m in ctx.fit_maneuvers])
        static, y = self._solve(runs, False)
        lagged, _ = self._solve(runs, True, np.concatenate([static.x, [5.0, 1.0]]))
        r0, r1 = static.fun, lagged.fun
        tau_ac = float(np.median([effective_factor(seg) for seg in np.split(r0, np.cumsum([d["t"].size for d in runs])[:-1])
                                  if seg.size > 20]))
        n_eff = y.size / tau_ac
        rss0, rss1 = float(r0 @ r0), float(r1 @ r1)
        lr = max(n_eff * np.log(rss0 / rss1), 0.0) if rss1 > 0 else 0.0
        J = lagged.jac
        s2 = rss1 / max(y.size - J.shape[1], 1)
        try:
            cov = tau_ac * s2 * np.linalg.inv(J.T @ J)
            se = np.sqrt(np.clip(np.diag(cov)[self._NP:], 0.0, None))
        except np.linalg.LinAlgError:
            se = np.full(2, np.nan)
        self._fitted = (static.x, lagged.x, self._cm_fit(static.x, (0.0, 0.0), runs),
                        self._cm_fit(lagged.x[:self._NP], lagged.x[self._NP:], runs))
        CLa, a0, a1, astar = lagged.x[:4]
        setup = {"lift": dict(zip(self.LIFT, map(float, lagged.x))),
                 "pitch": dict(zip(self.PITCH, map(float, self._fitted[3])))}
        return HypothesisFit(self.name, ("tau1", "tau2"), ("c/V", "c/V"), lagged.x[self._NP:], se, float(lr),
                             float(stats.chi2.sf(lr, 2)), tau_ac, int(static.nfev + lagged.nfev),
                             f"static curve CL_alpha {CLa:.2f}/rad, alpha0 {np.degrees(a0):.1f} deg, a1 {a1:.1f}/rad, "
                             f"alpha* {np.degrees(astar):.1f} deg", setup)

    def held_out(self, ctx, theta) -> HeldOut:
        """CL and Cm of the evaluation maneuvers against the models fitted without (theta = 0) or with the
        lag."""
        runs = self._samples(ctx, [m.name for m in ctx.eval_maneuvers])
        if getattr(self, "_fitted", None) is None:
            self.fit(ctx)
        static, lagged, cm_static, cm_lagged = self._fitted
        p, tau, b = (lagged[:self._NP], theta, cm_lagged) if np.any(theta) else (static, (0.0, 0.0), cm_static)
        model = {"CL": self._predict(p, tau, runs), "Cm": self._cm_design(p, tau, runs) @ b}
        errors = {"CL": (np.concatenate([d["CL"] for d in runs]) - model["CL"],
                         np.concatenate([d["sigma_CZ"] for d in runs])),
                  "Cm": (np.concatenate([d["Cm"] for d in runs]) - model["Cm"],
                         np.concatenate([d["sigma_Cm"] for d in runs]))}
        n0 = runs[0]["t"].size if runs else 0
        first = ctx.eval_maneuvers[0].name if runs else ""
        series = {c: (first, runs[0]["t"], e[:n0]) for c, (e, _) in errors.items()} if runs else {}
        loops = {c: (first, runs[0]["alpha"], runs[0][c], model[c][:n0]) for c in model} if runs else {}
        return HeldOut({c: float(np.sqrt(np.mean(e**2))) for c, (e, _) in errors.items()},
                       {c: float(np.sqrt(np.mean(s**2))) for c, (_, s) in errors.items()}, series,
                       {c: int(e.size) for c, (e, _) in errors.items()}, loops)


def _x0(alpha, a1, astar):
    return 0.5 * (1.0 - np.tanh(a1 * (alpha - astar)))


def _kirchhoff(alpha, x, CLa, a0):
    return CLa * 0.25 * (1.0 + np.sqrt(np.clip(x, 0.0, 1.0))) ** 2 * (alpha - a0)


def make_hypothesis(name: str, fit: HypothesisFit | None = None) -> Hypothesis:
    """The hypothesis called ``name``, set up as ``fit`` found it (the channel of an unlogged input)."""
    return LIBRARY[name](**(fit.setup if fit is not None else {}))


#: The library, in the order hypotheses are tried.
LIBRARY: dict[str, type[Hypothesis]] = {
    cls.name: cls
    for cls in (VaneLag, AccelLeverArm, StructuralMode, EngineGyro, IxzError, UnloggedInput, StepInput,
                SeparationLag)
}


def explaining(effect: str) -> str | None:
    """The hypothesis of the library that stands for the simulator effect ``effect``, if any."""
    for name, cls in LIBRARY.items():
        if effect in (cls.explains or (name,)):
            return name
    return None
