"""Time of the GA function approximation (mgap_jax.core.basis + mgap_jax.core.genetic) against a
baseline
that evaluates every individual the straightforward way in NumPy, as MATLAB's ``ga`` would.

Usage: ``python benchmarks/ga_fit.py [--quick] [--full-baseline]``; writes
``benchmarks/results/ga.json`` (atomically) and prints a short table.

Both sides compute the package's default fitness, the leave-one-out (PRESS) error; our side's
Eq. 4.8 tables (``fitness="mse"``) are timed in the same run beside it (``seconds_mse``).

Cases:

* ``2d``: four action tables on the same 8,129 scattered 2-D points (the size of the
  dissertation's level-1 + level-2 airfoil table), smooth action values with N(0, 1e-3^2) noise;
  one full GA (Table I settings) per table, all genes allowed;
* ``4d``: four tables on 1,000 scattered 4-D points, the gene capped at 6.

Our side, per case: ``basis.fitness_tables`` (the fitness of all 128 genomes on the four tables
in one compiled call) followed by ``genetic.run_many`` (the four GAs side by side in one call),
in the package's default float32. Timed as the median of several repetitions after a first
call that includes compilation (reported as ``first_call_seconds``). ``peak_rss_mb`` is the
process's peak resident memory after our side has run and before the baseline starts.

Baseline, per case: the same GA trajectory (same random numbers) with each individual's
fitness computed the straightforward way: build its design matrix with NumPy/SciPy, take its
SVD and the leave-one-out residuals from the hat matrix's diagonal (the interpolation families
take the two nearest data at each knot from a k-d tree and evaluate the interpolant and its
left-out predictions; no least squares). The GA's elites keep their fitness (MATLAB's
``stepGA`` does not re-evaluate them), so a run of ``G`` generations evaluates
``40 + 38 G`` individuals per table. By default each distinct (table, genome) is timed as the
median of 3 evaluations (one when it takes over 0.5 s) and the baseline time is the sum over
every evaluation of its genome's time (the design and the solve do not depend on the values,
only on the genome and the points);
``--full-baseline`` instead runs every evaluation one after another (about half an hour for the
2-D case). Before timing, the baseline's fitness of every table's best genome is checked
against ours.
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import resource
import statistics
import sys
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from qlearning_throughput import machine  # noqa: E402

from mgap_jax.atomic import write_json_atomically  # noqa: E402
from mgap_jax.core import basis, genetic  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "ga.json"
TABLES = 4
NOISE = 1e-3


# --------------------------------------------------------------------------- data


def data_2d(n=8129, seed=0):
    """Four smooth action-value-like tables over a (thickness, camber)-like box."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([10.0, 0.0], [18.0, 5.0], (n, 2))
    goal = np.array([14.0, 2.5])
    moves = np.array([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5], [0.0, -0.5]])
    ys = []
    for d in moves:
        r2 = np.sum(((x + d - goal) / [4.0, 2.5]) ** 2, axis=1)
        smooth = np.exp(-r2) - 0.1 * np.sin(x[:, 0]) * np.cos(x[:, 1])
        ys.append(smooth + NOISE * rng.normal(size=n))
    return x, np.stack(ys)


def data_4d(n=1000, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, 4))
    ys = []
    for k in range(TABLES):
        ys.append(np.sin(x @ np.array([1.0, 0.5, -0.5, 0.25]) + k)
                  + 0.3 * x[:, k] ** 2 + NOISE * rng.normal(size=n))
    return x, np.stack(ys)


# --------------------------------------------------------------------------- our side


def ours(x, ys, max_gene, keys, fitness=basis.DEFAULT_FITNESS):
    table = basis.fitness_tables(x, ys, max_gene=max_gene, fitness=fitness)
    result = genetic.run_many(keys, table)
    jax.block_until_ready(result.best_fitness)
    return table, result


def time_ours(x, ys, max_gene, keys, repetitions, fitness=basis.DEFAULT_FITNESS):
    began = time.perf_counter()
    table, result = ours(x, ys, max_gene, keys, fitness)
    first = time.perf_counter() - began
    seconds = []
    for _ in range(repetitions):
        began = time.perf_counter()
        ours(x, ys, max_gene, keys, fitness)
        seconds.append(time.perf_counter() - began)
    return table, result, first, seconds


