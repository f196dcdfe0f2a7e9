"""The figures of a finished case, measured from its record (``case.json``).

:func:`measure` reads a record of any kind (``run``, ``study``, ``dynamic``, ``fit``; see
:func:`mgap_jax.reproduction.runner.run_case`) and returns per figure one value per seed, or one
value where the figure is the same for every seed (state counts, regions, the runs that fell).
The names are those a case's checks ask for (``Check.figure``); a figure its run lacks is absent,
and the report says "not measured".
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from mgap_jax.core import basis
from mgap_jax.reproduction.rules import numbers


def _run_figures(summary: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, list]:
    runs = summary.get("runs") or [summary]
    out: dict[str, list] = {}
    for key in ("episodes_used", "episodes_allowed", "episode_reduction", "final_success",
                "final_success_approximation", "final_success_tables", "final_success_fits",
                "greedy_agreement", "storage_reduction_percent"):
        if key in runs[0]:
            out[key] = [r[key] for r in runs]
    if "stored_numbers" in runs[0]:
        out["stored_total"] = [r["stored_numbers"] for r in runs]
    for key in ("states_multi", "states_single", "pairs_multi", "pairs_single"):
        if key in summary:
            out[key] = [summary[key]]
    if "storage_reduction_percent" in runs[0]:
        out["stored_reduction_all"] = [r["storage_reduction_percent"] / 100.0 for r in runs]
    levels = summary.get("levels", [])
    if levels:
        first = levels[0]["rois"]
        out["vertices"] = [first[0].get("vertices")]
        if all("pseudo_goals" in r for r in first):
            out["non_goal_states"] = [sum(r["vertices"] - r["pseudo_goals"] for r in first)]
            out["pseudo_goals_level1"] = [sum(r["pseudo_goals"] for r in first)]
            out["goal_fraction"] = [1.0 - out["non_goal_states"][0]
                                    / max(sum(r["vertices"] for r in first), 1)]
    n_levels = max(3, len(levels))
    for j in range(1, n_levels + 1):
        per_run = [r["levels"][j - 1] if j <= len(r["levels"]) else None for r in runs]
        out[f"episodes_level{j}"] = [lv["episodes"] if lv else 0 for lv in per_run]
        out[f"rois_level{j}"] = [len(per_run[0]["rois"]) if per_run[0] else 0]
        out[f"episodes_per_roi_level{j}"] = [
            float(np.median([r["episodes"] for r in lv["rois"]])) if lv else None
            for lv in per_run]
        out[f"success_level{j}"] = [min(r["success"] for r in lv["rois"]) if lv else None
                                    for lv in per_run]
        if per_run[0] and "genomes" in per_run[0]:
            out[f"genomes_level{j}"] = [lv["genomes"] for lv in per_run]
            out[f"stored_level{j}"] = [lv["stored_numbers"] for lv in per_run]
            out[f"fitness_level{j}"] = [float(np.median(lv["approximation_fitness"]))
                                        for lv in per_run]
        if j >= 2 and j <= len(levels):
            out[f"regions_level{j}"] = [[[[lo, hi] for lo, hi in zip(r["lower"], r["upper"],
                                                                       strict=True)]
                                         for r in levels[j - 1]["rois"]]]
        for threshold, values in extra.get("episodes_to", {}).get(str(j), {}).items():
            out[f"episodes_to_{threshold}_level{j}"] = list(values)
    if levels and "genomes" in levels[-1]:
        last = len(levels)
        out["genomes_final"] = out[f"genomes_level{last}"]
        out["stored_final"] = out[f"stored_level{last}"]
        out["fitness_final"] = out[f"fitness_level{last}"]
        out["centres_final"] = [float(np.median(c)) if c else 0.0  # 0: no RBF chosen
                                for c in (_centres(g, len(summary["problem_details"]
                                                              ["state_names"]))
                                          for g in out["genomes_final"])]
        if "pairs_multi" in summary:
            out["stored_reduction"] = [1.0 - s / summary["pairs_multi"]
                                       for s in out["stored_final"]]
    if "goal_regions" in extra:
        out["goal_regions"] = [extra["goal_regions"]]
    if extra.get("ridge_camber") is not None:
        out["ridge_camber"] = [extra["ridge_camber"]]
    for key, value in extra.get("settings", {}).items():
        out.setdefault(key, [value])
    return out


def _centres(genomes, ndim: int) -> list[int]:
    """The centre counts of the RBF genomes among ``genomes`` (bit strings)."""
    out = []
    for bits in genomes if isinstance(genomes, list | tuple) else [genomes]:
        index = basis.parse_genome(bits)
        if index // basis.N_SIZES >= 4:  # the four RBF families
            out.append(int(basis.n_basis(index, ndim)))
    return out


def _study_figures(summary: Mapping[str, Any]) -> dict[str, list]:
    out: dict[str, list] = {"budget_episodes": [summary["budget_episodes"]]}
    for variant in summary["problem_variants"]:
        out[f"non_goal_states[{variant['name']}]"] = [variant["non_goal_states"]]
        if variant.get("vertices"):
            out[f"goal_fraction[{variant['name']}]"] = [
                1.0 - variant["non_goal_states"] / variant["vertices"]]
    learnings = [v["name"] for v in summary["learning_variants"]]
    for row in summary["results"]:
        pair = f"{row['problem']}|{row['learning']}"
        out[f"final_success[{pair}]"] = list(row["final_success"])
        out[f"episodes_to_95[{pair}]"] = list(row["episodes_to_95"])
        out[f"episodes_to_90[{pair}]"] = list(row["episodes_to_90"])
        if row["learning"] == learnings[0]:
            out[f"final_success[{row['problem']}]"] = list(row["final_success"])
    worst = {}
    for learning in learnings:
        rows = [r for r in summary["results"] if r["learning"] == learning]
        per_seed = []
        for b in range(len(rows[0]["episodes_to_95"])):
            values = [r["episodes_to_95"][b] for r in rows]
            per_seed.append(None if any(v is None for v in values) else max(values))
        out[f"episodes_to_95_all[{learning}]"] = per_seed
        worst[learning] = float(np.median(numbers(per_seed, float("inf"))))
    if len(learnings) > 1:  # every schedule tied for the fewest episodes
        fewest = min(worst.values())
        out["best_schedule"] = [[name for name in learnings if worst[name] == fewest]]
    series = summary.get("series") or []
    if series:
        steps = [n for s in series for n in s["steps_to_goal"]]
        out["series_steps_max"] = [None if any(n is None for n in steps) else max(steps)]
    return out


def _dynamic_figures(summary: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, list]:
    runs = summary["runs"]
    out = {
        "max_abs_theta_after_5s": [r["max_abs_theta_deg_after_5s"] for r in runs],
        "max_abs_theta_dot_after_5s": [r["max_abs_theta_dot_deg_after_5s"] for r in runs],
        "runs_fell": [sum(bool(r["fell_300s"]) for r in runs)],
        "episodes_used": [summary["episodes_per_level"] * len(summary["levels"])] * len(runs),
    }
    for key in ("theta_min_after_5s", "theta_max_after_5s"):
        if key in extra:
            out[key] = list(extra[key])
    if "theta_min_after_5s" in out and "theta_max_after_5s" in out:
        out["theta_swing_after_5s"] = [
            None if low is None or high is None else high - low
            for low, high in zip(out["theta_min_after_5s"], out["theta_max_after_5s"],
                                 strict=True)]
    return out


def _fit_figures(summary: Mapping[str, Any]) -> dict[str, list]:
    runs = summary["runs"]
    return {"genome": [r["genome"] for r in runs], "fitness": [r["fitness"] for r in runs],
            "generations": [r["generations"] for r in runs],
            "parameters": [r["parameters"] for r in runs]}


def _study_with_settings(summary: Mapping[str, Any], extra: Mapping[str, Any]
                         ) -> dict[str, list]:
    out = _study_figures(summary)
    for key, value in extra.get("settings", {}).items():
        out.setdefault(key, [value])
    return out


# The figures of each kind of record: ``(summary, extra) -> figures``.
_BY_KIND: dict[str, Callable[[Mapping[str, Any], Mapping[str, Any]], dict[str, list]]] = {
    "run": _run_figures,
    "study": _study_with_settings,
    "dynamic": _dynamic_figures,
    "fit": lambda summary, extra: _fit_figures(summary),
}


def measure(record: Mapping[str, Any]) -> dict[str, list]:
    """The figures of a case's record: per figure one value per seed (or one value where the
    figure is the same for every seed: state counts, regions, the runs that fell); ``None``
    where a run never reached a milestone or its pendulum fell.

    Raises:
      ValueError: a record of an unknown kind.
    """
    kind = record["kind"]
    if kind not in _BY_KIND:
        raise ValueError(f"record: unknown kind {kind!r}")
    return _BY_KIND[kind](record["summary"], record.get("extra", {}))
