"""The engine's face: a compiled closed loop bound to run-time numbers, simulated in Rust.

:class:`Simulator` binds a :class:`~robustiol.compile.ClosedLoopTape` to the numbers of one
design — the gain K, set-points, limits, the parameter space — and runs it in the Rust engine:
:meth:`Simulator.simulate` for one trajectory (a :class:`Trajectory`), :meth:`Simulator.sweep`
for many (a :class:`SweepResult`). :class:`SolverOptions` holds the integrator settings every
entry point shares.

What the engine reports is described once, in the Rust core, and read here:

* :data:`STATUS_NAMES` (and :data:`STATUS_DESCRIPTIONS`) — how a trajectory's integration ended
  (``ok`` means it reached the final time with finite states; whether it *passed* is for a
  specification to judge);
* :data:`METRICS` — the per-trajectory metrics, in column order, with :data:`QUADRATURES` (the
  integrals carried as extra integrated states, exact to the integrator's tolerance) and
  :data:`SCALAR_METRICS` (one value per trajectory, the others have one per output or input);
* :data:`METHODS` — the Runge–Kutta tableaus, and the solver defaults of :class:`SolverOptions`.
"""

from __future__ import annotations

import base64
import threading
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import _core, checks
from .compile import PLANT_SUFFIX, ClosedLoopTape, Tape
from .errors import Interrupted, InvalidInput
from .parameters import ParameterSpace, Uncertain
from .signals import CompiledSignals

__all__ = [
    "Simulator",
    "Trajectory",
    "SweepResult",
    "SolverOptions",
    "STATUS_NAMES",
    "METRICS",
    "QUADRATURES",
    "SCALAR_METRICS",
    "METRIC_TABLE",
    "STATE_METRICS",
    "ESTIMATION_METRICS",
    "CODEGEN",
    "METHODS",
    "STATUS_DESCRIPTIONS",
    "CANCELLED",
    "Control",
]

#: Progress counter and cancellation flag of a running sweep (``robustiol._core.Control``):
#: ``control.cancel()`` from any thread (or a signal handler) stops it with the unfinished
#: samples ``cancelled``.
Control = _core.Control

#: Names of the per-trajectory status codes, indexed by code (from the engine).
STATUS_NAMES: tuple[str, ...] = tuple(_core.STATUS_NAMES)
#: What each status means, indexed by code (from the engine).
STATUS_DESCRIPTIONS: tuple[str, ...] = tuple(_core.STATUS_DESCRIPTIONS)
#: The status code of a sample that was not run to its end (an interrupted sweep).
CANCELLED: int = STATUS_NAMES.index("cancelled")
#: Every metric the engine reports, in column order: the engine's table of (name, columns,
#: kind, unit, description); ``columns`` is "output" or "input" (m columns), "state" (n) or
#: "one"; ``kind`` is "integral" (carried as extra states when selected), "running" (updated at
#: every accepted point) or "outcome".
METRIC_TABLE: tuple[tuple[str, str, str, str, str], ...] = tuple(tuple(row) for row in _core.METRICS)  # type: ignore[misc]
#: The metrics' names, in the engine's order (the first column of :data:`METRIC_TABLE`).
METRICS: tuple[str, ...] = tuple(row[0] for row in METRIC_TABLE)
#: The metric integrals the engine can carry as extra integrated states (kind "integral").
QUADRATURES: tuple[str, ...] = tuple(row[0] for row in METRIC_TABLE if row[2] == "integral")
#: The metrics of the estimation error x̂ − x: reported by loops with an estimator only (NaN,
#: and left out of studies, without one).
ESTIMATION_METRICS: frozenset[str] = frozenset({"est_ise", "final_est_err"})
assert ESTIMATION_METRICS <= set(METRICS), "the engine's table names the estimation metrics"
#: What can evaluate the tape in sweeps (``Simulator(codegen=...)``): machine code or the
#: interpreter, bitwise the same results.
CODEGEN: tuple[str, ...] = ("native", "interpreter")
#: Metrics with one value per trajectory (the others have one per output, input or state).
SCALAR_METRICS: frozenset[str] = frozenset(row[0] for row in METRIC_TABLE if row[1] == "one")
#: Metrics with one value per state (the others per output or input, or one).
STATE_METRICS: frozenset[str] = frozenset(row[0] for row in METRIC_TABLE if row[1] == "state")
#: The integration methods (name, adaptive, order, error order, reference) of the engine.
METHODS: tuple[tuple[str, bool, int, int, str], ...] = tuple(tuple(row) for row in _core.METHODS)  # type: ignore[misc]
_DEFAULTS = dict(_core.SOLVER_DEFAULTS)
#: The largest noise seed and study sample index (the engine keys its noise by u64s).
U64_MAX = 2**64 - 1


