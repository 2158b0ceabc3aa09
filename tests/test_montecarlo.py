"""robustiol.montecarlo: closed-form metrics, determinism over threads/shards/executors,
statuses, checkpoint/resume (including kill -9), interruption, bad input."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import mc_models as lin
import robustiol
from robustiol import Specification
from robustiol import STATUS_NAMES, MonteCarloResult, montecarlo
from robustiol.errors import InvalidInput

STATUS = {name: code for code, name in enumerate(STATUS_NAMES)}
BOX = {"theta": (-1.0, 1.0)}  # θ_o = 0.5 inside; λ = θ − θ_o − k < 0 for k = 2
K, T, X0 = 2.0, 3.0, [1.5]
TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def sim():
    return lin.simulator(K)


@pytest.fixture(scope="module")
def reference(sim):
    """One local, unsharded run: what every other way of running must reproduce bitwise."""
    return montecarlo(sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11)


def _same(a: MonteCarloResult, b: MonteCarloResult) -> None:
    assert a.identical(b), (a, b)
    assert a.fingerprint == b.fingerprint


# --- answers known in closed form ------------------------------------------------------


def test_ise_and_settling_time_closed_form(sim):
    res = montecarlo(sim, 200, box=BOX, x0=X0, t_final=T, rtol=1e-10, atol=1e-12, seed=1)
    assert res.status_counts() == {"ok": 200}
    th = res.theta[:, 0]
    assert th.min() >= -1.0 and th.max() <= 1.0
    ise = lin.ise_exact(1.5, th, K, T)
    np.testing.assert_allclose(res.metrics["ise"][:, 0], ise, rtol=1e-7)
    # The band is seen at the first accepted step inside it: within one step of the exact time.
    st = res.metrics["settling_time"][:, 0]
    exact = lin.settling_exact(th, K)
    step = T / res.metrics["steps"]
    assert np.all(st >= exact - 1e-12) and np.all(st <= exact + 4 * step)


def test_ise_at_nominal_is_the_textbook_formula(sim):
    res = montecarlo(sim, theta=[[lin.THETA_O]], box=BOX, x0=X0, t_final=T, rtol=1e-10, atol=1e-12)
    assert res.metrics["ise"][0, 0] == pytest.approx(1.5**2 * (1 - np.exp(-2 * K * T)) / (2 * K), rel=1e-8)


def test_metric_selection_carries_only_the_chosen_integrals(sim):
    res = montecarlo(sim, 50, box=BOX, x0=X0, t_final=T, metrics=["ise", "settling_time"], rtol=1e-10, atol=1e-12)
    assert list(res.metrics) == ["ise", "settling_time"]
    assert res.simulator.quadratures == ("ise",)
    np.testing.assert_allclose(res.metrics["ise"][:, 0], lin.ise_exact(1.5, res.theta[:, 0], K, T), rtol=1e-7)
    none = montecarlo(sim, 50, box=BOX, x0=X0, t_final=T, metrics=["max_dev", "steps"], spec=Specification(settled=False))
    assert none.simulator.quadratures == ()
    assert list(none.metrics) == ["max_dev", "steps"]
    # The default specification reads the settling time: it is kept on top of those asked for.
    judged = montecarlo(sim, 50, box=BOX, x0=X0, t_final=T, metrics=["max_dev", "steps"])
    assert list(judged.metrics) == ["max_dev", "settling_time", "steps"] and judged.simulator.quadratures == ()
    np.testing.assert_array_equal(none.metrics["max_dev"][:, 0], 1.5)  # |x| decays from x0
    assert none.settings["model"] != res.settings["model"]  # step sequences differ


def test_unstable_samples_are_flagged_left_box_and_the_study_goes_on():
    """k = 1: λ = θ − 1.5, so θ > 1.5 diverges; the state box x_max = 10 ends those runs (status left_box)."""
    sim = lin.simulator(1.0, x_max=[10.0], x_min=[-10.0])
    res = montecarlo(sim, 400, box={"theta": (0.0, 3.0)}, x0=[1.0], t_final=5.0, seed=2)
    th = res.theta[:, 0]
    lam = th - 1.5
    leaves = np.exp(lam * 5.0) > 10.0  # |x(T)| = e^{λT}
    clear = np.abs(lam * 5.0 - np.log(10.0)) > 0.05
    st = res.status
    assert np.all(st[leaves & clear] == STATUS["left_box"])
    assert np.all(st[~leaves & clear] == STATUS["ok"])
    assert 0.2 < res.fraction_ok() < 0.8
    # Diverged samples stop at the first accepted step after |x| = e^{λt} passes 10 (t = ln 10/λ).
    div = (st == STATUS["left_box"]) & clear
    t_end, exact = res.metrics["t_end"][div], np.log(10.0) / lam[div]
    assert np.all(t_end >= exact * (1 - 1e-9))
    assert np.all(t_end <= exact + 3 * 5.0 / res.metrics["steps"][div])
    assert (res.metrics["t_end"][st == 0] == 5.0).all()


# --- determinism: seeds, threads, shards, executors ------------------------------------


def test_seeds_reproduce_and_differ(sim, reference):
    again = montecarlo(sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11)
    _same(reference, again)
    other = montecarlo(sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=12)
    assert not np.array_equal(other.theta, reference.theta)
    # Joint LHS over (θ, x0): each coordinate stratified.
    for col, (lo, hi) in ((reference.theta[:, 0], BOX["theta"]), (reference.x0[:, 0], (-2.0, 2.0))):
        np.testing.assert_array_equal(np.sort(np.floor((col - lo) / (hi - lo) * 1000)), np.arange(1000))


@pytest.mark.parametrize("threads,shard_size", [(1, None), (2, None), (1, 1), (2, 64), (2, 77), (1, 999), (2, 5000)])
def test_threads_and_shards_are_bitwise_identical(sim, reference, threads, shard_size):
    res = montecarlo(
        sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11, threads=threads, shard_size=shard_size
    )
    _same(reference, res)


def test_local_blocks_bound_the_transient_and_change_no_bit(sim, reference, monkeypatch):
    """A local shard runs as engine sweeps of at most DEFAULT_SHARD samples (the engine returns
    every metric column before the selected ones are copied out): with blocks of 64, an
    unsharded study gives the reference's bits, every sweep sees ≤ 64 samples, and a Ctrl-C in a later block keeps the blocks before it."""
    import importlib

    mc = importlib.import_module("robustiol.montecarlo")  # the module, not the function of that name
    monkeypatch.setattr(mc, "DEFAULT_SHARD", 64)
    sizes = []
    real = type(sim).sweep

    def spy(self, theta, *a, **k):
        sizes.append(len(theta))
        return real(self, theta, *a, **k)

    monkeypatch.setattr(type(sim), "sweep", spy)
    res = montecarlo(sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11)
    _same(reference, res)
    assert max(sizes) == 64 and sum(sizes) == 1000 and len(sizes) == 16
    sizes.clear()

    def interrupt(done, n):
        if done > 300:
            raise KeyboardInterrupt

    with pytest.warns(RuntimeWarning, match="interrupted"):
        part = montecarlo(sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11,
                          progress=interrupt)
    finished = part.status != STATUS["cancelled"]
    j = int(finished.sum())
    assert 300 <= j < 1000 and finished[:j].all() and not finished[j:].any()
    assert j >= 64 * (len(sizes) - 1)  # every block before the interrupted one was kept
    for name in reference.metrics:
        np.testing.assert_array_equal(part.metrics[name][:j], reference.metrics[name][:j])


