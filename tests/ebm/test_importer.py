"""ebm.io.importer and `ebm import`: foreign recordings (MAT v5 and v7.3, whitespace ASCII, CSV) written here
the way their tools lay them out, imported through a mapping file, checked against SI values computed in the
test by hand, and read back with ebm's own log reader."""
from __future__ import annotations

import dataclasses
import json

import h5py
import numpy as np
import pytest
from scipy.io import savemat

from ebm.cli import main
from ebm.io import LogError, OutputExistsError
from ebm.io.formats import read_log
from ebm.io.importer import (
    ImportMapping,
    MappingError,
    import_file,
    load_mapping,
    parse_mapping,
    source_format,
    write_imported,
)

# the unit factors, written out here rather than taken from ebm.units
DEG, KT, FT, HPA = np.pi / 180.0, 1852.0 / 3600.0, 0.3048, 100.0
DT = 0.05  # [s] 20 Hz
COLUMNS = ["T", "AX", "AY", "AZ", "P", "Q", "R", "VT", "ALPHA", "BETA", "HP", "DE", "DAR", "DAL", "DR", "PS", "FN",
           "JUNK"]
UNITS_ROW = ["s", "m/s^2", "m/s^2", "m/s^2", "deg/s", "deg/s", "deg/s", "kt", "deg", "deg", "ft", "deg", "deg",
             "deg", "deg", "hPa", "N", "-"]
#: the log's channels in order: t, the mapped ones as the mapping lists them, then the kept unmapped FN
CHANNEL_ORDER = ["ax", "ay", "az", "p", "q", "r", "V", "alpha_boom", "beta_boom", "h", "de", "da", "dr", "ps", "FN"]

CHANNELS = """
[channels]
ax = { from = "AX", unit = "m/s^2" }
ay = { from = "AY", unit = "m/s^2" }
az = { from = "AZ", unit = "m/s^2" }
p = { from = "P", unit = "deg/s" }
q = { from = "Q", unit = "deg/s" }
r = { from = "R", unit = "deg/s" }
V = { from = "VT", unit = "kt" }
alpha_boom = { from = "ALPHA", unit = "deg", offset = 0.5 }
beta_boom = { from = "BETA", unit = "deg" }
h = { from = "HP", unit = "ft" }
de = { from = "DE", unit = "deg" }
da = { from = { DAR = 0.5, DAL = -0.5 }, unit = "deg" }
dr = { from = "DR", unit = "deg", sign = -1 }
ps = { from = "PS", unit = "hPa" }
"""


def recording(n=40, t0=10.0, seed=0) -> dict[str, np.ndarray]:
    """A recorder's columns in its own units (deg, deg/s, kt, ft, hPa), rounded to 6 decimals."""
    rng = np.random.default_rng(seed)
    cols = {
        "T": t0 + DT * np.arange(n), "AX": rng.normal(0.5, 0.1, n), "AY": rng.normal(0.0, 0.1, n),
        "AZ": rng.normal(-9.8, 0.1, n), "P": rng.normal(0.0, 5.0, n), "Q": rng.normal(0.0, 5.0, n),
        "R": rng.normal(0.0, 5.0, n), "VT": rng.normal(120.0, 1.0, n), "ALPHA": rng.normal(4.0, 1.0, n),
        "BETA": rng.normal(0.0, 1.0, n), "HP": rng.normal(5000.0, 10.0, n), "DE": rng.normal(-2.0, 1.0, n),
        "DAR": rng.normal(1.0, 1.0, n), "DAL": rng.normal(-1.0, 1.0, n), "DR": rng.normal(0.0, 1.0, n),
        "PS": rng.normal(850.0, 1.0, n), "FN": rng.normal(3000.0, 10.0, n), "JUNK": np.full(n, 2514.0),
    }
    return {k: np.round(v, 6) for k, v in cols.items()}


