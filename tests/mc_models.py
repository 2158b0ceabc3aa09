"""Closed loops with known answers, shared by the Monte Carlo tests.

``linear(theta_o)``: one state ẋ = θ x + u, y = z = x, nominal inner loop α_o = θ_o x,
β_o = 1, so u = v − θ_o x; with v = −k x the closed loop is ẋ = λ x, λ = θ − θ_o − k, and

* x(t) = x0 e^{λt};
* ISE = ∫₀ᵀ x² dt = x0² (e^{2λT} − 1) / (2λ)  (= x0² (1 − e^{−2kT}) / (2k) at θ = θ_o);
* the 2 % settling band |x| ≤ 0.02 |x0| is entered at ln(50) / (−λ) (λ < 0), seen by the
  engine at the next accepted step;
* every metric grows with θ (the worst θ is the top of the box).
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from robustiol import Simulator, compile_closed_loop

x, th, th_o = sp.symbols("x theta theta_o")
THETA_O = 0.5


def compiled(theta_o: float = THETA_O):
    return compile_closed_loop(
        states=[x],
        parameters=[th],
        constants={th_o: theta_o},
        f=[th * x],
        g=[[1]],
        h=[x],
        alpha=[th_o * x],
        beta=[[1]],
        z=[x],
    )


_COMPILED = None


def simulator(k: float = 2.0, **kwargs) -> Simulator:
    """The linear loop with outer gain K = −k (shared compiled tape)."""
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = compiled()
    return Simulator(_COMPILED, [[-k]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[THETA_O], **kwargs)


def ise_exact(x0: np.ndarray, theta: np.ndarray, k: float, T: float) -> np.ndarray:
    lam = theta - THETA_O - k
    return x0**2 * np.expm1(2 * lam * T) / (2 * lam)


def settling_exact(theta: np.ndarray, k: float) -> np.ndarray:
    lam = theta - THETA_O - k
    return math.log(50.0) / (-lam)
