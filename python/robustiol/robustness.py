"""Beyond sampling: the worst case in the box, and how much larger the box may grow.

* :func:`worst_case` — a global search (SciPy ``differential_evolution``, each generation one
  batched engine sweep) for the θ (and x0) that maximize a metric; the box's vertices are
  scored too, since the worst case of many plants sits at a corner.
* :func:`robustness_margin` — the largest scaling s of the θ box about θ_o for which every
  sample of a study stays ``ok`` (bisection on s, the same unit samples at every s), so users
  learn how much more uncertainty the design tolerates.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .engine import METRICS, STATUS_NAMES, Trajectory
from .errors import InvalidInput
from .montecarlo import montecarlo
from .results import MonteCarloResult
from .specification import Specification
from .sampling import Box, as_box, free_dimensions, map_joint, map_unit, sample_unit, scaled_box
from .study import as_simulator, pick_metrics

__all__ = ["worst_case", "WorstCase", "robustness_margin", "Margin"]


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
            f"x0 = {self.x0.tolist()}; {self.evaluations} trajectories)"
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
        then finds failures), or are never chosen.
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
        ``passed`` says whether the worst point meets the specification.
    """
    from scipy.optimize import differential_evolution

    sim, default_box = as_simulator(sim)
    box = default_box if box is None else box
    c = sim.compiled
    if failures not in ("worst", "ignore"):
        raise InvalidInput(f"failures must be 'worst' or 'ignore', got {failures!r}")
    base = metric.split("[")[0]
    if base not in METRICS:
        raise InvalidInput(f"unknown metric {metric!r}; the engine reports {list(METRICS)}")
    spec = Specification() if spec is None else spec
    sim = sim.with_settings(**spec.band())
    sim, _ = pick_metrics(sim, [base])
    pbox = as_box(box, c.parameters, what="box")
    boxes = [pbox]
    if x0_box is not None:
        if x0 is not None:
            raise InvalidInput("give x0 (fixed) or x0_box (searched), not both")
        boxes.append(as_box(x0_box, c.states, what="x0_box"))
    elif x0 is None:
        raise InvalidInput("x0 or x0_box is required")
    d = free_dimensions(boxes)
    fixed_x0 = None if x0_box is not None else np.asarray(x0, dtype=np.float64).reshape(-1)
    if fixed_x0 is not None and fixed_x0.shape != (c.n,):
        raise InvalidInput(f"x0 must have shape ({c.n},), got {fixed_x0.shape}")
    count = [0]

    def points(u: np.ndarray) -> tuple[np.ndarray, Any]:
        parts = map_joint(u, boxes)
        return parts[0], (parts[1] if len(parts) > 1 else fixed_x0)

    def score(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        th, xx = points(np.clip(u, 0.0, 1.0))
        res = sim.sweep(th, xx, t_final, rtol=rtol, atol=atol, threads=threads)
        count[0] += th.shape[0]
        view = MonteCarloResult(th, np.broadcast_to(xx, (th.shape[0], c.n)), res.status, res.metrics, c.parameters,
                                c.states, specification=spec)
        v = np.asarray(view.values(metric), dtype=np.float64)
        return v, res.status, view.passed

    big = 1e150  # a failure's score: beyond any metric, and its square (DE's spread test) is finite

    def objective(U: np.ndarray) -> np.ndarray:
        v, _, passed = score(np.atleast_2d(U.T))
        bad = ~passed | ~np.isfinite(v)
        return np.where(bad, -big if failures == "worst" else big, -np.clip(v, -big / 2, big / 2))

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
        u_best = np.asarray(search.x, dtype=np.float64).reshape(1, d)
        f_best = float(search.fun)
        if vertices and d <= 12:
            corners = np.array(list(itertools.product((0.0, 1.0), repeat=d)))
            fc = objective(corners.T)
            j = int(np.argmin(fc))
            if fc[j] < f_best:
                u_best = corners[j : j + 1]
    v, st, passed = score(u_best)
    th, xx = points(u_best)
    x0_best = np.asarray(xx, dtype=np.float64).reshape(-1, c.n)[0]
    traj = None if t is None else sim.simulate(x0_best, t, th[0], rtol=rtol, atol=atol)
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
        if self.s_fail == 0.0:
            return "Margin(none: samples fail the specification already at the nominal θ_o)"
        above = "" if self.s_fail is None else f", fails at {self.s_fail:.6g}"
        return f"Margin(s = {self.s:.6g}{above}; {self.box!r})"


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
    pbox = as_box(box, c.parameters, what="box")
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
