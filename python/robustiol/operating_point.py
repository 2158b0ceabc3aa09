"""Operating points: steady states of ẋ = f(x, θ) + g(x, θ) u from set-points and input values.

A steady state has n + m unknowns (x, u) and n equations f(x, θ) + g(x, θ) u = 0; the
remaining m come from the user as output set-points y_i = h_i(x) = value and/or fixed input
values u_j = value — exactly m of them altogether. The square system is solved with SciPy
(``root``, Powell hybrid, with the symbolic Jacobian) from the guess and a few perturbed
starts; a solution is accepted only when its residual is small relative to the size of the
terms that cancel in it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np
import sympy as sp
from scipy.optimize import root

from ._symbolic import magnitude
from . import checks
from .errors import InvalidInput, NoSteadyState

if TYPE_CHECKING:  # pragma: no cover
    from .model import Model

__all__ = ["OperatingPoint", "steady_state"]


@dataclass(frozen=True)
class OperatingPoint:
    """A steady state of the model: states x_s, inputs u_s, outputs y_s = h(x_s).

    Attributes
    ----------
    x : (n,) ndarray
    u : (m,) ndarray
    y : (m,) ndarray
    theta : dict str → float
        The parameter values it is a steady state for (nominal by default).
    residual : float
        max_i |f_i + g_i u| / scale_i at the solution (scale_i: the sum of the magnitudes of
        the terms of equation i plus Σ_k |∂_k e_i| (|w_k| + 10⁻³ max|w|), w the unknowns).
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    theta: dict[str, float] = field(default_factory=dict)
    residual: float = 0.0

    def __repr__(self) -> str:
        def fmt(a: np.ndarray) -> str:
            return "[" + ", ".join(f"{v:.6g}" for v in a) + "]"

        return f"OperatingPoint(x={fmt(self.x)}, u={fmt(self.u)}, y={fmt(self.y)})"


def _lookup(model: "Model", key: Any, kind: str) -> int:
    seq = list(model.h) if kind == "outputs" else list(model.inputs)
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        if 0 <= key < len(seq):
            return int(key)
        raise InvalidInput(f"{kind}: index {key} out of range 0..{len(seq) - 1}")
    for i, e in enumerate(seq):
        if key == e or (isinstance(key, str) and key == str(e)):
            return i
    raise InvalidInput(f"{kind}: {key!r} is none of the model's {kind} {[str(e) for e in seq]}")


def _specs(model: "Model", spec: Any, kind: str) -> dict[int, float]:
    if spec is None:
        return {}
    size = model.m
    items: list[tuple[Any, Any]]
    if isinstance(spec, Mapping):
        items = list(spec.items())
    else:
        vals = list(np.ravel(np.asarray(spec, dtype=object)))
        if len(vals) != size:
            raise InvalidInput(f"{kind} as a sequence must have {size} entries (None for free), got {len(vals)}")
        items = [(i, v) for i, v in enumerate(vals) if v is not None]
    out: dict[int, float] = {}
    for key, val in items:
        i = _lookup(model, key, kind)
        try:
            v = float(val)
        except (TypeError, ValueError):
            raise InvalidInput(f"{kind}[{key}] must be a number, got {val!r}") from None
        if not np.isfinite(v):
            raise InvalidInput(f"{kind}[{key}] must be finite, got {v}")
        out[i] = v
    return out


