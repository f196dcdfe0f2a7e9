"""Wing configurations per second of the batched 3-D source-doublet panel method
(mgap_jax.envs.panel3d) against a baseline that solves one configuration at a time with NumPy.

Usage: ``python benchmarks/panel3d.py [--quick] [--devices N]``; writes
``benchmarks/results/panel3d.json`` (atomically) and prints a short table.

Workload: the morphing wing's level-1 grid (SPEC-ENVS Sec. 6.3, Tables XXXII-XXXIV), span 5-12 m
step 1 (8) x root chord 2-4 m step 0.5 (5) x tip chord 0.5-2 m step 0.5 (4) x leading-edge
sweep 0-25 deg step 5 (6) = 960 configurations, NACA 2412 root and tip, no twist, no dihedral,
alpha = 3 deg, the default mesh (20 chordwise panels per surface, 10 strips clustered at root
and tip: 420 panels on the half wing). ``--quick`` takes every fourth configuration (240) and
fewer repetitions.

Ours: one ``panel3d.coefficients`` call over the grid (chunks of 32 configurations), float32,
without ``cp``, with its default solver (GMRES preconditioned by the strip blocks) and its
default devices (every local device; the script sets ``--xla_force_host_platform_device_count``
to the core count unless ``XLA_FLAGS`` already sets it, ``--devices 1`` keeps one). The same
call on one device (``ours_single_device``) and with ``solver="direct"`` (one LAPACK LU per
configuration, one device: ``ours_direct``) are timed in the same run. The first call includes
compilation (``first_call_seconds``); the rates are medians of the repetitions. Each repetition
times ours, then the baseline, then our other variants, so that the shared machine's changing
load reaches both sides of the ratio alike (``ratio_per_repetition``). ``peak_rss_mb`` is the
process's peak resident memory after our side has run and before the baseline starts. The
profile (``profile``) times the matrix build and the two solvers on one chunk.

Baseline: :func:`reference_solve`, the same method written independently in NumPy for one
configuration at a time (float64; the panels' influences by broadcasting over (collocation
point, panel) pairs, ``numpy.linalg.solve``, the differences, the pressure forces and the
Trefftz plane), on a random subset of the grid; its rate is scaled to the grid.
``max_abs_CL_difference`` compares our float32 grid with it on the subset. Because the cores are
shared with other work, the JSON also has the rates per CPU second (process user + system time,
all threads: ``configs_per_cpu_second``, ``ratio_per_cpu_second``), which the other work's load
changes least. The test suite
(tests/test_panel3d.py) imports :func:`reference_solve` from this file.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

if __name__ == "__main__":  # before JAX, NumPy and SciPy start (not when a test imports this)
    from _devices import force_cpu_devices

    force_cpu_devices()  # one CPU device per core, so that the chunks can use every core
    # one OpenBLAS thread for the one-at-a-time solves: its threads made LAPACK up to 50 times
    # slower while the shared cores were busy
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mgap_jax.envs import panel3d, wingmesh  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "panel3d.json"
N_CHORD, N_SPAN = 20, 10
SPACING = "full-cosine"
ALPHA_DEG = 3.0
SECTION = (12.0, 2.0, 0.4)  # NACA 2412
CHUNK = 32
TARGETS = dict(configs_per_second=100.0, ratio=10.0, peak_rss_mb=4096.0, panels=400)
NOTES = (
    "CPU only (no accelerator was lent to this task); 2 cores shared with other work, so "
    "rates vary between repetitions (ratio_per_repetition) and the two devices rarely had two"
    " free cores (ours.cpu_per_wall). Per configuration on one device (420 panels, float32; "
    "profile): the matrix build, 2 x 420 x 420 (collocation point, panel) pairs for the panel"
    " and its image, each a solid angle (one atan2 of the two triangles' van "
    "Oosterom-Strackee fractions), a source integral (four logs) and the chordwise moment "
    "from the same logs, plus the edge formula for the same-strip pairs and the "
    "reconstruction's column updates, about 6.7 ms; GMRES with the strip blocks as "
    "preconditioner about 0.8 ms where the LU (LAPACK sgetrf, which cannot run on two CPU "
    "devices at once) takes 1.6 ms; differences, forces and the Trefftz plane about 0.3 ms. "
    "The baseline spends most of its ~175 ms in the same pair arithmetic in float64 NumPy "
    "(one pass over (420, 420, 4, 3) arrays per operation). max_abs_CL_difference is float32 "
    "against float64: the chordwise reconstruction's moments raised it from 3e-5 to 2e-4.")


# --------------------------------------------------------------------------- the NumPy reference


def _section(thickness: float, camber: float, location: float, n_chord: int) -> np.ndarray:
    """NACA 4-digit section with a closed trailing edge, chord 1: ``(2 n_chord + 1, 2)`` points
    from the trailing edge along the lower surface to the leading edge and back."""
    x = 0.5 * (1.0 - np.cos(np.pi * np.arange(n_chord + 1) / n_chord))
    half = 0.05 * thickness * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2
                               + 0.2843 * x**3 - 0.1036 * x**4)
    mm = camber / 100.0
    if mm == 0.0:
        line = slope = np.zeros_like(x)
    else:
        p = location
        line = np.where(x <= p, mm / p**2 * (2 * p * x - x**2),
                        mm / (1 - p) ** 2 * (1 - 2 * p + 2 * p * x - x**2))
        slope = np.where(x <= p, 2 * mm / p**2 * (p - x), 2 * mm / (1 - p) ** 2 * (p - x))
    angle = np.arctan(slope)
    upper = np.stack([x - half * np.sin(angle), line + half * np.cos(angle)], axis=1)
    lower = np.stack([x + half * np.sin(angle), line - half * np.cos(angle)], axis=1)
    return np.concatenate([lower[::-1], upper[1:]])


def _stations(t: np.ndarray, spacing: str) -> np.ndarray:
    """Spanwise station ``eta`` at the spacing's parameter ``t`` (:mod:`wingmesh`)."""
    if spacing == "cosine":
        return np.sin(0.5 * np.pi * t)
    if spacing == "full-cosine":
        return 0.5 * (1.0 - np.cos(np.pi * t))
    return np.asarray(t, dtype=np.float64)


