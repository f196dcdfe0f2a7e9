"""Tests of the gymnax-compatible environments (envs/environment.py, envs/env_*.py): for each
environment the gymnax conformance (jit of reset and step, vmap over keys and over parameters,
a ``lax.scan`` rollout with auto-reset, the spaces), rewards against an independent computation,
and the live and table physics against each other."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs import ENVIRONMENTS, Box, Discrete, Environment, make


def tree_stack(trees):
    """A batch (leading axis) of pytrees of the same structure."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def conformance(env: Environment, params, batched_params, steps: int = 64, batch: int = 8):
    """Gymnax conformance of ``env``; returns the scan rollout's arrays (host NumPy).

    ``batched_params``: a params pytree with a leading axis of 2 (two different settings).
    """
    assert isinstance(env.name, str) and env.name in ENVIRONMENTS
    space = env.action_space(params)
    assert isinstance(space, Discrete) and space.n == env.num_actions
    obs_space = env.observation_space(params)
    assert isinstance(obs_space, Box)
    axes = jax.tree_util.tree_map(lambda _: 0, batched_params)

    @jax.jit
    def everything(key):
        """Every call of the conformance in one compiled program."""
        k = jax.random.split(key, 8)
        obs, state = env.reset(k[0], params)
        obs_default, _ = env.reset(k[0])
        action = space.sample(k[1])
        stepped = env.step(k[2], state, action, params)
        keys = jax.random.split(k[3], batch)
        obs_b, state_b = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        actions = jax.vmap(space.sample)(jax.random.split(k[4], batch))
        step_b = jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, state_b, actions, params)
        keys2 = jax.random.split(k[5], 2)
        _, state_p = jax.vmap(env.reset, in_axes=(0, axes))(keys2, batched_params)
        step_p = jax.vmap(env.step, in_axes=(0, 0, 0, axes))(
            keys2, state_p, jnp.zeros(2, jnp.int32), batched_params)

        def body(s, kk):
            ka, ks = jax.random.split(kk)
            a = space.sample(ka)
            o, s2, r, d, _ = env.step(ks, s, a, params)
            return s2, (s, a, o, s2, r, d)

        _, trace = jax.lax.scan(body, state, jax.random.split(k[6], steps))
        return obs, obs_default, action, stepped, obs_b, step_b, step_p, trace

    obs, obs_default, action, stepped, obs_b, step_b, step_p, trace = everything(
        jax.random.key(0))
    assert obs.shape == obs_space.shape and bool(obs_space.contains(obs))
    np.testing.assert_array_equal(np.asarray(obs_default), np.asarray(obs))
    assert bool(space.contains(action))
    obs1, state1, reward, done, info = stepped
    assert obs1.shape == obs_space.shape and bool(obs_space.contains(obs1))
    assert reward.shape == () and done.shape == () and done.dtype == jnp.bool_
    assert isinstance(info, dict)
    assert obs_b.shape == (batch,) + obs_space.shape and step_b[2].shape == (batch,)
    assert step_b[0].shape == (batch,) + obs_space.shape
    assert step_p[2].shape == (2,)
    trace = jax.tree_util.tree_map(np.asarray, trace)
    before, actions, obs_t, after, rewards, dones = trace
    assert bool(jnp.all(jax.vmap(obs_space.contains)(obs_t)))
    assert np.all(np.isfinite(rewards))
    return dict(before=before, actions=actions, obs=obs_t, after=after, rewards=rewards,
                dones=dones)


def test_registry_and_spaces():
    assert {"pendulum"} <= set(ENVIRONMENTS)
    with pytest.raises(ValueError, match="expected one of"):
        make("no-such-env")
    box = Box(0.0, 1.0, (3,))
    x = box.sample(jax.random.key(0))
    assert x.shape == (3,) and bool(box.contains(x)) and not bool(box.contains(x + 2.0))
    d = Discrete(4)
    assert bool(d.contains(3)) and not bool(d.contains(4)) and not bool(d.contains(-1))


# ------------------------------------------------------------------------------------ pendulum


def table_vii(theta):
    """Table VII's reward from the angle (rad), in plain NumPy."""
    angle = np.abs(np.degrees(theta))
    return np.where(angle > 12.0, -1.0, np.where(angle <= 2.0, 1.0, 0.0))


