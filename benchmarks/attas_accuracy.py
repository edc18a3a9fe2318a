"""Real flight data (``make bench-attas``): ebm on the DLR ATTAS recordings against the textbook's own estimates.

    .venv/bin/python benchmarks/attas_accuracy.py --data PATH/flt_data [--out benchmarks/out/attas]
                     [--json benchmarks/attas_accuracy.json]

The recordings are those of R. V. Jategaonkar, *Flight Vehicle System Identification* (AIAA, 2nd ed.
2015), folder ``flt_data/`` of the book's code (``--data``, else the environment variable
``EBM_ATTAS_DATA``); they are (c) AIAA / the author, never copied into this repository: the benchmark
imports them into ``--out`` (git-ignored) with ``examples/attas/mapping.toml`` and flies the aircraft of
``examples/attas/attas.json``, both written from the published figures only.  Two runs:

* **all eight maneuvers** (the six linear-range ones: Elv1, Elv2, Ail1, Rud1 and the two halves of
  AilRud2 (AilRud1's halves are Ail1 and Rud1 sample for sample); the two quasi-steady stalls qst01,
  qst02): which are estimated, kept with windows outside the filter's bounds, or refused;
* **the linear range without Elv2**, Elv2 held out, modeled with the example's settings (``--selection
  robust --maneuver-offsets``: the maneuvers were flown at different trims), with the defaults, and with
  ``--every-rule`` with every selection rule with and without offsets (estimated once for all): the validation of Elv2 (Theil U of q; R^2 of a_z
  about its mean, which says more than a_z's Theil U: a_z sits near -g, where a constant scores below
  0.2) and, at the cruise point (the modeled maneuvers' mean alpha, beta 0, rates 0, the controls at
  their means), the identified model's Cm_alpha, Cm_de, Cm_q + Cm_alphadot, Cl_p, Cl_da, Cl_beta,
  Cn_beta, Cn_dr, Cn_r (central differences of ``AeroModel.evaluate``) against the book's converged
  output-error estimates, converted as below (the model's derivatives as central differences at beta
  0.002 rad: the model folds negative sideslip onto |beta|, and a difference across zero would take the
  step of a lateral intercept there for a slope).

The book's estimates (``parOEM`` of ``chapter07/mDefCase11.m``, Elv1 + Elv2, short period; and of
``chapter07/mDefCase03.m``, AilRud1 + AilRud2, lateral-directional; read from the book's folder next to
``flt_data`` where it is there, else the values printed below, which the test checks against the files)
are dimensional derivatives of two-state models whose alpha and beta are the raw nose-boom vanes, 13.08 m
ahead of the centre of mass, and whose lateral ones are primed.  Converted at each case's flight
condition (V and rho: the means of VTASCG and RHO over the case's maneuvers):

* the vanes: ``alpha_boom = alpha - q x/V`` and ``beta_boom = beta + r x/V`` (x = 13.08 m; the boom's
  1 cm and 2.7 cm offsets neglected), so the book's rate derivatives hold part of the angle's:
  ``M_q = M_q,book - M_alpha x/V``, ``L'_r = L'_r,book + L'_beta x/V``, ``N'_r = N'_r,book + N'_beta x/V``;
* unprimed (``p_dot = L' ...`` with ``L' = (L + Ixz/Ixx N) / (1 - Ixz^2/(Ixx Izz))``, ``N'`` likewise):
  the 2 x 2 system solved for L and N;
* nondimensional: ``Cm_x = M_x Iyy / (qbar S c)``, ``Cm_q + Cm_alphadot = M_q Iyy / (qbar S c) (2V/c)``
  (the two-state model has no alpha-dot term: its q derivative holds ``M_alphadot (1 + Z_q)``, and its
  alpha derivative ``M_alphadot Z_alpha``, about 3 % of ``M_alpha``, neglected);
  ``Cl_x = L_x Ixx / (qbar S b)``, ``Cn_x = N_x Izz / (qbar S b)``, the rate derivatives times ``2V/b``,
  with b the full span 21.5 m (the book's lateral reference length is the half span, 10.75 m).

Prints a table and writes the numbers as JSON (``--json``) with the commit and the date.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from ebm.io import aircraft_files_for, load_aircraft, write_json  # noqa: E402
from ebm.io.importer import import_file, load_mapping, write_imported  # noqa: E402
from ebm.pipeline import run  # noqa: E402
from ebm.regression import SELECTIONS, RegressionConfig  # noqa: E402
from common import DERIVATIVES, provenance, validation  # noqa: E402

EXAMPLE = ROOT / "examples" / "attas"
#: where the recordings are looked for without --data or $EBM_ATTAS_DATA: a git-ignored folder of this repository
DEFAULT_DATA = ROOT / "data" / "attas" / "flt_data"


def data_folder(given: str | None = None) -> Path | None:
    """The book's ``flt_data`` folder: ``given``, else ``$EBM_ATTAS_DATA``, else :data:`DEFAULT_DATA` where it
    exists, else None."""
    given = given or os.environ.get("EBM_ATTAS_DATA")
    if given:
        return Path(given)
    return DEFAULT_DATA if DEFAULT_DATA.is_dir() else None
#: the book's files imported, and the maneuvers they give
SOURCES = ("fAttasElv1.mat", "fAttasElv2.mat", "fAttasAil1.mat", "fAttasRud1.mat", "fAttasAilRud2.mat",
           "fAttas_qst01.asc", "fAttas_qst02.asc")
LINEAR = ("fAttasElv1", "fAttasElv2", "fAttasAil1", "fAttasRud1", "fAttasAilRud2-ail", "fAttasAilRud2-rud")
STALLS = ("fAttas_qst01", "fAttas_qst02")
HOLDOUT = "fAttasElv2"
#: the nose boom's distance ahead of the centre of mass [m] (the book's xNBCG)
BOOM_X = 13.080
#: parOEM as the book's code prints it: chapter07/mDefCase11.m (z0 zalfa zq zdele m0 malfa mq mdele) and
#: chapter07/mDefCase03.m (Lp Lr Ldla Ldlr Lbeta L0 Np Nr Ndla Ndlr Nbeta N0)
BOOK_CASE11 = (-8.98779e-003, -4.83362e-001, 1.04198e-001, 6.76322e-001, 4.75234e-001, -4.92651e+000,
               -2.00573e+000, -7.20806e+000)
BOOK_CASE03 = (-2.06748, 1.02929, -6.30585, 1.1452, -3.84437, 0.013848, -0.18385, -0.48560, -0.39121, -1.7609,
               3.03138, 0.034585)
#: the maneuvers each book case used (AilRud1's halves are Ail1 and Rud1)
CASE11_MANEUVERS = ("fAttasElv1", "fAttasElv2")
CASE03_MANEUVERS = ("fAttasAil1", "fAttasRud1", "fAttasAilRud2-ail", "fAttasAilRud2-rud")
TOLERANCE = 0.25  # relative, the acceptance
STEP = 1e-3  # [rad] or [-]


def book_parameters(book: Path | None) -> dict:
    """parOEM of the two test cases: from the book's files under ``book`` where they are, else the printed ones."""
    out = {"case11": BOOK_CASE11, "case03": BOOK_CASE03, "source": "the values printed in this script"}
    if book is None:
        return out
    for case, name in (("case11", "mDefCase11.m"), ("case03", "mDefCase03.m")):
        path = book / "chapter07" / name
        if not path.is_file():
            return out
        text = path.read_text(encoding="latin-1")
        m = re.search(r"parOEM\s*=\s*\[(.*?)\]", text, re.S)
        if m is None:
            raise ValueError(f"{path}: no parOEM = [...]")
        values = tuple(float(v) for v in re.findall(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?", m.group(1).replace("...", " ")))
        out[case] = values
    out["source"] = str(book / "chapter07")
    return out


def flight_condition(logs, names) -> dict:
    """Mean true airspeed [m/s] and density [kg/m^3] over the maneuvers ``names`` (their VTASCG and RHO channels)."""
    V = np.concatenate([logs[n]["V"] for n in names])
    rho = np.concatenate([logs[n]["RHO"] for n in names])
    return {"V": float(np.mean(V)), "rho": float(np.mean(rho))}


def book_nondimensional(aircraft, book: dict, lon: dict, lat: dict) -> dict:
    """The book's estimates as body-axis nondimensional derivatives (module docstring)."""
    I = aircraft.inertia
    S, c, b = aircraft.wing_area, aircraft.chord, aircraft.span
    # longitudinal: case 11
    _, _, _, _, _, Ma, Mq_b, Mde = book["case11"]
    V, qbar = lon["V"], 0.5 * lon["rho"] * lon["V"] ** 2
    km = qbar * S * c / I.Iyy
    Mq = Mq_b - Ma * BOOM_X / V
    out = {"Cm_alpha": Ma / km, "Cm_de": Mde / km, "Cm_q+Cm_alphadot": Mq / km * 2 * V / c}
    # lateral: case 03, primed, in beta_boom
    Lp, Lr, Lda, Ldr, Lb, _, Np, Nr, Nda, Ndr, Nb, _ = book["case03"]
    V, qbar = lat["V"], 0.5 * lat["rho"] * lat["V"] ** 2
    Lr, Nr = Lr + Lb * BOOM_X / V, Nr + Nb * BOOM_X / V
    i1, i2 = I.Ixz / I.Ixx, I.Ixz / I.Izz
    G = np.array([[1.0, i1], [i2, 1.0]]) / (1.0 - i1 * i2)  # (L', N') = G (L, N)
    unprimed = {k: np.linalg.solve(G, np.array(v)) for k, v in
                {"p": (Lp, Np), "r": (Lr, Nr), "da": (Lda, Nda), "dr": (Ldr, Ndr), "beta": (Lb, Nb)}.items()}
    kl, kn = qbar * S * b / I.Ixx, qbar * S * b / I.Izz
    rate = 2 * V / b
    out.update({"Cl_p": unprimed["p"][0] / kl * rate, "Cl_da": unprimed["da"][0] / kl, "Cl_beta": unprimed["beta"][0] / kl,
                "Cn_beta": unprimed["beta"][1] / kn, "Cn_dr": unprimed["dr"][1] / kn, "Cn_r": unprimed["r"][1] / kn * rate})
    return out


def cruise_point(result) -> dict:
    """The modeled maneuvers' mean alpha, beta 0 (two steps above it: the model folds negative sideslip onto
    |beta| and mirrors the lateral coefficients, so a difference across zero would take its step there for a
    slope), rates 0, the controls at their means."""
    hist = [h for h in result.histories if h.maneuver not in result.holdout]
    alpha = float(np.mean(np.concatenate([h["alpha"] for h in hist])))
    pt = {"alpha": alpha, "beta": 2 * STEP, "p_hat": 0.0, "q_hat": 0.0, "r_hat": 0.0, "alpha_dot_hat": 0.0}
    for c in result.model.controls:
        pt[c] = float(np.mean(np.concatenate([h[c] for h in hist])))
    return pt


def model_derivatives(model, point) -> dict:
    out = {}
    for name, coef, variables in DERIVATIVES:
        total = 0.0
        for v in variables:
            lo, hi = dict(point), dict(point)
            lo[v] -= STEP
            hi[v] += STEP
            pts = {k: np.array([lo[k], hi[k]]) for k in point}
            y = model.evaluate(pts)[coef]
            total += float((y[1] - y[0]) / (2 * STEP))
        out[name] = total
    return out


def status(result, names) -> list[dict]:
    failed = dict(result.failed)
    warned = dict(result.warnings)
    out = []
    for n in names:
        if n in failed:
            out.append({"maneuver": n, "status": "refused", "message": failed[n]})
        elif n in warned:
            out.append({"maneuver": n, "status": "kept, outside its bounds in windows", "message": warned[n]})
        else:
            out.append({"maneuver": n, "status": "healthy", "message": ""})
    return out


def import_logs(data: Path, out: Path) -> dict:
    mapping = load_mapping(EXAMPLE / "mapping.toml")
    logs = {}
    for name in SOURCES:
        ms = import_file(data / name, mapping)
        write_imported(ms, out / "logs", force=True)
        logs.update({m.name: m for m in ms})
    from ebm.io.formats import read_log

    return {p.stem: read_log(p) for p in sorted((out / "logs").glob("*.csv")) if p.stem in logs}


#: the regression settings of the example's command (examples/attas/README.md): the maneuvers were flown
#: at different trims, so each gets an offset of its own; 'robust' for the lack of fit of real data
RECOMMENDED = RegressionConfig(selection="robust", maneuver_offsets=True)


def _cached(cache: dict):
    """A ``mapper`` for :func:`ebm.pipeline.run` that estimates each maneuver once over several runs."""
    def mapper(function, maneuvers):
        for m in maneuvers:
            if m.name not in cache:
                cache[m.name] = function(m)
            yield cache[m.name]
    return mapper


def linear_case(logs, aircraft, truth: dict, config: RegressionConfig, mapper) -> dict:
    """The linear range without Elv2 modeled with ``config``: derivatives at the cruise point against
    ``truth`` (the book's, converted), and Elv2's validation."""
    linear = run([logs[n] for n in LINEAR], aircraft, (HOLDOUT,), config=config, mapper=mapper)
    point = cruise_point(linear)
    ours = model_derivatives(linear.model, point)
    rows = [{"derivative": k, "ebm": ours[k], "book": truth[k], "relative_error": (ours[k] - truth[k]) / abs(truth[k]),
             "hit": bool(abs(ours[k] - truth[k]) <= TOLERANCE * abs(truth[k]))} for k in ours]
    return {"selection": config.selection, "maneuver_offsets": config.maneuver_offsets,
            "status": status(linear, LINEAR),
            "cruise_point": {"alpha_deg": float(np.degrees(point["alpha"])),
                             **{c: float(np.degrees(point[c])) for c in linear.model.controls}},
            "derivatives": rows, "hits": sum(r["hit"] for r in rows), "total": len(rows),
            "validation": validation(linear, HOLDOUT)}


def measure(data: Path, out: Path, every_rule: bool = False) -> dict:
    """All eight maneuvers estimated; the linear case with the example's settings and the default ones
    (with ``every_rule``, every selection rule with and without maneuver offsets)."""
    aircraft = load_aircraft(EXAMPLE / "attas.json")
    logs = import_logs(data, out)
    own, _ = aircraft_files_for(list(logs.values()), EXAMPLE / "attas.json")
    everything = run([logs[n] for n in LINEAR + STALLS], aircraft, (), aircraft_for=own)
    book = book_parameters(data.parent if (data.parent / "chapter07").is_dir() else None)
    lon, lat = flight_condition(logs, CASE11_MANEUVERS), flight_condition(logs, CASE03_MANEUVERS)
    truth = book_nondimensional(aircraft, book, lon, lat)
    mapper = _cached({})
    configs = [RECOMMENDED, RegressionConfig()]
    if every_rule:
        configs += [RegressionConfig(selection=rule, maneuver_offsets=off) for off in (False, True)
                    for rule in SELECTIONS if RegressionConfig(selection=rule, maneuver_offsets=off) not in configs]
    cases = [linear_case(logs, aircraft, truth, c, mapper) for c in configs]
    return {
        "all_maneuvers": status(everything, LINEAR + STALLS),
        "linear": cases[0], "linear_default": cases[1], "linear_every_rule": cases[2:],
        "book": {"source": book["source"], "case11": list(book["case11"]), "case03": list(book["case03"]),
                 "flight_condition_case11": lon, "flight_condition_case03": lat},
    }


def _settings(case: dict) -> str:
    return f"--selection {case['selection']}" + (" --maneuver-offsets" if case["maneuver_offsets"] else "")


def report(numbers: dict) -> str:
    lines = ["All eight maneuvers:"]
    for s in numbers["all_maneuvers"]:
        lines.append(f"  {s['maneuver']:20s} {s['status']}" + (f": {s['message'][:150]}" if s["status"] == "refused" else ""))
    lin = numbers["linear"]
    lines.append("")
    lines.append(f"The linear range without {HOLDOUT}, {_settings(lin)} (cruise point alpha "
                 f"{lin['cruise_point']['alpha_deg']:.2f} deg):")
    lines.append(f"{'derivative':>18s} {'ebm':>9s} {'book':>9s} {'error':>7s}")
    for r in lin["derivatives"]:
        lines.append(f"{r['derivative']:>18s} {r['ebm']:9.4g} {r['book']:9.4g} {100 * r['relative_error']:+6.0f}%"
                     + ("" if r["hit"] else "  *"))
    lines.append("")
    lines.append(f"{'settings':40s} {'within 25 %':>11s} {'Elv2 q Theil U':>15s} {'a_z R^2':>8s}")
    for case in [lin, numbers["linear_default"]] + numbers["linear_every_rule"]:
        v = case["validation"]
        q, az = (f"{v['q']['theil']:.3f}", f"{v['az']['r2']:.3f}") if v.get("estimated") else ("-", "-")
        lines.append(f"{_settings(case):40s} {case['hits']:>6d} of {case['total']} {q:>15s} {az:>8s}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=None, help="the book's flt_data folder (default: $EBM_ATTAS_DATA, else "
                    "data/attas/flt_data of this repository, git-ignored)")
    ap.add_argument("--out", default=str(HERE / "out" / "attas"), help="where the imported logs go (git-ignored)")
    ap.add_argument("--json", default=None, help="write the numbers here")
    ap.add_argument("--every-rule", action="store_true", help="also model the linear case with every selection rule, "
                    "with and without maneuver offsets")
    args = ap.parse_args(argv)
    args.data = data_folder(args.data)
    if not args.data:
        print("attas_accuracy: no data: give --data PATH/flt_data or set EBM_ATTAS_DATA (the recordings of "
              "Jategaonkar's book, not in this repository)", file=sys.stderr)
        return 2
    data = Path(args.data)
    missing = [s for s in SOURCES if not (data / s).is_file()]
    if missing:
        print(f"attas_accuracy: {data}: missing {', '.join(missing)}", file=sys.stderr)
        return 2
    numbers = measure(data, Path(args.out), args.every_rule)
    numbers.update(provenance())
    print(report(numbers))
    if args.json:
        write_json(args.json, numbers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
