"""The report of a quantized problem's run (the inverted pendulum, Ch. VII): the figures of
its median run and ``report.md``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax.report import plots_dynamic
from mgap_jax.runs import dynamic
from mgap_jax.runs.records import DynamicResult


def draw_all(result: DynamicResult, directory: str | Path) -> list[str]:
    """The figures of the median run; returns the file names."""
    directory = Path(directory)
    run_index = dynamic.median_run(result)
    bands, goal_angle = goal_drawing(result)
    seed = result.seeds[run_index]
    names = []
    for _, trajectory in sorted(result.simulations.items()):
        paths = plots_dynamic.trajectory_figures(
            directory, trajectory, run=run_index, bands=bands, goal_angle=goal_angle,
            prefix="simulation", title=f"{result.config.name}, seed {seed} (median run)")
        names += [p.name for p in paths]
    path = plots_dynamic.value_policy_maps(
        directory / "value_policy.png",
        plots_dynamic.layers_from_result(dynamic.learned_levels(result), result.learned, run_index),
        title=f"{result.config.name}, seed {seed} (median run)")
    names.append(path.name)
    return names


def goal_drawing(result: DynamicResult):
    raw = dict(result.problem.config)
    bands = [tuple(b) for b in raw.get("bands", ())][: len(result.learned.levels)]
    return bands, None if bands else raw.get("goal_angle")


def markdown(summary_data: dict[str, Any], figures=()) -> str:
    theta_key = f"max_abs_theta_deg_after_{dynamic.AFTER:g}s"
    rate_key = f"max_abs_theta_dot_deg_after_{dynamic.AFTER:g}s"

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
