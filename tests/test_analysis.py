"""robustiol.analysis: the H∞ norm says when its level-set iteration did not converge."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustiol.analysis import HinfNorm, h2_norm, hinf_norm, sigma_max
from robustiol.errors import InvalidInput


def _grid_max(A, B, C, w) -> float:
    """max over the grid w of σ_max(C (jωI − A)⁻¹ B), vectorized (independent of sigma_max)."""
    n = A.shape[0]
    M = 1j * np.asarray(w)[:, None, None] * np.eye(n) - A
    G = C @ np.linalg.solve(M, np.broadcast_to(B, (len(w),) + B.shape))
    return float(np.linalg.svd(G, compute_uv=False).max())


def _oscillator(zeta: float):
    """ẍ + 2ζ ẋ + x = u, both states measured: ‖G‖∞ = 1/(2ζ√(1 − ζ²)) for the velocity."""
    A = np.array([[0.0, 1.0], [-1.0, -2.0 * zeta]])
    return A, np.array([[0.0], [1.0]]), np.eye(2)


def test_lightly_damped_max_iter_1_does_not_converge_and_says_so():
    A, B, C = _oscillator(1e-3)
    res = hinf_norm(A, B, C, max_iter=1, full_output=True)
    assert isinstance(res, HinfNorm) and not res.converged and res.iterations == 1
    full = hinf_norm(A, B, C, full_output=True)
    assert full.converged and full.iterations > 1
    # the lower bound is a value actually attained, so it is below the converged upper bound
    assert res.lower <= full.value
    assert sigma_max(A, B, C, None, 1.0) <= full.value
    with pytest.raises(RuntimeError, match="did not converge in max_iter=1"):
        hinf_norm(A, B, C, max_iter=1)


@pytest.mark.parametrize("zeta", [1e-3, 1e-2, 0.1, 0.5])
def test_converged_value_brackets_the_norm(zeta):
    A, B, C = _oscillator(zeta)
    res = hinf_norm(A, B, C, full_output=True)
    assert res.converged
    # velocity channel peak 1/(2ζ), position channel peak 1/(2ζ√(1−ζ²)); σ_max is the 2-norm
    # of both: check against a dense grid around the resonance instead of a formula
    grid = _grid_max(A, B, C, np.linspace(0.5, 1.5, 200001))
    assert grid <= res.value * (1 + 1e-12)
    assert res.value <= grid * (1 + 1e-6)
    assert res.lower <= res.value <= res.lower * (1 + 2e-10 + 1e-15)
    assert hinf_norm(A, B, C) == res.value  # the default call returns the same float


@pytest.mark.parametrize("fast", [1e3, 1e5, 1e7])
def test_stiff_system_converges_without_creeping(fast):
    """A fast mode makes ‖H‖ and the imaginary-axis tolerance large, so the slow eigenvalues of
    H(γ) stay candidates above the norm. The midpoint rule then stalls; before the stall rule
    the level crept up by 2·rtol per iteration for all 100 iterations (about 2e-8 above)."""
    A = np.zeros((3, 3))
    A[0, 0] = -fast
    A[1:, 1:] = [[-0.1, 1.0], [-1.0, -0.1]]
    B = np.ones((3, 1))
    C = np.array([[fast, 1.0, 0.0]])
    res = hinf_norm(A, B, C, full_output=True)
    assert res.converged and res.iterations < 10
    assert res.lower <= res.value <= res.lower * (1 + 2e-10 + 1e-15)
    # the resonance near ω = 1 dominates: a fine grid there stays below the bound
    grid = _grid_max(A, B, C, np.linspace(0.95, 1.05, 20001))
    assert grid <= res.value * (1 + 1e-12) and res.value <= grid * (1 + 1e-6)


def test_trivial_cases_are_converged():
    A, B, C = _oscillator(0.5)
    assert hinf_norm(A, np.zeros_like(B), C, full_output=True) == HinfNorm(0.0, True, 0.0, 0)
    D = np.array([[0.0], [3.0]])
    assert hinf_norm(A, B, np.zeros_like(C), D, full_output=True) == HinfNorm(3.0, True, 3.0, 0)
    unstable = hinf_norm(-A, B, C, full_output=True)
    assert unstable.value == math.inf and unstable.converged
    assert math.isinf(h2_norm(-A, B, C))


def test_bad_iteration_arguments():
    A, B, C = _oscillator(0.5)
    with pytest.raises(InvalidInput, match="max_iter"):
        hinf_norm(A, B, C, max_iter=0)
    with pytest.raises(InvalidInput, match="max_iter"):
        hinf_norm(A, B, C, max_iter=2.5)
    with pytest.raises(InvalidInput, match="rtol"):
        hinf_norm(A, B, C, rtol=-1.0)
