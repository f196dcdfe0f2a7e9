"""The bitstring GA (mgap_jax.core.genetic): operators on fixed random numbers, and whole runs."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.core import genetic as G

CONFIG = G.GAConfig()
SHORT = G.GAConfig(max_generations=5, stall_generations=10)
STEP = G.generation


def hamming_table(target: int) -> np.ndarray:
    bits = np.asarray(G.index_bits(np.arange(128)))
    return np.sum(bits != np.asarray(G.index_bits(target)), axis=-1).astype(np.float32)


# ----------------------------------------------------------------------------- coding, config


def test_config_counts_match_matlab():
    assert CONFIG.n_crossover == 30  # round(0.8 * 38) = round(30.4)
    assert CONFIG.n_mutation == 8
    assert CONFIG.n_parents == 68
    assert CONFIG.n_genomes == 128
    # MATLAB rounds half away from zero (Python's round would give 2)
    assert G.GAConfig(population=7, elites=2, crossover_fraction=0.5).n_crossover == 3


def test_genome_index_msb_first_and_roundtrip():
    assert int(G.genome_index(jnp.array([1, 0, 0, 0, 0, 0, 0]))) == 64
    assert int(G.genome_index(jnp.array([0, 0, 0, 0, 0, 0, 1]))) == 1
    assert int(G.genome_index(jnp.array([0, 1, 1, 0, 1, 0, 1]))) == 3 * 16 + 5
    idx = jnp.arange(128)
    bits = G.index_bits(idx)
    assert bits.shape == (128, 7) and bits.dtype == jnp.bool_
    np.testing.assert_array_equal(G.genome_index(bits), idx)
    assert G.genome_index(bits.reshape(8, 16, 7)).shape == (8, 16)
    assert G.genome_family_size(3 * 16 + 5) == (3, 5)
    assert G.genome_string(G.index_bits(3 * 16 + 5)) == "0110101"


# ----------------------------------------------------------------------------- rank scaling


def test_rank_scaling_weights_and_normalization():
    fitness = jnp.asarray(np.random.default_rng(0).permutation(40).astype(np.float32) * 0.1)
    e = np.asarray(G.rank_scaling(fitness, 68))
    order = np.argsort(np.asarray(fitness))
    raw = 1.0 / np.sqrt(np.arange(1, 41))
    np.testing.assert_allclose(e[order], 68 * raw / raw.sum(), rtol=1e-6)
    assert math.isclose(e.sum(), 68.0, rel_tol=1e-6)
    assert np.all(np.diff(e[order]) < 0)  # better rank, larger expectation


def test_rank_scaling_ties_stable_and_inf_last():
    fitness = jnp.array([2.0, jnp.inf, 1.0, 2.0, jnp.nan, 1.0, jnp.inf])
    e = np.asarray(G.rank_scaling(fitness, 10))
    # ranks: 2 (1.0) -> 1, 5 (1.0) -> 2, 0 -> 3, 3 -> 4, then inf/NaN in population order
    rank = {2: 1, 5: 2, 0: 3, 3: 4, 1: 5, 4: 6, 6: 7}
    raw = np.array([1 / math.sqrt(rank[i]) for i in range(7)])
    np.testing.assert_allclose(e, 10 * raw / raw.sum(), rtol=1e-6)
    assert np.all(np.isfinite(e)) and math.isclose(e.sum(), 10.0, rel_tol=1e-6)
    feasible = np.isfinite(np.asarray(fitness))
    assert e[~feasible].max() < e[feasible].min()


# ----------------------------------------------------------------------------- selection


def matlab_stochunif(u: float, expectation: np.ndarray, n: int) -> list[int]:
    """MATLAB's selectionstochunif written out (0-based indices)."""
    wheel = np.cumsum(expectation) / n
    step = 1.0 / n
    position = u * step
    lowest = 0
    parents = []
    for _ in range(n):
        for j in range(lowest, len(wheel)):
            if position < wheel[j]:
                parents.append(j)
                lowest = j
                break
        position += step
    return parents


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stochastic_uniform_matches_reference(seed):
    rng = np.random.default_rng(seed)
    fitness = rng.random(40)
    e = np.asarray(G.rank_scaling(jnp.asarray(fitness), 68), np.float64)
    for u in (0.0, 0.137, 0.5, 0.999):
        got = np.asarray(G.stochastic_uniform_at(u, jnp.asarray(e, jnp.float32), 68))
        assert got.tolist() == matlab_stochunif(u, e, 68)


