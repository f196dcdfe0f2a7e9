"""The rows of ``SPEC-RESULTS.md``: what the dissertation reports, one row per stated result.

Each row names the :data:`mgap_jax.reproduction.reference.REFERENCES` entry its figures come
from (:attr:`SpecRow.reference`) and says the result in words with placeholders for them
(:attr:`SpecRow.template`): the dissertation's numbers are kept once, in ``reference.py``, and a
row's text (:attr:`SpecRow.text`, what the report prints) is filled in from there. What the words
say beside a placeholder (a threshold of the problem, a table's name, a count ``reference.py``
does not hold) is prose.

A placeholder is ``{figure}`` (a key of the row's entry), ``{figure[i]}`` or ``{figure[key]}``
(an element of it), or ``{entry/figure}`` for a figure of another entry (the thermals row reads
three cases). Its format is a number as the dissertation prints it (``4131``, ``2.4``,
``9.03e-7``) unless a format spec says otherwise: ``percent`` (a fraction in per cent, ``0.426``
-> ``42.6``), ``words`` (a count, or the length of a collection, in words), ``designations``
(thermals' letters, ``(a), (b)``), ``box`` (``[[lo, hi], ...]`` as ``lo-hi x lo-hi``) or any of
Python's (``+g``, ``.1f``).
"""

from __future__ import annotations

import string
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mgap_jax.reproduction.reference import REFERENCES

_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def _number(value: Any) -> str:
    """A figure as the dissertation prints it: a whole number without a decimal point, others
    to six significant digits with a short exponent (``9.03e-7``); a text (a bit string, a
    basis family) as it is."""
    if isinstance(value, str):
        return value
    if isinstance(value, int):
        return str(value)
    value = float(value)
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    text = f"{value:g}"
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if e else text


class _Filler(string.Formatter):
    """Fills a row's placeholders from ``REFERENCES`` (see the module's docstring)."""

    def __init__(self, entry: str, references: Mapping[str, Mapping[str, Any]]):
        super().__init__()
        self.entry = entry
        self.references = references

    def get_value(self, key, args, kwargs):
        entry, _, figure = str(key).rpartition("/")
        return self.references[entry or self.entry][figure]

    def format_field(self, value, format_spec):
        if format_spec == "":
            return _number(value)
        if format_spec == "percent":
            return _number(100 * value)
        if format_spec == "words":
            return _WORDS[value if isinstance(value, int) else len(value)]
        if format_spec == "designations":
            return ", ".join(f"({name})" for name in value)
        if format_spec == "box":
            return " x ".join(f"{_number(lo)}-{_number(hi)}" for lo, hi in value)
        return format(value, format_spec)


@dataclass(frozen=True)
class SpecRow:
    """One row (or stated figure) of ``SPEC-RESULTS.md``.

    Attributes:
      key: the row's name (``chapter/what``), which a case's checks answer (``Check.row``).
      chapter: one of the reproduction's chapters.
      reference: the ``REFERENCES`` entry its placeholders read.
      template: the result in words, with placeholders for the dissertation's figures.
    """

    key: str
    chapter: str
    reference: str
    template: str

    @property
    def text(self) -> str:
        """The row in words, its figures filled in from ``REFERENCES``."""
        return _Filler(self.reference, REFERENCES).format(self.template)

    def references(self) -> list[tuple[str, str]]:
        """Every ``(entry, figure)`` the template reads, in order."""
        out = []
        for _, field, _, _ in string.Formatter().parse(self.template):
            if field is not None:
                name = field.split("[", 1)[0]
                entry, _, figure = name.rpartition("/")
                out.append((entry or self.reference, figure))
        return out


def _rows(chapter: str, rows: Sequence[tuple[str, str, str]]) -> tuple[SpecRow, ...]:
    return tuple(SpecRow(key, chapter, entry, template) for key, entry, template in rows)


