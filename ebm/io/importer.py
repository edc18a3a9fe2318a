"""Foreign flight-test recordings into Maneuver log v1, through a mapping file (``ebm import``).

A user's recorder writes its own layout: a MATLAB file holding one 2-D array
whose columns are channels, or one vector per channel; a whitespace ASCII
table with or without header lines; a CSV file with its own column names;
units that differ from file to file.  A *mapping file* (TOML or JSON, version
1; docs/import.md) says how to read such a file and which of its columns make
which Maneuver log v1 channel, in which unit:

    value [SI] = to_si(sign * sum_i(gain_i * column_i) + offset, unit)

Every log is then built by :func:`ebm.io.maneuver_from_columns`, the same
validation a CSV, MAT or Parquet log goes through, so what this module writes
reads back with :func:`ebm.io.formats.read_log` to the same SI samples.

The format of a source file is told by its content, not its name: HDF5's
magic at byte 0 or 512 is a MATLAB v7.3 file (read with h5py; MATLAB stores
arrays transposed there, so an N x 45 array is a 45 x N dataset), a file
starting ``MATLAB`` a level-5 MAT file (scipy.io), anything else text: CSV
when its header (or first data line) holds a comma, else whitespace ASCII.
Text that is not UTF-8 is read as Latin-1 (old recorders write ``°`` as one
byte); only numbers are read from the data lines.

Errors name the mapping file and the key path for the mapping
(:class:`MappingError`), the source file and its line, row, variable or column
for the data (:class:`~ebm.io.LogError`).
"""
from __future__ import annotations

import csv
import fnmatch
import io as _io
import json
import math
import os
import re
import string
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..aircraft import _similar
from ..frozen import FrozenMap
from ..maneuver import BASE_CONTROLS, Maneuver, channel_quantity
from ..units import UNITS, UnitError, lookup
from . import (
    _NAME_RE,
    SAMPLING_TOLERANCE,
    LogError,
    _suggest,
    check_channels,
    maneuver_from_columns,
    refuse_existing,
    split_column_name,
    write_maneuver_log,
)
from .formats import _HDF5_MAGIC, _MAT_MAGIC, mat5_variables

__all__ = [
    "MAPPING_VERSION",
    "SOURCE_FORMATS",
    "IMPORT_SUFFIXES",
    "MappingError",
    "ChannelRule",
    "SourceRule",
    "TimeRule",
    "FileRules",
    "ImportMapping",
    "load_mapping",
    "parse_mapping",
    "source_format",
    "import_file",
    "write_imported",
]

#: The mapping format this module reads (the file's ``version``).
MAPPING_VERSION = 1
#: Values of ``source.format``: ``auto`` tells the format by the file's content.
SOURCE_FORMATS = ("auto", "mat", "ascii", "csv")
#: File name suffixes a folder given to ``ebm import`` contributes besides the files a ``[[files]]`` entry matches.
IMPORT_SUFFIXES = (".mat", ".asc", ".txt", ".dat", ".csv")
#: Metadata keys the importer writes itself (provenance); ``[metadata]`` may not set them.
PROVENANCE_KEYS = ("maneuver", "source", "source_variable", "source_rows", "mapping")

_TOP_KEYS = ("version", "controls", "source", "time", "metadata", "channels", "keep_unmapped", "drop", "files")
_SOURCE_KEYS = ("format", "variable", "columns", "header_line", "units_line")
_TIME_KEYS = ("from", "unit", "sample_rate_hz", "split_gap_seconds", "split_rows", "names")
_CHANNEL_KEYS = ("from", "unit", "sign", "offset")
_FILE_KEYS = ("match", "source", "time", "metadata", "channels", "keep_unmapped", "drop")
#: a channel name of the mapping (a log column name: no brackets, spaces or commas)
_CHANNEL_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.+\-]*$")
_META_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_CONTROL_NAME = re.compile(r"^d[A-Za-z0-9_]+$")
#: MATLAB classes (the HDF5 attribute MATLAB_class of a v7.3 file) that hold real numbers
_MATLAB_NUMERIC = ("double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
                   "logical")


class MappingError(ValueError):
    """A mapping file that cannot be used; the message names the file and the key path.

    Attributes ``file`` and ``key`` (the dotted key path, ``files[2].channels.h.unit``; None for the whole
    file) give the same for programs.
    """

    def __init__(self, file: str, message: str, key: str | None = None):
        self.file, self.key = file, key
        super().__init__(f"{file}: {message}")


# ---------------------------------------------------------------------------
# the mapping, validated


@dataclass(frozen=True)
class ChannelRule:
    """One Maneuver log channel made of source columns: ``sign * sum(gain * column) + offset`` in ``unit``.

    Attributes
    ----------
    name : str
        The log channel (a canonical name such as ``p``, ``alpha_boom``, or an extra channel's name).
    terms : tuple of (str, float)
        Source columns and their gains.
    unit : str or None
        Unit of the combination (required for canonical channels; None: an extra channel without unit).
    sign : float
        +1 or -1.
    offset : float
        Added after the sign, in ``unit``.
    key : str
        Key path of the entry in the mapping file, for messages.
    """

    name: str
    terms: tuple[tuple[str, float], ...]
    unit: str | None
    sign: float = 1.0
    offset: float = 0.0
    key: str = ""

    def combine(self, column) -> np.ndarray:
        """The channel's values in ``unit`` from ``column(name) -> ndarray, shape (n,)``."""
        total = sum(gain * column(name) for name, gain in self.terms)
        return self.sign * np.asarray(total, dtype=float) + self.offset


