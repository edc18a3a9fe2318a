"""Estimation on the synthetic Schweizer 2-32 campaign: truth recovery, all attitudes, robustness, initial condition.

Truth is the simulator's, seen through the same presampling filter the logs went through
(``presampled_truth``): that is the motion the data describe.
"""
import numpy as np
import pytest

from ebm.estimation import DEFAULT_INITIAL_SIGMA, estimate, initial_state, tuning_for
from ebm.flighttest.campaign import presampled_truth
from ebm.frames import dcm_body_from_ned, euler_from_quat
from ebm.maneuver import Maneuver

FM = ("X", "Y", "Z", "L", "M", "N")


@pytest.fixture(scope="module")
def estimated(default_campaign, default_run):
    """Every maneuver of the default campaign filtered and smoothed with the default tuning (by the run), and its truth."""
    c = default_campaign
    by_name = {sh.name: sh for sh in default_run.smoothed}
    assert len(by_name) == len(c.maneuvers) and not default_run.failed
    return [(m, by_name[m.name], presampled_truth(c, m)) for m in c.maneuvers]


def _tilt_deg(q_est, q_true):
    """Angle between the estimated and true gravity directions in body axes (roll and pitch error) [deg]."""
    a = dcm_body_from_ned(q_est)[:, :, 2]
    b = dcm_body_from_ned(q_true)[:, :, 2]
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def test_no_maneuver_diverges(estimated):
    """All 16 maneuvers (stalls and the loop included) are healthy, with innovations near their predicted size."""
    for m, sh, _ in estimated:
        assert not sh.health.diverged, (m.name, sh.health.message)
        for ch in sh.health.channels:
            assert 0.6 < ch.rms_ratio < 1.5, (m.name, ch.channel, ch.rms_ratio)


def test_smoothing_beats_filtering_on_forces_and_moments(estimated):
    """For every maneuver and each of X, Y, Z, L, M, N the smoothed RMS error is below the filtered one."""
    for m, sh, truth in estimated:
        for q in FM:
            i = sh.layout.index(q)
            rms_s = np.sqrt(np.mean((sh.x[:, i] - truth[q]) ** 2))
            rms_f = np.sqrt(np.mean((sh.x_filter[:, i] - truth[q]) ** 2))
            assert rms_s < rms_f, (m.name, q, rms_s, rms_f)


def test_smoothed_forces_and_moments_lie_within_3_sigma(estimated):
    """At least 95 % of the smoothed samples of each of X..N lie within 3 sigma of the truth, in every maneuver."""
    for m, sh, truth in estimated:
        for q in FM:
            i = sh.layout.index(q)
            inside = np.abs(sh.x[:, i] - truth[q]) < 3.0 * sh.sigma[:, i]
            assert inside.mean() >= 0.95, (m.name, q, inside.mean())


def test_calibrations_are_recovered_within_3_sigma(estimated):
    """Gyro biases, vane scale factors and vane biases: |estimate - truth| < 3 sigma, and sharper than the prior."""
    for m, sh, _ in estimated:
        for name, (value, sigma) in sh.calibration.items():
            assert abs(value - m.calibration[name]) < 3.0 * sigma, (m.name, name, value, m.calibration[name], sigma)
            group = "gyro_bias" if name.startswith("b_") else ("vane_scale" if name.endswith("_scale") else "vane_bias")
            assert sigma < DEFAULT_INITIAL_SIGMA[group], (m.name, name)


def test_attitude_is_recovered(estimated):
    """Roll-pitch (tilt) error: below 0.5 deg RMS over the campaign and in 15 of 16 maneuvers, below 1 deg in all.

    Without a heading or attitude reference a yaw-gyro bias and a bank angle trade against each
    other in straight flight (g dphi = V db_r); the Dutch roll, at 42 m/s with a 0.2 deg/s bias
    draw, is where that shows. Heading is unobservable with these sensors and is not judged.
    """
    tilts = []
    for _, sh, truth in estimated:
        q_true = np.stack([truth[f"q{k}"] for k in range(4)], axis=-1)
        tilt = _tilt_deg(sh.x[:, sh.layout.QUAT], q_true)
        tilts.append(np.sqrt(np.mean(tilt**2)))
    tilts = np.array(tilts)
    assert np.sqrt(np.mean(tilts**2)) < 0.5
    assert np.sum(tilts < 0.5) >= 15 and tilts.max() < 1.0, tilts.round(2)


