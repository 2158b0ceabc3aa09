"""The assumptions of the paper's Theorem 2 over the whole box Θ, not only at θ_o.

Theorem 2 needs, for every θ ∈ Θ, zero dynamics that are stable where the loop operates, and a
characteristic matrix β that stays invertible. :meth:`robustiol.IOLinearization.is_minimum_phase`
looks at one Jacobian, at x_s and θ_o; :func:`zero_dynamics_over_theta` answers for the box and
a region of the states, and says how each answer was reached:

* **the equilibria of the zero dynamics in the region**, for θ on a grid over Θ (corners
  included): the steady states with the outputs at their set-points, y = y_s, found from many
  starts in the region — so a second branch (the CSTR's near C_A ≈ 0.012) is reported, not only
  the operating one. Each is classified by the invariant zeros of the linearization there (the
  eigenvalues of the zero dynamics' Jacobian: the finite generalized eigenvalues of the
  Rosenbrock pencil [[A − sI, B], [C, 0]]; Zhou, Doyle & Glover 1996, §3.11): stable, unstable,
  or critical (on the imaginary axis: undecided). These are **estimates** — sampled over Θ.
* **contraction of the zero dynamics on the region for every θ** — **certified**, when the
  normal-form coordinates z and η are states of the model and the uncertainty does not reach the
  chains (the common case: z are the outputs and their derivatives). Then the zero dynamics of
  the true plant are η̇ = q(η, θ) with z held at z_s and u = −β(x, θ)⁻¹α(x, θ), and a certified
  enclosure (:mod:`robustiol.bounds`) of the symmetric part of ∂q/∂η that is negative definite
  over region × Θ (its Gershgorin bound < 0; for one η, ∂q/∂η < 0) makes them contracting there
  (Lohmiller & Slotine 1998): at most one equilibrium in the region, exponentially stable, for
  every θ.
* **β nonsingular**: certified enclosures of det β_o(x) over the region (the inner loop's
  matrix) and of det β(x, θ) over region × Θ (the true plant's, Assumption 5); nonsingular when
  they exclude 0.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.linalg as sla
import sympy as sp
from scipy.optimize import root

from ._symbolic import lie_derivative, magnitude
from .bounds import BOUND_MAX_BOXES, BOUND_REL_TOL, certified_max, certified_range
from .errors import InvalidInput
from .iolin import IOLinearization, classify_eigenvalues
from .operating_point import OperatingPoint

__all__ = ["Equilibrium", "ZeroDynamicsReport", "zero_dynamics_over_theta", "zero_dynamics_at_corners"]


@dataclass(frozen=True)
class Equilibrium:
    """An equilibrium of the zero dynamics (a steady state with y = y_s) at one θ.

    Attributes
    ----------
    theta : dict str → float
        Physical parameter values.
    x : (n,) ndarray
    u : (m,) ndarray
    zeros : (n − r,) complex ndarray
        Eigenvalues of the zero dynamics' Jacobian there (invariant zeros).
    stable : bool or None
        True: all zeros in the open left half-plane; False: one to the right; None: critical.
    operating : bool
        The equilibrium on the operating branch (nearest x_s).
    """

    theta: dict[str, float]
    x: np.ndarray
    u: np.ndarray
    zeros: np.ndarray
    stable: bool | None
    operating: bool

    def __repr__(self) -> str:
        st = {True: "stable", False: "UNSTABLE", None: "critical"}[self.stable]
        th = ", ".join(f"{k}={v:.4g}" for k, v in self.theta.items())
        zs = ", ".join(f"{complex(z):.4g}" for z in self.zeros)
        return f"Equilibrium({th}: x = {np.array2string(self.x, precision=5)}, zeros [{zs}], {st})"


@dataclass(frozen=True)
class ZeroDynamicsReport:
    """What :func:`zero_dynamics_over_theta` found.

    Attributes
    ----------
    verdict : str
        ``"stable"`` (the operating equilibrium is stable at every θ examined, certified or
        sampled as ``certified`` says), ``"unstable"`` (it is unstable at some θ: see
        ``offending``) or ``"undecided"`` (critical at some θ, none unstable).
    certified : bool
        Whether ``verdict == "stable"`` rests on the certified contraction argument (for every
        θ ∈ Θ and the whole region) rather than on the θ samples.
    contracting : bool or None
        Certified contraction of the zero dynamics on the region for every θ (None: the
        argument does not apply to this model, see ``notes``).
    contraction_bound : float or None
        The certified upper bound of the largest eigenvalue of the symmetric part of ∂q/∂η over
        region × Θ (< 0: contracting).
    equilibria : tuple of Equilibrium
        Every equilibrium found in the region, over the θ samples.
    offending : tuple of Equilibrium
        The unstable or critical equilibria on the operating branch.
    other_branches : tuple of Equilibrium
        Equilibria in the region other than the operating one (a second steady state).
    beta_nominal : (float, float) or None
        Certified enclosure of det β_o(x) over the region.
    beta_true : (float, float) or None
        Certified enclosure of det β(x, θ) over region × Θ.
    beta_nonsingular : bool or None
        Both enclosures exclude 0 (certified); None when they could not be computed.
    region : (n, 2) ndarray
    notes : tuple of str
    """

    verdict: str
    certified: bool
    contracting: bool | None
    contraction_bound: float | None
    equilibria: tuple[Equilibrium, ...]
    offending: tuple[Equilibrium, ...]
    other_branches: tuple[Equilibrium, ...]
    beta_nominal: tuple[float, float] | None
    beta_true: tuple[float, float] | None
    beta_nonsingular: bool | None
    region: np.ndarray
    notes: tuple[str, ...] = field(default=())

    def summary(self) -> str:
        """A readable account."""
        how = "certified: contracting on the region for every θ" if self.certified else "sampled over Θ (an estimate)"
        lines = [f"zero dynamics over Θ: {self.verdict} ({how})"]
        if self.contraction_bound is not None:
            lines.append(f"  certified bound on the symmetric part of ∂q/∂η over region × Θ: {self.contraction_bound:.6g}")
        op = [e for e in self.equilibria if e.operating]
        if op:
            re = [float(np.max(e.zeros.real)) if e.zeros.size else -math.inf for e in op]
            lines.append(f"  operating equilibrium at {len(op)} θ samples: largest Re(zero) {max(re):.6g}")
        for e in self.offending:
            lines.append(f"  offending: {e!r}")
        for e in self.other_branches[:6]:
            lines.append(f"  another equilibrium in the region: {e!r}")
        if self.beta_nominal is not None:
            lines.append(f"  det β_o(x) over the region ∈ [{self.beta_nominal[0]:.6g}, {self.beta_nominal[1]:.6g}] (certified)")
        if self.beta_true is not None:
            lines.append(f"  det β(x, θ) over region × Θ ∈ [{self.beta_true[0]:.6g}, {self.beta_true[1]:.6g}] (certified)")
        for n in self.notes:
            lines.append(f"  note: {n}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"ZeroDynamicsReport({self.verdict}, certified={self.certified}, equilibria={len(self.equilibria)}, "
                f"beta_nonsingular={self.beta_nonsingular})")


def _region(model: Any, region: Any) -> np.ndarray:
    names = [s.name for s in model.states]
    if isinstance(region, Mapping):
        box = np.full((model.n, 2), np.nan)
        for key, val in region.items():
            name = key.name if isinstance(key, sp.Symbol) else str(key)
            if name not in names:
                raise InvalidInput(f"region: {key!r} is not a state; the states are {names}")
            box[names.index(name)] = [float(v) for v in val]
    else:
        box = np.array(region, dtype=float)
    if box.shape != (model.n, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] > box[:, 1]):
        raise InvalidInput(f"region must give a finite (low, high) with low ≤ high for every state {names}")
    return box


def _theta_points(space: Any, grid: int) -> np.ndarray:
    """Physical θ: a grid^p grid over the box for p ≤ 3 (corners included), else the 2^p
    corners (p ≤ 10) and the centre."""
    p = space.p
    lo, hi = space.low, space.high
    if p <= 3:
        axes = [np.unique(np.linspace(a, b, grid)) for a, b in zip(lo, hi)]
        pts = np.array(list(itertools.product(*axes)), dtype=float)
    else:
        corners = np.array(list(itertools.product(*[(a, b) for a, b in zip(lo, hi)])))[: 2**10]
        pts = np.vstack([corners, 0.5 * (lo + hi)])
    return pts.reshape(-1, p)


def _true_lie(model: Any, lin: IOLinearization) -> tuple[sp.Matrix, sp.Matrix, list[list[sp.Expr]]]:
    """α(x, θ), β(x, θ) of the true plant (relative degrees of ``lin``) and its chains L_f^k h."""
    states = list(model.states)
    f, g = sp.Matrix(model.f), sp.Matrix(model.g)
    alpha, rows, chains = [], [], []
    for i, ri in enumerate(lin.relative_degrees):
        chain = [sp.sympify(model.h[i])]
        for _ in range(ri):
            chain.append(lie_derivative(chain[-1], f, states))
        alpha.append(chain[ri])
        rows.append([lie_derivative(chain[ri - 1], g[:, j], states) for j in range(model.m)])
        chains.append(chain)
    return sp.Matrix(alpha), sp.Matrix(rows), chains


def _equilibria(model: Any, op: OperatingPoint, box: np.ndarray, thetas: np.ndarray, starts: int, seed: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(θ index, x, u) of the steady states with y = y_s in the box, per θ."""
    n, m = model.n, model.m
    states, inputs, params = list(model.states), list(model.inputs), list(model.parameters)
    csubs = {s: sp.Float(v) for s, v in model.constants.items()}
    ys = np.asarray(op.y, dtype=float)
    dyn = [(model.f[i] + sum(model.g[i, j] * inputs[j] for j in range(m))).subs(csubs) for i in range(n)]
    outs = [(model.h[i] - sp.Float(ys[i])).subs(csubs) for i in range(m)]
    eqs = dyn + outs
    w = states + inputs
    F = sp.lambdify([w, params], eqs, "numpy", cse=True)
    J = sp.lambdify([w, params], sp.Matrix(eqs).jacobian(w), "numpy", cse=True)
    S = sp.lambdify([w, params], [magnitude(e) for e in dyn] + [sp.Abs(model.h[i].subs(csubs)) + abs(ys[i]) for i in range(m)],
                    "numpy", cse=True)
    rng = np.random.default_rng(seed)
    lo, hi = box[:, 0], box[:, 1]
    guesses = [np.asarray(op.x, dtype=float)] + [lo + (hi - lo) * rng.uniform(size=n) for _ in range(max(starts - 1, 0))]
    u0 = np.asarray(op.u, dtype=float)
    out = []
    for k, th in enumerate(thetas):
        found: list[np.ndarray] = []
        for g0 in guesses:
            with np.errstate(all="ignore"):
                try:
                    sol = root(lambda v: np.asarray(F(v, th), dtype=float).reshape(-1), np.concatenate([g0, u0]),
                               jac=lambda v: np.asarray(J(v, th), dtype=float).reshape(len(eqs), len(w)),
                               method="hybr", options={"xtol": 1e-13})
                except (ValueError, ZeroDivisionError, OverflowError, FloatingPointError, np.linalg.LinAlgError):
                    continue
                v = sol.x
                if not np.all(np.isfinite(v)):
                    continue
                r = np.abs(np.asarray(F(v, th), dtype=float).reshape(-1))
                scale = np.abs(np.asarray(S(v, th), dtype=float).reshape(-1)) + np.abs(np.asarray(J(v, th), dtype=float).reshape(len(eqs), len(w))) @ (np.abs(v) + 1e-3)
            if not np.all(r <= 1e-9 * np.maximum(scale, 1e-300)):
                continue
            x = v[:n]
            if np.any(x < lo - 1e-9 * np.maximum(1, np.abs(lo))) or np.any(x > hi + 1e-9 * np.maximum(1, np.abs(hi))):
                continue
            if any(np.all(np.abs(x - y) <= 1e-6 * np.maximum(1, np.abs(y))) for y in found):
                continue
            found.append(x)
            out.append((k, x, v[n:]))
    return out


