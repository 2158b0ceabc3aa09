"""Bounds over boxes for Lemma 2: the range of a function of θ, and the size of the rest d.

Both are **estimates** found by sampling (scrambled Sobol points, box corners) and local
maximization (L-BFGS-B): they approach the true extremum from inside, so a narrow peak between
samples can be missed. :func:`robustiol.uncertainty.characterize` says so in its notes and offers
``W_d_margin`` as a guard.

* :func:`range_over_box` — min and max of ψ(θ) over Θ (the ``"overbound"`` method's ψ ranges);
* :func:`rest_bound` — max over region × Θ of |d_i(x, θ, v)| per channel (eq. 34: W_d).
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Callable, Sequence

import numpy as np
import sympy as sp

from .errors import InvalidInput, InvalidModel

__all__ = ["range_over_box", "rest_bound"]

_CORNERS_MAX_DIM = 12  # add the 2^d corners of the (x, θ) box to the W_d samples up to this d


def range_over_box(phi: sp.Expr, thetas: Sequence[sp.Symbol], box: np.ndarray, seed: int) -> tuple[float, float]:
    """The range of φ(θ) over a box of θ — an estimate: corners, 1024 Sobol samples, then
    local refinement (L-BFGS-B) from the three best; widened by 1e-12 relative.

    Parameters
    ----------
    phi : sympy Expr
        In (some of) ``thetas``.
    thetas : sequence of p Symbol
    box : (p, 2) ndarray
        (low, high) per θ.
    seed : int
        Seed of the scrambled Sobol points.

    Returns
    -------
    (float, float)
        The smallest and largest value found.

    Raises
    ------
    InvalidModel
        φ is not finite at a sample.
    """
    from scipy.optimize import minimize
    from scipy.stats import qmc

    syms = sorted(phi.free_symbols & set(thetas), key=lambda s: list(thetas).index(s))
    idx = [list(thetas).index(s) for s in syms]
    sub = box[idx]
    d = len(syms)
    raw = sp.lambdify([syms], phi, "numpy")
    lo, w = sub[:, 0], sub[:, 1] - sub[:, 0]

    def ev(U: np.ndarray) -> np.ndarray:
        P = lo[:, None] + w[:, None] * U
        return np.broadcast_to(np.asarray(raw(P), dtype=float), (U.shape[1],))

    U = qmc.Sobol(d, scramble=True, seed=seed).random_base2(10).T
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=d))).T
    U = np.hstack([U, corners, np.full((d, 1), 0.5)])
    with np.errstate(all="ignore"):
        vals = ev(U)
    if not np.all(np.isfinite(vals)):
        raise InvalidModel(f"{phi} is not finite everywhere in the parameter box {sub.tolist()}")
    bounds = []
    for sign in (1.0, -1.0):
        best = float(np.min(sign * vals))
        for k in np.argsort(sign * vals)[:3]:
            res = minimize(lambda u: float(sign * ev(u.reshape(d, 1))[0]), U[:, k], method="L-BFGS-B",
                           bounds=[(0.0, 1.0)] * d)
            if np.isfinite(res.fun):
                best = min(best, float(res.fun))
        bounds.append(sign * best)
    mn, mx = bounds[0], bounds[1]
    pad = 1e-12 * max(abs(mn), abs(mx), 1e-300)
    return mn - pad, mx + pad


def rest_bound(rest_fn: Callable[..., Any], r: int, m: int, region: np.ndarray, Theta: np.ndarray, v_bound: np.ndarray | None,
         samples: int, seed: int, starts: int) -> tuple[np.ndarray, list[dict[str, Any]], np.ndarray]:
    """max over region × Θ of |d_i| (eq. 34) — an estimate from below: Sobol samples (plus the
    box's centre and, for n + p ≤ 12, its corners), then L-BFGS-B from the ``starts`` worst.

    Parameters
    ----------
    rest_fn : callable (x (n, N), θ (p, N), v (m arrays of N)) → r arrays of N
        The lambdified rest d(x, θ, v) of Lemma 2 (eq. 33).
    r, m : int
        Rows of the rest, inputs.
    region : (n, 2) ndarray
        The box in x.
    Theta : (p, 2) ndarray
        The box in θ.
    v_bound : (m,) ndarray or None
        With a bound on |v_k|, each channel's maximum covers the input rest (Γ − Γ_s) v too.
    samples, seed, starts : int
        Sobol points (rounded up to a power of two), their seed, local maximizations per channel.

    Returns
    -------
    bounds : (r,) ndarray
        The largest |d_i| found per channel.
    argmax : list of r dict
        ``{"x", "theta", "v", "value"}`` where each was found.
    input_bound : (r, m) ndarray
        The largest |Γ(x, θ) − Γ(x_s, θ)| found.

    Raises
    ------
    InvalidInput
        The rest is not finite at a sample.
    """
    from scipy.optimize import minimize
    from scipy.stats import qmc

    n, p = region.shape[0], Theta.shape[0]
    box = np.vstack([region, Theta])
    dim = n + p
    lo, w = box[:, 0], box[:, 1] - box[:, 0]
    k = max(int(math.ceil(math.log2(max(samples, 2)))), 1)
    U = qmc.Sobol(dim, scramble=True, seed=seed).random_base2(k)
    extra = [np.full((1, dim), 0.5)]
    if dim <= _CORNERS_MAX_DIM:
        extra.append(np.array(list(itertools.product((0.0, 1.0), repeat=dim))))
    U = np.vstack([U, *extra])
    vb = np.zeros(m) if v_bound is None else v_bound

    def parts(Uc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = lo[None, :] + w[None, :] * Uc
        N = P.shape[0]
        out = rest_fn(P[:, :n].T, P[:, n:].T, [np.zeros(N)] * m)
        d0 = np.stack([np.broadcast_to(np.asarray(o, dtype=float), (N,)) for o in out], axis=1)
        G = np.zeros((N, r, m))
        for j in range(m):
            e = [np.zeros(N)] * m
            e[j] = np.ones(N)
            outj = rest_fn(P[:, :n].T, P[:, n:].T, e)
            G[:, :, j] = np.stack([np.broadcast_to(np.asarray(o, dtype=float), (N,)) for o in outj], axis=1) - d0
        return d0, G

    with np.errstate(all="ignore"):
        d0, G = parts(U)
    if not (np.all(np.isfinite(d0)) and np.all(np.isfinite(G))):
        bad = np.nonzero(~np.isfinite(d0).all(axis=1) | ~np.isfinite(G).all(axis=(1, 2)))[0][0]
        P = lo + w * U[bad]
        raise InvalidInput(
            f"the higher-order rest is not finite at x = {P[:n].tolist()}, θ = {P[n:].tolist()} in the region; "
            f"choose a region where the model and the nominal inner loop are defined"
        )
    obj = np.abs(d0) + np.abs(G) @ vb  # (N, r)
    input_bound = np.max(np.abs(G), axis=0)
    bounds = np.zeros(r)
    argmax: list[dict[str, Any]] = []
    free = w > 0
    for i in range(r):
        col = obj[:, i]
        best_val = float(np.max(col))
        best_u = U[int(np.argmax(col))].copy()
        if best_val > 0 and np.any(free):
            for kk in np.argsort(-col)[:starts]:
                u0 = U[kk]

                def f(uf: np.ndarray, _u0: np.ndarray = u0) -> float:
                    uu = _u0.copy()
                    uu[free] = uf
                    a, g = parts(uu[None, :])
                    val = float(abs(a[0, i]) + np.abs(g[0, i]) @ vb)
                    return -val if np.isfinite(val) else 0.0

                with np.errstate(all="ignore"):
                    res = minimize(f, u0[free], method="L-BFGS-B", bounds=[(0.0, 1.0)] * int(free.sum()),
                                   options={"maxiter": 200})
                if -res.fun > best_val:
                    best_val = float(-res.fun)
                    best_u = u0.copy()
                    best_u[free] = res.x
        P = lo + w * best_u
        bounds[i] = best_val
        with np.errstate(all="ignore"):
            a, g = parts(best_u[None, :])
        sgn = 1.0 if a[0, i] >= 0 else -1.0
        v_worst = vb * np.where(g[0, i] >= 0, sgn, -sgn)  # the v, |v_k| ≤ v_bound_k, that attains it
        argmax.append({"x": P[:n].copy(), "theta": P[n:].copy(), "v": v_worst, "value": best_val})
    return bounds, argmax, input_bound
