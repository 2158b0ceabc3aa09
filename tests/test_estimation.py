"""Output feedback: the continuous-discrete EKF compiled into the engine's loop, its noise and its
studies — against the discrete Kalman filter written out on a linear plant, on the CSTR from a
wrong C_A, bitwise across threads, shards and executors, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

from robustiol import EKF, ClosedLoop, Measurement, Model, Uncertain, _core, chain_gains
from robustiol.errors import InvalidInput
from robustiol.examples import cstr

x1, x2, u, a = sp.symbols("x1 x2 u a")


@pytest.fixture(scope="module")
def oscillator():
    """ẋ1 = x2, ẋ2 = −a x1 + u, y = x1; the filter's model is the nominal a = 1."""
    M = Model([x1, x2], [u], [x1], [x2, -a * x1], [[0], [1]], parameters={a: Uncertain(1.0, 0.5, 2.0)})
    op = M.steady_state(outputs={x1: 0.0})
    return M, op, M.io_linearize(op)


@pytest.fixture(scope="module")
def cstr_loop():
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    return M, op, M.io_linearize(op)


def _van_loan(A, Q, Ts):
    """Φ = e^{A T_s} and Q_d = ∫_0^{T_s} e^{A s} Q e^{Aᵀ s} ds (Van Loan 1978)."""
    n = A.shape[0]
    E = expm(np.block([[-A, Q], [np.zeros((n, n)), A.T]]) * Ts)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


@pytest.mark.parametrize("a_true, sensor", [(1.0, "plain"), (1.6, "plain"), (1.6, "quantized"), (1.6, "lagged")])
def test_the_ekf_is_the_discrete_kalman_filter_on_a_linear_plant(oscillator, a_true, sensor):
    """On a linear model the continuous-discrete EKF is the discrete Kalman filter of its exact
    discretization: Φ = e^{A T_s}, Γ = ∫ e^{A s} ds B, Q_d by Van Loan, the update with the
    same measurement. The plant is written out here too, by matrix exponentials over each
    sampling interval with the input u_k = K x̂_k + a_o x̂_1,k held: y_k = x1(t_k) + σ w_k (w_k
    the engine's noise, `_core.noise`), rounded to a step Δ (``quantized``), or of the sensor's
    lag state ṡ = (x1 − s)/τ, s(0) = x1(0) (``lagged``). The true state, the inputs, the
    estimates and covariances after every update (so the gains) and the final prediction agree
    to 1e-10, whatever the plant's true a (the filter runs on the nominal a_o = 1)."""
    M, op, lin = oscillator
    Ts, sigma, seed = 0.1, 0.01, 42
    quantum = 0.02 if sensor == "quantized" else None
    tau = 0.3 if sensor == "lagged" else None
    Q = np.array([[1e-3, 2e-4], [2e-4, 5e-3]])
    R = np.array([[sigma**2]])
    P0 = np.diag([0.04, 0.09])
    e0 = np.array([0.2, -0.3])
    meas = Measurement(M, ["x1"], noise=sigma, quantization=quantum, time_constant=tau)
    Kz = chain_gains(lin.relative_degrees, [-2.0, -3.0])
    cl = ClosedLoop(lin, op, Kz, sample_time=Ts, measurement=meas, estimator=EKF(Q=Q, R=R, P0=P0),
                    initial_error=e0, noise_seed=seed)
    steps = 40
    t = np.arange(steps + 1) * Ts
    x0 = np.array([1.0, 0.5])
    tr = cl.simulate(x0, t, theta={"a": a_true}, rtol=1e-13, atol=1e-15)
    assert tr.status == "ok"
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.0]])
    Phi, Qd = _van_loan(A, Q, Ts)
    Gam = np.linalg.solve(A, (Phi - np.eye(2))) @ B
    # The plant with its sensor: [x; s]' = [[A_true, 0], [C/τ, −1/τ]] [x; s] + [B; 0] u.
    lag = 1.0 / tau if tau else 0.0
    Ap = np.array([[0.0, 1.0, 0.0], [-a_true, 0.0, 0.0], [lag, 0.0, -lag]])
    Ep = expm(np.block([[Ap, np.array([[0.0], [1.0], [0.0]])], [np.zeros((1, 4))]]) * Ts)
    plant = np.array([x0[0], x0[1], x0[0]])
    w = _core.noise(seed, [0] * (steps + 1), list(range(steps + 1)), [0] * (steps + 1))
    xh, P = x0 + e0, P0.copy()
    gains = []
    for k in range(steps + 1):
        np.testing.assert_allclose(tr.x[k], plant[:2], rtol=0, atol=1e-10, err_msg=f"plant at k = {k}")
        if k == steps:
            # At t_final the prediction (no measurement is taken there).
            np.testing.assert_allclose(tr.x_hat[k], xh, rtol=0, atol=1e-10)
            np.testing.assert_allclose(tr.P[k], P, rtol=0, atol=1e-10 * np.abs(P).max())
            break
        y = (plant[2] if tau else plant[0]) + sigma * w[k]
        if quantum:
            y = quantum * np.round(y / quantum)
        K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        gains.append(K[:, 0])
        I_KC = np.eye(2) - K @ C
        xh = xh + (K * (y - C @ xh)).ravel()
        P = I_KC @ P @ I_KC.T + K @ R @ K.T
        # At an instant the trajectory holds the estimate after that instant's measurement.
        np.testing.assert_allclose(tr.x_hat[k], xh, rtol=0, atol=1e-10, err_msg=f"x̂⁺ at k = {k}")
        np.testing.assert_allclose(tr.P[k], P, rtol=0, atol=1e-10 * np.abs(P).max(), err_msg=f"P⁺ at k = {k}")
        u_k = float((Kz @ xh)[0] + 1.0 * xh[0])  # β_o⁻¹(K z(x̂) − α_o(x̂)), α_o = −a_o x̂_1, β_o = 1
        assert tr.u[k, 0] == pytest.approx(u_k, abs=1e-12)
        xh = Phi @ xh + (Gam * u_k).ravel()
        P = Phi @ P @ Phi.T + Qd
        plant = (Ep @ np.concatenate([plant, [u_k]]))[:3]
    # The filter is doing something: the gains settle (to the stationary Kalman gain).
    assert np.abs(gains[-1] - gains[-2]).max() < 1e-4 * np.abs(gains[-1]).max()
    assert np.abs(gains[0] - gains[-1]).max() > 0.05 * np.abs(gains[-1]).max()


