"""Writes the bad-input corpus of ``tests/data/bad`` (issue 10) and its ``cases.json``:

    .venv/bin/python tests/data/bad/make_corpus.py

Each case is a file and the error it must produce (a piece of the message; null: the file is valid and
must be accepted).  The logs are variations of 2 s of one simulated maneuver (seed 0), the aircraft files
of the built-in Schweizer 2-32's.  The files are committed; this script says how they were made.
"""
from __future__ import annotations

import copy
import gzip
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from ebm.aircraft import aircraft_to_dict  # noqa: E402
from ebm.builtin_aircraft import builtin_aircraft  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from ebm.io import format_maneuver_log  # noqa: E402

out = HERE
cases = []
log = simulate_campaign(n_maneuvers=1, seed=0, maneuver_seconds=2.0, trim_seconds=1.0).maneuvers[0].log
src = format_maneuver_log(log).splitlines()
meta = [line for line in src if line.startswith("#")]
header = [line for line in src if not line.startswith("#")][0]
rows = [line for line in src if not line.startswith("#")][1:42]
cols = header.split(",")


def csv(h=header, r=rows, m=meta):
    return "\n".join(m + [h] + r) + "\n"


def setcol(name, fn, r=rows):
    i = [c.split(" [")[0] for c in cols].index(name)
    out = []
    for k, line in enumerate(r):
        f = line.split(",")
        f[i] = fn(k, f[i])
        out.append(",".join(f))
    return out


def add(name, content, error, kind="log"):
    """One case: the file ``name`` with ``content`` (a log's maneuver named after the file)."""
    if kind == "log":
        own = f"# maneuver: {Path(name).stem}"
        content = (content.replace(f"# maneuver: {log.name}", own) if isinstance(content, str)
                   else content.replace(f"# maneuver: {log.name}".encode(), own.encode()))
    p = out / name
    (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    cases.append({"file": name, "kind": kind, "error": error})


add("good.csv", csv(), None)
add("missing-time.csv", csv(h=header.replace("t [s],", "time [s],")), "missing required channel: t")
add("missing-q.csv", csv(h=",".join(c for c in cols if not c.startswith("q [")),
                         r=[",".join(f for j, f in enumerate(line.split(",")) if not cols[j].startswith("q [")) for line in rows]),
    "missing required channel: q")
add("misspelled-airspeed.csv", csv(h=header.replace("V [m/s]", "Vtrue [m/s]")), "missing required channel: V")
add("control-missing.csv", csv(h=header.replace("de [rad]", "dx [rad]")), "missing required channel: de")
add("unknown-unit.csv", csv(h=header.replace("V [m/s]", "V [furlong/fortnight]")), "unknown unit 'furlong/fortnight'")
add("no-unit-means-si.csv", csv(h=header.replace("V [m/s]", "V")), None)
add("degrees-as-radians.csv", csv(r=setcol("alpha_r", lambda k, v: str(float(v) * 57.3 + 5.0))), "it looks like degrees")
add("nan-token.csv", csv(r=setcol("q", lambda k, v: "nan" if k == 5 else v)), "'nan' is not a finite number")
add("inf-token.csv", csv(r=setcol("q", lambda k, v: "inf" if k == 5 else v)), "'inf' is not a finite number")
add("duplicated-time.csv", csv(r=setcol("t", lambda k, v: rows[2].split(",")[0] if k == 3 else v)), "repeats the previous sample")
add("decreasing-time.csv", csv(r=setcol("t", lambda k, v: str(2.0 - float(v)))), "is earlier than the previous sample")
add("irregular-sampling.csv", csv(r=setcol("t", lambda k, v: str(float(v) + (0.03 if k == 10 else 0.0)))),
    "sampling must be regular")
add("single-row.csv", csv(r=rows[:1]), "has 1 data row")
add("header-only.csv", csv(r=[]), "has 0 data rows")
add("empty.csv", b"", "the file is empty")
add("binary-garbage.csv", bytes(range(256)) * 4, "holds binary data")
add("gzip-compressed.csv", gzip.compress(csv().encode(), mtime=0), "holds binary data")
add("latin1.csv", ("# description: caf\xe9\n" + csv()).encode("latin-1"), "is not UTF-8 text")
add("semicolon-delimiter.csv", csv(h=header.replace(",", ";"), r=[line.replace(",", ";") for line in rows]),
    "separated by semicolons")
add("tab-delimiter.csv", csv(h=header.replace(",", "\t"), r=[line.replace(",", "\t") for line in rows]), "separated by tabs")
add("byte-order-mark.csv", b"\xef\xbb\xbf" + csv().encode(), None)
add("crlf-lines.csv", csv().replace("\n", "\r\n"), None)
add("formula-injection.csv", csv(r=setcol("q", lambda k, v: "=cmd|' /C calc'!A0" if k == 2 else v)), "is not a number")
add("text-in-number.csv", csv(r=setcol("V", lambda k, v: "fast" if k == 7 else v)), "'fast' is not a number")
add("short-row.csv", csv(r=rows[:5] + [",".join(rows[5].split(",")[:-3])] + rows[6:]), "fields, the header has")
add("long-row.csv", csv(r=rows[:5] + [rows[5] + ",1.0"] + rows[6:]), "fields, the header has")
add("duplicate-column.csv", csv(h=header + ",q [rad/s]", r=[line + ",0.0" for line in rows]), "the column name appears twice")
add("bad-metadata.csv", "# trim_seconds: soon\n" + csv(m=[line for line in meta if "trim_seconds" not in line]),
    "trim_seconds = 'soon'")

# the same faults in the other two log formats: the columns of a CSV case, written as MATLAB and as Parquet
def columns_of(text):
    """(metadata, [(name, unit, values)]) of a CSV case, read loosely (what the file says, checked by nobody)."""
    lines = text.splitlines()
    md = dict(line[1:].split(":", 1) for line in lines if line.startswith("#") and ":" in line)
    md = {k.strip(): v.strip() for k, v in md.items()}
    body = [line for line in lines if not line.startswith("#")]
    names = body[0].split(",")
    data = [line.split(",") for line in body[1:]]
    out = []
    for j, h in enumerate(names):
        name, _, unit = h.partition(" [")
        cells = [r[j] for r in data]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            values = cells
        out.append((name, unit.rstrip("]"), values))
    return md, out


def as_mat(text, name):
    import io

    import numpy as np
    from scipy.io import savemat

    md, cols = columns_of(text)
    md["maneuver"] = name
    d = {n: (np.asarray(v, float) if all(isinstance(x, float) for x in v) else np.array(v, dtype=object))
         for n, _, v in cols}
    d["units"] = {n: u for n, u, _ in cols if u}
    d["metadata"] = md
    buf = io.BytesIO()
    savemat(buf, d, oned_as="column", long_field_names=True)
    data = buf.getvalue()  # its 116-byte text header holds the time of writing: fixed, so the bytes repeat
    return b"MATLAB 5.0 MAT-file, written by tests/data/bad/make_corpus.py".ljust(116) + data[116:]


def as_parquet(text, name):
    import pyarrow as pa
    import pyarrow.parquet as pq

    md, cols = columns_of(text)
    md["maneuver"] = name
    arrays = [pa.array(v, pa.float64() if all(isinstance(x, float) for x in v) else pa.string()) for _, _, v in cols]
    fields = [pa.field(f"{n} [{u}]" if u else n, a.type) for (n, u, _), a in zip(cols, arrays)]
    buf = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=md)), buf)
    return buf.getvalue().to_pybytes()


