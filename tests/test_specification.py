"""Specifications judge trajectories; statuses only say how the integration ended.

Known answers from the linear loop of mc_models (ẋ = λx, λ = θ − θ_o − k, x(t) = x0 e^{λt}),
and the cases that used to come out "100 % ok": outer poles in the right half-plane on the
paper's CSTR, and a fixed-step blow-up.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import robustiol
from robustiol import ClosedLoop, MonteCarloResult, Specification, montecarlo, robustness_margin
from robustiol.errors import InvalidInput
from robustiol.examples import cstr

import mc_models as lin

T = 3.0
BOX = {"theta": (-0.5, 1.5)}


@pytest.fixture(scope="module")
def cstr_loop(cstr_setup):
    return ClosedLoop(cstr_setup.lin, cstr_setup.op, cstr.K_ROBUST)


def test_unstable_outer_poles_fail_although_every_integration_ends_ok(cstr_loop):
    """v = +0.05 z puts the outer poles in the right half-plane: T drifts 18.6 K off in 10 min,
    every trajectory still reaches t_final with finite states (status ok) — and none passes."""
    bad = cstr_loop.with_gain(0.05)
    tr = bad.simulate(cstr.X0_FIG3, np.linspace(0, 10, 11))
    assert tr.status == "ok" and tr.y[-1, 1] - bad.op.y[1] > 18.0
    assert not Specification().judge(tr).passed[0]
    res = montecarlo(bad, 512, theta="sobol", x0=cstr.X0_FIG3, t_final=10.0, progress=False)
    assert res.fraction_ok() == 1.0 and res.fraction_passed() == 0.0
    assert res.verdict().counts() == {"settled": 512}
    s = res.summary()
    assert s.fraction_passed == 0.0 and s.failed == {"settled": 512}
    assert s.not_finite["settling_time[1]"] == 512 and s.quantiles["settling_time[1]"][0.5] == math.inf
    margin = robustness_margin(cstr_loop.with_gain(0.2 * np.eye(2)), x0=cstr.X0_FIG3, t_final=10.0, n=16)
    assert margin.s == 0.0 and margin.s_fail == 0.0 and "none" in repr(margin)


def test_a_fixed_step_blow_up_fails(cstr_loop):
    res = montecarlo(cstr_loop, 8, theta="sobol", x0=cstr.X0_FIG3, t_final=10.0, method="rk4", dt=100.0, progress=False)
    assert res.status_counts() == {"diverged": 8} and res.fraction_passed() == 0.0
    assert res.verdict().counts() == {"status": 8}


def test_the_default_band_and_a_specification_with_its_own():
    """With the 2 % band, the loop with k = 2 settles by T iff ln(50)/(−λ) ≤ T; a band floor of
    0.5 (|x0| = 1) is entered at ln(2)/(−λ) instead: the study applies the specification's band."""
    sim = lin.simulator(2.0)
    res = montecarlo(sim, 400, box=BOX, x0=[1.0], t_final=T, seed=1, progress=False)
    th = res.theta[:, 0]
    settle = lin.settling_exact(th, 2.0)
    clear = np.abs(settle - T) > 0.05  # away from the boundary (the band is seen at accepted steps)
    np.testing.assert_array_equal(res.passed[clear], settle[clear] <= T)
    loose = Specification(settle_abs=0.5)
    res2 = montecarlo(sim, 400, box=BOX, x0=[1.0], t_final=T, seed=1, progress=False, spec=loose)
    lam = th - lin.THETA_O - 2.0
    enter = math.log(2.0) / -lam
    clear = np.abs(enter - T) > 0.05
    np.testing.assert_array_equal(res2.passed[clear], enter[clear] <= T)
    assert res2.fraction_passed() > res.fraction_passed()
    assert res2.settings["model"] != res.settings["model"]  # the band is the simulator's
    assert res2.specification == loose and res2.settings["specification"] == loose.to_dict()
    # The specification does not enter the study's fingerprint; the band does, through the model.
    again = montecarlo(sim, 400, box=BOX, x0=[1.0], t_final=T, seed=1, progress=False, spec=Specification(final_dev=10.0))
    assert again.fingerprint == res.fingerprint and again.identical(res)
    # Re-judging the stored metrics cannot move the band they were measured with: refused.
    with pytest.raises(InvalidInput, match="needs a study run with it"):
        res.fraction_passed(loose)
    with pytest.raises(InvalidInput, match="band"):
        res2.verdict(Specification(settle_abs=0.25))
    np.testing.assert_array_equal(res2.verdict(Specification(settle_abs=0.5, final_dev=10.0)).passed, res2.passed)
    final = Specification(settled=False, final_dev=0.1)  # no band of its own: re-judges the metrics
    np.testing.assert_array_equal(res.verdict(final).passed, res2.verdict(final).passed)