def test_thread_pool_executor_is_bitwise_identical(sim, reference):
    with ThreadPoolExecutor(max_workers=3) as ex:
        res = montecarlo(
            sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11, executor=ex, shard_size=100, threads=1
        )
    _same(reference, res)


def test_process_pool_executor_is_bitwise_identical(sim, reference):
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as ex:
        res = montecarlo(sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11, executor=ex, shard_size=300)
    _same(reference, res)


@pytest.mark.parametrize("processes", [False, True], ids=["threads", "processes"])
def test_dask_local_cluster_is_bitwise_identical(sim, reference, processes):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2 if not processes else 1, threads_per_worker=1, processes=processes, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        res = montecarlo(
            sim, 1000, box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11,
            executor=client.get_executor(), shard_size=128,
        )
    _same(reference, res)


def test_scaled_box_about_the_nominal(sim):
    """θ_o = 0.5 in [−1, 1]: scale 0.5 samples [−0.25, 0.75], recorded as the study's box."""
    res = montecarlo(sim, 8, box=BOX, theta="grid", x0=X0, t_final=T, scale=0.5)
    np.testing.assert_array_equal(np.unique(res.theta[:, 0])[[0, -1]], [-0.25, 0.75])
    assert res.settings["box"] == {"theta": [-0.25, 0.75]}
    with pytest.raises(InvalidInput, match="≥ 0"):
        montecarlo(sim, 8, box=BOX, x0=X0, t_final=T, scale=-1.0)


