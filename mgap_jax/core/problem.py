"""What a grid problem gives the learner: its space, its physics at vertices, its goal and reward.

A problem is a host-side object. The learner asks it for the physics of many vertices at once
(:meth:`GridProblem.features`, one batched call per region) and then learns by table look-up. The
goal of level ``j`` is a band ``|metric - goal_value| <= gr^j`` (or a one-sided limit), with
``gr^{j+1} = gw * gr^j`` where the problem gives a goal factor ``gw`` and ``gf * gr^j`` otherwise
(SPEC 3).
"""

from __future__ import annotations

import math
from abc import ABC, ABCMeta, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mgap_jax.core.qlearning import REWARDS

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


class _Checked(ABCMeta):
    """Checks a grid problem's attributes once it is built (after the outermost ``__init__``,
    whether or not it calls ``super().__init__``)."""

    def __call__(cls, *args, **kwargs):
        problem = super().__call__(*args, **kwargs)
        problem.validate()
        return problem


def _finite_numbers(value) -> bool:
    try:
        numbers = [float(v) for v in value]
    except (TypeError, ValueError):
        return False
    return len(numbers) >= 1 and all(math.isfinite(v) for v in numbers)


class GridProblem(ABC, metaclass=_Checked):
    """Base class of the problems learned on grids (airfoil, wing, thermals).

    Subclasses set the attributes below and implement :meth:`features`. The attributes are
    checked when the problem is built, and again when the driver starts a run
    (:meth:`validate`): a missing or invalid one raises a one-line ``TypeError`` or
    ``ValueError`` naming it, e.g. ``MyProblem.name: expected a non-empty string, got None``.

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

    def validate(self) -> None:
        """Check the attributes the learner relies on.

        Raises:
          TypeError, ValueError: the first attribute that is missing or invalid, in one line
            naming it and what was expected (``Design.reward: expected one of ('sparse',
            'gradient', 'thermal'), got 'smooth'``).
        """
        where = type(self).__name__

        def get(name):
            value = getattr(self, name, None)
            if value is None:
                raise TypeError(f"{where}.{name}: missing (expected {expected[name]}), got None")
            return value

        expected = {
            "name": "a non-empty string",
            "lower": "a list of finite numbers, one per state",
            "upper": "a list of finite numbers, one per state",
            "spacing": "a list of positive numbers, one per state",
            "reward": f"one of {REWARDS}",
            "goal": "a mgap_jax.core.problem.Goal",
            "state_names": "a list of strings, one per state",
            "state_units": "a list of strings, one per state",
        }
        name = getattr(self, "name", None)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{where}.name: expected a non-empty string, got {name!r}")
        bounds = {}
        for key in ("lower", "upper", "spacing"):
            value = get(key)
            if isinstance(value, str) or not _finite_numbers(value):
                raise ValueError(f"{where}.{key}: expected {expected[key]}, got {value!r}")
            bounds[key] = [float(v) for v in value]
        n = len(bounds["lower"])
        for key in ("upper", "spacing"):
            if len(bounds[key]) != n:
                raise ValueError(f"{where}.{key}: expected {n} values (as lower), got "
                                 f"{len(bounds[key])}")
        for i, (lo, hi, h) in enumerate(zip(bounds["lower"], bounds["upper"], bounds["spacing"],
                                            strict=True)):
            if not lo < hi:
                raise ValueError(f"{where}.upper: expected upper > lower on every state, got "
                                 f"{hi:g} <= {lo:g} (state {i})")
            if not h > 0:
                raise ValueError(f"{where}.spacing: expected {expected['spacing']}, got "
                                 f"{h:g} (state {i})")
        for key in ("state_names", "state_units"):
            value = get(key)
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise TypeError(f"{where}.{key}: expected {expected[key]}, got {value!r}")
            if len(value) != n:
                raise ValueError(f"{where}.{key}: expected {n} entries (one per state), got "
                                 f"{len(value)}")
        reward = get("reward")
        if reward not in REWARDS:
            raise ValueError(f"{where}.reward: expected {expected['reward']}, got {reward!r}")
        goal = get("goal")
        if not isinstance(goal, Goal):
            raise TypeError(f"{where}.goal: expected {expected['goal']}, got "
                            f"{type(goal).__name__}")
        factor = getattr(self, "goal_factor", None)
        if factor is not None and (isinstance(factor, bool) or not isinstance(factor, int | float)
                                   or not 0 < factor <= 1):
            raise ValueError(f"{where}.goal_factor: expected None or a number in (0, 1], got "
                             f"{factor!r}")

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
