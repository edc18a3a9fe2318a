"""ebm export: the tables are the model, JSBSim flies the exported aircraft as ebm flies the model, the CLI.

The independent truth for the JSBSim file is JSBSim itself: it reads the XML,
computes forces, moments and accelerations with its own units, axes and
inertia conventions, and integrates its own equations of motion (round
rotating earth, WGS84 gravity, its own integrators).
"""
import json

import numpy as np
import pytest

from ebm import dynamics
from ebm.cli import main
from ebm.coefficients import COEFFICIENTS
from ebm.export import (ExportError, JUMP_HALF_WIDTH, RATES, aero_tables, control_property, jsbsim_aircraft_xml,
                        jsbsim_name, linear_ranges)
from ebm.frames import euler_from_quat, quat_from_euler
from ebm.io import load_model, read_table, write_json
from ebm.io.export import write_export
from ebm.model import AeroModel
from ebm.simulate import fly_model, trim_model
from ebm.units import FT, LBF

jsbsim = pytest.importorskip("jsbsim", reason="the JSBSim checks need the jsbsim package (pip install jsbsim)")

LBF_FT = LBF * FT  # [N m]


@pytest.fixture(scope="module")
def model(default_run):
    return default_run.model


@pytest.fixture(scope="module")
def aircraft(default_campaign):
    return default_campaign.aircraft


@pytest.fixture(scope="module")
def tables(model):
    return aero_tables(model)


@pytest.fixture(scope="module")
def jsbsim_root(tables, aircraft, tmp_path_factory):
    """The exported aircraft written as `ebm export --format jsbsim` writes it; (root_dir, name)."""
    root = tmp_path_factory.mktemp("jsbsim")
    name = jsbsim_name(aircraft.name)
    write_export(root, tables, "jsbsim", xml=jsbsim_aircraft_xml(tables, aircraft, name, "test"), name=name)
    return root, name


def _fdm(root, name, dt=1 / 120):
    fdm = jsbsim.FGFDMExec(str(root))
    fdm.set_debug_level(0)
    assert fdm.load_model(name), f"JSBSim did not load {root}/aircraft/{name}/{name}.xml"
    fdm.set_dt(dt)
    return fdm


def _set_ic(fdm, x, S, h, lat_deg=45.0):
    """JSBSim initial conditions from an ebm estimation-layout state (body velocities, rates, attitude)."""
    phi, theta, psi = (float(a) for a in euler_from_quat(x[S.QUAT]))
    fdm["ic/lat-geod-deg"], fdm["ic/long-gc-deg"], fdm["ic/terrain-elevation-ft"] = lat_deg, 0.0, 0.0
    fdm["ic/h-sl-ft"] = h / FT
    fdm["ic/u-fps"], fdm["ic/v-fps"], fdm["ic/w-fps"] = (float(v) / FT for v in x[S.VEL])
    fdm["ic/p-rad_sec"], fdm["ic/q-rad_sec"], fdm["ic/r-rad_sec"] = (float(v) for v in x[S.RATES])
    fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-true-rad"] = phi, theta, psi


def _random_points(rng, tables, n, alpha, beta):
    """Rates and controls drawn inside the linear range (and within +-0.05 of a rate, +-5 deg of a control)."""
    pts = {"alpha": alpha, "beta": beta}
    for v in tables.variables:
        lo, hi = tables.linear_range[v]
        cap = 0.05 if v in RATES else np.radians(5.0)
        pts[v] = rng.uniform(max(lo, -cap) * 0.9, min(hi, cap) * 0.9, n)
    return pts


# --- the tables --------------------------------------------------------------------------------------


def test_tables_are_the_model_at_the_breakpoints(model, tables):
    """At breakpoints, C_0 + sum dC/dv v equals model.evaluate to 1e-9 for rates and controls in the linear range."""
    rng = np.random.default_rng(1)
    n = 4000
    i = rng.integers(0, tables.alpha.size, n)
    j = rng.integers(0, tables.beta.size, n)
    pts = _random_points(rng, tables, n, tables.alpha[i], tables.beta[j])
    exact, tab = model.evaluate(pts), tables.evaluate(pts)
    for c in COEFFICIENTS:
        err = np.max(np.abs(exact[c] - tab[c]))
        assert err < 1e-9, f"{c}: tables depart from the model by {err:.3g} at breakpoints"
    # the grid spans the model's alpha range and a symmetric beta range, steps held by close pairs
    assert tables.alpha[0] == pytest.approx(model.grid.alpha_edges[0])
    assert tables.alpha[-1] == pytest.approx(model.grid.alpha_edges[-1])
    assert tables.beta[0] == pytest.approx(-tables.beta[-1]) and tables.beta[-1] == pytest.approx(model.grid.beta_edges[-1])
    assert np.all(np.diff(tables.alpha) > 0) and np.all(np.diff(tables.beta) > 0)
    assert np.any(np.isclose(np.diff(tables.beta), JUMP_HALF_WIDTH, rtol=1e-3)), "the step at zero sideslip is kept"


