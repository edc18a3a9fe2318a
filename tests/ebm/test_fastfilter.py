"""The compiled filter and smoother (ebm.fastfilter) against the reference (ebm.ekf + ebm.smoother).

"Equal" here means, over every sample, state and channel (``TOL`` = 1e-9):

* states, filtered and smoothed: ``|x - x_ref| <= TOL * sigma_ref`` (the reference's own sigma);
* sigmas, filtered and smoothed, and the innovation sigmas: ``|s - s_ref| <= TOL * s_ref``;
* innovations: ``|nu - nu_ref| <= TOL * innovation_sigma_ref``, NaN at the same places;
* NIS: ``|nis - nis_ref| <= TOL * max(1, nis_ref)``, NaN at the same places; the used mask identical;
* the innovation likelihood (hypotheses.filter_nll): ``|J - J_ref| <= TOL * max(1, |J_ref|)``.

Measured (this machine): 2e-11 to 5e-11 sigma in the states and below 3e-11 in the sigmas on the
campaign's maneuvers; the data gap is the worst case (1.6e-10 sigma in the filtered states): the
first update after it shrinks variances by up to 9e5, and the reference itself moves by 3.7e-10
sigma there when Q and R change by one part in 1e16.
"""
import dataclasses

import numpy as np
import pytest

from ebm import fastfilter
from ebm.aircraft import Inertia
from ebm.dynamics import f as dyn_f
from ebm.dynamics import jacobian as dyn_jacobian
from ebm.ekf import FilterError, ekf
from ebm.estimation import EstimationProblem, estimate, estimation_problem, filter_and_smooth, tuning_for
from ebm.flighttest import simulate_campaign
from ebm.health import assess
from ebm.hypotheses import filter_nll
from ebm.maneuver import Maneuver
from ebm.measurements import h as meas_h
from ebm.measurements import jacobian as meas_jacobian
from ebm.measurements import measurement_model
from ebm.smoother import mbf_smoother

pytestmark = pytest.mark.skipif(not fastfilter.HAVE_NUMBA, reason="numba is not installed")

TOL = 1e-9


@pytest.fixture(scope="module")
def campaign():
    """The default campaign's maneuvers, 5 s after a 3 s trim (161 samples at 20 Hz each)."""
    return simulate_campaign(n_maneuvers=16, maneuver_seconds=5.0, trim_seconds=3.0)


def _reference(problem):
    fr = ekf(problem.model, problem.t, problem.z, problem.x0, problem.P0)
    return fr, mbf_smoother(fr, problem.model.normalize)


def _worst(a, b, scale):
    """The largest ``|a - b| / scale`` where both are finite; NaN patterns must agree."""
    a, b, scale = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(scale, float))
    assert np.array_equal(np.isnan(a), np.isnan(b)), "missing values differ"
    ok = np.isfinite(b)
    return float(np.max(np.abs(a[ok] - b[ok]) / scale[ok])) if ok.any() else 0.0


def assert_equal_to_reference(problem):
    """Run both on ``problem``; assert the module docstring's equality; return the worst ratios."""
    assert fastfilter.unsupported_reason(problem) is None
    fr, sm = fastfilter.filter_and_smooth(problem)
    ref, ref_sm = _reference(problem)
    assert fr.method == "compiled" and ref.method == "reference"
    assert fr.P_post is None and sm.P is None  # lean: no matrices kept
    worst = {
        "x smoothed / sigma": _worst(sm.x, ref_sm.x, ref_sm.sigma),
        "sigma smoothed, relative": _worst(sm.sigma, ref_sm.sigma, ref_sm.sigma),
        "x filtered / sigma": _worst(fr.x_post, ref.x_post, ref.sigma_post),
        "sigma filtered, relative": _worst(fr.sigma_post, ref.sigma_post, ref.sigma_post),
        "innovation / its sigma": _worst(fr.innovation, ref.innovation, ref.innovation_sigma),
        "innovation sigma, relative": _worst(fr.innovation_sigma, ref.innovation_sigma, ref.innovation_sigma),
        "nis": _worst(fr.nis, ref.nis, np.maximum(1.0, np.abs(ref.nis))),
        "filter_nll": abs(filter_nll(fr) - filter_nll(ref)) / max(1.0, abs(filter_nll(ref))),
    }
    assert np.array_equal(fr.used, ref.used)
    assert all(v <= TOL for v in worst.values()), worst
    return fr, sm, ref, ref_sm


def _problem(log, aircraft, **tuning):
    return estimation_problem(log, aircraft, tuning_for(aircraft, **tuning))


