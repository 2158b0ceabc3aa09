"""Multi-model mixed H2/H∞ state feedback with LMI pole regions (paper Theorem 1, eqs. 36–46).

For the polytope of plants (vertex k = 1..N)

    ż   = A_k z + B1_k w + B2_k v
    z∞  = C1_k z + D11_k w + D12_k v
    z2  = C2_k z + D22_k v

:func:`synthesize` finds v = K z with one Lyapunov matrix X shared by every vertex and every
objective (the standard form of ``docs/lmi.md``, as MATLAB's ``msfsyn`` solves it;
the printed eq. 42 has typesetting errors). With M_k = A_k X + B2_k Y:

* H∞ (γ² = g): [[M_k + M_kᵀ, B1_k, (C1_k X + D12_k Y)ᵀ], [B1_kᵀ, −I, D11_kᵀ],
  [C1_k X + D12_k Y, D11_k, −g I]] ≺ 0;
* H2 (ν² = trace Q): [[Q, C2_k X + D22_k Y], [·ᵀ, X]] ≻ 0 and M_k + M_kᵀ + B1_k B1_kᵀ ≺ 0
  (the latter implied by the H∞ block when both are present);
* pole region D (eq. 46): L ⊗ X + M ⊗ M_k + Mᵀ ⊗ M_kᵀ ≺ 0 (:mod:`robustiol.regions`);
* caps g < γ0² and trace Q < ν0² (eqs. 44–45);
* minimize a·g + b·trace Q (eq. 41); K = Y X⁻¹.

Default channels (the paper's §4 design of eq. 69): w = d̃ enters through B1 = W_d; the H∞
output is z∞ = z (C1 = I, D11 = 0, D12 = 0), the H2 output z2 = [z; v] (C2 = [I; 0],
D22 = [0; I]: the LQG-like cost of the paper). Every channel can be overridden, per vertex.

Numerics. The states are rescaled by a diagonal D of powers of two (exact) chosen by an Osborne
iteration that balances the rows of [A_k B1_k B2_k] against the columns of [A_k; C1_k; C2_k]
over all vertices; the disturbance input and both performance outputs are normalized by
scalars (which rescale γ and ν exactly and leave the argmin unchanged), and the objective is
divided by its largest weight. In those units the constant blocks of the LMIs are O(1), so
the strict inequalities are imposed as ⪯ −ε I with one ε = ``margin`` (default 1e-7, above
the solvers' 1e-8 feasibility tolerance so that the returned point is strictly feasible
and below the accuracy anyone reads off γ and ν). The answer is unscaled before it is
returned.

Verification (:class:`Verification`) does not trust the solver: at every vertex it computes
the closed-loop poles and checks them against the region, the true H∞ norm
(:func:`robustiol.analysis.hinf_norm`, Hamiltonian level sets) and H2 norm (Lyapunov
equation) and compares them with γ and ν, and it evaluates every LMI at the returned point.
A design whose true norms exceed its bounds by more than ``rtol = 1e-6`` (relative), or
with a pole outside the region, raises :class:`~robustiol.errors.InfeasibleDesign`.
Why 1e-6: a point that violates an LMI by δ (solver tolerance ≈ 1e-8 in the normalized units)
certifies a level at most ≈ δ·(1 + ‖X⁻¹‖·…) relative above g, and ε = 1e-7 of margin absorbs
it in well-posed problems; 1e-6 leaves room for ill-conditioned X while still catching any
real error (a wrong sign or channel changes the norms at O(1)). The norms themselves are
computed to 2e-10.

Reproducing the paper's eq. (69)
--------------------------------
The paper does not state the weights, W_d or the pole region behind K of eq. (69). With the
eq. (67) matrices as printed (A(θ) = θ·[[0.0013, 5.2e-5], [0.0155, 6.2e-4]], B = I,
θ ∈ [−0.8333, 0.85]) and the default channels, these settings give eq. (69) to its printed
digits (tests/test_synthesis.py)::

    plant = UncertainLinearModel.from_affine(np.zeros((2, 2)), [A1], np.eye(2),
                                             theta_box=[[-0.8333, 0.85]])      # W_d = I
    synthesize(plant, objective="mixed", a=1.0, b=1.0, region=HalfPlane(11.0))
    # K = [[-11.0066, -0.00087], [-0.00088, -11.0065]],  γ = 0.3945, ν = 3.355

The H2 term (which penalizes v) pulls the poles onto the region's edge Re s = −11; the
off-diagonals −0.00087, −0.00088 come from the coupling in A(θ). Without a region the weights alone do
it for a/b ≈ 645–660 (a = 655, b = 1: K = [[−11.016, −0.00095], [−0.00095, −11.007]]);
a = b = 1 without a region gives K ≈ −1.7 I. A scalar W_d = w·I changes nothing (γ and ν
scale by w, the argmin does not).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .analysis import h2_norm, hinf_norm
from .errors import InfeasibleDesign, InvalidInput
from .regions import Region, as_region
from .polytope import UncertainLinearModel

__all__ = ["synthesize", "Design", "Verification", "VertexCheck", "OBJECTIVES", "SOLVERS"]

OBJECTIVES: tuple[str, ...] = ("mixed", "hinf", "h2", "poles")
#: cvxpy solver name → the pip package that provides it
SOLVERS: dict[str, str] = {"CLARABEL": "clarabel", "SCS": "scs", "CVXOPT": "cvxopt"}
CHANNELS: tuple[str, ...] = ("B1", "C1", "D11", "D12", "C2", "D22")

_DEFAULT_MARGIN = 1e-7
_VERIFY_RTOL = 1e-6

# solver settings: tight tolerances (the problems are small; accuracy is what matters here)
_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": {},
    "SCS": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 200_000, "acceleration_lookback": 10},
    # CVXOPT fails ("singular KKT matrix") when asked for more than its defaults (1e-7)
    "CVXOPT": {},
}


# ---------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class VertexCheck:
    """The closed loop at one vertex, checked independently of the solver.

    Attributes
    ----------
    index : int
    poles : (n,) complex ndarray
        Eigenvalues of A_k + B2_k K.
    in_region : (n,) bool ndarray
        Whether each pole lies in the requested region (all True without a region and stable).
    stable : bool
    hinf : float or None
        True H∞ norm from w to z∞ (None when the H∞ channel is not part of the design).
    h2 : float or None
        True H2 norm from w to z2 (None when the H2 channel is not part of the design).
    """

    index: int
    poles: np.ndarray
    in_region: np.ndarray
    stable: bool
    hinf: float | None
    h2: float | None


@dataclass(frozen=True)
class Verification:
    """Everything :func:`synthesize` checked about its answer.

    Attributes
    ----------
    vertices : list of VertexCheck
    lmi_margins : dict of str → float
        Smallest eigenvalue margin of each LMI family at the returned point, in the normalized
        units the problem was solved in (> 0: strictly satisfied; ``"hinf"`` is
        min_k −λ_max of the H∞ blocks, ``"h2"`` min_k λ_min of the H2 blocks, ``"lyap"``,
        ``"region"`` and ``"X"`` likewise).
    hinf_worst, h2_worst : float or None
        Worst true norm over the vertices.
    gamma, nu : float or None
        The bounds returned by the solver.
    rtol : float
        Relative tolerance of the norm checks.
    failures : list of str
        Empty when the design passed.
    """

    vertices: list[VertexCheck]
    lmi_margins: dict[str, float]
    hinf_worst: float | None
    h2_worst: float | None
    gamma: float | None
    nu: float | None
    rtol: float
    failures: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclass(frozen=True, eq=False)
class Design:
    """The result of :func:`synthesize`.

    Attributes
    ----------
    K : (m, n) ndarray
        The state-feedback gain, v = K z (feeds :class:`robustiol.Simulator` directly).
    gamma : float or None
        Guaranteed H∞ bound (√g), None if the H∞ channel was not designed for.
    nu : float or None
        Guaranteed H2 bound (√trace Q), None if the H2 channel was not designed for.
    X : (n, n) ndarray
        The common Lyapunov matrix (original coordinates; V(z) = zᵀ X⁻¹ z).
    Y : (m, n) ndarray
        K X.
    Q : (p2, p2) ndarray or None
    objective : str
    region : Region or None
    plant : UncertainLinearModel
    channels : list of dict
        The matrices B1, C1, D11, D12, C2, D22 used at each vertex.
    solver : str
    status : str
        The solver's status string. Clarabel often ends "optimal_inaccurate" (AlmostSolved: its
        dual residual stalls at ≈ 2e-8, just above its 1e-8 tolerance) on these problems; the
        γ, ν it returns agree with CVXOPT's to ≈ 1e-7, and :attr:`verification` — not the
        status — decides whether a design is returned.
    solver_time : float
        Seconds in ``problem.solve`` (cvxpy canonicalization + solver).
    verification : Verification
    """

    K: np.ndarray
    gamma: float | None
    nu: float | None
    X: np.ndarray
    Y: np.ndarray
    Q: np.ndarray | None
    objective: str
    region: Region | None
    plant: UncertainLinearModel
    channels: list[dict[str, np.ndarray]]
    solver: str
    status: str
    solver_time: float
    verification: Verification

    def closed_loop(self, theta: Any) -> np.ndarray:
        """The closed-loop state matrix A(θ) + B(θ) K, an (n, n) array.

        Parameters
        ----------
        theta : array_like
            A point of the plant's parameter box, or vertex weights for a model without a box
            (see :meth:`UncertainLinearModel.weights`).
        """
        return self.plant.A(theta) + self.plant.B(theta) @ self.K

    def summary(self) -> str:
        """A readable report of the design and of its verification."""
        v = self.verification
        lines = [
            f"Design ({self.objective}, {self.plant.n_vertices} vertices, solver {self.solver}: "
            f"{self.status}, {self.solver_time * 1e3:.1f} ms)",
            "K =",
            np.array2string(self.K, precision=6, suppress_small=False),
        ]
        if self.gamma is not None:
            lines.append(f"H∞ bound γ = {self.gamma:.6g}   worst true H∞ norm = {v.hinf_worst:.6g}")
        if self.nu is not None:
            lines.append(f"H2 bound ν = {self.nu:.6g}   worst true H2 norm = {v.h2_worst:.6g}")
        if self.region is not None:
            lines.append(f"region: {self.region!r}")
        for c in v.vertices:
            poles = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in c.poles)
            ok = "ok" if c.stable and c.in_region.all() else "OUTSIDE"
            lines.append(f"  vertex {c.index}: poles [{poles}] {ok}")
        lines.append(
            "LMI margins: " + ", ".join(f"{k} {val:.3g}" for k, val in v.lmi_margins.items())
        )
        lines.append("verification: " + ("passed" if v.passed else "FAILED: " + "; ".join(v.failures)))
        return "\n".join(lines)

    def __repr__(self) -> str:
        g = f"{self.gamma:.4g}" if self.gamma is not None else "None"
        nu = f"{self.nu:.4g}" if self.nu is not None else "None"
        return f"Design(objective={self.objective!r}, gamma={g}, nu={nu}, K={self.K.tolist()})"


# ---------------------------------------------------------------------------------- helpers
def _mat(obj: Any, name: str) -> np.ndarray:
    try:
        M = np.array(obj, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be a real matrix: {exc}") from None
    if M.ndim != 2:
        raise InvalidInput(f"{name} must be a 2-D matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InvalidInput(f"{name} has non-finite entries (NaN or inf)")
    return M


def _channels(plant: UncertainLinearModel, channels: Mapping[str, Any] | None) -> list[dict[str, np.ndarray]]:
    n, m, N = plant.n, plant.m, plant.n_vertices
    channels = dict(channels or {})
    unknown = set(channels) - set(CHANNELS)
    if unknown:
        raise InvalidInput(f"unknown channel(s) {sorted(unknown)}; expected some of {CHANNELS}")

    def per_vertex(key: str, default) -> list[np.ndarray]:
        if key not in channels:
            return [default(k) for k in range(N)]
        val = channels[key]
        if isinstance(val, (list, tuple)) and len(val) > 0 and np.ndim(val[0]) == 2:
            if len(val) != N:
                raise InvalidInput(f"channel {key} has {len(val)} matrices for {N} vertices")
            return [_mat(v, f"{key}[{k}]") for k, v in enumerate(val)]
        M = _mat(val, key)
        return [M] * N

    B1 = per_vertex("B1", lambda k: plant.W_d)
    nw = B1[0].shape[1]
    C1 = per_vertex("C1", lambda k: np.eye(n))
    p1 = C1[0].shape[0]
    D11 = per_vertex("D11", lambda k: np.zeros((p1, nw)))
    D12 = per_vertex("D12", lambda k: np.zeros((p1, m)))
    C2 = per_vertex("C2", lambda k: np.vstack([np.eye(n), np.zeros((m, n))]))
    p2 = C2[0].shape[0]
    D22 = per_vertex(
        "D22", lambda k: np.vstack([np.zeros((n, m)), np.eye(m)]) if p2 == n + m else np.zeros((p2, m))
    )
    want = {"B1": (n, nw), "C1": (p1, n), "D11": (p1, nw), "D12": (p1, m), "C2": (p2, n), "D22": (p2, m)}
    out = []
    for k in range(N):
        ch = {"B1": B1[k], "C1": C1[k], "D11": D11[k], "D12": D12[k], "C2": C2[k], "D22": D22[k]}
        for key, shape in want.items():
            if ch[key].shape != shape:
                raise InvalidInput(
                    f"channel {key} at vertex {k} has shape {ch[key].shape}, expected {shape} "
                    f"(n={n} states, m={m} inputs, {nw} disturbances, {p1} H∞ outputs, {p2} H2 outputs)"
                )
        out.append(ch)
    return out


def _state_scaling(plant: UncertainLinearModel, chans: list[dict[str, np.ndarray]]) -> np.ndarray:
    """Diagonal state scaling (powers of two) by an Osborne iteration on max magnitudes."""
    n = plant.n
    Abar = np.max(np.abs(plant.A_vertices), axis=0)
    R = np.hstack(
        [np.max([np.abs(c["B1"]) for c in chans], axis=0), np.max(np.abs(plant.B_vertices), axis=0)]
    )
    Cc = np.vstack(
        [np.max([np.abs(c["C1"]) for c in chans], axis=0), np.max([np.abs(c["C2"]) for c in chans], axis=0)]
    )
    d = np.ones(n)
    for _ in range(20):
        changed = False
        for i in range(n):
            row = np.hypot(np.linalg.norm(np.delete(Abar[i] / d[i] * d, i)), np.linalg.norm(R[i] / d[i]))
            col = np.hypot(np.linalg.norm(np.delete(Abar[:, i] * d[i] / d, i)), np.linalg.norm(Cc[:, i] * d[i]))
            if row == 0 or col == 0:
                continue
            f = 2.0 ** round(0.5 * math.log2(row / col))
            if f != 1.0:
                d[i] *= f
                changed = True
        if not changed:
            break
    return d


def _stabilizable(A: np.ndarray, B: np.ndarray) -> bool:
    ev = np.linalg.eigvals(A)
    n = A.shape[0]
    for lam in ev:
        if lam.real >= -1e-12 * max(1.0, np.linalg.norm(A, 1)):
            M = np.hstack([A - lam * np.eye(n), B])
            if np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.linalg.norm(M, 2))) < n:
                return False
    return True


def _import_cvxpy(solver: str):
    try:
        import cvxpy as cp
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError("robustiol.synthesize needs cvxpy: pip install cvxpy") from None
    if solver not in SOLVERS:
        raise InvalidInput(f"solver must be one of {sorted(SOLVERS)}, got {solver!r}")
    if solver not in cp.installed_solvers():
        raise ImportError(
            f"solver {solver!r} is not installed: pip install {SOLVERS[solver]}"
            + (" (or pip install 'robustiol[cvxopt]')" if solver == "CVXOPT" else "")
        )
    return cp


def _sym(cp, E):
    return (E + E.T) / 2


# ---------------------------------------------------------------------------------- synthesize
def synthesize(
    plant: UncertainLinearModel,
    *,
    objective: str = "mixed",
    a: float = 1.0,
    b: float = 1.0,
    hinf_cap: float | None = None,
    h2_cap: float | None = None,
    region: Region | Sequence[Region] | None = None,
    solver: str = "CLARABEL",
    margin: float | None = None,
    channels: Mapping[str, Any] | None = None,
) -> Design:
    """Multi-model mixed H2/H∞ state feedback v = K z with a pole region (Theorem 1).

    Parameters
    ----------
    plant : UncertainLinearModel
        N vertices (A_k, B2_k = B_k) and the disturbance weight W_d.
    objective : {"mixed", "hinf", "h2", "poles"}
        Minimize a·γ² + b·ν² ("mixed", eq. 41), γ² ("hinf"), ν² ("h2"), or only satisfy the
        region ("poles", msfsyn's ``[0 0 0 0]``: then trace X = n and the smallest ‖Y‖_F).
    a, b : float
        Non-negative weights of γ² and ν² (used by "mixed").
    hinf_cap, h2_cap : float, optional
        γ < hinf_cap, ν < h2_cap (eqs. 44–45); a cap adds its channel to any objective.
    region : Region or list of Region, optional
        Pole region for every vertex (eq. 46); a list means the intersection.
    solver : {"CLARABEL", "SCS", "CVXOPT"}
    margin : float, optional
        ε of the strict inequalities (⪯ −εI) in the normalized problem; default 1e-7.
    channels : dict, optional
        Overrides of ``B1`` (n, n_w), ``C1`` (p1, n), ``D11`` (p1, n_w), ``D12`` (p1, m),
        ``C2`` (p2, n), ``D22`` (p2, m): each one matrix (every vertex) or a list of N.

    Returns
    -------
    Design

    Raises
    ------
    InvalidInput
        Bad arguments, inconsistent channel shapes, an empty region, an ill-posed objective.
    InfeasibleDesign
        The solver found no solution (the message names the constraint that makes it
        infeasible and what to relax), or the solution failed verification.
    ImportError
        cvxpy or the requested solver is missing (the message names the package).
    """
    if not isinstance(plant, UncertainLinearModel):
        raise InvalidInput(
            f"plant must be an UncertainLinearModel (UncertainLinearModel.from_vertices), got {type(plant).__name__}"
        )
    if objective not in OBJECTIVES:
        raise InvalidInput(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    for name, w in (("a", a), ("b", b)):
        if not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
            raise InvalidInput(f"{name} must be a finite number ≥ 0, got {w!r}")
    if objective == "mixed" and a == 0 and b == 0:
        raise InvalidInput("objective 'mixed' needs a > 0 or b > 0")
    for name, cap in (("hinf_cap", hinf_cap), ("h2_cap", h2_cap)):
        if cap is not None and not (math.isfinite(cap) and cap > 0):
            raise InvalidInput(f"{name} must be a positive finite number, got {cap!r}")
    if margin is not None and not (math.isfinite(margin) and margin > 0):
        raise InvalidInput(f"margin must be a positive finite number, got {margin!r}")
    eps = _DEFAULT_MARGIN if margin is None else float(margin)
    reg = as_region(region)
    cp = _import_cvxpy(solver)

    n, m, N = plant.n, plant.m, plant.n_vertices
    chans = _channels(plant, channels)
    use_hinf = objective in ("mixed", "hinf") or hinf_cap is not None
    use_h2 = objective in ("mixed", "h2") or h2_cap is not None
    if objective == "mixed":
        use_hinf = use_hinf and (a > 0 or hinf_cap is not None)
        use_h2 = use_h2 and (b > 0 or h2_cap is not None)
    if objective == "hinf" and all(not np.any(c["D12"]) for c in chans) and reg is None:
        raise InvalidInput(
            "objective 'hinf' with D12 = 0 is ill-posed: a state feedback makes the H∞ norm to "
            "z∞ arbitrarily small by high gain. Penalize v in z∞ (channels D12), add a pole "
            "region, or use objective 'mixed'"
        )
    if objective == "h2" and all(not np.any(c["D22"]) for c in chans) and reg is None:
        raise InvalidInput(
            "objective 'h2' with D22 = 0 is ill-posed (high gain makes ν arbitrarily small): "
            "penalize v in z2 (channels D22), add a pole region, or use 'mixed'"
        )
    for k, (Ak, Bk) in enumerate(zip(plant.A_vertices, plant.B_vertices)):
        if not _stabilizable(Ak, Bk):
            raise InfeasibleDesign(
                f"vertex {k} is not stabilizable (an unstable mode of A_{k} is uncontrollable "
                f"from B_{k}): no state feedback can stabilize it; revise the model or its box"
            )

    # ------------------------------------------------------------------ scaling
    d = _state_scaling(plant, chans)
    Dinv = 1.0 / d
    sc = []  # scaled data per vertex
    for k in range(N):
        c = chans[k]
        sc.append(
            {
                "A": Dinv[:, None] * plant.A_vertices[k] * d[None, :],
                "B2": Dinv[:, None] * plant.B_vertices[k],
                "B1": Dinv[:, None] * c["B1"],
                "C1": c["C1"] * d[None, :],
                "D11": c["D11"],
                "D12": c["D12"],
                "C2": c["C2"] * d[None, :],
                "D22": c["D22"],
            }
        )
    s_w = max(np.linalg.norm(s["B1"], 2) for s in sc) or 1.0
    s_1 = max(np.linalg.norm(np.hstack([s["C1"], s["D12"]]), 2) for s in sc) or 1.0
    s_2 = max(np.linalg.norm(np.hstack([s["C2"], s["D22"]]), 2) for s in sc) or 1.0
    for s in sc:
        s["B1"] = s["B1"] / s_w
        s["D11"] = s["D11"] / (s_w * s_1)
        s["C1"], s["D12"] = s["C1"] / s_1, s["D12"] / s_1
        s["C2"], s["D22"] = s["C2"] / s_2, s["D22"] / s_2
    g_unit = (s_w * s_1) ** 2  # g = g_unit · g̃
    q_unit = (s_w * s_2) ** 2  # trace Q = q_unit · trace Q̃
    nw = sc[0]["B1"].shape[1]
    p1 = sc[0]["C1"].shape[0]
    p2 = sc[0]["C2"].shape[0]

    # ------------------------------------------------------------------ the SDP
    X = cp.Variable((n, n), symmetric=True, name="X")
    Y = cp.Variable((m, n), name="Y")
    g = cp.Variable(nonneg=True, name="g") if use_hinf else None
    Q = cp.Variable((p2, p2), symmetric=True, name="Q") if use_h2 else None

    # Each LMI is affine in (X, Y, g, Q): S = S0 + Σ X_ij S(E_ij) + … . The coefficient
    # matrices come from evaluating the numpy block builder on a batch of unit inputs, and each
    # LMI enters cvxpy as one sparse matrix times the stacked variables — a handful of atoms
    # instead of hundreds of bmat pieces (canonicalization was most of the time on small
    # problems).
    nQ = p2 * p2 if use_h2 else 0
    sizes = (n * n, m * n, 1 if use_hinf else 0, nQ)
    nb = sum(sizes)
    Xb = np.zeros((nb + 1, n, n))
    Yb = np.zeros((nb + 1, m, n))
    gb = np.zeros(nb + 1)
    Qb = np.zeros((nb + 1, p2, p2))
    o = 1
    q = np.arange(sizes[0])
    Xb[o + q, q % n, q // n] = 1.0  # column-major (order "F") unit matrices
    o += sizes[0]
    q = np.arange(sizes[1])
    Yb[o + q, q % m, q // m] = 1.0
    o += sizes[1]
    if use_hinf:
        gb[o] = 1.0
        o += 1
    if use_h2:
        q = np.arange(nQ)
        Qb[o + q, q % p2, q // p2] = 1.0
    vec_parts = [cp.reshape(X, (n * n,), order="F"), cp.reshape(Y, (m * n,), order="F")]
    if use_hinf:
        vec_parts.append(cp.reshape(g, (1,), order="F"))
    if use_h2:
        vec_parts.append(cp.reshape(Q, (nQ,), order="F"))
    xvec = cp.hstack(vec_parts)

    def build(layers: set[str]):
        import scipy.sparse as sparse

        cons: list[Any] = []
        fam: list[tuple[str, int, Any, int]] = []  # (family, vertex, expression, sign)
        cons.append(X >> eps * np.eye(n))
        fam.append(("X", -1, X, +1))
        for family, k, Sb, sign in _np_blocks(sc, layers, reg, Xb, Yb, gb, Qb, nw, p1):
            dd = Sb.shape[1]
            flat = Sb.transpose(0, 2, 1).reshape(nb + 1, dd * dd)  # order "F" per item
            F = sparse.csr_matrix((flat[1:] - flat[0]).T)
            F.eliminate_zeros()
            S = cp.reshape(flat[0] + F @ xvec, (dd, dd), order="F")
            S = _sym(cp, S)
            if sign < 0:
                cons.append(S << -eps * np.eye(dd))
            else:
                cons.append(S >> eps * np.eye(dd))
            fam.append((family, k, S, sign))
        if "caps" in layers:
            if hinf_cap is not None:
                cons.append(g <= (hinf_cap**2 / g_unit) * (1 - 1e-9))
            if h2_cap is not None:
                cons.append(cp.trace(Q) <= (h2_cap**2 / q_unit) * (1 - 1e-9))
        return cons, fam

    layers = {"region", "caps"}
    if use_hinf:
        layers.add("hinf")
    if use_h2:
        layers.add("h2")
    if reg is None or reg.real_interval()[1] > 0:
        layers.add("stab")
    cons, fam = build(layers)
    if objective == "poles":
        cons.append(cp.trace(X) == n)
        obj = cp.Minimize(cp.sum_squares(Y))
    else:
        wa = (a if objective == "mixed" else 1.0) * g_unit if use_hinf else 0.0
        wb = (b if objective == "mixed" else 1.0) * q_unit if use_h2 else 0.0
        if objective == "hinf":
            wb = 0.0
        if objective == "h2":
            wa = 0.0
        top = max(wa, wb) or 1.0
        expr = 0
        if use_hinf and wa:
            expr = expr + (wa / top) * g
        if use_h2 and wb:
            expr = expr + (wb / top) * cp.trace(Q)
        if isinstance(expr, int):  # only caps: a feasibility problem
            obj = cp.Minimize(cp.sum_squares(Y))
            cons.append(cp.trace(X) <= n * 1e6)
        else:
            obj = cp.Minimize(expr)
    prob = cp.Problem(obj, cons)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # "may be inaccurate": the verification decides
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver, **_SOLVER_OPTIONS[solver])
        status = prob.status
    except cp.error.SolverError as exc:
        status = f"solver_error: {exc}"
    solver_time = time.perf_counter() - t0

    if status not in ("optimal", "optimal_inaccurate") or X.value is None:
        raise InfeasibleDesign(_diagnose(cp, build, layers, solver, status, reg, hinf_cap, h2_cap))

    # ------------------------------------------------------------------ unscale
    Xs = 0.5 * (X.value + X.value.T)
    Ys = Y.value
    Ks = np.linalg.solve(Xs.T, Ys.T).T  # Ỹ X̃⁻¹
    K = Ks * Dinv[None, :]
    Xo = s_w**2 * (d[:, None] * Xs * d[None, :])
    Yo = s_w**2 * (Ys * d[None, :])
    gamma = math.sqrt(max(float(g.value), 0.0) * g_unit) if use_hinf else None
    Qo = q_unit * 0.5 * (Q.value + Q.value.T) if use_h2 else None
    nu = math.sqrt(max(float(np.trace(Qo)), 0.0)) if use_h2 else None

    margins: dict[str, float] = {}
    for family, _k, S, sign in fam:
        val = np.asarray(S.value, dtype=float)
        ev = np.linalg.eigvalsh(0.5 * (val + val.T))
        mg = float(-ev.max()) if sign < 0 else float(ev.min())
        margins[family] = min(margins.get(family, math.inf), mg)

    ver = _verify(plant, chans, K, reg, gamma, nu, use_hinf, use_h2, margins)
    design = Design(
        K=K, gamma=gamma, nu=nu, X=Xo, Y=Yo, Q=Qo, objective=objective, region=reg, plant=plant,
        channels=chans, solver=solver, status=status, solver_time=solver_time, verification=ver,
    )
    if not ver.passed:
        raise InfeasibleDesign(
            "the design failed its own verification: "
            + "; ".join(ver.failures)
            + f" (solver {solver} status {status}). Relax the region or caps, increase margin, "
            "or try another solver.\n" + design.summary()
        )
    return design


def _np_blocks(sc, layers, reg, X, Y, g, Q, nw, p1):
    """The LMI blocks for a batch of (X, Y, g, Q) — X (B, n, n), Y (B, m, n), g (B,),
    Q (B, p2, p2) — as numpy arrays (B, d, d): a list of (family, vertex, S, sign) with
    sign −1 for S ≺ 0 and +1 for S ≻ 0 (the standard form of the module docstring)."""
    Bn = X.shape[0]

    def bc(M):
        M = np.asarray(M, dtype=float)
        return np.broadcast_to(M, (Bn,) + M.shape[-2:]) if M.ndim == 2 else M

    def bm(rows):
        return np.concatenate([np.concatenate([bc(b) for b in row], axis=2) for row in rows], axis=1)

    T = lambda M: np.swapaxes(M, 1, 2)  # noqa: E731
    out = []
    for k, s in enumerate(sc):
        Mk = s["A"] @ X + s["B2"] @ Y
        He = Mk + T(Mk)
        if "hinf" in layers:
            E = s["C1"] @ X + s["D12"] @ Y
            gI = g[:, None, None] * np.eye(p1)
            blk = bm([[He, s["B1"], T(E)], [s["B1"].T, -np.eye(nw), s["D11"].T], [E, s["D11"], -gI]])
            out.append(("hinf", k, blk, -1))
        if "h2" in layers:
            F = s["C2"] @ X + s["D22"] @ Y
            out.append(("h2", k, bm([[Q, F], [T(F), X]]), +1))
            if "hinf" not in layers:
                out.append(("lyap", k, He + s["B1"] @ s["B1"].T, -1))
        if "stab" in layers and "hinf" not in layers and "h2" not in layers:
            out.append(("stab", k, He, -1))
        if "region" in layers and reg is not None:
            Lr, Mr = reg.L, reg.M
            dr = Lr.shape[0]
            rows = [[Lr[i, j] * X + Mr[i, j] * Mk + Mr[j, i] * T(Mk) for j in range(dr)] for i in range(dr)]
            out.append(("region", k, bm(rows), -1))
    return out


def _diagnose(cp, build, layers, solver, status, reg, hinf_cap, h2_cap) -> str:
    """Find the first layer of constraints that is infeasible, for the error message."""
    head = f"the synthesis LMIs are infeasible (solver {solver}: {status})"
    steps: list[tuple[set[str], str]] = [
        ({"stab"}, "no common quadratic Lyapunov function stabilizes all vertices with one gain "
                   "(the polytope is too large for this method): shrink the parameter box"),
    ]
    if reg is not None:
        steps.append(({"region"} | ({"stab"} if "stab" in layers else set()),
                      f"the pole region {reg!r} cannot hold the poles of every vertex with one "
                      "gain and one X: enlarge the region"))
    base = {"region"} | ({"stab"} if "stab" in layers else set())
    ch = {x for x in layers if x in ("hinf", "h2")}
    if ch:
        steps.append((base | ch, "the performance channels cannot be satisfied together with the "
                                 "region: relax the region or the margin"))
    if hinf_cap is not None or h2_cap is not None:
        caps = [c for c, v in (("hinf_cap", hinf_cap), ("h2_cap", h2_cap)) if v is not None]
        steps.append((base | ch | {"caps"}, f"the cap(s) {', '.join(caps)} are too tight: raise them"))
    for lay, msg in steps:
        cons, _ = build(lay)
        prob = cp.Problem(cp.Minimize(0), cons)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=solver)
            st = prob.status
        except cp.error.SolverError:
            return (f"{head}: the solver failed numerically already on the constraint layer "
                    f"{sorted(lay)} (it could not decide: {msg.split(':')[0]}); try another "
                    "solver, a larger margin, a looser region or a smaller parameter box")
        if st in ("infeasible", "infeasible_inaccurate"):
            return f"{head}: {msg}"
        if st not in ("optimal", "optimal_inaccurate"):
            return f"{head}: the solver returned {st!r} on the constraint layer {sorted(lay)}: {msg}"
    return f"{head}; every constraint layer is feasible on its own, so the solver failed numerically: try another solver or a larger margin"


def _verify(plant, chans, K, reg, gamma, nu, use_hinf, use_h2, margins) -> Verification:
    rtol = _VERIFY_RTOL
    checks: list[VertexCheck] = []
    failures: list[str] = []
    for k, (Ak, Bk) in enumerate(zip(plant.A_vertices, plant.B_vertices)):
        c = chans[k]
        Acl = Ak + Bk @ K
        poles = np.linalg.eigvals(Acl)
        stable = bool(np.all(poles.real < 0))
        inside = np.asarray(reg.contains(poles), dtype=bool) if reg is not None else poles.real < 0
        hi = hinf_norm(Acl, c["B1"], c["C1"] + c["D12"] @ K, c["D11"]) if use_hinf else None
        h2 = h2_norm(Acl, c["B1"], c["C2"] + c["D22"] @ K) if use_h2 else None
        checks.append(VertexCheck(k, poles, inside, stable, hi, h2))
        if not stable:
            failures.append(f"vertex {k} closed loop is unstable (poles {np.round(poles, 6).tolist()})")
        elif not inside.all():
            failures.append(f"vertex {k} has poles outside the region {reg!r}: {poles[~inside].tolist()}")
        if hi is not None and gamma is not None and not hi <= gamma * (1 + rtol):
            failures.append(f"vertex {k}: true H∞ norm {hi:.9g} exceeds the bound γ = {gamma:.9g}")
        if h2 is not None and nu is not None and not h2 <= nu * (1 + rtol):
            failures.append(f"vertex {k}: true H2 norm {h2:.9g} exceeds the bound ν = {nu:.9g}")
    hw = max(c.hinf for c in checks) if use_hinf else None
    h2w = max(c.h2 for c in checks) if use_h2 else None
    return Verification(checks, margins, hw, h2w, gamma, nu, rtol, failures)
