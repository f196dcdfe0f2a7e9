"""Figures of a run (Lampton 2009, SPEC 5 and 6.4), written as PNG files into a run directory.

:func:`draw_all` writes every figure that applies to a :class:`~mgap_jax.runs.records.Result`:

- ``success.png``: Monte-Carlo success against cumulative episodes, the levels one after another
  with their boundaries dashed (Fig. 64, 68); one curve per region; with several runs the median
  over runs and a min-max band.
- ``policy_change.png``: the same for the policy change, with the stopping threshold.
- ``value.png``, ``policy.png`` (2-D problems): ``V(s) = max_a Q(s, a)`` and the greedy action of
  run 0 on the multi-resolution representation (finer regions drawn over coarser ones), the
  policy in the colours of Table XL.
- ``visits.png``: the visited vertices of run 0 by level, with the region boxes (Fig. 67); the
  x-y projection for problems of three or more dimensions.
- ``updraft_field.png`` (thermal problems): the vertical velocity of the field with the updraft
  centres and the region boxes.
- ``airfoil_episode.png`` (airfoil problems): the initial and final shapes and the state and
  coefficient progression of a greedy episode of the final controller (Fig. 30-31, 46-47).
- ``wing_episode.png`` (wing problems): the same with the initial and final planforms.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never through
``pyplot``, so that drawing needs no display and leaves no global figure state behind.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib.patheffects as path_effects
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap, TwoSlopeNorm, to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import MaxNLocator

from mgap_jax.core import controller
from mgap_jax.core.grids import Grid
from mgap_jax.envs import naca, wing

DPI = 120

#: Colours of the greedy actions of a 2-D problem (Table XL): action ``2 i`` is ``-h`` along
#: axis ``i``, ``2 i + 1`` is ``+h``.
ACTION_COLOURS = ("blue", "cyan", "yellow", "red")
#: Colour of vertices whose action values are all equal (no greedy preference, e.g. never updated).
TIE_COLOUR = "lightgrey"
#: Code of a vertex without a greedy preference in :func:`greedy_actions`.
NO_PREFERENCE = -1

_LEVEL_LINESTYLES = ("-", "--", ":", "-.")
_LEVEL_MARKERS = ("o", "s", "^", "D", "v")
_HALO = [path_effects.withStroke(linewidth=2.6, foreground="white")]


# ------------------------------------------------------------------------------------ helpers


def new_figure(size: tuple[float, float] = (8.0, 4.8)) -> Figure:
    """A figure of ``size`` inches on the Agg canvas (no display, no global pyplot state)."""
    figure = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure: Figure, path: str | Path) -> Path:
    """Write ``figure`` as a PNG at ``path`` (parents created) and release it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI, format="png")
    figure.clear()
    return path


def _ndim(result) -> int:
    return result.levels[0].regions[0].grid.ndim


def _axis_label(result, axis: int) -> str:
    names = result.problem.get("state_names") or []
    units = result.problem.get("state_units") or []
    name = names[axis] if axis < len(names) else f"x{axis + 1}"
    unit = units[axis] if axis < len(units) else ""
    return f"{name} ({unit})" if unit else str(name)


def _state_name(result, axis: int) -> str:
    names = result.problem.get("state_names") or []
    return str(names[axis]) if axis < len(names) else f"x{axis + 1}"


def _title(result, text: str) -> str:
    return f"{result.config.name}: {text}" if getattr(result.config, "name", "") else text


def _regions_in_order(result) -> list:
    """Every region, coarsest level first (the drawing order: finer regions on top)."""
    return [region for level in sorted(result.levels, key=lambda lv: lv.level)
            for region in level.regions]


def _leaf_regions(result) -> list:
    """Regions that no region of the next level refines (where the finest pseudo-goals are)."""
    by_level = {level.level: level for level in result.levels}
    leaves = []
    for level in result.levels:
        finer = by_level.get(level.level + 1)
        refined = {r.parent for r in finer.regions} if finer is not None else set()
        leaves.extend(r for r in level.regions if r.index not in refined)
    return leaves


def _cell_edges(grid: Grid, axis: int) -> np.ndarray:
    """Edges of the cells centred on the vertices along ``axis``."""
    values = grid.axis_values(axis)
    half = 0.5 * grid.spacing[axis]
    return np.concatenate([values - half, [values[-1] + half]])