def test_user_arrays_and_per_sample_x0(sim, reference):
    res = montecarlo(sim, theta=reference.theta, box=BOX, x0=reference.x0, t_final=T)
    assert res.identical(reference)
    assert res.settings["theta"].startswith("array:") and res.settings["x0"].startswith("array:")
    as_map = montecarlo(sim, theta={"theta": reference.theta[:, 0]}, x0=reference.x0, t_final=T)
    assert as_map.identical(reference)


# --- progress and interruption ----------------------------------------------------------


def test_progress_callback_counts_to_n(sim):
    seen = []
    montecarlo(sim, 500, box=BOX, x0=X0, t_final=T, shard_size=100, progress=lambda d, n: seen.append((d, n)))
    assert seen[-1] == (500, 500)
    assert all(n == 500 for _, n in seen) and [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_progress_bar_with_tqdm(sim, capsys):
    montecarlo(sim, 300, box=BOX, x0=X0, t_final=T, progress=True)
    assert "300/300" in capsys.readouterr().err


def test_ctrl_c_keeps_finished_shards_and_resume_completes(sim, tmp_path):
    ck = tmp_path / "ck"
    kw = dict(box=BOX, x0=X0, t_final=T, shard_size=100, checkpoint=ck, seed=4)

    def interrupt(done, n):
        # The first count past 200 comes from shard 2: while it runs (shards 0, 1 on disk) or
        # once it is written (0, 1, 2 on disk).
        if done > 200:
            raise KeyboardInterrupt

    with pytest.warns(RuntimeWarning, match="interrupted"):
        part = montecarlo(sim, 1000, progress=interrupt, **kw)
    assert not part.complete and "INCOMPLETE" in repr(part)
    finished = part.status != STATUS["cancelled"]
    on_disk = sorted(p.name for p in ck.glob("shard-*.parquet"))
    j = len(on_disk)
    assert j in (2, 3) and on_disk == [f"shard-{i:06d}.parquet" for i in range(j)]
    assert finished[: 100 * j].all() and not finished[100 * (j + 1) :].any()
    assert np.isnan(part.metrics["ise"][~finished]).all()
    full = montecarlo(sim, 1000, **kw)
    assert full.complete and full.identical(montecarlo(sim, 1000, box=BOX, x0=X0, t_final=T, seed=4))


# --- checkpoints --------------------------------------------------------------------------


def test_checkpoint_resume_skips_finished_shards(sim, tmp_path):
    ck = tmp_path / "ck"
    kw = dict(box=BOX, x0=X0, t_final=T, shard_size=128, checkpoint=ck, seed=5)
    first = montecarlo(sim, 600, **kw)
    files = sorted(ck.glob("shard-*.parquet"))
    assert len(files) == 5 and (ck / "manifest.json").exists()
    # The manifest's hashes (taken from the bytes as they were written) are the files' own.
    recorded = json.loads((ck / "manifest.json").read_text())["shards"]
    assert recorded == {str(i): hashlib.sha256(f.read_bytes()).hexdigest() for i, f in enumerate(files)}
    # Remove two shards: only those are recomputed; the others are read back, bit for bit.
    mtimes = {f.name: f.stat().st_mtime_ns for f in files}
    files[1].unlink()
    files[4].unlink()
    seen = []
    again = montecarlo(sim, 600, progress=lambda d, n: seen.append(d), **kw)
    assert again.identical(first)
    assert seen[0] >= 3 * 128  # the progress starts at what was on disk
    for f in sorted(ck.glob("shard-*.parquet")):
        if f.name not in (files[1].name, files[4].name):
            assert f.stat().st_mtime_ns == mtimes[f.name]
    loaded = MonteCarloResult.from_parquet(ck)
    assert loaded.identical(first) and loaded.fingerprint == first.fingerprint and loaded.complete


def test_checkpoint_mismatch_is_refused_naming_the_settings(sim, tmp_path):
    ck = tmp_path / "ck"
    montecarlo(sim, 300, box=BOX, x0=X0, t_final=T, shard_size=100, checkpoint=ck, seed=5)
    with pytest.raises(InvalidInput, match=r"different study.*n: 300 in the checkpoint, 400 now.*seed: 5 in the checkpoint, 6 now"):
        montecarlo(sim, 400, box=BOX, x0=X0, t_final=T, shard_size=100, checkpoint=ck, seed=6)
    with pytest.raises(InvalidInput, match=r"shard_size: 100 in the checkpoint, 50 now"):
        montecarlo(sim, 300, box=BOX, x0=X0, t_final=T, shard_size=50, checkpoint=ck, seed=5)
    with pytest.raises(InvalidInput, match=r"rtol: 1e-06 in the checkpoint, 1e-08 now"):
        montecarlo(sim, 300, box=BOX, x0=X0, t_final=T, shard_size=100, checkpoint=ck, seed=5, rtol=1e-8)
    with pytest.raises(InvalidInput, match=r"Differing settings: model \(the simulator's fingerprint"):
        montecarlo(lin.simulator(3.0), 300, box=BOX, x0=X0, t_final=T, shard_size=100, checkpoint=ck, seed=5)
    with pytest.raises(InvalidInput, match=r"box: "):
        montecarlo(sim, 300, box={"theta": (-1.0, 0.9)}, x0=X0, t_final=T, shard_size=100, checkpoint=ck, seed=5)
    # A non-empty directory that is not a checkpoint is not written into.
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(InvalidInput, match="not empty"):
        montecarlo(sim, 300, box=BOX, x0=X0, t_final=T, checkpoint=other)


KILLED_RUN = """
import sys, time
sys.path.insert(0, {tests!r})
import mc_models as lin
from robustiol import montecarlo

def slow(done, n):
    # Stall once two shards are on disk, so the parent kills us mid-study.
    if done > 2 * 250:
        time.sleep(60)

montecarlo(lin.simulator(2.0), 2000, box={{"theta": (-1.0, 1.0)}}, x0=[1.5], t_final=3.0, shard_size=250,
           checkpoint={ck!r}, seed=9, threads=1, progress=slow)
"""


def test_checkpoint_survives_kill_9(sim, tmp_path):
    ck = tmp_path / "ck"
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(KILLED_RUN.format(tests=str(TESTS), ck=str(ck))))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(list(ck.glob("shard-*.parquet"))) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the child wrote no shards"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    on_disk = len(list(ck.glob("shard-*.parquet")))
    assert 2 <= on_disk < 8
    partial = MonteCarloResult.from_parquet(ck)
    assert not partial.complete
    resumed = montecarlo(sim, 2000, box=BOX, x0=[1.5], t_final=3.0, shard_size=250, checkpoint=ck, seed=9)
    uninterrupted = montecarlo(sim, 2000, box=BOX, x0=[1.5], t_final=3.0, seed=9)
    assert resumed.identical(uninterrupted)
    assert not list(ck.glob(".*tmp-*"))


