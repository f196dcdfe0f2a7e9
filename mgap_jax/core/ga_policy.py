"""The GA in the MGAP loop: approximated action tables as the pause's policy (SPEC 4, 5).

At every pause of level ``j`` each action table of each run is approximated by the GA (Ch. IV)
and PC compares and rolls out the greedy policy of the approximations at the current level's
vertices (Eq. 5.2). What a fit is made from is ``ga.data``:

* ``"region"`` (default): every region of the level has its own fits, made from its own
  vertices. The final controller uses a level's approximation only inside that level's regions
  (and the coarser levels' own fits elsewhere), so a fit has to resolve its region's detail and
  nothing else; measured on ``airfoil-mgap``, the best greedy agreement any genome reached on
  the level-3 data of both regions together was 0.70, against 0.95 on each region alone.
* ``"all"`` (the dissertation's "all vertices learned so far"): one fit per action for the
  whole level, from the current regions' vertices with their current action values and the
  earlier levels' vertices with their final values, except those that a finer level's region
  covers (the finer level holds the same points with newer values).

With ``ga.exclude_goals`` the pseudo-goals are left out of the data: an episode ends there, so
their values are never learned (they keep their initial or carried-over values). The default
keeps them, as the dissertation's "all vertices" does: carried over from the coarser level they
shape the approximation's peak around the goal, and on ``thermal-2d-mgap`` leaving them out
made level 3 miss its success criterion on 4 seeds out of 4 (with ``data = "all"`` and Eq. 4.8).

What the GA minimises is ``ga.fitness`` (:func:`mgap_jax.core.basis.fitness_tables`): the
leave-one-out error of every action table (``"press"``), Eq. 4.8 (``"mse"``), or the greedy
actions the fits keep (``"policy"``: one genome for all action tables of a run's region, the
fraction of its learnable vertices whose greedy action differs from the table's, fitted and
left out). Except with ``"mse"``, a genome that would store as many numbers per action as its
data has points is no approximation and is never chosen. The points are the same at every
pause of a level, so each group's factorisations are kept (:class:`mgap_jax.core.basis.FitnessPlan`)
and every pause's fitness tables are one product per genome; all GAs of the pause run side by
side in one call, and each distinct genome a run chose is fitted to that run's tables in one
more. The fitness tables and the fits are computed run by run, from each run's own rows, so
that a batch of runs gives every run bitwise what it gets alone (a product's rounding depends
on how many data sets it takes at once).

With ``ga.fallback = "tables"`` the driver also scores each region's table policy at every
pause (:meth:`GAPolicy.keep_tables`); a region whose approximated policy succeeds less often by
more than ``ga.fallback_tolerance`` keeps its table. When a level ends, each run keeps the
approximations of its last active pause: the bit strings, the stored numbers (the fits' numbers,
:func:`mgap_jax.core.basis.n_parameters`, plus one per state-action pair of every kept table), the
greedy agreement, and the values at every vertex of the level's regions that the final
controller uses there (SPEC 4, last bullets of Ch. VIII.4.c).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.config import Config, ConfigError
from mgap_jax.core import basis, genetic
from mgap_jax.core.grids import Grid
from mgap_jax.core.learning import float_dtype


@dataclass
class LevelFit:
    """The approximations a run batch ended a level with (leading axes: runs, fit groups,
    actions; a group is one region with ``ga.data = "region"``, the whole level with
    ``"all"``).

    ``q_regions`` are the values the final controller uses in each region: the approximation's,
    or the table's where the region kept its table (``kept_tables``). ``stored_numbers`` counts
    the numbers of the fits that a region of the run uses, plus one number per state-action
    pair of every kept table."""

    genomes: np.ndarray  # (B, G, A) genome indices
    fitness: np.ndarray  # (B, G, A) the chosen genomes' raw fitness (ga.fitness) on the data
    stored_numbers: np.ndarray  # (B,) the fits' numbers, plus the kept tables' pairs
    data_points: int  # points the fits were made from, over the groups
    q_regions: list[np.ndarray]  # per region (B, V_r, A): the values the controller uses
    fits: list[list[list[basis.Fit]]]  # [run][group][action]
    groups: list[list[int]] = field(default_factory=lambda: [[0]])  # regions of each group
    kept_tables: np.ndarray | None = None  # (B, R) the region kept its table
    greedy_agreement: np.ndarray | None = None  # (B,) approximation's greedy = table's
    training_mse: np.ndarray | None = None  # (B, G, A) error on the fitted points
    fit_numbers: np.ndarray | None = None  # (B, G) numbers of each group's fits
    q_fits: list[np.ndarray] | None = None  # per region (B, V_r, A): the fits' own values
    corrections: np.ndarray | None = None  # (B,) vertices where the table's action is kept

    def bit_strings(self, run: int) -> list[str]:
        """The run's genomes, group by group, action by action."""
        return [basis.genome_bits(int(g)) for g in self.genomes[run].reshape(-1)]

    def group_of(self, region: int) -> int:
        return next(g for g, regions in enumerate(self.groups) if region in regions)


