"""The compiled Q-learning block: episodes on one region's grid, batched over runs x regions.

One environment step is the one-step Q-learning update of Lampton (2009), Eq. 2.16,

    Q(s, a) += alpha * (r + gamma * max_a' Q(s', a') - Q(s, a)),

with no bootstrap from a goal vertex (the episode ends there). An action moves to an adjacent
vertex (``2N`` actions, see :mod:`mgap_jax.core.grids`); a move past the region's edge is refused:
the
agent stays, receives the boundary reward and the episode goes on (SPEC 1). Exploration is
epsilon-greedy with ``epsilon`` the probability of a *random* action (the dissertation's epsilon,
Eq. 2.17, is the probability of acting greedily: ``epsilon_here = 1 - epsilon_dissertation``).

Semantics are exactly sequential: one episode at a time per run, one step at a time, as the
dissertation's algorithm. Random numbers are drawn in whole blocks, never per step
(:func:`mgap_jax.core.learning.block_uniforms`): one uniform a step, drawn per chunk of ``chunk``
steps (``u < epsilon`` explores, and then ``u / epsilon`` is uniform on [0, 1) and picks the
random action, :func:`mgap_jax.core.learning.epsilon_greedy`), and one uniform an episode for its
start vertex, drawn once per block of episodes. Runs and regions are independent items of one
compiled call; the items run through ``jax.lax.map`` so that each keeps XLA's fast scalar path
(vmapping the per-step gathers over items is several times slower on CPU); ``items_in_parallel``
vmaps groups of items instead, which pays on accelerators.

This is one of the two :class:`mgap_jax.core.learning.TabularLearner` implementations
(:class:`GridLearner`); the learning rates and their schedule are the shared
:class:`mgap_jax.core.learning.Hyper` and :class:`mgap_jax.core.learning.Schedule`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from mgap_jax.core import learning
from mgap_jax.core.grids import Grid, action_move
from mgap_jax.core.learning import Hyper, Schedule, make_hyper, uniform_index

REWARDS = ("sparse", "gradient", "thermal")


class RegionTables(NamedTuple):
    """What the learner reads about the vertices of one region (constant during a level).

    Arrays have a leading axis of regions when stacked; ``V`` is the padded vertex count.

    Attributes:
      metric: ``(V,)`` the problem's metric at each vertex (for gradient rewards).
      goal: ``(V,)`` bool, the vertex satisfies the level's goal (a pseudo-goal).
      sink: ``(V,)`` bool, the vertex lies in a region without a metric gradient (the uniform
        sink of a thermal field, where Eq. 10.2 replaces Eq. 10.3).
      coords: ``(V, N)`` physical coordinates of the vertices.
      starts: ``(V,)`` int32, the non-goal vertices first, then padding.
      n_starts: ``()`` int32, how many entries of ``starts`` are real.
      shape: ``(N,)`` int32, vertices per axis of the region's grid.
      strides: ``(N,)`` int32, flat-index step along each axis.
    """

    metric: jax.Array
    goal: jax.Array
    sink: jax.Array
    coords: jax.Array
    starts: jax.Array
    n_starts: jax.Array
    shape: jax.Array
    strides: jax.Array


class GridParams(NamedTuple):
    """Per-item learning parameters (scalars; batched, so sweeps need no recompilation).

    Attributes:
      hyper: the learning rates and their start and end values
        (:class:`mgap_jax.core.learning.Hyper`).
      goal_value: the metric's goal (gradient and thermal rewards).
      boundary_reward: the reward of a move refused at the region's edge.
      goal_reward: the reward of reaching a goal vertex (sparse reward).
      sink_scale: the scale of the proximity reward in the uniform sink (Eq. 10.2).
      max_steps: int32, steps after which an episode ends unfinished.
    """

    hyper: Hyper
    goal_value: jax.Array
    boundary_reward: jax.Array
    goal_reward: jax.Array
    sink_scale: jax.Array
    max_steps: jax.Array


class GridState(NamedTuple):
    """Per-item state of the grid learner (a :class:`mgap_jax.core.learning.LearnerState`).

    Attributes:
      q: ``(V, 2N)`` action values.
      visits: ``(V,)`` int32, how often each vertex was the current state of an update.
      goal_distance: ``(V,)`` distance from each vertex to the nearest goal vertex reached so far
        (``inf`` before the first; used by the thermal reward, Eq. 10.2).
      position: ``()`` int32, the current vertex, ``-1`` between episodes.
      step: ``()`` int32, steps taken in the current episode.
      episodes: ``()`` int32, episodes finished on this level.
      steps: ``()`` int32, environment steps taken on this level.
    """

    q: jax.Array
    visits: jax.Array
    goal_distance: jax.Array
    position: jax.Array
    step: jax.Array
    episodes: jax.Array
    steps: jax.Array


@dataclass(frozen=True)
class GridSpec:
    """Static choices of the compiled block (part of the compilation key).

    Attributes:
      reward: ``"sparse"`` (Table XIV), ``"gradient"`` (Eq. 8.11) or ``"thermal"`` (Eq. 10.2/10.3).
      epsilon_episodes: episodes over which epsilon goes linearly from start to end.
      gamma_episodes: episodes over which gamma goes linearly from start to end.
      block_episodes: most episodes one block (between two pauses) may run.
      chunk: steps whose random numbers are drawn in one call.
      items_in_parallel: ``"auto"`` or ``None`` (the default) lets the backend choose: the
        items one after another inside the compiled call on a CPU, all of them vmapped on an
        accelerator; ``False`` or ``0`` one after another, ``True`` all vmapped, an integer
        ``k >= 1`` vmaps groups of ``k`` items (:func:`mgap_jax.core.learning.items_per_group`).
        The numbers are the same either way.
    """

    reward: str = "gradient"
    epsilon_episodes: int = 0
    gamma_episodes: int = 0
    block_episodes: int = 200
    chunk: int = 16384
    items_in_parallel: int | bool | str | None = learning.AUTO

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"reward: expected one of {REWARDS}, got {self.reward!r}")
        Schedule(self.epsilon_episodes, self.gamma_episodes)  # checks the counts
        learning.check_items_in_parallel(self.items_in_parallel)

    def resolved(self, items: int, platform: str) -> GridSpec:
        """This spec with ``items_in_parallel`` as the group size (or ``False``) that a call over
        ``items`` items on ``platform`` uses (:func:`mgap_jax.core.learning.items_per_group`)."""
        size = learning.items_per_group(self.items_in_parallel, items, platform)
        return dataclasses.replace(self, items_in_parallel=False if size is None else size)

    @property
    def schedule(self) -> Schedule:
        """The exploration schedule's lengths (:class:`mgap_jax.core.learning.Schedule`)."""
        return Schedule(self.epsilon_episodes, self.gamma_episodes)