def _with_channels(log, t=None, **channels):
    ch = dict(log.channels)
    ch.update(channels)
    return Maneuver(log.name, log.t if t is None else t, ch, log.units, log.metadata, column_order=log.column_order)


@pytest.mark.parametrize("index", [0, 1, 3, 4, 15])  # elevator pumping, Dutch roll, random, stall, loop
def test_compiled_equals_reference_on_the_campaign(campaign, index):
    assert_equal_to_reference(_problem(campaign.maneuvers[index].log, campaign.aircraft))


def test_missing_values_a_missing_sample_and_a_time_gap(campaign):
    """NaN in one channel now and then, one sample with every channel missing, and 0.6 s of samples cut out
    (a gap of 13 nominal intervals: 26 RK4 steps)."""
    log = campaign.maneuvers[3].log
    rng = np.random.default_rng(1)
    keep = np.ones(log.n, bool)
    keep[90:102] = False
    ch = {k: np.asarray(v)[keep].copy() for k, v in log.channels.items()}
    ch["q"][rng.random(ch["q"].size) < 0.1] = np.nan
    ch["alpha_l"][40:60] = np.nan
    for name in ch:
        if name not in ("de", "da", "dr"):
            ch[name][110] = np.nan  # every measurement missing: a pure prediction
    gapped = Maneuver(log.name, log.t[keep], ch, log.units, log.metadata, column_order=log.column_order)
    problem = _problem(gapped, campaign.aircraft)
    fr, _, ref, _ = assert_equal_to_reference(problem)
    assert np.isnan(fr.nis[110]) and not fr.used[110].any()
    assert (~fr.used).sum() > 20


def test_attitude_reference_with_wrapped_heading(campaign):
    """phi, theta, psi measured; the logged heading turned to about 180 deg so that psi and its innovations
    cross +-pi (a constant heading offset changes no other measurement)."""
    log = campaign.maneuvers[1].log
    psi = np.angle(np.exp(1j * (np.asarray(log["psi"]) - np.mean(log["psi"]) + np.pi)))
    assert psi.max() > 3.0 and psi.min() < -3.0  # it does wrap
    problem = _problem(_with_channels(log, psi=psi), campaign.aircraft, use_attitude_reference=True)
    assert {"phi", "theta", "psi"} <= set(problem.channels)
    fr, sm, ref, _ = assert_equal_to_reference(problem)
    j = problem.channels.index("psi")
    assert np.nanmax(np.abs(fr.innovation[:, j])) < 0.5  # the short way round, not 2 pi


def test_tuning_variants_and_a_dropped_channel(campaign):
    """Three RK4 steps per interval, process noise on a Gauss-Markov value, a gyro bias and a vane bias (all
    handled by the kernel's Q_d), other P0 sigmas; and a log whose left alpha vane has no value at all (the
    channel dropped, its calibration states unobserved)."""
    log, ac = campaign.maneuvers[2].log, campaign.aircraft
    tuning = dict(rk4_substeps=3, process_noise={"X": 1e-4, "b_p": 1e-10, "alpha_r_bias": 1e-9},
                  initial_sigma={"u": 2.0, "gyro_bias": 0.01}, force_bandwidth_hz=3.0)
    problem = _problem(log, ac, **tuning)
    assert problem.model.substeps == 3 and problem.model.Q[problem.layout.index("b_p")].any()
    assert_equal_to_reference(problem)
    dropped = _problem(_with_channels(log, alpha_l=np.full(log.n, np.nan)), ac)
    assert dropped.dropped_channels == ("alpha_l",) and "alpha_l" not in dropped.channels
    assert_equal_to_reference(dropped)


@pytest.mark.parametrize("substeps", [1, fastfilter._MERGED, fastfilter._MERGED + 1])
def test_one_step_per_interval_and_the_most_propagated_together(campaign, substeps):
    """The kernel propagates the covariance once over an interval of up to ``_MERGED`` (4) RK4 steps (the
    default two, the three above) and step by step otherwise: one step, the most at once, and one more
    (one by one, as after a gap) equal the reference, which goes step by step always."""
    problem = _problem(campaign.maneuvers[5].log, campaign.aircraft, rk4_substeps=substeps)
    assert problem.model.substeps == substeps
    assert_equal_to_reference(problem)


def _changed_aircraft(ac):
    I = ac.inertia
    s = ac.sensors
    return ac.replace(
        inertia=Inertia(I.Ixx, I.Iyy, I.Izz, I.Ixz + 100.0),
        engine_angular_momentum=(900.0, 30.0, -20.0),
        sensors=dataclasses.replace(s, accelerometer_position=tuple(np.add(s.accelerometer_position, (0.3, -0.1, 0.2))),
                                    airspeed_position=tuple(np.add(s.airspeed_position, (0.5, 0.0, 0.1)))),
    )


