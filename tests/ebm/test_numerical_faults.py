"""Numerical faults (issue 10, item 2): a poorly excited maneuver, a filter that fails, a model whose
validation flight blows up.  Each is reported with what went wrong (and when), through the library and
the command line; none is a crash, a traceback or a wild coefficient."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ebm.builtin_aircraft import builtin_aircraft
from ebm.cli import main
from ebm.estimation import EstimationError, estimate
from ebm.flighttest import schweizer_2_32_aero, simulate_campaign
from ebm.flighttest.maneuvers import Schedule, campaign_programs
from ebm.flighttest.simulator import TruthModel
from ebm.io import write_maneuver_log
from ebm.model import AeroModel
from ebm.pipeline import run
from ebm.regression import RegressionConfig
from ebm.simulate import simulate_model
from ebm.validation import validate

TRUTH = schweizer_2_32_aero()
INPUTS = ("alpha", "beta", "p_hat", "q_hat", "r_hat", "alpha_dot_hat", "de", "da", "dr")


def _true_slope(data, coef, var, h=1e-5):
    """The truth model's derivative of ``coef`` by ``var`` averaged over the samples ``data``."""
    p = {k: np.asarray(data[k], dtype=float) for k in INPUTS}
    lo, hi = {**p, var: p[var] - h}, {**p, var: p[var] + h}
    return float(np.mean((getattr(TRUTH.coefficients(*(hi[k] for k in INPUTS)), coef)
                          - getattr(TRUTH.coefficients(*(lo[k] for k in INPUTS)), coef)) / (2 * h)))


@pytest.fixture(scope="module")
def quiet():
    """The first maneuver of the default campaign flown without its control input: a 28 s glide in which
    the pilot only holds the trim."""
    ac = builtin_aircraft()
    vs = TruthModel(ac, TRUTH).stall_speed(2200.0)
    p = campaign_programs(1, 0, vs, ac.controls)[0]
    q = dataclasses.replace(p, name="quiet", perturbation=Schedule(p.perturbation.t, 0.0 * p.perturbation.values))
    return simulate_campaign(programs=[q], seed=3).maneuvers[0]


def test_a_quiet_maneuver_gives_an_excitation_report_not_wild_coefficients(quiet):
    """Alpha truly moves by hundredths of a degree.  Unchecked, the regression publishes a dihedral
    derivative Cl_beta that the truth (-0.065/rad) puts more than 2 SE + 20 % away; checked, no
    derivative is published, every fit says by how much alpha and beta moved against their sigma,
    and the validation says why it did not fly."""
    ac = builtin_aircraft()
    assert np.degrees(np.std(quiet.truth["alpha"][quiet.log.t > 3.0])) < 0.1  # the truth: no excitation
    unchecked = run([quiet.log], ac, (), config=RegressionConfig(min_excitation=0.0))
    wild = []
    for (sid, coef), fit in unchecked.model.fits.items():
        for var in ("alpha", "beta"):
            t = fit.term(var) if coef in ("Cl", "Cm", "Cn") else None
            if t is not None:
                truth = _true_slope(unchecked.subspaces[sid].data, coef, var)
                if abs(t.value - truth) > 2 * t.se + 0.2 * abs(truth):
                    wild.append(f"{coef}_{var}")
    assert "Cl_beta" in wild, wild

    checked = run([quiet.log], ac, ())
    assert checked.model.fits
    for fit in checked.model.fits.values():
        assert fit.status == "poorly excited" and not fit.terms, fit
        assert "alpha varies by" in fit.message and "beta varies by" in fit.message and "deg" in fit.message
    assert set(checked.model.unfitted()) == {"CX", "CY", "CZ", "Cl", "Cm", "Cn"}
    v = checked.validation[0]
    assert v.stopped_at == pytest.approx(quiet.log.t[0]) and v.message.startswith("not flown")
    assert "poorly excited" in v.message


def test_a_quiet_glide_added_to_the_campaign_leaves_the_fits_as_they_were(quiet, default_campaign, default_run):
    """The glide's beta is uncertain by a degree (not separable from the vane bias): in the |beta| < 2 deg
    band its samples would pull Cl_beta and Cn_beta toward zero.  They are left out of the lateral fits,
    which equal those of the campaign without it, within 2 SE + 20 % of the truth."""
    from ebm.pipeline import run as run_pipeline

    with_glide = run_pipeline([m.log for m in default_campaign.maneuvers] + [quiet.log], default_campaign.aircraft,
                              holdout=["05-stall-1"])
    sid = next(s for (s, c), f in with_glide.model.fits.items()
               if c == "Cl" and f.status == "fitted" and "samples left out" in f.message and "01-quiet" in
               set(with_glide.subspaces[s].maneuver.tolist()))
    for coef in ("Cl", "Cn"):
        got, ref = with_glide.model.fits[(sid, coef)], default_run.model.fits[(sid, coef)]
        assert got.term("beta").value == pytest.approx(ref.term("beta").value, rel=1e-9), coef
        truth = _true_slope(with_glide.subspaces[sid].data, coef, "beta")
        assert abs(got.term("beta").value - truth) <= 2 * got.term("beta").se + 0.2 * abs(truth), (coef, truth)


