"""The inverted pendulum on a cart (Ch. VII, Case 1) as a gymnax-compatible environment.

A wrapper of :func:`pendulum.reset` and :func:`pendulum.step`: the discrete action ``a`` is the
force ``forces[a]`` (N) held for one decision interval; the observation is the physical state
``(x, x_d, theta, theta_d)`` (m, m/s, rad, rad/s); the reward is Table VII's (+1 within
``goal_angle``, 0 up to ``fall_angle``, -1 beyond); an episode ends when ``|theta| > fall_angle``
or after ``max_steps`` decisions; it starts with the cart at rest, ``theta`` uniform in
``|theta| <= fall_angle`` and ``theta_d`` uniform in ``|theta_d| <= start_theta_dot``.

The default forces are the Case-1 preset's (``pendulum-q``: +-15 N); ``level=2`` or ``3`` takes
the forces of that level of the Case-2 preset (``pendulum-aag``, Table XI: +-5 N, +-1 N), and
``forces=(...)`` any set.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import pendulum
from .environment import Box, Discrete, Environment, register

__all__ = ["PendulumEnv", "PendulumEnvParams", "make_pendulum"]


@dataclass(frozen=True)
class PendulumEnvParams:
    """The pendulum environment's parameters (a pytree).

    Attributes
    ----------
    physics : pendulum.PendulumParams
        The cart-pole (masses, length, gravity, interval, angles; ``substeps`` and ``max_steps``
        static).
    forces : jax.Array
        ``(num_actions,)`` the force of each action, N.
    """

    physics: pendulum.PendulumParams
    forces: jax.Array


jax.tree_util.register_dataclass(PendulumEnvParams, data_fields=["physics", "forces"],
                                 meta_fields=[])


class PendulumEnv(Environment):
    """Case 1 of Ch. VII (module docstring)."""

    name = "pendulum"

    deterministic = True  # the key only draws the resets

    def __init__(self, params: PendulumEnvParams):
        self._params = params

    @property
    def default_params(self) -> PendulumEnvParams:
        return self._params

    def reset_env(self, key, params: PendulumEnvParams):
        return pendulum.reset(key, params.physics)

    def step_env(self, key, state, action, params: PendulumEnvParams):
        force = params.forces[action]
        return pendulum.step(key, state, force, params.physics)

    def action_space(self, params=None) -> Discrete:
        params = self._params if params is None else params
        return Discrete(params.forces.shape[-1])

    def observation_space(self, params=None) -> Box:
        """``x`` and the rates unbounded; ``|theta| <= fall_angle`` (an observation past it ends
        the episode and is replaced by the reset's)."""
        params = self._params if params is None else params
        fall = float(jnp.max(params.physics.fall_angle))
        return Box([-math.inf, -math.inf, -fall, -math.inf], [math.inf, math.inf, fall, math.inf],
                   (4,))


#: The forces (N) of each level of the pendulum presets (Table XI; level 1 is Case 1's).
LEVEL_FORCES = {1: (-15.0, 15.0), 2: (-5.0, 5.0), 3: (-1.0, 1.0)}


def make_pendulum(level: int = 1, forces=None, **physics) -> tuple[PendulumEnv, PendulumEnvParams]:
    """``make("pendulum", ...)``.

    Parameters
    ----------
    level : int
        Which level's forces of Table XI (1: +-15 N, Case 1's; 2: +-5 N; 3: +-1 N).
    forces : sequence of float, optional
        The forces (N) of the actions instead.
    **physics
        Fields of :class:`pendulum.PendulumParams` (``cart_mass``, ``pole_mass``, ``length``,
        ``gravity``, ``dt``, ``fall_angle``, ``goal_angle``, ``start_theta_dot`` in SI units and
        radians; ``substeps``, ``max_steps``).
    """
    if forces is None:
        if level not in LEVEL_FORCES:
            raise ValueError(f"level: expected one of {sorted(LEVEL_FORCES)}, got {level!r}")
        forces = LEVEL_FORCES[level]
    names = {f.name for f in dataclasses.fields(pendulum.PendulumParams)}
    unknown = sorted(set(physics) - names)
    if unknown:
        raise ValueError(f"pendulum: unknown settings {unknown} (expected level, forces or "
                         f"{', '.join(sorted(names))})")
    floats = {k: (v if k in ("substeps", "max_steps") else jnp.float32(v))
              for k, v in physics.items()}
    base = pendulum.PendulumParams()
    defaults = {f: jnp.float32(getattr(base, f)) for f in names
                if f not in ("substeps", "max_steps")}
    params = PendulumEnvParams(physics=pendulum.PendulumParams(**{**defaults, **floats}),
                               forces=jnp.asarray(forces, jnp.float32))
    if params.forces.ndim != 1 or params.forces.shape[0] < 1:
        raise ValueError(f"forces: expected a non-empty list of forces, got {forces!r}")
    return PendulumEnv(params), params


register("pendulum", make_pendulum)
