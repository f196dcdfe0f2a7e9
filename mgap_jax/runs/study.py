"""Studies: variants of one Q-learning problem learned side by side in one compiled batch.

The developmental stages of Ch. VIII.1 repeat one level of Q-learning over variants: four
spacings under three exploration schedules (Tables XIX, XX; Fig. 40-44) and four goals on one
four-state grid that are then commanded one after another (Tables XXI-XXV; Fig. 45-47). A study
is a configuration with a ``[study]`` table (:class:`mgap_jax.config.StudyConfig`):

- ``problem`` variants change ``[problem]`` keys that keep the number of states (the spacing, the
  goal). Each is one *region* of the batch: its own grid and goal table, padded to a common size.
- ``learning`` variants change the batched learning scalars (exploration, discount, learning
  rate, rewards). Each is a block of *runs* of the batch, one run per seed.

Every learning variant meets every problem variant for every seed in one call of the learner
(:func:`mgap_jax.runs.driver.learn_level`), so a study costs one compilation. The seeds are the same
in every variant (common random numbers), which makes the comparisons less noisy.

A ``series`` then drives the greedy controllers of named problem variants in turn,
``series_steps`` decisions each, from each start: at a vertex meeting the current goal the shape
is held, elsewhere the greedy move is taken (a move past the limits is refused, as in learning).
The series uses the first learning variant's first seed.

A study writes a directory like a run (atomically): ``config.toml``, ``study.json``,
``arrays.npz``, the figures and ``report.md``; :func:`draw_all` redraws the figures from the
saved files (``mgap plot DIR``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax import config as config_module
from mgap_jax.config import Config, ConfigError, LearningConfig
from mgap_jax.core.grids import Grid, action_move
from mgap_jax.core.problem import GridProblem
from mgap_jax.runs import driver
from mgap_jax.runs.progress import Progress
from mgap_jax.runs.records import StudyResult, Variant

# Learning keys a variant may change without changing the compiled program.
BATCHED = driver.BATCHED_LEARNING
THRESHOLDS = (0.9, 0.95)


def _describe(changes: Mapping[str, Any]) -> str:
    def text(value):
        if isinstance(value, list | tuple):
            return ",".join(text(v) for v in value)
        return f"{value:g}" if isinstance(value, float) else str(value)

    return "; ".join(f"{k} = {text(v)}" for k, v in changes.items()) or "as configured"


def _split_name(entry: Mapping[str, Any], key: str) -> tuple[str | None, dict[str, Any]]:
    entry = dict(entry)
    name = entry.pop("name", None)
    if name is not None and not isinstance(name, str):
        raise ConfigError(f"{key}.name: expected a string, got {name!r}")
    return name, entry


def problem_variants(config: Config) -> tuple[list[Variant], list[GridProblem]]:
    """The problem variants and their problem instances (errors name ``study.problem[i]``)."""
    variants, problems = [], []
    for i, entry in enumerate(config.study.problem or ({},)):
        key = f"study.problem[{i}]"
        name, changes = _split_name(entry, key)
        try:
            problem = driver.build_problem(config.replace(problem=changes))
        except ConfigError as error:
            raise ConfigError(f"{key}: {error}") from None
        variants.append(Variant(name or _describe(changes), changes))
        problems.append(problem)
    first = problems[0]
    for i, problem in enumerate(problems[1:], start=1):
        if problem.state_names != first.state_names or problem.reward != first.reward:
            raise ConfigError(
                f"study.problem[{i}]: every variant must keep the states "
                f"({', '.join(first.state_names)}) and the reward ({first.reward})"
            )
    return variants, problems


def learning_variants(config: Config) -> tuple[list[Variant], list[LearningConfig]]:
    """The learning variants, each merged into ``[learning]`` and validated."""
    variants, learnings = [], []
    base = config_module.to_mapping(config.learning)
    for i, entry in enumerate(config.study.learning or ({},)):
        key = f"study.learning[{i}]"
        name, changes = _split_name(entry, key)
        unknown = sorted(set(changes) - set(BATCHED))
        if unknown:
            raise ConfigError(
                f"{key}.{unknown[0]}: not a key a variant can change in one batch (expected one "
                f"of {', '.join(BATCHED)}; set the others in [learning])"
            )
        learnings.append(config_module.from_mapping(LearningConfig, {**base, **changes}, key))
        variants.append(Variant(name or _describe(changes), changes))
    return variants, learnings


def run(config: Config, *, progress: Progress | None = None) -> StudyResult:
    """Learn every problem variant under every learning variant for every seed, in one batch."""
    if not config.study.enabled:
        raise ConfigError("study: the configuration has no [study] variants")
    started = time.perf_counter()
    p_variants, problems = problem_variants(config)
    l_variants, learnings = learning_variants(config)
    gf = config.aag.gf
    seeds = [config.run.seed + i for i in range(config.run.seeds)]
    run_seeds = [s for _ in learnings for s in seeds]
    n_runs = len(run_seeds)
    n_actions = 2 * problems[0].ndim

    regions, features = [], []
    for i, problem in enumerate(problems):
        grid = Grid.make(problem.lower, problem.upper, problem.spacing)
        region = driver.make_region(problem, grid, None, problem.goal_range(1, gf),
                                     np.zeros((n_runs, grid.size, n_actions)))
        if not driver.learnable(region):
            what = "no" if not region.goal.any() else "every"
            raise ConfigError(f"study.problem[{i}]: {what} vertex of its grid meets the goal")
        regions.append(region)
        features.append({k: np.asarray(v) for k, v in problem.features(grid.vertices()).items()
                         if np.asarray(v).dtype.kind == "f"})

    params = driver.run_learning_params([c for c in learnings for _ in seeds])
    params["goal_value"] = np.array([[p.goal.value for p in problems]], np.float64)
    params["sink_scale"] = np.array([[p.sink_scale(1, gf) for p in problems]], np.float64)
    records = driver.learn_level(config, problems[0], 1, regions, run_seeds, progress=progress,
                                 params=params, key_regions=[0] * len(regions))
    result = StudyResult(config=config, seeds=seeds, problem_variants=p_variants,
                         learning_variants=l_variants, problems=problems, records=records,
                         features=features)
    if config.study.series:
        result.series = run_series(result)
    result.wall_seconds = time.perf_counter() - started
    return result


# ---------------------------------------------------------------------------- the goal series


def _goal_bounds(problem: GridProblem) -> tuple[float, float]:
    goal = problem.goal
    if goal.kind == "band":
        return goal.value - goal.range, goal.value + goal.range
    if goal.kind == "at_least":
        return goal.value, float("inf")
    return float("-inf"), goal.value


def run_series(result: StudyResult) -> list[dict[str, Any]]:
    """Command the named variants' goals one after another from every start (Table XXIV)."""
    study = result.config.study
    names = [v.name for v in result.problem_variants]
    order = []
    for i, name in enumerate(study.series):
        if name not in names:
            raise ConfigError(f"study.series[{i}]: no problem variant named {name!r} "
                              f"(variants: {', '.join(names)})")
        order.append(names.index(name))
    grids = [r.grid for r in result.records]
    grid = grids[order[0]]
    if any(grids[k].shape != grid.shape or not np.allclose(grids[k].lower, grid.lower)
           or not np.allclose(grids[k].spacing, grid.spacing) for k in order):
        raise ConfigError("study.series: the variants of a series must share one grid")
    if not study.series_starts:
        raise ConfigError("study.series_starts: a series needs at least one start")
    out = []
    for s, start in enumerate(study.series_starts):
        key = f"study.series_starts[{s}]"
        if len(start) != grid.ndim:
            raise ConfigError(f"{key}: expected {grid.ndim} values "
                              f"({', '.join(result.problems[0].state_names)}), got {len(start)}")
        index = np.rint((np.asarray(start) - np.asarray(grid.lower))
                        / np.asarray(grid.spacing)).astype(int)
        if np.any(index < 0) or np.any(index >= np.asarray(grid.shape)):
            raise ConfigError(f"{key}: {list(start)} lies outside the state space "
                              f"{list(grid.lower)}..{list(grid.upper)}")
        out.append(_series_from(result, grid, order, index))
    return out