@dataclass(frozen=True)
class SourceRule:
    """How to read a source file (``[source]``).

    Attributes
    ----------
    format : str
        One of :data:`SOURCE_FORMATS`.
    variable : str
        MAT files: the variable holding the 2-D array, or ``'auto'`` (the only 2-D numeric variable).
    columns : tuple of str or None
        Names of the columns of a 2-D array or a text table, in order; None: the names come from the
        header line (text) or are the variables themselves (a MAT file of one vector per channel).
    header_line, units_line : int or None
        Text files: 1-based line of the column names and of their units (the units line is skipped,
        informative only).  With ``columns`` given too, the header line only tells where the data start.
    """

    format: str = "auto"
    variable: str = "auto"
    columns: tuple[str, ...] | None = None
    header_line: int | None = None
    units_line: int | None = None


@dataclass(frozen=True)
class TimeRule:
    """The time of the samples and how a file splits into maneuvers (``[time]``).

    Attributes
    ----------
    column : str or None
        Source column holding the time (``from``); None when ``sample_rate_hz`` gives it.
    unit : str
        Unit of that column (a time unit of :mod:`ebm.units`).
    sample_rate_hz : float or None  [Hz]
        For files without a time column: sample k is at k / rate [s].
    split_gap_seconds : float or None  [s]
        A time step larger than this in magnitude starts a new maneuver; None: the file is one maneuver
        (or split only by ``split_rows``) and a time jump is an error.
    split_rows : tuple of int
        1-based rows (samples) that start a new maneuver.
    names : tuple of str or None
        Name templates of the parts (``{stem}``, ``{index}``); None: ``{stem}`` for one part,
        ``{stem}-{index}`` for several.
    """

    column: str | None = None
    unit: str = "s"
    sample_rate_hz: float | None = None
    split_gap_seconds: float | None = None
    split_rows: tuple[int, ...] = ()
    names: tuple[str, ...] | None = None


@dataclass(frozen=True)
class FileRules:
    """Everything that says how to import one file: the top level of the mapping with one ``[[files]]``
    entry's overrides applied.

    Attributes
    ----------
    source : SourceRule
    time : TimeRule
    metadata : mapping of str to str
        ``[metadata]``, copied into every log.
    channels : tuple of ChannelRule
        In the order of the mapping (an override replaces an entry in place; new ones come last).
    keep_unmapped : bool
        Source columns no channel uses become extra channels under their own name.
    drop : tuple of str
        Source columns left out on purpose.
    where : str
        ``''`` for the top level, ``'files[k]'`` (1-based) for the k-th ``[[files]]`` entry.
    match : str or None
        That entry's glob on the file name.
    """

    source: SourceRule
    time: TimeRule
    metadata: Mapping[str, str]
    channels: tuple[ChannelRule, ...]
    keep_unmapped: bool = True
    drop: tuple[str, ...] = ()
    where: str = ""
    match: str | None = None


@dataclass(frozen=True)
class ImportMapping:
    """A validated mapping file (version 1).

    Attributes
    ----------
    source : str
        The mapping file (its path as given), for messages.
    controls : tuple of str
        The control channels of the logs (de, da, dr and the aircraft's others).
    rules : FileRules
        The top level: how files no ``[[files]]`` entry matches are imported.
    files : tuple of FileRules
        The ``[[files]]`` entries, each already merged with the top level; the first that matches wins.
    """

    source: str
    controls: tuple[str, ...]
    rules: FileRules
    files: tuple[FileRules, ...] = ()

    @property
    def name(self) -> str:
        """The mapping file's name (written into each log as ``mapping``)."""
        return Path(self.source).name

    def rules_for(self, file_name: str) -> FileRules:
        """The rules of the first ``[[files]]`` entry whose ``match`` fits ``file_name``, else the top level."""
        for rules in self.files:
            if fnmatch.fnmatchcase(file_name, rules.match):
                return rules
        return self.rules

    def matches(self, file_name: str) -> bool:
        """True when some ``[[files]]`` entry matches ``file_name``."""
        return any(fnmatch.fnmatchcase(file_name, r.match) for r in self.files)


# ---------------------------------------------------------------------------
# reading and validating the mapping file


class _Pairs(dict):
    """A JSON object that remembers which keys it was given more than once (json keeps the last)."""

    duplicates: tuple[str, ...] = ()


def _json_object(pairs):
    d = _Pairs()
    seen = set()
    dups = []
    for k, v in pairs:
        if k in seen:
            dups.append(k)
        seen.add(k)
        d[k] = v
    d.duplicates = tuple(dups)
    return d


