"""The MGAP driver: levels, regions of interest, learning blocks and pauses.

The host orchestrates, the device computes (DESIGN.md). For each level the driver builds the
regions' tables (one batched physics call per region), then alternates compiled learning blocks of
``pc.every`` episodes for every run and region at once with pauses. At a pause it extracts the
greedy policy (from the action values, or from an approximation of them when a
:class:`PolicySource` is plugged in), measures the policy change and the Monte-Carlo success
(with a fraction ``pc.random_actions`` of random decisions, as the final success), and stops a
region of a run when both PC criteria hold or its episode budget is spent. When a level is done
its pseudo-goals are clustered into Regions Of Interest, each refined at ``h^{j+1} = gf h^j``
with the action values carried over (SPEC 3).

Components: ``pc.enabled`` switches the stopping rule (without it every region learns its whole
budget, and the pauses only record the success curve); ``aag.enabled`` switches refinement (without
it there is one level). With ``ga.enabled`` the GA's approximations of the action tables
(:class:`mgap_jax.core.ga_policy.GAPolicy`) are the pause's :class:`PolicySource`; any other source
can be plugged in the same way.

:func:`run` is the one entry point for every problem: a quantized problem (the pendulum,
:class:`mgap_jax.core.quantized.QuantizedProblem`) has no grid of vertices to move on, no regions
and no pauses, and goes through the quantized learner (:func:`mgap_jax.runs.dynamic.run`).
"""

from __future__ import annotations

import functools
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.config import Config, ConfigError, from_mapping
from mgap_jax.core import controller as controller_module
from mgap_jax.core import limits
from mgap_jax.core import policy as pc
from mgap_jax.core import qlearning as ql
from mgap_jax.core import regions as roi
from mgap_jax.core.ga_policy import GAPolicy
from mgap_jax.core.grids import Grid
from mgap_jax.core.learning import Hyper, float_dtype
from mgap_jax.core.problem import GridProblem, problem_section
from mgap_jax.core.quantized import QuantizedProblem
from mgap_jax.envs import PROBLEMS, airfoil, thermal, wing
from mgap_jax.runs import dynamic
from mgap_jax.runs.progress import Progress
from mgap_jax.runs.records import LevelRecord, RegionRecord, Result

#: What :func:`build_problem` builds: a grid problem (the airfoil, the wing, the thermals) or a
#: quantized dynamic problem (the pendulum).
Problem = GridProblem | QuantizedProblem


class PolicySource(Protocol):
    """Where the pause's greedy policy comes from (the GA's approximation plugs in here)."""

    def __call__(self, level: int, regions: Sequence[Grid], q: np.ndarray, visits: np.ndarray,
                 key) -> np.ndarray:
        """Action values ``(B, R, V, 2N)`` whose argmax is the policy at the pause."""


@dataclass
class _Region:
    """A region to learn on the current level (host side)."""

    grid: Grid
    parent: int | None
    goal: np.ndarray
    metric: np.ndarray
    sink: np.ndarray
    q0: np.ndarray  # (B, V, A) initial action values


def build_problem(config: Config) -> Problem:
    """The problem named by ``config.problem``: a :class:`~mgap_jax.core.problem.GridProblem`,
    or a :class:`~mgap_jax.core.quantized.QuantizedProblem` for the pendulum."""
    name = config.problem.get("name")
    if name is None:
        raise ConfigError("problem.name: missing (required: which problem to learn; or pass "
                          "the problem itself, run(config, problem=...))")
    if name not in PROBLEMS:
        raise ConfigError(
            f"problem.name: unknown problem {name!r} (expected one of {', '.join(PROBLEMS)})"
        )
    return PROBLEMS[name](config.problem)


