"""The MGAP driver end to end on a small problem and on the thermal presets."""

import dataclasses

import numpy as np
import pytest
from conftest import bowl_config

import mgap_jax
from mgap_jax import config as config_module
from mgap_jax.config import ConfigError
from mgap_jax.core.grids import Grid
from mgap_jax.runs import driver, presets, results


def _config(**sections):
    return bowl_config(**sections)


@pytest.mark.slow  # about 2.5 s here (2 cores)
def test_pc_stops_only_when_both_criteria_hold(bowl):
    result = driver.run(_config(aag={"enabled": False}), problem=bowl)
    (region,) = result.levels[0].regions
    pc = result.config.pc
    for b, stop in enumerate(region.stopped_by):
        valid = region.history_episodes[:, b] >= 0
        change = region.history_policy_change[valid, b]
        success = region.history_success[valid, b]
        # The first pause only stores the policy.
        assert region.episodes[b] >= 2 * pc.every or stop == "budget"
        if stop == "criteria":
            assert change[-1] < pc.max_policy_change and success[-1] >= pc.min_success
            # No earlier pause (after the first) met both.
            earlier = (change[1:-1] < pc.max_policy_change) & (success[1:-1] >= pc.min_success)
            assert not earlier.any()
        else:
            assert region.episodes[b] == result.config.budget.episodes


@pytest.mark.slow  # about 2.5 s here (2 cores)
def test_without_pc_every_region_learns_its_budget(bowl):
    result = driver.run(_config(pc={"enabled": False}), problem=bowl)
    for region in result.regions:
        np.testing.assert_array_equal(region.episodes, 600)
        assert set(region.stopped_by) == {"budget"}
    assert result.components == ["AAG"]


@pytest.mark.slow  # about 7 s here (2 cores)
def test_refined_levels_start_from_the_coarse_values(bowl):
    result = driver.run(_config(), problem=bowl)
    assert len(result.levels) == 2
    coarse = result.levels[0].regions[0]
    for child in result.levels[1].regions:
        # The child region lies in its parent and its corners are parent vertices.
        assert coarse.grid.contains(np.array([child.grid.lower, child.grid.upper])).all()
        assert child.grid.spacing == tuple(h * 0.5 for h in coarse.grid.spacing)
        # Its pseudo-goals satisfy the narrower level-2 goal range.
        metric = bowl.features(child.grid.vertices())["metric"]
        np.testing.assert_array_equal(child.goal, np.abs(metric) <= bowl.goal_range(2, 0.5))


@pytest.mark.slow  # about 8 s on 2 cores
def test_a_batch_of_seeds_equals_each_seed_alone(bowl):
    batch = driver.run(_config(run={"seed": 5, "seeds": 3}), problem=bowl)
    for b in range(3):
        alone = driver.run(_config(run={"seed": 5 + b, "seeds": 1}), problem=bowl)
        assert len(alone.levels) == len(batch.levels)
        for one, many in zip(alone.regions, batch.regions, strict=True):
            np.testing.assert_array_equal(one.q[0], many.q[b])
            np.testing.assert_array_equal(one.visits[0], many.visits[b])
            assert one.stopped_by[0] == many.stopped_by[b]
        assert alone.final_success[0] == batch.final_success[b]


@pytest.mark.slow  # about 7 s on 2 cores
def test_summary_has_the_contract_keys(bowl, tmp_path):
    result = driver.run(_config(run={"seeds": 2}), problem=bowl)
    data = results.summary(result)
    for key in ("problem", "components", "seed", "episodes_used", "episodes_allowed",
                "final_success", "states_multi", "states_single", "pairs_multi",
                "pairs_single", "wall_seconds", "levels", "runs", "median"):
        assert key in data, key
    level = data["levels"][0]
    assert {"spacing", "goal_range", "rois"} <= set(level)
    for roi in level["rois"]:
        assert {"lower", "upper", "episodes", "success", "policy_change", "stopped_by"} <= set(roi)
    assert len(data["runs"]) == 2
    assert data["pairs_multi"] == 4 * data["states_multi"]
    # Single resolution: the whole 8 x 6 space at the level-2 spacing 0.5.
    assert data["states_single"] == 17 * 13


def _thermal_with_small_budget(name):
    config = presets.load(name)
    return config.replace(budget={"episodes": 200}, pc={"rollouts": 50},
                          run={"final_rollouts": 50})


