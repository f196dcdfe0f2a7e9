"""Run directories (mgap_jax.runs.rundir): every kind saved with its ``kind`` and loaded back as
itself; what the caller attaches and annotates; directories written before ``kind`` was
recorded; what is not a run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import BowlProblem, bowl_config

from mgap_jax import config as config_module
from mgap_jax.report import documents
from mgap_jax.runs import driver, rundir
from mgap_jax.runs.records import Result


@pytest.fixture(scope="module")
def bowl_run():
    config = bowl_config(budget={"episodes": 200}, aag={"levels": 1}, run={"seeds": 2})
    return driver.run(config, problem=BowlProblem())


def test_a_run_is_saved_with_its_kind_and_loaded_back_equal(tmp_path, bowl_run):
    seen = {}

    def annotate(result, summary):
        seen["annotate"] = (result is bowl_run, summary["kind"])
        return {"note": "added by the caller"}

    def attach(directory, result, summary):
        seen["attach"] = sorted(p.name for p in directory.iterdir())
        (directory / "extra.txt").write_text(summary["note"])

    path = rundir.save(bowl_run, tmp_path / "run", annotate=annotate, attach=attach)
    summary = json.loads((path / "summary.json").read_text())
    assert summary["kind"] == "mgap" == rundir.kind_of(path)
    assert summary["note"] == "added by the caller"
    assert seen["annotate"] == (True, "mgap")
    # the caller's files come after the run's own, inside the directory being written
    assert seen["attach"] == ["arrays.npz", "config.toml", "summary.json"]
    assert (path / "extra.txt").read_text() == "added by the caller"
    loaded = rundir.load(path)
    assert isinstance(loaded, Result) and loaded.seeds == bowl_run.seeds
    for ours, theirs in zip(loaded.regions, bowl_run.regions, strict=True):
        np.testing.assert_array_equal(ours.q, theirs.q)
        np.testing.assert_array_equal(ours.visits, theirs.visits)
    np.testing.assert_array_equal(loaded.final_success, bowl_run.final_success)
    assert config_module.dumps(loaded.config) == config_module.dumps(bowl_run.config)


def test_a_failing_attach_leaves_nothing(tmp_path, bowl_run):
    def attach(directory, result, summary):
        raise RuntimeError("the figures failed")

    with pytest.raises(RuntimeError, match="figures failed"):
        rundir.save(bowl_run, tmp_path / "run", attach=attach)
    assert list(tmp_path.iterdir()) == []


def test_the_report_layer_attaches_figures_and_a_report(tmp_path, bowl_run):
    problem = BowlProblem()
    path = rundir.save(bowl_run, tmp_path / "run", attach=documents.attach(problem=problem))
    names = {p.name for p in path.iterdir()}
    assert {"report.md", "success.png", "value.png", "visits.png"} <= names
    assert "# " in (path / "report.md").read_text()
    again = documents.redraw(rundir.load(path), tmp_path / "again", problem=problem)
    assert set(again) <= names and "success.png" in again
    no_figures = rundir.save(bowl_run, tmp_path / "plain",
                             attach=documents.attach(problem=problem, figures=False))
    assert {p.name for p in no_figures.iterdir()} == {"arrays.npz", "config.toml", "report.md",
                                                        "summary.json"}


def test_a_directory_written_before_the_kind_was_recorded_is_recognised(tmp_path, bowl_run):
    path = rundir.save(bowl_run, tmp_path / "run")
    summary = json.loads((path / "summary.json").read_text())
    del summary["kind"]
    (path / "summary.json").write_text(json.dumps(summary))
    assert rundir.kind_of(path) == "mgap"
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "study.json").write_text("{}")
    assert rundir.kind_of(tmp_path / "study") == "study"
    (tmp_path / "quantized").mkdir()
    (tmp_path / "quantized" / "learned.npz").write_bytes(b"")
    assert rundir.kind_of(tmp_path / "quantized") == "quantized"


def test_what_is_not_a_run_is_refused_in_one_line(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"^run directory: .* holds no run"):
        rundir.kind_of(tmp_path)
    (tmp_path / "summary.json").write_text("not json")
    with pytest.raises(FileNotFoundError, match="holds no run"):
        rundir.load(tmp_path)
    (tmp_path / "sweep.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="is a sweep"):
        rundir.load(tmp_path)
    with pytest.raises(TypeError, match="result: expected one of the result kinds"):
        rundir.save(object(), tmp_path / "x")