def test_tables_between_breakpoints_are_within_the_interpolation_error(model, tables):
    """Random (alpha, beta) inside the fitted subspaces: the departure is the bilinear interpolation error
    (what the tables report at cell midpoints), and small against the coefficients."""
    rng = np.random.default_rng(2)
    n = 20000
    pts = _random_points(rng, tables, n, rng.uniform(np.radians(-2), np.radians(20), n),
                         rng.uniform(np.radians(-8), np.radians(8), n))
    from ebm.export import _in_fitted_subspaces

    inside = _in_fitted_subspaces(model, pts["alpha"], pts["beta"])
    assert inside.mean() > 0.8
    sel = {k: v[inside] for k, v in pts.items()}
    base = {k: (v if k in ("alpha", "beta") else np.zeros_like(v)) for k, v in sel.items()}
    exact, tab = model.evaluate(sel), tables.evaluate(sel)
    exact0, tab0 = model.evaluate(base), tables.evaluate(base)
    for c in COEFFICIENTS:
        e0 = np.abs(exact0[c] - tab0[c])
        e = np.abs(exact[c] - tab[c])
        bound = tables.interpolation_error_fitted[c]
        assert np.max(e0) <= 1.5 * bound + 1e-12, f"{c}_0: {np.max(e0):.3g} beyond the reported {bound:.3g}"
        assert np.percentile(e, 99) < 5e-3 and np.median(e) < 5e-4, (
            f"{c}: between breakpoints median {np.median(e):.2g}, 99 % {np.percentile(e, 99):.2g}")


def test_linear_ranges_and_nonlinear_terms(model):
    """Every term's factor bounds contain the range; a product of two rates or controls is refused."""
    ranges = linear_ranges(model)
    assert set(ranges) == set(model.variables) - {"alpha", "beta"}
    for v, (lo, hi) in ranges.items():
        assert lo < 0 < hi, f"{v}: zero outside the linear range {lo, hi}: the derivatives would be wrong"
    d = model.to_dict()
    fit = next(f for f in d["fits"] if f["status"] == "fitted" and f["terms"])
    fit["terms"].append({"name": "de*q_hat", "factors": ["de", "q_hat"], "means": [0.0, 0.0], "ortho": [0.0, 0.0, 0.0],
                         "bounds": [[-1, 1], [-1, 1]], "value": 1.0, "se": 0.1, "partial_f": 100.0})
    with pytest.raises(ExportError, match=f"{fit['coefficient']} in subspace {fit['subspace']}: term 'de\\*q_hat'"):
        aero_tables(AeroModel.from_dict(d))


# --- JSBSim reads the file as ebm means it -----------------------------------------------------------


