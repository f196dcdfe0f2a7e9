"""The morphing airfoil (Ch. VIII) and the morphing wing (Ch. IX) as gymnax-compatible
environments: ``airfoil`` and ``wing`` (:mod:`env_grid`).

The problems are the presets' (``airfoil``: thickness and camber at alpha = 0, p = 0.4, goal
``cl = 0.3 +- 0.025``, gf = 0.2; ``wing-aag-pc``: span, root chord, tip chord and sweep, goal
``CL_CD = max +- 6``, gf = 0.5), learned on one level's grid: by default the airfoil's finest
level (spacing 0.5 x 0.2^2 = 0.02: 401 x 251 vertices) and the wing's level 1 (its preset grid,
8 x 5 x 4 x 6 vertices: a finer wing table takes the panel method minutes to hours). The goal is
the conjunction of the problem's conditions at the level's goal range, the reward the
problem's (gradient, Eq. 8.11, or sparse, Table XIV).

``physics="table"`` (the default) reads the coefficients from the problem's table of every
vertex (:meth:`table.TableProblem.coefficients`, cached on disk); ``physics="live"`` runs the
panel method inside the step, batched over the environments of a vmap (one call of
:func:`panel2d.coefficients` or :func:`panel3d.coefficients` for the whole batch,
:func:`jax.custom_batching.custom_vmap`). The numbers are the same to the solvers' round-off
(the table's refinement / GMRES against the live direct / GMRES solves).

The parameters' physics (:class:`AirfoilPhysics`, :class:`WingPhysics`) holds the fixed shape
parameters as leaves (a state's entry is unused: the grid gives it); the panel counts are
static.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core.grids import Grid

from . import airfoil, panel2d, panel3d, wing
from .env_grid import GridEnvironment, GridEnvParams, checked_level, max_steps_default
from .env_thermal import load_preset
from .environment import register

__all__ = ["AirfoilPhysics", "WingPhysics", "airfoil_coefficients", "make_airfoil",
           "make_wing", "wing_coefficients"]

_F = jnp.float32
#: Sections per compiled chunk of the live airfoil (the panel method's default).
AIRFOIL_CHUNK = 128
#: Wings per compiled chunk of the live wing.
WING_CHUNK = 32


@dataclass(frozen=True)
class AirfoilPhysics:
    """The NACA 4-digit section's fixed parameters (a pytree).

    Attributes
    ----------
    thickness, camber : jax.Array
        % chord.
    location : jax.Array
        Location of maximum camber, x/c.
    alpha : jax.Array
        Angle of attack, deg.
    states : tuple of str
        Which of them the grid's axes are (static).
    n_panels : int
        Panels (static).
    closed_te : bool
        The closed trailing-edge thickness form (static).
    """

    thickness: jax.Array
    camber: jax.Array
    location: jax.Array
    alpha: jax.Array
    states: tuple[str, ...] = ("thickness", "camber")
    n_panels: int = 160
    closed_te: bool = False


jax.tree_util.register_dataclass(
    AirfoilPhysics, data_fields=["thickness", "camber", "location", "alpha"],
    meta_fields=["states", "n_panels", "closed_te"])


@dataclass(frozen=True)
class WingPhysics:
    """The wing's fixed parameters (a pytree).

    Attributes
    ----------
    span, root_chord, tip_chord : jax.Array
        m.
    sweep : jax.Array
        Leading-edge sweep, deg.
    root, tip : jax.Array
        ``(3,)`` the sections: thickness % chord, camber % chord, location x/c.
    dihedral, twist, alpha : jax.Array
        deg.
    states : tuple of str
        Which of the planform parameters the grid's axes are (static).
    n_chord, n_span : int
        The panel mesh (static).
    """

    span: jax.Array
    root_chord: jax.Array
    tip_chord: jax.Array
    sweep: jax.Array
    root: jax.Array
    tip: jax.Array
    dihedral: jax.Array
    twist: jax.Array
    alpha: jax.Array
    states: tuple[str, ...] = wing.STATES
    n_chord: int = 20
    n_span: int = 10


jax.tree_util.register_dataclass(
    WingPhysics,
    data_fields=["span", "root_chord", "tip_chord", "sweep", "root", "tip", "dihedral", "twist",
                 "alpha"],
    meta_fields=["states", "n_chord", "n_span"])


def _shape_parameters(points, physics, names) -> dict[str, jax.Array]:
    """Every parameter of ``names`` at points ``(B, N)``: a state's from the points, the others
    the physics' fixed values broadcast."""
    points = jnp.asarray(points, _F)
    batch = points.shape[:-1]
    return {s: (points[..., physics.states.index(s)] if s in physics.states
                else jnp.broadcast_to(jnp.asarray(getattr(physics, s), _F), batch))
            for s in names}


