"""Modeling and validation on the default synthetic campaign against the simulator's truth (issue 4 acceptance)."""
import json

import numpy as np
import pytest

from ebm.flighttest import schweizer_2_32_aero

TRUTH = schweizer_2_32_aero()
INPUTS = ("alpha", "beta", "p_hat", "q_hat", "r_hat", "alpha_dot_hat", "de", "da", "dr")


def _truth(points, coef):
    p = {k: np.asarray(points[k], dtype=float) for k in INPUTS}
    co = TRUTH.coefficients(*(p[k] for k in INPUTS))
    return getattr(co, coef)


def _true_slope(data, coef, var, h=1e-5):
    """The truth's derivative with respect to ``var``, averaged over a subspace's samples (what a local
    linear term estimates)."""
    lo = {k: np.asarray(data[k]) for k in INPUTS}
    hi = dict(lo)
    lo = {**lo, var: lo[var] - h}
    hi = {**hi, var: hi[var] + h}
    return float(np.mean((_truth(hi, coef) - _truth(lo, coef)) / (2 * h)))


def test_static_coefficients_at_subspace_centres_match_the_truth(default_run):
    """Every subspace with >= 50 samples: CL within 0.05, Cm within 0.02, CD within 10 % of the truth at its centre."""
    model = default_run.model
    checked = 0
    for sid, ss in default_run.subspaces.items():
        if ss.n < 50:
            continue
        a, b = ss.centre
        pt = {"alpha": a, "beta": b, "p_hat": 0.0, "q_hat": 0.0, "r_hat": 0.0, "alpha_dot_hat": 0.0,
              **{c: float(np.mean(ss.data[c])) for c in ("de", "da", "dr")}}
        m = model.evaluate(pt)
        assert abs(m["CL"][0] - _truth(pt, "CL")) < 0.05, sid
        assert abs(m["Cm"][0] - _truth(pt, "Cm")) < 0.02, sid
        assert abs(m["CD"][0] / _truth(pt, "CD") - 1.0) < 0.10, sid
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("coef,var,share", [
    ("Cm", "q_hat", 0.8), ("Cm", "de", 0.8), ("Cl", "da", 0.8), ("Cn", "beta", 0.8), ("Cn", "dr", 0.8),
])
def test_derivatives_lie_within_2_se_plus_20_percent_of_the_truth(default_run, coef, var, share):
    """Where the term is selected, |estimate - truth| <= 2 SE + 20 % |truth| in the stated share of subspaces."""
    hits, total = _derivative_hits(default_run, coef, var, lambda fit: True)
    assert total >= 8 and hits / total >= share, (hits, total)


def _derivative_hits(run, coef, var, keep):
    hits = total = 0
    for (sid, c), fit in run.model.fits.items():
        if c != coef or fit.status != "fitted" or fit.term(var) is None or not keep(fit):
            continue
        t = fit.term(var)
        truth = _true_slope(run.subspaces[sid].data, coef, var)
        hits += abs(t.value - truth) <= 2 * t.se + 0.2 * abs(truth)
        total += 1
    return hits, total


def test_roll_damping_where_the_fit_is_adequate_and_what_lack_of_fit_means(default_run):
    """Cl_p: within 2 SE + 20 % of the truth in >= 80 % of the adequate fits that select it.

    The truth's Cl_p steps from -0.56 to +0.25 between 10 and 15 deg of alpha; in the subspaces it crosses,
    no local polynomial describes Cl, and the fit is flagged (lack of fit).  There the estimate is what a
    regression on the *exact* coefficients with the same terms gives (within 2 SE): the estimation lost
    nothing, the misfit is the local model's, and the flag is what tells the user.
    """
    hits, total = _derivative_hits(default_run, "Cl", "p_hat", lambda fit: fit.adequate)
    assert total >= 6 and hits / total >= 0.8, (hits, total)
    flagged = 0
    for (sid, c), fit in default_run.model.fits.items():
        if c != "Cl" or fit.status != "fitted" or fit.term("p_hat") is None or fit.adequate:
            continue
        data = default_run.subspaces[sid].data
        X = np.column_stack([np.ones(fit.n)] + [t.term(data) for t in fit.terms])
        exact = np.linalg.lstsq(X, _truth(data, "Cl"), rcond=None)[0]
        k = 1 + [t.term.name for t in fit.terms].index("p_hat")
        assert abs(fit.terms[k - 1].value - exact[k]) <= 2 * fit.terms[k - 1].se, sid
        assert "lack of fit" in fit.message
        flagged += 1
    assert flagged >= 1


