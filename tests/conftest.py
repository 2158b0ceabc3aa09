"""Fixtures shared by the test modules."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from robustiol.examples import cstr


@pytest.fixture(scope="session")
def cstr_setup() -> SimpleNamespace:
    """The paper's CSTR as the tutorial sets it up: the model, its operating point at the
    closed-form T_S with F/V = 0.1 1/min, the I/O linearization and the characterization region
    C_A, C_B ± 0.1 kmol/m³, T ± 10 K about x_s (``M``, ``op``, ``lin``, ``region``)."""
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: cstr.steady_state().x[2]}, inputs={M.inputs[0]: 0.1})
    x = op.x
    region = {"C_A": (x[0] - 0.1, x[0] + 0.1), "C_B": (x[1] - 0.1, x[1] + 0.1), "T": (x[2] - 10, x[2] + 10)}
    return SimpleNamespace(M=M, op=op, lin=M.io_linearize(op), region=region)


@pytest.fixture(scope="session")
def cstr_plant(cstr_setup: SimpleNamespace) -> tuple:
    """(lin, op, plant): the CSTR of ``cstr_setup`` characterized (Lemmas 1–2, certified W_d)."""
    from robustiol import characterize

    s = cstr_setup
    return s.lin, s.op, characterize(s.lin, s.op, region=s.region)
