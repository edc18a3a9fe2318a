"""The JSBSim campaign (benchmarks/jsbsim_campaign.py): its logs, its sensors and its truth, checked against JSBSim.

A two-maneuver short campaign (the cross-controlled aileron/rudder pumping and the dynamic stall, 10 s
each) is flown twice: as logged (noise, biases, presampling filter, quantisation) and clean (none of
them, plus vanes at the centre of mass).  The clean sensor outputs are recomputed here, component by
component, from the JSBSim properties the campaign recorded; the truth is checked against JSBSim's own
function values and XML; the control signs against the moments JSBSim computes.
"""
import json
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

jsbsim = pytest.importorskip("jsbsim", reason="the JSBSim campaign needs the jsbsim package (pip install jsbsim, a test extra)")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import jsbsim_campaign as jc  # noqa: E402

from ebm.io import load_aircraft, read_table  # noqa: E402
from ebm.io.formats import read_log  # noqa: E402
from ebm.maneuver import REQUIRED_CHANNELS  # noqa: E402

FT = 0.3048
IN = 0.0254
LBF = 4.4482216152605
SLUG = LBF / FT
SECONDS = 10.0
PICKED = ("08-aileron-rudder-pumping", "14-stall-dynamic")
CLEAN = jc.SensorSettings(
    noise_scale=0.0, gyro_bias_sigma=0.0, vane_bias_sigma=0.0, presample_cutoff_hz=None, quantization_bits=None,
    vanes=(jc.VaneSpec("alpha_r", "alpha", (1.0, 6.5, -0.7)), jc.VaneSpec("alpha_cg", "alpha", (0.0, 0.0, 0.0)),
           jc.VaneSpec("beta_r", "beta", (1.0, 6.5, -0.7)), jc.VaneSpec("beta_cg", "beta", (0.0, 0.0, 0.0))))


@pytest.fixture(scope="module")
def aircraft():
    return jc.JSBSimAircraft()


@pytest.fixture(scope="module")
def plans(aircraft):
    return [jc.shortened(p, SECONDS) for p in jc.campaign_plans(0, aircraft.stall_speed()) if p.name in PICKED]


@pytest.fixture(scope="module")
def logged(plans):
    return jc.fly_campaign(seed=0, plans=plans, keep_record=True)


@pytest.fixture(scope="module")
def clean(plans):
    return jc.fly_campaign(seed=0, plans=plans, sensors=CLEAN, keep_record=True)


def _cross(w, r):
    """w x r written out, w (n, 3), r (3,) or (n, 3)."""
    r = np.broadcast_to(r, w.shape)
    return np.stack([w[:, 1] * r[:, 2] - w[:, 2] * r[:, 1], w[:, 2] * r[:, 0] - w[:, 0] * r[:, 2],
                     w[:, 0] * r[:, 1] - w[:, 1] * r[:, 0]], axis=1)


def _col(rec, *names):
    return np.stack([rec[n] for n in names], axis=1)


def test_campaign_writes_maneuver_logs_that_read_back(logged, tmp_path):
    jc.write_campaign(tmp_path, logged)
    with pytest.raises(FileExistsError):
        jc.write_campaign(tmp_path, logged)
    assert load_aircraft(tmp_path / "aircraft.json") == logged.aircraft
    summary = json.loads((tmp_path / "truth.json").read_text())
    assert summary["jsbsim"]["version"] == jsbsim.__version__ and summary["seed"] == 0
    assert [m["name"] for m in summary["maneuvers"]] == list(PICKED)
    for m in logged.maneuvers:
        back = read_log(tmp_path / "logs" / f"{m.name}.csv")
        assert back.name == m.name and back.metadata["trim_seconds"] == "2"
        assert all(c in back for c in REQUIRED_CHANNELS)
        assert back.n == int(SECONDS * 20) + 1
        np.testing.assert_allclose(back.t, np.arange(back.n) / 20.0, atol=1e-12)
        for ch in m.log.channels:
            np.testing.assert_array_equal(back[ch], m.log[ch])
        truth, units = read_table(tmp_path / "truth" / f"{m.name}.csv")
        np.testing.assert_array_equal(truth["Cm"], m.truth["Cm"])
        assert units["alpha"] == "rad" and units["qbar"] == "Pa"
        # the 2 s trim segment is quiet: rates within a few gyro sigmas of their mean
        quiet = back.t < 2.0
        assert np.std(back["q"][quiet]) < 3 * logged.sensors.gyro_sigma


