"""Tests of mgap_jax/core/qlearning.py against a plain sequential reference written here.

The reference below is a direct transcription of the algorithm (SPEC 1, Lampton 2009 Eq. 2.16)
as Python loops over steps with NumPy float32 scalars: it does not call the module's internals
(only its public containers are built to feed the compiled code). Both consume the same random
numbers, so visits, positions and counters must agree exactly and action values to float32
round-off.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.core import qlearning as ql
from mgap_jax.core.grids import Grid
from mgap_jax.core.learning import Hyper

F = np.float32
RTOL, ATOL = 1e-5, 1e-6


# --------------------------------------------------------------------------- problem setup


@dataclasses.dataclass(frozen=True)
class Region:
    """A region as plain NumPy arrays (the reference reads these)."""

    shape: tuple[int, ...]
    metric: np.ndarray  # (V,) float32
    goal: np.ndarray  # (V,) bool
    sink: np.ndarray  # (V,) bool
    coords: np.ndarray  # (V, N) float32

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def n_actions(self) -> int:
        return 2 * len(self.shape)

    @property
    def starts(self) -> np.ndarray:
        return np.flatnonzero(~self.goal)


def ramp_region(upper, goal_at, sink_below) -> Region:
    """Unit-spaced grid over ``[0, upper]``, metric ``sum_i x_i / upper_i``."""
    grid = Grid.make([0.0] * len(upper), upper, [1.0] * len(upper))
    xyz = grid.vertices()
    metric = (xyz / np.asarray(upper, dtype=np.float64)).sum(axis=1)
    return Region(
        shape=grid.shape,
        metric=metric.astype(F),
        goal=metric >= goal_at,
        sink=metric <= sink_below,
        coords=xyz.astype(F),
    )


# 7 x 5 grid: three goal vertices in the (+x, +y) corner, the lower-left half is the "sink".
PLANE = ramp_region([6.0, 4.0], goal_at=1.7, sink_below=1.0)
# A 1-D chain of 10 vertices with the goal at the far end.
CHAIN = ramp_region([9.0], goal_at=1.0, sink_below=0.5)
# 4 x 3 x 3 grid with two goal vertices.
CUBE = ramp_region([3.0, 2.0, 2.0], goal_at=2.6, sink_below=1.5)
# 6 x 4 grid (for padding next to PLANE).
SMALL = ramp_region([5.0, 3.0], goal_at=1.6, sink_below=0.9)


def c_strides(shape) -> np.ndarray:
    return np.array([int(np.prod(shape[i + 1 :])) for i in range(len(shape))], np.int32)


def tables_of(region: Region, pad_to: int | None = None) -> ql.RegionTables:
    """The module's tables for ``region``, padded with inert vertices to ``pad_to``."""
    v = region.size
    pad = (pad_to or v) - v
    starts = region.starts
    return ql.RegionTables(
        metric=jnp.asarray(np.pad(region.metric, (0, pad))),
        goal=jnp.asarray(np.pad(region.goal, (0, pad))),
        sink=jnp.asarray(np.pad(region.sink, (0, pad))),
        coords=jnp.asarray(np.pad(region.coords, ((0, pad), (0, 0)))),
        starts=jnp.asarray(np.pad(starts, (0, v + pad - starts.size)).astype(np.int32)),
        n_starts=jnp.int32(starts.size),
        shape=jnp.asarray(np.array(region.shape, np.int32)),
        strides=jnp.asarray(c_strides(region.shape)),
    )


DEFAULT_PARAMS = dict(
    alpha=0.1,  # larger than the dissertation's 0.01 so that values move in a few steps
    goal_value=1.2,
    boundary_reward=-0.5,
    goal_reward=1.0,
    sink_scale=0.25,
    epsilon_start=1.0,
    epsilon_end=1.0,
    gamma_start=0.7,
    gamma_end=0.7,
    max_steps=None,  # 4 * sum(shape)
)


def param_values(region: Region, **overrides) -> dict:
    values = {**DEFAULT_PARAMS, **overrides}
    if values["max_steps"] is None:
        values["max_steps"] = 4 * sum(region.shape)
    return values


def params_of(values: dict) -> ql.GridParams:
    """``GridParams`` from flat values: the rates go into its ``Hyper``."""
    hyper = Hyper(**{name: jnp.float32(values[name]) for name in Hyper._fields})
    rest = {name: jnp.int32(value) if name == "max_steps" else jnp.float32(value)
            for name, value in values.items() if name not in Hyper._fields}
    return ql.GridParams(hyper=hyper, **rest)


