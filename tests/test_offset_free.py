"""Offset-free robust design (integrators of the output errors in the LMI synthesis) and
anti-windup by back-calculation (issue: the loop as it runs in a plant)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import sympy as sp
from scipy.integrate import solve_ivp

from robustiol import ClosedLoop, Model, regions, synthesize
from robustiol.errors import InvalidInput
from robustiol.examples import cstr
from robustiol.parameters import Uncertain
from robustiol.polytope import IntegralAugmented, UncertainLinearModel, with_integral_action


def test_one_vertex_integral_h2_design_is_the_lqr_of_the_augmented_system():
    """With one vertex, no region and the default H2 channel (C2 = [I; 0], D22 = [0; I], so
    Q = I and R = I), the H2-optimal state feedback of the augmented system is its LQR gain
    −Bᵀ P (P from SciPy's CARE), and ν² = trace(B1ᵀ P B1)."""
    A = np.array([[0.0, 1.0], [-2.0, -0.3]])
    B = np.array([[0.0], [1.5]])
    plant = UncertainLinearModel.from_vertices([A], [B], W_d=np.diag([0.2, 0.5]))
    C = np.array([[1.0, 0.0]])
    d = synthesize(plant, objective="h2", integral=C)
    aug = with_integral_action(plant, C)
    assert isinstance(d.plant, IntegralAugmented) and d.plant.n == 3
    Aa, Ba = aug.A_vertices[0], aug.B_vertices[0]
    np.testing.assert_array_equal(Aa, [[0, 1, 0], [-2, -0.3, 0], [1, 0, 0]])
    P = sla.solve_continuous_are(Aa, Ba, np.eye(3), np.eye(1))
    K = -Ba.T @ P
    np.testing.assert_allclose(d.K, K, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(d.K_z, d.K[:, :2]) and np.testing.assert_allclose(d.K_i, d.K[:, 2:])
    assert d.nu == pytest.approx(float(np.sqrt(np.trace(aug.W_d.T @ P @ aug.W_d))), rel=1e-6)
    assert synthesize(plant, objective="h2").K_i is None
    with pytest.raises(InvalidInput, match="C is required"):
        with_integral_action(plant)
    with pytest.raises(InvalidInput, match="already has integral action"):
        with_integral_action(aug, C)


def test_the_offset_free_cstr_design_leaves_no_offset_anywhere_in_the_box(cstr_plant):
    """Under mismatch a pure state feedback keeps an offset (the constant Δ(x_s, θ) of eq. 33);
    with the integrators designed into the same LMIs (the region Re s < −1 holds at every
    augmented vertex) the final offsets vanish to the integration tolerance at every A2 of the
    box, and ClosedLoop(lin, op, design) takes K_z and K_i from the design."""
    lin, op, plant = cstr_plant
    d = synthesize(plant, region=regions.HalfPlane(1.0), integral=True)
    assert d.verification.passed and d.K.shape == (2, 4) and d.K_i.shape == (2, 2)
    for a, b in zip(d.plant.A_vertices, d.plant.B_vertices):
        assert np.all(np.linalg.eigvals(a + b @ d.K).real < -1.0)
    plain = synthesize(plant, region=regions.HalfPlane(1.0))
    cl, cl0 = ClosedLoop(lin, op, d), ClosedLoop(lin, op, plain)
    np.testing.assert_array_equal(cl.K, d.K_z)
    t = np.linspace(0.0, 40.0, 41)
    a2 = np.linspace(*cstr.A2_RANGE, 9)
    for A2 in a2:
        tr = cl.simulate(cstr.X0_FIG3, t, theta={"A2": A2}, rtol=1e-10, atol=1e-12)
        assert tr.status == "ok"
        np.testing.assert_allclose(tr.y[-1], op.y, rtol=0, atol=1e-8)
    off = [cl0.simulate(cstr.X0_FIG3, t, theta={"A2": A2}, rtol=1e-10, atol=1e-12).y[-1] - op.y for A2 in a2[[0, -1]]]
    assert all(abs(o[1]) > 0.05 for o in off)  # the plain design's T offset at the box's ends (K)
    with pytest.raises(InvalidInput, match="carries its integral gain"):
        ClosedLoop(lin, op, d, integral=-1.0)
    # with_gain(design) on a loop of another design takes the new design's K_i (the same tape).
    again = cl.with_gain(d, disturbances=None)
    assert again.compiled is cl.compiled and np.array_equal(again.simulator.Ki, d.K_i)
    with pytest.raises(InvalidInput, match="carries its integral gain"):
        cl.with_gain(d, integral=-1.0)
    from robustiol import certify

    # The certificate is restated on ζ = (z̄, ξ); for this design the integral states widen the
    # range of v on the zero dynamics' faces too much, and it says so (tests/test_certificate.py
    # has one that exists).
    c = certify(d)
    assert c.X.shape == (4, 4) and not c.exists and "zero dynamics may leave the region" in c.reasons[0]


@pytest.mark.parametrize("alpha", [3.0, 8.0, 11.0])
@pytest.mark.parametrize("channel", ["outer", None])
def test_fast_offset_free_designs_are_well_conditioned(alpha, channel):
    """Fast offset-free designs (integral gains of 150–300 at Re s < −11): ξ is measured in
    units of y/(2α) in the solve, so X's integral block is not α² times smaller than its z block;
    unscaled, Clarabel failed (X ≻ 0 or the H∞ LMI missed by ≈ 1e-6, or a solver error) in
    three of four cases at Re s < −8 and −11."""
    from robustiol import characterize

    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    lin = M.io_linearize(op)
    x = op.x
    plant = characterize(lin, op, region={"C_A": (x[0] - .1, x[0] + .1), "C_B": (x[1] - .1, x[1] + .1),
                                          "T": (x[2] - 10, x[2] + 10)})
    d = synthesize(plant, region=regions.HalfPlane(alpha), integral=True, input_weights=channel)
    assert d.verification.passed and d.verification.certificate.passed
    for a, b in zip(d.plant.A_vertices, d.plant.B_vertices):
        assert np.all(np.linalg.eigvals(a + b @ d.K).real < -alpha)


def _pi_loop():
    """ẋ = −x + u, y = x: an I/O-linearized loop of relative degree 1 (β = 1, α = −x)."""
    x, u = sp.symbols("x u")
    p = sp.Symbol("p")
    M = Model([x], [u], [x], [-p * x], [[1]], parameters={p: Uncertain(1.0, 0.5, 1.5)})
    op = M.steady_state(outputs={x: 0.0})
    return M, op, M.io_linearize(op)


def test_back_calculation_removes_the_windup_overshoot_and_matches_scipy():
    """A loop whose input saturates for seconds: without anti-windup the integrator winds up and
    the output overshoots far past the set-point; with back-calculation (K_aw = ω K_i⁻¹ β_o)
    the overshoot is a fraction of it. The engine's loop equals the same hybrid loop written
    in numpy under solve_ivp, with and without anti-windup."""
    M, op, lin = _pi_loop()
    K, Ki, lim = np.array([[-2.0]]), np.array([[-2.0]]), (np.array([-1.0]), np.array([1.0]))
    t = np.linspace(0.0, 15.0, 301)
    x0 = np.array([4.0])
    res = {}
    for aw in (False, 3.0):
        cl = ClosedLoop(lin, op, K, integral=Ki, u_limits=lim, anti_windup=aw)
        tr = cl.simulate(x0, t, theta={"p": 1.2}, rtol=1e-10, atol=1e-12)
        kaw = 0.0 if aw is False else aw / Ki[0, 0] * 1.0  # ω K_i⁻¹ β_o, β_o = 1
        assert (cl.K_aw is None) == (aw is False)

        def rhs(_t, s, kaw=kaw):
            x, xi = s
            v = K[0, 0] * x + Ki[0, 0] * xi
            uhat = v + 1.0 * x  # β_o⁻¹ (v − α_o), α_o = −x at the nominal p = 1
            u = min(max(uhat, -1.0), 1.0)
            return [-1.2 * x + u, x + kaw * (u - uhat)]

        ref = solve_ivp(rhs, (0.0, 15.0), [x0[0], 0.0], t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
        np.testing.assert_allclose(tr.x[:, 0], ref.y[0], rtol=1e-6, atol=1e-7)
        res[aw] = float(-np.min(tr.y[:, 0]))  # overshoot below the set-point 0
        np.testing.assert_allclose(tr.y[-1], 0.0, atol=1e-4)
    assert res[False] > 0.5 and res[3.0] < 0.35 * res[False], res  # 0.78 and 0.23 below the set-point
    default = ClosedLoop(lin, op, K, integral=Ki, u_limits=lim)  # ω from the nominal loop's slowest pole
    s = np.linalg.eigvals(np.array([[-1.0 + 1.0 - 2.0, -2.0], [1.0, 0.0]]))  # [[F + B K, B K_i], [C, 0]]
    np.testing.assert_allclose(default.K_aw, [[np.min(np.abs(s.real)) / Ki[0, 0]]])
    assert ClosedLoop(lin, op, K, integral=Ki).K_aw is None  # no limits, nothing to wind up
    with pytest.raises(InvalidInput, match="anti_windup must be"):
        ClosedLoop(lin, op, K, integral=Ki, u_limits=lim, anti_windup=-1.0)


def test_the_error_metrics_leave_out_the_back_calculation_term():
    """ISE and IAE measure y − y_s only: with anti-windup active (a saturating start) they equal
    the integrals of the simulated output's error (trapezoid on a fine grid), not of the
    integrators' rate e + K_aw (u − û)."""
    from scipy.integrate import trapezoid

    M, op, lin = _pi_loop()
    cl = ClosedLoop(lin, op, np.array([[-2.0]]), integral=np.array([[-2.0]]),
                    u_limits=(np.array([-1.0]), np.array([1.0])))
    t = np.linspace(0.0, 15.0, 30001)
    tr = cl.simulate(np.array([4.0]), t, rtol=1e-11, atol=1e-13)
    assert np.min(tr.u) == -1.0  # the input saturates
    e = tr.y[:, 0] - op.y[0]
    assert tr.metrics["ise"][0] == pytest.approx(trapezoid(e**2, t), rel=1e-6)
    assert tr.metrics["iae"][0] == pytest.approx(trapezoid(np.abs(e), t), rel=1e-5)
