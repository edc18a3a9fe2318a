"""Noise statistics from the data (ebm.noise): the E-step's sums, the likelihood gradient they are, and EM
recovering the simulator's sensor noise."""
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from ebm import noise
from ebm.aircraft import aircraft_from_dict, aircraft_to_dict
from ebm.estimation import estimate, estimation_problem, filter_and_smooth, noise_tuning, tuning_for


@pytest.fixture(scope="module")
def pumping(default_campaign):
    """The elevator pumping of the default campaign, its filter problem and the simulator's noise per channel."""
    sim = default_campaign.maneuvers[0]
    problem = estimation_problem(sim.log, default_campaign.aircraft)
    true = np.array([sim.sensed.noise_sigma[c] for c in problem.channels])
    return sim, problem, true


def test_gm_noise_shape_is_the_integral_of_the_triple_integrators_noise():
    """int_0^h a(s) a(s)^T ds with a(s) = (s^2/2, s, 1), by quadrature."""
    h = 0.05
    a = [lambda s: s * s / 2, lambda s: s, lambda s: 1.0]
    M = np.array([[integrate.quad(lambda s: a[i](s) * a[j](s), 0, h, epsabs=0, epsrel=1e-12)[0] for j in range(3)]
                  for i in range(3)])
    assert np.allclose(noise.gm_noise_shape(h), M, rtol=1e-10, atol=0)


def test_white_noise_sigma_and_quantisation_step():
    """The second-difference estimate recovers white noise on a smooth signal; a quantised channel shows its step."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 30, 0.04)
    smooth = 0.2 * np.sin(2 * np.pi * 0.3 * t)
    z = smooth + rng.normal(0, 0.01, t.size)
    assert noise.white_noise_sigma(z) == pytest.approx(0.01, rel=0.06)
    q = np.round((smooth + 1e-4 * rng.normal(size=t.size)) / 0.005) * 0.005
    assert noise.quantisation_step(q) == pytest.approx(0.005, rel=1e-9)
    assert noise.quantisation_step(z) == 0.0
    assert np.isnan(noise.white_noise_sigma(z[:5]))


def test_compiled_statistics_equal_the_reference_smoothers(pumping):
    """h_i^T P_k|N h_i, the Gauss-Markov statistic and the white-noise statistic of u, v, w, z from the compiled
    smoother equal the reference's full matrices (mbf_smoother with its adjoints) to 1e-9."""
    _, problem, _ = pumping
    fr, sm = filter_and_smooth(problem)
    frr, smr = filter_and_smooth(problem, reference=True, adjoints=True)
    hph, gms = noise.statistics(problem, fr, sm)
    hph_r, gms_r = noise.statistics(problem, frr, smr)
    assert gms.shape[1] == 10 and np.array_equal(np.isnan(hph), np.isnan(hph_r)) and np.isnan(gms[0]).all()
    ok = np.isfinite(hph_r)
    assert np.max(np.abs(hph[ok] - hph_r[ok]) / np.abs(hph_r[ok])) < 1e-9
    assert np.max(np.abs(gms[1:] - gms_r[1:])) < 1e-9 * np.max(np.abs(gms_r[1:]))


def test_the_e_step_sums_are_the_likelihood_gradient(pumping):
    """Fisher's identity: d NLL / d q_b = -1/2 sum_k gms_kb and d NLL / d r_i = -1/2 sum_k (eps^2 + hph - r_i) / r_i^2,
    against central differences of the filter's own negative log-likelihood (an independent answer).

    Exact for a linear model; the channels checked are those whose measurement equation is linear in the
    states (or nearly, at these rates).  A vane's (``(1 + a) atan2(w, u) + b``) differs by its linearisation,
    12 % here: EM then climbs the extended filter's likelihood approximately, which the iteration's check of
    the likelihood guards."""
    _, problem, _ = pumping
    gi = noise._gm_indices(problem.layout)
    r, q = np.diag(problem.model.R).copy(), np.diag(problem.model.Q)[gi].copy()
    fr, sm = filter_and_smooth(problem)
    hph, gms = noise.statistics(problem, fr, sm)
    eps = problem.z - problem.model.h(sm.x)
    used = np.isfinite(problem.z)

    def nll(r_, q_):
        return noise.innovation_nll(filter_and_smooth(noise._with_noise(problem, r_, q_))[0])

    for b in (2, 4):  # Z and M, the blocks the elevator pumping excites
        dq = 1e-3 * q[b]
        up, down = q.copy(), q.copy()
        up[b] += dq
        down[b] -= dq
        numeric = (nll(r, up) - nll(r, down)) / (2 * dq)
        assert -0.5 * np.nansum(gms[:, b]) == pytest.approx(numeric, rel=0.02)
    for i in (problem.channels.index("az"), problem.channels.index("q"), problem.channels.index("h")):
        dr = 1e-4 * r[i]
        up, down = r.copy(), r.copy()
        up[i] += dr
        down[i] -= dr
        numeric = (nll(up, q) - nll(down, q)) / (2 * dr)
        u = used[:, i]
        analytic = -0.5 * np.sum(eps[u, i] ** 2 + hph[u, i] - r[i]) / r[i] ** 2
        assert analytic == pytest.approx(numeric, rel=0.03), problem.channels[i]


