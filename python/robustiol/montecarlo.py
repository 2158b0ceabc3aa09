"""Monte Carlo robustness studies: many closed-loop trajectories over θ ∈ Θ and x0, scored.

:func:`montecarlo` plans a study (:func:`robustiol.study.plan`: θ sampled over a parameter box,
optionally x0 over a box of initial states), runs the samples through
:meth:`robustiol.engine.Simulator.sweep` in *shards* (contiguous sample ranges), and returns a
:class:`~robustiol.results.MonteCarloResult`; :func:`compare` runs several designs on the same
samples.

Guarantees, inherited from the engine (``rust/core/src/sweep.rs``): a trajectory's bits do not
depend on its thread, lane, or on how the samples are split, so the result is bitwise the same
for any ``threads``, any ``shard_size``, and any ``executor`` (a thread or process pool, or a Dask
cluster through ``distributed.Client(...).get_executor()``); and a study stopped at any moment
(Ctrl-C, ``kill -9``) and run again with ``checkpoint=`` resumes from the shards on disk
(:class:`robustiol.store.Checkpoint`) to the same numbers as an uninterrupted run.

Every metric is a simulated **estimate** at the samples drawn; a status says how a
trajectory's integration ended.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import unicodedata
import threading
import warnings
from collections import OrderedDict
from concurrent.futures import Executor, FIRST_COMPLETED, wait
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from . import checks
from .engine import CANCELLED, METRICS, SCALAR_METRICS, Control, Simulator, SolverOptions
from .errors import Interrupted, InvalidInput
from .plots import compare_ecdf
from .progress import Progress
from .results import MonteCarloResult
from .specification import Specification
from .store import Checkpoint, require
from .study import DEFAULT_SHARD, Study, model_fingerprint, plan

__all__ = [
    "montecarlo", "compare", "Comparison", "METRICS", "model_fingerprint", "Study", "run", "run_shard",
    "memory_available", "memory_need", "check_memory", "design_names",
]


# --- running shards ----------------------------------------------------------------------

_SIM_CACHE: "OrderedDict[str, Simulator]" = OrderedDict()
_SIM_CACHE_LOCK = threading.Lock()


def _worker_sim(key: str, payload: bytes) -> Simulator:
    with _SIM_CACHE_LOCK:
        sim = _SIM_CACHE.get(key)
        if sim is not None:
            _SIM_CACHE.move_to_end(key)
            return sim
    sim = pickle.loads(payload)
    with _SIM_CACHE_LOCK:
        _SIM_CACHE[key] = sim
        while len(_SIM_CACHE) > 8:
            _SIM_CACHE.popitem(last=False)
    return sim


def run_shard(
    key: str,
    payload: bytes,
    theta: np.ndarray,
    x0: np.ndarray,
    t_final: float,
    solver: SolverOptions,
    metric_names: Sequence[str],
    threads: int | None,
    first_sample: int = 0,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One shard on a worker: the pickled simulator (cached per process by ``key``), one
    :meth:`Simulator.sweep` call of the study's samples ``first_sample …`` (their index keys
    their noise); returns (status, selected metrics)."""
    sim = _worker_sim(key, payload)
    # Arrays that arrive over a wire (Dask frames) may be unaligned, which the engine's
    # binding reads as empty: hand it aligned C-contiguous copies where needed.
    theta = np.require(theta, dtype=np.float64, requirements=["C", "A"])
    x0 = np.require(x0, dtype=np.float64, requirements=["C", "A"])
    if threads is None:
        # A pool of its own per call (not rayon's global pool, which does not survive fork()).
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    res = sim.sweep(theta, x0, t_final, threads=threads, solver=solver, allow_outside_box=True,
                    first_sample=first_sample)
    return res.status, {k: res.metrics[k] for k in metric_names}


