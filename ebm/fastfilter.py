"""Compiled extended Kalman filter and modified Bryson-Frazier smoother for the EBM model.

The same filter as :func:`ebm.ekf.ekf` followed by :func:`ebm.smoother.mbf_smoother` on the model
that :func:`ebm.estimation.estimation_problem` builds (Eqs. 2-36 of the paper), compiled with numba
and written for the structure of that model.  :mod:`ebm.ekf` and :mod:`ebm.smoother` stay the
reference: this module reproduces them to rounding (``tests/ebm/test_fastfilter.py`` holds it to
1e-9) and :func:`ebm.estimation.estimate` falls back to them for anything it does not support
(:func:`unsupported_reason`).

Block structure
---------------
With the states of :mod:`ebm.states` in three blocks, kinematic ``K`` (u v w p q r q0..q3 z, 11),
Gauss-Markov ``G`` (X X_dot X_ddot .. N N_ddot, 18) and calibrations ``C`` (gyro biases and vane
calibrations, random constants), the Jacobian of Eq. (21) is::

        | F_KK(x)  F_KG  0 |      F_KK  state dependent (Eqs. 2, 3, 5)
    F = |   0      F_GG  0 |      F_KG  constant: X..N enter u_dot..r_dot (Eq. 2)
        |   0       0    0 |      F_GG  constant: the triple-integrator shifts (Eq. 6b)

and every product of such matrices keeps the form, so the transition matrix of a step (RK4 of
``Phi_dot = F Phi``, Eq. 21) and its midpoint counterpart are::

          | A  B   0 |      A (11 x 11), B (11 x 18): RK4 products of the stage Jacobians
    Phi = | 0  S_G 0 |      S_G (18 x 18): block diagonal, one 3 x 3 block per quantity, state independent
          | 0  0   I |      calibrations: identity

The kernel computes only A, B and S_G (zero blocks are never multiplied; A and B are kept side by
side as the 11 x 29 "K rows" of Phi, S_G as its six 3 x 3 blocks), the covariance propagation
``P <- Phi P Phi^T + Q_d`` (Eq. 20 in its exact form, as :mod:`ebm.ekf`) as two block
left-multiplications, and ``Q_d`` (Simpson, as the reference) from the diagonal Q as rank-one terms
on the few states with process noise (kinematic and ``*_ddot``; the calibrations, random constants,
have none unless tuned so, and then a diagonal term).  The RK4 substeps of one sampling interval
(two by default, up to :data:`_MERGED`) share one covariance propagation: with ``Psi_j`` the
transition from substep j to the interval's end, the step-by-step recursion of Eq. (20) equals
``P <- T P T^T + sum_j Psi_j Q_d,j Psi_j^T`` over the interval's transition T, and each substep's
rank-one noise terms are carried by the columns of ``Psi_j`` (:func:`_propagate_interval`).
H (Eq. 24) has at most eight non-zeros per channel (:data:`_H_WIDTH`): products with it run over a
fixed per-channel column pattern.

The update (Eqs. 23, 25, 26) takes ``U = P H^T`` along that pattern and the Cholesky factor of D:
``K^T = Lc^-T (Lc^-1 U^T)``.  The Joseph form ``(I - K H) P (I - K H)^T + K R K^T`` and the adjoint
update ``(I - K H)^T Lambda (I - K H)`` (Eq. 34) multiply by the explicit ``I - K H`` as the reference
does (written out as ``P - K U^T - ...`` they cancel where an update shrinks a variance by orders of
magnitude, after a data gap, and drift from the reference by 1e-10 there), but only by its rows
that differ from the identity's: those of the states H measures (22 of 38 with the paper's
sensors), so each sandwich costs 2 r n^2, not 2 n^3.  The dense products go to BLAS (dgemm through
numba's own ``numba_xxgemm``, the entry its ``np.dot`` uses); everything else is written out in loops.
The numerical core runs without numba's reference counting (:func:`_core`): only the two passes,
which allocate, count references.

Stored per sample
-----------------
For the backward pass (Eqs. 31-36), per sample k (n = 38 states, m = 14 channels, the counts of
the default 38-state model with its 14 channels in parentheses):

* x_k(+) (n) and P_k(+) packed lower triangle (n (n + 1) / 2 = 741);
* the interval's transition blocks A (121), B (198) and S_G's diagonal blocks (6 x 3 x 3 = 54);
* K_k^T (m x n = 532), zero rows for channels not used at k;
* H_k's values on its column pattern (m x 8 = 112);
* D_k^-1 over the used channels (m x m = 196), and ``c_k = H_k^T D_k^-1 dz_k`` (n = 38).

That is 1992 doubles, 15,936 bytes per sample (:func:`stored_bytes_per_sample`), freed when the
smoother has run (the reference's FilterResult holds P(-), P(+), Phi, K, H, D and H^T D^-1 H:
7,165 doubles, 57 kB per sample).  Backwards, Eq. (33) is ``(I - K H)^T lambda - c_k``, Eq. (34) the sandwich above
plus ``H^T D^-1 H`` along H's pattern, and ``Phi^T lambda``, ``Phi^T Lambda Phi`` (Eqs. 31-32, exact
over the interval as in :mod:`ebm.smoother`) go by the blocks of Phi.  The results kept are the
filtered and smoothed states and variances (diagonals only), the innovations, the diagonal of D
over all channels, log det D over the used channels (for the innovation likelihood of
:func:`ebm.hypotheses.filter_nll`), the NIS, the used mask, and the noise statistics of
:mod:`ebm.noise` (the smoothed measurement variance per channel, a process-noise statistic per
Gauss-Markov block and per state): 240 doubles and 14 booleans, 1,934 bytes per sample more,
17,870 bytes in all.  A 1-hour 50 Hz log (180,000 samples) thus holds about 3.2 GB while it runs
and keeps 0.35 GB; the time per sample does not depend on the length.

Supported: the layout of :mod:`ebm.states` without ``extra`` states, any number of vanes, the
channels of :mod:`ebm.measurements` (the attitude reference with its wrapped phi and psi
included), diagonal Q and R, the quaternion normalisation of Eq. (22), any RK4 substep count.
Anything else, or a model whose callbacks do not agree with the kernel's f, F, h, H at the
prior, runs the reference (:func:`unsupported_reason` says why).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .dynamics import DynamicsParams
from .ekf import FilterError, FilterResult
from .measurements import ATTITUDE, WRAPPED_CHANNELS, MeasurementModel
from .smoother import SmootherResult
from .states import GM_QUANTITIES, S as _S, StateLayout

try:  # numba is a dependency; without it every model runs the reference
    from numba import njit, types

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        return (lambda f: f) if not args or not callable(args[0]) else args[0]


#: numba options of every kernel function: cached on disk; fused multiply-add, reassociated sums,
#: division by a reciprocal and no signed zeros (rounding differences far below the 1e-9 the kernel is
#: held to), never the no-NaN/no-inf flags (the filter checks for non-finite numbers)
_JIT = dict(cache=True, fastmath={"contract", "reassoc", "arcp", "nsz"})


def _jit(fn, **options):
    """``numba.njit`` with the options of ``_JIT``; without the disk cache where numba finds no writable
    place for it (it then compiles once per process)."""
    try:
        return njit(**_JIT, **options)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return njit(**{**_JIT, "cache": False}, **options)(fn)


def _core(fn):
    """:func:`_jit` without numba's reference counting (``_nrt=False``), for the numerical core: functions
    that allocate nothing and return no array, so that their array arguments and the views they take stay
    owned by the caller.  With it, each call and each view took an atomic increment and decrement, 12 % of
    the run's time (``benchmarks/bench_estimation.py``)."""
    return _jit(fn, _nrt=False)


if HAVE_NUMBA:
    #: numba's own BLAS entry (what its ``np.dot`` calls; resolved by name, so cached code finds it):
    #: ``numba_xxgemm(kind, transa, transb, m, n, k, *alpha, A, lda, B, ldb, *beta, C, ldc)``, column-major
    _xxgemm = types.ExternalFunction("numba_xxgemm", types.intc(
        types.char, types.char, types.char, types.intp, types.intp, types.intp, types.voidptr, types.voidptr,
        types.intp, types.voidptr, types.intp, types.voidptr, types.voidptr, types.intp))


__all__ = ["unsupported_reason", "filter_and_smooth", "kernel_model", "evaluate_model", "stored_bytes_per_sample",
           "HAVE_NUMBA"]

# --- the blocks, from ebm.states (the only place that knows indices) -----------------------------
_NK = _S.GM.start  #: kinematic states u..z: the state-dependent part of the dynamics
_G0, _G1 = _S.GM.start, _S.GM.stop  #: the Gauss-Markov block
_NG = _G1 - _G0
_C0 = _S.CAL.start  #: first calibration state; the calibrations run to the end (no extra states)
_NGM = len(GM_QUANTITIES)  #: Gauss-Markov quantities X..N
_GMO = _NG // _NGM  #: their order (value, rate, acceleration)
_IU, _IV, _IW, _IP, _IQ, _IR = _S.IU, _S.IV, _S.IW, _S.IP, _S.IQ, _S.IR
_IQ0, _IQ1, _IQ2, _IQ3 = _S.IQ0, _S.IQ1, _S.IQ2, _S.IQ3
_IZPOS = _S.ZPOS
_IX, _IY, _IZ, _IL, _IM, _IN = _S.IX, _S.IY, _S.IZ, _S.IL, _S.IM, _S.IN
_IBP = _S.GYRO_BIAS.start
_MOMENT_COLS = (_IL, _IM, _IN)
assert _G0 == _NK and _C0 == _G1 and _NGM * _GMO == _NG, "the kernel's blocks K, G, C follow each other"

# --- measurement channels ------------------------------------------------------------------------
_AX, _AY, _AZ, _PDOT, _QDOT, _RDOT, _PM, _QM, _RM, _VM, _ALPHA, _BETA, _HM, _PHI, _THETA, _PSI = range(16)
_CODES = {"ax": _AX, "ay": _AY, "az": _AZ, "pdot": _PDOT, "qdot": _QDOT, "rdot": _RDOT,
          "p": _PM, "q": _QM, "r": _RM, "V": _VM, "h": _HM, "phi": _PHI, "theta": _THETA, "psi": _PSI}
#: the most non-zeros of one row of H (an accelerometer with its bias: p q r L M N, the force, the bias; a
#: vane or the airspeed: u v w p q r, scale, bias)
_H_WIDTH = 8

#: relative agreement the model check asks of the callbacks and the kernel's f, F, h, H
_CHECK_TOLERANCE = 1e-9