@dataclass(frozen=True)
class SolverOptions:
    """Integrator settings shared by :meth:`Simulator.simulate`, :meth:`Simulator.sweep`,
    :func:`robustiol.montecarlo` and the searches built on them.

    The defaults are the engine's (``robustiol._core.SOLVER_DEFAULTS``).

    Attributes
    ----------
    method : str
        One of :data:`METHODS`: ``"dopri5"`` (Dormand–Prince 5(4)), ``"tsit5"`` (Tsitouras
        5(4)), ``"bs32"`` (Bogacki–Shampine 3(2)) — adaptive — or ``"rk4"`` (classic RK4,
        fixed step ``dt``).
    rtol, atol : float or tuple of float
        Tolerances of the adaptive method, one value or one per state (integral and metric
        states use the smallest).
    dt : float or None
        Step of a fixed-step method.
    first_step : float or None
        First step of an adaptive method (None: Hairer's starting-step heuristic).
    max_steps : int
        Attempted steps per trajectory before it ends with status ``step_limit``.
    """

    method: str = str(_DEFAULTS["method"])
    rtol: Any = float(_DEFAULTS["rtol"])
    atol: Any = float(_DEFAULTS["atol"])
    dt: float | None = None
    first_step: float | None = None
    max_steps: int = int(_DEFAULTS["max_steps"])

    def __post_init__(self) -> None:
        adaptive = {row[0]: row[1] for row in METHODS}
        if not isinstance(self.method, str) or self.method not in adaptive:
            raise InvalidInput(f"method must be one of {list(adaptive)}, got {self.method!r}")
        object.__setattr__(self, "max_steps", checks.integer(self.max_steps, "max_steps", minimum=1, maximum=2**63 - 1))
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if np.ndim(v) == 0:
                object.__setattr__(self, name, checks.number(v, name, positive=True))
            else:
                try:
                    a = np.asarray(v, dtype=np.float64)
                except (TypeError, ValueError):
                    raise InvalidInput(f"{name} must be a positive number or a 1-d array of them, got {v!r}") from None
                if a.ndim != 1 or a.size == 0 or not (np.isfinite(a) & (a > 0)).all():
                    raise InvalidInput(f"{name} must be a positive number or a 1-d array of them (one per state), got {v!r}")
                object.__setattr__(self, name, tuple(float(x) for x in a))
        if self.dt is not None:
            object.__setattr__(self, "dt", checks.number(self.dt, "dt", positive=True))
            if adaptive[self.method]:
                raise InvalidInput(
                    f"dt is the step of a fixed-step method; method {self.method!r} is adaptive (it chooses its steps "
                    "from rtol/atol): leave dt out, or choose method='rk4'"
                )
        elif not adaptive[self.method]:
            raise InvalidInput(f"method {self.method!r} has a fixed step: give dt (the step, in the model's time unit)")
        if self.first_step is not None:
            object.__setattr__(self, "first_step", checks.number(self.first_step, "first_step", positive=True))
            if not adaptive[self.method]:
                raise InvalidInput(f"first_step is for an adaptive method; method {self.method!r} steps by dt: leave it out")

    @classmethod
    def resolve(
        cls,
        solver: "SolverOptions | None" = None,
        *,
        method: str | None = None,
        rtol: Any = None,
        atol: Any = None,
        dt: float | None = None,
        first_step: float | None = None,
        max_steps: int | None = None,
    ) -> "SolverOptions":
        """``solver`` (default: the defaults) with every argument that is not None replacing
        its field."""
        base = solver if solver is not None else cls()
        if not isinstance(base, SolverOptions):
            raise InvalidInput(f"solver must be a robustiol.SolverOptions, got {type(base).__name__}")
        given = dict(method=method, rtol=rtol, atol=atol, dt=dt, first_step=first_step, max_steps=max_steps)
        return replace(base, **{k: v for k, v in given.items() if v is not None})

    def engine_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of the engine's ``simulate`` and ``sweep``."""
        return dict(
            method=str(self.method),
            rtol=_tol(self.rtol),
            atol=_tol(self.atol),
            dt=self.dt,
            first_step=self.first_step,
            max_steps=int(self.max_steps),
        )

    def as_settings(self) -> dict[str, Any]:
        """The JSON form recorded in a study's settings (``first_step`` only when set)."""
        out: dict[str, Any] = dict(
            method=str(self.method),
            rtol=[float(v) for v in np.asarray(self.rtol, dtype=np.float64).reshape(-1)] if np.ndim(self.rtol) else float(self.rtol),
            atol=[float(v) for v in np.asarray(self.atol, dtype=np.float64).reshape(-1)] if np.ndim(self.atol) else float(self.atol),
            dt=None if self.dt is None else float(self.dt),
            max_steps=int(self.max_steps),
        )
        if self.first_step is not None:
            out["first_step"] = float(self.first_step)
        return out

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> "SolverOptions":
        """The options a study's ``settings`` record (defaults for keys not there)."""
        keys = ("method", "rtol", "atol", "dt", "first_step", "max_steps")
        return cls.resolve(**{k: settings.get(k) for k in keys})


def _tol(v: Any) -> Any:
    if np.ndim(v) == 0:
        return float(v)
    return np.ascontiguousarray(np.asarray(v, dtype=np.float64).reshape(-1))


def _vector(x: Any, length: int, name: str, *, allow_inf: bool = False) -> np.ndarray:
    """A (length,) float64 vector, shape exact (a scalar is refused, not repeated)."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric: {exc}") from None
    if a.shape != (length,):
        raise InvalidInput(f"{name} must have shape ({length},), got {a.shape}")
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if bad.any():
        raise InvalidInput(f"{name} has non-finite entries at {np.flatnonzero(bad).tolist()}")
    return np.ascontiguousarray(a)


def _matrix(x: Any, rows: int, cols: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric: {exc}") from None
    if a.shape != (rows, cols):
        raise InvalidInput(f"{name} must have shape ({rows}, {cols}), got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInput(f"{name} has non-finite entries")
    return np.ascontiguousarray(a)


@dataclass
class Trajectory:
    """One simulated trajectory on a time grid (rows are times; NaN after an early stop).

    Attributes
    ----------
    t : (T,) ndarray
    x : (T, n) ndarray
        States.
    y : (T, m) ndarray
        Outputs h(x).
    u : (T, m) ndarray
        The controller's inputs (after limits; an input disturbance is added at the plant,
        not here).
    v : (T, m) ndarray
        Outer-loop inputs.
    z : (T, r) ndarray
        Normal-form coordinates.
    xi : (T, m or 0) ndarray
        Integral states.
    y_ref : (T, m) ndarray or None
        The reference y_ref(t) (the set-point where no signal moves it).
    x_hat : (T, n) ndarray or None
        With an estimator: the estimate x̂ the controller runs on (at a sampling instant the
        estimate after that instant's measurement, the one the input held from there is
        computed from; at the final time the filter's prediction).
    P : (T, n, n) ndarray or None
        With an estimator: the filter's covariance, likewise.
    status : str
        One of :data:`STATUS_NAMES`.
    metrics : dict of str → float or (m,) ndarray
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    z: np.ndarray
    xi: np.ndarray
    status: str
    metrics: dict[str, Any]
    y_ref: np.ndarray | None = None
    x_hat: np.ndarray | None = None
    P: np.ndarray | None = None

    def plot(self, *, ax: Any = None, inputs: bool = True, labels: Sequence[str] | None = None) -> Any:
        """Plots the outputs (and inputs) against time with matplotlib (imported here); a
        reference y_ref(t) that moves is drawn dashed under its output.

        Parameters
        ----------
        ax : matplotlib Axes or sequence of Axes, optional
            Where to draw (one per output, then one per input); new ones by default.
        inputs : bool
            Also plot the plant inputs u.
        labels : sequence of str, optional
            Names of the outputs then the inputs.

        Returns
        -------
        matplotlib Figure
        """
        try:
            import matplotlib.pyplot as plt
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("Trajectory.plot needs matplotlib: pip install matplotlib") from None
        m = self.y.shape[1]
        k = m + (self.u.shape[1] if inputs else 0)
        axes: list[Any]
        if ax is None:
            fig, grid = plt.subplots(k, 1, sharex=True, figsize=(6, 1.8 * k), squeeze=False)
            axes = list(grid[:, 0])
        else:
            axes = list(np.ravel(ax))
            fig = axes[0].figure
        names = list(labels) if labels is not None else [f"y{i + 1}" for i in range(m)] + [
            f"u{j + 1}" for j in range(self.u.shape[1])
        ]
        series = [self.y[:, i] for i in range(m)] + ([self.u[:, j] for j in range(self.u.shape[1])] if inputs else [])
        for i, (a, data, name) in enumerate(zip(axes, series, names)):
            a.plot(self.t, data)
            # A reference that moves is drawn dashed under its output.
            if i < m and self.y_ref is not None and np.ptp(self.y_ref[:, i]) > 0:
                a.plot(self.t, self.y_ref[:, i], "--", color="0.5", lw=1.0, label="reference")
            a.set_ylabel(name)
        axes[min(len(axes), len(series)) - 1].set_xlabel("t")
        if self.status != "ok":
            axes[0].set_title(f"status: {self.status}")
        return fig


@dataclass
class SweepResult:
    """Per-sample results of :meth:`Simulator.sweep`.

    Attributes
    ----------
    status : (N,) uint8 ndarray
        Status codes; names in :data:`STATUS_NAMES`.
    metrics : dict of str → (N,) or (N, m) ndarray
        ``ise``, ``iae`` (per output), ``effort``, ``max_dev``, ``final_dev``,
        ``settling_time`` (per output), ``max_abs_u`` (per input), ``t_end``, ``steps``,
        ``rejected``, ``nfev`` (:data:`METRICS`).
    """

    status: np.ndarray
    metrics: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.status.shape[0])

    def status_counts(self) -> dict[str, int]:
        """Number of samples per status name."""
        counts = np.bincount(self.status, minlength=len(STATUS_NAMES))
        return {name: int(c) for name, c in zip(STATUS_NAMES, counts) if c}

    def fraction_ok(self) -> float:
        """Fraction of samples with status ``ok`` (NaN for an empty sweep)."""
        return float(np.mean(self.status == 0)) if self.n else float("nan")


