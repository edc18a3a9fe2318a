"""The data compatibility check (ebm.compatibility) against truth it did not derive.

* The synthetic campaign (``default_campaign``, seed 0): the simulator draws gyro biases and vane scale
  factors and biases per maneuver (``SimulatedManeuver.calibration``) and leaves the accelerometers,
  the airspeed and the timing exact; every channel passed the same 6.5 Hz presampling filter (no
  relative delay) and 12-bit quantisation.
* Errors injected into those logs by hand, with known values.
* The book's own data compatibility check on the DLR ATTAS recordings (Jategaonkar, 2nd ed., test case
  22; numbers in its chapter04/umr_reg_attas.m), where the recordings are found.
"""
import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest

from ebm.aircraft import aircraft_from_dict
from ebm.compatibility import (
    CompatibilityConfig,
    CompatibilityError,
    FitStatus,
    _coloured_middle,
    _rk4_compiled,
    _rk4_reference,
    check_compatibility,
)
from ebm.maneuver import Maneuver

DEG = math.pi / 180.0
#: maneuvers fitted together: pumping, Dutch roll, two random and two stall maneuvers (the loop pitches
#: through the vertical, where the Euler kinematics are singular)
FIT = ("01-elevator-pumping", "02-dutch-roll", "04-random-1", "05-stall-1", "06-random-2", "07-stall-2")
#: what the simulator draws anew for every maneuver
PER_MANEUVER = ("gyro_bias", "vane_scale", "vane_bias")
CALIBRATION_KEY = {"p_bias": "b_p", "q_bias": "b_q", "r_bias": "b_r"}

#: errors injected into every log of FIT: (1 + s) a + b on the inputs, a delay on two outputs
INJECTED = {"ax_scale": 0.04, "ax_bias": 0.1, "az_scale": -0.03, "p_scale": 0.05, "q_bias": 0.5 * DEG,
            "alpha_r_time_shift": 0.1, "V_time_shift": 0.2, "V_bias": 1.0}
#: absolute tolerances of their recovery (SI): three to five of the standard errors the fit reports
INJECTED_TOLERANCE = {"ax_scale": 0.02, "ax_bias": 0.03, "az_scale": 0.01, "p_scale": 0.01, "q_bias": 0.05 * DEG,
                      "alpha_r_time_shift": 0.01, "V_time_shift": 0.02, "V_bias": 0.3}


def _delayed(t, z, tau):
    """``z`` delayed by ``tau`` [s]: z(t - tau), NaN before the log starts."""
    return np.interp(t - tau, t, z, left=np.nan)


def _corrupt(log: Maneuver) -> Maneuver:
    ch = dict(log.channels)
    t = log.t
    ch["ax"] = (1.0 + INJECTED["ax_scale"]) * ch["ax"] + INJECTED["ax_bias"]
    ch["az"] = (1.0 + INJECTED["az_scale"]) * ch["az"]
    ch["p"] = (1.0 + INJECTED["p_scale"]) * ch["p"]
    ch["q"] = ch["q"] + INJECTED["q_bias"]
    ch["alpha_r"] = _delayed(t, ch["alpha_r"], INJECTED["alpha_r_time_shift"])
    ch["V"] = _delayed(t, ch["V"], INJECTED["V_time_shift"]) + INJECTED["V_bias"]
    return dataclasses.replace(log, channels=ch)


@pytest.fixture(scope="module")
def maneuvers(default_campaign):
    by_name = {m.name: m for m in default_campaign.maneuvers}
    return [by_name[n] for n in FIT]


@pytest.fixture(scope="module")
def fit(default_campaign, maneuvers):
    config = CompatibilityConfig(per_maneuver=PER_MANEUVER)
    return check_compatibility([m.log for m in maneuvers], default_campaign.aircraft, config)


