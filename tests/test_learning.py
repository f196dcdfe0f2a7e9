"""Tests of mgap_jax/core/learning.py, the contract of the two tabular learners: the schedules
against the formula written out here, the block random numbers, the dtype helper, the learners as
implementations of the protocol, and the one run entry point for any problem."""

from __future__ import annotations

import typing

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.config import ConfigError
from mgap_jax.core import learning
from mgap_jax.core import qlearning as ql
from mgap_jax.core import quantized as qz
from mgap_jax.core.grids import Grid
from mgap_jax.core.learning import Hyper, Schedule
from mgap_jax.core.problem import GridProblem
from mgap_jax.envs import pendulum
from mgap_jax.runs import driver, dynamic, presets

F = np.float32

# ---------------------------------------------------------------------------------- schedules


def linear_formula(start, end, episodes, n, dtype=F):
    """The schedule written out in ``dtype``, one rounding per operation:
    ``(start - end) * (1 - min(n, E) / E) + end``, and ``end`` throughout when ``E <= 0``."""
    if episodes <= 0:
        return dtype(end)
    n = min(max(n, 0), episodes)
    frac = dtype(1) - dtype(n) / dtype(episodes)
    return (dtype(start) - dtype(end)) * frac + dtype(end)


SCHEDULES = [  # (epsilon_start, epsilon_end, epsilon_episodes, gamma_start, gamma_end, episodes)
    (1.0, 0.0, 4000, 0.7, 0.7, 0),  # the pendulum's
    (1.0, 0.1, 1000, 0.7, 0.7, 0),  # thermal-2d's
    (1.0, 0.2, 300, 0.4, 0.7, 150),  # annealed gamma too
    (0.6, 0.6, 0, 0.5, 0.9, 0),  # constant: the end values throughout
    (1.0, 0.3, 7, 0.9, 0.1, 3),  # short, odd divisors
]


@pytest.mark.parametrize("values", SCHEDULES)
def test_schedules_are_the_formula(values):
    """Op by op the schedule is the formula bitwise. Compiled with traced rates, as the learners
    run it, XLA turns the division by the static length into a product with its float32
    reciprocal and fuses the multiply-adds (on CPU), which moves the last bits: within two
    ulp of 1 (the fraction's scale) of the formula and of the exact value. (That the learners'
    numbers did not change with this module is checked on whole runs, bitwise, against the
    code before it.)"""
    eps_start, eps_end, eps_episodes, g_start, g_end, g_episodes = values
    schedule = Schedule(eps_episodes, g_episodes)
    hyper = learning.make_hyper(0.1, g_end, eps_start, eps_end, g_start, dtype=jnp.float32)
    counts = list(range(0, max(eps_episodes, g_episodes) + 3)) + [10**6]
    compiled = jax.jit(jax.vmap(lambda h, n: learning.exploration(schedule, h, n),
                                in_axes=(None, 0)))(hyper, jnp.asarray(counts, jnp.int32))
    for k, n in enumerate(counts):
        expected = (linear_formula(eps_start, eps_end, eps_episodes, n),
                    linear_formula(g_start, g_end, g_episodes, n))
        exact = (linear_formula(eps_start, eps_end, eps_episodes, n, float),
                 linear_formula(g_start, g_end, g_episodes, n, float))
        if k < 50:
            eager = learning.exploration(schedule, hyper, jnp.int32(n))
            for got, want in zip(eager, expected, strict=True):
                assert np.asarray(got).dtype == np.float32
                assert np.asarray(got).tobytes() == np.asarray(want).tobytes(), (n, got, want)
        for got, want, value in zip((compiled[0][k], compiled[1][k]), expected, exact,
                                    strict=True):
            got = np.asarray(got)
            assert got.dtype == np.float32
            # the fraction 1 - n / E carries the rounding, at most an ulp of 1 each time
            assert abs(float(got) - float(want)) <= 2 * np.spacing(F(1)), (n, got, want)
            assert abs(float(got) - value) <= 2 * np.spacing(F(1)), (n, got, value)


