"""Type stubs of the compiled engine ``robustiol._core`` (checked by ``mypy.stubtest``)."""

from typing import Any, Callable, Sequence, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "__version__",
    "Program",
    "Control",
    "ClosedLoopEngine",
    "tableau",
    "metric_columns",
    "noise",
    "OPCODES",
    "STATUS_NAMES",
    "STATUS_DESCRIPTIONS",
    "METRICS",
    "METHODS",
    "SOLVER_DEFAULTS",
    "TAPE_VERSION",
    "LANES",
    "CHUNK",
]

__version__: str
OPCODES: dict[str, int]
STATUS_NAMES: list[str]
#: One line per status, in STATUS_NAMES order.
STATUS_DESCRIPTIONS: list[str]
#: The metric columns in order: (name, columns, kind, unit, description); columns is "output" or
#: "input" (m columns), "state" (n) or "one"; kind is "integral" (selectable as a quadrature),
#: "running" or "outcome".
METRICS: list[tuple[str, str, str, str, str]]
#: The Runge–Kutta tableaus: (name, adaptive, order, error_order, reference).
METHODS: list[tuple[str, bool, int, int, str]]
#: The defaults of simulate and sweep: method, rtol, atol, max_steps.
SOLVER_DEFAULTS: dict[str, str | float | int]
TAPE_VERSION: int
LANES: int
CHUNK: int

@final
class Program:
    """A validated tape program."""

    def __new__(cls, code: bytes) -> "Program": ...
    def to_bytes(self) -> bytes: ...
    @property
    def n_slots(self) -> int: ...
    @property
    def n_regs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def n_instrs(self) -> int: ...
    @property
    def n_consts(self) -> int: ...
    def evaluate(self, inputs: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    def jacobian(
        self, inputs: npt.NDArray[np.float64], wrt: Sequence[int]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Values (N, n_outputs) and forward-mode Jacobians (N, n_outputs, len(wrt))."""
    def enclose(
        self, lo: npt.NDArray[np.float64], hi: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], bool]:
        """Rigorous enclosure of every output over the box: (lo_out, hi_out, undefined)."""
    def maximize(
        self,
        output: int,
        lo: npt.NDArray[np.float64],
        hi: npt.NDArray[np.float64],
        *,
        mode: str = "abs",
        gradient: Sequence[tuple[int, int]] | None = None,
        rel_tol: float = 0.001,
        abs_tol: float = 0.0,
        max_boxes: int = 200000,
    ) -> dict[str, Any]:
        """Certified bounds of max f ("max"), max -f ("min") or max |f| ("abs") over the box:
        a dict of upper, lower, argmax, boxes, converged, undefined."""
    def __reduce__(self) -> tuple[Any, tuple[bytes]]: ...

@final
class Control:
    """Progress counter and cancellation flag of a sweep."""

    def __new__(cls) -> "Control": ...
    def cancel(self) -> None: ...
    @property
    def cancelled(self) -> bool: ...
    @property
    def done(self) -> int: ...

@final
class ClosedLoopEngine:
    """The compiled closed loop (plant, inner loop, outer gain) ready to simulate."""

    def __new__(
        cls,
        program: Program,
        *,
        n: int,
        m: int,
        p: int,
        r: int,
        constants: npt.NDArray[np.float64],
        k: npt.NDArray[np.float64],
        z_ref: npt.NDArray[np.float64],
        y_ref: npt.NDArray[np.float64],
        u_ref: npt.NDArray[np.float64],
        ki: npt.NDArray[np.float64] | None = None,
        u_min: npt.NDArray[np.float64] | None = None,
        u_max: npt.NDArray[np.float64] | None = None,
        x_min: npt.NDArray[np.float64] | None = None,
        x_max: npt.NDArray[np.float64] | None = None,
        settle_rel: float = 0.02,
        settle_abs: float | npt.NDArray[np.float64] | None = None,
        quadratures: list[str] | None = None,
        kaw: npt.NDArray[np.float64] | None = None,
        sample_time: float | None = None,
        delay: bool = False,
        signals: dict[str, Any] | None = None,
        discrete_integral: bool = False,
        estimator: dict[str, Any] | None = None,
        codegen: str | None = None,
    ) -> "ClosedLoopEngine": ...
    @property
    def dim(self) -> int: ...
    @property
    def codegen(self) -> str: ...
    @property
    def codegen_error(self) -> str | None: ...
    @property
    def metric_columns(self) -> list[tuple[str, int]]: ...
    def simulate(
        self,
        x0: npt.NDArray[np.float64],
        theta: npt.NDArray[np.float64],
        t_eval: npt.NDArray[np.float64],
        *,
        method: str = "dopri5",
        rtol: float | npt.NDArray[np.float64] | None = None,
        atol: float | npt.NDArray[np.float64] | None = None,
        t0: float = 0.0,
        t_final: float | None = None,
        first_step: float | None = None,
        dt: float | None = None,
        min_step: float = 0.0,
        max_step: float = ...,
        max_steps: int = ...,
        sample: int = 0,
    ) -> dict[str, Any]: ...
    def sweep(
        self,
        theta: npt.NDArray[np.float64],
        x0: npt.NDArray[np.float64],
        t_final: float,
        *,
        method: str = "dopri5",
        rtol: float | npt.NDArray[np.float64] | None = None,
        atol: float | npt.NDArray[np.float64] | None = None,
        t0: float = 0.0,
        first_step: float | None = None,
        dt: float | None = None,
        min_step: float = 0.0,
        max_step: float = ...,
        max_steps: int = ...,
        threads: int | None = None,
        control: Control | None = None,
        progress: Callable[[int], Any] | None = None,
        first_sample: int = 0,
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]: ...

def tableau(name: str) -> dict[str, Any]: ...
def metric_columns(n: int, m: int) -> list[tuple[str, int]]: ...
def noise(seed: int, sample: list[int], step: list[int], channel: list[int]) -> npt.NDArray[np.float64]: ...
