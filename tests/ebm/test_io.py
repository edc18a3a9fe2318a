"""Tests of ebm.io: Maneuver log v1 (CSV) and Aircraft file v1 (JSON), DESIGN.md.

Every refusal is checked for its type (LogError / AircraftError) and for a
message that names the file and, where it applies, the line and the column.
Logs are written as literal CSV text.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ebm.aircraft import AircraftError, aircraft_from_dict, aircraft_to_dict
from ebm.builtin_aircraft import builtin_aircraft
from ebm.io import (
    LogError,
    load_aircraft,
    read_maneuver_log,
    resolve_aircraft,
    write_aircraft,
    write_maneuver_log,
)
from ebm.maneuver import Maneuver

# A valid log: header on line 1, samples on lines 2-4.
HEADER = "t,ax,ay,az,p,q,r,V,alpha_r,beta_r,h,de,da,dr"
ROWS = [
    "0.0,0.1,0.0,-9.8,0.01,0.02,0.0,30.0,0.05,0.01,1000.0,0.0,0.0,0.0",
    "0.1,0.2,0.01,-9.7,0.02,0.03,0.001,30.5,0.06,0.02,1001.0,0.01,-0.01,0.02",
    "0.2,0.3,0.02,-9.6,0.03,0.04,0.002,31.0,0.07,0.03,1002.0,0.02,-0.02,0.04",
]
VALID = "\n".join([HEADER, *ROWS]) + "\n"


def columns() -> dict[str, list[str]]:
    """The valid log as {header cell: [cells]} (a fresh copy to edit)."""
    names = HEADER.split(",")
    cells = [r.split(",") for r in ROWS]
    return {n: [row[j] for row in cells] for j, n in enumerate(names)}


def csv_of(cols: dict[str, list[str]], pre: str = "") -> str:
    """CSV text of ``cols`` (header cells to cells), with ``pre`` lines before the header."""
    n = len(next(iter(cols.values())))
    lines = [",".join(cols)] + [",".join(c[i] for c in cols.values()) for i in range(n)]
    return pre + "\n".join(lines) + "\n"


def renamed(cols: dict[str, list[str]], old: str, new: str) -> dict[str, list[str]]:
    """``cols`` with header cell ``old`` renamed to ``new``, order kept."""
    return {(new if k == old else k): v for k, v in cols.items()}


def put(tmp_path, content: str | bytes, name: str = "log.csv"):
    """Write ``content`` (text as UTF-8, or raw bytes) to ``tmp_path/name``; the path."""
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8", newline="")
    return p


def refused(path, *words: str, line: int | None = None, column: str | None = None) -> str:
    """Assert that reading ``path`` raises LogError naming the file (and line, column) and holding ``words``."""
    with pytest.raises(LogError) as ei:
        read_maneuver_log(path)
    e = ei.value
    msg = str(e)
    assert msg.startswith(str(path)), msg
    assert e.file == str(path)
    if line is not None:
        assert f", line {line}" in msg, msg
        assert e.line == line
    if column is not None:
        assert f"column '{column}'" in msg, msg
        assert e.column == column
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return msg


# ---------------------------------------------------------------------------
# round trip and accepted input


def sample_maneuver(name: str = "stall-3", metadata=None) -> Maneuver:
    """A maneuver with every required channel, extra numeric and text channels, a NaN, metadata and comments."""
    rng = np.random.default_rng(20240601)
    n = 40
    t = np.cumsum(rng.uniform(0.009, 0.011, n)) + 12.345678901234567
    ch = {
        "ax": rng.normal(0.0, 1.0, n), "ay": rng.normal(0.0, 0.3, n), "az": -9.80665 + rng.normal(0.0, 1.0, n),
        "p": rng.normal(0.0, 0.1, n), "q": rng.normal(0.0, 0.1, n), "r": rng.normal(0.0, 0.1, n),
        "V": 30.0 + rng.normal(0.0, 1.0, n),
        "alpha_r": rng.normal(0.1, 0.05, n), "alpha_l": rng.normal(0.1, 0.05, n), "beta_r": rng.normal(0.0, 0.05, n),
        "h": 1500.0 + rng.normal(0.0, 3.0, n),
        "de": rng.normal(0.0, 0.05, n), "da": rng.normal(0.0, 0.05, n), "dr": rng.normal(0.0, 0.05, n),
        "thrust": rng.uniform(0.0, 2000.0, n),
        "strain": rng.normal(0.0, 1e-6, n),
    }
    ch["q"][7] = np.nan  # a missing gyro sample
    ch["thrust"][3] = np.nan
    units = {
        "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2", "p": "rad/s", "q": "rad/s", "r": "rad/s", "V": "m/s", "h": "m",
        "alpha_r": "rad", "alpha_l": "rad", "beta_r": "rad", "de": "rad", "da": "rad", "dr": "rad",
        "thrust": "N", "strain": "",
    }
    notes = ["1", "flaps up", "gust, light", 'pilot said "now"', "", "  padded  ", "x"] * (n // 7) + ["end"] * (n % 7)
    return Maneuver(
        name=name,
        t=t,
        channels=ch,
        units=units,
        metadata={"maneuver": name, "trim_seconds": "2.0", "pilot": "A. Smith"} if metadata is None else metadata,
        comments=("# calm air, morning flight", "# second comment"),
        text={"note": tuple(notes)},
    )


def test_round_trip_exact(tmp_path):
    """write_maneuver_log then read_maneuver_log gives back every value bit for bit, units, metadata, comments, text."""
    m = sample_maneuver()
    path = write_maneuver_log(tmp_path / "sub" / "stall-3.csv", m)
    back = read_maneuver_log(path)
    assert back.name == "stall-3"
    assert back.t.tobytes() == m.t.tobytes()
    assert set(back.channels) == set(m.channels)
    for k, v in m.channels.items():
        np.testing.assert_array_equal(back[k], v, err_msg=k)  # NaN == NaN here; otherwise exact
    assert np.isnan(back["q"][7]) and np.isnan(back["thrust"][3])
    assert dict(back.units) == dict(m.units)
    assert back.units["thrust"] == "N" and back.units["strain"] == ""
    assert dict(back.metadata) == dict(m.metadata)
    assert back.trim_seconds == 2.0
    assert back.comments == m.comments
    assert dict(back.text) == dict(m.text)
    assert set(back.extra_channels) == {"thrust", "strain", "note"}
    assert back.vanes == ("alpha_r", "alpha_l", "beta_r")


def test_round_trip_is_idempotent(tmp_path):
    """Writing what was read gives the same file text."""
    p1 = write_maneuver_log(tmp_path / "a.csv", sample_maneuver())
    p2 = write_maneuver_log(tmp_path / "b.csv", read_maneuver_log(p1))
    assert p1.read_text(encoding="utf-8") == p2.read_text(encoding="utf-8")


def test_round_trip_name_without_metadata(tmp_path):
    """A maneuver without metadata keeps its name through the file (written as '# maneuver:')."""
    m = sample_maneuver(name="dutch-roll", metadata={})
    back = read_maneuver_log(write_maneuver_log(tmp_path / "x.csv", m))
    assert back.name == "dutch-roll"
    assert dict(back.metadata) == {"maneuver": "dutch-roll"}


def test_valid_log_values_and_defaults(tmp_path):
    """A plain SI log reads as written; its name is the file stem and its channels are in SI units."""
    m = read_maneuver_log(put(tmp_path, VALID, "roll-7.csv"))
    assert m.name == "roll-7"
    np.testing.assert_array_equal(m.t, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(m["V"], [30.0, 30.5, 31.0])
    np.testing.assert_array_equal(m["dr"], [0.0, 0.02, 0.04])
    assert m.units["V"] == "m/s" and m.units["alpha_r"] == "rad" and m.units["h"] == "m"
    assert m.trim_seconds == 2.0  # DEFAULT_TRIM_SECONDS when the metadata has none


def test_unit_conversion_on_reading(tmp_path):
    """Units in brackets are converted to SI: deg, kt, ft, g, ft/s^2, deg/s, ms against hand values."""
    text = (
        "t [ms],ax [g],ay,az [ft/s^2],p [deg/s],q [deg/s],r,V [kt],alpha_r [deg],beta_r [deg],h [ft],de [deg],da,dr\n"
        "0,1,0,-32.174,180,57.29577951308232,0,100,10,-5,1000,2,0,0\n"
        "100,0.5,0,0,-90,0,0,50,-2,0,0,0,0,0\n"
    )
    m = read_maneuver_log(put(tmp_path, text))
    assert m.t[1] == pytest.approx(0.1, rel=1e-15)
    assert m["ax"][0] == pytest.approx(9.80665, rel=1e-15)
    assert m["ax"][1] == pytest.approx(4.903325, rel=1e-15)
    assert m["az"][0] == pytest.approx(-9.8066352, rel=1e-14)  # 32.174 * 0.3048
    assert m["p"][0] == pytest.approx(math.pi, rel=1e-15)
    assert m["p"][1] == pytest.approx(-math.pi / 2, rel=1e-15)
    assert m["q"][0] == pytest.approx(1.0, rel=1e-14)
    assert m["V"][0] == pytest.approx(51.44444444444444, rel=1e-14)  # 100 * 1852 / 3600
    assert m["V"][1] == pytest.approx(25.72222222222222, rel=1e-14)
    assert m["alpha_r"][0] == pytest.approx(0.17453292519943295, rel=1e-15)
    assert m["beta_r"][0] == pytest.approx(-0.08726646259971647, rel=1e-15)
    assert m["h"][0] == pytest.approx(304.8, rel=1e-15)
    assert m["de"][0] == pytest.approx(0.03490658503988659, rel=1e-15)
    assert m.units["ax"] == "m/s^2" and m.units["q"] == "rad/s" and m.units["V"] == "m/s"
    assert m.units["alpha_r"] == "rad" and m.units["h"] == "m"


def test_metadata_and_comments_before_header(tmp_path):
    """'# key: value' lines become metadata, other '#' lines comments; blank lines are skipped."""
    pre = "# maneuver: stall-3\n# trim_seconds: 1.5\n\n# flown at dawn\n"
    m = read_maneuver_log(put(tmp_path, csv_of(columns(), pre), "file-stem.csv"))
    assert m.name == "stall-3"
    assert dict(m.metadata) == {"maneuver": "stall-3", "trim_seconds": "1.5"}
    assert m.trim_seconds == 1.5
    assert m.comments == ("# flown at dawn",)


def test_extra_channels_kept(tmp_path):
    """Extra numeric and text channels are kept, with their declared unit or none."""
    c = columns()
    c["thrust [N]"] = ["100", "200", "300"]
    c["flaps"] = ["up", "up", "down"]
    c["counter"] = ["1", "2", "3"]
    m = read_maneuver_log(put(tmp_path, csv_of(c)))
    np.testing.assert_array_equal(m["thrust"], [100.0, 200.0, 300.0])
    assert m.units["thrust"] == "N"
    assert m.units["counter"] == ""
    assert m.text["flaps"] == ("up", "up", "down")
    assert set(m.extra_channels) == {"thrust", "flaps", "counter"}


def test_empty_measurement_cell_is_nan(tmp_path):
    """An empty cell in a measurement channel (q) is accepted as a missing sample (NaN)."""
    c = columns()
    c["q"][1] = ""
    m = read_maneuver_log(put(tmp_path, csv_of(c)))
    assert math.isnan(m["q"][1])
    assert m["q"][0] == 0.02 and m["q"][2] == 0.04


def test_empty_vane_cell_is_nan(tmp_path):
    """An empty cell in a vane channel is a missing sample too (and trips no degree check)."""
    c = columns()
    c["alpha_r"][0] = ""
    m = read_maneuver_log(put(tmp_path, csv_of(c)))
    assert math.isnan(m["alpha_r"][0]) and m["alpha_r"][1] == 0.06


def test_utf8_bom_accepted(tmp_path):
    """A leading UTF-8 byte-order mark is accepted and does not spoil the first column name."""
    m = read_maneuver_log(put(tmp_path, b"\xef\xbb\xbf" + VALID.encode("utf-8")))
    np.testing.assert_array_equal(m.t, [0.0, 0.1, 0.2])
    assert "\ufefft" not in m.channels


def test_crlf_line_endings_accepted(tmp_path):
    """A log with Windows line endings reads the same as with LF."""
    m = read_maneuver_log(put(tmp_path, VALID.replace("\n", "\r\n")))
    np.testing.assert_array_equal(m["V"], [30.0, 30.5, 31.0])


# ---------------------------------------------------------------------------
# refusals


def test_missing_required_channel(tmp_path):
    """A log without h is refused naming h and the header line."""
    c = columns()
    del c["h"]
    msg = refused(put(tmp_path, csv_of(c)), "missing required channel", line=1)
    assert msg.endswith(": h")


def test_missing_several_required_channels(tmp_path):
    """A log without h and dr names both."""
    c = columns()
    del c["h"], c["dr"]
    refused(put(tmp_path, csv_of(c)), "missing required channels", "h", "dr", line=1)


def test_missing_alpha_vane_with_hint(tmp_path):
    """A column 'alpha' instead of 'alpha_r' is refused with a hint to rename it to a vane name."""
    path = put(tmp_path, csv_of(renamed(columns(), "alpha_r", "alpha")))
    refused(path, "missing required channel", "alpha_<id>", "'alpha'", "alpha_r", line=1)


def test_missing_beta_vane(tmp_path):
    """A log with no beta vane is refused naming beta_<id>."""
    c = columns()
    del c["beta_r"]
    refused(put(tmp_path, csv_of(c)), "missing required channel", "beta_<id>", line=1)


def test_misspelt_channel_hint(tmp_path):
    """A misspelt required channel ('a_y' for 'ay') is refused with a did-you-mean hint."""
    path = put(tmp_path, csv_of(renamed(columns(), "ay", "a_y")))
    refused(path, "missing required channel", "ay", "did you mean 'a_y'", line=1)


def test_wrong_case_channel_hint(tmp_path):
    """A required channel written in the wrong case ('Ax' for 'ax') is refused with a hint naming 'Ax'."""
    path = put(tmp_path, csv_of(renamed(columns(), "ax", "Ax")))
    refused(path, "missing required channel", "ax", "'Ax'", line=1)


def test_unknown_unit(tmp_path):
    """'V [furlong/s]' is refused naming the unit, the column V, the header line and the accepted speed units."""
    path = put(tmp_path, csv_of(renamed(columns(), "V", "V [furlong/s]")))
    refused(path, "furlong/s", "kt", "m/s", line=1, column="V")


def test_unit_of_wrong_quantity(tmp_path):
    """'alpha_r [m/s]' is refused: a speed unit on an angle channel."""
    path = put(tmp_path, csv_of(renamed(columns(), "alpha_r", "alpha_r [m/s]")))
    refused(path, "'m/s'", "speed", "angle", "deg", line=1, column="alpha_r")


def test_time_decreasing(tmp_path):
    """Time that goes back is refused naming the line of the offending sample and 'earlier'."""
    c = columns()
    c["t"] = ["0.0", "0.2", "0.1"]
    refused(put(tmp_path, csv_of(c)), "earlier", "0.1", "0.2", "strictly increase", line=4, column="t")


def test_time_repeated(tmp_path):
    """A duplicated time stamp is refused naming the line and saying it repeats."""
    c = columns()
    c["t"] = ["0.0", "0.1", "0.1"]
    refused(put(tmp_path, csv_of(c)), "repeats", line=4, column="t")


def test_time_error_line_counts_header_offset(tmp_path):
    """With metadata and blank lines before the header the reported line is the physical line."""
    c = columns()
    c["t"] = ["0.0", "0.0", "0.2"]
    pre = "# maneuver: m\n\n# a comment\n"  # header on line 4, samples on lines 5-7
    refused(put(tmp_path, csv_of(c, pre)), "repeats", line=6, column="t")


@pytest.mark.parametrize(
    "column, token",
    [("q", "nan"), ("V", "NaN"), ("alpha_r", "inf"), ("ax", "-inf"), ("t", "nan"), ("de", "inf")],
)
def test_nan_or_inf_token_refused(tmp_path, column, token):
    """A nan or inf token in a canonical channel is refused naming its line and column."""
    c = columns()
    c[column][1] = token
    refused(put(tmp_path, csv_of(c)), f"'{token}'", "finite", line=3, column=column)


@pytest.mark.parametrize("column", ["t", "de", "da", "dr"])
def test_empty_cell_in_time_or_control(tmp_path, column):
    """An empty cell in t or a control is refused naming its line and column."""
    c = columns()
    c[column][1] = ""
    refused(put(tmp_path, csv_of(c)), "empty cell", line=3, column=column)


@pytest.mark.parametrize("content", [b"", b"  \n\n \r\n"], ids=["zero-bytes", "whitespace"])
def test_empty_file(tmp_path, content):
    """An empty (or blank) file is refused naming the file."""
    refused(put(tmp_path, content), "empty")


def test_only_metadata(tmp_path):
    """A file of metadata and comments only is refused: no header row."""
    refused(put(tmp_path, "# maneuver: stall-3\n# a comment\n"), "no header row")


def test_only_header(tmp_path):
    """A header without samples is refused: 0 data rows."""
    refused(put(tmp_path, HEADER + "\n"), "0 data rows", "at least 2")


def test_single_data_row(tmp_path):
    """A log with one sample is refused: a maneuver needs at least two."""
    refused(put(tmp_path, HEADER + "\n" + ROWS[0] + "\n"), "1 data row", "at least 2")


def test_not_utf8(tmp_path):
    """A latin-1 file (byte 0xe9) is refused as not UTF-8, naming the byte."""
    content = ("# pilot: Ren\u00e9\n" + VALID).encode("latin-1")
    refused(put(tmp_path, content), "not UTF-8", "0xe9")


def test_binary_file(tmp_path):
    """A file with NUL bytes is refused as binary."""
    content = b"\x89HDF\r\n\x1a\n\x00\x00\x00\x00" + bytes(range(256))
    refused(put(tmp_path, content, "log.h5"), "binary", "NUL")


def test_utf16_file_is_refused(tmp_path):
    """A UTF-16 export (NUL bytes between characters) is refused, not misread."""
    refused(put(tmp_path, VALID.encode("utf-16")), "NUL")


@pytest.mark.parametrize("delim, word", [(";", "semicolons"), ("\t", "tabs")])
def test_wrong_delimiter(tmp_path, delim, word):
    """A semicolon- or tab-separated file is refused saying so, at the header line."""
    text = VALID.replace(",", delim)
    refused(put(tmp_path, text), word, "comma-separated", line=1)


def test_wrong_number_of_fields(tmp_path):
    """A row with one field too few is refused naming its line and both counts."""
    rows = [ROWS[0], ROWS[1].rsplit(",", 1)[0], ROWS[2]]
    refused(put(tmp_path, "\n".join([HEADER, *rows]) + "\n"), "13 fields", "14", line=3)


def test_decimal_comma_row(tmp_path):
    """A decimal comma in one cell shifts the fields and is refused at its line."""
    rows = [ROWS[0], ROWS[1], ROWS[2].replace("31.0", "31,0")]
    refused(put(tmp_path, "\n".join([HEADER, *rows]) + "\n"), "15 fields", line=4)


@pytest.mark.parametrize("column", ["V", "q", "h", "alpha_r"])
def test_non_numeric_canonical_cell(tmp_path, column):
    """A cell that is not a number in a canonical channel is refused naming the cell, line and column."""
    c = columns()
    c[column][2] = "fast"
    refused(put(tmp_path, csv_of(c)), "'fast'", "not a number", line=4, column=column)


@pytest.mark.parametrize("header", ["alpha_r", "alpha_r [rad]"])
def test_vane_in_rad_holding_degrees(tmp_path, header):
    """An alpha vane declared in rad (or with no unit) holding 5..10 'rad' is refused as degrees."""
    c = renamed(columns(), "alpha_r", header)
    c[header] = ["1.0", "5.0", "10.0"]
    refused(put(tmp_path, csv_of(c)), "pi", "[deg]", line=3, column="alpha_r")


def test_control_in_rad_holding_degrees(tmp_path):
    """A control (de) in rad holding -4 is refused as degrees."""
    c = columns()
    c["de"] = ["0.0", "-4.0", "0.0"]
    refused(put(tmp_path, csv_of(c)), "pi", "de [deg]", line=3, column="de")


def test_vane_in_deg_beyond_pi_accepted(tmp_path):
    """The same values declared in degrees are accepted and converted."""
    c = renamed(columns(), "alpha_r", "alpha_r [deg]")
    c["alpha_r [deg]"] = ["1.0", "5.0", "10.0"]
    m = read_maneuver_log(put(tmp_path, csv_of(c)))
    assert m["alpha_r"][2] == pytest.approx(0.17453292519943295, rel=1e-15)


def test_duplicated_column(tmp_path):
    """A column name that appears twice is refused naming it."""
    c = columns()
    text = csv_of(c).replace(HEADER, HEADER + ",q", 1)
    text = "\n".join(line + ",0.5" if i > 0 and line else line for i, line in enumerate(text.split("\n")))
    refused(put(tmp_path, text), "twice", line=1, column="q")


def test_duplicated_column_with_different_units(tmp_path):
    """'alpha_r' and 'alpha_r [deg]' are the same channel twice and are refused."""
    c = columns()
    c["alpha_r [deg]"] = ["1", "2", "3"]
    refused(put(tmp_path, csv_of(c)), "twice", line=1, column="alpha_r")


def test_hash_line_after_header(tmp_path):
    """A '#' line among the samples is refused naming its line."""
    text = "\n".join([HEADER, ROWS[0], "# pilot: late note", ROWS[1], ROWS[2]]) + "\n"
    refused(put(tmp_path, text), "'#'", "before the header", line=3)


def test_duplicate_metadata_key(tmp_path):
    """A metadata key given twice is refused naming the key and the second line."""
    pre = "# maneuver: a\n# maneuver: b\n"
    refused(put(tmp_path, csv_of(columns(), pre)), "'maneuver'", "twice", line=2)


def test_unreadable_path(tmp_path):
    """A log path that does not exist is refused with LogError naming it."""
    refused(tmp_path / "missing.csv", "cannot be read")


# ---------------------------------------------------------------------------
# Aircraft files


def test_load_aircraft_invalid_json_names_line_and_column(tmp_path):
    """Invalid JSON is refused with AircraftError naming the file, line 3 and column 11."""
    p = tmp_path / "plane.json"
    p.write_text('{\n  "name": "x",\n  "mass": ,\n  "span": 1\n}\n', encoding="utf-8")
    with pytest.raises(AircraftError) as ei:
        load_aircraft(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)) and "line 3" in msg and "column 11" in msg and "JSON" in msg


def test_load_aircraft_missing_file(tmp_path):
    """A missing aircraft file is refused with AircraftError naming the path."""
    p = tmp_path / "nope.json"
    with pytest.raises(AircraftError) as ei:
        load_aircraft(p)
    assert str(p) in str(ei.value) and "cannot be read" in str(ei.value)


def test_load_aircraft_not_utf8(tmp_path):
    """A latin-1 aircraft file is refused as not UTF-8 naming the byte 0xe9 at offset 13."""
    p = tmp_path / "plane.json"
    p.write_bytes('{"name": "Caf\u00e9"}'.encode("latin-1"))
    with pytest.raises(AircraftError) as ei:
        load_aircraft(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)) and "UTF-8" in msg and "0xe9" in msg and "offset 13" in msg


def test_load_aircraft_empty_file(tmp_path):
    """An empty aircraft file is refused naming the file."""
    p = tmp_path / "plane.json"
    p.write_text("\n", encoding="utf-8")
    with pytest.raises(AircraftError) as ei:
        load_aircraft(p)
    assert str(p) in str(ei.value) and "empty" in str(ei.value)


def test_load_aircraft_validation_error_names_file(tmp_path):
    """A well-formed file with a bad value is refused naming the file, the key and the value."""
    d = aircraft_to_dict(builtin_aircraft("navion"))
    d["mass"] = -5.0
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d), encoding="utf-8")
    with pytest.raises(AircraftError) as ei:
        load_aircraft(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)) and "mass = -5.0" in msg


def test_resolve_builtin():
    """resolve_aircraft('schweizer-2-32') returns the built-in aircraft."""
    ac = resolve_aircraft("schweizer-2-32")
    assert ac == builtin_aircraft("schweizer-2-32")
    assert ac.mass == pytest.approx(607.8, abs=0.1)


def test_resolve_unknown_name_lists_builtins(tmp_path, monkeypatch):
    """An unknown name that is not a file is refused listing the built-in aircraft."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(AircraftError) as ei:
        resolve_aircraft("cessna-172")
    msg = str(ei.value)
    assert "cessna-172" in msg and "schweizer-2-32" in msg and "navion" in msg