def test_em_recovers_the_simulators_noise_from_a_wrong_start(pumping):
    """Every channel's sigma started 3x too large or too small comes back within 10 % of the simulator's (white
    noise plus quantisation), and the likelihood rises.  So far from the answer EM needs more passes than the
    default (from the data's own white-noise level it needs a few: the next test)."""
    _, problem, true = pumping
    start = true * np.where(np.arange(true.size) % 2, 3.0, 1 / 3)
    gi = noise._gm_indices(problem.layout)
    wrong = noise._with_noise(problem, start**2, np.diag(problem.model.Q)[gi])
    _, fr, _, est = noise.estimate_noise(wrong, np.ones(true.size, bool), noise.NoiseConfig(max_iterations=40))
    ratio = est.sigma / true
    assert np.all(np.abs(ratio - 1) < 0.1), dict(zip(problem.channels, np.round(ratio, 3)))
    assert est.nll[0] - min(est.nll) > 1000 and est.iterations <= 40
    assert noise.innovation_nll(fr) == pytest.approx(min(est.nll))


def test_auto_sigmas_come_within_20_percent_of_the_simulators(default_campaign):
    """Every sigma "auto", all 16 maneuvers with the default passes: the campaign's estimate of each sensor (the
    median over its maneuvers) within 10 % of the simulator's noise, every maneuver's within 25 % (the loop's
    qdot is the worst: its smooth pitching moment and the qdot noise trade), and every filter healthy."""
    d = aircraft_to_dict(default_campaign.aircraft)
    for key, section in d["sensors"].items():
        for s in (section.values() if key == "vanes" else [section]):
            s["sigma"] = "auto"
    ac = aircraft_from_dict(d)
    ratios: dict[str, list] = {}
    for sim in default_campaign.maneuvers:
        sh = estimate(sim.log, ac)
        assert sh.noise.estimated.all() and not sh.health.diverged, sim.name
        for c in sh.channels:
            ratios.setdefault(c, []).append(sh.noise.sigma_of(c) / sim.sensed.noise_sigma[c])
    assert len(ratios) == 14
    medians = {c: float(np.median(r)) for c, r in ratios.items()}
    assert all(abs(m - 1) < 0.1 for m in medians.values()), medians
    worst = {c: float(np.max(np.abs(np.array(r) - 1))) for c, r in ratios.items()}
    assert all(w < 0.25 for w in worst.values()), worst