def split_metrics(columns: Sequence[tuple[str, int]], row: np.ndarray) -> dict[str, np.ndarray]:
    """The engine's metric row(s) (..., width) cut into named blocks per :data:`METRICS`:
    (...,) for :data:`SCALAR_METRICS`, (..., width) for the others."""
    out: dict[str, np.ndarray] = {}
    c = 0
    for name, width in columns:
        block = row[..., c : c + width]
        out[name] = block[..., 0] if width == 1 and name in SCALAR_METRICS else block
        c += width
    return out


def _quadratures(names: Any) -> tuple[str, ...]:
    if isinstance(names, str):
        names = [names]
    out = [str(q) for q in names]
    bad = [q for q in out if q not in QUADRATURES]
    if bad:
        raise InvalidInput(f"unknown quadratures {bad}; choose from {list(QUADRATURES)}")
    return tuple(out)


def _times(t: Any) -> np.ndarray:
    """The output grid of :meth:`Simulator.simulate`, checked with messages that name ``t``."""
    try:
        tv = np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"t must be a sequence of times: {exc}") from None
    if tv.ndim != 1:
        raise InvalidInput(f"t must be a 1-d array of times (T,), got shape {tv.shape}")
    if tv.size == 0:
        raise InvalidInput("t must hold at least one time (the integration runs from 0 to t[-1])")
    if not np.isfinite(tv).all():
        raise InvalidInput(f"t has non-finite entries at {np.flatnonzero(~np.isfinite(tv)).tolist()}")
    if (np.diff(tv) < 0).any():
        i = int(np.flatnonzero(np.diff(tv) < 0)[0])
        raise InvalidInput(f"t must be sorted: t[{i}] = {tv[i]} > t[{i + 1}] = {tv[i + 1]}")
    if tv[0] < 0:
        raise InvalidInput(f"t must start at or after 0 (the integration starts at t = 0), got t[0] = {tv[0]}")
    if tv[-1] <= 0:
        raise InvalidInput(f"t[-1] is the final time and must be > 0, got {tv[-1]}")
    return np.ascontiguousarray(tv)


