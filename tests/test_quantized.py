"""Tests of mgap_jax/core/quantized.py: regions, the quantized Q-learning block against plain NumPy
references written here, batches of seeds, carry-over, the result file and the controller."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.core import learning
from mgap_jax.core import quantized as qz
from mgap_jax.envs import pendulum

# ------------------------------------------------------------------------------------ regions


def test_region_contains_support_and_bounds():
    band = qz.Polyhedron.strip((23.3, 1.0), 0.0, 20.0)
    box = qz.Polyhedron.box((-12.0, -10.0), (12.0, 10.0))
    region = band.intersect(box)
    points = np.array(
        [[0.0, 0.0], [0.5, 8.0], [0.5, 9.0], [1.0, -4.0], [-1.3, 10.0], [13.0, -290.0]]
    )
    expected = np.array([True, True, False, True, False, False])
    np.testing.assert_array_equal(region.contains(points), expected)
    np.testing.assert_array_equal(
        np.asarray(jax.jit(region.contains)(jnp.asarray(points))), expected
    )
    lower, upper = region.bounds()
    np.testing.assert_allclose(lower, (-30.0 / 23.3, -10.0))
    np.testing.assert_allclose(upper, (30.0 / 23.3, 10.0))
    assert region.support((23.3, 1.0)) == pytest.approx((-20.0, 20.0))
    with pytest.raises(ValueError, match="unbounded"):
        band.bounds()
    with pytest.raises(ValueError, match="empty"):
        qz.Polyhedron.box((0.0, 0.0), (1.0, 1.0)).intersect(
            qz.Polyhedron.strip((1.0, 0.0), 5.0, 1.0)
        ).bounds()
    assert qz.Polyhedron.from_dict(region.to_dict()) == region
    assert region.describe(("theta", "theta_dot")) == (
        "|theta| <= 12 and |theta_dot| <= 10 and |theta_dot + 23.3 theta| <= 20"
    )


def test_region_sample_lies_inside_and_fills_it():
    region = qz.Polyhedron.strip((20.0, 1.0), 0.0, 8.6).intersect(
        qz.Polyhedron.box((-12.0, -50.0), (12.0, 50.0))
    )
    u = np.random.default_rng(0).random((40000, 2))
    points = np.asarray(
        region.sample(jnp.asarray(u, jnp.float64))
        if jax.config.jax_enable_x64
        else region.sample(jnp.asarray(u)),
        np.float64,
    )
    assert region.contains(points).mean() > 0.999
    lower, upper = region.bounds()
    assert points[:, 0].min() == pytest.approx(lower[0], abs=0.01)
    assert points[:, 0].max() == pytest.approx(upper[0], abs=0.01)
    # Inside the band away from the box's cut, theta_d + 20 theta is uniform on [-8.6, 8.6].
    middle = np.abs(points[:, 0]) < 2.0
    sigma = points[middle, 1] + 20.0 * points[middle, 0]
    assert np.mean(sigma > 4.3) == pytest.approx(0.25, abs=0.02)
    with pytest.raises(ValueError, match="at most one other"):
        _ = (
            qz.Polyhedron.strip((0.0, 1.0, 1.0), 0.0, 1.0)
            .intersect(qz.Polyhedron.box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)))
            .sample(jnp.zeros(3))
        )


# ------------------------------------------------------------------- a hand-made toy problem


def walk_problem(max_steps=4):
    """A 1-D walk: the state is the position, an action adds its value (-1 or +1); the outer
    region is [-3, 3], the goal [-0.5, 0.5]; quantization 1."""
    level = qz.Level(
        actions=(-1.0, 1.0),
        spacing=(1.0,),
        goal=qz.Polyhedron.box((-0.5,), (0.5,)),
        outer=qz.Polyhedron.box((-3.0,), (3.0,)),
    )
    return qz.QuantizedProblem(
        name="walk",
        step=lambda s, a: s + a,
        coordinates=lambda s: s,
        initial_state=lambda c: c,
        extent=qz.Polyhedron.box((-5.0,), (5.0,)),
        levels=(level,),
        max_steps=max_steps,
    )


def test_hand_made_transitions_update_q_as_computed_by_hand():
    problem = walk_problem()
    settings = qz.QuantizedSettings(
        alpha=0.5, gamma=0.5, epsilon_start=1.0, epsilon_end=1.0, epsilon_episodes=0, episodes=3
    )
    assert problem.grids[0].shape == (7,)  # vertices -3..3: index = s + 3
    # epsilon = 1: every action is random, floor(u * 2): 0.25 -> -1, 0.75 -> +1.
    uniforms = np.array([0.25, 0.25, 0.75, 0.75, 0.25, 0.75], np.float32)
    starts = np.zeros((6, 1), np.float32)
    starts[0, 0] = 5 / 6  # episode 1 starts at -3 + 6 u = 2
    starts[4, 0] = 0.1  # episode 2 at -2.4 (vertex -2)
    starts[5, 0] = 0.5  # episode 3 at 0
    learner = qz.init_state(problem, 0, settings.episodes)
    out = qz.run_steps(
        problem,
        0,
        settings,
        settings.hyper(),
        learner,
        jnp.asarray(uniforms),
        jnp.asarray(starts),
    )
    q = np.zeros((7, 2))
    # Episode 1: 2 -> 1 (r 0), 1 -> 0 (goal, r +1), 0 -> 1, 1 -> 2, then the step limit.
    q[4, 0] = 0.5 * (1.0 + 0.5 * 0.0)  # 0.5
    q[3, 1] = 0.5 * (0.0 + 0.5 * q[4].max())  # 0.125
    # Episode 2: -2 -> -3.4 leaves the outer region: -1, terminal (no bootstrap).
    q[1, 0] = 0.5 * -1.0
    # Episode 3: 0 -> 1.
    q[3, 1] += 0.5 * (0.0 + 0.5 * q[4].max() - q[3, 1])  # 0.1875
    np.testing.assert_allclose(np.asarray(out.q), q, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(out.visits), [0, 1, 0, 2, 2, 1, 0])
    np.testing.assert_array_equal(np.asarray(out.lengths), [4, 1, 0])
    np.testing.assert_allclose(np.asarray(out.returns), [1.0, -1.0, 0.0])
    assert int(out.episodes) == 2 and int(out.step) == 1 and int(out.steps) == 6
    assert float(out.system_state[0]) == pytest.approx(1.0)


def test_greedy_takes_the_first_of_equal_values_and_stops_at_the_target():
    problem = walk_problem(max_steps=100)
    settings = qz.QuantizedSettings(
        alpha=0.5, gamma=0.5, epsilon_start=0.0, epsilon_end=0.0, epsilon_episodes=0, episodes=1
    )
    learner = qz.init_state(problem, 0, 1)
    starts = np.full((10, 1), 0.5, np.float32)  # start at 0
    out = qz.run_steps(
        problem, 0, settings, settings.hyper(), learner, jnp.full((10,), 0.5), jnp.asarray(starts)
    )
    # Always action 0 (-1): 0 -> -1 -> -2 -> -3 -> -4 (out): 4 steps, then nothing.
    assert int(out.episodes) == 1 and int(out.steps) == 4
    np.testing.assert_array_equal(np.asarray(out.lengths), [4])
    np.testing.assert_array_equal(np.asarray(out.visits), [1, 1, 1, 1, 0, 0, 0])


def test_epsilon_is_annealed_linearly_per_episode_and_gamma_is_constant():
    settings = qz.QuantizedSettings(epsilon_start=1.0, epsilon_end=0.2, epsilon_episodes=100)
    params = settings.hyper()
    values = [learning.exploration(settings.schedule, params, jnp.int32(e))
              for e in (0, 50, 100, 500)]
    np.testing.assert_allclose([float(v[0]) for v in values], [1.0, 0.6, 0.2, 0.2], rtol=1e-6)
    assert {float(v[1]) for v in values} == {float(np.float32(settings.gamma))}


def test_the_learner_is_a_tabular_learner_and_learns_to_a_target():
    problem = walk_problem(max_steps=5)
    settings = qz.QuantizedSettings(episodes=6, epsilon_episodes=6, block_steps=8)
    learner = qz.QuantizedLearner(problem, 0, settings)
    assert isinstance(learner, learning.TabularLearner) and learner.n_actions == 2
    keys = qz.run_keys([3, 4])
    whole = learner.learn(settings.hyper(2), learner.init_state(2), keys)
    assert isinstance(whole, learning.LearnerState)
    np.testing.assert_array_equal(np.asarray(whole.episodes), [6, 6])
    part = learner.learn(settings.hyper(2), learner.init_state(2), keys, jnp.int32(2))
    np.testing.assert_array_equal(np.asarray(part.episodes), [2, 2])
    assert (np.asarray(part.lengths)[:, 2:] == 0).all()
    # the first two episodes are those of the whole level, decision for decision
    np.testing.assert_array_equal(np.asarray(part.lengths)[:, :2],
                                  np.asarray(whole.lengths)[:, :2])
    np.testing.assert_array_equal(np.asarray(learner.greedy_policy(whole.q)),
                                  np.argmax(np.asarray(whole.q), axis=-1))


# -------------------------------------------------------- the pendulum against a NumPy reference


PARAMS = pendulum.PendulumParams()


def reference_rk4(state, force, p=PARAMS):
    def f(s):
        _, x_dot, theta, theta_dot = s
        big_m, m, length, g = p.cart_mass, p.pole_mass, p.length, p.gravity
        sin, cos = np.sin(theta), np.cos(theta)
        push = force + m * length * theta_dot**2 * sin
        den = big_m + m * sin**2
        return np.array(
            [
                x_dot,
                (push - m * g * sin * cos) / den,
                theta_dot,
                ((big_m + m) * g * sin - cos * push) / (length * den),
            ]
        )

    h = p.dt / p.substeps
    for _ in range(p.substeps):
        k1 = f(state)
        k2 = f(state + 0.5 * h * k1)
        k3 = f(state + 0.5 * h * k2)
        k4 = f(state + h * k3)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return state


def reference_learning(level, q, uniforms, starts, alpha, gamma, epsilon, episodes):
    """Sequential Q-learning on pendulum level 1 or 2 (Table XII bands written out here)."""
    grid = [((-12.0, -50.0), 1.0, (25, 101)), ((-3.2, -50.0), 0.2, (33, 501))][level]
    lower, h, shape = np.array(grid[0]), grid[1], grid[2]
    forces = [(-15.0, 15.0), (-5.0, 5.0)][level]

    def vertex(s):
        steps = np.clip(np.rint((s - lower) / h), 0, np.array(shape) - 1).astype(int)
        return steps[0] * shape[1] + steps[1]

    def band(s, slope, width):
        return abs(s[1] + slope * s[0]) <= width

    def outer(s):
        return abs(s[0]) <= 12.0 and (level == 0 or band(s, 23.3, 20.0))

    def goal(s):
        return band(s, 23.3, 20.0) if level == 0 else band(s, 20.0, 8.6)

    def start(u):
        if level == 0:
            return np.array([-12.0 + 24.0 * u[0], -10.0 + 20.0 * u[1]])
        extent = 30.0 / 23.3  # band 1 within |theta_d| <= 10
        theta = -extent + 2 * extent * u[0]
        low, high = max(-10.0, -23.3 * theta - 20.0), min(10.0, -23.3 * theta + 20.0)
        return np.array([theta, low + u[1] * (high - low)])

    q = q.copy()
    visits = np.zeros(q.shape[0], int)
    lengths, state, step, done = [], None, 0, 0
    for u, u_start in zip(uniforms, starts, strict=True):
        if done == episodes:
            break
        if step == 0:
            s = start(u_start)
            state = np.array([0.0, 0.0, np.radians(s[0]), np.radians(s[1])])
        here = vertex(np.degrees(state[2:]))
        if u < epsilon:
            action = min(int(u / epsilon * 2), 1)
        else:
            action = int(np.argmax(q[here]))
        state = reference_rk4(state, forces[action])
        s = np.degrees(state[2:])
        inside = outer(s)
        reward = -1.0 if not inside else (1.0 if goal(s) else 0.0)
        target = reward + (gamma * q[vertex(s)].max() if inside else 0.0)
        q[here, action] += alpha * (target - q[here, action])
        visits[here] += 1
        step += 1
        if not inside or step >= 1000:
            lengths.append(step)
            step, done = 0, done + 1
    return q, visits, lengths


@pytest.mark.parametrize("level", [0, 1])
def test_pendulum_learning_matches_a_numpy_reference(x64, level):
    problem = pendulum.build({"name": "pendulum"})
    settings = qz.QuantizedSettings(
        epsilon_start=0.6, epsilon_end=0.6, epsilon_episodes=0, episodes=40, alpha=0.3, gamma=0.7
    )
    rng = np.random.default_rng(level)
    steps = 600
    uniforms, starts = rng.random(steps), rng.random((steps, 2))
    grid = problem.grids[level]
    q0 = rng.normal(0.0, 0.01, (grid.size, 2))
    learner = qz.init_state(problem, level, settings.episodes, q=q0)
    out = qz.run_steps(
        problem,
        level,
        settings,
        settings.hyper(),
        learner,
        jnp.asarray(uniforms),
        jnp.asarray(starts),
    )
    q, visits, lengths = reference_learning(
        level, q0, uniforms, starts, settings.alpha, settings.gamma, 0.6, settings.episodes
    )
    assert len(lengths) >= 5 and int(out.episodes) == len(lengths)
    np.testing.assert_array_equal(np.asarray(out.lengths)[: len(lengths)], lengths)
    np.testing.assert_array_equal(np.asarray(out.visits), visits)
    np.testing.assert_allclose(np.asarray(out.q), q, rtol=0, atol=1e-10)
    assert np.abs(q - q0).max() > 0.05


# -------------------------------------------------------------------------- batches of seeds


TINY = qz.QuantizedSettings(episodes=12, epsilon_episodes=12, block_steps=512)


@pytest.fixture(scope="module")
def case1():
    return pendulum.build({"name": "pendulum-q"})


@pytest.mark.slow  # about 6 s on 2 cores
def test_a_batch_of_seeds_is_one_compiled_call_and_reproducible(case1):
    before = qz._learn_batch._cache_size()
    first = qz.learn_quantized_level(case1, 0, qz.run_keys([0, 1, 2]), TINY)
    assert qz._learn_batch._cache_size() == before + 1
    again = qz.learn_quantized_level(case1, 0, qz.run_keys([0, 1, 2]), TINY)
    assert qz._learn_batch._cache_size() == before + 1
    np.testing.assert_array_equal(first.q, again.q)
    np.testing.assert_array_equal(first.episode_lengths, again.episode_lengths)
    assert first.q.shape == (3, case1.grids[0].size, 2)
    assert np.all(first.episode_lengths > 0) and np.all(first.steps == first.episode_lengths.sum(1))
    assert not np.array_equal(first.q[0], first.q[1])
    assert not np.array_equal(first.episode_lengths[1], first.episode_lengths[2])
    alone = qz.learn_quantized_level(case1, 0, qz.run_keys([1]), TINY)
    np.testing.assert_array_equal(alone.q[0], first.q[1])
    vmapped = qz.learn_quantized_level(
        case1, 0, qz.run_keys([0, 1, 2]), dataclasses.replace(TINY, runs_in_parallel=3)
    )
    np.testing.assert_array_equal(vmapped.q, first.q)
    np.testing.assert_array_equal(vmapped.visits, first.visits)


@pytest.mark.slow  # about 10 s on 2 cores
def test_learn_all_levels_with_carry_over_and_save_load(tmp_path):
    problem = pendulum.build({"name": "pendulum"})
    settings = qz.QuantizedSettings(episodes=8, epsilon_episodes=8, block_steps=256)
    levels = []
    result = qz.learn(problem, [4, 5], settings, progress=levels.append)
    assert [record.index for record in levels] == [0, 1, 2]
    assert result.levels[2].q.shape == (2, problem.grids[2].size, 2)
    path = result.save(tmp_path / "run" / "result.npz")
    assert [p.name for p in path.parent.iterdir()] == ["result.npz"]  # no temporary left
    loaded = qz.QuantizedResult.load(path)
    assert loaded.seeds == [4, 5] and loaded.settings == result.settings
    for a, b in zip(result.levels, loaded.levels, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.visits, b.visits)
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        assert a.grid == b.grid and a.outer == b.outer and a.goal == b.goal
    rebuilt = pendulum.build(loaded.problem)
    before = qz.simulate(problem, result, pendulum.table_ix_state(), 2.0)
    after = qz.simulate(rebuilt, loaded, pendulum.table_ix_state(), 2.0)
    np.testing.assert_array_equal(before.series["theta"], after.series["theta"])
    with pytest.raises(ValueError, match="does not match"):
        qz.simulate(
            pendulum.build(
                {"name": "pendulum", "quantization": [[1.0, 1.0], [0.25, 0.25], [0.05, 0.05]]}
            ),
            loaded,
            pendulum.table_ix_state(),
            1.0,
        )


def test_carry_over_copies_the_nearest_coarse_vertex():
    problem = pendulum.build({"name": "pendulum"})
    coarse = problem.grids[0]
    rng = np.random.default_rng(2)
    q = rng.normal(size=(1, coarse.size, 2))
    fine_q = qz.carry_over_nearest(problem, 1, q)
    fine = problem.grids[1]
    assert fine_q.shape == (1, fine.size, 2)
    points = fine.vertices()
    for index in rng.integers(0, fine.size, 50):
        theta, rate = points[index]
        i = int(np.clip(np.rint((theta + 12.0) / 1.0), 0, 24))
        k = int(np.clip(np.rint((rate + 50.0) / 1.0), 0, 100))
        np.testing.assert_array_equal(fine_q[0, index], q[0, i * 101 + k])
    np.testing.assert_array_equal(qz.action_map((-5.0, 5.0), (-15.0, 15.0)), [0, 1])
    np.testing.assert_array_equal(qz.action_map((1.0, -1.0, 0.0), (-15.0, 15.0)), [1, 0, 0])


def test_max_abs_after_ignores_the_first_seconds():
    time = np.arange(11) * 1.0
    values = np.array([[5.0, 4, 3, 2, 1, 0.5, -0.4, 0.3, 0.2, 0.1, 0.0]] * 2)
    trajectory = qz.Trajectory(
        time,
        {"theta": values},
        np.zeros((2, 10)),
        np.ones((2, 10)),
        np.array([False, True]),
        np.array([math.nan, 3.0]),
    )
    np.testing.assert_array_equal(qz.max_abs_after(trajectory, "theta", 5.0), [0.5, math.inf])


def test_float64_when_x64_is_on(x64, case1):
    out = qz.learn_quantized_level(case1, 0, qz.run_keys([0]), TINY)
    assert out.q.dtype == np.float64 and out.episode_returns.dtype == np.float64
    trajectory = qz.simulate(case1, [out.q], pendulum.table_ix_state(), 1.0)
    assert trajectory.series["theta"].dtype == np.float64


@pytest.mark.slow
@pytest.mark.long  # 8 seeds of 5,000 episodes a level and 300 s simulations
def test_acceptance_median_controllers_balance_for_300_s():
    """Issue 5 acceptance: 8 seeds, 5000 episodes a level, Table VIII's alpha and gamma."""
    settings = qz.QuantizedSettings()
    start = pendulum.table_ix_state()
    aag = pendulum.build({"name": "pendulum"})
    trajectory = qz.simulate(aag, qz.learn(aag, range(8), settings), start, 300.0)
    assert np.median(np.where(trajectory.fell, math.inf, 0.0)) == 0.0
    assert np.median(qz.max_abs_after(trajectory, "theta", 5.0)) <= 0.5
    case1 = pendulum.build({"name": "pendulum-q"})
    trajectory = qz.simulate(case1, qz.learn(case1, range(8), settings), start, 300.0)
    assert np.median(qz.max_abs_after(trajectory, "theta", 0.0)) <= 2.0
