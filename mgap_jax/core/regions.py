"""Regions Of Interest for multi-resolution discretization (AAG), Lampton (2009), Ch. III.C-D.

When level ``j`` has converged, the vertices whose metric satisfies the goal at the current goal
range (the *pseudo-goals*) are grouped into Regions Of Interest (ROIs); each ROI is
rediscretized at the finer spacing ``h^{j+1} = gf * h^j`` and learning goes on inside it,
starting from the coarse level's action values (Ch. VIII.2.b).

Everything here runs on the host (NumPy + SciPy). The project's decisions (``SPEC.md``,
section 3) that this module implements:

* pseudo-goals are clustered by single-linkage hierarchical clustering on the Euclidean
  distance of their coordinates *scaled by the level spacing*, i.e. on integer grid
  coordinates, so that axes with different units weigh alike (:func:`cluster_pseudo_goals`);
* an ROI is the bounding box of its cluster padded by one coarse spacing on every side and
  clipped to the parent region (:func:`roi_box`);
* ``1 / gf`` is an integer, so every coarse vertex inside an ROI is also a fine vertex, and the
  fine level starts from the coarse action values, copied at those shared vertices and
  multilinearly interpolated between them (:func:`carry_over`).

References
----------
A. K. Lampton, *Discretization and Approximation Methods for Reinforcement Learning of Highly
Reconfigurable Systems*, PhD dissertation, Texas A&M University, 2009: Ch. III.C
(multi-resolution discretization, Eq. 3.9-3.12), Ch. III.D (multiple goal regions, clustering,
Eq. 3.13-3.14), Ch. VIII.2.b (knowledge carried between levels).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, inconsistent, linkage
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from mgap_jax.core import limits
from mgap_jax.core.grids import Grid, vertex_count

__all__ = [
    "CLUSTER_METHODS",
    "Region",
    "box_contains",
    "carry_over",
    "cluster_pseudo_goals",
    "refine",
    "roi_box",
    "shared_vertex_count",
]

CLUSTER_METHODS = ("inconsistent", "distance")

# Tolerance on "1/gf is an integer".
_FACTOR_TOL = 1e-9
# Tolerance, in units of one parent spacing, for "a child vertex lies on a parent vertex" and for
# "a child vertex lies inside the parent box" (child coordinates come from decimal config values).
_INDEX_TOL = 1e-7


# --------------------------------------------------------------------------------- clustering


def _first_appearance_labels(labels: np.ndarray) -> np.ndarray:
    """Renumber arbitrary labels ``0..k-1`` in order of first appearance."""
    labels = np.asarray(labels)
    if labels.size == 0:
        return np.zeros(0, dtype=np.int64)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    # rank[u] = position of unique label u when uniques are sorted by first appearance.
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size, dtype=np.int64)
    return rank[inverse.ravel()]


def single_linkage(coords: np.ndarray) -> np.ndarray:
    """``scipy.cluster.hierarchy.linkage(pdist(coords), method="single")``, without the
    condensed distance matrix when it would not fit.

    The condensed matrix takes ``8 m (m - 1) / 2`` bytes (187 GiB for 224,000 pseudo-goals).
    While that is at most a quarter of :func:`mgap_jax.core.limits.ceiling`, SciPy computes it;
    beyond, the same algorithm (SciPy's ``mst_single_linkage``: Prim's minimum spanning tree
    from point 0, each step adding the nearest point not yet in the tree, the first such in
    index order on a tie; the steps stably sorted by distance and labelled by union-find) runs
    on one row of distances at a time, in ``O(m N)`` memory and ``O(m^2 N)`` time. The rows
    are the same Euclidean distances, so the linkage is the same."""
    coords = np.ascontiguousarray(coords, dtype=np.float64)
    m = coords.shape[0]
    if limits.pdist_bytes(m) <= limits.ceiling() / 4:
        return linkage(pdist(coords, metric="euclidean"), method="single")
    return _prim_single_linkage(coords)


def _prim_single_linkage(coords: np.ndarray) -> np.ndarray:
    """SciPy's ``mst_single_linkage`` with the distances computed row by row."""
    n = coords.shape[0]
    z = np.empty((n - 1, 4))
    index = np.arange(n)  # the points not yet in the tree (and x), in index order
    columns = [np.ascontiguousarray(coords[:, a]) for a in range(coords.shape[1])]
    nearest = np.full(n, np.inf)  # their distances to the tree
    merged = np.zeros(n, bool)
    x = 0  # a position in ``index``
    for k in range(n - 1):
        if k and k % 4096 == 0:  # drop the points already in the tree
            keep = ~merged
            keep[x] = True
            x = int(np.count_nonzero(keep[:x]))
            index, nearest, merged = index[keep], nearest[keep], merged[keep]
            columns = [c[keep] for c in columns]
        merged[x] = True
        d2 = (columns[0] - columns[0][x]) ** 2
        for c in columns[1:]:
            d2 += (c - c[x]) ** 2
        np.minimum(nearest, np.sqrt(d2), out=nearest)
        candidates = np.where(merged, np.inf, nearest)
        y = int(np.argmin(candidates))  # the first of the smallest, as SciPy's strict "<"
        z[k, 0], z[k, 1], z[k, 2] = index[x], index[y], candidates[y]
        x = y
    z = z[np.argsort(z[:, 2], kind="mergesort")]
    parent = np.arange(2 * n - 1)
    size = np.ones(2 * n - 1)

    def find(i: int) -> int:
        root = i
        while parent[root] != root:
            root = parent[root]
        while parent[i] != root:  # path compression
            parent[i], i = root, parent[i]
        return root

    for k in range(n - 1):
        a, b = find(int(z[k, 0])), find(int(z[k, 1]))
        z[k, 0], z[k, 1] = min(a, b), max(a, b)
        parent[a] = parent[b] = n + k
        size[n + k] = size[a] + size[b]
        z[k, 3] = size[n + k]
    return z