class KernelModel(NamedTuple):
    """The EBM model as arrays for the kernel (see :func:`kernel_model`).

    cst (9,)          C1 C2 C4 C5 C6 C8 C9 C11 g of Eq. (2) [SI]
    gyro (3, 3)       I^-1 [H_engine]x [1/s] (dynamics.InertiaConstants.gyro)
    FKK0 (11, 11)     constant part of F_KK (the gyroscopic entries)
    FKG (11, 18)      F_KG, and FGG (6, 3, 3) the diagonal blocks of F_GG: the constant blocks of F
    kind (m,)         channel code per row of z
    pos (m, 3)        sensor position per row [m] (accelerometer, probe, vane; zero otherwise)
    cal (m, 2)        scale-factor and bias state of a row: a vane's, or the further sensor calibrations
                      of another channel (:data:`ebm.states.SENSOR_CALIBRATIONS`); -1 where none
    hcol (m, 9)       the columns of H a row can fill (-1 pads)
    """

    cst: np.ndarray
    gyro: np.ndarray
    FKK0: np.ndarray
    FKG: np.ndarray
    FGG: np.ndarray
    kind: np.ndarray
    pos: np.ndarray
    cal: np.ndarray
    hcol: np.ndarray


# =================================================================================================
# the model: f, F_KK, h, H for one state (Eqs. 2-18, 21, 24)


@_core
def _gemm(A, ta, B, tb, C, ab):
    """``C = op(A) op(B)`` by BLAS dgemm, ``op`` the transpose where ``ta`` (``tb``) is true.  A, B and C
    are C-contiguous (whole arrays, row slices or reshaped buffers); ``ab`` holds alpha = 1, beta = 0."""
    m, n = C.shape
    k = A.shape[0] if ta else A.shape[1]
    if m == 0 or n == 0:
        return
    if k == 0:
        for i in range(m):
            for j in range(n):
                C[i, j] = 0.0
        return
    # row-major C = op(A) op(B) is column-major C^T = op(B)^T op(A)^T, each array its own transpose there
    _xxgemm(100, 84 if tb else 78, 84 if ta else 78, n, m, k, ab[0:].ctypes, B.ctypes, B.shape[1], A.ctypes,
            A.shape[1], ab[1:].ctypes, C.ctypes, n)  # 100 'd', 84 'T', 78 'N'


