"""The second worked example (robustiol.examples.two_mass) end to end, with answers computed here:
the operating point by hand, B(θ) = β(θ) β_o⁻¹ at the vertices, the closed loop's rest point
under mismatch from the plant equations (fsolve), not from the package."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import fsolve

pytest.importorskip("cvxpy")

from robustiol.examples import two_mass as ex

C = ex.CONSTANTS


@pytest.fixture(scope="module")
def res():
    return ex.run(samples=1024)


def _alpha(x1: float, x2: float) -> np.ndarray:
    """L_f² h at rest (v₁ = v₂ = 0)."""
    return np.array([-C["k1"] * x1 - C["k3"] * x1**3 + C["kc"] * (x2 - x1), -C["k2"] * x2 - C["kc"] * (x2 - x1)])


def _beta(b1: float, b2: float) -> np.ndarray:
    return np.array([[b1, 0.0], [C["eps"] * b1, b2]])


def test_pipeline_stages(res):
    assert res.lin.relative_degrees == (2, 2)
    ys = np.array(ex.SET_POINT)
    u_s = np.linalg.solve(_beta(1.0, 1.0), -_alpha(*ys))
    np.testing.assert_allclose(res.op.x, [ys[0], 0.0, ys[1], 0.0], atol=1e-12)
    np.testing.assert_allclose(res.op.u, u_s, rtol=1e-10)
    np.testing.assert_allclose(res.op.u, [0.9125, -0.9325], rtol=1e-12)


def test_input_uncertainty_gives_B_of_theta(res):
    plant = res.plant
    assert plant.affine and plant.n_vertices == 4
    Bo_inv = np.linalg.inv(_beta(1.0, 1.0))
    expected = [_beta(b1, b2) @ Bo_inv for b1, b2 in itertools.product((0.7, 1.3), (0.8, 1.2))]
    got = [B[[1, 3]] for _, B in plant.vertices]  # rows of the chain ends (z = x1, v1, x2, v2)
    for E in expected:  # vertex order is the package's: match as a set
        assert any(np.allclose(E, G, atol=1e-12) for G in got), (E, got)
    for _, B in plant.vertices:
        np.testing.assert_array_equal(B[[0, 2]], 0.0)
    assert np.all(np.diag(plant.W_d)[[1, 3]] > 0)


def test_design_verified(res):
    d = res.design
    assert d.verification.passed
    for A, B in d.plant.vertices:
        assert np.all(np.linalg.eigvals(A + B @ d.K).real < -1.0)


def test_simulations_rest_where_the_plant_equations_say(res):
    K = res.design.K
    ys = np.array(ex.SET_POINT)
    tr = res.trajectories["robust, nominal"]
    assert tr.status == "ok"
    np.testing.assert_allclose(tr.y[-1], ys, atol=1e-6)  # exact linearization at the nominal θ
    for label, (b1, b2) in (("corner (0.7, 0.8)", (0.7, 0.8)), ("corner (1.3, 1.2)", (1.3, 1.2))):
        # at rest: α(x) + β(θ) β_o⁻¹ (v − α_o(x)) = 0 with v = K (z − z_s), z = (x1, 0, x2, 0)
        G = _beta(b1, b2) @ np.linalg.inv(_beta(1.0, 1.0))

        def rest(y: np.ndarray) -> np.ndarray:
            a = _alpha(*y)
            v = K[:, [0, 2]] @ (y - ys)
            return a + G @ (v - a)

        y_rest = fsolve(rest, ys, xtol=1e-13)
        for design in ("robust", "conventional"):
            tr = res.trajectories[f"{design}, {label}"]
            assert tr.status == "ok"
        np.testing.assert_allclose(res.trajectories[f"robust, {label}"].y[-1], y_rest, atol=2e-4)
        assert np.abs(y_rest - ys).max() > 1e-2  # mismatch leaves a real offset


def test_montecarlo(res):
    for study in (res.study, res.study_conventional):
        assert study.n == 1024 and study.fraction_ok() == 1.0
    ise_r = res.study.metrics["ise"].sum(axis=1)
    ise_c = res.study_conventional.metrics["ise"].sum(axis=1)
    assert np.median(ise_r) < np.median(ise_c) and ise_r.max() < ise_c.max()
    assert "fraction ok 1.0000" in res.summary()
