"""Command line: ``robustiol reproduce`` and ``robustiol demo`` (also ``python -m robustiol …``).

``robustiol --help`` and each command's ``--help`` print plain-text descriptions of the same
(what runs, what is written where, how long it takes) without loading the numerical stack. A bad
flag exits with status 2 and a message that names the flag and what to type instead.

``reproduce`` runs the paper's §4 CSTR example from model to report (every stage, its numbers
beside the paper's, figures and results.json; see :mod:`robustiol.reproduce`).

``demo`` runs a Monte Carlo robustness study of the paper's CSTR through the public API:
A_2 uniform over [1.8e5, 2.2e6] 1/min, x0 = (0.15, 0.7, 390) (Fig. 3), 10 min, Dormand–Prince
5(4) at rtol 1e-6, atol 1e-9, for the conventional design (outer poles at −1.5, Fig. 2) and
the robust gain of eq. (69), and prints a summary of each.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from typing import Any, Sequence

# How long each command takes at its default --samples, as its --help says it: update these two
# when the benchmarks are re-measured (docs/benchmarks.md).
_REPRODUCE_TAKES = "about a minute on 2 cores"
_DEMO_TAKES = "about 12 s on 2 cores"

_DESCRIPTION = """\
robustiol: robust controllers for uncertain multivariable nonlinear plants (Kolavennu,
Palanki & Cockburn 2001, multi-model H2/H-infinity synthesis on an I/O-linearizing inner
loop), from the command line. Also run as "python -m robustiol".

Commands:
  reproduce  runs the paper's section 4 CSTR example through every stage of the method, from
             the model to a report with its numbers beside the paper's, and writes report.md,
             results.json and PNG figures into a folder
  demo       simulates the paper's CSTR for many values of its uncertain parameter, under the
             conventional and the robust design, and prints a summary of each (no files)

"robustiol COMMAND --help" says what a command runs, writes and takes."""

_REPRODUCE = f"""\
Runs the paper's section 4 example, the CSTR of robustiol.examples.cstr, through every stage of
the method and writes a report with its numbers beside the paper's. One progress line per
stage, in this order:

   1 model           the CSTR model (eqs. 62-63, Table 1) and its uncertain A2
   2 io_linearize    the I/O linearization: relative degrees, the decoupling matrix beta(x)
   3 steady_state    the operating point and its zero dynamics
   4 characterize    Lemmas 1-2: the polytope A(theta) and the bound W_d
   5 assumptions     Theorem 2's assumptions over the whole parameter box
   6 synthesize      Theorem 1: the robust gain of eq. (69) by multi-model H2/H-infinity LMIs
   7 verification    true H-infinity and H2 norms and poles at every vertex
   8 simulations     Figs. 2-4: the designs at three A2 values from two initial states
   9 certificate     what the design guarantees for the nonlinear loop, checked by simulation
  10 montecarlo      Monte Carlo over A2 (--samples per design) and over A2 and x0 (a quarter
                     as many), worst cases and robustness margins
  11 plant           the CSTR in a plant: limited heat duty, sampled controller, disturbances
  12 estimation      on measured outputs: C_A estimated by an extended Kalman filter
  13 figures         the PNG figures (skipped with --no-figures)
  14 report          report.md and results.json

Writes into the --out folder (created if missing; files of these names are replaced):

  report.md            the report: each stage's numbers beside the paper's, time per stage
  results.json         every number of the report
  fig2_conventional.png, fig3_robust.png, fig4_robust.png
                       the paper's Figs. 2-4 redrawn from this run's simulations
  envelope_conventional.png, envelope_conventional_fast.png, envelope_robust.png
                       each design's outputs over Monte Carlo samples of A2
  robustness_map_A2.png, robustness_map_x0.png
                       the ISE of the outputs over A2, and over the initial state x0
  plant_scenario.png   the plant scenario at the low end of the A2 range

