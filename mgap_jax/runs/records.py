"""What runs produce, as plain data: the result of each kind of run.

Every result class names its ``kind``, the field :mod:`mgap_jax.runs.rundir` writes into the run
directory and reads back to choose how to load it, and which the report layer
(:mod:`mgap_jax.report`) uses to choose its figures and report:

- ``"mgap"``: :class:`Result`, a grid run of MGAP (Q-learning, AAG, PC, GA) over a batch of seeds;
- ``"study"``: :class:`StudyResult`, variants of one problem learned side by side;
- ``"sweep"``: :class:`SweepResult`, the runs of a sweep over configuration values;
- ``"dynamic"``: :class:`DynamicResult`, a quantized problem's (the pendulum's) run.

This module is a leaf: it imports the configuration and the grid types and nothing that runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from mgap_jax.config import Config
from mgap_jax.core import quantized
from mgap_jax.core.grids import Grid
from mgap_jax.core.problem import GridProblem


@dataclass
class RegionRecord:
    """One region of one level, with per-run arrays (leading axis: runs).

    Attributes:
      level: the level, from 1 (coarsest).
      index: the region's number within its level.
      parent: the index of the parent region in the previous level (``None`` on level 1).
      grid: the region's grid.
      goal: ``(V,)`` bool, the level's pseudo-goals in this region.
      q: ``(B, V, 2N)`` action values at the end of the level.
      visits: ``(B, V)`` visits per vertex.
      episodes: ``(B,)`` episodes learned.
      success: ``(B,)`` last Monte-Carlo success.
      policy_change: ``(B,)`` last policy change.
      stopped_by: one ``"criteria"`` or ``"budget"`` per run.
      history_episodes: ``(P, B)`` episodes at each pause (``-1`` after the run stopped).
      history_success, history_policy_change: ``(P, B)`` at each pause (NaN after stopping).
      max_steps: the step limit of an episode and a rollout here.
      q_approx: ``(B, V, 2N)`` the action values the final controller uses with the GA on:
        the fits', with the table's greedy action kept where theirs differs (corrections) or
        the table where the region kept it.
      q_fits: ``(B, V, 2N)`` the GA's fits alone at the vertices.
    """

    level: int
    index: int
    parent: int | None
    grid: Grid
    goal: np.ndarray
    q: np.ndarray
    visits: np.ndarray
    episodes: np.ndarray
    success: np.ndarray
    policy_change: np.ndarray
    stopped_by: list[str]
    history_episodes: np.ndarray
    history_success: np.ndarray
    history_policy_change: np.ndarray
    max_steps: int
    q_approx: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    q_fits: np.ndarray | None = None  # (B, V, 2N) the GA's fits alone (no kept tables)
    q_snapshots: np.ndarray | None = None  # (S, B, V, 2N) at ``snapshot_episodes``
    snapshot_episodes: tuple[int, ...] = ()


@dataclass
class LevelRecord:
    """One level: its regions and, with the GA on, the approximations it ended with
    (:class:`mgap_jax.core.ga_policy.LevelFit`)."""

    level: int
    spacing: tuple[float, ...]
    goal_range: float
    regions: list[RegionRecord]
    approximation: Any = None


@dataclass
class Result:
    """A finished run (a batch of seeds)."""

    kind: ClassVar[str] = "mgap"

    config: Config
    problem: dict[str, Any]
    seeds: list[int]
    levels: list[LevelRecord]
    final_success: np.ndarray
    wall_seconds: float
    components: list[str]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def regions(self) -> list[RegionRecord]:
        return [region for level in self.levels for region in level.regions]

    @property
    def n_runs(self) -> int:
        return len(self.seeds)


@dataclass
class Variant:
    name: str
    changes: dict[str, Any]


@dataclass
class StudyResult:
    """A finished study: one record per problem variant, its runs ordered learning x seed."""

    kind: ClassVar[str] = "study"

    config: Config
    seeds: list[int]
    problem_variants: list[Variant]
    learning_variants: list[Variant]
    problems: list[GridProblem]
    records: list[RegionRecord]
    features: list[dict[str, np.ndarray]]
    series: list[dict[str, Any]] = field(default_factory=list)
    wall_seconds: float = 0.0

    @property
    def n_seeds(self) -> int:
        return len(self.seeds)

    def runs_of(self, learning: int) -> slice:
        return slice(learning * self.n_seeds, (learning + 1) * self.n_seeds)


@dataclass
class SweepResult:
    """A finished sweep: one row per run (grid point x seed), the level-1 curves per point."""

    kind: ClassVar[str] = "sweep"

    config: Config
    grid: dict[str, list[Any]]
    seeds: list[int]
    rows: list[dict[str, Any]]
    groups: int
    wall_seconds: float = 0.0
    curves: dict[int, dict[str, list]] = field(default_factory=dict)


@dataclass
class DynamicResult:
    """A quantized problem's finished batch: the configuration, the learned levels and the
    simulations."""

    kind: ClassVar[str] = "quantized"

    config: Config
    problem: quantized.QuantizedProblem
    learned: quantized.QuantizedResult
    simulations: dict[float, quantized.Trajectory] = field(default_factory=dict)
    wall_seconds: float = 0.0

    @property
    def seeds(self) -> list[int]:
        return list(self.learned.seeds)


@dataclass
class SavedStudy:
    """A study read back from its directory: its summary (``study.json``) and arrays, which is
    what its figures are drawn from."""

    kind: ClassVar[str] = "study"

    config: Config
    summary: dict[str, Any]
    arrays: dict[str, np.ndarray]
