"""Stepwise regression (Eqs. 37-41): agreement with statsmodels OLS, selection, forced terms, refusals; the
colour of the residuals (runs, correlation time, corrected standard errors against statsmodels' HAC) and the
structure-selection rules on subspaces of long maneuvers with AR(1) residuals."""
import numpy as np
import pytest
import statsmodels.api as sm
from scipy import signal

from ebm.regression import (
    RegressionConfig,
    RegressionError,
    Term,
    colour_covariance,
    correlation_time,
    design,
    hac_covariance,
    ols,
    residual_autocorrelation,
    residual_colour,
    sample_runs,
    stepwise,
)
from ebm.threads import one_blas_thread

from .synthetic_fits import cubic_roll_damping


def _data(n=800, seed=0):
    rng = np.random.default_rng(seed)
    d = {"alpha": rng.uniform(0.10, 0.15, n), "beta": rng.normal(0.0, 0.02, n), "q_hat": rng.normal(0, 0.01, n),
         "p_hat": rng.normal(0, 0.02, n), "r_hat": rng.normal(0, 0.02, n), "alpha_dot_hat": rng.normal(0, 0.004, n),
         "de": rng.normal(-0.02, 0.03, n), "da": rng.normal(0, 0.03, n), "dr": rng.normal(0, 0.05, n)}
    return d, rng


def test_ols_equals_statsmodels_on_the_same_design():
    """Values and standard errors of Eqs. (38)-(39) equal statsmodels OLS to 1e-10; s^2 and R^2 too."""
    d, rng = _data()
    terms = [Term.build(n, d) for n in ("alpha", "beta", "q_hat", "de", "alpha*alpha", "alpha*q_hat")]
    X = design(terms, d)
    y = 0.3 + 5.0 * d["alpha"] - 3.0 * d["q_hat"] + 0.4 * d["de"] + 20 * (d["alpha"] - 0.12) ** 2 + rng.normal(0, 0.01, len(d["alpha"]))
    ours = ols(X, y)
    ref = sm.OLS(y, X).fit()
    assert np.allclose(ours.params, ref.params, rtol=1e-10, atol=1e-12)
    assert np.allclose(ours.bse, ref.bse, rtol=1e-10, atol=1e-14)
    assert ours.s2 == pytest.approx(ref.mse_resid, rel=1e-10) and ours.r2 == pytest.approx(ref.rsquared, rel=1e-10)


def test_terms_are_centred_and_second_order_terms_orthogonal():
    """Every term has zero mean; alpha^2 and alpha*q_hat are orthogonal to 1 and to their own factors."""
    d, _ = _data()
    a2 = Term.build("alpha*alpha", d)
    aq = Term.build("alpha*q_hat", d)
    al = Term.build("alpha", d)
    q = Term.build("q_hat", d)
    for t in (a2, aq, al, q):
        assert abs(np.mean(t(d))) < 1e-12
    assert abs(a2(d) @ al(d)) < 1e-9 * np.linalg.norm(a2(d)) * np.linalg.norm(al(d))
    assert abs(aq(d) @ al(d)) < 1e-9 * np.linalg.norm(aq(d)) * np.linalg.norm(al(d))
    assert abs(aq(d) @ q(d)) < 1e-9 * np.linalg.norm(aq(d)) * np.linalg.norm(q(d))
    assert np.allclose(al(d), d["alpha"] - d["alpha"].mean())


def test_stepwise_recovers_a_known_model():
    """From a pool of 15 candidates the true terms are selected, with values within 3 SE, and nothing else."""
    d, rng = _data(n=1500)
    truth = {"alpha": 5.2, "beta": 0.0, "q_hat": -14.0, "de": -1.6, "alpha_dot_hat": -4.0}
    y = -0.05 + sum(v * d[k] for k, v in truth.items()) + rng.normal(0, 0.002, 1500)
    fit = stepwise("B4", "Cm", {**d, "Cm": y}, controls=("de", "da", "dr"))
    names = {t.term.name for t in fit.terms}
    assert names == {"alpha", "beta", "q_hat", "de", "alpha_dot_hat"}
    for t in fit.terms:
        assert abs(t.value - truth[t.term.name]) < 3 * t.se, t.term.name
    assert fit.intercept == pytest.approx(np.mean(y)) and fit.status == "fitted" and fit.r2 > 0.99


