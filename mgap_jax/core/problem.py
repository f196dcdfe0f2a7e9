"""What a grid problem gives the learner: its space, its physics at vertices, its goal and reward.

A problem is a host-side object. The learner asks it for the physics of many vertices at once
(:meth:`GridProblem.features`, one batched call per region) and then learns by table look-up. The
goal of level ``j`` is a band ``|metric - goal_value| <= gr^j`` (or a one-sided limit), with
``gr^{j+1} = gw * gr^j`` where the problem gives a goal factor ``gw`` and ``gf * gr^j`` otherwise
(SPEC 3).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

GOAL_KINDS = ("band", "at_least", "at_most")


@dataclass(frozen=True)
class Goal:
    """The goal on the metric: ``kind`` band (``|c - value| <= range``), at_least or at_most."""

    value: float
    range: float
    kind: str = "band"

    def __post_init__(self) -> None:
        if self.kind not in GOAL_KINDS:
            raise ValueError(f"goal.kind: expected one of {GOAL_KINDS}, got {self.kind!r}")
        if self.kind == "band" and not self.range > 0:
            raise ValueError(f"goal_range: expected a positive goal range, got {self.range}")

    def satisfied(self, metric: np.ndarray, goal_range: float) -> np.ndarray:
        metric = np.asarray(metric)
        if self.kind == "band":
            return np.abs(metric - self.value) <= goal_range
        if self.kind == "at_least":
            return metric >= self.value
        return metric <= self.value


class GridProblem(ABC):
    """Base class of the problems learned on grids (airfoil, wing, thermals).

    Subclasses set the attributes below and implement :meth:`features`.

    Attributes:
      name: problem name (``"thermal"``).
      state_names, state_units: one per state variable.
      lower, upper: the state space limits.
      spacing: the level-1 spacing ``h^1``.
      reward: the reward kind of :mod:`mgap_jax.core.qlearning`.
      goal: the :class:`Goal` of level 1.
      goal_factor: ``gw``, or ``None`` to shrink the goal range by ``gf``.
    """

    name: str
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    spacing: tuple[float, ...]
    reward: str
    goal: Goal
    goal_factor: float | None = None

    @property
    def ndim(self) -> int:
        return len(self.lower)

    @abstractmethod
    def features(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """The physics at ``points`` ``(n, N)``: ``metric`` ``(n,)`` and, where the reward uses it,
        ``sink`` ``(n,)`` bool (no metric gradient there)."""

    def goal_mask(self, features: Mapping[str, np.ndarray], goal_range: float) -> np.ndarray:
        """Which points are pseudo-goals at the level whose goal range is ``goal_range``, from
        their :meth:`features`. By default the metric satisfies :attr:`goal`; a problem whose
        goal is a conjunction of conditions on several quantities overrides this."""
        return self.goal.satisfied(features["metric"], goal_range)

    def goal_range(self, level: int, gf: float) -> float:
        """``gr^level`` (levels count from 1)."""
        factor = self.goal_factor if self.goal_factor is not None else gf
        return self.goal.range * factor ** (level - 1)

    def sink_scale(self, level: int, gf: float) -> float:
        """Scale of the proximity reward of Eq. 10.2, ``0.001 / gf^m`` with ``m`` the level."""
        return 0.001 / gf**level

    def describe(self) -> dict[str, Any]:
        """Facts about the problem instance for ``summary.json`` (JSON-ready)."""
        return {
            "name": self.name,
            "state_names": list(self.state_names),
            "state_units": list(self.state_units),
            "lower": list(self.lower),
            "upper": list(self.upper),
            "spacing": list(self.spacing),
            "goal": {"value": self.goal.value, "range": self.goal.range, "kind": self.goal.kind},
            "goal_factor": self.goal_factor,
            "reward": self.reward,
        }

    #: The problem's own figures (file names), drawn after the generic ones by the report layer
    #: (:data:`mgap_jax.report.plots.PROBLEM_FIGURES` holds their drawers); none by default.
    figures: tuple[str, ...] = ()


def problem_section(raw: Mapping[str, Any]) -> dict[str, Any]:
    """The ``[problem]`` table without its ``name`` key."""
    return {k: v for k, v in raw.items() if k != "name"}