def montecarlo(
    sim: Any,
    n: int | None = None,
    *,
    box: Any = None,
    theta: Any = "uniform",
    x0: Any = None,
    x0_box: Any = None,
    t_final: float,
    metrics: Sequence[str] | str | None = None,
    rtol: Any = None,
    atol: Any = None,
    seed: int | None = 0,
    threads: int | None = None,
    progress: bool | Callable[[int, int], Any] | None = None,
    executor: Executor | None = None,
    shard_size: int | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    parameter_names: Sequence[str] | None = None,
    method: str | None = None,
    dt: float | None = None,
    max_steps: int | None = None,
    solver: SolverOptions | None = None,
    spec: Specification | None = None,
    scale: float | None = None,
) -> MonteCarloResult:
    """A Monte Carlo robustness study of a closed loop over θ ∈ Θ (and x0).

    Parameters
    ----------
    sim : Simulator or ClosedLoop
        The closed loop (plant, nominal inner loop, outer gain); the box defaults to its
        parameter space's (for a ClosedLoop, the model's ``Uncertain`` bounds).
    n : int, optional
        Samples (points per coordinate for ``theta="grid"``; omitted for ``"vertices"`` or
        user arrays).
    box : mapping name → (low, high), or (p, 2) array_like
        The parameter box Θ, physical units (e.g. ``{"A2": (1.8e5, 2.2e6)}``). Required for a
        sampler when the simulator's parameter space has none; with user ``theta`` it is
        checked and recorded.
    theta : {"uniform", "lhs", "sobol", "grid", "vertices"}, (N, p) array_like, or mapping
        How θ is sampled (:mod:`robustiol.sampling`), or the values themselves: an array, or a
        mapping parameter (Symbol or name) → (N,) array, parameters left out nominal.
    x0 : (n,) or (N, n) array_like, optional
        One initial state for all samples, or one per sample.
    x0_box : mapping state → (low, high), or (n, 2) array_like, optional
        Initial states sampled over this box instead (jointly with θ, same sampler; equal
        bounds fix a state).
    t_final : float
        Horizon, in the model's time unit.
    metrics : sequence of str, optional
        Engine metrics to keep (:data:`METRICS`); integrals not selected (``ise``, ``iae``,
        ``effort``) are not carried by the engine and cost nothing. Default: all the simulator
        carries.
    rtol, atol : float or (n,) array_like, optional
        Tolerances (:class:`robustiol.SolverOptions` has the defaults).
    seed : int or None
        Seed of the random samplers (None draws a fresh seed, recorded in the settings).
    threads : int, optional
        Engine threads per shard (default all cores). Results do not depend on it.
    progress : bool or callable(done, total), optional
        A tqdm bar (default: only when stderr is an interactive terminal), or a callback.
    executor : concurrent.futures.Executor, optional
        Runs the shards (thread or process pool; Dask: ``Client(...).get_executor()``); each
        shard ships the pickled simulator and its arrays.
    shard_size : int, optional
        Samples per shard (default: one shard when running locally without a checkpoint,
        else 65536). Results do not depend on it.
    checkpoint : path, optional
        A directory; finished shards are written there and skipped on a rerun with the same
        arguments. A checkpoint of a different study is refused.
    parameter_names : sequence of str, optional
        Names for θ's columns (default: the tape's parameter names).
    method, dt, max_steps : optional
        Passed to :meth:`Simulator.sweep` (defaults: :class:`robustiol.SolverOptions`).
    solver : SolverOptions, optional
        Integrator settings to start from; the arguments above that are given override it.
    spec : Specification, optional
        What a sample must do to pass (default: :class:`robustiol.Specification`: the
        integration ends ok and every output settles into its band by ``t_final``). Its
        settling band, when it sets one, is applied to the simulator; the metrics it reads are
        kept.
    scale : float, optional
        Sample the box scaled by this factor about the nominal θ_o
        (:func:`robustiol.sampling.scaled_box`; 2 doubles the uncertainty).

    Returns
    -------
    MonteCarloResult
        ``passed`` and ``fraction_passed()`` judge the samples by ``spec``; ``complete`` is
        False when interrupted (Ctrl-C): the finished samples are kept, the rest are
        ``cancelled``.
    """
    study = plan(
        sim, n, box=box, theta=theta, x0=x0, x0_box=x0_box, t_final=t_final, metrics=metrics,
        rtol=rtol, atol=atol, seed=seed, shard_size=shard_size, parameter_names=parameter_names,
        method=method, dt=dt, max_steps=max_steps, solver=solver, spec=spec,
        sharded=checkpoint is not None or executor is not None, scale=scale,
    )
    checks.threads(threads)
    return run(study, threads=threads, progress=progress, executor=executor, checkpoint=checkpoint)


def _empty_outputs(study: Study) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    status = np.full(study.N, CANCELLED, dtype=np.uint8)
    metrics = {
        k: np.full((study.N,) if (w == 1 and k in SCALAR_METRICS) else (study.N, w), np.nan)
        for k, w in study.widths.items()
    }
    return status, metrics


