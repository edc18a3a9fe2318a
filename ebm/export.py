"""Export an identified model as tables over (alpha, beta) and as a JSBSim aircraft.

The model (:class:`ebm.model.AeroModel`) blends per-subspace regressions whose
terms are the variables and their products with alpha or beta only
(:data:`ebm.regression.DEFAULT_CANDIDATES`, ``control_products``).  For fixed
(alpha, beta) every coefficient is therefore linear in the rates and controls::

    C(alpha, beta, v) = C_0(alpha, beta) + sum_v dC/dv(alpha, beta) * v

with ``v`` in ``p_hat = p b/2V``, ``q_hat = q c/2V``, ``r_hat = r b/2V``,
``alpha_dot_hat = alpha_dot c/2V`` (those the model uses) and the controls
[rad].  :func:`aero_tables` tabulates ``C_0`` and every ``dC/dv`` of the six
body-axis coefficients CX CY CZ Cl Cm Cn (moments about the aircraft's
``aero_reference``) on an alpha/beta breakpoint grid; :func:`jsbsim_aircraft_xml`
writes them as a JSBSim aircraft that flies the same equations.

Approximations, stated once:

* **Between breakpoints** the tables are bilinear in (alpha, beta), as JSBSim
  interpolates them; the model is a bilinear blend of local polynomials (up to
  second order in alpha and beta), so it is cubic-ish between breakpoints.  The
  grid holds every subspace edge and centre (where the blend's pieces meet),
  zero sideslip, and ``refine_alpha`` / ``refine_beta`` equal steps between
  them; :attr:`AeroTables.interpolation_error` says how far the tables depart
  from the model at the cell midpoints.
* **Steps.**  The model is discontinuous on a subspace centre line beyond which
  a subspace without a fit hands over to another (the weights of the fitted
  corners vanish there), and at zero sideslip of a folded grid.  Such a line
  becomes a breakpoint pair :data:`JUMP_HALF_WIDTH` apart, so the tables step
  too.  Where all four surrounding subspaces lack a fit the model takes the
  nearest fitted subspace, whose borders are not grid lines: there the tables
  smear the step over one cell (``interpolation_error`` against
  ``interpolation_error_fitted``).
* **Outside the grid** (alpha below the first or above the last subspace edge,
  |beta| beyond the last edge) a JSBSim table holds its edge value; the model
  goes on extrapolating its local polynomials until their factor bounds.
* **Clamping of rates and controls.**  Each term clamps its factors to the
  range of its subspace's data widened by that range on each side
  (:class:`ebm.regression.Term`), so the model is linear in ``v`` only inside
  those bounds.  The derivatives here are central differences at
  ``v = +-delta`` about zero (exact, up to rounding, where zero lies inside every
  bound, which :func:`linear_ranges` reports); beyond a bound the model holds the
  term's value and the tables do not.  :func:`linear_ranges` gives, per
  variable, the interval inside every subspace's bounds: there the tables are
  the model (up to interpolation in alpha, beta).
* **Negative sideslip.**  With a folded grid the model mirrors negative beta
  (CY, Cl, Cn odd; p_hat, r_hat, da, dr change sign).  The tables run over
  beta in [-max, +max] with the mirror already applied, so JSBSim need not
  mirror; the model's step at beta = 0 (the lateral intercepts of the |beta|
  fits need not vanish there) is kept as above, with zero itself on the upper
  side as in the model.

A model whose terms are not linear in the rates and controls (a candidate such
as ``de*de`` or ``q_hat*de`` given by the user) cannot be written this way and
is refused (:class:`ExportError`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from xml.sax.saxutils import escape

import numpy as np

from .aircraft import Aircraft
from .coefficients import COEFFICIENTS
from .frozen import FrozenMap
from .model import AeroModel
from .units import FT, SLUG

__all__ = [
    "ExportError",
    "AeroTables",
    "aero_tables",
    "linear_ranges",
    "jsbsim_aircraft_xml",
    "jsbsim_name",
    "control_property",
    "RATES",
    "TABLES_FORMAT",
]

TABLES_FORMAT = "ebm-aero-tables/1"
SLUG_FT2 = SLUG * FT**2  # [kg m^2]: the inertia goes in JSBSim's own unit (its kg m^2 factor is 1e-4 off)
#: The dimensionless rates a model may use, in table order.
RATES: tuple[str, ...] = ("p_hat", "q_hat", "r_hat", "alpha_dot_hat")
_AXES = (("CX", "X", "force"), ("CY", "Y", "force"), ("CZ", "Z", "force"),
         ("Cl", "ROLL", "span"), ("Cm", "PITCH", "chord"), ("Cn", "YAW", "span"))
_RATE_SOURCES = {  # JSBSim: the body rate relative to the air mass [rad/s] and b/2V or c/2V [s]
    "p_hat": ("velocities/p-aero-rad_sec", "aero/bi2vel"),
    "q_hat": ("velocities/q-aero-rad_sec", "aero/ci2vel"),
    "r_hat": ("velocities/r-aero-rad_sec", "aero/bi2vel"),
    "alpha_dot_hat": ("aero/alphadot-rad_sec", "aero/ci2vel"),
}


class ExportError(ValueError):
    """A model that cannot be exported as tables (names the coefficient, subspace and term)."""


def control_property(control: str) -> str:
    """The JSBSim property [rad] the exported aircraft reads control ``control`` from: ``fcs/ebm-<control>-rad``."""
    return f"fcs/ebm-{control}-rad"


def jsbsim_name(text: str) -> str:
    """A JSBSim aircraft (folder and file) name from ``text``: lower case letters, digits, '-' and '_'."""
    name = re.sub(r"[^a-z0-9_]+", "-", text.strip().lower()).strip("-")
    if not name:
        raise ExportError(f"aircraft name {text!r}: gives no usable JSBSim name (letters or digits needed)")
    return name


@dataclass(frozen=True)
class AeroTables:
    """The model as tables: ``C = base[C](alpha, beta) + sum_v derivatives[C][v](alpha, beta) * v``.

    ``alpha``, ``beta`` [rad] breakpoints (increasing); every table has shape
    ``(alpha.size, beta.size)``, entry ``[i, j]`` at ``(alpha[i], beta[j])``.
    ``variables`` are the rates (dimensionless) and controls [rad], in order.
    ``linear_range[v]`` = (lo, hi): where every subspace's fit is linear in v
    (:func:`linear_ranges`).  ``interpolation_error[C]`` the largest
    |tables - model| of ``C_0`` at the cell midpoints (rates and controls zero);
    ``interpolation_error_fitted[C]`` the same inside the subspaces that have all
    six fits (elsewhere the model falls back to the nearest fitted subspace, whose
    borders are not grid lines).
    """

    alpha: np.ndarray
    beta: np.ndarray
    variables: tuple[str, ...]
    controls: tuple[str, ...]
    base: FrozenMap
    derivatives: FrozenMap
    linear_range: FrozenMap
    interpolation_error: FrozenMap
    aircraft: str = ""
    delta: float = 1e-4
    interpolation_error_fitted: FrozenMap = FrozenMap({})

    def evaluate(self, points) -> dict[str, np.ndarray]:
        """CX..Cn by the tables at the points (mapping of arrays), interpolated bilinearly and held at the
        edges as JSBSim does; variables the tables have must be given (``alpha_dot_hat`` defaults to 0)."""
        pts = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in points.items()}
        for need in ("alpha", "beta"):
            if need not in pts:
                raise ExportError(f"the tables need '{need}' [rad] at every point")
        n = pts["alpha"].size
        pts.setdefault("alpha_dot_hat", np.zeros(n))
        missing = [v for v in self.variables if v not in pts]
        if missing:
            raise ExportError(f"the tables need {', '.join(missing)} at every point")
        ia, sa = _bracket(self.alpha, pts["alpha"])
        ib, sb = _bracket(self.beta, pts["beta"])

        def lookup(T):
            return ((1 - sa) * (1 - sb) * T[ia, ib] + sa * (1 - sb) * T[ia + 1, ib]
                    + (1 - sa) * sb * T[ia, ib + 1] + sa * sb * T[ia + 1, ib + 1])

        out = {}
        for c in COEFFICIENTS:
            total = lookup(self.base[c])
            for v in self.variables:
                total = total + lookup(self.derivatives[c][v]) * pts[v]
            out[c] = total
        return out

    def to_dict(self, source: str = "") -> dict:
        """The tables as a JSON-able object (format :data:`TABLES_FORMAT`); tables as lists of alpha rows."""
        return {
            "format": TABLES_FORMAT,
            "source": source,
            "aircraft": self.aircraft,
            "formula": "C = C_0(alpha, beta) + sum over variables v of dC/dv(alpha, beta) * v; "
                       "bilinear in alpha and beta between breakpoints, held at the edges",
            "coefficients": "body axes CX CY CZ (x forward, y right, z down) and Cl Cm Cn about the "
                            "aircraft's aero_reference; dimensionless",
            "breakpoints": {"alpha": {"unit": "rad", "values": self.alpha.tolist()},
                            "beta": {"unit": "rad", "values": self.beta.tolist(),
                                     "definition": "asin(v / V)"}},
            "variables": {v: {"unit": "rad" if v in self.controls else "-",
                              "definition": _DEFINITIONS.get(v, "control deflection [rad]"),
                              "linear_range": list(self.linear_range[v])}
                          for v in self.variables},
            "derivative_step": self.delta,
            "interpolation_error": {"note": "largest |table - model| of C_0 at the cell midpoints, rates and "
                                            "controls zero: everywhere, and inside the subspaces with all fits",
                                    "everywhere": dict(self.interpolation_error),
                                    "fitted_subspaces": dict(self.interpolation_error_fitted)},
            "tables": {c: {"C_0": self.base[c].tolist(),
                           **{v: self.derivatives[c][v].tolist() for v in self.variables}}
                       for c in COEFFICIENTS},
        }


_DEFINITIONS = {
    "p_hat": "p b / (2 V), p roll rate [rad/s], b span, V true airspeed",
    "q_hat": "q c / (2 V), q pitch rate [rad/s], c mean aerodynamic chord",
    "r_hat": "r b / (2 V), r yaw rate [rad/s]",
    "alpha_dot_hat": "alpha_dot c / (2 V), alpha_dot [rad/s]",
    "de": "elevator [rad], positive trailing edge down",
    "da": "aileron [rad], positive right aileron down",
    "dr": "rudder [rad], positive trailing edge left",
}


def _bracket(x: np.ndarray, q: np.ndarray):
    """Lower breakpoint index and fraction of ``q`` in ``x``, held at the ends."""
    if x.size == 1:
        return np.zeros(q.size, int), np.zeros(q.size)
    i = np.clip(np.searchsorted(x, q, side="right") - 1, 0, x.size - 2)
    s = np.clip((q - x[i]) / (x[i + 1] - x[i]), 0.0, 1.0)
    return i, s


def _refine(knots, n: int) -> np.ndarray:
    knots = np.unique(np.asarray(knots, dtype=float))
    if knots.size < 2:
        return knots
    pieces = [np.linspace(a, b, n + 1)[:-1] for a, b in zip(knots[:-1], knots[1:])]
    return np.concatenate(pieces + [knots[-1:]])


def _variables(model: AeroModel) -> tuple[str, ...]:
    """The rates and controls the model's fits use, in table order; refuses terms not linear in them."""
    used = set(model.variables) - {"alpha", "beta"}
    for (sid, coef), fit in model.fits.items():
        for t in fit.terms:
            others = [f for f in t.term.factors if f not in ("alpha", "beta")]
            if len(others) > 1:
                raise ExportError(
                    f"{coef} in subspace {sid}: term '{t.term.name}' is not linear in {' and '.join(sorted(set(others)))}; "
                    "tables over alpha and beta with linear rate and control terms cannot hold it")
    controls = [c for c in model.controls if c in used]
    extra = sorted(used - set(RATES) - set(controls))
    return tuple(r for r in RATES if r in used) + tuple(controls) + tuple(extra)


