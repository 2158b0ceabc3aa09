"""robustiol.regions: each region's LMI (Chilali & Gahinet 1996) against known eigenvalues.

For a normal matrix A (diagonal, or 2×2 rotation blocks [[x, y], [−y, x]] with eigenvalues
x ± iy) all eigenvalues lie in an LMI region D exactly when M_D(A, I) ≺ 0; for any A they do
exactly when M_D(A, X) ≺ 0 for some X ≻ 0 (checked with cvxpy for a non-normal A = T Λ T⁻¹,
for which X = I generally fails and X = T Tᵀ is the certificate). The closed-form
``contains`` is independent of L and M, so agreement tests the encodings (signs included).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.linalg as sla

from robustiol import regions as R
from robustiol.errors import InvalidInput

cp = pytest.importorskip("cvxpy")


def _block_matrix(eigs) -> np.ndarray:
    """A real normal matrix with the given eigenvalues (complex ones as conjugate pairs)."""
    blocks = []
    for s in eigs:
        s = complex(s)
        if s.imag == 0:
            blocks.append(np.array([[s.real]]))
        else:
            blocks.append(np.array([[s.real, abs(s.imag)], [-abs(s.imag), s.real]]))
    return sla.block_diag(*blocks)


def _best_x_margin(region: R.Region, A: np.ndarray) -> tuple[float, float]:
    """min over X ⪰ 1e-4·I, trace X = n of λ_max(M_D(A, X)): < 0 iff some X ≻ 0 with
    condition number ≲ 1e4 certifies D.

    (The LMI is homogeneous in X, so normalizing the trace loses nothing but makes the problem
    always feasible: the sign of the optimum is the answer.)

    Returns ``(checked, claimed)``: λ_max(M_D(A, X)) recomputed here in numpy at the X the solver
    returned (with X ≻ 0 checked), and the solver's own optimum t. A solver status of
    ``optimal_inaccurate`` is a fact about the solve, not a verdict: the returned point is judged.
    (Clarabel 0.11 reports it for the horizontal strip, whose best margin is only ≈ −4e-4 because
    L = −2ω I ties it to λ_min(X) ≥ 1e-4; the point it returns is a valid certificate.)"""
    n = A.shape[0]
    X = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    AX = A @ X
    d = region.L.shape[0]
    rows = [[region.L[i, j] * X + region.M[i, j] * AX + region.M[j, i] * AX.T for j in range(d)] for i in range(d)]
    E = cp.bmat(rows)
    S = (E + E.T) / 2
    prob = cp.Problem(cp.Minimize(t), [X >> 1e-4 * np.eye(n), cp.trace(X) == n, S << t * np.eye(d * n)])
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Solution may be inaccurate", UserWarning)
        prob.solve(solver="CLARABEL")
    assert prob.status in ("optimal", "optimal_inaccurate"), prob.status
    Xv = (X.value + X.value.T) / 2
    assert np.linalg.eigvalsh(Xv).min() > 0, "the returned X is not positive definite"
    return float(np.linalg.eigvalsh(region.lmi(A, Xv)).max()), float(t.value)


def _best_x_feasible(region: R.Region, A: np.ndarray) -> bool:
    """Some X ≻ 0 certifies D: the returned X, re-checked, has a margin below −1e-6."""
    checked, _ = _best_x_margin(region, A)
    return checked < -1e-6


def _best_x_infeasible(region: R.Region, A: np.ndarray) -> bool:
    """No X ≻ 0 (condition ≲ 1e4) certifies D: neither the solver's optimum nor the LMI at the
    point it returned is below −1e-6."""
    checked, claimed = _best_x_margin(region, A)
    return checked >= -1e-6 and claimed >= -1e-6


# region, eigenvalues inside, eigenvalues outside (each outside set has exactly one point out)
CASES = {
    "halfplane": (R.HalfPlane(1.0), [-1.5, -3 + 4j, -1.01 + 10j], [-0.5, -3 + 1j]),
    "halfplane0": (R.HalfPlane(0.0), [-0.01, -2 + 7j], [0.2 + 1j, -1.0]),
    "disk": (R.Disk(-5.0, 2.0), [-5.0, -4 + 1j, -6.5 + 0.5j], [-2.5, -5 + 1j]),
    "sector": (R.ConicSector(math.radians(45)), [-1.0, -2 + 1.9j], [-1 + 1.2j, -3.0]),
    "damping": (R.ConicSector.from_damping_ratio(0.6), [-1 + 1.3j, -4.0], [-1 + 1.4j]),
    "vstrip": (R.VerticalStrip(-4.0, -1.0), [-1.5, -3.9 + 5j], [-4.2 + 1j, -2.0]),
    "hstrip": (R.HorizontalStrip(2.0), [-1 + 1.9j, 3.0, -1 + 1.5j], [-1 + 2.1j, -1.0]),
    "inter": (R.HalfPlane(0.5) & R.Disk(-2.0, 3.0) & R.ConicSector.from_damping_ratio(0.5),
              [-1 + 0.5j, -3.0, -0.7 + 1.0j], [-0.6 + 1.2j, -2.0]),
}


@pytest.mark.parametrize("name", CASES)
def test_contains_matches_geometry(name):
    region, inside, outside = CASES[name]
    assert all(region.contains(s) for s in inside)
    assert not region.contains(outside[0])
    assert np.all(region.contains(np.array(inside))), "vectorized contains"


@pytest.mark.parametrize("name", CASES)
def test_lmi_with_identity_x(name):
    region, inside, outside = CASES[name]
    A_in, A_out = _block_matrix(inside), _block_matrix(outside)
    assert np.linalg.eigvalsh(region.lmi(A_in, np.eye(A_in.shape[0]))).max() < 0
    assert np.linalg.eigvalsh(region.lmi(A_out, np.eye(A_out.shape[0]))).max() > 0


@pytest.mark.parametrize("name", CASES)
def test_lmi_with_best_x(name):
    region, inside, outside = CASES[name]
    rng = np.random.default_rng(7)
    A_in, A_out = _block_matrix(inside), _block_matrix(outside)
    T = np.eye(A_in.shape[0]) + 0.4 * rng.normal(size=A_in.shape)
    A_nn = T @ A_in @ np.linalg.inv(T)  # same eigenvalues, not normal
    assert _best_x_feasible(region, A_nn)
    # the certificate X = T Tᵀ (the LMI is congruent to the one for the normal matrix)
    assert np.linalg.eigvalsh(region.lmi(A_nn, T @ T.T)).max() < 0
    T2 = np.eye(A_out.shape[0]) + 0.4 * rng.normal(size=A_out.shape)
    assert _best_x_infeasible(region, T2 @ A_out @ np.linalg.inv(T2))


@pytest.mark.parametrize("name", CASES)
def test_characteristic_function_matches_contains(name):
    region = CASES[name][0]
    rng = np.random.default_rng(3)
    pts = rng.uniform(-8, 3, 2000) + 1j * rng.uniform(-6, 6, 2000)
    for s in pts:
        lam = np.linalg.eigvalsh(region.characteristic(s)).max()
        if abs(lam) > 1e-9:
            assert (lam < 0) == bool(region.contains(s)), s


def test_horizontal_strip_is_not_the_old_toolbox_trap():
    # with L = −ω I the strip would be abs(Im s) < ω/2; the point 0.75ω j must be inside
    strip = R.HorizontalStrip(2.0)
    assert strip.contains(-1 + 1.5j)
    assert np.linalg.eigvalsh(strip.characteristic(-1 + 1.5j)).max() < 0
    assert np.allclose(strip.L, -4.0 * np.eye(2))


def test_intersections_list_and_operator():
    a = R.HalfPlane(1.0) & R.Disk(-3, 2.5)
    b = R.Intersection([R.HalfPlane(1.0), R.Disk(-3, 2.5)])
    assert np.array_equal(a.L, b.L) and np.array_equal(a.M, b.M)
    assert a.L.shape == (3, 3)
    c = a & R.HorizontalStrip(1.0)
    assert len(c.parts) == 3
    assert R.as_region([R.HalfPlane(1.0), R.Disk(-3, 2.5)]).L.shape == (3, 3)


def test_empty_intersection_is_detected():
    assert (R.HalfPlane(5.0) & R.Disk(-1.0, 2.0)).is_empty()
    assert not (R.HalfPlane(0.5) & R.Disk(-1.0, 2.0)).is_empty()
    with pytest.raises(InvalidInput, match="empty"):
        R.as_region([R.HalfPlane(5.0), R.Disk(-1.0, 2.0)])
    with pytest.raises(InvalidInput, match="empty"):
        R.as_region(R.VerticalStrip(-3, -2) & R.VerticalStrip(-1, 0))


def test_damping_ratio_constructor():
    s = R.ConicSector.from_damping_ratio(0.7)
    assert s.damping_ratio == pytest.approx(0.7)
    wn = 3.0
    for zeta, inside in [(0.71, True), (0.69, False)]:
        p = -zeta * wn + 1j * wn * math.sqrt(1 - zeta**2)
        assert bool(s.contains(p)) is inside


@pytest.mark.parametrize(
    "make",
    [lambda: R.Disk(-1, 0), lambda: R.Disk(-1, -2), lambda: R.ConicSector(2.0),
     lambda: R.ConicSector.from_damping_ratio(1.2), lambda: R.VerticalStrip(-1, -2),
     lambda: R.HorizontalStrip(0), lambda: R.HalfPlane(float("nan")), lambda: R.as_region("disk")],
)
def test_bad_region_arguments(make):
    with pytest.raises(InvalidInput):
        make()
