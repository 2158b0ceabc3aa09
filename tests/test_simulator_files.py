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