def test_jsbsim_forces_moments_and_accelerations_match_ebm(model, aircraft, tables, jsbsim_root):
    """At a breakpoint (alpha, beta) with rates and controls, JSBSim's aerodynamic forces [lbf], moments about
    the centre of mass [lbf ft] and angular accelerations equal ebm's: axis signs, units, AERORP transfer and
    the sign of Ixz (the wrong sign would change r_dot by a third here)."""
    S = aircraft.layout
    ia, ib = np.searchsorted(tables.alpha, np.radians(6.0)), np.searchsorted(tables.beta, np.radians(4.0))
    alpha, beta, V, h = tables.alpha[ia], tables.beta[ib], 32.0, 1500.0
    x = np.zeros(S.n)
    x[S.VEL] = V * np.cos(alpha) * np.cos(beta), V * np.sin(beta), V * np.sin(alpha) * np.cos(beta)
    x[S.RATES] = 0.25, -0.05, 0.15
    x[S.QUAT] = quat_from_euler(0.2, 0.05, 0.3)
    controls = {"de": np.radians(2.0), "da": np.radians(-3.0), "dr": np.radians(4.0)}
    fdm = _fdm(*jsbsim_root)
    _set_ic(fdm, x, S, h)
    for c, v in controls.items():
        fdm[control_property(c)] = v
    assert fdm.run_ic()
    assert fdm["aero/alpha-rad"] == pytest.approx(alpha, abs=1e-12)
    assert fdm["aero/beta-rad"] == pytest.approx(beta, abs=1e-12)
    qbar = fdm["aero/qbar-psf"] * LBF / FT**2
    b, c_ = aircraft.span, aircraft.chord
    pt = {"alpha": alpha, "beta": beta, "p_hat": x[S.IP] * b / (2 * V), "q_hat": x[S.IQ] * c_ / (2 * V),
          "r_hat": x[S.IR] * b / (2 * V), "alpha_dot_hat": fdm["aero/alphadot-rad_sec"] * c_ / (2 * V), **controls}
    C = model.evaluate({k: np.array([v]) for k, v in pt.items()})
    coeffs = np.array([C[k][0] for k in COEFFICIENTS])
    force = qbar * aircraft.wing_area * coeffs[:3]
    moment = qbar * aircraft.wing_area * np.array([b, c_, b]) * coeffs[3:] + np.cross(aircraft.aero_reference, force)
    jsb_force = np.array([fdm[f"forces/fb{a}-aero-lbs"] for a in "xyz"]) * LBF
    jsb_moment = np.array([fdm[f"moments/{a}-aero-lbsft"] for a in "lmn"]) * LBF_FT
    np.testing.assert_allclose(jsb_force, force, rtol=1e-6, atol=1e-6 * np.abs(force).max())
    np.testing.assert_allclose(jsb_moment, moment, rtol=1e-6, atol=1e-6 * np.abs(moment).max())

    def ebm_rates_dot(ac):
        xx = x.copy()
        xx[S.FM] = dynamics.specific_forces_moments(coeffs, qbar, ac)
        return dynamics.angular_acceleration(xx, dynamics.DynamicsParams.from_aircraft(ac, S))

    jsb = np.array([fdm[f"accelerations/{a}dot-rad_sec2"] for a in "pqr"])
    ours = ebm_rates_dot(aircraft)
    flipped = ebm_rates_dot(aircraft.replace(inertia=type(aircraft.inertia)(
        aircraft.inertia.Ixx, aircraft.inertia.Iyy, aircraft.inertia.Izz, -aircraft.inertia.Ixz)))
    # the earth's rotation adds ~1e-5 rad/s^2
    np.testing.assert_allclose(jsb, ours, rtol=1e-5, atol=2e-5)
    assert abs(jsb[2] - flipped[2]) > 20 * abs(jsb[2] - ours[2]), (jsb, ours, flipped)


def _doublet_and_pulses(t, de_trim):
    """Elevator doublet -+2 deg (1-3 s), aileron pulse 3 deg (4-5 s), rudder pulse 3 deg (6-7 s), 0.2 s ramps."""
    def pulse(t0, t1, amp, ramp=0.2):
        s = lambda z: 0.5 - 0.5 * np.cos(np.pi * np.clip(z, 0.0, 1.0))  # noqa: E731
        return amp * (s((t - t0) / ramp) - s((t - t1) / ramp))

    return {"de": de_trim + pulse(1.0, 2.0, np.radians(-2.0)) + pulse(2.0, 3.0, np.radians(2.0)),
            "da": pulse(4.0, 5.0, np.radians(3.0)), "dr": pulse(6.0, 7.0, np.radians(3.0))}


#: JSBSim's integrator settings: its defaults at 120 Hz, and third-order Adams-Bashforth at 480 Hz
JSBSIM_DEFAULT = {"dt": 1 / 120}
JSBSIM_FINE = {"dt": 1 / 480, "integrator": 4}  # FGPropagate's eAdamsBashforth3


def _fly_jsbsim(root, name, x0, S, h, t, controls, dt=1 / 120, integrator=None):
    """JSBSim from ebm's state, the controls (linear in t) set at the middle of every step; its alpha, beta
    [rad], p, q, r [rad/s] and V [m/s] at the step times."""
    fdm = _fdm(root, name, dt)
    if integrator is not None:
        for which in ("rate/rotational", "rate/translational", "position/rotational", "position/translational"):
            fdm[f"simulation/integrator/{which}"] = integrator
    _set_ic(fdm, x0, S, h)

    def set_controls(tt):
        for c, v in controls.items():
            fdm[control_property(c)] = float(np.interp(tt, t, v))

    set_controls(0.0)
    assert fdm.run_ic()
    rows = []
    while True:
        tt = fdm["simulation/sim-time-sec"]
        rows.append((tt, fdm["aero/alpha-rad"], fdm["aero/beta-rad"], fdm["velocities/p-rad_sec"],
                     fdm["velocities/q-rad_sec"], fdm["velocities/r-rad_sec"], fdm["velocities/vt-fps"] * FT))
        if tt >= t[-1] - 1e-9:
            break
        set_controls(tt + 0.5 * dt)
        fdm.run()
    return dict(zip(("t", "alpha", "beta", "p", "q", "r", "V"), np.array(rows).T))


