"""robustiol.ClosedLoop: a Model's linearization compiled for the engine.

Known answers: with θ = θ_o the inner loop (eq. 21) makes z exactly linear, so the simulated
z(t) − z_s equals e^{(F + BK)t} (z(0) − z_s), F the chains of integrators (to integrator
tolerance) — for the CSTR, the SISO pendulum, the PVTOL (relative degrees (2, 2), unstable zero
dynamics) and the constructed (1, 2) model of iolin_models; and the CSTR through the new API
reproduces the hand-built simulator of robustiol.examples.cstr to roundoff.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.linalg import expm

import iolin_models
from robustiol import ClosedLoop, chain_gains
from robustiol.errors import InvalidInput, InvalidModel
from robustiol.examples import cstr

RTOL, ATOL = 1e-10, 1e-12


@pytest.fixture(scope="module")
def cstr_loop(cstr_setup):
    M, op, lin = cstr_setup.M, cstr_setup.op, cstr_setup.lin
    return M, op, lin, ClosedLoop(lin, op, cstr.K_ROBUST)


def _check_exact_linear(cl, x0, t_final, atol):
    lin, op = cl.lin, cl.op
    t = np.linspace(0.0, t_final, 41)
    tr = cl.simulate(x0, t, rtol=RTOL, atol=ATOL)
    assert tr.status == "ok"
    A = lin.F + lin.B @ cl.K
    e0 = lin.z_at(x0) - cl.z_ref
    expected = np.array([expm(A * tk) @ e0 for tk in t]) + cl.z_ref
    np.testing.assert_allclose(tr.z, expected, rtol=1e-7, atol=atol)
    return tr


def test_chain_gains():
    np.testing.assert_array_equal(chain_gains((1, 1), -1.5), -1.5 * np.eye(2))
    # s² + 3s + 2 = (s + 1)(s + 2); s + 4
    np.testing.assert_allclose(chain_gains((2, 1), [[-1, -2], [-4]]), [[-2, -3, 0], [0, 0, -4]])
    np.testing.assert_allclose(chain_gains((1, 2), [-4, -1, -2]), [[-4, 0, 0], [0, -2, -3]])
    # complex pair: (s + 1)² + 4 = s² + 2s + 5
    np.testing.assert_allclose(chain_gains((2,), [-1 + 2j, -1 - 2j]), [[-5, -2]])
    for rd, poles, flat in [((2, 2), [-1, -2, -3, -4], [-1, -2, -3, -4]), ((1, 2), [[-1], [-2, -3]], [-1, -2, -3])]:
        K = chain_gains(rd, poles)
        r = sum(rd)
        F, B = np.zeros((r, r)), np.zeros((r, len(rd)))
        k = 0
        for i, ri in enumerate(rd):
            F[k : k + ri - 1, k + 1 : k + ri] += np.eye(ri - 1)
            B[k + ri - 1, i] = 1
            k += ri
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(F + B @ K).real), np.sort(flat), rtol=1e-9)
    with pytest.raises(InvalidInput, match="conjugate"):
        chain_gains((2,), [-1 + 1j, -2])
    with pytest.raises(InvalidInput, match="group sizes"):
        chain_gains((2, 1), [[-1], [-2, -3]])


def test_cstr_same_as_hand_built(cstr_loop):
    M, op, lin, cl = cstr_loop
    hand = cstr.simulator(cstr.K_ROBUST)
    t = np.linspace(0, 10, 101)
    for a2 in (1.8e5, 1.2e6, 2.2e6):
        a = cl.simulate(cstr.X0_FIG3, t, theta={M.parameter("A2"): a2})
        b = hand.simulate(cstr.X0_FIG3, t, theta={"A2": a2})
        assert a.status == b.status == "ok"
        np.testing.assert_allclose(a.x, b.x, rtol=1e-11)
        np.testing.assert_allclose(a.y, b.y, rtol=1e-11)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.metrics["ise"], b.metrics["ise"], rtol=1e-8)
    res_a = cl.sweep({"A2": [1.8e5, 2.2e6]}, cstr.X0_FIG3, 10.0)
    res_b = hand.sweep(np.array([[1.8e5], [2.2e6]]), cstr.X0_FIG3, 10.0)
    np.testing.assert_allclose(res_a.metrics["ise"], res_b.metrics["ise"], rtol=1e-8)
    assert res_a.fraction_ok() == 1.0


def test_cstr_nominal_z_is_exactly_linear(cstr_loop):
    _, _, _, cl = cstr_loop
    _check_exact_linear(cl, cstr.X0_FIG3, 3.0, atol=1e-8)
    conv = cl.with_gain(-1.5)  # Fig. 2: both poles at −1.5, same tape
    assert conv.compiled is cl.compiled
    np.testing.assert_array_equal(conv.K, cstr.K_CONVENTIONAL)
    _check_exact_linear(conv, cstr.X0_FIG4, 3.0, atol=1e-8)
    assert np.array_equal(ClosedLoop.conventional(cl.lin, cl.op).K, cstr.K_CONVENTIONAL)


def test_pendulum_siso_exactly_linear():
    M = iolin_models.pendulum()
    op = M.steady_state(outputs={0: 0.3})
    lin = M.io_linearize(op)
    cl = ClosedLoop(lin, op, chain_gains(lin, [-2, -3]))
    np.testing.assert_allclose(cl.K, [[-6, -5]])
    _check_exact_linear(cl, [1.2, -0.5], 4.0, atol=1e-9)
    # A perturbed friction breaks exactness (the uncertainty the outer loop must handle).
    tr = cl.simulate([1.2, -0.5], np.linspace(0, 4, 41), theta={"k": 0.1})
    A = lin.F + lin.B @ cl.K
    e0 = lin.z_at([1.2, -0.5]) - cl.z_ref
    assert np.max(np.abs(tr.z[20] - cl.z_ref - expm(A * 2.0) @ e0)) > 1e-4


def test_pvtol_exactly_linear_despite_unstable_zero_dynamics():
    M = iolin_models.pvtol(0.5)
    op = M.steady_state(outputs={0: 0.0, 1: 0.0}, guess=np.zeros(6))
    lin = M.io_linearize(op)
    # Refused by default, naming the zero dynamics' eigenvalues (±1.414 for this PVTOL) …
    with pytest.raises(InvalidModel, match=r"ClosedLoop: the zero dynamics .* (non-minimum phase|undecided).*allow_non_minimum_phase=True"):
        ClosedLoop(lin, op, chain_gains(lin, [[-1, -2], [-1.5, -3]]))
    # … and built when asked: the point of this test is the unstable η under an exact z.
    cl = ClosedLoop(lin, op, chain_gains(lin, [[-1, -2], [-1.5, -3]]), allow_non_minimum_phase=True)
    tr = _check_exact_linear(cl, [0.3, 0.0, -0.2, 0.1, 0.01, 0.0], 3.0, atol=1e-8)
    assert abs(tr.x[-1, 4]) > 0.05  # θ drifts away: the zero dynamics are unstable


def test_unequal_relative_degrees_exactly_linear():
    M = iolin_models.unequal()
    x1, x2, x3, x4 = M.states
    op = M.steady_state(outputs={x3: 0.5, x1: 0.2}, guess=[0.2, 0, 0.5, 0, 0, 0])
    lin = M.io_linearize(op)
    cl = ClosedLoop(lin, op, chain_gains(lin, [[-2], [-1, -3]]))
    tr = _check_exact_linear(cl, [0.4, -0.1, 0.2, 0.3], 5.0, atol=1e-9)
    assert abs(tr.x[-1, 3] - op.x[3]) < 0.05  # minimum phase: η settles too


def test_limits_integral_pickle_and_plot(cstr_loop, tmp_path):
    M, op, lin, cl = cstr_loop
    t = np.linspace(0, 5, 51)
    sat = ClosedLoop(lin, op, cstr.K_ROBUST, u_limits={"Q": (0.0, 340.0)}, integral=-0.5 * np.eye(2))
    tr = sat.simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5})
    assert tr.status == "ok" and np.max(tr.u[:, 1]) <= 340.0 + 1e-12 and tr.xi.shape == (51, 2)
    cl2 = pickle.loads(pickle.dumps(cl))
    a = cl2.simulate(cstr.X0_FIG3, t)
    b = cl.simulate(cstr.X0_FIG3, t)
    np.testing.assert_array_equal(a.x, b.x)
    assert "ClosedLoop('cstr'" in repr(cl)
    with pytest.raises(Exception, match="unknown parameter"):
        cl.simulate(cstr.X0_FIG3, t, theta={"A3": 1.0})
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    fig = b.plot(labels=["C_B", "T", "F/V", "Q"])
    assert len(fig.axes) == 4 and fig.axes[0].get_ylabel() == "C_B"
    fig.savefig(tmp_path / "traj.png")


def test_ten_state_relative_degrees_3_3_exactly_linear():
    M = iolin_models.ten_state()
    op = M.steady_state(outputs={0: 0.3, 1: 0.2}, guess=np.zeros(12))
    lin = M.io_linearize(op)
    assert lin.relative_degrees == (3, 3) and lin.eta.shape == (4, 1)
    assert lin.is_minimum_phase(op)
    cl = ClosedLoop(lin, op, chain_gains(lin, [-1, -2, -3, -1.5, -2.5, -3.5]))
    _check_exact_linear(cl, op.x + 0.05, 4.0, atol=1e-9)


def test_montecarlo_method_is_the_study_function(cstr_loop):
    """ClosedLoop.montecarlo delegates to robustiol.montecarlo with the model's box."""
    import robustiol

    cl = cstr_loop[-1]
    kw = dict(x0=cstr.X0_FIG3, t_final=2.0, seed=3, metrics=["ise"], progress=False)
    a = cl.montecarlo(40, **kw)
    b = robustiol.montecarlo(cl, 40, **kw)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.metrics["ise"], b.metrics["ise"])
    lo, hi = cstr.A2_RANGE
    assert np.all((a.theta >= lo) & (a.theta <= hi))


