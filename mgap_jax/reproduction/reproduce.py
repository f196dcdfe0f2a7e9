"""Reproduce the dissertation: every case of Ch. IV and VII-X, several seeds, one report.

``mgap reproduce [all|ch4|ch7|ch8|ch9|ch10] --seeds N --out DIR [--quick]`` runs the cases of
:data:`CASES` for the chapters asked, each as one batch of ``N`` seeds (the presets' learning runs,
studies and pendulum runs through :mod:`mgap_jax.runs.driver`, :mod:`mgap_jax.runs.study` and
:mod:`mgap_jax.runs.dynamic`; the Ch. IV illustrations through :mod:`mgap_jax.core.approximation`),
and
writes a report that lines every figure of ``SPEC-RESULTS.md`` (:data:`SPEC_ROWS`) up against
the dissertation's value (:data:`mgap_jax.reproduction.reference.REFERENCES`, the one place its
numbers are
kept): the median and range over the seeds and a verdict by the rules of :data:`RULES`, with the
likely reason (:data:`REASONS`) where the cause of a difference is known.

The directory:

=======================  =========================================================================
``reproduce.json``        what was asked (chapters, seeds, ``--quick``) and the machine; a rerun
                          with other arguments into the same directory is refused
``cases/NAME/``           one finished case: its run, study or fit directory (``summary.json`` or
                          ``study.json``, the arrays, the figures, ``report.md``) and
                          ``case.json`` (the record the report is made from). It is written into a
                          temporary directory and renamed into place, so a case is there whole or
                          not at all; a rerun skips it
``report.md``             the summary table, the SPEC-RESULTS rows, per case its figures beside
                          the dissertation's with the verdicts, and the run's figures
``report.json``           the same, machine-readable
=======================  =========================================================================

A case that fails is reported with its error and the others go on; a rerun tries it again. The
physics tables come from the problems' on-disk caches (the airfoil's and the wing's coefficient
tables) and the compiled programs from the command's compilation cache, so a rerun computes
neither again. ``--quick`` runs two seeds with reduced budgets (:func:`case_config`): a smoke test
of the whole chain, whose verdicts are not a reproduction.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax import runtime
from mgap_jax.reproduction import reference, verdicts
from mgap_jax.reproduction.reference import SPEC_ROWS, SpecRow  # noqa: F401  (the rows, kept in reference)
from mgap_jax.runs.results import dumps_json

CHAPTERS = ("ch4", "ch7", "ch8", "ch9", "ch10")
CHAPTER_TITLES = {
    "ch4": "Ch. IV: the GA's function approximation",
    "ch7": "Ch. VII: the inverted pendulum",
    "ch8": "Ch. VIII: the morphing airfoil",
    "ch9": "Ch. IX: the morphing wing",
    "ch10": "Ch. X: thermal location",
}
DEFAULT_SEEDS = 8
QUICK_SEEDS = 2
# --quick: the budget per level and region, and the GA's caps on the second gene and on the
# basis functions (the GA's compilation dominates a quick run; these keep it short)
QUICK_EPISODES = 600
QUICK_MAX_GENE = 3
QUICK_MAX_BASIS = 100
VERSION = 1

# ----------------------------------------------------------------------------- SPEC-RESULTS rows


# ----------------------------------------------------------------------------- verdict rules

RULES: dict[str, str] = verdicts.rules()  # name -> the rule in words (each rule's docstring)
VERDICTS = verdicts.VERDICTS

# The likely causes of a verdict other than within: a fixed vocabulary, each text filled in with
# figures measured in the case (:func:`case_facts`; "(not measured)" where a run lacks one).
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

# ----------------------------------------------------------------------------- the case table


@dataclass(frozen=True)
class Check:
    """One figure of a case beside the dissertation's.

    Attributes:
      figure: the measured figure (a key of :func:`measure`'s result).
      label: the figure in words.
      rule: a key of :data:`RULES`.
      ref: where the dissertation's value is: a key of the case's reference entry, indexed as
        ``"episodes_per_level[1]"`` or ``"non_goal_states[h = 0.10]"``; ``None`` for a
        qualitative figure (then ``claim`` says it).
      claim: the dissertation's figure in words (in place of a number, or beside it).
      param: the rule's threshold (regions: the tolerance; met: the decisions allowed).
      reason: a key of :data:`REASONS`, the likely cause when the verdict is not ``within``.
      row: the SPEC-RESULTS row it answers (default: the case's first row).
    """

    figure: str
    label: str
    rule: str
    ref: str | None = None
    claim: str | None = None
    param: float | None = None
    reason: str | None = None
    row: str | None = None


@dataclass(frozen=True)
class Comparable:
    """A condition for a better figure to mean a better method: the measured ``figure``'s median
    within ``tolerance`` of the dissertation's ``ref`` (a fraction of it where ``relative``, else
    in the figure's units; ``percent``: the figure is a fraction, shown in per cent)."""

    figure: str
    ref: str
    label: str
    tolerance: float
    relative: bool = False
    percent: bool = False


_STATES_COMPARABLE = Comparable("states_multi", "states_multi", "multi-resolution states", 0.10,
                                relative=True)
_GOAL_COMPARABLE = Comparable("goal_fraction", "goal_fraction",
                              "goal fraction of the level-1 vertices", 0.05, percent=True)


@dataclass(frozen=True)
class Case:
    """One case of the reproduction.

    Attributes:
      name: the case's name (its directory under ``cases/``; a preset case has its preset's).
      chapter: one of :data:`CHAPTERS`.
      title: the case in words.
      rows: the SPEC-RESULTS rows it answers (empty for presets the dissertation reports no
        figures of, run for completeness).
      checks: its figures.
      preset: the preset it runs (``None`` for a Ch. IV data set).
      data, noise: the Ch. IV data set (``"quadratic"`` or ``"rosenbrock"``) and its noise sd.
      comparable: the conditions under which its figures can be better than the dissertation's
        (besides the state count, checked wherever both are known); where one fails, a better
        figure is judged ``not comparable``.
    """

    name: str
    chapter: str
    title: str
    rows: tuple[str, ...]
    checks: tuple[Check, ...]
    preset: str | None = None
    data: str | None = None
    noise: float = 0.0
    comparable: tuple[Comparable, ...] = ()

    @property
    def reference_key(self) -> str:
        return self.preset or self.name

    @property
    def kind(self) -> str:
        return "fit" if self.preset is None else "preset"


def _ga_case(name: str, data: str, noise: float, row: str, genome_reason: str,
             fitness_reason: str | None = None) -> Case:
    what = "2x^2 + x - 3 on 101 points in [0, 10]" if data == "quadratic" else (
        "Rosenbrock's function on 41 x 41 points in [-2, 2]^2")
    noisy = f", N(0, {noise:g}) noise" if noise else ", exact"
    return Case(
        name=name, chapter="ch4", title=f"GA basis choice: {what}{noisy}", data=data, noise=noise,
        rows=(row, "ch4/generations"),
        checks=(
            Check("genome", "bit string", "genome", ref="genome", reason=genome_reason),
            Check("fitness", "fitness (MSE)", "fitness", ref="fitness", reason=fitness_reason),
            Check("generations", "generations", "count", ref="generations",
                  row="ch4/generations"),
        ),
    )


def _totals(used: bool = True, allowed_reason: str | None = None,
            reduction: bool = True, reason: str | None = "exploration") -> tuple[Check, ...]:
    out = []
    if used:
        out.append(Check("episodes_used", "episodes used", "fewer", ref="episodes_used",
                         reason=reason))
    out.append(Check("episodes_allowed", "episodes allowed", "count", ref="episodes_allowed",
                     reason=allowed_reason))
    if reduction:
        both = "+".join(r for r in (allowed_reason, reason) if r) or None
        out.append(Check("episode_reduction", "reduction against the episodes allowed", "more",
                         ref="episode_reduction", reason=both))
    return tuple(out)


def _states(reason: str | None, single: bool = True, pairs: bool = False,
            single_reason: str | None = None) -> tuple[Check, ...]:
    out = [Check("states_multi", "multi-resolution states", "count", ref="states_multi",
                 reason=reason)]
    if single:
        out.append(Check("states_single", "single-resolution states", "count",
                         ref="states_single", reason=single_reason))
    if pairs:
        out.append(Check("pairs_multi", "multi-resolution state-action pairs", "count",
                         ref="pairs_multi", reason=reason))
        if single:
            out.append(Check("pairs_single", "single-resolution state-action pairs", "count",
                             ref="pairs_single", reason=single_reason))
    return tuple(out)


def _per_level(levels: Sequence[int], reason: str | None, what: str = "episodes_level",
               ref: str = "episodes_per_level", label: str = "level {j} episodes",
               rule: str = "fewer", row: str | None = None) -> tuple[Check, ...]:
    return tuple(Check(f"{what}{j}", label.format(j=j), rule, ref=f"{ref}[{j - 1}]",
                       reason=reason, row=row) for j in levels)


def _regions(cells: Mapping[int, float], reason: str, row: str | None = None):
    """Region checks per level, each with the cell size of the coarser level (its spacing)."""
    return tuple(Check(f"regions_level{j}", f"level {j} regions", "regions", ref=f"regions[{j}]",
                       param=cell, reason=reason, row=row) for j, cell in cells.items())


def _ridge(row: str = "ch8/ridge") -> Check:
    return Check("ridge_camber", "camber of the cl = 0.3 ridge at level 1, median over thickness "
                 "(% chord)", "near", ref="ridge_camber", param=0.1, reason="panel-code",
                 row=row)


def _approximated(ref: str = "final_success_approximation", row: str | None = None) -> Check:
    return Check("final_success_approximation", "final success of the approximated controller",
                 "success", ref=ref, reason="ga-choice", row=row)


def _storage(final: bool, row: str | None, reduction: bool = True) -> tuple[Check, ...]:
    out = []
    if final:
        out.append(Check("stored_final", "stored numbers of the final approximation", "fewer",
                         ref="stored_numbers", reason="storage-count", row=row))
    if reduction:
        out.append(Check("stored_reduction", "final level's storage against the pairs", "more",
                         ref="stored_reduction", reason="storage-count", row=row))
    out += [Check("stored_total", "stored numbers, all levels", "fewer",
                  ref="stored_numbers_all_levels", reason="storage-count", row=row),
            Check("stored_reduction_all", "storage of all levels against the pairs", "more",
                  ref="stored_reduction_all_levels", reason="storage-count", row=row)]
    return tuple(out)


def _q_airfoil(name: str, row: str, reason: str | None, regions: bool = False) -> Case:
    reason = "+".join(r for r in (reason, "goal-region") if r)
    checks = [
        Check("vertices", "vertices at h = 0.1", "count", ref="vertices"),
        Check("episodes_allowed", "episodes (Q alone learns its whole budget)", "count",
              ref="episodes_allowed"),
        Check("episodes_to_90_level1", "episodes to 90 % success", "fewer", ref="episodes_to_90",
              reason=reason),
        Check("episodes_to_99_level1", "episodes to about 100 % (>= 99 %) success", "fewer",
              ref="episodes_to_100", reason=reason),
        Check("final_success", "final success", "success", ref="final_success"),
    ]
    if name == "airfoil-q-cl":  # Table XX counts the same problem's non-goal states
        checks.insert(1, Check("non_goal_states", "non-goal states at h = 0.1", "count",
                               ref="non_goal_states", reason="goal-region"))
    if regions:
        checks.append(Check("goal_regions", "goal regions (connected)", "count",
                            ref="goal_regions", reason="moment"))
    return Case(name=name, chapter="ch8", preset=name, rows=(row,), checks=tuple(checks),
                title=f"morphing airfoil, Q alone ({name})", comparable=(_GOAL_COMPARABLE,))


_SPACINGS = ("h = 0.10", "h = 0.25", "h = 0.50", "h = 1.00")
_ANNEAL = "anneal epsilon"

CASES: tuple[Case, ...] = (
    # ------------------------------------------------------------------ Ch. IV
    _ga_case("ch4-quadratic-exact", "quadratic", 0.0, "ch4/quadratic-exact", "ga-exact"),
    _ga_case("ch4-quadratic-noisy", "quadratic", 0.001, "ch4/quadratic-noisy", "ga-overfit",
             "printed"),
    _ga_case("ch4-rosenbrock-exact", "rosenbrock", 0.0, "ch4/rosenbrock-exact", "ga-exact"),
    _ga_case("ch4-rosenbrock-noisy", "rosenbrock", 0.001, "ch4/rosenbrock-noisy", "ga-overfit"),
    # ------------------------------------------------------------------ Ch. VII
    Case(name="pendulum-q", chapter="ch7", preset="pendulum-q", rows=("ch7/q",),
         title="inverted pendulum, quantized Q-learning alone (Case 1)",
         checks=(
             Check("max_abs_theta_after_5s", "max |theta| after 5 s of 300 s (deg)", "at_most",
                   ref="max_abs_theta_deg_after_5s", reason="pendulum"),
             Check("theta_swing_after_5s", "swing of theta after 5 s, highest - lowest (deg)",
                   "fewer", ref="theta_swing_deg_after_5s", claim="about -1 to +2 deg",
                   reason="pendulum"),
             Check("max_abs_theta_dot_after_5s", "max |theta_dot| after 5 s (deg/s)", "fewer",
                   ref="max_abs_theta_dot_deg_after_5s", claim="approaching 8 deg/s",
                   reason="pendulum"),
             Check("runs_fell", "runs that fell within 300 s", "at_most", ref="runs_fell",
                   reason="pendulum"),
         )),
    Case(name="pendulum-aag", chapter="ch7", preset="pendulum-aag", rows=("ch7/aag",),
         title="inverted pendulum, quantized Q-learning with AAG (Case 2)",
         checks=(
             Check("max_abs_theta_after_5s", "max |theta| after 5 s of 300 s (deg)", "at_most",
                   ref="max_abs_theta_deg_after_5s", reason="pendulum"),
             Check("max_abs_theta_dot_after_5s", "max |theta_dot| after 5 s (deg/s)", "at_most",
                   ref="max_abs_theta_dot_deg_after_5s", reason="pendulum"),
             Check("runs_fell", "runs that fell within 300 s", "at_most", ref="runs_fell",
                   reason="pendulum"),
         )),
    # ------------------------------------------------------------------ Ch. VIII
    _q_airfoil("airfoil-q-cl", "ch8/q-cl", None),
    _q_airfoil("airfoil-q-cd", "ch8/q-cd", "drag"),
    _q_airfoil("airfoil-q-cm", "ch8/q-cm", "moment", regions=True),
    Case(name="airfoil-spacing", chapter="ch8", preset="airfoil-spacing", rows=("ch8/spacing",),
         title="morphing airfoil, Q alone: four spacings x three exploration schedules",
         checks=(
             *(Check(f"non_goal_states[{h}]", f"non-goal states, {h}", "count",
                     ref=f"non_goal_states[{h}]", reason="goal-region") for h in _SPACINGS),
             Check(f"episodes_to_95[h = 1.00|{_ANNEAL}]", "annealed epsilon, h = 1.00: episodes "
                   "to 95 % success", "fewer", ref="episodes_to_95_anneal[h = 1.00]",
                   reason="goal-region"),
             Check(f"episodes_to_95[h = 0.10|{_ANNEAL}]", "annealed epsilon, h = 0.10: episodes "
                   "to 95 % success", "fewer", ref="episodes_to_95_anneal[h = 0.10]",
                   reason="goal-region"),
             Check(f"final_success[h = 0.10|{_ANNEAL}]", "annealed epsilon, h = 0.10: final "
                   "success", "success", ref="success_anneal"),
             Check(f"episodes_to_95_all[{_ANNEAL}]", "annealed epsilon: episodes until every "
                   "spacing reaches 95 %", "fewer", ref="episodes_to_95_anneal[h = 0.10]",
                   reason="goal-region"),
             Check("episodes_to_95_all[100 % exploration]", "100 % exploration: episodes until "
                   "every spacing reaches 95 %", "fewer", ref="episodes_to_95_explore_max",
                   reason="goal-region"),
             Check("episodes_to_95_all[anneal epsilon and gamma]", "annealed epsilon and gamma: "
                   "episodes until every spacing reaches 95 %", "fewer",
                   ref="episodes_to_95_anneal_gamma_max", reason="goal-region"),
             Check("best_schedule", "the fastest exploration schedule", "best",
                   ref="best_schedule", reason="goal-region"),
         ),
         comparable=(Comparable("goal_fraction[h = 0.10]", "goal_fraction", "goal fraction of "
                                "the vertices at h = 0.10", 0.05, percent=True),)),
    Case(name="airfoil-4d", chapter="ch8", preset="airfoil-4d", rows=("ch8/4-states",),
         title="morphing airfoil, four states, four cl goals and the goal series",
         checks=(
             Check("budget_episodes", "episodes", "count", ref="episodes_allowed"),
             *(Check(f"final_success[{goal}]", f"final success, {goal}", "success",
                     ref="success_range", reason="greedy-mc")
               for goal in ("cl >= 0.4", "cl = 0.0", "cl = -0.2", "cl = 0.2")),
             Check("series_steps_max", "goal series: most decisions to meet a goal", "met",
                   claim="every goal met within a few decisions", param=10),
         ),
         comparable=(Comparable("random_actions", "random_actions", "fraction of random "
                                "actions in the Monte Carlo", 1e-9, percent=True),)),
    Case(name="airfoil-aag-restart", chapter="ch8", preset="airfoil-aag-restart",
         rows=("ch8/aag-restart",),
         title="morphing airfoil, AAG with every level restarted, sparse reward",
         checks=(
             Check("episodes_allowed", "episodes allowed", "count", ref="episodes_allowed",
                   reason="panel-code"),
             Check("final_success", "outcome (final success of the multi-resolution "
                   "controller)", "fails", claim="fails: stuck regions", reason="restart"),
         )),
    Case(name="airfoil-aag-sparse", chapter="ch8", preset="airfoil-aag-sparse", rows=(),
         title="morphing airfoil, AAG with knowledge kept, sparse reward (Ch. VIII.3.b)",
         checks=(
             Check("episodes_allowed", "episodes allowed", "count", ref="episodes_allowed",
                   reason="panel-code"),
             Check("final_success", "outcome (final success)", "partial",
                   claim="mostly reaches the goal; a few areas where the agent gets stuck"),
         )),
    Case(name="airfoil-aag", chapter="ch8", preset="airfoil-aag",
         rows=("ch8/aag", "ch8/regions", "ch8/ridge"),
         title="morphing airfoil, AAG with knowledge kept, gradient reward",
         checks=(
             *_states("panel-code", pairs=True),
             Check("episodes_allowed", "episodes allowed", "count", ref="episodes_allowed",
                   reason="panel-code"),
             *_per_level((1, 2, 3), "exploration", what="episodes_to_98_level",
                         ref="episodes_to_98", label="level {j}: episodes to 98 % success"),
             Check("final_success", "final success", "success", ref="final_success",
                   reason="aag-final"),
             *_regions({2: 0.5, 3: 0.25}, "panel-code", row="ch8/regions"),
             _ridge(),
         )),
    Case(name="airfoil-aag-pc", chapter="ch8", preset="airfoil-aag-pc",
         rows=("ch8/aag-pc", "ch8/regions", "ch8/ridge", "ch8/aag-pc-pairs"),
         title="morphing airfoil, AAG + PC (also the preset `airfoil`)",
         checks=(
             *_states("panel-code"),
             Check("pairs_multi", "multi-resolution state-action pairs", "count",
                   ref="pairs_multi", reason="panel-code", row="ch8/aag-pc-pairs"),
             Check("pairs_single", "single-resolution state-action pairs", "count",
                   ref="pairs_single", row="ch8/aag-pc-pairs"),
             *_totals(allowed_reason="panel-code", reason="pc-stop"),
             *_per_level((1,), "pc-stop"),
             *_per_level((1,), "exploration", what="episodes_to_99_level", ref="episodes_to_100",
                         label="level {j}: episodes to about 100 % (>= 99 %) success"),
             *_regions({2: 0.5, 3: 0.25}, "panel-code", row="ch8/regions"),
             _ridge(),
         )),
    Case(name="airfoil-mgap", chapter="ch8", preset="airfoil-mgap",
         rows=("ch8/mgap", "ch8/mgap-genomes", "ch8/mgap-storage", "ch8/regions", "ch8/ridge"),
         title="morphing airfoil, full MGAP (Q + AAG + GA + PC)",
         checks=(
             Check("states_multi", "multi-resolution states", "count", ref="states_multi",
                   reason="panel-code"),
             *_totals(allowed_reason="panel-code", reason="ga-choice"),
             *_per_level((1, 2, 3), "exploration"),
             *_per_level((1, 2, 3), "exploration", what="success_level", rule="success",
                         ref="success_per_level", label="level {j} success at its end"),
             _approximated(),
             Check("genomes_level1", "level 1 bit strings", "genome", ref="genomes_level1",
                   reason="ga-choice", row="ch8/mgap-genomes"),
             Check("genomes_level1", "level 1 basis family", "family", ref="first_families",
                   reason="ga-choice", row="ch8/mgap-genomes"),
             Check("genomes_level2", "level 2 basis family (Table XXX: a tie)", "family",
                   ref="level2_families", reason="ga-choice", row="ch8/mgap-genomes"),
             Check("genomes_final", "final level basis family", "family", ref="final_families",
                   reason="ga-choice", row="ch8/mgap-genomes"),
             Check("pairs_multi", "state-action pairs", "count", ref="pairs_multi",
                   reason="panel-code", row="ch8/mgap-storage"),
             *_storage(True, "ch8/mgap-storage"),
             *_regions({2: 0.5, 3: 0.25}, "panel-code", row="ch8/regions"),
             _ridge(),
         )),
    # ------------------------------------------------------------------ Ch. IX
    Case(name="wing-aag-pc", chapter="ch9", preset="wing-aag-pc", rows=("ch9/aag-pc",),
         title="morphing wing, (CL/CD)max, AAG + PC",
         checks=(
             *_states("wing-grid+wing-model", pairs=True, single_reason="wing-count"),
             *_totals(reason="wing-model"),
             *_per_level((1, 2, 3), "wing-model"),
             *_per_level((1, 2, 3), "wing-model", what="episodes_to_99_level",
                         ref="episodes_to_100",
                         label="level {j}: episodes to about 100 % (>= 99 %) success"),
         )),
    Case(name="wing-ga-pc", chapter="ch9", preset="wing-ga-pc", rows=("ch9/ga-pc",),
         title="morphing wing, (CL/CD)max, GA + PC on level 1, gene <= 6",
         checks=(
             *_totals(reason="wing-model"),
             Check("genomes_final", "basis family", "family", ref="final_families",
                   reason="ga-choice"),
             Check("centres_final", "centres of the RBF fits (median over seeds and actions; 0: "
                   "no RBF chosen)",
                   "count", ref="centres", reason="ga-choice"),
             _approximated(),
         )),
    Case(name="wing-mgap", chapter="ch9", preset="wing-mgap", rows=(),
         title="morphing wing, full MGAP on three levels (not run in the dissertation)",
         checks=(
             Check("final_success", "outcome (final success)", "ran",
                   claim="not run: the GA ran out of memory on the wing"),
             Check("episodes_allowed", "episodes allowed", "count", ref="episodes_allowed"),
             Check("states_single", "single-resolution states", "count", ref="states_single",
                   reason="wing-count"),
         )),
    # ------------------------------------------------------------------ Ch. X
    Case(name="thermal-2d-pc", chapter="ch10", preset="thermal-2d-pc", rows=("ch10/one-pc",),
         title="one thermal in 2-D, Q + PC",
         checks=_totals(reduction=False, reason="exploration")),
    Case(name="thermal-2d", chapter="ch10", preset="thermal-2d", rows=("ch10/one-aag-pc",),
         title="one thermal in 2-D, Q + AAG + PC",
         checks=(*_states("one-thermal", pairs=True), *_totals(reason="exploration"))),
    Case(name="thermal-2d-mgap", chapter="ch10", preset="thermal-2d-mgap",
         rows=("ch10/one-mgap", "ch10/one-mgap-storage"), title="one thermal in 2-D, full MGAP",
         checks=(
             *_states("one-thermal", single=False, pairs=True),
             *_totals(reason="exploration"),
             *_regions({2: 50.0, 3: 25.0}, "one-thermal"),
             _approximated(),
             Check("genomes_level1", "level 1 basis family", "family", ref="first_families",
                   reason="ga-choice", row="ch10/one-mgap-storage"),
             Check("genomes_final", "final level basis family", "family", ref="final_families",
                   reason="ga-choice", row="ch10/one-mgap-storage"),
             *_storage(True, "ch10/one-mgap-storage"),
         )),
    Case(name="thermal-2d-multi-pc", chapter="ch10", preset="thermal-2d-multi-pc",
         rows=("ch10/five-pc",), title="several thermals in 2-D, Q + PC",
         checks=_totals(reduction=False, reason="exploration")),
    Case(name="thermal-2d-multi", chapter="ch10", preset="thermal-2d-multi",
         rows=("ch10/five-aag-pc", "ch10/thermals"),
         title="several thermals in 2-D, Q + AAG + PC",
         checks=(
             *_states("thermal-field", pairs=True),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_per_level((1, 2, 3), "thermal-field"),
             *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                         label="level {j} regions", rule="count"),
             *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                         ref="episodes_per_roi", label="level {j} episodes per region"),
             Check("regions_level3", "thermals refined to level 3 (a centre inside a level-3 "
                   "region)", "thermals", ref="thermals_level3", reason="thermal-field",
                   row="ch10/thermals"),
         )),
    Case(name="thermal-2d-multi-mgap", chapter="ch10", preset="thermal-2d-multi-mgap",
         rows=("ch10/several-mgap", "ch10/several-mgap-storage", "ch10/thermals"),
         title="several thermals in 2-D, full MGAP",
         checks=(
             *_states("thermal-field", single=False),
             _approximated(),
             Check("genomes_level1", "level 1 basis family", "family", ref="first_families",
                   reason="ga-choice", row="ch10/several-mgap-storage"),
             Check("genomes_final", "final level basis family", "family", ref="final_families",
                   reason="ga-choice", row="ch10/several-mgap-storage"),
             Check("pairs_multi", "multi-resolution state-action pairs", "count",
                   ref="pairs_multi", reason="thermal-field", row="ch10/several-mgap-storage"),
             *_storage(True, "ch10/several-mgap-storage"),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_per_level((1, 2, 3), "thermal-field"),
             *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                         label="level {j} regions", rule="count"),
             *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                         ref="episodes_per_roi", label="level {j} episodes per region"),
             Check("regions_level3", "thermals refined to level 3 (a centre inside a level-3 "
                   "region)", "thermals", ref="thermals_level3", reason="thermal-field",
                   row="ch10/thermals"),
         )),
    Case(name="thermal-3d", chapter="ch10", preset="thermal-3d",
         rows=("ch10/3d-aag-pc", "ch10/thermals"),
         title="several thermals in 3-D, Q + AAG + PC",
         checks=(
             *_states("thermal-field", pairs=True),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_per_level((1, 2, 3), "thermal-field"),
             *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                         label="level {j} regions", rule="count"),
             *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                         ref="episodes_per_roi", label="level {j} episodes per region"),
             Check("regions_level3", "thermals refined to level 3 (a centre inside a level-3 "
                   "region)", "thermals", ref="thermals_level3", reason="thermal-field",
                   row="ch10/thermals"),
         )),
    Case(name="thermal-3d-ga-full", chapter="ch10", preset="thermal-3d-ga-full",
         rows=("ch10/3d-ga-pc",), title="several thermals in 3-D, Q + GA + PC, all genes",
         checks=(*_totals(reason="exploration"),
                 *_per_level((1,), "exploration", what="episodes_to_99_level",
                             ref="episodes_to_100",
                             label="level {j}: episodes to about 100 % (>= 99 %) success"),
                 _approximated(),
                 Check("genomes_final", "basis family", "family", ref="final_families",
                       reason="ga-choice"))),
    Case(name="thermal-3d-ga", chapter="ch10", preset="thermal-3d-ga", rows=("ch10/3d-ga-pc",),
         title="several thermals in 3-D, Q + GA + PC, gene <= 6",
         checks=(*_totals(reason="gene-cap"),
                 *_per_level((1,), "gene-cap", what="episodes_to_99_level",
                             ref="episodes_to_100",
                             label="level {j}: episodes to about 100 % (>= 99 %) success"),
                 _approximated(),
                 Check("genomes_final", "basis family", "family", ref="final_families",
                       reason="gene-cap"))),
    Case(name="thermal-2d-q", chapter="ch10", preset="thermal-2d-q", rows=(),
         title="one thermal in 2-D, plain Q-learning (no dissertation figures)", checks=()),
    Case(name="thermal-2d-aag", chapter="ch10", preset="thermal-2d-aag", rows=(),
         title="one thermal in 2-D, Q + AAG without PC (no dissertation figures)", checks=()),
)

