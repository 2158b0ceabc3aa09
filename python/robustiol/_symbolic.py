"""Sympy helpers shared by the symbolic stages (private: the public API is the stages themselves).

* :func:`lie_derivative` — L_field φ = ∂φ/∂x · field, never simplified (paper §2);
* :func:`magnitude` — the size of the numbers that cancel in an expression, which is what a
  numerical zero test or a residual must be measured against;
* :func:`tidy`, :func:`tidy_matrix` — small expressions made readable with ``factor_terms``.
"""

from __future__ import annotations

from typing import Sequence

import sympy as sp

__all__ = ["lie_derivative", "magnitude", "tidy", "tidy_matrix"]

_READABLE_OPS = 300  # expressions up to this size are tidied with factor_terms for reading


def lie_derivative(phi: sp.Expr, field: sp.MatrixBase, states: Sequence[sp.Symbol]) -> sp.Expr:
    """L_field φ = ∂φ/∂x · field (no simplification)."""
    return sp.Add(*[sp.diff(phi, x) * field[i] for i, x in enumerate(states) if field[i] != 0])


def magnitude(e: sp.Expr) -> sp.Expr:
    """The size of the numbers that cancel in e: Σ over the terms of sums and Π over the
    factors of products, recursively through positive integer powers, so that a zero hidden
    inside a product (exp(x)·(sin²x + cos²x − 1)) is measured against its terms, not against
    its own roundoff."""
    if e.is_Add:
        return sp.Add(*[magnitude(a) for a in e.args])
    if e.is_Mul:
        return sp.Mul(*[magnitude(a) for a in e.args])
    if e.is_Pow and e.exp.is_Integer and e.exp > 0:
        return magnitude(e.base) ** e.exp
    return sp.Abs(e)


def tidy(e: sp.Expr) -> sp.Expr:
    """``factor_terms(e)`` for expressions small enough to read, else e unchanged."""
    if e == 0:
        return sp.S.Zero
    if sp.count_ops(e) <= _READABLE_OPS:
        return sp.factor_terms(e)
    return e


def tidy_matrix(M: sp.MatrixBase) -> sp.ImmutableMatrix:
    """:func:`tidy` applied to every entry."""
    return sp.ImmutableMatrix(M.shape[0], M.shape[1], [tidy(e) for e in M])