@dataclass
class _Done:
    level: int
    points: np.ndarray  # (n, N)
    values: np.ndarray  # (B, n, A)
    goal: np.ndarray  # (n,) pseudo-goals, not data
    boxes: list[Grid]


@dataclass
class _Group:
    """The data of one set of fits: its points, where their values come from, the regions
    whose vertices it predicts, and the points whose greedy action PC judges."""

    points: np.ndarray  # (n, N)
    parts: list[tuple]  # ("region", r, rows) or ("done", done, keep), in the points' order
    regions: list[int]
    judged: np.ndarray  # (n,) bool
    plan: basis.FitnessPlan | bool | None = None  # built at the first pause (False: too big)


@dataclass
class GAPolicy:
    """A :class:`mgap_jax.runs.driver.PolicySource` that approximates the tables with the GA."""

    config: Config
    seeds: Sequence[int]
    done: list[_Done] = field(default_factory=list)
    _level: int = 0
    _groups: list[_Group] | None = None
    _latest: LevelFit | None = None
    levels: dict[int, LevelFit] = field(default_factory=dict)
    _kept: np.ndarray | None = None  # (B, R) regions of the level that keep their tables
    _unusable: list[int] = field(default_factory=list)  # regions no genome can approximate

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

    @property
    def _points(self) -> np.ndarray | None:
        """The points of the level's first group (all of them with ``data = "all"``)."""
        return None if self._groups is None else self._groups[0].points

    # ------------------------------------------------------------------ data of a pause

    def _start_level(self, level: int, regions: Sequence[Grid],
                     goals: Sequence[np.ndarray] | None) -> None:
        """The groups of the level's fits and their points: a region's data rows are its
        vertices (less the pseudo-goals with ``exclude_goals``); with ``data = "all"`` the one
        group adds the earlier levels' vertices that no finer region covers."""
        self._level = level
        self._grids = list(regions)
        if goals is None:
            goals = [np.zeros(grid.size, bool) for grid in regions]
        self._goals = [np.asarray(g, bool) for g in goals]
        exclude = self.config.ga.exclude_goals
        rows = [np.flatnonzero(~g) if exclude else np.arange(g.size) for g in self._goals]
        own = [("region", r, rows[r]) for r in range(len(regions))]
        judged = [~self._goals[r][rows[r]] for r in range(len(regions))]
        if self.config.ga.data == "region":
            self._groups = [
                _Group(points=grid.vertices()[rows[r]], parts=[own[r]], regions=[r],
                       judged=judged[r])
                for r, grid in enumerate(regions)
            ]
        else:
            parts, flags = list(own), list(judged)
            points = [grid.vertices()[rows[r]] for r, grid in enumerate(regions)]
            finer = list(regions)
            for done in reversed(self.done):  # newest first: covered by all finer levels
                keep = np.ones(done.points.shape[0], bool) if not exclude else ~done.goal
                for box in finer:
                    keep &= ~box.contains(done.points)
                parts.append(("done", done, keep))
                points.append(done.points[keep])
                flags.append(np.zeros(int(keep.sum()), bool))
                finer = finer + done.boxes
            self._groups = [_Group(points=np.concatenate(points, axis=0), parts=parts,
                                   regions=list(range(len(regions))),
                                   judged=np.concatenate(flags))]
        self._latest = None
        self._kept = None

    def _data(self, q: np.ndarray, group: int = 0) -> np.ndarray:
        """Values ``(B, A, n)`` at a group's points for the current tables ``q (B, R, V, A)``."""
        values = []
        for kind, source, rows in self._groups[group].parts:
            values.append(q[:, source, rows] if kind == "region" else source.values[:, rows])
        return np.transpose(np.concatenate(values, axis=1), (0, 2, 1))

    # ------------------------------------------------------------------ the pause

    def _fitness(self, group: _Group, x: np.ndarray, ys: np.ndarray, n_actions: int):
        """The raw fitness tables of one group: (B * A, 128), or (B, 128) for ``"policy"``."""
        ga = self.config.ga
        options = dict(max_gene=ga.max_gene, max_basis=ga.max_basis or None,
                       allow_underdetermined=ga.allow_underdetermined, fitness=ga.fitness,
                       n_actions=n_actions)
        weights = group.judged.astype(x.dtype)
        # every pause of a level fits the same points: their factorisations are kept
        # (basis.FitnessPlan), unless they would take more memory than it allows
        if group.plan is None:
            group.plan = basis.FitnessPlan.build(x, **options) or False
        if group.plan:
            raw = np.array(group.plan.tables(ys, weights), np.float64)  # a copy: written below
        else:
            raw = np.array(basis.fitness_tables(x, ys, weights=weights, **options), np.float64)
        if ga.fitness != "mse":  # an approximation stores fewer numbers than its data
            ndim = x.shape[1]
            too_big = [g for g in range(basis.N_GENOMES)
                       if basis.n_parameters(g, ndim) >= x.shape[0]]
            raw[:, too_big] = np.inf
        return raw

    def __call__(self, level: int, regions: Sequence[Grid], q: np.ndarray, visits: np.ndarray,
                 key, active: np.ndarray | None = None,
                 goals: Sequence[np.ndarray] | None = None) -> np.ndarray:
        """The approximated action values ``(B, R, V, A)`` at the regions' vertices.

        ``active (B,)``: the runs still learning (the others keep their earlier fits);
        ``goals``: per region, its pseudo-goals."""
        if level != self._level or self._groups is None:
            self._start_level(level, regions, goals)
        n_runs, n_regions, n_vertices, n_actions = q.shape
        ga = self.config.ga
        policy = ga.fitness == "policy"
        dtype = float_dtype(self.config.run.dtype, strict=False)
        q64 = np.asarray(q, np.float64)
        n_groups = len(self._groups)
        data, raws, usable = [], [], np.ones(n_groups, bool)
        try:
            for g, group in enumerate(self._groups):
                x = np.asarray(group.points, dtype)
                ys = np.asarray(self._data(q64, g).reshape(n_runs * n_actions, -1), dtype)
                # each run's rows alone, as a run alone has them: the products' rounding
                # depends on how many rows they take (the "press" and "mse" tables of a batch
                # differed from the runs' own by up to 4e-7), so a batch would not equal its runs
                raw = np.concatenate([self._fitness(group, x, ys[_rows(b, n_actions)],
                                                    n_actions) for b in range(n_runs)])
                if not np.isfinite(raw).any():  # too few points for any approximation
                    usable[g] = False
                    raw = np.where(np.arange(basis.N_GENOMES) == 0, 0.0, np.inf)[None].repeat(
                        raw.shape[0], axis=0)
                data.append((x, ys))
                raws.append(raw)
            per_set = 1 if policy else n_actions
            raw = np.stack([r.reshape(n_runs, per_set, -1) for r in raws], axis=1)
            tables = basis.penalise(jnp.asarray(raw.reshape(-1, basis.N_GENOMES), dtype),
                                    data[0][0].shape[1], size_penalty=ga.size_penalty,
                                    parsimony=ga.parsimony)
            # per run, from the run's own key: results do not depend on the batch
            keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, 3),
                                                       n_groups * per_set))(
                jnp.asarray(key)[:, 0]
            ).reshape(-1)
            result = genetic.run_many(keys, tables, self.ga_config)
        except ValueError as error:
            raise ConfigError(f"ga: {error}") from None
        best = basis.parsimonious(raw, np.asarray(result.best_index).reshape(
            n_runs, n_groups, per_set), data[0][0].shape[1], size_penalty=ga.size_penalty,
            parsimony=ga.parsimony)
        fitness = np.take_along_axis(raw, best[..., None], axis=-1)[..., 0]
        best = np.broadcast_to(best, (n_runs, n_groups, n_actions)).copy()
        fitness = np.broadcast_to(fitness, best.shape).copy()

        out = np.zeros(q.shape)
        q_regions = [np.zeros((n_runs, grid.size, n_actions)) for grid in self._grids]
        training = np.zeros(best.shape)
        fits: list[list[list[basis.Fit | None]]] = [
            [[None] * n_actions for _ in range(n_groups)] for _ in range(n_runs)]
        # run by run, from the run's own rows: the fits' products depend on how many data
        # sets are fitted together, so fitting the batch's rows at once would not give each
        # run what it gets alone (q_approx up to 1e-5 apart on thermal-2d-mgap)
        for g, (group, (x, ys)) in enumerate(zip(self._groups, data, strict=True)):
            for b in range(n_runs):
                chosen = best[b, g]  # (A,)
                for index in np.unique(chosen):
                    fit, _ = basis.fit_many(x, ys[_rows(b, n_actions)], int(index))
                    rows = chosen == index
                    training[b, g][rows] = np.asarray(fit.mse, np.float64)[rows]
                    for a in np.flatnonzero(rows):
                        fits[b][g][a] = _select(fit, int(a))
                    for r in group.regions:
                        grid = self._grids[r]
                        values = np.asarray(fit.predict(grid.vertices())).T  # (V_r, A)
                        q_regions[r][b] = np.where(rows[None, :], values, q_regions[r][b])
        for r, grid in enumerate(self._grids):
            out[:, r, : grid.size] = q_regions[r]
        ndim = self._grids[0].ndim
        numbers = np.array([[sum(basis.n_parameters(int(i), ndim) for i in best[b, g])
                             if usable[g] else 0 for g in range(n_groups)]
                            for b in range(n_runs)])
        latest = LevelFit(
            genomes=best, fitness=fitness, stored_numbers=numbers.sum(axis=1),
            data_points=int(sum(group.points.shape[0] for group in self._groups)),
            q_regions=q_regions, fits=fits,
            groups=[list(group.regions) for group in self._groups],
            training_mse=training, fit_numbers=numbers,
        )
        self._unusable = [r for g, group in enumerate(self._groups) if not usable[g]
                          for r in group.regions]
        self._latest = _merge(self._latest, latest, active)
        return out

    def keep_tables(self, kept: np.ndarray, active: np.ndarray) -> None:
        """Record, for the regions still learning (``active (B, R)``), whether they keep their
        tables (``kept (B, R)``): their approximated policy did worse in PC than the table's
        by more than ``ga.fallback_tolerance`` at this pause (or no genome could approximate
        their data)."""
        kept, active = np.asarray(kept, bool).copy(), np.asarray(active, bool)
        kept[:, self._unusable] = True
        if self._kept is None or self._kept.shape != kept.shape:
            self._kept = np.zeros(kept.shape, bool)
        self._kept = np.where(active, kept, self._kept)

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
        latest, self._latest, self._groups = self._latest, None, None
        n_runs, _, n_actions = latest.genomes.shape
        kept = np.zeros((n_runs, len(regions)), bool) if self._kept is None else self._kept
        kept[:, self._unusable] = True
        tables = [np.asarray(q[:, r, : grid.size], np.float64) for r, grid in enumerate(regions)]
        learnable = [~goal for goal in self._goals]
        differs = [(np.argmax(fits, axis=-1) != np.argmax(table, axis=-1)) & keep[None, :]
                   for fits, table, keep in zip(latest.q_regions, tables, learnable, strict=True)]
        total = sum(int(keep.sum()) for keep in learnable)
        latest.greedy_agreement = 1.0 - sum(d.sum(axis=1) for d in differs) / max(total, 1)
        latest.q_fits = [values.copy() for values in latest.q_regions]
        corrections = np.zeros((n_runs, len(regions)), np.int64)
        if self.config.ga.corrections:
            # the table's greedy action where the fits' differs, two numbers a vertex (which
            # and its action); a group whose fits and corrections would store as many numbers
            # as its tables keeps the tables
            corrections = np.stack([d.sum(axis=1) for d in differs], axis=1)
            kept = kept & np.asarray(self._unusable_mask(len(regions)))[None, :]
            for g, served in enumerate(latest.groups):
                cost = latest.fit_numbers[:, g] + 2 * corrections[:, served].sum(axis=1)
                pairs = sum(regions[r].size for r in served) * n_actions
                kept[:, served] |= (cost >= pairs)[:, None]
        stored = np.zeros(n_runs, np.int64)
        for g, served in enumerate(latest.groups):
            used = ~kept[:, served].all(axis=1)
            stored += np.where(used, latest.fit_numbers[:, g], 0)
        for r, grid in enumerate(regions):
            corrected = np.where(differs[r][..., None], tables[r], latest.q_regions[r])
            latest.q_regions[r] = np.where(kept[:, r, None, None], tables[r], corrected
                                           if self.config.ga.corrections
                                           else latest.q_regions[r])
            corrections[:, r] = np.where(kept[:, r], 0, corrections[:, r])
            stored += kept[:, r] * (grid.size * n_actions) + 2 * corrections[:, r]
        latest.kept_tables = kept.copy()
        latest.corrections = corrections.sum(axis=1)
        latest.stored_numbers = stored
        self._kept = None
        self.levels[level] = latest
        return latest

    def _unusable_mask(self, n_regions: int) -> np.ndarray:
        mask = np.zeros(n_regions, bool)
        mask[self._unusable] = True
        return mask


def _rows(run: int, n_actions: int) -> slice:
    """The rows of one run's action tables in a ``(B * A, n)`` array of data sets."""
    return slice(run * n_actions, (run + 1) * n_actions)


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
        groups=new.groups,
        training_mse=pick(old.training_mse, new.training_mse),
        fit_numbers=pick(old.fit_numbers, new.fit_numbers),
    )
