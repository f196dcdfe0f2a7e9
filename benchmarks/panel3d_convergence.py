"""Mesh convergence of the 3-D source-doublet panel method (mgap_jax.envs.panel3d): how far CL
moves when the panels are halved, chordwise, spanwise and both, and why.

Usage: ``python benchmarks/panel3d_convergence.py [--full]``; writes
``benchmarks/results/panel3d_convergence.json`` and ``panel3d_convergence.png`` beside it
(both atomically) and prints a short table. About 3 minutes here; ``--full`` adds the 80 x 40
mesh (6,480 panels: one configuration at a time, about a minute more and 2 GB).

Wings (alpha = 3 deg, float64, the default solver): the four of the test suite's mesh-convergence
test (tests/test_panel3d.py) and the wing problem's default configuration. Meshes ``n_chord x
n_span`` (panels per surface chordwise, strips on the half span, the default spacing; the default is
20 x 10):

* chordwise ladder 10, 20, 40, 80 x 10; spanwise ladder 20 x 5, 10, 20, 40;
* diagonal 10 x 5, 20 x 10, 40 x 20 (every panel halved in both directions; ``--full`` adds
  80 x 40).

For each ladder the JSON gives CL on each mesh, the relative change from each mesh to the next
(``changes``) and the observed order ``log2(change_k / change_k+1)`` of the last two changes
(2 for a second-order method, 1 for a first-order one). ``halving_change_at_default`` is the
change from 20 x 10 to 40 x 20, the quantity of the acceptance item of the wing issue (target:
under 1 %).

``throughput`` times the same method (float32, the default solver, every local device as
benchmarks/panel3d.py sets them up) on 64 configurations of the level-1 grid at 20 x 10, 30 x 15
and 40 x 20: the speed a finer default mesh would cost, measured in the same run.

``two_d`` explains the chordwise order: the same constant-strength Dirichlet discretisation in
2-D (NumPy, written here), on the same cosine-spaced, closed-trailing-edge NACA sections, in
its two formulations: **source-doublet** (perturbation potential zero inside, sources ``-n . Q``,
the doublets carry the perturbation potential: panel3d's formulation) and **doublet only**
(total potential zero inside, the doublets carry the total potential: panel2d's). It reports
the error of the Kutta-Joukowski cl against 1,280 panels per surface. The 3-D doublet-only
variant (``doublet_only_3d``, panel3d's matrices with the right-hand side ``-Q . r``) shows why
panel3d cannot take it: it converges chordwise at second order but carries the free stream's
potential, which varies along the span by ``tan(sweep)`` per metre, as a staircase of strips,
and moves CL of swept and tapered wings by 10-20 % at 10 strips.
"""

from __future__ import annotations

import argparse
import io
import math
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
if __name__ == "__main__":  # before JAX starts: one CPU device per core, as benchmarks/panel3d.py
    from _devices import force_cpu_devices

    force_cpu_devices()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from qlearning_throughput import machine  # noqa: E402

from mgap_jax import float64  # noqa: E402
from mgap_jax.atomic import write_file_atomically, write_json_atomically  # noqa: E402
from mgap_jax.envs import panel3d, wingmesh  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "panel3d_convergence.json"
THROUGHPUT_MESHES = ((20, 10), (30, 15), (40, 20))
THROUGHPUT_CONFIGS = 64
DEFAULT = (20, 10)
ALPHA_DEG = 3.0
TARGET = 0.01

#: name: (span, root chord, tip chord, sweep, thickness %, camber %)
WINGS = {
    "NACA 0012, rectangular, b = 6 m, c = 1 m": (6.0, 1.0, 1.0, 0.0, 12.0, 0.0),
    "NACA 2412, b = 8 m, c 3 -> 1 m, sweep 15 deg": (8.0, 3.0, 1.0, 15.0, 12.0, 2.0),
    "NACA 2412, b = 12 m, c 2 -> 0.5 m, sweep 25 deg": (12.0, 2.0, 0.5, 25.0, 12.0, 2.0),
    "NACA 2412, b = 5 m, c 4 -> 2 m (aspect ratio 1.7)": (5.0, 4.0, 2.0, 0.0, 12.0, 2.0),
    "NACA 2412, b = 10 m, c 3 -> 1 m, sweep 10 deg (problem default)":
        (10.0, 3.0, 1.0, 10.0, 12.0, 2.0),
}


