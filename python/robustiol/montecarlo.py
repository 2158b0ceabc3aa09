"""Monte Carlo robustness studies: many closed-loop trajectories over θ ∈ Θ and x0, scored.

:func:`montecarlo` samples θ over a parameter box (and optionally x0 over a box of initial
states), runs the samples through :meth:`robustiol.Simulator.sweep` in *shards* (contiguous
sample ranges), and returns a :class:`~robustiol.results.MonteCarloResult`.

Guarantees, inherited from the engine (``rust/core/src/sweep.rs``): a trajectory's bits do not
depend on its thread, lane, or on how the samples are split, so the result is bitwise the same
for any ``threads``, any ``shard_size``, and any ``executor`` (a thread or process pool, or a Dask
cluster through ``distributed.Client(...).get_executor()``); and a study stopped at any moment
(Ctrl-C, ``kill -9``) and run again with ``checkpoint=`` resumes from the shards on disk to the
same numbers as an uninterrupted run.

Checkpoint layout (a Parquet dataset directory)::

    path/manifest.json            the study's settings and fingerprints (written first)
    path/shard-000000.parquet     samples [0, shard_size)
    path/shard-000001.parquet     samples [shard_size, 2·shard_size)  …

Every file is written to a temporary name, fsynced and renamed, so a file that exists is whole.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import sys
import threading
import time
from collections import OrderedDict
from concurrent.futures import Executor, FIRST_COMPLETED, wait
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import _core
from .closed_loop import QUADRATURES, STATUS_NAMES, ClosedLoop, Simulator
from .errors import InvalidInput
from .results import (
    MonteCarloResult,
    _arrow_table,
    _fsync_dir,
    _read_meta,
    _require,
    _write_parquet_atomic,
)
from .sampling import SAMPLERS, Box, as_box, sample_unit, scaled_box, _map_unit

__all__ = ["montecarlo", "compare", "Comparison", "METRICS", "model_fingerprint", "Study"]

#: Every metric the engine reports (per-output ones have m columns).
METRICS: tuple[str, ...] = tuple(name for name, _ in _core.metric_columns(1))

_CANCELLED = STATUS_NAMES.index("cancelled")
_FORMAT = 1
#: Default shard size when shards are needed (checkpoint, executor) and none is given.
DEFAULT_SHARD = 65_536


# --- fingerprints ------------------------------------------------------------------------


def _hash_array(h: "hashlib._Hash", name: str, a: Any) -> None:
    h.update(name.encode() + b"\0")
    if a is None:
        h.update(b"None\0")
        return
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    h.update(repr(arr.shape).encode() + arr.tobytes())


def model_fingerprint(sim: Simulator) -> str:
    """A SHA-256 of everything in ``sim`` that can change a trajectory: the tape bytes, the
    sizes, the constants, K, the references, θ_o, K_i, limits, settling band and the carried
    quadratures."""
    c = sim.compiled
    args = sim._init_args
    h = hashlib.sha256()
    h.update(b"robustiol-model-1\0")
    h.update(c.tape.code)
    h.update(json.dumps([c.n, c.m, c.p, c.r, list(c.states), list(c.parameters), list(c.constants)]).encode())
    _hash_array(h, "constants", sim.constants)
    _hash_array(h, "K", sim.K)
    _hash_array(h, "z_ref", sim.z_ref)
    _hash_array(h, "y_ref", sim.y_ref)
    _hash_array(h, "u_ref", sim.u_ref)
    _hash_array(h, "theta_nominal", sim.theta_nominal)
    _hash_array(h, "Ki", sim.Ki)
    for key in ("u_min", "u_max", "x_min", "x_max", "settle_rel", "settle_abs"):
        _hash_array(h, key, args.get(key))
    h.update(json.dumps(sorted(args.get("quadratures", QUADRATURES))).encode())
    return h.hexdigest()


def _array_digest(a: np.ndarray) -> str:
    h = hashlib.sha256()
    _hash_array(h, "a", a)
    return h.hexdigest()[:32]


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [float(x) for x in v.reshape(-1)]
    if isinstance(v, (np.floating, float)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def _study_fingerprint(settings: Mapping[str, Any]) -> str:
    # Everything that decides the numbers; the shard size does not (a checkpoint compares it
    # separately, since its files are shards).
    core = {k: v for k, v in settings.items() if k != "shard_size"}
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()


# --- the study plan ----------------------------------------------------------------------


class Study:
    """A planned study: the simulator, the samples, the shards and the settings (internal; also
    what :func:`robustiol.compare` and :func:`robustiol.worst_case` share)."""

    def __init__(
        self,
        sim: Simulator,
        theta: np.ndarray,
        x0: np.ndarray,
        x0_shared: bool,
        t_final: float,
        solver: dict[str, Any],
        metric_names: list[str],
        settings: dict[str, Any],
        shard_size: int,
    ):
        self.sim = sim
        self.theta = theta
        self.x0 = x0
        self.x0_shared = x0_shared
        self.t_final = t_final
        self.solver = solver
        self.metric_names = metric_names
        self.settings = settings
        self.fingerprint = _study_fingerprint(settings)
        self.shard_size = shard_size
        self.N = int(theta.shape[0])
        self.widths = {name: w for name, w in sim.engine.metric_columns if name in metric_names}

    @property
    def n_shards(self) -> int:
        return max(1, math.ceil(self.N / self.shard_size)) if self.N else 0

    def shard_range(self, k: int) -> tuple[int, int]:
        a = k * self.shard_size
        return a, min(self.N, a + self.shard_size)

    def shard_args(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.shard_range(k)
        return self.theta[a:b], (self.x0[0] if self.x0_shared else self.x0[a:b])


def as_simulator(obj: Any) -> tuple[Simulator, dict[str, tuple[float, float]] | None]:
    """The :class:`Simulator` behind ``obj`` (a Simulator, or a closed loop with a
    ``simulator`` attribute) and, when ``obj`` knows its model, the model's parameter box."""
    if isinstance(obj, Simulator):
        return obj, None
    sim = getattr(obj, "simulator", None)
    if not isinstance(sim, Simulator):
        raise InvalidInput(f"sim must be a robustiol.Simulator (or a closed loop that has one), got {type(obj).__name__}")
    box = None
    params = getattr(getattr(getattr(obj, "lin", None), "model", None), "parameters", None)
    if isinstance(params, Mapping) and params:
        try:
            box = {getattr(k, "name", str(k)): (float(u.low), float(u.high)) for k, u in params.items()}
        except AttributeError:
            box = None
    return sim, box


