"""The synthetic flight test: truth model, simulator, trim, sensors, maneuvers, coverage, effects."""
import numpy as np
import pytest
from scipy import signal

from ebm import measurements as Mm
from ebm.builtin_aircraft import builtin_aircraft
from ebm.flighttest import (
    SensorModel,
    SimulationError,
    TruthModel,
    make_effect,
    schweizer_2_32_aero,
    simulate_campaign,
)
from ebm.flighttest.campaign import truth_columns
from ebm.flighttest.sensors import presample_filter
from ebm.units import G0, LBF, MPH

DEG = np.pi / 180


def _states(columns, layout):
    """Truth columns -> estimation-state array (n, n_x) by state name."""
    return np.stack([columns[n] for n in layout.names], axis=-1)


@pytest.fixture(scope="module")
def unfiltered_campaign():
    """Five maneuvers logged without the presampling filter (noise and 12-bit quantisation on)."""
    return simulate_campaign(n_maneuvers=5, seed=3, sensors=SensorModel(presample_cutoff_hz=None))


# --- acceptance: performance of the truth model in a trimmed glide -----------------------------------

def test_best_glide_ratio_is_34_within_10_percent():
    """Best L/D of a steady wings-level 6-DOF glide (1,340 lb, sea level) within 10 % of the published 34."""
    from scipy.optimize import minimize_scalar

    model = TruthModel(builtin_aircraft(), schweizer_2_32_aero())
    assert model.aircraft.mass * G0 == pytest.approx(1340.0 * LBF)
    # glide ratio = -1 / tan(gamma); minimising 1 / tan(gamma) (gamma < 0) maximises it
    res = minimize_scalar(lambda a: 1.0 / np.tan(model.trim(h=0.0, alpha=a).gamma), bounds=(0.0, 0.2), method="bounded")
    best = -res.fun
    assert best == pytest.approx(34.0, rel=0.10)


def test_stall_speed_is_48_mph_within_10_percent():
    """The lowest steady-glide speed at 1,340 lb and sea level is within 10 % of the published 48 mph."""
    model = TruthModel(builtin_aircraft(), schweizer_2_32_aero())
    assert model.stall_speed(0.0) / MPH == pytest.approx(48.0, rel=0.10)


def test_trim_is_steady_and_holds_in_the_simulator():
    """A trim has zero u_dot, w_dot, q_dot and, flown hands-off for 10 s, keeps alpha and speed."""
    from ebm.flighttest.maneuvers import ManeuverProgram, Schedule

    ac = builtin_aircraft()
    model = TruthModel(ac, schweizer_2_32_aero())
    trim = model.trim(V=30.0, h=1500.0)
    d = model.derivative(0.0, trim.state[None], trim.state[None, model.layout.ACT])[0]
    assert np.max(np.abs(d[model.layout.VEL])) < 1e-9 and abs(d[model.layout.RATES][1]) < 1e-9
    zero = Schedule.constant(0.0)
    quiet = ManeuverProgram("quiet", "trim", "hands off", 30.0, 1500.0, 0.0, 10.0, 10.0, Schedule.constant(np.nan),
                            zero, zero, Schedule(np.array([0.0, 1.0]), np.zeros((2, 3))), ac.controls)
    c = simulate_campaign(programs=[quiet], sensors=SensorModel(noise_scale=0.0), keep_history=True)
    h = c.maneuvers[0].history
    # the glide descends into denser air, so the trim drifts very slightly (2e-5 rad in 10 s)
    assert np.ptp(h.aux["alpha"]) < 1e-4 and np.ptp(h.aux["V"]) < 0.05


def test_no_glide_below_the_stall_speed():
    """Asking for a trim below the stall speed is an error that says so."""
    model = TruthModel(builtin_aircraft(), schweizer_2_32_aero())
    with pytest.raises(SimulationError, match="no steady glide .* V = 15.0 m/s"):
        model.trim(V=15.0, h=0.0)


# --- acceptance: quaternion and measurements --------------------------------------------------------

def test_quaternion_norm_stays_within_1e9_over_every_truth_run(default_campaign):
    """|q| - 1 stays below 1e-9 at every simulation step of every 28 s maneuver."""
    for m in default_campaign.maneuvers:
        h = m.history
        assert h.t[-1] >= 25.0
        norm = np.linalg.norm(h.X[:, h.layout.QUAT], axis=1)
        assert np.max(np.abs(norm - 1.0)) < 1e-9


