"""Rigorous enclosures and certified maxima of compiled tapes (``_core.Program.enclose`` and
``_core.Program.maximize``), on functions whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from robustiol import compile_tape
from robustiol.errors import InvalidInput

x, y, theta = sp.symbols("x y theta")


def _program(exprs, symbols):
    return compile_tape(list(exprs), list(symbols)).program


def _enclose(expr, lo, hi, symbols=(x,)):
    p = _program([expr], symbols)
    a, b, undefined = p.enclose(np.array(lo, dtype=float), np.array(hi, dtype=float))
    assert a.shape == b.shape == (1,)
    return float(a[0]), float(b[0]), undefined


# --- enclosures ------------------------------------------------------------------------------


def test_exp_on_the_unit_interval():
    lo, hi, undefined = _enclose(sp.exp(x), [0.0], [1.0])
    assert not undefined
    assert lo <= 1.0 and hi >= math.e
    assert hi > math.e  # e is above its nearest double
    assert 1.0 - lo < 1.5e-15 and hi - math.e < 4.5e-15


def test_sin_cos_tan():
    lo, hi, undefined = _enclose(sp.sin(x), [0.0], [math.pi])
    assert not undefined and hi == 1.0 and -1e-300 < lo <= 0.0
    lo, hi, undefined = _enclose(sp.cos(x), [-4.0], [4.0])
    assert (lo, hi, undefined) == (-1.0, 1.0, False)
    lo, hi, _ = _enclose(sp.sin(x), [0.1], [0.2])
    assert lo <= math.sin(0.1) and hi >= math.sin(0.2) and hi - math.sin(0.2) < 1e-15
    lo, hi, undefined = _enclose(sp.tan(x), [1.0], [2.0])  # π/2 inside
    assert undefined and lo == -math.inf and hi == math.inf
    lo, hi, undefined = _enclose(sp.tan(x), [-1.0], [1.0])
    assert not undefined and lo <= math.tan(-1.0) and hi >= math.tan(1.0)


def test_powers_by_parity_and_pow_domain():
    lo, hi, _ = _enclose(x**2, [-2.0], [3.0])
    assert lo == 0.0 and 9.0 <= hi < 9.0 + 1e-13
    lo, hi, _ = _enclose(x**3, [-2.0], [3.0])
    assert -8.0 - 1e-13 < lo <= -8.0 and 27.0 <= hi < 27.0 + 1e-13
    lo, hi, undefined = _enclose(x**-2, [-1.0], [1.0])
    assert undefined
    lo, hi, undefined = _enclose(x**-2, [2.0], [4.0])
    assert not undefined and lo <= 1 / 16 and hi >= 0.25
    # Real powers: x > 0 (or x ≥ 0 with a positive exponent) only.
    lo, hi, undefined = _enclose(x**sp.Float(1.5), [0.0], [4.0])
    assert not undefined and lo == 0.0 and 8.0 <= hi < 8.0 + 1e-13
    assert _enclose(x**sp.Float(1.5), [-1.0], [4.0])[2]
    assert _enclose(x**y, [0.0, -1.0], [2.0, 1.0], symbols=(x, y))[2]
    lo, hi, undefined = _enclose(x**y, [2.0, -1.0], [3.0, 2.0], symbols=(x, y))
    assert not undefined and lo <= 1 / 3 and hi >= 9.0 and hi < 9.0 + 1e-13


def test_division_by_an_interval_containing_zero_is_entire_and_undefined():
    p = _program([x / y, x + y], [x, y])
    lo, hi, undefined = p.enclose(np.array([1.0, -1.0]), np.array([2.0, 1.0]))
    assert undefined
    assert lo[0] == -math.inf and hi[0] == math.inf
    assert lo[1] <= 0.0 and hi[1] >= 3.0  # the other output is still a real enclosure
    lo, hi, undefined = p.enclose(np.array([1.0, 0.5]), np.array([2.0, 1.0]))
    assert not undefined and lo[0] <= 1.0 and hi[0] >= 4.0
    assert _enclose(sp.sqrt(x), [-1.0], [1.0])[2]
    assert _enclose(sp.log(x), [0.0], [1.0])[2]


def test_enclosures_contain_the_engines_point_values():
    f = sp.exp(x) * sp.sin(3 * y) / (1 + y**2) + sp.tanh(x * y) - sp.sqrt(x**2 + 1) * sp.cos(y)
    p = _program([f, sp.log(1 + x**2), x**5 - y**4], [x, y])
    rng = np.random.default_rng(1)
    for _ in range(50):
        c = rng.uniform(-3, 3, size=2)
        w = rng.uniform(0, 1, size=2) * rng.choice([0.0, 1e-9, 0.1, 1.0])
        lo, hi, undefined = p.enclose(c - w, c + w)
        assert not undefined
        pts = c - w + 2 * w * rng.uniform(size=(2000, 2))
        vals = p.evaluate(np.vstack([pts, c - w, c + w]))
        assert np.all(vals >= lo) and np.all(vals <= hi)


def test_enclose_rejects_bad_boxes():
    p = _program([sp.exp(x)], [x])
    with pytest.raises(InvalidInput, match="shape"):
        p.enclose(np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    with pytest.raises(InvalidInput, match="lo > hi"):
        p.enclose(np.array([1.0]), np.array([0.0]))
    with pytest.raises(InvalidInput, match="NaN"):
        p.enclose(np.array([math.nan]), np.array([0.0]))
    with pytest.raises(InvalidInput, match="float64"):
        p.enclose([0.0], [1.0])
    lo, hi, undefined = p.enclose(np.array([-math.inf]), np.array([math.inf]))
    assert (lo[0], hi[0], undefined) == (0.0, math.inf, False)


# --- certified maxima ------------------------------------------------------------------------

PEAK = 0.31372
F_PEAK = theta * sp.exp(-(((x - PEAK) / 1e-6) ** 2))


@pytest.mark.parametrize("with_gradient", [False, True])
def test_narrow_peak_is_never_underestimated(with_gradient):
    p = _program([F_PEAK, sp.diff(F_PEAK, x), sp.diff(F_PEAK, theta)], [x, theta])
    gradient = [(0, 1), (1, 2)] if with_gradient else None
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 1.0])
    r = p.maximize(0, lo, hi, mode="max", gradient=gradient)
    assert set(r) == {"upper", "lower", "argmax", "boxes", "converged", "undefined"}
    assert r["converged"] and not r["undefined"]
    assert r["upper"] >= 1.0  # the true maximum, at x = 0.31372, θ = 1
    assert r["upper"] - 1.0 <= 1e-3
    assert r["lower"] <= 1.0 and r["upper"] - r["lower"] <= 1e-3 * abs(r["lower"])
    assert isinstance(r["boxes"], int) and r["boxes"] > 0
    assert r["argmax"].shape == (2,)
    assert abs(r["argmax"][0] - PEAK) < 1e-7 and r["argmax"][1] > 0.998
    assert p.evaluate(r["argmax"][None, :])[0, 0] >= r["lower"]


def test_a_spent_budget_returns_a_valid_bound():
    p = _program([F_PEAK], [x, theta])
    r = p.maximize(0, np.array([-1.0, 0.0]), np.array([1.0, 1.0]), mode="max", max_boxes=40)
    assert not r["converged"] and r["boxes"] <= 40
    assert r["upper"] >= 1.0


def test_interior_maximum_and_modes():
    f = sp.sin(x) * sp.cos(y)
    p = _program([f, sp.diff(f, x), sp.diff(f, y)], [x, y])
    lo, hi = np.array([0.0, -1.0]), np.array([3.0, 1.0])
    for gradient in (None, [(0, 1), (1, 2)]):
        r = p.maximize(0, lo, hi, mode="max", gradient=gradient)
        assert r["converged"] and 1.0 <= r["upper"] <= 1.001
        assert abs(r["argmax"][0] - math.pi / 2) < 0.05 and abs(r["argmax"][1]) < 0.05
        r = p.maximize(0, lo, hi, mode="abs", gradient=gradient)
        assert r["converged"] and 1.0 <= r["upper"] <= 1.001
        r = p.maximize(0, lo, hi, mode="min", gradient=gradient, abs_tol=1e-9)  # max(−f) = 0 at x = 0
        assert r["converged"] and 0.0 <= r["upper"] <= 1e-9


def test_known_interior_maximum_value():
    # f = 2 − (x − 0.3)² − 3 (y + 0.2)² + x y has its maximum where ∇f = 0:
    # −2(x − 0.3) + y = 0, −6(y + 0.2) + x = 0 → x = 0.3 + y/2, y = (x − 1.2)/6.
    f = 2 - (x - 0.3) ** 2 - 3 * (y + 0.2) ** 2 + x * y
    ys = (0.3 - 1.2) / 5.5
    xs = 0.3 + ys / 2
    want = float(f.subs({x: xs, y: ys}))
    p = _program([f, sp.diff(f, x), sp.diff(f, y)], [x, y])
    # The natural extension converges linearly in the box width, the mean-value form
    # quadratically: 1e-4 without the gradient, 1e-9 with it, in a few thousand boxes at most.
    for gradient, tol in ((None, 1e-4), ([(0, 1), (1, 2)], 1e-9)):
        r = p.maximize(0, np.array([-1.0, -1.0]), np.array([1.0, 1.0]), mode="max", gradient=gradient, rel_tol=tol)
        assert r["converged"] and r["boxes"] < 10_000
        assert want <= r["upper"] <= want * (1 + tol) + 1e-15
        assert np.allclose(r["argmax"], [xs, ys], atol=1e-2)


def test_upper_bound_is_above_the_best_of_many_samples():
    rng = np.random.default_rng(7)
    for trial in range(6):
        a, b, c, d, e = rng.uniform(-3, 3, size=5)
        f = a * sp.sin(b * x + c * y) + d * sp.exp(-abs(e) * 50 * (x - 0.2) ** 2) + x * y**3
        p = _program([f], [x, y])
        lo, hi = np.array([-1.0, -1.5]), np.array([1.5, 1.0])
        pts = lo + (hi - lo) * rng.uniform(size=(100_000, 2))
        vals = p.evaluate(pts)[:, 0]
        for mode, g in (("max", vals), ("min", -vals), ("abs", np.abs(vals))):
            r = p.maximize(0, lo, hi, mode=mode, abs_tol=1e-12)
            assert r["upper"] >= g.max(), (trial, mode, r, g.max())
            assert r["lower"] <= r["upper"]


def test_fixed_slots_and_undefined_results():
    p = _program([1 / x, theta * x**2, 2 * theta * x], [x, theta])
    r = p.maximize(0, np.array([-1.0, 0.0]), np.array([1.0, 0.0]), max_boxes=1000)
    assert r["undefined"] and r["upper"] == math.inf and not r["converged"]
    # θ is fixed (lo == hi): it needs no gradient entry and stays at its value.
    for gradient in (None, [(0, 2)]):
        r = p.maximize(1, np.array([-1.0, 2.0]), np.array([1.0, 2.0]), mode="max", gradient=gradient)
        assert r["converged"] and 2.0 <= r["upper"] <= 2.002 and r["argmax"][1] == 2.0


def test_maximize_rejects_bad_arguments():
    p = _program([F_PEAK, sp.diff(F_PEAK, x), sp.diff(F_PEAK, theta)], [x, theta])
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 1.0])
    with pytest.raises(InvalidInput, match="mode"):
        p.maximize(0, lo, hi, mode="largest")
    with pytest.raises(InvalidInput, match="output index 3"):
        p.maximize(3, lo, hi)
    with pytest.raises(InvalidInput, match="shape"):
        p.maximize(0, lo[:1], hi)
    with pytest.raises(InvalidInput, match="lo = 1"):
        p.maximize(0, np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    with pytest.raises(InvalidInput, match="finite"):
        p.maximize(0, np.array([-math.inf, 0.0]), hi)
    with pytest.raises(InvalidInput, match="no entry for slot 1"):
        p.maximize(0, lo, hi, gradient=[(0, 1)])
    with pytest.raises(InvalidInput, match="output 7"):
        p.maximize(0, lo, hi, gradient=[(0, 1), (1, 7)])
    with pytest.raises(InvalidInput, match="max_boxes"):
        p.maximize(0, lo, hi, max_boxes=0)
    with pytest.raises(InvalidInput, match="tol"):
        p.maximize(0, lo, hi, rel_tol=-1.0)
    with pytest.raises(TypeError):
        p.maximize(0, lo, hi, gradient="x")


def test_maximize_is_deterministic():
    p = _program([F_PEAK], [x, theta])
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 1.0])
    a = p.maximize(0, lo, hi)
    b = p.maximize(0, lo, hi)
    assert a["upper"] == b["upper"] and a["lower"] == b["lower"] and a["boxes"] == b["boxes"]
    assert np.array_equal(a["argmax"], b["argmax"])
