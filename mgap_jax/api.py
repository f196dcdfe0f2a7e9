"""The library's entry points: what the ``mgap`` command does, from Python.

>>> import mgap_jax
>>> mgap_jax.configure()                      # before the first JAX computation (optional)
>>> config = mgap_jax.preset("thermal-2d")    # or mgap_jax.config.load("my.toml")
>>> result = mgap_jax.run(config)             # any problem: grid problems and the pendulum
>>> mgap_jax.save(result, "runs/thermal")     # summary, arrays, figures and report.md
>>> again = mgap_jax.load("runs/thermal")
>>> design = mgap_jax.run(config_without_problem_name, problem=Design())  # your own problem
>>> swept = mgap_jax.sweep(config, {"alpha": [0.01, 0.1], "gf": [0.2, 0.5]}, 4)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mgap_jax.config import Config
from mgap_jax.report import documents
from mgap_jax.reproduction.dissertation import annotate
from mgap_jax.runs import driver, presets, rundir
from mgap_jax.runs.progress import Progress
from mgap_jax.runs.records import DynamicResult, Result, SavedStudy, StudyResult, SweepResult
from mgap_jax.runs.study import run as run_study
from mgap_jax.runs.sweep import sweep as run_sweep

build_problem = driver.build_problem
preset = presets.load


def run(config: Config, *, problem: Any = None, progress: Progress | None = None,
        seeds=None) -> Result | DynamicResult | StudyResult:
    """Run ``config``: a study when it has a ``[study]`` table, else its problem for
    ``config.run.seeds`` seeds as one batch.

    Parameters
    ----------
    config : Config
        The configuration (:func:`preset`, :func:`mgap_jax.config.load` or
        :func:`mgap_jax.config.from_dict`).
    problem : GridProblem or QuantizedProblem, optional
        The problem to learn, e.g. a :class:`mgap_jax.core.problem.GridProblem` of your own;
        ``config`` then needs no ``[problem] name`` (it is taken from ``problem.name``), and
        the problem needs no entry in :data:`mgap_jax.envs.PROBLEMS`. By default the one the
        ``[problem]`` table names.
    progress : Progress, optional
        Receives the level starts and the blocks' episodes.
    seeds : sequence of int, optional
        The runs' seeds (``run.seed`` onwards, ``run.seeds`` of them, by default).

    Returns
    -------
    Result, DynamicResult or StudyResult
    """
    if config.study.enabled:
        if problem is not None:
            raise ValueError("problem: a study builds its problem variants from its [problem] "
                             "table; pass no problem")
        return run_study(config, progress=progress)
    return driver.run(config, problem=problem, progress=progress, seeds=seeds)


def sweep(config: Config, grid: Mapping[str, Sequence[Any]], seeds: int | None = None, *,
          problem: Any = None, out: str | Path | None = None, **options) -> SweepResult:
    """Run every point of ``grid`` for ``seeds`` seeds, as ``mgap sweep`` does
    (:func:`mgap_jax.runs.sweep.sweep`).

    Parameters
    ----------
    config : Config
        The base configuration (without ``[problem] name`` when ``problem`` is given).
    grid : mapping of str to list
        Key to values: ``section.key`` or a short name of one section only, as ``--grid``
        takes them (``{"alpha": [0.01, 0.1], "gf": [0.2, 0.5]}``).
    seeds : int, optional
        Seeds per grid point (``run.seeds`` by default).
    problem : GridProblem, optional
        The problem of every point (one of your own); its ``[problem]`` keys cannot vary.
    out : str or Path, optional
        The sweep directory (finished groups kept there; a rerun continues).
    **options
        ``max_runs``, ``force``, ``progress``, ``on_group``, ``on_start`` of
        :func:`mgap_jax.runs.sweep.sweep`.

    Returns
    -------
    SweepResult
    """
    return run_sweep(config, grid, seeds, out=out, problem=problem, **options)


def save(result: Result | DynamicResult | StudyResult | SweepResult, directory: str | Path, *,
         problem: Any = None, figures: bool = True, force: bool = False) -> Path:
    """Write ``result``'s run directory as the command does: its summary (with the
    dissertation's values beside a preset's), arrays, figures (unless not ``figures``) and
    ``report.md``, atomically. ``problem``: the problem it was learned on (built from its
    configuration if not given) for the figures that need the physics."""
    return rundir.save(result, directory, force=force, annotate=annotate,
                       attach=documents.attach(problem=problem, figures=figures))


def load(directory: str | Path) -> Result | DynamicResult | SavedStudy:
    """A run directory read back (:func:`mgap_jax.runs.rundir.load`)."""
    return rundir.load(directory)


__all__ = ["build_problem", "load", "preset", "run", "save", "sweep"]
