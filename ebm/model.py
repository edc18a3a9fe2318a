"""The identified aerodynamic model: per-subspace regression fits evaluated anywhere (Eq. 42).

Each subspace's fit is a local model about that subspace's mean (Eq. 42)::

    C = C_mean + C_alpha (alpha - alpha_mean) + C_beta (beta - beta_mean) + C_q q_hat + ...

Continuity across subspace borders: the model blends the local models of the
subspaces whose *centres* surround the point, with bilinear weights in
(alpha, |beta|) between the centres.  Every local model is evaluated at the
point itself (not at its centre), so within a subspace the blend is the local
model's own shape; at a centre line the weight of the model being replaced
is zero, so the coefficients are continuous everywhere.  Beyond the outer
centres the weights are held at the edge.  A corner subspace without a fit
for that coefficient (too few samples, ill-conditioned, poorly excited) drops out and the
remaining weights are renormalised; with none of the four, the nearest
fitted subspace is used.

Negative sideslip: when the grid folds, the point is mirrored (beta, p_hat,
r_hat, da, dr change sign), evaluated, and CY, Cl, Cn are mirrored back.

``model.json`` (:meth:`AeroModel.to_dict` / :meth:`AeroModel.from_dict`) keeps
the grid, the fold, the regression settings (with the structure-selection rule)
and every fit with its terms' definitions (means and orthogonalisation
constants), values, colour-corrected standard errors ``se`` beside the nominal
``se_nominal``, partial F, and the residual colour the errors were made with
(``runs``, ``tau``, ``n_eff``, ``lags``; :mod:`ebm.regression`).  A file
written before these keys existed reads with NaN for them and its rule as
'nominal'.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .coefficients import COEFFICIENTS, LATERAL_ODD, body_to_wind
from .frozen import FrozenMap
from .regression import Fit, RegressionConfig, Term, TermFit, stepwise
from .subspaces import SubspaceGrid, partition

__all__ = ["AeroModel", "identify", "ModelError", "MODEL_FORMAT"]

MODEL_FORMAT = "ebm-model/1"


class ModelError(ValueError):
    """A model file or an evaluation request that cannot be served (names the key or variable)."""


@dataclass(frozen=True)
class AeroModel:
    """All coefficients' fits on a subspace grid.

    ``fits[(subspace_id, coefficient)]`` is a :class:`~ebm.regression.Fit`.
    ``variables`` are the inputs the fits use (beyond alpha and beta).
    """

    grid: SubspaceGrid
    fits: FrozenMap
    aircraft: str = ""
    controls: tuple[str, ...] = ()
    config: RegressionConfig = field(default_factory=RegressionConfig)
    _cache: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def variables(self) -> tuple[str, ...]:
        names = {f for fit in self.fits.values() for t in fit.terms for f in t.term.factors}
        return tuple(sorted(names))

    def fit(self, subspace: str, coefficient: str) -> Fit | None:
        return self.fits.get((subspace, coefficient))

    def unfitted(self) -> dict[str, tuple[str, ...]]:
        """The coefficients that no subspace fits, each with the statuses of its fits (why): the model
        cannot give them anywhere, so it cannot be flown."""
        out = {}
        for coef in COEFFICIENTS:
            mine = [f for (_, c), f in self.fits.items() if c == coef]
            if not any(f.status == "fitted" for f in mine):
                out[coef] = tuple(sorted({f.status for f in mine})) or ("no samples",)
        return out

    # --- evaluation ---------------------------------------------------------

    def _centres(self):
        a = 0.5 * (self.grid.alpha_edges[:-1] + self.grid.alpha_edges[1:])
        b = 0.5 * (self.grid.beta_edges[:-1] + self.grid.beta_edges[1:])
        return a, b

    def evaluate(self, points) -> dict[str, np.ndarray]:
        """CX, CY, CZ, Cl, Cm, Cn, CL, CD at the points (mapping of arrays: alpha, beta [rad], rates, controls).

        ``alpha_dot_hat`` defaults to zero (quasi-steady) when absent; other
        variables the model uses must be given.

        Raises
        ------
        ModelError
            A variable the model needs is missing.
        """
        pts = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in points.items()}
        for need in ("alpha", "beta"):
            if need not in pts:
                raise ModelError(f"the model needs '{need}' [rad] at every point")
        n = pts["alpha"].size
        if "alpha_dot_hat" not in pts:
            pts["alpha_dot_hat"] = np.zeros(n)
        missing = [v for v in self.variables if v not in pts]
        if missing:
            raise ModelError(f"the model needs {', '.join(missing)} at every point (rates dimensionless, controls in rad)")
        mirrored = np.zeros(n, bool)
        if self.grid.fold_sideslip:
            mirrored = pts["beta"] < 0
            for k in LATERAL_ODD:
                if k in pts:
                    pts[k] = np.where(mirrored, -pts[k], pts[k])
        out = {c: self._blend(c, pts) for c in COEFFICIENTS}
        for c in ("CY", "Cl", "Cn"):
            out[c] = np.where(mirrored, -out[c], out[c])
        beta = np.where(mirrored, -pts["beta"], pts["beta"])
        CL, CD, _ = body_to_wind(out["CX"], out["CY"], out["CZ"], pts["alpha"], beta)
        out["CL"], out["CD"] = CL, CD
        return out

    def evaluate_one(self, point) -> dict[str, float]:
        """:meth:`evaluate` at one point given as floats, without arrays (CX..Cn only; the simulator's inner loop)."""
        import bisect

        pt = dict(point)
        pt.setdefault("alpha_dot_hat", 0.0)
        mirrored = self.grid.fold_sideslip and pt["beta"] < 0
        if mirrored:
            for k in LATERAL_ODD:
                if k in pt:
                    pt[k] = -pt[k]
        if self._cache is None:
            a_c, b_c = self._centres()
            object.__setattr__(self, "_cache", (a_c.tolist(), b_c.tolist()))
        a_c, b_c = self._cache

        def bracket(c, x):
            if len(c) == 1:
                return 0, 0, 0.0
            j = min(max(bisect.bisect_left(c, x) - 1, 0), len(c) - 2)
            s = min(max((x - c[j]) / (c[j + 1] - c[j]), 0.0), 1.0)
            return j, j + 1, s

        j0, j1, sa = bracket(a_c, pt["alpha"])
        i0, i1, sb = bracket(b_c, pt["beta"])
        corners = ((i0, j0, (1 - sa) * (1 - sb)), (i0, j1, sa * (1 - sb)), (i1, j0, (1 - sa) * sb), (i1, j1, sa * sb))
        out = {}
        for coef in COEFFICIENTS:
            total = weight = 0.0
            for i, j, w in corners:
                if w == 0.0:
                    continue
                fit = self.fits.get((self.grid.subspace_id(i, j), coef))
                if fit is not None and fit.status == "fitted":
                    total += w * fit.predict_one(pt)
                    weight += w
            if weight > 0.0:
                out[coef] = total / weight
            else:
                out[coef] = float(self._nearest(coef, {k: np.array([v]) for k, v in pt.items()})[0])
        if mirrored:
            for c in ("CY", "Cl", "Cn"):
                out[c] = -out[c]
        return out

    def _blend(self, coefficient: str, pts) -> np.ndarray:
        a_c, b_c = self._centres()
        alpha, beta = pts["alpha"], pts["beta"]
        n = alpha.size
        ja = np.clip(np.searchsorted(a_c, alpha) - 1, 0, a_c.size - 2) if a_c.size > 1 else np.zeros(n, int)
        ib = np.clip(np.searchsorted(b_c, beta) - 1, 0, b_c.size - 2) if b_c.size > 1 else np.zeros(n, int)
        sa = np.clip((alpha - a_c[ja]) / (a_c[np.minimum(ja + 1, a_c.size - 1)] - a_c[ja] + (a_c.size == 1)), 0, 1)
        sb = np.clip((beta - b_c[ib]) / (b_c[np.minimum(ib + 1, b_c.size - 1)] - b_c[ib] + (b_c.size == 1)), 0, 1)
        total = np.zeros(n)
        weight = np.zeros(n)
        cache: dict[tuple[int, int], np.ndarray] = {}
        corners = ((0, 0, (1 - sa) * (1 - sb)), (1, 0, sa * (1 - sb)), (0, 1, (1 - sa) * sb), (1, 1, sa * sb))
        for da, db, w in corners:
            jj = np.minimum(ja + da, a_c.size - 1)
            ii = np.minimum(ib + db, b_c.size - 1)
            for i_, j_ in set(zip(ii.tolist(), jj.tolist())):
                sel = (ii == i_) & (jj == j_)
                fit = self.fits.get((self.grid.subspace_id(i_, j_), coefficient))
                if fit is None or fit.status != "fitted":
                    continue
                key = (i_, j_)
                if key not in cache:
                    cache[key] = fit.predict(pts)
                total[sel] += w[sel] * cache[key][sel]
                weight[sel] += w[sel]
        empty = weight <= 0
        if empty.any():
            total[empty], weight[empty] = self._nearest(coefficient, {k: v[empty] for k, v in pts.items()}), 1.0
        return total / weight

    def _nearest(self, coefficient: str, pts) -> np.ndarray:
        a_c, b_c = self._centres()
        fitted = [(i, j) for i in range(b_c.size) for j in range(a_c.size)
                  if (f := self.fits.get((self.grid.subspace_id(i, j), coefficient))) is not None and f.status == "fitted"]
        if not fitted:
            raise ModelError(f"no subspace has a fit for {coefficient}")
        out = np.empty(pts["alpha"].size)
        d = np.array([[(pts["alpha"] - a_c[j]) ** 2 + (pts["beta"] - b_c[i]) ** 2 for i, j in fitted]])[0]
        best = np.argmin(d, axis=0)
        for k, (i, j) in enumerate(fitted):
            sel = best == k
            if sel.any():
                out[sel] = self.fits[(self.grid.subspace_id(i, j), coefficient)].predict({x: v[sel] for x, v in pts.items()})
        return out

    # --- files ----------------------------------------------------------------

    def to_dict(self) -> dict:
        """The ``model.json`` object."""
        fits = []
        for (sid, coef), f in self.fits.items():
            fits.append({
                "subspace": sid, "coefficient": coef, "status": f.status, "samples": f.n, "message": f.message,
                "intercept": f.intercept, "intercept_se": f.intercept_se, "r2": f.r2, "s2": f.s2, "condition": f.condition,
                "lack_of_fit": f.lack_of_fit, "adequate": f.adequate,
                "intercept_se_nominal": f.intercept_se_nominal, "selection": f.selection, "runs": f.runs,
                "tau": f.tau, "n_eff": f.n_eff, "lags": f.lags,
                "terms": [{"name": t.term.name, "factors": list(t.term.factors), "means": list(t.term.means),
                           "ortho": list(t.term.ortho), "bounds": [list(b) for b in t.term.bounds],
                           "value": t.value, "se": t.se, "partial_f": t.partial_f, "se_nominal": t.se_nominal}
                          for t in f.terms],
            })
        c = self.config
        return {
            "format": MODEL_FORMAT,
            "aircraft": self.aircraft,
            "controls": list(self.controls),
            "grid": {"alpha_edges_deg": np.degrees(self.grid.alpha_edges).tolist(),
                     "beta_edges_deg": np.degrees(self.grid.beta_edges).tolist(),
                     "fold_sideslip": self.grid.fold_sideslip},
            "regression": {"f_enter": c.f_enter, "f_remove": c.f_remove, "min_samples": c.min_samples,
                           "samples_per_parameter": c.samples_per_parameter,
                           "max_condition": c.max_condition, "max_lack_of_fit": c.max_lack_of_fit, "min_excitation": c.min_excitation, "forced": list(c.forced), "candidates": list(c.candidates),
                           "control_products": list(c.control_products), "max_terms": c.max_terms,
                           "selection": c.selection, "alpha_enter": c.alpha_enter, "alpha_remove": c.alpha_remove,
                           "lag_factor": c.lag_factor, "covariance": c.covariance,
                           "maneuver_offsets": c.maneuver_offsets, "primary_uncorrected": c.primary_uncorrected},
            "fits": fits,
        }

    @classmethod
    def from_dict(cls, d, source: str = "model") -> "AeroModel":
        """Read a ``model.json`` object back (the inverse of :meth:`to_dict`)."""
        try:
            if d.get("format") != MODEL_FORMAT:
                raise ModelError(f"{source}: format = {d.get('format')!r}: expected {MODEL_FORMAT!r}")
            g = d["grid"]
            grid = SubspaceGrid(np.radians(g["alpha_edges_deg"]), np.radians(g["beta_edges_deg"]), bool(g["fold_sideslip"]))
            r = d["regression"]
            config = RegressionConfig(
                f_enter=float(r["f_enter"]), f_remove=float(r["f_remove"]), min_samples=int(r["min_samples"]),
                samples_per_parameter=float(r.get("samples_per_parameter", 4.0)),
                max_condition=float(r["max_condition"]), max_lack_of_fit=float(r.get("max_lack_of_fit", 2.0)),
                min_excitation=float(r.get("min_excitation", 0.0)), forced=tuple(r["forced"]), candidates=tuple(r["candidates"]),
                control_products=tuple(r["control_products"]), max_terms=int(r["max_terms"]),
                # a file without a selection rule was made by the nominal one (the only rule before 'effective')
                selection=str(r.get("selection", "nominal")), alpha_enter=float(r.get("alpha_enter", 0.05)),
                alpha_remove=float(r.get("alpha_remove", 0.10)), lag_factor=float(r.get("lag_factor", 3.0)),
                covariance=str(r.get("covariance", "morelli")), maneuver_offsets=bool(r.get("maneuver_offsets", False)),
                # a file without it was made before the primary terms had a test of their own
                primary_uncorrected=bool(r.get("primary_uncorrected", False)),
            )
            fits = {}
            for f in d["fits"]:
                terms = tuple(
                    TermFit(Term(t["name"], tuple(t["factors"]), tuple(float(m) for m in t["means"]),
                                 tuple(float(o) for o in t["ortho"]),
                                 tuple((float(lo), float(hi)) for lo, hi in t.get("bounds", ()))),
                            float(t["value"]), _num(t["se"]), _num(t["partial_f"]), _num(t.get("se_nominal")))
                    for t in f["terms"]
                )
                fits[(f["subspace"], f["coefficient"])] = Fit(
                    f["coefficient"], f["subspace"], f["status"], int(f["samples"]), _num(f["intercept"]),
                    _num(f["intercept_se"]), terms, _num(f["r2"]), _num(f["s2"]), _num(f["condition"]),
                    f.get("message", ""), _num(f.get("lack_of_fit")), config.max_lack_of_fit,
                    _num(f.get("intercept_se_nominal")), str(f.get("selection", "")), int(f.get("runs", 0)),
                    _num(f.get("tau")), _num(f.get("n_eff")), int(f.get("lags", 0)),
                )
        except ModelError:
            raise
        except (KeyError, TypeError, ValueError) as e:
            raise ModelError(f"{source}: not a valid model file ({type(e).__name__}: {e})") from None
        return cls(grid, FrozenMap(fits), d.get("aircraft", ""), tuple(d.get("controls", ())), config)


def identify(histories, grid: SubspaceGrid, controls=(), config: RegressionConfig = RegressionConfig(),
             aircraft: str = "") -> tuple[AeroModel, dict]:
    """Sort coefficient histories into ``grid`` and fit every coefficient in every subspace.

    Each subspace's fits get its samples' maneuver labels (:attr:`~ebm.subspaces.SubspaceSamples.maneuver`),
    from which :func:`~ebm.regression.stepwise` finds the time-contiguous runs of samples (and the folds of
    the 'cv' rule).  Returns the model and the :func:`~ebm.subspaces.partition` of the samples.
    """
    parts = partition(histories, grid)
    fits = {}
    for sid, ss in parts.items():
        for coef in COEFFICIENTS:
            fits[(sid, coef)] = stepwise(sid, coef, ss.data, config, controls=tuple(controls), maneuver=ss.maneuver)
    return AeroModel(grid, FrozenMap(fits), aircraft, tuple(controls), config), parts


def _num(v) -> float:
    """A number of model.json; null (strict JSON's "not available") is NaN."""
    return float("nan") if v is None else float(v)
