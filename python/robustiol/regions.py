"""LMI pole regions (paper eq. 46; Chilali & Gahinet 1996).

An LMI region is D = {s ∈ ℂ : f_D(s) = L + s M + s̄ Mᵀ ≺ 0} with L = Lᵀ ∈ ℝ^{d×d} and
M ∈ ℝ^{d×d}. A matrix A has all its eigenvalues in D if and only if there is X = Xᵀ ≻ 0 with

    M_D(A, X) = L ⊗ X + M ⊗ (A X) + Mᵀ ⊗ (A X)ᵀ ≺ 0,

and for state feedback (A X → A X + B Y, K = Y X⁻¹) this is the LMI that
:func:`robustiol.synthesize` adds at every vertex. Intersections stack the blocks
(block-diagonal L and M).

================================  ===========================  ===============================
region                            L                            M
================================  ===========================  ===============================
``HalfPlane(α)``: Re s < −α       2α                           1
``Disk(c, r)``: abs(s − c) < r    [[−r, −c], [−c, −r]]         [[0, 1], [0, 0]]
``ConicSector(t)``                0 (2×2)                      [[sin t, cos t], [−cos t, sin t]]
``VerticalStrip(lo, hi)``         diag(−2 hi, 2 lo)            diag(1, −1)
``HorizontalStrip(ω)``            −2ω I₂                       [[0, −1], [1, 0]]
================================  ===========================  ===============================

(the disk's centre c = −q is real; the conic sector has its apex at 0, opens to the left and
has half-angle t measured from the negative real axis, so it is the set of poles with damping
ratio > cos t. The horizontal strip's L is −2ω I, not −ω I: f(s) has eigenvalues
−2ω ± 2·abs(Im s).)

Every region here is convex and symmetric about the real axis, so an intersection is empty if
and only if it contains no real point; :meth:`Region.real_interval` gives that exact test.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np

from .errors import InvalidInput

__all__ = [
    "Region",
    "HalfPlane",
    "Disk",
    "ConicSector",
    "VerticalStrip",
    "HorizontalStrip",
    "Intersection",
    "as_region",
    "region_to_dict",
    "region_from_dict",
]


def _real(value: object, name: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise InvalidInput(f"{name} must be finite, got {v}")
    return v


class Region:
    """Base class: an LMI region {s : L + sM + s̄Mᵀ ≺ 0}.

    Subclasses define :attr:`L`, :attr:`M`, :meth:`contains` (closed-form geometry,
    independent of the LMI) and :meth:`real_interval`.
    """

    #: (d, d) symmetric real array
    L: np.ndarray
    #: (d, d) real array
    M: np.ndarray

    def contains(self, s: complex | np.ndarray) -> bool | np.ndarray:
        """Whether s lies strictly inside the region.

        Parameters
        ----------
        s : complex or array_like of complex
            Point(s) in the complex plane.

        Returns
        -------
        ``numpy.bool_`` or (...) bool ndarray
        """
        raise NotImplementedError

    def real_interval(self) -> tuple[float, float]:
        """The open interval (lo, hi) of real points in the region (lo ≥ hi: none)."""
        raise NotImplementedError

    def characteristic(self, s: complex) -> np.ndarray:
        """f_D(s) = L + sM + s̄Mᵀ, a (d, d) Hermitian matrix; s ∈ D iff it is ≺ 0."""
        s = complex(s)
        return self.L + s * self.M + s.conjugate() * self.M.T

    def lmi(self, A: np.ndarray, X: np.ndarray) -> np.ndarray:
        """M_D(A, X) = L ⊗ X + M ⊗ (AX) + Mᵀ ⊗ (AX)ᵀ as a numpy array.

        Parameters
        ----------
        A : (n, n) array_like
        X : (n, n) array_like, symmetric

        Returns
        -------
        (d·n, d·n) ndarray, symmetric; all eigenvalues of A lie in D if it is ≺ 0 for some
        X ≻ 0 (for X = I and a normal A it is ≺ 0 exactly when they do).
        """
        A = np.asarray(A, dtype=float)
        X = np.asarray(X, dtype=float)
        AX = A @ X
        return np.kron(self.L, X) + np.kron(self.M, AX) + np.kron(self.M.T, AX.T)

    @property
    def parts(self) -> tuple["Region", ...]:
        """The elementary regions this one intersects (itself for an elementary region)."""
        return (self,)

    def __and__(self, other: "Region") -> "Intersection":
        if not isinstance(other, Region):
            return NotImplemented
        return Intersection(list(self.parts) + list(other.parts))

    def is_empty(self) -> bool:
        """True if no complex number lies in the region (exact, see the module docstring)."""
        lo, hi = self.real_interval()
        return not lo < hi


class HalfPlane(Region):
    """Re s < −α (α > 0 asks for a decay rate of at least α).

    Parameters
    ----------
    alpha : float
        Any real number (α = 0: the open left half-plane).
    """

    def __init__(self, alpha: float = 0.0) -> None:
        self.alpha = _real(alpha, "alpha")
        self.L = np.array([[2.0 * self.alpha]])
        self.M = np.array([[1.0]])

    def contains(self, s):
        return np.real(s) < -self.alpha

    def real_interval(self):
        return (-math.inf, -self.alpha)

    def __repr__(self) -> str:
        return f"HalfPlane(alpha={self.alpha:g})"


class Disk(Region):
    """abs(s − center) < radius, with a real centre.

    Parameters
    ----------
    center : float
        Real centre (e.g. −q for a disk centred at −q on the negative real axis).
    radius : float
        Positive radius.
    """

    def __init__(self, center: float, radius: float) -> None:
        self.center = _real(center, "center")
        self.radius = _real(radius, "radius")
        if self.radius <= 0:
            raise InvalidInput(f"Disk radius must be > 0, got {self.radius}")
        q = -self.center
        self.L = np.array([[-self.radius, q], [q, -self.radius]])
        self.M = np.array([[0.0, 1.0], [0.0, 0.0]])

    def contains(self, s):
        return np.abs(np.asarray(s) - self.center) < self.radius

    def real_interval(self):
        return (self.center - self.radius, self.center + self.radius)

    def __repr__(self) -> str:
        return f"Disk(center={self.center:g}, radius={self.radius:g})"


class ConicSector(Region):
    """The sector abs(Im s) < −Re s · tan(t): apex 0, half-angle t from the negative real axis.

    Every pole in it has damping ratio ζ = −Re s/abs(s) > cos t.

    Parameters
    ----------
    half_angle : float
        t in radians, 0 < t < π/2 (use :meth:`from_damping_ratio` for ζ).
    """

    def __init__(self, half_angle: float) -> None:
        t = _real(half_angle, "half_angle")
        if not 0 < t < math.pi / 2:
            raise InvalidInput(f"ConicSector half_angle must be in (0, π/2) radians, got {t}")
        self.half_angle = t
        st, ct = math.sin(t), math.cos(t)
        self.L = np.zeros((2, 2))
        self.M = np.array([[st, ct], [-ct, st]])

    @classmethod
    def from_damping_ratio(cls, zeta: float) -> "ConicSector":
        """The sector of poles with damping ratio > ζ (0 < ζ < 1): half-angle arccos ζ."""
        z = _real(zeta, "zeta")
        if not 0 < z < 1:
            raise InvalidInput(f"damping ratio must be in (0, 1), got {z}")
        return cls(math.acos(z))

    @property
    def damping_ratio(self) -> float:
        return math.cos(self.half_angle)

    def contains(self, s):
        s = np.asarray(s)
        return np.abs(np.imag(s)) < -np.real(s) * math.tan(self.half_angle)

    def real_interval(self):
        return (-math.inf, 0.0)

    def __repr__(self) -> str:
        return f"ConicSector(half_angle={self.half_angle:g})  # damping > {self.damping_ratio:.4g}"


class VerticalStrip(Region):
    """low < Re s < high (the table's −h < Re s < −α is ``VerticalStrip(-h, -alpha)``).

    Parameters
    ----------
    low, high : float
        Bounds with low < high.
    """

    def __init__(self, low: float, high: float) -> None:
        self.low = _real(low, "low")
        self.high = _real(high, "high")
        if not self.low < self.high:
            raise InvalidInput(f"VerticalStrip needs low < high, got {self.low} ≥ {self.high}")
        self.L = np.diag([-2.0 * self.high, 2.0 * self.low])
        self.M = np.diag([1.0, -1.0])

    def contains(self, s):
        x = np.real(s)
        return (self.low < x) & (x < self.high)

    def real_interval(self):
        return (self.low, self.high)

    def __repr__(self) -> str:
        return f"VerticalStrip(low={self.low:g}, high={self.high:g})"


class HorizontalStrip(Region):
    """abs(Im s) < ω (bounds the oscillation frequency of every pole).

    Parameters
    ----------
    omega : float
        Positive half-width.
    """

    def __init__(self, omega: float) -> None:
        self.omega = _real(omega, "omega")
        if self.omega <= 0:
            raise InvalidInput(f"HorizontalStrip omega must be > 0, got {self.omega}")
        self.L = -2.0 * self.omega * np.eye(2)
        self.M = np.array([[0.0, -1.0], [1.0, 0.0]])

    def contains(self, s):
        return np.abs(np.imag(s)) < self.omega

    def real_interval(self):
        return (-math.inf, math.inf)

    def __repr__(self) -> str:
        return f"HorizontalStrip(omega={self.omega:g})"


class Intersection(Region):
    """The intersection of elementary regions (block-diagonal L and M).

    Parameters
    ----------
    regions : sequence of Region
        At least one; nested intersections are flattened.
    """

    def __init__(self, regions: Iterable[Region]) -> None:
        parts: list[Region] = []
        for r in regions:
            if not isinstance(r, Region):
                raise InvalidInput(f"an intersection takes Region objects, got {r!r}")
            parts.extend(r.parts)
        if not parts:
            raise InvalidInput("an intersection needs at least one region")
        self._parts = tuple(parts)
        d = sum(p.L.shape[0] for p in parts)
        self.L = np.zeros((d, d))
        self.M = np.zeros((d, d))
        i = 0
        for p in parts:
            k = p.L.shape[0]
            self.L[i : i + k, i : i + k] = p.L
            self.M[i : i + k, i : i + k] = p.M
            i += k

    @property
    def parts(self) -> tuple[Region, ...]:
        return self._parts

    def contains(self, s):
        out = self._parts[0].contains(s)
        for p in self._parts[1:]:
            out = out & p.contains(s)
        return out

    def real_interval(self):
        lo, hi = -math.inf, math.inf
        for p in self._parts:
            a, b = p.real_interval()
            lo, hi = max(lo, a), min(hi, b)
        return (lo, hi)

    def __repr__(self) -> str:
        return " & ".join(repr(p).split("  #")[0] for p in self._parts)


def as_region(region: Region | Sequence[Region] | None) -> Region | None:
    """Normalize a region argument: None, a Region, or a list of regions (their intersection).

    Raises
    ------
    InvalidInput
        Not a region, or an empty intersection (e.g. a half-plane and a disk that do not meet).
    """
    if region is None:
        return None
    if isinstance(region, Region):
        r = region
    elif isinstance(region, (list, tuple)):
        r = Intersection(region)
    else:
        raise InvalidInput(
            f"region must be a robustiol.regions.Region or a list of them, got {type(region).__name__}"
        )
    if r.is_empty():
        raise InvalidInput(
            f"the pole region {r!r} is empty (its parts share no point); "
            "relax a bound so they overlap"
        )
    return r


#: The elementary regions by name, with their constructor parameters (what
#: :func:`region_to_dict` saves).
_PARAMETERS: dict[str, tuple[type[Region], tuple[str, ...]]] = {
    cls.__name__: (cls, params)
    for cls, params in (
        (HalfPlane, ("alpha",)),
        (Disk, ("center", "radius")),
        (ConicSector, ("half_angle",)),
        (VerticalStrip, ("low", "high")),
        (HorizontalStrip, ("omega",)),
    )
}


def region_to_dict(region: Region | None) -> list[dict[str, Any]] | None:
    """A region as JSON-ready data: the list of its elementary parts, each
    ``{"kind": "Disk", "center": -3.0, "radius": 8.0}`` (None for no region)."""
    if region is None:
        return None
    out = []
    for part in region.parts:
        kind = type(part).__name__
        if kind not in _PARAMETERS:
            raise InvalidInput(f"cannot save a region of type {kind}")
        out.append({"kind": kind, **{k: float(getattr(part, k)) for k in _PARAMETERS[kind][1]}})
    return out


def region_from_dict(data: Any) -> Region | None:
    """The region :func:`region_to_dict` saved (validated: known kinds, the parameters each
    needs, finite numbers; the constructors check their ranges)."""
    if data is None:
        return None
    if not isinstance(data, list) or not data:
        raise InvalidInput(f"a saved region must be a non-empty list of parts, got {data!r}")
    parts: list[Region] = []
    for i, d in enumerate(data):
        kind = d.get("kind") if isinstance(d, dict) else None
        if kind not in _PARAMETERS:
            raise InvalidInput(f"region part {i}: unknown kind {kind!r}; expected one of {sorted(_PARAMETERS)}")
        cls, params = _PARAMETERS[kind]
        want = set(params) | {"kind"}
        if set(d) != want:
            raise InvalidInput(f"region part {i} ({kind}) must have exactly the keys {sorted(want)}, got {sorted(d)}")
        parts.append(cls(*(d[k] for k in params)))
    return parts[0] if len(parts) == 1 else Intersection(parts)
