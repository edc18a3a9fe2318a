"""Coefficients, subspace sorting, and the identified model: continuity, symmetry, files."""
import json

import numpy as np
import pytest

from ebm.coefficients import body_to_wind, coefficient_history, wind_to_body
from ebm.model import AeroModel, ModelError
from ebm.regression import Fit, Term, TermFit
from ebm.subspaces import SubspaceGrid, fold
from ebm.frozen import FrozenMap


def test_body_to_wind_inverts_wind_to_body():
    """(CL, CD, CC) -> body -> wind returns the input at any alpha, beta."""
    rng = np.random.default_rng(0)
    CL, CD, CC, a, b = rng.normal(size=5), rng.uniform(0, 0.5, 5), rng.normal(size=5), rng.uniform(-0.3, 0.9, 5), rng.uniform(-0.5, 0.5, 5)
    back = body_to_wind(*wind_to_body(CL, CD, CC, a, b), a, b)
    assert np.allclose(back, (CL, CD, CC), atol=1e-14)
    # against scipy's rotations: the wind axes are the body axes turned by -alpha about y, then beta about
    # the new z (x_w = (cos a cos b, sin b, sin a cos b) in body axes); the force is (-CD, CC, -CL) in them
    from scipy.spatial.transform import Rotation

    for k in range(5):
        R_bw = Rotation.from_euler("YZ", [-a[k], b[k]]).as_matrix()  # columns: the wind axes in body axes
        assert np.allclose(np.array(wind_to_body(CL[k], CD[k], CC[k], a[k], b[k])), R_bw @ [-CD[k], CC[k], -CL[k]],
                           atol=1e-14)


def test_coefficient_history_matches_the_truth(default_campaign):
    """Coefficients from the smoothed history of a stall: CL, CD, Cm, Cl, Cn errors against the presampled truth."""
    from ebm.estimation import estimate
    from ebm.flighttest.campaign import presampled_truth

    c = default_campaign
    m = c.maneuvers[4]
    ch = coefficient_history(estimate(m.log, c.aircraft), c.aircraft)
    truth = presampled_truth(c, m)
    for name, tol in (("CL", 0.01), ("CD", 0.01), ("Cm", 0.01), ("Cl", 0.002), ("Cn", 0.002), ("alpha", 0.002), ("q_hat", 1e-3)):
        assert np.sqrt(np.mean((ch[name] - truth[name]) ** 2)) < tol, name
    assert np.median(ch["sigma_CZ"]) < 0.01 and set(ch.controls) == {"de", "da", "dr"}


def test_folding_mirrors_the_lateral_quantities_only():
    """beta < 0 samples get beta, p_hat, r_hat, da, dr, CY, Cl, Cn negated; CZ, Cm, alpha, q_hat, de kept."""
    d = {k: np.array([1.0, 2.0]) for k in ("alpha", "p_hat", "q_hat", "r_hat", "de", "da", "dr", "CY", "CZ", "Cl", "Cm", "Cn")}
    d["beta"] = np.array([0.1, -0.1])
    f = fold(d)
    for k in ("beta", "p_hat", "r_hat", "da", "dr", "CY", "Cl", "Cn"):
        assert f[k][0] == d[k][0] and f[k][1] == -d[k][1], k
    for k in ("alpha", "q_hat", "de", "CZ", "Cm"):
        assert np.array_equal(f[k], d[k]), k


def _grid():
    from ebm.aircraft import SubspaceConfig

    return SubspaceGrid.from_config(SubspaceConfig())


def _linear_fit(sid, coef, c0, slope_alpha, alpha_mean, extra=()):
    terms = [TermFit(Term("alpha", ("alpha",), (alpha_mean,), ()), slope_alpha, 0.01, 100.0),
             TermFit(Term("beta", ("beta",), (0.0,), ()), 0.0, 0.01, 0.0), *extra]
    return Fit(coef, sid, "fitted", 100, c0, 0.001, tuple(terms), 0.99, 1e-4, 2.0)