def test_a_gain_of_the_other_sign_convention_is_flagged_before_simulating(cstr_setup):
    """python-control's place returns K for u = −K x; passed as robustiol's v = K z it makes the
    nominal chains ż = (F + B K) z unstable, and ClosedLoop warns, naming the eigenvalue and the
    fix. −K (the right convention) is silent; so is the paper's gain. With integral action the
    augmented loop [[F + B K, B K_i], [C, 0]] is judged: K_i of the wrong sign is flagged too."""
    import warnings

    control = pytest.importorskip("control")
    from robustiol.closed_loop import GainWarning, check_gain

    s = cstr_setup
    F, B = np.asarray(s.lin.F, dtype=float), np.asarray(s.lin.B, dtype=float)
    K_pc = np.asarray(control.place(F, B, [-2.0, -3.0]))  # u = −K x: eig(F − B K) = {−2, −3}
    with pytest.warns(GainWarning, match=r"eigenvalue at 3.*pass −K"):
        ClosedLoop(s.lin, s.op, K_pc)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainWarning)
        ClosedLoop(s.lin, s.op, -K_pc)
        ClosedLoop(s.lin, s.op, cstr.K_ROBUST)
        ClosedLoop(s.lin, s.op, -1.5)  # a scalar is a pole location
        eig = check_gain(s.lin, -K_pc)
    np.testing.assert_allclose(np.sort(eig.real), [-3.0, -2.0], rtol=1e-12)
    # K = −2 I, K_i = +1: each channel s² + 2s − 1 has the root −1 + √2 > 0.
    with pytest.warns(GainWarning, match=r"\[\[F \+ B K, B K_i\], \[C, 0\]\] has an eigenvalue at 0.414"):
        ClosedLoop(s.lin, s.op, -2.0 * np.eye(2), integral=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainWarning)
        ClosedLoop(s.lin, s.op, -2.0 * np.eye(2), integral=-1.0)  # s² + 2s + 1: stable