def linear_ranges(model: AeroModel, variables=None) -> dict[str, tuple[float, float]]:
    """Per variable, the interval inside every fitted term's factor bounds (where the model is linear in it).

    The intersection over all subspaces, so conservative: a subspace away from
    the flight condition may narrow it.  ``(-inf, inf)`` for a variable no term clamps.
    """
    names = _variables(model) if variables is None else tuple(variables)
    out = {v: [-math.inf, math.inf] for v in names}
    for fit in model.fits.values():
        for t in fit.terms:
            for f, (lo, hi) in zip(t.term.factors, t.term.bounds):
                if f in out:
                    out[f][0] = max(out[f][0], lo)
                    out[f][1] = min(out[f][1], hi)
    return {v: (float(lo), float(hi)) for v, (lo, hi) in out.items()}


def _tabulate(model: AeroModel, variables, alpha, beta, delta):
    """Base and derivative tables of CX..Cn on the alpha x beta breakpoints."""
    A, B = np.meshgrid(alpha, beta, indexing="ij")

    def at(**set_):
        pts = {"alpha": A.ravel(), "beta": B.ravel()}
        for v in variables:
            pts[v] = np.full(A.size, set_.get(v, 0.0))
        C = model.evaluate(pts)
        return {c: C[c].reshape(A.shape) for c in COEFFICIENTS}

    base = at()
    deriv = {c: {} for c in COEFFICIENTS}
    for v in variables:
        hi, lo = at(**{v: delta}), at(**{v: -delta})
        for c in COEFFICIENTS:
            deriv[c][v] = (hi[c] - lo[c]) / (2.0 * delta)
    return base, deriv


