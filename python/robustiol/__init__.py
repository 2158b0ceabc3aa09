"""robustiol: robust controllers for uncertain multivariable nonlinear plants.

Implements Kolavennu, Palanki & Cockburn (2001), "Robust controller design for multivariable
nonlinear systems via multi-model H2/H∞ synthesis": an I/O-linearizing inner loop built on
the nominal parameters, an outer gain designed for the uncertainty it leaves behind, and a
Rust engine that simulates the nonlinear closed loop over thousands to millions of samples.

Public API
----------
compile_tape, Tape
    sympy expressions → the engine's register program.
compile_closed_loop, ClosedLoopTape, Simulator, Trajectory, SweepResult
    the compiled two-loop structure (paper eq. 21) and its simulation.
Model, Uncertain, IOLinearization, OperatingPoint, ClosedLoop, chain_gains
    a symbolic model → its nominal I/O linearization (paper §2) → an operating point → the
    compiled two-loop closed loop.
characterize, CharacterizedModel, perturbations, Perturbations
    the paper's Lemma 1 (the perturbations Δ a nominal inner loop leaves) and Lemma 2 (their
    first-order part as a polytope A(θ), B(θ), the rest bounded by W_d).
UncertainLinearModel, synthesize, Design, regions
    polytopic models → multi-model mixed H2/H∞ state feedback with LMI pole regions
    (paper Theorem 1), verified by true norms and poles at every vertex.
montecarlo, MonteCarloResult, compare, worst_case, robustness_margin, sampling, plots
    Monte Carlo robustness studies over θ ∈ Θ and x0 (sharded, checkpointed, on any
    executor), their results, pictures, worst cases and margins.
errors
    the exception classes.
"""

from . import errors
from ._core import __version__
from .closed_loop import (
    STATUS_NAMES,
    ClosedLoopTape,
    Simulator,
    SweepResult,
    Trajectory,
    compile_closed_loop,
)
from .compile import Tape, compile_tape
from . import plots, sampling
from .montecarlo import compare, montecarlo
from .results import MonteCarloResult
from .robustness import robustness_margin, worst_case
from .closed_loop import ClosedLoop, chain_gains
from .iolin import IOLinearization
from .model import Model, Uncertain
from .operating_point import OperatingPoint
from . import regions
from .synthesis import Design, synthesize
from .uncertainty import UncertainLinearModel
from .lemmas import CharacterizedModel, Perturbations, characterize, perturbations

__all__ = [
    "sampling",
    "plots",
    "montecarlo",
    "MonteCarloResult",
    "compare",
    "worst_case",
    "robustness_margin",
    "regions",
    "synthesize",
    "Design",
    "UncertainLinearModel",
    "characterize",
    "CharacterizedModel",
    "perturbations",
    "Perturbations",
    "__version__",
    "errors",
    "Tape",
    "compile_tape",
    "ClosedLoopTape",
    "compile_closed_loop",
    "Simulator",
    "Trajectory",
    "SweepResult",
    "STATUS_NAMES",
    "Model",
    "Uncertain",
    "IOLinearization",
    "OperatingPoint",
    "ClosedLoop",
    "chain_gains",
]
