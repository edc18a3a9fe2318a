"""Step two of EBM: stepwise multiple regression per subspace, Eqs. (37)-(41).

Model of one coefficient y in one subspace, Eq. (37)::

    y = theta_0 + sum_j theta_j T_j(x) + eps

with regressor terms ``T_j`` built from the subspace's samples:

* a first-order term is a centred variable, ``x - mean(x)`` (the paper's
  "centering of data");
* a second-order term (``alpha^2``, ``alpha*q_hat``, ...) is the product of
  centred variables, orthogonalised against the intercept and its own
  first-order factors over the subspace's samples (the paper's "orthogonal
  polynomials": ``(alpha - mean)^2`` minus its projection on ``1`` and
  ``alpha - mean``).  Each term keeps the constants that define it, so it can
  be evaluated anywhere.

Every term has zero mean over the subspace, so ``theta_0`` is the mean
coefficient and ``theta_j`` of a first-order term is the derivative at the
subspace mean: Eq. (42), ``C = C_mean + C_alpha (alpha - alpha_mean) + ...``.

Least squares (Eq. 38) by a QR factorisation, the parameter covariance
``s^2 (X^T X)^-1`` (Eq. 39) from the triangular factor, ``s^2`` by Eq. (40).

Stepwise selection (forward-backward, partial F): the linear alpha and beta
terms are forced in (paper); then repeatedly the candidate with the largest
partial F enters if F > ``f_enter``, and the term in the model with the
smallest partial F leaves if F < ``f_remove`` (``f_remove < f_enter`` so
the search cannot cycle).  Defaults and why: the samples of a subspace come
from smoothed 20 Hz histories whose residuals are strongly autocorrelated, so
the nominal F distribution overstates the evidence by roughly the
correlation length in samples (about 5-10 here); the textbook 5 % thresholds
(F of 4) would then admit spurious terms, and ``f_enter = 20``,
``f_remove = 15`` correspond to about 4 at the effective sample size.

A subspace with fewer than ``min_samples`` samples (15), or whose forced
terms are ill-conditioned (condition number of the column-scaled design above
``max_condition``), is reported as such and not fitted; a candidate that
would make the design ill-conditioned is not admitted, nor one that would
leave fewer than ``samples_per_parameter`` (4) samples per parameter.

Excitation.  A variable that hardly moves in a subspace carries no
information on its derivative there, however well conditioned the design
looks after column scaling: in a glide without input alpha spreads by a few
hundredths of a degree, below its own estimation uncertainty, and a
derivative fitted to that spread is noise (a wild coefficient with a small
nominal standard error: the samples are autocorrelated, and the smoothed
regressor and coefficient share their estimation errors).  Where the data
carry the smoothed standard deviation of a forced variable (``sigma_alpha``,
``sigma_beta`` of :func:`ebm.coefficients.coefficient_history`), two checks
use it, with every sample weighted by 1/sigma^2 (so that badly determined
samples cannot hide well determined ones):

* the variable counts as excited when its weighted standard deviation over
  the subspace is at least ``min_excitation`` (0.7) times
  ``1/sqrt(mean(1/sigma^2))``.  A forced variable that is not excited is
  left out of the fit, with every candidate term that contains it, and the
  fit's message says so; when no forced variable is excited the subspace is
  reported as 'poorly excited' and not fitted.
* a sample whose own sigma of the coefficient's primary variable (alpha for
  CX, CZ, Cm; beta for CY, Cl, Cn: :func:`primary_variable`) is above the subspace's
  weighted spread of it over ``min_excitation`` is left out of that
  coefficient's fit, and the message says how many.  Such a sample places
  its coefficient at a value of the variable uncertain by more than the
  variable moves: in a glide without input beta is not separable from the
  vane's bias (sigma 1 deg), and one such glide added to the default
  campaign halved Cl_beta and Cn_beta in the |beta| < 2 deg band unscreened;
  screened, the fits equal those without the glide.

The threshold is set between what was measured: glides without input (the
default campaign's first three maneuvers flown without their inputs) give
ratios of 0.43-0.45 for alpha and 0.05 for beta; the subspaces of the
default campaign 3.3-19.  On the default
campaign the screening leaves 465 of 1,684 samples (the elevator pumping's,
whose beta is uncertain by 0.9 deg) out of the lateral fits of the
|beta| < 2 deg band at alpha 2-5 deg, and changes no other fit.

Lack of fit.  The smoother gives each sample's coefficient its standard
deviation (``sigma_<coefficient>``).  Where the selected terms describe the
coefficient, the residual standard deviation ``s`` (Eq. 40) is about the RMS
of those sigmas; where ``s`` is much larger, the residual is structure the
local polynomial misses (a derivative that changes within the subspace, as
Cl_p does across the stall), and the derivatives of that fit are averages
over the subspace's samples, not local slopes.  ``Fit.lack_of_fit`` is
``s / rms(sigma)``; above ``max_lack_of_fit`` (2: the residual variance four
times the estimation variance, so at least three quarters of it is model
structure) the fit is marked ``adequate = False`` and its message says so.
The fit is kept (it is still the best local description the data allow);
a user can refine the grid there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg
from scipy.linalg import lapack

from .coefficients import LATERAL_ODD

__all__ = ["Term", "TermFit", "Fit", "RegressionConfig", "stepwise", "ols", "design", "DEFAULT_CANDIDATES"]

#: Candidate terms by default: variables and products (``*``) of variables; controls are added per aircraft.
DEFAULT_CANDIDATES: tuple[str, ...] = (
    "p_hat", "q_hat", "r_hat", "alpha_dot_hat",
    "alpha*alpha", "beta*beta", "alpha*beta", "alpha*q_hat", "alpha*p_hat", "alpha*r_hat", "beta*p_hat", "beta*r_hat",
)
FORCED: tuple[str, ...] = ("alpha", "beta")


@dataclass(frozen=True)
class RegressionConfig:
    """Stepwise-regression settings (module docstring for the defaults)."""

    f_enter: float = 20.0
    f_remove: float = 15.0
    min_samples: int = 15
    samples_per_parameter: float = 4.0
    max_condition: float = 1e4
    max_lack_of_fit: float = 2.0
    min_excitation: float = 0.7
    forced: tuple[str, ...] = FORCED
    candidates: tuple[str, ...] = DEFAULT_CANDIDATES
    control_products: tuple[str, ...] = ("alpha*de", "beta*da", "beta*dr")
    max_terms: int = 12


@dataclass(frozen=True)
class Term:
    """A regressor term: ``prod(x_f - m_f) - c0 - sum_f c_f (x_f - m_f)`` over its factors.

    ``means`` are the factors' subspace means; ``ortho`` the orthogonalisation
    constants (``c0`` then one per factor), zero for a first-order term.
    ``bounds`` limit each factor when the term is evaluated away from its data:
    the factor's range in the subspace widened by that range on each side (a
    local polynomial is not extrapolated further than that).
    """

    name: str
    factors: tuple[str, ...]
    means: tuple[float, ...]
    ortho: tuple[float, ...]
    bounds: tuple[tuple[float, float], ...] = ()

    def _clamp(self, k: int, x):
        if not self.bounds:
            return x
        lo, hi = self.bounds[k]
        return np.clip(x, lo, hi) if isinstance(x, np.ndarray) else min(max(x, lo), hi)

    def value_at(self, point) -> float:
        """The term at one point (a mapping of floats), in plain floats (the simulator's inner loop)."""
        cent = [self._clamp(k, point[f]) - m for k, (f, m) in enumerate(zip(self.factors, self.means))]
        if len(cent) == 1:
            return cent[0]
        v = 1.0
        for c in cent:
            v *= c
        v -= self.ortho[0]
        for c, x in zip(self.ortho[1:], cent):
            v -= c * x
        return v

    def __call__(self, data) -> np.ndarray:
        cent = [self._clamp(k, np.asarray(data[f], dtype=float)) - m for k, (f, m) in enumerate(zip(self.factors, self.means))]
        v = np.prod(cent, axis=0) if len(cent) > 1 else cent[0].copy()
        if len(self.factors) > 1:
            v = v - self.ortho[0] - sum(c * x for c, x in zip(self.ortho[1:], cent))
        return v

    @classmethod
    def build(cls, name: str, data) -> "Term":
        """The term ``name`` ('alpha', 'alpha*q_hat', ...) centred and orthogonalised on ``data``."""
        factors = tuple(name.split("*"))
        means = tuple(float(np.mean(data[f])) for f in factors)
        lo = [float(np.min(data[f])) for f in factors]
        hi = [float(np.max(data[f])) for f in factors]
        bounds = tuple((a - (b - a), b + (b - a)) for a, b in zip(lo, hi))
        cent = [np.asarray(data[f], dtype=float) - m for f, m in zip(factors, means)]
        if len(factors) == 1:
            return cls(name, factors, means, (), bounds)
        prod = np.prod(cent, axis=0)
        # the distinct first-order factors (alpha*alpha has one)
        uniq = []
        for f, c in zip(factors, cent):
            if f not in [u[0] for u in uniq]:
                uniq.append((f, c))
        basis = np.column_stack([np.ones(prod.size)] + [c for _, c in uniq])
        coef, *_ = np.linalg.lstsq(basis, prod, rcond=None)
        # expand to one constant per factor position (repeated factors share theirs)
        per_factor = []
        used = set()
        for f in factors:
            k = [u[0] for u in uniq].index(f)
            per_factor.append(float(coef[1 + k]) if f not in used else 0.0)
            used.add(f)
        return cls(name, factors, means, (float(coef[0]), *per_factor), bounds)


@dataclass(frozen=True)
class TermFit:
    """One fitted term: value, standard error (Eq. 39) and partial F (value^2 / se^2)."""

    term: Term
    value: float
    se: float
    partial_f: float


@dataclass(frozen=True)
class Fit:
    """A coefficient's fit in one subspace.

    ``status`` is 'fitted', 'too few samples', 'ill-conditioned' or 'poorly excited' (then no terms).
    ``intercept`` is the mean coefficient; ``terms`` the selected terms;
    ``r2``, ``s2`` (Eq. 40), ``condition`` (of the column-scaled design), ``n`` samples.
    """

    coefficient: str
    subspace: str
    status: str
    n: int
    intercept: float = float("nan")
    intercept_se: float = float("nan")
    terms: tuple[TermFit, ...] = ()
    r2: float = float("nan")
    s2: float = float("nan")
    condition: float = float("nan")
    message: str = ""
    lack_of_fit: float = float("nan")
    max_lack_of_fit: float = float("inf")

    @property
    def adequate(self) -> bool:
        """False where the residual is well above the estimation noise (module docstring, "Lack of fit")."""
        return not (self.lack_of_fit > self.max_lack_of_fit)

    def term(self, name: str) -> TermFit | None:
        for t in self.terms:
            if t.term.name == name:
                return t
        return None

    def predict_one(self, point) -> float:
        """Eq. (41) at one point (a mapping of floats)."""
        y = self.intercept
        for t in self.terms:
            y += t.value * t.term.value_at(point)
        return y

    def predict(self, data) -> np.ndarray:
        """Eq. (41): the fitted coefficient at the points of ``data`` (arrays by variable name)."""
        n = len(next(iter(data.values())))
        y = np.full(n, self.intercept)
        for t in self.terms:
            y = y + t.value * t.term(data)
        return y


@dataclass(frozen=True)
class OLSResult:
    """Least squares on a design matrix with an intercept column first."""

    params: np.ndarray
    bse: np.ndarray
    s2: float
    rss: float
    r2: float
    condition: float


def design(terms, data) -> np.ndarray:
    """The design matrix (n, 1 + len(terms)): an intercept column, then each term's values."""
    n = len(data["alpha"])
    return np.column_stack([np.ones(n)] + [t(data) for t in terms])


def _scaled_condition(X: np.ndarray) -> float:
    norms = np.linalg.norm(X, axis=0)
    if np.any(norms == 0):
        return float("inf")
    return float(np.linalg.cond(X / norms))


def ols(X: np.ndarray, y: np.ndarray) -> OLSResult:
    """Eqs. (38)-(41) by QR: parameters, standard errors ``sqrt(diag(s^2 (X^T X)^-1))``, s^2, RSS, R^2."""
    n, p = X.shape
    Q, R = linalg.qr(X, mode="economic")
    theta = linalg.solve_triangular(R, Q.T @ y)  # Eq. (38) without forming X^T X
    resid = y - X @ theta
    rss = float(resid @ resid)
    dof = n - p
    s2 = rss / dof if dof > 0 else float("nan")  # Eq. (40)
    Rinv = linalg.solve_triangular(R, np.eye(p))
    cov = s2 * (Rinv @ Rinv.T)  # Eq. (39): (X^T X)^-1 = R^-1 R^-T
    tss = float(np.sum((y - y.mean()) ** 2))
    return OLSResult(theta, np.sqrt(np.diag(cov)), s2, rss, 1.0 - rss / tss if tss > 0 else float("nan"),
                     _scaled_condition(X))


def stepwise(subspace: str, coefficient: str, data, config: RegressionConfig = RegressionConfig(),
             controls: tuple[str, ...] = ()) -> Fit:
    """Forward-backward stepwise regression of ``data[coefficient]`` in one subspace (module docstring)."""
    y = np.asarray(data[coefficient], dtype=float)
    n = y.size
    if n < config.min_samples:
        return Fit(coefficient, subspace, "too few samples", n,
                   message=f"{n} samples, at least {config.min_samples} needed")
    quiet = _unexcited(data, config)
    if quiet and len(quiet) == len(config.forced):
        return Fit(coefficient, subspace, "poorly excited", n,
                   message=f"{_excitation_report(quiet, config)}: too little excitation in the subspace to identify "
                           f"any derivative; fly a maneuver that moves {' and '.join(quiet)} here")
    data, screened = _screen(data, coefficient, quiet, config)
    y = np.asarray(data[coefficient], dtype=float)
    n = y.size
    if n < config.min_samples:
        return Fit(coefficient, subspace, "too few samples", n,
                   message=f"{screened}; {n} samples left, at least {config.min_samples} needed")
    pool_names = [c for c in config.candidates] + list(controls) + [
        c for c in config.control_products if all(f in data for f in c.split("*"))
    ]
    forced_names = [name for name in config.forced if name not in quiet]
    forced = [Term.build(name, data) for name in forced_names]
    pool = []
    for name in pool_names:
        if name in config.forced or not all(f in data for f in name.split("*")) or any(f in quiet for f in name.split("*")):
            continue
        t = Term.build(name, data)
        v = t(data)
        if np.std(v) > 1e-12 * max(1.0, np.abs(v).max()):
            pool.append(t)
    X = design(forced, data)
    cond = _scaled_condition(X)
    if not np.isfinite(cond) or cond > config.max_condition:
        return Fit(coefficient, subspace, "ill-conditioned", n, condition=cond,
                   message=f"forced terms {', '.join(forced_names)} have condition number {cond:.3g} "
                           f"(limit {config.max_condition:g}): too little variation in the subspace")
    # the search works on the Gram matrix of all columns (intercept, forced, candidates; scaled to unit
    # norm): a subset's RSS and condition number then cost a small Cholesky factorisation, not a refit
    everything = list(forced) + pool
    A = design(everything, data)
    scale = np.linalg.norm(A, axis=0)
    As = A / scale
    G = As.T @ As
    b = As.T @ y
    yy = float(y @ y)
    col = {id(t): k + 1 for k, t in enumerate(everything)}

    def fit_rss(terms):
        idx = [0] + [col[id(t)] for t in terms]
        Gs = G[np.ix_(idx, idx)]
        ev = np.linalg.eigvalsh(Gs)
        c = float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")
        if c > config.max_condition:
            return None, c
        # LAPACK's positive-definite solve, as linalg.solve(assume_a="pos") does, without its checks: this
        # runs tens of thousands of times per model (bitwise the same result, 20x less overhead)
        _, beta, info = lapack.dposv(Gs, b[idx], lower=False)
        if info != 0:
            raise np.linalg.LinAlgError(f"the Gram matrix of {', '.join(t.name for t in terms)} is not positive definite")
        return max(yy - float(b[idx] @ beta), 0.0), c

    model = list(forced)
    rss = fit_rss(model)[0]

    for _ in range(4 * len(pool) + 4):
        changed = False
        # forward
        best = None
        if len(model) < config.max_terms and n >= config.samples_per_parameter * (len(model) + 2):
            for t in pool:
                if t in model:
                    continue
                new_rss, _ = fit_rss(model + [t])
                if new_rss is None:
                    continue
                dof = n - (len(model) + 2)
                F = (rss - new_rss) / (new_rss / dof) if new_rss > 0 and dof > 0 else 0.0
                if best is None or F > best[0]:
                    best = (F, t, new_rss)
        if best is not None and best[0] > config.f_enter:
            model.append(best[1])
            rss = best[2]
            changed = True
        # backward
        worst = None
        for t in model:
            if t in forced:
                continue
            reduced = [u for u in model if u is not t]
            new_rss, _ = fit_rss(reduced)
            dof = n - (len(model) + 1)
            F = (new_rss - rss) / (rss / dof) if rss > 0 and dof > 0 else np.inf
            if worst is None or F < worst[0]:
                worst = (F, t, new_rss)
        if worst is not None and worst[0] < config.f_remove:
            model.remove(worst[1])
            rss = worst[2]
            changed = True
        if not changed:
            break
    res = ols(design(model, data), y)
    terms = tuple(
        TermFit(t, float(res.params[k + 1]), float(res.bse[k + 1]),
                float((res.params[k + 1] / res.bse[k + 1]) ** 2) if res.bse[k + 1] > 0 else float("inf"))
        for k, t in enumerate(model)
    )
    lack, notes = float("nan"), [screened] if screened else []
    if quiet:
        notes.append(f"{_excitation_report(quiet, config)}: {' and '.join(quiet)} left out of this fit, "
                     f"with every term containing {'them' if len(quiet) > 1 else 'it'}")
    sigma = data.get(f"sigma_{coefficient}") if hasattr(data, "get") else None
    if sigma is not None:
        sigma_rms = float(np.sqrt(np.mean(np.square(np.asarray(sigma, dtype=float)))))
        if sigma_rms > 0 and np.isfinite(sigma_rms):
            lack = float(np.sqrt(res.s2) / sigma_rms)
            if lack > config.max_lack_of_fit:
                notes.append(f"lack of fit: residual s = {np.sqrt(res.s2):.3g} is {lack:.1f} x the estimation sigma "
                           f"{sigma_rms:.3g} (limit {config.max_lack_of_fit:g}); the coefficient varies within the "
                           f"subspace more than the selected terms describe, so its derivatives here are averages "
                           f"over the samples, not local slopes")
    return Fit(coefficient, subspace, "fitted", n, float(res.params[0]), float(res.bse[0]), terms,
               res.r2, res.s2, res.condition, "; ".join(notes), lack, config.max_lack_of_fit)


def primary_variable(coefficient: str) -> str:
    """The variable a coefficient chiefly depends on (module docstring, "Excitation": the samples screened on
    it): beta for the lateral ones (odd in sideslip: CY, Cl, Cn, CC), alpha for the rest."""
    return "beta" if coefficient in LATERAL_ODD else "alpha"


def _amount(name: str, v: float) -> str:
    return f"{np.degrees(v):.3g} deg" if name in ("alpha", "beta") else f"{v:.3g}"


def _weighted_spread(data, name) -> tuple[float, float] | None:
    """A variable's spread and sigma over the samples with a finite, positive sigma, each sample weighted by
    1/sigma^2: (weighted standard deviation, 1/sqrt(mean(1/sigma^2))); None without such samples."""
    sigma = data.get(f"sigma_{name}") if hasattr(data, "get") else None
    if sigma is None or name not in data:
        return None
    sigma, x = np.asarray(sigma, dtype=float), np.asarray(data[name], dtype=float)
    ok = np.isfinite(sigma) & (sigma > 0) & np.isfinite(x)
    if not ok.any():
        return None
    w = 1.0 / sigma[ok] ** 2
    mean = float(np.sum(w * x[ok]) / np.sum(w))
    return float(np.sqrt(np.sum(w * (x[ok] - mean) ** 2) / np.sum(w))), float(1.0 / np.sqrt(np.mean(w)))


def _unexcited(data, config: RegressionConfig) -> dict[str, tuple[float, float]]:
    """The forced variables that are not excited (module docstring, "Excitation"): name -> (spread, sigma)."""
    out = {}
    for name in config.forced:
        got = _weighted_spread(data, name)
        if got is not None and got[0] < config.min_excitation * got[1]:
            out[name] = got
    return out


def _screen(data, coefficient: str, quiet, config: RegressionConfig):
    """``data`` without the samples whose own sigma of the coefficient's primary variable is above the
    subspace's spread of it over ``min_excitation`` (module docstring), and what was left out (or '')."""
    name = primary_variable(coefficient)
    if name in quiet or name not in config.forced or config.min_excitation <= 0:
        return data, ""
    got = _weighted_spread(data, name)
    if got is None:
        return data, ""
    limit = got[0] / config.min_excitation
    out = np.asarray(data[f"sigma_{name}"], dtype=float) > limit
    if not out.any():
        return data, ""
    keep = ~out
    return ({k: np.asarray(v)[keep] for k, v in data.items()},
            f"{int(out.sum())} of {out.size} samples left out: their {name} is uncertain by more than "
            f"{_amount(name, limit)} (the subspace's spread of {name}, {_amount(name, got[0])}, over "
            f"{config.min_excitation:g})")


def _excitation_report(quiet: dict[str, tuple[float, float]], config: RegressionConfig) -> str:
    return "; ".join(f"{name} varies by {_amount(name, spread)} (standard deviation, samples weighted by "
                     f"1/sigma^2) against its estimation sigma of "
                     f"{_amount(name, rms)}" for name, (spread, rms) in quiet.items()) + \
        f" (at least {config.min_excitation:g} x needed)"