def _steps(model, variables, knots, other, delta, along_alpha: bool, tol: float):
    """Breakpoints for ``knots`` [rad] of one axis: a knot where the model steps across the line becomes a
    pair just either side (or just below and the knot itself, when the knot's value is the upper side's)."""
    eps = JUMP_HALF_WIDTH
    offsets = (-3 * eps, -eps, 0.0, eps, 3 * eps)
    lines = np.concatenate([knots + o for o in offsets])

    def tab(x):
        base, deriv = _tabulate(model, variables, x, other, delta) if along_alpha else \
            _tabulate(model, variables, other, x, delta)
        T = np.stack([base[c] for c in COEFFICIENTS] + [deriv[c][v] for c in COEFFICIENTS for v in variables])
        return T if along_alpha else np.swapaxes(T, 1, 2)  # (n_tables, n_lines, n_other)

    T = tab(lines)
    n = knots.size
    l3, l1, at, h1, h3 = (T[:, i * n:(i + 1) * n] for i in range(5))
    # the change across the line beyond what the slopes either side give (zero for a kink, a step stays)
    step = (h1 - l1) - 0.5 * ((l1 - l3) + (h3 - h1))
    upper = at - (h1 - 0.5 * (h3 - h1))  # the knot's own value against the upper side's, extrapolated
    scale = tol * np.maximum(1.0, np.abs(at))
    out = []
    for k, x in enumerate(knots):
        if np.all(np.abs(step[:, k]) <= scale[:, k]):
            out.append(x)
        elif np.all(np.abs(upper[:, k]) <= scale[:, k]):
            out += [x - eps, x]
        else:
            out += [x - eps, x + eps]
    return np.array(out)