def with_problem(config: Config, problem: Problem | None) -> Config:
    """``config`` ready to run ``problem``: its ``[problem] name`` taken from the problem when
    the configuration names none (a problem given to :func:`run` needs no entry in
    :data:`mgap_jax.envs.PROBLEMS`). A grid problem's attributes are checked first
    (:meth:`~mgap_jax.core.problem.GridProblem.validate`).

    Raises:
      ConfigError: no problem and no ``[problem] name``.
      TypeError, ValueError: a grid problem's attribute is missing or invalid (the message
        names it).
    """
    if problem is None:
        if config.problem.get("name") is None:
            build_problem(config)  # raises: which problem to learn
        return config
    if isinstance(problem, GridProblem):
        problem.validate()
    if config.problem.get("name") is not None:
        return config
    name = getattr(problem, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{type(problem).__name__}.name: expected a non-empty string, "
                        f"got {name!r}")
    return config.replace(problem={"name": name})


def problem_box(config) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None:
    """The level-1 box and spacing ``(lower, upper, spacing)`` of ``config``'s problem, read
    from its ``[problem]`` table without building the problem (no physics, no tables): for the
    thermal, airfoil and wing problems; ``None`` for others. Errors in the table are the
    problem's own :class:`~mgap_jax.config.ConfigError`."""
    raw = config.problem
    name = raw.get("name")
    section = problem_section(raw)
    if name == "thermal":
        c = from_mapping(thermal.ThermalConfig, section, "problem")
        axes = (c.x, c.y) if c.dims == 2 else (c.x, c.y, c.z)
        spacing = c.spacing if c.spacing is not None else (
            (50.0, 50.0) if c.dims == 2 else (100.0, 100.0, 100.0))
        if len(spacing) != len(axes):
            return None  # the problem names it
        return tuple(a[0] for a in axes), tuple(a[1] for a in axes), tuple(spacing)
    if name in ("airfoil", "wing"):
        module = airfoil if name == "airfoil" else wing
        problem_class = module.AirfoilProblem if name == "airfoil" else module.WingProblem
        config_class = module.AirfoilConfig if name == "airfoil" else module.WingConfig
        c = from_mapping(config_class, section, "problem")
        lower, upper = problem_class.__new__(problem_class)._states(c)  # limits only
        if len(c.spacing) != len(lower):
            return None
        return tuple(lower), tuple(upper), tuple(c.spacing)
    return None


def _dtype(config: Config):
    """``run.dtype`` (:func:`mgap_jax.core.learning.float_dtype`: float64 needs 64-bit JAX)."""
    return float_dtype(config.run.dtype)


def region_tables(regions: Sequence[_Region], dtype=None) -> ql.RegionTables:
    """The learner's tables of regions made by :func:`make_region`, padded to one vertex count
    (:func:`mgap_jax.core.qlearning.padded_size` of the largest) as :func:`learn_level` pads
    them (:func:`mgap_jax.core.qlearning.region_tables`)."""
    return ql.region_tables([r.grid for r in regions], [r.metric for r in regions],
                            [r.goal for r in regions], [r.sink for r in regions],
                            n_vertices=ql.padded_size(max(r.grid.size for r in regions)),
                            dtype=dtype)


def _max_steps(config: Config, grid: Grid) -> int:
    return config.learning.max_steps or 4 * sum(grid.shape)


def _grid_spec(config: Config, problem: GridProblem) -> ql.GridSpec:
    settings = config.learning
    return ql.GridSpec(
        reward=problem.reward,
        epsilon_episodes=settings.epsilon_episodes,
        gamma_episodes=settings.gamma_episodes,
        block_episodes=config.pc.every,
        chunk=settings.chunk,
        items_in_parallel=settings.items_in_parallel,
    )


def _grid_params(config: Config, problem: GridProblem, level: int, regions, n_runs: int,
                 dtype) -> ql.GridParams:
    settings = config.learning
    return ql.grid_params(
        (n_runs, len(regions)),
        alpha=settings.alpha, gamma=settings.gamma, epsilon_start=settings.epsilon_start,
        epsilon_end=settings.epsilon_end, gamma_start=settings.gamma_start,
        goal_value=problem.goal.value, boundary_reward=settings.boundary_reward,
        goal_reward=settings.goal_reward, sink_scale=problem.sink_scale(level, config.aag.gf),
        max_steps=np.array([_max_steps(config, r.grid) for r in regions], np.int32),
        dtype=dtype,
    )


