"""Polytopic linear models: the data type of the z-subsystem of Lemma 2 (paper eqs. 35, 37–38).

ż = A(θ) z + B(θ) v + W_d d̃, with (A(θ), B(θ)) in the convex hull of N vertices (A_k, B_k).
:class:`UncertainLinearModel` holds the vertices, the disturbance weight W_d and, optionally,
the parameter box Θ the vertices came from; :func:`robustiol.synthesize` designs v = K z for it.

Build one from your own matrices here, or from a nonlinear model with
:func:`robustiol.uncertainty.characterize` (Lemmas 1–2), which returns a subclass.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import InvalidInput

__all__ = ["UncertainLinearModel", "IntegralAugmented", "with_integral_action", "MAX_VERTICES", "synthesis_cost",
           "check_vertex_count", "plant_to_dict", "plant_from_dict"]

#: More vertices than this are refused before they are enumerated or synthesized over
#: (``max_vertices=`` raises the limit).
MAX_VERTICES = 4096


def synthesis_cost(n_vertices: int, r: int, m: int) -> tuple[float, float]:
    """A rough estimate (seconds, GiB) of a multi-model synthesis over ``n_vertices`` vertices of
    an r-state, m-input plant: about 13 ms and 0.4 MiB per vertex at r = m = 2 (measured with
    cvxpy and Clarabel on 2 cores), scaled by ((r + m)/4)² (the size of each vertex's LMI)."""
    k = n_vertices * ((r + m) / 4.0) ** 2
    return 0.013 * k, 0.4 * k / 1024.0


def check_vertex_count(n_vertices: int, r: int, m: int, max_vertices: int, what: str, instead: str) -> None:
    """InvalidInput, before anything is enumerated, when ``n_vertices`` exceeds ``max_vertices``:
    the count, the estimated cost of a synthesis over them and what to do instead."""
    if n_vertices > max_vertices:
        t, gib = synthesis_cost(n_vertices, r, m)
        raise InvalidInput(
            f"{what} has {n_vertices} vertices, more than max_vertices = {max_vertices}: a synthesis over them would take "
            f"roughly {t:.0f} s and {gib:.1f} GiB (an estimate). Instead: {instead}; or pass max_vertices={n_vertices} "
            "to go ahead"
        )


def _matrix(obj: Any, name: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    try:
        M = np.array(obj, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be a real matrix: {exc}") from None
    if M.ndim == 1 and shape is not None and shape[1] == 1:
        M = M.reshape(-1, 1)
    if M.ndim != 2:
        raise InvalidInput(f"{name} must be a 2-D matrix, got an array of shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InvalidInput(f"{name} has non-finite entries (NaN or inf)")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and M.shape[axis] != want:
                raise InvalidInput(
                    f"{name} must have shape ({shape[0] if shape[0] is not None else 'any'}, "
                    f"{shape[1] if shape[1] is not None else 'any'}), got {M.shape}"
                )
    return M


@dataclass(frozen=True, eq=False)
class UncertainLinearModel:
    """A polytope of linear models ż = A_k z + B_k v + W_d d̃, k = 1..N.

    Build with :meth:`from_vertices` or :meth:`from_affine`.

    Attributes
    ----------
    A_vertices : (N, n, n) ndarray
    B_vertices : (N, n, m) ndarray
    W_d : (n, n_d) ndarray
        Disturbance weight (eq. 35): d = W_d d̃ with ‖d̃_i‖₂ ≤ 1.
    theta_box : (p, 2) ndarray or None
        Lower and upper bound of each uncertain parameter, when the vertices are the 2^p
        corners of that box (first parameter varying slowest: ``itertools.product``).
    parameter_names : tuple of str
        Names of the p parameters (``theta0``, ``theta1``, … by default; empty without a box).
    """

    A_vertices: np.ndarray
    B_vertices: np.ndarray
    W_d: np.ndarray
    theta_box: np.ndarray | None = None
    parameter_names: tuple[str, ...] = ()

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_vertices(
        cls,
        A: Sequence[Any],
        B: Sequence[Any] | Any,
        W_d: Any = None,
        theta_box: Any = None,
        parameter_names: Sequence[str] | None = None,
    ) -> "UncertainLinearModel":
        """Build from explicit vertices.

        Parameters
        ----------
        A : sequence of N (n, n) array_like
            State matrices at the vertices.
        B : (n, m) array_like or sequence of N (n, m) array_like
            Input matrices (one matrix: the same at every vertex).
        W_d : (n, n_d) array_like, optional
            Disturbance weight; default the identity (n_d = n). A 1-D array is taken as a
            diagonal.
        theta_box : (p, 2) array_like, optional
            The parameter box whose 2^p corners the vertices are, in ``itertools.product``
            order over (low, high) per parameter. Then :meth:`A` and :meth:`B` accept θ.
        parameter_names : sequence of p str, optional

        Raises
        ------
        InvalidInput
            Shapes differ between vertices, non-finite entries, a box that does not match
            the number of vertices, or low > high.
        """
        if isinstance(A, np.ndarray) and A.ndim == 2:
            A = [A]
        A_list = list(A)
        if not A_list:
            raise InvalidInput("A needs at least one vertex")
        A0 = _matrix(A_list[0], "A[0]")
        n = A0.shape[0]
        if A0.shape != (n, n):
            raise InvalidInput(f"A[0] must be square, got shape {A0.shape}")
        As = np.stack([_matrix(a, f"A[{k}]", (n, n)) for k, a in enumerate(A_list)])
        N = As.shape[0]
        if isinstance(B, (list, tuple)) and len(B) > 0 and np.ndim(B[0]) == 2:
            if len(B) != N:
                raise InvalidInput(f"B has {len(B)} vertices but A has {N}")
            B0 = _matrix(B[0], "B[0]", (n, None))
            Bs = np.stack([_matrix(b, f"B[{k}]", (n, B0.shape[1])) for k, b in enumerate(B)])
        else:
            B0 = _matrix(B, "B", (n, None))
            Bs = np.broadcast_to(B0, (N,) + B0.shape).copy()
        if W_d is None:
            Wd = np.eye(n)
        else:
            Wd_arr = np.asarray(W_d, dtype=float)
            Wd = np.diag(Wd_arr) if Wd_arr.ndim == 1 else _matrix(Wd_arr, "W_d", (n, None))
            if not np.all(np.isfinite(Wd)):
                raise InvalidInput("W_d has non-finite entries (NaN or inf)")
            if Wd.shape[0] != n:
                raise InvalidInput(f"W_d must have {n} rows, got shape {Wd.shape}")
        box = None
        names: tuple[str, ...] = ()
        if theta_box is not None:
            box = _matrix(theta_box, "theta_box", (None, 2))
            p = box.shape[0]
            if np.any(box[:, 0] > box[:, 1]):
                raise InvalidInput("theta_box rows must be (low, high) with low ≤ high")
            if N != 2**p:
                raise InvalidInput(
                    f"a {p}-parameter box has {2**p} corners, but {N} vertices were given"
                )
            names = tuple(parameter_names) if parameter_names is not None else tuple(
                f"theta{i}" for i in range(p)
            )
            if len(names) != p:
                raise InvalidInput(f"parameter_names has {len(names)} names for {p} parameters")
        elif parameter_names is not None:
            raise InvalidInput("parameter_names needs theta_box")
        return cls(As, Bs, Wd, box, names)

    @classmethod
    def from_affine(
        cls,
        A0: Any,
        A_theta: Sequence[Any],
        B0: Any,
        B_theta: Sequence[Any] | None = None,
        *,
        theta_box: Any,
        W_d: Any = None,
        parameter_names: Sequence[str] | None = None,
    ) -> "UncertainLinearModel":
        """Build from an affine parametrization A(θ) = A0 + Σ θ_i A_i, B(θ) = B0 + Σ θ_i B_i
        (eq. 37) over a box: the vertices are the box's 2^p corners.

        Parameters
        ----------
        A0 : (n, n) array_like
        A_theta : sequence of p (n, n) array_like
        B0 : (n, m) array_like
        B_theta : sequence of p (n, m) array_like, optional (default: B does not depend on θ)
        theta_box : (p, 2) array_like
        W_d, parameter_names : see :meth:`from_vertices`
        """
        A0m = _matrix(A0, "A0")
        n = A0m.shape[0]
        box = _matrix(theta_box, "theta_box", (None, 2))
        p = box.shape[0]
        Ai = [_matrix(a, f"A_theta[{i}]", (n, n)) for i, a in enumerate(A_theta)]
        if len(Ai) != p:
            raise InvalidInput(f"A_theta has {len(Ai)} matrices for {p} parameters")
        B0m = _matrix(B0, "B0", (n, None))
        Bi = (
            [np.zeros_like(B0m)] * p
            if B_theta is None
            else [_matrix(b, f"B_theta[{i}]", B0m.shape) for i, b in enumerate(B_theta)]
        )
        if len(Bi) != p:
            raise InvalidInput(f"B_theta has {len(Bi)} matrices for {p} parameters")
        As, Bs = [], []
        for corner in itertools.product(*[(lo, hi) for lo, hi in box]):
            As.append(A0m + sum((t * a for t, a in zip(corner, Ai)), np.zeros((n, n))))
            Bs.append(B0m + sum((t * b for t, b in zip(corner, Bi)), np.zeros_like(B0m)))
        return cls.from_vertices(As, Bs, W_d=W_d, theta_box=box, parameter_names=parameter_names)

    @classmethod
    def from_control(
        cls,
        systems: Sequence[Any],
        *,
        n_inputs: int | None = None,
        W_d: Any = None,
        theta_box: Any = None,
        parameter_names: Sequence[str] | None = None,
    ) -> "UncertainLinearModel":
        """Build from python-control state-space models, one per vertex (the inverse of
        :meth:`to_control`).

        Parameters
        ----------
        systems : sequence of N ``control.StateSpace``
            Continuous-time vertices ż = A_k z + B_k [v; d̃] (their C and D are not used: the
            design is state feedback on z).
        n_inputs : int, optional
            How many of the inputs are the controlled ones v (m); the remaining columns of B
            are the disturbance weight W_d and must be the same at every vertex. Default: all
            inputs are v.
        W_d : (n, n_d) array_like, optional
            The disturbance weight when the systems carry none (default identity); an error
            together with disturbance columns in the systems.
        theta_box, parameter_names : see :meth:`from_vertices`

        Raises
        ------
        InvalidInput
            Not ``StateSpace`` objects, discrete-time ones, shapes that differ between
            vertices, n_inputs out of range, disturbance columns that differ between vertices
            or given twice.
        """
        try:
            import control
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("UncertainLinearModel.from_control needs python-control: pip install control") from None
        systems = list(systems) if not isinstance(systems, control.StateSpace) else [systems]
        if not systems:
            raise InvalidInput("from_control needs at least one StateSpace vertex")
        for k, sys in enumerate(systems):
            if not isinstance(sys, control.StateSpace):
                raise InvalidInput(f"systems[{k}] is a {type(sys).__name__}, not a control.StateSpace "
                                   "(convert transfer functions with control.ss first)")
            if sys.dt not in (0, None):
                raise InvalidInput(f"systems[{k}] is discrete-time (dt = {sys.dt}); the polytope is continuous-time")
        n_in = systems[0].ninputs
        m = n_in if n_inputs is None else n_inputs
        if not (isinstance(m, (int, np.integer)) and 1 <= m <= n_in):
            raise InvalidInput(f"n_inputs must be an integer in 1..{n_in} (the systems' inputs), got {n_inputs!r}")
        A = [np.asarray(sys.A, dtype=float) for sys in systems]
        B_all = [np.asarray(sys.B, dtype=float) for sys in systems]
        for k, b in enumerate(B_all):
            if b.shape != B_all[0].shape:
                raise InvalidInput(f"systems[{k}] has B of shape {b.shape}, systems[0] {B_all[0].shape}")
        wd = W_d
        if m < n_in:
            cols = [b[:, m:] for b in B_all]
            if any(not np.array_equal(c, cols[0]) for c in cols):
                raise InvalidInput(f"the disturbance columns B[:, {m}:] differ between vertices; W_d must be common")
            if W_d is not None:
                raise InvalidInput(f"W_d given and the systems have {n_in - m} disturbance inputs: give one of them")
            wd = cols[0]
        return cls.from_vertices(A, [b[:, :m] for b in B_all], W_d=wd, theta_box=theta_box,
                                 parameter_names=parameter_names)

    # ----------------------------------------------------------------- properties
    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A_vertices.shape[1])

    @property
    def m(self) -> int:
        """Number of inputs."""
        return int(self.B_vertices.shape[2])

    @property
    def n_vertices(self) -> int:
        return int(self.A_vertices.shape[0])

    @property
    def n_d(self) -> int:
        """Number of disturbance inputs (columns of W_d)."""
        return int(self.W_d.shape[1])

    @property
    def vertices(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(A_k, B_k)] for k = 1..N (copies)."""
        return [(a.copy(), b.copy()) for a, b in zip(self.A_vertices, self.B_vertices)]

    # ----------------------------------------------------------------- evaluation
    def weights(self, theta: Any) -> np.ndarray:
        """Convex weights of the vertices at θ.

        With a box: multilinear interpolation between the corners, which reproduces an affine
        A(θ), B(θ) exactly and whose weights are ≥ 0 and sum to 1 inside the box — so every
        θ in the box gives a model inside the polytope the design covers. Without a box, θ
        *is* the vector of N weights (≥ 0, summing to 1).

        Parameters
        ----------
        theta : (p,) array_like (with a box) or (N,) array_like (without)

        Returns
        -------
        (N,) ndarray
        """
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        N = self.n_vertices
        if self.theta_box is None:
            if th.shape != (N,):
                raise InvalidInput(
                    f"this model has no parameter box: theta must be {N} vertex weights, got shape {th.shape}"
                )
            if np.any(th < -1e-12) or abs(th.sum() - 1.0) > 1e-9:
                raise InvalidInput("vertex weights must be ≥ 0 and sum to 1")
            return th
        box = self.theta_box
        p = box.shape[0]
        if th.shape != (p,) or not np.all(np.isfinite(th)):
            raise InvalidInput(f"theta must be {p} finite numbers, got {theta!r}")
        width = box[:, 1] - box[:, 0]
        if np.any(th < box[:, 0] - 1e-12 * np.maximum(1, abs(box[:, 0]))) or np.any(
            th > box[:, 1] + 1e-12 * np.maximum(1, abs(box[:, 1]))
        ):
            raise InvalidInput(f"theta {th} lies outside the box {box.tolist()}")
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(width > 0, (th - box[:, 0]) / np.where(width > 0, width, 1), 0.0)
        t = np.clip(t, 0.0, 1.0)
        w = np.empty(N)
        for k, bits in enumerate(itertools.product((0, 1), repeat=p)):
            w[k] = np.prod([t[i] if b else 1.0 - t[i] for i, b in enumerate(bits)])
        return w

    def A(self, theta: Any) -> np.ndarray:
        """A(θ), an (n, n) array (see :meth:`weights` for what θ is)."""
        return np.tensordot(self.weights(theta), self.A_vertices, axes=1)

    def B(self, theta: Any) -> np.ndarray:
        """B(θ), an (n, m) array (see :meth:`weights` for what θ is)."""
        return np.tensordot(self.weights(theta), self.B_vertices, axes=1)

    def to_control(self, C: Any = None, D: Any = None) -> list[Any]:
        """One python-control ``StateSpace`` per vertex, inputs [v; d̃], outputs z.

        Parameters
        ----------
        C : (q, n) array_like, optional (default identity)
        D : (q, m + n_d) array_like, optional (default zero)

        Returns
        -------
        list of N control.StateSpace
        """
        try:
            import control
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError(
                "UncertainLinearModel.to_control needs python-control: pip install control"
            ) from None
        n = self.n
        Cm = np.eye(n) if C is None else _matrix(C, "C", (None, n))
        Dm = np.zeros((Cm.shape[0], self.m + self.n_d)) if D is None else _matrix(
            D, "D", (Cm.shape[0], self.m + self.n_d)
        )
        return [
            control.ss(a, np.hstack([b, self.W_d]), Cm, Dm)
            for a, b in zip(self.A_vertices, self.B_vertices)
        ]

    def __repr__(self) -> str:
        box = ""
        if self.theta_box is not None:
            box = ", " + ", ".join(
                f"{nm} ∈ [{lo:g}, {hi:g}]" for nm, (lo, hi) in zip(self.parameter_names, self.theta_box)
            )
        return (
            f"UncertainLinearModel(n={self.n}, m={self.m}, vertices={self.n_vertices}, "
            f"n_d={self.n_d}{box})"
        )



@dataclass(frozen=True, eq=False)
class IntegralAugmented(UncertainLinearModel):
    """The polytope with integrators of the output errors: ζ = (z̄, ξ), ξ̇ = C z̄ (= y − y_s),

        ζ̇ = [[A(θ), 0], [C, 0]] ζ + [[B(θ)], [0]] v + [[W_d], [0]] d̃,

    so that a state feedback v = K ζ = K_z z̄ + K_i ξ on it is an offset-free design: at any
    equilibrium of the loop ξ̇ = 0, i.e. y = y_s, whatever constant the rest of Lemma 2 leaves
    (eq. 33's Δ(x_s, θ) under mismatch). Build with :func:`with_integral_action`.

    Attributes
    ----------
    base : UncertainLinearModel
        The plant without the integrators (a :class:`~robustiol.uncertainty.CharacterizedModel`
        keeps its θ, A(θ), B(θ) and inner loop).
    C : (m_y, n) ndarray
        The output errors integrated, y − y_s = C z̄.
    lin, op : the base's, when it has them (for designs in the plant's units).
    box_models : the base's models over Θ, augmented (or None).
    """

    base: Any = None
    C: Any = None
    lin: Any = None
    op: Any = None
    box_models: Any = None

    @property
    def n_integral(self) -> int:
        """Number of integral states ξ."""
        return int(self.C.shape[0])

    def A(self, theta: Any) -> np.ndarray:
        """The augmented A(θ), ((n + m_y), (n + m_y)), θ as the base plant takes it."""
        return _augment(self.base.A(theta), self.base.B(theta), self.C)[0]

    def B(self, theta: Any) -> np.ndarray:
        """The augmented B(θ) = [B(θ); 0]."""
        return _augment(self.base.A(theta), self.base.B(theta), self.C)[1]


def chain_outputs(relative_degrees: Sequence[int]) -> np.ndarray:
    """C with y − y_s = C z̄ for z = (y_1, ẏ_1, …, y_2, …) (eq. 4): each output is the first
    state of its chain, an (m, Σr_i) 0/1 matrix."""
    rd = [int(r) for r in relative_degrees]
    C = np.zeros((len(rd), sum(rd)))
    for i, k in enumerate(np.cumsum([0] + rd[:-1])):
        C[i, int(k)] = 1.0
    return C


def _augment(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[[A, 0], [C, 0]] and [B; 0] (stacked over a leading vertex axis when A is 3-D)."""
    q = C.shape[0]
    if A.ndim == 3:
        N, n, _ = A.shape
        Aa = np.zeros((N, n + q, n + q))
        Aa[:, :n, :n] = A
        Aa[:, n:, :n] = C
        Ba = np.concatenate([B, np.zeros((N, q, B.shape[2]))], axis=1)
        return Aa, Ba
    n = A.shape[0]
    Aa = np.zeros((n + q, n + q))
    Aa[:n, :n] = A
    Aa[n:, :n] = C
    return Aa, np.vstack([B, np.zeros((q, B.shape[1]))])


def with_integral_action(plant: UncertainLinearModel, C: Any = None) -> IntegralAugmented:
    """``plant`` with integrators of the output errors (see :class:`IntegralAugmented`).

    Parameters
    ----------
    plant : UncertainLinearModel
    C : (m_y, n) array_like, optional
        The integrated errors y − y_s = C z̄. Default, for a characterized plant: each output
        y_i, the first state of its chain in z (z = (y_1, ẏ_1, …, y_2, …), eq. 4). Required
        otherwise.

    Returns
    -------
    IntegralAugmented

    Raises
    ------
    InvalidInput
        No C for a plant without chains, a C of the wrong shape, or an augmented plant that is
        not stabilizable at some vertex (an output with a zero at s = 0 cannot be integrated).
    """
    if isinstance(plant, IntegralAugmented):
        raise InvalidInput("the plant already has integral action")
    if not isinstance(plant, UncertainLinearModel):
        raise InvalidInput(f"plant must be an UncertainLinearModel, got {type(plant).__name__}")
    n = plant.n
    lin = getattr(plant, "lin", None)
    if C is None:
        if lin is None:
            raise InvalidInput("C is required for a plant without output chains: y − y_s = C z̄, an (m_y, n) matrix")
        C = chain_outputs(lin.relative_degrees)
    C = _matrix(C, "C", (None, n))
    Aa, Ba = _augment(plant.A_vertices, plant.B_vertices, C)
    Wd = np.vstack([plant.W_d, np.zeros((C.shape[0], plant.W_d.shape[1]))])
    bm = getattr(plant, "box_models", None)
    if bm is not None:
        A_b, B_b = _augment(np.asarray(bm.A), np.asarray(bm.B), C)
        bm = dataclasses.replace(bm, A=A_b, B=B_b, description=bm.description + ", with the integrators")
    return IntegralAugmented(
        A_vertices=Aa, B_vertices=Ba, W_d=Wd, theta_box=plant.theta_box, parameter_names=plant.parameter_names,
        base=plant, C=C, lin=lin, op=getattr(plant, "op", None), box_models=bm,
    )


def plant_to_dict(plant: UncertainLinearModel) -> dict[str, Any]:
    """A polytope as JSON-ready data: its vertices, W_d, box and parameter names (an
    :class:`IntegralAugmented` one as its base and C). Only the polytope is saved: a
    characterized plant's symbolic model, inner loop and box models are not."""
    if isinstance(plant, IntegralAugmented):
        return {"kind": "IntegralAugmented", "base": plant_to_dict(plant.base), "C": np.asarray(plant.C).tolist()}
    if not isinstance(plant, UncertainLinearModel):
        raise InvalidInput(f"plant must be an UncertainLinearModel, got {type(plant).__name__}")
    return {
        "kind": "UncertainLinearModel",
        "A_vertices": plant.A_vertices.tolist(),
        "B_vertices": plant.B_vertices.tolist(),
        "W_d": plant.W_d.tolist(),
        "theta_box": None if plant.theta_box is None else plant.theta_box.tolist(),
        "parameter_names": list(plant.parameter_names),
    }


def plant_from_dict(data: Any) -> UncertainLinearModel:
    """The polytope :func:`plant_to_dict` saved, validated as :meth:`UncertainLinearModel.from_vertices`
    validates its arguments."""
    kind = data.get("kind") if isinstance(data, dict) else None
    if kind == "IntegralAugmented":
        if set(data) != {"kind", "base", "C"}:
            raise InvalidInput(f"a saved IntegralAugmented plant has the keys base and C, got {sorted(data)}")
        return with_integral_action(plant_from_dict(data["base"]), data["C"])
    if kind != "UncertainLinearModel":
        raise InvalidInput(f"a saved plant's kind must be 'UncertainLinearModel' or 'IntegralAugmented', got {kind!r}")
    keys = {"kind", "A_vertices", "B_vertices", "W_d", "theta_box", "parameter_names"}
    if set(data) != keys:
        raise InvalidInput(f"a saved plant has exactly the keys {sorted(keys)}, got {sorted(data)}")
    for key in ("A_vertices", "B_vertices"):
        if not isinstance(data[key], list):
            raise InvalidInput(f"a saved plant's {key} must be a list of matrices, got {type(data[key]).__name__}")
    names = data["parameter_names"]
    if not (isinstance(names, list) and all(isinstance(nm, str) for nm in names)):
        raise InvalidInput(f"a saved plant's parameter_names must be a list of strings, got {names!r}")
    return UncertainLinearModel.from_vertices(
        [_matrix(a, f"A_vertices[{k}]") for k, a in enumerate(data["A_vertices"])],
        [_matrix(b, f"B_vertices[{k}]") for k, b in enumerate(data["B_vertices"])],
        W_d=data["W_d"], theta_box=data["theta_box"], parameter_names=names or None,
    )