def test_logged_measurements_match_h_of_the_truth_within_the_noise_added(unfiltered_campaign):
    """Logged minus h(true state) (Eqs. 8-18, independent of the sensor code) has the declared noise statistics."""
    c = unfiltered_campaign
    ac = c.aircraft
    pooled: dict[str, list] = {}
    for m in c.maneuvers:
        model = Mm.measurement_model(ac, Mm.measurement_channels(ac, m.log.channels))
        y = Mm.h(0.0, _states(m.truth, model.layout), None, model)
        for j, ch in enumerate(model.channels):
            pooled.setdefault(ch, []).append((m.log[ch] - y[:, j]) / m.sensed.noise_sigma[ch])
    assert set(pooled) == {"ax", "ay", "az", "pdot", "qdot", "rdot", "p", "q", "r", "V", "alpha_r", "alpha_l", "beta_r", "h"}
    for ch, parts in pooled.items():
        z = np.concatenate(parts)
        assert abs(z.mean()) < 0.1, ch
        assert 0.9 < z.std() < 1.1, ch


def test_logged_controls_and_attitude_match_the_truth_within_the_noise_added(unfiltered_campaign):
    """Control positions and the attitude reference carry only their declared noise."""
    for m in unfiltered_campaign.maneuvers:
        for ch in ("de", "da", "dr", "phi", "theta", "psi"):
            err = m.log[ch] - m.truth[ch]
            if ch in ("phi", "psi"):
                err = np.angle(np.exp(1j * err))
            z = err / m.sensed.noise_sigma[ch]
            assert abs(z.mean()) < 0.25 and 0.8 < z.std() < 1.2, (m.name, ch)


def test_presampling_filter_is_the_papers_bessel_filter():
    """-3 dB at 6.5 Hz, unit DC gain, and the same output as scipy.signal.lsim of the analog filter."""
    b, a = signal.bessel(2, 2 * np.pi * 6.5, analog=True, norm="mag")
    _, hresp = signal.freqs(b, a, worN=[0.0, 2 * np.pi * 6.5])
    assert abs(hresp[0]) == pytest.approx(1.0) and abs(hresp[1]) == pytest.approx(10 ** (-3.0103 / 20), rel=1e-3)
    t = np.arange(0, 5, 0.005)
    x = np.sin(2 * np.pi * 1.3 * t) + 0.3 * np.sign(np.sin(2 * np.pi * 0.4 * t))
    x[0] = 0.0
    _, ref, _ = signal.lsim((b, a), x, t)
    assert np.max(np.abs(presample_filter(t, x, 6.5) - ref)) < 1e-9


def test_filtered_logs_match_the_filtered_truth_within_the_noise_added(default_campaign):
    """With the presampling filter on: logged = lsim(Bessel, h(truth)) sampled, plus the declared noise."""
    c = default_campaign
    ac = c.aircraft
    b, a = signal.bessel(2, 2 * np.pi * 6.5, analog=True, norm="mag")
    pooled: dict[str, list] = {}
    for m in c.maneuvers[:6]:
        hist = m.history
        cols, _ = truth_columns(hist, ac, m.calibration)
        model = Mm.measurement_model(ac, Mm.measurement_channels(ac, m.log.channels))
        y = Mm.h(0.0, _states(cols, model.layout), None, model)
        for j, ch in enumerate(model.channels):
            sys = signal.lti(b, a)
            _, filt, _ = signal.lsim(sys, y[:, j] - y[0, j], hist.t)
            pred = (filt + y[0, j])[m.sensed.sample_index]
            pooled.setdefault(ch, []).append((m.log[ch] - pred) / m.sensed.noise_sigma[ch])
    for ch, parts in pooled.items():
        z = np.concatenate(parts)
        assert abs(z.mean()) < 0.1 and 0.9 < z.std() < 1.1, ch


def test_quantisation_puts_values_on_the_adc_grid(default_campaign):
    """12-bit quantisation: every logged value is the range's lower end plus a whole number of steps."""
    m = default_campaign.maneuvers[0]
    lo = -6 * 9.80665
    lsb = m.sensed.lsb["az"]
    assert lsb == pytest.approx(12 * 9.80665 / 4096)
    k = (m.log["az"] - lo) / lsb
    assert np.allclose(k, np.round(k), atol=1e-6)


# --- acceptance: the campaign ----------------------------------------------------------------------

