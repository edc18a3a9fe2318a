"""The benchmark's filterpy baseline does the work ebm does: the same filter, and a Rauch-Tung-Striebel
smoother that equals ebm's modified Bryson-Frazier smoother (a textbook identity for a linear model;
for the EKF without the quaternion renormalisation, which the RTS pass sees through the priors and the
MBF adjoint does not)."""
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("filterpy")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from filterpy_baseline import filterpy_smooth, max_sigma_difference  # noqa: E402

from ebm.ekf import EKFModel, ekf  # noqa: E402
from ebm.estimation import EstimationProblem, estimation_problem  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from ebm.smoother import mbf_smoother  # noqa: E402
from ebm.states import StateLayout  # noqa: E402


def test_baseline_equals_ebm_on_a_linear_model_with_gaps():
    rng = np.random.default_rng(4)
    n, m, N, dt = 4, 2, 200, 0.05
    A = np.array([[0, 1, 0, 0], [-4, -0.4, 1, 0], [0, 0, 0, 1], [0, 0, -9, -0.6]], float)
    C = rng.standard_normal((m, n))
    model = EKFModel(f=lambda x: A @ x, F=lambda x: A, h=lambda x: C @ x, H=lambda x: C,
                     Q=np.diag([0, 0.1, 0, 0.2]), R=np.diag([0.01, 0.04]), substeps=3)
    t = dt * np.arange(N)
    t[120:] += 0.3  # a gap: more RK4 steps over it
    z = rng.standard_normal((N, m))
    z[50:60, 0] = np.nan  # a channel missing for a while
    z[70] = np.nan  # a sample with nothing
    problem = EstimationProblem(model, t, z, np.zeros(n), np.eye(n), StateLayout(), ("a", "b"))
    fr = ekf(model, t, z, problem.x0, problem.P0)
    sm = mbf_smoother(fr)
    base = filterpy_smooth(problem)
    np.testing.assert_allclose(base.x_filter, fr.x_post, rtol=0, atol=1e-10)
    np.testing.assert_allclose(base.x, sm.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(base.P, sm.P, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def short_maneuver():
    c = simulate_campaign(n_maneuvers=4, seed=2, maneuver_seconds=5.0, trim_seconds=3.0)
    return c.maneuvers[3].log, c.aircraft


def test_baseline_filters_and_smooths_an_ebm_maneuver_as_ebm_does(short_maneuver):
    m, aircraft = short_maneuver
    problem = estimation_problem(m, aircraft)
    problem = dataclasses.replace(problem, model=dataclasses.replace(problem.model, normalize=None))
    fr = ekf(problem.model, problem.t, problem.z, problem.x0, problem.P0)
    sm = mbf_smoother(fr)
    base = filterpy_smooth(problem)
    assert problem.x0.size == 38
    assert max_sigma_difference(base.x_filter, fr.x_post, sm.sigma) < 1e-8
    assert max_sigma_difference(base.x, sm.x, sm.sigma) < 1e-6
    np.testing.assert_allclose(np.sqrt(np.diagonal(base.P, axis1=1, axis2=2)), sm.sigma, rtol=1e-6)
