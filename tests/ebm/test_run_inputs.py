"""What a run is given beyond the logs and one aircraft (issue 19 items 6, 7, 3): mass properties per maneuver,
an aircraft file per log, the data compatibility check before the filter, and what is left out and why."""
import json

import numpy as np
import pytest

from ebm.aircraft import AircraftError, aircraft_to_dict, for_maneuver
from ebm.coefficients import coefficient_history
from ebm.estimation import estimate
from ebm.io import aircraft_files_for, write_aircraft
from ebm.maneuver import Maneuver
from ebm.pipeline import RunError, run


def _meta(log, **metadata):
    return Maneuver(log.name, log.t, log.channels, log.units, {**log.metadata, **metadata}, source=log.source,
                    column_order=log.column_order)


def test_mass_metadata_move_the_centre_of_mass_and_change_the_inertia(default_campaign):
    """A log's metadata mass, inertia and centre-of-mass offset give its own aircraft: every position the file
    gives from its centre of mass moves by minus the offset."""
    ac = default_campaign.aircraft
    own = for_maneuver(ac, {"mass": "650", "Iyy": "1600", "cg": "0.1, 0, -0.05"}, "log.csv")
    assert own.mass == 650.0 and own.inertia.Iyy == 1600.0 and own.inertia.Ixx == ac.inertia.Ixx
    shift = np.array([0.1, 0.0, -0.05])
    assert np.allclose(own.sensors.accelerometer_position, np.array(ac.sensors.accelerometer_position) - shift)
    assert np.allclose(own.sensors.vanes[0].position, np.array(ac.sensors.vanes[0].position) - shift)
    assert np.allclose(own.aero_reference, np.array(ac.aero_reference) - shift)
    assert for_maneuver(ac, {"maneuver": "x"}) is ac
    with pytest.raises(AircraftError, match="log.csv: metadata mass = 'heavy': must be a number"):
        for_maneuver(ac, {"mass": "heavy"}, "log.csv")
    with pytest.raises(AircraftError, match="metadata cg = '0.1, 0': must be three numbers"):
        for_maneuver(ac, {"cg": "0.1, 0"}, "log.csv")
    with pytest.raises(AircraftError, match="triangle inequality"):
        for_maneuver(ac, {"Izz": "1e6"}, "log.csv")


def test_a_run_estimates_each_maneuver_with_its_own_mass(default_campaign):
    """One log says it was flown 10 % heavier: the run's coefficients of it are those its own aircraft gives (the
    same smoothed specific forces, 10 % more force), the others' unchanged, and the result says which aircraft."""
    c = default_campaign
    logs = [m.log for m in c.maneuvers[:3]]
    heavy = c.aircraft.mass * 1.1
    logs[1] = _meta(logs[1], mass=f"{heavy!r}")
    r = run(logs, c.aircraft)
    assert set(r.aircraft_for) == {logs[1].name} and r.aircraft_of(logs[1].name).mass == pytest.approx(heavy)
    sh = r.smoothed[1]
    expected = coefficient_history(sh, r.aircraft_of(sh.name))
    assert np.allclose(r.histories[1]["CZ"], expected["CZ"])
    assert np.allclose(r.histories[1]["CZ"], 1.1 * coefficient_history(sh, c.aircraft)["CZ"])
    assert np.allclose(r.histories[0]["CZ"], coefficient_history(r.smoothed[0], c.aircraft)["CZ"])


def test_an_aircraft_file_per_log_and_a_geometry_that_does_not_fit(default_campaign, tmp_path):
    """``# aircraft_file:`` names a file beside the log or beside the run's aircraft file; one with another
    wing area cannot join the run's model (RunError names the maneuver and the key)."""
    c = default_campaign
    log = c.maneuvers[0].log
    (tmp_path / "logs").mkdir()
    write_aircraft(tmp_path / "main.json", c.aircraft)
    write_aircraft(tmp_path / "other.json", c.aircraft.replace(mass=700.0))
    moved = Maneuver(log.name, log.t, log.channels, log.units, {**log.metadata, "aircraft_file": "other.json"},
                     source=str(tmp_path / "logs" / "a.csv"))
    own, where = aircraft_files_for([moved], tmp_path / "main.json")
    assert own[log.name].mass == 700.0 and where[log.name] == ("other.json", tmp_path / "other.json")
    with pytest.raises(AircraftError, match="metadata aircraft_file = 'other.json': no such file"):
        aircraft_files_for([moved], None)
    write_aircraft(tmp_path / "logs" / "other.json", c.aircraft.replace(wing_area=20.0))  # beside the log: found first
    own, _ = aircraft_files_for([moved], tmp_path / "main.json")
    with pytest.raises(RunError, match=f"{log.name}: its aircraft .* has wing_area 20.0"):
        run([moved, c.maneuvers[1].log], c.aircraft, aircraft_for=own)


