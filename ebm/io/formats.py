"""Maneuver logs as MATLAB ``.mat`` and Parquet files, beside the CSV of Maneuver log v1.

Both carry the same channels, units, metadata and comments as the CSV and are
held to the same rules (:func:`ebm.io.maneuver_from_columns`): only the way the
columns are stored differs.  A file's format is told by its first bytes, not
by its name, so an upload named ``.csv`` that holds Parquet is still read.

MATLAB (levels 5 to 7.2, as ``save(file, '-v7')`` writes; read by scipy.io)
    Either one variable per channel, or one struct whose fields are the
    channels.  A channel is a numeric or logical vector with one value per
    sample (NaN a missing sample), or a cell array of text.  Units: a
    ``units`` struct (``units.alpha_r = 'deg'``), or in the name, as a suffix
    with ``/`` spelled ``_`` and ``^2`` spelled ``2`` (``alpha_r_deg``,
    ``V_kt``, ``q_deg_s``, ``ax_ft_s2``) on a canonical channel; with neither,
    the SI unit holds.  Optional ``metadata`` (a struct, ``metadata.maneuver
    = 'stall-3'``) and ``comments`` (text or a cell array of text).  A v7.3
    file is HDF5, which scipy does not read: it is refused with the way to
    save it.
Parquet
    One column per channel, named as in the CSV header (``alpha_r [deg]``)
    or plainly with the unit in the field's metadata key ``unit``; nulls are
    missing samples.  The schema's key-value metadata are the log's
    metadata (the keys ``pandas`` and ``ARROW:*`` that pandas and Arrow
    write are not), its key ``ebm:comments`` the comments as a JSON list.
"""
from __future__ import annotations

import io as _io
import json
import os
import re
from pathlib import Path

import numpy as np

from ..maneuver import BASE_CONTROLS, Maneuver, channel_quantity
from ..units import UNITS
from . import LogError, format_maneuver_log, maneuver_from_columns, parse_maneuver_log, split_column_name

__all__ = ["LOG_FORMATS", "log_format", "parse_log", "read_log", "write_log", "format_log"]

#: file suffix -> format name, for writing (reading tells the format from the content)
LOG_FORMATS = {".csv": "csv", ".mat": "mat", ".parquet": "parquet", ".pq": "parquet"}
_MAT_MAGIC = b"MATLAB"
_PARQUET_MAGIC = b"PAR1"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
#: a MATLAB identifier (variable and field names)
_MATLAB_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}$")
#: unit names spelled as MATLAB identifier suffixes: 'deg/s' -> 'deg_s', 'm/s^2' -> 'm_s2'
_SUFFIX_UNITS = {u.replace("/", "_").replace("^2", "2").replace("*", "_"): u for u in UNITS}
_RESERVED = ("units", "metadata", "comments")
_ARROW_KEYS = ("pandas",)


def log_format(path: str | os.PathLike) -> str:
    """The format a log file name asks for by its suffix (``csv``, ``mat`` or ``parquet``)."""
    suffix = Path(path).suffix.lower()
    if suffix not in LOG_FORMATS:
        raise ValueError(f"{path}: unknown log format '{suffix or '(no suffix)'}'; use one of "
                         f"{', '.join(sorted(LOG_FORMATS))}")
    return LOG_FORMATS[suffix]