def test_the_cstr_estimate_of_C_A_converges_from_a_wrong_start(cstr_loop):
    """T and C_B measured (no noise), C_A estimated from an initial error of 0.1 kmol/m³ (a third
    of its operating value), A2 at the nominal: the error falls below 3 % of it within 2 min,
    decays every 2 min after, and is below 1e-4 of it at 20 min; the loop's outputs on the estimate end
    where the full-state loop's do. At the box's low end A2 = 1.8e5 the filter's nominal model
    is wrong, and the estimate keeps a bias, below 1e-3 kmol/m³."""
    M, op, lin = cstr_loop
    meas = Measurement(M, ["C_B", "T"])
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.02, measurement=meas, initial_error={"C_A": 0.1})
    full = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.02)
    t = np.linspace(0.0, 20.0, 201)
    tr = cl.simulate(cstr.X0_FIG3, t, rtol=1e-10, atol=1e-12)
    tf = full.simulate(cstr.X0_FIG3, t, rtol=1e-10, atol=1e-12)
    assert tr.status == tf.status == "ok"
    err = np.abs(tr.x_hat[:, 0] - tr.x[:, 0])
    assert err[0] == pytest.approx(0.1, rel=0.05)  # the measurements at t0 barely see C_A
    assert err[20] < 0.03 * 0.1 and err[-1] < 1e-4 * 0.1
    assert np.all(np.diff(err[::20]) < 0), err[::20]  # it decays every 2 min
    low = cl.simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5}, rtol=1e-10, atol=1e-12)
    bias = np.abs(low.x_hat[-2, 0] - low.x[-2, 0])
    assert 1e-5 < bias < 1e-3
    # The outputs end where the full-state loop's do; C_A, the zero dynamics, follows slowly
    # from a different transient.
    np.testing.assert_allclose(tr.x[-1, 1:], tf.x[-1, 1:], rtol=1e-6)
    np.testing.assert_allclose(tr.x[-1, 0], tf.x[-1, 0], rtol=1e-3)
    m = tr.metrics
    assert m["final_est_err"][0] == pytest.approx(err[-1], rel=1e-6, abs=1e-15)
    # ∫ (x̂ − x)² dt against the trapezoid rule on a fine grid that also holds the left limit
    # of each instant (x̂ jumps at the measurement updates).
    inst = np.arange(1, 1000) * 0.02
    tt = np.union1d(np.linspace(0.0, 20.0, 20001), inst - 1e-9)
    fine = cl.simulate(cstr.X0_FIG3, tt, rtol=1e-10, atol=1e-12)
    ise = np.trapezoid((fine.x_hat - fine.x) ** 2, tt, axis=0)
    np.testing.assert_allclose(m["est_ise"], ise, rtol=2e-3)
    assert np.isnan(tf.metrics["est_ise"]).all() and np.isnan(tf.metrics["final_est_err"]).all()


