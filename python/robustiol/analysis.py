"""Closed-loop analysis independent of any SDP solver: H∞ and H2 norms, stability.

These are what :func:`robustiol.synthesize` checks its answer with.

* :func:`hinf_norm` — the H∞ norm of (A, B, C, D) by the Hamiltonian level-set algorithm of
  Boyd & Balakrishnan (1990) (bisection-like iteration on γ: γ > ‖G‖∞ iff the Hamiltonian
  H(γ) has no eigenvalue on the imaginary axis; the imaginary eigenvalues at a level below the
  norm give the frequency intervals where σ_max(G(jω)) > γ, and the peak of σ_max at their
  midpoints is the next, higher, level). On convergence it returns an upper bound within
  ``rtol`` of the norm. Eigenvalues count as imaginary within 1e-8·(‖H‖₁ + ‖A‖₁ + 1), a loose
  test that keeps every true crossing frequency among the candidates; in stiff closed loops
  (a fast high-gain mode makes ‖H‖ large) slow eigenvalues then stay candidates above the
  norm, so when no σ_max at the midpoints, nor a golden-section maximum of σ_max on each
  interval between candidates, exceeds the level, the level is accepted as above the norm
  (without this stall rule the level crept up by 2·rtol per iteration until ``max_iter``). When the iteration does not close the bracket in ``max_iter`` level
  sets it says so: the default call raises :class:`RuntimeError`, and
  ``full_output=True`` returns a :class:`HinfNorm` whose ``converged`` is False and whose
  ``lower`` is the best lower bound found (a value σ_max(G(jω)) actually attained).
* :func:`h2_norm` — ‖G‖₂² = trace(C P Cᵀ), A P + P Aᵀ + B Bᵀ = 0 (controllability Gramian,
  ``scipy.linalg.solve_continuous_lyapunov``); infinite with a feedthrough D ≠ 0.

Why a builtin :class:`RuntimeError` for non-convergence: it is not a bad argument
(:class:`~robustiol.errors.InvalidInput`) nor an infeasible design, and the exceptions of
:mod:`robustiol.errors` are maintained there; a caller that must not raise asks for
``full_output=True`` and reads ``converged``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg as sla

from . import checks
from .errors import InvalidInput

__all__ = ["hinf_norm", "HinfNorm", "h2_norm", "is_stable", "sigma_max"]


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


class HinfNorm(NamedTuple):
    """What :func:`hinf_norm` found, with ``full_output=True``.

    Attributes
    ----------
    value : float
        Converged: an upper bound with ‖G‖∞ ≤ value ≤ (1 + 2 rtol)·‖G‖∞ (``inf`` if A is not
        stable). Not converged: the last level tried, (1 + 2 rtol)·``lower``, which is *not*
        known to be above the norm.
    converged : bool
        Whether the last level was certified to lie above the norm (its Hamiltonian has no
        eigenvalue on the imaginary axis).
    lower : float
        A lower bound: the largest σ_max(G(jω)) actually evaluated (‖D‖ when B or C vanish,
        ``inf`` for an unstable A).
    iterations : int
        Level sets tried (Hamiltonian eigenvalue problems solved).
    """

    value: float
    converged: bool
    lower: float
    iterations: int


def hinf_norm(
    A, B, C, D=None, *, rtol: float = 1e-10, max_iter: int = 100, full_output: bool = False
) -> float | HinfNorm:
    """H∞ norm of G(s) = C (sI − A)⁻¹ B + D (A must be stable), by Boyd–Balakrishnan.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, k) array_like
    C : (q, n) array_like
    D : (q, k) array_like, optional
    rtol : float
        On convergence the result γ satisfies ‖G‖∞ ≤ γ ≤ (1 + 2 rtol)·‖G‖∞.
    max_iter : int
        Most level sets (Hamiltonian eigenvalue problems) to try; ≥ 1. The iteration converges
        quadratically (Boyd & Balakrishnan 1990), typically in 2–6 level sets.
    full_output : bool
        If True, return a :class:`HinfNorm` (value, converged, lower, iterations) instead of
        raising when the iteration does not converge.

    Returns
    -------
    float or HinfNorm
        The norm (an upper bound within ``rtol``), ``inf`` if A is not stable; with
        ``full_output=True`` the :class:`HinfNorm` record.

    Raises
    ------
    RuntimeError
        The level-set iteration did not converge in ``max_iter`` iterations (and
        ``full_output`` is False): the message gives the bracket reached.
    InvalidInput
        Inconsistent shapes, or ``max_iter`` < 1.
    """
    A, B, C, D = _abcd(A, B, C, D)
    max_iter = checks.integer(max_iter, "max_iter", minimum=1)
    if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and rtol > 0):
        raise InvalidInput(f"rtol must be a positive finite number, got {rtol!r}")

    def done(value: float, converged: bool, lower: float, it: int):
        if full_output:
            return HinfNorm(float(value), bool(converged), float(lower), int(it))
        if not converged:
            raise RuntimeError(
                f"hinf_norm did not converge in max_iter={max_iter} level sets: the norm is at "
                f"least {lower:.12g}, but the level {value:.12g} was not certified to lie above "
                f"it (rtol {rtol:g}). Raise max_iter, or pass full_output=True to get the "
                "bracket without an exception"
            )
        return float(value)

    n = A.shape[0]
    eigA = np.linalg.eigvals(A)
    if n and np.any(eigA.real >= 0):
        return done(math.inf, True, math.inf, 0)
    if n == 0 or not np.any(B) or not np.any(C):
        v = float(np.linalg.norm(D, 2)) if D.size else 0.0
        return done(v, True, v, 0)
    # initial lower bound: D, ω = 0 and the frequency of the least damped pole
    cands = [0.0]
    k = int(np.argmax(np.abs(eigA.imag / np.maximum(np.abs(eigA), 1e-300))))
    cands.append(float(abs(eigA[k])))
    lb = max([float(np.linalg.norm(D, 2)) if D.size else 0.0] + [sigma_max(A, B, C, D, w) for w in cands])
    attained = lb  # the largest σ_max(G(jω)) actually evaluated: a lower bound of the norm
    if lb == 0.0:
        return done(0.0, True, 0.0, 0)
    scale = np.linalg.norm(A, 1) + 1.0
    for it in range(1, max_iter + 1):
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
            return done(g, True, attained, it)
        w = np.unique(np.round(w, 14))
        if w.size == 1:
            mids = [w[0]]
        else:
            mids = list(0.5 * (w[:-1] + w[1:]))
        # g is below the norm (H has imaginary eigenvalues), so the next level is at least g
        peak = max(sigma_max(A, B, C, D, m) for m in mids)
        if peak <= g:
            # Stall: H(g) has eigenvalues within tol of the axis, yet σ_max at the midpoints
            # between them does not exceed g. Every true crossing frequency is among the
            # candidates (tol is loose), so if g were below the norm some interval between
            # consecutive candidates would lie where σ_max > g. Look for it by maximizing
            # σ_max on each interval; finding none, g is above the norm to the resolution of
            # the eigenvalues (stiff closed loops, e.g. high-gain designs, make ‖H‖ and tol
            # large: then the midpoint rule alone would creep by 2·rtol per iteration).
            peak = max(peak, _refine(A, B, C, D, w))
            if peak <= g:
                return done(g, True, max(attained, peak), it)
        attained = max(attained, peak)
        lb = max(g, peak)
    return done((1.0 + 2.0 * rtol) * lb, False, attained, max_iter)


def _refine(A, B, C, D, w: np.ndarray, iters: int = 40) -> float:
    """Largest σ_max(G(jω)) found by golden-section search on each interval between
    consecutive candidate frequencies ``w`` (sorted, ≥ 0) and on [0, w_0]; a lower bound."""
    edges = np.concatenate([[0.0], w]) if w[0] > 0 else np.asarray(w, dtype=float)
    best = -math.inf
    r = 0.5 * (math.sqrt(5.0) - 1.0)
    for a, b in zip(edges[:-1], edges[1:]):
        if not b > a:
            continue
        # search in log ω when the interval spans decades (flat, stiff responses), else in ω
        logs = a > 0 and b > 10.0 * a
        lo, hi = (math.log(a), math.log(b)) if logs else (a, b)
        f = (lambda x: sigma_max(A, B, C, D, math.exp(x))) if logs else (lambda x: sigma_max(A, B, C, D, x))
        x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
        f1, f2 = f(x1), f(x2)
        for _ in range(iters):
            if f1 >= f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - r * (hi - lo)
                f1 = f(x1)
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + r * (hi - lo)
                f2 = f(x2)
        best = max(best, f1, f2)
    return best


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
