"""``robustiol reproduce``: the paper's CSTR from model to report, checked against values computed
here independently (closed-form operating point, eq. 67's row 1 by hand, eq. 69's printed
digits, the rest point Lemma 2's constant term predicts), and its figures read back."""

from __future__ import annotations

import json
import math
import os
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
    assert stages == ["model", "io_linearize", "steady_state", "characterize", "assumptions", "synthesize",
                      "verification", "simulations", "certificate", "montecarlo", "plant", "estimation", "figures",
                      "report"]
    assert (tmp_path / "report.md").is_file() and json.loads((tmp_path / "results.json").read_text())["figures"] == []


README = Path(__file__).resolve().parents[1] / "README.md"
#: How long the README may be, and its tutorial: what a newcomer reads before docs/.
README_LINES, TUTORIAL_LINES = 150, 25


def _readme_section(heading: str) -> str:
    text = README.read_text(encoding="utf-8")
    assert f"\n## {heading}" in text, f"README.md has no section '## {heading}'"
    return text.split(f"\n## {heading}", 1)[1].split("\n## ", 1)[0]


def _readme_tutorial() -> str:
    """The tutorial as the README shows it: the one ```python block of its "## Tutorial" section."""
    blocks = re.findall(r"^```python\n(.*?)^```", _readme_section("Tutorial"), flags=re.M | re.S)
    assert len(blocks) == 1, f"the README's tutorial should be one python block, found {len(blocks)}"
    return blocks[0]


def test_readme_main_job_is_reproduce():
    blocks = re.findall(r"```bash\n(.*?)\n```", _readme_section("The two commands"), flags=re.S)
    assert blocks == ["python -m pip install . && python -m robustiol reproduce",
                      "python -m pip install -c constraints.txt '.[test]' && cargo test -p robustiol-core && python -m pytest"]


