"""Files: Maneuver log v1 (CSV), Aircraft file v1 (JSON) and CSV tables.

Maneuver log v1 (DESIGN.md): UTF-8, comma-separated, one header row, one row
per sample, time strictly increasing.  Lines before the header starting with
``#`` are metadata ``# key: value``; other ``#`` lines are comments.  A column
is a canonical name optionally followed by a unit in brackets
(``alpha_r [deg]``); with no unit its SI unit holds.  Extra channels are kept.

Refusals name the file, the line and the column.  Two decisions the contract
leaves open:

* An **empty cell** is a missing sample (NaN inside): allowed in measurement
  channels and extra channels, refused in ``t`` and the controls; a required
  measurement channel may miss at most half of its samples.  The tokens
  ``nan`` / ``inf`` are refused in canonical channels: they come from a faulty
  conversion, not from a sensor.
* A leading UTF-8 byte-order mark is accepted and dropped.
"""
from __future__ import annotations

import csv
import difflib
import io as _io
import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from ..aircraft import Aircraft, AircraftError, aircraft_from_dict, aircraft_to_dict
from ..builtin_aircraft import BUILTIN_AIRCRAFT, builtin_aircraft
from ..maneuver import (
    BASE_CONTROLS,
    REQUIRED_CHANNELS,
    Maneuver,
    channel_quantity,
    is_vane,
)
from ..units import SI_UNIT, UNITS, UnitError, lookup

__all__ = [
    "LogError",
    "read_maneuver_log",
    "parse_maneuver_log",
    "write_maneuver_log",
    "format_maneuver_log",
    "load_aircraft",
    "parse_aircraft",
    "resolve_aircraft",
    "write_aircraft",
    "write_inputs",
    "write_diagnosis",
    "write_report",
    "read_inputs",
    "jsonable",
    "write_json",
    "write_table",
    "write_campaign",
    "write_smoothed",
    "format_smoothed",
    "format_innovations",
    "write_innovations",
    "refuse_existing",
    "write_run",
    "write_figures",
    "coefficients_table",
    "coefficients_csv",
    "validation_csv",
    "maneuver_from_columns",
    "split_column_name",
    "check_channels",
    "validation_table",
    "load_model",
    "read_table",
    "OutputExistsError",
]

_HEADER_RE = re.compile(r"^\s*([^\[\]]*?)\s*(?:\[\s*([^\[\]]*?)\s*\])?\s*$")
_META_RE = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_.\-]*)\s*:\s?(.*)$")
#: A maneuver name (it becomes a file name in results): no path separators, no leading dot.
_NAME_RE = re.compile(r"^[A-Za-z0-9_+-][A-Za-z0-9._+-]*$")
#: Largest share of empty cells (missing samples) a required measurement channel may have.
MAX_MISSING_SHARE = 0.5
#: Largest departure of a sampling interval from a whole number of the log's median interval, as a share
#: of that interval (a missing stretch of samples is a gap of whole intervals; a clock off by more is a fault).
SAMPLING_TOLERANCE = 0.25
#: Angle channels whose values cannot exceed pi in magnitude (so a larger value in rad is degrees).
_BOUNDED_ANGLE = ("phi", "theta")


class LogError(ValueError):
    """A Maneuver log that cannot be read; the message names file, line and column.

    Attributes ``file``, ``line`` (1-based, or None), ``row`` (the 1-based sample of a file without
    lines, MAT or Parquet, or None) and ``column`` (or None) give the same for programs.
    """

    def __init__(self, file: str, message: str, line: int | None = None, column: str | None = None,
                 row: int | None = None):
        self.file, self.line, self.column, self.row = file, line, column, row
        where = file
        if line is not None:
            where += f", line {line}"
        if row is not None:
            where += f", row {row}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {message}")


# ---------------------------------------------------------------------------
# Maneuver log v1: reading