def load_mapping(path: str | os.PathLike) -> ImportMapping:
    """Read and validate a mapping file (TOML or JSON, told by the suffix ``.toml`` / ``.json``).

    Raises
    ------
    MappingError
        The file cannot be read, is not valid TOML/JSON, or fails :func:`parse_mapping`.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise MappingError(str(path), f"cannot be read: {e.strerror or e}") from None
    return parse_mapping(data, source=str(path))


def parse_mapping(data: bytes | str | Mapping, source: str = "<mapping>.toml") -> ImportMapping:
    """Validate a mapping (its text, told TOML or JSON by the suffix of ``source``, or a parsed mapping).

    Unknown keys are errors (with the closest allowed key), so that a misspelt key cannot silently
    fall back to a default.  Each message names ``source`` and the key path, e.g.
    ``mapping.toml: channels.da.from.DAIL_R = 'x': must be a number``.

    Raises
    ------
    MappingError
        Any part of the mapping that is malformed or inconsistent.
    """
    if isinstance(data, Mapping):
        raw = data
    else:
        try:
            text = data.decode("utf-8") if isinstance(data, bytes) else data
        except UnicodeDecodeError as e:
            raise MappingError(source, f"is not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None
        suffix = Path(source).suffix.lower()
        if suffix == ".toml":
            try:
                raw = tomllib.loads(text)
            except tomllib.TOMLDecodeError as e:
                hint = " (a key given twice, e.g. a column named twice in one channel's 'from')" \
                    if "overwrite" in str(e).lower() or "duplicate" in str(e).lower() else ""
                raise MappingError(source, f"not valid TOML: {e}{hint}") from None
        elif suffix == ".json":
            try:
                raw = json.loads(text, object_pairs_hook=_json_object)
            except json.JSONDecodeError as e:
                raise MappingError(source, f"not valid JSON: {e}") from None
        else:
            raise MappingError(source, f"a mapping file is TOML (.toml) or JSON (.json), not "
                               f"'{suffix or '(no suffix)'}'")
    p = _Parser(source)
    top = p.table(raw, "", _TOP_KEYS)
    if "version" not in top:
        raise MappingError(source, f"needs version = {MAPPING_VERSION} (the mapping format)", "version")
    if top["version"] != MAPPING_VERSION or isinstance(top["version"], bool):
        raise MappingError(source, f"version = {_show(top['version'])}: this ebm reads mapping version "
                           f"{MAPPING_VERSION}", "version")
    controls = p.controls(top.get("controls", list(BASE_CONTROLS)))
    base = p.partial(top, "", controls)
    rules = p.merge({}, base, "", None, controls)
    files = []
    entries = top.get("files", [])
    if not isinstance(entries, list):
        raise MappingError(source, f"files = {_show(entries)}: must be an array of tables ([[files]])", "files")
    for k, entry in enumerate(entries, start=1):
        where = f"files[{k}]"
        e = p.table(entry, where, _FILE_KEYS)
        if "match" not in e:
            raise MappingError(source, f"{where}: needs 'match', a glob on the file name (e.g. 'flight_*.asc')",
                               f"{where}.match")
        match = e["match"]
        if not isinstance(match, str) or not match:
            raise MappingError(source, f"{where}.match = {_show(match)}: must be a glob on the file name",
                               f"{where}.match")
        files.append(p.merge(base, p.partial(e, where, controls), where, match, controls))
    return ImportMapping(source=source, controls=controls, rules=rules, files=tuple(files))


def _show(value) -> str:
    """A mapping value as written in an error message (TOML-like: strings quoted, true/false)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


