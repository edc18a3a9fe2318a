"""Stepwise regression (Eqs. 37-41): agreement with statsmodels OLS, selection, forced terms, refusals."""
import numpy as np
import pytest
import statsmodels.api as sm

from ebm.regression import RegressionConfig, Term, design, ols, stepwise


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


def test_f_to_enter_controls_the_selection():
    """A weak term enters with a low F-to-enter and stays out with the default one."""
    d, rng = _data(n=1000)
    y = 5 * d["alpha"] + 0.0045 * d["p_hat"] + rng.normal(0, 0.001, 1000)  # p_hat's partial F is ~ 7
    loose = stepwise("A2", "CZ", {**d, "CZ": y}, RegressionConfig(f_enter=4.0, f_remove=3.0))
    strict = stepwise("A2", "CZ", {**d, "CZ": y})
    assert loose.term("p_hat") is not None and strict.term("p_hat") is None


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