#: Half-width [rad] of the breakpoint pair that holds a step of the model (across a subspace centre line
#: where a subspace without a fit takes over, or at zero sideslip of a folded grid).
JUMP_HALF_WIDTH = 1e-7


def aero_tables(model: AeroModel, refine_alpha: int = 4, refine_beta: int = 2, delta: float = 1e-4,
                step_tol: float = 1e-8) -> AeroTables:
    """Tabulate ``model`` (module docstring): base and derivative tables of CX..Cn over alpha and beta.

    The breakpoints are the subspace edges and centres and zero sideslip, with
    ``refine_alpha`` / ``refine_beta`` equal steps between them.  Where the model
    steps across one of these lines (a centre line beyond which a subspace
    without a fit hands over to another, zero sideslip of a folded grid) by more
    than ``step_tol`` (relative, for coefficients above 1), the line becomes a
    pair of breakpoints :data:`JUMP_HALF_WIDTH` either side, so that the bilinear
    tables hold the step.

    Parameters
    ----------
    refine_alpha, refine_beta : int
        Equal steps between consecutive subspace edges and centres (and zero sideslip).
    delta : float
        Half-step of the central differences in the rates (dimensionless) and controls [rad].

    Raises
    ------
    ExportError
        A term not linear in the rates and controls; a non-positive refinement or step.
    """
    if refine_alpha < 1 or refine_beta < 1:
        raise ExportError(f"refine_alpha = {refine_alpha}, refine_beta = {refine_beta}: must be >= 1")
    if not delta > 0:
        raise ExportError(f"delta = {delta}: must be > 0")
    variables = _variables(model)
    ranges = linear_ranges(model, variables)
    g = model.grid
    a_edges = np.asarray(g.alpha_edges, dtype=float)
    a_knots = np.unique(np.concatenate([a_edges, 0.5 * (a_edges[:-1] + a_edges[1:])]))
    b_edges = np.asarray(g.beta_edges, dtype=float)
    b_knots = np.concatenate([b_edges, 0.5 * (b_edges[:-1] + b_edges[1:]), [0.0]])
    bmax = float(np.max(np.abs(b_edges)))
    if g.fold_sideslip:
        b_knots = np.abs(b_knots)
        b_knots = np.concatenate([b_knots, -b_knots])
    else:
        b_knots = np.concatenate([b_knots, [-bmax, bmax]])
    b_knots = np.unique(b_knots)
    alpha0, beta0 = _refine(a_knots, refine_alpha), _refine(b_knots, refine_beta)
    alpha = np.unique(np.concatenate([np.setdiff1d(alpha0, a_knots),
                                      _steps(model, variables, a_knots, beta0, delta, True, step_tol)]))
    beta = np.unique(np.concatenate([np.setdiff1d(beta0, b_knots),
                                     _steps(model, variables, b_knots, alpha, delta, False, step_tol)]))
    base, deriv = _tabulate(model, variables, alpha, beta, delta)
    tables = AeroTables(
        alpha=alpha, beta=beta, variables=variables, controls=tuple(v for v in variables if v not in RATES),
        base=FrozenMap(base), derivatives=FrozenMap({c: FrozenMap(d) for c, d in deriv.items()}),
        linear_range=FrozenMap(ranges), interpolation_error=FrozenMap({}), aircraft=model.aircraft, delta=delta,
    )
    # departure from the model at the cell midpoints, base tables (rates and controls zero); not inside a step
    am, bm = 0.5 * (alpha[:-1] + alpha[1:]), 0.5 * (beta[:-1] + beta[1:])
    am, bm = am[np.diff(alpha) > 2.5 * JUMP_HALF_WIDTH], bm[np.diff(beta) > 2.5 * JUMP_HALF_WIDTH]
    Am, Bm = np.meshgrid(am, bm, indexing="ij")
    pts = {"alpha": Am.ravel(), "beta": Bm.ravel(), **{v: np.zeros(Am.size) for v in variables}}
    exact, tab = model.evaluate(pts), tables.evaluate(pts)
    fitted = _in_fitted_subspaces(model, pts["alpha"], pts["beta"])
    err, err_fitted = {}, {}
    for c in COEFFICIENTS:
        e = np.abs(exact[c] - tab[c])
        err[c] = float(np.max(e))
        err_fitted[c] = float(np.max(e[fitted])) if fitted.any() else float("nan")
    return AeroTables(**{**tables.__dict__, "interpolation_error": FrozenMap(err),
                         "interpolation_error_fitted": FrozenMap(err_fitted)})


