"""Grids and the dimensionality counts of Eq. 3.7-3.12, on hand-worked cases and the
dissertation's published single-resolution counts."""

import numpy as np
import pytest

from mgap_jax.core.grids import (
    Grid,
    axis_points,
    multi_resolution_vertex_count,
    pair_count,
    single_resolution_vertex_count,
    spans,
    vertex_count,
)


def test_eq_3_7_and_3_8_by_hand():
    # 2 x 1 box at spacing (1, 0.5): 3 x 3 vertices, 4 actions each.
    assert vertex_count((2.0, 1.0), (1.0, 0.5)) == 9
    assert pair_count((2.0, 1.0), (1.0, 0.5)) == 36
    # 3-D: 2 x 2 x 2 at 1 -> 27 vertices, 6 actions.
    assert pair_count((2.0, 2.0, 2.0), (1.0, 1.0, 1.0)) == 162


def test_eq_3_9_by_hand():
    # Level 1: [0, 4]^2 at 1 (25 vertices); level 2: [1, 3]^2 at 0.5 (25 vertices), which shares
    # the 9 vertices of [1, 3]^2 at spacing 1 with level 1: 25 + 25 - 9 = 41.
    regions = [((4.0, 4.0), (1.0, 1.0)), ((2.0, 2.0), (0.5, 0.5))]
    shared = [((2.0, 2.0), (1.0, 1.0))]
    assert multi_resolution_vertex_count(regions, shared) == 41
    # Eq. 3.11: the whole space at the finest spacing: 9 x 9.
    assert single_resolution_vertex_count((4.0, 4.0), (0.5, 0.5)) == 81


@pytest.mark.parametrize(
    ("lengths", "finest", "published"),
    [
        ((8.0, 5.0), (0.02, 0.02), 100_651),  # airfoil: thickness 10-18 x camber 0-5 (%)
        ((1000.0, 1000.0), (2.0, 2.0), 251_001),  # 2-D thermal: 50 m x 0.2^2
        ((1000.0, 1000.0, 900.0), (25.0, 25.0, 25.0), 62_197),  # 3-D thermal: 100 m x 0.5^2
    ],
)
def test_dissertation_single_resolution_counts(lengths, finest, published):
    assert single_resolution_vertex_count(lengths, finest) == published


def test_spacing_must_divide_the_range():
    with pytest.raises(ValueError, match="spacing"):
        axis_points(1.0, 0.3)
    with pytest.raises(ValueError, match=r"spacing\[1\]"):
        Grid.make((0, 0), (1, 1), (0.5, 0.3))
    with pytest.raises(ValueError, match="positive"):
        axis_points(1.0, 0.0)


def test_index_coordinate_round_trip():
    grid = Grid.make((10.0, 0.0, -1.0), (18.0, 5.0, 1.0), (0.5, 0.25, 1.0))
    assert grid.shape == (17, 21, 3)
    index = np.arange(grid.size)
    np.testing.assert_array_equal(grid.ravel(grid.unravel(index)), index)
    vertices = grid.vertices()
    np.testing.assert_allclose(grid.coordinates(index), vertices)
    np.testing.assert_array_equal(grid.nearest_index(vertices + 0.1), index)
    # C order: the last axis varies fastest, so its stride is 1.
    assert grid.strides == (63, 3, 1)
    np.testing.assert_allclose(vertices[1] - vertices[0], [0.0, 0.0, 1.0])


def test_spans_join_neighbouring_grid_values_only():
    values = [0.0, 0.5, 1.0, 1.5, 2.0, 0.5]
    mask = [True, True, False, True, True, True]
    assert spans(values, mask, 0.5) == [[0.0, 0.5], [1.5, 2.0]]
    assert spans(values, [False] * 6, 0.5) == []
