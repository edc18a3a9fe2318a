"""The measurement model, Eqs. (8)-(18): analytic Jacobian and an independent vector-form check."""
import numpy as np
import pytest

from ebm import measurements as Mm
from ebm.builtin_aircraft import builtin_aircraft
from ebm.dynamics import angular_acceleration

from .jacobian_check import central_difference, max_relative_error, random_state, worst_jacobian_error

ALL_2_32 = ["ax", "ay", "az", "pdot", "qdot", "rdot", "p", "q", "r", "V", "alpha_r", "alpha_l", "beta_r", "h"]


@pytest.mark.parametrize("name,channels", [
    ("schweizer-2-32", ALL_2_32),
    ("schweizer-2-32", ["h", "beta_r", "V", "alpha_l", "q", "az"]),
    ("navion", ["ax", "ay", "az", "p", "q", "r", "V", "alpha_boom", "beta_boom", "h"]),
])
def test_jacobian_matches_central_differences_at_100_states(name, channels):
    """H of Eq. (24) equals the central-difference Jacobian of h at 100 random states (< 1e-6 relative)."""
    ac = builtin_aircraft(name).replace(engine_angular_momentum=(800.0, 30.0, -50.0))
    model = Mm.measurement_model(ac, channels)
    rng = np.random.default_rng(21)
    states = [random_state(model.layout, rng) for _ in range(100)]
    worst = worst_jacobian_error(lambda z: Mm.h(0.0, z, None, model), lambda z: Mm.jacobian(0.0, z, None, model), states)
    assert worst < 1e-6


def test_h_agrees_with_the_vector_form():
    """Accelerometer f + w_dot x r + w x (w x r); vanes atan2 of v + w x r with scale and bias; gyro biases; -z."""
    ac = builtin_aircraft()
    model = Mm.measurement_model(ac, ALL_2_32)
    S = model.layout
    rng = np.random.default_rng(2)
    s = ac.sensors
    for _ in range(20):
        x = random_state(S, rng)
        y = dict(zip(model.channels, Mm.h(0.0, x, None, model)))
        v, w = x[S.VEL], x[S.RATES]
        wdot = angular_acceleration(x, model.dynamics)
        r = np.array(s.accelerometer_position)
        acc = x[S.FORCES] + np.cross(wdot, r) + np.cross(w, np.cross(w, r))
        assert np.allclose([y["ax"], y["ay"], y["az"]], acc, atol=1e-12)
        assert np.allclose([y["pdot"], y["qdot"], y["rdot"]], wdot)
        assert np.allclose([y["p"], y["q"], y["r"]], w + x[S.GYRO_BIAS])
        assert y["V"] == pytest.approx(np.linalg.norm(v + np.cross(w, s.airspeed_position)))
        for vane in s.vanes:
            u1, v1, w1 = v + np.cross(w, vane.position)
            angle = np.arctan2(w1, u1) if vane.kind == "alpha" else np.arctan2(v1, u1)
            expected = (1 + x[S.vane_scale(vane.name)]) * angle + x[S.vane_bias(vane.name)]
            assert y[vane.name] == pytest.approx(expected, abs=1e-14)
        assert y["h"] == -x[S.ZPOS]


def test_channels_are_put_in_vector_order_with_their_sigmas():
    """Any subset of channels in any order gives the fixed order and the aircraft file's sigmas."""
    ac = builtin_aircraft()
    model = Mm.measurement_model(ac, ["h", "beta_r", "p", "ax", "alpha_r", "V"])
    assert model.channels == ("ax", "p", "V", "alpha_r", "beta_r", "h")
    s = ac.sensors
    assert np.allclose(model.sigma, [s.accelerometer_sigma, s.gyro_sigma, s.airspeed_sigma,
                                     s.vane("alpha_r").sigma, s.vane("beta_r").sigma, s.altimeter_sigma])
    assert Mm.measurement_channels(ac, ["t", "de", "phi", "thrust", "q", "alpha_l"]) == ("q", "alpha_l")


def test_unknown_channels_are_refused_with_their_name():
    """A vane the aircraft file does not declare, or a non-measurement, is an error naming it."""
    ac = builtin_aircraft()
    with pytest.raises(ValueError, match="alpha_boom"):
        Mm.measurement_channels(ac, ["alpha_boom", "q"])
    with pytest.raises(ValueError, match="'thrust' is not a measurement"):
        Mm.measurement_model(ac, ["thrust"])


