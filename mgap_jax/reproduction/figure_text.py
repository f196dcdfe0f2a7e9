"""How the report writes a figure: the dissertation's value, our median and range, in words.

A figure's rule decides its format (:func:`format_figure`): a rate or a reduction in per cent, a
GA fitness to three significant digits, a count as a whole number, a region as its boxes, tied
choices joined by "or". A missing value (``None``: a seed that never reached a milestone, a
pendulum that fell) is shown as the caller's word for it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mgap_jax.reproduction.cases import Check
from mgap_jax.reproduction.rules import choices, family_of, numbers

# The rules whose figures are fractions, shown in per cent.
_PERCENT_RULES = ("success", "more", "fails", "partial", "ran")


def shown_as_percent(rule: str) -> bool:
    """Whether the figures of ``rule`` are fractions, shown in per cent."""
    return rule in _PERCENT_RULES


def format_figure(value: Any, rule: str, missing: str = "not reached") -> str:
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
        if shown_as_percent(rule):
            return f"{100 * value[0]:.0f}-{100 * value[1]:.0f} %"
        return "-".join(format_figure(v, rule) for v in value)
    value = float(value)
    if not np.isfinite(value):
        return missing
    if shown_as_percent(rule):
        return f"{100 * value:.1f} %"
    if rule == "fitness":
        return f"{value:.3g}"
    if value == int(value) and abs(value) < 1e15:
        return f"{int(value)}"
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


def measured_text(rule: str, values: Sequence[Any], missing: str) -> tuple[str, str]:
    """The median and the min-max range, as text (the most common choice for choices)."""
    if rule == "best":
        names = list(values[0]) if values else []
        return (", ".join(names) + (" (tied)" if len(names) > 1 else "") if names else "-",
                "medians over the seeds")
    if rule in ("genome", "family"):
        chosen = choices(values)
        if rule == "family":
            chosen = [family_of(g) for g in chosen]
        if not chosen:
            return "-", "-"
        name, count = Counter(chosen).most_common(1)[0]
        others = sorted(set(chosen) - {name})
        return (f"{name} ({count} of {len(chosen)})",
                ", ".join(others) if others else "all the same")
    if rule == "regions":
        return format_figure(values[0] if values else None, rule, "none"), \
            "the same for every seed"
    bad = float("-inf") if shown_as_percent(rule) else float("inf")
    measured = numbers(values, bad)
    median = float(np.median(measured))
    text = format_figure(median if np.isfinite(median) else None, rule, missing)
    if len(values) == 1:
        return text, "one value"
    low, high = min(measured), max(measured)
    low_text = format_figure(low if np.isfinite(low) else None, rule, missing)
    high_text = format_figure(high if np.isfinite(high) else None, rule, missing)
    return text, f"{low_text} to {high_text}"


def dissertation_text(check: Check, value: Any) -> str:
    """The dissertation's value of ``check`` as the report shows it (its claim where it states
    none, a bound as ``<= v``)."""
    if check.rule == "thermals" and isinstance(value, Mapping):
        return ", ".join(value["refined"])
    if check.claim is not None and value is None:
        return check.claim
    text = format_figure(value, check.rule)
    if check.claim is not None:
        return f"{text} ({check.claim})"
    if check.rule == "at_most":
        return f"<= {text}"
    if check.rule == "about":
        return f"about {text}"
    return text


def median_text(values: Sequence[Any] | None, rule: str = "count") -> str | None:
    """The median of the values a seed reached, as text (``None`` where none did)."""
    if not values:
        return None
    reached = [v for v in numbers(values, float("nan")) if np.isfinite(v)]
    if not reached:
        return None
    return format_figure(float(np.median(reached)), rule)


def span_text(pair: Sequence[float] | None, digits: int = 4) -> str | None:
    """A ``[low, high]`` pair as ``"low to high"`` (``None`` for none)."""
    return None if not pair else f"{pair[0]:.{digits}g} to {pair[1]:.{digits}g}"