def read_log(path: str | os.PathLike, controls=BASE_CONTROLS) -> Maneuver:
    """Read and validate a maneuver log in any of the formats (CSV, MAT, Parquet; see :func:`parse_log`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise LogError(str(path), f"cannot be read: {e.strerror or e}") from None
    return parse_log(data, source=str(path), default_name=path.stem, controls=controls)


def parse_log(data: bytes, source: str = "<log>", default_name: str | None = None, controls=BASE_CONTROLS) -> Maneuver:
    """A maneuver log's bytes as a :class:`~ebm.maneuver.Maneuver`: Parquet or MATLAB by their magic bytes,
    CSV otherwise; every format through the same validation."""
    if data.startswith(_PARQUET_MAGIC):
        return _parse_parquet(data, source, default_name, controls)
    if data.startswith(_MAT_MAGIC):
        return _parse_mat(data, source, default_name, controls)
    if data.startswith(_HDF5_MAGIC) or data[512:520] == _HDF5_MAGIC:
        raise LogError(source, "is an HDF5 file (MATLAB v7.3?), which is not read; in MATLAB save it with "
                       "save(file, '-v7'), or write the log as CSV or Parquet")
    return parse_maneuver_log(data, source=source, default_name=default_name, controls=controls)


def write_log(path: str | os.PathLike, m: Maneuver, fmt: str | None = None) -> Path:
    """Write ``m`` in the format ``fmt`` (default: the one its file name's suffix asks for); returns the path.
    The file is replaced whole: a reader never sees half of it, and a failed write leaves the old one."""
    path = Path(path)
    data = format_log(m, fmt or log_format(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def format_log(m: Maneuver, fmt: str) -> bytes:
    """The bytes of ``m`` as a ``csv``, ``mat`` or ``parquet`` log (SI units, metadata and comments kept)."""
    if fmt == "csv":
        return format_maneuver_log(m).encode("utf-8")
    if fmt == "mat":
        return _format_mat(m)
    if fmt == "parquet":
        return _format_parquet(m)
    raise ValueError(f"unknown log format {fmt!r}; use csv, mat or parquet")


def _metadata_of(m: Maneuver) -> dict[str, str]:
    metadata = dict(m.metadata)
    metadata.setdefault("maneuver", m.name)
    return metadata


# --- MATLAB ------------------------------------------------------------------------------------------


def mat5_variables(data: bytes, source, v73: str, simplify_cells: bool = False) -> dict:
    """The variables of a MATLAB v5 file's bytes (scipy's ``loadmat``, its ``__header__``-like entries left out);
    ``v73`` the message for a v7.3 file scipy refuses."""
    from scipy.io import loadmat

    try:
        raw = loadmat(_io.BytesIO(data), simplify_cells=simplify_cells)
    except NotImplementedError:  # scipy's answer to v7.3
        raise LogError(source, v73) from None
    except Exception as e:  # scipy's reader raises many kinds on damaged bytes (IndexError for a short header)
        raise LogError(source, f"is not a readable MATLAB file ({type(e).__name__}: {e})") from None
    return {k: v for k, v in raw.items() if not k.startswith("__")}


def _parse_mat(data: bytes, source, default_name, controls) -> Maneuver:
    variables = mat5_variables(data, source, "is a MATLAB v7.3 (HDF5) file, which is not read; save it with "
                               "save(file, '-v7')", simplify_cells=True)
    structs = [k for k, v in variables.items() if isinstance(v, dict) and k not in _RESERVED]
    if "t" not in variables and len(structs) == 1:
        fields = variables[structs[0]]  # one struct whose fields are the channels
        where = f"field '{structs[0]}.%s'"
    else:
        fields = variables
        where = "variable '%s'"
    units = _mat_text_map(fields.get("units", variables.get("units")), source, "units")
    metadata = _mat_text_map(fields.get("metadata", variables.get("metadata")), source, "metadata")
    comments = fields.get("comments", variables.get("comments", ()))
    comments = [comments] if isinstance(comments, str) else [_mat_text(c) for c in np.ravel(np.asarray(comments, object))]
    if any(c is None for c in comments):
        raise LogError(source, "'comments' is not text or a cell array of text")
    columns: dict = {}
    unit_names = []
    for key, value in fields.items():
        if key in _RESERVED:
            continue
        name, unit = _mat_split(key, controls)
        if key in units:
            if unit is not None:
                raise LogError(source, f"{where % key} has the unit '{unit}' in its name and '{units[key]}' in units")
            unit = units[key]
        elif name in units:
            unit = units[name]
        if name in columns:
            raise LogError(source, f"{where % key}: channel '{name}' appears twice", column=name)
        columns[name] = _mat_column(value, source, where % key, name)
        unit_names.append(unit)
    unknown = sorted(set(units) - set(fields) - set(columns))
    if unknown:
        raise LogError(source, f"units name channels the file does not hold: {', '.join(unknown)}")
    return maneuver_from_columns(columns, unit_names, source, metadata, comments, default_name, controls)


def _mat_split(key: str, controls) -> tuple[str, str | None]:
    """A MATLAB name as (channel, unit): ``alpha_r_deg`` -> (``alpha_r``, ``deg``) where the base is a canonical
    channel and the suffix one of its units; otherwise the name itself, no unit."""
    if channel_quantity(key, controls) is not None and not any(key.endswith("_" + s) for s in _SUFFIX_UNITS):
        return key, None
    for suffix, unit in sorted(_SUFFIX_UNITS.items(), key=lambda kv: -len(kv[0])):
        if key.endswith("_" + suffix):
            base = key[: -len(suffix) - 1]
            quantity = channel_quantity(base, controls)
            if quantity is not None and UNITS[unit].quantity == quantity:
                return base, unit
    return key, None


def _mat_text_map(value, source, what) -> dict[str, str]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise LogError(source, f"'{what}' is not a struct; give it as {what}.<name> = 'text'")
    out = {}
    for k, v in value.items():
        if isinstance(v, str):
            out[k] = v
        elif np.ndim(v) == 0 and isinstance(v, (int, float, np.number)):
            out[k] = repr(float(v)) if isinstance(v, (float, np.floating)) else str(v)
        else:
            raise LogError(source, f"'{what}.{k}' is not text or a single number")
    return out


def _mat_text(cell) -> str | None:
    """A MATLAB cell's text ('' for an empty char array), or None when it is not text."""
    if isinstance(cell, str):
        return cell
    if isinstance(cell, np.ndarray) and cell.size == 0 and cell.dtype.kind in "UO":
        return ""
    return None


