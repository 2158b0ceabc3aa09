"""An independent numpy implementation of the paper's CSTR closed loop (the reference).

Written from the model equations (paper eq. 62, Table 1, as documented in
``robustiol.examples.cstr``), not from the package's sympy code:

    k_i(T) = A_i exp(−E_i / (R T))
    dC_A/dt = −k1 C_A − k3 C_A² + (C_A0 − C_A) u1
    dC_B/dt =  k1 C_A − k2 C_B − C_B u1
    dT/dt   =  s (ΔH1 k1 C_A + ΔH2 k2 C_B + ΔH3 k3 C_A²) / (ρ Cp) + (T0 − T)/(ρ Cp) u1 + u2/(V ρ Cp)

with u = (F/V, Q) and s = heat_sign. Outputs y = z = (C_B, T). The inner loop is built on the
nominal A2: α_o = (f_2, f_3) at A2_nominal, β_o = rows 2–3 of g, u = β_o⁻¹ (v − α_o), and
v = K (z − z_ref).
"""

from __future__ import annotations

import numpy as np

# Table 1 of the paper (kJ, kmol, m³, K, min), typed in again here on purpose.
PARAMS = {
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
A2_NOMINAL = 1.2e6


def rates(T, A2, c=PARAMS):
    R = c["R"]
    k1 = c["A1"] * np.exp(-c["E1"] / (R * T))
    k2 = A2 * np.exp(-c["E2"] / (R * T))
    k3 = c["A3"] * np.exp(-c["E3"] / (R * T))
    return k1, k2, k3


def f(x, A2, c=PARAMS):
    """Drift f(x, A2); x may be (3,) or (3, N)."""
    CA, CB, T = x
    k1, k2, k3 = rates(T, A2, c)
    rcp = c["rho"] * c["Cp"]
    heat = c["heat_sign"] * (c["dH1"] * k1 * CA + c["dH2"] * k2 * CB + c["dH3"] * k3 * CA**2)
    return np.array([-k1 * CA - k3 * CA**2, k1 * CA - k2 * CB, heat / rcp])


def g(x, c=PARAMS):
    """Input matrix g(x), (3, 2) (or (3, 2, N))."""
    CA, CB, T = x
    rcp = c["rho"] * c["Cp"]
    zero = np.zeros_like(CA)
    return np.array(
        [
            [c["CA0"] - CA, zero],
            [-CB, zero],
            [(c["T0"] - T) / rcp, zero + 1.0 / (c["V"] * rcp)],
        ]
    )


def closed_loop_rhs(t, s, K, A2, z_ref, y_ref, u_ref):
    """Closed loop with the metric quadratures: s = (x (3), ISE (2), IAE (2), effort)."""
    x = s[:3]
    fo = f(x, A2_NOMINAL)
    go = g(x)
    alpha = fo[1:]
    beta = go[1:]
    z = x[1:]
    v = K @ (z - z_ref)
    u = np.linalg.solve(beta, v - alpha)
    e = x[1:] - y_ref
    dx = f(x, A2) + g(x) @ u
    return np.concatenate([dx, e**2, np.abs(e), [np.sum((u - u_ref) ** 2)]])