def _cell_extent(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    half = 0.5 * np.asarray(grid.spacing)
    return np.asarray(grid.lower) - half, np.asarray(grid.upper) + half


def _as_pauses(values) -> np.ndarray:
    """A history as ``(P, B)`` floats (a ``(P,)`` history is one run)."""
    array = np.asarray(values, dtype=np.float64)
    return array.reshape(array.shape[0], -1) if array.ndim != 2 else array


def _set_aspect(result, ax, lower: Sequence[float], upper: Sequence[float]) -> None:
    """Equal scales when both axes have the same unit and comparable ranges."""
    units = result.problem.get("state_units") or []
    spans = np.subtract(upper[:2], lower[:2])
    same_unit = len(units) >= 2 and units[0] == units[1]
    if same_unit and spans.min() > 0 and spans.max() / spans.min() <= 5:
        ax.set_aspect("equal")


def _draw_boxes(ax, regions, *, min_level: int = 2) -> list:
    """Outline the x-y boxes of the regions of level >= ``min_level``; returns legend handles."""
    levels = sorted({r.level for r in regions if r.level >= min_level})
    for region in regions:
        if region.level < min_level:
            continue
        style = _LEVEL_LINESTYLES[(region.level - 2) % len(_LEVEL_LINESTYLES)]
        lo, hi = region.grid.lower, region.grid.upper
        ax.add_patch(
            Rectangle(
                (lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, edgecolor="black",
                linestyle=style, linewidth=1.3, zorder=20, path_effects=_HALO,
            )
        )
    return [
        Line2D([], [], color="black", linestyle=_LEVEL_LINESTYLES[(j - 2) % 4], linewidth=1.3,
               label=f"level {j} ROI")
        for j in levels
    ]


# ---------------------------------------------------------------------- success, policy change


@dataclass
class Curve:
    """One region's history on the cumulative episode axis."""

    label: str
    level: int
    episodes: np.ndarray  # (n,) cumulative episodes at the pauses
    value: np.ndarray  # (n,) run 0, or the median over runs
    low: np.ndarray | None = None  # (n,) minimum over runs (several runs only)
    high: np.ndarray | None = None  # (n,) maximum over runs


@dataclass
class HistoryCurves:
    """The curves of one history and the level layout of the episode axis."""

    curves: list[Curve]
    level_numbers: list[int]
    level_starts: np.ndarray  # (M,) cumulative episodes where each level starts
    level_spans: np.ndarray  # (M,) episodes each level takes on the axis
    n_runs: int


def level_spans(result) -> np.ndarray:
    """``(M, B)`` episodes of each level per run: the maximum over the level's regions."""
    n_runs = result.n_runs
    spans = np.zeros((len(result.levels), n_runs))
    for i, level in enumerate(result.levels):
        for region in level.regions:
            reached = np.zeros(n_runs)
            episodes = np.asarray(region.episodes, dtype=np.float64).reshape(-1)[:n_runs]
            reached[: episodes.size] = episodes
            history = _as_pauses(region.history_episodes)[:, :n_runs]
            if history.size:
                top = np.max(np.where(history >= 0, history, 0), axis=0)
                reached[: top.size] = np.maximum(reached[: top.size], top)
            spans[i] = np.maximum(spans[i], reached)
    return spans


def history_curves(result, key: str) -> HistoryCurves:
    """The curves of ``history_<key>`` (``"success"`` or ``"policy_change"``), as fractions.

    Levels follow one another on the episode axis: level ``j`` starts where level ``j - 1``
    ended, and a level takes as many episodes as its longest region. One run draws that run's
    curves; several runs draw, at each pause, the median over the runs still learning there with
    the min-max band, and lay the levels out by the longest run so that no curve runs into the
    next level.
    """
    n_runs = result.n_runs
    spans_by_run = level_spans(result)
    spans = spans_by_run[:, 0] if n_runs == 1 else spans_by_run.max(axis=1)
    starts = np.concatenate([[0.0], np.cumsum(spans)[:-1]]) if len(spans) else np.zeros(0)
    curves = []
    for i, level in enumerate(result.levels):
        for region in level.regions:
            episodes = _as_pauses(region.history_episodes)[:, :n_runs]
            values = _as_pauses(getattr(region, f"history_{key}"))[:, :n_runs]
            valid = (episodes >= 0) & np.isfinite(values)
            episodes = np.where(valid, episodes, np.nan)
            values = np.where(valid, values, np.nan)
            keep = valid.any(axis=1)
            if len(level.regions) == 1 and level.level == 1:
                label = "L1"
            else:
                label = f"L{level.level} ROI {region.index + 1}"
            if n_runs == 1:
                curve = Curve(label, level.level, starts[i] + episodes[keep, 0], values[keep, 0])
            else:
                e, v = episodes[keep], values[keep]
                curve = Curve(
                    label, level.level, starts[i] + _nan_reduce(np.nanmedian, e),
                    _nan_reduce(np.nanmedian, v), _nan_reduce(np.nanmin, v),
                    _nan_reduce(np.nanmax, v),
                )
            curves.append(curve)
    return HistoryCurves(
        curves=curves,
        level_numbers=[level.level for level in result.levels],
        level_starts=starts,
        level_spans=spans,
        n_runs=n_runs,
    )


def _nan_reduce(function: Callable, values: np.ndarray) -> np.ndarray:
    if values.shape[0] == 0:
        return np.zeros(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return function(values, axis=1)


def _draw_history(result, path, key: str, quantity: str, threshold: tuple[float, str] | None):
    layout = history_curves(result, key)
    figure = new_figure((8.6, 4.8))
    ax = figure.add_subplot()
    for n, curve in enumerate(layout.curves):
        colour = f"C{n % 10}"
        marker = _LEVEL_MARKERS[(curve.level - 1) % len(_LEVEL_MARKERS)]
        if curve.low is not None and curve.episodes.size:
            ax.fill_between(curve.episodes, 100 * curve.low, 100 * curve.high, color=colour,
                            alpha=0.18, linewidth=0)
        ax.plot(curve.episodes, 100 * curve.value, color=colour, marker=marker, markersize=3,
                linewidth=1.4, label=curve.label)
    total = float(layout.level_starts[-1] + layout.level_spans[-1]) if layout.curves else 1.0
    total = max(total, 1.0)
    for start, number in zip(layout.level_starts, layout.level_numbers, strict=True):
        if number != layout.level_numbers[0]:
            ax.axvline(start, color="0.35", linestyle="--", linewidth=1.0)
        ax.text(start, 1.01, f" level {number}", transform=ax.get_xaxis_transform(),
                ha="left", va="bottom", fontsize=9, color="0.2")
    if threshold is not None:
        level_value, label = threshold
        ax.axhline(100 * level_value, color="0.1", linestyle=":", linewidth=1.2, label=label)
    if not layout.curves:
        ax.text(0.5, 0.5, "no pauses recorded", transform=ax.transAxes, ha="center")
    ax.set_xlim(0, total * 1.01)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("cumulative episodes (levels in order)")
    ax.set_ylabel(f"{quantity} (%)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    if layout.n_runs == 1:
        what = f"{quantity} against episodes (run 0, seed {result.seeds[0]})"
    else:
        what = (f"{quantity} against episodes: median of {layout.n_runs} runs\n"
                "(over the runs still learning at each pause; band: min-max; "
                "levels laid out by the longest run)")
    ax.set_title(_title(result, what), fontsize=10, pad=16)
    return save_figure(figure, path)


def draw_success(result, path: str | Path) -> Path:
    """``success.png``: Monte-Carlo success (%) against cumulative episodes (Fig. 64, 68)."""
    threshold = (result.config.pc.min_success,
                 f"criterion {100 * result.config.pc.min_success:g} %")
    return _draw_history(result, path, "success", "Monte-Carlo success", threshold)


def draw_policy_change(result, path: str | Path) -> Path:
    """``policy_change.png``: policy change (%) against cumulative episodes, with the threshold."""
    threshold = (result.config.pc.max_policy_change,
                 f"threshold {100 * result.config.pc.max_policy_change:g} %")
    return _draw_history(result, path, "policy_change", "policy change", threshold)


# ------------------------------------------------------------------------------ value, policy


def greedy_actions(q: np.ndarray) -> np.ndarray:
    """``argmax_a Q(s, a)`` per vertex, :data:`NO_PREFERENCE` where all values are equal."""
    q = np.asarray(q)
    best = np.argmax(q, axis=-1)
    flat = np.all(q == q.max(axis=-1, keepdims=True), axis=-1)
    return np.where(flat, NO_PREFERENCE, best)


def action_labels(result) -> list[str]:
    """``-h x``, ``+h x``, ``-h y``, ... in action order."""
    return [f"{'-+'[a % 2]}h {_state_name(result, a // 2)}" for a in range(2 * _ndim(result))]


def _action_palette(n_actions: int) -> list:
    """RGBA per code ``-1 .. n_actions - 1`` (the first entry is the no-preference colour)."""
    colours = list(ACTION_COLOURS) if n_actions == 4 else [f"C{a % 10}" for a in range(n_actions)]
    return [to_rgba(TIE_COLOUR)] + [to_rgba(c) for c in colours]


def _region_q(region, run: int) -> np.ndarray:
    return np.asarray(region.q)[run]


def _mesh(ax, region, values, **kwargs):
    grid = region.grid
    image = np.asarray(values).reshape(grid.shape).T  # rows along the second state variable
    return ax.pcolormesh(_cell_edges(grid, 0), _cell_edges(grid, 1), image, shading="flat",
                         antialiased=False, edgecolors="none", **kwargs)


def _map_frame(result, ax, regions, run: int) -> list:
    """Pseudo-goals, ROI boxes, labels and limits of a value or policy map; legend handles."""
    handles = []
    goals = [r.grid.vertices()[np.asarray(r.goal, bool)] for r in _leaf_regions(result)]
    goals = np.concatenate(goals) if goals else np.zeros((0, 2))
    if len(goals):
        ax.scatter(goals[:, 0], goals[:, 1], s=7, color="black", edgecolors="white",
                   linewidths=0.4, zorder=15)
        handles.append(Line2D([], [], color="black", marker="o", markersize=3.5, linestyle="",
                              markeredgecolor="white", label="pseudo-goals (finest level)"))
    handles += _draw_boxes(ax, regions)
    lower, upper = _cell_extent(result.levels[0].regions[0].grid)
    for region in result.levels[0].regions[1:]:
        lo, hi = _cell_extent(region.grid)
        lower, upper = np.minimum(lower, lo), np.maximum(upper, hi)
    ax.set_xlim(lower[0], upper[0])
    ax.set_ylim(lower[1], upper[1])
    _set_aspect(result, ax, lower, upper)
    ax.set_xlabel(_axis_label(result, 0))
    ax.set_ylabel(_axis_label(result, 1))
    return handles


def _runs_note(result, run: int) -> str:
    return f"run {run}" + (f" of {result.n_runs}" if result.n_runs > 1 else "")


def value_figure(result, run: int = 0) -> Figure:
    """The value map ``V(s) = max_a Q(s, a)`` of a 2-D result, finer regions over coarser."""
    _require_2d(result, "value map")
    regions = _regions_in_order(result)
    values = [np.max(_region_q(r, run), axis=-1) for r in regions]
    finite = np.concatenate([v[np.isfinite(v)] for v in values] or [np.zeros(1)])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    figure = new_figure((7.4, 6.0))
    ax = figure.add_subplot()
    mesh = None
    for z, (region, v) in enumerate(zip(regions, values, strict=True)):
        mesh = _mesh(ax, region, v, cmap="viridis", vmin=vmin, vmax=vmax, zorder=1 + 0.01 * z)
    figure.colorbar(mesh, ax=ax, label=r"$V(s) = \max_a Q(s, a)$", shrink=0.85)
    handles = _map_frame(result, ax, regions, run)
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncols=3,
                  fontsize=8, frameon=False)
    ax.set_title(_title(result, f"Value function, multi-resolution ({_runs_note(result, run)})"),
                 fontsize=10)
    return figure


def policy_figure(result, run: int = 0) -> Figure:
    """The greedy-policy map of a 2-D result in the colours of Table XL, finer over coarser."""
    _require_2d(result, "policy map")
    regions = _regions_in_order(result)
    n_actions = regions[0].grid.n_actions
    palette = _action_palette(n_actions)
    cmap = ListedColormap(palette)
    norm = BoundaryNorm(np.arange(-1.5, n_actions), cmap.N)
    figure = new_figure((7.0, 6.2))
    ax = figure.add_subplot()
    any_tie = False
    for z, region in enumerate(regions):
        actions = greedy_actions(_region_q(region, run))
        any_tie |= bool(np.any(actions == NO_PREFERENCE))
        _mesh(ax, region, actions, cmap=cmap, norm=norm, zorder=1 + 0.01 * z)
    handles = [Patch(facecolor=palette[a + 1], edgecolor="0.3", label=label)
               for a, label in enumerate(action_labels(result))]
    if any_tie:
        handles.append(Patch(facecolor=palette[0], edgecolor="0.3", label="no preference"))
    handles += _map_frame(result, ax, regions, run)
    # two rows, filled by column: the actions of one axis share a column
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.12),
              ncols=(len(handles) + 1) // 2, fontsize=8, frameon=False)
    ax.set_title(_title(result, rf"Greedy policy $\arg\max_a Q(s, a)$ ({_runs_note(result, run)})"),
                 fontsize=10)
    return figure


def policy_image(result, run: int = 0, pixels: int = 400) -> tuple[np.ndarray, tuple]:
    """The policy map as an RGBA raster, independent of any axes layout.

    Returns ``(image, extent)``: ``image`` ``(pixels, pixels, 4)`` floats with row 0 at the lowest
    second state variable (``imshow(..., origin="lower")``) and ``extent``
    ``(x_min, x_max, y_min, y_max)`` of the level-1 cells. A pixel takes the greedy action of the
    nearest vertex of the finest region whose cells cover its centre, as :func:`policy_figure`
    draws it.
    """
    _require_2d(result, "policy image")
    regions = _regions_in_order(result)
    lower, upper = _cell_extent(result.levels[0].regions[0].grid)
    step = (upper - lower) / pixels
    xs = lower[0] + (np.arange(pixels) + 0.5) * step[0]
    ys = lower[1] + (np.arange(pixels) + 0.5) * step[1]
    gx, gy = np.meshgrid(xs, ys)  # (rows: y, columns: x)
    points = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    codes = np.full(points.shape[0], NO_PREFERENCE)
    covered = np.zeros(points.shape[0], bool)
    for region in regions:
        lo, hi = _cell_extent(region.grid)
        inside = np.all((points >= lo) & (points < hi), axis=-1)
        actions = greedy_actions(_region_q(region, run))
        codes[inside] = actions[region.grid.nearest_index(points[inside])]
        covered |= inside
    palette = np.asarray(_action_palette(regions[0].grid.n_actions))
    image = palette[codes + 1]
    image[~covered] = (1.0, 1.0, 1.0, 0.0)
    extent = (float(lower[0]), float(upper[0]), float(lower[1]), float(upper[1]))
    return image.reshape(pixels, pixels, 4), extent


def _require_2d(result, what: str) -> None:
    if _ndim(result) != 2:
        raise ValueError(f"{what}: drawn for 2-D problems only, this one has {_ndim(result)} "
                         "state variables")


def draw_value(result, path: str | Path, run: int = 0) -> Path:
    """``value.png`` of a 2-D result."""
    return save_figure(value_figure(result, run), path)


def draw_policy(result, path: str | Path, run: int = 0) -> Path:
    """``policy.png`` of a 2-D result."""
    return save_figure(policy_figure(result, run), path)


def draw_value_and_policy(result, path: str | Path, run: int = 0) -> list[Path]:
    """``value.png`` and ``policy.png`` of a 2-D result into the directory ``path``."""
    directory = Path(path)
    return [draw_value(result, directory / "value.png", run),
            draw_policy(result, directory / "policy.png", run)]


# ------------------------------------------------------------------------------------- visits


def _level_colour(level: int) -> str:
    return f"C{(level - 1) % 10}"


def draw_visits(result, path: str | Path, run: int = 0) -> Path:
    """``visits.png``: vertices with visits of run ``run`` by level, and every region's box."""
    ndim = _ndim(result)
    if ndim < 2:
        raise ValueError("visits map: drawn for problems of two or more state variables")
    figure = new_figure((7.2, 6.2))
    ax = figure.add_subplot()
    handles = []
    for level in sorted(result.levels, key=lambda lv: lv.level):
        points = [r.grid.vertices()[np.asarray(r.visits)[run] > 0][:, :2] for r in level.regions]
        points = np.unique(np.concatenate(points), axis=0) if points else np.zeros((0, 2))
        colour = _level_colour(level.level)
        size = max(16.0 / 3.0 ** (level.level - 1), 1.0)
        ax.scatter(points[:, 0], points[:, 1], s=size, color=colour, linewidths=0, alpha=0.8,
                   zorder=2 + level.level)
        handles.append(Line2D([], [], color=colour, marker="o", linestyle="",
                              markersize=max(np.sqrt(size), 2.5),
                              label=f"level {level.level}: {len(points)} visited"))
        for region in level.regions:
            lo, hi = region.grid.lower, region.grid.upper
            ax.add_patch(
                Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False,
                          edgecolor=colour, linewidth=1.6, zorder=10 + level.level)
            )
        boxes = "region" if level.level == 1 else f"ROIs ({len(level.regions)})"
        handles.append(Patch(fill=False, edgecolor=colour, linewidth=1.6,
                             label=f"level {level.level} {boxes}"))
    lower = np.asarray(result.problem.get("lower", result.levels[0].regions[0].grid.lower))[:2]
    upper = np.asarray(result.problem.get("upper", result.levels[0].regions[0].grid.upper))[:2]
    margin = 0.02 * (upper - lower)
    ax.set_xlim(lower[0] - margin[0], upper[0] + margin[0])
    ax.set_ylim(lower[1] - margin[1], upper[1] + margin[1])
    _set_aspect(result, ax, lower, upper)
    ax.set_xlabel(_axis_label(result, 0))
    ax.set_ylabel(_axis_label(result, 1))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.1),
              ncols=max(len(result.levels), 1), fontsize=8, frameon=False)
    where = f" (x-y projection of {ndim}-D)" if ndim > 2 else ""
    ax.set_title(_title(result, f"Visited states and regions{where} ({_runs_note(result, run)})"),
                 fontsize=10)
    return save_figure(figure, path)


