"""The compiled closed loop: plant + nominal linearizing inner loop + outer gain (paper eq. 21).

:func:`compile_closed_loop` turns the symbolic pieces — f(x,θ), g(x,θ), h(x), the nominal
α_o(x), β_o(x) and the normal-form coordinates z(x) — into one tape (common subexpressions are
shared between plant and controller). :class:`Simulator` binds that tape to run-time numbers
(the gain K, set-points, limits) and runs it in the Rust engine: :meth:`Simulator.simulate`
for one trajectory, :meth:`Simulator.sweep` for many.

The symbolic derivation of α_o, β_o and z from a model is the job of ``robustiol.iolin``;
this module takes them as given.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from . import _core
from .compile import Tape, compile_tape
from .errors import InvalidInput

__all__ = [
    "ClosedLoopTape",
    "compile_closed_loop",
    "Simulator",
    "Trajectory",
    "SweepResult",
    "STATUS_NAMES",
    "QUADRATURES",
]

#: The metric integrals the engine can carry as extra states.
QUADRATURES: tuple[str, ...] = ("ise", "iae", "effort")

#: Names of the per-trajectory status codes, indexed by code.
STATUS_NAMES: tuple[str, ...] = tuple(_core.STATUS_NAMES)


def _as_matrix(obj: Any, rows: int, cols: int, name: str) -> sp.Matrix:
    M = sp.Matrix(obj)
    if M.shape == (rows * cols, 1) and cols > 1:
        M = M.reshape(rows, cols)
    if M.shape != (rows, cols):
        raise InvalidInput(f"{name} must be {rows}×{cols}, got {M.shape[0]}×{M.shape[1]}")
    return M


@dataclass(frozen=True)
class ClosedLoopTape:
    """The closed loop compiled for the engine (plain data; pickles).

    Attributes
    ----------
    tape : Tape
        Inputs ``x`` (n), ``θ`` (p), constants (n_const); outputs ``f`` (n), ``g`` (n×m
        row-major), ``h`` (m), ``α_o`` (m), ``β_o`` (m×m row-major), ``z`` (r).
    n, m, p, r : int
        States, inputs (= outputs), uncertain parameters, normal-form coordinates.
    states, parameters, constants : tuple of str
        Slot names.
    constant_values : tuple of float
        Default values of the constants (overridable per :class:`Simulator`).
    """

    tape: Tape
    n: int
    m: int
    p: int
    r: int
    states: tuple[str, ...]
    parameters: tuple[str, ...]
    constants: tuple[str, ...]
    constant_values: tuple[float, ...] = field(default=())


def compile_closed_loop(
    *,
    states: Sequence[sp.Symbol],
    parameters: Sequence[sp.Symbol],
    constants: Mapping[sp.Symbol, float],
    f: Any,
    g: Any,
    h: Any,
    alpha: Any,
    beta: Any,
    z: Any,
) -> ClosedLoopTape:
    """Compiles the two-loop structure of the paper (eqs. 21, 35) into one tape.

    Parameters
    ----------
    states : sequence of n Symbols
    parameters : sequence of p Symbols
        The uncertain parameters θ, supplied per sample at run time (physical values).
    constants : mapping Symbol → float
        Fixed numbers, supplied at run time (so they can be changed without recompiling).
    f : n expressions
        Drift f(x, θ).
    g : n×m expressions
        Input matrix g(x, θ).
    h : m expressions
        Outputs y = h(x).
    alpha : m expressions
        α_o(x) (eq. 8) at the nominal θ_o; only states and constants may appear.
    beta : m×m expressions
        β_o(x) (eq. 3) at the nominal θ_o.
    z : r expressions
        Normal-form coordinates h_i, L_f h_i, … (eq. 4), nominal.

    Returns
    -------
    ClosedLoopTape
    """
    states = list(states)
    parameters = list(parameters)
    n = len(states)
    if n == 0:
        raise InvalidInput("at least one state is needed")
    F = _as_matrix(f, n, 1, "f")
    H = sp.Matrix(h)
    m = H.shape[0]
    if H.shape[1] != 1 or m == 0:
        raise InvalidInput(f"h must be a column of m ≥ 1 expressions, got shape {H.shape}")
    G = _as_matrix(g, n, m, "g")
    A = _as_matrix(alpha, m, 1, "alpha")
    B = _as_matrix(beta, m, m, "beta")
    Z = sp.Matrix(z)
    if Z.shape[1] != 1 or Z.shape[0] == 0:
        raise InvalidInput(f"z must be a column of r ≥ 1 expressions, got shape {Z.shape}")
    r = Z.shape[0]
    const_syms = list(constants)
    theta_set = set(parameters)
    for name, M in (("alpha", A), ("beta", B), ("z", Z), ("h", H)):
        bad = M.free_symbols & theta_set
        if bad:
            raise InvalidInput(
                f"{name} must not depend on the uncertain parameters (the controller is built on "
                f"the nominal θ_o): found {sorted(map(str, bad))}"
            )
    exprs = list(F) + list(G) + list(H) + list(A) + list(B) + list(Z)
    names = (
        [f"f[{i}]" for i in range(n)]
        + [f"g[{i},{j}]" for i in range(n) for j in range(m)]
        + [f"h[{j}]" for j in range(m)]
        + [f"alpha[{j}]" for j in range(m)]
        + [f"beta[{i},{j}]" for i in range(m) for j in range(m)]
        + [f"z[{k}]" for k in range(r)]
    )
    tape = compile_tape(exprs, states + parameters + const_syms, output_names=names)
    values = []
    for c in const_syms:
        v = float(constants[c])
        if not np.isfinite(v):
            raise InvalidInput(f"constant {c} = {v} is not finite")
        values.append(v)
    return ClosedLoopTape(
        tape=tape,
        n=n,
        m=m,
        p=len(parameters),
        r=r,
        states=tuple(s.name for s in states),
        parameters=tuple(s.name for s in parameters),
        constants=tuple(c.name for c in const_syms),
        constant_values=tuple(values),
    )


def _vector(x: Any, length: int, name: str, *, allow_inf: bool = False) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric: {exc}") from None
    if a.ndim == 0:
        a = np.full(length, float(a))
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
    if a.ndim == 0:
        a = float(a) * np.eye(rows, cols)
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
        Plant inputs (after limits).
    v : (T, m) ndarray
        Outer-loop inputs.
    z : (T, r) ndarray
        Normal-form coordinates.
    xi : (T, m or 0) ndarray
        Integral states.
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
        ``rejected``, ``nfev``.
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


def _split_metrics(columns: Sequence[tuple[str, int]], row: np.ndarray) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    c = 0
    for name, width in columns:
        block = row[..., c : c + width]
        out[name] = block[..., 0] if width == 1 and name in _SCALAR_METRICS else block
        c += width
    return out


_SCALAR_METRICS = {"effort", "t_end", "steps", "rejected", "nfev"}


class Simulator:
    """A :class:`ClosedLoopTape` bound to run-time numbers, ready for the engine.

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
    theta_nominal : (p,) array_like
        Nominal parameter values, used when ``theta`` is not given.
    Ki : (m, m) array_like, optional
        Integral gain on ξ̇ = y − y_ref.
    u_min, u_max : (m,) array_like, optional
        Input limits (saturation).
    x_min, x_max : (n,) array_like, optional
        State box: leaving it ends a trajectory with status ``diverged``.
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
        Ki: Any = None,
        u_min: Any = None,
        u_max: Any = None,
        x_min: Any = None,
        x_max: Any = None,
        settle_rel: float = 0.02,
        settle_abs: Any = 0.0,
        constants: Mapping[str, float] | None = None,
        quadratures: Sequence[str] = QUADRATURES,
    ):
        c = compiled
        self._init_args = dict(
            K=K, z_ref=z_ref, y_ref=y_ref, u_ref=u_ref, theta_nominal=theta_nominal, Ki=Ki,
            u_min=u_min, u_max=u_max, x_min=x_min, x_max=x_max, settle_rel=settle_rel,
            settle_abs=settle_abs, constants=dict(constants or {}), quadratures=tuple(quadratures),
        )
        self.compiled = c
        self.K = _matrix(K, c.m, c.r, "K")
        self.z_ref = _vector(z_ref, c.r, "z_ref")
        self.y_ref = _vector(y_ref, c.m, "y_ref")
        self.u_ref = _vector(u_ref, c.m, "u_ref")
        self.theta_nominal = (
            np.zeros(c.p) if theta_nominal is None else _vector(theta_nominal, c.p, "theta_nominal")
        )
        self.Ki = None if Ki is None else _matrix(Ki, c.m, c.m, "Ki")
        lims = {}
        for name, val, length in (("u_min", u_min, c.m), ("u_max", u_max, c.m), ("x_min", x_min, c.n), ("x_max", x_max, c.n)):
            lims[name] = None if val is None else _vector(val, length, name, allow_inf=True)
        values = dict(zip(c.constants, c.constant_values))
        for key, val in (constants or {}).items():
            if key not in values:
                raise InvalidInput(f"unknown constant {key!r}; the tape's constants are {list(values)}")
            values[key] = float(val)
        self.constants = _vector([values[k] for k in c.constants], len(c.constants), "constants")
        self._engine = _core.ClosedLoopEngine(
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
            settle_rel=float(settle_rel),
            settle_abs=settle_abs if np.ndim(settle_abs) == 0 else _vector(settle_abs, c.m, "settle_abs"),
            quadratures=_quadratures(quadratures),
            **lims,
        )
        self._columns = list(self._engine.metric_columns)

    def __reduce__(self) -> tuple[Any, ...]:
        # Plain data travels (to Dask workers, say); the engine object is rebuilt there.
        return (_rebuild_simulator, (self.compiled, self._init_args))

    @property
    def engine(self) -> _core.ClosedLoopEngine:
        """The engine object (for advanced use)."""
        return self._engine

    def _theta_row(self, theta: Any) -> np.ndarray:
        c = self.compiled
        if theta is None:
            return self.theta_nominal.copy()
        if isinstance(theta, Mapping):
            row = self.theta_nominal.copy()
            for key, val in theta.items():
                name = str(key)
                if name not in c.parameters:
                    raise InvalidInput(f"unknown parameter {name!r}; parameters are {list(c.parameters)}")
                row[c.parameters.index(name)] = float(val)
            return _vector(row, c.p, "theta")
        return _vector(theta, c.p, "theta")

    def simulate(
        self,
        x0: Any,
        t: Any,
        theta: Any = None,
        *,
        method: str = "dopri5",
        rtol: Any = 1e-6,
        atol: Any = 1e-9,
        dt: float | None = None,
        first_step: float | None = None,
        max_steps: int = 100_000,
    ) -> Trajectory:
        """Simulates one trajectory.

        Parameters
        ----------
        x0 : (n,) array_like
            Initial state.
        t : (T,) array_like
            Output times, sorted, starting at or after 0 (the integration starts at t = 0
            and ends at ``t[-1]``).
        theta : (p,) array_like or mapping name → value, optional
            Physical parameter values (default nominal).
        method : {"dopri5", "rk4"}
        rtol, atol : float or (n,) array_like
            Tolerances of the adaptive method (integral and metric states use the smallest).
        dt : float, optional
            Step of the fixed-step method ``rk4``.

        Returns
        -------
        Trajectory
        """
        c = self.compiled
        x0v = _vector(x0, c.n, "x0")
        tv = _times(t)
        out = self._engine.simulate(
            x0v,
            self._theta_row(theta),
            tv,
            method=method,
            rtol=_tol(rtol, "rtol"),
            atol=_tol(atol, "atol"),
            t0=0.0,
            dt=dt,
            first_step=first_step,
            max_steps=int(max_steps),
        )
        return Trajectory(
            t=tv,
            x=out["x"],
            y=out["y"],
            u=out["u"],
            v=out["v"],
            z=out["z"],
            xi=out["xi"],
            status=out["status"],
            metrics=_split_metrics(self._columns, out["metrics"]),
        )

    def sweep(
        self,
        theta: Any,
        x0: Any,
        t_final: float,
        *,
        method: str = "dopri5",
        rtol: Any = 1e-6,
        atol: Any = 1e-9,
        dt: float | None = None,
        first_step: float | None = None,
        max_steps: int = 100_000,
        threads: int | None = None,
        control: _core.Control | None = None,
    ) -> SweepResult:
        """Metrics of many trajectories, in parallel in the engine (the GIL is released).

        Parameters
        ----------
        theta : (N, p) array_like
            Physical parameter values per sample.
        x0 : (n,) or (N, n) array_like
            One initial state for all samples, or one per sample.
        t_final : float
            Horizon, in the model's time unit.
        threads : int, optional
            Worker threads (default: all cores). Results do not depend on it.
        control : robustiol._core.Control, optional
            Progress counter (``control.done``) and cancellation (``control.cancel()``),
            for use from another thread.

        Returns
        -------
        SweepResult
        """
        c = self.compiled
        th = np.asarray(theta, dtype=np.float64)
        if th.ndim == 1 and c.p == 1:
            th = th.reshape(-1, 1)
        if th.ndim != 2 or th.shape[1] != c.p:
            raise InvalidInput(f"theta must have shape (N, {c.p}), got {th.shape}")
        x = np.asarray(x0, dtype=np.float64)
        if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 1):
            raise InvalidInput(f"threads must be a positive integer or None, got {threads!r}")
        status, metrics = self._engine.sweep(
            np.ascontiguousarray(th),
            np.ascontiguousarray(x),
            float(t_final),
            method=method,
            rtol=_tol(rtol, "rtol"),
            atol=_tol(atol, "atol"),
            dt=dt,
            first_step=first_step,
            max_steps=int(max_steps),
            threads=None if threads is None else int(threads),
            control=control,
        )
        return SweepResult(status=status, metrics=_split_metrics(self._columns, metrics))

    def sweep_in_thread(self, *args: Any, **kwargs: Any) -> tuple[threading.Thread, dict[str, Any], _core.Control]:
        """Starts :meth:`sweep` on a background thread.

        Returns ``(thread, box, control)``: poll ``control.done``, cancel with
        ``control.cancel()``; after ``thread.join()``, ``box["result"]`` holds the
        :class:`SweepResult` (or ``box["error"]`` the exception).
        """
        control = kwargs.pop("control", None) or _core.Control()
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["result"] = self.sweep(*args, control=control, **kwargs)
            except BaseException as exc:  # handed to the caller
                box["error"] = exc

        th = threading.Thread(target=run, daemon=True)
        th.start()
        return th, box, control


def _rebuild_simulator(compiled: ClosedLoopTape, kwargs: dict[str, Any]) -> "Simulator":
    return Simulator(compiled, **kwargs)


def _times(t: Any) -> np.ndarray:
    """The output grid of :meth:`Simulator.simulate`, checked with messages that name ``t``."""
    try:
        tv = np.asarray(t, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"t must be a sequence of times: {exc}") from None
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


def _quadratures(names: Any) -> list[str]:
    if isinstance(names, str):
        names = [names]
    out = [str(q) for q in names]
    bad = [q for q in out if q not in QUADRATURES]
    if bad:
        raise InvalidInput(f"unknown quadratures {bad}; choose from {list(QUADRATURES)}")
    return out


def _tol(v: Any, name: str) -> Any:
    if np.ndim(v) == 0:
        return float(v)
    return np.ascontiguousarray(np.asarray(v, dtype=np.float64).reshape(-1))
