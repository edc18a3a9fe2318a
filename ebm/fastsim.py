"""The validation flight compiled: :func:`ebm.simulate.fly_model`'s loop and the model's evaluation in numba.

The validation simulation (paper, "Model Validation") evaluates the identified model four to eight
times per sample interval; in Python each evaluation walks the fits' terms as objects and costs most
of a campaign's run time.  Here the model is laid out once as arrays (:func:`compile_model`) and the
whole flight runs in one compiled loop (:func:`fly_compiled`), step for step what
:func:`ebm.simulate.fly_model` does (that Python loop stays as the reference; the tests hold the two
equal):

* the point: ``alpha = atan2(w, u)``, ``beta = asin(v / V)``, the rates made dimensionless
  (``p b / 2V``, ``q c / 2V``, ``r b / 2V``, ``alpha_dot c / 2V``) and the controls interpolated
  linearly in time (:func:`numpy.interp`);
* the coefficients: :meth:`ebm.model.AeroModel.evaluate_one` (Eq. 41 in each fitted corner subspace,
  blended bilinearly between the subspace centres, the nearest fitted subspace where no corner has a
  fit, negative sideslip mirrored when the grid folds), each term centred, orthogonalised and its
  factors held within their bounds as :meth:`ebm.regression.Term.value_at` does;
* the specific forces and moments from the coefficients (the definitions under Eq. 2,
  :func:`ebm.dynamics.specific_forces_moments`) at the ISA density (:mod:`ebm.atmosphere`);
* the rigid body, Eqs. (2), (3), (5) (:func:`ebm.dynamics.f`), by RK4 with the quaternion
  renormalised after each step (Eq. 22); an ``alpha_dot_hat`` term resolved by one fixed-point pass;
  the flight stops where it leaves the envelope (V < 3 m/s, |alpha| > 90 deg, not finite).

State indices come from :mod:`ebm.states` (passed to the kernel as an index array).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from . import atmosphere
from .coefficients import COEFFICIENTS, LATERAL_ODD
from .dynamics import DynamicsParams, _moment_arms
from .simulate import left_envelope

__all__ = ["CompiledModel", "compile_model", "coefficients_at", "fly_compiled", "POINT_VARIABLES"]

#: The point vector's first entries; the model's controls follow in its order.
POINT_VARIABLES: tuple[str, ...] = ("alpha", "beta", "p_hat", "q_hat", "r_hat", "alpha_dot_hat")


@dataclass(frozen=True)
class CompiledModel:
    """An :class:`~ebm.model.AeroModel` as arrays (coefficient ``c`` in COEFFICIENTS order, subspace row
    ``i`` (|beta|), column ``j`` (alpha)); ``variables`` the order of the point vector."""

    variables: tuple[str, ...]
    alpha_centres: np.ndarray  # (na,)
    beta_centres: np.ndarray  # (nb,)
    fold: bool
    odd: np.ndarray  # (n_var,) bool: mirrored with the sideslip
    fitted: np.ndarray  # (6, nb, na) bool
    intercept: np.ndarray  # (6, nb, na)
    first_term: np.ndarray  # (6, nb, na) int: index of the fit's first term
    n_terms: np.ndarray  # (6, nb, na) int
    term_value: np.ndarray  # (T,)
    term_factors: np.ndarray  # (T,) int: number of factors
    factor_var: np.ndarray  # (T, F) int: index into the point vector
    factor_mean: np.ndarray  # (T, F)
    factor_lo: np.ndarray  # (T, F): -inf where the term has no bounds
    factor_hi: np.ndarray  # (T, F)
    ortho: np.ndarray  # (T, F + 1): c0, then one per factor
    nearest_i: np.ndarray  # (6, K) int: the fitted subspaces in the Python model's search order
    nearest_j: np.ndarray  # (6, K) int
    n_nearest: np.ndarray  # (6,) int


def compile_model(model) -> CompiledModel:
    """Lay ``model`` (an :class:`~ebm.model.AeroModel`) out as arrays for :func:`fly_compiled`."""
    a_c, b_c = model._centres()
    na, nb = a_c.size, b_c.size
    variables = POINT_VARIABLES + tuple(c for c in model.controls if c not in POINT_VARIABLES)
    index = {v: k for k, v in enumerate(variables)}
    missing = [v for v in model.variables if v not in index]
    if missing:
        raise ValueError(f"the model uses {', '.join(missing)}, which is neither a flight variable nor a control")
    fitted = np.zeros((6, nb, na), bool)
    intercept = np.zeros((6, nb, na))
    first, count = np.zeros((6, nb, na), np.int64), np.zeros((6, nb, na), np.int64)
    terms = []
    for c, coef in enumerate(COEFFICIENTS):
        for i in range(nb):
            for j in range(na):
                fit = model.fits.get((model.grid.subspace_id(i, j), coef))
                if fit is None or fit.status != "fitted":
                    continue
                fitted[c, i, j] = True
                intercept[c, i, j] = fit.intercept
                first[c, i, j], count[c, i, j] = len(terms), len(fit.terms)
                terms.extend(fit.terms)
    F = max([len(t.term.factors) for t in terms], default=1)
    T = max(len(terms), 1)
    value, nf = np.zeros(T), np.zeros(T, np.int64)
    var, mean = np.zeros((T, F), np.int64), np.zeros((T, F))
    lo, hi = np.full((T, F), -np.inf), np.full((T, F), np.inf)
    ortho = np.zeros((T, F + 1))
    for k, tf in enumerate(terms):
        t = tf.term
        value[k], nf[k] = tf.value, len(t.factors)
        for f, (name, m) in enumerate(zip(t.factors, t.means)):
            var[k, f], mean[k, f] = index[name], m
            if t.bounds:
                lo[k, f], hi[k, f] = t.bounds[f]
        ortho[k, : len(t.ortho)] = t.ortho
    near = [[(i, j) for i in range(nb) for j in range(na) if fitted[c, i, j]] for c in range(6)]
    K = max(max((len(n) for n in near), default=1), 1)
    ni, nj = np.zeros((6, K), np.int64), np.zeros((6, K), np.int64)
    for c, n in enumerate(near):
        for k, (i, j) in enumerate(n):
            ni[c, k], nj[c, k] = i, j
    return CompiledModel(
        variables, np.asarray(a_c, float), np.asarray(b_c, float), bool(model.grid.fold_sideslip),
        np.array([v in LATERAL_ODD for v in variables]), fitted, intercept, first, count,
        value, nf, var, mean, lo, hi, ortho, ni, nj, np.array([len(n) for n in near], np.int64),
    )


# --------------------------------------------------------------------------------------------------------
# the model at one point (AeroModel.evaluate_one)


@njit(cache=True)
def _bracket(c, x):
    """Lower and upper centre and the weight of the upper one (bisect as evaluate_one does)."""
    n = c.size
    if n == 1:
        return 0, 0, 0.0
    j = np.searchsorted(c, x, side="left") - 1  # bisect_left - 1
    j = min(max(j, 0), n - 2)
    s = min(max((x - c[j]) / (c[j + 1] - c[j]), 0.0), 1.0)
    return j, j + 1, s


@njit(cache=True)
def _predict(c, i, j, pt, intercept, first, count, value, nf, var, mean, lo, hi, ortho):
    """Eq. (41) of the fit of coefficient c in subspace (i, j) at the point (Fit.predict_one)."""
    y = intercept[c, i, j]
    k0 = first[c, i, j]
    for k in range(k0, k0 + count[c, i, j]):
        if nf[k] == 1:
            tv = min(max(pt[var[k, 0]], lo[k, 0]), hi[k, 0]) - mean[k, 0]
        else:
            tv = 1.0
            for f in range(nf[k]):
                tv *= min(max(pt[var[k, f]], lo[k, f]), hi[k, f]) - mean[k, f]
            tv -= ortho[k, 0]
            for f in range(nf[k]):
                tv -= ortho[k, f + 1] * (min(max(pt[var[k, f]], lo[k, f]), hi[k, f]) - mean[k, f])
        y += value[k] * tv
    return y


@njit(cache=True)
def _coefficients(pt_in, a_c, b_c, fold, odd, fitted, intercept, first, count, value, nf, var, mean, lo, hi, ortho,
                  near_i, near_j, n_near):
    """CX CY CZ Cl Cm Cn at the point (the blend of AeroModel.evaluate_one)."""
    pt = pt_in.copy()
    mirrored = fold and pt[1] < 0.0
    if mirrored:
        for k in range(pt.size):
            if odd[k]:
                pt[k] = -pt[k]
    j0, j1, sa = _bracket(a_c, pt[0])
    i0, i1, sb = _bracket(b_c, pt[1])
    ci = (i0, i0, i1, i1)
    cj = (j0, j1, j0, j1)
    cw = ((1 - sa) * (1 - sb), sa * (1 - sb), (1 - sa) * sb, sa * sb)
    out = np.empty(6)
    for c in range(6):
        total = 0.0
        weight = 0.0
        for k in range(4):
            w = cw[k]
            if w == 0.0:
                continue
            if fitted[c, ci[k], cj[k]]:
                total += w * _predict(c, ci[k], cj[k], pt, intercept, first, count, value, nf, var, mean, lo, hi, ortho)
                weight += w
        if weight > 0.0:
            out[c] = total / weight
        else:  # the nearest fitted subspace centre (the first of equals, as numpy's argmin)
            best, best_d = 0, np.inf
            for k in range(n_near[c]):
                d = (pt[0] - a_c[near_j[c, k]]) ** 2 + (pt[1] - b_c[near_i[c, k]]) ** 2
                if d < best_d:
                    best, best_d = k, d
            out[c] = _predict(c, near_i[c, best], near_j[c, best], pt, intercept, first, count, value, nf, var, mean,
                              lo, hi, ortho)
    if mirrored:
        out[1], out[3], out[5] = -out[1], -out[3], -out[5]
    return out


def coefficients_at(compiled: CompiledModel, point) -> dict[str, float]:
    """CX..Cn at one point (a mapping of floats, ``alpha_dot_hat`` zero when absent) by the compiled
    evaluation; :meth:`ebm.model.AeroModel.evaluate_one` is its reference."""
    cm = compiled
    pt = np.array([float(point.get(v, 0.0)) if v == "alpha_dot_hat" else float(point[v]) for v in cm.variables])
    C = _coefficients(pt, cm.alpha_centres, cm.beta_centres, cm.fold, cm.odd, cm.fitted, cm.intercept, cm.first_term,
                      cm.n_terms, cm.term_value, cm.term_factors, cm.factor_var, cm.factor_mean, cm.factor_lo,
                      cm.factor_hi, cm.ortho, cm.nearest_i, cm.nearest_j, cm.n_nearest)
    return dict(zip(COEFFICIENTS, C.tolist()))


# --------------------------------------------------------------------------------------------------------
# the flight (fly_model)


@njit(cache=True)
def _density(h):
    """ISA density [kg/m^3] at h [m] (ebm.atmosphere.isa, unchecked)."""
    T0, P0, G, R, LAPSE, H11 = atmosphere.T0, atmosphere.P0, atmosphere.G0_ISA, atmosphere.R_AIR, atmosphere.LAPSE, \
        atmosphere.H_TROPOPAUSE
    if h <= H11:
        T = T0 + LAPSE * h
        p = P0 * (T / T0) ** (-G / (LAPSE * R))
    else:
        T = atmosphere.T11
        p = atmosphere.P11 * np.exp(-G * (h - H11) / (R * T))
    return p / (R * T)


@njit(cache=True)
def _kinematic_rates(x, ix, consts, gyro, g):
    """Eqs. (2), (3), (5): the derivative of the kinematic states (u v w p q r q0 q1 q2 q3 z) given X..N."""
    u, v, w = x[ix[0]], x[ix[1]], x[ix[2]]
    p, q, r = x[ix[3]], x[ix[4]], x[ix[5]]
    q0, q1, q2, q3 = x[ix[6]], x[ix[7]], x[ix[8]], x[ix[9]]
    X, Y, Z, L, M, N = x[ix[11]], x[ix[12]], x[ix[13]], x[ix[14]], x[ix[15]], x[ix[16]]
    C1, C2, C4, C5, C6, C8, C9, C11 = consts[0], consts[1], consts[2], consts[3], consts[4], consts[5], consts[6], \
        consts[7]
    c13 = 2.0 * (q1 * q3 - q0 * q2)
    c23 = 2.0 * (q2 * q3 + q0 * q1)
    c33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    d = np.empty(11)
    d[0] = r * v - q * w + g * c13 + X  # Eq. (2)
    d[1] = p * w - r * u + g * c23 + Y
    d[2] = q * u - p * v + g * c33 + Z
    d[3] = C1 * p * q + C2 * q * r + L + C4 * N + gyro[0, 0] * p + gyro[0, 1] * q + gyro[0, 2] * r
    d[4] = C5 * p * r + C6 * (r * r - p * p) + M + gyro[1, 0] * p + gyro[1, 1] * q + gyro[1, 2] * r
    d[5] = C8 * p * q + C9 * q * r + C11 * L + N + gyro[2, 0] * p + gyro[2, 1] * q + gyro[2, 2] * r
    d[6] = 0.5 * (-p * q1 - q * q2 - r * q3)  # Eq. (3)
    d[7] = 0.5 * (p * q0 + r * q2 - q * q3)
    d[8] = 0.5 * (q * q0 - r * q1 + p * q3)
    d[9] = 0.5 * (r * q0 + q * q1 - p * q2)
    d[10] = c13 * u + c23 * v + c33 * w  # Eq. (5)
    return d


@njit(cache=True)
def _inside(xk, ix):
    for k in range(xk.size):
        if not np.isfinite(xk[k]):
            return False
    u, v, w = xk[ix[0]], xk[ix[1]], xk[ix[2]]
    return np.sqrt(u * u + v * v + w * w) >= 3.0 and abs(np.arctan2(w, u)) <= np.pi / 2


@njit(cache=True)
def _full_state(xk, tk, alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales, aero_ref, m_arrays):
    """x_base with the kinematic states xk and X..N from the model (fly_model's full_state)."""
    a_c, b_c, fold, odd, fitted, intercept, first, count, value, nf, var, mean, lo, hi, ortho, near_i, near_j, \
        n_near = m_arrays
    span, chord, area, mass = geometry[0], geometry[1], geometry[2], geometry[3]
    x = x_base.copy()
    for k in range(11):
        x[ix[k]] = xk[k]
    u, v, w = xk[0], xk[1], xk[2]
    p, q, r = xk[3], xk[4], xk[5]
    V = np.sqrt(u * u + v * v + w * w)
    rho = _density(-xk[10])
    pt = np.empty(6 + ctrl.shape[0])
    pt[0] = np.arctan2(w, u)
    pt[1] = np.arcsin(min(max(v / V, -1.0), 1.0))
    pt[2] = p * span / (2 * V)
    pt[3] = q * chord / (2 * V)
    pt[4] = r * span / (2 * V)
    pt[5] = alpha_dot * chord / (2 * V)
    for k in range(ctrl.shape[0]):
        pt[6 + k] = np.interp(tk, tc, ctrl[k])
    C = _coefficients(pt, a_c, b_c, fold, odd, fitted, intercept, first, count, value, nf, var, mean, lo, hi, ortho,
                      near_i, near_j, n_near)
    qS = 0.5 * rho * V * V * area  # definitions under Eq. (2)
    fx, fy, fz = qS * C[0], qS * C[1], qS * C[2]
    rx, ry, rz = aero_ref[0], aero_ref[1], aero_ref[2]
    mx = qS * arms[0] * C[3] + (ry * fz - rz * fy)
    my = qS * arms[1] * C[4] + (rz * fx - rx * fz)
    mz = qS * arms[2] * C[5] + (rx * fy - ry * fx)
    if loads.shape[0] == 6:  # the engines' force and moment about the centre of mass, linear between samples
        fx += np.interp(tk, tc, loads[0])
        fy += np.interp(tk, tc, loads[1])
        fz += np.interp(tk, tc, loads[2])
        mx += np.interp(tk, tc, loads[3])
        my += np.interp(tk, tc, loads[4])
        mz += np.interp(tk, tc, loads[5])
    x[ix[11]], x[ix[12]], x[ix[13]] = fx / mass, fy / mass, fz / mass
    x[ix[14]], x[ix[15]], x[ix[16]] = mx * scales[0], my * scales[1], mz * scales[2]
    for k in range(gm_rates.size):
        x[gm_rates[k]] = 0.0  # the Gauss-Markov derivative states play no part here
    return x


@njit(cache=True)
def _rates(xk, tk, uses_alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales, aero_ref, m_arrays,
           consts, gyro, g):
    x = _full_state(xk, tk, 0.0, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales, aero_ref, m_arrays)
    d = _kinematic_rates(x, ix, consts, gyro, g)
    if uses_alpha_dot:
        u, w = xk[0], xk[2]
        alpha_dot = (u * d[2] - w * d[0]) / (u * u + w * w)
        x = _full_state(xk, tk, alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales, aero_ref, m_arrays)
        d = _kinematic_rates(x, ix, consts, gyro, g)
    return d, x


@njit(cache=True)
def _fly(x_base, t, substeps, uses_alpha_dot, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales, aero_ref, m_arrays,
         consts, gyro, g):
    N = t.size
    xs = np.full((N, x_base.size), np.nan)
    xk = np.empty(11)
    for k in range(11):
        xk[k] = x_base[ix[k]]
    stopped = -1  # the sample after which the flight left the envelope; -1: it did not
    d = np.zeros(11)
    x_full = x_base.copy()
    for k in range(N):
        ok = _inside(xk, ix)
        if ok:
            d, x_full = _rates(xk, t[k], uses_alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales,
                               aero_ref, m_arrays, consts, gyro, g)
        finite = True
        for i in range(x_full.size):
            if not np.isfinite(x_full[i]):
                finite = False
        if not ok or not finite:
            stopped = k - 1 if k else 0
            break
        xs[k] = x_full
        if k == N - 1:
            break
        h = (t[k + 1] - t[k]) / substeps
        tt = t[k]
        for step in range(substeps):
            if step == 0:
                k1 = d
            else:
                k1 = _rates(xk, tt, uses_alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales, aero_ref,
                            m_arrays, consts, gyro, g)[0]
            k2 = _rates(xk + 0.5 * h * k1, tt + 0.5 * h, uses_alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry,
                        arms, scales, aero_ref, m_arrays, consts, gyro, g)[0]
            k3 = _rates(xk + 0.5 * h * k2, tt + 0.5 * h, uses_alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry,
                        arms, scales, aero_ref, m_arrays, consts, gyro, g)[0]
            k4 = _rates(xk + h * k3, tt + h, uses_alpha_dot, x_base, ix, gm_rates, tc, ctrl, loads, geometry, arms, scales,
                        aero_ref, m_arrays, consts, gyro, g)[0]
            xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            if not _inside(xk, ix):
                break
            nq = np.sqrt(xk[6] ** 2 + xk[7] ** 2 + xk[8] ** 2 + xk[9] ** 2)  # Eq. (22)
            for i in range(6, 10):
                xk[i] = xk[i] / nq
            tt += h
    return xs, stopped


def fly_compiled(model, aircraft, x0, t, controls, control_t=None, layout=None, substeps: int = 2,
                 compiled: CompiledModel | None = None, loads=None):
    """:func:`ebm.simulate.fly_model` in the compiled loop: the same arguments and the same
    ``(xs, stopped_at, message)``; ``compiled`` reuses a :func:`compile_model` of ``model``."""
    S = aircraft.layout if layout is None else layout
    cm = compile_model(model) if compiled is None else compiled
    params = DynamicsParams.from_aircraft(aircraft, S)
    c = params.constants
    t = np.ascontiguousarray(t, dtype=float)
    tc = t if control_t is None else np.ascontiguousarray(control_t, dtype=float)
    names = cm.variables[len(POINT_VARIABLES):]
    absent = [n for n in names if n not in controls and n in model.variables]
    if absent:
        raise ValueError(f"the model uses the control(s) {', '.join(absent)}, which the flight is not given")
    # a control the model does not use and the flight does not give stays zero (it enters no term)
    ctrl = np.array([np.asarray(controls[n], dtype=float) if n in controls else np.zeros(tc.size) for n in names],
                    dtype=float).reshape(len(names), tc.size)
    gm = np.arange(S.n)[S.GM]
    ix = np.array([S.IU, S.IV, S.IW, S.IP, S.IQ, S.IR, S.IQ0, S.IQ1, S.IQ2, S.IQ3, S.ZPOS,
                   S.IX, S.IY, S.IZ, S.IL, S.IM, S.IN], np.int64)
    if not np.array_equal(ix[:11], np.arange(11)):
        raise ValueError("the compiled flight expects the kinematic states first (u..z), as ebm.states lays them out")
    arms, scales = _moment_arms(aircraft)
    m_arrays = (cm.alpha_centres, cm.beta_centres, cm.fold, cm.odd, cm.fitted, cm.intercept, cm.first_term,
                cm.n_terms, cm.term_value, cm.term_factors, cm.factor_var, cm.factor_mean, cm.factor_lo, cm.factor_hi,
                cm.ortho, cm.nearest_i, cm.nearest_j, cm.n_nearest)
    load_rows = (np.zeros((0, tc.size)) if loads is None else
                 np.ascontiguousarray(np.asarray(loads, dtype=float).reshape(tc.size, 6).T))
    xs, stopped = _fly(
        np.asarray(x0, dtype=float).copy(), t, int(substeps), "alpha_dot_hat" in model.variables, ix,
        np.concatenate([gm[1::3], gm[2::3]]).astype(np.int64), tc, ctrl, load_rows,
        np.array([aircraft.span, aircraft.chord, aircraft.wing_area, aircraft.mass]), np.asarray(arms, float),
        np.asarray(scales, float), np.asarray(aircraft.aero_reference, dtype=float),
        m_arrays, np.array([c.C1, c.C2, c.C4, c.C5, c.C6, c.C8, c.C9, c.C11]), np.asarray(c.gyro, float),
        float(params.g))
    if stopped < 0:
        return xs, None, "flew the whole maneuver"
    at = float(t[stopped])
    return xs, at, left_envelope(at)