def reference_nodes(span: float, root_chord: float, tip_chord: float, sweep_deg: float,
                    root=SECTION, tip=SECTION, dihedral_deg: float = 0.0, twist_deg: float = 0.0,
                    n_chord: int = N_CHORD, n_span: int = N_SPAN,
                    span_spacing: str = SPACING) -> np.ndarray:
    """The half-wing node grid ``(n_span + 1, 2 n_chord + 1, 3)`` of :mod:`wingmesh`'s
    conventions (spanwise stations, sections interpolated, twist about the quarter chord)."""
    eta = _stations(np.arange(n_span + 1) / n_span, span_spacing)
    eta[0], eta[-1] = 0.0, 1.0
    (tr, mr, pr), (tt, mt, pt) = root, tip
    pr, pt = (pt if mr == 0.0 else pr), (pr if mt == 0.0 else pt)
    stations = []
    for e in eta:
        xz = _section(tr + (tt - tr) * e, mr + (mt - mr) * e, pr + (pt - pr) * e, n_chord)
        theta = math.radians(twist_deg) * e
        dx, dz = xz[:, 0] - 0.25, xz[:, 1]
        x = 0.25 + dx * math.cos(theta) + dz * math.sin(theta)
        z = -dx * math.sin(theta) + dz * math.cos(theta)
        chord = root_chord + (tip_chord - root_chord) * e
        y = 0.5 * span * e
        stations.append(np.stack([y * math.tan(math.radians(sweep_deg)) + chord * x,
                                  np.full_like(x, y),
                                  y * math.tan(math.radians(dihedral_deg)) + chord * z], axis=1))
    return np.array(stations)


def _corners(nodes: np.ndarray) -> np.ndarray:
    """Surface panels strip by strip, then the tip cap, ``(N, 4, 3)``."""
    n = (nodes.shape[1] - 1) // 2
    surface = np.stack([nodes[:-1, :-1], nodes[:-1, 1:], nodes[1:, 1:], nodes[1:, :-1]], axis=2)
    tip = nodes[-1]
    lower, upper = tip[n::-1], tip[n:]
    cap = np.stack([lower[:-1], upper[:-1], upper[1:], lower[1:]], axis=1)
    return np.concatenate([surface.reshape(-1, 4, 3), cap])


