"""The verdict rules of the reproduction: one function per rule, whose docstring is the rule the
report prints, and :func:`judge`, which picks the function by the rule's name from :data:`RULES`.

A rule judges the measured ``values`` (one per seed, ``None`` where a seed never reached the
milestone or its pendulum fell) against the dissertation's ``value`` (a number, or ``[low,
high]`` where the dissertation states a range) and returns a :class:`Verdict`: ``within``,
``better`` or ``different``, and the measured fact it rests on (``detail``). Our min-max range
over the seeds is shown in the report and never used to pass. ``better`` is only given where the
problems are comparable: the reproduction turns it into ``not comparable`` where they are not
(:data:`NOT_COMPARABLE`), with the measured reason.

The rules are listed in one table, :data:`RULES` (name -> function), rather than registered by a
decorator or chosen by an if-chain on the name: the table is the vocabulary a case's checks may
use (``Check.rule``), its order is the order of the report's rule list, and a name that is not in
it is refused with the name.
"""

from __future__ import annotations

import inspect
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mgap_jax.core import basis

WITHIN, BETTER, DIFFERENT = "within", "better", "different"
NOT_COMPARABLE = "not comparable"
VERDICTS = (WITHIN, BETTER, DIFFERENT, NOT_COMPARABLE)

RELATIVE = 0.25  # a single stated count: within +-25 %
POINTS = 0.05  # a reduction: within 5 percentage points
SUCCESS_POINTS = 0.02  # a success rate: the stated figure widened by 2 points
FACTOR = 2.0  # a GA fitness: within a factor of 2
ROUND_OFF = 1e-18  # a fitness at round-off
SEEDS_FRACTION = 7 / 8  # a one-sided bound: at least 7 of 8 seeds keep it
IOU = 0.5  # a region: intersection over union with the dissertation's box


@dataclass(frozen=True)
class Verdict:
    """A rule's verdict and the measured fact it rests on (``None``: nothing to add)."""

    verdict: str
    detail: str | None = None


#: ``rule(value, values, param)``: the dissertation's value, the measured values (one per seed)
#: and the rule's threshold (regions: the cell size; near: the tolerance; met: the decisions).
Rule = Callable[[Any, list[Any], float | None], Verdict]


# ----------------------------------------------------------------------------- reading values


def numbers(values: Sequence[Any], missing: float) -> list[float]:
    """The values as floats, a missing one (``None``) as ``missing``."""
    return [missing if v is None else float(v) for v in values]


def _reached(values: Sequence[Any]) -> str | None:
    """``"k of n seeds reached it"`` where some seed missed the milestone, else ``None``."""
    misses = sum(v is None or not math.isfinite(float(v)) for v in values)
    if not misses or len(values) < 2:
        return None
    return f"{len(values) - misses} of {len(values)} seeds reached it"


def _stated(value: Any) -> tuple[float, float, bool]:
    """The dissertation's value as ``(low, high, is_range)``."""
    if isinstance(value, list | tuple):
        low, high = (float(v) for v in value)
        return low, high, True
    return float(value), float(value), False


def median_of(values: Sequence[Any], missing: float = math.inf) -> float:
    """The median, a missing value (``None``) counted as ``missing`` (worse than any)."""
    return float(np.median(numbers(values, missing))) if values else math.nan


def choices(values: Sequence[Any]) -> list[Any]:
    """The choices of every seed in one list (a seed's value may be a list: one per action)."""
    out = []
    for v in values:
        out.extend(v if isinstance(v, list | tuple) else [v])
    return out


def most_common(chosen: Sequence[Any]) -> tuple[Any, int, bool]:
    """The most frequent choice, its count, and whether it is the only one that frequent."""
    if not chosen:
        return None, 0, False
    counts = Counter(chosen).most_common()
    top, count = counts[0]
    unique = len(counts) == 1 or counts[1][1] < count
    return top, count, unique