def _noisy(cstr_loop, **kw):
    M, op, lin = cstr_loop
    meas = Measurement(M, ["C_B", "T"], noise={"C_B": 2e-3, "T": 0.1})
    return ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05, measurement=meas, initial_error={"C_A": 0.05},
                      process_noise={"T": 0.05}, noise_seed=7, **kw)


def test_noise_is_the_same_for_every_thread_count_shard_and_trajectory(cstr_loop):
    """The noise of sample i is keyed by (seed, i, instant, channel): a sweep gives bitwise the same
    metrics on 1 and 2 threads and cut into shards (first_sample), and simulate(sample=i)
    reproduces sample i; another seed gives other numbers."""
    cl = _noisy(cstr_loop)
    rng = np.random.default_rng(0)
    n = 40
    th = rng.uniform(1.8e5, 2.2e5, size=(n, 1))
    one = cl.sweep(th, cstr.X0_FIG3, 3.0, threads=1)
    two = cl.sweep(th, cstr.X0_FIG3, 3.0, threads=2)
    parts = [cl.sweep(th[a:b], cstr.X0_FIG3, 3.0, threads=1, first_sample=a) for a, b in ((0, 7), (7, 30), (30, 40))]
    assert one.fraction_ok() == 1.0
    for name, col in one.metrics.items():
        np.testing.assert_array_equal(col, two.metrics[name], err_msg=name)
        np.testing.assert_array_equal(col, np.concatenate([p.metrics[name] for p in parts]), err_msg=name)
    i = 13
    tr = cl.simulate(cstr.X0_FIG3, [0.0, 3.0], theta=th[i], sample=i)
    np.testing.assert_array_equal(tr.metrics["ise"], one.metrics["ise"][i])
    np.testing.assert_array_equal(tr.metrics["final_est_err"], one.metrics["final_est_err"][i])
    # Without the right index the noise is another one.
    assert cl.simulate(cstr.X0_FIG3, [0.0, 3.0], theta=th[i]).metrics["ise"][1] != one.metrics["ise"][i][1]
    other = _noisy(cstr_loop).with_gain(cstr.K_ROBUST, noise_seed=8).sweep(th, cstr.X0_FIG3, 3.0)
    assert not np.array_equal(other.metrics["ise"], one.metrics["ise"])
    # The noise moves the loop: the same study without it differs.
    M, op, lin = cstr_loop
    quiet = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05, measurement=Measurement(M, ["C_B", "T"]),
                       initial_error={"C_A": 0.05}).sweep(th, cstr.X0_FIG3, 3.0)
    assert not np.array_equal(quiet.metrics["ise"], one.metrics["ise"])