def _series_from(result: StudyResult, grid: Grid, order: list[int],
                 index: np.ndarray) -> dict[str, Any]:
    """One series from the vertex ``index``: decision 0 is the start, then ``series_steps``
    decisions per goal."""
    n = result.config.study.series_steps
    lower, spacing = np.asarray(grid.lower), np.asarray(grid.spacing)
    shape = np.asarray(grid.shape)
    strides = np.cumprod(np.r_[shape[1:], 1][::-1])[::-1]
    trace: dict[str, list] = {"states": [], "metric": [], "goal_index": [], "in_goal": [],
                              "actions": []}
    coefficients: dict[str, list[float]] = {k: [] for k in result.features[order[0]]}

    def record(k: int, action: int | None) -> None:
        flat = int(index @ strides)
        trace["states"].append([float(v) for v in lower + index * spacing])
        trace["metric"].append(float(result.features[k]["metric"][flat]))
        for name, values in coefficients.items():
            values.append(float(result.features[k][name][flat]))
        trace["goal_index"].append(k)
        trace["in_goal"].append(bool(result.records[k].goal[flat]))
        trace["actions"].append(action)

    record(order[0], None)
    for k in order:
        q, goal = result.records[k].q[0], result.records[k].goal
        for _ in range(n):
            flat = int(index @ strides)
            if goal[flat]:
                action = -1  # the goal is met: hold the shape
            else:
                action = int(np.argmax(q[flat]))
                moved = index.copy()
                axis, direction = action_move(action)
                moved[axis] += direction
                if np.all(moved >= 0) and np.all(moved < shape):
                    index = moved  # a move past the limits is refused
            record(k, action)
    names = [v.name for v in result.problem_variants]
    in_goal = trace["in_goal"]
    return {
        "start": trace["states"][0],
        "start_metric": trace["metric"][0],
        "steps_per_goal": n,
        **trace,
        "coefficients": coefficients,
        "goals": [names[k] for k in order],
        "goal_bounds": [list(_goal_bounds(result.problems[k])) for k in order],
        "steps_to_goal": [_first_true(in_goal[1 + i * n: 1 + (i + 1) * n])
                          for i in range(len(order))],
    }