def family_of(bits: str) -> str:
    """The basis family of a GA bit string (its first gene)."""
    return basis.FAMILY_NAMES[int(bits[:3], 2)]


# ----------------------------------------------------------------------------- the rules


def _count_like(value, values, smaller_is_better: bool) -> Verdict:
    detail = _reached(values)
    median = median_of(values)
    low, high, is_range = _stated(value)
    if is_range:
        if low <= median <= high:
            return Verdict(WITHIN, detail)
    elif abs(median - low) <= RELATIVE * abs(low):
        return Verdict(WITHIN, detail)
    if smaller_is_better and median < low:
        return Verdict(BETTER, detail)
    return Verdict(DIFFERENT, detail)


def fewer(value, values, param=None) -> Verdict:
    """episodes, stored numbers, a swing (smaller is better): within if our median lies in the
    dissertation's stated range, or within +-25 % of a single stated value; otherwise better
    if smaller, different if larger. A seed that never reached the milestone counts as a miss,
    worse than any value (the report says how many of the seeds reached it)"""
    return _count_like(value, values, smaller_is_better=True)


def count(value, values, param=None) -> Verdict:
    """counts (states, pairs, vertices, regions, episodes allowed, generations): within if our
    median lies in the dissertation's stated range, or within +-25 % of a single stated value;
    otherwise different"""
    return _count_like(value, values, smaller_is_better=False)


def more(value, values, param=None) -> Verdict:
    """reductions (larger is better): within if our median lies in the dissertation's stated
    range or within 5 percentage points of a single stated value; otherwise better if larger,
    different if smaller"""
    detail = _reached(values)
    median = median_of(values, -math.inf)
    low, high, is_range = _stated(value)
    if (low <= median <= high) if is_range else abs(median - low) <= POINTS:
        return Verdict(WITHIN, detail)
    return Verdict(BETTER if median > high else DIFFERENT, detail)


def success(value, values, param=None) -> Verdict:
    """success rates: within if our median lies in the dissertation's figure widened by 2
    percentage points on each side (a single value v: v - 2 to v + 2 points); better if above,
    different if below"""
    median = median_of(values, -math.inf)
    low, high, _ = _stated(value)
    if median > high + SUCCESS_POINTS:
        return Verdict(BETTER)
    return Verdict(WITHIN if median >= low - SUCCESS_POINTS else DIFFERENT)


def at_most(value, values, param=None) -> Verdict:
    """a bound the dissertation's controller kept (|theta| <= 0.3 deg, no fall): within if at
    least seven eighths of our seeds (7 of 8) keep it, a run that fell exceeding every bound;
    different otherwise"""
    measured = numbers(values, math.inf)
    kept = sum(v <= float(value) + 1e-12 for v in measured)
    need = math.ceil(SEEDS_FRACTION * len(measured) - 1e-9)
    detail = f"{kept} of {len(measured)} seeds keep it" if len(measured) > 1 else None
    return Verdict(WITHIN if measured and kept >= need else DIFFERENT, detail)


def about(value, values, param=None) -> Verdict:
    """an approximate figure ('about -1 deg', 'near 8 deg/s'): within if our median is within
    +-25 % or +-0.5 of it (whichever is wider), different otherwise"""
    median = median_of(values)
    close = abs(median - float(value)) <= max(RELATIVE * abs(float(value)), 0.5)
    return Verdict(WITHIN if close else DIFFERENT, _reached(values))


def fitness(value, values, param=None) -> Verdict:
    """GA fitness (MSE): where the dissertation's is at round-off (below 1e-18), within if our
    median is below 1e-18 too; otherwise within if our median is within a factor of 2 of it,
    better if smaller, different if larger"""
    median = median_of(values)
    value = float(value)
    if value < ROUND_OFF:
        return Verdict(WITHIN if median < ROUND_OFF else DIFFERENT)
    if value / FACTOR <= median <= FACTOR * value:
        return Verdict(WITHIN)
    return Verdict(BETTER if median < value else DIFFERENT)


