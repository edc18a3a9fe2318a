"""Maneuver logs as MATLAB .mat and Parquet files (ebm.io.formats), written here the way a user's tools write
them (scipy.io.savemat, pyarrow), against the same log as CSV text; and `ebm convert`."""
from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.io import savemat

from ebm.cli import main
from ebm.io import LogError, parse_maneuver_log
from ebm.io.formats import format_log, parse_log, read_log, write_log

# The log as CSV: degrees, knots and g in the header, a missing q sample, an extra numeric channel in a unit
# the table does not know, a text channel, metadata and a comment.
CSV = """# maneuver: stall-3
# trim_seconds: 2.5
# recorded on the ground test rig
t,ax [g],ay,az [g],p [deg/s],q [deg/s],r,V [kt],alpha_r [deg],beta_r,h [ft],de [deg],da,dr,thrust [lbf-ish],event
0.0,0.01,0.0,-1.0,1.0,2.0,0.0,60.0,5.0,0.01,3000.0,-2.0,0.0,0.0,10.5,start
0.05,0.02,0.01,-0.99,1.5,,0.001,60.5,5.5,0.02,3001.0,-2.5,-0.01,0.02,11.0,
0.1,0.03,0.02,-0.98,2.0,3.0,0.002,61.0,6.0,0.03,3002.0,-3.0,-0.02,0.04,11.5,pull
"""
G, KT, FT, DEG = 9.80665, 1852.0 / 3600.0, 0.3048, np.pi / 180.0
VALUES = {  # the CSV's columns as numbers, in the units written there
    "t": [0.0, 0.05, 0.1], "ax": [0.01, 0.02, 0.03], "ay": [0.0, 0.01, 0.02], "az": [-1.0, -0.99, -0.98],
    "p": [1.0, 1.5, 2.0], "q": [2.0, np.nan, 3.0], "r": [0.0, 0.001, 0.002], "V": [60.0, 60.5, 61.0],
    "alpha_r": [5.0, 5.5, 6.0], "beta_r": [0.01, 0.02, 0.03], "h": [3000.0, 3001.0, 3002.0],
    "de": [-2.0, -2.5, -3.0], "da": [0.0, -0.01, -0.02], "dr": [0.0, 0.02, 0.04], "thrust": [10.5, 11.0, 11.5],
}
UNITS = {"ax": "g", "az": "g", "p": "deg/s", "q": "deg/s", "V": "kt", "alpha_r": "deg", "h": "ft", "de": "deg",
         "thrust": "lbf-ish"}
EVENTS = ["start", "", "pull"]


def same(a, b):
    """Two maneuvers hold the same samples, units, metadata, text and order (NaN equal to NaN)."""
    assert a.name == b.name and a.metadata == b.metadata and a.comments == b.comments
    assert np.array_equal(a.t, b.t)
    assert a.column_order == b.column_order and a.units == b.units and dict(a.text) == dict(b.text)
    for c in a.channels:
        assert np.array_equal(a.channels[c], b.channels[c], equal_nan=True), c


@pytest.fixture
def reference():
    return parse_maneuver_log(CSV, source="ref.csv")


def test_the_csv_reference_converts_units_as_the_textbook_does(reference):
    """The reference itself, against hand conversions: g, deg/s, kt, deg and ft to SI; the unknown unit kept."""
    m = reference
    assert np.allclose(m["az"], np.array(VALUES["az"]) * G) and np.allclose(m["V"], np.array(VALUES["V"]) * KT)
    assert np.allclose(m["alpha_r"], np.radians(VALUES["alpha_r"])) and np.allclose(m["h"], np.array(VALUES["h"]) * FT)
    assert np.isnan(m["q"][1]) and m.units["thrust"] == "lbf-ish" and m.text["event"] == tuple(EVENTS)