def test_the_gain_check_on_a_relative_degree_2_chain_whose_z2_is_not_a_state():
    """x1' = x2 + x1², x2' = u, y = x1: r = 2, z = (x1, x2 + x1²) (z2 is no state). The check
    closes the Brunovsky chain, so chain_gains' poles are its eigenvalues exactly: a pole at
    +1 is named, poles at −1, −2 pass silently."""
    import warnings

    import sympy as sp

    from robustiol import Model
    from robustiol.closed_loop import GainWarning, check_gain

    x1, x2, u = sp.symbols("x1 x2 u")
    M = Model([x1, x2], [u], [x1], f=[x2 + x1**2, 0], g=[0, 1])
    op = M.steady_state(outputs={x1: 0.5})
    lin = M.io_linearize(op)
    assert lin.relative_degrees == (2,)
    with pytest.warns(GainWarning, match=r"F \+ B K has an eigenvalue at 1"):
        ClosedLoop(lin, op, chain_gains(lin, [1.0, -2.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainWarning)
        ClosedLoop(lin, op, chain_gains(lin, [-1.0, -2.0]))
    np.testing.assert_allclose(np.sort(check_gain(lin, chain_gains(lin, [-1.0, -2.0])).real), [-2.0, -1.0], rtol=1e-12)
