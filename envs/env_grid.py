"""The grid problems (thermal location, airfoil and wing morphing) as gymnax-compatible
environments: the agent moves on one level's grid as the dissertation's learner does.

The state is the vertex, as integer grid coordinates ``cell`` ``(N,)`` of the level's grid (the
finest level of the problem's preset by default); action ``a`` moves to the neighbour of
:func:`mgap_jax.core.grids.action_move` (``2i``: ``-h_i``, ``2i + 1``: ``+h_i``), a move past
the grid's edge is refused (the agent stays and gets the boundary reward); the reward is the
grid learner's own (:func:`mgap_jax.core.qlearning.reward`: sparse, gradient or thermal); an
episode ends at a goal vertex (the level's pseudo-goals: every condition of the goal, band ranges
at the level's goal range) or after ``max_steps`` steps (the learner's default,
``4 * sum(grid shape)``); it starts at a vertex drawn uniformly from the non-goal vertices, as the
learner's episodes start. The observation is the vertex's normalized coordinates
``cell / (shape - 1)`` in ``[0, 1]^N``.

The physics at a vertex (the metric, the goal test and the thermal's sink flag) is either
evaluated inside the step (``physics="live"``: the updraft model, or the panel method batched
over the environments) or read from a table of every vertex of the grid (``physics="table"``,
one gather), the same numbers either way. The table is :class:`GridTable`, a leaf of the
parameters; :meth:`GridEnvironment.tabulate` recomputes it from the parameters' physics
(traceable, so a batch of parameters can be tabulated under :func:`jax.vmap`).

The thermal reward (Eq. 10.2) needs the goals found so far: the state keeps the last
``goal_memory`` goal vertices reached (16 by default), carried over the resets as the learner
carries its goal distances over its episodes; with no more distinct goals found than that, the
reward is the learner's exactly.

In live mode a reset draws vertices uniformly until one is not a goal (at most
``START_TRIES`` draws; the last is taken if all were goals).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core import qlearning
from mgap_jax.core.grids import Grid, action_move

from .environment import Box, Discrete, Environment

__all__ = ["START_TRIES", "GridEnvParams", "GridEnvState", "GridEnvironment", "GridTable",
           "max_steps_default"]

#: Most vertices a live reset draws looking for a non-goal start.
START_TRIES = 64
_F = jnp.float32


@dataclass(frozen=True)
class GridTable:
    """The physics at every vertex of the grid, in flat (C-order) index order.

    Attributes
    ----------
    metric : jax.Array
        ``(V,)`` the reward's metric.
    goal : jax.Array
        ``(V,)`` bool, the vertex is a goal of the level.
    sink : jax.Array
        ``(V,)`` bool, the vertex lies in the uniform sink (thermals; False elsewhere).
    starts : jax.Array
        ``(V,)`` int32, the non-goal vertices first.
    n_starts : jax.Array
        ``()`` int32, how many of ``starts`` are non-goal vertices.
    rows : jax.Array
        ``(V, 3)`` float32 ``(metric, goal, sink)`` per vertex: what a step reads, one gather.
    start_rows : jax.Array
        ``(V, N + 2)`` float32 ``(cell..., metric, sink)`` of ``starts[k]``: what a reset reads,
        one gather (grid coordinates are exact in float32 below ``2^24``).
    """

    metric: jax.Array
    goal: jax.Array
    sink: jax.Array
    starts: jax.Array
    n_starts: jax.Array
    rows: jax.Array
    start_rows: jax.Array


jax.tree_util.register_dataclass(GridTable, data_fields=["metric", "goal", "sink", "starts",
                                                         "n_starts", "rows", "start_rows"],
                                 meta_fields=[])


@dataclass(frozen=True)
class GridEnvParams:
    """Parameters of a grid environment (a pytree).

    Attributes
    ----------
    physics : pytree
        The problem's physical constants (:class:`env_thermal.ThermalPhysics`,
        :class:`env_morphing.AirfoilPhysics`, :class:`env_morphing.WingPhysics`).
    lower : jax.Array
        ``(N,)`` the grid's lower bounds (the states' units).
    spacing : jax.Array
        ``(N,)`` the level's spacing.
    goal_values : jax.Array
        ``(C,)`` each goal condition's value (the first is the primary's: the reward's goal).
    goal_ranges : jax.Array
        ``(C,)`` each band condition's range at this level (ignored for one-sided limits).
    boundary_reward, goal_reward, sink_scale : jax.Array
        The learner's rewards: a refused move, a goal (sparse reward), the scale of Eq. 10.2.
    table : GridTable or None
        The physics at every vertex (``physics="table"``); ``None`` in live mode.
    shape : tuple of int
        Vertices per axis (static).
    max_steps : int
        Steps after which an episode ends (static).
    goal_memory : int
        Goal vertices the state remembers for the thermal reward (static; 0 for the others).
    """

    physics: Any
    lower: jax.Array
    spacing: jax.Array
    goal_values: jax.Array
    goal_ranges: jax.Array
    boundary_reward: jax.Array
    goal_reward: jax.Array
    sink_scale: jax.Array
    table: GridTable | None
    shape: tuple[int, ...]
    max_steps: int
    goal_memory: int = 0

    @property
    def upper(self) -> jax.Array:
        """``(N,)`` the grid's upper bounds."""
        return self.lower + self.spacing * (jnp.asarray(self.shape, _F) - 1.0)