#: The names :func:`learn_level`'s ``params`` may replace: the fields of
#: :class:`~mgap_jax.core.learning.Hyper` and the other fields of
#: :class:`~mgap_jax.core.qlearning.GridParams`.
PARAM_NAMES = Hyper._fields + tuple(f for f in ql.GridParams._fields if f != "hyper")


def _replace_params(params: ql.GridParams, values: Mapping[str, np.ndarray]) -> ql.GridParams:
    """``params`` with the named fields (:data:`PARAM_NAMES`) replaced by ``values``,
    broadcast to ``params``' ``(runs, regions)`` and cast to each field's dtype."""
    unknown = sorted(set(values) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"params: unknown learning parameter {unknown[0]!r}")
    shape = params.max_steps.shape

    def cast(like, value):
        return jnp.asarray(np.broadcast_to(value, shape), like.dtype)

    hyper = params.hyper._replace(**{k: cast(getattr(params.hyper, k), v)
                                     for k, v in values.items() if k in Hyper._fields})
    return params._replace(hyper=hyper, **{k: cast(getattr(params, k), v)
                                           for k, v in values.items()
                                           if k not in Hyper._fields})


@jax.jit
def _fold_path(seeds, path):
    def one(seed):
        key = jax.random.key(seed)
        for i in range(path.shape[0]):
            key = jax.random.fold_in(key, path[i])
        return key

    return jax.vmap(one)(seeds)


def _keys(seeds: Sequence[int], *path: int):
    """``(B,)`` keys: each run's seed key folded with ``path`` (independent of the batch)."""
    return _fold_path(jnp.asarray(seeds, jnp.uint32), jnp.asarray(path, jnp.uint32))


def item_keys(seeds: Sequence[int], level: int, regions: int | Sequence[int], pause: int,
              purpose: int) -> jax.Array:
    """``(B, R)`` keys of one block of one level, as the driver draws them.

    Args:
      seeds: the runs' seeds ``(B,)``.
      level: the level (from 1).
      regions: the region count ``R``, or the index each region's keys are folded with.
      pause: the block's index on the level (from 0; the pause that ends it).
      purpose: 0 the learning block (:func:`mgap_jax.core.qlearning.learn_batch`), 1 the
        pause's rollouts (:func:`mgap_jax.core.policy.evaluate_batch`).
    """
    indices = range(regions) if isinstance(regions, int) else regions
    return jnp.stack(
        [_keys(seeds, level, region, pause, purpose) for region in indices], axis=1
    )


def _either(pick, table, approx):
    """``table`` where ``pick (B, R)`` is set, else ``approx`` (leading axes ``(B, R)``)."""
    return jnp.where(pick.reshape(pick.shape + (1,) * (table.ndim - 2)), table, approx)