class Simulator:
    """A :class:`~robustiol.compile.ClosedLoopTape` bound to run-time numbers, ready for the engine.

    Parameters
    ----------
    compiled : ClosedLoopTape
    K : (m, r) array_like
        Outer gain, v = K (z − z_ref) (+ K_i ξ).
    z_ref : (r,) array_like
        Set-point of the normal-form coordinates.
    y_ref : (m,) array_like
        Output set-point (metrics, integral action).
    u_ref : (m,) array_like
        Steady-state input (control effort ∫‖u − u_ref‖² dt).
    theta_nominal : (p,) array_like, optional
        Nominal parameter values, used when ``theta`` is not given (default: those of
        ``parameters``, else 0).
    parameters : ParameterSpace, optional
        The parameters' names, θ_o and box (a :class:`~robustiol.ClosedLoop` passes its model's);
        studies take their default box from it.
    Ki : (m, m) array_like, optional
        Integral gain on ξ̇ = y − y_ref.
    u_min, u_max : (m,) array_like, optional
        Input limits (saturation).
    sample_time : float or str, optional
        Sampled-data control: the controller (inner loop, outer gain, limits) runs every T_s
        from the state at t0 + k·T_s and holds its input in between (zero-order hold); the
        plant is integrated continuously, each step ending at the sampling instants and the
        step control restarting there. A str names a scenario value of ``signals`` that is
        each sample's T_s (a Monte Carlo dimension). None (default): continuous control.
    delay : bool
        With ``sample_time``: one sample of computation delay (the input computed at t_k is
        applied from t_(k+1); the first interval applies the one computed at t0).
    discrete_integral : bool
        With ``sample_time`` and ``Ki``: the controller's integrator is discrete, as in a
        digital controller — ξ_(k+1) = ξ_k + T_s (e_k + K_aw (u_k − û_k)) at each sampling
        instant (forward Euler, e_k = y(t_k) − y_ref(t_k)), held in between. False (default):
        ξ̇ = e integrated continuously (an analog integrator).
    K_aw : (m, m) array_like, optional
        Anti-windup by back-calculation: ξ̇ = y − y_ref + K_aw (u − û), û the input before the
        limits and u after (zero while none is at a limit), so the integrators follow what the
        actuators deliver instead of winding up. :class:`robustiol.ClosedLoop` sets it from the
        design (``anti_windup=``); None integrates y − y_ref regardless.
    x_min, x_max : (n,) array_like, optional
        State box: leaving it ends a trajectory with status ``left_box``.
    settle_rel : float
        Settling band relative to the initial deviation (default 2 %).
    settle_abs : float or (m,) array_like
        Absolute floor of the settling band, in output units.
    constants : mapping str → float, optional
        Overrides of the tape's constant values.
    quadratures : iterable of {"ise", "iae", "effort"}, optional
        The metric integrals carried as extra integrated states (default all three). Those
        left out are reported as NaN and cost nothing; they take part in error control when
        carried, so the step sequence depends on this choice.
    signals : CompiledSignals, optional
        References, disturbances and drift as functions of time (:mod:`robustiol.signals`;
        :class:`robustiol.ClosedLoop` builds them). Their scenario values are columns of θ
        after the tape's parameters: ``parameters`` then covers both.
    estimator : mapping, optional
        Output feedback through a continuous-discrete extended Kalman filter (a tape compiled
        with ``sensors``, a ``sample_time``; :class:`robustiol.ClosedLoop` builds it from a
        :class:`~robustiol.measurement.Measurement`): the controller runs on the estimate x̂,
        the plant on x. Keys: ``sigma``, ``quantum``, ``tau`` (q,) — the plant's measurement
        noise standard deviations, quantization steps and sensor time constants (0: none);
        ``R`` (q, q), ``Q`` (n, n), ``P0`` (n, n) — the filter's measurement-noise covariance,
        process-noise intensity and initial covariance; ``x0_error`` (n,) — x̂(0) = x0 +
        x0_error; ``process_sigma`` (n,) — the plant's process noise, σ per √time (0: none);
        ``seed`` (int ≥ 0) — of the counter-based noise; ``error_scale``, ``noise_scale`` —
        names of scenario values that scale x0_error and the plant's noise per sample (or None);
        ``high_gain`` — instead of the EKF, a high-gain observer on the normal-form coordinates
        (a tape compiled with ``z_inverse``; R, Q, P0 then unused): a mapping of ``chains`` (the
        r_i), ``gains`` (Σr_i,) and ``eps`` (a number, or a scenario value's name). Without a
        ``sample_time`` only a high-gain observer on noise-free sensors runs (continuously).
    codegen : {"native", "interpreter"}, optional
        What evaluates the compiled tape in sweeps and studies: machine code generated when the
        simulator is built (``"native"``, the default unless the environment sets
        ``ROBUSTIOL_CODEGEN=interpreter``) or the engine's interpreter. Both give bitwise the same
        results; where machine code cannot be generated the interpreter runs (see
        :attr:`codegen`). Single trajectories (:meth:`simulate`) are always interpreted.

    Attributes
    ----------
    compiled : ClosedLoopTape
    parameters : ParameterSpace
    K, z_ref, y_ref, u_ref, theta_nominal, Ki, constants : ndarray
        The validated numbers.
    quadratures : tuple of str
    arguments : dict
        The keyword arguments as given (what the simulator is rebuilt from, and what its
        fingerprint hashes).
    """

    def __init__(
        self,
        compiled: ClosedLoopTape,
        K: Any,
        *,
        z_ref: Any,
        y_ref: Any,
        u_ref: Any,
        theta_nominal: Any = None,
        parameters: ParameterSpace | None = None,
        Ki: Any = None,
        u_min: Any = None,
        u_max: Any = None,
        x_min: Any = None,
        x_max: Any = None,
        settle_rel: float = 0.02,
        settle_abs: Any = 0.0,
        constants: Mapping[str, float] | None = None,
        quadratures: Sequence[str] = QUADRATURES,
        K_aw: Any = None,
        sample_time: Any = None,
        delay: bool = False,
        signals: CompiledSignals | None = None,
        discrete_integral: bool = False,
        estimator: Mapping[str, Any] | None = None,
        codegen: str | None = None,
    ):
        c = compiled
        if codegen is not None and codegen not in CODEGEN:
            raise InvalidInput(f"codegen must be one of {list(CODEGEN)} (or None: the default), got {codegen!r}")
        self.arguments: dict[str, Any] = dict(
            K=K, z_ref=z_ref, y_ref=y_ref, u_ref=u_ref, theta_nominal=theta_nominal, parameters=parameters, Ki=Ki,
            u_min=u_min, u_max=u_max, x_min=x_min, x_max=x_max, settle_rel=settle_rel,
            settle_abs=settle_abs, constants=dict(constants or {}), quadratures=tuple(quadratures),
            K_aw=K_aw, sample_time=sample_time, delay=delay, signals=signals, discrete_integral=discrete_integral,
            estimator=None if estimator is None else dict(estimator), codegen=codegen,
        )
        if signals is not None and not isinstance(signals, CompiledSignals):
            raise InvalidInput(f"signals must be robustiol.signals.CompiledSignals, got {type(signals).__name__}")
        self.signals = signals
        self.compiled = c
        self.K = _matrix(K, c.m, c.r, "K")
        self.z_ref = _vector(z_ref, c.r, "z_ref")
        self.y_ref = _vector(y_ref, c.m, "y_ref")
        self.u_ref = _vector(u_ref, c.m, "u_ref")
        if parameters is not None:
            if not isinstance(parameters, ParameterSpace) or parameters.names != tuple(c.parameters):
                got = parameters.names if isinstance(parameters, ParameterSpace) else type(parameters).__name__
                raise InvalidInput(f"parameters must be a ParameterSpace over the tape's {list(c.parameters)}, got {got}")
            if theta_nominal is not None:
                raise InvalidInput("give theta_nominal or parameters (which holds θ_o), not both")
            self.parameters = parameters
        else:
            nominal = np.zeros(c.p) if theta_nominal is None else _vector(theta_nominal, c.p, "theta_nominal")
            self.parameters = ParameterSpace.from_names(c.parameters, nominal)
        if signals is not None and signals.scenario:
            self.parameters = _with_scenario(self.parameters, signals)
        self.theta_nominal = self.parameters.nominal.copy()
        self.Ki = None if Ki is None else _matrix(Ki, c.m, c.m, "Ki")
        self._limits: dict[str, np.ndarray | None] = {}
        for name, val, length in (("u_min", u_min, c.m), ("u_max", u_max, c.m), ("x_min", x_min, c.n), ("x_max", x_max, c.n)):
            self._limits[name] = None if val is None else _vector(val, length, name, allow_inf=True)
        values = dict(zip(c.constants, c.constant_values))
        for key, val in (constants or {}).items():
            if key not in values:
                raise InvalidInput(f"unknown constant {key!r}; the tape's constants are {list(values)}")
            values[key] = float(val)
            if key + PLANT_SUFFIX in values and key + PLANT_SUFFIX not in (constants or {}):
                values[key + PLANT_SUFFIX] = float(val)  # the plant's copy follows its constant
        self.constants = _vector([values[k] for k in c.constants], len(c.constants), "constants")
        self.settle_rel = float(settle_rel)
        self._settle_abs = settle_abs if np.ndim(settle_abs) == 0 else _vector(settle_abs, c.m, "settle_abs")
        self.quadratures = _quadratures(quadratures)
        self.K_aw = None if K_aw is None else _matrix(K_aw, c.m, c.m, "K_aw")
        if isinstance(sample_time, str):
            if signals is None or sample_time not in signals.scenario:
                raise InvalidInput(f"sample_time={sample_time!r} names no scenario value of signals=")
            if signals.sample_time != sample_time:
                raise InvalidInput(f"sample_time={sample_time!r}: signals were built with sample_time={signals.sample_time!r}")
            low = signals.scenario[sample_time].low
            if not low > 0:
                raise InvalidInput(f"the sample time {sample_time!r} must be > 0 over its range, its low end is {low}")
            self.sample_time: float | str | None = sample_time
        else:
            self.sample_time = None if sample_time is None else checks.number(sample_time, "sample_time", positive=True)
            if signals is not None and signals.sample_time is not None:
                raise InvalidInput(f"signals name {signals.sample_time!r} the sample time: pass sample_time={signals.sample_time!r}")
        self.delay = checks.flag(delay, "delay")
        if self.delay and self.sample_time is None:
            raise InvalidInput("delay=True needs a sample_time (the delay is one sample)")
        self.discrete_integral = checks.flag(discrete_integral, "discrete_integral")
        if self.discrete_integral and (self.sample_time is None or self.Ki is None):
            raise InvalidInput("discrete_integral=True needs a sample_time and integral action (Ki): it is the "
                               "sampled controller's integrator")
        self.estimator = None if estimator is None else self._estimator(estimator)
        self._engine = self._build_engine(self.quadratures)
        self._columns = list(self._engine.metric_columns)

    @property
    def carried(self) -> tuple[str, ...]:
        """The metric integrals actually carried: :attr:`quadratures`, less the estimation
        error's without an estimator."""
        return tuple(q for q in self.quadratures if self.estimator is not None or q not in ESTIMATION_METRICS)

    def _estimator(self, spec: Mapping[str, Any]) -> dict[str, Any]:
        """The validated ``estimator`` mapping, as the engine takes it."""
        c = self.compiled
        if c.sensor_tape is None:
            raise InvalidInput("estimator= needs a tape compiled with sensors (compile_closed_loop(..., sensors=...)); "
                               "robustiol.ClosedLoop(..., measurement=...) builds one")
        if not isinstance(spec, Mapping):
            raise InvalidInput(f"estimator must be a mapping, got {type(spec).__name__}")
        high_gain = spec.get("high_gain")
        if (high_gain is not None) != (c.observer == "high_gain"):
            raise InvalidInput(f"the tape was compiled for the {c.observer or 'full-state'} estimator, but estimator= "
                               f"{'is' if high_gain is not None else 'is not'} a high-gain observer's")
        if self.sample_time is None and high_gain is None:
            raise InvalidInput("an estimator needs a sample_time: the filter measures at the sampling instants")
        keys = {"sigma", "quantum", "tau", "R", "Q", "P0", "x0_error", "process_sigma", "seed", "error_scale", "noise_scale",
                "high_gain"}
        unknown = set(spec) - keys
        if unknown:
            raise InvalidInput(f"estimator: unknown keys {sorted(unknown)}; the keys are {sorted(keys)}")
        q, n = c.q, c.n
        zeros_q, zeros_n = np.zeros(q), np.zeros(n)
        out: dict[str, Any] = {"q": q, "sensor": c.sensor_tape.program}
        for key, length, default in (("sigma", q, zeros_q), ("quantum", q, zeros_q), ("tau", q, zeros_q),
                                     ("x0_error", n, zeros_n), ("process_sigma", n, zeros_n)):
            v = _vector(spec.get(key, default), length, f"estimator {key}")
            if key != "x0_error" and (v < 0).any():
                raise InvalidInput(f"estimator {key} must be >= 0, got {v.tolist()}")
            out[key] = v
        for key, size in (("R", q), ("Q", n), ("P0", n)):
            if high_gain is not None:
                out[key] = None
                continue
            if key not in spec:
                raise InvalidInput(f"estimator: {key} ({size}×{size}) is required")
            out[key] = _matrix(spec[key], size, size, f"estimator {key}")
        out["seed"] = checks.integer(spec.get("seed", 0), "estimator seed", minimum=0, maximum=U64_MAX)
        scen = list(self.signals.scenario) if self.signals is not None else []
        for key, col in (("error_scale", "error_column"), ("noise_scale", "noise_column")):
            name = spec.get(key)
            if name is None:
                out[col] = None
            elif name not in scen:
                raise InvalidInput(f"estimator {key}={name!r} names no scenario value (they are {scen})")
            else:
                out[col] = scen.index(name)
        out["high_gain"] = None
        if high_gain is not None:
            if self.sample_time is None and any(np.any(out[k] != 0) for k in ("sigma", "quantum", "process_sigma")):
                raise InvalidInput("a high-gain observer in a continuous loop (no sample_time) needs noise-free, "
                                   "unquantized sensors and no process noise: noise is drawn at sampling instants")
            eps = high_gain["eps"]
            hg = {"chains": [int(r) for r in high_gain["chains"]], "gains": _vector(high_gain["gains"], n, "observer gains"),
                  "eps_column": None}
            if isinstance(eps, str):
                if eps not in scen:
                    raise InvalidInput(f"HighGainObserver eps={eps!r} names no scenario value (they are {scen})")
                hg["eps_column"] = scen.index(eps)
                low = self.signals.scenario[eps].low  # type: ignore[union-attr]
                if not low > 0:
                    raise InvalidInput(f"the observer's ε {eps!r} must be > 0 over its range, its low end is {low}")
                hg["eps"] = float(self.signals.scenario[eps].nominal)  # type: ignore[union-attr]
            else:
                hg["eps"] = checks.number(eps, "HighGainObserver eps", positive=True)
            out["high_gain"] = hg
        return out

    def _build_engine(self, quadratures: Sequence[str]) -> _core.ClosedLoopEngine:
        c = self.compiled
        return _core.ClosedLoopEngine(
            c.tape.program,
            n=c.n,
            m=c.m,
            p=c.p,
            r=c.r,
            constants=self.constants,
            k=self.K,
            z_ref=self.z_ref,
            y_ref=self.y_ref,
            u_ref=self.u_ref,
            ki=self.Ki,
            settle_rel=self.settle_rel,
            settle_abs=self._settle_abs,
            quadratures=list(quadratures),
            kaw=self.K_aw,
            sample_time=self.sample_time if not isinstance(self.sample_time, str) else None,
            delay=self.delay,
            discrete_integral=self.discrete_integral,
            signals=None if self.signals is None else self.signals.engine_dict(),
            estimator=self.estimator,
            codegen=self.arguments.get("codegen"),
            **self._limits,
        )

    def with_quadratures(self, quadratures: Sequence[str]) -> "Simulator":
        """The same simulator carrying other metric integrals (the validated numbers are
        shared, not checked again)."""
        return self.with_settings(quadratures=quadratures)

    def with_settings(self, *, quadratures: Sequence[str] | None = None, settle_rel: float | None = None,
                      settle_abs: Any = None) -> "Simulator":
        """The same simulator with other carried integrals and/or another settling band (the
        other validated numbers are shared, not checked again); ``self`` when nothing changes.

        Parameters
        ----------
        quadratures : iterable of str, optional
        settle_rel : float, optional
        settle_abs : float or (m,) array_like, optional
        """
        q = self.quadratures if quadratures is None else _quadratures(quadratures)
        rel = self.settle_rel if settle_rel is None else float(settle_rel)
        if settle_abs is None:
            band_abs = self._settle_abs
        else:
            band_abs = settle_abs if np.ndim(settle_abs) == 0 else _vector(settle_abs, self.compiled.m, "settle_abs")
        same_abs = np.array_equal(np.asarray(band_abs, dtype=float), np.asarray(self._settle_abs, dtype=float))
        if q == self.quadratures and rel == self.settle_rel and same_abs:
            return self
        other = object.__new__(Simulator)
        other.__dict__.update(self.__dict__)
        other.arguments = dict(self.arguments, quadratures=q, settle_rel=rel, settle_abs=band_abs)
        other.quadratures, other.settle_rel, other._settle_abs = q, rel, band_abs
        other._engine = other._build_engine(q)
        other._columns = list(other._engine.metric_columns)
        return other

    def __reduce__(self) -> tuple[Any, ...]:
        # Plain data travels (to Dask workers, say); the engine object is rebuilt there.
        return (_rebuild_simulator, (self.compiled, self.arguments))

    def save(self, path: Any) -> None:
        """Writes the simulator to a JSON file (format ``robustiol.simulator``, version 1).

        The file holds the compiled closed loop — the tape in the engine's byte format
        (base64) with its slot and output names, n, m, p, r and the default constants — and
        every setting this simulator was built with: K, z_ref, y_ref, u_ref, θ_o (as
        ``theta_nominal``: a :class:`~robustiol.parameters.ParameterSpace`'s box is not
        saved), K_i, K_aw, the limits (±inf written as the strings ``"inf"``, ``"-inf"``), the
        settling band, the constants, the carried integrals, T_s, the delay and the code path —
        and, for a loop with references, disturbances or drift, its signals (``"signals"``: the
        expressions' program of t in base64, the piecewise polynomials, the channels, the
        breaks and the scenario values with their ranges). Loops on measured outputs (sensors,
        an estimator) are not saved yet (an error says so).
        """
        c = self.compiled
        if c.sensor_tape is not None or c.observer or self.arguments.get("estimator"):
            raise InvalidInput("Simulator.save does not save loops on measured outputs (sensors, an estimator) yet")
        a = self.arguments
        doc = {
            "format": SIMULATOR_FORMAT,
            "version": SIMULATOR_VERSION,
            "compiled": {
                "tape": base64.b64encode(c.tape.to_bytes()).decode("ascii"),
                "slots": list(c.tape.slots), "outputs": list(c.tape.outputs),
                "n": c.n, "m": c.m, "p": c.p, "r": c.r,
                "states": list(c.states), "parameters": list(c.parameters), "constants": list(c.constants),
                "constant_values": [float(v) for v in c.constant_values],
            },
            "settings": {
                "K": _json_array(self.K), "z_ref": _json_array(self.z_ref), "y_ref": _json_array(self.y_ref),
                "u_ref": _json_array(self.u_ref), "theta_nominal": _json_array(self.theta_nominal[:c.p]),  # the scenario's come with the signals
                "Ki": _json_array(self.Ki), "K_aw": _json_array(self.K_aw),
                **{k: _json_array(self._limits[k]) for k in ("u_min", "u_max", "x_min", "x_max")},
                "settle_rel": float(self.settle_rel), "settle_abs": _json_array(self._settle_abs),
                "constants": {k: float(v) for k, v in zip(c.constants, self.constants)},
                "quadratures": list(self.quadratures),
                "sample_time": (a["sample_time"] if isinstance(a.get("sample_time"), str)  # a scenario value's name
                                else _json_array(a.get("sample_time"))),
                "delay": bool(a.get("delay")),
                "discrete_integral": bool(a.get("discrete_integral")), "codegen": a.get("codegen"),
            },
        }
        if self.signals is not None:
            doc["signals"] = _signals_to_json(self.signals)
        checks.write_json_file(path, doc)

    @classmethod
    def load(cls, path: Any) -> "Simulator":
        """Reads a simulator :meth:`save` wrote. The tape is validated by the engine as any
        program it is handed (opcodes, indices, read-before-write), and the settings as the
        constructor validates them, so a corrupted or edited file gets an error, never a crash.

        Raises
        ------
        InvalidInput
            Not a robustiol simulator file, another version, missing or unknown entries, or
            settings the constructor refuses.
        InvalidProgram
            A tape the engine refuses.
        """
        doc = checks.read_json_file(path, "simulator", SIMULATOR_FORMAT, SIMULATOR_VERSION)
        if set(doc) - {"signals"} != {"format", "version", "compiled", "settings"}:
            raise InvalidInput(f"{path}: a simulator file has the keys format, version, compiled, settings (and "
                               f"signals); got {sorted(doc)}")
        comp, sett = doc["compiled"], doc["settings"]
        want_c = {"tape", "slots", "outputs", "n", "m", "p", "r", "states", "parameters", "constants", "constant_values"}
        want_s = {"K", "z_ref", "y_ref", "u_ref", "theta_nominal", "Ki", "K_aw", "u_min", "u_max", "x_min", "x_max",
                  "settle_rel", "settle_abs", "constants", "quadratures", "sample_time", "delay", "discrete_integral",
                  "codegen"}
        for what, d, want in (("compiled", comp, want_c), ("settings", sett, want_s)):
            if not isinstance(d, dict) or set(d) != want:
                got = sorted(d) if isinstance(d, dict) else type(d).__name__
                raise InvalidInput(f"{path}: {what} must have exactly the keys {sorted(want)}, got {got}")
        code = _base64(comp["tape"], "compiled.tape", path)
        for key in ("n", "m", "p", "r"):
            if isinstance(comp[key], bool) or not isinstance(comp[key], int):
                raise InvalidInput(f"{path}: compiled.{key} must be an integer, got {comp[key]!r}")
        for key in ("slots", "outputs", "states", "parameters", "constants"):
            if not (isinstance(comp[key], list) and all(isinstance(v, str) for v in comp[key])):
                raise InvalidInput(f"{path}: compiled.{key} must be a list of strings")
        tape = Tape.from_bytes(code, comp["slots"], comp["outputs"])
        compiled = ClosedLoopTape(
            tape=tape, n=comp["n"], m=comp["m"], p=comp["p"], r=comp["r"], states=tuple(comp["states"]),
            parameters=tuple(comp["parameters"]), constants=tuple(comp["constants"]),
            constant_values=tuple(np.atleast_1d(_from_json(comp["constant_values"] or [], "compiled.constant_values",
                                                            path)).tolist()),
        )
        if tape.n_slots != compiled.n + compiled.p + len(compiled.constants) or tape.n_outputs != (
            compiled.n + compiled.n * compiled.m + 2 * compiled.m + compiled.m * compiled.m + compiled.r
        ):
            raise InvalidInput(f"{path}: the tape's {tape.n_slots} slots and {tape.n_outputs} outputs do not fit "
                               f"n = {compiled.n}, m = {compiled.m}, p = {compiled.p}, r = {compiled.r}")
        kw = {k: _from_json(sett[k], f"settings.{k}", path) for k in want_s - {"constants", "quadratures", "delay",
                                                                               "discrete_integral", "codegen", "sample_time"}}
        if not isinstance(sett["constants"], dict):
            raise InvalidInput(f"{path}: settings.constants must be an object name → value")
        signals = _signals_from_json(doc["signals"], path) if "signals" in doc else None
        sample_time = sett["sample_time"]  # a number, or a scenario value's name
        kw["sample_time"] = sample_time if isinstance(sample_time, str) else _from_json(sample_time, "settings.sample_time", path)
        return cls(compiled, constants=sett["constants"], quadratures=sett["quadratures"], delay=bool(sett["delay"]),
                   discrete_integral=bool(sett["discrete_integral"]), codegen=sett["codegen"], signals=signals, **kw)

    @property
    def engine(self) -> _core.ClosedLoopEngine:
        """The engine object (for advanced use)."""
        return self._engine

    @property
    def codegen(self) -> str:
        """What runs the tape in sweeps: ``"native"`` (machine code) or ``"interpreter"``
        (asked for, or where machine code could not be generated: then
        ``engine.codegen_error`` says why)."""
        return self._engine.codegen

    @property
    def metric_widths(self) -> dict[str, int]:
        """Columns of each metric in the engine's rows (1 or the number of outputs/inputs)."""
        return dict(self._columns)

    def simulate(
        self,
        x0: Any,
        t: Any,
        theta: Any = None,
        *,
        method: str | None = None,
        rtol: Any = None,
        atol: Any = None,
        dt: float | None = None,
        first_step: float | None = None,
        max_steps: int | None = None,
        solver: SolverOptions | None = None,
        allow_outside_box: bool = False,
        sample: int = 0,
    ) -> Trajectory:
        """Simulates one trajectory.

        Parameters
        ----------
        x0 : (n,) array_like
            Initial state.
        t : (T,) array_like
            Output times, sorted, starting at or after 0 (the integration starts at t = 0
            and ends at ``t[-1]``).
        theta : (p,) array_like or mapping parameter (Symbol or name) → value, optional
            Physical parameter values (default nominal; see :class:`~robustiol.parameters.ParameterSpace`).
        method : {"dopri5", "tsit5", "bs32", "rk4"}, optional
        rtol, atol : float or (n,) array_like, optional
            Tolerances of the adaptive method (integral and metric states use the smallest).
        dt : float, optional
            Step of the fixed-step method ``rk4``.
        first_step, max_steps : optional
            See :class:`SolverOptions` (whose defaults apply to every argument left None).
        solver : SolverOptions, optional
            Settings to start from.
        allow_outside_box : bool
            θ outside the parameter space's box is refused unless this is True (the box is
            where the design claims anything).
        sample : int
            The trajectory's index in a study: the key of its measurement and process noise,
            so that ``simulate(..., sample=i)`` reproduces sample i of a sweep or study
            exactly (default 0). Loops without noise do not depend on it.

        Returns
        -------
        Trajectory

        Raises
        ------
        KeyboardInterrupt
            On Ctrl-C: the engine polls for signals while it integrates.
        """
        c = self.compiled
        opts = SolverOptions.resolve(solver, method=method, rtol=rtol, atol=atol, dt=dt, first_step=first_step, max_steps=max_steps)
        x0v = _vector(x0, c.n, "x0")
        tv = _times(t)
        th = self.parameters.vector(theta)
        self._check_box(th[None, :], allow_outside_box)
        out = self._engine.simulate(x0v, th, tv, t0=0.0, sample=checks.integer(sample, "sample", minimum=0, maximum=U64_MAX), **opts.engine_kwargs())
        return Trajectory(
            t=tv,
            x=out["x"],
            y=out["y"],
            u=out["u"],
            v=out["v"],
            z=out["z"],
            xi=out["xi"],
            status=out["status"],
            metrics=split_metrics(self._columns, out["metrics"]),
            y_ref=out["y_ref"],
            x_hat=out.get("x_hat"),
            P=out.get("P"),
        )

    def sweep(
        self,
        theta: Any,
        x0: Any,
        t_final: float,
        *,
        method: str | None = None,
        rtol: Any = None,
        atol: Any = None,
        dt: float | None = None,
        first_step: float | None = None,
        max_steps: int | None = None,
        solver: SolverOptions | None = None,
        threads: int | None = None,
        control: _core.Control | None = None,
        progress: Callable[[int], Any] | None = None,
        allow_outside_box: bool = False,
        first_sample: int = 0,
    ) -> SweepResult:
        """Metrics of many trajectories, in parallel in the engine (the GIL is released).

        Parameters
        ----------
        theta : (N, p) array_like, or mapping parameter (Symbol or name) → (N,) array_like
            Physical parameter values per sample (parameters a mapping leaves out are nominal).
        x0 : (n,) or (N, n) array_like
            One initial state for all samples, or one per sample.
        t_final : float
            Horizon, in the model's time unit.
        method, rtol, atol, dt, first_step, max_steps, solver
            As :meth:`simulate`.
        threads : int, optional
            Worker threads (default: all cores). Results do not depend on it.
        control : robustiol._core.Control, optional
            Progress counter (``control.done``) and cancellation (``control.cancel()``),
            for use from another thread; a cancelled sweep returns with the unfinished
            samples ``cancelled``.
        progress : callable(done), optional
            Called about every 50 ms with the number of samples finished so far; an exception
            it raises cancels the sweep and is raised.
        allow_outside_box : bool
            As :meth:`simulate`.
        first_sample : int
            Index in its study of the first sample (a shard's start): sample i is keyed
            ``first_sample + i`` for its noise, so a study cut into shards gives bitwise what it
            gives in one piece (default 0).

        Returns
        -------
        SweepResult

        Raises
        ------
        robustiol.errors.Interrupted
            On Ctrl-C (or a KeyboardInterrupt from ``progress``): a KeyboardInterrupt whose
            ``result`` is the SweepResult of the samples that finished.
        """
        opts = SolverOptions.resolve(solver, method=method, rtol=rtol, atol=atol, dt=dt, first_step=first_step, max_steps=max_steps)
        th = self.parameters.matrix(theta)
        self._check_box(th, allow_outside_box)
        try:
            x = np.asarray(x0, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"x0 must be numeric, shape ({self.compiled.n},) or (N, {self.compiled.n}): {exc}") from None
        nthreads = checks.threads(threads)
        T = checks.number(t_final, "t_final", positive=True)
        if progress is not None and not callable(progress):
            raise InvalidInput(f"progress must be callable (progress(done) -> None) or None, got {type(progress).__name__}")
        try:
            status, metrics = self._engine.sweep(
                th,
                np.ascontiguousarray(x),
                T,
                threads=nthreads,
                control=control,
                progress=progress,
                first_sample=checks.integer(first_sample, "first_sample", minimum=0, maximum=U64_MAX),
                **opts.engine_kwargs(),
            )
        except Interrupted as exc:
            exc.result = SweepResult(status=exc.status, metrics=split_metrics(self._columns, exc.metrics))
            raise
        return SweepResult(status=status, metrics=split_metrics(self._columns, metrics))

    def _check_box(self, th: np.ndarray, allow: Any) -> None:
        if not checks.flag(allow, "allow_outside_box") and self.parameters.has_box and th.shape[0]:
            box = self.parameters.box
            inside = box.contains(th)
            if not inside.all():
                i = int(np.flatnonzero(~inside)[0])
                raise InvalidInput(
                    f"theta (sample {i}: {dict(zip(box.names, th[i].tolist()))}) lies outside the parameter box "
                    f"{box.to_dict()} (where the design claims anything); pass allow_outside_box=True to simulate it anyway"
                )

    def sweep_in_thread(self, *args: Any, **kwargs: Any) -> tuple[threading.Thread, dict[str, Any], _core.Control]:
        """Starts :meth:`sweep` on a background thread (for programs that go on working while
        it runs; :meth:`sweep` itself already reports progress and handles Ctrl-C).

        Returns ``(thread, box, control)``: poll ``control.done``, cancel with
        ``control.cancel()``; wait with ``box["done"].wait()`` (a ``threading.Event``, set
        when the sweep has returned: unlike ``thread.join()``, an Event interrupted by Ctrl-C
        never reports an unfinished sweep as finished, CPython gh-90882); then
        ``box["result"]`` holds the :class:`SweepResult` (or ``box["error"]`` the exception).
        """
        control = kwargs.pop("control", None) or _core.Control()
        done = threading.Event()
        box: dict[str, Any] = {"done": done}

        def run() -> None:
            try:
                box["result"] = self.sweep(*args, control=control, **kwargs)
            except BaseException as exc:  # handed to the caller
                box["error"] = exc
            finally:
                done.set()

        th = threading.Thread(target=run, daemon=True)
        th.start()
        return th, box, control


