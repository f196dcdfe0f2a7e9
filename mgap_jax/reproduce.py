"""Reproduce the dissertation: every case of Ch. IV and VII-X, several seeds, one report.

``mgap reproduce [all|ch4|ch7|ch8|ch9|ch10] --seeds N --out DIR [--quick]`` runs the cases of
:data:`CASES` for the chapters asked, each as one batch of ``N`` seeds (the presets' learning runs,
studies and pendulum runs through :mod:`mgap_jax.driver`, :mod:`mgap_jax.study` and
:mod:`mgap_jax.dynamic`; the Ch. IV illustrations through :mod:`mgap_jax.approximation`), and
writes a report that lines every figure of ``SPEC-RESULTS.md`` (:data:`SPEC_ROWS`) up against
the dissertation's value (:data:`mgap_jax.reference.REFERENCES`, the one place its numbers are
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

from mgap_jax import reference
from mgap_jax.results import dumps_json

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


@dataclass(frozen=True)
class SpecRow:
    """One row (or stated figure) of ``SPEC-RESULTS.md``."""

    key: str
    chapter: str
    text: str


SPEC_ROWS: tuple[SpecRow, ...] = (
    SpecRow("ch4/quadratic-exact", "ch4",
            "2x^2 + x - 3, exact: 0111001 (spline, 11 knots), fitness 6.48e-29"),
    SpecRow("ch4/quadratic-noisy", "ch4",
            "2x^2 + x - 3, noise sd 0.001: 0000010 (polynomial, degree 2), fitness 1.34e-26 "
            "(as printed)"),
    SpecRow("ch4/rosenbrock-exact", "ch4",
            "Rosenbrock, exact: 0000100 (polynomial, degree 4), fitness 2.23e-23"),
    SpecRow("ch4/rosenbrock-noisy", "ch4",
            "Rosenbrock, noise sd 0.001: 0001111 (polynomial, degree 15), fitness 9.03e-7"),
    SpecRow("ch4/generations", "ch4", "Runs stopped after 51 generations"),
    SpecRow("ch7/aag", "ch7",
            "AAG controller: |theta| <= 0.3 deg within 5 s, |theta_d| < 0.5 deg/s for the rest "
            "of 300 s (6000 steps)"),
    SpecRow("ch7/q", "ch7",
            "Q-only controller: balances within |theta| <= 2 deg but oscillates between about "
            "-1 and +2 deg with theta_d near 8 deg/s"),
    SpecRow("ch8/q-cl", "ch8",
            "Q, cl >= 0.4 (alpha 2): 4131 vertices at h = 0.1; 5000 episodes; 90 % success by "
            "1600, ~100 % by 2600"),
    SpecRow("ch8/q-cd", "ch8",
            "Q, cl >= 0.4, cd <= 0.003: 5000 episodes; 90 % by 600, ~100 % by 2000"),
    SpecRow("ch8/q-cm", "ch8",
            "Q, + cm_le <= 0.87: 5000 episodes; 90 % by 1400, ~100 % by 1600; two goal regions"),
    SpecRow("ch8/spacing", "ch8",
            "Q, spacing study (Table XX): non-goal states 3379 / 530 / 153 / 45 at h = 0.1 / "
            "0.25 / 0.5 / 1.0; annealed epsilon best: 96-100 % within 200 (h = 1) to 800 "
            "(h = 0.1) episodes"),
    SpecRow("ch8/4-states", "ch8", "Q, 4 states: 10000 episodes; 92-96 % success for the four "
            "goals"),
    SpecRow("ch8/aag-restart", "ch8",
            "AAG, restart per level, sparse reward: 90000 episodes; fails (stuck regions)"),
    SpecRow("ch8/aag", "ch8",
            "AAG, kept knowledge, gradient reward: 8881 / 100651 states (35524 / 402604 pairs); "
            "15000 episodes; levels 1-2 converge within 400, level 3 > 98 % after about 1200; "
            "final > 99 %"),
    SpecRow("ch8/aag-pc", "ch8",
            "AAG + PC: 8129 / 100651 states; 10800 / 15000 episodes (28 % fewer); level 1 at "
            "100 % within 200 but dpi kept it to 5000"),
    SpecRow("ch8/mgap", "ch8",
            "MGAP: 8600 / 15000 episodes (42.6 % fewer); level 1 stopped at 2400, level 2 at "
            "3600; level 3 at 96 % at its budget"),
    SpecRow("ch8/mgap-genomes", "ch8",
            "MGAP bit strings (Table XXX): level 1 all 1001111 (linear RBF, 289 centres); level "
            "3 cubic RBFs with 256 or 289 centres"),
    SpecRow("ch8/mgap-storage", "ch8",
            "MGAP stored numbers: 1635 (final approximation) vs 32516 pairs (95 % less)"),
    SpecRow("ch8/regions", "ch8",
            "Regions: level 2 thickness 10-18 %, camber 2.0-3.0 %; level 3 camber 2.1-2.5 %"),
    SpecRow("ch9/aag-pc", "ch9",
            "Wing AAG + PC: 927 / 69615 states (7416 / 556920 pairs); 2200 / 15000 episodes "
            "(85 %)"),
    SpecRow("ch9/ga-pc", "ch9",
            "Wing GA + PC, level 1, gene <= 6: 800 / 5000 episodes (84 %); linear RBFs with 1296 "
            "or 4096 centres"),
    SpecRow("ch10/one-pc", "ch10", "One thermal 2-D, PC: 800 / 5000 episodes"),
    SpecRow("ch10/one-aag-pc", "ch10",
            "One thermal 2-D, AAG + PC: 2539 / 251001 states; 1600 / 15000 episodes (89 %)"),
    SpecRow("ch10/one-mgap", "ch10",
            "One thermal 2-D, MGAP: 2783 states; 2400 / 15000 episodes (84 %); storage 1362 vs "
            "11132"),
    SpecRow("ch10/five-pc", "ch10", "Five thermals 2-D, PC: 1200 / 5000 episodes"),
    SpecRow("ch10/five-aag-pc", "ch10",
            "Five thermals 2-D, AAG + PC: 7845 / 251001 states; 5600 / 90000 episodes (93.7 %): "
            "level 1 1400, level 2 5 x 600, level 3 3 x 400"),
    SpecRow("ch10/several-mgap", "ch10",
            "Several thermals 2-D, MGAP: 10796 states; 5000 / 85000 episodes (94 %): 1400, "
            "4 x 600, 3 x 400"),
    SpecRow("ch10/3d-aag-pc", "ch10",
            "Several thermals 3-D, AAG + PC: 4679 / 62197 states; 6600 / 80000 episodes "
            "(91.8 %): 2200, 4 x 800, 2 x 600"),
    SpecRow("ch10/3d-ga-pc", "ch10", "Several thermals 3-D, GA + PC: 600 / 5000 episodes (88 %)"),
)

# ----------------------------------------------------------------------------- verdict rules

RULES: dict[str, str] = {
    "fewer": "episodes, stored numbers, the pendulum's swing (smaller is better): within if the "
             "dissertation's value "
             "lies in our min-max range over the seeds or our median is within +-25 % of it; "
             "otherwise better if our median is smaller, different if larger",
    "count": "counts (states, pairs, vertices, regions, episodes allowed, generations): within "
             "if the value lies in our range or our median is within +-25 % of it; otherwise "
             "different",
    "more": "reductions (larger is better): within if the value lies in our range or our median "
            "is within 5 percentage points of it; otherwise better if larger, different if "
            "smaller",
    "success": "success rates: within if our median lies in the dissertation's figure widened "
               "by 2 percentage points on each side (a single value v: v - 2 to v + 2 points); "
               "better if above, different if below",
    "at_most": "a bound the dissertation's controller kept (|theta| <= 0.3 deg, no fall): "
               "within if our median keeps it, different if not (a run that fell counts as "
               "exceeding every bound)",
    "about": "an approximate figure ('about -1 deg', 'near 8 deg/s'): within if our median is "
             "within +-25 % or +-0.5 of it (whichever is wider), different otherwise",
    "fitness": "GA fitness (MSE): where the dissertation's is at round-off (below 1e-18), within "
               "if our median is below 1e-18 too; otherwise within if the value lies in our "
               "range or within a factor of 2 of our median, better if our median is smaller, "
               "different if larger",
    "genome": "a bit string: within if it is the one our runs chose most often (over seeds and "
              "actions), different otherwise",
    "family": "a basis family: within if it is the family our runs chose most often (over seeds "
              "and actions), different otherwise",
    "regions": "Regions Of Interest: within if the bounding box of our regions at that level "
               "lies within one coarser-level spacing (the ROI padding of SPEC 3) of the "
               "dissertation's on every bound, different otherwise",
    "fails": "qualitative, 'fails': within if our median final success is below 90 %, different "
             "if the variant learns a working controller",
    "partial": "qualitative, 'mostly reaches the goal, stuck in places': within if 50 % <= our "
               "median final success < 98 %, better if >= 98 %, different if below 50 %",
    "best": "qualitative, the best variant: within if our best (fewest episodes until every "
            "spacing reaches 95 % success) is the dissertation's, different otherwise",
    "met": "qualitative, the goal series: within if every goal of every series is met within "
           "the given number of decisions, different otherwise",
    "ran": "qualitative: the dissertation could not run this case; better if it ran here to a "
           "final success",
}
VERDICTS = ("within", "better", "different")

REASONS: dict[str, str] = {
    "exploration": "The dissertation does not give the exploration schedule of these runs; the "
                   "presets anneal epsilon from 1 to 0.1 over 1000 episodes (a decision), which "
                   "sets how fast success rises and at which pause PC stops a level.",
    "goal-region": "cl >= 0.4 at alpha = 2 deg holds here wherever the camber exceeds about "
                   "1.3 % (as thin-airfoil theory has it), at about three quarters of the "
                   "vertices; Table XX's non-goal counts (3379 of 4131 at h = 0.1) put the "
                   "dissertation's goal region at a fifth of them. With a larger goal region "
                   "the episodes are shorter and success comes sooner.",
    "pc-stop": "PC stops a level at the first pause where both criteria hold (SPEC 5); the "
               "dissertation's level 1 kept changing its policy by more than 5 % until its "
               "budget, which the policies here do not.",
    "thermal-field": "The dissertation's updraft field is not given beyond the centres it lists; "
                     "the preset's field (field_seed = 3, Allen's rule for the count) has its "
                     "own thermals, so the regions, their number and the state counts follow it.",
    "one-thermal": "The single thermal is placed where the dissertation's regions lie with a gain "
                   "chosen for it (its draw is not given); the pseudo-goals, regions and state "
                   "counts follow from that placement.",
    "allowed-sum": "The dissertation's total of episodes allowed is not the sum of its own "
                   "per-level allowances (5000 per region: 45000, 40000, 35000); the package "
                   "allows 5000 per region learned, so its total and reduction are smaller.",
    "drag": "The panel method is inviscid: its pressure drag (0.0013-0.0027) meets cd <= 0.003 "
            "everywhere, so the goal region is case 1's (SPEC-ENVS 6.2; the dissertation's drag "
            "model is not given).",
    "moment": "cm_le lies between -0.38 and -0.06 over the space, so cm_le <= 0.87 holds "
              "everywhere: one goal region, not two (the dissertation's moment reference is not "
              "given).",
    "panel-code": "The level-1 pseudo-goals depend on cl to a fraction of a per cent (SPEC-ENVS "
                  "6.2): where this panel code differs slightly from the dissertation's, the "
                  "level-2 region splits or shrinks along thickness, and the counts follow.",
    "ga-exact": "Exact data: several genomes fit to round-off (polynomials of degree >= 2 or 4, "
                "splines, interpolation on enough knots); which the GA meets first is chance.",
    "ga-overfit": "The fitness is the mean squared error alone (Eq. 4.8): on noisy data the "
                  "largest bases also fit part of the noise and score best (the size penalty "
                  "of Rec. 5 is off), so the GA's choice among near-equal fits varies with the "
                  "draw of the noise and of the GA.",
    "ga-choice": "The GA chooses from the learned action values, which differ between runs and "
                 "from the dissertation's; several basis sets fit about equally well.",
    "printed": "The printed fitness is far below the variance of the added N(0, 0.001) noise "
               "(1e-6), which no fit can beat without following the noise.",
    "storage-count": "The package counts what a fit stores (its weights or knot values and its "
                     "bounding box; the uniform grid of centres follows from the box), per "
                     "region of every level, plus two numbers per vertex whose greedy action "
                     "the fits do not keep and the pairs of any table a region kept; the "
                     "dissertation counts the weights and each distinct centre location once, "
                     "for the final level's approximation (Tables XXXI, XLIII).",
    "gene-cap": "The second gene is capped at 6 here (thermal-3d-ga): the 16^3 nodes of Table LV "
                "are out of reach (thermal-3d-ga-full allows them), the approximated policy is "
                "coarser and PC may not stop the level.",
    "wing-count": "The finest full grid the parameters give is 29 x 17 x 13 x 21 = 134,589 "
                  "vertices; Table XXXV's 69,615 is a finest span spacing of 0.5 m (SPEC-ENVS "
                  "6.3).",
    "wing-model": "The dissertation's wing model is not given beyond the method (SPEC-ENVS 6.3): "
                  "where (CL/CD)max lies and which vertices are within gr of it differ, and so "
                  "do the regions, counts and episodes.",
    "pendulum": "The pendulum's exploration schedule (epsilon 1 -> 0 over 4000 episodes) and its "
                "episode starts (at rest in the level's outer region) are decisions (README); "
                "the learned controller's balance depends on them.",
    "greedy-mc": "The Monte Carlo here follows the greedy policy; the dissertation evaluated the "
                 "four-state goals with 5 % random actions.",
    "restart": "With 30000 episodes per level the restarted levels learn here; the dissertation "
               "found stuck regions (Fig. 48), for reasons it does not analyse beyond the "
               "reward.",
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
    """

    name: str
    chapter: str
    title: str
    rows: tuple[str, ...]
    checks: tuple[Check, ...]
    preset: str | None = None
    data: str | None = None
    noise: float = 0.0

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


