"""Sampled-data control: the controller every T_s with a zero-order hold (optionally one sample
of computation delay), the plant integrated continuously — against an independent SciPy hybrid
loop, and converging to the continuous loop as T_s → 0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import cstr_reference as ref
from robustiol import ClosedLoop
from robustiol.errors import InvalidInput
from robustiol.examples import cstr


@pytest.fixture(scope="module")
def loop():
    M = cstr.model()
    C_A, C_B, T = M.states
    op = M.steady_state(outputs={T: 378.73}, inputs={"F_V": 0.1})
    return M, op, M.io_linearize(op)


def hybrid(x0, t_eval, K, A2, z_ref, Ts, delay=False, u_limits=None):
    """The hybrid loop written out: u_k = β_o(x_k)⁻¹(K(z_k − z_ref) − α_o(x_k)) at t_k = k·T_s,
    held on [t_k, t_(k+1)) (with a delay: u_(k−1), u_(−1) = u_0), the plant under solve_ivp on
    each interval from the end of the last."""
    t_final = t_eval[-1]
    n_int = int(np.ceil(t_final / Ts - 1e-12))
    x = np.array(x0, dtype=float)
    out = np.full((len(t_eval), 3), np.nan)
    us = np.full((len(t_eval), 2), np.nan)
    prev = None
    for k in range(n_int):
        a, b = k * Ts, min((k + 1) * Ts, t_final)
        fo, go = ref.f(x, ref.A2_NOMINAL), ref.g(x)
        u_new = np.linalg.solve(go[1:], K @ (x[1:] - z_ref) - fo[1:])
        if u_limits is not None:
            u_new = np.clip(u_new, *u_limits)
        u = prev if (delay and prev is not None) else u_new
        prev = u_new
        inside = (t_eval >= a) & ((t_eval < b) | ((t_eval == b) & (b == t_final)))
        sol = solve_ivp(lambda _t, s: ref.f(s, A2) + ref.g(s) @ u, (a, b), x, t_eval=t_eval[inside],
                        rtol=1e-12, atol=1e-13, method="DOP853")
        out[inside] = sol.y.T
        us[inside] = u
        x = solve_ivp(lambda _t, s: ref.f(s, A2) + ref.g(s) @ u, (a, b), x, rtol=1e-12, atol=1e-13,
                      method="DOP853").y[:, -1]
    return out, us


@pytest.mark.parametrize("delay", [False, True])
def test_the_sampled_loop_is_the_scipy_hybrid_loop(loop, delay):
    M, op, lin = loop
    Ts = 0.05  # min: 20 samples per minute, the robust loop's poles at ≈ −11 1/min
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=Ts, delay=delay)
    t = np.linspace(0.0, 3.0, 61)  # output times at the sampling instants and between them
    t = np.union1d(t, t[:-1] + 0.013)
    tr = cl.simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5}, rtol=1e-11, atol=1e-13)
    assert tr.status == "ok"
    want, u_want = hybrid(cstr.X0_FIG3, t, cstr.K_ROBUST, 1.8e5, lin.z_at(op.x), Ts, delay)
    np.testing.assert_allclose(tr.x, want, rtol=1e-6, atol=1e-9)
    # The trajectory reports the held input (the jump at t_k belongs to the interval it starts).
    np.testing.assert_allclose(tr.u[1:], u_want[1:], rtol=1e-6, atol=1e-6)


def test_the_sampled_loop_tends_to_the_continuous_one(loop):
    M, op, lin = loop
    t = np.linspace(0.0, 5.0, 51)
    cont = ClosedLoop(lin, op, cstr.K_ROBUST).simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5}, rtol=1e-11, atol=1e-13)
    errs = []
    for Ts in (0.1, 0.01, 0.001):
        tr = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=Ts).simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5},
                                                                          rtol=1e-11, atol=1e-13)
        errs.append(float(np.max(np.abs(tr.x - cont.x) / np.maximum(np.abs(cont.x), 1e-3))))
    # First order in T_s (a zero-order hold): each tenfold smaller T_s, ≈ tenfold closer.
    assert errs[0] > errs[1] > errs[2] and 5 < errs[0] / errs[1] < 40 and 5 < errs[1] / errs[2] < 40, errs


def test_sampled_sweeps_are_deterministic_and_validated(loop):
    M, op, lin = loop
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05)
    a2 = np.linspace(*cstr.A2_RANGE, 37).reshape(-1, 1)
    one = cl.sweep(a2, cstr.X0_FIG3, 5.0, threads=1)
    two = cl.sweep(a2, cstr.X0_FIG3, 5.0, threads=2)
    for k in one.metrics:
        np.testing.assert_array_equal(one.metrics[k], two.metrics[k])
    single = cl.simulate(cstr.X0_FIG3, np.array([0.0, 5.0]), theta={"A2": float(a2[5, 0])})
    assert single.metrics["ise"] == pytest.approx(one.metrics["ise"][5], rel=0, abs=0)
    with pytest.raises(InvalidInput, match="sample_time"):
        ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=-1.0)
    with pytest.raises(InvalidInput, match="delay=True needs a sample_time"):
        ClosedLoop(lin, op, cstr.K_ROBUST, delay=True)


def test_a_discrete_integrator_is_the_digital_controller_written_out(loop):
    """sample_time with discrete_integral=True: ξ_(k+1) = ξ_k + T_s e_k at each instant, held in
    between, u_k from (x_k, ξ_k) — the same loop written with SciPy (solve_ivp interval by
    interval, ξ updated by hand) agrees to 1e-6, and the loop is still offset-free under
    mismatch; without it (an analog integrator) the trajectories differ."""
    M, op, lin = loop
    K, Ki, Ts = cstr.K_ROBUST * 0.3, -1.0 * np.eye(2), 0.05
    cl = ClosedLoop(lin, op, K, integral=Ki, sample_time=Ts, discrete_integral=True)
    t = np.linspace(0.0, 4.0, 81)
    A2 = 1.8e5
    tr = cl.simulate(cstr.X0_FIG3, t, theta={"A2": A2}, rtol=1e-11, atol=1e-13)
    assert tr.status == "ok"
    z_ref, y_s = lin.z_at(op.x), op.y
    x, xi = np.array(cstr.X0_FIG3, dtype=float), np.zeros(2)
    want, want_xi = np.full((t.size, 3), np.nan), np.full((t.size, 2), np.nan)
    n_int = int(round(t[-1] / Ts))
    for k in range(n_int):
        a, b = k * Ts, (k + 1) * Ts
        fo, go = ref.f(x, ref.A2_NOMINAL), ref.g(x)
        u = np.linalg.solve(go[1:], K @ (x[1:] - z_ref) + Ki @ xi - fo[1:])
        e = x[1:] - y_s
        inside = (t >= a - 1e-12) & ((t < b - 1e-12) | ((k == n_int - 1) & (t <= b + 1e-12)))
        rhs = lambda _t, s: ref.f(s, A2) + ref.g(s) @ u  # noqa: E731
        sol = solve_ivp(rhs, (a, b), x, t_eval=t[inside], rtol=1e-12, atol=1e-13, method="DOP853")
        want[inside], want_xi[inside] = sol.y.T, xi
        x = solve_ivp(rhs, (a, b), x, rtol=1e-12, atol=1e-13, method="DOP853").y[:, -1]
        xi = xi + Ts * e
    np.testing.assert_allclose(tr.x, want, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(tr.xi, want_xi, rtol=1e-6, atol=1e-9)  # t_final ends the run before its update
    analog = ClosedLoop(lin, op, K, integral=Ki, sample_time=Ts).simulate(cstr.X0_FIG3, t, theta={"A2": A2}, rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(analog.x - tr.x)) > 1e-6
    long = cl.simulate(cstr.X0_FIG3, np.linspace(0.0, 40.0, 5), theta={"A2": A2}, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(long.y[-1], op.y, atol=1e-6)
    with pytest.raises(InvalidInput, match="needs a sample_time and integral action"):
        ClosedLoop(lin, op, K, integral=Ki, discrete_integral=True)
