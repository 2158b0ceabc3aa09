"""Models as users write them: float noise in Lemma 2, the vertex guard, exact zeros in steady
states (issue: models as users write them)."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
import sympy as sp

from robustiol import Model, characterize, synthesize
from robustiol.errors import InvalidInput
from robustiol.parameters import Uncertain

x, u, p, k = sp.symbols("x u p k")


def _noisy(noise: float) -> tuple:
    """ẋ = −p x + noise·sin(p)·x + u, y = x, p ∈ [0.8, 1.2]: A(θ) = −p + noise·sin(p), affine in
    θ but for a term of size `noise` (as float cancellations leave them)."""
    M = Model([x], [u], [x], [-p * x + noise * sp.sin(p) * x], [[1]], parameters={p: Uncertain(1.0, 0.8, 1.2)})
    op = M.steady_state(inputs={"u": 0.5})
    return M.io_linearize(op), op


def test_float_noise_is_dropped_and_reported():
    lin, op = _noisy(1e-20)
    plant = characterize(lin, op, region={"x": (0.0, 1.0)}, bound="sampled")
    assert plant.affine and plant.n_vertices == 2
    note = [n for n in plant.notes if n.startswith("float noise")]
    assert len(note) == 1 and "1 term(s)" in note[0] and "noise_tol = 1e-12" in note[0] and "sin" in note[0]
    # noise_tol=0 keeps every term: A(θ) is then not affine, its sin(p) term a ψ (merged with θ's
    # own direction, the 1 × 1 A having only one: 2 vertices, the range of θ − 1e-20·sin(p)/p_o…).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kept = characterize(lin, op, region={"x": (0.0, 1.0)}, bound="sampled", noise_tol=0.0)
    assert not kept.affine and kept.n_vertices == 2
    assert len(kept.psi) == 1 and "sin" in str(kept.psi[0][1])


def test_a_real_nonlinear_term_is_not_noise():
    lin, op = _noisy(1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = characterize(lin, op, region={"x": (0.0, 1.0)}, bound="sampled")
    assert not plant.affine and plant.n_vertices == 2 and "sin" in str(plant.psi[0][1])
    assert not [n for n in plant.notes if n.startswith("float noise")]


def test_the_vertex_guard_stops_before_enumerating(cstr_setup):
    s = cstr_setup
    t0 = time.perf_counter()
    with pytest.raises(InvalidInput, match=r"has 2 vertices, more than max_vertices = 1: a synthesis over them would take "
                                           r"roughly .* s and .* GiB \(an estimate\)\. Instead: method='multimodel'.*max_vertices=2"):
        characterize(s.lin, s.op, region=s.region, bound="sampled", max_vertices=1)
    assert time.perf_counter() - t0 < 5.0
    plant = characterize(s.lin, s.op, region=s.region, bound="sampled")
    with pytest.raises(InvalidInput, match=r"the plant has 2 vertices, more than max_vertices = 1"):
        synthesize(plant, max_vertices=1)
    with pytest.raises(InvalidInput, match="a 5\\^1 grid of models has 5 vertices"):
        characterize(s.lin, s.op, region=s.region, bound="sampled", method="multimodel", max_vertices=4)


def test_steady_state_gives_exact_zeros_where_an_equation_forces_them():
    """q̇ = w forces w = 0 at every steady state: the solver's last digits there are not kept
    (they would seed float noise in Lemma 2)."""
    q, w = sp.symbols("q w")
    M = Model([q, w], [u], [q], [w, -4 * sp.sin(q) - 0.3 * w], [[0], [1]], name="pendulum")
    for guess in ([0.4, 0.3], [0.6, -1e-3], [0.5, 2.0]):
        op = M.steady_state(outputs={"q": 0.5}, guess=guess)
        assert op.x[1] == 0.0 and not np.signbit(op.x[1])
        np.testing.assert_allclose(op.u, [4 * np.sin(0.5)], rtol=1e-12)


def test_poles_on_the_region_boundary_within_tolerance_are_accepted_and_said():
    """A pole 1e-9 outside a strip edge of −0.2 (the solver's accuracy) is on the boundary, not
    a failure; 1e-3 outside is a failure. verify() of a hand-edited K shows both."""
    import dataclasses

    from robustiol import UncertainLinearModel, regions
    from robustiol.synthesis import POLE_TOL, verify

    plant = UncertainLinearModel.from_vertices([np.array([[0.0]]), np.array([[0.1]])], [np.eye(1)] * 2, W_d=np.eye(1))
    d = synthesize(plant, region=regions.VerticalStrip(-3.0, -0.2))
    for miss, accepted in ((1e-9, True), (1e-3, False)):
        # the slower vertex (A = 0.1) at −0.2 + miss: just outside the strip's right edge
        K = np.array([[-0.3 + miss]])
        v = verify(dataclasses.replace(d, K=K))
        pole = 0.1 + K[0, 0]
        assert abs(pole - (-0.2 + miss)) < 1e-15
        outside = [f for f in v.failures if "has poles outside the region" in f]
        if accepted:
            assert not outside and any("on the region's boundary" in n and f"{POLE_TOL:g}" in n for n in v.notes), v.notes
        else:
            assert outside and not v.notes


@pytest.mark.parametrize("failure", [
    "vertex 0 has poles outside the region HalfPlane(11): [(-10.99999999+0j)]",
    "LMI family 'region' (pole-region) at vertex 0 is violated at the solver's point by 2.11e-07",
    "certificate: the region LMI of HalfPlane(alpha=11) at vertex 0 does not hold with the returned (X, K)",
])
def test_a_design_failing_only_on_the_boundary_is_solved_again_with_a_larger_margin(monkeypatch, cstr_setup, failure):
    """The retry of synthesize: when every failure is about the pole region (poles outside it, or
    its LMI at the solver's point or in the certificate), it solves once more with 100× the
    margin and says so (the first verification is made to fail here); any other failure is
    raised."""
    import sys

    S = sys.modules["robustiol.synthesis"]
    from robustiol import regions

    real, calls = S._verify, []

    def first_fails(*args, **kwargs):
        v = real(*args, **kwargs)
        calls.append(v)
        if len(calls) == 1:
            v.failures.append(failure)
        return v

    monkeypatch.setattr(S, "_verify", first_fails)
    plant = characterize(cstr_setup.lin, cstr_setup.op, region=cstr_setup.region, bound="sampled")
    d = synthesize(plant, region=regions.HalfPlane(11.0))
    assert len(calls) == 2 and d.verification.passed
    assert any("solved again with margin 1e-05" in n for n in d.verification.notes), d.verification.notes
    # A margin the caller chose is not second-guessed: the failure is raised.
    calls.clear()
    with pytest.raises(S.InfeasibleDesign, match="failed its own verification"):
        synthesize(plant, region=regions.HalfPlane(11.0), margin=1e-7)


def test_vertex_reduction_and_the_guard_on_a_three_parameter_rational_model():
    """A fermenter with Haldane kinetics and product inhibition, μ_max, K_s, Y_xs uncertain: A(θ),
    B(θ) hold 8 nonlinear functions ψ of θ besides the 3 θ's — an overbound box of 2^11 = 2048
    vertices. But they vary in 4 independent directions only (no θ enters linearly; the ψ come in
    parallel groups), so the reduced overbound has 16 vertices: each merged group one function
    with its own range, the polytope still containing every A(θ), B(θ). The guard still stops
    what is too large, in well under 5 s, with the count, the cost estimate and the alternatives."""
    X, S, P, D, Sf = sp.symbols("X S P D S_f")
    mu, Ks, Y = sp.symbols("mu_max K_s Y_xs")
    rate = mu * S / (Ks + S + S**2 / 10.0) * (1 - P / 50.0)
    M = Model([X, S, P], [D, Sf], [X, S], [rate * X, -rate * X / Y, (2.2 * rate + 0.2) * X],
              [[-X, 0], [-S, 1], [-P, 0]],
              parameters={mu: Uncertain(0.5, 0.4, 0.6), Ks: Uncertain(1.0, 0.8, 1.2), Y: Uncertain(0.4, 0.35, 0.45)})
    op = M.steady_state(outputs={X: 2.0, S: 1.0}, guess=[2.0, 1.0, 10.0])
    lin = M.io_linearize(op)
    x = op.x
    region = {"X": (x[0] - 0.1, x[0] + 0.1), "S": (x[1] - 0.1, x[1] + 0.1), "P": (x[2] - 1, x[2] + 1)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the non-affinity warning
        plant = characterize(lin, op, region=region, bound="sampled", samples=512)
    assert plant.method == "overbound" and plant.n_vertices == 16 and len(plant.psi) == 4
    assert any("vertex reduction: A(θ), B(θ) vary in 4 independent directions, not 11: 2^4 = 16 vertices instead "
               "of 2^11 (A(θ), B(θ) have no term linear in theta_mu_max, theta_K_s, theta_Y_xs)" in n for n in plant.notes)
    rng = np.random.default_rng(1)
    box = np.asarray(plant.Theta)
    for th in rng.uniform(box[:, 0], box[:, 1], (20, 3)):
        c = plant.polytope_coordinates(th)
        assert np.all(c >= plant.theta_box[:, 0]) and np.all(c <= plant.theta_box[:, 1])
        np.testing.assert_allclose(plant.polytope.A(c), plant.A(th), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(plant.polytope.B(c), plant.B(th), rtol=1e-9, atol=1e-12)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InvalidInput, match=r"\(3 parameters and 8 nonlinear functions ψ of θ: .*\) has 16 vertices, "
                                               r"more than max_vertices = 8: a synthesis over them would take roughly "
                                               r".* \(an estimate\)\. Instead: method='multimodel' with grid=2"):
            characterize(lin, op, region=region, bound="sampled", max_vertices=8, method="overbound")
    assert time.perf_counter() - t0 < 5.0
    # method="auto" takes a grid of models instead, says so, and a design on it is checked at the
    # 16 overbound vertices afterwards.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = characterize(lin, op, region=region, bound="sampled", samples=512, max_vertices=8)
    assert grid.method == "multimodel" and grid.n_vertices == 2**3
    assert any("overbounding them would take 16 vertices (more than max_vertices = 8), so method='auto' took models "
               "on a 2^3 grid" in n for n in grid.notes), grid.notes
    assert grid.box_models.n_models == 16 and grid.box_models.kind == "sampled"  # ψ ranges sampled here


def test_designs_in_the_plants_units_trade_speed_for_heat_duty(cstr_setup):
    """input_weights penalizes the physical inputs u − u_s ≈ β_o(x_s)⁻¹ v: on the CSTR a heavier
    weight on the heat duty Q gives a slower temperature loop that asks for less heat."""
    from robustiol import ClosedLoop, regions
    from robustiol.examples import cstr

    s = cstr_setup
    plant = characterize(s.lin, s.op, region=s.region, bound="sampled")
    t = np.linspace(0.0, 10.0, 401)
    effort, settle = [], []
    for wq in (1 / 1000, 1 / 300, 1 / 100):
        d = synthesize(plant, objective="h2", region=regions.HalfPlane(0.5), input_weights={"Q": wq, s.M.inputs[0]: 20.0})
        assert d.verification.passed
        tr = ClosedLoop(s.lin, s.op, d.K).simulate(cstr.X0_FIG3, t)
        dev = np.abs(tr.y[:, 1] - s.op.y[1])
        effort.append(float(np.max(np.abs(tr.u[:, 1] - s.op.u[1]))))
        settle.append(float(t[np.flatnonzero(dev > 0.02 * dev[0])[-1]]))
    assert effort[0] > effort[1] > effort[2] and settle[0] < settle[1] < settle[2], (effort, settle)
    # The channel is D22 = [0; diag(w) β_o(x_s)⁻¹]: checked on the design's own channels.
    w = np.array([20.0, 1 / 100])
    np.testing.assert_allclose(d.channels[0]["D22"][plant.n:], np.diag(w) @ np.linalg.inv(s.lin.beta_at(s.op.x)), rtol=1e-14)
    with pytest.raises(InvalidInput, match=r"input_weights: 'P' is not one of \['F_V', 'Q'\]"):
        synthesize(plant, objective="h2", input_weights={"P": 1.0})
    with pytest.raises(InvalidInput, match="input_weights or channels\\['D22'\\]"):
        synthesize(plant, objective="h2", input_weights=[1.0, 1.0], channels={"D22": np.zeros((5, 2))})


def test_numeric_lemma_2_on_an_affine_model_gives_the_symbolic_vertices():
    """The quadruple tank (P−) through lemma2="numeric": A(θ), B(θ) from the tape are judged
    affine by the fit (the symbolic split proves they are), the 4 box vertices and A0, A_k equal
    the symbolic ones, a certified W_d falls back to a sampled one with a warning, and the
    overbound (which needs ψ(θ) as expressions) is refused."""
    from robustiol.errors import InvalidModel
    from robustiol.examples import quadtank as q
    from robustiol.uncertainty import CharacterizationWarning

    M = q.model("P-")
    s = q.SETTINGS["P-"]
    op = M.steady_state(inputs={"v1": s["v"][0], "v2": s["v"][1]}, guess=list(s["h"]))
    lin = M.io_linearize(op)
    region = {st.name: (0.9 * xv, 1.1 * xv) for st, xv in zip(M.states, op.x)}
    # starts=0: W_d is the largest of the same Sobol samples on both paths (no local search whose
    # stopping point depends on rounding).
    sym = characterize(lin, op, region=region, bound="sampled", samples=256, starts=0, lemma2="symbolic")
    with pytest.warns(CharacterizationWarning, match="W_d is sampled .* not certified; lemma2='symbolic' certifies it"):
        num = characterize(lin, op, region=region, samples=256, starts=0, lemma2="numeric")
    assert num.bound == "sampled" and num.affine and num.method == "affine" and num.n_vertices == 4
    assert any("judged affine in θ — an affine fit reproduces them at 69 points" in n for n in num.notes), num.notes
    np.testing.assert_allclose(np.array(num.A_vertices), np.array(sym.A_vertices), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(np.array(num.B_vertices), np.array(sym.B_vertices), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(num.A0, sym.A0, rtol=1e-10, atol=1e-14)
    for a, b in zip(num.A_k, sym.A_k):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(num.W_d_bound, sym.W_d_bound, rtol=1e-12)
    assert "evaluated numerically from the tape" in num.summary()
    with pytest.raises(InvalidInput, match="method='overbound' needs the nonlinear functions ψ"):
        characterize(lin, op, region=region, bound="sampled", method="overbound", lemma2="numeric")
    with pytest.raises(InvalidInput, match="lemma2 must be one of"):
        characterize(lin, op, region=region, bound="sampled", lemma2="fast")
    # A non-affine model through the numeric path: method="affine" is refused with the fit's miss.
    xx, uu, pp = sp.symbols("xx uu pp")
    Mn = Model([xx], [uu], [xx], [-sp.exp(pp) * xx], [[1]], parameters={pp: Uncertain(1.0, 0.5, 1.5)})
    opn = Mn.steady_state(inputs={"uu": 0.5})
    with pytest.raises(InvalidModel, match=r"an affine fit misses A\(θ\), B\(θ\) at 67 points .*"
                       r"Use method='multimodel' .* or lemma2='symbolic' with method='overbound'"):
        characterize(Mn.io_linearize(opn), opn, region=[(0.0, 1.0)], bound="sampled", method="affine", lemma2="numeric")


def test_characterize_reports_progress():
    """progress= takes a callback (done, total): over the A, B entries split and the certified
    bounds (r channels and r·m input-rest entries)."""
    lin, op = _noisy(0.0)
    calls = []
    characterize(lin, op, region=[(0.0, 1.0)], progress=lambda d, t: calls.append((d, t)))
    assert calls[:2] == [(1, 2), (2, 2)]  # A (1×1) and B (1×1)
    assert calls[2:] == [(1, 2), (2, 2)]  # W_d's channel, then its input rest


def test_output_weights_scale_the_performance_outputs(cstr_setup):
    """output_weights multiplies each output's chain rows of C1 and C2: on the CSTR a heavier
    weight on T (with the heat duty's weight fixed) buys a faster temperature loop."""
    from robustiol import regions

    s = cstr_setup
    plant = characterize(s.lin, s.op, region=s.region, bound="sampled")
    iw = {"Q": 1 / 300, "F_V": 20.0}
    gains = []
    for wT in (1.0, 10.0):
        d = synthesize(plant, objective="h2", region=regions.HalfPlane(0.5), input_weights=iw,
                       output_weights={"C_B": 1.0, "T": wT})
        np.testing.assert_array_equal(d.channels[0]["C1"], np.diag([1.0, wT]))
        np.testing.assert_array_equal(d.channels[0]["C2"][:2], np.diag([1.0, wT]))
        gains.append(-d.K[1, 1])
    assert gains[1] > 2 * gains[0], gains
    with pytest.raises(InvalidInput, match=r"output_weights: 'Q' is not one of \['C_B', 'T'\]"):
        synthesize(plant, objective="h2", output_weights={"Q": 1.0})
    with pytest.raises(InvalidInput, match="output_weights or channels"):
        synthesize(plant, objective="h2", output_weights=[1.0, 1.0], channels={"C1": np.eye(2)})
    with pytest.raises(InvalidInput, match="output_weights must be 2 finite weights"):
        synthesize(plant, objective="h2", output_weights=[1.0, -1.0])


def test_non_minimum_phase_at_a_corner_of_theta_is_refused():
    """ẋ₁ = −x₁ + x₂ + u, ẋ₂ = p x₂ + x₁, y = x₁: the zero dynamics (y ≡ 0) are ẋ₂ = p x₂ —
    stable at the nominal p = −0.5, unstable at the corner p = 0.2 of Θ. characterize refuses it
    there (the invariant zero +0.2 in the message) unless allow_non_minimum_phase=True, and notes
    the sampled verdict when the model is minimum phase over the corners."""
    from robustiol.errors import InvalidModel

    x1, x2, uu, pp = sp.symbols("x1 x2 uu pp")
    M = Model([x1, x2], [uu], [x1], [-x1 + x2, pp * x2 + x1], [[1], [0]], parameters={pp: Uncertain(-0.5, -1.0, 0.2)})
    op = M.steady_state(outputs={x1: 0.0})
    lin = M.io_linearize(op)
    assert lin.is_minimum_phase(op).minimum_phase
    with pytest.raises(InvalidModel, match=r"non-minimum phase at θ = \{'pp': 0\.2\} .*invariant zeros 0\.2\+0j"):
        characterize(lin, op, region=[(-1, 1), (-1, 1)], bound="sampled")
    plant = characterize(lin, op, region=[(-1, 1), (-1, 1)], bound="sampled", allow_non_minimum_phase=True)
    assert plant.notes[0].startswith("zero dynamics: non-minimum phase at 1 of the 3 corners and centre of Θ")
    M2 = Model([x1, x2], [uu], [x1], [-x1 + x2, pp * x2 + x1], [[1], [0]], parameters={pp: Uncertain(-0.5, -1.0, -0.2)})
    op2 = M2.steady_state(outputs={x1: 0.0})
    ok = characterize(M2.io_linearize(op2), op2, region=[(-1, 1), (-1, 1)], bound="sampled")
    assert ok.notes[0].startswith("zero dynamics over Θ: the operating equilibrium's invariant zeros are stable at the 3 "
                                  "corners and centre of Θ")