# Presets that are another preset under a second name (not run twice).
ALIASES = {"airfoil": "airfoil-aag-pc"}

# Figures shown for every case beside its checks (measured only, not judged).
_RECORDED = {
    "run": (("final_success", "final success (multi-resolution controller)", "success"),
            ("final_success_approximation", "final success on the approximations", "success"),
            ("final_success_tables", "final success on the tables of the same runs", "success"),
            ("final_success_fits", "final success on the fits alone (no corrections)",
             "success"),
            ("greedy_agreement", "greedy agreement of the fits with the tables", "success"),
            ("storage_reduction_percent", "stored numbers below the pairs (%)", "count"),
            ("episodes_used", "episodes used", "count"),
            ("states_multi", "multi-resolution states", "count"),
            ("stored_final", "stored numbers of the final approximation", "count"),
            ("fitness_final", "GA fitness (ga.fitness) of the final level, median over actions",
             "fitness")),
    "dynamic": (("episodes_used", "episodes learned", "count"),
                ("theta_min_after_5s", "lowest theta after 5 s (deg)", "count"),
                ("theta_max_after_5s", "highest theta after 5 s (deg)", "count")),
    "study": (),
    "fit": (("parameters", "stored parameters of the fit", "count"),),
}


def case_named(name: str) -> Case:
    """The case called ``name`` (``KeyError`` if none is)."""
    for case in CASES:
        if case.name == name:
            return case
    raise KeyError(name)


