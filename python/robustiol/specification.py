"""Specifications: what a closed-loop trajectory must do to *pass*.

A trajectory's status (:data:`robustiol.engine.STATUS_NAMES`) says only how its integration
ended — ``ok`` means it reached the final time with finite states, not that the loop did
anything useful. A :class:`Specification` judges each trajectory against criteria on its
metrics; :func:`robustiol.montecarlo`, :func:`robustiol.compare`,
:func:`robustiol.robustness_margin`, :func:`robustiol.worst_case` and the report count
*passing* samples by it.

The default specification asks for the least a regulator must do: the integration ends ``ok``
and every output has settled into its settling band by the final time. The band is the
simulator's, max(settle_rel·|y_i(t0) − y_ref,i|, settle_abs_i) (default 2 % of the initial
deviation); a specification may set its own (``settle_rel``, ``settle_abs``), which the study
then applies to the simulator. An output that starts at its set-point has a band of
``settle_abs`` alone — give one in the output's units when outputs start there.

Further criteria, each one value for every output (or input, or state) or one per output, in
the model's units: ``settling_time`` (settled no later than), ``final_dev`` (|y_i − y_ref,i| at
the final time), ``max_dev`` (at every accepted point), ``overshoot`` (past the set-point on the
side away from the start), ``max_abs_u`` (|u_j| at every accepted point, after the limits), and
``region`` (every state within a box at every accepted point). All are judged on the engine's
metrics, which are evaluated at the integrator's accepted points: an excursion between two
accepted points can be missed (tighten the tolerances to see more).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .engine import STATUS_NAMES
from .errors import InvalidInput
from .parameters import Box

__all__ = ["Specification", "Verdict", "CRITERIA"]

#: The criteria a specification can hold, in the order they are reported. ``status`` is the
#: integration itself (anything but ``ok`` fails it).
CRITERIA: tuple[str, ...] = ("status", "settled", "settling_time", "final_dev", "max_dev", "overshoot", "max_abs_u", "region")

_BOUNDS = ("settling_time", "final_dev", "max_dev", "overshoot", "max_abs_u")
_OK = STATUS_NAMES.index("ok")


def _bound(value: Any, name: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"Specification: {name} must be a number or one number per output, got {value!r}: {exc}") from None
    if a.size == 0 or np.isnan(a).any() or (a < 0).any():
        raise InvalidInput(f"Specification: {name} must be ≥ 0 (one value, or one per output), got {value!r}")
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class Verdict:
    """How each sample fared against a :class:`Specification`.

    Attributes
    ----------
    passed : (N,) bool ndarray
    failed : dict criterion → (N,) bool ndarray
        For every criterion the specification holds (see :data:`CRITERIA`), the samples that
        fail it. A sample whose integration did not end ``ok`` fails ``status`` and is not
        judged further.
    specification : Specification
    """

    passed: np.ndarray
    failed: dict[str, np.ndarray]
    specification: "Specification"

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.passed.shape[0])

    def fraction_passed(self) -> float:
        """Fraction of the samples that pass (NaN when there are none)."""
        return float(np.mean(self.passed)) if self.n else float("nan")

    def counts(self) -> dict[str, int]:
        """How many samples fail each criterion (criteria nobody fails are left out)."""
        return {k: int(v.sum()) for k, v in self.failed.items() if v.any()}

    def __repr__(self) -> str:
        fails = ", ".join(f"{k} {v}" for k, v in self.counts().items()) or "none"
        return f"Verdict({int(self.passed.sum())} of {self.n} pass; failing: {fails})"


@dataclass(frozen=True)
class Specification:
    """What a trajectory must do to pass (see the module docstring).

    Parameters
    ----------
    settled : bool
        Every output inside its settling band at the final time (a finite settling time).
    settling_time : float or (m,) array_like, optional
        Settled no later than this (model time units).
    final_dev, max_dev, overshoot : float or (m,) array_like, optional
        Bounds on |y_i − y_ref,i| at the final time, at every accepted point, and on the
        overshoot past the set-point (output units).
    max_abs_u : float or (m,) array_like, optional
        Bound on |u_j| at every accepted point (input units).
    region : mapping state name → (low, high), or (n, 2) array_like, optional
        Every state within this box at every accepted point.
    settle_rel : float, optional
        The settling band's fraction of the initial deviation, applied to the simulator the
        study runs (default: the simulator's, 0.02 unless set).
    settle_abs : float or (m,) array_like, optional
        The band's floor in output units, likewise (default: the simulator's, 0).

    Examples
    --------
    >>> from robustiol import Specification
    >>> Specification()                                       # ends ok, settled by t_final
    Specification(settled)
    >>> Specification(final_dev=[1e-3, 0.05], settle_abs=[1e-3, 0.1])
    Specification(settled; final_dev ≤ [0.001, 0.05]; band max(settle_rel·|e0|, [0.001, 0.1]))
    """

    settled: bool = True
    settling_time: Any = None
    final_dev: Any = None
    max_dev: Any = None
    overshoot: Any = None
    max_abs_u: Any = None
    region: Any = None
    settle_rel: float | None = None
    settle_abs: Any = None
    _region_box: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.settled, (bool, np.bool_)):
            raise InvalidInput(f"Specification: settled must be True or False, got {self.settled!r}")
        for name in _BOUNDS:
            object.__setattr__(self, name, _bound(getattr(self, name), name))
        if self.settle_rel is not None:
            rel = float(self.settle_rel)
            if not (math.isfinite(rel) and rel >= 0):
                raise InvalidInput(f"Specification: settle_rel must be finite and ≥ 0, got {self.settle_rel!r}")
            object.__setattr__(self, "settle_rel", rel)
        object.__setattr__(self, "settle_abs", _bound(self.settle_abs, "settle_abs"))
        if self.region is not None:
            region = self.region
            if isinstance(region, Box):
                region = region.to_dict()
            if isinstance(region, Mapping):
                pairs = {str(k): tuple(float(v) for v in pair) for k, pair in region.items()}
            else:
                arr = np.asarray(region, dtype=np.float64)
                if arr.ndim != 2 or arr.shape[1] != 2:
                    raise InvalidInput(f"Specification: region must be a mapping state → (low, high) or an (n, 2) array, got shape {arr.shape}")
                pairs = {str(i): (float(lo), float(hi)) for i, (lo, hi) in enumerate(arr)}
            for k, (lo, hi) in pairs.items():
                if not lo <= hi or math.isnan(lo) or math.isnan(hi):
                    raise InvalidInput(f"Specification: region[{k}] = ({lo}, {hi}) must have low ≤ high")
            object.__setattr__(self, "region", pairs)

    # --- what the study needs -------------------------------------------------------------------

    def required_metrics(self) -> tuple[str, ...]:
        """The engine metrics this specification reads."""
        need = []
        if self.settled or self.settling_time is not None:
            need.append("settling_time")
        for name in ("final_dev", "max_dev", "overshoot", "max_abs_u"):
            if getattr(self, name) is not None:
                need.append(name)
        if self.region is not None:
            need += ["min_x", "max_x"]
        return tuple(need)

    def band(self) -> dict[str, Any]:
        """The settling band this specification sets on the simulator (``settle_rel`` and
        ``settle_abs`` that are not None)."""
        out: dict[str, Any] = {}
        if self.settle_rel is not None:
            out["settle_rel"] = self.settle_rel
        if self.settle_abs is not None:
            out["settle_abs"] = self.settle_abs[0] if len(self.settle_abs) == 1 else np.array(self.settle_abs)
        return out

    # --- judging ------------------------------------------------------------------------------

    def judge(self, result: Any = None, *, status: Any = None, metrics: Mapping[str, Any] | None = None,
              state_names: Sequence[str] | None = None) -> Verdict:
        """Judges every sample of ``result`` (anything with ``status`` and ``metrics``: a
        :class:`~robustiol.results.MonteCarloResult`, a :class:`~robustiol.engine.SweepResult`,
        a :class:`~robustiol.engine.Trajectory`), or ``status`` and ``metrics`` given directly.

        Parameters
        ----------
        result : object with ``status`` and ``metrics``, optional
        status : (N,) uint8 array_like or str, optional
            Status codes (or one status name, for a trajectory).
        metrics : mapping name → (N,) or (N, k) array_like, optional
        state_names : sequence of n str, optional
            The states, when ``region`` names them (a result's ``state_names`` by default).

        Returns
        -------
        Verdict

        Raises
        ------
        InvalidInput
            A metric the specification needs is missing (keep it in ``metrics=``), or a bound's
            length does not match the outputs.
        """
        if result is not None:
            status = result.status if status is None else status
            metrics = result.metrics if metrics is None else metrics
            if state_names is None:
                state_names = getattr(result, "state_names", None)
        if status is None or metrics is None:
            raise InvalidInput("judge needs a result, or status and metrics")
        if isinstance(status, str):
            st = np.array([STATUS_NAMES.index(status)], dtype=np.uint8)
            single = True
        else:
            st = np.atleast_1d(np.asarray(status)).astype(np.uint8, copy=False)
            single = False
        N = st.shape[0]

        def get(name: str) -> np.ndarray:
            if name not in metrics:
                raise InvalidInput(
                    f"the specification needs the metric {name!r}, which this result does not hold: keep it "
                    f"(metrics=[..., {name!r}]) or drop the criterion"
                )
            a = np.asarray(metrics[name], dtype=np.float64)
            if single:
                a = a.reshape(1, -1)
            return a.reshape(N, -1)

        ok = st == _OK
        failed: dict[str, np.ndarray] = {"status": ~ok}
        judged = ok.copy()

        def per_column(name: str, values: np.ndarray, bound: tuple[float, ...]) -> np.ndarray:
            b = np.asarray(bound)
            if b.size not in (1, values.shape[1]):
                raise InvalidInput(f"Specification: {name} has {b.size} bounds for {values.shape[1]} columns")
            with np.errstate(invalid="ignore"):
                good = values <= b  # NaN compares False: a value that is not there fails
            return ~good.all(axis=1)

        if self.settled:
            st_t = get("settling_time")
            failed["settled"] = ok & ~np.isfinite(st_t).all(axis=1)
        if self.settling_time is not None:
            failed["settling_time"] = ok & per_column("settling_time", get("settling_time"), self.settling_time)
        for name in ("final_dev", "max_dev", "overshoot", "max_abs_u"):
            bound = getattr(self, name)
            if bound is not None:
                failed[name] = ok & per_column(name, get(name), bound)
        if self.region is not None:
            lo_x, hi_x = get("min_x"), get("max_x")
            n = lo_x.shape[1]
            names = list(state_names) if state_names is not None else [str(i) for i in range(n)]
            low = np.full(n, -np.inf)
            high = np.full(n, np.inf)
            for key, (lo, hi) in self.region.items():
                if key in names:
                    j = names.index(key)
                elif key.isdigit() and int(key) < n:
                    j = int(key)
                else:
                    raise InvalidInput(f"Specification: region names {key!r}, which is none of the states {names}")
                low[j], high[j] = lo, hi
            with np.errstate(invalid="ignore"):
                inside = (lo_x >= low).all(axis=1) & (hi_x <= high).all(axis=1)
            failed["region"] = ok & ~inside
        for k in list(failed):
            if k != "status":
                judged &= ~failed[k]
        return Verdict(passed=judged, failed=failed, specification=self)

    # --- reading and writing ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON form recorded in a study's settings."""
        out: dict[str, Any] = {"settled": bool(self.settled)}
        for name in (*_BOUNDS, "settle_abs"):
            v = getattr(self, name)
            if v is not None:
                out[name] = list(v)
        if self.settle_rel is not None:
            out["settle_rel"] = self.settle_rel
        if self.region is not None:
            out["region"] = {k: list(v) for k, v in self.region.items()}
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Specification":
        """The specification :meth:`to_dict` wrote."""
        keys = {"settled", *_BOUNDS, "settle_abs", "settle_rel", "region"}
        unknown = set(d) - keys
        if unknown:
            raise InvalidInput(f"Specification.from_dict: unknown keys {sorted(unknown)}")
        return cls(**dict(d))

    def describe(self) -> list[str]:
        """One line per criterion, for reports."""
        lines = ["the integration ends ok (reaches the final time with finite states, inside the state box)"]
        if self.settled:
            lines.append("every output has settled into its band by the final time")
        words = {
            "settling_time": "settling time ≤",
            "final_dev": "|y − y_ref| at the final time ≤",
            "max_dev": "|y − y_ref| at every accepted point ≤",
            "overshoot": "overshoot past the set-point ≤",
            "max_abs_u": "|u| at every accepted point ≤",
        }
        for name, text in words.items():
            v = getattr(self, name)
            if v is not None:
                lines.append(f"{text} {_fmt(v)}")
        if self.region is not None:
            lines.append("every state inside " + ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]" for k, (lo, hi) in self.region.items()))
        if self.settle_rel is not None or self.settle_abs is not None:
            rel = "settle_rel" if self.settle_rel is None else f"{self.settle_rel:g}"
            lines.append(f"settling band max({rel}·|y(t0) − y_ref|, {_fmt(self.settle_abs) if self.settle_abs else 'settle_abs'})")
        return lines

    def __repr__(self) -> str:
        parts = ["settled"] if self.settled else []
        for name in _BOUNDS:
            v = getattr(self, name)
            if v is not None:
                parts.append(f"{name} ≤ {_fmt(v)}")
        if self.region is not None:
            parts.append("region " + ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]" for k, (lo, hi) in self.region.items()))
        if self.settle_rel is not None or self.settle_abs is not None:
            rel = "settle_rel" if self.settle_rel is None else f"{self.settle_rel:g}"
            parts.append(f"band max({rel}·|e0|, {_fmt(self.settle_abs) if self.settle_abs else 'settle_abs'})")
        return f"Specification({'; '.join(parts) or 'the integration ends ok'})"


def _fmt(v: Sequence[float]) -> str:
    return f"{v[0]:g}" if len(v) == 1 else "[" + ", ".join(f"{x:g}" for x in v) + "]"