def test_auto_sigmas_in_the_aircraft_file_are_estimated_per_maneuver(default_campaign, pumping):
    """Sigmas marked "auto" (or not given) are estimated from the log; the rest are kept; the file round-trips;
    noise_tuning reruns the filter on the same noise without estimating again."""
    sim, problem, true = pumping
    d = aircraft_to_dict(default_campaign.aircraft)
    d["sensors"]["accelerometer"]["sigma"] = "auto"
    del d["sensors"]["vanes"]["alpha_r"]["sigma"]
    ac = aircraft_from_dict(d)
    assert set(ac.sensors.auto_sigma) == {"accelerometer", "alpha_r"}
    assert aircraft_from_dict(aircraft_to_dict(ac)) == ac
    assert aircraft_to_dict(ac)["sensors"]["accelerometer"]["sigma"] == "auto"
    sh = estimate(sim.log, ac)
    est = sh.noise
    assert est is not None and set(np.array(est.channels)[est.estimated]) == {"ax", "ay", "az", "alpha_r"}
    for c in ("ax", "ay", "az", "alpha_r"):
        assert est.sigma_of(c) == pytest.approx(sim.sensed.noise_sigma[c], rel=0.2), c
        assert sh.measurement_sigma[c] == pytest.approx(est.sigma_of(c))
    assert sh.measurement_sigma["alpha_l"] == ac.sensors.vane("alpha_l").sigma  # given: kept
    assert not np.allclose(est.q, est.q_start)  # the densities are estimated with them
    again = estimate(sim.log, ac, noise_tuning(tuning_for(ac), sh))
    assert again.noise is None and np.allclose(again.x, sh.x, rtol=0, atol=1e-9 * np.abs(sh.x).max())
    fixed = estimate(sim.log, ac, replace(tuning_for(ac), estimate_noise=False))
    assert fixed.noise is None  # false: no estimation; the auto sigmas start from the data's white-noise level
    assert fixed.measurement_sigma["az"] == pytest.approx(noise.white_noise_sigma(sim.log["az"]))


def test_estimate_noise_true_estimates_the_given_sigmas_too(pumping, default_campaign):
    """filter.estimate_noise true: the file's sigmas are starting values, every channel estimated."""
    sim, _, true = pumping
    d = aircraft_to_dict(default_campaign.aircraft)
    d["filter"]["estimate_noise"] = True
    d["sensors"]["gyro"]["sigma"] = 3 * d["sensors"]["gyro"]["sigma"]
    ac = aircraft_from_dict(d)
    sh = estimate(sim.log, ac)
    assert sh.noise.estimated.all()
    assert sh.noise.sigma_of("q") == pytest.approx(sim.sensed.noise_sigma["q"], rel=0.2)


@pytest.mark.parametrize("bad, message", [
    ({"sigma": "automatic"}, 'must be a number > 0 or "auto"'),
    ({"sigma": -1.0}, "must be > 0"),
])
def test_bad_sigmas_are_refused(default_campaign, bad, message):
    d = aircraft_to_dict(default_campaign.aircraft)
    d["sensors"]["gyro"].update(bad)
    with pytest.raises(ValueError, match=message):
        aircraft_from_dict(d, source="ac.json")
    d = aircraft_to_dict(default_campaign.aircraft)
    d["filter"]["estimate_noise"] = "yes"
    with pytest.raises(ValueError, match="filter.estimate_noise"):
        aircraft_from_dict(d, source="ac.json")


def test_a_wandering_altimeter_error_is_the_altitudes_model_noise(default_campaign):
    """An altimeter whose error wanders as a random walk of 2 m^2/s (7.5 m over the maneuver, as a static-pressure
    error in sideslip may): EM finds the altitude state's model-noise density within a factor of 2 of it in each
    of three realisations (one maneuver's walk determines its density loosely) from the default's 200 times
    smaller start, and the altitude channel's own white-noise sigma within 20 %."""
    from ebm.maneuver import Maneuver

    sim = default_campaign.maneuvers[0]
    log = sim.log
    dt = float(np.median(np.diff(log.t)))
    found = []
    for seed in (11, 12, 13):
        walk = np.cumsum(np.random.default_rng(seed).normal(0.0, np.sqrt(2.0 * dt), log.n))
        wandering = Maneuver(log.name, log.t, {**log.channels, "h": log["h"] + walk}, log.units, log.metadata)
        problem = estimation_problem(wandering, default_campaign.aircraft)
        assert [problem.layout.names[i] for i in noise.process_indices(problem)[6:]] == ["u", "v", "w", "z"]
        _, _, _, est = noise.estimate_noise(problem, np.ones(len(problem.channels), bool),
                                            noise.NoiseConfig(max_iterations=30, likelihood_tolerance=1e-9))
        found.append(dict(zip(est.process_states, est.q))["z"])
        assert est.sigma_of("h") == pytest.approx(sim.sensed.noise_sigma["h"], rel=0.2)
    assert all(1.0 < q < 4.0 for q in found), found
