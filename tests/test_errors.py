"""Every public entry point rejects bad arguments with a robustiol.errors exception that names
the offending argument."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

from robustiol import Simulator, _core, compile_tape, errors
from robustiol.errors import (
    EngineError,
    InfeasibleDesign,
    InvalidInput,
    InvalidModel,
    InvalidProgram,
    RelativeDegreeError,
    RobustiolError,
    SingularDecouplingMatrix,
    UnsupportedExpression,
)
from robustiol.examples import cstr


@pytest.fixture(scope="module")
def compiled():
    return cstr.compile_cstr()


@pytest.fixture(scope="module")
def ss():
    return cstr.steady_state()


@pytest.fixture(scope="module")
def sim(compiled):
    return cstr.simulator(cstr.K_ROBUST, compiled)


def _raises(words, fn, cls=InvalidInput):
    """Calls fn, expects `cls`, and checks that each word appears in the message."""
    with pytest.raises(cls) as info:
        fn()
    msg = str(info.value)
    for w in [words] if isinstance(words, str) else words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return info.value


# --- hierarchy ------------------------------------------------------------------------------


def test_exception_hierarchy():
    for cls in (
        InvalidInput,
        InvalidProgram,
        UnsupportedExpression,
        InvalidModel,
        RelativeDegreeError,
        SingularDecouplingMatrix,
        InfeasibleDesign,
        EngineError,
    ):
        assert issubclass(cls, RobustiolError)
    assert issubclass(InvalidInput, ValueError)
    for cls in (InvalidProgram, UnsupportedExpression, InvalidModel, RelativeDegreeError):
        assert issubclass(cls, InvalidInput)
    assert issubclass(RelativeDegreeError, InvalidModel)
    assert issubclass(SingularDecouplingMatrix, ValueError)
    assert issubclass(InfeasibleDesign, RuntimeError) and not issubclass(InfeasibleDesign, ValueError)
    assert issubclass(EngineError, RuntimeError)
    assert issubclass(errors.NoSteadyState, RuntimeError) and issubclass(errors.NoSteadyState, RobustiolError)
    # Ctrl-C stays a KeyboardInterrupt that `except Exception` does not swallow.
    assert issubclass(errors.Interrupted, KeyboardInterrupt) and not issubclass(errors.Interrupted, Exception)
    assert set(errors.__all__) == {
        "Interrupted",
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
    }
    assert issubclass(errors.CheckpointBusy, RuntimeError) and issubclass(errors.CheckpointBusy, RobustiolError)


def test_engine_errors_are_the_python_classes():
    """The binding raises robustiol.errors classes, so `except ValueError` also works."""
    with pytest.raises(ValueError):
        _core.Program(b"nope")
    with pytest.raises(InvalidProgram):
        _core.Program(b"nope")


# --- Simulator construction -----------------------------------------------------------------


def test_simulator_gain_shape(compiled):
    _raises(["K", "(2, 2)", "(3, 3)"], lambda: cstr.simulator(np.eye(3), compiled))
    _raises(["K", "(4,)"], lambda: cstr.simulator(np.ones(4), compiled))


def test_simulator_gain_not_finite(compiled):
    _raises("K", lambda: cstr.simulator(np.array([[np.nan, 0.0], [0.0, -1.0]]), compiled))
    _raises("K", lambda: cstr.simulator(np.array([[np.inf, 0.0], [0.0, -1.0]]), compiled))


def test_simulator_references(compiled, ss):
    K = cstr.K_ROBUST
    _raises(["z_ref", "(3,)"], lambda: Simulator(compiled, K, z_ref=[1.0, 2.0, 3.0], y_ref=ss.y, u_ref=ss.u))
    _raises(["y_ref", "(1,)"], lambda: Simulator(compiled, K, z_ref=ss.y, y_ref=[1.0], u_ref=ss.u))
    _raises("u_ref", lambda: Simulator(compiled, K, z_ref=ss.y, y_ref=ss.y, u_ref=[0.1, np.nan]))
    _raises("theta_nominal", lambda: Simulator(compiled, K, z_ref=ss.y, y_ref=ss.y, u_ref=ss.u, theta_nominal=[1, 2]))
    _raises("Ki", lambda: cstr.simulator(K, compiled, Ki=np.eye(3)))


def test_simulator_limits(compiled):
    _raises(["u_min[1]", "u_max[1]"], lambda: cstr.simulator(cstr.K_ROBUST, compiled, u_min=[0.0, 10.0], u_max=[1.0, 5.0]))
    _raises(["x_min[2]", "x_max[2]"], lambda: cstr.simulator(cstr.K_ROBUST, compiled, x_min=[0, 0, 300], x_max=[1, 1, 300]))
    _raises(["x_min[0]", "x_max[0]"], lambda: cstr.simulator(cstr.K_ROBUST, compiled, x_min=[2, 0, 0], x_max=[1, 1, 500]))
    _raises("u_min", lambda: cstr.simulator(cstr.K_ROBUST, compiled, u_min=[0.0, np.nan]))
    _raises("x_max", lambda: cstr.simulator(cstr.K_ROBUST, compiled, x_max=[1.0, 1.0]))
    # Infinite limits mean "no limit" and are accepted.
    cstr.simulator(cstr.K_ROBUST, compiled, u_min=[-np.inf, -np.inf], x_max=[np.inf] * 3)


def test_simulator_constants_and_settling(compiled):
    _raises(["nope", "A2_nominal"], lambda: cstr.simulator(cstr.K_ROBUST, compiled, constants={"nope": 1.0}))
    _raises("constants", lambda: cstr.simulator(cstr.K_ROBUST, compiled, constants={"R": float("nan")}))
    _raises("settle_rel", lambda: cstr.simulator(cstr.K_ROBUST, compiled, settle_rel=-0.1))
    _raises("settle_abs", lambda: cstr.simulator(cstr.K_ROBUST, compiled, settle_abs=[1.0, 2.0, 3.0]))
    _raises("settle_abs", lambda: cstr.simulator(cstr.K_ROBUST, compiled, settle_abs=-1.0))


def test_tape_with_wrong_slots_or_outputs(compiled, ss):
    x, y = sp.symbols("x y")
    few_slots = dataclasses.replace(compiled, tape=compile_tape([x] * 19, [x, y]))
    _raises(["slots", "n + p + n_const"], lambda: cstr.simulator(cstr.K_ROBUST, few_slots))
    slots = [sp.Symbol(s) for s in compiled.tape.slots]
    few_outputs = dataclasses.replace(compiled, tape=compile_tape(slots[:18], slots))
    _raises(["18 outputs", "f, g, h, alpha, beta, z"], lambda: cstr.simulator(cstr.K_ROBUST, few_outputs))


def test_engine_constructor(compiled, ss):
    prog = compiled.tape.program
    kw = dict(
        n=3,
        m=2,
        p=1,
        r=2,
        constants=np.array(compiled.constant_values),
        k=np.ascontiguousarray(cstr.K_ROBUST),
        z_ref=ss.y,
        y_ref=ss.y,
        u_ref=ss.u,
    )
    eng = _core.ClosedLoopEngine(prog, **kw)
    assert eng.dim == 3 + 2 + 2 + 1
    _raises(["slots", "19"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "constants": np.ones(15)}))
    _raises(["slots", "21"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "n": 4}))
    _raises(["outputs", "20"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "r": 3, "k": np.ones((2, 3)), "z_ref": np.ones(3)}))
    _raises(["K", "(2, 2)"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "k": np.ones((2, 3))}))
    _raises("K", lambda: _core.ClosedLoopEngine(prog, **{**kw, "k": np.array([[np.nan, 0.0], [0.0, 1.0]])}))
    _raises("z_ref", lambda: _core.ClosedLoopEngine(prog, **{**kw, "z_ref": np.ones(3)}))
    _raises("u_min", lambda: _core.ClosedLoopEngine(prog, **{**kw, "u_min": np.ones(3)}))
    _raises("x_min", lambda: _core.ClosedLoopEngine(prog, **{**kw, "x_min": np.array([np.nan, 0.0, 0.0])}))
    _raises("constants", lambda: _core.ClosedLoopEngine(prog, **{**kw, "constants": np.full(16, np.inf)}))


# --- simulate -------------------------------------------------------------------------------


def test_simulate_x0(sim):
    _raises(["x0", "(3,)", "(2,)"], lambda: sim.simulate([1.0, 2.0], [0.0, 1.0]))
    _raises("x0", lambda: sim.simulate([1.0, np.nan, 300.0], [0.0, 1.0]))
    _raises("x0", lambda: sim.simulate(["a", "b", "c"], [0.0, 1.0]))


def test_simulate_times(sim):
    x0 = cstr.X0_FIG3
    # Simulator.simulate names its own argument, t; the engine names t_eval.
    _raises(["t must be sorted", "t[1] = 2.0 > t[2] = 1.0"], lambda: sim.simulate(x0, [0.0, 2.0, 1.0]))
    _raises(["t must start at or after 0", "-1.0"], lambda: sim.simulate(x0, [-1.0, 2.0]))
    _raises(["t has non-finite entries", "[1]"], lambda: sim.simulate(x0, [0.0, np.nan, 3.0]))
    _raises(["t[-1]", "final time", "> 0"], lambda: sim.simulate(x0, [0.0]))
    _raises(["t_eval", "sorted"], lambda: sim.engine.simulate(x0, np.array([1.2e6]), np.array([0.0, 2.0, 1.0])))
    _raises(["t_eval", "[t0, t_final]"], lambda: sim.engine.simulate(x0, np.array([1.2e6]), np.array([-1.0, 2.0])))
    _raises("t_eval", lambda: sim.engine.simulate(x0, np.array([1.2e6]), np.array([0.0, np.nan, 3.0])))
    _raises("t_eval", lambda: sim.engine.simulate(x0, np.array([1.2e6]), np.array([0.0, 1.0]), t_final=0.5))


def test_simulate_empty_times(sim):
    _raises(["t must hold at least one time"], lambda: sim.simulate(cstr.X0_FIG3, []))
    _raises(["t_eval", "at least one time"], lambda: sim.engine.simulate(cstr.X0_FIG3, np.array([1.2e6]), np.array([])))


def test_simulate_tolerances_and_method(sim):
    x0, t = cstr.X0_FIG3, [0.0, 1.0]
    _raises(["rtol", "> 0"], lambda: sim.simulate(x0, t, rtol=0.0))
    _raises(["rtol", "> 0"], lambda: sim.simulate(x0, t, rtol=-1e-6))
    _raises(["atol", "> 0"], lambda: sim.simulate(x0, t, atol=0.0))
    _raises(["atol", "> 0"], lambda: sim.simulate(x0, t, atol=-1.0))
    _raises("rtol", lambda: sim.simulate(x0, t, rtol=np.nan))
    _raises(["rtol", "1 or 3"], lambda: sim.simulate(x0, t, rtol=[1e-6, 1e-6]))
    _raises(["method", "rk45", "dopri5", "rk4"], lambda: sim.simulate(x0, t, method="rk45"))
    _raises(["rk4", "dt"], lambda: sim.simulate(x0, t, method="rk4"))
    _raises("dt", lambda: sim.simulate(x0, t, method="rk4", dt=-0.1))
    _raises("first_step", lambda: sim.simulate(x0, t, first_step=0.0))
    _raises("max_steps", lambda: sim.simulate(x0, t, max_steps=0))
    _raises("max_step", lambda: sim.engine.simulate(x0, np.array([1.2e6]), np.array(t), max_step=0.0))
    _raises("min_step", lambda: sim.engine.simulate(x0, np.array([1.2e6]), np.array(t), min_step=-1.0))


def test_simulate_theta(sim):
    x0, t = cstr.X0_FIG3, [0.0, 1.0]
    _raises(["A3", "A2"], lambda: sim.simulate(x0, t, theta={"A3": 1.0}))
    _raises(["theta", "(1,)"], lambda: sim.simulate(x0, t, theta=[1.0, 2.0]))
    _raises("theta", lambda: sim.simulate(x0, t, theta=[np.nan]))
    # A mapping by name, or a sympy symbol, works.
    a = sim.simulate(x0, t, theta={"A2": 1.5e6})
    b = sim.simulate(x0, t, theta={sp.Symbol("A2"): 1.5e6})
    c = sim.simulate(x0, t, theta=[1.5e6])
    np.testing.assert_array_equal(a.x, c.x)
    np.testing.assert_array_equal(b.x, c.x)


# --- sweep ----------------------------------------------------------------------------------


def test_sweep_arguments(sim):
    th = np.full((4, 1), 1.2e6)
    x0 = cstr.X0_FIG3
    _raises(["theta", "(N, 1)", "(4, 2)"], lambda: sim.sweep(np.ones((4, 2)), x0, 10.0))
    _raises(["theta", "(4, 1, 1)"], lambda: sim.sweep(np.ones((4, 1, 1)), x0, 10.0))
    _raises(["x0", "(3,)", "(4, 3)"], lambda: sim.sweep(th, np.ones((3, 3)), 10.0))
    _raises(["x0", "(3,)"], lambda: sim.sweep(th, np.ones(2), 10.0))
    _raises("theta", lambda: sim.sweep(np.array([[1.2e6], [np.nan]]), x0, 10.0))
    _raises("x0", lambda: sim.sweep(th, [np.nan, 1.0, 300.0], 10.0))
    _raises("t_final", lambda: sim.sweep(th, x0, 0.0))
    _raises("t_final", lambda: sim.sweep(th, x0, -1.0))
    _raises("t_final", lambda: sim.sweep(th, x0, np.nan))
    _raises("threads", lambda: sim.sweep(th, x0, 10.0, threads=0))
    _raises("threads", lambda: sim.sweep(th, x0, 10.0, threads=-2))
    _raises("threads", lambda: sim.sweep(th, x0, 10.0, threads=1.5))
    _raises("threads", lambda: sim.sweep(th, x0, 10.0, threads="2"))
    _raises("euler", lambda: sim.sweep(th, x0, 10.0, method="euler"))
    _raises("rtol", lambda: sim.sweep(th, x0, 10.0, rtol=0.0))
    _raises("max_steps", lambda: sim.sweep(th, x0, 10.0, max_steps=0))


def test_sweep_in_thread_reports_errors(sim):
    thread, box, _ = sim.sweep_in_thread(np.ones((4, 2)), cstr.X0_FIG3, 10.0)
    thread.join(timeout=30)
    assert isinstance(box.get("error"), InvalidInput)
    assert "theta" in str(box["error"])


# --- direct _core calls: dtype, layout, dimensions ------------------------------------------


def test_program_evaluate_arrays(compiled):
    prog = compiled.tape.program
    ok = np.ones((2, prog.n_slots))
    assert prog.evaluate(ok).shape == (2, prog.n_outputs)
    _raises(["inputs", "float64", "int64"], lambda: prog.evaluate(ok.astype(np.int64)))
    _raises(["inputs", "float64", "float32"], lambda: prog.evaluate(ok.astype(np.float32)))
    _raises(["inputs", "C-contiguous"], lambda: prog.evaluate(np.ones((4, prog.n_slots))[::2]))
    _raises(["inputs", "C-contiguous"], lambda: prog.evaluate(np.asfortranarray(np.ones((4, prog.n_slots)))))
    _raises(["inputs", "2-dimensional", "[2, 20, 1]"], lambda: prog.evaluate(np.ones((2, prog.n_slots, 1))))
    _raises(["inputs", "float64", "list"], lambda: prog.evaluate(ok.tolist()))
    _raises(["inputs", "(N, 20)", "(2, 19)"], lambda: prog.evaluate(np.ones((2, prog.n_slots - 1))))


def test_engine_sweep_arrays(sim):
    eng = sim.engine
    x0 = np.ascontiguousarray(cstr.X0_FIG3)
    _raises(["theta", "float64", "int64"], lambda: eng.sweep(np.ones((2, 1), dtype=np.int64), x0, 10.0))
    _raises(["theta", "float64", "float32"], lambda: eng.sweep(np.ones((2, 1), dtype=np.float32), x0, 10.0))
    _raises(["theta", "C-contiguous"], lambda: eng.sweep(np.ones((4, 1))[::2], x0, 10.0))
    _raises(["x0", "C-contiguous"], lambda: eng.sweep(np.ones((2, 1)), np.ones(6)[::2], 10.0))
    _raises(["theta", "2-dimensional"], lambda: eng.sweep(np.ones((2, 1, 1)), x0, 10.0))
    _raises(["x0", "float64"], lambda: eng.sweep(np.ones((2, 1)), x0.astype(np.float32), 10.0))
    _raises("threads", lambda: eng.sweep(np.ones((2, 1)), x0, 10.0, threads=0))


def test_engine_simulate_arrays(sim):
    eng = sim.engine
    th, t = np.array([1.2e6]), np.array([0.0, 1.0])
    x0 = np.ascontiguousarray(cstr.X0_FIG3)
    _raises(["x0", "float64", "int64"], lambda: eng.simulate(np.array([1, 1, 300]), th, t))
    _raises(["t_eval", "float32"], lambda: eng.simulate(x0, th, t.astype(np.float32)))
    _raises(["x0", "1-dimensional"], lambda: eng.simulate(x0[None], th, t))
    _raises(["theta", "C-contiguous"], lambda: eng.simulate(x0, np.ones(4)[::2], t))
    _raises(["x0", "3"], lambda: eng.simulate(np.ones(2), th, t))


def test_engine_constructor_arrays(compiled, ss):
    prog = compiled.tape.program
    kw = dict(
        n=3,
        m=2,
        p=1,
        r=2,
        constants=np.array(compiled.constant_values),
        k=np.ascontiguousarray(cstr.K_ROBUST),
        z_ref=ss.y,
        y_ref=ss.y,
        u_ref=ss.u,
    )
    _raises(["K", "float64", "int64"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "k": np.eye(2, dtype=np.int64)}))
    _raises(["K", "float32"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "k": np.eye(2, dtype=np.float32)}))
    _raises(["K", "C-contiguous"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "k": np.ones((2, 4))[:, ::2]}))
    _raises(["K", "2-dimensional"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "k": np.ones((2, 2, 1))}))
    _raises(["constants", "float64"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "constants": np.ones(16, dtype=np.int32)}))
    _raises(["z_ref", "1-dimensional"], lambda: _core.ClosedLoopEngine(prog, **{**kw, "z_ref": np.ones((1, 2))}))


def test_tableau_and_compile_errors():
    _raises("midpoint", lambda: _core.tableau("midpoint"))
    x = sp.Symbol("x")
    _raises("asin", lambda: compile_tape([sp.asin(x)], [x]), UnsupportedExpression)
    _raises("q", lambda: compile_tape([x + sp.Symbol("q")], [x]))
    _raises("Symbols", lambda: compile_tape([x], ["x"]))  # type: ignore[list-item]


# --- compile_closed_loop ----------------------------------------------------------------------

_x, _y, _th, _c = sp.symbols("x y theta c")
_LOOP = dict(
    states=[_x],
    parameters=[_th],
    constants={_c: 1.0},
    f=[_th * _x],
    g=[[1]],
    h=[_x],
    alpha=[_c * _x],
    beta=[[1]],
    z=[_x],
)


@pytest.mark.parametrize(
    "change,words",
    [
        ({"alpha": [_th * _x]}, ["alpha", "theta"]),
        ({"beta": [[_th]]}, ["beta", "theta"]),
        ({"z": [_th * _x]}, ["z", "theta"]),
        ({"h": [_th * _x]}, ["h", "theta"]),
        ({"f": [_x, _x]}, ["f", "1×1", "2×1"]),
        ({"g": [[1, 1]]}, ["g", "1×2"]),
        ({"h": []}, ["h", "m ≥ 1"]),
        ({"beta": [[1, 0], [0, 1]]}, ["beta", "2×2"]),
        ({"alpha": [_x, _x]}, ["alpha", "2×1"]),
        ({"z": []}, ["z", "r ≥ 1"]),
        ({"states": []}, ["state"]),
        ({"constants": {_c: float("nan")}}, ["constant c", "nan"]),
        ({"f": [_y * _x]}, ["y"]),
    ],
)
def test_compile_closed_loop_validates(change, words):
    from robustiol import compile_closed_loop

    _raises(words, lambda: compile_closed_loop(**{**_LOOP, **change}))


def test_compile_closed_loop_unsupported_function():
    from robustiol import compile_closed_loop

    _raises("asin", lambda: compile_closed_loop(**{**_LOOP, "f": [sp.asin(_x)]}), UnsupportedExpression)


def test_unaligned_arrays_are_refused_not_misread():
    """A contiguous but unaligned float64 view (as Dask/pickle buffers can deliver) must raise,
    never be read as an empty or shifted array."""
    from robustiol import _core
    from robustiol.compile import compile_tape
    import sympy as sp

    x = sp.Symbol("x")
    prog = compile_tape([2 * x], [x]).program
    raw = np.zeros(8 * 4 + 1, dtype=np.uint8)
    unaligned = np.frombuffer(raw[1:].data, dtype=np.float64).reshape(4, 1)
    assert unaligned.flags["C_CONTIGUOUS"] and not unaligned.flags["ALIGNED"]
    _raises(["inputs", "aligned"], lambda: prog.evaluate(unaligned))
    aligned = np.require(unaligned, dtype=float, requirements="CA")
    np.testing.assert_array_equal(prog.evaluate(aligned), 2 * aligned)
    assert isinstance(_core.Program(prog.to_bytes()), _core.Program)
