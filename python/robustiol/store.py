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

    path/.lock                    held (flock) by the one study writing here; its pid inside
    path/manifest.json            the study's settings and fingerprints, and the SHA-256 of
                                  every finished shard (rewritten atomically after each)
    path/shard-000000.parquet     samples [0, shard_size)
    path/shard-000001.parquet     samples [shard_size, 2·shard_size)  …

A shard is trusted only when its file's SHA-256 is the one the manifest recorded and it holds
this study's samples bit for bit; any other shard (corrupted, truncated, written by a process
killed before it recorded the hash) is reported by name, moved aside as ``<name>.corrupt`` and
computed again.
"""

from __future__ import annotations

import hashlib
import importlib
import io
import json
import os
import socket
import time
import warnings
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .engine import CANCELLED, SCALAR_METRICS
from .errors import CheckpointBusy, InvalidInput
from .specification import Specification
from .study import FORMAT, Study, settings_fingerprint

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
    "write_json_atomic",
    "DirectoryLock",
    "MANIFEST",
    "read_manifest",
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
    try:
        meta = json.loads(metadata[META_KEY])
    except ValueError as exc:
        raise InvalidInput(f"{path}: robustiol's metadata is damaged ({exc}); the file cannot be trusted") from None
    if not isinstance(meta, dict):
        raise InvalidInput(f"{path}: robustiol's metadata is damaged (not a JSON object); the file cannot be trusted")
    return meta


# --- atomic files ------------------------------------------------------------------------------


class _HashingWriter(io.RawIOBase):
    """A write-only file that passes its bytes to ``f`` and hashes them on the way (SHA-256):
    the hash of a file just written without reading it back."""

    def __init__(self, f: Any):
        super().__init__()
        self._f = f
        self._n = 0
        self.sha256 = hashlib.sha256()

    def writable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        self.sha256.update(b)
        n = self._f.write(b)
        self._n += n
        return n

    def tell(self) -> int:
        return self._n


def _write_atomic(path: str, write: Callable[[Any], None]) -> str:
    """``write(file)`` to a temporary name in ``path``'s directory, fsync, rename, fsync the
    directory; the temporary file is removed on any failure (a full disk, Ctrl-C). Returns the
    SHA-256 (hex) of the bytes written, hashed as they were written."""
    directory = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(directory, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            w = _HashingWriter(f)
            write(w)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and exc.errno is not None:  # say which file, not its temporary name
            raise OSError(exc.errno, f"cannot write {path!r}: {exc.strerror or exc}") from exc
        raise
    fsync_dir(directory)
    return w.sha256.hexdigest()


def write_parquet_atomic(pa: Any, table: Any, path: str, compression: str = "snappy") -> str:
    """Writes ``table`` to ``path``: a temporary file in the same directory, fsync, rename.
    Returns the file's SHA-256 (hex).

    Only the small-integer columns (``status``) are dictionary-encoded: pyarrow's default tries
    a dictionary on every column, which for the metrics (floats, nearly all distinct) made the
    write about 5× slower and the file larger (65,536 CSTR samples: 0.24 s and 10.8 MB against
    0.05 s and 9.1 MB)."""
    import pyarrow.parquet as pq

    small = [f.name for f in table.schema if pa.types.is_integer(f.type) and f.type.bit_width <= 8]
    return _write_atomic(path, lambda f: pq.write_table(table, f, compression=compression, use_dictionary=small))


def write_json_atomic(obj: Any, path: str) -> None:
    """Writes ``obj`` as JSON to ``path`` atomically (as :func:`write_parquet_atomic`)."""
    data = json.dumps(obj, sort_keys=True, indent=1).encode()
    _write_atomic(path, lambda f: f.write(data))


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


# --- the directory lock ------------------------------------------------------------------------


class DirectoryLock:
    """An exclusive lock on a directory: an OS lock (``fcntl.flock``; ``msvcrt.locking`` on
    Windows) on ``<directory>/.lock``, which also records the holder (pid, host, start time).

    The OS drops the lock when its holder exits in any way (``kill -9`` included), so a stale
    lock never blocks; the file itself stays (removing lock files races with their takers).
    Two opens of the file conflict even within one process, so two studies of one process on
    one directory are refused too.
    """

    NAME = ".lock"

    def __init__(self, directory: str):
        self.directory = directory
        self.path = os.path.join(directory, self.NAME)
        self._fd: int | None = None

    def acquire(self) -> "DirectoryLock":
        """Takes the lock, or raises :class:`~robustiol.errors.CheckpointBusy` naming the holder."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            _lock_fd(fd)
        except OSError:
            os.close(fd)
            raise CheckpointBusy(
                f"checkpoint {self.directory!r} is in use by {self._holder()}; wait for that study to finish "
                "(or stop it), or pass another checkpoint= directory"
            ) from None
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            os.write(fd, json.dumps(info).encode())
        except OSError:
            pass  # the lock holds without the note (a full disk, say)
        self._fd = fd
        return self

    def _holder(self) -> str:
        try:
            with open(self.path, "rb") as f:
                info = json.loads(f.read() or b"{}")
            return f"process {int(info['pid'])} on {info.get('host', '?')} (since {info.get('since', '?')})"
        except (OSError, ValueError, KeyError, TypeError):
            return "another process (its pid is not recorded yet)"

    def release(self) -> None:
        """Releases the lock (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                _unlock_fd(fd)
            finally:
                os.close(fd)

    def __enter__(self) -> "DirectoryLock":
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


if os.name == "nt":  # pragma: no cover - exercised on Windows only
    import msvcrt

    def _lock_fd(fd: int) -> None:
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)

    def _unlock_fd(fd: int) -> None:
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)

else:
    import fcntl

    def _lock_fd(fd: int) -> None:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)

    def _unlock_fd(fd: int) -> None:
        fcntl.flock(fd, fcntl.LOCK_UN)


# --- checkpoints -------------------------------------------------------------------------------

MANIFEST = "manifest.json"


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
    if not diffs:
        diffs.append("the metric columns (metric_widths)")
    return (
        f"checkpoint {path!r} belongs to a different study; refusing to mix results. Differing settings: "
        + "; ".join(diffs)
        + ". Use another directory, or delete this one to start over."
    )


def _shard_name(k: int) -> str:
    return f"shard-{k:06d}.parquet"


def read_manifest(path: str) -> dict[str, Any]:
    """The manifest of checkpoint directory ``path``, checked for the keys and types a checkpoint
    needs; :class:`~robustiol.errors.InvalidInput` naming the file when it is missing or damaged."""
    manifest = os.path.join(path, MANIFEST)
    if not os.path.exists(manifest):
        raise InvalidInput(f"{path!r} is not a robustiol checkpoint (no {MANIFEST})")
    try:
        with open(manifest, "rb") as f:
            man = json.loads(f.read())
        s = man["settings"]
        ok = (
            isinstance(man, dict) and isinstance(s, dict) and isinstance(man["fingerprint"], str)
            and isinstance(man["n_shards"], int) and isinstance(s["n_samples"], int)
            and isinstance(s["shard_size"], int) and s["shard_size"] > 0 and s["n_samples"] >= 0
            and man["n_shards"] == -(-s["n_samples"] // s["shard_size"])
            and isinstance(s["parameters"], list) and isinstance(s["states"], list)
            and all(isinstance(k, str) and isinstance(w, int) and w >= 1 for k, w in man["metric_widths"])
            and isinstance(man.get("shards", {}), dict)
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidInput(
            f"checkpoint manifest {manifest!r} is damaged ({type(exc).__name__}: {exc}); its shards cannot be "
            "matched to a study. Delete the directory (or pass another checkpoint=) to start over"
        ) from None
    if not ok:
        raise InvalidInput(
            f"checkpoint manifest {manifest!r} is damaged (a key has the wrong type or an inconsistent value); "
            "delete the directory (or pass another checkpoint=) to start over"
        )
    try:
        if s.get("specification") is not None:
            Specification.from_dict(s["specification"])
        consistent = [k for k, _ in man["metric_widths"]] == list(s["metrics"])
    except (InvalidInput, TypeError, KeyError, ValueError):
        consistent = False
    if not consistent or man.get("format") != FORMAT or settings_fingerprint(s) != man["fingerprint"]:
        raise InvalidInput(
            f"checkpoint manifest {manifest!r} is damaged or of another version: its settings do not hash to its "
            f"fingerprint, its metric columns or specification do not read, or its format is not {FORMAT}; delete the directory (or pass another checkpoint=) to start over"
        )
    return man


def _read_shards(
    path: str,
    man: Mapping[str, Any],
    widths: Mapping[str, int],
    shard_range: Callable[[int], tuple[int, int]],
    *,
    move_aside: bool,
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]]:
    """The shards of a checkpoint that can be trusted (module docstring); every other shard file
    is reported (RuntimeWarning naming it) and, with ``move_aside``, renamed ``<name>.corrupt``."""
    pa = require("pyarrow", "checkpoint=")
    pq = require("pyarrow.parquet", "checkpoint=")
    settings, fingerprint = man["settings"], man["fingerprint"]
    hashes = man.get("shards", {})
    out = {}
    for k in range(int(man["n_shards"])):
        p = os.path.join(path, _shard_name(k))
        if not os.path.exists(p):
            continue
        a, b = shard_range(k)
        why = None
        recorded = hashes.get(str(k))
        if recorded is None:
            why = "its SHA-256 is not in the manifest (the writer stopped before recording it)"
        else:
            with open(p, "rb") as f:  # read once: hashed, then parsed from memory
                data = f.read()
            if hashlib.sha256(data).hexdigest() != recorded:
                why = "its SHA-256 differs from the one the manifest recorded (the file was changed or damaged)"
        if why is None:
            try:
                table = pq.read_table(pa.BufferReader(data))
                meta = read_meta(table.schema.metadata, p)
                if meta.get("fingerprint") != fingerprint or (meta.get("start"), meta.get("stop")) != (a, b) or table.num_rows != b - a:
                    why = "it holds another study's samples (fingerprint or range differs)"
                else:
                    out[k] = read_columns(table, settings["parameters"], settings["states"], widths)
            except Exception as exc:  # any reader failure: the file is not usable
                why = f"it cannot be read ({type(exc).__name__}: {exc})"
        if why is not None:
            action = "moved aside as " + os.path.basename(p) + ".corrupt and recomputed" if move_aside else "treated as missing"
            warnings.warn(f"checkpoint shard {p!r} is not trusted: {why}; {action}", RuntimeWarning, stacklevel=4)
            if move_aside:
                try:
                    os.replace(p, p + ".corrupt")
                except OSError:
                    os.unlink(p)
    return out


class Checkpoint:
    """The checkpoint directory of one :class:`~robustiol.study.Study` (see the module docstring).

    Opening it takes the directory's lock (:class:`DirectoryLock`, held until :meth:`close`;
    :class:`~robustiol.errors.CheckpointBusy` when another study holds it), then writes the
    manifest (a new directory) or checks it (an existing one: a checkpoint of another study, or
    of another shard size, is refused with the settings that differ).
    """

    def __init__(self, path: str, study: Study):
        self.path, self.study = path, study
        if study.settings.get("shard_size") is None:
            raise InvalidInput("checkpoint needs shards (internal: plan with sharded=True)")
        if os.path.exists(path) and not os.path.isdir(path):
            raise InvalidInput(f"checkpoint {path!r} exists and is not a directory: pass a directory path")
        try:
            os.makedirs(path, exist_ok=True)
        except OSError as exc:
            raise InvalidInput(f"checkpoint directory {path!r} cannot be created ({exc.strerror}): pass a writable path") from None
        self._lock = DirectoryLock(path).acquire()
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        path, study = self.path, self.study
        manifest = os.path.join(path, MANIFEST)
        self.manifest = {
            "format": FORMAT,
            "settings": study.settings,
            "fingerprint": study.fingerprint,
            "metric_widths": [[k, w] for k, w in study.widths.items()],
            "n_shards": study.n_shards,
            "shards": {},
        }
        if os.path.exists(manifest):
            theirs = read_manifest(path)
            if (theirs.get("fingerprint") != study.fingerprint
                    or theirs["settings"].get("shard_size") != study.settings["shard_size"]
                    or theirs["metric_widths"] != self.manifest["metric_widths"]):
                raise InvalidInput(_mismatch(path, theirs["settings"], study.settings))
            self.manifest["shards"] = {str(k): v for k, v in theirs.get("shards", {}).items()}
        else:
            foreign = [f for f in os.listdir(path) if not f.startswith(".")]
            if foreign:
                raise InvalidInput(
                    f"checkpoint directory {path!r} has no {MANIFEST} but is not empty "
                    f"({foreign[:3]}…): refusing to mix a study into it; pass an empty or new directory"
                )
            write_json_atomic(self.manifest, manifest)
        self._clean_temporaries()  # ours only: the lock says no one else writes here

    def _clean_temporaries(self) -> None:
        for f in os.listdir(self.path):
            if f.startswith(".") and ".tmp-" in f:
                try:
                    os.unlink(os.path.join(self.path, f))
                except OSError:
                    pass

    def close(self) -> None:
        """Releases the directory's lock (idempotent)."""
        self._lock.release()

    def __enter__(self) -> "Checkpoint":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def shard_path(self, k: int) -> str:
        """Where shard ``k`` is stored."""
        return os.path.join(self.path, _shard_name(k))

    def write(self, k: int, status: np.ndarray, metrics: Mapping[str, np.ndarray]) -> None:
        """Stores finished shard ``k`` (atomically), then records its SHA-256 in the manifest
        (atomically). A failure (a full disk) leaves every shard written before intact; the
        OSError says so."""
        pa = require("pyarrow", "checkpoint=")
        study = self.study
        a, b = study.shard_range(k)
        cols = table_columns(
            study.theta[a:b], study.x0[a:b], status, metrics, study.settings["parameters"], study.settings["states"],
            sample=np.arange(a, b, dtype=np.int64),
        )
        meta = {"fingerprint": study.fingerprint, "shard": k, "start": a, "stop": b}
        p = self.shard_path(k)
        try:
            self.manifest["shards"][str(k)] = write_parquet_atomic(pa, arrow_table(pa, cols, meta), p)
            write_json_atomic(self.manifest, os.path.join(self.path, MANIFEST))
        except OSError as exc:
            raise OSError(
                exc.errno,
                f"checkpoint shard {p!r} could not be stored ({exc.strerror or exc}); the "
                f"{len(self.manifest['shards']) - (str(k) in self.manifest['shards'])} shards stored before are "
                "intact, and a rerun with the same checkpoint= resumes from them",
            ) from exc

    def load(self) -> dict[int, tuple[np.ndarray, dict[str, np.ndarray]]]:
        """The finished shards on disk that can be trusted: shard → (status, metrics), each
        matching its recorded SHA-256 and holding this study's samples bit for bit; the others
        are reported, moved aside and left to be computed again."""
        s = self.study
        shards = _read_shards(self.path, self.manifest, s.widths, s.shard_range, move_aside=True)
        out = {}
        for k, (th, x0, st, ms) in shards.items():
            a, b = s.shard_range(k)
            if not (np.array_equal(th.view(np.uint64), np.ascontiguousarray(s.theta[a:b]).view(np.uint64))
                    and np.array_equal(x0.view(np.uint64), np.ascontiguousarray(s.x0[a:b]).view(np.uint64))):
                raise InvalidInput(
                    f"checkpoint shard {self.shard_path(k)!r} holds other samples than this study draws although its "
                    "hash matches the manifest: the directory was assembled from another study; delete it to start over"
                )
            out[k] = (st, ms)
        for k in set(self.manifest["shards"]) - {str(k) for k in out}:
            del self.manifest["shards"][k]  # recomputed shards are recorded anew
        return out


def read_checkpoint(path: str) -> dict[str, Any]:
    """Everything a checkpoint directory holds, as the keyword arguments of
    :class:`robustiol.results.MonteCarloResult` (samples of shards not on disk, or not trusted
    (module docstring; each reported), read as NaN θ and x0, status ``cancelled``; ``complete``
    says whether every shard is there). Reading takes no lock and changes nothing."""
    man = read_manifest(path)
    s = man["settings"]
    N, ss = int(s["n_samples"]), int(s["shard_size"])
    n_shards = int(man["n_shards"])
    widths = {str(k): int(v) for k, v in man["metric_widths"]}

    def shard_range(k: int) -> tuple[int, int]:
        return k * ss, min(N, (k + 1) * ss)

    shards = _read_shards(path, man, widths, shard_range, move_aside=False)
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
