"""The morphing wing (Lampton 2009, Ch. IX) as a grid learning problem.

The states are any subset of the four planform parameters of Table XXXII, in metres and degrees:
``span`` (tip to tip), ``root_chord``, ``tip_chord`` and the leading-edge ``sweep``, within the
limits of Table XXXIII; the others are held at fixed values, as are the sections (NACA 2412 at
root and tip), the dihedral, the twist and the angle of attack (3 deg; SPEC-ENVS 6.3). The
physics at a vertex is the wing's lift, drag and moment from the batched 3-D source-doublet panel
method of :mod:`mgap_jax.envs.panel3d`: ``CL``, the induced drag ``CDi`` from the Trefftz plane,
the pressure-integrated ``CD_pressure``, ``CL_CD = CL / CDi`` (the learning metric of Ch. IX)
and ``Cm``.

Goals are conditions on those coefficients, as for the airfoil (:func:`table.parse_condition`):
``"CL_CD = max +- 6"`` (the default, Table XXXIV: the best lift-to-drag ratio of the level-1
table with ``gr1 = 6``), ``"CL >= 0.3"``, ``"CL_CD = 60 +- 2"``, and a list of them is their
conjunction. ``max`` and ``min`` are resolved once, against the level-1 table; the goal value
then stays fixed while the range shrinks level by level (``gr^{j+1} = gf gr^j``).

A level's table is one batched panel-method call over its vertices, cached on disk under
``$XDG_CACHE_HOME/mgap-jax/wing`` (default ``~/.cache``) keyed by the points, the fixed
parameters and the mesh, so that a rerun does not recompute it (``cache = false`` turns this
off).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from mgap_jax.config import ConfigError, check, from_mapping
from mgap_jax.core.problem import problem_section

from . import panel3d, wingmesh
from .table import TableProblem

STATES = ("span", "root_chord", "tip_chord", "sweep")
UNITS = {"span": "m", "root_chord": "m", "tip_chord": "m", "sweep": "deg"}
# Table XXXIII: the limits of the state variables.
LIMITS = {"span": (5.0, 12.0), "root_chord": (2.0, 4.0), "tip_chord": (0.5, 2.0),
          "sweep": (0.0, 25.0)}
COEFFICIENTS = ("CL", "CDi", "CD_pressure", "CL_CD", "Cm")
#: The panel method's default mesh: panels per surface chordwise, strips on the half span.
DEFAULT_MESH = (20, 10)
#: The finest mesh a config takes: twice the finest of the convergence study
#: (benchmarks/panel3d_convergence.py, 80 x 40); the smallest is :func:`wingmesh.validate`'s.
MAX_MESH = (160, 80)
_CACHE_VERSION = 2  # bump when the panel method's numbers change


def _states_ok(v) -> bool:
    return len(v) >= 1 and len(set(v)) == len(v) and all(s in STATES for s in v)


@dataclass(frozen=True)
class WingConfig:
    """The ``[problem]`` keys of the wing problem (units: metres and degrees; sections as
    ``[thickness % chord, camber % chord, location of maximum camber x/c]``)."""

    states: tuple[str, ...] = field(
        default=STATES,
        metadata=check(_states_ok, f"distinct state names out of {', '.join(STATES)}"),
    )
    spacing: tuple[float, ...] = field(
        default=(1.0, 0.5, 0.5, 5.0),
        metadata=check(lambda v: all(h > 0 for h in v), "positive spacings"),
    )
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    span: float = 10.0
    root_chord: float = 3.0
    tip_chord: float = 1.0
    sweep: float = 10.0
    root: tuple[float, ...] = (12.0, 2.0, 0.4)  # checked by wingmesh.validate
    tip: tuple[float, ...] = (12.0, 2.0, 0.4)
    dihedral: float = field(
        default=0.0, metadata=check(lambda v: -30 <= v <= 30, "a dihedral in -30..30 deg")
    )
    twist: float = field(
        default=0.0, metadata=check(lambda v: -15 <= v <= 15, "a twist in -15..15 deg")
    )
    alpha: float = field(
        default=3.0, metadata=check(lambda v: -10 <= v <= 10, "an angle of attack in -10..10 deg")
    )
    goal: tuple[str, ...] = ("CL_CD = max +- 6",)
    goal_factor: float | None = field(
        default=None, metadata=check(lambda v: 0 < v <= 1, "a goal factor gw in (0, 1]")
    )
    reward: str = field(
        default="gradient",
        metadata=check(lambda v: v in ("gradient", "sparse"), '"gradient" or "sparse"'),
    )
    n_chord: int | None = field(
        default=None, metadata=check(lambda v: v is None or v <= MAX_MESH[0],
                                     f"at most {MAX_MESH[0]} panels per surface")
    )
    n_span: int | None = field(
        default=None, metadata=check(lambda v: v is None or v <= MAX_MESH[1],
                                     f"at most {MAX_MESH[1]} strips on the half span")
    )
    cache: bool = True


class WingProblem(TableProblem):
    """Morph a wing's planform until its lift-to-drag ratio meets the goal (Ch. IX)."""

    name = "wing"
    figures = ("wing_episode.png",)  # drawn by mgap_jax.report.plots
    STATES, UNITS, LIMITS, LIMITS_TABLE = STATES, UNITS, LIMITS, "Table XXXIII"
    COEFFICIENTS, EXAMPLE = COEFFICIENTS, "CL_CD"
    CACHE, CACHE_VERSION = "wing", _CACHE_VERSION

    def __init__(self, config: WingConfig):
        lower, upper = self._states(config)
        self.n_chord = config.n_chord if config.n_chord is not None else DEFAULT_MESH[0]
        self.n_span = config.n_span if config.n_span is not None else DEFAULT_MESH[1]
        try:
            wingmesh.validate(config.span, config.root_chord, config.tip_chord, config.sweep,
                              root=tuple(config.root), tip=tuple(config.tip),
                              dihedral_deg=config.dihedral, twist_deg=config.twist,
                              n_chord=self.n_chord, n_span=self.n_span)
        except ValueError as error:
            raise ConfigError(f"problem.{error}") from None
        self._goals(self._level1(lower, upper))

    # ------------------------------------------------------------------ physics

    def _compute(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """CL, CDi, CD_pressure, CL_CD and Cm at ``points``."""
        p = self.parameters(points)
        c = self.config
        result = panel3d.coefficients(
            p["span"], p["root_chord"], p["tip_chord"], p["sweep"],
            root=tuple(c.root), tip=tuple(c.tip), dihedral_deg=c.dihedral, twist_deg=c.twist,
            alpha_deg=c.alpha, n_chord=self.n_chord, n_span=self.n_span,
        )
        return {k: np.asarray(getattr(result, k), np.float64).reshape(-1)
                for k in COEFFICIENTS}

    def _memory(self, n_points: int) -> tuple[float, str, str]:
        itemsize = 8 if jax.config.jax_enable_x64 else 4  # the table's dtype follows JAX's
        estimate = panel3d.memory_bytes(self.n_chord, self.n_span, n_points, itemsize=itemsize,
                                        devices=len(jax.local_devices()))
        # the key that makes the mesh large: the one furthest above its default
        key = ("problem.n_span" if self.n_span * DEFAULT_MESH[0] > self.n_chord * DEFAULT_MESH[1]
               else "problem.n_chord")
        return (estimate, key,
                f"the panel method's table of {n_points} wings of "
                f"{self.n_chord} x {self.n_span} panels")

    def _nonfinite_allowed(self, table: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {"CL_CD": np.asarray(table["CDi"]) == 0}  # CL / CDi: 0/0 or x/0

    def _cache_key(self) -> tuple:
        c = self.config
        return (self.state_names,
                [[getattr(c, s) for s in STATES if s not in self.state_names], list(c.root),
                 list(c.tip), c.dihedral, c.twist, c.alpha, self.n_chord, self.n_span])

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        c = self.config
        out["sections"] = {"root": list(c.root), "tip": list(c.tip)}
        out.update(dihedral=c.dihedral, twist=c.twist, alpha=c.alpha,
                   mesh={"n_chord": self.n_chord, "n_span": self.n_span,
                         "panels_half_span": 2 * self.n_chord * self.n_span})
        return out


def planform(span: float, root_chord: float, tip_chord: float, sweep: float) -> np.ndarray:
    """The outline of the full planform, ``(7, 2)`` points ``(y, x)`` from the right tip's
    leading edge round to it again (x downstream from the root's leading edge, metres)."""
    half = 0.5 * span
    offset = half * np.tan(np.radians(sweep))
    return np.array([[half, offset], [0.0, 0.0], [-half, offset], [-half, offset + tip_chord],
                     [0.0, root_chord], [half, offset + tip_chord], [half, offset]])


def build(raw: Mapping[str, Any]) -> WingProblem:
    """The wing problem from its ``[problem]`` table."""
    return WingProblem(from_mapping(WingConfig, problem_section(raw), "problem"))