SPEC_ROWS: tuple[SpecRow, ...] = (
    *_rows("ch4", (
        ("ch4/quadratic-exact", "ch4-quadratic-exact",
         "2x^2 + x - 3, exact: {genome} (spline, 11 knots), fitness {fitness}"),
        ("ch4/quadratic-noisy", "ch4-quadratic-noisy",
         "2x^2 + x - 3, noise sd 0.001: {genome} (polynomial, degree 2), fitness {fitness} "
         "(as printed)"),
        ("ch4/rosenbrock-exact", "ch4-rosenbrock-exact",
         "Rosenbrock, exact: {genome} (polynomial, degree 4), fitness {fitness}"),
        ("ch4/rosenbrock-noisy", "ch4-rosenbrock-noisy",
         "Rosenbrock, noise sd 0.001: {genome} (polynomial, degree 15), fitness {fitness}"),
        ("ch4/generations", "ch4-quadratic-exact", "Runs stopped after {generations} generations"),
    )),
    *_rows("ch7", (
        ("ch7/aag", "pendulum-aag",
         "AAG controller: |theta| <= {max_abs_theta_deg_after_5s} deg within 5 s, |theta_d| < "
         "{max_abs_theta_dot_deg_after_5s} deg/s for the rest of 300 s (6000 steps)"),
        ("ch7/q", "pendulum-q",
         "Q-only controller: balances within |theta| <= {max_abs_theta_deg_after_5s} deg but "
         "oscillates between about {theta_min_deg_after_5s} and {theta_max_deg_after_5s:+g} deg "
         "with theta_d near {max_abs_theta_dot_deg_after_5s} deg/s"),
    )),
    *_rows("ch8", (
        ("ch8/q-cl", "airfoil-q-cl",
         "Q, cl >= 0.4 (alpha 2): {vertices} vertices at h = 0.1; {episodes_allowed} episodes; "
         "90 % success by {episodes_to_90}, ~100 % by {episodes_to_100}"),
        ("ch8/q-cd", "airfoil-q-cd",
         "Q, cl >= 0.4, cd <= 0.003: {episodes_allowed} episodes; 90 % by {episodes_to_90}, "
         "~100 % by {episodes_to_100}"),
        ("ch8/q-cm", "airfoil-q-cm",
         "Q, + cm_le <= 0.87: {episodes_allowed} episodes; 90 % by {episodes_to_90}, ~100 % by "
         "{episodes_to_100}; {goal_regions:words} goal regions"),
        ("ch8/spacing", "airfoil-spacing",
         "Q, spacing study (Table XX): non-goal states {non_goal_states[h = 0.10]} / "
         "{non_goal_states[h = 0.25]} / {non_goal_states[h = 0.50]} / "
         "{non_goal_states[h = 1.00]} at h = 0.1 / 0.25 / 0.5 / 1.0; annealed epsilon best: "
         "{success_anneal[0]:percent}-{success_anneal[1]:percent} % within "
         "{episodes_to_95_anneal[h = 1.00]} (h = 1) to {episodes_to_95_anneal[h = 0.10]} "
         "(h = 0.1) episodes"),
        ("ch8/4-states", "airfoil-4d",
         "Q, 4 states: {episodes_allowed} episodes; {success_range[0]:percent}-"
         "{success_range[1]:percent} % success for the four goals"),
        ("ch8/aag-restart", "airfoil-aag-restart",
         "AAG, restart per level, sparse reward: {episodes_allowed} episodes; fails (stuck "
         "regions)"),
        ("ch8/aag", "airfoil-aag",
         "AAG, kept knowledge, gradient reward: {states_multi} / {states_single} states "
         "({pairs_multi} / {pairs_single} pairs); {episodes_allowed} episodes; levels 1-2 "
         "converge within {episodes_to_98[1]}, level 3 > 98 % after about {episodes_to_98[2]}; "
         "final > {final_success:percent} %"),
        ("ch8/aag-pc", "airfoil-aag-pc",
         "AAG + PC: {states_multi} / {states_single} states; {episodes_used} / "
         "{episodes_allowed} episodes ({episode_reduction:percent} % fewer); level 1 at 100 % "
         "within {episodes_to_100[0]} but dpi kept it to {episodes_per_level[0]}"),
        ("ch8/mgap", "airfoil-mgap",
         "MGAP: {episodes_used} / {episodes_allowed} episodes ({episode_reduction:percent} % "
         "fewer); levels of {episodes_per_level[0]}, {episodes_per_level[1]} and "
         "{episodes_per_level[2]} episodes (level 2 ended at episode 3600); "
         "{success_per_level[0]:percent} %, {success_per_level[1]:percent} % and "
         "{success_per_level[2]:percent} % success at their ends"),
        ("ch8/mgap-genomes", "airfoil-mgap",
         "MGAP bit strings (Table XXX): level 1 all {genomes_level1} ({first_families}, 289 "
         "centres); level 2 1001111 twice and 1011111 twice (linear and cubic RBF); level 3 "
         "{final_families}s with 256 or 289 centres"),
        ("ch8/mgap-storage", "airfoil-mgap",
         "MGAP stored numbers (Table XXXI): {stored_numbers} (final approximation) vs "
         "{pairs_multi} pairs ({stored_reduction:percent} % less); {stored_numbers_all_levels} "
         "for all levels ({stored_reduction_all_levels:percent} % less)"),
        ("ch8/ridge", "airfoil-aag",
         "The cl = 0.3 ridge lies at a camber of about {ridge_camber} % along the whole "
         "thickness range (Ch. VIII.2-4)"),
        ("ch8/aag-pc-pairs", "airfoil-aag-pc",
         "AAG + PC: {pairs_multi} / {pairs_single} state-action pairs (Table XXIX)"),
        ("ch8/regions", "airfoil-aag-pc",
         "Regions: level 2 thickness {regions[2][0][0][0]}-{regions[2][0][0][1]} %, camber "
         "{regions[2][0][1][0]:.1f}-{regions[2][0][1][1]:.1f} %; level 3 camber "
         "{regions[3][0][1][0]:.1f}-{regions[3][0][1][1]:.1f} %"),
    )),
    *_rows("ch9", (
        ("ch9/aag-pc", "wing-aag-pc",
         "Wing AAG + PC: {states_multi} / {states_single} states ({pairs_multi} / "
         "{pairs_single} pairs); {episodes_used} / {episodes_allowed} episodes "
         "({episode_reduction:percent} %)"),
        ("ch9/ga-pc", "wing-ga-pc",
         "Wing GA + PC, level 1, gene <= 6: {episodes_used} / {episodes_allowed} episodes "
         "({episode_reduction:percent} %); {final_families}s with {centres[1]} (six actions) or "
         "{centres[0]} (two) centres (Table XXXVI); {final_success_approximation:percent} % "
         "success"),
    )),
    *_rows("ch10", (
        ("ch10/one-pc", "thermal-2d-pc",
         "One thermal 2-D, PC: {episodes_used} / {episodes_allowed} episodes"),
        ("ch10/one-aag-pc", "thermal-2d",
         "One thermal 2-D, AAG + PC: {states_multi} / {states_single} states, {pairs_multi} / "
         "{pairs_single} pairs (Table XLI); {episodes_used} / {episodes_allowed} episodes "
         "({episode_reduction:percent} %)"),
        ("ch10/one-mgap", "thermal-2d-mgap",
         "One thermal 2-D, MGAP: {states_multi} states; {episodes_used} / {episodes_allowed} "
         "episodes ({episode_reduction:percent} %); regions {regions[2][0]:box} m (level 2), "
         "{regions[3][0]:box} m (level 3); {final_success_approximation:percent} % success"),
        ("ch10/one-mgap-storage", "thermal-2d-mgap",
         "One thermal 2-D, MGAP (Tables XLII, XLIII): level 1 mostly {first_families}s, final "
         "cubic; {stored_numbers} vs {pairs_multi} ({stored_reduction:percent} % less); all "
         "levels {stored_numbers_all_levels} ({stored_reduction_all_levels:percent} % less)"),
        ("ch10/five-pc", "thermal-2d-multi-pc",
         "Five thermals 2-D, PC: {episodes_used} / {episodes_allowed} episodes"),
        ("ch10/five-aag-pc", "thermal-2d-multi",
         "Five thermals 2-D, AAG + PC: {states_multi} / {states_single} states, {pairs_multi} / "
         "{pairs_single} pairs (Table XLIV); {episodes_used} / {episodes_allowed} episodes "
         "({episode_reduction:percent} %): level 1 {episodes_per_roi[0]}, level 2 "
         "{rois_per_level[1]} x {episodes_per_roi[1]}, level 3 {rois_per_level[2]} x "
         "{episodes_per_roi[2]}"),
        ("ch10/several-mgap", "thermal-2d-multi-mgap",
         "Several thermals 2-D, MGAP: {states_multi} states; {episodes_used} / "
         "{episodes_allowed} episodes ({episode_reduction:percent} %): {episodes_per_roi[0]}, "
         "{rois_per_level[1]} x {episodes_per_roi[1]}, {rois_per_level[2]} x "
         "{episodes_per_roi[2]}; level 2 > 98 %, level 3 converges almost immediately"),
        ("ch10/several-mgap-storage", "thermal-2d-multi-mgap",
         "Several thermals 2-D, MGAP (Tables XLVII, XLVIII): {final_families}s; "
         "{stored_numbers} vs {pairs_multi} pairs ({stored_reduction:percent} % less); all "
         "levels {stored_numbers_all_levels} ({stored_reduction_all_levels:percent} % less)"),
        ("ch10/thermals", "thermal-2d-multi",
         "Thermal positions (Tables XLV, XLIX, LIII) and those refined to level 3: "
         "{thermals_level3[refined]:designations} of {thermals_level3[positions]:words} (XLV); "
         "{thermal-2d-multi-mgap/thermals_level3[refined]:designations} of "
         "{thermal-2d-multi-mgap/thermals_level3[positions]:words}, (c) two merged centres "
         "(XLIX); {thermal-3d/thermals_level3[refined]:designations} of "
         "{thermal-3d/thermals_level3[positions]:words}, (b) two merged centres (LIII)"),
        ("ch10/3d-aag-pc", "thermal-3d",
         "Several thermals 3-D, AAG + PC: {states_multi} / {states_single} states, "
         "{pairs_multi} / {pairs_single} pairs (Table LII); {episodes_used} / "
         "{episodes_allowed} episodes ({episode_reduction:percent} %): {episodes_per_roi[0]}, "
         "{rois_per_level[1]} x {episodes_per_roi[1]}, {rois_per_level[2]} x "
         "{episodes_per_roi[2]}"),
        ("ch10/3d-ga-pc", "thermal-3d-ga-full",
         "Several thermals 3-D, GA + PC (Table LV): {final_success_approximation:percent} % "
         "success within {episodes_to_100[0]} episodes, PC stopped at {episodes_used} of "
         "{episodes_allowed} ({episode_reduction:percent} %); four actions {final_families} on "
         "16^3 nodes, two linear RBFs"),
    )),
)
