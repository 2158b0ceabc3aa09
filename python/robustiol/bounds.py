"""Bounds over boxes for Lemma 2: the range of a function of θ, and the size of the rest d.

Two kinds, and every result says which it is:

* **certified** — :func:`certified_max`, :func:`certified_range`, :func:`certified_rest_bound`:
  rigorous enclosures by branch and bound on outward-rounded interval arithmetic over the
  expression's tape (the Rust core's ``Program.maximize``), intersected with the mean-value
  form f(X) ⊆ f(c) + ∇f(X)·(X − c) (Moore, Kearfott & Cloud, *Introduction to Interval
  Analysis*, 2009, §6; Hansen & Walster, *Global Optimization Using Interval Analysis*, 2004).
  The upper bound is never below the true supremum, however narrow a peak; the search stops at
  a relative gap ``rel_tol`` or a budget of boxes, and then says whether it converged.
* **estimates** — :func:`range_over_box`, :func:`rest_bound`: the largest values found by
  sampling (scrambled Sobol points, box corners) and local maximization (L-BFGS-B). They
  approach the extremum from inside: a narrow peak between samples can be missed.

:func:`robustiol.uncertainty.characterize` uses the certified ones by default (``bound=``) and
reports the value found at points beside them, so the ratio shows how tight the bound is.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Callable, Sequence

from dataclasses import dataclass

import numpy as np
import sympy as sp

from .compile import compile_tape
from .progress import Progress
from .errors import InvalidInput, InvalidModel

__all__ = [
    "CertifiedMax",
    "certified_max",
    "certified_range",
    "certified_rest_bound",
    "range_over_box",
    "rest_bound",
    "BOUND_REL_TOL",
    "BOUND_MAX_BOXES",
]

#: Default relative gap at which a certified search stops (upper − lower ≤ rel_tol·|lower|).
BOUND_REL_TOL = 1e-3
#: Default budget of boxes per certified search.
BOUND_MAX_BOXES = 200_000


@dataclass(frozen=True)
class CertifiedMax:
    """A certified bound of a maximum over a box.

    Attributes
    ----------
    upper : float
        ≥ the true maximum (certified by interval arithmetic).
    lower : float
        A value the function reaches, at ``argmax``: ≤ the true maximum (found at points).
    argmax : (d,) ndarray
    boxes : int
        Boxes the branch and bound evaluated.
    converged : bool
        Whether upper − lower met the requested tolerance (else the budget ran out; ``upper`` is
        still a valid bound, only looser).
    """

    upper: float
    lower: float
    argmax: np.ndarray
    boxes: int
    converged: bool

    @property
    def tightness(self) -> float:
        """upper / lower (≥ 1; ``inf`` when lower is 0)."""
        return self.upper / self.lower if self.lower > 0 else (1.0 if self.upper == 0 else math.inf)


def certified_max(
    expr: sp.Expr,
    symbols: Sequence[sp.Symbol],
    box: np.ndarray,
    *,
    mode: str = "abs",
    rel_tol: float = BOUND_REL_TOL,
    abs_tol: float = 0.0,
    max_boxes: int = BOUND_MAX_BOXES,
    what: str = "the expression",
    mean_value: bool = True,
) -> CertifiedMax:
    """A certified bound of max f (``mode="max"``), max −f (``"min"``) or max |f| (``"abs"``)
    over a box (see the module docstring).

    Parameters
    ----------
    expr : sympy Expr
        In ``symbols`` (and numbers only).
    symbols : sequence of d Symbol
    box : (d, 2) array_like
        (low, high) per symbol; low == high fixes it.
    mode : {"abs", "max", "min"}
    rel_tol, abs_tol : float
        Stop when upper − lower ≤ max(abs_tol, rel_tol·|lower|).
    max_boxes : int
        Budget of boxes.
    what : str
        Names the expression in error messages.
    mean_value : bool
        Intersect each box's enclosure with the mean-value form built from the symbolic
        gradient (much faster where first-order terms cancel); False for expressions whose
        derivative the tape cannot encode (|·| of a non-constant).

    Returns
    -------
    CertifiedMax

    Raises
    ------
    InvalidInput
        The expression has other free symbols, or is possibly undefined somewhere in the box
        (a division by an interval holding 0, a log of one reaching ≤ 0): choose a box where it
        is defined.
    """
    symbols = list(symbols)
    b = np.asarray(box, dtype=np.float64).reshape(len(symbols), 2)
    expr = sp.sympify(expr)
    extra = expr.free_symbols - set(symbols)
    if extra:
        raise InvalidInput(f"{what} has symbols {sorted(map(str, extra))} besides {[str(s) for s in symbols]}")
    # Coordinates the expression does not depend on are fixed (anywhere: exactly the same bound).
    b = b.copy()
    for i, s in enumerate(symbols):
        if s not in expr.free_symbols:
            b[i] = b[i, 0]
    varying = [i for i in range(len(symbols)) if b[i, 1] > b[i, 0]]
    grads = [sp.diff(expr, symbols[i]) for i in varying] if mean_value else []
    tape = compile_tape([expr, *grads], symbols)
    res = tape.program.maximize(
        0,
        np.ascontiguousarray(b[:, 0]),
        np.ascontiguousarray(b[:, 1]),
        mode=mode,
        gradient=[(slot, 1 + k) for k, slot in enumerate(varying)] if mean_value else None,
        rel_tol=float(rel_tol),
        abs_tol=float(abs_tol),
        max_boxes=int(max_boxes),
    )
    if res["undefined"]:
        raise InvalidInput(
            f"{what} is possibly undefined (a division by zero, a log or square root of a negative, an "
            f"overflow) somewhere in the box {b.tolist()}: no finite bound exists there; choose a box where it is defined"
        )
    return CertifiedMax(float(res["upper"]), float(res["lower"]), np.asarray(res["argmax"], dtype=float),
                        int(res["boxes"]), bool(res["converged"]))


def certified_range(expr: sp.Expr, symbols: Sequence[sp.Symbol], box: np.ndarray, **kwargs: Any) -> tuple[float, float, bool]:
    """A certified enclosure [lo, hi] of the range of ``expr`` over ``box`` (the
    :func:`certified_max` of f and of −f); the third value says whether both searches
    converged."""
    hi = certified_max(expr, symbols, box, mode="max", **kwargs)
    lo = certified_max(expr, symbols, box, mode="min", **kwargs)
    return -lo.upper, hi.upper, lo.converged and hi.converged


def certified_rest_bound(
    rest: Sequence[sp.Expr],
    states: Sequence[sp.Symbol],
    thetas: Sequence[sp.Symbol],
    vs: Sequence[sp.Symbol],
    region: np.ndarray,
    Theta: np.ndarray,
    v_bound: np.ndarray | None,
    *,
    rel_tol: float = BOUND_REL_TOL,
    max_boxes: int = BOUND_MAX_BOXES,
    progress: Any = None,
) -> tuple[list[CertifiedMax], np.ndarray, list[bool]]:
    """max over region × Θ (× |v_k| ≤ v_bound_k) of |d_i(x, θ, v)| per channel, certified
    (eq. 34: W_d), and the certified max of |Γ(x, θ) − Γ(x_s, θ)| entries (what multiplies v
    in the rest: ∂d_i/∂v_j, the rest being affine in v).

    Parameters
    ----------
    rest : sequence of r sympy Expr
        d(x, θ, v) of Lemma 2 (eq. 33), constants as numbers.
    states, thetas, vs : sequences of Symbol
    region : (n, 2) ndarray
    Theta : (p, 2) ndarray
    v_bound : (m,) ndarray or None
        With a bound, v ranges over [−v_bound, v_bound] and W_d covers the input rest; without,
        v = 0 and the input rest is bounded on its own.
    rel_tol, max_boxes
        As :func:`certified_max`.
    progress : None, bool or callable(done, total)
        Over the r channels and r·m input-rest entries (:mod:`robustiol.progress`).

    Returns
    -------
    channels : list of r CertifiedMax
    input_bound : (r, m) ndarray
        Certified max |∂d_i/∂v_j|.
    input_converged : list of bool
    """
    m = len(vs)
    vb = np.zeros(m) if v_bound is None else np.asarray(v_bound, dtype=float)
    symbols = [*states, *thetas, *vs]
    box = np.vstack([region, Theta, np.column_stack([-vb, vb])])
    channels = []
    with Progress(progress, len(rest) * (1 + m), unit="bound", desc="W_d: certified bounds") as bar:
        for i, d in enumerate(rest):
            channels.append(certified_max(d, symbols, box, mode="abs", rel_tol=rel_tol, max_boxes=max_boxes,
                                          what=f"the rest d_{i + 1} (eq. 33)"))
            bar.step()
        converged: list[bool] = []
        input_bound = np.zeros((len(rest), m))
        for i, d in enumerate(rest):
            for j, v in enumerate(vs):
                gij = sp.diff(d, v)
                if gij != 0:
                    cm = certified_max(gij, symbols, box, mode="abs", rel_tol=rel_tol, max_boxes=max_boxes,
                                       what=f"the input rest ∂d_{i + 1}/∂v_{j + 1}")
                    input_bound[i, j] = cm.upper
                    converged.append(cm.converged)
                bar.step()
    return channels, input_bound, converged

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
