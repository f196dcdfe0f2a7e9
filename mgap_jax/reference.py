"""What the dissertation reports for a preset, to show beside a run (SPEC-RESULTS).

``REFERENCES`` maps a preset name to the dissertation's figures for that case: where it comes
from, the Regions Of Interest per level (as ``[[lower, upper], ...]`` per state, in the problem's
units), the state counts, the episodes and a note on why a run of this package may differ.
:func:`compare` lines a run's summary up against them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

_AIRFOIL_NOTE = (
    "The level-1 pseudo-goals are the h = 0.5 vertices with cl within 0.3 +- 0.025. The ridge "
    "cl = 0.3 runs between the camber vertices 2.0 and 2.5 % all along the thickness range, and "
    "at most thicknesses cl at both vertices misses that band by a few thousandths (with 160 "
    "panels, at thickness 12-16.5 %: cl = 0.260-0.274 at camber 2.0 % and 0.325-0.342 at "
    "2.5 %). Whether a thickness column has a pseudo-goal therefore depends on cl to a fraction "
    "of a per cent: where this panel code differs slightly from the dissertation's, columns lose "
    "their pseudo-goals and the level-2 region splits or shrinks along thickness (the spans of "
    "the pseudo-goals are listed above). Along camber, where the ridge is, the regions agree."
)

_AIRFOIL_REGIONS = {
    2: [[[10.0, 18.0], [2.0, 3.0]]],
    3: [[[10.0, 18.0], [2.1, 2.5]]],
}

REFERENCES: dict[str, dict[str, Any]] = {
    "airfoil-aag-pc": {
        "source": "Ch. VIII.3 (Table XXVI, Fig. 48); SPEC-RESULTS Ch. VIII, AAG + PC",
        "regions": _AIRFOIL_REGIONS,
        "states_multi": 8129,
        "states_single": 100651,
        "episodes_used": 10800,
        "episodes_allowed": 15000,
        "note": _AIRFOIL_NOTE,
    },
    "airfoil": None,  # filled below: the alias of airfoil-aag-pc
    "airfoil-aag": {
        "source": "Ch. VIII.2 (Table XXVIII); SPEC-RESULTS Ch. VIII, AAG kept knowledge, gradient",
        "regions": _AIRFOIL_REGIONS,
        "states_multi": 8881,
        "states_single": 100651,
        "pairs_multi": 35524,
        "pairs_single": 402604,
        "episodes_allowed": 15000,
        "final_success": 0.99,
        "note": _AIRFOIL_NOTE,
    },
    "airfoil-mgap": {
        "source": "Ch. VIII.4 (Table XXX); SPEC-RESULTS Ch. VIII, MGAP",
        "regions": _AIRFOIL_REGIONS,
        "states_single": 100651,
        "episodes_used": 8600,
        "episodes_allowed": 15000,
        "stored_numbers": 1635,
        "note": _AIRFOIL_NOTE,
    },
    "airfoil-aag-restart": {
        "source": "Ch. VIII.2.a; SPEC-RESULTS Ch. VIII, AAG restarted per level, sparse reward",
        "episodes_allowed": 90000,
        "outcome": "fails: the agent gets stuck in regions without a goal",
    },
    "airfoil-q-cl": {
        "source": "Ch. VIII.1.a case 1 (Tables XVI-XVIII, Fig. 28-31)",
        "vertices": 4131,
        "outcome": "90 % success by 1600 episodes, about 100 % by 2600",
    },
    "airfoil-q-cd": {
        "source": "Ch. VIII.1.a case 2 (Table XVI, Fig. 32-35)",
        "vertices": 4131,
        "outcome": "90 % success by 600 episodes, about 100 % by 2000; a narrower goal region",
    },
    "airfoil-q-cm": {
        "source": "Ch. VIII.1.a case 3 (Table XVI, Fig. 36-39)",
        "vertices": 4131,
        "outcome": "90 % by 1400 episodes, about 100 % by 1600; two small goal regions",
    },
    "airfoil-spacing": {
        "source": "Ch. VIII.1.b (Tables XIX, XX, Fig. 40-44)",
        "non_goal_states": {"h = 0.10": 3379, "h = 0.25": 530, "h = 0.50": 153,
                            "h = 1.00": 45},
        "outcome": "annealed epsilon best: 96-100 % success within 200 (h = 1) to 800 "
                   "(h = 0.1) episodes",
    },
    "airfoil-4d": {
        "source": "Ch. VIII.1.c (Tables XXI-XXV, Fig. 45-47)",
        "episodes_allowed": 10000,
        "outcome": "92-96 % success for the four goals (evaluated with 5 % random actions); the "
                   "series meets every goal within a few decisions",
    },
    "thermal-2d": {
        "source": "Ch. X.C.1 (one thermal, AAG + PC); SPEC-RESULTS Ch. X",
        "regions": {2: [[[0.0, 200.0], [500.0, 700.0]]], 3: [[[40.0, 140.0], [540.0, 640.0]]]},
        "states_multi": 2539,
        "states_single": 251001,
        "episodes_used": 1600,
        "episodes_allowed": 15000,
    },
}
REFERENCES["airfoil"] = REFERENCES["airfoil-aag-pc"]

_COUNTS = ("states_multi", "states_single", "pairs_multi", "pairs_single", "episodes_used",
           "episodes_allowed", "final_success", "stored_numbers", "vertices")


def for_name(name: str) -> dict[str, Any] | None:
    """The dissertation's figures for the preset ``name`` (``None`` when it has none)."""
    return REFERENCES.get(name)


