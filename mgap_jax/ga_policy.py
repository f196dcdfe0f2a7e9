"""The GA in the MGAP loop: approximated action tables as the pause's policy (SPEC 4, 5).

At every pause of level ``j`` each action table of each run is approximated by the GA (Ch. IV)
from all vertices learned so far: the vertices of the current level's regions with their current
action values, and the vertices of earlier levels with their final values, except those that a
finer level's region covers (the finer level holds the same points with newer values). With
``ga.exclude_goals`` the pseudo-goals are left out too: an episode ends there, so their values
are never learned (they keep their initial or carried-over values). The default keeps them, as
the dissertation's "all vertices" does: carried over from the coarser level they shape the
approximation's peak around the goal, and on ``thermal-2d-mgap`` leaving them out made level 3
miss its success criterion on 4 seeds out of 4. The approximation gives a value, and a greedy
action, at every vertex either way. PC then
compares and rolls out the greedy policy of the approximations at the current level's vertices
(Eq. 5.2). The points are the same at every pause of a level, so the fitness tables of all
``B x 2N`` tables are one compiled call per level, and each distinct chosen genome is fitted to
all of them in one more.

When a level ends, each run keeps the approximations of its last active pause: the bit strings
per action, the stored numbers (centres + weights, :func:`mgap_jax.basis.n_parameters`) and the
approximated action values at every vertex of the level's regions, which the final controller
uses inside that level's regions (SPEC 4, last bullets of Ch. VIII.4.c).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax import basis, genetic
from mgap_jax.config import Config, ConfigError
from mgap_jax.grids import Grid


@dataclass
class LevelFit:
    """The approximations a run batch ended a level with (leading axes: runs, actions)."""

    genomes: np.ndarray  # (B, A) genome indices
    fitness: np.ndarray  # (B, A) mean squared error on the data
    stored_numbers: np.ndarray  # (B,) centres + weights over the actions
    data_points: int  # points the fits were made from
    q_regions: list[np.ndarray]  # per region (B, V_r, A): approximated values at its vertices
    fits: list[list[basis.Fit]]  # [run][action]

    def bit_strings(self, run: int) -> list[str]:
        return [basis.genome_bits(int(g)) for g in self.genomes[run]]


@dataclass
class _Done:
    level: int
    points: np.ndarray  # (n, N)
    values: np.ndarray  # (B, n, A)
    goal: np.ndarray  # (n,) pseudo-goals, not data
    boxes: list[Grid]


@dataclass
class GAPolicy:
    """A :class:`mgap_jax.driver.PolicySource` that approximates the tables with the GA."""

    config: Config
    seeds: Sequence[int]
    done: list[_Done] = field(default_factory=list)
    _level: int = 0
    _points: np.ndarray | None = None
    _latest: LevelFit | None = None
    _plan: basis.FitnessPlan | bool | None = None  # of the level's points (False: too big)
    pauses: int = 0
    levels: dict[int, LevelFit] = field(default_factory=dict)

    def __post_init__(self):
        ga = self.config.ga
        self.ga_config = genetic.GAConfig(
            population=ga.population,
            max_generations=ga.max_generations,
            stall_generations=ga.stall_generations,
        )
        try:
            self.ga_config.validate()
        except ValueError as error:
            raise ConfigError(f"ga: {error}") from None

    # ------------------------------------------------------------------ data of a pause

    def _start_level(self, level: int, regions: Sequence[Grid],
                     goals: Sequence[np.ndarray] | None) -> None:
        """The points of the level: the current regions' learnable vertices first, then the
        earlier levels' learnable vertices that no finer region covers."""
        self._level = level
        self._grids = list(regions)
        if goals is None:
            goals = [np.zeros(grid.size, bool) for grid in regions]
        self._goals = [np.asarray(g, bool) for g in goals]
        self._rows = [np.flatnonzero(~g) for g in self._goals]
        parts = [grid.vertices()[rows] for grid, rows in zip(regions, self._rows, strict=True)]
        self._old_rows = []
        finer = list(regions)
        for done in reversed(self.done):  # newest first: a level is covered by all finer ones
            keep = ~done.goal
            for box in finer:
                keep &= ~box.contains(done.points)
            parts.append(done.points[keep])
            self._old_rows.append((done, keep))
            finer = finer + done.boxes
        self._points = np.concatenate(parts, axis=0)
        self._latest = None
        self._plan = None  # the fitness plan of these points, built at the first pause

    def _data(self, q: np.ndarray) -> np.ndarray:
        """Values ``(B, A, n)`` at the level's points for the current tables ``q (B, R, V, A)``."""
        parts = [q[:, r, rows] for r, rows in enumerate(self._rows)]
        parts += [done.values[:, keep] for done, keep in self._old_rows]
        values = np.concatenate(parts, axis=1)  # (B, n, A)
        return np.transpose(values, (0, 2, 1))

    # ------------------------------------------------------------------ the pause

    def __call__(self, level: int, regions: Sequence[Grid], q: np.ndarray, visits: np.ndarray,
                 key, active: np.ndarray | None = None,
                 goals: Sequence[np.ndarray] | None = None) -> np.ndarray:
        """The approximated action values ``(B, R, V, A)`` at the regions' vertices.

        ``active (B,)``: the runs still learning (the others keep their earlier fits);
        ``goals``: per region, its pseudo-goals (left out of the data)."""
        if level != self._level or self._points is None:
            self._start_level(level, regions, goals if self.config.ga.exclude_goals else None)
        n_runs, n_regions, n_vertices, n_actions = q.shape
        ys = self._data(np.asarray(q, np.float64)).reshape(n_runs * n_actions, -1)
        ga = self.config.ga
        dtype = jnp.float64 if self.config.run.dtype == "float64" else jnp.float32
        x = np.asarray(self._points, dtype)
        ys = np.asarray(ys, dtype)
        options = dict(max_gene=ga.max_gene, max_basis=ga.max_basis or None,
                       allow_underdetermined=ga.allow_underdetermined,
                       size_penalty=ga.size_penalty)
        try:
            # every pause of a level fits the same points: their factorisations are kept
            # (basis.FitnessPlan), unless they would take more memory than it allows
            if self._plan is None:
                self._plan = basis.FitnessPlan.build(x, **options) or False
            if self._plan:
                tables = self._plan.tables(ys)
            else:
                tables = basis.fitness_tables(x, ys, **options)
            # per run, from the run's own key: results do not depend on the batch
            keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, 3), n_actions))(
                jnp.asarray(key)[:, 0]
            ).reshape(-1)
            result = genetic.run_many(keys, tables, self.ga_config)
        except ValueError as error:
            raise ConfigError(f"ga: {error}") from None
        best = np.asarray(result.best_index).reshape(n_runs, n_actions)
        fits: dict[int, basis.Fit] = {}
        out = np.zeros(q.shape)
        q_regions = [np.zeros((n_runs, grid.size, n_actions)) for grid in self._grids]
        chosen = best.reshape(-1)
        for index in np.unique(chosen):
            fit, _ = basis.fit_many(x, ys, int(index))
            fits[int(index)] = fit
            rows = chosen == index
            for r, grid in enumerate(self._grids):
                values = np.asarray(fit.predict(grid.vertices()))  # (B * A, V_r)
                values = values.reshape(n_runs, n_actions, -1).transpose(0, 2, 1)
                mask = rows.reshape(n_runs, n_actions)[:, None, :]
                q_regions[r] = np.where(mask, values, q_regions[r])
        for r, grid in enumerate(self._grids):
            out[:, r, : grid.size] = q_regions[r]
        fitness = np.asarray(result.best_fitness, np.float64).reshape(n_runs, n_actions)
        ndim = x.shape[1]
        stored = np.array([sum(basis.n_parameters(int(g), ndim) for g in row) for row in best])
        latest = LevelFit(
            genomes=best, fitness=fitness, stored_numbers=stored, data_points=int(x.shape[0]),
            q_regions=q_regions,
            fits=[[_select(fits[int(best[b, a])], b * n_actions + a) for a in range(n_actions)]
                  for b in range(n_runs)],
        )
        self._latest = _merge(self._latest, latest, active)
        self.pauses += 1
        return out

    # ------------------------------------------------------------------ end of a level

    def level_finished(self, level: int, regions: Sequence[Grid], q: np.ndarray) -> LevelFit:
        """Store the level's final tables as data for the next levels; return its fits.

        ``q`` is ``(B, R, V, A)`` as learned (padded vertices past each region's size)."""
        if self._latest is None or self._level != level:
            raise RuntimeError(f"level {level} finished without a GA pause")
        points = np.concatenate([grid.vertices() for grid in regions], axis=0)
        values = np.concatenate(
            [np.asarray(q[:, r, : grid.size], np.float64) for r, grid in enumerate(regions)],
            axis=1,
        )
        goal = np.concatenate(self._goals)
        self.done.append(_Done(level=level, points=points, values=values, goal=goal,
                               boxes=list(regions)))
        latest, self._latest, self._points = self._latest, None, None
        self.levels[level] = latest
        return latest


def _select(fit: basis.Fit, row: int) -> basis.Fit:
    """The fit of one data set out of a fit of several."""
    return basis.Fit(lo=fit.lo, hi=fit.hi, coef=fit.coef[row], mse=fit.mse[row], index=fit.index)


def _merge(old: LevelFit | None, new: LevelFit, active: np.ndarray | None) -> LevelFit:
    """Keep ``old`` for the runs that were no longer learning at this pause."""
    if old is None or active is None or active.all():
        return new
    keep = ~np.asarray(active, bool)  # (B,)

    def pick(a, b):
        return np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return LevelFit(
        genomes=pick(old.genomes, new.genomes),
        fitness=pick(old.fitness, new.fitness),
        stored_numbers=pick(old.stored_numbers, new.stored_numbers),
        data_points=new.data_points,
        q_regions=[pick(a, b) for a, b in zip(old.q_regions, new.q_regions, strict=True)],
        fits=[o if k else n for o, n, k in zip(old.fits, new.fits, keep, strict=True)],
    )
