"""The GA inside the MGAP driver: data of a pause, approximated policy, records and storage."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bowl_config

from mgap_jax import config as config_module
from mgap_jax.core import basis, controller
from mgap_jax.core.ga_policy import GAPolicy
from mgap_jax.core.grids import Grid
from mgap_jax.report import documents
from mgap_jax.runs import driver, results, rundir


def _config(**sections):
    """The bowl configuration with the GA on and a budget of 400 episodes."""
    merged = {"ga": {"enabled": True}, "budget": {"episodes": 400}}
    for key, values in sections.items():
        merged[key] = {**merged.get(key, {}), **values}
    return bowl_config(**merged)


def _padded(q_regions, n_vertices):
    """(B, R, V, A) from per-region (B, V_r, A) values."""
    b, _, a = q_regions[0].shape
    out = np.zeros((b, len(q_regions), n_vertices, a))
    for r, q in enumerate(q_regions):
        out[:, r, : q.shape[1]] = q
    return out


def _keys(n_runs, n_regions=1):
    return driver.item_keys(list(range(n_runs)), 1, n_regions, 0, 0)


@pytest.mark.slow  # about 25 s on 2 cores
def test_pause_policy_is_the_fit_of_the_learned_values(bowl):
    """With ``fitness = "press"`` the pause's action values are, per action, the standalone fit
    of the chosen genome to the region's current values, and its reported fitness is that
    genome's leave-one-out error."""
    source = GAPolicy(_config(ga={"fitness": "press", "corrections": False, "max_gene": 6}),
                      seeds=[0])
    grid = Grid.make((0.0, 0.0), (8.0, 6.0), (1.0, 1.0))
    x = grid.vertices()
    rng = np.random.default_rng(0)
    q = np.stack([np.sin(x[:, 0] + a) * np.cos(0.5 * x[:, 1]) + 0.01 * rng.normal(size=len(x))
                  for a in range(4)], axis=-1)[None]  # (1, V, 4)
    out = source(1, [grid], _padded([q], 64), np.zeros((1, 1, 64)), _keys(1))
    fit = source.level_finished(1, [grid], _padded([q], 64))
    assert out.shape == (1, 1, 64, 4)
    x32 = x.astype(np.float32)
    for a in range(4):
        index = int(fit.genomes[0, 0, a])
        table = np.asarray(basis.fitness_table(x32, q[0, :, a].astype(np.float32), max_gene=6))
        np.testing.assert_allclose(fit.fitness[0, 0, a], table[index], rtol=2e-3, atol=1e-9)
        assert basis.n_parameters(index, 2) < len(x)  # a fit smaller than its data
        alone = basis.fit(x32, q[0, :, a].astype(np.float32), index)
        np.testing.assert_allclose(out[0, 0, : len(x), a], alone.predict(x), rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(fit.training_mse[0, 0, a], alone.mse, rtol=1e-3, atol=1e-9)
        # (exact fits of wide designs are minimum-norm solutions of ill-conditioned systems:
        # one data set alone and four together differ by float32 round-off times their
        # condition)
        np.testing.assert_allclose(fit.fits[0][0][a].predict(x), alone.predict(x), rtol=1e-4,
                                   atol=1e-4)
    assert fit.stored_numbers[0] == sum(basis.n_parameters(int(g), 2) for g in fit.genomes[0, 0])
    assert fit.data_points == len(x)


@pytest.mark.slow  # about 21 s on 2 cores
def test_corrections_keep_the_tables_greedy_actions_and_are_counted(bowl):
    """The final controller's greedy action is the table's at every learnable vertex; the
    stored numbers are the fits' plus two per corrected vertex, or the table's pairs."""
    source = GAPolicy(_config(), seeds=[0, 1])
    grid = Grid.make((0.0, 0.0), (8.0, 6.0), (1.0, 1.0))
    x = grid.vertices()
    rng = np.random.default_rng(5)
    q = np.stack([np.stack([np.cos(x[:, 0] - 2 * a) + 0.3 * rng.normal(size=len(x))
                            for a in range(4)], axis=-1) for _ in range(2)])
    goal = np.zeros(grid.size, bool)
    goal[[10, 20]] = True
    source(1, [grid], _padded([q], 64), np.zeros((2, 1, 64)), _keys(2), goals=[goal])
    fit = source.level_finished(1, [grid], _padded([q], 64))
    used = np.argmax(fit.q_regions[0], axis=-1)
    own = np.argmax(fit.q_fits[0], axis=-1)
    table = np.argmax(q, axis=-1)
    np.testing.assert_array_equal(used[:, ~goal], table[:, ~goal])
    differs = (own != table) & ~goal[None, :]
    assert differs.any()  # noisy tables: the fits do not keep every greedy action
    np.testing.assert_allclose(fit.greedy_agreement, 1 - differs.sum(axis=1) / (~goal).sum())
    for b in range(2):
        if fit.kept_tables[b, 0]:
            assert fit.stored_numbers[b] == 4 * grid.size
        else:
            assert fit.corrections[b] == differs[b].sum()
            assert fit.stored_numbers[b] == fit.fit_numbers[b, 0] + 2 * differs[b].sum()
            assert fit.stored_numbers[b] < 4 * grid.size


@pytest.mark.slow  # 30 s: a whole MGAP run on the bowl with a finer region
def test_a_level_learns_from_earlier_levels_except_where_a_finer_region_covers(bowl):
    """With ``exclude_goals`` the pseudo-goals are left out too."""
    source = GAPolicy(_config(ga={"exclude_goals": True, "data": "all"}), seeds=[0, 1])
    coarse = Grid.make((0.0, 0.0), (8.0, 6.0), (1.0, 1.0))
    fine = Grid.make((2.0, 1.0), (4.0, 3.0), (0.5, 0.5))
    rng = np.random.default_rng(1)
    q1 = rng.normal(size=(2, coarse.size, 4))
    goal1 = np.zeros(coarse.size, bool)
    goal1[[3, 40]] = True  # (0, 3) and (5, 5), both outside the fine box
    assert not fine.contains(coarse.vertices()[goal1]).any()
    source(1, [coarse], _padded([q1], 64), np.zeros((2, 1, 64)), _keys(2), goals=[goal1])
    source.level_finished(1, [coarse], _padded([q1], 64))

    q2 = rng.normal(size=(2, fine.size, 4))
    goal2 = np.zeros(fine.size, bool)
    goal2[12] = True  # the centre of the fine box
    source(2, [fine], _padded([q2], 32), np.zeros((2, 1, 32)), _keys(2), goals=[goal2])
    outside = ~fine.contains(coarse.vertices()) & ~goal1
    expected_points = np.concatenate([fine.vertices()[~goal2], coarse.vertices()[outside]])
    np.testing.assert_array_equal(source._points, expected_points)
    values = source._data(_padded([q2], 32))  # (B, A, n)
    learnable = int((~goal2).sum())
    np.testing.assert_array_equal(values[:, :, :learnable], q2[:, ~goal2].transpose(0, 2, 1))
    np.testing.assert_array_equal(values[:, :, learnable:],
                                  q1[:, outside].transpose(0, 2, 1))
    fit = source.level_finished(2, [fine], _padded([q2], 32))
    assert fit.data_points == learnable + int(outside.sum())
    assert fit.q_regions[0].shape == (2, fine.size, 4)  # values at every vertex, goals too
    assert [f.ndim for f in fit.fits[1][0]] == [2, 2, 2, 2]


@pytest.mark.slow  # about 12 s on 2 cores
def test_by_default_the_pseudo_goals_are_data_too(bowl):
    source = GAPolicy(_config(), seeds=[0])
    grid = Grid.make((0.0, 0.0), (8.0, 6.0), (1.0, 1.0))
    goal = np.zeros(grid.size, bool)
    goal[[3, 40]] = True
    q = np.random.default_rng(2).normal(size=(1, grid.size, 4))
    source(1, [grid], _padded([q], 64), np.zeros((1, 1, 64)), _keys(1), goals=[goal])
    np.testing.assert_array_equal(source._points, grid.vertices())


@pytest.mark.slow  # about 13 s on 2 cores
def test_runs_that_stopped_keep_the_fits_of_their_last_pause(bowl):
    source = GAPolicy(_config(ga={"fitness": "press", "corrections": False}), seeds=[0, 1])
    grid = Grid.make((0.0, 0.0), (8.0, 6.0), (1.0, 1.0))
    x = grid.vertices()
    q_a = np.stack([x[:, 0] * (a + 1) for a in range(4)], axis=-1)  # linear: degree 1
    q_b = np.stack([np.cos(x[:, 0]) * (a + 1) for a in range(4)], axis=-1)
    first = _padded([np.stack([q_a, q_a])], 64)
    second = _padded([np.stack([q_b, q_b])], 64)
    source(1, [grid], first, np.zeros((2, 1, 64)), _keys(2))
    source(1, [grid], second, np.zeros((2, 1, 64)), _keys(2), active=np.array([False, True]))
    fit = source.level_finished(1, [grid], second)
    # run 0 stopped after the first pause: its approximation is still that of q_a
    np.testing.assert_allclose(fit.q_regions[0][0], q_a, atol=1e-3 * np.abs(q_a).max())
    np.testing.assert_allclose(fit.q_regions[0][1], q_b, atol=0.05)


@pytest.fixture(scope="module")
def mgap_run():
    from conftest import BowlProblem

    config = _config(run={"seeds": 2})
    return driver.run(config, problem=BowlProblem())


@pytest.mark.slow  # about 24 s on 2 cores
def test_mgap_run_records_genomes_and_stored_numbers(mgap_run):
    result = mgap_run
    assert result.components == ["PC", "AAG", "GA"]
    data = results.summary(result)
    assert len(data["levels"]) == 2
    for run in data["runs"]:
        total = 0
        for level in run["levels"]:
            assert len(level["genomes"]) == 4 * len(level["rois"])  # a fit per region
            assert all(len(g) == 7 and set(g) <= {"0", "1"} for g in level["genomes"])
            numbers = 0
            for r, roi in enumerate(level["rois"]):
                if r in level["kept_tables"]:
                    numbers += 4 * roi["vertices"]
                else:
                    numbers += sum(basis.n_parameters(basis.parse_genome(g), 2)
                                   for g in roi["genomes"])
            assert level["stored_numbers"] == numbers + 2 * level["corrections"]
            assert level["pairs"] == 4 * sum(r["vertices"] for r in level["rois"])
            assert 0 <= level["greedy_agreement"] <= 1
            total += level["stored_numbers"]
        assert run["stored_numbers"] == total
        assert run["pairs"] == run["pairs_multi"]
        assert run["storage_reduction_percent"] == pytest.approx(
            100 * (1 - total / run["pairs_multi"]))
        assert {"final_success_approximation", "final_success_tables", "final_success_fits",
                "greedy_agreement", "corrections"} <= set(run)
    for region in result.regions:
        assert region.q_approx.shape == region.q.shape


@pytest.mark.slow  # about 54 s on 2 cores with the module's MGAP run
def test_pc_and_the_final_controller_use_the_approximations(mgap_run):
    result = mgap_run
    keys = driver._keys(result.seeds, 0, 0, 0, 2)
    n = result.config.run.final_rollouts
    approximated = controller.Controller.from_result(result, source="approximation")
    tables = controller.Controller.from_result(result, source="table")
    per_run = result.extra["per_run"]
    np.testing.assert_array_equal(approximated.success(keys, n),
                                  per_run["final_success_approximation"])
    np.testing.assert_array_equal(tables.success(keys, n), per_run["final_success_tables"])
    np.testing.assert_array_equal(result.final_success, per_run["final_success_approximation"])


def test_pc_judges_the_policy_source_not_the_tables(bowl):
    """A source whose greedy action is always action 0 (a step towards -a) succeeds only from
    the starts right of a goal vertex on its row, so PC never stops early however well the
    tables learn, and its success is that fraction."""
    config = _config(ga={"enabled": False}, aag={"enabled": False})
    calls = []

    def leftwards(level, regions, q, visits, key):
        calls.append(q.shape)
        out = np.zeros(q.shape)
        out[..., 0] = 1.0
        return out

    result = driver.run(config, problem=bowl, policy_source=leftwards)
    (region,) = result.regions
    assert len(calls) == config.budget.episodes // config.pc.every
    assert region.stopped_by == ["budget"]
    valid = region.history_episodes[:, 0] >= 0
    # goal vertices |(a, b) - (3, 2)|^2 <= 1: (3, 2), (2, 2), (4, 2), (3, 1), (3, 3); walking
    # left reaches one from a = 5..8 on row 2 and a = 4..8 on rows 1 and 3: 14 of 58 starts
    assert abs(region.history_success[valid, 0].mean() - 14 / 58) < 0.04
    learned = driver.run(config, problem=bowl)
    assert learned.regions[0].success[0] > 0.9


@pytest.mark.slow  # about 54 s on 2 cores with the module's MGAP run
def test_mgap_run_directory_round_trip(mgap_run, bowl, tmp_path):
    # the report is the report layer's, attached by the caller as the command attaches it
    path = rundir.save(mgap_run, tmp_path / "run",
                       attach=documents.attach(problem=bowl, figures=False))
    loaded = rundir.load(path)
    for a, b in zip(loaded.regions, mgap_run.regions, strict=True):
        np.testing.assert_array_equal(a.q_approx, b.q_approx)
    for level_a, level_b in zip(loaded.levels, mgap_run.levels, strict=True):
        np.testing.assert_array_equal(level_a.approximation.genomes,
                                      level_b.approximation.genomes)
        # the stored coefficients reproduce the approximated values at the region's vertices
        region = level_a.regions[0]
        for a in range(4):
            predicted = level_a.approximation.fits[1][0][a].predict(region.grid.vertices())
            np.testing.assert_allclose(predicted, region.q_fits[1, :, a], rtol=1e-3,
                                       atol=1e-3)
        np.testing.assert_array_equal(level_a.approximation.kept_tables,
                                      level_b.approximation.kept_tables)
    assert results.summary(loaded)["stored_numbers"] == results.summary(mgap_run)["stored_numbers"]
    text = (path / "report.md").read_text()
    assert "GA level 1" in text and "stored numbers" in text


def test_controller_from_tables_of_a_run_without_ga_refuses_approximation(bowl):
    result = driver.run(_config(ga={"enabled": False}, aag={"enabled": False}), problem=bowl)
    assert "GA" not in result.components
    with pytest.raises(ValueError, match="no GA approximations"):
        controller.Controller.from_result(result, source="approximation")


@pytest.mark.parametrize(
    "section, match",
    [
        ({"max_gene": 16}, "ga.max_gene"),
        ({"controller": "both"}, "ga.controller"),
        ({"size_penalty": -1.0}, "ga.size_penalty"),
        ({"colour": 1}, "ga.colour"),
    ],
)
def test_bad_ga_settings_name_the_key(section, match):
    with pytest.raises(config_module.ConfigError, match=match):
        _config(ga=section)


def test_every_preset_loads_and_the_ga_presets_are_as_named():
    from mgap_jax.runs import presets

    for name in presets.names():
        config = presets.load(name)
        driver.build_problem(config)  # the problem section validates too
    mgap = presets.load("thermal-2d-mgap")
    assert mgap.components == ["PC", "AAG", "GA"] and mgap.ga.max_gene == 15
    ga3 = presets.load("thermal-3d-ga")
    assert ga3.components == ["PC", "GA"] and ga3.ga.max_gene == 6
    assert driver.build_problem(ga3).ndim == 3
    assert presets.load("thermal-3d-ga-full").ga.max_gene == 15


@pytest.mark.slow
@pytest.mark.long  # a whole thermal-2d-mgap run
def test_thermal_2d_mgap_reproduces_the_regions_and_keeps_success():
    from mgap_jax.runs import presets

    result = driver.run(presets.load("thermal-2d-mgap"))
    boxes = np.array([(r.grid.lower, r.grid.upper) for r in result.regions[1:]])
    np.testing.assert_allclose(boxes, [[(0, 500), (200, 700)], [(40, 540), (140, 640)]])
    data = results.summary(result)
    assert data["components"] == ["PC", "AAG", "GA"]
    assert data["final_success"] >= 0.98
    assert data["episodes_used"] < data["episodes_allowed"]
    assert all(len(level["genomes"]) == 4 * len(level["rois"]) for level in data["levels"])
    # the approximated controller keeps the tables' success with fewer numbers than the pairs
    assert data["final_success_approximation"] >= max(0.95, data["final_success_tables"] - 0.02)
    assert data["stored_numbers"] < data["pairs_multi"]
    assert data["greedy_agreement"] > 0.9


@pytest.mark.slow  # about 54 s on 2 cores with the module's MGAP run
def test_controller_path_is_the_rollout_step_by_step(mgap_run):
    control = controller.Controller.from_result(mgap_run, source="table")
    first = mgap_run.levels[0].regions[0]
    spacing = np.asarray(first.grid.spacing)
    for start in first.grid.vertices()[~first.goal][::7]:
        points, success = control.path(start)
        ok, steps, final = control.rollout(start)
        assert success == ok and len(points) - 1 == steps
        np.testing.assert_allclose(points[-1], final)
        np.testing.assert_allclose(points[0], start)
        moves = np.abs(np.diff(points, axis=0))
        # one axis at a time, by the spacing of the level the point was in (level 1 or 2)
        assert ((moves > 0).sum(axis=1) == 1).all()
        assert np.all((np.isclose(moves.max(axis=1), spacing[0]))
                      | np.isclose(moves.max(axis=1), 0.5 * spacing[0]))
