"""Filter health on a linear system where consistency is known exactly."""
import numpy as np

from ebm.ekf import ekf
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
