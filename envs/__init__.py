"""Environments of mgap-jax: the physics models and the learning problems built on them.

Installed as ``mgap_jax.envs`` (``mgap_jax/envs`` links to the top-level ``envs/``) so that a
user's own ``envs`` package cannot collide with it, and importable under that name only.
``PROBLEMS`` maps a problem name (the ``[problem] name`` of a configuration) to the function that
builds it from its configuration table. ``make(name, **overrides)`` gives a gymnax-compatible
environment of a problem and its parameters (:mod:`environment`), for the names in
``ENVIRONMENTS``.
"""

from collections.abc import Callable, Mapping
from typing import Any

if __name__ != "mgap_jax.envs":  # e.g. `import envs` from the repository's root directory
    raise ImportError("the environments are the package mgap_jax.envs (envs/ is its source): "
                      "import mgap_jax.envs, not envs, so that each module exists once")

# the env_* modules register the environments of make() as they load
from . import airfoil, env_morphing, env_pendulum, env_thermal, pendulum, thermal, wing  # noqa: E402
from .environment import ENVIRONMENTS, Box, Discrete, Environment, make  # noqa: E402

PROBLEMS: dict[str, Callable[[Mapping[str, Any]], Any]] = {
    "airfoil": airfoil.build,
    "pendulum": pendulum.build,
    "thermal": thermal.build,
    "wing": wing.build,
}

DESCRIPTIONS = {
    "airfoil": "the morphing airfoil: NACA 4-digit shape to meet lift/drag/moment goals (Ch. VIII)",
    "pendulum": "the inverted pendulum on a cart: quantized Q-learning of a balancing "
    "controller (Ch. VII)",
    "thermal": "thermal location for autonomous soaring in Allen's updraft field (Ch. X)",
    "wing": "the morphing wing: span, chords and sweep for the best lift-to-drag ratio (Ch. IX)",
}

__all__ = ["DESCRIPTIONS", "ENVIRONMENTS", "PROBLEMS", "Box", "Discrete", "Environment",
           "env_morphing", "env_pendulum", "env_thermal", "make"]
