"""Machine code for the tape (``Simulator(codegen=...)``): the kernels compiled by the engine
give bitwise the interpreter's studies — on the CSTR, on the two-link arm (sin/cos) tracking a
joint path (the signal program is compiled too), and on the CSTR under an EKF with noisy
sensors and process noise — on 1 and 2 threads and in shards; the choice is validated, and
the environment's ``ROBUSTIOL_CODEGEN`` sets the default."""

from __future__ import annotations

import platform

import numpy as np
import pytest
import sympy as sp

from robustiol import ClosedLoop, Measurement, chain_gains
from robustiol.engine import CODEGEN
from robustiol.errors import InvalidInput
from robustiol.examples import cstr
from robustiol.examples import two_link_arm as arm
from robustiol.signals import expression

X86 = platform.machine() in ("x86_64", "AMD64")


def _cstr(**kw):
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    return M, op, M.io_linearize(op)


def _loops():
    """(name, loop builder taking codegen=, θ samples, x0, t_final)."""
    rng = np.random.default_rng(3)
    M, op, lin = _cstr()
    cstr_theta = rng.uniform(1.8e5, 2.2e6, size=(40, 1))

    def plain(**kw):
        return ClosedLoop(lin, op, cstr.K_ROBUST, **kw)

    def ekf(**kw):
        meas = Measurement(M, ["C_B", "T"], noise={"C_B": 2e-3, "T": 0.1})
        return ClosedLoop(lin, op, cstr.K_ROBUST, sample_time=0.05, measurement=meas, initial_error={"C_A": 0.05},
                          process_noise={"T": 0.05}, noise_seed=7, **kw)

    A = arm.model()
    aop = A.steady_state(outputs=dict(zip(("q1", "q2"), arm.SET_POINT)), guess=[0.5, 0.5, 0.3, -0.2])
    alin = A.io_linearize(aop)
    t = sp.Symbol("t")
    q1s, q2s = (float(v) for v in arm.SET_POINT)
    path = {"q1": expression(q1s + 0.4 * sp.sin(0.8 * t), t), "q2": expression(q2s - 0.3 * (1 - sp.cos(1.2 * t)), t)}
    K = chain_gains(alin.relative_degrees, [[-2.0, -3.0], [-2.0, -3.0]])

    def tracking(**kw):
        return ClosedLoop(alin, aop, K, reference=path, **kw)

    lo, hi = A.theta.low, A.theta.high
    arm_theta = lo + (hi - lo) * rng.uniform(size=(24, len(lo)))
    return [
        ("cstr", plain, cstr_theta, cstr.X0_FIG3, 10.0),
        ("cstr_ekf", ekf, cstr_theta[:20, :] * 0.1 + 1.6e5, cstr.X0_FIG3, 3.0),
        ("arm_tracking", tracking, arm_theta, np.array([q1s + 0.1, q2s, 0.0, 0.0]), 4.0),
    ]


LOOPS = _loops()


@pytest.mark.parametrize("name, build, theta, x0, t_final", LOOPS, ids=[c[0] for c in LOOPS])
def test_machine_code_gives_bitwise_the_interpreters_study(name, build, theta, x0, t_final):
    native, interp = build(codegen="native"), build(codegen="interpreter")
    assert interp.simulator.codegen == "interpreter"
    if X86:
        assert native.simulator.codegen == "native", native.simulator.engine.codegen_error
    want = interp.sweep(theta, x0, t_final, threads=1)
    assert want.fraction_ok() == 1.0
    n = theta.shape[0]
    runs = {
        "native, 1 thread": native.sweep(theta, x0, t_final, threads=1),
        "native, 2 threads": native.sweep(theta, x0, t_final, threads=2),
        "interpreter, 2 threads": interp.sweep(theta, x0, t_final, threads=2),
    }
    cut = n // 3
    parts = [native.sweep(theta[a:b], x0, t_final, threads=1, first_sample=a) for a, b in ((0, cut), (cut, n))]
    for label, got in runs.items():
        np.testing.assert_array_equal(got.status, want.status, err_msg=label)
        for metric, col in want.metrics.items():
            np.testing.assert_array_equal(got.metrics[metric], col, err_msg=f"{label}: {metric}")
    for metric, col in want.metrics.items():
        np.testing.assert_array_equal(np.concatenate([p.metrics[metric] for p in parts]), col, err_msg=metric)


def test_the_choice_is_validated_and_the_environment_sets_the_default(monkeypatch):
    assert CODEGEN == ("native", "interpreter")
    _, op, lin = _cstr()
    with pytest.raises(InvalidInput, match="codegen must be one of"):
        ClosedLoop(lin, op, cstr.K_ROBUST, codegen="jit")
    monkeypatch.setenv("ROBUSTIOL_CODEGEN", "interpreter")
    assert ClosedLoop(lin, op, cstr.K_ROBUST).simulator.codegen == "interpreter"
    if X86:
        # An explicit choice wins over the environment.
        assert ClosedLoop(lin, op, cstr.K_ROBUST, codegen="native").simulator.codegen == "native"
    monkeypatch.delenv("ROBUSTIOL_CODEGEN")
    if X86:
        assert ClosedLoop(lin, op, cstr.K_ROBUST).simulator.codegen == "native"
