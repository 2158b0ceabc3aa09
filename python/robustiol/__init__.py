"""robustiol: robust controllers for uncertain multivariable nonlinear plants.

Implements Kolavennu, Palanki & Cockburn (2001), "Robust controller design for multivariable
nonlinear systems via multi-model H2/H∞ synthesis": an I/O-linearizing inner loop built on
the nominal parameters, an outer gain designed for the uncertainty it leaves behind, and a
Rust engine that simulates the nonlinear closed loop over thousands to millions of samples.

Public API, stage by stage (each stage imports only the ones before it)
--------------------------------------------------------------------------
Model, Uncertain, ParameterSpace
    a symbolic model ẋ = f(x, θ) + g(x, θ) u, y = h(x) (paper eq. 1) and its parameters θ.
steady_state, OperatingPoint
    an operating point from set-points and input values.
io_linearize, IOLinearization
    the nominal I/O linearization (paper §2: relative degrees, β, α, z, η, zero dynamics).
Measurement, EKF, HighGainObserver
    what the plant measures (sensors c(x) with noise, quantization, a time constant), whether
    the state is observable from it at an operating point, and the estimator the loop then runs
    on (``ClosedLoop(..., measurement=, estimator=)``).
perturbations, Perturbations, characterize, CharacterizedModel, UncertainLinearModel
    Lemma 1 (the perturbations Δ a nominal inner loop leaves) and Lemma 2 (their first-order
    part as a polytope A(θ), B(θ), the rest bounded by W_d — a certified bound by default).
zero_dynamics_over_theta, ZeroDynamicsReport
    Theorem 2's assumptions over the whole box Θ: the zero dynamics' equilibria and stability
    in a region, β nonsingular.
synthesize, Design, regions
    multi-model mixed H2/H∞ state feedback with LMI pole regions (paper Theorem 1), verified by
    true norms and poles at every vertex, γ and ν certified by the returned (X, K).
certify, LoopCertificate, check_certificate
    what the design honestly guarantees for the nonlinear loop (ultimate boundedness in an
    invariant ellipsoid inside the region), and its check by simulation.
compile_tape, Tape, compile_closed_loop, ClosedLoopTape
    sympy expressions → the engine's register program.
signals, step, ramp, sequence, samples, expression, Signal
    references, disturbances and drifting parameters as functions of time (exact
    derivatives for relative degrees r > 1), scaled per sample by scenario values.
Simulator, Trajectory, SweepResult, SolverOptions, STATUS_NAMES
    the compiled closed loop bound to its numbers and simulated by the engine (a status says
    how a trajectory's integration ended).
Specification, Verdict
    what a trajectory must do to pass (settled, bounds on deviations, overshoot, inputs, a
    state region), judged per sample.
ClosedLoop, chain_gains
    a model's two-loop closed loop (paper eq. 21, Fig. 1).
montecarlo, MonteCarloResult, compare, worst_case, robustness_margin, sampling, plots
    Monte Carlo robustness studies over θ ∈ Θ and x0 (sharded, checkpointed, on any
    executor), their results, pictures, worst cases and margins.
errors
    the exception classes.

For convenience ``Model.io_linearize``, ``Model.steady_state``, ``IOLinearization.perturbations``
and ``ClosedLoop.montecarlo`` call the stage functions above; they are attached here, by the
package, so that no early stage imports a later one.
"""

from typing import Any

from . import errors
from ._core import __version__
from .parameters import ParameterSpace, Uncertain
from .model import Model
from .operating_point import OperatingPoint, steady_state
from .iolin import IOLinearization, io_linearize
from .measurement import EKF, HighGainObserver, Measurement
from .polytope import UncertainLinearModel
from .perturbations import Perturbations, perturbations
from .uncertainty import CharacterizedModel, characterize
from .assumptions import ZeroDynamicsReport, zero_dynamics_over_theta
from . import regions
from .synthesis import Design, synthesize
from .certificate import LoopCertificate, certify
from .compile import ClosedLoopTape, Tape, compile_closed_loop, compile_tape
from . import signals
from .signals import Signal, expression, ramp, samples, sequence, step
from .engine import STATUS_NAMES, Simulator, SolverOptions, SweepResult, Trajectory
from .closed_loop import ClosedLoop, chain_gains
from .specification import Specification, Verdict
from . import sampling
from .results import MonteCarloResult
from . import plots
from .montecarlo import compare, montecarlo
from .robustness import check_certificate, robustness_margin, worst_case

__all__ = [
    "__version__",
    "errors",
    "ParameterSpace",
    "Uncertain",
    "Model",
    "OperatingPoint",
    "steady_state",
    "IOLinearization",
    "io_linearize",
    "Measurement",
    "EKF",
    "HighGainObserver",
    "UncertainLinearModel",
    "Perturbations",
    "perturbations",
    "CharacterizedModel",
    "characterize",
    "zero_dynamics_over_theta",
    "ZeroDynamicsReport",
    "regions",
    "Design",
    "synthesize",
    "certify",
    "LoopCertificate",
    "Tape",
    "compile_tape",
    "ClosedLoopTape",
    "compile_closed_loop",
    "signals",
    "Signal",
    "step",
    "ramp",
    "sequence",
    "samples",
    "expression",
    "Simulator",
    "Trajectory",
    "SweepResult",
    "SolverOptions",
    "STATUS_NAMES",
    "ClosedLoop",
    "chain_gains",
    "Specification",
    "Verdict",
    "sampling",
    "MonteCarloResult",
    "plots",
    "montecarlo",
    "compare",
    "worst_case",
    "robustness_margin",
    "check_certificate",
]


# --- conveniences on early-stage objects ---------------------------------------------------------


def _model_io_linearize(self: Model, op: OperatingPoint | None = None, **kwargs: Any) -> IOLinearization:
    """The nominal I/O linearization (paper §2): :func:`robustiol.io_linearize` of this model."""
    return io_linearize(self, op, **kwargs)


def _model_steady_state(
    self: Model, outputs: Any = None, inputs: Any = None, guess: Any = None, theta: Any = None, **kwargs: Any
) -> OperatingPoint:
    """A steady state from output set-points and/or input values: :func:`robustiol.steady_state`."""
    return steady_state(self, outputs=outputs, inputs=inputs, guess=guess, theta=theta, **kwargs)


def _lin_perturbations(self: IOLinearization) -> Perturbations:
    """Lemma 1 (eqs. 9–22): the perturbations Δ this nominal loop leaves in the true plant, as
    sympy expressions — :func:`robustiol.perturbations`."""
    return perturbations(self)


def _loop_montecarlo(self: ClosedLoop, n: int | None = None, **kwargs: Any) -> MonteCarloResult:
    """A Monte Carlo robustness study of this loop: :func:`robustiol.montecarlo` (the parameter
    box defaults to the model's :class:`~robustiol.Uncertain` bounds)."""
    return montecarlo(self, n, **kwargs)


Model.io_linearize = _model_io_linearize  # type: ignore[attr-defined]
Model.steady_state = _model_steady_state  # type: ignore[attr-defined]
IOLinearization.perturbations = _lin_perturbations  # type: ignore[attr-defined]
ClosedLoop.montecarlo = _loop_montecarlo  # type: ignore[attr-defined]
for _name, _fn in (("io_linearize", _model_io_linearize), ("steady_state", _model_steady_state),
                   ("perturbations", _lin_perturbations), ("montecarlo", _loop_montecarlo)):
    _fn.__name__ = _name
    _fn.__qualname__ = _name
del _name, _fn
