"""The contract of the tabular Q-learners: what the grid learner and the quantized learner share.

Two learners implement one-step Q-learning (Lampton 2009, Eq. 2.16) on a table of action values
``Q (V, A)``, one row per vertex of a level's grid:

- :class:`mgap_jax.core.qlearning.GridLearner` moves between the vertices of box regions (the
  airfoil, the wing, the thermals; an action steps to a neighbouring vertex);
- :class:`mgap_jax.core.quantized.QuantizedLearner` simulates a dynamic system in continuous time
  and updates the vertex nearest to the state (the pendulum, Ch. VII.B).

Both are a :class:`TabularLearner`; this module holds what they have in common, so that a
quantity means the same in both and is computed by the same code:

- the learning rates, :class:`Hyper` (traced, so that runs of one batch may differ without a
  recompilation), and the lengths of their annealing, :class:`Schedule` (static: a schedule's
  length decides the shape of its formula);
- the exploration schedule (:func:`exploration`): optax schedules, linear over the first
  episodes of a level, then constant;
- the epsilon-greedy decision (:func:`epsilon_greedy`) and the index drawn from a uniform
  (:func:`uniform_index`);
- the random numbers of a block (:func:`block_uniforms`): drawn a whole stream at a time, never
  per step;
- the float dtype of the tables (:func:`float_dtype`) and the greedy policy
  (:func:`greedy_policy`).

``epsilon`` is everywhere the probability of a *random* action (SPEC 1; the dissertation's
epsilon, Eq. 2.17, is the probability of the greedy one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import optax

from mgap_jax.config import ConfigError

# ------------------------------------------------------------------------------------- dtype


def float_dtype(name: str | None = None, *, strict: bool = True) -> jnp.dtype:
    """The float dtype of the learners' tables and rates.

    Args:
      name: ``None`` for this JAX session's default float: float32, or float64 when
        ``jax_enable_x64`` is on (what ``jnp.result_type(float)`` says); ``"float32"`` or
        ``"float64"`` (a configuration's ``run.dtype``) for that dtype.
      strict: with ``name="float64"`` and 64-bit JAX off, raise (``True``) or give float32,
        the dtype JAX would store the arrays in anyway (``False``: reading back a float64
        result in a float32 session).

    Raises:
      ConfigError: ``run.dtype: float64 needs 64-bit JAX ...`` (strict), or an unknown name.
    """
    if name is None:
        return jnp.dtype(jnp.result_type(float))
    if name == "float32":
        return jnp.dtype(jnp.float32)
    if name != "float64":
        raise ConfigError(f'run.dtype: expected "float32" or "float64", got {name!r}')
    if jax.config.jax_enable_x64:
        return jnp.dtype(jnp.float64)
    if strict:
        raise ConfigError(
            "run.dtype: float64 needs 64-bit JAX (set JAX_ENABLE_X64=1 or "
            "jax.config.update('jax_enable_x64', True) before running)"
        )
    return jnp.dtype(jnp.float32)


# --------------------------------------------------------------------------- hyperparameters


class Hyper(NamedTuple):
    """The learning rates of one learner (arrays, so that they are traced: a batch whose runs
    learn with different rates is one compilation). Fields may carry leading batch axes.

    Attributes:
      alpha: the learning rate of Eq. 2.16.
      epsilon_start, epsilon_end: the probability of a random action at the first episode of a
        level and after its annealing (:class:`Schedule`).
      gamma_start, gamma_end: the discount, likewise (equal for a constant discount).
    """

    alpha: jax.Array
    epsilon_start: jax.Array
    epsilon_end: jax.Array
    gamma_start: jax.Array
    gamma_end: jax.Array


def make_hyper(alpha: float, gamma: float, epsilon_start: float, epsilon_end: float,
               gamma_start: float | None = None, *, shape: tuple[int, ...] = (),
               dtype=None) -> Hyper:
    """:class:`Hyper` from numbers: every field ``jnp.full(shape, value, dtype)``.

    ``gamma`` is the discount after the annealing (``gamma_end``); ``gamma_start`` defaults to
    it (a constant discount). ``dtype`` defaults to :func:`float_dtype`.
    """
    dtype = float_dtype() if dtype is None else dtype
    start = gamma if gamma_start is None else gamma_start
    return Hyper(*(jnp.full(shape, value, dtype)
                   for value in (alpha, epsilon_start, epsilon_end, start, gamma)))


def linear_schedule(start, end, episodes: int) -> optax.Schedule:
    """``start`` to ``end`` linearly over ``episodes`` episodes, then ``end``.

    ``optax.linear_schedule(start, end, episodes)``: at episode ``n`` it is
    ``(start - end) * (1 - min(n, episodes) / episodes) + end``, computed in the dtype of
    ``start`` and ``end`` (``n`` is an int32 count, promoted by the division). With
    ``episodes <= 0`` it is ``optax.constant_schedule(end)``: no annealing means the end value
    from the first episode on. (``optax.linear_schedule`` itself would hold ``start`` then; the
    learners have always read "no annealing" as "the end value", so a configuration that gives
    only ``epsilon_end`` means what it says.) The constant schedule returns ``end`` itself, so
    either branch gives bitwise the numbers the learners computed before this module.
    """
    if episodes <= 0:
        return optax.constant_schedule(end)
    return optax.linear_schedule(start, end, episodes)


@dataclass(frozen=True)
class Schedule:
    """The static part of the exploration schedule: over how many episodes of a level epsilon
    and gamma go from their start to their end value (``0``: the end value throughout).

    Static because the count decides the schedule's formula (:func:`linear_schedule`) and is a
    divisor of it; the values themselves are traced (:class:`Hyper`).
    """

    epsilon_episodes: int = 0
    gamma_episodes: int = 0

    def __post_init__(self) -> None:
        for name in ("epsilon_episodes", "gamma_episodes"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")

    def epsilon(self, hyper: Hyper) -> optax.Schedule:
        """The probability of a random action against the episodes finished on the level."""
        return linear_schedule(hyper.epsilon_start, hyper.epsilon_end, self.epsilon_episodes)

    def gamma(self, hyper: Hyper) -> optax.Schedule:
        """The discount against the episodes finished on the level."""
        return linear_schedule(hyper.gamma_start, hyper.gamma_end, self.gamma_episodes)


def exploration(schedule: Schedule, hyper: Hyper, episodes):
    """``(epsilon, gamma)`` after ``episodes`` (int32) episodes of the level."""
    return schedule.epsilon(hyper)(episodes), schedule.gamma(hyper)(episodes)


# ------------------------------------------------------------------------------- decisions


def uniform_index(u, n):
    """``floor(u * n)`` for ``u`` in [0, 1), kept below ``n`` against round-off (int32)."""
    return jnp.minimum((u * n).astype(jnp.int32), n - 1)


def epsilon_greedy(u, epsilon, greedy, n_actions):
    """The epsilon-greedy action from one uniform ``u`` in [0, 1) per decision (int32).

    ``u < epsilon`` explores: the action is ``floor(u / epsilon * n_actions)``, uniform over all
    ``n_actions`` actions (the greedy one included), since ``u / epsilon`` is then uniform on
    [0, 1); otherwise the ``greedy`` action. One uniform serves both choices, so a step draws
    one number.

    A traced ``epsilon`` (the learners' annealed one, the controller's) divides by
    ``where(explore, epsilon, 1)``, so that ``epsilon = 0`` divides nothing by zero (the value
    is not used where it is guarded). A static Python ``epsilon`` (the pauses' evaluation
    rollouts) divides directly: XLA turns a division by a constant into a product with its
    reciprocal, which may differ from the quotient in the last bit, and the evaluation has
    always computed that product; a static 0 never explores.
    """
    explore = u < epsilon
    divisor = epsilon if isinstance(epsilon, int | float) else jnp.where(explore, epsilon, 1.0)
    return jnp.where(explore, uniform_index(u / divisor, n_actions), greedy)


def greedy_policy(q: jax.Array) -> jax.Array:
    """``argmax_a Q(s, a)`` over the last axis (the first maximum on ties), int32."""
    return jnp.argmax(q, axis=-1).astype(jnp.int32)


# ---------------------------------------------------------------------------- random numbers


def block_uniforms(key, stream, shape: tuple[int, ...], dtype=None, *,
                   bits: int | None = None) -> jax.Array:
    """Stream ``stream`` of a block's random numbers: ``shape`` uniforms in [0, 1), drawn in one
    call from ``fold_in(key, stream)``.

    A learner draws its numbers a stream at a time (a block's start uniforms, a chunk of step
    uniforms), never per step: one key derivation and one draw cover thousands of steps, and
    the numbers do not depend on how a batch is laid out (each run has its own key).

    Args:
      key: the block's key.
      stream: which stream of the block (an int or a traced int32).
      shape: the shape of the draw.
      dtype: the float dtype; :func:`float_dtype` by default.
      bits: ``None`` draws with ``jax.random.uniform`` (as many random bits as the dtype's
        mantissa, 23 in float32); ``24`` takes 24 random bits scaled by ``2^-24``, which are
        exact in float32 and cover [0, 1) in steps of ``2^-24`` (the grid learner's step
        uniforms, whose ``u / epsilon`` then picks a random action without a second draw).
    """
    dtype = float_dtype() if dtype is None else dtype
    key = jax.random.fold_in(key, stream)
    if bits is None:
        return jax.random.uniform(key, shape, dtype)
    if bits != 24:
        raise ValueError(f"bits: expected None or 24, got {bits}")
    raw = jax.random.bits(key, shape, jnp.uint32)
    return (raw >> 8).astype(dtype) * jnp.asarray(2.0**-24, dtype)


# ------------------------------------------------------------------------- the backend's choices

#: ``items_in_parallel``'s default: the items of a compiled learning call run in parallel
#: (vmapped) on an accelerator and one after another (``jax.lax.map``) on a CPU.
AUTO = "auto"


def check_items_in_parallel(setting: Any, name: str = "items_in_parallel") -> None:
    """Refuse an ``items_in_parallel`` setting that is not ``"auto"``, ``None``, a bool or an
    integer >= 0 (``ValueError`` naming ``name``)."""
    valid = (setting is None or setting == AUTO or isinstance(setting, bool)
             or (isinstance(setting, int) and setting >= 0))
    if not valid:
        raise ValueError(f'{name}: expected "auto", None, true, false or an integer >= 0, '
                         f"got {setting!r}")


def platform_of(tree: Any = None) -> str:
    """The platform (``"cpu"``, ``"gpu"``, ``"tpu"``...) that the JAX arrays of ``tree`` live on;
    JAX's default backend when ``tree`` holds none (host arrays go there when computed on)."""
    for leaf in jax.tree_util.tree_leaves(tree):
        if isinstance(leaf, jax.Array) and not isinstance(leaf, jax.core.Tracer):
            return next(iter(leaf.sharding.device_set)).platform
    return jax.default_backend()


def items_per_group(setting: Any, items: int, platform: str) -> int | None:
    """The ``batch_size`` of ``jax.lax.map`` over ``items`` independent items.

    Args:
      setting: ``"auto"`` or ``None`` (by the backend: all items in parallel on an accelerator,
        one after another on a CPU, where each item keeps XLA's fast scalar loop), ``True``
        (all in parallel), ``False`` or ``0`` (one after another), an integer ``k >= 1``
        (groups of ``k`` vmapped items).
      items: how many items the call maps over.
      platform: where it runs (:func:`platform_of`).

    Returns:
      ``None`` for one item after another, else the group size.

    >>> items_per_group("auto", 8, "cpu") is None, items_per_group("auto", 8, "gpu")
    (True, 8)
    """
    check_items_in_parallel(setting)
    if setting is None or setting == AUTO:
        setting = platform != "cpu"
    if setting is True:
        return max(int(items), 1)
    if setting is False or setting == 0:
        return None
    return int(setting)


def donates(platform: str) -> bool:
    """Whether a compiled learner donates its state's buffers on ``platform``: on an
    accelerator (the state's memory is reused for the result, and the state passed in is
    consumed), not on a CPU, where the saving is one copy of the tables per call and a donated
    state could not be used again."""
    return platform != "cpu"


# ----------------------------------------------------------------------------------- contract


@runtime_checkable
class LearnerState(Protocol):
    """What every learner state holds (leading batch axes first).

    Attributes:
      q: ``(..., V, A)`` action values.
      visits: ``(..., V)`` int32, updates made at each vertex.
      episodes: ``(...)`` int32, episodes finished on this level.
      steps: ``(...)`` int32, steps (decisions) taken on this level.
    """

    @property
    def q(self) -> jax.Array: ...

    @property
    def visits(self) -> jax.Array: ...

    @property
    def episodes(self) -> jax.Array: ...

    @property
    def steps(self) -> jax.Array: ...


@runtime_checkable
class TabularLearner(Protocol):
    """A tabular Q-learner of one level, for a batch of independent runs.

    A learner is built for one level (its grid, actions and static choices); its state is a
    :class:`LearnerState` with a leading axis of runs (the grid learner adds one of regions),
    and its parameters hold a :class:`Hyper`. ``learn`` is one compiled call; runs never share
    random numbers, so a run's result does not depend on its batch.
    """

    @property
    def n_actions(self) -> int:
        """Actions per vertex ``A``."""
        ...

    def init_state(self, runs: int, q=None) -> Any:
        """A fresh state for ``runs`` runs, between episodes; ``q`` the initial action values
        (zero by default)."""
        ...

    def learn(self, params: Any, state: Any, keys: jax.Array, target_episodes=None) -> Any:
        """Learn until every run (item) has finished ``target_episodes`` episodes on the level
        (an int32 array shaped like ``keys``), drawing from ``keys`` (one key per item)."""
        ...

    def greedy_policy(self, q: jax.Array) -> jax.Array:
        """The greedy action of every vertex, ``argmax_a Q`` (int32)."""
        ...
