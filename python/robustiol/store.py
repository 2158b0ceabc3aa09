"""The one on-disk layout of Monte Carlo results (Parquet), written atomically, and checkpoints.

Columns, in order: ``sample`` (checkpoint shards only: the study's sample index),
``theta.<parameter>`` per parameter, ``x0.<state>`` per state, ``status`` (uint8 codes, names in
:data:`robustiol.engine.STATUS_NAMES`), then one column per metric — the metric's name for the
:data:`~robustiol.engine.SCALAR_METRICS`, ``<name>[j]`` per output or input for the others
(``ise[0]``, ``ise[1]``, …). The schema metadata key ``robustiol`` holds JSON: the study's
settings, its fingerprint and how the file was made.

Every file is written to a temporary name in its directory, fsynced and renamed (and the
directory fsynced), so a file that exists is whole.

A checkpoint (:class:`Checkpoint`) is a directory::

    path/manifest.json            the study's settings and fingerprints (written first)
    path/shard-000000.parquet     samples [0, shard_size)
    path/shard-000001.parquet     samples [shard_size, 2·shard_size)  …
"""

from __future__ import annotations

import importlib
import json
import os
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .engine import CANCELLED, SCALAR_METRICS
from .errors import InvalidInput
from .study import FORMAT, Study

__all__ = [
    "META_KEY",
    "require",
    "metric_columns",
    "table_columns",
    "read_columns",
    "arrow_table",
    "read_meta",
    "write_parquet_atomic",
    "fsync_dir",
    "Checkpoint",
    "read_checkpoint",
]

#: The schema-metadata key of robustiol's JSON.
META_KEY = b"robustiol"


def require(module: str, purpose: str) -> Any:
    """``importlib.import_module(module)``, or an ImportError saying what to install for ``purpose``."""
    try:
        return importlib.import_module(module)
    except ImportError:
        pkg = {"pyarrow.parquet": "pyarrow", "pyarrow": "pyarrow"}.get(module, module.split(".")[0])
        raise ImportError(f"{purpose} needs the package {pkg!r}: pip install {pkg}") from None


# --- the column layout -------------------------------------------------------------------------


