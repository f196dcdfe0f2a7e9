"""Monte-Carlo success with a fraction of random actions (``pc.random_actions``, Ch. VIII.1.c)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BowlProblem, bowl_config

from mgap_jax import config as config_module
from mgap_jax.config import ConfigError
from mgap_jax.core import controller as controller_module
from mgap_jax.core import policy as pc
from mgap_jax.core.grids import Grid
from mgap_jax.core.learning import uniform_index
from mgap_jax.core.qlearning import RegionTables
from mgap_jax.runs import driver, presets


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


def _controller(grid: Grid, goal: np.ndarray, policy: np.ndarray, max_steps: int, runs: int = 1):
    """The final controller of ``runs`` one-level runs on ``grid``, each acting as ``policy``."""
    starts = np.flatnonzero(~goal)
    tables = controller_module.ControllerTables(
        lower=jnp.asarray([grid.lower], jnp.float32),
        upper=jnp.asarray([grid.upper], jnp.float32),
        spacing=jnp.asarray([grid.spacing], jnp.float32),
        shape=jnp.asarray([grid.shape], jnp.int32),
        offset=jnp.zeros(1, jnp.int32),
        depth=jnp.ones(1, jnp.int32),
        terminal=jnp.asarray(goal),
        space_lower=jnp.asarray(grid.lower, jnp.float32),
        space_upper=jnp.asarray(grid.upper, jnp.float32),
        starts=jnp.asarray(starts, jnp.int32),
        start_points=jnp.asarray(grid.coordinates(starts), jnp.float32),
    )
    q = jnp.repeat(jax.nn.one_hot(jnp.asarray(policy[: grid.size]), 2 * grid.ndim)[None], runs, 0)
    return controller_module.Controller(tables, q, max_steps)


def _exact_success(grid: Grid, goal, policy, epsilon: float, max_steps: int) -> float:
    """The expected success of an epsilon-greedy rollout from a uniform non-goal vertex, by
    dynamic programming over the steps (plain numpy): with probability ``epsilon`` an action
    uniform over all 2N, else ``policy``; a goal absorbs, a move past the edge fails."""
    n_actions = 2 * grid.ndim
    shape = np.array(grid.shape)
    index = grid.unravel(np.arange(grid.size))
    nxt = np.full((grid.size, n_actions), -1)
    for a in range(n_actions):
        moved = index.copy()
        moved[:, a // 2] += 2 * (a % 2) - 1
        inside = np.all((moved >= 0) & (moved < shape), axis=1)
        nxt[inside, a] = grid.ravel(moved[inside])
    chance = np.full((grid.size, n_actions), epsilon / n_actions)
    chance[np.arange(grid.size), policy[: grid.size]] += 1 - epsilon
    p = goal.astype(float)
    for _ in range(max_steps):
        after = np.where(nxt >= 0, p[np.maximum(nxt, 0)], 0.0)
        p = np.where(goal, 1.0, np.sum(chance * after, axis=1))
    return float(p[~goal].mean())


_evaluate = jax.jit(pc.evaluate_item, static_argnums=(5, 6))


def _square():
    """A 9 x 9 grid with its goal in a corner and the policy that walks there (+x, then +y)."""
    grid = Grid.make((0.0, 0.0), (8.0, 8.0), (1.0, 1.0))
    goal = np.zeros(grid.size, bool)
    goal[grid.ravel(np.array([8, 8]))] = True
    toward = np.where(grid.unravel(np.arange(grid.size))[:, 0] < 8, 1, 3)
    return grid, goal, toward.astype(np.int32)


# ------------------------------------------------------------------------- (1) fraction 0


@pytest.mark.slow  # about 7 s on 2 cores
def test_fraction_zero_is_the_greedy_evaluation_bitwise():
    rng = np.random.default_rng(0)
    grid = Grid.make((0.0, 0.0), (6.0, 4.0), (1.0, 1.0))
    goal = np.zeros(grid.size, bool)
    goal[[grid.ravel(np.array([3, 2])), grid.ravel(np.array([5, 0]))]] = True
    tables = _tables(grid, goal, pad=5)
    q = jnp.asarray(rng.normal(size=(grid.size + 5, 4)), jnp.float32)
    previous = jnp.zeros(grid.size + 5, jnp.int32)
    key = jax.random.key(3)
    default = _evaluate(tables, q, previous, jnp.int32(20), key, 256)
    zero = _evaluate(tables, q, previous, jnp.int32(20), key, 256, 0.0)
    # today's computation, spelled out: uniform starts, then the pointer doubling
    starts = tables.starts[uniform_index(jax.random.uniform(key, (256,)), tables.n_starts)]
    reached = pc.reaches_goal(tables, pc.greedy_policy(q), jnp.int32(20))[starts]
    today = jnp.mean(reached.astype(jnp.float32))
    assert 0 < float(today) < 1
    for out in (default, zero):
        assert np.asarray(out.success).tobytes() == np.asarray(today).tobytes()
    # the batched form the driver calls
    batch_tables = jax.tree_util.tree_map(lambda a: a[None], tables)
    keys = jnp.stack([key, jax.random.key(4)]).reshape(2, 1)
    args = (batch_tables, jnp.stack([q, q])[:, None], jnp.zeros((2, 1, grid.size + 5), jnp.int32),
            jnp.full((2, 1), 20, jnp.int32), keys, 256)
    np.testing.assert_array_equal(pc.evaluate_batch(*args).success,
                                  pc.evaluate_batch(*args, 0.0).success)
    assert float(pc.evaluate_batch(*args).success[0, 0]) == float(today)
    # the step-by-step simulator agrees with the doubling when nothing is random
    simulated = jax.jit(pc.random_action_success, static_argnums=5)(
        tables, pc.greedy_policy(q), jnp.int32(20), starts, jax.random.key(9), 0.0)
    np.testing.assert_array_equal(simulated, reached)


def test_fraction_zero_final_success_is_the_greedy_controller():
    grid, goal, _ = _square()
    rng = np.random.default_rng(2)
    policy = _square()[2].copy()
    policy[rng.choice(grid.size, 12, replace=False)] = 0  # some vertices lead into the wall
    control = _controller(grid, goal, policy, 30)
    keys = jax.random.split(jax.random.key(1), 1)
    greedy = control.success(keys, n_starts=32)
    np.testing.assert_array_equal(greedy, control.success(keys, n_starts=32, random_actions=0.0))
    # one greedy rollout at a time from the same starts (32 starts: the mean is exact)
    draws = jax.random.uniform(keys[0], (32,), jnp.float32)
    points = control.tables.start_points[uniform_index(draws, control.tables.starts.shape[0])]
    one_by_one = np.mean([control.rollout(p)[0] for p in np.asarray(points)])
    assert 0 < greedy[0] < 1
    assert greedy[0] == one_by_one


# ------------------------------------------------------------------------- (2) the reference


@pytest.mark.parametrize("epsilon", [0.3, 0.999])
def test_pause_success_matches_the_exact_epsilon_greedy_value(epsilon):
    grid, goal, toward = _square()
    max_steps = 32
    exact = _exact_success(grid, goal, toward, epsilon, max_steps)
    tables = _tables(grid, goal, pad=3)
    policy = jnp.asarray(np.r_[toward, np.zeros(3, np.int32)])
    q = jax.nn.one_hot(policy, 4)
    n = 10000
    out = _evaluate(tables, q, policy, jnp.int32(max_steps), jax.random.key(7), n, epsilon)
    sigma = np.sqrt(exact * (1 - exact) / n)
    assert abs(float(out.success) - exact) < 5 * sigma + 1e-6, (float(out.success), exact)


def test_final_success_matches_the_exact_epsilon_greedy_value():
    grid, goal, toward = _square()
    max_steps = 32
    control = _controller(grid, goal, toward, max_steps, runs=2)
    keys = jax.random.split(jax.random.key(5), 2)
    n = 10000
    for epsilon in (0.3, 0.999):
        exact = _exact_success(grid, goal, toward, epsilon, max_steps)
        got = control.success(keys, n_starts=n, random_actions=epsilon)
        sigma = np.sqrt(exact * (1 - exact) / n)
        assert np.all(np.abs(got - exact) < 5 * sigma + 1e-6), (got, exact)
        assert got[0] != got[1]  # the runs draw their own numbers


def test_success_falls_from_greedy_to_a_random_walk():
    grid, goal, toward = _square()
    max_steps = 32
    tables = _tables(grid, goal, pad=3)
    policy = jnp.asarray(np.r_[toward, np.zeros(3, np.int32)])
    q = jax.nn.one_hot(policy, 4)

    def success(epsilon):
        return float(_evaluate(tables, q, policy, jnp.int32(max_steps), jax.random.key(11),
                              10000, epsilon).success)

    walk = _exact_success(grid, goal, toward, 1.0, max_steps)  # every action at random
    assert walk < 0.1
    greedy, moderate, nearly_random = success(0.0), success(0.3), success(0.999)
    assert greedy == 1.0
    assert walk + 0.1 < moderate < greedy - 0.1
    assert abs(nearly_random - walk) < 0.015


# ------------------------------------------------------------------------- (3) the key


@pytest.mark.parametrize("value", [-0.1, 1.0, "x"])
def test_bad_fractions_are_refused_naming_the_key(value):
    with pytest.raises(ConfigError) as error:
        bowl_config(pc={"random_actions": value})
    message = str(error.value)
    assert message.startswith("pc.random_actions: expected ") and "\n" not in message


def test_the_fraction_reads_and_writes_back():
    assert bowl_config().pc.random_actions == 0.0
    config = bowl_config(pc={"random_actions": 0.05})
    assert config_module.from_dict(config_module.to_dict(config)).pc.random_actions == 0.05
    assert presets.load("airfoil-4d").pc.random_actions == 0.05


# ------------------------------------------------------------------------- the driver


@pytest.mark.slow  # about 11 s on 2 cores
def test_a_run_evaluates_every_pause_and_the_final_success_with_random_actions():
    config = bowl_config(aag={"enabled": False}, budget={"episodes": 100},
                         pc={"every": 50, "rollouts": 400, "random_actions": 0.5},
                         run={"seeds": 2, "final_rollouts": 400})
    result = driver.run(config, problem=BowlProblem())
    region = result.levels[0].regions[0]
    assert region.episodes.tolist() == [100, 100]  # the budget: the last pause saw the final q
    # the last pause's success is the epsilon-greedy one of the final tables, not the greedy one
    n = 64  # the padded vertex count of the 9 x 7 bowl grid
    goal = np.zeros(n, bool)
    goal[: region.grid.size] = region.goal
    starts = np.zeros(n, np.int32)
    starts[: (~region.goal).sum()] = np.flatnonzero(~region.goal)
    tables = RegionTables(
        metric=jnp.zeros((1, n)), goal=jnp.asarray(goal)[None], sink=jnp.zeros((1, n), bool),
        coords=jnp.zeros((1, n, 2)), starts=jnp.asarray(starts)[None],
        n_starts=jnp.asarray([(~region.goal).sum()], jnp.int32),
        shape=jnp.asarray([region.grid.shape], jnp.int32),
        strides=jnp.asarray([region.grid.strides], jnp.int32),
    )
    q = np.zeros((2, 1, n, 4), np.float32)
    q[:, 0, : region.grid.size] = region.q
    keys = driver.item_keys(result.seeds, 1, 1, 1, 1)  # level 1, region 0, pause 1, rollouts
    args = (tables, jnp.asarray(q), jnp.zeros((2, 1, n), jnp.int32),
            jnp.full((2, 1), region.max_steps, jnp.int32), keys, 400)
    noisy = np.asarray(pc.evaluate_batch(*args, 0.5).success, np.float64)[:, 0]
    greedy = np.asarray(pc.evaluate_batch(*args).success, np.float64)[:, 0]
    np.testing.assert_array_equal(region.history_success[-1], noisy)
    assert np.all(noisy < greedy)
    # and the final success is the controller's with the same fraction
    control = controller_module.Controller.from_result(result)
    final_keys = driver._keys(result.seeds, 0, 0, 0, 2)
    np.testing.assert_array_equal(
        result.final_success, control.success(final_keys, n_starts=400, random_actions=0.5))
    assert np.all(result.final_success < control.success(final_keys, n_starts=400))
