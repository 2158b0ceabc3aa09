"""Signals of time for a closed loop: references, disturbances and drifting parameters.

A :class:`Signal` is a scalar function of time w(t) the engine evaluates exactly: a piecewise
polynomial (:func:`step`, :func:`ramp`, :func:`sequence`, :func:`samples` — a clamped cubic
spline through sampled values) or a sympy expression of t (:func:`expression`), whose
derivatives are exact too (what a reference for an output of relative degree r > 1 needs:
the outer loop is v = y_ref^(r)(t) + K(z − z_ref(t)) + K_i ξ, with z_ref(t) = (y_ref, ẏ_ref, …,
y_ref^(r−1))).

A signal may be *scaled* by a scenario value (``scale="name"``): a per-sample number that
becomes a column of θ after the model's parameters, so a disturbance's size, a drift rate or
a reference's amplitude is a Monte Carlo dimension like any parameter (sampled over its
range, stored with the results, bitwise reproducible). :class:`robustiol.ClosedLoop` resolves
which output, input or parameter a signal drives and builds the :class:`CompiledSignals` the
engine runs; this module knows nothing of models.

Times at which a signal or one of the derivatives the loop uses jumps (a step, the start of a
ramp) are *breaks*: integration steps end there and restart, as at a sampling instant, so a
jump costs one restart instead of a string of rejected steps.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from . import checks
from .compile import Tape, compile_tape
from .errors import InvalidInput
from .parameters import Uncertain

__all__ = [
    "Signal",
    "step",
    "ramp",
    "sequence",
    "samples",
    "expression",
    "as_signal",
    "scenario_parameters",
    "CompiledSignals",
    "SignalBuilder",
]

#: The time symbol :func:`expression` uses when an expression has no free symbol.
T = sp.Symbol("t", real=True)


@dataclass(frozen=True)
class Signal:
    """A scalar function of time, exact in the engine.

    Build it with :func:`step`, :func:`ramp`, :func:`sequence`, :func:`samples` or
    :func:`expression`; signals add (``a + b``), scale by numbers (``2 * a``) and shift
    (``a - 3.0``), and :meth:`derivative` differentiates them exactly.

    Attributes
    ----------
    starts : (S,) ndarray or None
        Piecewise polynomial: segment k holds on [starts[k], starts[k+1]) (segment 0 also
        before, the last one after).
    coeffs : (S, d + 1) ndarray or None
        Coefficients of (t − starts[k])^j, lowest power first.
    continuity : (S,) ndarray or None
        At each start, the highest derivative order that is continuous there (−1: the value
        jumps). Starts where a derivative the loop uses jumps become breaks.
    expr : sympy.Expr or None
        An expression of ``t`` (smooth: no breaks).
    t : sympy.Symbol or None
    scale : str or None
        Name of the scenario value that multiplies the signal per sample.
    """

    starts: np.ndarray | None = None
    coeffs: np.ndarray | None = None
    continuity: np.ndarray | None = None
    expr: sp.Expr | None = None
    t: sp.Symbol | None = None
    scale: str | None = None

    @property
    def is_expression(self) -> bool:
        return self.expr is not None

    # --- arithmetic -------------------------------------------------------------------

    def derivative(self, k: int = 1) -> "Signal":
        """The k-th derivative (exact: polynomial coefficients or sympy's ``diff``)."""
        k = checks.integer(k, "k", minimum=0)
        if k == 0:
            return self
        if self.is_expression:
            return Signal(expr=sp.diff(self.expr, self.t, k), t=self.t, scale=self.scale)
        c = np.asarray(self.coeffs)
        d = c.shape[1] - 1
        if k > d:
            out = np.zeros((c.shape[0], 1))
        else:
            powers = np.arange(k, d + 1)
            factor = np.array([math.perm(int(j), k) for j in powers], dtype=float)
            out = c[:, k:] * factor
        return Signal(starts=self.starts, coeffs=out, continuity=np.asarray(self.continuity) - k, scale=self.scale)

    def __neg__(self) -> "Signal":
        return self * -1.0

    def __mul__(self, c: Any) -> "Signal":
        c = checks.number(c, "a signal's factor")
        if self.is_expression:
            return Signal(expr=c * self.expr, t=self.t, scale=self.scale)
        return Signal(starts=self.starts, coeffs=np.asarray(self.coeffs) * c, continuity=self.continuity, scale=self.scale)

    __rmul__ = __mul__

    def __sub__(self, other: Any) -> "Signal":
        return self + (-other if isinstance(other, Signal) else -checks.number(other, "a signal's offset"))

    def __rsub__(self, other: Any) -> "Signal":  # c − s: a number minus a signal
        return (-self) + other

    def __radd__(self, other: Any) -> "Signal":  # c + s: a number plus a signal (``sum`` starts at 0)
        return self + other

    def __add__(self, other: Any) -> "Signal":
        if not isinstance(other, Signal):
            c = checks.number(other, "a signal's offset")
            if self.is_expression:
                return Signal(expr=self.expr + c, t=self.t, scale=self.scale)
            co = np.array(self.coeffs, dtype=float)
            co[:, 0] += c
            return Signal(starts=self.starts, coeffs=co, continuity=self.continuity, scale=self.scale)
        if other.scale != self.scale:
            raise InvalidInput(f"signals scaled by different scenario values ({self.scale!r}, {other.scale!r}) do not add")
        if self.is_expression or other.is_expression:
            if not (self.is_expression and other.is_expression):
                raise InvalidInput("an expression and a piecewise polynomial do not add; use one kind per signal")
            u = sp.Symbol("t", real=True)
            return Signal(expr=self.expr.subs(self.t, u) + other.expr.subs(other.t, u), t=u, scale=self.scale)
        starts = np.union1d(self.starts, other.starts)
        d = max(self.coeffs.shape[1], other.coeffs.shape[1])
        co = np.zeros((starts.size, d))
        cont = np.full(starts.size, 10**6, dtype=np.int64)
        for sig in (self, other):
            local = sig._recentered(starts, d)
            co += local
            at = {float(s): int(c) for s, c in zip(sig.starts, sig.continuity)}
            cont = np.minimum(cont, [at.get(float(s), 10**6) for s in starts])
        return Signal(starts=starts, coeffs=co, continuity=cont, scale=self.scale)

    def _recentered(self, starts: np.ndarray, d: int) -> np.ndarray:
        """This piecewise polynomial's coefficients on the segments of ``starts`` (a
        refinement of its own), in powers of t − starts[k], padded to d coefficients."""
        out = np.zeros((starts.size, d))
        own = np.asarray(self.starts)
        for k, s in enumerate(starts):
            seg = max(int(np.searchsorted(own, s, side="right")) - 1, 0)
            c = np.asarray(self.coeffs[seg], dtype=float)
            shift = s - own[seg]
            # p(τ + shift) by the binomial expansion, in exact order of powers.
            for j in range(c.size):
                for i in range(j + 1):
                    out[k, i] += c[j] * math.comb(j, i) * shift ** (j - i)
        return out

    # --- evaluation -------------------------------------------------------------------

    def __call__(self, t: Any) -> np.ndarray:
        """w(t) at the times ``t`` (numpy; without the scale)."""
        tv = np.asarray(t, dtype=float)
        if self.is_expression:
            f = sp.lambdify(self.t, self.expr, "numpy")
            return np.broadcast_to(np.asarray(f(tv), dtype=float), tv.shape).copy()
        k = np.clip(np.searchsorted(self.starts, tv, side="right") - 1, 0, None)
        tau = tv - np.asarray(self.starts)[k]
        c = np.asarray(self.coeffs)[k]
        acc = c[..., -1]
        for j in range(c.shape[-1] - 2, -1, -1):
            acc = acc * tau + c[..., j]
        return acc

    def breaks(self) -> list[float]:
        """Times at which this signal's value jumps (where steps must end)."""
        if self.is_expression:
            return []
        return [float(s) for s, c in zip(self.starts, self.continuity) if c < 0]

    def scaled(self, name: str | None) -> "Signal":
        """This signal multiplied by the scenario value ``name`` per sample."""
        if name is not None and not isinstance(name, str):
            raise InvalidInput(f"scale must name a scenario value (a str), got {name!r}")
        return Signal(self.starts, self.coeffs, self.continuity, self.expr, self.t, name)

    def __repr__(self) -> str:
        sc = f", scale={self.scale!r}" if self.scale else ""
        if self.is_expression:
            return f"Signal({self.expr}{sc})"
        return f"Signal({len(self.starts)} pieces of degree {self.coeffs.shape[1] - 1}{sc})"


def _time(v: Any, what: str) -> float:
    return checks.number(v, what)


def step(at: float, size: float = 1.0, *, scale: str | None = None) -> Signal:
    """size · H(t − at): 0 before ``at``, ``size`` from it on (a set-point change, a feed step)."""
    at = _time(at, "at")
    size = checks.number(size, "size")
    return Signal(starts=np.array([at - 1.0, at]), coeffs=np.array([[0.0], [size]]),
                  continuity=np.array([10**6, -1]), scale=scale)


def ramp(at: float, rate: float = 1.0, *, until: float | None = None, scale: str | None = None) -> Signal:
    """rate · (t − at) from ``at`` (0 before), held at its value from ``until`` on (a drift)."""
    at = _time(at, "at")
    rate = checks.number(rate, "rate")
    starts, coeffs, cont = [at - 1.0, at], [[0.0, 0.0], [0.0, rate]], [10**6, 0]
    if until is not None:
        until = _time(until, "until")
        if not until > at:
            raise InvalidInput(f"ramp: until = {until} must be after at = {at}")
        starts.append(until)
        coeffs.append([rate * (until - at), 0.0])
        cont.append(0)
    return Signal(starts=np.array(starts), coeffs=np.array(coeffs, dtype=float), continuity=np.array(cont), scale=scale)


def sequence(times: Sequence[float], values: Sequence[float], *, scale: str | None = None) -> Signal:
    """Piecewise constant: ``values[k]`` on [times[k], times[k+1]) (``values[0]`` also before
    times[0]) — a sequence of set-points."""
    tv = checks.vector(times, "times")
    vv = checks.vector(values, "values")
    if tv.size == 0 or tv.size != vv.size:
        raise InvalidInput(f"sequence: times and values must be non-empty and of equal length, got {tv.size} and {vv.size}")
    if (np.diff(tv) <= 0).any():
        raise InvalidInput("sequence: times must increase")
    cont = np.full(tv.size, -1)
    cont[0] = 10**6
    return Signal(starts=tv, coeffs=vv[:, None].copy(), continuity=cont, scale=scale)


def samples(times: Sequence[float], values: Sequence[float], *, scale: str | None = None) -> Signal:
    """A reference through sampled values: the clamped cubic spline (zero slope at both ends,
    twice continuously differentiable inside), held at its end values outside [times[0],
    times[-1]] (SciPy's :class:`~scipy.interpolate.CubicSpline`)."""
    from scipy.interpolate import CubicSpline

    tv = checks.vector(times, "times")
    vv = checks.vector(values, "values")
    if tv.size < 2 or tv.size != vv.size:
        raise InvalidInput(f"samples: need at least 2 times and as many values, got {tv.size} and {vv.size}")
    if (np.diff(tv) <= 0).any():
        raise InvalidInput("samples: times must increase")
    cs = CubicSpline(tv, vv, bc_type="clamped")
    # CubicSpline's c[k, i] multiplies (t − x_i)^(3 − k).
    inner = cs.c.T[:, ::-1]
    first = np.array([[vv[0], 0.0, 0.0, 0.0]])
    last = np.array([[vv[-1], 0.0, 0.0, 0.0]])
    starts = np.concatenate([[tv[0] - 1.0], tv])
    coeffs = np.vstack([first, inner, last])
    cont = np.concatenate([[10**6, 1], np.full(tv.size - 2, 2), [1]])
    return Signal(starts=starts, coeffs=coeffs, continuity=cont, scale=scale)


def expression(expr: Any, t: sp.Symbol | None = None, *, scale: str | None = None) -> Signal:
    """A smooth signal given as a sympy expression of time (``t``: its one free symbol, or
    the symbol named ``t``); functions the tape encodes only (no Piecewise)."""
    e = sp.sympify(expr)
    free = sorted(e.free_symbols, key=lambda s: s.name)
    if t is None:
        if len(free) > 1:
            raise InvalidInput(f"expression {e} has several symbols {free}: pass t= the time symbol")
        t = free[0] if free else T
    if not isinstance(t, sp.Symbol):
        raise InvalidInput(f"t must be a sympy Symbol, got {t!r}")
    if set(free) - {t}:
        raise InvalidInput(f"expression {e} may depend on time {t} only, it also uses {sorted(set(free) - {t}, key=str)}")
    if e.has(sp.Piecewise, sp.Heaviside):
        raise InvalidInput("an expression signal must be smooth: give steps and sequences with step() and sequence()")
    return Signal(expr=e, t=t, scale=scale)


def as_signal(obj: Any, what: str) -> Signal:
    """A :class:`Signal` from a Signal, a number (constant), a sympy expression of t, or a
    ``(times, values)`` pair (:func:`samples`)."""
    if isinstance(obj, Signal):
        return obj
    if isinstance(obj, (int, float, np.number)) and not isinstance(obj, bool):
        return sequence([0.0], [float(obj)])
    if isinstance(obj, sp.Basic):
        return expression(obj)
    if isinstance(obj, tuple) and len(obj) == 2:
        return samples(*obj)
    raise InvalidInput(f"{what}: expected a Signal (step, ramp, sequence, samples, expression), a number, "
                       f"a sympy expression of t or a (times, values) pair, got {type(obj).__name__}")


def scenario_parameters(spec: Mapping[str, Any] | None) -> dict[str, Uncertain]:
    """Scenario values from ``{name: Uncertain(nominal, low, high) | (nominal, low, high) |
    nominal}`` (a bare nominal is fixed: low = high)."""
    out: dict[str, Uncertain] = {}
    for name, v in dict(spec or {}).items():
        if not isinstance(name, str) or not name.isidentifier():
            raise InvalidInput(f"a scenario value's name must be an identifier, got {name!r}")
        if isinstance(v, Uncertain):
            out[name] = v
        elif isinstance(v, (tuple, list)) and len(v) == 3:
            out[name] = Uncertain(*(checks.number(x, f"scenario value {name}") for x in v))
        else:
            x = checks.number(v, f"scenario value {name}")
            out[name] = Uncertain(x, x, x)
    return out


@dataclass(frozen=True)
class CompiledSignals:
    """The signals of one closed loop in the engine's form (plain data; pickles).

    Attributes
    ----------
    tape : Tape or None
        The expressions' program of t (signals 0 … q − 1).
    pieces : tuple of (starts, degree, coeffs)
        The piecewise polynomials (signals q, q + 1, …).
    channels : tuple of (kind, index, signal, scale column or None, lo, hi)
        ``kind`` one of "z_ref", "feedforward", "y_ref", "input", "slot".
    breaks : tuple of float
    scenario : dict of str → Uncertain
        The scenario values, in column order (θ's columns after the model's parameters).
    sample_time : str or None
        The scenario value that is each sample's sample time.
    """

    tape: Tape | None
    pieces: tuple[tuple[tuple[float, ...], int, tuple[float, ...]], ...]
    channels: tuple[tuple[str, int, int, int | None, float, float], ...]
    breaks: tuple[float, ...]
    scenario: dict[str, Uncertain] = field(default_factory=dict)
    sample_time: str | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.scenario)

    def engine_dict(self) -> dict[str, Any]:
        """The ``signals=`` argument of ``robustiol._core.ClosedLoopEngine``."""
        return dict(
            program=None if self.tape is None else self.tape.program,
            pieces=[(np.array(s, dtype=np.float64), d, np.array(c, dtype=np.float64)) for s, d, c in self.pieces],
            channels=list(self.channels),
            breaks=np.array(self.breaks, dtype=np.float64),
            n_scenario=len(self.scenario),
            sample_time_column=None if self.sample_time is None else self.names.index(self.sample_time),
        )

    def digest(self) -> str:
        """A SHA-256 of everything here that changes a trajectory."""
        h = hashlib.sha256(b"robustiol-signals-1\0")
        h.update(b"" if self.tape is None else self.tape.code)
        body = [self.pieces, self.channels, self.breaks, self.names, self.sample_time]
        h.update(json.dumps(body, default=float).encode())
        return h.hexdigest()


