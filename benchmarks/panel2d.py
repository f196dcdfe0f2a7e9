"""Airfoils per second of the batched doublet panel method (mgap_jax.envs.panel2d) against a
baseline that solves one airfoil at a time with NumPy.

Usage: ``python benchmarks/panel2d.py [--quick] [--devices N]``; writes
``benchmarks/results/panel2d.json`` (atomically) and prints a short table.

Workload: 160 panels; the thickness x camber grid of the morphing-airfoil problem, thickness
10-18 % and camber 0-5 % at a spacing of 0.02 (401 x 251 = 100,651 NACA 4-digit sections), with
the location of maximum camber 0.4 and alpha = 0 deg (the AAG case of SPEC-ENVS Sec. 6.2); the
standard open trailing edge. ``--quick`` uses the spacings 0.2 x 0.1 (41 x 51 = 2,091).

Ours: one ``panel2d.coefficients`` call over the whole grid (chunks of 128 airfoils through one
compiled core), in the package's default float32, cl/cd/cm only (``with_cp=False``, as a
level's coefficient table needs), with its default solver (``refine``: iterative refinement
around one inverse per 128 neighbouring sections) and its default devices (every local device;
the script sets ``--xla_force_host_platform_device_count`` to the core count unless
``XLA_FLAGS`` already sets it, ``--devices 1`` keeps one), so that the chunks run on every core.
The same call on one device (``ours_single_device``, ``devices=jax.local_devices()[:1]``; its
grid is checked to be bitwise the same) and with ``solver="direct"`` (one LAPACK factorisation
per section, on one device: ``ours_direct``) are timed in the same run. A first call includes
compilation (``first_call_seconds``); the rate is from the median of several further calls.
Each repetition times ours (every device, then one), then the baselines, then our direct
solver, one after the other, so that the shared machine's changing load reaches both sides of
the ratio alike (``ratio_per_repetition``). ``cpu_per_wall`` is the process's CPU time (user +
system, all threads) over the wall time of a call: up to the core count when every core works
for us. ``peak_rss_mb`` is the process's peak resident memory after our side has run and
before the baseline starts.

Baseline: the same method for one airfoil at a time in NumPy float64 (the section's nodes, the
influence matrix by NumPy broadcasting, ``numpy.linalg.solve``, the differences, Cp and the
force sums), on a random subset of the grid, with one OpenBLAS thread (the script sets
``OPENBLAS_NUM_THREADS=1`` unless it is set; NOTES say why). Two variants are timed:

* ``single_atan2``, the same arithmetic as ours (one ``arctan2`` per influence coefficient);
  the headline ``baseline_airfoils_per_second`` and ``ratio`` use it (the faster variant);
* ``program8``, a plain transcription of Katz & Plotkin's Program 8 (each collocation point
  rotated into each panel's coordinates, two ``arctan2`` per coefficient).

``max_abs_cl_difference`` compares our float32 grid with the float64 baseline on the subset.
The systems have condition numbers of about 500-600 and the lift sits in the direction of the
smallest singular value, so float32 cannot promise 1e-5 for every section; the JSON also has
the comparison of our float64 path (``jax_enable_x64``) with the baseline.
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

from _devices import force_cpu_devices

force_cpu_devices()  # before JAX starts: one CPU device per core, so that the chunks can
# use every core

if "OPENBLAS_NUM_THREADS" not in os.environ:
    # before NumPy and SciPy load OpenBLAS: one thread for the baseline's (and our direct
    # solver's) one 160 x 160 system at a time; OpenBLAS's threads made the baseline up to 100
    # times slower while the shared cores were busy (NOTES)
    os.environ["OPENBLAS_NUM_THREADS"] = "1"

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from qlearning_throughput import machine  # noqa: E402

from mgap_jax.atomic import write_json_atomically  # noqa: E402
from mgap_jax.envs import naca, panel2d  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "panel2d.json"
N_PANELS = 160
LOCATION = 0.4
ALPHA_DEG = 0.0
CHUNK = 128
NOTES = (
    "CPU only (no accelerator was lent to this task): 2 cores shared with other agents' jobs, "
    "which during development often kept both cores busy. load_average and cpu_per_wall "
    "(process CPU time over wall time, at most 2) show how much of the machine a run got; "
    "rates move by up to 2x between runs and between repetitions, and ratio_per_repetition "
    "pairs each of our calls with the baseline timed right after it. airfoils_per_cpu_second "
    "divides by process CPU time instead (what each side does with the CPU it gets). "
    "Ours runs its chunks on every local device: 2 CPU devices "
    "(--xla_force_host_platform_device_count=2), two chunks of 128 per jax.shard_map call, "
    "one per device; ours_single_device is the same call on one device in the same "
    "repetitions (its grid is checked to be bitwise the same). A single device already uses "
    "more than one core when the machine is idle (XLA splits its largest loops over its "
    "intra-op threads; cpu_per_wall about 1.45), and two devices reached about 1.65 cores and "
    "1.1-1.4x the single device in quiet minutes of development (11,500-12,900 vs "
    "8,300-10,700 airfoils/s on a 20,000-section grid, against a baseline of 1,100-1,450); "
    "while other jobs keep the cores busy the scheduler gives this process about one core "
    "whatever its thread count (cpu_per_wall at most 1.0) and the second device gains "
    "nothing. One chunk of 128 costs about 10 ms of one core (about 80 us per airfoil, "
    "measured pinned to one core; 14-15 ms before the Kutta columns became in-place updates "
    "and a section with one angle got one right-hand side): the matrix build (25,600 "
    "influence coefficients per airfoil, each an arctan2 as a float32 polynomial, about 6 ms "
    "with the section geometry) is the largest part; the default solver inverts one "
    "section's matrix in 128 by Gauss-Jordan elimination with partial pivoting in XLA "
    "operations (about 1.4 ms per 160 x 160 inverse) and refines the others' solutions with "
    "matrix products only (two or three steps on this grid, about 0.5 ms each), so "
    "the program has no LAPACK call; at most two calls are in flight (with all of the "
    "grid's calls dispatched at once the grid took about a quarter longer). ours_direct "
    "factorises every section with LAPACK, one "
    "chunk at a time on one device (two of jaxlib's batched LAPACK calls at once can "
    "deadlock). Baseline and OpenBLAS: the script sets OPENBLAS_NUM_THREADS=1 (unless set), "
    "because with OpenBLAS's default threads one 160 x 160 numpy.linalg.solve at a time "
    "collapsed to 5-300 airfoils/s whenever the cores were busy, against 800-1,000 with one "
    "thread under the same load and 1,100-1,450 either way on a quiet machine; the earlier "
    "runs' ~680 airfoils/s baseline was taken with the default threads. float32: the "
    "right-hand side is measured from the trailing edge (the systems' smallest singular "
    "vector, the circulation, lives on the trailing-edge equations), which keeps cl within "
    "1e-5 of the float64 baseline."
)
TARGETS = dict(airfoils_per_second=2000.0, ratio=10.0, max_abs_cl_difference=1e-5,
               peak_rss_mb=2048.0)


# --------------------------------------------------------------------------- the NumPy baseline


def nodes_numpy(thickness: float, camber: float, location: float, n_panels: int) -> np.ndarray:
    """NACA 4-digit nodes (open trailing edge), clockwise from the lower trailing edge."""
    h = n_panels // 2
    x = 0.5 * (1.0 - np.cos(np.pi * np.arange(h + 1) / h))
    tau, mm, p = thickness / 100.0, camber / 100.0, location
    yt = 5 * tau * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3
                    - 0.1015 * x**4)
    if mm == 0.0:
        yc = slope = np.zeros_like(x)
    else:
        fore = x <= p
        yc = np.where(fore, mm / p**2 * (2 * p * x - x**2),
                      mm / (1 - p) ** 2 * ((1 - 2 * p) + 2 * p * x - x**2))
        slope = np.where(fore, 2 * mm / p**2 * (p - x), 2 * mm / (1 - p) ** 2 * (p - x))
    th = np.arctan(slope)
    upper = np.stack([x - yt * np.sin(th), yc + yt * np.cos(th)], -1)
    lower = np.stack([x + yt * np.sin(th), yc - yt * np.cos(th)], -1)
    return np.concatenate([lower[::-1], upper[1:]])


def _angle(px, pz, ax, az, bx, bz):
    """Angle from (p - a) to (p - b), one arctan2."""
    x1, z1, x2, z2 = px - ax, pz - az, px - bx, pz - bz
    return np.arctan2(x1 * z2 - z1 * x2, x1 * x2 + z1 * z2)


def influence_single_atan2(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, z = nodes[:, 0], nodes[:, 1]
    xm, zm = 0.5 * (x[:-1] + x[1:]), 0.5 * (z[:-1] + z[1:])
    a = -_angle(xm[:, None], zm[:, None], x[None, :-1], z[None, :-1], x[None, 1:],
                z[None, 1:]) / (2 * np.pi)
    np.fill_diagonal(a, 0.5)
    return a, xm, zm


def influence_program8(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, z = nodes[:, 0], nodes[:, 1]
    xm, zm = 0.5 * (x[:-1] + x[1:]), 0.5 * (z[:-1] + z[1:])
    dx, dz = np.diff(x), np.diff(z)
    th = np.arctan2(dz, dx)
    c, s = np.cos(th)[None, :], np.sin(th)[None, :]
    xt, zt = xm[:, None] - x[None, :-1], zm[:, None] - z[None, :-1]
    xl = xt * c + zt * s  # collocation points in the panel coordinates
    zl = -xt * s + zt * c
    x2 = (dx * np.cos(th) + dz * np.sin(th))[None, :]  # panel lengths
    a = -(np.arctan2(zl, xl - x2) - np.arctan2(zl, xl)) / (2 * np.pi)
    np.fill_diagonal(a, 0.5)
    return a, xm, zm


def solve_numpy(nodes: np.ndarray, alpha_deg: float, influence) -> dict[str, float]:
    """One airfoil, float64: the module's method written out in NumPy."""
    a, xm, zm = influence(nodes)
    x, z = nodes[:, 0], nodes[:, 1]
    xte, zte = 0.5 * (x[0] + x[-1]), 0.5 * (z[0] + z[-1])
    # semi-infinite wake along +x: Program 8's -(1/2 pi) (-atan(z_w / x_w)), written with
    # arctan2 because a cambered open edge puts the upper edge panel's midpoint a little
    # downstream of the edge's middle, where atan(z_w / x_w) jumps by pi; the open edge's gap
    # halves carry the neighbouring strengths; Kutta: mu_w = mu_last - mu_first
    aw = -np.arctan2(zm - zte, xte - xm) / (2 * np.pi)
    gap_upper = -_angle(xm, zm, x[-1], z[-1], xte, zte) / (2 * np.pi)
    gap_lower = -_angle(xm, zm, xte, zte, x[0], z[0]) / (2 * np.pi)
    a[:, 0] += gap_lower - aw
    a[:, -1] += gap_upper + aw
    al = math.radians(alpha_deg)
    mu = np.linalg.solve(a, -(xm * math.cos(al) + zm * math.sin(al)))
    dx, dz = np.diff(x), np.diff(z)
    length = np.hypot(dx, dz)
    h = 0.5 * (length[:-1] + length[1:])
    g = np.diff(mu) / h
    q = np.concatenate([g[:1], (h[1:] * g[:-1] + h[:-1] * g[1:]) / (h[:-1] + h[1:]), g[-1:]])
    cp = 1.0 - q**2
    cn, ca = -np.sum(cp * dx), np.sum(cp * dz)
    cm_le = np.sum(cp * (xm * dx + zm * dz))
    return dict(cl=cn * math.cos(al) - ca * math.sin(al), cd=cn * math.sin(al) + ca * math.cos(al),
                cm_le=cm_le, cm_c4=cm_le + 0.25 * cn)


