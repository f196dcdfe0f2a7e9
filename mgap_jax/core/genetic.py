"""The bitstring genetic algorithm of Ch. IV with MATLAB ``ga`` semantics, as pure JAX functions.

A genome is ``n_bits = 7`` bits, most significant first: bits 1-3 pick the basis family
(0..7), bits 4-7 the size (0..15), so a genome is the integer ``family * 16 + size`` in
``0..127`` (:func:`genome_index`, :func:`index_bits`). Fitness comes from a precomputed table
``fitness_table (128,)`` (lower is better; ``+inf`` marks an infeasible genome, ``NaN`` is read
as ``+inf``), so a whole population's fitness is one gather.

One generation follows MATLAB's ``stepGA`` (Table I settings):

1. rank fitness scaling (``fitscalingrank``): the ``k``-th best individual gets the raw score
   ``1 / sqrt(k)``; scores are normalized so that the expectations sum to the number of parents
   needed, ``2 * n_crossover + n_mutation`` (68 with the defaults). Ties are ranked in population
   order (MATLAB's ``sort`` is stable); ``+inf`` ranks last;
2. stochastic-uniform selection (``selectionstochunif``): one uniform start ``u`` in ``[0, 1)``
   and pointers ``u, u + 1, ..., u + n - 1`` along the cumulative expectation line; each pointer
   picks the first individual whose cumulative expectation exceeds it. The parents are then
   shuffled (``stepGA``'s ``randperm``, against locality effects);
3. the first ``2 * n_crossover`` parents pair up for scattered crossover (``crossoverscattered``:
   each bit from the first parent where a uniform random mask is set, probability 1/2, else from
   the second); the remaining ``n_mutation`` parents are mutated by flipping each bit with
   probability ``mutation_rate`` (``mutationuniform`` on bitstrings);
4. the next population is ``[elites; crossover children; mutation children]``, the elites being
   the ``elites`` best individuals of the current generation, copied unchanged.

``n_crossover = round(crossover_fraction * (population - elites))`` with MATLAB's rounding
(half away from zero): 30 crossover and 8 mutation children with the defaults.

Stopping (MATLAB ``gaisdone``, ``StallTest = 'averageChange'``): with ``b[g]`` the best fitness
after generation ``g`` (``b[0]`` the initial population) and ``W = stall_generations``, the run
stops after generation ``g`` when ``g > W`` and the average relative change of the best fitness
over the last ``W`` generations is at most the tolerance,

    (b[g - W] - b[g]) / (W * (1 + |b[g - W]|)) <= tolerance,

(the ``1 +`` guards the relative change near zero fitness, as MATLAB's relative tests do), or
when ``g = max_generations``. A run whose best never improves therefore stops after generation
``W + 1 = 51``, as the dissertation's runs do. ``b`` is non-increasing (elitism), so the change is
never negative; ``inf -> inf`` counts as no change and ``inf -> finite`` as an infinite one.

Infeasible genomes rank last in the scaling and are never reported as best while the table has
a feasible genome: a run that never met a feasible genome (possible only when they are rare)
reports the table's best feasible genome instead.

Everything is pure over explicit state (:class:`GAState`, optax style); :func:`run` jits one
``lax.while_loop`` over generations, :func:`run_many` vmaps it over several fitness tables (the
``2N`` action tables, several runs) in one call. The random stream of generation ``g`` is
``fold_in(key, g)``, so results do not depend on batching.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core.learning import float_dtype

FAMILY_BITS = 3
SIZE_BITS = 4


class GAConfig(NamedTuple):
    """GA settings (Table I; MATLAB ``ga`` option names in brackets).

    Attributes:
      population: individuals per generation [PopulationSize].
      elites: best individuals copied unchanged into the next generation [EliteCount].
      crossover_fraction: share of the non-elite children made by crossover
        [CrossoverFraction]; the rest are mutation children.
      max_generations: most generations after the initial population [MaxGenerations].
      stall_generations: stall window ``W`` [MaxStallGenerations].
      tolerance: average relative change below which the run has stalled [FunctionTolerance].
      mutation_rate: probability that a mutation child's bit flips.
      n_bits: genome length; fitness tables have ``2 ** n_bits`` entries.
    """

    population: int = 40
    elites: int = 2
    crossover_fraction: float = 0.8
    max_generations: int = 100
    stall_generations: int = 50
    tolerance: float = 1e-6
    mutation_rate: float = 0.01
    n_bits: int = 7

    @property
    def n_crossover(self) -> int:
        """Crossover children per generation (MATLAB rounding, half away from zero)."""
        return int(math.floor(self.crossover_fraction * (self.population - self.elites) + 0.5))

    @property
    def n_mutation(self) -> int:
        """Mutation children per generation."""
        return self.population - self.elites - self.n_crossover

    @property
    def n_parents(self) -> int:
        """Parents selected per generation: two per crossover child, one per mutation child."""
        return 2 * self.n_crossover + self.n_mutation

    @property
    def n_genomes(self) -> int:
        """Number of distinct genomes, the length of a fitness table."""
        return 2**self.n_bits

    def validate(self) -> None:
        """Raise ``ValueError`` on inconsistent settings."""
        if self.population < 2:
            raise ValueError(f"population must be at least 2, got {self.population}")
        if not 0 <= self.elites < self.population:
            raise ValueError(f"elites must lie in [0, population), got {self.elites}")
        if not 0.0 <= self.crossover_fraction <= 1.0:
            raise ValueError(f"crossover_fraction must lie in [0, 1]: {self.crossover_fraction}")
        if self.max_generations < 1 or self.stall_generations < 1:
            raise ValueError("max_generations and stall_generations must be positive")
        if not 0.0 <= self.mutation_rate <= 1.0:
            raise ValueError(f"mutation_rate must lie in [0, 1], got {self.mutation_rate}")
        if self.tolerance < 0:
            raise ValueError(f"tolerance must be non-negative, got {self.tolerance}")
        if self.n_bits < 1:
            raise ValueError(f"n_bits must be positive, got {self.n_bits}")


DEFAULT_CONFIG = GAConfig()


class GAState(NamedTuple):
    """State of one GA run (arrays; batched with a leading axis in :func:`run_many`).

    Attributes:
      population: ``(P, n_bits)`` bool genomes.
      fitness: ``(P,)`` their fitness (``+inf`` infeasible).
      best_genome: ``(n_bits,)`` bool, best genome so far.
      best_fitness: ``()`` its fitness.
      generation: ``()`` int32, generations done after the initial population.
      stall: ``()`` int32, generations since the best fitness last decreased (informational;
        the stop rule is the windowed average change, see the module docstring).
      best_history: ``(max_generations + 1,)`` best fitness per generation (index 0: initial
        population), ``NaN`` past the current generation.
      mean_history: same, mean fitness over the feasible (finite) individuals (``NaN`` if none).
      distance_history: same, mean pairwise Hamming distance between individuals.
      done: ``()`` bool, a stop rule has fired.
    """

    population: jax.Array
    fitness: jax.Array
    best_genome: jax.Array
    best_fitness: jax.Array
    generation: jax.Array
    stall: jax.Array
    best_history: jax.Array
    mean_history: jax.Array
    distance_history: jax.Array
    done: jax.Array


class GAResult(NamedTuple):
    """Outcome of :func:`run` (host values, histories trimmed to ``generations + 1``).

    From :func:`run_many` every field has a leading axis of data sets and the histories keep
    their full length, ``NaN`` past each run's last generation; :meth:`unstack` splits such a
    result into trimmed per-data-set results.

    Attributes:
      best_index: genome index ``family * 16 + size`` of the best genome.
      best_genome: ``(n_bits,)`` bool, its bits.
      best_fitness: its fitness.
      generations: generations run after the initial population.
      stalled: the stall rule stopped the run before the generation limit.
      best_history, mean_history, distance_history: per generation, index 0 the initial
        population.
      population, fitness: the final population and its fitness.
    """

    best_index: int | np.ndarray
    best_genome: np.ndarray
    best_fitness: float | np.ndarray
    generations: int | np.ndarray
    stalled: bool | np.ndarray
    best_history: np.ndarray
    mean_history: np.ndarray
    distance_history: np.ndarray
    population: np.ndarray
    fitness: np.ndarray

    @property
    def bitstring(self) -> str | list[str]:
        """The best genome as a string of ``0``/``1``, most significant bit first."""
        bits = np.asarray(self.best_genome)
        if bits.ndim == 1:
            return genome_string(bits)
        return [genome_string(b) for b in bits]

    def unstack(self) -> list[GAResult]:
        """Split a batched result of :func:`run_many` into trimmed per-data-set results."""
        return [
            _host_result(jax.tree.map(lambda x, d=d: x[d], self))
            for d in range(len(np.asarray(self.generations)))
        ]


# ----------------------------------------------------------------------------- genome coding


def _weights(n_bits: int) -> jax.Array:
    return (2 ** jnp.arange(n_bits - 1, -1, -1)).astype(jnp.int32)


def genome_index(bits) -> jax.Array:
    """Integer index of genomes ``bits (..., n_bits)``, most significant bit first (int32)."""
    bits = jnp.asarray(bits)
    return jnp.sum(bits.astype(jnp.int32) * _weights(bits.shape[-1]), axis=-1).astype(jnp.int32)


def index_bits(index, n_bits: int = 7) -> jax.Array:
    """Bits ``(..., n_bits)`` (bool, most significant first) of genome indices ``index (...)``."""
    index = jnp.asarray(index, jnp.int32)
    return (index[..., None] // _weights(n_bits)) % 2 == 1


def genome_string(bits) -> str:
    """A genome ``(n_bits,)`` as a bit string such as ``"0100011"``."""
    return "".join("1" if b else "0" for b in np.asarray(bits).astype(bool).ravel())


def genome_family_size(index: int) -> tuple[int, int]:
    """``(family, size)`` of a 7-bit genome index: bits 1-3 and bits 4-7."""
    index = int(index)
    return index >> SIZE_BITS, index & (2**SIZE_BITS - 1)


# ----------------------------------------------------------------------------- operators


def _clean(fitness: jax.Array) -> jax.Array:
    """Fitness with ``NaN`` read as ``+inf`` (infeasible)."""
    fitness = jnp.asarray(fitness)
    if not jnp.issubdtype(fitness.dtype, jnp.floating):
        fitness = fitness.astype(float_dtype())
    return jnp.where(jnp.isnan(fitness), jnp.inf, fitness)


def rank_scaling(fitness, n_parents: int) -> jax.Array:
    """Rank fitness scaling (MATLAB ``fitscalingrank``): the expectation of each individual.

    The ``k``-th best individual (``k = 1`` the lowest fitness) gets ``1 / sqrt(k)``; the scores
    are then scaled to sum to ``n_parents``. Ties keep population order (stable sort), ``NaN``
    and ``+inf`` rank last.
    """
    fitness = _clean(fitness)
    order = jnp.argsort(fitness, stable=True)
    ranks = jnp.arange(1, fitness.shape[0] + 1, dtype=fitness.dtype)
    raw = jnp.zeros_like(fitness).at[order].set(1.0 / jnp.sqrt(ranks))
    return n_parents * raw / jnp.sum(raw)


def stochastic_uniform_at(u, expectation, n: int) -> jax.Array:
    """Stochastic-uniform selection from a given start ``u`` in ``[0, 1)`` (MATLAB
    ``selectionstochunif`` with its ``rand`` replaced by ``u``).

    The expectations are laid end to end on a line of length ``sum(expectation)``; ``n``
    equally spaced pointers, ``(u + i) * sum / n`` for ``i = 0..n-1`` (spacing 1 when the
    expectations sum to ``n``), each select the first individual whose cumulative expectation
    exceeds the pointer. Returns ``(n,)`` int32 indices, non-decreasing.
    """
    expectation = jnp.asarray(expectation)
    wheel = jnp.cumsum(expectation)
    step = wheel[-1] / n
    pointers = (jnp.asarray(u, wheel.dtype) + jnp.arange(n, dtype=wheel.dtype)) * step
    picks = jnp.searchsorted(wheel, pointers, side="right", method="compare_all")
    return jnp.clip(picks, 0, expectation.shape[0] - 1).astype(jnp.int32)


def stochastic_uniform(key, expectation, n: int) -> jax.Array:
    """Stochastic-uniform selection with a random start drawn from ``key``."""
    expectation = jnp.asarray(expectation)
    u = jax.random.uniform(key, (), dtype=expectation.dtype)
    return stochastic_uniform_at(u, expectation, n)


def scattered_crossover(mask, a, b) -> jax.Array:
    """Scattered crossover: each bit from parent ``a`` where ``mask`` is set, else from ``b``."""
    return jnp.where(jnp.asarray(mask, bool), a, b)


def mutate(flips_mask, genome) -> jax.Array:
    """Bit-flip mutation: flip exactly the bits of ``genome`` where ``flips_mask`` is set."""
    return jnp.logical_xor(jnp.asarray(genome, bool), jnp.asarray(flips_mask, bool))


def crossover_mask(key, shape) -> jax.Array:
    """Scattered-crossover masks: each bit set with probability 1/2 (bool ``shape``)."""
    return jax.random.uniform(key, shape) < 0.5


def mutation_mask(key, shape, rate: float) -> jax.Array:
    """Bit-flip masks: each bit set with probability ``rate`` (bool ``shape``)."""
    return jax.random.uniform(key, shape) < rate


def select_elites(population, fitness, n: int) -> tuple[jax.Array, jax.Array]:
    """The ``n`` best individuals (lowest fitness, ties in population order) and their fitness."""
    order = jnp.argsort(_clean(fitness), stable=True)[:n]
    return jnp.asarray(population)[order], jnp.asarray(fitness)[order]


def mean_feasible(fitness) -> jax.Array:
    """Mean fitness over the finite entries (``NaN`` when there are none)."""
    fitness = jnp.asarray(fitness)
    finite = jnp.isfinite(fitness)
    count = jnp.sum(finite)
    total = jnp.sum(jnp.where(finite, fitness, 0.0))
    return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan).astype(fitness.dtype)


def average_distance(population, dtype=jnp.float32) -> jax.Array:
    """Mean Hamming distance over all pairs ``i < j`` of individuals of ``population (P, n)``.

    Per bit, ``c`` ones among ``P`` individuals make ``c * (P - c)`` differing pairs.
    """
    population = jnp.asarray(population, bool)
    p = population.shape[0]
    ones = jnp.sum(population, axis=0).astype(dtype)
    pairs = p * (p - 1) / 2
    return (jnp.sum(ones * (p - ones)) / max(pairs, 1)).astype(dtype)


# ----------------------------------------------------------------------------- GA state


def _lookup(fitness_table: jax.Array, population: jax.Array) -> jax.Array:
    return fitness_table[genome_index(population)]


def _record(history: jax.Array, g: jax.Array, value: jax.Array) -> jax.Array:
    return history.at[g].set(value.astype(history.dtype))


@partial(jax.jit, static_argnames="config")
def init(key, fitness_table, config: GAConfig = DEFAULT_CONFIG) -> GAState:
    """A uniform random initial population (each bit 0 or 1 with probability 1/2), generation 0.

    Pure (jitted with ``config`` static; fine inside other transformations). The check that
    some genome is feasible is done by :func:`run` and :func:`run_many` on the host.
    """
    table = _clean(fitness_table)
    population = jax.random.bernoulli(key, 0.5, (config.population, config.n_bits))
    fitness = _lookup(table, population)
    best = jnp.argmin(fitness)
    history = jnp.full((config.max_generations + 1,), jnp.nan, table.dtype)
    zero = jnp.zeros((), jnp.int32)
    return GAState(
        population=population,
        fitness=fitness,
        best_genome=population[best],
        best_fitness=fitness[best],
        generation=zero,
        stall=zero,
        best_history=_record(history, zero, fitness[best]),
        mean_history=_record(history, zero, mean_feasible(fitness)),
        distance_history=_record(history, zero, average_distance(population, table.dtype)),
        done=jnp.zeros((), bool),
    )


def stall_test(best_history, g, config: GAConfig = DEFAULT_CONFIG) -> jax.Array:
    """MATLAB's averageChange stall test after generation ``g`` (see the module docstring).

    ``best_history`` holds the best fitness per generation, index 0 the initial population.
    True when ``g > stall_generations`` and the average relative change of the best fitness
    over the last ``stall_generations`` generations is at most ``tolerance``.
    """
    best_history = jnp.asarray(best_history)
    g = jnp.asarray(g, jnp.int32)
    w = config.stall_generations
    old = best_history[jnp.maximum(g - w, 0)]
    new = best_history[g]
    both_inf = jnp.isinf(old) & jnp.isinf(new)
    relative = (old - new) / (w * (1.0 + jnp.abs(old)))
    change = jnp.where(both_inf, 0.0, jnp.where(jnp.isinf(old), jnp.inf, relative))
    return (g > w) & (change <= config.tolerance)


@partial(jax.jit, static_argnames="config")
def generation(key, state: GAState, fitness_table, config: GAConfig = DEFAULT_CONFIG) -> GAState:
    """One generation (MATLAB ``stepGA``) followed by the stop test; pure (jitted, ``config``
    static)."""
    table = _clean(fitness_table)
    n_cross, n_mut, n_par, n_bits = (
        config.n_crossover,
        config.n_mutation,
        config.n_parents,
        config.n_bits,
    )
    # All random numbers of a generation in one draw (one threefry call compiles and runs
    # faster than several): selection start, shuffle keys, crossover and mutation uniforms.
    u = jax.random.uniform(key, (1 + n_par + (n_cross + n_mut) * n_bits,), dtype=jnp.float32)
    u_start, u_shuffle = u[0], u[1 : 1 + n_par]
    u_cross = u[1 + n_par : 1 + n_par + n_cross * n_bits].reshape(n_cross, n_bits)
    u_mutate = u[1 + n_par + n_cross * n_bits :].reshape(n_mut, n_bits)

    expectation = rank_scaling(state.fitness, n_par)
    parents = stochastic_uniform_at(u_start, expectation, n_par)
    parents = parents[jnp.argsort(u_shuffle, stable=True)]  # random shuffle (randperm)
    genomes = state.population[parents]

    pairs = genomes[: 2 * n_cross].reshape(n_cross, 2, n_bits)
    crossed = scattered_crossover(u_cross < 0.5, pairs[:, 0], pairs[:, 1])
    mutated = mutate(u_mutate < config.mutation_rate, genomes[2 * n_cross :])

    elites, elite_fitness = select_elites(state.population, state.fitness, config.elites)
    population = jnp.concatenate([elites, crossed, mutated], axis=0)
    fitness = jnp.concatenate([elite_fitness, _lookup(table, population[config.elites :])])

    best = jnp.argmin(fitness)
    improved = fitness[best] < state.best_fitness
    best_fitness = jnp.where(improved, fitness[best], state.best_fitness)
    best_genome = jnp.where(improved, population[best], state.best_genome)
    g = state.generation + 1
    best_history = _record(state.best_history, g, best_fitness)
    done = stall_test(best_history, g, config) | (g >= config.max_generations)
    return GAState(
        population=population,
        fitness=fitness,
        best_genome=best_genome,
        best_fitness=best_fitness,
        generation=g,
        stall=jnp.where(improved, 0, state.stall + 1).astype(jnp.int32),
        best_history=best_history,
        mean_history=_record(state.mean_history, g, mean_feasible(fitness)),
        distance_history=_record(
            state.distance_history, g, average_distance(population, state.best_history.dtype)
        ),
        done=done,
    )


def _run_state(key, fitness_table, config: GAConfig) -> GAState:
    k_init, k_gens = jax.random.split(key)
    state = init(k_init, fitness_table, config)

    def body(s: GAState) -> GAState:
        return generation(jax.random.fold_in(k_gens, s.generation), s, fitness_table, config)

    state = jax.lax.while_loop(lambda s: ~s.done, body, state)
    # Never report an infeasible best while the table has a feasible genome: a run that met
    # no feasible genome at all (possible when they are rare) falls back to the table's best.
    table = _clean(fitness_table)
    fallback = jnp.isinf(state.best_fitness)
    cheapest = jnp.argmin(table)
    return state._replace(
        best_genome=jnp.where(fallback, index_bits(cheapest, config.n_bits), state.best_genome),
        best_fitness=jnp.where(fallback, table[cheapest], state.best_fitness),
    )


_run_jit = jax.jit(_run_state, static_argnames="config")
_run_many_jit = jax.jit(jax.vmap(_run_state, in_axes=(0, 0, None)), static_argnames="config")


def _check_tables(fitness_tables, config: GAConfig) -> jax.Array:
    config.validate()
    tables = jnp.asarray(fitness_tables)
    if not jnp.issubdtype(tables.dtype, jnp.floating):
        tables = tables.astype(float_dtype())
    if tables.shape[-1:] != (config.n_genomes,):
        raise ValueError(
            f"a fitness table needs {config.n_genomes} entries (2 ** n_bits), "
            f"got shape {tables.shape}"
        )
    feasible = np.isfinite(np.asarray(tables)).reshape(-1, config.n_genomes).any(axis=1)
    if not feasible.all():
        bad = np.flatnonzero(~feasible).tolist()
        where = "" if tables.ndim == 1 else f" (data sets {bad})"
        raise ValueError(f"every genome is infeasible: the fitness table is all inf/NaN{where}")
    return tables


def _to_result(state: GAState) -> GAResult:
    return GAResult(
        best_index=genome_index(state.best_genome),
        best_genome=state.best_genome,
        best_fitness=state.best_fitness,
        generations=state.generation,
        stalled=state.done & (state.generation < state.best_history.shape[-1] - 1),
        best_history=state.best_history,
        mean_history=state.mean_history,
        distance_history=state.distance_history,
        population=state.population,
        fitness=state.fitness,
    )


def _host_result(result: GAResult) -> GAResult:
    """One run's result as host values with its histories trimmed."""
    n = int(np.asarray(result.generations)) + 1
    return GAResult(
        best_index=int(np.asarray(result.best_index)),
        best_genome=np.asarray(result.best_genome, bool),
        best_fitness=float(np.asarray(result.best_fitness)),
        generations=n - 1,
        stalled=bool(np.asarray(result.stalled)),
        best_history=np.asarray(result.best_history)[:n],
        mean_history=np.asarray(result.mean_history)[:n],
        distance_history=np.asarray(result.distance_history)[:n],
        population=np.asarray(result.population, bool),
        fitness=np.asarray(result.fitness),
    )