def test_alpha_and_beta_are_forced_in():
    """A coefficient that does not depend on alpha or beta still carries both linear terms."""
    d, rng = _data()
    y = 0.4 * d["da"] + rng.normal(0, 0.001, len(d["alpha"]))
    fit = stepwise("A1", "Cl", {**d, "Cl": y}, controls=("de", "da", "dr"))
    assert [t.term.name for t in fit.terms][:2] == ["alpha", "beta"]
    assert fit.term("da") is not None and fit.term("da").value == pytest.approx(0.4, rel=0.02)


def test_too_few_samples_and_ill_conditioned_subspaces_are_reported_not_fitted():
    """10 samples: 'too few samples'; constant alpha and beta: 'ill-conditioned', with the reason."""
    d, _ = _data(n=10)
    f = stepwise("E10", "CZ", {**d, "CZ": np.ones(10)})
    assert f.status == "too few samples" and not f.terms and "15" in f.message
    d, _ = _data(n=100)
    flat = {**d, "beta": np.full(100, 0.01), "CZ": np.ones(100)}
    f = stepwise("A1", "CZ", flat)
    assert f.status == "ill-conditioned" and "condition number" in f.message


def test_a_forced_variable_that_moves_less_than_its_sigma_is_left_out_and_with_both_none_is_fitted():
    """Excitation (module docstring): alpha's spread 0.0005 rad against a sigma of 0.002 rad is noise, so
    alpha and every term with it leave the fit, which says so, and beta's derivative is still recovered
    within 3 SE; with beta quiet too, 'poorly excited' and no terms; with the check off, fitted as before."""
    d, rng = _data(n=600)
    d = {**d, "alpha": 0.12 + rng.normal(0.0, 0.0005, 600), "sigma_alpha": np.full(600, 0.002),
         "sigma_beta": np.full(600, 0.002)}
    y = 0.02 - 0.8 * d["beta"] + 0.3 * d["p_hat"] + rng.normal(0, 0.002, 600)
    data = {**d, "Cl": y}
    f = stepwise("A2", "Cl", data, controls=("de", "da", "dr"))
    assert f.status == "fitted" and f.term("alpha") is None and f.term("beta") is not None
    assert not any("alpha" in t.term.factors for t in f.terms)
    assert abs(f.term("beta").value + 0.8) < 3 * f.term("beta").se
    assert "alpha varies by 0.0" in f.message and "0.115 deg" in f.message and "left out" in f.message
    both = stepwise("A2", "Cl", {**data, "beta": rng.normal(0.0, 0.001, 600)}, controls=("de", "da", "dr"))
    assert both.status == "poorly excited" and not both.terms and np.isnan(both.intercept)
    assert "alpha varies by" in both.message and "beta varies by" in both.message
    off = stepwise("A2", "Cl", data, RegressionConfig(min_excitation=0.0), controls=("de", "da", "dr"))
    assert off.term("alpha") is not None and off.message == ""
    plain = stepwise("A2", "Cl", {k: v for k, v in data.items() if not k.startswith("sigma_")}, controls=("de", "da", "dr"))
    assert [t.term.name for t in plain.terms] == [t.term.name for t in off.terms]  # no sigma: no check


