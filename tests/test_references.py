"""References, disturbances and drifting parameters (robustiol.signals, ClosedLoop(reference=,
disturbances=, scenario=)): exact tracking-error dynamics, agreement with a SciPy loop written
out by hand, scenario values as Monte Carlo dimensions (bitwise for threads, shards and Dask),
and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

import cstr_reference as ref
from robustiol import ClosedLoop, Model, Uncertain, chain_gains, montecarlo
from robustiol.errors import InvalidInput
from robustiol.examples import cstr
from robustiol.signals import expression, ramp, samples, sequence, step


@pytest.fixture(scope="module")
def cstr_loop():
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    return M, op, M.io_linearize(op)


@pytest.fixture(scope="module")
def oscillator():
    """ẋ1 = x2, ẋ2 = −a x1 + u, y = x1: relative degree 2, β = 1, α = −a x1. At the nominal a
    the inner loop is exact and the tracking error e = y − y_ref obeys ë = K (e, ė)."""
    x1, x2, u, a = sp.symbols("x1 x2 u a")
    M = Model([x1, x2], [u], [x1], [x2, -a * x1], [[0], [1]], parameters={a: Uncertain(1.0, 0.5, 2.0)})
    op = M.steady_state(outputs={x1: 0.0})
    return M, op, M.io_linearize(op)


def _second_order_error(t, e0, de0, p1=-2.0, p2=-3.0):
    """e(t) of ë − (p1 + p2) ė + p1 p2 e = 0 from (e0, ė0)."""
    c2 = (de0 - p1 * e0) / (p2 - p1)
    c1 = e0 - c2
    return c1 * np.exp(p1 * t) + c2 * np.exp(p2 * t), c1 * p1 * np.exp(p1 * t) + c2 * p2 * np.exp(p2 * t)


@pytest.mark.parametrize("kind", ["expression", "samples"])
def test_a_smooth_reference_is_tracked_at_the_designed_rate(oscillator, kind):
    """r = 2 with the poles at −2 and −3: v = ÿ_ref + K(z − z_ref(t)) leaves ë + 5ė + 6e = 0
    exactly, for a sympy reference (derivatives by sympy) and for a spline through samples
    (derivatives of the spline, twice continuously differentiable): the error is the closed
    form to 1e-9 and decays as e^{−2t}."""
    M, op, lin = oscillator
    t = sp.Symbol("t")
    if kind == "expression":
        r = expression(sp.sin(t) + sp.Rational(1, 2) * sp.cos(2 * t), t)
    else:
        tk = np.linspace(0.0, 12.0, 49)
        r = samples(tk, np.sin(tk) + 0.5 * np.cos(2 * tk))
    K = chain_gains(lin.relative_degrees, [-2.0, -3.0])
    cl = ClosedLoop(lin, op, K, reference={"x1": r})
    x0 = np.array([1.0, 0.0])  # e(0) = 0.5 for both references
    tt = np.linspace(0.0, 8.0, 161)
    tr = cl.simulate(x0, tt, rtol=1e-12, atol=1e-14)
    assert tr.status == "ok"
    np.testing.assert_allclose(tr.y_ref[:, 0], r(tt), rtol=0, atol=1e-12)
    e = tr.y[:, 0] - r(tt)
    want, dwant = _second_order_error(tt, x0[0] - r(0.0), x0[1] - r.derivative()(0.0))
    np.testing.assert_allclose(e, want, rtol=0, atol=1e-9)
    late = (tt > 3.0) & (tt < 6.0)
    rate = np.polyfit(tt[late], np.log(np.abs(e[late])), 1)[0]
    assert rate == pytest.approx(-2.0, abs=0.01)
    # The reference's derivatives enter z_ref: ż tracks ṙ with the same error dynamics.
    np.testing.assert_allclose(tr.z[:, 1] - r.derivative()(tt), dwant, rtol=0, atol=1e-9)


def test_a_set_point_sequence_is_a_chain_of_first_order_responses(cstr_loop):
    """CSTR, conventional design (poles at −1.5, r = (1, 1)) at the nominal A2: each set-point
    change of T is followed by T − T_ref = −ΔT e^{−1.5 (t − t_k)} exactly; the steps end
    integration steps (breaks, the step before one seeing the value before the jump), so the
    closed form holds to 1e-9 K; C_B stays at its set-point."""
    M, op, lin = cstr_loop
    Ts = float(op.y[1])
    times, values = [0.0, 2.0, 6.0], [Ts, Ts + 2.0, Ts - 1.0]
    cl = ClosedLoop.conventional(lin, op, reference={"T": sequence(times, values)})
    t = np.linspace(0.0, 10.0, 201)
    tr = cl.simulate(op.x, t, rtol=1e-11, atol=1e-12)
    assert tr.status == "ok"
    want = np.full_like(t, Ts)
    # Closed form piece by piece: ẏ = −1.5 (y − r(t)).
    y0 = Ts
    for k, tk in enumerate(times):
        end = times[k + 1] if k + 1 < len(times) else np.inf
        seg = (t >= tk) & (t < end)
        want[seg] = values[k] + (y0 - values[k]) * np.exp(-1.5 * (t[seg] - tk))
        if np.isfinite(end):
            y0 = values[k] + (y0 - values[k]) * np.exp(-1.5 * (end - tk))
    np.testing.assert_allclose(tr.y[:, 1], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.y[:, 0], op.y[0], atol=1e-9)
    np.testing.assert_array_equal(tr.y_ref[:, 1], sequence(times, values)(t))
    # Metrics measure y − y_ref(t): the final deviation is what is left of the last step.
    assert tr.metrics["final_dev"][1] == pytest.approx(abs(want[-1] - values[-1]), rel=1e-6)


def _scipy_disturbed(x0, t, K, z_ref, A2, *, dQ=0.0, t_q=1.0, dCA0=0.0, t_c=2.0, rho=0.0, hi=np.inf):
    """The continuous CSTR loop written out: the controller on the nominal model (A2_o, CA0),
    the plant with Q + dQ·H(t − t_q), CA0 + dCA0·H(t − t_c) and A2(t) = min(A2 + ρ t, hi);
    solve_ivp on the pieces between the jumps and kinks."""
    def rhs(tt, x):
        fo, go = ref.f(x, ref.A2_NOMINAL), ref.g(x)
        u = np.linalg.solve(go[1:], K @ (x[1:] - z_ref) - fo[1:])
        u = u + np.array([0.0, dQ if tt >= t_q else 0.0])
        c = dict(ref.PARAMS, CA0=ref.PARAMS["CA0"] + (dCA0 if tt >= t_c else 0.0))
        a2 = min(A2 + rho * tt, hi)
        return ref.f(x, a2, c) + ref.g(x, c) @ u

    cuts = sorted({0.0, t_q, t_c, (hi - A2) / rho if rho > 0 else 0.0, t[-1]})
    cuts = [c for c in cuts if 0.0 <= c <= t[-1]]
    out = np.full((t.size, 3), np.nan)
    x = np.array(x0, dtype=float)
    for a, b in zip(cuts[:-1], cuts[1:]):
        inside = (t >= a) & ((t < b) | (b == t[-1]))
        sol = solve_ivp(rhs, (a, b), x, t_eval=t[inside], rtol=1e-12, atol=1e-13, method="DOP853")
        out[inside] = sol.y.T
        x = solve_ivp(rhs, (a, b), x, rtol=1e-12, atol=1e-13, method="DOP853").y[:, -1]
    return out


def test_input_constant_and_parameter_disturbances_match_a_scipy_loop(cstr_loop):
    """A heat step on Q at t = 1, a feed-concentration step at t = 2 that only the plant sees
    (the controller keeps the nominal C_A0), and A2 drifting up at ρ until it reaches the top of
    its box (where it is clipped): the engine equals the loop written out under solve_ivp."""
    M, op, lin = cstr_loop
    hi = cstr.A2_RANGE[1]
    A2, rho = 1.2e6, 2.5e5  # reaches 2.2e6 at t = 4
    dist = {"Q": step(1.0, -300.0), "CA0": step(2.0, 0.1), "A2": ramp(0.0, rho)}
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, disturbances=dist)
    assert "CA0__plant" in cl.compiled.constants
    t = np.linspace(0.0, 8.0, 161)
    tr = cl.simulate(cstr.X0_FIG3, t, theta={"A2": A2}, rtol=1e-11, atol=1e-13)
    assert tr.status == "ok"
    want = _scipy_disturbed(cstr.X0_FIG3, t, cstr.K_ROBUST, lin.z_at(op.x), A2, dQ=-300.0, dCA0=0.1, rho=rho, hi=hi)
    np.testing.assert_allclose(tr.x, want, rtol=1e-7, atol=1e-9)
    # The disturbances moved the outputs (the comparison is not of two undisturbed loops).
    calm = ClosedLoop(lin, op, cstr.K_ROBUST).simulate(cstr.X0_FIG3, t, theta={"A2": A2}, rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(tr.y - calm.y)[:, 1]) > 0.05
    # A constant's plant copy follows an override of the constant (the controller's too).
    moved = ClosedLoop(lin, op, cstr.K_ROBUST, disturbances={"CA0": step(50.0, 0.1)}, constants={"CA0": 1.05})
    same = ClosedLoop(lin, op, cstr.K_ROBUST, constants={"CA0": 1.05})
    a = moved.simulate(cstr.X0_FIG3, t, theta={"A2": A2})
    b = same.simulate(cstr.X0_FIG3, t, theta={"A2": A2})
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12)


def test_offset_free_design_rejects_a_heat_step_and_the_feed_step_is_not_seen(cstr_plant):
    """With integral action the CSTR returns to its set-points after a step on the heat duty Q
    (the plain design keeps an offset). A feed-concentration step enters only dC_A/dt, which
    the inner loop, measuring C_A, cancels: the outputs do not see it at all."""
    from robustiol import regions, synthesize

    lin, op, plant = cstr_plant
    d = synthesize(plant, region=regions.HalfPlane(1.0), integral=True)
    t = np.linspace(0.0, 40.0, 81)
    heat = {"Q": step(5.0, -300.0)}
    plain_design = synthesize(plant, region=regions.HalfPlane(1.0))
    off = ClosedLoop(lin, op, d, disturbances=heat).simulate(op.x, t, rtol=1e-10, atol=1e-12)
    plain = ClosedLoop(lin, op, plain_design, disturbances=heat).simulate(op.x, t, rtol=1e-10, atol=1e-12)
    assert off.status == plain.status == "ok"
    assert np.max(off.metrics["final_dev"]) < 1e-6
    assert plain.metrics["final_dev"][1] > 0.1  # K of heat lost for good
    feed = ClosedLoop(lin, op, plain_design, disturbances={"CA0": step(5.0, 0.1)}).simulate(
        op.x, t, theta={"A2": 1.8e5}, rtol=1e-10, atol=1e-12)
    calm = ClosedLoop(lin, op, plain_design).simulate(op.x, t, theta={"A2": 1.8e5}, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(feed.y - calm.y)) < 1e-8 and abs(feed.x[-1, 0] - calm.x[-1, 0]) > 1e-3


def test_scenario_values_are_monte_carlo_dimensions_and_bitwise_reproducible(cstr_loop):
    """A heat-step size, a drift rate and the sample time T_s are scenario values: columns of θ
    after A2, sampled with it over their ranges, stored with the results, and the numbers are
    bitwise the same for 1 and 2 threads, any shard size, a Dask cluster — and for a per-sample
    T_s against the loop with that T_s fixed."""
    M, op, lin = cstr_loop
    cl = ClosedLoop(
        lin, op, cstr.K_ROBUST,
        disturbances={"Q": step(1.0, 1.0, scale="dQ"), "A2": ramp(0.0, 1.0, scale="rho")},
        scenario={"dQ": (0.0, -400.0, 400.0), "rho": Uncertain(0.0, 0.0, 2e5), "Ts": (0.02, 0.01, 0.05)},
        sample_time="Ts",
    )
    assert cl.parameters.names == ("A2", "dQ", "rho", "Ts")
    kw = dict(theta="sobol", x0=cstr.X0_FIG3, t_final=6.0, seed=3)
    one = montecarlo(cl, 64, threads=1, **kw)
    assert one.theta.shape == (64, 4) and one.settings["parameters"] == ["A2", "dQ", "rho", "Ts"]
    assert np.ptp(one.theta[:, 1]) > 400 and one.theta[:, 3].min() >= 0.01
    for threads, shard in ((2, None), (2, 7), (1, 30)):
        other = montecarlo(cl, 64, threads=threads, shard_size=shard, **kw)
        assert one.identical(other) and one.fingerprint == other.fingerprint
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        remote = montecarlo(cl, 64, executor=client.get_executor(), shard_size=16, **kw)
    assert one.identical(remote)
    # A per-sample T_s is the fixed-T_s loop, bit for bit.
    i = 5
    fixed = ClosedLoop(
        lin, op, cstr.K_ROBUST,
        disturbances={"Q": step(1.0, float(one.theta[i, 1])), "A2": ramp(0.0, float(one.theta[i, 2]))},
        sample_time=float(one.theta[i, 3]),
    )
    r = fixed.sweep(one.theta[i : i + 1, :1], cstr.X0_FIG3, 6.0)
    for k in one.metrics:
        np.testing.assert_array_equal(one.metrics[k][i], r.metrics[k][0])
    # The scenario is part of the study's identity.
    calmer = ClosedLoop(lin, op, cstr.K_ROBUST, disturbances={"Q": step(1.5, 1.0, scale="dQ"), "A2": ramp(0.0, 1.0, scale="rho")},
                        scenario={"dQ": (0.0, -400.0, 400.0), "rho": Uncertain(0.0, 0.0, 2e5), "Ts": (0.02, 0.01, 0.05)},
                        sample_time="Ts")
    assert montecarlo(calmer, 4, **kw).settings["model"] != one.settings["model"]


def test_loops_without_signals_are_unchanged(cstr_loop):
    """No reference, no disturbance: the same bits as before signals existed (the paths that
    move nothing are skipped), and an empty scenario builds no signals."""
    M, op, lin = cstr_loop
    a = ClosedLoop(lin, op, cstr.K_ROBUST)
    b = ClosedLoop(lin, op, cstr.K_ROBUST, reference={}, disturbances={}, scenario={})
    assert a.signals is None and b.signals is None
    # A reference equal to the set-point changes nothing but the path taken.
    c = ClosedLoop(lin, op, cstr.K_ROBUST, reference={"T": float(op.y[1])})
    t = np.linspace(0.0, 5.0, 11)
    ta, tc = a.simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5}), c.simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5})
    np.testing.assert_allclose(ta.x, tc.x, rtol=1e-13)


def test_bad_signals_are_refused_with_what_to_fix(cstr_loop):
    M, op, lin = cstr_loop
    K = cstr.K_ROBUST
    t = sp.Symbol("t")
    cases = [
        (dict(reference={"Q": 1.0}), "is no output"),
        (dict(reference={5: 1.0}), "out of range"),
        (dict(reference=[1.0]), "must be a mapping"),
        (dict(disturbances={"nope": step(1.0)}), "is no input"),
        (dict(disturbances={"Q": "big"}), "expected a Signal"),
        (dict(disturbances={"Q": step(1.0, scale="dQ")}), "not a scenario value"),
        (dict(sample_time="Ts"), "names no scenario value"),
        (dict(scenario={"Ts": (0.1, 0.0, 0.2)}, sample_time="Ts"), "must be > 0"),
        (dict(scenario={"A2": 1.0}), "names of parameters"),
        (dict(scenario={"bad name": 1.0}), "identifier"),
    ]
    for kwargs, match in cases:
        with pytest.raises(InvalidInput, match=match):
            ClosedLoop(lin, op, K, **kwargs)
    with pytest.raises(InvalidInput, match="time t only"):
        expression(sp.sin(t) * sp.Symbol("w"), t)
    with pytest.raises(InvalidInput, match="smooth"):
        expression(sp.Heaviside(t - 1), t)
    with pytest.raises(InvalidInput, match="times must increase"):
        sequence([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(InvalidInput, match="until"):
        ramp(2.0, 1.0, until=1.0)
    with pytest.raises(InvalidInput, match="different scenario values"):
        step(1.0, scale="a") + step(2.0, scale="b")
    cl = ClosedLoop(lin, op, K, sample_time="Ts", scenario={"Ts": (0.1, 0.05, 0.2)})
    with pytest.raises(InvalidInput, match="sample time"):
        cl.sweep(np.array([[1.2e6, 0.0]]), cstr.X0_FIG3, 1.0, allow_outside_box=True)


def test_signal_arithmetic_is_exact():
    """Sums, offsets and derivatives of piecewise polynomials against numpy."""
    a = ramp(1.0, 2.0, until=3.0) + step(2.0, 0.5) - 1.0
    tt = np.linspace(-1.0, 5.0, 601)
    want = 2.0 * np.clip(tt - 1.0, 0.0, 2.0) + 0.5 * (tt >= 2.0) - 1.0
    np.testing.assert_allclose(a(tt), want, atol=1e-14)
    assert a.breaks() == [2.0]  # the ramp's kinks are continuous; the step jumps
    assert a.derivative().breaks() == [1.0, 2.0, 3.0]
    np.testing.assert_allclose(a.derivative()(np.array([0.5, 1.5, 2.5, 3.5])), [0.0, 2.0, 2.0, 0.0])
    s = samples([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0])
    from scipy.interpolate import CubicSpline

    cs = CubicSpline([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0], bc_type="clamped")
    inner = np.linspace(0.0, 2.99, 31)  # the hold begins at 3 (right-continuous pieces)
    for k in range(3):
        np.testing.assert_allclose(s.derivative(k)(inner), cs(inner, k), atol=1e-12)
    assert s(-5.0) == 0.0 and s(9.0) == 1.0


def test_a_reference_amplitude_is_a_scenario_dimension(cstr_loop):
    """y_ref = y_s + a·(r(t) − y_s) with a per sample: at the nominal A2 the conventional loop's
    error is a·e^{−1.5 (t − 2)} after a unit step at t = 2, so IAE = a (1 − e^{−1.5·(T − 2)})/1.5."""
    M, op, lin = cstr_loop
    Ts = float(op.y[1])
    cl = ClosedLoop.conventional(lin, op, reference={"T": step(2.0, 1.0, scale="a") + Ts}, scenario={"a": (1.0, 0.0, 4.0)})
    a = np.array([0.5, 1.0, 2.0, 4.0])
    res = cl.sweep({"a": a}, op.x, 8.0, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(res.metrics["iae"][:, 1], a * (1 - np.exp(-1.5 * 6.0)) / 1.5, rtol=1e-8)
    np.testing.assert_allclose(res.metrics["iae"][:, 0], 0.0, atol=1e-12)


def test_loops_with_signals_pickle_and_plot_their_reference(cstr_loop, tmp_path):
    """A loop with a sympy reference and disturbances travels (to a process pool or Dask
    worker) and simulates the same bits there; its trajectory's plot draws the reference."""
    import pickle

    M, op, lin = cstr_loop
    t = sp.Symbol("t")
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, reference={"T": float(op.y[1]) + sp.sin(t)},
                    disturbances={"CA0": step(1.0, 0.1)}, scenario={"a": (1.0, 0.0, 2.0)})
    again = pickle.loads(pickle.dumps(cl))
    tt = np.linspace(0.0, 3.0, 31)
    a, b = cl.simulate(cstr.X0_FIG3, tt), again.simulate(cstr.X0_FIG3, tt)
    np.testing.assert_array_equal(a.x, b.x)
    assert again.parameters.names == ("A2", "a")
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    fig = a.plot()
    assert len(fig.axes[1].lines) == 2 and len(fig.axes[0].lines) == 1  # T's reference moves, C_B's does not
    fig.savefig(tmp_path / "ref.png")


def test_a_number_combines_with_a_signal_from_either_side():
    """c + s, c − s and sum() of signals: the same values (and derivative) as s + c, −s + c."""
    t = np.linspace(0.0, 5.0, 11)
    s = step(2.0, 2.0) + ramp(1.0, 0.5, until=3.0)
    for left, right in ((378.73 + s, s + 378.73), (1.0 - s, -s + 1.0), (sum([s, s]), s * 2.0)):
        np.testing.assert_array_equal(left(t), right(t))
        np.testing.assert_array_equal(left.derivative()(t), right.derivative()(t))
    x = sp.Symbol("t")
    e = expression(sp.sin(x), x)
    np.testing.assert_allclose((2.0 - e)(t), 2.0 - np.sin(t), rtol=1e-15)
    with pytest.raises(InvalidInput, match="offset"):
        "a" + s