@_core
def _copy2(src, dst):
    """``dst[:, :] = src`` for 2-D arrays of one shape that do not overlap."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@_core
def _f(x, km, out):
    """``out = f(x)``: Eq. (2) kinetics, (3) quaternion kinematics, (5) altitude, (6b) Gauss-Markov
    shifts, (7) zero for the calibrations."""
    C1, C2, C4, C5, C6, C8, C9, C11, g = (km.cst[0], km.cst[1], km.cst[2], km.cst[3], km.cst[4], km.cst[5],
                                          km.cst[6], km.cst[7], km.cst[8])
    G = km.gyro
    u, v, w, p, q, r = x[_IU], x[_IV], x[_IW], x[_IP], x[_IQ], x[_IR]
    q0, q1, q2, q3 = x[_IQ0], x[_IQ1], x[_IQ2], x[_IQ3]
    X, Y, Z, L, M, N = x[_IX], x[_IY], x[_IZ], x[_IL], x[_IM], x[_IN]
    c13 = 2.0 * (q1 * q3 - q0 * q2)
    c23 = 2.0 * (q2 * q3 + q0 * q1)
    c33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    for i in range(out.size):
        out[i] = 0.0
    out[_IU] = r * v - q * w + g * c13 + X  # Eq. (2)
    out[_IV] = p * w - r * u + g * c23 + Y
    out[_IW] = q * u - p * v + g * c33 + Z
    out[_IP] = C1 * p * q + C2 * q * r + L + C4 * N + G[0, 0] * p + G[0, 1] * q + G[0, 2] * r
    out[_IQ] = C5 * p * r + C6 * (r * r - p * p) + M + G[1, 0] * p + G[1, 1] * q + G[1, 2] * r
    out[_IR] = C8 * p * q + C9 * q * r + C11 * L + N + G[2, 0] * p + G[2, 1] * q + G[2, 2] * r
    out[_IQ0] = 0.5 * (-p * q1 - q * q2 - r * q3)  # Eq. (3)
    out[_IQ1] = 0.5 * (p * q0 + r * q2 - q * q3)
    out[_IQ2] = 0.5 * (q * q0 - r * q1 + p * q3)
    out[_IQ3] = 0.5 * (r * q0 + q * q1 - p * q2)
    out[_IZPOS] = c13 * u + c23 * v + c33 * w  # Eq. (5)
    for b in range(_NGM):  # Eq. (6b): value' = rate, rate' = acceleration (the constant blocks of F_GG)
        o = _G0 + _GMO * b
        for i in range(_GMO):
            s = 0.0
            for j in range(_GMO):
                s += km.FGG[b, i, j] * x[o + j]
            out[o + i] = s


@_core
def _jacobian_kk(x, km, F):
    """``F = F_KK(x)``, the state-dependent block of Eq. (21) (dynamics._jacobian_one)."""
    C1, C2, C5, C6, C8, C9, g = km.cst[0], km.cst[1], km.cst[3], km.cst[4], km.cst[5], km.cst[6], km.cst[8]
    u, v, w, p, q, r = x[_IU], x[_IV], x[_IW], x[_IP], x[_IQ], x[_IR]
    q0, q1, q2, q3 = x[_IQ0], x[_IQ1], x[_IQ2], x[_IQ3]
    _copy2(km.FKK0, F)
    F[_IU, _IV], F[_IU, _IW], F[_IU, _IQ], F[_IU, _IR] = r, -q, -w, v
    F[_IV, _IU], F[_IV, _IW], F[_IV, _IP], F[_IV, _IR] = -r, p, w, -u
    F[_IW, _IU], F[_IW, _IV], F[_IW, _IP], F[_IW, _IQ] = q, -p, -v, u
    d13 = (-2 * q2, 2 * q3, -2 * q0, 2 * q1)  # gradients of the gravity direction (Eq. 2) over q0..q3
    d23 = (2 * q1, 2 * q0, 2 * q3, 2 * q2)
    d33 = (2 * q0, -2 * q1, -2 * q2, 2 * q3)
    for j in range(4):
        F[_IU, _IQ0 + j] = g * d13[j]
        F[_IV, _IQ0 + j] = g * d23[j]
        F[_IW, _IQ0 + j] = g * d33[j]
        F[_IZPOS, _IQ0 + j] = u * d13[j] + v * d23[j] + w * d33[j]  # Eq. (5)
    F[_IP, _IP] += C1 * q
    F[_IP, _IQ] += C1 * p + C2 * r
    F[_IP, _IR] += C2 * q
    F[_IQ, _IP] += C5 * r - 2.0 * C6 * p
    F[_IQ, _IR] += C5 * p + 2.0 * C6 * r
    F[_IR, _IP] += C8 * q
    F[_IR, _IQ] += C8 * p + C9 * r
    F[_IR, _IR] += C9 * q
    hp, hq, hr = 0.5 * p, 0.5 * q, 0.5 * r  # Eq. (3): 1/2 Omega(omega) and 1/2 Xi(q)
    F[_IQ0, _IQ1], F[_IQ0, _IQ2], F[_IQ0, _IQ3] = -hp, -hq, -hr
    F[_IQ1, _IQ0], F[_IQ1, _IQ2], F[_IQ1, _IQ3] = hp, hr, -hq
    F[_IQ2, _IQ0], F[_IQ2, _IQ1], F[_IQ2, _IQ3] = hq, -hr, hp
    F[_IQ3, _IQ0], F[_IQ3, _IQ1], F[_IQ3, _IQ2] = hr, hq, -hp
    F[_IQ0, _IQ0] = F[_IQ1, _IQ1] = F[_IQ2, _IQ2] = F[_IQ3, _IQ3] = 0.0
    F[_IQ0, _IP], F[_IQ0, _IQ], F[_IQ0, _IR] = -0.5 * q1, -0.5 * q2, -0.5 * q3
    F[_IQ1, _IP], F[_IQ1, _IQ], F[_IQ1, _IR] = 0.5 * q0, -0.5 * q3, 0.5 * q2
    F[_IQ2, _IP], F[_IQ2, _IQ], F[_IQ2, _IR] = 0.5 * q3, 0.5 * q0, -0.5 * q1
    F[_IQ3, _IP], F[_IQ3, _IQ], F[_IQ3, _IR] = -0.5 * q2, 0.5 * q1, 0.5 * q0
    F[_IZPOS, _IU] = 2.0 * (q1 * q3 - q0 * q2)
    F[_IZPOS, _IV] = 2.0 * (q2 * q3 + q0 * q1)
    F[_IZPOS, _IW] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


@_core
def _rate_cross_jacobian(rx, ry, rz, M):
    """``M = d(omega x r)/d(omega) = -[r]x`` (Eq. 13)."""
    M[0, 0], M[0, 1], M[0, 2] = 0.0, rz, -ry
    M[1, 0], M[1, 1], M[1, 2] = -rz, 0.0, rx
    M[2, 0], M[2, 1], M[2, 2] = ry, -rx, 0.0


@_core
def _measure(x, km, y, H, scratch):
    """``y = h(x)`` (Eqs. 8-18 and the attitude reference) and ``H = dh/dx`` (Eq. 24), dense (m, n);
    ``scratch`` (30,)."""
    C1, C2, C4, C5, C6, C8, C9, C11 = (km.cst[0], km.cst[1], km.cst[2], km.cst[3], km.cst[4], km.cst[5],
                                       km.cst[6], km.cst[7])
    G = km.gyro
    u, v, w, p, q, r = x[_IU], x[_IV], x[_IW], x[_IP], x[_IQ], x[_IR]
    L, N = x[_IL], x[_IN]
    # Eq. (2): the angular accelerations and their Jacobian (rate columns p q r, then L M N)
    wd = scratch[:3]
    wd[0] = C1 * p * q + C2 * q * r + L + C4 * N + G[0, 0] * p + G[0, 1] * q + G[0, 2] * r
    wd[1] = C5 * p * r + C6 * (r * r - p * p) + x[_IM] + G[1, 0] * p + G[1, 1] * q + G[1, 2] * r
    wd[2] = C8 * p * q + C9 * q * r + C11 * L + N + G[2, 0] * p + G[2, 1] * q + G[2, 2] * r
    J = scratch[3:21].reshape((3, 6))
    for i in range(3):
        for j in range(6):
            J[i, j] = 0.0
    J[0, 0], J[0, 1], J[0, 2] = C1 * q, C1 * p + C2 * r, C2 * q
    J[1, 0], J[1, 2] = C5 * r - 2.0 * C6 * p, C5 * p + 2.0 * C6 * r
    J[2, 0], J[2, 1], J[2, 2] = C8 * q, C8 * p + C9 * r, C9 * q
    for i in range(3):
        for j in range(3):
            J[i, j] += G[i, j]
    J[0, 3], J[0, 5] = 1.0, C4
    J[1, 4] = 1.0
    J[2, 3], J[2, 5] = C11, 1.0
    Mr = scratch[21:30].reshape((3, 3))
    q0, q1, q2, q3 = x[_IQ0], x[_IQ1], x[_IQ2], x[_IQ3]
    m = km.kind.size
    for i in range(m):
        for j in range(H.shape[1]):
            H[i, j] = 0.0
    for i in range(m):
        kind = km.kind[i]
        rx, ry, rz = km.pos[i, 0], km.pos[i, 1], km.pos[i, 2]
        if kind <= _AZ:  # Eq. (9): the accelerometers at r
            pd, qd, rd = wd[0], wd[1], wd[2]
            _rate_cross_jacobian(rx, ry, rz, Mr)
            c = kind - _AX
            if kind == _AX:
                y[i] = x[_IX] - (q * q + r * r) * rx + (p * q - rd) * ry + (p * r + qd) * rz
                d0, d1, d2 = q * ry + r * rz, -2.0 * q * rx + p * ry, -2.0 * r * rx + p * rz
                force = _IX
            elif kind == _AY:
                y[i] = x[_IY] - (p * p + r * r) * ry + (p * q + rd) * rx + (q * r - pd) * rz
                d0, d1, d2 = -2.0 * p * ry + q * rx, p * rx + r * rz, -2.0 * r * ry + q * rz
                force = _IY
            else:
                y[i] = x[_IZ] - (p * p + q * q) * rz + (p * r - qd) * rx + (q * r + pd) * ry
                d0, d1, d2 = -2.0 * p * rz + r * rx, -2.0 * q * rz + r * ry, p * rx + q * ry
                force = _IZ
            for j in range(3):  # through the angular accelerations: d(omega_dot x r)/d(omega_dot) = -[r]x
                H[i, _IP + j] = Mr[c, 0] * J[0, j] + Mr[c, 1] * J[1, j] + Mr[c, 2] * J[2, j]
                H[i, _MOMENT_COLS[j]] = Mr[c, 0] * J[0, 3 + j] + Mr[c, 1] * J[1, 3 + j] + Mr[c, 2] * J[2, 3 + j]
            H[i, _IP] += d0  # the centripetal terms and the explicit rate factors
            H[i, _IQ] += d1
            H[i, _IR] += d2
            H[i, force] += 1.0
        elif kind <= _RDOT:  # Eq. (10)
            c = kind - _PDOT
            y[i] = wd[c]
            for j in range(3):
                H[i, _IP + j] = J[c, j]
                H[i, _MOMENT_COLS[j]] = J[c, 3 + j]
        elif kind <= _RM:  # Eq. (11): rate gyros (their biases below, after any scale factor)
            c = kind - _PM
            y[i] = x[_IP + c]
            H[i, _IP + c] = 1.0
        elif kind == _VM or kind == _ALPHA or kind == _BETA:  # Eqs. (12)-(17) at the sensor's position
            u1 = u + (q * rz - r * ry)  # Eq. (13): v + omega x r
            v1 = v + (r * rx - p * rz)
            w1 = w + (p * ry - q * rx)
            _rate_cross_jacobian(rx, ry, rz, Mr)
            if kind == _VM:  # Eq. (12)
                V = math.sqrt(u1 * u1 + v1 * v1 + w1 * w1)
                y[i] = V
                e0, e1, e2 = u1 / V, v1 / V, w1 / V
                H[i, _IU], H[i, _IV], H[i, _IW] = e0, e1, e2
                for j in range(3):
                    H[i, _IP + j] = e0 * Mr[0, j] + e1 * Mr[1, j] + e2 * Mr[2, j]
            else:  # Eqs. (14)-(17)
                num = w1 if kind == _ALPHA else v1
                den = u1 * u1 + num * num
                angle = math.atan2(num, u1)
                si, bi = km.cal[i, 0], km.cal[i, 1]
                gain = 1.0 + x[si]
                y[i] = gain * angle + x[bi]
                g0 = -num / den
                g1 = u1 / den if kind == _BETA else 0.0
                g2 = u1 / den if kind == _ALPHA else 0.0
                H[i, _IU], H[i, _IV], H[i, _IW] = gain * g0, gain * g1, gain * g2
                for j in range(3):
                    H[i, _IP + j] = gain * (g0 * Mr[0, j] + g1 * Mr[1, j] + g2 * Mr[2, j])
                H[i, si] = angle
                H[i, bi] = 1.0
        elif kind == _HM:  # Eq. (18)
            y[i] = -x[_IZPOS]
            H[i, _IZPOS] = -1.0
        else:  # the attitude reference: 3-2-1 Euler angles of the quaternion (measurements._euler)
            if kind == _PHI or kind == _PSI:
                if kind == _PHI:
                    a, b = 2 * (q0 * q1 + q2 * q3), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
                    da = (2 * q1, 2 * q0, 2 * q3, 2 * q2)
                    db = (2 * q0, -2 * q1, -2 * q2, 2 * q3)
                else:
                    a, b = 2 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
                    da = (2 * q3, 2 * q2, 2 * q1, 2 * q0)
                    db = (2 * q0, 2 * q1, -2 * q2, -2 * q3)
                y[i] = math.atan2(a, b)
                ab = a * a + b * b
                for j in range(4):
                    H[i, _IQ0 + j] = (b * da[j] - a * db[j]) / ab
            else:
                n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
                num = 2 * (q0 * q2 - q1 * q3)
                s = min(max(num / n2, -1.0), 1.0)
                y[i] = math.asin(s)
                dnum = (2 * q2, -2 * q3, 2 * q0, -2 * q1)
                qv = (q0, q1, q2, q3)
                root = math.sqrt(max(1.0 - s * s, 1e-12))
                for j in range(4):
                    H[i, _IQ0 + j] = (dnum[j] / n2 - (num / n2**2) * 2 * qv[j]) / root
        if kind != _ALPHA and kind != _BETA:  # further calibrations: (1 + scale) y + bias
            si, bi = km.cal[i, 0], km.cal[i, 1]
            if si >= 0:
                raw = y[i]
                gain = 1.0 + x[si]
                for j in range(H.shape[1]):
                    H[i, j] *= gain
                H[i, si] = raw
                y[i] = gain * raw
            if bi >= 0:
                y[i] += x[bi]
                H[i, bi] = 1.0
            if kind >= _PM and kind <= _RM:  # Eq. (11): the gyro's bias
                y[i] += x[_IBP + kind - _PM]
                H[i, _IBP + kind - _PM] = 1.0


# =================================================================================================
# small helpers


@_core
def _symmetrize(P):
    """``P <- (P + P^T) / 2``."""
    n = P.shape[0]
    for i in range(n):
        for j in range(i):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


@_core
def _finite_vector(x):
    """Whether every entry of x (n,) is finite (no early exit: the loop vectorises)."""
    ok = True
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            ok = False
    return ok


@_core
def _finite_matrix(P):
    """Whether every entry of P (n, n) is finite."""
    ok = True
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            if not np.isfinite(P[i, j]):
                ok = False
    return ok


# =================================================================================================
# block-triangular matrices on the dynamic states K + G: the K rows [X_KK | X_KG] as one (11, 29)
# array and the G block X_GG (18, 18); the G rows' K columns are zero


@_core
def _gm_product(A, B, C):
    """``C = A B`` for block-diagonal Gauss-Markov matrices, shape (6, 3, 3) (C must not alias)."""
    for b in range(_NGM):
        for i in range(_GMO):
            for j in range(_GMO):
                s = 0.0
                for k in range(_GMO):
                    s += A[b, i, k] * B[b, k, j]
                C[b, i, j] = s


@_core
def _kg_times_gm_add(C, A, B):
    """``C += A B`` for A (11, 18) and a block-diagonal B (6, 3, 3) (C, A may be column slices)."""
    for b in range(_NGM):
        o = _GMO * b
        for i in range(A.shape[0]):
            for k in range(_GMO):
                a = A[i, o + k]
                if a != 0.0:
                    for j in range(_GMO):
                        C[i, o + j] += a * B[b, k, j]


@_core
def _block_product(AK, Agg, BK, Bgg, CK, Cgg, akk, ab):
    """``C = A B`` for block upper-triangular A, B (K rows (11, 29), block-diagonal G blocks):
    ``C_K = A_KK B_K + [0 | A_KG B_GG]``, ``C_GG = A_GG B_GG`` (``akk`` is scratch (11, 11);
    C must not alias A or B; ``ab`` as :func:`_gemm`'s)."""
    _copy2(AK[:, :_NK], akk)
    _gemm(akk, False, BK, False, CK, ab)
    _kg_times_gm_add(CK[:, _NK:], AK[:, _NK:], Bgg)
    _gm_product(Agg, Bgg, Cgg)


@_core
def _propagate_covariance(PK, SG, P, ws):
    """``P <- Phi P Phi^T`` for ``Phi = [[A, B, 0], [0, S_G, 0], [0, 0, I]]`` (``PK = [A | B]``) by blocks,
    symmetric (P symmetric on entry): with ``Y_K = PK P_D`` (the K rows of Phi P, D = K + G),
    ``P_KK = Y_KD PK^T``, ``P_KG = Y_KG S_G^T``, ``P_KC = Y_KC``, ``P_GG = S_G P_GG S_G^T``,
    ``P_GC = S_G P_GC``, P_CC unchanged; the lower blocks by symmetry."""
    n = P.shape[0]
    YK = ws.Y[:_NK]
    _gemm(PK, False, P[:_G1], False, YK, ws.ab)
    YG = ws.Y[_G0:_G1]  # S_G P_G, on the G and C columns
    for b in range(_NGM):
        o = _G0 + _GMO * b
        for i in range(_GMO):
            for j in range(_G0, n):
                s = 0.0
                for k in range(_GMO):
                    s += SG[b, i, k] * P[o + k, j]
                YG[o - _G0 + i, j] = s
    YKD = ws.UK
    for i in range(_NK):
        for j in range(_G1):
            YKD[i, j] = YK[i, j]
    _gemm(YKD, False, PK, True, ws.akk, ws.ab)
    for i in range(_NK):  # K x K
        for j in range(i + 1):
            v = 0.5 * (ws.akk[i, j] + ws.akk[j, i])
            P[i, j] = v
            P[j, i] = v
    for b in range(_NGM):  # K x G and G x G: (.) S_G^T
        o = _G0 + _GMO * b
        for j in range(_GMO):
            for i in range(_NK):
                s = 0.0
                for k in range(_GMO):
                    s += YK[i, o + k] * SG[b, j, k]
                P[i, o + j] = s
                P[o + j, i] = s
            for i in range(_G0, _G1):
                s = 0.0
                for k in range(_GMO):
                    s += YG[i - _G0, o + k] * SG[b, j, k]
                ws.Yt[i, o + j] = s
    for i in range(_G0, _G1):
        for j in range(_G0, i + 1):
            v = 0.5 * (ws.Yt[i, j] + ws.Yt[j, i])
            P[i, j] = v
            P[j, i] = v
    for j in range(_C0, n):  # K x C and G x C
        for i in range(_NK):
            P[i, j] = YK[i, j]
            P[j, i] = YK[i, j]
        for i in range(_G0, _G1):
            P[i, j] = YG[i - _G0, j]
            P[j, i] = YG[i - _G0, j]


@_core
def _congruence_phi(PK, SG, Lam, W, WDK, OUT, ab):
    """``Lambda <- Phi^T Lambda Phi`` (Eq. 32 over an interval) by blocks, symmetric: with
    ``W_D = Phi^T[D, :] Lambda = PK^T Lambda_K + [0; S_G^T Lambda_G]`` (D = K + G),
    ``Lambda_DD = W_DK PK + [0 | W_DG S_G]``, ``Lambda_DC = W_DC``, Lambda_CC unchanged.
    ``W`` (n, n), ``WDK`` (29, 11) and ``OUT`` (29, 29) are scratch."""
    n = Lam.shape[0]
    WD = W[:_G1]
    _gemm(PK, True, Lam[:_NK], False, WD, ab)
    for b in range(_NGM):
        o = _G0 + _GMO * b
        for k in range(_GMO):
            for i in range(_GMO):
                v = SG[b, k, i]
                if v != 0.0:
                    for j in range(n):
                        WD[o + i, j] += v * Lam[o + k, j]
    for i in range(_G1):
        for j in range(_NK):
            WDK[i, j] = WD[i, j]
    _gemm(WDK, False, PK, False, OUT, ab)
    for b in range(_NGM):
        o = _G0 + _GMO * b
        for j in range(_GMO):
            for i in range(_G1):
                s = 0.0
                for k in range(_GMO):
                    s += WD[i, o + k] * SG[b, k, j]
                OUT[i, o + j] += s
    for i in range(_G1):
        for j in range(i + 1):
            v = 0.5 * (OUT[i, j] + OUT[j, i])
            Lam[i, j] = v
            Lam[j, i] = v
        for j in range(_C0, n):
            Lam[i, j] = WD[i, j]
            Lam[j, i] = WD[i, j]


@_core
def _add_phi_q_phit(P, PK, SG, q, w, v):
    """``P += w Phi diag(q) Phi^T``: one rank-one term per state with process noise.  Column l of Phi
    is ``PK[:, l]`` on K, and for a Gauss-Markov state also its column of S_G's block on that block's
    three rows; a calibration's is its unit vector.  Each term is ``u u^T`` with ``u = sqrt(w q_l)
    Phi[:, l]``, whose entries ``u_a u_c`` are the same products on both sides of the diagonal: a
    symmetric P stays exactly symmetric.  ``v`` is scratch (29,)."""
    for l in range(_G1):
        s = w * q[l]
        if s == 0.0:
            continue
        s = math.sqrt(s)
        for a in range(_NK):
            v[a] = s * PK[a, l]
        if l < _G0:  # a kinematic state: K x K only
            for a in range(_NK):
                ua = v[a]
                if ua != 0.0:
                    for c in range(_NK):
                        P[a, c] += ua * v[c]
            continue
        b, j = (l - _G0) // _GMO, (l - _G0) % _GMO
        o = _G0 + _GMO * b
        for i in range(_GMO):
            v[_NK + i] = s * SG[b, i, j]
        for a in range(_NK + _GMO):  # the K rows, then the block's three: row a of v is state ``row``
            ua = v[a]
            if ua == 0.0:
                continue
            row = a if a < _NK else o + a - _NK
            for c in range(_NK):
                P[row, c] += ua * v[c]
            for c in range(_GMO):
                P[row, o + c] += ua * v[_NK + c]
    for l in range(_C0, q.size):
        P[l, l] += w * q[l]


#: at most this many RK4 substeps of one interval are propagated together (:func:`_propagate_interval`);
#: more (after a gap in the data) go one by one
_MERGED = 4


class _Step(NamedTuple):
    """Work arrays of the propagation (allocated once per run): K rows (11, 29), block-diagonal
    Gauss-Markov blocks (6, 3, 3)."""

    xs: np.ndarray  # (4, n) stage states
    ks: np.ndarray  # (4, n) stage derivatives
    Fs: np.ndarray  # (4, 11, 11) stage Jacobians F_KK
    LK: np.ndarray  # (4, 11, 29) RK4 stages of Phi_dot = F Phi, K rows
    Lgg: np.ndarray  # (4, 6, 3, 3) and G blocks
    PK: np.ndarray  # Phi of the step
    SG: np.ndarray
    MK: np.ndarray  # M = h/4 (F2 + F3) and its powers, for the midpoint transition
    Mgg: np.ndarray
    M2K: np.ndarray
    M2gg: np.ndarray
    HK: np.ndarray  # the midpoint transition Phi(h, h/2)
    Hgg: np.ndarray
    TK: np.ndarray  # Phi accumulated over the substeps of an interval, and scratch
    Tgg: np.ndarray
    UK: np.ndarray
    Ugg: np.ndarray
    akk: np.ndarray  # (11, 11)
    v: np.ndarray  # (29,)
    Y: np.ndarray  # (n, n)
    Yt: np.ndarray  # (n, n)
    ab: np.ndarray  # (2,) alpha, beta of _gemm
    # the substeps of an interval propagated together (_propagate_interval), at most _MERGED of them:
    PhiK: np.ndarray  # (_MERGED, 11, 29) Phi_j, K rows
    Phigg: np.ndarray  # (_MERGED, 6, 3, 3)
    HalfK: np.ndarray  # Phi_j(h, h/2), the midpoint transitions
    Halfgg: np.ndarray
    PsiK: np.ndarray  # Psi_j = Phi_{s-1} ... Phi_j, from substep j to the interval's end
    Psigg: np.ndarray


@_jit
def _new_step(n):
    nd = _G1
    gm = (_NGM, _GMO, _GMO)
    return _Step(np.empty((4, n)), np.empty((4, n)), np.empty((4, _NK, _NK)), np.empty((4, _NK, nd)),
                 np.empty((4, _NGM, _GMO, _GMO)), np.empty((_NK, nd)), np.empty(gm), np.empty((_NK, nd)),
                 np.empty(gm), np.empty((_NK, nd)), np.empty(gm), np.empty((_NK, nd)),
                 np.empty(gm), np.empty((_NK, nd)), np.empty(gm), np.empty((_NK, nd)),
                 np.empty(gm), np.empty((_NK, _NK)), np.empty(nd), np.empty((n, n)), np.empty((n, n)),
                 np.array([1.0, 0.0]), np.empty((_MERGED, _NK, nd)), np.empty((_MERGED,) + gm),
                 np.empty((_MERGED, _NK, nd)), np.empty((_MERGED,) + gm), np.empty((_MERGED, _NK, nd)),
                 np.empty((_MERGED,) + gm))


@_core
def _set_gm_identity(A):
    for b in range(_NGM):
        for i in range(_GMO):
            for j in range(_GMO):
                A[b, i, j] = 1.0 if i == j else 0.0


@_core
def _rk4_step(x, P, h, km, q, ws):
    """One RK4 step of length h (ekf._rk4_step and the covariance update of ekf._propagate):
    x by Eq. (19), Phi by RK4 of Phi_dot = F Phi with the stages' Jacobians (Eq. 21),
    ``P <- Phi P Phi^T + Q_d`` with ``Q_d`` by Simpson's rule (Eq. 20).  Leaves Phi in ws.PK, ws.SG."""
    _rk4_transition(x, h, km, ws, ws.PK, ws.SG, ws.HK, ws.Hgg)
    n = x.size
    # Eq. (20): P <- Phi P Phi^T + h/6 (Phi Q Phi^T + 4 Phi_half Q Phi_half^T + Q)
    _propagate_covariance(ws.PK, ws.SG, P, ws)
    _add_phi_q_phit(P, ws.PK, ws.SG, q, h / 6.0, ws.v)
    _add_phi_q_phit(P, ws.HK, ws.Hgg, q, 4.0 * h / 6.0, ws.v)
    for i in range(n):
        P[i, i] += (h / 6.0) * q[i]
    # symmetric as it stands: _propagate_covariance writes both triangles alike, and so do the noise terms


@_core
def _propagate_interval(x, P, h, steps, km, q, ws):
    """``steps`` (2 to _MERGED) RK4 steps of length h, as that many :func:`_rk4_step` but with one
    covariance propagation: with Phi_j the transition of step j (0-based), ``Psi_j = Phi_{s-1} ...
    Phi_j`` (``Psi_s = I``) and ``T = Psi_0`` the interval's, Eq. (20) applied step by step is

        P <- T P T^T + sum_j Psi_{j+1} Q_d,j Psi_{j+1}^T
           = T P T^T + h/6 (T Q T^T + 2 sum_{0<j<s} Psi_j Q Psi_j^T + Q + 4 sum_j (Psi_{j+1} Phi_half,j) Q (.)^T),

    since ``Psi_{j+1} Phi_j = Psi_j``.  Leaves T in ws.PsiK[0], ws.Psigg[0]."""
    n = x.size
    for j in range(steps):
        _rk4_transition(x, h, km, ws, ws.PhiK[j], ws.Phigg[j], ws.HalfK[j], ws.Halfgg[j])
    last = steps - 1
    _copy2(ws.PhiK[last], ws.PsiK[last])  # Psi_{s-1} = Phi_{s-1}
    for b in range(_NGM):
        _copy2(ws.Phigg[last, b], ws.Psigg[last, b])
    for j in range(last - 1, -1, -1):  # Psi_j = Psi_{j+1} Phi_j
        _block_product(ws.PsiK[j + 1], ws.Psigg[j + 1], ws.PhiK[j], ws.Phigg[j], ws.PsiK[j], ws.Psigg[j], ws.akk,
                       ws.ab)
    _propagate_covariance(ws.PsiK[0], ws.Psigg[0], P, ws)
    _add_phi_q_phit(P, ws.PsiK[0], ws.Psigg[0], q, h / 6.0, ws.v)
    for j in range(1, steps):
        _add_phi_q_phit(P, ws.PsiK[j], ws.Psigg[j], q, 2.0 * h / 6.0, ws.v)
    for j in range(last):
        _block_product(ws.PsiK[j + 1], ws.Psigg[j + 1], ws.HalfK[j], ws.Halfgg[j], ws.UK, ws.Ugg, ws.akk, ws.ab)
        _add_phi_q_phit(P, ws.UK, ws.Ugg, q, 4.0 * h / 6.0, ws.v)
    _add_phi_q_phit(P, ws.HalfK[last], ws.Halfgg[last], q, 4.0 * h / 6.0, ws.v)
    for i in range(n):
        P[i, i] += (h / 6.0) * q[i]


@_core
def _rk4_transition(x, h, km, ws, PK, SG, HK, Hgg):
    """The state and transition of one RK4 step of length h: x by Eq. (19), Phi by RK4 of
    ``Phi_dot = F Phi`` with the stages' Jacobians (Eq. 21) into PK, SG (K rows, G blocks), and the
    midpoint transition ``Phi(h, h/2)`` of Simpson's rule (Eq. 20) into HK, Hgg."""
    n = x.size
    c = (0.0, 0.5 * h, 0.5 * h, h)
    for s in range(4):  # Eq. (19): the stages
        if s == 0:
            for i in range(n):
                ws.xs[0, i] = x[i]
        else:
            for i in range(n):
                ws.xs[s, i] = x[i] + c[s] * ws.ks[s - 1, i]
        _f(ws.xs[s], km, ws.ks[s])
        _jacobian_kk(ws.xs[s], km, ws.Fs[s])
    for i in range(n):
        x[i] = x[i] + (h / 6.0) * (ws.ks[0, i] + 2.0 * ws.ks[1, i] + 2.0 * ws.ks[2, i] + ws.ks[3, i])
    # Eq. (21): L1 = F1, L_s = F_s (I + c_s L_{s-1}) = F_s + c_s (F_KK L_K + [0 | F_KG L_GG], F_GG L_GG)
    for s in range(4):
        LK, Lgg = ws.LK[s], ws.Lgg[s]
        if s == 0:
            _copy2(ws.Fs[0], LK[:, :_NK])
            _copy2(km.FKG, LK[:, _NK:])
            for b in range(_NGM):
                _copy2(km.FGG[b], Lgg[b])
            continue
        _gemm(ws.Fs[s], False, ws.LK[s - 1], False, LK, ws.ab)
        _kg_times_gm_add(LK[:, _NK:], km.FKG, ws.Lgg[s - 1])
        for i in range(_NK):
            for j in range(_NK):
                LK[i, j] = ws.Fs[s, i, j] + c[s] * LK[i, j]
            for j in range(_NG):
                LK[i, _NK + j] = km.FKG[i, j] + c[s] * LK[i, _NK + j]
        _gm_product(km.FGG, ws.Lgg[s - 1], Lgg)
        for b in range(_NGM):
            for i in range(_GMO):
                for j in range(_GMO):
                    Lgg[b, i, j] = km.FGG[b, i, j] + c[s] * Lgg[b, i, j]
    # Phi = I + h/6 (L1 + 2 L2 + 2 L3 + L4)
    for i in range(_NK):
        for j in range(_G1):
            PK[i, j] = (h / 6.0) * (ws.LK[0, i, j] + 2.0 * ws.LK[1, i, j] + 2.0 * ws.LK[2, i, j] + ws.LK[3, i, j])
        PK[i, i] += 1.0
    for b in range(_NGM):
        for i in range(_GMO):
            for j in range(_GMO):
                SG[b, i, j] = (h / 6.0) * (ws.Lgg[0, b, i, j] + 2.0 * ws.Lgg[1, b, i, j] + 2.0 * ws.Lgg[2, b, i, j]
                                           + ws.Lgg[3, b, i, j])
            SG[b, i, i] += 1.0
    # Phi(h, h/2) = I + M + M^2/2 + M^3/6, M = h/4 (F2 + F3): the midpoint transition for Simpson's rule
    MK, Mgg = ws.MK, ws.Mgg
    for i in range(_NK):
        for j in range(_NK):
            MK[i, j] = 0.25 * h * (ws.Fs[1, i, j] + ws.Fs[2, i, j])
        for j in range(_NG):
            MK[i, _NK + j] = 0.25 * h * (km.FKG[i, j] + km.FKG[i, j])
    for b in range(_NGM):
        for i in range(_GMO):
            for j in range(_GMO):
                Mgg[b, i, j] = 0.25 * h * (km.FGG[b, i, j] + km.FGG[b, i, j])
    _block_product(MK, Mgg, MK, Mgg, ws.M2K, ws.M2gg, ws.akk, ws.ab)  # M^2
    _block_product(ws.M2K, ws.M2gg, MK, Mgg, HK, Hgg, ws.akk, ws.ab)  # M^3
    for i in range(_NK):
        for j in range(_G1):
            HK[i, j] = MK[i, j] + 0.5 * ws.M2K[i, j] + HK[i, j] / 6.0
        HK[i, i] += 1.0
    for b in range(_NGM):
        for i in range(_GMO):
            for j in range(_GMO):
                Hgg[b, i, j] = Mgg[b, i, j] + 0.5 * ws.M2gg[b, i, j] + Hgg[b, i, j] / 6.0
            Hgg[b, i, i] += 1.0


class _Sandwich(NamedTuple):
    """Work arrays for ``C M C^T`` with ``C = I - K H`` (or its transpose), which differs from the
    identity only in the columns (rows) of the states that H measures: r of them, ``rlist[:r]``."""

    rpos: np.ndarray  # (n,) position of a state in rlist, -1 if H does not measure it
    rlist: np.ndarray  # (n,)
    flat_AR: np.ndarray  # A_R (r, n): those rows of A = (I - K H)^T
    flat_MR: np.ndarray  # (r, n) and (n, r) scratch
    flat_TR: np.ndarray
    T: np.ndarray  # (n, n)
    ab: np.ndarray  # (2,) alpha, beta of _gemm


@_jit
def _new_sandwich(n):
    return _Sandwich(np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n * n), np.empty(n * n),
                     np.empty(n * n), np.empty((n, n)), np.array([1.0, 0.0]))


