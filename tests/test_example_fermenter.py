"""The continuous fermenter of Henson & Seborg (1992) through the pipeline: the published steady
state, the zero dynamics' eigenvalue against a numpy derivative of the product balance, Lemma 2's
A(θ), B(θ) against central differences of a hand-written right-hand side, the overbound polytope
containing them (six functions of θ in two independent directions: 4 vertices instead of 512), a
design on it certified over Θ, a design on a grid checked afterwards at the overbound's vertices,
and the closed loop against SciPy's solve_ivp."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robustiol import ClosedLoop, characterize, regions, synthesize
from robustiol.errors import InvalidInput
from robustiol.examples import fermenter as fe

T = fe.TABLE
NOMINAL = {k: v[0] for k, v in fe.KINETICS.items()}


def growth(S, P, k):
    return k["mu_m"] * (1 - P / T["P_m"]) * S / (k["K_m"] + S + S**2 / k["K_i"])


def rhs(x, u, k):
    """The balances of Henson & Seborg (1992), the substrate fed as F_S, written out by hand."""
    X, S, P = x
    D, F_S = u
    mu = growth(S, P, k)
    return np.array([-D * X + mu * X, -D * S + F_S - mu * X / T["Y"], -D * P + (T["alpha"] * mu + T["beta"]) * X])


def inner_loop(x, v):
    """u = β_o(x)⁻¹ (v − α_o(x)) for y = (X, S): Ẋ = μ_o X − D X, Ṡ = −μ_o X / Y − D S + F_S."""
    X, S, P = x
    mu = growth(S, P, NOMINAL)
    alpha = np.array([mu * X, -mu * X / T["Y"]])
    beta = np.array([[-X, 0.0], [-S, 1.0]])
    return np.linalg.solve(beta, np.asarray(v) - alpha)


@pytest.fixture(scope="module")
def setup():
    M = fe.model()
    op = M.steady_state(inputs={"D": T["D"], "F_S": T["D"] * T["S_f"]}, guess=[6.0, 5.0, 19.0])
    x = op.x
    region = {"X": (x[0] - 0.3, x[0] + 0.3), "S": (x[1] - 0.3, x[1] + 0.3), "P": (x[2] - 1.0, x[2] + 1.0)}
    return M, op, M.io_linearize(op), region


def test_the_published_steady_state_and_minimum_phase(setup):
    M, op, lin, _ = setup
    np.testing.assert_allclose(op.x, fe.STEADY_STATE, rtol=5e-3)  # the paper prints 6.0, 5.0, 19.14
    np.testing.assert_allclose(rhs(op.x, op.u, NOMINAL), 0.0, atol=1e-12)
    assert lin.relative_degrees == (1, 1)
    # Zero dynamics: X, S held at x_s forces D = μ(S_s, P) (Ẋ = 0), leaving
    # Ṗ = φ(P) = −μ(S_s, P) P + (α μ(S_s, P) + β) X_s; its eigenvalue is φ'(P_s).
    Xs, Ss, Ps = op.x

    def phi(P):
        mu = growth(Ss, P, NOMINAL)
        return -mu * P + (T["alpha"] * mu + T["beta"]) * Xs

    h = 1e-4
    slope = (phi(Ps + h) - phi(Ps - h)) / (2 * h)
    mp = lin.is_minimum_phase(op)
    assert mp.minimum_phase
    np.testing.assert_allclose(np.real(mp.eigenvalues), [slope], rtol=1e-7)


def test_lemma_2_against_central_differences_and_inside_the_overbound(setup):
    M, op, lin, region = setup
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-affine: overbounded
        plant = characterize(lin, op, region=region)
    assert plant.method == "overbound" and plant.bound == "certified" and len(plant.psi) == 2
    assert plant.n_vertices == 4
    assert any("vary in 2 independent directions, not 9: 2^2 = 4 vertices instead of 2^9" in n for n in plant.notes)
    rng = np.random.default_rng(0)
    box = np.asarray(plant.Theta)
    x_s = op.x
    u_s = inner_loop(x_s, np.zeros(2))
    for th in rng.uniform(box[:, 0], box[:, 1], (4, 3)):
        k = plant.parameters_of(th)
        # ż = (Ẋ, Ṡ) of the true plant under the nominal inner loop; z = (X, S), η = P held.
        def zdot(z, v):
            x = np.array([z[0], z[1], x_s[2]])
            return rhs(x, inner_loop(x, v), k)[:2]
        h = 1e-6
        A = np.column_stack([(zdot(x_s[:2] + h * e, np.zeros(2)) - zdot(x_s[:2] - h * e, np.zeros(2))) / (2 * h)
                             for e in np.eye(2)])
        B = np.column_stack([(zdot(x_s[:2], h * e) - zdot(x_s[:2], -h * e)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(plant.A(th), A, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(plant.B(th), B, rtol=1e-7, atol=1e-9)
        # The overbound contains it: each generator's function ψ_g(θ) within its certified range,
        # and A(θ) = A0 + Σ ψ_g(θ) A_g exactly.
        ext = []
        for name, expr, (lo, hi) in plant.psi:
            val = float(expr.subs(dict(zip(plant.theta, th))))
            assert lo <= val <= hi
            ext.append(val)
        np.testing.assert_allclose(ext, plant.polytope_coordinates(th), rtol=1e-14)
        A_aff = plant.A0 + sum(t * a for t, a in zip(ext, plant.A_k))
        np.testing.assert_allclose(A_aff, plant.A(th), rtol=1e-10, atol=1e-12)
    assert np.all(plant.W_d_bound >= plant.W_d_found)


def test_designs_on_the_overbound_and_on_a_grid_checked_at_it(setup):
    M, op, lin, region = setup
    reg = regions.VerticalStrip(-2.0, -0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        over = characterize(lin, op, region=region)
        grid = characterize(lin, op, region=region, method="multimodel", grid=4)
    t0 = time.perf_counter()
    design = synthesize(over, region=reg)  # on the 4 vertices: certified for every θ in Θ
    assert time.perf_counter() - t0 < 60.0
    assert design.verification.passed and design.verification.box_check is None
    assert grid.n_vertices == 4 ** 3
    bm = grid.box_models
    assert bm.kind == "certified" and bm.n_models == 4
    np.testing.assert_allclose(bm.A, over.A_vertices, rtol=1e-12)  # the same overbound's vertices
    on_grid = synthesize(grid, region=reg)
    box = on_grid.verification.box_check
    assert box is not None and box.kind == "certified" and box.n_models == 4
    assert box.sentence() in on_grid.verification.notes and box.sentence() in on_grid.summary()
    # The verdict is the certificate's at those models, re-derived here by the region LMI itself:
    # L ⊗ X + M ⊗ (A_k + B_k K) X + (…)ᵀ ≺ 0 for the strip, at every overbound vertex.
    X, K = on_grid.X_certified, on_grid.K
    worst = max(np.linalg.eigvalsh(reg.lmi(a + b @ K, X))[-1] for a, b in zip(bm.A, bm.B))
    if box.passed:
        assert worst < 0.0
    else:
        assert worst >= 0.0 or any("region" not in f for f in box.failures)


def test_the_closed_loop_against_solve_ivp(setup):
    M, op, lin, _ = setup
    cl = ClosedLoop(lin, op, -0.5)  # both chains' poles at −0.5 1/h
    k = {"mu_m": 0.45, "K_m": 1.4, "K_i": 19.0}
    x0 = op.x + np.array([0.2, -0.25, 0.5])
    t = np.linspace(0.0, 20.0, 21)
    tr = cl.simulate(x0, t, theta=k, rtol=1e-10, atol=1e-12)
    z_s = op.x[:2]

    def loop(_t, x):
        return rhs(x, inner_loop(x, cl.K @ (x[:2] - z_s)), k)

    ref = solve_ivp(loop, (0.0, 20.0), x0, t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(tr.x, ref.y.T, rtol=1e-7, atol=1e-8)