def learn_level(config: Config, problem: GridProblem, level: int, regions: list[_Region],
                seeds: Sequence[int], *, policy_source: PolicySource | None = None,
                progress: Progress | None = None,
                params: Mapping[str, np.ndarray] | None = None,
                key_regions: Sequence[int] | None = None) -> list[RegionRecord]:
    """Learn every region of one level for every run; returns one record per region.

    ``params`` replaces learning parameters per item, by name (:data:`PARAM_NAMES`: the fields
    of :class:`~mgap_jax.core.learning.Hyper` and of :class:`~mgap_jax.core.qlearning.GridParams`):
    arrays broadcastable to ``(runs, regions)`` (a study's learning variants along the runs, its
    problem variants' goal values along the regions); the rest come from ``config``.
    ``key_regions`` gives the index each region's random keys are folded with (by default its
    position): a study passes zeros so that every variant draws what a run of its own would.
    """
    key_index = list(range(len(regions))) if key_regions is None else list(key_regions)
    dtype = _dtype(config)
    n_runs, n_regions = len(seeds), len(regions)
    n_actions = 2 * problem.ndim
    n_vertices = ql.padded_size(max(r.grid.size for r in regions))
    tables = region_tables(regions, dtype)
    learner = ql.GridLearner(_grid_spec(config, problem), tables)
    base = _grid_params(config, problem, level, regions, n_runs, dtype)
    params = _replace_params(base, params) if params else base

    q0 = np.zeros((n_runs, n_regions, n_vertices, n_actions))
    for r, region in enumerate(regions):
        q0[:, r, : region.grid.size] = region.q0
    state = learner.init_state(n_runs, q0, dtype)

    budget = config.budget.episodes
    every = config.pc.every
    active = np.ones((n_runs, n_regions), bool)
    episodes = np.zeros((n_runs, n_regions), np.int32)
    stopped_by = np.full((n_runs, n_regions), "budget", dtype=object)
    previous = jnp.zeros((n_runs, n_regions, n_vertices), jnp.int32)
    last_success = np.zeros((n_runs, n_regions))
    last_change = np.ones((n_runs, n_regions))
    history: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    if progress is not None:
        progress.level(level, n_regions, budget * n_regions * n_runs)

    snapshot_counts = tuple(sorted(set(config.run.q_snapshots)))
    snapshots = np.full((len(snapshot_counts), n_runs, n_regions, n_vertices, n_actions), np.nan,
                        np.float32)
    pause = 0
    while active.any():
        target = np.where(active, np.minimum(episodes + every, budget), episodes)
        keys = item_keys(seeds, level, key_index, pause, 0)
        state = learner.learn(params, state, keys, target)
        q_for_policy = state.q
        if policy_source is not None:
            extra = {}
            if hasattr(policy_source, "level_finished"):  # the GA's source takes more
                extra = {"active": active.any(axis=1), "goals": [r.goal for r in regions]}
            q_for_policy = jnp.asarray(
                policy_source(level, [r.grid for r in regions], np.asarray(state.q),
                              np.asarray(state.visits), keys, **extra),
                dtype,
            )
        pc_keys = item_keys(seeds, level, key_index, pause, 1)
        evaluation = pc.evaluate_batch(tables, q_for_policy, previous, params.max_steps,
                                       pc_keys, config.pc.rollouts, config.pc.random_actions)
        if hasattr(policy_source, "keep_tables") and config.ga.fallback == "tables":
            # the table's own policy, from the same starts: a region whose approximation does
            # worse by more than the tolerance keeps its table (and PC judges the table)
            own = pc.evaluate_batch(tables, state.q, previous, params.max_steps, pc_keys,
                                    config.pc.rollouts, config.pc.random_actions)
            kept = np.asarray(own.success - evaluation.success) > config.ga.fallback_tolerance
            policy_source.keep_tables(kept, active)
            evaluation = jax.tree_util.tree_map(functools.partial(_either, jnp.asarray(kept)),
                                                own, evaluation)
        new_episodes = np.asarray(state.episodes)
        if snapshot_counts:
            q_now = np.asarray(state.q)
            for s, count in enumerate(snapshot_counts):
                hit = active & (new_episodes == count)
                snapshots[s][hit] = q_now[hit]
        success = np.asarray(evaluation.success, np.float64)
        change = np.asarray(evaluation.policy_change, np.float64)
        history.append(
            (
                np.where(active, new_episodes, -1),
                np.where(active, success, np.nan),
                np.where(active, change, np.nan),
            )
        )
        if progress is not None:
            done_now = int((new_episodes - episodes)[active].sum())
            progress.advance(done_now, float(np.mean(success[active])))
        met = np.zeros_like(active)
        if config.pc.enabled:
            met = np.asarray(
                pc.criteria_met(
                    evaluation, jnp.asarray(pause == 0),
                    max_policy_change=config.pc.max_policy_change,
                    min_success=config.pc.min_success,
                )
            )
        last_success = np.where(active, success, last_success)
        last_change = np.where(active, change, last_change)
        stopped_by = np.where(active & met, "criteria", stopped_by)
        episodes = new_episodes
        finished = active & (met | (episodes >= budget))
        previous = jnp.where(jnp.asarray(active)[..., None], evaluation.policy, previous)
        active = active & ~finished
        pause += 1

    q = np.asarray(state.q)
    visits = np.asarray(state.visits)
    approximation = None
    if policy_source is not None and hasattr(policy_source, "level_finished"):
        approximation = policy_source.level_finished(level, [r.grid for r in regions], q)
    hist_episodes = np.stack([h[0] for h in history])
    hist_success = np.stack([h[1] for h in history])
    hist_change = np.stack([h[2] for h in history])
    records = []
    for r, region in enumerate(regions):
        size = region.grid.size
        records.append(
            RegionRecord(
                level=level,
                index=r,
                parent=region.parent,
                grid=region.grid,
                goal=region.goal,
                q=q[:, r, :size],
                visits=visits[:, r, :size],
                episodes=episodes[:, r].copy(),
                success=last_success[:, r].copy(),
                policy_change=last_change[:, r].copy(),
                stopped_by=[str(s) for s in stopped_by[:, r]],
                history_episodes=hist_episodes[:, :, r],
                history_success=hist_success[:, :, r],
                history_policy_change=hist_change[:, :, r],
                max_steps=_max_steps(config, region.grid),
                q_approx=None if approximation is None else approximation.q_regions[r],
                q_fits=None if approximation is None or approximation.q_fits is None
                else approximation.q_fits[r],
                q_snapshots=snapshots[:, :, r, :size] if snapshot_counts else None,
                snapshot_episodes=snapshot_counts,
            )
        )
    return records


