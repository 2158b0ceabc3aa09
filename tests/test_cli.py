"""The demo command line, end to end in a subprocess."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest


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


# --- what a newcomer meets first: --help, fast and in plain words ---------------------------------

#: What ``--help`` must not load (each costs 0.2–1 s; together they took --help to 3–6 s).
HEAVY = ("numpy", "scipy", "sympy", "cvxpy", "pandas", "pyarrow", "matplotlib")
HELPS = ((), ("reproduce",), ("demo",))


def _imported(*args: str) -> tuple[subprocess.CompletedProcess, set[str]]:
    """``python -X importtime -m robustiol ARGS``: the process and the top-level packages it imported."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "robustiol", *args],
                          capture_output=True, text=True, timeout=300)
    names = {line.rsplit("|", 1)[1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    return proc, names


def test_help_loads_none_of_the_numerical_stack():
    for args in HELPS:
        proc, names = _imported(*args, "--help")
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "usage: robustiol" in proc.stdout
        loaded = sorted({n.split(".")[0] for n in names} & set(HEAVY))
        assert not loaded, f"robustiol {' '.join(args)} --help imports {loaded}"
        stages = sorted(n for n in names if n.startswith("robustiol.") and n not in {"robustiol.cli", "robustiol.__main__",
                                                                                      "robustiol._core", "robustiol.errors"})
        assert not stages, f"robustiol {' '.join(args)} --help imports {stages}"


def test_help_is_plain_text_and_says_what_each_command_does():
    from robustiol import cli

    for args in HELPS:
        proc = _run(*args, "--help")
        assert proc.returncode == 0
        text = proc.stdout
        assert "`" not in text and not re.search(r":\w+:", text), text  # no reST roles or literals
        assert "``" not in text and ":mod:" not in text
    top = _run("--help").stdout
    assert "reproduce  runs the paper's section 4 CSTR example" in top
    assert "demo       simulates the paper's CSTR" in top
    assert 'robustiol COMMAND --help' in top
    demo = _run("demo", "--help").stdout
    for needle in ("conventional", "robust", "eq. (69)", "--samples", "--seed", "Writes no files", cli._DEMO_TAKES):
        assert needle in demo, needle


def test_reproduce_help_lists_its_stages_files_and_time():
    """The stages and files are read from reproduce.py's source, so that the help cannot fall behind."""
    from robustiol import cli, reproduce

    text = _run("reproduce", "--help").stdout
    source = open(reproduce.__file__, encoding="utf-8").read()
    stages = re.findall(r'\bdone\("(\w+)"', source) + ["report"]
    assert len(stages) == 14
    listed = re.findall(r"^\s+(\d+) (\w+)\s", text, flags=re.M)
    assert [name for _, name in listed] == stages
    assert [int(i) for i, _ in listed] == list(range(1, 15))
    files = set(re.findall(r'"(\w+\.png)"', source)) | {f"envelope_{d}.png" for d in reproduce._DESIGNS}
    files |= {"report.md", "results.json"}
    assert len(files) == 11
    for name in files:
        assert name in text, name
    assert "--out" in text and "--no-figures" in text
    assert f"Takes {cli._REPRODUCE_TAKES} at the default --samples" in " ".join(text.split())


# --- the laziness --help rests on: the package imports a stage when a name is first used ----------


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_import_robustiol_loads_no_stage_until_a_name_is_used():
    proc = _python(
        "import sys, robustiol\n"
        f"heavy = {HEAVY!r}\n"
        "assert not [m for m in sys.modules if m.split('.')[0] in heavy], sorted(sys.modules)\n"
        "assert set(robustiol.__all__) <= set(dir(robustiol))\n"
        "from robustiol import Model\n"
        "assert robustiol.Model is Model and 'sympy' in sys.modules\n"
        "import robustiol.iolin\n"
        "assert robustiol.iolin.io_linearize is robustiol.io_linearize\n"
    )
    assert proc.returncode == 0, proc.stderr


# The conveniences must exist on every Model, IOLinearization and ClosedLoop a user can hold,
# however the class was reached (each case in a fresh interpreter).
CONVENIENCES = (
    "from robustiol.model import Model as C; names = ['io_linearize', 'steady_state']",
    "from robustiol.iolin import IOLinearization as C; names = ['perturbations']",
    "from robustiol.closed_loop import ClosedLoop as C; names = ['montecarlo']",
    "import robustiol.closed_loop as m; C = m.ClosedLoop; names = ['montecarlo']",
    "from robustiol import Model as C; names = ['io_linearize', 'steady_state']",
    "import robustiol; C = robustiol.ClosedLoop; names = ['montecarlo']",
    "from robustiol.examples import cstr; C = type(cstr.model()); names = ['io_linearize', 'steady_state']",
    "from robustiol.examples import cstr; from robustiol.iolin import IOLinearization as C; names = ['perturbations']",
)


def test_the_conveniences_exist_however_the_class_was_imported():
    for setup in CONVENIENCES:
        proc = _python(setup + "\nfor n in names: assert callable(getattr(C, n)), n\n")
        assert proc.returncode == 0, (setup, proc.stderr)


def test_the_conveniences_work_after_importing_only_the_example():
    proc = _python(
        "from robustiol.examples import cstr\n"
        "M = cstr.model()\n"
        "op = M.steady_state(outputs={M.states[2]: cstr.steady_state().x[2]}, inputs={M.inputs[0]: 0.1})\n"
        "lin = M.io_linearize(op)\n"
        "assert tuple(lin.relative_degrees) == (1, 1)\n"
        "assert lin.perturbations() is not None\n"
        "import robustiol\n"
        "assert robustiol.montecarlo.__module__ == 'robustiol.montecarlo'  # the function, not the module\n"
        "assert robustiol.perturbations.__module__ == 'robustiol.perturbations'\n"
    )
    assert proc.returncode == 0, proc.stderr


# --- messages for bad flags name the flag and what to type, never a Python value ------------------


def _error(capsys, *args: str) -> str:
    from robustiol.cli import main

    with pytest.raises(SystemExit) as exc:
        main(list(args))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "None" not in err and "pass " not in err, err  # Python words, not a command line's
    return " ".join(err.split())


@pytest.mark.parametrize("command", ["reproduce", "demo"])
def test_thread_messages(capsys, command):
    from robustiol.checks import MAX_THREADS_PER_CORE, cores

    cap = MAX_THREADS_PER_CORE * cores()
    err = _error(capsys, command, "--threads", str(cap + 1))
    assert f"argument --threads: {cap + 1} is more than {MAX_THREADS_PER_CORE} per core" in err
    assert f"type at most --threads {cap}, or omit --threads" in err
    for bad in ("0", "-2"):
        err = _error(capsys, command, "--threads", bad)
        assert "argument --threads: must be at least 1" in err and "omit --threads to use all cores" in err
    err = _error(capsys, command, "--threads", "all")
    assert "argument --threads: expected an integer, got 'all' (omit --threads to use all cores)" in err


@pytest.mark.parametrize("command", ["reproduce", "demo"])
def test_samples_and_seed_messages(capsys, command):
    assert "argument --samples: must be at least 1, got 0" in _error(capsys, command, "--samples", "0")
    assert "argument --samples: expected an integer, got '1e5'" in _error(capsys, command, "--samples", "1e5")
    assert "argument --seed: must be at least 0, got -1" in _error(capsys, command, "--seed", "-1")
    assert f"argument --seed: must be at most {2**63 - 1}" in _error(capsys, command, "--seed", str(2**63))


@pytest.mark.parametrize("command", ["reproduce", "demo"])
def test_too_many_samples_for_memory(capsys, tmp_path, command):
    from robustiol.montecarlo import memory_available

    if memory_available() is None:
        pytest.skip("this platform does not say how much memory a process can allocate")
    out = ["--out", str(tmp_path)] if command == "reproduce" else []
    err = _error(capsys, command, *out, "--samples", str(10**15))
    assert re.search(rf"--samples {10**15} needs about [\d.]+ GiB.*: type --samples \d+ or fewer", err), err


def test_out_messages(capsys, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    err = _error(capsys, "reproduce", "--out", str(a_file))
    assert f"--out '{a_file}' exists and is not a directory: give --out a folder" in err
    err = _error(capsys, "reproduce", "--out", str(a_file / "below"))
    assert f"--out '{a_file / 'below'}' cannot be written (" in err and "give --out a folder you can write to" in err
    if hasattr(os, "geteuid") and os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            err = _error(capsys, "reproduce", "--out", str(locked))
        finally:
            locked.chmod(0o700)
        assert f"--out '{locked}' cannot be written (Permission denied)" in err


def test_every_message_of_check_arguments_is_reworded():
    """Each of reproduce.check_arguments' messages, as the CLI prints it, begins with its flag."""
    from robustiol.cli import _flag_message
    from robustiol.errors import InvalidInput
    from robustiol.reproduce import check_arguments

    messages = []
    for args in (("x", 0, None, 0), ("x", 1, 0, 0), ("x", 1, None, -1), ("x", 1, None, 2**63), (__file__, 1, None, 0)):
        with pytest.raises(InvalidInput) as exc:
            check_arguments(*args)
        messages.append(str(exc.value))
    for message in messages:
        text = _flag_message(message)
        assert text.startswith("--"), (message, text)
        assert " = " not in text.split(":")[0], text