# ------------------------------------------------------------------------------ updraft field


def field_height(result) -> float:
    """The height of the updraft-field figure: the flight height (2-D), or the level-1 z vertex
    nearest 300 m (3-D; nearest the middle height when 300 m is outside the z range)."""
    if _ndim(result) == 2:
        return float(result.problem.get("height", result.config.problem.get("height", 300.0)))
    heights = result.levels[0].regions[0].grid.axis_values(2)
    target = 300.0 if heights[0] <= 300.0 <= heights[-1] else 0.5 * (heights[0] + heights[-1])
    return float(heights[np.argmin(np.abs(heights - target))])


def _velocity_levels(low: float, high: float) -> np.ndarray:
    """Contour levels at round values: a few below zero (the sink), finer ones above."""
    levels = []
    if low < 0:
        levels.append(MaxNLocator(nbins=4).tick_values(low, min(high, 0.0)))
    if high > 0:
        levels.append(MaxNLocator(nbins=20).tick_values(max(low, 0.0), high))
    levels = np.unique(np.round(np.concatenate(levels), 12))
    return levels if len(levels) >= 2 else np.array([low, high])


def draw_updraft_field(result, path: str | Path, problem, resolution: int = 201) -> Path:
    """``updraft_field.png``: the vertical velocity ``w`` over x-y with centres and ROI boxes;
    ``problem`` is the thermal problem the result was learned on."""
    ndim = _ndim(result)
    lower = np.asarray(result.problem.get("lower", problem.lower), dtype=np.float64)
    upper = np.asarray(result.problem.get("upper", problem.upper), dtype=np.float64)
    xs = np.linspace(lower[0], upper[0], resolution)
    ys = np.linspace(lower[1], upper[1], resolution)
    gx, gy = np.meshgrid(xs, ys)
    points = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    height = field_height(result)
    if ndim >= 3:
        points = np.concatenate([points, np.full((points.shape[0], 1), height)], axis=-1)
    w = np.asarray(problem.features(points)["metric"], dtype=np.float64).reshape(gx.shape)

    figure = new_figure((7.4, 6.2))
    ax = figure.add_subplot()
    low, high = float(np.nanmin(w)), float(np.nanmax(w))
    if high - low > 1e-12:
        levels = _velocity_levels(low, high)
        norm = TwoSlopeNorm(vcenter=0.0, vmin=min(levels[0], -1e-3), vmax=max(levels[-1], 1e-3))
        filled = ax.contourf(gx, gy, w, levels=levels, cmap="RdBu_r", norm=norm, extend="neither")
    else:
        filled = ax.pcolormesh(gx, gy, w, cmap="RdBu_r", shading="auto")
    figure.colorbar(filled, ax=ax, label="vertical velocity w (m/s)", shrink=0.85)
    field = result.problem.get("field") or {}
    centres = field.get("centres")
    if centres is None and hasattr(problem, "field"):
        centres = np.asarray(problem.field.centres)
    centres = np.asarray(centres if centres is not None else np.zeros((0, 2)), dtype=np.float64)
    handles = []
    if centres.size:
        ax.scatter(centres[:, 0], centres[:, 1], marker="+", s=70, color="black", linewidths=1.4,
                   zorder=25)
        handles.append(Line2D([], [], color="black", marker="+", linestyle="", markersize=8,
                              label=f"updraft centres ({len(centres)})"))
    handles += _draw_boxes(ax, _regions_in_order(result))
    ax.set_xlim(lower[0], upper[0])
    ax.set_ylim(lower[1], upper[1])
    _set_aspect(result, ax, lower, upper)
    ax.set_xlabel(_axis_label(result, 0))
    ax.set_ylabel(_axis_label(result, 1))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.1), ncols=3,
                  fontsize=8, frameon=False)
    ax.set_title(_title(result, f"Updraft field at z = {height:g} m"), fontsize=10)
    return save_figure(figure, path)