def test_pendulum_conformance():
    env, params = make("pendulum", max_steps=40)
    assert env.num_actions == 2
    np.testing.assert_allclose(np.asarray(params.forces), [-15.0, 15.0])
    heavy = dataclasses.replace(params, physics=dataclasses.replace(params.physics,
                                                                    cart_mass=jnp.float32(8.0)))
    trace = conformance(env, params, tree_stack([params, heavy]), steps=200)
    before, after, dones = trace["before"], trace["after"], trace["dones"]
    assert dones.any()
    # done steps reset: time back to 0, the cart at rest, theta and theta_d in the start box
    t_after = after.time
    assert np.all(t_after[dones] == 0) and np.all(t_after[~dones] == before.time[~dones] + 1)
    start = after.physics[dones]
    assert np.all(start[:, :2] == 0.0)
    assert np.all(np.abs(start[:, 2]) <= math.radians(12.0) + 1e-6)
    assert np.all(np.abs(start[:, 3]) <= math.radians(10.0) + 1e-6)
    # episodes end at a fall or after max_steps
    assert np.all(before.time <= 39)

    # the reward is Table VII's of the stepped angle (step_env: before the reset)
    step_env = jax.jit(jax.vmap(env.step_env, in_axes=(None, 0, 0, None)))
    states = jax.tree_util.tree_map(jnp.asarray, before)
    obs_st, _, reward, done, info = step_env(jax.random.key(0), states,
                                             jnp.asarray(trace["actions"]), params)
    np.testing.assert_array_equal(np.asarray(reward), table_vii(np.asarray(obs_st)[:, 2]))
    np.testing.assert_array_equal(np.asarray(done), dones)
    np.testing.assert_array_equal(trace["rewards"], np.asarray(reward))


def test_pendulum_params_batch_changes_the_dynamics():
    env, params = make("pendulum")
    heavy = dataclasses.replace(params, physics=dataclasses.replace(params.physics,
                                                                    cart_mass=jnp.float32(8.0)))
    batch = tree_stack([params, heavy])
    _, state = env.reset(jax.random.key(0), params)
    states = tree_stack([state, state])
    axes = jax.tree_util.tree_map(lambda _: 0, batch)
    obs, *_ = jax.vmap(env.step_env, in_axes=(None, 0, None, axes))(
        jax.random.key(1), states, 1, batch)
    # a heavier cart accelerates less under the same force
    assert float(obs[1, 1]) < float(obs[0, 1])
    one, *_ = env.step_env(jax.random.key(1), state, 1, heavy)
    np.testing.assert_allclose(np.asarray(obs[1]), np.asarray(one), rtol=1e-6)
    env2, params2 = make("pendulum", level=3)
    np.testing.assert_allclose(np.asarray(params2.forces), [-1.0, 1.0])
    with pytest.raises(ValueError, match="unknown settings"):
        make("pendulum", mass=3.0)


# ------------------------------------------------------------------------------------ thermal


def host_grid_rewards(env, params, trace, features, goal):
    """The learner's reward of each step of a rollout, recomputed on the host in NumPy from the
    problem's own features (``features``: ``metric`` and ``sink`` per vertex, ``goal`` the
    level's pseudo-goals): Eq. 10.3, or Eq. 10.2 in the sink with the goals found so far, the
    boundary reward for a refused move; gradient or sparse for the other problems."""
    shape = np.asarray(params.shape)
    strides = np.cumprod((1,) + tuple(shape[:0:-1]))[::-1]
    lower, spacing = np.asarray(params.lower, np.float64), np.asarray(params.spacing, np.float64)
    g = float(params.goal_values[0])
    kind = env.spec.reward
    found: list[np.ndarray] = []
    out = []
    for cell, action in zip(trace["before"].cell, trace["actions"], strict=True):
        axis, direction = divmod(int(action), 2)
        moved = cell.copy()
        moved[axis] += 2 * direction - 1
        hit = not (0 <= moved[axis] < shape[axis])
        there = cell if hit else moved
        i, j = int(cell @ strides), int(there @ strides)
        if hit:
            out.append(float(params.boundary_reward))
            continue
        reached = bool(goal[j])
        if kind == "sparse":
            out.append(float(params.goal_reward) if reached else 0.0)
            continue
        gradient = abs(g - features["metric"][i]) - abs(g - features["metric"][j])
        if kind == "thermal" and features["sink"][i] and features["sink"][j]:
            p, q = lower + cell * spacing, lower + there * spacing
            if found:
                d = lambda x: min(np.linalg.norm(x - f) for f in found)  # noqa: E731
                out.append(float(params.sink_scale) * (d(p) - d(q)))
            else:
                out.append(0.0)
        else:
            out.append(gradient)
        if kind == "thermal" and reached:
            q = lower + there * spacing
            if not any(np.array_equal(q, f) for f in found):
                found.append(q)
    return np.asarray(out)