def _influence(points: np.ndarray, corners: np.ndarray, anchors: np.ndarray | None = None,
               duals: np.ndarray | None = None):
    """Unit doublet and source potentials ``(M, N)`` of flat-ish panels at points ``(M, 3)``,
    and with ``anchors`` and ``duals`` ``(N, 3)`` (the panels' collocation points and
    chordwise dual directions) the doublet's chordwise moment ``(M, N)``.

    Doublet: the solid angle of the triangles (1, 2, 3) and (1, 3, 4) (van Oosterom & Strackee,
    one arctan2 each) over 4 pi. Source: Hess & Smith, ``-(1/4 pi) [sum_e s_e ln((r_a + r_b +
    d) / (r_a + r_b - d)) - z Omega]``. Moment: ``(1/4 pi) int (dual . (Q - anchor)) dOmega =
    ((P - anchor) . dual) D + (z / 4 pi) dual . grad_P int dA / r``, the in-plane gradient
    being ``sum_e ln(...) (n x t_e)``."""
    c = corners[None]  # (1, N, 4, 3)
    r = points[:, None, None, :] - c  # (M, N, 4, 3)
    dist = np.linalg.norm(r, axis=-1)
    area_vector = 0.5 * np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 1])
    norm = np.linalg.norm(area_vector, axis=-1, keepdims=True)
    normal = area_vector / np.where(norm > 0, norm, 1.0)

    def triangle(a, b, k):
        top = np.einsum("mnk,mnk->mn", r[..., a, :], np.cross(r[..., b, :], r[..., k, :]))
        bottom = (dist[..., a] * dist[..., b] * dist[..., k]
                  + np.einsum("mnk,mnk->mn", r[..., a, :], r[..., b, :]) * dist[..., k]
                  + np.einsum("mnk,mnk->mn", r[..., a, :], r[..., k, :]) * dist[..., b]
                  + np.einsum("mnk,mnk->mn", r[..., b, :], r[..., k, :]) * dist[..., a])
        return 2.0 * np.arctan2(top, bottom)

    omega = triangle(0, 1, 2) + triangle(0, 2, 3)
    edges = np.roll(corners, -1, axis=1) - corners  # (N, 4, 3)
    length = np.linalg.norm(edges, axis=-1)
    unit = edges / np.where(length > 0, length, 1.0)[..., None]
    inward = np.cross(normal[:, None, :], unit)  # (N, 4, 3)
    distance = np.einsum("mnek,nek->mne", r, inward)
    both = dist + np.roll(dist, -1, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        line = np.where(length > 0, np.log((both + length) / (both - length)), 0.0)
    height = np.einsum("mnk,nk->mn", points[:, None, :] - corners.mean(axis=1)[None], normal)
    source = -(np.sum(distance * line, axis=-1) - height * omega) / (4 * np.pi)
    if anchors is None:
        return omega / (4 * np.pi), source
    slope = np.einsum("mne,ne->mn", line, np.einsum("nek,nk->ne", inward, duals))
    arm = np.einsum("mnk,nk->mn", points[:, None, :] - anchors[None], duals)
    return omega / (4 * np.pi), source, (arm * omega + height * slope) / (4 * np.pi)


def _wake(points: np.ndarray, te: np.ndarray) -> np.ndarray:
    """Semi-infinite wake strips from the trailing-edge segments along +x, ``(M, n_span)``: the
    spherical triangle of the directions to the two ends and to +x."""
    a = points[:, None, :] - te[None, :-1]
    b = points[:, None, :] - te[None, 1:]
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    far = np.array([-1.0, 0.0, 0.0])
    top = np.einsum("mnk,mnk->mn", a, np.cross(far, b))
    bottom = 1.0 + np.einsum("mnk,mnk->mn", a, b) + a @ far + b @ far
    return 2.0 * np.arctan2(top, bottom) / (4 * np.pi)


def _derivative(f, back, front, image, second=False):
    """Differences along a line of points (axis 0; surface distances back/front): second order
    inside; at the ends one-sided, first order or with ``second`` second order, except that
    with ``image`` the first point's neighbour is its image (same value, ``2 back`` away)."""
    h = front[:-1] + back[1:]
    g = np.diff(f, axis=0) / h
    inner = (h[1:] * g[:-1] + h[:-1] * g[1:]) / (h[:-1] + h[1:])
    if image:
        first = 2 * back[0] * g[0] / (2 * back[0] + h[0])
    elif second:
        h1, h2 = h[0], h[0] + h[1]
        first = -(h1 + h2) / (h1 * h2) * f[0] + h2 / (h1 * (h2 - h1)) * f[1] \
            - h1 / (h2 * (h2 - h1)) * f[2]
    else:
        first = g[0]
    if second:
        h1, h2 = h[-1], h[-1] + h[-2]
        last = (h1 + h2) / (h1 * h2) * f[-1] - h2 / (h1 * (h2 - h1)) * f[-2] \
            + h1 / (h2 * (h2 - h1)) * f[-3]
    else:
        last = g[-1]
    return np.concatenate([first[None], inner, last[None]])


def _chordwise_weights(h: np.ndarray) -> list[dict[int, float]]:
    """Per point of a line with spacings ``h``: the derivative's weights by offset."""
    n = len(h) + 1
    rows = []
    for i in range(n):
        if i == 0:
            h1, h2 = h[0], h[0] + h[1]
            rows.append({0: -(h1 + h2) / (h1 * h2), 1: h2 / (h1 * (h2 - h1)),
                         2: -h1 / (h2 * (h2 - h1))})
        elif i == n - 1:
            h1, h2 = h[-1], h[-1] + h[-2]
            rows.append({0: (h1 + h2) / (h1 * h2), -1: -h2 / (h1 * (h2 - h1)),
                         -2: h1 / (h2 * (h2 - h1))})
        else:
            hm, hp = h[i - 1], h[i]
            rows.append({-1: -hp / (hm * (hm + hp)), 0: (hp - hm) / (hm * hp),
                         1: hm / (hp * (hm + hp))})
    return rows


def _trefftz_drag(te: np.ndarray, gamma: np.ndarray, at: np.ndarray | None = None) -> float:
    """``D / rho`` of the piecewise-linear circulation through the points ``at`` of the strips'
    trailing edges (default: their middles; zero at the tips) of the mirrored trace:
    ``-(1/4 pi) sum_kl g_k g_l int_k int_l ln|P - Q|``."""
    yz = te[:, 1:]
    centre = 0.5 * (yz[:-1] + yz[1:]) if at is None else at[:, 1:]
    image = centre[::-1] * [-1.0, 1.0]
    knots = np.concatenate([yz[-1:] * [-1.0, 1.0], image, centre, yz[-1:]])
    values = np.concatenate([[0.0], gamma[::-1], gamma, [0.0]])
    step = np.diff(knots, axis=0)
    length = np.linalg.norm(step, axis=1)
    density = -np.diff(values) / length

    def moment(u):
        u = np.abs(u)
        return np.where(u > 0, 0.5 * u * u * np.log(np.where(u > 0, u, 1.0)) - 0.75 * u * u, 0.0)

    nodes, weights = np.polynomial.legendre.leggauss(6)
    nodes, weights = 0.5 * (nodes + 1), 0.5 * weights
    m = len(length)
    integral = np.empty((m, m))
    for k in range(m):
        pk = knots[k] + nodes[:, None] * step[k]
        for j in range(m):
            if k == j:
                integral[k, j] = 2 * moment(length[k])
            elif abs(k - j) == 1:
                integral[k, j] = (moment(length[k] + length[j]) - moment(length[k])
                                  - moment(length[j]))
            else:
                pj = knots[j] + nodes[:, None] * step[j]
                r = np.linalg.norm(pk[:, None] - pj[None], axis=-1)
                integral[k, j] = length[k] * length[j] * weights @ np.log(r) @ weights
    return -density @ integral @ density / (4 * np.pi)


def reference_solve(span: float, root_chord: float, tip_chord: float, sweep_deg: float,
                    alpha_deg: float = ALPHA_DEG, n_chord: int = N_CHORD, n_span: int = N_SPAN,
                    span_spacing: str = SPACING, **geometry) -> dict[str, float]:
    """One configuration of the half wing with its image, float64, written out in NumPy.

    Returns ``CL``, ``CDi``, ``CD_pressure``, ``CL_CD``, ``Cm`` and ``CL_kj`` (the module
    docstring of :mod:`panel3d` has the method; this is an independent implementation of it).
    """
    nodes = reference_nodes(span, root_chord, tip_chord, sweep_deg, n_chord=n_chord,
                            n_span=n_span, span_spacing=span_spacing, **geometry)
    corners = _corners(nodes)
    strip = 2 * n_chord
    surface = n_span * strip
    n = len(corners)
    j = np.arange(n_span)
    t0, tm, t1 = (_stations((j + k) / n_span, span_spacing) for k in (0.0, 0.5, 1.0))
    fraction = (tm - t0) / (t1 - t0)
    grid = corners[:surface].reshape(n_span, strip, 4, 3)
    c1, c2, c3, c4 = (grid[:, :, k] for k in range(4))
    f = fraction[:, None, None]
    inner, outer = 0.5 * (c1 + c2), 0.5 * (c4 + c3)
    back, front = c1 + f * (c4 - c1), c2 + f * (c3 - c2)
    point = inner + f * (outer - inner)  # (n_span, strip, 3)
    points = np.concatenate([point.reshape(-1, 3), corners[surface:].mean(axis=1)])
    area_vector = 0.5 * np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 1])
    normal = area_vector / np.linalg.norm(area_vector, axis=1, keepdims=True)
    nrm = normal[:surface].reshape(n_span, strip, 3)

    def tangential(v):
        v = v - np.sum(v * nrm, axis=-1, keepdims=True) * nrm
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    def dist(a, b):
        return np.linalg.norm(a - b, axis=-1)

    along, spanwise = tangential(front - back), tangential(outer - inner)
    across = np.cross(spanwise, nrm)
    dual = across / np.sum(across * along, axis=-1, keepdims=True)
    duals = np.concatenate([dual.reshape(-1, 3), np.zeros((n - surface, 3))])
    image = points * [1.0, -1.0, 1.0]
    doublet, source, moment = _influence(points, corners, points, duals)
    np.fill_diagonal(doublet, -0.5)
    image_doublet, image_source, image_moment = _influence(image, corners, points, duals)
    doublet += image_doublet
    source += image_source
    moment += image_moment
    # the chordwise reconstruction: each panel's moment onto its derivative's unknowns
    spacing = dist(point[:, :-1], front[:, :-1]) + dist(back[:, 1:], point[:, 1:])
    weights = [_chordwise_weights(spacing[s]) for s in range(n_span)]
    system = doublet.copy()
    for s in range(n_span):
        for i, row in enumerate(weights[s]):
            p = s * strip + i
            for offset, w in row.items():
                system[:, p + offset] += moment[:, p] * w
    # the wake and the Kutta condition on the reconstructed strengths at the trailing edge
    te = 0.5 * (nodes[:, 0] + nodes[:, -1])
    edge = te[:-1] + fraction[:, None] * (te[1:] - te[:-1])
    kutta = np.zeros((n_span, n))
    for s in range(n_span):
        upper, lower = s * strip + strip - 1, s * strip
        kutta[s, upper] += 1.0
        kutta[s, lower] -= 1.0
        reach_u = (edge[s] - point[s, -1]) @ dual[s, -1]
        reach_l = (edge[s] - point[s, 0]) @ dual[s, 0]
        for offset, w in weights[s][-1].items():
            kutta[s, upper + offset] += reach_u * w
        for offset, w in weights[s][0].items():
            kutta[s, lower + offset] -= reach_l * w
    system += (_wake(points, te) + _wake(image, te)) @ kutta
    alpha = math.radians(alpha_deg)
    q = np.array([math.cos(alpha), 0.0, math.sin(alpha)])
    mu = np.linalg.solve(system, source @ (normal @ q))

    phi = mu[:surface].reshape(n_span, strip) + point @ q  # the total potential
    d_chord = _derivative(phi.T, dist(point, back).T, dist(point, front).T, False).T
    d_span = _derivative(phi, dist(point, inner), dist(point, outer), True)
    other = np.cross(nrm, along)
    b = (d_span - np.sum(spanwise * along, -1) * d_chord) / np.sum(spanwise * other, -1)
    velocity = d_chord[..., None] * along + b[..., None] * other
    cp = 1.0 - np.sum(velocity**2, axis=-1)  # at the collocation points
    mid = grid.mean(axis=2)
    d_cp = _derivative(cp, dist(point, inner), dist(point, outer), True, second=True)
    cp = cp + d_cp * np.sum((mid - point) * spanwise, axis=-1)  # at the centres
    force = -cp[..., None] * area_vector[:surface].reshape(n_span, strip, 3)
    area = 0.5 * span * (root_chord + tip_chord)
    mac = (2 / 3) * (root_chord**2 + root_chord * tip_chord + tip_chord**2) / (
        root_chord + tip_chord)
    fx, fz = 2 * force[..., 0].sum(), 2 * force[..., 2].sum()
    cl = (fz * math.cos(alpha) - fx * math.sin(alpha)) / area
    cd = (fx * math.cos(alpha) + fz * math.sin(alpha)) / area
    cm = 2 * np.sum(mid[..., 2] * force[..., 0] - mid[..., 0] * force[..., 2]) / (area * mac)
    gamma = kutta @ mu
    cdi = 2 * _trefftz_drag(te, gamma, edge) / area
    cl_kj = 4 * np.sum(gamma * np.diff(te[:, 1])) / area
    return dict(CL=cl, CDi=cdi, CD_pressure=cd, CL_CD=cl / cdi, Cm=cm, CL_kj=cl_kj)