# ----------------------------------------------------------------------------------- draw_all


def greedy_episode(result, problem, run: int = 0):
    """A greedy episode of the final controller from the level-1 start farthest from the goal
    (in the primary metric): ``(problem, points (T + 1, N), coefficients along it, success)``."""
    first = result.levels[0].regions[0]
    vertices = first.grid.vertices()
    metric = np.asarray(problem.features(vertices)["metric"])
    candidates = np.flatnonzero(~first.goal)
    start = vertices[candidates[np.argmax(np.abs(metric[candidates] - problem.goal.value))]]
    source = "approximation" if all(r.q_approx is not None for r in result.regions) else "table"
    control = controller.Controller.from_result(result, source=source)
    points, success = control.path(start, run=run)
    return problem, points, problem.coefficients(points), success


def _episode_figure(result, problem, points, coefficients, success, run: int):
    """The frame of a greedy episode: a shape panel (returned, for the caller to draw), the
    state progression and the primary metric against the goal band of the last level."""
    n_states = points.shape[1]
    figure = new_figure((3.2 * (n_states + 3), 4.2))
    axes = figure.subplots(1, n_states + 2, width_ratios=[2.2] + [1.0] * (n_states + 1))
    steps = np.arange(len(points))
    for i, name in enumerate(problem.state_names):
        ax = axes[1 + i]
        ax.plot(steps, points[:, i], marker=".", color=f"C{i}")
        ax.set_xlabel("decision step")
        ax.set_ylabel(f"{name} ({problem.state_units[i]})")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax = axes[-1]
    name = problem.metric_name
    ax.plot(steps, coefficients[name], marker=".", color="k")
    final_range = problem.goal_range(len(result.levels), result.config.aag.gf)
    if problem.goal.kind == "band":
        ax.axhspan(problem.goal.value - final_range, problem.goal.value + final_range,
                   color="tab:green", alpha=0.3, label=f"goal +- {final_range:g}")
    else:
        ax.axhline(problem.goal.value, color="tab:green", label="goal limit")
    ax.set_xlabel("decision step")
    ax.set_ylabel(name)
    ax.legend(loc="best", fontsize="small")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    figure.suptitle(f"greedy episode of run {run}: {'reaches' if success else 'misses'} the goal "
                    f"in {len(points) - 1} steps")
    return figure, axes[0]