def test_stochastic_uniform_counts_floor_or_ceil():
    rng = np.random.default_rng(5)
    for trial in range(20):
        raw = rng.random(40) ** 3
        e = 68 * raw / raw.sum()
        u = rng.random()
        picks = np.asarray(G.stochastic_uniform_at(u, jnp.asarray(e, jnp.float32), 68))
        counts = np.bincount(picks, minlength=40)
        assert counts.sum() == 68
        assert np.all(counts >= np.floor(e) - 1e-9) and np.all(counts <= np.ceil(e) + 1e-9), trial
    # with a random key: same property
    e = np.asarray(G.rank_scaling(jnp.asarray(rng.random(40)), 68))
    for k in jax.random.split(jax.random.key(0), 10):
        counts = np.bincount(np.asarray(G.stochastic_uniform(k, jnp.asarray(e), 68)), minlength=40)
        assert np.all(counts >= np.floor(e)) and np.all(counts <= np.ceil(e))


# ----------------------------------------------------------------------------- variation


def test_scattered_crossover_follows_mask():
    rng = np.random.default_rng(1)
    a, b, mask = (rng.random((30, 7)) < 0.5 for _ in range(3))
    child = np.asarray(G.scattered_crossover(mask, a, b))
    np.testing.assert_array_equal(child[mask], a[mask])
    np.testing.assert_array_equal(child[~mask], b[~mask])
    m = np.asarray(G.crossover_mask(jax.random.key(0), (20000, 7)))
    assert abs(m.mean() - 0.5) < 4 * math.sqrt(0.25 / m.size)


def test_mutation_flips_exactly_masked_bits():
    rng = np.random.default_rng(2)
    genome, flips = rng.random((8, 7)) < 0.5, rng.random((8, 7)) < 0.2
    out = np.asarray(G.mutate(flips, genome))
    np.testing.assert_array_equal(out != genome, flips)


def binomial_ok(ones: int, n: int, p: float) -> bool:
    return abs(ones / n - p) < 4 * math.sqrt(p * (1 - p) / n)


@pytest.mark.slow  # about 2 s here (2 cores)
def test_mutation_rate_of_masks_and_of_mutation_children():
    m = np.asarray(G.mutation_mask(jax.random.key(1), (200_000, 7), 0.01))
    assert binomial_ok(int(m.sum()), m.size, 0.01)
    # End to end: from an all-zero population, crossover and elite children stay zero and a
    # mutation child's ones are exactly its flipped bits.
    table = jnp.asarray(hamming_table(0))
    state = G.init(jax.random.key(0), table, CONFIG)
    zeros = jnp.zeros_like(state.population)
    state = state._replace(population=zeros, fitness=jnp.zeros_like(state.fitness))
    n_keep = CONFIG.elites + CONFIG.n_crossover
    ones = total = 0
    for k in jax.random.split(jax.random.key(2), 400):
        pop = np.asarray(STEP(k, state, table, config=CONFIG).population)
        assert not pop[:n_keep].any()
        ones += int(pop[n_keep:].sum())
        total += pop[n_keep:].size
    assert binomial_ok(ones, total, 0.01)


# ----------------------------------------------------------------------------- elitism