def test_a_maneuver_that_excites_alpha_only_leaves_beta_out_and_gets_alpha_right():
    """An elevator maneuver: alpha moves by a degree, beta by hundredths.  The fits keep alpha (Cm_alpha
    within 2 SE + 20 % of the truth), leave beta and every term with it out, and say so."""
    c = simulate_campaign(n_maneuvers=1, seed=0)
    result = run([c.maneuvers[0].log], c.aircraft, ())
    cm = [(sid, f) for (sid, coef), f in result.model.fits.items() if coef == "Cm" and f.status == "fitted"]
    assert cm
    for sid, f in cm:
        assert f.term("alpha") is not None and f.term("beta") is None, f
        assert not any("beta" in t.term.factors for t in f.terms)
        assert "beta varies by" in f.message and "left out" in f.message
        truth = _true_slope(result.subspaces[sid].data, "Cm", "alpha")
        assert abs(f.term("alpha").value - truth) <= 2 * f.term("alpha").se + 0.2 * abs(truth), (sid, f.term("alpha"), truth)
    assert not result.model.unfitted()


def test_ebm_run_on_a_quiet_maneuver_reports_and_exits_1_keeping_the_results(quiet, tmp_path, capsys):
    """One stderr line saying the model cannot be flown and why, no traceback, exit 1, and the results
    folder written with each subspace's reason."""
    logs = tmp_path / "logs"
    logs.mkdir()
    write_maneuver_log(logs / "quiet.csv", quiet.log)
    out = tmp_path / "out"
    code = main(["run", "--aircraft", "schweizer-2-32", str(logs), "--out", str(out), "--no-diagnose", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" not in err
    assert "the model has no fit for CX, CY, CZ, Cl, Cm, Cn in any subspace (poorly excited)" in err
    fits = [f for ss in json.loads((out / "coefficients.json").read_text())["subspaces"]
            for f in ss["coefficients"].values()]
    assert fits and all(f["status"] == "poorly excited" and "alpha varies by" in f["message"] for f in fits)
    val = json.loads((out / "validation.json").read_text())
    assert val["maneuvers"][0]["message"].startswith("not flown")
    model = json.loads((out / "model.json").read_text())
    assert model["regression"]["min_excitation"] == RegressionConfig().min_excitation
    assert AeroModel.from_dict(model).config.min_excitation == RegressionConfig().min_excitation


def test_a_filter_driven_to_overflow_is_stopped_with_its_time(default_campaign, tmp_path, capsys):
    """A 1e30 m/s^2 spike in az (an ADC fault) drives the filter's state beyond floating point: the filter
    stops, and the error names the maneuver and the time; `ebm estimate` says so in one line, exit 1."""
    m = default_campaign.maneuvers[0].log
    k = 300
    chans = {c: np.array(v, dtype=float) for c, v in m.channels.items()}
    chans["az"][k] = 1e30
    bad = dataclasses.replace(m, channels=chans)
    with pytest.raises(EstimationError) as e:
        estimate(bad, default_campaign.aircraft)
    msg = str(e.value)
    assert msg.startswith(f"{m.name}: the filter failed") and "not finite" in msg
    t_reported = float(msg.split("t = ")[1].split(" s")[0])
    assert m.t[k] <= t_reported <= m.t[k + 1] + 1e-9  # the sample of the spike or the propagation right after it

    logs = tmp_path / "logs"
    logs.mkdir()
    write_maneuver_log(logs / f"{m.name}.csv", bad)
    code = main(["estimate", "--aircraft", "schweizer-2-32", str(logs), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "filter failed" in ln]
    assert len(lines) == 1 and f"t = {t_reported:.3f} s" in lines[0], err


def _unstable(model: AeroModel, cm_alpha: float) -> AeroModel:
    """``model`` with Cm_alpha set to ``cm_alpha`` [1/rad] in every subspace (statically unstable when positive)."""
    fits = {}
    for key, f in model.fits.items():
        if key[1] == "Cm" and f.term("alpha") is not None:
            f = dataclasses.replace(f, terms=tuple(dataclasses.replace(t, value=cm_alpha) if t.term.name == "alpha" else t
                                                   for t in f.terms))
        fits[key] = f
    return dataclasses.replace(model, fits=type(model.fits)(fits), _cache=None)  # not the compiled original


def test_a_model_whose_flight_blows_up_is_reported_with_the_time(default_run, default_campaign):
    """With Cm_alpha = +30/rad in every subspace (the truth's is about -0.7; each local slope is clamped at
    the edges of its data, so it takes a steep one) the aircraft pitches away: the validation flight stops
    where it leaves the envelope, says when, and the metrics cover the part it flew."""
    model = _unstable(default_run.model, 30.0)
    sh = default_run.smoothed[0]
    sim = simulate_model(model, default_campaign.aircraft, sh)
    assert sim.stopped_at is not None and sh.t[0] < sim.stopped_at < sh.t[-1]
    assert f"after t = {sim.stopped_at:.2f} s" in sim.message and "left the envelope" in sim.message
    flown = sh.t <= sim.stopped_at
    assert np.isfinite(sim.x[flown]).all() and np.isnan(sim.x[~flown]).all()
    # where it stopped is where the physics says: alpha beyond 90 deg or the airspeed gone, just after
    S = sh.layout
    last = sim.x[flown][-1]
    u, v, w = last[S.VEL]
    assert abs(np.degrees(np.arctan2(w, u))) > 45 or np.sqrt(u * u + v * v + w * w) < 10, last[S.VEL]
    val = validate(sim, sh.maneuver)
    assert val.stopped_at == sim.stopped_at and val.message == sim.message
    az = val.channel("az")
    assert 0 < az.samples <= int(flown.sum()) and np.isfinite(az.theil)
    # the same model through the reference Python loop stops at the same time
    ref = simulate_model(model, default_campaign.aircraft, sh, reference=True)
    assert ref.stopped_at == sim.stopped_at
