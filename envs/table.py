"""The table problems: learning problems whose physics is a table of coefficients over the
grid's vertices, computed once per set of points by a batched model and cached on disk, with a
goal that is a conjunction of conditions on the coefficients.

:class:`TableProblem` is the shared part of the morphing airfoil (:mod:`airfoil`, the panel
method of :mod:`panel2d`) and the morphing wing (:mod:`wing`, :mod:`panel3d`): the states are
some of a fixed set of shape parameters, in the units of the subclass's ``UNITS`` (the others
held at the config's values), checked against its ``LIMITS``; the features at the vertices are
the subclass's coefficient table (:meth:`TableProblem._compute`).

Goals are conditions on the coefficients (:func:`parse_condition`), written as in Table XVI of
the dissertation: ``"cl >= 0.4"``, ``"cd <= 0.003"``, ``"cl = 0.3 +- 0.025"``, and a list of
them is their conjunction. ``"CL_CD = max +- 6"`` is a band about the largest value of the
level-1 table (:func:`resolve_extremes`). The first condition is the *primary* one: its
coefficient is the metric of the gradient reward and its range shrinks with the level; every
band condition shrinks by the same factor.

The cache: a table is stored under ``$XDG_CACHE_HOME/mgap-jax/<CACHE>`` (default ``~/.cache``),
keyed by the points and the subclass's :meth:`TableProblem._cache_key`, so that a rerun does
not recompute it (``cache = false`` turns this off). Cache files are written atomically (a
temporary file renamed over the entry), and each entry records what it is for: the shape and a
SHA-256 of the points, a SHA-256 of the cache key and one of the table itself. An entry is used
only when all of them match and every coefficient has one finite value per point (where the
subclass allows no other); anything else (a damaged or truncated file, a directory in its
place, an entry of an older version, the table of other points) is discarded and recomputed
with one :class:`CacheWarning` naming the file.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import stat
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax.atomic import write_file_atomically
from mgap_jax.config import ConfigError
from mgap_jax.core import limits
from mgap_jax.core.grids import Grid
from mgap_jax.core.problem import Goal, GridProblem

__all__ = [
    "CacheWarning",
    "Condition",
    "TableProblem",
    "parse_condition",
    "resolve_extremes",
]

#: The layout of a cache entry's record (``__entry__``, :meth:`TableProblem._record`).
_ENTRY_FORMAT = 1
_RECORD = "__entry__"


class CacheWarning(UserWarning):
    """A table cache entry was discarded (damaged, unverifiable or not the table it is filed
    for) and the table recomputed."""


_CONDITION = re.compile(
    r"^\s*(?P<name>[A-Za-z_0-9]+)\s*(?P<op>>=|<=|=)\s*(?P<value>[-+0-9.eE]+|max|min)"
    r"(\s*\+-\s*(?P<range>[-+0-9.eE]+))?\s*$"
)


@dataclass(frozen=True)
class Condition:
    """One goal condition on a coefficient: a band ``|c - value| <= range``, or a limit."""

    coefficient: str
    kind: str  # "band", "at_least" or "at_most"
    value: float
    range: float = 0.0
    extreme: str | None = None  # "max" or "min": the value is the level-1 table's extreme

    def text(self) -> str:
        if self.extreme is not None:
            value = "" if np.isnan(self.value) else f" ({self.value:.6g})"
            return f"{self.coefficient} = {self.extreme}{value} +- {self.range:g}"
        if self.kind == "band":
            return f"{self.coefficient} = {self.value:g} +- {self.range:g}"
        return f"{self.coefficient} {'>=' if self.kind == 'at_least' else '<='} {self.value:g}"


def parse_condition(text: str, key: str, coefficients: tuple[str, ...],
                    example: str) -> Condition:
    """``"cl >= 0.4"``, ``"cd <= 0.003"`` or ``"cl = 0.3 +- 0.025"``; ``"cl = max +- 0.01"``
    is a band around the largest value of the level-1 table (``min``: the smallest), resolved
    by the problem (:func:`resolve_extremes`). ``key`` names the config key in the messages,
    ``coefficients`` are the names a condition may test, ``example`` the one the messages'
    examples use."""
    match = _CONDITION.match(text)
    if match is None:
        raise ConfigError(
            f'{key}: expected a condition like "{example} >= 0.4", "{example} <= 0.003", '
            f'"{example} = 0.3 +- 0.025" or "{example} = max +- 0.1", got {text!r}'
        )
    name, op = match["name"], match["op"]
    if name not in coefficients:
        raise ConfigError(f"{key}: unknown coefficient {name!r} (expected one of "
                          f"{', '.join(coefficients)})")
    if match["value"] in ("max", "min"):
        width = None if match["range"] is None else float(match["range"])
        if op != "=" or width is None or not width > 0:
            raise ConfigError(f'{key}: an extreme takes "=" and a positive range, as in '
                              f'"{name} = {match["value"]} +- 1", got {text!r}')
        return Condition(name, "band", float("nan"), width, extreme=match["value"])
    try:
        value = float(match["value"])
        width = None if match["range"] is None else float(match["range"])
    except ValueError:
        raise ConfigError(f"{key}: {text!r} has a number that does not parse") from None
    if op == "=":
        if width is None or not width > 0:
            raise ConfigError(f"{key}: a band needs a positive range, as in "
                              f'"{name} = {value:g} +- 0.025", got {text!r}')
        return Condition(name, "band", value, width)
    if width is not None:
        raise ConfigError(f"{key}: a one-sided limit takes no range, got {text!r}")
    return Condition(name, "at_least" if op == ">=" else "at_most", value)


def resolve_extremes(conditions: tuple[Condition, ...], table: Mapping[str, np.ndarray]
                     ) -> tuple[Condition, ...]:
    """The conditions with ``max``/``min`` replaced by the extreme of ``table``'s values."""
    out = []
    for c in conditions:
        if c.extreme is not None:
            values = np.asarray(table[c.coefficient], np.float64)
            value = float(np.nanmax(values) if c.extreme == "max" else np.nanmin(values))
            c = Condition(c.coefficient, c.kind, value, c.range, c.extreme)
        out.append(c)
    return tuple(out)


