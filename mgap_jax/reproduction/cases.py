"""The reproduction's cases: what each runs and which of its figures face the dissertation's.

A :class:`Case` is a preset run as one batch of seeds (a learning run, a study or a pendulum run)
or a Ch. IV data set fitted by the GA once per seed. Its :class:`Check` s name a measured figure
(:func:`mgap_jax.reproduction.measurement.measure`), the verdict rule that judges it
(:data:`mgap_jax.reproduction.rules.RULES`), where the dissertation's value is
(:data:`mgap_jax.reproduction.reference.REFERENCES`), the likely reason for a difference
(:data:`mgap_jax.reproduction.reasons.REASONS`) and the SPEC-RESULTS row it answers
(:data:`mgap_jax.reproduction.spec.SPEC_ROWS`). :data:`CASES` is the table, in the report's
order; :data:`RECORDED` the figures every case of a kind shows beside its checks, unjudged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

CHAPTERS = ("ch4", "ch7", "ch8", "ch9", "ch10")
CHAPTER_TITLES = {
    "ch4": "Ch. IV: the GA's function approximation",
    "ch7": "Ch. VII: the inverted pendulum",
    "ch8": "Ch. VIII: the morphing airfoil",
    "ch9": "Ch. IX: the morphing wing",
    "ch10": "Ch. X: thermal location",
}

@dataclass(frozen=True)
class Check:
    """One figure of a case beside the dissertation's.

    Attributes:
      figure: the measured figure (a key of
        :func:`mgap_jax.reproduction.measurement.measure`'s result).
      label: the figure in words.
      rule: a key of :data:`mgap_jax.reproduction.rules.RULES`.
      ref: where the dissertation's value is: a key of the case's reference entry, indexed as
        ``"episodes_per_level[1]"`` or ``"non_goal_states[h = 0.10]"``; ``None`` for a
        qualitative figure (then ``claim`` says it).
      claim: the dissertation's figure in words (in place of a number, or beside it).
      param: the rule's threshold (regions: the tolerance; met: the decisions allowed).
      reason: keys of :data:`mgap_jax.reproduction.reasons.REASONS` (``"a+b"``), the likely
        cause when the verdict is not ``within``.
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


# The state count: checked wherever the dissertation gives one for a preset case (besides a
# case's own conditions, Case.comparable).
STATES_COMPARABLE = Comparable("states_multi", "states_multi", "multi-resolution states", 0.10,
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
        """The :data:`mgap_jax.reproduction.reference.REFERENCES` entry of its figures."""
        return self.preset or self.name

    @property
    def kind(self) -> str:
        """``fit`` (a Ch. IV data set) or ``preset``."""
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


SPACINGS = ("h = 0.10", "h = 0.25", "h = 0.50", "h = 1.00")
_ANNEAL = "anneal epsilon"


def _families(row: str) -> tuple[Check, ...]:
    """The basis family the GA chose at level 1 and at the final level, for SPEC row ``row``."""
    return (
        Check("genomes_level1", "level 1 basis family", "family", ref="first_families",
              reason="ga-choice", row=row),
        Check("genomes_final", "final level basis family", "family", ref="final_families",
              reason="ga-choice", row=row),
    )

def _thermal_levels() -> tuple[Check, ...]:
    """The per-level checks of a three-level thermal case: episodes per level, regions and
    episodes per region at levels 2 and 3, and which thermals level 3 reached."""
    return (
        *_per_level((1, 2, 3), "thermal-field"),
        *_per_level((2, 3), "thermal-field", what="rois_level", ref="rois_per_level",
                    label="level {j} regions", rule="count"),
        *_per_level((2, 3), "exploration", what="episodes_per_roi_level",
                    ref="episodes_per_roi", label="level {j} episodes per region"),
        Check("regions_level3", "thermals refined to level 3 (a centre inside a level-3 "
              "region)", "thermals", ref="thermals_level3", reason="thermal-field",
              row="ch10/thermals"),
    )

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
                     ref=f"non_goal_states[{h}]", reason="goal-region") for h in SPACINGS),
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
             *_families("ch10/one-mgap-storage"),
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
             *_thermal_levels(),
         )),
    Case(name="thermal-2d-multi-mgap", chapter="ch10", preset="thermal-2d-multi-mgap",
         rows=("ch10/several-mgap", "ch10/several-mgap-storage", "ch10/thermals"),
         title="several thermals in 2-D, full MGAP",
         checks=(
             *_states("thermal-field", single=False),
             _approximated(),
             *_families("ch10/several-mgap-storage"),
             Check("pairs_multi", "multi-resolution state-action pairs", "count",
                   ref="pairs_multi", reason="thermal-field", row="ch10/several-mgap-storage"),
             *_storage(True, "ch10/several-mgap-storage"),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_thermal_levels(),
         )),
    Case(name="thermal-3d", chapter="ch10", preset="thermal-3d",
         rows=("ch10/3d-aag-pc", "ch10/thermals"),
         title="several thermals in 3-D, Q + AAG + PC",
         checks=(
             *_states("thermal-field", pairs=True),
             *_totals(allowed_reason="allowed-sum", reason="exploration"),
             *_thermal_levels(),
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

# Figures shown for every case of a kind beside its checks (measured only, not judged): per
# record kind, (figure, label, the rule whose format shows it).
RECORDED: dict[str, tuple[tuple[str, str, str], ...]] = {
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
