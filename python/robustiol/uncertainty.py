"""Uncertainty characterization, Lemma 2 (paper §3, eqs. 23–37): what the nominal loop leaves, as a polytope.

Lemma 1 (:mod:`robustiol.perturbations`) gives the exact perturbed z-subsystem
ż = F z + B_o v + Δ(x, θ) + Γ(x, θ) v (eq. 22). Lemma 2 splits it about the operating point: the
first-order part in z (η held at η_s, eqs. 27–28) and Γ at x_s (eq. 29) give

    ż − z_s' = A(θ) (z − z_s) + B(θ) v + d(x, θ, v),     A(θ) = F + δ(θ),  B(θ) = B_o + Γ(x_s, θ)

(eqs. 30, 32, 53); the rest d (eq. 33) — the higher-order terms, the constant term Δ(x_s, θ)
and the input rest (Γ(x, θ) − Γ(x_s, θ)) v — is bounded component-wise over a region
(eq. 34) to give W_d. :func:`characterize` returns a :class:`CharacterizedModel`, an
:class:`~robustiol.polytope.UncertainLinearModel` (so :func:`robustiol.synthesize` takes it
as is) that also carries the symbolic A(θ), B(θ), the rest, and the points that attain W_d.

θ are the coordinates of :class:`robustiol.parameters.Coordinates` (relative, eq. 67, or
absolute, per parameter). When A(θ), B(θ) are affine in them (eq. 37) the 2^p box vertices are
exact. When they are not (an uncertain activation energy puts θ inside an exponential),
``method="overbound"`` makes each nonlinear function ψ_j(θ) a parameter of its own with its
range over Θ — the polytope then contains every A(θ), B(θ) — and ``method="multimodel"`` takes
the models at the box corners and a grid, whose hull is sampled, not guaranteed.

The ψ ranges and W_d are **certified** by default (``bound="certified"``: branch and bound on
interval arithmetic, :mod:`robustiol.bounds`), so the polytope contains every A(θ), B(θ) and
W_d bounds the rest over the region from above; ``bound="sampled"`` gives the older estimates
(the largest values found by sampling, which approach the supremum from below).
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import sympy as sp

from .bounds import BOUND_MAX_BOXES, BOUND_REL_TOL, certified_range, certified_rest_bound, range_over_box, rest_bound
from . import checks
from .errors import InvalidInput, InvalidModel
from .assumptions import zero_dynamics_at_corners
from .iolin import IOLinearization, require_minimum_phase
from .operating_point import OperatingPoint
from .parameters import Coordinates
from .perturbations import Perturbations, perturbations
from .progress import Progress
from .polytope import MAX_VERTICES, UncertainLinearModel, check_vertex_count, synthesis_cost

__all__ = [
    "Perturbations",
    "perturbations",
    "UncertainLinearModel",
    "CharacterizedModel",
    "CharacterizationWarning",
    "BoxModels",
    "characterize",
    "METHODS",
]

#: The ways :func:`characterize` turns A(θ), B(θ) into vertices.
METHODS: tuple[str, ...] = ("auto", "affine", "overbound", "multimodel")


#: How :func:`characterize` computes Lemma 2.
LEMMA2_PATHS: tuple[str, ...] = ("auto", "symbolic", "numeric")

#: Terms of A(θ), B(θ) smaller than this times their matrix's scale over Θ are float noise.
NOISE_TOL = 1e-12


class CharacterizationWarning(UserWarning):
    """A characterization result that holds with a caveat (non-affine θ, a sampled hull)."""


# ============================================================================= helpers


def _region(model: Any, op: OperatingPoint, region: Any) -> np.ndarray:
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


def _split_affine(e: sp.Expr, thetas: Sequence[sp.Symbol]) -> tuple[float, list[float], list[tuple[float, sp.Expr]]]:
    """e(θ) = c + Σ a_k θ_k + Σ b_j φ_j(θ): the affine part and the nonlinear terms.

    Constant factors are evaluated before a term is classified, so an exact sqrt(2)·θ or
    cos(π/6)·θ is affine, and terms that differ only in such a factor are one φ_j."""
    e = sp.expand(e)
    tset = set(thetas)
    index = {t: k for k, t in enumerate(thetas)}
    c = 0.0
    a = [0.0] * len(thetas)
    rest: dict[sp.Expr, float] = {}
    for t in sp.Add.make_args(e):
        if not (t.free_symbols & tset):
            c += complex(sp.N(t)).real
            continue
        num, phi = t.as_independent(*thetas, as_Add=False)
        coeff = complex(sp.N(num)).real
        if phi in tset:
            a[index[phi]] += coeff
        else:
            rest[phi] = rest.get(phi, 0.0) + coeff
    return c, a, [(b, phi) for phi, b in rest.items() if b != 0.0]


def _input_symbols(model: Any, taken: Sequence[str] = ()) -> tuple[sp.Symbol, ...]:
    """The outer-loop inputs v_1 … v_m as symbols that no symbol of the model (nor ``taken``)
    already names: ``v1``, ``v2``, … unless the model uses those (a state ``v1``, a velocity),
    then with underscores appended."""
    used = {s.name for s in (*model.states, *model.inputs, *model.parameters, *model.constants)} | set(taken)
    out = []
    for j in range(1, model.m + 1):
        name = f"v{j}"
        while name in used:
            name += "_"
        used.add(name)
        out.append(sp.Symbol(name))
    return tuple(out)


def _lambdify_theta(exprs: sp.MatrixBase, thetas: Sequence[sp.Symbol]) -> Callable[[np.ndarray], np.ndarray]:
    raw = sp.lambdify([list(thetas)], exprs, "numpy", cse=True)
    shape = exprs.shape

    def fn(th: Any) -> np.ndarray:
        return np.asarray(raw(np.asarray(th, dtype=float).reshape(-1)), dtype=float).reshape(shape)

    return fn


# ============================================================================= the result


@dataclass(frozen=True, eq=False, repr=False)
class CharacterizedModel(UncertainLinearModel):
    """The uncertain linear z-subsystem of Lemma 2 (eq. 35) for a nonlinear model.

    An :class:`~robustiol.polytope.UncertainLinearModel` (vertices, W_d, θ box — what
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
    coordinates : Coordinates
        The map between θ and the physical parameters (:mod:`robustiol.parameters`).
    theta : tuple of Symbol
        θ_1 … θ_p (``theta_<parameter>``).
    Theta : (p, 2) ndarray
        The box Θ in θ. (``theta_box`` is Θ for ``"affine"``, the box of (θ, ψ) for
        ``"overbound"``, and None for ``"multimodel"``.)
    A_theta, B_theta : sympy Matrix (r, r), (r, m), or None
        A(θ) = F + δ(θ) (eqs. 27–28, 53) and B(θ) = B_o + Γ(x_s, θ) (eqs. 29, 32), exact; None
        for the numeric Lemma 2 (then :meth:`A`, :meth:`B` evaluate them from the tape).
    lemma2 : str
        ``"symbolic"`` or ``"numeric"``: how Lemma 2 was computed (see :func:`characterize`).
    box_models : BoxModels or None
        For ``"multimodel"``: the models over all of Θ that :func:`robustiol.synthesize` checks
        a design on the grid at afterwards (the overbound's vertices — certified — or samples).
    affine : bool
        Whether A(θ), B(θ) are affine in θ.
    nonaffine : tuple of str
        The entries that are not (e.g. ``"A[0, 1]"``) with their nonlinear functions.
    A0, A_k, B0, B_k : ndarray, tuple of ndarrays
        A(θ) = A0 + Σ θ_k A_k, B likewise (eq. 37) — for ``"overbound"`` over the extended
        parameters (θ, ψ); None for ``"multimodel"``.
    psi : tuple of (str, sympy Expr, (float, float))
        The overbounding parameters ψ_j = φ_j(θ) and their ranges over Θ (certified with
        ``bound="certified"``, else estimates).
    rest : (r, 1) sympy Matrix or None
        (None for the numeric Lemma 2: :meth:`rest_at` evaluates it from the tape.) The higher-order rest d(x, θ, v) = ż − A(θ)(z − z_s) − B(θ) v (eq. 33), in the states,
        θ and the outer-loop inputs :attr:`v_symbols`, constants as numbers.
    v_symbols : tuple of m Symbol
        The symbols of v in :attr:`rest` (``v1 … vm``, with underscores appended where the
        model already uses those names).
    rest_constant : (r, 1) sympy Matrix
        d at x = x_s, v = 0: Δ(x_s, θ), nonzero under mismatch (the offset a pure state
        feedback leaves).
    region : (n, 2) ndarray
        The box in x that W_d bounds the rest over.
    W_d_bound : (r,) ndarray
        The bound on max over region × Θ of |d_i| (with ``v_bound``: for every |v_k| ≤
        v_bound_k) that W_d holds (times 1 + ``W_d_margin``): certified (``bound="certified"``,
        never below the supremum) or an estimate (``"sampled"``, from below); None when the
        user passed W_d.
    W_d_found : (r,) ndarray or None
        The largest |d_i| actually reached at points of region × Θ (a lower bound of the
        supremum); W_d_bound / W_d_found ≥ 1 shows how tight a certified bound is.
    bound : str
        ``"certified"``, ``"sampled"`` or ``"user"``: what W_d_bound (and the ψ ranges) are.
    W_d_argmax : tuple of dict
        Per channel: ``{"x": (n,) array, "theta": (p,) array, "v": (m,) array, "value": float}``
        where the largest |d_i| was found (v is 0 without ``v_bound``; ``value`` is before
        ``W_d_margin``); empty when the user passed W_d.
    input_rest_bound : (r, m) ndarray
        max over region × Θ of |Γ(x, θ) − Γ(x_s, θ)|, what multiplies v in the rest (certified
        or an estimate, as ``bound``).
    v_bound : (m,) ndarray or None
    notes : tuple of str
        Caveats (a sampled hull, a non-affine θ, a user-given W_d).
    """

    lin: Any = None
    op: Any = None
    perturbations: Any = None
    method: str = "affine"
    parametrization: Any = "relative"
    coordinates: Any = None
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
    v_symbols: tuple = ()
    rest_constant: Any = None
    region: Any = None
    W_d_bound: Any = None
    W_d_found: Any = None
    bound: str = "certified"
    W_d_argmax: tuple = ()
    input_rest_bound: Any = None
    v_bound: Any = None
    notes: tuple = ()
    lemma2: str = "symbolic"
    box_models: Any = None
    _numeric: Any = None
    _fns: dict = field(default_factory=dict, repr=False)
    _zs: Any = None

    # ----------------------------------------------------------------- plain data
    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_fns"] = {}
        return d

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    @property
    def polytope(self) -> UncertainLinearModel:
        """The polytope alone (vertices, W_d and the box of its own coordinates: θ for
        ``"affine"``, (θ, ψ) for ``"overbound"``, vertex weights for ``"multimodel"``), whose
        :meth:`~robustiol.polytope.UncertainLinearModel.A` interpolates between the vertices."""
        return UncertainLinearModel(self.A_vertices, self.B_vertices, self.W_d, self.theta_box, self.parameter_names)

    # ----------------------------------------------------------------- θ
    def _check_theta(self, theta: Any) -> np.ndarray:
        box = np.asarray(self.Theta, dtype=float)
        p = box.shape[0]
        names = self.coordinates.names
        if isinstance(theta, Mapping):
            th = np.array([float(theta.get(nm, theta.get(s, 0.0))) for nm, s in zip(names, self.theta)])
        else:
            th = np.atleast_1d(np.asarray(theta, dtype=float)).reshape(-1)
        if th.shape != (p,) or not np.all(np.isfinite(th)):
            hint = (
                "; the polytope's own coordinates (θ, ψ) or vertex weights go to .polytope.A(...)"
                if self.method != "affine" else ""
            )
            raise InvalidInput(f"theta must be {p} finite numbers ({list(names)}), got {theta!r}{hint}")
        tol = 1e-12 * np.maximum(1.0, np.abs(box))
        out = np.nonzero((th < box[:, 0] - tol[:, 0]) | (th > box[:, 1] + tol[:, 1]))[0]
        if out.size:
            i = int(out[0])
            raise InvalidInput(
                f"theta: {names[i]} = {th[i]:g} is outside Θ = [{box[i, 0]:g}, {box[i, 1]:g}]"
                f" ({self.coordinates.kind(i)} parametrization)"
            )
        return th

    def polytope_coordinates(self, theta: Any) -> np.ndarray:
        """Where θ lies in the polytope's own coordinates (``.polytope.A`` takes them): per
        generator, θ_k itself or the value of its function ψ(θ) (:attr:`psi`). With these,
        ``self.polytope.A(self.polytope_coordinates(θ))`` is A(θ).

        Raises
        ------
        InvalidInput
            For ``"multimodel"`` (its coordinates are vertex weights, not functions of θ).
        """
        th = self._check_theta(theta)
        if self.method == "multimodel" or self.theta_box is None:
            raise InvalidInput("a 'multimodel' characterization has no polytope coordinates of θ (only vertex weights)")
        values = dict(zip(self.coordinates.names, th))
        psi = {name: expr for name, expr, _ in self.psi}
        subs = dict(zip(self.theta, th))
        return np.array([values[nm] if nm in values else float(sp.sympify(psi[nm]).subs(subs))
                         for nm in self.parameter_names], dtype=float)

    def theta_of(self, parameters: Any) -> np.ndarray:
        """θ for physical parameter values (a mapping parameter → value, others nominal, or a
        (p,) array): :meth:`robustiol.parameters.Coordinates.to_theta`."""
        return self.coordinates.to_theta(parameters)

    def parameters_of(self, theta: Any) -> dict[str, float]:
        """Physical parameter values {name: value} for θ:
        :meth:`robustiol.parameters.Coordinates.to_physical`."""
        values = self.coordinates.to_physical(theta)
        return {name: float(v) for name, v in zip(self.coordinates.space.names, values)}

    def _fn(self, key: str) -> Callable[..., Any]:
        if key not in self._fns and self._numeric is not None:
            num = self._numeric
            self._fns["A"] = lambda th: num.AB(th)[0][0]
            self._fns["B"] = lambda th: num.AB(th)[1][0]
            self._fns["rest"] = num.rest_fn
        if key not in self._fns:
            if key == "A":
                self._fns[key] = _lambdify_theta(self.A_theta, self.theta)
            elif key == "B":
                self._fns[key] = _lambdify_theta(self.B_theta, self.theta)
            elif key == "rest":
                M = self.lin.model
                vs = list(self.v_symbols) or list(_input_symbols(M, [s.name for s in self.theta]))
                self._fns[key] = sp.lambdify([list(M.states), list(self.theta), vs], list(self.rest), "numpy", cse=True)
            else:  # pragma: no cover
                raise KeyError(key)
        return self._fns[key]

    def A(self, theta: Any) -> np.ndarray:
        """A(θ) (eq. 53), an (r, r) array: the exact first-order A(θ), which the vertices' hull
        contains for ``"affine"`` (and for ``"overbound"`` where the ψ ranges hold).

        Parameters
        ----------
        theta : (p,) array_like or mapping θ name (or Symbol) → value
            θ in the characterization's coordinates (:attr:`coordinates`; use
            :meth:`theta_of` for physical values). For the polytope's own coordinates use
            ``.polytope.A(...)``.

        Raises
        ------
        InvalidInput
            θ outside Θ, or of the wrong length.
        """
        return self._fn("A")(self._check_theta(theta))

    def B(self, theta: Any) -> np.ndarray:
        """B(θ) (eq. 32), an (r, m) array; θ as in :meth:`A`."""
        return self._fn("B")(self._check_theta(theta))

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
        names = self.coordinates.names
        box = np.asarray(self.Theta)
        lines.append(
            "  θ: "
            + ", ".join(
                f"{nm} ∈ [{lo:.6g}, {hi:.6g}] ({self.coordinates.kind(k)})"
                for k, (nm, (lo, hi)) in enumerate(zip(names, box))
            )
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
        if self.rest_constant is not None:
            lines.append("  higher-order rest at x_s, v = 0 (the constant term): "
                         + ", ".join(str(sp.N(e, 6)) for e in self.rest_constant))
        else:
            lines.append(f"  Lemma 2 evaluated numerically from the tape (lemma2={self.lemma2!r}); the rest: rest_at(x, θ, v)")
        states = [s.name for s in M.states]
        lines.append(
            "  region: " + ", ".join(f"{s} ∈ [{lo:.6g}, {hi:.6g}]" for s, (lo, hi) in zip(states, self.region))
        )
        if self.W_d_bound is not None:
            kind = {"certified": "certified upper bound", "sampled": "estimate from samples"}.get(self.bound, self.bound)
            found = ""
            if self.W_d_found is not None:
                found = f"; largest found at points diag({', '.join(f'{w:.6g}' for w in self.W_d_found)})"
            lines.append(f"  W_d = diag({', '.join(f'{w:.6g}' for w in self.W_d_bound)}) ({kind}{found})")
        else:
            lines.append(f"  W_d =\n{_fmt(self.W_d)}")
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
        box = ", ".join(
            f"{nm} ∈ [{lo:.4g}, {hi:.4g}]" for nm, (lo, hi) in zip(self.coordinates.names, np.asarray(self.Theta))
        )
        return (
            f"CharacterizedModel{name}(method={self.method!r}, n={self.n}, m={self.m}, "
            f"vertices={self.n_vertices}, {box})"
        )


def _fmt(A: np.ndarray) -> str:
    text = np.array2string(np.asarray(A), precision=6, max_line_width=110)
    return "\n".join("    " + line for line in text.splitlines())


# ============================================================================= Lemma 2, step by step


@dataclass
class _FirstOrder:
    """Lemma 2's expansion about x_s in the coordinates θ (eqs. 27–32)."""

    drift: sp.Matrix  # Δ(x, θ), constants substituted
    Gamma: sp.Matrix  # Γ(x, θ)
    delta: sp.Matrix  # ∂Δ/∂z at (z_s, η_s), in θ
    Gamma_s: sp.Matrix  # Γ(x_s, θ)
    A_theta: sp.ImmutableMatrix  # F + δ(θ)
    B_theta: sp.ImmutableMatrix  # B_o + Γ(x_s, θ)


def _first_order(lin: IOLinearization, P: Perturbations, coords: Coordinates, x_s: np.ndarray) -> _FirstOrder:
    M = lin.model
    r = lin.r
    states = list(M.states)
    csubs = {s: sp.Float(v) for s, v in M.constants.items()}
    xsubs = {s: sp.Float(v) for s, v in zip(states, x_s)}
    p_subs = coords.substitution()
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
    return _FirstOrder(drift, Gamma, delta, Gamma_s, sp.ImmutableMatrix(F + delta), sp.ImmutableMatrix(Bo + Gamma_s))


#: Lemma 2 is done numerically (:class:`_NumericLemma2`) when Lemma 1's Δ(x, θ) and Γ(x, θ) together
#: have more nodes than this (``lemma2="auto"``; :func:`_n_ops`): expanding large rational
#: expressions symbolically is what hung on robot models. The CSTR has 44, the quadruple tank 40,
#: the ten-state test model 310, the two-link arm 5273 (6362 with a simplified inertia inverse).
LEMMA2_SYMBOLIC_OPS = 2000

#: A(θ), B(θ) evaluated from the tape count as affine in θ when an affine fit through the corners
#: and interior samples of Θ reproduces every sample to this relative accuracy.
AFFINE_FIT_TOL = 1e-9


def _n_ops(exprs: Sequence[sp.Expr]) -> int:
    """The number of nodes of the expressions' trees (a shared subtree counted at each use)."""
    return sum(sum(1 for _ in sp.preorder_traversal(e)) for e in exprs)


class _NumericLemma2:
    """Lemma 2 from the compiled tape (eqs. 27–33), with no symbolic expansion.

    One tape evaluates Lemma 1's Δ(x, θ) and Γ(x, θ) (in the states and θ); forward-mode
    automatic differentiation (:meth:`robustiol.compile.Tape.jacobian`) gives ∂Δ/∂x at
    (x_s, θ), so that

        A(θ) = F + ∂Δ/∂x(x_s, θ) · ∂x/∂(z, η)[:, :r],     B(θ) = B_o + Γ(x_s, θ)    (eqs. 28–32)

    to rounding, at any θ; and the rest d(x, θ, v) of eq. 33 is evaluated from the same tape and
    the tape of z(x)."""

    def __init__(self, lin: IOLinearization, P: Perturbations, coords: Coordinates, x_s: np.ndarray):
        from .compile import compile_tape

        M = lin.model
        self.n, self.m, self.r, self.p = M.n, M.m, lin.r, len(coords.symbols)
        csubs = {s: sp.Float(v) for s, v in M.constants.items()}
        p_subs = coords.substitution()
        drift = [sp.sympify(e).subs(csubs).subs(p_subs) for e in P.drift]
        Gamma = [sp.sympify(e).subs(csubs).subs(p_subs) for e in sp.Matrix(P.input)]
        slots = [*M.states, *coords.symbols]
        self.tape = compile_tape(drift + Gamma, slots)
        self.z_tape = compile_tape([sp.sympify(e).subs(csubs) for e in lin.z_flat], list(M.states))
        self.x_s = np.asarray(x_s, dtype=float)
        self.dxdz = np.linalg.inv(lin.transform_jacobian(x_s))[:, :self.r]
        self.F, self.Bo = np.asarray(lin.F, dtype=float), np.asarray(lin.B, dtype=float)
        self.z_s = self.z_tape.evaluate(self.x_s)

    def _at(self, X: np.ndarray, TH: np.ndarray, derivative: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        N, r, m = X.shape[0], self.r, self.m
        rows = np.ascontiguousarray(np.hstack([X, TH]))
        if derivative:
            vals, J = self.tape.jacobian(rows, list(range(self.n)))
            Jx: np.ndarray | None = J[:, :r, :]
        else:
            vals, Jx = self.tape.evaluate(rows), None
        return vals[:, :r], vals[:, r:].reshape(N, r, m), Jx

    def AB(self, TH: Any) -> tuple[np.ndarray, np.ndarray]:
        """A(θ) (N, r, r) and B(θ) (N, r, m) at the rows of TH (N, p)."""
        TH = np.atleast_2d(np.asarray(TH, dtype=float)).reshape(-1, self.p)
        X = np.broadcast_to(self.x_s, (TH.shape[0], self.n))
        _, G, Jx = self._at(X, TH, True)
        assert Jx is not None
        return self.F[None] + Jx @ self.dxdz, self.Bo[None] + G

    def rest(self, X: Any, TH: Any, V: Any) -> np.ndarray:
        """d(x, θ, v) = Δ(x, θ) + F z_s − δ(θ)(z(x) − z_s) + (Γ(x, θ) − Γ(x_s, θ)) v (eq. 33) at
        the rows of X (N, n), TH (N, p), V (N, m) → (N, r)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        N = X.shape[0]
        TH = np.ascontiguousarray(np.broadcast_to(np.atleast_2d(np.asarray(TH, dtype=float)), (N, self.p)))
        V = np.broadcast_to(np.atleast_2d(np.asarray(V, dtype=float)), (N, self.m))
        drift, G, _ = self._at(X, TH, False)
        _, Gs, Jx = self._at(np.broadcast_to(self.x_s, (N, self.n)), TH, True)
        assert Jx is not None
        delta = Jx @ self.dxdz  # (N, r, r)
        zbar = self.z_tape.evaluate(np.ascontiguousarray(X)) - self.z_s[None, :]
        return (drift + (self.F @ self.z_s)[None, :] - np.einsum("nij,nj->ni", delta, zbar)
                + np.einsum("nij,nj->ni", G - Gs, V))

    def rest_fn(self, X: np.ndarray, TH: np.ndarray, vs: Sequence[np.ndarray]) -> list[np.ndarray]:
        """:meth:`rest` in the calling convention of :func:`robustiol.bounds.rest_bound`
        (x (n, N), θ (p, N), m arrays of N → r arrays of N)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        N = X.shape[1]
        V = np.stack([np.broadcast_to(np.asarray(v, dtype=float), (N,)) for v in vs], axis=1) if len(vs) else np.zeros((N, 0))
        D = self.rest(X.T, np.asarray(TH, dtype=float).reshape(self.p, N).T, V)
        return [D[:, i] for i in range(self.r)]


def _numeric_affine(num: _NumericLemma2, Theta: np.ndarray, seed: int) -> tuple[_AffineSplit | None, float, int]:
    """A(θ), B(θ) from the tape judged affine or not: an affine least-squares fit through the
    corners of Θ (a Sobol set of 2^10 when p > 10), its centre and 64 Sobol points of its interior.

    Returns the split (A0, A_k, B0, B_k from the fit) when the fit reproduces every point to
    :data:`AFFINE_FIT_TOL` times the matrices' scale, else None; and the fit's relative
    residual and the number of points judged."""
    from scipy.stats import qmc

    p = Theta.shape[0]
    lo, hi = Theta[:, 0], Theta[:, 1]
    if p <= 10:
        corners = np.array(list(itertools.product(*Theta)), dtype=float)
    else:
        corners = lo + (hi - lo) * qmc.Sobol(p, scramble=True, seed=seed + 1).random_base2(10)
    inner = lo + (hi - lo) * qmc.Sobol(p, scramble=True, seed=seed).random_base2(6)
    pts = np.vstack([corners, Theta.mean(axis=1)[None, :], inner])
    A, B = num.AB(pts)
    Y = np.hstack([A.reshape(len(pts), -1), B.reshape(len(pts), -1)])
    design = np.hstack([np.ones((len(pts), 1)), pts])
    coef, *_ = np.linalg.lstsq(design, Y, rcond=None)
    scale = max(float(np.max(np.abs(Y))), np.finfo(float).tiny)
    resid = float(np.max(np.abs(design @ coef - Y))) / scale
    if resid > AFFINE_FIT_TOL:
        return None, resid, len(pts)
    r, m = num.r, num.m
    rr = r * r

    def mats(row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return row[:rr].reshape(r, r).copy(), row[rr:].reshape(r, m).copy()

    A0, B0 = mats(coef[0])
    ks = [mats(coef[1 + k]) for k in range(p)]
    return _AffineSplit(A0, [a for a, _ in ks], B0, [b for _, b in ks], {}), resid, len(pts)


@dataclass
class _AffineSplit:
    """A(θ) = A0 + Σ θ_k A_k + Σ_j c_j ψ_j(θ) (eq. 37 and its nonlinear rest), B likewise."""

    A0: np.ndarray
    Ak: list[np.ndarray]
    B0: np.ndarray
    Bk: list[np.ndarray]
    nonlin: dict[sp.Expr, list[tuple[str, int, int, float]]]
    pruned: list[tuple[str, float]] = field(default_factory=list)  # (the term, its size over Θ)
    judged_affine: bool | None = None  # the numeric Lemma 2's verdict (no ψ terms to look at)

    @property
    def affine(self) -> bool:
        return not self.nonlin if self.judged_affine is None else self.judged_affine

    def describe(self) -> tuple[str, ...]:
        return tuple(
            f"{lab}[{i}, {j}] has {coeff:.6g}·{phi}" for phi, uses in self.nonlin.items() for (lab, i, j, coeff) in uses
        )


def _affine_split(first: _FirstOrder, thetas: Sequence[sp.Symbol], r: int, m: int, Theta: np.ndarray,
                  noise_tol: float, progress: Any = None) -> _AffineSplit:
    p = len(thetas)
    A0 = np.zeros((r, r)); Ak = [np.zeros((r, r)) for _ in range(p)]
    B0 = np.zeros((r, m)); Bk = [np.zeros((r, m)) for _ in range(p)]
    terms: list[tuple[str, int, int, float, sp.Expr]] = []
    with Progress(progress, r * (r + m), unit="entry", desc="Lemma 2: A(θ), B(θ)") as bar:
        for label, Msym, Z0, Zk in (("A", first.A_theta, A0, Ak), ("B", first.B_theta, B0, Bk)):
            for i in range(Msym.shape[0]):
                for j in range(Msym.shape[1]):
                    c, a, rest_terms = _split_affine(Msym[i, j], thetas)
                    Z0[i, j] = c
                    for kk in range(p):
                        Zk[kk][i, j] = a[kk]
                    terms.extend((label, i, j, coeff, phi) for coeff, phi in rest_terms)
                    bar.step()
    # Float noise (a coefficient of 1e-28 from a cancellation in floating point) would become a
    # ψ parameter and double the vertices: terms whose largest size over Θ is below noise_tol
    # times their matrix's scale are dropped, and reported.
    theta_max = np.max(np.abs(Theta), axis=1) if p else np.zeros(0)
    corners = np.array(list(itertools.product(*Theta)) if p <= 10 else
                       np.random.default_rng(0).uniform(Theta[:, 0], Theta[:, 1], (1024, p)))
    pts = np.vstack([corners, np.zeros((1, p)), Theta.mean(axis=1)[None, :]]) if p else np.zeros((1, 0))
    size: dict[sp.Expr, float] = {}
    for *_, phi in terms:
        if phi not in size:
            with np.errstate(all="ignore"):
                vals = np.abs(np.asarray(sp.lambdify([list(thetas)], phi, "numpy")(pts.T), dtype=float))
            size[phi] = float(np.max(vals)) if np.all(np.isfinite(vals)) else math.inf
    scale = {}
    for label, Z0, Zk in (("A", A0, Ak), ("B", B0, Bk)):
        entry = np.abs(Z0) + sum((np.abs(Z) * t for Z, t in zip(Zk, theta_max)), np.zeros_like(Z0))
        for lab, i, j, coeff, phi in terms:
            if lab == label:
                entry[i, j] += abs(coeff) * size[phi]
        scale[label] = float(np.max(entry)) if entry.size else 0.0
    nonlin: dict[sp.Expr, list[tuple[str, int, int, float]]] = {}
    pruned: list[tuple[str, float]] = []
    for lab, i, j, coeff, phi in terms:
        magnitude = abs(coeff) * size[phi]
        if magnitude <= noise_tol * scale[lab]:
            pruned.append((f"{lab}[{i}, {j}]: {coeff:.3g}·{phi}", magnitude))
        else:
            nonlin.setdefault(phi, []).append((lab, i, j, coeff))
    for label, Zk in (("A", Ak), ("B", Bk)):
        for kk, (Z, t) in enumerate(zip(Zk, theta_max)):
            tiny = (np.abs(Z) * t <= noise_tol * scale[label]) & (Z != 0)
            for i, j in zip(*np.nonzero(tiny)):
                pruned.append((f"{label}[{i}, {j}]: {Z[i, j]:.3g}·{thetas[kk]}", float(abs(Z[i, j]) * t)))
            Z[tiny] = 0.0
    return _AffineSplit(A0, Ak, B0, Bk, nonlin, pruned)


@dataclass
class _Generator:
    """One direction of the polytope: A(θ), B(θ) ∋ A0 + Σ φ_g(θ) A_g over the generators g.

    ``expr`` is φ_g as a combination Σ c_i e_i of the parameters θ_k and the nonlinear functions
    ψ_j whose matrices are parallel (A_i, B_i = c_i (A_g, B_g)); ``theta`` is k when φ_g is θ_k
    itself (a coordinate of Θ, kept as is)."""

    A: np.ndarray
    B: np.ndarray
    expr: sp.Expr
    theta: int | None
    members: int
    linear: bool  # φ_g is linear in θ (no ψ among its members)


#: Generators whose matrices agree to this relative accuracy (after scaling) are parallel.
PARALLEL_TOL = 1e-12


def _generators(split: _AffineSplit, thetas: Sequence[sp.Symbol], r: int, m: int, with_psi: bool
                ) -> tuple[list[_Generator], list[str], int]:
    """The polytope's generators (vertex reduction): the directions θ_k A_k (and ψ_j A_j when
    ``with_psi``), with directions that are zero dropped and parallel ones merged into one
    generator φ = Σ c_i e_i — whose range over Θ is then that of one function, not a box of
    several. Returns the generators, the names of the parameters that do not enter A(θ), B(θ),
    and the number of directions before the reduction."""
    raw: list[tuple[np.ndarray, np.ndarray, sp.Expr, int | None, bool]] = [
        (split.Ak[k], split.Bk[k], thetas[k], k, True) for k in range(len(thetas))]
    if with_psi:
        for phi, uses in split.nonlin.items():
            Aq, Bq = np.zeros((r, r)), np.zeros((r, m))
            for lab, i, j, coeff in uses:
                (Aq if lab == "A" else Bq)[i, j] += coeff
            raw.append((Aq, Bq, phi, None, False))
    gens: list[_Generator] = []
    absent: list[str] = []
    for A, B, e, k, linear in raw:
        v = np.concatenate([A.ravel(), B.ravel()])
        big = float(np.max(np.abs(v))) if v.size else 0.0
        if big == 0.0:
            if k is not None:
                absent.append(str(thetas[k]))
            continue
        for g in gens:
            w = np.concatenate([g.A.ravel(), g.B.ravel()])
            i = int(np.argmax(np.abs(w)))
            c = v[i] / w[i]
            if np.max(np.abs(v - c * w)) <= PARALLEL_TOL * big:
                g.expr = g.expr + sp.Float(c) * e
                g.theta, g.members, g.linear = None, g.members + 1, g.linear and linear
                break
        else:
            gens.append(_Generator(A.copy(), B.copy(), e, k, 1, linear))
    gens.sort(key=lambda g: (g.theta is None, g.theta if g.theta is not None else 0))
    return gens, absent, len(raw)


def _box_vertices(split: _AffineSplit, gens: Sequence[_Generator], coords: Coordinates, Theta: np.ndarray, r: int,
                  m: int, seed: int, bound: str, bound_kw: dict[str, Any]) -> dict[str, Any]:
    """Vertices of A0 + Σ φ_g A_g over the corners of the generators' ranges: Θ_k for a plain
    θ_k, the exact interval of a linear combination of θ's, the certified (or sampled, as
    ``bound``) range of one that holds a ψ."""
    ext_box: list[tuple[float, float]] = []
    names: list[str] = []
    psi: list[tuple[str, sp.Expr, tuple[float, float]]] = []
    for g in gens:
        if g.theta is not None:
            ext_box.append((float(Theta[g.theta, 0]), float(Theta[g.theta, 1])))
            names.append(coords.names[g.theta])
            continue
        if g.linear:  # Σ c_k θ_k over the box: exact
            lo = hi = 0.0
            for k, t in enumerate(coords.symbols):
                c = float(sp.sympify(g.expr).coeff(t))
                lo += min(c * Theta[k, 0], c * Theta[k, 1])
                hi += max(c * Theta[k, 0], c * Theta[k, 1])
        elif bound == "certified":
            lo, hi, _ = certified_range(g.expr, coords.symbols, Theta, what=f"ψ = {g.expr}", **bound_kw)
        else:
            lo, hi = range_over_box(g.expr, coords.symbols, Theta, seed + len(psi))
        name = f"psi{len(psi) + 1}"
        psi.append((name, g.expr, (lo, hi)))
        ext_box.append((lo, hi)); names.append(name)
    A_list, B_list = [g.A for g in gens], [g.B for g in gens]
    verts_A, verts_B = [], []
    for corner in itertools.product(*ext_box):
        verts_A.append(split.A0 + sum((t * a for t, a in zip(corner, A_list)), np.zeros((r, r))))
        verts_B.append(split.B0 + sum((t * b for t, b in zip(corner, B_list)), np.zeros((r, m))))
    return dict(
        verts_A=verts_A, verts_B=verts_B, theta_box=np.array(ext_box, dtype=float).reshape(len(ext_box), 2),
        names=names, psi=psi, A0=split.A0, A_k=tuple(A_list), B0=split.B0, B_k=tuple(B_list),
    )


def _grid_for(p: int, r: int, m: int, max_vertices: int, seconds: float = 10.0) -> int:
    """Points per coordinate of a model grid whose synthesis is estimated at about ``seconds``
    (:func:`robustiol.polytope.synthesis_cost`) and that stays within ``max_vertices``: at least 2."""
    per_model, _ = synthesis_cost(1, r, m)
    n_models = max(2 ** max(p, 1), min(max_vertices, int(seconds / per_model)))
    return max(2, int(math.floor(n_models ** (1.0 / max(p, 1)) + 1e-9)))


def _grid_vertices(AB: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], Theta: np.ndarray, grid: int) -> dict[str, Any]:
    """The models A(θ), B(θ) (``AB``: (N, p) θ → (N, r, r), (N, r, m)) at a grid^p grid over Θ
    (corners included): a sampled hull."""
    axes = [np.linspace(lo, hi, int(grid)) for lo, hi in Theta]
    pts = np.array(list(itertools.product(*axes)), dtype=float)
    A, B = AB(pts)
    return dict(
        verts_A=list(A), verts_B=list(B), theta_box=None, names=[], psi=[],
        A0=None, A_k=(), B0=None, B_k=(), n_models=len(pts),
    )


def _symbolic_AB(first: _FirstOrder, coords: Coordinates) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    fA, fB = _lambdify_theta(first.A_theta, coords.symbols), _lambdify_theta(first.B_theta, coords.symbols)
    return lambda pts: (np.array([fA(t) for t in pts]), np.array([fB(t) for t in pts]))


#: A design on a grid of models is checked afterwards at the vertices of the overbound polytope
#: (the models that contain every A(θ), B(θ)) when there are at most this many; else at samples.
BOX_CHECK_MAX_VERTICES = 1 << 16
#: Sobol points of Θ (plus its corners, up to 2^10) for a sampled check of a grid design.
BOX_CHECK_SAMPLES = 4096


@dataclass(frozen=True, eq=False)
class BoxModels:
    """The models a design on a grid is checked at afterwards, over the whole box Θ.

    Attributes
    ----------
    A : (N, r, r) ndarray
    B : (N, r, m) ndarray
    kind : str
        ``"certified"``: the vertices of a polytope that contains every A(θ), B(θ) for θ in Θ
        (the overbound with certified ψ ranges, or the exact box vertices of an affine model),
        so a design whose certificate holds at all of them holds on all of Θ. ``"sampled"``:
        A(θ), B(θ) at N points of Θ (an estimate: nothing is said between them).
    description : str
        Where the models come from, for notes.
    """

    A: np.ndarray
    B: np.ndarray
    kind: str
    description: str

    @property
    def n_models(self) -> int:
        return int(self.A.shape[0])


def _box_models(split: _AffineSplit | None, coords: Coordinates, Theta: np.ndarray, r: int, m: int, seed: int,
                bound: str, bound_kw: dict[str, Any], AB: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]) -> BoxModels:
    """:class:`BoxModels` for a grid design: the overbound's (or the affine box's) vertices when
    they are few enough (:data:`BOX_CHECK_MAX_VERTICES`), else Sobol samples of Θ."""
    p = Theta.shape[0]
    if split is not None:
        gens, _, _ = _generators(split, coords.symbols, r, m, not split.affine)
        if 2 ** len(gens) <= BOX_CHECK_MAX_VERTICES:
            poly = _box_vertices(split, gens, coords, Theta, r, m, seed, bound, bound_kw)
            q = sum(not g.linear for g in gens)
            certified = bound == "certified" or q == 0
            what = (f"the 2^{len(gens)} box vertices of the affine A(θ), B(θ)" if split.affine else
                    f"the 2^{len(gens)} vertices of the overbound polytope ({len(split.nonlin)} functions ψ of θ, their "
                    "ranges " + ("certified)" if bound == "certified" else "estimated)"))
            return BoxModels(np.array(poly["verts_A"]), np.array(poly["verts_B"]),
                             "certified" if certified else "sampled", what)
    from scipy.stats import qmc

    lo, hi = Theta[:, 0], Theta[:, 1]
    pts = lo + (hi - lo) * qmc.Sobol(p, scramble=True, seed=seed + 7).random_base2(int(math.log2(BOX_CHECK_SAMPLES)))
    if p <= 10:
        pts = np.vstack([np.array(list(itertools.product(*Theta)), dtype=float), pts])
    A, B = AB(pts)
    return BoxModels(A, B, "sampled", f"A(θ), B(θ) at {len(pts)} points of Θ (its corners and a Sobol set)")


def _rest(lin: IOLinearization, first: _FirstOrder, coords: Coordinates, x_s: np.ndarray,
          v_symbols: Sequence[sp.Symbol]) -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix, np.ndarray]:
    """The rest d(x, θ, v) of eq. 33 (v as ``v_symbols``), its value at x_s, v = 0, and z_s."""
    M = lin.model
    csubs = {s: sp.Float(v) for s, v in M.constants.items()}
    xsubs = {s: sp.Float(v) for s, v in zip(M.states, x_s)}
    F = sp.Matrix(lin.F.tolist())
    vs = sp.Matrix(list(v_symbols))
    zs_num = lin.z_at(x_s)
    z = sp.Matrix(lin.z_flat).subs(csubs)
    zbar = z - sp.Matrix([sp.Float(v) for v in zs_num])
    Fzs = F * sp.Matrix([sp.Float(v) for v in zs_num])
    rest = first.drift + Fzs - sp.Matrix(first.delta) * zbar + (first.Gamma - first.Gamma_s) * vs
    rest_constant = sp.ImmutableMatrix((first.drift.subs(xsubs) + Fzs).applyfunc(sp.expand))
    return sp.ImmutableMatrix(rest), rest_constant, zs_num


