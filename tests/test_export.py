"""The controller exported as C99 (``robustiol.export.export_c``), compiled by the system C
compiler and compared with the engine's control law on random states."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from robustiol import ClosedLoop, chain_gains
from robustiol.errors import InvalidInput
from robustiol.examples import cstr
from robustiol.examples import two_link_arm as arm
from robustiol.export import export_c

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")
N_STATES = 10_000


def _build(loop, tmp_path, name="ctl"):
    h, c = export_c(loop, tmp_path, name)
    lib = tmp_path / f"lib{name}.so"
    # -ffp-contract=off: no fused multiply-add, as in the engine.
    subprocess.run([CC, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-pedantic", "-shared",
                    "-fPIC", str(c), "-o", str(lib), "-lm"], check=True, capture_output=True, text=True)
    so = ctypes.CDLL(str(lib))
    fn = getattr(so, name)
    P = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [P, P, P, P]
    fn.restype = ctypes.c_int
    return so, fn, h.read_text()


def _engine_u(sim, X):
    """The engine's u at each state: the first sample of a trajectory started there."""
    t = np.array([0.0, 1e-9])
    return np.array([sim.simulate(x, t, theta=sim.theta_nominal).u[0] for x in X])


def _c_u(fn, X, z_ref, m, xi=None):
    """The exported controller's u at each state (and its z_ref, and ξ or NULL)."""
    zc = (ctypes.c_double * len(z_ref))(*z_ref)
    xi_c = None if xi is None else (ctypes.c_double * m)(*xi)
    u = (ctypes.c_double * m)()
    out = np.empty((len(X), m))
    for k, x in enumerate(X):
        assert fn((ctypes.c_double * len(x))(*x), zc, xi_c, u) == 0
        out[k] = u[:]
    return out


def _check(loop, X, tmp_path, name, xi=None, rtol=1e-12):
    """Builds the export, checks its z_ref and its u against the engine's; returns the largest
    relative difference, u and the header."""
    sim = loop.simulator
    so, fn, header = _build(loop, tmp_path, name)
    c = sim.compiled
    z_ref = list((ctypes.c_double * c.r).in_dll(so, f"{name.upper()}_Z_REF"))
    np.testing.assert_array_equal(z_ref, sim.z_ref)
    got = _c_u(fn, X, z_ref, c.m, xi)
    want = _engine_u(sim, X)
    err = float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-300)))
    assert err <= rtol, err
    return err, got, header


def test_cstr_controller_matches_the_engine(tmp_path):
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    loop = ClosedLoop(M.io_linearize(op), op, cstr.K_ROBUST)
    rng = np.random.default_rng(0)
    X = op.x * rng.uniform(0.7, 1.3, size=(N_STATES, 3))
    err, _, header = _check(loop, X, tmp_path, "cstr_ctl")
    print(f"CSTR: {N_STATES} states, max relative difference {err:.2e}")
    assert "int cstr_ctl(const double x[3], const double z_ref[2], const double xi[2], double u[2]);" in header
    assert "C_A, C_B, T" in header


def test_arm_controller_with_limits_matches_the_engine(tmp_path):
    A = arm.model()
    op = A.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    lin = A.io_linearize(op)
    loop = ClosedLoop(lin, op, chain_gains(lin.relative_degrees, -4.0), u_limits={"tau1": (-40.0, 40.0), "tau2": (-15.0, 15.0)})
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-np.pi, np.pi, (N_STATES, 2)), rng.uniform(-3.0, 3.0, (N_STATES, 2))])
    err, U, _ = _check(loop, X, tmp_path, "arm_ctl")
    print(f"arm: {N_STATES} states, max relative difference {err:.2e}")
    # The limits were reached on some states, and held.
    assert np.any(np.abs(U[:, 0]) == 40.0) and np.all(np.abs(U[:, 0]) <= 40.0) and np.all(np.abs(U[:, 1]) <= 15.0)


def test_refuses_what_it_does_not_export(tmp_path):
    with pytest.raises(InvalidInput, match="ClosedLoop or a Simulator"):
        export_c("loop", tmp_path)
    sim = cstr.simulator(cstr.K_ROBUST)
    with pytest.raises(InvalidInput, match="C identifier"):
        export_c(sim, tmp_path, "not-a-name")


def test_cstr_controller_with_integral_action(tmp_path):
    """ξ = 0 against the engine's first sample; the K_i ξ term against β_o(x)⁻¹ K_i ξ with β_o
    from the engine's evaluation of the tape."""
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    Ki = np.array([[-0.4, 0.0], [0.0, -0.3]])
    loop = ClosedLoop(M.io_linearize(op), op, cstr.K_ROBUST, integral=Ki)
    sim = loop.simulator
    assert sim.K_aw is None
    rng = np.random.default_rng(2)
    X = op.x * rng.uniform(0.8, 1.2, size=(2000, 3))
    _, U0, header = _check(loop, X, tmp_path, "pi_ctl", xi=np.zeros(2))
    assert "PI_CTL_Y_REF" in header and "#define PI_CTL_INTEGRAL 1" in header
    xi = np.array([0.02, -0.5])
    so, fn, _ = _build(loop, tmp_path, "pi_ctl")
    U1 = _c_u(fn, X, list(sim.z_ref), 2, xi)
    c = sim.compiled
    n, m = c.n, c.m
    inputs = np.column_stack([X, np.tile(sim.theta_nominal, (len(X), 1)), np.tile(sim.constants, (len(X), 1))])
    out = c.tape.evaluate(inputs)
    beta = out[:, n + n * m + 2 * m: n + n * m + 2 * m + m * m].reshape(-1, m, m)
    want = np.linalg.solve(beta, np.tile(sim.Ki @ xi, (len(X), 1))[..., None])[..., 0]
    np.testing.assert_allclose(U1 - U0, want, rtol=1e-9, atol=1e-12 * np.abs(U0).max())