def test_the_measurement_noise_has_the_stated_deviation(oscillator):
    """With the filter made to ignore the measurements' history (P0 tiny, Q 0, the estimate
    starts exact) the engine's noise is what `_core.noise` says; its draws are standard normal
    (Kolmogorov–Smirnov against N(0, 1) on 20000 draws)."""
    from scipy import stats

    w = _core.noise(3, list(range(200)) * 100, [k for k in range(100) for _ in range(200)], [0] * 20000)
    assert stats.kstest(w, "norm").pvalue > 1e-3
    assert abs(np.mean(w)) < 4.5 / np.sqrt(w.size) and abs(np.var(w) - 1.0) < 4.5 * np.sqrt(2.0 / w.size)
    with pytest.raises(InvalidInput, match="same length"):
        _core.noise(0, [0, 1], [0], [0, 0])


def test_an_unobservable_measurement_is_refused(oscillator):
    """The double integrator measured by its velocity: the position is never seen (PBH, λ = 0)."""
    M = Model([x1, x2], [u], [x1], [x2, 0], [[0], [1]])
    op = M.steady_state(outputs={x1: 0.0})
    lin = M.io_linearize(op)
    with pytest.raises(InvalidInput, match=r"do not observe.*λ = 0 along x1"):
        ClosedLoop(lin, op, -1.0, sample_time=0.1, measurement=Measurement(M, ["x2"]))
    ClosedLoop(lin, op, -1.0, sample_time=0.1, measurement=Measurement(M, ["x1"]))


def test_bad_estimation_input_is_refused(oscillator, cstr_loop):
    M, op, lin = oscillator
    meas = Measurement(M, ["x1"], noise=0.01)
    K = chain_gains(lin.relative_degrees, [-2.0, -3.0])
    cases = [
        (dict(measurement=meas), "needs sample_time"),
        (dict(sample_time=0.1, initial_error=[0.1, 0.0]), "need measurement="),
        (dict(sample_time=0.1, measurement=meas, estimator="ekf"), "must be a robustiol.EKF"),
        (dict(sample_time=0.1, measurement=meas, estimator=EKF(R=[[-1.0]])), "R must be positive definite"),
        (dict(sample_time=0.1, measurement=meas, estimator=EKF(Q=[[1.0, 0.5], [0.4, 1.0]])), "Q must be symmetric"),
        (dict(sample_time=0.1, measurement=meas, estimator=EKF(P0=np.zeros((3, 3)))), "EKF P0 must be"),
        (dict(sample_time=0.1, measurement=meas, initial_error={"x3": 1.0}), "none of the states"),
        (dict(sample_time=0.1, measurement=meas, initial_error=[np.nan, 0.0]), "finite numbers"),
        (dict(sample_time=0.1, measurement=meas, process_noise=[-1.0, 0.0]), "process_noise must be >= 0"),
        (dict(sample_time=0.1, measurement=meas, noise_seed=-1), "seed must be a non-negative integer"),
        (dict(sample_time=0.1, measurement=meas, noise_scale="level"), "names no scenario value"),
        (dict(sample_time=0.1, measurement=Measurement(cstr_loop[0], ["T"])), "another model"),
    ]
    for kw, want in cases:
        with pytest.raises(InvalidInput, match=want):
            ClosedLoop(lin, op, K, **kw)
    cl = ClosedLoop(lin, op, K, sample_time=0.1, measurement=meas)
    with pytest.raises(InvalidInput, match="sample must be a non-negative integer"):
        cl.simulate([1.0, 0.0], [0.0, 1.0], sample=-2)
    with pytest.raises(InvalidInput, match="first_sample must be a non-negative integer"):
        cl.sweep(np.ones((2, 1)), [1.0, 0.0], 1.0, first_sample=1.5)


