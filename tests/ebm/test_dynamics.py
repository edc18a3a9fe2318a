"""The estimation model, Eqs. (2)-(7): analytic Jacobian and an independent vector-form check."""
import numpy as np
import pytest

from ebm import dynamics as D
from ebm.builtin_aircraft import builtin_aircraft
from ebm.frames import dcm_body_from_ned, quat_derivative

from .jacobian_check import random_state, worst_jacobian_error


def _aircraft(name="schweizer-2-32", H=(0.0, 0.0, 0.0)):
    return builtin_aircraft(name).replace(engine_angular_momentum=tuple(H))


@pytest.mark.parametrize("name,H", [("schweizer-2-32", (0, 0, 0)), ("schweizer-2-32", (900.0, -150.0, 60.0)), ("navion", (1205.0, 0, 0))])
def test_jacobian_matches_central_differences_at_100_states(name, H):
    """F of Eq. (21) equals the central-difference Jacobian of f at 100 random states (< 1e-6 relative)."""
    params = D.DynamicsParams.from_aircraft(_aircraft(name, H))
    rng = np.random.default_rng(11)
    states = [random_state(params.layout, rng) for _ in range(100)]
    worst = worst_jacobian_error(lambda z: D.f(0.0, z, None, params), lambda z: D.jacobian(0.0, z, None, params), states)
    assert worst < 1e-6


def test_f_agrees_with_newton_euler_in_vector_form():
    """u..r derivatives equal v_dot = F/m + C_bn g - omega x v and omega_dot = I^-1 (M - omega x (I omega + H))."""
    ac = _aircraft(H=(700.0, 40.0, -90.0))
    params = D.DynamicsParams.from_aircraft(ac)
    S = params.layout
    I = ac.inertia.matrix
    H = np.array(ac.engine_angular_momentum)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = random_state(S, rng)
        M_aero = rng.normal(scale=2000.0, size=3)  # moment about the centre of mass [N m]
        G = ac.inertia.gamma
        x[S.MOMENTS] = [ac.inertia.Izz / G * M_aero[0], M_aero[1] / ac.inertia.Iyy, ac.inertia.Ixx / G * M_aero[2]]
        xd = D.f(0.0, x, None, params)
        v, w, q = x[S.VEL], x[S.RATES], x[S.QUAT]
        g_b = dcm_body_from_ned(q) @ np.array([0.0, 0.0, params.g])
        assert np.allclose(xd[S.VEL], x[S.FORCES] + g_b - np.cross(w, v), rtol=1e-12, atol=1e-10)
        omega_dot = np.linalg.solve(I, M_aero - np.cross(w, I @ w + H))
        assert np.allclose(xd[S.RATES], omega_dot, rtol=1e-10, atol=1e-10)
        assert np.allclose(xd[S.QUAT], quat_derivative(q, w), atol=1e-14)
        assert xd[S.ZPOS] == pytest.approx((dcm_body_from_ned(q).T @ v)[2], abs=1e-10)  # Eq. (5): NED down rate
        for qty in ("X", "Y", "Z", "L", "M", "N"):  # Eq. (6b)
            b = S.gm_block(qty)
            assert np.allclose(xd[b], [x[b][1], x[b][2], 0.0])
        assert np.all(xd[S.CAL] == 0.0)  # Eq. (7)


def test_engine_terms_reduce_to_the_papers_constants():
    """With H along x the gyroscopic matrix has only the paper's C3, C7, C10 (zero for the sailplane)."""
    ac = _aircraft(H=(1200.0, 0.0, 0.0))
    c = D.inertia_constants(ac.inertia, ac.engine_angular_momentum)
    I = ac.inertia
    assert c.C3 == pytest.approx(I.Ixz * 1200.0 / I.gamma)
    assert c.C7 == pytest.approx(1200.0 / I.Iyy)
    assert c.C10 == pytest.approx(I.Ixx * 1200.0 / I.gamma)
    mask = np.ones((3, 3), bool)
    mask[0, 1] = mask[1, 2] = mask[2, 1] = False
    assert np.allclose(c.gyro[mask], 0.0, atol=1e-15)
    glider = D.inertia_constants(I)
    assert glider.C3 == glider.C7 == glider.C10 == 0.0


def test_batch_evaluation_equals_single_samples():
    """f and F accept time-first arrays (n_t, n_x) and agree sample by sample."""
    params = D.DynamicsParams.from_aircraft(_aircraft())
    rng = np.random.default_rng(5)
    xs = np.stack([random_state(params.layout, rng) for _ in range(7)])
    F = D.jacobian(0.0, xs, None, params)
    f = D.f(0.0, xs, None, params)
    for k in range(7):
        assert np.array_equal(F[k], D.jacobian(0.0, xs[k], None, params))
        assert np.array_equal(f[k], D.f(0.0, xs[k], None, params))
    with pytest.raises(ValueError, match=r"\(\.\.\., 38\)"):
        D.f(0.0, np.zeros(37), None, params)


def test_specific_forces_and_moments_against_r_cross_f():
    """Eq. (2) definitions with the moment transfer r_ref x F, and the exact inverse."""
    ac = builtin_aircraft().replace(aero_reference=(0.12, 0.03, -0.2))
    rng = np.random.default_rng(9)
    C = rng.normal(scale=0.3, size=(25, 6))
    qbar = rng.uniform(200.0, 2500.0, 25)
    fm = D.specific_forces_moments(C, qbar, ac)
    S_, b, c, m = ac.wing_area, ac.span, ac.chord, ac.mass
    I = ac.inertia
    for k in range(25):
        F = qbar[k] * S_ * C[k, :3]
        M_cg = qbar[k] * S_ * np.array([b * C[k, 3], c * C[k, 4], b * C[k, 5]]) + np.cross(ac.aero_reference, F)
        assert np.allclose(fm[k, :3], F / m)
        assert fm[k, 3] == pytest.approx(M_cg[0] * I.Izz / I.gamma)
        assert fm[k, 4] == pytest.approx(M_cg[1] / I.Iyy)
        assert fm[k, 5] == pytest.approx(M_cg[2] * I.Ixx / I.gamma)
        # the paper's pitch form: M = qSc Cm / Iyy + m (X l_z - Z l_x) / Iyy
        lx, _, lz = ac.aero_reference
        paper_M = qbar[k] * S_ * c * C[k, 4] / I.Iyy + m * (fm[k, 0] * lz - fm[k, 2] * lx) / I.Iyy
        assert fm[k, 4] == pytest.approx(paper_M)
    assert np.allclose(D.coefficients_from_specific(fm, qbar, ac), C, atol=1e-12)


def test_specific_moments_from_rates_inverts_eq2():
    """L, M, N recovered from (omega, omega_dot) reproduce omega_dot through f, engine terms included."""
    params = D.DynamicsParams.from_aircraft(_aircraft(H=(500.0, 20.0, 0.0)))
    rng = np.random.default_rng(8)
    x = np.stack([random_state(params.layout, rng) for _ in range(10)])
    wdot = D.angular_acceleration(x, params)
    LMN = D.specific_moments_from_rates(x[:, params.layout.RATES], wdot, params)
    assert np.allclose(LMN, x[:, params.layout.MOMENTS], rtol=1e-12, atol=1e-10)