def airfoil_coefficients(points, physics: AirfoilPhysics) -> dict[str, jax.Array]:
    """``{cl, cd, cm_le, cm_c4}`` ``(B,)`` at points ``(B, N)``: the panel method, direct
    solves, traceable."""
    p = _shape_parameters(points, physics, airfoil.STATES)
    result = panel2d.coefficients(p["thickness"], p["camber"], p["location"], p["alpha"],
                                  n_panels=physics.n_panels, closed_te=physics.closed_te,
                                  with_cp=False, check=False, solver="direct",
                                  chunk=AIRFOIL_CHUNK)
    return {k: getattr(result, k) for k in airfoil.COEFFICIENTS}


def wing_coefficients(points, physics: WingPhysics) -> dict[str, jax.Array]:
    """``{CL, CDi, CD_pressure, CL_CD, Cm}`` ``(B,)`` at points ``(B, N)``: the 3-D panel
    method (GMRES, direct where it does not settle), traceable."""
    p = _shape_parameters(points, physics, wing.STATES)
    batch = points.shape[:-1]
    root = [jnp.broadcast_to(physics.root[..., k], batch) for k in range(3)]
    tip = [jnp.broadcast_to(physics.tip[..., k], batch) for k in range(3)]
    result = panel3d.coefficients(
        p["span"], p["root_chord"], p["tip_chord"], p["sweep"], root=tuple(root),
        tip=tuple(tip), dihedral_deg=jnp.broadcast_to(physics.dihedral, batch),
        twist_deg=jnp.broadcast_to(physics.twist, batch),
        alpha_deg=jnp.broadcast_to(physics.alpha, batch), n_chord=physics.n_chord,
        n_span=physics.n_span, check=False, chunk=WING_CHUNK)
    return {k: jnp.reshape(getattr(result, k), batch) for k in wing.COEFFICIENTS}


def batched_over_vmap(coefficients):
    """``coefficients`` of one point ``(N,)``, which under :func:`jax.vmap` is one call of
    ``coefficients`` on the whole batch (the panel method's chunks) instead of the vmap of a
    one-section solve."""

    @jax.custom_batching.custom_vmap
    def one(point, physics):
        return {k: v[0] for k, v in coefficients(point[None], physics).items()}

    @one.def_vmap
    def rule(axis_size, in_batched, point, physics):
        point_batched, physics_batched = in_batched
        point = point if point_batched else jnp.broadcast_to(point, (axis_size,) + point.shape)
        if not any(jax.tree_util.tree_leaves(physics_batched)):
            out = coefficients(point, physics)
        else:  # per-environment physics: broadcast its unbatched leaves
            physics = jax.tree_util.tree_map(
                lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)),
                physics, physics_batched)
            out = coefficients(point, physics)
        return out, {k: True for k in out}

    return one


def _grid_params(problem, config, level, physics, max_steps, boundary_reward, goal_reward):
    """The :class:`GridEnvParams` of a table problem at ``level`` (no table yet)."""
    gf = config.aag.gf
    spacing = tuple(h * gf ** (level - 1) for h in problem.spacing)
    grid = Grid.make(problem.lower, problem.upper, spacing)
    goal_range = problem.goal_range(level, gf)
    scale = goal_range / problem.goal.range if problem.goal.kind == "band" else 1.0
    values = [c.value for c in problem.conditions]
    ranges = [c.range * scale if c.kind == "band" else 0.0 for c in problem.conditions]
    learning = config.learning
    steps = max_steps or learning.max_steps or max_steps_default(grid.shape)
    params = GridEnvParams(
        physics=physics, lower=jnp.asarray(grid.lower, _F), spacing=jnp.asarray(grid.spacing, _F),
        goal_values=jnp.asarray(values, _F), goal_ranges=jnp.asarray(ranges, _F),
        boundary_reward=jnp.asarray(learning.boundary_reward if boundary_reward is None
                                    else boundary_reward, _F),
        goal_reward=jnp.asarray(learning.goal_reward if goal_reward is None else goal_reward,
                                _F),
        sink_scale=jnp.asarray(problem.sink_scale(level, gf), _F), table=None,
        shape=tuple(int(n) for n in grid.shape), max_steps=int(steps), goal_memory=0)
    return params, grid