def _box_text(box: Sequence[Sequence[float]]) -> str:
    return " x ".join(f"{lo:g}-{hi:g}" for lo, hi in box)


def compare(summary: Mapping[str, Any]) -> dict[str, Any] | None:
    """The run's regions and counts beside the dissertation's, for ``summary.json``."""
    ref = for_name(summary.get("name", ""))
    if ref is None:
        return None
    source = summary.get("median", {})
    out: dict[str, Any] = {"source": ref["source"]}
    for key in _COUNTS:
        if key in ref:
            ours = source.get(key, summary.get(key))
            out[key] = {"dissertation": ref[key], "this_run": ours}
    if "regions" in ref:
        levels = {}
        for level in summary.get("levels", []):
            number = level["level"]
            if number < 2:
                continue
            ours = [[[lo, hi] for lo, hi in zip(r["lower"], r["upper"], strict=True)]
                    for r in level["rois"]]
            levels[str(number)] = {"dissertation": ref["regions"].get(number, []),
                                   "this_run": ours}
        for number, boxes in ref["regions"].items():
            levels.setdefault(str(number), {"dissertation": boxes, "this_run": []})
        out["regions"] = levels
    for key in ("outcome", "note"):
        if key in ref:
            out[key] = ref[key]
    return out


def markdown_lines(comparison: Mapping[str, Any] | None, units: Sequence[str] = ()) -> list[str]:
    """The report's "Against the dissertation" section."""
    if not comparison:
        return []
    lines = ["## Against the dissertation", "", f"Source: {comparison['source']}.", ""]
    unit = f" ({' x '.join(units)})" if units else ""
    if "regions" in comparison:
        lines += [f"| level | dissertation's regions{unit} | this run's regions |",
                  "|---|---|---|"]
        for number, entry in sorted(comparison["regions"].items()):
            theirs = "; ".join(_box_text(b) for b in entry["dissertation"]) or "-"
            ours = "; ".join(_box_text(b) for b in entry["this_run"]) or "none"
            lines.append(f"| {number} | {theirs} | {ours} |")
        lines.append("")
    counted = [k for k in _COUNTS if k in comparison]
    if counted:
        lines += ["| figure | dissertation | this run (median) |", "|---|---|---|"]
        for key in counted:
            ours = comparison[key]["this_run"]
            lines.append(f"| {key.replace('_', ' ')} | {comparison[key]['dissertation']:g} | "
                         f"{'-' if ours is None else format(ours, 'g')} |")
        lines.append("")
    for level, spans in sorted(comparison.get("pseudo_goals", {}).items()):
        text = "; ".join(f"{name} {', '.join(f'{lo:g}-{hi:g}' for lo, hi in intervals)}"
                         for name, intervals in spans.items())
        lines.append(f"- level-{level} pseudo-goals lie at {text}")
    if comparison.get("pseudo_goals"):
        lines.append("")
    if "outcome" in comparison:
        lines += [f"The dissertation: {comparison['outcome']}.", ""]
    if "note" in comparison:
        lines += [comparison["note"], ""]
    return lines


def spans(values: Sequence[float], mask: Sequence[bool], step: float) -> list[list[float]]:
    """The runs of grid ``values`` (spacing ``step``) where ``mask`` holds, as intervals."""
    chosen = sorted({round(float(v), 9) for v, m in zip(values, mask, strict=True) if m})
    out: list[list[float]] = []
    for v in chosen:
        if out and v - out[-1][1] <= step * (1 + 1e-6):
            out[-1][1] = v
        else:
            out.append([v, v])
    return out
