"""Measurement models and observability (robustiol.measurement): PBH known answers, the
linearization against finite differences of a hand-written CSTR, agreement with the rank of
the observability matrix, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import cstr_reference as ref
from robustiol import Model, Uncertain
from robustiol.errors import InvalidInput
from robustiol.examples import cstr
from robustiol.measurement import OBSERVABILITY_TOL, Measurement

x1, x2, u, a = sp.symbols("x1 x2 u a")


def _linear(A, B):
    """ẋ = A x + B u (2 states, 1 input), y = x1, with an unused uncertain parameter."""
    f = [A[0][0] * x1 + A[0][1] * x2, A[1][0] * x1 + A[1][1] * x2]
    M = Model([x1, x2], [u], [x1], f, [[B[0]], [B[1]]], parameters={a: Uncertain(1.0, 0.5, 2.0)})
    return M, M.steady_state(outputs={x1: 0.0})


def test_pbh_known_answers():
    """The double integrator: x1 sees both modes (margin exactly 1: σ_min([A; C]) = ‖[A; C]‖ = 1),
    x2 does not see x1 (λ = 0 along x1). Decoupled modes −1 and −2: x1 alone misses λ = −2 along
    x2, x1 + x2 sees both."""
    M, op = _linear([[0, 1], [0, 0]], [0, 1])
    seen = Measurement(M, ["x1"]).observability(op)
    assert seen.observable and seen.margin == pytest.approx(1.0, rel=1e-12)
    blind = Measurement(M, ["x2"]).observability(op)
    assert not blind.observable and blind.unseen == ((0j, {"x1": 1.0}),)
    with pytest.raises(InvalidInput, match=r"do not observe.*λ = 0 along x1 \+1"):
        Measurement(M, ["x2"]).require_observable(op)
    D, opD = _linear([[-1, 0], [0, -2]], [1, 1])
    miss = Measurement(D, ["x1"]).observability(opD)
    assert not miss.observable and len(miss.unseen) == 1
    lam, direction = miss.unseen[0]
    assert lam == pytest.approx(-2.0) and direction == {"x2": 1.0}
    assert Measurement(D, [x1 + x2]).observability(opD).observable


@pytest.mark.parametrize("seed", range(5))
def test_the_verdict_is_the_rank_of_the_observability_matrix(seed):
    """Random 2-state linear plants, one of them made unobservable by construction (C orthogonal
    to an eigenvector): the PBH verdict equals rank [C; CA] = 2."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(2, 2)).round(3)
    w, V = np.linalg.eig(A)
    for c in (rng.normal(size=2).round(3), None):
        if c is None:
            if np.iscomplexobj(w) and np.abs(w.imag).max() > 0:
                continue  # a real C orthogonal to a complex eigenvector does not exist
            v = np.real(V[:, 0])
            c = np.array([v[1], -v[0]])
        M, op = _linear(A.tolist(), [1, 0])
        obs = Measurement(M, [float(c[0]) * x1 + float(c[1]) * x2]).observability(op)
        rank = np.linalg.matrix_rank(np.vstack([c, c @ A]), tol=1e-8)
        assert obs.observable == (rank == 2), (A, c, obs.margin)


def test_the_cstr_linearization_and_its_sensors():
    """A and C at the CSTR's operating point against central differences of the hand-written
    right-hand side; T with C_B (an analyzer) sees every mode, and so does T alone, but barely
    (its margin is a thousand times smaller)."""
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    m = Measurement(M, ["T", "C_B"], noise={"T": 0.1, "C_B": 0.005}, quantization={"T": 0.01}, time_constant=0.1)
    A, C = m.linearization(op)
    rhs = lambda x: ref.f(x, ref.A2_NOMINAL) + ref.g(x) @ op.u  # noqa: E731
    h = 1e-6 * np.maximum(np.abs(op.x), 1.0)
    fd = np.column_stack([(rhs(op.x + h[k] * np.eye(3)[k]) - rhs(op.x - h[k] * np.eye(3)[k])) / (2 * h[k]) for k in range(3)])
    np.testing.assert_allclose(A, fd, rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(C, [[0, 0, 1], [0, 1, 0]])
    both, alone = m.observability(op), Measurement(M, ["T"]).observability(op)
    assert both.observable and alone.observable and alone.margin < both.margin / 100 and alone.margin > OBSERVABILITY_TOL
    np.testing.assert_array_equal(m.noise_std, [0.1, 0.005])
    assert [s.quantum for s in m.sensors] == [0.01, None] and [s.time_constant for s in m.sensors] == [0.1, 0.1]
    assert "T = T ± 0.1" in repr(m)


def test_bad_measurements_are_refused_with_what_to_fix():
    M = cstr.model()
    C_A, C_B, T = M.states
    A2, Q = list(M.parameters)[0], M.inputs[1]
    cases = [
        (dict(measured=["P"]), "is not a state"),
        (dict(measured=[T + Q]), "uses \\['Q'\\]"),
        (dict(measured=[A2 * T]), "uses \\['A2'\\]"),
        (dict(measured=[sp.Symbol("CA0") * 2]), "does not depend on the state"),
        (dict(measured=[]), "at least one sensor"),
        (dict(measured=["T", T]), "twice"),
        (dict(measured=["T"], noise=-1.0), "noise\\['T'\\] must be ≥ 0"),
        (dict(measured=["T"], noise={"C_B": 0.1}), "not measured"),
        (dict(measured=["T", "C_B"], noise=[0.1]), "one entry per sensor"),
        (dict(measured=["T"], quantization=[-0.1]), "quantization"),
        (dict(measured=["T"], names=["a", "b"]), "distinct names"),
    ]
    for kwargs, match in cases:
        with pytest.raises(InvalidInput, match=match):
            Measurement(M, **kwargs)
    with pytest.raises(InvalidInput, match="robustiol.Model"):
        Measurement("cstr", ["T"])
