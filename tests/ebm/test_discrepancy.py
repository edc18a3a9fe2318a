"""The statistics that locate a mismatch, against analytic answers and scipy."""
from types import SimpleNamespace

import numpy as np
from scipy import stats

from ebm.diagnosis import pooled_improvement
from ebm.discrepancy import effective_factor, innovation_windows
from ebm.hypotheses import advance, filter_nll

from .synthetic_fits import cubic_roll_damping


def test_effective_factor_of_an_ar1_process_is_its_integrated_autocorrelation():
    """AR(1) with phi = 0.5: 1 + 2 sum phi^k = (1 + phi) / (1 - phi) = 3 (lags 1-10: 2.998)."""
    rng = np.random.default_rng(0)
    e = rng.normal(size=200_000)
    z = np.empty_like(e)
    z[0] = e[0]
    for k in range(1, e.size):
        z[k] = 0.5 * z[k - 1] + e[k]
    assert abs(effective_factor(z, lags=10) - 2.998) < 0.05
    assert abs(effective_factor(rng.normal(size=100_000)) - 1.0) < 0.05


def test_innovation_windows_find_a_segment_of_tripled_variance_and_nothing_in_white_noise():
    rng = np.random.default_rng(1)
    t = np.arange(0, 30, 0.05)
    z = rng.normal(size=t.size)
    assert innovation_windows(t, z, significance=1e-3) == []
    z[(t >= 12) & (t < 15)] *= 3.0
    w = innovation_windows(t, z, significance=1e-3)
    assert len(w) == 1 and 11.0 <= w[0][0] <= 13.0 and 14.0 <= w[0][1] <= 16.0


def test_filter_nll_equals_the_gaussian_log_likelihood_of_scipy():
    """-sum log N(nu; 0, D) = filter_nll + n_used/2 log(2 pi), with channels missing at some samples."""
    rng = np.random.default_rng(2)
    N, m = 40, 3
    A = rng.normal(size=(N, m, m))
    D = A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(m)
    nu = rng.normal(size=(N, m))
    used = rng.random((N, m)) > 0.2
    fr = SimpleNamespace(t=np.arange(N) * 0.05, D=D, innovation=nu, used=used)
    ref = 0.0
    for k in range(N):
        u = used[k]
        if u.any():
            ref -= stats.multivariate_normal(np.zeros(u.sum()), D[k][np.ix_(u, u)]).logpdf(nu[k][u])
    assert abs(filter_nll(fr) + 0.5 * used.sum() * np.log(2 * np.pi) - ref) < 1e-9


def test_advance_is_an_exact_fractional_delay_that_keeps_the_noise_variance():
    t = np.arange(0.0, 28.0, 0.05)
    x = np.sin(2 * np.pi * 0.7 * t) + 0.3 * t
    want = np.sin(2 * np.pi * 0.7 * (t + 0.037)) + 0.3 * (t + 0.037)
    assert np.max(np.abs(advance(t, x, 0.037) - want)[20:-20]) < 1e-3
    n = np.random.default_rng(3).normal(size=t.size)
    assert abs(np.var(advance(t, n, 0.012)) / np.var(n) - 1.0) < 0.01  # interpolation would give 0.63
    gap = x.copy()
    gap[100:105] = np.nan
    out = advance(t, gap, 0.02)
    assert np.isnan(out[100:105]).all() and np.isfinite(out[:100]).all()


def test_pooled_improvement_counts_the_mismatch_beyond_the_noise():
    sig = {"a": 1.0, "b": 1.0}
    # a: excess sqrt(4 - 1) -> 0, b at its noise both times: everything beyond the noise removed
    assert pooled_improvement({"a": 2.0, "b": 1.0}, {"a": 1.0, "b": 1.0}, sig) == 1.0
    # excess^2 3 -> 0.69 (1.3^2 - 1): 1 - sqrt(0.69 / 3)
    assert abs(pooled_improvement({"a": 2.0}, {"a": 1.3}, sig) - (1 - np.sqrt(0.69 / 3))) < 1e-12
    assert pooled_improvement({"a": 1.0}, {"a": 0.9}, sig) == 0.0  # nothing beyond the noise to remove
    assert pooled_improvement({"a": 1.0}, {"a": 2.0}, sig) < 0
    assert pooled_improvement({"a": 2.0}, {"a": 3.0}, sig) < 0