class TableProblem(GridProblem):
    """A problem whose states are some of a fixed set of shape parameters (the others held at
    the config's values), whose features are a table of coefficients computed once per set of
    points and cached on disk, and whose goal is a conjunction of conditions on them: the
    airfoil and the wing. Subclasses set the class attributes and :meth:`_compute` (the
    physics) and :meth:`_cache_key` (what besides the points decides the table)."""

    STATES: tuple[str, ...]
    UNITS: Mapping[str, str]
    LIMITS: Mapping[str, tuple[float, float]]
    LIMITS_TABLE: str  # where the limits come from, for the messages
    COEFFICIENTS: tuple[str, ...]
    EXAMPLE: str  # the coefficient of the example in the goal's messages
    CACHE: str  # the cache's folder under mgap-jax
    CACHE_VERSION: int

    def _states(self, config) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Check the states and the fixed values against the limits; the states' bounds."""
        self.config = config
        self.state_names = tuple(config.states)
        self.state_units = tuple(self.UNITS[s] for s in config.states)
        n = len(config.states)
        for key in ("spacing", "lower", "upper"):
            value = getattr(config, key)
            if value is not None and len(value) != n:
                raise ConfigError(f"problem.{key}: expected {n} values (one per state "
                                  f"{', '.join(config.states)}), got {len(value)}")
        lower = config.lower or tuple(self.LIMITS[s][0] for s in config.states)
        upper = config.upper or tuple(self.LIMITS[s][1] for s in config.states)
        for i, state in enumerate(config.states):
            lo, hi = self.LIMITS[state]
            if not lo <= lower[i] < upper[i] <= hi:
                raise ConfigError(
                    f"problem.lower/upper: {state} must lie in {lo:g}..{hi:g} "
                    f"{self.UNITS[state]} ({self.LIMITS_TABLE}) with lower < upper, got "
                    f"{lower[i]:g}..{upper[i]:g}"
                )
        for state in self.STATES:
            if state in config.states:
                continue
            lo, hi = self.LIMITS[state]
            value = getattr(config, state)
            if not lo <= value <= hi:
                raise ConfigError(f"problem.{state}: expected a fixed {state} in {lo:g}..{hi:g} "
                                  f"{self.UNITS[state]} ({self.LIMITS_TABLE}), got {value:g}")
        return lower, upper

    def _level1(self, lower, upper) -> Grid:
        """Set the limits and the spacing; the level-1 grid."""
        self.lower = tuple(float(v) for v in lower)
        self.upper = tuple(float(v) for v in upper)
        self.spacing = tuple(float(h) for h in self.config.spacing)
        try:
            return Grid.make(self.lower, self.upper, self.spacing)
        except ValueError as error:
            raise ConfigError(f"problem.{error}") from None

    def _goals(self, level1: Grid) -> None:
        """Parse the goal's conditions (extremes from the level-1 table) and set the goal."""
        config = self.config
        if not config.goal:
            raise ConfigError("problem.goal: expected at least one condition")
        self.conditions = tuple(
            parse_condition(text, f"problem.goal[{i}]", self.COEFFICIENTS, self.EXAMPLE)
            for i, text in enumerate(config.goal))
        if any(c.extreme is not None for c in self.conditions):
            self.conditions = resolve_extremes(self.conditions,
                                               self.coefficients(level1.vertices()))
        primary = self.conditions[0]
        self.goal = Goal(value=primary.value, range=primary.range or 1.0, kind=primary.kind)
        self.goal_factor = config.goal_factor
        self.reward = config.reward
        self.metric_name = primary.coefficient

    # ------------------------------------------------------------------ physics

    def parameters(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """Every shape parameter at ``points (n, N)`` (fixed ones broadcast)."""
        points = np.asarray(points, np.float64).reshape(-1, len(self.state_names))
        out = {}
        for state in self.STATES:
            if state in self.state_names:
                out[state] = points[:, self.state_names.index(state)]
            else:
                out[state] = np.full(points.shape[0], float(getattr(self.config, state)))
        return out

    def _compute(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """The coefficient table ``{name: (N,) float64}`` of ``points``: each subclass's model
        (panel2d for the airfoil, panel3d for the wing)."""
        raise NotImplementedError(f"{type(self).__name__} defines no _compute")

    def _cache_key(self) -> tuple:
        """What besides the points decides the table (each subclass's model settings)."""
        raise NotImplementedError(f"{type(self).__name__} defines no _cache_key")

    def _memory(self, n_points: int) -> tuple[float, str, str] | None:
        """``(bytes, key, what)``: the estimate of the largest arrays :meth:`_compute` holds for
        ``n_points`` points, checked against :func:`mgap_jax.core.limits.check` before computing;
        ``None``: no estimate."""
        return None

    def _nonfinite_allowed(self, table: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Where the computation itself gives a non-finite coefficient (``{name: mask}``; e.g.
        a ratio whose denominator is zero); everywhere else a table must be finite."""
        return {}

    def coefficients(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """The coefficient table at ``points`` (cached on disk per table, each entry verified
        against the points, the cache key and its own checksum before it is used)."""
        points = np.asarray(points, np.float64).reshape(-1, len(self.state_names))
        path = self._cache_path(points) if self.config.cache else None
        record = self._record(points) if path is not None else None
        if path is not None:
            table, problem = self._read_entry(path, points, record)
            if table is not None:
                return table
            if problem is not None:  # discard the entry: a file goes, an empty folder too
                free = _discard(path)
                warnings.warn(
                    f"table cache entry {path}: {problem}; discarded and recomputed"
                    + ("" if free else " (it cannot be removed: the new table is not cached)"),
                    CacheWarning, stacklevel=2)
                if not free:
                    path = None
        estimate = self._memory(len(points))
        if estimate is not None:
            limits.check(*estimate)
        table = self._compute(points)
        if path is not None and self._table_problem(table, len(points)) is None:
            _save_atomically(path, table, {**record, "table_sha256": self._table_digest(table)})
        return table

    # ------------------------------------------------------------------ the cache

    def _record(self, points: np.ndarray) -> dict[str, Any]:
        """What an entry for ``points`` is for (stored with it, compared on load)."""
        return {"format": _ENTRY_FORMAT, "problem": self.CACHE,
                "cache_version": self.CACHE_VERSION,
                "key_sha256": hashlib.sha256(repr(self._cache_key()).encode()).hexdigest(),
                "points_shape": list(points.shape),
                "points_sha256": hashlib.sha256(
                    np.ascontiguousarray(points, np.float64).tobytes()).hexdigest(),
                "coefficients": list(self.COEFFICIENTS)}

    def _table_digest(self, table: Mapping[str, np.ndarray]) -> str:
        """SHA-256 of the coefficient arrays: names, shapes and float64 bytes, in order."""
        digest = hashlib.sha256()
        for name in self.COEFFICIENTS:
            values = np.ascontiguousarray(table[name], np.float64)
            digest.update(f"{name}:{values.shape}:".encode())
            digest.update(values.tobytes())
        return digest.hexdigest()

    def _table_problem(self, table: Mapping[str, np.ndarray], n: int) -> str | None:
        """Why ``table`` is not a table of ``n`` points (``None``: it is)."""
        allowed = self._nonfinite_allowed(table)
        for name in self.COEFFICIENTS:
            values = table[name]
            if values.dtype.kind != "f" or values.shape != (n,):
                return (f"{name} holds {values.dtype} values of shape {values.shape}, not one "
                        f"number per point ({n} points)")
            bad = ~np.isfinite(values)
            if name in allowed:
                bad &= ~np.asarray(allowed[name], bool)
            if bad.any():
                return f"{name} has {int(bad.sum())} non-finite values"
        return None

    def _read_entry(self, path: Path, points: np.ndarray, record: Mapping[str, Any]
                    ) -> tuple[dict[str, np.ndarray] | None, str | None]:
        """``(table, None)``: a verified entry; ``(None, None)``: none; ``(None, why)``: an entry
        that cannot be used."""
        try:
            mode = path.stat().st_mode
        except FileNotFoundError:
            return None, None
        except OSError as error:
            return None, f"cannot be read ({type(error).__name__}: {error})"
        if stat.S_ISDIR(mode):
            return None, "a directory stands in place of the file"
        if not stat.S_ISREG(mode):
            return None, "not a regular file"
        try:
            stored = np.load(path, allow_pickle=False)
            if not isinstance(stored, np.lib.npyio.NpzFile):
                return None, "not an .npz archive"
            with stored:
                if _RECORD not in stored.files:
                    return None, ("it has no record of its points and no checksum (an older "
                                  "version's entry), so it cannot be verified")
                found = json.loads(str(stored[_RECORD][()]))
                missing = [k for k in self.COEFFICIENTS if k not in stored.files]
                if missing:
                    return None, f"it lacks {', '.join(missing)}"
                table = {k: np.asarray(stored[k]) for k in self.COEFFICIENTS}
        except Exception as error:  # noqa: BLE001 - any damage (BadZipFile, EOFError, ...)
            text = str(error).splitlines()[0] if str(error) else ""
            return None, f"damaged ({type(error).__name__}{': ' + text if text else ''})"
        if not isinstance(found, dict):
            return None, "its record is not a record"
        for name, what in (("format", "the entry format"), ("problem", "the problem"),
                           ("cache_version", "the cache version"),
                           ("key_sha256", "the cache key's checksum (other settings)"),
                           ("points_shape", "the points' shape"),
                           ("points_sha256", "the points' checksum (other points)"),
                           ("coefficients", "the coefficient names")):
            if found.get(name) != record[name]:
                return None, (f"{what} differs: {found.get(name)!r} stored, {record[name]!r} "
                              "expected")
        problem = self._table_problem(table, len(points))
        if problem is not None:
            return None, problem
        if found.get("table_sha256") != self._table_digest(table):
            return None, "the table's checksum does not match its values"
        return table, None

    def features(self, points: np.ndarray) -> dict[str, np.ndarray]:
        table = self.coefficients(points)
        n = len(table[self.COEFFICIENTS[0]])
        return {"metric": table[self.metric_name], "sink": np.zeros(n, bool), **table}

    def goal_mask(self, features: Mapping[str, np.ndarray], goal_range: float) -> np.ndarray:
        """The conjunction of the conditions; band ranges shrink with the primary's."""
        scale = goal_range / self.goal.range if self.goal.kind == "band" else 1.0
        mask = np.ones(len(features["metric"]), bool)
        for c in self.conditions:
            values = np.asarray(features[c.coefficient])
            if c.kind == "band":
                mask &= np.abs(values - c.value) <= c.range * scale
            elif c.kind == "at_least":
                mask &= values >= c.value
            else:
                mask &= values <= c.value
        return mask

    def _cache_path(self, points: np.ndarray) -> Path:
        digest = hashlib.sha256()
        digest.update(f"v{self.CACHE_VERSION}".encode())
        digest.update(repr(self._cache_key()).encode())
        digest.update(np.ascontiguousarray(points).tobytes())
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        return base / "mgap-jax" / self.CACHE / f"{digest.hexdigest()[:32]}.npz"

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["goal_conditions"] = [c.text() for c in self.conditions]
        out["fixed"] = {s: getattr(self.config, s) for s in self.STATES
                        if s not in self.state_names}
        return out


def _discard(path: Path) -> bool:
    """Remove a cache entry that cannot be used (a file, a link, or an empty directory); whether
    its place is free now (a directory with files in it is left as it is)."""
    try:
        if path.is_dir() and not path.is_symlink():
            path.rmdir()
        else:
            path.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        return False
    return True


def _save_atomically(path: Path, table: Mapping[str, np.ndarray], record: Mapping[str, Any]
                     ) -> None:
    """Write the entry through :func:`mgap_jax.atomic.write_file_atomically`: a reader sees the
    old entry or the new one, never a part (a kill leaves at most a hidden ``.tmp`` file, which
    the next write removes). An unwritable cache only costs a recomputation."""
    stream = io.BytesIO()
    np.savez(stream, **table, **{_RECORD: np.array(json.dumps(record))})
    try:
        write_file_atomically(path, stream.getvalue())
    except OSError:
        return
