"""A second worked example, not the paper's: two coupled masses with uncertain actuator gains.

Two carts on a line, each held by a spring (the first one stiffening, a Duffing term) and a
damper, coupled by a spring, each pushed by its own actuator whose gain is uncertain, and
with a little cross-talk of actuator 1 onto cart 2:

    ẍ₁ = −k₁ x₁ − k₃ x₁³ − c₁ ẋ₁ + k_c (x₂ − x₁) + b₁ u₁
    ẍ₂ = −k₂ x₂ − c₂ ẋ₂ − k_c (x₂ − x₁) + ε b₁ u₁ + b₂ u₂

States x = (x₁, v₁, x₂, v₂), inputs u = (u₁, u₂), outputs y = (x₁, x₂). Both outputs have
relative degree 2 (Σr = n: no zero dynamics), and the uncertainty is in the input matrix:
b₁ ∈ [0.7, 1.3], b₂ ∈ [0.8, 1.2] (nominal 1), so the characteristic matrix β depends on θ and
Lemma 2's B(θ) = B_o + Γ(θ) is not the identity — the case the paper's CSTR (Δ_β = 0) does not
exercise. The same pipeline as the CSTR:

    model → io_linearize → steady_state → characterize → synthesize → ClosedLoop → simulate
    → montecarlo

:func:`run` goes through it and returns every intermediate result; ``python -m
robustiol.examples.two_mass`` prints a summary.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp

from .. import regions as R
from ..closed_loop import ClosedLoop
from ..iolin import io_linearize
from ..model import Model, Uncertain
from ..montecarlo import montecarlo
from ..operating_point import steady_state
from ..synthesis import synthesize
from ..uncertainty import characterize

__all__ = ["CONSTANTS", "SET_POINT", "X0", "B_RANGES", "model", "run", "Result"]

#: Spring, damper and coupling constants (SI units: N/m, N/m³, N s/m; unit masses) and ε.
CONSTANTS: dict[str, float] = {"k1": 1.0, "k3": 0.5, "k2": 2.0, "kc": 0.5, "c1": 0.4, "c2": 0.3, "eps": 0.2}
#: Uncertain actuator gains: (nominal, low, high).
B_RANGES: dict[str, tuple[float, float, float]] = {"b1": (1.0, 0.7, 1.3), "b2": (1.0, 0.8, 1.2)}
#: Output set-points (x₁, x₂) in m.
SET_POINT = (0.5, -0.2)
#: Initial state of the simulations (at rest at the origin).
X0 = np.zeros(4)


def model() -> Model:
    """The two-mass model as a :class:`robustiol.Model` (θ = b₁, b₂; constants symbolic)."""
    x1, v1, x2, v2 = sp.symbols("x1 v1 x2 v2")
    u1, u2 = sp.symbols("u1 u2")
    b1, b2 = sp.symbols("b1 b2")
    c = {k: sp.Symbol(k) for k in CONSTANTS}
    f = [
        v1,
        -c["k1"] * x1 - c["k3"] * x1**3 - c["c1"] * v1 + c["kc"] * (x2 - x1),
        v2,
        -c["k2"] * x2 - c["c2"] * v2 - c["kc"] * (x2 - x1),
    ]
    g = [[0, 0], [b1, 0], [0, 0], [c["eps"] * b1, b2]]
    return Model(
        states=[x1, v1, x2, v2],
        inputs=[u1, u2],
        outputs=[x1, x2],
        f=f,
        g=g,
        parameters={b1: Uncertain(*B_RANGES["b1"]), b2: Uncertain(*B_RANGES["b2"])},
        constants={c[k]: v for k, v in CONSTANTS.items()},
        name="two_mass",
    )


@dataclass
class Result:
    """Everything :func:`run` computed, stage by stage."""

    model: Any
    lin: Any
    op: Any
    plant: Any
    design: Any
    closed_loop: Any
    conventional: Any
    trajectories: dict
    study: Any
    study_conventional: Any

    def summary(self) -> str:
        lines = [
            f"relative degrees {tuple(self.lin.relative_degrees)}; operating point {self.op}",
            f"B(θ) at the {self.plant.n_vertices} vertices: " + "; ".join(
                np.array2string(B, precision=3) for _, B in self.plant.vertices),
            f"W_d = diag{tuple(np.round(np.diag(self.plant.W_d), 5).tolist())}",
            f"K = {np.array2string(self.design.K, precision=3)}; γ ≤ {self.design.gamma:.4g}, ν ≤ {self.design.nu:.4g}, "
            f"verification {'passed' if self.design.verification.passed else 'FAILED'}",
        ]
        for key, tr in self.trajectories.items():
            lines.append(f"{key}: y(T) − y_s = {np.array2string(tr.y[-1] - self.op.y, precision=2)}, ISE {tr.metrics['ise']}")
        for name, res in (("robust", self.study), ("conventional", self.study_conventional)):
            ise = res.metrics["ise"][res.ok].sum(axis=1)
            lines.append(f"Monte Carlo ({name}): {res.n} samples, fraction ok {res.fraction_ok():.4f}, "
                         f"total ISE median {np.median(ise):.4g}, max {ise.max():.4g}")
        return "\n".join(lines)


def run(samples: int = 4096, *, t_final: float = 15.0, threads: int | None = None, seed: int = 0) -> Result:
    """The whole pipeline on the two-mass model.

    Parameters
    ----------
    samples : int
        Monte Carlo samples of (b₁, b₂) (Sobol) per design.
    t_final : float
        Simulated horizon (s).
    threads : int, optional
        Engine threads.
    seed : int
        Sampling seed.

    Returns
    -------
    Result
    """
    M = model()
    x1, v1, x2, v2 = M.states
    lin = io_linearize(M)                                         # r = (2, 2), β(θ) (eq. 3)
    op = steady_state(M, outputs={x1: SET_POINT[0], x2: SET_POINT[1]})
    lin = io_linearize(M, op)
    region = {"x1": (op.x[0] - 0.3, op.x[0] + 0.3), "v1": (-0.5, 0.5),
              "x2": (op.x[2] - 0.3, op.x[2] + 0.3), "v2": (-0.5, 0.5)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = characterize(lin, op, region=region, samples=4096)  # A(θ), B(θ) = B_o + Γ(θ), W_d
    design = synthesize(plant, objective="mixed", region=R.HalfPlane(1.0) & R.ConicSector.from_damping_ratio(0.7)
                        & R.Disk(-4.0, 6.0))
    cl = ClosedLoop(lin, op, design.K)
    conv = ClosedLoop.conventional(lin, op, -1.5, compiled=cl.compiled)
    t = np.linspace(0.0, t_final, 301)
    trajs = {}
    for label, theta in (("nominal", {"b1": 1.0, "b2": 1.0}), ("corner (0.7, 0.8)", {"b1": 0.7, "b2": 0.8}),
                         ("corner (1.3, 1.2)", {"b1": 1.3, "b2": 1.2})):
        trajs[f"robust, {label}"] = cl.simulate(X0, t, theta=theta)
        trajs[f"conventional, {label}"] = conv.simulate(X0, t, theta=theta)
    study = montecarlo(cl, samples, theta="sobol", x0=X0, t_final=t_final, seed=seed, threads=threads)
    study_c = montecarlo(conv, samples, theta="sobol", x0=X0, t_final=t_final, seed=seed, threads=threads)
    return Result(M, lin, op, plant, design, cl, conv, trajs, study, study_c)


if __name__ == "__main__":  # pragma: no cover
    print(run().summary())
