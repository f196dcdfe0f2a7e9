"""Runs of quantized dynamic problems (the inverted pendulum, Ch. VII) from a configuration.

A quantized problem (:class:`mgap_jax.core.quantized.QuantizedProblem`) simulates continuous
dynamics and stores Q at the nearest vertex of each level's grid; its levels (action sets,
quantizations, goal and outer regions) come from the problem, not from ``[aag]``. This module maps
a configuration onto :func:`mgap_jax.core.quantized.learn`, evaluates the learned controllers by
simulation from the problem's evaluation start (Table IX) for 10 s and 300 s, and writes and reads
run directories:

=================  ============================================================================
``config.toml``     the configuration
``summary.json``    per run and as medians over the batch: episodes per level, mean episode
                    length, whether the 300 s simulation fell, ``max_abs_theta_deg_after_5s``
                    and ``max_abs_theta_dot_deg_after_5s`` of the 300 s simulation
``learned.npz``     the action values, visits and episode histories of every level
                    (:meth:`mgap_jax.core.quantized.QuantizedResult.save`)
``*.png``           for the median run: time histories and phase diagrams of the 10 s and
                    300 s simulations (Fig. 18-23), the value function and policy (Fig. 17, 21)
``report.md``       the table of results and the figures
=================  ============================================================================

Configuration: ``[learning]`` gives ``alpha``, ``gamma`` and the epsilon schedule (epsilon is
the probability of a random action), ``[budget] episodes`` the episodes of every level,
``[aag] enabled`` whether the finer levels are learned (else level 1 only) and ``carry_over``
whether a finer level starts from the coarser one's values, ``[run]`` the seeds. PC and the GA
do not apply to these problems and must be off.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax import config as config_module
from mgap_jax.config import Config, ConfigError
from mgap_jax.core import quantized
from mgap_jax.envs import pendulum
from mgap_jax.runs.records import DynamicResult

SECONDS = (10.0, 300.0)
AFTER = 5.0  # the summary's metrics count from this time on (s)


def is_quantized(problem: Any) -> bool:
    return isinstance(problem, quantized.QuantizedProblem)


def settings(config: Config) -> quantized.QuantizedSettings:
    """The learner's settings from ``[learning]``, ``[budget]`` and ``[aag]``.

    The quantized learner's discount is constant (``learning.gamma``); ``learning.gamma_start``
    and ``gamma_episodes`` are the grid learner's and are not read here.
    ``learning.items_in_parallel`` is the runs' (``runs_in_parallel``).
    """
    if config.pc.enabled:
        raise ConfigError("pc.enabled: policy comparison does not apply to a quantized dynamic "
                          "problem (its episodes are simulations); set it to false")
    if config.ga.enabled:
        raise ConfigError("ga.enabled: the GA does not apply to a quantized dynamic problem; "
                          "set it to false")
    learning = config.learning
    return quantized.QuantizedSettings(
        alpha=learning.alpha,
        gamma=learning.gamma,
        epsilon_start=learning.epsilon_start,
        epsilon_end=learning.epsilon_end,
        epsilon_episodes=learning.epsilon_episodes,
        episodes=config.budget.episodes,
        carry_over=config.aag.carry_over,
        runs_in_parallel=config.learning.items_in_parallel,
    )


def run(config: Config, problem: quantized.QuantizedProblem, *, progress=None,
        seeds=None) -> DynamicResult:
    """Learn the levels for ``config.run.seeds`` seeds as one batch, then simulate.

    ``seeds``: the runs' seeds (default ``run.seed, run.seed + 1, ...``, ``run.seeds`` of
    them). :func:`mgap_jax.runs.driver.run` comes here for a quantized problem.
    """
    began = time.perf_counter()
    learner = settings(config)
    if seeds is None:
        seeds = [config.run.seed + i for i in range(config.run.seeds)]
    seeds = [int(v) for v in seeds]
    levels = len(problem.levels) if config.aag.enabled else 1
    total = levels * config.budget.episodes * len(seeds)
    if progress is not None:
        label = f"{levels} level{'s' if levels > 1 else ''} x {len(seeds)} runs"
        if hasattr(progress, "task"):
            progress.task(label, total)
        else:
            progress.level(1, 1, total)

    def done(record: quantized.LevelResult) -> None:
        if progress is not None:
            progress.advance(config.budget.episodes * len(seeds), float("nan"))

    learned = quantized.learn(problem, seeds, learner, levels=levels, progress=done)
    result = DynamicResult(config=config, problem=problem, learned=learned)
    result.simulations = simulate(result)
    result.wall_seconds = time.perf_counter() - began
    return result


def simulate(result: DynamicResult, seconds=SECONDS) -> dict[float, quantized.Trajectory]:
    """Every run's greedy controller from the problem's evaluation start (Table IX)."""
    start = pendulum.table_ix_state()
    problem = learned_levels(result)
    return {float(s): quantized.simulate(problem, result.learned, start, float(s))
            for s in seconds}


def learned_levels(result: DynamicResult) -> quantized.QuantizedProblem:
    """The problem cut to the levels that were learned (``aag.enabled = false``: level 1)."""
    count = len(result.learned.levels)
    if count == len(result.problem.levels):
        return result.problem

    return dataclasses.replace(result.problem, levels=result.problem.levels[:count])


def metrics(trajectory: quantized.Trajectory, after: float = AFTER) -> dict[str, list]:
    """Per run: fell, fall time, the largest ``|theta|`` (all along and after ``after``) and
    ``|theta_d|`` after ``after`` (deg, deg/s; ``None`` for a run that fell)."""

    def listed(values):
        return [float(v) if np.isfinite(v) else None for v in np.asarray(values, np.float64)]

    return {
        "fell": [bool(v) for v in trajectory.fell],
        "fall_time": listed(trajectory.fall_time),
        "max_abs_theta_deg": listed(quantized.max_abs_after(trajectory, "theta", 0.0)),
        f"max_abs_theta_deg_after_{after:g}s": listed(
            quantized.max_abs_after(trajectory, "theta", after)),
        f"max_abs_theta_dot_deg_after_{after:g}s": listed(
            quantized.max_abs_after(trajectory, "theta_dot", after)),
    }


def _median(values) -> float | None:
    """The median with a fall (``None``) counted as infinitely bad."""
    arr = np.array([np.inf if v is None else v for v in values], np.float64)
    value = float(np.median(arr))
    return value if np.isfinite(value) else None


def median_of(trajectory: quantized.Trajectory) -> int:
    """The run whose ``max |theta|`` after 5 s is the median (falls count as worst)."""
    values = metrics(trajectory)[f"max_abs_theta_deg_after_{AFTER:g}s"]
    order = np.argsort([np.inf if v is None else v for v in values], kind="stable")
    return int(order[(len(order) - 1) // 2])


def median_run(result: DynamicResult) -> int:
    """The median run of the longest simulation (300 s)."""
    return median_of(result.simulations[max(result.simulations)])


def run_rows(seeds, simulation: dict[str, list]) -> list[dict[str, Any]]:
    """One row per run of a simulation's :func:`metrics`."""
    theta_key = f"max_abs_theta_deg_after_{AFTER:g}s"
    rate_key = f"max_abs_theta_dot_deg_after_{AFTER:g}s"
    return [{"seed": seed,
             "fell_300s": simulation["fell"][b],
             "fall_time_300s": simulation["fall_time"][b],
             "max_abs_theta_deg": simulation["max_abs_theta_deg"][b],
             theta_key: simulation[theta_key][b],
             rate_key: simulation[rate_key][b]} for b, seed in enumerate(seeds)]