def truth(c) -> dict[str, np.ndarray]:
    """The SI samples the mapping above makes of ``c``, by hand."""
    return {
        "t": c["T"], "ax": c["AX"], "ay": c["AY"], "az": c["AZ"], "p": c["P"] * DEG, "q": c["Q"] * DEG,
        "r": c["R"] * DEG, "V": c["VT"] * KT, "alpha_boom": (c["ALPHA"] + 0.5) * DEG, "beta_boom": c["BETA"] * DEG,
        "h": c["HP"] * FT, "de": c["DE"] * DEG, "da": 0.5 * (c["DAR"] - c["DAL"]) * DEG, "dr": -c["DR"] * DEG,
        "ps": c["PS"] * HPA, "FN": c["FN"],
    }


def array(c) -> np.ndarray:
    return np.column_stack([c[k] for k in COLUMNS])


def concat(*recs):
    return {k: np.concatenate([r[k] for r in recs]) for k in COLUMNS}


def mapping_text(source='columns = ' + json.dumps(COLUMNS), top="", time='from = "T"\nunit = "s"', extra="",
                 channels=CHANNELS, metadata="trim_seconds = 0.5") -> str:
    return (f'version = 1\nkeep_unmapped = true\ndrop = ["JUNK"]\n{top}\n[source]\n{source}\n\n[time]\n{time}\n\n'
            f"[metadata]\n{metadata}\n{channels}\n{extra}")


def write_mapping(tmp_path, text=None, name="map.toml", **kw):
    path = tmp_path / name
    path.write_text(text if text is not None else mapping_text(**kw), encoding="utf-8")
    return path


def mapping(tmp_path, **kw) -> ImportMapping:
    return load_mapping(write_mapping(tmp_path, **kw))


def write_ascii(path, c, header=()):
    lines = list(header) + [" ".join(f"{c[k][i]:.17g}" for k in COLUMNS) for i in range(len(c["T"]))]
    path.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))
    return path


