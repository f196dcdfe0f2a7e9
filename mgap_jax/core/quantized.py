"""Quantized multi-level Q-learning for dynamic systems (Lampton 2009, Ch. VII.B-C; SPEC 2, 3).

The grid learner of :mod:`mgap_jax.core.qlearning` moves between the vertices of box regions. A
dynamic system is *quantized* instead: it is simulated in continuous time, and every decision
interval the state is noted and the Q-learning update is applied at the **nearest vertex** of the
level's grid ("quantized rather than discretized", Ch. VII.B). A problem
(:class:`QuantizedProblem`) supplies

- a jittable ``step(state, action_value) -> state`` over one decision interval,
- ``coordinates(state)``: the projection of the state onto the *learning coordinates*,
- ``initial_state(coordinates)``: a state with the given learning coordinates,
- the storage ``extent`` of the learning coordinates (states beyond it are stored at the edge
  vertex), and per level (:class:`Level`) an action set (values handed to ``step``), a
  quantization (spacing per learning coordinate), a goal region, an outer region and a start
  region.

The goal, outer and start regions of a level are :class:`Polyhedron` sets: intersections of a box
and linear strips ``|a . s - b| <= w`` in the learning coordinates, so they serialize and their
extents are exact linear programs. (They are not the Regions Of Interest of the grid learner,
:class:`mgap_jax.core.regions.Region`, which are grids refined around pseudo-goals.)

Rewards (Table VII generalized): ``+1`` when the state after the step is in the level's goal
region, ``0`` elsewhere inside its outer region, ``-1`` on leaving the outer region, which ends
the episode (no bootstrap); an episode also ends, without being terminal, after ``max_steps``
decisions. The goal is not terminal: the agent is rewarded for *staying* there.

Learning (:class:`QuantizedLearner`, :func:`learn_quantized_level`, :func:`learn`): one-step
Q-learning (Eq. 2.16) with epsilon-greedy exploration, epsilon (the probability of a random
action, SPEC 1) annealed linearly from ``epsilon_start`` to ``epsilon_end`` over
``epsilon_episodes`` episodes of the level. The learner is one of the two
:class:`mgap_jax.core.learning.TabularLearner` implementations: its rates are the shared
:class:`mgap_jax.core.learning.Hyper`, its schedule :func:`mgap_jax.core.learning.exploration`,
its decisions :func:`mgap_jax.core.learning.epsilon_greedy` and its random numbers
:func:`mgap_jax.core.learning.block_uniforms`, as the grid learner's.
A batch of independent runs (seeds) is one compiled call. Each run is a ``lax.while_loop`` over
blocks of ``block_steps`` decisions, each block a ``lax.fori_loop`` over its steps in which
episodes end and restart in place; the random numbers of a block are drawn in one call at its
start (one uniform a step for the action, ``N`` a step for the start state of an episode that
begins there; no per-step key splitting). Blocks are counted in decisions rather than episodes
because episodes batched together wait for the longest of them: here a run only waits at the
very end of a level. On a CPU the runs of the batch go through ``jax.lax.map`` by default
(``runs_in_parallel`` vmaps groups of runs instead: same numbers, same results); there the map is
2.5 to 4 times faster (measured on 2 cores: 2.2 M against 0.85 M decisions per second for a
batch of 8), as for the grid learner, because each run keeps XLA's scalar loop and its table
reads and writes stay plain loads and stores; on an accelerator, vmapping the whole batch is the
choice, and the default there.

Exploration: the dissertation does not give it. **Decision:** epsilon from 1 (fully random) to 0
(greedy) linearly over the first 80 % of each level's episodes (4000 of 5000), then greedy: the
late greedy episodes (1000 decisions each once the level balances) refine the action values along
the controller's own trajectories, which is what the evaluation of Table IX exercises.

Levels (AAG, Ch. III.C and VII.C.2): level ``j`` learns with its own actions and quantization
inside its outer region, each for its own episode budget. **Decision:** a finer level starts
from the coarser level's action values at the nearest coarse vertex (SPEC 3, "knowledge is
kept"), action ``a`` of the fine level taking the values of the coarse action whose value is
nearest to it (+5 N from +15 N); so a fine level begins with the coarse greedy policy (the
direction in which to push), and with the coarse level's value of being inside its goal, an
optimistic start that the fine level's own rewards then correct (:func:`carry_over_nearest`;
the grid learner's :func:`mgap_jax.core.regions.carry_over` interpolates instead, on grids whose
actions are the same on every level). ``carry_over=False`` starts from zero.

The controller (:func:`simulate`) is greedy; at a state it uses the deepest level of the chain
whose outer regions all contain the state (SPEC-ENVS 6.1: outside band 1 level 1, inside band
``j`` level ``j + 1``, inside the last band the last level).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, partial
from pathlib import Path
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import linprog

from mgap_jax.atomic import write_file_atomically
from mgap_jax.core import learning
from mgap_jax.core.grids import Grid
from mgap_jax.core.learning import Hyper, Schedule, float_dtype, make_hyper

# Relative slack when snapping a level's extent onto multiples of its spacing (extents come from
# decimal config values, 2.93 = 58.6 / 20).
_SNAP_TOL = 1e-9


# ------------------------------------------------------------------------------------ regions


@dataclass(frozen=True)
class Strip:
    """The strip ``|normal . s - offset| <= half_width`` in the learning coordinates."""

    normal: tuple[float, ...]
    offset: float
    half_width: float

    def __post_init__(self) -> None:
        if not self.half_width > 0:
            raise ValueError(f"strip: expected a positive half-width, got {self.half_width}")
        if not any(self.normal):
            raise ValueError("strip: the normal must not be zero")


def _namespace(points):
    return np if isinstance(points, np.ndarray | list | tuple | float | int) else jnp


@dataclass(frozen=True)
class Polyhedron:
    """The intersection of the box ``[lower, upper]`` (entries may be infinite) and the strips:
    a convex polyhedron of the learning coordinates, possibly unbounded.

    ``contains`` works on NumPy arrays (returning NumPy) and on JAX arrays (inside jit).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    strips: tuple[Strip, ...] = ()

    def __post_init__(self) -> None:
        if len(self.lower) != len(self.upper):
            raise ValueError(
                f"region: lower and upper differ in length ({len(self.lower)} and "
                f"{len(self.upper)})"
            )
        for strip in self.strips:
            if len(strip.normal) != len(self.lower):
                raise ValueError(
                    f"region: a strip normal has {len(strip.normal)} entries for "
                    f"{len(self.lower)} coordinates"
                )

    @classmethod
    def box(cls, lower: Sequence[float], upper: Sequence[float]) -> Polyhedron:
        return cls(tuple(float(v) for v in lower), tuple(float(v) for v in upper))

    @classmethod
    def everywhere(cls, ndim: int) -> Polyhedron:
        return cls.box([-math.inf] * ndim, [math.inf] * ndim)

    @classmethod
    def strip(cls, normal: Sequence[float], offset: float, half_width: float) -> Polyhedron:
        """The region ``|normal . s - offset| <= half_width`` (no box)."""
        n = len(normal)
        strip = Strip(tuple(float(v) for v in normal), float(offset), float(half_width))
        return cls((-math.inf,) * n, (math.inf,) * n, (strip,))

    @property
    def ndim(self) -> int:
        return len(self.lower)

    def intersect(self, other: Polyhedron) -> Polyhedron:
        if other.ndim != self.ndim:
            raise ValueError(f"region: cannot intersect {self.ndim}-D and {other.ndim}-D regions")
        lower = tuple(max(a, b) for a, b in zip(self.lower, other.lower, strict=True))
        upper = tuple(min(a, b) for a, b in zip(self.upper, other.upper, strict=True))
        strips = self.strips + tuple(s for s in other.strips if s not in self.strips)
        return Polyhedron(lower, upper, strips)

    def contains(self, points):
        """``(...,)`` bool: which of ``points`` ``(..., N)`` lie in the region (edges inside)."""
        xp = _namespace(points)
        points = xp.asarray(points)
        inside = xp.all(
            (points >= xp.asarray(self.lower, points.dtype))
            & (points <= xp.asarray(self.upper, points.dtype)),
            axis=-1,
        )
        for strip in self.strips:
            projection = sum(n * points[..., i] for i, n in enumerate(strip.normal) if n != 0)
            inside = inside & (xp.abs(projection - strip.offset) <= strip.half_width)
        return inside

    def _linear_program(self):
        a_ub, b_ub = [], []
        for strip in self.strips:
            a_ub += [list(strip.normal), [-v for v in strip.normal]]
            b_ub += [strip.offset + strip.half_width, strip.half_width - strip.offset]
        bounds = [
            (None if math.isinf(lo) else lo, None if math.isinf(hi) else hi)
            for lo, hi in zip(self.lower, self.upper, strict=True)
        ]
        return (np.array(a_ub) if a_ub else None), (np.array(b_ub) if b_ub else None), bounds

    def support(self, direction: Sequence[float]) -> tuple[float, float]:
        """The least and greatest ``direction . s`` over the region (exact, a linear program).

        Raises:
          ValueError: if the region is empty or unbounded along ``direction``.
        """
        a_ub, b_ub, bounds = self._linear_program()
        direction = np.asarray(direction, np.float64)
        out = []
        for sign in (1.0, -1.0):
            solution = linprog(
                sign * direction, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs"
            )
            if solution.status == 2:
                raise ValueError(f"region: {self.describe()} is empty")
            if solution.status == 3:
                raise ValueError(
                    f"region: {self.describe()} is unbounded along {direction.tolist()}"
                )
            if solution.status != 0:
                raise ValueError(f"region: linear program failed ({solution.message})")
            out.append(sign * solution.fun)
        return float(out[0]), float(out[1])

    def bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The region's bounding box ``(lower, upper)`` (exact)."""
        lower, upper = [], []
        for axis in range(self.ndim):
            lo, hi = self.support(np.eye(self.ndim)[axis])
            lower.append(lo)
            upper.append(hi)
        return tuple(lower), tuple(upper)

    @cached_property
    def _sampling_plan(self):
        """Per coordinate ``k >= 1``: its box interval and the strips that bound it given
        coordinate 0, as ``(n_0, n_k, offset, half_width)``."""
        lower0, upper0 = self.support(np.eye(self.ndim)[0])
        plan = []
        for k in range(1, self.ndim):
            strips = []
            for strip in self.strips:
                others = [i for i, n in enumerate(strip.normal) if n != 0 and i not in (0, k)]
                if strip.normal[k] == 0:
                    continue
                if others:
                    raise ValueError(
                        "region.sample: every strip may involve the first coordinate and at "
                        f"most one other; a strip involves coordinates {k} and {others}"
                    )
                strips.append((strip.normal[0], strip.normal[k], strip.offset, strip.half_width))
            lo, hi = self.lower[k], self.upper[k]
            if (math.isinf(lo) or math.isinf(hi)) and not strips:
                raise ValueError(f"region.sample: coordinate {k} is unbounded")
            plan.append((lo, hi, tuple(strips)))
        return (lower0, upper0), tuple(plan)

    def sample(self, uniforms):
        """A point of the region from ``uniforms`` ``(..., N)`` in [0, 1), without rejection.

        Coordinate 0 is uniform over the region's extent along it; each later coordinate ``k``
        is uniform over the interval that the box and the strips leave it given coordinate 0.
        Every point drawn lies in the region when each strip involves coordinate 0 and at most
        one other (as the pendulum's bands ``|theta_d + s theta| <= w``; checked). For a
        parallelogram band the slices have equal length, so the draw is uniform in area too,
        except where the box cuts the band.
        """
        (lower0, upper0), plan = self._sampling_plan
        u = jnp.asarray(uniforms)
        first = lower0 + u[..., 0] * (upper0 - lower0)
        out = [first]
        for k, (lo, hi, strips) in enumerate(plan, start=1):
            low = jnp.full_like(first, lo)
            high = jnp.full_like(first, hi)
            for n0, nk, offset, width in strips:
                ends = ((offset - width - n0 * first) / nk, (offset + width - n0 * first) / nk)
                low = jnp.maximum(low, jnp.minimum(*ends))
                high = jnp.minimum(high, jnp.maximum(*ends))
            out.append(low + u[..., k] * jnp.maximum(high - low, 0.0))
        return jnp.stack(out, axis=-1)

    def describe(self, names: Sequence[str] | None = None) -> str:
        """A readable form, e.g. ``|theta| <= 12 and |theta_dot + 23.3 theta| <= 20``."""
        names = names or [f"s{i}" for i in range(self.ndim)]
        parts = []
        for name, lo, hi in zip(names, self.lower, self.upper, strict=True):
            if math.isinf(lo) and math.isinf(hi):
                continue
            if lo == -hi:
                parts.append(f"|{name}| <= {hi:g}")
            else:
                parts.append(f"{lo:g} <= {name} <= {hi:g}")
        for strip in self.strips:
            terms = [
                f"{n:g} {name}" if n != 1 else name
                for n, name in zip(strip.normal, names, strict=True)
                if n != 0
            ]
            text = " + ".join(reversed(terms))
            if strip.offset:
                text += f" - {strip.offset:g}"
            parts.append(f"|{text}| <= {strip.half_width:g}")
        return " and ".join(parts) or "everywhere"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (infinite bounds as ``None``)."""

        def finite(values):
            return [None if math.isinf(v) else v for v in values]

        return {
            "lower": finite(self.lower),
            "upper": finite(self.upper),
            "strips": [
                {"normal": list(s.normal), "offset": s.offset, "half_width": s.half_width}
                for s in self.strips
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Polyhedron:
        lower = tuple(-math.inf if v is None else float(v) for v in data["lower"])
        upper = tuple(math.inf if v is None else float(v) for v in data["upper"])
        strips = tuple(
            Strip(tuple(float(v) for v in s["normal"]), float(s["offset"]), float(s["half_width"]))
            for s in data.get("strips", ())
        )
        return cls(lower, upper, strips)


# ------------------------------------------------------------------------------------ problem


@dataclass(frozen=True)
class Level:
    """One level of quantization.

    Attributes:
      actions: the action values handed to the problem's ``step`` (forces in N).
      spacing: the quantization, one spacing per learning coordinate.
      goal: where the reward is ``+1``.
      outer: where the episode goes on; leaving it gives ``-1`` and ends the episode.
      start: where episodes start (clipped to the problem's extent); ``None``: the outer region.
    """

    actions: tuple[float, ...]
    spacing: tuple[float, ...]
    goal: Polyhedron
    outer: Polyhedron
    start: Polyhedron | None = None

    def __post_init__(self) -> None:
        if len(self.actions) == 0:
            raise ValueError("level.actions: expected at least one action")
        if not all(h > 0 for h in self.spacing):
            raise ValueError(f"level.spacing: expected positive spacings, got {self.spacing}")


@dataclass(frozen=True, eq=False)
class QuantizedProblem:
    """A dynamic system cast as a quantized learning problem (compared by identity, so that it
    can be a static argument of compiled functions).

    Attributes:
      name: the problem's name.
      step: ``(state, action_value) -> state`` over one decision interval (jittable, one state).
      coordinates: ``state -> (N,)`` learning coordinates.
      initial_state: ``(N,) -> state`` a state with these learning coordinates.
      extent: the storage extent of the learning coordinates (a bounded box).
      levels: the levels, coarsest first.
      max_steps: decisions per episode.
      dt: the decision interval (s), for time axes.
      observe: ``state -> {name: scalar}``, the quantities :func:`simulate` records; by default
        the learning coordinates.
      coordinate_names, coordinate_units: of the learning coordinates.
      action_name, action_unit: of the action values.
      goal_reward, neutral_reward, exit_reward: rewards in the goal, elsewhere inside the outer
        region, and on leaving it.
      config: JSON-ready mapping that rebuilds the problem (stored with results).
    """

    name: str
    step: Callable[[jax.Array, jax.Array], jax.Array]
    coordinates: Callable[[jax.Array], jax.Array]
    initial_state: Callable[[jax.Array], jax.Array]
    extent: Polyhedron
    levels: tuple[Level, ...]
    max_steps: int
    dt: float = 1.0
    observe: Callable[[jax.Array], Mapping[str, jax.Array]] | None = None
    coordinate_names: tuple[str, ...] = ()
    coordinate_units: tuple[str, ...] = ()
    action_name: str = "action"
    action_unit: str = ""
    goal_reward: float = 1.0
    neutral_reward: float = 0.0
    exit_reward: float = -1.0
    config: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.levels:
            raise ValueError("problem.levels: expected at least one level")
        for j, level in enumerate(self.levels):
            if len(level.spacing) != self.ndim:
                raise ValueError(
                    f"levels[{j}].spacing: expected {self.ndim} spacings, got {len(level.spacing)}"
                )
        if not all(math.isfinite(v) for v in self.extent.lower + self.extent.upper):
            raise ValueError("problem.extent: expected a bounded box")
        if self.max_steps < 1:
            raise ValueError(f"problem.max_steps: expected >= 1, got {self.max_steps}")

    @property
    def ndim(self) -> int:
        return self.extent.ndim

    @cached_property
    def grids(self) -> tuple[Grid, ...]:
        """Each level's grid: the bounding box of its outer region clipped to the extent, snapped
        outwards onto multiples of its spacing (so every grid has a vertex at the origin and a
        coarse vertex is a fine vertex when the spacings divide)."""
        out = []
        for level in self.levels:
            lower, upper = level.outer.intersect(self.extent).bounds()
            h = np.asarray(level.spacing)
            low = np.floor(np.asarray(lower) / h + _SNAP_TOL) * h
            high = np.ceil(np.asarray(upper) / h - _SNAP_TOL) * h
            out.append(Grid.make(low, high, h))
        return tuple(out)

    @cached_property
    def starts(self) -> tuple[Polyhedron, ...]:
        """Each level's start region clipped to the extent."""
        return tuple((level.start or level.outer).intersect(self.extent) for level in self.levels)

    def nearest_vertex(self, level_index: int, coordinates):
        """Flat index of the level's vertex nearest to ``coordinates`` ``(..., N)`` (clipped
        to the grid, so states beyond the extent are stored at the edge vertex)."""
        grid = self.grids[level_index]
        xp = _namespace(coordinates)
        coordinates = xp.asarray(coordinates)
        lower = xp.asarray(grid.lower, coordinates.dtype)
        spacing = xp.asarray(grid.spacing, coordinates.dtype)
        steps = xp.rint((coordinates - lower) / spacing)
        steps = xp.clip(steps, 0, xp.asarray(grid.shape) - 1).astype(xp.int32)
        flat = steps[..., 0]
        for axis in range(1, grid.ndim):
            flat = flat * grid.shape[axis] + steps[..., axis]
        return flat

    def observed(self, state) -> dict[str, jax.Array]:
        if self.observe is not None:
            return dict(self.observe(state))
        coords = self.coordinates(state)
        names = self.coordinate_names or tuple(f"s{i}" for i in range(self.ndim))
        return {name: coords[..., i] for i, name in enumerate(names)}

    def describe(self) -> dict[str, Any]:
        """JSON-ready facts about the problem and its levels."""
        names = self.coordinate_names or None
        return {
            "name": self.name,
            "coordinates": list(self.coordinate_names),
            "units": list(self.coordinate_units),
            "extent": self.extent.to_dict(),
            "max_steps": self.max_steps,
            "dt": self.dt,
            "levels": [
                {
                    "actions": list(level.actions),
                    "spacing": list(level.spacing),
                    "goal": level.goal.describe(names),
                    "outer": level.outer.describe(names),
                    "grid_lower": list(grid.lower),
                    "grid_upper": list(grid.upper),
                    "grid_shape": list(grid.shape),
                    "vertices": grid.size,
                }
                for level, grid in zip(self.levels, self.grids, strict=True)
            ],
        }


# ----------------------------------------------------------------------------------- learning


@dataclass(frozen=True)
class QuantizedSettings:
    """Q-learning on the levels. ``epsilon`` is the probability of a random action, annealed
    linearly over each level's first ``epsilon_episodes`` episodes; the discount is constant.
    Static (the compilation key of the learner), hashable.

    Attributes:
      alpha, gamma: Table VIII's 0.01 and 0.7.
      epsilon_start, epsilon_end, epsilon_episodes: the exploration schedule; the dissertation
        gives none: fully random at first, greedy for the last 20 % of the episodes.
      episodes: the budget of every level (5000).
      block_steps: decisions whose random numbers are drawn in one call (part of the random
        stream: results depend on it).
      carry_over: start a finer level from the coarser level's values
        (:func:`carry_over_nearest`).
      runs_in_parallel: ``"auto"`` or ``None`` (the default) lets the backend choose: the
        runs one after another inside the compiled call on a CPU (fastest there), all vmapped
        on an accelerator; ``False`` or ``0`` one after another, ``True`` all vmapped, an
        integer ``k >= 1`` vmaps groups of ``k`` runs (same results;
        :func:`mgap_jax.core.learning.items_per_group`).
    """

    alpha: float = 0.01
    gamma: float = 0.7
    epsilon_start: float = 1.0
    epsilon_end: float = 0.0
    epsilon_episodes: int = 4000
    episodes: int = 5000
    block_steps: int = 1024
    carry_over: bool = True
    runs_in_parallel: int | bool | str | None = None

    def __post_init__(self) -> None:
        if not 0 < self.alpha <= 1:
            raise ValueError(f"alpha: expected a number in (0, 1], got {self.alpha}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma: expected a number in [0, 1], got {self.gamma}")
        for name in ("epsilon_start", "epsilon_end"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name}: expected a number in [0, 1], got {getattr(self, name)}")
        if self.epsilon_episodes < 0:
            raise ValueError(f"epsilon_episodes: expected >= 0, got {self.epsilon_episodes}")
        if self.episodes < 1:
            raise ValueError(f"episodes: expected >= 1, got {self.episodes}")
        if self.block_steps < 1:
            raise ValueError(f"block_steps: expected >= 1, got {self.block_steps}")
        learning.check_items_in_parallel(self.runs_in_parallel, "runs_in_parallel")

    @property
    def schedule(self) -> Schedule:
        """The exploration schedule's lengths: epsilon over ``epsilon_episodes``, a constant
        discount (:class:`mgap_jax.core.learning.Schedule`)."""
        return Schedule(epsilon_episodes=self.epsilon_episodes)

    def hyper(self, runs: int | None = None) -> Hyper:
        """The traced learning rates, in :func:`mgap_jax.core.learning.float_dtype`, with a
        leading axis of ``runs`` if given (``gamma_start = gamma_end = gamma``)."""
        return make_hyper(self.alpha, self.gamma, self.epsilon_start, self.epsilon_end,
                          shape=() if runs is None else (runs,))


class QuantizedState(NamedTuple):
    """One run's learner on one level (a :class:`mgap_jax.core.learning.LearnerState`).

    Attributes:
      q: ``(V, A)`` action values.
      visits: ``(V,)`` int32, updates made at each vertex.
      system_state: the dynamic system's state (the one the next decision is taken in).
      step: decisions taken in the current episode (0: the next step begins a new episode).
      episodes: episodes finished on this level.
      episode_return: the rewards summed so far in the current episode.
      lengths: ``(E,)`` int32, decisions of each finished episode.
      returns: ``(E,)`` return of each finished episode.
      steps: decisions taken on this level.
    """

    q: jax.Array
    visits: jax.Array
    system_state: jax.Array
    step: jax.Array
    episodes: jax.Array
    episode_return: jax.Array
    lengths: jax.Array
    returns: jax.Array
    steps: jax.Array


def init_state(
    problem: QuantizedProblem, level_index: int, episodes: int, q=None
) -> QuantizedState:
    """A fresh learner state of one run on a level: action values ``q`` (zero by default),
    between episodes, room for the lengths and returns of ``episodes`` episodes."""
    dtype = float_dtype()
    grid = problem.grids[level_index]
    n_actions = len(problem.levels[level_index].actions)
    q = jnp.zeros((grid.size, n_actions), dtype) if q is None else jnp.asarray(q, dtype)
    chex.assert_shape(q, (grid.size, n_actions))
    state = problem.initial_state(jnp.zeros((problem.ndim,), dtype))
    return QuantizedState(
        q=q,
        visits=jnp.zeros((grid.size,), jnp.int32),
        system_state=jnp.asarray(state, dtype),
        step=jnp.int32(0),
        episodes=jnp.int32(0),
        episode_return=jnp.zeros((), dtype),
        lengths=jnp.zeros((episodes,), jnp.int32),
        returns=jnp.zeros((episodes,), dtype),
        steps=jnp.int32(0),
    )


def _transition(
    problem: QuantizedProblem,
    level_index: int,
    settings: QuantizedSettings,
    params: Hyper,
    learner: QuantizedState,
    target,
    u,
    start_u,
) -> QuantizedState:
    """One decision of one run: ``u`` picks the action, ``start_u`` ``(N,)`` the start state if
    an episode begins here. Does nothing once ``target`` (at most ``settings.episodes``, the
    room in the episode records) episodes are finished."""
    episodes = settings.episodes
    level = problem.levels[level_index]
    actions = jnp.asarray(level.actions, learner.q.dtype)
    n_actions = len(level.actions)
    active = learner.episodes < target
    begins = learner.step == 0
    fresh = problem.initial_state(problem.starts[level_index].sample(start_u))
    state = jnp.where(begins, fresh.astype(learner.system_state.dtype), learner.system_state)

    here = problem.nearest_vertex(level_index, problem.coordinates(state))
    values = learner.q[here]
    epsilon, gamma = learning.exploration(settings.schedule, params, learner.episodes)
    action = learning.epsilon_greedy(u, epsilon, jnp.argmax(values).astype(jnp.int32), n_actions)

    following = problem.step(state, actions[action]).astype(state.dtype)
    coords = problem.coordinates(following)
    inside = level.outer.contains(coords)
    reward = jnp.where(
        ~inside,
        problem.exit_reward,
        jnp.where(level.goal.contains(coords), problem.goal_reward, problem.neutral_reward),
    ).astype(values.dtype)
    there = problem.nearest_vertex(level_index, coords)
    bootstrap = jnp.where(inside, gamma * jnp.max(learner.q[there]), 0.0)
    delta = params.alpha * (reward + bootstrap - values[action])
    q = learner.q.at[here, action].add(jnp.where(active, delta, 0.0).astype(values.dtype))
    visits = learner.visits.at[here].add(active.astype(jnp.int32))

    step = learner.step + 1
    total = learner.episode_return + reward
    ended = active & (~inside | (step >= problem.max_steps))
    slot = jnp.clip(learner.episodes, 0, episodes - 1)
    lengths = learner.lengths.at[slot].set(jnp.where(ended, step, learner.lengths[slot]))
    returns = learner.returns.at[slot].set(jnp.where(ended, total, learner.returns[slot]))

    def keep(new, old):
        return jnp.where(active, new, old)

    return QuantizedState(
        q=q,
        visits=visits,
        system_state=keep(following, learner.system_state),
        step=keep(jnp.where(ended, 0, step), learner.step),
        episodes=learner.episodes + ended.astype(jnp.int32),
        episode_return=keep(jnp.where(ended, 0.0, total), learner.episode_return).astype(
            values.dtype
        ),
        lengths=lengths,
        returns=returns,
        steps=learner.steps + active.astype(jnp.int32),
    )


def _steps(problem, level_index, settings, params, learner, target, uniforms, start_uniforms):
    def body(t, current):
        return _transition(
            problem, level_index, settings, params, current, target, uniforms[t],
            start_uniforms[t]
        )

    return jax.lax.fori_loop(0, uniforms.shape[0], body, learner)


def _target(settings: QuantizedSettings, target_episodes):
    """The episode target as int32: ``settings.episodes`` when ``None``."""
    return jnp.asarray(settings.episodes if target_episodes is None else target_episodes,
                       jnp.int32)


@partial(jax.jit, static_argnames=("problem", "level_index", "settings"))
def _run_steps(problem, level_index, settings, params, learner, uniforms, start_uniforms,
               target):
    return _steps(problem, level_index, settings, params, learner, target, uniforms,
                  start_uniforms)


def run_steps(
    problem: QuantizedProblem,
    level_index: int,
    settings: QuantizedSettings,
    params: Hyper,
    learner: QuantizedState,
    uniforms,
    start_uniforms,
    target_episodes=None,
) -> QuantizedState:
    """One run through the given random numbers, one decision each (the inner loop of
    :class:`QuantizedLearner`, exposed so that a reference implementation can be fed the same
    numbers); compiled.

    Args:
      problem, level_index, settings: static.
      params: this run's :class:`mgap_jax.core.learning.Hyper` (``settings.hyper()``).
      learner: this run's :class:`QuantizedState`.
      uniforms: ``(T,)`` in [0, 1); step ``t`` explores if ``uniforms[t] < epsilon`` and then
        takes action ``floor(uniforms[t] / epsilon * A)``, else the greedy action (the first of
        equals).
      start_uniforms: ``(T, N)`` in [0, 1); if step ``t`` begins an episode, its start state is
        ``initial_state(start.sample(start_uniforms[t]))``.

      target_episodes: no step is taken once this many episodes are finished (at most, and
        by default, ``settings.episodes``).

    Returns:
      The learner after the ``T`` steps.
    """
    return _run_steps(problem, level_index, settings, params, learner, uniforms, start_uniforms,
                      _target(settings, target_episodes))


def _learn_run(problem, level_index, settings, params: Hyper, learner: QuantizedState, key,
               target):
    """Blocks of ``settings.block_steps`` decisions until ``target`` episodes are finished.

    Block ``b`` draws its numbers from ``k = fold_in(key, b)``: stream 0 of ``k`` the action
    uniforms ``(block_steps,)``, stream 1 the start uniforms ``(block_steps, N)``
    (:func:`mgap_jax.core.learning.block_uniforms`)."""
    dtype = learner.q.dtype
    shapes = ((settings.block_steps,), (settings.block_steps, problem.ndim))

    def going(carry):
        return carry[0].episodes < target

    def block(carry):
        current, index = carry
        block_key = jax.random.fold_in(key, index)
        uniforms, starts = (learning.block_uniforms(block_key, stream, shape, dtype)
                            for stream, shape in enumerate(shapes))
        current = _steps(problem, level_index, settings, params, current, target, uniforms,
                         starts)
        return current, index + 1

    return jax.lax.while_loop(going, block, (learner, jnp.int32(0)))[0]


def _map_runs(problem, level_index, settings, params, learners, keys, targets):
    run = partial(_learn_run, problem, level_index, settings)
    # settings.runs_in_parallel is resolved for the platform by QuantizedLearner.learn
    size = learning.items_per_group(settings.runs_in_parallel, keys.shape[0],
                                    learning.platform_of())
    return jax.lax.map(lambda item: run(*item), (params, learners, keys, targets),
                       batch_size=size)


# The same program twice: keeping the state (CPU: it may be used again) and donating it
# (accelerators: the state passed in is consumed).
_STATIC = ("problem", "level_index", "settings")
_learn_batch = jax.jit(_map_runs, static_argnames=_STATIC)
_learn_batch_donated = jax.jit(_map_runs, static_argnames=_STATIC, donate_argnums=(4,))


@dataclass(frozen=True, eq=False)
class QuantizedLearner:
    """The quantized learner of one level, a :class:`mgap_jax.core.learning.TabularLearner`.

    Its items are runs: a state has a leading axis ``B``; ``learn`` is one compiled call for
    the batch, each run drawing from its own key.

    Attributes:
      problem: the problem.
      level_index: the level (from 0).
      settings: the static choices (:class:`QuantizedSettings`); ``settings.episodes`` is the
        level's budget and the room in a state's episode records.
    """

    problem: QuantizedProblem
    level_index: int
    settings: QuantizedSettings

    @property
    def grid(self) -> Grid:
        return self.problem.grids[self.level_index]

    @property
    def n_actions(self) -> int:
        return len(self.problem.levels[self.level_index].actions)

    def init_state(self, runs: int, q=None) -> QuantizedState:
        """A fresh state ``(runs,)``; ``q`` ``(runs, V, A)`` the initial action values (zero by
        default). Every run's arrays are its own copy (on an accelerator the state is donated
        to ``learn``)."""
        fresh = init_state(self.problem, self.level_index, self.settings.episodes)
        state = jax.tree_util.tree_map(
            lambda a: jnp.array(jnp.broadcast_to(a, (runs,) + a.shape)), fresh
        )
        if q is not None:
            q = jnp.asarray(q, fresh.q.dtype)
            chex.assert_shape(q, (runs, self.grid.size, self.n_actions))
            state = state._replace(q=jnp.array(q))
        return state

    def learn(self, params: Hyper, state: QuantizedState, keys, target_episodes=None
              ) -> QuantizedState:
        """Learn every run until it has ``target_episodes`` ``(B,)`` episodes (at most, and by
        default, ``settings.episodes``); ``params`` ``(B,)`` (``settings.hyper(B)``), ``keys``
        ``(B,)`` (:func:`run_keys`). On a CPU the state is left as it is (it may be used
        again); on an accelerator it is donated: the state passed in is consumed, keep the
        returned one. ``settings.runs_in_parallel`` is resolved for the state's platform."""
        chex.assert_rank(keys, 1)
        runs = keys.shape[0]
        targets = jnp.broadcast_to(_target(self.settings, target_episodes), (runs,))
        platform = learning.platform_of(state)
        size = learning.items_per_group(self.settings.runs_in_parallel, runs, platform)
        settings = dataclasses.replace(self.settings,
                                       runs_in_parallel=False if size is None else size)
        compiled = _learn_batch_donated if learning.donates(platform) else _learn_batch
        return compiled(self.problem, self.level_index, settings, params, state, keys, targets)

    def greedy_policy(self, q) -> jax.Array:
        """``argmax_a Q`` per vertex (:func:`mgap_jax.core.learning.greedy_policy`)."""
        return learning.greedy_policy(q)


@dataclass
class LevelResult:
    """What one level learned, per run (leading axis ``B``).

    Attributes:
      index: the level, from 0.
      grid: the level's grid (:attr:`QuantizedProblem.grids`).
      actions: ``(A,)`` action values.
      goal, outer, start: the level's regions.
      q: ``(B, V, A)`` action values.
      visits: ``(B, V)`` updates per vertex.
      episode_lengths: ``(B, E)`` decisions per episode.
      episode_returns: ``(B, E)`` summed rewards per episode.
      steps: ``(B,)`` decisions taken.
      seconds: wall time of the level (compilation included).
    """

    index: int
    grid: Grid
    actions: np.ndarray
    goal: Polyhedron
    outer: Polyhedron
    start: Polyhedron
    q: np.ndarray
    visits: np.ndarray
    episode_lengths: np.ndarray
    episode_returns: np.ndarray
    steps: np.ndarray
    seconds: float = 0.0


def run_keys(seeds: Sequence[int]) -> jax.Array:
    """One PRNG key per run: ``jax.random.key(seed)``, so that a run does not depend on the
    other runs of its batch."""
    return jnp.stack([jax.random.key(int(s)) for s in seeds])


def learn_quantized_level(
    problem: QuantizedProblem,
    level_index: int,
    keys: jax.Array,
    settings: QuantizedSettings = QuantizedSettings(),
    q_init=None,
) -> LevelResult:
    """Learn one level for a batch of runs in one compiled call (:class:`QuantizedLearner`),
    the whole budget ``settings.episodes`` at once. (The grid driver's
    :func:`mgap_jax.runs.driver.learn_level` learns a level of regions in blocks with pauses.)

    Args:
      problem: the problem.
      level_index: which level (from 0).
      keys: ``(B,)`` PRNG keys, one per run (:func:`run_keys`); a level uses them as given.
      settings: learning rates, exploration schedule and episode budget.
      q_init: ``(B, V, A)`` initial action values (zero by default).

    Returns:
      A :class:`LevelResult` with NumPy arrays.
    """
    began = time.perf_counter()
    chex.assert_rank(keys, 1)
    runs = keys.shape[0]
    grid = problem.grids[level_index]
    level = problem.levels[level_index]
    learner = QuantizedLearner(problem, level_index, settings)
    state = learner.init_state(runs, q_init)
    out = jax.device_get(learner.learn(settings.hyper(runs), state, keys))
    return LevelResult(
        index=level_index,
        grid=grid,
        actions=np.asarray(level.actions),
        goal=level.goal,
        outer=level.outer,
        start=problem.starts[level_index],
        q=np.asarray(out.q),
        visits=np.asarray(out.visits),
        episode_lengths=np.asarray(out.lengths),
        episode_returns=np.asarray(out.returns),
        steps=np.asarray(out.steps),
        seconds=time.perf_counter() - began,
    )


def action_map(fine: Sequence, coarse: Sequence) -> np.ndarray:
    """For each fine action, the coarse action whose value is nearest (the first of equals)."""
    fine = np.asarray(fine, np.float64).reshape(len(fine), -1)
    coarse = np.asarray(coarse, np.float64).reshape(len(coarse), -1)
    distance = np.linalg.norm(fine[:, None, :] - coarse[None, :, :], axis=-1)
    return np.argmin(distance, axis=1)


def carry_over_nearest(problem: QuantizedProblem, level_index: int,
                       coarse_q: np.ndarray) -> np.ndarray:
    """Initial action values of level ``level_index`` from level ``level_index - 1``'s
    ``(B, V_coarse, A_coarse)``: at each fine vertex, the nearest coarse vertex's values of the
    nearest coarse actions (:func:`action_map`). Returns ``(B, V_fine, A_fine)``.

    Nearest rather than interpolated (as :func:`mgap_jax.core.regions.carry_over` does on the
    grid learner's levels): a quantized level's actions differ from the coarser level's, and a
    fine grid need not share the coarse vertices."""
    fine_grid = problem.grids[level_index]
    nearest = np.asarray(problem.nearest_vertex(level_index - 1, fine_grid.vertices()))
    mapping = action_map(
        problem.levels[level_index].actions, problem.levels[level_index - 1].actions
    )
    return np.asarray(coarse_q)[:, nearest][:, :, mapping]


@dataclass
class QuantizedResult:
    """A multi-level learning run: the problem's configuration, the settings, the seeds and
    each level's :class:`LevelResult`. ``save``/``load`` write and read one ``.npz`` file."""

    problem: dict[str, Any]
    settings: dict[str, Any]
    seeds: list[int]
    levels: list[LevelResult]

    @property
    def runs(self) -> int:
        return len(self.seeds)

    @property
    def q_tables(self) -> list[np.ndarray]:
        return [level.q for level in self.levels]

    def save(self, path: str | Path) -> Path:
        """Write to ``path`` (``.npz``) atomically: a temporary file beside it, then renamed."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "problem": self.problem,
            "settings": self.settings,
            "seeds": list(self.seeds),
            "levels": [
                {
                    "index": level.index,
                    "grid": {
                        "lower": list(level.grid.lower),
                        "upper": list(level.grid.upper),
                        "spacing": list(level.grid.spacing),
                    },
                    "goal": level.goal.to_dict(),
                    "outer": level.outer.to_dict(),
                    "start": level.start.to_dict(),
                    "seconds": level.seconds,
                }
                for level in self.levels
            ],
        }
        arrays = {"meta": np.asarray(json.dumps(meta))}
        for level in self.levels:
            prefix = f"level{level.index}_"
            arrays.update(
                {
                    prefix + "actions": level.actions,
                    prefix + "q": level.q,
                    prefix + "visits": level.visits,
                    prefix + "episode_lengths": level.episode_lengths,
                    prefix + "episode_returns": level.episode_returns,
                    prefix + "steps": level.steps,
                }
            )
        stream = io.BytesIO()
        np.savez(stream, **arrays)
        write_file_atomically(path, stream.getvalue())
        return path

    @classmethod
    def load(cls, path: str | Path) -> QuantizedResult:
        with np.load(Path(path), allow_pickle=False) as stored:
            meta = json.loads(str(stored["meta"]))
            levels = []
            for record in meta["levels"]:
                prefix = f"level{record['index']}_"
                grid = record["grid"]
                levels.append(
                    LevelResult(
                        index=record["index"],
                        grid=Grid.make(grid["lower"], grid["upper"], grid["spacing"]),
                        actions=stored[prefix + "actions"],
                        goal=Polyhedron.from_dict(record["goal"]),
                        outer=Polyhedron.from_dict(record["outer"]),
                        start=Polyhedron.from_dict(record["start"]),
                        q=stored[prefix + "q"],
                        visits=stored[prefix + "visits"],
                        episode_lengths=stored[prefix + "episode_lengths"],
                        episode_returns=stored[prefix + "episode_returns"],
                        steps=stored[prefix + "steps"],
                        seconds=record["seconds"],
                    )
                )
        return cls(
            problem=meta["problem"], settings=meta["settings"], seeds=meta["seeds"], levels=levels
        )


def settings_dict(settings: QuantizedSettings) -> dict[str, Any]:
    """The settings as stored with a result (:attr:`QuantizedResult.settings`)."""
    return {name: getattr(settings, name) for name in settings.__dataclass_fields__}


def learn(
    problem: QuantizedProblem,
    seeds: Sequence[int],
    settings: QuantizedSettings = QuantizedSettings(),
    levels: int | None = None,
    progress: Callable[[LevelResult], None] | None = None,
) -> QuantizedResult:
    """Learn the levels one after another for a batch of runs (AAG of Ch. VII.C.2).

    Args:
      problem: the problem.
      seeds: one seed per run; run ``b`` uses ``fold_in(key(seeds[b]), level)`` on each level.
      settings: the same for every level; ``settings.carry_over`` starts a finer level from the
        coarser level's values (:func:`carry_over_nearest`), else from zero.
      levels: learn only the first ``levels`` levels (all by default).
      progress: called with each level's result when it is done.

    Returns:
      A :class:`QuantizedResult`.
    """
    base = run_keys(seeds)
    count = len(problem.levels) if levels is None else levels
    records: list[LevelResult] = []
    for j in range(count):
        keys = jax.vmap(lambda k, j=j: jax.random.fold_in(k, j))(base)
        q_init = None
        if j > 0 and settings.carry_over:
            q_init = carry_over_nearest(problem, j, records[-1].q)
        record = learn_quantized_level(problem, j, keys, settings, q_init)
        records.append(record)
        if progress is not None:
            progress(record)
    return QuantizedResult(
        problem=dict(problem.config),
        settings=settings_dict(settings),
        seeds=[int(s) for s in seeds],
        levels=records,
    )


# --------------------------------------------------------------------------------- controller


class Trajectory(NamedTuple):
    """Time histories of a batch of controlled simulations.

    Attributes:
      time: ``(T + 1,)`` seconds.
      series: ``{name: (B, T + 1)}`` the problem's observed quantities (for the pendulum
        ``theta`` and ``theta_dot`` in deg and deg/s, ``x`` and ``x_dot`` in m and m/s).
      action: ``(B, T)`` the action value held over each interval (NaN after a fall).
      level: ``(B, T)`` the level used, from 1 (0 after a fall).
      fell: ``(B,)`` whether the state left the outer region of level 1.
      fall_time: ``(B,)`` when it did (s; NaN if it did not). The state is held from then on.
    """

    time: np.ndarray
    series: dict[str, np.ndarray]
    action: np.ndarray
    level: np.ndarray
    fell: np.ndarray
    fall_time: np.ndarray


def controller_level(problem: QuantizedProblem, coordinates):
    """The level (from 0) the controller uses at ``coordinates`` ``(..., N)``: the deepest
    level whose outer region, and those of all coarser levels, contain the point."""
    xp = _namespace(coordinates)
    chain = xp.ones(xp.shape(coordinates)[:-1], bool)
    level = xp.zeros(xp.shape(coordinates)[:-1], xp.int32)
    for j in range(1, len(problem.levels)):
        chain = chain & problem.levels[j].outer.contains(coordinates)
        level = xp.where(chain, j, level)
    return level


def greedy_action(problem: QuantizedProblem, q_tables: Sequence[jax.Array], state):
    """``(action value, level)`` of the greedy multi-level controller at ``state`` (one run;
    ``q_tables[j]`` ``(V_j, A_j)``)."""
    coords = problem.coordinates(state)
    level = controller_level(problem, coords)
    value = jnp.zeros((), state.dtype)
    for j, (spec, q) in enumerate(zip(problem.levels, q_tables, strict=True)):
        best = jnp.argmax(q[problem.nearest_vertex(j, coords)])
        value = jnp.where(level == j, jnp.asarray(spec.actions, state.dtype)[best], value)
    return value, level


@partial(jax.jit, static_argnames=("problem", "n_steps"))
def _simulate(problem: QuantizedProblem, n_steps: int, q_tables, initial):
    outer = problem.levels[0].outer

    def run(tables, start):
        def body(carry, _):
            state, fell, fall_step, index = carry
            value, level = greedy_action(problem, tables, state)
            following = problem.step(state, value).astype(state.dtype)
            falls = ~fell & ~outer.contains(problem.coordinates(following))
            fall_step = jnp.where(falls, index + 1, fall_step)
            next_state = jnp.where(fell, state, following)
            record = (
                problem.observed(next_state),
                jnp.where(fell, jnp.nan, value),
                jnp.where(fell, -1, level),
            )
            return (next_state, fell | falls, fall_step, index + 1), record

        carry = (start, jnp.asarray(False), jnp.int32(-1), jnp.int32(0))
        (_, fell, fall_step, _), (series, actions, levels) = jax.lax.scan(
            body, carry, None, length=n_steps
        )
        first = problem.observed(start)
        series = {k: jnp.concatenate([first[k][None], v]) for k, v in series.items()}
        return series, actions, levels + 1, fell, fall_step

    return jax.vmap(run)(q_tables, initial)


def simulate(
    problem: QuantizedProblem,
    result: QuantizedResult | Sequence[np.ndarray],
    initial_state,
    seconds: float,
) -> Trajectory:
    """Simulate the greedy multi-level controller of every run for ``seconds`` (one compiled
    call for the batch).

    Args:
      problem: the problem the result was learned on (its grids and actions are checked).
      result: a :class:`QuantizedResult`, or the per-level action values ``(B, V_j, A_j)``.
      initial_state: one state (for every run) or ``(B, ...)`` one per run.
      seconds: simulated time; ``round(seconds / dt)`` decisions.

    Returns:
      A :class:`Trajectory`.
    """
    if isinstance(result, QuantizedResult):
        _check_result(problem, result)
        tables = result.q_tables
    else:
        tables = list(result)
    if len(tables) != len(problem.levels):
        raise ValueError(
            f"simulate: expected action values for {len(problem.levels)} levels, got {len(tables)}"
        )
    dtype = float_dtype()
    tables = tuple(jnp.asarray(q, dtype) for q in tables)
    runs = tables[0].shape[0]
    for j, q in enumerate(tables):
        chex.assert_shape(q, (runs, problem.grids[j].size, len(problem.levels[j].actions)))
    initial = jnp.asarray(initial_state, dtype)
    single = jnp.shape(problem.initial_state(jnp.zeros((problem.ndim,), dtype)))
    if initial.shape == single:
        initial = jnp.broadcast_to(initial, (runs,) + single)
    chex.assert_shape(initial, (runs,) + single)
    n_steps = int(round(seconds / problem.dt))
    series, actions, levels, fell, fall_step = jax.device_get(
        _simulate(problem, n_steps, tables, initial)
    )
    fall_step = np.asarray(fall_step)
    return Trajectory(
        time=np.arange(n_steps + 1) * problem.dt,
        series={k: np.asarray(v) for k, v in series.items()},
        action=np.asarray(actions),
        level=np.asarray(levels),
        fell=np.asarray(fell),
        fall_time=np.where(fall_step >= 0, fall_step * problem.dt, np.nan),
    )


def _check_result(problem: QuantizedProblem, result: QuantizedResult) -> None:
    if len(result.levels) != len(problem.levels):
        raise ValueError(
            f"simulate: the result has {len(result.levels)} levels, the problem "
            f"{len(problem.levels)}"
        )
    for j, (record, level, grid) in enumerate(
        zip(result.levels, problem.levels, problem.grids, strict=True)
    ):
        same_grid = (
            np.allclose(record.grid.lower, grid.lower)
            and np.allclose(record.grid.spacing, grid.spacing)
            and record.grid.shape == grid.shape
        )
        if not same_grid or not np.allclose(record.actions, level.actions):
            raise ValueError(
                f"simulate: level {j + 1} of the result (grid {record.grid}, "
                f"actions {record.actions.tolist()}) does not match the problem "
                f"(grid {grid}, actions {list(level.actions)})"
            )


def max_abs_after(trajectory: Trajectory, name: str, after: float) -> np.ndarray:
    """``(B,)`` the largest ``|series[name]|`` from ``after`` seconds on; ``inf`` for a run that
    fell."""
    values = trajectory.series[name]
    later = trajectory.time >= after - 1e-9
    out = np.max(np.abs(values[:, later]), axis=1)
    return np.where(trajectory.fell, np.inf, out)


def greedy_maps(problem: QuantizedProblem, result: QuantizedResult, run: int = 0):
    """Per level ``(grid, value (n_0, n_1), action value (n_0, n_1), visited (n_0, n_1))`` of a
    2-D problem's run: ``V = max_a Q``, the greedy action's value (NaN where never visited)."""
    out = []
    for record in result.levels:
        q = record.q[run]
        shape = record.grid.shape
        visited = record.visits[run] > 0
        value = np.where(visited, q.max(axis=1), np.nan).reshape(shape)
        action = np.where(visited, record.actions[np.argmax(q, axis=1)], np.nan).reshape(shape)
        out.append((record.grid, value, action, visited.reshape(shape)))
    return out