def test_schedule_ends_and_refuses_negative_lengths():
    hyper = learning.make_hyper(0.1, 0.7, 1.0, 0.2, dtype=jnp.float32)
    schedule = Schedule(epsilon_episodes=100)
    assert float(schedule.epsilon(hyper)(0)) == 1.0
    assert float(schedule.epsilon(hyper)(100)) == pytest.approx(0.2)
    assert float(schedule.epsilon(hyper)(10**6)) == pytest.approx(0.2)
    assert float(schedule.gamma(hyper)(0)) == pytest.approx(0.7)  # no annealing: the end value
    with pytest.raises(ValueError, match="epsilon_episodes"):
        Schedule(epsilon_episodes=-1)
    with pytest.raises(ValueError, match="gamma_episodes"):
        ql.GridSpec(gamma_episodes=-2)


def test_both_learners_read_their_schedule_from_the_shared_type():
    grid = ql.GridSpec(epsilon_episodes=30, gamma_episodes=20)
    quantized = qz.QuantizedSettings(epsilon_episodes=30)
    assert grid.schedule == Schedule(30, 20)
    assert quantized.schedule == Schedule(30, 0)
    hyper = quantized.hyper(3)
    assert isinstance(hyper, Hyper) and hyper.alpha.shape == (3,)
    assert float(hyper.gamma_start[0]) == float(hyper.gamma_end[0]) == float(F(quantized.gamma))


# ----------------------------------------------------------------------------- random numbers


def test_block_uniforms_shapes_dtypes_and_reproducibility():
    key = jax.random.key(11)
    a = learning.block_uniforms(key, 0, (64, 3))
    assert a.shape == (64, 3) and a.dtype == jnp.float32
    assert (np.asarray(a) >= 0).all() and (np.asarray(a) < 1).all()
    np.testing.assert_array_equal(learning.block_uniforms(key, 0, (64, 3)), a)  # reproducible
    np.testing.assert_array_equal(  # one draw from the stream's key
        a, jax.random.uniform(jax.random.fold_in(key, 0), (64, 3), jnp.float32))
    assert not np.array_equal(learning.block_uniforms(key, 1, (64, 3)), a)  # another stream
    assert not np.array_equal(learning.block_uniforms(jax.random.key(12), 0, (64, 3)), a)
    # a traced stream index draws what the static one does
    traced = jax.jit(lambda s: learning.block_uniforms(key, s, (64, 3)))(jnp.int32(1))
    np.testing.assert_array_equal(traced, learning.block_uniforms(key, 1, (64, 3)))
    fine = np.asarray(learning.block_uniforms(key, 2, (4096,), bits=24))
    assert fine.dtype == np.float32 and (fine >= 0).all() and (fine < 1).all()
    np.testing.assert_array_equal(fine * 2**24, np.round(fine * 2**24))  # multiples of 2^-24
    assert len(np.unique(fine)) > 4000
    with pytest.raises(ValueError, match="bits"):
        learning.block_uniforms(key, 0, (4,), bits=16)


def test_the_grid_learners_streams_are_block_uniforms():
    key = jax.random.key(3)
    np.testing.assert_array_equal(ql.start_uniforms(key, 32),
                                  learning.block_uniforms(key, 0, (32,), jnp.float32))
    np.testing.assert_array_equal(ql.chunk_uniforms(key, 4, 128),
                                  learning.block_uniforms(key, 5, (128,), jnp.float32, bits=24))


def test_block_uniforms_are_float64_under_x64(x64):
    key = jax.random.key(11)
    assert learning.block_uniforms(key, 0, (8,)).dtype == jnp.float64
    assert learning.block_uniforms(key, 0, (8,), bits=24).dtype == jnp.float64
    assert learning.block_uniforms(key, 0, (8,), jnp.float32).dtype == jnp.float32


# ------------------------------------------------------------------------------------- dtype


def test_float_dtype_is_float32_by_default_and_float64_needs_x64():
    assert learning.float_dtype() == jnp.float32
    assert learning.float_dtype("float32") == jnp.float32
    with pytest.raises(ConfigError, match="run.dtype: float64 needs 64-bit JAX"):
        learning.float_dtype("float64")
    assert learning.float_dtype("float64", strict=False) == jnp.float32
    with pytest.raises(ConfigError, match="run.dtype"):
        learning.float_dtype("float16")
    assert learning.make_hyper(0.1, 0.7, 1.0, 0.0).alpha.dtype == jnp.float32


