"""The quadruple-tank process of Johansson (2000), in its minimum- and non-minimum-phase settings.

K. H. Johansson, "The quadruple-tank process: a multivariable laboratory process with an
adjustable zero", IEEE Trans. Control Systems Technology 8(3):456–465, 2000. Two pumps (voltages
v₁, v₂) feed four tanks through two three-way valves: pump 1 sends a fraction γ₁ of its flow to
tank 1 and 1 − γ₁ to tank 4, pump 2 sends γ₂ to tank 2 and 1 − γ₂ to tank 3; tanks 3 and 4
drain into tanks 1 and 2 (Torricelli outflows). Eq. (1) of the paper, levels h_i in cm, t in s:

    ḣ₁ = −a₁/A₁ √(2g h₁) + a₃/A₁ √(2g h₃) + γ₁ k₁/A₁ v₁
    ḣ₂ = −a₂/A₂ √(2g h₂) + a₄/A₂ √(2g h₄) + γ₂ k₂/A₂ v₂
    ḣ₃ = −a₃/A₃ √(2g h₃) + (1 − γ₂) k₂/A₃ v₂
    ḣ₄ = −a₄/A₄ √(2g h₄) + (1 − γ₁) k₁/A₄ v₁

Outputs: the two lower levels h₁, h₂ (relative degrees (1, 1)); the zero dynamics are the upper
tanks. With γ₁ + γ₂ > 1 the linearization has its zeros in the left half-plane (the setting P₋
of Table 2), with γ₁ + γ₂ < 1 one in the right half-plane (P₊): an I/O-linearizing loop is then
unstable inside, and robustiol refuses it unless told otherwise.

Parameters: Table 1 (A₁ = A₃ = 28 cm², A₂ = A₄ = 32 cm², a₁ = a₃ = 0.071 cm², a₂ = a₄ = 0.057
cm², g = 981 cm/s²) and Table 2 (operating points, pump gains k_i, valve settings γ_i). The
uncertain parameters here are the two lower outlet areas a₁, a₂ (±10 %: fouling, a partly
closed tap), so Lemma 2's A(θ) is affine in θ with the exact factor √2 of √(2g h) — four
vertices.
"""

from __future__ import annotations

import sympy as sp

from ..model import Model, Uncertain

__all__ = ["TABLE_1", "SETTINGS", "A_UNCERTAINTY", "model"]

#: Johansson (2000), Table 1: tank and outlet cross-sections (cm²), gravity (cm/s²).
TABLE_1: dict[str, float] = {"A1": 28.0, "A2": 32.0, "A3": 28.0, "A4": 32.0,
                             "a1": 0.071, "a2": 0.057, "a3": 0.071, "a4": 0.057, "g": 981.0}
#: Johansson (2000), Table 2: the operating points P₋ (minimum phase) and P₊ (non-minimum
#: phase): levels h⁰ (cm), pump voltages v⁰ (V), pump gains k (cm³/(V s)), valve settings γ.
SETTINGS: dict[str, dict[str, tuple[float, ...]]] = {
    "P-": {"h": (12.4, 12.7, 1.8, 1.4), "v": (3.00, 3.00), "k": (3.33, 3.35), "gamma": (0.70, 0.60)},
    "P+": {"h": (12.6, 13.0, 4.8, 4.9), "v": (3.15, 3.15), "k": (3.14, 3.29), "gamma": (0.43, 0.34)},
}
#: Relative uncertainty of the lower outlet areas a₁, a₂.
A_UNCERTAINTY = 0.10


def model(setting: str = "P-") -> Model:
    """The quadruple tank (eq. (1) of Johansson 2000) at ``setting`` ``"P-"`` or ``"P+"``: states
    h₁ … h₄ (cm), inputs v₁, v₂ (V), outputs h₁, h₂; θ = (a1, a2) ± :data:`A_UNCERTAINTY`."""
    if setting not in SETTINGS:
        raise ValueError(f"setting must be one of {list(SETTINGS)}, got {setting!r}")
    s = SETTINGS[setting]
    h1, h2, h3, h4 = sp.symbols("h1 h2 h3 h4", positive=True)
    v1, v2 = sp.symbols("v1 v2")
    a1, a2 = sp.symbols("a1 a2", positive=True)
    c = {k: sp.Symbol(k, positive=True) for k in ("A1", "A2", "A3", "A4", "a3", "a4", "g")}
    k1, k2 = s["k"]
    g1, g2 = s["gamma"]
    out = lambda a, h: a * sp.sqrt(2 * c["g"] * h)  # noqa: E731  (Torricelli)
    f = [
        (-out(a1, h1) + out(c["a3"], h3)) / c["A1"],
        (-out(a2, h2) + out(c["a4"], h4)) / c["A2"],
        -out(c["a3"], h3) / c["A3"],
        -out(c["a4"], h4) / c["A4"],
    ]
    g = [[g1 * k1 / c["A1"], 0], [0, g2 * k2 / c["A2"]], [0, (1 - g2) * k2 / c["A3"]], [(1 - g1) * k1 / c["A4"], 0]]
    u = A_UNCERTAINTY
    return Model(
        states=[h1, h2, h3, h4],
        inputs=[v1, v2],
        outputs=[h1, h2],
        f=f,
        g=g,
        parameters={a1: Uncertain(TABLE_1["a1"], TABLE_1["a1"] * (1 - u), TABLE_1["a1"] * (1 + u)),
                    a2: Uncertain(TABLE_1["a2"], TABLE_1["a2"] * (1 - u), TABLE_1["a2"] * (1 + u))},
        constants={c[k]: TABLE_1[k] for k in c},
        name=f"quadtank {setting}",
    )
