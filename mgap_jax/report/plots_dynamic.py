"""Figures of quantized dynamic problems (the inverted pendulum, Lampton 2009, Fig. 17-23).

- :func:`time_history`: ``theta``, ``theta_d``, ``x``, ``x_d`` and the force against time
  (Fig. 18, 19, 22, 23 a);
- :func:`phase_diagram`: ``theta`` against ``theta_d`` with the goal bands of Table XII and a red
  dot at the origin, the ideal goal (Fig. 18-23 b);
- :func:`value_policy_maps`: ``V(s) = max_a Q(s, a)`` and the greedy policy over
  ``(theta, theta_d)``, finer levels drawn over coarser ones inside their outer regions
  (Fig. 17, 21); the policy in the colours of Table X: ``-F`` blue, ``+F`` red.

Each function takes arrays and a path, writes a PNG and returns the path. Figures are drawn on
:class:`matplotlib.figure.Figure` objects with the Agg canvas, never through ``pyplot``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from mgap_jax.core import quantized
from mgap_jax.report.plots import new_figure, save_figure

#: Table X: the colour of a negative and of a positive force.
NEGATIVE_COLOUR, POSITIVE_COLOUR = "blue", "red"
#: Vertices never visited (no learned preference).
UNVISITED_COLOUR = "lightgrey"
_BAND_STYLES = ("--", "-.", ":", (0, (5, 1, 1, 1)))



def time_history(
    path: str | Path, time, theta, theta_dot, x, x_dot, force, level=None, title: str = ""
) -> Path:
    """The time history of one simulation (Fig. 18 a).

    Args:
      path: the PNG to write.
      time: ``(T + 1,)`` seconds.
      theta, theta_dot: ``(T + 1,)`` deg and deg/s.
      x, x_dot: ``(T + 1,)`` m and m/s.
      force: ``(T,)`` N, held over each interval (drawn as steps).
      level: ``(T,)`` the level used (shaded behind the force), optional.
      title: the figure title.

    Returns:
      ``path``.
    """
    time = np.asarray(time)
    force = np.asarray(force, np.float64)
    figure = new_figure((8.0, 9.0))
    axes = figure.subplots(5, 1, sharex=True)
    series = [
        (theta, "theta (deg)"),
        (theta_dot, "theta_dot (deg/s)"),
        (x, "x (m)"),
        (x_dot, "x_dot (m/s)"),
    ]
    for ax, (values, label) in zip(axes[:4], series, strict=True):
        ax.plot(time, np.asarray(values), linewidth=0.9)
        ax.set_ylabel(label)
        ax.axhline(0.0, color="0.6", linewidth=0.5)
        ax.grid(alpha=0.3)
    ax = axes[4]
    ax.step(time[:-1], force, where="post", linewidth=0.8, color="black")
    ax.set_ylabel("force (N)")
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.3)
    if level is not None:
        level = np.asarray(level)
        twin = ax.twinx()
        twin.step(time[:-1], level, where="post", color="tab:orange", linewidth=0.7, alpha=0.7)
        twin.set_ylabel("level", color="tab:orange")
        twin.set_yticks(np.unique(level[level > 0]) if np.any(level > 0) else [1])
    if title:
        figure.suptitle(title)
    return save_figure(figure, path)


def phase_diagram(
    path: str | Path,
    theta,
    theta_dot,
    bands: Sequence[tuple[float, float]] = (),
    goal_angle: float | None = None,
    title: str = "",
) -> Path:
    """The phase diagram ``theta`` against ``theta_d`` of one simulation (Fig. 18 b).

    Args:
      path: the PNG to write.
      theta, theta_dot: ``(T + 1,)`` deg and deg/s.
      bands: goal bands ``(s, w)`` of Table XII, ``|theta_d + s theta| <= w``, drawn as pairs of
        lines.
      goal_angle: the Case-1 goal ``|theta| <= goal_angle`` (deg), drawn as vertical lines.
      title: the figure title.

    Returns:
      ``path``.
    """
    theta, theta_dot = np.asarray(theta), np.asarray(theta_dot)
    figure = new_figure((6.4, 5.2))
    ax = figure.subplots()
    ax.plot(theta, theta_dot, linewidth=0.8, color="tab:blue", label="trajectory")
    ax.plot(theta[:1], theta_dot[:1], "o", color="tab:blue", markersize=4, label="start")
    finite = np.isfinite(theta) & np.isfinite(theta_dot)
    span_theta = max(np.max(np.abs(theta[finite]), initial=0.0) * 1.2, 0.05)
    span_rate = max(np.max(np.abs(theta_dot[finite]), initial=0.0) * 1.2, 0.05)
    grid = np.linspace(-span_theta, span_theta, 2)
    for j, (slope, width) in enumerate(bands):
        style = _BAND_STYLES[j % len(_BAND_STYLES)]
        for sign in (-1.0, 1.0):
            ax.plot(
                grid,
                -slope * grid + sign * width,
                linestyle=style,
                color="0.35",
                linewidth=0.8,
                label=f"band {j + 1}" if sign < 0 else None,
            )
    if goal_angle is not None:
        for sign in (-1.0, 1.0):
            ax.axvline(
                sign * goal_angle,
                linestyle="--",
                color="0.35",
                linewidth=0.8,
                label="goal |theta|" if sign < 0 else None,
            )
        span_theta = max(span_theta, 1.2 * goal_angle)
    ax.plot([0.0], [0.0], "o", color="red", markersize=5, zorder=5, label="goal (0, 0)")
    ax.set_xlim(-span_theta, span_theta)
    ax.set_ylim(-span_rate, span_rate)
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("theta_dot (deg/s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)
    return save_figure(figure, path)


class MapLayer(NamedTuple):
    """One level of a value or policy map over two learning coordinates.

    Attributes:
      axis0, axis1: ``(n_0,)`` and ``(n_1,)`` vertex coordinates (theta deg, theta_d deg/s).
      value: ``(n_0, n_1)`` ``max_a Q`` (NaN where not drawn).
      action: ``(n_0, n_1)`` the greedy action's value (a force; NaN where never visited).
      inside: ``(n_0, n_1)`` bool, where the layer is drawn (its outer region).
    """

    axis0: np.ndarray
    axis1: np.ndarray
    value: np.ndarray
    action: np.ndarray
    inside: np.ndarray


def layers_from_result(
    problem: quantized.QuantizedProblem, result: quantized.QuantizedResult, run: int = 0
) -> list[MapLayer]:
    """The map layers of run ``run``: every level inside its outer region (level 1 everywhere
    on its grid)."""
    layers = []
    for j, (grid, value, action, _) in enumerate(quantized.greedy_maps(problem, result, run)):
        inside = np.ones(grid.shape, bool)
        if j > 0:
            inside = problem.levels[j].outer.contains(grid.vertices()).reshape(grid.shape)
        layers.append(MapLayer(grid.axis_values(0), grid.axis_values(1), value, action, inside))
    return layers


def _extent(layer: MapLayer) -> list[float]:
    def edges(values):
        half = 0.5 * (values[1] - values[0]) if values.size > 1 else 0.5
        return values[0] - half, values[-1] + half

    (a0, b0), (a1, b1) = edges(layer.axis0), edges(layer.axis1)
    return [a0, b0, a1, b1]


def value_policy_maps(
    path: str | Path,
    layers: Sequence[MapLayer],
    labels: tuple[str, str] = ("theta (deg)", "theta_dot (deg/s)"),
    limits: tuple[tuple[float, float], tuple[float, float]] | None = None,
    title: str = "",
) -> Path:
    """The value function (a) and the greedy policy (b) of Fig. 17 and 21.

    Layers are drawn in order (coarsest first), each only where ``inside`` and, on finer
    levels, where visited (elsewhere the coarser level shows through); the policy shows negative
    forces blue and positive forces red (Table X), level-1 vertices never visited grey.

    Args:
      path: the PNG to write.
      layers: :class:`MapLayer` per level (:func:`layers_from_result`).
      labels: axis labels.
      limits: ``((theta_min, theta_max), (rate_min, rate_max))``; by default the first layer's.
      title: the figure title.

    Returns:
      ``path``.
    """
    figure = new_figure((12.0, 5.0))
    value_ax, policy_ax = figure.subplots(1, 2)
    finite = [layer.value[layer.inside & np.isfinite(layer.value)] for layer in layers]
    values = np.concatenate(finite) if finite else np.zeros(0)
    low, high = (values.min(), values.max()) if values.size else (0.0, 1.0)
    policy_colours = ListedColormap([UNVISITED_COLOUR, NEGATIVE_COLOUR, POSITIVE_COLOUR])
    image = None
    for index, layer in enumerate(layers):
        # imshow draws axis 0 of the array vertically: transpose so theta runs horizontally.
        value = np.where(layer.inside, layer.value, np.nan).T
        image = value_ax.imshow(
            value,
            origin="lower",
            extent=_extent(layer),
            aspect="auto",
            interpolation="nearest",
            cmap="viridis",
            vmin=low,
            vmax=high,
        )
        # Vertices a finer level never visited let the coarser level show through.
        unvisited = 0 if index == 0 else -1
        code = np.where(np.isnan(layer.action), unvisited, np.where(layer.action < 0, 1, 2))
        code = np.where(layer.inside, code, -1).astype(np.float64)
        code[code < 0] = np.nan
        policy_ax.imshow(
            code.T,
            origin="lower",
            extent=_extent(layer),
            aspect="auto",
            interpolation="nearest",
            cmap=policy_colours,
            vmin=-0.5,
            vmax=2.5,
        )
    if image is not None:
        figure.colorbar(image, ax=value_ax, label="V = max_a Q")
    for ax, name in ((value_ax, "(a) value function"), (policy_ax, "(b) greedy policy")):
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_title(name)
        ax.plot([0.0], [0.0], "o", color="white" if ax is value_ax else "black", markersize=3)
        if limits is not None:
            ax.set_xlim(*limits[0])
            ax.set_ylim(*limits[1])
        elif layers:
            extent = _extent(layers[0])
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
    policy_ax.legend(
        handles=[
            Patch(color=NEGATIVE_COLOUR, label="-F"),
            Patch(color=POSITIVE_COLOUR, label="+F"),
            Patch(color=UNVISITED_COLOUR, label="not visited"),
        ],
        loc="upper right",
        fontsize="small",
    )
    if title:
        figure.suptitle(title)
    return save_figure(figure, path)


def trajectory_figures(
    directory: str | Path,
    trajectory: quantized.Trajectory,
    run: int = 0,
    bands: Sequence[tuple[float, float]] = (),
    goal_angle: float | None = None,
    prefix: str = "pendulum",
    title: str = "",
) -> list[Path]:
    """The time history and phase diagram of run ``run`` of a pendulum :class:`Trajectory`,
    as ``{prefix}_{seconds}s_history.png`` and ``..._phase.png`` in ``directory``."""
    directory = Path(directory)
    seconds = f"{trajectory.time[-1]:g}s"
    series = trajectory.series
    history = time_history(
        directory / f"{prefix}_{seconds}_history.png",
        trajectory.time,
        series["theta"][run],
        series["theta_dot"][run],
        series["x"][run],
        series["x_dot"][run],
        trajectory.action[run],
        trajectory.level[run],
        title=title,
    )
    phase = phase_diagram(
        directory / f"{prefix}_{seconds}_phase.png",
        series["theta"][run],
        series["theta_dot"][run],
        bands=bands,
        goal_angle=goal_angle,
        title=title,
    )
    return [history, phase]