def run(
    study: Study,
    *,
    threads: int | None = None,
    progress: Any = None,
    executor: Executor | None = None,
    checkpoint: Any = None,
) -> MonteCarloResult:
    """Runs a planned :class:`Study` (the body of :func:`montecarlo`).

    Raises
    ------
    MemoryError
        Up front, when the result arrays do not fit in the memory this process can still have
        (:func:`memory_available`).
    robustiol.errors.CheckpointBusy
        When another study holds ``checkpoint``'s lock.
    """
    check_memory(study)
    ckpt = None if checkpoint is None else Checkpoint(os.fspath(checkpoint), study)
    try:
        with _one_interrupt() as guard:
            return _run(study, threads, progress, executor, ckpt, guard)
    finally:
        if ckpt is not None:
            ckpt.close()


def _run(study: Study, threads: Any, progress: Any, executor: Executor | None, ckpt: Checkpoint | None,
         guard: "_one_interrupt") -> MonteCarloResult:
    status, metrics = _empty_outputs(study)
    done_shards: set[int] = set()
    if ckpt is not None:
        for k, (st, ms) in ckpt.load().items():
            a, b = study.shard_range(k)
            status[a:b] = st
            for name in metrics:
                metrics[name][a:b] = ms[name]
            done_shards.add(k)
    pending = [k for k in range(study.n_shards) if k not in done_shards]
    initial = sum(study.shard_range(k)[1] - study.shard_range(k)[0] for k in done_shards)
    bar = Progress(progress, study.N, initial, unit="sample")
    complete = True

    def store(a: int, b: int, st: np.ndarray, ms: Mapping[str, np.ndarray]) -> None:
        # A Ctrl-C waits until the block is in (then interrupts): a block is stored whole.
        with guard.deferred():
            for name in metrics:
                metrics[name][a:b] = ms[name]
            status[a:b] = st

    try:
        if executor is None:
            complete = _run_local(study, pending, threads, bar, initial, store, ckpt, status, metrics, guard)
        else:
            complete = _run_executor(study, pending, threads, bar, initial, store, ckpt, executor)
    finally:
        bar.close()
    if not complete:  # rows a Ctrl-C caught half-copied read as what their status says
        cancelled = status == CANCELLED
        for a in metrics.values():
            a[cancelled] = np.nan
    return MonteCarloResult(
        theta=study.theta,
        x0=study.x0,
        status=status,
        metrics=metrics,
        parameter_names=tuple(study.settings["parameters"]),
        state_names=tuple(study.settings["states"]),
        settings=study.settings,
        fingerprint=study.fingerprint,
        complete=complete,
        simulator=study.sim,
        specification=study.specification,
    )


class _one_interrupt:
    """While a study runs on the main thread: the first Ctrl-C interrupts it (as Python's own
    handler does), later ones are ignored until it has returned, so a second Ctrl-C while an
    interrupted study keeps its finished samples (and writes its checkpoint) cannot lose them."""

    def __enter__(self) -> "_one_interrupt":
        self.installed = False
        self.old: Any = None
        self.count = 0
        self.holding = False
        self.control: Any = None
        self.pending: tuple[int, Any] | None = None
        if threading.current_thread() is threading.main_thread():
            try:
                self.old = signal.getsignal(signal.SIGINT)  # None: a handler not set from Python
                if self.old is not signal.SIG_IGN:  # a caller who ignores Ctrl-C keeps ignoring it
                    signal.signal(signal.SIGINT, self._handler)
                    self.installed = True
            except (ValueError, OSError):  # pragma: no cover - no signals here
                pass
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.count == 1:
            if self.holding:
                # Inside a block that must not be cut in two: the engine's sweep stops (its
                # finished samples come back through the normal return), the interrupt follows.
                self.pending = (signum, frame)
                if self.control is not None:
                    self.control.cancel()
                return
            self._interrupt(signum, frame)

    def _interrupt(self, signum: int, frame: Any) -> None:
        if callable(self.old) and self.old is not signal.default_int_handler:
            self.old(signum, frame)
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self, control: Any = None) -> Iterator[None]:
        """A block a Ctrl-C does not cut in two: one that arrives inside cancels ``control`` (a
        running sweep) and interrupts at the block's end. Re-entrant."""
        outer = (self.holding, self.control)
        self.holding = True
        if control is not None:
            self.control = control
        try:
            yield
        finally:
            self.holding, self.control = outer
        if not self.holding and self.pending is not None:
            pending, self.pending = self.pending, None
            self._interrupt(*pending)

    def __exit__(self, *exc: Any) -> None:
        if self.installed:
            signal.signal(signal.SIGINT, self.old if self.old is not None else signal.SIG_DFL)


