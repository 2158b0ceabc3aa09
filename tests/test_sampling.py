"""Samplers of robustiol.sampling: reproducibility, the defining property of each design, boxes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from robustiol.errors import InvalidInput
from robustiol.sampling import SAMPLERS, Box, as_box, sample_box, sample_unit, scaled_box

BOX = Box([1.0, -2.0, 100.0], [3.0, 2.0, 1e6], ["a", "b", "c"])


@pytest.mark.parametrize("method", ["uniform", "lhs", "sobol"])
def test_random_samplers_reproduce_and_depend_on_the_seed(method):
    a = sample_box(BOX, 64, method, seed=7)
    b = sample_box(BOX, 64, method, seed=7)
    c = sample_box(BOX, 64, method, seed=8)
    assert a.shape == (64, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert BOX.contains(a).all()


def test_uniform_matches_numpy_generator():
    u = sample_unit(10, 2, "uniform", seed=np.random.SeedSequence(3))
    np.testing.assert_array_equal(u, np.random.default_rng(np.random.SeedSequence(3)).random((10, 2)))


def test_lhs_puts_one_point_in_each_stratum():
    n = 50
    u = sample_unit(n, 4, "lhs", seed=1)
    for j in range(4):
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * n)), np.arange(n))


def test_sobol_power_of_two_is_balanced():
    """Scrambled Sobol' with n = 2^k: every 1-D projection has one point per interval [i/n, (i+1)/n)."""
    n = 128
    u = sample_unit(n, 3, "sobol", seed=5)
    for j in range(3):
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * n)), np.arange(n))


def test_sobol_any_n_without_warning():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert sample_unit(10, 2, "sobol", seed=0).shape == (10, 2)


def test_grid_and_vertices():
    g = sample_box(BOX, 3, "grid")
    assert g.shape == (27, 3)
    assert len({tuple(r) for r in g}) == 27
    np.testing.assert_array_equal(np.unique(g[:, 0]), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(np.unique(g[:, 2]), [100.0, 100.0 + (1e6 - 100.0) / 2, 1e6])
    v = sample_box(BOX, None, "vertices")
    corners = {tuple(c) for c in itertools.product(*zip(BOX.low, BOX.high))}
    assert v.shape == (8, 3) and {tuple(r) for r in v} == corners
    assert sample_box(BOX, 8, "vertices").shape == (8, 3)
    np.testing.assert_array_equal(sample_box(BOX, 1, "grid"), [[2.0, 0.0, (100.0 + 1e6) / 2]])


def test_endpoints_and_fixed_coordinates_are_exact():
    box = Box([0.1, 5.0], [0.7, 5.0], ["p", "q"])
    v = sample_box(box, None, "vertices")
    assert set(v[:, 0]) == {0.1, 0.7}  # not 0.1 + 1.0 * 0.6 = 0.7000000000000001
    assert (sample_box(box, 100, "uniform")[:, 1] == 5.0).all()


def test_as_box_forms():
    names = ["a", "b"]
    ref = Box([0.0, 1.0], [2.0, 3.0], names)
    assert as_box({"b": (1, 3), "a": (0, 2)}, names) == ref
    assert as_box([[0, 2], [1, 3]], names) == ref
    # (low, high) of length-d arrays; a 2×2 array is always read as one row per coordinate.
    assert as_box(([0, 1, 5], [2, 3, 6]), ["a", "b", "c"]) == Box([0, 1, 5], [2, 3, 6], ["a", "b", "c"])
    assert as_box(ref, names) == ref
    assert as_box((4.0, 5.0), ["z"]) == Box([4.0], [5.0], ["z"])
    assert ref.to_dict() == {"a": [0.0, 2.0], "b": [1.0, 3.0]}
    assert "a=[0, 2]" in repr(ref)


@pytest.mark.parametrize(
    "box,match",
    [
        ({"a": (2.0, 1.0), "b": (0, 1)}, r"low > high \(a: low 2.0 > high 1.0\)"),
        ({"a": (0, 1)}, r"missing \['b'\]"),
        ({"a": (0, 1), "b": (0, 1), "c": (0, 1)}, r"unknown \['c'\]"),
        ({"a": (0, np.inf), "b": (0, 1)}, "non-finite bounds for \\['a'\\]"),
        ({"a": 3.0, "b": (0, 1)}, r"box\['a'\] must be a \(low, high\) pair"),
        ([[0, 1, 2]], r"shape \(2, 2\)"),
        (None, "box is required"),
    ],
)
def test_bad_boxes(box, match):
    with pytest.raises(InvalidInput, match=match):
        as_box(box, ["a", "b"])


@pytest.mark.parametrize("n", [0, -3, 2.5, True, "10"])
def test_bad_n(n):
    with pytest.raises(InvalidInput, match="n must be a positive integer"):
        sample_unit(n, 2, "uniform")


def test_bad_sampler_and_vertices_count():
    with pytest.raises(InvalidInput, match=r"unknown sampler 'halton'.*uniform"):
        sample_unit(10, 2, "halton")
    with pytest.raises(InvalidInput, match=r"2\*\*2 = 4 samples; got n = 5"):
        sample_unit(5, 2, "vertices")
    with pytest.raises(InvalidInput, match="needs n"):
        sample_unit(None, 2, "lhs")
    assert set(SAMPLERS) == {"uniform", "lhs", "sobol", "grid", "vertices"}


def test_scaled_box():
    box = Box([1.0, 10.0], [3.0, 20.0], ["a", "b"])
    nominal = [2.5, 12.0]
    assert scaled_box(box, nominal, 1.0) == box
    s0 = scaled_box(box, nominal, 0.0)
    np.testing.assert_array_equal(s0.low, nominal)
    np.testing.assert_array_equal(s0.high, nominal)
    half = scaled_box(box, nominal, 0.5)
    np.testing.assert_allclose(half.low, [1.75, 11.0])
    np.testing.assert_allclose(half.high, [2.75, 16.0])
    with pytest.raises(InvalidInput, match="outside"):
        scaled_box(box, [0.0, 12.0], 0.5)
    with pytest.raises(InvalidInput, match="≥ 0"):
        scaled_box(box, nominal, -1.0)
