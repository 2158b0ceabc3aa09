"""The loop as it runs in a plant, benchmarked: cost per trajectory of the CSTR loop with a
zero-order hold every T_s, and with a reference or disturbances, each relative to the same
plain continuous loop, measured side by side in one run (one thread, the same samples of A2
uniform over the box, x0 of Fig. 3, 10 min, DP5(4) at the default tolerances; the fastest of five rounds, the loops of a table interleaved in each).

Each sampling instant ends a step and costs one new evaluation of f; an interval shorter than
the continuous integrator's own step (10 min / ≈ 60 steps here) costs at least one step of its
own, so the ratio grows like (mean continuous step) / T_s once T_s is below it.

A signal costs twice: more steps (a step ends the integration steps at its time and restarts
them; a moving reference keeps the loop away from rest, where steps are long) and more work
per evaluation (the pieces or the reference's program; a parameter a signal moves is evaluated
with x instead of once per trajectory): the second table prints both factors.

Usage::

    python benches/sampled_bench.py [--n 20000]
"""

from __future__ import annotations

import argparse

import numpy as np
import sympy as sp

from robustiol import ClosedLoop
from robustiol.examples import cstr
from robustiol.signals import expression, ramp, step

from _timing import fastest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20000)
    args = ap.parse_args()
    M = cstr.model()
    C_A, C_B, T = M.states
    op = M.steady_state(outputs={T: 378.73}, inputs={"F_V": 0.1})
    lin = M.io_linearize(op)
    a2 = np.random.default_rng(0).uniform(*cstr.A2_RANGE, size=(args.n, 1))
    rows = []
    for name, K, ts_list in (("robust (69)", cstr.K_ROBUST, (None, 0.5, 0.05, 0.02)),
                             ("conventional (68)", cstr.K_CONVENTIONAL, (None, 0.5, 0.2, 0.05))):
        runs = fastest({ts: ClosedLoop(lin, op, K, sample_time=ts) for ts in ts_list}, a2, cstr.X0_FIG3, 10.0)
        base = runs[None][0]
        for ts in ts_list:
            best, res = runs[ts]
            ok = float(np.mean(res.status == 0)) if res.status.dtype.kind in "iu" else float(np.mean(res.status == "ok"))
            rows.append((name, ts, best / args.n * 1e6, best / base, float(np.mean(res.metrics["nfev"])),
                         float(np.mean(res.metrics["steps"])), ok))
    print(f"{'design':<18} {'T_s (min)':>9} {'µs/traj':>9} {'ratio':>6} {'nfev':>7} {'steps':>6} {'ok':>5}")
    for name, ts, us, ratio, nfev, steps, ok in rows:
        print(f"{name:<18} {('continuous' if ts is None else f'{ts:g}'):>9} {us:9.1f} {ratio:6.2f} {nfev:7.0f} {steps:6.0f} {ok:5.2f}")

    t = sp.Symbol("t")
    Ts = float(op.y[1])
    loops = {
        "no signal": {},
        "T set-point step": {"reference": {"T": step(5.0, 3.0) + Ts}},
        "T reference 2 sin(t/2) K": {"reference": {"T": expression(Ts + 2 * sp.sin(t / 2), t)}},
        "feed, heat steps; A2 drift": {"disturbances": {"CA0": step(2.0, 0.1), "Q": step(5.0, -60.0), "A2": ramp(0.0, 1e5)}},
    }
    rows2, base2 = [], None
    runs = fastest({name: ClosedLoop(lin, op, cstr.K_ROBUST, **kw) for name, kw in loops.items()}, a2, cstr.X0_FIG3, 10.0)
    for name in loops:
        best, res = runs[name]
        nfev = float(np.mean(res.metrics["nfev"]))
        base2 = (best, nfev) if base2 is None else base2
        rows2.append((name, best / args.n * 1e6, best / base2[0], nfev / base2[1], (best / nfev) / (base2[0] / base2[1])))
    print(f"\n{'robust (69), signals':<28} {'µs/traj':>8} {'ratio':>6} {'nfev ×':>7} {'per eval ×':>10}")
    for name, us, ratio, nf, per in rows2:
        print(f"{name:<28} {us:8.1f} {ratio:6.2f} {nf:7.2f} {per:10.2f}")


if __name__ == "__main__":
    main()