def test_default_campaign_covers_40_of_50_subspaces(default_campaign, capsys):
    """At least 40 of the 50 Table-1 subspaces get >= 10 samples (true alpha, |beta|); the table prints."""
    counts = default_campaign.sample_counts()
    table = counts.format()
    print(table)
    assert counts.counts.shape == (5, 10)
    assert counts.cells_with_at_least(10) >= 40
    assert "E  12..17 deg" in table and "26..30" in table


def test_default_campaign_is_the_papers(default_campaign):
    """15 paper maneuvers (3 pumping, 12 random of which 7 stalls) and the loop; ~25 s after a trim segment."""
    names = [m.program.name for m in default_campaign.maneuvers]
    assert names[:3] == ["elevator-pumping", "dutch-roll", "rudder-pumping"]
    assert sum(n.startswith("stall") for n in names) == 7 and sum(n.startswith("random") for n in names) == 5
    assert names[-1] == "loop" and len(names) == 16
    for m in default_campaign.maneuvers:
        assert m.log.t[-1] - float(m.log.metadata["trim_seconds"]) == pytest.approx(25.0)
        assert np.allclose(np.diff(m.log.t), 0.05)
    stalls = [m for m in default_campaign.maneuvers if m.program.kind == "stall"]
    assert all(np.max(m.truth["alpha"]) > 20 * DEG for m in stalls)


def test_trim_segment_is_quiet(default_campaign):
    """During the trim segment the aircraft is in steady flight (controls constant, rates near zero)."""
    for m in default_campaign.maneuvers:
        trim = m.truth["t"] < float(m.log.metadata["trim_seconds"]) - 0.5
        assert np.ptp(m.truth["de"][trim]) < 1e-4  # the glide descends into denser air: tiny pilot correction
        assert np.max(np.abs(m.truth["q"][trim])) < 1e-4


def test_loop_passes_through_the_vertical(default_campaign):
    """The all-attitude maneuver goes through +90 and -90 deg pitch and inverted flight."""
    loop = default_campaign.maneuvers[-1]
    h = loop.history
    from ebm.frames import dcm_body_from_ned

    x_b_down = dcm_body_from_ned(h.X[:, h.layout.QUAT])[:, 0, 2]  # body x axis, NED down component
    assert x_b_down.min() < -0.99 and x_b_down.max() > 0.99  # nose straight up, then straight down
    z_b_down = dcm_body_from_ned(h.X[:, h.layout.QUAT])[:, 2, 2]
    assert z_b_down.min() < -0.9  # inverted at the top


def test_campaigns_are_reproducible():
    """The same seed gives identical logs; another seed different ones."""
    a = simulate_campaign(n_maneuvers=1, seed=5, maneuver_seconds=4.0)
    b = simulate_campaign(n_maneuvers=1, seed=5, maneuver_seconds=4.0)
    c = simulate_campaign(n_maneuvers=1, seed=6, maneuver_seconds=4.0)
    assert all(np.array_equal(a.maneuvers[0].log[k], b.maneuvers[0].log[k]) for k in a.maneuvers[0].log.channels)
    assert not np.array_equal(a.maneuvers[0].log["de"], c.maneuvers[0].log["de"])


def test_calibrations_in_the_truth_are_those_in_the_logs(default_campaign):
    """The truth's constant calibration columns are the ones the sensor model used."""
    m = default_campaign.maneuvers[4]
    for k, v in m.calibration.items():
        assert np.all(m.truth[k] == v)
    assert set(m.calibration) == {"b_p", "b_q", "b_r", "alpha_r_scale", "alpha_r_bias", "alpha_l_scale",
                                  "alpha_l_bias", "beta_r_scale", "beta_r_bias"}


# --- the truth aerodynamics ------------------------------------------------------------------------

def _deriv(fun, x0, h=1e-5):
    return (fun(x0 + h) - fun(x0 - h)) / (2 * h)