def _mat_column(value, source, where, name):
    if isinstance(value, str):
        raise LogError(source, f"{where} is text, not one value per sample", column=name)
    a = np.asarray(value, dtype=object) if isinstance(value, list) else np.asarray(value)
    if a.dtype == object:  # a cell array: text, one cell per sample
        cells = [_mat_text(c) for c in a.ravel().tolist()]
        if a.ndim > 1 and min(a.shape) > 1 or any(c is None for c in cells):
            raise LogError(source, f"{where} is a cell array that is not one text per sample", column=name)
        return tuple(cells)
    if a.ndim > 1 and sorted(a.shape)[-2] > 1:
        raise LogError(source, f"{where} is a {'x'.join(map(str, a.shape))} array; a channel is a vector with one "
                       "value per sample", column=name)
    if not (np.issubdtype(a.dtype, np.number) or a.dtype == bool) or np.iscomplexobj(a):
        raise LogError(source, f"{where} holds {a.dtype} values, not real numbers", column=name)
    return np.atleast_1d(a.astype(float).ravel())


def _format_mat(m: Maneuver) -> bytes:
    from scipy.io import savemat

    names = ["t", *m.column_order]
    bad = [n for n in names if not _MATLAB_NAME.match(n) or n in _RESERVED]
    if bad:
        raise ValueError(f"{m.name}: channel names that are not MATLAB names cannot be written to a .mat file: "
                         f"{', '.join(bad)} (rename them, or write CSV or Parquet)")
    metadata = _metadata_of(m)
    bad = [k for k in metadata if not _MATLAB_NAME.match(k)]
    if bad:
        raise ValueError(f"{m.name}: metadata keys that are not MATLAB names cannot be written to a .mat file: "
                         f"{', '.join(bad)}")
    out: dict = {}
    units = {}
    for n in names:
        if n == "t":
            out[n], units[n] = np.asarray(m.t, float), "s"
        elif n in m.channels:
            out[n] = np.asarray(m.channels[n], float)
            if m.units.get(n):
                units[n] = m.units[n]
        else:
            out[n] = np.array(list(m.text[n]), dtype=object)
    out["units"] = units
    out["metadata"] = metadata
    if m.comments:
        out["comments"] = np.array(list(m.comments), dtype=object)
    buf = _io.BytesIO()
    savemat(buf, out, oned_as="column", long_field_names=True)
    return buf.getvalue()