def test_attitude_reference_makes_attitude_and_heading_observable(default_campaign):
    """With filter.use_attitude_reference the Dutch roll and the loop have tilt and heading errors below 0.5 deg RMS."""
    c = default_campaign
    for m in (c.maneuvers[1], c.maneuvers[-1]):
        sh = estimate(m.log, c.aircraft, tuning_for(c.aircraft, use_attitude_reference=True))
        assert "psi" in sh.channels and not sh.health.diverged
        truth = presampled_truth(c, m)
        q_true = np.stack([truth[f"q{k}"] for k in range(4)], axis=-1)
        tilt = _tilt_deg(sh.x[:, sh.layout.QUAT], q_true)
        assert np.sqrt(np.mean(tilt**2)) < 0.5, m.name
        x_est = dcm_body_from_ned(sh.x[:, sh.layout.QUAT])[:, 0, :2]  # nose direction, horizontal part
        x_true = dcm_body_from_ned(q_true)[:, 0, :2]
        level = np.linalg.norm(x_true, axis=1) > 0.5  # heading defined away from the vertical
        dpsi = np.degrees(np.angle((x_est[:, 0] + 1j * x_est[:, 1]) / (x_true[:, 0] + 1j * x_true[:, 1])))[level]
        assert np.sqrt(np.mean(dpsi**2)) < 0.5, m.name


def test_the_loop_is_estimated_like_the_others(estimated):
    """Through +-90 deg pitch the quaternion model keeps its accuracy: force/moment errors like the median maneuver's."""
    loop = [e for e in estimated if e[0].program.name == "loop"][0]
    m, sh, truth = loop
    theta_true = euler_from_quat(np.stack([truth[f"q{k}"] for k in range(4)], axis=-1))[1]
    assert np.degrees(np.abs(theta_true)).max() > 85.0
    rms = {q: np.sqrt(np.mean((sh.x[:, sh.layout.index(q)] - truth[q]) ** 2)) for q in FM}
    for q in FM:
        others = [np.sqrt(np.mean((s.x[:, s.layout.index(q)] - t[q]) ** 2)) for mm, s, t in estimated if mm is not m]
        assert rms[q] < 2.0 * np.median(others), (q, rms[q], np.median(others))


def _with(log, **channels):
    ch = dict(log.channels)
    ch.update(channels)
    return Maneuver(log.name, log.t, ch, log.units, log.metadata, column_order=log.column_order)


def test_missing_samples_in_one_channel_are_skipped(default_campaign, estimated):
    """5 % of the pitch-gyro samples missing: smoothed without error, and nearly as well."""
    m, full, truth = estimated[4]
    q = m.log["q"].copy()
    q[np.random.default_rng(0).random(q.size) < 0.05] = np.nan
    sh = estimate(_with(m.log, q=q), default_campaign.aircraft)
    assert not sh.health.diverged and np.all(np.isfinite(sh.x))
    i = sh.layout.index("M")
    assert np.sqrt(np.mean((sh.x[:, i] - truth["M"]) ** 2)) < 1.3 * np.sqrt(np.mean((full.x[:, i] - truth["M"]) ** 2))
    assert sh.health.channel_health("q").samples == np.isfinite(q).sum()


def test_swapped_vane_signs_are_reported_as_diverged(default_campaign):
    """A log whose alpha vanes are wired with the wrong sign is reported diverged, naming the time and a channel."""
    m = default_campaign.maneuvers[4]
    sh = estimate(_with(m.log, alpha_r=-m.log["alpha_r"], alpha_l=-m.log["alpha_l"]), default_campaign.aircraft)
    assert sh.health.diverged
    assert sh.health.channel in sh.channels and 0.0 <= sh.health.time <= m.log.t[-1]
    assert "diverged" in sh.health.message and f"{sh.health.time:.2f}" in sh.health.message


