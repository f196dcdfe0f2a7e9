"""Sweeps: the cartesian product of configuration values, times seeds, in as few compiled batches
as the values allow.

A grid maps configuration keys (``learning.alpha``, or the short ``alpha``: :func:`expand_key`,
the same for ``--grid`` and :func:`sweep`) to lists of values.
Every grid point is run for every seed. Values of the keys in
:data:`mgap_jax.runs.driver.BATCHED_LEARNING` (learning rate, discount, exploration, rewards) do not
change what is compiled: all points that differ only in them are one *group*, learned as one
batch of runs by :func:`mgap_jax.runs.driver.run`. Any other key (spacing, ``gf``, levels, budget,
goal, PC thresholds) starts a new group. A run of a sweep equals the single run of its
configuration and seed. The seeds are ``--seeds`` from ``run.seed`` on, the same for every
point: ``run.seed`` and ``run.seeds`` are refused as grid keys.

A sweep directory holds ``sweep.json`` (what was asked: the configuration, the grid, the seeds),
``groups/NNNN.json`` (one per finished group, written atomically as soon as it is done, so an
interrupted sweep rerun with the same arguments continues from the finished groups), and at the
end ``runs.csv`` and ``runs.json`` (one row per run), ``summary.json`` (medians and spreads per
grid point), figures and ``report.md``.

Several processes: started with ``jax.distributed.initialize`` (``mgap sweep --coordinator``),
every process runs the same sweep; each group's runs are split into ``jax.process_count()``
contiguous shares, process ``k`` learns share ``k`` (itself split over its local devices), and
the rows are gathered over JAX's distributed runtime (``multihost_utils.process_allgather``) so
that every process ends with the whole table. Process 0 alone reads and writes the sweep
directory: it decides which groups are already finished and tells the others. A run's result does
not depend on which process or device learned it, or on the other runs of its batch.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils

from mgap_jax import config as config_module
from mgap_jax.atomic import check_writable, dumps_json, write_json_atomically
from mgap_jax.config import SEED_MAX, Config, ConfigError
from mgap_jax.core import limits
from mgap_jax.core.limits import INT32_MAX
from mgap_jax.runs import driver, results
from mgap_jax.runs.progress import Progress
from mgap_jax.runs.records import SweepResult

MAX_RUNS = 10_000
_SECTIONS = ("learning", "aag", "pc", "ga", "budget", "run", "problem")
#: Keys that cannot vary over a grid: a sweep's seeds are ``--seeds`` from ``run.seed`` on,
#: the same for every grid point (every other ``run.*`` key starts a group of its own).
_NOT_GRID_KEYS = {
    "run.seed": "the seeds come from --seeds (run.seed onwards, the same for every point); "
                "set run.seed in the config",
    "run.seeds": "the seeds come from --seeds (the same for every point)",
}


def _short_names() -> dict[str, str]:
    """Key names that belong to one section only (``alpha`` is ``learning.alpha``)."""
    seen: dict[str, list[str]] = {}
    for section in ("learning", "aag", "pc", "ga", "budget", "run"):
        for name in config_module.SECTIONS[section].__dataclass_fields__:
            seen.setdefault(name, []).append(f"{section}.{name}")
    return {name: full[0] for name, full in seen.items() if len(full) == 1}


def _value(text: str) -> Any:
    """A grid value as TOML reads it (numbers, booleans, strings, lists); bare words are
    strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def expand_key(key: str, *, flag: str = "--grid") -> str:
    """A grid key in full: ``section.key`` as given, or the section of a short name that
    belongs to one section only (``alpha`` is ``learning.alpha``, ``gf`` is ``aag.gf``). The
    command's ``--grid`` and :func:`sweep` both take keys through here.

    Raises:
      ConfigError: an unknown key, or ``run.seed`` / ``run.seeds`` (the seeds are the
        sweep's own); the message starts with ``flag`` and the key.

    >>> expand_key("alpha"), expand_key("aag.gf"), expand_key("problem.spacing")
    ('learning.alpha', 'aag.gf', 'problem.spacing')
    """
    short = _short_names()
    full = short.get(key, key)
    section, dot, name = full.partition(".")
    if not dot or section not in _SECTIONS:
        raise ConfigError(f"{flag} {key}: unknown key (expected section.key such as "
                          f"learning.alpha, or one of {', '.join(sorted(short))})")
    if section != "problem":
        known = config_module.SECTIONS[section].__dataclass_fields__
        if name not in known:
            raise ConfigError(f"{flag} {key}: unknown key {full} (expected one of "
                              f"{', '.join(f'{section}.{k}' for k in sorted(known))})")
    if full in _NOT_GRID_KEYS:
        raise ConfigError(f"{flag} {key}: {full} cannot be a grid key: {_NOT_GRID_KEYS[full]}")
    return full


