"""Samples of the uncertain parameters θ over their box Θ, and of initial states x0 over a box.

A *box* is given per coordinate as ``(low, high)``: a mapping name → (low, high), a
``(d, 2)`` array (one row per coordinate), or a pair ``(low, high)`` of length-d arrays
(d ≠ 2: a 2×2 array is always read as rows). :func:`sample_box` draws ``n``
points from it with one of :data:`SAMPLERS`:

=============  ==============================================================================
``uniform``    independent uniform draws from a seeded :class:`numpy.random.Generator`
``lhs``        Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`, scrambled, seeded)
``sobol``      scrambled Sobol' points (:class:`scipy.stats.qmc.Sobol`, seeded; n a power of
               two keeps its balance properties)
``grid``       a tensor grid with ``n`` points per coordinate (n**d points, endpoints included)
``vertices``   the 2**d corners of the box (``n`` must be None or 2**d)
=============  ==============================================================================

Values are physical (the box's own units); the same ``seed`` gives the same samples on every
machine. :func:`scaled_box` shrinks or grows a box about the nominal θ_o, as the robustness
margin does. :class:`~robustiol.parameters.Box` is the box type (re-exported here).
"""

from __future__ import annotations

import itertools
import warnings
from typing import Any, Mapping, Sequence

import numpy as np

from . import checks
from .errors import InvalidInput
from .parameters import Box

__all__ = ["SAMPLERS", "Box", "as_box", "scaled_box", "sample_unit", "sample_box", "map_unit", "free_dimensions", "map_joint"]

#: The sampler names :func:`sample_box` accepts.
SAMPLERS: tuple[str, ...] = ("uniform", "lhs", "sobol", "grid", "vertices")