def init_state(n_vertices: int, n_actions: int, dtype=jnp.float32) -> GridState:
    """A fresh learner state of one item: zero action values, no visits, between episodes."""
    return GridState(
        q=jnp.zeros((n_vertices, n_actions), dtype),
        visits=jnp.zeros((n_vertices,), jnp.int32),
        goal_distance=jnp.full((n_vertices,), jnp.inf, dtype),
        position=jnp.int32(-1),
        step=jnp.int32(0),
        episodes=jnp.int32(0),
        steps=jnp.int32(0),
    )


def padded_size(n_vertices: int) -> int:
    """A vertex count padded to the next power of two (at least 64), so that levels and problems
    of similar size share one compiled program (what the driver pads its regions to)."""
    return max(64, 1 << (int(n_vertices) - 1).bit_length())


def region_tables(grids: Sequence[Grid], metrics: Sequence[np.ndarray],
                  goals: Sequence[np.ndarray], sinks: Sequence[np.ndarray] | None = None, *,
                  n_vertices: int | None = None, dtype=None) -> RegionTables:
    """The :class:`RegionTables` of regions, stacked and padded to one vertex count, as
    :func:`learn_batch` and :func:`mgap_jax.core.policy.evaluate_batch` take them.

    Args:
      grids: each region's :class:`~mgap_jax.core.grids.Grid`.
      metrics: each region's metric at its grid's vertices ``(V_r,)`` (a problem's
        ``features(grid.vertices())["metric"]``).
      goals: each region's pseudo-goals ``(V_r,)`` bool (a problem's ``goal_mask``).
      sinks: each region's sink vertices ``(V_r,)`` bool (the thermal reward's); none by
        default.
      n_vertices: the padded vertex count ``V``; :func:`padded_size` of the largest region by
        default.
      dtype: the float dtype of the metric and coordinates
        (:func:`mgap_jax.core.learning.float_dtype` by default).

    Returns:
      :class:`RegionTables` with a leading axis of regions ``R``.

    Examples:
      >>> from mgap_jax.core.grids import Grid
      >>> grid = Grid.make((0.0, 0.0), (4.0, 4.0), (1.0, 1.0))
      >>> metric = -((grid.vertices() - 2.0) ** 2).sum(axis=1)
      >>> tables = region_tables([grid], [metric], [metric >= -1.0])
      >>> tables.metric.shape, int(tables.n_starts[0])
      ((1, 64), 20)
    """
    dtype = learning.float_dtype() if dtype is None else dtype
    if sinks is None:
        sinks = [np.zeros(grid.size, bool) for grid in grids]
    if not len(grids) == len(metrics) == len(goals) == len(sinks) >= 1:
        raise ValueError(f"region_tables: expected one metric, goal and sink per grid (at least "
                         f"one), got {len(grids)} grids, {len(metrics)} metrics, {len(goals)} "
                         f"goals, {len(sinks)} sinks")
    largest = max(grid.size for grid in grids)
    n_vertices = padded_size(largest) if n_vertices is None else int(n_vertices)
    if n_vertices < largest:
        raise ValueError(f"n_vertices: expected at least {largest} (the largest region), "
                         f"got {n_vertices}")

    def pad(values, fill):
        out = np.full((n_vertices,) + values.shape[1:], fill, dtype=values.dtype)
        out[: values.shape[0]] = values
        return out

    rows = []
    for grid, metric, goal, sink in zip(grids, metrics, goals, sinks, strict=True):
        metric, goal, sink = np.asarray(metric), np.asarray(goal, bool), np.asarray(sink, bool)
        for name, values in (("metric", metric), ("goal", goal), ("sink", sink)):
            if values.shape != (grid.size,):
                raise ValueError(f"region_tables: expected a {name} of shape ({grid.size},) "
                                 f"(one per vertex), got {values.shape}")
        starts = np.flatnonzero(~goal).astype(np.int32)
        rows.append(RegionTables(
            metric=pad(metric.astype(np.float64), 0.0),
            goal=pad(goal, False),
            sink=pad(sink, False),
            coords=pad(grid.vertices(), 0.0),
            starts=pad(starts, 0),
            n_starts=np.int32(len(starts)),
            shape=np.asarray(grid.shape, np.int32),
            strides=np.asarray(grid.strides, np.int32),
        ))
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *rows)
    return stacked._replace(
        metric=jnp.asarray(stacked.metric, dtype),
        coords=jnp.asarray(stacked.coords, dtype),
        goal=jnp.asarray(stacked.goal),
        sink=jnp.asarray(stacked.sink),
        starts=jnp.asarray(stacked.starts),
        n_starts=jnp.asarray(stacked.n_starts),
        shape=jnp.asarray(stacked.shape),
        strides=jnp.asarray(stacked.strides),
    )


