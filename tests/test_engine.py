"""The Rust engine through the public API, against answers known independently.

* the CSTR of ``robustiol.examples.cstr`` against SciPy ``solve_ivp(DOP853)`` of the same closed
  loop written in numpy (``cstr_reference``), and against the exact linear behaviour of the
  inner loop at the nominal parameters;
* the Dormand–Prince tableau against SciPy's ``RK45``;
* linear one-state loops whose trajectories and metrics have closed forms;
* sweep determinism (threads, shards), statuses, cancellation, input limits.

Tolerance convention for adaptive runs: with engine tolerances (rtol, atol), an error is
accepted when ≤ 100 · (rtol · scale + atol), scale being the magnitude of the quantity
(the global error of a stable problem stays within a small multiple of the local tolerance).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import scipy.integrate._ivp.rk as scipy_rk
import sympy as sp
from scipy.integrate import quad, solve_ivp
from scipy.linalg import expm, solve_continuous_lyapunov
from scipy.optimize import fsolve

import cstr_reference as ref
from robustiol import STATUS_NAMES, Simulator, _core, compile_closed_loop
from robustiol.examples import cstr

STATUS = {name: code for code, name in enumerate(STATUS_NAMES)}
GLOBAL = 100.0  # global-error factor over the local tolerance (see module docstring)


def _bound(rtol: float, atol: float, scale) -> np.ndarray:
    return GLOBAL * (rtol * np.abs(scale) + atol)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def compiled():
    return cstr.compile_cstr()


@pytest.fixture(scope="module")
def ss():
    return cstr.steady_state()


# --- steady state -------------------------------------------------------------------------


def test_steady_state_matches_anchors(ss):
    c = ref.PARAMS
    T_S = c["E2"] / (c["R"] * math.log(ref.A2_NOMINAL / 0.0013))
    assert ss.x[2] == pytest.approx(T_S, rel=1e-14)
    assert T_S == pytest.approx(378.73, abs=0.005)
    assert ss.x[0] == pytest.approx(0.2789, abs=5e-5)
    assert ss.x[1] == pytest.approx(0.6992, abs=5e-5)
    assert ss.u[0] == 0.1
    assert ss.u[1] == pytest.approx(331.0, abs=0.05)
    np.testing.assert_array_equal(ss.y, ss.x[1:])


def test_steady_state_is_an_equilibrium(ss):
    f = ref.f(ss.x, ref.A2_NOMINAL)
    gu = ref.g(ss.x) @ ss.u
    # Terms of each balance, for the scale of the residual.
    k1, k2, k3 = ref.rates(ss.x[2], ref.A2_NOMINAL)
    scale = np.array([k1 * ss.x[0], k1 * ss.x[0], 5e5 * k2 * ss.x[1] / 4200])
    assert np.all(np.abs(f + gu) <= 1e-13 * scale), f + gu


def test_steady_state_mass_balances_by_root_finding(ss):
    """C_A, C_B from the mass balances at T_S, F/V = 0.1 solved numerically, independently."""
    T = ss.x[2]
    k1, k2, k3 = ref.rates(T, ref.A2_NOMINAL)

    def balances(c):
        ca, cb = c
        return [-k1 * ca - k3 * ca**2 + (1.0 - ca) * 0.1, k1 * ca - k2 * cb - cb * 0.1]

    root = fsolve(balances, [0.5, 0.5], xtol=1e-13)
    np.testing.assert_allclose(ss.x[:2], root, rtol=1e-10)
    # The energy balance then fixes Q.
    Q = -(ref.f(ss.x, ref.A2_NOMINAL)[2] + (ref.PARAMS["T0"] - T) / 4200 * 0.1) * 0.01 * 4200
    assert ss.u[1] == pytest.approx(Q, rel=1e-12)


# --- the CSTR closed loop against SciPy ---------------------------------------------------

RTOL, ATOL = 1e-8, 1e-10
T_GRID = np.arange(11.0)


def _scipy_closed_loop(K, A2, ss, t_eval):
    y0 = np.concatenate([cstr.X0_FIG3, np.zeros(5)])
    sol = solve_ivp(
        ref.closed_loop_rhs,
        (0.0, 10.0),
        y0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        t_eval=t_eval,
        args=(K, A2, ss.y, ss.y, ss.u),
    )
    assert sol.success
    return sol


def _inner_loop_u(x, K, ss):
    """u = β_o(x)⁻¹ (K (z − z_ref) − α_o(x)) for each row of x, in numpy."""
    out = []
    for xi in x:
        fo = ref.f(xi, ref.A2_NOMINAL)
        beta = ref.g(xi)[1:]
        out.append(np.linalg.solve(beta, K @ (xi[1:] - ss.y) - fo[1:]))
    return np.array(out)


@pytest.mark.parametrize("A2", [cstr.A2_NOMINAL, 1.8e5, 2.2e6], ids=["nominal", "A2=1.8e5", "A2=2.2e6"])
@pytest.mark.parametrize("design", ["robust", "conventional"])
def test_cstr_matches_scipy_dop853(compiled, ss, design, A2):
    K = cstr.K_ROBUST if design == "robust" else cstr.K_CONVENTIONAL
    sim = cstr.simulator(K, compiled)
    tr = sim.simulate(cstr.X0_FIG3, T_GRID, theta=[A2], rtol=RTOL, atol=ATOL)
    assert tr.status == "ok"
    sol = _scipy_closed_loop(K, A2, ss, T_GRID)
    want = sol.y.T
    # States on the grid.
    scale = np.abs(want[:, :3]).max(axis=0)
    err = np.abs(tr.x - want[:, :3])
    assert np.all(err <= _bound(RTOL, ATOL, scale)), err.max(axis=0) / scale
    # Outputs and normal-form coordinates are (C_B, T); v and u follow from the states.
    np.testing.assert_array_equal(tr.y, tr.x[:, 1:])
    np.testing.assert_array_equal(tr.z, tr.x[:, 1:])
    dz = tr.x[:, 1:] - ss.y
    assert np.all(np.abs(tr.v - dz @ K.T) <= 1e-14 * (np.abs(dz) @ np.abs(K).T))  # a 2-term dot product
    np.testing.assert_allclose(tr.u, _inner_loop_u(tr.x, K, ss), rtol=1e-11)
    assert tr.xi.shape == (len(T_GRID), 0)
    # Quadrature metrics (ISE, IAE per output; effort).
    m = tr.metrics
    ise, iae, effort = want[-1, 3:5], want[-1, 5:7], want[-1, 7]
    assert np.all(np.abs(m["ise"] - ise) <= _bound(RTOL, ATOL, ise)), (m["ise"], ise)
    # |e| has a kink where e changes sign, and the error of an RK step across a kink, O(|ė| h²),
    # is not what the embedded estimate measures: outputs that cross their set-point get a
    # relative 1e-5 allowance on top (the reference resolves the kink with tiny steps).
    dense = _scipy_closed_loop(K, A2, ss, np.linspace(0, 10, 4001)).y.T
    crosses = np.array([np.any(np.diff(np.sign(dense[:, 1 + j] - ss.y[j])) != 0) for j in range(2)])
    iae_tol = _bound(RTOL, ATOL, iae) + np.where(crosses, 1e-5 * iae, 0.0)
    assert np.all(np.abs(m["iae"] - iae) <= iae_tol), (m["iae"], iae, crosses)
    assert abs(m["effort"] - effort) <= _bound(RTOL, ATOL, effort), (m["effort"], effort)
    # Final deviation: |y(10) − y_ref|; maximum deviation: at least the initial one and no more
    # than the reference's maximum over a fine grid.
    dev_final = np.abs(want[-1, 1:3] - ss.y)
    assert np.all(np.abs(m["final_dev"] - dev_final) <= _bound(RTOL, ATOL, scale[1:]))
    dev_max = np.abs(dense[:, 1:3] - ss.y).max(axis=0)
    dev0 = np.abs(cstr.X0_FIG3[1:] - ss.y)
    assert np.all(m["max_dev"] >= dev0)
    assert np.all(m["max_dev"] <= dev_max + _bound(RTOL, ATOL, scale[1:]))
    # max |u|: at least |u(0)|, at most the reference maximum over the fine grid.
    u_dense = np.abs(_inner_loop_u(dense[:, :3], K, ss)).max(axis=0)
    u0 = np.abs(_inner_loop_u(cstr.X0_FIG3[None], K, ss)[0])
    assert np.all(m["max_abs_u"] >= u0 * (1 - 1e-12))
    assert np.all(m["max_abs_u"] <= u_dense * (1 + 1e-6))
    assert m["t_end"] == 10.0


@pytest.mark.parametrize("design", ["robust", "conventional"])
def test_nominal_inner_loop_linearizes_exactly(compiled, ss, design):
    """At the nominal A2 the z-subsystem is ż = v = K (z − z_ref) (relative degree 1, F = 0, B = I)."""
    K = cstr.K_ROBUST if design == "robust" else cstr.K_CONVENTIONAL
    rtol, atol = 1e-10, 1e-12
    sim = cstr.simulator(K, compiled)
    t = np.linspace(0.0, 10.0, 41)
    tr = sim.simulate(cstr.X0_FIG3, t, rtol=rtol, atol=atol)
    assert tr.status == "ok"
    e0 = cstr.X0_FIG3[1:] - ss.y
    exact = np.array([expm(K * ti) @ e0 for ti in t])
    scale = np.abs(tr.z).max(axis=0)
    err = np.abs((tr.z - ss.y) - exact)
    assert np.all(err <= _bound(rtol, atol, scale)), err.max(axis=0)
    # ISE_j = W_jj with W = ∫ e^{Kt} e0 e0ᵀ e^{Kᵀt} dt: K W + W Kᵀ = e^{KT} e0 e0ᵀ e^{KᵀT} − e0 e0ᵀ.
    eT = expm(K * 10.0) @ e0
    W = solve_continuous_lyapunov(K, np.outer(eT, eT) - np.outer(e0, e0))
    ise = np.diag(W)
    assert np.all(np.abs(tr.metrics["ise"] - ise) <= _bound(rtol, atol, ise)), (tr.metrics["ise"], ise)
    if design == "conventional":
        # Decoupled first-order decay at rate 1.5: closed forms.
        np.testing.assert_allclose(ise, e0**2 / 3.0 * (1 - math.exp(-30.0)), rtol=1e-12)
        iae = np.abs(e0) / 1.5 * (1 - math.exp(-15.0))
        assert np.all(np.abs(tr.metrics["iae"] - iae) <= _bound(rtol, atol, iae))
        # Both outputs enter the 2 % band at ln(50)/1.5, seen at the first accepted step after.
        h = 0.01
        out = sim.engine.simulate(
            cstr.X0_FIG3, np.array([cstr.A2_NOMINAL]), np.array([0.0, 10.0]), rtol=rtol, atol=atol, max_step=h
        )
        names = [n for n, w in _core.metric_columns(3, 2) for _ in range(w)]
        st = out["metrics"][[i for i, n in enumerate(names) if n == "settling_time"]]
        assert np.all(st >= math.log(50) / 1.5) and np.all(st <= math.log(50) / 1.5 + h), st


# --- tableaus -------------------------------------------------------------------------------


def test_dopri5_tableau_equals_scipy_rk45():
    tb = _core.tableau("dopri5")
    R = scipy_rk.RK45
    a = np.zeros_like(R.A)
    for i, row in enumerate(tb["a"]):
        assert len(row) == i
        a[i, : len(row)] = row
    np.testing.assert_allclose(tb["c"], R.C, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a, R.A, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tb["b"], R.B, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tb["e"], R.E, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tb["p"], R.P, rtol=0, atol=1e-15)
    assert (tb["order"], tb["error_order"]) == (R.order, R.error_estimator_order)


@pytest.mark.parametrize("name", [m[0] for m in _core.METHODS])
def test_tableau_invariants(name):
    tb = _core.tableau(name)
    c, b, p = np.array(tb["c"]), np.array(tb["b"]), np.array(tb["p"])
    s = len(c)
    assert math.isclose(b.sum(), 1.0, abs_tol=1e-15)
    for i, row in enumerate(tb["a"]):
        assert math.isclose(sum(row), c[i], abs_tol=1e-15), (i, row)
    # The continuous extension ends at the propagated solution: Σ_q p[j][q] = b_j, and 0 for k_S.
    np.testing.assert_allclose(p.sum(axis=1), np.append(b, 0.0), atol=1e-14)
    assert p.shape == (s + 1, 4)
    if tb["e"]:
        assert math.isclose(sum(tb["e"]), 0.0, abs_tol=1e-15)
    if name == "rk4":
        np.testing.assert_allclose(b, [1 / 6, 1 / 3, 1 / 3, 1 / 6], rtol=1e-15)
        np.testing.assert_allclose(c, [0.0, 0.5, 0.5, 1.0])
        assert tb["e"] == []


def test_bs32_tableau_equals_scipy_rk23():
    tb = _core.tableau("bs32")
    R = scipy_rk.RK23
    a = np.zeros_like(R.A)
    for i, row in enumerate(tb["a"]):
        a[i, : len(row)] = row
    np.testing.assert_allclose(tb["c"], R.C, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a, R.A, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tb["b"], R.B, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tb["e"], R.E, rtol=0, atol=1e-15)
    p = np.array(tb["p"])
    np.testing.assert_allclose(p[:, : R.P.shape[1]], R.P, rtol=0, atol=1e-15)  # a cubic: θ⁴ column 0
    assert not p[:, R.P.shape[1]:].any()
    assert (tb["order"], tb["error_order"]) == (R.order, R.error_estimator_order)


@pytest.mark.parametrize("method", ["tsit5", "bs32"])
def test_other_adaptive_methods_match_scipy_dop853(compiled, ss, method):
    """The tableaus added as data run the same closed loop to the same tolerance (here against
    SciPy's DOP853 at 1e-12), and take fewer (tsit5) or more (bs32, third order) steps than dopri5."""
    K, A2 = cstr.K_ROBUST, 1.8e5
    sim = cstr.simulator(K, compiled)
    tr = sim.simulate(cstr.X0_FIG3, T_GRID, theta=[A2], rtol=RTOL, atol=ATOL, method=method)
    assert tr.status == "ok"
    want = _scipy_closed_loop(K, A2, ss, T_GRID).y.T
    scale = np.abs(want[:, :3]).max(axis=0)
    err = np.abs(tr.x - want[:, :3])
    assert np.all(err <= _bound(RTOL, ATOL, scale)), err.max(axis=0) / scale
    ise = want[-1, 3:5]
    assert np.all(np.abs(tr.metrics["ise"] - ise) <= _bound(RTOL, ATOL, ise))
    ref = sim.simulate(cstr.X0_FIG3, T_GRID, theta=[A2], rtol=RTOL, atol=ATOL)
    if method == "bs32":
        assert tr.metrics["steps"] > 3 * ref.metrics["steps"]
    else:
        assert 0.5 * ref.metrics["steps"] <= tr.metrics["steps"] <= 1.5 * ref.metrics["steps"]


def test_unknown_tableau():
    from robustiol.errors import InvalidInput

    with pytest.raises(InvalidInput, match="nope"):
        _core.tableau("nope")


# --- one-state linear loops with closed forms ---------------------------------------------

xs, th, th_o = sp.symbols("x theta theta_o")


def _linear(theta_o: float):
    """ẋ = θ x + u, y = z = x; inner loop α_o = θ_o x, β_o = 1, so u = v − θ_o x."""
    return compile_closed_loop(
        states=[xs],
        parameters=[th],
        constants={th_o: theta_o},
        f=[th * xs],
        g=[[1]],
        h=[xs],
        alpha=[th_o * xs],
        beta=[[1]],
        z=[xs],
    )


@pytest.fixture(scope="module")
def linear():
    return _linear(0.7)


LINEAR_CASES = [
    # x0, θ − θ_o, set-point c, u_ref
    (1.5, 0.0, 0.0, 0.0),
    (-0.4, 0.6, 0.0, 0.0),
    (1.5, 0.6, 2.0, -1.4),
    (0.3, -0.5, 1.0, 0.5),
    (0.2, 0.9, 1.0, 0.0),  # the error changes sign at t ≈ 0.62: |e| has a kink
]


@pytest.mark.parametrize("x0,mismatch,c,u_ref", LINEAR_CASES)
def test_linear_loop_metrics_closed_form(linear, x0, mismatch, c, u_ref):
    """ẋ = θx + u, u = −k(x − c) − θ_o x: x = x* + (x0 − x*) e^{λt}, λ = θ − θ_o − k, x* = −kc/λ."""
    k, theta_o, T = 2.0, 0.7, 3.0
    theta = theta_o + mismatch
    lam = theta - theta_o - k
    x_star = -k * c / lam
    a, b = x_star - c, x0 - x_star  # e(t) = x(t) − c = a + b e^{λt}
    rtol, atol = 1e-10, 1e-12
    sim = Simulator(linear, [[-k]], z_ref=[c], y_ref=[c], u_ref=[u_ref], theta_nominal=[theta_o])
    t = np.linspace(0, T, 13)
    tr = sim.simulate([x0], t, theta=[theta], rtol=rtol, atol=atol)
    assert tr.status == "ok"

    def x_exact(tt):
        return x_star + b * np.exp(lam * tt)

    def u_exact(tt):
        return -k * (x_exact(tt) - c) - theta_o * x_exact(tt)

    assert np.all(np.abs(tr.x[:, 0] - x_exact(t)) <= _bound(rtol, atol, max(abs(x0), abs(x_star))))
    np.testing.assert_allclose(tr.v[:, 0], -k * (tr.x[:, 0] - c), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(tr.u[:, 0], -k * (tr.x[:, 0] - c) - theta_o * tr.x[:, 0], rtol=1e-14, atol=1e-15)
    m = tr.metrics
    # ISE in closed form; IAE and effort by adaptive quadrature of the exact solution.
    ise = a * a * T + 2 * a * b * np.expm1(lam * T) / lam + b * b * np.expm1(2 * lam * T) / (2 * lam)
    kink = [float(np.log(-a / b) / lam)] if a * b < 0 and 0 < np.log(-a / b) / lam < T else None
    iae = quad(lambda s: abs(a + b * math.exp(lam * s)), 0, T, points=kink, epsabs=1e-14, epsrel=1e-13)[0]
    effort = quad(lambda s: (u_exact(s) - u_ref) ** 2, 0, T, epsabs=1e-14, epsrel=1e-13)[0]
    for name, want in (("ise", ise), ("iae", iae), ("effort", effort)):
        got = float(np.squeeze(m[name]))
        assert abs(got - want) <= _bound(rtol, atol, want), (name, got, want)
    e_T = abs(a + b * math.exp(lam * T))
    assert abs(m["final_dev"][0] - e_T) <= _bound(rtol, atol, max(abs(x0), abs(x_star)))
    # e is monotone or has one kink in |e|: its maximum is at t = 0 or t = T.
    assert m["max_dev"][0] == pytest.approx(max(abs(x0 - c), e_T), rel=1e-9)
    u_end = abs(u_exact(T))
    assert m["max_abs_u"][0] == pytest.approx(max(abs(u_exact(0.0)), u_end), rel=1e-9)
    assert m["t_end"] == T
    assert m["steps"] > 0 and m["nfev"] > m["steps"]


def test_linear_loop_settling_band_options(linear):
    k, x0 = 2.0, 1.5
    h = 1e-3
    for settle_rel, settle_abs, enter in ((0.1, 0.0, math.log(10) / k), (0.02, 0.3, math.log(5) / k), (0.02, 2.0, 0.0)):
        sim = Simulator(
            linear, [[-k]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7], settle_rel=settle_rel, settle_abs=settle_abs
        )
        out = sim.engine.simulate(np.array([x0]), np.array([0.7]), np.array([0.0, 3.0]), rtol=1e-10, atol=1e-12, max_step=h)
        st = out["metrics"][[n for n, _ in _core.metric_columns(1, 1)].index("settling_time")]
        assert enter <= st <= enter + h, (settle_rel, settle_abs, st, enter)


def test_linear_loop_settling_time(linear):
    """2 % band of the initial deviation: entered at ln(50)/k, seen at the next accepted step."""
    k, x0, T = 2.0, 1.5, 3.0
    sim = Simulator(linear, [[-k]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7])
    exact = math.log(50.0) / k
    h = 1e-3
    out = sim.engine.simulate(np.array([x0]), np.array([0.7]), np.array([0.0, T]), rtol=1e-10, atol=1e-12, max_step=h)
    assert out["status"] == "ok"
    cols = dict(_core.metric_columns(1, 1))
    names = [n for n, _ in _core.metric_columns(1, 1)]
    assert cols["settling_time"] == 1
    st = out["metrics"][names.index("settling_time")]
    assert exact <= st <= exact + h, (st, exact)
    # Fixed-step RK4: x_n = x0 R(−k dt)^n exactly, R the method's stability polynomial, so the
    # band is entered at the first n with R^n ≤ 0.02.
    dt = 0.01
    R = 1 - k * dt + (k * dt) ** 2 / 2 - (k * dt) ** 3 / 6 + (k * dt) ** 4 / 24
    n = math.ceil(math.log(0.02) / math.log(R))
    tr = sim.simulate([x0], np.arange(0, 301) * dt, method="rk4", dt=dt)
    assert tr.metrics["settling_time"][0] == pytest.approx(n * dt, rel=1e-12)
    np.testing.assert_allclose(tr.x[:, 0], x0 * R ** np.arange(301), rtol=1e-12)
    assert tr.metrics["steps"] == 300


def test_rk4_is_fourth_order(linear):
    """Global error of fixed-step RK4 on ẋ = −k x falls 16× when dt halves."""
    k, x0, T = 2.0, 1.0, 2.0
    sim = Simulator(linear, [[-k]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7])
    errs = []
    for dt in (0.1, 0.05, 0.025):
        tr = sim.simulate([x0], [0.0, T], method="rk4", dt=dt)
        errs.append(abs(tr.x[-1, 0] - x0 * math.exp(-k * T)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 16.0, rtol=0.1)


def test_rk4_dense_output_is_the_cubic_hermite(linear):
    """Between steps, rk4 reports the cubic Hermite interpolant of (x_n, f_n), (x_{n+1}, f_{n+1})."""
    k, h, th = 2.0, 0.1, 0.37
    sim = Simulator(linear, [[-k]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7])
    grid = sim.simulate([1.0], np.arange(21) * h, method="rk4", dt=h).x[:, 0]
    mid = (np.arange(20) + th) * h
    tr = sim.simulate([1.0], np.concatenate([[0.0], mid, [2.0]]), method="rk4", dt=h)
    y0, y1 = grid[:-1], grid[1:]
    f0, f1 = -k * y0, -k * y1
    hermite = (
        (1 - 3 * th**2 + 2 * th**3) * y0
        + (3 * th**2 - 2 * th**3) * y1
        + h * (th - 2 * th**2 + th**3) * f0
        + h * (th**3 - th**2) * f1
    )
    np.testing.assert_allclose(tr.x[1:-1, 0], hermite, rtol=1e-14)


def test_output_times_do_not_change_the_integration(linear):
    """The step sequence does not depend on t: the same rows and metrics, bit for bit."""
    sim = Simulator(linear, [[-2.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7])
    a = sim.simulate([1.0], [0.0, 0.5, 1.3, 2.0], theta=[1.1])
    b = sim.simulate([1.0], [1.3, 2.0], theta=[1.1])
    assert np.array_equal(_bits(a.x[2:]), _bits(b.x))
    for name in a.metrics:
        assert np.array_equal(_bits(np.atleast_1d(a.metrics[name])), _bits(np.atleast_1d(b.metrics[name]))), name


def test_rows_after_an_early_stop_are_nan(linear):
    sim = Simulator(linear, [[-2.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7], x_max=[1.0])
    t = np.linspace(0, 3, 7)
    tr = sim.simulate([0.5], t, theta=[3.7])  # ẋ = x: leaves x ≤ 1 at ln 2
    assert tr.status == "left_box"
    t_end = tr.metrics["t_end"]
    assert math.log(2) <= t_end < 3.0
    before = t <= t_end
    for arr in (tr.x, tr.y, tr.u, tr.v, tr.z):
        assert np.isfinite(arr[before]).all() and np.isnan(arr[~before]).all()
    np.testing.assert_allclose(tr.x[before, 0], 0.5 * np.exp(t[before]), rtol=1e-5)


def test_stop_at_t0_still_reports_x0(linear):
    sim = Simulator(linear, [[-2.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7], x_max=[1.0])
    tr = sim.simulate([2.0], [0.0, 1.0])
    assert tr.status == "left_box" and tr.metrics["t_end"] == 0.0
    assert tr.x[0, 0] == 2.0


def test_integral_action_removes_the_offset(linear):
    """Set-point 1 with θ − θ_o = 0.5: P control settles at k/(k − 0.5), PI control at 1."""
    k, d, T, x0, theta_o = 2.0, 0.5, 30.0, 0.2, 0.7
    rtol, atol = 1e-10, 1e-12
    t = np.linspace(0, T, 31)
    p_only = Simulator(linear, [[-k]], z_ref=[1.0], y_ref=[1.0], u_ref=[0.0], theta_nominal=[theta_o])
    tr = p_only.simulate([x0], t, theta=[theta_o + d], rtol=rtol, atol=atol)
    x_star = k / (k - d)
    assert abs(tr.metrics["final_dev"][0] - (x_star - 1)) <= _bound(rtol, atol, 1.0)
    Ki = -1.0
    pi = Simulator(linear, [[-k]], z_ref=[1.0], y_ref=[1.0], u_ref=[0.0], theta_nominal=[theta_o], Ki=[[Ki]])
    tr = pi.simulate([x0], t, theta=[theta_o + d], rtol=rtol, atol=atol)
    assert tr.status == "ok"
    # d/dt (x, ξ, 1) = M (x, ξ, 1): ẋ = (d − k) x + k + Ki ξ, ξ̇ = x − 1.
    M = np.array([[d - k, Ki, k], [1.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    exact = np.array([expm(M * ti) @ [x0, 0.0, 1.0] for ti in t])
    assert np.all(np.abs(tr.x[:, 0] - exact[:, 0]) <= _bound(rtol, atol, 1.0))
    assert np.all(np.abs(tr.xi[:, 0] - exact[:, 1]) <= _bound(rtol, atol, 1.0))
    assert abs(tr.metrics["final_dev"][0] - abs(exact[-1, 0] - 1.0)) <= _bound(rtol, atol, 1.0)
    assert tr.metrics["final_dev"][0] < 1e-6
    # ξ settles where the integral term cancels the mismatch: Ki ξ* = −d.
    assert tr.xi[-1, 0] == pytest.approx(-d / Ki, abs=1e-6)


def test_input_limits_known_answer():
    """ẋ = u, u = clip(−x, −2, 2), x0 = 10: x = 10 − 2t until t = 4, then 2 e^{−(t−4)}."""
    cl = _linear(0.0)
    sim = Simulator(cl, [[-1.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.0], u_min=[-2.0], u_max=[2.0])
    rtol, atol = 1e-10, 1e-12
    t = np.linspace(0, 8, 81)
    tr = sim.simulate([10.0], t, rtol=rtol, atol=atol)
    assert tr.status == "ok"
    exact = np.where(t <= 4, 10 - 2 * t, 2 * np.exp(-(t - 4)))
    assert np.all(np.abs(tr.x[:, 0] - exact) <= _bound(rtol, atol, 10.0))
    assert np.all(np.abs(tr.u[:, 0] - np.where(t <= 4, -2.0, -exact)) <= _bound(rtol, atol, 10.0))
    assert np.all(tr.u >= -2.0) and np.all(tr.u <= 2.0)
    np.testing.assert_allclose(tr.v[:, 0], -tr.x[:, 0], rtol=1e-15)  # v is before the limits
    assert tr.metrics["max_abs_u"][0] == 2.0


def test_cstr_input_limits_hold(compiled):
    u_min, u_max = np.array([0.0, -1500.0]), np.array([0.4, 1500.0])
    sim = cstr.simulator(cstr.K_ROBUST, compiled, u_min=u_min, u_max=u_max)
    tr = sim.simulate(cstr.X0_FIG3, np.linspace(0, 10, 501), theta=[2.2e6], rtol=1e-8, atol=1e-10)
    assert tr.status == "ok"
    assert np.all(tr.u >= u_min) and np.all(tr.u <= u_max)
    # The limits are active (the unconstrained Q reaches ≈ 4900 kJ/min).
    assert np.any(tr.u[:, 1] == u_max[1]) or np.any(tr.u[:, 1] == u_min[1])
    assert np.all(tr.metrics["max_abs_u"] <= np.maximum(np.abs(u_min), np.abs(u_max)))


# --- sweeps -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cstr_samples():
    rng = np.random.default_rng(2024)
    return rng.uniform(*cstr.A2_RANGE, size=(301, 1))


def _assert_same(a, b):
    sa, ma = a
    sb, mb = b
    np.testing.assert_array_equal(sa, sb)
    assert ma.shape == mb.shape
    assert np.array_equal(_bits(ma), _bits(mb)), "metrics differ bitwise"


def test_sweep_is_deterministic_across_threads_and_shards(compiled, cstr_samples):
    sim = cstr.simulator(cstr.K_CONVENTIONAL, compiled)
    eng = sim.engine
    th = cstr_samples
    x0 = np.ascontiguousarray(cstr.X0_FIG3)
    one = eng.sweep(th, x0, 10.0, threads=1)
    two = eng.sweep(th, x0, 10.0, threads=2)
    _assert_same(one, two)
    assert _core.CHUNK % _core.LANES == 0
    L, C = _core.LANES, _core.CHUNK
    cuts = [0, L + 3, C + L + 5, 3 * C - 1, th.shape[0]]  # none aligned to CHUNK or LANES
    assert all(c % L for c in cuts[1:-1]) and cuts[-2] < cuts[-1]
    parts = [eng.sweep(np.ascontiguousarray(th[a:b]), x0, 10.0, threads=2) for a, b in zip(cuts, cuts[1:])]
    _assert_same(one, (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])))
    assert np.all(one[0] == STATUS["ok"])


def test_sweep_equals_simulate_bitwise(compiled, cstr_samples):
    """Bitwise: a trajectory's arithmetic does not depend on its lane or batch (integrate.rs),
    so the one-lane simulate() and the 8-lane sweep perform the same operations."""
    for K in (cstr.K_ROBUST, cstr.K_CONVENTIONAL):
        sim = cstr.simulator(K, compiled)
        th = cstr_samples[:11]
        res = sim.sweep(th, cstr.X0_FIG3, 10.0, threads=1)
        for i in range(th.shape[0]):
            tr = sim.simulate(cstr.X0_FIG3, [0.0, 10.0], theta=th[i])
            assert STATUS[tr.status] == res.status[i]
            for name, value in tr.metrics.items():
                assert np.array_equal(_bits(np.atleast_1d(value)), _bits(np.atleast_1d(res.metrics[name][i]))), name


def test_sweep_x0_per_sample(compiled, cstr_samples):
    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    th = cstr_samples[:20]
    shared = sim.sweep(th, cstr.X0_FIG3, 10.0)
    tiled = sim.sweep(th, np.tile(cstr.X0_FIG3, (20, 1)), 10.0)
    _assert_same((shared.status, np.column_stack(list(shared.metrics.values()))), (tiled.status, np.column_stack(list(tiled.metrics.values()))))
    rng = np.random.default_rng(5)
    x0s = cstr.X0_FIG3 + rng.uniform(-0.05, 0.05, (20, 3)) * [1, 1, 100]
    per = sim.sweep(th, x0s, 10.0)
    for i in (0, 7, 8, 19):
        single = sim.sweep(th[i : i + 1], x0s[i], 10.0)
        for name in per.metrics:
            assert np.array_equal(_bits(per.metrics[name][i]), _bits(single.metrics[name][0])), name
    # Different starts give different results (x0 really is per sample).
    assert len(set(per.metrics["ise"][:, 1].tolist())) == 20


def test_sweep_edge_shapes(linear):
    sim = Simulator(linear, [[-2.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.7])
    empty = sim.sweep(np.zeros((0, 1)), [1.0], 1.0)
    assert empty.n == 0 and empty.status.shape == (0,) and empty.metrics["ise"].shape == (0, 1)
    assert empty.status_counts() == {}
    # With one parameter, θ may be given as a flat (N,) vector.
    th = np.linspace(0.0, 1.5, 13)
    flat = sim.sweep(th, [1.0], 1.0)
    col = sim.sweep(th.reshape(-1, 1), [1.0], 1.0)
    assert np.array_equal(_bits(flat.metrics["ise"]), _bits(col.metrics["ise"]))
    ctl = _core.Control()
    sim.sweep(th, [1.0], 1.0, control=ctl)
    assert ctl.done == 13 and not ctl.cancelled


def test_closed_loop_tape_pickles_and_reproduces(compiled, cstr_samples):
    import pickle

    again = pickle.loads(pickle.dumps(compiled))
    assert again == compiled
    a = cstr.simulator(cstr.K_ROBUST, compiled).sweep(cstr_samples[:9], cstr.X0_FIG3, 10.0)
    b = cstr.simulator(cstr.K_ROBUST, again).sweep(cstr_samples[:9], cstr.X0_FIG3, 10.0)
    np.testing.assert_array_equal(a.status, b.status)
    for name in a.metrics:
        assert np.array_equal(_bits(a.metrics[name]), _bits(b.metrics[name])), name


def test_concurrent_sweeps_on_one_simulator(compiled, cstr_samples):
    """The GIL is released and the engine is shared: two sweeps at once give the serial result."""
    import threading

    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    th = cstr_samples[:64]
    serial = sim.sweep(th, cstr.X0_FIG3, 10.0, threads=1)
    out: dict = {}

    def run(i):
        out[i] = sim.sweep(th, cstr.X0_FIG3, 10.0, threads=1)

    workers = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=60)
    for i in range(2):
        np.testing.assert_array_equal(out[i].status, serial.status)
        for name in serial.metrics:
            assert np.array_equal(_bits(out[i].metrics[name]), _bits(serial.metrics[name])), name


def test_sweep_result_helpers(compiled, cstr_samples):
    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    res = sim.sweep(cstr_samples[:10], cstr.X0_FIG3, 10.0, max_steps=5)
    assert res.n == 10
    assert res.status_counts() == {"step_limit": 10}
    assert res.fraction_ok() == 0.0
    widths = dict(_core.metric_columns(3, 2))
    for name, width in widths.items():
        assert res.metrics[name].shape == ((10,) if name in {"effort", "t_end", "steps", "rejected", "nfev"} else (10, width))


# --- statuses -----------------------------------------------------------------------------


def test_max_steps_gives_step_limit(compiled, cstr_samples):
    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    for max_steps in (1, 5):
        res = sim.sweep(cstr_samples[:9], cstr.X0_FIG3, 10.0, max_steps=max_steps)
        assert np.all(res.status == STATUS["step_limit"])
        np.testing.assert_array_equal(res.metrics["steps"] + res.metrics["rejected"], max_steps)
        assert np.all(res.metrics["t_end"] < 10.0)
    tr = sim.simulate(cstr.X0_FIG3, [0.0, 10.0], max_steps=3)
    assert tr.status == "step_limit"
    assert np.isnan(tr.x[-1]).all()  # never reached t = 10


def test_unstable_samples_diverge_and_the_rest_goes_on():
    """ẋ = (θ − 1) x: samples with θ > 1 grow and leave the box |x| ≤ 100 at ln(100)/(θ − 1)."""
    cl = _linear(0.0)
    sim = Simulator(cl, [[-1.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.0], x_min=[-100.0], x_max=[100.0])
    theta = np.array([[0.0], [3.0], [0.5], [2.0], [-1.0], [1.5]] * 3)
    x0 = np.array([[1.0], [1.0], [-1.0], [-1.0], [2.0], [2.0]] * 3)
    h = 0.01
    status, metrics = sim.engine.sweep(theta, x0, 10.0, max_step=h, rtol=1e-10, atol=1e-12)
    names = [n for n, _ in _core.metric_columns(1, 1)]
    t_end = metrics[:, names.index("t_end")]
    ise = metrics[:, names.index("ise")]
    lam = theta[:, 0] - 1.0
    unstable = lam > 0
    assert np.all(status[unstable] == STATUS["left_box"])
    assert np.all(status[~unstable] == STATUS["ok"])
    t_exit = np.log(100.0 / np.abs(x0[unstable, 0])) / lam[unstable]
    assert np.all(t_end[unstable] >= t_exit) and np.all(t_end[unstable] <= t_exit + h), (t_end[unstable], t_exit)
    assert np.all(t_end[~unstable] == 10.0)
    # The stable samples' metrics are right in spite of their diverging neighbours.
    l = lam[~unstable]
    ise_exact = x0[~unstable, 0] ** 2 / (-2 * l) * (1 - np.exp(2 * l * 10.0))
    assert np.all(np.abs(ise[~unstable] - ise_exact) <= _bound(1e-10, 1e-12, ise_exact))


def test_overflow_diverges():
    """Without a box, ẋ = 100 x overflows: the ISE integrand x² passes DBL_MAX at ln(√DBL_MAX)/100."""
    cl = _linear(0.0)
    sim = Simulator(cl, [[-1.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.0])
    h = 0.01
    status, metrics = sim.engine.sweep(np.array([[101.0], [0.0]]), np.array([1.0]), 20.0, max_step=h)
    names = [n for n, _ in _core.metric_columns(1, 1)]
    assert status.tolist() == [STATUS["diverged"], STATUS["ok"]]
    t_star = math.log(math.sqrt(np.finfo(float).max)) / 100.0
    assert abs(metrics[0, names.index("t_end")] - t_star) <= h


def test_cstr_unstable_gain_leaves_the_box(compiled, cstr_samples):
    sim = cstr.simulator(5.0 * np.eye(2), compiled, x_min=[0.0, 0.0, 250.0], x_max=[2.0, 2.0, 500.0])
    res = sim.sweep(cstr_samples[:12], cstr.X0_FIG3, 10.0)
    assert np.all(res.status == STATUS["left_box"])
    assert np.all(res.metrics["t_end"] < 10.0)
    # The robust gain with the same box stays inside it.
    ok = cstr.simulator(cstr.K_ROBUST, compiled, x_min=[0.0, 0.0, 250.0], x_max=[2.0, 2.0, 500.0])
    assert np.all(ok.sweep(cstr_samples[:12], cstr.X0_FIG3, 10.0).status == STATUS["ok"])


@pytest.fixture(scope="module")
def singular():
    """ẋ = 1 with a controller built on β_o = x (so β_o is singular where x = 0)."""
    s = sp.Symbol("s")
    cl = compile_closed_loop(states=[s], parameters=[], constants={}, f=[1], g=[[0]], h=[s], alpha=[0], beta=[[s]], z=[s])
    return Simulator(cl, [[-1.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0])


def test_singular_beta_at_the_start(singular):
    tr = singular.simulate([0.0], [0.0, 1.0])
    assert tr.status == "singular_beta"
    assert tr.metrics["t_end"] == 0.0
    res = singular.sweep(np.zeros((5, 0)), np.array([[0.0], [1.0], [0.0], [-2.0], [3.0]]), 1.0)
    assert res.status.tolist() == [STATUS["singular_beta"], 0, STATUS["singular_beta"], 0, 0]


def test_singular_beta_when_x_crosses_zero(singular):
    # RK4, dt = 0.25 from x0 = −1: x = −1 + t hits 0 exactly at the end of the step from 0.75.
    res = singular.sweep(np.zeros((3, 0)), np.array([[0.0], [-1.0], [1.0]]), 2.0, method="rk4", dt=0.25)
    assert res.status.tolist() == [STATUS["singular_beta"], STATUS["singular_beta"], STATUS["ok"]]
    np.testing.assert_array_equal(res.metrics["t_end"], [0.0, 0.75, 2.0])


# --- cancellation -------------------------------------------------------------------------


def test_cancel_before_the_sweep(singular):
    ctl = _core.Control()
    ctl.cancel()
    assert ctl.cancelled
    res = singular.sweep(np.zeros((100, 0)), np.array([1.0]), 1.0, control=ctl)
    assert res.status_counts() == {"cancelled": 100}
    assert ctl.done == 100


def test_cancelled_samples_have_nan_metrics(singular):
    ctl = _core.Control()
    ctl.cancel()
    status, metrics = singular.engine.sweep(np.zeros((100, 0)), np.array([1.0]), 1.0, control=ctl)
    assert np.all(status == STATUS["cancelled"])
    assert np.isnan(metrics).all(), np.flatnonzero(~np.isnan(metrics).all(axis=1))


def test_cancel_while_sweeping(compiled):
    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    N = 100_000
    th = np.random.default_rng(8).uniform(*cstr.A2_RANGE, size=(N, 1))
    thread, box, ctl = sim.sweep_in_thread(th, cstr.X0_FIG3, 10.0, threads=1)
    deadline = time.monotonic() + 60.0
    while ctl.done == 0 and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(1e-4)
    ctl.cancel()
    thread.join(timeout=60.0)
    assert not thread.is_alive()
    assert "error" not in box, box.get("error")
    res = box["result"]
    assert ctl.done == N
    counts = res.status_counts()
    assert counts.get("cancelled", 0) > 0, counts
    assert set(counts) <= {"ok", "cancelled"}
    finished = np.flatnonzero(res.status == STATUS["ok"])
    assert finished.size > 0
    # Finished samples carry exactly the metrics of an uncancelled run of the same samples.
    again = sim.sweep(th[finished], cstr.X0_FIG3, 10.0, threads=1)
    assert np.all(again.status == STATUS["ok"])
    for name in res.metrics:
        assert np.array_equal(_bits(res.metrics[name][finished]), _bits(again.metrics[name])), name


KEYBOARD_INTERRUPT = """
import signal as _signal
_signal.signal(_signal.SIGINT, _signal.default_int_handler)  # even if the runner ignores SIGINT
import os, signal, sys, threading, time
import numpy as np
from robustiol import _core
from robustiol.examples import cstr

sim = cstr.simulator(cstr.K_ROBUST)
ctl = _core.Control()
N = 1_000_000  # far longer than it takes to interrupt

def interrupt():
    while ctl.done == 0:
        time.sleep(1e-3)
    os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=interrupt, daemon=True).start()
try:
    sim.sweep(np.full((N, 1), cstr.A2_NOMINAL), cstr.X0_FIG3, 10.0, threads=1, control=ctl)
except KeyboardInterrupt:
    print("interrupted", ctl.cancelled, ctl.done == N)  # cancelled by the binding; skipped samples count as done
    sys.exit(0)
print("not interrupted")
sys.exit(1)
"""


def test_ctrl_c_cancels_a_sweep():
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", KEYBOARD_INTERRUPT], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.split() == ["interrupted", "True", "True"]


def test_an_interrupted_sweep_hands_back_the_finished_samples(compiled):
    """A KeyboardInterrupt from the progress callback (as from Ctrl-C) stops the sweep; the
    Interrupted exception carries the samples that finished, bit for bit those of a full run."""
    from robustiol.errors import Interrupted

    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    N = 200_000
    th = np.random.default_rng(9).uniform(*cstr.A2_RANGE, size=(N, 1))
    seen = []

    def progress(done):
        seen.append(done)
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(Interrupted) as info:
        sim.sweep(th, cstr.X0_FIG3, 10.0, threads=1, progress=progress)
    res = info.value.result
    assert isinstance(info.value, KeyboardInterrupt) and isinstance(info.value.__cause__, KeyboardInterrupt)
    assert res.n == N and seen[-1] > 0
    finished = np.flatnonzero(res.status == STATUS["ok"])
    counts = res.status_counts()
    assert set(counts) == {"ok", "cancelled"} and 0 < finished.size < N, counts
    assert np.isnan(res.metrics["ise"][res.status == STATUS["cancelled"]]).all()
    again = sim.sweep(th[finished], cstr.X0_FIG3, 10.0, threads=1)
    for name in res.metrics:
        assert np.array_equal(_bits(res.metrics[name][finished]), _bits(again.metrics[name])), name


def test_progress_is_reported_and_its_errors_stop_the_sweep(compiled):
    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    th = np.random.default_rng(10).uniform(*cstr.A2_RANGE, size=(100_000, 1))
    seen = []
    done = sim.sweep(th[:20_000], cstr.X0_FIG3, 10.0, threads=1, progress=seen.append)
    assert done.fraction_ok() == 1.0 and seen == sorted(seen) and all(0 <= d <= 20_000 for d in seen)

    def broken(d):
        raise ValueError("the progress bar broke")

    t0 = time.monotonic()
    with pytest.raises(ValueError, match="progress bar broke"):
        sim.sweep(th, cstr.X0_FIG3, 10.0, threads=1, progress=broken)
    assert time.monotonic() - t0 < 5.0  # cancelled at the first report, not run to the end (≈ 1 s)
    from robustiol.errors import InvalidInput

    with pytest.raises(InvalidInput, match="progress must be callable"):
        sim.sweep(th[:10], cstr.X0_FIG3, 10.0, progress=42)


# --- statuses say how the integration ended; the newer running metrics ----------------------


def test_a_fixed_step_blow_up_is_diverged_not_ok(compiled):
    """RK4 with a 10-minute step blows the CSTR up: the state at t_final is finite but its
    derivative is not (once, "ok" with NaN outputs); now it is diverged."""
    sim = cstr.simulator(cstr.K_ROBUST, compiled)
    tr = sim.simulate(cstr.X0_FIG3, np.linspace(0, 10, 11), method="rk4", dt=100.0)
    assert tr.status == "diverged"
    res = sim.sweep(np.full((3, 1), cstr.A2_NOMINAL), cstr.X0_FIG3, 10.0, method="rk4", dt=100.0)
    assert res.status_counts() == {"diverged": 3}


def test_a_non_finite_input_is_diverged_not_singular_beta():
    """α_o = exp(x) overflows at x = 800 while β_o = 1 is regular: a blow-up, not a singular β."""
    s = sp.Symbol("s")
    cl = compile_closed_loop(states=[s], parameters=[], constants={}, f=[sp.exp(s)], g=[[1]], h=[s],
                             alpha=[sp.exp(s)], beta=[[1]], z=[s])
    sim = Simulator(cl, [[-1.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0])
    assert sim.simulate([800.0], [0.0, 1.0]).status == "diverged"
    assert sim.simulate([1.0], [0.0, 1.0]).status == "ok"
    zero = compile_closed_loop(states=[s], parameters=[], constants={}, f=[0], g=[[s]], h=[s], alpha=[0],
                               beta=[[s]], z=[s])
    assert Simulator(zero, [[-1.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0]).simulate([0.0], [0.0, 1.0]).status == "singular_beta"


def test_overshoot_and_state_extremes_known_answer():
    """x1'' + 2ζω x1' + ω² x1 = 0 from (1, 0): x1 overshoots 0 by exp(−ζπ/√(1−ζ²)) (seen at
    accepted points: max_step 1e-3 puts one within ½ ω² h² of the peak)."""
    x1, x2 = sp.symbols("x1 x2")
    cl = compile_closed_loop(states=[x1, x2], parameters=[], constants={}, f=[x2, 0], g=[[0], [1]], h=[x1],
                             alpha=[0], beta=[[1]], z=[x1, x2])
    zeta, w = 0.3, 2.0
    sim = Simulator(cl, [[-w * w, -2 * zeta * w]], z_ref=[0.0, 0.0], y_ref=[0.0], u_ref=[0.0])
    out = sim.engine.simulate(np.array([1.0, 0.0]), np.zeros(0), np.array([0.0, 20.0]), rtol=1e-12, atol=1e-14, max_step=1e-3)
    cols = _core.metric_columns(2, 1)
    m = dict(zip([n for n, _ in cols], np.split(out["metrics"], np.cumsum([c for _, c in cols])[:-1])))
    overshoot = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert abs(m["overshoot"][0] - overshoot) <= 0.5 * w**2 * overshoot * 1e-6 + 1e-10
    # x1 ranges from its start, 1, down to minus the overshoot; x2 (the velocity) goes both ways.
    assert abs(m["min_x"][0] + overshoot) <= 1e-6 and m["max_x"][0] == 1.0
    assert m["min_x"][1] < 0.0 < m["max_x"][1]
    np.testing.assert_array_equal(m["final_x"], out["x"][-1])  # the state at t_final
    # Starting at the set-point, there is nothing to overshoot.
    still = sim.simulate([0.0, 0.0], [0.0, 1.0])
    assert still.metrics["overshoot"][0] == 0.0
