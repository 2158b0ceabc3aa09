"""Theorem 2's assumptions over Θ: zero dynamics stable at θ_o but not everywhere, the critical
case, the CSTR's second equilibrium, β nonsingular — known answers."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from robustiol import Model, Uncertain
from robustiol.assumptions import zero_dynamics_over_theta
from robustiol.errors import InvalidInput

x1, x2, u, p = sp.symbols("x1 x2 u p")


def _zd_model(f2, p_range=(-0.5, -1.0, 0.5)):
    """y = x1 (relative degree 1, η = x2): ẋ1 = u, ẋ2 = f2; holding x1 = 0 leaves η̇ = f2(0, x2)."""
    return Model([x1, x2], [u], [x1], f=[0, f2], g=[1, 0], parameters={p: Uncertain(*p_range)})


def test_stable_at_the_nominal_but_unstable_in_part_of_the_box():
    """η̇ = p x2: stable for p < 0 (nominal −0.5) but p ∈ [−1, 0.5]: the zero at s = p crosses."""
    M = _zd_model(p * x2 + x1)
    op = M.steady_state(outputs={x1: 0.0})
    lin = M.io_linearize(op)
    assert lin.is_minimum_phase(op).minimum_phase is True  # at θ_o
    rep = zero_dynamics_over_theta(lin, op, region={"x1": (-1, 1), "x2": (-1, 1)}, grid=5)
    assert rep.verdict == "unstable" and not rep.certified
    bad = sorted(e.theta["p"] for e in rep.offending)
    np.testing.assert_allclose(bad, [0.125, 0.5])  # the grid points with p > 0
    for e in rep.equilibria:
        np.testing.assert_allclose(e.zeros, [e.theta["p"]], atol=1e-12)  # the invariant zero is p
    # The certified bound on ∂q/∂η = p over the box is max p = 0.5: not contracting.
    assert rep.contracting is False and 0.5 <= rep.contraction_bound <= 0.5 * (1 + 1e-3)
    assert "offending" in rep.summary()


def test_certified_contraction_when_stable_everywhere():
    M = _zd_model(p * x2 + x1, p_range=(-1.0, -2.0, -0.5))
    op = M.steady_state(outputs={x1: 0.0})
    rep = zero_dynamics_over_theta(M.io_linearize(op), op, region={"x1": (-1, 1), "x2": (-1, 1)})
    assert rep.verdict == "stable" and rep.certified and rep.contracting
    assert -0.5 <= rep.contraction_bound < 0  # max p = −0.5
    assert rep.beta_nonsingular and rep.beta_nominal == pytest.approx((1.0, 1.0))


def test_the_critical_case_is_undecided_not_non_minimum_phase():
    """η̇ = −x2³: the Jacobian at the equilibrium is 0 — stable, but the linearization cannot tell."""
    M = _zd_model(-(x2**3) + p * x1)
    op = M.steady_state(outputs={x1: 0.0})
    lin = M.io_linearize(op)
    mp = lin.is_minimum_phase(op)
    assert mp.minimum_phase is None and mp.verdict == "undecided (critical)" and not mp
    rep = zero_dynamics_over_theta(lin, op, region={"x1": (-1, 1), "x2": (-1, 1)})
    assert rep.verdict == "undecided" and all(e.stable is None for e in rep.offending) and rep.offending


def test_the_cstr_operating_branch_is_certified_and_the_second_equilibrium_reported(cstr_setup):
    op, lin, near = cstr_setup.op, cstr_setup.lin, cstr_setup.region
    x = op.x
    rep = zero_dynamics_over_theta(lin, op, region=near)
    assert rep.verdict == "stable" and rep.certified and rep.contraction_bound < 0
    assert not rep.other_branches
    # det β = −C_B/(V ρ C_p) over C_B ∈ [0.599, 0.799] (g does not depend on A2).
    vrc = 0.01 * 1000.0 * 4.2
    assert rep.beta_nonsingular
    np.testing.assert_allclose(rep.beta_nominal, [-(x[1] + 0.1) / vrc, -(x[1] - 0.1) / vrc], rtol=1e-9)
    # Over the physical range of C_A there is a second, unstable equilibrium near C_A ≈ 0.012.
    wide = dict(near, C_A=(0.0, 1.0))
    rep = zero_dynamics_over_theta(lin, op, region=wide)
    assert rep.verdict == "stable" and not rep.certified  # the region is no longer contracting
    assert len(rep.other_branches) == 5  # one per A2 sample
    for e in rep.other_branches:
        assert 0.0 < e.x[0] < 0.03 and e.stable is False and e.zeros[0].real > 0.09
    nominal_like = min(rep.other_branches, key=lambda e: abs(e.theta["A2"] - 1.2e6))
    assert abs(nominal_like.x[0] - 0.012) < 1e-3
    op_branch = [e for e in rep.equilibria if e.operating]
    assert all(e.stable and abs(e.x[0] - x[0]) < 0.05 for e in op_branch)


def test_bad_input():
    M = _zd_model(p * x2 + x1)
    op = M.steady_state(outputs={x1: 0.0})
    lin = M.io_linearize(op)
    with pytest.raises(InvalidInput, match="contain the operating point"):
        zero_dynamics_over_theta(lin, op, region={"x1": (1, 2), "x2": (-1, 1)})
    with pytest.raises(InvalidInput, match="not a state"):
        zero_dynamics_over_theta(lin, op, region={"x3": (1, 2)})
    with pytest.raises(InvalidInput, match="grid must be"):
        zero_dynamics_over_theta(lin, op, region={"x1": (-1, 1), "x2": (-1, 1)}, grid=1)