def grid_params(shape: tuple[int, int], *, goal_value, max_steps, alpha=0.01, gamma=0.7,
                epsilon_start=1.0, epsilon_end=1.0, gamma_start=None, boundary_reward=-1.0,
                goal_reward=20.0, sink_scale=0.0, dtype=None) -> GridParams:
    """:class:`GridParams` for ``shape = (B, R)`` items from numbers (the defaults are
    ``[learning]``'s).

    Every value is broadcast to ``(B, R)``: a number for all items, or an array (``(R,)`` per
    region, ``(B, 1)`` per run). ``max_steps`` is int32; the others are ``dtype``
    (:func:`mgap_jax.core.learning.float_dtype` by default). ``sink_scale`` only enters the
    thermal reward (Eq. 10.2; the driver's is ``problem.sink_scale(level, gf)``).

    Examples:
      >>> params = grid_params((2, 1), goal_value=0.0, max_steps=40, alpha=[[0.1], [0.2]])
      >>> params.hyper.alpha.shape, params.max_steps.dtype.name
      ((2, 1), 'int32')
    """
    dtype = learning.float_dtype() if dtype is None else dtype

    def array(value):  # lists as arrays (jnp.full takes numbers and arrays)
        return value if value is None or np.isscalar(value) else np.asarray(value)

    def full(value):
        return jnp.full(shape, array(value), dtype)

    return GridParams(
        hyper=make_hyper(*(array(v) for v in (alpha, gamma, epsilon_start, epsilon_end,
                                              gamma_start)), shape=shape, dtype=dtype),
        goal_value=full(goal_value),
        boundary_reward=full(boundary_reward),
        goal_reward=full(goal_reward),
        sink_scale=full(sink_scale),
        max_steps=jnp.broadcast_to(jnp.asarray(np.asarray(max_steps, np.int32)), shape),
    )