@_core
def _ikh_rows(hcol, Hk, KTk, idx, mu, sw):
    """The rows of ``A = (I - K H)^T = I - H^T K^T`` that differ from the identity's, from K^T (m, n) and
    H on its pattern (m, 8) over the mu used channels ``idx``; returns their count r (A_R in sw)."""
    n, W = KTk.shape[1], hcol.shape[1]
    for j in range(n):
        sw.rpos[j] = -1
    for a in range(mu):
        for c in range(W):
            col = hcol[idx[a], c]
            if col >= 0:
                sw.rpos[col] = 0
    r = 0
    for j in range(n):
        if sw.rpos[j] == 0:
            sw.rpos[j] = r
            sw.rlist[r] = j
            r += 1
    AR = sw.flat_AR[:r * n].reshape((r, n))
    for j in range(r):
        for b in range(n):
            AR[j, b] = 0.0
        AR[j, sw.rlist[j]] = 1.0
    for a in range(mu):
        i = idx[a]
        for c in range(W):
            col = hcol[i, c]
            if col >= 0:
                hv = Hk[i, c]
                if hv != 0.0:
                    rp = sw.rpos[col]
                    for b in range(n):
                        AR[rp, b] -= hv * KTk[i, b]
    return r


@_core
def _at_m_a(r, sw, M, out):
    """``out = A^T M A = (I - K H) M (I - K H)^T`` with A the identity but in rows ``rlist[:r]`` (A_R):
    the explicit product, without the multiplications by unit rows (``out`` may be M)."""
    n = M.shape[0]
    AR = sw.flat_AR[:r * n].reshape((r, n))
    MR = sw.flat_MR[:r * n].reshape((r, n))
    TR = sw.flat_TR[:r * n].reshape((n, r))
    T = sw.T
    for j in range(r):
        rj = sw.rlist[j]
        for b in range(n):
            MR[j, b] = M[rj, b]
    _gemm(AR, True, MR, False, T, sw.ab)  # A^T M
    for i in range(n):
        if sw.rpos[i] < 0:
            for b in range(n):
                T[i, b] += M[i, b]
    for i in range(n):
        for j in range(r):
            TR[i, j] = T[i, sw.rlist[j]]
    _gemm(TR, False, AR, False, out, sw.ab)  # (A^T M) A
    for i in range(n):
        for b in range(n):
            if sw.rpos[b] < 0:
                out[i, b] += T[i, b]