def trajectories(keys, table):
    """Populations of each table's GA, generation by generation, exactly as ``run_many`` runs
    them (same key derivation); returns, per table, the genomes evaluated (initial population
    and every generation's children) and the number of generations."""
    config = genetic.DEFAULT_CONFIG
    out = []
    for key, row in zip(keys, table, strict=True):
        k_init, k_gens = jax.random.split(key)
        state = genetic.init(k_init, row, config)
        evaluated = list(np.asarray(genetic.genome_index(state.population)))
        while not bool(state.done):
            state = genetic.generation(jax.random.fold_in(k_gens, state.generation), state, row,
                                       config)
            children = np.asarray(genetic.genome_index(state.population))[config.elites:]
            evaluated.extend(children)
        out.append((evaluated, int(state.generation)))
    return out


# --------------------------------------------------------------------------- the baseline


class NumpyFitness:
    """Straightforward per-individual fitness in NumPy/SciPy (float64), written from Table II
    and SPEC 4 independently of mgap_jax.core.basis: Eq. 4.8 (``"mse"``) or the leave-one-out error
    (``"press"``: for least squares an SVD of the design, ``e_i / (1 - h_ii)`` with the hat
    matrix's diagonal from its kept left singular vectors; for interpolation every knot's two
    nearest points from a k-d tree, the left-out prediction replacing the knots whose nearest
    point is the one left out)."""

    def __init__(self, x, fitness=basis.DEFAULT_FITNESS):
        self.fitness = fitness
        self.x = np.asarray(x, np.float64)
        self.n, self.ndim = self.x.shape
        lo, hi = self.x.min(axis=0), self.x.max(axis=0)
        ext = np.where(hi > lo, hi - lo, 1.0)
        self.t = (2.0 * self.x - (lo + hi)) / ext
        self.u = (self.t + 1.0) / 2.0
        self.wscale = 2.0 * (hi - lo) / np.linalg.norm(hi - lo)

    def _legendre(self, b):
        vander = [np.polynomial.legendre.legvander(self.t[:, a], b)
                  * np.sqrt(2 * np.arange(b + 1) + 1) for a in range(self.ndim)]
        cols = []
        for k in itertools.product(range(b + 1), repeat=self.ndim):
            if sum(k) <= b:
                cols.append(np.prod([vander[a][:, k[a]] for a in range(self.ndim)], axis=0))
        return np.stack(cols, axis=1)

    def _trig(self, b):
        theta = np.pi * self.t
        cols = []
        for k in itertools.product(range(b + 1), repeat=self.ndim):
            if sum(k) > b:
                continue
            choices = [[np.ones(self.n)] if ka == 0
                       else [np.cos(ka * theta[:, a]), np.sin(ka * theta[:, a])]
                       for a, ka in enumerate(k)]
            for combo in itertools.product(*choices):
                cols.append(np.prod(combo, axis=0))
        return np.stack(cols, axis=1)

    def _knots(self, b):
        axis = np.linspace(0.0, 1.0, b + 2)
        mesh = np.meshgrid(*([axis] * self.ndim), indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1), axis

    def _rbf(self, family, b):
        centres, _ = self._knots(b)
        d = (self.u[:, None, :] - centres[None, :, :]) * self.wscale
        wr = np.sqrt(np.sum(d * d, axis=2))
        if family == basis.LINEAR_RBF:
            return -wr
        if family == basis.CUBIC_RBF:
            return wr**3
        if family == basis.GAUSSIAN_RBF:
            return np.exp(-(wr**2) / basis.SIGMA**2)
        return np.sqrt(wr**2 + basis.SIGMA**2)

    def _interp(self, family, b, y):
        knots, axis = self._knots(b)
        _, found = cKDTree(self.u).query(knots, k=2)
        nearest, second = found[:, 0], found[:, 1]
        values = y[nearest].reshape((b + 2,) * self.ndim)
        eye = np.eye(b + 2)
        cards = []
        for a in range(self.ndim):
            if family == basis.SPLINE_INTERP and b + 2 >= 3:
                cards.append(CubicSpline(axis, eye, bc_type="natural")(self.u[:, a]))
            else:
                cards.append(np.stack([np.interp(self.u[:, a], axis, e) for e in eye], axis=1))
        pred = values
        for a in range(self.ndim):  # contract the leading axis with the axis-a cardinals
            pred = np.einsum("i...,pi->p..." if a == 0 else "pi...,pi->p...", pred, cards[a])
        if self.fitness == "mse":
            return pred
        digits = np.unravel_index(np.arange(len(knots)), (b + 2,) * self.ndim)
        weight = np.prod([cards[a][nearest, digits[a]] for a in range(self.ndim)], axis=0)
        left_out = pred.copy()
        np.add.at(left_out, nearest, weight * (y[second] - y[nearest]))
        return left_out

    def __call__(self, index, y):
        family, b = divmod(int(index), basis.N_SIZES)
        if family in (basis.LINEAR_INTERP, basis.SPLINE_INTERP):
            pred = self._interp(family, b, y)
            return float(np.mean((y - pred) ** 2))
        if family == basis.POLYNOMIAL:
            phi = self._legendre(b)
        elif family == basis.TRIGONOMETRIC:
            phi = self._trig(b)
        else:
            phi = self._rbf(family, b)
        if self.fitness == "mse":
            coef = np.linalg.lstsq(phi, y, rcond=None)[0]
            return float(np.mean((y - phi @ coef) ** 2))
        u, s, _ = np.linalg.svd(phi, full_matrices=False)
        u = u[:, s > np.finfo(np.float64).eps * max(phi.shape) * s[0]]
        gap = 1.0 - np.sum(u * u, axis=1)
        if np.any(gap <= np.sqrt(np.finfo(np.float32).eps)):  # an interpolated point
            return float("inf")
        return float(np.mean(((y - u @ (u.T @ y)) / gap) ** 2))