def steady_state(
    model: "Model",
    outputs: Any = None,
    inputs: Any = None,
    guess: Any = None,
    theta: Mapping[Any, float] | None = None,
    *,
    tol: float = 1e-9,
    tries: int = 12,
    seed: int = 0,
) -> OperatingPoint:
    """Solves f(x, θ) + g(x, θ) u = 0 with m given output set-points and/or input values.

    Parameters
    ----------
    model : Model
    outputs : mapping (output expression, its string, or index) → value, or (m,) sequence
        with None for the free ones, optional
        Output set-points y_i = h_i(x_s).
    inputs : mapping (input Symbol, its name, or index) → value, or (m,) sequence with None,
        optional
        Fixed input values u_j.
    guess : (n,) or (n + m,) array_like, or mapping Symbol/name → value, optional
        Starting states (and inputs). Default: 1 for every state, except states that are
        themselves outputs with a set-point, which start there.
    theta : mapping parameter (Symbol or name) → value, or (p,) array_like, optional
        Physical parameter values (default nominal θ_o; see :class:`robustiol.parameters.ParameterSpace`).
    tol : float
        Accepted relative residual.
    tries : int
        Number of starts (the guess, then perturbed copies of it).

    Returns
    -------
    OperatingPoint

    Raises
    ------
    InvalidInput
        When the number of specifications is not m (the message says which are missing or
        extra), or a key names no output/input.
    NoSteadyState
        When no start converged to a solution with a small residual.
    """
    tol = checks.number(tol, "tol", positive=True)
    tries = checks.integer(tries, "tries", minimum=1)
    seed = checks.integer(seed, "seed", minimum=0)
    n, m = model.n, model.m
    ys = _specs(model, outputs, "outputs")
    us = _specs(model, inputs, "inputs")
    k = len(ys) + len(us)
    if k != m:
        given = [f"y = {model.h[i]}" for i in ys] + [f"u = {model.inputs[j]}" for j in us]
        free = [f"{model.h[i]}" for i in range(m) if i not in ys] + [f"{model.inputs[j]}" for j in range(m) if j not in us]
        if k < m:
            detail = f"{m - k} missing: give {m - k} more of the output set-points / input values {free}"
        else:
            detail = f"{k - m} extra: give only {m}"
        raise InvalidInput(
            f"a steady state has n + m = {n + m} unknowns (x, u) and n = {n} equations f + g u = 0, so it "
            f"needs exactly m = {m} output set-points and/or input values; got {k} "
            f"({', '.join(given) or 'none'}): {detail}"
        )
    theta_subs = model.theta.subs(theta)
    f = model.f.subs(theta_subs)
    g = model.g.subs(theta_subs)
    const_subs = {s: sp.Float(v) for s, v in model.constants.items()}
    free_u = [j for j in range(m) if j not in us]
    u_vec = [sp.Float(us[j]) if j in us else model.inputs[j] for j in range(m)]
    dyn = [sp.expand(f[i] + sum(g[i, j] * u_vec[j] for j in range(m)), deep=False) for i in range(n)]
    dyn = [e.subs(const_subs) for e in dyn]
    outs = [(model.h[i] - ys[i]).subs(const_subs) for i in ys]
    eqs = dyn + outs
    unknowns = list(model.states) + [model.inputs[j] for j in free_u]
    scales = [magnitude(e) for e in dyn] + [sp.Abs(model.h[i].subs(const_subs)) + abs(ys[i]) for i in ys]
    F = sp.lambdify([unknowns], eqs, "numpy", cse=True)
    J = sp.lambdify([unknowns], sp.Matrix(eqs).jacobian(unknowns), "numpy", cse=True)
    S = sp.lambdify([unknowns], scales, "numpy", cse=True)

    def res(w: np.ndarray) -> np.ndarray:
        return np.asarray(F(w), dtype=float).reshape(-1)

    def jac(w: np.ndarray) -> np.ndarray:
        return np.asarray(J(w), dtype=float).reshape(len(eqs), len(unknowns))

    def rel_residual(w: np.ndarray) -> float:
        # Relative to the size of the terms that cancel, and to what a change of the
        # unknowns in their last digits would cause (for equations whose terms all vanish
        # at the solution, e.g. a state that settles at 0).
        r = np.abs(res(w))
        s = np.abs(np.asarray(S(w), dtype=float).reshape(-1))
        sens = np.abs(jac(w)) @ (np.abs(w) + 1e-3 * float(np.max(np.abs(w), initial=0.0)))
        return float(np.max(r / np.maximum(s + sens, 1e-300))) if r.size else 0.0

    w0 = _initial(model, guess, ys, us, free_u)
    rng = np.random.default_rng(seed)
    best: tuple[float, np.ndarray] | None = None
    starts = [w0]
    for t in range(1, tries):
        spread = 0.1 * t
        starts.append(w0 * (1 + spread * rng.uniform(-1, 1, w0.shape)) + spread * rng.uniform(-1, 1, w0.shape) * (w0 == 0))
    with np.errstate(all="ignore"):
        for start in starts:
            try:
                sol = root(res, start, jac=jac, method="hybr", options={"xtol": 1e-13})
            except (ValueError, ZeroDivisionError, OverflowError, FloatingPointError):
                continue
            w = sol.x
            if not np.all(np.isfinite(w)):
                continue
            rr = rel_residual(w)
            if np.isfinite(rr) and (best is None or rr < best[0]):
                best = (rr, w)
            if rr <= tol:
                break
    if best is None or not best[0] <= tol:
        extra = "" if best is None else f" (best relative residual {best[0]:.3g} at x = {best[1][:n].tolist()})"
        raise NoSteadyState(
            f"no steady state found from {len(starts)} starts around {w0.tolist()}{extra}; "
            f"try a guess closer to the expected steady state"
        )
    w = _forced_zeros(best[1], dyn, list(model.states), rel_residual, tol)
    x = np.array(w[:n], dtype=float)
    u = np.array([us[j] if j in us else w[n + free_u.index(j)] for j in range(m)], dtype=float)
    hy = sp.lambdify([list(model.states)], [e.subs(const_subs) for e in model.h], "numpy")
    y = np.asarray(hy(x), dtype=float).reshape(-1)
    return OperatingPoint(
        x=x, u=u, y=y, theta={s.name: float(v) for s, v in theta_subs.items()}, residual=best[0]
    )


