"""Command line: ``robustiol reproduce`` and ``robustiol demo`` (also ``python -m robustiol …``).

``reproduce`` runs the paper's §4 CSTR example from model to report (every stage, its numbers
beside the paper's, figures and results.json; see :mod:`robustiol.reproduce`).

``demo`` runs a Monte Carlo robustness study of the paper's CSTR through the public API:
A_2 uniform over [1.8e5, 2.2e6] 1/min, x0 = (0.15, 0.7, 390) (Fig. 3), 10 min, Dormand–Prince
5(4) at rtol 1e-6, atol 1e-9, for the conventional design (outer poles at −1.5, Fig. 2) and
the robust gain of eq. (69), and prints a summary of each.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any, Sequence

import numpy as np


def _summary(name: str, res, seconds: float) -> str:  # type: ignore[no-untyped-def]
    ok = res.status == 0
    lines = [f"{name}: {res.n} samples in {seconds:.2f} s ({1e6 * seconds / max(res.n, 1):.1f} µs/trajectory)"]
    counts = ", ".join(f"{k} {v}" for k, v in res.status_counts().items())
    lines.append(f"  status: {counts}  (fraction ok {res.fraction_ok():.4f})")
    m = res.metrics
    labels = ["C_B [kmol/m³]", "T [K]"]
    q = [0.0, 0.5, 0.95, 1.0]
    for j, lab in enumerate(labels):
        ise = np.quantile(m["ise"][ok, j], q) if ok.any() else [np.nan] * 4
        fin = np.quantile(m["final_dev"][ok, j], q) if ok.any() else [np.nan] * 4
        st = m["settling_time"][ok, j]
        settled = np.isfinite(st)
        lines.append(
            f"  {lab:14s} ISE min/median/p95/max = "
            + " / ".join(f"{v:.3g}" for v in ise)
            + "   |final deviation| median/max = "
            + f"{fin[1]:.3g} / {fin[3]:.3g}"
            + f"   settled (2 %) in {100 * settled.mean() if st.size else 0:.1f} % of runs"
            + (f", median {np.median(st[settled]):.2f} min" if settled.any() else "")
        )
    worst = int(np.nanargmax(np.where(ok, m["ise"].sum(axis=1), -np.inf))) if ok.any() else None
    if worst is not None:
        lines.append(f"  worst total ISE {m['ise'][worst].sum():.4g} at sample {worst}")
    return "\n".join(lines)


def demo(samples: int, threads: int | None, seed: int) -> int:
    from .examples import cstr

    rng = np.random.default_rng(seed)
    a2 = rng.uniform(*cstr.A2_RANGE, size=samples).reshape(-1, 1)
    t0 = time.perf_counter()
    compiled = cstr.compile_cstr()
    print(f"compiled the CSTR closed loop in {time.perf_counter() - t0:.2f} s: {compiled.tape!r}")
    ss = cstr.steady_state()
    print(
        "operating point: C_A = {:.4f}, C_B = {:.4f} kmol/m³, T = {:.2f} K, F/V = {:.2f} 1/min, "
        "Q = {:.1f} kJ/min".format(*ss.x, *ss.u)
    )
    print(
        f"study: A2 ~ U[{cstr.A2_RANGE[0]:.3g}, {cstr.A2_RANGE[1]:.3g}] (seed {seed}), "
        f"x0 = {tuple(float(v) for v in cstr.X0_FIG3)}, t in [0, 10] min, dopri5 rtol 1e-6 atol 1e-9\n"
        "settling band: 2 % of each output's initial deviation from its set-point\n"
    )
    for name, K in (("conventional (poles at -1.5, Fig. 2)", cstr.K_CONVENTIONAL), ("robust (eq. 69)", cstr.K_ROBUST)):
        sim = cstr.simulator(K, compiled)
        t0 = time.perf_counter()
        res = sim.sweep(a2, cstr.X0_FIG3, 10.0, threads=threads)
        print(_summary(name, res, time.perf_counter() - t0))
        print()
    return 0


def _count(minimum: int) -> Any:
    """An argparse type: a decimal integer ≥ ``minimum`` (argparse names the flag on failure)."""

    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {v}")
        return v

    parse.__name__ = "integer"
    return parse


def _threads(text: str) -> int:
    from .checks import threads
    from .errors import InvalidInput

    v = _count(1)(text)
    try:
        threads(v, "--threads")
    except InvalidInput as exc:
        raise argparse.ArgumentTypeError(str(exc).replace("--threads = ", "")) from None
    return v


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; every flag is validated before the first stage runs (exit status 2
    and a usage line otherwise)."""
    parser = argparse.ArgumentParser(prog="robustiol", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="CSTR Monte Carlo study of the conventional and robust designs")
    p.add_argument("--samples", type=_count(1), default=200_000, help="number of A2 samples (default 200000)")
    p.add_argument("--threads", type=_threads, default=None, help="worker threads (default: all cores)")
    p.add_argument("--seed", type=_count(0), default=0, help="seed of the A2 sample (default 0)")
    demo_parser = p
    p = sub.add_parser("reproduce", help="the paper's CSTR from model to report (report.md, figures, results.json)")
    p.add_argument("--out", default="robustiol-reproduce", help="output folder (default ./robustiol-reproduce)")
    p.add_argument("--samples", type=_count(1), default=200_000, help="Monte Carlo samples per design (default 200000)")
    p.add_argument("--threads", type=_threads, default=None, help="worker threads (default: all cores)")
    p.add_argument("--seed", type=_count(0), default=0, help="seed of the Sobol samples (default 0)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    reproduce_parser = p
    args = parser.parse_args(argv)
    from .errors import InvalidInput

    if args.command == "reproduce":
        from .reproduce import check_arguments, reproduce

        try:
            check_arguments(args.out, args.samples, args.threads, args.seed)
        except InvalidInput as exc:
            reproduce_parser.error("--" + str(exc).replace(" = ", " ", 1))
        reproduce(args.out, samples=args.samples, threads=args.threads, seed=args.seed, figures=not args.no_figures)
        return 0
    if args.command == "demo":
        from .montecarlo import memory_available
        from .reproduce import SAMPLE_BYTES

        need = args.samples * (8 + 2 * SAMPLE_BYTES)  # A2 and one design's sweep at a time
        avail = memory_available()
        if avail is not None and need > avail:
            demo_parser.error(f"--samples {args.samples} needs about {need / 2**30:.1f} GiB, more than the "
                              f"{avail / 2**30:.1f} GiB this process can allocate")
        return demo(args.samples, args.threads, args.seed)
    return 2  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
