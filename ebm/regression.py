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

Coloured residuals.  The samples of a subspace are stretches of smoothed
20-25 Hz time histories of a few maneuvers; their residuals are strongly
autocorrelated, and Eq. (39), which takes the n samples as independent,
understates the parameters' errors by about the square root of the residuals'
correlation time in samples, while a partial F built on it overstates the
evidence for a term by that time.  A subspace filled by a few long maneuvers
then admits every candidate.  Hence:

* Runs (:func:`sample_runs`).  The subspace's samples, in time order within
  each maneuver, are split into runs of consecutive samples: a run ends where
  the maneuver changes or ``t`` jumps (the maneuver left the subspace and came
  back).  Autocorrelations pair samples of the same run only.  Without ``t``
  every sample is a run of its own (independent samples).
* Colour (:func:`residual_autocorrelation`, :func:`correlation_time`,
  :class:`ResidualColour`).  ``rho_k`` of the residuals pooled over the runs;
  the integrated correlation time ``tau = 1 + 2 sum_k rho_k`` over Geyer's
  initial positive sequence (the data choose the window); the effective
  sample count ``n_eff = n / tau``; the lag window of the standard errors
  ``lags = ceil(lag_factor tau)`` (``lag_factor`` 3), less than the longest run.
* Standard errors (:func:`colour_covariance`; ``covariance`` 'morelli').
  Morelli & Klein's colored-residual covariance (Aircraft System
  Identification, ch. 5) ``(X^T X)^-1 X^T R X (X^T X)^-1 n / (n - p)``, with
  ``R`` the residual autocovariance within runs, Bartlett-tapered over the lag
  window.  It is each term's ``se`` (and the intercept's), ``partial_f`` is
  ``(value / se)^2``, and Eq. (39)'s error stays beside it as ``se_nominal``.
  With white residuals the two agree (the window shrinks to a few lags).
  ``covariance='hac'`` gives the Newey-West form (:func:`hac_covariance`,
  robust also to a colour that changes with the regressors, noisier).

Structure selection (``selection``; :data:`SELECTIONS`).  The linear alpha and
beta terms are forced in (paper); the other candidates enter and leave by
forward-backward steps, one term a step, under one of five rules:

* 'nominal': the term with the largest partial F
  ``(RSS_without - RSS_with) / s^2`` enters if F > ``f_enter`` (20), the
  weakest leaves if F < ``f_remove`` (15): Eq. (39)'s independence, with
  thresholds set on our own simulator to allow for the colour there.
* 'effective': the same F with each term's effective sample
  count, ``theta^2 / (s^2 a^T P a)`` instead of ``theta^2 / (s^2 a^T a)``
  (``a`` the term's row of (X^T X)^-1 X^T, ``P`` the tapered residual
  autocorrelation within runs, so ``a^T a / a^T P a`` is n_eff / n for that
  term), against the F(1, n_eff - p) quantile at ``1 - alpha_enter / m``
  (``alpha_enter`` 5 %, m the candidates out of the model: Bonferroni, so
  that a step admits a term where none belongs with probability at most
  5 %, not up to 1 - 0.95^m), and a term leaves below the quantile at
  ``1 - alpha_remove / m`` (10 %).  ``P`` and n_eff come first from the
  residuals of the richest model the sample count allows (the candidates
  that lower the RSS most, in turn: a residual that still holds a missing
  term's smooth structure would pass for strongly coloured noise and hide
  pairs of terms that only explain the data together, as p_hat and da in
  Cl), then from those of the selected model, until the selection repeats.
* 'robust' (the default): 'effective' with each term's variance also weighted by the
  residuals' squares, ``sum_t a_t^2 d_t`` for ``a^T a`` (``d = e^2 /
  mean(e^2)`` of the same residuals; White's heteroscedastic form times the
  colour's inflation): a lack of fit that grows with a regressor (a cubic
  roll damping left to a linear term, a stall) no longer makes a product
  term with that regressor look significant.
* 'pse': Morelli's predicted squared error ``PSE = RSS / n + sigma_max^2 p /
  n_eff`` (Morelli & Klein, ch. 5; ``sigma_max^2`` the variance of y about
  its mean), the white-noise ``p / n`` penalty made ``p / n_eff``: a term
  enters while it lowers the PSE.
* 'cv': a term enters while it lowers the sum of squared errors predicting
  each maneuver's samples from a fit to the others (leave one maneuver out);
  with fewer than two maneuvers that can be left out the fit falls back to
  'effective' and its message says so.

Why 'effective', and when 'robust'.  On a synthetic subspace of four long
maneuvers (600-900 samples at 25 Hz, smooth random regressors, AR(1)
residuals with rho 0.95, tau about 36; four true terms among 18 candidates;
50 seeds, ``tests/ebm/test_regression.py``): 'nominal' enters 3.2 spurious
terms a fit (every seed), 'cv' 3.7 (the best of 18 candidates lowers a noisy
cross-validation error by chance), 'effective' 0.08 (4 seeds of 50) and
keeps every true term, 'robust' 0.18 (8 seeds) and keeps them, 'pse' none
but misses 5 of the 200 true ones (its penalty asks a term to explain
1 / n_eff of y's whole variance, however well it is determined).  The corrected 95 % intervals of the true terms
cover 0.92, the nominal ones 0.34.  On the default synthetic campaign
(``tests/ebm/test_pipeline.py``; tau 1-24 samples, median 2, so the rules
differ less) 'effective' passes every check and 'nominal' too; 'robust'
selects Cl_da in 7 subspaces instead of 10 (where p_hat and da explain Cl
only together, the weighting makes each alone fall short), 'pse' misses CD
by more than 10 % in one subspace, 'cv' Cm in one.  On the JSBSim campaign
of ``benchmarks/jsbsim_accuracy.py`` (an independent truth, nothing set on
it), derivatives within 30 % at the subspace centres: 'nominal' 89 of 126,
'effective' 88, 'robust' 95, 'pse' 104, 'cv' 55; static CL / Cm / CD within
their tolerances 18 / 18 / 22 of 23, 18 / 20 / 22, 18 / 19 / 21,
20 / 17 / 20, 20 / 20 / 22; the held-out stall's q Theil U 0.137, 0.117,
0.115, 0.152, 0.135.  On the DLR ATTAS recordings (``benchmarks/
attas_accuracy.py``, the six linear-range maneuvers with Elv2 held out;
one subspace holds 2,878 samples of five maneuvers with residual tau 8-190
samples), the cruise derivatives within 25 % of the book's output-error
estimates: 'nominal' 4, 'effective' 5, 'robust' 5, 'pse' 4, 'cv' 4 of 9,
Elv2 flown with q Theil U 0.28, 0.30, 0.29, 0.33, 0.28: pooled, every rule
takes the maneuvers' trim differences for slopes (Cm_q + Cm_alphadot -8.6
to -12.8 against the book's -25.4), which maneuver offsets (below) remove.
These numbers are without the primary terms' own test (below).

Primary terms (``primary_uncorrected``, default True).  Each moment
coefficient has a damping and a primary control term that physics names
before any search (:data:`PRIMARY_TERMS`: p_hat and da in Cl, q_hat and de
in Cm, r_hat and dr in Cn).  The Bonferroni factor of 'effective' and
'robust' guards against the best of many candidates passing by chance; a
term named in advance is one test, so these are tested at ``alpha_enter``
and ``alpha_remove`` on their own (the candidate that enters is the one
whose F stands highest over its own threshold).  Where a fit that holds
one of them that way lacks fit (``max_lack_of_fit``: the coefficient is not
the local linear function whose slopes physics names, as Cl through the
stall), the search runs again with every term tested alike, and the
fit's message says so.  Without this, a subspace of a few hundred samples
from a few maneuvers (n_eff 20-60) fits roll damping or the rudder's yaw
moment as zero; on JSBSim (derivatives within 30 %): 'effective' 88 ->
98 of 126, 'robust' 95 -> 105, static Cm 20 -> 21 and 20 -> 20 of 23,
the held-out stall unchanged (q Theil U 0.117, 0.115); on the default
campaign every check still passes, with more subspaces holding each
derivative and as many or more of them right (Cl_da 10 -> 14, Cn_dr 32
-> 36 within 2 SE + 20 % of the truth); on ATTAS the cruise derivatives
do not move (with maneuver offsets, 'robust': 7 of 9, Elv2 q Theil U
0.193, a_z R^2 0.813).  Without the lack-of-fit guard the default
campaign's held-out stall lost a_z R^2 0.92 -> 0.52 (wrong-signed Cl_da
and positive Cl_p in the post-stall subspaces).

