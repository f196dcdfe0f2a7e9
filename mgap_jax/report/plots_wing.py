"""The figure of one wing's panel solution (:mod:`mgap_jax.envs.panel3d`), written as a PNG.

:func:`draw_wing` draws, side by side, the planform view of the upper surface (both halves, the
image of the solved half mirrored across ``y = 0``) with every panel coloured by its pressure
coefficient and a colour bar, and the spanwise load ``c cl / c_ref`` against ``y`` from the panel
pressures and from the wake circulation (Kutta-Joukowski). Drawn on a
:class:`matplotlib.figure.Figure` with the Agg canvas (:func:`mgap_jax.report.plots.new_figure`),
never
through ``pyplot``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.collections import PolyCollection

from mgap_jax.envs import wingmesh
from mgap_jax.report.plots import new_figure, save_figure

__all__ = ["draw_wing"]


def draw_wing(result, path: str | Path, *, span: float, root_chord: float, tip_chord: float,
              sweep_deg: float, root=(12.0, 2.0, 0.4), tip=(12.0, 2.0, 0.4),
              dihedral_deg: float = 0.0, twist_deg: float = 0.0, n_chord: int = 20,
              n_span: int = 10, span_spacing: str = "full-cosine",
              title: str | None = None) -> Path:
    """Write the figure of one configuration's panel solution to ``path`` (PNG); returns it.

    ``result`` is the :class:`panel3d.Coefficients` of that one configuration, computed with
    ``with_cp=True`` (``cp`` of shape ``(n_span, 2 n_chord)``); the keywords are the inputs it
    was computed from (as :func:`panel3d.coefficients` takes them), from which the panels are
    rebuilt for drawing. ``title`` replaces the default title (the coefficients).
    """
    if result.cp is None:
        raise ValueError("result: expected a solution with cp (with_cp=True)")
    cp = np.asarray(result.cp, np.float64)
    if cp.shape != (n_span, 2 * n_chord):
        raise ValueError(f"result: expected cp of one configuration, shape {(n_span, 2 * n_chord)}"
                         f" for n_chord={n_chord}, n_span={n_span}, got {cp.shape}")
    mesh = wingmesh.mesh(np.float64(span), root_chord, tip_chord, sweep_deg, root=tuple(root),
                         tip=tuple(tip), dihedral_deg=dihedral_deg, twist_deg=twist_deg,
                         n_chord=n_chord, n_span=n_span, span_spacing=span_spacing)
    corners = np.asarray(mesh.corners)[:2 * n_chord * n_span].reshape(n_span, 2 * n_chord, 4, 3)
    upper = corners[:, n_chord:]  # the upper surface, leading edge to trailing edge
    planform = upper[..., [1, 0]].reshape(-1, 4, 2)  # (y, x) of the corners
    image = planform * np.array([-1.0, 1.0])
    values = cp[:, n_chord:].reshape(-1)

    figure = new_figure((12.0, 5.0))
    left, right = figure.subplots(1, 2, width_ratios=(1.4, 1.0))
    panels = PolyCollection(np.concatenate([planform, image]), array=np.tile(values, 2),
                            cmap="viridis", edgecolors="0.3", linewidths=0.3)
    left.add_collection(panels)
    left.autoscale_view()
    left.invert_yaxis()  # x downstream, drawn downwards as a planform
    left.set_aspect("equal")
    left.set_xlabel("y (m)")
    left.set_ylabel("x (m)")
    left.set_title("upper surface, planform view")
    figure.colorbar(panels, ax=left, label="Cp", shrink=0.8)

    y = np.asarray(result.y, np.float64)
    both = np.concatenate([-y[::-1], y])
    for load, style, label in ((result.span_load, "o-", "pressures"),
                               (result.span_load_kj, "s--", "circulation (2 Gamma / c_ref)")):
        load = np.asarray(load, np.float64)
        right.plot(both, np.concatenate([load[::-1], load]), style, ms=3, lw=1.2, label=label)
    right.axhline(0.0, color="0.5", lw=0.6)
    right.set_xlabel("y (m)")
    right.set_ylabel("c cl / c_ref")
    right.set_title("spanwise load")
    right.grid(alpha=0.3)
    right.legend(loc="lower center", fontsize="small")

    if title is None:
        title = (f"span {span:g} m, chords {root_chord:g} / {tip_chord:g} m, sweep "
                 f"{sweep_deg:g} deg: CL {float(result.CL):.4f}, CDi {float(result.CDi):.5f}, "
                 f"CL/CDi {float(result.CL_CD):.2f}, Cm {float(result.Cm):.4f}")
    figure.suptitle(title, fontsize=10)
    return save_figure(figure, path)
