"""An MGAP run's summary and arrays, and reading its run directory back
(:mod:`mgap_jax.runs.rundir` saves and loads every kind of run).

A :class:`~mgap_jax.runs.records.Result` holds, for every level and region, the grid, the goal, and
per run of the batch the action values, the visits, the Monte-Carlo history and how learning
stopped. Regions are the same for every run of a batch: pseudo-goals are the vertices whose metric
satisfies the level's goal (SPEC 3), which the problem, not the learning, decides.

Its run directory holds ``config.toml`` (the resolved configuration), ``summary.json`` (the
machine-readable summary, see :func:`summary`), ``arrays.npz`` (tables and histories, see
:func:`arrays`), and what the caller attached (``report.md`` and the figures).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax import config as config_module
from mgap_jax.core import basis
from mgap_jax.core.ga_policy import LevelFit
from mgap_jax.core.grids import Grid, single_resolution_vertex_count, vertex_count
from mgap_jax.runs.records import LevelRecord, RegionRecord, Result


def counts(result: Result) -> dict[str, int]:
    """States and pairs: multi-resolution (Eq. 3.9-3.10 over the region tree), single (3.11-3.12).

    The multi-resolution count adds the vertices of every region and subtracts, for every region
    below level 1, the vertices it shares with its parent (``prod(L^{j+1} / h^j + 1)``).
    """
    ndim = len(result.problem["lower"])
    multi = 0
    for level in result.levels:
        for region in level.regions:
            multi += region.grid.size
            if region.parent is not None:
                parent = result.levels[level.level - 2].regions[region.parent]
                lengths = np.subtract(region.grid.upper, region.grid.lower)
                multi -= vertex_count(lengths, parent.grid.spacing)
    lengths = np.subtract(result.problem["upper"], result.problem["lower"])
    finest = result.extra.get("finest_spacing", result.problem["spacing"])
    single = single_resolution_vertex_count(lengths, finest)
    return {
        "states_multi": int(multi),
        "states_single": int(single),
        "pairs_multi": int(2 * ndim * multi),
        "pairs_single": int(2 * ndim * single),
    }


def _run_summary(result: Result, b: int, shared: dict[str, Any]) -> dict[str, Any]:
    levels = []
    used = 0
    allowed = 0
    stored = 0
    agreeing, judged, corrections = 0.0, 0, 0
    budget = result.config.budget.episodes
    for level in result.levels:
        rois = []
        for region in level.regions:
            used += int(region.episodes[b])
            allowed += budget
            rois.append(
                {
                    "lower": list(region.grid.lower),
                    "upper": list(region.grid.upper),
                    "vertices": region.grid.size,
                    "pseudo_goals": int(region.goal.sum()),
                    "parent": region.parent,
                    "episodes": int(region.episodes[b]),
                    "success": float(region.success[b]),
                    "policy_change": float(region.policy_change[b]),
                    "stopped_by": region.stopped_by[b],
                    "max_steps": region.max_steps,
                    **{k: v[b] if isinstance(v, list) else v for k, v in region.extra.items()},
                }
            )
        entry = {
            "level": level.level,
            "spacing": list(level.spacing),
            "goal_range": level.goal_range,
            "episodes": sum(r["episodes"] for r in rois),
            "rois": rois,
        }
        fit = level.approximation
        if fit is not None:
            ndim = len(level.spacing)
            entry["genomes"] = fit.bit_strings(b)
            entry["genome_descriptions"] = [
                basis.describe(int(g), ndim) for g in fit.genomes[b].reshape(-1)
            ]
            entry["approximation_fitness"] = [float(v) for v in fit.fitness[b].reshape(-1)]
            entry["approximation_fitness_kind"] = result.config.ga.fitness
            if fit.training_mse is not None:
                entry["training_mse"] = [float(v) for v in fit.training_mse[b].reshape(-1)]
            if len(fit.groups) > 1 or len(rois) == 1:  # each region has fits of its own
                for g, served in enumerate(fit.groups):
                    for r in served:
                        rois[r]["genomes"] = [basis.genome_bits(int(i))
                                              for i in fit.genomes[b, g]]
                        rois[r]["kept_table"] = bool(fit.kept_tables is not None
                                                     and fit.kept_tables[b, r])
            entry["stored_numbers"] = int(fit.stored_numbers[b])
            entry["pairs"] = int(2 * ndim * sum(r["vertices"] for r in rois))
            entry["storage_reduction_percent"] = 100.0 * (1.0 - entry["stored_numbers"]
                                                          / entry["pairs"])
            entry["approximation_points"] = int(fit.data_points)
            if fit.kept_tables is not None:
                entry["kept_tables"] = [int(r) for r in np.flatnonzero(fit.kept_tables[b])]
            if fit.corrections is not None:
                entry["corrections"] = int(fit.corrections[b])
                corrections += entry["corrections"]
            learnable = sum(r["vertices"] - r["pseudo_goals"] for r in rois)
            if fit.greedy_agreement is not None:
                entry["greedy_agreement"] = float(fit.greedy_agreement[b])
                agreeing += entry["greedy_agreement"] * learnable
                judged += learnable
            stored += int(fit.stored_numbers[b])
        levels.append(entry)
    return {
        "problem": result.problem["name"],
        "components": list(result.components),
        "seed": result.seeds[b],
        "episodes_used": used,
        "episodes_allowed": allowed,
        "episode_reduction": 1.0 - used / allowed if allowed else 0.0,
        "final_success": float(result.final_success[b]),
        **shared,
        **(_storage(stored, shared["pairs_multi"], agreeing, judged, corrections)
           if any(lv.approximation is not None for lv in result.levels) else {}),
        **{k: float(v[b]) for k, v in result.extra.get("per_run", {}).items()},
        "wall_seconds": result.wall_seconds,
        "levels": levels,
    }


def _storage(stored: int, pairs: int, agreeing: float, judged: int,
             corrections: int) -> dict[str, Any]:
    """The GA's storage against the tables' (Tables XXXI, XLIII), the corrections it holds and
    the fits' greedy agreement over every level's learnable vertices."""
    out = {"stored_numbers": stored, "pairs": pairs,
           "storage_reduction_percent": 100.0 * (1.0 - stored / pairs) if pairs else 0.0,
           "corrections": corrections}
    if judged:
        out["greedy_agreement"] = agreeing / judged
    return out


def summary(result: Result) -> dict[str, Any]:
    """The machine-readable summary (the ``summary.json`` contract).

    One run: ``problem``, ``components``, ``seed``, ``episodes_used``, ``episodes_allowed``,
    ``final_success``, ``states_multi``, ``states_single``, ``pairs_multi``, ``pairs_single``,
    ``wall_seconds`` and ``levels`` (``spacing``, ``goal_range``, ``rois`` with ``lower``,
    ``upper``, ``episodes``, ``success``, ``policy_change``, ``stopped_by``). A batch of seeds adds
    ``runs`` (one such object per seed) and ``median`` of the numeric figures; its top level
    repeats the first run's fields so that a reader of single runs reads batches too.
    """
    shared = counts(result)
    runs = [_run_summary(result, b, shared) for b in range(result.n_runs)]
    out = dict(runs[0])
    out["problem_details"] = result.problem
    out["name"] = result.config.name
    out["n_levels_configured"] = result.config.aag.levels if result.config.aag.enabled else 1
    out.update(result.extra.get("summary", {}))
    if result.n_runs > 1:
        out["seeds"] = list(result.seeds)
        out["runs"] = runs
        keys = ("episodes_used", "episodes_allowed", "episode_reduction", "final_success")
        keys += tuple(k for k in ("stored_numbers", "storage_reduction_percent",
                                  "greedy_agreement", "corrections",
                                  *result.extra.get("per_run", {}))
                      if k in runs[0])
        out["median"] = {k: float(np.median([r[k] for r in runs])) for k in keys}
        out["range"] = {k: [float(min(r[k] for r in runs)), float(max(r[k] for r in runs))]
                        for k in keys}
    return out


def arrays(result: Result) -> dict[str, np.ndarray]:
    out = {"final_success": result.final_success, "seeds": np.asarray(result.seeds)}
    for region in result.regions:
        tag = f"level{region.level}_roi{region.index}"
        out[f"{tag}_q"] = region.q
        out[f"{tag}_visits"] = region.visits
        out[f"{tag}_goal"] = region.goal
        out[f"{tag}_episodes"] = region.episodes
        out[f"{tag}_success"] = region.success
        out[f"{tag}_policy_change"] = region.policy_change
        out[f"{tag}_history_episodes"] = region.history_episodes
        out[f"{tag}_history_success"] = region.history_success
        out[f"{tag}_history_policy_change"] = region.history_policy_change
        if region.q_approx is not None:
            out[f"{tag}_q_approx"] = region.q_approx
        if region.q_fits is not None:
            out[f"{tag}_q_fits"] = region.q_fits
        if region.q_snapshots is not None:
            out[f"{tag}_q_snapshots"] = region.q_snapshots
            out[f"{tag}_snapshot_episodes"] = np.asarray(region.snapshot_episodes)
    for level in result.levels:
        fit = level.approximation
        if fit is None:
            continue
        tag = f"level{level.level}"
        out[f"{tag}_genomes"] = fit.genomes
        out[f"{tag}_approximation_fitness"] = fit.fitness
        out[f"{tag}_stored_numbers"] = fit.stored_numbers
        out[f"{tag}_groups"] = _group_matrix(fit.groups, len(level.regions))
        for name in ("kept_tables", "greedy_agreement", "training_mse", "fit_numbers",
                     "corrections"):
            if getattr(fit, name) is not None:
                out[f"{tag}_{name}"] = getattr(fit, name)
        for b, run_fits in enumerate(fit.fits):
            for g, group_fits in enumerate(run_fits):
                for a, one in enumerate(group_fits):
                    name = f"{tag}_run{b}_group{g}_action{a}"
                    out[f"{name}_lo"] = np.asarray(one.lo)
                    out[f"{name}_hi"] = np.asarray(one.hi)
                    out[f"{name}_coef"] = np.asarray(one.coef)
    return out


def _group_matrix(groups: list[list[int]], n_regions: int) -> np.ndarray:
    """(G, R) bool: which regions each fit group serves."""
    out = np.zeros((len(groups), n_regions), bool)
    for g, regions in enumerate(groups):
        out[g, regions] = True
    return out


def _load_fits(arrays, level_data: dict, regions: list[RegionRecord]):
    tag = f"level{level_data['level']}"
    if f"{tag}_genomes" not in arrays:
        return None

    genomes = arrays[f"{tag}_genomes"]
    fitness = arrays[f"{tag}_approximation_fitness"]
    if genomes.ndim == 2:  # written before fits had groups: one group, the whole level
        genomes, fitness = genomes[:, None], fitness[:, None]

        def name(b, g, a):
            return f"{tag}_run{b}_action{a}"
    else:
        def name(b, g, a):
            return f"{tag}_run{b}_group{g}_action{a}"
    fits = [
        [
            [
                basis.Fit(
                    lo=arrays[f"{name(b, g, a)}_lo"],
                    hi=arrays[f"{name(b, g, a)}_hi"],
                    coef=arrays[f"{name(b, g, a)}_coef"],
                    mse=fitness[b, g, a],
                    index=int(genomes[b, g, a]),
                )
                for a in range(genomes.shape[2])
            ]
            for g in range(genomes.shape[1])
        ]
        for b in range(genomes.shape[0])
    ]
    groups = arrays.get(f"{tag}_groups")
    groups = ([list(range(len(regions)))] if groups is None
              else [[int(r) for r in np.flatnonzero(row)] for row in groups])
    return LevelFit(
        genomes=genomes,
        fitness=fitness,
        stored_numbers=arrays[f"{tag}_stored_numbers"],
        data_points=int(level_data.get("approximation_points", 0)),
        q_regions=[r.q_approx for r in regions],
        fits=fits,
        groups=groups,
        q_fits=[r.q_fits for r in regions] if all(r.q_fits is not None for r in regions)
        else None,
        **{name: arrays[f"{tag}_{name}"]
           for name in ("kept_tables", "greedy_agreement", "training_mse", "fit_numbers",
                     "corrections")
           if f"{tag}_{name}" in arrays},
    )


def read(directory: str | Path) -> Result:
    """Read an MGAP run directory back into a :class:`Result` (for plotting without
    rerunning): :func:`mgap_jax.runs.rundir.load` for any kind."""
    directory = Path(directory)
    if not (directory / "summary.json").is_file():
        raise FileNotFoundError(f"run directory: {directory} has no summary.json")
    cfg = config_module.load(directory / "config.toml")
    data = json.loads((directory / "summary.json").read_text())
    arrays = np.load(directory / "arrays.npz")
    runs = data.get("runs", [data])
    levels = []
    for level_data in data["levels"]:
        regions = []
        for index, roi in enumerate(level_data["rois"]):
            tag = f"level{level_data['level']}_roi{index}"
            grid = Grid.make(roi["lower"], roi["upper"], level_data["spacing"])
            regions.append(
                RegionRecord(
                    level=level_data["level"],
                    index=index,
                    parent=roi.get("parent"),
                    grid=grid,
                    goal=arrays[f"{tag}_goal"],
                    q=arrays[f"{tag}_q"],
                    visits=arrays[f"{tag}_visits"],
                    episodes=arrays[f"{tag}_episodes"],
                    success=arrays[f"{tag}_success"],
                    policy_change=arrays[f"{tag}_policy_change"],
                    stopped_by=[
                        r["levels"][level_data["level"] - 1]["rois"][index]["stopped_by"]
                        for r in runs
                    ],
                    history_episodes=arrays[f"{tag}_history_episodes"],
                    history_success=arrays[f"{tag}_history_success"],
                    history_policy_change=arrays[f"{tag}_history_policy_change"],
                    max_steps=int(roi.get("max_steps", 0)),
                    q_approx=arrays[f"{tag}_q_approx"] if f"{tag}_q_approx" in arrays else None,
                    q_fits=arrays[f"{tag}_q_fits"] if f"{tag}_q_fits" in arrays else None,
                    q_snapshots=arrays.get(f"{tag}_q_snapshots"),
                    snapshot_episodes=tuple(int(c) for c in arrays.get(
                        f"{tag}_snapshot_episodes", ())),
                )
            )
        levels.append(
            LevelRecord(
                level=level_data["level"],
                spacing=tuple(level_data["spacing"]),
                goal_range=level_data["goal_range"],
                regions=regions,
                approximation=_load_fits(arrays, level_data, regions),
            )
        )
    problem = data["problem_details"]
    return Result(
        config=cfg,
        problem=problem,
        seeds=[int(s) for s in arrays["seeds"]],
        levels=levels,
        final_success=arrays["final_success"],
        wall_seconds=float(data["wall_seconds"]),
        components=list(data["components"]),
        extra={
            "finest_spacing": data.get("finest_spacing", problem["spacing"]),
            "per_run": {
                k: np.asarray([r[k] for r in runs], np.float64)
                for k in ("final_success_approximation", "final_success_tables",
                          "final_success_fits")
                if k in runs[0]
            },
        },
    )
