"""Uncertainty characterization (Lemmas 1–2) timings and the CSTR numbers it derives.

Cases:

* the paper's CSTR, θ = relative deviation of A2 (eq. 67), W_d over the region
  C_A, C_B ± 0.1 kmol/m³, T ± 10 K (target < 5 s);
* the same CSTR with E2 uncertain instead (not affine in θ → overbound);
* the 10-state, r = (3, 3) model of ``symbolic_bench.py`` (a larger symbolic case).

Each case is timed from a fresh Model (no caches): model + steady state + I/O linearization
("setup") separately from ``characterize`` (Lemma 1, Lemma 2, the polytope and W_d).
Every case runs twice, with the certified W_d (interval branch and bound, the default) and with
the sampled estimate (Sobol samples + local maximization), in the same run: the ratio of the
times is the price of the certificate, and per channel the bound's tightness is printed as
certified / best value found (≥ 1 by construction) and certified / sampled (≥ 1 unless the
sampled estimate is wrong). Targets for the certified W_d: CSTR < 5 s, ten-state < 60 s.
The derived CSTR A_1 is printed beside the paper's eq. (67). Run:
``python benches/characterize_bench.py [--repeat N] [--samples S]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import sympy as sp

from robustiol import Model, Uncertain, characterize
from robustiol.examples import cstr

sys.path.insert(0, str(Path(__file__).resolve().parent))


def cstr_setup(uncertain: str = "A2"):
    M = cstr.model()
    if uncertain == "E2":
        E2 = sp.Symbol("E2")
        consts = {s: v for s, v in M.constants.items() if s != E2}
        consts[M.parameter("A2")] = cstr.A2_NOMINAL
        M = Model(M.states, M.inputs, list(M.h), M.f, M.g, parameters={E2: Uncertain(6.5e4, 6.3e4, 6.7e4)},
                  constants=consts, name="cstr_E2")
    ref = cstr.steady_state()
    op = M.steady_state(outputs={M.states[2]: ref.x[2]}, inputs={M.inputs[0]: cstr.FV_STEADY})
    lin = M.io_linearize(op)
    x = op.x
    region = [(x[0] - 0.1, x[0] + 0.1), (x[1] - 0.1, x[1] + 0.1), (x[2] - 10.0, x[2] + 10.0)]
    return lin, op, region


def ten_state_setup():
    from symbolic_bench import ten_state  # type: ignore[import-not-found]

    M = ten_state()
    op = M.steady_state(outputs=[0.5, 0.2])
    lin = M.io_linearize(op)
    region = [(v - 0.1, v + 0.1) for v in op.x]
    return lin, op, region


def time_case(name: str, setup, repeat: int, samples: int, budget: int | None = None) -> tuple[float, float, object]:
    """Median setup time, median certified characterize time, the certified result."""
    setups, chars = [], {"certified": [], "sampled": []}
    res: dict[str, object] = {}
    extra = {} if budget is None else {"bound_budget": budget}
    for _ in range(repeat):
        t0 = time.perf_counter()
        lin, op, region = setup()
        setups.append(time.perf_counter() - t0)
        for bound in ("certified", "sampled"):
            t1 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res[bound] = characterize(lin, op, region=region, samples=samples, bound=bound,
                                          **(extra if bound == "certified" else {}))
            chars[bound].append(time.perf_counter() - t1)
    s = statistics.median(setups)
    c, smp = statistics.median(chars["certified"]), statistics.median(chars["sampled"])
    cert, sam = res["certified"], res["sampled"]
    print(f"{name:<28} setup {s:7.3f} s   characterize certified {c:7.3f} s, sampled {smp:7.3f} s median "
          f"(ratio {c / smp:.2f}; {repeat} runs; {samples} Sobol samples, {cert.n_vertices} vertices)")
    for i, (b, f, e) in enumerate(zip(cert.W_d_bound, cert.W_d_found, sam.W_d_bound)):
        print(f"    W_d[{i}] certified {b:.9g}   certified/found {b / f if f else float('inf'):.3e}   "
              f"certified/sampled {b / e if e else float('inf'):.6f}")
    return s, c, cert


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--samples", type=int, default=8192)
    ap.add_argument("--skip-large", action="store_true")
    args = ap.parse_args()

    _, c, res = time_case("CSTR, A2 (affine)", cstr_setup, args.repeat, args.samples)
    time_case("CSTR, E2 (overbound)", lambda: cstr_setup("E2"), args.repeat, args.samples)
    if not args.skip_large:
        _, c10, _ = time_case("ten_state r=(3,3)", ten_state_setup, 1, args.samples)
        print(f"ten-state characterize with the certified W_d: {c10:.1f} s (target < 60 s): {'OK' if c10 < 60 else 'SLOW'}")

    print()
    print(res.summary())
    A1 = res.A_k[0]
    paper = np.array([[0.0013, 5.2e-5], [0.0155, 6.2e-4]])
    print("\nA_1 (A(θ) = θ A_1), derived vs. printed in eq. (67):")
    for i in range(2):
        print(f"  row {i + 1}: derived [{A1[i, 0]:.4g}, {A1[i, 1]:.4g}]   paper [{paper[i, 0]:.4g}, {paper[i, 1]:.4g}]"
              f"   ratio {A1[i, 0] / paper[i, 0]:.3g}, {A1[i, 1] / paper[i, 1]:.3g}")
    print(f"\nCSTR characterize including the certified W_d: {c:.3f} s (target < 5 s): {'OK' if c < 5 else 'SLOW'}")


if __name__ == "__main__":
    main()