@pytest.fixture(scope="module")
def corrupted_fit(default_campaign, maneuvers):
    config = CompatibilityConfig(per_maneuver=PER_MANEUVER)
    logs = [_corrupt(m.log) for m in maneuvers]
    return logs, check_compatibility(logs, default_campaign.aircraft, config)


# ---------------------------------------------------------------------------
# exact cross-checks of the numerical parts


def test_compiled_integrator_equals_reference():
    rng = np.random.default_rng(3)
    R, N = 4, 120
    x0 = np.array([30.0, 0.5, 2.0, 0.1, 0.05, 1.0, 2000.0]) + rng.normal(0.0, 0.1, (R, 7))
    a = rng.normal(0.0, 1.0, (R, 2 * N - 1, 3))
    a[..., 2] -= 9.8
    w = rng.normal(0.0, 0.1, (R, 2 * N - 1, 3))
    h = np.full((R, N - 1), 0.05)
    h[1, 80:] = 0.0  # a shorter maneuver: padded steps hold the state
    wd = rng.normal(0.0, 1.0, R)
    X = _rk4_compiled(x0, a, w, h, 9.8, wd)
    np.testing.assert_allclose(X, _rk4_reference(x0, a, w, h, 9.8, wd), rtol=0, atol=1e-9)
    assert np.all(X[1, 81:] == X[1, 80])


def test_coloured_residual_sandwich_equals_its_double_sum():
    """sum_i sum_j G_i^T R_vv(i - j) G_j with the biased sample correlations, computed directly."""
    rng = np.random.default_rng(4)
    n, ny, n_p = 40, 3, 2
    E = rng.normal(size=(n, ny))
    G = rng.normal(size=(n, ny, n_p))

    def R_vv(k):
        return sum(np.outer(E[l], E[l + k]) for l in range(n - k)) / n if k >= 0 else R_vv(-k).T

    direct = sum(G[i].T @ R_vv(j - i) @ G[j] for i in range(n) for j in range(n))
    np.testing.assert_allclose(_coloured_middle(E, G), direct, rtol=1e-10, atol=1e-10)


def test_noise_free_kinematics_reproduce_the_drawn_calibration():
    """Without noise, quantisation and presampling filter the model is the simulator's kinematics:
    the drawn gyro biases and vane calibrations come back to rounding of the 20 Hz integration."""
    from ebm.flighttest import SensorModel, simulate_campaign

    camp = simulate_campaign(n_maneuvers=1, seed=5, sensors=SensorModel(
        noise_scale=0.0, quantization_bits=None, presample_cutoff_hz=None))
    m = camp.maneuvers[0]
    res = check_compatibility(m.log, camp.aircraft, CompatibilityConfig(
        estimate=("gyro_bias", "vane_bias", "vane_scale", "airspeed_bias")))
    assert res.success, res.message
    for q, key in CALIBRATION_KEY.items():
        assert res.value(q) == pytest.approx(m.calibration[key], abs=2e-6)  # 1e-4 deg/s
    for v in ("alpha_r", "alpha_l"):
        assert res.value(f"{v}_bias") == pytest.approx(m.calibration[f"{v}_bias"], abs=2e-4)
        assert res.value(f"{v}_scale") == pytest.approx(m.calibration[f"{v}_scale"], abs=2e-3)
    assert abs(res.value("V_bias")) < 0.01  # 1 % of a plausible bias: V_bias trades with u0 against integration error
    assert res.rms["V"] < 2e-3 and res.rms["theta"] < 2e-4


# ---------------------------------------------------------------------------
# 1. the logs as simulated


