"""Faults a long study meets, and what robustiol promises under each.

* ``kill -9`` at random moments of a checkpointed study, then a resume: bitwise the result of an
  uninterrupted run.
* Two processes on one checkpoint directory: the second is refused (its error names the first's
  pid) and the first is unharmed; two different studies started at the same moment: exactly one
  runs, the directory is that one's.
* A full disk (``ENOSPC``, simulated in the Parquet writer and in the manifest writer): the error
  names the shard, nothing written before is lost, a rerun completes to the same numbers.
* A memory-limited process (``RLIMIT_AS``): ``MemoryError`` from the core and from the study's
  up-front check, and the interpreter lives on.
* Ctrl-C: ``simulate`` answers it promptly; a second Ctrl-C while an interrupted study winds
  down never loses the first one's partial result.
* A corrupted checkpoint (random bit flips, truncations of shards and of the manifest): each
  is detected — the shard is reported and recomputed, or the directory refused — and never
  resumes to different numbers.
"""

from __future__ import annotations

import errno
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import mc_models as lin
from robustiol import MonteCarloResult, montecarlo
from robustiol.errors import CheckpointBusy, InvalidInput

TESTS = Path(__file__).resolve().parent
BOX = {"theta": (-1.0, 1.0)}
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])])}


@pytest.fixture(scope="module")
def sim():
    return lin.simulator(2.0)


SIGINT_DEFAULT = "import signal as _signal\n_signal.signal(_signal.SIGINT, _signal.default_int_handler)\n"


def _python(code: str, tmp_path: Path, name: str) -> list[str]:
    script = tmp_path / f"{name}.py"
    # Python keeps SIGINT ignored when its parent ignored it (nohup, a background job without
    # job control): restore the default handler, so that the Ctrl-C tests test the program.
    script.write_text(SIGINT_DEFAULT + textwrap.dedent(code))
    return [sys.executable, str(script)]


# --- kill -9 at random moments ------------------------------------------------------------------

STUDY = dict(box=BOX, x0=[1.5], t_final=3.0, shard_size=500, seed=21)
N_KILL = 40_000

KILL_RUN = """
import sys, time
import mc_models as lin
from robustiol import montecarlo

def tick(done, n):
    if done == 0 or not getattr(tick, "said", False):
        tick.said = True
        print("started", flush=True)
    time.sleep(0.01)  # ~1 s for the 80 shards: kills land in writes, renames and manifest updates

montecarlo(lin.simulator(2.0), {n}, checkpoint={ck!r}, threads=1, progress=tick, **{study!r})
print("finished", flush=True)
"""


