"""Symbolic stage timings: model → steady state → I/O linearization → compiled closed loop.

Cases (targets from the issue): the paper's CSTR (n = 3, r = (1, 1); < 2 s) and two 10-state,
2-input models with Σr_i = 6 and four-dimensional zero dynamics (< 30 s): relative degrees
(3, 3), and (5, 1), whose fifth Lie derivative is the large one. Each case is timed from a fresh Model (no caches) and reports the steps
separately. Run: ``python benches/symbolic_bench.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import sympy as sp

from robustiol import ClosedLoop, Model, Uncertain, chain_gains
from robustiol.examples import cstr

# The 10-state r = (3, 3) model is the one tests/test_closed_loop_api.py checks: time that one.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from iolin_models import ten_state  # noqa: E402


def deep_chain() -> Model:
    """n = 10, m = 2, r = (5, 1): a five-deep chain x1→…→x5 ← u1 whose L_f^5 h has ≈ 17 000
    operations unsimplified (the stress case for the Lie-derivative chain), y2 = x6 ← u2, and
    four states in the zero dynamics."""
    x = sp.symbols("x1:11")
    u1, u2 = sp.symbols("u1 u2")
    th = sp.Symbol("theta")
    x1, x2, x3, x4, x5, x6, x7, x8, x9, x10 = x
    f = [
        -th * x1 * sp.exp(-x1 / (1 + x2**2)) + x2,
        -x2 + sp.tanh(x3) + x1 * x2,
        -x3 + x4 * sp.cos(x1) + sp.Rational(1, 2) * x2 * x3,
        -x4 + x5 + sp.sin(x2 * x3),
        -x5 + x1 * x2 * x3 + x7 * x8,
        -x6 + sp.exp(-x4**2) + x10,
        -x7 + sp.Rational(1, 10) * x1 * x4,
        -2 * x8 + x2 * x5,
        -x9 + sp.tanh(x3 + x6),
        -x10 + sp.Rational(1, 10) * x6 * x9,
    ]
    g = [[0, 0] for _ in range(10)]
    g[4] = [1 + sp.Rational(1, 10) * x9**2, 0]
    g[5] = [sp.Rational(1, 10), 2 + sp.sin(x10)]
    return Model(list(x), [u1, u2], [x1, x6], f=f, g=g, parameters={th: Uncertain(1.0, 0.5, 1.5)}, name="deep_chain")


def run_case(name, make, steady, poles) -> dict[str, float]:
    t = {}
    t0 = time.perf_counter()
    M = make()
    t["model"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    op = steady(M)
    t["steady_state"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    lin = M.io_linearize(op)
    t["io_linearize"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    mp = lin.is_minimum_phase(op)
    t["minimum_phase"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    cl = ClosedLoop(lin, op, chain_gains(lin, poles))
    t["compile"] = time.perf_counter() - t1
    t["total"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    tr = cl.simulate(op.x + 0.05 * (1 + np.abs(op.x)), np.linspace(0, 5, 11))
    t["one_simulation"] = time.perf_counter() - t1
    print(
        f"{name}: r = {lin.relative_degrees}, minimum phase {bool(mp)} "
        f"(eig {np.round(mp.eigenvalues, 4).tolist()}), tape {cl.compiled.tape.n_instructions} instructions, "
        f"simulation {tr.status}"
    )
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    ref = cstr.steady_state()
    cases = [
        (
            "cstr (n=3, r=(1,1))",
            cstr.model,
            lambda M: M.steady_state(outputs={M.states[2]: ref.x[2]}, inputs={M.inputs[0]: 0.1}),
            -1.5,
            2.0,
        ),
        (
            "ten_state (n=10, r=(3,3))",
            ten_state,
            lambda M: M.steady_state(outputs={0: 0.3, 1: 0.2}, guess=np.zeros(12)),
            [-1, -2, -3, -1, -2, -3],
            30.0,
        ),
        (
            "deep_chain (n=10, r=(5,1))",
            deep_chain,
            lambda M: M.steady_state(outputs={0: 0.3, 1: 0.2}, guess=np.zeros(12)),
            [-1, -2, -3, -4, -5, -2],
            30.0,
        ),
    ]
    for name, make, steady, poles, target in cases:
        runs = [run_case(name, make, steady, poles) for _ in range(args.repeat)]
        # The first run pays sympy's cold caches (what a user sees once per process); later
        # runs of the same model hit sympy's cache, so "best" is a lower bound.
        for label, t in (("first", runs[0]), (f"best of {args.repeat}", {k: min(r[k] for r in runs) for k in runs[0]})):
            parts = ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in t.items() if k not in ("total", "one_simulation"))
            print(
                f"  derive + compile, {label}: {t['total']:.3f} s  (target < {target:g} s)  "
                f"[{parts}]; one simulation {t['one_simulation'] * 1e3:.1f} ms"
            )


if __name__ == "__main__":
    main()