jax.tree_util.register_dataclass(
    GridEnvParams,
    data_fields=["physics", "lower", "spacing", "goal_values", "goal_ranges", "boundary_reward",
                 "goal_reward", "sink_scale", "table"],
    meta_fields=["shape", "max_steps", "goal_memory"],
)


class GridEnvState(NamedTuple):
    """The state of a grid environment.

    Attributes
    ----------
    cell : jax.Array
        ``(N,)`` int32, the vertex's grid coordinates.
    time : jax.Array
        ``()`` int32, steps taken in the episode.
    metric : jax.Array
        ``()`` the metric at the vertex.
    sink : jax.Array
        ``()`` bool, the vertex lies in the uniform sink.
    memory : jax.Array
        ``(N, goal_memory)`` the goal vertices found, one per column (physical coordinates; the
        oldest replaced first).
    found : jax.Array
        ``()`` int32, distinct goal vertices found so far (kept over resets).
    """

    cell: jax.Array
    time: jax.Array
    metric: jax.Array
    sink: jax.Array
    memory: jax.Array
    found: jax.Array


def checked_level(level, levels: int) -> int:
    """``level`` as an int in ``1..levels`` (the preset's AAG levels), else a one-line
    ``ValueError`` naming it."""
    if isinstance(level, bool) or not isinstance(level, int | np.integer) or not (
            1 <= int(level) <= levels):
        raise ValueError(f"level: expected an integer from 1 to {levels} (the preset's AAG "
                         f"levels), got {level!r}")
    return int(level)


#: Vertices a grid environment may have: its flat vertex index is an int32.
MAX_VERTICES = 2**31 - 1


def compacted(reset_env: Callable, fraction: float = 1 / 8) -> Callable:
    """``resets(done, key, params)``: ``reset_env(key, params)`` which, under :func:`jax.vmap`
    over environments, computes the resets of the lanes that are ``done`` only.

    Up to ``ceil(fraction * B)`` done lanes of a batch of ``B`` are gathered and reset together
    (the others' outputs are zeros: :meth:`Environment.step` never takes them); when more are
    done, every lane is reset, as without it. Each lane's reset depends on its own key only, so
    the resets taken are the same numbers either way. For environments whose reset is dear (the
    live panel methods, where a reset draws until it finds a start that is not a goal, and
    every draw is a solve).
    """

    @jax.custom_batching.custom_vmap
    def resets(done, key, params):
        del done
        return reset_env(key, params)

    @resets.def_vmap
    def rule(axis_size, in_batched, done, key, params):
        done_batched, key_batched, params_batched = in_batched
        key = key if key_batched else jnp.broadcast_to(key, (axis_size,) + key.shape)
        params_axes = jax.tree_util.tree_map(lambda b: 0 if b else None, params_batched)
        every = jax.vmap(reset_env, in_axes=(0, params_axes))
        shapes = jax.eval_shape(every, key, params)
        if not done_batched:
            return every(key, params), jax.tree_util.tree_map(lambda _: True, shapes)
        capacity = max(1, math.ceil(fraction * axis_size))

        def some():
            lanes = jnp.nonzero(done, size=capacity, fill_value=0)[0]
            picked = jax.tree_util.tree_map(lambda x, b: x[lanes] if b else x, params,
                                            params_batched)
            out = jax.vmap(reset_env, in_axes=(0, params_axes))(key[lanes], picked)
            # a lane repeated by the fill value gets its own reset again
            return jax.tree_util.tree_map(
                lambda v, shape: jnp.zeros(shape.shape, shape.dtype).at[lanes].set(v),
                out, shapes)

        out = jax.lax.cond(jnp.sum(done) <= capacity, some, lambda: every(key, params))
        return out, jax.tree_util.tree_map(lambda _: True, shapes)

    return resets


