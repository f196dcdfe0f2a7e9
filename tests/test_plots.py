"""Tests of mgap_jax/report/plots.py on small hand-made results (and one real thermal field).

The results are built directly from :class:`RegionRecord` objects: a level-1 region on
``[0, 100]^2`` at spacing 25, level-2 ROIs at spacing 5 (overlapping boxes), optionally a level-3
ROI at spacing 1, random action values and visits, and histories padded with ``-1`` / NaN after a
run stopped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib import image as mpimg
from matplotlib.colors import to_rgba

from mgap_jax import config as config_module
from mgap_jax.core.grids import Grid
from mgap_jax.report import plots
from mgap_jax.runs.records import LevelRecord, RegionRecord, Result


class PLAIN:
    """A problem with no figures of its own."""

    figures = ()

TABLE_XL = {0: "blue", 1: "cyan", 2: "yellow", 3: "red"}  # -h x1, +h x1, -h x2, +h x2


def history(n_pauses: int, stops: list[int], every: int, rng) -> tuple[np.ndarray, ...]:
    """``(P, B)`` episodes, success and policy change; run ``b`` stops after ``stops[b]`` pauses."""
    n_runs = len(stops)
    episodes = np.full((n_pauses, n_runs), -1, dtype=np.int64)
    success = np.full((n_pauses, n_runs), np.nan)
    change = np.full((n_pauses, n_runs), np.nan)
    for b, stop in enumerate(stops):
        episodes[:stop, b] = every * np.arange(1, stop + 1)
        success[:stop, b] = np.sort(rng.uniform(0.2, 1.0, stop))
        change[:stop, b] = np.sort(rng.uniform(0.0, 0.6, stop))[::-1]
    return episodes, success, change


def region(level: int, index: int, parent: int | None, lower, upper, spacing, stops, rng,
           every: int = 200, goal_centre=None, q=None) -> RegionRecord:
    grid = Grid.make(lower, upper, spacing)
    n_runs = len(stops)
    vertices = grid.vertices()
    if goal_centre is None:
        goal = np.zeros(grid.size, bool)
    else:
        goal = np.linalg.norm(vertices - np.asarray(goal_centre), axis=-1) <= 2.5 * spacing[0]
    if q is None:
        q = rng.normal(size=(n_runs, grid.size, grid.n_actions))
    visits = rng.integers(0, 3, size=(n_runs, grid.size))
    episodes, success, change = history(max(stops), stops, every, rng)
    last = np.array([s - 1 for s in stops])
    runs = np.arange(n_runs)
    return RegionRecord(
        level=level, index=index, parent=parent, grid=grid, goal=goal, q=q, visits=visits,
        episodes=episodes[last, runs], success=success[last, runs],
        policy_change=change[last, runs], stopped_by=["criteria"] * n_runs,
        history_episodes=episodes, history_success=success, history_policy_change=change,
        max_steps=40,
    )


def make_result(n_levels: int = 2, n_runs: int = 2, name: str = "synthetic",
                seed: int = 0) -> Result:
    """A 2-D result on ``[0, 100]^2``: 1 region, then 2 overlapping ROIs, then 1 ROI."""
    rng = np.random.default_rng(seed)
    stops = [[3, 5], [4, 2], [2, 3]]  # pauses per run, per level

    def runs(level):
        return [stops[level - 1][b % 2] + b // 2 for b in range(n_runs)]

    levels = [LevelRecord(1, (25.0, 25.0), 4.0, [
        region(1, 0, None, (0, 0), (100, 100), (25, 25), runs(1), rng,
               goal_centre=None if n_levels > 1 else (75, 75)),
    ])]
    if n_levels >= 2:
        levels.append(LevelRecord(2, (5.0, 5.0), 2.0, [
            region(2, 0, 0, (50, 50), (100, 100), (5, 5), runs(2), rng,
                   goal_centre=None if n_levels > 2 else (75, 80)),
            region(2, 1, 0, (75, 25), (100, 75), (5, 5), runs(2), rng,
                   goal_centre=(90, 40)),
        ]))
    if n_levels >= 3:
        levels.append(LevelRecord(3, (1.0, 1.0), 1.0, [
            region(3, 0, 0, (70, 70), (90, 90), (1, 1), runs(3), rng, goal_centre=(80, 80)),
        ]))
    return synthetic(levels, n_runs, name)


def synthetic(levels, n_runs: int, name: str = "synthetic", ndim: int = 2,
              table: dict | None = None) -> Result:
    config = config_module.from_dict({"problem": table or {"name": "thermal"}})
    problem = {
        "name": name,
        "state_names": ["x", "y", "z"][:ndim],
        "state_units": ["m"] * ndim,
        "lower": list(levels[0].regions[0].grid.lower),
        "upper": list(levels[0].regions[0].grid.upper),
        "spacing": list(levels[0].spacing),
        "goal": {"value": 4.0, "range": 4.0, "kind": "band"},
    }
    return Result(
        config=config, problem=problem, seeds=list(range(n_runs)), levels=levels,
        final_success=np.full(n_runs, 0.9), wall_seconds=1.0, components=["PC", "AAG"],
    )


def check_png(path: Path) -> np.ndarray:
    assert path.is_file() and path.stat().st_size > 0
    picture = mpimg.imread(path)
    assert picture.ndim == 3 and picture.shape[0] > 200 and picture.shape[1] > 200
    assert picture.shape[2] in (3, 4)
    rgb = np.round(255 * picture[::3, ::3, :3]).astype(np.uint32)
    codes = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    assert len(np.unique(codes)) > 20, f"{path.name} looks like a flat image"
    return picture


# ------------------------------------------------------------------------------------ draw_all


@pytest.mark.parametrize(("n_levels", "n_runs"), [(1, 1), (2, 2), (3, 4)])
def test_draw_all_writes_every_figure(tmp_path, n_levels, n_runs):
    result = make_result(n_levels, n_runs)
    names = plots.draw_all(result, tmp_path, PLAIN, strict=True)
    assert names == ["success.png", "policy_change.png", "value.png", "policy.png", "visits.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
    for name in names:
        check_png(tmp_path / name)


def test_helpers_draw_one_figure_each(tmp_path):
    result = make_result(3, 2)
    assert plots.draw_policy_change(result, tmp_path / "pc.png") == tmp_path / "pc.png"
    check_png(tmp_path / "pc.png")
    written = plots.draw_value_and_policy(result, tmp_path / "maps")
    assert [p.name for p in written] == ["value.png", "policy.png"]
    for path in written:
        check_png(path)


def test_three_dimensional_result(tmp_path):
    rng = np.random.default_rng(3)
    levels = [
        LevelRecord(1, (25.0,) * 3, 4.0, [
            region(1, 0, None, (0, 0, 0), (100, 100, 100), (25, 25, 25), [3, 2], rng)]),
        LevelRecord(2, (12.5,) * 3, 2.0, [
            region(2, 0, 0, (50, 50, 25), (100, 100, 75), (12.5,) * 3, [2, 4], rng,
                   goal_centre=(75, 75, 50)),
            region(2, 1, 0, (0, 25, 0), (50, 75, 50), (12.5,) * 3, [3, 1], rng)]),
    ]
    result = synthetic(levels, 2, ndim=3)
    names = plots.draw_all(result, tmp_path, PLAIN, strict=True)
    assert names == ["success.png", "policy_change.png", "visits.png"]
    for name in names:
        check_png(tmp_path / name)
    with pytest.raises(ValueError, match="2-D"):
        plots.policy_figure(result)


def test_failing_figure_is_skipped_with_a_warning(tmp_path, monkeypatch):
    result = make_result(2, 1)

    def fake(result, path):
        Path(path).write_bytes(b"png")

    def broken(result, path):
        raise RuntimeError("boom")

    for name in plots.figure_names(result, PLAIN):
        monkeypatch.setitem(plots.GENERIC_FIGURES, name, fake)
    monkeypatch.setitem(plots.GENERIC_FIGURES, "visits.png", broken)
    with pytest.warns(RuntimeWarning, match="visits.png"):
        names = plots.draw_all(result, tmp_path, PLAIN)
    assert "visits.png" not in names and "policy.png" in names
    with pytest.raises(RuntimeError, match="boom"):
        plots.draw_all(result, tmp_path, PLAIN, strict=True)


def test_a_problem_names_its_own_figures_and_an_unknown_one_is_refused(tmp_path):
    result = make_result(2, 1)

    class Airfoilish:
        figures = ("airfoil_episode.png",)

    class Unknown:
        figures = ("mystery.png",)

    assert plots.figure_names(result, Airfoilish)[-1] == "airfoil_episode.png"
    assert "airfoil_episode.png" not in plots.figure_names(result, PLAIN)
    with pytest.raises(ValueError, match=r"Unknown.figures: no drawer for \['mystery.png'\]"):
        plots.figure_names(result, Unknown())


# ------------------------------------------------------------------------------ history curves


def test_history_curves_one_run_follow_the_levels():
    result = make_result(3, 1)
    layout = plots.history_curves(result, "success")
    # run 0 learned 3 pauses of 200 on level 1, max(4, 4) on level 2, 2 on level 3
    np.testing.assert_allclose(layout.level_spans, [600, 800, 400])
    np.testing.assert_allclose(layout.level_starts, [0, 600, 1400])
    labels = [c.label for c in layout.curves]
    assert labels == ["L1", "L2 ROI 1", "L2 ROI 2", "L3 ROI 1"]
    np.testing.assert_allclose(layout.curves[0].episodes, [200, 400, 600])
    np.testing.assert_allclose(layout.curves[1].episodes, [800, 1000, 1200, 1400])
    np.testing.assert_allclose(layout.curves[3].episodes, [1600, 1800])
    region = result.levels[1].regions[0]
    np.testing.assert_allclose(layout.curves[1].value, region.history_success[:, 0])
    assert layout.curves[1].low is None


def test_history_curves_several_runs_median_and_band():
    result = make_result(2, 2)
    layout = plots.history_curves(result, "policy_change")
    # level 1: runs stop after 3 and 5 pauses -> the longest run (1000) lays the levels out
    np.testing.assert_allclose(layout.level_spans, [1000, 800])
    np.testing.assert_allclose(layout.level_starts, [0, 1000])
    first = layout.curves[0]
    values = result.levels[0].regions[0].history_policy_change
    np.testing.assert_allclose(first.episodes, [200, 400, 600, 800, 1000])
    np.testing.assert_allclose(first.value[:3], np.median(values[:3], axis=1))
    np.testing.assert_allclose(first.value[3:], values[3:, 1])  # only run 1 still learning
    np.testing.assert_allclose(first.low[:3], values[:3].min(axis=1))
    np.testing.assert_allclose(first.high[:3], values[:3].max(axis=1))
    # level 2, ROI 1: runs stop after 4 and 2 pauses
    second = layout.curves[1]
    np.testing.assert_allclose(second.episodes, 1000 + np.array([200, 400, 600, 800]))


def test_history_with_no_valid_pause_draws(tmp_path):
    result = make_result(2, 2)
    roi = result.levels[1].regions[1]
    roi.history_episodes[:] = -1
    roi.history_success[:] = np.nan
    roi.history_policy_change[:] = np.nan
    layout = plots.history_curves(result, "success")
    assert layout.curves[2].episodes.size == 0
    plots.draw_success(result, tmp_path / "s.png")
    check_png(tmp_path / "s.png")


# ----------------------------------------------------------------------------- policy colours


def quadrant_q(grid: Grid, n_runs: int, by_quadrant: dict[tuple[bool, bool], int]) -> np.ndarray:
    """Random action values whose argmax is ``by_quadrant[(x >= 50, y >= 50)]``."""
    rng = np.random.default_rng(7)
    vertices = grid.vertices()
    q = rng.uniform(0.0, 1.0, size=(n_runs, grid.size, 4))
    for k, (x, y) in enumerate(vertices):
        q[:, k, by_quadrant[(bool(x >= 50), bool(y >= 50))]] = 2.0
    return q


QUADRANTS = {(False, False): 0, (False, True): 2, (True, False): 1, (True, True): 3}
CENTRES = {(False, False): (25, 25), (False, True): (25, 75), (True, False): (75, 25),
           (True, True): (75, 75)}


def one_level_quadrant_result(n_runs: int = 2) -> Result:
    rng = np.random.default_rng(1)
    grid = Grid.make((0, 0), (100, 100), (25, 25))
    record = region(1, 0, None, (0, 0), (100, 100), (25, 25), [3] * n_runs, rng,
                    q=quadrant_q(grid, n_runs, QUADRANTS))
    return synthetic([LevelRecord(1, (25.0, 25.0), 4.0, [record])], n_runs)


def test_greedy_actions_marks_ties():
    q = np.array([[0.0, 1.0, 0.5, 0.2], [0.0, 0.0, 0.0, 0.0], [3.0, 3.0, 1.0, 0.0]])
    np.testing.assert_array_equal(plots.greedy_actions(q), [1, plots.NO_PREFERENCE, 0])


def test_policy_image_uses_table_xl_colours():
    result = one_level_quadrant_result()
    image, extent = plots.policy_image(result, pixels=200)
    assert image.shape == (200, 200, 4)
    assert extent == (-12.5, 112.5, -12.5, 112.5)
    expected = {tuple(to_rgba(c)) for c in TABLE_XL.values()}
    assert {tuple(c) for c in np.unique(image.reshape(-1, 4), axis=0)} == expected
    for quadrant, (x, y) in CENTRES.items():
        col = int((x - extent[0]) / (extent[1] - extent[0]) * 200)
        row = int((y - extent[2]) / (extent[3] - extent[2]) * 200)  # row 0 at the lowest y
        assert tuple(image[row, col]) == to_rgba(TABLE_XL[QUADRANTS[quadrant]])


def test_policy_image_finer_regions_overwrite_coarser():
    result = make_result(3, 2)
    roi = result.levels[1].regions[1]  # [75, 100] x [25, 75]
    roi.q[:] = 0.0
    roi.q[:, :, 2] = 1.0  # -h y: yellow
    finest = result.levels[2].regions[0]  # [70, 90]^2, drawn over level-2 ROI 1
    finest.q[:] = 0.0
    finest.q[:, :, 1] = 1.0  # +h x: cyan
    coarse = result.levels[0].regions[0]
    coarse.q[:] = 0.0
    coarse.q[:, :, 0] = 1.0  # -h x: blue
    image, extent = plots.policy_image(result, pixels=250)  # 0.5 per pixel

    def at(x, y):
        return tuple(image[int((y - extent[2]) / 0.5), int((x - extent[0]) / 0.5)])

    assert at(20, 20) == to_rgba("blue")
    assert at(95, 40) == to_rgba("yellow")
    assert at(80, 80) == to_rgba("cyan")


def test_policy_figure_pixels_use_table_xl_colours():
    result = one_level_quadrant_result()
    figure = plots.policy_figure(result)
    figure.canvas.draw()
    pixels = np.asarray(figure.canvas.buffer_rgba())
    height = pixels.shape[0]
    ax = figure.axes[0]
    for quadrant, centre in CENTRES.items():
        px, py = ax.transData.transform(centre)
        # sample a few pixels around the cell centre (display y counts up from the bottom)
        for dx, dy in [(0, 0), (4, 3), (-3, -4)]:
            colour = pixels[int(round(height - py)) + dy, int(round(px)) + dx]
            expected = np.round(255 * np.asarray(to_rgba(TABLE_XL[QUADRANTS[quadrant]])))
            np.testing.assert_array_equal(colour, expected)


def test_policy_legend_names_actions():
    result = one_level_quadrant_result()
    assert plots.action_labels(result) == ["-h x", "+h x", "-h y", "+h y"]
    figure = plots.policy_figure(result)
    legend = figure.axes[0].get_legend()
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts[:4] == ["-h x", "+h x", "-h y", "+h y"]
    faces = [tuple(h.get_facecolor()) for h in legend.legend_handles[:4]]
    assert faces == [to_rgba(TABLE_XL[a]) for a in range(4)]


# ------------------------------------------------------------------------------------ thermal


@pytest.fixture(scope="module")
def thermal_problem():
    from mgap_jax.runs import driver

    return driver.build_problem(config_module.from_dict({"problem": {"name": "thermal"}}))


def test_updraft_field_of_a_thermal_result(tmp_path, thermal_problem):
    rng = np.random.default_rng(5)
    problem = thermal_problem
    centre = np.asarray(problem.field.centres)[0]
    lo = np.clip(np.floor(centre / 50) * 50 - 50, 0, 900)
    levels = [
        LevelRecord(1, (50.0, 50.0), 4.0, [
            region(1, 0, None, (0, 0), (1000, 1000), (50, 50), [3, 2], rng)]),
        LevelRecord(2, (10.0, 10.0), 2.0, [
            region(2, 0, 0, lo, lo + 100, (10, 10), [2, 2], rng, goal_centre=lo + 50)]),
    ]
    result = synthetic(levels, 2, name="thermal")
    result.problem.update(problem.describe())
    assert plots.figure_names(result, problem)[-1] == "updraft_field.png"
    plots.draw_updraft_field(result, tmp_path / "updraft_field.png", problem)
    picture = check_png(tmp_path / "updraft_field.png")
    # the diverging map shows both sink (blue) and updraft (red) somewhere
    rgb = picture[..., :3]
    assert np.any((rgb[..., 0] > 0.6) & (rgb[..., 2] < 0.4))
    assert np.any((rgb[..., 2] > 0.6) & (rgb[..., 0] < 0.4))
    assert plots.field_height(result) == 300.0


def test_field_height_of_a_three_dimensional_result():
    rng = np.random.default_rng(2)
    grid = ((0, 0, 100), (1000, 1000, 1000), (100, 100, 100))
    levels = [LevelRecord(1, (100.0,) * 3, 4.0, [region(1, 0, None, *grid, [2], rng)])]
    result = synthetic(levels, 1, name="thermal", ndim=3)
    assert plots.field_height(result) == 300.0
    grid = ((0, 0, 400), (1000, 1000, 1000), (100, 100, 100))
    levels = [LevelRecord(1, (100.0,) * 3, 4.0, [region(1, 0, None, *grid, [2], rng)])]
    assert plots.field_height(synthetic(levels, 1, name="thermal", ndim=3)) == 700.0


def test_updraft_field_of_a_three_dimensional_thermal_result(tmp_path, thermal_problem):
    from mgap_jax.runs import driver

    table = {"name": "thermal", "dims": 3}
    problem = driver.build_problem(config_module.from_dict({"problem": table}))
    rng = np.random.default_rng(4)
    levels = [
        LevelRecord(1, (100.0,) * 3, 4.0, [
            region(1, 0, None, (0, 0, 100), (1000, 1000, 1000), (100,) * 3, [2, 3], rng)]),
        LevelRecord(2, (50.0,) * 3, 2.0, [
            region(2, 0, 0, (400, 400, 200), (700, 700, 500), (50,) * 3, [2, 1], rng)]),
    ]
    result = synthetic(levels, 2, name="thermal", ndim=3, table=table)
    result.problem.update(problem.describe())
    names = plots.draw_all(result, tmp_path, problem, strict=True)
    assert names == ["success.png", "policy_change.png", "visits.png", "updraft_field.png"]
    for name in names:
        check_png(tmp_path / name)
