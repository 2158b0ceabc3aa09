"""Monte Carlo study benchmark: the CSTR closed loop of the paper (robust gain (69)),
A2 uniform over [1.8e5, 2.2e6], x0 of Fig. 3, t ∈ [0, 10] min, DP5(4) rtol 1e-6 atol 1e-9.

Measures, each case in a fresh subprocess (so peak RSS is that case's own):

* ``compare``  — ``robustiol.montecarlo`` (sampling, shards, assembly; no file) and one
  ``Simulator.sweep`` call on the same samples (the engine's own time), interleaved, best of
  ``--repeat``, wall and CPU time;
* ``parquet``  — ``montecarlo`` then ``to_parquet`` (wall time includes the write);
* ``dask``     — Dask LocalCluster (2 workers: threads, then processes) over many small shards
  vs. the same shards run locally on one thread: overhead per shard.

Usage::

    python benches/montecarlo_bench.py [--n 1000000] [--metrics ise,iae,settling_time]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

CASE = r"""
import json, os, resource, sys, time, tempfile
import numpy as np
from robustiol import montecarlo
from robustiol.examples import cstr
from robustiol.study import pick_metrics

case, n, metrics = sys.argv[1], int(sys.argv[2]), sys.argv[3].split(",") if sys.argv[3] else None
sim = cstr.simulator(cstr.K_ROBUST)
box = {"A2": cstr.A2_RANGE}
out = {"case": case, "n": n, "metrics": metrics}
if case == "compare":
    # Interleaved in one process, best of `repeat`: the engine alone (one sweep of the
    # study's own samples) and the whole montecarlo() call; wall and CPU time.
    repeat = int(sys.argv[4])
    s2, _ = pick_metrics(sim, metrics)
    eng, study = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        res = montecarlo(sim, n, box=box, x0=cstr.X0_FIG3, t_final=10.0, metrics=metrics, progress=False)
        study.append((time.perf_counter() - t, time.process_time() - c))
        theta = res.theta
        del res
        t, c = time.perf_counter(), time.process_time()
        r2 = s2.sweep(theta, cstr.X0_FIG3, 10.0)
        eng.append((time.perf_counter() - t, time.process_time() - c))
        del r2
    out["engine_wall_s"], out["engine_cpu_s"] = min(e[0] for e in eng), min(e[1] for e in eng)
    out["study_wall_s"], out["study_cpu_s"] = min(e[0] for e in study), min(e[1] for e in study)
    out["wall_s"] = out["study_wall_s"]
    # The Python layer's own pieces: drawing and checking the samples (plan), and assembling
    # the shards' outputs (the rest of study − engine).
    from robustiol.study import plan
    t = time.perf_counter()
    plan(sim, n, box=box, x0=cstr.X0_FIG3, t_final=10.0, metrics=metrics)
    out["plan_s"] = time.perf_counter() - t
elif case in ("study", "parquet"):
    t = time.perf_counter()
    res = montecarlo(sim, n, box=box, x0=cstr.X0_FIG3, t_final=10.0, metrics=metrics, progress=False)
    out["study_s"] = time.perf_counter() - t
    if case == "parquet":
        path = os.path.join(tempfile.mkdtemp(), "study.parquet")
        t2 = time.perf_counter()
        res.to_parquet(path)
        out["write_s"] = time.perf_counter() - t2
        out["file_mb"] = os.path.getsize(path) / 1e6
    out["wall_s"] = time.perf_counter() - t
    out["ok"] = res.fraction_ok()
elif case == "dask":
    import distributed
    shard, processes = int(sys.argv[4]), sys.argv[5] == "processes"
    kw = dict(box=box, x0=cstr.X0_FIG3, t_final=10.0, metrics=metrics, progress=False, shard_size=shard, threads=1)
    t = time.perf_counter()
    local = montecarlo(sim, n, **kw)
    out["local_s"] = time.perf_counter() - t
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=processes, dashboard_address=None) as cl, distributed.Client(cl) as client:
        ex = client.get_executor()
        montecarlo(sim, 2 * shard, executor=ex, **kw)  # warm-up: workers unpickle the simulator
        t = time.perf_counter()
        res = montecarlo(sim, n, executor=ex, **kw)
        out["dask_s"] = time.perf_counter() - t
    assert res.identical(local)
    out["shards"] = -(-n // shard)
    # Local runs the shards one after another on 1 thread; Dask runs 2 at a time: compare
    # with the ideal 2-way split of the local time.
    out["overhead_per_shard_ms"] = 1e3 * (out["dask_s"] - out["local_s"] / 2) / out["shards"]
out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def run_case(*args: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", CASE, *args], capture_output=True, text=True, check=False)
    if proc.returncode:
        raise SystemExit(proc.stderr)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--metrics", default="ise,iae,max_dev,final_dev,settling_time,max_abs_u",
                    help="comma-separated engine metrics ('' for all)")
    ap.add_argument("--dask-n", type=int, default=20_000)
    ap.add_argument("--dask-shard", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    cmp = run_case("compare", str(a.n), a.metrics, str(a.repeat))
    print(json.dumps(cmp), flush=True)
    pq = min((run_case("parquet", str(a.n), a.metrics) for _ in range(a.repeat)), key=lambda r: r["wall_s"])
    print(json.dumps(pq), flush=True)
    ew, sw = cmp["engine_wall_s"], cmp["study_wall_s"]
    ec, sc = cmp["engine_cpu_s"], cmp["study_cpu_s"]
    print(f"Python layer over the engine: wall {100 * (sw - ew) / ew:+.1f} % ({sw:.2f} s vs {ew:.2f} s), "
          f"CPU {100 * (sc - ec) / ec:+.1f} % ({sc:.2f} s vs {ec:.2f} s); sampling {cmp['plan_s']:.3f} s")
    print(f"{a.n} samples to Parquet: {pq['wall_s']:.2f} s wall (write {pq['write_s']:.2f} s, "
          f"{pq['file_mb']:.0f} MB file), peak RSS {pq['peak_rss_mb']:.0f} MB")
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("dask not installed: pip install 'robustiol[distributed]'")
        return
    for workers in ("threads", "processes"):
        d = run_case("dask", str(a.dask_n), a.metrics, str(a.dask_shard), workers)
        print(json.dumps(d))
        print(f"Dask overhead per shard, 2 worker {workers}: {d['overhead_per_shard_ms']:.2f} ms "
              f"({d['shards']} shards of {a.dask_shard}; local {d['local_s']:.2f} s, Dask {d['dask_s']:.2f} s)")


if __name__ == "__main__":
    main()
