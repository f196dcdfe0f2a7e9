"""The report of a sweep (:mod:`mgap_jax.runs.sweep`): the terminal table, ``report.md`` and the
figures (level-1 success per grid point, episodes used, and a heat map over two keys)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax.report.plots import new_figure, save_figure
from mgap_jax.runs.records import SweepResult
from mgap_jax.runs.sweep import points


def text_table(data: Mapping[str, Any]) -> str:
    keys = list(data["grid"])
    head = [*keys, "runs", "episodes used (median, IQR)", "final success (median)"]
    rows = []
    for p in data["points"]:
        e = p["episodes_used"]
        rows.append([*(str(p[k]) for k in keys), str(p["runs"]),
                     f"{e['median']:.0f} ({e['q1']:.0f}-{e['q3']:.0f})",
                     f"{100 * p['final_success']['median']:.1f} %"])
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    return "\n".join("  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True))
                     for r in (head, *rows))


def markdown(data: Mapping[str, Any], figures: Sequence[str]) -> str:
    keys = list(data["grid"])
    lines = [f"# Sweep of {data['name']}", "",
             f"{len(data['points'])} grid points x {len(data['seeds'])} seeds = {data['runs']} "
             f"runs in {data['groups']} compiled group(s); {data['wall_seconds']:.1f} s.", "",
             "| " + " | ".join([*keys, "episodes used: median (IQR)", "final success: median",
                                "states"]) + " |",
             "|" + "---|" * (len(keys) + 3)]
    for p in data["points"]:
        e = p["episodes_used"]
        lines.append("| " + " | ".join([*(str(p[k]) for k in keys),
                                        f"{e['median']:.0f} ({e['q1']:.0f}-{e['q3']:.0f})",
                                        f"{100 * p['final_success']['median']:.1f} %",
                                        f"{p['states_multi']['median']:.0f}"]) + " |")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{n}]({n})" for n in figures]
    return "\n".join(lines) + "\n"




def _label(point: Mapping[str, Any], keys) -> str:
    return ", ".join(f"{k.split('.')[-1]} = {point[k]}" for k in keys)


def draw_all(result: SweepResult, directory: str | Path) -> list[str]:
    directory = Path(directory)
    keys = list(result.grid)
    point_list = points(result.grid)
    names = []

    figure = new_figure((8.0, 4.8))
    ax = figure.add_subplot(1, 1, 1)
    for i, point in enumerate(point_list):
        runs = result.curves.get(i, [])
        if not runs:
            continue
        episodes = np.asarray(runs[0]["episodes"], np.float64)
        success = np.array([r["success"] for r in runs], np.float64)
        valid = episodes >= 0
        with np.errstate(all="ignore"):
            median = np.nanmedian(success, axis=0)
            low, high = np.nanpercentile(success, [25, 75], axis=0)
        line, = ax.plot(episodes[valid], 100 * median[valid], lw=1.3,
                        label=_label(point, keys))
        ax.fill_between(episodes[valid], 100 * low[valid], 100 * high[valid],
                        color=line.get_color(), alpha=0.15, lw=0)
    ax.set_xlabel("episodes (level 1)")
    ax.set_ylabel("Monte Carlo success (%)")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"sweep of {result.config.name}: level-1 success, median and IQR per point")
    save_figure(figure, directory / "success.png")
    names.append("success.png")

    figure = new_figure((max(6.0, 0.6 * len(point_list) + 3), 4.5))
    ax = figure.add_subplot(1, 1, 1)
    data = [[r["episodes_used"] for r in result.rows if r["point"] == i]
            for i in range(len(point_list))]
    ax.boxplot(data, showmeans=False)
    ax.set_xticks(range(1, len(point_list) + 1),
                  [_label(p, keys) for p in point_list], rotation=45, ha="right", fontsize=7)
    ax.set_ylabel("episodes used")
    ax.set_title("episodes used per grid point")
    ax.grid(alpha=0.3, axis="y")
    save_figure(figure, directory / "episodes.png")
    names.append("episodes.png")

    if len(keys) == 2:
        first, second = (result.grid[k] for k in keys)
        table = np.full((len(first), len(second)), np.nan)
        for i, point in enumerate(point_list):
            a, b = first.index(point[keys[0]]), second.index(point[keys[1]])
            table[a, b] = np.median([r["episodes_used"] for r in result.rows if r["point"] == i])
        figure = new_figure((6.4, 5.0))
        ax = figure.add_subplot(1, 1, 1)
        image = ax.imshow(table, origin="lower", cmap="viridis_r", aspect="auto")
        for a in range(len(first)):
            for b in range(len(second)):
                ax.text(b, a, f"{table[a, b]:.0f}", ha="center", va="center", fontsize=8,
                        color="white")
        ax.set_xticks(range(len(second)), [str(v) for v in second])
        ax.set_yticks(range(len(first)), [str(v) for v in first])
        ax.set_xlabel(keys[1])
        ax.set_ylabel(keys[0])
        figure.colorbar(image, ax=ax, label="episodes used (median)")
        ax.set_title("episodes to the criteria (median over seeds)")
        save_figure(figure, directory / "episodes_heatmap.png")
        names.append("episodes_heatmap.png")
    return names
