"""Policy comparison and Monte-Carlo performance (SPEC 5)."""

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core import policy as pc
from mgap_jax.core.grids import Grid
from mgap_jax.core.qlearning import RegionTables


def _tables(grid: Grid, goal: np.ndarray, pad: int = 0) -> RegionTables:
    n = grid.size + pad
    goal_padded = np.zeros(n, bool)
    goal_padded[: grid.size] = goal
    starts = np.zeros(n, np.int32)
    non_goal = np.flatnonzero(~goal)
    starts[: len(non_goal)] = non_goal
    return RegionTables(
        metric=jnp.zeros(n), goal=jnp.asarray(goal_padded), sink=jnp.zeros(n, bool),
        coords=jnp.zeros((n, grid.ndim)), starts=jnp.asarray(starts),
        n_starts=jnp.int32(len(non_goal)), shape=jnp.asarray(grid.shape, jnp.int32),
        strides=jnp.asarray(grid.strides, jnp.int32),
    )


def _chain():
    grid = Grid.make((0.0,), (10.0,), (1.0,))
    goal = np.zeros(grid.size, bool)
    goal[-1] = True
    return grid, goal


def test_mc_success_is_one_for_the_optimal_policy_and_zero_into_the_wall():
    grid, goal = _chain()
    tables = _tables(grid, goal)
    right = jnp.zeros((grid.size, 2)).at[:, 1].set(1.0)  # action 1: +h
    left = jnp.zeros((grid.size, 2)).at[:, 0].set(1.0)  # action 0: -h, into the wall at 0
    previous = jnp.zeros(grid.size, jnp.int32)
    key = jax.random.key(0)
    evaluate = jax.jit(pc.evaluate_item, static_argnums=5)
    good = evaluate(tables, right, previous, jnp.int32(40), key, 500)
    bad = evaluate(tables, left, previous, jnp.int32(40), key, 500)
    assert float(good.success) == 1.0
    assert float(bad.success) == 0.0
    # The step limit counts: from vertex 0 the goal is 10 steps away.
    greedy = pc.greedy_policy(right)
    short = jax.jit(pc.reaches_goal)(tables, greedy, jnp.int32(9))
    assert not bool(short[0]) and bool(short[1])
    assert greedy.dtype == jnp.int32


def _reference_rollout(grid: Grid, goal, policy, start, max_steps):
    """Roll the greedy policy out one step at a time (the dissertation's Monte-Carlo loop)."""
    index = grid.unravel(np.array([start]))[0]
    shape = np.array(grid.shape)
    for _ in range(max_steps):
        if goal[grid.ravel(index)]:
            return True
        action = policy[grid.ravel(index)]
        moved = index.copy()
        moved[action // 2] += 2 * (action % 2) - 1
        if moved[action // 2] < 0 or moved[action // 2] >= shape[action // 2]:
            return False
        index = moved
    return bool(goal[grid.ravel(index)])


def test_pointer_doubling_equals_step_by_step_rollouts():
    rng = np.random.default_rng(1)
    grid = Grid.make((0.0, 0.0), (6.0, 4.0), (1.0, 1.0))
    goal = np.zeros(grid.size, bool)
    goal[[grid.ravel(np.array([3, 2])), grid.ravel(np.array([5, 0]))]] = True
    tables = _tables(grid, goal, pad=5)
    reaches = jax.jit(pc.reaches_goal)
    for trial in range(20):
        policy = rng.integers(0, 4, grid.size + 5).astype(np.int32)
        max_steps = int(rng.integers(1, 30))
        reached = np.asarray(reaches(tables, jnp.asarray(policy), jnp.int32(max_steps)))
        expected = [
            _reference_rollout(grid, goal, policy, s, max_steps) for s in range(grid.size)
        ]
        np.testing.assert_array_equal(reached[: grid.size], expected, err_msg=f"trial {trial}")
        assert not reached[grid.size :].any()  # padding never succeeds


def test_policy_change_counts_real_vertices_only():
    grid, goal = _chain()
    tables = _tables(grid, goal, pad=4)
    q = jnp.zeros((grid.size + 4, 2)).at[:, 1].set(1.0)
    previous = jnp.ones(grid.size + 4, jnp.int32).at[:3].set(0)  # 3 of 11 differ
    evaluate = jax.jit(pc.evaluate_item, static_argnums=5)
    out = evaluate(tables, q, previous, jnp.int32(40), jax.random.key(0), 100)
    np.testing.assert_allclose(float(out.policy_change), 3 / 11, rtol=1e-6)


def test_criteria_need_both_and_never_the_first_pause():
    def evaluation(change, success):
        return pc.Evaluation(jnp.zeros(1, jnp.int32), jnp.float32(change), jnp.float32(success))

    kwargs = dict(max_policy_change=0.05, min_success=0.98)
    assert not pc.criteria_met(evaluation(0.0, 1.0), jnp.bool_(True), **kwargs)
    assert pc.criteria_met(evaluation(0.0, 1.0), jnp.bool_(False), **kwargs)
    assert not pc.criteria_met(evaluation(0.06, 1.0), jnp.bool_(False), **kwargs)
    assert not pc.criteria_met(evaluation(0.0, 0.97), jnp.bool_(False), **kwargs)
    assert pc.criteria_met(evaluation(0.049, 0.98), jnp.bool_(False), **kwargs)


def test_batch_boundary_checks_shapes():
    import pytest

    grid, goal = _chain()
    tables = jax.tree_util.tree_map(lambda a: a[None], _tables(grid, goal))
    q = jnp.zeros((2, 1, grid.size, 2))
    keys = jax.random.split(jax.random.key(0), 2).reshape(2, 1)
    steps = jnp.full((2, 1), 40, jnp.int32)
    good = pc.evaluate_batch(tables, q, jnp.zeros((2, 1, grid.size), jnp.int32), steps, keys, 10)
    assert good.success.shape == (2, 1)
    with pytest.raises(AssertionError):
        pc.evaluate_batch(tables, q, jnp.zeros((2, 1, 3), jnp.int32), steps, keys, 10)
