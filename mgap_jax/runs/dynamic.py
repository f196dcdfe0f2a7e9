"""Runs of quantized dynamic problems (the inverted pendulum, Ch. VII) from a configuration.

A quantized problem (:class:`mgap_jax.core.quantized.QuantizedProblem`) simulates continuous dynamics
and stores Q at the nearest vertex of each level's grid; its levels (action sets, quantizations,
goal and outer regions) come from the problem, not from ``[aag]``. This module maps a
configuration onto :func:`mgap_jax.core.quantized.learn`, evaluates the learned controllers by
simulation from the problem's evaluation start (Table IX) for 10 s and 300 s, and writes and
reads run directories:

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

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax import config as config_module
from mgap_jax.core import quantized
from mgap_jax.config import Config, ConfigError
from mgap_jax.runs.results import dumps_json, write_atomically

SECONDS = (10.0, 300.0)
AFTER = 5.0  # the summary's metrics count from this time on (s)


def is_quantized(problem: Any) -> bool:
    return isinstance(problem, quantized.QuantizedProblem)


def settings(config: Config) -> quantized.LearningSettings:
    """The learner's settings from ``[learning]``, ``[budget]`` and ``[aag]``."""
    if config.pc.enabled:
        raise ConfigError("pc.enabled: policy comparison does not apply to a quantized dynamic "
                          "problem (its episodes are simulations); set it to false")
    if config.ga.enabled:
        raise ConfigError("ga.enabled: the GA does not apply to a quantized dynamic problem; "
                          "set it to false")
    learning = config.learning
    return quantized.LearningSettings(
        alpha=learning.alpha,
        gamma=learning.gamma,
        epsilon_start=learning.epsilon_start,
        epsilon_end=learning.epsilon_end,
        epsilon_episodes=learning.epsilon_episodes,
        episodes=config.budget.episodes,
        carry_over=config.aag.carry_over,
    )


@dataclass
class DynamicResult:
    """A finished batch: the configuration, the learned levels and the simulations."""

    config: Config
    problem: quantized.QuantizedProblem
    learned: quantized.QuantizedResult
    simulations: dict[float, quantized.Trajectory] = field(default_factory=dict)
    wall_seconds: float = 0.0

    @property
    def seeds(self) -> list[int]:
        return list(self.learned.seeds)


def run(config: Config, problem: quantized.QuantizedProblem, *, progress=None) -> DynamicResult:
    """Learn the levels for ``config.run.seeds`` seeds as one batch, then simulate."""
    began = time.perf_counter()
    learner = settings(config)
    seeds = [config.run.seed + i for i in range(config.run.seeds)]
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
    from mgap_jax.envs import pendulum

    start = pendulum.table_ix_state()
    problem = _learned_levels(result)
    return {float(s): quantized.simulate(problem, result.learned, start, float(s))
            for s in seconds}


def _learned_levels(result: DynamicResult) -> quantized.QuantizedProblem:
    """The problem cut to the levels that were learned (``aag.enabled = false``: level 1)."""
    count = len(result.learned.levels)
    if count == len(result.problem.levels):
        return result.problem
    import dataclasses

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


def draw_all(result: DynamicResult, directory: str | Path) -> list[str]:
    """The figures of the median run; returns the file names."""
    from mgap_jax.report import plots_dynamic

    directory = Path(directory)
    run_index = median_run(result)
    bands, goal_angle = _goal_drawing(result)
    seed = result.seeds[run_index]
    names = []
    for _, trajectory in sorted(result.simulations.items()):
        paths = plots_dynamic.trajectory_figures(
            directory, trajectory, run=run_index, bands=bands, goal_angle=goal_angle,
            prefix="simulation", title=f"{result.config.name}, seed {seed} (median run)")
        names += [p.name for p in paths]
    path = plots_dynamic.value_policy_maps(
        directory / "value_policy.png",
        plots_dynamic.layers_from_result(_learned_levels(result), result.learned, run_index),
        title=f"{result.config.name}, seed {seed} (median run)")
    names.append(path.name)
    return names


