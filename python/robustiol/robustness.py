"""Beyond sampling: the worst case in the box, and how much larger the box may grow.

* :func:`worst_case` — a global search (SciPy ``differential_evolution``, each generation one
  batched engine sweep) for the θ (and x0) that maximize a metric; the box's vertices are
  scored too, since the worst case of many plants sits at a corner.
* :func:`robustness_margin` — the largest scaling s of the θ box about θ_o for which every
  sample of a study passes its specification (bisection on s, the same unit samples at every
  s), so users learn how much more uncertainty the design tolerates;
* :func:`check_certificate` — a certificate's claim (:mod:`robustiol.certificate`) against a
  Monte Carlo study from initial states in the set it covers.

All three are **estimates** by simulation at the points they try.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from . import checks
from .engine import METRICS, STATUS_NAMES, SolverOptions, Trajectory
from .errors import InvalidInput
from .montecarlo import montecarlo
from .results import MonteCarloResult
from .specification import Specification
from .sampling import Box, as_box, free_dimensions, map_joint, map_unit, sample_unit, scaled_box
from .study import as_simulator, pick_metrics

__all__ = ["worst_case", "WorstCase", "robustness_margin", "Margin", "check_certificate", "CertificateCheck"]


@dataclass(repr=False)
class WorstCase:
    """The result of :func:`worst_case`.

    Attributes
    ----------
    theta : (p,) ndarray
    x0 : (n,) ndarray
    value : float
        The metric there (NaN for a failed trajectory without a value).
    status : str
        How the worst trajectory's integration ended.
    passed : bool
        Whether it meets the specification.
    metric : str
    trajectory : Trajectory or None
        Re-simulated on ``t`` (when given).
    evaluations : int
        Trajectories simulated by the search.
    search : scipy.optimize.OptimizeResult
        Differential evolution's own result (its x is in the search coordinates).
    """

    theta: np.ndarray
    x0: np.ndarray
    value: float
    status: str
    passed: bool
    metric: str
    trajectory: Trajectory | None
    evaluations: int
    search: Any

    def __repr__(self) -> str:
        return (
            f"WorstCase({self.metric} = {self.value:.6g} [{self.status}, {'passes' if self.passed else 'fails'}] at θ = {self.theta.tolist()}, "
            f"x0 = {self.x0.tolist()}; an estimate: the worst of {self.evaluations} simulated trajectories, not a bound)"
        )


def worst_case(
    sim: Any,
    metric: str = "ise",
    box: Any = None,
    x0_box: Any = None,
    *,
    x0: Any = None,
    t_final: float,
    t: Any = None,
    failures: str = "worst",
    popsize: int = 15,
    maxiter: int = 60,
    tol: float = 1e-3,
    seed: int = 0,
    vertices: bool = True,
    rtol: Any = None,
    atol: Any = None,
    threads: int | None = None,
    spec: Specification | None = None,
) -> WorstCase:
    """The θ ∈ Θ (and x0 in ``x0_box``) that maximize ``metric``, by differential evolution.

    Parameters
    ----------
    sim : Simulator (or a closed loop with one)
    metric : str
        A metric (per-output ones: the largest over outputs) or a column (``"ise[1]"``).
    box, x0_box
        The search box of θ, and optionally of x0 (else ``x0`` is fixed).
    t_final : float
    t : (T,) array_like, optional
        Grid on which the worst trajectory is re-simulated.
    failures : {"worst", "ignore"}
        Trajectories that fail the specification count as worse than any value (the search
        then finds failures, and among failures the one with the largest metric; a failure
        without a value, such as a diverged run, ranks worst), or are never chosen.
    popsize, maxiter, tol, seed
        Passed to :func:`scipy.optimize.differential_evolution` (``vectorized=True``,
        ``updating="deferred"``: one engine sweep per generation).
    vertices : bool
        Also score the 2**d corners of the search box (d ≤ 12) and keep the worst overall.
    x0 : (n,) array_like, optional
        A fixed initial state (instead of ``x0_box``).
    rtol, atol, threads
        As :func:`robustiol.montecarlo` (default tolerances: :class:`robustiol.SolverOptions`).
    spec : Specification, optional
        What counts as a failure (default :class:`robustiol.Specification`).

    Returns
    -------
    WorstCase
        ``passed`` says whether the worst point meets the specification. An estimate: the worst
        of the trajectories the search simulated (the corners included), not a bound over the box.
    """
    from scipy.optimize import differential_evolution

    sim, default_box = as_simulator(sim)
    box = default_box if box is None else box
    c = sim.compiled
    if failures not in ("worst", "ignore"):
        raise InvalidInput(f"failures must be 'worst' or 'ignore', got {failures!r}")
    if not isinstance(metric, str) or metric.split("[")[0] not in METRICS:
        raise InvalidInput(f"unknown metric {metric!r}; the engine reports {list(METRICS)}")
    base = metric.split("[")[0]
    t_final = checks.number(t_final, "t_final", positive=True)
    popsize = checks.integer(popsize, "popsize", minimum=1)
    maxiter = checks.integer(maxiter, "maxiter", minimum=1)
    tol = checks.number(tol, "tol", positive=True)
    seed = checks.integer(seed, "seed", minimum=0)
    threads = checks.threads(threads)
    vertices = checks.flag(vertices, "vertices")
    SolverOptions.resolve(rtol=rtol, atol=atol)  # tolerances checked before the search starts
    spec = Specification() if spec is None else spec
    if not isinstance(spec, Specification):
        raise InvalidInput(f"spec must be a robustiol.Specification, got {type(spec).__name__}")
    sim = sim.with_settings(**spec.band())
    sim, _ = pick_metrics(sim, [base])
    pbox = as_box(box, sim.parameters.names, what="box")
    boxes = [pbox]
    if x0_box is not None:
        if x0 is not None:
            raise InvalidInput("give x0 (fixed) or x0_box (searched), not both")
        boxes.append(as_box(x0_box, c.states, what="x0_box"))
    elif x0 is None:
        raise InvalidInput("x0 or x0_box is required")
    d = free_dimensions(boxes)
    fixed_x0 = None
    if x0_box is None:
        try:
            fixed_x0 = np.asarray(x0, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"x0 must be numeric, shape ({c.n},): {exc}") from None
        if fixed_x0.shape != (c.n,) or not np.isfinite(fixed_x0).all():
            raise InvalidInput(f"x0 must be a finite initial state of shape ({c.n},), got {fixed_x0.tolist()!r}")
    count = [0]

    def points(u: np.ndarray) -> tuple[np.ndarray, Any]:
        parts = map_joint(u, boxes)
        return parts[0], (parts[1] if len(parts) > 1 else fixed_x0)

    def score(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        th, xx = points(np.clip(u, 0.0, 1.0))
        res = sim.sweep(th, xx, t_final, rtol=rtol, atol=atol, threads=threads, allow_outside_box=True)
        count[0] += th.shape[0]
        view = MonteCarloResult(th, np.broadcast_to(xx, (th.shape[0], c.n)), res.status, res.metrics, sim.parameters.names,
                                c.states, specification=spec)
        v = np.asarray(view.values(metric), dtype=np.float64)
        return v, res.status, view.passed

    big = 1e150  # a failure's score: beyond any metric, and its square (DE's spread test) is finite

    def failure_score(v: np.ndarray) -> np.ndarray:
        """Failures rank above every passing point and among themselves by their value: −big·(2 −
        1/(1 + v)) falls from −big (v = 0) towards −2·big as v grows, −2·big for a failure
        without a finite value (a diverged run). So the search and the corners keep the failure
        with the largest metric, not whichever failure came first."""
        with np.errstate(invalid="ignore", over="ignore"):
            w = np.where(np.isfinite(v), np.maximum(v, 0.0), np.inf)
            return -big * (2.0 - 1.0 / (1.0 + w))

    failed: list[BaseException] = []

    def objective(U: np.ndarray) -> np.ndarray:
        # SciPy rewrites a TypeError raised in here as a complaint about its map function:
        # any error is kept and raised as it was, after the search has stopped.
        if failed:
            return np.full(np.atleast_2d(U.T).shape[0], big)
        try:
            v, _, passed = score(np.atleast_2d(U.T))
        except Exception as exc:
            failed.append(exc)
            return np.full(np.atleast_2d(U.T).shape[0], big)
        bad = ~passed | ~np.isfinite(v)
        return np.where(bad, failure_score(v) if failures == "worst" else big, -np.clip(v, -big / 2, big / 2))

    score(np.full((1, d), 0.5))  # one trajectory at the centre: every argument meets the engine before the search

    if d == 0:
        u_best = np.zeros((1, 0))
        search = None
    else:
        kw: dict[str, Any] = dict(
            bounds=[(0.0, 1.0)] * d, popsize=popsize, maxiter=maxiter, tol=tol, vectorized=True,
            updating="deferred", polish=False, init="sobol" if d > 1 else "latinhypercube",
        )
        try:
            search = differential_evolution(objective, rng=seed, **kw)
        except TypeError:  # SciPy < 1.15 names it seed
            search = differential_evolution(objective, seed=seed, **kw)
        if failed:
            raise failed[0]
        u_best = np.asarray(search.x, dtype=np.float64).reshape(1, d)
        f_best = float(search.fun)
        if vertices and d <= 12:
            corners = np.array(list(itertools.product((0.0, 1.0), repeat=d)))
            fc = objective(corners.T)
            if failed:
                raise failed[0]
            j = int(np.argmin(fc))
            if fc[j] < f_best:
                u_best = corners[j : j + 1]
    v, st, passed = score(u_best)
    th, xx = points(u_best)
    x0_best = np.asarray(xx, dtype=np.float64).reshape(-1, c.n)[0]
    traj = None if t is None else sim.simulate(x0_best, t, th[0], rtol=rtol, atol=atol, allow_outside_box=True)
    return WorstCase(
        theta=th[0].copy(),
        x0=x0_best.copy(),
        value=float(v[0]),
        status=STATUS_NAMES[int(st[0])],
        passed=bool(passed[0]),
        metric=metric,
        trajectory=traj,
        evaluations=count[0],
        search=search,
    )


@dataclass(repr=False)
class Margin:
    """The result of :func:`robustness_margin`.

    Attributes
    ----------
    s : float
        The largest scaling found with every sample passing the specification (an estimate:
        sampled, a lower bound of the true margin over these samples, within ``tol``); 0 when
        even the nominal point fails.
    s_fail : float or None
        The smallest scaling found with a failure (None: all ok up to ``s_max``).
    box : Box
        The θ box scaled by ``s``.
    result : MonteCarloResult
        The study at ``s``.
    evaluations : int
        Studies run.
    """

    s: float
    s_fail: float | None
    box: Box
    result: MonteCarloResult
    evaluations: int

    def __repr__(self) -> str:
        n = self.result.n
        if self.s_fail == 0.0:
            return f"Margin(none: samples fail the specification already at the nominal θ_o; an estimate from {n} samples)"
        est = f"an estimate from {n} samples per scaling, {self.evaluations} scalings, not a bound"
        if self.s_fail is None:
            return f"Margin(s ≥ {self.s:.6g}: no failure up to s_max, the search's cap; {self.box!r}; {est})"
        return f"Margin(s = {self.s:.6g}, fails at {self.s_fail:.6g}; {self.box!r}; {est})"


def robustness_margin(
    sim: Any,
    box: Any = None,
    *,
    nominal: Any = None,
    x0: Any = None,
    x0_box: Any = None,
    t_final: float,
    n: int = 256,
    theta: str = "sobol",
    vertices: bool = True,
    s_max: float = 4.0,
    tol: float = 1e-3,
    seed: int = 0,
    rtol: Any = None,
    atol: Any = None,
    threads: int | None = None,
    spec: Specification | None = None,
) -> Margin:
    """The largest s for which every sample of the box scaled by s about θ_o meets the
    specification.

    The same unit samples (``n`` from ``theta``, plus the 2**p corners when ``vertices``) are
    mapped into each scaled box :func:`robustiol.sampling.scaled_box`, so the answer is
    monotone in the samples; s is bisected on [0, ``s_max``] to ``tol``. Scaled boxes may leave
    the physical range of a parameter (s > 1): choose ``s_max`` accordingly.

    Parameters
    ----------
    sim : Simulator (or a closed loop with one)
    box : mapping name → (low, high), or (p, 2) array_like
        The θ box at s = 1 (default: the closed loop's model box).
    nominal : (p,) array_like or mapping parameter → value, optional
        The centre of the scaling (default the simulator's θ_o).
    x0, x0_box
        A fixed initial state, or a box of initial states sampled once (uniform).
    t_final : float
    n : int
        Samples of the unit box (the corners come on top when ``vertices``).
    theta : str
        Sampler of the unit box (:data:`robustiol.sampling.SAMPLERS`).
    vertices : bool
        Add the 2**p corners (p ≤ 12).
    s_max, tol : float
        Search interval [0, s_max] and bisection tolerance.
    seed : int
    rtol, atol, threads
        As :func:`robustiol.montecarlo` (default tolerances: :class:`robustiol.SolverOptions`).
    spec : Specification, optional
        What every sample must meet (default :class:`robustiol.Specification`: the integration
        ends ok and every output settles into its band by ``t_final``).

    Returns
    -------
    Margin
        ``s = 0`` with ``s_fail = 0`` when even the nominal point fails ("no margin").
    """
    sim, default_box = as_simulator(sim)
    box = default_box if box is None else box
    c = sim.compiled
    pbox = as_box(box, sim.parameters.names, what="box")
    th_o = sim.parameters.vector(nominal, what="nominal")
    if not (np.isfinite(s_max) and s_max > 0) or not (tol > 0):
        raise InvalidInput(f"s_max and tol must be > 0, got {s_max!r}, {tol!r}")
    scaled_box(pbox, th_o, 1.0)  # checks that θ_o lies in the box
    u = sample_unit(n, pbox.d, theta, np.random.SeedSequence(seed))
    if vertices and pbox.d <= 12:
        u = np.vstack([u, sample_unit(None, pbox.d, "vertices")])
    x0_arr = None
    if x0_box is not None:
        x0_arr = map_unit(sample_unit(u.shape[0], c.n, "uniform", np.random.SeedSequence(seed + 1)), as_box(x0_box, c.states, what="x0_box"))
    runs = [0]

    def study(s: float) -> MonteCarloResult:
        b = scaled_box(pbox, th_o, s)
        runs[0] += 1
        return montecarlo(
            sim, theta=map_unit(u, b), box=b, x0=x0 if x0_arr is None else x0_arr, t_final=t_final,
            metrics=["t_end"], rtol=rtol, atol=atol, threads=threads, progress=False, spec=spec,
        )

    lo_res = study(0.0)
    if not lo_res.passed.all():
        return Margin(0.0, 0.0, scaled_box(pbox, th_o, 0.0), lo_res, runs[0])
    hi_res = study(float(s_max))
    if hi_res.passed.all():
        return Margin(float(s_max), None, scaled_box(pbox, th_o, s_max), hi_res, runs[0])
    lo, hi = 0.0, float(s_max)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        r = study(mid)
        if r.passed.all():
            lo, lo_res = mid, r
        else:
            hi = mid
    return Margin(lo, hi, scaled_box(pbox, th_o, lo), lo_res, runs[0])


@dataclass(repr=False)
class CertificateCheck:
    """The result of :func:`check_certificate`: the certificate's claim against simulation.

    Attributes
    ----------
    passed : bool
        No trajectory left the region or failed to integrate, and every one ended within the
        certified bound on √V at t_final.
    samples : int
    left_region : int
        Trajectories that left the region (status ``left_box``).
    failed : int
        Trajectories whose integration did not end ok otherwise.
    worst_ratio : float
        max over the samples of √V(t_final) / (the certified bound on it): ≤ 1 when the claim holds.
    worst_offset : (r,) ndarray
        The largest |z̄_i(t_final)| observed (a lower estimate of what the certificate bounds
        by ``certificate.offset_bound`` ultimately).
    bound_at_t_final : float
        The certified bound on √V(t_final) from the largest √V(0) of the samples.
    result : MonteCarloResult
    """

    passed: bool
    samples: int
    left_region: int
    failed: int
    worst_ratio: float
    worst_offset: np.ndarray
    bound_at_t_final: float
    result: MonteCarloResult

    def __repr__(self) -> str:
        return (f"CertificateCheck({'passed' if self.passed else 'FAILED'} (an estimate: simulation of {self.samples} samples, "
                f"evidence for the certificate, not part of it): left the region "
                f"{self.left_region}, failed {self.failed}, worst √V(t_f)/bound {self.worst_ratio:.4g}, worst offsets "
                f"{np.array2string(self.worst_offset, precision=4)})")


def check_certificate(
    certificate: Any,
    loop: Any,
    n: int = 1024,
    *,
    t_final: float,
    seed: int = 0,
    threads: int | None = None,
    rtol: Any = None,
    atol: Any = None,
) -> CertificateCheck:
    """Checks a :class:`~robustiol.certificate.LoopCertificate` by simulation: initial states
    sampled in the claim's set (z̄ uniform in the ellipsoid z̄ᵀX⁻¹z̄ ≤ c, η uniform in its box),
    θ over Θ (jointly, Sobol), the nonlinear loop with the region as its state box.

    Parameters
    ----------
    certificate : LoopCertificate
        From :func:`robustiol.certificate.certify` (``exists`` must be True).
    loop : ClosedLoop
        The loop of the certified design (same K).
    n : int
        Samples.
    t_final : float
    seed, threads, rtol, atol
        As :func:`robustiol.montecarlo`.

    Returns
    -------
    CertificateCheck
    """
    cert = certificate
    if not getattr(cert, "exists", False):
        raise InvalidInput("the certificate does not exist: there is no claim to check")
    lin = loop.lin
    Ki = loop.simulator.Ki
    K_loop = np.asarray(loop.K, dtype=float) if Ki is None else np.hstack([loop.K, Ki])
    K_cert = np.asarray(getattr(cert, "K", np.zeros((0, 0))), dtype=float)
    if K_cert.size and (K_loop.shape != K_cert.shape or not np.allclose(K_loop, K_cert, rtol=1e-12, atol=0.0)):
        raise InvalidInput(f"the loop's gain {np.array2string(K_loop, precision=6)} is not the certified design's "
                           f"{np.array2string(K_cert, precision=6)}: the certificate says nothing about this loop; "
                           "build it from the design (ClosedLoop(lin, op, design))")
    M = lin.model
    states = list(M.states)
    zi = [states.index(z) for z in lin.z_flat]
    ei = [states.index(e) for e in lin.eta]
    r, p = len(zi), M.p
    from scipy.stats import qmc

    u = qmc.Sobol(r + len(ei) + p + 1, scramble=True, seed=seed).random(_check_n(n))
    gauss = np.random.default_rng(seed).standard_normal((u.shape[0], r))
    direction = gauss / np.linalg.norm(gauss, axis=1, keepdims=True)
    radius = u[:, 0] ** (1.0 / r)  # uniform in the unit ball
    # An offset-free design's claim is on ζ = (z̄, ξ) and the engine starts at ξ = 0: the starts
    # are its section ξ = 0, {z̄ᵀ P_z̄z̄ z̄ ≤ c}, and what is seen at the end, z̄ᵀ (X_z̄z̄)⁻¹ z̄, is
    # at most ζᵀ X⁻¹ ζ (a Schur complement), so checking it against the bound checks the claim.
    P_start = cert.P[:r, :r]
    P_end = np.linalg.inv(cert.X[:r, :r])
    L = np.linalg.cholesky(np.linalg.inv(P_start))
    zbar = math.sqrt(cert.c_region) * (direction * radius[:, None]) @ L.T
    x0 = np.empty((u.shape[0], M.n))
    x0[:, zi] = cert.z_s + zbar
    for j, k in enumerate(ei):
        lo, hi = cert.region[k]
        x0[:, k] = lo + (hi - lo) * u[:, 1 + j]
    th = cert.theta_box[:, 0] + (cert.theta_box[:, 1] - cert.theta_box[:, 0]) * u[:, 1 + len(ei): 1 + len(ei) + p]
    boxed = loop.with_gain(loop.K, x_limits=(cert.region[:, 0], cert.region[:, 1]))
    res = montecarlo(boxed, theta=th, x0=x0, t_final=t_final, metrics=["final_x", "t_end"], seed=seed, threads=threads,
                     rtol=rtol, atol=atol, progress=False, spec=Specification(settled=False))
    sqrtV0 = np.sqrt(np.einsum("ij,jk,ik->i", zbar, P_start, zbar))
    zf = res.metrics["final_x"][:, zi] - cert.z_s
    sqrtVf = np.sqrt(np.einsum("ij,jk,ik->i", zf, P_end, zf))
    bound = cert.sqrt_V_bound(t_final, sqrtV0)
    left = int(np.sum(res.status == STATUS_NAMES.index("left_box")))
    failed = int(np.sum(res.status != 0)) - left
    ok = res.status == 0
    ratio = float(np.max(sqrtVf[ok] / bound[ok])) if ok.any() else math.nan
    worst = np.max(np.abs(zf[ok]), axis=0) if ok.any() else np.full(r, np.nan)
    # 1e-3 of slack covers the integration error of the simulated √V (rtol 1e-6 on the states).
    passed = left == 0 and failed == 0 and ratio <= 1.0 + 1e-3
    return CertificateCheck(passed, res.n, left, failed, ratio, worst, float(cert.sqrt_V_bound(t_final, sqrtV0.max())), res)


def _check_n(n: Any) -> int:
    return checks.integer(n, "n", minimum=1)