def test_the_papers_trends_show(default_run):
    """Cm_q and Cm_de weaken with alpha (low alpha vs past 14 deg) and Cl_p is positive in some post-stall subspace."""
    def values(coef, term, lo, hi):
        out = []
        for (sid, c), fit in default_run.model.fits.items():
            t = fit.term(term) if c == coef and fit.status == "fitted" else None
            if t is not None and lo <= np.degrees(np.mean(default_run.subspaces[sid].data["alpha"])) < hi:
                out.append(t.value)
        return np.array(out)

    assert np.mean(values("Cm", "q_hat", -5, 8)) < np.mean(values("Cm", "q_hat", 14, 35)) < 0
    assert np.mean(values("Cm", "de", -5, 8)) < np.mean(values("Cm", "de", 14, 35)) < 0
    post = values("Cl", "p_hat", 15, 35)
    assert post.size and post.max() > 0.1 and np.mean(values("Cl", "p_hat", -5, 8)) < -0.5


def test_validation_theil_coefficients(default_run):
    """Theil U of a_z and q_dot: below 0.2 on the elevator pumping, below 0.35 on the held-out stall; and,
    since a_z sits near -g where even a constant prediction scores a small Theil U, R^2 about the
    measured mean: a_z and q_dot above 0.9 on the elevator pumping (measured 0.995, 0.944), a_z, q_dot
    and q above 0.8 on the held-out stall (0.908, 0.952, 0.891)."""
    v = {x.maneuver: x for x in default_run.validation}
    elev, stall = v["01-elevator-pumping"], v["05-stall-1"]
    assert not elev.held_out and stall.held_out and stall.stopped_at is None
    for ch in ("az", "qdot"):
        assert elev.channel(ch).theil < 0.2, ch
        assert stall.channel(ch).theil < 0.35, ch
        assert elev.channel(ch).r2 > 0.9, ch
    for ch in ("az", "qdot", "q"):
        assert stall.channel(ch).r2 > 0.8, ch
    assert "05-stall-1" not in {m for ss in default_run.subspaces.values() for m in ss.maneuver.tolist()}


def test_results_folder_has_every_file(default_run, tmp_path):
    """write_run leaves smoothed/, innovations/, model.json, coefficients.json, validation.json and figures 1-10."""
    from ebm.io import load_model, write_run

    write_run(tmp_path, default_run)
    for name in ("model.json", "coefficients.json", "validation.json"):
        assert (tmp_path / name).exists()
    assert len(list((tmp_path / "smoothed").glob("*.csv"))) == 16 and len(list((tmp_path / "innovations").glob("*.csv"))) == 16
    figs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert len(figs) == 11 and figs[0].startswith("fig01a") and figs[-1].startswith("fig10")
    coeffs = json.loads((tmp_path / "coefficients.json").read_text())
    b4 = next(s for s in coeffs["subspaces"] if s["id"] == "B4")
    assert b4["alpha_deg"] == [8.0, 11.0] and b4["beta_deg"] == [2.0, 5.0] and b4["samples"] > 0
    cm = b4["coefficients"]["Cm"]
    assert {"term", "value", "se", "partial_f", "regressor_means"} <= set(cm["terms"][0]) and "r2" in cm and "s2" in cm
    model = load_model(tmp_path / "model.json")
    pt = {"alpha": 0.1, "beta": 0.05, "p_hat": 0.0, "q_hat": 0.0, "r_hat": 0.0, "de": 0.0, "da": 0.0, "dr": 0.0}
    assert model.evaluate(pt)["CL"][0] == pytest.approx(default_run.model.evaluate(pt)["CL"][0], rel=1e-12)
    header = [l for l in (tmp_path / "smoothed" / "05-stall-1.csv").read_text().splitlines() if not l.startswith("#")][0]
    for col in ("CX [-]", "Cn [-]", "CL [-]", "CD [-]", "p_hat [-]", "sigma_Cm [-]", "alpha [rad]"):
        assert col in header