def test_float_dtype_under_x64(x64):
    assert learning.float_dtype() == jnp.float64
    assert learning.float_dtype("float64") == jnp.float64
    assert learning.float_dtype("float32") == jnp.float32
    hyper = learning.make_hyper(0.1, 0.7, 1.0, 0.0, shape=(2, 3))
    assert all(v.dtype == jnp.float64 and v.shape == (2, 3) for v in hyper)
    assert qz.QuantizedSettings().hyper().alpha.dtype == jnp.float64


# ---------------------------------------------------------------------------------- decisions


def test_epsilon_greedy_explores_below_epsilon_and_is_greedy_above():
    u = jnp.asarray([0.0, 0.05, 0.099, 0.1, 0.5, 0.99], jnp.float32)
    greedy = jnp.full((6,), 3, jnp.int32)
    actions = np.asarray(learning.epsilon_greedy(u, jnp.float32(0.1), greedy, 4))
    np.testing.assert_array_equal(actions, [0, 2, 3, 3, 3, 3])  # floor(u / 0.1 * 4) below 0.1
    never = learning.epsilon_greedy(u, jnp.float32(0.0), greedy, 4)  # no division by zero used
    np.testing.assert_array_equal(np.asarray(never), [3] * 6)
    static = learning.epsilon_greedy(u, 0.1, greedy, 4)  # a static epsilon (the evaluation)
    np.testing.assert_array_equal(np.asarray(static)[3:], [3, 3, 3])
    q = jnp.asarray([[0.0, 1.0, 1.0], [2.0, 0.0, -1.0]])
    np.testing.assert_array_equal(np.asarray(learning.greedy_policy(q)), [1, 0])  # first of ties


# ------------------------------------------------------------------------ the learner protocol


def _grid_learner(regions=2):
    grid = Grid.make((0.0, 0.0), (4.0, 3.0), (1.0, 1.0))
    metric = -np.sum((grid.vertices() - 2.0) ** 2, axis=1)
    goal = metric >= -0.5
    starts = np.flatnonzero(~goal).astype(np.int32)
    padded = np.zeros(grid.size, np.int32)
    padded[: starts.size] = starts
    one = ql.RegionTables(
        metric=jnp.asarray(metric, jnp.float32), goal=jnp.asarray(goal),
        sink=jnp.zeros(grid.size, bool), coords=jnp.asarray(grid.vertices(), jnp.float32),
        starts=jnp.asarray(padded), n_starts=jnp.int32(starts.size),
        shape=jnp.asarray(grid.shape, jnp.int32), strides=jnp.asarray(grid.strides, jnp.int32))
    tables = jax.tree_util.tree_map(lambda a: jnp.stack([a] * regions), one)
    spec = ql.GridSpec(reward="gradient", epsilon_episodes=20, block_episodes=16, chunk=64)
    return ql.GridLearner(spec, tables), grid


def _grid_params(runs, regions, max_steps):
    shape = (runs, regions)
    return ql.GridParams(
        hyper=learning.make_hyper(0.1, 0.7, 1.0, 0.1, shape=shape, dtype=jnp.float32),
        goal_value=jnp.zeros(shape), boundary_reward=jnp.full(shape, -1.0),
        goal_reward=jnp.ones(shape), sink_scale=jnp.ones(shape),
        max_steps=jnp.full(shape, max_steps, jnp.int32))