def test_truth_aerodynamics_show_the_papers_trends():
    """Gradual lift loss, drag rising faster, Cm_q and Cm_de weakening (dropping near 18 deg), Cl_p > 0 post-stall."""
    A = schweizer_2_32_aero()

    def C(alpha, **kw):
        args = dict(beta=0.0, p_hat=0.0, q_hat=0.0, r_hat=0.0, alpha_dot_hat=0.0, de=0.0, da=0.0, dr=0.0)
        args.update(kw)
        return A.coefficients(alpha, **args)

    a = np.radians(np.arange(-2.0, 30.01, 0.5))
    CL = C(a).CL
    i_max = int(np.argmax(CL))
    assert 11 * DEG < a[i_max] < 16 * DEG and 1.2 < CL[i_max] < 1.45
    assert np.all(CL[a > 20 * DEG] > 0.5 * CL[i_max])  # gradual, not a cliff
    CD = C(a).CD
    slope = np.gradient(CD, a)
    assert np.all(np.diff(CD[a > 5 * DEG]) > 0) and slope[a >= 20 * DEG].min() > slope[a <= 12 * DEG].max()
    assert np.all(np.gradient(C(a).Cm, a)[a < 12 * DEG] < 0)  # stable nose-down Cm

    def cmq(al):
        return _deriv(lambda q: C(al, q_hat=q).Cm, 0.0)

    def cmde(al):
        return _deriv(lambda d: C(al, de=d).Cm, 0.0)

    assert cmq(5 * DEG) == pytest.approx(-15.0, rel=0.02) and cmde(5 * DEG) == pytest.approx(-1.6, rel=0.02)
    assert cmq(10 * DEG) < cmq(16 * DEG) < cmq(20 * DEG) < 0  # weakening with alpha, still negative
    drop = cmq(17 * DEG) - cmq(19 * DEG)
    assert abs(drop) > abs(cmq(9 * DEG) - cmq(11 * DEG))  # the steepest change is past the stall
    assert cmde(25 * DEG) > 0.5 * cmde(5 * DEG)
    clp = [_deriv(lambda p: C(al, p_hat=p).Cl, 0.0) for al in (4 * DEG, 17 * DEG)]
    assert clp[0] == pytest.approx(-0.74, rel=0.03) and clp[1] > 0.1  # autorotation band
    cnb = [_deriv(lambda b: C(al, beta=b).Cn, 0.0) for al in (4 * DEG, 25 * DEG)]
    assert 0 < cnb[1] < cnb[0]


# --- concealed effects -----------------------------------------------------------------------------

def test_separation_lag_makes_lift_hysteresis():
    """With the separation lag, CL while alpha rises exceeds CL at the same alpha while it falls."""
    c = simulate_campaign(n_maneuvers=5, seed=0, effects=[make_effect("separation-lag")], sensors=SensorModel(noise_scale=0))
    stall = c.maneuvers[4]
    assert stall.program.kind == "stall"
    a, adot, CL, x = stall.truth["alpha"], stall.truth["alpha_dot"], stall.truth["CL"], stall.truth["x_sep"]
    x0 = c.aero.separation_static(a, stall.truth["beta"])
    band = (a > 13 * DEG) & (a < 18 * DEG)
    up, down = band & (adot > 0.1), band & (adot < -0.1)
    assert x[up].mean() > x0[up].mean() + 0.05  # flow stays attached longer on the way up
    assert CL[up].mean() > CL[down].mean()
    assert "separation-lag" not in "".join(stall.log.metadata.values())  # concealed


def test_vane_lag_delays_the_logged_alpha():
    """A 0.1 s vane lag shifts the logged alpha against the truth by about 0.1 s."""
    quiet = SensorModel(noise_scale=0, quantization_bits=None)
    c0 = simulate_campaign(n_maneuvers=1, seed=1, sensors=quiet, maneuver_seconds=10.0)
    c1 = simulate_campaign(n_maneuvers=1, seed=1, sensors=quiet, maneuver_seconds=10.0, effects=[make_effect("vane-lag", tau=0.1)])
    a0, a1 = c0.maneuvers[0].log["alpha_r"], c1.maneuvers[0].log["alpha_r"]
    d0, d1 = np.diff(a0), np.diff(a1)
    lags = np.arange(0, 6)
    corr = [np.dot(d0[: d0.size - k], d1[k:]) for k in lags]
    assert lags[int(np.argmax(corr))] in (1, 2, 3)  # samples of 0.05 s
    assert np.array_equal(c0.maneuvers[0].log["q"], c1.maneuvers[0].log["q"])  # other channels untouched


def test_mass_property_effects_change_the_truth_not_the_file():
    """cg-offset moves every position by -d and the inertia by the parallel-axis theorem; the file is unchanged."""
    ac = builtin_aircraft()
    d = np.array([-0.08, 0.0, 0.05])
    true = make_effect("cg-offset", dx=d[0], dz=d[2]).true_aircraft(ac)
    assert np.allclose(np.subtract(true.sensors.accelerometer_position, ac.sensors.accelerometer_position), -d)
    assert np.allclose(np.subtract(true.aero_reference, ac.aero_reference), -d)
    I_back = true.inertia.matrix + ac.mass * (d @ d * np.eye(3) - np.outer(d, d))
    assert np.allclose(I_back, ac.inertia.matrix)
    c = simulate_campaign(n_maneuvers=1, seed=0, effects=[make_effect("ixz-error", dIxz=120.0)], maneuver_seconds=2.0)
    assert c.aircraft == ac and c.true_aircraft.inertia.Ixz == pytest.approx(ac.inertia.Ixz + 120.0)
    g = make_effect("engine-gyro").true_aircraft(ac)
    assert g.engine_angular_momentum == (1200.0, 0.0, 0.0) and ac.engine_angular_momentum == (0.0, 0.0, 0.0)