def test_a_matlab_struct_with_units_in_names_and_a_units_struct_reads_as_the_csv(reference):
    """A struct whose fields are the channels, some units in the names (alpha_r_deg, V_kt, p_deg_s, h_ft), the
    rest in a units struct, metadata and comments: the same maneuver as the CSV."""
    by_name = {"alpha_r": "alpha_r_deg", "V": "V_kt", "p": "p_deg_s", "h": "h_ft"}
    fields = {by_name.get(k, k): np.array(v, float).reshape(-1, 1) for k, v in VALUES.items()}
    fields["event"] = np.array(EVENTS, dtype=object)
    fields["units"] = {k: u for k, u in UNITS.items() if k not in by_name}
    fields["metadata"] = {"maneuver": "stall-3", "trim_seconds": "2.5"}
    fields["comments"] = np.array(["# recorded on the ground test rig"], dtype=object)
    buf = io.BytesIO()
    savemat(buf, {"flight": fields})
    same(parse_log(buf.getvalue(), source="flight.mat"), reference)


def test_matlab_variables_with_a_units_struct_read_as_the_csv(reference):
    variables = {k: np.array(v, float) for k, v in VALUES.items()}
    variables.update(event=np.array(EVENTS, dtype=object), units=UNITS,
                     metadata={"maneuver": "stall-3", "trim_seconds": 2.5},
                     comments="# recorded on the ground test rig")
    buf = io.BytesIO()
    savemat(buf, variables, oned_as="row")
    same(parse_log(buf.getvalue(), source="flight.mat"), reference)


def test_parquet_with_units_in_names_or_field_metadata_reads_as_the_csv(reference):
    """Columns named as the CSV header or plainly with a 'unit' field metadata, nulls for missing samples,
    the schema metadata as the log's (pandas' own key ignored)."""
    arrays, fields = [], []
    for k, v in VALUES.items():
        a = pa.array([None if np.isnan(x) else x for x in v], pa.float64())
        unit = UNITS.get(k)
        if k in ("V", "h"):
            fields.append(pa.field(k, a.type, metadata={"unit": unit}))
        else:
            fields.append(pa.field(f"{k} [{unit}]" if unit else k, a.type))
        arrays.append(a)
    arrays.append(pa.array(EVENTS))
    fields.append(pa.field("event", pa.string()))
    meta = {"maneuver": "stall-3", "trim_seconds": "2.5", "pandas": "{}",
            "ebm:comments": '["# recorded on the ground test rig"]'}
    buf = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta)), buf)
    same(parse_log(buf.getvalue().to_pybytes(), source="flight.parquet"), reference)


@pytest.mark.parametrize("fmt", ["csv", "mat", "parquet"])
def test_every_format_round_trips_exactly(reference, fmt, tmp_path):
    path = write_log(tmp_path / f"log.{'pq' if fmt == 'parquet' else fmt}", reference)
    back = read_log(path)
    same(back, reference)
    assert format_log(back, "csv") == format_log(reference, "csv")


def _mat(variables) -> bytes:
    buf = io.BytesIO()
    savemat(buf, variables, oned_as="column")
    return buf.getvalue()


def _parquet(columns: dict) -> bytes:
    buf = pa.BufferOutputStream()
    pq.write_table(pa.table(columns), buf)
    return buf.getvalue().to_pybytes()


def _si(**changes):
    """The reference's columns in SI, plain names, with ``changes`` (None drops a column)."""
    m = parse_maneuver_log(CSV)
    cols = {"t": m.t, **{c: m.channels[c] for c in m.channels}}
    for k, v in changes.items():
        if v is None:
            cols.pop(k)
        else:
            cols[k] = v
    return cols