def _regions(tolerances: Mapping[int, float], reason: str, row: str | None = None):
    return tuple(Check(f"regions_level{j}", f"level {j} regions", "regions", ref=f"regions[{j}]",
                       param=tol, reason=reason, row=row) for j, tol in tolerances.items())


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
                title=f"morphing airfoil, Q alone ({name})")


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
         )),
    Case(name="airfoil-4d", chapter="ch8", preset="airfoil-4d", rows=("ch8/4-states",),
         title="morphing airfoil, four states, four cl goals and the goal series",
         checks=(
             Check("budget_episodes", "episodes", "count", ref="episodes_allowed"),
             *(Check(f"final_success[{goal}]", f"final success, {goal}", "success",
                     ref="success_range", reason="greedy-mc")
               for goal in ("cl >= 0.4", "cl = 0.0", "cl = -0.2", "cl = 0.2")),
             Check("series_steps_max", "goal series: most decisions to meet a goal", "met",
                   claim="every goal met within a few decisions", param=10),
         )),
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
         rows=("ch8/aag", "ch8/regions"),
         title="morphing airfoil, AAG with knowledge kept, gradient reward",
         checks=(
             *_states("panel-code", pairs=True),
             Check("episodes_allowed", "episodes allowed", "count", ref="episodes_allowed",
                   reason="panel-code"),
             *_per_level((1, 2, 3), "exploration", what="episodes_to_98_level",
                         ref="episodes_to_98", label="level {j}: episodes to 98 % success"),
             Check("final_success", "final success", "success", ref="final_success"),
             *_regions({2: 0.5, 3: 0.1}, "panel-code", row="ch8/regions"),
         )),
    Case(name="airfoil-aag-pc", chapter="ch8", preset="airfoil-aag-pc",
         rows=("ch8/aag-pc", "ch8/regions"),
         title="morphing airfoil, AAG + PC (also the preset `airfoil`)",
         checks=(
             *_states("panel-code"),
             *_totals(allowed_reason="panel-code", reason="pc-stop"),
             *_per_level((1,), "pc-stop"),
             *_per_level((1,), "exploration", what="episodes_to_99_level", ref="episodes_to_100",
                         label="level {j}: episodes to about 100 % (>= 99 %) success"),
             *_regions({2: 0.5, 3: 0.1}, "panel-code", row="ch8/regions"),
         )),
    Case(name="airfoil-mgap", chapter="ch8", preset="airfoil-mgap",
         rows=("ch8/mgap", "ch8/mgap-genomes", "ch8/mgap-storage", "ch8/regions"),
         title="morphing airfoil, full MGAP (Q + AAG + GA + PC)",
         checks=(
             *_totals(allowed_reason="panel-code", reason="ga-choice"),
             *_per_level((1, 2, 3), "exploration"),
             Check("success_level3", "level 3 success at its end", "success",
                   ref="success_per_level[2]", reason="exploration"),
             Check("genomes_level1", "level 1 bit strings", "genome", ref="genomes_level1",
                   reason="ga-choice", row="ch8/mgap-genomes"),
             Check("genomes_level1", "level 1 basis family", "family", ref="first_families",
                   reason="ga-choice", row="ch8/mgap-genomes"),
             Check("genomes_final", "final level basis family", "family", ref="final_families",
                   reason="ga-choice", row="ch8/mgap-genomes"),
             Check("stored_final", "stored numbers of the final approximation", "fewer",
                   ref="stored_numbers", reason="storage-count", row="ch8/mgap-storage"),
             Check("pairs_multi", "state-action pairs", "count", ref="pairs_multi",
                   reason="panel-code", row="ch8/mgap-storage"),
             Check("stored_reduction", "storage against the pairs", "more",
                   ref="stored_reduction", reason="storage-count", row="ch8/mgap-storage"),
             *_regions({2: 0.5, 3: 0.1}, "panel-code", row="ch8/regions"),
         )),
    # ------------------------------------------------------------------ Ch. IX
    Case(name="wing-aag-pc", chapter="ch9", preset="wing-aag-pc", rows=("ch9/aag-pc",),
         title="morphing wing, (CL/CD)max, AAG + PC",
         checks=(
             *_states("wing-model", pairs=True, single_reason="wing-count"),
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
         checks=(*_states("one-thermal"), *_totals(reason="exploration"),
                 *_regions({2: 50.0, 3: 10.0}, "one-thermal"))),
    Case(name="thermal-2d-mgap", chapter="ch10", preset="thermal-2d-mgap",
         rows=("ch10/one-mgap",), title="one thermal in 2-D, full MGAP",
         checks=(
             *_states("one-thermal", single=False, pairs=True),
             *_totals(reason="exploration"),
             Check("stored_final", "stored numbers of the final approximation", "fewer",
                   ref="stored_numbers", reason="storage-count"),
             Check("genomes_final", "final level basis family", "family", ref="final_families",
                   reason="ga-choice"),
         )),
    Case(name="thermal-2d-multi-pc", chapter="ch10", preset="thermal-2d-multi-pc",
         rows=("ch10/five-pc",), title="several thermals in 2-D, Q + PC",
         checks=_totals(reduction=False, reason="exploration")),
    Case(name="thermal-2d-multi", chapter="ch10", preset="thermal-2d-multi",
         rows=("ch10/five-aag-pc",), title="several thermals in 2-D, Q + AAG + PC",
         checks=(
             *_states("thermal-field"),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_per_level((1, 2, 3), "thermal-field"),
             *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                         label="level {j} regions", rule="count"),
             *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                         ref="episodes_per_roi", label="level {j} episodes per region"),
         )),
    Case(name="thermal-2d-multi-mgap", chapter="ch10", preset="thermal-2d-multi-mgap",
         rows=("ch10/several-mgap",), title="several thermals in 2-D, full MGAP",
         checks=(
             *_states("thermal-field", single=False),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_per_level((1, 2, 3), "thermal-field"),
             *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                         label="level {j} regions", rule="count"),
             *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                         ref="episodes_per_roi", label="level {j} episodes per region"),
         )),
    Case(name="thermal-3d", chapter="ch10", preset="thermal-3d", rows=("ch10/3d-aag-pc",),
         title="several thermals in 3-D, Q + AAG + PC",
         checks=(
             *_states("thermal-field"),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_per_level((1, 2, 3), "thermal-field"),
             *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                         label="level {j} regions", rule="count"),
             *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                         ref="episodes_per_roi", label="level {j} episodes per region"),
         )),
    Case(name="thermal-3d-ga-full", chapter="ch10", preset="thermal-3d-ga-full",
         rows=("ch10/3d-ga-pc",), title="several thermals in 3-D, Q + GA + PC, all genes",
         checks=(*_totals(reason="exploration"),
                 Check("genomes_final", "basis family", "family", ref="final_families",
                       reason="ga-choice"))),
    Case(name="thermal-3d-ga", chapter="ch10", preset="thermal-3d-ga", rows=("ch10/3d-ga-pc",),
         title="several thermals in 3-D, Q + GA + PC, gene <= 6",
         checks=(*_totals(reason="gene-cap"),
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
    from mgap_jax import presets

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
    import jax

    from mgap_jax import approximation

    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    images = []
    try:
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
    finally:
        jax.config.update("jax_enable_x64", previous)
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
        from mgap_jax import driver, dynamic, results, study

        config = case_config(case, seeds, quick)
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
    return {"case": case.name, "kind": kind, "preset": case.preset, "seeds": seeds,
            "quick": quick, "summary": json.loads(dumps_json(summary)), "extra": extra,
            "wall_seconds": time.perf_counter() - began}


# ----------------------------------------------------------------------------- measuring


def _family(bits: str) -> str:
    from mgap_jax import basis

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
    levels = summary.get("levels", [])
    if levels:
        first = levels[0]["rois"]
        out["vertices"] = [first[0].get("vertices")]
        if all("pseudo_goals" in r for r in first):
            out["non_goal_states"] = [sum(r["vertices"] - r["pseudo_goals"] for r in first)]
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
        if "pairs_multi" in summary:
            out["stored_reduction"] = [1.0 - s / summary["pairs_multi"]
                                       for s in out["stored_final"]]
    if "goal_regions" in extra:
        out["goal_regions"] = [extra["goal_regions"]]
    return out


def _study_figures(summary: Mapping[str, Any]) -> dict[str, list]:
    out: dict[str, list] = {"budget_episodes": [summary["budget_episodes"]]}
    for variant in summary["problem_variants"]:
        out[f"non_goal_states[{variant['name']}]"] = [variant["non_goal_states"]]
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
        return _study_figures(summary)
    if kind == "dynamic":
        return _dynamic_figures(summary, extra)
    if kind == "fit":
        return _fit_figures(summary)
    raise ValueError(f"record: unknown kind {kind!r}")


# ----------------------------------------------------------------------------- verdicts


def dissertation_value(case: Case, check: Check) -> Any:
    """The dissertation's value of ``check`` from :data:`mgap_jax.reference.REFERENCES`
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


def _median(values: Sequence[Any], missing: float = float("inf")) -> float | None:
    """The median with ``None`` counted as ``missing`` (never reached: worse than any)."""
    if not values:
        return None
    value = float(np.median(_numbers(values, missing)))
    return value if np.isfinite(value) else None


def _within_range(value: float, low: float | None, high: float | None) -> bool:
    return low is not None and high is not None and low <= value <= high


def _flat(values: Sequence[Any]) -> list[Any]:
    out = []
    for v in values:
        out.extend(v if isinstance(v, list | tuple) else [v])
    return out


def _union(boxes) -> list[list[float]] | None:
    if not boxes:
        return None
    boxes = np.asarray(boxes, float)
    return np.stack([boxes[:, :, 0].min(axis=0), boxes[:, :, 1].max(axis=0)], axis=-1).tolist()


def judge(rule: str, value: Any, values: Sequence[Any], param: float | None = None) -> str:
    """The verdict (``within``, ``better`` or ``different``) of measured ``values`` (one per seed)
    against the dissertation's ``value`` by ``rule`` (:data:`RULES`)."""
    if rule in ("genome", "family"):
        chosen = _flat(values)
        if rule == "family":
            chosen = [_family(g) for g in chosen]
        common = Counter(chosen).most_common(1)
        return "within" if common and common[0][0] == value else "different"
    if rule == "regions":
        ours, theirs = _union(values[0] if values else []), _union(value)
        if ours is None or theirs is None:
            return "different"
        close = np.abs(np.subtract(ours, theirs)) <= (param or 0.0) + 1e-9
        return "within" if bool(close.all()) else "different"
    if rule == "best":
        return "within" if values and value in values[0] else "different"
    if rule == "met":
        median = _median(values)
        return "within" if median is not None and median <= (param or 0) else "different"
    if rule == "ran":
        return "better" if any(v is not None for v in values) else "different"
    lower_bad = float("inf") if rule in ("fewer", "at_most", "count", "about", "fitness") \
        else float("-inf")
    numbers = _numbers(values, lower_bad)
    median = float(np.median(numbers))
    low, high = min(numbers), max(numbers)
    if rule == "fails":
        return "within" if median < 0.9 else "different"
    if rule == "partial":
        return "better" if median >= 0.98 else "within" if median >= 0.5 else "different"
    if rule == "success":
        lo, hi = (value, value) if not isinstance(value, list | tuple) else value
        if median > hi + 0.02:
            return "better"
        return "within" if median >= lo - 0.02 else "different"
    if rule == "at_most":
        return "within" if median <= value + 1e-12 else "different"
    if rule == "about":
        return "within" if abs(median - value) <= max(0.25 * abs(value), 0.5) else "different"
    if rule == "fitness":
        if value < 1e-18:
            return "within" if median < 1e-18 else "different"
        if _within_range(value, low, high) or value / 2 <= median <= 2 * value:
            return "within"
        return "better" if median < value else "different"
    if rule == "more":
        if _within_range(value, low, high) or abs(median - value) <= 0.05:
            return "within"
        return "better" if median > value else "different"
    if rule in ("fewer", "count"):
        if _within_range(value, low, high) or abs(median - value) <= 0.25 * abs(value):
            return "within"
        return "better" if rule == "fewer" and median < value else "different"
    raise ValueError(f"rule: unknown rule {rule!r}")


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


def case_rows(case: Case, record: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The report's rows of one case: per check the figure, the dissertation's value, our median
    and range, the verdict and the likely reason; then the figures recorded for every case."""
    figures = measure(record) if record is not None else {}
    quick = bool(record and record.get("quick")) and case.kind == "preset"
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
                         reason=None)
        else:
            verdict = judge(check.rule, value, values, check.param)
            median, spread = _measured_text(check.rule, values, missing)
            reason = check.reason if verdict != "within" else None
            entry.update(values=_jsonable(list(values)), median=median, range=spread,
                         verdict=verdict, reason=reason,
                         quick=quick and verdict in ("better", "different"))
        rows.append(entry)
    judged = {check.figure for check in case.checks}
    for figure, label, rule in _RECORDED.get(record["kind"] if record else "", ()):
        if figure in figures and figure not in judged:
            median, spread = _measured_text(rule, figures[figure], "not reached")
            rows.append({"figure": figure, "label": label, "rule": None, "row": None,
                         "dissertation": None, "dissertation_text": "-", "qualitative": False,
                         "values": _jsonable(list(figures[figure])), "median": median,
                         "range": spread, "verdict": "recorded", "reason": None})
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
                reason = " ".join(data["reasons"].get(k, "") for k in _reason_keys(f["reason"]))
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
    """Write ``text`` to ``path`` atomically (a temporary file renamed into place)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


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
            staging = Path(tempfile.mkdtemp(prefix=f".{case.name}.", dir=out / "cases"))
            try:
                record = runner(case, seeds, quick, staging, figures=figures, progress=progress)
                _write_text(staging / "case.json", dumps_json(record))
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
    its level and the episodes learned in it. Implements :class:`mgap_jax.driver.Progress`."""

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
    """``mgap reproduce ...`` on its own (``python -m mgap_jax.reproduce ARGS``), with the
    command's one-line errors."""
    from mgap_jax import cli
    from mgap_jax.config import ConfigError

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "reproduce":
        argv.insert(0, "reproduce")
    top = argparse.ArgumentParser(prog="mgap")
    add_parser(top.add_subparsers(dest="command", required=True))
    args = top.parse_args(argv)
    cli._enable_compilation_cache()
    try:
        return args.handler(args)
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"mgap: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
