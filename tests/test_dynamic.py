"""Pendulum runs from a configuration: the run directory, the summary, ``mgap simulate``."""

from __future__ import annotations

import json

import numpy as np
import pytest

import mgap_jax
from mgap_jax import cli
from mgap_jax.config import ConfigError
from mgap_jax.core import quantized
from mgap_jax.envs import pendulum
from mgap_jax.runs import driver, dynamic, presets, rundir


def _small(name="pendulum-aag", episodes=60, seeds=2):
    return presets.load(name).replace(budget={"episodes": episodes},
                                      learning={"epsilon_episodes": episodes},
                                      run={"seeds": seeds})


def test_presets_build_the_cases_of_chapter_vii():
    aag = driver.build_problem(presets.load("pendulum-aag"))
    assert dynamic.is_quantized(aag)
    assert [tuple(level.actions) for level in aag.levels] == [(-15.0, 15.0), (-5.0, 5.0),
                                                              (-1.0, 1.0)]
    q = driver.build_problem(presets.load("pendulum-q"))
    assert len(q.levels) == 1
    # Case 1's goal is |theta| <= 2 deg (Table VII); Case 2's level-1 goal is band 1 of Table XII
    points = np.array([[1.9, 30.0], [2.1, 0.0]])
    assert q.levels[0].goal.contains(points).tolist() == [True, False]
    band = aag.levels[0].goal.contains(np.array([[0.5, -23.3 * 0.5 + 19.9],
                                                 [0.5, -23.3 * 0.5 + 20.1]]))
    assert band.tolist() == [True, False]


@pytest.mark.slow  # about 14 s on 2 cores
def test_a_run_equals_the_library_learner_and_reports_the_300_s_simulation(tmp_path):
    config = _small()
    problem = driver.build_problem(config)
    result = dynamic.run(config, problem)
    # the same learning through the library, seed for seed
    alone = quantized.learn(problem, [0, 1], dynamic.settings(config))
    for mine, theirs in zip(result.learned.levels, alone.levels, strict=True):
        np.testing.assert_array_equal(mine.q, theirs.q)
    data = dynamic.summary(result)
    assert data["problem"] == "pendulum" and data["seeds"] == [0, 1]
    assert [lv["level"] for lv in data["levels"]] == [1, 2, 3]
    # the summary's metrics are those of an independent 300 s simulation of the same tables
    trajectory = quantized.simulate(problem, alone, pendulum.table_ix_state(), 300.0)
    theta = np.abs(trajectory.series["theta"])
    after = trajectory.time >= 5.0 - 1e-9
    for b, run in enumerate(data["runs"]):
        assert run["fell_300s"] == bool(trajectory.fell[b])
        if not run["fell_300s"]:
            assert run["max_abs_theta_deg_after_5s"] == pytest.approx(
                float(theta[b, after].max()), rel=1e-6)
    values = [np.inf if r["max_abs_theta_deg_after_5s"] is None
              else r["max_abs_theta_deg_after_5s"] for r in data["runs"]]
    expected = float(np.median(values))
    assert (data["max_abs_theta_deg_after_5s"] is None) == (not np.isfinite(expected))
    path = mgap_jax.save(result, tmp_path / "run")
    names = {p.name for p in path.iterdir()}
    assert {"config.toml", "summary.json", "learned.npz", "report.md", "value_policy.png",
            "simulation_10s_history.png", "simulation_10s_phase.png",
            "simulation_300s_history.png", "simulation_300s_phase.png"} <= names
    saved = json.loads((path / "summary.json").read_text())
    assert "max_abs_theta_deg_after_5s" in saved and "max_abs_theta_dot_deg_after_5s" in saved
    again = mgap_jax.load(path)
    assert rundir.kind_of(path) == "quantized" == saved["kind"]
    for mine, loaded in zip(result.learned.levels, again.learned.levels, strict=True):
        np.testing.assert_array_equal(mine.q, loaded.q)


@pytest.mark.slow  # about 9 s on 2 cores
def test_the_command_runs_simulates_and_replots(tmp_path, capsys):
    out = tmp_path / "q"
    config = tmp_path / "q.toml"
    text = presets._folder().joinpath("pendulum-q.toml").read_text()
    config.write_text(text.replace("episodes = 5000", "episodes = 80")
                      .replace("epsilon_episodes = 4000", "epsilon_episodes = 80")
                      .replace("seeds = 8", "seeds = 2"))
    assert cli.main(["run", str(config), "--out", str(out)]) == 0
    assert "median of 2 runs over 300 s" in capsys.readouterr().out
    assert cli.main(["simulate", str(out), "--seconds", "20", "--json", "--out",
                     str(tmp_path / "sim")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["seconds"] == 20 and len(printed["fell"]) == 2
    assert (tmp_path / "sim" / "simulation_20s_history.png").is_file()
    assert (tmp_path / "sim" / "simulation_20s_phase.png").is_file()
    (out / "value_policy.png").unlink()
    assert cli.main(["plot", str(out), "--quiet"]) == 0
    assert (out / "value_policy.png").is_file()


def _error(capsys, argv):
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    return err[0]


def test_bad_pendulum_input_names_the_field(tmp_path, capsys):
    text = presets._folder().joinpath("pendulum-aag.toml").read_text()
    cases = {
        "dt = 0.05": ("dt = 0.0", "problem.dt"),
        "quantization = [[1.0, 1.0], [0.2, 0.2], [0.04, 0.04]]":
            ("quantization = [[1.0, 1.0], [0.0, 0.2], [0.04, 0.04]]", "problem.quantization[1]"),
        "actions = [[-15.0, 15.0], [-5.0, 5.0], [-1.0, 1.0]]":
            ("actions = [[-15.0, 15.0], [], [-1.0, 1.0]]", "problem.actions[1]"),
        "bands = [[23.3, 20.0], [20.0, 8.6], [20.7, 2.9]]":
            ("bands = [[23.3, 20.0], [20.0, 30.0], [20.7, 2.9]]", "problem.bands"),
        "[pc]\nenabled = false": ("[pc]\nenabled = true", "pc.enabled"),
    }
    for i, (old, (new, expected)) in enumerate(cases.items()):
        path = tmp_path / f"bad{i}.toml"
        path.write_text(text.replace(old, new))
        message = _error(capsys, ["run", str(path), "--out", str(tmp_path / f"out{i}")])
        assert expected in message, message
        assert not (tmp_path / f"out{i}").exists()
    assert "--seconds" in _error(capsys, ["simulate", str(tmp_path), "--seconds", "0"])
    assert "not a run of a quantized problem" in _error(capsys, ["simulate", str(tmp_path)])


def test_settings_refuse_the_ga():
    with pytest.raises(ConfigError, match="ga.enabled"):
        dynamic.settings(_small().replace(ga={"enabled": True}))
