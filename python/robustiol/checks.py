"""The one validation policy of every public entry point, as small helpers.

* **Numbers.** Python and NumPy numbers are accepted alike (``np.float32(1)``, ``np.int64(3)``);
  ``bool`` is never a number.
* **Integers are integral.** ``2.7`` is refused where an integer is meant (never truncated);
  ``2.0`` is refused too: a count is written as an int.
* **Shapes are exact.** An array argument has the shape its docstring gives; nothing is
  broadcast or flattened unless the docstring says so.
* **Thread counts** are positive integers up to :data:`MAX_THREADS_PER_CORE` × the cores this
  process may run on.
* **Every error names the argument** and says what to pass (:class:`~robustiol.errors.InvalidInput`).
"""

from __future__ import annotations

import json
import math
import numbers
import os
from pathlib import Path
from typing import Any

from .errors import InvalidInput

__all__ = ["MAX_THREADS_PER_CORE", "cores", "integer", "number", "threads", "flag", "read_json_file", "write_json_file"]

#: Thread counts above this many per core are refused (they only cost thread start-up).
MAX_THREADS_PER_CORE = 16


def cores() -> int:
    """The number of CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def integer(v: Any, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """``v`` as an int: a Python or NumPy integer (not a bool, not a float) within the bounds."""
    kind = {0: "a non-negative integer", 1: "a positive integer"}.get(
        minimum, "an integer" if minimum is None else f"an integer ≥ {minimum}"  # type: ignore[arg-type]
    )
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise InvalidInput(f"{name} must be {kind}, got {v!r} ({type(v).__name__})")
    i = int(v)
    if minimum is not None and i < minimum:
        raise InvalidInput(f"{name} must be {kind}, got {i}")
    if maximum is not None and i > maximum:
        raise InvalidInput(f"{name} must be ≤ {maximum}, got {i}")
    return i


def number(
    v: Any,
    name: str,
    *,
    minimum: float | None = None,
    positive: bool = False,
    finite: bool = True,
) -> float:
    """``v`` as a float: a Python or NumPy real number (not a bool, not a string), finite unless
    ``finite=False``, > 0 with ``positive``, ≥ ``minimum``."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise InvalidInput(f"{name} must be a real number, got {v!r} ({type(v).__name__})")
    f = float(v)
    if math.isnan(f) or (finite and not math.isfinite(f)):
        raise InvalidInput(f"{name} must be a finite number, got {f!r}")
    if positive and not f > 0:
        raise InvalidInput(f"{name} must be > 0, got {f!r}")
    if minimum is not None and f < minimum:
        raise InvalidInput(f"{name} must be ≥ {minimum:g}, got {f!r}")
    return f


def threads(v: Any, name: str = "threads") -> int | None:
    """A thread count (None: all cores), capped at :data:`MAX_THREADS_PER_CORE` × :func:`cores`."""
    if v is None:
        return None
    cap = MAX_THREADS_PER_CORE * cores()
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise InvalidInput(f"{name} must be a positive integer or None (all cores), got {v!r} ({type(v).__name__})")
    t = int(v)
    if t < 1:
        raise InvalidInput(f"{name} must be a positive integer or None (all cores), got {t}")
    if t > cap:
        raise InvalidInput(
            f"{name} = {t} is more than {MAX_THREADS_PER_CORE} per core on this machine's {cores()} cores (at most "
            f"{cap}); pass None for one per core"
        )
    return t


def flag(v: Any, name: str) -> bool:
    """``v`` as a bool: True/False (or NumPy's bool), nothing else."""
    if isinstance(v, bool) or type(v).__name__ == "bool_":
        return bool(v)
    raise InvalidInput(f"{name} must be True or False, got {v!r} ({type(v).__name__})")


def vector(v: Any, name: str) -> "np.ndarray":
    """``v`` as a 1-d float64 array of finite numbers."""
    import numpy as np

    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be a 1-d array of numbers: {exc}") from None
    if a.ndim != 1:
        raise InvalidInput(f"{name} must be 1-d, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInput(f"{name} has non-finite entries at {np.flatnonzero(~np.isfinite(a)).tolist()}")
    return a


def write_json_file(path: Any, doc: Any) -> None:
    """Writes ``doc`` as JSON (finite numbers only, written exactly) to ``path`` atomically:
    a temporary file beside it, then a rename, so a crash never leaves half a file."""
    text = json.dumps(doc, allow_nan=False, indent=1)
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def read_json_file(path: Any, what: str, fmt: str, version: int) -> dict[str, Any]:
    """The JSON object in ``path``, checked to be a ``what`` file: its ``format`` is ``fmt`` and
    its ``version`` is ``version`` (else :class:`~robustiol.errors.InvalidInput` saying which)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInput(f"cannot read a {what} from {path}: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise InvalidInput(f'{path} is not a robustiol {what} file (no "format": "{fmt}")')
    if doc.get("version") != version:
        raise InvalidInput(f"{path}: {what} file version {doc.get('version')!r}; this robustiol reads version {version}")
    return doc