def test_samples_whose_primary_variable_is_uncertain_are_left_out_of_its_fit():
    """400 samples where beta is known to 0.001 rad and spreads over +-0.02; 200 from a glide where the true
    beta is 0 but the estimate sits at 0.015 with a sigma of 0.03 (not separable from a vane bias).  Cl
    depends on the true beta only (-0.08/rad).  Unscreened, the glide's samples pull the slope toward zero;
    screened, they leave the Cl fit (said in the message) and the slope is the truth's within 3 SE, while
    the Cm fit (primary variable alpha) keeps every sample."""
    d, rng = _data(n=600)
    beta_true = np.concatenate([rng.uniform(-0.02, 0.02, 400), np.zeros(200)])
    beta_hat = np.concatenate([beta_true[:400] + rng.normal(0, 0.001, 400), np.full(200, 0.015)])
    sigma_beta = np.concatenate([np.full(400, 0.001), np.full(200, 0.03)])
    data = {**d, "beta": beta_hat, "sigma_beta": sigma_beta, "sigma_alpha": np.full(600, 1e-4),
            "Cl": -0.08 * beta_true + rng.normal(0, 1e-4, 600), "Cm": -0.5 * d["alpha"] + rng.normal(0, 1e-4, 600)}
    off = stepwise("A2", "Cl", data, RegressionConfig(min_excitation=0.0))
    on = stepwise("A2", "Cl", data)
    assert abs(off.term("beta").value + 0.08) > 10 * off.term("beta").se  # attenuated by the glide
    assert on.n == 400 and "200 of 600 samples left out" in on.message and "beta is uncertain" in on.message
    assert abs(on.term("beta").value + 0.08) < 3 * on.term("beta").se
    cm = stepwise("A2", "Cm", data)
    assert cm.n == 600 and "left out" not in cm.message


def test_f_to_enter_controls_the_nominal_selection():
    """The 'nominal' rule: a weak term enters with a low F-to-enter and stays out with the default one."""
    d, rng = _data(n=1000)
    y = 5 * d["alpha"] + 0.0045 * d["p_hat"] + rng.normal(0, 0.001, 1000)  # p_hat's partial F is ~ 7
    loose = stepwise("A2", "CZ", {**d, "CZ": y}, RegressionConfig(selection="nominal", f_enter=4.0, f_remove=3.0))
    strict = stepwise("A2", "CZ", {**d, "CZ": y}, RegressionConfig(selection="nominal"))
    assert loose.term("p_hat") is not None and strict.term("p_hat") is None
    assert loose.selection == strict.selection == "nominal"


def test_lack_of_fit_compares_the_residual_with_the_estimation_sigma():
    """A coefficient the terms describe has s / rms(sigma) near 1 and is adequate; one whose p_hat slope
    changes sign across the subspace (like Cl_p through the stall) is flagged, with the reason."""
    d, rng = _data(n=2000)
    sigma = np.full(len(d["alpha"]), 0.002)
    linear = 0.05 - 0.5 * d["p_hat"] + 0.1 * d["beta"]
    d_lin = {**d, "Cl": linear + rng.normal(0.0, 0.002, sigma.size), "sigma_Cl": sigma}
    fit = stepwise("T", "Cl", d_lin, controls=("da",))
    assert 0.9 < fit.lack_of_fit < 1.1 and fit.adequate and fit.message == ""
    # the roll damping steps from -0.6 to +0.3 across the subspace's alpha range and saturates in p_hat (tanh):
    # no local polynomial of the candidate pool describes it to the noise level
    a = (d["alpha"] - 0.10) / 0.05
    clp = -0.6 + 0.45 * (1.0 + np.tanh(8.0 * (a - 0.5)))
    p = 3.0 * d["p_hat"]
    nonlin = 0.05 + clp * 0.03 * np.tanh(p / 0.03)
    d_nl = {**d, "p_hat": p, "Cl": nonlin + rng.normal(0.0, 0.002, sigma.size), "sigma_Cl": sigma}
    fit = stepwise("T", "Cl", d_nl, controls=("da",))
    assert fit.lack_of_fit > 2.0 and not fit.adequate and "lack of fit" in fit.message
    # without the smoother's sigma there is nothing to compare with: not judged
    fit = stepwise("T", "Cl", {k: v for k, v in d_nl.items() if k != "sigma_Cl"}, controls=("da",))
    assert np.isnan(fit.lack_of_fit) and fit.adequate


# ---------------------------------------------------------------------------
# coloured residuals: a subspace of a few long maneuvers


CONTROLS = ("de", "da", "dr")
#: the true Cm of the synthetic subspace: these terms (and the forced beta, whose true value is 0), no other
TRUTH = {"alpha": -0.8, "q_hat": -15.0, "de": -1.5, "alpha_dot_hat": -4.0}
SPREAD = {"alpha": 0.012, "beta": 0.015, "p_hat": 0.01, "q_hat": 0.004, "r_hat": 0.005, "alpha_dot_hat": 0.002,
          "de": 0.01, "da": 0.02, "dr": 0.02}