def make_region(problem: GridProblem, grid: Grid, parent: int | None, goal_range: float,
                 q0: np.ndarray) -> _Region:
    """The region of ``grid`` on ``problem``: its physics at the vertices (one
    :meth:`~mgap_jax.core.problem.GridProblem.features` call), its pseudo-goals at
    ``goal_range``, its parent region's index and its initial action values ``q0``
    ``(B, V, 2N)``."""
    features = problem.features(grid.vertices())
    where = f"{type(problem).__name__}.features"
    if not isinstance(features, Mapping) or "metric" not in features:
        raise TypeError(f"{where}: expected a mapping with a 'metric' array, got "
                        f"{type(features).__name__}")
    metric = np.asarray(features["metric"])
    if metric.shape != (grid.size,):
        raise ValueError(f"{where}: expected 'metric' of shape ({grid.size},) (one per point), "
                         f"got {metric.shape}")
    sink = np.asarray(features.get("sink", np.zeros(grid.size, bool)))
    goal = np.asarray(problem.goal_mask(features, goal_range), bool)
    return _Region(grid=grid, parent=parent, goal=goal, metric=metric, sink=sink, q0=q0)


def learnable(region: _Region) -> bool:
    """Whether a region has both pseudo-goals and other vertices (something to learn)."""
    return bool(region.goal.any() and (~region.goal).any())


class LearningInputs(NamedTuple):
    """The arguments of a level's first learning block, in
    :func:`mgap_jax.core.qlearning.learn_batch`'s order: ``learn_batch(*inputs)`` learns the
    block the driver learns first (:func:`learning_inputs`).

    Attributes:
      spec: :class:`~mgap_jax.core.qlearning.GridSpec` (static).
      tables: :class:`~mgap_jax.core.qlearning.RegionTables` ``(R, ...)``.
      params: :class:`~mgap_jax.core.qlearning.GridParams` ``(B, R)``.
      state: the fresh :class:`~mgap_jax.core.qlearning.GridState` ``(B, R)``.
      keys: ``(B, R)`` the block's keys (:func:`item_keys`, pause 0, purpose 0).
      target_episodes: ``(B, R)`` int32, ``min(pc.every, budget.episodes)``.
    """

    spec: ql.GridSpec
    tables: ql.RegionTables
    params: ql.GridParams
    state: ql.GridState
    keys: jax.Array
    target_episodes: jax.Array


