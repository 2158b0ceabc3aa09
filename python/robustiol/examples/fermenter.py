"""A continuous fermenter with substrate- and product-inhibited growth (Henson & Seborg 1992).

M. A. Henson and D. E. Seborg, "Nonlinear control strategies for continuous fermenters",
Chemical Engineering Science 47(4):821–835, 1992. Biomass X, substrate S and product P (g/L)
in a well-mixed fermenter of constant volume, t in hours:

    Ẋ = −D X + μ X
    Ṡ = D (S_f − S) − μ X / Y_X/S
    Ṗ = −D P + (α μ + β) X
    μ = μ_m (1 − P/P_m) S / (K_m + S + S²/K_i)

with the paper's parameters Y_X/S = 0.4 g/g, α = 2.2 g/g, β = 0.2 1/h, μ_m = 0.48 1/h,
P_m = 50 g/L, K_m = 1.2 g/L, K_i = 22 g/L and feed S_f = 20 g/L; at the dilution rate
D = 0.202 1/h the paper's steady state is X ≈ 6.0, S ≈ 5.0, P ≈ 19.14 g/L.

The paper manipulates D. Here the substrate is also fed on its own, as a concentrated stream of
negligible volume: the second input F_S (g/(L h)) replaces D·S_f, so that

    Ṡ = −D S + F_S − μ X / Y_X/S,

input-affine in u = (D, F_S) and the same plant at F_S = D·S_f (4.04 g/(L h) at the steady state
above). Outputs X and S (relative degrees (1, 1)); the zero dynamics are the product's balance.
The uncertain parameters are the kinetic ones — μ_m (±10 %), K_m and K_i (±20 %) — which put θ
into a rational growth law: A(θ), B(θ) are not affine in θ. Six functions of θ appear, but in
two independent directions only (no θ enters linearly), so the overbound — each direction's
function a parameter with its certified range — has 4 vertices instead of 2^(3+6) = 512.
"""

from __future__ import annotations

import sympy as sp

from ..model import Model, Uncertain

__all__ = ["TABLE", "KINETICS", "STEADY_STATE", "model"]

#: Henson & Seborg (1992): yield Y_X/S (g/g), growth- and non-growth-associated product
#: formation α (g/g) and β (1/h), product inhibition P_m (g/L), feed substrate S_f (g/L), the
#: nominal dilution rate D (1/h).
TABLE: dict[str, float] = {"Y": 0.4, "alpha": 2.2, "beta": 0.2, "P_m": 50.0, "S_f": 20.0, "D": 0.202}
#: The uncertain kinetic parameters: (nominal, low, high) of μ_m (1/h), K_m (g/L), K_i (g/L).
KINETICS: dict[str, tuple[float, float, float]] = {
    "mu_m": (0.48, 0.432, 0.528),
    "K_m": (1.2, 0.96, 1.44),
    "K_i": (22.0, 17.6, 26.4),
}
#: The paper's steady state at D = 0.202 1/h, S_f = 20 g/L: X, S, P (g/L), as printed (rounded).
STEADY_STATE: tuple[float, float, float] = (6.0, 5.0, 19.14)


def model() -> Model:
    """The fermenter as a :class:`robustiol.Model`: states X, S, P (g/L); inputs D (1/h) and
    F_S (g/(L h)); outputs X, S; θ = (μ_m, K_m, K_i) in :data:`KINETICS`."""
    X, S, P = sp.symbols("X S P")
    D, F_S = sp.symbols("D F_S")
    mu_m, K_m, K_i = sp.symbols("mu_m K_m K_i", positive=True)
    c = {k: sp.Symbol(k) for k in ("Y", "alpha", "beta", "P_m")}
    mu = mu_m * (1 - P / c["P_m"]) * S / (K_m + S + S**2 / K_i)
    return Model(
        states=[X, S, P],
        inputs=[D, F_S],
        outputs=[X, S],
        f=[mu * X, -mu * X / c["Y"], (c["alpha"] * mu + c["beta"]) * X],
        g=[[-X, 0], [-S, 1], [-P, 0]],
        parameters={sp.Symbol(k, positive=True): Uncertain(*v) for k, v in KINETICS.items()},
        constants={c[k]: TABLE[k] for k in c},
        name="fermenter (Henson & Seborg 1992)",
    )
