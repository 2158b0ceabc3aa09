"""Benchmark of robustiol.synthesize (not a timed test): solve time vs states and vertices.

    python benches/synthesis_bench.py [--quick]

Prints, for each problem, the wall time of ``synthesize`` (model checks, problem build,
cvxpy canonicalization, the solver, verification), the part of it spent in
``problem.solve`` (``Design.solver_time``) and the solver's own time as cvxpy reports it.
Problems: the paper's CSTR (eq. 67, the eq. 69 settings), and seeded random polytopes
(see :func:`random_plant`) designed "mixed" with the region
Re s < −0.5 ∩ damping > 0.4, over n ∈ {2, 4, 6, 8, 10}, N ∈ {1, 2, 4, 8, 16}.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from robustiol import regions as R
from robustiol.synthesis import synthesize
from robustiol.uncertainty import UncertainLinearModel

REGION = R.HalfPlane(0.5) & R.ConicSector.from_damping_ratio(0.4)


def cstr_plant() -> UncertainLinearModel:
    A1 = np.array([[0.0013, 5.2e-5], [0.0155, 6.2e-4]])
    return UncertainLinearModel.from_affine(np.zeros((2, 2)), [A1], np.eye(2), theta_box=[[-0.8333, 0.85]])


def random_plant(n: int, m: int, N: int, seed: int = 0) -> UncertainLinearModel:
    """A(θ) = A0 + Σ θ_i A_i over θ ∈ [−1, 1]^p (N = 2^p vertices), A0 = N(0,1)/√n − 0.8 I,
    rank-one A_i of size 0.2/n, B fixed (as in the paper's case, Δ_β = 0), W_d = [B, 0.1 I]."""
    p = int(round(np.log2(N)))
    assert 2**p == N
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(n, n)) / np.sqrt(n) - 0.8 * np.eye(n)
    B0 = rng.normal(size=(n, m))
    Ai = [0.2 * np.outer(rng.normal(size=n), rng.normal(size=n)) / n for _ in range(p)]
    if p == 0:
        return UncertainLinearModel.from_vertices([A0], B0, W_d=np.hstack([B0, 0.1 * np.eye(n)]))
    return UncertainLinearModel.from_affine(
        A0, Ai, B0, theta_box=[[-1.0, 1.0]] * p, W_d=np.hstack([B0, 0.1 * np.eye(n)])
    )


def timed(plant, repeat: int = 3, **kw):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        d = synthesize(plant, **kw)
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, d)
    return best


def row(label, wall, d):
    import cvxpy  # noqa: F401  (already imported by synthesize)

    print(f"{label:<34} {wall * 1e3:9.1f} ms  solve {d.solver_time * 1e3:9.1f} ms  "
          f"gamma {d.gamma:.5g}  nu {d.nu:.5g}  {d.status}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    wall, d = timed(cstr_plant(), region=R.HalfPlane(11.0))
    row("CSTR eq. 67, Re s < -11", wall, d)
    print("  K =", np.round(d.K, 4).tolist())
    for solver in ("CLARABEL", "CVXOPT"):
        try:
            wall, d = timed(random_plant(10, 3, 16), repeat=1, region=REGION, solver=solver)
        except ImportError as exc:
            print(exc)
            continue
        row(f"random n=10 m=3 N=16, {solver}", wall, d)
    if args.quick:
        return
    print("\nstates (m = 2, N = 4):")
    for n in (2, 4, 6, 8, 10):
        wall, d = timed(random_plant(n, 2, 4, seed=n), repeat=1, region=REGION)
        row(f"  n={n}", wall, d)
    print("\nvertices (n = 6, m = 2):")
    for N in (1, 2, 4, 8, 16):
        wall, d = timed(random_plant(6, 2, N, seed=N), repeat=1, region=REGION)
        row(f"  N={N}", wall, d)


if __name__ == "__main__":
    main()