def _zero_dynamics_over_corners(lin: IOLinearization, op: OperatingPoint, box: np.ndarray, allow: bool) -> str | None:
    """The zero dynamics at the corners of Θ (:func:`robustiol.assumptions.zero_dynamics_at_corners`):
    :class:`InvalidModel` when they are unstable at one (unless ``allow``), else a note."""
    if lin.model.n == lin.r:
        return None
    verdict, offending, examined, missing = zero_dynamics_at_corners(lin, op, box)
    worst = [e for e in offending if e.stable is False]
    if verdict == "unstable" and not allow:
        e = worst[0]
        ev = ", ".join(f"{complex(z):.4g}" for z in e.zeros)
        raise InvalidModel(
            f"characterize: the zero dynamics are non-minimum phase at θ = {e.theta} (a corner of Θ; invariant zeros "
            f"{ev}) although stable at the nominal θ: the inner loop would cancel unstable zeros there, so η would not "
            "stay bounded for every θ (Assumption 3). Shrink the box of that parameter, choose other outputs, or pass "
            "allow_non_minimum_phase=True to go ahead anyway"
        )
    if verdict == "unstable":
        return (f"zero dynamics: non-minimum phase at {len(worst)} of the {examined} corners and centre of Θ "
                f"(e.g. θ = {worst[0].theta}); "
                "allowed by allow_non_minimum_phase=True")
    return (f"zero dynamics over Θ: the operating equilibrium's invariant zeros are {verdict} at the {examined} corners and "
            f"centre of Θ" + (f" ({missing} without an equilibrium in the region)" if missing else "")
            + " — sampled, not certified (robustiol.zero_dynamics_over_theta examines a grid and certifies)")