def learning_inputs(config: Config, problem: GridProblem | None = None, *,
                    seeds: Sequence[int] | None = None, level: int = 1,
                    regions: Sequence[_Region] | None = None) -> LearningInputs:
    """What :func:`learn_level` passes to the compiled learning block, built from public
    pieces, for calling :func:`mgap_jax.core.qlearning.learn_batch` (and
    :func:`mgap_jax.core.policy.evaluate_batch`) directly.

    Args:
      config: the run configuration (``[learning]``, ``[pc] every``, ``[budget]``, ``[run]``).
      problem: a grid problem (built from ``config`` when omitted).
      seeds: the runs' seeds (default ``run.seed`` onwards, ``run.seeds`` of them).
      level: the level (from 1): its random keys, goal range and sink scale.
      regions: the level's regions (:func:`make_region`); by default the level-1 grid of the
        problem's box, with zero action values.

    Returns:
      :class:`LearningInputs`; ``learn_batch(*inputs)`` equals, bitwise, the state after the
      driver's first block of that level.

    Examples:
      >>> import mgap_jax
      >>> from mgap_jax.core import policy, qlearning
      >>> from mgap_jax.runs import driver
      >>> config = mgap_jax.preset("thermal-2d").replace(run={"seeds": 2})
      >>> inputs = driver.learning_inputs(config)
      >>> state = qlearning.learn_batch(*inputs)
      >>> previous = jax.numpy.zeros(state.visits.shape, jax.numpy.int32)
      >>> rollouts = driver.item_keys(config.run.seed + np.arange(2), 1, 1, 0, 1)
      >>> pause = policy.evaluate_batch(inputs.tables, state.q, previous,
      ...                               inputs.params.max_steps, rollouts, config.pc.rollouts)
    """
    config = with_problem(config, problem)
    problem = problem if problem is not None else build_problem(config)
    if not isinstance(problem, GridProblem):
        raise TypeError(f"problem: expected a GridProblem (the grid learner's), got "
                        f"{type(problem).__name__}")
    dtype = _dtype(config)
    if seeds is None:
        seeds = [config.run.seed + i for i in range(config.run.seeds)]
    seeds = [int(v) for v in seeds]
    n_runs, n_actions = len(seeds), 2 * problem.ndim
    if regions is None:
        grid = Grid.make(problem.lower, problem.upper, problem.spacing)
        regions = [make_region(problem, grid, None, problem.goal_range(level, config.aag.gf),
                               np.zeros((n_runs, grid.size, n_actions)))]
    regions = list(regions)
    tables = region_tables(regions, dtype)
    learner = ql.GridLearner(_grid_spec(config, problem), tables)
    q0 = np.zeros((n_runs, len(regions), learner.n_vertices, n_actions))
    for r, region in enumerate(regions):
        q0[:, r, : region.grid.size] = region.q0
    target = np.full((n_runs, len(regions)), min(config.pc.every, config.budget.episodes))
    return LearningInputs(
        spec=learner.spec,
        tables=tables,
        params=_grid_params(config, problem, level, regions, n_runs, dtype),
        state=learner.init_state(n_runs, q0, dtype),
        keys=item_keys(seeds, level, len(regions), 0, 0),
        target_episodes=jnp.asarray(target, jnp.int32),
    )


# Learning keys that may differ between the runs of one batch: they enter the compiled block as
# per-item scalars (:class:`mgap_jax.core.qlearning.GridParams`), so no recompilation.
BATCHED_LEARNING = ("alpha", "gamma", "gamma_start", "epsilon_start", "epsilon_end",
                    "boundary_reward", "goal_reward")


def run_learning_params(learnings: Sequence[Any]) -> dict[str, np.ndarray]:
    """Per-run learning parameters ``(runs, 1)`` by name (:data:`PARAM_NAMES`) from one
    :class:`~mgap_jax.config.LearningConfig` per run (for :func:`learn_level`'s ``params``)."""

    def column(values):
        return np.asarray(values, np.float64)[:, None]

    return {
        "alpha": column([c.alpha for c in learnings]),
        "epsilon_start": column([c.epsilon_start for c in learnings]),
        "epsilon_end": column([c.epsilon_end for c in learnings]),
        "gamma_start": column([c.gamma if c.gamma_start is None else c.gamma_start
                               for c in learnings]),
        "gamma_end": column([c.gamma for c in learnings]),
        "boundary_reward": column([c.boundary_reward for c in learnings]),
        "goal_reward": column([c.goal_reward for c in learnings]),
    }


