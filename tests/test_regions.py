"""Tests of mgap_jax/core/regions.py (Regions Of Interest, Lampton 2009 Ch. III.C-D, SPEC 3).

References are independent of the module: boxes worked by hand, SciPy's ``fclusterdata`` and
``fcluster`` for the clustering, affine functions (which multilinear interpolation reproduces)
for the carry-over, and the airfoil region the dissertation prints.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.cluster.hierarchy import fcluster, fclusterdata, linkage

from mgap_jax.core.grids import Grid
from mgap_jax.core.regions import (
    Region,
    box_contains,
    carry_over,
    cluster_pseudo_goals,
    refine,
    roi_box,
    shared_vertex_count,
)


def canonical(labels) -> np.ndarray:
    """Relabel a partition 0..k-1 in order of first appearance (written independently)."""
    seen: dict[int, int] = {}
    return np.array([seen.setdefault(int(v), len(seen)) for v in labels], dtype=np.int64)


def block(rows: range, cols: range) -> np.ndarray:
    return np.array([(r, c) for r in rows for c in cols], dtype=np.int64)


def mask_of(grid: Grid, coords: np.ndarray) -> np.ndarray:
    mask = np.zeros(grid.size, dtype=bool)
    mask[grid.ravel(coords)] = True
    return mask


# ------------------------------------------------------------------------------------ roi_box


@pytest.mark.parametrize(
    ("coords", "shape", "lo", "hi"),
    [
        # interior: bounding box [3..5] x [4..4], one spacing of padding on every side
        ([[3, 4], [5, 4]], (10, 10), (2, 3), (6, 5)),
        # at the lower corner: padding clipped to 0
        ([[0, 0], [1, 0]], (5, 6), (0, 0), (2, 1)),
        # at the upper corner: padding clipped to shape - 1
        ([[4, 5]], (5, 6), (3, 4), (4, 5)),
        # spanning a whole axis: clipped on both ends of it
        ([[0, 2], [6, 2], [3, 3]], (7, 9), (0, 1), (6, 4)),
        # 1-D and 3-D
        ([[2], [4]], (8,), (1,), (5,)),
        ([[0, 3, 7]], (4, 5, 8), (0, 2, 6), (1, 4, 7)),
    ],
)
def test_roi_box_pads_by_one_spacing_and_clips(coords, shape, lo, hi):
    got_lo, got_hi = roi_box(np.array(coords), shape)
    assert tuple(got_lo) == lo
    assert tuple(got_hi) == hi


def test_roi_box_rejects_empty_and_outside():
    with pytest.raises(ValueError, match="index_coords"):
        roi_box(np.zeros((0, 2), dtype=int), (4, 4))
    with pytest.raises(ValueError, match="index_coords"):
        roi_box(np.array([[4, 0]]), (4, 4))


def test_refine_box_in_physical_units_hand_worked():
    # x: 0..4 step 1 (5 vertices), y: 10..12 step 0.5 (5 vertices)
    parent = Grid.make((0.0, 10.0), (4.0, 12.0), (1.0, 0.5))
    # a corner cluster at x=4 (index 4), y=10 and 10.5 (indices 0, 1)
    (region,) = refine(parent, mask_of(parent, np.array([[4, 0], [4, 1]])), 0.5)
    assert region.parent_box == ((3, 0), (4, 2))
    assert region.grid.lower == (3.0, 10.0)
    assert region.grid.upper == (4.0, 11.0)
    assert region.grid.spacing == (0.5, 0.25)
    assert region.grid.shape == (3, 5)


# --------------------------------------------------------------------------------- clustering


TWO_APART = np.vstack([block(range(3), range(3)), block(range(3), range(6, 9))])  # gap of 4
TWO_TOUCHING = np.vstack([block(range(3), range(3)), block(range(3), range(3, 6))])


@pytest.mark.parametrize(("method", "cutoff"), [("inconsistent", 1.0), ("distance", 1.5)])
def test_separated_clusters_give_two_rois_touching_give_one(method, cutoff):
    parent = Grid.make((0.0, 0.0), (10.0, 10.0), (1.0, 1.0))
    apart = refine(parent, mask_of(parent, TWO_APART), 0.5, method=method, cutoff=cutoff)
    assert len(apart) == 2
    assert [r.parent_box for r in apart] == [((0, 0), (3, 3)), ((0, 5), (3, 9))]
    touching = refine(parent, mask_of(parent, TWO_TOUCHING), 0.5, method=method, cutoff=cutoff)
    assert len(touching) == 1
    assert touching[0].parent_box == ((0, 0), (3, 6))
    assert touching[0].pseudo_goals.size == 18


def test_distance_method_connectivity():
    diagonal = np.vstack([block(range(3), range(3)), block(range(3, 6), range(3, 6))])
    # cutoff 1.5 is 8-connectivity (the blocks touch at a corner), 1.0 is 4-connectivity
    assert canonical(cluster_pseudo_goals(diagonal, method="distance", cutoff=1.5)).max() == 0
    labels = cluster_pseudo_goals(diagonal, method="distance", cutoff=1.0)
    np.testing.assert_array_equal(labels, [0] * 9 + [1] * 9)
    # a lone point two spacings away stays on its own
    lone = np.vstack([block(range(3), range(3)), [[1, 5]]])
    np.testing.assert_array_equal(
        cluster_pseudo_goals(lone, method="distance", cutoff=1.5), [0] * 9 + [1]
    )


def test_inconsistent_regular_grid_behaviour_documented():
    # Two 3x3 blocks: the joining link has inconsistency 2/sqrt(3) whatever the gap.
    threshold = 2 / math.sqrt(3)
    for gap in (2, 5, 20):
        pts = np.vstack([block(range(3), range(3)), block(range(3), range(2 + gap, 5 + gap))])
        below = cluster_pseudo_goals(pts, cutoff=threshold - 1e-6)
        above = cluster_pseudo_goals(pts, cutoff=threshold + 1e-6)
        assert below.max() == 1 and above.max() == 0
    # A lone point joins the block with inconsistency 1/sqrt(2), however far it is.
    lone = np.vstack([block(range(3), range(3)), [[1, 30]]])
    assert cluster_pseudo_goals(lone, cutoff=1.0).max() == 0
    assert cluster_pseudo_goals(lone, cutoff=1 / math.sqrt(2) - 1e-6).max() == 1


def random_blobs(rng: np.random.Generator, shape: tuple[int, ...], n_blobs: int) -> np.ndarray:
    """Distinct integer grid points around a few random centres."""
    centres = rng.integers(0, shape, size=(n_blobs, len(shape)))
    pts = [
        np.clip(c + rng.integers(-2, 3, size=(12, len(shape))), 0, np.array(shape) - 1)
        for c in centres
    ]
    return np.unique(np.vstack(pts), axis=0)


@pytest.mark.parametrize("seed", range(6))
def test_inconsistent_matches_fclusterdata(seed):
    rng = np.random.default_rng(seed)
    shape = (30, 25) if seed % 2 == 0 else (15, 12, 10)
    ndim = len(shape)
    idx = random_blobs(rng, shape, n_blobs=3 + seed % 3)
    # physical coordinates on an anisotropic grid; spacings are powers of two so that scaling
    # back by the spacing gives the grid coordinates exactly
    lower = rng.uniform(-5, 5, size=ndim).round(0)
    spacing = np.array([0.25, 4.0, 0.5][:ndim])
    phys = lower + idx * spacing
    scaled = (phys - lower) / spacing
    np.testing.assert_array_equal(scaled, idx)
    n_clusters = []
    for cutoff, depth in [(0.5, 2), (0.8, 2), (1.0, 2), (1.1, 2), (1.0, 3), (0.9, 1)]:
        ref = fclusterdata(scaled, t=cutoff, criterion="inconsistent", method="single", depth=depth)
        got = cluster_pseudo_goals(idx, cutoff=cutoff, depth=depth)
        np.testing.assert_array_equal(got, canonical(ref))
        n_clusters.append(got.max() + 1)
    assert max(n_clusters) > 1  # the comparison is not vacuous
    # continuous points (no tied distances)
    pts = rng.normal(size=(40, ndim)) * 3 + rng.integers(0, 3, size=(40, 1)) * 10
    for cutoff in (0.7, 1.0, 1.15):
        ref = fclusterdata(pts, t=cutoff, criterion="inconsistent", method="single", depth=2)
        np.testing.assert_array_equal(cluster_pseudo_goals(pts, cutoff=cutoff), canonical(ref))


@pytest.mark.parametrize("seed", range(4))
def test_distance_matches_single_linkage_cut(seed):
    rng = np.random.default_rng(100 + seed)
    idx = random_blobs(rng, (40, 40), n_blobs=5)
    for cutoff in (1.0, 1.5, 2.0, 3.5):
        ref = fcluster(linkage(idx.astype(float), method="single"), t=cutoff, criterion="distance")
        got = cluster_pseudo_goals(idx, method="distance", cutoff=cutoff)
        np.testing.assert_array_equal(got, canonical(ref))


def test_scaling_by_spacing_matters():
    # Parent: x 0..20 step 1 (one unit), y 0..0.02 step 0.001 (another unit).
    parent = Grid.make((0.0, 0.0), (20.0, 0.02), (1.0, 0.001))
    idx = np.vstack([block(range(3), range(3)), block(range(3), range(10, 13))])
    phys = np.asarray(parent.lower) + idx * np.asarray(parent.spacing)
    on_grid = canonical(
        fclusterdata(idx.astype(float), t=1.0, criterion="inconsistent", method="single", depth=2)
    )
    raw = canonical(fclusterdata(phys, t=1.0, criterion="inconsistent", method="single", depth=2))
    np.testing.assert_array_equal(on_grid, [0] * 9 + [1] * 9)
    assert not np.array_equal(raw, on_grid)  # in raw units the columns, not the blocks, group
    regions = refine(parent, mask_of(parent, idx), 0.5)
    assert [r.parent_box for r in regions] == [((0, 0), (3, 3)), ((0, 9), (3, 13))]


def test_degenerate_inputs_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for method in ("inconsistent", "distance"):
            empty = cluster_pseudo_goals(np.zeros((0, 2), dtype=int), method=method)
            assert empty.shape == (0,)
            np.testing.assert_array_equal(
                cluster_pseudo_goals(np.array([[3, 4]]), method=method), [0]
            )
            same = np.tile([[2, 2]], (5, 1))
            np.testing.assert_array_equal(cluster_pseudo_goals(same, method=method), [0] * 5)
            pair = np.array([[0, 0], [0, 1]])
            np.testing.assert_array_equal(cluster_pseudo_goals(pair, method=method), [0, 0])
        parent = Grid.make((0.0,), (4.0,), (1.0,))
        assert refine(parent, np.zeros(parent.size, dtype=bool), 0.5) == []


def test_bad_clustering_arguments():
    pts = block(range(2), range(2))
    with pytest.raises(ValueError, match="method"):
        cluster_pseudo_goals(pts, method="ward")
    with pytest.raises(ValueError, match="depth"):
        cluster_pseudo_goals(pts, depth=0)
    with pytest.raises(ValueError, match="index_coords"):
        cluster_pseudo_goals(np.arange(4))


# ----------------------------------------------------------------------------- child grids


def test_child_grids_lie_on_the_parent_grid():
    parent = Grid.make((-1.0, 0.0, 5.0), (2.0, 2.0, 9.0), (0.5, 0.25, 1.0))
    rng = np.random.default_rng(7)
    mask = np.zeros(parent.size, dtype=bool)
    mask[rng.choice(parent.size, size=12, replace=False)] = True
    for gf in (1.0, 0.5, 0.25, 0.1):
        regions = refine(parent, mask, gf, method="distance", cutoff=1.5)
        assert regions
        firsts = [int(r.pseudo_goals[0]) for r in regions]
        assert firsts == sorted(firsts) and len(set(firsts)) == len(firsts)
        np.testing.assert_array_equal(
            np.sort(np.concatenate([r.pseudo_goals for r in regions])), np.flatnonzero(mask)
        )
        for r in regions:
            assert isinstance(r, Region)
            child = r.grid
            lo, hi = r.parent_box
            for i in range(parent.ndim):
                # corners are parent vertices, bit for bit
                assert child.lower[i] == parent.axis_values(i)[lo[i]]
                assert child.upper[i] == parent.axis_values(i)[hi[i]]
                assert child.spacing[i] == pytest.approx(gf * parent.spacing[i], rel=1e-12)
            assert box_contains(parent, child)
            # each pseudo-goal lies inside its region
            goals = parent.coordinates(r.pseudo_goals)
            assert np.all(child.contains(goals))
            # every parent vertex inside the child box is a child vertex
            pv = parent.vertices()
            inside = pv[child.contains(pv)]
            snapped = child.vertices()[child.nearest_index(inside)]
            np.testing.assert_allclose(snapped, inside, rtol=0, atol=1e-12)
            assert shared_vertex_count(child, parent.spacing) == len(inside)


def test_box_contains():
    outer = Grid.make((0.0, 0.0), (4.0, 4.0), (1.0, 1.0))
    assert box_contains(outer, outer)
    assert box_contains(outer, Grid.make((1.0, 0.0), (2.0, 4.0), (0.5, 0.5)))
    assert not box_contains(outer, Grid.make((1.0, -1.0), (2.0, 4.0), (0.5, 0.5)))
    assert not box_contains(outer, Grid.make((1.0, 0.0), (4.5, 4.0), (0.5, 0.5)))
    assert not box_contains(outer, Grid.make((1.0,), (2.0,), (0.5,)))


@pytest.mark.parametrize("gf", [0.3, 0.4, 0.15, 0.0, -0.5, 2.0])
def test_non_integer_refinement_ratio_raises(gf):
    parent = Grid.make((0.0,), (4.0,), (1.0,))
    mask = np.zeros(parent.size, dtype=bool)
    mask[2] = True
    with pytest.raises(ValueError, match="gf"):
        refine(parent, mask, gf)


def test_gf_message():
    parent = Grid.make((0.0,), (4.0,), (1.0,))
    with pytest.raises(ValueError) as err:
        refine(parent, np.ones(parent.size, dtype=bool), 0.3)
    assert str(err.value) == "gf: expected 1/gf to be an integer, got gf = 0.3"


def test_goal_mask_shape_checked():
    parent = Grid.make((0.0,), (4.0,), (1.0,))
    with pytest.raises(ValueError, match="goal_mask"):
        refine(parent, np.ones(3, dtype=bool), 0.5)


# ------------------------------------------------------------------------------- carry-over


PARENTS = {
    1: Grid.make((-2.0,), (3.0,), (0.5,)),
    2: Grid.make((10.0, 0.0), (18.0, 5.0), (0.5, 0.5)),
    3: Grid.make((0.0, -1.0, 2.0), (2.0, 1.0, 3.0), (0.5, 0.25, 0.5)),
}


def affine_table(points: np.ndarray, coef: np.ndarray, const: np.ndarray) -> np.ndarray:
    """``(..., n_points, A)`` values ``const[..., a] + points @ coef[..., :, a]``."""
    return const[..., None, :] + np.einsum("pn,...na->...pa", points, coef)


@pytest.mark.parametrize("ndim", [1, 2, 3])
@pytest.mark.parametrize("gf", [0.5, 0.2])
def test_carry_over_copies_shared_and_reproduces_affine(ndim, gf):
    parent = PARENTS[ndim]
    rng = np.random.default_rng(ndim)
    coords = parent.unravel(rng.choice(parent.size, size=2, replace=False))
    lo, hi = roi_box(coords, parent.shape)
    (region,) = refine(parent, mask_of(parent, coords), gf, method="distance", cutoff=1e6)
    assert region.parent_box == (tuple(lo), tuple(hi))
    child = region.grid
    n = round(1 / gf)
    n_actions = 2 * ndim
    batch = 3

    # shared vertices: exact copies of random values
    values = rng.normal(size=(batch, parent.size, n_actions))
    out = carry_over(parent, values, child)
    assert out.shape == (batch, child.size, n_actions)
    assert out.dtype == np.float64
    cidx = child.unravel(np.arange(child.size))
    shared = np.all(cidx % n == 0, axis=1)
    pflat = parent.ravel(lo + cidx[shared] // n)
    assert np.array_equal(out[:, shared], values[:, pflat])
    assert shared.sum() == shared_vertex_count(child, parent.spacing)

    # affine values: reproduced everywhere
    coef = rng.normal(size=(batch, ndim, n_actions))
    const = rng.normal(size=(batch, n_actions))
    parent_table = affine_table(parent.vertices(), coef, const)
    expected = affine_table(child.vertices(), coef, const)
    np.testing.assert_allclose(
        carry_over(parent, parent_table, child), expected, rtol=0, atol=1e-12
    )
    # without a batch axis
    np.testing.assert_allclose(
        carry_over(parent, parent_table[0], child), expected[0], rtol=0, atol=1e-12
    )


def test_carry_over_off_grid_child_and_float32():
    parent = PARENTS[2]
    # a child whose corners are not parent vertices still interpolates affine data exactly
    child = Grid.make((10.3, 1.1), (17.7, 4.9), (0.1, 0.2))
    coef = np.array([[1.5, -2.0, 0.25, 3.0], [0.5, 4.0, -1.0, 0.0]])
    const = np.array([0.1, -0.2, 7.0, 1.0])
    table = affine_table(parent.vertices(), coef, const)
    np.testing.assert_allclose(
        carry_over(parent, table, child),
        affine_table(child.vertices(), coef, const),
        rtol=0,
        atol=1e-12,
    )
    # float32 in, float32 out; shared vertices still copied exactly
    table32 = np.random.default_rng(0).normal(size=(2, parent.size, 4)).astype(np.float32)
    fine = Grid.make((10.0, 2.0), (18.0, 3.0), (0.1, 0.1))
    out = carry_over(parent, table32, fine)
    assert out.dtype == np.float32
    cidx = fine.unravel(np.arange(fine.size))
    shared = np.all(cidx % 5 == 0, axis=1)
    pflat = parent.ravel(np.array([0, 4]) + cidx[shared] // 5)
    assert np.array_equal(out[:, shared], table32[:, pflat])


def test_carry_over_inf_at_unused_corner_stays_out_of_copies():
    parent = Grid.make((0.0,), (2.0,), (1.0,))
    child = Grid.make((0.0,), (1.0,), (0.5,))
    values = np.array([[1.0], [2.0], [-np.inf]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = carry_over(parent, values, child)
    np.testing.assert_array_equal(out, [[1.0], [1.5], [2.0]])


def test_carry_over_rejects_child_outside_and_bad_shapes():
    parent = PARENTS[2]
    values = np.zeros((parent.size, 4))
    with pytest.raises(ValueError, match="child"):
        carry_over(parent, values, Grid.make((9.5, 0.0), (12.0, 1.0), (0.1, 0.1)))
    with pytest.raises(ValueError, match="child"):
        carry_over(parent, values, Grid.make((10.0, 4.0), (12.0, 5.5), (0.1, 0.1)))
    with pytest.raises(ValueError, match="parent_values"):
        carry_over(parent, values[:-1], Grid.make((10.0, 0.0), (12.0, 1.0), (0.1, 0.1)))


# ---------------------------------------------------------------------------------- airfoil


def test_airfoil_level_two_region():
    # thickness 10..18 % step 0.5 x camber 0..5 % step 0.5; pseudo-goals at camber 2.5 %
    parent = Grid.make((10.0, 0.0), (18.0, 5.0), (0.5, 0.5))
    assert parent.shape == (17, 11)
    pts = parent.vertices()
    mask = np.isclose(pts[:, 1], 2.5)
    assert mask.sum() == 17
    for method, cutoff in [("inconsistent", 1.0), ("distance", 1.5)]:
        (region,) = refine(parent, mask, 0.2, method=method, cutoff=cutoff)
        assert region.grid.lower == pytest.approx((10.0, 2.0), abs=1e-12)
        assert region.grid.upper == pytest.approx((18.0, 3.0), abs=1e-12)
        assert region.grid.spacing == pytest.approx((0.1, 0.1), rel=1e-12)
        assert region.parent_box == ((0, 4), (16, 6))
        np.testing.assert_array_equal(region.pseudo_goals, np.flatnonzero(mask))
        assert shared_vertex_count(region.grid, parent.spacing) == 17 * 3