def write_mat73(path, variables, userblock=True):
    """A MATLAB v7.3 file as MATLAB writes it: HDF5, each array stored transposed (an N x 18 array is an 18 x N
    dataset, an N x 1 vector 1 x N) with the attribute MATLAB_class, behind a 512-byte header block."""
    with h5py.File(path, "w", userblock_size=512 if userblock else 0) as f:
        for name, a in variables.items():
            if isinstance(a, str):  # MATLAB text: uint16 characters
                d = f.create_dataset(name, data=np.array([[ord(ch)] for ch in a], dtype=np.uint16))
                d.attrs["MATLAB_class"] = np.bytes_("char")
                continue
            a = np.asarray(a, dtype=float)
            a = a.reshape(-1, 1) if a.ndim == 1 else a
            d = f.create_dataset(name, data=a.T)
            d.attrs["MATLAB_class"] = np.bytes_("double")
    if userblock:
        head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
        with open(path, "r+b") as fh:
            fh.write(head.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM")
    return path


def check(m, c, tmp_path, rows=slice(None)):
    """``m`` holds the hand-computed SI samples of ``c`` (rows), and reads back from its file the same."""
    exp = truth(c)
    assert list(m.channels) == CHANNEL_ORDER
    for k, v in exp.items():
        np.testing.assert_allclose(m[k], v[rows], rtol=1e-13, atol=0, err_msg=k)
    assert m.units["ps"] == "Pa" and m.units["FN"] == "" and m.units["p"] == "rad/s" and m.units["V"] == "m/s"
    assert "JUNK" not in m
    out = tmp_path / "back"
    (path,) = write_imported([m], out, force=True)
    back = read_log(path)
    assert back.name == m.name and dict(back.metadata) == dict(m.metadata)
    assert np.array_equal(back.t, m.t)
    assert list(back.channels) == list(m.channels) and dict(back.units) == dict(m.units)
    for k in m.channels:
        assert np.array_equal(back[k], m[k], equal_nan=True), k


# ---------------------------------------------------------------------------
# the source formats


def test_mat5_two_dimensional_array(tmp_path):
    c = recording()
    src = tmp_path / "flight7.mat"
    savemat(src, {"flight7": array(c), "fs": 20.0, "pilot": "JD"})  # the only 2-D variable is the table
    (m,) = import_file(src, mapping(tmp_path))
    check(m, c, tmp_path)
    assert m.name == "flight7"
    assert dict(m.metadata) == {"maneuver": "flight7", "source": "flight7.mat", "source_variable": "flight7",
                                "mapping": "map.toml", "trim_seconds": "0.5"}


def test_mat5_one_vector_per_channel(tmp_path):
    c = recording(seed=1)
    src = tmp_path / "vectors.mat"
    savemat(src, {k: v for k, v in c.items()}, oned_as="column")
    (m,) = import_file(src, mapping(tmp_path, source='format = "mat"'))
    check(m, c, tmp_path)
    assert "source_variable" not in m.metadata


def test_mat73_array_behind_its_header_block(tmp_path):
    c = recording(seed=2)
    src = write_mat73(tmp_path / "v73.mat", {"rec": array(c), "note": "ground run"})
    assert src.read_bytes().startswith(b"MATLAB 7.3") and source_format(src.read_bytes()) == "mat73"
    (m,) = import_file(src, mapping(tmp_path))
    check(m, c, tmp_path)
    assert m.metadata["source_variable"] == "rec"


def test_mat73_one_vector_per_channel_without_header_block(tmp_path):
    c = recording(seed=3)
    src = write_mat73(tmp_path / "v73vec.mat", c, userblock=False)
    (m,) = import_file(src, mapping(tmp_path, source='format = "mat"'))
    check(m, c, tmp_path)


def test_format_told_by_content_not_name(tmp_path):
    c = recording(seed=4)
    src = tmp_path / "looks_like.csv"
    savemat(src, {"x": array(c)})
    (m,) = import_file(src, mapping(tmp_path))
    check(m, c, tmp_path)


def test_whitespace_ascii_without_header(tmp_path):
    c = recording(seed=5)
    src = write_ascii(tmp_path / "plain.asc", c, header=["% written by the recorder", ""])
    (m,) = import_file(src, mapping(tmp_path))
    check(m, c, tmp_path)


def test_whitespace_ascii_with_header_lines(tmp_path):
    c = recording(seed=6)
    header = ["Data file: /data/f623, qst01", "18 variables, 40 values each", "   ".join(COLUMNS),
              "   ".join(UNITS_ROW[:-1] + ["\u00b0K"]), ""]  # a Latin-1 degree sign in the units line
    src = write_ascii(tmp_path / "with_header.asc", c, header)
    (m,) = import_file(src, mapping(tmp_path, source="header_line = 3\nunits_line = 4"))
    check(m, c, tmp_path)


def test_csv_with_units_row_and_an_empty_cell(tmp_path):
    c = recording(seed=7)
    rows = [",".join(COLUMNS), ",".join(UNITS_ROW)]
    for i in range(len(c["T"])):
        rows.append(",".join("" if (k == "Q" and i == 3) else f"{c[k][i]:.17g}" for k in COLUMNS))
    src = tmp_path / "log.csv"
    src.write_text("\n".join(rows) + "\n", encoding="utf-8")
    (m,) = import_file(src, mapping(tmp_path, source="header_line = 1\nunits_line = 2"))
    assert np.isnan(m["q"][3])  # an empty cell: a missing sample
    c["Q"][3] = np.nan
    check(m, c, tmp_path)


def test_json_mapping_imports_as_the_toml_one(tmp_path):
    import tomllib

    c = recording(seed=8)
    src = tmp_path / "j.mat"
    savemat(src, {"j": array(c)})
    as_dict = tomllib.loads(mapping_text())
    jpath = tmp_path / "map.json"
    jpath.write_text(json.dumps(as_dict), encoding="utf-8")
    (a,) = import_file(src, load_mapping(jpath))
    (b,) = import_file(src, mapping(tmp_path))
    assert a.metadata["mapping"] == "map.json"
    for k in b.channels:
        assert np.array_equal(a[k], b[k])
    assert isinstance(parse_mapping(as_dict, "x.toml"), ImportMapping)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a_map = load_mapping(jpath)
        a_map.controls = ("de",)


# ---------------------------------------------------------------------------
# splitting, overrides, unmapped columns


def test_split_on_a_time_jump_into_named_maneuvers(tmp_path):
    first, second = recording(40, 10.0, seed=9), recording(30, 40.0, seed=10)
    src = tmp_path / "pair.mat"
    savemat(src, {"pair": array(concat(first, second))})
    mp = mapping(tmp_path, time='from = "T"\nsplit_gap_seconds = 1.0\nnames = ["{stem}-ail", "{stem}-rud"]')
    a, b = import_file(src, mp)
    assert (a.name, b.name) == ("pair-ail", "pair-rud")
    assert (a.metadata["source_rows"], b.metadata["source_rows"]) == ("1-40", "41-70")
    assert a.t[0] == 10.0 and b.t[0] == 40.0 and (a.n, b.n) == (40, 30)
    check(a, first, tmp_path)
    check(b, second, tmp_path)
    # without names: {stem}-1, {stem}-2
    mp = mapping(tmp_path, time='from = "T"\nsplit_gap_seconds = 1.0')
    assert [m.name for m in import_file(src, mp)] == ["pair-1", "pair-2"]


def test_time_jump_without_split_is_refused(tmp_path):
    src = tmp_path / "pair.mat"
    savemat(src, {"pair": array(concat(recording(40, 10.0), recording(30, 40.0, seed=1)))})
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path))
    msg = str(e.value)
    assert str(src) in msg and "row 41" in msg and "jumps" in msg and "split_gap_seconds" in msg