def _in_fitted_subspaces(model: AeroModel, alpha, beta) -> np.ndarray:
    """Whether each point lies in a subspace with all six coefficients fitted (|beta| on a folded grid)."""
    g = model.grid
    b = np.abs(beta) if g.fold_sideslip else beta
    j = np.searchsorted(g.alpha_edges, alpha, side="right") - 1
    i = np.searchsorted(g.beta_edges, b, side="right") - 1
    nb, na = g.shape
    out = np.zeros(alpha.size, bool)
    ok = (i >= 0) & (i < nb) & (j >= 0) & (j < na)
    for k in np.flatnonzero(ok):
        sid = g.subspace_id(int(i[k]), int(j[k]))
        out[k] = all((f := model.fit(sid, c)) is not None and f.status == "fitted" for c in COEFFICIENTS)
    return out


# ---------------------------------------------------------------------------
# JSBSim


def _num(x: float) -> str:
    return f"{float(x):.12g}"


def _table_xml(name: str, T: np.ndarray, alpha: np.ndarray, beta: np.ndarray, indent: str) -> str:
    lines = [f'{indent}<table name="{name}">',
             f'{indent}  <independentVar lookup="row">aero/alpha-rad</independentVar>',
             f'{indent}  <independentVar lookup="column">aero/beta-rad</independentVar>',
             f"{indent}  <tableData>",
             f"{indent}    " + " ".join(_num(b) for b in beta)]
    for i, a in enumerate(alpha):
        lines.append(f"{indent}    {_num(a)} " + " ".join(_num(v) for v in T[i]))
    lines += [f"{indent}  </tableData>", f"{indent}</table>"]
    return "\n".join(lines)