MEAN = {"alpha": 0.10, "beta": 0.05}


def _smooth(rng, n, cutoff_hz, dt=0.04):
    """A smooth random process: white noise through a 2nd-order Butterworth low-pass, unit variance."""
    b, a = signal.butter(2, cutoff_hz * 2 * dt)
    x = signal.lfilter(b, a, rng.normal(size=n + 500))[500:]
    return x / x.std()


def _ar1(rng, n, rho):
    """A stationary AR(1) sequence of unit variance."""
    e, _ = signal.lfilter([np.sqrt(1 - rho ** 2)], [1, -rho], rng.normal(size=n), zi=[rho * rng.normal()])
    return e


def _long_maneuvers(seed, lengths=(900, 700, 800, 600), rho=0.95, sigma=0.004):
    """One subspace filled by four long maneuvers at 25 Hz (t restarts at 0 in each): smooth random
    regressors and Cm = -0.02 + TRUTH + sigma * AR(1)(rho); rho = 0 gives white residuals."""
    rng = np.random.default_rng(seed)
    parts = {k: [] for k in (*SPREAD, "t", "Cm")}
    labels = []
    for m, n in enumerate(lengths):
        for k, sd in SPREAD.items():
            parts[k].append(MEAN.get(k, 0.0) + sd * _smooth(rng, n, rng.uniform(0.3, 0.8)))
        parts["t"].append(0.04 * np.arange(n))
        parts["Cm"].append(sigma * (_ar1(rng, n, rho) if rho > 0 else rng.normal(size=n)))
        labels += [f"m{m}"] * n
    d = {k: np.concatenate(v) for k, v in parts.items()}
    d["Cm"] = d["Cm"] - 0.02 + sum(v * (d[k] - MEAN.get(k, 0.0)) for k, v in TRUTH.items())
    return d, np.array(labels, dtype=object)


def test_runs_follow_the_maneuvers_and_the_gaps_in_time():
    """A run ends where the maneuver changes, where t jumps (the maneuver left the subspace and came back) or
    goes back; without t every sample is its own run; shapes are checked."""
    t = np.concatenate([0.04 * np.arange(10), 0.04 * np.arange(20, 25), 0.05 * np.arange(6), 0.05 * np.arange(3)])
    lab = np.array(["a"] * 15 + ["b"] * 6 + ["c"] * 3)
    runs = sample_runs(lab.size, t, lab)
    assert runs.tolist() == [[0, 10], [10, 15], [15, 21], [21, 24]]
    same_label = sample_runs(9, np.concatenate([0.04 * np.arange(5), 0.04 * np.arange(4)]), np.array(["a"] * 9))
    assert same_label.tolist() == [[0, 5], [5, 9]]  # t restarts: a new run
    assert sample_runs(4, None, np.array(["a", "a", "b", "b"])).tolist() == [[0, 1], [1, 2], [2, 3], [3, 4]]
    with pytest.raises(RegressionError, match=r"expected shape \(4,\)"):
        sample_runs(4, np.arange(3.0))


def test_correlation_time_of_ar1_residuals():
    """AR(1) with rho 0.9 in four runs of 2000 samples: tau = (1 + rho) / (1 - rho) = 19 within 15 %; white
    noise: tau within 15 % of 1; the autocorrelation pairs samples within runs only (a run of +1 then a run
    of -1 has rho_1 = +1 less the end effects, not the -1 of the join)."""
    rng = np.random.default_rng(3)
    runs = np.array([[0, 2000], [2000, 4000], [4000, 6000], [6000, 8000]])
    e = np.concatenate([_ar1(rng, 2000, 0.9) for _ in range(4)])
    assert correlation_time(residual_autocorrelation(e, runs)) == pytest.approx(19.0, rel=0.15)
    assert correlation_time(residual_autocorrelation(rng.normal(size=8000), runs)) == pytest.approx(1.0, rel=0.15)
    step = np.concatenate([np.ones(50), -np.ones(50)])
    rho = residual_autocorrelation(step, np.array([[0, 50], [50, 100]]), 1)
    assert rho[1] == pytest.approx(49 / 50)
    colour = residual_colour(e, runs, 3.0)
    assert colour.n_eff == pytest.approx(8000 / colour.tau) and colour.lags == int(np.ceil(3.0 * colour.tau))


