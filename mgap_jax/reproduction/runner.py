"""Running one case: its run (configured by :func:`mgap_jax.reproduction.budgets.case_config`)
and the measurements its summary lacks.

A preset case runs as one batch of seeds through the layer below (:mod:`mgap_jax.runs.driver`
for a learning run, :mod:`mgap_jax.runs.study` for a study, :mod:`mgap_jax.runs.dynamic` for the
pendulum) and is saved as ``mgap run`` saves a run directory (:func:`mgap_jax.runs.rundir.save`
with the dissertation's block and the report layer's figures); a Ch. IV case fits its data set with
:func:`mgap_jax.core.approximation.fit` once per seed. :func:`run_case` returns the case's record
(``case.json``): the summary as saved, and ``extra``, what the report needs that the summary
does not hold (success milestones per level, the level-1 goal regions, the airfoil's coefficient
ranges and ridge, the pendulum's theta extremes, the settings the reasons quote).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from mgap_jax.atomic import dumps_json
from mgap_jax.core import approximation
from mgap_jax.report import documents, plots_fit
from mgap_jax.reproduction import dissertation
from mgap_jax.reproduction.budgets import case_config
from mgap_jax.reproduction.cases import Case
from mgap_jax.runs import driver, dynamic, rundir, study
from mgap_jax.runtime import float64


def _fit_data(data: str, noise: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A Ch. IV data set (Eq. 4.10 or 4.14), with N(0, noise) added from ``seed``."""
    if data == "quadratic":
        x = np.linspace(0.0, 10.0, 101)[:, None]
        y = 2 * x[:, 0] ** 2 + x[:, 0] - 3
    else:
        a = np.linspace(-2.0, 2.0, 41)
        x = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
        y = (1 - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2
    if noise:
        y = y + np.random.default_rng(seed).normal(0.0, noise, y.shape)
    return x, y


def _run_fit(case: Case, seeds: Sequence[int], directory: Path, figures: bool) -> dict:
    """The GA on the case's data set once per seed (the seed draws the noise and the GA's
    random numbers), in float64 as ``mgap fit``; writes ``fit.json``, ``report.md`` and the
    median run's figure (Fig. 7-12)."""
    images = []
    with float64():
        fits = []
        for seed in seeds:
            x, y = _fit_data(case.data, case.noise, seed)
            # Eq. 4.8 and no parsimony, as the dissertation's Ch. IV illustrations
            fits.append((x, y, approximation.fit(x, y, seed=seed, fitness="mse",
                                                 parsimony=0.0)))
        order = np.argsort([result.fitness for _, _, result in fits], kind="stable")
        median = int(order[(len(fits) - 1) // 2])
        if figures:
            x, y, result = fits[median]
            plots_fit.draw_fit(result, x, y, directory / "fit.png",
                               title=f"{case.title} (seed {seeds[median]}, the median fitness)")
            images.append("fit.png")
    runs = [{"seed": seed, **result.as_dict(),
             "best_history": result.best_history.tolist()}
            for seed, (_, _, result) in zip(seeds, fits, strict=True)]
    summary = {"kind": "fit", "name": case.name, "data": case.data, "noise": case.noise,
               "seeds": list(seeds), "runs": runs}
    (directory / "fit.json").write_text(dumps_json(summary))
    lines = [f"# {case.name}", "", case.title, "", "| seed | bit string | basis | fitness (MSE) "
             "| generations |", "|---|---|---|---|---|"]
    lines += [f"| {r['seed']} | {r['genome']} | {r['description']} | {r['fitness']:.3g} | "
              f"{r['generations']} |" for r in runs]
    lines += [""] + [f"![{name}]({name})" for name in images]
    (directory / "report.md").write_text("\n".join(lines) + "\n")
    return summary


def _episodes_to(result, thresholds=(0.9, 0.95, 0.98, 0.99)) -> dict[str, dict[str, list]]:
    """Per level and threshold, per run: the first pause at which every region of the level had
    reached the success threshold (the latest region's episodes; ``None`` if one never did)."""
    out: dict[str, dict[str, list]] = {}
    for level in result.levels:
        per: dict[str, list] = {}
        for threshold in thresholds:
            values = []
            for b in range(result.n_runs):
                latest: float | None = 0.0
                for region in level.regions:
                    episodes = np.asarray(region.history_episodes)[:, b]
                    success = np.asarray(region.history_success)[:, b]
                    reached = np.flatnonzero((episodes >= 0) & (success >= threshold - 1e-9))
                    if reached.size == 0:
                        latest = None
                        break
                    latest = max(latest, float(episodes[reached[0]]))
                values.append(latest)
            per[str(round(threshold * 100))] = values
        out[str(level.level)] = per
    return out


def _goal_regions(result) -> int:
    """Connected groups (along the grid's axes) of the level-1 goal vertices."""
    region = result.levels[0].regions[0]
    _, count = ndimage.label(np.asarray(region.goal, bool).reshape(region.grid.shape))
    return int(count)


def _settings(config) -> dict[str, Any]:
    """The settings of a case's run that its reasons and comparability quote."""
    learning = config.learning
    return {"random_actions": float(getattr(config.pc, "random_actions", 0.0)),
            "max_gene": int(config.ga.max_gene), "ga_fitness": config.ga.fitness,
            "epsilon": f"epsilon {learning.epsilon_start:g} -> {learning.epsilon_end:g} over "
                       f"{learning.epsilon_episodes} episodes"}


def _physics(problem, result) -> dict[str, Any]:
    """The airfoil's coefficients over the level-1 vertices (min-max of cd and cm_le) and the
    camber of the cl = 0.3 ridge (per thickness column, where cl crosses 0.3 between two camber
    vertices, linearly; the median over the columns): ``{}`` for other problems."""
    if not hasattr(problem, "coefficients") or "camber" not in getattr(problem, "state_names",
                                                                        ()):
        return {}
    grid = result.levels[0].regions[0].grid
    points = np.asarray(grid.vertices())
    table = problem.coefficients(points)
    out: dict[str, Any] = {}
    for name, key in (("cd", "cd_range"), ("cm", "cm_range")):
        column = next((k for k in table if k.startswith(name)), None)
        if column is not None:
            values = np.asarray(table[column], float)
            out[key] = [float(values.min()), float(values.max())]
    names = list(problem.state_names)
    if "cl" in table and "thickness" in names and len(names) == 2:
        cl = np.asarray(table["cl"], float).reshape(grid.shape)
        camber = grid.axis_values(names.index("camber"))
        if names.index("camber") == 0:
            cl = cl.T
        crossings = []
        for row in cl:  # one thickness column, along camber
            above = np.flatnonzero((row[:-1] - 0.3) * (row[1:] - 0.3) <= 0)
            if above.size:
                i = int(above[0])
                w = (0.3 - row[i]) / (row[i + 1] - row[i]) if row[i + 1] != row[i] else 0.0
                crossings.append(float(camber[i] + w * (camber[i + 1] - camber[i])))
        out["ridge_camber"] = float(np.median(crossings)) if crossings else None
    return out


def _theta_extremes(result, after: float = 5.0) -> dict[str, list]:
    """Per run of a pendulum result, the lowest and highest theta (deg) from ``after`` s on in
    the longest simulation (``None`` for a run that fell)."""
    trajectory = result.simulations[max(result.simulations)]
    theta = np.asarray(trajectory.series["theta"])
    later = np.asarray(trajectory.time) >= after - 1e-9
    fell = np.asarray(trajectory.fell, bool)
    low = [None if f else float(v) for f, v in zip(fell, theta[:, later].min(axis=1),
                                                  strict=True)]
    high = [None if f else float(v) for f, v in zip(fell, theta[:, later].max(axis=1),
                                                   strict=True)]
    return {"theta_min_after_5s": low, "theta_max_after_5s": high}


def _save(outcome, directory: Path, *, problem: Any, figures: bool) -> dict[str, Any]:
    """Save ``outcome``'s run directory into ``directory`` as ``mgap run`` does (its summary with
    the dissertation's block, its arrays, the figures and ``report.md``); returns the summary as
    written there."""
    path = rundir.save(outcome, directory, force=True, annotate=dissertation.annotate,
                       attach=documents.attach(problem=problem, figures=figures))
    written = path / "study.json"
    return json.loads((written if written.is_file() else path / "summary.json").read_text())


def _run_preset(config, directory: Path, figures: bool, progress
                ) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """Run a preset's configuration by its kind and save its run directory into ``directory``;
    returns the record's kind, the summary and the extra measurements."""
    if config.study.enabled:
        outcome = study.run(config, progress=progress)
        return "study", _save(outcome, directory, problem=None, figures=figures), {}
    problem = driver.build_problem(config)
    if dynamic.is_quantized(problem):
        outcome = dynamic.run(config, problem, progress=progress)
        summary = _save(outcome, directory, problem=problem, figures=figures)
        return "dynamic", summary, _theta_extremes(outcome)
    outcome = driver.run(config, problem=problem, progress=progress)
    summary = _save(outcome, directory, problem=problem, figures=figures)
    return "run", summary, {"episodes_to": _episodes_to(outcome),
                            "goal_regions": _goal_regions(outcome),
                            **_physics(problem, outcome)}


def run_case(case: Case, seeds: int, quick: bool, directory: Path, *, figures: bool = True,
             progress=None) -> dict[str, Any]:
    """Run one case as one batch of ``seeds`` seeds into the empty ``directory``.

    Returns:
      The case's record: ``kind`` (``run``, ``study``, ``dynamic`` or ``fit``), ``summary`` (the
      module's summary, as in its directory), ``extra`` (measurements the summary lacks: the
      settings the reasons quote, success milestones per level, goal regions, the airfoil's
      coefficients, the pendulum's theta extremes) and ``wall_seconds``.
    """
    began = time.perf_counter()
    if case.kind == "fit":
        kind, summary, extra = "fit", _run_fit(case, list(range(seeds)), directory, figures), {}
    else:
        config = case_config(case, seeds, quick)
        kind, summary, measured = _run_preset(config, directory, figures, progress)
        extra = {"settings": _settings(config), **measured}
    return {"case": case.name, "kind": kind, "preset": case.preset, "seeds": seeds,
            "quick": quick, "summary": json.loads(dumps_json(summary)), "extra": extra,
            "wall_seconds": time.perf_counter() - began}
