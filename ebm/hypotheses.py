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
* Hypotheses about **mass properties** that the filter absorbs into the
  moment states (engine angular momentum) recompute the coefficients from the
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
trust region of four steps), the covariance being ``tau`` times the inverse
Hessian.

Each hypothesis is judged on held-out maneuvers by :meth:`Hypothesis.held_out`:
the smoothed residuals of its channels (vanes), or the equation error of the
coefficients it changes against fixed-design subspace fits of the other
maneuvers (:func:`equation_error`), each with the noise the model assumes.
"""
from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from .aircraft import Aircraft
from .coefficients import coefficient_history
from .discrepancy import effective_factor, normalised_innovations
from .estimation import EstimationError, estimate, tuning_for
from .frozen import FrozenMap
from .maneuver import Maneuver, channel_quantity, is_vane
from .measurements import h, measurement_model
from .regression import Term, design
from .subspaces import SubspaceGrid, partition

__all__ = ["Hypothesis", "HypothesisFit", "LIBRARY", "filter_nll", "VaneLag", "AccelLeverArm", "EngineGyro",
           "UnloggedInput", "SeparationLag", "make_hypothesis", "advance", "affected", "explaining", "Context"]


def affected(channel: str, affects) -> bool:
    """Whether ``channel`` is among ``affects`` (where ``"vanes"`` stands for every vane channel)."""
    return any(channel == a or (a == "vanes" and is_vane(channel)) for a in affects)


def filter_nll(fr) -> float:
    """Negative log-likelihood of a filter run's innovations (constant terms dropped)."""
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
                delta = np.clip(delta, -4 * step, 4 * step)  # trust region of four steps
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
            se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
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
    _histories: dict = field(default_factory=dict, repr=False)

    def history(self, name: str):
        """The baseline coefficient history of maneuver ``name`` (computed once)."""
        if name not in self._histories:
            self._histories[name] = coefficient_history(self.smoothed[name], self.aircraft)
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
        return HeldOut(rms, noise, series)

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
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    if ok.sum() < 4:
        return v.copy()
    x = np.interp(t, t[ok], v[ok])
    dt = float(np.median(np.diff(t)))
    if np.max(np.abs(np.diff(t) - dt)) > 1e-6 * max(dt, 1e-12):
        return np.where(ok, np.interp(t + tau, t, x), np.nan)  # not uniform: the best a log allows
    trend = x[0] + (x[-1] - x[0]) * (t - t[0]) / (t[-1] - t[0])
    y = np.concatenate([x - trend, (x - trend)[::-1]])
    f = np.fft.rfftfreq(y.size, dt)
    shifted = np.fft.irfft(np.fft.rfft(y) * np.exp(2j * np.pi * f * tau), n=y.size)[: x.size]
    trend_shifted = x[0] + (x[-1] - x[0]) * (t + tau - t[0]) / (t[-1] - t[0])
    return np.where(ok, shifted + trend_shifted, np.nan)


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
        eval_names = [m.name for m in ctx.eval_maneuvers]
        fit_names = [m.name for m in ctx.fit_maneuvers if m.name not in eval_names] or eval_names
        return equation_error(ctx.aircraft, self.histories(ctx, theta, fit_names),
                              self.histories(ctx, theta, eval_names), self.affects, self.extra)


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


def equation_error(aircraft, fit_histories, eval_histories, coefficients, extra: tuple[str, ...] = ()) -> "HeldOut":
    """RMS of the evaluation histories' coefficients minus the :func:`fixed_fits` of the fit histories, over
    the evaluation samples that fall in fitted subspaces, per coefficient; and the first evaluation
    maneuver's residual histories ``{coefficient: (maneuver, t, residual)}``."""
    held = partition(eval_histories, SubspaceGrid.from_config(aircraft.subspaces))
    first_name = eval_histories[0].maneuver if eval_histories else ""
    out, noise, series = {}, {}, {}
    for coef in coefficients:
        res, sig, first = [], [], []
        for sid, (terms, b, _) in fixed_fits(aircraft, fit_histories, coef, extra).items():
            if sid in held:
                ss = held[sid]
                e = np.asarray(ss.data[coef]) - design(terms, ss.data) @ b
                res.append(e)
                sig.append(np.asarray(ss.data[f"sigma_{coef}"]))
                sel = np.asarray(ss.maneuver) == first_name
                first.append(np.column_stack([np.asarray(ss.data["t"])[sel], e[sel]]))
        out[coef] = float(np.sqrt(np.mean(np.concatenate(res) ** 2))) if res else float("nan")
        noise[coef] = float(np.sqrt(np.mean(np.concatenate(sig) ** 2))) if sig else float("nan")
        if first:
            te = np.concatenate(first)
            te = te[np.argsort(te[:, 0])]
            series[coef] = (first_name, te[:, 0], te[:, 1])
    return HeldOut(out, noise, series)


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


class UnloggedInput(_MassHypothesis):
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
    changes_estimation = False
    description = "a force or moment following a log channel the model does not use"
    affects = ("CX", "CZ", "Cm")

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

    def mass_properties(self, aircraft, theta):
        return aircraft

    def histories(self, ctx, theta, names):
        out = []
        kX, kZ, kM = (float(v) for v in theta)
        for n in names:
            sh = ctx.smoothed.get(n)
            if sh is None:
                continue
            h = ctx.history(n)
            u = np.asarray(sh.maneuver[self.channel], dtype=float)
            qS = np.asarray(h["qbar"]) * ctx.aircraft.wing_area
            data = dict(h.data)
            data["CX"] = data["CX"] - kX * u / qS
            data["CZ"] = data["CZ"] - kZ * u / qS
            data["Cm"] = data["Cm"] - kM * u / (qS * ctx.aircraft.chord)
            out.append(dataclasses.replace(h, data=FrozenMap(data)))
        return out

    def apply(self, aircraft, maneuvers, theta):
        return aircraft, maneuvers

    def run_options(self) -> dict:
        return {"inputs": (self.channel,)}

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