class SignalBuilder:
    """Collects signals and where they go, then :meth:`build` s the :class:`CompiledSignals`.

    Parameters
    ----------
    scenario : mapping name → Uncertain
        The scenario values the signals' ``scale`` may name.
    """

    def __init__(self, scenario: Mapping[str, Uncertain]):
        self.scenario = dict(scenario)
        self._exprs: list[tuple[sp.Expr, sp.Symbol]] = []
        self._pieces: list[Signal] = []
        self._channels: list[tuple[str, int, tuple[str, int], int | None, float, float]] = []
        self._breaks: set[float] = set()
        self._index: dict[Any, tuple[str, int]] = {}

    def add(self, sig: Signal, kind: str, index: int, *, lo: float = -math.inf, hi: float = math.inf, breaks: bool = True) -> None:
        """Adds ``sig`` (times its scale) to target ``kind`` ``index``; ``breaks``: its jumps end steps."""
        if sig.scale is not None and sig.scale not in self.scenario:
            raise InvalidInput(f"signal scale {sig.scale!r} is not a scenario value; declare it in scenario= "
                               f"(known: {list(self.scenario)})")
        col = None if sig.scale is None else list(self.scenario).index(sig.scale)
        # A signal that is identically zero adds nothing (a step's derivatives); one already
        # collected is evaluated once for every channel that reads it (a reference's y_ref and
        # the first entry of its z_ref).
        if sig.is_expression:
            if sig.expr.is_zero:  # (sympy's derivative of a constant is 0 itself; no simplify)
                return
            key = ("e", sp.srepr(sig.expr.subs(sig.t, T)))
            if key not in self._index:
                self._index[key] = ("e", len(self._exprs))
                self._exprs.append((sig.expr, sig.t))
        else:
            co = np.asarray(sig.coeffs, dtype=float)
            if not co.any():
                return
            key = ("p", np.asarray(sig.starts, dtype=float).tobytes(), co.shape, co.tobytes())
            if key not in self._index:
                self._index[key] = ("p", len(self._pieces))
                self._pieces.append(sig)
        ref = self._index[key]
        self._channels.append((kind, int(index), ref, col, float(lo), float(hi)))
        if breaks:
            self._breaks.update(sig.breaks())

    def build(self, sample_time: str | None = None) -> CompiledSignals | None:
        """The compiled signals, or None when there is nothing (no signal, no scenario value)."""
        if not self._channels and not self.scenario:
            return None
        if sample_time is not None and sample_time not in self.scenario:
            raise InvalidInput(f"sample_time={sample_time!r} names no scenario value (known: {list(self.scenario)})")
        tape = None
        if self._exprs:
            u = sp.Symbol("t", real=True)
            tape = compile_tape([e.subs(t, u) for e, t in self._exprs], [u])
        q = len(self._exprs)
        channels = tuple(
            (kind, index, ref[1] if ref[0] == "e" else q + ref[1], col, lo, hi)
            for kind, index, ref, col, lo, hi in self._channels
        )
        pieces = tuple(
            (tuple(float(v) for v in s.starts), int(s.coeffs.shape[1] - 1), tuple(float(v) for v in np.ravel(s.coeffs)))
            for s in self._pieces
        )
        return CompiledSignals(tape, pieces, channels, tuple(sorted(self._breaks)), self.scenario, sample_time)