def time_baseline(sections: np.ndarray, influence, repetitions: int) -> dict:
    """Time ``solve_numpy`` over the sections (one pass per repetition); results of the last."""
    seconds, cpu, results = [], [], []
    for _ in range(repetitions):
        results = []
        began, began_cpu = time.perf_counter(), time.process_time()
        for t, m in sections:
            results.append(solve_numpy(nodes_numpy(t, m, LOCATION, N_PANELS), ALPHA_DEG,
                                       influence))
        seconds.append(time.perf_counter() - began)
        cpu.append((time.process_time() - began_cpu) / seconds[-1])
    median = statistics.median(seconds)
    return dict(seconds_all=seconds, seconds=median, airfoils=len(sections),
                airfoils_per_second=len(sections) / median, cpu_per_wall_all=cpu,
                results={k: np.array([r[k] for r in results]) for k in results[0]})


# --------------------------------------------------------------------------- ours


def ours(thickness: np.ndarray, camber: np.ndarray, solver: str = "refine", devices=None
         ) -> panel2d.Coefficients:
    dtype = thickness.dtype.type
    out = panel2d.coefficients(thickness, camber, dtype(LOCATION), dtype(ALPHA_DEG), N_PANELS,
                               chunk=CHUNK, with_cp=False, solver=solver, devices=devices)
    jax.block_until_ready(out)
    return out