def time_baseline(x, ys, runs, max_gene, full, repetitions=3):
    fitness = NumpyFitness(x, basis.DEFAULT_FITNESS)
    ys = np.asarray(ys, np.float64)
    total, evaluations, distinct = 0.0, 0, 0
    for y, (evaluated, _) in zip(ys, runs, strict=True):
        evaluations += len(evaluated)
        if full:
            began = time.perf_counter()
            for g in evaluated:
                if g % basis.N_SIZES <= max_gene:
                    fitness(g, y)
            total += time.perf_counter() - began
            continue
        counts = Counter(int(g) for g in evaluated)
        distinct += len(counts)
        for g, count in counts.items():
            if g % basis.N_SIZES > max_gene:  # infeasible: never built
                continue
            times = []
            for _ in range(repetitions):
                began = time.perf_counter()
                fitness(g, y)
                times.append(time.perf_counter() - began)
                if times[-1] > 0.5:  # slow ones are steady; one run is enough
                    break
            total += count * statistics.median(times)
    return total, evaluations, distinct


def check_baseline(x, ys, result, table):
    """The baseline's fitness of each table's best genome against ours."""
    fitness = NumpyFitness(x, basis.DEFAULT_FITNESS)
    out = []
    for d, index in enumerate(np.asarray(result.best_index)):
        theirs = fitness(int(index), np.asarray(ys[d], np.float64))
        mine = float(table[d, int(index)])
        # float32 against float64: agree to 1e-3 relative, or to float32 round-off of the
        # values' mean square for fits near round-off
        scale = float(np.mean(np.asarray(ys[d], np.float64) ** 2))
        agrees = abs(mine - theirs) <= 1e-3 * abs(theirs) + 1e-5 * scale
        out.append(dict(genome=basis.genome_bits(int(index)), ours=mine, numpy=theirs,
                        agrees=bool(agrees)))
    return out


# --------------------------------------------------------------------------- main


