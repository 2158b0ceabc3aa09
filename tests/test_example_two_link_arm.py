"""The two-link planar arm (Spong et al. 2006, ch. 7) through the pipeline: an exact steady
state (ω = 0 exactly, τ = g(q)), β = M(q)⁻¹, Lemma 2 in seconds by a model grid (the overbound
would need 2^14 vertices), and the closed loop against computed torque written in numpy under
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
    assert plant.method == "multimodel" and not plant.affine
    assert any("2^14 = 16384 vertices" in n and "method='auto' took models on a" in n for n in plant.notes), plant.notes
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