def _first_true(values: Sequence[bool]) -> int | None:
    for i, v in enumerate(values):
        if v:
            return i + 1
    return None


# ---------------------------------------------------------------------------- summary and saving


def _first_reaching(episodes: np.ndarray, success: np.ndarray, threshold: float) -> float | None:
    reached = np.flatnonzero(success >= threshold)
    return None if reached.size == 0 else float(episodes[reached[0]])


def _median(values) -> float | None:
    values = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.median(values)) if values else None


def summary(result: StudyResult) -> dict[str, Any]:
    """The JSON summary: variants, per-pair curves and milestones, the series."""
    problem_rows = []
    for variant, record, problem in zip(result.problem_variants, result.records,
                                        result.problems, strict=True):
        non_goal = int((~record.goal).sum())
        problem_rows.append({
            "name": variant.name,
            "changes": variant.changes,
            "spacing": list(record.grid.spacing),
            "goal": problem.describe()["goal"],
            "vertices": int(record.grid.size),
            "goal_states": int(record.goal.sum()),
            "non_goal_states": non_goal,
            "state_action_pairs": non_goal * 2 * record.grid.ndim,
        })
    pairs = []
    for p, record in enumerate(result.records):
        for l_index, variant in enumerate(result.learning_variants):
            runs = result.runs_of(l_index)
            episodes = record.history_episodes[:, runs]
            success = record.history_success[:, runs]
            axis = np.nanmax(np.where(episodes < 0, np.nan, episodes), axis=1)
            with np.errstate(all="ignore"):
                median = np.nanmedian(success, axis=1)
            row = {
                "problem": result.problem_variants[p].name,
                "learning": variant.name,
                "final_success": record.success[runs].tolist(),
                "final_success_median": float(np.median(record.success[runs])),
                "episodes": record.episodes[runs].tolist(),
                "curve": {"episodes": axis.tolist(), "success_median": median.tolist()},
            }
            for threshold in THRESHOLDS:
                per_seed = [_first_reaching(episodes[:, b], success[:, b], threshold)
                            for b in range(success.shape[1])]
                row[f"episodes_to_{round(threshold * 100)}"] = per_seed
                row[f"episodes_to_{round(threshold * 100)}_median"] = _median(per_seed)
            pairs.append(row)
    return {
        "kind": "study",
        "name": result.config.name,
        "description": result.config.description,
        "problem": result.problems[0].describe(),
        "state_names": list(result.problems[0].state_names),
        "state_units": list(result.problems[0].state_units),
        "seeds": result.seeds,
        "budget_episodes": result.config.budget.episodes,
        "problem_variants": problem_rows,
        "learning_variants": [{"name": v.name, "changes": v.changes}
                              for v in result.learning_variants],
        "results": pairs,
        "series": result.series,
        "wall_seconds": result.wall_seconds,
    }


def arrays(result: StudyResult) -> dict[str, np.ndarray]:
    out = {}
    for p, record in enumerate(result.records):
        out[f"q_{p}"] = record.q
        out[f"goal_{p}"] = record.goal
        out[f"metric_{p}"] = result.features[p]["metric"]
        out[f"lower_{p}"] = np.asarray(record.grid.lower)
        out[f"spacing_{p}"] = np.asarray(record.grid.spacing)
        out[f"shape_{p}"] = np.asarray(record.grid.shape)
        out[f"history_episodes_{p}"] = record.history_episodes
        out[f"history_success_{p}"] = record.history_success
        out[f"visits_{p}"] = record.visits
    return out


def load(directory: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The saved summary and arrays of a study directory."""
    directory = Path(directory)
    data = json.loads((directory / "study.json").read_text())
    with np.load(directory / "arrays.npz") as stored:
        saved = {k: stored[k] for k in stored.files}
    return data, saved


