"""Nominal input/output linearization of a :class:`~robustiol.model.Model` (paper §2).

At θ = θ_o (f_o, g_o of Lemma 1) this module computes

* the relative degrees r_i (Definition 1, eq. 2): the first k with L_g L_f^k h_i ≢ 0;
* the characteristic matrix β(x) = L_g L_f^{r−1} h (Definition 2, eq. 3) and
  α(x) = L_f^{r} h (eq. 8);
* the normal-form coordinates z^{(i)} = (h_i, L_f h_i, …, L_f^{r_i−1} h_i) (eq. 4) and
  complementary coordinates η (eq. 5), chosen so that (z, η) = T(x) has a nonsingular
  Jacobian at the operating point;
* the zero dynamics (eq. 6 under u = β⁻¹(−α), which holds z at its set-point) and their
  Jacobian's eigenvalues (minimum phase or not);
* the nominal inner loop u(x, v) = β_o(x)⁻¹(−α_o(x) + v) (eq. 21).

Deciding that a Lie derivative vanishes identically is the delicate step: sympy may leave an
identically zero expression unsimplified, and a nonzero one may underflow at some points. Each
candidate is evaluated at many random points of a state box, relative to the magnitude of the
terms that cancel in it, recursively through products and powers (so a cancellation to
roundoff reads as zero and a small but genuine value does not); only
expressions that look zero there are simplified, and a disagreement between the two is settled
by 30-digit evaluation. Lie derivatives are cached, never simplified in the chain, and every
numerical evaluator is built with ``cse``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import sympy as sp

from . import checks
from ._symbolic import lie_derivative, magnitude
from .errors import InvalidInput, InvalidModel, RelativeDegreeError, SingularDecouplingMatrix
from .operating_point import OperatingPoint

if TYPE_CHECKING:  # pragma: no cover
    from .model import Model

__all__ = ["IOLinearization", "MinimumPhase", "io_linearize", "lie_derivative", "classify_eigenvalues", "CRITICAL_REL",
           "require_minimum_phase"]

_ZERO_REL = 1e-9  # |value| ≤ _ZERO_REL · Σ|terms| counts as zero (roundoff of a cancellation)
_SIMPLIFY_OPS = 400  # larger expressions are not handed to sympy.simplify
_EXPAND_OPS = 4000  # nor, beyond this, to sympy.expand (it can run for minutes on rational ones)


#: Eigenvalues with |Re λ| ≤ CRITICAL_REL · max(1, ‖Q‖) count as on the imaginary axis: the
#: linearization does not decide stability there (the Jacobian is exact to roundoff with the
#: complex step, to ≈ 1e-7 relative with central differences).
CRITICAL_REL = 1e-6


@dataclass(frozen=True)
class MinimumPhase:
    """Verdict of :meth:`IOLinearization.is_minimum_phase`; truthy when minimum phase.

    Attributes
    ----------
    minimum_phase : bool or None
        True: every eigenvalue of the zero dynamics' Jacobian has a negative real part; False:
        one has a positive real part; None (undecided): none is positive but one lies on the
        imaginary axis (the critical case, which the linearization cannot decide).
    eigenvalues : (n − Σr_i,) complex ndarray
    """

    minimum_phase: bool | None
    eigenvalues: np.ndarray

    def __bool__(self) -> bool:
        return bool(self.minimum_phase)

    @property
    def verdict(self) -> str:
        """``"minimum phase"``, ``"non-minimum phase"`` or ``"undecided (critical)"``."""
        return {True: "minimum phase", False: "non-minimum phase"}.get(self.minimum_phase, "undecided (critical)")  # type: ignore[arg-type]

    def __repr__(self) -> str:
        ev = ", ".join(f"{complex(e):.4g}" for e in self.eigenvalues)
        return f"MinimumPhase({self.minimum_phase}, eigenvalues=[{ev}])"


def classify_eigenvalues(ev: np.ndarray, scale: float = 1.0) -> bool | None:
    """True (all in the open left half-plane), False (one in the open right half-plane) or None
    (none to the right, one on the imaginary axis within ``CRITICAL_REL·max(1, scale)``)."""
    ev = np.asarray(ev, dtype=complex)
    if ev.size == 0:
        return True
    tol = CRITICAL_REL * max(1.0, float(scale))
    if np.any(ev.real > tol):
        return False
    if np.any(ev.real >= -tol):
        return None
    return True


class _ZeroTest:
    """Decides whether expressions in x vanish identically (see the module docstring)."""

    def __init__(self, states: Sequence[sp.Symbol], consts: dict[sp.Symbol, float], box: np.ndarray, points: int, seed: int):
        self.states = list(states)
        self.consts = {s: sp.Float(v) for s, v in consts.items()}
        rng = np.random.default_rng(seed)
        lo, hi = box[:, 0], box[:, 1]
        self.points = lo + (hi - lo) * rng.uniform(size=(points, len(self.states)))

    def _eval(self, e: sp.Expr) -> tuple[np.ndarray, np.ndarray]:
        """e and its magnitude (see :func:`robustiol._symbolic.magnitude`) at every sample point (one cse'd
        function)."""
        fn = sp.lambdify([self.states], [e, magnitude(e)], "numpy", cse=True)
        N = self.points.shape[0]
        with np.errstate(all="ignore"):
            out = [np.broadcast_to(np.asarray(v, dtype=float), (N,)) for v in fn(self.points.T)]
        return out[0], np.abs(out[1])

    def is_zero(self, e: sp.Expr) -> bool:
        if e == 0:
            return True
        e = e.subs(self.consts)
        if e == 0:
            return True
        if not e.free_symbols:
            return abs(complex(e.evalf())) == 0
        val, scale = self._eval(e)
        ok = np.isfinite(val) & np.isfinite(scale)
        nonzero = ok & (np.abs(val) > _ZERO_REL * scale) & (scale > 0)
        if nonzero.sum() >= 2 or (nonzero.any() and ok.sum() < 4):
            return False  # genuinely nonzero at sampled points: no simplify needed
        # Numerically zero (or too few usable points): ask sympy, then settle disagreements
        # in high precision where underflow cannot hide a value.
        ops = sp.count_ops(e)
        if ops <= _SIMPLIFY_OPS:
            if sp.simplify(e) == 0:
                return True
        elif ops <= _EXPAND_OPS and sp.expand(e) == 0:
            return True
        # Larger ones are judged by the 30-digit evaluations below alone.
        for pt in self.points[:6]:
            subs = dict(zip(self.states, (sp.Float(c, 30) for c in pt)))
            v = sp.Abs(e.evalf(30, subs=subs))
            scale = sp.Abs(magnitude(e).evalf(30, subs=subs))
            if not (v.is_number and scale.is_number) or v.has(sp.nan, sp.zoo, sp.oo):
                continue
            if (v - sp.Float("1e-20", 30) * scale).is_positive:  # mpmath: no underflow
                return False
        return True


class IOLinearization:
    """The nominal I/O linearization of a model (paper §2, eqs. 2–8 and 21).

    Build it with :func:`io_linearize` (or :meth:`robustiol.Model.io_linearize`).

    Attributes
    ----------
    model : Model
    relative_degrees : tuple of int
        r_1 … r_m (Definition 1).
    r : int
        Σ r_i.
    beta : (m, m) sympy Matrix
        β_o(x) (eq. 3), nominal, in states and constants.
    alpha : (m, 1) sympy Matrix
        α_o(x) (eq. 8), nominal.
    z : tuple of m sympy Matrices
        z^{(i)} = (h_i, L_f h_i, …, L_f^{r_i−1} h_i) (eq. 4), grouped by output.
    z_flat : (r, 1) sympy Matrix
        z^{(1)}, …, z^{(m)} stacked.
    eta : (n − r, 1) sympy Matrix
        Complementary coordinates (eq. 5).
    zero_dynamics : (n − r, 1) sympy Matrix
        η̇ = ∂η/∂x (f_o + g_o u*) with u* = β_o⁻¹(−α_o): the dynamics left when the inner loop
        holds z at a steady value (eq. 6), as functions of x on the manifold z(x) = z_s.
    F, B : ndarrays (r, r), (r, m)
        The chains of integrators ż = F z + B v (Brunovsky form) that the inner loop leaves.
    op : OperatingPoint or None
        The point the checks were made at.
    """

    def __init__(
        self,
        model: "Model",
        relative_degrees: tuple[int, ...],
        lie: list[list[sp.Expr]],
        beta: sp.Matrix,
        eta: sp.Matrix,
        op: "OperatingPoint | None",
    ):
        self.model = model
        self.relative_degrees = relative_degrees
        self.r = int(sum(relative_degrees))
        self.z = tuple(sp.ImmutableMatrix(lie[i][: relative_degrees[i]]) for i in range(model.m))
        self.z_flat = sp.ImmutableMatrix([e for zi in self.z for e in zi])
        self.alpha = sp.ImmutableMatrix([lie[i][relative_degrees[i]] for i in range(model.m)])
        self.beta = sp.ImmutableMatrix(beta)
        self.eta = sp.ImmutableMatrix(eta) if eta.shape[0] else sp.ImmutableMatrix(sp.zeros(0, 1))
        self.op = op
        r, m = self.r, model.m
        self.F = np.zeros((r, r))
        self.B = np.zeros((r, m))
        k = 0
        for i, ri in enumerate(relative_degrees):
            for j in range(ri - 1):
                self.F[k + j, k + j + 1] = 1.0
            self.B[k + ri - 1, i] = 1.0
            k += ri
        self._num: dict[str, Any] = {}  # lazily built numeric evaluators (not pickled)
        self._zd: sp.ImmutableMatrix | None = None

    # --- plain data (the numeric evaluators are rebuilt on demand) -----------------------

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_num"] = {}
        return d

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __repr__(self) -> str:
        name = f" of {self.model.name!r}" if self.model.name else ""
        return (
            f"IOLinearization{name}(relative_degrees={self.relative_degrees}, n={self.model.n}, "
            f"m={self.model.m}, eta={list(self.eta)})"
        )

    # --- numeric evaluators --------------------------------------------------------------

    def _fn(self, key: str, expr: sp.MatrixBase) -> Callable[[np.ndarray], np.ndarray]:
        if key not in self._num:
            consts = list(self.model.constants)
            raw = sp.lambdify([list(self.model.states), consts], expr, "numpy", cse=True)
            values = [self.model.constants[c] for c in consts]
            shape = expr.shape

            def fn(x: Any, _raw: Any = raw, _v: Any = values, _s: Any = shape) -> np.ndarray:
                xv = np.asarray(x, dtype=float).reshape(-1)
                if xv.shape != (self.model.n,):
                    raise InvalidModel(f"x must have {self.model.n} entries, got {xv.size}")
                return np.asarray(_raw(xv, _v), dtype=float).reshape(_s)

            self._num[key] = fn
        return self._num[key]

    def beta_at(self, x: Any) -> np.ndarray:
        """β_o(x) as an (m, m) array."""
        return self._fn("beta", self.beta)(x)

    def alpha_at(self, x: Any) -> np.ndarray:
        """α_o(x) as an (m,) array."""
        return self._fn("alpha", self.alpha)(x).reshape(-1)

    def z_at(self, x: Any) -> np.ndarray:
        """z(x) (eq. 4) as an (r,) array."""
        return self._fn("z", self.z_flat)(x).reshape(-1)

    def eta_at(self, x: Any) -> np.ndarray:
        """η(x) (eq. 5) as an (n − r,) array."""
        return self._fn("eta", self.eta)(x).reshape(-1)

    def u_at(self, x: Any, v: Any) -> np.ndarray:
        """The nominal inner loop (eq. 21), u = β_o(x)⁻¹(−α_o(x) + v), as an (m,) array."""
        vv = np.asarray(v, dtype=float).reshape(-1)
        return np.linalg.solve(self.beta_at(x), vv - self.alpha_at(x))

    def solve_beta(self, rhs: sp.Matrix) -> sp.Matrix:
        """β_o⁻¹ rhs symbolically: adjugate over determinant for m ≤ 3 (no pivot that
        vanishes somewhere, as LU's can), fraction-free LU beyond."""
        B = sp.Matrix(self.beta)
        if B.shape[0] <= 3:
            det = B.det(method="berkowitz")
            return (B.adjugate(method="berkowitz") * rhs) / det
        return B.LUsolve(rhs)

    def inner_loop(self, v: Sequence[sp.Symbol] | None = None) -> sp.Matrix:
        """The nominal inner loop (eq. 21) symbolically: u(x, v) = β_o(x)⁻¹(−α_o(x) + v).

        ``v`` defaults to Symbols ``v1 … vm``.
        """
        m = self.model.m
        vs = sp.Matrix(v if v is not None else sp.symbols(f"v1:{m + 1}"))
        return self.solve_beta(vs - sp.Matrix(self.alpha))

    # --- zero dynamics -------------------------------------------------------------------

    @property
    def zero_dynamics(self) -> sp.ImmutableMatrix:
        """η̇ under u* = β_o⁻¹(−α_o) (eq. 6 with z held at its set-point), in x."""
        if self._zd is None:
            if not self.eta.shape[0]:
                self._zd = sp.ImmutableMatrix(sp.zeros(0, 1))
            else:
                ustar = self.solve_beta(-sp.Matrix(self.alpha))
                fo, go = self.model.f_nominal, self.model.g_nominal
                field = sp.Matrix(fo) + sp.Matrix(go) * ustar
                self._zd = sp.ImmutableMatrix([lie_derivative(e, field, self.model.states) for e in self.eta])
        return self._zd

    def _jacobian(self, key: str, exprs: list[sp.Expr], value: Callable[[np.ndarray, Callable], np.ndarray], x: Any) -> np.ndarray:
        """∂value/∂x at x, where value(x, ev) combines the lambdified ``exprs`` (ev(x) → their
        values). Complex step (exact to roundoff, no symbolic differentiation of the large
        α and z) when every function involved is analytic, central differences otherwise."""
        if key not in self._num:
            consts = list(self.model.constants)
            raw = sp.lambdify([list(self.model.states), consts], exprs, "numpy", cse=True)
            cvals = [self.model.constants[c] for c in consts]
            analytic = not any(
                e.has(sp.Abs, sp.sign, sp.Piecewise, sp.Min, sp.Max, sp.floor, sp.ceiling, sp.Heaviside, sp.re, sp.im)
                for e in exprs
            )

            def ev(xv: np.ndarray, _raw: Any = raw, _c: Any = cvals) -> np.ndarray:
                return np.array([complex(v) if np.iscomplexobj(xv) else float(v) for v in _raw(xv, _c)])

            self._num[key] = (ev, analytic)
        ev, analytic = self._num[key]
        xv = np.asarray(x, dtype=float).reshape(-1)
        n = xv.size
        cols = []
        with np.errstate(all="ignore"):
            for k in range(n):
                if analytic:
                    h = 1e-30 * max(1.0, abs(xv[k]))
                    xc = xv.astype(complex)
                    xc[k] += 1j * h
                    cols.append(np.imag(value(xc, ev)) / h)
                else:
                    h = 1e-6 * max(1.0, abs(xv[k]))
                    xp, xm = xv.copy(), xv.copy()
                    xp[k] += h
                    xm[k] -= h
                    cols.append((np.real(value(xp, ev)) - np.real(value(xm, ev))) / (2 * h))
        return np.stack(cols, axis=1)

    def closed_loop_jacobian(self, x: Any) -> np.ndarray:
        """Jacobian at x of ẋ = f_o + g_o u*(x), u* = β_o⁻¹(−α_o) (the loop that holds z), (n, n)."""
        M = self.model
        n, m = M.n, M.m
        exprs = list(M.f_nominal) + list(M.g_nominal) + list(self.alpha) + list(self.beta)

        def field(xv: np.ndarray, ev: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
            w = ev(xv)
            f = w[:n]
            G = w[n : n + n * m].reshape(n, m)
            a = w[n + n * m : n + n * m + m]
            B = w[n + n * m + m :].reshape(m, m)
            return f + G @ np.linalg.solve(B, -a)

        return self._jacobian("jac_field", exprs, field, x)

    def transform_jacobian(self, x: Any) -> np.ndarray:
        """dT/dx at x for the diffeomorphism (z, η) = T(x) (eqs. 4–5), (n, n)."""
        exprs = list(self.z_flat) + list(self.eta)
        return self._jacobian("jac_T", exprs, lambda xv, ev: ev(xv), x)

    def zero_dynamics_in_eta(self, op: "OperatingPoint | None" = None, *, shifted: bool = True) -> tuple[sp.Matrix, sp.Matrix]:
        """The zero dynamics as η̇ = q*(η) on the manifold z(x) = z_s (eq. 6; the paper's eq. 64).

        The states are eliminated by solving z(x) = z_s, η(x) = η_s + η̄ (or = η̄ with
        ``shifted=False``) for x; this is done when those equations are linear in the states
        (as when z and η are states themselves, the common case).

        Returns
        -------
        eta_bar : (n − r, 1) Matrix of Symbols ``eta1 …``
            The (shifted) complementary coordinates.
        rhs : (n − r, 1) Matrix
            η̄̇ as a function of η̄ and the constants.

        Raises
        ------
        InvalidModel
            When the equations are not linear in the states (use :attr:`zero_dynamics`, in x,
            and :meth:`zero_dynamics_jacobian` instead).
        """
        op = self._need_op(op)
        nr = self.model.n - self.r
        eb = sp.Matrix(sp.symbols(f"eta1:{nr + 1}")) if nr else sp.zeros(0, 1)
        if nr == 0:
            return eb, sp.zeros(0, 1)
        x_s = np.asarray(op.x, dtype=float)
        z_s = [sp.Float(v) for v in self.z_at(x_s)]
        e_s = [sp.Float(v) if shifted else 0 for v in self.eta_at(x_s)]
        eqs = [zi - zs for zi, zs in zip(self.z_flat, z_s)] + [ei - es - b for ei, es, b in zip(self.eta, e_s, eb)]
        states = list(self.model.states)
        try:
            A, rhs = sp.linear_eq_to_matrix(eqs, states)
        except (sp.polys.polyerrors.PolynomialError, ValueError, TypeError):
            raise InvalidModel(
                "z(x) = z_s, η(x) = η̄ is not linear in the states, so the zero dynamics are not expressed "
                "in η here; use zero_dynamics (in x) and zero_dynamics_jacobian(op)"
            ) from None
        if A.free_symbols & set(states):
            raise InvalidModel("z(x) = z_s, η(x) = η̄ is not linear in the states; use zero_dynamics (in x)")
        sol = A.LUsolve(rhs)
        sub = dict(zip(states, sol))
        return eb, sp.Matrix(self.zero_dynamics).subs(sub)

    def zero_dynamics_jacobian(self, op: "OperatingPoint | None" = None) -> np.ndarray:
        """∂η̇/∂η of the zero dynamics at the operating point, (n − r, n − r).

        At a steady state the loop that holds z has, in the coordinates (z, η), the block
        triangular Jacobian [[F, 0], [·, Q]]; Q is returned.
        """
        op = self._need_op(op)
        nr = self.model.n - self.r
        if nr == 0:
            return np.zeros((0, 0))
        Tx = self.transform_jacobian(op.x)
        A = self.closed_loop_jacobian(op.x)
        At = Tx @ A @ np.linalg.inv(Tx)
        return At[self.r :, self.r :]

    def is_minimum_phase(self, op: "OperatingPoint | None" = None) -> MinimumPhase:
        """Whether the zero dynamics are asymptotically stable at ``op`` and the nominal θ_o
        (eigenvalues of their Jacobian in the open left half-plane), with the eigenvalues; an
        eigenvalue on the imaginary axis gives ``None`` (undecided: the critical case). For
        every θ ∈ Θ and the equilibria in a region see
        :func:`robustiol.assumptions.zero_dynamics_over_theta`."""
        Q = self.zero_dynamics_jacobian(op)
        ev = np.linalg.eigvals(Q) if Q.size else np.zeros(0, dtype=complex)
        scale = float(np.linalg.norm(Q, 2)) if Q.size else 1.0
        return MinimumPhase(classify_eigenvalues(ev, scale), ev)

    def _need_op(self, op: "OperatingPoint | None") -> "OperatingPoint":
        op = op if op is not None else self.op
        if op is None:
            raise InvalidModel("an operating point is needed: pass op (see Model.steady_state)")
        return op

    def check_decoupling(self, x: Any, label: str = "x") -> None:
        """Raises :class:`SingularDecouplingMatrix` when β_o(x) is singular (Assumption 5)."""
        B = self.beta_at(x)
        _check_rank(B, np.asarray(x, dtype=float).reshape(-1), label)


def require_minimum_phase(lin: IOLinearization, op: "OperatingPoint | None", allow: Any, what: str) -> MinimumPhase:
    """The zero dynamics' verdict at ``op`` (:meth:`IOLinearization.is_minimum_phase`);
    :class:`InvalidModel` with the eigenvalues when they are not asymptotically stable (non-minimum
    phase, or undecided on the imaginary axis), unless ``allow``: the inner loop would cancel
    unstable zeros and η would grow while z converges (paper §2, Assumption 3)."""
    allow = checks.flag(allow, "allow_non_minimum_phase")
    mp = lin.is_minimum_phase(op)
    if mp.minimum_phase is not True and not allow:
        ev = ", ".join(f"{complex(e):.4g}" for e in mp.eigenvalues)
        raise InvalidModel(
            f"{what}: the zero dynamics at the operating point are {mp.verdict} (eigenvalues of their Jacobian: {ev}); "
            "an I/O-linearizing loop cancels them, so η would not stay bounded (Assumption 3). Choose other outputs "
            "or another operating point, or pass allow_non_minimum_phase=True to go ahead anyway"
        )
    return mp


def _check_rank(B: np.ndarray, x: np.ndarray, label: str) -> None:
    m = B.shape[0]
    if not np.all(np.isfinite(B)):
        raise SingularDecouplingMatrix(f"β(x) is not finite at {label} = {x.tolist()}")
    s = np.linalg.svd(B, compute_uv=False)
    # Rank relative to the row scales, so that units do not decide the verdict.
    rows = np.linalg.norm(B, axis=1)
    Bs = B / np.where(rows > 0, rows, 1.0)[:, None]
    ss = np.linalg.svd(Bs, compute_uv=False)
    rank = int(np.sum(ss > 1e-10 * max(ss[0], 1e-300))) if np.any(rows > 0) else 0
    if rank < m:
        raise SingularDecouplingMatrix(
            f"the characteristic matrix β(x) (eq. 3) is singular at {label} = {x.tolist()}: rank {rank} < m = {m} "
            f"(singular values {s.tolist()}); Assumption 5 fails, so no decoupling inner loop exists there — "
            f"choose other outputs"
        )


def _default_box(model: "Model", op: "OperatingPoint | None", box: Any) -> np.ndarray:
    n = model.n
    if box is not None:
        if isinstance(box, dict):
            b = np.tile([0.5, 2.0], (n, 1))
            for key, (lo, hi) in box.items():
                names = [s.name for s in model.states]
                name = key.name if isinstance(key, sp.Symbol) else str(key)
                if name not in names:
                    raise InvalidModel(f"box: {key!r} is not a state")
                b[names.index(name)] = (lo, hi)
        else:
            b = np.asarray(box, dtype=float).reshape(n, 2)
        if not np.all(np.isfinite(b)) or np.any(b[:, 0] > b[:, 1]):
            raise InvalidModel("box must hold finite (low, high) pairs with low ≤ high")
        return b
    if op is not None:
        c = np.asarray(op.x, dtype=float)
        w = 0.5 * np.abs(c) + 0.5
        return np.stack([c - w, c + w], axis=1)
    return np.tile([0.5, 2.0], (n, 1))


def _check_assumption_4(model: "Model", rdeg: list[int], box: np.ndarray, points: int, seed: int) -> None:
    """Raises RelativeDegreeError when some θ in Θ gives an output a smaller relative degree."""
    params = list(model.parameters)
    pbox = np.array([[model.parameters[q].low, model.parameters[q].high] for q in params])
    zt = _ZeroTest(list(model.states) + params, model.constants, np.vstack([box, pbox]), points, seed + 1)
    states = list(model.states)
    f, g = sp.Matrix(model.f), sp.Matrix(model.g)
    for i, ri in enumerate(rdeg):
        phi = sp.sympify(model.h[i])
        for k in range(ri - 1):
            for j in range(model.m):
                e = lie_derivative(phi, g[:, j], states)
                if not zt.is_zero(e):
                    raise RelativeDegreeError(
                        f"output y{i + 1} = {model.h[i]} has relative degree {ri} at the nominal θ_o but "
                        f"L_g{j + 1} L_f^{k} h = {e} is not zero for other θ in Θ, so its relative degree "
                        f"changes with the uncertain parameters (Assumption 4 fails)"
                    )
            phi = lie_derivative(phi, f, states)


def io_linearize(
    model: "Model",
    op: "OperatingPoint | None" = None,
    *,
    eta: Sequence[Any] | None = None,
    box: Any = None,
    points: int = 64,
    seed: int = 0,
    check_theta: bool = True,
) -> IOLinearization:
    """The nominal I/O linearization of ``model`` (paper §2).

    Parameters
    ----------
    model : Model
    op : OperatingPoint, optional
        Where β must be invertible (Assumption 5), η must complete z to a diffeomorphism,
        and the relative degrees must hold; also centres the sampling box. Without it those
        checks are made at a random point of the box.
    eta : sequence of n − Σr_i expressions in the states, optional
        Complementary coordinates (eq. 5). Default: the first combination of states x_j whose
        differentials, with dz, are linearly independent at the point.
    box : (n, 2) array_like or mapping state → (low, high), optional
        Where the numeric zero test samples (default: op.x ± (|op.x|/2 + 1/2), or [0.5, 2]
        per state without an operating point). Choose it where the model is meaningful (a
        temperature of 1 K makes every Arrhenius rate underflow).
    points : int
        Random points of the zero test.
    check_theta : bool
        Also check Assumption 4 — the relative degrees are the same for every θ in Θ — by
        running the zero test on L_g L_f^k h (k < r_i − 1) of f(x, θ), g(x, θ) with θ sampled
        in its box along with x.

    Returns
    -------
    IOLinearization

    Raises
    ------
    RelativeDegreeError
        An output's relative degree is undefined (L_g L_f^k h_i ≡ 0 for every k < n, or the
        first nonzero row vanishes at the operating point) or Σr_i > n.
    SingularDecouplingMatrix
        β_o is singular at the operating point.
    InvalidModel
        No simple η works, or the given η does not.
    """
    if op is not None and not isinstance(op, OperatingPoint):
        raise InvalidInput(f"op must be an OperatingPoint (Model.steady_state) or None, got {type(op).__name__}")
    points = checks.integer(points, "points", minimum=1)
    seed = checks.integer(seed, "seed", minimum=0)
    check_theta = checks.flag(check_theta, "check_theta")
    n, m = model.n, model.m
    states = list(model.states)
    fo = sp.Matrix(model.f_nominal)
    go = sp.Matrix(model.g_nominal)
    b = _default_box(model, op, box)
    zt = _ZeroTest(states, model.constants, b, points, seed)
    if op is not None:
        x_check = np.asarray(op.x, dtype=float)
        label = "the operating point x_s"
    else:
        x_check = zt.points[0]
        label = "a sample point x"
    const_subs = {s: sp.Float(v) for s, v in model.constants.items()}

    lie: list[list[sp.Expr]] = []  # L_f^k h_i, cached per output
    rdeg: list[int] = []
    rows: list[list[sp.Expr]] = []
    for i in range(m):
        chain = [sp.sympify(model.h[i])]
        found = None
        for k in range(n):
            row = [lie_derivative(chain[k], go[:, j], states) for j in range(m)]
            zero = [zt.is_zero(e) for e in row]
            if all(zero):
                chain.append(lie_derivative(chain[k], fo, states))
                continue
            row = [sp.S.Zero if zj else e for e, zj in zip(row, zero)]  # β gets exact zeros
            found = k
            break
        if found is None:
            raise RelativeDegreeError(
                f"output y{i + 1} = {model.h[i]}: L_g L_f^k h ≡ 0 for k = 0..{n - 1}, so no input reaches it "
                f"within n = {n} integrations; its relative degree is undefined (Definition 1)"
            )
        ri = found + 1
        if len(chain) == ri:
            chain.append(lie_derivative(chain[found], fo, states))
        # The nonzero row must not vanish at the point (a well-defined relative degree there).
        fn = sp.lambdify([states], [e.subs(const_subs) for e in row], "numpy", cse=True)
        with np.errstate(all="ignore"):
            vals = np.asarray(fn(x_check), dtype=float).reshape(-1)
        if op is not None and np.all(vals == 0):
            raise RelativeDegreeError(
                f"output y{i + 1} = {model.h[i]}: L_g L_f^{found} h = {row} is not identically zero but vanishes at "
                f"{label} = {x_check.tolist()}, so the relative degree is not defined there (Definition 1)"
            )
        lie.append(chain)
        rdeg.append(ri)
        rows.append(row)
    r = sum(rdeg)
    if r > n:
        raise RelativeDegreeError(
            f"the relative degrees {tuple(rdeg)} sum to {r} > n = {n}; no normal form exists (β is singular)"
        )
    if check_theta and model.parameters:
        _check_assumption_4(model, rdeg, b, points, seed)
    beta = sp.Matrix(rows)
    lin_tmp = IOLinearization(model, tuple(rdeg), lie, beta, sp.zeros(0, 1), op)
    lin_tmp.check_decoupling(x_check, label)

    # η (eq. 5)
    nr = n - r
    dz = sp.Matrix(list(lin_tmp.z_flat)).jacobian(states).subs(const_subs)
    dz_num = np.asarray(sp.lambdify([states], dz, "numpy", cse=True)(x_check), dtype=float).reshape(r, n)
    if eta is not None:
        eta_list = [sp.sympify(e) for e in (eta if hasattr(eta, "__iter__") else [eta])]
        if len(eta_list) != nr:
            raise InvalidModel(f"eta must have n − Σr_i = {n} − {r} = {nr} entries, got {len(eta_list)}")
        for j, e in enumerate(eta_list):
            bad = e.free_symbols - set(states) - set(model.constants)
            if bad:
                raise InvalidModel(f"eta[{j}] contains {sorted(map(str, bad))}, which are not states or constants")
        deta = sp.Matrix(eta_list).jacobian(states).subs(const_subs) if nr else sp.zeros(0, n)
        de = np.asarray(sp.lambdify([states], deta, "numpy")(x_check), dtype=float).reshape(nr, n)
        if np.linalg.matrix_rank(np.vstack([dz_num, de])) < n:
            raise InvalidModel(
                f"the given eta = {eta_list} does not complete z to a diffeomorphism at {label} = {x_check.tolist()}: "
                f"the Jacobian of (z, η) is singular there (eq. 5)"
            )
        eta_m = sp.Matrix(eta_list)
    elif nr == 0:
        eta_m = sp.zeros(0, 1)
    else:
        eta_m = None
        if np.linalg.matrix_rank(dz_num) == r:
            for combo in itertools.combinations(range(n), nr):
                E = np.zeros((nr, n))
                E[np.arange(nr), list(combo)] = 1.0
                J = np.vstack([dz_num, E])
                Jn = J / np.maximum(np.linalg.norm(J, axis=1), 1e-300)[:, None]  # units do not decide
                if np.linalg.matrix_rank(Jn) == n and np.linalg.cond(Jn) < 1e10:
                    eta_m = sp.Matrix([states[j] for j in combo])
                    break
        if eta_m is None:
            raise InvalidModel(
                f"no choice of n − Σr_i = {nr} state coordinates x_j completes z = {list(lin_tmp.z_flat)} to a "
                f"diffeomorphism at {label} = {x_check.tolist()} (dz has rank {np.linalg.matrix_rank(dz_num)} < {r} "
                f"or every combination is singular); pass eta=[...] explicitly (eq. 5)"
            )
    return IOLinearization(model, tuple(rdeg), lie, beta, eta_m, op)