def airfoil_episode_figure(result, problem, run: int = 0) -> Figure:
    """The airfoil's initial and final shapes and the state and coefficient progression of a
    greedy episode (Fig. 30-31, 46-47)."""
    problem, points, coefficients, success = greedy_episode(result, problem, run)
    figure, ax = _episode_figure(result, problem, points, coefficients, success, run)
    params = problem.parameters(points[[0, -1]])
    shapes = np.asarray(naca.coordinates(params["thickness"], params["camber"],
                                         params["location"], n_panels=120))
    for shape, style, label in ((shapes[0], "--", "initial"), (shapes[1], "-", "final")):
        text = naca.designation(*(float(params[k][0 if label == "initial" else 1])
                                  for k in ("thickness", "camber", "location")))
        ax.plot(shape[:, 0], shape[:, 1], style, color="k" if label == "final" else "grey",
                label=f"{label}: {text}")
    ax.set_aspect("equal")
    ax.set_xlabel("x/c")
    ax.set_title("shape")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.3), fontsize="small")
    return figure


def wing_episode_figure(result, problem, run: int = 0) -> Figure:
    """The wing's initial and final planforms (top view, root leading edge at the origin) and
    the state and CL/CD progression of a greedy episode."""
    problem, points, coefficients, success = greedy_episode(result, problem, run)
    figure, ax = _episode_figure(result, problem, points, coefficients, success, run)
    params = problem.parameters(points[[0, -1]])
    for k, (style, label) in enumerate((("--", "initial"), ("-", "final"))):
        span, root_chord, tip_chord, sweep = (float(params[s][k]) for s in wing.STATES)
        outline = wing.planform(span, root_chord, tip_chord, sweep)
        text = f"span {span:g} m, chords {root_chord:g} / {tip_chord:g} m, sweep {sweep:g} deg"
        ax.plot(outline[:, 0], outline[:, 1], style, color="k" if k else "grey",
                label=f"{label}: {text}")
    ax.invert_yaxis()  # x downstream, drawn downwards as a planform
    ax.set_aspect("equal")
    ax.set_xlabel("y (m)")
    ax.set_ylabel("x (m)")
    ax.set_title("planform (span, chords, sweep)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), fontsize="small")
    return figure


def draw_airfoil_episode(result, path: str | Path, problem) -> Path:
    """``airfoil_episode.png``: :func:`airfoil_episode_figure`."""
    return save_figure(airfoil_episode_figure(result, problem), path)


def draw_wing_episode(result, path: str | Path, problem) -> Path:
    """``wing_episode.png``: :func:`wing_episode_figure`."""
    return save_figure(wing_episode_figure(result, problem), path)


def q_evolution_figure(result, run: int = 0, action: int | None = None) -> Figure:
    """Fig. 28, 32, 36: the level-1 action values of one action (by default ``+h`` along the
    last state, an increase in camber for the airfoil) as surfaces at the episode counts of
    ``run.q_snapshots``."""
    _require_2d(result, "the action-value surfaces")
    region = result.levels[0].regions[0]
    if region.q_snapshots is None:
        raise ValueError("run.q_snapshots: the run kept no action-value snapshots")
    counts = list(region.snapshot_episodes)
    action = 2 * (_ndim(result) - 1) + 1 if action is None else action
    grid = region.grid
    x = grid.lower[0] + grid.spacing[0] * np.arange(grid.shape[0])
    y = grid.lower[1] + grid.spacing[1] * np.arange(grid.shape[1])
    xx, yy = np.meshgrid(x, y, indexing="ij")
    columns = 2 if len(counts) == 4 else min(len(counts), 3)
    rows = -(-len(counts) // columns)
    figure = new_figure((4.6 * columns, 3.9 * rows))
    values = region.q_snapshots[:, run, :, action]
    finite = values[np.isfinite(values)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    for i, count in enumerate(counts):
        ax = figure.add_subplot(rows, columns, i + 1, projection="3d")
        surface = values[i].reshape(grid.shape)
        ax.plot_surface(xx, yy, surface, cmap="viridis", vmin=low, vmax=high, linewidth=0,
                        antialiased=False, rstride=1, cstride=1)
        ax.set_zlim(low, high if high > low else low + 1.0)
        ax.set_title(f"{count} episodes", fontsize=9)
        ax.set_xlabel(_state_name(result, 0), fontsize=8)
        ax.set_ylabel(_state_name(result, 1), fontsize=8)
        ax.tick_params(labelsize=7)
    label = action_labels(result)[action]
    note = _runs_note(result, run)
    figure.suptitle(_title(result, f"Q(s, {label}) as learning goes on ({note})"))
    return figure


def draw_q_evolution(result, path: str | Path, run: int = 0) -> Path:
    return save_figure(q_evolution_figure(result, run), path)


#: The figures every run may have: ``name -> draw(result, path)``.
GENERIC_FIGURES: dict[str, Callable] = {
    "success.png": draw_success,
    "policy_change.png": draw_policy_change,
    "value.png": draw_value,
    "policy.png": draw_policy,
    "visits.png": draw_visits,
    "q_evolution.png": draw_q_evolution,
}

#: The drawers of the figures a problem names in its ``figures`` attribute (its hook):
#: ``name -> draw(result, path, problem)``.
PROBLEM_FIGURES: dict[str, Callable] = {
    "updraft_field.png": draw_updraft_field,
    "airfoil_episode.png": draw_airfoil_episode,
    "wing_episode.png": draw_wing_episode,
}


def section_figure(nodes: np.ndarray, cp: np.ndarray, values: dict, title: str = "") -> Figure:
    """One section: its panels (top) and -Cp at the panel midpoints on both surfaces."""
    nodes = np.asarray(nodes)
    mid = 0.5 * (nodes[1:] + nodes[:-1])
    half = len(mid) // 2  # the lower surface first (trailing edge to leading edge)
    figure = new_figure((7.5, 6.0))
    top, bottom = figure.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    bottom.plot(nodes[:, 0], nodes[:, 1], "k-", lw=1)
    bottom.fill(nodes[:, 0], nodes[:, 1], color="0.85")
    bottom.set_aspect("equal")
    bottom.set_xlabel("x / c")
    bottom.set_ylabel("z / c")
    top.plot(mid[half:, 0], -np.asarray(cp)[half:], "-", color="tab:red", lw=1.3, label="upper")
    top.plot(mid[:half, 0], -np.asarray(cp)[:half], "-", color="tab:blue", lw=1.3,
             label="lower")
    top.axhline(0.0, color="0.5", lw=0.6)
    top.set_ylabel("-Cp")
    top.grid(alpha=0.3)
    top.legend(loc="upper right", fontsize=8)
    top.set_title(f"{title}\ncl {values['cl']:.4f}, cd {values['cd']:.5f}, "
                  f"cm_le {values['cm_le']:.4f}, cm_c4 {values['cm_c4']:.4f}", fontsize=10)
    return figure


def draw_section(nodes, cp, values: dict, path: str | Path, title: str = "") -> Path:
    return save_figure(section_figure(nodes, cp, values, title), path)


def figure_names(result, problem) -> list[str]:
    """The file names of the figures that apply to ``result`` of ``problem``, in drawing order:
    the generic ones its dimension allows, then the problem's own (``problem.figures``)."""
    ndim = _ndim(result)
    names = ["success.png", "policy_change.png"]
    if ndim == 2:
        names += ["value.png", "policy.png"]
        if result.levels[0].regions[0].q_snapshots is not None:
            names.append("q_evolution.png")
    if ndim >= 2:
        names.append("visits.png")
    unknown = [n for n in problem.figures if n not in PROBLEM_FIGURES]
    if unknown:
        raise ValueError(f"{type(problem).__name__}.figures: no drawer for {unknown} (known: "
                         f"{sorted(PROBLEM_FIGURES)})")
    return names + list(problem.figures)


def draw_all(result, directory: str | Path, problem, *, strict: bool = False) -> list[str]:
    """Write every figure that applies to ``result`` of ``problem`` (the problem it was learned
    on, which the caller builds) into ``directory``; returns the names written.

    A figure that fails is skipped with a warning (the run's tables are worth more than one
    picture) unless ``strict``, which raises.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name in figure_names(result, problem):
        try:
            if name in PROBLEM_FIGURES:
                PROBLEM_FIGURES[name](result, directory / name, problem)
            else:
                GENERIC_FIGURES[name](result, directory / name)
        except Exception as error:
            if strict:
                raise
            warnings.warn(f"figure {name} was not drawn: {type(error).__name__}: {error}",
                          RuntimeWarning, stacklevel=2)
            continue
        written.append(name)
    return written
