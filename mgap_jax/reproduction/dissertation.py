"""The dissertation's values beside a run's, for its summary: the ``dissertation`` block a
preset's ``summary.json`` (and a study's ``study.json``) carries. The command passes
:func:`annotate` to :func:`mgap_jax.runs.rundir.save`; the runs layer itself knows nothing of the
dissertation."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mgap_jax.core import grids
from mgap_jax.reproduction import reference
from mgap_jax.runs.records import Result, StudyResult


def annotate(result: Any, summary: Mapping[str, Any]) -> dict[str, Any] | None:
    """``{"dissertation": ...}`` for a preset the dissertation reports on, else None: for a run,
    its counts and regions beside the dissertation's (:func:`reference.compare`) with the spans
    of the pseudo-goals the regions came from; for a study, the dissertation's figures."""
    if isinstance(result, Result):
        comparison = reference.compare(summary)
        if comparison is None:
            return None
        if "regions" in comparison:  # where the regions came from: the pseudo-goals
            comparison["pseudo_goals"] = pseudo_goal_spans(result)
        return {"dissertation": comparison}
    if isinstance(result, StudyResult):
        ref = reference.for_name(result.config.name)
        return {"dissertation": ref} if ref else None
    return None


def pseudo_goal_spans(result: Result) -> dict[str, dict[str, list[list[float]]]]:
    """Per level that was refined, the intervals of each state where its pseudo-goals lie."""
    names = result.problem.get("state_names") or [f"x{i}" for i in range(len(
        result.levels[0].spacing))]
    out = {}
    for level in result.levels[:-1]:
        per_axis: dict[str, list[list[float]]] = {}
        for axis, name in enumerate(names):
            values, mask = [], []
            for region in level.regions:
                points = region.grid.vertices()[:, axis]
                values.extend(points.tolist())
                mask.extend(np.asarray(region.goal).tolist())
            per_axis[name] = grids.spans(values, mask, level.spacing[axis])
        out[str(level.level)] = per_axis
    return out
