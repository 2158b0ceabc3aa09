"""The demo command line, end to end in a subprocess."""

from __future__ import annotations

import re
import subprocess
import sys


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "robustiol", *args], capture_output=True, text=True, timeout=300)


def test_demo_runs_and_summarizes_both_designs():
    proc = _run("demo", "--samples", "200", "--threads", "1")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "conventional (poles at -1.5, Fig. 2): 200 samples" in out
    assert "robust (eq. 69): 200 samples" in out
    fractions = [float(f) for f in re.findall(r"fraction ok (\d\.\d+)", out)]
    assert len(fractions) == 2
    assert all(0.0 <= f <= 1.0 for f in fractions)
    # The operating point printed is the one of docs/paper-notes.md.
    assert "C_A = 0.2789" in out and "C_B = 0.6992" in out and "T = 378.73 K" in out
    assert out.count("ISE min/median/p95/max") == 4  # two outputs per design


def test_demo_is_reproducible_for_a_seed():
    a = _run("demo", "--samples", "50", "--threads", "1", "--seed", "3")
    b = _run("demo", "--samples", "50", "--threads", "2", "--seed", "3")
    assert a.returncode == b.returncode == 0

    def numbers(out: str) -> list[str]:
        # Everything but the timing lines' numbers.
        return [re.sub(r"in [\d.]+ s \([\d.]+ µs/trajectory\)", "", line) for line in out.splitlines() if "compiled" not in line]

    assert numbers(a.stdout) == numbers(b.stdout)


def test_bad_arguments_exit_nonzero_with_a_message():
    for args, word in (
        (("demo", "--samples", "0"), "--samples"),
        (("demo", "--threads", "0"), "--threads"),
        (("demo", "--samples", "many"), "--samples"),
        (("frobnicate",), "invalid choice"),
        ((), "required"),
    ):
        proc = _run(*args)
        assert proc.returncode != 0, args
        assert word in proc.stderr, (args, proc.stderr)