def check_grid_resets(env, params, trace, goal):
    """Done steps reset: time 0, a non-goal vertex of the grid; other steps count on."""
    before, after, dones = trace["before"], trace["after"], trace["dones"]
    assert dones.any()
    assert np.all(after.time[dones] == 0)
    assert np.all(after.time[~dones] == before.time[~dones] + 1)
    shape = np.asarray(params.shape)
    assert np.all((after.cell >= 0) & (after.cell < shape))
    strides = np.cumprod((1,) + tuple(shape[:0:-1]))[::-1]
    assert not goal[after.cell[dones] @ strides].any()  # starts are non-goal vertices
    np.testing.assert_allclose(trace["obs"], after.cell / (shape - 1), rtol=1e-6)


def thermal_host(env, params):
    """The problem's own features and goals at the level's vertices (ThermalProblem, host)."""
    problem = env.problem
    vertices = env.grid.vertices()
    features = problem.features(vertices)
    goal = problem.goal_mask(features, float(params.goal_ranges[0]))
    return features, goal


@pytest.mark.parametrize("physics", [
    "table", pytest.param("live", marks=pytest.mark.slow)])  # live: about 20 s (2 busy cores)
def test_thermal_2d_conformance(physics):
    env, params = make("thermal-2d", physics=physics, level=1, max_steps=40)
    assert env.num_actions == 4 and params.shape == (21, 21)
    strong = dataclasses.replace(params, physics=dataclasses.replace(
        params.physics, field=dataclasses.replace(params.physics.field,
                                                  w_star=jnp.float32(3.5))))
    batch = tree_stack([params, strong])
    if physics == "table":
        batch = jax.vmap(env.tabulate)(batch)
        # the stronger field's table has larger updrafts
        assert float(batch.table.metric[1].max()) > float(batch.table.metric[0].max())
    trace = conformance(env, params, batch, steps=400)
    features, goal = thermal_host(env, params)
    check_grid_resets(env, params, trace, goal)
    expected = host_grid_rewards(env, params, trace, features, goal)
    np.testing.assert_allclose(trace["rewards"], expected, atol=2e-5)
    assert (trace["rewards"] != 0).any()
    if physics == "table":
        np.testing.assert_allclose(np.asarray(params.table.metric), features["metric"],
                                   atol=1e-5)
        np.testing.assert_array_equal(np.asarray(params.table.goal), goal)
        np.testing.assert_array_equal(np.asarray(params.table.sink), features["sink"])


@pytest.mark.slow  # about 10 s on 2 cores
def test_thermal_live_and_table_agree_and_3d():
    live, p_live = make("thermal-2d", physics="live", level=1)
    table, p_table = make("thermal-2d", physics="table", level=1)
    _, state = table.reset(jax.random.key(0), p_table)
    keys = jax.random.split(jax.random.key(1), 64)
    states = jax.vmap(table.reset, in_axes=(0, None))(keys, p_table)[1]
    actions = jnp.arange(64, dtype=jnp.int32) % 4
    a = jax.jit(jax.vmap(live.step_env, in_axes=(None, 0, 0, None)))(
        keys[0], states, actions, p_live)
    b = jax.jit(jax.vmap(table.step_env, in_axes=(None, 0, 0, None)))(
        keys[0], states, actions, p_table)
    np.testing.assert_array_equal(np.asarray(a[2]), np.asarray(b[2]))  # rewards
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    env3, p3 = make("thermal-3d", physics="table", level=1)
    assert env3.num_actions == 6 and p3.shape == (11, 11, 10)
    obs, s3 = jax.jit(env3.reset)(jax.random.key(2), p3)
    assert obs.shape == (3,) and bool(env3.observation_space(p3).contains(obs))
    obs, *_ = jax.jit(env3.step)(jax.random.key(3), s3, 5, p3)
    assert bool(env3.observation_space(p3).contains(obs))


