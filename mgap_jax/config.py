"""Run configuration: frozen dataclasses read from TOML, validated with messages naming the key.

A configuration has the sections ``[problem]`` (handed to the problem, which validates its own
keys), ``[learning]``, ``[aag]``, ``[pc]``, ``[budget]`` and ``[run]``. Unknown keys, wrong types
and out-of-range values raise :class:`ConfigError` naming the key, e.g.
``learning.alpha: expected a number in (0, 1], got 2.0``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    Raised as ``ConfigError(reason, key=KEY)`` its message is ``KEY: reason`` and it keeps both:
    ``key`` (``section.name``, or what else it is about, e.g. ``config`` for the file) and
    ``reason``; raised with a message alone, both are None.
    """

    def __init__(self, message: str, *, key: str | None = None):
        super().__init__(message if key is None else f"{key}: {message}")
        self.key = key
        self.reason = message if key is not None else None


#: The largest finite float32: a config number beyond it would be inf in a float32 run.
FLOAT32_MAX = 3.4028234663852886e38


def check(predicate: Callable[[Any], bool], expected: str) -> dict:
    """Field metadata: ``predicate(value)`` must hold, else the message says ``expected``."""
    return {"check": predicate, "expected": expected}


def _coerce(value: Any, tp, name: str) -> Any:
    """Check ``value`` against the annotation ``tp`` (int, float, bool, str, tuples, unions)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(tp):
            if option is type(None):
                if value is None:
                    return None
                continue
            try:
                return _coerce(value, option, name)
            except ConfigError as error:
                errors.append(error.reason or str(error))
        raise ConfigError(" or ".join(errors), key=name)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"expected a list, got {value!r}", key=name)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{name}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"expected a list of {len(args)}, got {len(value)} entries",
                              key=name)
        return tuple(_coerce(v, a, f"{name}[{i}]") for i, (v, a) in enumerate(zip(value, args,
                                                                                  strict=True)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", key=name)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}", key=name)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"expected a number, got {value!r}", key=name)
        if not math.isfinite(value):
            raise ConfigError(f"expected a finite number, got {value!r}", key=name)
        if abs(value) > FLOAT32_MAX:  # a float32 run would hold it as inf
            raise ConfigError(f"expected a number of magnitude at most {FLOAT32_MAX:.4g} "
                              f"(float32's range), got {value!r}", key=name)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", key=name)
        return value
    if tp is typing.Any:
        return value
    raise TypeError(f"unsupported annotation {tp!r} for {name}")


def from_mapping(cls, data: Mapping[str, Any] | None, section: str):
    """Build the frozen dataclass ``cls`` from ``data``, rejecting unknown keys and bad values."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(
            f"{section}.{unknown[0]}: unknown key (expected one of {', '.join(sorted(known))})"
        )
    values = {}
    for name, spec in known.items():
        key = f"{section}.{name}"
        if name not in data:
            if spec.default is dataclasses.MISSING and spec.default_factory is dataclasses.MISSING:
                raise ConfigError("missing (required)", key=key)
            continue
        value = _coerce(data[name], hints[name], key)
        rule = spec.metadata.get("check")
        if rule is not None and value is not None and not rule(value):
            raise ConfigError(f"expected {spec.metadata['expected']}, got {value!r}", key=key)
        _check_int_range(value, key, spec.metadata.get("max_int", INT32_MAX))
        values[name] = value
    return cls(**values)


#: Integers of a configuration enter the compiled learner as 32-bit values (budgets, steps,
#: counts): larger ones would wrap around. A field may allow more (``max_int`` metadata).
INT32_MAX = 2**31 - 1


def _check_int_range(value: Any, key: str, largest: int) -> None:
    """Refuse an integer (or one inside a list) outside ``-2^31 .. largest``."""
    if isinstance(value, tuple | list):
        for item in value:
            _check_int_range(item, key, largest)
        return
    if isinstance(value, int) and not isinstance(value, bool) and not (
            -INT32_MAX - 1 <= value <= largest):
        raise ConfigError(f"expected an integer of at most {largest} (a 32-bit value), got "
                          f"{value}", key=key)


