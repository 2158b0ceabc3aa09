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

Verification (:class:`Verification`, :func:`verify`) does not trust the solver. Four checks,
every one of which must pass for a design to be returned (else
:class:`~robustiol.errors.InfeasibleDesign` names what failed):

1. **Margins at the solver's point.** Every LMI family (``X``, ``hinf``, ``h2``, ``lyap``,
   ``region``, ``stab``) is evaluated at (X, Y = K X, g, Q) in the normalized units of the
   solve; a family whose smallest margin at some vertex is below −1e-7·max(1, ‖S‖₂)
   (``_MARGIN_TOL``: CVXOPT's default feasibility tolerance, the loosest solver's; Clarabel and
   SCS land within 2e-8 of the requested ε = 1e-7, measured) fails, naming the family, the
   vertex and the violation: the solver did not solve the problem it was given (Clarabel's
   "optimal_inaccurate" is accepted only through this check).
2. **Certificate of (X, K)** (:class:`Certificate`). With X and Y = K X fixed every LMI is a
   symmetric eigenvalue condition, checked at every vertex with a rounding tolerance; the
   certified γ is the smallest level at which the bounded-real block holds at every vertex
   (closed form by a Schur complement, then an eigenvalue check and bisection), the certified
   ν² = max_k trace((C2_k + D22_k K) X (C2_k + D22_k K)ᵀ), valid because the Lyapunov
   inequality holds at every vertex (Boyd et al. 1994 §6–7; Chilali & Gahinet 1996 for the
   region; ``docs/lmi.md`` §2). These, not the solver's √g and √trace Q
   (``Design.gamma_solver``, ``nu_solver``), are ``Design.gamma`` and ``Design.nu``. If only
   the Lyapunov part fails by a little, X is scaled by 1 + δ (δ = 1e-6, 1e-4, 1e-2) and the
   first scaling that certifies is kept (``Certificate.x_scale``).
3. **Poles** eig(A_k + B2_k K) against the region's closed-form ``contains``.
4. **True norms** at every vertex: H∞ by :func:`robustiol.analysis.hinf_norm` (Hamiltonian level
   sets; a norm whose iteration did not converge is a failure, never a number trusted) and H2
   by the Lyapunov equation, each at most the certified bound times (1 + ``rtol``), rtol = 1e-6:
   the two computations are independent, the norms are accurate to 2e-10 on well-conditioned
   loops but the Hamiltonian test resolves stiff (high-gain) loops only to ≈ 1e-8.

The certificate covers every plant of the polytope (the LMIs are affine in the vertex data, the
B1 B1ᵀ and H2 terms convex), the vertex checks 3–4 only the vertices, and all of it the
**linear** model. Measured on the seeded polytopes of the tests and on eq. (69), the certified
γ and ν are 1–3e-6 (relative) below the solver's; certification adds ≈ 1 ms (CSTR) to ≈ 15 ms
(10 states, 16 vertices) to the verification.

Reproducing the paper's eq. (69)
--------------------------------
The paper does not state the weights, W_d or the pole region behind K of eq. (69). With the
eq. (67) matrices as printed (A(θ) = θ·[[0.0013, 5.2e-5], [0.0155, 6.2e-4]], B = I,
θ ∈ [−0.8333, 0.85]) and the default channels, these settings give eq. (69) to its printed
digits (tests/test_synthesis.py)::

    plant = UncertainLinearModel.from_affine(np.zeros((2, 2)), [A1], np.eye(2),
                                             theta_box=[[-0.8333, 0.85]])      # W_d = I
    synthesize(plant, objective="mixed", a=1.0, b=1.0, region=HalfPlane(11.0))
    # K = [[-11.0066, -0.00087], [-0.00088, -11.0065]],  certified γ = 0.3945, ν = 3.355
    # (solver's 0.394514 and 3.354924; certified 0.394511 and 3.354920)

The problem is well posed although the half-plane does not bound the gain: b > 0 and the
default D22 = [0; I] penalize v in the H2 term. That term pulls the poles onto the region's
edge Re s = −11; the off-diagonals −0.00087, −0.00088 come from the coupling in A(θ).
Without a region the weights alone do it for a/b ≈ 645–660 (a = 655, b = 1: K = [[−11.016, −0.00095], [−0.00095, −11.007]]);
a = b = 1 without a region gives K ≈ −1.7 I. A scalar W_d = w·I changes nothing (γ and ν
scale by w, the argmin does not).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .analysis import h2_norm, hinf_norm
from . import checks
from .errors import InfeasibleDesign, InvalidInput
from .regions import Region, as_region, region_from_dict, region_to_dict
from .iolin import require_minimum_phase
from .polytope import (MAX_VERTICES, IntegralAugmented, UncertainLinearModel, check_vertex_count, plant_from_dict,
                       plant_to_dict, with_integral_action)

__all__ = ["synthesize", "verify", "Design", "Verification", "VertexCheck", "Certificate", "OBJECTIVES", "SOLVERS"]

OBJECTIVES: tuple[str, ...] = ("mixed", "hinf", "h2", "poles")
#: cvxpy solver name → the pip package that provides it
SOLVERS: dict[str, str] = {"CLARABEL": "clarabel", "SCS": "scs", "CVXOPT": "cvxopt"}
CHANNELS: tuple[str, ...] = ("B1", "C1", "D11", "D12", "C2", "D22")
#: The ``format`` and ``version`` of the JSON files :meth:`Design.save` writes.
DESIGN_FORMAT = "robustiol.design"
DESIGN_VERSION = 1

