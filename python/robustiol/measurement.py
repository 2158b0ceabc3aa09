"""What a plant measures: sensors y_m = c(x) with noise, quantization and a time constant, and
whether the state can be recovered from them.

The loops of :class:`robustiol.ClosedLoop` compute z = T(x) and β_o(x)⁻¹(v − α_o(x)) from the
full, exact state; a real plant measures a few signals (the CSTR its temperature and perhaps
C_B by an analyzer, a robot its joint angles). :class:`Measurement` states which: each sensor
measures a function of the states (a state's name, or a sympy expression of the states and the
model's constants) with a noise standard deviation in the measured quantity's units, an
optional quantization step and an optional first-order sensor time constant.

:meth:`Measurement.observability` decides whether the state can be estimated from the sensors
near an operating point: the PBH test on the linearization (A, C) at (x_s, u_s, θ_o) — for
every eigenvalue λ of A, rank [A − λI; C] = n (Hautus 1969; e.g. Kailath, *Linear Systems*,
1980, §2.4) — with the states scaled by their operating values, so that the test does not
depend on units. A measurement that leaves a mode unseen is refused by
:meth:`Measurement.require_observable` with the mode and its direction in state names.

:class:`EKF` holds the tuning of the continuous-discrete extended Kalman filter that
:class:`robustiol.ClosedLoop` (``measurement=``, ``estimator=``) compiles into the engine's
loop, and its documented defaults (:meth:`EKF.resolve`); :class:`HighGainObserver` the
alternative for loops in normal form without zero dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from . import checks
from .errors import InvalidInput
from .model import Model
from .operating_point import OperatingPoint

__all__ = ["Sensor", "Measurement", "Observability", "OBSERVABILITY_TOL", "EKF", "HighGainObserver"]

#: Relative tolerance of the PBH rank test: a mode counts as unseen when the smallest singular
#: value of [A − λI; C] (states scaled by their operating values, a state near zero like a
#: thousandth of the largest) is below this fraction of ‖[A; C]‖.
OBSERVABILITY_TOL = 1e-9


@dataclass(frozen=True)
class Sensor:
    """One measured signal y_m = c(x) + noise.

    Attributes
    ----------
    name : str
    expr : sympy.Expr
        c(x), in the states and the model's constants.
    noise_std : float
        Standard deviation of the additive measurement noise, in the units of c(x); 0 for none.
    quantum : float or None
        Quantization step (the reading is rounded to a multiple of it), or None.
    time_constant : float or None
        First-order sensor lag τ (the reading follows c(x) through 1/(τ s + 1)), in the model's
        time unit, or None.
    """

    name: str
    expr: sp.Expr
    noise_std: float = 0.0
    quantum: float | None = None
    time_constant: float | None = None


def _per_sensor(spec: Any, names: Sequence[str], what: str, *, default: float | None,
                allow_none: bool) -> list[float | None]:
    """A scalar, a sequence of one per sensor, or a mapping sensor name → value."""
    if spec is None:
        return [default] * len(names)
    if isinstance(spec, Mapping):
        unknown = [k for k in spec if str(k) not in names]
        if unknown:
            raise InvalidInput(f"{what}: {unknown} are not measured; the sensors are {list(names)}")
        vals = [spec.get(n, spec.get(sp.Symbol(n), default)) for n in names]
    elif isinstance(spec, (int, float, np.number)) and not isinstance(spec, bool):
        vals = [spec] * len(names)
    else:
        vals = list(spec)
        if len(vals) != len(names):
            raise InvalidInput(f"{what} must have one entry per sensor ({len(names)}: {list(names)}), got {len(vals)}")
    out: list[float | None] = []
    for n, v in zip(names, vals):
        if v is None and allow_none:
            out.append(None)
            continue
        out.append(checks.number(v, f"{what}[{n!r}]", minimum=0.0))
    return out


class Measurement:
    """The sensors of a model (see the module docstring).

    Parameters
    ----------
    model : Model
    measured : sequence of (state Symbol or name, or sympy expression)
        What each sensor measures: a state, or a function of the states and the model's
        constants (not of the inputs or the uncertain parameters: a sensor's reading does not
        depend on what the model is unsure of).
    noise : float, (q,) sequence or mapping sensor name → float, optional
        Noise standard deviations in each sensor's units (default 0).
    quantization : float, (q,) sequence or mapping, optional
        Quantization steps (default none).
    time_constant : float, (q,) sequence or mapping, optional
        Sensor time constants (default none).
    names : sequence of str, optional
        Sensor names (default: the state's name, or ``m1``, ``m2``, … for expressions).

    Attributes
    ----------
    model : Model
    sensors : tuple of Sensor
    q : int
        Number of sensors.
    c : sympy.ImmutableMatrix
        (q, 1) the measured functions.
    """

    def __init__(self, model: Model, measured: Any, *, noise: Any = None, quantization: Any = None,
                 time_constant: Any = None, names: Sequence[str] | None = None):
        if not isinstance(model, Model):
            raise InvalidInput(f"model must be a robustiol.Model, got {type(model).__name__}")
        if isinstance(measured, (str, sp.Basic)):
            measured = [measured]
        try:
            items = list(measured)
        except TypeError:
            raise InvalidInput("measured must be a sequence of state names, Symbols or sympy expressions") from None
        if not items:
            raise InvalidInput("measured must name at least one sensor")
        states = {s.name: s for s in model.states}
        allowed = set(model.states) | set(model.constants)
        exprs: list[sp.Expr] = []
        auto: list[str] = []
        for k, it in enumerate(items):
            if isinstance(it, str):
                if it not in states:
                    raise InvalidInput(f"measured[{k}] = {it!r} is not a state; the states are {list(states)} "
                                       "(give a sympy expression for a function of them)")
                e: sp.Expr = states[it]
            else:
                try:
                    e = sp.sympify(it)
                except (sp.SympifyError, TypeError):
                    raise InvalidInput(f"measured[{k}] = {it!r} is neither a state name nor a sympy expression") from None
            bad = e.free_symbols - allowed
            if bad:
                raise InvalidInput(f"measured[{k}] = {e} uses {sorted(map(str, bad))}: a sensor measures a function "
                                   f"of the states {list(states)} (and the model's constants) only")
            if not e.free_symbols & set(model.states):
                raise InvalidInput(f"measured[{k}] = {e} does not depend on the state: it measures nothing")
            exprs.append(e)
            auto.append(e.name if isinstance(e, sp.Symbol) else f"m{k + 1}")
        if len({sp.srepr(e) for e in exprs}) != len(exprs):
            raise InvalidInput(f"measured lists a signal twice: {[str(e) for e in exprs]}")
        sensor_names = list(names) if names is not None else auto
        if len(sensor_names) != len(exprs) or len(set(sensor_names)) != len(sensor_names):
            raise InvalidInput(f"names must be {len(exprs)} distinct names, got {sensor_names}")
        sd = _per_sensor(noise, sensor_names, "noise", default=0.0, allow_none=False)
        qz = _per_sensor(quantization, sensor_names, "quantization", default=None, allow_none=True)
        tc = _per_sensor(time_constant, sensor_names, "time_constant", default=None, allow_none=True)
        self.model = model
        self.sensors = tuple(Sensor(n, e, float(s), q, t) for n, e, s, q, t in zip(sensor_names, exprs, sd, qz, tc))
        self.q = len(self.sensors)
        self.c = sp.ImmutableMatrix([s.expr for s in self.sensors])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sensors)

    @property
    def noise_std(self) -> np.ndarray:
        """(q,) noise standard deviations."""
        return np.array([s.noise_std for s in self.sensors])

    def __repr__(self) -> str:
        parts = [f"{s.name} = {s.expr}" + (f" ± {s.noise_std:g}" if s.noise_std else "") for s in self.sensors]
        return f"Measurement({', '.join(parts)})"

    def linearization(self, op: OperatingPoint, theta: Mapping[Any, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(A, C) at the operating point: A = ∂(f + g u_s)/∂x at (x_s, θ), C = ∂c/∂x at x_s
        (θ nominal by default)."""
        if not isinstance(op, OperatingPoint):
            raise InvalidInput(f"op must be an OperatingPoint, got {type(op).__name__}")
        M = self.model
        x = list(M.states)
        xs = np.asarray(op.x, dtype=float)
        if xs.shape != (M.n,):
            raise InvalidInput(f"the operating point has {xs.size} states, the model {M.n}")
        subs = {s: sp.Float(float(v)) for s, v in zip(x, xs)}
        subs.update({c: sp.Float(float(v)) for c, v in M.constants.items()})
        rhs = sp.Matrix(M.f_at(theta)) + sp.Matrix(M.g_at(theta)) * sp.Matrix([float(v) for v in op.u])
        A = np.array(rhs.jacobian(x).subs(subs).evalf(), dtype=float)
        C = np.array(sp.Matrix(self.c).jacobian(x).subs(subs).evalf(), dtype=float)
        return A, C

    def observability(self, op: OperatingPoint, theta: Mapping[Any, float] | None = None) -> "Observability":
        """The PBH test of the linearization at ``op`` (see the module docstring)."""
        A, C = self.linearization(op, theta)
        n = A.shape[0]
        xs = np.asarray(op.x, dtype=float)
        # x = D x̃: the test in units of the operating point (a state at or near zero is scaled
        # like a thousandth of the largest; all of them near zero: no scaling).
        big = float(np.max(np.abs(xs))) if xs.size else 0.0
        scale = np.maximum(np.abs(xs), 1e-3 * big) if big > 1e-100 else np.ones_like(xs)
        As = A * scale[None, :] / scale[:, None]
        Cs = C * scale[None, :]
        norm = float(np.linalg.norm(np.vstack([As, Cs]), 2)) or 1.0
        lam, V = np.linalg.eig(As)
        unseen: list[tuple[complex, dict[str, float]]] = []
        margins = []
        seen: list[complex] = []
        for i, li in enumerate(lam):
            if any(abs(li - lj) <= 1e-9 * max(norm, abs(li)) for lj in seen):
                continue  # a repeated eigenvalue is one test (its direction is reported once)
            seen.append(li)
            sv = np.linalg.svd(np.vstack([As - li * np.eye(n), Cs.astype(complex)]), compute_uv=False)
            margin = float(sv[-1]) / norm
            margins.append(margin)
            if margin < OBSERVABILITY_TOL:
                v = V[:, i] * scale  # back in the states' units
                v = v / v[np.argmax(np.abs(v))]
                unseen.append((complex(li), {s.name: float(np.real(c)) for s, c in zip(self.model.states, v) if abs(c) > 1e-9}))
        return Observability(observable=not unseen, margin=min(margins) if margins else np.inf, unseen=tuple(unseen),
                             A=A, C=C, sensors=self.names)

    def require_observable(self, op: OperatingPoint, theta: Mapping[Any, float] | None = None) -> "Observability":
        """:meth:`observability`, raising :class:`~robustiol.errors.InvalidInput` when a mode is unseen."""
        obs = self.observability(op, theta)
        if not obs.observable:
            modes = "; ".join(f"λ = {lam.real:.4g}{'' if abs(lam.imag) < 1e-12 else f' {lam.imag:+.4g}j'} along "
                              + ", ".join(f"{k} {v:+.3g}" for k, v in d.items()) for lam, d in obs.unseen)
            raise InvalidInput(f"the sensors {list(self.names)} do not observe the state at the operating point: {modes} "
                               "is not seen by them (PBH test of the linearization). Measure a state that mode moves, "
                               "or leave it out of what is estimated.")
        return obs


@dataclass(frozen=True)
class Observability:
    """The verdict of :meth:`Measurement.observability`.

    Attributes
    ----------
    observable : bool
    margin : float
        min over the eigenvalues λ of A of σ_min([A − λI; C]) / ‖[A; C]‖, states scaled by their
        operating values (0 for an unseen mode; compare with :data:`OBSERVABILITY_TOL`).
    unseen : tuple of (eigenvalue, {state: component})
        The modes the sensors do not see, each with its direction (largest component 1).
    A, C : ndarray
        The linearization the test used, in the model's units.
    sensors : tuple of str
    """

    observable: bool
    margin: float
    unseen: tuple[tuple[complex, dict[str, float]], ...]
    A: np.ndarray
    C: np.ndarray
    sensors: tuple[str, ...]


def _covariance(spec: Any, names: Sequence[str], what: str) -> np.ndarray | None:
    """A (k, k) matrix, a (k,) diagonal, a scalar (times I), or a mapping name → variance."""
    k = len(names)
    if spec is None:
        return None
    if isinstance(spec, Mapping):
        unknown = [str(key) for key in spec if str(key) not in names]
        if unknown:
            raise InvalidInput(f"{what}: {unknown} are none of {list(names)}")
        d = np.zeros(k)
        for key, v in spec.items():
            d[list(names).index(str(key))] = checks.number(v, f"{what}[{key!r}]")
        return np.diag(d)
    try:
        a = np.asarray(spec, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInput(f"{what} must be a number, a ({k},) diagonal, a ({k}, {k}) matrix or a mapping name → variance") from None
    if a.ndim == 0:
        a = float(a) * np.eye(k)
    elif a.shape == (k,):
        a = np.diag(a)
    if a.shape != (k, k) or not np.isfinite(a).all():
        raise InvalidInput(f"{what} must be a number, a ({k},) diagonal or a ({k}, {k}) matrix of finite numbers, "
                           f"got shape {np.shape(spec)}")
    return a


@dataclass(frozen=True)
class EKF:
    """Tuning of the continuous-discrete extended Kalman filter of an output-feedback loop.

    Between the sampling instants the filter integrates the nominal model and
    dP/dt = F P + P Fᵀ + Q; at each instant it takes the measurement with covariance R and
    updates in Joseph form (Simon, *Optimal State Estimation*, 2006, §13.2; the engine's
    ``estimate`` module). Each matrix is a (k, k) array, a (k,) diagonal, a scalar (times I)
    or a mapping state/sensor name → variance; None takes the default of :meth:`resolve`.

    Attributes
    ----------
    Q : (n, n), optional
        Process-noise intensity, in x²/time: how fast the nominal model's error grows.
    R : (q, q), optional
        Measurement-noise covariance, in the sensors' units squared.
    P0 : (n, n), optional
        Covariance of the initial estimate.
    """

    Q: Any = None
    R: Any = None
    P0: Any = None

    def resolve(self, measurement: "Measurement", op: OperatingPoint, *,
                initial_error: Any = None, process_noise: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Q, R, P0) with the defaults filled in.

        With s_k the scale of state k at the operating point (|x_s,k|, at least a thousandth
        of the largest), the defaults are

        * R = diag(σ_j² + Δ_j²/12): each sensor's noise variance plus that of its
          quantization (uniform over a step Δ_j); a sensor with neither gets
          (10⁻⁶ · max(|c_j(x_s)|, 1))², so that R stays positive definite;
        * Q = diag((0.01 s_k)²) + diag(σ_w,k²): the nominal model's error growing like a random
          walk of 1 % of the operating value per √(time unit), plus the plant's process noise
          where it is set (tune Q to the model's uncertainty: it is the filter's one knob for
          how far it trusts the nominal model over the measurements);
        * P0 = diag(max(|e0_k|, 0.01 s_k)²), e0 the initial estimation error.
        """
        M = measurement.model
        n = M.n
        states = [s.name for s in M.states]
        xs = np.asarray(op.x, dtype=float)
        big = float(np.max(np.abs(xs))) if xs.size else 0.0
        scale = np.maximum(np.abs(xs), 1e-3 * big) if big > 0 else np.ones(n)
        e0 = np.zeros(n) if initial_error is None else np.asarray(initial_error, dtype=float)
        sw = np.zeros(n) if process_noise is None else np.asarray(process_noise, dtype=float)
        Q = _covariance(self.Q, states, "EKF Q")
        if Q is None:
            Q = np.diag((0.01 * scale) ** 2 + sw**2)
        P0 = _covariance(self.P0, states, "EKF P0")
        if P0 is None:
            P0 = np.diag(np.maximum(np.abs(e0), 0.01 * scale) ** 2)
        R = _covariance(self.R, measurement.names, "EKF R")
        if R is None:
            subs = {s: float(v) for s, v in zip(M.states, xs)}
            subs.update({c: float(v) for c, v in M.constants.items()})
            c_s = np.array([float(sp.sympify(e).subs(subs)) for e in measurement.c], dtype=float)
            quant = np.array([s.quantum or 0.0 for s in measurement.sensors])
            var = measurement.noise_std**2 + quant**2 / 12.0
            floor = (1e-6 * np.maximum(np.abs(c_s), 1.0)) ** 2
            R = np.diag(np.where(var > 0, var, floor))
        return Q, R, P0


@dataclass(frozen=True)
class HighGainObserver:
    """A high-gain observer for a loop in normal form (Esfandiari & Khalil 1992; Khalil,
    *Nonlinear Systems*, 3rd ed., 2002, §14.5).

    It estimates each output chain's coordinates ẑ_i = (ŷ_i, ŷ_i', …, ŷ_i^(r_i−1)) from the
    measured output y_i:

        dẑ_i,k/dt = ẑ_i,k+1 + (a_i,k/ε^k)(y_i − ẑ_i,1),  k < r_i;
        dẑ_i,r/dt = α_o(x̂) + β_o(x̂) u + (a_i,r/ε^r)(y_i − ẑ_i,1),

    and the controller runs on x̂ = T⁻¹(ẑ). After a transient of order ε (with a peak of order
    ε^(1−r) in the higher derivatives, which input limits cut off) the error of coordinate k is
    O(ε^(r+1−k)) against a bounded model error. It needs Σr_i = n (no zero dynamics: every state
    is a coordinate of z) and the measured signals to be the model's outputs, in order.

    Attributes
    ----------
    eps : float or str
        The gain parameter ε > 0 (in the model's time unit), or the name of a ``scenario`` value
        that is each sample's ε (observer tuning as a Monte Carlo dimension).
    gains : sequence of m sequences, optional
        a_i,1 … a_i,r_i per chain, with s^r + a_1 s^(r−1) + … + a_r Hurwitz; default the binomial
        coefficients (every root of the scaled error dynamics at −1/ε).
    """

    eps: Any = 0.05
    gains: Any = None

    def chain_gains(self, relative_degrees: Sequence[int]) -> np.ndarray:
        """The a_i,k of every coordinate of z (length Σr_i), validated (each chain Hurwitz)."""
        from math import comb

        rd = [int(r) for r in relative_degrees]
        if self.gains is None:
            groups = [[float(comb(r, k)) for k in range(1, r + 1)] for r in rd]
        else:
            try:
                groups = [[float(v) for v in np.atleast_1d(g)] for g in self.gains]
            except (TypeError, ValueError):
                raise InvalidInput("HighGainObserver gains must be one sequence of r_i numbers per output") from None
            if [len(g) for g in groups] != rd:
                raise InvalidInput(f"HighGainObserver gains must have r_i = {rd} entries per output, got "
                                   f"{[len(g) for g in groups]}")
        for i, g in enumerate(groups):
            roots = np.roots([1.0, *g])
            if not (np.isfinite(g).all() and np.all(roots.real < 0)):
                raise InvalidInput(f"HighGainObserver gains of output {i + 1}: s^r + a_1 s^(r−1) + … must be Hurwitz, "
                                   f"its roots are {np.round(roots, 4).tolist()}")
        return np.concatenate([np.asarray(g) for g in groups])
