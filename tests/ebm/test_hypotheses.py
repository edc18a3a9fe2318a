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
            # the pitching moment follows the same lagged separation point: the stall's Cm error shrinks too
            assert after.rms["Cm"] < 0.8 * before.rms["Cm"], (before, after)
            # claimed, the hysteresis is taken out of the coefficients: fitted again, no lag is left
            from ebm.hypotheses import make_hypothesis

            corrected = Context(default_run.aircraft, fit_m, ctx.eval_maneuvers, smoothed,
                                corrections=[(make_hypothesis("separation-lag", fit), fit.values)])
            again = SeparationLag().fit(corrected)
            assert again.values[0] < 0.1 * tau1 and again.lr < 0.05 * fit.lr, (fit, again)
        else:
            assert tau1 < 1.0 and tau2 < 1.0 and fit.p_value > 1e-3, fit


def test_an_ixz_error_changes_the_recomputed_moments_by_eulers_product_of_inertia_terms(clean):
    """Euler's equations (e.g. Stevens & Lewis, Eq. 1.7-12): L = Ixx p' - Ixz (r' + p q) + (Izz - Iyy) q r,
    M = Iyy q' + (Ixx - Izz) p r + Ixz (p^2 - r^2), N = Izz r' - Ixz (p' - q r) + (Iyy - Ixx) p q; so an Ixz
    larger by d changes Cl by -d (r' + p q) / (qbar S b), Cm by d (p^2 - r^2) / (qbar S c), Cn by
    -d (p' - q r) / (qbar S b)."""
    from ebm.aircraft import Inertia
    from ebm.dynamics import DynamicsParams, f

    ac = clean.aircraft
    sh = estimate(clean.maneuvers[2].log, ac, tuning_for(ac))
    base = coefficient_history(sh, ac)
    d = 40.0
    I = ac.inertia
    changed = coefficient_history(sh, ac, ac.replace(inertia=Inertia(I.Ixx, I.Iyy, I.Izz, I.Ixz + d)))
    p, q, r = sh.x[:, sh.layout.RATES].T
    pd, _, rd = f(0.0, sh.x, None, DynamicsParams.from_aircraft(ac, sh.layout))[:, sh.layout.RATES].T
    qS = base["qbar"] * ac.wing_area
    assert np.allclose(changed["Cm"] - base["Cm"], d * (p * p - r * r) / (qS * ac.chord), rtol=1e-9, atol=1e-12)
    assert np.allclose(changed["Cl"] - base["Cl"], -d * (rd + p * q) / (qS * ac.span), rtol=1e-9, atol=1e-12)
    assert np.allclose(changed["Cn"] - base["Cn"], -d * (pd - q * r) / (qS * ac.span), rtol=1e-9, atol=1e-12)


def test_an_ixz_error_is_recovered_from_the_pitching_moment_and_absent_where_there_is_none(default_run):
    """The default campaign with the true Ixz 150 kg m^2 above the file's: dIxz comes back within 25 % and
    significant; on the default campaign itself the hypothesis finds nothing significant."""
    from ebm.hypotheses import IxzError

    wrong = simulate_campaign(seed=0, effects=[make_effect("ixz-error", dIxz=150.0)])
    for smoothed, truth in ((_smoothed(wrong), 150.0), ({sh.name: sh for sh in default_run.smoothed}, None)):
        mans = [smoothed[n].maneuver for n in smoothed if n != "05-stall-1"]
        fit = IxzError().fit(Context(default_run.aircraft, mans, [], smoothed))
        value = fit.parameters()["dIxz"]["value"]
        if truth:
            assert abs(value - truth) < 0.25 * truth and fit.p_value < 1e-6, fit
        else:
            assert abs(value) < 60.0 and fit.p_value > 1e-3, fit


def test_the_structural_mode_effect_has_the_spectrum_the_hypothesis_assumes():
    """The simulator's modal acceleration (white noise through a discretised band-pass, scaled to its RMS)
    has the RMS asked for, and its Welch spectrum (scipy) matches the hypothesis' analytic S_m(f): the power
    within 0.15 Hz of the peak within 10 %, on each flank within 15 %, the peak within 0.05 Hz."""
    from scipy import signal

    from ebm.hypotheses import StructuralMode

    e = make_effect("structural-mode", f=3.2, zeta=0.04, rms=0.2)
    fs = 100.0  # the simulator's rate
    t = np.arange(400_000) / fs
    a = e.modal_acceleration(t, np.random.default_rng(1))
    assert abs(np.std(a) - 0.2) < 1e-9
    freq, P = signal.welch(a, fs=fs, nperseg=8192)
    Sm, Sn = StructuralMode.spectra(freq, (3.2, 0.04, 0.2), 0.0, fs)
    assert Sn == 0.0
    near = np.abs(freq - 3.2) < 0.15
    assert abs(P[near].sum() / Sm[near].sum() - 1.0) < 0.1, (P[near].sum(), Sm[near].sum())
    for side in (freq < 3.2, freq > 3.2):  # each flank of the peak (the damping)
        sel = near & side
        assert abs(P[sel].sum() / Sm[sel].sum() - 1.0) < 0.15, (P[sel].sum(), Sm[sel].sum())
    assert abs(freq[np.argmax(P)] - 3.2) < 0.05