@_core
def _a_m_at(r, sw, M):
    """``M <- A M A^T = (I - K H)^T M (I - K H)`` with A the identity but in rows ``rlist[:r]`` (A_R),
    in place."""
    n = M.shape[0]
    AR = sw.flat_AR[:r * n].reshape((r, n))
    MR = sw.flat_MR[:r * n].reshape((r, n))
    TR = sw.flat_TR[:r * n].reshape((n, r))
    _gemm(AR, False, M, False, MR, sw.ab)  # the rows R of A M; the others are M's
    for j in range(r):
        rj = sw.rlist[j]
        for b in range(n):
            M[rj, b] = MR[j, b]
    _gemm(M, False, AR, True, TR, sw.ab)  # the columns R of (A M) A^T; the others are (A M)'s
    for i in range(n):
        for j in range(r):
            M[i, sw.rlist[j]] = TR[i, j]


class _Update(NamedTuple):
    """Work arrays of the measurement update (allocated once per run), m channels, n states; the
    ``flat_*`` buffers hold (mu, mu) and (mu, n) matrices over the mu channels used at a sample."""

    y: np.ndarray  # (m,) h(x)
    H: np.ndarray  # (m, n) dense H
    UT: np.ndarray  # (m, n) (P H^T)^T over all channels
    D: np.ndarray  # (m, m) over all channels
    idx: np.ndarray  # (m,) the used channels
    dz: np.ndarray  # (m,)
    e: np.ndarray  # (m,)
    g: np.ndarray  # (m,)
    flat_Du: np.ndarray  # D over the used channels
    flat_Lc: np.ndarray  # its Cholesky factor
    flat_Li: np.ndarray  # and the factor's inverse
    flat_Di: np.ndarray  # D_u^-1
    flat_Uu: np.ndarray  # (P H_u^T)^T
    flat_Wu: np.ndarray
    flat_Ku: np.ndarray  # K^T
    flat_Eu: np.ndarray  # R K^T
    T: np.ndarray  # (n, n)
    ms: np.ndarray  # (30,) scratch of _measure


@_jit
def _new_update(n, m):
    return _Update(np.empty(m), np.empty((m, n)), np.empty((m, n)), np.empty((m, m)), np.empty(m, np.int64),
                   np.empty(m), np.empty(m), np.empty(m), np.empty(m * m), np.empty(m * m), np.empty(m * m),
                   np.empty(m * m), np.empty(m * n), np.empty(m * n), np.empty(m * n), np.empty(m * n),
                   np.empty((n, n)), np.empty(30))