def _with_scenario(space: ParameterSpace, signals: CompiledSignals) -> ParameterSpace:
    """``space`` followed by the scenario values (their box a point where none is given)."""
    import sympy as sp

    clash = set(space.names) & set(signals.scenario)
    if clash:
        raise InvalidInput(f"scenario values {sorted(clash)} have the names of parameters")
    sc = list(signals.scenario.values())
    nominal = np.concatenate([space.nominal, [u.nominal for u in sc]])
    symbols = list(space.symbols) + [sp.Symbol(n) for n in signals.scenario]
    if space.low is None:
        return ParameterSpace(symbols, nominal)
    low = np.concatenate([space.low, [u.low for u in sc]])
    high = np.concatenate([space.high, [u.high for u in sc]])
    return ParameterSpace(symbols, nominal, low, high)


#: The ``format`` and ``version`` of the JSON files :meth:`Simulator.save` writes.
SIMULATOR_FORMAT = "robustiol.simulator"
SIMULATOR_VERSION = 1


def _json_array(v: Any) -> Any:
    """Numbers and arrays as JSON data, ±inf as the strings "inf" and "-inf" (None stays)."""
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInput(f"cannot save {v!r} (not numbers)") from None
    if np.isnan(a).any():
        raise InvalidInput("cannot save NaN")
    out = np.where(np.isposinf(a), "inf", np.where(np.isneginf(a), "-inf", a.astype(object))).tolist()
    return out