# --------------------------------------------------------------------------- the benchmark


def level1_grid() -> tuple[np.ndarray, ...]:
    """Span, root chord, tip chord, sweep of the level-1 grid, ``(8, 5, 4, 6)`` each."""
    axes = (np.arange(5.0, 12.5, 1.0), np.arange(2.0, 4.25, 0.5), np.arange(0.5, 2.25, 0.5),
            np.arange(0.0, 26.0, 5.0))
    return tuple(np.meshgrid(*axes, indexing="ij"))


def ours(inputs, solver: str = "gmres", devices=None) -> panel3d.Coefficients:
    out = panel3d.coefficients(*inputs, root=SECTION, tip=SECTION, alpha_deg=np.float32(ALPHA_DEG),
                               n_chord=N_CHORD, n_span=N_SPAN, chunk=CHUNK, solver=solver,
                               devices=devices)
    jax.block_until_ready(out)
    return out


def timed(call, *args, **kwargs):
    """``(wall seconds, process CPU seconds / wall seconds, result)`` of one call."""
    before = resource.getrusage(resource.RUSAGE_SELF)
    began = time.perf_counter()
    out = call(*args, **kwargs)
    wall = time.perf_counter() - began
    after = resource.getrusage(resource.RUSAGE_SELF)
    return wall, (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime) / wall, out