def test_resolve_path(tmp_path):
    """resolve_aircraft with a path loads that file."""
    p = write_aircraft(tmp_path / "navion.json", builtin_aircraft("navion"))
    assert resolve_aircraft(str(p)) == builtin_aircraft("navion")


@pytest.mark.parametrize("name", ["schweizer-2-32", "navion"])
def test_write_then_load_aircraft(tmp_path, name):
    """write_aircraft then load_aircraft gives an equal Aircraft."""
    ac = builtin_aircraft(name)
    p = write_aircraft(tmp_path / "dir" / f"{name}.json", ac)
    assert load_aircraft(p) == ac
    assert json.loads(p.read_text(encoding="utf-8"))["version"] == 1


def test_write_then_load_aircraft_with_filter(tmp_path):
    """An aircraft with filter tuning, a non-zero engine momentum and extra controls round-trips equal."""
    d = aircraft_to_dict(builtin_aircraft("schweizer-2-32"))
    d["controls"] = ["de", "da", "dr", "dsp"]
    d["engine_angular_momentum"] = [10.0, 0.5, -0.25]
    d["filter"] = {"initial_sigma": {"u": 1.0}, "process_noise": {"N_ddot": 0.2}, "rk4_substeps": 3}
    ac = aircraft_from_dict(d)
    assert load_aircraft(write_aircraft(tmp_path / "a.json", ac)) == ac