def summary(result: DynamicResult) -> dict[str, Any]:
    """The ``summary.json`` of a quantized run."""
    problem = result.problem
    learned = result.learned
    per_level = []
    for record in learned.levels:
        lengths = np.asarray(record.episode_lengths)
        per_level.append({
            "level": record.index + 1,
            "actions": [float(a) for a in record.actions],
            "quantization": list(record.grid.spacing),
            "goal": record.goal.describe(problem.coordinate_names),
            "outer": record.outer.describe(problem.coordinate_names),
            "vertices": int(record.grid.size),
            "visited_vertices": [int(v) for v in (np.asarray(record.visits) > 0).sum(axis=1)],
            "episodes": int(lengths.shape[1]),
            "mean_episode_length_last_500": [float(v) for v in lengths[:, -500:].mean(axis=1)],
            "steps": [int(v) for v in np.asarray(record.steps)],
            "seconds": record.seconds,
        })
    simulations = {}
    for seconds, trajectory in sorted(result.simulations.items()):
        simulations[f"{seconds:g}s"] = metrics(trajectory)
    longest = simulations[f"{max(result.simulations):g}s"]
    theta_key = f"max_abs_theta_deg_after_{AFTER:g}s"
    rate_key = f"max_abs_theta_dot_deg_after_{AFTER:g}s"
    runs = run_rows(result.seeds, longest)
    seconds_long = max(result.simulations)
    return {
        "problem": problem.name,
        "name": result.config.name,
        "description": result.config.description,
        "kind": "quantized",
        "components": ["AAG"] if len(learned.levels) > 1 else [],
        "seeds": result.seeds,
        "episodes_per_level": result.config.budget.episodes,
        "levels": per_level,
        "simulated_seconds": [float(s) for s in sorted(result.simulations)],
        "evaluation_start": {"theta_deg": 0.5, "theta_dot_deg_s": 0.0, "x_m": 0.0,
                             "x_dot_m_s": 0.0},
        # the 300 s simulation's figures, for the median controller and per run
        theta_key: _median(longest[theta_key]),
        rate_key: _median(longest[rate_key]),
        "max_abs_theta_deg": _median(longest["max_abs_theta_deg"]),
        "runs_fell": int(sum(longest["fell"])),
        "median_run_seed": result.seeds[median_run(result)],
        "simulation_seconds_for_metrics": seconds_long,
        "runs": runs,
        "simulations": simulations,
        "problem_details": problem.describe(),
        "wall_seconds": result.wall_seconds,
    }


def load(directory: str | Path, problem: quantized.QuantizedProblem, *,
         simulated: bool = True) -> DynamicResult:
    """A saved run of ``problem`` (built from the directory's ``config.toml`` by the caller);
    ``simulated`` repeats its simulations (deterministic and quick)."""
    directory = Path(directory)
    config = config_module.load(directory / "config.toml")
    learned = quantized.QuantizedResult.load(directory / "learned.npz")
    data = json.loads((directory / "summary.json").read_text())
    result = DynamicResult(config=config, problem=problem, learned=learned,
                           wall_seconds=float(data.get("wall_seconds", 0.0)))
    if simulated:
        result.simulations = simulate(result, data.get("simulated_seconds", SECONDS))
    return result
