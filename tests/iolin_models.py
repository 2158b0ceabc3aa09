"""Models with known normal forms, shared by test_iolin.py and test_closed_loop_api.py.

* ``pendulum`` — the damped pendulum of Khalil, *Nonlinear Systems* (3rd ed., 2002), §1.2.1,
  ẍ = −(g/l) sin x − (k/m) ẋ + u/(m l²), y = x: SISO, relative degree 2 = n, no zero dynamics;
  the friction k is the uncertain parameter.
* ``pvtol`` — the planar vertical take-off and landing aircraft of Hauser, Sastry & Meyer,
  "Nonlinear control design for slightly non-minimum phase systems: application to V/STOL
  aircraft", Automatica 28 (1992) 665–679 (also Sastry, *Nonlinear Systems*, 1999, §9.4):
  ẍ = −u₁ sin θ + ε u₂ cos θ, ÿ = u₁ cos θ + ε u₂ sin θ − g₀, θ̈ = u₂, outputs (x, y).
  Relative degrees (2, 2), β = [[−sin θ, ε cos θ], [cos θ, ε sin θ]] (det −ε), and zero
  dynamics θ̈ = (g₀/ε) sin θ: non-minimum phase, eigenvalues ±√(g₀/ε) at hover.
* ``unequal`` — constructed for these tests (n = 4, relative degrees (1, 2), a nontrivial
  one-dimensional zero dynamics whose eigenvalue is known in closed form):
  ẋ₁ = x₂, ẋ₂ = −x₁ + x₃x₄ + u₁ + x₃u₂, ẋ₃ = −x₃ + sin x₁ + u₂, ẋ₄ = −a x₄ + x₁x₂ + x₄u₁,
  y = (x₃, x₁). β = [[0, 1], [1, x₃]], α = (−x₃ + sin x₁, −x₁ + x₃x₄), η = x₄; on z = z_s
  the zero dynamics are η̇ = η (−a + u₁ₛ − x₃ₛ η) with u₁ₛ = x₁ₛ − x₃ₛ (x₃ₛ − sin x₁ₛ), so
  the eigenvalue at η = 0 is −a + u₁ₛ.
* ``ten_state`` — the model of ``benches/symbolic_bench.py`` (n = 10, r = (3, 3), a
  four-dimensional zero dynamics): a larger case for the exact-linearity check.
"""

from __future__ import annotations

import sympy as sp

from robustiol import Model, Uncertain

PENDULUM = {"g0": 9.81, "l": 0.5, "mass": 0.2}


def pendulum() -> Model:
    x1, x2, u, k = sp.symbols("x1 x2 u k")
    g0, l, mass = sp.symbols("g0 l mass")
    return Model(
        [x1, x2], [u], [x1],
        f=[x2, -(g0 / l) * sp.sin(x1) - (k / mass) * x2],
        g=[0, 1 / (mass * l**2)],
        parameters={k: Uncertain(0.05, 0.01, 0.1)},
        constants={sp.Symbol(n): v for n, v in PENDULUM.items()},
        name="pendulum",
    )


def pvtol(eps: float = 0.5) -> Model:
    x = sp.symbols("x1:7")
    u1, u2 = sp.symbols("u1 u2")
    g0, e = sp.symbols("g0 epsilon")
    th = x[4]
    return Model(
        list(x), [u1, u2], [x[0], x[2]],
        f=[x[1], 0, x[3], -g0, x[5], 0],
        g=[[0, 0], [-sp.sin(th), e * sp.cos(th)], [0, 0], [sp.cos(th), e * sp.sin(th)], [0, 0], [0, 1]],
        parameters={g0: Uncertain(1.0, 0.9, 1.1)},
        constants={e: eps},
        name="pvtol",
    )


def unequal() -> Model:
    x1, x2, x3, x4 = sp.symbols("x1:5")
    u1, u2 = sp.symbols("u1 u2")
    a = sp.Symbol("a")
    return Model(
        [x1, x2, x3, x4], [u1, u2], [x3, x1],
        f=[x2, -x1 + x3 * x4, -x3 + sp.sin(x1), -a * x4 + x1 * x2],
        g=[[0, 0], [1, x3], [0, 1], [x4, 0]],
        parameters={a: Uncertain(1.0, 0.5, 2.0)},
        name="unequal",
    )


def ten_state() -> Model:
    """n = 10, m = 2, r = (3, 3): two triple chains x1→x2→x3 ← u and x4→x5→x6 ← u, nonlinear
    couplings (exp, sin, cos, tanh, products) and four further states in the zero dynamics."""
    x = sp.symbols("x1:11")
    u1, u2 = sp.symbols("u1 u2")
    th = sp.Symbol("theta")
    x1, x2, x3, x4, x5, x6, x7, x8, x9, x10 = x
    f = [
        -th * x1 * sp.exp(-x1 / (1 + x7**2)) + x2,
        -x2 + x3 + x1 * x7,
        -x3 + sp.sin(x1 + x8) + sp.Rational(1, 2) * x9 * x10,
        x5 + sp.Rational(1, 10) * x1 * x8,
        -x4 - x5 + (1 + x7**2) * x6 + sp.Rational(1, 5) * sp.cos(x2),
        -x6 + sp.tanh(x4 * x5),
        -x7 + sp.Rational(1, 10) * x1 * x4,
        -2 * x8 + x2 * x5,
        -x9 + sp.tanh(x3),
        -x10 + sp.Rational(1, 10) * x6 * x9,
    ]
    g = [[0, 0]] * 10
    g = [list(r) for r in g]
    g[2] = [1 + sp.Rational(1, 10) * x9**2, sp.Rational(1, 10)]
    g[5] = [0, 2 + sp.sin(x10)]
    return Model(list(x), [u1, u2], [x1, x4], f=f, g=g, parameters={th: Uncertain(1.0, 0.5, 1.5)}, name="ten_state")