def test_kill_9_at_random_moments_then_resume_is_bitwise_an_uninterrupted_run(sim, tmp_path):
    ck = tmp_path / "ck"
    cmd = _python(KILL_RUN.format(n=N_KILL, ck=str(ck), study=STUDY), tmp_path, "kill")
    rng = random.Random(5)
    killed = 0
    for _ in range(4):
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        try:
            assert proc.stdout.readline().strip() == "started", proc.stderr.read()
            time.sleep(rng.uniform(0.0, 0.4))
            proc.send_signal(signal.SIGKILL)
            proc.wait(30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        killed += proc.returncode == -signal.SIGKILL
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a shard the kill kept from the manifest
            partial = MonteCarloResult.from_parquet(ck)  # readable at every moment
        assert partial.n == N_KILL
    assert killed >= 3  # (a run may finish before its kill lands)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a shard whose hash the kill kept from the manifest
        resumed = montecarlo(sim, N_KILL, checkpoint=ck, **STUDY)
    assert resumed.complete
    assert resumed.identical(montecarlo(sim, N_KILL, **{k: v for k, v in STUDY.items() if k != "shard_size"}))
    assert not list(ck.glob(".*tmp-*"))


# --- two processes, one directory ---------------------------------------------------------------

SLOW_RUN = """
import sys, time
import mc_models as lin
from robustiol import montecarlo

def tick(done, n):
    print("started", flush=True)
    time.sleep(0.05)

res = montecarlo(lin.simulator(2.0), 4000, checkpoint={ck!r}, threads=1, progress=tick, box={{"theta": (-1.0, 1.0)}},
                 x0=[1.5], t_final=3.0, shard_size=200, seed=3)
print("finished", res.complete, flush=True)
"""


def test_a_second_process_is_refused_and_the_first_is_unharmed(sim, tmp_path):
    ck = tmp_path / "ck"
    proc = subprocess.Popen(_python(SLOW_RUN.format(ck=str(ck)), tmp_path, "slow"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        assert proc.stdout.readline().strip() == "started", proc.stderr.read()
        kw = dict(box=BOX, x0=[1.5], t_final=3.0, shard_size=200)
        for seed in (3, 4):  # the same study, and another one
            with pytest.raises(CheckpointBusy, match=rf"in use by process {proc.pid} on "):
                montecarlo(sim, 4000, checkpoint=ck, seed=seed, **kw)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert out.split()[-2:] == ["finished", "True"]
    on_disk = MonteCarloResult.from_parquet(ck)
    assert on_disk.complete and on_disk.identical(montecarlo(sim, 4000, box=BOX, x0=[1.5], t_final=3.0, seed=3))


RACE_RUN = """
import os, sys, time
import mc_models as lin
from robustiol import montecarlo
from robustiol.errors import CheckpointBusy, InvalidInput

while not os.path.exists({go!r}):
    time.sleep(0.001)
try:
    montecarlo(lin.simulator(2.0), 3000, checkpoint={ck!r}, threads=1, box={{"theta": (-1.0, 1.0)}},
               x0=[1.5], t_final=3.0, shard_size=100, seed={seed}, progress=lambda d, n: time.sleep(0.01))
    print("ran")
except (CheckpointBusy, InvalidInput) as exc:
    print("refused", type(exc).__name__)
"""


def test_two_studies_started_at_once_on_one_directory_exactly_one_runs(sim, tmp_path):
    outcomes = []
    for attempt in range(3):
        ck, go = tmp_path / f"ck{attempt}", tmp_path / f"go{attempt}"
        procs = [
            subprocess.Popen(_python(RACE_RUN.format(go=str(go), ck=str(ck), seed=seed), tmp_path, f"race{attempt}{seed}"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
            for seed in (1, 2)
        ]
        time.sleep(1.5)  # both imported and waiting
        go.touch()
        outs = []
        for p in procs:
            out, err = p.communicate(timeout=120)
            assert p.returncode == 0, err
            outs.append(out.split())
        outcomes.append(outs)
        winners = [seed for seed, out in zip((1, 2), outs) if out == ["ran"]]
        assert len(winners) == 1, outs
        on_disk = MonteCarloResult.from_parquet(ck)
        assert on_disk.complete and on_disk.settings["seed"] == winners[0]
        assert on_disk.identical(montecarlo(sim, 3000, box=BOX, x0=[1.5], t_final=3.0, seed=winners[0]))


# --- a full disk --------------------------------------------------------------------------------


def _enospc_on_call(monkeypatch, module: object, name: str, failing_call: int, *, partial_write: bool) -> None:
    real = getattr(module, name)
    calls = [0]

    def flaky(*args, **kwargs):
        calls[0] += 1
        if calls[0] == failing_call:
            if partial_write:  # half the file reaches the disk, then it is full
                import io

                import pyarrow.parquet as pq

                table, f = args[0], args[1]
                buf = io.BytesIO()
                pq.write_table(table, buf)
                f.write(buf.getvalue()[: len(buf.getvalue()) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, flaky)


@pytest.mark.parametrize("where", ["shard", "manifest"])
def test_a_full_disk_loses_nothing_already_written(sim, tmp_path, monkeypatch, where):
    import pyarrow.parquet as pq

    from robustiol import store

    ck = tmp_path / "ck"
    kw = dict(box=BOX, x0=[1.5], t_final=3.0, shard_size=100, seed=8)
    if where == "shard":
        _enospc_on_call(monkeypatch, pq, "write_table", 3, partial_write=True)
    else:  # the manifest update after shard 2: its file is on disk, its hash is not
        _enospc_on_call(monkeypatch, store, "write_json_atomic", 4, partial_write=False)
    with pytest.raises(OSError) as info:
        montecarlo(sim, 600, checkpoint=ck, **kw)
    assert info.value.errno == errno.ENOSPC
    assert "shard-000002.parquet" in str(info.value) and "2 shards stored before are intact" in str(info.value)
    assert not list(ck.glob(".*tmp-*"))  # the half-written temporary file is gone
    monkeypatch.undo()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        partial = MonteCarloResult.from_parquet(ck)
    assert len([w for w in seen if "shard-000002.parquet" in str(w.message)]) == (where == "manifest")
    assert not partial.complete and int((partial.status != 5).sum()) == 200  # shards 0 and 1, intact
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        resumed = montecarlo(sim, 600, checkpoint=ck, **kw)
    untrusted = [str(w.message) for w in seen if "not trusted" in str(w.message)]
    assert len(untrusted) == (1 if where == "manifest" else 0), untrusted
    assert resumed.identical(montecarlo(sim, 600, **{k: v for k, v in kw.items() if k != "shard_size"}))


# --- memory ---------------------------------------------------------------------------------------

MEMORY_RUN = """
import resource
import numpy as np
from robustiol import montecarlo
from robustiol.examples import cstr

sim = cstr.simulator(cstr.K_ROBUST)
theta = np.full((20_000_000, 1), cstr.A2_NOMINAL)   # 160 MB: fits; its 4.5 GB of metrics do not
size = int(open("/proc/self/status").read().split("VmSize:")[1].split()[0]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (size + (1 << 30), resource.getrlimit(resource.RLIMIT_AS)[1]))
try:
    sim.sweep(theta, cstr.X0_FIG3, 10.0, threads=1)
    print("sweep ran")
except MemoryError as exc:
    print("sweep MemoryError:", exc)
try:
    montecarlo(sim, 20_000_000, box={"A2": cstr.A2_RANGE}, x0=cstr.X0_FIG3, t_final=10.0)
    print("montecarlo ran")
except MemoryError as exc:
    print("montecarlo MemoryError:", exc)
print("alive", float(sim.sweep(theta[:4], cstr.X0_FIG3, 10.0, threads=1).metrics["ise"][0, 1]) > 0)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS and /proc are Linux's")
def test_a_memory_limited_process_raises_memory_error_and_lives_on(tmp_path):
    proc = subprocess.run(_python(MEMORY_RUN, tmp_path, "mem"), capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr  # no SIGABRT
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("sweep MemoryError: out of memory: the metrics of a sweep needs"), lines
    assert lines[1].startswith("montecarlo MemoryError: this study's results need about") and "metrics=" in lines[1], lines
    assert lines[2] == "alive True"


# --- Ctrl-C ------------------------------------------------------------------------------------------

SIMULATE_SIGINT = """
import os, signal, threading, time
import numpy as np
import mc_models as lin

sim = lin.simulator(2.0)
def interrupt():
    time.sleep(0.5)
    print("sent", time.monotonic(), flush=True)
    os.kill(os.getpid(), signal.SIGINT)
threading.Thread(target=interrupt, daemon=True).start()
try:
    # 10^10 fixed steps: hours, unless Ctrl-C is heard
    sim.simulate([1.0], [0.0, 1000.0], method="rk4", dt=1e-7, max_steps=10**12)
    print("finished")
except KeyboardInterrupt:
    print("interrupted", time.monotonic(), flush=True)
"""


def test_simulate_answers_ctrl_c_promptly(tmp_path):
    proc = subprocess.run(_python(SIMULATE_SIGINT, tmp_path, "sim"), capture_output=True, text=True, timeout=120, env=ENV)
    assert proc.returncode == 0, proc.stderr
    (w1, sent), (w2, got) = (line.split() for line in proc.stdout.splitlines())
    assert (w1, w2) == ("sent", "interrupted")
    assert float(got) - float(sent) < 1.0  # the binding polls every 50 ms


DOUBLE_SIGINT = """
import os, signal, threading, time, warnings
import numpy as np
from robustiol import montecarlo
from robustiol.examples import cstr

warnings.simplefilter("ignore", RuntimeWarning)
sim = cstr.simulator(cstr.K_ROBUST)
for gap in {gaps!r}:
    started = threading.Event()
    def twice():
        started.wait()
        time.sleep(0.15)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(gap)
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=twice, daemon=True).start()
    res = montecarlo(sim, 1_000_000, box={{"A2": cstr.A2_RANGE}}, x0=cstr.X0_FIG3, t_final=10.0, metrics=["ise"],
                     progress=lambda d, n: started.set())
    try:  # the second Ctrl-C lands inside the study (ignored there) or after it returned (here)
        time.sleep(gap + 0.05)
        where = "inside"
    except KeyboardInterrupt:
        where = "after"
    ok = res.status == 0
    print(gap, where, res.complete, int(ok.sum()), bool(np.isfinite(res.metrics["ise"][ok]).all()), flush=True)
print("alive")
"""


def test_a_second_ctrl_c_never_loses_the_first_ones_result(tmp_path):
    gaps = [0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3]
    proc = subprocess.run(_python(DOUBLE_SIGINT.format(gaps=gaps), tmp_path, "twice"), capture_output=True, text=True,
                          timeout=300, env=ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == "alive" and len(lines) == len(gaps) + 1, proc.stdout + proc.stderr
    wheres = []
    for line in lines[:-1]:
        gap, where, complete, n_ok, finite = line.split()
        assert complete == "False" and int(n_ok) > 0 and finite == "True", line
        wheres.append(where)
    assert "inside" in wheres, lines  # some second Ctrl-C hit the winding-down study, and was harmless


# --- a corrupted checkpoint ---------------------------------------------------------------------------

FUZZ = dict(box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=2.0, shard_size=100, seed=13)


@pytest.fixture(scope="module")
def pristine(sim, tmp_path_factory):
    ck = tmp_path_factory.mktemp("pristine") / "ck"
    res = montecarlo(sim, 400, checkpoint=ck, **FUZZ)
    return ck, res


def _damage(path: Path, rng: random.Random) -> str:
    data = bytearray(path.read_bytes())
    if rng.random() < 0.6:
        i = rng.randrange(len(data))
        data[i] ^= 1 << rng.randrange(8)
        how = f"bit flip at byte {i}"
    else:
        cut = rng.randrange(len(data))
        data = data[:cut]
        how = f"truncated to {cut} bytes"
    path.write_bytes(bytes(data))
    return how


def test_damaged_shards_are_detected_reported_and_recomputed(sim, pristine, tmp_path):
    src, reference = pristine
    rng = random.Random(2024)
    for trial in range(40):
        ck = tmp_path / f"ck{trial}"
        shutil.copytree(src, ck)
        k = rng.randrange(4)
        how = _damage(ck / f"shard-{k:06d}.parquet", rng)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            read = MonteCarloResult.from_parquet(ck)  # the reader: the shard treated as missing
            assert not read.complete, how
            resumed = montecarlo(sim, 400, checkpoint=ck, **FUZZ)
        named = [str(w.message) for w in seen if f"shard-{k:06d}.parquet" in str(w.message)]
        assert len(named) == 2 and "recomputed" in named[1], (how, named)
        assert resumed.identical(reference), how
        assert (ck / f"shard-{k:06d}.parquet.corrupt").exists()


def test_a_damaged_manifest_is_always_detected(sim, pristine, tmp_path):
    """Every bit flip or truncation of the manifest is caught: the directory is refused (the
    settings no longer hash to the fingerprint, the JSON does not parse, a key is off), or a
    shard hash no longer matches and that shard is recomputed. Either way the numbers are this
    study's."""
    src, reference = pristine
    rng = random.Random(7)
    outcomes = {"refused": 0, "recomputed": 0, "undetected": 0}
    for trial in range(40):
        ck = tmp_path / f"ck{trial}"
        shutil.copytree(src, ck)
        _damage(ck / "manifest.json", rng)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            try:
                resumed = montecarlo(sim, 400, checkpoint=ck, **FUZZ)
            except InvalidInput:
                outcomes["refused"] += 1
                continue
        assert resumed.identical(reference)
        outcomes["recomputed" if any("not trusted" in str(w.message) for w in seen) else "undetected"] += 1
    assert outcomes["undetected"] == 0 and outcomes["refused"] > 0, outcomes


# --- a raising progress callback ---------------------------------------------------------------------


def test_a_raising_callback_cancels_the_study_everywhere():
    """The callback's exception is raised, and nothing of the study keeps running after it: the
    local path's sweep is cancelled by the engine's watcher, an executor's pending shards are
    cancelled (the pool drains at once instead of running the remaining shards)."""
    from concurrent.futures import ThreadPoolExecutor

    from robustiol.examples import cstr

    sim = cstr.simulator(cstr.K_ROBUST)
    kw = dict(box={"A2": cstr.A2_RANGE}, x0=cstr.X0_FIG3, t_final=10.0, metrics=["ise"], threads=1)

    def boom(done, total):
        if done:
            raise ValueError("callback failed")

    with pytest.raises(ValueError, match="callback failed"):
        montecarlo(sim, 200_000, progress=boom, **kw)  # ≈ 3 s of work if it ran on
    ran = []

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):
            def counted(*a, **k):
                ran.append(1)
                return fn(*a, **k)

            return super().submit(counted, *args, **kwargs)

    pool = Counting(1)  # a window of 4 shards in flight; the callback raises after the first
    with pytest.raises(ValueError, match="callback failed"):
        montecarlo(sim, 200_000, progress=boom, executor=pool, shard_size=2000, **kw)
    pool.shutdown(wait=True)
    assert len(ran) < 4  # the first shard and the one running then, not the queued ones
