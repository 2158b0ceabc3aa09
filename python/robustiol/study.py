"""Planning a Monte Carlo study: the samples, the shards, the settings and their fingerprints.

:func:`plan` validates the arguments of :func:`robustiol.montecarlo`, draws θ (and x0) and returns
a :class:`Study`: what to run (the simulator, the samples, the solver settings, the shards) and
what identifies it (``settings`` and its ``fingerprint``, with :func:`model_fingerprint` of the
simulator). A study's numbers depend on its settings only — never on ``threads``, the shard size
or the executor — so the fingerprint is what a checkpoint is matched against.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any, Mapping, Sequence

import numpy as np

from . import checks
from .engine import ESTIMATION_METRICS, METRICS, QUADRATURES, SolverOptions, Simulator
from .errors import InvalidInput
from .parameters import ParameterSpace
from .specification import Specification
from .sampling import SAMPLERS, Box, as_box, free_dimensions, map_joint, sample_unit, scaled_box

__all__ = [
    "Study",
    "plan",
    "as_simulator",
    "pick_metrics",
    "model_fingerprint",
    "settings_fingerprint",
    "FORMAT",
    "DEFAULT_SHARD",
]

#: Version of the settings layout (recorded in studies and checkpoints).
FORMAT = 1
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
    args = sim.arguments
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
    h.update(json.dumps(sorted(sim.carried)).encode())
    # The loop as it runs in a plant: anti-windup, sampling, references and disturbances.
    _hash_array(h, "K_aw", sim.K_aw)
    h.update(json.dumps(["sample_time", sim.sample_time, "delay", sim.delay, "discrete_integral",
                         sim.discrete_integral]).encode())
    h.update(b"signals\0" + (b"None" if sim.signals is None else sim.signals.digest().encode()))
    # Output feedback: the sensors, the plant's noise and the filter's tuning.
    if sim.estimator is not None:
        est = sim.estimator
        h.update(b"estimator\0" + c.sensor_tape.code)
        for key in ("sigma", "quantum", "tau", "R", "Q", "P0", "x0_error", "process_sigma"):
            _hash_array(h, key, est[key])
        h.update(json.dumps([est["seed"], est["error_column"], est["noise_column"]]).encode())
        hg = est["high_gain"]
        if hg is not None:
            _hash_array(h, "observer gains", hg["gains"])
            h.update(json.dumps(["high_gain", hg["chains"], hg["eps"], hg["eps_column"]]).encode())
    return h.hexdigest()


def _array_digest(a: np.ndarray) -> str:
    h = hashlib.sha256()
    _hash_array(h, "a", a)
    return h.hexdigest()[:32]


def settings_fingerprint(settings: Mapping[str, Any]) -> str:
    """The fingerprint of a study's ``settings`` (what a checkpoint is matched against)."""
    # Everything that decides the numbers; the shard size does not (a checkpoint compares it
    # separately, since its files are shards), nor does the specification the samples are
    # judged by (its settling band, which does, is part of the simulator's fingerprint).
    core = {k: v for k, v in settings.items() if k not in ("shard_size", "specification")}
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
        solver: SolverOptions,
        metric_names: list[str],
        settings: dict[str, Any],
        shard_size: int,
        specification: Specification | None = None,
    ):
        self.sim = sim
        self.specification = specification if specification is not None else Specification()
        self.theta = theta
        self.x0 = x0
        self.x0_shared = x0_shared
        self.t_final = t_final
        self.solver = solver
        self.metric_names = metric_names
        self.settings = settings
        self.fingerprint = settings_fingerprint(settings)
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


def as_simulator(obj: Any) -> tuple[Simulator, dict[str, list[float]] | None]:
    """The :class:`Simulator` behind ``obj`` (a Simulator, or a closed loop with a
    ``simulator`` attribute) and its parameter box, when its parameter space has one."""
    sim = obj if isinstance(obj, Simulator) else getattr(obj, "simulator", None)
    if not isinstance(sim, Simulator):
        raise InvalidInput(f"sim must be a robustiol.Simulator (or a closed loop that has one), got {type(obj).__name__}")
    space = sim.parameters
    box = space.box.to_dict() if space.has_box and space.p else None
    return sim, box