BOTH_FORMATS = {c["file"]: c["error"] for c in cases if c["error"] is not None and c["file"].removesuffix(".csv") in (
    "missing-time", "missing-q", "misspelled-airspeed", "control-missing", "unknown-unit", "degrees-as-radians",
    "inf-token", "duplicated-time", "decreasing-time", "irregular-sampling", "single-row", "text-in-number")}
# where the binary formats word it otherwise (a whole column of text, a sample count rather than rows)
OTHER_WORDING = {"inf-token": "row 6, column 'q': inf is not a finite number", "single-row": "has 1 sample",
                 "text-in-number": "column 'V': holds text"}
for name, error in BOTH_FORMATS.items():
    text = (out / name).read_text()
    stem = name.removesuffix(".csv")
    error = OTHER_WORDING.get(stem, error)
    add(f"{stem}.mat", as_mat(text, f"{stem}-mat"), error)
    add(f"{stem}.parquet", as_parquet(text, f"{stem}-parquet"), error)
add("good.mat", as_mat((out / "good.csv").read_text(), "good-mat"), None)
add("good.parquet", as_parquet((out / "good.csv").read_text(), "good-parquet"), None)
good_parquet = as_parquet((out / "good.csv").read_text(), "truncated")
add("truncated.parquet", good_parquet[: len(good_parquet) // 2] + good_parquet[-8:], "not a readable Parquet file")
add("hdf5-v73.mat", b"\x89HDF\r\n\x1a\n" + bytes(512), "v7.3")

base = aircraft_to_dict(builtin_aircraft())


def add_aircraft(name, mutate, error):
    d = copy.deepcopy(base)
    content = mutate(d)
    text = content if isinstance(content, (str, bytes)) else json.dumps(d, indent=1)
    add(name, text, error, kind="aircraft")


def setp(path, value):
    def f(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        o[path[-1]] = value
    return f
def delp(path):
    def f(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        del o[path[-1]]
    return f
add_aircraft("aircraft-good.json", lambda d: None, None)
add_aircraft("aircraft-singular-inertia.json", setp(["inertia"], {"Ixx": 100.0, "Iyy": 200.0, "Izz": 100.0, "Ixz": 100.0}),
             "not positive definite")
add_aircraft("aircraft-negative-mass.json", setp(["mass"], -600.0), "mass = -600.0: must be > 0")
add_aircraft("aircraft-unknown-key.json", setp(["wingspan"], 15.0), "unknown key 'wingspan'")
add_aircraft("aircraft-vane-without-position.json", delp(["sensors", "vanes", "alpha_r", "position"]),
             "sensors.vanes.alpha_r.position")
add_aircraft("aircraft-accelerometer-without-position.json", delp(["sensors", "accelerometer", "position"]),
             "sensors.accelerometer.position")
add_aircraft("aircraft-not-json.json", lambda d: "{ mass: 600, ", "not valid JSON")
add_aircraft("aircraft-wrong-version.json", setp(["version"], 7), "version = 7")
add_aircraft("aircraft-string-mass.json", setp(["mass"], "heavy"), "mass = 'heavy': must be a number")
add_aircraft("aircraft-negative-sigma.json", setp(["sensors", "gyro", "sigma"], -0.01), "sensors.gyro.sigma = -0.01: must be > 0")

(out / "cases.json").write_text(json.dumps(cases, indent=1) + "\n")
print(f"{len(cases)} cases in {out}")