def test_simulated_logs_give_the_drawn_calibration(fit, maneuvers):
    assert fit.status is FitStatus.CONVERGED, fit.message
    z = []
    for m in maneuvers:
        for q, key in CALIBRATION_KEY.items():
            p = fit.parameter(q, m.name)
            assert p.separable, (p.name, p.reason)
            assert p.standard_error < 0.02 * DEG, p.name  # resolved: 1/5 of the simulator's spread of 0.1 deg/s
            assert abs(p.value - m.calibration[key]) < 3.0 * p.standard_error, (p.name, p.value, m.calibration[key])
            z.append((p.value - m.calibration[key]) / p.standard_error)
        for v in ("alpha_r", "alpha_l", "beta_r"):
            for kind in ("bias", "scale"):
                p = fit.parameter(f"{v}_{kind}", m.name)
                truth = m.calibration[f"{v}_{kind}"]
                if not p.separable:
                    continue
                assert abs(p.value - truth) < 3.0 * p.standard_error, (p.name, p.value, truth, p.standard_error)
                z.append((p.value - truth) / p.standard_error)
    # only the sideslip vane of the purely longitudinal maneuver is not resolved
    flagged = sorted(p.name for p in fit.parameters.values() if p.estimated and p.maneuver and not p.separable
                     and not p.quantity.endswith("0"))
    assert flagged == ["01-elevator-pumping.beta_r_bias", "01-elevator-pumping.beta_r_scale"]
    # the standard errors are the errors' size: neither optimistic nor inflated
    assert 0.5 < np.mean(np.square(z)) < 1.6, np.mean(np.square(z))


def test_simulated_logs_have_exact_accelerometers_airspeed_and_timing(fit):
    names = ["ax_bias", "ay_bias", "az_bias", "ax_scale", "az_scale", "p_scale", "q_scale", "r_scale", "V_bias",
             "V_time_shift", "alpha_r_time_shift", "alpha_l_time_shift", "beta_r_time_shift", "h_time_shift"]
    for name in names:
        p = fit.parameter(name)
        assert p.separable, (name, p.reason)
        assert abs(p.value) < 3.0 * p.standard_error, (name, p.value, p.standard_error)
    assert fit.parameter("V_time_shift").standard_error < 0.01
    assert fit.parameter("alpha_r_time_shift").standard_error < 0.01
    # noise the fit leaves: the sensors' own (the aircraft file's sigmas with the 12-bit steps)
    assert fit.rms["V"] == pytest.approx(0.1524, rel=0.1)
    assert fit.rms["theta"] == pytest.approx(0.2 * DEG, rel=0.15)


# ---------------------------------------------------------------------------
# 2. injected errors


def test_injected_errors_are_recovered(corrupted_fit, maneuvers):
    _, res = corrupted_fit
    assert res.status is FitStatus.CONVERGED, res.message
    for name, injected in INJECTED.items():
        if name == "q_bias":  # estimated per maneuver: the injected bias on top of the drawn one
            for m in maneuvers:
                p = res.parameter(name, m.name)
                truth = m.calibration["b_q"] + injected
                assert abs(p.value - truth) < min(3.0 * p.standard_error, INJECTED_TOLERANCE[name]), (p.name, p.value)
                assert p.separable
            continue
        p = res.parameter(name)
        assert p.separable, (name, p.reason)
        assert abs(p.value - injected) < 3.0 * p.standard_error, (name, p.value, p.standard_error)
        assert abs(p.value - injected) < INJECTED_TOLERANCE[name], (name, p.value)
    # a scale factor turns a drawn gyro bias b into (1 + s) b
    for m in maneuvers:
        p = res.parameter("p_bias", m.name)
        assert abs(p.value - 1.05 * m.calibration["b_p"]) < 3.0 * p.standard_error
    # an accelerometer reading about -g: scale and bias correlate, both resolved, both separable
    az_scale = res.parameter("az_scale")
    assert any(n == "az_bias" and abs(c) > 0.95 for n, c in az_scale.correlated)
    assert res.parameter("az_bias").separable


def _without_drawn_calibration(log: Maneuver, calibration) -> dict:
    """The log's channels with the simulator's drawn gyro biases and vane calibrations removed (the truth)."""
    ch = dict(log.channels)
    for c in "pqr":
        ch[c] = ch[c] - calibration[f"b_{c}"]
    for v in ("alpha_r", "alpha_l", "beta_r"):
        ch[v] = (ch[v] - calibration[f"{v}_bias"]) / (1.0 + calibration[f"{v}_scale"])
    return ch