def _toy_model():
    """CZ linear in alpha in every subspace with a different slope per column; Cl = -0.7 p_hat."""
    g = _grid()
    fits = {}
    a_c = 0.5 * (g.alpha_edges[:-1] + g.alpha_edges[1:])
    for i in range(5):
        for j in range(10):
            sid = g.subspace_id(i, j)
            for coef in ("CX", "CY", "CZ", "Cm", "Cn"):
                fits[(sid, coef)] = _linear_fit(sid, coef, -5.0 * a_c[j] if coef == "CZ" else 0.0, -5.0 - 0.3 * j, a_c[j])
            fits[(sid, "Cl")] = _linear_fit(sid, "Cl", 0.0, 0.0, a_c[j], (TermFit(Term("p_hat", ("p_hat",), (0.0,), ()), -0.7, 0.01, 100.0),))
    return AeroModel(g, FrozenMap(fits), "toy", ("de", "da", "dr"))


def test_the_model_is_continuous_across_subspace_borders():
    """Sweeping alpha through every border and centre, CZ has no jump (steps shrink with the sweep step)."""
    m = _toy_model()
    for step in (1e-3, 1e-4):
        a = np.arange(-0.03, 0.52, step)
        n = a.size
        C = m.evaluate({"alpha": a, "beta": np.full(n, 0.05), "p_hat": np.zeros(n)})["CZ"]
        jump = np.max(np.abs(np.diff(C)))
        assert jump < 8.0 * step  # |dCZ/dalpha| <= ~8 here
    # and at a border it blends: halfway between two centres both neighbours count equally
    g = m.grid
    a_c = 0.5 * (g.alpha_edges[:-1] + g.alpha_edges[1:])
    mid = 0.5 * (a_c[3] + a_c[4])
    v = m.evaluate({"alpha": mid, "beta": 0.0, "p_hat": 0.0})["CZ"][0]
    own3 = -5.0 * a_c[3] + (-5.0 - 0.9) * (mid - a_c[3])
    own4 = -5.0 * a_c[4] + (-5.0 - 1.2) * (mid - a_c[4])
    assert v == pytest.approx(0.5 * (own3 + own4))


def test_negative_sideslip_mirrors_the_lateral_coefficients():
    """Cl at (-beta, -p_hat) is minus Cl at (beta, p_hat): the fold is applied on evaluation."""
    m = _toy_model()
    a = m.evaluate({"alpha": 0.1, "beta": 0.1, "p_hat": 0.02})
    b = m.evaluate({"alpha": 0.1, "beta": -0.1, "p_hat": -0.02})
    assert a["Cl"][0] == pytest.approx(-0.7 * 0.02) and b["Cl"][0] == pytest.approx(-a["Cl"][0])
    assert b["CZ"][0] == pytest.approx(a["CZ"][0])


def test_missing_variables_and_bad_files_are_clear_errors():
    """Evaluating without p_hat names it; a file of another format is refused naming the key."""
    m = _toy_model()
    with pytest.raises(ModelError, match="p_hat"):
        m.evaluate({"alpha": 0.1, "beta": 0.0})
    with pytest.raises(ModelError, match="format"):
        AeroModel.from_dict({"format": "other"})
    with pytest.raises(ModelError, match="not a valid model file"):
        AeroModel.from_dict({"format": "ebm-model/1"})


@pytest.fixture(scope="module")
def identified(default_run):
    """The model identified from the default campaign (one stall held out), and its subspace samples."""
    return default_run.model, default_run.subspaces


