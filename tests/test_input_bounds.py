"""Input bounds in synthesis: |K z̄| (or the linearized physical input) kept within a bound over
an invariant ellipsoid that contains the given starts (Boyd et al. 1994, §7.2.3)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robustiol import ClosedLoop, regions, synthesize
from robustiol.errors import InvalidInput
from robustiol.examples import cstr
from robustiol.polytope import UncertainLinearModel

A1 = np.array([[0.0, 1.0], [-1.0, -0.2]])
A2 = np.array([[0.0, 1.0], [-1.5, -0.1]])
B = np.array([[0.0], [1.0]])
Z0 = np.array([[1.0, 0.0], [0.0, 1.0], [-0.7, 0.7]])


def _peak(K, z0s):
    """max |K z(t)| of the linear loop at both vertices from every start (solve_ivp)."""
    out = 0.0
    for A in (A1, A2):
        for z in z0s:
            sol = solve_ivp(lambda t, x: (A + B @ K) @ x, (0.0, 30.0), z, max_step=0.01, rtol=1e-10, atol=1e-12)
            out = max(out, float(np.max(np.abs(K @ sol.y))))
    return out


def test_the_outer_input_stays_within_its_bound_from_every_start_in_the_ellipsoid():
    plant = UncertainLinearModel.from_vertices([A1, A2], [B, B], W_d=np.diag([0.05, 0.05]))
    free = synthesize(plant, region=regions.HalfPlane(0.3))
    assert _peak(free.K, Z0) > 2.0  # unbounded, the design asks for |v| up to 2.15 from these starts
    for mu in (2.0, 1.0):
        d = synthesize(plant, region=regions.HalfPlane(0.3), v_bound=mu, z0=Z0)
        assert d.verification.passed
        # The bound is active over the ellipsoid (re-derived from (X, K)), and the simulated
        # linear loop respects it from every start at every vertex.
        assert mu * (1 - 1e-5) <= d.verification.input_peaks[0] <= mu
        assert _peak(d.K, Z0) <= mu
        assert any(n.startswith("input bound: max over the invariant ellipsoid") for n in d.verification.notes)
        for a, b in zip(plant.A_vertices, plant.B_vertices):
            assert np.all(np.linalg.eigvals(a + b @ d.K).real < -0.3)
    with pytest.raises(InvalidInput, match="u_bound needs a characterized plant"):
        synthesize(plant, u_bound=1.0)
    with pytest.raises(InvalidInput, match="z0 is used with u_bound or v_bound"):
        synthesize(plant, z0=Z0)
    with pytest.raises(InvalidInput, match="must be > 0"):
        synthesize(plant, v_bound=-1.0)
    with pytest.raises(InvalidInput, match=r"z0 must be \(k, 2\)"):
        synthesize(plant, v_bound=1.0, z0=np.ones((2, 3)))


def test_the_cstr_heat_duty_bound_trades_speed_for_heat(cstr_plant):
    """u_bound={"Q": μ} keeps the linearized heat duty |Q − Q_s| ≈ |(β_o(x_s)⁻¹ K z̄)_Q| within μ
    over an ellipsoid holding Fig. 3's start: a tighter bound, a slower temperature loop."""
    lin, op, plant = cstr_plant
    z0 = lin.z_at(np.array(cstr.X0_FIG3)) - lin.z_at(op.x)
    t = np.linspace(0.0, 10.0, 1001)
    settle, peaks = [], []
    for mu in (1000.0, 500.0):
        d = synthesize(plant, region=regions.HalfPlane(0.5), u_bound={"Q": mu}, z0=z0, input_weights="outer")
        assert d.verification.passed and d.verification.input_peaks[0] <= mu
        tr = ClosedLoop(lin, op, d).simulate(cstr.X0_FIG3, t)
        e = np.abs(tr.y[:, 1] - op.y[1])
        settle.append(float(t[np.flatnonzero(e > 0.02 * e[0])[-1]]))
        peaks.append(float(np.max(np.abs(tr.u[:, 1] - op.u[1]))))
    assert settle[0] < settle[1] and peaks[0] > peaks[1], (settle, peaks)
    # The offset-free design takes the same bound (z0 without the zero integral states).
    d = synthesize(plant, region=regions.HalfPlane(0.5), u_bound={"Q": 1000.0}, z0=z0, integral=True, input_weights="outer")
    assert d.verification.passed and d.verification.input_peaks[0] <= 1000.0 and d.K_i is not None
