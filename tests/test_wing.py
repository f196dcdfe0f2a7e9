"""The morphing-wing learning problem (Ch. IX): states, limits, goal, table cache, command."""

from __future__ import annotations

import json

import numpy as np
import pytest

import mgap_jax
from mgap_jax import cli
from mgap_jax.config import ConfigError
from mgap_jax.core import grids
from mgap_jax.envs import panel3d, wing
from mgap_jax.runs import driver, presets, results

COARSE = {"n_chord": 6, "n_span": 3}  # a cheap mesh for learning-problem tests


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _problem(**keys):
    raw = {"name": "wing", **COARSE, "states": ["span", "sweep"], "spacing": [3.5, 12.5]}
    raw.update(keys)
    return wing.build(raw)


def test_the_presets_count_960_level1_states_and_134589_finest():
    config = presets.load("wing-aag-pc")
    problem = config.problem
    assert problem["states"] == ["span", "root_chord", "tip_chord", "sweep"]
    lower = tuple(wing.LIMITS[s][0] for s in wing.STATES)
    upper = tuple(wing.LIMITS[s][1] for s in wing.STATES)
    assert (lower, upper) == ((5.0, 2.0, 0.5, 0.0), (12.0, 4.0, 2.0, 25.0))  # Table XXXIII
    level1 = grids.Grid.make(lower, upper, problem["spacing"])
    assert level1.size == 8 * 5 * 4 * 6 == 960
    finest = grids.Grid.make(level1.lower, level1.upper,
                             [h * config.aag.gf ** 2 for h in problem["spacing"]])
    assert tuple(int(n) for n in finest.shape) == (29, 17, 13, 21)
    assert finest.size == 134_589  # Table XXXV says 69,615 (a 0.5 m finest span step)
    assert presets.load("wing-ga-pc").ga.max_gene == 6
    mgap = presets.load("wing-mgap")
    assert mgap.ga.enabled and mgap.aag.enabled and mgap.pc.enabled and mgap.aag.levels == 3


@pytest.mark.slow  # about 20 s on 2 cores
def test_the_goal_max_is_the_best_ratio_of_the_level1_table():
    problem = _problem()
    vertices = grids.Grid.make(problem.lower, problem.upper, problem.spacing).vertices()
    assert vertices.shape == (9, 2)
    table = problem.coefficients(vertices)
    direct = panel3d.coefficients(vertices[:, 0], 3.0, 1.0, vertices[:, 1], **COARSE)
    np.testing.assert_allclose(table["CL_CD"], np.asarray(direct.CL_CD), rtol=1e-6)
    assert problem.goal.value == pytest.approx(float(np.max(table["CL_CD"])))
    assert problem.goal.range == 6.0 and problem.metric_name == "CL_CD"
    # CL / CDi = pi A e / CL: the longest wing (the largest aspect ratio) has the best ratio,
    # and at a fixed alpha sweep lowers CL and so raises it further
    assert tuple(vertices[np.argmax(table["CL_CD"])]) == (12.0, 25.0)
    mask = problem.goal_mask(problem.features(vertices), 6.0)
    np.testing.assert_array_equal(mask, table["CL_CD"] >= problem.goal.value - 6.0)
    text = problem.describe()["goal_conditions"][0]
    assert text.startswith("CL_CD = max (") and text.endswith(") +- 6")


@pytest.mark.slow  # about 5 s here (2 cores)
def test_a_table_is_computed_once_and_cached(monkeypatch):
    problem = _problem(goal=["CL >= 0.2"])
    points = grids.Grid.make(problem.lower, problem.upper, problem.spacing).vertices()[::-1]
    first = problem.coefficients(points)

    def refuse(*args, **kwargs):
        raise AssertionError("the cached table was recomputed")

    monkeypatch.setattr(panel3d, "coefficients", refuse)
    again = _problem(goal=["CL >= 0.2"]).coefficients(points)
    for key in wing.COEFFICIENTS:
        np.testing.assert_array_equal(first[key], again[key])
    with pytest.raises(AssertionError, match="recomputed"):
        _problem(goal=["CL >= 0.2"], alpha=4.0).coefficients(points)  # another key


