"""Policy comparison and Monte-Carlo performance (PC), Lampton (2009) Ch. V.

At every pause the greedy policy ``pi(s) = argmax_a Q(s, a)`` (Eq. 5.1, or Eq. 5.2 on an
approximation of Q) is extracted on the region's vertices and compared with the previous pause's:
``policy_change`` is the fraction of vertices whose greedy action changed (criterion 1: below 5 %).
Criterion 2 is the Monte-Carlo success of the greedy policy (Eq. 5.8): rollouts from uniformly
random non-goal vertices of the region; a rollout succeeds on reaching a goal vertex within the
step limit without a refused move at the region's edge.

A greedy rollout is deterministic once its start is drawn, so the success of every start vertex is
computed at once by pointer doubling on the successor map of the policy (``log2(max_steps)``
vectorized gathers over all vertices); the Monte-Carlo estimate then averages those outcomes over
``n_rollouts`` random starts. It equals the result of rolling the starts out one by one, exactly.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from mgap_jax.qlearning import RegionTables, uniform_index

# Bits of the step limit handled by the doubling: limits up to 2**24 steps.
_LIMIT_BITS = 24


def greedy_policy(q: jax.Array) -> jax.Array:
    """``argmax_a Q(s, a)`` over the last axis (the first maximum on ties), int32."""
    return jnp.argmax(q, axis=-1).astype(jnp.int32)


def successor(tables: RegionTables, policy: jax.Array) -> jax.Array:
    """Where the greedy move leads from each vertex of one region.

    Returns ``(V + 1,)`` int32: the next vertex, ``V`` (an absorbing failure state) for a refused
    move at the region's edge or for a padding vertex, and the vertex itself for a goal vertex
    (absorbing success).
    """
    n_vertices = policy.shape[0]
    index = jnp.arange(n_vertices, dtype=jnp.int32)
    axis = policy // 2
    direction = 2 * (policy % 2) - 1
    stride = tables.strides[axis]
    size = tables.shape[axis]
    moved = (index // stride) % size + direction
    hit = (moved < 0) | (moved >= size)
    real = index < jnp.prod(tables.shape)
    following = jnp.where(hit | ~real, n_vertices, index + direction * stride)
    following = jnp.where(tables.goal & real, index, following)
    return jnp.concatenate([following, jnp.array([n_vertices], jnp.int32)])


def reaches_goal(tables: RegionTables, policy: jax.Array, max_steps) -> jax.Array:
    """``(V,)`` bool: the greedy rollout from each vertex is at a goal after ``max_steps`` steps.

    Goal vertices absorb, so this is "reaches a goal within ``max_steps`` steps without a refused
    move" (a goal vertex itself counts as reached).
    """
    jump = successor(tables, policy)
    position = jnp.arange(jump.shape[0], dtype=jnp.int32)

    def double(bit, carry):
        position, jump = carry
        position = jnp.where((max_steps >> bit) & 1, jump[position], position)
        return position, jump[jump]

    position, _ = jax.lax.fori_loop(0, _LIMIT_BITS, double, (position, jump))
    n_vertices = policy.shape[0]
    final = position[:n_vertices]
    return (final < n_vertices) & tables.goal[jnp.minimum(final, n_vertices - 1)]


class Evaluation(NamedTuple):
    """The outcome of one pause for one run and region.

    Attributes:
      policy: ``(V,)`` int32, the greedy policy now.
      policy_change: fraction of the region's vertices whose greedy action changed.
      success: Monte-Carlo success of the greedy policy (fraction of rollouts).
    """

    policy: jax.Array
    policy_change: jax.Array
    success: jax.Array


def evaluate_item(tables: RegionTables, q: jax.Array, previous_policy: jax.Array, max_steps,
                  key, n_rollouts: int) -> Evaluation:
    """Policy change against ``previous_policy`` and Monte-Carlo success, one run and region."""
    policy = greedy_policy(q)
    n_real = jnp.prod(tables.shape)
    real = jnp.arange(policy.shape[0]) < n_real
    changed = jnp.sum((policy != previous_policy) & real) / n_real
    reached = reaches_goal(tables, policy, max_steps)
    draws = jax.random.uniform(key, (n_rollouts,), q.dtype)
    starts = tables.starts[uniform_index(draws, tables.n_starts)]
    success = jnp.mean(reached[starts].astype(q.dtype))
    return Evaluation(policy, changed.astype(q.dtype), success)


def _evaluate_batch(tables: RegionTables, q, previous_policy, max_steps, keys, n_rollouts: int):
    batch, regions = keys.shape[:2]
    n_vertices = tables.goal.shape[1]
    chex.assert_shape(q, (batch, regions, n_vertices, None))
    chex.assert_shape(previous_policy, (batch, regions, n_vertices))
    chex.assert_shape(max_steps, (batch, regions))
    per_region = jax.vmap(evaluate_item, in_axes=(0, 0, 0, 0, 0, None))
    per_run = jax.vmap(per_region, in_axes=(None, 0, 0, 0, 0, None))
    return per_run(tables, q, previous_policy, max_steps, keys, n_rollouts)


evaluate_batch = jax.jit(_evaluate_batch, static_argnums=5)
evaluate_batch.__doc__ = """:func:`evaluate_item` over runs x regions.

Args:
  tables: :class:`RegionTables` stacked over regions ``(R, ...)``.
  q: ``(B, R, V, 2N)`` action values (the tables, or an approximation's values at the vertices).
  previous_policy: ``(B, R, V)`` int32, the policy of the previous pause.
  max_steps: ``(B, R)`` int32 step limits of a rollout.
  keys: ``(B, R)`` PRNG keys for the rollout starts.
  n_rollouts: rollouts per run and region (static).

Returns:
  :class:`Evaluation` with leading axes ``(B, R)``.
"""


def criteria_met(evaluation: Evaluation, first_pause, *, max_policy_change: float,
                 min_success: float) -> jax.Array:
    """Both PC criteria: ``policy_change < max_policy_change`` and ``success >= min_success``.

    The first pause only stores the policy, so it never meets the criteria.
    """
    return (
        ~first_pause
        & (evaluation.policy_change < max_policy_change)
        & (evaluation.success >= min_success)
    )
