"""robustiol.characterize (Lemmas 1 and 2, paper eqs. 9–37) against answers derived by hand.

* The paper's CSTR (eqs. 62–67) at the operating point of docs/paper-notes.md, θ relative (eq. 67):
  B(θ) = I, A(θ) = θ A_1 with row 1 of A_1 = [k2(T_S), k2(T_S) C_BS E2/(R T_S²)] ≈ [0.0013,
  4.95e-5] and row 2 = −ΔH2/(ρ C_p) × row 1 (the derived values; the paper prints row 2 ten
  times smaller), and the constant term θ k2(T_S) C_BS of the higher-order rest.
* ``g_model`` — uncertainty in g: ẋ1 = −x1 + x2 + (k + x2) u1, ẋ2 = −2 x2 + x1² + u2,
  y = (x1, x2), k = 2(1 − θ). Δ_β = [[(k − 2)/(2 + x2), 0], [0, 0]] (eq. 22), so at
  x_s = (1, 0.5): B(θ) = [[1 − 0.8θ, 0], [0, 1]] and, from Δ_B = −Δ_β α_o with
  α_o1 = −x1 + x2, A(θ) = [[−0.8θ, 0.96θ], [0, 0]].
* ``chain_model`` — relative degree 2 with two parameters: ẋ1 = x2 + a x1², ẋ2 = −x1 − b x2 + u,
  y = x1, a = 0.5(1 − θ_a), b = 1 − θ_b. z = (x1, x2 + 0.5 x1²); Δ_1 = (a − 0.5) x1² is a chain
  perturbation (Δ_α, eq. 24) and, at x_s = (1, −0.5), A(θ) = [[−θ_a, 1], [−1.5θ_a − θ_b, θ_b]].
* ``square_model`` — ẋ = −p² x + u: δ(θ) = 2p_o²θ − p_o²θ², not affine (overbound, multimodel).
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest
import sympy as sp

import robustiol
from robustiol import CharacterizedModel, Model, Uncertain, UncertainLinearModel, characterize, perturbations
from robustiol.errors import InvalidInput, InvalidModel
from robustiol.examples import cstr
from robustiol.uncertainty import CharacterizationWarning

R = 8.314


def _exact_zdot(lin, params: dict, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """ż = ∂z/∂x (f(x, θ) + g(x, θ) u) under the nominal loop u = β_o⁻¹(−α_o + v), directly."""
    M = lin.model
    cs = {s: sp.Float(c) for s, c in M.constants.items()}
    f = sp.lambdify([list(M.states)], M.f_at(params).subs(cs), "numpy")
    g = sp.lambdify([list(M.states)], M.g_at(params).subs(cs), "numpy")
    u = lin.u_at(x, v)
    xdot = np.asarray(f(x), dtype=float).reshape(-1) + np.asarray(g(x), dtype=float).reshape(M.n, M.m) @ u
    return lin.transform_jacobian(x)[: lin.r] @ xdot


def _check_identity(res: CharacterizedModel, points: int = 12, seed: int = 1, v_scale: float = 1.0) -> None:
    """At random (x, θ, v): exact ż − [A(θ)(z − z_s) + B(θ) v] = rest, and |rest(v=0)| ≤ W_d."""
    lin, op = res.lin, res.op
    rng = np.random.default_rng(seed)
    lo, hi = res.region[:, 0], res.region[:, 1]
    tlo, thi = res.Theta[:, 0], res.Theta[:, 1]
    zs = lin.z_at(op.x)
    for _ in range(points):
        x = lo + (hi - lo) * rng.uniform(size=lo.size)
        th = tlo + (thi - tlo) * rng.uniform(size=tlo.size)
        v = v_scale * rng.normal(size=lin.model.m)
        zdot = _exact_zdot(lin, res.parameters_of(th), x, v)
        lin_part = res.A(th) @ (lin.z_at(x) - zs) + res.B(th) @ v
        d = res.rest_at(x, th, v)
        scale = np.abs(zdot) + np.abs(lin_part) + 1e-300
        np.testing.assert_array_less(np.abs(zdot - lin_part - d), 1e-9 * scale + 1e-14)
        assert np.all(np.abs(res.rest_at(x, th)) <= res.W_d_bound * (1 + 1e-9))


# --- the CSTR -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cstr_case(cstr_setup):
    M, op, lin = cstr_setup.M, cstr_setup.op, cstr_setup.lin
    return M, op, lin, characterize(lin, op, region=cstr_setup.region, samples=4096)


def test_cstr_A_theta_is_theta_A1_and_B_is_identity(cstr_case):
    M, op, lin, res = cstr_case
    CA, CB, T = op.x
    assert T == pytest.approx(378.73, abs=0.01) and CA == pytest.approx(0.2789, abs=1e-4)
    assert CB == pytest.approx(0.6992, abs=1e-4)
    assert isinstance(res, UncertainLinearModel) and res.method == "affine" and res.affine
    np.testing.assert_allclose(res.Theta, [[-1.0 / 1.2, 0.85]], rtol=1e-12)
    np.testing.assert_allclose(res.theta_box, res.Theta)
    k2 = 1.2e6 * np.exp(-6.5e4 / (R * T))
    assert k2 == pytest.approx(0.0013, rel=1e-6)
    row1 = np.array([k2, k2 * CB * 6.5e4 / (R * T**2)])
    row2 = -(-5.0e5) / (1000 * 4.2) * row1
    np.testing.assert_allclose(row1, [0.0013, 4.95e-5], rtol=2e-3)
    np.testing.assert_allclose(row2, [0.155, 5.9e-3], rtol=2e-3)
    np.testing.assert_allclose(res.A0, 0, atol=1e-18)
    assert len(res.A_k) == 1
    np.testing.assert_allclose(res.A_k[0], np.vstack([row1, row2]), rtol=1e-9)
    np.testing.assert_allclose(res.B0, np.eye(2), atol=0)
    np.testing.assert_allclose(res.B_k[0], 0, atol=0)
    # Two vertices, in the box order (low, high), B = I at each.
    assert res.n_vertices == 2
    for (Ak, Bk), th in zip(res.vertices, res.Theta[0]):
        np.testing.assert_allclose(Ak, th * res.A_k[0], rtol=1e-12)
        np.testing.assert_array_equal(Bk, np.eye(2))
    np.testing.assert_allclose(res.A(0.3), 0.3 * res.A_k[0], rtol=1e-12)
    np.testing.assert_allclose(res.A({"theta_A2": 0.3}), 0.3 * res.A_k[0], rtol=1e-12)
    # θ from the physical A2 (eq. 67): A2 = 1.8e5 is θ = 0.85.
    assert res.theta_of({"A2": 1.8e5})[0] == pytest.approx(0.85)
    assert res.parameters_of([0.85])["A2"] == pytest.approx(1.8e5)


def test_cstr_lemma1_perturbations_are_readable(cstr_case):
    M, op, lin, res = cstr_case
    CA, CB, T = M.states
    s = {n: sp.Symbol(n) for n in ("A2", "E2", "R", "dH2", "heat_sign", "rho", "Cp")}
    P = perturbations(lin)
    assert P.Delta == res.perturbations.Delta and P.drift == res.perturbations.drift
    assert lin.perturbations().Delta == P.Delta  # also reachable from the linearization
    # Δ_1 = L_δf C_B = (A2_o − A2) e^{−E2/RT} C_B; Δ_2 = heat_sign ΔH2 (A2 − A2_o) e^{−E2/RT} C_B/(ρ C_p).
    k = sp.exp(-s["E2"] / (s["R"] * T)) * CB
    assert sp.simplify(P.Delta[0] - (1.2e6 - s["A2"]) * k) == 0
    assert sp.simplify(P.Delta[1] - s["heat_sign"] * s["dH2"] * (s["A2"] - 1.2e6) * k / (s["rho"] * s["Cp"])) == 0
    assert P.Delta_alpha.shape == (0, 1)  # relative degrees (1, 1): no chain rows
    assert all(e == 0 for e in P.Delta_beta) and all(e == 0 for e in P.delta_g)
    assert list(P.Delta_B) == list(P.Delta_r)  # Δ_β = 0
    # The C_A balance has no A2: no perturbation in the η equation (eqs. 14–15) ...
    assert P.Delta_eta[0] == 0 and all(e == 0 for e in P.Delta_eta_tilde)
    # ... so under u* = β_o⁻¹(−α_o) the true η̇ (in x) is the nominal zero dynamics (eq. 64).
    assert s["A2"] not in P.zero_dynamics[0].free_symbols
    assert sp.simplify(P.zero_dynamics[0] - lin.zero_dynamics[0]) == 0
    text = P.equations()
    assert "d/dt[C_B] = v1 + (" in text and "A2" in text
    assert "Perturbations of 'cstr'" in repr(P)


def test_cstr_constant_term_of_the_rest(cstr_case):
    M, op, lin, res = cstr_case
    th = res.theta[0]
    T, CB = op.x[2], op.x[1]
    k2 = 1.2e6 * np.exp(-6.5e4 / (R * T))
    c1 = float(sp.diff(res.rest_constant[0], th))
    c2 = float(sp.diff(res.rest_constant[1], th))
    assert c1 == pytest.approx(k2 * CB, rel=1e-9)  # θ k2(T_S) C_BS
    assert c2 == pytest.approx(5.0e5 / 4200 * k2 * CB, rel=1e-9)
    assert res.rest_constant.subs(th, 0) == sp.zeros(2, 1)
    np.testing.assert_allclose(res.rest_at(op.x, [0.5]), [0.5 * c1, 0.5 * c2], rtol=1e-9)


def test_cstr_W_d_bounds_the_rest_and_its_maximizers(cstr_case):
    M, op, lin, res = cstr_case
    assert res.W_d_bound.shape == (2,) and np.all(res.W_d_bound > 0)
    np.testing.assert_allclose(res.W_d, np.diag(res.W_d_bound))
    # The bound is at least the constant term at the largest |θ|, and attained where reported.
    assert res.W_d_bound[0] >= 0.85 * 0.0013 * op.x[1] * (1 - 1e-6)
    for i, am in enumerate(res.W_d_argmax):
        assert np.all(am["x"] >= res.region[:, 0]) and np.all(am["x"] <= res.region[:, 1])
        assert abs(res.rest_at(am["x"], am["theta"])[i]) == pytest.approx(am["value"], rel=1e-12)
        # Certified: never below the value reached, and within the search's relative gap of it.
        assert am["value"] == res.W_d_found[i] <= res.W_d_bound[i] <= am["value"] * (1 + 1e-3)
    assert res.bound == "certified"
    # The sampled estimate (Sobol + local maximization) approaches it from below.
    # (Up to the rounding of its own evaluation: numpy evaluates the rest in another order than
    # the tape, which the certified bound encloses together with the exact value.)
    sampled = characterize(lin, op, region=res.region, bound="sampled")
    assert sampled.bound == "sampled" and np.all(sampled.W_d_bound <= res.W_d_bound * (1 + 1e-12))
    np.testing.assert_allclose(sampled.W_d_bound, [9.70236e-4, 0.115504], rtol=1e-5)
    assert np.all(res.W_d_bound <= sampled.W_d_bound * (1 + 1e-3))  # tight: the maxima sit at corners
    # Dense uniform samples never exceed it.
    rng = np.random.default_rng(7)
    X = res.region[:, 0] + (res.region[:, 1] - res.region[:, 0]) * rng.uniform(size=(20000, 3))
    TH = rng.uniform(*res.Theta[0], size=(20000, 1))
    assert np.all(np.abs(res.rest_at(X, TH)) <= res.W_d_bound * (1 + 1e-9))
    text = res.summary()
    assert "W_d = diag(" in text and "channel 1 (C_B)" in text and "theta_A2" in text
    assert "CharacterizedModel of 'cstr'(method='affine'" in repr(res)


def test_cstr_defining_identity(cstr_case):
    _check_identity(cstr_case[3], points=10)


def test_cstr_absolute_parametrization_and_user_W_d(cstr_case):
    M, op, lin, res = cstr_case
    ab = characterize(lin, op, region=res.region, parametrization="absolute", W_d=[1e-3, 0.1])
    np.testing.assert_allclose(ab.Theta, [[1.8e5 - 1.2e6, 2.2e6 - 1.2e6]])
    # θ_abs = A2 − A2_o = −A2_o θ_rel, so A_abs = −A_1 / A2_o.
    np.testing.assert_allclose(ab.A_k[0], -res.A_k[0] / 1.2e6, rtol=1e-9)
    np.testing.assert_allclose(ab.W_d, np.diag([1e-3, 0.1]))
    assert ab.W_d_argmax == () and ab.W_d_bound is None
    assert "W_d given by the user" in ab.summary() and "(absolute)" in ab.summary()
    # A(θ) at the physical A2 = 1.8e5 agrees between the parametrizations.
    np.testing.assert_allclose(ab.A(ab.theta_of({"A2": 1.8e5})), res.A(res.theta_of({"A2": 1.8e5})), rtol=1e-9)


def test_cstr_result_feeds_synthesis_and_pickles(cstr_case):
    res = cstr_case[3]
    back = pickle.loads(pickle.dumps(res))
    np.testing.assert_array_equal(back.A_vertices, res.A_vertices)
    np.testing.assert_allclose(back.A(0.2), res.A(0.2))
    pytest.importorskip("cvxpy")
    design = robustiol.synthesize(res, objective="poles", region=robustiol.regions.HalfPlane(1.0))
    for Ak, Bk in res.vertices:
        assert np.all(np.linalg.eigvals(Ak + Bk @ design.K).real < -1.0 + 1e-6)


# --- uncertainty in g: Δ_β ≠ 0, B(θ) ≠ I ---------------------------------------------------------


def g_model() -> Model:
    x1, x2, u1, u2, k = sp.symbols("x1 x2 u1 u2 k")
    return Model(
        [x1, x2], [u1, u2], [x1, x2],
        f=[-x1 + x2, -2 * x2 + x1**2],
        g=[[k + x2, 0], [0, 1]],
        parameters={k: Uncertain(2.0, 1.0, 3.0)},
        name="g_model",
    )


@pytest.fixture(scope="module")
def g_case():
    M = g_model()
    op = M.steady_state(outputs=[1.0, 0.5])
    lin = M.io_linearize(op)
    return M, op, lin, characterize(lin, op, region=[(0.5, 1.5), (0.0, 1.0)], samples=1024)


def test_g_uncertainty_hand_derived(g_case):
    M, op, lin, res = g_case
    np.testing.assert_allclose(op.x, [1.0, 0.5]) and np.testing.assert_allclose(op.u, [0.2, 0.0], atol=1e-12)
    x1, x2 = M.states
    k = M.parameter("k")
    P = res.perturbations
    assert sp.simplify(P.Delta_beta[0, 0] - (k - 2) / (2 + x2)) == 0
    assert P.Delta_beta[0, 1] == 0 and P.Delta_beta[1, 0] == 0 and P.Delta_beta[1, 1] == 0
    assert sp.simplify(P.Delta_B[0] + (k - 2) / (2 + x2) * (-x1 + x2)) == 0  # Δ_B = Δ_r − Δ_β α_o
    np.testing.assert_allclose(res.Theta, [[-0.5, 0.5]])
    np.testing.assert_allclose(res.A0, np.zeros((2, 2)), atol=1e-15)
    np.testing.assert_allclose(res.A_k[0], [[-0.8, 0.96], [0, 0]], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.B0, np.eye(2), atol=1e-15)
    np.testing.assert_allclose(res.B_k[0], [[-0.8, 0], [0, 0]], rtol=1e-12, atol=1e-15)
    for (Ak, Bk), th in zip(res.vertices, (-0.5, 0.5)):
        np.testing.assert_allclose(Bk, [[1 - 0.8 * th, 0], [0, 1]], rtol=1e-12)
    # The input rest Γ(x, θ) − Γ(x_s, θ) = −2θ (1/(2 + x2) − 1/2.5) is what multiplies v1.
    expected = np.max(np.abs([-2 * t * (1 / (2 + x) - 1 / 2.5) for t in (-0.5, 0.5) for x in (0.0, 1.0)]))
    assert res.input_rest_bound[0, 0] == pytest.approx(expected, rel=1e-6)
    assert res.input_rest_bound[1].tolist() == [0.0, 0.0]


def test_g_uncertainty_identity_and_v_bound(g_case):
    M, op, lin, res = g_case
    _check_identity(res, points=10, v_scale=2.0)
    wider = characterize(lin, op, region=res.region, v_bound=2.0, samples=1024)
    assert wider.W_d_bound[0] > res.W_d_bound[0]
    assert wider.W_d_bound[0] <= res.W_d_bound[0] + 2.0 * wider.input_rest_bound[0, 0] * (1 + 1e-9)
    am = wider.W_d_argmax[0]
    assert np.all(np.abs(am["v"]) == 2.0)  # the worst v sits on the bound
    assert abs(wider.rest_at(am["x"], am["theta"], am["v"])[0]) == pytest.approx(am["value"], rel=1e-12)


# --- relative degree 2, two parameters: chain perturbations, 4 vertices --------------------------


def chain_model() -> Model:
    x1, x2, u, a, b = sp.symbols("x1 x2 u a b")
    return Model(
        [x1, x2], [u], [x1],
        f=[x2 + a * x1**2, -x1 - b * x2],
        g=[0, 1],
        parameters={a: Uncertain(0.5, 0.25, 0.75), b: Uncertain(1.0, 0.5, 2.0)},
        name="chain",
    )


@pytest.fixture(scope="module")
def chain_case():
    M = chain_model()
    op = M.steady_state(outputs=[1.0])
    lin = M.io_linearize(op)
    return M, op, lin, characterize(lin, op, region=[(0.5, 1.5), (-1.0, 0.0)], samples=1024)


def test_relative_degree_two_chain_perturbation(chain_case):
    M, op, lin, res = chain_case
    np.testing.assert_allclose(op.x, [1.0, -0.5], atol=1e-12)
    assert lin.relative_degrees == (2,)
    x1, x2 = M.states
    a = M.parameter("a")
    P = res.perturbations
    assert P.Delta_alpha.shape == (1, 1) and sp.simplify(P.Delta_alpha[0] - (a - 0.5) * x1**2) == 0
    np.testing.assert_allclose(res.Theta, [[-0.5, 0.5], [-1.0, 0.5]])
    np.testing.assert_allclose(res.A0, [[0, 1], [0, 0]], atol=1e-15)
    np.testing.assert_allclose(res.A_k[0], [[-1, 0], [-1.5, 0]], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.A_k[1], [[0, 0], [-1, 1]], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.B0, [[0], [1]], atol=1e-15)
    # Four vertices in itertools.product order over (low, high) per parameter.
    assert res.n_vertices == 4 and res.parameter_names == ("theta_a", "theta_b")
    for (Ak, _), (ta, tb) in zip(res.vertices, [(-0.5, -1.0), (-0.5, 0.5), (0.5, -1.0), (0.5, 0.5)]):
        np.testing.assert_allclose(Ak, [[-ta, 1], [-1.5 * ta - tb, tb]], rtol=1e-12, atol=1e-15)
    # At an interior θ, A(θ) is the affine combination — exactly, and as the vertices' weights give it.
    th = np.array([0.2, -0.3])
    affine = res.A0 + th[0] * res.A_k[0] + th[1] * res.A_k[1]
    np.testing.assert_allclose(res.A(th), affine, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(UncertainLinearModel.A(res, th), affine, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(affine, [[-0.2, 1], [-0.3 + 0.3, -0.3]], atol=1e-12)


def test_relative_degree_two_identity(chain_case):
    _check_identity(chain_case[3], points=10)
    # Rest: d_1 = Δ_1 − δ_1 (z − z_s) = −0.5 θ_a ((x1 − 1)² + 1): the constant term −θ_a/2 and a quadratic.
    res = chain_case[3]
    np.testing.assert_allclose(res.rest_at([1.0, -0.5], [0.4, 0.0])[0], -0.2, rtol=1e-12)
    np.testing.assert_allclose(res.rest_at([1.5, 0.3], [0.4, -0.7])[0], -0.25, rtol=1e-12)


# --- not affine in θ ---------------------------------------------------------------------------


def square_model() -> Model:
    x, u, p = sp.symbols("x u p")
    return Model([x], [u], [x], f=[-p**2 * x], g=[1], parameters={p: Uncertain(2.0, 1.0, 3.0)}, name="square")


@pytest.fixture(scope="module")
def square_case():
    M = square_model()
    op = M.steady_state(outputs=[1.0])
    return M, op, M.io_linearize(op)


def test_non_affine_affine_method_is_refused(square_case):
    M, op, lin = square_case
    with pytest.raises(InvalidModel, match=r"not affine in θ.*overbound.*multimodel"):
        characterize(lin, op, region=[(0.5, 1.5)], method="affine", samples=256)


def test_non_affine_overbound_contains_every_A(square_case):
    M, op, lin = square_case
    with pytest.warns(CharacterizationWarning, match="not affine"):
        res = characterize(lin, op, region=[(0.5, 1.5)], samples=256)
    assert res.method == "overbound" and not res.affine
    # δ(θ) = 8θ − 4θ² with θ ∈ [−0.5, 0.5]. The θ and θ² directions of a 1 × 1 A are parallel, so
    # they are one generator: ψ = θ − θ²/2 (increasing on Θ: range [−0.625, 0.375], certified),
    # A = 8ψ — 2 vertices, A ∈ [−5, 3], the exact range (a (θ, θ²) box would give [−5, 4]).
    assert len(res.psi) == 1 and res.parameter_names == ("psi1",)
    t = sp.Symbol("theta_p", real=True)
    assert sp.simplify(res.psi[0][1] - (t - t**2 / 2)) == 0
    np.testing.assert_allclose(res.psi[0][2], (-0.625, 0.375), rtol=1e-3)
    assert res.n_vertices == 2 and any(n.startswith("vertex reduction: A(θ), B(θ) vary in 1 independent direction")
                                       for n in res.notes)
    np.testing.assert_allclose(res.A_k[0], [[8.0]])
    verts = res.A_vertices[:, 0, 0]
    np.testing.assert_allclose(sorted(verts), [-5.0, 3.0], rtol=1e-3)
    for th in np.linspace(-0.5, 0.5, 21):
        exact = res.A([th])[0, 0]
        assert exact == pytest.approx(8 * th - 4 * th**2, abs=1e-12)
        assert verts.min() - 1e-12 <= exact <= verts.max() + 1e-12
        np.testing.assert_allclose(res.polytope_coordinates([th]), [th - th**2 / 2], atol=1e-15)
        np.testing.assert_allclose(res.polytope.A(res.polytope_coordinates([th])), res.A([th]), atol=1e-12)
    _check_identity(res, points=6)


def test_non_affine_multimodel_warns_sampled_hull(square_case):
    M, op, lin = square_case
    with pytest.warns(CharacterizationWarning, match="sampled"):
        res = characterize(lin, op, region=[(0.5, 1.5)], method="multimodel", grid=5, samples=256)
    assert res.method == "multimodel" and res.theta_box is None and res.n_vertices == 5
    np.testing.assert_allclose(res.A_vertices[:, 0, 0], [8 * t - 4 * t * t for t in np.linspace(-0.5, 0.5, 5)])
    assert any("not guaranteed" in n for n in res.notes)


# --- bad input ---------------------------------------------------------------------------------


def test_bad_inputs(cstr_case, square_case):
    M, op, lin, res = cstr_case
    x = op.x
    with pytest.raises(InvalidInput, match=r"does not contain the operating point: T_s = 378"):
        characterize(lin, op, region=[(0.1, 0.4), (0.6, 0.8), (380.0, 390.0)])
    with pytest.raises(InvalidInput, match=r"no interval for the state\(s\) \['C_A'\]"):
        characterize(lin, op, region={"C_B": (0.6, 0.8), "T": (370, 390)})
    with pytest.raises(InvalidInput, match="region is required"):
        characterize(lin, op, region=None)
    with pytest.raises(InvalidInput, match=r"low > high"):
        characterize(lin, op, region=[(0.3, 0.2), (0.6, 0.8), (370, 390)])
    with pytest.raises(InvalidInput, match="outside Θ"):
        res.A(0.9)
    with pytest.raises(InvalidInput, match="outside Θ"):
        res.B([-1.0])
    with pytest.raises(InvalidInput, match="method must be"):
        characterize(lin, op, region=res.region, method="exact")
    with pytest.raises(InvalidInput, match="parametrization must be"):
        characterize(lin, op, region=res.region, parametrization="log")
    with pytest.raises(InvalidInput, match="W_d must be"):
        characterize(lin, op, region=res.region, W_d=[1.0, 2.0, 3.0])
    x1, u, p = sp.symbols("x1 u p")
    zero_nominal = Model([x1], [u], [x1], f=[-x1 + p], g=[1], parameters={p: Uncertain(0.0, -1.0, 1.0)})
    zop = zero_nominal.steady_state(outputs=[0.5])
    with pytest.raises(InvalidInput, match="parametrization='absolute'"):
        characterize(zero_nominal.io_linearize(zop), zop, region=[(0, 1)])
    ab = characterize(zero_nominal.io_linearize(zop), zop, region=[(0, 1)], parametrization="absolute", samples=64)
    # p enters only the rest (A, B do not depend on θ): one model, not two equal vertices.
    assert ab.A_k == () and ab.n_vertices == 1 and any("no term linear in theta_p" in n for n in ab.notes)
    np.testing.assert_allclose(ab.rest_at([0.5], [0.7]), [0.7])


def cstr_uncertain_E2() -> Model:
    """The CSTR with A2 fixed at its nominal value and E2 uncertain (±2000 kJ/kmol)."""
    M = cstr.model()
    E2 = sp.Symbol("E2")
    consts = {s: v for s, v in M.constants.items() if s != E2}
    consts[M.parameter("A2")] = 1.2e6
    return Model(M.states, M.inputs, list(M.h), M.f, M.g, parameters={E2: Uncertain(6.5e4, 6.3e4, 6.7e4)},
                 constants=consts, name="cstr_E2")


def test_uncertain_activation_energy_is_overbounded(cstr_case):
    _, op, _, res_A2 = cstr_case
    M = cstr_uncertain_E2()
    lin = M.io_linearize(op)
    with pytest.raises(InvalidModel, match="not affine in θ"):
        characterize(lin, op, region=res_A2.region, method="affine", samples=256)
    with pytest.warns(CharacterizationWarning, match="not affine"):
        res = characterize(lin, op, region=res_A2.region, samples=1024)
    assert res.method == "overbound" and len(res.psi) >= 1
    assert any("exp" in str(expr) for _, expr, _ in res.psi)
    # θ itself has no affine part in A (E2 enters through exp only): the generators are the ψ.
    assert res.n_vertices == 2 ** len(res.psi) and res.parameter_names == tuple(nm for nm, _, _ in res.psi)
    # Every θ maps into the box of the ψ ranges, where the vertices' interpolation is A(θ) exactly.
    for th in np.linspace(*res.Theta[0], 9):
        ext = res.polytope_coordinates([th])
        assert all(lo <= e <= hi for e, (lo, hi) in zip(ext, (b for _, _, b in res.psi)))
        np.testing.assert_allclose(UncertainLinearModel.A(res, ext), res.A([th]), rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(res.polytope.A(ext), res.A([th]), rtol=1e-9, atol=1e-15)
    # Row 2 is still −ΔH2/(ρ C_p) × row 1 (only k2 depends on E2).
    A = res.A([0.02])
    np.testing.assert_allclose(A[1], 5.0e5 / 4200 * A[0], rtol=1e-9)
    _check_identity(res, points=6)


def test_relative_degree_two_W_d_known_maximum(chain_case):
    # d_1 = −θ_a ((x1 − 1)² + 1)/2 and d_2 = −θ_a (x1³ − 3 x1 + 3)/2 − θ_b ((x1 − 1)² + 1)/2 over
    # x1 ∈ [0.5, 1.5], θ_a ∈ [−0.5, 0.5], θ_b ∈ [−1, 0.5]: max |d_1| = 0.3125 (x1 = 0.5 or 1.5),
    # max |d_2| = (0.5·1.875 + 1.25)/2 = 1.09375 at x1 = 1.5, θ = (−0.5, −1).
    res = chain_case[3]
    np.testing.assert_allclose(res.W_d_bound, [0.3125, 1.09375], rtol=1e-9)
    am = res.W_d_argmax[1]
    np.testing.assert_allclose([am["x"][0], *am["theta"]], [1.5, -0.5, -1.0], atol=1e-6)
    assert abs(res.W_d_argmax[0]["x"][0] - 1.0) == pytest.approx(0.5, abs=1e-6)
    assert abs(res.W_d_argmax[0]["theta"][0]) == pytest.approx(0.5, abs=1e-6)
    M, op, lin, _ = chain_case
    padded = characterize(lin, op, region=res.region, samples=256, W_d_margin=0.1)
    np.testing.assert_allclose(padded.W_d_bound, 1.1 * res.W_d_bound, rtol=1e-9)
    assert any("times 1 + 0.1" in n for n in padded.notes)


def test_cstr_heat_sign_flips_row_2_and_vertices_convert_to_control(cstr_case):
    _, op, _, res = cstr_case
    M = cstr.model({"heat_sign": -1.0})  # the physically exothermic form (docs/paper-notes.md)
    op2 = M.steady_state(outputs={M.states[2]: op.x[2]}, inputs={M.inputs[0]: 0.1})
    np.testing.assert_allclose(op2.x, op.x, rtol=1e-9)  # the mass balances do not see the sign
    flipped = characterize(M.io_linearize(op2), op2, region=res.region, W_d=res.W_d_bound)
    np.testing.assert_allclose(flipped.A_k[0][0], res.A_k[0][0], rtol=1e-9)
    np.testing.assert_allclose(flipped.A_k[0][1], -res.A_k[0][1], rtol=1e-9)
    control = pytest.importorskip("control")
    systems = res.to_control()
    assert len(systems) == 2 and all(isinstance(s, control.StateSpace) for s in systems)
    np.testing.assert_allclose(systems[1].A, res.A(0.85), rtol=1e-12)


# --- a larger model: A(θ) against the exact dynamics' derivative --------------------------------


def _A_by_differences(res: CharacterizedModel, th: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """∂ż/∂z at (z_s, η_s) with η held: central differences of the exact dynamics (v = 0) along
    ∂x/∂z_k, Richardson-extrapolated (error O(eps⁴))."""
    lin, x_s = res.lin, np.asarray(res.op.x, dtype=float)
    D = np.linalg.inv(lin.transform_jacobian(x_s))[:, : lin.r]  # ∂x/∂z at fixed η
    params = res.parameters_of(th)
    v0 = np.zeros(lin.model.m)

    def central(k: int, h: float) -> np.ndarray:
        plus = _exact_zdot(lin, params, x_s + h * D[:, k], v0)
        return (plus - _exact_zdot(lin, params, x_s - h * D[:, k], v0)) / (2 * h)

    # Steps of eps in x (∂x/∂z_k may be long: 370 for the ten-state model).
    hs = [eps / max(1.0, float(np.linalg.norm(D[:, k]))) for k in range(lin.r)]
    return np.stack([(4 * central(k, h / 2) - central(k, h)) / 3 for k, h in enumerate(hs)], axis=1)


def test_ten_state_chain_perturbation_through_eta():
    import iolin_models

    M = iolin_models.ten_state()
    op = M.steady_state(outputs=[0.5, 0.2])
    lin = M.io_linearize(op)
    assert lin.relative_degrees == (3, 3) and lin.eta.shape == (4, 1)
    region = [(v - 0.1, v + 0.1) for v in op.x]
    res = characterize(lin, op, region=region, samples=512, starts=1)
    assert res.affine and res.n_vertices == 2
    P = res.perturbations
    # θ sits in f1 only, so Δ on the first chain row is (θ_o − θ) x1 e^{−x1/(1+x7²)} (x7 in η).
    x = M.states
    assert sp.simplify(P.Delta[0] - (1.0 - M.parameter("theta")) * x[0] * sp.exp(-x[0] / (1 + x[6] ** 2))) == 0
    assert P.Delta_alpha.shape == (4, 1)
    for th in (res.Theta[0, 0], 0.3, res.Theta[0, 1]):
        np.testing.assert_allclose(res.A([th]), _A_by_differences(res, np.array([th])), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(res.B([0.3]), lin.B, atol=1e-12)
    _check_identity(res, points=4)


def test_cstr_A_matches_the_exact_dynamics_derivative(cstr_case):
    res = cstr_case[3]
    for th in (-0.8, 0.85):
        np.testing.assert_allclose(res.A([th]), _A_by_differences(res, np.array([th]), eps=1e-3), rtol=1e-6, atol=1e-12)


def test_mixed_parametrization_per_parameter(chain_case):
    M, op, lin, rel = chain_case
    res = characterize(lin, op, region=rel.region, parametrization={"b": "absolute"}, samples=256, starts=0)
    assert res.parametrization == {"a": "relative", "b": "absolute"}
    np.testing.assert_allclose(res.Theta, [[-0.5, 0.5], [-0.5, 1.0]])
    # θ_b,abs = b − 1 = −θ_b,rel, so A_b flips sign; A_a is unchanged.
    np.testing.assert_allclose(res.A_k[0], rel.A_k[0], atol=1e-15)
    np.testing.assert_allclose(res.A_k[1], -rel.A_k[1], atol=1e-15)
    np.testing.assert_allclose(res.theta_of({"a": 0.4, "b": 1.5}), [0.2, 0.5])
    assert res.parameters_of([0.2, 0.5]) == pytest.approx({"a": 0.4, "b": 1.5})
    assert "theta_b ∈ [-0.5, 1] (absolute)" in res.summary()
    with pytest.raises(InvalidInput, match="unknown parameter"):
        characterize(lin, op, region=rel.region, parametrization={"c": "absolute"})
    with pytest.raises(InvalidInput, match="theta_b = 1.5 is outside"):
        res.A([0.0, 1.5])


def test_a_narrow_peak_is_bounded_from_above():
    """δf = θ·exp(−((x − 0.31372)/1e-6)²) on x ∈ [−1, 1], θ ∈ [−1, 1]: the rest peaks at 1 in
    a spike 1e-6 wide that samples miss (the sampled W_d is ≈ 0); the certified one is ≥ 1."""
    x, u, th = sp.symbols("x u th")
    M = Model([x], [u], [x], f=[-x + th * sp.exp(-((x - 0.31372) / 1e-6) ** 2)], g=[1],
              parameters={th: Uncertain(0.0, -1.0, 1.0)})
    op = M.steady_state(outputs={x: 0.0})
    lin = M.io_linearize(op)
    cert = characterize(lin, op, region=[[-1.0, 1.0]], parametrization="absolute")
    samp = characterize(lin, op, region=[[-1.0, 1.0]], parametrization="absolute", bound="sampled", samples=4096)
    assert samp.W_d_bound[0] < 1e-3  # the spike falls between the samples
    assert 1.0 <= cert.W_d_bound[0] <= 1.0 + 1e-3 and cert.W_d_found[0] > 0.999
    assert abs(cert.W_d_argmax[0]["x"][0] - 0.31372) < 1e-5 and abs(cert.W_d_argmax[0]["theta"][0]) == 1.0
    assert any("certified upper bounds" in n for n in cert.notes) and any("estimate from below" in n for n in samp.notes)
    assert "certified upper bound" in cert.summary() and "estimate from samples" in samp.summary()


def test_certified_overbound_ranges_enclose_psi(square_case):
    """The ψ ranges of "overbound" are certified: they enclose ψ(θ) = θ − θ²/2 ∈ [−0.625, 0.375]
    over Θ (never inside it), where the sampled ones are estimates."""
    M, op, lin = square_case
    res = characterize(lin, op, region=[(0.5, 1.5)], method="overbound")
    ((_, expr, (lo, hi)),) = res.psi
    assert -0.625 * (1 + 1e-3) <= lo <= -0.625 and 0.375 <= hi <= 0.375 * (1 + 1e-3)
    assert any("certified by interval branch and bound" in n for n in res.notes)
    samp = characterize(lin, op, region=[(0.5, 1.5)], method="overbound", bound="sampled", samples=256)
    assert any("not guaranteed" in n for n in samp.notes)
