"""The final multi-resolution controller (SPEC 3, last bullet).

At a state, the controller uses the finest level whose region contains it: it takes the greedy
action of that region's nearest vertex and moves by that level's spacing. A rollout succeeds on
reaching a *terminal* goal vertex: a pseudo-goal of a region that no finer region covers (the
finest goal of its branch of the region tree); it fails on leaving the whole space or on running
out of steps. All regions of all levels are concatenated into flat tables, so a step is a few
gathers and a rollout batch is one vmapped loop. With ``random_actions`` (``pc.random_actions``)
a fraction of the decisions is taken uniformly at random (:meth:`Controller.success`).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core import policy as pc
from mgap_jax.core.grids import action_move
from mgap_jax.core.learning import epsilon_greedy, float_dtype, uniform_index


class ControllerTables(NamedTuple):
    """Flat tables of every region (``R`` regions, ``T`` vertices in all)."""

    lower: jax.Array  # (R, N)
    upper: jax.Array  # (R, N)
    spacing: jax.Array  # (R, N)
    shape: jax.Array  # (R, N) int32
    offset: jax.Array  # (R,) int32, first flat vertex of each region
    depth: jax.Array  # (R,) int32, the region's level
    terminal: jax.Array  # (T,) bool
    space_lower: jax.Array  # (N,)
    space_upper: jax.Array  # (N,)
    starts: jax.Array  # (S,) flat indices (region 0) of the non-terminal level-1 vertices
    start_points: jax.Array  # (S, N)


def _locate(tables: ControllerTables, point):
    tol = 1e-6 * jnp.maximum(tables.upper - tables.lower, 1.0)
    inside = jnp.all((point >= tables.lower - tol) & (point <= tables.upper + tol), axis=-1)
    # The deepest region containing the point; the first of equals.
    score = jnp.where(inside, tables.depth, -1)
    region = jnp.argmax(score)
    steps = jnp.rint((point - tables.lower[region]) / tables.spacing[region]).astype(jnp.int32)
    steps = jnp.clip(steps, 0, tables.shape[region] - 1)
    flat = 0
    for axis in range(point.shape[0]):
        flat = flat * tables.shape[region, axis] + steps[axis]
    return region, tables.offset[region] + flat


def _move(tables: ControllerTables, point, region, action):
    """The move ``action`` from ``point`` in ``region``: the next point (unchanged when the move
    would leave the space) and the status after it (0 going, 1 at a terminal goal, -1 left the
    space)."""
    axis, direction = action_move(action)
    step = jnp.where(jnp.arange(point.shape[0]) == axis, direction, 0)
    moved = point + step * tables.spacing[region]
    tol = 1e-6 * jnp.maximum(tables.space_upper - tables.space_lower, 1.0)
    outside = jnp.any((moved < tables.space_lower - tol) | (moved > tables.space_upper + tol))
    _, reached = _locate(tables, moved)
    status = jnp.where(outside, -1, jnp.where(tables.terminal[reached], 1, 0))
    return jnp.where(outside, point, moved), status


def _greedy_move(tables: ControllerTables, q: jax.Array, point):
    """One greedy step from ``point``: the next point and the status after it (:func:`_move`)."""
    region, vertex = _locate(tables, point)
    return _move(tables, point, region, jnp.argmax(q[vertex]))


def rollout(tables: ControllerTables, q: jax.Array, start, max_steps: int):
    """One greedy rollout from the point ``start``; returns (success, steps, final point)."""

    def cond(carry):
        _, steps, status = carry
        return (status == 0) & (steps < max_steps)

    def body(carry):
        point, steps, _ = carry
        point, status = _greedy_move(tables, q, point)
        return point, steps + 1, status

    _, start_vertex = _locate(tables, start)
    status0 = jnp.where(tables.terminal[start_vertex], 1, 0)
    point, steps, status = jax.lax.while_loop(cond, body, (start, jnp.int32(0), status0))
    return status == 1, steps, point


@partial(jax.jit, static_argnums=3)
def _path(tables: ControllerTables, q: jax.Array, start, max_steps: int):
    """Points ``(max_steps + 1, N)`` of a greedy rollout (frozen once it ended) and the status
    after each step (0 going, 1 goal, -1 left the space)."""
    _, start_vertex = _locate(tables, start)
    status0 = jnp.where(tables.terminal[start_vertex], 1, 0)

    def step(carry, _):
        point, status = carry
        moved, new_status = _greedy_move(tables, q, point)
        going = status == 0
        point = jnp.where(going, moved, point)
        status = jnp.where(going, new_status, status)
        return (point, status), (point, status)

    _, (points, statuses) = jax.lax.scan(step, (start, status0), None, length=max_steps)
    return jnp.concatenate([start[None], points]), statuses


@jax.jit
def _success_batch(tables: ControllerTables, q, keys, max_steps, n_starts_dummy):
    def per_run(run_q, key):
        draws = jax.random.uniform(key, n_starts_dummy.shape, tables.lower.dtype)
        picks = uniform_index(draws, tables.starts.shape[0])
        points = tables.start_points[picks]
        ok, _, _ = jax.vmap(lambda p: rollout(tables, run_q, p, max_steps))(points)
        return jnp.mean(ok.astype(tables.lower.dtype))

    return jax.vmap(per_run)(q, keys)


@partial(jax.jit, static_argnames="n_starts")
def _random_action_success_batch(tables: ControllerTables, q, keys, max_steps, random_actions,
                                 n_starts: int):
    """:func:`_success_batch` with a fraction ``random_actions`` (traced: one compilation for
    every fraction) of random decisions: each decision takes an action drawn uniformly from all
    ``2N`` (the greedy one included) with that probability, else the greedy one; the uniforms
    come in blocks (:func:`mgap_jax.core.policy.epsilon_rollouts`)."""
    dtype = tables.lower.dtype
    n_actions = q.shape[-1]

    def per_run(run_q, key):
        start_key, action_key = jax.random.split(key)
        draws = jax.random.uniform(start_key, (n_starts,), dtype)
        points = tables.start_points[uniform_index(draws, tables.starts.shape[0])]
        _, start_vertex = jax.vmap(lambda p: _locate(tables, p))(points)
        status = jnp.where(tables.terminal[start_vertex], 1, 0)

        def one(point, status, u):
            region, vertex = _locate(tables, point)
            action = epsilon_greedy(u, random_actions, jnp.argmax(run_q[vertex]), n_actions)
            moved, new_status = _move(tables, point, region, action)
            going = status == 0
            return jnp.where(going, moved, point), jnp.where(going, new_status, status)

        def step(carry, u):
            return jax.vmap(one)(*carry, u)

        _, status = pc.epsilon_rollouts(action_key, step, (points, status), max_steps, n_starts,
                                        dtype, lambda carry: carry[1] != 0)
        return jnp.mean((status == 1).astype(dtype))

    return jax.vmap(per_run)(q, keys)


class Controller:
    """The multi-resolution greedy controller of a finished run (one per run of the batch)."""

    def __init__(self, tables: ControllerTables, q: jax.Array, max_steps: int):
        self.tables = tables
        self.q = q  # (B, T, 2N)
        self.max_steps = max_steps

    @classmethod
    def from_result(cls, result, dtype=None, source: str = "table") -> Controller:
        """The controller of a finished run. ``source``: ``"table"`` acts on the learned
        action values, ``"approximation"`` on the GA's approximation of each level inside that
        level's regions (runs with the GA on: the fits with their corrections, or the tables a
        region kept), ``"fits"`` on the GA's fits alone."""
        regions = result.regions
        if source not in ("table", "approximation", "fits"):
            raise ValueError(f'source: expected "table", "approximation" or "fits", '
                             f"got {source!r}")
        if source != "table" and any(r.q_approx is None for r in regions):
            raise ValueError("source: this run has no GA approximations (ga.enabled was off)")
        # the run's dtype; a float64 run read back without 64-bit JAX becomes float32, as
        # JAX would store it anyway
        dtype = dtype or float_dtype(result.config.run.dtype, strict=False)
        offsets = np.cumsum([0] + [r.grid.size for r in regions])[:-1]
        terminal = []
        for region in regions:
            covered = np.zeros(region.grid.size, bool)
            for child in regions:
                if child.level == region.level + 1 and child.parent == region.index:
                    covered |= child.grid.contains(region.grid.vertices())
            terminal.append(region.goal & ~covered)
        first = regions[0]
        starts = np.flatnonzero(~terminal[0])
        problem = result.problem
        tables = ControllerTables(
            lower=jnp.asarray([r.grid.lower for r in regions], dtype),
            upper=jnp.asarray([r.grid.upper for r in regions], dtype),
            spacing=jnp.asarray([r.grid.spacing for r in regions], dtype),
            shape=jnp.asarray([r.grid.shape for r in regions], jnp.int32),
            offset=jnp.asarray(offsets, jnp.int32),
            depth=jnp.asarray([r.level for r in regions], jnp.int32),
            terminal=jnp.asarray(np.concatenate(terminal)),
            space_lower=jnp.asarray(problem["lower"], dtype),
            space_upper=jnp.asarray(problem["upper"], dtype),
            starts=jnp.asarray(starts, jnp.int32),
            start_points=jnp.asarray(first.grid.coordinates(starts), dtype),
        )
        values = {
            "table": [r.q for r in regions],
            "approximation": [r.q_approx for r in regions],
            "fits": [r.q_approx if r.q_fits is None else r.q_fits for r in regions],
        }[source]
        q = jnp.asarray(np.concatenate(values, axis=1), dtype)
        levels = {}
        for r in regions:
            levels[r.level] = max(levels.get(r.level, 0), r.max_steps)
        return cls(tables, q, int(sum(levels.values())))

    def success(self, keys, n_starts: int = 1000, random_actions: float = 0.0) -> np.ndarray:
        """``(B,)`` success from ``n_starts`` random non-terminal level-1 vertices per run.

        ``random_actions`` in [0, 1): the fraction of decisions taken uniformly at random
        (epsilon-greedy evaluation: with that probability an action drawn uniformly from all
        ``2N``, the greedy one included, else the greedy action); 0 is the greedy controller.
        Above 0 each run's key is split into the starts' key and the actions' key.
        """
        if self.tables.starts.shape[0] == 0:
            return np.ones(self.q.shape[0])
        if random_actions > 0:
            out = _random_action_success_batch(self.tables, self.q, keys, self.max_steps,
                                               float(random_actions), n_starts=int(n_starts))
        else:
            out = _success_batch(self.tables, self.q, keys, self.max_steps, jnp.zeros(n_starts))
        return np.asarray(out, np.float64)

    def path(self, start, run: int = 0, max_steps: int | None = None):
        """The states of one greedy rollout of run ``run`` from ``start``: ``(points (T + 1, N),
        success)``, the points up to the step that ended it (a goal, the edge, the limit)."""
        steps = int(max_steps or self.max_steps)
        point = jnp.asarray(start, self.tables.lower.dtype)
        points, status = _path(self.tables, self.q[run], point, steps)
        points, status = np.asarray(points), np.asarray(status)
        ended = np.flatnonzero(status != 0)
        last = int(ended[0]) + 1 if ended.size else steps
        return points[: last + 1], bool(ended.size and status[ended[0]] == 1)

    def rollout(self, start, run: int = 0, max_steps: int | None = None):
        """One greedy rollout of run ``run`` from the point ``start`` (for figures and checks)."""
        point = jnp.asarray(start, self.tables.lower.dtype)
        ok, steps, final = jax.jit(rollout, static_argnums=3)(
            self.tables, self.q[run], point, max_steps or self.max_steps
        )
        return bool(ok), int(steps), np.asarray(final)