def select(chapters: Sequence[str]) -> list[Case]:
    """The cases of ``chapters`` (``"all"`` for every one), in the table's order.

    Raises:
      ValueError: an unknown chapter (naming the argument).
    """
    chosen = set()
    for chapter in chapters:
        if chapter == "all":
            chosen.update(CHAPTERS)
        elif chapter in CHAPTERS:
            chosen.add(chapter)
        else:
            raise ValueError(f"chapter: expected all or one of {', '.join(CHAPTERS)}, got "
                             f"{chapter!r}")
    return [case for case in CASES if case.chapter in chosen]


# ----------------------------------------------------------------------------- running a case


def case_config(case: Case, seeds: int, quick: bool = False):
    """The configuration a preset case runs: the preset with ``run.seeds = seeds``; with
    ``quick`` the budgets cut to at most :data:`QUICK_EPISODES` episodes per level and region
    (the annealing lengths and Q snapshots cut to fit), 200 PC rollouts, 200 final rollouts and
    a GA with the second gene capped at :data:`QUICK_MAX_GENE`, at most
    :data:`QUICK_MAX_BASIS` basis functions and at most 30 generations (stall 10)."""
    from mgap_jax.runs import presets

    config = presets.load(case.preset)
    changes: dict[str, dict[str, Any]] = {"run": {"seeds": seeds}}
    if quick:
        episodes = min(config.budget.episodes, QUICK_EPISODES)
        learning = {}
        for key in ("epsilon_episodes", "gamma_episodes"):
            if getattr(config.learning, key) > 0.8 * episodes:
                learning[key] = int(0.8 * episodes)
        changes.update(
            budget={"episodes": episodes},
            learning=learning,
            pc={"rollouts": min(config.pc.rollouts, 200)},
            ga={"max_gene": min(config.ga.max_gene, QUICK_MAX_GENE),
                "max_basis": min(config.ga.max_basis or QUICK_MAX_BASIS, QUICK_MAX_BASIS),
                "max_generations": min(config.ga.max_generations, 30),
                "stall_generations": min(config.ga.stall_generations, 10)},
        )
        changes["run"].update(final_rollouts=min(config.run.final_rollouts, 200),
                              q_snapshots=[n for n in config.run.q_snapshots if n <= episodes])
    return config.replace(**changes)