def _forced_zeros(w: np.ndarray, dyn: list[sp.Expr], states: list[sp.Symbol], rel_residual: Any, tol: float) -> np.ndarray:
    """``w`` with exact zeros where a state equation forces them: an equation that is a
    constant times one state (ẋ_i = c·x_j, the velocity of a mechanism) makes x_j = 0 at every
    steady state, and the solver's −2.8e-35 there would only seed float noise downstream
    (spurious θ-terms in Lemma 2). Kept only if the residual stays within ``tol``."""
    out = w.copy()
    for e in dyn:
        syms = e.free_symbols
        if len(syms) == 1:
            (x_j,) = syms
            if x_j in states and e.is_polynomial(x_j) and sp.degree(e, x_j) == 1 and e.subs(x_j, 0) == 0:
                out[states.index(x_j)] = 0.0
    if not np.array_equal(out, w) and rel_residual(out) <= tol:
        return out
    return w


def _initial(model: "Model", guess: Any, ys: dict[int, float], us: dict[int, float], free_u: list[int]) -> np.ndarray:
    n, m = model.n, model.m
    x0 = np.ones(n)
    u0 = np.ones(m)
    for i, v in ys.items():
        if model.h[i] in model.states:
            x0[model.states.index(model.h[i])] = v
    for j, v in us.items():
        u0[j] = v
    if guess is not None:
        if isinstance(guess, Mapping):
            for key, val in guess.items():
                names = [s.name for s in model.states] + [s.name for s in model.inputs]
                name = key.name if isinstance(key, sp.Symbol) else str(key)
                if name not in names:
                    raise InvalidInput(f"guess: {key!r} is none of the states or inputs {names}")
                idx = names.index(name)
                if idx < n:
                    x0[idx] = float(val)
                else:
                    u0[idx - n] = float(val)
        else:
            g = np.asarray(guess, dtype=float).reshape(-1)
            if g.shape == (n,):
                x0 = g.copy()
            elif g.shape == (n + m,):
                x0, u0 = g[:n].copy(), g[n:].copy()
            else:
                raise InvalidInput(f"guess must have {n} (states) or {n + m} (states and inputs) entries, got {g.size}")
            if not np.all(np.isfinite(g)):
                raise InvalidInput("guess must be finite")
    return np.concatenate([x0, u0[free_u]])
