"""Uniform grids over boxes, and the dimensionality counts of Lampton (2009), Ch. III.B-C.

A *grid* covers an axis-aligned box ``[lower, upper]`` with spacing ``h`` per axis, chosen so that
vertices fall on both ends: ``L_i / h_i + 1`` vertices along axis ``i`` (``L = upper - lower``).
Vertices are numbered in C order (the last axis varies fastest); an action moves to an adjacent
vertex, ``-h_i`` or ``+h_i`` along one axis, so there are ``2N`` actions in ``N`` dimensions,
numbered ``2 i`` (``-h_i``) and ``2 i + 1`` (``+h_i``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Relative tolerance for "the spacing divides the length": lengths and spacings come from decimal
# config values (0.02 % camber, 50 m), so exact float division is not expected.
_DIVIDE_TOL = 1e-6


def axis_points(length: float, spacing: float, name: str = "spacing") -> int:
    """Number of vertices ``L / h + 1`` along one axis; raises unless ``h`` divides ``L``."""
    if not spacing > 0:
        raise ValueError(f"{name}: expected a positive spacing, got {spacing}")
    if not length >= 0:
        raise ValueError(f"{name}: expected upper >= lower, got a length of {length}")
    ratio = length / spacing
    steps = round(ratio)
    if abs(ratio - steps) > _DIVIDE_TOL * max(1.0, ratio):
        raise ValueError(
            f"{name}: spacing {spacing:g} does not divide the range length {length:g} "
            f"({ratio:.6g} intervals)"
        )
    return int(steps) + 1


def action_move(action):
    """The move of grid action ``action`` (``0 .. 2N-1``, NumPy or JAX integers of any shape):
    ``(axis, direction)``, action ``2i`` a step of ``-h_i`` and ``2i + 1`` of ``+h_i`` along
    axis ``i``; the one place the encoding of the module docstring is decoded."""
    return action // 2, 2 * (action % 2) - 1



@dataclass(frozen=True)
class Grid:
    """A uniform grid over the box ``[lower, upper]`` with ``spacing`` per axis."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    spacing: tuple[float, ...]

    def __post_init__(self) -> None:
        if not (len(self.lower) == len(self.upper) == len(self.spacing)):
            raise ValueError(
                "grid: lower, upper and spacing must have one entry per state variable, got "
                f"{len(self.lower)}, {len(self.upper)} and {len(self.spacing)}"
            )
        for i, (lo, hi, h) in enumerate(zip(self.lower, self.upper, self.spacing, strict=True)):
            axis_points(hi - lo, h, name=f"spacing[{i}]")

    @classmethod
    def make(cls, lower: Sequence[float], upper: Sequence[float], spacing: Sequence[float]) -> Grid:
        return cls(
            tuple(float(v) for v in lower),
            tuple(float(v) for v in upper),
            tuple(float(v) for v in spacing),
        )

    @property
    def ndim(self) -> int:
        return len(self.lower)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(
            axis_points(hi - lo, h)
            for lo, hi, h in zip(self.lower, self.upper, self.spacing, strict=True)
        )

    @property
    def size(self) -> int:
        """Number of vertices, Eq. 3.7."""
        return int(np.prod(self.shape))

    @property
    def n_actions(self) -> int:
        return 2 * self.ndim

    @property
    def strides(self) -> tuple[int, ...]:
        """Flat-index step of one vertex along each axis (C order)."""
        shape = self.shape
        return tuple(int(np.prod(shape[i + 1 :])) for i in range(self.ndim))

    def axis_values(self, axis: int) -> np.ndarray:
        n = self.shape[axis]
        return self.lower[axis] + self.spacing[axis] * np.arange(n, dtype=np.float64)

    def vertices(self) -> np.ndarray:
        """All vertex coordinates, ``(size, ndim)`` float64, in flat-index order."""
        axes = [self.axis_values(i) for i in range(self.ndim)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)

    def unravel(self, index: np.ndarray) -> np.ndarray:
        """Flat indices ``(...,)`` to integer grid coordinates ``(..., ndim)``."""
        return np.stack(np.unravel_index(np.asarray(index), self.shape), axis=-1)

    def ravel(self, multi_index: np.ndarray) -> np.ndarray:
        """Integer grid coordinates ``(..., ndim)`` to flat indices ``(...,)``."""
        multi_index = np.asarray(multi_index)
        return np.ravel_multi_index(tuple(np.moveaxis(multi_index, -1, 0)), self.shape)

    def coordinates(self, index: np.ndarray) -> np.ndarray:
        """Flat indices to physical coordinates ``(..., ndim)``."""
        return np.asarray(self.lower) + self.unravel(index) * np.asarray(self.spacing)

    def nearest_index(self, points: np.ndarray) -> np.ndarray:
        """Flat index of the vertex nearest to each point (points outside are clipped)."""
        points = np.asarray(points, dtype=np.float64)
        steps = np.rint((points - np.asarray(self.lower)) / np.asarray(self.spacing))
        steps = np.clip(steps, 0, np.asarray(self.shape) - 1).astype(np.int64)
        return self.ravel(steps)

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        span = np.asarray(self.upper) - np.asarray(self.lower)
        slack = tol * np.maximum(span, 1.0)
        return np.all(
            (points >= np.asarray(self.lower) - slack) & (points <= np.asarray(self.upper) + slack),
            axis=-1,
        )


def vertex_count(lengths: Sequence[float], spacing: Sequence[float]) -> int:
    """Vertices of a box discretized at ``spacing``: ``prod(L_i / h_i + 1)`` (Eq. 3.7)."""
    return int(
        np.prod([axis_points(L, h) for L, h in zip(lengths, spacing, strict=True)], dtype=np.int64)
    )


def pair_count(lengths: Sequence[float], spacing: Sequence[float]) -> int:
    """State-action pairs ``2N prod(L_i / h_i + 1)`` (Eq. 3.8)."""
    return 2 * len(lengths) * vertex_count(lengths, spacing)


def multi_resolution_vertex_count(
    regions: Sequence[tuple[Sequence[float], Sequence[float]]],
    shared: Sequence[tuple[Sequence[float], Sequence[float]]],
) -> int:
    """Vertices of a multi-resolution discretization (Eq. 3.9, generalized to several ROIs).

    Args:
      regions: ``(lengths, spacing)`` of every region of every level (``L^j / h^j``).
      shared: for every region of level ``j + 1``, its lengths with the spacing of its parent
        (``L^{j+1} / h^j``): the vertices it shares with the coarser level, counted once.

    Returns:
      ``sum_j prod(L^j / h^j + 1) - sum_j prod(L^{j+1} / h^j + 1)``.
    """
    total = sum(vertex_count(L, h) for L, h in regions)
    return total - sum(vertex_count(L, h) for L, h in shared)


def single_resolution_vertex_count(lengths: Sequence[float], finest: Sequence[float]) -> int:
    """The whole space at the finest spacing, Eq. 3.11."""
    return vertex_count(lengths, finest)


def spans(values: Sequence[float], mask: Sequence[bool], step: float) -> list[list[float]]:
    """The runs of grid ``values`` (spacing ``step``) where ``mask`` holds, as intervals."""
    chosen = sorted({round(float(v), 9) for v, m in zip(values, mask, strict=True) if m})
    out: list[list[float]] = []
    for v in chosen:
        if out and v - out[-1][1] <= step * (1 + 1e-6):
            out[-1][1] = v
        else:
            out.append([v, v])
    return out
