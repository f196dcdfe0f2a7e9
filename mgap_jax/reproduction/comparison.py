"""A case's figures beside the dissertation's: the rows of its table in the report.

Per check (:class:`mgap_jax.reproduction.cases.Check`): the dissertation's value
(:func:`dissertation_value`, from ``reference.py``), our median and range over the seeds, the
verdict by the check's rule (:func:`mgap_jax.reproduction.rules.judge_detail`) with the measured
fact it rests on, and the likely reason (:mod:`mgap_jax.reproduction.reasons`); then the figures
recorded for every case of the kind (``cases.RECORDED``), unjudged. A better figure where the
problems are not comparable (:func:`comparability`: a condition of ``Case.comparable`` or the
state count that the measured figures miss) is judged ``not comparable``, with the measured
reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mgap_jax.reproduction import rules
from mgap_jax.reproduction.cases import RECORDED, STATES_COMPARABLE, Case, Check
from mgap_jax.reproduction.figure_text import dissertation_text, format_figure, measured_text
from mgap_jax.reproduction.measurement import measure
from mgap_jax.reproduction.reasons import (
    Facts,
    agreement_reason,
    case_facts,
    reason_keys,
    reason_text,
)
from mgap_jax.reproduction.reference import REFERENCES


def dissertation_value(case: Case, check: Check) -> Any:
    """The dissertation's value of ``check``: ``check.ref`` in the case's
    :data:`mgap_jax.reproduction.reference.REFERENCES` entry (``None`` for a qualitative check).

    Raises:
      KeyError: the reference entry or key is missing.
    """
    if check.ref is None:
        return None
    entry = REFERENCES[case.reference_key]
    name, _, index = check.ref.partition("[")
    value = entry[name]
    if index:
        index = index.rstrip("]")
        value = value[int(index)] if index.lstrip("-").isdigit() else value[index]
    return value


def comparability(case: Case, figures: Mapping[str, list]) -> str | None:
    """Why a better figure of ``case`` would not mean a better method (the first condition of
    :attr:`Case.comparable`, or the state count, that the measured figures miss), ``None`` when
    the problems are comparable."""
    entry = REFERENCES.get(case.reference_key) or {}
    conditions = list(case.comparable)
    if "states_multi" in entry and case.kind == "preset":
        conditions.append(STATES_COMPARABLE)
    for c in conditions:
        if c.ref not in entry or entry[c.ref] is None:
            continue
        theirs = float(entry[c.ref])
        ours = figures.get(c.figure)
        if not ours or all(v is None for v in ours):
            shown = format_figure(theirs, "success" if c.percent else "count")
            return f"{c.label}: not measured here, {shown} there"
        median = float(np.median(rules.numbers(ours, float("nan"))))
        gap = abs(median - theirs)
        limit = c.tolerance * abs(theirs) if c.relative else c.tolerance
        if not gap <= limit + 1e-12:
            show = (lambda v: f"{100 * v:.0f} %") if c.percent else (lambda v: f"{v:g}")
            bound = f"{100 * c.tolerance:.0f} %" if c.relative else (
                f"{100 * c.tolerance:.0f} points" if c.percent else f"{c.tolerance:g}")
            return (f"{c.label} {show(median)} here against {show(theirs)} there (more than "
                    f"{bound} apart)")
    return None


def _jsonable(value: Any) -> Any:
    """A measured value for strict JSON: a NaN or an infinity as ``None``."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def case_rows(case: Case, record: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The report's rows of one case (``record``: its ``case.json``, ``None`` if it did not
    run): per check the figure, the dissertation's value, our median and range, the verdict by
    its rule (:mod:`mgap_jax.reproduction.rules`) with the measured fact it rests on, and the
    likely reason, filled in with figures measured in the case; then the figures recorded for
    every case. A better figure where the problems are not comparable (:func:`comparability`)
    is judged ``not comparable``, with the measured reason."""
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
                     dissertation_text(check, value), "qualitative": check.ref is None}
        if values is None:
            entry.update(values=None, median="not run" if record is None else "not measured",
                         range="-", verdict="not run" if record is None else "not measured",
                         reason=None, reason_text="", detail=None)
        else:
            outcome = rules.judge_detail(check.rule, value, values, check.param)
            verdict, reason = outcome.verdict, None
            if verdict == rules.BETTER and apart is not None:
                verdict = rules.NOT_COMPARABLE
            if verdict != rules.WITHIN:
                keys = [k for k in reason_keys(check.reason)]
                chance = agreement_reason(check, values)
                if chance:
                    keys.append(chance)
                reason = "+".join(keys) or None
            if check.rule == "thermals":  # the detail is "here a, b; there a, b"
                median = (outcome.detail or "").split(";")[0].removeprefix("here ")
                spread = "the same for every seed"
            else:
                median, spread = measured_text(check.rule, values, missing)
            if outcome.detail and check.rule not in ("genome", "family", "best", "thermals"):
                spread = f"{spread} ({outcome.detail})"
            row_facts = Facts(facts)
            if check.rule in ("genome", "family") and outcome.detail:
                row_facts["choice_agreement"] = outcome.detail
            text = reason_text(reason, row_facts) if reason else ""
            if verdict == rules.NOT_COMPARABLE:
                text = f"Not comparable: {apart}. {text}".strip()
            entry.update(values=_jsonable(list(values)), median=median, range=spread,
                         verdict=verdict, reason=reason, reason_text=text,
                         detail=outcome.detail,
                         quick=quick and verdict != rules.WITHIN)
        rows.append(entry)
    judged = {check.figure for check in case.checks}
    for figure, label, rule in RECORDED.get(record["kind"] if record else "", ()):
        if figure in figures and figure not in judged:
            median, spread = measured_text(rule, figures[figure], "not reached")
            rows.append({"figure": figure, "label": label, "rule": None, "row": None,
                         "dissertation": None, "dissertation_text": "-", "qualitative": False,
                         "values": _jsonable(list(figures[figure])), "median": median,
                         "range": spread, "verdict": "recorded", "reason": None,
                         "reason_text": "", "detail": None})
    return rows