def throughput(n_chord: int, n_span: int, repetitions: int = 3) -> dict:
    """Configurations per second (float32, default solver and devices, chunks of 32) on the
    first ``THROUGHPUT_CONFIGS`` configurations of the level-1 grid taken at a stride."""
    from panel3d import SECTION, level1_grid  # the speed benchmark's grid and section

    grid = [g.ravel()[:: 960 // THROUGHPUT_CONFIGS].astype(np.float32) for g in level1_grid()]

    def call():
        out = panel3d.coefficients(*grid, root=SECTION, tip=SECTION, n_chord=n_chord,
                                   n_span=n_span, chunk=32)
        jax.block_until_ready(out)
        return out

    began = time.perf_counter()
    first = call()
    first_seconds = time.perf_counter() - began
    seconds = []
    for _ in range(repetitions):
        began = time.perf_counter()
        call()
        seconds.append(time.perf_counter() - began)
    return dict(mesh=f"{n_chord}x{n_span}", panels=2 * n_chord * n_span + n_chord,
                configs=len(grid[0]), dtype=str(first.CL.dtype),
                configs_per_second=len(grid[0]) / statistics.median(seconds),
                seconds=seconds, first_call_seconds=first_seconds)


def _wing_arrays() -> tuple:
    v = np.array(list(WINGS.values()), dtype=np.float64)
    return v[:, 0], v[:, 1], v[:, 2], v[:, 3], (v[:, 4], v[:, 5], 0.4)


def solve_3d(n_chord: int, n_span: int) -> dict:
    span, root_chord, tip_chord, sweep, section = _wing_arrays()
    start = time.perf_counter()
    out = panel3d.coefficients(span, root_chord, tip_chord, sweep, root=section, tip=section,
                               alpha_deg=ALPHA_DEG, n_chord=n_chord, n_span=n_span,
                               chunk=len(span) if n_chord * n_span <= 1000 else 1)  # memory
    return dict(CL=np.asarray(out.CL, np.float64), CL_kj=np.asarray(out.CL_kj, np.float64),
                seconds=time.perf_counter() - start)


@jax.jit
def _doublet_only_chunk(nodes, area, chord, alpha, fraction):
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    doublet, _, panels, corners, layout = panel3d._system(nodes, True, None, fraction)
    points = layout.points
    phi_inf = ca[:, None] * points[..., 0] + sa[:, None] * points[..., 2]
    mu = jnp.linalg.solve(doublet, -phi_inf[..., None])[..., 0]  # the total potential
    return panel3d._forces(nodes, corners, panels, layout, mu - phi_inf, area, chord, alpha,
                           True, False).CL


def doublet_only_3d(n_chord: int, n_span: int) -> np.ndarray:
    """CL of the wings with panel3d's matrix and the doublet-only right-hand side ``-Q . r``."""
    span, root_chord, tip_chord, sweep, section = _wing_arrays()
    mesh = wingmesh.mesh(span, root_chord, tip_chord, sweep, root=section, tip=section,
                         n_chord=n_chord, n_span=n_span)
    alpha = jnp.full(len(span), math.radians(ALPHA_DEG))
    return np.asarray(_doublet_only_chunk(mesh.nodes, mesh.area, mesh.chord, alpha,
                                          mesh.collocation))


# --------------------------------------------------------------------------- the 2-D analogue


def naca_closed(n: int, thickness: float, camber: float, location: float = 0.4):
    """Nodes of a closed-edge NACA 4-digit section, ``n`` cosine-spaced panels per surface,
    clockwise from the trailing edge along the lower surface."""
    x = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, n + 1)))
    t, m, p = thickness / 100.0, camber / 100.0, location
    yt = 5 * t * (0.2969 * np.sqrt(x) - 0.126 * x - 0.3516 * x**2 + 0.2843 * x**3
                  - 0.1036 * x**4)
    front = x < p
    yc = np.where(front, m / p**2 * (2 * p * x - x**2),
                  m / (1 - p) ** 2 * ((1 - 2 * p) + 2 * p * x - x**2))
    slope = np.arctan(np.where(front, 2 * m / p**2 * (p - x), 2 * m / (1 - p) ** 2 * (p - x)))
    xu, zu = x - yt * np.sin(slope), yc + yt * np.cos(slope)
    xl, zl = x + yt * np.sin(slope), yc - yt * np.cos(slope)
    nx = np.concatenate([xl[::-1], xu[1:]])
    nz = np.concatenate([zl[::-1], zu[1:]])
    nx[0] = nx[-1] = 1.0
    nz[0] = nz[-1] = 0.0
    return nx, nz


