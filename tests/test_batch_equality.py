"""A batch of runs gives every run bitwise what the run gets alone (issue 19).

Every per-run array of a result is compared with ``np.array_equal`` (NaN equal to NaN): the
tables, visits, episodes, stopping reasons, the pause histories (success and policy change),
the final success and, with the GA on, the genomes, fitnesses, coefficients, stored numbers
and the approximated values ``q_approx`` / ``q_fits``. Before the fix a batch's
``policy_change`` was off by one float32 rounding (XLA turned the division by a region's
vertex count, shared by the runs, into a product with its reciprocal once the batch had more
than one run), and the GA's fits by up to 1e-5 (the batch's action tables were fitted
together, in products whose rounding depends on how many data sets they take).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import bowl_config

from mgap_jax.core import policy as pc
from mgap_jax.core.qlearning import RegionTables
from mgap_jax.runs import driver, presets


def _per_run(result) -> dict[str, object]:
    """Every per-run field of a result, leading axis the runs."""
    out: dict[str, object] = {"final_success": np.asarray(result.final_success)}
    for name, values in (result.extra.get("per_run") or {}).items():
        out[f"per_run.{name}"] = np.asarray(values)
    for level in result.levels:
        for region in level.regions:
            tag = f"level {level.level} region {region.index}"
            for name in ("q", "visits", "episodes", "success", "policy_change", "q_approx",
                         "q_fits"):
                values = getattr(region, name, None)
                if values is not None:
                    out[f"{tag} {name}"] = np.asarray(values)
            out[f"{tag} stopped_by"] = np.asarray(region.stopped_by)
            for name in ("history_episodes", "history_success", "history_policy_change"):
                out[f"{tag} {name}"] = np.asarray(getattr(region, name)).T  # (B, pauses)
        fit = level.approximation
        if fit is None:
            continue
        tag = f"level {level.level} fits"
        for name in ("genomes", "fitness", "stored_numbers", "training_mse", "fit_numbers",
                     "greedy_agreement", "corrections", "kept_tables"):
            values = getattr(fit, name, None)
            if values is not None:
                out[f"{tag} {name}"] = np.asarray(values)
        out[f"{tag} coef"] = [[[np.asarray(f.coef) for f in group] for group in run]
                              for run in fit.fits]
        out[f"{tag} box"] = [[[np.concatenate([np.ravel(f.lo), np.ravel(f.hi)]) for f in group]
                              for group in run] for run in fit.fits]
    return out


def _equal(a, b) -> bool:
    if isinstance(a, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind in "fc":
        return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    return np.array_equal(a, b)


def _assert_batch_equals_alone(config, problem=None, *, seed: int, runs: int = 3):
    result = driver.run(config.replace(run={"seed": seed, "seeds": runs}), problem=problem)
    batch = _per_run(result)
    differing = []
    for b in range(runs):
        alone = _per_run(driver.run(config.replace(run={"seed": seed + b, "seeds": 1}),
                                    problem=problem))
        assert set(alone) == set(batch), set(alone) ^ set(batch)
        for name in batch:
            one, many = alone[name][0], batch[name][b]
            if name.endswith(("history_episodes", "history_success", "history_policy_change")):
                # the batch pauses until its last run stops: a run's pauses after its own last
                # one are -1 (episodes) or NaN
                pauses = len(one)
                after = many[pauses:]
                if not (np.all(after == -1) if name.endswith("episodes")
                        else np.all(np.isnan(after))):
                    differing.append(f"run {b}: {name} (after its last pause)")
                many = many[:pauses]
            if not _equal(one, many):
                differing.append(f"run {b}: {name}")
    assert not differing, "not bitwise equal to the run alone: " + ", ".join(differing)
    return result


def _reciprocal_rounds_differently(result) -> int:
    """How many recorded policy changes ``k / n`` a float32 product ``k * (1 / n)`` (what the
    batch used to compute) rounds differently from the division."""
    count = 0
    for region in result.regions:
        n = np.float32(region.grid.size)
        change = region.history_policy_change[np.isfinite(region.history_policy_change)]
        k = np.rint(change * region.grid.size).astype(np.float32)
        count += int(np.sum(k * (np.float32(1) / n) != k / n))
    return count


@pytest.mark.slow  # about 14 s on 2 cores
def test_a_batch_of_seeds_is_bitwise_each_seed_alone(bowl):
    batch = _assert_batch_equals_alone(bowl_config(pc={"every": 50}), bowl, seed=5)
    # the comparison covers policy changes that the product with the reciprocal mis-rounds
    assert _reciprocal_rounds_differently(batch) > 0


@pytest.mark.slow  # about 22 s on 2 cores
def test_a_batch_of_seeds_with_the_ga_is_bitwise_each_seed_alone(bowl):
    # one level keeps it short (compilation is most of it); the slow thermal case has two
    config = bowl_config(aag={"levels": 1},
                         ga={"enabled": True, "max_gene": 2, "population": 12,
                             "max_generations": 20, "stall_generations": 10})
    batch = _assert_batch_equals_alone(config, bowl, seed=2)
    assert batch.levels[0].approximation is not None
    assert batch.regions[0].q_approx.shape[0] == 3


@pytest.mark.slow
def test_thermal_mgap_batch_is_bitwise_each_seed_alone():
    # the GA case of issue 19 (q_approx 1.4e-6 apart on thermal-2d-mgap), at a small budget,
    # two levels (about 40 s)
    config = presets.load("thermal-2d-mgap").replace(
        budget={"episodes": 200}, aag={"levels": 2}, pc={"rollouts": 100},
        run={"final_rollouts": 100},
        ga={"max_gene": 3, "population": 16, "max_generations": 30, "stall_generations": 15},
    )
    _assert_batch_equals_alone(config, seed=0)


def _tables(n_vertices: int, shapes) -> RegionTables:
    regions = len(shapes)
    return RegionTables(
        metric=jnp.zeros((regions, n_vertices)),
        goal=jnp.zeros((regions, n_vertices), bool).at[:, 0].set(True),
        sink=jnp.zeros((regions, n_vertices), bool),
        coords=jnp.zeros((regions, n_vertices, 2)),
        starts=jnp.ones((regions, n_vertices), jnp.int32),
        n_starts=jnp.ones((regions,), jnp.int32),
        shape=jnp.asarray(shapes, jnp.int32),
        strides=jnp.asarray([[s[1], 1] for s in shapes], jnp.int32),
    )


def test_policy_change_of_a_batch_is_each_runs_own_division():
    # vertex counts whose fractions a product with the reciprocal rounds differently
    shapes = [(21, 21), (26, 26), (7, 9)]
    n_vertices, runs = 1024, 4
    tables = _tables(n_vertices, shapes)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(runs, len(shapes), n_vertices, 4)).astype(np.float32)
    previous = rng.integers(0, 4, (runs, len(shapes), n_vertices)).astype(np.int32)
    keys = jax.random.split(jax.random.key(0), runs * len(shapes)).reshape(runs, len(shapes))
    steps = jnp.full((runs, len(shapes)), 10, jnp.int32)
    batch = pc.evaluate_batch(tables, jnp.asarray(q), jnp.asarray(previous), steps, keys, 16)
    policy = np.argmax(q, axis=-1)
    counts = np.array([[np.sum(policy[b, r, : h * w] != previous[b, r, : h * w])
                        for r, (h, w) in enumerate(shapes)] for b in range(runs)])
    exact = counts.astype(np.float32) / np.prod(shapes, axis=1).astype(np.float32)
    assert np.asarray(batch.policy_change).dtype == np.float32
    np.testing.assert_array_equal(np.asarray(batch.policy_change), exact)
    np.testing.assert_array_equal(np.asarray(batch.changed), counts)
    for b in range(runs):
        alone = pc.evaluate_batch(tables, jnp.asarray(q[b:b + 1]),
                                  jnp.asarray(previous[b:b + 1]), steps[b:b + 1],
                                  keys[b:b + 1], 16)
        for name in pc.Evaluation._fields:
            np.testing.assert_array_equal(np.asarray(getattr(alone, name))[0],
                                          np.asarray(getattr(batch, name))[b], err_msg=name)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_policy_change_on_the_host_is_the_ieee_fraction(dtype):
    counts = np.arange(0, 2857)
    got = pc.policy_change(counts, 2856, dtype)
    assert got.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(got, (counts / 2856).astype(dtype))
