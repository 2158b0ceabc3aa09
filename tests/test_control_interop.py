"""Interoperability: polytopes from python-control ``StateSpace`` vertices and a design's closed
loop per vertex as ``StateSpace`` (checked against python-control's own functions), and designs
saved to and loaded from JSON files (verified again on load, malformed files refused)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import robustiol
import robustiol.polytope
from robustiol import UncertainLinearModel, synthesize
from robustiol import regions as R
from robustiol.errors import InvalidInput

control = pytest.importorskip("control")


def _plant(seed: int = 0, n: int = 3, m: int = 2, N: int = 4) -> UncertainLinearModel:
    rng = np.random.default_rng(seed)
    A0, B0 = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    return UncertainLinearModel.from_vertices(
        [A0 + 0.15 * rng.normal(size=(n, n)) for _ in range(N)],
        [B0 + 0.1 * rng.normal(size=(n, m)) for _ in range(N)],
        W_d=rng.normal(size=(n, 2)),
    )


@pytest.fixture(scope="module")
def design():
    return synthesize(_plant(), region=R.HalfPlane(0.5) & R.ConicSector.from_damping_ratio(0.5) & R.Disk(-3.0, 8.0))


def test_from_control_inverts_to_control():
    m = UncertainLinearModel.from_affine(
        np.array([[0.0, 1.0], [-2.0, -0.5]]), [np.array([[0.0, 0.0], [1.0, 0.0]])], np.array([[0.0], [1.0]]),
        theta_box=[[-0.5, 0.5]], W_d=np.array([[0.1], [0.3]]), parameter_names=["k"],
    )
    back = UncertainLinearModel.from_control(m.to_control(), n_inputs=m.m, theta_box=m.theta_box,
                                             parameter_names=m.parameter_names)
    np.testing.assert_array_equal(back.A_vertices, m.A_vertices)
    np.testing.assert_array_equal(back.B_vertices, m.B_vertices)
    np.testing.assert_array_equal(back.W_d, m.W_d)
    assert back.parameter_names == ("k",)
    np.testing.assert_array_equal(back.A([0.2]), m.A([0.2]))
    # All inputs controlled: W_d defaults to the identity, or is given.
    plain = UncertainLinearModel.from_control([control.ss(a, b, np.eye(2), 0) for a, b in m.vertices])
    np.testing.assert_array_equal(plain.W_d, np.eye(2))
    assert plain.m == 1 and plain.n_vertices == 2
    one = UncertainLinearModel.from_control(control.ss(m.A_vertices[0], m.B_vertices[0], np.eye(2), 0), W_d=[1.0, 2.0])
    np.testing.assert_array_equal(one.W_d, np.diag([1.0, 2.0]))


def test_from_control_rejects_what_it_cannot_use():
    A, B = np.array([[-1.0, 0.0], [0.0, -2.0]]), np.array([[1.0, 0.5], [0.0, 1.0]])
    sys = control.ss(A, B, np.eye(2), 0)
    with pytest.raises(InvalidInput, match="not a control.StateSpace"):
        UncertainLinearModel.from_control([control.tf([1], [1, 1])])
    with pytest.raises(InvalidInput, match="discrete-time"):
        UncertainLinearModel.from_control([control.ss(A, B, np.eye(2), 0, 0.1)])
    with pytest.raises(InvalidInput, match="n_inputs"):
        UncertainLinearModel.from_control([sys], n_inputs=3)
    with pytest.raises(InvalidInput, match="differ between vertices"):
        UncertainLinearModel.from_control([sys, control.ss(A, B * 2, np.eye(2), 0)], n_inputs=1)
    with pytest.raises(InvalidInput, match="give one of them"):
        UncertainLinearModel.from_control([sys], n_inputs=1, W_d=np.eye(2))
    with pytest.raises(InvalidInput, match="at least one"):
        UncertainLinearModel.from_control([])


def test_closed_loop_poles_match_python_control(design):
    systems = design.to_control("state")
    assert len(systems) == design.plant.n_vertices
    for sys, check in zip(systems, design.verification.vertices):
        got = np.sort_complex(control.poles(sys))
        np.testing.assert_allclose(got, np.sort_complex(check.poles), rtol=1e-10, atol=1e-12)
        assert np.all(got.real < -0.5)  # the half-plane of the region
        # A stable loop settles at its DC gain: python-control's step response and dcgain agree.
        r = control.step_response(sys, T=np.linspace(0.0, 40.0, 4001))
        np.testing.assert_allclose(r.outputs[:, :, -1], control.dcgain(sys), rtol=1e-6, atol=1e-9)


def test_certified_norms_bound_python_controls(design):
    """γ bounds the peak of σ_max over python-control's frequency response at every vertex, and
    ν the H2 norm from python-control's Lyapunov solver; the verification's true worst norms are
    what python-control finds."""
    omega = np.logspace(-3, 3, 4000)
    peaks = []
    for sys in design.to_control("hinf"):
        resp = control.frequency_response(sys, omega, squeeze=False)
        H = np.asarray(resp.complex)  # (outputs, inputs, frequencies)
        peaks.append(max(np.linalg.norm(H[:, :, i], 2) for i in range(omega.size)))
    assert max(peaks) <= design.gamma
    assert max(peaks) <= design.verification.hinf_worst * (1 + 1e-9)
    assert max(peaks) >= design.verification.hinf_worst * (1 - 1e-3)
    h2 = []
    for sys in design.to_control("h2"):
        P = control.lyap(sys.A, sys.B @ sys.B.T)
        h2.append(np.sqrt(np.trace(sys.C @ P @ sys.C.T)))
    assert max(h2) <= design.nu
    np.testing.assert_allclose(max(h2), design.verification.h2_worst, rtol=1e-8)


def test_to_control_channel_is_validated(design):
    with pytest.raises(InvalidInput, match="channel"):
        design.to_control("z")


# --------------------------------------------------------------------- design files (JSON)
def test_design_round_trips_through_json_and_is_verified_again(design, tmp_path):
    path = tmp_path / "design.json"
    design.save(path)
    back = robustiol.Design.load(path)
    np.testing.assert_array_equal(back.K, design.K)
    np.testing.assert_array_equal(back.X, design.X)
    np.testing.assert_array_equal(back.plant.A_vertices, design.plant.A_vertices)
    np.testing.assert_array_equal(back.plant.W_d, design.plant.W_d)
    assert repr(back.region) == repr(design.region)
    assert back.objective == design.objective and back.solver == design.solver
    # Certified again from the file's K and X: the same bounds, the same verdict.
    assert back.verification.passed
    assert back.gamma == design.gamma and back.nu == design.nu
    for a, b in zip(back.channels, design.channels):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])


def test_an_edited_design_file_is_not_trusted(design, tmp_path):
    path = tmp_path / "design.json"
    design.save(path)
    doc = json.loads(path.read_text())
    doc["K"] = (0.2 * np.asarray(doc["K"])).tolist()   # a weaker gain: its poles leave the region
    doc["certified"]["gamma"] = 1e-3                    # a claim the file cannot make
    path.write_text(json.dumps(doc))
    back = robustiol.Design.load(path)
    assert not back.verification.passed
    assert back.gamma != 1e-3


def test_integral_designs_round_trip(tmp_path):
    plant = robustiol.polytope.with_integral_action(_plant(), C=np.eye(3)[:1])
    d = synthesize(plant, region=R.HalfPlane(0.1))
    d.save(tmp_path / "d.json")
    back = robustiol.Design.load(tmp_path / "d.json")
    assert isinstance(back.plant, robustiol.polytope.IntegralAugmented)
    np.testing.assert_array_equal(back.plant.C, d.plant.C)
    np.testing.assert_array_equal(back.K_i, d.K_i)
    assert back.verification.passed and back.gamma == d.gamma


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(format="something"), "not a robustiol design file"),
    (lambda d: d.update(version=2), "version 2"),
    (lambda d: d.pop("K"), "missing \\['K'\\]"),
    (lambda d: d.update(K=[[1.0, 2.0]]), "do not fit the plant"),
    (lambda d: d.update(solver_time="fast"), "solver_time must be a finite number"),
    (lambda d: d.update(objective="best"), "objective must be one of"),
    (lambda d: d.update(region=[{"kind": "Ellipse", "a": 1.0}]), "unknown kind 'Ellipse'"),
    (lambda d: d.update(region=[{"kind": "Disk", "center": -3.0}]), "exactly the keys"),
    (lambda d: d["plant"].update(A_vertices=3), "must be a list of matrices"),
    (lambda d: d["plant"].update(W_d=[[float("nan")]]), "non-finite"),
    (lambda d: d.update(channels=[]), "one per vertex"),
])
def test_malformed_design_files_are_refused_naming_the_entry(design, tmp_path, edit, match):
    path = tmp_path / "design.json"
    design.save(path)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(InvalidInput, match=match):
        robustiol.Design.load(path)


def test_not_a_json_file(tmp_path):
    (tmp_path / "x.json").write_bytes(b"\x00\xff not json")
    with pytest.raises(InvalidInput, match="cannot read a design"):
        robustiol.Design.load(tmp_path / "x.json")
