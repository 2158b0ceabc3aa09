"""Exceptions raised by robustiol.

Every class derives from :class:`RobustiolError` and from the builtin exception it resembles,
so ``except ValueError`` keeps working for callers who do not know robustiol (as
python-control's ``ControlArgument`` does).

=============================  ==========================================================
``InvalidInput``               an argument has the wrong shape, dtype, value or range
``InvalidProgram``             a tape program failed the engine's validation
``UnsupportedExpression``      a sympy expression uses a function the tape cannot encode
``InvalidModel``               a model is inconsistent (shapes, symbols, bounds)
``RelativeDegreeError``        an output's relative degree is undefined or exceeds n
``SingularDecouplingMatrix``   β(x) is singular at the operating point (Assumption 5)
``NoSteadyState``              no steady state was found for the given set-points
``InfeasibleDesign``           the LMI synthesis found no (verified) solution
``CheckpointBusy``             another process (or study) holds a checkpoint directory's lock
``EngineError``                the Rust engine failed internally (a bug: please report)
``Interrupted``                Ctrl-C stopped a sweep; it carries the finished samples
=============================  ==========================================================

``Interrupted`` is the one exception that does not derive from :class:`RobustiolError`: it is a
``KeyboardInterrupt``, so ``except Exception`` does not swallow a Ctrl-C.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "RobustiolError",
    "InvalidInput",
    "InvalidProgram",
    "UnsupportedExpression",
    "InvalidModel",
    "RelativeDegreeError",
    "SingularDecouplingMatrix",
    "NoSteadyState",
    "InfeasibleDesign",
    "CheckpointBusy",
    "EngineError",
    "Interrupted",
]


class RobustiolError(Exception):
    """Base class of every exception robustiol raises."""


class InvalidInput(RobustiolError, ValueError):
    """An argument has the wrong shape, dtype, value or range."""


class InvalidProgram(InvalidInput):
    """A tape program was rejected by the engine's validation."""


class UnsupportedExpression(InvalidInput):
    """A sympy expression contains a function or object the tape cannot encode."""


class InvalidModel(InvalidInput):
    """A model definition is inconsistent."""


class RelativeDegreeError(InvalidModel):
    """An output's relative degree is undefined or exceeds the number of states."""


class SingularDecouplingMatrix(RobustiolError, ValueError):
    """The characteristic (decoupling) matrix β(x) is singular where it must be invertible."""


class NoSteadyState(RobustiolError, RuntimeError):
    """No steady state with a small residual was found for the given set-points and inputs."""


class InfeasibleDesign(RobustiolError, RuntimeError):
    """The synthesis problem has no solution, or the returned one failed verification."""


class CheckpointBusy(RobustiolError, RuntimeError):
    """A checkpoint directory is locked by another running study (its pid is in the message)."""


class EngineError(RobustiolError, RuntimeError):
    """The Rust engine failed internally. This is a bug; please report it."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or a KeyboardInterrupt raised by a progress callback) stopped a sweep.

    Attributes
    ----------
    status : (N,) uint8 ndarray
        The sweep's status codes: finished samples as computed, the others ``cancelled``.
    metrics : (N, width) ndarray
        Their metrics (NaN for the cancelled ones), as the engine reports them.
    result : SweepResult or None
        The same, as :meth:`robustiol.Simulator.sweep` would have returned it (set by the
        simulator).
    """

    status: Any = None
    metrics: Any = None
    result: Any = None