class _Parser:
    """Checks of the mapping's values; every error names the mapping file and the key path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str):
        raise MappingError(self.source, message, key)

    def table(self, d, path: str, allowed: Sequence[str]) -> dict:
        if not isinstance(d, Mapping):
            self.fail(path, f"{path or 'the mapping'} = {_show(d)}: must be a table")
        dups = getattr(d, "duplicates", ())
        if dups:
            self.fail(_join(path, dups[0]), f"{_join(path, dups[0])}: the key is given twice")
        for k in d:
            if k not in allowed:
                close = [a for a in allowed if a.lower() == str(k).lower() or _similar(str(k), a)]
                hint = f"; did you mean '{close[0]}'?" if close else f"; allowed: {', '.join(allowed)}"
                self.fail(_join(path, k), f"unknown key '{_join(path, k)}'{hint}")
        return dict(d)

    def number(self, value, key: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"{key} = {_show(value)}: must be a number")
        x = float(value)
        if not math.isfinite(x):
            self.fail(key, f"{key} = {_show(value)}: must be finite")
        if positive and x <= 0:
            self.fail(key, f"{key} = {_show(value)}: must be > 0")
        return x

    def integer(self, value, key: str, least: int = 1) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            self.fail(key, f"{key} = {_show(value)}: must be a whole number >= {least}")
        return int(value)

    def text(self, value, key: str) -> str:
        if not isinstance(value, str) or not value.strip():
            self.fail(key, f"{key} = {_show(value)}: must be a non-empty string")
        return value

    def texts(self, value, key: str) -> tuple[str, ...]:
        if not isinstance(value, list):
            self.fail(key, f"{key} = {_show(value)}: must be an array of strings")
        out = tuple(self.text(v, f"{key}[{i}]") for i, v in enumerate(value, start=1))
        for i, v in enumerate(out):
            if v in out[:i]:
                self.fail(key, f"{key}: '{v}' is given twice (entries {out.index(v) + 1} and {i + 1})")
        return out

    def boolean(self, value, key: str) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"{key} = {_show(value)}: must be true or false")
        return value

    def controls(self, value) -> tuple[str, ...]:
        names = self.texts(value, "controls")
        for n in names:
            if not _CONTROL_NAME.match(n):
                self.fail("controls", f"controls: '{n}' is not a control name (d<name>: de, da, dr, dsp, ...)")
        missing = [c for c in BASE_CONTROLS if c not in names]
        if missing:
            self.fail("controls", f"controls = {_show(list(names))}: must hold de, da and dr (missing "
                                  f"{', '.join(missing)})")
        return names

    def partial(self, d: dict, where: str, controls) -> dict:
        """The values one level (the top level or a [[files]] entry) gives, each validated."""
        out: dict = {}
        if "source" in d:
            out["source"] = self.source_table(d["source"], _join(where, "source"))
        if "time" in d:
            out["time"] = self.time_table(d["time"], _join(where, "time"))
        if "metadata" in d:
            out["metadata"] = self.metadata(d["metadata"], _join(where, "metadata"))
        if "channels" in d:
            path = _join(where, "channels")
            chans = self.table(d["channels"], path, list(d["channels"]) if isinstance(d["channels"], Mapping) else ())
            out["channels"] = {name: self.channel(name, v, _join(path, name), controls) for name, v in chans.items()}
        if "keep_unmapped" in d:
            out["keep_unmapped"] = self.boolean(d["keep_unmapped"], _join(where, "keep_unmapped"))
        if "drop" in d:
            out["drop"] = self.texts(d["drop"], _join(where, "drop"))
        return out

    def source_table(self, d, path: str) -> dict:
        d = self.table(d, path, _SOURCE_KEYS)
        out: dict = {}
        if "format" in d:
            if d["format"] not in SOURCE_FORMATS:
                self.fail(f"{path}.format", f"{path}.format = {_show(d['format'])}: must be one of "
                                            f"{', '.join(SOURCE_FORMATS)}")
            out["format"] = d["format"]
        if "variable" in d:
            out["variable"] = self.text(d["variable"], f"{path}.variable")
        if "columns" in d:
            out["columns"] = self.texts(d["columns"], f"{path}.columns")
            if not out["columns"]:
                self.fail(f"{path}.columns", f"{path}.columns: names no column")
        for k in ("header_line", "units_line"):
            if k in d:
                out[k] = self.integer(d[k], f"{path}.{k}")
        return out

    def time_table(self, d, path: str) -> dict:
        d = self.table(d, path, _TIME_KEYS)
        if "from" in d and "sample_rate_hz" in d:
            self.fail(path, f"{path}: give 'from' (the time column) or 'sample_rate_hz', not both")
        out: dict = {}
        if "from" in d:
            out["column"] = self.text(d["from"], f"{path}.from")
        if "unit" in d:
            unit = self.text(d["unit"], f"{path}.unit")
            try:
                lookup(unit, "time")
            except UnitError as e:
                self.fail(f"{path}.unit", f"{path}.unit = {_show(unit)}: {e}")
            out["unit"] = unit
        if "sample_rate_hz" in d:
            out["sample_rate_hz"] = self.number(d["sample_rate_hz"], f"{path}.sample_rate_hz", positive=True)
        if "split_gap_seconds" in d:
            out["split_gap_seconds"] = self.number(d["split_gap_seconds"], f"{path}.split_gap_seconds", positive=True)
        if "split_rows" in d:
            rows = d["split_rows"]
            if not isinstance(rows, list):
                self.fail(f"{path}.split_rows", f"{path}.split_rows = {_show(rows)}: must be an array of row numbers")
            rows = tuple(self.integer(r, f"{path}.split_rows[{i}]", least=2) for i, r in enumerate(rows, start=1))
            if any(b <= a for a, b in zip(rows, rows[1:])):
                self.fail(f"{path}.split_rows", f"{path}.split_rows = {_show(list(rows))}: must increase")
            out["split_rows"] = rows
        if "names" in d:
            names = self.texts(d["names"], f"{path}.names")
            for i, template in enumerate(names, start=1):
                key = f"{path}.names[{i}]"
                try:
                    fields = {f for _, f, _, _ in string.Formatter().parse(template) if f is not None}
                    template.format(stem="x", index=1)
                except (ValueError, IndexError, KeyError) as e:
                    self.fail(key, f"{key} = {_show(template)}: not a name template ({e})")
                unknown = fields - {"stem", "index"}
                if unknown:
                    self.fail(key, f"{key} = {_show(template)}: unknown placeholder "
                                   f"{', '.join('{' + f + '}' for f in sorted(unknown))} (use {{stem}} and {{index}})")
            out["names"] = names
        return out

    def metadata(self, d, path: str) -> dict:
        d = self.table(d, path, list(d) if isinstance(d, Mapping) else ())
        out = {}
        for k, v in d.items():
            key = _join(path, k)
            if not _META_KEY.match(str(k)):
                self.fail(key, f"{key}: a metadata key is letters, digits and _ . - (starting with a letter or _)")
            if k in PROVENANCE_KEYS:
                hint = "; name the maneuvers with time.names" if k == "maneuver" else ""
                self.fail(key, f"{key}: '{k}' is written by the importer (provenance){hint}")
            if isinstance(v, bool):
                text = "true" if v else "false"
            elif isinstance(v, (int, float)):
                text = repr(self.number(v, key)) if isinstance(v, float) else str(v)
            elif isinstance(v, str):
                text = v
            else:
                self.fail(key, f"{key} = {_show(v)}: must be a string, number or boolean")
            if "\n" in text or "\r" in text:
                self.fail(key, f"{key}: must be one line")
            if k == "trim_seconds":
                self.number(v, key, positive=True)
            out[k] = text
        return out

    def channel(self, name: str, d, key: str, controls) -> ChannelRule:
        if name in ("keep_unmapped", "drop") and not isinstance(d, Mapping):
            self.fail(key, f"{key} = {_show(d)}: '{name}' is a top-level key, not a channel (in TOML write it "
                           "above the first [table])")
        if name == "t":
            self.fail(key, f"{key}: the time is mapped in [time] (from = '<column>', unit = 's')")
        if not _CHANNEL_NAME.match(name):
            self.fail(key, f"{key}: '{name}' cannot name a log channel (letters, digits and _ . + -, starting "
                           "with a letter or _)")
        d = self.table(d, key, _CHANNEL_KEYS)
        if "from" not in d:
            self.fail(key, f"{key}: needs 'from', a source column or a table of column = gain")
        src = d["from"]
        if isinstance(src, str):
            terms = ((self.text(src, f"{key}.from"), 1.0),)
        elif isinstance(src, Mapping):
            if getattr(src, "duplicates", ()):
                self.fail(f"{key}.from", f"{key}.from: the column '{src.duplicates[0]}' is named twice")
            if not src:
                self.fail(f"{key}.from", f"{key}.from: names no column")
            terms = tuple((str(c), self.number(g, f"{key}.from.{c}")) for c, g in src.items())
        else:
            self.fail(f"{key}.from", f"{key}.from = {_show(src)}: must be a column name or a table of column = gain")
        quantity = channel_quantity(name, controls)
        unit = d.get("unit")
        if unit is not None and not isinstance(unit, str):
            self.fail(f"{key}.unit", f"{key}.unit = {_show(unit)}: must be a unit name")
        if quantity is not None:
            if not unit:
                self.fail(f"{key}.unit", f"{key}: needs a unit ({name} is a {quantity.replace('_', ' ')}: "
                                         f"{', '.join(u for u, x in UNITS.items() if x.quantity == quantity)})")
            try:
                lookup(unit, quantity)
            except UnitError as e:
                self.fail(f"{key}.unit", f"{key}.unit = {_show(unit)}: {e}")
        elif unit:
            try:
                ok = split_column_name(f"{name} [{unit}]", self.source) == (name, unit)
            except LogError:
                ok = False
            if not ok or "\n" in unit:
                self.fail(f"{key}.unit", f"{key}.unit = {_show(unit)}: cannot be written as '{name} [unit]'")
        sign = d.get("sign", 1)
        if isinstance(sign, bool) or sign not in (1, -1):
            self.fail(f"{key}.sign", f"{key}.sign = {_show(sign)}: must be +1 or -1")
        offset = self.number(d.get("offset", 0.0), f"{key}.offset")
        return ChannelRule(name, terms, unit or None, float(sign), offset, key)

    def merge(self, base: dict, over: dict, where: str, match: str | None, controls) -> FileRules:
        """``over`` applied to ``base`` key by key ([source], [time], [metadata] and [channels] entry by entry),
        then the checks that need the whole."""
        src = {**base.get("source", {}), **over.get("source", {})}
        tim = dict(base.get("time", {}))
        o = over.get("time", {})
        if "column" in o:
            tim.pop("sample_rate_hz", None)
        if "sample_rate_hz" in o:
            tim.pop("column", None)
        tim.update(o)
        meta = {**base.get("metadata", {}), **over.get("metadata", {})}
        chans = {**base.get("channels", {}), **over.get("channels", {})}
        keep = over.get("keep_unmapped", base.get("keep_unmapped", True))
        drop = over.get("drop", base.get("drop", ()))
        label = f" (with {where}'s overrides)" if where else ""
        time_key = _join(where, "time") if "time" in over else "time"
        if "column" not in tim and "sample_rate_hz" not in tim:
            self.fail(time_key, f"time{label}: needs 'from' (the time column) or 'sample_rate_hz'")
        if "sample_rate_hz" in tim and "split_gap_seconds" in tim:
            self.fail(time_key, f"time{label}: split_gap_seconds needs a time column (from), not sample_rate_hz")
        source = SourceRule(**src)
        if source.units_line is not None and source.header_line is not None and source.units_line <= source.header_line:
            self.fail(_join(where, "source.units_line"),
                      f"source.units_line{label} = {source.units_line}: must come after header_line = "
                      f"{source.header_line}")
        rules = FileRules(source=source, time=TimeRule(**tim), metadata=FrozenMap(meta),
                          channels=tuple(chans.values()), keep_unmapped=keep, drop=tuple(drop), where=where,
                          match=match)
        # the required channels of Maneuver log v1, and their units, as the log reader checks them
        names = ["t", *(c.name for c in rules.channels)]
        try:
            check_channels(names, [rules.time.unit, *(c.unit for c in rules.channels)], self.source, controls)
        except LogError as e:
            self.fail(_join(where, "channels"), f"channels{label}: {str(e)[len(self.source) + 2:]} (map "
                                                "them in [channels])")
        used: dict[str, str] = {}
        for c in rules.channels:
            for col, _ in c.terms:
                used.setdefault(col, c.key)
        for col in rules.drop:
            if col in used:
                self.fail(_join(where, "drop"), f"drop{label}: '{col}' is dropped but {used[col]} uses it")
            if col == rules.time.column:
                self.fail(_join(where, "drop"), f"drop{label}: '{col}' is the time column")
        if source.columns is not None:  # the names are known here: check every reference now
            refs = [(rules.time.column, f"{time_key}.from")] if rules.time.column else []
            refs += [(col, f"{c.key}.from") for c in rules.channels for col, _ in c.terms]
            refs += [(col, _join(where, "drop")) for col in rules.drop]
            for col, key in refs:
                if col not in source.columns:
                    self.fail(key, f"{key}: no column '{col}' in source.columns{label}"
                                   f"{_suggest(col, source.columns)}")
        return rules


# ---------------------------------------------------------------------------
# reading a source file into named columns


@dataclass
class _Table:
    """A source file's columns by name: ``column(name)`` gives the samples as floats, shape (n,)."""

    names: list[str]
    n: int
    column_of: object  # callable name -> ndarray (n,)
    where: object  # callable i (0-based sample) -> LogError keywords
    variable: str | None = None
    format: str = ""
    what: str = "column"  # how a name is called in messages: column or variable

    def column(self, name: str) -> np.ndarray:
        return self.column_of(name)


