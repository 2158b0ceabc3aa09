"""robustiol.iolin against normal forms known by hand: the paper's CSTR (eqs. 62–66), a SISO
pendulum, the non-minimum-phase PVTOL (relative degrees (2, 2)), a constructed model with
unequal relative degrees (1, 2) (see iolin_models), and the error cases."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import sympy as sp

import iolin_models
from robustiol import IOLinearization, Model, OperatingPoint
from robustiol.errors import InvalidModel, RelativeDegreeError, SingularDecouplingMatrix
from robustiol.examples import cstr


def _zero(e) -> bool:
    return sp.simplify(e) == 0


@pytest.fixture(scope="module")
def cstr_case(cstr_setup):
    return cstr_setup.M, cstr_setup.op, cstr_setup.lin


# --- the CSTR --------------------------------------------------------------------------------


def test_cstr_relative_degrees_beta_alpha(cstr_case):
    M, op, lin = cstr_case
    CA, CB, T = M.states
    c = {n: sp.Symbol(n) for n in cstr.TABLE_1}
    assert lin.relative_degrees == (1, 1)
    rcp = c["rho"] * c["Cp"]
    expected = sp.Matrix([[-CB, 0], [(c["T0"] - T) / rcp, 1 / (c["V"] * rcp)]])
    assert all(_zero(e) for e in lin.beta - expected)
    # α_o = L_f h at nominal A2 (eq. 8): rows 2 and 3 of f_o.
    assert all(_zero(e) for e in lin.alpha - M.f_nominal[1:, :])
    assert [list(zi) for zi in lin.z] == [[CB], [T]]
    np.testing.assert_allclose(lin.beta_at(op.x), [[-op.x[1], 0], [(295 - op.x[2]) / 4200, 1 / 42]], rtol=1e-14)
    assert isinstance(lin, IOLinearization) and "relative_degrees=(1, 1)" in repr(lin)


def test_cstr_zero_dynamics_is_the_CA_equation(cstr_case):
    M, op, lin = cstr_case
    CA, CB, T = M.states
    assert list(lin.eta) == [CA]
    # η̇ = f_1 + g_1 u* with u* = β⁻¹(−α): the C_A balance of eq. (62) under the inner loop (eq. 64).
    ustar = lin.beta.LUsolve(-sp.Matrix(lin.alpha))
    ca_eq = M.f_nominal[0] + (M.g_nominal[0, :] * ustar)[0]
    assert _zero(lin.zero_dynamics[0] - ca_eq)
    # On z = z_s, u₁* = (k1 C_A − k2 C_BS)/C_BS; at the steady state it is F/V = 0.1, so the
    # Jacobian is −k1 − 2 k3 C_AS − F/V + (C_A0 − C_AS) k1 / C_BS.
    mp = lin.is_minimum_phase(op)
    assert mp and mp.minimum_phase and mp.eigenvalues.shape == (1,)
    R, T_s = 8.314, op.x[2]
    k1 = 2.0e6 * math.exp(-5.0e4 / (R * T_s))
    k3 = 1.2e6 * math.exp(-5.7e4 / (R * T_s))
    expected = -k1 - 2 * k3 * op.x[0] - 0.1 + (1.0 - op.x[0]) * k1 / op.x[1]
    assert expected < 0
    assert mp.eigenvalues[0].real == pytest.approx(expected, rel=1e-9)
    assert "MinimumPhase(True, eigenvalues=[" in repr(mp)


def test_cstr_inner_loop_symbolic_and_numeric(cstr_case):
    M, op, lin = cstr_case
    v = sp.symbols("v1 v2")
    u = lin.inner_loop(v)
    assert u.shape == (2, 1)
    # At the steady state with v = 0 the inner loop returns u_s (eq. 21).
    np.testing.assert_allclose(lin.u_at(op.x, [0, 0]), op.u, rtol=1e-10)
    num = sp.lambdify([list(M.states), v], u.subs({s: x for s, x in M.constants.items()}))
    np.testing.assert_allclose(np.ravel(num(op.x, [0.3, -2.0])), lin.u_at(op.x, [0.3, -2.0]), rtol=1e-12)


def test_linearization_pickles(cstr_case):
    M, op, lin = cstr_case
    lin.beta_at(op.x)  # builds a (non-picklable) numeric evaluator
    lin2 = pickle.loads(pickle.dumps(lin))
    assert lin2.relative_degrees == (1, 1) and lin2.beta == lin.beta
    np.testing.assert_allclose(lin2.beta_at(op.x), lin.beta_at(op.x))


# --- other known normal forms -------------------------------------------------------------------


def test_pendulum_siso():
    M = iolin_models.pendulum()
    op = M.steady_state(outputs={0: 0.3})
    lin = M.io_linearize(op)
    x1, x2 = M.states
    p = iolin_models.PENDULUM
    assert lin.relative_degrees == (2,)
    assert list(lin.z_flat) == [x1, x2]
    assert _zero(lin.beta[0, 0] - 1 / (sp.Symbol("mass") * sp.Symbol("l") ** 2))
    assert lin.eta.shape == (0, 1) and lin.zero_dynamics.shape == (0, 1)
    mp = lin.is_minimum_phase(op)
    assert mp and mp.eigenvalues.size == 0  # no zero dynamics: trivially minimum phase
    np.testing.assert_allclose(lin.alpha_at([0.3, 0.7]), [-(p["g0"] / p["l"]) * math.sin(0.3) - 0.05 / p["mass"] * 0.7])
    np.testing.assert_array_equal(lin.F, [[0, 1], [0, 0]])
    np.testing.assert_array_equal(lin.B, [[0], [1]])


def test_pvtol_is_non_minimum_phase():
    eps = 0.5
    M = iolin_models.pvtol(eps)
    op = M.steady_state(outputs={0: 0.0, 1: 0.0}, guess=np.zeros(6))
    np.testing.assert_allclose(op.u, [1.0, 0.0], atol=1e-12)
    lin = M.io_linearize(op)
    x = M.states
    assert lin.relative_degrees == (2, 2)
    s, c = sp.sin(x[4]), sp.cos(x[4])
    e = sp.Symbol("epsilon")
    assert all(_zero(v) for v in lin.beta - sp.Matrix([[-s, e * c], [c, e * s]]))
    assert list(lin.eta) == [x[4], x[5]]
    # θ̈ = (g0/ε) sin θ (Hauser, Sastry & Meyer 1992)
    assert _zero(lin.zero_dynamics[0] - x[5])
    assert _zero(lin.zero_dynamics[1] - sp.sin(x[4]) / e)
    mp = lin.is_minimum_phase(op)
    assert not mp
    np.testing.assert_allclose(np.sort(mp.eigenvalues.real), [-1 / math.sqrt(eps), 1 / math.sqrt(eps)], rtol=1e-10)


def test_unequal_relative_degrees_and_zero_dynamics():
    M = iolin_models.unequal()
    x1, x2, x3, x4 = M.states
    op = M.steady_state(outputs={x3: 0.5, x1: 0.2}, guess=[0.2, 0, 0.5, 0, 0, 0])
    assert op.x[3] == pytest.approx(0.0, abs=1e-12)
    lin = M.io_linearize(op)
    assert lin.relative_degrees == (1, 2)
    assert [list(zi) for zi in lin.z] == [[x3], [x1, x2]]
    assert lin.beta == sp.Matrix([[0, 1], [1, x3]])
    assert all(_zero(v) for v in lin.alpha - sp.Matrix([-x3 + sp.sin(x1), -x1 + x3 * x4]))
    assert list(lin.eta) == [x4]
    u1s = 0.2 - 0.5 * (0.5 - math.sin(0.2))
    mp = lin.is_minimum_phase(op)
    assert mp
    assert mp.eigenvalues[0].real == pytest.approx(-1.0 + u1s, rel=1e-10)
    np.testing.assert_allclose(op.u[0], u1s, rtol=1e-10)


def test_user_supplied_eta():
    M = iolin_models.unequal()
    x1, x2, x3, x4 = M.states
    op = M.steady_state(outputs={x3: 0.5, x1: 0.2}, guess=[0.2, 0, 0.5, 0, 0, 0])
    lin = M.io_linearize(op, eta=[x4 + x1])
    assert list(lin.eta) == [x4 + x1]
    assert lin.is_minimum_phase(op).eigenvalues[0].real == pytest.approx(-1.0 + 0.2 - 0.5 * (0.5 - math.sin(0.2)), rel=1e-9)
    with pytest.raises(InvalidModel, match="does not complete z"):
        M.io_linearize(op, eta=[x1 ** 2])
    with pytest.raises(InvalidModel, match="1 entries"):
        M.io_linearize(op, eta=[x4, x2])


# --- the zero test: unsimplified zeros and tiny nonzeros -------------------------------------------


def test_unsimplified_zero_is_zero_and_tiny_value_is_not():
    x1, x2, u = sp.symbols("x1 x2 u")
    hidden_zero = sp.sin(x1) ** 2 + sp.cos(x1) ** 2 - 1
    M = Model([x1, x2], [u], [x1], f=[x2, -x1], g=[hidden_zero, 1])
    assert M.io_linearize().relative_degrees == (2,)
    # … also inside a product, where the roundoff is as large as the product's own value.
    nested = sp.exp(x1) * (sp.sin(x1 + x2) ** 2 + sp.cos(x1 + x2) ** 2 - 1) * (x2 + 3)
    assert Model([x1, x2], [u], [x1], f=[x2, -x1], g=[nested, 1]).io_linearize().relative_degrees == (2,)
    tiny = 1e-14 * sp.exp(-x1)
    assert Model([x1, x2], [u], [x1], f=[x2, -x1], g=[tiny, 1]).io_linearize().relative_degrees == (1,)
    # Underflows to 0.0 in double precision over the whole sampling box, but is not zero:
    # the relative degree is 1 (decided in 30 digits), and then β = L_g h is numerically
    # singular — had it been taken for zero, r = 2 and β = 1 would raise nothing.
    under = sp.exp(-2000 / x1)
    with pytest.raises(SingularDecouplingMatrix, match="rank 0 < m = 1"):
        Model([x1, x2], [u], [x1], f=[x2, -x1], g=[under, 1]).io_linearize()


# --- errors ------------------------------------------------------------------------------------


def test_relative_degree_undefined_names_the_output():
    x1, x2, u = sp.symbols("x1 x2 u")
    M = Model([x1, x2], [u], [x1], f=[-x1, -x2], g=[0, 1])  # u never reaches x1
    with pytest.raises(RelativeDegreeError, match=r"output y1 = x1.*k = 0\.\.1.*undefined"):
        M.io_linearize()
    # L_g h = x2 ≢ 0 but vanishes at the operating point: not defined there.
    M2 = Model([x1, x2], [u], [x1], f=[-x1, -x2], g=[x2, 0])
    op = OperatingPoint(x=np.zeros(2), u=np.zeros(1), y=np.zeros(1))
    with pytest.raises(RelativeDegreeError, match="y1 = x1.*vanishes at the operating point"):
        M2.io_linearize(op)


def test_singular_beta():
    x1, x2, u1, u2 = sp.symbols("x1 x2 u1 u2")
    M = Model([x1, x2], [u1, u2], [x1, x2], f=[-x1, -x2], g=[[1, 1], [2, 2]])
    op = M.steady_state(inputs={u1: 0.0, u2: 0.0})
    with pytest.raises(SingularDecouplingMatrix, match=r"singular at the operating point x_s = \[0\.0, 0\.0\]: rank 1 < m = 2"):
        M.io_linearize(op)
    # Singular only at a point: β = [[1, x1], [1, 1]], det = 1 − x1.
    M2 = Model([x1, x2], [u1, u2], [x1, x2], f=[-x1, -x2], g=[[1, x1], [1, 1]])
    with pytest.raises(SingularDecouplingMatrix, match=r"x_s = \[1\.0, 0\.0\]: rank 1"):
        M2.io_linearize(OperatingPoint(x=np.array([1.0, 0.0]), u=np.zeros(2), y=np.array([1.0, 0.0])))
    assert M2.io_linearize(OperatingPoint(x=np.array([2.0, 0.0]), u=np.zeros(2), y=np.array([2.0, 0.0]))).relative_degrees == (1, 1)


def test_zero_dynamics_in_eta_is_eq_64(cstr_case):
    M, op, lin = cstr_case
    eb, rhs = lin.zero_dynamics_in_eta(op)
    q = sp.lambdify(eb[0], rhs[0].subs(M.constants))
    CAs, CBs, Ts = op.x
    R = 8.314
    k1 = 2.0e6 * math.exp(-5.0e4 / (R * Ts))
    k2 = 1.2e6 * math.exp(-6.5e4 / (R * Ts))
    k3 = 1.2e6 * math.exp(-5.7e4 / (R * Ts))
    for eta in (-0.1, 0.0, 0.05, 0.2):
        u1 = (k1 * (eta + CAs) - k2 * CBs) / CBs  # u* holds C_B at C_BS (eq. 68 with v = 0)
        eq64 = -k1 * (eta + CAs) - k3 * (eta + CAs) ** 2 + (1.0 - eta - CAs) * u1
        assert q(eta) == pytest.approx(eq64, rel=1e-10, abs=1e-15)
    assert abs(q(0.0)) < 1e-14


def test_pvtol_zero_dynamics_in_eta():
    M = iolin_models.pvtol(0.5)
    op = M.steady_state(outputs={0: 0.0, 1: 0.0}, guess=np.zeros(6))
    lin = M.io_linearize(op)
    eb, rhs = lin.zero_dynamics_in_eta(op)
    e = sp.Symbol("epsilon")
    assert _zero(rhs[0] - eb[1]) and _zero(rhs[1] - sp.sin(eb[0]) / e)


def test_relative_degree_that_changes_over_theta_box():
    # Nominal θ_o = 1 cancels the direct input path of y = x1 (r = 2 there); any other θ in Θ
    # gives r = 1: Assumption 4 fails.
    x1, x2, u, th = sp.symbols("x1 x2 u theta")
    M = Model([x1, x2], [u], [x1], f=[x2, -x1], g=[th - 1, 1], parameters={th: (1.0, 0.5, 1.5)})
    with pytest.raises(RelativeDegreeError, match="y1 = x1.*Assumption 4"):
        M.io_linearize()
    assert M.io_linearize(check_theta=False).relative_degrees == (2,)


def test_closed_loop_jacobian_matches_sympy():
    # Complex-step Jacobian of ẋ = f_o + g_o β⁻¹(−α) against sympy's, and the central-difference
    # fallback for a non-analytic model (Abs).
    M = iolin_models.unequal()
    op = M.steady_state(outputs={M.states[2]: 0.5, M.states[0]: 0.2}, guess=[0.2, 0, 0.5, 0, 0, 0])
    lin = M.io_linearize(op)
    field = sp.Matrix(M.f_nominal) + sp.Matrix(M.g_nominal) * lin.inner_loop([0, 0])
    J = sp.lambdify([list(M.states)], field.jacobian(list(M.states)))
    x = np.array([0.3, -0.2, 0.4, 0.1])
    np.testing.assert_allclose(lin.closed_loop_jacobian(x), np.asarray(J(x), dtype=float), rtol=1e-13, atol=1e-14)
    x1, x2, u = sp.symbols("x1 x2 u")
    Mabs = Model([x1, x2], [u], [x1], f=[x2, -sp.Abs(x1) * x2], g=[0, 1])
    lab = Mabs.io_linearize()
    np.testing.assert_allclose(lab.closed_loop_jacobian([0.5, 2.0]), [[0, 1], [0, 0]], atol=1e-8)
    np.testing.assert_allclose(lab.transform_jacobian([0.5, 2.0]), np.eye(2), atol=1e-8)


def test_hidden_zero_entries_of_beta_are_exact_zeros():
    x1, x2, u1, u2 = sp.symbols("x1 x2 u1 u2")
    hz = sp.sin(x1) ** 2 + sp.cos(x1) ** 2 - 1
    M = Model([x1, x2], [u1, u2], [x1, x2], f=[-x1, -x2], g=[[1 + x2**2, hz], [0, 1]])
    lin = M.io_linearize()
    assert lin.beta == sp.Matrix([[1 + x2**2, 0], [0, 1]])
