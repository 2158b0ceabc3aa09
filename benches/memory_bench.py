"""Peak memory per sample of an unsharded Monte Carlo study (the CSTR, robust gain (69), every
metric the engine carries), against the bytes of the result arrays it returns.

Each size runs in a fresh subprocess; the per-sample figure is the difference of the peak RSS
at ``--n`` and at 1000 samples (the interpreter, numpy, sympy and the compiled tape), divided by
the difference in samples. An implementation that holds its output once comes out near the
result's own bytes per sample; one that copies it comes out near twice.

Usage::

    python benches/memory_bench.py [--n 1000000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CASE = r"""
import json, resource, sys
from robustiol import montecarlo
from robustiol.examples import cstr

n = int(sys.argv[1])
res = montecarlo(cstr.simulator(cstr.K_ROBUST), n, box={"A2": cstr.A2_RANGE}, x0=cstr.X0_FIG3, t_final=10.0)
result = res.theta.nbytes + res.status.nbytes + sum(a.nbytes for a in res.metrics.values())
print(json.dumps({"n": n, "peak": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "result": result}))
"""


def run(n: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CASE, str(n)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    args = ap.parse_args()
    small, big = run(1000), run(args.n)
    dn = big["n"] - small["n"]
    per = (big["peak"] - small["peak"]) / dn
    res = (big["result"] - small["result"]) / dn
    print(f"n = {args.n}: peak RSS {big['peak'] / 2**20:.0f} MiB (baseline {small['peak'] / 2**20:.0f} MiB at 1000)")
    print(f"  {per:.0f} B per sample of peak memory for {res:.0f} B of result arrays per sample (ratio {per / res:.2f})")


if __name__ == "__main__":
    main()