# --- Parquet -----------------------------------------------------------------------------------------


def _parse_parquet(data: bytes, source, default_name, controls) -> Maneuver:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(pa.BufferReader(data))
    except Exception as e:  # damaged bytes: Arrow's errors, OSError, ValueError, ...
        raise LogError(source, f"is not a readable Parquet file ({type(e).__name__}: {e})") from None
    meta = {k.decode("utf-8", "replace"): v.decode("utf-8", "replace") for k, v in (table.schema.metadata or {}).items()}
    comments = []
    if "ebm:comments" in meta:
        try:
            comments = [str(c) for c in json.loads(meta.pop("ebm:comments"))]
        except (ValueError, TypeError):
            raise LogError(source, "the schema metadata 'ebm:comments' is not a JSON list of text") from None
    metadata = {k: v for k, v in meta.items() if k not in _ARROW_KEYS and not k.startswith("ARROW:")}
    bad = [k for k in metadata if not re.match(r"^[A-Za-z_][A-Za-z0-9_.\-]*$", k)]
    if bad:
        raise LogError(source, f"schema metadata keys that are not log metadata names: {', '.join(bad[:5])}")
    columns: dict = {}
    unit_names = []
    for field, col in zip(table.schema, table.columns):
        name, unit = split_column_name(field.name, source)
        field_unit = (field.metadata or {}).get(b"unit")
        if field_unit is not None:
            field_unit = field_unit.decode("utf-8", "replace")
            if unit is not None and unit != field_unit:
                raise LogError(source, f"the unit '{unit}' in the name and '{field_unit}' in the field's metadata differ",
                               column=name)
            unit = field_unit
        if name in columns:
            raise LogError(source, "the column name appears twice", column=name)
        columns[name] = _parquet_column(col, field.type, source, name)
        unit_names.append(unit)
    return maneuver_from_columns(columns, unit_names, source, metadata, comments, default_name, controls)


def _parquet_column(col, typ, source, name):
    import pyarrow as pa
    import pyarrow.types as pt

    if pt.is_string(typ) or pt.is_large_string(typ):
        return tuple("" if v is None else v for v in col.to_pylist())
    if pt.is_integer(typ) or pt.is_floating(typ) or pt.is_boolean(typ) or pt.is_decimal(typ):
        return np.asarray(col.cast(pa.float64()).to_numpy(zero_copy_only=False), dtype=float)
    if pt.is_timestamp(typ) or pt.is_duration(typ):
        raise LogError(source, f"holds {typ} values; store the time in seconds (float)", column=name)
    raise LogError(source, f"holds {typ} values, not numbers or text", column=name)


def _format_parquet(m: Maneuver) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields, arrays = [], []
    for n in ["t", *m.column_order]:
        if n == "t":
            values, unit = np.asarray(m.t, float), "s"
        elif n in m.channels:
            values, unit = np.asarray(m.channels[n], float), m.units.get(n, "")
        else:
            values, unit = pa.array(list(m.text[n]), pa.string()), ""
        arrays.append(pa.array(values) if not isinstance(values, pa.Array) else values)
        fields.append(pa.field(f"{n} [{unit}]" if unit else n, arrays[-1].type))
    metadata = {k: str(v) for k, v in _metadata_of(m).items()}
    if m.comments:
        metadata["ebm:comments"] = json.dumps(list(m.comments))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=metadata))
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    return buf.getvalue().to_pybytes()
