"""Results of a Monte Carlo robustness study: per-sample θ, x0, status and metrics.

:class:`MonteCarloResult` holds the arrays, summarizes them (:meth:`~MonteCarloResult.summary`),
ranks the worst samples, re-simulates chosen samples with dense output
(:meth:`~MonteCarloResult.trajectories`), and persists itself to Parquet with the study's settings
and the model fingerprint in the file's metadata, so a file says exactly how it was made.

Column layout (pandas and Parquet, :mod:`robustiol.store`): ``theta.<parameter>`` per
parameter, ``x0.<state>`` per state, ``status`` (in pandas the name, one of
:data:`robustiol.STATUS_NAMES`), then one column per metric, with ``[j]`` appended for per-output
metrics (``ise[0]``, ``ise[1]``, …).

The metrics are simulated **estimates** of how the nonlinear loop behaves at the samples drawn;
a status says how a trajectory's integration ended.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .engine import STATUS_NAMES, Simulator, SolverOptions
from . import checks
from .errors import InvalidInput
from .specification import Specification, Verdict
from .store import arrow_table, metric_columns, read_checkpoint, read_columns, read_meta, require, table_columns, write_parquet_atomic

__all__ = ["MonteCarloResult", "Summary", "TrajectorySet"]


@dataclass
class TrajectorySet:
    """Several re-simulated samples on a common time grid (NaN after an early stop).

    Attributes
    ----------
    index : (K,) int ndarray
        Sample indices in the study.
    t : (T,) ndarray
    x : (K, T, n) ndarray
    y : (K, T, m) ndarray
    u : (K, T, m) ndarray
    status : list of K str
    theta : (K, p) ndarray
    """

    index: np.ndarray
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    status: list[str]
    theta: np.ndarray

    def __len__(self) -> int:
        return int(self.index.size)


def _quantiles(vals: np.ndarray, qs: Sequence[float]) -> np.ndarray:
    """Quantiles (linear interpolation between order statistics) of values that may be +∞ (a
    settling time that never came): a quantile that falls on or beyond an +∞ is +∞."""
    v = np.sort(vals)
    if v.size == 0:
        return np.full(len(qs), np.nan)
    out = np.empty(len(qs))
    for i, q in enumerate(qs):
        pos = q * (v.size - 1)
        lo, hi = int(math.floor(pos)), int(math.ceil(pos))
        frac = pos - lo
        if frac == 0.0:
            out[i] = v[lo]
        elif np.isinf(v[lo]) or np.isinf(v[hi]):
            out[i] = v[hi] if v[hi] == np.inf else v[lo]
        else:
            out[i] = v[lo] + frac * (v[hi] - v[lo])
    return out


@dataclass
class Summary:
    """What :meth:`MonteCarloResult.summary` reports (its ``repr`` is a readable table).

    Attributes
    ----------
    n : int
        Samples.
    fraction_passed : float
        Fraction of samples that meet the specification.
    specification : list of str
        The specification's criteria, one line each.
    failed : dict criterion → int
        Samples failing each criterion (see :class:`robustiol.Verdict`).
    fraction_ok : float
        Fraction of samples whose integration ended ``ok`` (reached the final time): not a pass.
    status_counts : dict str → int
    quantiles : dict column → dict q → float
        Quantiles of each metric column over the samples whose integration ended ``ok``,
        *including* what did not happen: a settling time that never came is +∞ and counts.
    not_finite : dict column → int
        How many of those values are not finite (for ``settling_time``: never settled).
    worst : dict metric → (k,) int ndarray
        Indices of the worst samples per metric (see :meth:`MonteCarloResult.worst`).
    worst_theta : dict metric → (k, p) ndarray
        Their parameter values.
    parameter_names : tuple of str
    worst_status : dict metric → list of str
        Their statuses.
    """

    n: int
    fraction_passed: float
    specification: list[str]
    failed: dict[str, int]
    fraction_ok: float
    status_counts: dict[str, int]
    quantiles: dict[str, dict[float, float]]
    not_finite: dict[str, int] = field(default_factory=dict)
    worst: dict[str, np.ndarray] = field(default_factory=dict)
    worst_theta: dict[str, np.ndarray] = field(default_factory=dict)
    parameter_names: tuple[str, ...] = ()
    worst_status: dict[str, list[str]] = field(default_factory=dict)

    def __repr__(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in self.status_counts.items())
        fails = ", ".join(f"{k} {v}" for k, v in self.failed.items()) or "none"
        lines = [
            f"{self.n} samples, {100 * self.fraction_passed:.2f} % pass the specification (failing: {fails})",
            f"  estimates from these {self.n} simulated samples, not bounds over the box",
            "  specification: " + "; ".join(self.specification),
            f"  integration: {100 * self.fraction_ok:.2f} % ended ok ({counts})",
        ]
        if self.quantiles:
            qs = list(next(iter(self.quantiles.values())))
            w = max(len(c) for c in self.quantiles)
            lines.append(" " * w + "  " + "".join(f"{'q' + format(q, 'g'):>12}" for q in qs) + "   not finite")
            for col, vals in self.quantiles.items():
                nf = self.not_finite.get(col, 0)
                lines.append(f"{col:<{w}}  " + "".join(f"{vals[q]:>12.5g}" for q in qs) + (f"   {nf}" if nf else ""))
            if any(c.startswith("settling_time") and self.not_finite.get(c) for c in self.quantiles):
                lines.append("(settling_time = inf: never settled into its band by the final time)")
        for name, idx in self.worst.items():
            th = self.worst_theta.get(name)
            if th is not None and self.parameter_names:
                sts = self.worst_status.get(name, ["ok"] * len(idx))
                where = ", ".join(
                    f"#{i} ("
                    + ", ".join([f"{p}={v:.4g}" for p, v in zip(self.parameter_names, row)] + ([st] if st != "ok" else []))
                    + ")"
                    for i, row, st in zip(idx.tolist(), th, sts)
                )
            else:
                where = f"samples {idx.tolist()}"
            lines.append(f"worst by {name}: {where}")
        return "\n".join(lines)


@dataclass(repr=False, eq=False)
class MonteCarloResult:
    """Per-sample results of :func:`robustiol.montecarlo`.

    Attributes
    ----------
    theta : (N, p) ndarray
        Physical parameter values.
    x0 : (N, n) ndarray
        Initial states.
    status : (N,) uint8 ndarray
        Status codes (names in :data:`robustiol.STATUS_NAMES`); samples not run (an interrupted
        study) are ``cancelled`` with NaN metrics.
    metrics : dict str → (N,) or (N, m) ndarray
        The selected engine metrics.
    parameter_names, state_names : tuple of str
    settings : dict
        The study's settings (sampler, seed, box, tolerances, …) including ``"model"``, the
        simulator's fingerprint.
    fingerprint : str
        Hash of ``settings`` (identifies the study).
    complete : bool
        False when the study was interrupted before every shard finished.
    simulator : Simulator or None
        The simulator that produced the result (not persisted), for :meth:`trajectories`.
    specification : Specification
        What a sample must do to pass (:mod:`robustiol.specification`); the default
        :class:`~robustiol.Specification` when none was recorded.
    """

    theta: np.ndarray
    x0: np.ndarray
    status: np.ndarray
    metrics: dict[str, np.ndarray]
    parameter_names: tuple[str, ...]
    state_names: tuple[str, ...]
    settings: dict[str, Any] = field(default_factory=dict)
    fingerprint: str = ""
    complete: bool = True
    simulator: Simulator | None = None
    specification: Specification | None = None

    def __post_init__(self) -> None:
        if self.specification is None:
            recorded = self.settings.get("specification")
            self.specification = Specification.from_dict(recorded) if recorded else Specification()

    # --- basic views --------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.status.shape[0])

    def __len__(self) -> int:
        return self.n

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: status ``ok``."""
        return self.status == 0

    def status_names(self) -> np.ndarray:
        """(N,) array of status names."""
        return np.asarray(STATUS_NAMES, dtype=object)[self.status]

    def status_counts(self) -> dict[str, int]:
        """Number of samples per status name (only those that occur)."""
        counts = np.bincount(self.status, minlength=len(STATUS_NAMES))
        return {name: int(c) for name, c in zip(STATUS_NAMES, counts) if c}

    def fraction_ok(self) -> float:
        """Fraction of samples whose integration ended ``ok`` — reached the final time with
        finite states; *not* whether they met the specification (:meth:`fraction_passed`).
        NaN when empty."""
        return float(np.mean(self.ok)) if self.n else float("nan")

    def verdict(self, spec: Specification | None = None) -> Verdict:
        """Every sample judged by ``spec`` (default: the study's :attr:`specification`).

        Another specification re-judges the stored metrics, so it cannot move the settling
        band: ``settling_time`` was measured with the study's band. A ``spec`` whose
        ``settle_rel`` or ``settle_abs`` differs from the study's is refused
        (:class:`~robustiol.errors.InvalidInput`: run a study with it instead).
        """
        spec = self.specification if spec is None else spec
        assert spec is not None
        study = self.specification
        if study is not None and spec is not study:
            mine, theirs = study.band(), spec.band()
            same = set(mine) == set(theirs) and all(np.array_equal(np.asarray(mine[k]), np.asarray(theirs[k])) for k in mine)
            if theirs and not same:
                raise InvalidInput(
                    f"this study measured settling_time with the band {mine or 'of the simulator'}; a specification "
                    f"with the band {theirs} needs a study run with it (montecarlo(..., spec=spec)). A specification "
                    "without settle_rel and settle_abs re-judges these metrics."
                )
        return spec.judge(self)

    @property
    def passed(self) -> np.ndarray:
        """(N,) bool: the samples that meet the study's specification."""
        return self.verdict().passed

    def fraction_passed(self, spec: Specification | None = None) -> float:
        """Fraction of samples that meet the specification (NaN when empty)."""
        return self.verdict(spec).fraction_passed()

    def columns(self) -> dict[str, np.ndarray]:
        """Every metric as (N,) columns, per-output metrics split as ``name[j]``."""
        return metric_columns(self.metrics)

    def values(self, metric: str) -> np.ndarray:
        """(N,) values of ``metric``: a column name (``"ise[1]"``, ``"effort"``) or a per-output
        metric name (``"ise"``), which gives the largest over the outputs."""
        cols = self.columns()
        if metric in cols:
            return cols[metric]
        if metric in self.metrics:
            a = self.metrics[metric]
            with np.errstate(invalid="ignore"):
                return np.max(a, axis=1) if a.ndim == 2 else a
        raise InvalidInput(f"unknown metric {metric!r}; this result has {list(self.metrics)} (columns {list(cols)})")

    def worst(self, k: int = 10, metric: str = "ise", *, ok_only: bool = False) -> np.ndarray:
        """Indices of the ``k`` worst samples by ``metric`` (largest first).

        Failed samples (status other than ``ok``) rank worse than any ``ok`` one, unless
        ``ok_only``; NaN ranks worse than any number. Ties keep the sample order.
        """
        k = checks.integer(k, "k", minimum=0)
        v = np.asarray(self.values(metric), dtype=np.float64)
        key = np.where(np.isnan(v), np.inf, v)
        failed = ~self.ok
        if ok_only:
            idx = np.flatnonzero(~failed)
            order = idx[np.argsort(-key[idx], kind="stable")]
        else:
            order = np.lexsort((np.arange(self.n), -key, ~failed))
        return order[: int(k)]

    def summary(self, quantiles: Sequence[float] = (0.0, 0.05, 0.5, 0.95, 1.0), k: int = 3,
                spec: Specification | None = None) -> Summary:
        """Fraction passing the specification and why the others fail, how the integrations
        ended, metric quantiles over the samples that ended ``ok`` (counting what did not
        happen: a settling time that never came is +∞), and the ``k`` worst samples of each
        metric.

        Parameters
        ----------
        quantiles : sequence of float
        k : int
            Worst samples listed per metric.
        spec : Specification, optional
            Judge by this one instead of the study's.
        """
        ok = self.ok
        qs = tuple(float(q) for q in quantiles)
        table: dict[str, dict[float, float]] = {}
        not_finite: dict[str, int] = {}
        for col, a in self.columns().items():
            vals = a[ok]
            bad = ~np.isfinite(vals)
            not_finite[col] = int(bad.sum())
            vals = vals[~np.isnan(vals)]  # +∞ (never settled) counts; NaN (not computed) does not
            table[col] = dict(zip(qs, (float(x) for x in _quantiles(vals, qs))))
        verdict = self.verdict(spec)
        worst = {name: self.worst(k, name) for name in self.metrics}
        worst_theta = {name: self.theta[idx] for name, idx in worst.items()}
        worst_status = {name: [STATUS_NAMES[c] for c in self.status[idx]] for name, idx in worst.items()}
        return Summary(
            n=self.n,
            fraction_passed=verdict.fraction_passed(),
            specification=verdict.specification.describe(),
            failed=verdict.counts(),
            fraction_ok=self.fraction_ok(),
            status_counts=self.status_counts(),
            quantiles=table,
            not_finite={c: v for c, v in not_finite.items() if v},
            worst=worst,
            worst_theta=worst_theta,
            parameter_names=self.parameter_names,
            worst_status=worst_status,
        )

    def __repr__(self) -> str:
        p = ", ".join(self.parameter_names)
        s = self.settings
        how = s.get("theta", "?")
        more = "" if self.complete else ", INCOMPLETE"
        counts = ", ".join(f"{k} {v}" for k, v in self.status_counts().items())
        return (
            f"MonteCarloResult({self.n} samples of ({p}) by {how!s}, seed {s.get('seed')}, "
            f"{100 * self.fraction_passed():.2f} % pass {self.specification!r}, {100 * self.fraction_ok():.2f} % "
            f"ended ok [{counts}]; metrics {list(self.metrics)}{more})"
        )

    # --- re-simulation --------------------------------------------------------------------

    def trajectories(self, idx: Any, t: Any, *, simulator: Simulator | None = None) -> TrajectorySet:
        """Re-simulates samples ``idx`` with dense output on the grid ``t``.

        Uses the study's simulator, method and tolerances, and each sample's own index as the
        key of its measurement and process noise (so a noisy loop's trajectory is the very
        realisation the study scored, and the endpoint metrics agree with the study's);
        ``simulator=`` supplies one for a result read from Parquet.
        """
        sim = simulator or self.simulator
        if sim is None:
            raise InvalidInput("this result has no simulator (read from Parquet?): pass simulator=")
        index = np.atleast_1d(np.asarray(idx)).astype(np.int64, copy=False)
        if index.ndim != 1 or ((index < 0) | (index >= self.n)).any():
            raise InvalidInput(f"idx must be sample indices in [0, {self.n}), got {np.asarray(idx).tolist()}")
        solver = SolverOptions.from_settings(self.settings)
        trs = [sim.simulate(self.x0[i], t, self.theta[i], solver=solver, allow_outside_box=True, sample=int(i))
               for i in index]
        tv = trs[0].t if trs else np.asarray(t, dtype=np.float64)
        def stack(attr: str, width: int) -> np.ndarray:
            return np.stack([getattr(tr, attr) for tr in trs]) if trs else np.zeros((0, tv.size, width))

        c = sim.compiled
        return TrajectorySet(
            index=index,
            t=tv,
            x=stack("x", c.n),
            y=stack("y", c.m),
            u=stack("u", c.m),
            status=[tr.status for tr in trs],
            theta=self.theta[index],
        )

    # --- tables and files -----------------------------------------------------------------

    def _table_columns(self) -> dict[str, np.ndarray]:
        return table_columns(self.theta, self.x0, self.status, self.metrics, self.parameter_names, self.state_names)

    def to_pandas(self) -> Any:
        """A pandas DataFrame, one row per sample (``status`` as a categorical of names)."""
        pd = require("pandas", "MonteCarloResult.to_pandas")
        cols = self._table_columns()
        cols["status"] = pd.Categorical.from_codes(self.status.astype(np.int64), categories=list(STATUS_NAMES))
        df = pd.DataFrame(cols)
        df.attrs["robustiol"] = {"settings": self.settings, "fingerprint": self.fingerprint}
        return df

    def _metadata(self) -> dict[str, Any]:
        return {
            "format": 1,
            "settings": self.settings,
            "fingerprint": self.fingerprint,
            "parameter_names": list(self.parameter_names),
            "state_names": list(self.state_names),
            "metrics": [[k, 1 if v.ndim == 1 else int(v.shape[1])] for k, v in self.metrics.items()],
            "status_names": list(STATUS_NAMES),
            "complete": bool(self.complete),
        }

    def to_arrow(self) -> Any:
        """A pyarrow Table with the study's settings and fingerprint in its schema metadata."""
        pa = require("pyarrow", "MonteCarloResult.to_arrow")
        return arrow_table(pa, self._table_columns(), self._metadata())

    def to_parquet(self, path: str | os.PathLike[str], *, compression: str = "snappy") -> None:
        """Writes one Parquet file (atomically: temporary file, fsync, rename); ``compression``
        as :func:`pyarrow.parquet.write_table` (``"zstd"`` is smaller and slower)."""
        pa = require("pyarrow", "MonteCarloResult.to_parquet")
        write_parquet_atomic(pa, self.to_arrow(), os.fspath(path), compression=compression)

    @classmethod
    def from_parquet(cls, path: str | os.PathLike[str]) -> "MonteCarloResult":
        """Reads a file written by :meth:`to_parquet`, or a checkpoint directory of
        :func:`robustiol.montecarlo` (unfinished shards read as ``cancelled``)."""
        path = os.fspath(path)
        if os.path.isdir(path):
            return cls(**read_checkpoint(path))
        pq = require("pyarrow.parquet", "MonteCarloResult.from_parquet")
        if not os.path.exists(path):
            raise InvalidInput(f"path {path!r} does not exist: pass a file written by to_parquet or a checkpoint directory")
        try:
            table = pq.read_table(path)
        except Exception as exc:  # pyarrow's ArrowInvalid / OSError for a damaged or foreign file
            raise InvalidInput(
                f"path {path!r} is not a readable Parquet file ({type(exc).__name__}: {exc}); it is damaged or was not "
                "written by MonteCarloResult.to_parquet — write it again from the result or its checkpoint"
            ) from None
        meta = read_meta(table.schema.metadata, path)
        try:
            return cls._from_table(table, meta)
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInput(
                f"path {path!r} has robustiol metadata but not the columns it announces ({type(exc).__name__}: {exc}); "
                "the file is damaged — write it again"
            ) from None

    @classmethod
    def _from_table(cls, table: Any, meta: Mapping[str, Any]) -> "MonteCarloResult":
        pnames = tuple(meta["parameter_names"])
        snames = tuple(meta["state_names"])
        theta, x0, status, metrics = read_columns(table, pnames, snames, {str(k): int(w) for k, w in meta["metrics"]})
        return cls(
            theta=theta,
            x0=x0,
            status=status,
            metrics=metrics,
            parameter_names=pnames,
            state_names=snames,
            settings=dict(meta["settings"]),
            fingerprint=str(meta["fingerprint"]),
            complete=bool(meta.get("complete", True)),
        )

    def identical(self, other: "MonteCarloResult") -> bool:
        """Bitwise equality of θ, x0, status and every metric (NaN payloads included)."""
        if self.n != other.n or list(self.metrics) != list(other.metrics):
            return False
        pairs = [(self.theta, other.theta), (self.x0, other.x0)] + [
            (self.metrics[k], other.metrics[k]) for k in self.metrics
        ]
        return bool(np.array_equal(self.status, other.status)) and all(
            a.shape == b.shape and np.array_equal(_bits(a), _bits(b)) for a, b in pairs
        )


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)