def test_changed_inertia_engine_momentum_and_sensor_positions_reach_the_kernel(campaign):
    """Ixz, engine angular momentum (all three axes: a full gyroscopic matrix) and the accelerometer and
    probe positions changed: the compiled run equals the reference on the changed aircraft, and differs from
    the unchanged aircraft's by far more than the tolerance."""
    log, ac = campaign.maneuvers[3].log, campaign.aircraft
    changed = _changed_aircraft(ac)
    fr, sm, _, _ = assert_equal_to_reference(_problem(log, changed))
    base, base_sm = fastfilter.filter_and_smooth(_problem(log, ac))
    assert np.max(np.abs(sm.x - base_sm.x) / base_sm.sigma) > 1e-3
    assert np.nanmax(np.abs(fr.innovation - base.innovation) / base.innovation_sigma) > 1e-3


def test_kernel_model_equals_dynamics_and_measurements_at_random_states(campaign):
    """The kernel's f, F, h, H (evaluate_model) against ebm.dynamics and ebm.measurements at random states,
    every channel (the attitude reference included), the changed aircraft of the test above."""
    log, ac = campaign.maneuvers[0].log, _changed_aircraft(campaign.aircraft)
    channels = ("ax", "ay", "az", "pdot", "qdot", "rdot", "p", "q", "r", "V", "alpha_r", "alpha_l", "beta_r", "h",
                "phi", "theta", "psi")
    mm = measurement_model(ac, channels, ac.layout)
    km = fastfilter.kernel_model(mm)
    problem = _problem(log, ac)
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = problem.x0 + rng.normal(0.0, 0.3, problem.x0.size) * np.maximum(np.abs(problem.x0), 0.1)
        fx, F, y, H = fastfilter.evaluate_model(km, x)
        for got, want in ((fx, dyn_f(0.0, x, None, mm.dynamics)), (F, dyn_jacobian(0.0, x, None, mm.dynamics)),
                          (y, meas_h(0.0, x, None, mm)), (H, meas_jacobian(0.0, x, None, mm))):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_estimate_uses_the_compiled_filter_and_the_reference_on_request(campaign):
    """estimate: compiled by default, reference with Tuning.reference_filter; the same history, health and
    innovation likelihood either way (the lean FilterResult serves filter_nll and assess)."""
    log, ac = campaign.maneuvers[4].log, campaign.aircraft
    fast = estimate(log, ac, keep_filter=True)
    ref = estimate(log, ac, tuning_for(ac, reference_filter=True), keep_filter=True)
    assert fast.filter_result.method == "compiled" and fast.filter_result.D is None
    assert ref.filter_result.method == "reference" and ref.filter_result.D is not None
    assert _worst(fast.x, ref.x, ref.sigma) <= TOL and _worst(fast.sigma, ref.sigma, ref.sigma) <= TOL
    assert _worst(fast.sigma_filter, ref.sigma_filter, ref.sigma_filter) <= TOL
    assert abs(filter_nll(fast.filter_result) - filter_nll(ref.filter_result)) <= TOL * abs(filter_nll(ref.filter_result))
    assert fast.health.diverged == ref.health.diverged and fast.health.message == ref.health.message
    for a, b in zip(fast.health.channels, ref.health.channels):
        assert a.samples == b.samples
        assert a.nis_mean == pytest.approx(b.nis_mean, rel=1e-9)
        np.testing.assert_allclose(a.autocorrelation, b.autocorrelation, rtol=1e-7, atol=1e-9)
    h2 = assess(fast.filter_result, fast.channels)
    np.testing.assert_allclose(h2.nis_window, ref.health.nis_window, rtol=1e-9)