def test_noise_level_and_initial_error_are_monte_carlo_dimensions(cstr_loop):
    """The noise level and the initial C_A error as scenario values: sampled with A2, stored
    with the results, the estimation metrics beside the control metrics, bitwise the same on 1
    and 2 threads, for any shard size and on a Dask cluster. Zero noise and zero initial error
    leave the estimate exact (at the nominal A2), and a larger initial error costs more."""
    from robustiol import montecarlo

    M, op, lin = cstr_loop
    meas = Measurement(M, ["C_B", "T"], noise={"C_B": 1e-3, "T": 0.05})
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05, measurement=meas, initial_error={"C_A": 0.1},
                    scenario={"level": (1.0, 0.0, 3.0), "e0": (1.0, 0.0, 1.0)}, noise_scale="level",
                    error_scale="e0", noise_seed=11)
    assert cl.parameters.names == ("A2", "level", "e0")
    kw = dict(theta="sobol", x0=cstr.X0_FIG3, t_final=4.0, seed=5)
    one = montecarlo(cl, 48, threads=1, **kw)
    assert {"est_ise", "final_est_err", "ise"} <= set(one.metrics)
    assert one.metrics["est_ise"].shape == (48, 3)
    for threads, shard in ((2, None), (2, 7), (1, 20)):
        assert one.identical(montecarlo(cl, 48, threads=threads, shard_size=shard, **kw))
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        assert one.identical(montecarlo(cl, 48, executor=client.get_executor(), shard_size=16, **kw))
    # Known answers at the ends of the two dimensions (A2 nominal).
    th = np.array([[1.2e6, 0.0, 0.0], [1.2e6, 0.0, 1.0], [1.2e6, 0.0, 0.5]])
    r = cl.sweep(th, cstr.X0_FIG3, 4.0)
    assert np.all(r.metrics["est_ise"][0] == 0.0) and np.all(r.metrics["final_est_err"][0] == 0.0)
    assert r.metrics["est_ise"][1, 0] > 3.0 * r.metrics["est_ise"][2, 0] > 0.0
    # A full-state loop's study has no estimation columns, and asking for them is refused.
    full = montecarlo(ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05), 4, theta="sobol", x0=cstr.X0_FIG3,
                      t_final=1.0)
    assert not {"est_ise", "final_est_err"} & set(full.metrics)
    with pytest.raises(InvalidInput, match="need a loop with an estimator"):
        montecarlo(ClosedLoop(lin, op, cstr.K_ROBUST), 4, theta="sobol", x0=cstr.X0_FIG3, t_final=1.0,
                   metrics=["ise", "est_ise"])


@pytest.mark.parametrize("eps", [0.1, 0.05, 0.025])
def test_the_high_gain_observer_error_scales_as_its_theory_says(oscillator, eps):
    """The oscillator measured by its output, a constant input disturbance d the observer's
    model does not know: the error system ė1 = e2 − (2/ε) e1, ė2 = d − e1 − e1/ε² (binomial gains,
    a = a_o) settles at e1 = d ε²/(1 + ε²), e2 = 2 d ε/(1 + ε²) — O(ε^(r+1−k)) for coordinate k,
    Khalil §14.5 — in continuous time, and with the output sampled every 10⁻³ (held)."""
    from robustiol import HighGainObserver

    M, op, lin = oscillator
    K = chain_gains(lin.relative_degrees, [-2.0, -3.0])
    d = 0.5
    want = np.array([d * eps**2, 2 * d * eps]) / (1 + eps**2)
    for ts in (None, 1e-3):
        cl = ClosedLoop(lin, op, K, measurement=Measurement(M, ["x1"]), estimator=HighGainObserver(eps=eps),
                        disturbances={"u": d}, initial_error=[0.1, -0.2], sample_time=ts)
        tr = cl.simulate([1.0, 0.0], np.linspace(0.0, 20.0, 201), rtol=1e-12, atol=1e-14)
        assert tr.status == "ok" and tr.P is None
        e = tr.x[-1] - tr.x_hat[-1]
        np.testing.assert_allclose(e, want, rtol=1e-6 if ts is None else 1e-3)
        np.testing.assert_allclose(tr.metrics["final_est_err"], np.abs(e), rtol=1e-12)
        np.testing.assert_allclose(tr.x_hat[0], [1.1, -0.2], rtol=1e-12)  # ẑ(0) = z(x0 + e0)