def test_select_elites_and_elites_survive_unchanged():
    rng = np.random.default_rng(3)
    table = jnp.asarray(rng.random(128).astype(np.float32))
    state = G.init(jax.random.key(4), table, CONFIG)
    elites, elite_fit = G.select_elites(state.population, state.fitness, 2)
    order = np.argsort(np.asarray(state.fitness), kind="stable")[:2]
    np.testing.assert_array_equal(elites, np.asarray(state.population)[order])
    for g in range(5):
        nxt = STEP(jax.random.key(g), state, table, config=CONFIG)
        elites, elite_fit = G.select_elites(state.population, state.fitness, 2)
        np.testing.assert_array_equal(nxt.population[:2], elites)
        np.testing.assert_array_equal(nxt.fitness[:2], elite_fit)
        np.testing.assert_array_equal(nxt.fitness, table[G.genome_index(nxt.population)])
        assert float(nxt.best_fitness) <= float(state.best_fitness)
        assert float(nxt.best_fitness) == float(jnp.min(nxt.fitness))
        assert int(nxt.generation) == g + 1
        state = nxt


def test_best_fitness_non_increasing_and_histories():
    table = np.random.default_rng(4).random(128).astype(np.float32)
    r = G.run(jax.random.key(7), table)
    n = r.generations + 1
    assert r.best_history.shape == r.mean_history.shape == r.distance_history.shape == (n,)
    assert np.all(np.diff(r.best_history) <= 0)
    assert r.best_fitness == r.best_history[-1] == table[r.best_index]
    assert r.best_index == int(G.genome_index(r.best_genome))
    assert np.all(r.mean_history >= r.best_history)
    assert np.all((r.distance_history >= 0) & (r.distance_history <= 7))
    # final-generation statistics against a direct computation
    pop = r.population.astype(int)
    d = np.abs(pop[:, None, :] - pop[None, :, :]).sum(-1)
    pairs = d[np.triu_indices(len(pop), 1)]
    assert math.isclose(r.distance_history[-1], pairs.mean(), rel_tol=1e-5)
    assert math.isclose(r.mean_history[-1], r.fitness.mean(), rel_tol=1e-5)


def test_mean_over_feasible_only():
    fit = jnp.array([1.0, jnp.inf, 3.0, jnp.inf])
    assert float(G.mean_feasible(fit)) == 2.0
    assert np.isnan(float(G.mean_feasible(jnp.full(3, jnp.inf))))


# ----------------------------------------------------------------------------- stopping


def test_stall_rule_stops_at_51_when_best_never_improves():
    r = G.run(jax.random.key(0), np.ones(128, np.float32))
    assert r.generations == 51 and r.stalled
    assert len(r.best_history) == 52
    # a table whose best is surely in the initial population: half the genomes are optimal
    table = np.where(np.arange(128) < 64, 0.0, 1.0).astype(np.float32)
    for seed in range(3):
        r = G.run(jax.random.key(seed), table)
        assert r.best_history[0] == 0.0
        assert r.generations == 51 and r.stalled and r.best_fitness == 0.0


def test_stall_test_window():
    hist = np.full(101, np.nan)
    hist[:] = 1.0
    hist[:5] = 2.0  # a large improvement at generation 5 ...
    stops = [g for g in range(1, 101) if bool(G.stall_test(jnp.asarray(hist), g, CONFIG))]
    assert stops[0] == 55  # ... holds the stop until 50 generations have passed without change
    tiny = 1.0 - 1e-7 * np.arange(101)  # steady improvements far below the tolerance
    assert bool(G.stall_test(jnp.asarray(tiny), 51, CONFIG))
    assert not bool(G.stall_test(jnp.asarray(tiny), 50, CONFIG))  # not before g > 50
    inf_hist = np.full(101, np.inf)
    assert bool(G.stall_test(jnp.asarray(inf_hist), 51, CONFIG))
    inf_hist[30:] = 1.0
    assert not bool(G.stall_test(jnp.asarray(inf_hist), 51, CONFIG))


def test_generation_limit():
    r = G.run(jax.random.key(0), np.ones(128, np.float32), SHORT)
    assert r.generations == 5 and not r.stalled and len(r.best_history) == 6


# ----------------------------------------------------------------------------- whole runs