_DEFAULT_MARGIN = 1e-7
#: relative tolerance of "true norm ≤ certified bound" (two independent computations)
_VERIFY_RTOL = 1e-6
#: an LMI family fails at the solver's point when its margin < −_MARGIN_TOL·max(1, ‖S‖₂)
#: (normalized units): CVXOPT's default feasibility tolerance, the loosest of the solvers
_MARGIN_TOL = 1e-7
#: safety factor c of the rounding tolerance τ(S) = c·(2n + m + 2 + dim S)·eps·‖|S|‖_F
_ROUNDING_FACTOR = 2.0
#: relative slacks t tried for the certified level g = g* + t·max(g*, 1) (normalized units);
#: between the last that fails and the first that passes, _GAMMA_BISECTIONS bisections on g
_GAMMA_SLACKS = (1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2)
_GAMMA_BISECTIONS = 12
#: factors 1 + δ tried on X when the Lyapunov part fails by a little (the repair of Notes)
_X_REPAIRS = (1.0, 1.0 + 1e-6, 1.0 + 1e-4, 1.0 + 1e-2)
#: level sets allowed to analysis.hinf_norm in the verification
_HINF_MAX_ITER = 100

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
        True H∞ norm from w to z∞ (None when the H∞ channel is not part of the design):
        :func:`robustiol.analysis.hinf_norm`, an upper bound within 2e-10 when it converged;
        when it did not (``hinf_converged`` False) the last level tried, not a bound.
    h2 : float or None
        True H2 norm from w to z2 (None when the H2 channel is not part of the design).
    hinf_converged : bool or None
        Whether the H∞ norm's level-set iteration converged (None without the H∞ channel).
    """

    index: int
    poles: np.ndarray
    in_region: np.ndarray
    stable: bool
    hinf: float | None
    h2: float | None
    hinf_converged: bool | None = None


@dataclass(frozen=True)
class Certificate:
    """The returned (X, K) re-checked by symmetric eigenvalues, and the bounds it certifies.

    With X and Y = K X fixed every LMI of the synthesis is a plain symmetric-matrix condition,
    checked at every vertex with numpy (``eigvalsh``) in exactly rescaled coordinates (states
    by the powers of two of the solve, B1, [C1 D12] and [C2 D22] by powers of two nearest to
    the solve's scalars: a congruence that rounding commutes with, so the signs are those of
    the original problem). "S ≺ 0 holds" means λ_max(S) ≤ −τ(S), with the rounding tolerance

        τ(S) = 2·(2n + m + 2 + dim S)·eps·‖|S|‖_F,

    |S| being S assembled from the absolute values of its factors: a first-order bound on the
    error of forming S (products of n- and m-term sums, Higham 2002 §3.5) and of its computed
    eigenvalues (Weyl's inequality and the backward stability of the symmetric eigensolver),
    with a safety factor of 8 — floating-point error analysis, not interval arithmetic.

    The checks (Boyd et al. 1994 §6–7; Chilali & Gahinet 1996; ``docs/lmi.md`` §2):

    * ``"X"``: X ≻ 0;
    * ``"lyap"`` (with an H∞ or H2 channel): M_k + M_kᵀ + B1_k B1_kᵀ ≺ 0, M_k = (A_k + B2_k K) X;
    * ``"hinf"``: the bounded-real block [[M_k + M_kᵀ, B1_k, E_kᵀ], [B1_kᵀ, −I, D11_kᵀ],
      [E_k, D11_k, −g I]] ≺ 0, E_k = (C1_k + D12_k K) X, at the certified g. By a Schur
      complement on its upper-left part P_k = −[[M_k + M_kᵀ, B1_k], [B1_kᵀ, −I]] (≻ 0 by
      ``"lyap"``) the smallest such g is g* = max_k λ_max([E_k D11_k] P_k⁻¹ [E_k D11_k]ᵀ);
      the block is then checked by eigenvalues at g = g* + t·max(g*, 1) (normalized units)
      for t = 1e-12, 1e-10, …, 1e-2 until it passes at every vertex, then 12 bisections
      between the last level that failed and the first that passed; γ = √g of the last
      level that passed (g* itself makes the block singular and is never certified);
    * ``"h2"``: ν² = max_k trace((C2_k + D22_k K) X (C2_k + D22_k K)ᵀ) plus its rounding
      bound, certified by ``"lyap"`` (X then exceeds every vertex's controllability Gramian);
    * ``"region"``: L ⊗ X + M ⊗ M_k + Mᵀ ⊗ M_kᵀ ≺ 0; ``"stab"`` (objective "poles" with a
      region reaching Re s ≥ 0): M_k + M_kᵀ ≺ 0;
    * the caps: γ < hinf_cap, ν < h2_cap.

    The LMIs are affine (B1 B1ᵀ and the H2 trace convex) in the vertex data, so holding at the
    vertices they hold on the whole polytope: γ, ν and the region are guaranteed for every
    convex combination of the vertices, for the linear model.

    Repair: when only ``"lyap"``/``"hinf"``/``"h2"`` fail, X is scaled by 1 + δ for δ in 1e-6,
    1e-4, 1e-2 (K fixed, Y = K X scaled with it: M_k + M_kᵀ grows more negative relative to the
    fixed B1 B1ᵀ) and the first scaling that passes every check is the certificate. The
    X ≻ 0, region and stability conditions are homogeneous in X, so no scaling repairs them.

    Attributes
    ----------
    X : (n, n) ndarray
        The certifying Lyapunov matrix, ``x_scale`` times :attr:`Design.X` (original coordinates).
    x_scale : float
        1 + δ of the repair (1.0 when the solver's X certifies as is).
    gamma, nu : float or None
        The certified bounds (None when not designed for, or not certified).
    gamma_slack : float or None
        The t of the certified level g = g* + t·max(g*, 1).
    margins : dict of str → tuple of float
        Per family, per vertex (one entry for ``"X"``): −λ_max (for ≺ 0) or λ_min (for ≻ 0) in
        the certification's units; a check holds when its margin ≥ its tolerance.
    tolerances : dict of str → tuple of float
        τ(S) of each check, same layout.
    failures : list of str
        Empty when (X, K) certifies every condition.
    """

    X: np.ndarray
    x_scale: float
    gamma: float | None
    nu: float | None
    gamma_slack: float | None
    margins: dict[str, tuple[float, ...]]
    tolerances: dict[str, tuple[float, ...]]
    failures: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class BoxCheck:
    """A design on a grid of models (``characterize(method="multimodel")``), checked afterwards
    over the whole box Θ: the :class:`Certificate` of the design's (X, K) re-derived at the
    plant's :attr:`~robustiol.uncertainty.CharacterizedModel.box_models`.

    Attributes
    ----------
    kind : str
        ``"certified"`` when the models are the vertices of a polytope containing every A(θ),
        B(θ) of Θ (then, where the certificate holds, γ, ν and the pole region hold on all of
        Θ for the linear model); ``"sampled"`` when they are samples of Θ (an estimate).
    description : str
        The models checked.
    n_models : int
    passed : bool
        Whether the certificate holds at every one of them.
    gamma, nu : float or None
        The bounds certified there (may exceed the design's, which hold on the grid).
    failures : list of str
        The first failures (at most 5), when not passed.
    seconds : float
    """

    kind: str
    description: str
    n_models: int
    passed: bool
    gamma: float | None
    nu: float | None
    failures: list[str]
    seconds: float

    def sentence(self) -> str:
        if self.passed:
            what = {"certified": "certified over all of Θ", "sampled": "holds at every sample (an estimate, not a proof)"}
            bounds = ", ".join(f"{k} = {v:.6g}" for k, v in (("γ", self.gamma), ("ν", self.nu)) if v is not None)
            return (f"box check ({self.kind}): the certificate of (X, K) holds at {self.description}: "
                    f"{what[self.kind]}" + (f" ({bounds})" if bounds else ""))
        return (f"box check ({self.kind}): the certificate of (X, K) does NOT hold at {self.description} "
                f"({'; '.join(self.failures[:2])}): the design is certified at the grid models only")


@dataclass(frozen=True)
class Verification:
    """Everything :func:`synthesize` checked about its answer.

    A design passes when (1) every LMI family holds at the solver's point within the margin
    tolerance, (2) the :class:`Certificate` of (X, K) holds, (3) every vertex's closed-loop
    poles are stable and in the region, and (4) every true norm converged and lies below its
    certified bound (relative ``rtol``).

    Attributes
    ----------
    vertices : list of VertexCheck
    lmi_margins : dict of str → float
        Smallest eigenvalue margin of each LMI family at the solver's point (X, Y = K X, g and
        Q of the solver), in the normalized units the problem was solved in (> 0: strictly
        satisfied; ``"hinf"`` is min_k −λ_max of the H∞ blocks, ``"h2"`` min_k λ_min of the H2
        blocks, ``"lyap"``, ``"region"``, ``"stab"`` and ``"X"`` likewise).
    hinf_worst, h2_worst : float or None
        Worst true norm over the vertices.
    gamma, nu : float or None
        The certified bounds (:attr:`Certificate.gamma`, ``nu``); None when the channel is not
        designed for or could not be certified.
    rtol : float
        Relative tolerance of the norm checks.
    failures : list of str
        Empty when the design passed.
    gamma_solver, nu_solver : float or None
        The solver's √g and √trace Q (not certified).
    lmi_margins_by_vertex : dict of str → tuple of float
        The margins of :attr:`lmi_margins` per vertex (one entry for ``"X"``).
    margin_tol : float
        A family fails at the solver's point when its margin < −margin_tol·max(1, ‖S‖₂).
    certificate : Certificate or None
    notes : list of str
        What the verification accepted with its tolerance: poles on a region's boundary within
        :data:`POLE_TOL` of its scale (the LMIs place them there up to the solver's accuracy);
        the box check's verdict.
    input_peaks : (m,) ndarray or None
        With ``u_bound`` / ``v_bound``: the largest |u_j − u_s,j| (or |v_j|) over the invariant
        ellipsoid E of X, re-derived from the returned (X, K) — exact for the linear model.
    box_check : BoxCheck or None
        For a plant characterized on a grid of models: the same certificate over all of Θ
        (certified at the overbound's vertices where there is one, else at samples). It does not
        decide whether the design is returned; it says how far its evidence reaches.
    """

    vertices: list[VertexCheck]
    lmi_margins: dict[str, float]
    hinf_worst: float | None
    h2_worst: float | None
    gamma: float | None
    nu: float | None
    rtol: float
    failures: list[str] = field(default_factory=list)
    gamma_solver: float | None = None
    nu_solver: float | None = None
    lmi_margins_by_vertex: dict[str, tuple[float, ...]] = field(default_factory=dict)
    margin_tol: float = _MARGIN_TOL
    certificate: Certificate | None = None
    notes: list[str] = field(default_factory=list)
    box_check: BoxCheck | None = None
    input_peaks: np.ndarray | None = None

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclass(frozen=True, eq=False)
class Design:
    """The result of :func:`synthesize`.

    Every number says where it comes from: *certified* values are re-derived from the returned
    (X, K) by the eigenvalue checks of :class:`Certificate` (and hold for every plant of the
    polytope); *solver* values are what the SDP solver returned, kept for comparison.

    Attributes
    ----------
    K : (m, n) ndarray
        The state-feedback gain, v = K z (feeds :class:`robustiol.Simulator` directly); the
        solver's Ỹ X̃⁻¹, unscaled. The certificate is for this K.
    gamma : float or None
        Certified H∞ bound: ‖T_{z∞w}‖∞ ≤ γ at every plant of the polytope, the level at which
        the bounded-real LMI holds by eigenvalues with K and :attr:`X_certified`
        (``verification.certificate``; within 12 bisections of the smallest such level);
        None if the H∞ channel was not designed for.
    nu : float or None
        Certified H2 bound: ‖T_{z2w}‖₂ ≤ ν, ν² = max_k trace((C2_k + D22_k K) X (C2_k + D22_k K)ᵀ)
        certified by the Lyapunov inequality at every vertex; None if the H2 channel was not
        designed for.
    X : (n, n) ndarray
        The solver's common Lyapunov matrix (original coordinates; V(z) = zᵀ X⁻¹ z decreases
        along every vertex's closed loop). The certificate uses ``x_scale`` · X
        (:attr:`X_certified`), the same matrix unless the repair was needed.
    Y : (m, n) ndarray
        The solver's Y; K = Y X⁻¹ (to rounding).
    Q : (p2, p2) ndarray or None
        The solver's Q of the H2 LMI (trace Q = ``nu_solver`` squared).
    objective : str
    region : Region or None
    plant : UncertainLinearModel
    channels : list of dict
        The matrices B1, C1, D11, D12, C2, D22 used at each vertex.
    solver : str
    status : str
        The solver's status string. Clarabel often ends "optimal_inaccurate" (AlmostSolved: its
        dual residual stalls at ≈ 2e-8, just above its 1e-8 tolerance) on these problems;
        :attr:`verification` — not the status — decides whether a design is returned.
    solver_time : float
        Seconds in ``problem.solve`` (cvxpy canonicalization + solver).
    verification : Verification
    gamma_solver : float or None
        The solver's √g: a bound only as good as the solver's feasibility (not certified).
    nu_solver : float or None
        The solver's √trace Q (not certified).
    hinf_cap, h2_cap : float or None
        The caps requested (the certificate checks γ < hinf_cap, ν < h2_cap).
    verify_time : float
        Seconds spent in the verification (margins, certificate, poles, true norms).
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
    gamma_solver: float | None = None
    nu_solver: float | None = None
    hinf_cap: float | None = None
    h2_cap: float | None = None
    verify_time: float = 0.0

    @property
    def K_z(self) -> np.ndarray:
        """The gain on z̄, (m, n): all of :attr:`K` unless the design has integral action."""
        if isinstance(self.plant, IntegralAugmented):
            return self.K[:, : self.plant.base.n]
        return self.K

    @property
    def K_i(self) -> np.ndarray | None:
        """The gain on the integral states ξ (v = K_z z̄ + K_i ξ), (m, m_y); None without
        integral action (``synthesize(..., integral=True)``)."""
        if isinstance(self.plant, IntegralAugmented):
            return self.K[:, self.plant.base.n:]
        return None

    @property
    def X_certified(self) -> np.ndarray:
        """(n, n) ndarray: the X of the certificate (``x_scale`` · X)."""
        c = self.verification.certificate
        return self.X if c is None else c.X

    def closed_loop(self, theta: Any) -> np.ndarray:
        """The closed-loop state matrix A(θ) + B(θ) K, an (n, n) array.

        Parameters
        ----------
        theta : array_like
            A point of the plant's parameter box, or vertex weights for a model without a box
            (see :meth:`UncertainLinearModel.weights`).
        """
        return self.plant.A(theta) + self.plant.B(theta) @ self.K

    def to_control(self, channel: str = "hinf") -> list[Any]:
        """The closed loop at every vertex as python-control ``StateSpace`` models (for
        ``control.step_response``, ``bode``, ``margin``, ``poles`` …).

        Parameters
        ----------
        channel : {"hinf", "h2", "state"}
            Which closed loop, with A_cl = A_k + B_k K at vertex k (eq. 21's outer loop on the
            polytope) and the design's channels (:attr:`channels`):

            * ``"hinf"``: w → z∞, (A_cl, B1, C1 + D12 K, D11), whose H∞ norm :attr:`gamma`
              bounds;
            * ``"h2"``: w → z2, (A_cl, B1, C2 + D22 K, 0), whose H2 norm :attr:`nu` bounds;
            * ``"state"``: d̃ → z, (A_cl, W_d, I, 0).

        Returns
        -------
        list of N control.StateSpace, in the order of ``plant.A_vertices``.
        """
        try:
            import control
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("Design.to_control needs python-control: pip install control") from None
        if channel not in ("hinf", "h2", "state"):
            raise InvalidInput(f"channel must be 'hinf', 'h2' or 'state', got {channel!r}")
        out = []
        for A, B, ch in zip(self.plant.A_vertices, self.plant.B_vertices, self.channels):
            Acl = A + B @ self.K
            if channel == "hinf":
                out.append(control.ss(Acl, ch["B1"], ch["C1"] + ch["D12"] @ self.K, ch["D11"]))
            elif channel == "h2":
                C = ch["C2"] + ch["D22"] @ self.K
                out.append(control.ss(Acl, ch["B1"], C, np.zeros((C.shape[0], ch["B1"].shape[1]))))
            else:
                n = Acl.shape[0]
                out.append(control.ss(Acl, self.plant.W_d, np.eye(n), np.zeros((n, self.plant.n_d))))
        return out

    def save(self, path: Any) -> None:
        """Writes the design to a JSON file (format ``robustiol.design``, version 1).

        The file holds K, the solver's X, Y, Q, γ and ν (and its status, times and caps), the
        objective, the pole region (its elementary parts), the channels per vertex and the
        plant as its polytope (vertices, W_d, box, parameter names; integral action as the base
        and C: :func:`robustiol.polytope.plant_to_dict`). Numbers are written exactly
        (shortest round-trip decimals). A characterized plant's symbolic model and box models
        are not saved; load the design and re-characterize the model to simulate it.
        """
        doc = {
            "format": DESIGN_FORMAT,
            "version": DESIGN_VERSION,
            "K": self.K.tolist(),
            "X": self.X.tolist(),
            "Y": self.Y.tolist(),
            "Q": None if self.Q is None else np.asarray(self.Q).tolist(),
            "objective": self.objective,
            "region": region_to_dict(self.region),
            "plant": plant_to_dict(self.plant),
            "channels": [{k: np.asarray(v).tolist() for k, v in ch.items()} for ch in self.channels],
            "solver": self.solver,
            "status": self.status,
            "solver_time": self.solver_time,
            "verify_time": self.verify_time,
            "gamma_solver": self.gamma_solver,
            "nu_solver": self.nu_solver,
            "hinf_cap": self.hinf_cap,
            "h2_cap": self.h2_cap,
            # What this design certified when saved; load() certifies again and reports that.
            "certified": {"gamma": self.gamma, "nu": self.nu},
        }
        checks.write_json_file(path, doc)

    @classmethod
    def load(cls, path: Any) -> "Design":
        """Reads a design :meth:`save` wrote, and verifies it again.

        Nothing numerical is trusted from the file: the plant, region and channels are
        validated as their constructors validate them, and the returned design's
        :attr:`verification`, :attr:`gamma` and :attr:`nu` are those of :func:`verify` on the
        loaded K, X and solver values (as when it was designed, without the box check of a
        characterized plant, whose models are not saved).

        Raises
        ------
        InvalidInput
            Not a robustiol design file, another version, a missing or malformed entry (the
            message names it), or matrices whose shapes do not fit together.
        """
        doc = checks.read_json_file(path, "design", DESIGN_FORMAT, DESIGN_VERSION)
        keys = {"format", "version", "K", "X", "Y", "Q", "objective", "region", "plant", "channels", "solver", "status",
                "solver_time", "verify_time", "gamma_solver", "nu_solver", "hinf_cap", "h2_cap", "certified"}
        if set(doc) != keys:
            raise InvalidInput(f"{path}: a design file has exactly the keys {sorted(keys)}; "
                               f"missing {sorted(keys - set(doc))}, unknown {sorted(set(doc) - keys)}")

        def number(key: str, optional: bool = True) -> float | None:
            v = doc[key]
            if v is None and optional:
                return None
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InvalidInput(f"{path}: {key} must be a finite number{' or null' if optional else ''}, got {v!r}")
            return float(v)

        def text(key: str) -> str:
            if not isinstance(doc[key], str):
                raise InvalidInput(f"{path}: {key} must be a string, got {doc[key]!r}")
            return doc[key]

        plant = plant_from_dict(doc["plant"])
        n_all = plant.n
        K = _mat(doc["K"], "K")
        X = _mat(doc["X"], "X")
        Y = _mat(doc["Y"], "Y")
        Q = None if doc["Q"] is None else _mat(doc["Q"], "Q")
        if K.shape != (plant.m, n_all) or X.shape != (n_all, n_all) or Y.shape != K.shape:
            raise InvalidInput(f"{path}: K {K.shape}, X {X.shape}, Y {Y.shape} do not fit the plant "
                               f"(m = {plant.m}, n = {n_all})")
        chans = doc["channels"]
        if not isinstance(chans, list) or len(chans) != plant.n_vertices:
            raise InvalidInput(f"{path}: channels must be a list of {plant.n_vertices} entries (one per vertex)")
        if any(not isinstance(ch, dict) for ch in chans):
            raise InvalidInput(f"{path}: every channels entry must be an object of matrices")
        channels = _channels(plant, {k: [ch.get(k) for ch in chans] for k in CHANNELS})
        objective = text("objective")
        if objective not in OBJECTIVES:
            raise InvalidInput(f"{path}: objective must be one of {OBJECTIVES}, got {objective!r}")
        d = cls(
            K=K, gamma=None, nu=None, X=X, Y=Y, Q=Q, objective=objective, region=region_from_dict(doc["region"]),
            plant=plant, channels=channels, solver=text("solver"), status=text("status"),
            solver_time=number("solver_time", optional=False) or 0.0, verification=None,  # type: ignore[arg-type]
            gamma_solver=number("gamma_solver"), nu_solver=number("nu_solver"), hinf_cap=number("hinf_cap"),
            h2_cap=number("h2_cap"), verify_time=number("verify_time", optional=False) or 0.0,
        )
        ver = verify(d)
        return dataclasses.replace(d, verification=ver, gamma=ver.gamma, nu=ver.nu)

    def summary(self) -> str:
        """A readable report of the design and of its verification."""
        v = self.verification
        lines = [
            f"Design ({self.objective}, {self.plant.n_vertices} vertices, solver {self.solver}: "
            f"{self.status}, {self.solver_time * 1e3:.1f} ms; verification {self.verify_time * 1e3:.1f} ms)",
            "K =",
            np.array2string(self.K, precision=6, suppress_small=False),
        ]

        def num(x):
            return "—" if x is None else f"{x:.6g}"

        if self.gamma_solver is not None or self.gamma is not None:
            lines.append(
                f"H∞: certified γ = {num(self.gamma)} (solver {num(self.gamma_solver)})   "
                f"worst true H∞ norm = {num(v.hinf_worst)}"
            )
        if self.nu_solver is not None or self.nu is not None:
            lines.append(
                f"H2: certified ν = {num(self.nu)} (solver {num(self.nu_solver)})   "
                f"worst true H2 norm = {num(v.h2_worst)}"
            )
        if self.region is not None:
            lines.append(f"region: {self.region!r}")
        for c in v.vertices:
            poles = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in c.poles)
            ok = "ok" if c.stable and c.in_region.all() else "OUTSIDE"
            lines.append(f"  vertex {c.index}: poles [{poles}] {ok}")
        lines.append(
            "LMI margins at the solver's point: "
            + ", ".join(f"{k} {val:.3g}" for k, val in v.lmi_margins.items())
        )
        cert = v.certificate
        if cert is not None:
            lines.append(
                "certificate of (X, K): "
                + ("holds" if cert.passed else "FAILS")
                + (f" with X scaled by {cert.x_scale:.6g}" if cert.x_scale != 1.0 else "")
                + (f", γ at slack {cert.gamma_slack:g}" if cert.gamma_slack is not None else "")
            )
        if v.box_check is not None:
            lines.append(v.box_check.sentence())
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


def _input_channel(plant: UncertainLinearModel, channels: Mapping[str, Any] | None, weights: Any,
                   user_keys: set[str]) -> tuple[Mapping[str, Any] | None, str | None]:
    """The channels after ``input_weights`` (see :func:`synthesize`) and a note on the H2 input
    rows when the default chose them (``user_keys``: the channels the user gave)."""
    if isinstance(weights, str):
        if weights not in ("physical", "outer"):
            raise InvalidInput(f"input_weights must be None, 'physical', 'outer', a mapping input → weight or an "
                               f"array, got {weights!r}")
        if weights == "outer":
            return channels, None
        return _physical_input_channel(plant, channels, np.ones(plant.m)), None
    if weights is not None:
        return _physical_input_channel(plant, channels, weights), None
    knows_beta = getattr(plant, "lin", None) is not None and getattr(plant, "op", None) is not None
    given = user_keys & {"C2", "D22"}
    if not knows_beta or given:
        return channels, None
    names = [s.name for s in plant.lin.model.inputs]
    return _physical_input_channel(plant, channels, np.ones(plant.m)), (
        f"H2 channel: z and the physical inputs u − u_s ≈ β_o(x_s)⁻¹ v with unit weights (1 per unit of {', '.join(names)}); "
        "give input_weights in 1/(acceptable excursion) to trade speed against effort, or input_weights='outer' to "
        "penalize v (the paper's channel)")


def _weights(names: Sequence[str], weights: Any, what: str) -> np.ndarray:
    """Weights ≥ 0 per name from a mapping (names or Symbols; unnamed get 0) or an array."""
    k = len(names)
    if isinstance(weights, Mapping):
        w = np.zeros(k)
        for key, val in weights.items():
            name = getattr(key, "name", str(key))
            if name not in names:
                raise InvalidInput(f"{what}: {key!r} is not one of {list(names)}")
            w[list(names).index(name)] = checks.number(val, f"{what}[{name!r}]", minimum=0.0)
        return w
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInput(f"{what} must be a mapping name → weight or a ({k},) array, got {weights!r}") from None
    if w.shape != (k,) or not (np.isfinite(w) & (w >= 0)).all():
        raise InvalidInput(f"{what} must be {k} finite weights ≥ 0 (one per {list(names)}), got {weights!r}")
    return w


def _output_weights(plant: UncertainLinearModel, channels: Mapping[str, Any] | None, weights: Any) -> dict[str, Any]:
    """``channels`` with C1 = diag(w_z) and C2 = [diag(w_z); 0], w_z the output weights repeated
    over each output's chain (see :func:`synthesize`'s ``output_weights``)."""
    lin = getattr(plant, "lin", None)
    if lin is None:
        raise InvalidInput("output_weights needs a characterized plant (robustiol.characterize), which knows the outputs")
    channels = dict(channels or {})
    if {"C1", "C2"} & set(channels):
        raise InvalidInput("give output_weights or channels['C1'] / channels['C2'], not both")
    names = [str(h) for h in lin.model.h]
    w = _weights(names, weights, "output_weights")
    wz = np.concatenate([np.full(int(r), wi) for wi, r in zip(w, lin.relative_degrees)])
    if isinstance(plant, IntegralAugmented):  # each output's integral state ξ_i weighed like its chain
        wz = np.concatenate([wz, w])
    m = plant.m
    channels["C1"] = np.diag(wz)
    channels["C2"] = np.vstack([np.diag(wz), np.zeros((m, plant.n))])
    return channels


def _physical_input_channel(plant: UncertainLinearModel, channels: Mapping[str, Any] | None, weights: Any) -> dict[str, Any]:
    """``channels`` with the H2 channel's input rows D22 = [0; diag(w) β_o(x_s)⁻¹] (see
    :func:`synthesize`'s ``input_weights``)."""
    lin, op = getattr(plant, "lin", None), getattr(plant, "op", None)
    if lin is None or op is None:
        raise InvalidInput("input_weights needs a characterized plant (robustiol.characterize), which knows β_o(x_s)")
    channels = dict(channels or {})
    if "D22" in channels:
        raise InvalidInput("give input_weights or channels['D22'], not both")
    names = [s.name for s in lin.model.inputs]
    m = len(names)
    w = _weights(names, weights, "input_weights")
    beta_inv = np.linalg.inv(np.asarray(lin.beta_at(op.x), dtype=float))
    C2 = _mat(channels["C2"], "C2") if "C2" in channels else np.vstack([np.eye(plant.n), np.zeros((m, plant.n))])
    if C2.shape[0] != plant.n + m:
        raise InvalidInput(f"input_weights needs the default H2 outputs (z and one row per input): C2 has {C2.shape[0]} rows")
    channels["C2"] = C2
    channels["D22"] = np.vstack([np.zeros((plant.n, m)), np.diag(w) @ beta_inv])
    return channels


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


@dataclass(frozen=True)
class _Units:
    """The normalization of the problem: states z = D z̃ (D = diag(d), powers of two), w by
    s_w, z∞ by s_1, z2 by s_2; ``sc`` the scaled vertex data; g = g_unit·g̃, trace Q =
    q_unit·trace Q̃, X = s_w²·D X̃ D, K = K̃ D⁻¹."""

    d: np.ndarray
    s_w: float
    s_1: float
    s_2: float
    sc: list[dict[str, np.ndarray]]

    @property
    def g_unit(self) -> float:
        return (self.s_w * self.s_1) ** 2

    @property
    def q_unit(self) -> float:
        return (self.s_w * self.s_2) ** 2

    def X(self, X: np.ndarray) -> np.ndarray:
        """X̃ = D⁻¹ X D⁻¹ / s_w² (exact when s_w is a power of two)."""
        return X / (self.s_w**2 * self.d[:, None] * self.d[None, :])

    def K(self, K: np.ndarray) -> np.ndarray:
        """K̃ = K D."""
        return K * self.d[None, :]


def _pow2(x: float) -> float:
    return 2.0 ** round(math.log2(x))


def _normalization(plant: UncertainLinearModel, chans: list[dict[str, np.ndarray]], *, pow2: bool = False,
                   reg: Region | None = None) -> _Units:
    """Scaled vertex data (module docstring, "Numerics"); with ``pow2`` the scalars are rounded
    to powers of two so that the whole rescaling is exact in floating point. With ``reg``, an
    offset-free plant's integral states are scaled by the region's time scale (see
    :func:`_state_scaling`)."""
    d = _state_scaling(plant, chans)
    if isinstance(plant, IntegralAugmented) and reg is not None:
        # ξ = ∫(y − y_s) is of the size of y times the loop's time scale 1/α (α the slowest
        # decay the region allows): measured in units of y/(2α) (a power of two), X's integral
        # block is of the size of its z block instead of ≈ α² times smaller (near-singular for
        # fast regions; on the CSTR 39 of 40 region/channel/objective cases then pass, against
        # about half before).
        slow = -reg.real_interval()[1]
        if math.isfinite(slow) and slow > 0:
            d = d.copy()
            d[plant.base.n:] *= 2.0 ** round(math.log2(0.5 / slow))
    Dinv = 1.0 / d
    sc = []  # scaled data per vertex
    for k in range(plant.n_vertices):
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
    if pow2:
        s_w, s_1, s_2 = _pow2(s_w), _pow2(s_1), _pow2(s_2)
    for s in sc:
        s["B1"] = s["B1"] / s_w
        s["D11"] = s["D11"] / (s_w * s_1)
        s["C1"], s["D12"] = s["C1"] / s_1, s["D12"] / s_1
        s["C2"], s["D22"] = s["C2"] / s_2, s["D22"] / s_2
    return _Units(d, float(s_w), float(s_1), float(s_2), sc)


def _layers(use_hinf: bool, use_h2: bool, reg: Region | None) -> set[str]:
    layers = {"region", "caps", "bounds"}
    if use_hinf:
        layers.add("hinf")
    if use_h2:
        layers.add("h2")
    if reg is None or reg.real_interval()[1] > 0:
        layers.add("stab")
    return layers


def _check_well_posed(objective: str, use_hinf: bool, use_h2: bool, chans, reg: Region | None,
                      a: float, b: float, hinf_cap, h2_cap) -> None:
    """Refuse objectives whose infimum is approached by ever higher gain (InvalidInput).

    High gain makes the H∞ norm to z∞ (the H2 norm to z2) arbitrarily small when z∞ (z2) does
    not see v, i.e. D12 = 0 (D22 = 0) at every vertex. Something else must bound the gain: a
    designed channel that penalizes v (through the objective's weight or a cap), or a pole
    region whose real part is bounded below (a disk, a vertical strip, or an intersection
    with one: ``Region.real_interval()[0] > −∞``), which bounds how fast the poles can be.
    A half-plane, a conic sector, a horizontal strip and their intersections do not.
    """
    if objective == "poles":
        return
    lo, hi = reg.real_interval() if reg is not None else (-math.inf, math.inf)
    if math.isfinite(lo):
        return
    pen_hinf = use_hinf and any(np.any(c["D12"]) for c in chans)
    pen_h2 = use_h2 and any(np.any(c["D22"]) for c in chans)
    if pen_hinf or pen_h2:
        return
    if reg is None:
        where = "there is no pole region"
    else:
        name = repr(reg).split("  #")[0]
        where = (f"the region {name} does not bound the poles on the left (its real points are "
                 f"({lo:g}, {hi:g})), so it does not bound the gain")
    region_fix = ("add a pole region whose real part is bounded below — a Disk or a VerticalStrip, "
                  "alone or intersected with the present one")
    if use_hinf and use_h2:
        raise InvalidInput(
            f"objective {objective!r} with D12 = 0 and D22 = 0 is ill-posed: high gain makes both "
            f"γ and ν arbitrarily small, and {where}. Penalize v in z∞ or z2 (channels D12 or "
            f"D22; the default D22 = [0; I] does), or {region_fix}"
        )
    if use_hinf:
        if objective == "mixed":
            head = (f"objective 'mixed' with b = {b:g} and no h2_cap is the pure H∞ problem, and "
                    "with D12 = 0 it is ill-posed")
            fix = ("give weights on both (b > 0, or an h2_cap: the default D22 = [0; I] penalizes v), "
                   f"penalize v in z∞ (channels D12), or {region_fix}")
        else:
            head = "objective 'hinf' with D12 = 0 is ill-posed"
            fix = (f"penalize v in z∞ (channels D12), {region_fix}, or use objective 'mixed' "
                   "with b > 0 (or an h2_cap; the default D22 = [0; I] penalizes v)")
        raise InvalidInput(
            f"{head}: a state feedback makes the H∞ norm to z∞ arbitrarily small by high gain, "
            f"and {where}. {fix[0].upper() + fix[1:]}"
        )
    if objective == "mixed":
        head = (f"objective 'mixed' with a = {a:g} and no hinf_cap is the pure H2 problem, and with "
                "D22 = 0 it is ill-posed")
        fix = ("give weights on both (a > 0 or a hinf_cap, with D12 penalizing v), penalize v in z2 "
               f"(channels D22), or {region_fix}")
    else:
        head = "objective 'h2' with D22 = 0 is ill-posed"
        fix = (f"penalize v in z2 (channels D22), {region_fix}, or use objective 'mixed' with a "
               "penalized z∞ (channels D12)")
    raise InvalidInput(
        f"{head}: high gain makes ν arbitrarily small, and {where}. {fix[0].upper() + fix[1:]}"
    )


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
    allow_non_minimum_phase: bool = False,
    max_vertices: int = MAX_VERTICES,
    input_weights: Any = None,
    output_weights: Any = None,
    integral: Any = False,
    u_bound: Any = None,
    v_bound: Any = None,
    z0: Any = None,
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
    allow_non_minimum_phase : bool
        A characterized plant (:func:`robustiol.characterize`) whose zero dynamics at its
        operating point are not asymptotically stable is refused unless this is True.
    max_vertices : int
        A plant with more vertices is refused before the LMIs are built (the message estimates
        the time and memory and says what to do instead).
    input_weights : None, "physical", "outer", mapping input (Symbol or name) → weight, or (m,) array_like
        What the H2 channel's input rows penalize. With weights w, the physical inputs
        linearized at the operating point, w_j·(u − u_s)_j with u − u_s ≈ β_o(x_s)⁻¹ v (eq. 21
        at x = x_s): D22 = [0; diag(w) β_o(x_s)⁻¹]. A weight is 1 / (the input's acceptable
        excursion, in its units): ``{"Q": 1/500}`` for ±500 kJ/min of heat duty; inputs not
        named get 0. ``"physical"`` is unit weights (1 per unit of each input). ``"outer"``
        penalizes the outer input v itself (D22 = [0; I], the paper's §4 channel). ``None`` (the
        default): ``"physical"`` for a characterized plant (:func:`robustiol.characterize`: it
        knows β_o) unless ``channels`` gives ``C2`` or ``D22``, else ``"outer"``; the design's
        notes say which. Weights need a characterized plant and cannot be combined with
        ``channels["D22"]``.
    integral : bool or (m_y, n) array_like
        Offset-free design: synthesize v = K_z z̄ + K_i ξ on the plant augmented with the
        integrators ξ̇ = y − y_s = C z̄ (:func:`robustiol.polytope.with_integral_action`; True:
        C picks each output from its chain, an array gives C). The same LMIs and region apply
        to the augmented vertices; the design's :attr:`Design.K_z`, :attr:`Design.K_i` feed
        ``ClosedLoop(lin, op, design)``. The default channels then weigh ξ like z (and
        ``output_weights`` scales each output's ξ with its chain).
    u_bound : mapping input → bound, or (m,) array_like, optional
        Keep the physical inputs within |u_j − u_s,j| ≤ u_bound_j (linearized, u − u_s ≈
        β_o(x_s)⁻¹ v) everywhere in the invariant ellipsoid E = {z̄ : z̄ᵀ X⁻¹ z̄ ≤ 1} of the
        design's Lyapunov matrix X: the LMIs [[μ_j², r_j Y], [(r_j Y)ᵀ, X]] ⪰ 0 (Y = K X, r_j
        the j-th row of β_o(x_s)⁻¹; Boyd et al. 1994, §7.2.3). E is invariant for the linear
        loop at every vertex without the disturbance, so a trajectory of it that starts in E
        keeps the inputs within the bound; ``z0`` puts the starts you care about in E. Needs a
        characterized plant (inputs without a bound: ``inf``). The verification re-derives
        max over E of |u_j − u_s,j| = √(r_j K X Kᵀ r_jᵀ) (``Verification.input_peaks``).
    v_bound : float or (m,) array_like, optional
        The same on the outer input v = K z̄ itself (any plant).
    z0 : (k, n) array_like, optional
        Initial deviations z̄0 = z(x0) − z(x_s) (for an offset-free design, with or without the
        zero integral states) that E must contain: [[1, z̄0ᵀ], [z̄0, X]] ⪰ 0. Without it E is
        what the LMIs leave (sized by the disturbance channel).
    output_weights : mapping output (Symbol or name) → weight, or (p,) array_like, optional
        Per-output scales of the performance outputs, 1 / (an acceptable excursion in the
        output's units): the z rows of the H∞ output (C1 = I) and of the H2 output
        (C2 = [I; 0]) of output y_i's chain (y_i and its r_i − 1 derivatives) are multiplied by
        w_i. Needs a characterized plant; cannot be combined with ``channels["C1"]`` or
        ``["C2"]``.

    Returns
    -------
    Design
        ``gamma`` and ``nu`` are certified by the returned (X, K) (:class:`Certificate`); the
        solver's √g and √trace Q are ``gamma_solver`` and ``nu_solver``.

    Raises
    ------
    InvalidInput
        Bad arguments, inconsistent channel shapes, an empty region, an ill-posed objective
        (a channel that does not see v — D12 = 0 for H∞, D22 = 0 for H2 — optimized with
        nothing else bounding the gain: no penalized channel among those designed for, and no
        region whose real part is bounded below; see ``_check_well_posed``).
    InfeasibleDesign
        The solver found no solution (the message names the constraint that makes it
        infeasible and what to relax), or the solution failed verification (the message lists
        every failed check: an LMI family at the solver's point, the certificate, a pole, a
        norm that did not converge or exceeds its certified bound).
    ImportError
        cvxpy or the requested solver is missing (the message names the package).
    """
    if not isinstance(plant, UncertainLinearModel):
        raise InvalidInput(
            f"plant must be an UncertainLinearModel (UncertainLinearModel.from_vertices), got {type(plant).__name__}"
        )
    if objective not in OBJECTIVES:
        raise InvalidInput(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    lin, op = getattr(plant, "lin", None), getattr(plant, "op", None)
    if lin is not None and op is not None:  # a characterized nonlinear plant: its zero dynamics
        require_minimum_phase(lin, op, allow_non_minimum_phase, "synthesize")
    check_vertex_count(
        plant.n_vertices, plant.n, plant.m, checks.integer(max_vertices, "max_vertices", minimum=1), "the plant",
        "characterize with method='multimodel' and a coarser grid, or design on a subset of the vertices "
        "(UncertainLinearModel.from_vertices) and check the whole box afterwards (robustiol.montecarlo)",
    )
    a = checks.number(a, "a", minimum=0.0)
    b = checks.number(b, "b", minimum=0.0)
    if objective == "mixed" and a == 0 and b == 0:
        raise InvalidInput("objective 'mixed' needs a > 0 or b > 0")
    if hinf_cap is not None:
        hinf_cap = checks.number(hinf_cap, "hinf_cap", positive=True)
    if h2_cap is not None:
        h2_cap = checks.number(h2_cap, "h2_cap", positive=True)
    if margin is not None:
        margin = checks.number(margin, "margin", positive=True)
    eps = _DEFAULT_MARGIN if margin is None else float(margin)
    reg = as_region(region)
    cp = _import_cvxpy(solver)

    base_plant = plant
    if integral is not False and integral is not None:
        plant = with_integral_action(plant, None if integral is True else integral)
    n, m, N = plant.n, plant.m, plant.n_vertices
    user_keys = set(channels or {})
    spec = channels if output_weights is None else _output_weights(plant, channels, output_weights)
    spec, channel_note = _input_channel(plant, spec, input_weights, user_keys)
    chans = _channels(plant, spec)
    use_hinf = objective in ("mixed", "hinf") or hinf_cap is not None
    use_h2 = objective in ("mixed", "h2") or h2_cap is not None
    if objective == "mixed":
        use_hinf = use_hinf and (a > 0 or hinf_cap is not None)
        use_h2 = use_h2 and (b > 0 or h2_cap is not None)
    _check_well_posed(objective, use_hinf, use_h2, chans, reg, a, b, hinf_cap, h2_cap)
    bound_rows, bound_mu, Z0 = _input_bounds(plant, u_bound, v_bound, z0)
    for k, (Ak, Bk) in enumerate(zip(plant.A_vertices, plant.B_vertices)):
        if not _stabilizable(Ak, Bk):
            raise InfeasibleDesign(
                f"vertex {k} is not stabilizable (an unstable mode of A_{k} is uncontrollable "
                f"from B_{k}): no state feedback can stabilize it; revise the model or its box"
            )

    # ------------------------------------------------------------------ scaling
    units = _normalization(plant, chans, reg=reg)
    d, sc = units.d, units.sc
    Dinv = 1.0 / d
    s_w = units.s_w
    g_unit, q_unit = units.g_unit, units.q_unit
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

    sigma = cp.Parameter(pos=True, value=1.0, name="sigma")  # the level of E (input bounds)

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
        if bound_rows is not None and "bounds" in layers:
            # Over E_σ = {z̄ᵀ(σX)⁻¹z̄ ≤ 1} (invariant for every σ > 0, the stability LMIs being
            # homogeneous in X): [[μ², σ r Y], [σ (r Y)ᵀ, σ X]] ⪰ 0 and [[1, z̄0ᵀ], [z̄0, σ X]] ⪰ 0,
            # in the solve's units X = s_w² D X̃ D, Y = s_w² Ỹ D; a relative margin _BOUND_MARGIN.
            shrink = 1.0 - _BOUND_MARGIN
            for rj, mu in zip(bound_rows, bound_mu):
                row = cp.reshape(sigma * (rj @ Y), (1, n), order="F")
                cons.append(_sym(cp, cp.bmat([[np.array([[shrink * mu**2 / s_w**2]]), row], [row.T, sigma * X]])) >> 0)
            for z in Z0:
                col = (Dinv * z / s_w).reshape(n, 1)
                cons.append(_sym(cp, cp.bmat([[np.array([[shrink]]), col.T], [col, sigma * X]])) >> 0)
        if "caps" in layers:
            if hinf_cap is not None:
                cons.append(g <= (hinf_cap**2 / g_unit) * (1 - 1e-9))
            if h2_cap is not None:
                cons.append(cp.trace(Q) <= (h2_cap**2 / q_unit) * (1 - 1e-9))
        return cons, fam

    layers = _layers(use_hinf, use_h2, reg)
    cons, _ = build(layers)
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

    def solve_at(level: float) -> tuple[str, float]:
        sigma.value = level
        try:
            with warnings.catch_warnings():  # "may be inaccurate": the verification decides
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=solver, **_SOLVER_OPTIONS[solver])
            st = prob.status
        except cp.error.SolverError as exc:
            st = f"solver_error: {exc}"
        ok = st in ("optimal", "optimal_inaccurate") and X.value is not None
        return st, (float(prob.value) if ok else math.inf)

    if bound_rows is not None and len(Z0):
        status, sigma_used = _search_level(solve_at)
    else:
        status, _ = solve_at(1.0)
        sigma_used = 1.0
    solver_time = time.perf_counter() - t0

    if status not in ("optimal", "optimal_inaccurate") or X.value is None:
        raise InfeasibleDesign(_diagnose(cp, build, layers, solver, status, reg, hinf_cap, h2_cap, bound_rows is not None))

    # ------------------------------------------------------------------ unscale
    Xs = 0.5 * (X.value + X.value.T)
    Ys = Y.value
    Ks = np.linalg.solve(Xs.T, Ys.T).T  # Ỹ X̃⁻¹
    K = Ks * Dinv[None, :]
    Xo = s_w**2 * (d[:, None] * Xs * d[None, :])
    Yo = s_w**2 * (Ys * d[None, :])
    gamma_solver = math.sqrt(max(float(g.value), 0.0) * g_unit) if use_hinf else None
    Qo = q_unit * 0.5 * (Q.value + Q.value.T) if use_h2 else None
    nu_solver = math.sqrt(max(float(np.trace(Qo)), 0.0)) if use_h2 else None

    t1 = time.perf_counter()
    ver = _verify(plant, chans, reg, K, Xo, gamma_solver, Qo, nu_solver, use_hinf, use_h2,
                  hinf_cap, h2_cap, units=units)
    if bound_rows is not None:
        ver = _verify_bounds(ver, K, sigma_used * Xo, bound_rows, bound_mu, Z0, u_bound is not None, sigma_used)
    if channel_note is not None:
        ver = dataclasses.replace(ver, notes=[channel_note, *ver.notes])
    if ver.passed and getattr(plant, "box_models", None) is not None:
        box = _box_check(plant, spec, K, Xo, reg, use_hinf, use_h2, hinf_cap, h2_cap)
        ver = dataclasses.replace(ver, box_check=box, notes=[*ver.notes, box.sentence()])
    verify_time = time.perf_counter() - t1
    design = Design(
        K=K, gamma=ver.gamma, nu=ver.nu, X=Xo, Y=Yo, Q=Qo, objective=objective, region=reg, plant=plant,
        channels=chans, solver=solver, status=status, solver_time=solver_time, verification=ver,
        gamma_solver=gamma_solver, nu_solver=nu_solver, hinf_cap=hinf_cap, h2_cap=h2_cap,
        verify_time=verify_time,
    )
    if not ver.passed:
        msg = ("the design failed its own verification: " + "; ".join(ver.failures)
               + f" (solver {solver} status {status}). Relax the region or caps, increase margin, "
               "or try another solver.\n" + design.summary())
        if margin is None and all(_region_failure(f) for f in ver.failures):
            # The LMIs put poles on the region's edge (or leave the region LMI violated) up to
            # the solver's accuracy; a larger margin pulls them strictly inside. Once (the
            # margin is then given), and said.
            wider = 100.0 * eps
            again = synthesize(base_plant, objective=objective, a=a, b=b, hinf_cap=hinf_cap, h2_cap=h2_cap, region=region,
                               solver=solver, margin=wider, channels=channels, max_vertices=max_vertices,
                               allow_non_minimum_phase=allow_non_minimum_phase, input_weights=input_weights,
                               output_weights=output_weights, integral=integral, u_bound=u_bound,
                               v_bound=v_bound, z0=z0)
            again.verification.notes.append(
                f"with margin {eps:g} the design failed only on the region's boundary ({'; '.join(ver.failures)[:300]}); "
                f"solved again with margin {wider:g}: this design"
            )
            return again
        raise InfeasibleDesign(msg)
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


def _diagnose(cp, build, layers, solver, status, reg, hinf_cap, h2_cap, bounds: bool = False) -> str:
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
    if bounds:
        steps.append((base | ch | {"bounds"}, "the input bounds cannot hold over an ellipsoid that contains z0 with "
                                               "this region and these channels: loosen u_bound / v_bound, start closer "
                                               "(z0) or ask for slower poles"))
    if hinf_cap is not None or h2_cap is not None:
        caps = [c for c, v in (("hinf_cap", hinf_cap), ("h2_cap", h2_cap)) if v is not None]
        steps.append((base | ch | {"bounds"} | {"caps"}, f"the cap(s) {', '.join(caps)} are too tight: raise them"))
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


def _solver_margins(units: _Units, layers: set[str], reg, X, K, gamma, Q, nw: int, p1: int):
    """Margins of every LMI family at the solver's point (X, Y = K X, g = γ², Q), normalized units.

    Returns (margins, thresholds): family → tuple per vertex (one entry for "X"); a family
    fails where margin < −threshold, threshold = _MARGIN_TOL·max(1, ‖S‖₂).
    """
    Xs = units.X(X)
    Xs = 0.5 * (Xs + Xs.T)
    Ys = units.K(K) @ Xs
    gs = np.array([gamma**2 / units.g_unit if gamma is not None else 0.0])
    p2 = units.sc[0]["C2"].shape[0]
    Qs = (Q / units.q_unit)[None] if Q is not None else np.zeros((1, p2, p2))
    ev = np.linalg.eigvalsh(Xs)
    margins: dict[str, list[float]] = {"X": [float(ev[0])]}
    thresh: dict[str, list[float]] = {"X": [_MARGIN_TOL * max(1.0, float(np.abs(ev).max()))]}
    for family, _k, S, sign in _np_blocks(units.sc, layers, reg, Xs[None], Ys[None], gs, Qs, nw, p1):
        S = 0.5 * (S[0] + S[0].T)
        ev = np.linalg.eigvalsh(S)
        margins.setdefault(family, []).append(float(-ev[-1]) if sign < 0 else float(ev[0]))
        thresh.setdefault(family, []).append(_MARGIN_TOL * max(1.0, float(np.abs(ev).max())))
    return ({k: tuple(v) for k, v in margins.items()}, {k: tuple(v) for k, v in thresh.items()})


def _tau(S_abs: np.ndarray, n: int, m: int) -> float:
    """Rounding tolerance of "S ≺ 0" by eigenvalues (see :class:`Certificate`)."""
    return _ROUNDING_FACTOR * (2 * n + m + 2 + S_abs.shape[0]) * np.finfo(float).eps * float(np.linalg.norm(S_abs))


def _certify_at(units: _Units, Xo, K, reg, layers: set[str], use_hinf: bool, use_h2: bool, x_scale: float):
    """One attempt of the certificate with X = x_scale·Xo (see :class:`Certificate`).

    Returns (gamma, nu, slack, margins, tolerances, failures), γ and ν in original units.
    """
    n = Xo.shape[0]
    m = K.shape[0]
    X = units.X(x_scale * Xo)
    X = 0.5 * (X + X.T)
    Xa = np.abs(X)
    Kt = units.K(K)
    Ka = np.abs(Kt)
    Y = Kt @ X
    Ya = Ka @ Xa
    margins: dict[str, list[float]] = {}
    tols: dict[str, list[float]] = {}
    failures: list[str] = []
    failed: set[str] = set()

    def record(family, k, lam, tau, what):
        margins.setdefault(family, []).append(float(lam))
        tols.setdefault(family, []).append(float(tau))
        if not lam >= tau:
            failed.add(family)
            at = "" if k is None else f" at vertex {k}"
            failures.append(
                f"certificate: {what}{at} does not hold with the returned (X, K): margin "
                f"{lam:.3g} < rounding tolerance {tau:.3g}"
            )

    ev = np.linalg.eigvalsh(X)
    record("X", None, ev[0], _tau(Xa, n, m), "X ≻ 0")
    perf = use_hinf or use_h2
    P_chol: list[np.ndarray | None] = []
    for k, s in enumerate(units.sc):
        M = s["A"] @ X + s["B2"] @ Y
        Ma = np.abs(s["A"]) @ Xa + np.abs(s["B2"]) @ Ya
        He, Hea = M + M.T, Ma + Ma.T
        if perf:
            S = He + s["B1"] @ s["B1"].T
            Sa = Hea + np.abs(s["B1"]) @ np.abs(s["B1"]).T
            lam = -np.linalg.eigvalsh(S)[-1]
            record("lyap", k, lam, _tau(Sa, n, m), "the Lyapunov inequality (A+B2K)X + X(A+B2K)ᵀ + B1B1ᵀ ≺ 0")
        if "stab" in layers and not perf:
            record("stab", k, -np.linalg.eigvalsh(He)[-1], _tau(Hea, n, m), "the stability LMI (A+B2K)X + X(A+B2K)ᵀ ≺ 0")
        if reg is not None:
            Lr, Mr = reg.L, reg.M
            dr = Lr.shape[0]
            S = np.block([[Lr[i, j] * X + Mr[i, j] * M + Mr[j, i] * M.T for j in range(dr)] for i in range(dr)])
            Sa = np.block([[abs(Lr[i, j]) * Xa + abs(Mr[i, j]) * Ma + abs(Mr[j, i]) * Ma.T for j in range(dr)]
                           for i in range(dr)])
            record("region", k, -np.linalg.eigvalsh(0.5 * (S + S.T))[-1], _tau(Sa, n, m),
                   f"the region LMI of {reg!r}")
        if use_hinf:
            nw = s["B1"].shape[1]
            P = np.block([[-He, -s["B1"]], [-s["B1"].T, np.eye(nw)]])
            try:
                P_chol.append(np.linalg.cholesky(0.5 * (P + P.T)))
            except np.linalg.LinAlgError:
                P_chol.append(None)

    gamma = nu = slack = None
    lyap_ok = "lyap" not in failed
    if use_hinf and lyap_ok and all(L is not None for L in P_chol):
        # smallest g by the Schur complement of −g I: g* = max_k λ_max(W_k P_k⁻¹ W_kᵀ)
        blocks = []
        gstar = 0.0
        for k, s in enumerate(units.sc):
            E = s["C1"] @ X + s["D12"] @ Y
            Ea = np.abs(s["C1"]) @ Xa + np.abs(s["D12"]) @ Ya
            W = np.hstack([E, s["D11"]])
            Z = np.linalg.solve(P_chol[k], W.T)  # L⁻¹ Wᵀ
            gstar = max(gstar, float(np.linalg.eigvalsh(Z.T @ Z)[-1]))
            blocks.append((E, Ea))
        # the blocks at g = 0 (stacked over the vertices) and J = diag(0, 0, I): S(g) = S0 − g J
        S0, Sa0 = [], []
        for k, s in enumerate(units.sc):
            E, Ea = blocks[k]
            M = s["A"] @ X + s["B2"] @ Y
            Ma = np.abs(s["A"]) @ Xa + np.abs(s["B2"]) @ Ya
            nw, p1 = s["B1"].shape[1], E.shape[0]
            Z1 = np.zeros((p1, p1))
            S0.append(np.block([[M + M.T, s["B1"], E.T], [s["B1"].T, -np.eye(nw), s["D11"].T], [E, s["D11"], Z1]]))
            Sa0.append(np.block([[Ma + Ma.T, np.abs(s["B1"]), Ea.T], [np.abs(s["B1"]).T, np.eye(nw), np.abs(s["D11"]).T],
                                 [Ea, np.abs(s["D11"]), Z1]]))
        S0a, p1 = np.array(S0), blocks[0][0].shape[0]
        dim = S0a.shape[1]
        J = np.zeros(dim)
        J[dim - p1:] = 1.0
        sa0 = np.array([float(np.linalg.norm(x)) for x in Sa0])
        coef = _ROUNDING_FACTOR * (2 * n + m + 2 + dim) * np.finfo(float).eps

        def check(gt: float):
            lams = -np.linalg.eigvalsh(S0a - gt * np.diag(J))[:, -1]
            taus = coef * np.sqrt(sa0**2 + p1 * gt**2)  # ‖|S(g)|‖_F: |−g I| adds p1·g²
            return bool(np.all(lams >= taus)), [float(x) for x in lams], [float(x) for x in taus]

        found = None
        g_fail = gstar
        for t in _GAMMA_SLACKS:
            gt = gstar + t * max(gstar, 1.0)
            ok, lams, taus = check(gt)
            if ok:
                found = (t, gt, lams, taus)
                break
            g_fail = gt
        if found is not None:
            # the block decreases with g: bisect between the level that failed and the one that passed
            lo, (t, hi, lams_hi, taus_hi) = g_fail, found
            for _ in range(_GAMMA_BISECTIONS):
                mid = 0.5 * (lo + hi)
                ok, lm, tm = check(mid)
                if ok:
                    hi, lams_hi, taus_hi = mid, lm, tm
                else:
                    lo = mid
            found = ((hi - gstar) / max(gstar, 1.0), hi, lams_hi, taus_hi)
        if found is None:
            margins["hinf"], tols["hinf"] = tuple(lams), tuple(taus)
            failed.add("hinf")
            failures.append(
                f"certificate: the bounded-real (H∞) LMI does not hold at any level up to "
                f"g = g*·(1 + {_GAMMA_SLACKS[-1]:g}) (normalized g* = {gstar:.6g}); worst margin "
                f"{min(l - t for l, t in zip(lams, taus)):.3g} beyond its tolerance"
            )
        else:
            slack, gt, margins["hinf"], tols["hinf"] = found
            gamma = math.sqrt(gt * units.g_unit)
    elif use_hinf:
        failed.add("hinf")
        failures.append("certificate: the H∞ bound cannot be certified, because the Lyapunov part of "
                        "the bounded-real LMI (M + Mᵀ + B1B1ᵀ ≺ 0) fails")
    if use_h2 and lyap_ok:
        nu2 = 0.0
        for s in units.sc:
            Ccl = s["C2"] + s["D22"] @ Kt
            Ca = np.abs(s["C2"]) + np.abs(s["D22"]) @ Ka
            tr = float(np.trace(Ccl @ X @ Ccl.T))
            err = _ROUNDING_FACTOR * (2 * n + m + 2) * np.finfo(float).eps * float(np.trace(Ca @ Xa @ Ca.T))
            nu2 = max(nu2, tr + err)
        nu = math.sqrt(max(nu2, 0.0) * units.q_unit)
    elif use_h2:
        failed.add("h2")
        failures.append("certificate: the H2 bound cannot be certified, because the Lyapunov "
                        "inequality M + Mᵀ + B1B1ᵀ ≺ 0 fails")
    return (gamma, nu, slack, {k: tuple(v) for k, v in margins.items()},
            {k: tuple(v) for k, v in tols.items()}, failures, failed)


def _certify(plant, chans, K, X, reg, use_hinf, use_h2, hinf_cap, h2_cap) -> Certificate:
    """The :class:`Certificate` of (X, K), with the (1 + δ)·X repair."""
    units = _normalization(plant, chans, pow2=True)
    layers = _layers(use_hinf, use_h2, reg)
    first = None
    for x_scale in _X_REPAIRS:
        gamma, nu, slack, margins, tols, failures, failed = _certify_at(
            units, X, K, reg, layers, use_hinf, use_h2, x_scale
        )
        if gamma is not None and hinf_cap is not None and not gamma < hinf_cap:
            failed.add("cap")
            failures.append(f"certificate: the certified γ = {gamma:.9g} is not below hinf_cap = {hinf_cap:g}")
        if nu is not None and h2_cap is not None and not nu < h2_cap:
            failed.add("cap")
            failures.append(f"certificate: the certified ν = {nu:.9g} is not below h2_cap = {h2_cap:g}")
        cert = Certificate(x_scale * X, x_scale, gamma, nu, slack, margins, tols, failures)
        if cert.passed:
            return cert
        if first is None:
            first = (cert, failed)
        if not failed <= {"lyap", "hinf", "h2"}:  # X ≻ 0, region, stab: homogeneous in X
            break
    assert first is not None
    cert, failed = first
    if failed <= {"lyap", "hinf", "h2"} and len(_X_REPAIRS) > 1:
        cert.failures.append(
            "scaling X by 1 + δ, δ ∈ {" + ", ".join(f"{r - 1:.0e}" for r in _X_REPAIRS[1:])
            + "}, did not repair it"
        )
    return cert


#: The input bounds and z̄0 ∈ E are imposed with this relative margin, and verified without one.
_BOUND_MARGIN = 1e-6


def _region_failure(failure: str) -> bool:
    """Whether a verification failure is about the pole region only (its LMI at the solver's
    point or in the certificate, or poles outside it): what a larger margin repairs."""
    return ("has poles outside the region" in failure or "LMI family 'region'" in failure
            or failure.startswith("certificate: the region LMI"))


def _search_level(solve_at: Any) -> tuple[str, float]:
    """The level σ of the ellipsoid E_σ = {z̄ᵀ(σX)⁻¹z̄ ≤ 1} that minimizes the objective with the
    input bounds and z̄0 ∈ E_σ: a grid over 10^-6 … 10^6, then golden-section search in log σ
    between the neighbours of the best (each point one solve; the problem is DPP, so cvxpy
    canonicalizes it once). Leaves the solution of the best σ in the variables."""
    grid = [10.0**k for k in range(-6, 7)]
    vals = [solve_at(s)[1] for s in grid]
    best = int(np.argmin(vals))
    if not math.isfinite(vals[best]):
        return solve_at(1.0)[0], 1.0
    lo, hi = math.log10(grid[max(best - 1, 0)]), math.log10(grid[min(best + 1, len(grid) - 1)])
    phi = (math.sqrt(5) - 1) / 2
    a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
    fa, fb = solve_at(10**a)[1], solve_at(10**b)[1]
    for _ in range(12):
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = hi - phi * (hi - lo)
            fa = solve_at(10**a)[1]
        else:
            lo, a, fa = a, b, fb
            b = lo + phi * (hi - lo)
            fb = solve_at(10**b)[1]
    cands = [(vals[best], grid[best]), (fa, 10**a), (fb, 10**b)]
    _, level = min(cands, key=lambda c: c[0])
    status, _ = solve_at(level)
    return status, level


def _input_bounds(plant: UncertainLinearModel, u_bound: Any, v_bound: Any, z0: Any
                  ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
    """The rows r_j and bounds μ_j of |r_j K z̄| ≤ μ_j, and the z̄0 that E must contain."""
    n, m = plant.n, plant.m
    if u_bound is not None and v_bound is not None:
        raise InvalidInput("give u_bound (physical inputs) or v_bound (the outer input v), not both")
    rows = mu = None
    if u_bound is not None:
        lin, op = getattr(plant, "lin", None), getattr(plant, "op", None)
        if lin is None or op is None:
            raise InvalidInput("u_bound needs a characterized plant (robustiol.characterize), which knows β_o(x_s); "
                               "use v_bound on the outer input instead")
        names = [s.name for s in lin.model.inputs]
        if isinstance(u_bound, Mapping):
            mu = np.full(m, np.inf)
            for key, val in u_bound.items():
                name = getattr(key, "name", str(key))
                if name not in names:
                    raise InvalidInput(f"u_bound: {key!r} is not one of {names}")
                mu[names.index(name)] = checks.number(val, f"u_bound[{name!r}]", positive=True, finite=False)
        else:
            mu = np.broadcast_to(np.asarray(u_bound, dtype=float), (m,)).copy()
        rows = np.linalg.inv(np.asarray(lin.beta_at(op.x), dtype=float))
    elif v_bound is not None:
        mu = np.broadcast_to(np.asarray(v_bound, dtype=float), (m,)).copy()
        rows = np.eye(m)
    if mu is not None:
        if np.any(np.isnan(mu)) or np.any(mu <= 0):
            raise InvalidInput(f"the input bounds must be > 0 (inf for none), got {mu.tolist()}")
        keep = np.isfinite(mu)
        rows, mu = rows[keep], mu[keep]
    Z0 = np.zeros((0, n))
    if z0 is not None:
        Z0 = np.atleast_2d(np.asarray(z0, dtype=float))
        base_n = getattr(getattr(plant, "base", None), "n", n)
        if Z0.shape[1] == base_n and base_n < n:  # an offset-free design: ξ0 = 0
            Z0 = np.hstack([Z0, np.zeros((Z0.shape[0], n - base_n))])
        if Z0.ndim != 2 or Z0.shape[1] != n or not np.all(np.isfinite(Z0)):
            raise InvalidInput(f"z0 must be (k, {n}) finite initial deviations z̄0, got shape {np.shape(z0)}")
    if rows is None and Z0.shape[0]:
        raise InvalidInput("z0 is used with u_bound or v_bound (it sizes the ellipsoid they hold over)")
    return rows, mu, Z0


def _verify_bounds(ver: Verification, K: np.ndarray, X: np.ndarray, rows: np.ndarray, mu: np.ndarray, Z0: np.ndarray,
                   physical: bool, level: float = 1.0) -> Verification:
    """max over E = {z̄ᵀX⁻¹z̄ ≤ 1} (X = σ × the design's X) of |r_j K z̄| = √(r_j K X Kᵀ r_jᵀ)
    against μ_j, and z̄0 ∈ E."""
    what = "|u_j − u_s,j|" if physical else "|v_j|"
    peaks = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", rows @ K, X, rows @ K), 0.0))
    failures = list(ver.failures)
    notes = list(ver.notes)
    tol = 1e-12  # rounding of the formulas; the solve kept a margin of _BOUND_MARGIN
    for j, (pk, m_) in enumerate(zip(peaks, mu)):
        if pk > m_ * (1 + tol):
            failures.append(f"input bound: max over the ellipsoid of {what} is {pk:.6g} > {m_:g} (row {j})")
    levels = np.array([float(z @ np.linalg.solve(X, z)) for z in Z0])
    if levels.size and np.max(levels) > 1 + tol:
        failures.append(f"input bound: a z̄0 lies outside the ellipsoid (z̄0ᵀX⁻¹z̄0 = {np.max(levels):.6g} > 1)")
    notes.append(
        f"input bound: max over the invariant ellipsoid z̄ᵀX⁻¹z̄ ≤ {level:.4g} of {what} = "
        + ", ".join(f"{pk:.4g} (≤ {m_:g})" for pk, m_ in zip(peaks, mu))
        + (f"; the {len(Z0)} z̄0 inside it (largest level {np.max(levels):.4g})" if levels.size else "")
        + " — for the linear model at every vertex, without the disturbance"
    )
    return dataclasses.replace(ver, failures=failures, notes=notes, input_peaks=peaks)


def _box_check(plant, channels, K, X, reg, use_hinf, use_h2, hinf_cap, h2_cap) -> BoxCheck:
    """The design's certificate at the plant's box models (see :class:`BoxCheck`)."""
    t0 = time.perf_counter()
    bm = plant.box_models
    check_plant = UncertainLinearModel.from_vertices(list(bm.A), list(bm.B), W_d=plant.W_d)
    try:
        chans = _channels(check_plant, channels)
    except InvalidInput as exc:  # channels given per grid model do not extend to other models
        return BoxCheck(bm.kind, bm.description, bm.n_models, False, None, None,
                        [f"not checked: the channels are given per grid model ({exc})"], time.perf_counter() - t0)
    cert = _certify(check_plant, chans, K, X, reg, use_hinf, use_h2, hinf_cap, h2_cap)
    return BoxCheck(bm.kind, bm.description, bm.n_models, cert.passed, cert.gamma, cert.nu, cert.failures[:5],
                    time.perf_counter() - t0)


def _verify(plant, chans, reg, K, X, gamma_solver, Q, nu_solver, use_hinf, use_h2, hinf_cap, h2_cap,
            *, units: _Units | None = None, hinf_max_iter: int | None = None) -> Verification:
    """Margins at the solver's point, the certificate, poles and true norms (see Verification)."""
    rtol = _VERIFY_RTOL
    max_iter = _HINF_MAX_ITER if hinf_max_iter is None else hinf_max_iter
    failures: list[str] = []
    units = units or _normalization(plant, chans)
    layers = _layers(use_hinf, use_h2, reg)
    nw = chans[0]["B1"].shape[1]
    p1 = chans[0]["C1"].shape[0]

    # (1) the solver's point
    by_vertex, thresholds = _solver_margins(units, layers, reg, X, K, gamma_solver, Q, nw, p1)
    names = {"X": "X ≻ 0", "hinf": "bounded-real (H∞)", "h2": "H2 ([[Q, F], [Fᵀ, X]] ≻ 0)",
             "lyap": "Lyapunov (M + Mᵀ + B1B1ᵀ ≺ 0)", "region": "pole-region", "stab": "stability"}
    for family, vals in by_vertex.items():
        for k, (mg, th) in enumerate(zip(vals, thresholds[family])):
            if not mg >= -th:
                at = "" if family == "X" else f" at vertex {k}"
                failures.append(
                    f"LMI family '{family}' ({names.get(family, family)}){at} is violated at the "
                    f"solver's point by {-mg:.3g} (margin {mg:.3g} < −{th:.3g} = −{_MARGIN_TOL:g}·max(1, ‖S‖₂), "
                    "normalized units)"
                )
    margins = {k: min(v) for k, v in by_vertex.items()}

    # (2) the certificate of (X, K)
    cert = _certify(plant, chans, K, X, reg, use_hinf, use_h2, hinf_cap, h2_cap)
    failures.extend(cert.failures)
    gamma, nu = cert.gamma, cert.nu

    # (3) poles and (4) true norms at every vertex
    checks: list[VertexCheck] = []
    notes: list[str] = []
    for k, (Ak, Bk) in enumerate(zip(plant.A_vertices, plant.B_vertices)):
        c = chans[k]
        Acl = Ak + Bk @ K
        poles = np.linalg.eigvals(Acl)
        stable = bool(np.all(poles.real < 0))
        inside = np.asarray(reg.contains(poles), dtype=bool) if reg is not None else poles.real < 0
        if reg is not None and not inside.all():
            inside, accepted = _within_pole_tol(reg, poles, inside)
            notes.extend(f"vertex {k}: pole {complex(s_):.10g} on the region's boundary, within {POLE_TOL:g} of its "
                         f"scale (outside by {d:.3g}): accepted" for s_, d in accepted)
        hi = conv = None
        if use_hinf:
            res = hinf_norm(Acl, c["B1"], c["C1"] + c["D12"] @ K, c["D11"], max_iter=max_iter, full_output=True)
            hi, conv = res.value, res.converged
        h2 = h2_norm(Acl, c["B1"], c["C2"] + c["D22"] @ K) if use_h2 else None
        checks.append(VertexCheck(k, poles, inside, stable, hi, h2, conv))
        if not stable:
            failures.append(f"vertex {k} closed loop is unstable (poles {np.round(poles, 6).tolist()})")
        elif not inside.all():
            failures.append(f"vertex {k} has poles outside the region {reg!r}: {poles[~inside].tolist()}")
        gref, gwhat = (gamma, "certified") if gamma is not None else (gamma_solver, "solver's, not certified")
        nref, nwhat = (nu, "certified") if nu is not None else (nu_solver, "solver's, not certified")
        if use_hinf and not conv:
            failures.append(
                f"H∞ norm at vertex {k} did not converge in {max_iter} level sets (it is at least "
                f"{res.lower:.9g}): it is not checked against γ"
            )
            if gref is not None and not res.lower <= gref * (1 + rtol):
                failures.append(f"vertex {k}: the H∞ norm ≥ {res.lower:.9g} exceeds the bound γ = {gref:.9g} ({gwhat})")
        elif hi is not None and gref is not None and not hi <= gref * (1 + rtol):
            failures.append(f"vertex {k}: true H∞ norm {hi:.9g} exceeds the bound γ = {gref:.9g} ({gwhat})")
        if h2 is not None and nref is not None and not h2 <= nref * (1 + rtol):
            failures.append(f"vertex {k}: true H2 norm {h2:.9g} exceeds the bound ν = {nref:.9g} ({nwhat})")
    hw = max(c.hinf for c in checks) if use_hinf else None
    h2w = max(c.h2 for c in checks) if use_h2 else None
    return Verification(checks, margins, hw, h2w, gamma, nu, rtol, failures,
                        gamma_solver=gamma_solver, nu_solver=nu_solver, lmi_margins_by_vertex=by_vertex,
                        margin_tol=_MARGIN_TOL, certificate=cert, notes=notes)


#: A pole outside a region by at most this times max(1, ‖L‖₂ + 2|s|‖M‖₂) of the region's LMI
#: {s : L + sM + s̄Mᵀ ≺ 0} counts as on its boundary (the LMIs hold to the solver's accuracy).
POLE_TOL = 1e-7


def _within_pole_tol(reg: Region, poles: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, list[tuple[complex, float]]]:
    """``inside`` with the poles that miss the region by less than :data:`POLE_TOL` of its scale
    counted in, and those poles with how far outside they are (λ_max of the region's LMI)."""
    L, M = np.asarray(reg.L, dtype=float), np.asarray(reg.M, dtype=float)
    out = inside.copy()
    accepted = []
    for i in np.flatnonzero(~inside):
        s_ = complex(poles[i])
        F = L + s_ * M + np.conj(s_) * M.T
        lam = float(np.max(np.linalg.eigvalsh(0.5 * (F + F.conj().T))))
        scale = max(1.0, float(np.linalg.norm(L, 2)) + 2 * abs(s_) * float(np.linalg.norm(M, 2)))
        if lam <= POLE_TOL * scale:
            out[i] = True
            accepted.append((s_, lam))
    return out, accepted


def verify(design: Design, *, hinf_max_iter: int | None = None) -> Verification:
    """Verify a design again, or a design whose K, X (or the solver's γ, Q) were changed.

    Runs the checks of :func:`synthesize` on ``design``'s plant, channels, region, objective
    and caps: the LMI margins at (X, Y = K X, g = ``gamma_solver``², Q), the
    :class:`Certificate` of (X, K), the poles and the true norms at every vertex. Use it to
    check a hand-edited design, e.g. ``verify(dataclasses.replace(d, K=0.5 * d.K))``.

    Parameters
    ----------
    design : Design
    hinf_max_iter : int, optional
        Level sets allowed to :func:`robustiol.analysis.hinf_norm` (default 100).

    Returns
    -------
    Verification
        Its ``gamma`` and ``nu`` are the values that (X, K) certifies (None where it does not).
    """
    if not isinstance(design, Design):
        raise InvalidInput(f"verify takes a Design, got {type(design).__name__}")
    use_hinf = design.gamma_solver is not None
    use_h2 = design.nu_solver is not None
    return _verify(design.plant, design.channels, design.region, np.asarray(design.K, dtype=float),
                   np.asarray(design.X, dtype=float), design.gamma_solver, design.Q, design.nu_solver,
                   use_hinf, use_h2, design.hinf_cap, design.h2_cap, hinf_max_iter=hinf_max_iter)