def test_effect_specs_are_parsed_and_checked():
    """NAME:param=value parses; unknown effects and parameters are errors that list the valid ones."""
    from ebm.flighttest import parse_effect_spec

    e = parse_effect_spec("separation-lag:tau1=20,tau2=5")
    assert e.params == {"tau1": 20.0, "tau2": 5.0}
    with pytest.raises(ValueError, match="unknown effect 'wobble'.*separation-lag"):
        parse_effect_spec("wobble")
    with pytest.raises(ValueError, match="no parameter tau3.*tau1"):
        parse_effect_spec("separation-lag:tau3=1")
    with pytest.raises(ValueError, match="not a number"):
        parse_effect_spec("vane-lag:tau=fast")


def test_logs_carry_the_sensors_the_aircraft_file_declares():
    """Without angular accelerometers in the file the log has no pdot/qdot/rdot; with a fourth vane it has it."""
    from ebm.aircraft import aircraft_from_dict, aircraft_to_dict

    d = aircraft_to_dict(builtin_aircraft())
    del d["sensors"]["angular_accelerometer"]
    d["sensors"]["vanes"]["alpha_boom"] = {"kind": "alpha", "position": [4.0, 0.0, 0.0], "sigma": 0.005}
    c = simulate_campaign(aircraft_from_dict(d), n_maneuvers=1, maneuver_seconds=1.0)
    log = c.maneuvers[0].log
    assert not {"pdot", "qdot", "rdot"} & set(log.channels)
    assert log.vanes == ("alpha_r", "alpha_l", "beta_r", "alpha_boom")
    assert {"alpha_boom_scale", "alpha_boom_bias"} <= set(c.maneuvers[0].truth)


def test_integrator_keeps_the_quaternion_normal_without_help():
    """With renormalisation switched off, RK4 alone keeps |q| within 1e-9 of 1 over 28 s of a stall and the loop."""
    from ebm.flighttest import SimConfig
    from ebm.flighttest.maneuvers import campaign_programs
    from ebm.flighttest.simulator import simulate

    ac = builtin_aircraft()
    model = TruthModel(ac, schweizer_2_32_aero(), config=SimConfig(renormalize_quaternion=False))
    programs = [p for p in campaign_programs(16, 0, model.stall_speed(2200.0), ac.controls) if p.name in ("stall-3", "loop")]
    for h in simulate(model, programs):
        drift = np.max(np.abs(np.linalg.norm(h.X[:, h.layout.QUAT], axis=1) - 1.0))
        assert 0.0 < drift < 1e-9, h.name


def test_loop_with_gyroscopic_coupling_stays_in_its_plane():
    """A loop of the Navion (engine angular momentum couples pitch into yaw) still passes +-90 deg pitch."""
    from ebm.flighttest import TRUTH_AERO
    from ebm.flighttest.maneuvers import campaign_programs
    from ebm.flighttest.simulator import simulate
    from ebm.frames import dcm_body_from_ned

    ac = builtin_aircraft("navion")
    model = TruthModel(ac, TRUTH_AERO["navion"]())
    loop = [p for p in campaign_programs(16, 0, model.stall_speed(2200.0), ac.controls) if p.name == "loop"]
    h = simulate(model, loop)[0]
    C = dcm_body_from_ned(h.X[:, h.layout.QUAT])
    assert C[:, 0, 2].min() < -0.99 and C[:, 0, 2].max() > 0.99  # nose straight up and straight down
    e_ref = np.array([np.cos(loop[0].psi0 + np.pi / 2), np.sin(loop[0].psi0 + np.pi / 2), 0.0])
    assert np.max(np.abs(C[:, 2, :] @ e_ref)) < 0.2  # wings stay level out of the loop plane