def test_corrected_log_has_the_errors_removed(corrupted_fit, maneuvers):
    logs, res = corrupted_fit
    for m, bad in zip(maneuvers, logs):
        fixed = res.corrected(bad)
        truth = _without_drawn_calibration(m.log, m.calibration)
        for c in ("ax", "ay", "az", "p", "q", "r", "V", "alpha_r", "alpha_l", "beta_r", "h"):
            both = np.isfinite(fixed[c]) & np.isfinite(truth[c])
            assert both.mean() > 0.95, c
            rms = float(np.sqrt(np.mean((fixed[c][both] - truth[c][both]) ** 2)))
            # what the corrections' standard errors allow: bias, scale times the signal, shift times its rate
            y = truth[c][both]
            allowed = 0.0
            for kind, size in (("bias", 1.0), ("scale", np.sqrt(np.mean(y**2))),
                               ("time_shift", np.sqrt(np.mean(np.gradient(y, m.log.t[both]) ** 2)))):
                try:
                    p = res.parameter(f"{c}_{kind}", m.name)
                except KeyError:
                    continue
                allowed += (p.standard_error * size) ** 2
            assert rms < 3.0 * np.sqrt(allowed), (m.name, c, rms, np.sqrt(allowed))
        for c in ("phi", "theta", "psi", "de", "pdot"):  # the attitude is the reference; others untouched
            np.testing.assert_array_equal(fixed[c], bad[c])
        assert fixed.units == bad.units
        assert "ebm.compatibility applied" in fixed.metadata["compatibility"]
        assert "ax_scale=" in fixed.metadata["compatibility"]
        # the injected errors were large against what is left
        assert np.sqrt(np.nanmean((bad["V"] - m.log["V"]) ** 2)) > 0.9


def test_corrected_applies_only_what_it_is_asked(corrupted_fit, maneuvers):
    logs, res = corrupted_fit
    only = res.corrected(logs[2], apply=("accelerometer_scale", "accelerometer_bias"))
    np.testing.assert_array_equal(only["V"], logs[2]["V"])
    np.testing.assert_array_equal(only["p"], logs[2]["p"])
    ax = (logs[2]["ax"] - res.value("ax_bias")) / (1.0 + res.value("ax_scale"))
    np.testing.assert_allclose(only["ax"], ax)
    with pytest.raises(CompatibilityError, match="per maneuver"):
        res.corrected(dataclasses.replace(logs[2], name="another flight"))


# ---------------------------------------------------------------------------
# 3. what a maneuver does not excite


def test_unexcited_parameter_is_not_separable(default_campaign):
    m = next(m for m in default_campaign.maneuvers if m.name == "01-elevator-pumping")
    res = check_compatibility(m.log, default_campaign.aircraft)
    ay_scale = res.parameter("ay_scale")
    assert not ay_scale.separable
    assert "standard error" in ay_scale.reason
    assert ay_scale.standard_error > 0.5 * 0.05
    # an elevator input holds the acceleration nearly constant along x: scale and bias trade
    assert not res.parameter("ax_scale").separable
    # what the maneuver does excite stays separable
    for name in ("q_bias", "p_bias", "r_bias", "alpha_r_bias", "alpha_l_scale", "q_scale"):
        assert res.parameter(name).separable, (name, res.parameter(name).reason)
    fixed = res.corrected(m.log)
    np.testing.assert_allclose(fixed["ay"], m.log["ay"] - res.value("ay_bias"))  # the scale not separable: not applied
    assert "ay_scale" in fixed.metadata["compatibility"].split("not applied:")[1]


# ---------------------------------------------------------------------------
# 4. bad input