def _regression_with_runs(seed=0, n=(300, 250, 200)):
    rng = np.random.default_rng(seed)
    X = np.column_stack([np.ones(sum(n))] + [np.concatenate([_smooth(rng, k, 0.6) for k in n]) for _ in range(3)])
    y = X @ np.array([0.1, 1.0, -2.0, 0.5]) + np.concatenate([_ar1(rng, k, 0.8) for k in n]) * 0.1
    edges = np.cumsum((0,) + n)
    runs = np.column_stack([edges[:-1], edges[1:]])
    group = np.repeat(np.arange(len(n)), n)
    return X, y, runs, group


def test_hac_covariance_equals_statsmodels():
    """The Newey-West form within runs equals statsmodels' OLS cov_type='hac-panel' (groups = runs, the same
    Bartlett lags, its default n / (n - p) correction) to 1e-10; with one run, cov_type='HAC' with
    use_correction."""
    X, y, runs, group = _regression_with_runs()
    e = y - X @ np.linalg.lstsq(X, y, rcond=None)[0]
    for lags in (0, 1, 7, 40):
        ref = sm.OLS(y, X).fit(cov_type="hac-panel", cov_kwds={"groups": group, "maxlags": lags})
        assert np.allclose(hac_covariance(X, e, runs, lags), ref.cov_params(), rtol=1e-10, atol=0), lags
    one = np.array([[0, y.size]])
    ref = sm.OLS(y, X).fit(cov_type="HAC", cov_kwds={"maxlags": 12, "use_correction": True})
    assert np.allclose(hac_covariance(X, e, one, 12), ref.cov_params(), rtol=1e-10, atol=0)


def test_colour_covariance_is_morellis_formula_and_statsmodels_for_a_mean():
    """colour_covariance equals (X^T X)^-1 X^T R X (X^T X)^-1 n / (n - p) with R written out sample by
    sample (block Toeplitz per run, Bartlett-tapered R_e(k) = sum e_t e_t+k / n) to 1e-10; for an intercept
    alone, where it is the same estimator, statsmodels' hac-panel with the weights w_k pairs(k) / n."""
    X, y, runs, group = _regression_with_runs(seed=1)
    n, p = X.shape
    e = y - X @ np.linalg.lstsq(X, y, rcond=None)[0]
    lags = 25
    Re = np.zeros(lags + 1)
    for a, b in runs:
        for k in range(lags + 1):
            Re[k] += e[a:b - k] @ e[a + k:b]
    Re /= n
    w = 1 - np.arange(lags + 1) / (lags + 1)
    R = np.zeros((n, n))
    for a, b in runs:
        i = np.arange(a, b)
        lag = np.abs(i[:, None] - i[None, :])
        R[a:b, a:b] = np.where(lag <= lags, (w * Re)[np.minimum(lag, lags)], 0.0)
    B = np.linalg.inv(X.T @ X)
    assert np.allclose(colour_covariance(X, e, runs, lags), B @ X.T @ R @ X @ B * n / (n - p), rtol=1e-10, atol=0)
    # an intercept alone: the colour form is HAC with the weights w_k * pairs(k) / n
    one = np.ones((n, 1))
    em = y - y.mean()
    lengths = runs[:, 1] - runs[:, 0]
    pairs = np.array([np.sum(np.maximum(lengths - k, 0)) for k in range(lags + 1)])
    ref = sm.OLS(y, one).fit(cov_type="hac-panel",
                             cov_kwds={"groups": group, "maxlags": lags, "weights_func": lambda L: w * pairs / n})
    assert colour_covariance(one, em, runs, lags)[0, 0] == pytest.approx(ref.cov_params()[0, 0], rel=1e-10)