Takes {_REPRODUCE_TAKES} at the default --samples; the Monte Carlo stages, most of the
time, grow in proportion to --samples."""

_DEMO = f"""\
Simulates the paper's CSTR for --samples values of its uncertain rate constant A2, drawn
uniformly from [1.8e5, 2.2e6] 1/min (seeded by --seed), under two designs:

  conventional  the I/O-linearizing controller with outer poles at -1.5 (the paper's Fig. 2)
  robust        the robust gain of the paper's eq. (69)

Each run starts from x0 = (C_A, C_B, T) = (0.15, 0.7, 390) (Fig. 3) and lasts 10 min
(Dormand-Prince 5(4), rtol 1e-6, atol 1e-9). For each design it prints how the integrations
ended, quantiles of the ISE and of the final deviation of C_B and T, how often and how fast
they settle into 2 % of their initial deviation, and the worst sample. Writes no files.

Takes {_DEMO_TAKES} at the default --samples, in proportion to --samples."""


def _summary(name: str, res, seconds: float) -> str:  # type: ignore[no-untyped-def]
    import numpy as np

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
    """``robustiol demo``: the study its help describes; prints its summary, returns 0."""
    import numpy as np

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


#: The largest --seed (the Sobol and NumPy generators take a 64-bit seed).
_MAX_SEED = 2**63 - 1


def _count(minimum: int, maximum: int | None = None, hint: str = "") -> Any:
    """An argparse type: a decimal integer in [``minimum``, ``maximum``] (argparse names the flag
    on failure; ``hint``, when given, ends each message: what to type instead)."""
    tail = f" ({hint})" if hint else ""

    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}{tail}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {v}{tail}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got {v}{tail}")
        return v

    parse.__name__ = "integer"
    return parse


def _threads(text: str) -> int:
    """An argparse type: a thread count :func:`robustiol.checks.threads` accepts, in words a
    command line can follow (omit the flag, not "pass None")."""
    from .checks import MAX_THREADS_PER_CORE, cores, threads
    from .errors import InvalidInput

    v = _count(1, hint="omit --threads to use all cores")(text)
    try:
        threads(v, "--threads")
    except InvalidInput:
        n = cores()
        raise argparse.ArgumentTypeError(
            f"{v} is more than {MAX_THREADS_PER_CORE} per core on this machine's {n} cores: type at most "
            f"--threads {MAX_THREADS_PER_CORE * n}, or omit --threads for one thread per core"
        ) from None
    return v


#: :func:`robustiol.reproduce.check_arguments`'s messages (written for Python callers) as a
#: command line says them: (pattern, replacement), the first that matches is used.
_FLAG_MESSAGES = (
    (r"^samples = (\d+) (.*): pass at most about (\d+) samples$", r"--samples \1 \2: type --samples \3 or fewer"),
    (r"^out = (.*) exists and is not a directory: pass a directory \(it is created if missing\)$",
     r"--out \1 exists and is not a directory: give --out a folder (one that does not exist yet is created)"),
    (r"^out = (.*) cannot be written \((.*)\): pass a writable folder$",
     r"--out \1 cannot be written (\2): give --out a folder you can write to"),
    (r"^(\w+) = ", r"--\1 "),
    (r"^(\w+) must ", r"--\1 must "),
)


def _flag_message(message: str) -> str:
    """An :class:`~robustiol.errors.InvalidInput` message about an argument of
    :func:`robustiol.reproduce.reproduce`, reworded to name its command-line flag."""
    for pattern, replacement in _FLAG_MESSAGES:
        text, n = re.subn(pattern, replacement, message, count=1, flags=re.S)
        if n:
            return text
    return message


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; every flag is validated before the first stage runs (exit status 2
    and a usage line otherwise)."""
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog="robustiol", description=_DESCRIPTION, formatter_class=raw)
    # The commands are listed in the description (no help= below, so argparse lists them only once).
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", help="reproduce or demo, as above")
    seed = _count(0, _MAX_SEED)
    p = sub.add_parser("reproduce", formatter_class=raw, description=_REPRODUCE)
    p.add_argument("--out", default="robustiol-reproduce", metavar="DIR",
                   help="folder to write into, created if missing (default ./robustiol-reproduce)")
    p.add_argument("--samples", type=_count(1), default=200_000, metavar="N",
                   help="Monte Carlo samples of A2 per design (default 200000)")
    p.add_argument("--threads", type=_threads, default=None, metavar="N", help="worker threads (default: all cores)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="seed of the Sobol samples (default 0)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    reproduce_parser = p
    p = sub.add_parser("demo", formatter_class=raw, description=_DEMO)
    p.add_argument("--samples", type=_count(1), default=200_000, metavar="N", help="number of A2 samples (default 200000)")
    p.add_argument("--threads", type=_threads, default=None, metavar="N", help="worker threads (default: all cores)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="seed of the A2 sample (default 0)")
    demo_parser = p
    args = parser.parse_args(argv)
    from .errors import InvalidInput

    if args.command == "reproduce":
        from .reproduce import check_arguments, reproduce

        try:
            check_arguments(args.out, args.samples, args.threads, args.seed)
        except InvalidInput as exc:
            reproduce_parser.error(_flag_message(str(exc)))
        reproduce(args.out, samples=args.samples, threads=args.threads, seed=args.seed, figures=not args.no_figures)
        return 0
    if args.command == "demo":
        from .montecarlo import memory_available
        from .reproduce import SAMPLE_BYTES

        per_sample = 8 + 2 * SAMPLE_BYTES  # A2 and one design's sweep at a time
        need = args.samples * per_sample
        avail = memory_available()
        if avail is not None and need > avail:
            demo_parser.error(f"--samples {args.samples} needs about {need / 2**30:.1f} GiB, more than the "
                              f"{avail / 2**30:.1f} GiB this process can allocate: type --samples "
                              f"{int(avail // per_sample)} or fewer")
        return demo(args.samples, args.threads, args.seed)
    return 2  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