@pytest.mark.parametrize(
    "name",
    [
        pytest.param("thermal-2d", marks=pytest.mark.slow),  # about 9 s on 2 cores
        pytest.param("thermal-2d-multi", marks=pytest.mark.slow),
        pytest.param("thermal-3d", marks=pytest.mark.slow),
    ],
)
def test_presets_find_a_region_around_every_strong_thermal(name):
    config = _thermal_with_small_budget(name)
    problem = driver.build_problem(config)
    result = driver.run(config, problem=problem)
    gf = config.aag.gf
    assert len(result.levels) == config.aag.levels
    heights = problem.heights()
    for level in result.levels[1:]:
        band_low = problem.goal.value - problem.goal_range(level.level, gf)
        margin = 0.05 * problem.goal.value
        strong = problem.thermals_reaching(band_low + margin)
        assert len(strong) >= 1
        for centre in strong:
            inside = [
                r for r in level.regions
                if r.grid.lower[0] <= centre[0] <= r.grid.upper[0]
                and r.grid.lower[1] <= centre[1] <= r.grid.upper[1]
            ]
            assert inside, f"level {level.level}: no region around the thermal at {centre}"
        for region in level.regions:
            parent = result.levels[level.level - 2].regions[region.parent]
            assert parent.grid.contains(np.array([region.grid.lower, region.grid.upper])).all()
    assert heights.size >= 1


def test_thermal_counts_match_the_dissertation_single_resolution():
    for name, single in (("thermal-2d", 251_001), ("thermal-3d", 62_197)):
        config = presets.load(name)
        problem = driver.build_problem(config)
        finest = tuple(h * config.aag.gf ** (config.aag.levels - 1) for h in problem.spacing)
        lengths = np.subtract(problem.upper, problem.lower)
        assert Grid.make((0,) * len(lengths), lengths, finest).size == single


def test_saved_run_loads_back(bowl, tmp_path):
    result = driver.run(_config(), problem=bowl)
    path = mgap_jax.save(result, tmp_path / "run", problem=bowl, figures=False)
    assert sorted(p.name for p in path.iterdir()) == [
        "arrays.npz", "config.toml", "report.md", "summary.json"
    ]
    loaded = mgap_jax.load(path)
    assert [r.grid for r in loaded.regions] == [r.grid for r in result.regions]
    for a, b in zip(loaded.regions, result.regions, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        assert a.stopped_by == b.stopped_by
    assert results.summary(loaded)["states_multi"] == results.summary(result)["states_multi"]
    assert dataclasses.asdict(loaded.config) == dataclasses.asdict(result.config)


@pytest.mark.slow  # about 3 s here (2 cores)
def test_float64_runs_when_64_bit_jax_is_on(bowl, x64):
    result = driver.run(_config(run={"dtype": "float64"}, aag={"enabled": False}), problem=bowl)
    assert result.regions[0].q.dtype == np.float64
    assert result.final_success[0] > 0


def test_float64_without_64_bit_jax_is_refused(bowl):
    with pytest.raises(config_module.ConfigError, match="run.dtype"):
        driver.run(_config(run={"dtype": "float64"}), problem=bowl)


def test_without_carry_over_every_level_starts_from_zero(bowl, monkeypatch):
    starts = []
    original = driver.learn_level

    def recording(config, problem, level, regions, seeds, **kwargs):
        starts.append([region.q0.copy() for region in regions])
        return original(config, problem, level, regions, seeds, **kwargs)

    monkeypatch.setattr(driver, "learn_level", recording)
    driver.run(_config(aag={"carry_over": False}), problem=bowl)
    assert len(starts) == 2 and all(not q0.any() for q0 in starts[1])
    starts.clear()
    driver.run(_config(), problem=bowl)
    assert any(q0.any() for q0 in starts[1])  # carried over by default


@pytest.mark.slow  # about 3 s here (2 cores)
def test_q_snapshots_are_the_tables_at_those_episode_counts(bowl, tmp_path):
    config = bowl_config(aag={"enabled": False}, pc={"enabled": False, "every": 100},
                         budget={"episodes": 300}, run={"seeds": 2, "q_snapshots": [100, 300]})
    result = driver.run(config, problem=bowl)
    region = result.levels[0].regions[0]
    snapshots = region.q_snapshots
    assert snapshots.shape == (2, 2) + region.q.shape[1:]
    np.testing.assert_array_equal(snapshots[1], region.q)  # the last one is the final table
    shorter = driver.run(config.replace(budget={"episodes": 100}), problem=bowl)
    np.testing.assert_array_equal(snapshots[0], shorter.levels[0].regions[0].q)
    mgap_jax.save(result, tmp_path / "run", problem=bowl)
    again = mgap_jax.load(tmp_path / "run").levels[0].regions[0]
    np.testing.assert_array_equal(again.q_snapshots, snapshots)
    assert again.snapshot_episodes == (100, 300)
    assert "q_snapshots" not in (tmp_path / "run" / "summary.json").read_text()
    assert (tmp_path / "run" / "q_evolution.png").is_file()


def test_q_snapshots_must_fall_on_a_pause():
    with pytest.raises(ConfigError, match=r"run.q_snapshots: expected multiples of pc.every"):
        bowl_config(pc={"every": 100}, run={"q_snapshots": [150]})
