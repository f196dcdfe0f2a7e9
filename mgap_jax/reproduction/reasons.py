"""The likely reasons for a verdict other than ``within``, in words, with what was measured.

:data:`REASONS` is a fixed vocabulary: a case's check names its keys (``Check.reason``, ``"a+b"``
for two), and each text is filled in with figures measured in the case (:func:`case_facts`;
"(not measured)" where a run lacks one), so a reason says what this run found rather than a
general excuse. A GA choice gets one more reason by what the seeds did (:func:`agreement_reason`):
chance only where they disagree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mgap_jax.reproduction.cases import Case, Check
from mgap_jax.reproduction.figure_text import format_figure, median_text, span_text
from mgap_jax.reproduction.reference import REFERENCES
from mgap_jax.reproduction.rules import choices, family_of

REASONS: dict[str, str] = {
    "exploration": "The dissertation does not give the exploration schedule of these runs; the "
                   "preset's ({epsilon}, a decision) sets how fast success rises: here every "
                   "region of level 1 first reached 90 % success after {episodes_to_90} "
                   "episodes (median), and PC stops a level at the first pause where both of "
                   "its criteria hold.",
    "goal-region": "The goal region is {goal_fraction} of the level-1 vertices here against "
                   "{goal_fraction_there} in the dissertation (Table XX's non-goal count, "
                   "3379 of 4131 at h = 0.1): cl >= 0.4 at alpha = 2 deg holds here wherever "
                   "the camber exceeds about 1.3 %, as thin-airfoil theory has it. With a larger "
                   "goal region the episodes are shorter and success comes sooner.",
    "pc-stop": "PC stops a level at the first pause where both criteria hold (SPEC 5): level 1 "
               "stopped here after {episodes_level1} episodes (median) at {success_level1} "
               "success; the dissertation's level 1 kept changing its policy by more than 5 % "
               "until its budget.",
    "thermal-field": "The field is built from the dissertation's thermal positions ({thermals});"
                     " their strengths and radii are not given (the preset says what was "
                     "chosen), so which thermals pass the goal threshold and how the regions "
                     "group follow that choice: {rois} here.",
    "one-thermal": "The single thermal is placed where the dissertation's regions lie "
                   "({thermals}) with a gain chosen for it (its draw is not given): "
                   "{pseudo_goals_level1} level-1 pseudo-goals here, and the regions and state "
                   "counts follow from that placement.",
    "allowed-sum": "The dissertation's total of episodes allowed is not the sum of its own "
                   "per-level allowances (5000 per region); the package allows 5000 per region "
                   "learned: {episodes_allowed} here (median).",
    "drag": "The panel method is inviscid: its pressure drag over the level-1 vertices is "
            "{cd_range}, so cd <= 0.003 holds everywhere and the goal region is case 1's "
            "(SPEC-ENVS 6.2; the dissertation's drag model is not given).",
    "moment": "cm_le over the level-1 vertices is {cm_range}, so cm_le <= 0.87 holds everywhere:"
              " one goal region, not two (the dissertation's moment reference is not given).",
    "panel-code": "The level-1 pseudo-goals depend on cl to a fraction of a per cent (SPEC-ENVS "
                  "6.2): {pseudo_goals_level1} here, and the cl = 0.3 ridge at a camber of "
                  "{ridge_camber} (median over the thickness columns); where this panel code "
                  "differs slightly from the dissertation's, the level-2 region splits or "
                  "shrinks along thickness ({rois}), and the counts follow.",
    "ga-chance": "The seeds disagree ({choice_agreement}): several genomes fit about equally "
                 "well, and which the GA meets first varies with the draw.",
    "ga-ranked": "Every seed chose the same ({choice_agreement}): the fitness ({fitness_kind}) "
                 "ranks that genome first on this data; the difference is the fitness's "
                 "ranking, not chance.",
    "ga-exact": "Exact data: several genomes fit to round-off (our median fitness "
                "{fitness_median}), and Eq. 4.8 cannot tell them apart.",
    "ga-overfit": "The fitness is the mean squared error alone (Eq. 4.8, no size penalty): on "
                  "noisy data the largest bases also fit part of the noise and score best (our "
                  "median fitness {fitness_median}).",
    "ga-choice": "The GA chooses from the learned action values with the {fitness_kind} "
                 "fitness, and those values differ between runs and from the dissertation's.",
    "printed": "The printed fitness is far below the variance of the added N(0, 0.001) noise "
               "(1e-6), which no fit can beat without following the noise: our median is "
               "{fitness_median}.",
    "storage-count": "The package counts what a fit stores (its weights or knot values and its "
                     "bounding box; an RBF's uniform grid of centres follows from the box, and a "
                     "polynomial has none), per region of every level, plus two numbers per "
                     "corrected vertex and the pairs of any table kept: the final level here "
                     "holds {stored_breakdown}; the dissertation counts the weights and each "
                     "distinct centre once (Tables XXXI, XLIII, XLVIII).",
    "gene-cap": "The second gene is capped at {max_gene} here (this preset's cap, for time; the "
                "dissertation's genes reach 14, Table LV): the approximated policy is coarser.",
    "wing-count": "The finest full grid the parameters give has {states_single} vertices here; "
                  "Table XXXV's 69,615 is a finest span spacing of 0.5 m (SPEC-ENVS 6.3).",
    "wing-model": "The dissertation's wing model is not given beyond the method (SPEC-ENVS "
                  "6.3): {pseudo_goals_level1} level-1 vertices within gr of (CL/CD)max here, "
                  "and the regions, counts and episodes follow.",
    "wing-grid": "Table XXXIV's level-1 spacings give 960 level-1 vertices, more than the 927 "
                 "states Table XXXV counts over all three levels: the dissertation's grid was "
                 "not Table XXXIV's; {states_multi} states here on that grid.",
    "pendulum": "The pendulum's exploration schedule (epsilon 1 -> 0 over 4000 episodes) and "
                "its episode starts are decisions (README): after 5 s theta spans "
                "{theta_range} here (medians over the seeds).",
    "greedy-mc": "The Monte Carlo here takes {random_actions} of its decisions at random; the "
                 "dissertation evaluated with 5 % random actions.",
    "aag-final": "Final success {final_success} here. At every level a quarter to a third of the "
                 "thickness columns have no pseudo-goal (cl changes by more per camber step "
                 "than the width of the goal band); there the agent must move along "
                 "thickness, where the gradient reward (Eq. 8.11) pays about 7e-5 per step, "
                 "and every failing rollout ends in a two-vertex cycle beside the band (none "
                 "at a region's edge or the step limit; 8 seeds, all starts enumerated). With "
                 "alpha = 0.01 over 5000 episodes level 3 keeps about 90 % of the greedy "
                 "actions carried over from level 2, so near-tied actions flip between pauses "
                 "(level-3 success peaks near 99 %, 80 % at the end); with alpha = 0.5, or "
                 "without carry-over, level 3 reaches 100 %. The rest is the problem with this "
                 "panel code: on level 2 even the optimal gamma = 0.7 policy parks the 10 % "
                 "thickness column at (10.0, 2.4 %), where cl = 0.30503 misses the +-0.005 "
                 "band by 3e-5, which caps the final success at 94 %; gamma = 0.95 with alpha "
                 "= 0.5 gives the dissertation's > 99 % (median 100 %).",
    "restart": "With 30000 episodes per level the restarted levels learn here (final success "
               "{final_success}); the dissertation found stuck regions (Fig. 48), for reasons "
               "it does not analyse beyond the reward.",
}

class Facts(dict):
    """The measured facts a reason quotes; a fact the run lacks reads "(not measured)"."""

    def __missing__(self, key: str) -> str:
        return "(not measured)"


def case_facts(case: Case, record: Mapping[str, Any] | None,
               figures: Mapping[str, list]) -> Facts:
    """The figures measured in the case that :data:`REASONS` quote, as text."""
    facts = Facts()
    if record is None:
        return facts
    summary, extra = record["summary"], record.get("extra", {})
    settings = extra.get("settings", {})

    def put(key, value):
        if value is not None:
            facts[key] = value

    put("goal_fraction", median_text(figures.get("goal_fraction")
                                     or figures.get("goal_fraction[h = 0.10]"), "success"))
    entry = REFERENCES.get(case.reference_key) or {}
    if "goal_fraction" in entry:
        put("goal_fraction_there", format_figure(entry["goal_fraction"], "success"))
    put("episodes_to_90", median_text(figures.get("episodes_to_90_level1")))
    put("episodes_level1", median_text(figures.get("episodes_level1")))
    put("success_level1", median_text(figures.get("success_level1"), "success"))
    put("episodes_allowed", median_text(figures.get("episodes_allowed")))
    put("pseudo_goals_level1", median_text(figures.get("pseudo_goals_level1")))
    put("states_multi", median_text(figures.get("states_multi")))
    put("states_single", median_text(figures.get("states_single")))
    put("final_success", median_text(figures.get("final_success"), "success"))
    put("fitness_median", median_text(figures.get("fitness"), "fitness"))
    put("cd_range", span_text(extra.get("cd_range"), 2))
    put("cm_range", span_text(extra.get("cm_range"), 2))
    if extra.get("ridge_camber") is not None:
        facts["ridge_camber"] = f"{extra['ridge_camber']:.2f} %"
    rois = [f"level {j}: {figures[f'rois_level{j}'][0]}" for j in (2, 3)
            if figures.get(f"rois_level{j}")]
    if rois:
        facts["rois"] = "regions per level " + ", ".join(rois)
    field = (summary.get("problem_details") or {}).get("field")
    if field and field.get("centres"):
        facts["thermals"] = f"{len(field['centres'])} thermal(s) at " + "; ".join(
            f"({x:.0f}, {y:.0f}) m" for x, y, *_ in field["centres"])
    if "random_actions" in settings:
        facts["random_actions"] = f"{100 * settings['random_actions']:.0f} %"
    if "max_gene" in settings:
        facts["max_gene"] = str(settings["max_gene"])
    if "epsilon" in settings:
        facts["epsilon"] = settings["epsilon"]
    kind = settings.get("ga_fitness") or (record["summary"].get("runs") or [{}])[0].get(
        "fitness_kind")
    put("fitness_kind", f'"{kind}"' if kind else None)
    low, high = figures.get("theta_min_after_5s"), figures.get("theta_max_after_5s")
    if low and high:
        facts["theta_range"] = f"{median_text(low)} to {median_text(high)} deg"
    runs = summary.get("runs") or []
    levels = [r.get("levels") or [] for r in runs]
    if levels and levels[0] and "stored_numbers" in levels[0][-1]:
        last = [lv[-1] for lv in levels if lv]
        stored = np.median([lv["stored_numbers"] for lv in last])
        corrections = np.median([lv.get("corrections", 0) for lv in last])
        kept = np.median([sum(bool(k) for k in np.ravel(lv.get("kept_tables", [])))
                          for lv in last])
        facts["stored_breakdown"] = (f"{stored:.0f} numbers (median), with {corrections:.0f} "
                                     f"corrected vertices and {kept:.0f} kept tables")
    return facts


def agreement_reason(check: Check, values: Sequence[Any]) -> str | None:
    """A GA choice's reason: chance only where the seeds disagree."""
    if check.rule not in ("genome", "family"):
        return None
    chosen = choices(values)
    if check.rule == "family":
        chosen = [family_of(g) for g in chosen]
    if not chosen:
        return None
    return "ga-ranked" if len(set(chosen)) == 1 else "ga-chance"


def reason_keys(reason: str | None) -> list[str]:
    """The :data:`REASONS` keys of a check's reason (``"drag+goal-region"``: two)."""
    return reason.split("+") if reason else []


def reason_text(keys: str | None, facts: Mapping[str, str]) -> str:
    """The reasons ``keys`` (``"a+b"``) in words, filled in with the case's ``facts``."""
    return " ".join(REASONS[k].format_map(facts) for k in reason_keys(keys))