def _trials(config, seeds=range(50), **kw):
    """Per seed the selected terms and each true term's (value, se, se_nominal)."""
    out = []
    with one_blas_thread():
        for s in seeds:
            d, lab = _long_maneuvers(s, **kw)
            fit = stepwise("T", "Cm", d, config, controls=CONTROLS, maneuver=lab)
            out.append(({t.term.name for t in fit.terms}, {k: fit.term(k) for k in TRUTH}, fit))
    return out


def test_long_maneuvers_with_ar1_residuals_nominal_overfits_effective_does_not():
    """Four long maneuvers, AR(1) residuals rho 0.95 (tau about 36 samples), the four true terms among 18
    candidates, 50 seeds: the nominal rule (F 20/15) enters spurious terms in at least 45 seeds (measured
    50, 3.2 a fit); the 'effective' rule at most 0.3 a fit on average (measured 0.08) and keeps every
    true term in every seed.  The corrected 95 % intervals of the true terms cover 88-99 % (measured 0.92),
    the nominal ones below 50 % (0.34)."""
    nominal = _trials(RegressionConfig(selection="nominal"))
    spurious = [len(names - set(TRUTH) - {"beta"}) for names, _, _ in nominal]
    assert sum(k > 0 for k in spurious) >= 45, spurious
    default = _trials(RegressionConfig(selection="effective"))
    assert all(f.selection == "effective" and f.runs == 4 for _, _, f in default)
    spurious = [len(names - set(TRUTH) - {"beta"}) for names, _, _ in default]
    assert np.mean(spurious) <= 0.3, spurious
    assert all(set(TRUTH) <= names for names, _, _ in default)
    z = np.array([[abs(t.value - TRUTH[k]) / t.se for k, t in terms.items()] for _, terms, _ in default])
    z_nominal = np.array([[abs(t.value - TRUTH[k]) / t.se_nominal for k, t in terms.items()] for _, terms, _ in default])
    assert 0.88 <= np.mean(z <= 1.96) <= 0.99, np.mean(z <= 1.96)
    assert np.mean(z_nominal <= 1.96) < 0.5, np.mean(z_nominal <= 1.96)
    # the reported partial F is from the corrected standard error, and n_eff = n / tau is far below n
    f = default[0][2]
    assert all(t.partial_f == pytest.approx((t.value / t.se) ** 2) for t in f.terms)
    assert f.n_eff == pytest.approx(f.n / f.tau) and 20 < f.tau < 60


def test_white_residuals_corrected_standard_errors_equal_the_nominal():
    """White residuals (the same subspace, rho 0): the corrected standard errors equal Eq. (39)'s, median
    ratio within 2 %, every one within 7 % (20 seeds), and tau is about 1."""
    trials = _trials(RegressionConfig(selection="effective"), seeds=range(20), rho=0.0, sigma=0.02)
    ratio = np.array([t.se / t.se_nominal for _, terms, _ in trials for t in terms.values()])
    assert abs(np.median(ratio) - 1) < 0.02 and np.all(np.abs(ratio - 1) < 0.07), ratio
    assert all(f.tau < 1.3 for _, _, f in trials)


def test_pse_and_cv_rules_and_the_cv_fallback():
    """'pse' (Morelli's predicted squared error with n_eff) enters at most 0.3 spurious terms a fit and keeps
    at least 95 % of the true ones (20 seeds; measured 0 and 98 %); 'cv' keeps the true terms; with one
    maneuver 'cv' falls back to 'effective' and says so."""
    pse = _trials(RegressionConfig(selection="pse"), seeds=range(20))
    assert np.mean([len(names - set(TRUTH) - {"beta"}) for names, _, _ in pse]) <= 0.3
    assert np.mean([k in names for names, _, _ in pse for k in TRUTH]) >= 0.95
    cv = _trials(RegressionConfig(selection="cv"), seeds=range(5))
    assert all(set(TRUTH) <= names and f.selection == "cv" for names, _, f in cv)
    d, lab = _long_maneuvers(0, lengths=(900,))
    fit = stepwise("T", "Cm", d, RegressionConfig(selection="cv"), controls=CONTROLS, maneuver=lab)
    assert fit.selection == "effective" and "selected by 'effective' instead" in fit.message
    assert set(TRUTH) <= {t.term.name for t in fit.terms}


