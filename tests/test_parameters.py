"""One parameter space: every stage reads θ the same way, and the coordinates of eq. (67) keep
their sign convention (θ > 0 is a parameter below its nominal value)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import sympy as sp

import robustiol
from robustiol import ClosedLoop, Model, ParameterSpace, Uncertain, montecarlo
from robustiol.errors import InvalidInput, InvalidModel
from robustiol.examples import cstr

a, b, x = sp.symbols("a b x")


def _space() -> ParameterSpace:
    return ParameterSpace.from_uncertain({a: Uncertain(2.0, 1.0, 4.0), b: Uncertain(-1.0, -3.0, 0.0)})


def test_values_in_every_form():
    s = _space()
    assert s.names == ("a", "b") and s.symbols == (a, b)
    np.testing.assert_array_equal(s.vector(), [2.0, -1.0])
    for theta in ({"a": 3.0}, {a: 3.0}, [3.0, -1.0], np.array([3.0, -1.0])):
        np.testing.assert_array_equal(s.vector(theta), [3.0, -1.0])
    many = s.matrix({b: [0.0, -2.0]})
    np.testing.assert_array_equal(many, [[2.0, 0.0], [2.0, -2.0]])  # a left out: nominal
    np.testing.assert_array_equal(s.matrix({"a": [1.0, 4.0], "b": [0.0, -3.0]}), [[1.0, 0.0], [4.0, -3.0]])
    assert s.subs({"b": 0.5}) == {a: sp.Float(2.0), b: sp.Float(0.5)}
    assert s.as_dict({"a": 1.5}) == {"a": 1.5, "b": -1.0}
    np.testing.assert_array_equal(s.box.low, [1.0, -3.0])
    assert pickle.loads(pickle.dumps(s)) == s


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda s: s.vector({"c": 1.0}), "unknown parameter 'c'; the parameters are \\['a', 'b'\\]"),
        (lambda s: s.vector([1.0]), "shape \\(2,\\)"),
        (lambda s: s.vector({"a": float("nan")}), "finite"),
        (lambda s: s.matrix(np.ones((3, 3))), "shape \\(N, 2\\)"),
        (lambda s: s.matrix({"a": [1.0, 2.0], "b": [1.0]}), "theta\\[b\\] must have 2 entries"),
        (lambda s: s.matrix({"a": [1.0], a: [2.0]}), "twice"),
        (lambda s: ParameterSpace.from_names(["a"]).box, "not known"),
    ],
)
def test_bad_values_are_refused_with_what_to_fix(call, match):
    with pytest.raises(InvalidInput, match=match):
        call(_space())


def test_relative_and_absolute_coordinates():
    s = _space()
    rel = s.coordinates("relative")
    # θ = (p_o − p)/p_o: θ > 0 is a parameter *below* nominal (eq. 67).
    np.testing.assert_allclose(rel.to_theta({"a": 1.0}), [0.5, 0.0])
    np.testing.assert_allclose(rel.box, [[-1.0, 0.5], [-2.0, 1.0]])  # a ∈ [1, 4]; b ∈ [-3, 0] about -1
    mixed = s.coordinates({"b": "absolute"})
    assert mixed.kinds == ("relative", "absolute") and mixed.description == {"a": "relative", "b": "absolute"}
    np.testing.assert_allclose(mixed.box, [[-1.0, 0.5], [-2.0, 1.0]])
    for th in ([0.25, -0.5], [-1.0, 1.0]):
        np.testing.assert_allclose(mixed.to_theta(mixed.to_physical(th)), th)
    sub = mixed.substitution()
    th_a, th_b = mixed.symbols
    assert sp.simplify(sub[a] - 2.0 * (1 - th_a)) == 0 and sp.simplify(sub[b] - (-1.0 + th_b)) == 0
    assert s.coordinates(reserved=["theta_a"]).names == ("theta_a_", "theta_b")
    with pytest.raises(InvalidInput, match="nominal value 0"):
        ParameterSpace.from_uncertain({a: Uncertain(0.0, -1.0, 1.0)}).coordinates("relative")
    with pytest.raises(InvalidInput, match="'relative' or 'absolute'"):
        s.coordinates("percent")


def test_the_cstr_convention():
    """A2 = 1.8e5 is θ = +0.85 (the low end of A2 is the high end of θ)."""
    M = cstr.model()
    rel = M.theta.coordinates()
    assert rel.to_theta({"A2": 1.8e5})[0] == pytest.approx(0.85)
    assert rel.to_physical([0.85])[0] == pytest.approx(1.8e5)
    np.testing.assert_allclose(rel.box, [[(1.2e6 - 2.2e6) / 1.2e6, 0.85]])


def test_every_stage_reads_theta_the_same_way():
    M = cstr.model()
    A2 = M.parameter("A2")
    assert M.theta.symbol(A2) is A2
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    lin = M.io_linearize(op)
    cl = ClosedLoop(lin, op, cstr.K_ROBUST)
    assert cl.parameters == M.theta and cl.simulator.parameters is M.theta
    t = np.linspace(0.0, 2.0, 5)
    by_name = cl.simulate(cstr.X0_FIG3, t, theta={"A2": 1.8e5})
    for form in ({A2: 1.8e5}, [1.8e5], np.array([1.8e5])):
        np.testing.assert_array_equal(cl.simulate(cstr.X0_FIG3, t, theta=form).y, by_name.y)
    values = np.array([1.8e5, 6e5, 2.2e6])
    ref = cl.sweep(values.reshape(-1, 1), cstr.X0_FIG3, 2.0)
    for form in ({A2: values}, {"A2": values}, values):
        np.testing.assert_array_equal(cl.sweep(form, cstr.X0_FIG3, 2.0).metrics["ise"], ref.metrics["ise"])
    # A study takes the same forms (it used to refuse a Symbol key) and its box defaults to the model's.
    by_symbol = montecarlo(cl, theta={A2: values}, x0=cstr.X0_FIG3, t_final=2.0, progress=False)
    by_array = montecarlo(cl, theta=values.reshape(-1, 1), x0=cstr.X0_FIG3, t_final=2.0, progress=False)
    assert by_symbol.identical(by_array) and by_symbol.settings["box"] == {"A2": [1.8e5, 2.2e6]}
    np.testing.assert_array_equal(by_symbol.metrics["ise"], ref.metrics["ise"])


def test_model_f_at_and_steady_state_take_the_same_forms():
    M = Model([x], [sp.Symbol("u")], [x], f=[-a * x + b], g=[1], parameters={a: Uncertain(2.0, 1.0, 4.0), b: Uncertain(0.0, -1.0, 1.0)})
    assert M.f_at({"a": 3.0}) == M.f_at({a: 3.0}) == M.f_at([3.0, 0.0]) == sp.ImmutableMatrix([-3.0 * x])
    op = M.steady_state(outputs={x: 1.0}, theta={a: 3.0})
    assert op.u[0] == pytest.approx(3.0) and op.theta == {"a": 3.0, "b": 0.0}
    with pytest.raises(InvalidModel, match="unknown parameter"):
        M.f_at({"c": 1.0})


def test_public():
    assert robustiol.ParameterSpace is ParameterSpace
    assert robustiol.sampling.Box is robustiol.parameters.Box
