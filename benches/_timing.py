"""Timing shared by the loop benchmarks: interleaved rounds, the fastest of each kept."""

from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np


def fastest(loops: Mapping[Any, Any], theta: np.ndarray, x0: Any, t_final: float, rounds: int = 5) -> dict:
    """{name: (seconds, result)}: the fastest of ``rounds`` one-thread sweeps of each loop over
    ``theta``, the loops interleaved round by round (so a slow spell of the shared machine hits
    all of them), after a warm-up of 200 samples each."""
    best: dict = {k: (float("inf"), None) for k in loops}
    for cl in loops.values():
        cl.sweep(theta[:200], x0, t_final, threads=1)
    for _ in range(rounds):
        for k, cl in loops.items():
            t0 = time.perf_counter()
            res = cl.sweep(theta, x0, t_final, threads=1)
            dt = time.perf_counter() - t0
            if dt < best[k][0]:
                best[k] = (dt, res)
    return best
