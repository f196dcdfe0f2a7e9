"""The morphing-airfoil learning problem (Ch. VIII): goals, limits, the coefficient cache."""

from __future__ import annotations

import numpy as np
import pytest

from mgap_jax.config import ConfigError
from mgap_jax.core.grids import Grid
from mgap_jax.envs import airfoil
from mgap_jax.runs import driver, presets


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _problem(**keys):
    raw = {"name": "airfoil", "states": ["thickness", "camber"], "spacing": [0.5, 0.5]}
    raw.update(keys)
    return airfoil.build(raw)


def test_conditions_parse_as_table_xvi_writes_them():
    assert airfoil.parse_condition("cl >= 0.4") == airfoil.Condition("cl", "at_least", 0.4)
    assert airfoil.parse_condition("cd<=0.003") == airfoil.Condition("cd", "at_most", 0.003)
    assert airfoil.parse_condition("cl = 0.3 +- 0.025") == airfoil.Condition(
        "cl", "band", 0.3, 0.025)
    for bad, match in [("lift >= 1", "unknown coefficient"), ("cl = 0.3", "positive range"),
                       ("cl >= 0.4 +- 1", "no range"), ("cl ~ 3", "expected a condition")]:
        with pytest.raises(ConfigError, match=match):
            airfoil.parse_condition(bad)


def test_goal_is_the_conjunction_and_bands_shrink_with_the_level():
    problem = _problem(goal=["cl = 0.3 +- 0.1", "cd <= 0.01", "cm_le <= 0.0"])
    features = {
        "metric": np.array([0.3, 0.35, 0.3, 0.3, 0.38]),
        "cl": np.array([0.3, 0.35, 0.3, 0.3, 0.38]),
        "cd": np.array([0.0, 0.0, 0.02, 0.0, 0.0]),
        "cm_le": np.array([-0.1, -0.1, -0.1, 0.1, -0.1]),
    }
    np.testing.assert_array_equal(problem.goal_mask(features, 0.1),
                                  [True, True, False, False, True])
    # at the next level (gf = 0.2) the band is 0.3 +- 0.02
    np.testing.assert_array_equal(problem.goal_mask(features, problem.goal_range(2, 0.2)),
                                  [True, False, False, False, False])
    assert problem.metric_name == "cl" and problem.goal.value == 0.3


def test_states_units_and_limits():
    problem = _problem(states=["camber", "alpha"], spacing=[0.5, 1.0], thickness=15.0)
    assert problem.state_units == ("% chord", "deg")
    assert (problem.lower, problem.upper) == ((0.0, -5.0), (5.0, 5.0))  # Table XV
    params = problem.parameters(np.array([[2.0, 3.0]]))
    assert params["thickness"][0] == 15.0 and params["alpha"][0] == 3.0
    assert params["location"][0] == 0.4
    assert problem.describe()["fixed"] == {"thickness": 15.0, "location": 0.4}


@pytest.mark.parametrize(
    "keys, match",
    [
        ({"lower": [9.0, 0.0]}, "thickness must lie in 10..18"),
        ({"upper": [18.0, 6.0]}, "camber must lie in 0..5"),
        ({"states": ["camber"], "spacing": [0.5], "thickness": 25.0}, "problem.thickness"),
        ({"states": ["camber"], "spacing": [0.5], "location": 1.0}, "problem.location"),
        ({"spacing": [0.3, 0.5]}, "spacing"),
        ({"spacing": [0.5]}, "expected 2 values"),
        ({"states": ["thickness", "thickness"]}, "problem.states"),
        ({"n_panels": 10}, "problem.n_panels"),
        ({"goal": []}, "at least one condition"),
    ],
)
def test_bad_settings_name_the_key(keys, match):
    with pytest.raises(ConfigError, match=match):
        _problem(**keys)


@pytest.mark.slow  # about 7 s on 2 cores
def test_a_level_table_is_computed_once_and_cached(monkeypatch):
    from mgap_jax.envs import panel2d

    calls = []
    original = panel2d.coefficients

    def counting(*args, **kwargs):
        calls.append(np.shape(args[0]))
        return original(*args, **kwargs)

    monkeypatch.setattr(panel2d, "coefficients", counting)
    problem = _problem(n_panels=40)
    points = Grid.make(problem.lower, problem.upper, (2.0, 2.5)).vertices()
    first = problem.features(points)
    again = _problem(n_panels=40).features(points)  # a new instance finds the file
    assert len(calls) == 1 and calls[0] == (len(points),)
    for key in airfoil.COEFFICIENTS:
        np.testing.assert_array_equal(first[key], again[key])
    _problem(n_panels=60).features(points)  # another panel count is another table
    assert len(calls) == 2
    direct = original(points[:, 0], points[:, 1], 0.4, 0.0, n_panels=40, with_cp=False)
    np.testing.assert_allclose(first["cl"], np.asarray(direct.cl), rtol=1e-6)


@pytest.mark.slow
@pytest.mark.long  # a whole airfoil AAG + PC run
def test_airfoil_aag_pc_regions_follow_the_cl_ridge():
    config = presets.load("airfoil-aag-pc")
    problem = driver.build_problem(config)
    result = driver.run(config, problem=problem)
    assert len(result.levels) == 3
    for level in result.levels[1:]:
        previous = result.levels[level.level - 2]
        goals = np.concatenate([r.grid.vertices()[r.goal] for r in previous.regions])
        covered = np.zeros(len(goals), bool)
        for region in level.regions:
            parent = previous.regions[region.parent]
            assert parent.grid.contains(np.array([region.grid.lower, region.grid.upper])).all()
            covered |= region.grid.contains(goals)
        assert covered.all(), f"level {level.level}: a pseudo-goal of level {level.level - 1}"
    for region in result.levels[2].regions:
        assert 1.5 <= region.grid.lower[1] and region.grid.upper[1] <= 3.0
        assert region.goal.any()
    assert result.final_success[0] >= 0.98
    from mgap_jax.report import plots

    _, points, coefficients, success = plots.greedy_episode(result, problem)
    assert success and abs(coefficients["cl"][-1] - 0.3) <= 0.001 + 1e-9
    assert plots.figure_names(result)[-1] == "airfoil_episode.png"


@pytest.mark.slow  # about 4 s here (2 cores)
def test_a_goal_at_the_extreme_of_the_level1_table():
    parsed = airfoil.parse_condition("cl = max +- 0.05")
    assert (parsed.kind, parsed.extreme, parsed.range) == ("band", "max", 0.05)
    for bad in ("cl >= max", "cl = min"):
        with pytest.raises(ConfigError, match="an extreme takes"):
            airfoil.parse_condition(bad)
    problem = _problem(spacing=[4.0, 2.5], goal=["cl = max +- 0.05"], n_panels=40)
    table = problem.coefficients(Grid.make(problem.lower, problem.upper,
                                           problem.spacing).vertices())
    assert problem.goal.value == pytest.approx(float(table["cl"].max()))
    assert problem.describe()["goal_conditions"][0].startswith("cl = max (")
    lowest = _problem(spacing=[4.0, 2.5], goal=["cl = min +- 0.05"], n_panels=40)
    assert lowest.goal.value == pytest.approx(float(table["cl"].min()))
