"""A model's closed loop: the nominal linearizing inner loop and an outer gain (paper eq. 21, Fig. 1).

:class:`ClosedLoop` takes an :class:`~robustiol.iolin.IOLinearization`, an operating point and
an outer gain K (from :func:`robustiol.synthesize`, or :func:`chain_gains` for pole placement),
compiles plant and controller into one tape (:func:`robustiol.compile.compile_closed_loop`) and
binds it to a :class:`~robustiol.engine.Simulator` that regulates to the operating point.
"""

from __future__ import annotations

import warnings
from typing import Any, Mapping

import numpy as np
import sympy as sp

from .compile import PLANT_SUFFIX, ClosedLoopTape, compile_closed_loop
from .engine import Simulator, SweepResult, Trajectory
from . import checks
from .errors import InvalidInput
from .iolin import IOLinearization, require_minimum_phase
from .measurement import EKF, HighGainObserver, Measurement
from .operating_point import OperatingPoint
from .polytope import chain_outputs
from .signals import CompiledSignals, SignalBuilder, as_signal, scenario_parameters
from .synthesis import Design

__all__ = ["ClosedLoop", "chain_gains", "check_gain", "GainWarning"]


class GainWarning(UserWarning):
    """An outer gain that leaves the nominal loop unstable (see :func:`check_gain`)."""


def _nominal_loop(lin: IOLinearization, K: np.ndarray, Ki: np.ndarray | None = None) -> np.ndarray:
    """The nominal closed loop's matrix: F + B K on the chains ż = F z + B v, or with integral
    action (ξ̇ = C z, v = K z + K_i ξ) [[F + B K, B K_i], [C, 0]]."""
    F, B = np.asarray(lin.F, dtype=float), np.asarray(lin.B, dtype=float)
    A = F + B @ K
    if Ki is None:
        return A
    m = Ki.shape[0]
    return np.block([[A, B @ Ki], [chain_outputs(lin.relative_degrees), np.zeros((m, m))]])