def test_load_aircraft_accepts_bom(tmp_path):
    """An aircraft file with a UTF-8 byte-order mark loads."""
    p = tmp_path / "plane.json"
    text = json.dumps(aircraft_to_dict(builtin_aircraft("navion")))
    p.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    assert load_aircraft(p) == builtin_aircraft("navion")


# --- channels the aircraft file decides, and what must survive a round trip ---------------------

def test_d_channels_not_listed_as_controls_are_extras(tmp_path):
    """'drag' and 'distance' are extra channels (empty cells, any values); a listed 'dsp' is an angle control."""
    cols = columns()
    cols["drag [N]"] = ["", "120.5", "121.0"]
    cols["distance"] = ["100", "200", "300"]
    cols["dsp [deg]"] = ["0", "10", "20"]
    m = read_maneuver_log(put(tmp_path, csv_of(cols)), controls=("de", "da", "dr", "dsp"))
    assert math.isnan(m["drag"][0]) and m.units["drag"] == "N" and m["distance"][2] == 300.0
    assert np.allclose(m["dsp"], np.radians([0, 10, 20])) and m.units["dsp"] == "rad"
    assert m.controls == ("de", "da", "dr", "dsp")
    assert set(m.extra_channels) == {"drag", "distance"}
    plain = read_maneuver_log(put(tmp_path, csv_of(cols), "b.csv"))  # without the aircraft's list dsp is extra
    assert "dsp" in plain.extra_channels and plain.controls == ("de", "da", "dr")
    assert plain["dsp"][1] == pytest.approx(math.radians(10))  # a known unit is still converted


