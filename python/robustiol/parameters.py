"""The uncertain parameters θ: one object for their names, symbols, nominal values, box and coordinates.

Every stage of robustiol speaks of θ through a :class:`ParameterSpace` — the model builds it from
its :class:`Uncertain` parameters, the compiled closed loop and its simulator carry it, Monte
Carlo studies draw from its box, results are labelled by its names — so θ is given the same way
everywhere:

* one value per parameter: ``None`` (the nominal θ_o), a mapping parameter → value whose keys are
  sympy Symbols or their names (parameters left out are nominal), or a (p,) array in the model's
  parameter order;
* many values (a sweep): a mapping parameter → (N,) array, or an (N, p) array (an (N,) array
  when p = 1).

All of these are *physical* values (the units of the model, e.g. A2 in 1/min). Lemma 2 works in
coordinates centred on θ_o (:class:`Coordinates`), one choice per parameter:

* ``"relative"``: θ_k = (p_k,o − p_k) / p_k,o — the paper's eq. (67). Note the sign: θ_k > 0
  means the parameter is *below* its nominal value (θ = +0.85 is A2 = 0.15·A2,o = 1.8e5 for the
  CSTR), so the box Θ is [(p_o − high)/p_o, (p_o − low)/p_o].
* ``"absolute"``: θ_k = p_k − p_k,o, in the parameter's units.

This is the only place that convention is written down; everything else calls
:meth:`Coordinates.to_theta` and :meth:`Coordinates.to_physical`.

:class:`Box` is the axis-aligned box of named coordinates that both parameter boxes and boxes of
initial states use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import InvalidInput, InvalidModel

__all__ = ["Uncertain", "Box", "ParameterSpace", "Coordinates", "KINDS"]

#: The coordinate choices of Lemma 2 (see the module docstring).
KINDS: tuple[str, ...] = ("relative", "absolute")


def finite_float(value: Any, what: str, error: type[Exception] = InvalidModel) -> float:
    """``float(value)``, or ``error`` naming ``what`` when it is not a finite real number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{what} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise error(f"{what} must be finite, got {v}")
    return v


@dataclass(frozen=True)
class Uncertain:
    """An uncertain parameter: nominal value θ_o and the interval [low, high] of the box Θ.

    Parameters
    ----------
    nominal : float
        The value the inner loop is built on (θ_o of eq. 21).
    low, high : float
        Bounds, ``low ≤ nominal ≤ high``, all finite.
    """

    nominal: float
    low: float
    high: float

    def __post_init__(self) -> None:
        nominal = finite_float(self.nominal, "Uncertain: nominal")
        low = finite_float(self.low, "Uncertain: low")
        high = finite_float(self.high, "Uncertain: high")
        if low > high:
            raise InvalidModel(f"Uncertain: low = {low} > high = {high}")
        if not low <= nominal <= high:
            raise InvalidModel(f"Uncertain: nominal = {nominal} is outside [low, high] = [{low}, {high}]")
        object.__setattr__(self, "nominal", nominal)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def __repr__(self) -> str:
        return f"Uncertain({self.nominal:g}, {self.low:g}, {self.high:g})"