def _check_batched_learning(config: Config, learnings: Sequence[Any]) -> None:
    base = config.learning
    for b, one in enumerate(learnings):
        for name in type(base).__dataclass_fields__:
            if name not in BATCHED_LEARNING and getattr(one, name) != getattr(base, name):
                raise ConfigError(f"learning.{name}: cannot differ between the runs of one "
                                  f"batch (run {b}); batched keys: {', '.join(BATCHED_LEARNING)}")


def box_of(problem: Problem):
    """The level-1 box and spacing ``(lower, upper, spacing)`` of a grid problem; ``None`` for
    a quantized one (whose arrays :func:`mgap_jax.core.limits.check_run` does not
    estimate)."""
    if isinstance(problem, QuantizedProblem):
        return None
    return problem.lower, problem.upper, problem.spacing


def _run_quantized(config: Config, problem: QuantizedProblem, *, progress, seeds,
                   **grid_only) -> dynamic.DynamicResult:
    """:func:`run` for a quantized problem: :func:`mgap_jax.runs.dynamic.run` (the quantized
    learner on every level, then the simulations). The arguments of the grid learner's pauses
    and levels do not apply."""
    given = [name for name, value in grid_only.items() if value is not None]
    if given:
        raise ValueError(f"{given[0]}: does not apply to the quantized problem {problem.name!r} "
                         "(it has no regions, pauses or per-run learning variants)")
    return dynamic.run(config, problem, progress=progress, seeds=seeds)