def _agreement(chosen: Sequence[Any]) -> str | None:
    top, count_, unique = most_common(chosen)
    if top is None:
        return None
    if count_ == len(chosen):
        return f"all {len(chosen)} the same"
    return f"{top}: {count_} of {len(chosen)}{'' if unique else ', tied'}"


def genome(value, values, param=None) -> Verdict:
    """a bit string: within if it is the unique most frequent choice of our runs (over seeds
    and actions; a tie for the most frequent is no match), different otherwise"""
    chosen = choices(values)
    top, _, unique = most_common(chosen)
    return Verdict(WITHIN if unique and top == value else DIFFERENT, _agreement(chosen))


def family(value, values, param=None) -> Verdict:
    """a basis family: within if it is the unique most frequent family of our runs' choices
    (over seeds and actions; a tie for the most frequent is no match) and the dissertation's
    (one of its families, where its own choices tie), different otherwise"""
    chosen = [family_of(g) for g in choices(values)]
    top, _, unique = most_common(chosen)
    theirs = list(value) if isinstance(value, list | tuple) else [value]
    return Verdict(WITHIN if unique and top in theirs else DIFFERENT, _agreement(chosen))


def near(value, values, param=None) -> Verdict:
    """a position (the cl = 0.3 ridge's camber): within if our median is within the stated
    tolerance (the finest spacing along that axis) of the dissertation's, different otherwise"""
    median = median_of(values)
    return Verdict(WITHIN if abs(median - float(value)) <= float(param or 0.0) + 1e-9
                   else DIFFERENT, _reached(values))


def box_iou(a, b) -> float:
    """Intersection over union of two boxes ``[[low, high], ...]``; an axis along which both
    are flat counts as overlapping when the two coincide, and is left out of the volumes."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    inter, union_a, union_b = 1.0, 1.0, 1.0
    for (alo, ahi), (blo, bhi) in zip(a, b, strict=True):
        overlap = min(ahi, bhi) - max(alo, blo)
        if overlap < 0:
            return 0.0
        if ahi - alo <= 0 and bhi - blo <= 0:
            continue
        inter *= overlap
        union_a *= ahi - alo
        union_b *= bhi - blo
    union = union_a + union_b - inter
    return float(inter / union) if union > 0 else 1.0


def match_boxes(theirs, ours) -> list[tuple[int, int, float]]:
    """Each of the dissertation's boxes to one of ours, greedily by the largest intersection
    over union of at least :data:`IOU`: ``(their index, our index, iou)`` per match."""
    pairs = sorted(((box_iou(t, o), i, j) for i, t in enumerate(theirs)
                    for j, o in enumerate(ours)), reverse=True)
    used_t, used_o, out = set(), set(), []
    for iou, i, j in pairs:
        if iou >= IOU and i not in used_t and j not in used_o:
            used_t.add(i)
            used_o.add(j)
            out.append((i, j, iou))
    return sorted(out)


def regions(value, values, param=None) -> Verdict:
    """Regions Of Interest, box by box: within if each of the dissertation's boxes matches one
    of ours with intersection over union >= 0.5 and none of ours left unmatched is larger than
    a cell of the coarser level (its spacing along every axis); different otherwise"""
    ours = list(values[0]) if values else []
    theirs = list(value or [])
    if not ours or not theirs:
        return Verdict(DIFFERENT, f"{len(ours)} regions here, {len(theirs)} there")
    matches = match_boxes(theirs, ours)
    matched = {j for _, j, _ in matches}
    cell = float(param or 0.0)
    large = [j for j, box in enumerate(ours) if j not in matched
             and all(hi - lo > cell + 1e-9 for lo, hi in box)]
    ious = ", ".join(f"{iou:.2f}" for _, _, iou in matches) or "none"
    detail = (f"{len(matches)} of {len(theirs)} matched (IoU {ious}); {len(ours) - len(matches)}"
              f" of ours unmatched, {len(large)} larger than a coarse cell")
    ok = len(matches) == len(theirs) and not large
    return Verdict(WITHIN if ok else DIFFERENT, detail)


def best(value, values, param=None) -> Verdict:
    """the best variant: within only if our unique best (fewest episodes until every spacing
    reaches 95 % success, medians over the seeds) is the dissertation's; a tie is no match"""
    names = list(values[0]) if values else []
    unique = len(names) == 1
    detail = None if unique else f"tied: {', '.join(names)}" if names else "none reached it"
    return Verdict(WITHIN if unique and names[0] == value else DIFFERENT, detail)