def _invariant_zeros(model: Any, x: np.ndarray, u: np.ndarray, th: np.ndarray) -> tuple[np.ndarray, float]:
    """The finite invariant zeros of the linearization at (x, u, θ), and ‖A‖ (their scale)."""
    n, m = model.n, model.m
    states, inputs, params = list(model.states), list(model.inputs), list(model.parameters)
    csubs = {s: sp.Float(v) for s, v in model.constants.items()}
    rhs = sp.Matrix([model.f[i] + sum(model.g[i, j] * inputs[j] for j in range(m)) for i in range(n)]).subs(csubs)
    A = np.asarray(sp.lambdify([states, inputs, params], rhs.jacobian(states), "numpy")(x, u, th), dtype=float).reshape(n, n)
    B = np.asarray(sp.lambdify([states, inputs, params], rhs.jacobian(inputs), "numpy")(x, u, th), dtype=float).reshape(n, m)
    C = np.asarray(sp.lambdify([states], sp.Matrix(model.h).subs(csubs).jacobian(states), "numpy")(x), dtype=float).reshape(m, n)
    Mp = np.block([[A, B], [C, np.zeros((m, m))]])
    Np = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((m, n + m))]])
    ev = sla.eigvals(Mp, Np)
    finite = ev[np.isfinite(ev) & (np.abs(ev) < 1e12 * (1 + np.linalg.norm(A, 2)))]
    return finite, float(np.linalg.norm(A, 2))