def test_initial_condition_from_the_trim_segment(default_campaign):
    """Velocities, rates, attitude, altitude and forces at t0 from the trim means; with and without attitude channels."""
    c = default_campaign
    m = c.maneuvers[4]
    S = c.aircraft.layout
    x0 = initial_state(m.log, c.aircraft, S)
    T = {k: v[0] for k, v in m.truth.items()}
    assert np.allclose(x0[S.VEL], [T["u"], T["v"], T["w"]], atol=0.5)  # vane biases of ~0.5 deg
    assert np.allclose(x0[S.RATES], [T["b_p"], T["b_q"], T["b_r"]], atol=0.003)  # gyro biases, motion is zero
    assert abs(x0[S.ZPOS] - T["z"]) < 1.0
    assert np.allclose(x0[S.FORCES], [T["X"], T["Y"], T["Z"]], atol=0.05)
    q_true = np.array([[T[f"q{k}"] for k in range(4)]])
    assert _tilt_deg(x0[None, S.QUAT], q_true)[0] < 0.2  # from phi, theta, psi
    no_att = Maneuver(m.log.name, m.log.t, {k: v for k, v in m.log.channels.items() if k not in ("phi", "theta", "psi")},
                      m.log.units, m.log.metadata)
    x1 = initial_state(no_att, c.aircraft, S)
    assert _tilt_deg(x1[None, S.QUAT], q_true)[0] < 0.3  # from the gravity direction in the accelerometers


def test_tuning_overrides_from_the_aircraft_file():
    """filter.initial_sigma / process_noise / rk4_substeps of the aircraft file reach the filter's tuning."""
    from ebm.aircraft import aircraft_from_dict, aircraft_to_dict
    from ebm.builtin_aircraft import builtin_aircraft
    from ebm.estimation import _P0, _Q

    d = aircraft_to_dict(builtin_aircraft())
    d["filter"] = {"initial_sigma": {"u": 2.5}, "process_noise": {"M_ddot": 123.0}, "rk4_substeps": 5}
    ac = aircraft_from_dict(d)
    t = tuning_for(ac)
    S = ac.layout
    assert t.rk4_substeps == 5
    assert _P0(S, t)[S.index("u"), S.index("u")] == pytest.approx(2.5**2)
    assert _Q(S, ac, t, 0.05)[S.index("M_ddot"), S.index("M_ddot")] == 123.0


def test_the_force_processes_follow_the_accelerometer_sigma_the_filter_section_gives():
    """filter.measurement_sigma overrides the accelerometers' sigma in R (measurement_model) and so in the
    Gauss-Markov density sigma^2 dt (2 pi f_b)^6: twice the sigma, four times the density."""
    from ebm.aircraft import aircraft_from_dict, aircraft_to_dict
    from ebm.builtin_aircraft import builtin_aircraft
    from ebm.estimation import _Q

    base = builtin_aircraft()
    d = aircraft_to_dict(base)
    sigma = base.sensors.accelerometer_sigma
    d["filter"] = {"measurement_sigma": {"ax": 2 * sigma, "ay": 2 * sigma, "az": 2 * sigma}}
    ac = aircraft_from_dict(d)
    S = ac.layout
    i, j = S.index("X_ddot"), S.index("M_ddot")
    Q0, Q1 = _Q(S, base, tuning_for(base), 0.05), _Q(S, ac, tuning_for(ac), 0.05)
    assert Q1[i, i] == pytest.approx(4.0 * Q0[i, i], rel=1e-12) and Q1[j, j] == Q0[j, j]



def test_default_gauss_markov_noise_gives_the_stated_filter_bandwidth():
    """A triple integrator measured with the accelerometer's noise every 0.05 s, with the default Q: the
    steady-state Kalman-Bucy filter (scipy's Riccati solver) has its poles at 2 pi f_b (Butterworth radius)."""
    from scipy.linalg import solve_continuous_are

    from ebm.builtin_aircraft import builtin_aircraft
    from ebm.estimation import _Q

    ac = builtin_aircraft()
    t = tuning_for(ac)
    S = ac.layout
    dt = 0.05
    q = _Q(S, ac, t, dt)[S.index("X_ddot"), S.index("X_ddot")]
    A = np.diag([1.0, 1.0], k=1)
    C = np.array([[1.0, 0.0, 0.0]])
    r = ac.sensors.accelerometer_sigma**2 * dt  # continuous-equivalent density of the sampled noise
    P = solve_continuous_are(A.T, C.T, np.diag([0.0, 0.0, q]), np.array([[r]]))
    poles = np.linalg.eigvals(A - P @ C.T @ C / r)
    assert np.allclose(np.abs(poles), 2 * np.pi * t.force_bandwidth_hz, rtol=1e-6)