def test_truth_forces_and_moments_follow_the_coefficients(unfiltered_campaign):
    """Without effects the truth X..N equal Eq. (2) of the truth CX..Cn (independent of the simulator's inner form)."""
    from ebm.dynamics import specific_forces_moments

    ac = unfiltered_campaign.aircraft
    for m in unfiltered_campaign.maneuvers:
        T = m.truth
        fm = specific_forces_moments(np.stack([T[c] for c in ("CX", "CY", "CZ", "Cl", "Cm", "Cn")], -1), T["qbar"], ac)
        for j, name in enumerate(("X", "Y", "Z", "L", "M", "N")):
            assert np.allclose(T[name], fm[:, j], rtol=1e-9, atol=1e-9), (m.name, name)


def test_navion_truth_has_nelsons_derivatives_at_its_reference_condition():
    """At CL = 0.41 the Navion truth gives Nelson's (Teper 1969) lateral rate derivatives."""
    from ebm.flighttest import navion_aero

    A = navion_aero()
    assert float(A.coefficients(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).CL) == pytest.approx(0.41, abs=1e-3)
    d = A.lateral_derivatives(0.0)
    for name, value in {"Cl_p": -0.41, "Cl_r": 0.107, "Cn_p": -0.0575, "Cn_r": -0.125}.items():
        assert float(d[name]) == pytest.approx(value, rel=1e-6)
    clp_hat = _deriv(lambda p: A.coefficients(0.0, 0.0, p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).Cl, 0.0)
    assert clp_hat == pytest.approx(-0.41, rel=1e-4)


def test_an_effect_that_breaks_the_airframe_is_named():
    """An effect strength that makes the inertia impossible is an error naming the effect and parameter."""
    with pytest.raises(ValueError, match="effect ixz-error:dIxz=400 makes an impossible airframe.*Ixz"):
        TruthModel(builtin_aircraft(), schweizer_2_32_aero(), [make_effect("ixz-error", dIxz=400.0)])


def test_effects_can_add_log_channels():
    """An effect's extra_channels land in the log (as extra channels with their unit) and in the truth."""
    from ebm.flighttest import Effect

    class Thrust(Effect):
        name = "test-thrust"
        acts_on = "inputs"
        defaults = {"T": 50.0}

        def extra_channels(self, t, truth, rng):
            return {"thrust": (np.full(t.shape, self.params["T"]) + rng.normal(0, 1, t.shape), "N")}

    c = simulate_campaign(n_maneuvers=1, maneuver_seconds=1.0, effects=[Thrust()])
    log = c.maneuvers[0].log
    assert log.extra_channels == ("thrust",) and log.units["thrust"] == "N"
    assert abs(log["thrust"].mean() - 50.0) < 1.0 and np.array_equal(c.maneuvers[0].truth["thrust"], log["thrust"])


def test_an_unlogged_spoiler_steps_the_coefficients_and_the_recorded_drag():
    """The airbrake opening at 5 s (dCL -0.12, dCD 0.04, dCm -0.015), against the same flight without it
    (same seed, same noise): the logs are identical before it opens and carry no channel for it; at the
    instant it opens the true CL and CD jump by the increments (same state); the recorded ax changes by
    qbar S / m (-dCD cos(alpha) + dCL sin(alpha)) (wind to body axes) within 20 % over 0.3-0.6 s after."""
    from ebm.flighttest import simulate_campaign

    kw = dict(n_maneuvers=1, maneuver_seconds=8.0, seed=3)
    clean = simulate_campaign(**kw).maneuvers[0]
    braked = simulate_campaign(**kw, effects=[make_effect("spoiler", dCL=-0.12, dCD=0.04, dCm=-0.015,
                                                          start=5.0)]).maneuvers[0]
    t = clean.log.t
    assert np.array_equal(clean.log["ax"][t < 4.9], braked.log["ax"][t < 4.9])
    assert set(braked.log.channels) == set(clean.log.channels)
    k = int(np.searchsorted(t, 5.0))
    for c, inc in (("CL", -0.12), ("CD", 0.04)):  # (Cm also takes Cm_alphadot's share of the lift step at once)
        jump = braked.truth[c][k] - clean.truth[c][k]
        assert abs(jump - inc) < 0.05 * abs(inc), (c, jump)
    ac = builtin_aircraft()
    sel = (t > 5.3) & (t < 5.6)
    a, qS_m = clean.truth["alpha"][sel], clean.truth["qbar"][sel] * ac.wing_area / ac.mass
    want = float(np.mean(qS_m * (-0.04 * np.cos(a) - 0.12 * np.sin(a))))
    got = float(np.mean((braked.log["ax"] - clean.log["ax"])[sel]))
    assert abs(got / want - 1.0) < 0.2, (got, want)