def memory_available() -> int | None:
    """Bytes this process can still allocate, as far as the machine says: the smaller of the
    kernel's ``MemAvailable`` (``/proc/meminfo``) and what the address-space limit
    (``RLIMIT_AS``) leaves beyond the current size; None where neither is known."""
    limits = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            size = 0
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("VmSize:"):
                        size = int(line.split()[1]) * 1024
            limits.append(max(0, soft - size))
    except (ImportError, OSError, ValueError, IndexError):
        pass
    return min(limits) if limits else None


def memory_need(study: Study) -> int:
    """Bytes a local run of ``study`` allocates beyond its samples: the result (a status byte
    and the selected metric columns per sample) and the engine's transient block (every metric
    column of at most :data:`DEFAULT_SHARD` samples, twice while it is copied out)."""
    width = sum(study.widths.values())
    full = sum(w for _, w in study.sim.engine.metric_columns)
    block = min(study.N, study.shard_size, DEFAULT_SHARD)
    return study.N * (1 + 8 * width) + 2 * block * (1 + 8 * full)


def check_memory(study: Study) -> None:
    """MemoryError, before anything runs, when :func:`memory_need` exceeds :func:`memory_available`."""
    need, avail = memory_need(study), memory_available()
    if avail is not None and need > avail:
        per = 1 + 8 * sum(study.widths.values())
        raise MemoryError(
            f"this study's results need about {need / 2**30:.2f} GiB ({study.N} samples × {per} B) but this process "
            f"can allocate about {avail / 2**30:.2f} GiB: keep fewer metrics (metrics=[...]: each column costs "
            "8 B per sample), or split the samples into several studies (theta= arrays, each with its own "
            "checkpoint=) and reduce each result before the next"
        )


def _run_local(study: Study, pending: list[int], threads: Any, bar: Progress, done: int, store: Any, ckpt: Any,
               status: np.ndarray, metrics: Mapping[str, np.ndarray], guard: "_one_interrupt") -> bool:
    # The engine's binding watches each sweep (Ctrl-C, progress) and hands back the finished
    # samples of an interrupted one (robustiol.errors.Interrupted). A shard runs as sweeps of
    # at most DEFAULT_SHARD samples: the engine returns every metric column of its samples
    # (28 floats per CSTR sample) before the selected ones are copied out, so the transient
    # stays O(DEFAULT_SHARD), not O(N), in an unsharded study. A sample's bits do not depend
    # on how the samples are split (tested), so neither do the results. A Ctrl-C anywhere in
    # here keeps what is stored (the block in flight, too) and ends the study. A finished
    # shard is written to the checkpoint on a thread of its own while the next one computes;
    # the study returns only when every finished shard is on disk.
    writes = None if ckpt is None else _BackgroundWrites(ckpt)
    try:
        for k in pending:
            a, b = study.shard_range(k)
            th, x0 = study.shard_args(k)
            for s in range(0, b - a, DEFAULT_SHARD):
                e = min(b - a, s + DEFAULT_SHARD)
                ctl = Control()
                # A Ctrl-C cancels the sweep through ctl (the handler of _one_interrupt), so the
                # block's samples come back by the normal return and are stored whole before
                # the interrupt is raised: none is lost in the hand-over.
                with guard.deferred(ctl):
                    try:
                        res = study.sim.sweep(
                            th[s:e], x0 if study.x0_shared else x0[s:e], study.t_final, threads=threads,
                            solver=study.solver, progress=lambda d, base=done: bar.update(base + d),
                            allow_outside_box=True, control=ctl, first_sample=a + s,
                        )
                    except Interrupted as exc:  # a KeyboardInterrupt from the progress callback
                        store(a + s, a + e, exc.result.status, exc.result.metrics)  # the finished samples
                        raise
                    store(a + s, a + e, res.status, res.metrics)
                del res
                done += e - s
                bar.update(done)
            if writes is not None:
                writes.submit(k, status[a:b], {name: metrics[name][a:b] for name in metrics})
        if writes is not None:
            writes.wait()
    except KeyboardInterrupt:
        if writes is not None:
            writes.wait()
        _warn_interrupted()
        return False
    except BaseException:
        if writes is not None:
            writes.wait(raise_error=False)  # the error in hand is the one to report
        raise
    return True


