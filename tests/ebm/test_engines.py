"""Engines (issue 19 item 5): thrust out of the measured forces and moments, and back into the validation flight."""
import dataclasses

import numpy as np
import pytest

from ebm.aircraft import AircraftError, aircraft_from_dict, aircraft_to_dict
from ebm.coefficients import ThrustError, coefficient_history, engine_thrust
from ebm.dynamics import coefficients_from_specific, engine_loads, specific_forces_moments
from ebm.maneuver import Maneuver
from ebm.simulate import fly_model

#: The two engines of the DLR ATTAS (VFW 614) from Jategaonkar's umr_reg_attas.m: 1.343 m behind, 2.990 m to
#: each side of and 0.652 m above the centre of mass, thrust along the body x axis (inclination siEng = 0).
ATTAS_ENGINES = [
    {"name": "left", "position": [-1.343, -2.990, -0.652], "thrust_channel": "thrust_left"},
    {"name": "right", "position": [-1.343, 2.990, -0.652], "thrust_channel": "thrust_right"},
]


def _with_engines(aircraft, engines=ATTAS_ENGINES):
    d = aircraft_to_dict(aircraft)
    d["engines"] = engines
    return aircraft_from_dict(d, source="test")


def test_engine_loads_are_the_textbooks(default_campaign):
    """The ATTAS book's thrust terms: X = F_L + F_R, M = z_e (F_L + F_R), N = y_e (F_L - F_R) (umr_reg_attas.m:
    mTW = FengS zENCG, nTW = FengD yENCG with yENCG = 2.990 for the left engine's lever)."""
    ac = _with_engines(default_campaign.aircraft)
    FL, FR = 9232.0, 9279.0
    loads = engine_loads(ac, np.array([FL, FR]))
    assert np.allclose(loads, [FL + FR, 0.0, 0.0, 0.0, -0.652 * (FL + FR), 2.990 * (FL - FR)], rtol=1e-12, atol=1e-9)
    tilted = _with_engines(default_campaign.aircraft, [{**ATTAS_ENGINES[0], "direction": [2.0, 0.0, -2.0]}])
    F = engine_loads(tilted, np.array([[1000.0]]))[0]
    s = np.sqrt(0.5)
    r = np.array(ATTAS_ENGINES[0]["position"])
    assert np.allclose(F[:3], [1000 * s, 0.0, -1000 * s]) and np.allclose(F[3:], np.cross(r, F[:3]))


def test_coefficients_without_and_with_thrust_invert_each_other(default_campaign):
    ac = _with_engines(default_campaign.aircraft)
    rng = np.random.default_rng(1)
    C = rng.normal(0, 0.3, (50, 6))
    qbar = rng.uniform(500, 2000, 50)
    loads = engine_loads(ac, rng.uniform(0, 1e4, (50, 2)))
    fm = specific_forces_moments(C, qbar, ac, loads)
    assert np.allclose(coefficients_from_specific(fm, qbar, ac, loads), C, rtol=1e-12, atol=1e-12)
    assert not np.allclose(coefficients_from_specific(fm, qbar, ac), C, atol=1e-3)


def _powered(sh, ac, thrust):
    """``sh`` as if its forces and moments had included the engines' ``thrust`` (N, 2): the specific forces and
    moments raised by the thrust's, the log given the thrust channels."""
    S = sh.layout
    x = sh.x.copy()
    loads = engine_loads(ac, thrust)
    zero = np.zeros((sh.t.size, 6))
    x[:, S.FM] += specific_forces_moments(zero, np.ones(sh.t.size), ac, loads)
    m = sh.maneuver
    ch = dict(m.channels)
    ch.update(thrust_left=thrust[:, 0] / 1e3, thrust_right=thrust[:, 1] / 1e3)
    units = {**m.units, "thrust_left": "kN", "thrust_right": "kN"}
    log = Maneuver(m.name, m.t, ch, units, m.metadata)
    return dataclasses.replace(sh, x=x, maneuver=log)


