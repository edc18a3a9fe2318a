"""The hypothesis library: the augmentations' physics against textbook answers, and their fits recovering a
concealed effect from synthetic flights (and finding nothing where there is none)."""
import numpy as np
import pytest

from ebm.coefficients import coefficient_history
from ebm.estimation import estimate, tuning_for
from ebm.flighttest import simulate_campaign
from ebm.flighttest.effects import make_effect
from ebm.hypotheses import Context, EngineGyro, VaneLag


@pytest.fixture(scope="module")
def clean():
    return simulate_campaign(n_maneuvers=6, seed=3)


def _smoothed(campaign):
    ac = campaign.aircraft
    return {m.log.name: estimate(m.log, ac, tuning_for(ac)) for m in campaign.maneuvers}


def test_recomputed_moments_carry_eulers_gyroscopic_term(clean):
    """M = I omega_dot + omega x (I omega + h): an engine angular momentum H along x_b changes the
    aerodynamic moments by (0, H r, -H q), i.e. Cm by H r / (qbar S c), Cn by -H q / (qbar S b), Cl not;
    the same aircraft reproduces the filter's own coefficients."""
    ac = clean.aircraft
    sh = estimate(clean.maneuvers[1].log, ac, tuning_for(ac))
    base = coefficient_history(sh, ac)
    same = coefficient_history(sh, ac, ac)
    for c in ("CX", "CZ", "Cl", "Cm", "Cn"):
        assert np.allclose(same[c], base[c], rtol=0, atol=1e-12)
    H = 1500.0
    withH = coefficient_history(sh, ac, ac.replace(engine_angular_momentum=(H, 0.0, 0.0)))
    p, q, r = sh.x[:, sh.layout.RATES].T
    qS = base["qbar"] * ac.wing_area
    assert np.allclose(withH["Cm"] - base["Cm"], H * r / (qS * ac.chord), rtol=1e-9, atol=1e-12)
    assert np.allclose(withH["Cn"] - base["Cn"], -H * q / (qS * ac.span), rtol=1e-9, atol=1e-12)
    assert np.allclose(withH["Cl"], base["Cl"], rtol=0, atol=1e-12)


def test_vane_lag_is_recovered_and_absent_where_there_is_none(clean):
    lagged = simulate_campaign(n_maneuvers=6, seed=3, effects=[make_effect("vane-lag", tau=0.08)])
    H = VaneLag()
    for campaign, truth in ((lagged, 0.08), (clean, 0.0)):
        mans = [m.log for m in campaign.maneuvers]
        ctx = Context(campaign.aircraft, [mans[1], mans[3]], [mans[4]], {})
        fit = H.fit(ctx)
        tau = fit.parameters()["tau"]["value"]
        if truth:
            assert abs(tau - truth) < 0.25 * truth and fit.p_value < 1e-6, fit
            before, after = H.held_out(ctx, np.zeros(1)), H.held_out(ctx, fit.values)
            assert all(after.rms[c] < 0.8 * before.rms[c] for c in before.rms), (before, after)
            assert all(after.rms[c] < 1.1 * before.noise[c] for c in before.rms)  # down to the sensor noise
        else:
            assert tau < 0.01 and fit.p_value > 1e-3, fit


def test_engine_angular_momentum_is_recovered_and_absent_where_there_is_none(clean):
    powered = simulate_campaign(n_maneuvers=6, seed=3, effects=[make_effect("engine-gyro", H=1200.0)])
    H = EngineGyro()
    for campaign, truth in ((powered, 1200.0), (clean, 0.0)):
        mans = [m.log for m in campaign.maneuvers]
        ctx = Context(campaign.aircraft, mans, mans[-2:], _smoothed(campaign))
        fit = H.fit(ctx)
        value = fit.parameters()["H"]["value"]
        if truth:
            assert abs(value - truth) < 0.25 * truth and fit.p_value < 1e-6, fit
        else:
            assert abs(value) < 100.0 and fit.p_value > 1e-3, fit


def test_an_unmodeled_thrust_is_traced_to_its_log_channel(clean):
    """A sustainer's thrust the aircraft file does not declare, logged as 'thrust [N]': the finding names the
    channel and its body-x force per newton is 1 (kZ, kM about 0); logs without such a channel offer none."""
    from ebm.hypotheses import UnloggedInput

    powered = simulate_campaign(n_maneuvers=6, seed=3, effects=[make_effect("thrust", T_max=300.0)])
    mans = [m.log for m in powered.maneuvers]
    H = UnloggedInput()
    fit = H.fit(Context(powered.aircraft, mans, mans[-2:], _smoothed(powered)))
    par = fit.parameters()
    assert "'thrust'" in fit.message and fit.p_value < 1e-6
    assert abs(par["kX"]["value"] - 1.0) < 0.25 and abs(par["kZ"]["value"]) < 0.25 and abs(par["kM"]["value"]) < 0.25
    none = UnloggedInput().fit(Context(clean.aircraft, [m.log for m in clean.maneuvers], [], _smoothed(clean)))
    assert none.names == () and none.p_value == 1.0 and "no channel" in none.message


def test_flow_separation_lag_is_recovered_from_the_stalls_and_absent_where_there_is_none(default_run):
    """Goman-Khrabrov lag tau1 = 15, tau2 = 4 c/V hidden in the default campaign: both time constants and
    the static separation curve (a1 = 15/rad, alpha* = 15 deg) come back within 25 %, and the held-out
    stall's CL error drops to its noise; the default campaign (no lag) gives tau1 = tau2 = 0."""
    from ebm.hypotheses import SeparationLag

    lagged = simulate_campaign(seed=0, effects=[make_effect("separation-lag", tau1=15.0, tau2=4.0)])
    for campaign, smoothed, truth in ((lagged, _smoothed(lagged), (15.0, 4.0)),
                                      (None, {sh.name: sh for sh in default_run.smoothed}, None)):
        names = list(smoothed)
        fit_m = [smoothed[n].maneuver for n in names if n != "05-stall-1"]
        ctx = Context(default_run.aircraft, fit_m, [smoothed["05-stall-1"].maneuver], smoothed)
        H = SeparationLag()
        fit = H.fit(ctx)
        tau1, tau2 = fit.values
        if truth:
            assert abs(tau1 - 15.0) < 0.25 * 15.0 and abs(tau2 - 4.0) < 0.25 * 4.0 and fit.p_value < 1e-6, fit
            assert "alpha* 1" in fit.message
            before, after = H.held_out(ctx, np.zeros(2)), H.held_out(ctx, fit.values)
            assert before.rms["CL"] > 4 * before.noise["CL"] and after.rms["CL"] < 1.3 * before.noise["CL"]
        else:
            assert tau1 < 1.0 and tau2 < 1.0 and fit.p_value > 1e-3, fit
