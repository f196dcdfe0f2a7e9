"""The figure of a least-squares fit the GA chose (``mgap fit --plot``, the Ch. IV cases of the
reproduction): the data with the fit and the GA's history (Fig. 7-12 style)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mgap_jax.core.approximation import Approximation


def draw_fit(approximation: Approximation, x, y, path: str | Path, title: str = "") -> Path:
    """The data with the fit (1-D: curve; 2-D: contours) and the GA history (Fig. 7-12 style)."""
    x = np.asarray(x)
    x = x[:, None] if x.ndim == 1 else x
    figure = Figure(figsize=(11, 4.2), dpi=120)
    data_axes, history_axes = figure.subplots(1, 2)
    if x.shape[1] == 1:
        order = np.argsort(x[:, 0])
        dense = np.linspace(x[:, 0].min(), x[:, 0].max(), 400)
        data_axes.plot(x[order, 0], y[order], ".", ms=3, label="data")
        data_axes.plot(dense, approximation.predict(dense[:, None]), "-", label="fit")
        data_axes.set_xlabel("x")
        data_axes.set_ylabel("y")
        data_axes.legend()
    elif x.shape[1] == 2:
        a = np.linspace(x[:, 0].min(), x[:, 0].max(), 120)
        b = np.linspace(x[:, 1].min(), x[:, 1].max(), 120)
        grid = np.stack(np.meshgrid(a, b, indexing="xy"), axis=-1).reshape(-1, 2)
        values = approximation.predict(grid).reshape(b.size, a.size)
        contours = data_axes.contourf(a, b, values, levels=24, cmap="viridis")
        data_axes.scatter(x[:, 0], x[:, 1], c=y, s=4, cmap="viridis", edgecolors="k",
                          linewidths=0.1)
        figure.colorbar(contours, ax=data_axes, label="fit")
        data_axes.set_xlabel("x1")
        data_axes.set_ylabel("x2")
    else:
        predicted = approximation.predict(x)
        data_axes.plot(y, predicted, ".", ms=3)
        data_axes.set_xlabel("data")
        data_axes.set_ylabel("fit")
    data_axes.set_title(f"{approximation.genome}: {approximation.describe()}", fontsize=9)

    generations = np.arange(approximation.best_history.size)
    history_axes.semilogy(generations, approximation.best_history, label="best fitness")
    history_axes.semilogy(generations, approximation.mean_history, label="mean fitness")
    history_axes.set_xlabel("generation")
    history_axes.set_ylabel("fitness (leave-one-out MSE)" if approximation.fitness_kind == "press"
                            else "fitness (MSE)")
    distance_axes = history_axes.twinx()
    distance_axes.plot(generations, approximation.distance_history, "k:", label="average distance")
    distance_axes.set_ylabel("average distance between individuals (bits)")
    lines = history_axes.get_lines() + distance_axes.get_lines()
    history_axes.legend(lines, [line.get_label() for line in lines], fontsize=8)
    history_axes.set_title(
        f"GA: fitness {approximation.fitness:.3g} ({approximation.fitness_kind}) after "
        f"{approximation.generations} generations; error on the data "
        f"{approximation.training_mse:.3g}, left out {approximation.held_out_mse:.3g}",
        fontsize=9,
    )
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path)
    return path