def _source_integral(u: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Antiderivative in ``u`` of ``ln sqrt(u^2 + z^2)``."""
    r2 = u * u + z * z
    safe_z = np.where(z == 0.0, 1.0, z)
    log_term = np.where(r2 > 0.0, 0.5 * u * np.log(np.where(r2 > 0.0, r2, 1.0)), 0.0)
    return log_term - u + np.where(z == 0.0, 0.0, z * np.arctan(u / safe_z))


def cl_2d(n: int, thickness: float, camber: float, formulation: str,
          alpha_deg: float = ALPHA_DEG) -> float:
    """Kutta-Joukowski cl of the constant-strength Dirichlet panel method in 2-D."""
    x, z = naca_closed(n, thickness, camber)
    alpha = math.radians(alpha_deg)
    q = np.array([math.cos(alpha), math.sin(alpha)])
    x1, z1, x2, z2 = x[:-1], z[:-1], x[1:], z[1:]
    cx, cz = 0.5 * (x1 + x2), 0.5 * (z1 + z2)
    length = np.hypot(x2 - x1, z2 - z1)
    tx, tz = (x2 - x1) / length, (z2 - z1) / length
    # doublets: the signed angle each panel subtends at each collocation point over 2 pi (the
    # nodes run clockwise, so a point inside sees -2 pi in all); -1/2 at the panel's own point
    ax, az = x1[None] - cx[:, None], z1[None] - cz[:, None]
    bx, bz = x2[None] - cx[:, None], z2[None] - cz[:, None]
    d = np.arctan2(ax * bz - az * bx, ax * bx + az * bz) / (2 * np.pi)
    np.fill_diagonal(d, -0.5)
    wake = np.arctan2(cz, 1.0 - cx) / (2 * np.pi)  # semi-infinite, from (1, 0) along +x
    d[:, -1] += wake  # Kutta: mu_w = mu_upper - mu_lower
    d[:, 0] -= wake
    if formulation == "source-doublet":
        px = (cx[:, None] - x1[None]) * tx[None] + (cz[:, None] - z1[None]) * tz[None]
        pz = -(cx[:, None] - x1[None]) * tz[None] + (cz[:, None] - z1[None]) * tx[None]
        source = (_source_integral(length[None] - px, pz)
                  - _source_integral(-px, pz)) / (2 * np.pi)
        normal_q = q[1] * tx - q[0] * tz  # n . Q, n = (-t_z, t_x) outward
        rhs = source @ normal_q
    elif formulation == "doublet only":
        rhs = -(q[0] * cx + q[1] * cz)
    else:
        raise ValueError(f"formulation: expected 'source-doublet' or 'doublet only', "
                         f"got {formulation!r}")
    mu = np.linalg.solve(d, rhs)
    gamma = mu[-1] - mu[0]
    if formulation == "source-doublet":  # the jump of the total potential
        gamma += q[0] * (cx[-1] - cx[0]) + q[1] * (cz[-1] - cz[0])
    return 2.0 * abs(gamma)


def two_d_study() -> dict:
    sections = {"NACA 0012": (12.0, 0.0), "NACA 2412": (12.0, 2.0), "NACA 2406": (6.0, 2.0)}
    counts = [10, 20, 40, 80, 160]
    out = {"panels_per_surface": counts, "reference_panels_per_surface": 1280}
    for formulation in ("source-doublet", "doublet only"):
        rows = {}
        for name, (t, m) in sections.items():
            ref = cl_2d(1280, t, m, formulation)
            errors = [cl_2d(n, t, m, formulation) / ref - 1.0 for n in counts]
            rows[name] = dict(cl_reference=ref, relative_errors=errors,
                              observed_order=_order(errors[-3], errors[-2]))
        out[formulation] = rows
    return out


# --------------------------------------------------------------------------- bookkeeping


def _order(first: float, second: float) -> float | None:
    if first == 0.0 or second == 0.0:
        return None
    return math.log2(abs(first) / abs(second))


def _ladder(meshes: list, results: dict, wing: int) -> dict:
    cl = [float(results[m]["CL"][wing]) for m in meshes]
    changes = [b / a - 1.0 for a, b in zip(cl, cl[1:], strict=False)]
    return dict(meshes=[f"{a}x{b}" for a, b in meshes], CL=cl, changes=changes,
                observed_order=_order(changes[-2], changes[-1]) if len(changes) > 1 else None)


def _replace_png(figure, path: Path) -> None:
    stream = io.BytesIO()
    figure.savefig(stream, dpi=120, format="png")
    write_file_atomically(path, stream.getvalue())


def draw(result: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator, ScalarFormatter

    figure = Figure(figsize=(15.0, 5.0), dpi=120, layout="constrained")
    plain = FuncFormatter(lambda value, _: f"{value:g}")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, 4)
    ladders = (("chordwise", 0, "panels per surface chordwise (n x 10)"),
               ("spanwise", 1, "strips on the half span (20 x n)"),
               ("diagonal", 1, "strips on the half span (2n x n: both halved)"))
    for k, (name, wing) in enumerate(result["wings"].items()):
        for ax, (key, index, _) in zip(axes[:3], ladders, strict=True):
            ladder = wing[key]
            counts = [int(m.split("x")[index]) for m in ladder["meshes"]]
            ax.loglog(counts[1:], np.abs(ladder["changes"]) * 100, "o-", color=f"C{k}",
                      label=name)
    for ax, (key, _, label) in zip(axes[:3], ladders, strict=True):
        ax.axhline(TARGET * 100, color="k", lw=0.8, ls="--", label="1 % (the acceptance item)")
        ax.set_xlabel(label)
        ax.set_title(f"3-D, {key} refinement" if key != "diagonal"
                     else "3-D, every panel halved (default: 10 strips)")
        ticks = [int(m.split("x")[0 if key == "chordwise" else 1])
                 for m in next(iter(result["wings"].values()))[key]["meshes"]][1:]
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
        ax.tick_params(axis="y", which="minor", labelsize=7)
    axes[0].set_ylabel("|change of CL from the mesh with half as many| (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=8)
    two = result["two_d"]
    counts = two["panels_per_surface"]
    for style, formulation in (("o-", "source-doublet"), ("s--", "doublet only")):
        for k, (name, row) in enumerate(two[formulation].items()):
            axes[3].loglog(counts, np.abs(row["relative_errors"]) * 100, style, color=f"C{k}",
                           label=f"{name}, {formulation}")
    guide = np.array([10.0, 160.0])
    axes[3].loglog(guide, 20.0 * (10.0 / guide), "k:", lw=0.8, label="first order")
    axes[3].loglog(guide, 20.0 * (10.0 / guide) ** 2, "k-.", lw=0.8, label="second order")
    axes[3].xaxis.set_major_locator(FixedLocator(counts))
    axes[3].xaxis.set_minor_locator(NullLocator())
    axes[3].xaxis.set_major_formatter(ScalarFormatter())
    axes[3].set_xlabel("panels per surface")
    axes[3].set_ylabel("|cl error| against 1,280 per surface (%)")
    axes[3].set_title("2-D: the two Dirichlet formulations")
    axes[3].legend(fontsize=6, loc="lower left")
    speed = ", ".join(f"{t['mesh']}: {t['configs_per_second']:.0f}/s"
                      for t in result.get("throughput", []))
    figure.suptitle("panel3d mesh convergence (alpha = 3 deg, float64)"
                    + (f"; float32 configurations per second {speed}" if speed else ""),
                    fontsize=10)
    _replace_png(figure, path)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="add the 80 x 40 mesh")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    chordwise = [(10, 10), (20, 10), (40, 10), (80, 10)]
    spanwise = [(20, 5), (20, 10), (20, 20), (20, 40)]
    diagonal = [(10, 5), (20, 10), (40, 20)] + ([(80, 40)] if args.full else [])
    meshes = list(dict.fromkeys(chordwise + spanwise + diagonal))
    started = time.perf_counter()
    speed = []
    for n_chord, n_span in THROUGHPUT_MESHES:
        speed.append(throughput(n_chord, n_span))
        print(f"{n_chord:3d} x {n_span:3d}: {speed[-1]['configs_per_second']:6.1f} "
              f"configurations/s ({speed[-1]['panels']} panels, float32)", flush=True)
    results = {}
    with float64():
        for n_chord, n_span in meshes:
            results[(n_chord, n_span)] = solve_3d(n_chord, n_span)
            print(f"{n_chord:3d} x {n_span:3d}: {results[(n_chord, n_span)]['seconds']:5.1f} s",
                  flush=True)
        doublet_only = {f"{a}x{b}": doublet_only_3d(a, b).tolist()
                        for a, b in ((10, 10), (20, 10), (40, 10))}

    wings = {}
    for k, name in enumerate(WINGS):
        halving = float(results[(40, 20)]["CL"][k] / results[DEFAULT]["CL"][k] - 1.0)
        wings[name] = dict(
            parameters=dict(zip(("span_m", "root_chord_m", "tip_chord_m", "sweep_deg",
                                 "thickness_percent", "camber_percent"), WINGS[name],
                                strict=True)),
            halving_change_at_default=halving,
            halving_target_met=abs(halving) < TARGET,
            chordwise=_ladder(chordwise, results, k),
            spanwise=_ladder(spanwise, results, k),
            diagonal=_ladder(diagonal, results, k),
            CL_kj_default=float(results[DEFAULT]["CL_kj"][k]),
            CL_kj_halved=float(results[(40, 20)]["CL_kj"][k]),
            doublet_only_CL={m: v[k] for m, v in doublet_only.items()},
        )
    result = dict(
        benchmark="panel3d_convergence",
        date=datetime.now(UTC).isoformat(timespec="seconds"),
        machine=machine(),
        jax_version=jax.__version__,
        alpha_deg=ALPHA_DEG,
        dtype="float64",
        default_mesh=f"{DEFAULT[0]}x{DEFAULT[1]}",
        target_halving_change=TARGET,
        all_halving_targets_met=all(w["halving_target_met"] for w in wings.values()),
        wings=wings,
        throughput=speed,
        two_d=two_d_study(),
        seconds=time.perf_counter() - started,
    )
    write_json_atomically(args.output, result)
    draw(result, args.output.with_suffix(".png"))

    print(f"\n{'wing':66s} {'20x10->40x20':>13s} {'chord order':>11s} {'span order':>10s}")
    for name, wing in wings.items():
        print(f"{name:66s} {wing['halving_change_at_default'] * 100:+12.2f}% "
              f"{wing['chordwise']['observed_order']:11.2f} "
              f"{wing['spanwise']['observed_order']:10.2f}")
    for formulation in ("source-doublet", "doublet only"):
        orders = ", ".join(f"{n} {row['observed_order']:.2f}"
                           for n, row in result["two_d"][formulation].items())
        print(f"2-D {formulation}: observed order {orders}")
    print(f"wrote {args.output} and {args.output.with_suffix('.png')}")
    return result


if __name__ == "__main__":
    main()