def test_held_out_sets_pool_by_their_sample_counts():
    """Two held-out sets of 100 and 300 samples with RMS 1 and 2: the pooled RMS is sqrt((100 + 1200) / 400)."""
    from ebm.diagnosis import _pool
    from ebm.hypotheses import HeldOut

    a = HeldOut({"Cm": 1.0}, {"Cm": 0.5}, count={"Cm": 100})
    b = HeldOut({"Cm": 2.0}, {"Cm": 1.0}, count={"Cm": 300})
    empty = HeldOut({"Cm": float("nan")}, {"Cm": float("nan")}, count={"Cm": 0})
    rms, noise = _pool([a, b, empty])
    assert abs(rms["Cm"] - np.sqrt(1300 / 400)) < 1e-12
    assert abs(noise["Cm"] - np.sqrt((25 + 300) / 400)) < 1e-12


def test_the_sparse_search_names_the_term_a_fit_lacks():
    """A roll moment with a cubic roll damping, Cl = -0.1 beta - 0.4 p_hat + 40 p_hat^3 + noise, fitted with
    the default candidates (no cube): lack of fit; the search of its residual puts p_hat^3 first, with the
    coefficient 40 within 10 %, and leaves the residual at the noise."""
    from types import SimpleNamespace

    from ebm.diagnosis import residual_structure
    from ebm.discrepancy import Evidence
    from ebm.regression import RegressionConfig, stepwise

    d = cubic_roll_damping()
    n = d["Cl"].size
    d["sigma_Cl"] = np.full(n, 0.001)
    # the search is what is tested, on the fit the 'nominal' rule makes (alpha, beta, p_hat and da): under the
    # default rule these i.i.d. samples (no times: every sample its own run) also admit beta*p_hat at F 10,
    # which the lack of fit, growing with p_hat, makes look significant, and which takes part of the cube
    fit = stepwise("C3", "Cl", d, RegressionConfig(selection="nominal"), controls=("da",))
    assert fit.lack_of_fit > 2.0
    result = SimpleNamespace(model=SimpleNamespace(fits={("C3", "Cl"): fit}),
                             subspaces={"C3": SimpleNamespace(data=d)})
    found = residual_structure(result, Evidence("modeling", "lack-of-fit", fit.lack_of_fit, 0.0, "", subspaces=("C3",),
                                                channels=("Cl",)))
    name, value, F = found.terms[0]
    assert name == "p_hat*p_hat*p_hat" and abs(value - 40.0) < 4.0, found
    assert found.lack_of_fit_after < 1.3 and found.lack_of_fit_before == fit.lack_of_fit


def test_innovations_that_follow_an_unused_log_channel_are_located_and_independent_ones_are_not():
    """ax innovations that carry a thrust channel the model does not use are located as a correlation
    with that channel; a second channel, as strongly autocorrelated but independent, is not (Bartlett's
    variance of the correlation of two autocorrelated series keeps it from passing for evidence)."""
    from types import SimpleNamespace

    from ebm.builtin_aircraft import builtin_aircraft
    from ebm.discrepancy import LocateConfig, _correlations
    from ebm.maneuver import Maneuver

    ac = builtin_aircraft("schweizer-2-32")
    rng = np.random.default_rng(5)
    n = 600
    t = np.arange(n) * 0.05

    def ar1(phi):
        x = np.zeros(n)
        e = rng.normal(size=n)
        for k in range(1, n):
            x[k] = phi * x[k - 1] + e[k]
        return x / x.std()

    flagged = {"thrust": 0, "flap": 0}
    for _ in range(20):
        thrust, flap = ar1(0.97), ar1(0.97)
        m = Maneuver("m", t, {"thrust": thrust, "flap": flap}, {"thrust": "N", "flap": ""})
        innov = np.column_stack([0.6 * thrust + rng.normal(size=n), rng.normal(size=n)])
        sh = SimpleNamespace(name="m", maneuver=m, channels=("ax", "ay"), innovation=innov,
                             innovation_sigma=np.ones((n, 2)))
        found = _correlations(SimpleNamespace(smoothed=[sh], diverged=[], histories=(), aircraft=ac), LocateConfig())
        for e in found:
            assert e.channels == ("ax",), e
            flagged["thrust" if "'thrust'" in e.description else "flap"] += 1
    assert flagged["thrust"] == 20 and flagged["flap"] == 0, flagged