def run(key, fitness_table, config: GAConfig = DEFAULT_CONFIG) -> GAResult:
    """One GA run on ``fitness_table (2 ** n_bits,)``, compiled; histories trimmed on the host.

    Raises ``ValueError`` when every genome is infeasible or the table has the wrong length.
    """
    table = _check_tables(fitness_table, config)
    if table.ndim != 1:
        raise ValueError(f"run takes one table of shape ({config.n_genomes},); use run_many")
    return _host_result(_to_result(_run_jit(key, table, config)))


def run_many(keys, fitness_tables, config: GAConfig = DEFAULT_CONFIG) -> GAResult:
    """Independent GA runs side by side in one compiled call (vmap over data sets).

    ``keys (D,)`` (or ``(D, 2)`` raw keys) and ``fitness_tables (D, 2 ** n_bits)``. Run ``d``
    equals ``run(keys[d], fitness_tables[d], config)``. Returns a :class:`GAResult` whose fields
    have a leading axis ``D`` (numpy arrays; histories padded with ``NaN``); use
    :meth:`GAResult.unstack` for per-data-set results.
    """
    tables = _check_tables(fitness_tables, config)
    if tables.ndim != 2:
        raise ValueError(f"run_many takes tables of shape (D, {config.n_genomes})")
    keys = jnp.asarray(keys) if not isinstance(keys, jax.Array) else keys
    n_keys = keys.shape[0]
    if n_keys != tables.shape[0]:
        raise ValueError(f"{n_keys} keys for {tables.shape[0]} fitness tables")
    result = _to_result(_run_many_jit(keys, tables, config))
    return GAResult(*(np.asarray(x) for x in result))


__all__ = [
    "GAConfig",
    "GAResult",
    "GAState",
    "average_distance",
    "genome_family_size",
    "genome_index",
    "genome_string",
    "generation",
    "index_bits",
    "init",
    "mean_feasible",
    "mutate",
    "rank_scaling",
    "run",
    "run_many",
    "scattered_crossover",
    "select_elites",
    "stall_test",
    "crossover_mask",
    "mutation_mask",
    "stochastic_uniform",
    "stochastic_uniform_at",
]