def source_format(data: bytes, declared: str = "auto") -> str:
    """The format of a source file's bytes: ``'mat73'`` (HDF5), ``'mat'`` (level 5) or ``'text'``.

    ``declared`` is ``source.format``; a declared format the content contradicts is a ValueError.
    """
    if data[:8] == _HDF5_MAGIC or data[512:520] == _HDF5_MAGIC:
        kind = "mat73"
    elif data.startswith(_MAT_MAGIC):
        kind = "mat"
    else:
        kind = "text"
    if declared == "mat" and kind == "text":
        raise ValueError("source.format = 'mat' but the file is no MATLAB file (no 'MATLAB' header, no HDF5)")
    if declared in ("ascii", "csv") and kind != "text":
        raise ValueError(f"source.format = '{declared}' but the file is a MATLAB file "
                         f"({'v7.3, HDF5' if kind == 'mat73' else 'level 5'})")
    return kind


def _read_source(path: Path, data: bytes, rules: FileRules, mapping: ImportMapping) -> _Table:
    try:
        kind = source_format(data, rules.source.format)
    except ValueError as e:
        raise LogError(str(path), f"{e} ({mapping.source})") from None
    if kind == "text":
        return _read_text(path, data, rules.source, mapping)
    variables = _mat73_variables(path, data) if kind == "mat73" else _mat5_variables(path, data)
    return _mat_table(path, variables, rules.source, mapping, kind)