'robust' is the default: of the rules, it is the one that holds on both
independent truths, JSBSim (105 of 126 derivatives within 30 % with the
primary terms, 'effective' 98) and ATTAS with maneuver offsets (Elv2 q
Theil U 0.19 and a_z R^2 0.81, where 'effective' flies it with 0.55 and
-0.73), and it passes every check of the default campaign.  It enters a
few more spurious terms than 'effective' in the synthetic truth (0.18 a
fit against 0.08) and, where p_hat and da explain Cl only together,
selects each less often alone.  'pse' for a model to fly.

Maneuver offsets (``maneuver_offsets``, default False).  The pooled fit of
Eq. (37) takes every sample of a subspace to follow one function of the
regressors.  Maneuvers flown on different days, at different trims
(stabiliser, thrust, fuel, a flap), do not: each sits on its own level of the
coefficient, and where those levels follow the trim alpha or elevator of
the maneuvers, the pooled slopes take them for derivatives.  With
``maneuver_offsets`` every maneuver of the subspace gets an intercept of
its own: the columns and the coefficient are taken about their mean within
each maneuver (:class:`_Within`), the slopes come from the variation within
each maneuver only (exactly the least squares fit with one dummy column per
maneuver; the tests hold it to statsmodels'), every test and ``s^2`` take
the offsets' m - 1 degrees of freedom off, ``theta_0`` is the mean over the
subspace's samples, and the fit's message gives the offsets' RMS and
largest value.  On ATTAS the offsets bring 7 of the 9 cruise derivatives
within 25 % of the book with 'nominal', 'effective', 'robust' and 'pse'
(Cm_q + Cm_alphadot -20.3 to -21.2, Cm_de -1.26 to -1.30 against -1.50),
and Elv2's q Theil U to 0.19 ('nominal', 'robust'); on the default
campaign and on JSBSim, whose maneuvers start from one trim with the
regressors describing every difference, they cost information (the slopes
of a subspace a stall crosses briefly rest on few samples within each
maneuver): JSBSim derivatives within 30 % 88 -> 86 ('effective'), 95 -> 93
('robust'), the held-out stall's q Theil U 0.115 -> 0.24.  So they are the
user's choice, from what is known of the campaign, not a default.  Two
tests to choose them from the data were tried and rejected: a chi-square of
the pooled residuals' maneuver means (colour corrected) and Hausman's test of
the within against the pooled slopes (with the colour-corrected covariance
of their difference) both call for offsets in 90-113 fits of the default
campaign, which has none: within a subspace the local polynomial's misfit
differs between maneuvers too, and neither test can tell it from an offset.

What 'effective' does not correct: a residual variance that changes with the
regressors (that is 'robust'), and, as every forward search, terms that
only explain the data together (p_hat and da of Cl in a steady roll) enter
only where one of them does alone (entering pairs as well was tried: it
fits more of them but misses CD at the centre of a 50-sample subspace of
the default campaign).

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

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy import linalg, special
from scipy.linalg import lapack

from .coefficients import LATERAL_ODD

__all__ = ["Term", "TermFit", "Fit", "RegressionConfig", "RegressionError", "stepwise", "ols", "design",
           "DEFAULT_CANDIDATES", "SELECTIONS", "sample_runs", "residual_autocorrelation", "correlation_time",
           "ResidualColour", "residual_colour", "colour_covariance", "hac_covariance", "COVARIANCES"]

#: Candidate terms by default: variables and products (``*``) of variables; controls are added per aircraft.
DEFAULT_CANDIDATES: tuple[str, ...] = (
    "p_hat", "q_hat", "r_hat", "alpha_dot_hat",
    "alpha*alpha", "beta*beta", "alpha*beta", "alpha*q_hat", "alpha*p_hat", "alpha*r_hat", "beta*p_hat", "beta*r_hat",
)
FORCED: tuple[str, ...] = ("alpha", "beta")
#: Each moment coefficient's damping and primary control term, which physics names before any search: under
#: 'effective' and 'robust' (``primary_uncorrected``) each is tested at ``alpha_enter`` on its own, not
#: Bonferroni-corrected over the candidates (module docstring, "Primary terms").
PRIMARY_TERMS: dict[str, tuple[str, ...]] = {"Cl": ("p_hat", "da"), "Cm": ("q_hat", "de"), "Cn": ("r_hat", "dr")}

#: The structure-selection rules (module docstring, "Structure selection"), each with what decides it.
SELECTIONS: dict[str, str] = {
    "nominal": "partial F against fixed thresholds f_enter / f_remove, samples taken as independent",
    "effective": "partial F with each term's effective sample count (the residuals' autocorrelation within runs) "
                 "against the F(1, n_eff - p) quantile at alpha_enter / alpha_remove (Bonferroni over the candidates "
                 "of a step)",
    "robust": "'effective' with each term's variance weighted by the squared residuals as well (robust to a lack "
              "of fit that grows with a regressor)",
    "pse": "Morelli's predicted squared error MSE + sigma_max^2 p / n_eff, minimised",
    "cv": "leave-one-maneuver-out prediction error, minimised ('effective' where fewer than two maneuvers)",
}


#: The colour-corrected covariance estimators (module docstring, "Standard errors").
COVARIANCES: dict[str, str] = {
    "morelli": "(X^T X)^-1 X^T R_e X (X^T X)^-1, R_e the residuals' autocovariance within runs, Bartlett-tapered",
    "hac": "Newey-West: (X^T X)^-1 S (X^T X)^-1, S the Bartlett-weighted autocovariance of x e within runs",
}


class RegressionError(ValueError):
    """A regression setting that cannot be used (names the setting)."""


@dataclass(frozen=True)
class RegressionConfig:
    """Stepwise-regression settings (module docstring for the defaults).

    ``selection`` names the structure-selection rule (:data:`SELECTIONS`); ``f_enter`` and ``f_remove``
    are the thresholds of the 'nominal' rule only; ``alpha_enter`` and ``alpha_remove`` the significance
    levels of the 'effective' and 'robust' rules (and of 'cv' where it falls back to 'effective'), and
    ``primary_uncorrected`` whether they test each coefficient's :data:`PRIMARY_TERMS` on their own (module
    docstring, "Primary terms"; default True); ``lag_factor`` sets the
    Bartlett lag window of the colour correction to that many residual correlation times, and
    ``covariance`` names its estimator (:data:`COVARIANCES`; every rule's standard errors);
    ``maneuver_offsets`` gives every maneuver of a subspace an offset of its own (module docstring,
    "Maneuver offsets"; default False, the paper's pooled fit).
    """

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
    selection: str = "robust"
    alpha_enter: float = 0.05
    alpha_remove: float = 0.10
    lag_factor: float = 3.0
    covariance: str = "morelli"
    maneuver_offsets: bool = False
    primary_uncorrected: bool = True

    def __post_init__(self):
        if self.selection not in SELECTIONS:
            raise RegressionError(f"selection = {self.selection!r}: expected one of {', '.join(SELECTIONS)}")
        if not 0.0 < self.alpha_enter <= self.alpha_remove < 1.0:
            raise RegressionError(f"alpha_enter = {self.alpha_enter:g}, alpha_remove = {self.alpha_remove:g}: need "
                                  f"0 < alpha_enter <= alpha_remove < 1 (else the stepwise search can cycle)")
        if self.covariance not in COVARIANCES:
            raise RegressionError(f"covariance = {self.covariance!r}: expected one of {', '.join(COVARIANCES)}")
        if not (math.isfinite(self.lag_factor) and self.lag_factor > 0):
            raise RegressionError(f"lag_factor = {self.lag_factor:g}: must be a positive number")
        if not isinstance(self.maneuver_offsets, bool):
            raise RegressionError(f"maneuver_offsets = {self.maneuver_offsets!r}: expected true or false")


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
    """One fitted term: value, standard error and partial F (value^2 / se^2).

    ``se`` is colour corrected (module docstring, "Standard errors": the residuals' autocorrelation within
    each maneuver's runs of samples); ``se_nominal`` is Eq. (39)'s, which takes the samples as
    independent; ``partial_f`` is from ``se``.
    """

    term: Term
    value: float
    se: float
    partial_f: float
    se_nominal: float = float("nan")


@dataclass(frozen=True)
class Fit:
    """A coefficient's fit in one subspace.

    ``status`` is 'fitted', 'too few samples', 'ill-conditioned' or 'poorly excited' (then no terms).
    ``intercept`` is the mean coefficient; ``terms`` the selected terms;
    ``r2``, ``s2`` (Eq. 40), ``condition`` (of the column-scaled design), ``n`` samples.
    ``intercept_se`` is colour corrected, ``intercept_se_nominal`` Eq. (39)'s.  ``selection`` is the rule
    that chose the terms (:data:`SELECTIONS`; 'effective' where 'cv' had fewer than two maneuvers, said in
    ``message``); ``runs`` the time-contiguous runs of samples, ``tau`` the residuals' integrated
    correlation time [samples], ``n_eff`` = n / tau the effective sample count and ``lags`` the Bartlett
    lag window [samples] of the standard errors (module docstring, "Standard errors").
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
    intercept_se_nominal: float = float("nan")
    selection: str = ""
    runs: int = 0
    tau: float = float("nan")
    n_eff: float = float("nan")
    lags: int = 0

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


def design(terms, data, within=None) -> np.ndarray:
    """The design matrix (n, 1 + len(terms)): an intercept column, then each term's values (within each
    maneuver, about its mean, where ``within`` gives maneuver offsets)."""
    n = len(data["alpha"])
    cols = [t(data) for t in terms]
    if within is not None:
        cols = [within(c) for c in cols]
    return np.column_stack([np.ones(n)] + cols)


def _scaled_condition(X: np.ndarray) -> float:
    norms = np.linalg.norm(X, axis=0)
    if np.any(norms == 0):
        return float("inf")
    return float(np.linalg.cond(X / norms))


def ols(X: np.ndarray, y: np.ndarray, extra: int = 0) -> OLSResult:
    """Eqs. (38)-(41) by QR: parameters, standard errors ``sqrt(diag(s^2 (X^T X)^-1))``, s^2, RSS, R^2;
    ``extra`` parameters fitted outside X (maneuver offsets taken out of X and y) come off the degrees of
    freedom."""
    n, p = X.shape
    Q, R = linalg.qr(X, mode="economic")
    theta = linalg.solve_triangular(R, Q.T @ y)  # Eq. (38) without forming X^T X
    resid = y - X @ theta
    rss = float(resid @ resid)
    dof = n - p - extra
    s2 = rss / dof if dof > 0 else float("nan")  # Eq. (40)
    Rinv = linalg.solve_triangular(R, np.eye(p))
    cov = s2 * (Rinv @ Rinv.T)  # Eq. (39): (X^T X)^-1 = R^-1 R^-T
    tss = float(np.sum((y - y.mean()) ** 2))
    return OLSResult(theta, np.sqrt(np.diag(cov)), s2, rss, 1.0 - rss / tss if tss > 0 else float("nan"),
                     _scaled_condition(X))


# ---------------------------------------------------------------------------
# the colour of the residuals: runs of samples, autocorrelation, correlation time, covariance


def sample_runs(n: int, t=None, maneuver=None, gap: float = 1.5) -> np.ndarray:
    """The time-contiguous runs of a subspace's samples: start and end (exclusive) indices, shape (k, 2).

    A run ends where the maneuver label changes, or where ``t`` [s] does not advance by a regular step:
    a step <= 0, or above ``gap`` times the median positive step of that maneuver's samples (a maneuver's
    samples leave the subspace and come back).  Without ``t`` nothing says which samples are neighbours in
    time: every sample is a run of its own (the samples are taken as independent).
    """
    if n <= 0:
        return np.zeros((0, 2), int)
    labels = np.zeros(n, int) if maneuver is None else np.asarray(maneuver)
    if labels.shape != (n,):
        raise RegressionError(f"maneuver labels: expected shape ({n},), got {labels.shape}")
    same = labels[1:] == labels[:-1]
    if t is None:
        breaks = np.ones(n - 1, bool)
    else:
        t = np.asarray(t, dtype=float)
        if t.shape != (n,):
            raise RegressionError(f"t: expected shape ({n},), got {t.shape}")
        breaks = ~same
        dt = np.diff(t)
        for lab in np.unique(labels[:-1][same]):
            steps = same & (labels[:-1] == lab)
            positive = dt[steps & (dt > 0)]
            step = float(np.median(positive)) if positive.size else 0.0
            breaks |= steps & ((dt <= 0) | (dt > gap * step))
    edges = np.concatenate([[0], np.flatnonzero(breaks) + 1, [n]])
    return np.column_stack([edges[:-1], edges[1:]])


def _spread(runs: np.ndarray, gap: int) -> tuple[np.ndarray, int]:
    """Where each sample goes when the runs are laid end to end with ``gap`` zeros after each: indices (n,)
    and the length of that layout.  A convolution or correlation of the layout reaching no further than
    ``gap`` samples never mixes two runs."""
    lengths = runs[:, 1] - runs[:, 0]
    where = np.arange(int(lengths.sum())) + gap * np.repeat(np.arange(len(runs)), lengths)
    return where, int(lengths.sum()) + gap * len(runs)


def _autocovariances(E: np.ndarray, runs: np.ndarray, K: int) -> np.ndarray:
    """``sum_runs sum_t E_t E_t+k / n`` per column of E (n, m), k = 0..K: (K + 1, m); pairs within a run only."""
    where, size = _spread(runs, K)
    nfft = sfft.next_fast_len(size + K, real=True)
    padded = np.zeros((nfft, E.shape[1]))
    padded[where] = E
    f = sfft.rfft(padded, axis=0)
    return sfft.irfft(f.real ** 2 + f.imag ** 2, nfft, axis=0)[:K + 1] / E.shape[0]


def residual_autocorrelation(e: np.ndarray, runs: np.ndarray, max_lag: int | None = None) -> np.ndarray:
    """The residuals' autocorrelation rho_k, k = 0..K, pooled over the runs (pairs within a run only).

    ``rho_k = sum_runs sum_t e_t e_{t+k} / sum e^2`` (the biased estimator, positive semi-definite); K is
    the longest run's length less one, or ``max_lag`` if smaller.  ``rho`` is (1, 0, ...) where ``e`` is zero.
    """
    e = np.asarray(e, dtype=float)
    K = int(np.max(runs[:, 1] - runs[:, 0])) - 1
    K = K if max_lag is None else min(max_lag, K)
    acov = _autocovariances(e[:, None], runs, K)[:, 0]
    if not acov[0] > 0:
        out = np.zeros(K + 1)
        out[0] = 1.0
        return out
    return acov / acov[0]


def correlation_time(rho: np.ndarray) -> float:
    """The integrated correlation time ``tau = 1 + 2 sum_k rho_k`` [samples], at least 1.

    The sum runs over Geyer's initial positive sequence (Geyer 1992, "Practical Markov chain Monte
    Carlo"): the pair sums ``rho_2m + rho_2m+1`` up to the first that is not positive, made monotone
    non-increasing.  This is the lag window of ``n_eff = n / tau``, chosen by the data.
    """
    return _initial_positive(rho)[0]


def _initial_positive(rho: np.ndarray) -> tuple[float, bool]:
    """:func:`correlation_time` and whether the positive sequence ended within ``rho``."""
    K = rho.size // 2
    if K == 0:
        return 1.0, rho.size <= 1
    pairs = rho[0:2 * K:2] + rho[1:2 * K:2]
    ended = not np.all(pairs > 0)
    stop = int(np.argmin(pairs > 0)) if ended else K
    g = np.minimum.accumulate(pairs[:stop])
    return float(max(-1.0 + 2.0 * g.sum(), 1.0)), ended


@dataclass(frozen=True)
class ResidualColour:
    """The colour of a fit's residuals: correlation time ``tau`` [samples], ``n_eff`` = n / tau, the
    Bartlett lag window ``lags`` [samples] of the standard errors, and the ``runs`` (k, 2)."""

    tau: float
    n_eff: float
    lags: int
    runs: np.ndarray


def residual_colour(e: np.ndarray, runs: np.ndarray, lag_factor: float) -> ResidualColour:
    """:func:`correlation_time` of the residuals ``e`` within ``runs`` and the lag window
    ``ceil(lag_factor * tau)``, at most the longest run's length less one (module docstring)."""
    longest = int(np.max(runs[:, 1] - runs[:, 0]))
    K = min(63, longest - 1)
    while True:  # lags enough to see the positive sequence end (the FFTs grow with the lags)
        tau, ended = _initial_positive(residual_autocorrelation(e, runs, K))
        if ended or K >= longest - 1:
            break
        K = min(4 * K + 3, longest - 1)
    lags = int(min(math.ceil(lag_factor * tau), longest - 1))
    return ResidualColour(tau, e.size / tau, max(lags, 0), runs)