def test_accelerometer_formula_is_jsbsims_a_pilot_one_frame_late(clean, aircraft):
    """a-pilot at the EYEPOINT = f + omega_dot x r + omega x (omega x r) with the force and angular acceleration of
    the previous frame and the rates of this one; the logged accelerometers use this frame's (at r_a)."""
    for m in clean.maneuvers:
        rec = m.record
        cg, eye = aircraft.cg_in, aircraft.eye_in
        r_eye = np.array([-(eye[0] - cg[0]), eye[1] - cg[1], -(eye[2] - cg[2])]) * IN / FT  # [ft], body axes
        f = _col(rec, "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs") / rec["inertia/mass-slugs"][:, None]
        w = _col(rec, "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec")
        wd = _col(rec, "accelerations/pidot-rad_sec2", "accelerations/qidot-rad_sec2", "accelerations/ridot-rad_sec2")
        a_pilot = _col(rec, "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2", "accelerations/a-pilot-z-ft_sec2")
        late = f[:-1] + _cross(wd[:-1], r_eye) + _cross(w[1:], _cross(w[1:], r_eye))
        np.testing.assert_allclose(late, a_pilot[1:], rtol=0, atol=1e-9)
        now = f + _cross(wd, r_eye) + _cross(w, _cross(w, r_eye))
        assert np.max(np.abs(now[1:] - a_pilot[1:])) > 1e-3  # the lag is real: the campaign does not use a-pilot
        r_a = np.array(clean.sensors.accelerometer_position)
        acc = (f * FT + _cross(wd, r_a) + _cross(w, _cross(w, r_a)))[m.frames]
        for k, ch in enumerate(("ax", "ay", "az")):
            np.testing.assert_allclose(m.log[ch], acc[:, k], rtol=0, atol=1e-12)