def _build_rate(so, name):
    fn = getattr(so, f"{name}_xi_rate")
    P = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [P, P, P, P, P]
    fn.restype = ctypes.c_int
    return fn


def _arr(v):
    v = np.ascontiguousarray(v, dtype=float)
    return (ctypes.c_double * v.size)(*v.ravel())


def test_anti_windup_loop_exports_its_integrators_rate(tmp_path):
    """An offset-free arm loop with torque limits (so back-calculation anti-windup, K_aw =
    ω K_i⁻¹ β_o(x_s)): the exported u equals the engine's on random states; the exported
    rate equals h(x) − y_ref + K_aw (u − û), with û the export of the same loop without limits
    and h from the engine's tape; and the plant under solve_ivp, driven by the C controller and
    integrating ξ with the C rate, follows the engine's trajectory of a start that saturates."""
    from scipy.integrate import solve_ivp

    A = arm.model()
    op = A.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    lin = A.io_linearize(op)
    K, Ki = chain_gains(lin.relative_degrees, -4.0), np.diag([-6.0, -6.0])
    limits = {"tau1": (-25.0, 25.0), "tau2": (-8.0, 8.0)}
    loop = ClosedLoop(lin, op, K, integral=Ki, u_limits=limits)
    free = ClosedLoop(lin, op, K, integral=Ki)
    sim = loop.simulator
    assert sim.K_aw is not None and free.simulator.K_aw is None
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.uniform(-np.pi, np.pi, (2000, 2)), rng.uniform(-3.0, 3.0, (2000, 2))])
    _, U, header = _check(loop, X, tmp_path, "aw_ctl", xi=np.zeros(2))
    assert "#define AW_CTL_ANTI_WINDUP 1" in header and "int aw_ctl_xi_rate(" in header
    so, _, _ = _build(loop, tmp_path, "aw_ctl")
    rate = _build_rate(so, "aw_ctl")
    _, fn_free, _ = _build(free, tmp_path, "free_ctl")
    c = sim.compiled
    n, m = c.n, c.m
    out = c.tape.evaluate(np.column_stack([X, np.tile(sim.theta_nominal, (len(X), 1)), np.tile(sim.constants, (len(X), 1))]))
    h = out[:, n + n * m: n + n * m + m]
    xi = np.array([0.3, -0.2])
    y_ref = np.array(sim.y_ref) + 0.05
    U_xi = _c_u(_build(loop, tmp_path, "aw_ctl")[1], X, list(sim.z_ref), m, xi)
    U_hat = _c_u(fn_free, X, list(sim.z_ref), m, xi)
    got = np.empty((len(X), m))
    buf = (ctypes.c_double * m)()
    for k, x in enumerate(X):
        assert rate(_arr(x), _arr(sim.z_ref), _arr(xi), _arr(y_ref), buf) == 0
        got[k] = buf[:]
    want = h - y_ref + (U_xi - U_hat) @ np.asarray(sim.K_aw).T
    assert np.any(U_xi != U_hat)  # the limits were active on some states
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())

    # The hybrid loop: the plant (the tape's f, g at a payload off nominal) under solve_ivp, u
    # and ξ's rate from the exported C, against the engine's simulation of the same loop.
    theta = np.array([1.3, 0.09])
    ctl = _build(loop, tmp_path, "aw_ctl")[1]

    def rhs(_t, s):
        x, xi_ = s[:n], s[n:]
        u = (ctypes.c_double * m)()
        assert ctl(_arr(x), _arr(sim.z_ref), _arr(xi_), u) == 0
        r_ = (ctypes.c_double * m)()
        assert rate(_arr(x), _arr(sim.z_ref), _arr(xi_), _arr(sim.y_ref), r_) == 0
        o = c.tape.evaluate(np.concatenate([x, theta, sim.constants])[None, :])[0]
        f, g = o[:n], o[n: n + n * m].reshape(n, m)
        return np.concatenate([f + g @ np.array(u[:]), r_[:]])

    x0 = np.array([arm.SET_POINT[0] - 0.6, arm.SET_POINT[1] + 0.5, 0.0, 0.0])
    t = np.linspace(0.0, 4.0, 81)
    tr = loop.simulate(x0, t, theta={"m2": theta[0], "I2": theta[1]}, rtol=1e-10, atol=1e-12)
    assert tr.status == "ok" and np.any(np.abs(tr.u[:, 0]) == 25.0)  # it saturates
    ref = solve_ivp(rhs, (0.0, 4.0), np.concatenate([x0, np.zeros(m)]), t_eval=t, rtol=1e-10, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(tr.x, ref.y[:n].T, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(tr.xi, ref.y[n:].T, rtol=1e-6, atol=1e-7)