def time_baseline(subset: np.ndarray) -> tuple[float, float, dict]:
    """Wall and process CPU seconds of ``reference_solve`` over the subset, and its results."""
    began, cpu = time.perf_counter(), time.process_time()
    results = [reference_solve(*row) for row in subset]
    seconds, cpu = time.perf_counter() - began, time.process_time() - cpu
    return seconds, cpu, {k: np.array([r[k] for r in results]) for k in results[0]}


def profile(inputs) -> dict:
    """Milliseconds per configuration of the parts of one chunk (one device)."""
    chunk = [np.asarray(v, np.float32).ravel()[:CHUNK] for v in inputs]
    mesh = wingmesh.mesh(*chunk, n_chord=N_CHORD, n_span=N_SPAN)
    alpha = np.full(CHUNK, math.radians(ALPHA_DEG), np.float32)

    fraction = mesh.collocation

    def build(nodes, alpha):
        corners = wingmesh.panel_corners(nodes, True)
        normal = panel3d._panels(corners).normal
        weights = jax.numpy.cos(alpha)[:, None] * normal[0] + jax.numpy.sin(alpha)[:, None] \
            * normal[2]
        return panel3d._system(nodes, True, weights, fraction)[:2]

    build = jax.jit(build)
    gmres = jax.jit(lambda a, b: panel3d._solve_gmres(a, b, N_SPAN, 2 * N_CHORD))
    lu = jax.jit(lambda a, b: jax.numpy.linalg.solve(a, b[..., None]))
    whole = jax.jit(lambda *v: panel3d._solve_chunk(*v, True, False, "gmres"))

    def per_config(call, *args):
        jax.block_until_ready(call(*args))
        began = time.perf_counter()
        for _ in range(3):
            jax.block_until_ready(call(*args))
        return (time.perf_counter() - began) / 3 / CHUNK * 1e3

    matrix, rhs = build(mesh.nodes, alpha)
    return dict(build_ms=per_config(build, mesh.nodes, alpha),
                gmres_ms=per_config(gmres, matrix, rhs), lu_ms=per_config(lu, matrix, rhs),
                whole_chunk_ms=per_config(whole, mesh.nodes, mesh.area, mesh.chord, alpha,
                                           fraction),
                note="ms per configuration, one device, a chunk of 32, mean of 3 calls")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="every fourth configuration, fewer repetitions")
    parser.add_argument("--repetitions", type=int, default=None)
    parser.add_argument("--subset", type=int, default=None,
                        help="configurations in the baseline's random subset (default 24, "
                             "quick 8)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--devices", type=int, default=None,
                        help="CPU devices for our chunks (default: one per core; read before "
                             "JAX starts, ignored when XLA_FLAGS sets the count)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from qlearning_throughput import machine

    from mgap_jax.atomic import write_json_atomically

    repetitions = args.repetitions or (2 if args.quick else 3)
    subset_size = args.subset or (8 if args.quick else 24)
    if repetitions < 1 or subset_size < 1:
        parser.error("--repetitions and --subset must be positive")
    if jax.config.jax_enable_x64:
        parser.error("run with JAX's default float32 configuration (jax_enable_x64 off)")
    began = time.perf_counter()
    load_before = os.getloadavg()
    grid = level1_grid()
    flat = [v.ravel() for v in grid]
    if args.quick:
        flat = [v[::4] for v in flat]
    inputs = [v.astype(np.float32) for v in flat]
    wingmesh.validate(*inputs, n_chord=N_CHORD, n_span=N_SPAN)
    count = inputs[0].size
    rng = np.random.default_rng(0)
    pick = rng.choice(count, size=min(subset_size, count), replace=False)
    subset = np.stack([v[pick] for v in flat], axis=1)
    devices = jax.local_devices()
    single = devices[:1] if len(devices) > 1 else None

    first = timed(ours, inputs)[0]
    first_single = timed(ours, inputs, devices=single)[0] if single else None
    first_direct = timed(ours, inputs, "direct")[0]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    seconds, cpu, single_s, single_cpu, direct_s, base_s, ratios = [], [], [], [], [], [], []
    base_cpu = []
    for rep in range(repetitions):
        wall, load, result = timed(ours, inputs)
        seconds.append(wall)
        cpu.append(load)
        base_seconds, base_cpu_seconds, reference = time_baseline(subset)
        base_s.append(base_seconds)
        base_cpu.append(base_cpu_seconds)
        if single:
            wall, load, result_single = timed(ours, inputs, devices=single)
            single_s.append(wall)
            single_cpu.append(load)
            assert np.array_equal(np.asarray(result_single.CL), np.asarray(result.CL))
        wall, _, result_direct = timed(ours, inputs, "direct")
        direct_s.append(wall)
        ratios.append((count / seconds[-1]) / (len(subset) / base_s[-1]))
        print(f"repetition {rep + 1}: ours {count / seconds[-1]:.0f} configs/s, baseline "
              f"{len(subset) / base_s[-1]:.1f}, direct {count / direct_s[-1]:.0f}",
              file=sys.stderr)
    rate = count / statistics.median(seconds)
    base_rate = len(subset) / statistics.median(base_s)
    # per CPU second (all threads): what the load of other work on the shared cores changes
    # least; ours uses up to one core per device
    cpu_rate = count / statistics.median([w * c for w, c in zip(seconds, cpu, strict=True)])
    base_cpu_rate = len(subset) / statistics.median(base_cpu)
    on_subset = {k: np.asarray(getattr(result, k), np.float64)[pick] for k in reference}
    differences = {f"max_abs_{k}_difference": float(np.max(np.abs(on_subset[k] - reference[k])))
                   for k in reference}
    solvers_agree = float(np.max(np.abs(np.asarray(result.CL, np.float64)
                                        - np.asarray(result_direct.CL, np.float64))))
    panels = 2 * N_CHORD * N_SPAN + N_CHORD
    timings = profile(inputs)
    result_json = dict(
        configs_per_second=rate,
        baseline_configs_per_second=base_rate,
        ratio=rate / base_rate,
        peak_rss_mb=rss,
        panels=panels,
        first_call_seconds=first,
        ratio_per_repetition=ratios,
        ratio_median_of_repetitions=statistics.median(ratios),
        max_abs_CL_difference=differences["max_abs_CL_difference"],
        configs_per_cpu_second=cpu_rate,
        baseline_configs_per_cpu_second=base_cpu_rate,
        ratio_per_cpu_second=cpu_rate / base_cpu_rate,
        differences_to_baseline=differences,
        targets=TARGETS,
        targets_met=dict(configs_per_second=rate >= TARGETS["configs_per_second"],
                         ratio=rate / base_rate >= TARGETS["ratio"],
                         peak_rss_mb=rss <= TARGETS["peak_rss_mb"],
                         panels=panels >= TARGETS["panels"]),
        notes=NOTES,
        ours=dict(seconds_all=seconds, seconds=statistics.median(seconds), configs=count,
                  cpu_per_wall=cpu, dtype="float32", with_cp=False, chunk=CHUNK,
                  solver="gmres", devices=len(devices),
                  note="one panel3d.coefficients call over the grid, its chunks split over "
                       "every local device, compilation excluded; median of the repetitions"),
        ours_single_device=None if not single else dict(
            seconds_all=single_s, first_call_seconds=first_single, cpu_per_wall=single_cpu,
            configs_per_second=count / statistics.median(single_s),
            ratio=count / statistics.median(single_s) / base_rate, devices=1,
            note="the same call with devices=jax.local_devices()[:1]; CL checked equal"),
        ours_direct=dict(seconds_all=direct_s, first_call_seconds=first_direct,
                         configs_per_second=count / statistics.median(direct_s),
                         ratio=count / statistics.median(direct_s) / base_rate,
                         max_abs_CL_difference_to_gmres=solvers_agree, devices=1,
                         note="solver='direct': one LAPACK LU per configuration"),
        baseline=dict(seconds_all=base_s, cpu_seconds_all=base_cpu, configs=len(subset),
                      dtype="float64",
                      subset=subset.tolist(),
                      note="reference_solve (NumPy, one configuration at a time) on a random "
                           "subset of the grid, one pass per repetition"),
        profile=timings,
        workload=dict(span=[5.0, 12.0, 1.0], root_chord=[2.0, 4.0, 0.5],
                      tip_chord=[0.5, 2.0, 0.5], sweep_deg=[0.0, 25.0, 5.0],
                      grid=list(grid[0].shape), configs=count, section="NACA 2412 root and tip",
                      alpha_deg=ALPHA_DEG, dihedral_deg=0.0, twist_deg=0.0, n_chord=N_CHORD,
                      n_span=N_SPAN, span_spacing=SPACING, repetitions=repetitions),
        quick=args.quick,
        jax_version=jax.__version__, numpy_version=np.__version__,
        devices=[str(d) for d in devices],
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        openblas_num_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
        machine=machine(),
        load_average=dict(before=list(load_before), after=list(os.getloadavg())),
        wall_seconds=time.perf_counter() - began,
        date=datetime.now(UTC).isoformat(timespec="seconds"),
        platform=platform.platform(),
    )
    write_json_atomically(args.output, result_json)
    print(f"{'':30} {'configs/s':>10} {'x baseline':>10}")
    print(f"{f'ours ({len(devices)} devices, gmres)':30} {rate:10.1f} {rate / base_rate:10.1f}")
    if single:
        single_rate = count / statistics.median(single_s)
        print(f"{'ours (one device)':30} {single_rate:10.1f} {single_rate / base_rate:10.1f}")
    direct_rate = count / statistics.median(direct_s)
    print(f"{'ours (direct LU, one device)':30} {direct_rate:10.1f} "
          f"{direct_rate / base_rate:10.1f}")
    print(f"{'baseline (NumPy float64)':30} {base_rate:10.1f} {1.0:10.1f}")
    print(f"per CPU second: ours {cpu_rate:.1f}, baseline {base_cpu_rate:.1f}, ratio "
          f"{cpu_rate / base_cpu_rate:.1f}")
    print(f"max |CL - CL_baseline| {differences['max_abs_CL_difference']:.2e}; peak RSS "
          f"{rss:.0f} MB; first call {first:.1f} s; profile {timings}")
    print(f"targets met: {result_json['targets_met']}")
    print(f"wrote {args.output}")
    return result_json


if __name__ == "__main__":
    main()