def test_regression_settings_are_validated():
    """An unknown rule or covariance, or significance levels that would let the search cycle, are refused."""
    with pytest.raises(RegressionError, match="selection"):
        RegressionConfig(selection="aic")
    with pytest.raises(RegressionError, match="alpha_enter"):
        RegressionConfig(alpha_enter=0.2, alpha_remove=0.1)
    with pytest.raises(RegressionError, match="covariance"):
        RegressionConfig(covariance="white")
    with pytest.raises(RegressionError, match="lag_factor"):
        RegressionConfig(lag_factor=0.0)


def test_robust_rule_ignores_a_product_term_made_by_a_growing_lack_of_fit():
    """Cl = -0.1 beta - 0.4 p_hat + 40 p_hat^3 with no cube among the candidates (independent samples, no t): the
    residual of the linear fit grows with |p_hat|, and a beta*p_hat term, whose true value is 0, passes the
    'effective' test (F about 10, the residual variance taken as constant) but not the 'robust' one, which
    weights each term's variance by the squared residuals; on the long maneuvers with AR(1) residuals
    'robust' keeps every true term and enters at most 0.3 spurious ones a fit (measured 0.18)."""
    d = cubic_roll_damping()
    effective = stepwise("C3", "Cl", d, RegressionConfig(selection="effective"), controls=("da",))
    robust = stepwise("C3", "Cl", d, RegressionConfig(selection="robust"), controls=("da",))
    assert effective.term("beta*p_hat") is not None
    assert robust.selection == "robust" and [t.term.name for t in robust.terms] == ["alpha", "beta", "p_hat"]
    trials = _trials(RegressionConfig(selection="robust"))
    assert np.mean([len(names - set(TRUTH) - {"beta"}) for names, _, _ in trials]) <= 0.3
    assert all(set(TRUTH) <= names for names, _, _ in trials)


def _weak_primary(seed, q_hat, de, sigma_cm=None):
    """The long maneuvers of :func:`_long_maneuvers` with Cm's true q_hat and de terms set to these values (the
    generator's truth); ``sigma_cm`` the estimation sigma of Cm each sample carries (for the lack of fit)."""
    d, lab = _long_maneuvers(seed)
    d = dict(d)
    d["Cm"] = d["Cm"] + (q_hat - TRUTH["q_hat"]) * d["q_hat"] + (de - TRUTH["de"]) * d["de"]
    if sigma_cm is not None:
        d["sigma_Cm"] = np.full(d["Cm"].size, sigma_cm)
    return d, lab


def _selected(name, config, seeds=range(50), **kw):
    """In how many seeds ``config`` selects ``name`` on :func:`_weak_primary`'s subspace, and the fits."""
    fits = []
    with one_blas_thread():
        for s in seeds:
            d, lab = _weak_primary(s, **kw)
            fits.append(stepwise("T", "Cm", d, config, controls=CONTROLS, maneuver=lab))
    return sum(f.term(name) is not None for f in fits), fits


@pytest.mark.parametrize("rule", ["effective", "robust"])
def test_primary_terms_are_tested_on_their_own(rule):
    """Cm's pitch damping made weak (true q_hat -0.225 instead of -15; 50 seeds of the long AR(1) maneuvers):
    tested on its own, as a term physics names before the search, q_hat is kept in at least 45 seeds
    (measured 48), against the best of 18 candidates (Bonferroni) in at most 40 (measured 34-36); a primary
    term whose true value is 0 (de) enters in at most 10 seeds on its own test (measured 6-7, a nominal 5 %
    with the colour correction's small excess) and in at most 4 with the factor (measured 2)."""
    weak = {"q_hat": -0.225, "de": -1.5}
    own, _ = _selected("q_hat", RegressionConfig(selection=rule), **weak)
    alike, _ = _selected("q_hat", RegressionConfig(selection=rule, primary_uncorrected=False), **weak)
    assert own >= 45 and alike <= 40, (own, alike)
    null = {"q_hat": -15.0, "de": 0.0}
    own, _ = _selected("de", RegressionConfig(selection=rule), **null)
    alike, _ = _selected("de", RegressionConfig(selection=rule, primary_uncorrected=False), **null)
    assert own <= 10 and alike <= 4, (own, alike)


