"""What can honestly be claimed about the nonlinear loop: an ultimate bound in an invariant ellipsoid.

The paper's Theorem 2 argues asymptotic stability with V = zᵀz; that does not survive a close
read (the LMIs give the Lyapunov function zᵀX⁻¹z, and the rest of Lemma 2 does not vanish at the
set-point — the CSTR's has a constant term θ·(9.1e-4, 0.108)). What the design does give, with a
certified bound on the rest over a region, is **ultimate boundedness** (Khalil, *Nonlinear
Systems*, 3rd ed., §4.8 Thm 4.18 and §9.2; Boyd, El Ghaoui, Feron & Balakrishnan 1994, §5.2 on
invariant ellipsoids). :func:`certify` computes it from a verified design:

1. V(z̄) = z̄ᵀPz̄ with P = X⁻¹, X the design's certified Lyapunov matrix, and a decay rate α:
   (A_k + B_k K) X + X (A_k + B_k K)ᵀ + 2αX ≼ 0 at every vertex — so for every θ ∈ Θ (the
   polytope contains A(θ), B(θ): exactly for an affine A(θ), by the certified ψ ranges for
   "overbound"; not for "multimodel"). Checked by symmetric eigenvalues with a rounding
   tolerance (floating-point error analysis, as :class:`robustiol.synthesis.Certificate`).
2. The rest: |d_i| ≤ w_i while x is in the region (W_d of :func:`robustiol.characterize`,
   certified there by interval branch and bound; plus the input rest |Γ − Γ_s|·|v| with |v| =
   |Kz̄| bounded on the ellipsoid). Then ‖P^{1/2}d‖ ≤ δ = max over the box |d_i| ≤ w_i of
   √(dᵀPd) (a convex function: its maximum is at a corner) and
   d√V/dt ≤ −α√V + δ, so √V(t) ≤ e^{−αt}√V(0) + ρ(1 − e^{−αt}) with ρ = δ/α.
3. The region: with z and η states of the model, E_c = {z̄ᵀPz̄ ≤ c} keeps z inside the region
   for c ≤ c_region = min_i (distance of z_s,i to the region's faces)² / X_ii; the η part of the
   region is forward invariant when η̇ points inward on each of its faces for every z in E's
   bounding box and every θ (certified by interval enclosures of the closed loop's η̇).
4. If ρ² ≤ c_region, the set {z̄ ∈ E_{c_region}, η in its box} is invariant, and every
   trajectory starting there enters and stays in E_{ρ²}: |z̄_i| ≤ ρ√X_ii ultimately — the
   predicted worst offset. Otherwise there is no certificate, and :class:`LoopCertificate` says
   why (the rest too large for the decay rate, E empty, the zero dynamics leaving the region).

An offset-free design (``synthesize(..., integral=True)``) is certified the same way on the
augmented state ζ = (z̄, ξ), ξ̇ = C z̄, v = K_z z̄ + K_i ξ: the rest enters the z̄ rows only
(w = (w_z, 0)), the region bounds z̄ only (c_region from X's z̄ block), and ξ enters the η faces
and the input bounds through v, within the ellipsoid's bounding box. The claim is then on ζ;
for the trajectories the engine runs (ξ(0) = 0) it covers z̄(0)ᵀ(P_z̄z̄)z̄(0) ≤ c, and
z̄ᵀ(X_z̄z̄)⁻¹z̄ ≤ ζᵀPζ bounds what is seen of it. (That the offsets vanish at an equilibrium is
the integrators' doing and is not part of the claim.)

:func:`robustiol.robustness.check_certificate` checks the claim by simulation.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import sympy as sp

from .bounds import BOUND_MAX_BOXES, BOUND_REL_TOL, certified_max
from .errors import InvalidInput
from .synthesis import Design
from .uncertainty import CharacterizedModel

__all__ = ["LoopCertificate", "certify"]

_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class LoopCertificate:
    """The claim a verified design supports for the nonlinear closed loop (see the module
    docstring), or why there is none.

    Attributes
    ----------
    exists : bool
        Whether the conditions hold (``reasons`` says which failed otherwise).
    certified : bool
        Whether every ingredient is certified (a certified W_d, an exact or certified polytope,
        the η faces); with an estimated W_d the same arithmetic holds only as far as the
        estimate does.
    reasons : tuple of str
        Why there is no certificate, or what it rests on that is not certified.
    claim : str
        The statement, in words, that the numbers support.
    X, P : (r, r) ndarray
        The Lyapunov matrix and its inverse: V(z̄) = z̄ᵀPz̄.
    alpha : float
        Certified decay rate of V's square root (1/time).
    w : (r,) ndarray, or (r + m,) for an offset-free design (zeros in the integral rows)
        The bound on |d_i| used (with the input rest at |v| ≤ ``v_max``).
    delta : float
        max √(dᵀPd) over |d_i| ≤ w_i.
    rho : float
        δ/α: the ultimate bound on √V.
    c_region : float
        The level c of the claim: the initial states with z̄ᵀPz̄ ≤ c (and η in its box) are
        covered. The largest level with E_c inside the region in z, reduced (by factors of 10,
        down to ρ²) until the η box is certified invariant.
    v_max : (m,) ndarray
        max |(K z̄)_j| over E_{c_region}.
    offset_bound : (r,) ndarray
        ρ√X_ii: the ultimate bound on |z̄_i| (the predicted worst offset of each coordinate).
    start_bound : (r,) ndarray
        √(c_region X_ii): how far from z_s the initial states covered by the claim may be.
    eta_faces : dict str → float
        Per face of the η box, the certified bound on the outward component of η̇ (< 0 holds).
    z_names, eta_names : tuple of str
    z_s : (r,) ndarray
    region : (n, 2) ndarray
    theta_box : (p, 2) ndarray
        Θ in physical units.
    K : (m, r) or (m, r + m) ndarray
        The certified design's gain (v = K z̄, or K_z z̄ + K_i ξ): the claim holds for this loop
        only, and :func:`robustiol.check_certificate` refuses a loop with another gain.
    """

    exists: bool
    certified: bool
    reasons: tuple[str, ...]
    claim: str
    X: np.ndarray
    P: np.ndarray
    alpha: float
    w: np.ndarray
    delta: float
    rho: float
    c_region: float
    v_max: np.ndarray
    offset_bound: np.ndarray
    start_bound: np.ndarray
    eta_faces: dict[str, float] = field(default_factory=dict)
    z_names: tuple[str, ...] = ()
    eta_names: tuple[str, ...] = ()
    z_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    region: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    theta_box: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    K: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def sqrt_V_bound(self, t: float, sqrt_V0: Any) -> np.ndarray:
        """The certified bound on √V(t) from √V(0) = ``sqrt_V0``: e^{−αt}√V(0) + ρ(1 − e^{−αt})."""
        e = math.exp(-self.alpha * float(t))
        return e * np.asarray(sqrt_V0, dtype=float) + self.rho * (1.0 - e)

    def summary(self) -> str:
        """A readable account of the claim and its ingredients."""
        lines = [("certificate: " if self.exists else "no certificate: ") + self.claim]
        lines.append(f"  V(z̄) = z̄ᵀX⁻¹z̄, decay rate α = {self.alpha:.6g}, rest bound w = {np.array2string(self.w, precision=5)}, "
                     f"δ = {self.delta:.6g}, ρ = δ/α = {self.rho:.6g}, c_region = {self.c_region:.6g}")
        if self.exists:
            lines.append("  ultimate offset bound |z̄_i| ≤ " + ", ".join(
                f"{n} {b:.6g}" for n, b in zip(self.z_names, self.offset_bound)))
            lines.append("  initial states covered: z̄ᵀX⁻¹z̄ ≤ c_region (|z̄_i| ≤ " + ", ".join(
                f"{n} {b:.4g}" for n, b in zip(self.z_names, self.start_bound)) + ")" +
                (", η in its box" if self.eta_names else ""))
        for face, v in self.eta_faces.items():
            lines.append(f"  η face {face}: outward η̇ ≤ {v:.6g} ({'inward' if v < 0 else 'NOT inward'})")
        for r in self.reasons:
            lines.append(f"  {'why not' if not self.exists else 'note'}: {r}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        if not self.exists:
            return f"LoopCertificate(none: {self.reasons[0] if self.reasons else '?'})"
        return f"LoopCertificate(ρ = {self.rho:.6g}, α = {self.alpha:.6g}, offsets ≤ {np.array2string(self.offset_bound, precision=4)}, certified={self.certified})"


def _tol(M: np.ndarray, n: int, m: int) -> float:
    """Rounding tolerance of forming and eigen-decomposing M (as synthesis.Certificate)."""
    return 2.0 * (2 * n + m + 2 + M.shape[0]) * _EPS * float(np.linalg.norm(np.abs(M), "fro"))


def _decay_rate(plant: Any, K: np.ndarray, X: np.ndarray) -> float:
    """The largest α with (A_k + B_k K)X + X(A_k + B_k K)ᵀ + 2αX ≼ 0 at every vertex, checked
    by eigenvalues with a rounding tolerance (−inf when X is not positive definite)."""
    n, m = X.shape[0], K.shape[0]
    try:
        L = np.linalg.cholesky(X)
    except np.linalg.LinAlgError:
        return -math.inf
    Linv = np.linalg.inv(L)
    alphas = []
    for A, B in zip(plant.A_vertices, plant.B_vertices):
        Acl = A + B @ K
        M = Acl @ X + X @ Acl.T
        S = Linv @ M @ Linv.T
        alphas.append(-0.5 * float(np.linalg.eigvalsh(0.5 * (S + S.T)).max()))
    alpha = min(alphas)
    # Certify: back off until every vertex's condition holds with its rounding tolerance.
    for shrink in (1e-9, 1e-7, 1e-5, 1e-3, 1e-2, 1e-1):
        a = alpha - shrink * max(abs(alpha), 1e-12)
        ok = True
        for A, B in zip(plant.A_vertices, plant.B_vertices):
            Acl = A + B @ K
            M = Acl @ X + X @ Acl.T + 2 * a * X
            if np.linalg.eigvalsh(0.5 * (M + M.T)).max() > -_tol(M, n, m):
                ok = False
                break
        if ok:
            return a
    return -math.inf


def _delta(w: np.ndarray, P: np.ndarray) -> float:
    """max over |d_i| ≤ w_i of √(dᵀPd): at a corner (a convex function); |P| bound for r > 14."""
    r = w.size
    if r > 14:
        return math.sqrt(float(w @ np.abs(P) @ w))
    best = 0.0
    for s in itertools.product((1.0, -1.0), repeat=r - 1):
        d = w * np.array((1.0, *s))
        best = max(best, float(d @ P @ d))
    return math.sqrt(best) * (1 + 4 * r * _EPS)


def certify(
    design: Design,
    *,
    u_limits: Any = None,
    bound_tol: float = BOUND_REL_TOL,
    bound_budget: int = BOUND_MAX_BOXES,
) -> LoopCertificate:
    """The ultimate-boundedness certificate of a verified design for the nonlinear loop.

    Parameters
    ----------
    design : Design
        From :func:`robustiol.synthesize` on a :class:`~robustiol.CharacterizedModel` (its plant
        carries the model, the region and W_d).
    u_limits : (u_min, u_max) pair of (m,) array_like, optional
        Input limits the claim must respect: u = β_o⁻¹(v − α_o) is then certified within them
        over the region and |v| ≤ v_max (no saturation inside the claim).
    bound_tol, bound_budget
        Of the certified searches (η faces, inputs).

    Returns
    -------
    LoopCertificate
        ``exists`` False with the reasons when the conditions fail.

    Raises
    ------
    InvalidInput
        The design's plant is not a characterized model, or failed verification.
    """
    plant = design.plant
    vertices = plant  # the polytope the decay rate is checked on (augmented for an offset-free design)
    if isinstance(getattr(plant, "base", None), CharacterizedModel):
        plant = plant.base
    if not isinstance(plant, CharacterizedModel):
        raise InvalidInput("certify needs a design of a characterized model (robustiol.characterize): it reads the "
                           "region and the rest bound W_d from it")
    if not design.verification.passed:
        raise InvalidInput("the design failed its verification: there is nothing to certify")
    lin, op = plant.lin, plant.op
    M = lin.model
    r, m, n = plant.n, plant.m, M.n
    K = np.asarray(design.K, dtype=float)
    X = np.asarray(design.X_certified, dtype=float)
    nz = X.shape[0]  # r, or r + m with integral states
    n_int = nz - r
    X = 0.5 * (X + X.T)
    P = np.linalg.inv(X)
    P = 0.5 * (P + P.T)
    reasons: list[str] = []
    certified = True
    kw = dict(rel_tol=float(bound_tol), max_boxes=int(bound_budget))
    states = list(M.states)
    region = np.asarray(plant.region, dtype=float)
    space = M.theta
    Theta_phys = np.column_stack([space.low, space.high]) if space.p else np.zeros((0, 2))
    z_names = tuple(str(z) for z in lin.z_flat)
    eta_names = tuple(str(e) for e in lin.eta)
    zs = np.asarray(plant._zs if plant._zs is not None else lin.z_at(op.x), dtype=float)

    def none(why: str, **extra: Any) -> LoopCertificate:
        nan = np.full(nz, np.nan)
        return LoopCertificate(False, False, (why, *reasons), "no claim beyond the linear design's", X, P,
                               extra.get("alpha", math.nan), extra.get("w", nan), extra.get("delta", math.nan),
                               extra.get("rho", math.nan), extra.get("c_region", math.nan), np.full(m, np.nan),
                               np.full(r, np.nan), np.full(r, np.nan),
                               extra.get("eta_faces", {}), z_names, eta_names, zs, region, Theta_phys, K)

    if plant.method == "multimodel":
        certified = False
        reasons.append("the polytope is a sampled hull (method 'multimodel'): A(θ) between the samples is not covered")
    if plant.bound != "certified":
        certified = False
        reasons.append(f"W_d is {'an estimate from samples' if plant.bound == 'sampled' else 'given by the user'}, not a certified bound")
    coord = list(lin.z_flat) + list(lin.eta)
    if not (all(c in states for c in coord) and len(set(coord)) == len(coord)):
        return none("z and η are not states of the model, so the ellipsoid in z cannot be placed inside the region of x")
    zi = [states.index(z) for z in lin.z_flat]
    ei = [states.index(e) for e in lin.eta]

    alpha = _decay_rate(vertices, K, X)
    if not alpha > 0:
        return none(f"no decay rate: (A_k + B_k K)X + X(A_k + B_k K)ᵀ is not negative definite at every vertex with the design's X (α = {alpha:.3g})")

    Wd = np.asarray(plant.W_d, dtype=float)
    w0 = np.concatenate([np.abs(Wd).sum(axis=1), np.zeros(n_int)])  # the rest enters z̄'s rows only
    G = plant.input_rest_bound if plant.v_bound is None and plant.input_rest_bound is not None else np.zeros((r, m))
    G = np.vstack([np.asarray(G, dtype=float), np.zeros((n_int, m))])
    KXK = np.einsum("ij,jk,ik->i", K, X, K)

    def vmax(c: float) -> np.ndarray:
        return np.sqrt(max(c, 0.0) * np.maximum(KXK, 0.0))

    def c_ult(c: float) -> tuple[float, np.ndarray, float]:
        w = w0 + G @ vmax(c)
        dl = _delta(w, P)
        return (dl / alpha) ** 2, w, dl

    lo, hi = region[zi, 0], region[zi, 1]
    room = np.minimum(hi - zs, zs - lo)
    if np.any(room <= 0):
        return none("the operating point lies on the region's boundary in z")
    c_region = float(np.min(room**2 / np.diag(X)[:r]))
    c_need, w, dl = c_ult(c_region)
    extra = dict(alpha=alpha, w=w, delta=dl, rho=math.sqrt(c_need), c_region=c_region)
    if c_need > c_region:
        return none(f"the rest is too large for the decay rate: the ultimate level (δ/α)² = {c_need:.4g} exceeds the largest "
                    f"level inside the region, {c_region:.4g} (enlarge the region, or a faster or better-tuned design)", **extra)
    # The smallest invariant level: iterate c ← c_ult(c) down from c_region (monotone).
    c = c_need
    for _ in range(200):
        c_new, w, dl = c_ult(c)
        if abs(c_new - c) <= 1e-14 * max(c, 1e-300):
            c = c_new
            break
        c = c_new
    rho = math.sqrt(c)
    vm = vmax(c_region)
    if plant.v_bound is not None and np.any(vm > np.asarray(plant.v_bound) * (1 + 1e-12)):
        return none(f"|K z̄| reaches {vm.tolist()} on the ellipsoid, beyond the v_bound {np.asarray(plant.v_bound).tolist()} "
                    "that W_d was computed for", **extra)

    # The inner loop u = β_o⁻¹(v − α_o) and the true plant's η̇ under it, with v = K(z − z_s).
    csubs = {s: sp.Float(v) for s, v in M.constants.items()}
    vs = list(plant.v_symbols)
    u_v = lin.inner_loop(vs).subs(csubs)
    vbox = np.column_stack([-vm, vm])
    params = list(M.parameters)
    if u_limits is not None:
        try:
            ulo, uhi = (np.broadcast_to(np.asarray(b, dtype=float), (m,)) for b in u_limits)
        except (TypeError, ValueError):
            raise InvalidInput("u_limits must be a (u_min, u_max) pair of (m,) arrays") from None
        syms = states + vs
        ubox = np.vstack([region, vbox])
        for j in range(m):
            a = -certified_max(u_v[j], syms, ubox, mode="min", what=f"u_{j + 1}", **kw).upper
            b = certified_max(u_v[j], syms, ubox, mode="max", what=f"u_{j + 1}", **kw).upper
            if a < ulo[j] or b > uhi[j]:
                return none(f"the input {M.inputs[j]} may reach [{a:.4g}, {b:.4g}] inside the claim, beyond its limits "
                            f"[{ulo[j]:g}, {uhi[j]:g}] (the linear analysis assumes no saturation)", **extra)
    # The η box must be invariant while z̄ stays in the claim's ellipsoid E_c: the smaller c, the
    # smaller z's range on the faces. Try c from c_region down to the ultimate level.
    faces: dict[str, float] = {}
    c_claim = c_region
    if ei:
        zbar = sp.Matrix([states[k] - sp.Float(float(v)) for k, v in zip(zi, zs)])
        xi = [sp.Symbol(f"_xi{j}") for j in range(n_int)]  # the integral states, within E's box
        v_of_x = sp.Matrix(K[:, :r].tolist()) * zbar
        if n_int:
            v_of_x += sp.Matrix(K[:, r:].tolist()) * sp.Matrix(xi)
        u_x = u_v.subs(dict(zip(vs, list(v_of_x))))
        field_ = (sp.Matrix(M.f) + sp.Matrix(M.g) * u_x).subs(csubs)
        syms = states + params + xi
        levels = [c_region * 10.0 ** (-k) for k in range(0, 40) if c_region * 10.0 ** (-k) > c] + [c * (1 + 1e-9)]
        for c_try in levels:
            zb = np.sqrt(c_try * np.diag(X))
            base = region.copy()
            base[zi, 0], base[zi, 1] = np.maximum(zs - zb[:r], lo), np.minimum(zs + zb[:r], hi)
            xi_box = np.column_stack([-zb[r:], zb[r:]])
            faces = {}
            for k in ei:
                for side, sign in (("low", -1.0), ("high", 1.0)):
                    box = np.vstack([base, Theta_phys, xi_box])
                    box[k] = region[k, 1] if side == "high" else region[k, 0]
                    # The outward component sign·η̇ must be < 0 on the face.
                    cm = certified_max(sign * field_[k], syms, box, mode="max", what=f"η̇ on the face {states[k]} = {side}", **kw)
                    faces[f"{states[k]} = {box[k, 0]:.6g}"] = cm.upper
            if all(v < 0 for v in faces.values()):
                c_claim = c_try
                break
        else:
            return none("the zero dynamics may leave the region: η̇ is not certified to point inward on every face of the η box, "
                        "even with z̄ at its ultimate bound", **extra, eta_faces=faces)
        vm = vmax(c_claim)
    X_diag = np.diag(X)[:r]
    offsets = rho * np.sqrt(X_diag)
    start = np.sqrt(c_claim * X_diag)
    zeta = "ζ = (z̄, ξ)" if n_int else "z̄"
    V = "ζᵀX⁻¹ζ" if n_int else "z̄ᵀX⁻¹z̄"
    th_txt = ", ".join(f"{nm} ∈ [{a:.4g}, {b:.4g}]" for nm, (a, b) in zip(space.names, Theta_phys))
    claim = (
        f"for every θ with {th_txt} and every initial state with {V} ≤ {c_claim:.4g}"
        + (f" ({zeta}, the integral states included)" if n_int else "")
        + (" and η in the region" if ei else "")
        + f", the state stays in the region and √({V}) ≤ e^(−{alpha:.4g} t)·√V(0) + {rho:.4g}·(1 − e^(−{alpha:.4g} t)): "
        f"{zeta} is ultimately bounded by {V} ≤ {rho**2:.4g}, i.e. |z̄_i| ≤ "
        + ", ".join(f"{nm} {b:.4g}" for nm, b in zip(z_names, offsets))
        + " (Khalil 2002, Thm 4.18; Boyd et al. 1994, §5.2)"
    )
    return LoopCertificate(
        exists=True, certified=certified, reasons=tuple(reasons), claim=claim, X=X, P=P, alpha=alpha, w=w, delta=dl, rho=rho,
        c_region=c_claim, v_max=vm, offset_bound=offsets, start_bound=start, eta_faces=faces, z_names=z_names,
        eta_names=eta_names, z_s=zs, region=region, theta_box=Theta_phys, K=K,
    )