def expand_grid(grid: Mapping[str, Sequence[Any]]) -> dict[str, list[Any]]:
    """``grid`` with every key in full (:func:`expand_key`), its values as lists; a key given
    twice (``alpha`` and ``learning.alpha``) is refused."""
    out: dict[str, list[Any]] = {}
    for key, values in grid.items():
        full = expand_key(key)
        if full in out:
            raise ConfigError(f"--grid {key}: given twice ({full})")
        try:
            if isinstance(values, str | Mapping):
                raise TypeError
            out[full] = list(values)
        except TypeError:
            raise ConfigError(f"--grid {key}: expected a list of values, got {values!r}") from None
    return out


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["alpha=0.01,0.05", "gamma=0.5,0.7"]`` as ``{"learning.alpha": [...], ...}``."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise ConfigError(f"--grid: expected KEY=V1,V2,... (e.g. alpha=0.01,0.05), "
                              f"got {item!r}")
        full = expand_key(key)
        parts = _split_values(values)
        if full in grid:
            raise ConfigError(f"--grid {key}: given twice")
        grid[full] = [_value(v) for v in parts]
    if not grid:
        raise ConfigError("--grid: expected at least one KEY=V1,V2,... (an empty grid)")
    return grid


def _split_values(text: str) -> list[str]:
    """Split at commas outside brackets (``spacing=[50,50],[25,25]``)."""
    parts, depth, current = [], 0, ""
    for char in text:
        if char == "," and depth == 0:
            parts.append(current.strip())
            current = ""
            continue
        depth += char == "["
        depth -= char == "]"
        current += char
    parts.append(current.strip())
    if any(not p for p in parts):
        raise ConfigError(f"--grid: an empty value in {text!r}")
    return parts


def points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The grid points in order (the last key varies fastest)."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def point_config(config: Config, point: Mapping[str, Any], problem: Any = None) -> Config:
    """``config`` with the point's values (validated; errors name the key). With ``problem``
    (a problem instance the sweep was given) the ``[problem]`` table cannot vary."""
    changes: dict[str, dict[str, Any]] = {}
    for key, value in point.items():
        section, _, name = key.partition(".")
        changes.setdefault(section, {})[name] = value
    if problem is not None and "problem" in changes:
        name = next(iter(changes["problem"]))
        raise ConfigError(f"--grid problem.{name}: the problem was given (problem=), so its "
                          "[problem] table cannot vary; sweep a problem built from the config, "
                          "or one sweep per problem")
    changed = config.replace(**changes)
    if "problem" in changes:
        limits.check_run(changed, runs=1,  # before the problem builds its tables
                         box=driver.problem_box(changed))
        driver.build_problem(changed)  # the problem validates its own keys
    return changed


def _group_key(config: Config) -> str:
    data = config_module.to_dict(config)
    data.pop("name", None)
    data.pop("description", None)
    for name in driver.BATCHED_LEARNING:
        data["learning"].pop(name, None)
    return json.dumps(data, sort_keys=True, default=str)


def _spec(config: Config, grid, seeds) -> dict[str, Any]:
    return {"config": config_module.dumps(config), "grid": grid, "seeds": list(seeds)}


def _rows_of(result, point_index: Sequence[int], point_list, seeds_of_runs, wall: float):
    summary = results.summary(result)
    runs = summary.get("runs", [summary])
    rows = []
    for b, run in enumerate(runs):
        levels = run["levels"]
        rows.append({
            "point": point_index[b],
            **point_list[point_index[b]],
            "seed": seeds_of_runs[b],
            "episodes_used": run["episodes_used"],
            "episodes_allowed": run["episodes_allowed"],
            "episodes_per_level": [lv["episodes"] for lv in levels],
            "levels_reached": len(levels),
            "final_success": run["final_success"],
            "states_multi": run["states_multi"],
            "states_single": run["states_single"],
            "wall_seconds": wall / len(runs),
        })
    first = result.levels[0].regions[0]
    curves = {}
    for b in range(len(runs)):
        curves.setdefault(point_index[b], []).append(
            {"episodes": first.history_episodes[:, b].tolist(),
             "success": first.history_success[:, b].tolist()})
    return rows, curves


def _processes() -> tuple[int, int]:
    """This process's index and the number of processes (1 without ``jax.distributed``)."""
    return jax.process_index(), jax.process_count()


