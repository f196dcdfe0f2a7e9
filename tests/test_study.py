"""Studies: variants learned side by side in one batch equal the runs they stand for."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from conftest import BowlProblem, bowl_config

from mgap_jax import config as config_module
from mgap_jax.config import ConfigError
from mgap_jax.core.grids import Grid
from mgap_jax.envs import PROBLEMS
from mgap_jax.report import documents
from mgap_jax.runs import driver, rundir, study


def _bowl(raw):
    if len(raw.get("spacing", (1.0, 1.0))) != 2:
        raise ConfigError("problem.spacing: expected 2 values")
    return BowlProblem(spacing=tuple(raw.get("spacing", (1.0, 1.0))),
                       goal_range=float(raw.get("goal_range", 1.0)))


@pytest.fixture(autouse=True)
def bowl_registered(monkeypatch):
    monkeypatch.setitem(PROBLEMS, "bowl", _bowl)


PROBLEM_VARIANTS = [{"name": "h = 1", "spacing": [1.0, 1.0]},
                    {"name": "h = 0.5", "spacing": [0.5, 0.5], "goal_range": 2.0}]
LEARNING_VARIANTS = [{"name": "random", "epsilon_start": 1.0, "epsilon_end": 1.0},
                     {"name": "greedy", "epsilon_start": 0.3, "epsilon_end": 0.05,
                      "gamma_start": 0.0}]


def _study_config(**extra):
    config = bowl_config(aag={"enabled": False}, pc={"enabled": False, "every": 100},
                         budget={"episodes": 300}, run={"seeds": 2, "seed": 5})
    return config.replace(study={"problem": PROBLEM_VARIANTS, "learning": LEARNING_VARIANTS,
                                 **extra})


@pytest.mark.slow  # about 14 s on 2 cores
def test_every_pair_equals_the_run_it_stands_for():
    config = _study_config()
    result = study.run(config)
    assert len(result.records) == 2 and result.records[0].q.shape[0] == 4  # 2 x 2 seeds
    for p, problem_changes in enumerate(PROBLEM_VARIANTS):
        for li, learning_changes in enumerate(LEARNING_VARIANTS):
            single = bowl_config(aag={"enabled": False}, pc={"enabled": False, "every": 100},
                                 budget={"episodes": 300}, run={"seeds": 2, "seed": 5},
                                 problem={k: v for k, v in problem_changes.items()
                                          if k != "name"},
                                 learning={k: v for k, v in learning_changes.items()
                                           if k != "name"})
            alone = driver.run(single)
            record = result.records[p]
            runs = result.runs_of(li)
            np.testing.assert_allclose(record.q[runs], alone.levels[0].regions[0].q,
                                       rtol=1e-6, atol=1e-6)
            np.testing.assert_array_equal(record.history_success[:, runs],
                                          alone.levels[0].regions[0].history_success)
    # the variants really differ
    assert not np.allclose(result.records[0].q[:2], result.records[0].q[2:])


def test_summary_counts_the_states_of_each_variant():
    result = study.run(_study_config())
    data = study.summary(result)
    for row, changes in zip(data["problem_variants"], PROBLEM_VARIANTS, strict=True):
        problem = _bowl(changes)
        grid = Grid.make(problem.lower, problem.upper, problem.spacing)
        metric = problem.features(grid.vertices())["metric"]
        goal = np.abs(metric) <= problem.goal.range
        assert row["vertices"] == grid.size
        assert row["non_goal_states"] == int((~goal).sum())
        assert row["state_action_pairs"] == 4 * int((~goal).sum())
    assert [r["problem"] for r in data["results"]] == ["h = 1", "h = 1", "h = 0.5", "h = 0.5"]
    for row in data["results"]:
        assert len(row["final_success"]) == 2
        curve = row["curve"]
        assert curve["episodes"] == [100.0, 200.0, 300.0]
        e90 = row["episodes_to_90"]
        for b, value in enumerate(e90):  # the first pause at which that seed reached 90 %
            p = [v["name"] for v in data["problem_variants"]].index(row["problem"])
            li = [v["name"] for v in data["learning_variants"]].index(row["learning"])
            history = result.records[p].history_success[:, li * 2 + b]
            expected = next((100.0 * (i + 1) for i, s in enumerate(history) if s >= 0.9), None)
            assert value == expected


@pytest.mark.slow  # about 4 s here (2 cores)
def test_a_series_moves_one_step_at_a_time_and_holds_at_the_goal():
    config = _study_config(series=["h = 1"], series_steps=12,
                           series_starts=[[8.0, 6.0], [0.0, 0.0], [3.0, 2.0]])
    config = config.replace(study={"problem": [PROBLEM_VARIANTS[0]]},
                            budget={"episodes": 600})
    result = study.run(config)
    problem = _bowl({})
    for entry, start in zip(result.series, config.study.series_starts, strict=True):
        states = np.asarray(entry["states"])
        assert states.shape == (13, 2) and states[0].tolist() == list(start)
        moves = np.abs(np.diff(states, axis=0)).sum(axis=1)
        assert np.all((moves == 0) | (moves == 1.0))
        goal = np.abs(problem.features(states)["metric"]) <= problem.goal.range
        np.testing.assert_array_equal(entry["in_goal"], goal)
        met = np.flatnonzero(goal)
        assert met.size, "the learned controller reaches the goal"
        assert np.all(moves[met[0]:] == 0)  # held once met
        assert entry["steps_to_goal"] == [max(int(met[0]), 1)]
    assert result.series[2]["actions"][1:] == [-1] * 12  # starts in the goal


def test_saved_study_reloads_and_redraws(tmp_path):
    result = study.run(_study_config())
    path = rundir.save(result, tmp_path / "s", attach=documents.attach())
    assert rundir.kind_of(path) == "study"
    loaded = rundir.load(path)
    data = loaded.summary
    assert data["kind"] == "study" and data["seeds"] == [5, 6]
    assert json.loads((path / "study.json").read_text())["results"][0]["learning"] == "random"
    assert {"success_by_problem.png", "values.png", "report.md"} <= {p.name for p in path.iterdir()}
    names = documents.redraw(loaded, tmp_path / "again")
    assert {"success_by_problem.png", "success_by_learning.png", "values.png"} <= set(names)
    again = config_module.from_dict(tomllib.loads((path / "config.toml").read_text()))
    assert again.study == result.config.study


@pytest.mark.parametrize(
    "study_keys, match",
    [
        ({"learning": [{"epsilon_episodes": 10}]}, r"study.learning\[0\].epsilon_episodes"),
        ({"learning": [{"alpha": 2.0}]}, r"study.learning\[0\].alpha"),
        ({"problem": [{}, {"spacing": [1.0]}]}, r"study.problem\[1\]"),
        ({"problem": [{"goal_range": 100.0}]}, r"study.problem\[0\]: every vertex"),
        ({"problem": [{"name": "a"}], "series": ["b"], "series_starts": [[0.0, 0.0]]},
         r"study.series\[0\]: no problem variant named 'b'"),
        ({"problem": [{"name": "a"}], "series": ["a"], "series_starts": [[99.0, 0.0]]},
         r"study.series_starts\[0\]: .* outside"),
        ({"problem": [3]}, r"study.problem: expected a list of tables"),
    ],
)
def test_bad_studies_name_the_key(study_keys, match):
    with pytest.raises(ConfigError, match=match):
        config = bowl_config(aag={"enabled": False}, budget={"episodes": 100},
                             study=study_keys)
        study.run(config)
