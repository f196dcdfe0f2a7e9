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

Random actions (``pc.random_actions``, the dissertation's evaluation of the four-state airfoil,
Ch. VIII.1.c, with 5 %): the standard epsilon-greedy evaluation. At every decision of a rollout,
with probability ``epsilon = random_actions`` the action is drawn uniformly from all ``2N``
actions of the problem (the greedy one included, so the greedy action is taken with probability
``1 - epsilon + epsilon / 2N``), otherwise the greedy action is taken; a random move past the
region's edge is a refused move and fails the rollout, as a greedy one does. Such rollouts are
no longer deterministic, so they are simulated step by step (:func:`epsilon_rollouts`), all
rollouts of an item at once, with one uniform a decision and rollout (``u < epsilon`` explores,
and then ``u / epsilon`` picks the action: :func:`mgap_jax.core.learning.epsilon_greedy`, the
learners' own rule), drawn ``_ROLLOUT_CHUNK`` decisions at a time. ``random_actions = 0``
(static) keeps the exact pointer doubling above and draws nothing more, so its results are
bitwise those of the greedy evaluation.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core.grids import action_move
from mgap_jax.core.learning import epsilon_greedy, greedy_policy, uniform_index
from mgap_jax.core.qlearning import RegionTables

__all__ = [
    "Evaluation",
    "criteria_met",
    "epsilon_rollouts",
    "evaluate_batch",
    "evaluate_item",
    "greedy_policy",
    "policy_change",
    "random_action_success",
    "reaches_goal",
    "successor",
]

# Bits of the step limit handled by the doubling: limits up to 2**24 steps.
_LIMIT_BITS = 24
# Decisions whose uniforms one draw covers in an epsilon-greedy rollout (a (chunk, rollouts)
# block per draw: the memory stays bounded for any step limit, and a rollout batch whose every
# rollout has ended stops at the end of its chunk).
_ROLLOUT_CHUNK = 64


def successor(tables: RegionTables, policy: jax.Array) -> jax.Array:
    """Where the greedy move leads from each vertex of one region.

    Returns ``(V + 1,)`` int32: the next vertex, ``V`` (an absorbing failure state) for a refused
    move at the region's edge or for a padding vertex, and the vertex itself for a goal vertex
    (absorbing success).
    """
    n_vertices = policy.shape[0]
    index = jnp.arange(n_vertices, dtype=jnp.int32)
    axis, direction = action_move(policy)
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


def epsilon_rollouts(key, step, carry, max_steps, n_rollouts: int, dtype, done):
    """Apply ``carry = step(carry, u)`` for ``max_steps`` decisions to a batch of rollouts.

    ``u`` is ``(n_rollouts,)`` uniforms on [0, 1), one per rollout and decision. They are drawn
    :data:`_ROLLOUT_CHUNK` decisions at a time, one ``(chunk, n_rollouts)`` draw per chunk with
    the key ``fold_in(key, chunk)`` (no key per step); decisions past ``max_steps`` (traced or
    static) leave ``carry`` as it is. The loop stops after the chunk in which ``done(carry)``
    ``(n_rollouts,)`` holds for every rollout; ``step`` must leave an ended rollout unchanged.
    """
    n_chunks = (max_steps + _ROLLOUT_CHUNK - 1) // _ROLLOUT_CHUNK

    def going(state):
        chunk, carry = state
        return (chunk < n_chunks) & ~jnp.all(done(carry))

    def block(state):
        chunk, carry = state
        draws = jax.random.uniform(jax.random.fold_in(key, chunk),
                                   (_ROLLOUT_CHUNK, n_rollouts), dtype)

        def decide(carry, xs):
            t, u = xs
            moved = step(carry, u)
            live = chunk * _ROLLOUT_CHUNK + t < max_steps
            return jax.tree_util.tree_map(lambda new, old: jnp.where(live, new, old),
                                          moved, carry), None

        steps = jnp.arange(_ROLLOUT_CHUNK, dtype=jnp.int32)
        carry, _ = jax.lax.scan(decide, carry, (steps, draws))
        return chunk + 1, carry

    return jax.lax.while_loop(going, block, (jnp.int32(0), carry))[1]


def random_action_success(tables: RegionTables, policy: jax.Array, max_steps, starts: jax.Array,
                          key, random_actions: float, dtype=None) -> jax.Array:
    """``(S,)`` bool: the epsilon-greedy rollout from each vertex of ``starts`` reaches a goal.

    Every decision takes, with probability ``random_actions``, an action drawn uniformly from the
    ``2N`` actions (the greedy one included), otherwise the greedy action ``policy``; success
    and failure are as in :func:`reaches_goal` (a goal within ``max_steps`` steps without a
    refused move). With ``random_actions = 0`` it equals ``reaches_goal(...)[starts]``. The
    uniforms are of ``dtype`` (default: that of ``tables.metric``).
    """
    n_vertices = policy.shape[0]
    n_actions = 2 * tables.shape.shape[-1]
    moves = jnp.stack(
        [successor(tables, jnp.full((n_vertices,), a, jnp.int32)) for a in range(n_actions)],
        axis=1,
    )  # (V + 1, 2N): where each action leads; the failure state V stays
    greedy = jnp.concatenate([policy, jnp.zeros((1,), jnp.int32)])
    real = jnp.arange(n_vertices) < jnp.prod(tables.shape)
    ended = jnp.concatenate([tables.goal & real, jnp.ones((1,), bool)])

    def step(position, u):
        action = epsilon_greedy(u, random_actions, greedy[position], n_actions)
        return moves[position, action]

    final = epsilon_rollouts(key, step, starts, max_steps, starts.shape[0],
                             dtype or tables.metric.dtype, lambda position: ended[position])
    return (final < n_vertices) & tables.goal[jnp.minimum(final, n_vertices - 1)]


class Evaluation(NamedTuple):
    """The outcome of one pause for one run and region.

    Attributes:
      policy: ``(V,)`` int32, the greedy policy now.
      policy_change: fraction of the region's vertices whose greedy action changed.
      success: Monte-Carlo success of the greedy policy (fraction of rollouts), with a fraction
        ``random_actions`` of random decisions when that is set.
      changed: int32, the number of the region's vertices whose greedy action changed.
        ``policy_change`` is ``changed / n`` (``n`` the region's vertices), divided on the device;
        a batch of runs does not give every run the same rounding there (XLA turns the division
        by a count that all runs of a region share into a product with its reciprocal once the
        batch has more than one run), so :func:`evaluate_batch` divides ``changed`` on the host
        (:func:`policy_change`).
    """

    policy: jax.Array
    policy_change: jax.Array
    success: jax.Array
    changed: jax.Array | None = None


def policy_change(changed, n_vertices, dtype) -> np.ndarray:
    """``changed / n_vertices`` in ``dtype``, one IEEE division on the host: what
    :func:`evaluate_item` computes for one run alone, whatever the batch (see
    :class:`Evaluation`). ``n_vertices`` broadcasts against ``changed`` (``(R,)`` against
    ``(B, R)``)."""
    dtype = np.dtype(dtype)
    return np.asarray(changed).astype(dtype) / np.asarray(n_vertices).astype(dtype)


def evaluate_item(tables: RegionTables, q: jax.Array, previous_policy: jax.Array, max_steps,
                  key, n_rollouts: int, random_actions: float = 0.0) -> Evaluation:
    """Policy change against ``previous_policy`` and Monte-Carlo success, one run and region.

    ``random_actions`` (static, in [0, 1)): the fraction of decisions of a rollout taken
    uniformly at random (epsilon-greedy evaluation, see the module); 0 is the greedy evaluation
    by pointer doubling. Above 0 the key is split into the starts' key and the actions' key.
    """
    policy = greedy_policy(q)
    n_real = jnp.prod(tables.shape)
    real = jnp.arange(policy.shape[0]) < n_real
    changed = jnp.sum((policy != previous_policy) & real, dtype=jnp.int32)
    if random_actions > 0:
        start_key, action_key = jax.random.split(key)
    else:
        start_key = key
    draws = jax.random.uniform(start_key, (n_rollouts,), q.dtype)
    starts = tables.starts[uniform_index(draws, tables.n_starts)]
    if random_actions > 0:
        reached = random_action_success(tables, policy, max_steps, starts, action_key,
                                        random_actions, q.dtype)
        success = jnp.mean(reached.astype(q.dtype))
    else:
        reached = reaches_goal(tables, policy, max_steps)
        success = jnp.mean(reached[starts].astype(q.dtype))
    return Evaluation(policy, (changed / n_real).astype(q.dtype), success, changed)


def _evaluate_batch(tables: RegionTables, q, previous_policy, max_steps, keys, n_rollouts: int,
                    random_actions: float = 0.0):
    batch, regions = keys.shape[:2]
    n_vertices = tables.goal.shape[1]
    chex.assert_shape(q, (batch, regions, n_vertices, None))
    chex.assert_shape(previous_policy, (batch, regions, n_vertices))
    chex.assert_shape(max_steps, (batch, regions))
    item = functools.partial(evaluate_item, n_rollouts=n_rollouts, random_actions=random_actions)
    per_region = jax.vmap(item, in_axes=(0, 0, 0, 0, 0))
    per_run = jax.vmap(per_region, in_axes=(None, 0, 0, 0, 0))
    return per_run(tables, q, previous_policy, max_steps, keys)


_evaluate_batch_jit = jax.jit(_evaluate_batch,
                              static_argnames=("n_rollouts", "random_actions"))


def evaluate_batch(tables: RegionTables, q, previous_policy, max_steps, keys, n_rollouts: int,
                   random_actions: float = 0.0) -> Evaluation:
    """:func:`evaluate_item` over runs x regions, compiled; ``policy_change`` divided on the host.

    Args:
      tables: :class:`RegionTables` stacked over regions ``(R, ...)``.
      q: ``(B, R, V, 2N)`` action values (the tables, or an approximation's values at the
        vertices).
      previous_policy: ``(B, R, V)`` int32, the policy of the previous pause.
      max_steps: ``(B, R)`` int32 step limits of a rollout.
      keys: ``(B, R)`` PRNG keys for the rollout starts.
      n_rollouts: rollouts per run and region (static).
      random_actions: fraction of the rollouts' decisions taken uniformly at random (static, in
        [0, 1); 0, the default, is the greedy evaluation).

    Returns:
      :class:`Evaluation` with leading axes ``(B, R)``. Every field of a run is bitwise what the
      run alone (``B = 1``) gets: ``policy_change`` is ``changed / n`` in ``q``'s dtype, one
      IEEE division on the host (:func:`policy_change`), since the compiled division is not
      (see :class:`Evaluation`); ``success`` is a sum of zeros and ones (exact in any order)
      divided by the static ``n_rollouts``.
    """
    out = _evaluate_batch_jit(tables, q, previous_policy, max_steps, keys,
                              n_rollouts=n_rollouts, random_actions=random_actions)
    n_vertices = np.prod(np.asarray(tables.shape), axis=-1)  # (R,)
    change = policy_change(out.changed, n_vertices, out.success.dtype)
    return out._replace(policy_change=jnp.asarray(change))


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