def _allgather(data: Any) -> list[Any]:
    """Every process's ``data`` (JSON-able), in process order, on every process."""
    index, count = _processes()
    if count == 1:
        return [data]

    encoded = np.frombuffer(dumps_json(data).encode(), np.uint8)
    sizes = np.asarray(multihost_utils.process_allgather(
        np.array([encoded.size], np.int32))).reshape(count)
    padded = np.zeros(int(sizes.max()), np.uint8)
    padded[:encoded.size] = encoded
    gathered = np.asarray(multihost_utils.process_allgather(padded)).reshape(count, -1)
    return [json.loads(bytes(gathered[k, :sizes[k]]).decode()) for k in range(count)]


def _open_directory(directory: Path | None, spec: dict[str, Any], n_groups: int,
                    leader: bool) -> dict[int, Any]:
    """Check or start the sweep directory (process 0 only) and return its finished groups,
    the same on every process; an error there is raised on every process."""
    payload: dict[str, Any] = {"error": None, "finished": {}}
    if leader and directory is not None:
        try:
            _check_out(directory)
            spec_path = directory / "sweep.json"
            if spec_path.is_file():
                if json.loads(spec_path.read_text()) != json.loads(dumps_json(spec)):
                    raise FileExistsError(f"--out: {directory} holds a different sweep (use "
                                          "another directory)")
            elif directory.exists() and any(directory.iterdir()):
                raise FileExistsError(f"--out: {directory} exists and is not a sweep directory")
            else:
                write_json_atomically(spec_path, spec)
            for g in range(n_groups):
                stored = directory / "groups" / f"{g:04d}.json"
                if stored.is_file():
                    payload["finished"][str(g)] = json.loads(stored.read_text())
        except FileExistsError as error:
            payload["error"] = str(error)
    payload = _allgather(payload)[0]
    if payload["error"] is not None:
        raise FileExistsError(payload["error"])
    return {int(g): data for g, data in payload["finished"].items()}


def _check_out(directory: Path) -> None:
    """Refuse a sweep directory that is a file or cannot be written (before any work)."""
    if directory.exists() and not directory.is_dir():
        raise FileExistsError(f"--out: {directory} exists and is not a directory")
    check_writable(directory / "sweep.json", "--out")


def _share(n_runs: int, index: int, count: int) -> range:
    """The contiguous share of ``n_runs`` runs that process ``index`` of ``count`` learns."""
    bounds = np.linspace(0, n_runs, count + 1).round().astype(int)
    return range(int(bounds[index]), int(bounds[index + 1]))