def test_split_rows_and_the_names_count(tmp_path):
    c = recording(50, 0.0, seed=11)
    src = write_ascii(tmp_path / "rows.asc", c)
    a, b = import_file(src, mapping(tmp_path, time='from = "T"\nsplit_rows = [21]\nnames = ["x", "y"]'))
    assert (a.n, b.n, b.t[0]) == (20, 30, 20 * DT)
    np.testing.assert_allclose(b["p"], c["P"][20:] * DEG, rtol=1e-13)
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path, time='from = "T"\nsplit_rows = [21]\nnames = ["x"]'))
    assert str(src) in str(e.value) and "2 parts" in str(e.value) and "time.names" in str(e.value)


def test_per_file_overrides_first_match_wins(tmp_path):
    c = recording(seed=12)
    a = write_ascii(tmp_path / "a_1.asc", c)
    in_m = dict(c, HP=c["HP"] * FT)  # this recorder logs the altitude in m
    b = write_ascii(tmp_path / "b_1.asc", in_m)
    extra = """
[[files]]
match = "b_*.asc"
channels.h = { from = "HP", unit = "m" }
metadata.trim_seconds = 2.0

[[files]]
match = "b_1*"
channels.h = { from = "HP", unit = "km" }
"""
    mp = mapping(tmp_path, extra=extra)
    (ma,) = import_file(a, mp)
    (mb,) = import_file(b, mp)
    check(ma, c, tmp_path)
    check(mb, c, tmp_path)
    assert ma.trim_seconds == 0.5 and mb.trim_seconds == 2.0
    assert mp.rules_for("b_1.asc").where == "files[1]" and mp.rules_for("a_1.asc").where == ""


def test_keep_unmapped_and_drop(tmp_path):
    c = recording(seed=13)
    src = write_ascii(tmp_path / "k.asc", c)
    (m,) = import_file(src, load_mapping(write_mapping(tmp_path, mapping_text().replace(
        "keep_unmapped = true", "keep_unmapped = false"))))
    assert "FN" not in m and "JUNK" not in m
    (m,) = import_file(src, load_mapping(write_mapping(tmp_path, mapping_text().replace(
        'drop = ["JUNK"]', "drop = []"))))
    assert np.array_equal(m["JUNK"], c["JUNK"]) and m.units["JUNK"] == ""


