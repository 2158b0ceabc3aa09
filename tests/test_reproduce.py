"""``robustiol reproduce``: the paper's CSTR from model to report, checked against values computed
here independently (closed-form operating point, eq. 67's row 1 by hand, eq. 69's printed
digits, the rest point Lemma 2's constant term predicts), and its figures read back."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cvxpy")
pytest.importorskip("matplotlib")

from robustiol import __version__
from robustiol.cli import main

# Table 1 (kJ, kmol, m³, K, min), written out again so the checks do not read the package's copy.
E1, E2, E3 = 5.0e4, 6.5e4, 5.7e4
A1, A2o, A3 = 2.0e6, 1.2e6, 1.2e6
R = 8.314
RHO_CP = 1000.0 * 4.2
V, T0, CA0, FV = 0.01, 295.0, 1.0, 0.1
DH = (-4.5e5, -5.0e5, -6.0e5)
PNG = b"\x89PNG\r\n\x1a\n"
SAMPLES = 2000


def _closed_form() -> tuple[np.ndarray, float]:
    T = E2 / (R * math.log(A2o / 0.0013))  # k2(T_S) = 0.0013 (eq. 67)
    k1, k2, k3 = (A * math.exp(-E / (R * T)) for A, E in ((A1, E1), (A2o, E2), (A3, E3)))
    CA = (-(k1 + FV) + math.sqrt((k1 + FV) ** 2 + 4 * k3 * FV * CA0)) / (2 * k3)
    CB = k1 * CA / (k2 + FV)
    heat = DH[0] * k1 * CA + DH[1] * k2 * CB + DH[2] * k3 * CA**2  # eq. 62 as printed
    Q = -V * (heat + (T0 - T) * FV)
    return np.array([CA, CB, T]), Q


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out), "--samples", str(SAMPLES), "--threads", "2"]) == 0
    return out, json.loads((out / "results.json").read_text(encoding="utf-8"))


def test_python_m_robustiol_reproduce(tmp_path):
    """The README's main-job command, in a subprocess: a progress line per stage, in order."""
    proc = subprocess.run([sys.executable, "-m", "robustiol", "reproduce", "--out", str(tmp_path), "--samples", "64",
                           "--no-figures"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    stages = [ln.split()[1] for ln in proc.stdout.splitlines() if ln.startswith("[")]
    assert stages == ["model", "io_linearize", "steady_state", "characterize", "synthesize", "verification",
                      "simulations", "montecarlo", "figures", "report"]
    assert (tmp_path / "report.md").is_file() and json.loads((tmp_path / "results.json").read_text())["figures"] == []


def test_readme_main_job_is_reproduce():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)\n```", section, flags=re.S)
    assert blocks == ["python -m pip install . && python -m robustiol reproduce",
                      "python -m pip install '.[test]' && cargo test -p robustiol-core && python -m pytest"]


def test_metadata(run):
    _, r = run
    assert r["version"] == __version__
    assert r["settings"]["samples"] == SAMPLES and r["settings"]["threads"] == 2
    assert set(r["stage_seconds"]) >= {"model", "characterize", "synthesize", "montecarlo", "figures"}
    assert r["total_seconds"] > 0


def test_operating_point_is_the_closed_form(run):
    _, r = run
    x, Q = _closed_form()
    np.testing.assert_allclose(r["operating_point"]["x"], x, rtol=1e-9)
    np.testing.assert_allclose(r["operating_point"]["u"], [FV, Q], rtol=1e-8)
    assert np.all(np.abs(x - [0.2789, 0.6992, 378.73]) < [1e-4, 1e-4, 1e-2])  # docs/paper-notes.md
    assert abs(Q - 331.0) < 0.1
    assert r["model"]["relative_degrees"] == [1, 1]


def test_eq67_derived(run):
    _, r = run
    x, _ = _closed_form()
    CB, T = x[1], x[2]
    k2 = A2o * math.exp(-E2 / (R * T))
    # ż₁'s perturbation θ k2(T) C_B linearized about (C_BS, T_S)
    row1 = np.array([k2, k2 * CB * E2 / (R * T**2)])
    A1d = np.array(r["characterization"]["A1_derived"])
    np.testing.assert_allclose(A1d[0], row1, rtol=1e-6)
    np.testing.assert_allclose(A1d[0], [0.0013, 4.95e-5], rtol=2e-3)
    np.testing.assert_allclose(A1d[1], -DH[1] / RHO_CP * row1, rtol=1e-6)  # row 2 = −ΔH₂/(ρC_p) row 1
    ratio = np.array(r["characterization"]["ratio_derived_over_printed"])
    assert 9.4 < ratio[1, 0] < 10.1 and 9.4 < ratio[1, 1] < 10.1
    assert np.array(r["characterization"]["W_d_bound"]).shape == (2,)


def test_eq69_to_the_printed_digits(run):
    _, r = run
    for key in ("eq67_printed_region", "eq67_printed_weights"):
        d = r["synthesis"][key]
        K = np.array(d["K"])
        assert np.all(np.round(np.diag(K), 1) == -11.0), K
        assert np.all(np.round(K[[0, 1], [1, 0]], 3) == -0.001), K
        assert d["matches_printed_digits"] and d["passed"]
        assert d["hinf_verified"] <= d["gamma_bound"] * (1 + 1e-6)
        assert d["h2_verified"] <= d["nu_bound"] * (1 + 1e-6)
    assert not r["synthesis"]["eq67_printed_unit_weights"]["matches_printed_digits"]
    Kd = np.array(r["synthesis"]["derived"]["K"])
    np.testing.assert_allclose(np.diag(Kd), -11.0, atol=0.05)
    assert r["verification"]["derived"]["passed"] and r["verification"]["derived"]["max_pole_real"] < -11.0


def test_offsets(run):
    """Zero offset at the nominal A2 (up to integration tolerance); under mismatch the offset
    is the rest point of ż = (θA₁ + K) z + θ d₀, computed here from the hand-derived A₁, d₀."""
    _, r = run
    x, _ = _closed_form()
    CB, T = x[1], x[2]
    k2 = A2o * math.exp(-E2 / (R * T))
    row1 = np.array([k2, k2 * CB * E2 / (R * T**2)])
    A1h = np.vstack([row1, -DH[1] / RHO_CP * row1])
    d0 = np.array([k2 * CB, -DH[1] / RHO_CP * k2 * CB])  # θ k2(T_S) C_BS in each row
    gains = {"conventional": -1.5 * np.eye(2), "robust": np.array([[-11.0, -0.001], [-0.001, -11.0]])}
    sims = [s for s in r["simulations"] if s["design"] in gains]
    assert len(sims) == 12  # 2 designs × 3 A2 × 2 initial states
    for s in sims:
        off = np.array(s["final_offset"])
        assert s["status"] == "ok"
        if s["A2"] == A2o:
            assert abs(off[0]) < 1e-5 and abs(off[1]) < 1e-3, s
            continue
        th = (A2o - s["A2"]) / A2o
        pred = -np.linalg.solve(th * A1h + gains[s["design"]], th * d0)
        np.testing.assert_allclose(off, pred, rtol=0.02)
        assert abs(off[1]) > 5e-3  # a real offset, not tolerance
    c85 = next(s for s in sims if s["design"] == "conventional" and s["A2"] == 1.8e5 and s["x0"] == "fig3")
    r85 = next(s for s in sims if s["design"] == "robust" and s["A2"] == 1.8e5 and s["x0"] == "fig3")
    assert 6 < c85["final_offset"][1] / r85["final_offset"][1] < 8  # ≈ 11 / 1.5


def test_montecarlo(run):
    _, r = run
    for name in ("conventional", "robust"):
        m = r["montecarlo"][name]
        assert m["samples"] == SAMPLES and m["fraction_ok"] == 1.0 and m["fraction_passed"] == 1.0
        q = m["ise_T_quantiles"]
        assert q == sorted(q)
        assert 1.8e5 <= m["worst_case"]["A2"][0] <= 2.2e6
        assert m["robustness_margin"]["s"] >= 1.0
        assert m["x0_study"]["samples"] == SAMPLES // 4
    # the robust gain is faster: ISE of T several times smaller over the whole box
    assert r["montecarlo"]["robust"]["ise_T_quantiles"][-1] < r["montecarlo"]["conventional"]["ise_T_quantiles"][0] / 5


def test_figures_and_report(run):
    import matplotlib.image as mpimg

    out, r = run
    names = set(r["figures"])
    assert names == {"fig2_conventional.png", "fig3_robust.png", "fig4_robust.png", "envelope_conventional.png",
                     "envelope_robust.png", "robustness_map_A2.png", "robustness_map_x0.png"}
    for name in names:
        data = (out / name).read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, name
        img = mpimg.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert float(img[..., :3].std()) > 0.01  # not a blank canvas
    text = (out / "report.md").read_text(encoding="utf-8")
    for needle in ("Eq. (67)", "Eq. (69)", "ten times", "Monte Carlo", "Time per stage", "0.0013"):
        assert needle in text


def test_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "--samples", "0"])
    with pytest.raises(SystemExit):
        main(["reproduce", "--threads", "0"])