class _BackgroundWrites:
    """Checkpoint shards stored on a thread of their own, one at a time and in order, while the
    engine computes the next shard: encoding, hashing and fsync no longer leave the cores idle
    between shards (a write of 65,536 CSTR samples takes about 0.2 s). The shard's arrays are
    views of the study's result, which no later shard touches."""

    def __init__(self, ckpt: Checkpoint):
        self._ckpt = ckpt
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def submit(self, k: int, status: np.ndarray, metrics: Mapping[str, np.ndarray]) -> None:
        """Starts writing shard ``k`` once the previous write is done (raising its error)."""
        self.wait()

        def write() -> None:
            try:
                self._ckpt.write(k, status, metrics)
            except BaseException as exc:  # reported by wait(), on the study's thread
                self._error = exc

        self._thread = threading.Thread(target=write, name=f"robustiol-checkpoint-shard-{k}")
        self._thread.start()

    def wait(self, raise_error: bool = True) -> None:
        """Returns when the write in flight is on disk; raises the error it met (an OSError
        naming the shard, as :meth:`Checkpoint.write` does), unless ``raise_error`` is false."""
        if self._thread is not None:
            self._thread.join()  # (a Ctrl-C here leaves the thread to be waited for again)
            self._thread = None
        err, self._error = self._error, None
        if err is not None and raise_error:
            raise err


def _run_executor(
    study: Study, pending: list[int], threads: Any, bar: Progress, done: int, store: Any, ckpt: Any, executor: Executor
) -> bool:
    payload = pickle.dumps(study.sim, protocol=pickle.HIGHEST_PROTOCOL)
    key = study.settings["model"]
    # A bounded window of shards in flight: memory stays O(window) however many shards there
    # are, and Ctrl-C has little to cancel.
    window = 4 * (getattr(executor, "_max_workers", 0) or 16)
    todo = list(reversed(pending))
    futures: dict[Any, int] = {}
    try:
        while todo or futures:
            while todo and len(futures) < window:
                k = todo.pop()
                th, x0 = study.shard_args(k)
                f = executor.submit(run_shard, key, payload, th, x0, study.t_final, study.solver, study.metric_names, threads,
                                    study.shard_range(k)[0])
                futures[f] = k
            finished, _ = wait(list(futures), timeout=0.1, return_when=FIRST_COMPLETED)
            for f in finished:
                k = futures.pop(f)
                st, ms = f.result()
                a, b = study.shard_range(k)
                store(a, b, st, ms)
                if ckpt is not None:
                    ckpt.write(k, st, ms)
                done += b - a
            bar.update(done)
    except BaseException as exc:
        # Nothing of this study keeps running once it has returned: a raising progress
        # callback, a failed shard or Ctrl-C cancels every shard not started.
        for f in futures:
            f.cancel()
        if isinstance(exc, KeyboardInterrupt):
            _warn_interrupted()
            return False
        raise
    return True


def _warn_interrupted() -> None:
    warnings.warn(
        "Monte Carlo study interrupted: the finished samples are kept (result.complete is False; "
        "unfinished samples are 'cancelled'); rerun with the same checkpoint= to resume",
        RuntimeWarning,
        stacklevel=6,
    )


# --- several designs on the same samples -----------------------------------------------------


