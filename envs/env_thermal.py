"""Thermal location (Ch. X) as gymnax-compatible environments: ``thermal-2d`` and ``thermal-3d``.

The problem is the presets' (``thermal-2d``: one thermal at 300 m, ``thermal-3d``: the five
thermals of Table LIII), learned on one level's grid (:mod:`env_grid`): by default the finest
level of the preset's AAG (2-D: 50 m x 0.2^2 = 2 m, 501 x 501 vertices; 3-D: 100 m x 0.5^2 =
25 m, 41 x 41 x 37). The metric is the vertical velocity ``w`` of Allen's updraft model
(:mod:`updraft`); the goal is ``|w - wg| <= gr`` with the level's goal range; the reward is
the learner's thermal reward (Eq. 10.2 in the uniform sink, Eq. 10.3 elsewhere).

``physics="live"`` (the default) evaluates the updraft model inside the step; ``"table"``
reads it from a table of every vertex computed at :func:`make_thermal` time
(:meth:`env_grid.GridEnvironment.tabulate`, the same function).

The parameters' physics is :class:`ThermalPhysics`: the field (:class:`updraft.UpdraftField`:
centres, gains, ``w_star``, ``zi``, the area; the sink switch static) and the flight height of
the 2-D problem, all leaves, so a batch of fields, ``w_star`` or ``zi`` values is one vmap
(the goal's value and range are leaves of their own, set from the preset's field).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp

from mgap_jax import config as config_module
from mgap_jax import configs
from mgap_jax.core.grids import Grid

from . import thermal, updraft
from .env_grid import GridEnvironment, GridEnvParams, checked_level, max_steps_default
from .environment import register

__all__ = ["ThermalPhysics", "load_preset", "make_thermal", "thermal_coefficients"]

_F = jnp.float32


@dataclass(frozen=True)
class ThermalPhysics:
    """The updraft field and the flight height (a pytree).

    Attributes
    ----------
    field : updraft.UpdraftField
        Allen's field: ``centres`` ``(n, 2)``, ``wgain``, ``rgain`` ``(n,)``, ``w_star``, ``zi``,
        ``area`` (m, m/s); ``sink`` static.
    height : jax.Array
        The flight height of the 2-D problem, m (unused in 3-D, where ``z`` is a state).
    """

    field: updraft.UpdraftField
    height: jax.Array


jax.tree_util.register_dataclass(ThermalPhysics, data_fields=["field", "height"],
                                 meta_fields=[])


def thermal_coefficients(points, physics: ThermalPhysics) -> dict[str, jax.Array]:
    """``{"w": (B,), "sink": (B,) bool}`` at points ``(B, 2)`` (x, y at the height) or
    ``(B, 3)``."""
    points = jnp.asarray(points, _F)
    if points.shape[-1] == 2:
        height = jnp.broadcast_to(physics.height, points.shape[:-1])[..., None]
        points = jnp.concatenate([points, height.astype(points.dtype)], axis=-1)
    return {"w": updraft.vertical_velocity(physics.field, points),
            "sink": updraft.in_sink(physics.field, points)}


def load_preset(name: str) -> config_module.Config:
    """The preset configuration ``name`` (a TOML file of :mod:`mgap_jax.configs`)."""
    return config_module.load(Path(configs.__file__).resolve().parent / f"{name}.toml")


def _float32_field(field: updraft.UpdraftField) -> updraft.UpdraftField:
    leaves = {f.name: getattr(field, f.name) for f in dataclasses.fields(field)}
    return updraft.UpdraftField(**{k: (v if k == "sink" else jnp.asarray(v, _F))
                                   for k, v in leaves.items()})


def make_thermal(dims: int = 2, physics: str = "live", level: int | None = None,
                 max_steps: int | None = None, goal_memory: int = 16,
                 boundary_reward: float | None = None, goal_reward: float | None = None,
                 preset: str | None = None, **problem):
    """``make("thermal-2d", ...)`` / ``make("thermal-3d", ...)``.

    Parameters
    ----------
    dims : int
        2 or 3 (the name's).
    physics : str
        ``"live"`` (the updraft model inside the step) or ``"table"``.
    level : int, optional
        The AAG level whose grid and goal range the environment takes (1 is the coarsest);
        default the preset's finest (``aag.levels``).
    max_steps : int, optional
        Steps per episode (default: the preset's ``learning.max_steps``, or the learner's
        ``4 * sum(grid shape)``).
    goal_memory : int
        Goal vertices the state remembers for Eq. 10.2.
    boundary_reward, goal_reward : float, optional
        Default: the preset's ``[learning]`` values.
    preset : str, optional
        The preset to start from (default ``thermal-2d`` / ``thermal-3d``).
    **problem
        ``[problem]`` keys of :class:`thermal.ThermalConfig` (``spacing``, ``centres``,
        ``wgain``, ``w_star``, ``zi``, ``height``, ...), over the preset's.

    Returns
    -------
    (GridEnvironment, GridEnvParams)
    """
    if physics not in ("live", "table"):
        raise ValueError(f'physics: expected "live" or "table", got {physics!r}')
    config = load_preset(preset or f"thermal-{dims}d")
    raw = {**config.problem, **problem, "dims": dims}
    built = thermal.build(raw)
    gf = config.aag.gf
    level = config.aag.levels if level is None else checked_level(level, config.aag.levels)
    spacing = tuple(h * gf ** (level - 1) for h in built.spacing)
    grid = Grid.make(built.lower, built.upper, spacing)
    learning = config.learning
    steps = max_steps or learning.max_steps or max_steps_default(grid.shape)
    params = GridEnvParams(
        physics=ThermalPhysics(field=_float32_field(built.field),
                               height=jnp.asarray(built.config.height, _F)),
        lower=jnp.asarray(grid.lower, _F), spacing=jnp.asarray(grid.spacing, _F),
        goal_values=jnp.asarray([built.goal.value], _F),
        goal_ranges=jnp.asarray([built.goal_range(level, gf)], _F),
        boundary_reward=jnp.asarray(learning.boundary_reward if boundary_reward is None
                                    else boundary_reward, _F),
        goal_reward=jnp.asarray(learning.goal_reward if goal_reward is None else goal_reward,
                                _F),
        sink_scale=jnp.asarray(built.sink_scale(level, gf), _F),
        table=None, shape=tuple(int(n) for n in grid.shape), max_steps=int(steps),
        goal_memory=int(goal_memory))
    name = f"thermal-{dims}d"
    options = dict(metric="w", conditions=(("w", "band"),), reward=built.reward, sink="sink")
    env = GridEnvironment(name, params, thermal_coefficients, live=True, **options)
    if physics == "table":  # the table of every vertex, with the same function
        params = jax.jit(env.tabulate)(params)
        env = GridEnvironment(name, params, thermal_coefficients, live=False, **options)
    env.problem = built
    env.level = level
    return env, params


def _builder(dims: int):
    def build(**overrides):
        return make_thermal(dims, **overrides)

    build.__doc__ = f"make('thermal-{dims}d', ...): :func:`make_thermal` with ``dims={dims}``."
    return build


register("thermal-2d", _builder(2))
register("thermal-3d", _builder(3))
