"""The quadruple tank (Johansson 2000) through the pipeline, checked independently: the steady
state in closed form, the zero dynamics against the transmission zeros of a finite-difference
linearization of a hand-written right-hand side, Lemma 2's A(θ) affine in the outlet areas (4
vertices, the exact √2 of √(2gh) evaluated), the non-minimum-phase setting refused, and the
closed loop against the same loop written in numpy under SciPy's solve_ivp."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from robustiol import ClosedLoop, characterize, regions, synthesize
from robustiol.errors import InvalidInput, InvalidModel
from robustiol.examples import quadtank as q

T1 = q.TABLE_1


def rhs(h, v, a1, a2, setting):
    """Eq. (1) of Johansson (2000), written out by hand."""
    s = q.SETTINGS[setting]
    (k1, k2), (g1, g2) = s["k"], s["gamma"]
    r = lambda a, x: a * math.sqrt(2 * T1["g"] * max(x, 0.0))  # noqa: E731
    return np.array([
        (-r(a1, h[0]) + r(T1["a3"], h[2]) + g1 * k1 * v[0]) / T1["A1"],
        (-r(a2, h[1]) + r(T1["a4"], h[3]) + g2 * k2 * v[1]) / T1["A2"],
        (-r(T1["a3"], h[2]) + (1 - g2) * k2 * v[1]) / T1["A3"],
        (-r(T1["a4"], h[3]) + (1 - g1) * k1 * v[0]) / T1["A4"],
    ])


def closed_form_steady_state(setting):
    """h₃, h₄ from the upper tanks' balances, then h₁, h₂ from the lower ones (v = v⁰)."""
    s = q.SETTINGS[setting]
    (k1, k2), (g1, g2), (v1, v2) = s["k"], s["gamma"], s["v"]
    c = math.sqrt(2 * T1["g"])
    h3 = ((1 - g2) * k2 * v2 / (T1["a3"] * c)) ** 2
    h4 = ((1 - g1) * k1 * v1 / (T1["a4"] * c)) ** 2
    h1 = ((T1["a3"] * c * math.sqrt(h3) + g1 * k1 * v1) / (T1["a1"] * c)) ** 2
    h2 = ((T1["a4"] * c * math.sqrt(h4) + g2 * k2 * v2) / (T1["a2"] * c)) ** 2
    return np.array([h1, h2, h3, h4])


@pytest.fixture(scope="module", params=["P-", "P+"])
def setup(request):
    st = request.param
    M = q.model(st)
    v = q.SETTINGS[st]["v"]
    op = M.steady_state(inputs={"v1": v[0], "v2": v[1]}, guess=list(q.SETTINGS[st]["h"]))
    return st, M, op, M.io_linearize(op)


def test_the_steady_state_is_the_closed_form(setup):
    st, M, op, lin = setup
    np.testing.assert_allclose(op.x, closed_form_steady_state(st), rtol=1e-10)
    np.testing.assert_allclose(rhs(op.x, op.u, T1["a1"], T1["a2"], st), 0.0, atol=1e-12)


def test_the_zero_dynamics_are_the_transmission_zeros(setup):
    """Relative degree (1, 1): the eigenvalues of the zero dynamics are the finite generalized
    eigenvalues of the Rosenbrock pencil [[A − sI, B], [C, 0]] of the linearization."""
    st, M, op, lin = setup
    h, v = op.x, op.u
    eps = 1e-6
    A = np.column_stack([(rhs(h + eps * e, v, T1["a1"], T1["a2"], st) - rhs(h - eps * e, v, T1["a1"], T1["a2"], st)) / (2 * eps)
                         for e in np.eye(4)])
    B = np.column_stack([(rhs(h, v + eps * e, T1["a1"], T1["a2"], st) - rhs(h, v - eps * e, T1["a1"], T1["a2"], st)) / (2 * eps)
                         for e in np.eye(2)])
    C = np.eye(4)[:2]
    P = np.block([[A, B], [C, np.zeros((2, 2))]])
    E = np.block([[np.eye(4), np.zeros((4, 2))], [np.zeros((2, 6))]])
    w = scipy.linalg.eigvals(P, E)
    zeros = np.sort(w[np.isfinite(w)].real)
    mp = lin.is_minimum_phase(op)
    np.testing.assert_allclose(np.sort(mp.eigenvalues.real), zeros, rtol=1e-6)
    assert mp.minimum_phase is (st == "P-")  # γ₁ + γ₂ = 1.3 > 1 (P₋), 0.77 < 1 (P₊)


