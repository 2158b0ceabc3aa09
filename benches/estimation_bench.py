"""Output feedback, benchmarked: cost per trajectory of the CSTR loop that runs on an extended
Kalman filter's estimate (T and C_B measured with noise, C_A estimated), relative to the same
sampled loop on the full, exact state, measured side by side in one run (one thread, the same
samples of A2 uniform over the box, x0 of Fig. 3, 10 min, DP5(4) at the default tolerances; the
fastest of five rounds, the loops interleaved in each).

The filter adds n + n(n+1)/2 = 9 integrated states to the 3 + 5 of the plant and the metric
integrals (and 3 of its own estimation-error integral), a second evaluation of the nominal
model with its Jacobians per stage (in the same tape as the plant), and a measurement update
at each sampling instant (a scalar q×q Cholesky solve and a Joseph-form covariance update per
lane). The columns: µs per trajectory, the ratio to the full-state loop at the same T_s, and
the evaluations (nfev) and steps per trajectory — the noise and the estimate's jumps change
the step sequence, so the ratio is the product of a per-evaluation cost and a step count.

Usage::

    python benches/estimation_bench.py [--n 5000]
"""

from __future__ import annotations

import argparse

import numpy as np

from robustiol import ClosedLoop, Measurement
from robustiol.examples import cstr

from _timing import fastest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=5000)
    args = ap.parse_args()
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    lin = M.io_linearize(op)
    a2 = np.random.default_rng(0).uniform(*cstr.A2_RANGE, size=(args.n, 1))
    noisy = Measurement(M, ["C_B", "T"], noise={"C_B": 1e-3, "T": 0.05})
    exact = Measurement(M, ["C_B", "T"])
    print(f"{'design':<18} {'T_s':>5} {'loop':<24} {'µs/traj':>8} {'ratio':>6} {'nfev':>7} {'steps':>6} {'ok':>5}")
    for name, K in (("robust (69)", cstr.K_ROBUST), ("conventional (68)", cstr.K_CONVENTIONAL)):
        for ts in (0.05, 0.02):
            loops = {
                "full state": ClosedLoop(lin, op, K, sample_time=ts),
                "EKF, exact sensors": ClosedLoop(lin, op, K, sample_time=ts, measurement=exact,
                                                 initial_error={"C_A": 0.05}),
                "EKF, noisy sensors": ClosedLoop(lin, op, K, sample_time=ts, measurement=noisy,
                                                 initial_error={"C_A": 0.05}),
            }
            runs = fastest(loops, a2, cstr.X0_FIG3, 10.0)
            base = runs["full state"][0]
            for loop, (best, res) in runs.items():
                print(f"{name:<18} {ts:5g} {loop:<24} {best / args.n * 1e6:8.1f} {best / base:6.2f} "
                      f"{np.mean(res.metrics['nfev']):7.0f} {np.mean(res.metrics['steps']):6.0f} "
                      f"{np.mean(res.status == 0):5.2f}")


if __name__ == "__main__":
    main()