def test_missing_input_channel_is_refused(default_campaign):
    log = default_campaign.maneuvers[0].log
    ch = {k: v for k, v in log.channels.items() if k != "ay"}
    bad = dataclasses.replace(log, channels=ch, units={k: log.units[k] for k in ch})
    with pytest.raises(CompatibilityError, match=r"01-elevator-pumping: no channel 'ay'"):
        check_compatibility(bad, default_campaign.aircraft)


def test_nan_input_is_refused_with_maneuver_channel_and_time(default_campaign):
    log = default_campaign.maneuvers[1].log
    q = log["q"].copy()
    q[100:103] = np.nan
    bad = dataclasses.replace(log, channels={**log.channels, "q": q})
    with pytest.raises(CompatibilityError, match=r"02-dutch-roll: input channel 'q' has 3 NaN samples.*t = 5\.000 s"):
        check_compatibility([default_campaign.maneuvers[0].log, bad], default_campaign.aircraft)


def test_nan_outputs_and_gaps_are_skipped(default_campaign):
    m = default_campaign.maneuvers[3]
    log = m.log
    V = log["V"].copy()
    V[50:90] = np.nan
    keep = np.r_[0:200, 230:log.n]  # a 1.5 s gap in the recording
    gappy = Maneuver(name=log.name, t=log.t[keep], channels={k: (V if k == "V" else v)[keep] for k, v in log.channels.items()},
                     units=log.units)
    res = check_compatibility(gappy, default_campaign.aircraft, CompatibilityConfig(estimate=("gyro_bias", "vane_bias")))
    assert res.success
    fitted = res.fits[0]
    assert not fitted.used[50:90, fitted.channels.index("V")].any()
    assert np.isfinite(res.rms["V"]) and res.rms["V"] < 0.3
    for q, key in CALIBRATION_KEY.items():
        p = res.parameter(q)
        assert abs(p.value - m.calibration[key]) < 3.0 * p.standard_error


def test_undeclared_vane_and_unknown_names_are_refused(default_campaign):
    log = default_campaign.maneuvers[0].log
    extra = dataclasses.replace(log, channels={**log.channels, "alpha_nose": log["alpha_r"]},
                                units={**log.units, "alpha_nose": "rad"})
    with pytest.raises(CompatibilityError, match="'alpha_nose' is a vane the aircraft file"):
        check_compatibility(extra, default_campaign.aircraft)
    with pytest.raises(CompatibilityError, match="unknown parameter or group 'gyro_biases'"):
        CompatibilityConfig(estimate=("gyro_biases",))
    with pytest.raises(CompatibilityError, match="per_maneuver names 'vane_scale'"):
        CompatibilityConfig(estimate=("gyro_bias",), per_maneuver=("vane_scale",))
    with pytest.raises(CompatibilityError, match="max_time_shift"):
        CompatibilityConfig(max_time_shift=0.0)


def test_vertical_attitude_is_refused(default_campaign):
    loop = next(m for m in default_campaign.maneuvers if m.name == "16-loop")
    with pytest.raises(CompatibilityError, match="16-loop: pitch reaches"):
        check_compatibility(loop.log, default_campaign.aircraft)


# ---------------------------------------------------------------------------
# real data: the DLR ATTAS recordings of Jategaonkar's book


#: the book's flt_data folder: $EBM_ATTAS_DATA, else data/attas/flt_data of this repository (git-ignored)
ATTAS_DIR = Path(os.environ.get("EBM_ATTAS_DATA", Path(__file__).resolve().parents[2] / "data" / "attas" / "flt_data"))
ATTAS_FILES = ("fAttasElv1", "fAttasAil1", "fAttasRud1")
#: the book's test case 22, second run (bias parameters and initial conditions), chapter04/umr_reg_attas.m
BOOK_BIASES = {"ax_bias": 6.76242e-3, "ay_bias": -1.50664e-3, "az_bias": 8.39892e-2,
               "p_bias": 1.02555e-3, "q_bias": 3.40891e-3, "r_bias": 9.96192e-4}