def sweep(config: Config, grid: Mapping[str, Sequence[Any]], seeds: int | None = None, *,
          out: str | Path | None = None, max_runs: int = MAX_RUNS, force: bool = False,
          progress: Progress | None = None,
          on_group: Callable[[int, int], None] | None = None,
          on_start: Callable[[int, int], None] | None = None,
          problem: Any = None) -> SweepResult:
    """Run every grid point for ``seeds`` seeds (``run.seed`` onwards).

    Args:
      config: the base configuration (without ``[problem] name`` when ``problem`` is given).
      grid: key to values; a key is ``section.key`` or a short name of one section only
        (``{"alpha": [0.01, 0.1], "gf": [0.2, 0.5]}``, :func:`expand_key`, as ``--grid``).
      seeds: seeds per grid point (``run.seeds`` by default).
      out: the sweep directory, where finished groups are kept (and found again when the same
        sweep is rerun).
      max_runs, force: more runs than ``max_runs`` are refused unless ``force``.
      progress: receives every group's level starts and blocks.
      on_group: called as ``on_group(done, total)`` after each group.
      on_start: called as ``on_start(runs, groups)`` once the sweep is checked.
      problem: the problem instance of every point (a problem of your own, not in
        :data:`mgap_jax.envs.PROBLEMS`); the ``[problem]`` keys cannot then be grid keys.

    Returns:
      The :class:`~mgap_jax.runs.records.SweepResult` (its ``grid`` keys in full).

    Examples:
      >>> result = sweep(config, {"alpha": [0.01, 0.1]}, 4, problem=Design())  # doctest: +SKIP
    """
    began = time.perf_counter()
    config = driver.with_problem(config, problem)
    if seeds is None:
        seeds = config.run.seeds
    grid = expand_grid(grid)
    if not grid or any(not v for v in grid.values()):
        raise ConfigError("--grid: expected at least one value per key (an empty grid)")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= INT32_MAX:
        raise ConfigError(f"--seeds: expected a positive number of seeds (at most "
                          f"{INT32_MAX}), got {seeds}")
    if config.run.seed + seeds - 1 > SEED_MAX:
        raise ConfigError(f"--seeds: expected run.seed + --seeds - 1 <= {SEED_MAX} (32-bit "
                          f"seeds), got {config.run.seed} + {seeds} - 1")
    directory = Path(out) if out is not None else None
    index_of_process, processes = _processes()
    if directory is not None and processes == 1:  # several: process 0 checks it, below
        _check_out(directory)
    point_list = points(grid)
    total_runs = len(point_list) * seeds
    if total_runs > max_runs and not force:
        raise ConfigError(f"--grid: {total_runs} runs exceed --max-runs {max_runs} "
                          "(pass --force to run them)")
    configs = [point_config(config, p, problem) for p in point_list]
    order: dict[str, list[int]] = {}
    for i, c in enumerate(configs):
        order.setdefault(_group_key(c), []).append(i)
    groups = list(order.values())

    for members in groups:  # each process learns its share of a group's runs as one batch
        share = -(-len(members) * seeds // processes)
        box = (driver.problem_box(configs[members[0]]) if problem is None
               else driver.box_of(problem))
        limits.check_run(configs[members[0]], runs=share, seeds_key="--seeds", box=box)
    seed_values = [config.run.seed + s for s in range(seeds)]
    leader = index_of_process == 0
    finished = _open_directory(directory, _spec(config, grid, seed_values), len(groups), leader)

    rows: list[dict[str, Any]] = []
    curves: dict[int, list] = {}
    if on_start is not None:
        on_start(total_runs, len(groups))
    for g, members in enumerate(groups):
        data = finished.get(g)
        if data is None:
            group_config = configs[members[0]]
            learnings = [configs[i].learning for i in members for _ in seed_values]
            run_seeds = [s for _ in members for s in seed_values]
            index = [i for i in members for _ in seed_values]
            mine = _share(len(run_seeds), index_of_process, processes)
            data = {"rows": [], "curves": {}}
            if len(mine):
                started = time.perf_counter()
                result = driver.run(group_config, problem=problem,
                                    seeds=[run_seeds[b] for b in mine],
                                    learning=[learnings[b] for b in mine], progress=progress)
                group_rows, group_curves = _rows_of(
                    result, [index[b] for b in mine], point_list, [run_seeds[b] for b in mine],
                    time.perf_counter() - started)
                data = {"rows": group_rows,
                        "curves": {str(k): v for k, v in group_curves.items()}}
            if processes > 1:
                data = _merge(_allgather(data))
            if leader and directory is not None:
                write_json_atomically(directory / "groups" / f"{g:04d}.json", data)
        rows.extend(data["rows"])
        for k, v in data["curves"].items():
            curves.setdefault(int(k), []).extend(v)
        if on_group is not None:
            on_group(g + 1, len(groups))
    rows.sort(key=lambda r: (r["point"], r["seed"]))
    return SweepResult(config=config, grid=grid, seeds=seed_values, rows=rows,
                       groups=len(groups), wall_seconds=time.perf_counter() - began,
                       curves=curves)


def _merge(shares: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One group's rows and curves from the processes' shares, in run order."""
    merged: dict[str, Any] = {"rows": [], "curves": {}}
    for share in shares:
        merged["rows"].extend(share["rows"])
        for k, v in share["curves"].items():
            merged["curves"].setdefault(k, []).extend(v)
    return merged


# ---------------------------------------------------------------------------- tables


def _quartiles(values) -> dict[str, float]:
    arr = np.asarray(values, np.float64)
    q1, median, q3 = np.percentile(arr, [25, 50, 75])
    return {"median": float(median), "q1": float(q1), "q3": float(q3),
            "min": float(arr.min()), "max": float(arr.max())}


def summary(result: SweepResult) -> dict[str, Any]:
    per_point = []
    for i, point in enumerate(points(result.grid)):
        mine = [r for r in result.rows if r["point"] == i]
        per_point.append({
            "point": i, **point, "runs": len(mine),
            "episodes_used": _quartiles([r["episodes_used"] for r in mine]),
            "final_success": _quartiles([r["final_success"] for r in mine]),
            "states_multi": _quartiles([r["states_multi"] for r in mine]),
        })
    return {"name": result.config.name, "grid": result.grid, "seeds": result.seeds,
            "runs": len(result.rows), "groups": result.groups,
            "wall_seconds": result.wall_seconds, "points": per_point}


def csv_text(result: SweepResult) -> str:
    keys = list(result.grid)
    head = ["point", *keys, "seed", "episodes_used", "episodes_allowed", "episodes_per_level",
            "levels_reached", "final_success", "states_multi", "states_single", "wall_seconds"]
    stream = io.StringIO()
    writer = csv.writer(stream)
    writer.writerow(head)
    for row in result.rows:
        writer.writerow([json.dumps(row[k]) if isinstance(row[k], list) else row[k]
                         for k in head])
    return stream.getvalue()


