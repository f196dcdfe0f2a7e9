"""Run directories: save a result, tell what a directory holds, load it back.

A run directory holds ``config.toml`` (the resolved configuration), the summary and the arrays of
its kind, and what its caller attaches (the report layer's figures and ``report.md``):

========== ===================== =============================================================
kind       summary               arrays
========== ===================== =============================================================
mgap       ``summary.json``      ``arrays.npz`` (tables, histories, fits)
quantized  ``summary.json``      ``learned.npz`` (the learned levels)
study      ``study.json``        ``arrays.npz`` (per problem variant)
sweep      ``summary.json``      ``runs.json``, ``runs.csv`` (one row per run), ``groups/``
========== ===================== =============================================================

The summary's ``kind`` field says which; directories written before it was recorded are
recognised by their files. A run, a quantized run and a study are written into a staging
directory renamed into place at the end (:func:`mgap_jax.atomic.write_atomically`), so an
interrupted save leaves nothing; a sweep's directory already holds its finished groups (it can be
resumed), and its final files are each written atomically into it.

This module knows no figures and no dissertation: :func:`save` takes ``annotate`` (extra summary
keys, e.g. the reproduction layer's comparison with the dissertation) and ``attach`` (files
written beside the summary, e.g. the report layer's figures and report) from its caller.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax import config as config_module
from mgap_jax.atomic import dumps_json, write_atomically, write_file_atomically
from mgap_jax.runs import driver, dynamic, results, study, sweep
from mgap_jax.runs.records import DynamicResult, Result, SavedStudy, StudyResult, SweepResult

KINDS = ("mgap", "quantized", "study", "sweep")

#: ``annotate(result, summary)``: extra keys for the summary (or None).
Annotate = Callable[[Any, Mapping[str, Any]], Mapping[str, Any] | None]
#: ``attach(directory, result, summary)``: writes further files into the directory being saved.
Attach = Callable[[Path, Any, Mapping[str, Any]], None]


def summary(result: Any) -> dict[str, Any]:
    """The summary of ``result``, its ``kind`` first among its keys' meaning (see the table)."""
    if isinstance(result, Result):
        data = results.summary(result)
    elif isinstance(result, DynamicResult):
        data = dynamic.summary(result)
    elif isinstance(result, StudyResult):
        data = study.summary(result)
    elif isinstance(result, SweepResult):
        data = sweep.summary(result)
    else:
        raise TypeError(f"result: expected one of the result kinds {KINDS}, got "
                        f"{type(result).__name__}")
    return {"kind": result.kind, **data} if data.get("kind") != result.kind else data


def save(result: Any, directory: str | Path, *, force: bool = False,
         annotate: Annotate | None = None, attach: Attach | None = None) -> Path:
    """Write ``result``'s run directory; returns its path.

    Args:
      result: a :mod:`mgap_jax.runs.records` result of any kind.
      directory: the target. An existing, non-empty directory is replaced only with ``force``
        (a sweep's own directory is written into: it holds the sweep's finished groups).
      annotate: called with the result and its summary before it is written; the keys it
        returns are added to the summary.
      attach: called with the staging directory, the result and the summary, after the summary
        and the arrays are written and before the directory is renamed into place.
    """
    data = summary(result)
    if annotate is not None:
        data.update(annotate(result, data) or {})
    if isinstance(result, SweepResult):
        directory = Path(directory)
        write_file_atomically(directory / "runs.json", dumps_json(result.rows))
        write_file_atomically(directory / "summary.json", dumps_json(data))
        write_file_atomically(directory / "runs.csv", sweep.csv_text(result))
        if attach is not None:
            attach(directory, result, data)
        return directory

    def fill(staging: Path) -> None:
        (staging / "config.toml").write_text(config_module.dumps(result.config))
        if isinstance(result, StudyResult):
            (staging / "study.json").write_text(dumps_json(data))
            np.savez_compressed(staging / "arrays.npz", **study.arrays(result))
        else:
            (staging / "summary.json").write_text(dumps_json(data))
            if isinstance(result, DynamicResult):
                result.learned.save(staging / "learned.npz")
            else:
                np.savez_compressed(staging / "arrays.npz", **results.arrays(result))
        if attach is not None:
            attach(staging, result, data)

    return write_atomically(Path(directory), fill, force=force)


def kind_of(directory: str | Path) -> str:
    """The kind of result ``directory`` holds (one of :data:`KINDS`).

    Raises:
      FileNotFoundError: one line: the directory holds no run of any kind.
    """
    directory = Path(directory)
    for name in ("summary.json", "study.json"):
        path = directory / name
        if path.is_file():
            try:
                kind = json.loads(path.read_text()).get("kind")
            except (ValueError, AttributeError):
                kind = None
            if kind in KINDS:
                return kind
    # written before the kind was recorded: the files tell
    if (directory / "learned.npz").is_file():
        return "quantized"
    if (directory / "study.json").is_file():
        return "study"
    if (directory / "sweep.json").is_file():
        return "sweep"
    if (directory / "summary.json").is_file() and (directory / "arrays.npz").is_file():
        return "mgap"
    raise FileNotFoundError(f"run directory: {directory} holds no run (no summary.json with "
                            "arrays.npz, learned.npz or study.json)")


def load(directory: str | Path, *, simulated: bool = True) -> Result | DynamicResult | SavedStudy:
    """Read a run directory back: a :class:`Result`, a :class:`DynamicResult` (``simulated``
    repeats its simulations, deterministic and quick) or a :class:`SavedStudy`.

    Raises:
      FileNotFoundError: one line: no run here, or a sweep (whose runs are its points' rows and
        are not a result to load).
    """
    directory = Path(directory)
    kind = kind_of(directory)
    if kind == "mgap":
        return results.read(directory)
    if kind == "quantized":
        problem = driver.build_problem(config_module.load(directory / "config.toml"))
        return dynamic.load(directory, problem, simulated=simulated)
    if kind == "study":
        data, saved = study.load(directory)
        return SavedStudy(config=config_module.load(directory / "config.toml"), summary=data,
                          arrays=saved)
    raise FileNotFoundError(f"run directory: {directory} is a sweep; its runs are rows of "
                            "runs.json and its figures are redrawn by rerunning mgap sweep")