def cluster_pseudo_goals(
    index_coords: np.ndarray,
    *,
    method: str = "inconsistent",
    cutoff: float = 1.0,
    depth: int = 2,
) -> np.ndarray:
    """Group pseudo-goals into clusters, one per Region Of Interest (Lampton 2009, Ch. III.D).

    Single-linkage hierarchical clustering on the Euclidean distance (Eq. 3.13-3.14) of the
    pseudo-goals' *grid* coordinates. Grid coordinates are physical coordinates scaled by the
    level spacing, ``(x - lower) / h``, so axes with different units (per cent thickness and
    camber, metres) weigh alike (SPEC 3 decision).

    Parameters
    ----------
    index_coords : ndarray, shape (m, N)
        Coordinates of the ``m`` pseudo-goals on the parent grid, in units of the parent
        spacing: normally the integer coordinates ``Grid.unravel(flat_index)``. Non-integer
        values are accepted and clustered as they are.
    method : {"inconsistent", "distance"}, optional
        ``"inconsistent"`` (default): the dissertation's rule, MATLAB ``clusterdata`` with a
        cutoff, computed exactly as ``scipy.cluster.hierarchy.fclusterdata(index_coords,
        t=cutoff, criterion="inconsistent", method="single", depth=depth)``: a link is cut where
        its inconsistency coefficient (its length compared with the mean and standard deviation
        of the links up to ``depth`` levels below it) exceeds ``cutoff``.
        ``"distance"``: the clusters are the connected components of the graph joining
        pseudo-goals at most ``cutoff`` grid spacings apart (single linkage cut at height
        ``cutoff``, as ``fcluster(..., criterion="distance")``); ``cutoff = 1`` is
        4-connectivity on a 2-D grid, ``cutoff = 1.5`` 8-connectivity. The robust option; see
        Notes.
    cutoff : float, optional
        Inconsistency threshold (``"inconsistent"``) or linking distance in grid spacings
        (``"distance"``). Default 1.0.
    depth : int, optional
        Depth of the inconsistency computation (``"inconsistent"`` only), >= 1. Default 2, as
        SPEC 3 prescribes.

    Returns
    -------
    labels : ndarray of int64, shape (m,)
        Cluster label of every pseudo-goal, ``0..k-1`` numbered in order of first appearance
        (the first pseudo-goal is in cluster 0, the first one not in cluster 0 starts cluster
        1, and so on).

    Raises
    ------
    ValueError
        If ``index_coords`` is not a finite 2-D array, ``method`` is unknown, ``cutoff`` is not
        finite (or negative for ``"distance"``), or ``depth`` < 1.

    Notes
    -----
    ``m = 0`` gives an empty array and ``m = 1`` a single cluster without calling SciPy (its
    linkage needs two observations); identical points are at distance 0 and always share a
    cluster under both methods (all their inconsistency coefficients are 0).

    **The inconsistent criterion on a regular grid.** Pseudo-goals sit on grid vertices, so the
    links inside a compact group are all exactly one spacing long: their standard deviation is
    0 and so is their inconsistency. The link joining two groups that both contain links has
    length ``g`` (the gap) and, at ``depth = 2``, is compared with its two children of length 1:
    its inconsistency is ``(g - mean) / std`` of ``(g, 1, 1)``, i.e. ``2 / sqrt(3) ~= 1.155``
    *whatever the gap*. Hence ``cutoff`` must be below 1.155 to split anything, and any cutoff
    below it splits two such groups however close they are (a gap of 2 spacings is enough). A
    lone isolated pseudo-goal joined to a group is compared with one child link only, giving
    ``(g - mean) / std`` of ``(g, 1)`` ``= 1 / sqrt(2) ~= 0.707``, so with the default cutoff
    1.0 it joins its neighbouring cluster however far it is. That is MATLAB's behaviour, kept
    for fidelity to the dissertation, and the reason the ``"distance"`` method exists.

    References
    ----------
    Lampton (2009), Ch. III.D, Eq. 3.13-3.14; SPEC.md section 3 ("Several ROIs").
    """
    coords = np.asarray(index_coords, dtype=np.float64)
    if coords.ndim != 2:
        raise ValueError(
            f"index_coords: expected an (m, N) array of grid coordinates, got shape {coords.shape}"
        )
    if not np.all(np.isfinite(coords)):
        raise ValueError("index_coords: expected finite coordinates")
    if method not in CLUSTER_METHODS:
        raise ValueError(f"method: expected one of {CLUSTER_METHODS}, got {method!r}")
    cutoff = float(cutoff)
    if not np.isfinite(cutoff):
        raise ValueError(f"cutoff: expected a finite number, got {cutoff}")
    if method == "distance" and cutoff < 0:
        raise ValueError(f"cutoff: expected a non-negative distance, got {cutoff}")
    if int(depth) != depth or depth < 1:
        raise ValueError(f"depth: expected an integer >= 1, got {depth}")
    depth = int(depth)

    m = coords.shape[0]
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    if m == 1:
        return np.zeros(1, dtype=np.int64)

    if method == "inconsistent":
        # The steps of scipy.cluster.hierarchy.fclusterdata, spelled out.
        z = single_linkage(coords)
        r = inconsistent(z, d=depth)
        labels = fcluster(z, t=cutoff, criterion="inconsistent", depth=depth, R=r)
    else:
        # the pairs within the cutoff: at most the grid points of a ball of that radius each
        ball = min(float(m - 1), (2.0 * np.floor(cutoff) + 1.0) ** coords.shape[1])
        limits.check(16.0 * m * ball, "aag.cluster_cutoff",
                     f"the pairs of {m:,} pseudo-goals within {cutoff:g} spacings")
        pairs = cKDTree(coords).query_pairs(r=cutoff, output_type="ndarray")
        graph = coo_array(
            (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m)
        )
        _, labels = connected_components(graph, directed=False)
    return _first_appearance_labels(labels)