def test_a_primary_term_is_not_favoured_where_the_fit_lacks_fit():
    """The weak pitch damping again, but each sample's estimation sigma of Cm a tenth of the residual noise (a
    lack of fit of about 10, above max_lack_of_fit 2: the coefficient is not the local linear function whose
    slope physics names): the fits select what testing every term alike selects, in every seed, and say so
    wherever the own test had chosen otherwise."""
    weak = {"q_hat": -0.225, "de": -1.5, "sigma_cm": 0.0004}
    _, own = _selected("q_hat", RegressionConfig(), **weak)
    _, alike = _selected("q_hat", RegressionConfig(primary_uncorrected=False), **weak)
    assert all(f.lack_of_fit > 2 for f in own)
    assert [{t.term.name for t in f.terms} for f in own] == [{t.term.name for t in f.terms} for f in alike]
    said = [f for f in own if "tested alike" in f.message]
    assert said and all("q_hat, de tested on their own" in f.message for f in said)


def test_maneuver_offsets_give_the_within_maneuver_slopes_of_maneuvers_at_different_trims():
    """Four maneuvers trimmed at alpha 0.07-0.13 rad whose Cm differ by an offset no regressor carries (a
    stabiliser trim, +0.015 per 0.03 rad of trim alpha): the pooled fit takes the offsets for slope
    (Cm_alpha biased by +0.5 against the truth's -0.8); with maneuver offsets the fit equals statsmodels'
    OLS with one dummy per maneuver on the same terms (values to 1e-9) and Cm_alpha is the truth's within
    3 SE; the message says so, the offsets' degrees of freedom come off s^2, and model.json keeps the
    setting (a file without it was made without offsets)."""
    from ebm.model import AeroModel, FrozenMap
    from ebm.subspaces import SubspaceGrid

    d, lab = _long_maneuvers(3, rho=0.5, sigma=0.002)
    trim = {"m0": -0.03, "m1": 0.0, "m2": 0.03, "m3": 0.0}
    shift = np.array([trim[m] for m in lab])
    d["alpha"] = d["alpha"] + shift
    d["Cm"] = d["Cm"] + TRUTH["alpha"] * shift + 0.5 * shift  # the offset: +0.015 per 0.03 rad
    pooled = stepwise("T", "Cm", d, RegressionConfig(), controls=CONTROLS, maneuver=lab)
    assert pooled.term("alpha").value - TRUTH["alpha"] > 10 * pooled.term("alpha").se
    fit = stepwise("T", "Cm", d, RegressionConfig(maneuver_offsets=True), controls=CONTROLS, maneuver=lab)
    a = fit.term("alpha")
    assert abs(a.value - TRUTH["alpha"]) < 3 * a.se, (a.value, a.se)
    assert "4 maneuvers, each with an offset of its own" in fit.message
    dummies = np.column_stack([(lab == m).astype(float) for m in sorted(trim)])
    X = np.column_stack([dummies] + [t.term(d) for t in fit.terms])
    ref = sm.OLS(d["Cm"], X).fit()
    assert np.allclose([t.value for t in fit.terms], ref.params[4:], rtol=1e-9, atol=1e-12)
    assert fit.s2 == pytest.approx(ref.mse_resid, rel=1e-9)
    assert fit.intercept == pytest.approx(float(np.mean(d["Cm"])), rel=1e-12)
    grid = SubspaceGrid(np.radians([-5.0, 25.0]), np.radians([0.0, 30.0]))
    model = AeroModel(grid, FrozenMap({("A1", "Cm"): fit}), "test", CONTROLS, RegressionConfig(maneuver_offsets=True))
    assert AeroModel.from_dict(model.to_dict()).config.maneuver_offsets is True
    old = model.to_dict()
    del old["regression"]["maneuver_offsets"]
    assert AeroModel.from_dict(old).config.maneuver_offsets is False
    with pytest.raises(RegressionError, match="maneuver_offsets"):
        RegressionConfig(maneuver_offsets="auto")