def _bartlett(U: np.ndarray, runs: np.ndarray, lags: int) -> np.ndarray:
    """``W U`` with ``W_st = 1 - |s - t| / (lags + 1)`` for samples s, t of the same run within ``lags`` of
    each other, else 0: the Bartlett kernel as two moving sums of ``lags + 1`` samples (cumulative sums),
    O(n) per column.  ``U`` (n, m)."""
    if lags == 0:
        return U.copy()
    out = np.empty_like(U)
    w = lags + 1
    zero = np.zeros((1, U.shape[1]))
    for a, b in runs:
        nr = b - a
        c = np.concatenate([zero, np.cumsum(U[a:b], axis=0)])
        j = np.arange(nr + lags)
        v = c[np.minimum(j + 1, nr)] - c[np.maximum(j - lags, 0)]  # v_j = sum of u over s = j-lags..j
        cv = np.concatenate([zero, np.cumsum(v, axis=0)])
        out[a:b] = (cv[lags + 1:lags + 1 + nr] - cv[:nr]) / w  # sum of v over j = t..t+lags
    return out


def _toeplitz(U: np.ndarray, runs: np.ndarray, kernels: np.ndarray) -> np.ndarray:
    """``T_j U_j`` for every column j of ``U`` (n, m), ``(T_j)_st = kernels[|s - t|, j]`` for samples s, t of
    the same run within K = ``kernels.shape[0] - 1`` of each other, else 0: FFT convolutions over the runs
    laid end to end with K zeros between them.  ``kernels`` (K + 1, m) or (K + 1, 1) for one for all."""
    K = kernels.shape[0] - 1
    if K == 0:
        return U * kernels[0]
    where, size = _spread(runs, K)
    nfft = sfft.next_fast_len(size + 2 * K, real=True)
    padded = np.zeros((nfft, U.shape[1]))
    padded[where] = U
    full = np.zeros((nfft, kernels.shape[1]))  # the symmetric kernel, lag 0 at index 0 (circular)
    full[:K + 1] = kernels
    full[nfft - K:] = kernels[:0:-1]
    out = sfft.irfft(sfft.rfft(padded, axis=0) * sfft.rfft(full, axis=0), nfft, axis=0)
    return out[where]


