"""Peer comparison for a robot model: the two-link arm through robustiol's public API and numba.

The case: :mod:`robustiol.examples.two_link_arm` (sin/cos, relative degrees (2, 2)) with the
nominal inner loop u = M_o(q) v + C_o(q, q̇) q̇ + g_o(q) (β_o⁻¹ = M_o, eq. 21) and the chain gain
v = K (z − z_s) with every pole at −4 (``chain_gains``), regulating the joint angles to
``SET_POINT`` from rest at q = 0 over 5 s; the payload θ = (m₂, I₂) uniform over its box;
Dormand–Prince 5(4) at rtol 1e-6, atol 1e-9, the ISE of both joint angles carried as extra
states. The numba row is the same loop written by hand (the arm's equations of motion coded
directly, M(θ) q̈ = τ − C q̇ − g solved by Cramer's rule) around ``compare.numba_dopri``, the
Dormand–Prince loop of ``benches/compare.py``. The script checks that the two agree (the ISE
of every sample within one tolerance unit) before it prints µs per trajectory and the ratio::

    python benches/arm_compare.py [--samples 20000] [--threads 1]

numba is required here (``pip install '.[bench]'``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import RTOL, ATOL, _agree, numba_dopri  # noqa: E402

from robustiol import ClosedLoop, chain_gains  # noqa: E402
from robustiol.examples import two_link_arm as arm  # noqa: E402

T_FINAL = 5.0


def engine_loop() -> tuple[ClosedLoop, np.ndarray, np.ndarray]:
    """The arm's closed loop through the public API, its gain and its set point."""
    A = arm.model()
    op = A.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    lin = A.io_linearize(op)
    K = chain_gains(lin.relative_degrees, -4.0)
    return ClosedLoop(lin, op, K, quadratures=["ise"]), K, np.asarray(op.x, dtype=float)


def numba_solver(K: np.ndarray, xs: np.ndarray):  # type: ignore[no-untyped-def]
    import numba

    c = arm.CONSTANTS
    m1, l1, lc1, lc2, I1, g0 = (c[k] for k in ("m1", "l1", "lc1", "lc2", "I1", "g0"))
    m2o, I2o = arm.PAYLOAD["m2"][0], arm.PAYLOAD["I2"][0]
    kk = np.asarray(K, dtype=float).copy()
    q1s, q2s = xs[0], xs[1]

    @numba.njit(cache=False, fastmath=False)
    def dynamics(q2, w1, w2, c1, c12, m2, I2):  # type: ignore[no-untyped-def]
        """M(q; θ) and the bias b = C q̇ + g of the arm."""
        cq2 = np.cos(q2)
        M11 = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * cq2) + I1 + I2
        M12 = m2 * (lc2 * lc2 + l1 * lc2 * cq2) + I2
        M22 = m2 * lc2 * lc2 + I2
        h = m2 * l1 * lc2 * np.sin(q2)
        b1 = -h * (2.0 * w1 * w2 + w2 * w2) + (m1 * lc1 + m2 * l1) * g0 * c1 + m2 * lc2 * g0 * c12
        b2 = h * w1 * w1 + m2 * lc2 * g0 * c12
        return M11, M12, M22, b1, b2

    @numba.njit(cache=False, fastmath=False)
    def rhs(y, p, out):  # type: ignore[no-untyped-def]
        q1, q2, w1, w2 = y[0], y[1], y[2], y[3]
        c1, c12 = np.cos(q1), np.cos(q1 + q2)
        # Outer loop on z = (q1 − q1s, w1, q2 − q2s, w2), inner loop at the nominal payload.
        e1, e2 = q1 - q1s, q2 - q2s
        v1 = kk[0, 0] * e1 + kk[0, 1] * w1 + kk[0, 2] * e2 + kk[0, 3] * w2
        v2 = kk[1, 0] * e1 + kk[1, 1] * w1 + kk[1, 2] * e2 + kk[1, 3] * w2
        N11, N12, N22, nb1, nb2 = dynamics(q2, w1, w2, c1, c12, m2o, I2o)
        t1 = N11 * v1 + N12 * v2 + nb1
        t2 = N12 * v1 + N22 * v2 + nb2
        # The plant at the true payload: M(θ) q̈ = τ − b(θ).
        M11, M12, M22, b1, b2 = dynamics(q2, w1, w2, c1, c12, p[0], p[1])
        r1, r2 = t1 - b1, t2 - b2
        det = M11 * M22 - M12 * M12
        out[0] = w1
        out[1] = w2
        out[2] = (M22 * r1 - M12 * r2) / det
        out[3] = (M11 * r2 - M12 * r1) / det
        out[4] = e1 * e1
        out[5] = e2 * e2

    return numba_dopri(rhs, np.zeros(4), 2, T_FINAL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the fastest is reported")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    loop, K, xs = engine_loop()
    sim = loop.simulator
    lo, hi = loop.lin.model.theta.low, loop.lin.model.theta.high
    theta = lo + (hi - lo) * np.random.default_rng(args.seed).uniform(size=(args.samples, len(lo)))
    x0 = np.zeros(4)
    solve = numba_solver(K, xs)
    solve(theta[:8])  # compile
    sim.sweep(theta[:64], x0, T_FINAL, threads=args.threads)  # warm up
    t_engine = t_nb = float("inf")
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        res = sim.sweep(theta, x0, T_FINAL, threads=args.threads)
        t_engine = min(t_engine, time.perf_counter() - t0)
        t0 = time.perf_counter()
        ise_nb, nf_nb = solve(theta)
        t_nb = min(t_nb, time.perf_counter() - t0)
    assert (res.status == 0).all(), res.status_counts()
    err = np.max(np.abs(ise_nb - res.metrics["ise"]) / (ATOL + RTOL * np.abs(ise_nb)))
    nfev_same = float(np.mean(nf_nb == res.metrics["nfev"]))
    print(f"ISE: robustiol vs numba, max difference {err:.2g} tolerance units over {args.samples} samples; "
          f"the same number of evaluations on {100 * nfev_same:.1f} % of them")
    _agree("numba", err)
    us_e, us_n = 1e6 * t_engine / args.samples, 1e6 * t_nb / args.samples
    print(f"{'':34s} {'µs/traj':>9s} {'nfev':>7s}")
    print(f"{'robustiol (public API, sweep, ' + sim.codegen + ')':34s} {us_e:9.2f} {res.metrics['nfev'].mean():7.1f}")
    print(f"{'numba @njit Dormand-Prince loop':34s} {us_n:9.2f} {nf_nb.mean():7.1f}")
    print(f"numba / robustiol: {us_n / us_e:.2f}  (threads = {args.threads}; the fastest of {args.rounds} rounds)")


if __name__ == "__main__":
    main()
