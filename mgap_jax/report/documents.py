"""The report files of a run directory, for every kind of result: the figures and ``report.md``
(:func:`write`, which :func:`mgap_jax.runs.rundir.save` calls through :func:`attach`), the
figures again from a saved directory (:func:`redraw`, ``mgap plot``) and the table printed at the
end of a command (:func:`text_table`).

The caller passes the problem a result was learned on where its figures need the physics (the
updraft field, a greedy episode); without one it is built from the result's configuration.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mgap_jax.atomic import write_file_atomically
from mgap_jax.report import markdown, plots, quantized_report, study_report, sweep_report
from mgap_jax.runs import driver, study, sweep
from mgap_jax.runs.records import DynamicResult, Result, SavedStudy, StudyResult, SweepResult
from mgap_jax.runs.rundir import Attach


def _study_arrays(result: StudyResult | SavedStudy):
    return result.arrays if isinstance(result, SavedStudy) else study.arrays(result)


def draw(result: Any, directory: str | Path, summary: Mapping[str, Any], *,
         problem: Any = None) -> list[str]:
    """Draw every figure of ``result`` into ``directory``; returns the file names."""
    directory = Path(directory)
    if isinstance(result, Result):
        return plots.draw_all(result, directory,
                              problem if problem is not None else driver.build_problem(
                                  result.config))
    if isinstance(result, DynamicResult):
        return quantized_report.draw_all(result, directory)
    if isinstance(result, StudyResult | SavedStudy):
        directory.mkdir(parents=True, exist_ok=True)
        return study_report.draw_all(summary, _study_arrays(result), directory)
    if isinstance(result, SweepResult):
        return sweep_report.draw_all(result, directory)
    raise TypeError(f"result: no figures for {type(result).__name__}")


def report_text(result: Any, summary: Mapping[str, Any], figures=()) -> str:
    """``report.md`` of ``result``."""
    if isinstance(result, Result):
        return markdown.markdown(result, summary, figures)
    if isinstance(result, DynamicResult):
        return quantized_report.markdown(summary, figures)
    if isinstance(result, StudyResult | SavedStudy):
        return study_report.markdown(summary, figures)
    if isinstance(result, SweepResult):
        return sweep_report.markdown(summary, figures)
    raise TypeError(f"result: no report for {type(result).__name__}")


def write(directory: str | Path, result: Any, summary: Mapping[str, Any], *,
          problem: Any = None, figures: bool = True) -> list[str]:
    """The figures (unless not ``figures``) and ``report.md`` of ``result`` in ``directory``;
    returns the figures' names."""
    names = draw(result, directory, summary, problem=problem) if figures else []
    write_file_atomically(Path(directory) / "report.md", report_text(result, summary, names))
    return names


def attach(*, problem: Any = None, figures: bool = True) -> Attach:
    """The ``attach`` argument of :func:`mgap_jax.runs.rundir.save` that writes the report."""

    def write_report(directory: Path, result: Any, summary: Mapping[str, Any]) -> None:
        write(directory, result, summary, problem=problem, figures=figures)

    return write_report


def redraw(result: Any, directory: str | Path, *, problem: Any = None) -> list[str]:
    """The figures of a loaded run (:func:`mgap_jax.runs.rundir.load`) drawn into
    ``directory``; returns their names."""
    summary = result.summary if isinstance(result, SavedStudy) else None
    if summary is None and not isinstance(result, Result | DynamicResult):
        raise TypeError(f"result: cannot redraw {type(result).__name__}")
    Path(directory).mkdir(parents=True, exist_ok=True)
    return draw(result, directory, summary or {}, problem=problem)


def text_table(result: Any, summary: Mapping[str, Any] | None = None) -> str:
    """The table a command prints when ``result`` is done."""
    if isinstance(result, Result):
        return markdown.text_table(result)
    if isinstance(result, StudyResult):
        return study_report.text_table(summary or study.summary(result))
    if isinstance(result, SweepResult):
        return sweep_report.text_table(summary or sweep.summary(result))
    raise TypeError(f"result: no table for {type(result).__name__}")


__all__ = ["attach", "draw", "redraw", "report_text", "text_table", "write"]