def test_unmapped_column_named_like_a_canonical_channel(tmp_path):
    c = recording(seed=14)
    names = [("alpha_x" if k == "JUNK" else k) for k in COLUMNS]
    src = tmp_path / "canon.csv"
    src.write_text(",".join(names) + "\n" + "\n".join(",".join(f"{c[k][i]:.17g}" for k in COLUMNS)
                                                      for i in range(len(c["T"]))), encoding="utf-8")
    text = mapping_text(source="header_line = 1").replace('drop = ["JUNK"]', "drop = []")
    with pytest.raises(LogError) as e:
        import_file(src, load_mapping(write_mapping(tmp_path, text)))
    msg = str(e.value)
    assert str(src) in msg and "'alpha_x'" in msg and "canonical channel" in msg and "drop" in msg
    (m,) = import_file(src, load_mapping(write_mapping(tmp_path, text.replace("drop = []", 'drop = ["alpha_x"]'))))
    assert "alpha_x" not in m
    # a control the mapping declares is canonical too
    text = mapping_text(top='controls = ["de", "da", "dr", "dsp"]').replace('drop = ["JUNK"]', 'drop = ["FN"]')
    text = text.replace("[channels]", '[channels]\ndsp = { from = "JUNK", unit = "deg" }')
    (m,) = import_file(write_ascii(tmp_path / "sp.asc", c), load_mapping(write_mapping(tmp_path, text)))
    assert m.control_names == ("de", "da", "dr", "dsp") and "dsp" in m.controls and m.units["dsp"] == "rad"
    np.testing.assert_allclose(m["dsp"], 2514.0 * DEG, rtol=1e-13)


# ---------------------------------------------------------------------------
# what the mapping refuses (the message names the mapping file and the key path)


@pytest.mark.parametrize("edit, key, words", [
    (('p = { from = "P", unit = "deg/s" }', 'p = { from = "P", units = "deg/s" }'), "channels.p.units",
     "did you mean 'unit'"),
    (("[channels]", "[chanels]"), "chanels", "did you mean 'channels'"),
    (("DAR = 0.5", "DAR = 'x'"), "channels.da.from.DAR", "= 'x': must be a number"),
    (('unit = "deg/s" }', 'unit = "m" }'), "channels.p.unit", "length unit, expected angular rate"),
    (('p = { from = "P", unit = "deg/s" }', 'p = { from = "P" }'), "channels.p", "needs a unit"),
    (("sign = -1", "sign = 2"), "channels.dr.sign", "must be +1 or -1"),
    (('h = { from = "HP", unit = "ft" }', ""), "channels", "missing required channel: h"),
    (('from = "AX"', 'from = "AXX"'), "channels.ax.from", "no column 'AXX' in source.columns (did you mean 'AX'?)"),
    (("trim_seconds = 0.5", 'maneuver = "m1"'), "metadata.maneuver", "time.names"),
    (("trim_seconds = 0.5", "trim_seconds = -1"), "metadata.trim_seconds", "must be > 0"),
    (("version = 1", "version = 2"), "version", "mapping version 1"),
    (('from = "T"', 'from = "T"\nsample_rate_hz = 20'), "time", "not both"),
    (('from = "T"', 'from = "T"\nnames = ["{stem}-{part}"]'), "time.names[1]", "{part}"),
    (('drop = ["JUNK"]', 'drop = ["DR"]'), "drop", "channels.dr uses it"),
    (("[channels]", "[channels]\nkeep_unmapped = false"), "channels.keep_unmapped", "top-level key"),
    (('[source]\n', '[source]\nformat = "xls"\n'), "source.format", "auto, mat, ascii, csv"),
])
def test_mapping_refusals(tmp_path, edit, key, words):
    text = mapping_text()
    assert edit[0] in text
    path = write_mapping(tmp_path, text.replace(edit[0], edit[1], 1))
    with pytest.raises(MappingError) as e:
        load_mapping(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and key in msg and words in msg, msg
    assert e.value.key.startswith(key.split("[")[0])


def test_mapping_refuses_a_column_named_twice_in_one_channel(tmp_path):
    import tomllib

    as_dict = tomllib.loads(mapping_text())
    text = json.dumps(as_dict).replace('"DAR": 0.5', '"DAR": 0.5, "DAR": 0.25')
    path = tmp_path / "twice.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(MappingError) as e:
        load_mapping(path)
    assert str(e.value) == f"{path}: channels.da.from: the column 'DAR' is named twice"
    path = write_mapping(tmp_path, mapping_text().replace("DAR = 0.5", "DAR = 0.5, DAR = 0.25"))
    with pytest.raises(MappingError) as e:
        load_mapping(path)
    assert str(e.value).startswith(f"{path}: not valid TOML") and "key given twice" in str(e.value)


def test_mapping_needs_a_known_suffix_and_an_override_is_checked_whole(tmp_path):
    with pytest.raises(MappingError, match="TOML .* or JSON"):
        load_mapping(write_mapping(tmp_path, name="map.yaml"))
    path = write_mapping(tmp_path, extra='[[files]]\nmatch = "x*"\nsource.columns = ["T", "AX"]\n')
    with pytest.raises(MappingError) as e:
        load_mapping(path)
    assert "files[1]" in str(e.value) and "no column 'AY'" in str(e.value)


# ---------------------------------------------------------------------------
# what the source files are refused for (the message names the file and the variable or column)


def test_missing_variable_with_suggestion(tmp_path):
    src = tmp_path / "v.mat"
    savemat(src, {"flight": array(recording())})
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path, source='variable = "fligth"\ncolumns = ' + json.dumps(COLUMNS)))
    msg = str(e.value)
    assert str(src) in msg and "no variable 'fligth'" in msg and "did you mean 'flight'" in msg
    assert "flight (40x18 float64)" in msg