def test_ci_runs_the_readmes_test_command():
    """`.ci/run` ends in the README's second command, character for character."""
    test_command = re.findall(r"```bash\n(.*?)\n```", _readme_section("The two commands"), flags=re.S)[1]
    ci = (README.parent / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()
    assert ci[-1] == test_command


def test_the_lock_satisfies_pyproject():
    """Every dependency pyproject.toml declares (runtime and `test`) is pinned in constraints.txt,
    at a version its specifier allows: the lock and the bounds cannot drift apart."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    root = README.parent
    project = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    pins = {}
    for line in (root / "constraints.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not name==version"
            pins[canonicalize_name(name)] = version.strip()
    for spec in project["dependencies"] + project["optional-dependencies"]["test"]:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not pinned in constraints.txt (run tools/lock.sh)"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"constraints.txt pins {req.name}=={pins[name]}, outside pyproject.toml's {req.specifier}"


def test_readme_is_short():
    """The README says what robustiol is, the two commands and a tutorial; the rest is in docs/."""
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_LINES, f"README.md has {len(lines)} lines (at most {README_LINES}): move detail to docs/"
    tutorial = _readme_tutorial().splitlines()
    assert len(tutorial) <= TUTORIAL_LINES, f"the README's tutorial has {len(tutorial)} lines (at most {TUTORIAL_LINES})"


def test_readme_tutorial_prints_what_it_shows_and_the_report_prints(run, tmp_path):
    """The README's tutorial, run exactly as written (200,000 samples) in a fresh interpreter,
    prints the lines it shows as ``# →`` comments; and the same tutorial, its study rerun in the
    same session at this module's SAMPLES, gives bitwise the numbers the report computed from
    those samples (the ``run`` fixture), so what the README shows is what ``robustiol
    reproduce`` reports: the derived design's K and verdict, the robust gain's study under the
    report's specification."""
    code = _readme_tutorial()
    shown = [ln.split("# → ", 1)[1] for ln in code.splitlines() if ln.startswith("# → ")]
    assert len(shown) == 2, shown
    study = code[code.index("res = montecarlo("):]
    assert study.count("200_000") == 1, "the tutorial's study should say its sample count once, as 200_000"
    (tmp_path / "tutorial.py").write_text(code, encoding="utf-8")
    (tmp_path / "again.py").write_text(study.replace("200_000", str(SAMPLES)), encoding="utf-8")
    driver = """
import json, sys
ns = {"__name__": "__main__"}
exec(compile(open("tutorial.py", encoding="utf-8").read(), "README.md tutorial", "exec"), ns)
print("---")
exec(compile(open("again.py", encoding="utf-8").read(), "README.md tutorial's study", "exec"), ns)
import numpy as np
from robustiol import reproduce
res, robust = ns["res"], ns["robust"]
print("---")
print(json.dumps({"fraction_passed": res.fraction_passed(), "ise_T_median": float(np.median(ns["ise_T"])),
                  "Q_max": float(ns["Q_max"].max()), "K_derived": ns["design"].K.tolist(),
                  "passed": bool(ns["design"].verification.passed), "spec": ns["spec"].describe(),
                  "report_spec": reproduce.SPEC.describe(), "K_loop": np.asarray(robust.K).tolist(),
                  "x_s": ns["op"].x.tolist()}))
"""
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", driver], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    as_written, again, facts = proc.stdout.split("---\n")
    assert as_written.splitlines() == shown  # the README shows what its code prints
    facts = json.loads(facts)
    _, r = run
    # The same design as the report's "derived A(θ)" row, at the report's operating point.
    np.testing.assert_array_equal(facts["x_s"], r["operating_point"]["x"])
    np.testing.assert_array_equal(facts["K_derived"], r["synthesis"]["derived"]["K"])
    assert facts["passed"] == r["verification"]["derived"]["passed"] is True
    # The report's study: the printed gain (69) under the report's specification.
    assert facts["spec"] == facts["report_spec"]
    np.testing.assert_array_equal(facts["K_loop"], r["synthesis"]["K_printed"])
    mc = r["montecarlo"]["robust"]
    assert mc["samples"] == SAMPLES
    assert facts["fraction_passed"] == mc["fraction_passed"]
    assert facts["ise_T_median"] == mc["ise_T_quantiles"][2]
    assert facts["Q_max"] == mc["max_abs_u_max"][1]
    assert again.splitlines() == [f"pass {mc['fraction_passed']:.4f}, median ISE(T) {mc['ise_T_quantiles'][2]:.4g}, "
                                  f"max |Q| {mc['max_abs_u_max'][1]:.4g}"]
    K = [[float(f"{k:.4g}") for k in row] for row in r["synthesis"]["derived"]["K"]]
    assert shown[0] == f"K = {K} verified: True"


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


def test_w_d_certified(run):
    """The certified W_d encloses every value found, by sampling or by the branch and bound."""
    _, r = run
    ch = r["characterization"]
    assert ch["W_d_bound_kind"] == "certified"
    # The sampled value is a plain floating-point evaluation of the rest, whose cancellation
    # (Δ − θA₁z) costs ~1e-14 relative: at the corner it lands ~6e-15 above the exact value (50
    # digits), which the certified bound encloses. Hence the slack on the estimate, not the bound.
    for b, f, smp in zip(ch["W_d_bound"], ch["W_d_found"], ch["W_d_sampled"]):
        assert f <= b and smp <= b * (1 + 1e-12) and b <= f * (1 + 1e-3)


def test_zero_dynamics_over_theta(run):
    """With C_B, T held at the set-point, C_B's equation fixes F/V = (k1 C_A − k2 C_BS)/C_BS, and
    C_A' = F/V (C_A0 − C_A) − k1 C_A − k3 C_A² is a quadratic q(C_A): its two roots are the
    operating and the second equilibrium, q' at the roots their zeros (opposite in sign)."""
    _, r = run
    x, _ = _closed_form()
    CB, T = x[1], x[2]
    k1, k3 = A1 * math.exp(-E1 / (R * T)), A3 * math.exp(-E3 / (R * T))
    a_r = r["assumptions"]
    assert a_r["verdict"] == "stable" and a_r["certified"] and a_r["beta_nonsingular"]
    assert not a_r["wide_certified"] and a_r["second_equilibria"]

    def quad(a2):
        k2 = a2 * math.exp(-E2 / (R * T))
        return np.array([-(k1 / CB + k3), k1 * CA0 / CB + k2 - k1, -k2])

    for e in a_r["second_equilibria"]:
        c = quad(e["A2"])
        small = min(np.roots(c).real)
        assert abs(e["C_A"] - small) < 1e-6 * max(small, 1e-3), e
        assert abs(e["zero"] - np.polyval(np.polyder(c), small)) < 1e-6, e
        assert e["stable"] is False
    for e in a_r["operating_zeros"]:
        c = quad(e["A2"])
        big = max(np.roots(c).real)
        assert abs(e["zero"] - np.polyval(np.polyder(c), big)) < 1e-6, e
    # the certified contraction bound lies above the true max of q' over the region × Θ (at the
    # low C_A face and the largest A2), and close to it
    lo = a_r["region"][0][0]
    true_max = max(np.polyval(np.polyder(quad(a2)), lo) for a2 in (1.8e5, 2.2e6))
    # (this oracle evaluates at the closed-form operating point, which the package's Newton
    # solution matches to 1e-9 relative: the comparison allows that much, no more)
    assert true_max - 1e-9 * abs(true_max) <= a_r["contraction_bound"] < 0.0
    assert a_r["contraction_bound"] - true_max < 0.1 * abs(true_max)
    # det β(x) = −C_B/(ρ C_p V) over C_B ∈ C_BS ± 0.1, enclosed
    lo_d, hi_d = a_r["beta_true_det"]
    true_lo, true_hi = -(CB + 0.1) / (RHO_CP * V), -(CB - 0.1) / (RHO_CP * V)
    assert lo_d <= true_lo + 1e-9 * abs(true_lo) and true_hi - 1e-9 * abs(true_hi) <= hi_d < 0.0
    assert hi_d - lo_d < 1.01 * (true_hi - true_lo)  # β is affine in C_B: the enclosure is tight


def test_certificate(run):
    """The claim's numbers hang together (ρ = δ/α; the offsets are the ellipsoid z̄ᵀX⁻¹z̄ ≤ ρ²'s
    half-widths √(ρ² X_ii), the starts those of c), the Monte Carlo check of the covered set
    passes, and the figures' starts lie outside the region by what the region says."""
    _, r = run
    ce = r["certificate"]
    assert ce["exists"] and ce["certified"] and not ce["reasons"]
    assert ce["alpha"] >= 11.0 * (1 - 1e-6)
    assert abs(ce["rho"] - ce["delta"] / ce["alpha"]) < 1e-12 * ce["rho"]
    X = np.array(ce["X"])
    np.testing.assert_allclose(ce["offset_bound"], ce["rho"] * np.sqrt(np.diag(X)), rtol=1e-9)
    np.testing.assert_allclose(ce["start_bound"], np.sqrt(ce["c_claim"] * np.diag(X)), rtol=1e-9)
    assert ce["c_claim"] >= ce["rho"] ** 2
    assert all(v < 0 for v in ce["eta_faces"].values())
    ck = ce["check"]
    assert ck["passed"] and ck["left_region"] == 0 and ck["failed"] == 0 and ck["worst_ratio"] <= 1.0
    assert np.all(np.abs(ck["worst_offset"]) <= np.array(ce["offset_bound"]))
    # the mismatch offset the constant term of the rest sets lies inside the ultimate bound
    derived = [abs(s["final_offset"][1]) for s in r["simulations"] if s["design"] == "derived"]
    assert max(derived) < ce["offset_bound"][1]
    x, _ = _closed_form()
    f3 = ce["figure_starts"]["fig3"]
    assert not f3["in_region"]
    np.testing.assert_allclose(f3["outside_by"], [x[0] - 0.1 - 0.15, 0.0, 390.0 - (x[2] + 10.0)], atol=1e-9)


def test_conventional_at_the_robust_bandwidth(run):
    """K = −11 I, eq. (69) without its off-diagonal digits, performs like eq. (69) over the box."""
    _, r = run
    f, rb = r["montecarlo"]["conventional_fast"], r["montecarlo"]["robust"]
    np.testing.assert_allclose(f["ise_T_quantiles"], rb["ise_T_quantiles"], rtol=1e-3)
    assert abs(f["final_offset_T_max"] / rb["final_offset_T_max"] - 1) < 0.01
    s_phys = 1.2e6 / (1.2e6 - 1.8e5)
    for m in r["montecarlo"].values():
        assert m["robustness_margin"]["s_fail"] is None or m["robustness_margin"]["s_fail"] > s_phys


def test_figures_and_report(run):
    import matplotlib.image as mpimg

    out, r = run
    names = set(r["figures"])
    assert names == {"fig2_conventional.png", "fig3_robust.png", "fig4_robust.png", "envelope_conventional.png",
                     "envelope_conventional_fast.png", "envelope_robust.png", "robustness_map_A2.png",
                     "robustness_map_x0.png", "plant_scenario.png"}
    for name in names:
        data = (out / name).read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, name
        img = mpimg.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert float(img[..., :3].std()) > 0.01  # not a blank canvas
    text = (out / "report.md").read_text(encoding="utf-8")
    for needle in ("Eq. (67)", "Eq. (69)", "ten times", "Monte Carlo", "Time per stage", "0.0013",
                   "Theorem 2's assumptions", "second equilibrium", "A certificate for the nonlinear loop",
                   "Khalil 2002, Thm 4.18", "**certified**", "bandwidth", "passes** when"):
        assert needle in text


def test_the_plant_study(run):
    """The CSTR as it would run in a plant (Q limited, sampled, feed step, heat loss, set-point
    raise): without integral action the heat loss ΔQ leaves T off by ΔQ/(ρ C_p V |k|) (plus the
    mismatch offset, below 0.07 K over the box), so neither plain design passes the 0.1 K
    specification; the offset-free design passes everywhere and stays within its Q bound."""
    out, r = run
    P = r["plant"]
    d = P["designs"]
    rcv = 1000.0 * 4.2 * 0.01  # ρ C_p V, kJ/K
    loss = abs(P["heat_loss"][1])
    assert abs(d["conventional"]["final_dev_max"][1] - loss / (rcv * 1.5)) < 0.07
    assert abs(d["robust"]["final_dev_max"][1] - loss / (rcv * 11.0)) < 0.01
    assert d["conventional"]["fraction_passed"] == 0.0 and d["robust"]["fraction_passed"] == 0.0
    off = d["offset-free"]
    assert off["fraction_passed"] == 1.0 and max(off["final_dev_max"]) < 1e-3
    assert off["Q_max"] - 331.04 <= P["offset_free_design"]["Q_bound"] and off["Q_max"] < P["Q_limits"][1]
    assert d["robust"]["Q_max"] == pytest.approx(P["Q_limits"][1])  # the robust gain saturates
    # The feed step moves C_A but (nearly) not the outputs: the inner loop measures C_A.
    for x in d.values():
        assert x["feed_step_effect_on_C_A"] > 0.05 and x["feed_step_effect_on_y"] < 1e-2
    assert "as it would run in a plant" in (out / "report.md").read_text(encoding="utf-8")


def test_the_study_on_measured_outputs(run):
    """T and C_B measured with noise, C_A by the EKF: the full-state rows have no estimation
    columns; with exact sensors the estimate's final error is below its start (0.05) by far and
    the loop's T offset stays within 0.1 K of the full-state loop's; the noise raises the robust
    loop's T deviation (its gain feeds the noise into Q) and every loop ran ok."""
    out, r = run
    E = r["estimation"]
    assert E["noise"] == {"C_B": 5e-4, "T": 0.05} and E["initial_error"] == {"C_A": 0.05}
    for rows in E["designs"].values():
        assert set(rows) == {"full state", "EKF, exact sensors", "EKF"}
        assert "rms_est_err_median" not in rows["full state"]
        for label in ("EKF, exact sensors", "EKF"):
            assert rows[label]["fraction_ok"] == 1.0
            assert rows[label]["final_est_err_max"][0] < 0.05 / 20
            assert 0 < rows[label]["rms_est_err_median"][0] < 0.05
        assert abs(rows["EKF, exact sensors"]["final_dev_max"][1] - rows["full state"]["final_dev_max"][1]) < 0.1
    rb = E["designs"]["robust"]
    assert rb["EKF"]["final_dev_max"][1] > 2 * rb["EKF, exact sensors"]["final_dev_max"][1]
    assert "on measured outputs" in (out / "report.md").read_text(encoding="utf-8")


def test_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "--samples", "0"])
    with pytest.raises(SystemExit):
        main(["reproduce", "--threads", "0"])