def test_measurement_sigma_override_from_the_filter_section():
    """filter.measurement_sigma replaces a channel's sigma."""
    d = builtin_aircraft()
    from ebm.aircraft import aircraft_from_dict, aircraft_to_dict

    raw = aircraft_to_dict(d)
    raw["filter"] = {"measurement_sigma": {"q": 0.01}}
    model = Mm.measurement_model(aircraft_from_dict(raw), ["p", "q"])
    assert list(model.sigma) == [d.sensors.gyro_sigma, 0.01]


def test_derived_alpha_dot_is_not_taken_for_a_vane():
    """A log's extra 'alpha_dot' channel is no measurement and no undeclared vane."""
    assert Mm.measurement_channels(builtin_aircraft(), ["alpha_dot", "alpha_r", "q"]) == ("q", "alpha_r")


def test_attitude_reference_channels_and_their_jacobian():
    """phi, theta, psi of h equal frames.euler_from_quat; their Jacobian matches central differences (|theta| < 60 deg)."""
    from ebm.frames import euler_from_quat, quat_from_euler

    ac = builtin_aircraft()
    model = Mm.measurement_model(ac, ["q", "phi", "theta", "psi"])
    assert model.channels == ("q", "phi", "theta", "psi")
    assert Mm.measurement_channels(ac, ["phi", "theta", "psi", "q"]) == ("q",)  # only on request
    S = model.layout
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(100):
        x = random_state(S, rng)
        x[S.QUAT] = quat_from_euler(rng.uniform(-3, 3), rng.uniform(-1.0, 1.0), rng.uniform(-3, 3)) * rng.uniform(0.9, 1.1)
        y = Mm.h(0.0, x, None, model)
        assert np.allclose(y[1:], euler_from_quat(x[S.QUAT]), atol=1e-12)
        H = Mm.jacobian(0.0, x, None, model)
        worst = max(worst, max_relative_error(H, central_difference(lambda z: Mm.h(0.0, z, None, model), x)))
    assert worst < 1e-6


CALIBRATED = ("ax_bias", "ay_bias", "az_bias", "pdot_bias", "qdot_bias", "rdot_bias", "V_bias", "V_scale",
              "phi_bias", "theta_bias")


def test_further_calibrations_enter_as_scale_and_bias_with_their_jacobian():
    """With further calibrations in the layout, a channel reads (1 + scale) y + bias of its uncalibrated value
    (checked against h with the calibrations zero), and H still equals the central differences."""
    ac = builtin_aircraft().replace(filter={"calibrations": list(CALIBRATED)})
    S = ac.layout
    assert S.sensor_cal == CALIBRATED and S.n == 38 + len(CALIBRATED)
    model = Mm.measurement_model(ac, ALL_2_32 + ["phi", "theta", "psi"])
    rng = np.random.default_rng(5)
    x = random_state(model.layout, rng)
    x[S.SENSOR_CAL] = rng.normal(0.0, 0.05, len(CALIBRATED))
    bare = x.copy()
    bare[S.SENSOR_CAL] = 0.0
    y, y0 = Mm.h(0.0, x, None, model), Mm.h(0.0, bare, None, model)
    ch = model.channels
    for c in ("ax", "ay", "az", "pdot", "qdot", "rdot", "phi", "theta"):
        assert y[ch.index(c)] == pytest.approx(y0[ch.index(c)] + x[S.index(f"{c}_bias")], rel=1e-12, abs=1e-12)
    assert y[ch.index("V")] == pytest.approx((1 + x[S.index("V_scale")]) * y0[ch.index("V")] + x[S.index("V_bias")])
    for c in ("p", "q", "r", "alpha_r", "h", "psi"):
        assert y[ch.index(c)] == y0[ch.index(c)]
    states = [x] + [random_state(model.layout, rng) for _ in range(30)]
    for z in states[1:]:
        z[S.SENSOR_CAL] = rng.normal(0.0, 0.05, len(CALIBRATED))
    worst = worst_jacobian_error(lambda z: Mm.h(0.0, z, None, model), lambda z: Mm.jacobian(0.0, z, None, model), states)
    assert worst < 1e-6