def max_steps_default(shape: tuple[int, ...]) -> int:
    """The learner's episode length, ``4 * sum(shape)`` (``learning.max_steps = 0``)."""
    return 4 * int(sum(shape))


class GridEnvironment(Environment):
    """A grid problem as an environment (module docstring).

    Parameters
    ----------
    name : str
        The registered name.
    params : GridEnvParams
        The default parameters.
    coefficients : callable
        ``coefficients(points, physics) -> {name: (B,)}`` the physics at points ``(B, N)`` (states'
        units), traceable; for one point under :func:`jax.vmap` it is called with ``B = 1``.
    point_coefficients : callable, optional
        The same for one point ``(N,)`` (``{name: ()}``), e.g. one that batches the panel method
        over a vmap (:func:`jax.custom_batching.custom_vmap`); default: ``coefficients`` of one
        point.
    metric : str
        The coefficient the reward's metric is.
    conditions : tuple of (str, str)
        ``(coefficient, kind)`` of each goal condition (``band``, ``at_least``, ``at_most``).
    reward : str
        The learner's reward kind (:data:`mgap_jax.core.qlearning.REWARDS`).
    live : bool
        Evaluate the physics inside the step (else read ``params.table``).
    sink : str, optional
        The coefficient that flags the uniform sink (thermals).
    compact_resets : bool
        Live physics only: under a vmap, compute the resets of the environments that are done
        only (:func:`compacted`), for physics whose every draw is dear (the panel methods).

    Attributes
    ----------
    problem : mgap_jax.core.problem.GridProblem
        The problem the environment was made from (set by :func:`mgap_jax.envs.make`).
    level : int
        The AAG level of its grid (set by :func:`mgap_jax.envs.make`).
    spec : mgap_jax.core.qlearning.GridSpec
        The learner's static choices (its ``reward`` kind).
    """

    problem: Any = None
    level: int = 1

    deterministic = True  # the key only draws the resets

    def __init__(self, name: str, params: GridEnvParams, coefficients: Callable,
                 metric: str, conditions: tuple[tuple[str, str], ...], reward: str, live: bool,
                 point_coefficients: Callable | None = None, sink: str | None = None,
                 compact_resets: bool = False):
        self.name = name
        self._params = params
        self.coefficients = coefficients
        self.point_coefficients = point_coefficients or (
            lambda p, physics: {k: v[0] for k, v in coefficients(p[None], physics).items()})
        self.metric = metric
        self.conditions = tuple(conditions)
        self.spec = qlearning.GridSpec(reward=reward)
        self.live = bool(live)
        self.sink = sink
        if compact_resets and live:
            self.resets = compacted(self.reset_env)
        if not live and params.table is None:
            raise ValueError("params.table: a table environment needs the table of the grid")
        vertices = math.prod(params.shape)
        if vertices > MAX_VERTICES:
            raise ValueError(f"{name}: the grid {params.shape} has {vertices:,} vertices, more "
                             f"than its int32 index addresses ({MAX_VERTICES:,}): choose a "
                             "coarser level or a smaller box")

    # ------------------------------------------------------------------ the grid

    @property
    def default_params(self) -> GridEnvParams:
        return self._params

    @property
    def grid(self) -> Grid:
        """The level's grid of the default parameters (host)."""
        p = self._params
        lower = np.asarray(p.lower, np.float64)
        spacing = np.asarray(p.spacing, np.float64)
        upper = lower + spacing * (np.asarray(p.shape) - 1)
        return Grid.make(lower, upper, spacing)

    def coordinates(self, cell, params: GridEnvParams) -> jax.Array:
        """Physical coordinates ``(..., N)`` of integer grid coordinates ``cell``."""
        return params.lower + jnp.asarray(cell, _F) * params.spacing

    def flat_index(self, cell, params: GridEnvParams) -> jax.Array:
        """The C-order flat index of ``cell`` ``(..., N)``."""
        strides = np.cumprod((1,) + tuple(params.shape[:0:-1]))[::-1]
        return jnp.sum(jnp.asarray(cell, jnp.int32) * jnp.asarray(strides, jnp.int32), axis=-1)

    def cell_of(self, index, params: GridEnvParams) -> jax.Array:
        """Integer grid coordinates ``(..., N)`` of flat indices."""
        out, rest = [], jnp.asarray(index, jnp.int32)
        for n in params.shape[::-1]:
            out.append(rest % n)
            rest = rest // n
        return jnp.stack(out[::-1], axis=-1)

    # ------------------------------------------------------------------ physics

    def goal_test(self, coefficients: Mapping[str, jax.Array], params: GridEnvParams):
        """The conjunction of the goal's conditions on ``coefficients``."""
        ok = jnp.ones(jnp.shape(coefficients[self.metric]), bool)
        for k, (name, kind) in enumerate(self.conditions):
            c = coefficients[name]
            value, width = params.goal_values[k], params.goal_ranges[k]
            if kind == "band":
                ok &= jnp.abs(c - value) <= width
            elif kind == "at_least":
                ok &= c >= value
            else:
                ok &= c <= value
        return ok

    def features(self, cell, params: GridEnvParams):
        """``(metric, goal, sink)`` at the vertex ``cell`` ``(N,)``: live or from the table."""
        if not self.live:
            row = params.table.rows[self.flat_index(cell, params)]
            return row[0], row[1] > 0, row[2] > 0
        c = self.point_coefficients(self.coordinates(cell, params), params.physics)
        sink = c[self.sink] if self.sink else jnp.zeros((), bool)
        return c[self.metric].astype(_F), self.goal_test(c, params), sink

    def tabulate(self, params: GridEnvParams, chunk: int = 4096) -> GridEnvParams:
        """``params`` with the table of every vertex computed from ``params.physics``
        (traceable: under :func:`jax.vmap` over a batch of parameters, a batch of tables)."""
        size = int(np.prod(params.shape))
        index = jnp.arange(size, dtype=jnp.int32)
        points = self.coordinates(self.cell_of(index, params), params)
        if size <= chunk:
            c = self.coefficients(points, params.physics)
        else:
            pad = (-size) % chunk
            padded = jnp.concatenate([points, jnp.broadcast_to(points[:1], (pad,) +
                                                               points.shape[1:])])
            blocks = padded.reshape(-1, chunk, points.shape[-1])
            c = jax.lax.map(lambda b: self.coefficients(b, params.physics), blocks)
            c = {k: v.reshape(-1)[:size] for k, v in c.items()}
        return dataclasses.replace(params, table=self.table_of(c, params))

    def table_of(self, coefficients: Mapping[str, Any], params: GridEnvParams) -> GridTable:
        """The :class:`GridTable` of the coefficients of every vertex (flat order)."""
        c = {k: jnp.asarray(v) for k, v in coefficients.items()}
        goal = self.goal_test(c, params)
        sink = c[self.sink].astype(bool) if self.sink else jnp.zeros(goal.shape, bool)
        starts = jnp.argsort(goal, stable=True).astype(jnp.int32)
        metric = c[self.metric].astype(_F)
        rows = jnp.stack([metric, goal.astype(_F), sink.astype(_F)], axis=-1)
        start_rows = jnp.concatenate(
            [self.cell_of(starts, params).astype(_F), rows[starts][:, [0, 2]]], axis=-1)
        return GridTable(metric=metric, goal=goal, sink=sink, starts=starts,
                         n_starts=jnp.sum(~goal).astype(jnp.int32), rows=rows,
                         start_rows=start_rows)

    # ------------------------------------------------------------------ the environment

    def observation(self, cell, params: GridEnvParams) -> jax.Array:
        """``cell / (shape - 1)`` in ``[0, 1]^N``."""
        top = jnp.maximum(jnp.asarray(params.shape, _F) - 1.0, 1.0)
        return jnp.asarray(cell, _F) / top

    def reset_env(self, key, params: GridEnvParams):
        n = len(params.shape)
        if not self.live:
            table = params.table
            u = jax.random.uniform(key, (), _F)
            pick = jnp.minimum((u * table.n_starts).astype(jnp.int32),
                               jnp.maximum(table.n_starts - 1, 0))
            row = table.start_rows[pick]
            cell, metric, sink = row[:n].astype(jnp.int32), row[n], row[n + 1] > 0
        else:
            top = jnp.asarray(params.shape, jnp.int32)

            def draw(k):
                cell = jax.random.randint(k, (n,), 0, top)
                return (cell,) + tuple(self.features(cell, params))

            def going(carry):
                tries, _, _, _, goal, _ = carry
                return goal & (tries < START_TRIES)

            def again(carry):
                tries, k, *_ = carry
                k, sub = jax.random.split(k)
                return (tries + 1, k) + draw(sub)

            k0, k1 = jax.random.split(key)
            first = (jnp.int32(1), k0) + draw(k1)
            _, _, cell, metric, _, sink = jax.lax.while_loop(going, again, first)
        state = GridEnvState(
            cell=cell.astype(jnp.int32), time=jnp.int32(0), metric=jnp.asarray(metric, _F),
            sink=jnp.asarray(sink, bool),
            memory=jnp.zeros((n, params.goal_memory), _F), found=jnp.int32(0))
        return self.observation(state.cell, params), state

    def carry_over(self, reset_state: GridEnvState, stepped_state: GridEnvState):
        """The goals found outlive the episode (the learner's goal distances, Eq. 10.2)."""
        return reset_state._replace(memory=stepped_state.memory, found=stepped_state.found)

    def goal_distance(self, point, state: GridEnvState, params: GridEnvParams):
        """Distance from ``point`` ``(N,)`` to the nearest goal found (``inf`` before the
        first)."""
        if params.goal_memory == 0:
            return jnp.asarray(jnp.inf, _F)
        # unrolled over the slots and the axes: elementwise operations only, which fuse into
        # one loop over a vmapped batch (a reduction over the short slot axis would not)
        nearest = jnp.asarray(jnp.inf, _F)
        for k in range(params.goal_memory):
            d2 = sum((state.memory[i, k] - point[i]) ** 2 for i in range(point.shape[0]))
            nearest = jnp.where(k < state.found, jnp.minimum(nearest, d2), nearest)
        return jnp.sqrt(nearest)

    def step_env(self, key, state: GridEnvState, action, params: GridEnvParams):
        del key
        n = len(params.shape)
        axis, direction = action_move(jnp.asarray(action, jnp.int32))
        moved = state.cell + jnp.where(jnp.arange(n) == axis, direction, 0)
        hit = jnp.any((moved < 0) | (moved >= jnp.asarray(params.shape, jnp.int32)))
        cell = jnp.where(hit, state.cell, moved).astype(jnp.int32)
        metric, goal, sink = self.features(cell, params)
        reached = goal & ~hit

        here_point = self.coordinates(state.cell, params)
        there_point = self.coordinates(cell, params)
        d_here = self.goal_distance(here_point, state, params)
        d_there = self.goal_distance(there_point, state, params)
        zero = jnp.zeros((), _F)
        # the learner's fixed row of a vertex: (metric, goal, sink)
        here = (jnp.stack([state.metric, zero, state.sink.astype(_F)]), d_here)
        there = (jnp.stack([metric, reached.astype(_F), sink.astype(_F)]), d_there)
        learner = qlearning.GridParams(hyper=None, goal_value=params.goal_values[0],
                                       boundary_reward=params.boundary_reward,
                                       goal_reward=params.goal_reward,
                                       sink_scale=params.sink_scale, max_steps=params.max_steps)
        reward = qlearning.reward(self.spec, learner, here, there, hit, reached).astype(_F)

        memory, found = state.memory, state.found
        if params.goal_memory:
            new = reached & (d_there > 0)  # a goal not found before
            slot = found % params.goal_memory
            column = jnp.arange(params.goal_memory)[None, :] == slot
            memory = jnp.where(new & column, there_point[:, None], memory)
            found = found + new.astype(jnp.int32)
        time = state.time + 1
        done = reached | (time >= params.max_steps)
        new_state = GridEnvState(cell=cell, time=time, metric=metric, sink=jnp.asarray(sink, bool),
                                 memory=memory, found=found)
        info = {"goal": reached, "hit": hit, "metric": metric}
        return self.observation(cell, params), new_state, reward, done, info

    def action_space(self, params=None) -> Discrete:
        params = self._params if params is None else params
        return Discrete(2 * len(params.shape))

    def observation_space(self, params=None) -> Box:
        params = self._params if params is None else params
        return Box(0.0, 1.0, (len(params.shape),))

