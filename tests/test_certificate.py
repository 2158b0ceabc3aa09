"""The nonlinear loop's certificate: known answers on a plant with a constant disturbance, the
CSTR beside its Monte Carlo check, and a claim that simulation refutes when it is wrong."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

import robustiol
from robustiol import ClosedLoop, Model, Uncertain, certify, characterize, check_certificate, synthesize
from robustiol import regions as R
from robustiol.errors import InvalidInput

x, u, th = sp.symbols("x u th")


def _disturbed(region=((-1.0, 1.0),), decay=1.0):
    """ẋ = u + θ, θ ∈ [−0.1, 0.1] (nominal 0): the rest is the constant θ (W_d = 0.1), so with
    v = K x the offset is θ/|K| — and the certificate's bound |x̄| ≤ ρ√X = 0.1/|K| is exact."""
    M = Model([x], [u], [x], f=[th], g=[1], parameters={th: Uncertain(0.0, -0.1, 0.1)})
    op = M.steady_state(outputs={x: 0.0})
    lin = M.io_linearize(op)
    plant = characterize(lin, op, region=np.array(region), parametrization="absolute")
    return M, op, lin, plant, synthesize(plant, objective="poles", region=R.HalfPlane(decay))


def test_the_ultimate_bound_of_a_constant_disturbance_is_exact():
    M, op, lin, plant, design = _disturbed()
    assert plant.bound == "certified" and plant.W_d_bound[0] == pytest.approx(0.1, rel=1e-9)
    k = -float(design.K[0, 0])
    c = certify(design)
    assert c.exists and c.certified, c.summary()
    assert c.alpha == pytest.approx(k, rel=1e-6)  # ẋ̄ = −k x̄ + d: V decays at 2k, √V at k
    assert c.offset_bound[0] == pytest.approx(0.1 / k, rel=1e-6)
    assert "ultimately bounded" in c.claim and "Khalil" in c.claim
    chk = check_certificate(c, ClosedLoop(lin, op, design.K), 256, t_final=20.0)
    assert chk.passed and chk.left_region == 0
    # The worst offset observed approaches the bound (θ near ±0.1 settles at θ/k).
    assert 0.9 * c.offset_bound[0] <= chk.worst_offset[0] <= c.offset_bound[0] * (1 + 1e-6)


def test_the_offset_free_certificate_is_restated_on_the_augmented_state():
    """ẋ = u + θ with integral action: ζ = (x̄, ξ), ζ̇ = [[k_z, k_i], [1, 0]] ζ + (θ, 0). The
    certificate's α, δ = 0.1 √P₁₁ (the rest in x̄'s row only), ρ = δ/α and the offset bound
    ρ √X₁₁ are recomputed here from the design's X; the simulation check passes (the loop in
    fact removes the offset: the integrators' doing, not part of the claim)."""
    M, op, lin, plant, _ = _disturbed()
    design = synthesize(plant, objective="poles", region=R.HalfPlane(1.0), integral=True)
    c = certify(design)
    assert c.exists and c.certified, c.summary()
    K, X = design.K, design.X_certified
    Acl = np.array([[0.0, 0.0], [1.0, 0.0]]) + np.array([[1.0], [0.0]]) @ K
    L = np.linalg.cholesky(X)
    Li = np.linalg.inv(L)
    S = Li @ (Acl @ X + X @ Acl.T) @ Li.T
    alpha = -0.5 * np.linalg.eigvalsh(0.5 * (S + S.T)).max()
    assert c.alpha == pytest.approx(alpha, rel=1e-6) and c.alpha >= 1.0 * (1 - 1e-6)
    P = np.linalg.inv(X)
    assert c.delta == pytest.approx(0.1 * np.sqrt(P[0, 0]), rel=1e-9)
    assert c.rho == pytest.approx(c.delta / c.alpha, rel=1e-9)
    assert c.offset_bound[0] == pytest.approx(c.rho * np.sqrt(X[0, 0]), rel=1e-9)
    assert c.w.tolist() == pytest.approx([0.1, 0.0]) and "ζ = (z̄, ξ)" in c.claim
    chk = check_certificate(c, ClosedLoop(lin, op, design), 256, t_final=20.0)
    assert chk.passed and chk.left_region == 0 and chk.worst_offset[0] < 1e-6


def test_no_certificate_when_the_rest_is_too_large_for_the_region():
    """Region |x| ≤ 0.05 but offset 0.1/k ≈ 0.1 with a slow design: the ultimate level does not fit."""
    *_, design = _disturbed(region=((-0.05, 0.05),), decay=1.0)
    c = certify(design)
    k = -float(design.K[0, 0])
    assert 0.1 / k > 0.05 and not c.exists and "too large for the decay rate" in c.reasons[0]
    with pytest.raises(InvalidInput, match="does not exist"):
        check_certificate(c, None, t_final=1.0)
    assert repr(c).startswith("LoopCertificate(none")


def test_simulation_refutes_a_claim_that_is_too_strong():
    M, op, lin, plant, design = _disturbed()
    c = certify(design)
    wrong = dataclasses.replace(c, rho=c.rho / 10)
    chk = check_certificate(wrong, ClosedLoop(lin, op, design.K), 128, t_final=20.0)
    assert not chk.passed and chk.worst_ratio > 5.0


def test_a_loop_with_another_gain_is_refused():
    """The claim is about the certified design's loop: check_certificate refuses a loop whose K
    (or K_i) is another, naming both gains, instead of checking a claim nobody made."""
    M, op, lin, plant, design = _disturbed()
    c = certify(design)
    np.testing.assert_array_equal(c.K, design.K)
    with pytest.raises(InvalidInput, match="is not the certified design's"):
        check_certificate(c, ClosedLoop(lin, op, 2.0 * design.K), 64, t_final=1.0)
    offset_free = synthesize(plant, objective="poles", region=R.HalfPlane(1.0), integral=True)
    ci = certify(offset_free)
    with pytest.raises(InvalidInput, match="is not the certified design's"):
        check_certificate(ci, ClosedLoop(lin, op, offset_free.K_z), 64, t_final=1.0)  # K_i left out
    with pytest.raises(InvalidInput, match="is not the certified design's"):
        check_certificate(c, ClosedLoop(lin, op, offset_free), 64, t_final=1.0)  # another design


def test_the_cstr_certificate_beside_its_monte_carlo_check(cstr_setup):
    op, lin = cstr_setup.op, cstr_setup.lin
    plant = characterize(lin, op, region=cstr_setup.region)
    design = synthesize(plant, a=1.0, b=1.0, region=R.HalfPlane(11.0))
    c = certify(design)
    assert c.exists and c.certified, c.summary()
    assert c.alpha >= 11.0 * (1 - 1e-6)
    assert all(v < 0 for v in c.eta_faces.values())  # C_A's faces are certified inward
    # The mismatch offset of T at A2 = 1.8e5 is ≈ 0.0084 K (the report's simulations): bounded above.
    assert 0.0084 < c.offset_bound[1] < 3 * 0.0084
    chk = check_certificate(c, ClosedLoop(lin, op, design.K), 512, t_final=10.0)
    assert chk.passed and np.all(chk.worst_offset <= c.offset_bound)
    assert robustiol.certify is certify and "certificate:" in c.summary()


def test_certify_refuses_what_it_cannot_read():
    plant = robustiol.UncertainLinearModel.from_vertices([np.array([[0.0]])], np.array([[1.0]]))
    design = synthesize(plant, objective="poles", region=R.HalfPlane(1.0))
    with pytest.raises(InvalidInput, match="characterized model"):
        certify(design)