# --- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(n=0), "n must be a positive integer, got 0"),
        (dict(n=-5), "n must be a positive integer, got -5"),
        (dict(box={"theta": (1.0, -1.0)}), r"box has low > high \(theta: low 1.0 > high -1.0\)"),
        (dict(theta="halton"), r"unknown sampler 'halton'"),
        (dict(metrics=["ise", "overshot"]), r"unknown metrics \['overshot'\]"),
        (dict(box=None), "box is required to sample"),
        (dict(box={"A2": (0, 1)}), r"unknown \['A2'\]"),
        (dict(x0=None), "x0 is required"),
        (dict(x0_box={"x": (0, 1)}), "not both"),
        (dict(x0=[1.0, 2.0]), r"x0 must have shape \(1,\) or \(10, 1\)"),
        (dict(x0_box={"x": (1, 0)}, x0=None), r"x0_box has low > high"),
        (dict(t_final=-1.0), "t_final must be finite and > 0"),
        (dict(seed=-1), "seed must be a non-negative integer"),
        (dict(shard_size=0), "shard_size must be a positive integer"),
        (dict(threads=0), "threads must be a positive integer"),
        (dict(theta=[[5.0]], n=None), r"theta sample 0 = \[5.0\] lies outside"),
        (dict(theta=[[0.1], [0.2]], n=3), "n = 3 but theta holds 2 samples"),
        (dict(parameter_names=["a", "b"]), "parameter_names must name the 1 parameters"),
    ],
)
def test_bad_input(sim, kwargs, match):
    args = dict(n=10, box=BOX, x0=X0, t_final=T)
    args.update(kwargs)
    n = args.pop("n")
    with pytest.raises(InvalidInput, match=match):
        montecarlo(sim, n, **args)