def test_model_json_round_trip_and_single_point_evaluation_agree(identified, tmp_path):
    """model.json reads back to the same coefficients; evaluate_one equals evaluate at random points."""
    model, _ = identified
    path = tmp_path / "model.json"
    path.write_text(json.dumps(model.to_dict()))
    back = AeroModel.from_dict(json.loads(path.read_text()))
    rng = np.random.default_rng(1)
    n = 300
    pts = {"alpha": rng.uniform(-0.05, 0.55, n), "beta": rng.uniform(-0.3, 0.3, n), "p_hat": rng.normal(0, 0.03, n),
           "q_hat": rng.normal(0, 0.01, n), "r_hat": rng.normal(0, 0.03, n), "alpha_dot_hat": rng.normal(0, 0.005, n),
           "de": rng.normal(0, 0.1, n), "da": rng.normal(0, 0.1, n), "dr": rng.normal(0, 0.1, n)}
    a, b = model.evaluate(pts), back.evaluate(pts)
    for k in a:
        assert np.allclose(a[k], b[k], rtol=1e-12, atol=1e-14), k
    for i in range(0, n, 30):
        one = model.evaluate_one({k: float(v[i]) for k, v in pts.items()})
        for k in one:
            assert one[k] == pytest.approx(a[k][i], rel=1e-12, abs=1e-14)


def test_model_json_keeps_the_colour_corrected_errors_and_the_rule(tmp_path):
    """model.json (written and read by ebm.io) keeps each term's corrected and nominal standard errors, the
    fit's residual colour (runs, tau, n_eff, lags) and selection rule, and the regression settings; a file
    without those keys reads as the nominal rule with NaN for them."""
    from ebm.io import load_model, write_json
    from ebm.model import identify
    from ebm.regression import RegressionConfig

    class _History:  # what identify reads of a CoefficientHistory
        def __init__(self, name, data):
            self.maneuver, self.data, self.n = name, data, len(data["t"])

    rng = np.random.default_rng(4)
    histories = []
    for m in range(3):
        n = 400
        d = {"t": 0.04 * np.arange(n), "alpha": 0.07 + 0.01 * np.cumsum(rng.normal(0, 0.05, n)) / 3,
             "beta": 0.01 + 0.005 * np.sin(np.arange(n) / 30 + m)}
        for j, k in enumerate(("p_hat", "q_hat", "r_hat", "alpha_dot_hat", "de", "da", "dr")):
            d[k] = 0.01 * np.sin(np.arange(n) / (20 + 5 * m + j) + j)
        smooth = np.convolve(rng.normal(0, 1, n + 40), np.ones(41) / 41, mode="valid")
        for c in ("CX", "CY", "CZ", "Cl", "Cm", "Cn"):
            d[c] = 0.1 * d["alpha"] - 2.0 * d["q_hat"] + 0.002 * smooth
        histories.append(_History(f"m{m}", d))
    config = RegressionConfig(selection="pse", lag_factor=4.0, covariance="hac")
    model, _ = identify(histories, _grid(), ("de", "da", "dr"), config)
    fits = [f for f in model.fits.values() if f.status == "fitted"]
    assert fits and all(f.selection == "pse" and f.runs >= 3 and f.tau > 1 for f in fits)
    path = write_json(tmp_path / "model.json", model.to_dict())
    back = load_model(path)
    assert back.config == config
    for key, f in model.fits.items():
        g = back.fits[key]
        assert (g.selection, g.runs, g.lags) == (f.selection, f.runs, f.lags)
        assert g.tau == pytest.approx(f.tau, rel=1e-12) and g.n_eff == pytest.approx(f.n_eff, rel=1e-12)
        assert g.intercept_se_nominal == pytest.approx(f.intercept_se_nominal, rel=1e-12, nan_ok=True)
        for s, t in zip(f.terms, g.terms):
            assert t.se == pytest.approx(s.se, rel=1e-12) and t.se_nominal == pytest.approx(s.se_nominal, rel=1e-12)
            assert t.se != t.se_nominal
    old = model.to_dict()
    for k in ("selection", "alpha_enter", "alpha_remove", "lag_factor", "covariance"):
        del old["regression"][k]
    for f in old["fits"]:
        for k in ("intercept_se_nominal", "selection", "runs", "tau", "n_eff", "lags"):
            del f[k]
        for t in f["terms"]:
            del t["se_nominal"]
    legacy = AeroModel.from_dict(old)
    assert legacy.config.selection == "nominal"
    assert all(np.isnan(t.se_nominal) and np.isnan(f.tau) for f in legacy.fits.values() for t in f.terms)