def test_the_mode_removal_is_the_wiener_filter_of_its_spectrum(clean):
    """The augmentation removes the mode from az by the Wiener filter S_n / (S_n + S_m): on a record of a
    0.2 m/s^2 mode plus white noise the error left, (filtered - noise), has the Wiener mean square
    int S_m S_n / (S_m + S_n) df (scipy.integrate.quad), within 10 %, about a tenth of the mode's."""
    import dataclasses

    from scipy import integrate

    from ebm.hypotheses import StructuralMode

    fs, n, sigma = 20.0, 40_000, clean.aircraft.sensors.accelerometer_sigma
    t = np.arange(n) / fs
    rng = np.random.default_rng(4)
    # made as the simulator makes it, at 100 Hz, and sampled at 20 Hz
    mode = make_effect("structural-mode", f=3.2, zeta=0.04, rms=0.2).modal_acceleration(np.arange(5 * n) / 100.0, rng)[::5]
    noise = rng.normal(0.0, sigma, n)
    m = dataclasses.replace(clean.maneuvers[0].log, t=t, channels={"az": mode + noise})
    theta = (3.2, 0.04, 0.2)
    _, (out,) = StructuralMode().apply(clean.aircraft, [m], theta)
    left = float(np.mean((out["az"] - noise) ** 2))

    def wiener_mse(f):
        Sm, Sn = StructuralMode.spectra(np.array([f]), theta, sigma, fs)
        return float(Sm[0] * Sn / (Sm[0] + Sn))

    expected = integrate.quad(wiener_mse, 0.0, fs / 2.0, points=[3.2], limit=200)[0]
    assert abs(left / expected - 1.0) < 0.1, (left, expected)
    assert left < 0.15 * 0.2**2


def test_a_structural_mode_is_recovered_from_the_accelerometer_and_absent_where_there_is_none(default_run):
    """A 3.2 Hz, 4 %-damped mode of 0.2 m/s^2 RMS in az of the default campaign, fitted on the 15 maneuvers
    not held out: frequency within 2 %, damping within 25 %, RMS within 20 % of the recorded 0.185 (the
    presampling filter passes 0.92 of it), significant; the held-out stall's CZ equation error drops.  The
    default campaign (no mode) gives nothing significant."""
    from ebm.hypotheses import StructuralMode

    moded = simulate_campaign(seed=0, effects=[make_effect("structural-mode", f=3.2, zeta=0.04, rms=0.2)])
    for smoothed, truth in ((_smoothed(moded), True), ({sh.name: sh for sh in default_run.smoothed}, False)):
        fit_m = [smoothed[n].maneuver for n in smoothed if n != "05-stall-1"]
        ctx = Context(default_run.aircraft, fit_m, [smoothed["05-stall-1"].maneuver], smoothed, fit_m)
        H = StructuralMode()
        fit = H.fit(ctx)
        fn, zeta, rms = fit.values
        if truth:
            assert abs(fn - 3.2) < 0.02 * 3.2 and abs(zeta - 0.04) < 0.25 * 0.04 and abs(rms - 0.185) < 0.037, fit
            assert fit.p_value < 1e-6
            before, after = H.judge(ctx, fit.values)
            assert after.rms["CZ"] < 0.8 * before.rms["CZ"], (before, after)
        else:
            assert fit.p_value > 1e-3, fit


def test_the_switching_search_is_the_exhaustive_optimum():
    """The two-state dynamic programme against brute force over every 0/1 sequence of up to 10 samples: the
    least cost plus penalty per switch; and the windows it gives map back to the same sequence."""
    import itertools

    from ebm.hypotheses import _indicator, switching_states, windows_of

    rng = np.random.default_rng(1)
    for n in (1, 2, 7, 10):
        for penalty in (0.0, 0.4, 3.0):
            cost = rng.normal(size=(n, 2))

            def total(s):
                return sum(cost[k, s[k]] for k in range(n)) + penalty * sum(s[k] != s[k - 1] for k in range(1, n))

            best = min(itertools.product((0, 1), repeat=n), key=total)
            s = switching_states(cost, penalty)
            assert total(tuple(s)) == pytest.approx(total(best), abs=1e-12), (n, penalty, s, best)
            t = 0.05 * np.arange(n)
            assert np.array_equal(_indicator(t, windows_of(t, s)), s)
    assert windows_of(np.arange(6) * 0.5, np.array([1, 1, 0, 0, 1, 1])) == ((0.0, 1.0), (2.0, 3.0))


