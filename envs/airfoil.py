"""The morphing airfoil (Lampton 2009, Ch. VIII) as a grid learning problem.

The states are any subset of the four shape parameters of a NACA 4-digit section and its
incidence, in the dissertation's units: ``thickness`` and ``camber`` in % chord, ``location`` of
maximum camber as a fraction of chord, ``alpha`` in degrees (Tables XIII and XV); the others are
held at fixed values. The physics at a vertex is the section's lift, drag and moment coefficients
from the batched doublet panel method of :mod:`mgap_jax.envs.panel2d` (chord 1 m, 160 panels by
default).

Goals are conditions on the coefficients, written as in Table XVI: ``"cl >= 0.4"``,
``"cd <= 0.003"``, ``"cl = 0.3 +- 0.025"``, and a list of them is their conjunction. The first
condition is the *primary* one: its coefficient is the metric of the gradient reward (Eq. 8.11)
and its range shrinks with the level (``gr^{j+1} = gw gr^j``, or ``gf gr^j`` without a goal
factor, SPEC 3); every band condition shrinks by the same factor.

A level's coefficient table is computed once for all its vertices (one batched call) and cached
on disk under ``$XDG_CACHE_HOME/mgap-jax/airfoil`` (default ``~/.cache``), keyed by the points,
the fixed parameters, the panel count and the trailing edge, so that a rerun does not recompute
it (``cache = false`` turns this off). The goal's conditions, the table and its verified cache
are those of :class:`table.TableProblem`, which the wing shares; a discarded cache entry warns
with one :class:`CacheWarning` naming the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from mgap_jax.config import check, from_mapping
from mgap_jax.core.problem import problem_section

from . import panel2d, table
from .table import CacheWarning, Condition, TableProblem

__all__ = [
    "COEFFICIENTS",
    "LIMITS",
    "STATES",
    "UNITS",
    "AirfoilConfig",
    "AirfoilProblem",
    "CacheWarning",
    "Condition",
    "build",
    "parse_condition",
]

STATES = ("thickness", "camber", "location", "alpha")
UNITS = {"thickness": "% chord", "camber": "% chord", "location": "x/c", "alpha": "deg"}
# Table XV: the limits of the state variables.
LIMITS = {"thickness": (10.0, 18.0), "camber": (0.0, 5.0), "location": (0.2, 0.8),
          "alpha": (-5.0, 5.0)}
COEFFICIENTS = ("cl", "cd", "cm_le", "cm_c4")
_CACHE_VERSION = 2  # bump when the panel method's numbers change (2: panel2d one-RHS solve)


def parse_condition(text: str, key: str = "problem.goal",
                    coefficients: tuple[str, ...] = COEFFICIENTS,
                    example: str = "cl") -> Condition:
    """A goal condition on the airfoil's coefficients: :func:`table.parse_condition` with the
    airfoil's names as the defaults (``"cl >= 0.4"``, ``"cd <= 0.003"``, ``"cl = 0.3 +-
    0.025"``, ``"cl = max +- 0.01"``)."""
    return table.parse_condition(text, key, coefficients, example)


def _states_ok(v) -> bool:
    return len(v) >= 1 and len(set(v)) == len(v) and all(s in STATES for s in v)


@dataclass(frozen=True)
class AirfoilConfig:
    """The ``[problem]`` keys of the airfoil problem (units: % chord, x/c, degrees)."""

    states: tuple[str, ...] = field(
        default=("thickness", "camber"),
        metadata=check(_states_ok, f"distinct state names out of {', '.join(STATES)}"),
    )
    spacing: tuple[float, ...] = field(
        default=(0.5, 0.5), metadata=check(lambda v: all(h > 0 for h in v), "positive spacings")
    )
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    thickness: float = 12.0
    camber: float = 2.0
    location: float = 0.4
    alpha: float = 0.0
    goal: tuple[str, ...] = ("cl = 0.3 +- 0.025",)
    goal_factor: float | None = field(
        default=None, metadata=check(lambda v: 0 < v <= 1, "a goal factor gw in (0, 1]")
    )
    reward: str = field(
        default="gradient",
        metadata=check(lambda v: v in ("gradient", "sparse"), '"gradient" or "sparse"'),
    )
    n_panels: int = field(
        default=160, metadata=check(lambda v: 20 <= v <= 2000, "an integer in 20..2000")
    )
    closed_te: bool = False
    cache: bool = True


class AirfoilProblem(TableProblem):
    """Morph a NACA 4-digit section until its coefficients meet the goal (Ch. VIII)."""

    name = "airfoil"
    figures = ("airfoil_episode.png",)  # drawn by mgap_jax.report.plots
    STATES, UNITS, LIMITS, LIMITS_TABLE = STATES, UNITS, LIMITS, "Table XV"
    COEFFICIENTS, EXAMPLE = COEFFICIENTS, "cl"
    CACHE, CACHE_VERSION = "airfoil", _CACHE_VERSION

    def __init__(self, config: AirfoilConfig):
        lower, upper = self._states(config)
        self._goals(self._level1(lower, upper))

    def _compute(self, points: np.ndarray) -> dict[str, np.ndarray]:
        p = self.parameters(points)
        result = panel2d.coefficients(
            p["thickness"], p["camber"], p["location"], p["alpha"],
            n_panels=self.config.n_panels, closed_te=self.config.closed_te, with_cp=False,
        )
        return {k: np.asarray(_field(result, k), np.float64) for k in COEFFICIENTS}

    def _memory(self, n_points: int) -> tuple[float, str, str]:
        itemsize = 8 if jax.config.jax_enable_x64 else 4  # the table's dtype follows JAX's
        estimate = panel2d.memory_bytes(self.config.n_panels, n_points, itemsize=itemsize,
                                        devices=len(jax.local_devices()))
        return (estimate, "problem.n_panels",
                f"the panel method's table of {n_points} sections of "
                f"{self.config.n_panels} panels")

    def _cache_key(self) -> tuple:
        return (self.state_names, self.config.n_panels, self.config.closed_te,
                [getattr(self.config, s) for s in STATES if s not in self.state_names])

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["n_panels"] = self.config.n_panels
        out["trailing_edge"] = "closed" if self.config.closed_te else "open"
        return out


def _field(result, name: str):
    return result[name] if isinstance(result, Mapping) else getattr(result, name)


def build(raw: Mapping[str, Any]) -> AirfoilProblem:
    """The airfoil problem from its ``[problem]`` table."""
    return AirfoilProblem(from_mapping(AirfoilConfig, problem_section(raw), "problem"))
