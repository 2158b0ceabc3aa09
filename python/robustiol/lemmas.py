"""Uncertainty characterization: the paper's Lemma 1 and Lemma 2 (§3, eqs. 9–35).

The nominal inner loop u = β_o(x)⁻¹(−α_o(x) + v) (eq. 21), built on θ_o, does not cancel the
true plant's nonlinearities. Writing f = f_o + δf, g = g_o + δg (eqs. 9–10), the normal-form
coordinates z = T(x) of the *nominal* model obey, exactly,

    ż = F z + B_o v + Δ(x, θ) + Γ(x, θ) v,                                   (eq. 22)
    Δ = L_δf T − L_δg T β_o⁻¹ α_o,     Γ = L_δg T β_o⁻¹,

whose rows are, on the chains, Δ_i^(j) = L_δf L_{f_o}^{i−1} h_j (eqs. 16, 24) and, on the last
row of each chain, Δ_B^(j) = Δ_{r_j}^(j) − Δ_β^(j) α_o with Δ_β = L_δg L_{f_o}^{r−1} h β_o⁻¹
(eqs. 18, 22, 25 — eq. 25 prints "+Δ_β α_o"; the derivation, and eq. 22, give the minus).
:func:`perturbations` returns these as sympy expressions (:class:`Perturbations`).

Lemma 2 splits them about the operating point: the first-order part in z (η held at η_s,
eqs. 27–28) and Γ at x_s (eq. 29) give

    ż − z_s' = A(θ) (z − z_s) + B(θ) v + d(x, θ, v),     A(θ) = F + δ(θ),  B(θ) = B_o + Γ(x_s, θ)

(eqs. 30, 32, 53); the rest d (eq. 33) — the higher-order terms, the constant term Δ(x_s, θ)
and the input rest (Γ(x, θ) − Γ(x_s, θ)) v — is bounded component-wise over a region
(eq. 34) to give W_d. :func:`characterize` returns a :class:`CharacterizedModel`, an
:class:`~robustiol.uncertainty.UncertainLinearModel` (so :func:`robustiol.synthesize` takes it
as is) that also carries the symbolic A(θ), B(θ), the rest, and the points that attain W_d.

When A(θ), B(θ) are affine in the chosen θ (eq. 37) the 2^p box vertices are exact. When they
are not (an uncertain activation energy puts θ inside an exponential), ``method="overbound"``
makes each nonlinear function ψ_j(θ) a parameter of its own with its range over Θ — the
polytope then contains every A(θ), B(θ) — and ``method="multimodel"`` takes the models at the
box corners and a grid, whose hull is sampled, not guaranteed.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import InvalidInput, InvalidModel
from .iolin import lie_derivative
from .uncertainty import UncertainLinearModel

if TYPE_CHECKING:  # pragma: no cover
    from .iolin import IOLinearization
    from .operating_point import OperatingPoint

__all__ = [
    "Perturbations",
    "perturbations",
    "CharacterizedModel",
    "CharacterizationWarning",
    "characterize",
]

_READABLE_OPS = 300  # expressions up to this size are tidied with factor_terms for reading
_CORNERS_MAX_DIM = 12  # add the 2^d corners of the (x, θ) box to the W_d samples up to this d


class CharacterizationWarning(UserWarning):
    """A characterization result that holds with a caveat (non-affine θ, a sampled hull)."""


def _tidy(e: sp.Expr) -> sp.Expr:
    if e == 0:
        return sp.S.Zero
    if sp.count_ops(e) <= _READABLE_OPS:
        return sp.factor_terms(e)
    return e


def _tidy_matrix(M: sp.MatrixBase) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(M.shape[0], M.shape[1], [_tidy(e) for e in M])


# ============================================================================= Lemma 1


class Perturbations:
    """The perturbations a nominal inner loop leaves behind (Lemma 1, eqs. 9–22).

    Every attribute is a sympy Matrix in the states, the physical uncertain parameters and
    the model's constants (symbolic, as in the model). Build with :func:`perturbations`.

    Attributes
    ----------
    delta_f : (n, 1) Matrix
        δf = f(x, θ) − f_o(x) (eq. 9).
    delta_g : (n, m) Matrix
        δg = g(x, θ) − g_o(x) (eq. 10).
    Delta : (r, 1) Matrix
        L_δf z_k for every normal-form coordinate z_k = L_{f_o}^{i−1} h_j: the Δ_i^(j) of
        eqs. 16–17, stacked like ``lin.z_flat``.
    Delta_alpha : (r − m, 1) Matrix
        The chain rows of ``Delta`` (i < r_j), eq. 24.
    Delta_r : (m, 1) Matrix
        The last rows Δ_{r_j}^(j) (eq. 17).
    Delta_beta1 : (m, m) Matrix
        L_δg L_{f_o}^{r_j−1} h_j (eq. 18).
    Delta_beta : (m, m) Matrix
        Δ_β = Δ_β1 β_o⁻¹ (eq. 22), the perturbation on the inputs v.
    Delta_B : (m, 1) Matrix
        Δ_{r_j}^(j) − Δ_β^(j) α_o (eqs. 22, 25; the printed eq. 25 has "+", the derivation "−").
    chain_input : (r − m, m) Matrix
        L_δg L_{f_o}^{i−1} h_j on the chain rows; zero when the relative degrees hold for
        every θ (Assumption 3, which Lemma 1 uses). When it is not, it is carried into Γ.
    drift : (r, 1) Matrix
        Δ(x, θ) = L_δf T − L_δg T β_o⁻¹ α_o: everything the loop leaves in ż besides F z + B_o v
        + Γ v (eq. 22 / 49).
    input : (r, m) Matrix
        Γ(x, θ) = L_δg T β_o⁻¹: the rows of Δ_β on the last row of each chain.
    Delta_eta : (n − r, 1) Matrix
        L_δf φ (eq. 14) for the complementary coordinates η = φ(x).
    Delta_eta_tilde : (n − r, m) Matrix
        L_δg φ (eq. 15).
    zero_dynamics : (n − r, 1) Matrix
        The perturbed zero dynamics: η̇ = L_f φ + L_g φ u* of the *true* plant under the
        nominal loop u* = β_o⁻¹(−α_o) that holds z (eq. 12 with v = 0), in x and θ.
    parameters : tuple of Symbol
        The uncertain parameters the expressions contain.
    """

    def __init__(self, lin: "IOLinearization"):
        M = lin.model
        self.lin = lin
        states = list(M.states)
        n, m, r = M.n, M.m, lin.r
        self.parameters = tuple(M.parameters)
        f, g = sp.Matrix(M.f), sp.Matrix(M.g)
        fo, go = sp.Matrix(M.f_nominal), sp.Matrix(M.g_nominal)
        self.delta_f = _tidy_matrix(f - fo)
        self.delta_g = _tidy_matrix(g - go)
        dF, dG = sp.Matrix(self.delta_f), sp.Matrix(self.delta_g)
        T = list(lin.z_flat)
        Delta = [lie_derivative(t, dF, states) for t in T]
        LdgT = sp.Matrix(r, m, lambda k, j: lie_derivative(T[k], dG[:, j], states))
        self.Delta = _tidy_matrix(sp.Matrix(Delta))
        last: list[int] = []
        chain: list[int] = []
        k = 0
        for ri in lin.relative_degrees:
            chain.extend(range(k, k + ri - 1))
            last.append(k + ri - 1)
            k += ri
        self._last, self._chain = tuple(last), tuple(chain)
        self.Delta_alpha = sp.ImmutableMatrix([self.Delta[i] for i in chain]) if chain else sp.ImmutableMatrix(sp.zeros(0, 1))
        self.Delta_r = sp.ImmutableMatrix([self.Delta[i] for i in last])
        self.Delta_beta1 = _tidy_matrix(LdgT[last, :])
        self.chain_input = _tidy_matrix(LdgT[chain, :]) if chain else sp.ImmutableMatrix(sp.zeros(0, m))
        # Γ = L_δg T β_o⁻¹ (skipped when δg does not reach z: the common case).
        if all(e == 0 for e in LdgT):
            Gamma = sp.zeros(r, m)
        else:
            B = sp.Matrix(lin.beta)
            if m <= 3:
                Gamma = LdgT * B.adjugate(method="berkowitz") / B.det(method="berkowitz")
            else:
                Gamma = (B.T.LUsolve(LdgT.T)).T
        self.input = _tidy_matrix(Gamma)
        alpha = sp.Matrix(lin.alpha)
        drift = sp.Matrix(Delta) - sp.Matrix(Gamma) * alpha
        self.drift = _tidy_matrix(drift)
        self.Delta_beta = sp.ImmutableMatrix(self.input[last, :])
        self.Delta_B = sp.ImmutableMatrix([self.drift[i] for i in last])
        eta = list(lin.eta)
        if eta:
            self.Delta_eta = _tidy_matrix(sp.Matrix([lie_derivative(e, dF, states) for e in eta]))
            self.Delta_eta_tilde = _tidy_matrix(
                sp.Matrix(len(eta), m, lambda i, j: lie_derivative(eta[i], dG[:, j], states))
            )
            ustar = lin._solve_beta(-alpha)
            field_true = f + g * ustar
            self.zero_dynamics = sp.ImmutableMatrix([lie_derivative(e, field_true, states) for e in eta])
        else:
            self.Delta_eta = sp.ImmutableMatrix(sp.zeros(0, 1))
            self.Delta_eta_tilde = sp.ImmutableMatrix(sp.zeros(0, m))
            self.zero_dynamics = sp.ImmutableMatrix(sp.zeros(0, 1))
        self.n, self.m, self.r = n, m, r

    def equations(self) -> str:
        """The transformed z-subsystem under the nominal loop, eq. (22), one line per row."""
        lines = []
        z = list(self.lin.z_flat)
        k = 0
        for j, ri in enumerate(self.lin.relative_degrees):
            for i in range(ri):
                lhs = f"d/dt[{z[k]}]"
                if i < ri - 1:
                    rhs = f"{z[k + 1]} + ({self.drift[k]})"
                else:
                    inp = " + ".join(
                        f"({self.input[k, l]})*v{l + 1}" for l in range(self.m) if self.input[k, l] != 0
                    )
                    rhs = f"v{j + 1} + ({self.drift[k]})" + (f" + {inp}" if inp else "")
                lines.append(f"{lhs} = {rhs}")
                k += 1
        return "\n".join(lines)

    def __repr__(self) -> str:
        name = f" of {self.lin.model.name!r}" if self.lin.model.name else ""
        nz = sum(1 for e in self.drift if e != 0)
        ni = sum(1 for e in self.input if e != 0)
        return (
            f"Perturbations{name}(parameters={[s.name for s in self.parameters]}, r={self.r}, "
            f"nonzero drift rows={nz}, nonzero input entries={ni})"
        )


def perturbations(lin: "IOLinearization") -> Perturbations:
    """Lemma 1: the perturbations Δ of eqs. 12–22 that the nominal inner loop of ``lin``
    leaves in the true plant, as sympy expressions (see :class:`Perturbations`)."""
    return Perturbations(lin)


# ============================================================================= helpers


def _region(model: Any, op: "OperatingPoint", region: Any) -> np.ndarray:
    n = model.n
    names = [s.name for s in model.states]
    if region is None:
        raise InvalidInput(
            "region is required: a box around the operating point in x, as an (n, 2) array of "
            f"(low, high) or a mapping state → (low, high) for every state {names}"
        )
    if isinstance(region, Mapping):
        box = np.full((n, 2), np.nan)
        for key, val in region.items():
            name = key.name if isinstance(key, sp.Symbol) else str(key)
            if name not in names:
                raise InvalidInput(f"region: {key!r} is not a state; the states are {names}")
            try:
                lo, hi = (float(v) for v in val)
            except (TypeError, ValueError):
                raise InvalidInput(f"region[{name}] must be a (low, high) pair, got {val!r}") from None
            box[names.index(name)] = (lo, hi)
        missing = [names[i] for i in range(n) if np.isnan(box[i, 0])]
        if missing:
            raise InvalidInput(
                f"region gives no interval for the state(s) {missing}; W_d is a bound over a box in "
                f"every state (give (x_s, x_s) to hold one fixed)"
            )
    else:
        try:
            box = np.array(region, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInput(f"region must be an (n, 2) array of (low, high) pairs, got {region!r}") from None
        if box.shape != (n, 2):
            raise InvalidInput(f"region must have shape (n, 2) = ({n}, 2), got {box.shape}")
    if not np.all(np.isfinite(box)):
        raise InvalidInput("region must be finite")
    bad = np.nonzero(box[:, 0] > box[:, 1])[0]
    if bad.size:
        i = int(bad[0])
        raise InvalidInput(f"region[{names[i]}] = ({box[i, 0]:g}, {box[i, 1]:g}) has low > high")
    x = np.asarray(op.x, dtype=float)
    out = np.nonzero((x < box[:, 0]) | (x > box[:, 1]))[0]
    if out.size:
        i = int(out[0])
        raise InvalidInput(
            f"region does not contain the operating point: {names[i]}_s = {x[i]:.6g} is outside "
            f"[{box[i, 0]:.6g}, {box[i, 1]:.6g}]; Lemma 2 expands about x_s, so the region must hold it"
        )
    return box


def _kinds(model: Any, parametrization: Any) -> tuple[str, ...]:
    """One of "relative"/"absolute" per parameter, from a str or a mapping parameter → str."""
    ok = ("relative", "absolute")
    if isinstance(parametrization, str):
        if parametrization not in ok:
            raise InvalidInput(f"parametrization must be 'relative' or 'absolute', got {parametrization!r}")
        return (parametrization,) * model.p
    if not isinstance(parametrization, Mapping):
        raise InvalidInput(
            f"parametrization must be 'relative', 'absolute' or a mapping parameter → one of them, got {parametrization!r}"
        )
    kinds = {s: "relative" for s in model.parameters}
    for key, val in parametrization.items():
        try:
            sym = model.parameter(key)
        except InvalidModel as exc:
            raise InvalidInput(f"parametrization: {exc}") from None
        if val not in ok:
            raise InvalidInput(f"parametrization[{sym}] must be 'relative' or 'absolute', got {val!r}")
        kinds[sym] = val
    return tuple(kinds[s] for s in model.parameters)


def _theta_setup(model: Any, parametrization: Any) -> tuple[list[sp.Symbol], dict[sp.Symbol, sp.Expr], np.ndarray, list[str]]:
    kinds = _kinds(model, parametrization)
    taken = {s.name for s in (*model.states, *model.inputs, *model.parameters, *model.constants)}
    thetas, subs, box, names = [], {}, [], []
    for (s, u), kind in zip(model.parameters.items(), kinds):
        name = f"theta_{s.name}"
        while name in taken:
            name += "_"
        th = sp.Symbol(name, real=True)
        if kind == "relative":
            if u.nominal == 0:
                raise InvalidInput(
                    f"parameter {s} has nominal value 0, so the relative θ = (p_nominal − p)/p_nominal "
                    f"(eq. 67) is undefined; use parametrization='absolute'"
                )
            subs[s] = sp.Float(u.nominal) * (1 - th)
            lo, hi = sorted(((u.nominal - u.high) / u.nominal, (u.nominal - u.low) / u.nominal))
        else:
            subs[s] = sp.Float(u.nominal) + th
            lo, hi = u.low - u.nominal, u.high - u.nominal
        thetas.append(th)
        box.append((lo, hi))
        names.append(name)
    return thetas, subs, np.array(box, dtype=float).reshape(-1, 2), names


def _split_affine(e: sp.Expr, thetas: Sequence[sp.Symbol]) -> tuple[float, list[float], list[tuple[float, sp.Expr]]]:
    """e(θ) = c + Σ a_k θ_k + Σ b_j φ_j(θ): the affine part and the nonlinear terms."""
    e = sp.expand(e)
    tset = set(thetas)
    c = 0.0
    a = [0.0] * len(thetas)
    rest: list[tuple[float, sp.Expr]] = []
    for t in sp.Add.make_args(e):
        coeff, rem = t.as_coeff_Mul()
        if not (rem.free_symbols & tset):
            val = complex(sp.N(t))
            c += val.real
            continue
        if rem in tset:
            a[list(thetas).index(rem)] += float(coeff)
            continue
        # split a numeric factor out of rem (e.g. 2*x -> 2, x): as_coeff_Mul did it already
        rest.append((float(coeff), rem))
    return c, a, rest


def _lambdify_theta(exprs: sp.MatrixBase, thetas: Sequence[sp.Symbol]) -> Callable[[np.ndarray], np.ndarray]:
    raw = sp.lambdify([list(thetas)], exprs, "numpy", cse=True)
    shape = exprs.shape

    def fn(th: Any) -> np.ndarray:
        return np.asarray(raw(np.asarray(th, dtype=float).reshape(-1)), dtype=float).reshape(shape)

    return fn


def _range_over_box(phi: sp.Expr, thetas: Sequence[sp.Symbol], box: np.ndarray, seed: int) -> tuple[float, float]:
    """Numerical range of φ(θ) over the box: corners, Sobol samples, then local refinement."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    syms = sorted(phi.free_symbols & set(thetas), key=lambda s: list(thetas).index(s))
    idx = [list(thetas).index(s) for s in syms]
    sub = box[idx]
    d = len(syms)
    raw = sp.lambdify([syms], phi, "numpy")
    lo, w = sub[:, 0], sub[:, 1] - sub[:, 0]

    def ev(U: np.ndarray) -> np.ndarray:
        P = lo[:, None] + w[:, None] * U
        return np.broadcast_to(np.asarray(raw(P), dtype=float), (U.shape[1],))

    U = qmc.Sobol(d, scramble=True, seed=seed).random_base2(10).T
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=d))).T
    U = np.hstack([U, corners, np.full((d, 1), 0.5)])
    with np.errstate(all="ignore"):
        vals = ev(U)
    if not np.all(np.isfinite(vals)):
        raise InvalidModel(f"{phi} is not finite everywhere in the parameter box {sub.tolist()}")
    bounds = []
    for sign in (1.0, -1.0):
        best = float(np.min(sign * vals))
        for k in np.argsort(sign * vals)[:3]:
            res = minimize(lambda u: float(sign * ev(u.reshape(d, 1))[0]), U[:, k], method="L-BFGS-B",
                           bounds=[(0.0, 1.0)] * d)
            if np.isfinite(res.fun):
                best = min(best, float(res.fun))
        bounds.append(sign * best)
    mn, mx = bounds[0], bounds[1]
    pad = 1e-12 * max(abs(mn), abs(mx), 1e-300)
    return mn - pad, mx + pad


