"""Progress on the terminal (tqdm, on stderr): what a run reports while it learns.

:class:`Progress` is what the drivers call (:func:`mgap_jax.runs.driver.run`, studies, sweeps);
three bars implement it: :class:`LevelBar` (one bar per level of a run: episodes, regions,
current success), :class:`SweepBar` (one bar over a whole sweep) and :class:`CaseBar` (one bar
over the cases of a reproduction). ``quiet`` makes each of them silent.
"""

from __future__ import annotations

import sys
from typing import Protocol

from tqdm import tqdm


class Progress(Protocol):
    def level(self, level: int, n_regions: int, total_episodes: int) -> None: ...
    def advance(self, episodes: int, success: float) -> None: ...
    def close(self) -> None: ...


class _Terminal:
    """The one tqdm bar of a progress display, opened and closed here."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self.bar = None

    def open(self, desc: str, total: int | None, unit: str, **options) -> None:
        self.close()
        if not self.quiet:
            self.bar = tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True,
                            file=sys.stderr, **options)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class LevelBar(_Terminal):
    """A bar per level: episodes learned, regions, current success."""

    def level(self, level: int, n_regions: int, total_episodes: int) -> None:
        self.open(f"level {level} ({n_regions} ROI{'s' if n_regions > 1 else ''})",
                  total_episodes, "ep", leave=True)

    def task(self, label: str, total_episodes: int) -> None:
        """A bar with a label of its own (a quantized run's levels)."""
        self.open(label, total_episodes, "ep", leave=True)

    def advance(self, episodes: int, success: float) -> None:
        if self.bar is not None:
            self.bar.update(episodes)
            if success == success:  # not NaN (a quantized run has no Monte Carlo success)
                self.bar.set_postfix(success=f"{100 * success:.1f}%")


class SweepBar(_Terminal):
    """One bar over a whole sweep: the episodes learned in every group and level."""

    group = ""

    def start(self, runs: int, groups: int) -> None:
        self.group = f"group 1 of {groups}, "
        self.open(f"sweep: {runs} runs in {groups} group{'s' if groups > 1 else ''}", None, "ep")

    def level(self, level: int, n_regions: int, total_episodes: int) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.group}level {level}")

    def advance(self, episodes: int, success: float) -> None:
        if self.bar is not None:
            self.bar.update(episodes)

    def groups_done(self, done: int, total: int) -> None:
        self.group = f"group {min(done + 1, total)} of {total}, "


class CaseBar(_Terminal):
    """One bar over a whole reproduction: cases done of all, the current case, its level and
    the episodes learned in it."""

    current = ""
    detail = ""
    episodes = 0

    def start(self, total: int) -> None:
        self.open("reproduce", total, "case")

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
