"""A two-link planar arm (the elbow manipulator) with an uncertain payload.

The two-link planar elbow manipulator of Spong, Hutchinson & Vidyasagar, *Robot Modeling and
Control* (Wiley 2006), chapter 7 (its Euler–Lagrange equations): joint angles q₁, q₂ (rad), velocities ω₁, ω₂
(rad/s), joint torques τ₁, τ₂ (N m), gravity acting in the plane,

    M(q) q̈ + C(q, q̇) q̇ + g(q) = τ,
    M₁₁ = m₁ l_c1² + m₂ (l₁² + l_c2² + 2 l₁ l_c2 cos q₂) + I₁ + I₂,
    M₁₂ = M₂₁ = m₂ (l_c2² + l₁ l_c2 cos q₂) + I₂,      M₂₂ = m₂ l_c2² + I₂,
    C q̇ = (−h (2 ω₁ ω₂ + ω₂²), h ω₁²),  h = m₂ l₁ l_c2 sin q₂,
    g(q) = ((m₁ l_c1 + m₂ l₁) g₀ cos q₁ + m₂ l_c2 g₀ cos(q₁ + q₂), m₂ l_c2 g₀ cos(q₁ + q₂)).

Outputs: the joint angles (relative degrees (2, 2), Σr = n: no zero dynamics). Uniform links
of 1 m and 1 kg (l_c = 0.5 m, I = m l²/12); the second link's mass m₂ (a payload: 0.8–1.5 kg)
and inertia I₂ (0.07–0.1 kg m²) are uncertain. β(x) = M(q)⁻¹ depends on θ, and A(θ), B(θ) are
rational in θ (through det M): Lemma 1's Δ and Γ have 5273 nodes, so ``characterize`` (with
``lemma2="auto"``) evaluates Lemma 2 numerically from the tape, finds A(θ), B(θ) not affine, and
takes a grid of models (a sampled hull, said in its notes; a design on it is checked afterwards
at 4100 samples of Θ). ``lemma2="symbolic"`` finds the same A(θ), B(θ) and, its 12 functions ψ
of θ lying in 10 independent directions, an overbound of 2^10 vertices (in about 30 s, certified).
"""

from __future__ import annotations

import math

import sympy as sp

from ..model import Model, Uncertain

__all__ = ["CONSTANTS", "PAYLOAD", "SET_POINT", "model"]

#: Link 1 mass (kg), lengths (m), centres of mass (m), link 1 inertia (kg m²), gravity (m/s²).
CONSTANTS: dict[str, float] = {"m1": 1.0, "l1": 1.0, "lc1": 0.5, "lc2": 0.5, "I1": 1.0 / 12.0, "g0": 9.81}
#: The uncertain second link: (nominal, low, high) of m₂ (kg) and I₂ (kg m²).
PAYLOAD: dict[str, tuple[float, float, float]] = {"m2": (1.0, 0.8, 1.5), "I2": (1.0 / 12.0, 0.07, 0.1)}
#: The joint angles held (rad).
SET_POINT = (math.pi / 6, math.pi / 6)


def model() -> Model:
    """The arm as a :class:`robustiol.Model` (states q₁, q₂, ω₁, ω₂; inputs τ₁, τ₂)."""
    q1, q2, w1, w2 = sp.symbols("q1 q2 w1 w2")
    t1, t2 = sp.symbols("tau1 tau2")
    m2, I2 = sp.symbols("m2 I2")
    c = {k: sp.Symbol(k) for k in CONSTANTS}
    M11 = c["m1"] * c["lc1"] ** 2 + m2 * (c["l1"] ** 2 + c["lc2"] ** 2 + 2 * c["l1"] * c["lc2"] * sp.cos(q2)) + c["I1"] + I2
    M12 = m2 * (c["lc2"] ** 2 + c["l1"] * c["lc2"] * sp.cos(q2)) + I2
    M22 = m2 * c["lc2"] ** 2 + I2
    Minv = sp.Matrix([[M11, M12], [M12, M22]]).inv()
    h = m2 * c["l1"] * c["lc2"] * sp.sin(q2)
    Cq = sp.Matrix([-h * (2 * w1 * w2 + w2**2), h * w1**2])
    grav = sp.Matrix([
        (c["m1"] * c["lc1"] + m2 * c["l1"]) * c["g0"] * sp.cos(q1) + m2 * c["lc2"] * c["g0"] * sp.cos(q1 + q2),
        m2 * c["lc2"] * c["g0"] * sp.cos(q1 + q2),
    ])
    acc = -(Minv * (Cq + grav))
    return Model(
        states=[q1, q2, w1, w2],
        inputs=[t1, t2],
        outputs=[q1, q2],
        f=[w1, w2, acc[0], acc[1]],
        g=[[0, 0], [0, 0], [Minv[0, 0], Minv[0, 1]], [Minv[1, 0], Minv[1, 1]]],
        parameters={m2: Uncertain(*PAYLOAD["m2"]), I2: Uncertain(*PAYLOAD["I2"])},
        constants={c[k]: v for k, v in CONSTANTS.items()},
        name="two_link_arm",
    )