def test_unsupported_models_fall_back_to_the_reference(campaign):
    """A layout with an extra state, a problem without its measurement model, a non-diagonal Q and callbacks
    that are not the kernel's model: unsupported_reason says why, and filter_and_smooth runs the reference."""
    log, ac = campaign.maneuvers[0].log, campaign.aircraft
    problem = _problem(log, ac)
    # an augmented layout: one extra (constant) state after the calibrations
    layout = problem.layout.extend(["lag"])
    mm = measurement_model(ac, problem.channels, layout)
    n = layout.n
    Q = np.zeros((n, n))
    Q[:-1, :-1] = problem.model.Q
    P0 = np.eye(n) * 1e-4
    P0[:-1, :-1] = problem.P0
    model = dataclasses.replace(
        problem.model, f=lambda x: dyn_f(0.0, x, None, mm.dynamics), F=lambda x: dyn_jacobian(0.0, x, None, mm.dynamics),
        h=lambda x: meas_h(0.0, x, None, mm), H=lambda x: meas_jacobian(0.0, x, None, mm), Q=Q)
    augmented = EstimationProblem(model, problem.t, problem.z, np.append(problem.x0, 0.0), P0, layout,
                                  problem.channels, (), mm)
    Qfull = problem.model.Q.copy()
    Qfull[0, 1] = Qfull[1, 0] = 1e-6
    other_h = dataclasses.replace(problem.model, h=lambda x, h0=problem.model.h: h0(x) + 1e-3)
    cases = {
        "extra states": augmented,
        "no measurement model": dataclasses.replace(problem, measurement_model=None),
        "not diagonal": dataclasses.replace(problem, model=dataclasses.replace(problem.model, Q=Qfull)),
        "differ": dataclasses.replace(problem, model=other_h),
    }
    for words, case in cases.items():
        reason = fastfilter.unsupported_reason(case)
        assert reason is not None and words in reason, (words, reason)
        fr, sm = filter_and_smooth(case)
        assert fr.method == "reference" and sm.P is not None
        with pytest.raises(ValueError, match="does not support"):
            fastfilter.filter_and_smooth(case)
    fr, sm = filter_and_smooth(augmented)
    ref, ref_sm = _reference(augmented)
    np.testing.assert_array_equal(sm.x, ref_sm.x)


def test_a_failing_filter_raises_like_the_reference(campaign):
    problem = _problem(campaign.maneuvers[0].log, campaign.aircraft)
    bad = dataclasses.replace(problem, x0=np.full_like(problem.x0, np.nan))
    with pytest.raises(FilterError, match="initial state or covariance is not finite"):
        fastfilter.filter_and_smooth(bad)
    with pytest.raises(FilterError, match="initial state or covariance is not finite"):
        ekf(bad.model, bad.t, bad.z, bad.x0, bad.P0)
    x0 = problem.x0.copy()
    x0[problem.layout.IU] = 1e153  # the state overflows in the first interval
    huge = dataclasses.replace(problem, x0=x0)
    assert fastfilter.unsupported_reason(huge) is None
    with pytest.raises(FilterError, match=r"not finite at t = ") as fast_error:
        fastfilter.filter_and_smooth(huge)
    with np.errstate(all="ignore"), pytest.raises(FilterError, match=r"not finite at t = ") as ref_error:
        ekf(huge.model, huge.t, huge.z, huge.x0, huge.P0)
    assert str(fast_error.value) == str(ref_error.value)
    R = problem.model.R * 0.0  # no measurement noise and a channel with no prior uncertainty: D singular
    P0 = problem.P0.copy()
    i = problem.layout.ZPOS
    P0[i, i] = 0.0
    singular = dataclasses.replace(problem, P0=P0, model=dataclasses.replace(problem.model, R=R))
    with pytest.raises(FilterError, match=r"not positive definite at t = ") as fast_error:
        fastfilter.filter_and_smooth(singular)
    with pytest.raises(FilterError, match=r"not positive definite at t = ") as ref_error:
        ekf(singular.model, singular.t, singular.z, singular.x0, singular.P0)
    assert str(fast_error.value) == str(ref_error.value)


def test_stored_bytes_per_sample_is_what_the_kernel_allocates(campaign):
    """The module docstring's count: the forward pass's stored and kept arrays, per sample."""
    problem = _problem(campaign.maneuvers[0].log, campaign.aircraft)
    km = fastfilter.kernel_model(problem.measurement_model)
    N, m = problem.z.shape
    status, _, kept, stored = fastfilter._forward(
        problem.t, problem.z, problem.x0, problem.P0, np.diag(problem.model.Q).copy(), np.diag(problem.model.R).copy(),
        np.asarray(problem.model.wrapped), 2, 0.05, km, np.empty(N * fastfilter._stored_doubles(problem.layout.n, m)))
    assert status == 0
    total = sum(a.nbytes for a in kept) + sum(a.nbytes for a in stored)
    assert total == N * fastfilter.stored_bytes_per_sample(problem.layout.n, m)
    assert fastfilter.stored_bytes_per_sample() * 180_000 < 4e9  # a 1-hour 50 Hz log in well under 24 GB


def test_further_sensor_calibrations_reach_the_kernel(campaign):
    """Accelerometer, angular-accelerometer, airspeed and attitude calibrations as states: compiled = reference."""
    ac = campaign.aircraft.replace(filter={"calibrations": ["accelerometer_bias", "angular_accelerometer_bias",
                                                             "airspeed_bias", "airspeed_scale", "attitude_bias"]})
    assert_equal_to_reference(_problem(campaign.maneuvers[4].log, ac, use_attitude_reference=True))
