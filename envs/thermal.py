"""Thermal location for autonomous soaring (Lampton 2009, Ch. X) as a grid learning problem.

The states are positions in an updraft field of Allen's model (:mod:`mgap_jax.envs.updraft`):
``(x, y)`` at a fixed height (2-D) or ``(x, y, z)`` (3-D), in metres (Table XXXVII, limits of
Table XXXVIII). The metric is the vertical velocity ``w`` of the air at a vertex; the goal is
``w`` within ``gr`` of ``wg``, with ``wg`` set from the strongest thermal's peak (Ch. X.C: "the
goal, as determined from the updraft field, is wg = 4 m/s, and the initial range is gr1 = 4 m/s").
The reward (Eq. 10.2, 10.3) is the vertical-velocity gradient inside updrafts and, in the uniform
sink between them, the change of distance to the nearest goal vertex found so far.

Decisions: the 2-D problem flies at 300 m; the field is set by ``field_seed`` (or given centres)
and does not change with the learning seed, so a batch of seeds learns one field; a vertex is in
the sink where the field equals the uniform environment sink (:func:`updraft.in_sink`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from mgap_jax.config import ConfigError, check, from_mapping
from mgap_jax.core.grids import Grid
from mgap_jax.core.problem import Goal, GridProblem, problem_section

from . import updraft

_LIMITS_2D = "a pair [lower, upper] in metres with lower < upper"


def _pair(v) -> bool:
    return len(v) == 2 and v[0] < v[1]


@dataclass(frozen=True)
class ThermalConfig:
    """The ``[problem]`` keys of the thermal problem (units: metres, m/s)."""

    dims: int = field(default=2, metadata=check(lambda v: v in (2, 3), "2 or 3"))
    height: float = field(
        default=300.0, metadata=check(lambda v: v > 0, "a positive flight height in metres")
    )
    x: tuple[float, ...] = field(default=(0.0, 1000.0), metadata=check(_pair, _LIMITS_2D))
    y: tuple[float, ...] = field(default=(0.0, 1000.0), metadata=check(_pair, _LIMITS_2D))
    z: tuple[float, ...] = field(default=(100.0, 1000.0), metadata=check(_pair, _LIMITS_2D))
    spacing: tuple[float, ...] | None = field(
        default=None,
        metadata=check(lambda v: all(h > 0 for h in v), "positive spacings in metres"),
    )
    w_star: float = field(default=2.56, metadata=check(lambda v: v > 0, "a positive w* in m/s"))
    zi: float = field(default=1401.0, metadata=check(lambda v: v > 0, "a positive zi in metres"))
    sink: bool = True
    field_seed: int = field(default=0, metadata=check(lambda v: v >= 0, "an integer >= 0"))
    n_updrafts: int = field(
        default=0, metadata=check(lambda v: v >= 0, "an integer >= 0 (0: Allen's rule)")
    )
    centres: tuple[tuple[float, float], ...] | None = None
    wgain: tuple[float, ...] | None = None
    rgain: tuple[float, ...] | None = None
    goal_value: float | str = field(
        default="peak",
        metadata=check(lambda v: v == "peak" or not isinstance(v, str), 'a number or "peak"'),
    )
    goal_range: float | str = field(
        default="peak",
        metadata=check(
            lambda v: v == "peak" or (not isinstance(v, str) and v > 0),
            'a positive number or "peak" (equal to the goal value)',
        ),
    )
    goal_factor: float | None = field(
        default=0.5, metadata=check(lambda v: 0 < v <= 1, "a goal factor gw in (0, 1]")
    )


class ThermalProblem(GridProblem):
    """Find the centres of the thermals of an updraft field (Ch. X)."""

    name = "thermal"
    figures = ("updraft_field.png",)  # drawn by mgap_jax.report.plots
    reward = "thermal"
    metric_name = "vertical velocity w (m/s)"

    def __init__(self, config: ThermalConfig):
        self.config = config
        axes = (config.x, config.y) if config.dims == 2 else (config.x, config.y, config.z)
        self.state_names = ("x", "y", "z")[: config.dims]
        self.state_units = ("m",) * config.dims
        self.lower = tuple(float(a[0]) for a in axes)
        self.upper = tuple(float(a[1]) for a in axes)
        default_spacing = (50.0, 50.0) if config.dims == 2 else (100.0, 100.0, 100.0)
        spacing = config.spacing if config.spacing is not None else default_spacing
        if len(spacing) != config.dims:
            raise ConfigError(
                f"problem.spacing: expected {config.dims} spacings (one per state), "
                f"got {len(spacing)}"
            )
        self.spacing = tuple(float(h) for h in spacing)
        try:
            Grid.make(self.lower, self.upper, self.spacing)
        except ValueError as error:
            raise ConfigError(f"problem.{error}") from None
        self.field = self._build_field(config)
        peak = self.peak_velocity()
        value = peak if config.goal_value == "peak" else float(config.goal_value)
        goal_range = value if config.goal_range == "peak" else float(config.goal_range)
        if not goal_range > 0:
            raise ConfigError(
                f"problem.goal_range: expected a positive goal range, got {goal_range:g} "
                "(the peak of the field is not positive)"
            )
        self.goal = Goal(value=float(value), range=float(goal_range))
        self.goal_factor = config.goal_factor

    def _build_field(self, config: ThermalConfig) -> updraft.UpdraftField:
        size = dict(x_size=config.x[1] - config.x[0], y_size=config.y[1] - config.y[0])
        common = dict(w_star=config.w_star, zi=config.zi, sink=config.sink, **size)
        try:
            if config.centres is not None:
                built = updraft.given_field(
                    np.asarray(config.centres, dtype=np.float64),
                    wgain=config.wgain, rgain=config.rgain, z_ref=self._reference(config),
                    **common,
                )
            else:
                if config.wgain is not None or config.rgain is not None:
                    raise ConfigError("problem.wgain: gains need given centres (problem.centres)")
                built = updraft.random_field(
                    jax.random.key(config.field_seed),
                    z_ref=self._reference(config),
                    n_updrafts=config.n_updrafts or None,
                    origin=(config.x[0], config.y[0]),
                    **common,
                )
        except ValueError as error:
            if isinstance(error, ConfigError):
                raise
            raise ConfigError(f"problem.{error}") from None
        return built

    @staticmethod
    def _reference(config: ThermalConfig) -> float:
        return config.height if config.dims == 2 else 0.5 * (config.z[0] + config.z[1])

    def heights(self) -> np.ndarray:
        """The heights the problem flies at: the fixed height, or the level-1 z vertices."""
        if self.config.dims == 2:
            return np.array([self.config.height])
        return Grid.make(self.lower, self.upper, self.spacing).axis_values(2)

    def peak_velocity(self) -> float:
        """The strongest thermal's peak ``w`` over the heights flown (m/s)."""
        peaks = [np.asarray(updraft.peak_velocity(self.field, z)) for z in self.heights()]
        return float(np.max(peaks))

    def _points3(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        if self.config.dims == 2:
            height = np.full(points.shape[:-1] + (1,), self.config.height)
            points = np.concatenate([points, height], axis=-1)
        return points

    def features(self, points: np.ndarray) -> dict[str, np.ndarray]:
        xyz = self._points3(points)
        return {
            "metric": np.asarray(updraft.vertical_velocity(self.field, xyz), dtype=np.float64),
            "sink": np.asarray(updraft.in_sink(self.field, xyz), dtype=bool),
        }

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["field"] = {
            "centres": np.asarray(self.field.centres).tolist(),
            "wgain": np.asarray(self.field.wgain).tolist(),
            "rgain": np.asarray(self.field.rgain).tolist(),
            "w_star": self.config.w_star,
            "zi": self.config.zi,
            "sink": self.config.sink,
            "peak_velocity": self.peak_velocity(),
        }
        if self.config.dims == 2:
            out["height"] = self.config.height
        return out

    def thermals_reaching(self, threshold: float) -> np.ndarray:
        """Centres ``(k, 2)`` of the thermals whose peak reaches ``threshold`` at some height."""
        peaks = np.max(
            [np.asarray(updraft.peak_velocity(self.field, z)) for z in self.heights()], axis=0
        )
        return np.asarray(self.field.centres)[peaks >= threshold]


def build(raw: Mapping[str, Any]) -> ThermalProblem:
    """The thermal problem from its ``[problem]`` table."""
    return ThermalProblem(from_mapping(ThermalConfig, problem_section(raw), "problem"))