def as_numpy(state: ql.GridState) -> dict:
    return {name: np.array(value) for name, value in state._asdict().items()}


def fresh_state(region: Region, v: int | None = None, q=None) -> ql.GridState:
    state = ql.init_state(v or region.size, region.n_actions)
    if q is not None:
        state = state._replace(q=jnp.asarray(q, jnp.float32))
    return state


# --------------------------------------------------------------------------- the reference


def linear_schedule(start, end, episodes, count):
    """optax.linear_schedule written out in float32; ``episodes <= 0``: constant ``end``."""
    if episodes <= 0:
        return F(end)
    count = min(max(count, 0), episodes)
    frac = F(1) - F(count) / F(episodes)
    return (F(start) - F(end)) * frac + F(end)


def reference(spec: ql.GridSpec, region: Region, p: dict, state: dict, uniforms,
              start_uniforms, target):
    """Sequential Q-learning on ``region``; returns the final state and a log of the steps."""
    q = state["q"].astype(F).copy()
    visits = state["visits"].astype(np.int64).copy()
    distance = state["goal_distance"].astype(F).copy()
    position, step = int(state["position"]), int(state["step"])
    episodes, steps = int(state["episodes"]), int(state["steps"])
    found = set(np.flatnonzero(distance == 0).tolist())
    starts = region.starts
    shape, n_actions = region.shape, region.n_actions
    alpha, g = F(p["alpha"]), F(p["goal_value"])
    first_episode = episodes
    log = []
    for u in np.asarray(uniforms, F):
        if episodes >= target:
            break  # steps after the target change nothing
        began = position < 0
        if began:
            k = min(episodes - first_episode, len(start_uniforms) - 1)
            pick = min(int(F(start_uniforms[k]) * F(starts.size)), starts.size - 1)
            position = int(starts[pick])
        epsilon = linear_schedule(p["epsilon_start"], p["epsilon_end"], spec.epsilon_episodes,
                                  episodes)
        gamma = linear_schedule(p["gamma_start"], p["gamma_end"], spec.gamma_episodes, episodes)
        here = position
        explore = bool(u < epsilon)
        if explore:
            action = min(int((u / epsilon) * F(n_actions)), n_actions - 1)
        else:
            action = int(np.argmax(q[here]))  # first maximum
        cell = list(np.unravel_index(here, shape))
        axis, direction = divmod(action, 2)
        cell[axis] += 1 if direction else -1
        hit = not 0 <= cell[axis] < shape[axis]
        there = here if hit else int(np.ravel_multi_index(cell, shape))
        done = bool(region.goal[there]) and not hit

        in_sink = bool(region.sink[here] and region.sink[there])
        if hit:
            r = F(p["boundary_reward"])
        elif spec.reward == "sparse":
            r = F(p["goal_reward"]) if done else F(0)
        elif spec.reward == "thermal" and in_sink:
            r = (F(p["sink_scale"]) * (distance[here] - distance[there])
                 if np.isfinite(distance[here]) else F(0))
        else:
            r = abs(g - region.metric[here]) - abs(g - region.metric[there])
        r = F(r)
        value = r if done else r + gamma * q[there].max()
        q[here, action] = q[here, action] + alpha * (value - q[here, action])
        visits[here] += 1
        if spec.reward == "thermal" and done and there not in found:
            found.add(there)
            offset = region.coords - region.coords[there]
            distance = np.minimum(distance, np.sqrt((offset * offset).sum(axis=1)).astype(F))

        steps += 1
        step += 1
        ended = done or step >= p["max_steps"]
        log.append(dict(here=here, action=action, explore=explore, hit=hit, done=done,
                        ended=ended, began=began, in_sink=in_sink, reward=float(r),
                        known_distance=bool(np.isfinite(distance[here]))))
        if ended:
            episodes += 1
            position, step = -1, 0
        else:
            position = there
    out = dict(q=q, visits=visits, goal_distance=distance, position=position, step=step,
               episodes=episodes, steps=steps)
    return out, log


