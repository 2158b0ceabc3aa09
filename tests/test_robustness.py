"""worst_case and robustness_margin on the linear loop, whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mc_models as lin
import robustiol
from robustiol.errors import InvalidInput

T = 3.0


def test_worst_case_of_a_monotone_plant_is_the_box_edge():
    """ISE = x0² (e^{2λT} − 1)/(2λ), λ = θ − θ_o − k, grows with θ: the worst θ is the top."""
    sim = lin.simulator(2.0)
    t = np.linspace(0, T, 7)
    w = robustiol.worst_case(sim, "ise", {"theta": (-1.0, 1.0)}, x0=[1.5], t_final=T, t=t, rtol=1e-10, atol=1e-12)
    assert w.theta.tolist() == [1.0] and w.status == "ok"
    assert w.value == pytest.approx(lin.ise_exact(1.5, 1.0, 2.0, T), rel=1e-7)
    # Differential evolution alone gets there too (in its unit coordinates, u = 1 is θ = 1).
    assert w.search.x[0] > 0.99
    np.testing.assert_allclose(w.trajectory.x[:, 0], 1.5 * np.exp((1.0 - lin.THETA_O - 2.0) * t), rtol=1e-7)
    assert w.evaluations > 0 and "WorstCase(ise" in repr(w)


def test_worst_case_over_theta_and_x0():
    """ISE ∝ x0²: the worst x0 is the end of the x0 box farthest from 0 (here −2)."""
    sim = lin.simulator(2.0)
    w = robustiol.worst_case(sim, "ise[0]", {"theta": (-1.0, 1.0)}, {"x": (-2.0, 1.0)}, t_final=T)
    assert w.theta.tolist() == [1.0] and w.x0.tolist() == [-2.0]
    w2 = robustiol.worst_case(sim, "ise", {"theta": (-1.0, 1.0)}, {"x": (-2.0, 1.0)}, t_final=T, vertices=False, seed=1)
    assert w2.theta[0] > 0.99 and w2.x0[0] < -1.99


def test_among_failures_the_worst_is_the_largest_value():
    """When every trajectory fails the specification (none settles within T = 0.1), failures are
    ranked by their value, not taken in the order found: the worst ISE is still the top edge of
    the box (a corner), equal to the closed form, and the repr says it is an estimate."""
    sim = lin.simulator(2.0)
    w = robustiol.worst_case(sim, "ise", {"theta": (-1.0, 1.0)}, x0=[1.5], t_final=0.1, rtol=1e-10, atol=1e-12,
                             maxiter=3, popsize=5)
    assert not w.passed
    assert w.theta.tolist() == [1.0]
    assert w.value == pytest.approx(lin.ise_exact(1.5, 1.0, 2.0, 0.1), rel=1e-7)
    assert f"an estimate: the worst of {w.evaluations} simulated trajectories" in repr(w)


def test_worst_case_finds_failures_first():
    sim = lin.simulator(1.0, x_max=[10.0], x_min=[-10.0])
    ended_ok = robustiol.Specification(settled=False)  # failures: the integration did not end ok
    w = robustiol.worst_case(sim, "ise", {"theta": (0.0, 3.0)}, x0=[1.0], t_final=5.0, vertices=False, spec=ended_ok)
    assert w.status == "left_box" and w.theta[0] > 1.5 + math.log(10) / 5 and not w.passed
    # By the default specification, not settling (λ > ln(0.02)/T) fails already.
    d = robustiol.worst_case(sim, "ise", {"theta": (0.0, 3.0)}, x0=[1.0], t_final=5.0, vertices=False)
    assert not d.passed and d.theta[0] > 1.5 + math.log(0.02) / 5
    ok = robustiol.worst_case(sim, "ise", {"theta": (0.0, 3.0)}, x0=[1.0], t_final=5.0, failures="ignore", spec=ended_ok)
    assert ok.status == "ok" and ok.theta[0] <= 1.5 + math.log(10) / 5 + 1e-3 and ok.passed
    with pytest.raises(InvalidInput, match="unknown metric"):
        robustiol.worst_case(sim, "overshot", {"theta": (0.0, 3.0)}, x0=[1.0], t_final=5.0)
    with pytest.raises(InvalidInput, match="failures must be"):
        robustiol.worst_case(sim, "ise", {"theta": (0.0, 3.0)}, x0=[1.0], t_final=5.0, failures="skip")


def test_robustness_margin_of_the_linear_loop():
    """k = 1, θ_o = 0.5, box θ_o ± 1, λ = θ − 1.5: samples end ok while x(T) = e^{λT} ≤ x_max,
    i.e. up to θ = 1.5 + ln(10)/T, so the top corner θ_o + s gives s* = 1 + ln(10)/T; they settle
    into the 2 % band by T while e^{λT} ≤ 0.02: s* = 1 + ln(0.02)/T (the default specification)."""
    sim = lin.simulator(1.0, x_max=[10.0], x_min=[-10.0])
    ended_ok = robustiol.Specification(settled=False)
    m = robustiol.robustness_margin(sim, {"theta": (-0.5, 1.5)}, x0=[1.0], t_final=5.0, n=32, tol=1e-4, spec=ended_ok)
    exact = 1.0 + math.log(10.0) / 5.0
    assert m.s <= exact + 1e-5 and m.s_fail >= exact - 1e-5 and m.s_fail - m.s <= 1e-4
    assert m.result.ok.all() and m.result.theta.max() == pytest.approx(0.5 + m.s)
    settled = robustiol.robustness_margin(sim, {"theta": (-0.5, 1.5)}, x0=[1.0], t_final=5.0, n=32, tol=1e-4)
    exact = 1.0 + math.log(0.02) / 5.0
    # The settling time is seen at accepted steps: the band is entered up to one step late.
    assert settled.s <= exact + 1e-5 and settled.s_fail >= exact - 2e-3 and settled.result.passed.all()
    # A design with margin beyond s_max reports s_max and no failure.
    big = robustiol.robustness_margin(lin.simulator(10.0), {"theta": (-0.5, 1.5)}, x0=[1.0], t_final=5.0, n=16, s_max=2.0)
    assert big.s == 2.0 and big.s_fail is None


@pytest.mark.parametrize(
    "func",
    [robustiol.montecarlo, robustiol.compare, robustiol.worst_case, robustiol.robustness_margin,
     robustiol.sampling.sample_box, robustiol.sampling.sample_unit, robustiol.plots.robustness_map,
     robustiol.plots.histogram, robustiol.plots.envelope],
)
def test_every_parameter_is_documented(func):
    """numpydoc: each argument appears in the docstring's Parameters section (as python-control checks)."""
    import inspect
    import re

    doc = func.__doc__ or ""
    params = doc.split("Parameters\n", 1)[1] if "Parameters\n" in doc else ""
    params = params.split("Returns\n", 1)[0]
    names = set(re.findall(r"^\s{4}(\w+(?:,\s*\w+)*)\s*(?::|$)", params, re.M))
    documented = {n.strip() for group in names for n in group.split(",")}
    if "**kwargs" in params or "n, **kwargs" in params:
        documented |= {"kwargs", "n"}
    missing = [p for p in inspect.signature(func).parameters if p not in documented]
    assert not missing, f"{func.__qualname__}: undocumented {missing}"