def metric_columns(metrics: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every metric as (N,) columns: a 1-d metric under its name, a 2-d one as ``name[j]``."""
    out: dict[str, np.ndarray] = {}
    for name, a in metrics.items():
        if a.ndim == 1:
            out[name] = a
        else:
            for j in range(a.shape[1]):
                out[f"{name}[{j}]"] = a[:, j]
    return out


def table_columns(
    theta: np.ndarray,
    x0: np.ndarray,
    status: np.ndarray,
    metrics: Mapping[str, np.ndarray],
    parameter_names: Sequence[str],
    state_names: Sequence[str],
    *,
    sample: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The columns of the layout (see the module docstring), in order."""
    cols: dict[str, np.ndarray] = {}
    if sample is not None:
        cols["sample"] = sample
    for j, name in enumerate(parameter_names):
        cols[f"theta.{name}"] = theta[:, j]
    for j, name in enumerate(state_names):
        cols[f"x0.{name}"] = x0[:, j]
    cols["status"] = status
    cols.update(metric_columns(metrics))
    return cols


def read_columns(
    table: Any, parameter_names: Sequence[str], state_names: Sequence[str], widths: Mapping[str, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """θ (N, p), x0 (N, n), status (N,) and the metrics of a table in the layout; ``widths`` gives
    each metric's number of columns (a metric stored under its own name is 1-d)."""
    n = table.num_rows

    def col(name: str) -> np.ndarray:
        return np.ascontiguousarray(table.column(name).to_numpy(), dtype=np.float64)

    theta = np.column_stack([col(f"theta.{p}") for p in parameter_names]).reshape(n, -1) if parameter_names else np.zeros((n, 0))
    x0 = np.column_stack([col(f"x0.{s}") for s in state_names]).reshape(n, -1) if state_names else np.zeros((n, 0))
    status = np.ascontiguousarray(table.column("status").to_numpy(), dtype=np.uint8)
    metrics: dict[str, np.ndarray] = {}
    for name, width in widths.items():
        if width == 1 and name in table.column_names:
            metrics[name] = col(name)
        else:
            metrics[name] = np.ascontiguousarray(np.column_stack([col(f"{name}[{j}]") for j in range(width)]))
    return np.ascontiguousarray(theta), np.ascontiguousarray(x0), status, metrics


def arrow_table(pa: Any, cols: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> Any:
    """A pyarrow Table of ``cols`` with ``meta`` (JSON) under :data:`META_KEY`."""
    table = pa.table({k: pa.array(np.ascontiguousarray(v)) for k, v in cols.items()})
    return table.replace_schema_metadata({META_KEY: json.dumps(meta, sort_keys=True).encode()})


def read_meta(metadata: Mapping[bytes, bytes] | None, path: str) -> dict[str, Any]:
    """robustiol's JSON from a Parquet schema's metadata."""
    if not metadata or META_KEY not in metadata:
        raise InvalidInput(f"{path} was not written by robustiol (no {META_KEY.decode()!r} metadata)")
    return json.loads(metadata[META_KEY])


# --- atomic files ------------------------------------------------------------------------------


def write_parquet_atomic(pa: Any, table: Any, path: str, compression: str = "snappy") -> None:
    """Writes ``table`` to ``path``: a temporary file in the same directory, fsync, rename."""
    import pyarrow.parquet as pq

    directory = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(directory, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            pq.write_table(table, f, compression=compression)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(directory)


def fsync_dir(directory: str) -> None:
    """fsync a directory (so a rename in it is durable); silently skipped where unsupported."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --- checkpoints -------------------------------------------------------------------------------


def _describe(v: Any) -> str:
    s = json.dumps(v, sort_keys=True)
    return s if len(s) <= 80 else s[:77] + "..."


def _mismatch(path: str, theirs: Mapping[str, Any], mine: Mapping[str, Any]) -> str:
    keys = sorted(set(theirs) | set(mine))
    diffs = []
    for key in keys:
        if theirs.get(key) != mine.get(key):
            if key == "model":
                diffs.append("model (the simulator's fingerprint: tape, K, references, limits, constants or quadratures changed)")
            else:
                diffs.append(f"{key}: {_describe(theirs.get(key))} in the checkpoint, {_describe(mine.get(key))} now")
    return (
        f"checkpoint {path!r} belongs to a different study; refusing to mix results. Differing settings: "
        + "; ".join(diffs)
        + ". Use another directory, or delete this one to start over."
    )


def _shard_path(path: str, k: int) -> str:
    return os.path.join(path, f"shard-{k:06d}.parquet")


def _read_shards(
    path: str,
    fingerprint: str,
    n_shards: int,
    widths: Mapping[str, int],
    shard_range: Callable[[int], tuple[int, int]],
    settings: Mapping[str, Any],
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]]:
    pq = require("pyarrow.parquet", "checkpoint=")
    out = {}
    for k in range(n_shards):
        p = _shard_path(path, k)
        if not os.path.exists(p):
            continue
        table = pq.read_table(p)
        meta = read_meta(table.schema.metadata, p)
        a, b = shard_range(k)
        if meta.get("fingerprint") != fingerprint or (meta.get("start"), meta.get("stop")) != (a, b) or table.num_rows != b - a:
            raise InvalidInput(f"checkpoint shard {p!r} does not belong to this study (fingerprint or range differs)")
        out[k] = read_columns(table, settings["parameters"], settings["states"], widths)
    return out


class Checkpoint:
    """The checkpoint directory of one :class:`~robustiol.study.Study` (see the module docstring).

    Opening it writes the manifest (a new directory) or checks it (an existing one: a checkpoint
    of another study, or of another shard size, is refused with the settings that differ).
    """

    def __init__(self, path: str, study: Study):
        self.path, self.study = path, study
        if study.settings.get("shard_size") is None:
            raise InvalidInput("checkpoint needs shards (internal: plan with sharded=True)")
        manifest = os.path.join(path, "manifest.json")
        mine = {
            "format": FORMAT,
            "settings": study.settings,
            "fingerprint": study.fingerprint,
            "metric_widths": [[k, w] for k, w in study.widths.items()],
            "n_shards": study.n_shards,
        }
        if os.path.exists(manifest):
            with open(manifest) as f:
                theirs = json.load(f)
            if theirs.get("fingerprint") != study.fingerprint or theirs.get("settings", {}).get(
                "shard_size"
            ) != study.settings["shard_size"]:
                raise InvalidInput(_mismatch(path, theirs.get("settings", {}), study.settings))
        else:
            if os.path.exists(path) and not os.path.isdir(path):
                raise InvalidInput(f"checkpoint {path!r} exists and is not a directory")
            os.makedirs(path, exist_ok=True)
            foreign = [f for f in os.listdir(path) if not f.startswith(".")]
            if foreign:
                raise InvalidInput(
                    f"checkpoint directory {path!r} has no manifest.json but is not empty "
                    f"({foreign[:3]}…): refusing to mix a study into it"
                )
            tmp = os.path.join(path, f".manifest.json.tmp-{os.getpid()}")
            with open(tmp, "w") as f:
                json.dump(mine, f, sort_keys=True, indent=1)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, manifest)
            fsync_dir(path)
        self._clean_temporaries()

    def _clean_temporaries(self) -> None:
        for f in os.listdir(self.path):
            if f.startswith(".") and ".tmp-" in f:
                try:
                    os.unlink(os.path.join(self.path, f))
                except OSError:
                    pass

    def shard_path(self, k: int) -> str:
        """Where shard ``k`` is stored."""
        return _shard_path(self.path, k)

    def write(self, k: int, status: np.ndarray, metrics: Mapping[str, np.ndarray]) -> None:
        """Stores finished shard ``k`` (atomically)."""
        pa = require("pyarrow", "checkpoint=")
        study = self.study
        a, b = study.shard_range(k)
        cols = table_columns(
            study.theta[a:b], study.x0[a:b], status, metrics, study.settings["parameters"], study.settings["states"],
            sample=np.arange(a, b, dtype=np.int64),
        )
        meta = {"fingerprint": study.fingerprint, "shard": k, "start": a, "stop": b}
        write_parquet_atomic(pa, arrow_table(pa, cols, meta), self.shard_path(k))

    def load(self) -> dict[int, tuple[np.ndarray, dict[str, np.ndarray]]]:
        """The finished shards on disk: shard → (status, metrics), each checked to hold this
        study's samples bit for bit."""
        s = self.study
        shards = _read_shards(self.path, s.fingerprint, s.n_shards, s.widths, s.shard_range, s.settings)
        out = {}
        for k, (th, x0, st, ms) in shards.items():
            a, b = s.shard_range(k)
            if not (np.array_equal(th.view(np.uint64), np.ascontiguousarray(s.theta[a:b]).view(np.uint64))
                    and np.array_equal(x0.view(np.uint64), np.ascontiguousarray(s.x0[a:b]).view(np.uint64))):
                raise InvalidInput(f"checkpoint shard {self.shard_path(k)!r} holds other samples than this study draws")
            out[k] = (st, ms)
        return out


def read_checkpoint(path: str) -> dict[str, Any]:
    """Everything a checkpoint directory holds, as the keyword arguments of
    :class:`robustiol.results.MonteCarloResult` (samples of shards not on disk read as NaN θ and
    x0, status ``cancelled``; ``complete`` says whether every shard is there)."""
    manifest = os.path.join(path, "manifest.json")
    if not os.path.exists(manifest):
        raise InvalidInput(f"{path!r} is not a robustiol checkpoint (no manifest.json)")
    with open(manifest) as f:
        man = json.load(f)
    s = man["settings"]
    N, ss = int(s["n_samples"]), int(s["shard_size"])
    n_shards = int(man["n_shards"])
    widths = {str(k): int(v) for k, v in man["metric_widths"]}

    def shard_range(k: int) -> tuple[int, int]:
        return k * ss, min(N, (k + 1) * ss)

    shards = _read_shards(path, man["fingerprint"], n_shards, widths, shard_range, s)
    status = np.full(N, CANCELLED, dtype=np.uint8)
    metrics = {k: np.full((N,) if (w == 1 and k in SCALAR_METRICS) else (N, w), np.nan) for k, w in widths.items()}
    # Samples of shards not on disk are unknown: NaN θ and x0, status cancelled.
    theta = np.full((N, len(s["parameters"])), np.nan)
    x0 = np.full((N, len(s["states"])), np.nan)
    for k, (th, xk, st, ms) in shards.items():
        a, b = shard_range(k)
        theta[a:b], x0[a:b], status[a:b] = th, xk, st
        for name in metrics:
            metrics[name][a:b] = ms[name]
    return dict(
        theta=theta,
        x0=x0,
        status=status,
        metrics=metrics,
        parameter_names=tuple(s["parameters"]),
        state_names=tuple(s["states"]),
        settings=s,
        fingerprint=man["fingerprint"],
        complete=len(shards) == n_shards,
    )

