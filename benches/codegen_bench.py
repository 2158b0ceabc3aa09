"""Machine code against the interpreter, through the public API (``codegen=``).

For the CSTR (gain (69), A2 over the box, from Fig. 3's start, 10 min), the ten-state model of
``tests/iolin_models.py`` (r = (3, 3), exp/sin/cos/tanh couplings, 6 min) and the two-link arm
(sin/cos, relative degrees (2, 2), the payload box, 5 min):

* the cost of building the engine with and without code generation (the fastest of 7 builds
  each; their difference is what generating the machine code costs), and
* µs per trajectory of a one-thread sweep on each path (interleaved rounds, the fastest of 5:
  ``benches/_timing.py``), after checking that both give bitwise the same metrics.

::

    python benches/codegen_bench.py [--n 2000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from _timing import fastest  # noqa: E402
from iolin_models import ten_state  # noqa: E402

from robustiol import ClosedLoop, chain_gains  # noqa: E402
from robustiol.examples import cstr  # noqa: E402
from robustiol.examples import two_link_arm as arm  # noqa: E402


def cases(n: int):
    rng = np.random.default_rng(1)
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    lin = M.io_linearize(op)
    yield "CSTR", (lambda **kw: ClosedLoop(lin, op, cstr.K_ROBUST, **kw)), rng.uniform(*cstr.A2_RANGE, size=(n, 1)), \
        cstr.X0_FIG3, 10.0
    T = ten_state()
    top = T.steady_state(outputs={0: 0.3, 1: 0.2}, guess=np.zeros(12))
    tlin = T.io_linearize(top)
    K10 = chain_gains(tlin, [-1, -2, -3, -1.5, -2.5, -3.5])
    lo, hi = T.theta.low, T.theta.high
    yield "ten-state", (lambda **kw: ClosedLoop(tlin, top, K10, **kw)), lo + (hi - lo) * rng.uniform(size=(n, len(lo))), \
        top.x + 0.05, 6.0
    A = arm.model()
    aop = A.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    alin = A.io_linearize(aop)
    KA = chain_gains(alin.relative_degrees, -4.0)
    lo, hi = A.theta.low, A.theta.high
    yield "two-link arm", (lambda **kw: ClosedLoop(alin, aop, KA, **kw)), lo + (hi - lo) * rng.uniform(size=(n, len(lo))), \
        np.zeros(4), 5.0


def build_time(sim, rounds: int = 7) -> float:
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        sim._build_engine(sim.quadratures)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="samples per sweep (default 2000)")
    args = ap.parse_args()
    print(f"{'loop':14s} {'build interp':>13s} {'build native':>13s} {'codegen cost':>13s} "
          f"{'µs/traj interp':>15s} {'µs/traj native':>15s} {'native/interp':>14s}")
    for name, make, theta, x0, t_final in cases(args.n):
        loops = {"interpreter": make(codegen="interpreter"), "native": make(codegen="native")}
        assert loops["native"].simulator.codegen == "native", loops["native"].simulator.engine.codegen_error
        bi = build_time(loops["interpreter"].simulator)
        bn = build_time(loops["native"].simulator)
        best = fastest(loops, theta, x0, t_final)
        (ti, ri), (tn, rn) = best["interpreter"], best["native"]
        for metric, col in ri.metrics.items():
            np.testing.assert_array_equal(rn.metrics[metric], col, err_msg=f"{name}: {metric}")
        per = lambda t: t / len(theta) * 1e6  # noqa: E731
        print(f"{name:14s} {bi * 1e3:10.2f} ms {bn * 1e3:10.2f} ms {(bn - bi) * 1e3:10.2f} ms "
              f"{per(ti):15.2f} {per(tn):15.2f} {tn / ti:14.3f}")


if __name__ == "__main__":
    main()