def test_alpha_dot_is_not_a_vane(tmp_path):
    """'alpha_dot [deg/s]' is a derived extra channel, converted like any known unit."""
    cols = columns()
    cols["alpha_dot [deg/s]"] = ["1", "2", "3"]
    m = read_maneuver_log(put(tmp_path, csv_of(cols)))
    assert m.vanes == ("alpha_r", "beta_r") and m.units["alpha_dot"] == "rad/s"
    assert m["alpha_dot"][0] == pytest.approx(math.pi / 180)


def test_extra_channel_with_an_unknown_unit_is_kept_unconverted(tmp_path):
    """An extra channel's unit outside the table ('L', 'degC') is kept as written, values unchanged."""
    cols = columns()
    cols["fuel [L]"] = ["40", "39.9", "39.8"]
    cols["oat [degC]"] = ["12", "12", "11.5"]
    path = put(tmp_path, csv_of(cols))
    m = read_maneuver_log(path)
    assert m.units["fuel"] == "L" and m["fuel"][1] == 39.9 and m.units["oat"] == "degC"
    again = read_maneuver_log(write_maneuver_log(tmp_path / "again.csv", m))
    assert again.units["fuel"] == "L" and np.array_equal(again["oat"], m["oat"])


def test_column_order_and_odd_text_survive_a_round_trip(tmp_path):
    """Text columns stay where they were; a form feed or line separator inside a text cell is no line break."""
    cols = columns()
    cols = {**{k: cols[k] for k in list(cols)[:3]}, "event": ["a\x0cb", "c\u2028d", "e\x85f"],
            **{k: cols[k] for k in list(cols)[3:]}}
    m = read_maneuver_log(put(tmp_path, csv_of(cols).replace("a\x0cb", '"a\x0cb"')))
    assert m.text["event"] == ("a\x0cb", "c\u2028d", "e\x85f")
    again = read_maneuver_log(write_maneuver_log(tmp_path / "again.csv", m))
    assert again.column_order == m.column_order and again.column_order[2] == "event"
    assert again.text == m.text


