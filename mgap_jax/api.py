"""The library's entry points: what the ``mgap`` command does, from Python.

>>> import mgap_jax
>>> mgap_jax.configure()                      # before the first JAX computation (optional)
>>> config = mgap_jax.preset("thermal-2d")    # or mgap_jax.config.load("my.toml")
>>> result = mgap_jax.run(config)             # any problem: grid problems and the pendulum
>>> mgap_jax.save(result, "runs/thermal")     # summary, arrays, figures and report.md
>>> again = mgap_jax.load("runs/thermal")
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mgap_jax.config import Config
from mgap_jax.report import documents
from mgap_jax.reproduction.dissertation import annotate
from mgap_jax.runs import driver, presets, rundir
from mgap_jax.runs.progress import Progress
from mgap_jax.runs.records import DynamicResult, Result, SavedStudy, StudyResult, SweepResult
from mgap_jax.runs.study import run as run_study
from mgap_jax.runs.sweep import sweep

build_problem = driver.build_problem
preset = presets.load


def run(config: Config, *, problem: Any = None, progress: Progress | None = None,
        seeds=None) -> Result | DynamicResult | StudyResult:
    """Run ``config``: a study when it has a ``[study]`` table, else its problem (``problem``,
    or the one its ``[problem]`` table names) for ``config.run.seeds`` seeds as one batch."""
    if config.study.enabled:
        return run_study(config, progress=progress)
    return driver.run(config, problem=problem, progress=progress, seeds=seeds)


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