@_core
def _update(x, P, zk, km, rdiag, wrapped, wu, sw, out, k):
    """The measurement update at sample k (Eqs. 23-26, 29): x, P in place, and into ``out`` the
    innovation, D's diagonal, used mask, NIS and log det D, and for the smoother K^T, H on its
    pattern, D^-1 and ``H^T D^-1 dz``.  Returns False where D over the used channels is not
    positive definite."""
    innov, dvar, used, nis, logdet, KT, Hc, Dinv, cvec = out
    n, m, W = x.size, zk.size, km.hcol.shape[1]
    y, H, UT, D, idx, dz, e, g = wu.y, wu.H, wu.UT, wu.D, wu.idx, wu.dz, wu.e, wu.g
    _measure(x, km, y, H, wu.ms)
    # U^T = H P along each row's column pattern; D = H P H^T + R over all channels (Eq. 29)
    for i in range(m):
        for b in range(n):
            UT[i, b] = 0.0
    for i in range(m):
        for a in range(W):
            col = km.hcol[i, a]
            if col >= 0 and H[i, col] != 0.0:
                hv = H[i, col]
                for b in range(n):
                    UT[i, b] += hv * P[col, b]
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for a in range(W):
                col = km.hcol[i, a]
                if col >= 0:
                    s += H[i, col] * UT[j, col]
            D[i, j] = s
            D[j, i] = s
        D[i, i] += rdiag[i]
        dvar[k, i] = D[i, i]
    mu = 0
    for i in range(m):
        if math.isfinite(zk[i]):
            idx[mu] = i
            mu += 1
            used[k, i] = True
    if mu == 0:
        return True  # a pure prediction
    Du = wu.flat_Du[:mu * mu].reshape((mu, mu))
    Lc = wu.flat_Lc[:mu * mu].reshape((mu, mu))
    Li = wu.flat_Li[:mu * mu].reshape((mu, mu))
    Di = wu.flat_Di[:mu * mu].reshape((mu, mu))
    Uu = wu.flat_Uu[:mu * n].reshape((mu, n))
    Wu = wu.flat_Wu[:mu * n].reshape((mu, n))
    Ku = wu.flat_Ku[:mu * n].reshape((mu, n))
    Eu = wu.flat_Eu[:mu * n].reshape((mu, n))
    for a in range(mu):
        i = idx[a]
        d = zk[i] - y[i]
        if wrapped[i]:
            d = math.atan2(math.sin(d), math.cos(d))  # the short way round
        dz[a] = d
        for b in range(mu):
            Du[a, b] = D[i, idx[b]]
        for b in range(n):
            Uu[a, b] = UT[i, b]
    # Cholesky D_u = Lc Lc^T, and Li = Lc^-1 (lower triangular, column by column)
    for a in range(mu):
        for b in range(a + 1):
            s = Du[a, b]
            for c in range(b):
                s -= Lc[a, c] * Lc[b, c]
            if a == b:
                if not s > 0.0:
                    return False
                Lc[a, a] = math.sqrt(s)
            else:
                Lc[a, b] = s / Lc[b, b]
                Lc[b, a] = 0.0
    for a in range(mu):
        for c in range(mu):
            Li[a, c] = 0.0
    for c in range(mu):
        Li[c, c] = 1.0 / Lc[c, c]
        for a in range(c + 1, mu):
            s = 0.0
            for b in range(c, a):
                s -= Lc[a, b] * Li[b, c]
            Li[a, c] = s / Lc[a, a]
    # Eq. (23): K^T = D_u^-1 (P H_u^T)^T = Lc^-T (Lc^-1 (P H_u^T)^T)
    _gemm(Li, False, Uu, False, Wu, sw.ab)
    _gemm(Li, True, Wu, False, Ku, sw.ab)
    # the whitened innovation e = Lc^-1 dz: NIS and log det D_u
    ld = 0.0
    nk = 0.0
    for a in range(mu):
        s = 0.0
        for c in range(a + 1):
            s += Li[a, c] * dz[c]
        e[a] = s
        nk += s * s
        ld += 2.0 * math.log(Lc[a, a])
    nis[k] = nk
    logdet[k] = ld
    for a in range(mu):  # Eq. (25)
        for b in range(n):
            x[b] += Ku[a, b] * dz[a]
    # what the smoother needs: K^T and H on its pattern
    for a in range(mu):
        i = idx[a]
        innov[k, i] = dz[a]
        for b in range(n):
            KT[k, i, b] = Ku[a, b]
        for c in range(W):
            col = km.hcol[i, c]
            if col >= 0:
                Hc[k, i, c] = H[i, col]
        ri = rdiag[i]
        for b in range(n):
            Eu[a, b] = ri * Ku[a, b]  # R K^T
    # Joseph form of Eq. (26): (I - K H) P (I - K H)^T + K R K^T, symmetrised
    r = _ikh_rows(km.hcol, Hc[k], KT[k], idx, mu, sw)
    _at_m_a(r, sw, P, P)
    T = wu.T
    _gemm(Ku, True, Eu, False, T, sw.ab)  # K R K^T
    for i in range(n):
        for j in range(i + 1):
            v = 0.5 * ((P[i, j] + T[i, j]) + (P[j, i] + T[j, i]))
            P[i, j] = v
            P[j, i] = v
    _normalize_quaternion(x)  # Eq. (22)
    # and D_u^-1 and H^T D_u^-1 dz = H^T Lc^-T e
    _gemm(Li, True, Li, False, Di, sw.ab)  # D_u^-1 = Lc^-T Lc^-1
    for a in range(mu):
        s = 0.0
        for c in range(a, mu):
            s += Li[c, a] * e[c]
        g[a] = s
    for a in range(mu):
        i = idx[a]
        for c in range(mu):
            Dinv[k, i, idx[c]] = Di[a, c]
        for c in range(W):
            col = km.hcol[i, c]
            if col >= 0:
                cvec[k, col] += H[i, col] * g[a]
    return True


# =================================================================================================
# the forward and backward passes


@_core
def _normalize_quaternion(x):
    """Eq. (22)."""
    s = math.sqrt(x[_IQ0] ** 2 + x[_IQ1] ** 2 + x[_IQ2] ** 2 + x[_IQ3] ** 2)
    for i in range(_IQ0, _IQ3 + 1):
        x[i] /= s


@_core
def _pack_lower(P, out):
    k = 0
    for i in range(P.shape[0]):
        for j in range(i + 1):
            out[k] = P[i, j]
            k += 1


@_core
def _unpack_lower(packed, P):
    k = 0
    for i in range(P.shape[0]):
        for j in range(i + 1):
            P[i, j] = packed[k]
            P[j, i] = packed[k]
            k += 1