def test_a_step_input_is_recovered_with_its_schedule_and_not_claimable_where_there_is_none(default_run):
    """An airbrake no channel records, open 5-9 s and 17-21 s of each maneuver of the default campaign (dCL
    -0.12, dCD 0.04, dCm -0.015): fitted on the 15 maneuvers not held out, the increments come back within
    25 %, significant, the inferred schedules are right at 90 % of the samples, the held-out stall's
    schedule is inferred too, and the held-out mismatch beyond the noise shrinks by at least 30 %.  On
    the default campaign (no airbrake) the held-out judgement finds nothing to gain."""
    from ebm.diagnosis import pooled_improvement
    from ebm.hypotheses import StepInput

    effect = make_effect("spoiler", dCL=-0.12, dCD=0.04, dCm=-0.015, start=5.0, duration=4.0, period=12.0)
    braked = simulate_campaign(seed=0, effects=[effect])
    for smoothed, truth in ((_smoothed(braked), True), ({sh.name: sh for sh in default_run.smoothed}, False)):
        fit_m = [smoothed[n].maneuver for n in smoothed if n != "05-stall-1"]
        ctx = Context(default_run.aircraft, fit_m, [smoothed["05-stall-1"].maneuver], smoothed, fit_m)
        H = StepInput()
        fit = H.fit(ctx)
        before, after = H.judge(ctx, fit.values)
        improvement = pooled_improvement(before.rms, after.rms, after.noise)
        if truth:
            for name, value in (("dCL", -0.12), ("dCD", 0.04), ("dCm", -0.015)):
                assert abs(fit.parameters()[name]["value"] - value) < 0.25 * abs(value), fit
            assert fit.p_value < 1e-6 and fit.dof > 3
            right = [np.mean(H.deployed(m.name, m.t) == effect.open_at(m.t)) for m in fit_m]
            assert np.mean(right) > 0.9, right
            assert "05-stall-1" in fit.setup["schedule"]
            assert improvement >= 0.3, (before, after)
            _, logs = H.apply(default_run.aircraft, fit_m[:1], fit.values)
            assert np.array_equal(logs[0][H.channel], H.deployed(fit_m[0].name, fit_m[0].t))
            assert logs[0].units[H.channel] == "-" and H.run_options() == {"inputs": (H.channel,)}
        else:
            assert improvement < 0.15, (fit, before, after)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 4, 7])
def test_a_step_input_is_not_claimed_from_the_stalls_lack_of_fit(seed):
    """Effect-free campaigns whose stall lack of fit once looked like steps (seeds 1, 4, 7: dCL of -0.006 to
    -0.008 in the stalls and the maneuvers' ends, or dCm 0.001 in the trim segments): judged by diagnosis,
    with the held-out stall and the cross-validation, step-input is tested but not claimed."""
    from ebm.diagnosis import DiagnosisConfig, diagnose
    from ebm.pipeline import run

    campaign = simulate_campaign(seed=seed)
    result = run([m.log for m in campaign.maneuvers], campaign.aircraft, holdout=["05-stall-1"])
    d = diagnose(result, DiagnosisConfig(hypotheses=("step-input",)))
    (finding,) = d.findings
    assert finding.effect == "step-input" and not finding.claimed, finding
    assert finding.improvement < DiagnosisConfig().min_improvement, finding


def test_claimed_inputs_correct_every_later_coefficient_history(clean):
    """A context with corrections takes them out of each history in turn: a step input's lift and drag
    increments while deployed (body axes with no side force: dCX = dCL sin(alpha) - dCD cos(alpha) cos(beta),
    dCZ = -dCL cos(alpha) - dCD sin(alpha) cos(beta); dCm as it is), then an unlogged input's force per
    unit of its channel (dCX = kX u / (qbar S))."""
    import dataclasses

    from ebm.hypotheses import StepInput, UnloggedInput

    ac = clean.aircraft
    log = clean.maneuvers[0].log
    u = np.linspace(0.0, 100.0, log.n)
    log = dataclasses.replace(log, channels={**log.channels, "thrust": u}, units={**log.units, "thrust": "N"})
    sh = estimate(log, ac, tuning_for(ac))
    step = StepInput({log.name: [(5.0, 9.0)]})
    thrust = UnloggedInput("thrust", "N")
    dCL, dCD, dCm, kX = -0.12, 0.04, -0.015, 1.0
    ctx = Context(ac, [log], [], {log.name: sh}, corrections=[(step, np.array([dCL, dCD, dCm])),
                                                              (thrust, np.array([kX, 0.0, 0.0]))])
    raw, h = coefficient_history(sh, ac), ctx.history(log.name)
    t, a, b = raw["t"], raw["alpha"], raw["beta"]
    s = ((t >= 5.0) & (t < 9.0)).astype(float)
    assert s.sum() > 50
    dCX = s * (dCL * np.sin(a) - dCD * np.cos(a) * np.cos(b)) + kX * u / (raw["qbar"] * ac.wing_area)
    dCZ = s * (-dCL * np.cos(a) - dCD * np.sin(a) * np.cos(b))
    assert np.allclose(raw["CX"] - h["CX"], dCX, atol=1e-12)
    assert np.allclose(raw["CZ"] - h["CZ"], dCZ, atol=1e-12)
    assert np.allclose(raw["Cm"] - h["Cm"], dCm * s, atol=1e-12)
