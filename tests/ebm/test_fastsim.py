"""The compiled validation flight (ebm.fastsim) is the Python one (ebm.simulate.fly_model, reference=True)
and the compiled model evaluation is AeroModel.evaluate_one: the same numbers to round-off."""
import numpy as np
import pytest

from ebm.fastsim import coefficients_at, compile_model, fly_compiled
from ebm.simulate import simulate_model


def test_the_compiled_model_is_evaluate_one_everywhere(default_run):
    """Random points over and far beyond the grid, both signs of sideslip (the fold), with alpha_dot_hat and
    every control: the blend, the mirrored lateral coefficients and the nearest-subspace fallback."""
    model = default_run.model
    cm = compile_model(model)
    rng = np.random.default_rng(3)
    nearest = 0
    for _ in range(3000):
        pt = {"alpha": np.radians(rng.uniform(-20, 60)), "beta": np.radians(rng.uniform(-40, 40)),
              "p_hat": rng.normal(0, 0.05), "q_hat": rng.normal(0, 0.05), "r_hat": rng.normal(0, 0.05),
              "alpha_dot_hat": rng.normal(0, 0.02)}
        pt.update({c: np.radians(rng.uniform(-25, 25)) for c in model.controls})
        ref = model.evaluate_one(pt)
        got = coefficients_at(cm, pt)
        for c in ref:
            assert got[c] == pytest.approx(ref[c], rel=1e-12, abs=1e-13), (c, pt)
        a_c, b_c = model._centres()
        nearest += abs(pt["alpha"]) > a_c[-1] + 0.2
    assert nearest > 100  # the fallback was exercised


def test_the_compiled_flight_is_the_python_flight(default_run):
    """The whole validation flights of six maneuvers (every one flies to its end), and a flight that leaves the
    envelope: the same states at every sample, the same stop."""
    r = default_run
    stopped = negative_beta = 0
    for sh in r.smoothed[:4] + r.smoothed[6:8]:
        ref = simulate_model(r.model, r.aircraft, sh, reference=True)
        got = simulate_model(r.model, r.aircraft, sh)
        assert got.stopped_at == ref.stopped_at and got.message == ref.message
        assert np.array_equal(np.isnan(got.x), np.isnan(ref.x))
        ok = np.isfinite(ref.x)
        scale = np.maximum(1.0, np.abs(ref.x[ok]))
        assert np.max(np.abs(got.x[ok] - ref.x[ok]) / scale) < 1e-9, sh.name
        np.testing.assert_allclose(got.y, ref.y, rtol=1e-9, atol=1e-9)
        stopped += ref.stopped_at is not None
        u, v, w = ref.x[ok.all(axis=1)][:, r.aircraft.layout.VEL].T
        negative_beta += bool(np.any(v < -0.5))
    assert negative_beta >= 1  # a flight mirrored its sideslip
    # and one that must leave the envelope: pitched up 90 deg at 3.2 m/s, gravity takes V below 3 m/s at once
    from ebm.simulate import fly_model

    sh = r.smoothed[0]
    S = sh.layout
    x0 = sh.x[0].copy()
    x0[S.VEL] = (3.2, 0.0, 0.0)
    x0[S.QUAT] = (np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0)
    controls = {c: sh.maneuver[c] for c in r.model.controls}
    ref = fly_model(r.model, r.aircraft, x0, sh.t, controls, layout=S, reference=True)
    got = fly_model(r.model, r.aircraft, x0, sh.t, controls, layout=S)
    assert ref[1] is not None and ref[1] < sh.t[0] + 1.0 and got[1:] == ref[1:]
    assert np.array_equal(np.isnan(got[0]), np.isnan(ref[0]))
    ok = np.isfinite(ref[0])
    assert np.allclose(got[0][ok], ref[0][ok], rtol=1e-9, atol=1e-9)


def test_a_control_the_model_needs_must_be_given(default_run):
    r = default_run
    sh = r.smoothed[0]
    controls = {c: sh.maneuver[c] for c in r.model.controls if c != "de"}
    with pytest.raises(ValueError, match="de"):
        fly_compiled(r.model, r.aircraft, sh.x[0], sh.t, controls)