@pytest.mark.parametrize("make,words,where", [
    (lambda: _mat(_si(ax=None)), ("missing required channel", "ax"), {}),
    (lambda: _parquet(_si(ax=None)), ("missing required channel", "ax"), {}),
    (lambda: _mat(_si(alpha_r=np.array([0.1, 5.5, 0.1]))), ("looks like degrees", "row 2"), {"column": "alpha_r"}),
    (lambda: _parquet(_si(t=np.array([0.0, 0.2, 0.1]))), ("strictly increase", "row 3"), {"column": "t"}),
    (lambda: _mat(_si(de=np.array([0.0, np.nan, 0.0]))), ("a value is required", "row 2"), {"column": "de"}),
    (lambda: _parquet(_si(V=np.array([30.0, np.inf, 31.0]))), ("not a finite number", "row 2"), {"column": "V"}),
    (lambda: _mat(_si(q=np.ones((3, 2)))), ("3x2", "vector"), {"column": "q"}),
    (lambda: _parquet(_si(h=["a", "b", "c"])), ("holds text",), {"column": "h"}),
    (lambda: _mat(_si(r=np.ones(4))), ("differ in length", "r: 4"), {}),
    (lambda: _mat({**_si(), "units": {"alpha_r": "furlong"}}), ("furlong",), {"column": "alpha_r"}),
    (lambda: _mat({**_si(alpha_r=None), "alpha_r_deg": np.ones(3), "units": {"alpha_r_deg": "rad"}}),
     ("in its name",), {}),
    (lambda: b"PAR1" + b"\x00" * 64, ("not a readable Parquet file",), {}),
    (lambda: b"MATLAB 5.0 MAT-file" + b"\x00" * 20, ("not a readable MATLAB file",), {}),
    (lambda: b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: x HDF5 schema 1.00 .".ljust(116) + b"\x00" * 8
     + b"\x00\x02IM" + b"\x89HDF\r\n\x1a\n" * 64, ("v7.3", "-v7"), {}),
])
def test_bad_binary_logs_are_refused_with_the_csv_rules_and_where(make, words, where):
    with pytest.raises(LogError) as ei:
        parse_log(make(), source="bad.bin")
    msg = str(ei.value)
    assert msg.startswith("bad.bin"), msg
    for w in words:
        assert w in msg, msg
    if "column" in where:
        assert ei.value.column == where["column"], msg


def test_the_same_log_in_every_format_smooths_identically(tmp_path):
    """Acceptance: a .mat and a Parquet version of one log give identical smoothed results to the CSV."""
    from ebm.estimation import estimate, tuning_for
    from ebm.flighttest import simulate_campaign

    campaign = simulate_campaign(n_maneuvers=1, seed=2)
    ac, log = campaign.aircraft, campaign.maneuvers[0].log
    results = []
    for suffix in ("csv", "mat", "parquet"):
        m = read_log(write_log(tmp_path / f"{log.name}.{suffix}", log), controls=ac.controls)
        results.append(estimate(m, ac, tuning_for(ac)))
    for other in results[1:]:
        assert np.array_equal(other.x, results[0].x) and np.array_equal(other.sigma, results[0].sigma)
        assert np.array_equal(other.innovation, results[0].innovation)


def test_ebm_convert_writes_files_and_folders_and_keeps_what_exists(tmp_path, capsys):
    src = tmp_path / "stall-3.csv"
    src.write_text(CSV, encoding="utf-8")
    assert main(["convert", str(src), "--out", str(tmp_path / "stall-3.mat"), "--quiet"]) == 0
    same(read_log(tmp_path / "stall-3.mat"), parse_maneuver_log(CSV))
    # the folder now holds stall-3.csv and stall-3.mat: both would become pq/stall-3.parquet
    with pytest.raises(SystemExit) as ei:
        main(["convert", str(tmp_path), "--to", "parquet", "--out", str(tmp_path / "pq")])
    assert ei.value.code == 2 and "more than one log" in capsys.readouterr().err
    assert not (tmp_path / "pq").exists()
    (tmp_path / "stall-3.mat").rename(tmp_path / "stall-4.mat")
    assert main(["convert", str(tmp_path), "--to", "parquet", "--out", str(tmp_path / "pq"), "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "pq").iterdir()) == ["stall-3.parquet", "stall-4.parquet"]
    same(read_log(tmp_path / "pq" / "stall-4.parquet"), parse_maneuver_log(CSV))
    (tmp_path / "stall-4.mat").rename(tmp_path / "stall-3.mat")
    before = (tmp_path / "stall-3.mat").read_bytes()
    with pytest.raises(SystemExit) as ei:
        main(["convert", str(src), "--out", str(tmp_path / "stall-3.mat")])
    assert ei.value.code == 2 and (tmp_path / "stall-3.mat").read_bytes() == before
    assert "pass --force" in capsys.readouterr().err
    bad = tmp_path / "bad" / "broken.csv"
    bad.parent.mkdir()
    bad.write_text("t,ax\n0,1\n", encoding="utf-8")
    assert main(["convert", str(bad), "--out", str(tmp_path / "broken.parquet")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "broken.csv" in err[0] and "missing required channel" in err[0]
    assert not (tmp_path / "broken.parquet").exists()