def _colour_kernel(E: np.ndarray, runs: np.ndarray, lags: int) -> np.ndarray:
    """The tapered residual autocovariance ``w_k R_e(k)``, k = 0..lags, per column of the residuals E (n, m):
    ``R_e(k) = sum_runs sum_t e_t e_t+k / n`` (Morelli & Klein's estimate, pairs within a run only) times
    the Bartlett weight ``w_k = 1 - k / (lags + 1)`` (so the covariance stays positive semi-definite)."""
    lags = min(lags, int(np.max(runs[:, 1] - runs[:, 0])) - 1)
    return _autocovariances(E, runs, lags) * (1.0 - np.arange(lags + 1) / (lags + 1))[:, None]


def _variances(A: np.ndarray, E: np.ndarray, runs: np.ndarray, lags: int, method: str) -> np.ndarray:
    """``sum_s,t A_s Omega_st A_t`` per column of ``A`` (n, m): the variance of each column's linear
    statistic ``A^T y`` under the residual covariance ``Omega`` of ``method`` (:data:`COVARIANCES`) made
    from the residuals E, (n,) for all columns or (n, m) one per column."""
    E = E[:, None] if E.ndim == 1 else E
    if method == "hac":
        U = A * E
        return np.einsum("ij,ij->j", U, _bartlett(U, runs, lags))
    return np.einsum("ij,ij->j", A, _toeplitz(A, runs, _colour_kernel(E, runs, lags)))