def zero_dynamics_at_corners(lin: IOLinearization, op: OperatingPoint, box: np.ndarray, *, starts: int = 2,
                             seed: int = 0) -> tuple[str, list[Equilibrium], int, int]:
    """A quick, sampled look at the zero dynamics over Θ: the operating equilibrium (y = y_s, in
    ``box``) at each corner of Θ and its centre (p ≤ 10; else 2^10 corners), classified by its
    invariant zeros. An estimate — :func:`zero_dynamics_over_theta` examines a grid and certifies.

    Returns
    -------
    verdict : str
        ``"stable"``, ``"unstable"`` (unstable zeros at some corner) or ``"undecided"``.
    offending : list of Equilibrium
        The operating equilibria whose zeros are not all stable.
    examined : int
        θ points examined.
    missing : int
        θ points at which no equilibrium with y = y_s was found in the box.
    """
    M = lin.model
    space = M.theta
    if space.p == 0 or M.n == lin.r:
        return "stable", [], 0, 0
    thetas = _theta_points(space, 2) if space.p > 3 else np.vstack(
        [np.array(list(itertools.product(*zip(space.low, space.high))), dtype=float), 0.5 * (space.low + space.high)])
    x_s = np.asarray(op.x, dtype=float)
    width = np.maximum(box[:, 1] - box[:, 0], 1e-300)
    per: dict[int, Equilibrium] = {}
    for k, x, u in _equilibria(M, op, box, thetas, int(starts), int(seed)):
        d = float(np.max(np.abs(x - x_s) / width))
        if k in per and float(np.max(np.abs(per[k].x - x_s) / width)) <= d:
            continue
        zeros, scale = _invariant_zeros(M, x, u, thetas[k])
        per[k] = Equilibrium(dict(zip(space.names, map(float, thetas[k]))), x, u, zeros,
                             classify_eigenvalues(zeros, scale), True)
    offending = [e for e in per.values() if e.stable is not True]
    missing = len(thetas) - len(per)
    verdict = ("unstable" if any(e.stable is False for e in offending)
               else "undecided" if offending or missing else "stable")
    return verdict, offending, len(thetas), missing