def _var_property(v: str) -> str:
    return control_property(v) if v not in RATES else f"aero/ebm/{v}"


def jsbsim_aircraft_xml(tables: AeroTables, aircraft: Aircraft, name: str, source: str = "") -> str:
    """The JSBSim aircraft file (``<fdm_config>``) that flies ``tables`` with ``aircraft``'s mass and geometry.

    * metrics: wing area, span, chord [m, m^2]; the centre of mass at the
      structural origin and AERORP at ``aero_reference`` (structural axes: x
      aft, y right, z up, so body (x, y, z) is structural (-x, y, -z));
    * mass_balance: mass [kg] and inertia about the centre of mass, in slug ft^2
      (JSBSim's unit: its kg m^2 conversion differs from the exact one by 1e-4).
      ebm's ``Ixz`` is the product of inertia ``integral x z dm`` (the tensor's
      xz element is ``-Ixz``).  JSBSim, with ``negated_crossproduct_inertia="true"``
      (its default, written out here, and the only behaviour of versions before
      the attribute), puts ``<ixz>`` into the tensor as it stands, so ``<ixz>``
      is ``-Ixz``.  Checked against JSBSim 1.3.3: with ``<ixz>`` = +Ixz its roll
      and yaw accelerations are those of ebm's equations with the opposite Ixz
      (tests/ebm/test_export.py flies both);
    * aerodynamics in body axes X Y Z (forward, right, down) and ROLL PITCH YAW,
      each ``qbar S (C_0 + sum dC/dv v)`` (times b, c, b for the moments) about
      AERORP, JSBSim moving them to the centre of mass by ``r x F`` as ebm does;
    * no propulsion and no ground contact (a glider in the air; JSBSim needs neither);
    * the controls are properties [rad] the user sets: ``fcs/ebm-<control>-rad``.
    """
    x, y, z = aircraft.aero_reference
    I = aircraft.inertia
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    controls = "\n".join(f"    {control_property(c):28s} {_DEFINITIONS.get(c, 'control deflection [rad]')}"
                         for c in tables.controls) or "    (the model uses no control)"
    lin = "\n".join(f"    {v:14s} {lo:+.4g} .. {hi:+.4g}" for v, (lo, hi) in tables.linear_range.items())
    header = f"""<?xml version="1.0"?>
<!--
  {escape(name)}: aerodynamic model identified by ebm (Estimation-Before-Modeling)
  from {escape(source or 'an ebm model')} for aircraft '{escape(tables.aircraft or aircraft.name)}', written {when}.

  Aerodynamics: body-axis coefficients CX CY CZ Cl Cm Cn, each
      C = C_0(alpha, beta) + sum_v dC/dv(alpha, beta) * v
  tabulated over aero/alpha-rad ({len(tables.alpha)} breakpoints, {math.degrees(tables.alpha[0]):.1f} to
  {math.degrees(tables.alpha[-1]):.1f} deg) and aero/beta-rad ({len(tables.beta)} breakpoints, +-{math.degrees(tables.beta[-1]):.1f} deg), bilinear
  between breakpoints and held at the edges.  Rates: p_hat = p b/2V, q_hat = q c/2V,
  r_hat = r b/2V, alpha_dot_hat = alpha_dot c/2V (properties aero/ebm/<rate>).
  Moments about AERORP (ebm's aero_reference).

  Set the controls [rad] through these properties (0 at start):
{controls}

  The tables are the ebm model where every rate and control lies inside
  (intersection of all subspaces' factor bounds; beyond them ebm's model holds
  a term's value):
{lin}
  Largest |table - model| of C_0 at cell midpoints, inside the subspaces with
  all six fits: {', '.join(f'{c} {e:.2g}' for c, e in tables.interpolation_error_fitted.items())};
  everywhere (the model's nearest-subspace fallback has borders off the grid):
  {', '.join(f'{c} {e:.2g}' for c, e in tables.interpolation_error.items())}.

  No propulsion, no ground contact: start it in the air (ic/h-sl-ft, ic/u-fps ...).
-->
<fdm_config name="{escape(name)}" version="2.0" release="ALPHA">
  <fileheader>
    <author>ebm export</author>
    <description>{escape(tables.aircraft or aircraft.name)}: ebm-identified aerodynamics from {escape(source or 'an ebm model')}</description>
  </fileheader>
  <metrics>
    <wingarea unit="M2">{_num(aircraft.wing_area)}</wingarea>
    <wingspan unit="M">{_num(aircraft.span)}</wingspan>
    <chord unit="M">{_num(aircraft.chord)}</chord>
    <location name="AERORP" unit="M"><x>{_num(-x + 0.0)}</x><y>{_num(y + 0.0)}</y><z>{_num(-z + 0.0)}</z></location>
    <location name="VRP" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="EYEPOINT" unit="M"><x>0</x><y>0</y><z>0</z></location>
  </metrics>
  <mass_balance negated_crossproduct_inertia="true">
    <!-- kg m^2: Ixx {_num(I.Ixx)}, Iyy {_num(I.Iyy)}, Izz {_num(I.Izz)}, Ixz (integral x z dm) {_num(I.Ixz)} -->
    <ixx unit="SLUG*FT2">{_num(I.Ixx / SLUG_FT2)}</ixx>
    <iyy unit="SLUG*FT2">{_num(I.Iyy / SLUG_FT2)}</iyy>
    <izz unit="SLUG*FT2">{_num(I.Izz / SLUG_FT2)}</izz>
    <ixy unit="SLUG*FT2">0</ixy>
    <ixz unit="SLUG*FT2">{_num(-I.Ixz / SLUG_FT2)}</ixz>
    <iyz unit="SLUG*FT2">0</iyz>
    <emptywt unit="KG">{_num(aircraft.mass)}</emptywt>
    <location name="CG" unit="M"><x>0</x><y>0</y><z>0</z></location>
  </mass_balance>
  <ground_reactions/>
  <propulsion/>
  <flight_control name="ebm">
{chr(10).join(f'    <property value="0">{control_property(c)}</property>' for c in tables.controls)}
  </flight_control>
  <aerodynamics>
"""
    body = []
    for v in tables.variables:
        if v in RATES:
            rate, scale = _RATE_SOURCES[v]
            body.append(f'    <function name="aero/ebm/{v}">\n      <description>{_DEFINITIONS[v]}</description>\n'
                        f"      <product><property>{rate}</property><property>{scale}</property></product>\n"
                        f"    </function>")
    lengths = {"force": "", "span": "<property>metrics/bw-ft</property>", "chord": "<property>metrics/cbarw-ft</property>"}
    for coef, axis, length in _AXES:
        terms = [_table_xml(f"aero/ebm/{coef}_0", tables.base[coef], tables.alpha, tables.beta, "          ")]
        for v in tables.variables:
            terms.append("          <product>\n"
                         f"            <property>{_var_property(v)}</property>\n"
                         + _table_xml(f"aero/ebm/{coef}_{v}", tables.derivatives[coef][v], tables.alpha, tables.beta,
                                      "            ")
                         + "\n          </product>")
        body.append(f'    <axis name="{axis}">\n'
                    f'      <function name="aero/ebm/{axis.lower()}">\n'
                    f"        <description>qbar S {'' if length == 'force' else ('b ' if length == 'span' else 'c ')}"
                    f"({coef}_0 + sum dC/dv v)</description>\n"
                    f"        <product>\n          <property>aero/qbar-psf</property>\n"
                    f"          <property>metrics/Sw-sqft</property>\n"
                    + (f"          {lengths[length]}\n" if lengths[length] else "")
                    + "          <sum>\n" + "\n".join(terms) + "\n          </sum>\n"
                    "        </product>\n      </function>\n    </axis>")
    return header + "\n".join(body) + "\n  </aerodynamics>\n</fdm_config>\n"
