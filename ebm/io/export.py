"""Files of ``ebm export``: a JSBSim aircraft, or the model's tables as JSON or CSV.

The tables and the JSBSim text come from :mod:`ebm.export`; this module only
writes them.

* ``jsbsim``: ``DIR/aircraft/<name>/<name>.xml``, the layout JSBSim's
  ``FGFDMExec(root_dir=DIR).load_model(<name>)`` reads.
* ``json``: ``DIR/aero_tables.json`` (format ``ebm-aero-tables/1``): the
  breakpoints with their unit, per variable its definition, unit and linear
  range, and per coefficient its ``C_0`` and derivative tables as lists of
  alpha rows (``table[i][j]`` at ``alpha[i]``, ``beta[j]``).
* ``csv``: ``DIR/<coefficient>.csv`` for CX CY CZ Cl Cm Cn, long format: one
  row per breakpoint pair, columns ``alpha [rad]``, ``beta [rad]``, ``<C>_0``
  and ``<C>_<variable>`` for each rate and control (per unit of the
  dimensionless rate, per rad of a control), ``#`` metadata lines first.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ..coefficients import COEFFICIENTS
from . import OutputExistsError, _write_text, format_table, write_json

__all__ = ["EXPORT_FORMATS", "export_targets", "write_export"]

#: The formats of ``ebm export``.
EXPORT_FORMATS: tuple[str, ...] = ("jsbsim", "json", "csv")


def export_targets(fmt: str, name: str = "") -> list[str]:
    """What ``write_export`` puts into the output folder for ``fmt`` (relative paths)."""
    if fmt == "jsbsim":
        return [f"aircraft/{name}"]
    if fmt == "json":
        return ["aero_tables.json"]
    if fmt == "csv":
        return [f"{c}.csv" for c in COEFFICIENTS]
    raise ValueError(f"export format {fmt!r}: expected one of {', '.join(EXPORT_FORMATS)}")


def write_export(out_dir: str | os.PathLike, tables, fmt: str, *, xml: str = "", name: str = "", source: str = "",
                 force: bool = False) -> list[Path]:
    """Write ``tables`` (:class:`ebm.export.AeroTables`) in ``fmt`` into ``out_dir``; returns the files written.

    ``jsbsim`` needs the aircraft file text ``xml`` (:func:`ebm.export.jsbsim_aircraft_xml`) and its ``name``.

    Raises
    ------
    OutputExistsError
        ``out_dir`` already holds what would be written and ``force`` is false.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"{out}: is a file, not a folder")
    targets = export_targets(fmt, name)
    existing = [t for t in targets if (out / t).exists()]
    if existing and not force:
        raise OutputExistsError(f"{out}: already holds {', '.join(existing)}; choose another --out or pass --force "
                                "to replace")
    out.mkdir(parents=True, exist_ok=True)
    if fmt == "jsbsim":
        if not xml or not name:
            raise ValueError("the jsbsim format needs the aircraft file text and its name")
        folder = out / "aircraft" / name
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        return [_write_text(folder / f"{name}.xml", xml)]
    if fmt == "json":
        return [write_json(out / "aero_tables.json", tables.to_dict(source))]
    return [_write_text(out / f"{c}.csv", _coefficient_csv(tables, c, source)) for c in COEFFICIENTS]


def _coefficient_csv(tables, coef: str, source: str) -> str:
    A, B = np.meshgrid(tables.alpha, tables.beta, indexing="ij")
    cols = {"alpha": A.ravel(), "beta": B.ravel(), f"{coef}_0": tables.base[coef].ravel()}
    for v in tables.variables:
        cols[f"{coef}_{v}"] = tables.derivatives[coef][v].ravel()
    meta = {"format": "ebm-aero-table-csv/1", "source": source, "aircraft": tables.aircraft, "coefficient": coef,
            "formula": f"{coef} = {coef}_0 + sum over v of {coef}_v * v, bilinear in alpha and beta between "
                       "breakpoints, held at the edges",
            "axes": "body axes x forward, y right, z down; moments about the aircraft's aero_reference",
            "units": f"{coef}_0 dimensionless; {coef}_<rate> per unit of the dimensionless rate; "
                     f"{coef}_<control> per rad",
            "breakpoints": f"{tables.alpha.size} alpha x {tables.beta.size} beta, rows alpha-major"}
    for v in tables.variables:
        lo, hi = tables.linear_range[v]
        meta[f"linear_range.{v}"] = f"{lo:.6g} .. {hi:.6g}"
    return format_table(cols, {"alpha": "rad", "beta": "rad"}, metadata=meta)
