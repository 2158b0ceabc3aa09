"""Closed-loop analysis independent of any SDP solver: H∞ and H2 norms, stability.

These are what :func:`robustiol.synthesize` checks its answer with.

* :func:`hinf_norm` — the H∞ norm of (A, B, C, D) by the Hamiltonian level-set algorithm of
  Boyd & Balakrishnan (1990) (bisection-like iteration on γ: γ > ‖G‖∞ iff the Hamiltonian
  H(γ) has no eigenvalue on the imaginary axis; the imaginary eigenvalues at a level below the
  norm give the frequency intervals where σ_max(G(jω)) > γ, and the peak of σ_max at their
  midpoints is the next, higher, level). Returns an upper bound within ``rtol`` of the norm.
* :func:`h2_norm` — ‖G‖₂² = trace(C P Cᵀ), A P + P Aᵀ + B Bᵀ = 0 (controllability Gramian,
  ``scipy.linalg.solve_continuous_lyapunov``); infinite with a feedthrough D ≠ 0.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from .errors import InvalidInput

__all__ = ["hinf_norm", "h2_norm", "is_stable", "sigma_max"]


def _abcd(A, B, C, D):
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.atleast_2d(np.asarray(B, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n:
        raise InvalidInput(f"inconsistent shapes A {A.shape}, B {B.shape}, C {C.shape}")
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
    if D.shape != (C.shape[0], B.shape[1]):
        raise InvalidInput(f"D must have shape {(C.shape[0], B.shape[1])}, got {D.shape}")
    return A, B, C, D


def is_stable(A) -> bool:
    """All eigenvalues of A strictly in the open left half-plane."""
    return bool(np.all(np.linalg.eigvals(np.asarray(A, dtype=float)).real < 0))


def sigma_max(A, B, C, D, omega: float) -> float:
    """σ_max(C (jωI − A)⁻¹ B + D)."""
    A, B, C, D = _abcd(A, B, C, D)
    n = A.shape[0]
    G = C @ np.linalg.solve(1j * omega * np.eye(n) - A, B) + D
    return float(np.linalg.norm(G, 2))


def hinf_norm(A, B, C, D=None, *, rtol: float = 1e-10, max_iter: int = 100) -> float:
    """H∞ norm of G(s) = C (sI − A)⁻¹ B + D (A must be stable), by Boyd–Balakrishnan.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, k) array_like
    C : (q, n) array_like
    D : (q, k) array_like, optional
    rtol : float
        The result γ satisfies ‖G‖∞ ≤ γ ≤ (1 + 2 rtol)·‖G‖∞.

    Returns
    -------
    float
        ``inf`` if A is not stable.
    """
    A, B, C, D = _abcd(A, B, C, D)
    n = A.shape[0]
    eigA = np.linalg.eigvals(A)
    if n and np.any(eigA.real >= 0):
        return math.inf
    if n == 0 or not np.any(B) or not np.any(C):
        return float(np.linalg.norm(D, 2)) if D.size else 0.0
    # initial lower bound: D, ω = 0 and the frequency of the least damped pole
    cands = [0.0]
    k = int(np.argmax(np.abs(eigA.imag / np.maximum(np.abs(eigA), 1e-300))))
    cands.append(float(abs(eigA[k])))
    lb = max([float(np.linalg.norm(D, 2)) if D.size else 0.0] + [sigma_max(A, B, C, D, w) for w in cands])
    if lb == 0.0:
        return 0.0
    scale = np.linalg.norm(A, 1) + 1.0
    for _ in range(max_iter):
        g = (1.0 + 2.0 * rtol) * lb
        R = g * g * np.eye(D.shape[1]) - D.T @ D
        Ri = np.linalg.inv(R)
        Ah = A + B @ Ri @ D.T @ C
        S = np.eye(D.shape[0]) + D @ Ri @ D.T
        H = np.block([[Ah, B @ Ri @ B.T], [-C.T @ S @ C, -Ah.T]])
        ev = np.linalg.eigvals(H)
        tol = 1e-8 * (np.linalg.norm(H, 1) + scale)
        w = np.sort(np.abs(ev[np.abs(ev.real) < tol].imag))
        if w.size == 0:
            return float(g)
        w = np.unique(np.round(w, 14))
        if w.size == 1:
            mids = [w[0]]
        else:
            mids = list(0.5 * (w[:-1] + w[1:]))
        # g is below the norm (H has imaginary eigenvalues), so the next level is at least g
        lb = max(g, max(sigma_max(A, B, C, D, m) for m in mids))
    return float((1.0 + 2.0 * rtol) * lb)


def h2_norm(A, B, C, D=None) -> float:
    """H2 norm of G(s) = C (sI − A)⁻¹ B + D.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, k) array_like
    C : (q, n) array_like
    D : (q, k) array_like, optional

    Returns
    -------
    float
        sqrt(trace(C P Cᵀ)) with A P + P Aᵀ + B Bᵀ = 0; ``inf`` if A is not stable or D ≠ 0.
    """
    A, B, C, D = _abcd(A, B, C, D)
    if np.any(D):
        return math.inf
    if A.shape[0] and np.any(np.linalg.eigvals(A).real >= 0):
        return math.inf
    P = sla.solve_continuous_lyapunov(A, -B @ B.T)
    return float(math.sqrt(max(float(np.trace(C @ P @ C.T)), 0.0)))