def read_maneuver_log(path: str | os.PathLike, controls: Iterable[str] = BASE_CONTROLS) -> Maneuver:
    """Read and validate a Maneuver log v1 CSV file (see :func:`parse_maneuver_log`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise LogError(str(path), f"cannot be read: {e.strerror or e}") from None
    return parse_maneuver_log(data, source=str(path), default_name=path.stem, controls=controls)


def _decode(data: bytes, source: str) -> str:
    if not data.strip():
        raise LogError(source, "the file is empty; a Maneuver log needs a header row and samples")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise LogError(source, f"holds binary data (a NUL byte at offset {nul}); a Maneuver log is CSV text")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise LogError(
            source, f"is not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); save the log as UTF-8 CSV"
        ) from None
    return text[1:] if text.startswith("\ufeff") else text


def _suggest(name: str, candidates: Iterable[str]) -> str:
    """' (did you mean X?)' for the candidate closest to ``name`` ignoring case, or ''."""
    by_lower = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=1, cutoff=0.6)
    return f" (did you mean '{by_lower[close[0]]}'?)" if close else ""


def parse_maneuver_log(
    data: bytes | str, source: str = "<log>", default_name: str | None = None, controls: Iterable[str] = BASE_CONTROLS
) -> Maneuver:
    """Parse and validate Maneuver log v1 text into a :class:`~ebm.maneuver.Maneuver` (SI).

    ``controls`` are the control channels of the aircraft (its file's
    ``controls``; de, da, dr by default); other ``d<name>`` columns are extra
    channels.  Extra channels keep a unit the table does not know as written,
    unconverted; canonical channels must use a known unit of their quantity.

    Raises
    ------
    LogError
        Empty, binary or non-UTF-8 input, not comma-separated, a malformed header,
        an unknown unit or a unit of the wrong quantity, a missing required channel,
        a cell that is not a number, NaN/inf or an empty cell where a value is
        required, time not strictly increasing, fewer than two samples, or an
        angle declared in rad that holds degrees.
    """
    controls = tuple(dict.fromkeys((*BASE_CONTROLS, *controls)))
    text = _decode(data.encode("utf-8") if isinstance(data, str) else data, source)
    # split on line breaks only (str.splitlines would also split on \x0c, \x85, \u2028 inside text cells)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    metadata: dict[str, str] = {}
    meta_lines: dict[str, int] = {}
    comments: list[str] = []
    header_at = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _META_RE.match(stripped)
            if m:
                key = m.group(1)
                if key in metadata:
                    raise LogError(source, f"metadata key '{key}' appears twice", line=i + 1)
                metadata[key] = m.group(2).strip()
                meta_lines[key] = i + 1
            else:
                comments.append(stripped)
            continue
        header_at = i
        break
    if header_at is None:
        raise LogError(source, "has no header row (only comments or metadata)")

    # (row, first physical line of the row); reader.line_num counts quoted newlines too
    reader = csv.reader(_io.StringIO("\n".join(lines[header_at:])))
    rows: list[tuple[list[str], int]] = []
    start = 1
    try:
        for row in reader:
            rows.append((row, header_at + start))
            start = reader.line_num + 1
    except csv.Error as e:
        raise LogError(source, f"is not a readable CSV file ({e})", line=header_at + reader.line_num) from None
    header = rows[0][0]
    header_line = header_at + 1
    if len(header) == 1:
        for delim, word in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
            if delim in header[0]:
                raise LogError(
                    source, f"the header is one column; the file seems separated by {word}, a Maneuver log is comma-separated",
                    line=header_line,
                )
        raise LogError(source, f"the header has only one column ('{header[0][:40]}'); a Maneuver log needs t and the sensor channels", line=header_line)

    names: list[str] = []
    unit_names: list[str | None] = []
    for cell in header:
        name, unit = split_column_name(cell, source, line=header_line)
        if name in names:
            raise LogError(source, "the column name appears twice", line=header_line, column=name)
        names.append(name)
        unit_names.append(unit)
    check_channels(names, unit_names, source, controls, line=header_line)

    data_lines: list[int] = []
    cells: list[list[str]] = []
    for row, line_no in rows[1:]:
        if not row or all(not c.strip() for c in row):
            continue
        if row[0].lstrip().startswith("#"):
            raise LogError(source, "'#' lines are allowed only before the header", line=line_no)
        if len(row) != len(names):
            raise LogError(source, f"{len(row)} fields, the header has {len(names)}", line=line_no)
        cells.append(row)
        data_lines.append(line_no)
    if len(cells) < 2:
        raise LogError(source, f"has {len(cells)} data row{'s' if len(cells) != 1 else ''}; a maneuver needs at least 2 samples")

    columns: dict[str, np.ndarray | tuple[str, ...]] = {}
    for j, name in enumerate(names):
        canonical = channel_quantity(name, controls) is not None
        values = np.empty(len(cells))
        for i, row in enumerate(cells):
            s = row[j].strip()
            if not s:  # an empty cell: a missing sample
                values[i] = math.nan
                continue
            try:
                v = float(s)
            except ValueError:
                if canonical:
                    raise LogError(source, f"'{s[:40]}' is not a number", line=data_lines[i], column=name) from None
                values = tuple(r[j] for r in cells)  # a text channel, kept as written
                break
            if canonical and not math.isfinite(v):
                # in a CSV file NaN and inf are spelled out: a faulty conversion, not a missing sample
                raise LogError(source, f"'{s}' is not a finite number", line=data_lines[i], column=name)
            values[i] = v
        columns[name] = values
    return maneuver_from_columns(columns, unit_names, source, metadata, comments, default_name, controls,
                                 rows_at=lambda i: {"line": data_lines[i]}, meta_at=lambda k: {"line": meta_lines[k]})


def split_column_name(cell: str, source: str, **where) -> tuple[str, str | None]:
    """``'alpha_r [deg]'`` -> ``('alpha_r', 'deg')``; ``'t'`` -> ``('t', None)``."""
    m = _HEADER_RE.match(cell)
    if not m or not m.group(1):
        raise LogError(source, f"cannot read the column name '{cell}' (expected 'name' or 'name [unit]')", **where)
    return m.group(1), m.group(2) or None


def check_channels(names, unit_names, source: str, controls: Iterable[str] = BASE_CONTROLS, **where) -> list:
    """Check a log's channel names and units against the contract (required channels present, canonical
    channels in a known unit of their quantity); returns per channel (factor to SI, SI unit name)."""
    controls = tuple(controls)
    extras = [n for n in names if channel_quantity(n, controls) is None]
    missing = [c + _suggest(c, extras) for c in REQUIRED_CHANNELS if c not in names]
    for kind, what in (("alpha", "an angle-of-attack vane"), ("beta", "a sideslip vane")):
        if not any(n.startswith(kind + "_") and is_vane(n) for n in names):
            close = [n for n in extras if n.lower().startswith(kind)]
            hint = f" (rename '{close[0]}' to the vane's name in the aircraft file, e.g. '{kind}_r')" if close else ""
            missing.append(f"{kind}_<id> ({what}){hint}")
    if missing:
        raise LogError(source, f"missing required channel{'s' if len(missing) > 1 else ''}: {', '.join(missing)}", **where)
    out = []
    for name, unit in zip(names, unit_names):
        quantity = channel_quantity(name, controls)
        try:
            if quantity is None:
                known = None if unit is None else UNITS.get(unit)
                out.append((1.0, (unit or "")) if known is None else (known.factor, SI_UNIT[known.quantity]))
            else:
                out.append((1.0 if unit is None else lookup(unit, quantity).factor, SI_UNIT[quantity]))
        except UnitError as e:
            raise LogError(source, str(e), column=name, **where) from None
    return out


def maneuver_from_columns(
    columns: Mapping[str, np.ndarray | tuple[str, ...]],
    unit_names: Iterable[str | None],
    source: str,
    metadata: Mapping[str, str] | None = None,
    comments: Iterable[str] = (),
    default_name: str | None = None,
    controls: Iterable[str] = BASE_CONTROLS,
    rows_at=None,
    meta_at=None,
) -> Maneuver:
    """Validate a log's columns, as read from any file format, into a :class:`~ebm.maneuver.Maneuver` (SI).

    ``columns`` maps each channel name, in the file's order, to its samples as written: numbers (NaN a
    missing sample) or text; ``unit_names`` gives each channel's unit (None: its SI unit).  Every check of
    the Maneuver log contract past the cell syntax is made here, so that CSV, MAT and Parquet logs are
    held to the same rules.  ``rows_at(i)`` and ``meta_at(key)`` say where sample ``i`` and a metadata key
    sit in the file, as :class:`LogError` keywords (``line`` or ``row``; by default the 1-based row).
    """
    controls = tuple(dict.fromkeys((*BASE_CONTROLS, *controls)))
    rows_at = rows_at or (lambda i: {"row": i + 1})
    meta_at = meta_at or (lambda key: {})
    metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
    names, unit_names = list(columns), list(unit_names)
    conversions = check_channels(names, unit_names, source, controls)
    lengths = {len(v) for v in columns.values()}
    if len(lengths) > 1:
        counts = ", ".join(f"{n}: {len(v)}" for n, v in columns.items())
        raise LogError(source, f"the channels differ in length ({counts}); every channel needs one value per sample")
    n = lengths.pop() if lengths else 0
    if n < 2:
        raise LogError(source, f"has {n} sample{'s' if n != 1 else ''}; a maneuver needs at least 2 samples")

    numbers: dict[str, np.ndarray] = {}
    text_cols: dict[str, tuple[str, ...]] = {}
    for (name, values), (factor, _) in zip(columns.items(), conversions):
        canonical = channel_quantity(name, controls) is not None
        if isinstance(values, tuple):
            if canonical:
                raise LogError(source, "holds text; a canonical channel holds numbers", column=name)
            text_cols[name] = values
            continue
        values = np.asarray(values, dtype=float)
        if canonical:
            gap = np.flatnonzero(np.isnan(values)) if (name == "t" or name in controls) else np.zeros(0, int)
            if gap.size:
                raise LogError(source, "no value (an empty cell or NaN); a value is required here",
                               column=name, **rows_at(int(gap[0])))
            inf = np.flatnonzero(np.isinf(values))
            if inf.size:
                raise LogError(source, f"{values[inf[0]]} is not a finite number", column=name, **rows_at(int(inf[0])))
        numbers[name] = values * factor

    if "maneuver" in metadata and not _NAME_RE.match(metadata["maneuver"]):
        raise LogError(
            source, f"metadata maneuver = '{metadata['maneuver'][:60]}': a maneuver name is letters, digits and . _ + - "
            "(it names result files)", **meta_at("maneuver"),
        )
    if "trim_seconds" in metadata:
        try:
            trim = float(metadata["trim_seconds"])
        except ValueError:
            trim = math.nan
        if not (math.isfinite(trim) and trim > 0):
            raise LogError(source, f"metadata trim_seconds = '{metadata['trim_seconds']}' must be a positive number of seconds",
                           **meta_at("trim_seconds"))
    for name in REQUIRED_CHANNELS[1:] + tuple(c for c in numbers if is_vane(c)):
        if name in numbers:
            missing_share = float(np.mean(np.isnan(numbers[name])))
            if missing_share > MAX_MISSING_SHARE:
                raise LogError(
                    source, f"{missing_share:.0%} of the samples are empty; a required channel may miss at most "
                    f"{MAX_MISSING_SHARE:.0%}", column=name,
                )
        elif name in text_cols:
            raise LogError(source, "holds text; a required channel holds numbers", column=name)
    t = numbers.pop("t")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = bad[0] + 1
        how = "repeats" if dt[bad[0]] == 0 else "is earlier than"
        raise LogError(
            source, f"t = {t[k]:.6g} s {how} the previous sample's {t[k - 1]:.6g} s; time must strictly increase",
            column="t", **rows_at(int(k)),
        )
    if dt.size >= 2:
        # regular sampling, gaps allowed: every interval within SAMPLING_TOLERANCE of a whole number of the
        # median interval (the filter steps by the intervals, but a clock that jitters this much is a fault)
        nominal = float(np.median(dt))
        steps = np.maximum(np.round(dt / nominal), 1.0)
        off = np.abs(dt / nominal - steps)
        bad = np.flatnonzero(off > SAMPLING_TOLERANCE)
        if bad.size:
            k = int(bad[0]) + 1
            raise LogError(
                source, f"t = {t[k]:.6g} s comes {dt[k - 1]:.6g} s after the previous sample, {dt[k - 1] / nominal:.2f} "
                f"times the log's interval of {nominal:.6g} s: sampling must be regular (a gap a whole number of "
                f"intervals, within {SAMPLING_TOLERANCE:.0%})", column="t", **rows_at(k),
            )
    for name in numbers:
        if (is_vane(name) or name in controls or name in _BOUNDED_ANGLE) and unit_names[names.index(name)] in (None, "rad"):
            a = numbers[name]
            big = np.flatnonzero(np.abs(a) > math.pi)
            if big.size:
                i = big[0]
                raise LogError(
                    source,
                    f"holds {a[i]:.6g} rad, more than pi in magnitude: it looks like degrees; write '{name} [deg]' in the header",
                    column=name, **rows_at(int(i)),
                )
    return Maneuver(
        name=metadata.get("maneuver") or default_name or Path(source).stem,
        t=t,
        channels=numbers,
        units={c: conversions[names.index(c)][1] for c in numbers},
        metadata=metadata,
        comments=tuple(comments),
        text=text_cols,
        source=source,
        column_order=tuple(c for c in names if c != "t"),
        control_names=controls,
    )


# ---------------------------------------------------------------------------
# Maneuver log v1 and CSV tables: writing


def _fmt(v: float) -> str:
    return "" if math.isnan(v) else repr(float(v))


def write_table(
    path: str | os.PathLike,
    columns: Mapping[str, np.ndarray],
    units: Mapping[str, str] | None = None,
    metadata: Mapping[str, str] | None = None,
    comments: Iterable[str] = (),
    text: Mapping[str, Iterable[str]] | None = None,
) -> Path:
    """Write time-first columns as CSV in the Maneuver-log style (``name [unit]`` header, ``#`` metadata).

    Numbers are written with ``repr`` (shortest exact round trip); NaN as an
    empty cell.  ``text`` columns are written verbatim after the numeric ones.
    Returns the path written.
    """
    return _write_text(path, format_table(columns, units, metadata, comments, text))


def format_table(columns, units=None, metadata=None, comments=(), text=None, order=None) -> str:
    """The CSV text :func:`write_table` writes; ``order`` gives the column order (default: numeric, then text)."""
    units = units or {}
    text = {k: list(v) for k, v in (text or {}).items()}
    buf = _io.StringIO()
    for k, v in (metadata or {}).items():
        if not re.match(r"^[A-Za-z_][A-Za-z0-9_.\-]*$", k) or "\n" in str(v) or "\r" in str(v):
            raise ValueError(f"metadata key {k!r} or its value cannot be written as '# key: value'")
        buf.write(f"# {k}: {v}\n")
    for c in comments:
        line = c if c.startswith("#") else f"# {c}"
        if _META_RE.match(line) or "\n" in line or "\r" in line:
            raise ValueError(f"comment {c!r} would read back as metadata or break the file; give it as metadata or reword it")
        buf.write(line + "\n")
    names = list(order) if order is not None else list(columns) + list(text)
    if sorted(names) != sorted(list(columns) + list(text)):
        raise ValueError(f"order {names} does not list exactly the columns {list(columns) + list(text)}")
    cells = {}
    n = None
    for name in names:
        if name in columns:
            a = np.asarray(columns[name], dtype=float)
            cells[name] = [_fmt(v) for v in a.tolist()]
        else:
            cells[name] = [str(v) for v in text[name]]
        if n is None:
            n = len(cells[name])
        if len(cells[name]) != n or (name in columns and np.ndim(columns[name]) != 1):
            raise ValueError(f"column '{name}' has {len(cells[name])} values, expected {n}")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([f"{c} [{units[c]}]" if units.get(c) else c for c in names])
    writer.writerows(zip(*(cells[c] for c in names)))
    return buf.getvalue()


def format_maneuver_log(m: Maneuver) -> str:
    """The Maneuver log v1 text of ``m`` (SI units in brackets, metadata, comments, extras and column order kept)."""
    numeric = [c for c in m.column_order if c in m.channels]
    columns = {"t": m.t, **{c: m.channels[c] for c in numeric}}
    units = {"t": "s", **{c: m.units[c] for c in numeric}}
    metadata = dict(m.metadata)
    metadata.setdefault("maneuver", m.name)
    return format_table(columns, units, metadata, m.comments, dict(m.text), order=["t", *m.column_order])


def write_maneuver_log(path: str | os.PathLike, m: Maneuver) -> Path:
    """Write ``m`` as a Maneuver log v1 CSV file; returns the path."""
    return _write_text(path, format_maneuver_log(m))


# ---------------------------------------------------------------------------
# Aircraft file v1 and JSON


def load_aircraft(path: str | os.PathLike) -> Aircraft:
    """Read and validate an Aircraft file v1 (JSON).

    Raises
    ------
    AircraftError
        Unreadable file, not UTF-8, invalid JSON (with line and column), or any
        validation failure of :func:`~ebm.aircraft.aircraft_from_dict`.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise AircraftError(f"{path}: cannot be read: {e.strerror or e}") from None
    return parse_aircraft(raw, source=str(path))


def parse_aircraft(raw: bytes | str, source: str = "aircraft file") -> Aircraft:
    """Validate Aircraft file v1 bytes or text (JSON); errors start with ``source`` (:func:`load_aircraft`)."""
    if isinstance(raw, str):
        text = raw
    else:
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as e:
            raise AircraftError(f"{source}: is not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start})") from None
    if not text.strip():
        raise AircraftError(f"{source}: the file is empty; an Aircraft file is a JSON object")

    def no_repeats(pairs):
        seen = {}
        for k, v in pairs:
            if k in seen:
                raise AircraftError(f"{source}: key '{k}' appears twice in one object; the second would silently win")
            seen[k] = v
        return seen

    try:
        d = json.loads(text, object_pairs_hook=no_repeats)
    except json.JSONDecodeError as e:
        raise AircraftError(f"{source}: line {e.lineno}, column {e.colno}: not valid JSON: {e.msg}") from None
    return aircraft_from_dict(d, source=source)


def resolve_aircraft(name_or_path: str) -> Aircraft:
    """A built-in aircraft by name (``schweizer-2-32``, ``navion``) or an Aircraft file by path."""
    if name_or_path in BUILTIN_AIRCRAFT:
        return builtin_aircraft(name_or_path)
    path = Path(name_or_path)
    if not path.exists():
        raise AircraftError(
            f"{name_or_path}: no such file and not a built-in aircraft (built-in: {', '.join(BUILTIN_AIRCRAFT)})"
        )
    return load_aircraft(path)


#: The log metadata key naming an Aircraft file of the log's own (its mass, inertia, sensors, engines)
AIRCRAFT_FILE_KEY = "aircraft_file"


def aircraft_files_for(logs, aircraft_path: str | os.PathLike | None = None) -> tuple[dict, dict]:
    """The aircraft of the logs whose metadata name one (``# aircraft_file: attas-stall.json``):
    ``({maneuver: Aircraft}, {maneuver: (the metadata's value, its resolved Path)})``.

    The name is a path relative to the log's folder, else to the folder of the run's aircraft file
    ``aircraft_path`` (a built-in aircraft's name has none), or an absolute path.

    Raises
    ------
    AircraftError
        A named file found nowhere (the message names the log and every place looked in), or one that is
        not a valid Aircraft file.
    """
    found, where = {}, {}
    base = Path(aircraft_path).parent if aircraft_path is not None and Path(aircraft_path).exists() else None
    for m in logs:
        value = m.metadata.get(AIRCRAFT_FILE_KEY)
        if value is None:
            continue
        name = Path(value.strip())
        tried = [name] if name.is_absolute() else [p / name for p in
                                                     ([Path(m.source).parent] if m.source else []) + ([base] if base else [])]
        path = next((p for p in tried if p.is_file()), None)
        if path is None:
            raise AircraftError(f"{m.source or m.name}: metadata {AIRCRAFT_FILE_KEY} = {value!r}: no such file (looked "
                                f"for {', '.join(str(p) for p in tried) or 'it nowhere: give an absolute path'})")
        found[m.name] = load_aircraft(path)
        where[m.name] = (value.strip(), path)
    return found, where


def write_json(path: str | os.PathLike, obj) -> Path:
    """Write ``obj`` as indented strict JSON (:func:`jsonable`: numpy converted, NaN as null); returns the path."""
    return _write_text(path, json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n")


def jsonable(obj):
    """``obj`` with numpy arrays and scalars, tuples and mappings turned into plain JSON types, and NaN or
    infinite floats into ``None`` (strict JSON has no NaN; a client reads null as "not available")."""
    if isinstance(obj, float) or isinstance(obj, np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj


def write_aircraft(path: str | os.PathLike, aircraft: Aircraft) -> Path:
    """Write ``aircraft`` as an Aircraft file v1; returns the path."""
    return write_json(path, aircraft_to_dict(aircraft))


# ---------------------------------------------------------------------------
# simulated campaigns


class OutputExistsError(FileExistsError):
    """The output folder already holds results; nothing is overwritten without ``force``."""


def write_campaign(out_dir: str | os.PathLike, campaign, force: bool = False) -> dict[str, list[Path]]:
    """Write a simulated campaign: ``aircraft.json``, ``logs/*.csv``, ``truth/*.csv``, ``truth/campaign.json``.

    ``logs/`` holds Maneuver log v1 files (what a user would upload);
    ``truth/<maneuver>.csv`` the true states, coefficients and flight condition
    at the sample times (units in the header); ``truth/campaign.json`` the seed,
    the concealed effects, the truth model's parameters, per-maneuver
    calibration constants, noise levels and the Table-1 sample counts.

    Raises
    ------
    OutputExistsError
        ``out_dir`` already holds an ``aircraft.json``, ``logs`` or ``truth`` and ``force`` is false.
    """
    out = Path(out_dir)
    refuse_existing(out, ("aircraft.json", "logs", "truth"), force)
    if force:
        for sub in ("logs", "truth"):
            d = out / sub
            if d.is_dir():
                for f in d.glob("*"):
                    if f.is_file() and f.suffix in (".csv", ".json"):
                        f.unlink()
    written: dict[str, list[Path]] = {"aircraft": [], "logs": [], "truth": []}
    written["aircraft"].append(write_aircraft(out / "aircraft.json", campaign.aircraft))
    for m in campaign.maneuvers:
        written["logs"].append(write_maneuver_log(out / "logs" / f"{m.name}.csv", m.log))
        written["truth"].append(
            write_table(
                out / "truth" / f"{m.name}.csv",
                dict(m.truth),
                dict(m.truth_units),
                metadata={"maneuver": m.name, "content": "true states and coefficients at the log's sample times"},
            )
        )
    summary = campaign.describe()
    summary["sample_counts"] = campaign.sample_counts().as_dict()
    if campaign.true_aircraft != campaign.aircraft:
        summary["true_aircraft"] = aircraft_to_dict(campaign.true_aircraft)
    written["truth"].append(write_json(out / "truth" / "campaign.json", summary))
    return written


# ---------------------------------------------------------------------------
# estimation results


def write_smoothed(path: str | os.PathLike, sh, coefficients=None) -> Path:
    """Write :func:`format_smoothed` to ``path`` (``smoothed/<maneuver>.csv``)."""
    return _write_text(path, format_smoothed(sh, coefficients))


def _write_text(path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def format_smoothed(sh, coefficients=None) -> str:
    """The smoothed table: t, every state by name, ``sigma_<name>``, and the derived alpha, beta, V.

    alpha = atan2(w, u) and beta = asin(v / V) (the usual definition) from the
    smoothed body velocity relative to the air; V = |(u, v, w)|.  With the
    maneuver's :class:`~ebm.coefficients.CoefficientHistory` also CX..Cn, CL,
    CD (with sigma_CX..sigma_Cn), p_hat, q_hat, r_hat and alpha_dot.
    """
    from ..states import state_unit

    cols: dict[str, np.ndarray] = {"t": sh.t}
    units: dict[str, str] = {"t": "s"}
    for i, name in enumerate(sh.layout.names):
        cols[name] = sh.x[:, i]
        units[name] = state_unit(name)
    for i, name in enumerate(sh.layout.names):
        cols[f"sigma_{name}"] = sh.sigma[:, i]
        units[f"sigma_{name}"] = state_unit(name)
    u, v, w = sh.x[:, sh.layout.VEL].T
    V = np.sqrt(u * u + v * v + w * w)
    for name, values, unit in (("alpha", np.arctan2(w, u), "rad"), ("beta", np.arcsin(np.clip(v / V, -1, 1)), "rad"), ("V", V, "m/s")):
        cols[name] = values
        units[name] = unit
    if coefficients is not None:
        for name in ("CX", "CY", "CZ", "Cl", "Cm", "Cn", "CL", "CD", "p_hat", "q_hat", "r_hat"):
            cols[name], units[name] = coefficients[name], "-"
        for name in ("CX", "CY", "CZ", "Cl", "Cm", "Cn"):
            cols[f"sigma_{name}"], units[f"sigma_{name}"] = coefficients[f"sigma_{name}"], "-"
        cols["alpha_dot"], units["alpha_dot"] = coefficients["alpha_dot"], "rad/s"
    meta = {"maneuver": sh.name, "content": "smoothed estimates (modified Bryson-Frazier) and their standard deviations",
            "health": sh.health.message}
    return format_table(cols, units, metadata=meta)


def write_innovations(path: str | os.PathLike, sh) -> Path:
    """Write :func:`format_innovations` to ``path`` (``innovations/<maneuver>.csv``)."""
    return _write_text(path, format_innovations(sh))


def format_innovations(sh) -> str:
    """The innovations table: t, then per channel the innovation ``<ch>`` and its predicted ``sigma_<ch>``."""
    from ..maneuver import channel_quantity

    cols: dict[str, np.ndarray] = {"t": sh.t}
    units: dict[str, str] = {"t": "s"}
    for j, ch in enumerate(sh.channels):
        unit = SI_UNIT[channel_quantity(ch)]
        cols[ch], units[ch] = sh.innovation[:, j], unit
        cols[f"sigma_{ch}"], units[f"sigma_{ch}"] = sh.innovation_sigma[:, j], unit
    meta = {"maneuver": sh.name, "content": "filter innovations z - h(x(-)) and their predicted standard deviations",
            "health": sh.health.message}
    return format_table(cols, units, metadata=meta)


def refuse_existing(out_dir: str | os.PathLike, names, force: bool) -> None:
    """Refuse (OutputExistsError) when ``out_dir`` holds any of ``names`` and ``force`` is false."""
    out = Path(out_dir)
    existing = [n for n in names if (out / n).exists()]
    if existing and not force:
        raise OutputExistsError(
            f"{out}: already holds {', '.join(existing)}; choose another --out or pass --force to replace them"
        )


# ---------------------------------------------------------------------------
# the results folder of ebm run


def _fit_dict(f) -> dict:
    """One fit of ``coefficients.json``: ``se`` / ``mean_se`` colour corrected, ``se_nominal`` /
    ``mean_se_nominal`` Eq. (39)'s (samples taken as independent), ``partial_f`` from ``se``; ``selection``
    the rule that chose the terms, ``runs``, ``tau`` [samples], ``n_eff`` and ``lags`` [samples] the
    residual colour behind ``se`` (:mod:`ebm.regression`)."""
    return {
        "status": f.status, "samples": f.n, "message": f.message,
        "mean": f.intercept, "mean_se": f.intercept_se, "r2": f.r2, "s2": f.s2, "condition": f.condition,
        "lack_of_fit": f.lack_of_fit, "adequate": f.adequate,
        "mean_se_nominal": f.intercept_se_nominal, "selection": f.selection, "runs": f.runs, "tau": f.tau,
        "n_eff": f.n_eff, "lags": f.lags,
        "terms": [{"term": t.term.name, "value": t.value, "se": t.se, "partial_f": t.partial_f,
                   "regressor_means": dict(zip(t.term.factors, t.term.means)), "se_nominal": t.se_nominal}
                  for t in f.terms],
    }


def coefficients_table(result) -> dict:
    """The ``coefficients.json`` object: per subspace its bounds, samples, regressor means and each fit."""
    model = result.model
    g = model.grid
    out = []
    n_b, n_a = g.shape
    for i in range(n_b):
        for j in range(n_a):
            sid = g.subspace_id(i, j)
            ss = result.subspaces.get(sid)
            entry = {
                "id": sid,
                "alpha_deg": [float(np.degrees(g.alpha_edges[j])), float(np.degrees(g.alpha_edges[j + 1]))],
                "beta_deg": [float(np.degrees(g.beta_edges[i])), float(np.degrees(g.beta_edges[i + 1]))],
                "samples": 0 if ss is None else ss.n,
                "coefficients": {},
            }
            if ss is not None:
                entry["regressor_means"] = {k: float(np.mean(v)) for k, v in ss.data.items()
                                            if k in ("alpha", "beta", "p_hat", "q_hat", "r_hat", "alpha_dot_hat", *model.controls)}
                entry["maneuvers"] = sorted(set(ss.maneuver.tolist()))
            for coef in ("CX", "CY", "CZ", "Cl", "Cm", "Cn"):
                f = model.fit(sid, coef)
                if f is not None:
                    entry["coefficients"][coef] = _fit_dict(f)
            out.append(entry)
    return {"format": "ebm-coefficients/1", "aircraft": result.aircraft.name, "fold_sideslip": g.fold_sideslip,
            "sideslip": "beta = asin(v/V) [deg]; with fold_sideslip, |beta|, lateral quantities mirrored",
            "subspaces": out}


def validation_table(result) -> dict:
    """The ``validation.json`` object: per maneuver and channel RMS [SI], Theil U and R^2."""
    return {
        "format": "ebm-validation/1",
        "holdout": list(result.holdout),
        "maneuvers": [
            {"maneuver": v.maneuver, "held_out": v.held_out, "stopped_at_s": v.stopped_at, "message": v.message,
             "channels": {c.channel: {"samples": c.samples, "rms": c.rms, "theil": c.theil, "r2": c.r2} for c in v.channels}}
            for v in result.validation
        ],
        "failed": [{"maneuver": n, "reason": r} for n, r in result.failed],
    }


def coefficients_csv(table: dict) -> str:
    """``coefficients.csv``: :func:`coefficients_table` flat, one row per subspace, coefficient and term (the
    term ``mean`` is the fit's value at the regressor means; each term's value multiplies its regressor
    minus ``centred_at``), SI units (angles in rad) except the subspace bounds in deg.  ``se`` is colour
    corrected and ``partial_F`` from it, ``se_nominal`` Eq. (39)'s; ``n_eff`` is the fit's effective sample
    count and ``selection`` its structure-selection rule (:func:`_fit_dict`)."""
    cols: dict[str, list] = {k: [] for k in ("alpha_lo", "alpha_hi", "beta_lo", "beta_hi", "samples", "value", "se",
                                             "partial_F", "R2", "s2", "lack_of_fit", "se_nominal", "n_eff")}
    text: dict[str, list] = {k: [] for k in ("subspace", "coefficient", "term", "centred_at", "status", "adequate",
                                             "selection")}
    for e in table["subspaces"]:
        for coef, f in e["coefficients"].items():
            rows = [("mean", f["mean"], f["mean_se"], math.nan, "", f.get("mean_se_nominal"))]
            rows += [(t["term"], t["value"], t["se"], t["partial_f"],
                      ";".join(f"{k}={v!r}" for k, v in t["regressor_means"].items()), t.get("se_nominal"))
                     for t in f["terms"]]
            for term, value, se, pf, centred, se_nominal in rows:
                for k, v in (("alpha_lo", e["alpha_deg"][0]), ("alpha_hi", e["alpha_deg"][1]),
                             ("beta_lo", e["beta_deg"][0]), ("beta_hi", e["beta_deg"][1]), ("samples", e["samples"]),
                             ("value", value), ("se", se), ("partial_F", pf), ("R2", f["r2"]), ("s2", f["s2"]),
                             ("lack_of_fit", f["lack_of_fit"]), ("se_nominal", se_nominal), ("n_eff", f.get("n_eff"))):
                    cols[k].append(math.nan if v is None else float(v))
                for k, v in (("subspace", e["id"]), ("coefficient", coef), ("term", term), ("centred_at", centred),
                             ("status", f["status"]), ("adequate", str(bool(f["adequate"])).lower()),
                             ("selection", f.get("selection", ""))):
                    text[k].append(str(v))
    order = ["subspace", "alpha_lo", "alpha_hi", "beta_lo", "beta_hi", "samples", "coefficient", "term", "value", "se",
             "partial_F", "centred_at", "R2", "s2", "lack_of_fit", "adequate", "status", "se_nominal", "n_eff",
             "selection"]
    units = {"alpha_lo": "deg", "alpha_hi": "deg", "beta_lo": "deg", "beta_hi": "deg"}
    return format_table({k: np.asarray(v, float) for k, v in cols.items()}, units,
                        {"format": "ebm-coefficients-csv/1", "aircraft": table["aircraft"]}, (), text, order=order)


def validation_csv(table: dict) -> str:
    """``validation.csv``: :func:`validation_table` flat, one row per maneuver and channel (``rms`` in the
    channel's SI unit, named in ``unit``)."""
    cols: dict[str, list] = {k: [] for k in ("samples", "rms", "theil", "R2", "stopped_at")}
    text: dict[str, list] = {k: [] for k in ("maneuver", "held_out", "channel", "unit")}
    for v in table["maneuvers"]:
        for ch, c in v["channels"].items():
            q = channel_quantity(ch)
            for k, x in (("samples", c["samples"]), ("rms", c["rms"]), ("theil", c["theil"]), ("R2", c["r2"]),
                         ("stopped_at", v["stopped_at_s"])):
                cols[k].append(math.nan if x is None else float(x))
            for k, x in (("maneuver", v["maneuver"]), ("held_out", str(bool(v["held_out"])).lower()), ("channel", ch),
                         ("unit", SI_UNIT.get(q, "") if q else "")):
                text[k].append(x)
    order = ["maneuver", "held_out", "channel", "samples", "rms", "unit", "theil", "R2", "stopped_at"]
    return format_table({k: np.asarray(v, float) for k, v in cols.items()}, {"stopped_at": "s"},
                        {"format": "ebm-validation-csv/1"}, (), text, order=order)


def compatibility_table(checks) -> dict:
    """``compatibility.json``: per data compatibility check (:class:`ebm.pipeline.Compatibility`), its maneuvers,
    those left out and why, how it ended, and every estimated parameter with value, standard error (SI,
    ``unit``), the white-residual Cramer-Rao bound, whether it was separable (and so applied to the logs)
    and why not, and the residual RMS per channel."""
    out = []
    for c in checks:
        entry = {"aircraft": c.aircraft, "excluded": [{"maneuver": n, "reason": r} for n, r in c.excluded]}
        res = c.result
        if res is not None:
            entry.update(
                maneuvers=list(res.maneuvers), status=res.status.value, iterations=res.iterations, message=res.message,
                notes=list(res.notes),
                parameters={p.name: {"value": p.value, "standard_error": p.standard_error, "cramer_rao": p.cramer_rao,
                                     "unit": p.unit, "separable": p.separable, "reason": p.reason,
                                     "applied": p.applied,
                                     "correlated": [{"with": n, "correlation": v} for n, v in p.correlated]}
                            for p in res.parameters.values() if p.estimated and not p.initial_state},
                residual_rms={k: float(v) for k, v in res.rms.items()})
        out.append(entry)
    return {"format": "ebm-compatibility/1", "checks": out}


def noise_table(result) -> dict:
    """``noise.json``: per estimated (not diverged) maneuver, the noise its filter ran with and what of it was
    estimated from the log (:mod:`ebm.noise`), its calibrations, and the filter's health.

    Per channel: ``sigma`` (SI, ``unit``), ``estimated``, ``sigma_start``; per Gauss-Markov state
    ``*_ddot``: the density ``q`` [m^2/s^9 for X..Z, rad^2/s^9 for L..N] before and after, and
    ``bandwidth_ratio`` = (q / q_start)^(1/6), the factor on the filter's bandwidth; the model-noise
    densities of u, v, w [m^2/s^3] and z [m^2/s]; the innovation negative log-likelihood of the first pass (the
    starting values) and of the last, the iterations and how they ended.  Calibrations: value, sigma
    (SI, ``unit``), the prior sigma and ``separable``.
    """
    from ..maneuver import channel_quantity
    from ..states import state_unit

    rows = []
    for sh in result.smoothed:
        n = sh.noise
        entry = {"maneuver": sh.name, "estimated": n is not None, "channels": {}, "health": sh.health.message,
                 "excursions": [{"channel": e.channel, "start_s": e.start, "seconds": e.seconds}
                                for e in sh.health.excursions],
                 "calibrations": {c.name: {"value": c.value, "sigma": c.sigma, "prior_sigma": c.prior_sigma,
                                           "unit": c.unit, "separable": c.separable} for c in sh.calibrations()}}
        for c in sh.channels:
            q = channel_quantity(c)
            ch = {"sigma": float(sh.measurement_sigma.get(c, math.nan)), "unit": SI_UNIT[q] if q else "",
                  "estimated": False}
            if n is not None:
                i = n.channels.index(c)
                ch.update(estimated=bool(n.estimated[i]), sigma_start=float(n.sigma_start[i]))
            entry["channels"][c] = ch
        if n is not None:
            entry["process"] = {
                g: {"q_start": float(q0), "q": float(q1),
                    "unit": (("m" if state_unit(g[:-5]).startswith("m") else "rad") + "^2/s^9" if g.endswith("_ddot")
                             else {"m/s": "m^2/s^3", "m": "m^2/s"}.get(state_unit(g), f"({state_unit(g)})^2/s")),
                    "bandwidth_ratio": float((q1 / q0) ** (1 / 6)) if q0 > 0 and g.endswith("_ddot") else None}
                for g, q0, q1 in zip(n.process_states, n.q_start, n.q)}
            entry.update(nll_start=float(n.nll[0]), nll_final=float(min(n.nll)), iterations=n.iterations,
                         converged=n.converged, message=n.message)
        rows.append(entry)
    return {"format": "ebm-noise/1", "maneuvers": rows}


def write_figures(out_dir: str | os.PathLike, figures: Mapping) -> list[Path]:
    """Save matplotlib figures as ``<stem>.png`` (150 dpi) and close them."""
    from ..figures import png_bytes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, data in png_bytes(figures).items():
        p = out / f"{stem}.png"
        p.write_bytes(data)
        paths.append(p)
    return paths


def write_run(out_dir: str | os.PathLike, result, figures: bool = True) -> dict[str, list[Path]]:
    """Write the results folder of DESIGN.md for a :class:`~ebm.pipeline.RunResult`."""
    out = Path(out_dir)
    written: dict[str, list[Path]] = {"smoothed": [], "innovations": [], "files": [], "figures": []}
    by_name = {h.maneuver: h for h in result.histories}
    for sh in result.smoothed:
        written["smoothed"].append(write_smoothed(out / "smoothed" / f"{sh.name}.csv", sh, by_name.get(sh.name)))
        written["innovations"].append(write_innovations(out / "innovations" / f"{sh.name}.csv", sh))
    for sh in result.diverged:
        written["innovations"].append(write_innovations(out / "innovations" / f"{sh.name}.csv", sh))
        (out / "smoothed" / f"{sh.name}.csv").unlink(missing_ok=True)
    written["files"].append(write_json(out / "model.json", result.model.to_dict()))
    coefficients, validation = coefficients_table(result), validation_table(result)
    written["files"].append(write_json(out / "coefficients.json", coefficients))
    written["files"].append(write_json(out / "validation.json", validation))
    written["files"].append(_write_text(out / "coefficients.csv", coefficients_csv(coefficients)))
    written["files"].append(_write_text(out / "validation.csv", validation_csv(validation)))
    written["files"].append(write_json(out / "noise.json", noise_table(result)))
    compat = out / "compatibility.json"
    if getattr(result, "compatibility", ()):
        written["files"].append(write_json(compat, compatibility_table(result.compatibility)))
    else:
        compat.unlink(missing_ok=True)  # no earlier run's check may pass for this one's
    if figures:
        from ..figures import paper_figures

        written["figures"] = write_figures(out / "figures", paper_figures(result))
    return written


def write_diagnosis(out_dir: str | os.PathLike, diagnosis, baseline=None, augmented=None,
                    figures: bool = True) -> list[Path]:
    """``diagnosis.json``, the figures ``figures/diagnosis-<effect>.png`` and, per claimed finding in
    ``augmented`` ({effect: RunResult of the augmented run}), ``augmented/<effect>/aircraft.json``,
    ``model.json`` and ``validation.json`` (the augmented model beside the baseline), with the held-out
    output fit before and after in the finding, and ``logs/<maneuver>.csv`` where the augmentation added a
    log channel the augmented model uses (a step input's schedule).  Returns the paths written."""
    import shutil

    from ..diagnosis import output_comparison

    out = Path(out_dir)
    body = diagnosis.to_dict()
    written = []
    # nothing of an earlier diagnosis may pass for this one's
    if (out / "augmented").is_dir():
        shutil.rmtree(out / "augmented")
    for old in (out / "figures").glob("diagnosis-*.png"):
        old.unlink()
    # the baseline's channels per maneuver: logs an augmentation added channels to are written with it
    channels = {sh.name: set(sh.maneuver.channels) for sh in
                (list(baseline.smoothed) + list(baseline.diverged) if baseline is not None else [])}
    for effect, res in (augmented or {}).items():
        folder = out / "augmented" / effect
        written.append(write_aircraft(folder / "aircraft.json", res.aircraft))
        written.append(write_json(folder / "model.json", res.model.to_dict()))
        written.append(write_json(folder / "validation.json", validation_table(res)))
        for sh in list(res.smoothed) + list(res.diverged):  # a step input's schedule: the model needs it
            if sh.name in channels and set(sh.maneuver.channels) - channels[sh.name]:
                written.append(write_maneuver_log(folder / "logs" / f"{sh.name}.csv", sh.maneuver))
        for f in body["findings"]:
            if f["effect"] == effect:
                f["augmented_model"] = f"augmented/{effect}/model.json"
                f["augmented_aircraft"] = f"augmented/{effect}/aircraft.json"
                if baseline is not None:
                    f["held_out_output"] = output_comparison(baseline, res)
    written.insert(0, write_json(out / "diagnosis.json", body))
    if figures:
        from ..figures import diagnosis_figures

        written += write_figures(out / "figures", diagnosis_figures(diagnosis))
    return written


def write_report(out_dir: str | os.PathLike, result, diagnosed: bool = True) -> Path:
    """``report.html``: the self-contained page of :mod:`ebm.report` for the run ``result`` written in
    ``out_dir``, with the figures of ``out_dir/figures/`` embedded and, when ``diagnosed``, the diagnosis of
    ``out_dir/diagnosis.json``.  Returns its path."""
    from ..report import render_report, report_facts

    out = Path(out_dir)
    diagnosis = None
    if diagnosed and (out / "diagnosis.json").is_file():
        diagnosis = json.loads((out / "diagnosis.json").read_text(encoding="utf-8"))
    figures = {p.stem: p.read_bytes() for p in sorted((out / "figures").glob("*.png"))}
    facts = report_facts(result, jsonable(coefficients_table(result)), jsonable(validation_table(result)), diagnosis,
                         figures, jsonable(noise_table(result)))
    return _write_text(out / "report.html", render_report(facts))


RUN_FORMAT = "ebm-run/1"


def write_inputs(out_dir: str | os.PathLike, aircraft: Aircraft, logs, holdout=(), regression=None,
                 log_aircraft: Mapping | None = None) -> Path:
    """Keep a run's inputs in its results folder, so that it can be diagnosed or repeated from there.

    ``inputs/aircraft.json`` (the aircraft as an Aircraft file v1), ``inputs/logs/`` (each log: a path's
    bytes copied unchanged, a :class:`~ebm.maneuver.Maneuver` written as a Maneuver log v1, and the
    Aircraft files logs name, ``log_aircraft`` {the metadata's value: Aircraft}, where the logs find them)
    and ``run.json`` (format, holdout, regression settings, the log files).  Returns the path of run.json.
    """
    import shutil

    out = Path(out_dir)
    folder = out / "inputs" / "logs"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    write_aircraft(out / "inputs" / "aircraft.json", aircraft)
    names = []
    for item in logs:
        if isinstance(item, Maneuver):
            name = f"{item.name}.csv"
            write_maneuver_log(folder / name, item)
        else:
            name = Path(item).name
            shutil.copyfile(item, folder / name)
        names.append(name)
    for value, ac in (log_aircraft or {}).items():
        if Path(value).is_absolute() or ".." in Path(value).parts:
            continue  # found where it is named, not kept (the folder holds nothing outside itself)
        target = folder / value
        target.parent.mkdir(parents=True, exist_ok=True)
        write_aircraft(target, ac)
    reg = {} if regression is None else {"f_enter": regression.f_enter, "f_remove": regression.f_remove,
                                         "max_lack_of_fit": regression.max_lack_of_fit,
                                         "min_excitation": regression.min_excitation,
                                         "selection": regression.selection,
                                         "maneuver_offsets": regression.maneuver_offsets,
                                         "primary_uncorrected": regression.primary_uncorrected}
    return write_json(out / "run.json", {"format": RUN_FORMAT, "aircraft": "inputs/aircraft.json",
                                         "logs": [f"inputs/logs/{n}" for n in names], "holdout": list(holdout),
                                         "regression": reg})


def read_inputs(results_dir: str | os.PathLike):
    """The inputs :func:`write_inputs` kept: (aircraft, maneuvers, holdout, regression settings dict).

    Raises ValueError naming the file when run.json is missing or malformed, LogError/AircraftError for
    the inputs themselves.
    """
    root = Path(results_dir)
    path = root / "run.json"
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: missing; {root} is not a results folder of 'ebm run' (or one older than "
                         f"ebm 0.1's inputs/); run 'ebm run' again") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot be read as JSON ({e})") from None
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT:
        raise ValueError(f"{path}: format {run.get('format') if isinstance(run, dict) else None!r}, "
                         f"expected {RUN_FORMAT!r}")
    aircraft = load_aircraft(root / run["aircraft"])
    from .formats import read_log

    logs = [read_log(root / p, controls=aircraft.controls) for p in run["logs"]]
    regression = dict(run.get("regression", {}))
    if regression:  # settings kept before the primary terms had a test of their own were made without it
        regression.setdefault("primary_uncorrected", False)
    return aircraft, logs, tuple(run.get("holdout", ())), regression


def load_model(path: str | os.PathLike):
    """Read ``model.json`` into an :class:`~ebm.model.AeroModel` (errors name the file)."""
    from ..model import AeroModel, ModelError

    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ModelError(f"{path}: cannot be read: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelError(f"{path}: not a JSON model file ({e})") from None
    if not isinstance(d, dict):
        raise ModelError(f"{path}: not a model file (a JSON object is expected)")
    return AeroModel.from_dict(d, source=str(path))


def read_table(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """A numeric CSV table with optional ``name [unit]`` headers and ``#`` lines: SI columns and their SI units.

    Raises
    ------
    LogError
        Unreadable, empty, non-numeric cells, unknown units; the message names file, line and column.
    """
    path = Path(path)
    try:
        text = _decode(path.read_bytes(), str(path))
    except OSError as e:
        raise LogError(str(path), f"cannot be read: {e.strerror or e}") from None
    lines = [(i + 1, l) for i, l in enumerate(text.replace("\r\n", "\n").split("\n")) if l.strip() and not l.lstrip().startswith("#")]
    if len(lines) < 2:
        raise LogError(str(path), "needs a header row and at least one row of values")
    header = next(csv.reader([lines[0][1]]))
    names, factors, units = [], [], {}
    for cell in header:
        m = _HEADER_RE.match(cell)
        if not m or not m.group(1):
            raise LogError(str(path), f"cannot read the column name '{cell}'", line=lines[0][0])
        name, unit = m.group(1), m.group(2)
        try:
            u = lookup(unit) if unit else None
        except UnitError as e:
            raise LogError(str(path), str(e), line=lines[0][0], column=name) from None
        names.append(name)
        factors.append(u.factor if u else 1.0)
        units[name] = SI_UNIT[u.quantity] if u else ("rad" if name in ("alpha", "beta") else "-")
    cols = {n: np.empty(len(lines) - 1) for n in names}
    for k, (line_no, line) in enumerate(lines[1:]):
        cells = next(csv.reader([line]))
        if len(cells) != len(names):
            raise LogError(str(path), f"{len(cells)} fields, the header has {len(names)}", line=line_no)
        for n, f, c in zip(names, factors, cells):
            try:
                cols[n][k] = float(c) * f
            except ValueError:
                raise LogError(str(path), f"'{c.strip()[:40]}' is not a number", line=line_no, column=n) from None
    return cols, units
