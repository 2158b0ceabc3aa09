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
    "ClosedLoop",
    "chain_gains",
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

    def plot(self, *, ax: Any = None, inputs: bool = True, labels: Sequence[str] | None = None) -> Any:
        """Plots the outputs (and inputs) against time with matplotlib (imported here).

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
        for a, data, name in zip(axes, series, names):
            a.plot(self.t, data)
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


# --- the closed loop of a Model ---------------------------------------------------------------


def chain_gains(relative_degrees: Any, poles: Any) -> np.ndarray:
    """Pole-placement outer gain for the chains of integrators the inner loop leaves.

    Chain i is z^{(i)} with r_i integrators, ż^{(i)}_{r_i} = v_i; the gain
    v_i = −(a_0, …, a_{r_i−1}) · (z^{(i)} − z^{(i)}_ref) gives it the characteristic polynomial
    s^{r_i} + a_{r_i−1} s^{r_i−1} + … + a_0 = Π (s − p) over its poles p.

    Parameters
    ----------
    relative_degrees : sequence of int, or IOLinearization
        r_1 … r_m.
    poles : float, (Σr_i,) array_like, or sequence of m sequences of r_i poles
        Desired poles (complex ones in conjugate pairs); a scalar puts every pole there
        (−1.5 is the paper's conventional design, Fig. 2).

    Returns
    -------
    K : (m, Σr_i) ndarray, block diagonal
    """
    rd = getattr(relative_degrees, "relative_degrees", relative_degrees)
    rd = [int(r) for r in rd]
    if not rd or any(r < 1 for r in rd):
        raise InvalidInput(f"relative_degrees must be positive integers, got {rd}")
    m, r = len(rd), sum(rd)
    if isinstance(poles, (int, float, complex, np.number)):
        groups = [[complex(poles)] * ri for ri in rd]
    else:
        try:
            flat = np.asarray(poles, dtype=complex)
        except (TypeError, ValueError):  # ragged: one group per output
            flat = None
        if flat is not None and flat.ndim == 1 and flat.size == r:
            groups, k = [], 0
            for ri in rd:
                groups.append(list(flat[k : k + ri]))
                k += ri
        else:
            groups = [list(np.atleast_1d(np.asarray(p, dtype=complex))) for p in poles]
            if [len(g) for g in groups] != rd:
                raise InvalidInput(
                    f"poles must be a scalar, {r} poles, or one group of r_i poles per output (r = {rd}); "
                    f"got group sizes {[len(g) for g in groups]}"
                )
    K = np.zeros((m, r))
    k = 0
    for i, (ri, ps) in enumerate(zip(rd, groups)):
        coeffs = np.poly(ps)  # s^r + c1 s^{r−1} + … + c_r
        if np.max(np.abs(coeffs.imag)) > 1e-9 * max(1.0, np.max(np.abs(coeffs.real))):
            raise InvalidInput(f"poles of chain {i + 1} must be real or come in conjugate pairs: {ps}")
        a = coeffs.real[1:][::-1]  # a_0 … a_{r−1}
        K[i, k : k + ri] = -a
        k += ri
    return K


class ClosedLoop:
    """A model's two-loop closed loop, compiled once for the engine (paper eq. 21, Fig. 1).

    Plant ẋ = f(x, θ) + g(x, θ) u with θ supplied per simulation (physical values), nominal
    inner loop u = β_o(x)⁻¹(−α_o(x) + v), outer loop v = K (z − z_s) (+ K_i ∫(y − y_s)),
    regulating to the operating point ``op``.

    Parameters
    ----------
    lin : IOLinearization
    op : OperatingPoint
        The set-point: z_ref = z(x_s), y_ref = y_s, u_ref = u_s.
    K : (m, Σr_i) array_like or float
        Outer gain; a scalar k means every chain's poles at k (``chain_gains``), so
        ``K=-1.5`` is the conventional design of Fig. 2.
    integral : (m, m) array_like or float, optional
        Integral gain K_i on ξ̇ = y − y_s.
    u_limits : (u_min, u_max) pair of (m,) array_like, or mapping input → (low, high), optional
        Input saturation (±inf for none).
    x_limits : (x_min, x_max), or mapping state → (low, high), optional
        State box; leaving it ends a trajectory as ``diverged``.
    compiled : ClosedLoopTape, optional
        Reuse a tape compiled for the same lin (as :meth:`with_gain` does).
    **options
        Passed to :class:`Simulator` (``settle_rel``, ``settle_abs``, ``quadratures``,
        ``constants``).

    Attributes
    ----------
    compiled : ClosedLoopTape
    simulator : Simulator
    K : (m, Σr_i) ndarray
    """

    def __init__(
        self,
        lin: Any,
        op: Any,
        K: Any,
        *,
        integral: Any = None,
        u_limits: Any = None,
        x_limits: Any = None,
        compiled: ClosedLoopTape | None = None,
        **options: Any,
    ):
        model = lin.model
        self.lin = lin
        self.op = op
        if isinstance(K, (int, float, np.number)):
            K = chain_gains(lin.relative_degrees, float(K))
        self.compiled = compiled if compiled is not None else compile_closed_loop(
            states=list(model.states),
            parameters=list(model.parameters),
            constants=dict(model.constants),
            f=model.f,
            g=model.g,
            h=model.h,
            alpha=lin.alpha,
            beta=lin.beta,
            z=lin.z_flat,
        )
        self._args = dict(integral=integral, u_limits=u_limits, x_limits=x_limits, **options)
        u_min, u_max = self._limits(u_limits, list(model.inputs), "u_limits")
        x_min, x_max = self._limits(x_limits, list(model.states), "x_limits")
        Ki = None if integral is None else (
            float(integral) * np.eye(model.m) if np.ndim(integral) == 0 else integral
        )
        x_s = np.asarray(op.x, dtype=float)
        self.z_ref = lin.z_at(x_s)
        self.simulator = Simulator(
            self.compiled,
            K,
            z_ref=self.z_ref,
            y_ref=np.asarray(op.y, dtype=float),
            u_ref=np.asarray(op.u, dtype=float),
            theta_nominal=[u.nominal for u in model.parameters.values()],
            Ki=Ki,
            u_min=u_min,
            u_max=u_max,
            x_min=x_min,
            x_max=x_max,
            **options,
        )
        self.K = self.simulator.K

    @staticmethod
    def _limits(spec: Any, names: list[Any], what: str) -> tuple[Any, Any]:
        if spec is None:
            return None, None
        if isinstance(spec, Mapping):
            lo = np.full(len(names), -np.inf)
            hi = np.full(len(names), np.inf)
            keys = [s.name for s in names]
            for key, pair in spec.items():
                name = key.name if isinstance(key, sp.Symbol) else str(key)
                if name not in keys:
                    raise InvalidInput(f"{what}: {key!r} is none of {keys}")
                lo[keys.index(name)], hi[keys.index(name)] = (float(v) for v in pair)
            return lo, hi
        try:
            low, high = spec
        except (TypeError, ValueError):
            raise InvalidInput(f"{what} must be a (low, high) pair or a mapping name → (low, high)") from None
        return low, high

    @classmethod
    def conventional(cls, lin: Any, op: Any, poles: Any = -1.5, **kwargs: Any) -> "ClosedLoop":
        """The conventional I/O design: the outer poles of every chain at ``poles`` (Fig. 2:
        −1.5)."""
        return cls(lin, op, chain_gains(lin.relative_degrees, poles), **kwargs)

    def with_gain(self, K: Any, **kwargs: Any) -> "ClosedLoop":
        """The same closed loop (same compiled tape) with another outer gain."""
        args = dict(self._args, **kwargs)
        return ClosedLoop(self.lin, self.op, K, compiled=self.compiled, **args)

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild_closed_loop, (self.lin, self.op, self.K, self.compiled, self._args))

    def __repr__(self) -> str:
        name = f"{self.lin.model.name!r}, " if self.lin.model.name else ""
        return f"ClosedLoop({name}r={self.lin.relative_degrees}, K={self.K.tolist()})"

    def _theta(self, theta: Any) -> Any:
        if isinstance(theta, Mapping):
            return {self.lin.model.parameter(k).name: float(v) for k, v in theta.items()}
        return theta

    def simulate(self, x0: Any, t: Any, theta: Any = None, **kwargs: Any) -> Trajectory:
        """Simulates one trajectory; see :meth:`Simulator.simulate`.

        Parameters
        ----------
        x0 : (n,) array_like
        t : (T,) array_like
            Output times (the integration runs from 0 to t[-1]).
        theta : mapping parameter (Symbol or name) → physical value, or (p,) array_like, optional
            Default nominal, e.g. ``{A2: 1.8e5}``.
        **kwargs
            ``method``, ``rtol``, ``atol``, ``dt``, ``first_step``, ``max_steps``.

        Returns
        -------
        Trajectory
        """
        return self.simulator.simulate(x0, t, self._theta(theta), **kwargs)

    def sweep(self, theta: Any, x0: Any, t_final: float, **kwargs: Any) -> SweepResult:
        """Metrics of many trajectories in parallel; see :meth:`Simulator.sweep`.

        ``theta`` is an (N, p) array of physical values (columns in the model's parameter
        order), or a mapping parameter → (N,) array (missing parameters nominal).
        """
        if isinstance(theta, Mapping):
            params = list(self.lin.model.parameters)
            cols = {self.lin.model.parameter(k): np.asarray(v, dtype=float).reshape(-1) for k, v in theta.items()}
            N = len(next(iter(cols.values()))) if cols else 0
            th = np.empty((N, len(params)))
            for j, s in enumerate(params):
                col = cols.get(s)
                if col is not None and col.shape != (N,):
                    raise InvalidInput(f"theta[{s}] must have {N} entries, got {col.shape}")
                th[:, j] = col if col is not None else self.lin.model.parameters[s].nominal
            theta = th
        return self.simulator.sweep(theta, x0, t_final, **kwargs)

    def montecarlo(self, n: int | None = None, **kwargs: Any) -> Any:
        """A Monte Carlo robustness study of this loop; see :func:`robustiol.montecarlo`
        (the parameter box defaults to the model's :class:`~robustiol.Uncertain` bounds)."""
        from .montecarlo import montecarlo

        return montecarlo(self, n, **kwargs)


def _rebuild_closed_loop(lin: Any, op: Any, K: Any, compiled: ClosedLoopTape, args: dict[str, Any]) -> ClosedLoop:
    return ClosedLoop(lin, op, K, compiled=compiled, **args)