def _goal_drawing(result: DynamicResult):
    raw = dict(result.problem.config)
    bands = [tuple(b) for b in raw.get("bands", ())][: len(result.learned.levels)]
    return bands, None if bands else raw.get("goal_angle")


def markdown(summary_data: dict[str, Any], figures=()) -> str:
    theta_key = f"max_abs_theta_deg_after_{AFTER:g}s"
    rate_key = f"max_abs_theta_dot_deg_after_{AFTER:g}s"

    def fmt(value, pattern="{:.3f}"):
        return "fell" if value is None else pattern.format(value)

    lines = [f"# {summary_data['name']}: quantized Q-learning"
             + (" + AAG" if summary_data["components"] else ""), "",
             summary_data.get("description", ""), "",
             f"Seeds {', '.join(map(str, summary_data['seeds']))}; "
             f"{summary_data['episodes_per_level']} episodes per level; "
             f"{summary_data['wall_seconds']:.1f} s.", "",
             "| level | actions (N) | quantization | goal | mean episode length, last 500 |",
             "|---|---|---|---|---|"]
    for level in summary_data["levels"]:
        lengths = level["mean_episode_length_last_500"]
        lines.append(f"| {level['level']} | {', '.join(f'{a:g}' for a in level['actions'])} | "
                     f"{', '.join(f'{h:g}' for h in level['quantization'])} | {level['goal']} | "
                     f"{np.median(lengths):.0f} (median of runs) |")
    lines += ["", f"Simulated {summary_data['simulation_seconds_for_metrics']:g} s from theta "
              "= 0.5 deg (Table IX), greedy controller, level picked by the state:", "",
              "| seed | fell | max abs theta (deg) | after 5 s: max abs theta (deg) | "
              "max abs theta_dot (deg/s) |", "|---|---|---|---|---|"]
    for run in summary_data["runs"]:
        lines.append(f"| {run['seed']} | {'yes' if run['fell_300s'] else 'no'} | "
                     f"{fmt(run['max_abs_theta_deg'])} | {fmt(run[theta_key])} | "
                     f"{fmt(run[rate_key])} |")
    lines += ["", f"Medians: max |theta| {fmt(summary_data['max_abs_theta_deg'])} deg; after 5 s "
              f"max |theta| {fmt(summary_data[theta_key])} deg and max |theta_dot| "
              f"{fmt(summary_data[rate_key])} deg/s; {summary_data['runs_fell']} of "
              f"{len(summary_data['runs'])} runs fell. The dissertation: AAG holds |theta| <= "
              "0.3 deg within 5 s and |theta_dot| < 0.5 deg/s after; Q alone oscillates "
              "between about -1 and +2 deg (Ch. VII.C)."]
    if figures:
        lines += ["", "## Figures (the median run)", ""] + [f"![{n}]({n})" for n in figures]
    return "\n".join(lines) + "\n"


def save(result: DynamicResult, directory: str | Path, *, force: bool = False,
         figures: bool = True) -> Path:
    """Write the run directory atomically; returns its path."""
    data = summary(result)

    def fill(staging: Path) -> None:
        (staging / "config.toml").write_text(config_module.dumps(result.config))
        (staging / "summary.json").write_text(dumps_json(data))
        result.learned.save(staging / "learned.npz")
        names = draw_all(result, staging) if figures else []
        (staging / "report.md").write_text(markdown(data, names))

    return write_atomically(Path(directory), fill, force=force)


def is_run(directory: str | Path) -> bool:
    return (Path(directory) / "learned.npz").is_file()


def load(directory: str | Path, *, simulated: bool = True) -> DynamicResult:
    """A saved run; ``simulated`` repeats its simulations (deterministic and quick)."""
    from mgap_jax.runs import driver

    directory = Path(directory)
    config = config_module.load(directory / "config.toml")
    problem = driver.build_problem(config)
    learned = quantized.QuantizedResult.load(directory / "learned.npz")
    data = json.loads((directory / "summary.json").read_text())
    result = DynamicResult(config=config, problem=problem, learned=learned,
                           wall_seconds=float(data.get("wall_seconds", 0.0)))
    if simulated:
        result.simulations = simulate(result, data.get("simulated_seconds", SECONDS))
    return result
