"""Gymnax-compatible environments of the dissertation's problems: the base class, the spaces and
the registry behind :func:`make`.

The interface is gymnax's (``gymnax.environments.environment.Environment``), written here without
depending on gymnax:

- ``env, params = make(name, **overrides)``;
- ``obs, state = env.reset(key, params)``;
- ``obs, state, reward, done, info = env.step(key, state, action, params)``, with auto-reset:
  :meth:`Environment.step_env` is taken, and where it ends the episode the state and the
  observation are replaced by those of :meth:`Environment.reset_env` (drawn with a key split off
  the step's key), as gymnax does;
- ``env.default_params``, ``env.action_space(params)``, ``env.observation_space(params)``,
  ``env.num_actions``, ``env.name``.

``params`` are frozen dataclasses registered as pytrees (:func:`jax.tree_util.register_dataclass`):
every physical constant is a leaf, so a batch of parameters (a pytree with a leading axis) can be
mapped over with :func:`jax.vmap`; what fixes array shapes (grid sizes, ``max_steps``) is static.

The names :data:`ENVIRONMENTS` are registered by the modules :mod:`env_pendulum`,
:mod:`env_thermal` and :mod:`env_morphing` (imported by the package).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["ENVIRONMENTS", "Box", "Discrete", "Environment", "make", "register"]


# ------------------------------------------------------------------------------------- spaces


class Discrete:
    """The actions ``0 .. n - 1`` (gymnax's ``spaces.Discrete``).

    Parameters
    ----------
    n : int
        The number of actions.
    dtype : dtype, optional
        Their integer type (int32).
    """

    def __init__(self, n: int, dtype=jnp.int32):
        if int(n) < 1:
            raise ValueError(f"n: expected at least one action, got {n}")
        self.n = int(n)
        self.shape: tuple[int, ...] = ()
        self.dtype = dtype

    def sample(self, key: jax.Array) -> jax.Array:
        """A uniform random action."""
        return jax.random.randint(key, self.shape, 0, self.n).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        """Whether ``x`` (any shape, elementwise) is one of the actions."""
        x = jnp.asarray(x)
        return jnp.all((x >= 0) & (x < self.n) & (x == jnp.round(x)))

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class Box:
    """A box ``low <= x <= high`` of shape ``shape`` (gymnax's ``spaces.Box``).

    Parameters
    ----------
    low, high : float or array_like
        The bounds, broadcast to ``shape`` (``-inf`` and ``inf`` allowed).
    shape : tuple of int
        The shape of one observation.
    dtype : dtype, optional
        float32 by default.
    """

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.shape = tuple(int(s) for s in shape)
        self.dtype = dtype
        self.low = np.broadcast_to(np.asarray(low, np.float64), self.shape)
        self.high = np.broadcast_to(np.asarray(high, np.float64), self.shape)
        if np.any(self.low > self.high):
            raise ValueError("low: expected low <= high everywhere")

    def sample(self, key: jax.Array) -> jax.Array:
        """A uniform random point (unbounded directions are drawn from a unit normal)."""
        low, high = jnp.asarray(self.low, self.dtype), jnp.asarray(self.high, self.dtype)
        finite = jnp.isfinite(low) & jnp.isfinite(high)
        u = jax.random.uniform(key, self.shape, self.dtype)
        normal = jax.random.normal(jax.random.fold_in(key, 1), self.shape, self.dtype)
        inside = jnp.where(finite, low + u * (high - low), normal)
        return jnp.clip(inside, low, high).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        """Whether ``x`` (shape ``shape``, or any leading batch shape) lies in the box."""
        x = jnp.asarray(x)
        low, high = jnp.asarray(self.low, x.dtype), jnp.asarray(self.high, x.dtype)
        return jnp.all((x >= low) & (x <= high)) & (x.shape[x.ndim - len(self.shape):]
                                                    == self.shape)

    def __repr__(self) -> str:
        return f"Box(low={self.low.tolist()}, high={self.high.tolist()}, shape={self.shape})"


# ----------------------------------------------------------------------------- the base class


class Environment(ABC):
    """The base class: subclasses set :attr:`name` and implement :attr:`default_params`,
    :meth:`reset_env`, :meth:`step_env`, :meth:`action_space` and :meth:`observation_space`
    (abstract: a subclass missing one cannot be built).

    Attributes
    ----------
    name : str
        The registered name (``"pendulum"``, ``"thermal-2d"``, ...).
    """

    name: str = "environment"
    #: Whether :meth:`step_env` ignores its key (deterministic dynamics): then :meth:`step`
    #: hands the whole key to :meth:`reset_env` instead of splitting it.
    deterministic: bool = False

    @property
    @abstractmethod
    def default_params(self):
        """The parameters :func:`make` gave (a frozen dataclass registered as a pytree)."""

    @property
    def num_actions(self) -> int:
        """How many discrete actions there are."""
        return self.action_space(self.default_params).n

    def reset(self, key: jax.Array, params=None):
        """``(obs, state)``: a new episode drawn with ``key`` (``params`` default
        :attr:`default_params`)."""
        if params is None:
            params = self.default_params
        return self.reset_env(key, params)

    def step(self, key: jax.Array, state, action, params=None):
        """One step with auto-reset: ``(obs, state, reward, done, info)``.

        :meth:`step_env` is taken with one half of ``key``; where it ends the episode
        (``done``), the state and the observation are those of :meth:`reset_env` drawn with the
        other half (with the whole key when the dynamics are :attr:`deterministic`: no split);
        ``reward``, ``done`` and ``info`` are the step's. What a subclass carries over a reset
        (:meth:`carry_over`) is kept from the stepped state.
        """
        if params is None:
            params = self.default_params
        if self.deterministic:
            key_step = key_reset = key
        else:
            key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, done, info = self.step_env(key_step, state, action, params)
        obs_re, state_re = self.resets(done, key_reset, params)
        state_re = self.carry_over(state_re, state_st)
        state = jax.tree_util.tree_map(lambda r, s: jnp.where(done, r, s), state_re, state_st)
        obs = jnp.where(done, obs_re, obs_st)
        return obs, state, reward, done, info

    def resets(self, done, key: jax.Array, params):
        """The :meth:`reset_env` that :meth:`step` takes where ``done``. By default the reset of
        every environment (gymnax's auto-reset); an environment whose reset is dear overrides
        it to compute only the resets that are used (its other lanes are then unspecified)."""
        del done
        return self.reset_env(key, params)

    def carry_over(self, reset_state, stepped_state):
        """The reset state with what outlives an episode taken from the stepped state (nothing,
        by default: the reset state)."""
        del stepped_state
        return reset_state

    @abstractmethod
    def reset_env(self, key: jax.Array, params):
        """``(obs, state)`` of a new episode."""

    @abstractmethod
    def step_env(self, key: jax.Array, state, action, params):
        """``(obs, state, reward, done, info)`` of one step, without the reset."""

    @abstractmethod
    def action_space(self, params=None) -> Discrete:
        """The actions (:class:`Discrete`)."""

    @abstractmethod
    def observation_space(self, params=None) -> Box:
        """The observations (:class:`Box`)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


# --------------------------------------------------------------------------------- registry

_BUILDERS: dict[str, Callable[..., tuple[Environment, Any]]] = {}
#: The names :func:`make` knows, in registration order (filled as the environment modules load).
ENVIRONMENTS: list[str] = []


def register(name: str, builder: Callable[..., tuple[Environment, Any]]) -> None:
    """Register ``builder(**overrides) -> (env, params)`` under ``name``."""
    if name in _BUILDERS:
        raise ValueError(f"environment {name!r} is registered already")
    _BUILDERS[name] = builder
    ENVIRONMENTS.append(name)


def make(name: str, **overrides) -> tuple[Environment, Any]:
    """The environment ``name`` and its default parameters, as ``gymnax.make``.

    Parameters
    ----------
    name : str
        One of :data:`ENVIRONMENTS`.
    **overrides
        Keyword settings of that environment (its module's ``make_*`` function documents them),
        e.g. ``make("pendulum", cart_mass=4.0)`` or ``make("thermal-2d", physics="table")``.

    Returns
    -------
    (Environment, params)
    """
    try:
        builder = _BUILDERS[name]
    except KeyError:
        raise ValueError(f"environment: expected one of {', '.join(ENVIRONMENTS)}, "
                         f"got {name!r}") from None
    return builder(**overrides)