def test_jsbsim_flies_the_exported_model_as_ebm_does(model, aircraft, default_campaign, jsbsim_root):
    """THE acceptance test: from the identified model's trim at the default campaign's first trim speed and
    altitude, an elevator doublet, an aileron pulse and a rudder pulse over 10 s; JSBSim (its own round
    rotating earth, gravity and integrators, at its default settings and finer) and ebm's 6-DOF (RK4 at
    100 Hz) agree: alpha within 0.5 deg (measured: about 0.06 deg at JSBSim's defaults, 0.01 deg finer)."""
    S = aircraft.layout
    first = default_campaign.maneuvers[0].trim
    trim = trim_model(model, aircraft, first.V, first.h)
    assert trim.residual < 1e-8
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    controls = _doublet_and_pulses(t, trim.controls["de"])
    xs, stopped, message = fly_model(model, aircraft, trim.x, t, controls, layout=S, substeps=1)
    assert stopped is None, message
    u, v, w = xs[:, S.VEL].T
    Ve = np.sqrt(u * u + v * v + w * w)
    ours = {"alpha": np.arctan2(w, u), "beta": np.arcsin(v / Ve), "p": xs[:, S.IP], "q": xs[:, S.IQ],
            "r": xs[:, S.IR], "V": Ve}
    deg = 180 / np.pi
    reports = []
    for label, settings in (("JSBSim defaults, 120 Hz", JSBSIM_DEFAULT), ("JSBSim AB3, 480 Hz", JSBSIM_FINE)):
        jsb = _fly_jsbsim(*jsbsim_root, trim.x, S, trim.h, t, controls, **settings)
        diff = {k: np.max(np.abs(np.interp(jsb["t"], t, ours[k]) - jsb[k])) for k in ours}
        span = {k: np.ptp(jsb[k]) for k in ours}
        reports.append(
            f"{label}: max |JSBSim - ebm| over 10 s: alpha {diff['alpha'] * deg:.3f} deg (range {span['alpha'] * deg:.1f}), "
            f"beta {diff['beta'] * deg:.3f} deg (range {span['beta'] * deg:.1f}), p {diff['p'] * deg:.3f}, "
            f"q {diff['q'] * deg:.3f}, r {diff['r'] * deg:.3f} deg/s, V {diff['V']:.3f} m/s (range {span['V']:.2f})")
        report = (f"trim V {trim.V:.2f} m/s, h {trim.h:.0f} m, alpha {trim.alpha * deg:.2f} deg, "
                  f"de {trim.controls['de'] * deg:.2f} deg; " + reports[-1])
        assert span["alpha"] > np.radians(2) and span["beta"] > np.radians(2), f"the inputs did not excite it: {report}"
        assert diff["alpha"] < np.radians(0.5), report
        assert diff["beta"] < np.radians(0.25), report
        assert max(diff["p"], diff["q"], diff["r"]) < np.radians(0.5), report
        assert diff["V"] < 0.1, report
    print("\n".join(reports))


def test_jsbsim_holds_ebms_trim(model, aircraft, default_campaign, jsbsim_root):
    """What JSBSim adds and ebm does not (earth rotation, round earth, WGS84 gravity 0.1 % off ebm's constant g)
    is negligible here: with the controls at trim JSBSim stays within 0.05 deg of ebm's trimmed alpha for 10 s."""
    S = aircraft.layout
    first = default_campaign.maneuvers[0].trim
    trim = trim_model(model, aircraft, first.V, first.h)
    t = np.array([0.0, 10.0])
    jsb = _fly_jsbsim(*jsbsim_root, trim.x, S, trim.h, t, {c: np.full(2, v) for c, v in trim.controls.items()},
                      **JSBSIM_FINE)
    drift = np.max(np.abs(jsb["alpha"] - trim.alpha))
    dV = np.max(np.abs(jsb["V"] - trim.V))
    print(f"JSBSim at ebm's trim, 10 s: alpha drifts {np.degrees(drift):.4f} deg, V {dV:.4f} m/s")
    assert drift < np.radians(0.05), f"alpha drifts {np.degrees(drift):.3f} deg from ebm's trim in JSBSim"
    assert dV < 0.1, f"V drifts {dV:.3f} m/s from ebm's trim in JSBSim"