class Comparison:
    """Several designs' studies on the same samples (what :func:`compare` returns).

    Attributes
    ----------
    results : dict name → MonteCarloResult
        One study per design, in the order given; θ and x0 are bitwise the same in all.
    """

    def __init__(self, results: dict[str, MonteCarloResult]):
        self.results = results

    def __getitem__(self, name: str) -> MonteCarloResult:
        return self.results[name]

    def table(self, metrics: Sequence[str] | None = None, quantiles: Sequence[float] = (0.5, 0.95, 1.0)) -> Any:
        """A pandas DataFrame, one row per design: the fraction that passes the specification
        and the count that does not, the fraction whose integration ended ok and the count that
        did not, and the quantiles of each metric column over that design's ``ok`` samples
        (columns ``"ise[0] q0.95"``, …; a settling time that never came counts as +∞)."""
        pd = require("pandas", "Comparison.table")
        rows = {}
        for name, res in self.results.items():
            s = res.summary(quantiles=quantiles, k=0)
            row: dict[str, Any] = {
                "fraction_passed": s.fraction_passed,
                "not_passed": res.n - int(res.passed.sum()),
                "fraction_ok": s.fraction_ok,
                "failed": res.n - int(res.ok.sum()),
            }
            for col, qs in s.quantiles.items():
                base = col.split("[")[0]
                if metrics is not None and base not in metrics and col not in metrics:
                    continue
                for q, v in qs.items():
                    row[f"{col} q{q:g}"] = v
            rows[name] = row
        df = pd.DataFrame.from_dict(rows, orient="index")
        df.index.name = "design"
        return df

    def plot(self, metric: str = "ise", **kwargs: Any) -> Any:
        """ECDFs of ``metric`` for every design on one axes (see :func:`robustiol.plots.compare_ecdf`)."""
        return compare_ecdf(self, metric, **kwargs)

    def __repr__(self) -> str:
        parts = ", ".join(f"{k}: {100 * r.fraction_passed():.2f} % pass" for k, r in self.results.items())
        n = next(iter(self.results.values())).n if self.results else 0
        return f"Comparison({n} samples; {parts})"


def compare(designs: Mapping[str, Any], n: int | None = None, **kwargs: Any) -> Comparison:
    """Runs several designs on the same samples of θ (and x0).

    Parameters
    ----------
    designs : mapping name → Simulator (or closed loop with a ``simulator``)
        E.g. ``{"conventional": sim_a, "robust": sim_b}``; all over the same parameters and
        states.
    n, **kwargs
        As :func:`montecarlo` (``box``, ``theta``, ``x0``/``x0_box``, ``t_final``, ``seed``,
        ``metrics``, …). A ``checkpoint`` directory gets one sub-directory per design.

    Returns
    -------
    Comparison
        ``.results`` per design, ``.table()`` side by side (pandas), ``.plot(metric)``.
    """
    if not isinstance(designs, Mapping) or not designs:
        raise InvalidInput("designs must be a non-empty mapping name → simulator")
    names = design_names(designs)
    ckpt = kwargs.pop("checkpoint", None)
    if "seed" in kwargs and kwargs["seed"] is None:  # one fresh seed for all designs
        kwargs["seed"] = int(np.random.SeedSequence().generate_state(1, np.uint64)[0]) % (2**63)
    results: dict[str, MonteCarloResult] = {}
    first: MonteCarloResult | None = None
    for name, design in zip(names, designs.values()):
        sub = None if ckpt is None else os.path.join(os.fspath(ckpt), name)
        res = montecarlo(design, n, checkpoint=sub, **kwargs)
        if first is None:
            first = res
        elif res.parameter_names != first.parameter_names or res.state_names != first.state_names:
            raise InvalidInput(
                f"design {name!r} is over parameters {list(res.parameter_names)} and states "
                f"{list(res.state_names)}; the first design over {list(first.parameter_names)}, "
                f"{list(first.state_names)}"
            )
        # Same settings, same draw: the samples agree bit for bit (checked, not assumed).
        assert np.array_equal(res.theta, first.theta) and np.array_equal(res.x0, first.x0)
        results[name] = res
    return Comparison(results)


def design_names(designs: Mapping[Any, Any]) -> list[str]:
    """The names of ``designs``' keys, validated: each a non-empty ``str`` that is safe as one
    path component (a checkpoint sub-directory: no ``/``, ``\\``, control characters, leading
    dot or surrounding spaces, at most 100 characters), no two equal after Unicode NFC
    normalization and case folding (case-insensitive file systems)."""
    names: list[str] = []
    seen: dict[str, str] = {}
    for key in designs:
        if not isinstance(key, str):
            raise InvalidInput(f"designs: every name must be a str, got {key!r} ({type(key).__name__}); name it, e.g. {str(key)!r}")
        bad = [c for c in key if c in "/\\" or unicodedata.category(c).startswith("C")]
        if not key or key != key.strip() or key.startswith(".") or bad or len(key) > 100:
            raise InvalidInput(
                f"designs: the name {key!r} is not safe as a directory name (no '/', '\\', control characters, "
                "leading '.' or surrounding spaces; 1–100 characters): rename it, e.g. 'robust-eq69'"
            )
        folded = unicodedata.normalize("NFC", key).casefold()
        if folded in seen:
            raise InvalidInput(f"designs: the names {seen[folded]!r} and {key!r} are the same up to case/normalization: rename one")
        seen[folded] = key
        names.append(key)
    return names