@pytest.mark.slow  # about 3 s here (2 cores)
def test_finds_known_minimum_in_most_seeds():
    keys = jax.random.split(jax.random.key(3), 20)
    rng = np.random.default_rng(0)
    targets = rng.integers(0, 128, 20)
    res = G.run_many(keys, np.stack([hamming_table(t) for t in targets]))
    assert (res.best_index == targets).sum() >= 18
    assert np.all(res.best_fitness[res.best_index == targets] == 0)
    tables = rng.random((20, 128)).astype(np.float32)
    res = G.run_many(keys, tables)
    # random tables are deceptive: the optimum in about half the runs, always a top genome
    assert (res.best_index == tables.argmin(axis=1)).sum() >= 9
    assert np.all((tables < res.best_fitness[:, None]).sum(axis=1) < 8)


@pytest.mark.slow  # about 5.5 s here (2 cores)
def test_run_many_equals_run():
    rng = np.random.default_rng(6)
    kinds = [
        lambda: hamming_table(int(rng.integers(128))),
        lambda: np.ones(128),
        lambda: rng.random(128),
        lambda: np.where(rng.random(128) < 0.3, 1.0, np.inf),
    ]
    tables = np.stack([kinds[d % 4]() for d in range(20)]).astype(np.float32)
    keys = jax.random.split(jax.random.key(11), len(tables))
    batched = G.run_many(keys, tables)
    assert batched.best_history.shape == (20, CONFIG.max_generations + 1)
    for d, one in enumerate(batched.unstack()):
        ref = G.run(keys[d], tables[d])
        assert one.best_index == ref.best_index and one.generations == ref.generations
        assert one.best_fitness == ref.best_fitness and one.stalled == ref.stalled
        assert one.bitstring == ref.bitstring
        np.testing.assert_array_equal(one.best_history, ref.best_history)
        np.testing.assert_array_equal(one.mean_history, ref.mean_history)
        np.testing.assert_array_equal(one.distance_history, ref.distance_history)
        np.testing.assert_array_equal(one.population, ref.population)


def test_all_infeasible_raises():
    with pytest.raises(ValueError, match="every genome is infeasible"):
        G.run(jax.random.key(0), np.full(128, np.inf))
    with pytest.raises(ValueError, match="every genome is infeasible"):
        G.run(jax.random.key(0), np.full(128, np.nan))
    tables = np.ones((3, 128))
    tables[1] = np.inf
    with pytest.raises(ValueError, match=r"every genome is infeasible.*\[1\]"):
        G.run_many(jax.random.split(jax.random.key(0), 3), tables)
    with pytest.raises(ValueError, match="128 entries"):
        G.run(jax.random.key(0), np.ones(64))


def test_infeasible_never_best():
    rng = np.random.default_rng(8)
    for seed in range(3):
        table = np.where(rng.random(128) < 0.1, rng.random(128), np.inf).astype(np.float32)
        r = G.run(jax.random.key(seed), table)
        assert np.isfinite(r.best_fitness) and r.best_fitness == table[r.best_index]
    # a single feasible genome the run may never meet: never reported infeasible
    table = np.full(128, np.inf, np.float32)
    table[93] = 0.5
    for seed in range(4):
        for config in (CONFIG, SHORT):
            r = G.run(jax.random.key(seed), table, config)
            assert r.best_index == 93 and r.best_fitness == 0.5


def test_deterministic():
    table = np.random.default_rng(9).random(128).astype(np.float32)
    a = G.run(jax.random.key(5), table)
    b = G.run(jax.random.key(5), table)
    assert a.best_index == b.best_index and a.generations == b.generations
    np.testing.assert_array_equal(a.population, b.population)
    np.testing.assert_array_equal(a.distance_history, b.distance_history)
    c = G.run(jax.random.key(6), table)
    assert not np.array_equal(a.population, c.population)


@pytest.mark.slow  # about 4 s here (2 cores)
def test_float64_tables():
    with jax.enable_x64(True):
        table = hamming_table(42).astype(np.float64) * 1e-20
        r = G.run(jax.random.key(0), table)
        assert r.best_history.dtype == np.float64
        assert r.best_index == 42