# ------------------------------------------------------------------------- airfoil and wing


def table_host(env, params):
    """The problem's own table and goals at the level's vertices (TableProblem, host)."""
    problem = env.problem
    features = problem.features(env.grid.vertices())
    scale = float(params.goal_ranges[0]) / problem.goal.range
    goal = problem.goal_mask(features, problem.goal.range * scale)
    return features, goal


def live_table_agree(live, p_live, table, p_table, n=16, atol=1e-5):
    """Live and table step_env on the same states: near-equal coefficients and rewards, the
    same goals and observations."""
    keys = jax.random.split(jax.random.key(1), n)
    states = jax.vmap(table.reset, in_axes=(0, None))(keys, p_table)[1]
    actions = jnp.arange(n, dtype=jnp.int32) % table.num_actions
    a = jax.jit(jax.vmap(live.step_env, in_axes=(None, 0, 0, None)))(
        keys[0], states, actions, p_live)
    b = jax.jit(jax.vmap(table.step_env, in_axes=(None, 0, 0, None)))(
        keys[0], states, actions, p_table)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    np.testing.assert_array_equal(np.asarray(a[4]["goal"]), np.asarray(b[4]["goal"]))
    metric = np.asarray(b[4]["metric"])
    np.testing.assert_allclose(np.asarray(a[4]["metric"]), metric,
                               atol=atol * max(1.0, np.abs(metric).max()))
    np.testing.assert_allclose(np.asarray(a[2]), np.asarray(b[2]),
                               atol=2 * atol * max(1.0, np.abs(metric).max()))


@pytest.mark.slow  # about 12 s on 2 cores
def test_airfoil_table_conformance_and_live_agreement():
    env, params = make("airfoil", level=1, max_steps=30, cache=False)
    assert env.num_actions == 4 and params.shape == (17, 11)
    other = dataclasses.replace(params, physics=dataclasses.replace(
        params.physics, alpha=jnp.float32(2.0)))
    trace = conformance(env, params, tree_stack([params, other]), steps=300)
    features, goal = table_host(env, params)
    np.testing.assert_allclose(np.asarray(params.table.metric), features["cl"], atol=1e-5)
    np.testing.assert_array_equal(np.asarray(params.table.goal), goal)
    check_grid_resets(env, params, trace, goal)
    expected = host_grid_rewards(env, params, trace, features, goal)
    np.testing.assert_allclose(trace["rewards"], expected, atol=1e-5)
    live, p_live = make("airfoil", physics="live", level=1, cache=False)
    live_table_agree(live, p_live, env, params)


@pytest.mark.slow  # about 35 s (2 busy cores): the live rollout and reset compile the panel method
def test_airfoil_live_conformance_sparse():
    env, params = make("airfoil", physics="live", level=1, max_steps=20, reward="sparse",
                       cache=False)
    other = dataclasses.replace(params, physics=dataclasses.replace(
        params.physics, alpha=jnp.float32(2.0)))
    trace = conformance(env, params, tree_stack([params, other]), steps=60, batch=4)
    features, goal = table_host(env, params)
    check_grid_resets(env, params, trace, goal)
    np.testing.assert_allclose(trace["rewards"],
                               host_grid_rewards(env, params, trace, features, goal), atol=1e-6)


WING_SMALL = dict(lower=[8.0, 2.0, 0.5, 0.0], upper=[10.0, 2.5, 1.0, 5.0], n_chord=6, n_span=4,
                  cache=False)