class Box:
    """An axis-aligned box of named coordinates (plain data; pickles).

    Parameters
    ----------
    low, high : (d,) array_like
        Bounds, finite, ``low <= high`` (equal bounds fix a coordinate).
    names : sequence of d str
        Coordinate names (parameters or states).
    """

    def __init__(self, low: Any, high: Any, names: Sequence[str], *, what: str = "box"):
        lo = np.array(low, dtype=np.float64).reshape(-1)
        hi = np.array(high, dtype=np.float64).reshape(-1)
        names = tuple(str(s) for s in names)
        if lo.shape != hi.shape or lo.shape != (len(names),):
            raise InvalidInput(
                f"{what} needs one (low, high) pair per coordinate {list(names)}, got "
                f"{lo.size} lows and {hi.size} highs"
            )
        bad = ~(np.isfinite(lo) & np.isfinite(hi))
        if bad.any():
            raise InvalidInput(f"{what} has non-finite bounds for {[names[i] for i in np.flatnonzero(bad)]}")
        inv = lo > hi
        if inv.any():
            detail = ", ".join(f"{names[i]}: low {float(lo[i])!r} > high {float(hi[i])!r}" for i in np.flatnonzero(inv))
            raise InvalidInput(f"{what} has low > high ({detail})")
        self.low, self.high, self.names = lo, hi, names

    @property
    def d(self) -> int:
        """Number of coordinates."""
        return int(self.low.size)

    def to_dict(self) -> dict[str, list[float]]:
        """``{name: [low, high]}`` (JSON-friendly; exact float round trip)."""
        return {n: [float(a), float(b)] for n, a, b in zip(self.names, self.low, self.high)}

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each row of ``points`` (N, d) lies in the box."""
        p = np.asarray(points, dtype=np.float64)
        return np.all((p >= self.low) & (p <= self.high), axis=-1)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Box)
            and self.names == other.names
            and np.array_equal(self.low, other.low)
            and np.array_equal(self.high, other.high)
        )

    def __repr__(self) -> str:
        inner = ", ".join(f"{n}=[{a:.6g}, {b:.6g}]" for n, a, b in zip(self.names, self.low, self.high))
        return f"Box({inner})"


class ParameterSpace:
    """The uncertain parameters θ of a model: names, sympy symbols, nominal θ_o and the box Θ.

    Build it with :meth:`from_uncertain` (what :class:`robustiol.Model` does) or
    :meth:`from_names` (a hand-built simulator, whose box may be unknown). Plain data; pickles.

    Attributes
    ----------
    names : tuple of p str
    symbols : tuple of p sympy Symbol
        The symbols the model's expressions use (``Symbol(name)`` for :meth:`from_names`).
    nominal : (p,) ndarray
        θ_o, physical units.
    low, high : (p,) ndarray or None
        The box Θ, physical units; None when not known.
    """

    def __init__(
        self,
        symbols: Sequence[sp.Symbol],
        nominal: Any,
        low: Any = None,
        high: Any = None,
    ):
        self.symbols = tuple(symbols)
        self.names = tuple(s.name for s in self.symbols)
        p = len(self.names)
        self.nominal = np.array(nominal, dtype=np.float64).reshape(-1)
        if self.nominal.shape != (p,):
            raise InvalidInput(f"theta_nominal must have {p} entries ({list(self.names)}), got {self.nominal.size}")
        if not np.isfinite(self.nominal).all():
            raise InvalidInput(f"theta_nominal has non-finite entries at {np.flatnonzero(~np.isfinite(self.nominal)).tolist()}")
        if (low is None) != (high is None):
            raise InvalidInput("give both bounds of the parameter box or neither")
        if low is None:
            self.low = self.high = None
        else:
            box = Box(low, high, self.names, what="parameter box")
            self.low, self.high = box.low, box.high

    @classmethod
    def from_uncertain(cls, parameters: Mapping[sp.Symbol, Uncertain]) -> "ParameterSpace":
        """The space of a model's ``{Symbol: Uncertain(nominal, low, high)}``."""
        syms = list(parameters)
        return cls(
            syms,
            [parameters[s].nominal for s in syms],
            [parameters[s].low for s in syms],
            [parameters[s].high for s in syms],
        )

    @classmethod
    def from_names(cls, names: Sequence[str], nominal: Any = None, box: Any = None) -> "ParameterSpace":
        """A space known by names only (e.g. a tape's slots): θ_o = ``nominal`` (default 0),
        ``box`` a (p, 2) array_like of (low, high) or None."""
        syms = [sp.Symbol(str(n)) for n in names]
        nom = np.zeros(len(syms)) if nominal is None else nominal
        if box is None:
            return cls(syms, nom)
        b = np.asarray(box, dtype=np.float64).reshape(len(syms), 2)
        return cls(syms, nom, b[:, 0], b[:, 1])

    # --- plain data ---------------------------------------------------------------------------

    @property
    def p(self) -> int:
        """Number of parameters."""
        return len(self.names)

    def __len__(self) -> int:
        return self.p

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ParameterSpace):
            return NotImplemented
        same_box = (self.low is None and other.low is None) or (
            self.low is not None and other.low is not None
            and np.array_equal(self.low, other.low) and np.array_equal(self.high, other.high)  # type: ignore[arg-type]
        )
        return self.symbols == other.symbols and np.array_equal(self.nominal, other.nominal) and same_box

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        if self.low is None:
            inner = ", ".join(f"{n}={v:g}" for n, v in zip(self.names, self.nominal))
            return f"ParameterSpace({inner}; no box)"
        assert self.high is not None
        inner = ", ".join(
            f"{n}={v:g} ∈ [{a:g}, {b:g}]" for n, v, a, b in zip(self.names, self.nominal, self.low, self.high)
        )
        return f"ParameterSpace({inner})"

    # --- looking parameters up ----------------------------------------------------------------

    def index(self, key: Any) -> int:
        """The position of parameter ``key`` (a Symbol or its name).

        Raises
        ------
        InvalidModel
            (an :class:`~robustiol.errors.InvalidInput`) naming the parameters, when ``key`` is none.
        """
        for i, (s, name) in enumerate(zip(self.symbols, self.names)):
            if key == s or str(key) == name:
                return i
        raise InvalidModel(f"unknown parameter {key!r}; the parameters are {list(self.names)}")

    def symbol(self, key: Any) -> sp.Symbol:
        """The Symbol of parameter ``key`` (a Symbol or its name)."""
        return self.symbols[self.index(key)]

    @property
    def has_box(self) -> bool:
        """Whether the box Θ is known."""
        return self.low is not None

    @property
    def box(self) -> Box:
        """The box Θ as a :class:`Box` (physical units).

        Raises
        ------
        InvalidInput
            When the box is not known (a space built from names only).
        """
        if self.low is None:
            raise InvalidInput(f"the parameter box of {list(self.names)} is not known: give box=(low, high) per parameter")
        return Box(self.low, self.high, self.names)

    # --- values of θ ----------------------------------------------------------------------------

    def vector(self, theta: Any = None, *, what: str = "theta") -> np.ndarray:
        """One value of θ as a (p,) float64 array (physical units).

        Parameters
        ----------
        theta : None, mapping parameter (Symbol or name) → value, or (p,) array_like
            None is θ_o; parameters a mapping leaves out are nominal.

        Raises
        ------
        InvalidInput
            Unknown names, the wrong length, non-finite values.
        """
        if theta is None:
            return self.nominal.copy()
        if isinstance(theta, Mapping):
            row = self.nominal.copy()
            for key, val in theta.items():
                row[self.index(key)] = finite_float(val, f"{what}[{key}]", InvalidInput)
            return row
        try:
            a = np.asarray(theta, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"{what} must be numeric: {exc}") from None
        if a.ndim == 0 and self.p == 1:
            a = a.reshape(1)
        if a.shape != (self.p,):
            raise InvalidInput(f"{what} must have shape ({self.p},) for the parameters {list(self.names)}, got {a.shape}")
        if not np.isfinite(a).all():
            raise InvalidInput(f"{what} has non-finite entries at {np.flatnonzero(~np.isfinite(a)).tolist()}")
        return np.ascontiguousarray(a)

    def matrix(self, theta: Any, *, what: str = "theta") -> np.ndarray:
        """Many values of θ as an (N, p) float64 array (physical units).

        Parameters
        ----------
        theta : mapping parameter (Symbol or name) → (N,) array_like, or (N, p) array_like
            (an (N,) array when p = 1). Parameters a mapping leaves out are nominal.
        """
        if isinstance(theta, Mapping):
            cols = {self.index(k): np.asarray(v, dtype=np.float64).reshape(-1) for k, v in theta.items()}
            if len(cols) != len(theta):
                raise InvalidInput(f"{what} names a parameter twice: {list(theta)}")
            N = len(next(iter(cols.values()))) if cols else 0
            th = np.empty((N, self.p))
            for j in range(self.p):
                col = cols.get(j)
                if col is not None and col.shape != (N,):
                    raise InvalidInput(f"{what}[{self.names[j]}] must have {N} entries, got {col.shape}")
                th[:, j] = col if col is not None else self.nominal[j]
        else:
            try:
                th = np.array(theta, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise InvalidInput(f"{what} must be numeric (N, {self.p}) values: {exc}") from None
            if th.ndim == 1 and self.p == 1:
                th = th.reshape(-1, 1)
            if th.ndim != 2 or th.shape[1] != self.p:
                raise InvalidInput(f"{what} must have shape (N, {self.p}), got {th.shape}")
        if not np.isfinite(th).all():
            raise InvalidInput(f"{what} has non-finite values")
        return np.ascontiguousarray(th)

    def as_dict(self, theta: Any = None) -> dict[str, float]:
        """``{name: value}`` of one θ (any form :meth:`vector` takes)."""
        return {n: float(v) for n, v in zip(self.names, self.vector(theta))}

    def subs(self, theta: Any = None) -> dict[sp.Symbol, sp.Float]:
        """``{Symbol: Float}`` to substitute one θ (default θ_o) into the model's expressions."""
        return {s: sp.Float(float(v)) for s, v in zip(self.symbols, self.vector(theta))}

    def coordinates(self, kinds: Any = "relative", *, reserved: Sequence[str] = ()) -> "Coordinates":
        """Lemma 2's coordinates θ about θ_o (see :class:`Coordinates`).

        Parameters
        ----------
        kinds : {"relative", "absolute"} or mapping parameter → one of them
            Per parameter; parameters a mapping leaves out are relative.
        reserved : sequence of str
            Names the θ symbols must not take (the model's other symbols).
        """
        return Coordinates(self, kinds, reserved=reserved)


class Coordinates:
    """Coordinates θ centred on θ_o in which Lemma 2 writes A(θ), B(θ) (eq. 37).

    θ_k = (p_k,o − p_k)/p_k,o (``"relative"``, eq. 67: positive θ is a *smaller* parameter) or
    θ_k = p_k − p_k,o (``"absolute"``), chosen per parameter. Build with
    :meth:`ParameterSpace.coordinates`.

    Attributes
    ----------
    space : ParameterSpace
    kinds : tuple of p str
    symbols : tuple of p sympy Symbol
        θ_1 … θ_p, named ``theta_<parameter>``.
    names : tuple of p str
    box : (p, 2) ndarray
        Θ in these coordinates, rows (low, high) (requires the space's box).
    """

    def __init__(self, space: ParameterSpace, kinds: Any = "relative", *, reserved: Sequence[str] = ()):
        self.space = space
        if isinstance(kinds, str):
            if kinds not in KINDS:
                raise InvalidInput(f"parametrization must be 'relative' or 'absolute', got {kinds!r}")
            per = [kinds] * space.p
        elif isinstance(kinds, Mapping):
            per = ["relative"] * space.p
            for key, val in kinds.items():
                try:
                    i = space.index(key)
                except InvalidModel as exc:
                    raise InvalidInput(f"parametrization: {exc}") from None
                if val not in KINDS:
                    raise InvalidInput(f"parametrization[{space.symbols[i]}] must be 'relative' or 'absolute', got {val!r}")
                per[i] = val
        else:
            raise InvalidInput(
                f"parametrization must be 'relative', 'absolute' or a mapping parameter → one of them, got {kinds!r}"
            )
        self.kinds = tuple(per)
        for name, kind, nom in zip(space.names, self.kinds, space.nominal):
            if kind == "relative" and nom == 0:
                raise InvalidInput(
                    f"parameter {name} has nominal value 0, so the relative θ = (p_nominal − p)/p_nominal "
                    f"(eq. 67) is undefined; use parametrization='absolute'"
                )
        taken = set(reserved) | set(space.names)
        syms = []
        for name in space.names:
            t = f"theta_{name}"
            while t in taken:
                t += "_"
            syms.append(sp.Symbol(t, real=True))
        self.symbols = tuple(syms)
        self.names = tuple(s.name for s in syms)

    @property
    def p(self) -> int:
        return self.space.p

    def kind(self, k: int) -> str:
        """``"relative"`` or ``"absolute"`` for parameter ``k``."""
        return self.kinds[k]

    @property
    def description(self) -> Any:
        """The kinds as given to :func:`robustiol.characterize`: one str when all agree, else a
        dict parameter name → kind."""
        return self.kinds[0] if len(set(self.kinds)) == 1 else dict(zip(self.space.names, self.kinds))

    @property
    def box(self) -> np.ndarray:
        s = self.space
        if s.low is None or s.high is None:
            raise InvalidInput("the coordinates' box Θ needs the parameter box")
        rows = []
        for kind, nom, lo, hi in zip(self.kinds, s.nominal, s.low, s.high):
            if kind == "relative":
                rows.append(sorted(((nom - hi) / nom, (nom - lo) / nom)))
            else:
                rows.append([lo - nom, hi - nom])
        return np.array(rows, dtype=float).reshape(-1, 2)

    def to_theta(self, parameters: Any) -> np.ndarray:
        """θ (p,) for physical parameter values (any form :meth:`ParameterSpace.vector` takes;
        parameters a mapping leaves out are nominal, θ_k = 0)."""
        values = self.space.vector(parameters, what="parameters")
        nom = self.space.nominal
        return np.array(
            [(n - v) / n if kind == "relative" else v - n for kind, n, v in zip(self.kinds, nom, values)], dtype=float
        )

    def to_physical(self, theta: Any) -> np.ndarray:
        """Physical parameter values (p,) for θ (a (p,) array_like)."""
        th = np.atleast_1d(np.asarray(theta, dtype=float)).reshape(-1)
        if th.shape != (self.p,):
            raise InvalidInput(f"theta must have {self.p} entries ({list(self.names)}), got {th.size}")
        nom = self.space.nominal
        return np.array(
            [n * (1 - t) if kind == "relative" else n + t for kind, n, t in zip(self.kinds, nom, th)], dtype=float
        )

    def substitution(self) -> dict[sp.Symbol, sp.Expr]:
        """Each parameter Symbol as an expression in θ: p_o·(1 − θ) or p_o + θ."""
        out: dict[sp.Symbol, sp.Expr] = {}
        for s, th, kind, nom in zip(self.space.symbols, self.symbols, self.kinds, self.space.nominal):
            out[s] = sp.Float(float(nom)) * (1 - th) if kind == "relative" else sp.Float(float(nom)) + th
        return out

    def __repr__(self) -> str:
        return f"Coordinates({', '.join(f'{n} ({k})' for n, k in zip(self.names, self.kinds))})"
