"""Filter health on a linear system where consistency is known exactly."""
import numpy as np

from ebm.ekf import ekf
import pytest

from ebm.health import HealthConfig, assess

from .test_ekf_smoother import DT, _model, _simulate, _system


def _run(R_filter_scale=1.0, N=600, seed=1):
    A, Q, C, R = _system()
    _, z = _simulate(A, Q, C, R, N, np.random.default_rng(seed))
    res = ekf(_model(A, Q, C, R * R_filter_scale, substeps=4), DT * np.arange(N), z, np.zeros(6), np.eye(6))
    return assess(res, ("y1", "y2", "y3"), HealthConfig(window_seconds=1.0, max_excursion_seconds=2.0))


def test_a_consistent_filter_is_healthy_with_unit_nis_and_white_innovations():
    """Right noise model: healthy, mean NIS ~ 1 per channel, innovations white."""
    h = _run()
    assert not h.diverged and h.time is None and "healthy" in h.message
    for c in h.channels:
        assert 0.85 < c.nis_mean < 1.15, (c.channel, c.nis_mean)
        assert c.nonwhite_share <= 0.2
        assert c.autocorrelation.shape == (10,)
    assert 2.5 < np.nanmean(h.nis) < 3.5  # chi-square with 3 degrees of freedom


def test_an_overconfident_filter_is_reported_diverged_with_time_and_channel():
    """A filter that believes its sensors 100 times too much leaves the chi-square bound and says where."""
    h = _run(R_filter_scale=0.01)
    assert h.diverged
    assert h.channel in ("y1", "y2", "y3") and h.time is not None
    assert h.channel_health(h.channel).longest_excursion_seconds > 2.0
    assert h.channel in h.message and f"{h.time:.2f}" in h.message


def test_autocorrelation_keeps_time_with_missing_samples():
    """An MA(1) sequence (rho_1 = theta / (1 + theta^2) = 0.5) reads 0.5 at lag 1 with 30 % of samples missing."""
    from ebm.health import autocorrelation

    rng = np.random.default_rng(0)
    w = rng.normal(size=40001)
    e = w[1:] + 1.0 * w[:-1]
    rho_full, _ = autocorrelation(e, 3)
    e_missing = e.copy()
    e_missing[rng.random(e.size) < 0.3] = np.nan
    rho, pairs = autocorrelation(e_missing, 3)
    assert rho_full[0] == pytest.approx(0.5, abs=0.02) and abs(rho_full[1]) < 0.02
    assert rho[0] == pytest.approx(0.5, abs=0.02) and abs(rho[1]) < 0.02
    assert pairs[0] == pytest.approx(0.49 * e.size, rel=0.03)


def test_coloured_innovations_are_flagged_as_not_white():
    """A filter that lags the data (process noise 10^4 times too small) has strongly correlated innovations, warned."""
    A, Q, C, R = _system()
    _, z = _simulate(A, Q, C, R, 600, np.random.default_rng(2))
    res = ekf(_model(A, Q * 1e-4, C, R, substeps=4), DT * np.arange(600), z, np.zeros(6), np.eye(6))
    h = assess(res, ("y1", "y2", "y3"))
    assert max(c.autocorrelation[0] for c in h.channels) > 0.5
    assert h.nonwhite_channels and "far from white" in h.message
    assert not _run().nonwhite_channels  # and the consistent filter is not warned


def test_a_single_outlier_is_no_divergence_and_is_timed_where_it_is():
    """One wild sample (12 sigma) is no divergence; its excursion starts at its own time, not a window earlier,
    and lasts only while the filter recovers (well under the 1 s window)."""
    A, Q, C, R = _system()
    _, z = _simulate(A, Q, C, R, 600, np.random.default_rng(5))
    z[200, 0] += 12.0 * np.sqrt(R[0, 0] + 0.05)
    res = ekf(_model(A, Q, C, R, substeps=4), DT * np.arange(600), z, np.zeros(6), np.eye(6))
    h = assess(res, ("y1", "y2", "y3"))
    c = h.channel_health("y1")
    assert not h.diverged
    assert c.longest_excursion_start == pytest.approx(DT * 200) and DT <= c.longest_excursion_seconds < 0.5


def _burst(start_s, stop_s, seed=7):
    """The consistent linear filter on data whose channel y2 (the one without a bias state to absorb an offset) is
    offset by 8 sigma from start_s to stop_s."""
    A, Q, C, R = _system()
    _, z = _simulate(A, Q, C, R, 900, np.random.default_rng(seed))
    t = DT * np.arange(900)
    z[(t >= start_s) & (t < stop_s), 1] += 8.0 * np.sqrt(R[1, 1] + 0.05)
    res = ekf(_model(A, Q, C, R, substeps=4), t, z, np.zeros(6), np.eye(6))
    return assess(res, ("y1", "y2", "y3"), HealthConfig(window_seconds=1.0, max_excursion_seconds=2.0)), t[-1] + DT


def test_a_brief_disagreement_is_kept_with_its_window_reported():
    """Bad data for a few seconds in the middle of the record: the filter leaves its bound and comes back; the run is
    kept (not diverged) and the excursion is reported with its channel, start and duration."""
    h, duration = _burst(10.0, 14.0)
    assert not h.diverged and h.outside_bounds and duration > 30
    (e,) = [e for e in h.excursions if e.channel == "y2"]
    assert 9.5 <= e.start <= 11.0 and 2.0 < e.seconds <= 5.0
    assert "outside its bounds" in h.message and "y2 from t = " in h.message
    assert h.channel_health("y2").long_excursion_share == pytest.approx(e.seconds / duration)


def test_data_that_disagree_to_the_end_or_for_long_are_divergence():
    """The same disagreement lasting to the end of the record (the filter never comes back), or for more than a
    quarter of it in the middle, is divergence, with the reason in the message."""
    h, _ = _burst(25.0, 1e9)
    assert h.diverged and h.channel == "y2" and "never came back" in h.message and not h.excursions
    h, duration = _burst(5.0, 20.0)
    assert h.diverged and h.channel == "y2" and "% of the record" in h.message
