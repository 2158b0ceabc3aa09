"""robustiol.plots and robustiol.compare: figures with the right axes and lines, tables with
the right numbers (matplotlib's Agg backend)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import sympy as sp

import mc_models as lin
import robustiol
from robustiol import compile_closed_loop, montecarlo, plots
from robustiol.errors import InvalidInput

T = 3.0


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def res1():
    sim = lin.simulator(1.0, x_max=[10.0], x_min=[-10.0])
    return montecarlo(sim, 200, box={"theta": (0.0, 3.0)}, x0=[1.0], t_final=T, seed=1)


@pytest.fixture(scope="module")
def res2():
    """Two parameters: ẋ = (a + b) x + u, inner loop on a_o + b_o = 0.5."""
    x, a, b = sp.symbols("x a b")
    cl = compile_closed_loop(
        states=[x], parameters=[a, b], constants={}, f=[(a + b) * x], g=[[1]], h=[x],
        alpha=[sp.Float(0.5) * x], beta=[[1]], z=[x],
    )
    sim = robustiol.Simulator(cl, [[-2.0]], z_ref=[0.0], y_ref=[0.0], u_ref=[0.0], theta_nominal=[0.25, 0.25])
    return montecarlo(sim, 400, box={"a": (-1.0, 1.0), "b": (0.0, 1.0)}, x0=[1.0], t_final=T, theta="sobol")


def test_robustness_map_one_parameter(res1):
    fig = plots.robustness_map(res1, "ise")
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    n_div = res1.status_counts()["left_box"]
    assert labels == ["ok", f"left_box ({n_div})"]
    ok_line = ax.get_lines()[0]
    np.testing.assert_array_equal(ok_line.get_xdata(), res1.theta[res1.ok, 0])
    assert ax.get_xlabel() == "theta"


def test_robustness_map_heatmap_two_parameters(res2):
    fig = plots.robustness_map(res2, "ise", bins=10)
    assert len(fig.axes) == 2  # the map and its colour bar
    mesh = fig.axes[0].collections[0]
    assert mesh.get_array().shape == (10, 10)
    # ISE grows with a + b: the top-right cell holds the largest value.
    arr = np.ma.filled(mesh.get_array(), np.nan)
    assert np.nanargmax(arr) == arr.size - 1
    fig2 = plots.robustness_map(res2, "ise", heatmap=False)
    assert len(fig2.axes) == 2 and [a.get_xlabel() for a in fig2.axes] == ["a", "b"]
    with pytest.raises(InvalidInput, match="unknown parameters"):
        plots.robustness_map(res2, parameters=["c"])


def test_histogram_and_ecdf(res1):
    fig = plots.histogram(res1, "ise", bins=20)
    ax = fig.axes[0]
    assert len(fig.axes) == 1 and len(ax.patches) == 20
    assert sum(p.get_height() for p in ax.patches) == res1.ok.sum()
    fig = plots.histogram(res1, "ise", ecdf=True)
    (line,) = fig.axes[0].get_lines()
    assert line.get_ydata()[-1] == 1.0 and len(line.get_ydata()) == res1.ok.sum()


def test_envelope_of_trajectories(res1):
    idx = np.flatnonzero(res1.ok)[:25]
    t = np.linspace(0, T, 41)
    tr = res1.trajectories(idx, t)
    fig = plots.envelope(tr, quantiles=(0.05, 0.5, 0.95), reference=[0.0])
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 4  # three quantiles + the reference
    band = ax.collections[0]
    verts = band.get_paths()[0].vertices
    assert np.isclose(verts[:, 1].max(), np.nanmax(tr.y[:, :, 0]))
    median = ax.get_lines()[1]
    np.testing.assert_allclose(median.get_ydata(), np.median(tr.y[:, :, 0], axis=0))
    fig = plots.envelope(tr, what="u", quantiles=(), samples=5)
    assert len(fig.axes[0].get_lines()) == 5
    with pytest.raises(InvalidInput, match="what must be"):
        plots.envelope(tr, what="z")


def test_compare_runs_designs_on_the_same_samples():
    """k = 0.5 and k = 2 on θ ∈ [0, 2]: the closed forms give each design's ISE per sample."""
    designs = {"slow": lin.simulator(0.5, x_max=[50.0]), "fast": lin.simulator(2.0, x_max=[50.0])}
    cmp = robustiol.compare(designs, 300, box={"theta": (0.0, 2.0)}, x0=[1.0], t_final=T, seed=3, rtol=1e-10, atol=1e-12)
    a, b = cmp["slow"], cmp["fast"]
    np.testing.assert_array_equal(a.theta, b.theta)
    th = a.theta[:, 0]
    np.testing.assert_allclose(b.metrics["ise"][:, 0], lin.ise_exact(1.0, th, 2.0, T), rtol=1e-7)
    # k = 0.5: λ = θ − 1 > 0 for θ > 1: unstable but inside the x box for T = 3 (e^{3} < 50).
    np.testing.assert_allclose(a.metrics["ise"][:, 0], lin.ise_exact(1.0, th, 0.5, T), rtol=1e-7)
    table = cmp.table(metrics=["ise"], quantiles=(0.5, 1.0))
    assert list(table.index) == ["slow", "fast"]
    assert list(table.columns) == ["fraction_passed", "not_passed", "fraction_ok", "failed", "ise[0] q0.5", "ise[0] q1"]
    # Every sample ends ok (inside the box), but the 2 % band is entered at ln(50)/(−λ),
    # λ = θ − 0.5 − k: by T = 3 only for θ < 2.5 − ln(50)/3 ≈ 1.196 with k = 2, never with
    # k = 0.5. Those that do not settle fail the default specification.
    assert table.loc["slow", "fraction_ok"] == 1.0 and table.loc["slow", "not_passed"] == 300
    late = lin.settling_exact(th, 2.0) > T
    assert table.loc["fast", "fraction_ok"] == 1.0 and table.loc["fast", "not_passed"] == int(late.sum()) > 0
    assert table.loc["fast", "ise[0] q1"] == np.max(b.metrics["ise"][:, 0])
    assert table.loc["slow", "ise[0] q0.5"] == np.median(a.metrics["ise"][:, 0])
    assert table.loc["slow", "ise[0] q0.5"] > table.loc["fast", "ise[0] q0.5"]
    fig = cmp.plot("ise")
    assert len(fig.axes) == 1 and len(fig.axes[0].get_lines()) == 2
    assert "slow: 0.00 % pass" in repr(cmp) and f"fast: {100 * np.mean(~late):.2f} % pass" in repr(cmp)