@pytest.mark.parametrize(
    ("keys", "match"),
    [
        ({"tip_chord": 2.5}, r"problem.tip_chord: expected a fixed tip_chord in 0.5..2 m"),
        ({"upper": [13.0, 25.0]}, r"span must lie in 5..12 m \(Table XXXIII\)"),
        ({"states": ["span", "span"]}, "problem.states"),
        ({"spacing": [1.0]}, "problem.spacing: expected 2 values"),
        ({"spacing": [3.0, 12.5]}, "problem.spacing"),
        ({"n_chord": 2}, "problem.n_chord"),
        ({"root": [12.0, 2.0]}, "problem.root"),
        ({"goal": ["lift >= 1"]}, "unknown coefficient 'lift'"),
        ({"goal": ["CL_CD = max"]}, "an extreme takes"),
    ],
)
def test_bad_problem_keys_are_refused_by_name(keys, match):
    with pytest.raises(ConfigError, match=match):
        _problem(**keys)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--tip-chord", "2.5"], "--tip-chord: expected 0.5 to 2 m"),
        (["--span", "0", "--any-shape"], "--span:"),
        (["--root-chord", "-1", "--any-shape"], "--root-chord:"),
        (["--sweep", "90", "--any-shape"], "--sweep:"),
        (["--n-chord", "2"], "--n-chord:"),
        (["--n-span", "1"], "--n-span:"),
        (["--root", "24x2"], "--root: expected a NACA 4-digit"),
    ],
)
def test_the_wing_command_refuses_bad_input(capsys, argv, match):
    assert cli.main(["wing", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err


@pytest.mark.slow  # about 28 s on 2 cores
def test_the_wing_command_prints_one_configuration(capsys, tmp_path, x64):
    figure = tmp_path / "w.png"
    argv = ["wing", "--span", "10", "--root-chord", "3", "--tip-chord", "1", "--sweep", "10",
            "--n-chord", "8", "--n-span", "4", "--plot", "--plot-out", str(figure)]
    assert cli.main([*argv, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"CL", "CDi", "CD_pressure", "CL_CD", "Cm"} and figure.is_file()
    direct = panel3d.coefficients(np.float64(10.0), np.float64(3.0), np.float64(1.0),
                                  np.float64(10.0), n_chord=8, n_span=4, with_cp=True)
    assert data["CL"] == pytest.approx(float(direct.CL), rel=1e-9)
    assert data["CL_CD"] == pytest.approx(data["CL"] / data["CDi"], rel=1e-9)
    assert data["aspect_ratio"] == pytest.approx(100.0 / 20.0)
    assert cli.main(argv) == 0
    assert "CL/CD" in capsys.readouterr().out


@pytest.mark.slow  # about 20 s: level tables and learning compiled
def test_a_small_wing_run_learns_the_goal(tmp_path):
    config = presets.load("wing-aag-pc").replace(
        problem={**COARSE, "states": ["span", "sweep"], "spacing": [1.0, 5.0]},
        aag={"levels": 2}, budget={"episodes": 600}, pc={"rollouts": 200},
    )
    result = driver.run(config)
    summary = results.summary(result)
    assert summary["problem"] == "wing" and len(summary["levels"]) == 2
    assert summary["final_success"] >= 0.9
    problem = driver.build_problem(config)
    for region in result.levels[-1].regions:
        points = region.grid.vertices()
        goal = problem.goal_mask(problem.features(points), problem.goal_range(2, 0.5))
        np.testing.assert_array_equal(region.goal, goal)
    path = mgap_jax.save(result, tmp_path / "run", problem=problem)
    assert (path / "wing_episode.png").is_file()