def test_the_arm_runs_on_its_joint_angles(oscillator):
    """The two-link arm measures its joint angles only; a high-gain observer (ε = 0.02 s) gives
    the velocities. From rest with a 0.5 rad/s error in each velocity estimate, at the nominal
    payload, the loop reaches its set-point like the full-state loop (to 1e-6 rad) and the
    velocity estimate settles (below 1e-6 rad/s). At the heaviest payload the observer's model
    is wrong (the holding torque accelerates the lighter model arm) and the error settles where
    the theory puts it: halving ε halves the velocity error and quarters the angle error (to 6 %:
    the model error itself moves a little with the estimate)."""
    from robustiol import HighGainObserver
    from robustiol.examples import two_link_arm as arm

    M = arm.model()
    op = M.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    lin = M.io_linearize(op)
    K = chain_gains(lin.relative_degrees, -4.0)
    meas = Measurement(M, ["q1", "q2"])
    cl = ClosedLoop(lin, op, K, measurement=meas, estimator=HighGainObserver(eps=0.02),
                    initial_error={"w1": 0.5, "w2": 0.5})
    full = ClosedLoop(lin, op, K)
    x0 = [0.0, 0.0, 0.0, 0.0]
    t = np.linspace(0.0, 6.0, 61)
    tr = cl.simulate(x0, t, rtol=1e-10, atol=1e-12)
    tf = full.simulate(x0, t, rtol=1e-10, atol=1e-12)
    assert tr.status == tf.status == "ok"
    np.testing.assert_allclose(tr.x[-1, :2], tf.x[-1, :2], atol=1e-6)
    assert np.abs(tr.x_hat[-1] - tr.x[-1]).max() < 1e-6
    heavy = {n: v[2] for n, v in arm.PAYLOAD.items()}
    errs = []
    for eps in (0.02, 0.01):
        he = cl.with_gain(K, estimator=HighGainObserver(eps=eps)).simulate(x0, t, theta=heavy, rtol=1e-10, atol=1e-12)
        assert he.status == "ok"
        errs.append(np.abs(he.x_hat[-1] - he.x[-1]))
    assert errs[0][2:].min() > 0.01  # a real model error, not roundoff
    np.testing.assert_allclose(errs[0][2:] / errs[1][2:], 2.0, rtol=0.06)
    np.testing.assert_allclose(errs[0][:2] / errs[1][:2], 4.0, rtol=0.06)


def test_high_gain_observer_input_is_checked(oscillator, cstr_loop):
    from robustiol import HighGainObserver

    M, op, lin = oscillator
    K = chain_gains(lin.relative_degrees, [-2.0, -3.0])
    cases = [
        (dict(measurement=Measurement(M, ["x2"])), "measures the outputs"),
        (dict(measurement=Measurement(M, ["x1"]), estimator=HighGainObserver(eps=0.0)), "must be > 0"),
        (dict(measurement=Measurement(M, ["x1"]), estimator=HighGainObserver(gains=[[1.0, -1.0]])), "Hurwitz"),
        (dict(measurement=Measurement(M, ["x1"]), estimator=HighGainObserver(gains=[[1.0]])), "r_i = \\[2\\]"),
        (dict(measurement=Measurement(M, ["x1"], noise=0.01)), "noise-free"),
        (dict(measurement=Measurement(M, ["x1"]), estimator=HighGainObserver(eps="e"), sample_time=0.01),
         "names no scenario value"),
    ]
    for kw, want in cases:
        with pytest.raises(InvalidInput, match=want):
            ClosedLoop(lin, op, K, **{"estimator": HighGainObserver(), **kw})
    Mc, opc, linc = cstr_loop
    with pytest.raises(InvalidInput, match="needs Σr_i = n"):
        ClosedLoop(linc, opc, cstr.K_ROBUST, sample_time=0.02, measurement=Measurement(Mc, ["C_B", "T"]),
                   estimator=HighGainObserver())


