"""robustiol.synthesize: known answers (LQR, optimal state-feedback H∞ level, the paper's eq. 69),
seeded polytopic problems checked against true norms and poles, two solvers, bad input; the
verification: margins at the solver's point, the certificate of (X, K), non-converged norms,
ill-posed objectives."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg as sla

import robustiol
from robustiol import regions as R
from robustiol.analysis import h2_norm, hinf_norm
from robustiol.errors import InfeasibleDesign, InvalidInput
from robustiol.synthesis import Design, synthesize, verify
from robustiol.uncertainty import UncertainLinearModel

pytest.importorskip("cvxpy")

# eq. (67) as printed: A(θ) = θ·A1, B = I, θ ∈ [−0.8333, 0.85]
EQ67_A1 = np.array([[0.0013, 5.2e-5], [0.0155, 6.2e-4]])
EQ67_BOX = [[-0.8333, 0.85]]
EQ69_K = np.array([[-11.0, -0.001], [-0.001, -11.0]])


def _eq67_plant(W_d=None) -> UncertainLinearModel:
    return UncertainLinearModel.from_affine(np.zeros((2, 2)), [EQ67_A1], np.eye(2), theta_box=EQ67_BOX, W_d=W_d)


def _rounds_to_printed(K: np.ndarray) -> bool:
    """K agrees with eq. (69) to the printed digits: −11.0 to one decimal, −0.001 to 1e-3."""
    return bool(
        np.all(np.round(np.diag(K), 1) == -11.0) and np.all(np.round(K[[0, 1], [1, 0]], 3) == -0.001)
    )


# --------------------------------------------------------------------- known answers
def test_one_vertex_h2_is_lqr():
    rng = np.random.default_rng(0)
    n, m = 4, 2
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    Qw = np.diag([1.0, 2.0, 3.0, 4.0])
    Rw = np.diag([0.5, 2.0])
    P = sla.solve_continuous_are(A, B, Qw, Rw)
    K_lqr = -np.linalg.solve(Rw, B.T @ P)
    plant = UncertainLinearModel.from_vertices([A], B, W_d=np.eye(n))
    d = synthesize(
        plant,
        objective="h2",
        channels={"C2": np.vstack([np.sqrt(Qw), np.zeros((m, n))]), "D22": np.vstack([np.zeros((n, m)), np.sqrt(Rw)])},
    )
    np.testing.assert_allclose(d.K, K_lqr, rtol=1e-4, atol=1e-4 * np.abs(K_lqr).max())
    # with B1 = I the optimal H2 cost is trace P
    assert d.nu**2 == pytest.approx(np.trace(P), rel=1e-5)
    assert d.gamma is None and d.verification.passed
    # ν is certified by (X, K): never below the true H2 norm, nor below the LQR optimum
    assert d.verification.h2_worst <= d.nu and d.nu**2 >= np.trace(P) * (1 - 1e-12)
    assert d.nu <= d.nu_solver * (1 + 1e-9)


def _hinf_riccati_level(A, B1, B2, C1, m) -> float:
    """Optimal state-feedback H∞ level for z = [C z; v] (D12ᵀD12 = I, D12ᵀC1 = 0), by
    bisection on γ: γ is achievable iff AᵀP + PA + C1ᵀC1 − P(B2B2ᵀ − γ⁻²B1B1ᵀ)P = 0 has a
    stabilizing solution P ⪰ 0."""
    nw = B1.shape[1]

    def achievable(g: float) -> bool:
        try:
            P = sla.solve_continuous_are(A, np.hstack([B2, B1]), C1.T @ C1, sla.block_diag(np.eye(m), -g * g * np.eye(nw)))
        except (np.linalg.LinAlgError, ValueError):
            return False
        if np.linalg.eigvalsh(0.5 * (P + P.T)).min() < -1e-9:
            return False
        Acl = A - (B2 @ B2.T - B1 @ B1.T / g**2) @ P
        return bool(np.linalg.eigvals(Acl).real.max() < 0)

    lo, hi = 1e-3, 1e3
    assert achievable(hi) and not achievable(lo)
    for _ in range(80):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if achievable(mid) else (mid, hi)
    return hi


def test_one_vertex_hinf_is_riccati_optimum():
    rng = np.random.default_rng(1)
    n, m, nw = 4, 2, 2
    A = rng.normal(size=(n, n))
    B2 = rng.normal(size=(n, m))
    B1 = rng.normal(size=(n, nw))
    C1 = np.vstack([np.eye(n), np.zeros((m, n))])
    D12 = np.vstack([np.zeros((n, m)), np.eye(m)])
    g_ref = _hinf_riccati_level(A, B1, B2, C1, m)
    plant = UncertainLinearModel.from_vertices([A], B2, W_d=B1)
    d = synthesize(plant, objective="hinf", channels={"C1": C1, "D12": D12})
    assert d.gamma == pytest.approx(g_ref, rel=1e-3)
    assert d.gamma >= g_ref * (1 - 1e-6)  # never below the true optimum
    true = hinf_norm(plant.A_vertices[0] + B2 @ d.K, B1, C1 + D12 @ d.K)
    assert g_ref * (1 - 1e-6) <= true <= d.gamma * (1 + 1e-6)


def test_eq69_reproduced_with_a_decay_rate_region():
    """a = b = 1, W_d = I, default channels, poles in Re s < −11: K = eq. (69) to its digits."""
    d = synthesize(_eq67_plant(), objective="mixed", a=1.0, b=1.0, region=R.HalfPlane(11.0))
    assert _rounds_to_printed(d.K), d.K
    np.testing.assert_allclose(d.K, EQ69_K, atol=0.01)
    assert d.verification.passed
    # the documented bounds are the certified ones (module docstring): γ = 0.3945, ν = 3.355,
    # a few 1e-6 below the solver's (measured 0.9999922 and 0.9999989)
    assert round(d.gamma, 4) == 0.3945 and round(d.nu, 3) == 3.355
    assert 1 - 1e-4 <= d.gamma / d.gamma_solver <= 1 + 1e-9
    assert 1 - 1e-4 <= d.nu / d.nu_solver <= 1 + 1e-9
    assert d.verification.hinf_worst <= d.gamma * (1 + 1e-9) and d.verification.h2_worst <= d.nu * (1 + 1e-9)
    for theta in (-0.8333, 0.0, 0.85):
        assert np.all(np.linalg.eigvals(d.closed_loop([theta])).real < -11.0)
    from robustiol.examples import cstr

    np.testing.assert_array_equal(cstr.K_ROBUST, EQ69_K)  # the gain the case study simulates


def test_eq69_reproduced_by_weights_alone():
    """Without a region: a/b = 655 (W_d = I) also gives eq. (69) to the printed digits."""
    d = synthesize(_eq67_plant(), objective="mixed", a=655.0, b=1.0)
    assert _rounds_to_printed(d.K), d.K


def test_eq69_not_reproduced_by_unit_weights():
    # the honest negative: a = b = 1 without a region gives K ≈ −1.7 I
    d = synthesize(_eq67_plant(), objective="mixed")
    assert not _rounds_to_printed(d.K)
    assert -1.8 < d.K[0, 0] < -1.6


# --------------------------------------------------------------------- polytopic problems
def _random_plant(seed: int, n: int = 3, m: int = 2, N: int = 4) -> UncertainLinearModel:
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(n, n))
    B0 = rng.normal(size=(n, m))
    As = [A0 + 0.15 * rng.normal(size=(n, n)) for _ in range(N)]
    Bs = [B0 + 0.1 * rng.normal(size=(n, m)) for _ in range(N)]
    return UncertainLinearModel.from_vertices(As, Bs, W_d=rng.normal(size=(n, 2)))


REGION = R.HalfPlane(0.5) & R.ConicSector.from_damping_ratio(0.5) & R.Disk(-3.0, 8.0)


@pytest.fixture(scope="module")
def polytopic_designs():
    out = {}
    for seed in (0, 2):
        plant = _random_plant(seed)
        out[seed] = {s: synthesize(plant, region=REGION, solver=s) for s in ("CLARABEL", "SCS")}
    return out


@pytest.mark.parametrize("seed", [0, 2])
def test_polytopic_bounds_hold_and_poles_in_region(polytopic_designs, seed):
    d: Design = polytopic_designs[seed]["CLARABEL"]
    plant = d.plant
    worst_hinf = worst_h2 = 0.0
    for k, (A, B) in enumerate(plant.vertices):
        Acl = A + B @ d.K
        poles = np.linalg.eigvals(Acl)
        assert np.all(REGION.contains(poles)), (k, poles)
        # independent norms: python-control-free, but computed here from scratch
        worst_hinf = max(worst_hinf, hinf_norm(Acl, plant.W_d, np.eye(plant.n)))
        P = sla.solve_continuous_lyapunov(Acl, -plant.W_d @ plant.W_d.T)
        Cz = np.vstack([np.eye(plant.n), d.K])
        worst_h2 = max(worst_h2, math.sqrt(np.trace(Cz @ P @ Cz.T)))
    assert worst_hinf <= d.gamma * (1 + 1e-6)
    assert worst_h2 <= d.nu * (1 + 1e-6)
    assert d.verification.hinf_worst == pytest.approx(worst_hinf, rel=1e-8)
    assert d.verification.h2_worst == pytest.approx(worst_h2, rel=1e-8)
    # interior of the polytope too (the guarantee covers every convex combination)
    w = np.random.default_rng(seed).dirichlet(np.ones(plant.n_vertices))
    Acl = plant.A(w) + plant.B(w) @ d.K
    assert np.all(REGION.contains(np.linalg.eigvals(Acl)))
    assert hinf_norm(Acl, plant.W_d, np.eye(plant.n)) <= d.gamma * (1 + 1e-6)


@pytest.mark.parametrize("seed", [0, 2])
def test_two_solvers_agree(polytopic_designs, seed):
    """CLARABEL vs SCS (eps 1e-10): γ and ν agree to 1e-4 relative (observed ≈ 5e-6)."""
    c, s = polytopic_designs[seed]["CLARABEL"], polytopic_designs[seed]["SCS"]
    assert s.gamma == pytest.approx(c.gamma, rel=1e-4)
    assert s.nu == pytest.approx(c.nu, rel=1e-4)


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
@pytest.mark.parametrize("seed", [0, 2])
def test_certified_bounds_on_seeded_polytopes(polytopic_designs, seed, solver):
    """γ and ν are certified by (X, K): above the true worst-vertex norms, and within 1e-4 of
    the solver's numbers (measured 0.9999989–0.9999997 of them; Clarabel's seed 0 ends
    "optimal_inaccurate")."""
    d: Design = polytopic_designs[seed][solver]
    v = d.verification
    assert v.passed and v.certificate.passed and v.certificate.x_scale == 1.0
    assert v.gamma == d.gamma and v.nu == d.nu and v.gamma_solver == d.gamma_solver
    assert v.hinf_worst <= d.gamma * (1 + 1e-9) and v.h2_worst <= d.nu * (1 + 1e-9)
    assert all(c.hinf_converged for c in v.vertices)
    assert 1 - 1e-4 <= d.gamma / d.gamma_solver <= 1 + 1e-9
    assert 1 - 1e-4 <= d.nu / d.nu_solver <= 1 + 1e-9
    # every family holds at the solver's point: the margins are ≈ the requested ε = 1e-7
    assert set(v.lmi_margins) == {"X", "hinf", "h2", "region"}
    assert all(x > 0 for x in v.lmi_margins.values())
    assert all(len(v.lmi_margins_by_vertex[f]) == d.plant.n_vertices for f in ("hinf", "h2", "region"))
    # certificate margins clear their rounding tolerances at every vertex
    c = v.certificate
    for fam, vals in c.margins.items():
        assert all(m >= t for m, t in zip(vals, c.tolerances[fam])), fam


def test_verify_reproduces_the_verification():
    d = synthesize(_eq67_plant(), region=R.HalfPlane(11.0))
    v = verify(d)
    assert v.passed and v.gamma == d.gamma and v.nu == d.nu
    assert v.lmi_margins == d.verification.lmi_margins
    text = d.summary()
    assert "certified γ" in text and "solver" in text and "certificate of (X, K): holds" in text


def test_perturbed_design_fails_verification_naming_the_family():
    d = synthesize(_eq67_plant(), region=R.HalfPlane(11.0))
    # half the gain: the poles leave Re s < −11, and the region LMI fails at the solver's X
    half = verify(dataclasses.replace(d, K=0.5 * d.K))
    msg = "; ".join(half.failures)
    assert not half.passed and half.lmi_margins["region"] < 0
    for k in (0, 1):
        assert f"LMI family 'region' (pole-region) at vertex {k} is violated at the solver's point by" in msg
    assert "certificate: the region LMI of HalfPlane(alpha=11) at vertex 0 does not hold" in msg
    assert not half.certificate.passed and half.gamma is None and half.nu is None
    # 1.5 times the gain: still in the region and certifiable (with a larger ν), but the
    # solver's Q no longer bounds the H2 block — the margins alone fail it, naming 'h2'
    big = verify(dataclasses.replace(d, K=1.5 * d.K))
    assert big.certificate.passed and big.nu > d.nu and big.h2_worst <= big.nu
    assert big.failures and all("LMI family 'h2'" in f for f in big.failures)
    assert big.lmi_margins_by_vertex["h2"][0] < -1e-3
    # a corrupted, indefinite X
    lo, hi = np.linalg.eigvalsh(d.X)[[0, -1]]
    bad_X = d.X - (lo + 0.5 * hi) * np.eye(2)
    corrupt = verify(dataclasses.replace(d, X=bad_X))
    msg = "; ".join(corrupt.failures)
    assert "LMI family 'X' (X ≻ 0) is violated at the solver's point" in msg
    assert "certificate: X ≻ 0 does not hold" in msg


def test_sloppy_solver_point_is_refused(monkeypatch):
    """A solver that misses strict feasibility by 1e-4 (simulated by a negative margin) returns
    a point whose margins are negative: synthesize must refuse it, naming the family."""
    import robustiol.synthesis as synthesis

    monkeypatch.setattr(synthesis, "_DEFAULT_MARGIN", -1e-4)
    with pytest.raises(InfeasibleDesign, match=r"LMI family '(hinf|h2|region)' .* at vertex \d is violated at the solver's point by"):
        synthesize(_eq67_plant(), region=R.HalfPlane(11.0))


def _lightly_damped_plant() -> UncertainLinearModel:
    # ẍ + 0.02 ẋ + x = 1e-3 v + w: too little authority to damp the resonance (ζ ≈ 0.012)
    A = np.array([[0.0, 1.0], [-1.0, -0.02]])
    return UncertainLinearModel.from_vertices([A], np.array([[0.0], [1e-3]]), W_d=np.array([[0.0], [1.0]]))


def test_nonconverging_hinf_norm_is_reported(monkeypatch):
    d = synthesize(_lightly_damped_plant())
    assert d.verification.passed and d.verification.vertices[0].hinf_converged
    assert np.abs(np.linalg.eigvals(d.closed_loop([1.0]))).min() > 0.99  # still resonant
    v = verify(d, hinf_max_iter=1)
    assert not v.passed and not v.vertices[0].hinf_converged
    assert any("H∞ norm at vertex 0 did not converge in 1 level sets" in f for f in v.failures)
    import robustiol.synthesis as synthesis

    monkeypatch.setattr(synthesis, "_HINF_MAX_ITER", 1)
    with pytest.raises(InfeasibleDesign, match="H∞ norm at vertex 0 did not converge"):
        synthesize(_lightly_damped_plant())


def test_slightly_infeasible_lyapunov_is_repaired_by_scaling_x(monkeypatch):
    """Shrink X until the Lyapunov inequality just fails; scaling X back by 1 + 1e-4 repairs it
    and the repaired certificate still bounds the true norms."""
    import robustiol.synthesis as synthesis

    d = synthesize(_eq67_plant(), region=R.HalfPlane(11.0))

    def lyap_holds(shrink: float) -> bool:
        c = verify(dataclasses.replace(d, X=(1 - shrink) * d.X)).certificate
        return "lyap" in c.margins and all(m >= t for m, t in zip(c.margins["lyap"], c.tolerances["lyap"]))

    with monkeypatch.context() as mp:
        mp.setattr(synthesis, "_X_REPAIRS", (1.0,))
        lo, hi = 0.0, 0.5
        assert lyap_holds(lo) and not lyap_holds(hi)
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if lyap_holds(mid) else (lo, mid)
    shrink = hi + 1e-5  # fails by a little: (1 − shrink)(1 + 1e-4) is back above the threshold
    v = verify(dataclasses.replace(d, X=(1 - shrink) * d.X))
    c = v.certificate
    assert c.passed and c.x_scale == 1.0 + 1e-4
    np.testing.assert_allclose(c.X, (1 + 1e-4) * (1 - shrink) * d.X)
    assert v.hinf_worst <= c.gamma and v.h2_worst <= c.nu
    # a gross shrink cannot be repaired, and the message says that the scalings were tried
    far = verify(dataclasses.replace(d, X=0.5 * d.X)).certificate
    assert not far.passed and "did not repair it" in far.failures[-1]


def test_poles_objective_places_poles_in_region():
    plant = _random_plant(5)
    reg = R.Disk(-4.0, 3.0) & R.HorizontalStrip(2.0)
    d = synthesize(plant, objective="poles", region=reg)
    assert d.gamma is None and d.nu is None
    for A, B in plant.vertices:
        assert np.all(reg.contains(np.linalg.eigvals(A + B @ d.K)))


def test_caps_hold_and_are_reported():
    plant = _random_plant(0)
    free = synthesize(plant, objective="h2")
    d = synthesize(plant, objective="h2", hinf_cap=free.verification.vertices[0].h2 and 50.0)
    assert d.gamma is not None and d.gamma < 50.0
    assert d.verification.hinf_worst <= d.gamma * (1 + 1e-6)


def test_summary_and_closed_loop():
    d = synthesize(_eq67_plant(), region=R.HalfPlane(11.0))
    text = d.summary()
    assert "verification: passed" in text and "vertex 1" in text and "γ" in text
    np.testing.assert_allclose(d.closed_loop([0.85]), 0.85 * EQ67_A1 + d.K)
    assert d.solver_time > 0 and d.X.shape == (2, 2)
    np.testing.assert_allclose(d.Y, d.K @ d.X, rtol=1e-8, atol=1e-12)


# --------------------------------------------------------------------- bad input
def test_mismatched_vertex_shapes():
    with pytest.raises(InvalidInput, match=r"A\[1\]"):
        UncertainLinearModel.from_vertices([np.eye(2), np.eye(3)], np.eye(2))
    with pytest.raises(InvalidInput, match="B has 3 vertices"):
        UncertainLinearModel.from_vertices([np.eye(2), np.eye(2)], [np.eye(2)] * 3)
    with pytest.raises(InvalidInput, match=r"B\[1\]"):
        UncertainLinearModel.from_vertices([np.eye(2), np.eye(2)], [np.eye(2), np.ones((2, 3))])
    with pytest.raises(InvalidInput, match="channel C1"):
        synthesize(_eq67_plant(), channels={"C1": [np.eye(2), np.eye(3)]})


def test_non_finite_matrices():
    with pytest.raises(InvalidInput, match="non-finite"):
        UncertainLinearModel.from_vertices([np.array([[np.nan, 0], [0, 1]])], np.eye(2))
    with pytest.raises(InvalidInput, match="non-finite"):
        UncertainLinearModel.from_vertices([np.eye(2)], np.eye(2), W_d=[[np.inf, 0], [0, 1]])
    with pytest.raises(InvalidInput, match="non-finite"):
        synthesize(_eq67_plant(), channels={"D12": np.full((2, 2), np.inf)})


def test_empty_region():
    with pytest.raises(InvalidInput, match="empty"):
        synthesize(_eq67_plant(), region=[R.HalfPlane(5.0), R.Disk(-1.0, 2.0)])


def test_unstabilizable_vertex():
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    B = np.array([[0.0], [1.0]])  # the unstable mode is not reachable
    with pytest.raises(InfeasibleDesign, match="vertex 0 is not stabilizable"):
        synthesize(UncertainLinearModel.from_vertices([A], B), objective="poles")


def test_no_common_lyapunov_function():
    # ż = z + b v with b ∈ {+1, −1}: each vertex is stabilizable, no single gain works
    plant = UncertainLinearModel.from_vertices([np.eye(1), np.eye(1)], [np.eye(1), -np.eye(1)])
    with pytest.raises(InfeasibleDesign, match="common quadratic Lyapunov"):
        synthesize(plant)


def test_unreachable_region_or_cap():
    rng = np.random.default_rng(1)
    n, m = 4, 2
    A, B2, B1 = rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(n, 2))
    C1 = np.vstack([np.eye(n), np.zeros((m, n))])
    D12 = np.vstack([np.zeros((n, m)), np.eye(m)])
    g_ref = _hinf_riccati_level(A, B1, B2, C1, m)
    plant = UncertainLinearModel.from_vertices([A], B2, W_d=B1)
    with pytest.raises(InfeasibleDesign, match="hinf_cap"):
        synthesize(plant, objective="h2", hinf_cap=0.9 * g_ref, channels={"C1": C1, "D12": D12})


def test_bad_arguments():
    p = _eq67_plant()
    with pytest.raises(InvalidInput, match="objective"):
        synthesize(p, objective="minimax")
    with pytest.raises(InvalidInput, match="solver"):
        synthesize(p, solver="MOSEK_PLEASE")
    with pytest.raises(InvalidInput, match="UncertainLinearModel"):
        synthesize((np.eye(2), np.eye(2)))
    with pytest.raises(InvalidInput, match="ill-posed"):
        synthesize(p, objective="hinf")  # D12 = 0 by default
    with pytest.raises(InvalidInput, match="unknown channel"):
        synthesize(p, channels={"B3": np.eye(2)})
    with pytest.raises(InvalidInput, match="a must be"):
        synthesize(p, a=-1.0)


_D22_ZERO = {"D22": np.zeros((4, 2))}


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(objective="hinf", region=R.HalfPlane(11.0)), ["'hinf' with D12 = 0 is ill-posed", "HalfPlane(alpha=11)", "Disk or a VerticalStrip"]),
        (dict(objective="hinf", region=R.ConicSector.from_damping_ratio(0.5)), ["ill-posed", "ConicSector", "bounded below"]),
        (dict(objective="hinf", region=R.HorizontalStrip(2.0)), ["ill-posed", "HorizontalStrip", "(-inf, inf)"]),
        (dict(objective="hinf", region=R.HalfPlane(1.0) & R.ConicSector.from_damping_ratio(0.5)), ["ill-posed", "does not bound the gain"]),
        (dict(objective="h2", channels=_D22_ZERO, region=R.HalfPlane(1.0)), ["'h2' with D22 = 0 is ill-posed", "Penalize v in z2 (channels D22)"]),
        (dict(objective="mixed", b=0.0, region=R.HalfPlane(11.0)), ["b = 0 and no h2_cap is the pure H∞ problem", "weights on both"]),
        (dict(objective="mixed", a=0.0, channels=_D22_ZERO), ["a = 0 and no hinf_cap is the pure H2 problem", "no pole region"]),
        (dict(objective="mixed", channels=_D22_ZERO, region=R.HalfPlane(1.0)), ["D12 = 0 and D22 = 0 is ill-posed", "Penalize v"]),
    ],
)
def test_ill_posed_objectives_are_refused(kw, words):
    with pytest.raises(InvalidInput) as info:
        synthesize(_eq67_plant(), **kw)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


@pytest.mark.parametrize(
    "kw",
    [
        dict(objective="hinf", region=R.Disk(-12.0, 5.0)),                                  # bounded region
        dict(objective="hinf", region=R.HalfPlane(11.0) & R.VerticalStrip(-20.0, -11.0)),  # bounded by the strip
        dict(objective="hinf", h2_cap=10.0),                                                # the cap's D22 penalizes v
        dict(objective="mixed", b=0.0, h2_cap=10.0, region=R.HalfPlane(11.0)),
        dict(objective="mixed", a=0.0),                                                     # default D22 penalizes v
    ],
)
def test_well_posed_neighbours_are_solved(kw):
    d = synthesize(_eq67_plant(), **kw)
    v = d.verification
    assert v.passed
    if d.gamma is not None:
        assert v.hinf_worst <= d.gamma * (1 + 1e-9)
    if d.nu is not None:
        assert v.h2_worst <= d.nu * (1 + 1e-9)
    if "h2_cap" in kw:
        assert d.nu < kw["h2_cap"]


def test_failed_verification_is_never_returned(monkeypatch):
    # demand that the true norms be half the bounds: the check must fail and say why
    import robustiol.synthesis as synthesis

    monkeypatch.setattr(synthesis, "_VERIFY_RTOL", -0.5)
    with pytest.raises(InfeasibleDesign, match="failed its own verification: .*exceeds the bound"):
        synthesize(_eq67_plant(), region=R.HalfPlane(11.0))


def test_missing_optional_solver_names_the_package(monkeypatch):
    import cvxpy as cp

    monkeypatch.setattr(cp, "installed_solvers", lambda: ["CLARABEL", "SCS"])
    with pytest.raises(ImportError, match="pip install cvxopt"):
        synthesize(_eq67_plant(), solver="CVXOPT")


def test_cvxopt_agrees_on_eq67():
    pytest.importorskip("cvxopt")
    c = synthesize(_eq67_plant(), region=R.HalfPlane(11.0))
    x = synthesize(_eq67_plant(), region=R.HalfPlane(11.0), solver="CVXOPT")
    assert x.gamma == pytest.approx(c.gamma, rel=1e-5) and x.nu == pytest.approx(c.nu, rel=1e-5)
    # K is flat at the optimum (the cost is quadratic in K there): agree to 2e-5 absolute
    np.testing.assert_allclose(x.K, c.K, rtol=1e-5, atol=2e-5)


# --------------------------------------------------------------------- the model class
def test_uncertain_model_interpolation_and_control():
    A0 = np.array([[0.0, 1.0], [-2.0, -3.0]])
    A1, A2 = np.array([[0.1, 0], [0, 0]]), np.array([[0, 0], [0.5, 0.2]])
    box = [[-1.0, 2.0], [0.0, 1.0]]
    m = UncertainLinearModel.from_affine(A0, [A1, A2], np.array([[0.0], [1.0]]), theta_box=box,
                                         parameter_names=["k", "c"])
    assert m.n_vertices == 4 and m.n == 2 and m.m == 1
    theta = np.array([0.3, 0.7])
    np.testing.assert_allclose(m.A(theta), A0 + 0.3 * A1 + 0.7 * A2, rtol=1e-14)
    w = m.weights(theta)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    with pytest.raises(InvalidInput, match="outside the box"):
        m.A([3.0, 0.5])
    assert "k ∈ [-1, 2]" in repr(m)
    control = pytest.importorskip("control")
    systems = m.to_control()
    assert len(systems) == 4 and isinstance(systems[0], control.StateSpace)
    np.testing.assert_array_equal(systems[1].A, m.A_vertices[1])
    with pytest.raises(InvalidInput, match="corners"):
        UncertainLinearModel.from_vertices([A0] * 3, np.eye(2), theta_box=box)


def test_norms_against_python_control():
    control = pytest.importorskip("control")
    rng = np.random.default_rng(4)
    A = rng.normal(size=(5, 5)) - 4 * np.eye(5)
    B, C = rng.normal(size=(5, 2)), rng.normal(size=(3, 5))
    sys = control.ss(A, B, C, np.zeros((3, 2)))
    w = np.linspace(0, 50, 2001)
    grid = max(np.linalg.norm(sys(1j * x), 2) for x in w)  # python-control's evaluation
    assert grid <= hinf_norm(A, B, C) * (1 + 1e-9) <= grid * 1.01
    # Gramian by the Kronecker form (I⊗A + A⊗I) vec P = −vec BBᵀ, not Bartels–Stewart
    n = A.shape[0]
    P = np.linalg.solve(np.kron(np.eye(n), A) + np.kron(A, np.eye(n)), -(B @ B.T).reshape(-1)).reshape(n, n)
    assert h2_norm(A, B, C) == pytest.approx(math.sqrt(np.trace(C @ P @ C.T)), rel=1e-10)