# ------------------------------------------------------------------------------------- boxes


def roi_box(
    index_coords: np.ndarray, parent_shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Index box of one Region Of Interest on the parent grid (SPEC 3 decision).

    The bounding box of the cluster's pseudo-goals, padded by one parent spacing on every side
    and clipped to the parent region ``[0, shape - 1]``. The dissertation does not state the
    rule; this one reproduces the regions it prints (airfoil, level 2: thickness 10-18 %,
    camber 2.0-3.0 % around pseudo-goals at camber 2.5 %).

    Parameters
    ----------
    index_coords : ndarray of int, shape (m, N)
        Integer grid coordinates of the cluster's pseudo-goals on the parent grid, ``m >= 1``.
    parent_shape : tuple of int
        Vertices per axis of the parent grid (``Grid.shape``).

    Returns
    -------
    lo_index, hi_index : ndarray of int64, shape (N,)
        Lowest and highest parent-grid coordinates of the box, both inclusive.

    Raises
    ------
    ValueError
        If the cluster is empty, the dimensions disagree, or a coordinate lies outside the
        parent grid.

    References
    ----------
    Lampton (2009), Ch. III.C-D; SPEC.md section 3 (ROI decision).
    """
    coords = np.asarray(index_coords)
    shape = np.asarray(parent_shape, dtype=np.int64)
    if coords.ndim != 2 or coords.shape[0] == 0:
        raise ValueError(
            f"index_coords: expected a non-empty (m, N) array, got shape {coords.shape}"
        )
    if coords.shape[1] != shape.size:
        raise ValueError(
            f"index_coords: expected {shape.size} coordinates per pseudo-goal (the parent "
            f"grid's dimensions), got {coords.shape[1]}"
        )
    if not np.issubdtype(coords.dtype, np.integer):
        rounded = np.rint(coords)
        if not np.array_equal(rounded, coords):
            raise ValueError("index_coords: expected integer grid coordinates")
        coords = rounded
    coords = coords.astype(np.int64)
    if np.any(coords < 0) or np.any(coords > shape - 1):
        raise ValueError(
            "index_coords: coordinates outside the parent grid of shape "
            f"{tuple(int(v) for v in shape)}"
        )
    lo = np.maximum(coords.min(axis=0) - 1, 0)
    hi = np.minimum(coords.max(axis=0) + 1, shape - 1)
    return lo, hi


def box_contains(outer: Grid, inner: Grid) -> bool:
    """Whether the box of ``inner`` lies inside the box of ``outer`` (faces may coincide).

    The comparison allows a relative slack of 1e-9 of each axis's span (at least 1e-9 in
    absolute terms), as ``Grid.contains`` does. Spacings are not compared.
    """
    if outer.ndim != inner.ndim:
        return False
    o_lo, o_hi = np.asarray(outer.lower), np.asarray(outer.upper)
    slack = 1e-9 * np.maximum(o_hi - o_lo, 1.0)
    return bool(
        np.all(np.asarray(inner.lower) >= o_lo - slack)
        and np.all(np.asarray(inner.upper) <= o_hi + slack)
    )


# ------------------------------------------------------------------------------------ refine


@dataclass(frozen=True, eq=False)
class Region:
    """One Region Of Interest of the next level (Lampton 2009, Ch. III.C-D).

    Attributes
    ----------
    grid : Grid
        The child grid: the ROI's box at the finer spacing ``gf * h^j``. Its corners are parent
        vertices.
    parent_box : tuple of (tuple of int, tuple of int)
        ``(lo, hi)``: the box's lowest and highest coordinates on the parent grid, inclusive.
    pseudo_goals : ndarray of int64, shape (k,)
        Flat parent indices of the cluster's pseudo-goals, ascending (read-only).

    Notes
    -----
    Compared by identity (``eq=False``): the array field has no scalar equality or hash.
    """

    grid: Grid
    parent_box: tuple[tuple[int, ...], tuple[int, ...]]
    pseudo_goals: np.ndarray


def _refinement_ratio(factor: float) -> int:
    """``1 / gf`` as an integer; raises unless it is one (SPEC 3: coarse vertices are fine)."""
    factor = float(factor)
    if not (np.isfinite(factor) and 0 < factor <= 1):
        raise ValueError(f"gf: expected 0 < gf <= 1, got gf = {factor:g}")
    ratio = 1.0 / factor
    n = round(ratio)
    if n < 1 or abs(ratio - n) > _FACTOR_TOL * max(1.0, ratio):
        raise ValueError(f"gf: expected 1/gf to be an integer, got gf = {factor:g}")
    return int(n)


def refine(
    parent: Grid,
    goal_mask: np.ndarray,
    factor: float,
    *,
    method: str = "inconsistent",
    cutoff: float = 1.0,
    depth: int = 2,
) -> list[Region]:
    """Regions Of Interest of the next level from the pseudo-goals of ``parent``.

    The pseudo-goals are clustered (:func:`cluster_pseudo_goals`), each cluster is boxed
    (:func:`roi_box`: bounding box padded by one parent spacing, clipped to the parent region)
    and rediscretized at ``h^{j+1} = gf * h^j`` (Lampton 2009, Ch. III.C, and SPEC 3).

    Parameters
    ----------
    parent : Grid
        The converged level ``j``.
    goal_mask : ndarray of bool, shape (parent.size,)
        ``True`` at the pseudo-goals (vertices that satisfy the goal at the current range).
    factor : float
        The grid factor ``gf``; ``1 / gf`` must be an integer (within 1e-9) so that every parent
        vertex of an ROI is also a child vertex.
    method, cutoff, depth
        Clustering options, see :func:`cluster_pseudo_goals`.

    Returns
    -------
    regions : list of Region
        One per cluster, ordered by the flat index of the cluster's first pseudo-goal. Empty
        when there is no pseudo-goal (refinement stops at this level, SPEC 3). Padded boxes of
        distinct clusters may overlap.

    Raises
    ------
    ValueError
        ``"gf: expected 1/gf to be an integer, got gf = 0.3"`` and the like for a bad factor;
        also for a mask of the wrong shape and for bad clustering options.

    Notes
    -----
    The child box is computed from integer indices, ``lower = parent.lower + lo * h`` and
    ``upper = parent.lower + hi * h`` (the same expression as ``Grid.axis_values``, so the
    child's corners are bit-for-bit parent vertices and no drift accumulates over levels). The
    child spacing is ``h / n`` with ``n = 1 / gf`` the integer, i.e. ``gf * h`` up to the
    rounding of one division.
    """
    n = _refinement_ratio(factor)
    mask = np.asarray(goal_mask)
    if mask.shape != (parent.size,):
        raise ValueError(
            f"goal_mask: expected shape ({parent.size},) (one entry per parent vertex), "
            f"got {mask.shape}"
        )
    flat = np.flatnonzero(mask.astype(bool))
    if flat.size == 0:
        return []
    coords = parent.unravel(flat).reshape(flat.size, parent.ndim)
    labels = cluster_pseudo_goals(coords, method=method, cutoff=cutoff, depth=depth)
    shape = parent.shape
    lower = np.asarray(parent.lower)
    spacing = np.asarray(parent.spacing)
    child_spacing = tuple(float(h / n) for h in parent.spacing)
    regions = []
    # Labels are numbered by first appearance over ascending flat indices, so label order is
    # the order of each cluster's first pseudo-goal.
    for k in range(int(labels.max()) + 1):
        members = flat[labels == k]
        lo, hi = roi_box(coords[labels == k], shape)
        grid = Grid(
            tuple(float(v) for v in lower + spacing * lo),
            tuple(float(v) for v in lower + spacing * hi),
            child_spacing,
        )
        members = members.astype(np.int64)
        members.setflags(write=False)
        regions.append(
            Region(
                grid=grid,
                parent_box=(tuple(int(v) for v in lo), tuple(int(v) for v in hi)),
                pseudo_goals=members,
            )
        )
    return regions


# -------------------------------------------------------------------------------- carry-over


def _axis_cells(parent: Grid, child: Grid, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per child vertex along ``axis``: lower parent index, upper parent index, weight of upper."""
    n_parent = parent.shape[axis]
    t = (child.axis_values(axis) - parent.lower[axis]) / parent.spacing[axis]
    nearest = np.rint(t)
    on_vertex = np.abs(t - nearest) <= _INDEX_TOL * np.maximum(1.0, np.abs(t))
    t = np.where(on_vertex, nearest, t)
    if np.any(t < 0) or np.any(t > n_parent - 1):
        raise ValueError(
            f"child: vertices along axis {axis} span [{child.lower[axis]:g}, "
            f"{child.upper[axis]:g}], outside the parent box [{parent.lower[axis]:g}, "
            f"{parent.upper[axis]:g}]"
        )
    i0 = np.minimum(np.floor(t), max(n_parent - 2, 0)).astype(np.int64)
    frac = t - i0  # exactly 0 or 1 on parent vertices
    i1 = np.minimum(i0 + 1, n_parent - 1)
    return i0, i1, frac


def carry_over(parent: Grid, parent_values: np.ndarray, child: Grid) -> np.ndarray:
    """Initial action values of a child level from its parent's (Lampton 2009, Ch. VIII.2.b).

    The finer level starts from the coarse level's knowledge rather than from zero (starting
    each level from zero failed, Ch. VIII.2.b; SPEC 3): values are copied exactly at the
    vertices the two grids share and multilinearly interpolated between them.

    Parameters
    ----------
    parent : Grid
        The coarse level.
    parent_values : ndarray, shape (..., parent.size, A)
        Parent action values (any leading batch axes, ``A`` actions per vertex), floating
        point. The child has the same ``2N`` actions, so the table is interpolated per action.
    child : Grid
        The fine level; all its vertices must lie inside the parent box.

    Returns
    -------
    child_values : ndarray, shape (..., child.size, A)
        Same dtype as ``parent_values``. At a child vertex that is a parent vertex (to within
        1e-7 parent spacings) the value is an exact copy (``==``), even for infinite values;
        elsewhere it is the multilinear interpolant over the ``2^N`` corners of the enclosing
        parent cell, which reproduces functions affine in the coordinates exactly (up to
        rounding). Interpolation is accumulated in at least float64.

    Raises
    ------
    ValueError
        If the dimensions disagree, ``parent_values`` has the wrong shape, or a child vertex
        lies outside the parent box.
    TypeError
        If ``parent_values`` is not floating point.
    """
    values = np.asarray(parent_values)
    if parent.ndim != child.ndim:
        raise ValueError(
            f"child: expected {parent.ndim} dimensions like the parent grid, got {child.ndim}"
        )
    if values.ndim < 2 or values.shape[-2] != parent.size:
        raise ValueError(
            f"parent_values: expected shape (..., {parent.size}, A) (one row per parent vertex), "
            f"got {values.shape}"
        )
    if not np.issubdtype(values.dtype, np.floating):
        raise TypeError(f"parent_values: expected a floating dtype, got {values.dtype}")

    ndim = parent.ndim
    cells = [_axis_cells(parent, child, i) for i in range(ndim)]
    strides = parent.strides
    acc_dtype = np.result_type(values.dtype, np.float64)
    out = np.zeros((*values.shape[:-2], child.size, values.shape[-1]), dtype=acc_dtype)

    # One term per corner of the enclosing parent cell; each term is built for all child
    # vertices at once by broadcasting the per-axis indices and weights over child.shape.
    for corner in range(2**ndim):
        flat = np.zeros(child.shape, dtype=np.int64)
        weight = np.ones(child.shape, dtype=np.float64)
        for i, (i0, i1, frac) in enumerate(cells):
            upper = (corner >> (ndim - 1 - i)) & 1
            view = [1] * ndim
            view[i] = -1
            idx = (i1 if upper else i0).reshape(view)
            w = (frac if upper else 1.0 - frac).reshape(view)
            flat = flat + idx * strides[i]
            weight = weight * w
        flat = flat.ravel()
        weight = weight.ravel()
        used = weight != 0
        if not np.any(used):
            continue
        gathered = np.take(values, flat, axis=-2).astype(acc_dtype, copy=False)
        w = weight.astype(acc_dtype)[:, None]
        # Skip zero weights rather than multiply by them, so an inf at an unused corner cannot
        # turn a copied value into nan.
        with np.errstate(invalid="ignore"):
            out += np.where(used[:, None], w * gathered, 0)
    return out.astype(values.dtype, copy=False)


# ---------------------------------------------------------------------------------- counting


def shared_vertex_count(child: Grid, parent_spacing: Sequence[float]) -> int:
    """Vertices a child region shares with its parent level, ``prod(L^{j+1}_i / h^j_i + 1)``.

    These are the vertices Eq. 3.9 (Lampton 2009, Ch. III.C) subtracts so that each is counted
    once in a multi-resolution total. Raises ``ValueError`` unless ``parent_spacing`` divides
    the child's lengths (its corners are parent vertices).
    """
    lengths = [hi - lo for lo, hi in zip(child.lower, child.upper, strict=True)]
    if len(parent_spacing) != len(lengths):
        raise ValueError(
            f"parent_spacing: expected {len(lengths)} entries, got {len(parent_spacing)}"
        )
    return vertex_count(lengths, [float(h) for h in parent_spacing])