def _pick_metrics(sim: Simulator, metrics: Any) -> tuple[Simulator, list[str]]:
    carried = [q for q in QUADRATURES if q in tuple(sim._init_args.get("quadratures", QUADRATURES))]
    if metrics is None:
        names = [m for m in METRICS if m not in QUADRATURES or m in carried]
        return sim, names
    if isinstance(metrics, str):
        metrics = [metrics]
    names = [str(m) for m in metrics]
    unknown = [m for m in names if m not in METRICS]
    if unknown:
        raise InvalidInput(f"unknown metrics {unknown}; the engine reports {list(METRICS)}")
    if len(set(names)) != len(names):
        raise InvalidInput(f"metrics lists a name twice: {names}")
    names = [m for m in METRICS if m in names]  # canonical order
    need = [q for q in QUADRATURES if q in names]
    if need != carried:
        # Integrals not asked for are not carried (they cost nothing); the step sequence then
        # differs from a simulator carrying them, which the model fingerprint records.
        sim = Simulator(sim.compiled, **{**sim._init_args, "quadratures": tuple(need)})
    return sim, names


def _positive_int(v: Any, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
        raise InvalidInput(f"{name} must be a positive integer, got {v!r}")
    return int(v)


def _draw(how: str, n: int | None, boxes: Sequence[Box], seed: int) -> list[np.ndarray]:
    """One joint design of ``how`` over the free coordinates (low < high) of ``boxes``,
    mapped back to each box (fixed coordinates exactly at their value)."""
    free = [np.flatnonzero(b.high > b.low) for b in boxes]
    u = sample_unit(n, int(sum(f.size for f in free)), how, np.random.SeedSequence(seed))
    parts, col = [], 0
    for b, f in zip(boxes, free):
        ub = np.zeros((u.shape[0], b.d))
        ub[:, f] = u[:, col : col + f.size]
        col += f.size
        parts.append(_map_unit(ub, b))
    return parts


def plan(
    sim: Simulator | ClosedLoop,
    n: Any = None,
    *,
    box: Any = None,
    theta: Any = "uniform",
    x0: Any = None,
    x0_box: Any = None,
    t_final: Any,
    metrics: Any = None,
    rtol: Any = 1e-6,
    atol: Any = 1e-9,
    seed: Any = 0,
    shard_size: Any = None,
    parameter_names: Sequence[str] | None = None,
    method: str = "dopri5",
    dt: float | None = None,
    max_steps: int = 100_000,
    sharded: bool = False,
    scale: float | None = None,
) -> Study:
    """Validates the arguments of :func:`montecarlo` and draws the samples."""
    sim, default_box = as_simulator(sim)
    if box is None:
        box = default_box
    c = sim.compiled
    pnames = tuple(parameter_names) if parameter_names is not None else tuple(c.parameters)
    if len(pnames) != c.p:
        raise InvalidInput(f"parameter_names must name the {c.p} parameters, got {list(pnames)}")
    snames = tuple(c.states)
    try:
        T = float(t_final)
    except (TypeError, ValueError):
        raise InvalidInput(f"t_final must be a number, got {t_final!r}") from None
    if not (np.isfinite(T) and T > 0):
        raise InvalidInput(f"t_final must be finite and > 0, got {t_final!r}")
    sim, metric_names = _pick_metrics(sim, metrics)

    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0]) % (2**63)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInput(f"seed must be a non-negative integer (or None for a fresh one), got {seed!r}")
    seed = int(seed)

    pbox = None if box is None else as_box(box, pnames, what="box")
    if scale is not None:
        if pbox is None:
            raise InvalidInput("scale= needs a box to scale")
        pbox = scaled_box(pbox, sim.theta_nominal, scale)
    xbox = None if x0_box is None else as_box(x0_box, snames, what="x0_box")
    if x0 is not None and xbox is not None:
        raise InvalidInput("give x0 (fixed or per-sample initial states) or x0_box (sampled), not both")
    if x0 is None and xbox is None:
        raise InvalidInput(f"x0 is required: an initial state ({c.n},), one per sample (N, {c.n}), or x0_box")

    settings: dict[str, Any] = {"format": _FORMAT}
    # θ: a sampler over the box, or user values.
    if isinstance(theta, str):
        if theta not in SAMPLERS:
            raise InvalidInput(f"unknown sampler {theta!r}; choose one of {list(SAMPLERS)} or pass an array")
        if pbox is None:
            raise InvalidInput(f"box is required to sample θ with {theta!r}: (low, high) for {list(pnames)}")
        if n is not None:
            n = _positive_int(n, "n")
        # One joint design over the free coordinates of θ and x0 (so LHS and Sobol stratify
        # both); fixed coordinates (low == high) are not dimensions.
        parts = _draw(theta, n, [pbox] + ([xbox] if xbox is not None else []), seed)
        th = parts[0]
        x0_arr = parts[1] if xbox is not None else None
        settings.update(theta=theta, n=None if n is None else int(n))
    else:
        if isinstance(theta, Mapping):
            missing = [p for p in pnames if p not in theta]
            if missing or len(theta) != len(pnames):
                raise InvalidInput(f"theta mapping must give arrays for exactly {list(pnames)}")
            theta = np.column_stack([np.asarray(theta[p], dtype=np.float64).reshape(-1) for p in pnames])
        try:
            th = np.array(theta, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"theta must be a sampler name or numeric (N, {c.p}) values: {exc}") from None
        if th.ndim == 1 and c.p == 1:
            th = th.reshape(-1, 1)
        if th.ndim != 2 or th.shape[1] != c.p or th.shape[0] == 0:
            raise InvalidInput(f"theta must have shape (N, {c.p}) with N ≥ 1, got {th.shape}")
        if not np.isfinite(th).all():
            raise InvalidInput("theta has non-finite values")
        if n is not None and _positive_int(n, "n") != th.shape[0]:
            raise InvalidInput(f"n = {n} but theta holds {th.shape[0]} samples")
        if pbox is not None and not pbox.contains(th).all():
            bad = int(np.flatnonzero(~pbox.contains(th))[0])
            raise InvalidInput(f"theta sample {bad} = {th[bad].tolist()} lies outside {pbox!r}")
        x0_arr = None
        if xbox is not None:
            x0_arr = _draw("uniform", th.shape[0], [xbox], seed)[0]
        settings.update(theta="array:" + _array_digest(th), n=int(th.shape[0]))
    th = np.ascontiguousarray(th)
    N = int(th.shape[0])

    if x0_arr is None:
        try:
            xv = np.array(x0, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"x0 must be numeric: {exc}") from None
        if xv.shape == (c.n,):
            if not np.isfinite(xv).all():
                raise InvalidInput("x0 has non-finite entries")
            x0_full = np.broadcast_to(xv, (N, c.n))
            shared = True
            settings["x0"] = [float(v) for v in xv]
        elif xv.shape == (N, c.n):
            if not np.isfinite(xv).all():
                raise InvalidInput("x0 has non-finite entries")
            x0_full = np.ascontiguousarray(xv)
            shared = False
            settings["x0"] = "array:" + _array_digest(xv)
        else:
            raise InvalidInput(f"x0 must have shape ({c.n},) or ({N}, {c.n}), got {xv.shape}")
    else:
        x0_full = np.ascontiguousarray(x0_arr)
        shared = False
        settings["x0"] = None

    if shard_size is None:
        ss = DEFAULT_SHARD if sharded else max(N, 1)
    else:
        ss = _positive_int(shard_size, "shard_size")
    solver = dict(method=str(method), rtol=rtol, atol=atol, dt=dt, max_steps=int(max_steps))
    settings.update(
        model=model_fingerprint(sim),
        parameters=list(pnames),
        states=list(snames),
        box=None if pbox is None else pbox.to_dict(),
        x0_box=None if xbox is None else xbox.to_dict(),
        seed=seed,
        n_samples=N,
        shard_size=None if shard_size is None and not sharded else ss,
        t_final=T,
        metrics=metric_names,
        method=str(method),
        rtol=_jsonable(np.asarray(rtol, dtype=np.float64)) if np.ndim(rtol) else float(rtol),
        atol=_jsonable(np.asarray(atol, dtype=np.float64)) if np.ndim(atol) else float(atol),
        dt=None if dt is None else float(dt),
        max_steps=int(max_steps),
    )
    return Study(sim, th, x0_full, shared, T, solver, metric_names, settings, ss)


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
    solver: dict[str, Any],
    metric_names: Sequence[str],
    threads: int | None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One shard on a worker: the pickled simulator (cached per process by ``key``), one
    :meth:`Simulator.sweep` call; returns (status, selected metrics)."""
    sim = _worker_sim(key, payload)
    # Arrays that arrive over a wire (Dask frames) may be unaligned, which the engine's
    # binding reads as empty: hand it aligned C-contiguous copies where needed.
    theta = np.require(theta, dtype=np.float64, requirements=["C", "A"])
    x0 = np.require(x0, dtype=np.float64, requirements=["C", "A"])
    if threads is None:
        # A pool of its own per call (not rayon's global pool, which does not survive fork()).
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    res = sim.sweep(theta, x0, t_final, threads=threads, **solver)
    return res.status, {k: res.metrics[k] for k in metric_names}


class _Progress:
    def __init__(self, progress: Any, total: int, initial: int):
        self.total, self.cb, self.bar = total, None, None
        if callable(progress):
            self.cb = progress
        elif progress is None:
            progress = sys.stderr is not None and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
        if progress is True:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                raise ImportError("progress=True needs the package 'tqdm': pip install tqdm") from None
            self.bar = tqdm(total=total, initial=initial, unit="sample", unit_scale=True, smoothing=0.05)
        self.last = initial

    def update(self, done: int) -> None:
        if self.bar is not None and done != self.last:
            self.bar.update(done - self.last)
        if self.cb is not None and done != self.last:
            self.cb(done, self.total)
        self.last = done

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def montecarlo(
    sim: Simulator | ClosedLoop,
    n: int | None = None,
    *,
    box: Any = None,
    theta: Any = "uniform",
    x0: Any = None,
    x0_box: Any = None,
    t_final: float,
    metrics: Sequence[str] | str | None = None,
    rtol: Any = 1e-6,
    atol: Any = 1e-9,
    seed: int | None = 0,
    threads: int | None = None,
    progress: bool | Callable[[int, int], Any] | None = None,
    executor: Executor | None = None,
    shard_size: int | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    parameter_names: Sequence[str] | None = None,
    method: str = "dopri5",
    dt: float | None = None,
    max_steps: int = 100_000,
    scale: float | None = None,
) -> MonteCarloResult:
    """A Monte Carlo robustness study of a closed loop over θ ∈ Θ (and x0).

    Parameters
    ----------
    sim : Simulator or ClosedLoop
        The closed loop (plant, nominal inner loop, outer gain); for a ClosedLoop the box
        defaults to the model's ``Uncertain`` bounds.
    n : int, optional
        Samples (points per coordinate for ``theta="grid"``; omitted for ``"vertices"`` or
        user arrays).
    box : mapping name → (low, high), or (p, 2) array_like
        The parameter box Θ, physical units (e.g. ``{"A2": (1.8e5, 2.2e6)}``). Required for a
        sampler; with user ``theta`` it is checked and recorded.
    theta : {"uniform", "lhs", "sobol", "grid", "vertices"} or (N, p) array_like or mapping
        How θ is sampled (:mod:`robustiol.sampling`), or the values themselves.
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
    rtol, atol : float or (n,) array_like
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
    method, dt, max_steps
        Passed to :meth:`Simulator.sweep`.
    scale : float, optional
        Sample the box scaled by this factor about the nominal θ_o
        (:func:`robustiol.sampling.scaled_box`; 2 doubles the uncertainty).

    Returns
    -------
    MonteCarloResult
        ``complete`` is False when interrupted (Ctrl-C): the finished samples are kept, the rest
        are ``cancelled``.
    """
    study = plan(
        sim, n, box=box, theta=theta, x0=x0, x0_box=x0_box, t_final=t_final, metrics=metrics,
        rtol=rtol, atol=atol, seed=seed, shard_size=shard_size, parameter_names=parameter_names,
        method=method, dt=dt, max_steps=max_steps,
        sharded=checkpoint is not None or executor is not None, scale=scale,
    )
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1):
        raise InvalidInput(f"threads must be a positive integer or None, got {threads!r}")
    return run(study, threads=threads, progress=progress, executor=executor, checkpoint=checkpoint)


def _empty_outputs(study: Study) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    status = np.full(study.N, _CANCELLED, dtype=np.uint8)
    metrics = {
        k: np.full((study.N,) if (w == 1 and k in _SCALAR) else (study.N, w), np.nan)
        for k, w in study.widths.items()
    }
    return status, metrics


_SCALAR = {"effort", "t_end", "steps", "rejected", "nfev"}


def run(
    study: Study,
    *,
    threads: int | None = None,
    progress: Any = None,
    executor: Executor | None = None,
    checkpoint: Any = None,
) -> MonteCarloResult:
    """Runs a planned :class:`Study` (the body of :func:`montecarlo`)."""
    status, metrics = _empty_outputs(study)
    done_shards: set[int] = set()
    ckpt = None
    if checkpoint is not None:
        ckpt = _Checkpoint(os.fspath(checkpoint), study)
        for k, (st, ms) in ckpt.load().items():
            a, b = study.shard_range(k)
            status[a:b] = st
            for name in metrics:
                metrics[name][a:b] = ms[name]
            done_shards.add(k)
    pending = [k for k in range(study.n_shards) if k not in done_shards]
    initial = sum(study.shard_range(k)[1] - study.shard_range(k)[0] for k in done_shards)
    bar = _Progress(progress, study.N, initial)
    complete = True

    def store(k: int, st: np.ndarray, ms: Mapping[str, np.ndarray]) -> None:
        a, b = study.shard_range(k)
        status[a:b] = st
        for name in metrics:
            metrics[name][a:b] = ms[name]

    try:
        if executor is None:
            complete = _run_local(study, pending, threads, bar, initial, store, ckpt)
        else:
            complete = _run_executor(study, pending, threads, bar, initial, store, ckpt, executor)
    finally:
        bar.close()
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
    )


def _sweep_in_thread(study: Study, k: int, threads: Any) -> tuple[threading.Event, dict[str, Any], Any]:
    # Simulator.sweep_in_thread signals the end with an Event (a Thread.join interrupted by
    # Ctrl-C can report a running thread finished, CPython gh-90882).
    th, x0 = study.shard_args(k)
    _, box, ctl = study.sim.sweep_in_thread(th, x0, study.t_final, threads=threads, **study.solver)
    return box["done"], box, ctl


def _wait_uninterrupted(finished: threading.Event) -> None:
    while True:
        try:
            if finished.wait(0.1):
                return
        except KeyboardInterrupt:  # a second Ctrl-C: the cancelled sweep is about to return
            continue


def _run_local(study: Study, pending: list[int], threads: Any, bar: _Progress, done: int, store: Any, ckpt: Any) -> bool:
    for k in pending:
        a, b = study.shard_range(k)
        finished, box, ctl = _sweep_in_thread(study, k, threads)
        try:
            while not finished.wait(0.05):
                bar.update(done + ctl.done)
            if "error" in box:
                raise box["error"]
            res = box["result"]
            store(k, res.status, res.metrics)
            if ckpt is not None:
                ckpt.write(k, res.status, res.metrics)
            done += b - a
            bar.update(done)
        except KeyboardInterrupt:
            ctl.cancel()
            _wait_uninterrupted(finished)
            if "result" in box:  # the finished samples of the interrupted shard are kept
                store(k, box["result"].status, box["result"].metrics)
            _warn_interrupted()
            return False
    return True


def _run_executor(
    study: Study, pending: list[int], threads: Any, bar: _Progress, done: int, store: Any, ckpt: Any, executor: Executor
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
                f = executor.submit(run_shard, key, payload, th, x0, study.t_final, study.solver, study.metric_names, threads)
                futures[f] = k
            finished, _ = wait(list(futures), timeout=0.1, return_when=FIRST_COMPLETED)
            for f in finished:
                k = futures.pop(f)
                st, ms = f.result()
                store(k, st, ms)
                if ckpt is not None:
                    ckpt.write(k, st, ms)
                a, b = study.shard_range(k)
                done += b - a
            bar.update(done)
    except KeyboardInterrupt:
        for f in futures:
            f.cancel()
        _warn_interrupted()
        return False
    return True


def _warn_interrupted() -> None:
    import warnings

    warnings.warn(
        "Monte Carlo study interrupted: the finished samples are kept (result.complete is False; "
        "unfinished samples are 'cancelled'); rerun with the same checkpoint= to resume",
        RuntimeWarning,
        stacklevel=4,
    )


# --- checkpoints -------------------------------------------------------------------------


def _describe(v: Any) -> str:
    s = json.dumps(v, sort_keys=True)
    return s if len(s) <= 80 else s[:77] + "..."


class _Checkpoint:
    """A checkpoint directory of one study (see the module docstring)."""

    def __init__(self, path: str, study: Study):
        self.path, self.study = path, study
        if study.settings.get("shard_size") is None:
            raise InvalidInput("checkpoint needs shards (internal: plan with sharded=True)")
        manifest = os.path.join(path, "manifest.json")
        mine = {
            "format": _FORMAT,
            "settings": study.settings,
            "fingerprint": study.fingerprint,
            "metric_widths": [[k, w] for k, w in study.widths.items()],
            "n_shards": study.n_shards,
        }
        if os.path.exists(manifest):
            with open(manifest) as f:
                theirs = json.load(f)
            if theirs.get("fingerprint") != study.fingerprint or theirs.get("settings", {}).get(
                "shard_size"
            ) != study.settings["shard_size"]:
                raise InvalidInput(_mismatch(path, theirs.get("settings", {}), study.settings))
        else:
            if os.path.exists(path) and not os.path.isdir(path):
                raise InvalidInput(f"checkpoint {path!r} exists and is not a directory")
            os.makedirs(path, exist_ok=True)
            foreign = [f for f in os.listdir(path) if not f.startswith(".")]
            if foreign:
                raise InvalidInput(
                    f"checkpoint directory {path!r} has no manifest.json but is not empty "
                    f"({foreign[:3]}…): refusing to mix a study into it"
                )
            tmp = os.path.join(path, f".manifest.json.tmp-{os.getpid()}")
            with open(tmp, "w") as f:
                json.dump(mine, f, sort_keys=True, indent=1)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, manifest)
            _fsync_dir(path)
        self._clean_temporaries()

    def _clean_temporaries(self) -> None:
        for f in os.listdir(self.path):
            if f.startswith(".") and ".tmp-" in f:
                try:
                    os.unlink(os.path.join(self.path, f))
                except OSError:
                    pass

    def shard_path(self, k: int) -> str:
        return os.path.join(self.path, f"shard-{k:06d}.parquet")

    def write(self, k: int, status: np.ndarray, metrics: Mapping[str, np.ndarray]) -> None:
        pa = _require("pyarrow", "checkpoint=")
        study = self.study
        a, b = study.shard_range(k)
        cols: dict[str, np.ndarray] = {"sample": np.arange(a, b, dtype=np.int64)}
        for j, name in enumerate(study.settings["parameters"]):
            cols[f"theta.{name}"] = study.theta[a:b, j]
        for j, name in enumerate(study.settings["states"]):
            cols[f"x0.{name}"] = study.x0[a:b, j]
        cols["status"] = status
        for name, arr in metrics.items():
            if arr.ndim == 1:
                cols[name] = arr
            else:
                for j in range(arr.shape[1]):
                    cols[f"{name}[{j}]"] = arr[:, j]
        meta = {"fingerprint": study.fingerprint, "shard": k, "start": a, "stop": b}
        _write_parquet_atomic(pa, _arrow_table(pa, cols, meta), self.shard_path(k))

    def load(self) -> dict[int, tuple[np.ndarray, dict[str, np.ndarray]]]:
        s = self.study
        shards = _read_shards(self.path, s.fingerprint, s.n_shards, s.widths, s.shard_range, s.settings)
        out = {}
        for k, (th, x0, st, ms) in shards.items():
            a, b = s.shard_range(k)
            if not (np.array_equal(th.view(np.uint64), np.ascontiguousarray(s.theta[a:b]).view(np.uint64))
                    and np.array_equal(x0.view(np.uint64), np.ascontiguousarray(s.x0[a:b]).view(np.uint64))):
                raise InvalidInput(f"checkpoint shard {self.shard_path(k)!r} holds other samples than this study draws")
            out[k] = (st, ms)
        return out


def _read_shards(
    path: str, fingerprint: str, n_shards: int, widths: Mapping[str, int], shard_range: Any, settings: Mapping[str, Any]
) -> dict[int, Any]:
    pq = _require("pyarrow.parquet", "checkpoint=")
    out: dict[int, Any] = {}
    for k in range(n_shards):
        p = os.path.join(path, f"shard-{k:06d}.parquet")
        if not os.path.exists(p):
            continue
        table = pq.read_table(p)
        meta = _read_meta(table.schema.metadata, p)
        a, b = shard_range(k)
        if meta.get("fingerprint") != fingerprint or (meta.get("start"), meta.get("stop")) != (a, b) or table.num_rows != b - a:
            raise InvalidInput(f"checkpoint shard {p!r} does not belong to this study (fingerprint or range differs)")

        def col(name: str) -> np.ndarray:
            return np.ascontiguousarray(table.column(name).to_numpy(), dtype=np.float64)

        th = np.column_stack([col(f"theta.{q}") for q in settings["parameters"]]).reshape(b - a, -1)
        x0 = np.column_stack([col(f"x0.{q}") for q in settings["states"]]).reshape(b - a, -1)
        st = table.column("status").to_numpy().astype(np.uint8)
        ms: dict[str, np.ndarray] = {}
        for name, w in widths.items():
            if w == 1 and name in _SCALAR:
                ms[name] = col(name)
            else:
                ms[name] = np.column_stack([col(f"{name}[{j}]") for j in range(w)])
        out[k] = (np.ascontiguousarray(th), np.ascontiguousarray(x0), st, ms)
    return out


def _mismatch(path: str, theirs: Mapping[str, Any], mine: Mapping[str, Any]) -> str:
    keys = sorted(set(theirs) | set(mine))
    diffs = []
    for key in keys:
        if theirs.get(key) != mine.get(key):
            if key == "model":
                diffs.append("model (the simulator's fingerprint: tape, K, references, limits, constants or quadratures changed)")
            else:
                diffs.append(f"{key}: {_describe(theirs.get(key))} in the checkpoint, {_describe(mine.get(key))} now")
    return (
        f"checkpoint {path!r} belongs to a different study; refusing to mix results. Differing settings: "
        + "; ".join(diffs)
        + ". Use another directory, or delete this one to start over."
    )


def _load_checkpoint_dir(path: str) -> MonteCarloResult:
    """A :class:`MonteCarloResult` from a checkpoint directory (samples of shards not on disk
    read as NaN θ and x0, status ``cancelled``)."""
    manifest = os.path.join(path, "manifest.json")
    if not os.path.exists(manifest):
        raise InvalidInput(f"{path!r} is not a robustiol checkpoint (no manifest.json)")
    with open(manifest) as f:
        man = json.load(f)
    s = man["settings"]
    N, ss = int(s["n_samples"]), int(s["shard_size"])
    n_shards = int(man["n_shards"])
    widths = {str(k): int(v) for k, v in man["metric_widths"]}

    def shard_range(k: int) -> tuple[int, int]:
        return k * ss, min(N, (k + 1) * ss)

    shards = _read_shards(path, man["fingerprint"], n_shards, widths, shard_range, s)
    status = np.full(N, _CANCELLED, dtype=np.uint8)
    metrics = {k: np.full((N,) if (w == 1 and k in _SCALAR) else (N, w), np.nan) for k, w in widths.items()}
    # Samples of shards not on disk are unknown: NaN θ and x0, status cancelled.
    theta = np.full((N, len(s["parameters"])), np.nan)
    x0 = np.full((N, len(s["states"])), np.nan)
    for k, (th, xk, st, ms) in shards.items():
        a, b = shard_range(k)
        theta[a:b], x0[a:b], status[a:b] = th, xk, st
        for name in metrics:
            metrics[name][a:b] = ms[name]
    return MonteCarloResult(
        theta=theta,
        x0=x0,
        status=status,
        metrics=metrics,
        parameter_names=tuple(s["parameters"]),
        state_names=tuple(s["states"]),
        settings=s,
        fingerprint=man["fingerprint"],
        complete=len(shards) == n_shards,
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
        """A pandas DataFrame, one row per design: fraction ok, failures, and the quantiles of
        each metric column over that design's ``ok`` samples (columns ``"ise[0] q0.95"``, …)."""
        pd = _require("pandas", "Comparison.table")
        rows = {}
        for name, res in self.results.items():
            s = res.summary(quantiles=quantiles, k=0)
            row: dict[str, Any] = {"fraction_ok": s.fraction_ok, "failed": res.n - int(res.ok.sum())}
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
        from .plots import compare_ecdf

        return compare_ecdf(self, metric, **kwargs)

    def __repr__(self) -> str:
        parts = ", ".join(f"{k}: {100 * r.fraction_ok():.2f} % ok" for k, r in self.results.items())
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
    ckpt = kwargs.pop("checkpoint", None)
    if "seed" in kwargs and kwargs["seed"] is None:  # one fresh seed for all designs
        kwargs["seed"] = int(np.random.SeedSequence().generate_state(1, np.uint64)[0]) % (2**63)
    results: dict[str, MonteCarloResult] = {}
    first: MonteCarloResult | None = None
    for name, design in designs.items():
        sub = None if ckpt is None else os.path.join(os.fspath(ckpt), str(name))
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
        results[str(name)] = res
    return Comparison(results)
