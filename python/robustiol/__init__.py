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
and ``ClosedLoop.montecarlo`` call the stage functions above; they are attached by the package,
as each class's module loads, so that no early stage imports a later one.

Each name is imported from its stage when it is first used (``robustiol.Model``, ``from robustiol
import Model``): ``import robustiol`` alone loads none of sympy, scipy, cvxpy or matplotlib.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from typing import TYPE_CHECKING, Any

# --- the conveniences on early-stage objects, attached as their modules load ----------------------
#
# The package imports its stages only when a name is first used (PEP 562 ``__getattr__`` below), so
# that ``import robustiol`` (and ``python -m robustiol --help``) costs no sympy, scipy, cvxpy,
# pandas or matplotlib. The import system binds every newly loaded submodule on its package with
# ``setattr`` (whichever way it was imported: ``from robustiol.model import Model``, ``from
# robustiol.examples import cstr``, ``robustiol.Model``); this package's module class hooks that
# binding to attach the conveniences to the class just defined. The methods import the later
# stage they call when they are called: an import from the package root, not from an early stage.


def _model_io_linearize(self: Model, op: OperatingPoint | None = None, **kwargs: Any) -> IOLinearization:
    """The nominal I/O linearization (paper §2): :func:`robustiol.io_linearize` of this model."""
    from .iolin import io_linearize

    return io_linearize(self, op, **kwargs)


def _model_steady_state(
    self: Model, outputs: Any = None, inputs: Any = None, guess: Any = None, theta: Any = None, **kwargs: Any
) -> OperatingPoint:
    """A steady state from output set-points and/or input values: :func:`robustiol.steady_state`."""
    from .operating_point import steady_state

    return steady_state(self, outputs=outputs, inputs=inputs, guess=guess, theta=theta, **kwargs)


def _lin_perturbations(self: IOLinearization) -> Perturbations:
    """Lemma 1 (eqs. 9–22): the perturbations Δ this nominal loop leaves in the true plant, as
    sympy expressions — :func:`robustiol.perturbations`."""
    from .perturbations import perturbations

    return perturbations(self)


def _loop_montecarlo(self: ClosedLoop, n: int | None = None, **kwargs: Any) -> MonteCarloResult:
    """A Monte Carlo robustness study of this loop: :func:`robustiol.montecarlo` (the parameter
    box defaults to the model's :class:`~robustiol.Uncertain` bounds)."""
    from .montecarlo import montecarlo

    return montecarlo(self, n, **kwargs)


for _name, _fn in (("io_linearize", _model_io_linearize), ("steady_state", _model_steady_state),
                   ("perturbations", _lin_perturbations), ("montecarlo", _loop_montecarlo)):
    _fn.__name__ = _name
    _fn.__qualname__ = _name
del _name, _fn

#: submodule → (class, {method name: function}) attached when the submodule has loaded.
_CONVENIENCES: dict[str, tuple[str, dict[str, Any]]] = {
    "model": ("Model", {"io_linearize": _model_io_linearize, "steady_state": _model_steady_state}),
    "iolin": ("IOLinearization", {"perturbations": _lin_perturbations}),
    "closed_loop": ("ClosedLoop", {"montecarlo": _loop_montecarlo}),
}
#: Submodules that share their name with the function they define; the package's name is the
#: function (``robustiol.montecarlo(loop, n)``), whenever the submodule is first imported.
_FUNCTION_NAMED = ("montecarlo", "perturbations")


class _Package(types.ModuleType):
    """The module class of ``robustiol``: binding a newly imported submodule on the package
    attaches that submodule's conveniences (:data:`_CONVENIENCES`)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and value.__name__ == f"{__name__}.{name}":
            if name in _CONVENIENCES:
                cls_name, methods = _CONVENIENCES[name]
                cls = getattr(value, cls_name)
                for method, fn in methods.items():
                    setattr(cls, method, fn)
            if name in _FUNCTION_NAMED:
                value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

from . import errors  # noqa: E402  (cheap: the exception classes only)
from ._core import __version__  # noqa: E402

# --- the public names, imported from their stage when first used ---------------------------------

#: public name → the submodule that defines it (a name equal to its submodule's is that module,
#: except the two functions of :data:`_FUNCTION_NAMED`).
_SOURCES: dict[str, str] = {
    "ParameterSpace": "parameters", "Uncertain": "parameters",
    "Model": "model",
    "OperatingPoint": "operating_point", "steady_state": "operating_point",
    "IOLinearization": "iolin", "io_linearize": "iolin",
    "Measurement": "measurement", "EKF": "measurement", "HighGainObserver": "measurement",
    "UncertainLinearModel": "polytope",
    "Perturbations": "perturbations", "perturbations": "perturbations",
    "CharacterizedModel": "uncertainty", "characterize": "uncertainty",
    "zero_dynamics_over_theta": "assumptions", "ZeroDynamicsReport": "assumptions",
    "regions": "regions",
    "Design": "synthesis", "synthesize": "synthesis",
    "certify": "certificate", "LoopCertificate": "certificate",
    "Tape": "compile", "compile_tape": "compile", "ClosedLoopTape": "compile", "compile_closed_loop": "compile",
    "signals": "signals",
    "Signal": "signals", "step": "signals", "ramp": "signals", "sequence": "signals", "samples": "signals",
    "expression": "signals",
    "Simulator": "engine", "Trajectory": "engine", "SweepResult": "engine", "SolverOptions": "engine",
    "STATUS_NAMES": "engine",
    "ClosedLoop": "closed_loop", "chain_gains": "closed_loop",
    "Specification": "specification", "Verdict": "specification",
    "sampling": "sampling",
    "MonteCarloResult": "results",
    "plots": "plots",
    "montecarlo": "montecarlo", "compare": "montecarlo",
    "worst_case": "robustness", "robustness_margin": "robustness", "check_certificate": "robustness",
}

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

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from . import plots, regions, sampling, signals
    from .assumptions import ZeroDynamicsReport, zero_dynamics_over_theta
    from .certificate import LoopCertificate, certify
    from .closed_loop import ClosedLoop, chain_gains
    from .compile import ClosedLoopTape, Tape, compile_closed_loop, compile_tape
    from .engine import STATUS_NAMES, Simulator, SolverOptions, SweepResult, Trajectory
    from .iolin import IOLinearization, io_linearize
    from .measurement import EKF, HighGainObserver, Measurement
    from .model import Model
    from .montecarlo import compare, montecarlo
    from .operating_point import OperatingPoint, steady_state
    from .parameters import ParameterSpace, Uncertain
    from .perturbations import Perturbations, perturbations
    from .polytope import UncertainLinearModel
    from .results import MonteCarloResult
    from .robustness import check_certificate, robustness_margin, worst_case
    from .signals import Signal, expression, ramp, samples, sequence, step
    from .specification import Specification, Verdict
    from .synthesis import Design, synthesize
    from .uncertainty import CharacterizedModel, characterize
else:

    def __getattr__(name: str) -> Any:
        """A public name (imported from its stage now), or a submodule (imported now, as an
        eager package would have it: ``robustiol.iolin.io_linearize``)."""
        source = _SOURCES.get(name)
        if source is not None:
            module = importlib.import_module(f".{source}", __name__)
            value = module if source == name and name not in _FUNCTION_NAMED else getattr(module, name)
            globals()[name] = value
            return value
        if not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
            return importlib.import_module(f".{name}", __name__)
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(globals()) | set(__all__))