def test_auto_variable_needs_exactly_one_array(tmp_path):
    src = tmp_path / "two.mat"
    savemat(src, {"a": array(recording()), "b": array(recording(seed=1))})
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path))
    msg = str(e.value)
    assert str(src) in msg and "exactly one 2-D numeric variable" in msg and "a (40x18" in msg


def test_missing_column_in_a_file_names_what_it_has(tmp_path):
    c = recording()
    src = tmp_path / "vec.mat"
    savemat(src, {("ALPH" if k == "ALPHA" else k): v for k, v in c.items()}, oned_as="column")
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path, source='format = "mat"'))
    msg = str(e.value)
    assert str(src) in msg and "no variable 'ALPHA'" in msg and "channels.alpha_boom.from" in msg
    assert "did you mean 'ALPH'" in msg and "T, AX, AY" in msg


def test_column_count_differs(tmp_path):
    c = recording()
    src = tmp_path / "narrow.mat"
    savemat(src, {"n": array(c)[:, :-1]})
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path))
    msg = str(e.value)
    assert str(src) in msg and "variable 'n' is 40x17: 17 columns" in msg and "names 18" in msg
    savemat(src, {"n": array(c).T})
    with pytest.raises(LogError, match="rows must be samples"):
        import_file(src, mapping(tmp_path))
    asc = write_ascii(tmp_path / "short.asc", c)
    lines = asc.read_text().splitlines()
    lines[5] = " ".join(lines[5].split()[:-1])
    asc.write_text("\n".join(lines))
    with pytest.raises(LogError) as e:
        import_file(asc, mapping(tmp_path))
    assert f"{asc}, line 6: 17 fields" in str(e.value)


def test_non_numeric_data_line(tmp_path):
    asc = write_ascii(tmp_path / "text.asc", recording())
    lines = asc.read_text().splitlines()
    cells = lines[7].split()
    cells[4] = "n/a"
    lines[7] = " ".join(cells)
    asc.write_text("\n".join(lines))
    with pytest.raises(LogError) as e:
        import_file(asc, mapping(tmp_path))
    assert str(e.value) == f"{asc}, line 8, column 'P': 'n/a' is not a number"


def test_nan_time_is_refused(tmp_path):
    c = recording()
    c["T"][12] = np.nan
    src = tmp_path / "nan.mat"
    savemat(src, {"x": array(c)})
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path))
    assert str(e.value).startswith(f"{src}, variable 'x', row 13, column 'T': the time is nan")


def test_irregular_sampling_within_a_part_and_time_going_back(tmp_path):
    c = recording()
    c["T"][20:] += 0.03  # one interval of 1.6 steps: no whole number of samples missing
    asc = write_ascii(tmp_path / "jitter.asc", c)
    with pytest.raises(LogError) as e:
        import_file(asc, mapping(tmp_path, time='from = "T"\nsplit_gap_seconds = 1.0'))
    assert str(e.value).startswith(f"{asc}, line 21, column 't'") and "sampling must be regular" in str(e.value)
    c = recording()
    c["T"][20] = c["T"][19]
    asc = write_ascii(tmp_path / "repeat.asc", c)
    with pytest.raises(LogError) as e:
        import_file(asc, mapping(tmp_path))
    assert str(e.value).startswith(f"{asc}, line 21, column 't'") and "repeats" in str(e.value)