def test_air_data_and_gyros_from_jsbsims_properties(clean):
    for m in clean.maneuvers:
        rec = {k: v[m.frames] for k, v in m.record.items()}
        alpha, beta = rec["aero/alpha-rad"], rec["aero/beta-rad"]
        np.testing.assert_allclose(m.log["alpha_cg"], alpha, rtol=0, atol=1e-12)
        # a vane measures atan2(v, u): tan of it is tan(beta) / cos(alpha) for beta = asin(v / V)
        np.testing.assert_allclose(np.tan(m.log["beta_cg"]), np.tan(beta) / np.cos(alpha), rtol=1e-10, atol=1e-13)
        v = _col(rec, "velocities/u-aero-fps", "velocities/v-aero-fps", "velocities/w-aero-fps") * FT
        w = _col(rec, "velocities/p-aero-rad_sec", "velocities/q-aero-rad_sec", "velocities/r-aero-rad_sec")
        wing = np.array([1.0, 6.5, -0.7])
        local = v + _cross(w, wing)
        np.testing.assert_allclose(m.log["alpha_r"], np.arctan2(local[:, 2], local[:, 0]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(m.log["beta_r"], np.arctan2(local[:, 1], local[:, 0]), rtol=0, atol=1e-12)
        probe = v + _cross(w, np.array(clean.sensors.airspeed_position))
        np.testing.assert_allclose(m.log["V"], np.sqrt((probe**2).sum(axis=1)), rtol=1e-12)
        assert np.max(np.abs(m.log["V"] - rec["velocities/vt-fps"] * FT)) > 1e-3  # the probe is off the centre of mass
        for c in "pqr":
            np.testing.assert_allclose(m.log[c], rec[f"velocities/{c}i-rad_sec"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(m.log["h"], rec["atmosphere/pressure-altitude"] * FT, rtol=1e-12)
        np.testing.assert_allclose(m.log["de"], rec["fcs/elevator-pos-rad"], atol=1e-12)
        np.testing.assert_allclose(m.log["da"], rec["fcs/right-aileron-pos-rad"], atol=1e-12)
        np.testing.assert_allclose(m.log["dr"], rec["fcs/rudder-pos-rad"], atol=1e-12)
        np.testing.assert_allclose(m.log["theta"], rec["attitude/theta-rad"], atol=1e-9)
        dpsi = np.angle(np.exp(1j * (m.log["psi"] - rec["attitude/psi-rad"])))
        assert np.max(np.abs(dpsi)) < 1e-9


def test_noise_and_biases_are_what_the_settings_say(logged, aircraft):
    """Logged minus the noise-free filtered signal (the maneuver's own calibration applied): the biases are the drawn
    ones and the scatter is the sigma with the quantisation step."""
    from ebm.flighttest.sensors import presample_filter

    s = logged.sensors
    for m in logged.maneuvers:
        sig = jc.sensor_signals(m.record, s, aircraft, m.calibration)
        for ch, sigma in (("az", s.accelerometer_sigma), ("q", s.gyro_sigma), ("V", s.airspeed_sigma),
                          ("alpha_r", s.vane_sigma), ("beta_r", s.vane_sigma), ("h", s.altimeter_sigma), ("de", s.control_sigma)):
            ref = presample_filter(m.record["t"], sig[ch], s.presample_cutoff_hz)[m.frames]
            e = m.log[ch] - ref
            assert np.std(e) == pytest.approx(m.noise_sigma[ch], rel=0.2), ch
            assert abs(np.mean(e)) < 4 * m.noise_sigma[ch] / np.sqrt(e.size), ch
            assert m.noise_sigma[ch] >= sigma
        assert 0 < abs(m.calibration["b_q"]) < 5 * s.gyro_bias_sigma
        assert 0 < abs(m.calibration["alpha_r_bias"]) < 5 * s.vane_bias_sigma


def _xml(aircraft):
    return ET.parse(aircraft.xml_path).getroot()


def test_truth_coefficients_reproduce_the_per_sample_truth(logged, aircraft):
    """At the logged state, truth_coefficients gives JSBSim's coefficients of that frame: the moments and CL exactly,
    CD up to JSBSim's induced drag, which takes aero/cl-squared of the previous frame in flight."""
    k_cdi = next(float(f.find("product/value").text) for f in _xml(aircraft).iter("function")
                 if f.get("name") == "aero/coefficient/CDi")
    for m in logged.maneuvers:
        tr = m.truth
        pts = {k: tr[k] for k in (*jc.TRUTH_INPUTS, "alpha_dot_hat", "V", "h")}
        C = jc.truth_coefficients(pts)
        for c in ("Cl", "Cm", "Cn", "CL"):
            np.testing.assert_allclose(C[c], tr[c], rtol=0, atol=1e-9, err_msg=c)
        np.testing.assert_allclose(tr["CD"] - C["CD"], k_cdi * (tr["cl_squared"] - tr["CL"] ** 2), rtol=0, atol=1e-9)
        lag = np.abs(tr["CD"] - C["CD"])
        for c in ("CX", "CY", "CZ"):
            assert np.all(np.abs(C[c] - tr[c]) <= lag + 1e-9), c
        # without alpha_dot_hat exactly the alpha-dot function's part is missing, and it is the XML's Cmadot * alpha_dot_hat
        C0 = jc.truth_coefficients({**pts, "alpha_dot_hat": np.zeros_like(pts["alpha"])})
        np.testing.assert_allclose(tr["Cm"] - C0["Cm"], tr["Cm_alphadot_part"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr["Cm_alphadot_part"], -12.0 * tr["alpha_dot_hat"], rtol=1e-9, atol=1e-12)
    assert max(np.max(np.abs(m.truth["alpha_dot_hat"])) for m in logged.maneuvers) > 2e-3  # the stall pitches fast
    assert aircraft.alphadot_derivatives() == pytest.approx({"Cl": 0.0, "Cm": -12.0, "Cn": 0.0})


def test_moments_refer_to_aerorp_as_the_xml_writes_them(aircraft):
    """Cl, Cm, Cn about the Aircraft file's aero_reference are the XML's ROLL, PITCH, YAW functions over qbar S b (c):
    JSBSim's moments about the centre of mass transferred to AERORP."""
    axes = {a.get("name"): [f.get("name") for f in a.iter("function")] for a in _xml(aircraft).iter("axis")}
    rng = np.random.default_rng(3)
    n = 20
    pts = {"alpha": rng.uniform(-0.05, 0.4, n), "beta": rng.uniform(-0.15, 0.15, n), "p_hat": rng.uniform(-0.05, 0.05, n),
           "q_hat": rng.uniform(-0.02, 0.02, n), "r_hat": rng.uniform(-0.05, 0.05, n), "de": rng.uniform(-0.25, 0.25, n),
           "da": rng.uniform(-0.3, 0.3, n), "dr": rng.uniform(-0.3, 0.3, n)}
    C = jc.truth_coefficients(pts)
    fdm = aircraft.fdm
    for i in range(n):
        one = {k: v[i:i + 1] for k, v in pts.items()}
        aircraft.coefficients(one)  # leaves JSBSim at the point
        qS = fdm["aero/qbar-psf"] * fdm["metrics/Sw-sqft"]
        b, c = fdm["metrics/bw-ft"], fdm["metrics/cbarw-ft"]
        expect = {"Cl": sum(fdm[f] for f in axes["ROLL"]) / (qS * b),
                  "Cm": sum(fdm[f] for f in axes["PITCH"] if f != "aero/coefficient/Cmadot") / (qS * c),
                  "Cn": sum(fdm[f] for f in axes["YAW"]) / (qS * b)}
        for k, v in expect.items():
            assert C[k][i] == pytest.approx(v, abs=1e-12), k
        lift = fdm["aero/coefficient/CLalpha"] + fdm["aero/coefficient/CLde"]  # speedbrake retracted
        assert C["CL"][i] == pytest.approx(lift / qS, abs=1e-12)
    # and the reference itself: AERORP from the cg in body axes (x forward, z down)
    cg, rp = aircraft.cg_in, aircraft.rp_in
    np.testing.assert_allclose(aircraft.aero_reference, [-(rp[0] - cg[0]) * IN, (rp[1] - cg[1]) * IN, -(rp[2] - cg[2]) * IN])


def test_control_signs_in_jsbsims_own_moments(aircraft):
    """+de (trailing edge down) pitches the nose down, +da (right aileron down) rolls left, +dr (trailing edge left)
    yaws the nose left: in the moments JSBSim itself reports about the centre of mass."""
    fdm = aircraft.fdm

    def moments(de=0.0, da=0.0, dr=0.0):
        aircraft.set_point(0.05, 0.0, 25.0, 2000.0)
        aircraft.set_controls(de, da, dr)
        fdm.run_ic()
        return {k: fdm[f"moments/{k}-aero-lbsft"] for k in "lmn"} | {"lift": -fdm["forces/fbz-aero-lbs"],
                                                                  "right": fdm["fcs/right-aileron-pos-rad"],
                                                                  "left": fdm["fcs/left-aileron-pos-rad"]}

    zero, de, da, dr = moments(), moments(de=0.05), moments(da=0.05), moments(dr=0.05)
    assert de["m"] < zero["m"] - 1.0 and de["lift"] > zero["lift"]
    assert da["l"] < zero["l"] - 1.0 and da["right"] == pytest.approx(0.05) and da["left"] == pytest.approx(-0.05)
    assert dr["n"] < zero["n"] - 1.0
    assert aircraft.control_range("de") == pytest.approx((-0.3, 0.3))
    assert aircraft.control_range("da") == pytest.approx((-0.35, 0.35))
    # a surface position set directly is overwritten by the FCS: the campaign drives the commands
    fdm["fcs/elevator-pos-rad"] = 0.1
    fdm.run_ic()
    assert fdm["fcs/elevator-pos-rad"] == pytest.approx(0.0, abs=1e-12)


def test_mass_properties_from_the_xml_with_the_occupants_where_it_puts_them():
    """The as-installed loading: mass, centre of mass and inertia built up here from the XML's empty weight, inertia and
    point masses (parallel-axis theorem, body axes) agree with the Aircraft file, Ixz = int(x z dm) included."""
    ac = jc.JSBSimAircraft(loading="as-installed")
    root = _xml(ac)
    mb = root.find("mass_balance")
    num = lambda e, tag: float(e.find(tag).text)  # noqa: E731
    loc = lambda e: np.array([num(e.find("location"), a) for a in "xyz"])  # noqa: E731
    masses = [(num(mb, "emptywt") / 32.174049, loc(mb))] + [(num(p, "weight") / 32.174049, loc(p)) for p in mb.iter("pointmass")]
    m = sum(w for w, _ in masses)
    cg = sum(w * r for w, r in masses) / m
    J = np.diag([num(mb, "ixx"), num(mb, "iyy"), num(mb, "izz")])
    for w, r in masses:
        d = (r - cg) * np.array([-1.0, 1.0, -1.0]) / 12.0  # body axes [ft]
        J = J + w * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    file = jc.aircraft_file(ac, jc.SensorSettings())
    assert file.mass == pytest.approx(m * SLUG, rel=1e-9)
    np.testing.assert_allclose(ac.cg_in, cg, atol=1e-9)
    I = file.inertia
    np.testing.assert_allclose([I.Ixx, I.Iyy, I.Izz], np.diag(J) * SLUG * FT**2, rtol=1e-9)
    assert I.Ixz == pytest.approx(-J[0, 2] * SLUG * FT**2, rel=1e-9)  # J13 = -int(x z dm)
    assert I.Ixz < -20.0  # the occupants sit ahead of and above the centre of mass: x > 0, z < 0
    np.testing.assert_allclose(file.aero_reference, [-(103.2 - cg[0]) * IN, 0.0, -(0.0 - cg[2]) * IN], atol=1e-12)
    with pytest.raises(jc.CampaignError, match="no wings-level glide"):
        jc.trim_glide(ac, 1.3 * ac.stall_speed(), 2000.0)  # the nose-heavy loading cannot trim near the stall


def test_an_aircraft_from_a_given_folder_changes_the_truth(tmp_path, aircraft):
    text = aircraft.xml_path.read_text()
    clb = "<value>-0.1000</value>"
    i = text.index('name="aero/coefficient/Clb"')
    j = text.index(clb, i)
    assert text.count(clb) == 1
    folder = tmp_path / "aircraft" / "sgs233"
    folder.mkdir(parents=True)
    (folder / "sgs233.xml").write_text(text[:j] + "<value>-0.2000</value>" + text[j + len(clb):])
    pts = {k: np.zeros(2) for k in jc.TRUTH_INPUTS}
    pts["alpha"] = np.full(2, 0.05)
    pts["beta"] = np.array([-0.01, 0.01])
    for root, want in ((None, -0.1), (tmp_path, -0.2)):
        Cl = jc.truth_coefficients(pts, root=root)["Cl"]
        assert (Cl[1] - Cl[0]) / 0.02 == pytest.approx(want, abs=1e-3)
    shutil.rmtree(folder)


def test_the_dynamic_stall_passes_the_lift_peak(logged):
    """The accelerated stall reaches the falling part of JSBSim's CL(alpha) table (peak at 0.21 rad) at n > 1."""
    m = next(m for m in logged.maneuvers if m.name == "14-stall-dynamic")
    tr = m.truth
    assert tr["alpha"].max() > 0.25
    past = tr["alpha"] > 0.23
    peak = np.interp(0.21, [0.0, 0.21], [0.25, 1.32]) + 0.2 * tr["de"][past]
    assert np.all(tr["CL"][past] < peak)
    assert np.max(-tr["CZ"] * tr["qbar"] * logged.aircraft.wing_area / (logged.aircraft.mass * 9.80665)) > 1.3