def fails(value, values, param=None) -> Verdict:
    """qualitative, 'fails': within if our median final success is below 90 %, different if the
    variant learns a working controller"""
    return Verdict(WITHIN if median_of(values, -math.inf) < 0.9 else DIFFERENT)


def partial(value, values, param=None) -> Verdict:
    """qualitative, 'mostly reaches the goal, stuck in places': within if 50 % <= our median
    final success < 98 %, better if >= 98 %, different if below 50 %"""
    median = median_of(values, -math.inf)
    return Verdict(BETTER if median >= 0.98 else WITHIN if median >= 0.5 else DIFFERENT)


def met(value, values, param=None) -> Verdict:
    """qualitative, the goal series: within if every goal of every series is met within the
    given number of decisions, different otherwise"""
    median = median_of(values)
    return Verdict(WITHIN if median <= (param or 0) else DIFFERENT, _reached(values))


def ran(value, values, param=None) -> Verdict:
    """qualitative: the dissertation could not run this case; better if it ran here to a final
    success"""
    return Verdict(BETTER if any(v is not None for v in values) else DIFFERENT)


def thermals(value, values, param=None) -> Verdict:
    """the thermals refined to the finest level: within if the dissertation's designations
    refined there are exactly those with a listed centre inside one of our finest-level
    regions, different otherwise"""
    boxes = [np.asarray(b, float) for b in (values[0] if values else [])]

    def inside(point) -> bool:
        return any(all(lo - 1e-9 <= c <= hi + 1e-9 for c, (lo, hi) in zip(point, box,
                                                                          strict=False))
                   for box in boxes)

    ours = sorted(name for name, centres in value["positions"].items()
                  if any(inside(c) for c in centres))
    theirs = sorted(value["refined"])
    detail = f"here {', '.join(ours) or 'none'}; there {', '.join(theirs)}"
    return Verdict(WITHIN if ours == theirs else DIFFERENT, detail)


# ----------------------------------------------------------------------------- the table

#: The rules by name, in the order the report lists them.
RULES: dict[str, Rule] = {
    "fewer": fewer,
    "count": count,
    "more": more,
    "success": success,
    "at_most": at_most,
    "about": about,
    "fitness": fitness,
    "genome": genome,
    "family": family,
    "near": near,
    "regions": regions,
    "best": best,
    "fails": fails,
    "partial": partial,
    "met": met,
    "ran": ran,
    "thermals": thermals,
}


def rule_text(name: str) -> str:
    """The rule in words: its function's docstring on one line."""
    return " ".join(inspect.cleandoc(RULES[name].__doc__ or "").split())


def rule_texts() -> dict[str, str]:
    """Every rule's text, by name (the report's rule list)."""
    return {name: rule_text(name) for name in RULES}


def judge_detail(name: str, value: Any, values: Sequence[Any], param: float | None = None
                 ) -> Verdict:
    """The :class:`Verdict` of ``values`` against ``value`` by the rule ``name``.

    Raises:
      ValueError: an unknown rule (naming it).
    """
    try:
        function = RULES[name]
    except KeyError:
        raise ValueError(f"rule: unknown rule {name!r}") from None
    return function(value, list(values), param)


def judge(name: str, value: Any, values: Sequence[Any], param: float | None = None) -> str:
    """The verdict alone (``within``, ``better`` or ``different``)."""
    return judge_detail(name, value, values, param).verdict