def assert_same_state(actual: dict, expected: dict, rows=slice(None)):
    for name in ("position", "step", "episodes", "steps"):
        assert int(actual[name]) == int(expected[name]), name
    np.testing.assert_array_equal(actual["visits"][rows], expected["visits"][rows])
    np.testing.assert_allclose(actual["q"][rows], expected["q"][rows], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(actual["goal_distance"][rows], expected["goal_distance"][rows],
                               rtol=RTOL, atol=ATOL)


run_steps = jax.jit(ql.run_steps, static_argnums=0)
learn_item = jax.jit(ql.learn_item, static_argnums=0)


def random_numbers(seed, steps, episodes):
    rng = np.random.default_rng(seed)
    # 24-bit uniforms, as chunk_uniforms draws them
    uniforms = (rng.integers(0, 2**24, steps) * 2.0**-24).astype(F)
    return uniforms, rng.random(episodes, dtype=F)


# --------------------------------------------------------------------------- run_steps


CASES = {
    # name: (region, spec, parameter overrides, target, random initial Q)
    "plane-sparse-random": (PLANE, ql.GridSpec(reward="sparse"), {}, 10_000, False),
    "plane-gradient-eps0.3": (
        PLANE, ql.GridSpec(reward="gradient"), dict(epsilon_end=0.3), 10_000, True),
    "plane-thermal-anneal": (
        PLANE, ql.GridSpec(reward="thermal", epsilon_episodes=30, gamma_episodes=20),
        dict(epsilon_end=0.1, gamma_start=0.0), 10_000, False),
    "chain-gradient-anneal": (
        CHAIN, ql.GridSpec(reward="gradient", epsilon_episodes=25),
        dict(epsilon_start=0.9, epsilon_end=0.0), 40, False),
    "chain-thermal-eps0.3": (
        CHAIN, ql.GridSpec(reward="thermal"), dict(epsilon_end=0.3), 10_000, True),
    "cube-sparse-eps0.3": (
        CUBE, ql.GridSpec(reward="sparse"), dict(epsilon_end=0.3), 10_000, True),
    "cube-gradient-anneal": (
        CUBE, ql.GridSpec(reward="gradient", epsilon_episodes=20, gamma_episodes=10),
        dict(epsilon_end=0.1, gamma_start=0.2, gamma_end=0.9), 10_000, False),
    "cube-thermal-random": (CUBE, ql.GridSpec(reward="thermal"), {}, 10_000, False),
}
STEPS, START_UNIFORMS = 2500, 400


@pytest.mark.parametrize("name", list(CASES))
def test_run_steps_matches_reference(name):
    region, spec, overrides, target, random_q = CASES[name]
    p = param_values(region, **overrides)
    seed = list(CASES).index(name)
    uniforms, start_uniforms = random_numbers(seed, STEPS, START_UNIFORMS)
    q0 = None
    if random_q:
        q0 = np.random.default_rng(100 + seed).normal(0, 0.1, (region.size, region.n_actions))
        q0 = q0.astype(F)
    state = fresh_state(region, q=q0)

    out = as_numpy(run_steps(spec, tables_of(region), params_of(p), state,
                             jnp.asarray(uniforms), jnp.asarray(start_uniforms),
                             jnp.int32(target)))
    expected, log = reference(spec, region, p, as_numpy(state), uniforms, start_uniforms,
                              target)
    assert_same_state(out, expected)

    # The case exercises what it claims to: walls, goals, step limits, both kinds of action.
    assert any(s["hit"] for s in log)
    assert any(s["done"] for s in log)
    assert any(s["ended"] and not s["done"] for s in log) or region is CHAIN
    explored = sum(s["explore"] for s in log)
    if p["epsilon_end"] < 1 or spec.epsilon_episodes:
        assert 0 < explored < len(log)
    else:
        assert explored == len(log)
    if target < 10_000:
        assert out["episodes"] == target and len(log) < STEPS
    else:
        assert len(log) == STEPS
    if spec.reward == "thermal":
        assert any(s["in_sink"] and s["known_distance"] and not s["hit"] and s["reward"] != 0
                   for s in log)
    # Nothing is learned at a goal vertex (the episode ends there).
    goal = region.goal
    assert not out["visits"][goal].any()
    np.testing.assert_array_equal(out["q"][goal], np.asarray(state.q)[goal])


def test_step_by_step_trajectory():
    """One step a call: the position and the action values agree after every single step."""
    region, spec = PLANE, ql.GridSpec(reward="gradient")
    p = param_values(region, epsilon_end=0.3)
    uniforms, start_uniforms = random_numbers(42, 300, 100)
    tables, params = tables_of(region), params_of(p)
    state = fresh_state(region)
    expected = as_numpy(state)
    trajectory = []
    for t in range(uniforms.size):
        k = int(state.episodes)  # a call that begins an episode uses its first start uniform
        state = run_steps(spec, tables, params, state, jnp.asarray(uniforms[t : t + 1]),
                          jnp.asarray(start_uniforms[k : k + 1]), jnp.int32(10_000))
        expected, log = reference(spec, region, p, expected, uniforms[t : t + 1],
                                  start_uniforms[k : k + 1], 10_000)
        actual = as_numpy(state)
        assert_same_state(actual, expected)
        trajectory.append(log[0])
    kinds = {(s["explore"], s["hit"], s["done"]) for s in trajectory}
    assert {(True, True, False), (False, False, False), (True, False, False)} <= kinds
    assert any(s["done"] for s in trajectory)


# --------------------------------------------------------------------------- learn_item


def block_numbers(key, spec, chunks):
    start_uniforms = ql.start_uniforms(key, spec.block_episodes)
    uniforms = jnp.concatenate([ql.chunk_uniforms(key, c, spec.chunk) for c in range(chunks)])
    return uniforms, start_uniforms


def test_chunk_uniforms_are_24_bit_and_distinct():
    key = jax.random.key(5)
    a, b = np.asarray(ql.chunk_uniforms(key, 0, 256)), np.asarray(ql.chunk_uniforms(key, 1, 256))
    assert a.dtype == np.float32 and (a >= 0).all() and (a < 1).all()
    np.testing.assert_array_equal(a * 2**24, np.round(a * 2**24))
    assert not np.array_equal(a, b)
    assert not np.array_equal(np.asarray(ql.start_uniforms(key, 256)), a)


# --------------------------------------------------------------------------- learn_batch

# One spec and one padded size for all batch tests, so that they share compilations.
BATCH_SPEC = ql.GridSpec(reward="gradient", epsilon_episodes=10, block_episodes=32, chunk=64)
SEEDS = 8


def batch_inputs(regions, values, keys, targets, states):
    """learn_batch's arguments from nested ``[b][r]`` lists of parameters and states."""
    v = max(region.size for region in regions)
    tables = jax.tree_util.tree_map(lambda *a: jnp.stack(a),
                                    *[tables_of(region, v) for region in regions])

    def grid(rows):
        return jax.tree_util.tree_map(
            lambda *a: jnp.stack(a),
            *[jax.tree_util.tree_map(lambda *b: jnp.stack(b), *row) for row in rows])

    params = grid([[params_of(x) for x in row] for row in values])
    return tables, params, grid(states), keys, jnp.asarray(np.array(targets, np.int32))


def item_of(batch_state: ql.GridState, b: int, r: int) -> dict:
    return {name: np.array(value)[b, r] for name, value in batch_state._asdict().items()}


def as_state(item: dict) -> ql.GridState:
    return ql.GridState(**{name: jnp.asarray(value) for name, value in item.items()})


def seed_values(b):
    return param_values(PLANE, alpha=0.05 + 0.02 * b, epsilon_end=0.1 * (b % 4))


def learn_alone(region, values, key, target, state):
    """One run of one region through learn_batch (B = R = 1)."""
    out = ql.learn_batch(BATCH_SPEC, *batch_inputs([region], [[values]], key.reshape(1, 1),
                                                   [[target]], [[state]]))
    return item_of(out, 0, 0)


@pytest.fixture(scope="module")
def seed_batch():
    """An 8-seed batch (B = 8, R = 1) on PLANE, per-seed parameters and targets."""
    keys = jax.random.split(jax.random.key(2024), SEEDS).reshape(SEEDS, 1)
    targets = [[6 + b] for b in range(SEEDS)]
    values = [[seed_values(b)] for b in range(SEEDS)]
    states = [[fresh_state(PLANE)] for _ in range(SEEDS)]
    out = ql.learn_batch(BATCH_SPEC, *batch_inputs([PLANE], values, keys, targets, states))
    return keys, targets, {name: np.array(value) for name, value in out._asdict().items()}


def test_batch_of_seeds_equals_each_seed_alone(seed_batch):
    keys, targets, out = seed_batch
    for b in range(SEEDS):
        alone = learn_alone(PLANE, seed_values(b), keys[b, 0], targets[b][0], fresh_state(PLANE))
        for name, value in alone.items():
            np.testing.assert_array_equal(out[name][b, 0], value, f"seed {b}: {name}")
        assert out["episodes"][b, 0] == targets[b][0]
    # different seeds learned different things
    assert not np.array_equal(out["visits"][0, 0], out["visits"][1, 0])


def test_item_whose_target_is_met_does_not_change(seed_batch):
    keys, targets, before = seed_batch
    # private copies: the state is donated, and must not alias the fixture's arrays
    state = ql.GridState(**{name: jnp.array(np.array(value)) for name, value in before.items()})
    more = [[t[0] + 5 * (b % 2)] for b, t in enumerate(targets)]  # even seeds: already met
    keys = jax.random.split(jax.random.key(99), SEEDS).reshape(SEEDS, 1)
    values = [[seed_values(b)] for b in range(SEEDS)]
    tables, params, _, _, target = batch_inputs([PLANE], values, keys, more,
                                                [[fresh_state(PLANE)]] * SEEDS)
    out = ql.learn_batch(BATCH_SPEC, tables, params, state, keys, target)  # state is donated
    for b in range(SEEDS):
        item = item_of(out, b, 0)
        if b % 2 == 0:
            for name, value in item.items():
                np.testing.assert_array_equal(value, before[name][b, 0], f"seed {b}: {name}")
        else:
            assert item["episodes"] == more[b][0] and item["steps"] > before["steps"][b, 0]
            previous = as_state({name: value[b, 0] for name, value in before.items()})
            alone = learn_alone(PLANE, seed_values(b), keys[b, 0], more[b][0], previous)
            for name, value in alone.items():
                np.testing.assert_array_equal(item[name], value, f"seed {b}: {name}")


def test_regions_of_different_sizes_side_by_side():
    regions = [PLANE, SMALL]  # 35 and 24 vertices: SMALL is padded to 35
    batch = 2
    values = [[param_values(region, epsilon_end=0.5 + 0.25 * b) for region in regions]
              for b in range(batch)]
    targets = [[9, 7], [5, 11]]
    keys = jax.random.split(jax.random.key(7), batch * 2).reshape(batch, 2)
    states = [[fresh_state(region, PLANE.size) for region in regions] for _ in range(batch)]
    out = ql.learn_batch(BATCH_SPEC, *batch_inputs(regions, values, keys, targets, states))
    for b in range(batch):
        for r, region in enumerate(regions):
            alone = learn_alone(region, values[b][r], keys[b, r], targets[b][r],
                                fresh_state(region))
            got = item_of(out, b, r)
            for name, value in alone.items():
                actual = got[name][: region.size] if np.ndim(value) else got[name]
                np.testing.assert_array_equal(actual, value, f"run {b} region {r}: {name}")
            # padding vertices are never visited nor learned
            assert not got["visits"][region.size :].any()
            assert not got["q"][region.size :].any()
            assert got["episodes"] == targets[b][r]


def test_learn_item_equals_run_steps_on_its_numbers():
    region, spec = PLANE, BATCH_SPEC
    p = param_values(region, epsilon_end=0.2)
    tables, params = tables_of(region), params_of(p)
    state = fresh_state(region)
    chunks = 24  # enough for the episodes of one block here (checked below)
    for block, target in enumerate((12, 26)):  # the second block continues the level
        key = jax.random.fold_in(jax.random.key(11), block)
        out = learn_item(spec, tables, params, state, key, jnp.int32(target))
        assert int(out.episodes) == target and int(out.position) == -1
        taken = int(out.steps) - int(state.steps)
        assert 2 * spec.chunk < taken < (chunks - 1) * spec.chunk  # crosses chunk boundaries
        uniforms, start_uniforms = block_numbers(key, spec, chunks)
        again = run_steps(spec, tables, params, state, uniforms, start_uniforms,
                          jnp.int32(target))
        through_batch = learn_alone(region, p, key, target, state)
        for name, value in as_numpy(out).items():
            np.testing.assert_array_equal(value, np.asarray(getattr(again, name)), name)
            np.testing.assert_array_equal(value, through_batch[name], name)
        expected, _ = reference(spec, region, p, as_numpy(state), np.asarray(uniforms),
                                np.asarray(start_uniforms), target)
        assert_same_state(as_numpy(out), expected)
        state = out


# --------------------------------------------------------------------------- edge cases

EDGE_STEPS = 8  # one length for all hand-made sequences, so that they share compilations


def chain_region(n, goal_vertex) -> Region:
    grid = Grid.make([0.0], [float(n - 1)], [1.0])
    x = grid.vertices()
    goal = np.zeros(n, bool)
    goal[goal_vertex] = True
    return Region(shape=grid.shape, metric=(x[:, 0] / (n - 1)).astype(F), goal=goal,
                  sink=np.zeros(n, bool), coords=x.astype(F))


def run_chain(region, reward, p, q0, uniforms, start_uniforms, target=100):
    return as_numpy(run_steps(ql.GridSpec(reward=reward), tables_of(region), params_of(p),
                              fresh_state(region, q=q0), jnp.asarray(uniforms, jnp.float32),
                              jnp.asarray(start_uniforms, jnp.float32), jnp.int32(target)))


@pytest.mark.parametrize("reward", ql.REWARDS)
@pytest.mark.parametrize("wall", ["low", "high"])
def test_refused_move_stays_and_gets_boundary_reward(reward, wall):
    n = 6
    if wall == "low":  # start at vertex 0 and always take action 0 (-x)
        region, start_u, u, action, vertex = chain_region(n, n - 1), 0.0, 0.25, 0, 0
    else:  # start at vertex n-1 and always take action 1 (+x)
        region, start_u, u, action, vertex = chain_region(n, 0), 0.999, 0.75, 1, n - 1
    p = param_values(region, epsilon_end=1.0, boundary_reward=-0.5, max_steps=100)
    q0 = np.zeros((n, 2), F)
    q0[vertex, 1 - action] = 0.5  # the refused move bootstraps from this same vertex
    k = EDGE_STEPS
    out = run_chain(region, reward, p, q0, [u] * k, [start_u] * k, target=1)
    assert out["position"] == vertex and out["step"] == k and out["episodes"] == 0
    assert out["steps"] == k
    assert out["visits"][vertex] == k and out["visits"].sum() == k
    value = F(0)
    for _ in range(k):
        value = value + F(p["alpha"]) * ((F(-0.5) + F(0.7) * max(value, F(0.5))) - value)
    expected_q = q0.copy()
    expected_q[vertex, action] = value
    np.testing.assert_allclose(out["q"], expected_q, rtol=RTOL, atol=ATOL)
    assert out["q"][vertex, action] < 0


@pytest.mark.parametrize("reward", ql.REWARDS)
def test_no_bootstrap_from_goal(reward):
    region = chain_region(6, 5)  # vertices 0..5, goal at 5; the starts are 0..4
    p = param_values(region, epsilon_end=1.0, goal_value=1.0, goal_reward=2.0, gamma_end=0.9)
    q0 = np.zeros((6, 2), F)
    q0[5] = 100.0  # would dominate the update if the goal were bootstrapped from
    q0[4, 0] = 0.3
    episodes = EDGE_STEPS  # each: start at vertex 4 (0.9 * 5 = 4.5), step +x into the goal
    out = run_chain(region, reward, p, q0, [0.75] * episodes, [0.9] * episodes)
    r = F(2.0) if reward == "sparse" else abs(F(1) - F(0.8)) - abs(F(1) - F(1))
    value = F(0)
    for _ in range(episodes):
        value = value + F(p["alpha"]) * (r - value)
    expected_q = q0.copy()
    expected_q[4, 1] = value
    np.testing.assert_allclose(out["q"], expected_q, rtol=RTOL, atol=ATOL)
    np.testing.assert_array_equal(out["q"][5], q0[5])
    assert out["visits"].tolist() == [0, 0, 0, 0, episodes, 0]
    assert out["episodes"] == episodes and out["position"] == -1 and out["step"] == 0
    if reward == "thermal":  # the goal reached is recorded
        np.testing.assert_allclose(out["goal_distance"], [5, 4, 3, 2, 1, 0])
    else:
        assert np.isinf(out["goal_distance"]).all()


def test_step_limit_ends_episode_and_next_start_uses_next_uniform():
    region = chain_region(6, 5)
    p = param_values(region, epsilon_end=1.0, max_steps=3)
    # Always -x. Episode 1 starts at vertex 0 (start uniform 0): three refused steps, then
    # the step limit; episode 2 at vertex 4 (0.99 * 5 = 4.95): 4 -> 3 -> 2 -> 1, the limit
    # again; episode 3 at vertex 2 (0.5 * 5 = 2.5): 2 -> 1 -> 0, out of numbers.
    out = run_chain(region, "gradient", p, None, [0.25] * EDGE_STEPS,
                    [0.0, 0.99, 0.5] + [0.0] * (EDGE_STEPS - 3))
    assert out["episodes"] == 2 and out["steps"] == EDGE_STEPS
    assert out["position"] == 0 and out["step"] == 2
    assert out["visits"].tolist() == [3, 1, 2, 1, 1, 0]