def check_gain(lin: IOLinearization, K: np.ndarray, Ki: np.ndarray | None = None) -> np.ndarray:
    """Warns (:class:`GainWarning`) when the outer gain leaves the *nominal* loop unstable.

    The inner loop leaves the chains ż = F z + B v (``lin.F``, ``lin.B``); the outer loop
    v = K z (+ K_i ξ, ξ̇ = C z) closes them to ż = (F + B K) z, or with integral action to
    [[F + B K, B K_i], [C, 0]]. An eigenvalue with Re ≥ 0 there means the loop is unstable at
    the nominal θ_o whatever the uncertainty does — most often a gain of the other sign
    convention: robustiol's is v = K z (as MATLAB's ``msfsyn``), python-control's ``place`` and
    ``lqr`` return K for u = −K x (pass −K).

    Parameters
    ----------
    lin : IOLinearization
    K : (m, Σr_i) ndarray
    Ki : (m, m) ndarray, optional

    Returns
    -------
    (Σr_i [+ m],) complex ndarray
        The nominal closed loop's eigenvalues.
    """
    eig = np.linalg.eigvals(_nominal_loop(lin, K, Ki))
    worst = eig[int(np.argmax(eig.real))]
    if worst.real >= 0.0:
        what = "[[F + B K, B K_i], [C, 0]]" if Ki is not None else "F + B K"
        warnings.warn(
            f"the outer gain leaves the nominal loop unstable: {what} has an eigenvalue at {worst:.4g} (Re ≥ 0), "
            f"so the loop diverges at θ_o already. robustiol's convention is v = K z (MATLAB's msfsyn); "
            f"python-control's place/lqr return K for u = −K x: pass −K. A scalar K is a pole location "
            f"(K = −1.5 puts every chain's poles at −1.5).",
            GainWarning,
            stacklevel=3,
        )
    return eig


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
    K : (m, Σr_i) array_like, float or Design
        Outer gain; a scalar k means every chain's poles at k (``chain_gains``), so
        ``K=-1.5`` is the conventional design of Fig. 2. A :class:`robustiol.synthesis.Design`
        gives its K_z and, for an offset-free design (``synthesize(..., integral=True)``), its
        K_i as ``integral``.
    integral : (m, m) array_like or float, optional
        Integral gain K_i on ξ̇ = y − y_s.
    anti_windup : bool or float
        With integral action and ``u_limits``: back-calculation, ξ̇ = y − y_s + K_aw (u − û)
        with K_aw = ω K_i⁻¹ β_o(x_s) — the integrators follow the v the saturated inputs deliver
        (v_delivered − v = β_o (u − û), linearized at x_s) at the rate ω (1/time). True (default):
        ω is the magnitude of the slowest pole of the nominal loop with its integrators
        ([[F + B K, B K_i], [C, 0]]); a number sets ω; False integrates y − y_s regardless.
    u_limits : (u_min, u_max) pair of (m,) array_like, or mapping input → (low, high), optional
        Input saturation (±inf for none).
    x_limits : (x_min, x_max), or mapping state → (low, high), optional
        State box; leaving it ends a trajectory with status ``left_box``.
    reference : mapping output → signal, optional
        Reference tracking: y_ref,i(t) for the outputs named (by index, by the output's
        expression as a string, e.g. ``"T"``, or ``"y1"`` …; outputs left out keep their
        set-point). A signal is a :class:`robustiol.signals.Signal` (``step``, ``sequence``,
        ``ramp``, ``samples``, ``expression``), a sympy expression of t, a ``(times, values)``
        pair (a clamped cubic spline) or a number, in the output's units. The outer loop
        becomes v = y_ref^(r)(t) + K (z − z_ref(t)) + K_i ξ with z_ref(t) the reference's
        derivatives 0 … r_i − 1 for output i and ξ̇ = y − y_ref(t); the derivatives are exact
        (a step's impulses are left out: a set-point step is tracked by the loop's dynamics).
        The metrics measure y − y_ref(t).
    disturbances : mapping name → signal, optional
        Disturbances at given times, keyed by the input, uncertain parameter or constant they
        act on: an input's d(t) is added to what the plant receives (u + d, after the limits);
        a parameter moves as θ(t) = θ + d(t), clipped to the parameter box (a ramp is a drift
        within the box); a constant moves for the plant only (the controller keeps the
        nominal value). Signals as for ``reference``.
    scenario : mapping name → Uncertain, (nominal, low, high) or number, optional
        Scenario values that scale signals (a signal's ``scale="name"``) or are the sample
        time (``sample_time="name"``): columns of θ after the model's parameters, so they are
        Monte Carlo dimensions (sampled over [low, high]; a number is fixed) and are given
        per sample like θ.
    compiled : ClosedLoopTape, optional
        Reuse a tape compiled for the same lin (as :meth:`with_gain` does).
    allow_non_minimum_phase : bool
        A loop whose zero dynamics at ``op`` are not asymptotically stable is refused (the
        message gives the eigenvalues) unless this is True.
    measurement : Measurement, optional
        Output feedback: the plant measures only these sensors, with their noise,
        quantization and time constants, at the sampling instants (``sample_time`` is
        required), and the controller (z, α_o, β_o) runs on the estimate x̂ of an extended
        Kalman filter built from the same symbolic model at θ_o, compiled into the engine's
        loop; the true state drives the plant. The metrics measure the true outputs, and
        ``est_ise``, ``final_est_err`` the estimation error. A measurement that does not
        observe the state at ``op`` is refused (PBH test, :meth:`Measurement.require_observable`).
        None (default): full-state feedback, as in the paper.
    estimator : EKF or HighGainObserver, optional
        The estimator: an extended Kalman filter (default ``EKF()``, the documented defaults of
        :meth:`EKF.resolve`), or a high-gain observer on the normal-form coordinates (loops
        without zero dynamics whose sensors are the outputs; it may run in continuous time on
        noise-free sensors, without ``sample_time``).
    initial_error : (n,) array_like or mapping state → value, optional
        x̂(0) = x0 + initial_error, in the states' units (default 0).
    process_noise : (n,) array_like or mapping state → σ, optional
        Plant process noise, σ per √time per state, held over each sampling interval.
    noise_seed : int
        Seed of the counter-based measurement and process noise (default 0): the draw at
        instant k of study sample i is a function of (seed, i, k, channel) only.
    noise_scale, error_scale : str, optional
        Names of ``scenario`` values that scale the plant's noise and the initial estimation
        error per sample: noise level and initial error as Monte Carlo dimensions.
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
        lin: IOLinearization,
        op: OperatingPoint,
        K: Any,
        *,
        integral: Any = None,
        anti_windup: Any = True,
        u_limits: Any = None,
        x_limits: Any = None,
        reference: Mapping[Any, Any] | None = None,
        disturbances: Mapping[Any, Any] | None = None,
        scenario: Mapping[str, Any] | None = None,
        compiled: ClosedLoopTape | None = None,
        allow_non_minimum_phase: bool = False,
        measurement: Measurement | None = None,
        estimator: EKF | None = None,
        initial_error: Any = None,
        process_noise: Any = None,
        noise_seed: int = 0,
        noise_scale: str | None = None,
        error_scale: str | None = None,
        **options: Any,
    ):
        model = lin.model
        self.lin = lin
        self.op = op
        require_minimum_phase(lin, op, allow_non_minimum_phase, "ClosedLoop")
        if isinstance(K, Design):
            if K.K_i is not None:
                if integral is not None:
                    raise InvalidInput("the design carries its integral gain K_i: do not pass integral= as well")
                if K.K_i.shape != (model.m, model.m):
                    raise InvalidInput(f"the design integrates {K.K_i.shape[1]} errors; the engine integrates the "
                                       f"{model.m} outputs y − y_s")
                integral = K.K_i
            K = K.K_z
        if isinstance(K, (int, float, np.number)) or (isinstance(K, np.ndarray) and K.ndim == 0):
            if isinstance(K, bool) or np.iscomplexobj(K):
                raise InvalidInput(f"K must be a real pole (every chain's poles there) or an (m, Σr_i) gain, got {K!r}")
            K = chain_gains(lin.relative_degrees, float(K))  # a Python, NumPy or 0-d scalar: the same design
        plant_copies = [c for c in model.constants if c.name in {str(k) for k in (disturbances or {})}]
        wanted = tuple(c.name + PLANT_SUFFIX for c in plant_copies)
        if compiled is not None and not set(wanted) <= set(compiled.constants):
            compiled = None  # a tape without the plant copies these disturbances need
        if measurement is not None:
            if not isinstance(measurement, Measurement):
                raise InvalidInput(f"measurement must be a robustiol.Measurement, got {type(measurement).__name__}")
            if measurement.model is not model:
                raise InvalidInput("measurement was built for another model than this loop's")
            measurement.require_observable(op)
        elif estimator is not None or initial_error is not None or process_noise is not None:
            raise InvalidInput("estimator=, initial_error= and process_noise= need measurement= (the sensors the "
                               "estimator runs on)")
        sensors = None if measurement is None else measurement.c
        observer = "" if measurement is None else ("high_gain" if isinstance(estimator, HighGainObserver) else "ekf")
        z_inverse = self._z_inverse(lin, measurement) if observer == "high_gain" else None
        if compiled is not None and (compiled.q != (0 if sensors is None else measurement.q)
                                     or compiled.observer != observer):
            compiled = None  # a tape built for other sensors (or none), or another estimator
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
            plant_copies=plant_copies,
            sensors=sensors,
            nominal_f=None if observer != "ekf" else model.f_at(None),
            nominal_g=None if observer != "ekf" else model.g_at(None),
            z_inverse=z_inverse,
        )
        self._args = dict(integral=integral, anti_windup=anti_windup, u_limits=u_limits, x_limits=x_limits,
                          reference=reference, disturbances=disturbances, scenario=scenario,
                          allow_non_minimum_phase=allow_non_minimum_phase, measurement=measurement,
                          estimator=estimator, initial_error=initial_error, process_noise=process_noise,
                          noise_seed=noise_seed, noise_scale=noise_scale, error_scale=error_scale, **options)
        self.measurement = measurement
        u_min, u_max = self._limits(u_limits, list(model.inputs), "u_limits")
        x_min, x_max = self._limits(x_limits, list(model.states), "x_limits")
        Ki = None if integral is None else (
            float(integral) * np.eye(model.m) if np.ndim(integral) == 0 else integral
        )
        x_s = np.asarray(op.x, dtype=float)
        self.z_ref = lin.z_at(x_s)
        sample_time = options.get("sample_time")
        self.signals = self._signals(lin, op, self.compiled, reference, disturbances, scenario,
                                     sample_time if isinstance(sample_time, str) else None)
        K_aw = None
        if Ki is not None and u_limits is not None and anti_windup is not False:
            K_aw = self._back_calculation(lin, x_s, np.asarray(K, dtype=float), np.asarray(Ki, dtype=float), anti_windup)
        self.K_aw = K_aw
        est = None
        if measurement is not None:
            est = self._estimator(lin, measurement, op, estimator, initial_error, process_noise, noise_seed, noise_scale,
                                  error_scale, sample_time)
        self.simulator = Simulator(
            self.compiled,
            K,
            z_ref=self.z_ref,
            y_ref=np.asarray(op.y, dtype=float),
            u_ref=np.asarray(op.u, dtype=float),
            parameters=model.theta,
            Ki=Ki,
            u_min=u_min,
            u_max=u_max,
            x_min=x_min,
            x_max=x_max,
            K_aw=K_aw,
            signals=self.signals,
            estimator=est,
            **options,
        )
        self.K = self.simulator.K
        check_gain(lin, self.K, None if Ki is None else np.asarray(self.simulator.Ki, dtype=float))

    @staticmethod
    def _signals(lin: IOLinearization, op: OperatingPoint, compiled: ClosedLoopTape, reference: Any,
                 disturbances: Any, scenario: Any, sample_time: str | None) -> CompiledSignals | None:
        """References and disturbances resolved against the model (see the class docstring)."""
        model = lin.model
        b = SignalBuilder(scenario_parameters(scenario))
        rd = list(lin.relative_degrees)
        first = np.concatenate([[0], np.cumsum(rd)[:-1]]).astype(int)
        y_s = np.asarray(op.y, dtype=float)
        outputs = [str(e) for e in model.h]
        if reference is not None and not isinstance(reference, Mapping):
            raise InvalidInput("reference must be a mapping output → signal, e.g. {'T': step(at=5, size=2.0)}")
        for key, obj in (reference or {}).items():
            if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
                i = int(key)
                if not 0 <= i < model.m:
                    raise InvalidInput(f"reference: output index {i} is out of range (m = {model.m})")
            else:
                name = str(key)
                if name in outputs:
                    i = outputs.index(name)
                elif name in [f"y{k + 1}" for k in range(model.m)]:
                    i = int(name[1:]) - 1
                else:
                    raise InvalidInput(f"reference: {key!r} is no output; the outputs are {outputs} (or y1 … y{model.m}, or indices)")
            dev = as_signal(obj, f"reference[{key!r}]") - float(y_s[i])
            for k in range(rd[i]):
                b.add(dev.derivative(k), "z_ref", int(first[i]) + k)
            b.add(dev.derivative(rd[i]), "feedforward", i)
            b.add(dev, "y_ref", i)
        if disturbances is not None and not isinstance(disturbances, Mapping):
            raise InvalidInput("disturbances must be a mapping input/parameter/constant → signal")
        inputs = [s.name for s in model.inputs]
        params = list(compiled.parameters)
        consts = list(compiled.constants)
        space = model.theta
        for key, obj in (disturbances or {}).items():
            name = key.name if isinstance(key, sp.Symbol) else str(key)
            sig = as_signal(obj, f"disturbances[{key!r}]")
            if name in inputs:
                b.add(sig, "input", inputs.index(name))
            elif name in params:
                k = params.index(name)
                lo, hi = (space.low[k], space.high[k]) if space.has_box else (-np.inf, np.inf)
                b.add(sig, "slot", k, lo=lo, hi=hi)
            elif name + PLANT_SUFFIX in consts:
                b.add(sig, "slot", len(params) + consts.index(name + PLANT_SUFFIX))
            else:
                raise InvalidInput(f"disturbances: {key!r} is no input ({inputs}), uncertain parameter ({params}) "
                                   f"or constant of the model")
        return b.build(sample_time)

    @staticmethod
    def _z_inverse(lin: IOLinearization, measurement: Measurement) -> list[sp.Expr]:
        """x = T⁻¹(ẑ) for a high-gain observer: checks its conditions (Σr_i = n, the sensors
        are the outputs in order) and solves z(x) = ẑ for x (one solution, or refused)."""
        model = lin.model
        rd = list(lin.relative_degrees)
        if sum(rd) != model.n:
            raise InvalidInput(f"a high-gain observer needs Σr_i = n: relative degrees {tuple(rd)} leave the zero "
                               f"dynamics {[str(e) for e in lin.eta]} unseen by it; use the EKF (estimator=EKF())")
        outs = list(model.h)
        same = len(outs) == measurement.q and all(sp.simplify(sp.sympify(c) - h) == 0 for c, h in zip(measurement.c, outs))
        if not same:
            raise InvalidInput(f"a high-gain observer measures the outputs {[str(h) for h in outs]}, in that order; the "
                               f"sensors are {[str(c) for c in measurement.c]}")
        hats = [sp.Symbol(f"z{k}__hat") for k in range(model.n)]
        eqs = [sp.sympify(zk) - hk for zk, hk in zip(lin.z_flat, hats)]
        sols = sp.solve(eqs, list(model.states), dict=True)
        if len(sols) != 1 or set(sols[0]) != set(model.states):
            raise InvalidInput(f"a high-gain observer needs x = T⁻¹(z) in closed form; solving z(x) = ẑ gave "
                               f"{len(sols)} solution(s) — use the EKF (estimator=EKF())")
        return [sols[0][x] for x in model.states]

    @staticmethod
    def _estimator(lin: IOLinearization, measurement: Measurement, op: OperatingPoint, estimator: Any, initial_error: Any,
                   process_noise: Any, seed: Any, noise_scale: Any, error_scale: Any, sample_time: Any) -> dict[str, Any]:
        """The engine's estimator mapping (see the class docstring)."""
        model = measurement.model
        if estimator is None:
            estimator = EKF()
        if not isinstance(estimator, (EKF, HighGainObserver)):
            raise InvalidInput(f"estimator must be a robustiol.EKF or robustiol.HighGainObserver, got {type(estimator).__name__}")
        if sample_time is None and not isinstance(estimator, HighGainObserver):
            raise InvalidInput("measurement= needs sample_time=: the estimator measures at the sampling instants")
        states = [s.name for s in model.states]

        def per_state(spec: Any, what: str) -> np.ndarray:
            if spec is None:
                return np.zeros(model.n)
            if isinstance(spec, Mapping):
                out = np.zeros(model.n)
                for key, v in spec.items():
                    name = key.name if isinstance(key, sp.Symbol) else str(key)
                    if name not in states:
                        raise InvalidInput(f"{what}: {key!r} is none of the states {states}")
                    out[states.index(name)] = checks.number(v, f"{what}[{key!r}]")
                return out
            v = np.asarray(spec, dtype=float)
            if v.shape != (model.n,) or not np.isfinite(v).all():
                raise InvalidInput(f"{what} must be {model.n} finite numbers (one per state {states}) or a mapping "
                                   f"state → value, got {spec!r}")
            return v

        e0 = per_state(initial_error, "initial_error")
        sw = per_state(process_noise, "process_noise")
        if (sw < 0).any():
            raise InvalidInput(f"process_noise must be >= 0, got {sw.tolist()}")
        out = dict(
            sigma=measurement.noise_std,
            quantum=np.array([s.quantum or 0.0 for s in measurement.sensors]),
            tau=np.array([s.time_constant or 0.0 for s in measurement.sensors]),
            x0_error=e0, process_sigma=sw, seed=seed, noise_scale=noise_scale, error_scale=error_scale,
        )
        if isinstance(estimator, HighGainObserver):
            # ε (a number or a scenario value's name) is validated by the Simulator.
            out["high_gain"] = dict(chains=list(lin.relative_degrees), gains=estimator.chain_gains(lin.relative_degrees),
                                    eps=estimator.eps)
            return out
        Q, R, P0 = estimator.resolve(measurement, op, initial_error=e0, process_noise=sw)
        out.update(R=R, Q=Q, P0=P0)
        return out

    @staticmethod
    def _back_calculation(lin: IOLinearization, x_s: np.ndarray, K: np.ndarray, Ki: np.ndarray, rate: Any) -> np.ndarray:
        """K_aw = ω K_i⁻¹ β_o(x_s) (see ``anti_windup``)."""
        m = Ki.shape[0]
        if np.linalg.matrix_rank(Ki) < m:
            raise InvalidInput("anti_windup needs an invertible integral gain K_i (or pass anti_windup=False)")
        if rate is True:
            omega = float(np.min(np.abs(np.linalg.eigvals(_nominal_loop(lin, K, Ki)).real)))
            if not omega > 0:
                raise InvalidInput("anti_windup=True: the nominal loop with its integrators is not asymptotically stable, "
                                   "so no tracking rate follows from it; give anti_windup=ω (1/time)")
        else:
            omega = checks.number(rate, "anti_windup", positive=True)
        return omega * np.linalg.solve(Ki, np.asarray(lin.beta_at(x_s), dtype=float))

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
        """The same closed loop (same compiled tape) with another outer gain (a
        :class:`~robustiol.synthesis.Design` brings its own K_i, replacing this loop's)."""
        args = dict(self._args, **kwargs)
        if isinstance(K, Design) and "integral" not in kwargs:
            args["integral"] = None
        return ClosedLoop(self.lin, self.op, K, compiled=self.compiled, **args)

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild_closed_loop, (self.lin, self.op, self.K, self.compiled, self._args))

    def __repr__(self) -> str:
        name = f"{self.lin.model.name!r}, " if self.lin.model.name else ""
        return f"ClosedLoop({name}r={self.lin.relative_degrees}, K={self.K.tolist()})"

    def save(self, path: Any) -> None:
        """Writes this loop's simulator to a JSON file (:meth:`Simulator.save`); read it back
        with ``robustiol.Simulator.load(path)`` (the compiled tape and the settings: the
        symbolic model stays in the code that built the loop)."""
        self.simulator.save(path)

    @property
    def parameters(self) -> Any:
        """The model's :class:`~robustiol.parameters.ParameterSpace` (θ names, θ_o, box)."""
        return self.simulator.parameters

    def simulate(self, x0: Any, t: Any, theta: Any = None, **kwargs: Any) -> Trajectory:
        """Simulates one trajectory; see :meth:`robustiol.engine.Simulator.simulate`.

        Parameters
        ----------
        x0 : (n,) array_like
        t : (T,) array_like
            Output times (the integration runs from 0 to t[-1]).
        theta : mapping parameter (Symbol or name) → physical value, or (p,) array_like, optional
            Default nominal, e.g. ``{A2: 1.8e5}``.
        **kwargs
            ``method``, ``rtol``, ``atol``, ``dt``, ``first_step``, ``max_steps``, ``solver``.

        Returns
        -------
        Trajectory
        """
        return self.simulator.simulate(x0, t, theta, **kwargs)

    def sweep(self, theta: Any, x0: Any, t_final: float, **kwargs: Any) -> SweepResult:
        """Metrics of many trajectories in parallel; see :meth:`robustiol.engine.Simulator.sweep`.

        ``theta`` is an (N, p) array of physical values (columns in the model's parameter
        order), or a mapping parameter (Symbol or name) → (N,) array (missing parameters nominal).
        """
        return self.simulator.sweep(theta, x0, t_final, **kwargs)


def _rebuild_closed_loop(lin: IOLinearization, op: OperatingPoint, K: Any, compiled: ClosedLoopTape, args: dict[str, Any]) -> ClosedLoop:
    return ClosedLoop(lin, op, K, compiled=compiled, **args)
