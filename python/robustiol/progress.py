"""Progress of long work: a tqdm bar, a callback, or nothing.

Every long step of robustiol (a Monte Carlo study, the symbolic and numeric steps of
:func:`robustiol.characterize`) takes ``progress``:

* ``None`` (the default): a bar only when stderr is an interactive terminal;
* ``True`` / ``False``: a bar always / never;
* a callable ``progress(done, total)``: called whenever ``done`` changes.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["Progress"]


class Progress:
    """One progress report: ``update(done)`` with the running count, ``close()`` at the end
    (also as a context manager).

    Parameters
    ----------
    progress : None, bool or callable(done, total)
        See the module docstring.
    total : int
        The count at completion.
    initial : int
        The count already done (a resumed study).
    unit : str
        What is counted ("sample", "entry", "model").
    desc : str, optional
        A label before the bar.
    """

    def __init__(self, progress: Any, total: int, initial: int = 0, *, unit: str = "it", desc: str | None = None):
        self.total, self.cb, self.bar = total, None, None
        if callable(progress):
            self.cb = progress
        elif progress is None:
            progress = sys.stderr is not None and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
        if progress is True:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                raise ImportError("progress=True needs the package 'tqdm': pip install tqdm") from None
            self.bar = tqdm(total=total, initial=initial, unit=unit, unit_scale=True, smoothing=0.05, desc=desc)
        self.last = initial

    def update(self, done: int) -> None:
        """Report ``done`` of ``total`` (a running count, not an increment)."""
        if self.bar is not None and done != self.last:
            self.bar.update(done - self.last)
        if self.cb is not None and done != self.last:
            self.cb(done, self.total)
        self.last = done

    def step(self, k: int = 1) -> None:
        """Report ``k`` more done."""
        self.update(self.last + k)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
