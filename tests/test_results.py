"""MonteCarloResult: summary, ranking, re-simulation, pandas and Parquet round trips."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

import mc_models as lin
from robustiol import STATUS_NAMES, MonteCarloResult, montecarlo
from robustiol.errors import InvalidInput

K, T = 2.0, 3.0


@pytest.fixture(scope="module")
def res():
    """θ over [0, 3] with k = 1 and a state box: θ > 1.5 diverges (λ = θ − 1.5)."""
    sim = lin.simulator(1.0, x_max=[10.0], x_min=[-10.0])
    return montecarlo(sim, 300, box={"theta": (0.0, 3.0)}, x0=[1.0], t_final=T, seed=3, rtol=1e-9, atol=1e-12)


def test_counts_and_fraction(res):
    ok = res.status == 0
    assert res.fraction_ok() == ok.mean()
    assert res.status_counts() == {"ok": int(ok.sum()), "left_box": int((~ok).sum())}
    assert list(res.status_names()[:3]) == [STATUS_NAMES[c] for c in res.status[:3]]
    assert len(res) == res.n == 300


def test_summary_quantiles_over_ok_samples(res):
    s = res.summary(quantiles=(0.0, 0.5, 1.0), k=4)
    assert s.n == 300 and s.fraction_ok == res.fraction_ok()
    ok = res.status == 0
    np.testing.assert_array_equal(
        [s.quantiles["ise[0]"][q] for q in (0.0, 0.5, 1.0)], np.quantile(res.metrics["ise"][ok, 0], [0.0, 0.5, 1.0])
    )
    assert set(s.worst) == set(res.metrics) and s.worst["ise"].shape == (4,)
    text = repr(s)
    assert "300 samples" in text and "% pass the specification" in text and "% ended ok" in text and "ise[0]" in text
    assert "estimates from these 300 simulated samples, not bounds" in text  # an estimate says so
    i = s.worst["ise"][0]
    assert f"worst by ise: #{i} (theta={res.theta[i, 0]:.4g}, left_box)" in text  # failures rank first
    np.testing.assert_array_equal(s.worst_theta["ise"], res.theta[s.worst["ise"]])


def test_worst_ranks_failures_first_then_the_largest_metric(res):
    """ISE grows with θ: among ok samples the worst are the largest θ; those that left the box rank first."""
    n_bad = int((res.status != 0).sum())
    w = res.worst(n_bad + 5, "ise")
    assert (res.status[w[:n_bad]] != 0).all() and (res.status[w[n_bad:]] == 0).all()
    ok_idx = np.flatnonzero(res.status == 0)
    top = ok_idx[np.argsort(-res.theta[ok_idx, 0])][:5]
    np.testing.assert_array_equal(w[n_bad:], top)
    np.testing.assert_array_equal(res.worst(5, "ise", ok_only=True), top)
    np.testing.assert_array_equal(res.worst(5, "ise[0]", ok_only=True), top)
    with pytest.raises(InvalidInput, match="unknown metric 'overshot'"):
        res.worst(3, "overshot")
    with pytest.raises(InvalidInput, match="k must be"):
        res.worst(-1)


def test_trajectories_resimulate_with_dense_output(res):
    idx = res.worst(3, "ise", ok_only=True)
    t = np.linspace(0, T, 31)
    tr = res.trajectories(idx, t)
    assert tr.x.shape == (3, 31, 1) and tr.y.shape == (3, 31, 1) and tr.u.shape == (3, 31, 1)
    assert tr.status == ["ok"] * 3 and len(tr) == 3
    lam = res.theta[idx, 0] - 1.5
    np.testing.assert_allclose(tr.x[:, :, 0], np.exp(lam[:, None] * t[None, :]), rtol=1e-6)
    with pytest.raises(InvalidInput, match="sample indices"):
        res.trajectories([300], t)


def test_repr(res):
    r = repr(res)
    assert r.startswith("MonteCarloResult(300 samples of (theta) by uniform, seed 3,")
    assert "left_box" in r and "metrics ['ise'" in r


def test_to_pandas(res):
    df = res.to_pandas()
    assert len(df) == 300
    assert list(df.columns[:3]) == ["theta.theta", "x0.x", "status"]
    assert "ise[0]" in df.columns and "effort" in df.columns
    assert list(df["status"].cat.categories) == list(STATUS_NAMES)
    assert (df["status"] == "left_box").sum() == res.status_counts()["left_box"]
    np.testing.assert_array_equal(df["ise[0]"].to_numpy(), res.metrics["ise"][:, 0])
    assert df.attrs["robustiol"]["fingerprint"] == res.fingerprint


def test_parquet_round_trip_with_settings_in_the_metadata(res, tmp_path):
    path = tmp_path / "study.parquet"
    res.to_parquet(path)
    back = MonteCarloResult.from_parquet(path)
    assert back.identical(res)
    assert back.settings == res.settings and back.fingerprint == res.fingerprint
    assert back.parameter_names == ("theta",) and back.state_names == ("x",)
    meta = json.loads(pq.read_schema(path).metadata[b"robustiol"])
    assert meta["settings"]["seed"] == 3 and meta["settings"]["theta"] == "uniform"
    assert meta["settings"]["model"] == res.settings["model"] and len(meta["settings"]["model"]) == 64
    assert meta["settings"]["box"] == {"theta": [0.0, 3.0]}
    # Trajectories of a result read back need the simulator.
    with pytest.raises(InvalidInput, match="pass simulator="):
        back.trajectories([0], [0.0, 1.0])
    tr = back.trajectories([0], [0.0, 1.0], simulator=res.simulator)
    assert tr.status == ["ok"] or tr.status == ["left_box"]


def test_from_parquet_refuses_foreign_files(tmp_path):
    import pyarrow as pa

    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"a": [1, 2]}), path)
    with pytest.raises(InvalidInput, match="not written by robustiol"):
        MonteCarloResult.from_parquet(path)
    with pytest.raises(InvalidInput, match="not a robustiol checkpoint"):
        MonteCarloResult.from_parquet(tmp_path)