def _from_json(v: Any, what: str, path: Any) -> Any:
    """The inverse of :func:`_json_array`: numbers (or "inf", "-inf") in nested lists → a float
    array, a scalar → a float, None → None."""
    if v is None:
        return None

    def num(x: Any) -> float:
        if x in ("inf", "-inf"):
            return float(x)
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise InvalidInput(f"{path}: {what} holds {x!r}, not a number")
        return float(x)

    def walk(x: Any) -> Any:
        return [walk(e) for e in x] if isinstance(x, list) else num(x)

    w = walk(v)
    return np.asarray(w, dtype=float) if isinstance(w, list) else w


def _base64(v: Any, what: str, path: Any) -> bytes:
    try:
        return base64.b64decode(v, validate=True)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{path}: {what} is not base64: {exc}") from None


def _signals_to_json(s: CompiledSignals) -> dict[str, Any]:
    """A loop's signals as JSON data (the inverse of :func:`_signals_from_json`)."""
    return {
        "tape": None if s.tape is None else {
            "code": base64.b64encode(s.tape.to_bytes()).decode("ascii"), "slots": list(s.tape.slots),
            "outputs": list(s.tape.outputs),
        },
        "pieces": [[_json_array(starts), int(degree), _json_array(coeffs)] for starts, degree, coeffs in s.pieces],
        "channels": [[kind, int(index), int(signal), None if scale is None else int(scale), _json_array(lo), _json_array(hi)]
                     for kind, index, signal, scale, lo, hi in s.channels],
        "breaks": _json_array(list(s.breaks)),
        "scenario": {name: [u.nominal, u.low, u.high] for name, u in s.scenario.items()},
        "sample_time": s.sample_time,
    }


