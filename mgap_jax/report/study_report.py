"""The report of a study (:mod:`mgap_jax.runs.study`): the terminal table, ``report.md`` and the
figures, drawn from the study's summary and arrays (as saved, so that ``mgap plot`` redraws them
from the directory)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from mgap_jax.report.plots import new_figure, save_figure


def _fmt(value, pattern: str = "{:.0f}") -> str:
    return "-" if value is None else pattern.format(value)


def text_table(data: Mapping[str, Any]) -> str:
    head = ("problem", "learning", "final success", "episodes to 90 %", "episodes to 95 %")
    rows = [(r["problem"], r["learning"], f"{100 * r['final_success_median']:.1f} %",
             _fmt(r["episodes_to_90_median"]), _fmt(r["episodes_to_95_median"]))
            for r in data["results"]]
    widths = [max(len(str(x)) for x in column) for column in zip(head, *rows, strict=True)]
    lines = ["  ".join(str(x).ljust(w) for x, w in zip(row, widths, strict=True))
             for row in (head, *rows)]
    return "\n".join(lines)


def markdown(data: Mapping[str, Any], figures: Sequence[str] = ()) -> str:
    seeds = data["seeds"]
    lines = [f"# Study {data['name']}", "", data.get("description", ""), "",
             f"{len(data['problem_variants'])} problem variants x {len(data['learning_variants'])}"
             f" learning variants x {len(seeds)} seeds in one batch, "
             f"{data['budget_episodes']} episodes each; {data['wall_seconds']:.1f} s. "
             "Medians over the seeds.", "",
             "| variant | spacing | vertices | non-goal states | state-action pairs |",
             "|---|---|---|---|---|"]
    for v in data["problem_variants"]:
        lines.append(f"| {v['name']} | {', '.join(f'{h:g}' for h in v['spacing'])} | "
                     f"{v['vertices']} | {v['non_goal_states']} | {v['state_action_pairs']} |")
    lines += ["", "| problem | learning | final success | episodes to 90 % | episodes to 95 % |",
              "|---|---|---|---|---|"]
    for r in data["results"]:
        lines.append(f"| {r['problem']} | {r['learning']} | "
                     f"{100 * r['final_success_median']:.1f} % | "
                     f"{_fmt(r['episodes_to_90_median'])} | {_fmt(r['episodes_to_95_median'])} |")
    for series in data.get("series") or []:
        lines += ["", f"Series from {series['start']} (metric {series['start_metric']:.4f}): "
                  + ", ".join(f"{g} met at decision {n}" if n is not None else f"{g} not met"
                              for g, n in zip(series["goals"], series["steps_to_goal"],
                                              strict=True))]
    ref = data.get("dissertation")
    if ref:
        lines += ["", "## Against the dissertation", "", f"Source: {ref['source']}."]
        if "outcome" in ref:
            lines += ["", f"The dissertation: {ref['outcome']}."]
        if "non_goal_states" in ref:
            ours = {v["name"]: v["non_goal_states"] for v in data["problem_variants"]}
            lines += ["", "| variant | non-goal states, dissertation | this study |",
                      "|---|---|---|"]
            lines += [f"| {name} | {theirs} | {ours.get(name, '-')} |"
                      for name, theirs in ref["non_goal_states"].items()]
    if figures:
        lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"


def _curves_figure(data, by: str):

    outer = "problem" if by == "learning" else "learning"
    panels = [v["name"] for v in data[f"{outer}_variants"]]
    n = len(panels)
    columns = min(n, 2)
    rows = -(-n // columns)
    figure = new_figure((6.0 * columns, 3.6 * rows))
    for i, panel in enumerate(panels):
        ax = figure.add_subplot(rows, columns, i + 1)
        for row in data["results"]:
            if row[outer] != panel:
                continue
            curve = row["curve"]
            ax.plot(curve["episodes"], 100 * np.asarray(curve["success_median"], float),
                    label=row[by], lw=1.4)
        ax.set_ylim(0, 102)
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel("episodes")
        ax.set_ylabel("success (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    figure.suptitle(f"{data['name']}: Monte Carlo success (median of {len(data['seeds'])} seeds)")
    return figure


def _value_figure(data, saved):

    problems, learnings = data["problem_variants"], data["learning_variants"]
    n_seeds = len(data["seeds"])
    figure = new_figure((3.6 * len(problems), 3.0 * len(learnings)))
    names = data["state_names"]
    for li, learning in enumerate(learnings):
        for pi, variant in enumerate(problems):
            ax = figure.add_subplot(len(learnings), len(problems), li * len(problems) + pi + 1)
            shape = tuple(int(v) for v in saved[f"shape_{pi}"])
            lower, spacing = saved[f"lower_{pi}"], saved[f"spacing_{pi}"]
            q = saved[f"q_{pi}"][li * n_seeds]  # the learning variant's first seed
            value = q.max(axis=1)  # Eq. 5.3 with the greedy policy
            value = np.where(saved[f"goal_{pi}"], np.nan, value).reshape(shape)
            x = lower[0] + spacing[0] * np.arange(shape[0])
            y = lower[1] + spacing[1] * np.arange(shape[1])
            cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")  # goals grey
            mesh = ax.pcolormesh(x, y, value.T, shading="nearest", cmap=cmap)
            figure.colorbar(mesh, ax=ax, fraction=0.046)
            if li == 0:
                ax.set_title(variant["name"], fontsize=9)
            if pi == 0:
                ax.set_ylabel(f"{learning['name']}\n{names[1]}", fontsize=8)
            if li == len(learnings) - 1:
                ax.set_xlabel(names[0], fontsize=8)
    figure.suptitle(f"{data['name']}: value functions max_a Q(s, a) (first seed; goal "
                    "states grey)")
    return figure


def _series_figures(data):

    series = data["series"]
    names, units = data["state_names"], data["state_units"]
    metric = data["problem"].get("goal_conditions", ["metric"])[0].split()[0]
    first = new_figure((8.0, 2.8 * len(series)))
    second = new_figure((8.0, 1.9 * len(names) + 0.6))
    for s, entry in enumerate(series):
        ax = first.add_subplot(len(series), 1, s + 1)
        steps = np.arange(len(entry["metric"]))  # decision 0 is the start
        per = entry["steps_per_goal"]
        for g, (low, high) in enumerate(entry["goal_bounds"]):
            span = [g * per + 0.5, (g + 1) * per + 0.5]
            top = high if np.isfinite(high) else max(max(entry["metric"]), low) + 0.1
            ax.fill_between(span, [low] * 2, [top] * 2, color="tab:green", alpha=0.2,
                            lw=0, label="goal" if g == 0 else None)
        ax.plot(steps, entry["metric"], "k.-", ms=3, lw=1, label=metric)
        ax.set_ylabel(metric)
        ax.set_title(f"start {entry['start']}", fontsize=9)
        ax.grid(alpha=0.3)
        if s == 0:
            ax.legend(fontsize=8, loc="upper right")
    first.axes[-1].set_xlabel("decision step")
    first.suptitle(f"{data['name']}: {metric} along the goal series")
    for i, (name, unit) in enumerate(zip(names, units, strict=True)):
        ax = second.add_subplot(len(names), 1, i + 1)
        for s, entry in enumerate(series):
            states = np.asarray(entry["states"])
            ax.step(np.arange(len(states)), states[:, i], where="post",
                    label=f"example {s + 1}")
        ax.set_ylabel(f"{name}\n({unit})", fontsize=8)
        ax.grid(alpha=0.3)
    second.axes[0].legend(fontsize=8, loc="upper right", ncol=len(series))
    second.axes[-1].set_xlabel("decision step")
    second.suptitle(f"{data['name']}: the shape along the goal series")
    return first, second


def draw_all(data: Mapping[str, Any], saved: Mapping[str, np.ndarray],
             directory: str | Path) -> list[str]:
    """Draw the study's figures into ``directory``; returns their file names."""

    directory = Path(directory)
    names = []

    def put(figure, name):
        save_figure(figure, directory / name)
        names.append(name)

    if len(data["learning_variants"]) > 1 or len(data["problem_variants"]) == 1:
        put(_curves_figure(data, "learning"), "success_by_problem.png")
    if len(data["problem_variants"]) > 1:
        put(_curves_figure(data, "problem"), "success_by_learning.png")
    if len(data["state_names"]) == 2:
        put(_value_figure(data, saved), "values.png")
    if data.get("series"):
        first, second = _series_figures(data)
        put(first, "series_metric.png")
        put(second, "series_states.png")
    return names
