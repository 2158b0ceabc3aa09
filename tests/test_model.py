"""robustiol.Model and Uncertain: validation with messages that say what is wrong, plain data
(pickle, repr), nominal substitution, and steady states (robustiol.operating_point)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import sympy as sp

import iolin_models
from robustiol import Model, OperatingPoint, Uncertain
from robustiol.errors import InvalidInput, InvalidModel, NoSteadyState
from robustiol.examples import cstr

x1, x2, u1, u2, th, c = sp.symbols("x1 x2 u1 u2 theta c")


def _ok(**over):
    kw = dict(
        states=[x1, x2], inputs=[u1], outputs=[x1], f=[x2, -th * x1 - c * x2], g=[0, 1],
        parameters={th: Uncertain(1.0, 0.5, 2.0)}, constants={c: 0.3},
    )
    kw.update(over)
    return Model(**kw)


def _raises(words, fn, cls=InvalidModel):
    with pytest.raises(cls) as info:
        fn()
    msg = str(info.value)
    for w in [words] if isinstance(words, str) else words:
        assert w in msg, f"{w!r} not in {msg!r}"


# --- Uncertain ----------------------------------------------------------------------------


def test_uncertain_validates_bounds_and_nominal():
    assert Uncertain(1, 0, 2) == Uncertain(1.0, 0.0, 2.0)
    assert repr(Uncertain(1.2e6, 1.8e5, 2.2e6)) == "Uncertain(1.2e+06, 180000, 2.2e+06)"
    _raises(["low", "high"], lambda: Uncertain(1, 3, 2))
    _raises(["nominal", "outside"], lambda: Uncertain(5, 0, 2))
    _raises("finite", lambda: Uncertain(1, 0, math.inf))
    _raises("finite", lambda: Uncertain(math.nan, 0, 1))
    _raises("real number", lambda: Uncertain("a", 0, 1))


# --- Model validation: every InvalidModel case ------------------------------------------------


def test_valid_model_basics():
    M = _ok()
    assert (M.n, M.m, M.p) == (2, 1, 1)
    assert M.f.shape == (2, 1) and M.g.shape == (2, 1) and M.h.shape == (1, 1)
    assert M.f_nominal == sp.Matrix([x2, -1.0 * x1 - c * x2])
    assert M.g_nominal == sp.Matrix([0, 1])
    assert M.theta_nominal == {th: 1.0}
    assert M.f_at({"theta": 2.0})[1] == -2.0 * x1 - c * x2


def test_wrong_lengths_and_shapes():
    _raises(["f has 1 entries", "n = 2"], lambda: _ok(f=[x2]))
    _raises(["g must be n×m = 2×1", "3×1"], lambda: _ok(g=[0, 1, 2]))
    _raises("2×2", lambda: _ok(g=sp.Matrix([[0, 1], [1, 0]])))
    _raises("empty", lambda: _ok(states=[]))
    _raises("Symbols", lambda: _ok(states=[x1, x1 + 1]))
    _raises("repeat", lambda: _ok(states=[x1, x1]))


def test_square_system_needed():
    _raises(["2 outputs and 1 inputs", "square system"], lambda: _ok(outputs=[x1, x2]))
    _raises(["1 outputs and 2 inputs", "square"], lambda: _ok(inputs=[u1, u2], g=[[0, 0], [1, 1]]))


def test_free_symbols_must_be_declared():
    q = sp.Symbol("q")
    _raises(["f[1]", "['q']", "none of the states, parameters or constants"], lambda: _ok(f=[x2, -q * x1]))
    _raises(["g[1,0]", "'q'"], lambda: _ok(g=[0, q]))
    _raises(["outputs[0]", "'q'"], lambda: _ok(outputs=[x1 + q]))
    _raises(["outputs[0]", "uncertain parameter"], lambda: _ok(outputs=[th * x1]))


def test_inputs_must_not_appear_in_f_or_g():
    _raises(["f[1]", "input", "u1", "input-affine"], lambda: _ok(f=[x2, -x1 + u1**2]))
    _raises(["g[1,0]", "input", "u1"], lambda: _ok(g=[0, 1 + u1]))
    _raises(["outputs[0]", "input"], lambda: _ok(outputs=[x1 + u1]))


def test_bounds_and_nonfinite_numbers():
    _raises(["low", "> high"], lambda: _ok(parameters={th: (1.0, 3.0, 2.0)}))
    _raises("outside", lambda: _ok(parameters={th: (4.0, 0.5, 2.0)}))
    _raises(["constant c", "finite"], lambda: _ok(constants={c: math.inf}))
    _raises(["constant c", "finite"], lambda: _ok(constants={c: float("nan")}))
    _raises(["f[1]", "non-finite"], lambda: _ok(f=[x2, sp.oo * x1]))
    _raises(["g[1,0]", "non-finite"], lambda: _ok(g=[0, sp.nan]))
    _raises("Uncertain(nominal, low, high)", lambda: _ok(parameters={th: 1.0}))


def test_symbol_in_two_roles():
    _raises(["['theta']", "parameters", "constants"], lambda: _ok(constants={c: 0.3, th: 1.0}))
    _raises(["['x1']", "states", "inputs"], lambda: _ok(inputs=[x1]))


# --- plain data -------------------------------------------------------------------------------


def test_model_pickles_and_prints():
    M = cstr.model()
    M2 = pickle.loads(pickle.dumps(M))
    assert M2 == M
    assert M2.f == M.f and M2.parameters == M.parameters and M2.constants == M.constants
    text = repr(M)
    for w in ["Model('cstr'", "states=[C_A, C_B, T]", "inputs=[F_V, Q]", "outputs=[C_B, T]", "A2: Uncertain(1.2e+06, 180000, 2.2e+06)"]:
        assert w in text, text
    assert "constants={c: 0.3}" in repr(_ok())


def test_cstr_nominal_substitutes_theta_only():
    M = cstr.model()
    A2 = M.parameter("A2")
    assert A2 in M.f.free_symbols and A2 not in M.f_nominal.free_symbols
    assert sp.Symbol("E2") in M.f_nominal.free_symbols  # constants stay symbolic
    assert M.g_nominal == M.g  # g does not depend on A2 (Δ_β = 0, docs/paper-notes.md)


# --- steady states ------------------------------------------------------------------------------


def test_cstr_steady_state_matches_anchors():
    M = cstr.model()
    CA, CB, T = M.states
    FV, Q = M.inputs
    ref = cstr.steady_state()  # closed form of docs/paper-notes.md
    for outputs in ({T: ref.x[2]}, {CB: ref.x[1]}):
        op = M.steady_state(outputs=outputs, inputs={FV: 0.1}, guess=[0.3, 0.7, 380.0])
        np.testing.assert_allclose(op.x, ref.x, rtol=1e-10)
        np.testing.assert_allclose(op.u, ref.u, rtol=1e-10)
        np.testing.assert_allclose(op.y, ref.x[1:], rtol=1e-10)
    assert op.x[2] == pytest.approx(378.73, abs=0.01)
    assert op.x[0] == pytest.approx(0.2789, abs=1e-4)
    assert op.x[1] == pytest.approx(0.6992, abs=1e-4)
    assert op.u[1] == pytest.approx(331.0, abs=0.1)
    assert "OperatingPoint(x=[0.278925, 0.699152, 378.727]" in repr(op)
    # Names and sequences work as keys; the default guess starts T at its set-point.
    op2 = M.steady_state(outputs=[None, ref.x[2]], inputs={"F_V": 0.1})
    np.testing.assert_allclose(op2.x, ref.x, rtol=1e-10)


def test_steady_state_counts_specifications():
    M = cstr.model()
    _, CB, T = M.states
    FV, Q = M.inputs
    _raises(["exactly m = 2", "got 1", "1 missing", "Q"], lambda: M.steady_state(outputs={T: 380.0}), InvalidInput)
    _raises(["exactly m = 2", "got 3", "1 extra"], lambda: M.steady_state(outputs={T: 380.0, CB: 0.7}, inputs={FV: 0.1}), InvalidInput)
    _raises(["got 0", "2 missing"], lambda: M.steady_state(), InvalidInput)
    _raises("none of the model's outputs", lambda: M.steady_state(outputs={"C_A": 0.3}, inputs={FV: 0.1}), InvalidInput)


def test_pendulum_steady_state_known_input():
    M = iolin_models.pendulum()
    p = iolin_models.PENDULUM
    op = M.steady_state(outputs={0: math.pi / 4})
    np.testing.assert_allclose(op.x, [math.pi / 4, 0.0], atol=1e-13)
    assert op.u[0] == pytest.approx(p["mass"] * p["g0"] * p["l"] * math.sin(math.pi / 4), rel=1e-12)


def test_no_steady_state_is_a_clear_error():
    x, u = sp.symbols("x u")
    M = Model([x], [u], [x], f=[x**2 + 1], g=[1])
    with pytest.raises(NoSteadyState, match="no steady state found"):
        M.steady_state(inputs={u: 1.0})
    assert isinstance(M.steady_state(inputs={u: -5.0}), OperatingPoint)