def _signals_from_json(d: Any, path: Any) -> CompiledSignals:
    """The signals entry of a simulator file, every entry checked for its type (the engine then
    validates the channel kinds, indices and pieces as it does any signals it is handed)."""
    want = {"tape", "pieces", "channels", "breaks", "scenario", "sample_time"}
    if not isinstance(d, dict) or set(d) != want:
        got = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise InvalidInput(f"{path}: signals must have exactly the keys {sorted(want)}, got {got}")

    def integer(v: Any, what: str, *, optional: bool = False) -> int | None:
        if optional and v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InvalidInput(f"{path}: {what} must be a non-negative integer, got {v!r}")
        return v

    def floats(v: Any, what: str) -> tuple[float, ...]:
        if not isinstance(v, list):
            raise InvalidInput(f"{path}: {what} must be a list of numbers, got {type(v).__name__}")
        return tuple(np.atleast_1d(_from_json(v, what, path)).astype(float).tolist()) if v else ()

    tape = None
    if d["tape"] is not None:
        t = d["tape"]
        if not isinstance(t, dict) or set(t) != {"code", "slots", "outputs"}:
            raise InvalidInput(f"{path}: signals.tape must be null or have the keys code, slots, outputs")
        for key in ("slots", "outputs"):
            if not (isinstance(t[key], list) and all(isinstance(v, str) for v in t[key])):
                raise InvalidInput(f"{path}: signals.tape.{key} must be a list of strings")
        tape = Tape.from_bytes(_base64(t["code"], "signals.tape.code", path), t["slots"], t["outputs"])
    if not isinstance(d["pieces"], list) or not isinstance(d["channels"], list):
        raise InvalidInput(f"{path}: signals.pieces and signals.channels must be lists")
    pieces = []
    for i, piece in enumerate(d["pieces"]):
        if not (isinstance(piece, list) and len(piece) == 3):
            raise InvalidInput(f"{path}: signals.pieces[{i}] must be [starts, degree, coefficients]")
        pieces.append((floats(piece[0], f"signals.pieces[{i}] starts"), integer(piece[1], f"signals.pieces[{i}] degree"),
                       floats(piece[2], f"signals.pieces[{i}] coefficients")))
    channels = []
    for i, ch in enumerate(d["channels"]):
        if not (isinstance(ch, list) and len(ch) == 6 and isinstance(ch[0], str)):
            raise InvalidInput(f"{path}: signals.channels[{i}] must be [kind, index, signal, scale column or null, lo, "
                               f"hi], got {ch!r}")
        lo, hi = (_from_json(v, f"signals.channels[{i}] bound", path) for v in ch[4:])
        if not (isinstance(lo, float) and isinstance(hi, float)):
            raise InvalidInput(f"{path}: signals.channels[{i}]: lo and hi must be numbers")
        channels.append((ch[0], integer(ch[1], f"signals.channels[{i}] index"),
                         integer(ch[2], f"signals.channels[{i}] signal"),
                         integer(ch[3], f"signals.channels[{i}] scale column", optional=True), lo, hi))
    scen = d["scenario"]
    if not isinstance(scen, dict):
        raise InvalidInput(f"{path}: signals.scenario must be an object name → [nominal, low, high]")
    scenario = {}
    for name, v in scen.items():
        if not (isinstance(v, list) and len(v) == 3):
            raise InvalidInput(f"{path}: signals.scenario[{name!r}] must be [nominal, low, high]")
        scenario[name] = Uncertain(*floats(v, f"signals.scenario[{name!r}]"))
    st = d["sample_time"]
    if st is not None and st not in scenario:
        raise InvalidInput(f"{path}: signals.sample_time {st!r} names no scenario value")
    return CompiledSignals(tape=tape, pieces=tuple(pieces), channels=tuple(channels),
                           breaks=floats(d["breaks"], "signals.breaks"), scenario=scenario, sample_time=st)


def _rebuild_simulator(compiled: ClosedLoopTape, kwargs: dict[str, Any]) -> Simulator:
    return Simulator(compiled, **kwargs)