def zero_dynamics_over_theta(
    lin: IOLinearization,
    op: OperatingPoint | None = None,
    *,
    region: Any,
    grid: int = 5,
    starts: int = 12,
    seed: int = 0,
    bound_tol: float = BOUND_REL_TOL,
    bound_budget: int = BOUND_MAX_BOXES,
) -> ZeroDynamicsReport:
    """Theorem 2's assumptions for every θ ∈ Θ: the zero dynamics' equilibria and stability in
    ``region``, and β nonsingular (see the module docstring for what is certified).

    Parameters
    ----------
    lin : IOLinearization
    op : OperatingPoint, optional
        The operating point (default ``lin.op``): its outputs are the set-points held.
    region : (n, 2) array_like or mapping state → (low, high)
        The box of states to examine (include every branch you want found, e.g. the physical
        range of a concentration).
    grid : int
        θ samples per parameter (p ≤ 3; beyond, the corners and the centre of Θ).
    starts : int
        Starts of the steady-state search per θ (x_s and random points of the region).
    seed : int
    bound_tol, bound_budget
        Of the certified searches (:func:`robustiol.bounds.certified_max`).

    Returns
    -------
    ZeroDynamicsReport
    """
    if not isinstance(lin, IOLinearization):
        raise InvalidInput(f"lin must be an IOLinearization, got {type(lin).__name__}")
    op = op if op is not None else lin.op
    if op is None:
        raise InvalidInput("an operating point is needed: pass op (see steady_state)")
    M = lin.model
    if isinstance(grid, bool) or int(grid) < 2 or int(starts) < 1:
        raise InvalidInput("grid must be ≥ 2 and starts ≥ 1")
    box = _region(M, region)
    x_s = np.asarray(op.x, dtype=float)
    if np.any(x_s < box[:, 0]) or np.any(x_s > box[:, 1]):
        raise InvalidInput("region must contain the operating point x_s")
    space = M.theta
    notes: list[str] = []
    params = list(M.parameters)
    Theta = np.column_stack([space.low, space.high]) if space.p else np.zeros((0, 2))
    thetas = _theta_points(space, int(grid)) if space.p else np.zeros((1, 0))

    # --- equilibria over the θ samples, classified by their invariant zeros (estimates) ---------
    eqs = _equilibria(M, op, box, thetas, int(starts), int(seed))
    equilibria: list[Equilibrium] = []
    per_theta: dict[int, list[int]] = {}
    for k, x, u in eqs:
        zeros, scale = _invariant_zeros(M, x, u, thetas[k])
        per_theta.setdefault(k, []).append(len(equilibria))
        equilibria.append(Equilibrium(dict(zip(space.names, map(float, thetas[k]))), x, u, zeros,
                                      classify_eigenvalues(zeros, scale), False))
    width = np.maximum(box[:, 1] - box[:, 0], 1e-300)
    for k, idx in per_theta.items():
        near = min(idx, key=lambda i: float(np.max(np.abs(equilibria[i].x - x_s) / width)))
        e = equilibria[near]
        equilibria[near] = Equilibrium(e.theta, e.x, e.u, e.zeros, e.stable, True)
    missing = [k for k in range(len(thetas)) if k not in per_theta]
    if missing:
        notes.append(f"no equilibrium with y = y_s found in the region at {len(missing)} of {len(thetas)} θ samples")
    operating = [e for e in equilibria if e.operating]
    offending = tuple(e for e in operating if e.stable is not True)
    others = tuple(e for e in equilibria if not e.operating)
    if any(e.stable is False for e in operating):
        verdict = "unstable"
    elif offending or missing:
        verdict = "undecided"
    else:
        verdict = "stable"

    # --- certified contraction on the region for every θ ----------------------------------------
    contracting: bool | None = None
    bound: float | None = None
    states = list(M.states)
    csubs = {s: sp.Float(v) for s, v in M.constants.items()}
    coord = [e for e in list(lin.z_flat) + list(lin.eta)]
    is_states = all(e in states for e in coord) and len(set(coord)) == len(coord)
    alpha_t, beta_t, chains = _true_lie(M, lin)
    nominal_chains = all(
        sp.simplify((chains[i][k] - lin.z[i][k]).subs(csubs)) == 0 for i in range(M.m) for k in range(lin.relative_degrees[i])
    )
    kw = dict(rel_tol=float(bound_tol), max_boxes=int(bound_budget))
    nr = M.n - lin.r
    if nr == 0:
        contracting = True
        bound = None
        notes.append("no zero dynamics (Σr_i = n)")
    elif not is_states:
        notes.append("contraction not certified: z and η are not states of the model (the argument needs them as coordinates)")
    elif not nominal_chains:
        notes.append("contraction not certified: the uncertain parameters reach the chains L_f^k h (k < r_i)")
    else:
        Bt = sp.Matrix(beta_t)
        ustar = -(Bt.adjugate(method="berkowitz") * sp.Matrix(alpha_t)) / Bt.det(method="berkowitz") if M.m <= 3 else -Bt.LUsolve(sp.Matrix(alpha_t))
        field_ = sp.Matrix(M.f) + sp.Matrix(M.g) * ustar
        eta = list(lin.eta)
        q = sp.Matrix([field_[states.index(e)] for e in eta])
        zs = lin.z_at(x_s)
        hold = {z: sp.Float(float(v)) for z, v in zip(lin.z_flat, zs)}
        Jq = q.jacobian(eta).subs(csubs).subs(hold)
        Ssym = (Jq + Jq.T) / 2
        eta_box = np.array([box[states.index(e)] for e in eta])
        syms = eta + params
        cbox = np.vstack([eta_box, Theta]) if params else eta_box
        try:
            if nr == 1:
                cm = certified_max(Ssym[0, 0], syms, cbox, mode="max", what="∂q/∂η of the zero dynamics", **kw)
                bound = cm.upper
            else:
                rows = [Ssym[i, i] + sum(sp.Abs(Ssym[i, j]) for j in range(nr) if j != i) for i in range(nr)]
                bound = max(certified_max(rw, syms, cbox, mode="max", mean_value=False, what="a Gershgorin row of ∂q/∂η", **kw).upper
                            for rw in rows)
            contracting = bound < 0
        except InvalidInput as exc:
            notes.append(f"contraction not certified: {exc}")
    certified = False
    if contracting:
        if verdict != "unstable":
            verdict, certified = "stable", True
        if others:
            notes.append("equilibria found on other branches although the zero dynamics are contracting on the region: "
                         "check the region (they should not exist there)")
    elif contracting is False:
        notes.append("the zero dynamics are not certified contracting on the whole region (the bound is ≥ 0): "
                     "the verdict rests on the θ samples")

    # --- β nonsingular ----------------------------------------------------------------------------
    beta_nom = beta_true = None
    nonsingular: bool | None = None
    try:
        det_o = sp.Matrix(lin.beta).subs(csubs).det(method="berkowitz")
        lo_o, hi_o, _ = certified_range(det_o, states, box, what="det β_o(x)", **kw)
        det_t = sp.Matrix(beta_t).subs(csubs).det(method="berkowitz")
        tbox = np.vstack([box, Theta]) if params else box
        lo_t, hi_t, _ = certified_range(det_t, states + params, tbox, what="det β(x, θ)", **kw)
        beta_nom, beta_true = (lo_o, hi_o), (lo_t, hi_t)
        nonsingular = bool((lo_o > 0 or hi_o < 0) and (lo_t > 0 or hi_t < 0))
        if not nonsingular:
            notes.append("det β may vanish in the region: the inner loop (or the relative degree) may fail there")
    except InvalidInput as exc:
        notes.append(f"β not checked: {exc}")
    return ZeroDynamicsReport(
        verdict=verdict,
        certified=certified,
        contracting=contracting,
        contraction_bound=bound,
        equilibria=tuple(equilibria),
        offending=offending,
        other_branches=others,
        beta_nominal=beta_nom,
        beta_true=beta_true,
        beta_nonsingular=nonsingular,
        region=box,
        notes=tuple(notes),
    )