def to_mapping(obj) -> dict[str, Any]:
    """A dataclass as plain TOML-ready values (tuples become lists, ``None`` is left out)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        out[f.name] = _plain(value)
    return out


def _plain(value):
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


_positive = check(lambda v: v > 0, "a positive number")
#: The largest episode budget and PC interval: their sum stays a 32-bit integer.
MAX_EPISODES = 1_000_000_000
#: Seeds are 32-bit random keys: ``run.seed + run.seeds - 1`` at most this.
SEED_MAX = 2**32 - 1
_unit_interval = check(lambda v: 0 <= v <= 1, "a number in [0, 1]")
#: Rewards: an action value sums up to ``max_steps`` of them, and must stay finite in float32.
MAX_REWARD = 1e30
_reward = check(lambda v: abs(v) <= MAX_REWARD,
                f"a reward of magnitude at most {MAX_REWARD:g} (the action values stay finite "
                "in float32)")


@dataclass(frozen=True)
class LearningConfig:
    """Q-learning (SPEC 1). ``epsilon`` is the probability of a random action."""

    alpha: float = field(default=0.01, metadata=check(lambda v: 0 < v <= 1, "a number in (0, 1]"))
    gamma: float = field(default=0.7, metadata=_unit_interval)
    gamma_start: float | None = field(default=None, metadata=_unit_interval)
    gamma_episodes: int = field(default=0, metadata=check(lambda v: v >= 0, "an integer >= 0"))
    epsilon_start: float = field(default=1.0, metadata=_unit_interval)
    epsilon_end: float = field(default=1.0, metadata=_unit_interval)
    epsilon_episodes: int = field(default=0, metadata=check(lambda v: v >= 0, "an integer >= 0"))
    max_steps: int = field(
        default=0, metadata=check(lambda v: v >= 0, "an integer >= 0 (0: 4 x sum of grid shape)")
    )
    boundary_reward: float = field(default=-1.0, metadata=_reward)
    goal_reward: float = field(default=20.0, metadata=_reward)
    chunk: int = field(default=16384, metadata=check(lambda v: v >= 16, "an integer >= 16"))
    # "auto": by the backend (vmapped on an accelerator, one after another on a CPU); false or
    # 0: one after another; true: all items vmapped; k >= 1: groups of k items vmapped
    items_in_parallel: bool | int | str = field(
        default="auto",
        metadata=check(lambda v: v == "auto" if isinstance(v, str) else v is True or v >= 0,
                       '"auto", true, false or an integer >= 0 (0 or false: one after another; '
                       'true: all at once)'),
    )


@dataclass(frozen=True)
class AAGConfig:
    """Multi-resolution discretization around Regions Of Interest (SPEC 3)."""

    enabled: bool = True
    levels: int = field(default=3, metadata=check(lambda v: v >= 1, "an integer M >= 1"))
    gf: float = field(
        default=0.2,
        metadata=check(
            lambda v: 0 < v < 1 and abs(1 / v - round(1 / v)) < 1e-9,
            "a factor gf in (0, 1) with 1/gf an integer",
        ),
    )
    cluster_method: str = field(
        default="inconsistent",
        metadata=check(lambda v: v in ("inconsistent", "distance"), '"inconsistent" or "distance"'),
    )
    cluster_cutoff: float = field(default=1.0, metadata=_positive)
    cluster_depth: int = field(default=2, metadata=check(lambda v: v >= 1, "an integer >= 1"))
    carry_over: bool = True  # false: every level starts from zero ("brute force", Ch. VIII.3.a)


@dataclass(frozen=True)
class PCConfig:
    """Policy comparison and Monte-Carlo performance as the stopping rule (SPEC 5).

    ``random_actions``: the fraction of the decisions of every Monte-Carlo rollout of a run (the
    pauses' and the final success) taken uniformly at random, the standard epsilon-greedy
    evaluation: with that probability an action drawn uniformly from all the problem's actions
    (the greedy one included), else the greedy one (0.05 for the four-state airfoil,
    Ch. VIII.1.c); 0 rolls out the greedy policy."""

    enabled: bool = True
    every: int = field(
        default=200,
        metadata=check(lambda v: 1 <= v <= MAX_EPISODES,
                       f"a positive integer (at most {MAX_EPISODES} episodes)"),
    )
    rollouts: int = field(default=500, metadata=check(lambda v: v >= 1, "a positive integer"))
    max_policy_change: float = field(default=0.05, metadata=_unit_interval)
    min_success: float = field(default=0.98, metadata=_unit_interval)
    random_actions: float = field(
        default=0.0,
        metadata=check(lambda v: 0 <= v < 1, "a number in [0, 1) (the fraction of random "
                                             "decisions in an evaluation rollout)"),
    )


@dataclass(frozen=True)
class GAConfig:
    """Function approximation of every action table by the GA (SPEC 4); off by default.

    When on, every pause fits each action table of each run from all vertices learned so far,
    PC compares and rolls out the approximated greedy policy (Eq. 5.2), and the final controller
    uses each level's approximation inside that level's regions (``controller =
    "approximation"``) or the tables (``"table"``). ``exclude_goals`` leaves the pseudo-goals
    (terminal, never updated) out of the data.

    ``fitness`` is what the GA minimises: ``"policy"`` (default), one genome for all action
    tables of a region, scored by the share of its vertices whose greedy action the fits do not
    keep, fitted and left out one at a time (PC judges the policy, not the values);
    ``"press"``, every table's leave-one-out error, which judges a fit on points it was not
    fitted to (an interpolant scores +inf); or ``"mse"``, Eq. 4.8 on the fitted points (the
    dissertation's; the Ch. IV illustrations use it).
    ``parsimony`` (Ch. XII, items 5-6): the smallest genome within ``1 + parsimony`` times the
    best fitness wins; ``size_penalty`` adds that much per stored number. ``fallback =
    "tables"``: at each pause PC also scores the table's greedy policy, and a region whose
    approximated policy succeeds less often by more than ``fallback_tolerance`` is judged on its
    table at that pause. ``corrections``: at the end of a level the final controller keeps the
    table's greedy action at the vertices where the fits' differs (two stored numbers each: the
    vertex and its action), and a region whose fits and corrections would store as many numbers
    as its table keeps the table; without corrections a region keeps its table when its fits
    failed PC at its last pause. ``data``: ``"region"`` fits every region from its own
    vertices, ``"all"`` the whole level from every vertex learned so far (the dissertation's)."""

    enabled: bool = False
    max_gene: int = field(
        default=15, metadata=check(lambda v: 0 <= v <= 15, "an integer in 0..15 (the size gene)")
    )
    max_basis: int = field(
        default=0, metadata=check(lambda v: v >= 0, "an integer >= 0 (0: no cap)")
    )
    allow_underdetermined: bool = True
    exclude_goals: bool = False
    data: str = field(
        default="region",
        metadata=check(lambda v: v in ("region", "all"), '"region" or "all"'),
    )
    fitness: str = field(
        default="policy",
        metadata=check(lambda v: v in ("press", "mse", "policy"),
                       '"press" (leave-one-out error), "mse" (Eq. 4.8, on the fitted points) '
                       'or "policy" (the greedy actions kept)'),
    )
    parsimony: float = field(
        default=0.05,
        metadata=check(lambda v: v >= 0, "a number >= 0 (relative tolerance on the best "
                                         "fitness within which the smallest genome wins)"),
    )
    size_penalty: float = field(
        default=0.0, metadata=check(lambda v: v >= 0, "a number >= 0 (added per parameter)")
    )
    corrections: bool = True
    fallback: str = field(
        default="tables",
        metadata=check(lambda v: v in ("tables", "none"), '"tables" or "none"'),
    )
    fallback_tolerance: float = field(
        default=0.02, metadata=check(lambda v: 0 <= v <= 1, "a number in [0, 1]")
    )
    controller: str = field(
        default="approximation",
        metadata=check(lambda v: v in ("approximation", "table"), '"approximation" or "table"'),
    )
    population: int = field(default=40, metadata=check(lambda v: v >= 4, "an integer >= 4"))
    max_generations: int = field(
        default=100, metadata=check(lambda v: v >= 1, "a positive integer")
    )
    stall_generations: int = field(
        default=50, metadata=check(lambda v: v >= 1, "a positive integer")
    )


@dataclass(frozen=True)
class BudgetConfig:
    """Episode budget per level and per ROI (5000 in the dissertation)."""

    episodes: int = field(
        default=5000,
        metadata=check(lambda v: 1 <= v <= MAX_EPISODES,
                       f"a positive budget (at most {MAX_EPISODES} episodes)"),
    )


@dataclass(frozen=True)
class RunConfig:
    """Seeds, precision and the final evaluation."""

    seed: int = field(
        default=0,
        metadata={**check(lambda v: 0 <= v <= SEED_MAX, f"an integer in 0..{SEED_MAX} (a 32-bit "
                                                        "seed)"),
                  "max_int": SEED_MAX},
    )
    seeds: int = field(default=1, metadata=check(lambda v: v >= 1, "a positive integer"))
    dtype: str = field(
        default="float32",
        metadata=check(lambda v: v in ("float32", "float64"), '"float32" or "float64"'),
    )
    final_rollouts: int = field(
        default=1000, metadata=check(lambda v: v >= 1, "a positive integer")
    )
    q_snapshots: tuple[int, ...] = field(
        default=(), metadata=check(lambda v: all(n >= 1 for n in v),
                                   "episode counts >= 1 (multiples of pc.every)")
    )


def _tables(v) -> bool:
    return all(isinstance(item, Mapping) for item in v)


@dataclass(frozen=True)
class StudyConfig:
    """Variants of one Q-learning problem learned side by side in one batch (Ch. VIII.1.b-c).

    ``problem`` lists ``[problem]`` changes that keep the number of states (spacing, goal, ...)
    and ``learning`` lists changes of the batched learning scalars (alpha, gamma, gamma_start,
    epsilon_start, epsilon_end, boundary_reward, goal_reward); each entry may have a ``name``.
    Every learning variant runs on every problem variant for every seed. ``series`` names problem
    variants whose greedy controllers are then commanded one after another, ``series_steps``
    decisions each, from each of ``series_starts`` (Table XXIV, XXV).
    """

    problem: tuple[Any, ...] = field(
        default=(), metadata=check(_tables, "a list of tables of [problem] keys")
    )
    learning: tuple[Any, ...] = field(
        default=(), metadata=check(_tables, "a list of tables of [learning] keys")
    )
    series: tuple[str, ...] = ()
    series_steps: int = field(default=50, metadata=check(lambda v: v >= 1, "a positive integer"))
    series_starts: tuple[tuple[float, ...], ...] = ()

    @property
    def enabled(self) -> bool:
        return bool(self.problem or self.learning)


@dataclass(frozen=True)
class Config:
    """A whole run. ``problem`` is the raw ``[problem]`` table, validated by the problem."""

    problem: Mapping[str, Any]
    learning: LearningConfig = LearningConfig()
    aag: AAGConfig = AAGConfig()
    pc: PCConfig = PCConfig()
    ga: GAConfig = GAConfig()
    budget: BudgetConfig = BudgetConfig()
    run: RunConfig = RunConfig()
    study: StudyConfig = StudyConfig()
    name: str = ""
    description: str = ""

    @property
    def components(self) -> list[str]:
        out = []
        if self.pc.enabled:
            out.append("PC")
        if self.aag.enabled:
            out.append("AAG")
        if self.ga.enabled:
            out.append("GA")
        return out

    def replace(self, **sections) -> Config:
        """A copy with some sections' keys changed: ``replace(run={"seeds": 8})``."""
        merged = to_dict(self)
        for section, changes in sections.items():
            if section in ("name", "description"):
                merged[section] = changes
                continue
            merged.setdefault(section, {}).update(changes)
        return from_dict(merged)


SECTIONS = {
    "learning": LearningConfig,
    "aag": AAGConfig,
    "pc": PCConfig,
    "ga": GAConfig,
    "budget": BudgetConfig,
    "run": RunConfig,
    "study": StudyConfig,
}


def from_dict(data: Mapping[str, Any]) -> Config:
    """A :class:`Config` from nested mappings (as read from TOML).

    ``[problem] name`` may be left out when the run is given its problem
    (``mgap_jax.run(config, problem=...)`` takes the name from it); a run that builds its
    problem from the configuration refuses a configuration without it
    (:func:`mgap_jax.runs.driver.build_problem`).
    """
    data = dict(data)
    unknown = sorted(set(data) - set(SECTIONS) - {"problem", "name", "description"})
    if unknown:
        raise ConfigError(
            f"{unknown[0]}: unknown section (expected problem, {', '.join(SECTIONS)})"
        )
    if isinstance(data.get("aag"), Mapping) and "gw" in data["aag"]:  # never read: refused
        raise ConfigError("is the problem's goal factor: set [problem] goal_factor (the thermal, "
                          "airfoil and wing problems take it)", key="aag.gw")
    problem = data.get("problem", {})
    if not isinstance(problem, Mapping):
        raise ConfigError(f"expected a table of keys, got {problem!r}", key="problem")
    texts = {}
    for key in ("name", "description"):
        texts[key] = data.get(key, "")
        if not isinstance(texts[key], str):
            raise ConfigError(f"expected a string, got {texts[key]!r}", key=key)
    sections = {}
    for key, cls in SECTIONS.items():
        value = data.get(key, {})
        if not isinstance(value, Mapping):
            raise ConfigError(f"expected a table of keys, got {value!r}", key=key)
        sections[key] = from_mapping(cls, value, key)
    run = sections["run"]
    if run.seed + run.seeds - 1 > SEED_MAX:
        raise ConfigError(f"run.seed: expected run.seed + run.seeds - 1 <= {SEED_MAX} (32-bit "
                          f"seeds), got {run.seed} + {run.seeds} - 1")
    every = sections["pc"].every
    for count in sections["run"].q_snapshots:
        if count % every:
            raise ConfigError(f"run.q_snapshots: expected multiples of pc.every ({every}), "
                              f"got {count}")
    return Config(problem=dict(problem), **texts, **sections)


def to_dict(config: Config) -> dict[str, Any]:
    out: dict[str, Any] = {
        "name": config.name,
        "description": config.description,
        "problem": _plain(dict(config.problem)),
    }
    for key in SECTIONS:
        if key == "study" and not config.study.enabled:
            continue  # an ordinary run has no [study] table
        out[key] = to_mapping(getattr(config, key))
    return out


def load(path: str | Path) -> Config:
    """Read a TOML configuration file."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"config: {path} is a directory (expected a TOML file)")
    try:
        with path.open("rb") as stream:
            data = tomllib.load(stream)
    except FileNotFoundError:
        raise ConfigError(f"config: no such file {str(path)!r}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config: {path} is not a text file (not UTF-8; expected a TOML "
                          "file)") from None
    except tomllib.TOMLDecodeError as error:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ConfigError(f"config: {path} is not valid TOML ({first})") from None
    except OSError as error:
        raise ConfigError(f"config: cannot read {path} "
                          f"({error.strerror or type(error).__name__})") from None
    data.setdefault("name", path.stem)
    return from_dict(data)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):  # an inline table
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} to TOML")


def dumps(config: Config) -> str:
    """The configuration as TOML text (readable back by :func:`load`)."""
    data = to_dict(config)
    lines = [
        f"name = {_toml_value(data.pop('name'))}",
        f"description = {_toml_value(data.pop('description'))}",
        "",
    ]
    for section, values in data.items():
        lines.append(f"[{section}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in values.items())
        lines.append("")
    return "\n".join(lines)