class SeparationLag(Hypothesis):
    """Unsteady aerodynamics: the flow separation lags alpha (dynamic-stall hysteresis in lift).

    The separation point ``x`` (1 attached, 0 separated) follows Goman and Khrabrov's
    ``tau1 (c/V) x' + x = x0(alpha - tau2 (c/V) alpha_dot)``, ``x0 = (1 - tanh(a1 (alpha - alpha*))) / 2``,
    and lift follows Kirchhoff: ``CL = CL_alpha ((1 + sqrt x) / 2)^2 (alpha - alpha0) + CL_q q_hat +
    CL_de de``.  Fitted by nonlinear least squares to the smoothed CL of all modeled samples twice: with
    the lag (tau1, tau2 free) and without it (x = x0); the likelihood ratio of the two (Gaussian, variance
    unknown: ``n_eff ln(RSS_0 / RSS_1)``) tests the lag.  tau1, tau2 in units of c/V (the chord's transit
    time).  Judged on the held-out maneuvers' CL.
    """

    name = "separation-lag"
    layer = "modeling"
    augments_run = False
    changes_estimation = False
    description = "flow separation lags alpha (dynamic-stall hysteresis in lift)"
    params = (("tau1", "c/V", 3.0, 0.0, 80.0), ("tau2", "c/V", 1.0, 0.0, 30.0))
    affects = ("CL",)

    # CL_alpha, alpha0, a1, alpha*, k_beta (alpha* + k_beta beta^2), CL_q, CL_de
    _START = np.array([5.0, np.radians(-2.0), 15.0, np.radians(14.0), 0.0, 5.0, 0.3])
    _LO = np.array([1.0, np.radians(-10.0), 2.0, np.radians(5.0), -20.0, -50.0, -5.0])
    _HI = np.array([10.0, np.radians(5.0), 80.0, np.radians(30.0), 20.0, 50.0, 5.0])
    _NP = 7

    def _samples(self, ctx, names):
        out = []
        for n in names:
            if n not in ctx.smoothed:
                continue
            h = ctx.history(n)
            d = {k: np.asarray(h[k]) for k in ("t", "alpha", "beta", "alpha_dot", "V", "q_hat", "CL", "sigma_CZ")}
            d["de"] = np.asarray(h["de"]) if "de" in h.data else np.zeros_like(d["t"])
            d["tc"] = ctx.aircraft.chord / np.maximum(d["V"], 1.0)
            out.append(d)
        return out

    @staticmethod
    def _predict(p, tau, runs):
        CLa, a0, a1, astar, kb, CLq, CLde = p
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
            out.append(_kirchhoff(a, x, CLa, a0) + CLq * d["q_hat"] + CLde * d["de"])
        return np.concatenate(out)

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
        self._fitted = (static.x, lagged.x)
        CLa, a0, a1, astar = lagged.x[:4]
        return HypothesisFit(self.name, ("tau1", "tau2"), ("c/V", "c/V"), lagged.x[self._NP:], se, float(lr),
                             float(stats.chi2.sf(lr, 2)), tau_ac, int(static.nfev + lagged.nfev),
                             f"static curve CL_alpha {CLa:.2f}/rad, alpha0 {np.degrees(a0):.1f} deg, a1 {a1:.1f}/rad, "
                             f"alpha* {np.degrees(astar):.1f} deg")

    def held_out(self, ctx, theta) -> HeldOut:
        """CL of the evaluation maneuvers against the lift model fitted without (theta = 0) or with the lag."""
        runs = self._samples(ctx, [m.name for m in ctx.eval_maneuvers])
        static, lagged = getattr(self, "_fitted", (None, None))
        if static is None:
            self.fit(ctx)
            static, lagged = self._fitted
        if np.any(theta):
            pred = self._predict(lagged[:self._NP], theta, runs)
        else:
            pred = self._predict(static, (0.0, 0.0), runs)
        y = np.concatenate([d["CL"] for d in runs])
        e = y - pred
        sig = np.concatenate([d["sigma_CZ"] for d in runs])
        n0 = runs[0]["t"].size if runs else 0
        series = {"CL": (ctx.eval_maneuvers[0].name, runs[0]["t"], e[:n0])} if runs else {}
        return HeldOut({"CL": float(np.sqrt(np.mean(e**2)))}, {"CL": float(np.sqrt(np.mean(sig**2)))}, series)


def _x0(alpha, a1, astar):
    return 0.5 * (1.0 - np.tanh(a1 * (alpha - astar)))


def _kirchhoff(alpha, x, CLa, a0):
    return CLa * 0.25 * (1.0 + np.sqrt(np.clip(x, 0.0, 1.0))) ** 2 * (alpha - a0)


def make_hypothesis(name: str, fit: HypothesisFit | None = None) -> Hypothesis:
    """The hypothesis called ``name``, set up as ``fit`` found it (the channel of an unlogged input)."""
    return LIBRARY[name](**(fit.setup if fit is not None else {}))


#: The library, in the order hypotheses are tried.
LIBRARY: dict[str, type[Hypothesis]] = {
    cls.name: cls for cls in (VaneLag, AccelLeverArm, EngineGyro, UnloggedInput, SeparationLag)
}


def explaining(effect: str) -> str | None:
    """The hypothesis of the library that stands for the simulator effect ``effect``, if any."""
    for name, cls in LIBRARY.items():
        if effect in (cls.explains or (name,)):
            return name
    return None