def pick_metrics(sim: Simulator, metrics: Any) -> tuple[Simulator, list[str]]:
    """The metrics to keep (canonical order; default: all the simulator carries) and a simulator
    that carries exactly the integrals among them (:meth:`Simulator.with_quadratures`)."""
    carried = [q for q in QUADRATURES if q in sim.carried]
    if metrics is None:
        names = [m for m in METRICS if (m not in QUADRATURES or m in carried)
                 and (sim.estimator is not None or m not in ESTIMATION_METRICS)]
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
    if sim.estimator is None and set(names) & ESTIMATION_METRICS:
        raise InvalidInput(f"metrics {sorted(set(names) & ESTIMATION_METRICS)} are the estimation error's: they need a "
                           "loop with an estimator (ClosedLoop(..., measurement=...))")
    need = [q for q in QUADRATURES if q in names]
    if need != carried:
        # Integrals not asked for are not carried (they cost nothing); the step sequence then
        # differs from a simulator carrying them, which the model fingerprint records.
        sim = sim.with_quadratures(need)
    return sim, names


def _positive_int(v: Any, name: str) -> int:
    return checks.integer(v, name, minimum=1)


def _draw(how: str, n: int | None, boxes: Sequence[Box], seed: int) -> list[np.ndarray]:
    """One joint design of ``how`` over the free coordinates (low < high) of ``boxes``,
    mapped back to each box (fixed coordinates exactly at their value)."""
    u = sample_unit(n, free_dimensions(boxes), how, np.random.SeedSequence(seed))
    return map_joint(u, boxes)


def plan(
    sim: Any,
    n: Any = None,
    *,
    box: Any = None,
    theta: Any = "uniform",
    x0: Any = None,
    x0_box: Any = None,
    t_final: Any,
    metrics: Any = None,
    rtol: Any = None,
    atol: Any = None,
    seed: Any = 0,
    shard_size: Any = None,
    parameter_names: Sequence[str] | None = None,
    method: str | None = None,
    dt: float | None = None,
    max_steps: int | None = None,
    solver: SolverOptions | None = None,
    spec: Specification | None = None,
    sharded: bool = False,
    scale: float | None = None,
) -> Study:
    """Validates the arguments of :func:`robustiol.montecarlo` and draws the samples (see
    there for the arguments; ``sharded`` asks for shards of :data:`DEFAULT_SHARD` when
    ``shard_size`` is not given)."""
    opts = SolverOptions.resolve(solver, method=method, rtol=rtol, atol=atol, dt=dt, max_steps=max_steps)
    sim, default_box = as_simulator(sim)
    if box is None:
        box = default_box
    c = sim.compiled
    p = sim.parameters.p  # the tape's parameters, then any scenario values
    pnames = tuple(parameter_names) if parameter_names is not None else tuple(sim.parameters.names)
    if len(pnames) != p:
        raise InvalidInput(f"parameter_names must name the {p} parameters, got {list(pnames)}")
    snames = tuple(c.states)
    try:
        T = float(t_final)
    except (TypeError, ValueError):
        raise InvalidInput(f"t_final must be a number, got {t_final!r}") from None
    if not (np.isfinite(T) and T > 0):
        raise InvalidInput(f"t_final must be finite and > 0, got {t_final!r}")
    spec = Specification() if spec is None else spec
    if not isinstance(spec, Specification):
        raise InvalidInput(f"spec must be a robustiol.Specification, got {type(spec).__name__}")
    sim = sim.with_settings(**spec.band())  # the band the specification asks for, if any
    sim, metric_names = pick_metrics(sim, metrics)
    # The metrics the specification reads are kept too (they are running metrics: free).
    metric_names = [m for m in METRICS if m in metric_names or m in spec.required_metrics()]

    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0]) % (2**63)
    seed = checks.integer(seed, "seed", minimum=0)  # (None drew a fresh one above)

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

    settings: dict[str, Any] = {"format": FORMAT}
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
        # Values in any form of ParameterSpace.matrix (names or Symbols; parameters a mapping
        # leaves out are nominal), over the columns' names.
        space = sim.parameters if parameter_names is None else ParameterSpace.from_names(pnames, sim.theta_nominal)
        th = space.matrix(theta)
        if th.shape[0] == 0:
            raise InvalidInput(f"theta must have shape (N, {p}) with N ≥ 1, got {th.shape}")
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
        specification=spec.to_dict(),
        **opts.as_settings(),
    )
    return Study(sim, th, x0_full, shared, T, opts, metric_names, settings, ss, spec)