def test_bounds_on_deviations_inputs_and_the_state_region():
    """x(t) = e^{λt} from x0 = 1: final |x| = e^{λT}, max |x| = max(1, e^{λT}), |u| = |v − θ_o x|
    = (k + θ_o)|x|, min/max x over the accepted points."""
    sim = lin.simulator(2.0)
    res = montecarlo(sim, 300, box=BOX, x0=[1.0], t_final=T, seed=2, progress=False)
    th = res.theta[:, 0]
    lam = th - lin.THETA_O - 2.0
    final = np.exp(lam * T)
    none = Specification(settled=False)
    cases = [
        (Specification(settled=False, final_dev=0.01), final <= 0.01),
        (Specification(settled=False, max_dev=0.999), np.zeros(th.size, bool)),  # |x(0)| = 1
        (Specification(settled=False, max_abs_u=2.5 * 1.01), np.ones(th.size, bool)),  # |u(0)| = 2.5
        (Specification(settled=False, max_abs_u=2.49), np.zeros(th.size, bool)),
        (Specification(settled=False, region={"x": (0.0, 1.0)}), np.ones(th.size, bool)),
        (Specification(settled=False, region={"x": (0.5, 1.0)}), final >= 0.5),
        (Specification(settled=False, overshoot=0.0), np.ones(th.size, bool)),  # first order: none
    ]
    for spec, want in cases:
        v = spec.judge(res)
        clear = np.abs(final - 0.01) > 1e-6
        np.testing.assert_array_equal(v.passed[clear], want[clear], err_msg=repr(spec))
        failing = set(v.counts())
        assert failing <= set(robustiol.specification.CRITERIA)
    assert none.judge(res).passed.all()
    # Criteria combine: a sample passes when it meets all of them.
    both = Specification(final_dev=0.01, settling_time=2.0)
    v = both.judge(res)
    np.testing.assert_array_equal(v.passed, v.passed & (res.metrics["settling_time"][:, 0] <= 2.0)
                                  & (res.metrics["final_dev"][:, 0] <= 0.01))


def test_specification_travels_with_the_result(tmp_path):
    sim = lin.simulator(2.0)
    spec = Specification(final_dev=0.05, settle_abs=0.2, region={"x": (-2.0, 2.0)})
    res = montecarlo(sim, 64, box=BOX, x0=[1.0], t_final=T, progress=False, spec=spec)
    res.to_parquet(tmp_path / "r.parquet")
    back = MonteCarloResult.from_parquet(tmp_path / "r.parquet")
    assert back.specification == spec
    np.testing.assert_array_equal(back.passed, res.passed)
    assert Specification.from_dict(spec.to_dict()) == spec
    ck = montecarlo(sim, 64, box=BOX, x0=[1.0], t_final=T, progress=False, spec=spec, checkpoint=tmp_path / "ck", shard_size=16)
    from_dir = MonteCarloResult.from_parquet(tmp_path / "ck")
    np.testing.assert_array_equal(from_dir.passed, ck.passed)
    assert "pass" in repr(res) and "final_dev ≤ 0.05" in repr(spec)
    assert any("every state inside x ∈ [-2, 2]" in line for line in spec.describe())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(final_dev=-1.0), "final_dev must be ≥ 0"),
        (dict(max_dev="big"), "max_dev must be a number"),
        (dict(settled=1), "settled must be True or False"),
        (dict(settle_rel=float("inf")), "settle_rel must be finite"),
        (dict(region=[[1.0, 0.0]]), "low ≤ high"),
        (dict(region=[1.0, 2.0]), "mapping state"),
    ],
)
def test_bad_specifications_are_refused(kwargs, match):
    with pytest.raises(InvalidInput, match=match):
        Specification(**kwargs)


def test_a_missing_metric_or_unknown_state_says_what_to_do():
    sim = lin.simulator(2.0)
    res = montecarlo(sim, 16, box=BOX, x0=[1.0], t_final=T, progress=False, metrics=["ise"], spec=Specification(settled=False))
    with pytest.raises(InvalidInput, match="needs the metric 'settling_time'"):
        Specification().judge(res)
    with pytest.raises(InvalidInput, match="none of the states"):
        Specification(settled=False, region={"y": (0, 1)}).judge(
            montecarlo(sim, 4, box=BOX, x0=[1.0], t_final=T, progress=False))
    with pytest.raises(InvalidInput, match="spec must be a robustiol.Specification"):
        montecarlo(sim, 4, box=BOX, x0=[1.0], t_final=T, progress=False, spec="settled")