def _decode_text(data: bytes, source: str) -> str:
    if not data.strip():
        raise LogError(source, "the file is empty")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise LogError(source, f"holds binary data (a NUL byte at offset {nul}) and is no MATLAB file: not a "
                               "format the importer reads (MAT, whitespace ASCII, CSV)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # every byte is a character: old recorders' headers ('°K')
    return text[1:] if text.startswith("\ufeff") else text


def _read_text(path: Path, data: bytes, spec: SourceRule, mapping: ImportMapping) -> _Table:
    source = str(path)
    lines = _decode_text(data, source).replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the newline that ends the last line starts none

    def skip(line: str) -> bool:
        s = line.strip()
        return not s or s.startswith("#") or s.startswith("%")

    start = max(spec.header_line or 0, spec.units_line or 0)
    for k, key in ((spec.header_line, "header_line"), (spec.units_line, "units_line")):
        if k is not None and k > len(lines):
            raise LogError(source, f"source.{key} = {k} ({mapping.source}) but the file has {len(lines)} lines")
    if spec.header_line is None and spec.columns is None:
        raise LogError(source, f"a text file needs source.columns or source.header_line ({mapping.source})")
    probe = spec.header_line - 1 if spec.header_line else next((i for i in range(len(lines)) if not skip(lines[i])),
                                                              None)
    if probe is None:
        raise LogError(source, "holds no data lines (only blank or comment lines)")
    fmt = spec.format if spec.format in ("ascii", "csv") else ("csv" if "," in lines[probe] else "ascii")

    def fields(line: str) -> list[str]:
        if fmt == "csv":
            return [c.strip() for c in next(csv.reader([line]), [])]
        return line.split()

    header = None
    if spec.header_line:
        header = fields(lines[spec.header_line - 1])
        if not header:
            raise LogError(source, f"source.header_line = {spec.header_line} ({mapping.source}) is blank",
                           line=spec.header_line)
    if spec.columns is not None:
        names = list(spec.columns)
        if header is not None and len(header) != len(names):
            raise LogError(source, f"the header names {len(header)} columns, source.columns ({mapping.source}) "
                                   f"{len(names)}", line=spec.header_line)
        counted = f"source.columns names {len(names)} ({mapping.source})"
    else:
        names = header
        for j, n in enumerate(names):
            if n in names[:j]:
                raise LogError(source, f"the header names column '{n}' twice (columns {names.index(n) + 1} and "
                                       f"{j + 1}); give source.columns instead", line=spec.header_line)
        counted = f"the header on line {spec.header_line} names {len(names)}"
    rows: list[list[str]] = []
    line_of: list[int] = []
    for i in range(start, len(lines)):
        if skip(lines[i]):
            continue
        cells = fields(lines[i])
        if len(cells) != len(names):
            hint = " (a header line? give it as source.header_line)" \
                if not rows and spec.header_line is None and not _all_numbers(cells) else ""
            raise LogError(source, f"{len(cells)} fields, {counted}{hint}", line=i + 1)
        rows.append(cells)
        line_of.append(i + 1)
    if not rows:
        raise LogError(source, "holds no data lines after the header")
    cache: dict[str, np.ndarray] = {}

    def column(name: str) -> np.ndarray:
        if name not in cache:
            j = names.index(name)
            cells = [r[j] or "nan" for r in rows]  # an empty CSV cell: a missing sample
            try:
                cache[name] = np.array(cells, dtype=float)
            except ValueError:
                for k, c in enumerate(cells):
                    try:
                        float(c)
                    except ValueError:
                        raise LogError(source, f"'{c[:40]}' is not a number", line=line_of[k], column=name) from None
                raise
        return cache[name]

    return _Table(names, len(rows), column, lambda i: {"line": line_of[i]}, None, fmt)


def _all_numbers(cells) -> bool:
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return True


def _describe(a) -> str:
    return "x".join(map(str, a.shape)) + f" {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__


def _mat5_variables(path: Path, data: bytes) -> dict[str, object]:
    return mat5_variables(data, str(path), "is a MATLAB v7.3 file without its HDF5 signature; cannot be read")


def _mat73_variables(path: Path, data: bytes) -> dict[str, object]:
    """The root datasets of a MATLAB v7.3 (HDF5) file, transposed back to MATLAB's shape; numeric ones as
    arrays, others as a description (structs, cells and text are not channels)."""
    try:
        import h5py
    except ImportError:  # a dependency of ebm; say so rather than fail with a traceback
        raise LogError(str(path), "is a MATLAB v7.3 (HDF5) file; reading it needs h5py (pip install 'h5py>=3.8')") \
            from None

    out: dict[str, object] = {}
    try:
        with h5py.File(_io.BytesIO(data), "r") as f:
            for name, obj in f.items():
                if name.startswith("#"):  # '#refs#', '#subsystem#': MATLAB's housekeeping
                    continue
                if not isinstance(obj, h5py.Dataset):
                    out[name] = "struct"
                    continue
                cls = obj.attrs.get("MATLAB_class", b"")
                cls = cls.decode("ascii", "replace") if isinstance(cls, bytes) else str(cls)
                if obj.attrs.get("MATLAB_empty", 0):
                    out[name] = np.zeros((0, 0))
                elif (cls in _MATLAB_NUMERIC or (not cls and obj.dtype.kind in "biuf")) and obj.dtype.names is None:
                    out[name] = np.asarray(obj[()]).T  # HDF5 holds MATLAB's column-major array transposed
                else:
                    out[name] = cls or str(obj.dtype)
    except OSError as e:
        raise LogError(str(path), f"is not a readable MATLAB v7.3 (HDF5) file ({e})") from None
    return out


def _numeric(a) -> bool:
    return isinstance(a, np.ndarray) and (a.dtype.kind in "biuf") and a.ndim <= 2


def _mat_table(path: Path, variables: dict, spec: SourceRule, mapping: ImportMapping, kind: str) -> _Table:
    source = str(path)
    listing = ", ".join(f"{k} ({_describe(v)})" for k, v in variables.items()) or "no variables"
    if spec.columns is None:
        if spec.variable != "auto":
            raise LogError(source, f"source.variable = '{spec.variable}' ({mapping.source}) needs source.columns, "
                                   "the names of the array's columns (for one vector per channel leave variable out)")
        vectors = {k: v for k, v in variables.items() if _numeric(v) and v.ndim >= 1 and v.size >= 1
                   and (v.ndim == 1 or min(v.shape) == 1)}

        def column(name: str) -> np.ndarray:
            if name in vectors:
                return np.asarray(vectors[name], dtype=float).ravel()
            raise LogError(source, f"variable '{name}' is {_describe(variables[name])}, not a vector of one value "
                                   "per sample (list it in drop if it is no channel)")

        return _Table(list(variables), -1, column, lambda i: {"row": i + 1}, None, kind, "variable")
    if spec.variable == "auto":
        arrays = [k for k, v in variables.items() if _numeric(v) and v.ndim == 2 and min(v.shape) > 1]
        if len(arrays) != 1:
            raise LogError(source, f"source.variable = 'auto' ({mapping.source}) needs exactly one 2-D numeric "
                                   f"variable, the file holds {len(arrays) or 'none'}: {listing}; name it in "
                                   "source.variable")
        var = arrays[0]
    else:
        var = spec.variable
        if var not in variables:
            raise LogError(source, f"no variable '{var}' (source.variable in {mapping.source})"
                                   f"{_suggest(var, variables)}; the file holds {listing}")
    a = variables[var]
    if not (_numeric(a) and a.ndim == 2):
        raise LogError(source, f"variable '{var}' is {_describe(a)}, not a 2-D numeric array")
    if a.shape[1] != len(spec.columns):
        flipped = " (stored with samples as columns? rows must be samples)" if a.shape[0] == len(spec.columns) else ""
        raise LogError(source, f"variable '{var}' is {a.shape[0]}x{a.shape[1]}: {a.shape[1]} columns, but "
                               f"source.columns ({mapping.source}) names {len(spec.columns)}{flipped}")
    data = np.asarray(a, dtype=float)
    index = {n: j for j, n in enumerate(spec.columns)}
    return _Table(list(spec.columns), data.shape[0], lambda name: data[:, index[name]], lambda i: {"row": i + 1},
                  var, kind)


# ---------------------------------------------------------------------------
# importing


def _listing(names: Sequence[str], limit: int = 60) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def import_file(path: str | os.PathLike, mapping: ImportMapping) -> list[Maneuver]:
    """Import one source file into its maneuvers (one, or several when ``time`` splits it), in SI.

    The rules are those of the first ``[[files]]`` entry matching the file's name, else the mapping's top
    level.  Each maneuver holds ``t``, the mapped channels in the mapping's order, then the kept unmapped
    columns in the file's order, and the metadata ``maneuver``, ``source`` (the file's name),
    ``source_variable`` (MAT files with a 2-D array), ``source_rows`` (``first-last``, 1-based, for a
    file split into parts), ``mapping`` (the mapping file's name) and ``[metadata]``.

    Raises
    ------
    LogError
        The file cannot be read, or its content does not fit the mapping: a missing variable or column
        (with what is available and the closest name), a column count other than ``source.columns``, an
        unmapped column named like a canonical channel, non-finite time, a time jump without
        ``split_gap_seconds``, more or fewer parts than ``time.names``, or any rule of Maneuver log v1
        (:func:`ebm.io.maneuver_from_columns`: units, required channels, regular sampling, ...).
    """
    path = Path(path)
    source = str(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise LogError(source, f"cannot be read: {e.strerror or e}") from None
    rules = mapping.rules_for(path.name)
    table = _read_source(path, data, rules, mapping)
    by = f"{mapping.source}" + (f", {rules.where} (match '{rules.match}')" if rules.where else "")
    where_var = f", variable '{table.variable}'" if table.variable else ""

    def need(name: str, key: str):
        if name not in table.names:
            raise LogError(source + where_var, f"no {table.what} '{name}' ({key} in {by})"
                                               f"{_suggest(name, table.names)}; the file has {_listing(table.names)}")

    time_key = _join(rules.where, "time.from") if rules.where else "time.from"
    if rules.time.column is not None:
        need(rules.time.column, time_key)
    used: list[str] = [rules.time.column] if rules.time.column else []
    for c in rules.channels:
        for col, _ in c.terms:
            need(col, f"{c.key}.from")
            if col not in used:
                used.append(col)
    for col in rules.drop:
        need(col, _join(rules.where, "drop"))
    mapped = {c.name for c in rules.channels}
    extras: list[str] = []
    if rules.keep_unmapped:
        for col in table.names:
            if col in used or col in rules.drop:
                continue
            if col == "t" or channel_quantity(col, mapping.controls) is not None:
                raise LogError(source + where_var, f"{table.what} '{col}' is not mapped, and its name is the "
                                                   f"canonical channel '{col}': map it in [channels] ({by}) with its "
                                                   "unit, or list it in drop", column=col)
            if col in mapped:
                raise LogError(source + where_var, f"{table.what} '{col}' is not mapped, but a mapped channel has its "
                                                   f"name ({by}): list it in drop or map it", column=col)
            try:
                ok = split_column_name(col, source) == (col, None) and "\n" not in col
            except LogError:
                ok = False
            if not ok:
                raise LogError(source + where_var, f"{table.what} '{col}' cannot name a log channel: map it under "
                                                   "another name, or list it in drop", column=col)
            extras.append(col)

    # the number of samples: the table's, or (one vector per variable) the time's or first channel's
    n = table.n
    if n < 0:
        first = used[0] if used else None
        n = table.column(first).size if first else 0
        for col in used + extras:
            size = table.column(col).size
            if size != n:
                raise LogError(source, f"variable '{col}' has {size} values, variable '{first}' {n}: every channel "
                                       "needs one value per sample" + ("" if col in used else "; list it in drop"))

    if rules.time.column is not None:
        t_raw = table.column(rules.time.column)
        bad = np.flatnonzero(~np.isfinite(t_raw))
        if bad.size:
            i = int(bad[0])
            raise LogError(source + where_var, f"the time is {t_raw[i]}: every sample needs a finite time "
                                               f"({bad.size} of {n} have none)", column=rules.time.column,
                           **table.where(i))
        time_unit = rules.time.unit
    else:
        t_raw = np.arange(n) / rules.time.sample_rate_hz
        time_unit = "s"
    t_s = t_raw * lookup(time_unit, "time").factor
    parts = _parts(t_s, rules.time, source + where_var, table.where, by)

    templates = rules.time.names
    if templates is None:
        templates = ("{stem}",) if len(parts) == 1 else tuple("{stem}-{index}" for _ in parts)
    if len(templates) != len(parts):
        spans = ", ".join(f"{a + 1}-{b}" for a, b in parts)
        raise LogError(source, f"splits into {len(parts)} part{'s' if len(parts) > 1 else ''} (rows {spans}), but "
                               f"time.names ({by}) gives {len(templates)} name{'s' if len(templates) > 1 else ''}")
    columns_all = {col: table.column(col) for col in used + extras}
    out = []
    for k, ((a, b), template) in enumerate(zip(parts, templates), start=1):
        name = template.format(stem=path.stem, index=k)
        if not _NAME_RE.match(name):
            whence = "time.names" if rules.time.names else "the file name"
            raise LogError(source, f"the maneuver name '{name}' (from {whence}) is not letters, digits and . _ + - "
                                   f"(it names the log file); give time.names ({by})")
        columns: dict[str, np.ndarray] = {"t": t_raw[a:b]}
        units: list[str | None] = [time_unit]
        for c in rules.channels:
            columns[c.name] = c.combine(lambda col: columns_all[col][a:b])
            units.append(c.unit)
        for col in extras:
            columns[col] = columns_all[col][a:b]
            units.append(None)
        metadata = {"maneuver": name, "source": path.name}
        if table.variable:
            metadata["source_variable"] = table.variable
        if len(parts) > 1:
            metadata["source_rows"] = f"{a + 1}-{b}"
        metadata["mapping"] = mapping.name
        metadata.update(rules.metadata)
        out.append(maneuver_from_columns(columns, units, source, metadata, (), name, mapping.controls,
                                         rows_at=lambda i, a=a: table.where(a + i)))
    return out


def _parts(t: np.ndarray, rule: TimeRule, source: str, where, by: str) -> list[tuple[int, int]]:
    """The (start, stop) sample ranges of the maneuvers in a file whose time is ``t`` [s]."""
    n = t.size
    cuts = set()
    for r in rule.split_rows:
        if r > n:
            raise LogError(source, f"time.split_rows ({by}) names row {r}, the file has {n} rows")
        cuts.add(r - 1)
    dt = np.diff(t)
    if rule.split_gap_seconds is not None:
        cuts.update(int(i) + 1 for i in np.flatnonzero(np.abs(dt) > rule.split_gap_seconds))
    bounds = [0, *sorted(cuts), n]
    parts = [(a, b) for a, b in zip(bounds, bounds[1:])]
    if rule.split_gap_seconds is None:
        # no splitting on time: a step of more than one sampling interval is a jump, not a gap to keep
        for a, b in parts:
            step = dt[a:b - 1]
            if step.size < 2:
                continue
            nominal = float(np.median(step))
            if nominal <= 0:
                continue  # time not increasing: the log's own rule says where
            jump = np.flatnonzero(step > (1 + SAMPLING_TOLERANCE) * nominal)
            back = np.flatnonzero(step <= 0)
            if jump.size and not (back.size and back[0] < jump[0]):  # else the log's own rule names the first fault
                i = a + int(jump[0]) + 1
                raise LogError(source, f"the time jumps from {t[i - 1]:.6g} s to {t[i]:.6g} s "
                                       f"({dt[i - 1] / nominal:.1f} sampling intervals of {nominal:.6g} s): set "
                                       f"time.split_gap_seconds ({by}) to split the file into maneuvers there",
                               **where(i))
    return parts


def write_imported(maneuvers: Sequence[Maneuver], out_dir: str | os.PathLike, force: bool = False) -> list[Path]:
    """Write imported maneuvers as Maneuver log v1 CSV files ``out_dir/<name>.csv``; returns the paths.

    Raises
    ------
    OutputExistsError
        A file of that name exists in ``out_dir`` and ``force`` is false (nothing is written then).
    ValueError
        Two maneuvers have the same name.
    """
    out = Path(out_dir)
    names = [f"{m.name}.csv" for m in maneuvers]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        where = "; ".join(f"{n} from " + ", ".join(f"{m.metadata.get('source', m.source or '?')}"
                                                   + (f" rows {m.metadata['source_rows']}" if "source_rows" in m.metadata else "")
                                                   for m, mn in zip(maneuvers, names) if mn == n) for n in twice)
        raise ValueError(f"{where}: more than one imported maneuver has this name; name them apart with time.names")
    refuse_existing(out, names, force)
    return [write_maneuver_log(out / name, m) for name, m in zip(names, maneuvers)]