def test_a_comment_that_would_read_back_as_metadata_is_refused_on_writing(tmp_path):
    """Writing the comment '# Note: gusty' would turn it into metadata; the writer says so."""
    m = read_maneuver_log(put(tmp_path, VALID))
    bad = Maneuver(m.name, m.t, m.channels, m.units, comments=("# Note: gusty",))
    with pytest.raises(ValueError, match="would read back as metadata"):
        write_maneuver_log(tmp_path / "x.csv", bad)


def test_load_aircraft_refuses_a_repeated_key(tmp_path):
    """A key given twice in one object is an error naming it (JSON would keep the second silently)."""
    d = aircraft_to_dict(builtin_aircraft())
    text = json.dumps(d).replace('"mass": ', '"mass": 1.0, "mass": ', 1)
    path = put(tmp_path, text, "ac.json")
    with pytest.raises(AircraftError, match="key 'mass' appears twice"):
        load_aircraft(path)


def test_trim_seconds_metadata_must_be_a_positive_number(tmp_path):
    """'# trim_seconds: soon' is refused naming its line; a valid value is used by Maneuver.trim_seconds."""
    refused(put(tmp_path, "# maneuver: x\n# trim_seconds: soon\n" + VALID), "trim_seconds", "positive", line=2)
    refused(put(tmp_path, "# trim_seconds: -1\n" + VALID, "b.csv"), "trim_seconds", line=1)
    assert read_maneuver_log(put(tmp_path, "# trim_seconds: 2.5\n" + VALID, "c.csv")).trim_seconds == 2.5
    assert read_maneuver_log(put(tmp_path, VALID, "d.csv")).trim_seconds == 2.0  # the documented default


