"""The two-link planar arm (Spong et al. 2006, ch. 7) through the pipeline: an exact steady
state (ω = 0 exactly, τ = g(q)), β = M(q)⁻¹, Lemma 2 in seconds (numerically, from the tape,
by automatic differentiation) on a model grid, the same models as the symbolic path's to 1e-13, and the closed loop against computed torque written in numpy under
SciPy's solve_ivp."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
from scipy.integrate import solve_ivp

from robustiol import ClosedLoop, characterize
from robustiol.examples import two_link_arm as arm

C = arm.CONSTANTS


def mass_matrix(q, m2, I2):
    c2 = math.cos(q[1])
    M11 = C["m1"] * C["lc1"] ** 2 + m2 * (C["l1"] ** 2 + C["lc2"] ** 2 + 2 * C["l1"] * C["lc2"] * c2) + C["I1"] + I2
    M12 = m2 * (C["lc2"] ** 2 + C["l1"] * C["lc2"] * c2) + I2
    return np.array([[M11, M12], [M12, m2 * C["lc2"] ** 2 + I2]])


def bias(q, w, m2):
    """C(q, q̇) q̇ + g(q), written out by hand."""
    h = m2 * C["l1"] * C["lc2"] * math.sin(q[1])
    g0 = C["g0"]
    return np.array([
        -h * (2 * w[0] * w[1] + w[1] ** 2) + (C["m1"] * C["lc1"] + m2 * C["l1"]) * g0 * math.cos(q[0])
        + m2 * C["lc2"] * g0 * math.cos(q[0] + q[1]),
        h * w[0] ** 2 + m2 * C["lc2"] * g0 * math.cos(q[0] + q[1]),
    ])


def test_the_arm_through_the_pipeline():
    M = arm.model()
    t0 = time.perf_counter()
    op = M.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    q_s = np.array(arm.SET_POINT)
    assert op.x[2] == 0.0 and op.x[3] == 0.0  # ω forced to zero exactly
    m2o, I2o = arm.PAYLOAD["m2"][0], arm.PAYLOAD["I2"][0]
    np.testing.assert_allclose(op.u, bias(q_s, [0.0, 0.0], m2o), rtol=1e-12)  # holding torque = g(q)
    lin = M.io_linearize(op)
    assert lin.relative_degrees == (2, 2)
    np.testing.assert_allclose(lin.beta_at(op.x), np.linalg.inv(mass_matrix(q_s, m2o, I2o)), rtol=1e-12)

    region = {"q1": (q_s[0] - 0.1, q_s[0] + 0.1), "q2": (q_s[1] - 0.1, q_s[1] + 0.1), "w1": (-0.2, 0.2), "w2": (-0.2, 0.2)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sampled hull's warning
        plant = characterize(lin, op, region=region, bound="sampled", samples=1024)
    seconds = time.perf_counter() - t0
    assert seconds < 30.0
    assert plant.method == "multimodel" and not plant.affine and plant.lemma2 == "numeric"
    assert any("numeric Lemma 2: Δ(x, θ) and Γ(x, θ) have 5273 operations (more than LEMMA2_SYMBOLIC_OPS = 2000)" in n
               for n in plant.notes), plant.notes
    assert any("numeric Lemma 2 has no ψ(θ) to overbound, so method='auto' took models on a 18^2 grid" in n
               for n in plant.notes), plant.notes
    # Lemma 2 at the first grid model (the corner θ = low of Θ: with eq. 67's θ = (p_o − p)/p_o
    # that is the heaviest, stiffest link, m₂ = 1.5 kg, I₂ = 0.1 kg m²): on the ω rows of
    # z = (q₁, ω₁, q₂, ω₂), B(θ) = β(x_s, θ) β_o(x_s)⁻¹ = M(q_s; θ)⁻¹ M(q_s; θ_o).
    Mo = mass_matrix(q_s, m2o, I2o)
    np.testing.assert_allclose(plant.B_vertices[0][[1, 3]], np.linalg.solve(mass_matrix(q_s, 1.5, 0.1), Mo), rtol=1e-10)
    np.testing.assert_allclose(plant.B_vertices[0][[0, 2]], 0.0, atol=1e-15)

    # The closed loop against computed torque under solve_ivp, at a payload off nominal.
    cl = ClosedLoop(lin, op, -2.0)  # every chain's poles at −2
    assert [str(e) for e in lin.z_flat] == ["q1", "w1", "q2", "w2"]
    m2, I2 = 1.4, 0.095
    x0 = np.array([q_s[0] + 0.08, q_s[1] - 0.05, 0.1, -0.1])
    t = np.linspace(0.0, 5.0, 26)
    tr = cl.simulate(x0, t, theta={"m2": m2, "I2": I2}, rtol=1e-10, atol=1e-12)
    z_s = np.array([q_s[0], 0.0, q_s[1], 0.0])

    def loop(_t, x):
        q, w = x[:2], x[2:]
        v = cl.K @ (np.array([q[0], w[0], q[1], w[1]]) - z_s)
        tau = mass_matrix(q, m2o, I2o) @ v + bias(q, w, m2o)  # u = β_o⁻¹ (v − α_o)
        return np.concatenate([w, np.linalg.solve(mass_matrix(q, m2, I2), tau - bias(q, w, m2))])

    ref = solve_ivp(loop, (0.0, 5.0), x0, t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(tr.x, ref.y.T, rtol=1e-7, atol=1e-8)


def test_numeric_lemma_2_gives_the_symbolic_models_and_rest():
    """lemma2="numeric" (forward-mode AD on the tape of Δ, Γ) and lemma2="symbolic" (sympy,
    expanded and split) are two independent computations of eqs. 27–33: on the arm they give the
    same 324 grid models, the same A(θ), B(θ) anywhere in Θ and the same rest d(x, θ, v)."""
    M = arm.model()
    op = M.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    lin = M.io_linearize(op)
    q_s = np.array(arm.SET_POINT)
    region = {"q1": (q_s[0] - 0.1, q_s[0] + 0.1), "q2": (q_s[1] - 0.1, q_s[1] + 0.1), "w1": (-0.2, 0.2), "w2": (-0.2, 0.2)}
    plants = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for path in ("symbolic", "numeric"):
            plants[path] = characterize(lin, op, region=region, bound="sampled", samples=256, starts=1, lemma2=path,
                                        method="multimodel", grid=18)
    sym, num = plants["symbolic"], plants["numeric"]
    assert sym.lemma2 == "symbolic" and sym.A_theta is not None and num.A_theta is None
    assert sym.n_vertices == num.n_vertices == 18**2
    np.testing.assert_allclose(np.array(num.A_vertices), np.array(sym.A_vertices), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(num.B_vertices), np.array(sym.B_vertices), rtol=0, atol=1e-12)
    rng = np.random.default_rng(3)
    box = np.asarray(sym.Theta)
    for th in rng.uniform(box[:, 0], box[:, 1], (5, 2)):
        np.testing.assert_allclose(num.A(th), sym.A(th), rtol=0, atol=1e-12)
        np.testing.assert_allclose(num.B(th), sym.B(th), rtol=0, atol=1e-12)
    lo, hi = np.array([region[k] for k in ("q1", "q2", "w1", "w2")]).T
    X = rng.uniform(lo, hi, (20, 4))
    TH = rng.uniform(box[:, 0], box[:, 1], (20, 2))
    V = rng.uniform(-1, 1, (20, 2))
    d_sym = np.array([sym.rest_at(x, t, v) for x, t, v in zip(X, TH, V)])
    np.testing.assert_allclose(num.rest_at(X, TH[0], V[0])[0], d_sym[0], rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(np.array([num.rest_at(x, t, v) for x, t, v in zip(X, TH, V)]), d_sym, rtol=1e-11, atol=1e-13)
    # The same estimate of W_d from the same samples.
    np.testing.assert_allclose(num.W_d_bound, sym.W_d_bound, rtol=1e-9)


def test_the_arm_tracks_a_joint_path_at_the_designed_rate():
    """A robot's joint path (a sympy expression of t per joint): with the nominal payload the
    computed-torque inner loop is exact, so v = q̈_ref + K(z − z_ref(t)) leaves each joint's
    error on ë + 5ė + 6e = 0 (poles −2, −3) — checked against the closed form to 1e-8 rad —
    and with the heaviest payload of the box it no longer follows it (the inner loop cancels
    the nominal gravity and inertia only: the slow design leaves a tracking error of tenths of a
    radian there)."""
    import sympy as sp

    from robustiol import chain_gains
    from robustiol.signals import expression

    M = arm.model()
    op = M.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    lin = M.io_linearize(op)
    t = sp.Symbol("t")
    q1s, q2s = (float(v) for v in arm.SET_POINT)
    path = {"q1": expression(q1s + 0.4 * sp.sin(0.8 * t), t), "q2": expression(q2s - 0.3 * (1 - sp.cos(1.2 * t)), t)}
    K = chain_gains(lin.relative_degrees, [[-2.0, -3.0], [-2.0, -3.0]])
    cl = ClosedLoop(lin, op, K, reference=path)
    tt = np.linspace(0.0, 6.0, 121)
    x0 = np.array([q1s + 0.1, q2s, 0.0, 0.0])
    tr = cl.simulate(x0, tt, rtol=1e-11, atol=1e-13)
    assert tr.status == "ok"
    for j, (name, r) in enumerate(path.items()):
        e0 = x0[j] - r(0.0)
        de0 = x0[2 + j] - r.derivative()(0.0)
        c2 = (de0 + 2.0 * e0) / (-1.0)
        want = (e0 - c2) * np.exp(-2.0 * tt) + c2 * np.exp(-3.0 * tt)
        np.testing.assert_allclose(tr.y[:, j] - r(tt), want, rtol=0, atol=1e-8)
    heavy = cl.simulate(x0, tt, theta={"m2": float(M.theta.high[M.theta.names.index("m2")])}, rtol=1e-11, atol=1e-13)
    err = np.abs(heavy.y - heavy.y_ref)
    assert heavy.status == "ok" and np.abs(err - np.abs(tr.y - tr.y_ref)).max() > 1e-2