def test_lemma_2_is_affine_in_the_outlet_areas_with_four_vertices(setup):
    st, M, op, lin = setup
    region = {s.name: (0.9 * x, 1.1 * x) for s, x in zip(M.states, op.x)}
    if st == "P+":
        with pytest.raises(InvalidModel, match=r"characterize: .*non-minimum phase.*0\.01276.*allow_non_minimum_phase=True"):
            characterize(lin, op, region=region, bound="sampled")
        plant = characterize(lin, op, region=region, bound="sampled", allow_non_minimum_phase=True)
        with pytest.raises(InvalidModel, match="synthesize: .*non-minimum phase"):
            synthesize(plant, region=regions.HalfPlane(0.05))
    else:
        plant = characterize(lin, op, region=region, bound="sampled")
    assert plant.affine and plant.nonaffine == () and plant.n_vertices == 4
    # A(θ) = A0 + θ₁ A₁ + θ₂ A₂ with θ_k = (a_k,o − a_k)/a_k,o (eq. 67): with the nominal inner
    # loop in z = (h₁, h₂), θ_k moves only A[k, k], by θ_k times the slope of tank k's outflow
    # a_k,o √(2g) / (2 √h_k) / A_k (the hand-written derivative of the rhs).
    dA = [plant.A(np.array(t)) - plant.A(np.zeros(2)) for t in ((0.1, 0.0), (0.0, 0.1))]
    c = math.sqrt(2 * T1["g"])
    for i, d in enumerate(dA):  # θ_i = 0.1: a_i is 10 % smaller, its outflow's slope too
        slope = T1[f"a{i + 1}"] * c / (2 * math.sqrt(op.x[i])) / T1[f"A{i + 1}"]
        expect = np.zeros((2, 2))
        expect[i, i] = 0.1 * slope
        np.testing.assert_allclose(d, expect, rtol=1e-9, atol=1e-15)


def test_the_closed_loop_is_the_loop_written_in_numpy(setup):
    st, M, op, lin = setup
    if st == "P+":
        with pytest.raises(InvalidModel, match="ClosedLoop: .*non-minimum phase"):
            ClosedLoop(lin, op, -0.05)
        return
    cl = ClosedLoop(lin, op, -0.05)  # outer poles at −0.05 1/s per level
    a1, a2 = 0.95 * T1["a1"], 1.08 * T1["a2"]  # a mismatch inside the ±10 % box
    h0 = op.x + np.array([1.0, -0.5, 0.2, 0.1])
    t = np.linspace(0.0, 300.0, 31)
    tr = cl.simulate(h0, t, theta={"a1": a1, "a2": a2}, rtol=1e-10, atol=1e-12)
    s = q.SETTINGS[st]
    (k1, k2), (g1, g2) = s["k"], s["gamma"]
    beta = np.diag([g1 * k1 / T1["A1"], g2 * k2 / T1["A2"]])

    def loop(_t, h):
        alpha = rhs(h, np.zeros(2), T1["a1"], T1["a2"], st)[:2]  # L_f h at the nominal θ
        v = -0.05 * (h[:2] - op.x[:2])
        u = np.linalg.solve(beta, v - alpha)
        return rhs(h, u, a1, a2, st)

    ref = solve_ivp(loop, (0.0, 300.0), h0, t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(tr.x, ref.y.T, rtol=1e-7, atol=1e-8)


def test_pump_voltages_in_volts_trade_against_speed():
    """Designed in the plant's units (input_weights in 1/V): the design on v (the paper's channel,
    input_weights="outer") asks the pumps for −19…26 V; a weight of 1/V — the default, unit
    weights — keeps them within −0.1…6 V and the loop slows down: the expected trade-off,
    monotone in the weight."""
    M = q.model("P-")
    v = q.SETTINGS["P-"]["v"]
    op = M.steady_state(inputs={"v1": v[0], "v2": v[1]}, guess=list(q.SETTINGS["P-"]["h"]))
    lin = M.io_linearize(op)
    plant = characterize(lin, op, region={s.name: (0.9 * x, 1.1 * x) for s, x in zip(M.states, op.x)}, bound="sampled")
    t = np.linspace(0.0, 600.0, 1201)
    h0 = op.x + np.array([1.0, -1.0, 0.0, 0.0])
    peak, settle = [], []
    for w in (0.1, 0.3, 1.0):  # 1/V
        d = synthesize(plant, region=regions.HalfPlane(0.005), input_weights={"v1": w, "v2": w})
        tr = ClosedLoop(lin, op, d.K).simulate(h0, t)
        dev = np.abs(tr.y[:, 0] - op.y[0])
        peak.append(float(np.max(np.abs(tr.u - op.u))))
        settle.append(float(t[np.flatnonzero(dev > 0.02 * dev[0])[-1]]))
    assert peak[0] > peak[1] > peak[2] and settle[0] < settle[1] < settle[2], (peak, settle)
    assert peak[2] < 3.5  # within ±3.5 V of the 3 V operating point at 1/V
    default = synthesize(plant, region=regions.HalfPlane(0.005))
    np.testing.assert_allclose(default.K, d.K, rtol=1e-9, atol=1e-12)  # unit weights: the 1/V design
    np.testing.assert_allclose(default.channels[0]["D22"], d.channels[0]["D22"], rtol=0, atol=0)
    assert default.verification.notes[0].startswith("H2 channel: z and the physical inputs u − u_s ≈ β_o(x_s)⁻¹ v "
                                                    "with unit weights (1 per unit of v1, v2)")
    outer = synthesize(plant, region=regions.HalfPlane(0.005), input_weights="outer")
    np.testing.assert_array_equal(outer.channels[0]["D22"], np.vstack([np.zeros((2, 2)), np.eye(2)]))
    tr = ClosedLoop(lin, op, outer.K).simulate(h0, t)
    assert float(np.max(np.abs(tr.u - op.u))) > 20.0  # the design on v: −19…26 V
    with pytest.raises(InvalidInput, match="input_weights must be None, 'physical', 'outer'"):
        synthesize(plant, region=regions.HalfPlane(0.005), input_weights="volts")