def test_not_a_simulator():
    with pytest.raises(InvalidInput, match="must be a robustiol.Simulator"):
        montecarlo(object(), 10, box=BOX, x0=X0, t_final=T)


def test_public_names():
    assert robustiol.montecarlo is montecarlo
    assert robustiol.MonteCarloResult is MonteCarloResult


def test_shards_accept_unaligned_arrays(sim, reference):
    """Dask hands workers arrays in unaligned frames; the shard runner copies them aligned."""
    from robustiol.montecarlo import run_shard
    import pickle

    def unaligned(a):
        raw = np.zeros(a.nbytes + 1, np.uint8)
        raw[1:] = np.frombuffer(a.tobytes(), np.uint8)
        out = np.frombuffer(raw.data[1:], dtype=np.float64).reshape(a.shape)
        assert not out.flags.aligned
        return out

    th, x0 = unaligned(reference.theta[:100]), unaligned(reference.x0[:100])
    st, ms = run_shard("k", pickle.dumps(sim), th, x0, T, robustiol.SolverOptions(rtol=1e-6, atol=1e-9), ["ise"], 1)
    np.testing.assert_array_equal(st, reference.status[:100])
    np.testing.assert_array_equal(ms["ise"], reference.metrics["ise"][:100])


SIGINT_RUN = """
import signal as _signal
_signal.signal(_signal.SIGINT, _signal.default_int_handler)  # even if the runner ignores SIGINT
import sys, time, os
from robustiol import montecarlo
from robustiol.examples import cstr

def started(done, n):
    if done and not os.environ.get("STARTED"):
        os.environ["STARTED"] = "1"
        print("started", flush=True)

res = montecarlo(cstr.simulator(), 1_000_000, box={"A2": cstr.A2_RANGE}, x0=cstr.X0_FIG3, t_final=10.0,
                 metrics=["ise"], progress=started)
print("returned", time.monotonic(), res.complete, int(res.ok.sum()), res.status_counts().get("cancelled", 0), flush=True)
"""


def test_a_real_ctrl_c_returns_promptly_with_the_finished_samples(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SIGINT_RUN)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "started"
        time.sleep(0.3)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    word, at, complete, n_ok, n_cancelled = out.split()
    assert word == "returned" and complete == "False"
    assert float(at) - sent < 5.0  # prompt (measured ≈ 0.25 s; the whole study takes ≥ 8 s)
    assert int(n_ok) > 0 and int(n_cancelled) > 0 and int(n_ok) + int(n_cancelled) == 1_000_000
    assert "interrupted" in err


def test_seed_none_draws_a_fresh_seed_that_reproduces(sim):
    a = montecarlo(sim, 20, box=BOX, x0=X0, t_final=T, seed=None)
    assert isinstance(a.settings["seed"], int) and a.settings["seed"] >= 0
    b = montecarlo(sim, 20, box=BOX, x0=X0, t_final=T, seed=a.settings["seed"])
    _same(a, b)


def test_checkpoint_written_through_an_executor_resumes_locally(sim, reference, tmp_path):
    ck = tmp_path / "ck"
    kw = dict(box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11, shard_size=150, checkpoint=ck)
    with ThreadPoolExecutor(max_workers=2) as ex:
        first = montecarlo(sim, 1000, executor=ex, threads=1, **kw)
    _same(reference, first)
    (ck / "shard-000003.parquet").unlink()
    again = montecarlo(sim, 1000, **kw)  # local this time; the other six shards are read back
    _same(reference, again)


def test_executor_with_many_small_shards_and_ctrl_c(sim, reference):
    kw = dict(box=BOX, x0_box={"x": (-2.0, 2.0)}, theta="lhs", t_final=T, seed=11, shard_size=7, threads=1)
    with ThreadPoolExecutor(max_workers=2) as ex:  # 143 shards through a window of 8
        _same(reference, montecarlo(sim, 1000, executor=ex, **kw))

        def interrupt(done, n):
            if done >= 300:
                raise KeyboardInterrupt

        with pytest.warns(RuntimeWarning, match="interrupted"):
            part = montecarlo(sim, 1000, executor=ex, progress=interrupt, **kw)
    assert not part.complete
    finished = part.status != STATUS["cancelled"]
    assert 300 <= finished.sum() < 1000
    # Whatever finished is exactly the uninterrupted result.
    for name in part.metrics:
        np.testing.assert_array_equal(part.metrics[name][finished], reference.metrics[name][finished])
