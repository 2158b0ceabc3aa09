"""The paper's CSTR example (§4, eqs. 60–69, Table 1), built by hand in sympy.

Series–parallel reactions A → B → C, 2A → D in a CSTR. States x = (C_A, C_B, T) in kmol/m³,
kmol/m³, K; inputs u = (F/V, Q) in 1/min and kJ/min; outputs y = (C_B, T). Time in minutes.
The uncertain parameter is the pre-exponential factor A_2 (nominal 1.2e6, range
[1.8e5, 2.2e6] 1/min).

Eq. (62) is used as printed, with ΔH_i negative as Table 1 gives them; the constant
``heat_sign`` (default +1) multiplies the heat-of-reaction terms so that the physically
exothermic form (−ΔH_i heating the reactor) is ``heat_sign = -1``.

Steady state (``docs/paper-notes.md``): the paper gives none. Eq. (67)'s entry 0.0013 is
k_2(T_S) at the nominal A_2, which fixes T_S = E_2 / (R ln(A_2/0.0013)) ≈ 378.73 K; the mass
balances at F/V = 0.1 then give C_AS ≈ 0.2789, C_BS ≈ 0.6992 and the energy balance
Q_S ≈ 331.0 kJ/min.

Both outputs have relative degree 1; the characteristic matrix (eq. 3) is
β(x) = [[−C_B, 0], [(T_0 − T)/(ρ C_p), 1/(V ρ C_p)]] (the paper's eq. 68 prints the first
row with the opposite sign), α(x) = (L_f C_B, L_f T), and z = (C_B, T) (z − z_ref is the
paper's (z_1, z_2)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..compile import ClosedLoopTape, compile_closed_loop
from ..engine import Simulator
from ..model import Model, Uncertain

__all__ = [
    "TABLE_1",
    "A2_NOMINAL",
    "A2_RANGE",
    "K_CONVENTIONAL",
    "K_ROBUST",
    "X0_FIG3",
    "X0_FIG4",
    "SteadyState",
    "steady_state",
    "compile_cstr",
    "simulator",
    "model",
]

#: Table 1 of the paper (ΔH_i negative, as printed). kJ, kmol, m³, K, min.
TABLE_1: dict[str, float] = {
    "dH1": -4.5e5,
    "dH2": -5.0e5,
    "dH3": -6.0e5,
    "A1": 2.0e6,
    "A3": 1.2e6,
    "E1": 5.0e4,
    "E2": 6.5e4,
    "E3": 5.7e4,
    "rho": 1000.0,
    "Cp": 4.2,
    "V": 0.01,
    "T0": 295.0,
    "CA0": 1.0,
    "R": 8.314,
    "heat_sign": 1.0,
}
#: Nominal A_2 and its uncertainty range (1/min).
A2_NOMINAL = 1.2e6
A2_RANGE = (1.8e5, 2.2e6)
#: F/V at the operating point (1/min) and k_2(T_S) from eq. (67).
FV_STEADY = 0.1
K2_STEADY = 0.0013
#: The conventional design (Fig. 2): both outer poles at −1.5, v = −1.5 (z − z_ref).
K_CONVENTIONAL = -1.5 * np.eye(2)
#: The robust gain of eq. (69).
K_ROBUST = np.array([[-11.0, -0.001], [-0.001, -11.0]])
#: Initial states of Figs. 3 and 4: (C_A, C_B, T).
X0_FIG3 = np.array([0.15, 0.7, 390.0])
X0_FIG4 = np.array([0.15, 1.2, 412.0])


@dataclass(frozen=True)
class SteadyState:
    """The operating point: states x_s = (C_A, C_B, T), inputs u_s = (F/V, Q)."""

    x: np.ndarray
    u: np.ndarray

    @property
    def y(self) -> np.ndarray:
        return self.x[1:]


def steady_state(constants: dict[str, float] | None = None) -> SteadyState:
    """The operating point of ``docs/paper-notes.md``, in closed form.

    T_S from k_2(T_S) = 0.0013 at the nominal A_2; C_A from the quadratic mass balance
    k_3 C_A² + (k_1 + F/V) C_A − (F/V) C_A0 = 0; C_B = k_1 C_A / (k_2 + F/V); Q from the
    energy balance of eq. (62).
    """
    c = dict(TABLE_1, **(constants or {}))
    R = c["R"]
    T = c["E2"] / (R * math.log(A2_NOMINAL / K2_STEADY))
    k1 = c["A1"] * math.exp(-c["E1"] / (R * T))
    k2 = A2_NOMINAL * math.exp(-c["E2"] / (R * T))
    k3 = c["A3"] * math.exp(-c["E3"] / (R * T))
    fv = FV_STEADY
    qa, qb, qc = k3, k1 + fv, -fv * c["CA0"]
    CA = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    CB = k1 * CA / (k2 + fv)
    heat = c["heat_sign"] * (c["dH1"] * k1 * CA + c["dH2"] * k2 * CB + c["dH3"] * k3 * CA**2)
    Q = -c["V"] * (heat + (c["T0"] - T) * fv)
    return SteadyState(x=np.array([CA, CB, T]), u=np.array([fv, Q]))


def _symbols() -> tuple[list[sp.Symbol], sp.Symbol, dict[str, sp.Symbol]]:
    states = list(sp.symbols("C_A C_B T"))
    A2 = sp.Symbol("A2")
    consts = {name: sp.Symbol(name) for name in [*TABLE_1, "A2_nominal"]}
    return states, A2, consts


def compile_cstr() -> ClosedLoopTape:
    """The CSTR closed loop of eqs. (62)–(68) compiled for the engine (θ = A_2, physical)."""
    (CA, CB, T), A2, c = _symbols()

    def rates(a2: sp.Expr) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        k1 = c["A1"] * sp.exp(-c["E1"] / (c["R"] * T))
        k2 = a2 * sp.exp(-c["E2"] / (c["R"] * T))
        k3 = c["A3"] * sp.exp(-c["E3"] / (c["R"] * T))
        return k1, k2, k3

    def drift(a2: sp.Expr) -> list[sp.Expr]:
        k1, k2, k3 = rates(a2)
        heat = c["heat_sign"] * (c["dH1"] * k1 * CA + c["dH2"] * k2 * CB + c["dH3"] * k3 * CA**2)
        return [-k1 * CA - k3 * CA**2, k1 * CA - k2 * CB, heat / (c["rho"] * c["Cp"])]

    rcp = c["rho"] * c["Cp"]
    g = sp.Matrix([[c["CA0"] - CA, 0], [-CB, 0], [(c["T0"] - T) / rcp, 1 / (c["V"] * rcp)]])
    f_nominal = drift(c["A2_nominal"])
    # Relative degree 1 for both outputs: α_o = L_f h (eq. 8), β_o = L_g h (eq. 3).
    alpha = [f_nominal[1], f_nominal[2]]
    beta = g[1:, :]
    values = dict(TABLE_1, A2_nominal=A2_NOMINAL)
    return compile_closed_loop(
        states=[CA, CB, T],
        parameters=[A2],
        constants={c[k]: v for k, v in values.items()},
        f=drift(A2),
        g=g,
        h=[CB, T],
        alpha=alpha,
        beta=beta,
        z=[CB, T],
    )


def simulator(K: np.ndarray = K_ROBUST, compiled: ClosedLoopTape | None = None, **kwargs: object) -> Simulator:
    """A :class:`~robustiol.engine.Simulator` of the CSTR with outer gain ``K``,
    regulating to the steady state (z_ref = y_ref = (C_BS, T_S), u_ref = u_s)."""
    ss = steady_state()
    return Simulator(
        compiled or compile_cstr(),
        K,
        z_ref=ss.y,
        y_ref=ss.y,
        u_ref=ss.u,
        theta_nominal=[A2_NOMINAL],
        **kwargs,  # type: ignore[arg-type]
    )


def model(constants: dict[str, float] | None = None) -> Model:
    """The CSTR of eqs. (62)–(63) as a :class:`robustiol.Model`.

    States (C_A, C_B, T), inputs (F_V = F/V, Q), outputs (C_B, T); θ = A2, uncertain,
    Uncertain(1.2e6, 1.8e5, 2.2e6); the constants of :data:`TABLE_1` (overridable) stay
    symbolic, named as there.
    """
    (CA, CB, T), A2, c = _symbols()
    FV, Q = sp.symbols("F_V Q")
    k1 = c["A1"] * sp.exp(-c["E1"] / (c["R"] * T))
    k2 = A2 * sp.exp(-c["E2"] / (c["R"] * T))
    k3 = c["A3"] * sp.exp(-c["E3"] / (c["R"] * T))
    rcp = c["rho"] * c["Cp"]
    heat = c["heat_sign"] * (c["dH1"] * k1 * CA + c["dH2"] * k2 * CB + c["dH3"] * k3 * CA**2)
    f = [-k1 * CA - k3 * CA**2, k1 * CA - k2 * CB, heat / rcp]
    g = [[c["CA0"] - CA, 0], [-CB, 0], [(c["T0"] - T) / rcp, 1 / (c["V"] * rcp)]]
    values = dict(TABLE_1, **(constants or {}))
    return Model(
        states=[CA, CB, T],
        inputs=[FV, Q],
        outputs=[CB, T],
        f=f,
        g=g,
        parameters={A2: Uncertain(A2_NOMINAL, *A2_RANGE)},
        constants={c[k]: v for k, v in values.items()},
        name="cstr",
    )