def characterize(
    lin: IOLinearization,
    op: OperatingPoint | None = None,
    *,
    region: Any,
    parametrization: str | Mapping[Any, str] = "relative",
    method: str = "auto",
    W_d: Any = None,
    v_bound: Any = None,
    W_d_margin: float = 0.0,
    bound: str = "certified",
    bound_tol: float = BOUND_REL_TOL,
    bound_budget: int = BOUND_MAX_BOXES,
    samples: int = 8192,
    starts: int = 4,
    grid: int = 5,
    seed: int = 0,
    noise_tol: float = NOISE_TOL,
    max_vertices: int = MAX_VERTICES,
    allow_non_minimum_phase: bool = False,
    lemma2: str = "auto",
    progress: Any = None,
) -> CharacterizedModel:
    """The uncertain linear z-subsystem ż = A(θ) z + B(θ) v + W_d d̃ (Lemmas 1–2, eqs. 9–37).

    Parameters
    ----------
    lin : IOLinearization
        The nominal I/O linearization (:func:`robustiol.iolin.io_linearize`).
    op : OperatingPoint, optional
        The steady state to expand about (default ``lin.op``); z is measured from z(x_s).
    region : (n, 2) array_like or mapping state → (low, high)
        The box in x, containing x_s, over which W_d bounds the higher-order rest (eq. 34).
    parametrization : {"relative", "absolute"} or mapping parameter → one of them
        θ_k = (p_k,nominal − p_k)/p_k,nominal (eq. 67) or θ_k = p_k − p_k,nominal; a mapping
        chooses per parameter (unnamed ones are relative). See :mod:`robustiol.parameters`.
    method : {"auto", "affine", "overbound", "multimodel"}
        ``"affine"``: the 2^p box vertices of the exactly extracted A_0 + Σ θ_k A_k (eq. 37);
        an error when A(θ), B(θ) are not affine. ``"overbound"``: each nonlinear function ψ_j(θ)
        in A(θ), B(θ) becomes a parameter with its range over Θ (2^(p+q) vertices whose hull
        contains every A(θ), B(θ) whose ψ lie in the ranges; the ranges are certified by
        interval branch and bound, or estimated by sampling with ``bound="sampled"``). ``"multimodel"``: the models at the box corners and a ``grid``^p grid (a
        :class:`CharacterizationWarning`: the hull is sampled, not guaranteed). ``"auto"``:
        affine when it is, else overbound, with a warning — or, when the overbound would have
        more than ``max_vertices`` vertices, a multimodel grid sized for a synthesis of about
        10 s (a note and the warning say so).
    W_d : (r,) or (r, n_d) array_like, optional
        The disturbance weight, when you have one; then the rest is not sampled.
    v_bound : float or (m,) array_like, optional
        A bound on |v_k|; when given, W_d also covers the input rest (Γ(x, θ) − Γ(x_s, θ)) v
        (else that part is reported as ``input_rest_bound``).
    W_d_margin : float
        Relative margin: W_d = (1 + W_d_margin) × the bound. Not needed for a certified bound;
        with ``bound="sampled"`` it covers what sampling may miss between samples.
    bound : {"certified", "sampled"}
        How W_d, the input rest and the ψ ranges of ``"overbound"`` are found: certified upper
        bounds by interval branch and bound (:func:`robustiol.bounds.certified_max`; never
        below the supremum), or the largest values found by sampling and local maximization
        (estimates from below).
    bound_tol : float
        Relative gap (upper − found) / found at which a certified search stops.
    bound_budget : int
        Boxes per certified search; when it runs out the bound stays valid, only looser (a note
        says so). Ten-state models may need more than the default.
    samples : int
        Sobol points in region × Θ for ``bound="sampled"`` (rounded up to a power of two; the
        box corners are added when n + p ≤ 12).
    starts : int
        Local maximizations (L-BFGS-B) per channel for ``bound="sampled"``, from the worst
        samples.
    grid : int
        Points per parameter for ``"multimodel"`` (endpoints included).
    seed : int
        Seed of the scrambled Sobol sequence.
    noise_tol : float
        Terms of A(θ), B(θ) whose largest size over Θ (sampled at its corners and centre) is
        below ``noise_tol`` times their matrix's scale are float noise from cancellations and
        are dropped (a note says how many, and the largest); 0 keeps every term.
    allow_non_minimum_phase : bool
        A linearization whose zero dynamics at ``op`` are not asymptotically stable is refused
        (the message gives the eigenvalues) unless this is True.
    lemma2 : {"auto", "symbolic", "numeric"}
        How A(θ), B(θ) and the rest are found. ``"symbolic"``: sympy expressions, expanded and
        split into A_0 + Σ θ_k A_k + Σ c_j ψ_j(θ) (eq. 37); ``W_d`` can be certified.
        ``"numeric"``: from the compiled tape of Δ(x, θ), Γ(x, θ) by forward-mode automatic
        differentiation at x_s (no expansion; :class:`_NumericLemma2`): affinity is judged by an
        affine fit over samples of Θ (an estimate), a non-affine model takes a grid of models
        (``"overbound"`` needs the symbolic ψ), and W_d is sampled (``bound="certified"`` falls
        back to ``"sampled"`` with a warning). ``"auto"``: numeric when Δ and Γ have more than
        :data:`LEMMA2_SYMBOLIC_OPS` operations, with a note saying so.
    progress : None, bool or callable(done, total)
        A bar over the entries of A(θ), B(θ) being split and the channels being bounded (see
        :mod:`robustiol.progress`; default: only on an interactive terminal).
    max_vertices : int
        The polytope (2^(p+q) vertices for p parameters and q overbounded functions ψ) or the
        grid is refused before it is enumerated when it has more vertices than this; the
        message estimates a synthesis's time and memory over them and says what to do instead.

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
    if not isinstance(lin, IOLinearization):
        raise InvalidInput(f"lin must be an IOLinearization (io_linearize(model, op)), got {type(lin).__name__}")
    op = op if op is not None else lin.op
    if op is None:
        raise InvalidInput("an operating point is needed: pass op (see steady_state)")
    require_minimum_phase(lin, op, allow_non_minimum_phase, "characterize")
    M = lin.model
    n, m, r = M.n, M.m, lin.r
    x_s = np.asarray(op.x, dtype=float).reshape(-1)
    if x_s.shape != (n,):
        raise InvalidInput(f"op.x must have {n} entries, got {x_s.size}")
    if method not in METHODS:
        raise InvalidInput(f"method must be 'auto', 'affine', 'overbound' or 'multimodel', got {method!r}")
    if M.p == 0:
        raise InvalidModel("the model has no uncertain parameters: there is nothing to characterize (Lemma 1)")
    if isinstance(samples, bool) or int(samples) < 1 or int(starts) < 0 or int(grid) < 2:
        raise InvalidInput("samples must be ≥ 1, starts ≥ 0 and grid ≥ 2")
    if not (math.isfinite(float(W_d_margin)) and float(W_d_margin) >= 0):
        raise InvalidInput(f"W_d_margin must be finite and ≥ 0, got {W_d_margin!r}")
    if bound not in ("certified", "sampled"):
        raise InvalidInput(f"bound must be 'certified' or 'sampled', got {bound!r}")
    noise_tol = checks.number(noise_tol, "noise_tol", minimum=0.0)
    if lemma2 not in LEMMA2_PATHS:
        raise InvalidInput(f"lemma2 must be one of {LEMMA2_PATHS}, got {lemma2!r}")
    max_vertices = checks.integer(max_vertices, "max_vertices", minimum=1)
    if not (math.isfinite(float(bound_tol)) and float(bound_tol) > 0):
        raise InvalidInput(f"bound_tol must be finite and > 0, got {bound_tol!r}")
    bound_kw = dict(rel_tol=float(bound_tol), max_boxes=checks.integer(bound_budget, "bound_budget", minimum=1))
    box_x = _region(M, op, region)
    zd_note = _zero_dynamics_over_corners(lin, op, box_x, allow_non_minimum_phase)
    vb = None
    if v_bound is not None:
        vb = np.broadcast_to(np.asarray(v_bound, dtype=float), (m,)).copy()
        if not np.all(np.isfinite(vb)) or np.any(vb < 0):
            raise InvalidInput(f"v_bound must be finite and ≥ 0, got {v_bound!r}")
    reserved = [s.name for s in (*M.states, *M.inputs, *M.parameters, *M.constants)]
    coords = M.theta.coordinates(parametrization, reserved=reserved)
    thetas, Theta = coords.symbols, coords.box
    P = perturbations(lin)
    notes: list[str] = [zd_note] if zd_note else []
    op_theta = getattr(op, "theta", None) or {}
    off = {k: v for k, v in op_theta.items() if k in set(M.theta.names)
           and not math.isclose(v, M.theta.nominal[M.theta.index(k)], rel_tol=1e-12, abs_tol=0.0)}
    if off:
        notes.append(f"op is a steady state at non-nominal {off}; the expansion is about it all the same")
    if any(e != 0 for e in P.chain_input):
        notes.append(
            "L_δg L_fo^(i−1) h ≠ 0 on a chain row (Lemma 1 assumes the relative degrees hold for every θ): "
            "carried into B(θ) and the input rest"
        )

    # --- Lemma 2: A(θ), B(θ) (eqs. 27–32) and their affine part (eq. 37) -----------------
    Theta_arr = np.asarray(Theta, dtype=float).reshape(len(thetas), 2)
    size = _n_ops([*P.drift, *sp.Matrix(P.input)])
    if lemma2 == "auto":
        lemma2 = "numeric" if size > LEMMA2_SYMBOLIC_OPS else "symbolic"
        if lemma2 == "numeric":
            notes.append(
                f"numeric Lemma 2: Δ(x, θ) and Γ(x, θ) have {size} operations (more than LEMMA2_SYMBOLIC_OPS = "
                f"{LEMMA2_SYMBOLIC_OPS}), so A(θ), B(θ) come from their tape by automatic differentiation at x_s "
                "instead of a symbolic expansion (lemma2='symbolic' forces it)"
            )
    num: _NumericLemma2 | None = None
    first: _FirstOrder | None = None
    if lemma2 == "numeric":
        if method == "overbound":
            raise InvalidInput(
                "method='overbound' needs the nonlinear functions ψ(θ) of A(θ), B(θ) as expressions: use "
                "lemma2='symbolic' with it, or method='multimodel' (or 'auto') with lemma2='numeric'"
            )
        num = _NumericLemma2(lin, P, coords, x_s)
        split_or_none, resid, n_judged = _numeric_affine(num, Theta_arr, int(seed))
        if split_or_none is not None:
            split = split_or_none
            notes.append(
                f"numeric Lemma 2: A(θ), B(θ) judged affine in θ — an affine fit reproduces them at {n_judged} points of Θ "
                f"(corners, centre, Sobol interior) to {resid:.2g} relative (AFFINE_FIT_TOL = {AFFINE_FIT_TOL:g}); a "
                "judgment from samples, not a proof"
            )
        else:
            split = _AffineSplit(np.zeros((r, r)), [], np.zeros((r, m)), [], {}, judged_affine=False)
        if bound == "certified":
            bound = "sampled"
            msg = ("numeric Lemma 2 evaluates the rest from the tape, so W_d is sampled (an estimate from below), not "
                   "certified; lemma2='symbolic' certifies it")
            warnings.warn(msg, CharacterizationWarning, stacklevel=2)
            notes.append(msg)
    else:
        first = _first_order(lin, P, coords, x_s)
        split = _affine_split(first, thetas, r, m, Theta_arr, noise_tol, progress)
    if split.pruned:
        worst = max(split.pruned, key=lambda t: t[1])
        notes.append(
            f"float noise: {len(split.pruned)} term(s) of A(θ), B(θ) whose size over Θ is below noise_tol = {noise_tol:g} "
            f"times their matrix's scale were dropped (largest {worst[1]:.3g}: {worst[0]}); sizes sampled at the corners "
            "and centre of Θ"
        )
    nonaffine = split.describe() if num is None else (
        (f"an affine fit misses A(θ), B(θ) at {n_judged} points of Θ by {resid:.3g} relative",) if not split.affine else ())
    if not split.affine:
        msg = (
            "A(θ), B(θ) are not affine in θ (" + "; ".join(nonaffine[:4]) + ("; …" if len(nonaffine) > 4 else "")
            + f") with the {coords.description} parametrization, so the box vertices do not bound them (eq. 37)"
        )
        if method == "affine" and num is not None:
            raise InvalidModel(
                msg + ". Use method='multimodel' (models at the corners and a grid: a sampled hull), or "
                "lemma2='symbolic' with method='overbound' (each nonlinear function of θ a parameter with its range)"
            )
        if method == "affine":
            raise InvalidModel(
                msg + ". Use method='overbound' (each nonlinear function of θ becomes a parameter with its range: "
                "a larger polytope) or method='multimodel' (models at the corners and a grid: a sampled "
                "hull), or another parametrization"
            )
        if method == "auto" and num is not None:
            method, grid = "multimodel", _grid_for(len(thetas), r, m, max_vertices)
            notes.append(msg + f"; numeric Lemma 2 has no ψ(θ) to overbound, so method='auto' took models on a "
                         f"{grid}^{len(thetas)} grid")
        elif method == "auto":
            q = len(split.nonlin)
            n_over = 2 ** len(_generators(split, thetas, r, m, True)[0])
            if n_over <= max_vertices:
                method = "overbound"
                warnings.warn(msg + "; overbounding them (method='overbound')", CharacterizationWarning, stacklevel=2)
                notes.append(msg + "; overbounded")
            else:  # the overbound would be refused: a grid of models instead, said
                method, grid = "multimodel", _grid_for(len(thetas), r, m, max_vertices)
                notes.append(
                    msg + f"; overbounding them would take {n_over} vertices "
                    f"(more than max_vertices = {max_vertices}), so method='auto' took models on a {grid}^{len(thetas)} grid"
                )
    elif method == "auto":
        method = "affine"

    # --- the vertices ----------------------------------------------------------------------
    box_models: BoxModels | None = None
    if method in ("affine", "overbound"):
        q = len(split.nonlin) if method == "overbound" else 0
        gens, absent, n_dirs = _generators(split, thetas, r, m, method == "overbound")
        check_vertex_count(
            2 ** len(gens), r, m, max_vertices,
            f"the {'overbound ' if q else ''}polytope of A(θ), B(θ) ({len(thetas)} parameters"
            + (f" and {q} nonlinear functions ψ of θ: " + ", ".join(str(phi) for phi in list(split.nonlin)[:3])
               + (", …" if q > 3 else "") if q else "") + ")",
            f"method='multimodel' with grid={_grid_for(len(thetas), r, m, max_vertices)} (models on a grid: "
            "a sampled hull), or a parametrization in which A(θ), B(θ) are affine (parametrization='absolute' per "
            "parameter), or fewer uncertain parameters",
        )
        poly = _box_vertices(split, gens, coords, Theta, r, m, seed, bound, bound_kw)
        if len(gens) < n_dirs:
            merged = [f"{g.expr}" for g in gens if g.members > 1]
            notes.append(
                f"vertex reduction: A(θ), B(θ) vary in {len(gens)} independent directions, not {n_dirs}: 2^{len(gens)} = "
                f"{2 ** len(gens)} vertices instead of 2^{n_dirs}"
                + (f" (A(θ), B(θ) have no term linear in {', '.join(absent)})" if absent else "")
                + (f"; parallel directions merged into one function each: {'; '.join(merged[:3])}"
                   + ("; …" if len(merged) > 3 else "") if merged else "")
            )
        if poly["psi"]:
            how = ("certified by interval branch and bound over Θ" if bound == "certified"
                   else "estimated numerically (samples and local optimization over Θ: not guaranteed)")
            notes.append(f"overbound: the ψ ranges are {how}; {2 ** len(poly['theta_box'])} vertices instead of {2 ** len(thetas)}")
    else:
        check_vertex_count(int(grid) ** len(thetas), r, m, max_vertices, f"a {grid}^{len(thetas)} grid of models",
                           "a coarser grid")
        AB = num.AB if num is not None else _symbolic_AB(first, coords)
        poly = _grid_vertices(AB, Theta, grid)
        box_models = _box_models(split if num is None else None, coords, Theta_arr, r, m, int(seed), bound, bound_kw, AB)
        notes.append(
            f"box check: a design on these models is checked afterwards at {box_models.description} "
            f"({box_models.kind}; see Verification.box_check)"
        )
        note = (
            f"multimodel: {poly['n_models']} models at the corners of Θ and a {grid}^{len(thetas)} grid; their hull is "
            f"sampled, not guaranteed to contain every A(θ), B(θ)"
        )
        warnings.warn(note, CharacterizationWarning, stacklevel=2)
        notes.append(note)

    # --- the rest (eq. 33) and its bound W_d (eq. 34) ------------------------------------------
    vs = list(_input_symbols(M, coords.names))
    if first is not None:
        rest, rest_constant, zs_num = _rest(lin, first, coords, x_s, vs)
    else:
        assert num is not None
        rest, rest_constant, zs_num = None, None, num.z_s
    argmax: list[dict[str, Any]] = []
    W_d_found: np.ndarray | None = None
    if W_d is None:
        if bound == "certified":
            channels, input_bound, in_conv = certified_rest_bound(
                list(rest), list(M.states), list(thetas), vs, box_x, Theta, vb, progress=progress, **bound_kw)
            raw = np.array([c.upper for c in channels])
            W_d_found = np.array([c.lower for c in channels])
            for c in channels:
                pt = c.argmax
                argmax.append({"x": pt[:n].copy(), "theta": pt[n:n + len(thetas)].copy(), "v": pt[n + len(thetas):].copy(),
                               "value": c.lower})
            loose = [i + 1 for i, c in enumerate(channels) if not c.converged]
            notes.append(
                "W_d: certified upper bounds of max |d_i| over region × Θ"
                + (" × |v| ≤ v_bound" if vb is not None else "")
                + f" (interval branch and bound, relative gap {bound_kw['rel_tol']:g}; largest value found at points "
                + ", ".join(f"{w:.6g}" for w in W_d_found) + ")"
                + (f"; the budget ran out on channel(s) {loose}: those bounds are valid but looser" if loose else "")
                + (f", times 1 + {float(W_d_margin):g}" if W_d_margin else "")
            )
            if input_bound is not None and not all(in_conv):
                notes.append("input rest bound: the budget ran out on some entries (valid, looser)")
        else:
            rest_fn = (num.rest_fn if num is not None
                       else sp.lambdify([list(M.states), list(thetas), vs], list(rest), "numpy", cse=True))
            raw, argmax, input_bound = rest_bound(rest_fn, r, m, box_x, Theta, vb, int(samples), int(seed), int(starts))
            W_d_found = raw.copy()
            notes.append(
                f"W_d: the largest |d_i| found by {2 ** max(int(math.ceil(math.log2(max(int(samples), 2)))), 1)} Sobol "
                f"samples of region × Θ and {int(starts)} local maximizations per channel (an estimate from below, "
                f"not a bound)" + (f", times 1 + {float(W_d_margin):g}" if W_d_margin else " (no margin)")
            )
        bounds = raw * (1.0 + float(W_d_margin))
        Wd = np.diag(bounds)
        W_d_bound: np.ndarray | None = bounds
        bound_used = bound
    else:
        Wd_arr = np.asarray(W_d, dtype=float)
        Wd = np.diag(Wd_arr) if Wd_arr.ndim == 1 else Wd_arr
        if Wd.ndim != 2 or Wd.shape[0] != r or not np.all(np.isfinite(Wd)):
            raise InvalidInput(f"W_d must be (r,) or (r, n_d) with r = {r} and finite, got shape {Wd_arr.shape}")
        W_d_bound = None
        input_bound = None
        bound_used = "user"
        notes.append("W_d given by the user (the rest was not bounded here)")

    base = UncertainLinearModel.from_vertices(
        poly["verts_A"], poly["verts_B"], W_d=Wd, theta_box=poly["theta_box"],
        parameter_names=poly["names"] if poly["theta_box"] is not None else None,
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
        parametrization=coords.description,
        coordinates=coords,
        theta=tuple(thetas),
        Theta=Theta,
        A_theta=first.A_theta if first is not None else None,
        B_theta=first.B_theta if first is not None else None,
        lemma2=lemma2,
        box_models=box_models,
        _numeric=num,
        affine=split.affine,
        nonaffine=nonaffine,
        A0=poly["A0"],
        A_k=poly["A_k"],
        B0=poly["B0"],
        B_k=poly["B_k"],
        psi=tuple(poly["psi"]),
        rest=rest,
        v_symbols=tuple(vs),
        rest_constant=rest_constant,
        region=box_x,
        W_d_bound=W_d_bound,
        W_d_found=W_d_found,
        bound=bound_used,
        W_d_argmax=tuple(argmax),
        input_rest_bound=input_bound,
        v_bound=vb,
        notes=tuple(notes),
        _zs=zs_num,
    )
