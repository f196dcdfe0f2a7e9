"""The short Markdown report of an MGAP run directory, and the summary table printed at the
end."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mgap_jax.runs import results as results_module
from mgap_jax.runs.records import Result


def _box(lower, upper, digits: int = 4) -> str:
    return " x ".join(f"[{lo:.{digits}g}, {hi:.{digits}g}]" for lo, hi in zip(lower, upper,
                                                                             strict=True))


def _median_range(values: Sequence[float], fmt: str) -> str:
    values = np.asarray(values, dtype=np.float64)
    if values.size == 1:
        return format(values[0], fmt)
    low, mid, high = (format(v, fmt) for v in (values.min(), np.median(values), values.max()))
    return f"{mid} ({low}-{high})"


def table_rows(result: Result) -> list[tuple[str, ...]]:
    """Rows ``(level, roi, box, episodes, success, policy change, stopped by)`` over runs."""
    rows = []
    for level in result.levels:
        for region in level.regions:
            stops = sorted(set(region.stopped_by))
            rows.append(
                (
                    str(level.level),
                    str(region.index + 1),
                    _box(region.grid.lower, region.grid.upper),
                    _median_range(region.episodes, ".0f"),
                    _median_range(100 * np.asarray(region.success), ".1f") + " %",
                    _median_range(100 * np.asarray(region.policy_change), ".1f") + " %",
                    "/".join(stops),
                )
            )
    return rows


_HEADER = ("level", "ROI", "region", "episodes", "success", "policy change", "stopped by")


def text_table(result: Result) -> str:
    """A plain-text table of the levels and regions, and the totals, for the terminal."""
    rows = [_HEADER] + table_rows(result)
    widths = [max(len(r[i]) for r in rows) for i in range(len(_HEADER))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("")
    lines.extend(_totals(result))
    return "\n".join(lines)


def _totals(result: Result) -> list[str]:
    summary = results_module.summary(result)
    runs = summary.get("runs", [summary])
    used = [r["episodes_used"] for r in runs]
    allowed = [r["episodes_allowed"] for r in runs]
    final = [100 * r["final_success"] for r in runs]
    reduction = [100 * r["episode_reduction"] for r in runs]
    seeds = f" (median and range over {len(runs)} seeds)" if len(runs) > 1 else ""
    return [
        f"problem {summary['problem']}, components Q + {' + '.join(summary['components']) or '-'}"
        f"{seeds}",
        f"episodes used {_median_range(used, '.0f')} of {_median_range(allowed, '.0f')} allowed "
        f"({_median_range(reduction, '.1f')} % fewer)",
        f"states multi-resolution {summary['states_multi']:,} vs single "
        f"{summary['states_single']:,}; pairs {summary['pairs_multi']:,} vs "
        f"{summary['pairs_single']:,}",
        f"final success of the multi-resolution controller {_median_range(final, '.1f')} %",
        *_ga_totals(runs),
        f"wall time {summary['wall_seconds']:.1f} s",
    ]


def _ga_totals(runs: Sequence[dict]) -> list[str]:
    """With the GA on: stored numbers against pairs, both controllers, the genomes per level."""
    if "stored_numbers" not in runs[0]:
        return []
    stored = [r["stored_numbers"] for r in runs]
    out = [
        f"GA: stored numbers (centres + weights) {_median_range(stored, ',.0f')} vs "
        f"{runs[0]['pairs_multi']:,} state-action pairs; final success on the approximations "
        f"{_median_range([100 * r['final_success_approximation'] for r in runs], '.1f')} %, "
        f"on the tables {_median_range([100 * r['final_success_tables'] for r in runs], '.1f')} %"
    ]
    for level in runs[0]["levels"]:
        if "genomes" in level:
            out.append(
                f"GA level {level['level']} (seed {runs[0]['seed']}): genomes "
                f"{' '.join(level['genomes'])} ({level['stored_numbers']:,} numbers vs "
                f"{level['pairs']:,} pairs, {level['approximation_points']:,} points)"
            )
    return out


def markdown(result: Result, summary: Mapping[str, Any], figures: Sequence[str] = ()) -> str:
    """``report.md`` of an MGAP run: what ran, the level/region table, the totals, the
    comparison with the dissertation where ``summary`` carries one (``dissertation``, added by
    the reproduction layer) and the figures."""
    lines = [
        f"# {result.config.name or summary['problem']}: Q + {' + '.join(summary['components'])}",
        "",
        f"Problem `{summary['problem']}`; seeds {', '.join(map(str, result.seeds))}.",
        "",
        "| " + " | ".join(_HEADER) + " |",
        "|" + "---|" * len(_HEADER),
    ]
    lines.extend("| " + " | ".join(row) + " |" for row in table_rows(result))
    lines.append("")
    lines.extend(f"- {line}" for line in _totals(result))
    lines.append("")
    lines.extend(dissertation_lines(summary.get("dissertation"),
                                          result.problem.get("state_units", ())))
    if figures:
        lines.append("## Figures")
        lines.append("")
        lines.extend(f"![{name}]({name})" for name in figures)
        lines.append("")
    return "\n".join(lines)


def _box_text(box: Sequence[Sequence[float]]) -> str:
    return " x ".join(f"{lo:g}-{hi:g}" for lo, hi in box)


def dissertation_lines(comparison: Mapping[str, Any] | None,
                       units: Sequence[str] = ()) -> list[str]:
    """The report's "Against the dissertation" section, from the ``dissertation`` block of a
    summary (:func:`mgap_jax.reproduction.dissertation.annotate`): the regions, then each count
    (``{"dissertation": ..., "this_run": ...}``) in the block's order."""
    if not comparison:
        return []
    lines = ["## Against the dissertation", "", f"Source: {comparison['source']}.", ""]
    unit = f" ({' x '.join(units)})" if units else ""
    if "regions" in comparison:
        lines += [f"| level | dissertation's regions{unit} | this run's regions |",
                  "|---|---|---|"]
        for number, entry in sorted(comparison["regions"].items()):
            theirs = "; ".join(_box_text(b) for b in entry["dissertation"]) or "-"
            ours = "; ".join(_box_text(b) for b in entry["this_run"]) or "none"
            lines.append(f"| {number} | {theirs} | {ours} |")
        lines.append("")
    counted = [k for k, v in comparison.items() if k != "regions" and isinstance(v, Mapping)
               and "this_run" in v]
    if counted:
        lines += ["| figure | dissertation | this run (median) |", "|---|---|---|"]
        for key in counted:
            ours = comparison[key]["this_run"]
            lines.append(f"| {key.replace('_', ' ')} | {comparison[key]['dissertation']:g} | "
                         f"{'-' if ours is None else format(ours, 'g')} |")
        lines.append("")
    for level, spans in sorted(comparison.get("pseudo_goals", {}).items()):
        text = "; ".join(f"{name} {', '.join(f'{lo:g}-{hi:g}' for lo, hi in intervals)}"
                         for name, intervals in spans.items())
        lines.append(f"- level-{level} pseudo-goals lie at {text}")
    if comparison.get("pseudo_goals"):
        lines.append("")
    if "outcome" in comparison:
        lines += [f"The dissertation: {comparison['outcome']}.", ""]
    if "note" in comparison:
        lines += [comparison["note"], ""]
    return lines