def test_a_channel_without_values_is_left_out_and_a_short_log_refused(default_campaign):
    """An all-empty optional channel is dropped (and said so); a log no longer than trim + 1 s is refused."""
    from ebm.estimation import EstimationError

    c = default_campaign
    m = c.maneuvers[0].log
    sh = estimate(_with(m, pdot=np.full(m.n, np.nan), alpha_l=np.full(m.n, np.nan)), c.aircraft)
    assert sh.dropped_channels == ("pdot", "alpha_l") and "pdot" not in sh.channels and not sh.health.diverged
    short = Maneuver(m.name, m.t[:70], {k: v[:70] for k, v in m.channels.items()}, m.units, m.metadata)
    with pytest.raises(EstimationError, match="samples after the .* trim segment"):
        estimate(short, c.aircraft)


def test_attitude_reference_is_gated_where_the_pitch_is_unknown_or_near_vertical(default_campaign):
    """With the attitude reference on, phi and psi are not used where theta is missing or beyond 70 deg."""
    c = default_campaign
    loop = c.maneuvers[-1].log
    theta = loop["theta"].copy()
    theta[100:110] = np.nan
    sh = estimate(_with(loop, theta=theta), c.aircraft, tuning_for(c.aircraft, use_attitude_reference=True), keep_filter=True)
    used = sh.filter_result.used
    j_phi, j_psi = sh.channels.index("phi"), sh.channels.index("psi")
    gated = ~(np.abs(theta) <= np.radians(70.0))
    assert gated[100:110].all() and gated.sum() > 20
    assert not used[gated, j_phi].any() and not used[gated, j_psi].any()
    assert used[~gated, j_phi].all()


def test_accelerometer_biases_are_recovered_and_unseparable_calibrations_said_so(default_campaign):
    """Accelerometer biases added to a log (0.15, -0.1, 0.2 m/s^2) come back within 3 sigma as filter states
    (filter.calibrations) with the attitude reference; an attitude bias without the attitude reference is
    reported not separable (its sigma stays its prior's)."""
    c = default_campaign
    m = c.maneuvers[8].log
    bias = {"ax": 0.15, "ay": -0.1, "az": 0.2}
    log = _with(m, **{k: m[k] + b for k, b in bias.items()})
    ac = c.aircraft.replace(filter={"calibrations": ["accelerometer_bias", "attitude_bias"]})
    sh = estimate(log, ac, tuning_for(ac, use_attitude_reference=True))
    cal = {k.name: k for k in sh.calibrations()}
    for k, b in bias.items():
        est = cal[f"{k}_bias"]
        assert est.separable and abs(est.value - b) < 3 * est.sigma and est.sigma < 0.05, (k, est)
        assert est.unit == "m/s^2" and est.prior_sigma == pytest.approx(0.2)
    blind = {k.name: k for k in estimate(log, ac).calibrations()}
    assert not blind["phi_bias"].separable and blind["phi_bias"].sigma == pytest.approx(blind["phi_bias"].prior_sigma)


@pytest.mark.parametrize("calibrations, message", [
    (["gyro_scale"], "unknown calibration 'gyro_scale'; the filter cannot estimate the scale factors"),
    (["p_bias"], "the gyro biases b_p, b_q, b_r are always estimated"),
    ("ax_bias", "must be a list"),
])
def test_bad_calibration_lists_are_refused(default_campaign, calibrations, message):
    from ebm.aircraft import aircraft_from_dict, aircraft_to_dict

    d = aircraft_to_dict(default_campaign.aircraft)
    d["filter"]["calibrations"] = calibrations
    with pytest.raises(ValueError, match=message):
        aircraft_from_dict(d, source="ac.json")