def test_the_grid_learner_is_a_tabular_learner_and_is_learn_runs():
    learner, grid = _grid_learner()
    assert isinstance(learner, learning.TabularLearner)
    assert learner.n_actions == 4 and learner.n_vertices == grid.size
    runs, regions = 3, 2
    params = _grid_params(runs, regions, 4 * sum(grid.shape))
    keys = jax.random.split(jax.random.key(0), runs * regions).reshape(runs, regions)
    target = jnp.full((runs, regions), 16, jnp.int32)
    state = learner.init_state(runs)
    assert isinstance(state, learning.LearnerState)
    assert state.q.shape == (runs, regions, grid.size, 4) and state.q.dtype == jnp.float32
    out = learner.learn(params, state, keys, target)
    direct = ql.learn_runs(learner.spec, learner.tables, params, learner.init_state(runs), keys,
                           target)
    np.testing.assert_array_equal(np.asarray(out.episodes), 16)
    for a, b in zip(out, direct, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # by default one block more than the items have
    more = learner.learn(params, out, keys)
    np.testing.assert_array_equal(np.asarray(more.episodes), 32)
    np.testing.assert_array_equal(np.asarray(learner.greedy_policy(more.q)),
                                  np.argmax(np.asarray(more.q), axis=-1))
    q0 = np.ones((runs, regions, grid.size, 4))
    np.testing.assert_array_equal(np.asarray(learner.init_state(runs, q0).q), q0)


def test_the_quantized_learner_is_a_tabular_learner():
    problem = pendulum.build({"name": "pendulum-q"})
    settings = qz.QuantizedSettings(episodes=4, epsilon_episodes=4, block_steps=64)
    learner = qz.QuantizedLearner(problem, 0, settings)
    assert isinstance(learner, learning.TabularLearner) and learner.n_actions == 2
    state = learner.init_state(2)
    assert isinstance(state, learning.LearnerState)
    assert state.q.shape == (2, problem.grids[0].size, 2)


# ------------------------------------------------------------------------- one run entry point


def test_build_problem_says_what_it_returns():
    hints = typing.get_type_hints(driver.build_problem, globalns=vars(driver))
    assert hints["return"] == GridProblem | qz.QuantizedProblem
    assert isinstance(driver.build_problem(presets.load("pendulum-q")), qz.QuantizedProblem)


def _small_pendulum(name="pendulum-q"):
    return presets.load(name).replace(budget={"episodes": 12}, learning={"epsilon_episodes": 10},
                                      run={"seeds": 2, "seed": 3})


@pytest.mark.slow  # about 3 s here (2 cores)
def test_driver_run_on_a_pendulum_is_the_quantized_run():
    config = _small_pendulum()
    through_driver = driver.run(config)  # builds the problem from the configuration
    alone = dynamic.run(config, driver.build_problem(config))
    assert isinstance(through_driver, type(alone))
    assert through_driver.seeds == alone.seeds == [3, 4]
    assert len(through_driver.learned.levels) == 1
    for mine, theirs in zip(through_driver.learned.levels, alone.learned.levels, strict=True):
        np.testing.assert_array_equal(mine.q, theirs.q)
        np.testing.assert_array_equal(mine.visits, theirs.visits)
        np.testing.assert_array_equal(mine.episode_lengths, theirs.episode_lengths)
    for seconds, trajectory in alone.simulations.items():
        np.testing.assert_array_equal(through_driver.simulations[seconds].series["theta"],
                                      trajectory.series["theta"])
    # a given problem and seeds go through as well (a run does not depend on its batch)
    problem = driver.build_problem(config)
    again = driver.run(config, problem=problem, seeds=[4, 3])
    assert again.seeds == [4, 3]
    np.testing.assert_array_equal(again.learned.levels[0].q[0], alone.learned.levels[0].q[1])


@pytest.mark.slow  # about 10 s on 2 cores
def test_driver_run_on_the_three_level_pendulum_is_the_quantized_run():
    config = _small_pendulum("pendulum-aag")
    through_driver = driver.run(config)
    alone = dynamic.run(config, driver.build_problem(config))
    assert len(through_driver.learned.levels) == 3
    for mine, theirs in zip(through_driver.learned.levels, alone.learned.levels, strict=True):
        np.testing.assert_array_equal(mine.q, theirs.q)


def test_driver_run_refuses_grid_only_arguments_for_a_quantized_problem():
    config = _small_pendulum()
    problem = driver.build_problem(config)
    with pytest.raises(ValueError, match="policy_source: does not apply"):
        driver.run(config, problem=problem, policy_source=lambda *a, **k: None)
    with pytest.raises(ValueError, match="learning: does not apply"):
        driver.run(config, problem=problem, learning=[config.learning] * 2)
    with pytest.raises(ConfigError, match="pc.enabled"):
        driver.run(config.replace(pc={"enabled": True}), problem=problem)