def test_thrust_is_taken_out_before_the_coefficients(default_run):
    """The coefficients of a history whose forces include thrust (logged in kN) equal those of the same history
    without it: the airframe's alone."""
    ac = _with_engines(default_run.aircraft)
    sh = default_run.smoothed[0]
    t = sh.t
    thrust = np.column_stack([2000 + 500 * np.sin(t), 1800 + 400 * np.cos(0.7 * t)])
    bare = coefficient_history(sh, default_run.aircraft)
    powered = coefficient_history(_powered(sh, ac, thrust), ac)
    for c in ("CX", "CY", "CZ", "Cl", "Cm", "Cn", "CL", "CD"):
        assert np.allclose(powered[c], bare[c], rtol=1e-9, atol=1e-10), c
    assert np.allclose(engine_thrust(_powered(sh, ac, thrust).maneuver, ac), thrust)


def test_the_validation_flight_adds_the_thrust_back(default_run):
    """Flying the model with the engines' loads equals flying it with the loads added to its forces by hand: the
    compiled flight and the Python one agree, and with thrust the flight differs from the glide."""
    r = default_run
    ac = _with_engines(r.aircraft)
    sh = r.smoothed[0]
    controls = {c: sh.maneuver[c] for c in r.model.controls}
    thrust = np.column_stack([np.full(sh.t.size, 150.0), np.full(sh.t.size, 100.0)])
    loads = engine_loads(ac, thrust)
    kw = dict(layout=sh.layout, substeps=2)
    got, _, _ = fly_model(r.model, ac, sh.x[0], sh.t, controls, loads=loads, **kw)
    ref, _, _ = fly_model(r.model, ac, sh.x[0], sh.t, controls, loads=loads, reference=True, **kw)
    glide, _, _ = fly_model(r.model, ac, sh.x[0], sh.t, controls, **kw)
    ok = np.isfinite(ref).all(axis=1)
    assert ok.sum() > 100
    assert np.max(np.abs(got[ok] - ref[ok]) / np.maximum(1.0, np.abs(ref[ok]))) < 1e-9
    S = sh.layout
    assert np.max(np.abs(got[ok][:, S.IU] - glide[ok][:, S.IU])) > 0.5  # 250 N on 600 kg for 28 s is felt


def test_engine_sections_and_thrust_channels_are_checked(default_campaign):
    ac = default_campaign.aircraft
    with pytest.raises(AircraftError, match="engines\\[0\\].thrust_channel = 'V'"):
        _with_engines(ac, [{**ATTAS_ENGINES[0], "thrust_channel": "V"}])
    with pytest.raises(AircraftError, match="direction .*must not be zero"):
        _with_engines(ac, [{**ATTAS_ENGINES[0], "direction": [0, 0, 0]}])
    with pytest.raises(AircraftError, match="names repeat"):
        _with_engines(ac, [ATTAS_ENGINES[0], ATTAS_ENGINES[0]])
    with pytest.raises(AircraftError, match="unknown key 'engines\\[0\\].thrust'"):
        _with_engines(ac, [{"name": "x", "position": [0, 0, 0], "thrust": "thrust_left"}])
    powered = _with_engines(ac)
    assert aircraft_from_dict(aircraft_to_dict(powered)) == powered
    log = default_campaign.maneuvers[0].log
    with pytest.raises(ThrustError, match="no channel 'thrust_left', the thrust of engine 'left'"):
        engine_thrust(log, powered)
    bad = Maneuver(log.name, log.t, {**log.channels, "thrust_left": np.ones(log.n), "thrust_right": np.ones(log.n)},
                   {**log.units, "thrust_left": "kg", "thrust_right": "N"})
    with pytest.raises(ThrustError, match="thrust channel 'thrust_left' of engine 'left'.*mass unit"):
        engine_thrust(bad, powered)