# ============================================================================= the result


@dataclass(frozen=True, eq=False, repr=False)
class CharacterizedModel(UncertainLinearModel):
    """The uncertain linear z-subsystem of Lemma 2 (eq. 35) for a nonlinear model.

    An :class:`~robustiol.uncertainty.UncertainLinearModel` (vertices, W_d, θ box — what
    :func:`robustiol.synthesize` reads) that also carries where it came from. Build with
    :func:`characterize`.

    Attributes
    ----------
    lin : IOLinearization
    op : OperatingPoint
    perturbations : Perturbations
        Lemma 1's Δ as sympy expressions.
    method : str
        ``"affine"``, ``"overbound"`` or ``"multimodel"``.
    parametrization : str or dict
        ``"relative"`` (θ_k = (p_k,nominal − p_k)/p_k,nominal, eq. 67) or ``"absolute"``
        (θ_k = p_k − p_k,nominal), or a dict parameter name → one of them.
    theta : tuple of Symbol
        θ_1 … θ_p (``theta_<parameter>``).
    Theta : (p, 2) ndarray
        The box Θ in θ. (``theta_box`` is Θ for ``"affine"``, the box of (θ, ψ) for
        ``"overbound"``, and None for ``"multimodel"``.)
    A_theta, B_theta : sympy Matrix (r, r), (r, m)
        A(θ) = F + δ(θ) (eqs. 27–28, 53) and B(θ) = B_o + Γ(x_s, θ) (eqs. 29, 32), exact.
    affine : bool
        Whether A(θ), B(θ) are affine in θ.
    nonaffine : tuple of str
        The entries that are not (e.g. ``"A[0, 1]"``) with their nonlinear functions.
    A0, A_k, B0, B_k : ndarray, tuple of ndarrays
        A(θ) = A0 + Σ θ_k A_k, B likewise (eq. 37) — for ``"overbound"`` over the extended
        parameters (θ, ψ); None for ``"multimodel"``.
    psi : tuple of (str, sympy Expr, (float, float))
        The overbounding parameters ψ_j = φ_j(θ) and their ranges over Θ.
    rest : (r, 1) sympy Matrix
        The higher-order rest d(x, θ, v) = ż − A(θ)(z − z_s) − B(θ) v (eq. 33), in the states,
        θ and ``v1 … vm``, constants as numbers.
    rest_constant : (r, 1) sympy Matrix
        d at x = x_s, v = 0: Δ(x_s, θ), nonzero under mismatch (the offset a pure state
        feedback leaves).
    region : (n, 2) ndarray
        The box in x that W_d bounds the rest over.
    W_d_bound : (r,) ndarray
        max over region × Θ of |d_i| (with ``v_bound``: of |d_i| for every |v_k| ≤ v_bound_k),
        as found by sampling and local maximization (times 1 + ``W_d_margin``); None when the
        user passed W_d.
    W_d_argmax : tuple of dict
        Per channel: ``{"x": (n,) array, "theta": (p,) array, "v": (m,) array, "value": float}``
        where the largest |d_i| was found (v is 0 without ``v_bound``; ``value`` is before
        ``W_d_margin``); empty when the user passed W_d.
    input_rest_bound : (r, m) ndarray
        max over region × Θ of |Γ(x, θ) − Γ(x_s, θ)|, what multiplies v in the rest.
    v_bound : (m,) ndarray or None
    notes : tuple of str
        Caveats (a sampled hull, a non-affine θ, a user-given W_d).
    """

    lin: Any = None
    op: Any = None
    perturbations: Any = None
    method: str = "affine"
    parametrization: Any = "relative"
    theta: tuple = ()
    Theta: Any = None
    A_theta: Any = None
    B_theta: Any = None
    affine: bool = True
    nonaffine: tuple = ()
    A0: Any = None
    A_k: tuple = ()
    B0: Any = None
    B_k: tuple = ()
    psi: tuple = ()
    rest: Any = None
    rest_constant: Any = None
    region: Any = None
    W_d_bound: Any = None
    W_d_argmax: tuple = ()
    input_rest_bound: Any = None
    v_bound: Any = None
    notes: tuple = ()
    _fns: dict = field(default_factory=dict, repr=False)
    _zs: Any = None

    # ----------------------------------------------------------------- plain data
    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_fns"] = {}
        return d

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    # ----------------------------------------------------------------- θ
    def _check_theta(self, theta: Any) -> np.ndarray:
        box = np.asarray(self.Theta, dtype=float)
        p = box.shape[0]
        if isinstance(theta, Mapping):
            th = np.array([float(theta.get(nm, theta.get(s, 0.0))) for nm, s in zip(self._theta_names, self.theta)])
        else:
            th = np.atleast_1d(np.asarray(theta, dtype=float)).reshape(-1)
        if th.shape != (p,) or not np.all(np.isfinite(th)):
            raise InvalidInput(f"theta must be {p} finite numbers ({list(self._theta_names)}), got {theta!r}")
        tol = 1e-12 * np.maximum(1.0, np.abs(box))
        out = np.nonzero((th < box[:, 0] - tol[:, 0]) | (th > box[:, 1] + tol[:, 1]))[0]
        if out.size:
            i = int(out[0])
            raise InvalidInput(
                f"theta: {self._theta_names[i]} = {th[i]:g} is outside Θ = [{box[i, 0]:g}, {box[i, 1]:g}]"
                f" ({self._kind(i)} parametrization)"
            )
        return th

    def _kind(self, k: int) -> str:
        if isinstance(self.parametrization, str):
            return self.parametrization
        return self.parametrization[list(self.lin.model.parameters)[k].name]

    @property
    def _theta_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.theta)

    def theta_of(self, parameters: Mapping[Any, float]) -> np.ndarray:
        """θ for physical parameter values (a mapping parameter → value; others nominal)."""
        M = self.lin.model
        out = np.zeros(len(self.theta))
        for key, val in parameters.items():
            s = M.parameter(key)
            k = list(M.parameters).index(s)
            nom = M.parameters[s].nominal
            out[k] = (nom - float(val)) / nom if self._kind(k) == "relative" else float(val) - nom
        return out

    def parameters_of(self, theta: Any) -> dict[str, float]:
        """Physical parameter values {name: value} for θ."""
        th = np.atleast_1d(np.asarray(theta, dtype=float)).reshape(-1)
        M = self.lin.model
        out = {}
        for k, (s, u) in enumerate(M.parameters.items()):
            out[s.name] = u.nominal * (1 - th[k]) if self._kind(k) == "relative" else u.nominal + th[k]
        return out

    def _fn(self, key: str) -> Callable[..., Any]:
        if key not in self._fns:
            if key == "A":
                self._fns[key] = _lambdify_theta(self.A_theta, self.theta)
            elif key == "B":
                self._fns[key] = _lambdify_theta(self.B_theta, self.theta)
            elif key == "rest":
                M = self.lin.model
                vs = list(sp.symbols(f"v1:{M.m + 1}"))
                self._fns[key] = sp.lambdify([list(M.states), list(self.theta), vs], list(self.rest), "numpy", cse=True)
            else:  # pragma: no cover
                raise KeyError(key)
        return self._fns[key]

    def A(self, theta: Any) -> np.ndarray:
        """A(θ) (eq. 53), an (r, r) array.

        θ with p entries (or a mapping name → value): the exact first-order A(θ) — which the
        vertices' hull contains for ``"affine"`` and ``"overbound"``. Otherwise as
        :meth:`UncertainLinearModel.A` (the extended (θ, ψ) for ``"overbound"``, vertex weights
        for ``"multimodel"``).

        Raises
        ------
        InvalidInput
            θ outside Θ, or of the wrong length.
        """
        if isinstance(theta, Mapping) or np.size(theta) == len(self.theta):
            return self._fn("A")(self._check_theta(theta))
        return super().A(theta)

    def B(self, theta: Any) -> np.ndarray:
        """B(θ) (eq. 32), an (r, m) array; θ as in :meth:`A`."""
        if isinstance(theta, Mapping) or np.size(theta) == len(self.theta):
            return self._fn("B")(self._check_theta(theta))
        return super().B(theta)

    def rest_at(self, x: Any, theta: Any, v: Any = None) -> np.ndarray:
        """The higher-order rest d(x, θ, v) of Lemma 2, vectorized.

        Parameters
        ----------
        x : (n,) or (N, n) array_like
        theta : (p,) or (N, p) array_like
        v : (m,) or (N, m) array_like, optional (default 0)

        Returns
        -------
        (r,) or (N, r) ndarray
        """
        M = self.lin.model
        X = np.asarray(x, dtype=float)
        single = X.ndim == 1
        X = np.atleast_2d(X)
        N = X.shape[0]
        TH = np.broadcast_to(np.atleast_2d(np.asarray(theta, dtype=float)), (N, len(self.theta)))
        V = np.zeros((N, M.m)) if v is None else np.broadcast_to(np.atleast_2d(np.asarray(v, dtype=float)), (N, M.m))
        if X.shape[1] != M.n:
            raise InvalidInput(f"x must have {M.n} entries per point, got shape {np.shape(x)}")
        out = self._fn("rest")(X.T, TH.T, V.T)
        D = np.stack([np.broadcast_to(np.asarray(o, dtype=float), (N,)) for o in out], axis=1)
        return D[0] if single else D

    # ----------------------------------------------------------------- reading
    def summary(self) -> str:
        """A readable account: A(θ), B(θ), the vertices, W_d and where it is attained."""
        M = self.lin.model
        lines = [repr(self)]
        names = self._theta_names
        box = np.asarray(self.Theta)
        lines.append(
            "  θ: "
            + ", ".join(f"{nm} ∈ [{lo:.6g}, {hi:.6g}] ({self._kind(k)})" for k, (nm, (lo, hi)) in enumerate(zip(names, box)))
        )
        lines.append(f"  operating point x_s = {np.array2string(np.asarray(self.op.x), precision=6)}")
        if self.A0 is not None:
            lines.append(f"  A(θ) = A0 + Σ θ_k A_k (eq. 37), A0 =\n{_fmt(self.A0)}")
            labels = list(names) + [p[0] for p in self.psi]
            for lab, Ak in zip(labels, self.A_k):
                lines.append(f"  A_k for {lab}:\n{_fmt(Ak)}")
            lines.append(f"  B0 =\n{_fmt(self.B0)}")
            for lab, Bk in zip(labels, self.B_k):
                if np.any(Bk != 0):
                    lines.append(f"  B_k for {lab}:\n{_fmt(Bk)}")
        if self.psi:
            for nm, expr, (lo, hi) in self.psi:
                lines.append(f"  overbounding parameter {nm} = {expr} ∈ [{lo:.6g}, {hi:.6g}]")
        if self.nonaffine:
            more = f"; … ({len(self.nonaffine)} in all)" if len(self.nonaffine) > 6 else ""
            lines.append("  not affine in θ: " + "; ".join(self.nonaffine[:6]) + more)
        lines.append("  higher-order rest at x_s, v = 0 (the constant term): "
                     + ", ".join(str(sp.N(e, 6)) for e in self.rest_constant))
        states = [s.name for s in M.states]
        lines.append(
            "  region: " + ", ".join(f"{s} ∈ [{lo:.6g}, {hi:.6g}]" for s, (lo, hi) in zip(states, self.region))
        )
        lines.append(f"  W_d = diag({', '.join(f'{w:.6g}' for w in self.W_d_bound)})"
                     if self.W_d_bound is not None else f"  W_d =\n{_fmt(self.W_d)}")
        for i, am in enumerate(self.W_d_argmax):
            lines.append(
                f"    channel {i + 1} ({self.lin.z_flat[i]}): {am['value']:.6g} at x = "
                f"{np.array2string(am['x'], precision=6)}, θ = {np.array2string(am['theta'], precision=6)}"
                + (f", v = {np.array2string(am['v'], precision=6)}" if self.v_bound is not None else "")
            )
        if self.input_rest_bound is not None and np.any(self.input_rest_bound > 0):
            lines.append(f"  input rest |Γ(x,θ) − Γ(x_s,θ)| ≤\n{_fmt(self.input_rest_bound)}")
        for note in self.notes:
            lines.append(f"  note: {note}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        name = f" of {self.lin.model.name!r}" if self.lin is not None and self.lin.model.name else ""
        box = ", ".join(f"{nm} ∈ [{lo:.4g}, {hi:.4g}]" for nm, (lo, hi) in zip(self._theta_names, np.asarray(self.Theta)))
        return (
            f"CharacterizedModel{name}(method={self.method!r}, n={self.n}, m={self.m}, "
            f"vertices={self.n_vertices}, {box})"
        )


def _fmt(A: np.ndarray) -> str:
    text = np.array2string(np.asarray(A), precision=6, max_line_width=110)
    return "\n".join("    " + line for line in text.splitlines())


# ============================================================================= Lemma 2


def _w_d(rest_fn: Callable[..., Any], r: int, m: int, region: np.ndarray, Theta: np.ndarray, v_bound: np.ndarray | None,
         samples: int, seed: int, starts: int) -> tuple[np.ndarray, list[dict[str, Any]], np.ndarray]:
    """max over region × Θ of |d_i| (eq. 34): Sobol samples (+ corners), then L-BFGS-B."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    n, p = region.shape[0], Theta.shape[0]
    box = np.vstack([region, Theta])
    dim = n + p
    lo, w = box[:, 0], box[:, 1] - box[:, 0]
    k = max(int(math.ceil(math.log2(max(samples, 2)))), 1)
    U = qmc.Sobol(dim, scramble=True, seed=seed).random_base2(k)
    extra = [np.full((1, dim), 0.5)]
    if dim <= _CORNERS_MAX_DIM:
        extra.append(np.array(list(itertools.product((0.0, 1.0), repeat=dim))))
    U = np.vstack([U, *extra])
    vb = np.zeros(m) if v_bound is None else v_bound

    def parts(Uc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = lo[None, :] + w[None, :] * Uc
        N = P.shape[0]
        out = rest_fn(P[:, :n].T, P[:, n:].T, [np.zeros(N)] * m)
        d0 = np.stack([np.broadcast_to(np.asarray(o, dtype=float), (N,)) for o in out], axis=1)
        G = np.zeros((N, r, m))
        for j in range(m):
            e = [np.zeros(N)] * m
            e[j] = np.ones(N)
            outj = rest_fn(P[:, :n].T, P[:, n:].T, e)
            G[:, :, j] = np.stack([np.broadcast_to(np.asarray(o, dtype=float), (N,)) for o in outj], axis=1) - d0
        return d0, G

    with np.errstate(all="ignore"):
        d0, G = parts(U)
    if not (np.all(np.isfinite(d0)) and np.all(np.isfinite(G))):
        bad = np.nonzero(~np.isfinite(d0).all(axis=1) | ~np.isfinite(G).all(axis=(1, 2)))[0][0]
        P = lo + w * U[bad]
        raise InvalidInput(
            f"the higher-order rest is not finite at x = {P[:n].tolist()}, θ = {P[n:].tolist()} in the region; "
            f"choose a region where the model and the nominal inner loop are defined"
        )
    obj = np.abs(d0) + np.abs(G) @ vb  # (N, r)
    input_bound = np.max(np.abs(G), axis=0)
    bounds = np.zeros(r)
    argmax: list[dict[str, Any]] = []
    free = w > 0
    for i in range(r):
        col = obj[:, i]
        best_val = float(np.max(col))
        best_u = U[int(np.argmax(col))].copy()
        if best_val > 0 and np.any(free):
            for kk in np.argsort(-col)[:starts]:
                u0 = U[kk]

                def f(uf: np.ndarray, _u0: np.ndarray = u0) -> float:
                    uu = _u0.copy()
                    uu[free] = uf
                    a, g = parts(uu[None, :])
                    val = float(abs(a[0, i]) + np.abs(g[0, i]) @ vb)
                    return -val if np.isfinite(val) else 0.0

                with np.errstate(all="ignore"):
                    res = minimize(f, u0[free], method="L-BFGS-B", bounds=[(0.0, 1.0)] * int(free.sum()),
                                   options={"maxiter": 200})
                if -res.fun > best_val:
                    best_val = float(-res.fun)
                    best_u = u0.copy()
                    best_u[free] = res.x
        P = lo + w * best_u
        bounds[i] = best_val
        with np.errstate(all="ignore"):
            a, g = parts(best_u[None, :])
        sgn = 1.0 if a[0, i] >= 0 else -1.0
        v_worst = vb * np.where(g[0, i] >= 0, sgn, -sgn)  # the v, |v_k| ≤ v_bound_k, that attains it
        argmax.append({"x": P[:n].copy(), "theta": P[n:].copy(), "v": v_worst, "value": best_val})
    return bounds, argmax, input_bound


def characterize(
    lin: "IOLinearization",
    op: "OperatingPoint | None" = None,
    *,
    region: Any,
    parametrization: str | Mapping[Any, str] = "relative",
    method: str = "auto",
    W_d: Any = None,
    v_bound: Any = None,
    W_d_margin: float = 0.0,
    samples: int = 8192,
    starts: int = 4,
    grid: int = 5,
    seed: int = 0,
) -> CharacterizedModel:
    """The uncertain linear z-subsystem ż = A(θ) z + B(θ) v + W_d d̃ (Lemmas 1–2, eqs. 9–37).

    Parameters
    ----------
    lin : IOLinearization
        The nominal I/O linearization (:meth:`robustiol.Model.io_linearize`).
    op : OperatingPoint, optional
        The steady state to expand about (default ``lin.op``); z is measured from z(x_s).
    region : (n, 2) array_like or mapping state → (low, high)
        The box in x, containing x_s, over which W_d bounds the higher-order rest (eq. 34).
    parametrization : {"relative", "absolute"} or mapping parameter → one of them
        θ_k = (p_k,nominal − p_k)/p_k,nominal (eq. 67) or θ_k = p_k − p_k,nominal; a mapping
        chooses per parameter (unnamed ones are relative).
    method : {"auto", "affine", "overbound", "multimodel"}
        ``"affine"``: the 2^p box vertices of the exactly extracted A_0 + Σ θ_k A_k (eq. 37);
        an error when A(θ), B(θ) are not affine. ``"overbound"``: each nonlinear function ψ_j(θ)
        in A(θ), B(θ) becomes a parameter with its range over Θ (2^(p+q) vertices whose hull
        contains every A(θ), B(θ); the ranges are computed numerically). ``"multimodel"``: the
        models at the box corners and a ``grid``^p grid (a :class:`CharacterizationWarning`:
        the hull is sampled, not guaranteed). ``"auto"``: affine when it is, else overbound,
        with a warning.
    W_d : (r,) or (r, n_d) array_like, optional
        The disturbance weight, when you have one; then the rest is not sampled.
    v_bound : float or (m,) array_like, optional
        A bound on |v_k|; when given, W_d also covers the input rest (Γ(x, θ) − Γ(x_s, θ)) v
        (else that part is reported as ``input_rest_bound``).
    W_d_margin : float
        Relative safety margin: W_d = (1 + W_d_margin) × the largest |d_i| found. The search
        (samples, then local maximization) finds the supremum from below; a margin covers what
        it may miss between samples.
    samples : int
        Sobol points in region × Θ (rounded up to a power of two; the box corners are added
        when n + p ≤ 12).
    starts : int
        Local maximizations (L-BFGS-B) per channel, from the worst samples.
    grid : int
        Points per parameter for ``"multimodel"`` (endpoints included).
    seed : int
        Seed of the scrambled Sobol sequence.

    Returns
    -------
    CharacterizedModel
        An UncertainLinearModel (vertices, W_d = diag(bounds), θ box) with the symbolic
        A(θ), B(θ), the rest, the bound's maximizing (x, θ) per channel, and Lemma 1's
        :class:`Perturbations`.

    Raises
    ------
    InvalidInput
        A region that does not contain x_s, bad shapes, an unknown method or parametrization,
        a rest that is not finite in the region.
    InvalidModel
        ``method="affine"`` when A(θ) or B(θ) is not affine in θ (the message names the
        entries and offers ``"overbound"`` / ``"multimodel"``); a model without uncertain
        parameters.
    """
    from .iolin import IOLinearization

    if not isinstance(lin, IOLinearization):
        raise InvalidInput(f"lin must be an IOLinearization (Model.io_linearize), got {type(lin).__name__}")
    op = op if op is not None else lin.op
    if op is None:
        raise InvalidInput("an operating point is needed: pass op (see Model.steady_state)")
    M = lin.model
    n, m, r = M.n, M.m, lin.r
    x_s = np.asarray(op.x, dtype=float).reshape(-1)
    if x_s.shape != (n,):
        raise InvalidInput(f"op.x must have {n} entries, got {x_s.size}")
    if method not in ("auto", "affine", "overbound", "multimodel"):
        raise InvalidInput(f"method must be 'auto', 'affine', 'overbound' or 'multimodel', got {method!r}")
    if M.p == 0:
        raise InvalidModel("the model has no uncertain parameters: there is nothing to characterize (Lemma 1)")
    if isinstance(samples, bool) or int(samples) < 1 or int(starts) < 0 or int(grid) < 2:
        raise InvalidInput("samples must be ≥ 1, starts ≥ 0 and grid ≥ 2")
    if not (math.isfinite(float(W_d_margin)) and float(W_d_margin) >= 0):
        raise InvalidInput(f"W_d_margin must be finite and ≥ 0, got {W_d_margin!r}")
    box_x = _region(M, op, region)
    vb = None
    if v_bound is not None:
        vb = np.broadcast_to(np.asarray(v_bound, dtype=float), (m,)).copy()
        if not np.all(np.isfinite(vb)) or np.any(vb < 0):
            raise InvalidInput(f"v_bound must be finite and ≥ 0, got {v_bound!r}")
    thetas, p_subs, Theta, theta_names = _theta_setup(M, parametrization)
    kinds = _kinds(M, parametrization)
    param_out: Any = kinds[0] if len(set(kinds)) == 1 else {s.name: k for s, k in zip(M.parameters, kinds)}
    P = perturbations(lin)
    notes: list[str] = []
    op_theta = getattr(op, "theta", None) or {}
    off = {k: v for k, v in op_theta.items() if k in {s.name for s in M.parameters}
           and not math.isclose(v, M.parameters[M.parameter(k)].nominal, rel_tol=1e-12, abs_tol=0.0)}
    if off:
        notes.append(f"op is a steady state at non-nominal {off}; the expansion is about it all the same")
    if any(e != 0 for e in P.chain_input):
        notes.append(
            "L_δg L_fo^(i−1) h ≠ 0 on a chain row (Lemma 1 assumes the relative degrees hold for every θ): "
            "carried into B(θ) and the input rest"
        )

    # --- Lemma 2 -------------------------------------------------------------------------
    states = list(M.states)
    csubs = {s: sp.Float(v) for s, v in M.constants.items()}
    xsubs = {s: sp.Float(v) for s, v in zip(states, x_s)}
    drift = sp.Matrix(P.drift).subs(csubs).subs(p_subs)
    Gamma = sp.Matrix(P.input).subs(csubs).subs(p_subs)
    # ∂Δ/∂z at (z_s, η_s): ∂Δ/∂x · ∂x/∂(z, η)[:, :r], the latter numeric at x_s.
    Tx = lin.transform_jacobian(x_s)
    dxdz = np.linalg.inv(Tx)[:, :r]
    Jx = drift.jacobian(states).subs(xsubs)
    delta = sp.Matrix(Jx) * sp.Matrix(dxdz.tolist())
    delta = delta.applyfunc(lambda e: sp.expand(e))
    Gamma_s = Gamma.subs(xsubs).applyfunc(lambda e: sp.expand(e))
    F = sp.Matrix(lin.F.tolist())
    Bo = sp.Matrix(lin.B.tolist())
    A_theta = sp.ImmutableMatrix(F + delta)
    B_theta = sp.ImmutableMatrix(Bo + Gamma_s)

    # --- affine extraction (eq. 37) ------------------------------------------------------
    p = len(thetas)
    A0 = np.zeros((r, r)); Ak = [np.zeros((r, r)) for _ in range(p)]
    B0 = np.zeros((r, m)); Bk = [np.zeros((r, m)) for _ in range(p)]
    nonlin: dict[sp.Expr, list[tuple[str, int, int, float]]] = {}
    for label, Msym, Z0, Zk in (("A", A_theta, A0, Ak), ("B", B_theta, B0, Bk)):
        for i in range(Msym.shape[0]):
            for j in range(Msym.shape[1]):
                c, a, rest_terms = _split_affine(Msym[i, j], thetas)
                Z0[i, j] = c
                for kk in range(p):
                    Zk[kk][i, j] = a[kk]
                for coeff, phi in rest_terms:
                    nonlin.setdefault(phi, []).append((label, i, j, coeff))
    affine = not nonlin
    nonaffine = tuple(
        f"{lab}[{i}, {j}] has {coeff:.6g}·{phi}" for phi, uses in nonlin.items() for (lab, i, j, coeff) in uses
    )
    if not affine:
        msg = (
            "A(θ), B(θ) are not affine in θ (" + "; ".join(nonaffine[:4]) + ("; …" if len(nonaffine) > 4 else "")
            + f") with the {param_out} parametrization, so the box vertices do not bound them (eq. 37)"
        )
        if method == "affine":
            raise InvalidModel(
                msg + ". Use method='overbound' (each nonlinear function of θ becomes a parameter with its range: "
                "a guaranteed, larger polytope) or method='multimodel' (models at the corners and a grid: a sampled "
                "hull), or another parametrization"
            )
        if method == "auto":
            method = "overbound"
            warnings.warn(msg + "; overbounding them (method='overbound')", CharacterizationWarning, stacklevel=2)
            notes.append(msg + "; overbounded")
    elif method == "auto":
        method = "affine"

    psi: list[tuple[str, sp.Expr, tuple[float, float]]] = []
    if method == "affine" or method == "overbound":
        ext_box = [tuple(b) for b in Theta]
        names = list(theta_names)
        A_list, B_list = list(Ak), list(Bk)
        for q, (phi, uses) in enumerate(nonlin.items()):
            lo, hi = _range_over_box(phi, thetas, Theta, seed + q)
            name = f"psi{q + 1}"
            psi.append((name, phi, (lo, hi)))
            Aq, Bq = np.zeros((r, r)), np.zeros((r, m))
            for lab, i, j, coeff in uses:
                (Aq if lab == "A" else Bq)[i, j] += coeff
            A_list.append(Aq); B_list.append(Bq)
            ext_box.append((lo, hi)); names.append(name)
        if psi:
            notes.append(
                "overbound: the ψ ranges are computed numerically (samples and local optimization over Θ); "
                f"{2 ** len(ext_box)} vertices instead of {2 ** p}"
            )
        verts_A, verts_B = [], []
        for corner in itertools.product(*ext_box):
            verts_A.append(A0 + sum((t * a for t, a in zip(corner, A_list)), np.zeros((r, r))))
            verts_B.append(B0 + sum((t * b for t, b in zip(corner, B_list)), np.zeros((r, m))))
        theta_box = np.array(ext_box, dtype=float)
        A0_out, Ak_out, B0_out, Bk_out = A0, tuple(A_list), B0, tuple(B_list)
    else:  # multimodel
        fA, fB = _lambdify_theta(A_theta, thetas), _lambdify_theta(B_theta, thetas)
        axes = [np.linspace(lo, hi, int(grid)) for lo, hi in Theta]
        pts = np.array(list(itertools.product(*axes)), dtype=float)
        verts_A = [fA(t) for t in pts]
        verts_B = [fB(t) for t in pts]
        theta_box = None
        names = []
        A0_out = B0_out = None  # type: ignore[assignment]
        Ak_out = Bk_out = ()
        note = (
            f"multimodel: {len(pts)} models at the corners of Θ and a {grid}^{p} grid; their hull is sampled, "
            f"not guaranteed to contain every A(θ), B(θ)"
        )
        warnings.warn(note, CharacterizationWarning, stacklevel=2)
        notes.append(note)

    # --- the rest (eq. 33) ---------------------------------------------------------------
    vs = sp.Matrix(sp.symbols(f"v1:{m + 1}"))
    zs_num = lin.z_at(x_s)
    z = sp.Matrix(lin.z_flat).subs(csubs)
    zbar = z - sp.Matrix([sp.Float(v) for v in zs_num])
    Fzs = F * sp.Matrix([sp.Float(v) for v in zs_num])
    rest = drift + Fzs - sp.Matrix(delta) * zbar + (Gamma - Gamma_s) * vs
    rest = sp.ImmutableMatrix(rest)
    rest_constant = sp.ImmutableMatrix((drift.subs(xsubs) + Fzs).applyfunc(sp.expand))

    rest_fn = sp.lambdify([states, list(thetas), list(vs)], list(rest), "numpy", cse=True)
    argmax: list[dict[str, Any]] = []
    if W_d is None:
        bounds, argmax, input_bound = _w_d(rest_fn, r, m, box_x, Theta, vb, int(samples), int(seed), int(starts))
        bounds = bounds * (1.0 + float(W_d_margin))
        Wd = np.diag(bounds)
        W_d_bound: np.ndarray | None = bounds
        notes.append(
            f"W_d: the largest |d_i| found by {2 ** max(int(math.ceil(math.log2(max(int(samples), 2)))), 1)} Sobol "
            f"samples of region × Θ and {int(starts)} local maximizations per channel"
            + (f", times 1 + {float(W_d_margin):g}" if W_d_margin else " (no margin)")
        )
    else:
        Wd_arr = np.asarray(W_d, dtype=float)
        Wd = np.diag(Wd_arr) if Wd_arr.ndim == 1 else Wd_arr
        if Wd.ndim != 2 or Wd.shape[0] != r or not np.all(np.isfinite(Wd)):
            raise InvalidInput(f"W_d must be (r,) or (r, n_d) with r = {r} and finite, got shape {Wd_arr.shape}")
        W_d_bound = None
        input_bound = None
        notes.append("W_d given by the user (the rest was not sampled)")

    base = UncertainLinearModel.from_vertices(
        verts_A, verts_B, W_d=Wd, theta_box=theta_box, parameter_names=names if theta_box is not None else None
    )
    return CharacterizedModel(
        A_vertices=base.A_vertices,
        B_vertices=base.B_vertices,
        W_d=base.W_d,
        theta_box=base.theta_box,
        parameter_names=base.parameter_names,
        lin=lin,
        op=op,
        perturbations=P,
        method=method,
        parametrization=param_out,
        theta=tuple(thetas),
        Theta=Theta,
        A_theta=A_theta,
        B_theta=B_theta,
        affine=affine,
        nonaffine=nonaffine,
        A0=A0_out,
        A_k=Ak_out,
        B0=B0_out,
        B_k=Bk_out,
        psi=tuple(psi),
        rest=rest,
        rest_constant=rest_constant,
        region=box_x,
        W_d_bound=W_d_bound,
        W_d_argmax=tuple(argmax),
        input_rest_bound=input_bound,
        v_bound=vb,
        notes=tuple(notes),
        _zs=zs_num,
    )
