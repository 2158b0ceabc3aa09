"""Simulators saved to and loaded from JSON files (``Simulator.save`` / ``Simulator.load``):
the same results bit for bit, corrupted or edited files refused with an error."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest

from robustiol import ClosedLoop, Simulator
from robustiol.errors import InvalidInput, InvalidProgram
from robustiol.examples import cstr


@pytest.fixture(scope="module")
def loop():
    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    return ClosedLoop(M.io_linearize(op), op, cstr.K_ROBUST, integral=np.diag([-0.2, -0.1]),
                      u_limits={"F_V": (0.0, np.inf), "Q": (-np.inf, 0.0)})


def test_round_trip_gives_the_same_sweep_bitwise(loop, tmp_path):
    sim = loop.simulator
    loop.save(tmp_path / "sim.json")
    back = Simulator.load(tmp_path / "sim.json")
    theta = np.random.default_rng(0).uniform(*cstr.A2_RANGE, size=(64, 1))
    a = sim.sweep(theta, cstr.X0_FIG3, 10.0)
    b = back.sweep(theta, cstr.X0_FIG3, 10.0)
    assert a.metrics.keys() == b.metrics.keys()
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    np.testing.assert_array_equal(a.status, b.status)
    for k in ("u_min", "u_max"):
        np.testing.assert_array_equal(back._limits[k], sim._limits[k])  # ±inf kept
    np.testing.assert_array_equal(back.Ki, sim.Ki)
    assert back.K_aw is not None and np.array_equal(back.K_aw, sim.K_aw)
    doc = json.loads((tmp_path / "sim.json").read_text())
    assert doc["format"] == "robustiol.simulator" and doc["settings"]["u_max"][0] == "inf"


def _edited(loop, tmp_path, edit):
    path = tmp_path / "sim.json"
    loop.save(path)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    return path


def test_a_corrupted_tape_is_refused_by_the_engine(loop, tmp_path):
    def flip(doc):
        code = bytearray(base64.b64decode(doc["compiled"]["tape"]))
        code[-3] ^= 0xFF  # an output register index far out of range
        doc["compiled"]["tape"] = base64.b64encode(bytes(code)).decode()

    with pytest.raises(InvalidProgram):
        Simulator.load(_edited(loop, tmp_path, flip))


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(format="x"), "not a robustiol simulator file"),
    (lambda d: d.update(version=9), "version 9"),
    (lambda d: d["settings"].pop("K"), "exactly the keys"),
    (lambda d: d["settings"].update(K=[[1.0, 2.0]]), "K"),
    (lambda d: d["settings"].update(z_ref=["a", "b"]), "not a number"),
    (lambda d: d["compiled"].update(n=7), "do not fit"),
    (lambda d: d["compiled"].update(tape="***"), "not base64"),
    (lambda d: d["compiled"].update(states="C_A"), "list of strings"),
])
def test_edited_files_are_refused_naming_the_entry(loop, tmp_path, edit, match):
    with pytest.raises(InvalidInput, match=match):
        Simulator.load(_edited(loop, tmp_path, edit))


def test_not_json(tmp_path):
    (tmp_path / "x.json").write_text("{")
    with pytest.raises(InvalidInput, match="cannot read a simulator"):
        Simulator.load(tmp_path / "x.json")


@pytest.fixture(scope="module")
def signal_loop():
    """A CSTR loop with every kind of signal: a sympy reference (the expressions' program), a
    set-point step (a piecewise polynomial), an input disturbance scaled by a scenario value, a
    parameter drift, and the sample time as a scenario value."""
    import sympy as sp

    from robustiol.parameters import Uncertain
    from robustiol.signals import expression, ramp, step

    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    t = sp.Symbol("t")
    return ClosedLoop(
        M.io_linearize(op), op, cstr.K_ROBUST,
        reference={"C_B": expression(float(op.y[0]) + 0.01 * sp.sin(t / 2), t), "T": 378.73 + step(2.0, 2.0)},
        disturbances={"Q": step(1.0, 1.0, scale="dQ"), "A2": ramp(0.0, 1.0, scale="rho")},
        scenario={"dQ": (0.0, -400.0, 400.0), "rho": Uncertain(0.0, 0.0, 2e5), "Ts": (0.02, 0.01, 0.05)},
        sample_time="Ts", u_limits={"Q": (-3000.0, 3000.0)},
    )


def test_a_loop_with_signals_round_trips_bitwise(signal_loop, tmp_path):
    sim = signal_loop.simulator
    signal_loop.save(tmp_path / "sig.json")
    back = Simulator.load(tmp_path / "sig.json")
    assert back.signals == sim.signals and back.signals.digest() == sim.signals.digest()
    assert back.parameters.names == ("A2", "dQ", "rho", "Ts")
    rng = np.random.default_rng(1)
    lo, hi = sim.parameters.low, sim.parameters.high
    theta = rng.uniform(lo, hi, size=(64, 4))
    a = sim.sweep(theta, cstr.X0_FIG3, 6.0)
    b = back.sweep(theta, cstr.X0_FIG3, 6.0)
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    np.testing.assert_array_equal(a.status, b.status)
    tt = np.linspace(0.0, 6.0, 61)
    ta, tb = sim.simulate(cstr.X0_FIG3, tt, theta[0]), back.simulate(cstr.X0_FIG3, tt, theta[0])
    np.testing.assert_array_equal(ta.y_ref, tb.y_ref)
    np.testing.assert_array_equal(ta.u, tb.u)
    doc = json.loads((tmp_path / "sig.json").read_text())
    assert doc["settings"]["sample_time"] == "Ts" and doc["signals"]["tape"] is not None
    assert {ch[0] for ch in doc["signals"]["channels"]} >= {"z_ref", "y_ref", "input", "slot"}


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d["signals"].pop("breaks"), "signals must have exactly the keys"),
        (lambda d: d["signals"]["channels"][0].__setitem__(0, "elsewhere"), "unknown channel kind"),  # the engine's
        (lambda d: d["signals"]["channels"][0].__setitem__(0, 3), r"channels\[0\] must be"),
        (lambda d: d["signals"]["channels"][0].__setitem__(2, 99), "signal"),  # the engine's check
        (lambda d: d["signals"]["pieces"][0].__setitem__(1, -1), "degree must be a non-negative integer"),
        (lambda d: d["signals"]["scenario"].__setitem__("dQ", [0.0, 1.0]), "must be \\[nominal, low, high\\]"),
        (lambda d: d["signals"].__setitem__("sample_time", "Tx"), "names no scenario value"),
        (lambda d: d["signals"]["tape"].__setitem__("code", "%%%"), "not base64"),
    ],
)
def test_edited_signals_are_refused_naming_the_entry(signal_loop, tmp_path, edit, match):
    with pytest.raises(InvalidInput, match=match):
        Simulator.load(_edited(signal_loop, tmp_path, edit))


def test_loops_on_measured_outputs_are_refused_for_now(tmp_path):
    from robustiol import EKF, Measurement

    M = cstr.model()
    op = M.steady_state(outputs={M.states[2]: 378.73}, inputs={"F_V": 0.1})
    meas = Measurement(M, ["T", "C_B"], noise={"T": 0.05, "C_B": 1e-3})
    cl = ClosedLoop(M.io_linearize(op), op, cstr.K_ROBUST, sample_time=0.05, measurement=meas, estimator=EKF())
    with pytest.raises(InvalidInput, match="measured outputs"):
        cl.save(tmp_path / "ekf.json")
