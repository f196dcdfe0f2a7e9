"""Tests of envs/pendulum.py: the cart-pole physics, the configuration and the learning problem
(Lampton 2009, Ch. VII; SPEC-ENVS 6.1)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mgap_jax.config import ConfigError
from mgap_jax.core import quantized
from mgap_jax.envs import pendulum
from mgap_jax.report import plots_dynamic

PARAMS = pendulum.PendulumParams()


def eq_7_1(state, force, p=PARAMS):
    """Eq. 7.1 (the consistent form of SPEC-ENVS 6.1) for scipy, in plain NumPy."""
    _, x_dot, theta, theta_dot = state
    big_m, m, length, g = p.cart_mass, p.pole_mass, p.length, p.gravity
    s, c = np.sin(theta), np.cos(theta)
    denominator = big_m + m * s**2
    push = force + m * length * theta_dot**2 * s
    x_dd = (push - m * g * s * c) / denominator
    theta_dd = ((big_m + m) * g * s - c * push) / (length * denominator)
    return np.array([x_dot, x_dd, theta_dot, theta_dd])


# ---------------------------------------------------------------------------------- physics


def trajectory(state, forces, dt=PARAMS.dt, substeps=PARAMS.substeps):
    """The states after each interval, ``forces`` held one interval each (one compiled scan)."""

    @jax.jit
    def run(start, held):
        def body(s, force):
            s = pendulum.rk4_step(s, force, PARAMS, dt=dt, substeps=substeps)
            return s, s

        return jax.lax.scan(body, start, held)[1]

    return np.asarray(run(jnp.asarray(state), jnp.asarray(forces, jnp.result_type(float))))


def test_energy_and_momentum_are_conserved_without_force(x64):
    start = np.array([0.3, -0.4, 0.25, 0.6])
    p = PARAMS
    start_energy = float(pendulum.energy(jnp.asarray(start), p))

    def momentum(s):
        return (p.cart_mass + p.pole_mass) * s[..., 1] + p.pole_mass * p.length * (
            np.cos(s[..., 2]) * s[..., 3]
        )

    drifts = []
    for dt in (0.01, 0.005):
        steps = int(round(1.5 / dt))
        states = trajectory(start, np.zeros(steps), dt=dt, substeps=1)
        energies = np.asarray(pendulum.energy(jnp.asarray(states), p))
        drifts.append(np.max(np.abs(energies - start_energy)))
        np.testing.assert_allclose(momentum(states), momentum(start), rtol=1e-7)
    assert abs(states[-1, 2] - start[2]) > 0.3  # it fell a good way
    assert drifts[0] < 1e-8 * start_energy
    assert drifts[0] / drifts[1] > 12  # fourth order: halving dt divides the error by ~16


def test_energy_changes_by_the_work_of_the_force(x64):
    # With a force F held, dE/dt = F x_d: the energy is not conserved (a check on the test).
    state = jnp.array([0.0, 0.5, 0.05, 0.0])
    before = float(pendulum.energy(state, PARAMS))
    after = float(pendulum.energy(pendulum.rk4_step(state, 10.0, PARAMS, dt=0.01), PARAMS))
    assert after - before == pytest.approx(10.0 * 0.5 * 0.01, rel=0.05)


def test_small_angle_growth_rate_matches_the_linearized_equation(x64):
    rate = pendulum.growth_rate(PARAMS)
    assert rate == pytest.approx(math.sqrt(6 * 9.81 / 25))
    states = trajectory([0.0, 0.0, 1e-7, 0.0], np.zeros(60))  # 3 s
    thetas = np.concatenate([[1e-7], states[:, 2]])
    t = np.arange(61) * PARAMS.dt
    # theta_d(0) = 0: theta = theta_0 cosh(rate t) in the linear regime.
    np.testing.assert_allclose(thetas, 1e-7 * np.cosh(rate * t), rtol=1e-6)
    measured = (np.log(thetas[60]) - np.log(thetas[40])) / (t[60] - t[40])
    assert measured == pytest.approx(rate, rel=2e-3)


def test_rk4_matches_solve_ivp_with_a_force(x64):
    forces = [15.0, -15.0, 5.0, 5.0, -1.0] * 4  # held 0.05 s each: 1 s
    start = np.array([0.1, -0.2, 0.15, -0.3])
    states = trajectory(start, forces)
    reference = start.copy()
    for force, state in zip(forces, states, strict=True):
        solution = solve_ivp(
            lambda _, y, f=force: eq_7_1(y, f),
            (0.0, PARAMS.dt),
            reference,
            method="DOP853",
            rtol=1e-10,
            atol=1e-10,
        )
        reference = solution.y[:, -1]
        np.testing.assert_allclose(state, reference, rtol=0, atol=1e-6)
    assert abs(reference[2] - start[2]) > 0.01


def test_rk4_step_works_on_a_batch():
    states = jnp.array([[0.0, 0.0, 0.1, 0.0], [0.0, 0.1, -0.2, 0.3], [1.0, 0.0, 0.0, 0.0]])
    forces = jnp.array([0.0, 15.0, -15.0])
    batched = pendulum.rk4_step(states, forces, PARAMS)
    one_by_one = jnp.stack(
        [pendulum.rk4_step(s, f, PARAMS) for s, f in zip(states, forces, strict=True)]
    )
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-6, atol=1e-7)
    # A positive force accelerates the cart forward and the pole backward (from rest, upright).
    pushed = pendulum.derivatives(jnp.zeros(4), 15.0, PARAMS)
    assert pushed[1] > 0 and pushed[3] < 0


def test_gymnax_style_reset_and_step():
    params = PendulumParams = pendulum.PendulumParams(max_steps=3)
    observation, state = pendulum.reset(jax.random.key(0), params)
    assert observation.shape == (4,)
    assert abs(float(state.physics[2])) <= params.fall_angle
    assert abs(float(state.physics[3])) <= params.start_theta_dot
    done = False
    for _ in range(3):
        assert not done
        _, state, reward, done, info = pendulum.step(jax.random.key(1), state, 0.0, PendulumParams)
    assert bool(done) and int(state.time) == 3
    upright = pendulum.PendulumState(jnp.zeros(4), jnp.int32(0))
    _, _, reward, done, info = pendulum.step(jax.random.key(1), upright, 0.0, params)
    assert float(reward) == 1.0 and not bool(done) and not bool(info["fallen"])
    tipped = pendulum.PendulumState(jnp.array([0.0, 0.0, math.radians(11.99), 2.0]), jnp.int32(0))
    _, _, reward, done, info = pendulum.step(jax.random.key(1), tipped, 0.0, params)
    assert float(reward) == -1.0 and bool(done) and bool(info["fallen"])
    assert (
        float(pendulum.case1_reward(jnp.array([0.0, 0.0, math.radians(5.0), 0.0]), params)) == 0.0
    )


# ----------------------------------------------------------------------------- configuration


def test_defaults_are_the_dissertation_tables():
    config = pendulum.config_from({"name": "pendulum"})
    assert config.actions == ((-15.0, 15.0), (-5.0, 5.0), (-1.0, 1.0))  # Table XI
    assert config.bands == ((23.3, 20.0), (20.0, 8.6), (20.7, 2.9))  # Table XII
    assert config.max_steps == 1000  # 50 s of 0.05 s, Table VIII
    case1 = pendulum.config_from({"name": "pendulum-q"})
    assert case1.actions == ((-15.0, 15.0),) and case1.bands == ()
    problem = pendulum.build({"name": "pendulum-q"})
    assert len(problem.levels) == 1
    assert problem.levels[0].goal.contains(np.array([[1.99, 30.0]]))[0]
    assert not problem.levels[0].goal.contains(np.array([[2.01, 0.0]]))[0]
    # A stored configuration builds the same problem again.
    again = pendulum.build(pendulum.build({"name": "pendulum"}).config)
    assert again.describe() == pendulum.build({"name": "pendulum"}).describe()


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"dt": 0.0}, "problem.dt"),
        ({"dt": -0.05}, "problem.dt"),
        ({"substeps": 0}, "problem.substeps"),
        ({"quantization": [[1.0, 1.0], [0.2, 0.0], [0.04, 0.04]]}, "problem.quantization"),
        ({"quantization": [[1.0, -1.0], [0.2, 0.2], [0.04, 0.04]]}, "problem.quantization"),
        ({"actions": [[-15.0, 15.0], [], [-1.0, 1.0]]}, r"problem.actions\[1\]"),
        ({"actions": []}, "problem.actions"),
        ({"quantization": [[1.0, 1.0], [0.2, 0.2]]}, "problem.quantization"),
        ({"bands": [[23.3, 20.0], [20.0, 8.6]]}, "problem.bands"),
        ({"bands": [[23.3, 20.0], [20.0, 8.6], [20.7, 0.0]]}, r"problem.bands\[2\]"),
        ({"bands": [[23.3, 20.0], [20.0, 30.0], [20.7, 2.9]]}, r"problem.bands\[1\]"),
        ({"bands": [[23.3, 20.0], [60.0, 8.6], [20.7, 2.9]]}, r"problem.bands\[1\]"),
        ({"theta_dot_limit": 70.0}, r"problem.bands\[1\]"),
        ({"bands": []}, "problem.bands"),
        ({"goal_angle": 13.0}, "problem.goal_angle"),
        ({"episode_seconds": 50.01}, "problem.episode_seconds"),
        ({"fall_angle": 95.0}, "problem.fall_angle"),
        ({"spacing": [1.0, 1.0]}, "problem.spacing"),
        ({"dt": "fast"}, "problem.dt"),
    ],
)
def test_config_errors_name_the_field(changes, key):
    with pytest.raises(ConfigError, match=f"^{key}") as error:
        pendulum.build({"name": "pendulum", **changes})
    assert "\n" not in str(error.value)


def test_nesting_error_says_which_level():
    with pytest.raises(ConfigError) as error:
        pendulum.build({"name": "pendulum", "bands": [[23.3, 20.0], [20.0, 8.6], [5.0, 2.9]]})
    message = str(error.value)
    assert message.startswith("problem.bands[2]")
    assert "level 3" in message and "level 2" in message


def test_unknown_problem_name():
    with pytest.raises(ConfigError, match="^problem.name"):
        pendulum.build({"name": "pendulum-xyz"})


# ------------------------------------------------------------------------ the learning problem


def test_quantization_rounds_to_the_nearest_vertex():
    problem = pendulum.build({"name": "pendulum"})
    rng = np.random.default_rng(3)
    for j, grid in enumerate(problem.grids):
        lower, upper = np.asarray(grid.lower), np.asarray(grid.upper)
        span = upper - lower
        points = lower - 0.1 * span + rng.random((300, 2)) * 1.2 * span  # some beyond the grid
        # Brute force: on a product grid the Euclidean nearest vertex is the nearest vertex
        # value along each axis.
        nearest = [
            np.argmin(np.abs(points[:, [axis]] - grid.axis_values(axis)[None, :]), axis=1)
            for axis in range(2)
        ]
        expected = nearest[0] * grid.shape[1] + nearest[1]
        if j == 0:  # and on the small grid, over all vertices
            distance = np.sum((points[:, None, :] - grid.vertices()[None, :, :]) ** 2, axis=-1)
            np.testing.assert_array_equal(np.argmin(distance, axis=1), expected)
        np.testing.assert_array_equal(problem.nearest_vertex(j, points), expected)
        np.testing.assert_array_equal(
            np.asarray(problem.nearest_vertex(j, jnp.asarray(points, jnp.float32))), expected
        )
    # Level grids have the origin as a vertex, and the quantizations of Table XI.
    for grid, h in zip(problem.grids, (1.0, 0.2, 0.04), strict=True):
        assert grid.spacing == (h, h)
        assert np.min(np.abs(grid.vertices()).sum(axis=1)) < 1e-9


@pytest.mark.parametrize("level", [0, 1, 2])
def test_bands_of_table_xii(level):
    problem = pendulum.build({"name": "pendulum"})
    slope, width = pendulum.PendulumConfig().bands[level]
    theta = np.linspace(-2.0, 2.0, 41)
    goal = problem.levels[level].goal
    for sign in (-1.0, 1.0):
        inside = np.stack([theta, -slope * theta + sign * (width - 1e-6)], axis=-1)
        outside = np.stack([theta, -slope * theta + sign * (width + 1e-6)], axis=-1)
        assert goal.contains(inside).all()
        assert not goal.contains(outside).any()


def test_outer_regions_are_the_previous_bands():
    problem = pendulum.build({"name": "pendulum"})
    config = pendulum.PendulumConfig()
    points = np.random.default_rng(0).uniform([-12.5, -60.0], [12.5, 60.0], (5000, 2))
    in_band = [config.band(j).contains(points) for j in range(3)]
    falls = np.abs(points[:, 0]) > 12.0
    np.testing.assert_array_equal(problem.levels[0].outer.contains(points), ~falls)
    np.testing.assert_array_equal(problem.levels[1].outer.contains(points), ~falls & in_band[0])
    np.testing.assert_array_equal(
        problem.levels[2].outer.contains(points), ~falls & in_band[0] & in_band[1]
    )


def test_level_selection_by_region():
    problem = pendulum.build({"name": "pendulum"})
    cases = [
        ((5.0, 0.0), 0),  # outside band 1
        ((0.0, 25.0), 0),  # outside band 1 (too fast)
        ((0.6, 0.0), 1),  # band 1 (|23.3 * 0.6| = 14 <= 20), not band 2 (12 > 8.6)
        ((0.0, 15.0), 1),
        ((0.3, 0.0), 2),  # band 2 (6 <= 8.6), not band 3 (6.2 > 2.9)
        ((0.0, 5.0), 2),
        ((0.1, 0.0), 2),  # inside band 3: the last level
        ((0.0, 0.0), 2),
        ((0.0, -2.0), 2),
    ]
    points = np.array([p for p, _ in cases])
    expected = np.array([level for _, level in cases])
    np.testing.assert_array_equal(quantized.controller_level(problem, points), expected)
    np.testing.assert_array_equal(
        np.asarray(quantized.controller_level(problem, jnp.asarray(points))), expected
    )


def test_starts_lie_in_the_outer_region_at_low_speed():
    problem = pendulum.build({"name": "pendulum"})
    u = np.random.default_rng(1).random((20000, 2))
    for j, start in enumerate(problem.starts):
        points = np.asarray(start.sample(jnp.asarray(u)), np.float64)
        assert problem.levels[j].outer.contains(points).mean() > 0.999  # float32 edges
        assert np.all(np.abs(points[:, 1]) <= 10.0 + 1e-4)
        if j == 0:  # level 1: uniform over the box |theta| <= 12, |theta_d| <= 10
            assert np.abs(points[:, 0]).max() > 11.9
            assert np.mean(points[:, 0] > 0) == pytest.approx(0.5, abs=0.02)


def test_simulation_from_table_ix_and_figures(tmp_path):
    problem = pendulum.build({"name": "pendulum"})
    # A hand-made controller: the greedy action is -F (action 0) where theta_dot + 2 theta < 0
    # and +F elsewhere, on every level.
    tables = []
    for grid in problem.grids:
        vertices = grid.vertices()
        push = (vertices[:, 1] + 2.0 * vertices[:, 0]) > 0
        q = np.stack([~push, push], axis=1).astype(np.float32)
        tables.append(np.stack([q, np.zeros_like(q)]))  # run 1: all zero, always -F
    trajectory = quantized.simulate(problem, tables, pendulum.table_ix_state(), 10.0)
    assert trajectory.series["theta"].shape == (2, 201)
    assert trajectory.series["theta"][0, 0] == pytest.approx(0.5)  # degrees
    assert not trajectory.fell[0]
    assert np.abs(trajectory.series["theta"][0, 100:]).max() < 0.5
    assert trajectory.fell[1] and 0 < trajectory.fall_time[1] < 10
    assert np.isnan(trajectory.action[1, -1]) and trajectory.level[1, -1] == 0
    assert set(np.unique(trajectory.level[0])) <= {1, 2, 3}
    metrics = pendulum.evaluation_metrics(trajectory)
    assert metrics["max_abs_theta_deg_after_5s"][1] == math.inf
    assert metrics["max_abs_theta_deg_after_5s"][0] < 0.5
    written = plots_dynamic.trajectory_figures(
        tmp_path, trajectory, bands=pendulum.PendulumConfig().bands
    )
    assert all(path.stat().st_size > 1000 for path in written)