def as_box(box: Any, names: Sequence[str], *, what: str = "box") -> Box:
    """Reads a box in any of the accepted forms (see the module docstring).

    Parameters
    ----------
    box : Box, mapping name → (low, high), (d, 2) array_like or (low, high) pair of (d,)
    names : sequence of d str
        The coordinates, in order; a mapping must name each exactly once.
    """
    names = tuple(str(s) for s in names)
    if isinstance(box, Box):
        if box.names != names:
            raise InvalidInput(f"{what} is over {list(box.names)}, expected {list(names)}")
        return box
    if box is None:
        raise InvalidInput(f"{what} is required (one (low, high) pair per coordinate {list(names)})")
    if isinstance(box, Mapping):
        keys = [str(k) for k in box]
        unknown = [k for k in keys if k not in names]
        missing = [n for n in names if n not in keys]
        if unknown or missing:
            raise InvalidInput(
                f"{what} must give (low, high) for exactly {list(names)}"
                + (f"; unknown {unknown}" if unknown else "")
                + (f"; missing {missing}" if missing else "")
            )
        vals = {str(k): v for k, v in box.items()}
        pairs = []
        for n in names:
            try:
                lo, hi = vals[n]
            except (TypeError, ValueError):
                raise InvalidInput(f"{what}[{n!r}] must be a (low, high) pair, got {vals[n]!r}") from None
            pairs.append((lo, hi))
        try:
            arr = np.array(pairs, dtype=np.float64).reshape(len(names), 2)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"{what} bounds must be numbers: {exc}") from None
        return Box(arr[:, 0], arr[:, 1], names, what=what)
    try:
        arr = np.array(box, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{what} must be numeric (low, high) pairs: {exc}") from None
    d = len(names)
    if arr.shape == (d, 2):
        return Box(arr[:, 0], arr[:, 1], names, what=what)
    if arr.shape == (2, d):
        return Box(arr[0], arr[1], names, what=what)
    if arr.shape == (2,) and d == 1:
        return Box(arr[:1], arr[1:], names, what=what)
    raise InvalidInput(f"{what} must have shape ({d}, 2) for coordinates {list(names)}, got {arr.shape}")


def scaled_box(box: Box, nominal: Any, s: float) -> Box:
    """The box scaled by ``s`` about ``nominal``: θ_o + s·(low − θ_o) … θ_o + s·(high − θ_o).

    ``s = 1`` is the box itself, ``s = 0`` the nominal point; the nominal must lie in the box.
    """
    th = np.array(nominal, dtype=np.float64).reshape(-1)
    if th.shape != box.low.shape:
        raise InvalidInput(f"nominal must have {box.d} entries, got {th.size}")
    if not box.contains(th[None, :])[0]:
        raise InvalidInput(f"nominal {th.tolist()} is outside {box!r}")
    s = float(s)
    if not (np.isfinite(s) and s >= 0):
        raise InvalidInput(f"the scaling s must be finite and ≥ 0, got {s}")
    return Box(th + s * (box.low - th), th + s * (box.high - th), box.names)


def _check_n(n: Any, what: str = "n") -> int:
    return checks.integer(n, what, minimum=1)


def sample_unit(n: Any, d: int, method: str = "uniform", seed: Any = 0) -> np.ndarray:
    """Points of the unit cube [0, 1]^d, shape (N, d) (N = n, n**d for ``grid``, 2**d for
    ``vertices``).

    Parameters
    ----------
    n : int or None
        Number of samples (points per coordinate for ``grid``; None or 2**d for ``vertices``).
    d : int
        Dimension.
    method : str
        One of :data:`SAMPLERS`.
    seed : int or numpy.random.SeedSequence
        Seed of the random samplers (``uniform``, ``lhs``, ``sobol``).
    """
    if method not in SAMPLERS:
        raise InvalidInput(f"unknown sampler {method!r}; choose one of {list(SAMPLERS)} or pass an array")
    if d == 0:
        return np.zeros((1 if n is None else _check_n(n), 0))
    if method == "vertices":
        if n is not None and _check_n(n) != 2**d:
            raise InvalidInput(f"the 'vertices' sampler gives 2**{d} = {2**d} samples; got n = {n}")
        return np.array(list(itertools.product((0.0, 1.0), repeat=d)), dtype=np.float64)
    if n is None:
        raise InvalidInput(f"the {method!r} sampler needs n (a positive integer)")
    n = _check_n(n)
    if method == "grid":
        if n == 1:
            axis = np.array([0.5])
        else:
            axis = np.linspace(0.0, 1.0, n)
        mesh = np.meshgrid(*([axis] * d), indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)
    rng = np.random.default_rng(seed)
    if method == "uniform":
        return rng.random((n, d))
    from scipy.stats import qmc

    cls = qmc.LatinHypercube if method == "lhs" else qmc.Sobol
    try:
        eng = cls(d=d, scramble=True, rng=rng)
    except TypeError:  # SciPy < 1.15 names it seed
        eng = cls(d=d, scramble=True, seed=rng)
    if method == "lhs":
        return eng.random(n)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*balance properties.*")
        return eng.random(n)


def sample_box(box: Box, n: Any = None, method: str = "uniform", seed: Any = 0) -> np.ndarray:
    """Samples of ``box`` in physical units, shape (N, d); see :func:`sample_unit` for N.

    Coordinates with ``low == high`` are returned exactly as that value.

    Parameters
    ----------
    box : Box
    n : int or None
        Samples (points per coordinate for ``grid``; None or 2**d for ``vertices``).
    method : str
        One of :data:`SAMPLERS`.
    seed : int or numpy.random.SeedSequence
        Seed of the random samplers.
    """
    u = sample_unit(n, box.d, method, seed)
    return map_unit(u, box)


def map_unit(u: np.ndarray, box: Box) -> np.ndarray:
    """Points ``u`` (N, d) of the unit cube mapped into ``box``, with the unit cube's faces
    landing exactly on the box's bounds."""
    out = box.low + u * (box.high - box.low)
    # Exact endpoints (and fixed coordinates), whatever the rounding of low + 1·(high − low).
    out = np.where(u == 1.0, box.high, out)
    return np.where(u == 0.0, box.low, out)


def free_dimensions(boxes: Sequence[Box]) -> int:
    """How many coordinates of ``boxes`` are free (low < high): the dimension of a joint design."""
    return int(sum(np.count_nonzero(b.high > b.low) for b in boxes))


def map_joint(u: np.ndarray, boxes: Sequence[Box]) -> list[np.ndarray]:
    """One joint design ``u`` (N, :func:`free_dimensions`) of the unit cube over the free
    coordinates of ``boxes``, mapped back to each box: a list of (N, box.d) arrays, the fixed
    coordinates (low == high) exactly at their value."""
    parts, col = [], 0
    for b in boxes:
        f = np.flatnonzero(b.high > b.low)
        ub = np.zeros((u.shape[0], b.d))
        ub[:, f] = u[:, col : col + f.size]
        col += f.size
        parts.append(map_unit(ub, b))
    return parts