def _fit_data(data: str, noise: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A Ch. IV data set (Eq. 4.10 or 4.14), with N(0, noise) added from ``seed``."""
    if data == "quadratic":
        x = np.linspace(0.0, 10.0, 101)[:, None]
        y = 2 * x[:, 0] ** 2 + x[:, 0] - 3
    else:
        a = np.linspace(-2.0, 2.0, 41)
        x = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
        y = (1 - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2
    if noise:
        y = y + np.random.default_rng(seed).normal(0.0, noise, y.shape)
    return x, y


def _run_fit(case: Case, seeds: Sequence[int], directory: Path, figures: bool) -> dict:
    """The GA on the case's data set once per seed (the seed draws the noise and the GA's
    random numbers), in float64 as ``mgap fit``; writes ``fit.json``, ``report.md`` and the
    median run's figure (Fig. 7-12)."""
    from mgap_jax import float64
    from mgap_jax.core import approximation

    images = []
    with float64():
        fits = []
        for seed in seeds:
            x, y = _fit_data(case.data, case.noise, seed)
            # Eq. 4.8 and no parsimony, as the dissertation's Ch. IV illustrations
            fits.append((x, y, approximation.fit(x, y, seed=seed, fitness="mse",
                                                 parsimony=0.0)))
        order = np.argsort([result.fitness for _, _, result in fits], kind="stable")
        median = int(order[(len(fits) - 1) // 2])
        if figures:
            x, y, result = fits[median]
            approximation.draw(result, x, y, directory / "fit.png",
                               title=f"{case.title} (seed {seeds[median]}, the median fitness)")
            images.append("fit.png")
    runs = [{"seed": seed, **result.as_dict(),
             "best_history": result.best_history.tolist()}
            for seed, (_, _, result) in zip(seeds, fits, strict=True)]
    summary = {"kind": "fit", "name": case.name, "data": case.data, "noise": case.noise,
               "seeds": list(seeds), "runs": runs}
    (directory / "fit.json").write_text(dumps_json(summary))
    lines = [f"# {case.name}", "", case.title, "", "| seed | bit string | basis | fitness (MSE) "
             "| generations |", "|---|---|---|---|---|"]
    lines += [f"| {r['seed']} | {r['genome']} | {r['description']} | {r['fitness']:.3g} | "
              f"{r['generations']} |" for r in runs]
    lines += [""] + [f"![{name}]({name})" for name in images]
    (directory / "report.md").write_text("\n".join(lines) + "\n")
    return summary


def _episodes_to(result, thresholds=(0.9, 0.95, 0.98, 0.99)) -> dict[str, dict[str, list]]:
    """Per level and threshold, per run: the first pause at which every region of the level had
    reached the success threshold (the latest region's episodes; ``None`` if one never did)."""
    out: dict[str, dict[str, list]] = {}
    for level in result.levels:
        per: dict[str, list] = {}
        for threshold in thresholds:
            values = []
            for b in range(result.n_runs):
                latest: float | None = 0.0
                for region in level.regions:
                    episodes = np.asarray(region.history_episodes)[:, b]
                    success = np.asarray(region.history_success)[:, b]
                    reached = np.flatnonzero((episodes >= 0) & (success >= threshold - 1e-9))
                    if reached.size == 0:
                        latest = None
                        break
                    latest = max(latest, float(episodes[reached[0]]))
                values.append(latest)
            per[str(round(threshold * 100))] = values
        out[str(level.level)] = per
    return out


def _goal_regions(result) -> int:
    """Connected groups (along the grid's axes) of the level-1 goal vertices."""
    from scipy import ndimage

    region = result.levels[0].regions[0]
    _, count = ndimage.label(np.asarray(region.goal, bool).reshape(region.grid.shape))
    return int(count)


def _settings(config) -> dict[str, Any]:
    """The settings of a case's run that its reasons and comparability quote."""
    learning = config.learning
    return {"random_actions": float(getattr(config.pc, "random_actions", 0.0)),
            "max_gene": int(config.ga.max_gene), "ga_fitness": config.ga.fitness,
            "epsilon": f"epsilon {learning.epsilon_start:g} -> {learning.epsilon_end:g} over "
                       f"{learning.epsilon_episodes} episodes"}


def _physics(problem, result) -> dict[str, Any]:
    """The airfoil's coefficients over the level-1 vertices (min-max of cd and cm_le) and the
    camber of the cl = 0.3 ridge (per thickness column, where cl crosses 0.3 between two camber
    vertices, linearly; the median over the columns): ``{}`` for other problems."""
    if not hasattr(problem, "coefficients") or "camber" not in getattr(problem, "state_names",
                                                                        ()):
        return {}
    grid = result.levels[0].regions[0].grid
    points = np.asarray(grid.vertices())
    table = problem.coefficients(points)
    out: dict[str, Any] = {}
    for name, key in (("cd", "cd_range"), ("cm", "cm_range")):
        column = next((k for k in table if k.startswith(name)), None)
        if column is not None:
            values = np.asarray(table[column], float)
            out[key] = [float(values.min()), float(values.max())]
    names = list(problem.state_names)
    if "cl" in table and "thickness" in names and len(names) == 2:
        cl = np.asarray(table["cl"], float).reshape(grid.shape)
        camber = grid.axis_values(names.index("camber"))
        if names.index("camber") == 0:
            cl = cl.T
        crossings = []
        for row in cl:  # one thickness column, along camber
            above = np.flatnonzero((row[:-1] - 0.3) * (row[1:] - 0.3) <= 0)
            if above.size:
                i = int(above[0])
                w = (0.3 - row[i]) / (row[i + 1] - row[i]) if row[i + 1] != row[i] else 0.0
                crossings.append(float(camber[i] + w * (camber[i + 1] - camber[i])))
        out["ridge_camber"] = float(np.median(crossings)) if crossings else None
    return out


def _theta_extremes(result, after: float = 5.0) -> dict[str, list]:
    """Per run of a pendulum result, the lowest and highest theta (deg) from ``after`` s on in
    the longest simulation (``None`` for a run that fell)."""
    trajectory = result.simulations[max(result.simulations)]
    theta = np.asarray(trajectory.series["theta"])
    later = np.asarray(trajectory.time) >= after - 1e-9
    fell = np.asarray(trajectory.fell, bool)
    low = [None if f else float(v) for f, v in zip(fell, theta[:, later].min(axis=1),
                                                  strict=True)]
    high = [None if f else float(v) for f, v in zip(fell, theta[:, later].max(axis=1),
                                                   strict=True)]
    return {"theta_min_after_5s": low, "theta_max_after_5s": high}


def run_case(case: Case, seeds: int, quick: bool, directory: Path, *, figures: bool = True,
             progress=None) -> dict[str, Any]:
    """Run one case as one batch of ``seeds`` seeds into the empty ``directory``.

    Returns:
      The case's record: ``kind`` (``run``, ``study``, ``dynamic`` or ``fit``), ``summary`` (the
      module's summary, as in its directory), ``extra`` (measurements the summary lacks: success
      milestones per level, goal regions, the pendulum's theta extremes) and ``wall_seconds``.
    """
    began = time.perf_counter()
    extra: dict[str, Any] = {}
    if case.kind == "fit":
        kind = "fit"
        summary = _run_fit(case, list(range(seeds)), directory, figures)
    else:
        from mgap_jax.runs import driver, dynamic, results, study

        config = case_config(case, seeds, quick)
        extra["settings"] = _settings(config)
        if config.study.enabled:
            kind = "study"
            outcome = study.run(config, progress=progress)
            study.save(outcome, directory, force=True, figures=figures)
            summary = study.summary(outcome)
        else:
            problem = driver.build_problem(config)
            if dynamic.is_quantized(problem):
                kind = "dynamic"
                outcome = dynamic.run(config, problem, progress=progress)
                dynamic.save(outcome, directory, force=True, figures=figures)
                summary = dynamic.summary(outcome)
                extra.update(_theta_extremes(outcome))
            else:
                kind = "run"
                outcome = driver.run(config, problem=problem, progress=progress)
                results.save(outcome, directory, force=True, figures=figures)
                summary = results.summary(outcome)
                extra["episodes_to"] = _episodes_to(outcome)
                extra["goal_regions"] = _goal_regions(outcome)
                extra.update(_physics(problem, outcome))
    return {"case": case.name, "kind": kind, "preset": case.preset, "seeds": seeds,
            "quick": quick, "summary": json.loads(dumps_json(summary)), "extra": extra,
            "wall_seconds": time.perf_counter() - began}


# ----------------------------------------------------------------------------- measuring


def _family(bits: str) -> str:
    from mgap_jax.core import basis

    return basis.FAMILY_NAMES[int(bits[:3], 2)]


def _run_figures(summary: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, list]:
    runs = summary.get("runs") or [summary]
    out: dict[str, list] = {}
    for key in ("episodes_used", "episodes_allowed", "episode_reduction", "final_success",
                "final_success_approximation", "final_success_tables", "final_success_fits",
                "greedy_agreement", "storage_reduction_percent"):
        if key in runs[0]:
            out[key] = [r[key] for r in runs]
    if "stored_numbers" in runs[0]:
        out["stored_total"] = [r["stored_numbers"] for r in runs]
    for key in ("states_multi", "states_single", "pairs_multi", "pairs_single"):
        if key in summary:
            out[key] = [summary[key]]
    if "storage_reduction_percent" in runs[0]:
        out["stored_reduction_all"] = [r["storage_reduction_percent"] / 100.0 for r in runs]
    levels = summary.get("levels", [])
    if levels:
        first = levels[0]["rois"]
        out["vertices"] = [first[0].get("vertices")]
        if all("pseudo_goals" in r for r in first):
            out["non_goal_states"] = [sum(r["vertices"] - r["pseudo_goals"] for r in first)]
            out["pseudo_goals_level1"] = [sum(r["pseudo_goals"] for r in first)]
            out["goal_fraction"] = [1.0 - out["non_goal_states"][0]
                                    / max(sum(r["vertices"] for r in first), 1)]
    n_levels = max(3, len(levels))
    for j in range(1, n_levels + 1):
        per_run = [r["levels"][j - 1] if j <= len(r["levels"]) else None for r in runs]
        out[f"episodes_level{j}"] = [lv["episodes"] if lv else 0 for lv in per_run]
        out[f"rois_level{j}"] = [len(per_run[0]["rois"]) if per_run[0] else 0]
        out[f"episodes_per_roi_level{j}"] = [
            float(np.median([r["episodes"] for r in lv["rois"]])) if lv else None
            for lv in per_run]
        out[f"success_level{j}"] = [min(r["success"] for r in lv["rois"]) if lv else None
                                    for lv in per_run]
        if per_run[0] and "genomes" in per_run[0]:
            out[f"genomes_level{j}"] = [lv["genomes"] for lv in per_run]
            out[f"stored_level{j}"] = [lv["stored_numbers"] for lv in per_run]
            out[f"fitness_level{j}"] = [float(np.median(lv["approximation_fitness"]))
                                        for lv in per_run]
        if j >= 2 and j <= len(levels):
            out[f"regions_level{j}"] = [[[[lo, hi] for lo, hi in zip(r["lower"], r["upper"],
                                                                       strict=True)]
                                         for r in levels[j - 1]["rois"]]]
        for threshold, values in extra.get("episodes_to", {}).get(str(j), {}).items():
            out[f"episodes_to_{threshold}_level{j}"] = list(values)
    if levels and "genomes" in levels[-1]:
        last = len(levels)
        out["genomes_final"] = out[f"genomes_level{last}"]
        out["stored_final"] = out[f"stored_level{last}"]
        out["fitness_final"] = out[f"fitness_level{last}"]
        out["centres_final"] = [float(np.median(c)) if c else 0.0  # 0: no RBF chosen
                                for c in (_centres(g, len(summary["problem_details"]
                                                              ["state_names"]))
                                          for g in out["genomes_final"])]
        if "pairs_multi" in summary:
            out["stored_reduction"] = [1.0 - s / summary["pairs_multi"]
                                       for s in out["stored_final"]]
    if "goal_regions" in extra:
        out["goal_regions"] = [extra["goal_regions"]]
    if extra.get("ridge_camber") is not None:
        out["ridge_camber"] = [extra["ridge_camber"]]
    for key, value in extra.get("settings", {}).items():
        out.setdefault(key, [value])
    return out


def _centres(genomes, ndim: int) -> list[int]:
    """The centre counts of the RBF genomes among ``genomes`` (bit strings)."""
    from mgap_jax.core import basis

    out = []
    for bits in genomes if isinstance(genomes, list | tuple) else [genomes]:
        index = basis.genome_index(bits)
        if index // basis.N_SIZES >= 4:  # the four RBF families
            out.append(int(basis.n_basis(index, ndim)))
    return out


def _study_figures(summary: Mapping[str, Any]) -> dict[str, list]:
    out: dict[str, list] = {"budget_episodes": [summary["budget_episodes"]]}
    for variant in summary["problem_variants"]:
        out[f"non_goal_states[{variant['name']}]"] = [variant["non_goal_states"]]
        if variant.get("vertices"):
            out[f"goal_fraction[{variant['name']}]"] = [
                1.0 - variant["non_goal_states"] / variant["vertices"]]
    learnings = [v["name"] for v in summary["learning_variants"]]
    for row in summary["results"]:
        pair = f"{row['problem']}|{row['learning']}"
        out[f"final_success[{pair}]"] = list(row["final_success"])
        out[f"episodes_to_95[{pair}]"] = list(row["episodes_to_95"])
        out[f"episodes_to_90[{pair}]"] = list(row["episodes_to_90"])
        if row["learning"] == learnings[0]:
            out[f"final_success[{row['problem']}]"] = list(row["final_success"])
    worst = {}
    for learning in learnings:
        rows = [r for r in summary["results"] if r["learning"] == learning]
        per_seed = []
        for b in range(len(rows[0]["episodes_to_95"])):
            values = [r["episodes_to_95"][b] for r in rows]
            per_seed.append(None if any(v is None for v in values) else max(values))
        out[f"episodes_to_95_all[{learning}]"] = per_seed
        worst[learning] = float(np.median(_numbers(per_seed, float("inf"))))
    if len(learnings) > 1:  # every schedule tied for the fewest episodes
        fewest = min(worst.values())
        out["best_schedule"] = [[name for name in learnings if worst[name] == fewest]]
    series = summary.get("series") or []
    if series:
        steps = [n for s in series for n in s["steps_to_goal"]]
        out["series_steps_max"] = [None if any(n is None for n in steps) else max(steps)]
    return out


def _dynamic_figures(summary: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, list]:
    runs = summary["runs"]
    out = {
        "max_abs_theta_after_5s": [r["max_abs_theta_deg_after_5s"] for r in runs],
        "max_abs_theta_dot_after_5s": [r["max_abs_theta_dot_deg_after_5s"] for r in runs],
        "runs_fell": [sum(bool(r["fell_300s"]) for r in runs)],
        "episodes_used": [summary["episodes_per_level"] * len(summary["levels"])] * len(runs),
    }
    for key in ("theta_min_after_5s", "theta_max_after_5s"):
        if key in extra:
            out[key] = list(extra[key])
    if "theta_min_after_5s" in out and "theta_max_after_5s" in out:
        out["theta_swing_after_5s"] = [
            None if low is None or high is None else high - low
            for low, high in zip(out["theta_min_after_5s"], out["theta_max_after_5s"],
                                 strict=True)]
    return out


def _fit_figures(summary: Mapping[str, Any]) -> dict[str, list]:
    runs = summary["runs"]
    return {"genome": [r["genome"] for r in runs], "fitness": [r["fitness"] for r in runs],
            "generations": [r["generations"] for r in runs],
            "parameters": [r["parameters"] for r in runs]}


def measure(record: Mapping[str, Any]) -> dict[str, list]:
    """The figures of a case's record: per figure one value per seed (or one value where the
    figure is the same for every seed: state counts, regions, the runs that fell); ``None``
    where a run never reached a milestone or its pendulum fell."""
    summary, extra = record["summary"], record.get("extra", {})
    kind = record["kind"]
    if kind == "run":
        return _run_figures(summary, extra)
    if kind == "study":
        out = _study_figures(summary)
        for key, value in extra.get("settings", {}).items():
            out.setdefault(key, [value])
        return out
    if kind == "dynamic":
        return _dynamic_figures(summary, extra)
    if kind == "fit":
        return _fit_figures(summary)
    raise ValueError(f"record: unknown kind {kind!r}")


# ----------------------------------------------------------------------------- verdicts


def dissertation_value(case: Case, check: Check) -> Any:
    """The dissertation's value of ``check`` from :data:`mgap_jax.reproduction.reference.REFERENCES`
    (``None`` for a qualitative check).

    Raises:
      KeyError: the reference entry or key is missing.
    """
    if check.ref is None:
        return None
    entry = reference.REFERENCES[case.reference_key]
    name, _, index = check.ref.partition("[")
    value = entry[name]
    if index:
        index = index.rstrip("]")
        value = value[int(index)] if index.lstrip("-").isdigit() else value[index]
    return value


def _numbers(values: Sequence[Any], missing: float) -> list[float]:
    return [missing if v is None else float(v) for v in values]


def _flat(values: Sequence[Any]) -> list[Any]:
    out = []
    for v in values:
        out.extend(v if isinstance(v, list | tuple) else [v])
    return out


def judge(rule: str, value: Any, values: Sequence[Any], param: float | None = None) -> str:
    """The verdict (``within``, ``better`` or ``different``) of measured ``values`` (one per seed)
    against the dissertation's ``value`` by ``rule`` (:mod:`mgap_jax.reproduction.verdicts`)."""
    return verdicts.judge(rule, value, values, param)


def comparability(case: Case, figures: Mapping[str, list]) -> str | None:
    """Why a better figure of ``case`` would not mean a better method (the first condition of
    :attr:`Case.comparable`, or the state count, that the measured figures miss), ``None`` when
    the problems are comparable."""
    entry = reference.REFERENCES.get(case.reference_key) or {}
    conditions = list(case.comparable)
    if "states_multi" in entry and case.kind == "preset":
        conditions.append(_STATES_COMPARABLE)
    for c in conditions:
        if c.ref not in entry or entry[c.ref] is None:
            continue
        theirs = float(entry[c.ref])
        ours = figures.get(c.figure)
        if not ours or all(v is None for v in ours):
            shown = _fmt(theirs, "success" if c.percent else "count")
            return f"{c.label}: not measured here, {shown} there"
        median = float(np.median(_numbers(ours, float("nan"))))
        gap = abs(median - theirs)
        limit = c.tolerance * abs(theirs) if c.relative else c.tolerance
        if not gap <= limit + 1e-12:
            show = (lambda v: f"{100 * v:.0f} %") if c.percent else (lambda v: f"{v:g}")
            bound = f"{100 * c.tolerance:.0f} %" if c.relative else (
                f"{100 * c.tolerance:.0f} points" if c.percent else f"{c.tolerance:g}")
            return (f"{c.label} {show(median)} here against {show(theirs)} there (more than "
                    f"{bound} apart)")
    return None


# ----------------------------------------------------------------------------- the report


def _percent(rule: str) -> bool:
    return rule in ("success", "more", "fails", "partial", "ran")


def _fmt(value: Any, rule: str, missing: str = "not reached") -> str:
    """A figure for the tables."""
    if value is None:
        return missing
    if isinstance(value, str):
        return value
    if isinstance(value, list | tuple):
        if value and all(isinstance(v, str) for v in value):  # choices that tie
            return " or ".join(value)
        if value and isinstance(value[0], list | tuple):  # boxes
            return "; ".join(" x ".join(f"{lo:g}-{hi:g}" for lo, hi in box) for box in value)
        if _percent(rule):
            return f"{100 * value[0]:.0f}-{100 * value[1]:.0f} %"
        return "-".join(_fmt(v, rule) for v in value)
    value = float(value)
    if not np.isfinite(value):
        return missing
    if _percent(rule):
        return f"{100 * value:.1f} %"
    if rule == "fitness":
        return f"{value:.3g}"
    if value == int(value) and abs(value) < 1e15:
        return f"{int(value)}"
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


def _measured_text(rule: str, values: Sequence[Any], missing: str) -> tuple[str, str]:
    """The median and the min-max range, as text (the most common choice for choices)."""
    if rule == "best":
        names = list(values[0]) if values else []
        return (", ".join(names) + (" (tied)" if len(names) > 1 else "") if names else "-",
                "medians over the seeds")
    if rule in ("genome", "family"):
        chosen = _flat(values)
        if rule == "family":
            chosen = [_family(g) for g in chosen]
        if not chosen:
            return "-", "-"
        name, count = Counter(chosen).most_common(1)[0]
        others = sorted(set(chosen) - {name})
        return (f"{name} ({count} of {len(chosen)})",
                ", ".join(others) if others else "all the same")
    if rule == "regions":
        return _fmt(values[0] if values else None, rule, "none"), "the same for every seed"
    bad = float("-inf") if _percent(rule) else float("inf")
    numbers = _numbers(values, bad)
    median = float(np.median(numbers))
    text = _fmt(median if np.isfinite(median) else None, rule, missing)
    if len(values) == 1:
        return text, "one value"
    low, high = min(numbers), max(numbers)
    low_text = _fmt(low if np.isfinite(low) else None, rule, missing)
    high_text = _fmt(high if np.isfinite(high) else None, rule, missing)
    return text, f"{low_text} to {high_text}"


def _dissertation_text(check: Check, value: Any) -> str:
    if check.rule == "thermals" and isinstance(value, Mapping):
        return ", ".join(value["refined"])
    if check.claim is not None and value is None:
        return check.claim
    text = _fmt(value, check.rule)
    if check.claim is not None:
        return f"{text} ({check.claim})"
    if check.rule == "at_most":
        return f"<= {text}"
    if check.rule == "about":
        return f"about {text}"
    return text


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


class _Facts(dict):
    """The measured facts a reason quotes; a fact the run lacks reads "(not measured)"."""

    def __missing__(self, key: str) -> str:
        return "(not measured)"


def _median_text(values: Sequence[Any] | None, rule: str = "count") -> str | None:
    if not values:
        return None
    numbers = [v for v in _numbers(values, float("nan")) if np.isfinite(v)]
    if not numbers:
        return None
    return _fmt(float(np.median(numbers)), rule)


def _span_text(pair: Sequence[float] | None, digits: int = 4) -> str | None:
    return None if not pair else f"{pair[0]:.{digits}g} to {pair[1]:.{digits}g}"


def case_facts(case: Case, record: Mapping[str, Any] | None,
               figures: Mapping[str, list]) -> _Facts:
    """The figures measured in the case that :data:`REASONS` quote, as text."""
    facts = _Facts()
    if record is None:
        return facts
    summary, extra = record["summary"], record.get("extra", {})
    settings = extra.get("settings", {})

    def put(key, value):
        if value is not None:
            facts[key] = value

    put("goal_fraction", _median_text(figures.get("goal_fraction")
                                      or figures.get("goal_fraction[h = 0.10]"), "success"))
    entry = reference.REFERENCES.get(case.reference_key) or {}
    if "goal_fraction" in entry:
        put("goal_fraction_there", _fmt(entry["goal_fraction"], "success"))
    put("episodes_to_90", _median_text(figures.get("episodes_to_90_level1")))
    put("episodes_level1", _median_text(figures.get("episodes_level1")))
    put("success_level1", _median_text(figures.get("success_level1"), "success"))
    put("episodes_allowed", _median_text(figures.get("episodes_allowed")))
    put("pseudo_goals_level1", _median_text(figures.get("pseudo_goals_level1")))
    put("states_multi", _median_text(figures.get("states_multi")))
    put("states_single", _median_text(figures.get("states_single")))
    put("final_success", _median_text(figures.get("final_success"), "success"))
    put("fitness_median", _median_text(figures.get("fitness"), "fitness"))
    put("cd_range", _span_text(extra.get("cd_range"), 2))
    put("cm_range", _span_text(extra.get("cm_range"), 2))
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
        facts["theta_range"] = f"{_median_text(low)} to {_median_text(high)} deg"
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


def _agreement_reason(check: Check, values: Sequence[Any]) -> str | None:
    """A GA choice's reason: chance only where the seeds disagree."""
    if check.rule not in ("genome", "family"):
        return None
    chosen = _flat(values)
    if check.rule == "family":
        chosen = [verdicts.family_of(g) for g in chosen]
    if not chosen:
        return None
    return "ga-ranked" if len(set(chosen)) == 1 else "ga-chance"


def reason_text(keys: str | None, facts: Mapping[str, str]) -> str:
    """The reasons ``keys`` (``"a+b"``) in words, filled in with the case's ``facts``."""
    return " ".join(REASONS[k].format_map(facts) for k in _reason_keys(keys))


def case_rows(case: Case, record: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The report's rows of one case: per check the figure, the dissertation's value, our median
    and range, the verdict by its rule (:mod:`mgap_jax.reproduction.verdicts`) with the measured
    fact it rests
    on, and the likely reason, filled in with figures measured in the case; then the figures
    recorded for every case. A better figure where the problems are not comparable
    (:func:`comparability`) is judged ``not comparable``, with the measured reason."""
    figures = measure(record) if record is not None else {}
    quick = bool(record and record.get("quick")) and case.kind == "preset"
    facts = case_facts(case, record, figures)
    apart = comparability(case, figures) if record is not None else None
    rows = []
    for check in case.checks:
        value = dissertation_value(case, check)
        values = figures.get(check.figure)
        missing = "fell" if case.chapter == "ch7" else "not reached"
        entry = {"figure": check.figure, "label": check.label, "rule": check.rule,
                 "row": check.row or (case.rows[0] if case.rows else None),
                 "dissertation": _jsonable(value), "dissertation_text":
                     _dissertation_text(check, value), "qualitative": check.ref is None}
        if values is None:
            entry.update(values=None, median="not run" if record is None else "not measured",
                         range="-", verdict="not run" if record is None else "not measured",
                         reason=None, reason_text="", detail=None)
        else:
            outcome = verdicts.judge_detail(check.rule, value, values, check.param)
            verdict, reason = outcome.verdict, None
            if verdict == verdicts.BETTER and apart is not None:
                verdict = verdicts.NOT_COMPARABLE
            if verdict != verdicts.WITHIN:
                keys = [k for k in _reason_keys(check.reason)]
                chance = _agreement_reason(check, values)
                if chance:
                    keys.append(chance)
                reason = "+".join(keys) or None
            if check.rule == "thermals":  # the detail is "here a, b; there a, b"
                median = (outcome.detail or "").split(";")[0].removeprefix("here ")
                spread = "the same for every seed"
            else:
                median, spread = _measured_text(check.rule, values, missing)
            if outcome.detail and check.rule not in ("genome", "family", "best", "thermals"):
                spread = f"{spread} ({outcome.detail})"
            row_facts = _Facts(facts)
            if check.rule in ("genome", "family") and outcome.detail:
                row_facts["choice_agreement"] = outcome.detail
            text = reason_text(reason, row_facts) if reason else ""
            if verdict == verdicts.NOT_COMPARABLE:
                text = f"Not comparable: {apart}. {text}".strip()
            entry.update(values=_jsonable(list(values)), median=median, range=spread,
                         verdict=verdict, reason=reason, reason_text=text,
                         detail=outcome.detail,
                         quick=quick and verdict != verdicts.WITHIN)
        rows.append(entry)
    judged = {check.figure for check in case.checks}
    for figure, label, rule in _RECORDED.get(record["kind"] if record else "", ()):
        if figure in figures and figure not in judged:
            median, spread = _measured_text(rule, figures[figure], "not reached")
            rows.append({"figure": figure, "label": label, "rule": None, "row": None,
                         "dissertation": None, "dissertation_text": "-", "qualitative": False,
                         "values": _jsonable(list(figures[figure])), "median": median,
                         "range": spread, "verdict": "recorded", "reason": None,
                         "reason_text": "", "detail": None})
    return rows


def machine() -> dict[str, Any]:
    """Where the reproduction ran: platform, CPUs, Python, JAX and its devices."""
    import jax

    return {"platform": platform.platform(), "processor": platform.processor() or
            platform.machine(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "jax": jax.__version__, "devices": [str(d) for d in jax.devices()]}


def report(records: Mapping[str, Mapping[str, Any] | None], cases: Sequence[Case],
           meta: Mapping[str, Any], failures: Mapping[str, str] | None = None,
           images: Mapping[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """The report (``report.json``) of the ``cases`` from their ``records`` (``None`` or absent:
    not run), with ``meta`` (what was asked, the machine, the wall time)."""
    failures = failures or {}
    images = images or {}
    out_cases = []
    totals = Counter()
    for case in cases:
        record = records.get(case.name)
        rows = case_rows(case, record)
        verdicts = _ordered(Counter(r["verdict"] for r in rows if r["rule"] is not None))
        totals.update(verdicts)
        out_cases.append({
            "name": case.name, "chapter": case.chapter, "title": case.title,
            "preset": case.preset, "data": case.data, "noise": case.noise,
            "spec_rows": list(case.rows),
            "source": reference.REFERENCES.get(case.reference_key, {}).get("source"),
            "note": reference.REFERENCES.get(case.reference_key, {}).get("note"),
            "outcome": reference.REFERENCES.get(case.reference_key, {}).get("outcome"),
            "seeds": record["seeds"] if record else None,
            "wall_seconds": record["wall_seconds"] if record else None,
            "error": failures.get(case.name),
            "verdicts": {**{v: 0 for v in VERDICTS}, **verdicts},
            "figures": rows,
            "images": [f"cases/{case.name}/{name}" for name in images.get(case.name, ())],
        })
    spec_rows = []
    chosen = {case.chapter for case in cases}
    for row in SPEC_ROWS:
        if row.chapter not in chosen:
            continue
        answers = []
        for entry in out_cases:
            figures = [f for f in entry["figures"] if f["row"] == row.key]
            if figures:
                answers.append({"case": entry["name"], "verdicts": _ordered(Counter(
                    f["verdict"] for f in figures)), "figures": [f["label"] for f in figures]})
        spec_rows.append({"key": row.key, "chapter": row.chapter, "text": row.text,
                          "cases": answers})
    return {
        **meta,
        "rules": RULES,
        "reasons": {k: v for k, v in REASONS.items()
                    if any(k in _reason_keys(f["reason"]) for c in out_cases
                           for f in c["figures"])},
        "verdicts": {v: totals.get(v, 0) for v in VERDICTS},
        "spec_rows": spec_rows,
        "cases": out_cases,
        "aliases": ALIASES,
    }


def _reason_keys(reason: str | None) -> list[str]:
    """The :data:`REASONS` keys of a check's reason (``"drag+goal-region"``: two)."""
    return reason.split("+") if reason else []


def _ordered(counts: Mapping[str, int]) -> dict[str, int]:
    """Verdict counts in the order within, better, different, then the others."""
    order = [*VERDICTS, *sorted(set(counts) - set(VERDICTS))]
    return {v: counts[v] for v in order if counts.get(v)}


def _verdict_text(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{n} {v}" for v, n in counts.items() if n) or "-"


def _table_row(*cells: Any) -> str:
    """A Markdown table row; a ``|`` inside a cell (``|theta|``) is escaped."""
    return "| " + " | ".join(str(cell).replace("|", "\\|") for cell in cells) + " |"


def markdown(data: Mapping[str, Any]) -> str:
    """``report.md``: the summary, the SPEC-RESULTS rows, each case beside the dissertation."""
    asked = data.get("arguments", {})
    machine_info = data.get("machine", {})
    lines = ["# Reproduction of Lampton (2009), Ch. IV and VII-X", ""]
    lines += [f"`mgap reproduce {' '.join(asked.get('chapters', []))} --seeds "
              f"{asked.get('seeds')}{' --quick' if asked.get('quick') else ''}`: every case as "
              "one batch of seeds, each figure the median and the min-max range over the seeds "
              "beside the dissertation's (which ran one seed).", ""]
    if asked.get("quick"):
        lines += [f"**--quick**: two seeds, reduced budgets (at most {QUICK_EPISODES} episodes "
                  "per level and region, 200 rollouts, a GA with the second gene capped at "
                  f"{QUICK_MAX_GENE}, at most {QUICK_MAX_BASIS} basis functions and 30 "
                  "generations). A smoke test of the "
                  "whole chain: its verdicts are not a reproduction, and every verdict other "
                  "than within is marked --quick.", ""]
    if machine_info:
        lines += [f"Machine: {machine_info.get('platform')}, {machine_info.get('cpu_count')} "
                  f"CPUs, Python {machine_info.get('python')}, JAX {machine_info.get('jax')} "
                  f"({', '.join(machine_info.get('devices', []))}).", ""]
    if "wall_seconds" in data:
        lines += [f"Wall time: {data['wall_seconds']:.0f} s in this invocation; the cases' own "
                  f"times add up to {data.get('cases_seconds', 0.0):.0f} s.", ""]
    totals = data["verdicts"]
    lines += [f"Verdicts over all judged figures: {_verdict_text(totals)}.", "",
              "## Summary", "",
              "| chapter | case | preset / data | SPEC-RESULTS rows | seeds | time (s) | "
              "verdicts |",
              "|---|---|---|---|---|---|---|"]
    for case in data["cases"]:
        what = f"`{case['preset']}`" if case["preset"] else (
            f"{case['data']}, noise {case['noise']:g}")
        time_text = "-" if case["wall_seconds"] is None else f"{case['wall_seconds']:.0f}"
        status = _verdict_text(case["verdicts"]) if case["seeds"] is not None else (
            f"failed: {case['error']}" if case["error"] else "not run")
        lines.append(_table_row(case["chapter"], f"[{case['name']}](#{case['name']})", what,
                                ", ".join(case["spec_rows"]) or "-", case["seeds"] or "-",
                                time_text, status))
    lines += ["", "## SPEC-RESULTS rows", "",
              "| row | what the dissertation reports | case: verdicts |", "|---|---|---|"]
    for row in data["spec_rows"]:
        answers = "; ".join(f"{a['case']}: {_verdict_text(a['verdicts'])}"
                            for a in row["cases"]) or "no case"
        lines.append(_table_row(row["key"], row["text"], answers))
    lines += ["", "## Verdict rules", ""]
    lines += [f"- **{rule}**: {text}." for rule, text in data["rules"].items()]
    lines += ["", "A figure without a rule is recorded for the reader, not judged.", ""]
    if data.get("aliases"):
        lines += ["Presets run under another name: " + ", ".join(
            f"`{a}` is `{b}`" for a, b in data["aliases"].items()) + ".", ""]
    chapter = None
    for case in data["cases"]:
        if case["chapter"] != chapter:
            chapter = case["chapter"]
            lines += [f"## {CHAPTER_TITLES.get(chapter, chapter)}", ""]
        lines += [f"### {case['name']}", "", f"{case['title']}.", ""]
        facts = []
        if case["source"]:
            facts.append(f"Dissertation: {case['source']}.")
        if case["seeds"] is not None:
            facts.append(f"{case['seeds']} seeds, {case['wall_seconds']:.0f} s; run directory "
                         f"[cases/{case['name']}](cases/{case['name']}/report.md).")
        elif case["error"]:
            facts.append(f"Failed: {case['error']}")
        else:
            facts.append("Not run.")
        lines += [" ".join(facts), ""]
        if case["outcome"]:
            lines += [f"The dissertation: {case['outcome']}.", ""]
        if case["figures"]:
            lines += ["| figure | dissertation | median | range over seeds | verdict | likely "
                      "reason |", "|---|---|---|---|---|---|"]
            for f in case["figures"]:
                reason = f.get("reason_text", "")
                if f.get("quick"):
                    reason = f"--quick (reduced budgets){'; ' if reason else ''}{reason}"
                lines.append(_table_row(f["label"], f["dissertation_text"], f["median"],
                                        f["range"], f["verdict"], reason))
            lines.append("")
        if case["note"]:
            lines += [case["note"], ""]
        if case["images"]:
            lines += [" ".join(f"[![{Path(p).stem}]({p})]({p})" for p in case["images"]), ""]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- the reproduction


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, with the umask's mode
    (:func:`mgap_jax.runs.results.write_file_atomically`)."""
    from mgap_jax.runs import results

    results.write_file_atomically(path, text)


def _spec(chapters: Sequence[str], seeds: int, quick: bool) -> dict[str, Any]:
    order = [c for c in CHAPTERS if c in set(chapters) or "all" in chapters]
    return {"version": VERSION, "chapters": order, "seeds": seeds, "quick": bool(quick)}


def check_arguments(chapters: Sequence[str], seeds: int, out: Path, quick: bool) -> dict:
    """Validate what was asked before anything is written; returns the reproduction's spec.

    Raises:
      ValueError: an unknown chapter or fewer than one seed.
      FileExistsError: ``out`` holds something other than this reproduction.
    """
    select(chapters)
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"--seeds: expected a positive number of seeds, got {seeds}")
    spec = _spec(chapters, seeds, quick)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out: {out} exists and is not a directory")
    stored = out / "reproduce.json"
    if stored.is_file():
        try:
            previous = json.loads(stored.read_text()).get("spec")
        except (OSError, ValueError):
            previous = None
        if previous != spec:
            what = _spec_text(previous)
            raise FileExistsError(f"--out: {out} holds a different reproduction ({what}); use "
                                  "another directory")
    elif out.is_dir() and any(out.iterdir()):
        raise FileExistsError(f"--out: {out} exists and is not a reproduction directory")
    return spec


def _spec_text(spec: Mapping[str, Any] | None) -> str:
    if not isinstance(spec, Mapping):
        return "unreadable reproduce.json"
    return (f"{' '.join(spec.get('chapters', []))}, {spec.get('seeds')} seeds"
            f"{', quick' if spec.get('quick') else ''}")


def load_record(directory: Path) -> dict[str, Any] | None:
    """A finished case's record (``case.json``), or ``None`` when it is not finished."""
    path = Path(directory) / "case.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _images(directory: Path) -> list[str]:
    return sorted(p.name for p in Path(directory).glob("*.png"))


Runner = Callable[..., dict]


def reproduce(chapters: Sequence[str], seeds: int, out: str | Path, *, quick: bool = False,
              figures: bool = True, progress: Any = None, runner: Runner = run_case,
              cases: Sequence[Case] | None = None) -> dict[str, Any]:
    """Run every case of ``chapters`` with ``seeds`` seeds into ``out`` and write the report.

    A case already finished in ``out`` (``cases/NAME/case.json``) is not run again; a case that
    fails is reported with its error and the others go on (a rerun tries it again).

    Args:
      chapters: ``["all"]`` or chapters of :data:`CHAPTERS`.
      seeds: seeds per case, learned as one batch.
      out: the reproduction directory.
      quick: two seeds' worth of reduced budgets (:func:`case_config`).
      figures: draw the runs' figures.
      progress: a :class:`ProgressBar` (or ``None``).
      runner: runs one case (:func:`run_case`; tests pass a cheaper one).
      cases: the cases to run (default: :func:`select` of ``chapters``).

    Returns:
      The report (as ``report.json``).
    """
    began = time.perf_counter()
    out = Path(out)
    spec = check_arguments(chapters, seeds, out, quick)
    cases = list(cases) if cases is not None else select(chapters)
    info = machine()
    stored = out / "reproduce.json"
    if not stored.is_file():
        _write_text(stored, dumps_json({"spec": spec, "cases": [c.name for c in cases],
                                        "machine": info,
                                        "started": time.strftime("%Y-%m-%d %H:%M:%S")}))
    (out / "cases").mkdir(exist_ok=True)
    records: dict[str, dict] = {}
    failures: dict[str, str] = {}
    images: dict[str, list[str]] = {}
    if progress is not None:
        progress.start(len(cases))
    for case in cases:
        target = out / "cases" / case.name
        record = load_record(target)
        if record is None:
            if target.exists():  # not finished (cannot happen through the rename; be safe)
                shutil.rmtree(target)
            if progress is not None:
                progress.case(case.name)
            from mgap_jax.runs import results

            results.remove_stale(out / "cases", case.name)  # a killed run's staging
            staging = Path(tempfile.mkdtemp(prefix=results.staging_prefix(case.name),
                                            dir=out / "cases"))
            try:
                record = runner(case, seeds, quick, staging, figures=figures, progress=progress)
                _write_text(staging / "case.json", dumps_json(record))
                results.apply_umask(staging)
                os.replace(staging, target)
            except Exception as error:  # noqa: BLE001 - one failed case must not stop the rest
                shutil.rmtree(staging, ignore_errors=True)
                first = str(error).splitlines()[0] if str(error) else ""
                failures[case.name] = f"{type(error).__name__}: {first}"
                record = None
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
        if record is not None:
            records[case.name] = record
            images[case.name] = _images(target)
        if progress is not None:
            progress.done(case.name, failed=case.name in failures)
    meta = {"arguments": {"chapters": spec["chapters"], "seeds": seeds, "quick": quick},
            "machine": info, "wall_seconds": time.perf_counter() - began,
            "cases_seconds": sum(r["wall_seconds"] for r in records.values()),
            "failed": failures}
    data = report(records, cases, meta, failures, images)
    _write_text(out / "report.json", dumps_json(data))
    _write_text(out / "report.md", markdown(data))
    return data


class ProgressBar:
    """One tqdm bar over the whole reproduction (stderr): cases done of all, the current case,
    its level and the episodes learned in it. Implements :class:`mgap_jax.runs.driver.Progress`."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self.bar = None
        self.current = ""
        self.detail = ""
        self.episodes = 0

    def start(self, total: int) -> None:
        if self.quiet:
            return
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc="reproduce", unit="case", dynamic_ncols=True,
                        file=sys.stderr)

    def case(self, name: str) -> None:
        self.current, self.detail, self.episodes = name, "", 0
        self._show()

    def level(self, level: int, n_regions: int, total_episodes: int) -> None:
        self.detail = f"level {level}, {n_regions} ROI{'s' if n_regions > 1 else ''}"
        self._show()

    def task(self, label: str, total_episodes: int) -> None:
        self.detail = label
        self._show()

    def advance(self, episodes: int, success: float) -> None:
        self.episodes += int(episodes)
        self._show()

    def done(self, name: str, failed: bool = False) -> None:
        if self.bar is not None:
            if failed:
                self.bar.write(f"reproduce: {name} failed (see the report)", file=sys.stderr)
            self.bar.update(1)

    def _show(self) -> None:
        if self.bar is not None:
            parts = [self.current, self.detail, f"{self.episodes:,} ep" if self.episodes else ""]
            self.bar.set_postfix_str(", ".join(p for p in parts if p))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# ----------------------------------------------------------------------------- the command


def _handle(args) -> int:
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick
                                                       else DEFAULT_SEEDS)
    chapters = args.chapters or ["all"]
    out = Path(args.out)
    check_arguments(chapters, seeds, out, args.quick)  # before anything is written
    bar = ProgressBar(args.quiet)
    try:
        data = reproduce(chapters, seeds, out, quick=args.quick, figures=not args.no_figures,
                         progress=bar)
    except KeyboardInterrupt:
        bar.close()
        print(f"mgap: interrupted; the finished cases are kept in {out / 'cases'}; rerun the "
              "same command to go on", file=sys.stderr)
        return 130
    finally:
        bar.close()
    if not args.quiet:
        print(f"{len(data['cases'])} cases, {_verdict_text(data['verdicts'])}; "
              f"{data['wall_seconds']:.0f} s")
        print(f"report: {out / 'report.md'}")
    if data["failed"]:
        for name, error in data["failed"].items():
            print(f"mgap: case {name} failed: {error}", file=sys.stderr)
        return 1
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``mgap reproduce`` on the ``mgap`` command's subparsers; returns its parser."""
    parser = subparsers.add_parser(
        "reproduce", help="run every case of the dissertation's chapters with several seeds and "
        "write a report against its tables",
        description="Run the cases of Ch. IV and VII-X (every preset), each as one batch of "
        "seeds, and write DIR/report.md and report.json: each figure of SPEC-RESULTS beside the "
        "dissertation's, with a verdict. Rerun the same command to continue an interrupted "
        "reproduction.")
    parser.add_argument("chapters", nargs="*", metavar="CHAPTER",
                        help=f"all (default) or one or more of {', '.join(CHAPTERS)}")
    parser.add_argument("--seeds", type=int, help=f"seeds per case (default {DEFAULT_SEEDS}; "
                        f"{QUICK_SEEDS} with --quick)")
    parser.add_argument("--out", required=True, help="the reproduction directory")
    parser.add_argument("--quick", action="store_true",
                        help="two seeds and reduced budgets: a smoke test, not a reproduction")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    parser.set_defaults(handler=_handle)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``mgap reproduce ...`` on its own (``python -m mgap_jax.reproduction.reproduce ARGS``), with
    the
    command's one-line errors."""
    from mgap_jax.config import ConfigError

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "reproduce":
        argv.insert(0, "reproduce")
    top = argparse.ArgumentParser(prog="mgap")
    add_parser(top.add_subparsers(dest="command", required=True))
    args = top.parse_args(argv)
    runtime.configure()
    runtime.enable_compilation_cache()
    try:
        return args.handler(args)
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"mgap: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