def run(config: Config, *, problem: Problem | None = None,
        policy_source: PolicySource | None = None,
        progress: Progress | None = None,
        on_level: Callable[[LevelRecord], Any] | None = None,
        seeds: Sequence[int] | None = None,
        learning: Sequence[Any] | None = None) -> Result | dynamic.DynamicResult:
    """Run ``config``'s problem as ``config`` says, for ``config.run.seeds`` seeds as one batch.

    A grid problem runs MGAP (levels of regions, pauses, PC, the GA) and gives a
    :class:`Result`; a quantized problem (the pendulum) runs the quantized learner on each of
    its levels and simulates the controllers (:func:`mgap_jax.runs.dynamic.run`), giving a
    :class:`mgap_jax.runs.dynamic.DynamicResult`; ``policy_source``, ``on_level`` and
    ``learning`` do not apply to it.

    Args:
      config: the run configuration.
      problem: the problem instance (built from ``config.problem`` when omitted; when given,
        ``config`` needs no ``[problem] name``: :func:`with_problem`).
      seeds: the runs' seeds (default ``run.seed, run.seed + 1, ...``, ``run.seeds`` of them);
        equal seeds draw equal random numbers.
      learning: one :class:`~mgap_jax.config.LearningConfig` per run, differing from
        ``config.learning`` only in :data:`BATCHED_LEARNING` (a sweep's batch axis).
      policy_source: where the pause's policy comes from (the action values when omitted).
      progress: receives the level starts and the episodes of every block.
      on_level: called with each finished :class:`LevelRecord`.

    Returns:
      The :class:`Result`, whose ``final_success`` is the multi-resolution controller's success
      from random non-goal starts in the whole space; for a quantized problem the
      :class:`~mgap_jax.runs.dynamic.DynamicResult`.
    """
    started = time.perf_counter()
    config = with_problem(config, problem)
    limits.check_run(  # the first level's arrays, before the problem builds tables
        config, runs=config.run.seeds if seeds is None else len(seeds),
        box=problem_box(config) if problem is None else box_of(problem))
    problem = problem if problem is not None else build_problem(config)
    if isinstance(problem, QuantizedProblem):
        return _run_quantized(config, problem, progress=progress, seeds=seeds,
                              policy_source=policy_source, on_level=on_level, learning=learning)
    _dtype(config)
    if seeds is None:
        seeds = [config.run.seed + i for i in range(config.run.seeds)]
    seeds = [int(v) for v in seeds]
    n_runs = len(seeds)
    per_run = None
    if learning is not None:
        if len(learning) != n_runs:
            raise ValueError(f"learning: expected one configuration per run ({n_runs}), "
                             f"got {len(learning)}")
        _check_batched_learning(config, learning)
        per_run = run_learning_params(learning)
    n_levels = config.aag.levels if config.aag.enabled else 1
    gf = config.aag.gf
    n_actions = 2 * problem.ndim

    if policy_source is None and config.ga.enabled:
        policy_source = GAPolicy(config, seeds)
    grid = Grid.make(problem.lower, problem.upper, problem.spacing)
    first = make_region(problem, grid, None, problem.goal_range(1, gf),
                         np.zeros((n_runs, grid.size, n_actions)))
    if not first.goal.any():
        raise ConfigError(
            "problem.goal: no vertex of the level-1 grid satisfies the goal "
            f"(goal {problem.goal.value:g} +- {problem.goal.range:g}); widen the goal range "
            "or refine the spacing"
        )
    if first.goal.all():
        raise ConfigError("problem.goal: every level-1 vertex satisfies the goal; narrow it")

    levels: list[LevelRecord] = []
    current = [first]
    stopped_early = None
    for level in range(1, n_levels + 1):
        records = learn_level(config, problem, level, current, seeds,
                              policy_source=policy_source, progress=progress, params=per_run)
        record = LevelRecord(
            level=level,
            spacing=current[0].grid.spacing,
            goal_range=problem.goal_range(level, gf),
            regions=records,
            approximation=getattr(policy_source, "levels", {}).get(level),
        )
        levels.append(record)
        if on_level is not None:
            on_level(record)
        if level == n_levels:
            break
        children = []
        next_range = problem.goal_range(level + 1, gf)
        for parent_index, parent in enumerate(records):
            found = roi.refine(
                parent.grid, parent.goal, gf, method=config.aag.cluster_method,
                cutoff=config.aag.cluster_cutoff, depth=config.aag.cluster_depth,
            )
            for child in found:
                if config.aag.carry_over:
                    q0 = roi.carry_over(parent.grid, parent.q, child.grid)
                else:  # every level a separate problem from a blank slate (Ch. VIII.3.a)
                    q0 = np.zeros((n_runs, child.grid.size, n_actions))
                candidate = make_region(problem, child.grid, parent_index, next_range, q0)
                if learnable(candidate):
                    children.append(candidate)
        if not children:
            break
        refused = limits.level_fits(config, level + 1, [c.grid.size for c in children],
                                    runs=n_runs, ndim=problem.ndim)
        if refused is not None:  # keep the levels learned, say why there are no more
            warnings.warn(refused, limits.LevelMemoryWarning, stacklevel=2)
            stopped_early = refused
            break
        current = children

    finest = tuple(h * gf ** (n_levels - 1) for h in problem.spacing)
    result = Result(
        config=config,
        problem=problem.describe(),
        seeds=seeds,
        levels=levels,
        final_success=np.zeros(n_runs),
        wall_seconds=0.0,
        components=config.components,
        extra={"finest_spacing": finest, "summary": {"finest_spacing": list(finest)}},
    )
    if stopped_early is not None:
        result.extra["summary"]["stopped_early"] = stopped_early
    final_keys = _keys(seeds, 0, 0, 0, 2)
    final = {"n_starts": config.run.final_rollouts, "random_actions": config.pc.random_actions}
    tables = controller_module.Controller.from_result(result)
    result.final_success = tables.success(final_keys, **final)
    if config.ga.enabled:
        # the multi-resolution controller on the approximations, and on the tables for reference
        approximated = controller_module.Controller.from_result(result, source="approximation")
        success = approximated.success(final_keys, **final)
        fits_alone = controller_module.Controller.from_result(result, source="fits")
        result.extra["per_run"] = {
            "final_success_approximation": success,
            "final_success_tables": result.final_success.copy(),
            "final_success_fits": fits_alone.success(final_keys, **final),
        }
        if config.ga.controller == "approximation":
            result.final_success = success
    result.wall_seconds = time.perf_counter() - started
    return result