#: the book's geometry (chapter04 xdot_TC22_fpr.m / obs_TC22_fpr.m): accelerometer and nose boom [m] from the c.g.
ATTAS_AIRCRAFT = {
    "name": "DLR ATTAS (VFW 614)", "mass": 17631.0,
    "inertia": {"Ixx": 1.33367e5, "Iyy": 2.52687e5, "Izz": 3.59593e5, "Ixz": 1.14420e4},
    "wing_area": 64.0, "span": 21.5, "chord": 3.159,
    "sensors": {
        "accelerometer": {"position": [-1.010, 0.886, 0.103], "sigma": 0.05},
        "gyro": {"sigma": 0.001},
        "airspeed": {"position": [13.080, -0.010, -0.027], "sigma": 0.1},
        "vanes": {"alpha_boom": {"kind": "alpha", "position": [13.080, -0.010, -0.027], "sigma": 0.002},
                  "beta_boom": {"kind": "beta", "position": [13.080, -0.010, -0.027], "sigma": 0.002}},
        "altimeter": {"sigma": 1.0}, "attitude": {"sigma": 0.002},
    },
}


@pytest.fixture(scope="module")
def attas():
    missing = [n for n in ATTAS_FILES if not (ATTAS_DIR / f"{n}.mat").is_file()]
    if missing:
        pytest.skip(f"DLR ATTAS recordings {', '.join(m + '.mat' for m in missing)} not found in {ATTAS_DIR} "
                    f"(EBM_ATTAS_DATA names the folder flt_data/ of Jategaonkar's book codes; default "
                    f"data/attas/flt_data of this repository, git-ignored)")
    from scipy.io import loadmat

    logs = []
    for name in ATTAS_FILES:
        a = loadmat(ATTAS_DIR / f"{name}.mat")[name]  # N x 45, 25 Hz, columns of flt_data/README.txt

        def col(k, a=a):  # README numbering
            return a[:, k - 1]

        ch = {"ax": col(2), "ay": col(3), "az": col(4), "p": col(7) * DEG, "q": col(8) * DEG, "r": col(9) * DEG,
              "phi": col(10) * DEG, "theta": col(11) * DEG, "psi": col(12) * DEG,
              "alpha_boom": col(13) * DEG, "beta_boom": col(14) * DEG, "V": col(15), "h": col(16) * 0.3048,
              "de": col(22) * DEG, "da": 0.5 * (col(29) - col(28)) * DEG, "dr": col(30) * DEG}
        units = {k: {"ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2", "p": "rad/s", "q": "rad/s", "r": "rad/s",
                     "V": "m/s", "h": "m"}.get(k, "rad") for k in ch}
        # no pdot qdot rdot: the check differentiates the rates, as the book's ndiff_pqr does
        logs.append(Maneuver(name=name, t=col(1), channels=ch, units=units))
    return logs, aircraft_from_dict(ATTAS_AIRCRAFT)


def test_attas_reproduces_the_book(attas):
    logs, aircraft = attas
    config = CompatibilityConfig(estimate=("accelerometer_bias", "gyro_bias"), g=9.80)  # vanes 1, 0; no shifts
    res = check_compatibility(logs, aircraft, config)
    assert res.success, res.message
    for name, book in BOOK_BIASES.items():
        assert res.value(name) == pytest.approx(book, rel=0.10), name


def test_attas_full_configuration(attas):
    """The default configuration on the book's three maneuvers: reported, not held to values."""
    logs, aircraft = attas
    res = check_compatibility(logs, aircraft, CompatibilityConfig(g=9.80))
    print("\n" + res.summary())
    assert res.success, res.message
    assert all(np.isfinite(p.value) for p in res.parameters.values())
    assert res.rms["alpha_boom"] < 0.1 * DEG and res.rms["V"] < 0.2