@pytest.mark.slow  # about 70 s (2 busy cores): the 3-D panel method compiles for table, step, reset
def test_wing_conformance_and_live_agreement():
    env, params = make("wing", max_steps=12, **WING_SMALL)
    assert env.num_actions == 8 and params.shape == (3, 2, 2, 2)
    other = dataclasses.replace(params, physics=dataclasses.replace(
        params.physics, alpha=jnp.float32(4.0)))
    trace = conformance(env, params, tree_stack([params, other]), steps=100)
    features, goal = table_host(env, params)
    check_grid_resets(env, params, trace, goal)
    np.testing.assert_allclose(trace["rewards"],
                               host_grid_rewards(env, params, trace, features, goal),
                               rtol=1e-5, atol=1e-4)
    live, p_live = make("wing", physics="live", **WING_SMALL)
    live_table_agree(live, p_live, env, params, n=8)


# ------------------------------------------------------------------------ the example script


@pytest.mark.slow  # about 25 s (2 busy cores): compiling the vmap over nine updraft settings
def test_updraft_vmap_script(capsys):
    import importlib.util  # the script is not a module of the package
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "updraft_vmap.py"
    spec = importlib.util.spec_from_file_location("updraft_vmap", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows = module.main(["--steps", "40", "--walkers", "4"])
    assert len(rows) == 9 and "peak w (m/s)" in capsys.readouterr().out
    peaks = {(r["w_star"], r["zi"]): r["peak"] for r in rows}
    # Allen's peak scales with w* (the same zi)
    assert peaks[(3.5, 1401.0)] > peaks[(2.56, 1401.0)] > peaks[(1.5, 1401.0)] > 0
    np.testing.assert_allclose(peaks[(3.5, 1401.0)] / peaks[(1.5, 1401.0)], 3.5 / 1.5,
                               rtol=1e-5)


@pytest.mark.parametrize("name, overrides", [
    ("thermal-2d", {"level": 9}), ("thermal-3d", {"level": 0}), ("airfoil", {"level": 1.5}),
    ("wing", {"level": 4}), ("pendulum", {"level": 7}), ("airfoil", {"physics": "both"}),
    ("nope", {}),
])
def test_make_refuses_bad_settings_in_one_line(name, overrides):
    with pytest.raises(ValueError) as caught:
        make(name, **overrides)
    message = str(caught.value)
    assert "\n" not in message
    assert message.split(":")[0] in ("level", "physics", "environment")


def test_a_grid_beyond_int32_indices_is_refused_before_it_is_built():
    # the finest 2 m level of a 200 km square: 100,001^2 vertices > 2**31 - 1 (its flat index
    # would wrap around silently)
    with pytest.raises(ValueError, match=r"thermal-2d: the grid \(100001, 100001\) has "
                                         r"10,000,200,001 vertices, more than its int32"):
        make("thermal-2d", x=[0.0, 2e5], y=[0.0, 2e5])


@pytest.mark.slow  # about 20 s on 2 cores: two live rollouts compile the panel method
def test_compacted_resets_give_the_rollout_of_resetting_every_lane():
    # the live airfoil resets only the lanes that are done (envs.env_grid.compacted); with
    # staggered episode clocks both its paths run (few lanes done: gathered; more than an
    # eighth: every lane), and the rollout must equal gymnax's reset of every lane, bitwise
    env, params = make("airfoil", physics="live", level=1, max_steps=7, cache=False,
                       n_panels=40)
    plain = copy.copy(env)
    plain.resets = functools.partial(Environment.resets, plain)
    batch, steps = 16, 24
    keys = jax.random.split(jax.random.key(5), batch)
    _, start = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    start = start._replace(time=jnp.arange(batch, dtype=jnp.int32) % 7)
    actions = jax.random.randint(jax.random.key(6), (steps, batch), 0, env.num_actions)
    step_keys = jax.random.split(jax.random.key(7), steps * batch).reshape(steps, batch)

    def rollout(e):
        def body(state, xs):
            k, a = xs
            obs, state, reward, done, _ = jax.vmap(e.step, in_axes=(0, 0, 0, None))(
                k, state, a, params)
            return state, (obs, reward, done, state.cell, state.metric)
        return jax.jit(lambda s: jax.lax.scan(body, s, (step_keys, actions)))(start)

    (_, got), (_, want) = rollout(env), rollout(plain)
    counts = np.asarray(want[2]).sum(axis=1)  # lanes done per step; capacity ceil(16 / 8)
    assert np.any((counts >= 1) & (counts <= 2)) and counts.max() > 2  # both paths taken
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