def test_declared_format_contradicted_by_the_content(tmp_path):
    src = tmp_path / "x.csv"
    savemat(src, {"x": array(recording())})
    with pytest.raises(LogError) as e:
        import_file(src, mapping(tmp_path, source='format = "csv"\ncolumns = ' + json.dumps(COLUMNS)))
    assert str(src) in str(e.value) and "is a MATLAB file" in str(e.value)


def test_write_imported_refuses_existing_files(tmp_path):
    src = tmp_path / "w.mat"
    savemat(src, {"w": array(recording())})
    ms = import_file(src, mapping(tmp_path))
    out = tmp_path / "out"
    write_imported(ms, out)
    with pytest.raises(OutputExistsError, match="w.csv"):
        write_imported(ms, out)
    assert write_imported(ms, out, force=True) == [out / "w.csv"]
    with pytest.raises(ValueError, match="w.csv from w.mat, w.mat: more than one"):
        write_imported(ms + ms, tmp_path / "other")


def test_header_line_past_the_end_counts_the_lines_a_reader_sees(tmp_path):
    """A file of 3 lines, each ending in a newline, has 3 lines: a header_line 4 is past its end."""
    src = tmp_path / "short.asc"
    src.write_text("1 2 3\n4 5 6\n7 8 9\n", encoding="utf-8")
    with pytest.raises(LogError, match="header_line = 4 .* but the file has 3 lines"):
        import_file(src, mapping(tmp_path, source="header_line = 4"))


# ---------------------------------------------------------------------------
# the command


def test_cli_import(tmp_path, capsys):
    c = recording()
    folder = tmp_path / "flights"
    folder.mkdir()
    savemat(folder / "good.mat", {"good": array(c)})
    bad = write_ascii(folder / "bad.asc", {**c, "JUNK": c["JUNK"]})
    bad.write_text("\n".join(" ".join(line.split()[:-2]) for line in bad.read_text().splitlines()))
    (folder / "notes.md").write_text("not a recording")
    mp = write_mapping(tmp_path)
    out = tmp_path / "logs"
    assert main(["import", "--map", str(mp), str(folder), "--out", str(out)]) == 1
    cap = capsys.readouterr()
    refused = [line for line in cap.err.splitlines() if line.startswith("ebm import:")]
    assert len(refused) == 1 and str(bad) in refused[0] and "16 fields" in refused[0]
    assert "good" in cap.out and "40" in cap.out and "good.mat rows 1-40" in cap.out
    assert sorted(p.name for p in out.iterdir()) == ["good.csv"]
    check(read_log(out / "good.csv"), c, tmp_path)
    # again: the log exists
    assert main(["import", "--map", str(mp), str(folder / "good.mat"), "--out", str(out)]) == 1
    assert "--force" in capsys.readouterr().err
    assert main(["import", "--map", str(mp), str(folder / "good.mat"), "--out", str(out), "--force"]) == 0
    # bad usage
    with pytest.raises(SystemExit) as e:
        main(["import", str(folder / "good.mat"), "--out", str(out)])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["import", "--map", str(mp), str(tmp_path / "missing.mat"), "--out", str(out)])
    assert e.value.code == 2
    # a broken mapping: one line, status 1
    broken = write_mapping(tmp_path, mapping_text().replace("unit = \"kt\"", "unit = \"knots\""), name="broken.toml")
    assert main(["import", "--map", str(broken), str(folder / "good.mat"), "--out", str(out)]) == 1
    assert f"{broken}: channels.V.unit = 'knots'" in capsys.readouterr().err


def test_cli_help_explains_the_mapping(capsys):
    with pytest.raises(SystemExit):
        main(["import", "--help"])
    text = capsys.readouterr().out
    assert "docs/import.md" in text and "[channels]" in text and "split_gap_seconds" in text
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "import     import foreign" in capsys.readouterr().out