# Packed per-vertex tables used inside a block, so that a step costs a few row reads and one row
# write: on CPU the cost of a scalar loop is its count of separate memory operations, not its
# arithmetic. The learned row holds the 2N action values, then the visit count (exact up to 2^24
# visits of one vertex in float32); the fixed row holds what the problem says about the vertex.
# The two are kept apart because XLA may duplicate a read of the learned table into several
# consumers and would then copy the whole table every step to keep that read valid after the
# write. For the same reason the goal distances of the thermal reward are a separate array that
# the step loop only reads: the loop stops when an episode reaches a new goal, and the distances
# are updated between two runs of the loop.
_VISITS = 0
_LEARNED_EXTRA = 1
_METRIC, _GOAL, _SINK, _EDGES = 0, 1, 2, 3


def _learned_rows(state: GridState):
    visits = state.visits.astype(state.q.dtype)[:, None]
    return jnp.concatenate([state.q, visits], axis=1)


def _edge_bits(tables: RegionTables):
    """Per vertex, bit ``a`` set where action ``a`` would leave the region (action ``2k`` steps
    down axis ``k``, ``2k + 1`` up), so that a step tests its move with a shift instead of an
    integer division by the axis's stride (tens of cycles on the step's critical path)."""
    vertex = jnp.arange(tables.metric.shape[0], dtype=jnp.int32)
    bits = jnp.zeros_like(vertex)
    for k in range(tables.shape.shape[0]):
        coord = (vertex // tables.strides[k]) % tables.shape[k]
        bits = (bits | jnp.where(coord == 0, 1 << (2 * k), 0)
                | jnp.where(coord == tables.shape[k] - 1, 1 << (2 * k + 1), 0))
    return bits


def _fixed_rows(tables: RegionTables, dtype):
    # the edge bits (at most 2^8 for four axes) are exact in any float type
    return jnp.stack(
        [tables.metric.astype(dtype), tables.goal.astype(dtype), tables.sink.astype(dtype),
         _edge_bits(tables).astype(dtype)],
        axis=1,
    )


class _Carry(NamedTuple):
    rows: jax.Array  # learned rows
    position: jax.Array
    step: jax.Array
    episodes: jax.Array
    steps: jax.Array
    found: jax.Array  # a goal vertex reached for the first time by the last step, else -1


def _to_carry(state: GridState) -> _Carry:
    return _Carry(_learned_rows(state), state.position, state.step, state.episodes, state.steps,
                  jnp.int32(-1))


def _from_carry(carry: _Carry, distance, state: GridState) -> GridState:
    n_actions = state.q.shape[1]
    return GridState(
        q=carry.rows[:, :n_actions],
        visits=carry.rows[:, n_actions + _VISITS].astype(jnp.int32),
        goal_distance=distance,
        position=carry.position,
        step=carry.step,
        episodes=carry.episodes,
        steps=carry.steps,
    )


def reward(spec: GridSpec, params: GridParams, here, there, hit, done):
    """The reward of the move between vertices ``here`` and ``there``.

    ``here`` and ``there`` are ``(fixed row, goal distance)`` pairs; ``hit``: the move was refused
    at the region's edge; ``done``: ``there`` is a goal vertex.
    """
    if spec.reward == "sparse":  # Table XIV
        moved = jnp.where(done, params.goal_reward, 0.0)
    else:
        goal = params.goal_value
        gradient = jnp.abs(goal - here[0][_METRIC]) - jnp.abs(goal - there[0][_METRIC])
        if spec.reward == "gradient":  # Eq. 8.11
            moved = gradient
        else:  # Eq. 10.3 inside updrafts, Eq. 10.2 where both ends lie in the uniform sink
            both_in_sink = (here[0][_SINK] > 0) & (there[0][_SINK] > 0)
            proximity = jnp.where(
                jnp.isfinite(here[1]), params.sink_scale * (here[1] - there[1]), 0.0
            )
            moved = jnp.where(both_in_sink, proximity, gradient)
    return jnp.where(hit, params.boundary_reward, moved)


def _select(values, index):
    """``values[index]`` for a short vector, as a chain of selects.

    Selects fuse with their neighbours; a gather or a reduction would each be a separate kernel,
    and in a scalar loop the count of kernels is the cost.
    """
    out = values[0]
    for i in range(1, values.shape[0]):
        out = jnp.where(index == i, values[i], out)
    return out


def _step(spec: GridSpec, tables: RegionTables, fixed, distance, params: GridParams,
          carry: _Carry, u, start) -> _Carry:
    """One step of one item: ``u`` the step's uniform, ``start`` the vertex where the episode
    starts if this step begins one; ``fixed`` the fixed rows, ``distance`` the goal distances.
    The caller runs steps only while the item's episode target is not reached."""
    n_actions = carry.rows.shape[1] - _LEARNED_EXTRA
    position = jnp.where(carry.position < 0, start, carry.position)
    epsilon, gamma = learning.exploration(spec.schedule, params.hyper, carry.episodes)

    learned_here = carry.rows[position]
    values = learned_here[:n_actions]
    action = learning.epsilon_greedy(u, epsilon, jnp.argmax(values).astype(jnp.int32), n_actions)
    axis, direction = action_move(action)
    stride = _select(tables.strides, axis)
    fixed_here = fixed[position]
    hit = ((fixed_here[_EDGES].astype(jnp.int32) >> action) & 1) == 1
    following = jnp.where(hit, position, position + direction * stride)
    learned_there = carry.rows[following]
    here, there = (fixed_here, None), (fixed[following], None)
    if spec.reward == "thermal":
        here, there = (here[0], distance[position]), (there[0], distance[following])
    done = (there[0][_GOAL] > 0) & ~hit

    r = reward(spec, params, here, there, hit, done)
    bootstrap = jnp.where(done, 0.0, gamma * jnp.max(learned_there[:n_actions]))
    delta = params.hyper.alpha * (r + bootstrap - _select(values, action))
    column = jnp.arange(carry.rows.shape[1])
    increment = jnp.where(column == action, delta, 0.0) + jnp.where(column == n_actions, 1.0, 0.0)
    new_here = learned_here + increment.astype(carry.rows.dtype)
    rows = jax.lax.dynamic_update_slice(carry.rows, new_here[None], (position, jnp.int32(0)))

    found = jnp.int32(-1)
    if spec.reward == "thermal":
        found = jnp.where(done & (there[1] > 0), following, -1)

    step = carry.step + 1
    ended = done | (step >= params.max_steps)
    return _Carry(
        rows=rows,
        position=jnp.where(ended, -1, following),
        step=jnp.where(ended, 0, step),
        episodes=carry.episodes + ended.astype(jnp.int32),
        steps=carry.steps + 1,
        found=found,
    )


def _record_goal(tables: RegionTables, distance, goal_vertex):
    """Distances to the nearest goal found so far, after finding ``goal_vertex`` (Eq. 10.2)."""
    offset = tables.coords - tables.coords[goal_vertex]
    return jnp.minimum(distance, jnp.sqrt(jnp.sum(offset * offset, axis=-1)).astype(distance.dtype))


def _run_until_event(spec, tables, fixed, distance, params, carry: _Carry, uniforms, index,
                     starts, first_episode, target_episodes):
    """Steps on ``uniforms[index:]`` until they run out, the target is reached, or a step finds
    a new goal (the goal distances must then change before the next step)."""
    last = starts.shape[0] - 1

    def going(state):
        inner, i = state
        return (i < uniforms.shape[0]) & (inner.found < 0) & (inner.episodes < target_episodes)

    def one_step(state):
        inner, i = state
        start = starts[jnp.clip(inner.episodes - first_episode, 0, last)]
        inner = _step(spec, tables, fixed, distance, params, inner, uniforms[i], start)
        return inner, i + 1

    return jax.lax.while_loop(going, one_step, (carry._replace(found=jnp.int32(-1)), index))


def _absorb_event(tables, distance, carry: _Carry):
    """Update the goal distances if the last step found a new goal."""
    distance = jax.lax.cond(
        carry.found >= 0,
        lambda d: _record_goal(tables, d, carry.found),
        lambda d: d,
        distance,
    )
    return distance, carry._replace(found=jnp.int32(-1))


def run_steps(spec: GridSpec, tables: RegionTables, params: GridParams, state: GridState,
              uniforms, start_uniforms, target_episodes) -> GridState:
    """Consume ``uniforms`` ``(T,)``, one a step, until ``target_episodes`` episodes are done.

    The ``k``-th episode finished in this call is followed by an episode that starts from the
    non-goal vertex ``starts[floor(u * n)]`` with ``u = start_uniforms[k]`` (the first episode
    too, when the call begins between episodes, as :func:`learn_item` always does).
    """
    fixed = _fixed_rows(tables, state.q.dtype)
    starts = tables.starts[uniform_index(start_uniforms, tables.n_starts)]

    def going(outer):
        inner, _, index = outer
        return (index < uniforms.shape[0]) & (inner.episodes < target_episodes)

    def run(outer):
        inner, distance, index = outer
        inner, index = _run_until_event(spec, tables, fixed, distance, params, inner, uniforms,
                                        index, starts, state.episodes, target_episodes)
        distance, inner = _absorb_event(tables, distance, inner)
        return inner, distance, index

    carry, distance, _ = jax.lax.while_loop(
        going, run, (_to_carry(state), state.goal_distance, jnp.int32(0))
    )
    return _from_carry(carry, distance, state)


def start_uniforms(key, block_episodes: int, dtype=jnp.float32):
    """The start uniforms of a block's episodes, ``(block_episodes,)``: stream 0 of the block's
    key (:func:`mgap_jax.core.learning.block_uniforms`)."""
    return learning.block_uniforms(key, 0, (block_episodes,), dtype)


def chunk_uniforms(key, chunk_index, chunk: int, dtype=jnp.float32):
    """The step uniforms of chunk ``chunk_index`` of a block, ``(chunk,)`` in [0, 1): stream
    ``chunk_index + 1`` of the block's key, 24 random bits each (exact in float32)."""
    return learning.block_uniforms(key, chunk_index + 1, (chunk,), dtype, bits=24)


def learn_item(spec: GridSpec, tables: RegionTables, params: GridParams, state: GridState,
               key, target_episodes) -> GridState:
    """Learn until ``target_episodes`` episodes are finished on this level (one item).

    The block's numbers are :func:`start_uniforms` for the starts and :func:`chunk_uniforms`
    for the steps, so the result equals :func:`run_steps` on those numbers laid end to end.
    ``target_episodes`` may exceed the episodes already finished by at most
    ``spec.block_episodes``.
    """
    dtype = state.q.dtype
    fixed = _fixed_rows(tables, dtype)
    starts = tables.starts[uniform_index(start_uniforms(key, spec.block_episodes, dtype),
                                         tables.n_starts)]

    def going(outer):
        return outer[0].episodes < target_episodes

    def run(outer):
        inner, distance, uniforms, index, chunk_index = outer
        inner, index = _run_until_event(spec, tables, fixed, distance, params, inner, uniforms,
                                        index, starts, state.episodes, target_episodes)
        distance, inner = _absorb_event(tables, distance, inner)
        spent = index >= spec.chunk
        uniforms = jax.lax.cond(
            spent & (inner.episodes < target_episodes),
            lambda: chunk_uniforms(key, chunk_index + 1, spec.chunk, dtype),
            lambda: uniforms,
        )
        return (inner, distance, uniforms, jnp.where(spent, 0, index),
                jnp.where(spent, chunk_index + 1, chunk_index))

    outer = (_to_carry(state), state.goal_distance, chunk_uniforms(key, 0, spec.chunk, dtype),
             jnp.int32(0), jnp.int32(0))
    carry, distance, *_ = jax.lax.while_loop(going, run, outer)
    return _from_carry(carry, distance, state)


def _learn_batch(spec: GridSpec, tables: RegionTables, params: GridParams, state: GridState,
                 keys, target_episodes) -> GridState:
    batch, regions = keys.shape[:2]
    n_vertices = tables.metric.shape[1]
    chex.assert_shape(tables.metric, (regions, n_vertices))
    chex.assert_shape(state.q, (batch, regions, n_vertices, None))
    chex.assert_shape([state.visits, state.goal_distance], (batch, regions, n_vertices))
    chex.assert_shape([target_episodes, params.hyper.alpha, params.max_steps], (batch, regions))
    flat = jax.tree_util.tree_map(lambda a: a.reshape((batch * regions,) + a.shape[2:]),
                                  (params, state, keys, target_episodes))
    region_of_item = jnp.tile(jnp.arange(regions, dtype=jnp.int32), batch)

    def one(item):
        item_params, item_state, item_key, item_target, region = item
        item_tables = jax.tree_util.tree_map(lambda a: a[region], tables)
        return learn_item(spec, item_tables, item_params, item_state, item_key, item_target)

    # the callers resolve "auto" for the state's platform (GridSpec.resolved)
    size = learning.items_per_group(spec.items_in_parallel, batch * regions,
                                    learning.platform_of())
    out = jax.lax.map(one, (*flat, region_of_item), batch_size=size)
    return jax.tree_util.tree_map(lambda a: a.reshape((batch, regions) + a.shape[1:]), out)


# The same program twice: donating the state (accelerators) and keeping it (CPU).
_learn_batch_kept = jax.jit(_learn_batch, static_argnums=0)
_learn_batch_donated = jax.jit(_learn_batch, static_argnums=0, donate_argnums=3)


def learn_batch(spec: GridSpec, tables: RegionTables, params: GridParams, state: GridState,
                keys, target_episodes) -> GridState:
    """Learn a batch of runs x regions until each reaches its episode target (one compiled
    call).

    Args:
      spec: static choices (:class:`GridSpec`); its ``items_in_parallel`` is resolved for the
        platform the state lives on (:meth:`GridSpec.resolved`).
      tables: :class:`RegionTables` stacked over regions, leading axis ``R``
        (:func:`region_tables`).
      params: :class:`GridParams` with leading axes ``(B, R)`` (:func:`grid_params`).
      state: :class:`GridState` with leading axes ``(B, R)`` (:meth:`GridLearner.init_state`).
        On a CPU it is left as it is and may be used again; on an accelerator its buffers are
        donated to the result: the state passed in is consumed (its arrays are deleted), so
        keep the returned state, or pass a copy.
      keys: ``(B, R)`` PRNG keys of this block.
      target_episodes: ``(B, R)`` int32, episodes to have finished on this level when the block
        returns; an item whose target is already met (a stopped run or region) does nothing.

    Returns:
      The new :class:`GridState`, leading axes ``(B, R)``.

    Examples:
      Two runs of one region, from the public builders:

      >>> from mgap_jax.core.grids import Grid
      >>> grid = Grid.make((0.0, 0.0), (4.0, 4.0), (1.0, 1.0))
      >>> metric = -((grid.vertices() - 2.0) ** 2).sum(axis=1)
      >>> tables = region_tables([grid], [metric], [metric >= -1.0])
      >>> spec = GridSpec(block_episodes=50)
      >>> params = grid_params((2, 1), goal_value=0.0, max_steps=40)
      >>> state = GridLearner(spec, tables).init_state(2)
      >>> keys = jax.random.split(jax.random.key(0), 2).reshape(2, 1)
      >>> state = learn_batch(spec, tables, params, state, keys, jnp.full((2, 1), 50))
      >>> state.episodes.tolist()
      [[50], [50]]
    """
    platform = learning.platform_of(state)
    spec = spec.resolved(int(np.prod(np.shape(keys)[:2])), platform)
    compiled = _learn_batch_donated if learning.donates(platform) else _learn_batch_kept
    return compiled(spec, tables, params, state, keys, target_episodes)


_SHARDED: dict = {}


def learn_runs(spec: GridSpec, tables: RegionTables, params: GridParams, state: GridState,
               keys, target_episodes, devices=None) -> GridState:
    """:func:`learn_batch` with the runs axis split over ``devices`` (default: every local
    device of the default backend), each device learning its share of the runs at the same
    time (``jax.shard_map``). Runs are independent items, so the result does not depend on the
    number of devices; with one device, or a run count that the device count does not divide,
    this is :func:`learn_batch`. On a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=N``
    set before JAX starts gives ``N`` devices (one per core)."""
    devices = tuple(jax.local_devices() if devices is None else devices)
    if len(devices) < 2 or keys.shape[0] % len(devices):
        return learn_batch(spec, tables, params, state, keys, target_episodes)
    platform = devices[0].platform
    spec = spec.resolved(keys.shape[0] // len(devices) * keys.shape[1], platform)
    compiled = _SHARDED.get((spec, devices))
    if compiled is None:
        mesh = Mesh(np.array(devices), ("runs",))
        split = jax.shard_map(partial(_learn_batch, spec), mesh=mesh,
                              in_specs=(P(), P("runs"), P("runs"), P("runs"), P("runs")),
                              out_specs=P("runs"), check_vma=False)
        donate = (2,) if learning.donates(platform) else ()
        compiled = _SHARDED[(spec, devices)] = jax.jit(split, donate_argnums=donate)
    return compiled(tables, params, state, keys, target_episodes)


@dataclass(frozen=True, eq=False)
class GridLearner:
    """The grid learner of one level's regions, a :class:`mgap_jax.core.learning.TabularLearner`.

    Its items are runs x regions: a state has leading axes ``(B, R)``, each region's tables
    padded to the same vertex count ``V``; ``learn`` is :func:`learn_runs` (one compiled call,
    the runs split over ``devices`` when there are several).

    Attributes:
      spec: the static choices (:class:`GridSpec`).
      tables: :class:`RegionTables` stacked over the ``R`` regions.
      devices: where the runs learn (default: every local device, :func:`learn_runs`).
    """

    spec: GridSpec
    tables: RegionTables
    devices: tuple | None = None

    @property
    def n_vertices(self) -> int:
        """Vertices per region after padding, ``V``."""
        return int(self.tables.metric.shape[1])

    @property
    def n_actions(self) -> int:
        """``2N``: a step down and up each axis."""
        return 2 * int(self.tables.shape.shape[-1])

    def init_state(self, runs: int, q=None, dtype=None) -> GridState:
        """A fresh state ``(runs, R)``; ``q`` ``(runs, R, V, 2N)`` the initial action values
        (zero by default); ``dtype`` that of the tables' metric by default. Every item's
        arrays are its own copy (on an accelerator the state is donated to
        :func:`learn_batch`)."""
        dtype = self.tables.metric.dtype if dtype is None else dtype
        regions = self.tables.metric.shape[0]
        fresh = init_state(self.n_vertices, self.n_actions, dtype)
        state = jax.tree_util.tree_map(
            lambda a: jnp.array(np.broadcast_to(a, (runs, regions) + a.shape)), fresh
        )
        if q is not None:
            chex.assert_shape(q, (runs, regions, self.n_vertices, self.n_actions))
            state = state._replace(q=jnp.asarray(q, dtype))
        return state

    def learn(self, params: GridParams, state: GridState, keys, target_episodes=None
              ) -> GridState:
        """:func:`learn_runs` until each item has ``target_episodes`` ``(B, R)`` episodes (by
        default one block more, ``spec.block_episodes``, than it has)."""
        if target_episodes is None:
            target_episodes = state.episodes + self.spec.block_episodes
        return learn_runs(self.spec, self.tables, params, state, keys,
                          jnp.asarray(target_episodes, jnp.int32), self.devices)

    def greedy_policy(self, q) -> jax.Array:
        """``argmax_a Q`` per vertex (:func:`mgap_jax.core.learning.greedy_policy`)."""
        return learning.greedy_policy(q)