def test_the_observer_gain_is_a_monte_carlo_dimension(oscillator):
    """ε as a scenario value: a study over it is bitwise the same on 1 and 2 threads and in
    shards, and each sample's steady velocity error is 2 d ε/(1 + ε²) for its own ε (sampled
    output, T_s = 10⁻³)."""
    from robustiol import HighGainObserver, montecarlo

    M, op, lin = oscillator
    d = 0.5
    cl = ClosedLoop(lin, op, chain_gains(lin.relative_degrees, [-2.0, -3.0]), measurement=Measurement(M, ["x1"]),
                    estimator=HighGainObserver(eps="eps"), scenario={"eps": (0.05, 0.02, 0.1)},
                    disturbances={"u": d}, sample_time=1e-3)
    kw = dict(theta="sobol", x0=[1.0, 0.0], t_final=15.0, seed=2, box={"a": (1.0, 1.0), "eps": (0.02, 0.1)})
    one = montecarlo(cl, 16, threads=1, **kw)
    assert one.identical(montecarlo(cl, 16, threads=2, shard_size=5, **kw))
    eps = one.theta[:, 1]
    assert np.ptp(eps) > 0.05
    np.testing.assert_allclose(one.metrics["final_est_err"][:, 1], 2 * d * eps / (1 + eps**2), rtol=2e-3)


def test_the_filters_jacobians_are_the_tapes_derivatives(cstr_loop):
    """The EKF's F blocks (∂f_o/∂x, ∂g_o/∂x, differentiated by sympy and compiled into the loop's
    tape) equal the forward-mode derivatives of the same tape's f_o, g_o outputs (the engine's
    automatic differentiation) at random states, to 1e-12 relative; the sensor tape's H is ∂c/∂x
    likewise; f_o is the plant's f at the nominal A2 bit for bit."""
    M, op, lin = cstr_loop
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.02, measurement=Measurement(M, ["C_B", "T"]))
    c = cl.compiled
    n, m, p, r, q = c.n, c.m, c.p, c.r, c.q
    off = n + n * m + m + m + m * m + r
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = op.x * rng.uniform(0.9, 1.1, size=n)
        xh = op.x * rng.uniform(0.9, 1.1, size=n)
        slots = np.concatenate([x, [cl.parameters.nominal[0]], c.constant_values, xh])
        hats = [f"{s}__hat" for s in c.states]
        vals, jac = c.tape.jacobian(slots, hats)
        f_o = slice(off + q, off + q + n)
        g_o = slice(off + q + n, off + q + n + n * m)
        dF = vals[off + q + n + n * m: off + q + n + n * m + n * n].reshape(n, n)
        dG = vals[off + q + n + n * m + n * n: off + q + n + n * m + n * n + n * m * n].reshape(n * m, n)
        np.testing.assert_allclose(dF, jac[f_o], rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(dG, jac[g_o], rtol=1e-12, atol=1e-300)
        # f_o(x̂) is the plant's f at the nominal parameters, evaluated at x̂.
        plant_at_xh = c.tape.evaluate(np.concatenate([xh, [cl.parameters.nominal[0]], c.constant_values, xh]))
        np.testing.assert_array_equal(vals[f_o], plant_at_xh[:n])
        sv, sj = c.sensor_tape.jacobian(np.concatenate([x, c.constant_values]), list(c.states))
        np.testing.assert_array_equal(sv[q:].reshape(q, n), sj[:q])


def test_a_noisy_studys_trajectories_are_the_realisations_it_scored(cstr_loop):
    """``MonteCarloResult.trajectories(idx, t)`` re-simulates sample i with sample i's noise (its
    index is the noise key), not sample 0's: the re-simulated output at t_final is the one the
    study's ``final_dev`` measured, for every index — and differs between indices with the same
    θ and x0, which only the noise can do."""
    from robustiol import montecarlo

    M, op, lin = cstr_loop
    meas = Measurement(M, ["C_B", "T"], noise={"C_B": 2e-3, "T": 0.1})
    cl = ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05, measurement=meas, initial_error={"C_A": 0.05},
                    process_noise={"T": 0.05}, noise_seed=7)
    t_final = 2.0
    res = montecarlo(cl, 6, theta=np.full((6, 1), 1.2e6), x0=cstr.X0_FIG3, t_final=t_final)
    idx = [0, 3, 5]
    trs = res.trajectories(idx, np.linspace(0.0, t_final, 9))
    final_dev = np.abs(trs.y[:, -1, :] - op.y)
    np.testing.assert_allclose(final_dev, res.metrics["final_dev"][idx], rtol=1e-12, atol=1e-15)
    assert not np.allclose(trs.y[1, -1], trs.y[2, -1], rtol=1e-9, atol=0.0), "same noise for two samples"