@_jit
def _stored_sizes(n, m, W):
    """Doubles per sample of the backward pass's arrays (Ppost, PhK, PhS, KT, Hc, Dinv, cvec; module docstring)."""
    return (n * (n + 1) // 2, _NK * _G1, _NGM * _GMO * _GMO, m * n, m * W, m * m, n)


def _stored_doubles(n: int, m: int, width: int = _H_WIDTH) -> int:
    """Doubles the backward pass's arrays take per sample."""
    return int(sum(_stored_sizes(n, m, width)))


@_jit
def _stored_views(store, N, n, m, W):
    """``(Ppost, PhK, PhS, KT, Hc, Dinv, cvec)``: the backward pass's arrays as views of ``store``."""
    sizes = _stored_sizes(n, m, W)
    o = np.empty(len(sizes) + 1, np.int64)
    o[0] = 0
    for i in range(len(sizes)):
        o[i + 1] = o[i] + N * sizes[i]
    return (store[o[0]:o[1]].reshape((N, sizes[0])), store[o[1]:o[2]].reshape((N, _NK, _G1)),
            store[o[2]:o[3]].reshape((N, _NGM, _GMO, _GMO)), store[o[3]:o[4]].reshape((N, m, n)),
            store[o[4]:o[5]].reshape((N, m, W)), store[o[5]:o[6]].reshape((N, m, m)), store[o[6]:o[7]].reshape((N, n)))


@_jit
def _run(t, z, x0, P0, q, rdiag, wrapped, substeps, dt_nominal, km, store):
    """Filter (Eqs. 19-26) and smooth (Eqs. 27-36).  Returns ``(status, k, results)``: status 0 ok,
    1 initial state not finite, 2 not finite after the propagation to sample k, 3 D not positive
    definite at k, 4 not finite after the update at k; results ``(xf, vf, innov, dvar, used, nis,
    logdet, xs, vs, hph, gms, walk)`` (the last three: :func:`_backward`'s noise statistics).  ``store`` (N * :func:`_stored_doubles`) holds the backward pass's arrays."""
    status, k, result, stored = _forward(t, z, x0, P0, q, rdiag, wrapped, substeps, dt_nominal, km, store)
    if status == 0:
        xf, vf, innov, dvar, used, nis, logdet, xs, vs, hph, gms, walk = result
        Ppost, PhK, PhS, KT, Hc, Dinv, cvec = stored
        _backward(t, xf, used, Ppost, PhK, PhS, KT, Hc, Dinv, cvec, km, xs, vs, hph, gms, walk)
    return status, k, result


@_jit
def _forward(t, z, x0, P0, q, rdiag, wrapped, substeps, dt_nominal, km, store):
    """The filter (Eqs. 19-26): ``(status, k, results, stored)`` (:func:`_run`; ``stored`` the
    backward pass's arrays, module docstring, as views of ``store``)."""
    N, m = z.shape
    n = x0.size
    W = km.hcol.shape[1]
    # kept
    xf = np.empty((N, n))
    vf = np.empty((N, n))
    innov = np.full((N, m), np.nan)
    dvar = np.empty((N, m))
    used = np.zeros((N, m), np.bool_)
    nis = np.full(N, np.nan)
    logdet = np.full(N, np.nan)
    xs = np.empty((N, n))
    vs = np.empty((N, n))
    hph = np.full((N, m), np.nan)
    gms = np.full((N, _NGM), np.nan)
    walk = np.full((N, n), np.nan)
    # for the backward pass only (module docstring)
    Ppost, PhK, PhS, KT, Hc, Dinv, cvec = _stored_views(store, N, n, m, W)
    result = (xf, vf, innov, dvar, used, nis, logdet, xs, vs, hph, gms, walk)
    stored = (Ppost, PhK, PhS, KT, Hc, Dinv, cvec)
    update_out = (innov, dvar, used, nis, logdet, KT, Hc, Dinv, cvec)
    if not (_finite_vector(x0) and _finite_matrix(P0)):
        return 1, 0, result, stored
    ws = _new_step(n)
    wu = _new_update(n, m)
    sw = _new_sandwich(n)
    x = x0.copy()
    P = P0.copy()
    for k in range(N):
        # propagation from t_{k-1}(+) to t_k(-) (Eqs. 19-21), the interval's Phi into PhK[k], PhS[k]
        merged = False
        ws.TK[:, :] = 0.0
        for i in range(_NK):
            ws.TK[i, i] = 1.0
        _set_gm_identity(ws.Tgg)
        if k > 0:
            dt = t[k] - t[k - 1]
            steps = max(substeps, int(math.ceil(substeps * dt / dt_nominal - 1e-9)))
            h = dt / steps
            if 1 < steps <= _MERGED:  # the usual interval: its steps' covariance propagated at once
                _propagate_interval(x, P, h, steps, km, q, ws)
                merged = True
            else:  # one step, or many after a gap: one by one
                for step in range(steps):
                    _rk4_step(x, P, h, km, q, ws)
                    if step == 0:
                        ws.TK[:, :] = ws.PK
                        ws.Tgg[:, :, :] = ws.SG
                    else:
                        _block_product(ws.PK, ws.SG, ws.TK, ws.Tgg, ws.UK, ws.Ugg, ws.akk, ws.ab)
                        ws.TK[:, :] = ws.UK
                        ws.Tgg[:, :, :] = ws.Ugg
        if not (_finite_vector(x) and _finite_matrix(P)):
            return 2, k, result, stored
        PhK[k] = ws.PsiK[0] if merged else ws.TK
        PhS[k] = ws.Psigg[0] if merged else ws.Tgg
        cvec[k] = 0.0  # accumulated; of KT, Hc and Dinv the backward pass reads only what _update writes
        if not _update(x, P, z[k], km, rdiag, wrapped, wu, sw, update_out, k):
            return 3, k, result, stored
        if not (_finite_vector(x) and _finite_matrix(P)):
            return 4, k, result, stored
        xf[k] = x
        for i in range(n):
            vf[k, i] = P[i, i]
        _pack_lower(P, Ppost[k])
    return 0, 0, result, stored


@_jit
def _backward(t, xf, used, Ppost, PhK, PhS, KT, Hc, Dinv, cvec, km, xs, vs, hph, gms, walk):
    """The modified Bryson-Frazier smoother (Eqs. 27-36) over the forward pass's stored arrays:
    smoothed states ``xs`` and variances ``vs`` (N, n), and the noise statistics of :mod:`ebm.noise`:
    ``hph`` (N, m) the smoothed measurement variance ``h_i^T P_k h_i`` of each used channel (H at the
    prior, as the update used it; NaN where unused), ``gms`` (N, 6) per Gauss-Markov block b and
    interval k-1 -> k the process-noise statistic ``lambda_b^T M lambda_b - tr(M Lambda_bb)`` at
    ``lambda_k(-)``, ``Lambda_k(-)``, with M the triple integrator's noise shape over the interval
    (:func:`ebm.noise.gm_noise_shape`; NaN at k = 0), and ``walk`` (N, n) per state i the statistic of
    white noise driving it directly, ``h (lambda_i^2 - Lambda_ii)`` over the interval h (NaN at k = 0)."""
    N, n = xf.shape
    m = used.shape[1]
    W = km.hcol.shape[1]
    P = np.empty((n, n))
    idx = np.empty(m, np.int64)
    lam = np.zeros(n)  # lambda_N(+) = 0 and Lambda_N(+) = 0: with the update below, Eqs. (27)-(28)
    Lam = np.zeros((n, n))
    T = np.empty((n, n))
    Wk = np.empty((n, n))
    WDK = np.empty((_G1, _NK))
    OUTD = np.empty((_G1, _G1))
    sw = _new_sandwich(n)
    flat_HR = np.empty(m * n)
    flat_DI = np.empty(m * m)
    flat_ZR = np.empty(m * n)
    flat_HDH = np.empty(n * n)
    tmp = np.empty(n)
    for k in range(N - 1, -1, -1):
        _unpack_lower(Ppost[k], P)
        # Eq. (35): x_k = x_k(+) - P_k(+) lambda_k(+), renormalised (Eq. 22)
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += P[i, j] * lam[j]
            xs[k, i] = xf[k, i] - s
        _normalize_quaternion(xs[k])
        # Eq. (36), the diagonal: P_k(+) - P_k(+) Lambda_k(+) P_k(+)
        _gemm(P, False, Lam, False, T, sw.ab)
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += T[i, j] * P[i, j]
            vs[k, i] = P[i, i] - s
        # h_i^T P_k h_i = h_i^T u - h_i^T T u with u = P_k(+) h_i and T = P_k(+) Lambda_k(+) (Eq. 36)
        for i in range(m):
            if not used[k, i]:
                continue
            for b in range(n):
                tmp[b] = 0.0
            for c in range(W):
                col = km.hcol[i, c]
                if col >= 0:
                    hv = Hc[k, i, c]
                    for b in range(n):
                        tmp[b] += hv * P[col, b]
            s1 = 0.0
            s2 = 0.0
            for c in range(W):
                col = km.hcol[i, c]
                if col >= 0:
                    hv = Hc[k, i, c]
                    s1 += hv * tmp[col]
                    s = 0.0
                    for b in range(n):
                        s += T[col, b] * tmp[b]
                    s2 += hv * s
            hph[k, i] = s1 - s2
        mu = 0
        for i in range(m):
            if used[k, i]:
                idx[mu] = i
                mu += 1
        if mu > 0:
            # A = (I - K H)^T = I - H^T K^T, the identity but in the rows of H's columns (A_R)
            r = _ikh_rows(km.hcol, Hc[k], KT[k], idx, mu, sw)
            AR = sw.flat_AR[:r * n].reshape((r, n))
            # Eq. (33): lambda(-) = (I - K H)^T lambda(+) - H^T D^-1 dz
            for i in range(n):
                tmp[i] = lam[i]
            for j in range(r):
                s = 0.0
                for b in range(n):
                    s += AR[j, b] * lam[b]
                tmp[sw.rlist[j]] = s
            for i in range(n):
                lam[i] = tmp[i] - cvec[k, i]
            # Eq. (34): Lambda(-) = (I - K H)^T Lambda(+) (I - K H) + H^T D^-1 H
            _a_m_at(r, sw, Lam)
            # + H^T D^-1 H, on the measured states: H_R (mu, r) dense, H_R^T (D_u^-1 H_R)
            HR = flat_HR[:mu * r].reshape((mu, r))
            DI = flat_DI[:mu * mu].reshape((mu, mu))
            ZR = flat_ZR[:mu * r].reshape((mu, r))
            HDH = flat_HDH[:r * r].reshape((r, r))
            HR[:, :] = 0.0
            for a in range(mu):
                i = idx[a]
                for c in range(mu):
                    DI[a, c] = Dinv[k, i, idx[c]]
                for c in range(W):
                    col = km.hcol[i, c]
                    if col >= 0:
                        HR[a, sw.rpos[col]] += Hc[k, i, c]
            _gemm(DI, False, HR, False, ZR, sw.ab)
            _gemm(HR, True, ZR, False, HDH, sw.ab)
            for a in range(r):
                ra = sw.rlist[a]
                for c in range(r):
                    Lam[ra, sw.rlist[c]] += HDH[a, c]
            _symmetrize(Lam)
        if k > 0:
            # the process-noise statistic of each Gauss-Markov block over the interval k-1 -> k
            h = t[k] - t[k - 1]
            h2 = h * h
            M00, M01, M02 = h2 * h2 * h / 20.0, h2 * h2 / 8.0, h2 * h / 6.0
            M11, M12, M22 = h2 * h / 3.0, h2 / 2.0, h
            for b in range(_NGM):
                o = _G0 + _GMO * b
                l0, l1, l2 = lam[o], lam[o + 1], lam[o + 2]
                quad = (M00 * l0 * l0 + M11 * l1 * l1 + M22 * l2 * l2
                        + 2.0 * (M01 * l0 * l1 + M02 * l0 * l2 + M12 * l1 * l2))
                tr = (M00 * Lam[o, o] + M11 * Lam[o + 1, o + 1] + M22 * Lam[o + 2, o + 2]
                      + 2.0 * (M01 * Lam[o, o + 1] + M02 * Lam[o, o + 2] + M12 * Lam[o + 1, o + 2]))
                gms[k, b] = quad - tr
            for i in range(n):
                walk[k, i] = h * (lam[i] * lam[i] - Lam[i, i])
            # Eqs. (31)-(32), exact over the interval: lambda <- Phi^T lambda, Lambda <- Phi^T Lambda Phi
            PK, SG = PhK[k], PhS[k]
            for j in range(_G1):
                s = 0.0
                for i in range(_NK):
                    s += PK[i, j] * lam[i]
                tmp[j] = s
            for b in range(_NGM):
                o = _G0 + _GMO * b
                for j in range(_GMO):
                    s = 0.0
                    for i in range(_GMO):
                        s += SG[b, i, j] * lam[o + i]
                    tmp[o + j] += s
            for i in range(_C0, n):
                tmp[i] = lam[i]
            lam[:] = tmp
            _congruence_phi(PK, SG, Lam, Wk, WDK, OUTD, sw.ab)


# =================================================================================================
# Python side


def _h_pattern(code: int, cal) -> list[int]:
    """The columns of H that a channel's row can fill (a superset of its non-zeros)."""
    S = _S
    rates = [S.IP, S.IQ, S.IR]
    moments = [S.IL, S.IM, S.IN]
    if code in (_ALPHA, _BETA):
        return [S.IU, S.IV, S.IW] + rates + [int(cal[0]), int(cal[1])]
    if code <= _AZ:
        cols = rates + moments + [(S.IX, S.IY, S.IZ)[code - _AX]]
    elif code <= _RDOT:
        cols = rates + moments
    elif code <= _RM:
        cols = [rates[code - _PM], S.GYRO_BIAS.start + code - _PM]
    elif code == _VM:
        cols = [S.IU, S.IV, S.IW] + rates
    elif code == _HM:
        cols = [S.ZPOS]
    else:
        cols = list(range(S.QUAT.start, S.QUAT.stop))
    return cols + [int(c) for c in cal if c >= 0]


def kernel_model(mm: MeasurementModel) -> KernelModel:
    """The kernel's arrays for the dynamics and measurement model ``mm`` (its ``dynamics`` and sensors).

    Raises
    ------
    ValueError
        A layout or channel the kernel does not support (:func:`unsupported_reason` checks first).
    """
    dp: DynamicsParams = mm.dynamics
    layout: StateLayout = dp.layout
    if layout.extra:
        raise ValueError(f"augmented layout with extra states {layout.extra}")
    c = dp.constants
    T = np.asarray(dp._F_template)
    K, G, C = slice(0, _NK), slice(_G0, _G1), slice(_C0, layout.n)
    if np.any(T[G, K]) or np.any(T[C, :]) or np.any(T[:, C]):
        raise ValueError("the constant part of F is not block upper triangular with static calibrations")
    FGG = T[G, G]
    mask = np.kron(np.eye(_NGM), np.ones((_GMO, _GMO)))
    if np.any(FGG[mask == 0]):
        raise ValueError("the Gauss-Markov blocks are coupled")
    FGG = np.array([FGG[_GMO * b:_GMO * (b + 1), _GMO * b:_GMO * (b + 1)] for b in range(_NGM)])
    m = len(mm.channels)
    kind = np.empty(m, np.int64)
    pos = np.zeros((m, 3))
    cal = np.full((m, 2), -1, np.int64)
    hcol = np.full((m, _H_WIDTH), -1, np.int64)
    vanes = {v.name: v for v in mm.vanes}
    for i, ch in enumerate(mm.channels):
        if ch in vanes:
            vane = vanes[ch]
            kind[i] = _ALPHA if vane.kind == "alpha" else _BETA
            pos[i] = vane.position
            cal[i] = (vane.scale_index, vane.bias_index)
        elif ch in _CODES:
            kind[i] = _CODES[ch]
            if kind[i] <= _AZ:
                pos[i] = mm.accelerometer_position
            elif kind[i] == _VM:
                pos[i] = mm.airspeed_position
            cal[i] = (layout.calibration_of(ch, "scale"), layout.calibration_of(ch, "bias"))
        else:
            raise ValueError(f"channel '{ch}' is not one the kernel knows")
        cols = _h_pattern(int(kind[i]), cal[i])
        if len(cols) > _H_WIDTH:
            raise ValueError(f"channel '{ch}' has {len(cols)} non-zeros in H, the kernel at most {_H_WIDTH}")
        hcol[i, : len(cols)] = cols
    return KernelModel(
        cst=np.array([c.C1, c.C2, c.C4, c.C5, c.C6, c.C8, c.C9, c.C11, dp.g], dtype=float),
        gyro=np.ascontiguousarray(c.gyro, dtype=float),
        FKK0=np.ascontiguousarray(T[K, K]), FKG=np.ascontiguousarray(T[K, G]), FGG=FGG,
        kind=kind, pos=pos, cal=cal, hcol=hcol,
    )


@_jit
def _evaluate(x, km):
    n = x.size
    fx = np.empty(n)
    _f(x, km, fx)
    F = np.zeros((n, n))
    Fkk = np.empty((_NK, _NK))
    _jacobian_kk(x, km, Fkk)
    F[:_NK, :_NK] = Fkk
    F[:_NK, _G0:_G1] = km.FKG
    for b in range(_NGM):
        o = _G0 + _GMO * b
        F[o:o + _GMO, o:o + _GMO] = km.FGG[b]
    m = km.kind.size
    y = np.empty(m)
    H = np.empty((m, n))
    _measure(x, km, y, H, np.empty(30))
    return fx, F, y, H


def evaluate_model(km: KernelModel, x: np.ndarray):
    """The kernel's ``f(x)`` (n,), ``F(x)`` (n, n), ``h(x)`` (m,) and ``H(x)`` (m, n), as the filter sees them
    (H restricted to each channel's column pattern), for checks against :mod:`ebm.dynamics` and
    :mod:`ebm.measurements`."""
    fx, F, y, H = _evaluate(np.ascontiguousarray(x, dtype=float), km)
    keep = np.zeros_like(H, dtype=bool)
    for i in range(H.shape[0]):
        cols = km.hcol[i][km.hcol[i] >= 0]
        keep[i, cols] = True
    return fx, F, y, np.where(keep, H, 0.0)


def _close(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        near = np.abs(a - b) <= _CHECK_TOLERANCE * (1.0 + np.abs(b))
    return bool(np.all(near | (a == b) | (np.isnan(a) & np.isnan(b))))


def unsupported_reason(problem) -> str | None:
    """Why the kernel cannot run ``problem`` (an :class:`~ebm.estimation.EstimationProblem`), or None.

    Supported: a problem built by :func:`~ebm.estimation.estimation_problem` (it carries its
    ``measurement_model``) for a layout without extra states, with diagonal Q and R, the quaternion
    normalisation and wrapped phi/psi of that function, and callbacks that agree with the kernel's
    f, F, h, H (within 1e-9 relative) at the prior and at a perturbed prior.
    """
    if not HAVE_NUMBA:
        return "numba is not installed"
    mm = getattr(problem, "measurement_model", None)
    if mm is None:
        return "the problem carries no measurement model (not built by estimation_problem)"
    model, layout = problem.model, problem.layout
    if layout.extra:
        return f"the layout has extra states {layout.extra}"
    if mm.layout != layout or tuple(mm.channels) != tuple(problem.channels):
        return "the measurement model does not match the problem's layout and channels"
    n, m = layout.n, len(problem.channels)
    Q, R = np.asarray(model.Q), np.asarray(model.R)
    if Q.shape != (n, n) or R.shape != (m, m) or problem.z.shape[1:] != (m,) or problem.x0.shape != (n,):
        return "shapes do not match the layout and channels"
    if np.any(Q - np.diag(np.diag(Q))) or np.any(R - np.diag(np.diag(R))):
        return "Q or R is not diagonal"
    if getattr(model.normalize, "quaternion", None) != (layout.QUAT.start, layout.QUAT.stop):
        return "the normalisation is not the quaternion's (Eq. 22)"
    wrapped = np.zeros(m, bool) if model.wrapped is None else np.asarray(model.wrapped, bool)
    if not np.array_equal(wrapped, [c in WRAPPED_CHANNELS for c in problem.channels]):
        return "wrapped channels other than phi and psi"
    if int(model.substeps) < 1:
        return "fewer than one RK4 step per interval"
    try:
        km = kernel_model(mm)
    except ValueError as e:
        return str(e)
    if not np.all(np.isfinite(problem.x0)):
        return None  # nothing to compare at; the kernel reports it as the reference does (FilterError)
    shift = np.sin(np.arange(1.0, n + 1.0))  # a deterministic perturbation of every state
    for x in (problem.x0, problem.x0 + 0.01 * shift):
        fx, F, y, H = evaluate_model(km, x)
        with np.errstate(all="ignore"):  # a check, not the filter: an overflow here is the filter's to report
            fr, Fr, yr, Hr = model.f(x), model.F(x), model.h(x), model.H(x)
        if not (_close(fx, fr) and _close(F, Fr) and _close(H, Hr)):
            return "the model's f, F or H differ from the kernel's"
        if any(c in ATTITUDE for c in problem.channels):  # compare angles the short way round
            d = np.where(wrapped, np.angle(np.exp(1j * (y - yr))), y - yr)
            if not np.all(np.abs(d) <= _CHECK_TOLERANCE * (1.0 + np.abs(yr))):
                return "the model's h differs from the kernel's"
        elif not _close(y, yr):
            return "the model's h differs from the kernel's"
    return None


def stored_bytes_per_sample(n: int = _S.n, m: int = 14) -> int:
    """Bytes the kernel stores per sample for ``n`` states and ``m`` channels: the backward pass's
    arrays and the results (module docstring)."""
    # x and variance filtered and smoothed, innovation, D diag, smoothed measurement variance, nis, log det,
    # the Gauss-Markov blocks' and the states' noise statistics
    kept = 5 * n + 3 * m + 2 + _NGM
    return 8 * (_stored_doubles(n, m) + kept) + m  # the used mask one byte per channel


_MESSAGES = {
    1: "the initial state or covariance is not finite",
    2: "state or covariance is not finite at t = {t:.3f} s",
    3: "innovation covariance is not positive definite at t = {t:.3f} s",
    4: "state or covariance is not finite after the update at t = {t:.3f} s",
}


def filter_and_smooth(problem, check: bool = True) -> tuple[FilterResult, SmootherResult]:
    """Run the compiled filter and smoother on ``problem``; ``check=False`` skips
    :func:`unsupported_reason` where the caller has just asked it.

    Returns the lean :class:`~ebm.ekf.FilterResult` (``x_post``, ``variance_post``, ``innovation``,
    ``innovation_variance``, ``log_det_D``, ``used``, ``nis``; no matrices) and a
    :class:`~ebm.smoother.SmootherResult` with ``x`` and ``variance`` (no P).

    Raises
    ------
    FilterError
        As :func:`ebm.ekf.ekf`, with the same messages.
    ValueError
        A problem the kernel does not support (with the reason), or shapes that do not match.
    """
    reason = unsupported_reason(problem) if check else None
    if reason is not None:
        raise ValueError(f"the compiled filter does not support this problem: {reason}")
    model = problem.model
    t = np.ascontiguousarray(problem.t, dtype=float)
    z = np.ascontiguousarray(problem.z, dtype=float)
    N, m = z.shape
    n = problem.x0.size
    if t.shape != (N,):
        raise ValueError(f"t must have shape ({N},) like z's first axis, got {t.shape}")
    if problem.P0.shape != (n, n):
        raise ValueError(f"P0 must have shape ({n}, {n}), got {problem.P0.shape}")
    km = kernel_model(problem.measurement_model)
    dt_nominal = float(np.median(np.diff(t))) if N > 1 else 1.0
    wrapped = np.zeros(m, bool) if model.wrapped is None else np.asarray(model.wrapped, bool)
    # one numpy buffer for what the backward pass reads: numpy asks the kernel for huge pages for a
    # buffer this size (fewer page faults than numba's allocations, a tenth of the time here)
    store = np.empty(N * _stored_doubles(n, m))
    status, k, out = _run(t, z, np.ascontiguousarray(problem.x0, dtype=float),
                          np.ascontiguousarray(problem.P0, dtype=float), np.ascontiguousarray(np.diag(model.Q)),
                          np.ascontiguousarray(np.diag(model.R)), wrapped, int(model.substeps), dt_nominal, km, store)
    del store
    if status:
        raise FilterError(_MESSAGES[status].format(t=t[k]))
    xf, vf, innov, dvar, used, nis, logdet, xs, vs, hph, gms, walk = out
    fr = FilterResult(t=t, x_post=xf, variance_post=vf, innovation=innov, innovation_variance=dvar,
                      log_det_D=logdet, used=used, nis=nis, method="compiled")
    return fr, SmootherResult(t=t, x=xs, variance=vs, measurement_variance=hph, gm_statistic=gms,
                              walk_statistic=walk)