def _sandwich(X: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``(X^T X)^-1 M (X^T X)^-1 n / (n - p)``, symmetric, (X^T X)^-1 from the QR factor of X."""
    n, p = X.shape
    _, R = linalg.qr(X, mode="economic")
    Rinv = linalg.solve_triangular(R, np.eye(p))
    bread = Rinv @ Rinv.T
    cov = bread @ (0.5 * (M + M.T)) @ bread * (n / (n - p) if n > p else float("nan"))
    return 0.5 * (cov + cov.T)


def colour_covariance(X: np.ndarray, e: np.ndarray, runs: np.ndarray, lags: int) -> np.ndarray:
    """The colour-corrected parameter covariance of least squares on ``X`` (n, p) with residuals ``e`` (n,),
    Morelli & Klein's form (Aircraft System Identification, ch. 5, colored residuals)::

        cov = (X^T X)^-1 X^T R X (X^T X)^-1 n / (n - p),   R_st = w_|s-t| R_e(|s-t|)

    for samples s, t of the same run (else 0), ``R_e(k) = sum e_t e_t+k / n`` over the pairs within runs
    and the Bartlett taper ``w_k = 1 - k / (lags + 1)``, k <= lags.  With white residuals and ``lags`` 0
    it is Eq. (39)'s ``s^2 (X^T X)^-1``.  For an intercept alone it equals statsmodels' HAC panel form
    with the weights ``w_k * pairs(k) / n`` (the tests hold it there).
    """
    n, _ = X.shape
    if e.shape != (n,):
        raise RegressionError(f"residuals: expected shape ({n},), got {e.shape}")
    return _sandwich(X, X.T @ _toeplitz(X, runs, _colour_kernel(e[:, None], runs, lags)))


def hac_covariance(X: np.ndarray, e: np.ndarray, runs: np.ndarray, lags: int) -> np.ndarray:
    """The Newey-West form of the colour-corrected covariance (Bartlett kernel, lag window ``lags``,
    within each run), with the small-sample factor n / (n - p)::

        cov = (X^T X)^-1 S (X^T X)^-1 n / (n - p),   S = sum_s,t x_s e_s w_|s-t| e_t x_t^T

    Robust also to residuals whose variance or colour changes with the regressors, at the price of more
    sampling noise than :func:`colour_covariance`.  Equal to statsmodels'
    ``OLS(y, X).fit(cov_type='hac-panel', cov_kwds={'groups': run, 'maxlags': lags})``.
    """
    n, _ = X.shape
    if e.shape != (n,):
        raise RegressionError(f"residuals: expected shape ({n},), got {e.shape}")
    U = X * e[:, None]
    return _sandwich(X, U.T @ _bartlett(U, runs, lags))


_COVARIANCE = {"morelli": colour_covariance, "hac": hac_covariance}


# ---------------------------------------------------------------------------
# stepwise regression


def stepwise(subspace: str, coefficient: str, data, config: RegressionConfig = RegressionConfig(),
             controls: tuple[str, ...] = (), maneuver=None) -> Fit:
    """Forward-backward stepwise regression of ``data[coefficient]`` in one subspace (module docstring).

    ``maneuver`` (n,) names each sample's maneuver (:attr:`ebm.subspaces.SubspaceSamples.maneuver`); with
    ``data['t']`` it gives the runs of samples within which the residuals' colour is estimated, and the
    folds of the 'cv' rule.  Without it the runs follow ``t`` alone and 'cv' falls back to 'effective';
    without ``t`` the samples are taken as independent (:func:`sample_runs`).
    """
    y = np.asarray(data[coefficient], dtype=float)
    n = y.size
    if maneuver is not None and np.shape(maneuver) != (n,):
        raise RegressionError(f"maneuver labels: expected shape ({n},), got {np.shape(maneuver)}")
    if n < config.min_samples:
        return Fit(coefficient, subspace, "too few samples", n,
                   message=f"{n} samples, at least {config.min_samples} needed")
    quiet = _unexcited(data, config)
    if quiet and len(quiet) == len(config.forced):
        return Fit(coefficient, subspace, "poorly excited", n,
                   message=f"{_excitation_report(quiet, config)}: too little excitation in the subspace to identify "
                           f"any derivative; fly a maneuver that moves {' and '.join(quiet)} here")
    data, screened, keep = _screen(data, coefficient, quiet, config)
    if keep is not None and maneuver is not None:
        maneuver = np.asarray(maneuver)[keep]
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
    runs = sample_runs(n, data.get("t") if hasattr(data, "get") else None, maneuver)
    notes = [screened] if screened else []

    sigma = data.get(f"sigma_{coefficient}") if hasattr(data, "get") else None
    sigma_rms = float(np.sqrt(np.mean(np.square(np.asarray(sigma, dtype=float))))) if sigma is not None else float("nan")

    def lack_of(res) -> float:
        """The fit's residual s over the RMS of the estimation's sigma of the coefficient (NaN without it)."""
        return float(np.sqrt(res.s2) / sigma_rms) if sigma_rms > 0 and np.isfinite(sigma_rms) else float("nan")

    def select(within, primary=()):
        """The selected terms, their design, OLS and the rule used, with maneuver offsets (``within``) or not,
        the ``primary`` terms tested on their own (:data:`PRIMARY_TERMS`)."""
        y_fit = y if within is None else within(y) + float(np.mean(y))
        extra = 0 if within is None else within.groups - 1
        search = _Search(forced, pool, data, y_fit, runs, config, within, extra, primary)
        rule, said = config.selection, []
        folds = None
        if rule == "cv":
            folds = search.folds(maneuver)
            if folds is None:
                rule = "effective"
                said.append("selection 'cv' needs samples from at least two maneuvers (each fitting the forced "
                            "terms without the other): selected by 'effective' instead")
        model = {"nominal": search.nominal, "effective": search.effective, "robust": lambda: search.effective(True),
                 "pse": search.pse, "cv": lambda: search.cv(folds)}[rule]()
        X = design(model, data, within)
        return model, X, ols(X, y_fit, extra), y_fit, extra, rule, said

    within = (_Within(maneuver) if config.maneuver_offsets and maneuver is not None
              and len(set(np.asarray(maneuver).tolist())) >= 2 else None)
    primary = PRIMARY_TERMS.get(coefficient, ()) if config.primary_uncorrected else ()
    model, X, res, y_fit, extra, rule, said = select(within, primary)
    if any(t.name in primary for t in model) and lack_of(res) > config.max_lack_of_fit:
        # a lack of fit: the coefficient is not the local linear function whose slopes physics names here
        plain = select(within)
        if {t.name for t in plain[0]} != {t.name for t in model}:
            model, X, res, y_fit, extra, rule, said = plain
            said = said + [f"with {', '.join(primary)} tested on their own the fit lacked fit "
                           f"(limit {config.max_lack_of_fit:g}): every term tested alike"]
    notes.extend(said)
    colour = residual_colour(y_fit - X @ res.params, runs, config.lag_factor)
    dof_factor = np.sqrt((n - X.shape[1]) / (n - X.shape[1] - extra)) if n - X.shape[1] - extra > 0 else np.inf
    se = dof_factor * np.sqrt(np.diag(_COVARIANCE[config.covariance](X, y_fit - X @ res.params, runs, colour.lags)))
    if within is not None:
        off = within.means(y - X @ res.params)  # the terms' residual still holds each maneuver's offset
        notes.append(f"{within.groups} maneuvers, each with an offset of its own (a trim, configuration or thrust "
                     f"difference the terms do not describe): RMS {float(np.sqrt(np.mean(off ** 2))):.3g}, largest "
                     f"{float(np.max(np.abs(off))):.3g}; the derivatives come from the variation within each maneuver")
    terms = tuple(
        TermFit(t, float(res.params[k + 1]), float(se[k + 1]),
                float((res.params[k + 1] / se[k + 1]) ** 2) if se[k + 1] > 0 else float("inf"), float(res.bse[k + 1]))
        for k, t in enumerate(model)
    )
    if quiet:
        notes.append(f"{_excitation_report(quiet, config)}: {' and '.join(quiet)} left out of this fit, "
                     f"with every term containing {'them' if len(quiet) > 1 else 'it'}")
    lack = lack_of(res)
    if lack > config.max_lack_of_fit:  # False for NaN
        notes.append(f"lack of fit: residual s = {np.sqrt(res.s2):.3g} is {lack:.1f} x the estimation sigma "
                     f"{sigma_rms:.3g} (limit {config.max_lack_of_fit:g}); the coefficient varies within the "
                     f"subspace more than the selected terms describe, so its derivatives here are averages "
                     f"over the samples, not local slopes")
    return Fit(coefficient, subspace, "fitted", n, float(res.params[0]), float(se[0]), terms,
               res.r2, res.s2, res.condition, "; ".join(notes), lack, config.max_lack_of_fit, float(res.bse[0]),
               rule, len(runs), colour.tau, colour.n_eff, colour.lags)


def _f_quantile(q: float, dof: float) -> float:
    """The q quantile of F(1, dof); infinite where dof < 1 (no evidence can be enough)."""
    return float(special.fdtri(1.0, dof, q)) if dof >= 1 else float("inf")


class _Within:
    """The within-maneuver transformation of a subspace's columns: each minus its mean over the samples of
    its maneuver (``groups`` maneuvers)."""

    def __init__(self, labels):
        self.index = np.unique(np.asarray(labels), return_inverse=True)[1]
        self.groups = int(self.index.max()) + 1
        self.count = np.bincount(self.index, minlength=self.groups).astype(float)

    def __call__(self, col: np.ndarray) -> np.ndarray:
        col = np.asarray(col, dtype=float)
        if col.ndim == 1:
            return col - (np.bincount(self.index, col, self.groups) / self.count)[self.index]
        return np.column_stack([self(c) for c in col.T]) if col.shape[1] else col

    def means(self, col: np.ndarray) -> np.ndarray:
        """The mean of ``col`` over each maneuver's samples, shape (groups,)."""
        return np.bincount(self.index, np.asarray(col, dtype=float), self.groups) / self.count


class _Search:
    """The structure search of one fit, on the Gram matrix of all columns (intercept, forced, candidates;
    scaled to unit norm): a subset's RSS and condition number cost a small Cholesky factorisation, not a
    refit.  One method per rule of :data:`SELECTIONS`, each returning the selected terms.  With maneuver
    offsets (``within``) the columns are the within-maneuver ones and ``extra`` the offsets' degrees of
    freedom, which every test takes off."""

    def __init__(self, forced, pool, data, y, runs, config: RegressionConfig, within=None, extra: int = 0,
                 primary: tuple[str, ...] = ()):
        self.forced, self.pool, self.y, self.runs, self.config = list(forced), list(pool), y, runs, config
        self.primary = {id(t) for t in self.pool if t.name in primary}  # tested without the Bonferroni factor
        self.n = y.size - extra  # the samples' degrees of freedom left after the offsets
        self.extra = extra
        everything = self.forced + self.pool
        A = design(everything, data, within)
        self.As = A / np.linalg.norm(A, axis=0)
        self.G = self.As.T @ self.As
        self.b = self.As.T @ y
        self.yy = float(y @ y)
        self.col = {id(t): k + 1 for k, t in enumerate(everything)}
        self._rss: dict[tuple[int, ...], tuple] = {}

    def idx(self, terms) -> list[int]:
        return [0] + [self.col[id(t)] for t in terms]

    def rss(self, terms):
        """(RSS, condition number) of the fit on ``terms``; RSS None where the condition is above the limit
        (kept: the searches ask for the same subsets again)."""
        idx = self.idx(terms)
        key = tuple(idx)
        if key in self._rss:
            return self._rss[key]
        self._rss[key] = got = self._solve(idx, terms)
        return got

    def _solve(self, idx, terms):
        Gs = self.G[np.ix_(idx, idx)]
        ev = np.linalg.eigvalsh(Gs)
        c = float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")
        if c > self.config.max_condition:
            return None, c
        # LAPACK's positive-definite solve, as linalg.solve(assume_a="pos") does, without its checks: this
        # runs tens of thousands of times per model (bitwise the same result, 20x less overhead)
        _, beta, info = lapack.dposv(Gs, self.b[idx], lower=False)
        if info != 0:
            raise np.linalg.LinAlgError(f"the Gram matrix of {', '.join(t.name for t in terms)} is not positive definite")
        return max(self.yy - float(self.b[idx] @ beta), 0.0), c

    def room(self, model) -> bool:
        """Whether one more term is allowed: ``max_terms`` and ``samples_per_parameter``."""
        return len(model) < self.config.max_terms and self.n >= self.config.samples_per_parameter * (len(model) + 2)

    def admissible(self, model) -> list:
        """The candidates not in ``model`` that keep the design within the condition limit."""
        inside = {id(t) for t in model}
        return [t for t in self.pool if id(t) not in inside and self.rss(model + [t])[0] is not None]

    def fit(self, terms):
        """The fit on ``terms`` from the Gram matrix: the Cholesky factor of its block, the parameters on the
        scaled columns and the residual (n,)."""
        idx = self.idx(terms)
        chol = linalg.cho_factor(self.G[np.ix_(idx, idx)])
        theta = linalg.cho_solve(chol, self.b[idx])
        return chol, theta, self.y - self.As[:, idx] @ theta

    def forward_backward(self, enter_rank, enters, leave_rank, leaves):
        """Forward-backward steps from the forced terms on the RSS of the Gram matrix, one term in and one out a
        step at most: the admissible candidate of largest ``enter_rank(rss, new_rss, size)`` enters where
        ``enters(rss, new_rss, rank)``, then the free term of smallest ``leave_rank(rss, new_rss, size)`` leaves
        where ``leaves(rss, new_rss, rank)`` (``size`` the terms in the model, ``new_rss`` with the term in or
        out), until a step changes nothing."""
        model = list(self.forced)
        rss = self.rss(model)[0]
        for _ in range(4 * len(self.pool) + 4):
            changed = False
            best = None
            if self.room(model):
                for t in self.pool:
                    if t in model:
                        continue
                    new_rss, _ = self.rss(model + [t])
                    if new_rss is None:
                        continue
                    rank = enter_rank(rss, new_rss, len(model))
                    if best is None or rank > best[0]:
                        best = (rank, t, new_rss)
            if best is not None and enters(rss, best[2], best[0]):
                model.append(best[1])
                rss = best[2]
                changed = True
            worst = None
            for t in model:
                if t in self.forced:
                    continue
                new_rss, _ = self.rss([u for u in model if u is not t])
                rank = leave_rank(rss, new_rss, len(model))
                if worst is None or rank < worst[0]:
                    worst = (rank, t, new_rss)
            if worst is not None and leaves(rss, worst[2], worst[0]):
                model.remove(worst[1])
                rss = worst[2]
                changed = True
            if not changed:
                break
        return model

    # --- nominal: partial F against fixed thresholds ---------------------------

    def nominal(self):
        cfg, n = self.config, self.n

        def f_enter(rss, new_rss, size):
            dof = n - (size + 2)
            return (rss - new_rss) / (new_rss / dof) if new_rss > 0 and dof > 0 else 0.0

        def f_leave(rss, new_rss, size):
            dof = n - (size + 1)
            return (new_rss - rss) / (rss / dof) if rss > 0 and dof > 0 else np.inf

        return self.forward_backward(f_enter, lambda rss, new, F: F > cfg.f_enter,
                                     f_leave, lambda rss, new, F: F < cfg.f_remove)

    # --- effective: colour-corrected partial F at a stated significance ----------

    def reference(self):
        """The model whose residuals first stand for the noise: grown from the forced terms by the
        candidate that lowers the RSS most while ``room`` allows and the design stays within the
        condition limit (the richest description the sample count allows)."""
        model = list(self.forced)
        while self.room(model):
            best = None
            for t in self.pool:
                if t not in model:
                    r = self.rss(model + [t])[0]
                    if r is not None and (best is None or r < best[0]):
                        best = (r, t)
            if best is None:
                break
            model.append(best[1])
        return model

    def shape(self, terms, robust: bool = False) -> tuple[np.ndarray, np.ndarray | None, ResidualColour]:
        """The noise the 'effective' tests assume, from the residuals e of ``terms``: their tapered
        autocorrelation ``w_k rho_k`` (K + 1, 1) within runs, for 'robust' their squares relative to their
        mean ``e^2 / mean(e^2)`` (n,) (else None), and their colour."""
        e = self.fit(terms)[2]
        colour = residual_colour(e, self.runs, self.config.lag_factor)
        rho = residual_autocorrelation(e, self.runs, colour.lags)
        spread = (e ** 2 / np.mean(e ** 2) if np.any(e) else np.ones_like(e)) if robust else None
        return (rho * (1.0 - np.arange(rho.size) / (colour.lags + 1)))[:, None], spread, colour

    def effective(self, robust: bool = False):
        """The 'effective' ('robust') search to a fixed point of its noise: searched with the noise of the
        reference model's residuals, then again with that of the selected model's, until the selection
        repeats (at most four times)."""
        basis, tried = self.reference(), []
        for _ in range(4):
            model = self.effective_search(*self.shape(basis, robust))
            key = {id(t) for t in model}
            if key == {id(t) for t in basis} or key in tried:
                break
            tried.append(key)
            basis = model
        return model

    def term_f(self, A, theta, s2, shape, spread=None) -> np.ndarray:
        """The partial F of the linear statistics ``theta = A^T y`` (A (n, m)) with each one's effective sample
        count: ``theta^2 / (s^2 a^T P a)``, ``P`` the tapered residual autocorrelation within runs
        (``shape``); with white residuals the nominal ``theta^2 / (s^2 a^T a)``.  With the residuals'
        relative squares ``d`` (``spread``, the 'robust' rule) ``theta^2 / (s^2 sum_t a_t^2 d_t  a^T P a /
        a^T a)``: White's heteroscedastic variance times the colour's inflation."""
        aPa = np.einsum("ij,ij->j", A, _toeplitz(A, self.runs, shape))
        if spread is None:
            return theta ** 2 / (s2 * aPa)
        return theta ** 2 / (s2 * np.einsum("ij,ij,i->j", A, A, spread) * aPa / np.einsum("ij,ij->j", A, A))

    def limits(self, terms, alpha: float, m: int, dof: float) -> np.ndarray:
        """Each term's F(1, dof) quantile at ``1 - alpha / m`` (Bonferroni over ``m``), a primary term's at
        ``1 - alpha`` (tested on its own)."""
        corrected, own = _f_quantile(1.0 - alpha / m, dof), _f_quantile(1.0 - alpha, dof)
        return np.array([own if id(t) in self.primary else corrected for t in terms])

    def effective_search(self, shape, spread, colour: ResidualColour):
        """Forward-backward with each term's partial F from its effective sample count (:meth:`term_f`),
        against the F(1, n_eff - p) quantiles at ``1 - alpha_enter / m`` and ``1 - alpha_remove / m`` (m the
        candidates out of the model, counting the one tested: Bonferroni)."""
        cfg, n = self.config, self.n
        model, forced = list(self.forced), {id(t) for t in self.forced}
        for _ in range(4 * len(self.pool) + 4):
            changed = False
            chol, theta, e0 = self.fit(model)
            idx = self.idx(model)
            p = len(model) + 1
            out = len(self.pool) - (p - 1 - len(self.forced))
            cands = self.admissible(model) if self.room(model) else []
            if cands:
                cidx = [self.col[id(t)] for t in cands]
                # the candidates orthogonalised against the model (Frisch-Waugh): c - X (X^T X)^-1 X^T c
                Ct = self.As[:, cidx] - self.As[:, idx] @ linalg.cho_solve(chol, self.G[np.ix_(idx, cidx)])
                cc = np.einsum("ij,ij->j", Ct, Ct)
                th = (Ct.T @ e0) / cc
                F = self.term_f(Ct / cc, th, (float(e0 @ e0) - th ** 2 * cc) / (n - p - 1), shape, spread)
                limit = self.limits(cands, cfg.alpha_enter, out, colour.n_eff - (p + 1) - self.extra)
                k = int(np.argmax(np.where(np.isfinite(limit), F / limit, 0.0)))  # the strongest evidence for its own test
                if F[k] > limit[k]:
                    model.append(cands[k])
                    chol, theta, e0 = self.fit(model)
                    idx = self.idx(model)
                    p += 1
                    changed = True
            free = [k for k, t in enumerate(model) if id(t) not in forced]
            if free:
                A = self.As[:, idx] @ linalg.cho_solve(chol, np.eye(p))  # (n, p): the rows of (X^T X)^-1 X^T
                F = self.term_f(A, theta, float(e0 @ e0) / (n - p), shape, spread)[1:]
                m = len(self.pool) - len(free) + 1
                limit = dict(zip(free, self.limits([model[j] for j in free], cfg.alpha_remove, m,
                                                   colour.n_eff - p - self.extra)))
                k = min(free, key=lambda j: F[j] / limit[j])
                if F[k] < limit[k]:
                    model.pop(k)
                    changed = True
            if not changed:
                break
        return model

    # --- pse: Morelli's predicted squared error, colour corrected ---------------

    def pse(self):
        """Minimise ``PSE = RSS / n + sigma_max^2 p / n_eff`` (Morelli & Klein, ch. 5), ``sigma_max^2`` the
        variance of y about its mean, ``p`` the parameters with the intercept and ``n_eff`` that of the
        reference model's residuals (:meth:`reference`): a term must lower the mean squared residual by
        more than ``sigma_max^2 / n_eff``."""
        n = self.n
        penalty = float(np.var(self.y)) / self.shape(self.reference())[2].n_eff
        return self.forward_backward(lambda rss, new, size: -new, lambda rss, new, rank: (rss - new) / n > penalty,
                                     lambda rss, new, size: new, lambda rss, new, rank: (new - rss) / n < penalty)

    # --- cv: leave-one-maneuver-out prediction error ----------------------------

    def folds(self, maneuver):
        """Per maneuver its Gram matrix, right-hand side and y^T y, for the maneuvers whose removal leaves
        the forced terms well conditioned; None where fewer than two are left."""
        if maneuver is None:
            return None
        labels = np.asarray(maneuver)
        out = []
        idx = self.idx(self.forced)
        for lab in np.unique(labels):
            sel = labels == lab
            Am = self.As[sel]
            fold = (Am.T @ Am, Am.T @ self.y[sel], float(self.y[sel] @ self.y[sel]))
            Gt = self.G[np.ix_(idx, idx)] - fold[0][np.ix_(idx, idx)]
            ev = np.linalg.eigvalsh(Gt)
            if ev[0] > 0 and np.sqrt(ev[-1] / ev[0]) <= self.config.max_condition:
                out.append(fold)
        return out if len(out) >= 2 else None

    def cv_error(self, terms, folds) -> float:
        """The sum over the folds of the squared error predicting a maneuver from the others (inf where a
        fold's design is ill-conditioned without that maneuver)."""
        idx = self.idx(terms)
        ix = np.ix_(idx, idx)
        total = 0.0
        for Gm, bm, yym in folds:
            Gt = self.G[ix] - Gm[ix]
            ev = np.linalg.eigvalsh(Gt)
            if ev[0] <= 0 or np.sqrt(ev[-1] / ev[0]) > self.config.max_condition:
                return float("inf")
            _, beta, info = lapack.dposv(Gt, self.b[idx] - bm[idx], lower=False)
            if info != 0:
                return float("inf")
            total += yym - 2.0 * float(beta @ bm[idx]) + float(beta @ Gm[ix] @ beta)
        return total

    def cv(self, folds):
        model = list(self.forced)
        err = self.cv_error(model, folds)
        for _ in range(4 * len(self.pool) + 4):
            changed = False
            best = None
            if self.room(model):
                for t in self.admissible(model):
                    e = self.cv_error(model + [t], folds)
                    if best is None or e < best[0]:
                        best = (e, t)
            if best is not None and best[0] < err:
                model.append(best[1])
                err = best[0]
                changed = True
            worst = None
            for t in model:
                if t not in self.forced:
                    e = self.cv_error([u for u in model if u is not t], folds)
                    if worst is None or e < worst[0]:
                        worst = (e, t)
            if worst is not None and worst[0] < err:
                model.remove(worst[1])
                err = worst[0]
                changed = True
            if not changed:
                break
        return model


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
    subspace's spread of it over ``min_excitation`` (module docstring), what was left out (or '') and the
    mask of the samples kept (None where all are)."""
    name = primary_variable(coefficient)
    if name in quiet or name not in config.forced or config.min_excitation <= 0:
        return data, "", None
    got = _weighted_spread(data, name)
    if got is None:
        return data, "", None
    limit = got[0] / config.min_excitation
    out = np.asarray(data[f"sigma_{name}"], dtype=float) > limit
    if not out.any():
        return data, "", None
    keep = ~out
    return ({k: np.asarray(v)[keep] for k, v in data.items()},
            f"{int(out.sum())} of {out.size} samples left out: their {name} is uncertain by more than "
            f"{_amount(name, limit)} (the subspace's spread of {name}, {_amount(name, got[0])}, over "
            f"{config.min_excitation:g})", keep)


def _excitation_report(quiet: dict[str, tuple[float, float]], config: RegressionConfig) -> str:
    return "; ".join(f"{name} varies by {_amount(name, spread)} (standard deviation, samples weighted by "
                     f"1/sigma^2) against its estimation sigma of "
                     f"{_amount(name, rms)}" for name, (spread, rms) in quiet.items()) + \
        f" (at least {config.min_excitation:g} x needed)"