def _environment(name, problem, params, grid, coefficients, physics_mode):
    conditions = tuple((c.coefficient, c.kind) for c in problem.conditions)
    options = dict(metric=problem.metric_name, conditions=conditions, reward=problem.reward,
                   point_coefficients=batched_over_vmap(coefficients))
    if physics_mode == "table":
        probe = GridEnvironment(name, params, coefficients, live=True, **options)  # checks grid
        table = problem.coefficients(grid.vertices())  # the problem's cached table
        params = dataclasses.replace(params, table=probe.table_of(
            {k: np.asarray(v, np.float32) for k, v in table.items()}, params))
    env = GridEnvironment(name, params, coefficients, live=physics_mode == "live",
                          compact_resets=True, **options)
    env.problem = problem
    return env, params


def _check(physics: str) -> None:
    if physics not in ("live", "table"):
        raise ValueError(f'physics: expected "live" or "table", got {physics!r}')


def make_airfoil(physics: str = "table", level: int | None = None,
                 max_steps: int | None = None, boundary_reward: float | None = None,
                 goal_reward: float | None = None, preset: str = "airfoil", **problem):
    """``make("airfoil", ...)``.

    Parameters
    ----------
    physics : str
        ``"table"`` (the problem's cached table of every vertex) or ``"live"`` (the panel method
        inside the step).
    level : int, optional
        The AAG level (1 the coarsest); default the preset's finest (``aag.levels``).
    max_steps, boundary_reward, goal_reward
        As :func:`env_thermal.make_thermal`.
    preset : str
        The preset to start from.
    **problem
        ``[problem]`` keys of :class:`airfoil.AirfoilConfig` (``states``, ``spacing``,
        ``lower``, ``upper``, ``alpha``, ``goal``, ``n_panels``, ``reward``, ...).
    """
    _check(physics)
    config = load_preset(preset)
    built = airfoil.build({**config.problem, **problem})
    level = config.aag.levels if level is None else checked_level(level, config.aag.levels)
    c = built.config
    phys = AirfoilPhysics(thickness=jnp.asarray(c.thickness, _F),
                          camber=jnp.asarray(c.camber, _F),
                          location=jnp.asarray(c.location, _F), alpha=jnp.asarray(c.alpha, _F),
                          states=tuple(c.states), n_panels=int(c.n_panels),
                          closed_te=bool(c.closed_te))
    params, grid = _grid_params(built, config, level, phys, max_steps, boundary_reward,
                                goal_reward)
    env, params = _environment("airfoil", built, params, grid, airfoil_coefficients, physics)
    env.level = level
    return env, params


def make_wing(physics: str = "table", level: int = 1, max_steps: int | None = None,
              boundary_reward: float | None = None, goal_reward: float | None = None,
              preset: str = "wing-aag-pc", **problem):
    """``make("wing", ...)``: as :func:`make_airfoil`, on the wing preset, level 1 by default
    (its table is the problem's level-1 table, computed once and cached on disk); ``problem``
    keys of :class:`wing.WingConfig` (``states``, ``spacing``, ``lower``, ``upper``,
    ``n_chord``, ``n_span``, ``alpha``, ``goal``, ...), e.g. a smaller grid
    ``lower=[8, 2, 0.5, 0], upper=[10, 3, 1, 10]``."""
    _check(physics)
    config = load_preset(preset)
    built = wing.build({**config.problem, **problem})
    c = built.config
    phys = WingPhysics(span=jnp.asarray(c.span, _F), root_chord=jnp.asarray(c.root_chord, _F),
                       tip_chord=jnp.asarray(c.tip_chord, _F), sweep=jnp.asarray(c.sweep, _F),
                       root=jnp.asarray(c.root, _F), tip=jnp.asarray(c.tip, _F),
                       dihedral=jnp.asarray(c.dihedral, _F), twist=jnp.asarray(c.twist, _F),
                       alpha=jnp.asarray(c.alpha, _F), states=tuple(c.states),
                       n_chord=int(built.n_chord), n_span=int(built.n_span))
    level = checked_level(level, config.aag.levels)
    params, grid = _grid_params(built, config, level, phys, max_steps, boundary_reward,
                                goal_reward)
    env, params = _environment("wing", built, params, grid, wing_coefficients, physics)
    env.level = level
    return env, params


register("airfoil", make_airfoil)
register("wing", make_wing)
