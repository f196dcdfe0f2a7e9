"""The report of a reproduction: ``report.json`` (:func:`report`) and ``report.md``
(:func:`markdown`).

Scripts and CI read both, so their keys and layout are an interface: ``report.json`` holds what
was asked and the machine (the caller's ``meta``), the rule texts, the reasons used, the verdict
totals, the SPEC-RESULTS rows with the cases that answer them, every case with its rows
(:func:`mgap_jax.reproduction.comparison.case_rows`) and the aliases; ``report.md`` is made from
``report.json`` alone, so a published ``report.json`` can be rendered again.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mgap_jax.reproduction.budgets import QUICK_EPISODES, QUICK_MAX_BASIS, QUICK_MAX_GENE
from mgap_jax.reproduction.cases import ALIASES, CHAPTER_TITLES, Case
from mgap_jax.reproduction.comparison import case_rows
from mgap_jax.reproduction.reasons import REASONS, reason_keys
from mgap_jax.reproduction.reference import REFERENCES
from mgap_jax.reproduction.rules import VERDICTS, rule_texts
from mgap_jax.reproduction.spec import SPEC_ROWS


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
        counts = _ordered(Counter(r["verdict"] for r in rows if r["rule"] is not None))
        totals.update(counts)
        out_cases.append({
            "name": case.name, "chapter": case.chapter, "title": case.title,
            "preset": case.preset, "data": case.data, "noise": case.noise,
            "spec_rows": list(case.rows),
            "source": REFERENCES.get(case.reference_key, {}).get("source"),
            "note": REFERENCES.get(case.reference_key, {}).get("note"),
            "outcome": REFERENCES.get(case.reference_key, {}).get("outcome"),
            "seeds": record["seeds"] if record else None,
            "wall_seconds": record["wall_seconds"] if record else None,
            "error": failures.get(case.name),
            "verdicts": {**{v: 0 for v in VERDICTS}, **counts},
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
        "rules": rule_texts(),
        "reasons": {k: v for k, v in REASONS.items()
                    if any(k in reason_keys(f["reason"]) for c in out_cases
                           for f in c["figures"])},
        "verdicts": {v: totals.get(v, 0) for v in VERDICTS},
        "spec_rows": spec_rows,
        "cases": out_cases,
        "aliases": ALIASES,
    }


def _ordered(counts: Mapping[str, int]) -> dict[str, int]:
    """Verdict counts in the order within, better, different, then the others."""
    order = [*VERDICTS, *sorted(set(counts) - set(VERDICTS))]
    return {v: counts[v] for v in order if counts.get(v)}


def verdict_text(counts: Mapping[str, int]) -> str:
    """Verdict counts in words (``"3 within, 1 different"``; ``-`` for none)."""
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
    lines += [f"Verdicts over all judged figures: {verdict_text(totals)}.", "",
              "## Summary", "",
              "| chapter | case | preset / data | SPEC-RESULTS rows | seeds | time (s) | "
              "verdicts |",
              "|---|---|---|---|---|---|---|"]
    for case in data["cases"]:
        what = f"`{case['preset']}`" if case["preset"] else (
            f"{case['data']}, noise {case['noise']:g}")
        time_text = "-" if case["wall_seconds"] is None else f"{case['wall_seconds']:.0f}"
        status = verdict_text(case["verdicts"]) if case["seeds"] is not None else (
            f"failed: {case['error']}" if case["error"] else "not run")
        lines.append(_table_row(case["chapter"], f"[{case['name']}](#{case['name']})", what,
                                ", ".join(case["spec_rows"]) or "-", case["seeds"] or "-",
                                time_text, status))
    lines += ["", "## SPEC-RESULTS rows", "",
              "| row | what the dissertation reports | case: verdicts |", "|---|---|---|"]
    for row in data["spec_rows"]:
        answers = "; ".join(f"{a['case']}: {verdict_text(a['verdicts'])}"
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