def test_nothing_left_to_model_says_per_maneuver_why(default_campaign):
    """Every maneuver refused or held out: the error lists each with its reason."""
    c = default_campaign
    m = c.maneuvers[0].log
    bad = Maneuver(m.name, m.t, {**m.channels, "alpha_r": -m["alpha_r"], "alpha_l": -m["alpha_l"]}, m.units, m.metadata)
    other = c.maneuvers[1].log
    with pytest.raises(RunError) as e:
        run([bad, other], c.aircraft, holdout=[other.name])
    text = str(e.value)
    assert f"{m.name}: diverged: channel alpha_" in text and f"{other.name}: held out" in text


def test_the_compatibility_check_corrects_the_logs_before_the_filter(default_campaign):
    """filter.compatibility: a 4 % roll-gyro scale factor and a 0.1 s alpha-vane delay put into every log come back
    from the check over the run's maneuvers, the filter sees the corrected logs, and the loop (past 80 deg of
    pitch) is left out of the check and said so."""
    c = default_campaign
    # the simulator draws every maneuver's gyro biases and vane calibrations anew: estimated per maneuver
    ac = c.aircraft.replace(filter={"compatibility": {
        "estimate": ["accelerometer_bias", "gyro_bias", "gyro_scale", "vane_bias", "vane_scale", "vane_time_shift"],
        "per_maneuver": ["gyro_bias", "vane_bias", "vane_scale"]}})
    logs = []
    for sim in (c.maneuvers[1], c.maneuvers[3], c.maneuvers[8], c.maneuvers[15]):
        m = sim.log
        ch = dict(m.channels)
        ch["p"] = 1.04 * m["p"]
        ch["alpha_r"] = np.interp(m.t - 0.1, m.t, m["alpha_r"])
        logs.append(Maneuver(m.name, m.t, ch, m.units, m.metadata))
    r = run(logs, ac)
    (check,) = r.compatibility
    assert [n for n, _ in check.excluded] == [c.maneuvers[15].name] and "pitch reaches" in check.excluded[0][1]
    p = check.result.parameters
    assert abs(p["p_scale"].value - 0.04) < 3 * p["p_scale"].standard_error and p["p_scale"].separable
    assert abs(p["alpha_r_time_shift"].value - 0.1) < 3 * p["alpha_r_time_shift"].standard_error
    sh = r.smoothed[0]
    assert "compatibility" in sh.maneuver.metadata and "p_scale" in sh.maneuver.metadata["compatibility"]
    p_bias = check.result.value("p_bias", sh.name)
    assert np.allclose(sh.maneuver["p"], (logs[0]["p"] - p_bias) / (1 + p["p_scale"].value))
    loop = next(s for s in r.smoothed if s.name == c.maneuvers[15].name)
    assert "compatibility" not in loop.maneuver.metadata


def test_results_folder_keeps_the_noise_and_the_check(default_campaign, tmp_path):
    """noise.json says per maneuver what noise the filter ran with and which of it was estimated; compatibility.json
    what the check found and applied."""
    from ebm.io import write_run

    c = default_campaign
    d = aircraft_to_dict(c.aircraft)
    d["sensors"]["gyro"]["sigma"] = "auto"
    d["filter"]["compatibility"] = {"estimate": ["gyro_bias"]}
    from ebm.aircraft import aircraft_from_dict

    ac = aircraft_from_dict(d)
    r = run([m.log for m in c.maneuvers[:2]], ac)
    write_run(tmp_path, r, figures=False)
    noise = json.loads((tmp_path / "noise.json").read_text())
    m0 = noise["maneuvers"][0]
    assert m0["estimated"] and m0["channels"]["p"]["estimated"] and not m0["channels"]["ax"]["estimated"]
    assert m0["channels"]["p"]["unit"] == "rad/s" and m0["nll_final"] < m0["nll_start"]
    assert "Z_ddot" in m0["process"] and m0["process"]["Z_ddot"]["unit"] == "m^2/s^9"
    compat = json.loads((tmp_path / "compatibility.json").read_text())
    assert compat["checks"][0]["parameters"]["p_bias"]["applied"] in (True, False)
    assert set(compat["checks"][0]["maneuvers"]) == {m.name for m in c.maneuvers[:2]}
    with_estimate = estimate(c.maneuvers[0].log, ac)
    assert with_estimate.noise.sigma_of("p") == pytest.approx(m0["channels"]["p"]["sigma"], rel=0.5)