def test_a_required_channel_that_is_mostly_empty_is_refused(tmp_path):
    """A required channel with more than half of its cells empty is refused naming the column."""
    cols = columns()
    cols["V"] = ["", "", "30.0"]
    refused(put(tmp_path, csv_of(cols)), "67%", "at most 50%", column="V")
    cols["V"] = ["", "31.0", "30.0"]
    assert np.isnan(read_maneuver_log(put(tmp_path, csv_of(cols), "ok.csv"))["V"][0])


def test_an_oversized_field_is_a_clean_error(tmp_path):
    """A binary-like blob in one giant field gives a LogError naming the file and line, not a csv error."""
    refused(put(tmp_path, "t,ax\n0," + "A" * 200_000 + "\n"), "not a readable CSV file", line=2)


def test_line_numbers_count_quoted_newlines(tmp_path):
    """A quoted newline inside a text cell does not shift the line reported for a later error."""
    cols = columns()
    cols["note"] = ['"first\nsecond"', "b", "c"]
    cols["t"] = ["0.0", "0.1", "0.1"]
    text = csv_of(cols)
    refused(put(tmp_path, text), "repeats", line=5, column="t")


@pytest.mark.parametrize("name", ["../../escaped", "a/b", "..", ".hidden", "x\\\\y"])
def test_a_maneuver_name_that_would_escape_the_results_folder_is_refused(tmp_path, name):
    """The '# maneuver:' name becomes a file name: separators, '..' and a leading dot are refused naming the line."""
    refused(put(tmp_path, f"# maneuver: {name}\n" + VALID), "maneuver name", line=1)