def run_case(name, x, ys, max_gene, repetitions, full, seed=0):
    keys = jax.random.split(jax.random.key(seed), TABLES)
    # Eq. 4.8's tables beside the default's, for the record of what the default costs
    _, _, _, seconds_mse = time_ours(x, ys, max_gene, keys, repetitions, fitness="mse")
    table, result, first, seconds = time_ours(x, ys, max_gene, keys, repetitions)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    runs = trajectories(keys, table)
    best = np.asarray(result.best_index)
    for d, (_, generations) in enumerate(runs):
        assert generations == int(result.generations[d]), "trajectory differs from run_many"
    check = check_baseline(x, ys, result, table)
    if not all(c["agrees"] for c in check):
        raise SystemExit(f"[{name}] the baseline's fitness disagrees with ours: {check}")
    print(f"[{name}] ours {statistics.median(seconds):.2f} s (first {first:.1f} s); "
          "timing the baseline ...", file=sys.stderr)
    baseline, evaluations, distinct = time_baseline(x, ys, runs, max_gene, full)
    mine = statistics.median(seconds)
    return dict(
        points=int(x.shape[0]), ndim=int(x.shape[1]), tables=TABLES, max_gene=max_gene,
        dtype=str(table.dtype),
        fitness=basis.DEFAULT_FITNESS,
        seconds=mine, seconds_all=seconds, first_call_seconds=first,
        seconds_mse=statistics.median(seconds_mse), seconds_mse_all=seconds_mse,
        baseline_seconds=baseline, ratio=baseline / mine,
        baseline_mode="every evaluation" if full else "per-genome median x evaluations",
        baseline_evaluations=evaluations, baseline_distinct_genomes=distinct or None,
        peak_rss_mb=rss,
        generations=[g for _, g in runs],
        best_genomes=[basis.genome_bits(int(i)) for i in best],
        best_descriptions=[basis.describe(int(i), x.shape[1]) for i in best],
        best_fitness=[float(v) for v in np.asarray(result.best_fitness)],
        check=check,
    )


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="smaller data (1,000 2-D points, 300 4-D points)")
    parser.add_argument("--full-baseline", action="store_true",
                        help="run every baseline evaluation (slow) instead of timing each genome")
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.repetitions < 1:
        parser.error("--repetitions must be at least 1")
    began = time.perf_counter()
    load_before = os.getloadavg()
    x2, y2 = data_2d(1000 if args.quick else 8129)
    x4, y4 = data_4d(300 if args.quick else 1000)
    cast = np.dtype(jnp.asarray(0.0).dtype)
    cases = {
        "2d": run_case("2d", x2.astype(cast), y2.astype(cast), 15, args.repetitions,
                       args.full_baseline),
        "4d": run_case("4d", x4.astype(cast), y4.astype(cast), 6, args.repetitions,
                       args.full_baseline),
    }
    main_case = cases["2d"]
    result = dict(
        seconds=main_case["seconds"],
        baseline_seconds=main_case["baseline_seconds"],
        ratio=main_case["ratio"],
        peak_rss_mb=max(c["peak_rss_mb"] for c in cases.values()),
        seconds_4d=cases["4d"]["seconds"],
        targets=dict(seconds=5.0, ratio=20.0, peak_rss_mb=4096.0, seconds_4d=10.0),
        cases=cases,
        quick=args.quick,
        jax=jax.__version__, numpy=np.__version__, devices=[str(d) for d in jax.devices()],
        machine=machine(), load_average_before=load_before,
        load_average_after=os.getloadavg(),
        wall_seconds=time.perf_counter() - began,
        date=datetime.now(UTC).isoformat(timespec="seconds"),
        platform=platform.platform(),
    )
    write_json_atomically(args.output, result)
    print(f"{'case':6} {'ours s':>8} {'first s':>8} {'baseline s':>11} {'ratio':>7} "
          f"{'rss MB':>7}  best genomes")
    for name, c in cases.items():
        print(f"{name:6} {c['seconds']:8.2f} {c['first_call_seconds']:8.1f} "
              f"{c['baseline_seconds']:11.1f} {c['ratio']:7.1f} {c['peak_rss_mb']:7.0f}  "
              f"{' '.join(c['best_genomes'])}")
    print(f"wrote {args.output}")
    return result


if __name__ == "__main__":
    main()