def test_compare_with_a_fresh_seed_uses_one_draw():
    designs = {"a": lin.simulator(1.0), "b": lin.simulator(2.0)}
    cmp = robustiol.compare(designs, 50, box={"theta": (0.0, 1.0)}, x0=[1.0], t_final=1.0, seed=None)
    np.testing.assert_array_equal(cmp["a"].theta, cmp["b"].theta)
    assert cmp["a"].settings["seed"] == cmp["b"].settings["seed"]


def test_compare_refuses_an_empty_mapping():
    with pytest.raises(InvalidInput, match="non-empty mapping"):
        robustiol.compare({}, 10, box={"theta": (0, 1)}, x0=[1.0], t_final=1.0)


def test_compare_checkpoints_each_design_in_its_own_directory(tmp_path):
    designs = {"a": lin.simulator(1.0), "b": lin.simulator(2.0)}
    kw = dict(box={"theta": (0.0, 1.0)}, x0=[1.0], t_final=1.0, checkpoint=tmp_path, shard_size=20)
    first = robustiol.compare(designs, 50, **kw)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    again = robustiol.compare(designs, 50, **kw)
    assert all(first[k].identical(again[k]) for k in designs)
    assert robustiol.MonteCarloResult.from_parquet(tmp_path / "b").identical(first["b"])