# --- the command line ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model_file(model, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "model.json"
    write_json(path, model.to_dict())
    return path


def test_cli_writes_each_format(model_file, model, tmp_path, capsys):
    """jsbsim: the XML JSBSim loads; json: breakpoints and tables; csv: one long table per coefficient in rad."""
    quick = ["--refine-alpha", "1", "--refine-beta", "1"]
    assert main(["export", str(model_file), "--format", "jsbsim", "--out", str(tmp_path / "j"), *quick]) == 0
    out = capsys.readouterr().out
    name = jsbsim_name(model.aircraft)
    xml = tmp_path / "j" / "aircraft" / name / f"{name}.xml"
    assert xml.is_file() and "built-in aircraft 'schweizer-2-32'" in out and "fcs/ebm-de-rad" in out
    text = xml.read_text()
    assert str(model_file) in text and "fcs/ebm-da-rad" in text
    fdm = _fdm(tmp_path / "j", name)
    assert fdm["metrics/Sw-sqft"] == pytest.approx(180.0, rel=1e-6)

    assert main(["export", str(model_file), "--format", "json", "--out", str(tmp_path / "t"), *quick]) == 0
    d = json.loads((tmp_path / "t" / "aero_tables.json").read_text())
    tables = aero_tables(load_model(model_file), refine_alpha=1, refine_beta=1)  # the file's model (edges in deg)
    assert d["format"] == "ebm-aero-tables/1" and d["breakpoints"]["alpha"]["unit"] == "rad"
    np.testing.assert_array_equal(d["breakpoints"]["beta"]["values"], tables.beta)
    np.testing.assert_array_equal(d["tables"]["Cm"]["de"], tables.derivatives["Cm"]["de"])
    np.testing.assert_array_equal(d["tables"]["CZ"]["C_0"], tables.base["CZ"])
    assert set(d["variables"]) == set(tables.variables) and d["variables"]["de"]["unit"] == "rad"

    assert main(["export", str(model_file), "--format", "csv", "--out", str(tmp_path / "c"), *quick]) == 0
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == sorted(f"{c}.csv" for c in COEFFICIENTS)
    cols, units = read_table(tmp_path / "c" / "Cl.csv")
    assert units["alpha"] == "rad" and units["beta"] == "rad"
    np.testing.assert_array_equal(cols["Cl_da"], tables.derivatives["Cl"]["da"].ravel())
    np.testing.assert_array_equal(np.unique(cols["alpha"]), tables.alpha)


def test_cli_refuses_an_existing_export_and_bad_input(model_file, tmp_path, capsys):
    """A second export into the same DIR needs --force; a bad model file or an unknown aircraft: one line."""
    quick = ["--refine-alpha", "1", "--refine-beta", "1"]
    args = ["export", str(model_file), "--format", "csv", "--out", str(tmp_path / "c"), *quick]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "already holds" in err and "--force" in err and err.count("\n") == 1
    assert main(args + ["--force"]) == 0
    capsys.readouterr()

    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "ebm-model/1", "grid": {}}')
    assert main(["export", str(bad), "--format", "json", "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err
    assert str(bad) in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "b").exists()

    d = json.loads(model_file.read_text())
    d["aircraft"] = "Some Other Glider"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(d))
    with pytest.raises(SystemExit) as e:
        main(["export", str(other), "--format", "jsbsim", "--out", str(tmp_path / "o"), *quick])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "Some Other Glider" in err and "--aircraft" in err
    assert main(["export", str(other), "--format", "jsbsim", "--out", str(tmp_path / "o"), "--aircraft",
                 "schweizer-2-32", *quick]) == 0
    assert "warning" in capsys.readouterr().err


def test_cli_export_help_names_the_outputs_and_properties(capsys):
    with pytest.raises(SystemExit) as e:
        main(["export", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for word in ("--format", "jsbsim", "aircraft/<name>/<name>.xml", "fcs/ebm-de-rad", "fcs/ebm-da-rad",
                 "fcs/ebm-dr-rad", "aero_tables.json", "alpha [rad]", "--aircraft", "--force", "linear range"):
        assert word in text, word