def timed(call, *args, **kwargs):
    """``(wall seconds, process CPU seconds / wall seconds, result)`` of one call."""
    before = resource.getrusage(resource.RUSAGE_SELF)
    began = time.perf_counter()
    out = call(*args, **kwargs)
    wall = time.perf_counter() - began
    after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu / wall, out


def differences(ours_values: dict, baseline: dict) -> dict:
    return {f"max_abs_{k}_difference": float(np.max(np.abs(
        np.asarray(ours_values[k], np.float64) - baseline[k]))) for k in baseline}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="a 41 x 51 grid, fewer repetitions (under a minute)")
    parser.add_argument("--repetitions", type=int, default=None)
    parser.add_argument("--subset", type=int, default=None,
                        help="sections in the baseline's random subset (default 300, quick 50)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--devices", type=int, default=None,
                        help="CPU devices for our refinement (default: one per core; read "
                        "before JAX starts, ignored when XLA_FLAGS sets the count)")
    args = parser.parse_args(argv)
    repetitions = args.repetitions or (2 if args.quick else 3)
    subset_size = args.subset or (50 if args.quick else 300)
    if repetitions < 1 or subset_size < 1:
        parser.error("--repetitions and --subset must be positive")
    began = time.perf_counter()
    load_before = os.getloadavg()
    if jax.config.jax_enable_x64:
        parser.error("run with JAX's default float32 configuration (jax_enable_x64 off)")

    step_t, step_m = (0.2, 0.1) if args.quick else (0.02, 0.02)
    thickness = np.linspace(10.0, 18.0, int(round(8.0 / step_t)) + 1)
    camber = np.linspace(0.0, 5.0, int(round(5.0 / step_m)) + 1)
    t32 = thickness.astype(np.float32)[:, None]
    m32 = camber.astype(np.float32)[None, :]
    naca.validate(t32, m32, LOCATION, N_PANELS)

    # Ours and the baselines, interleaved: each repetition times ours over the grid (on every
    # device, then on one), then the baselines over the subset, then our direct solver, so that
    # a change of the machine's load reaches both sides of the ratio alike.
    devices = jax.local_devices()
    single = devices[:1] if len(devices) > 1 else None  # None: the headline is single already
    rng = np.random.default_rng(0)
    flat = rng.choice(thickness.size * camber.size, size=min(subset_size,
                      thickness.size * camber.size), replace=False)
    it, im = np.unravel_index(flat, (thickness.size, camber.size))
    sections = np.stack([thickness[it], camber[im]], -1)
    first = timed(ours, t32, m32)[0]
    first_single = timed(ours, t32, m32, devices=single)[0] if single else None
    first_direct = timed(ours, t32, m32, "direct")[0]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    refine_s, single_s, direct_s, base_s, base8_s, ratios = [], [], [], [], [], []
    base_cpu, base8_cpu = [], []
    refine_cpu, single_cpu, direct_cpu, devices_agree = [], [], [], True
    for rep in range(repetitions):
        seconds, cpu, grid = timed(ours, t32, m32)
        refine_s.append(seconds)
        refine_cpu.append(cpu)
        if single:
            seconds, cpu, grid_single = timed(ours, t32, m32, devices=single)
            single_s.append(seconds)
            single_cpu.append(cpu)
            devices_agree &= all(np.array_equal(np.asarray(getattr(grid, k)),
                                                np.asarray(getattr(grid_single, k)))
                                 for k in ("cl", "cd", "cm_le", "cm_c4", "cl_kj"))
        base = time_baseline(sections, influence_single_atan2, 1)
        base8 = time_baseline(sections, influence_program8, 1)
        base_s.append(base["seconds"])
        base8_s.append(base8["seconds"])
        base_cpu += base["cpu_per_wall_all"]
        base8_cpu += base8["cpu_per_wall_all"]
        seconds, cpu, grid_direct = timed(ours, t32, m32, "direct")
        direct_s.append(seconds)
        direct_cpu.append(cpu)
        ratios.append((grid.cl.size / refine_s[-1]) / (len(sections) / base_s[-1]))
        one = f", one device {grid.cl.size / single_s[-1]:.0f}" if single else ""
        print(f"repetition {rep + 1}: ours {grid.cl.size / refine_s[-1]:.0f} airfoils/s "
              f"({len(devices)} devices, cpu/wall {refine_cpu[-1]:.2f}){one}, baseline "
              f"{len(sections) / base_s[-1]:.0f}, direct {grid.cl.size / direct_s[-1]:.0f}",
              file=sys.stderr)
    count = int(grid.cl.size)
    mine = dict(first_call_seconds=first, seconds_all=refine_s,
                seconds=statistics.median(refine_s), airfoils=count,
                airfoils_per_second=count / statistics.median(refine_s),
                cpu_per_wall_all=refine_cpu, cpu_per_wall=statistics.median(refine_cpu))
    mine_single = None
    if single:
        mine_single = dict(first_call_seconds=first_single, seconds_all=single_s,
                           seconds=statistics.median(single_s), airfoils=count,
                           airfoils_per_second=count / statistics.median(single_s),
                           cpu_per_wall_all=single_cpu, cpu_per_wall=statistics.median(single_cpu),
                           equal_to_all_devices_bitwise=bool(devices_agree))
    mine_direct = dict(first_call_seconds=first_direct, seconds_all=direct_s,
                       seconds=statistics.median(direct_s), airfoils=count,
                       airfoils_per_second=count / statistics.median(direct_s),
                       cpu_per_wall_all=direct_cpu, cpu_per_wall=statistics.median(direct_cpu))
    base.update(seconds_all=base_s, seconds=statistics.median(base_s),
                airfoils_per_second=len(sections) / statistics.median(base_s),
                cpu_per_wall_all=base_cpu, cpu_per_wall=statistics.median(base_cpu))
    base8.update(seconds_all=base8_s, seconds=statistics.median(base8_s),
                 airfoils_per_second=len(sections) / statistics.median(base8_s),
                 cpu_per_wall_all=base8_cpu, cpu_per_wall=statistics.median(base8_cpu))
    # rates per second of process CPU time (all threads): what each side does with the CPU
    # time it gets, whatever the machine's load; ours spends more than one core's worth when
    # it can
    per_cpu = dict(
        ours=count / statistics.median(s * c for s, c in zip(refine_s, refine_cpu, strict=True)),
        baseline=len(sections) / statistics.median(
            s * c for s, c in zip(base_s, base_cpu, strict=True)))
    if single:
        per_cpu["ours_single_device"] = count / statistics.median(
            s * c for s, c in zip(single_s, single_cpu, strict=True))
    per_cpu["ratio"] = per_cpu["ours"] / per_cpu["baseline"]
    solvers_agree = float(np.max(np.abs(np.asarray(grid.cl, np.float64)
                                        - np.asarray(grid_direct.cl, np.float64))))
    reference = base.pop("results")
    reference8 = base8.pop("results")
    on_subset = {k: np.asarray(getattr(grid, k))[it, im] for k in reference}
    diff32 = differences(on_subset, reference)
    variants_agree = float(np.max(np.abs(reference["cl"] - reference8["cl"])))

    # our float64 path on the same subset (and its rate on it, compilation excluded)
    jax.config.update("jax_enable_x64", True)
    try:
        t64, m64 = sections[:, 0], sections[:, 1]
        out64 = panel2d.coefficients(t64, m64, np.float64(LOCATION), np.float64(ALPHA_DEG),
                                     N_PANELS, chunk=CHUNK, with_cp=False)
        jax.block_until_ready(out64)
        start = time.perf_counter()
        out64 = panel2d.coefficients(t64, m64, np.float64(LOCATION), np.float64(ALPHA_DEG),
                                     N_PANELS, chunk=CHUNK, with_cp=False)
        jax.block_until_ready(out64)
        seconds64 = time.perf_counter() - start
        assert out64.cl.dtype == jnp.float64
        diff64 = differences({k: getattr(out64, k) for k in reference}, reference)
    finally:
        jax.config.update("jax_enable_x64", False)

    rate, base_rate = mine["airfoils_per_second"], base["airfoils_per_second"]
    max_cl = diff32["max_abs_cl_difference"]
    cl_errors = np.abs(on_subset["cl"].astype(np.float64) - reference["cl"])
    result = dict(
        airfoils_per_second=rate,
        baseline_airfoils_per_second=base_rate,
        ratio=rate / base_rate,
        ratio_per_repetition=ratios,
        ratio_median_of_repetitions=statistics.median(ratios),
        peak_rss_mb=rss,
        max_abs_cl_difference=max_cl,
        targets=TARGETS,
        targets_met=dict(
            airfoils_per_second=rate >= TARGETS["airfoils_per_second"],
            ratio=rate / base_rate >= TARGETS["ratio"],
            max_abs_cl_difference=max_cl <= TARGETS["max_abs_cl_difference"],
            max_abs_cl_difference_float64=diff64["max_abs_cl_difference"]
            <= TARGETS["max_abs_cl_difference"],
            peak_rss_mb=rss <= TARGETS["peak_rss_mb"],
        ),
        ratio_vs_program8_baseline=rate / base8["airfoils_per_second"],
        airfoils_per_cpu_second=per_cpu,
        notes=NOTES,
        ours=dict(mine, dtype="float32", with_cp=False, chunk=CHUNK, solver="refine",
                  devices=len(devices),
                  note="one panel2d.coefficients call over the grid, its chunks split over "
                       "every local device, compilation excluded (first_call_seconds "
                       "includes it); median of the repetitions; cpu_per_wall: process CPU "
                       "time over wall time during the call"),
        ours_single_device=None if mine_single is None else dict(
            mine_single, dtype="float32", with_cp=False, chunk=CHUNK, solver="refine",
            devices=1, ratio=mine_single["airfoils_per_second"] / base_rate,
            note="the same call with devices=jax.local_devices()[:1], in the same repetitions"),
        speedup_all_devices_vs_one=None if mine_single is None
        else rate / mine_single["airfoils_per_second"],
        ours_direct=dict(mine_direct, dtype="float32", with_cp=False, chunk=CHUNK,
                         solver="direct", ratio=mine_direct["airfoils_per_second"] / base_rate,
                         max_abs_cl_difference_to_refine=solvers_agree, devices=1,
                         note="the same call with one factorisation per section (LAPACK, "
                              "on the default device)"),
        baseline=dict(base, variant="single_atan2", dtype="float64",
                      note="NumPy, one airfoil at a time: nodes, influence by broadcasting "
                           "(one arctan2 per coefficient, as ours), numpy.linalg.solve, "
                           "differences, forces; one pass over the subset per repetition"),
        baseline_program8=dict(base8, variant="program8", dtype="float64",
                               note="as baseline, the influence in each panel's local "
                                    "coordinates with two arctan2 (Program 8's form)"),
        baseline_variants_max_abs_cl_difference=variants_agree,
        comparison_float32=dict(diff32, airfoils=len(sections),
                                median_abs_cl_difference=float(np.median(cl_errors)),
                                fraction_within_1e_5=float(np.mean(cl_errors <= 1e-5)),
                                note="our float32 grid (the timed run) vs the float64 baseline; "
                                     "float32 inputs rounded from the same grid values"),
        comparison_float64=dict(diff64, airfoils=len(sections), seconds=seconds64,
                                airfoils_per_second=len(sections) / seconds64,
                                note="our float64 path (jax_enable_x64, float64 inputs) vs the "
                                     "float64 baseline on the subset; rate after compilation"),
        workload=dict(n_panels=N_PANELS, thickness=[10.0, 18.0, step_t],
                      camber=[0.0, 5.0, step_m], grid=[int(thickness.size), int(camber.size)],
                      batch_size=int(thickness.size * camber.size), location=LOCATION,
                      alpha_deg=ALPHA_DEG, trailing_edge="open (C = 0.1015)",
                      baseline_subset=len(sections), repetitions=repetitions),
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
    write_json_atomically(args.output, result)

    print(f"{'':28} {'airfoils/s':>11} {'x baseline':>10}")
    print(f"{f'ours ({len(devices)} devices)':28} {rate:11.0f} {rate / base_rate:10.1f}")
    if mine_single:
        single_rate = mine_single["airfoils_per_second"]
        print(f"{'ours (one device)':28} {single_rate:11.0f} {single_rate / base_rate:10.1f}")
    direct_rate = mine_direct["airfoils_per_second"]
    print(f"{'ours (direct solver)':28} {direct_rate:11.0f} {direct_rate / base_rate:10.1f}")
    print(f"{'baseline (NumPy, 1 atan2)':28} {base_rate:11.0f} {1.0:10.1f}")
    print(f"{'baseline (NumPy, Program 8)':28} {base8['airfoils_per_second']:11.0f} "
          f"{base8['airfoils_per_second'] / base_rate:10.1f}")
    print(f"max |cl - cl_baseline|: float32 {max_cl:.2e} (median {np.median(cl_errors):.1e}), "
          f"float64 {diff64['max_abs_cl_difference']:.2e}; peak RSS {rss:.0f} MB; "
          f"first call {mine['first_call_seconds']:.1f} s; {result['wall_seconds']:.0f} s")
    one = f", one device {mine_single['cpu_per_wall']:.2f}" if mine_single else ""
    print(f"process cpu/wall during ours: {len(devices)} devices {mine['cpu_per_wall']:.2f}{one}; "
          f"load average {result['load_average']['after'][0]:.1f}")
    print(f"airfoils per CPU-second: ours {per_cpu['ours']:.0f}, baseline "
          f"{per_cpu['baseline']:.0f} (ratio {per_cpu['ratio']:.1f})")
    print(f"targets met: {result['targets_met']}")
    print(f"wrote {args.output}")
    return result


if __name__ == "__main__":
    main()
