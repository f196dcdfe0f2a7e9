"""What a run produces, and its run directory.

A :class:`Result` holds, for every level and region, the grid, the goal, and per run of the batch
the action values, the visits, the Monte-Carlo history and how learning stopped. Regions are the
same for every run of a batch: pseudo-goals are the vertices whose metric satisfies the level's
goal (SPEC 3), which the problem, not the learning, decides.

A run directory holds ``config.toml`` (the resolved configuration), ``summary.json`` (the
machine-readable summary, see :func:`summary`), ``arrays.npz`` (tables and histories),
``report.md`` and the figures. It is written into a temporary directory beside the target and
renamed into place at the end, so an interrupted run leaves no half-written directory.

Staging names carry their owner: ``.NAME.HOST-PID.XXXXXXXX`` (a directory, or a file ending in
``.tmp``), so that a later write of the same target removes what a killed writer left
(:func:`remove_stale`) without touching a live one. What is written follows the umask, as any
other tool's output does (``0o777 & ~umask`` for directories, ``0o666 & ~umask`` for files).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mgap_jax.core import basis
from mgap_jax.reproduction import reference
from mgap_jax import config as config_module
from mgap_jax.core.grids import Grid, single_resolution_vertex_count, vertex_count


@dataclass
class RegionRecord:
    """One region of one level, with per-run arrays (leading axis: runs).

    Attributes:
      level: the level, from 1 (coarsest).
      index: the region's number within its level.
      parent: the index of the parent region in the previous level (``None`` on level 1).
      grid: the region's grid.
      goal: ``(V,)`` bool, the level's pseudo-goals in this region.
      q: ``(B, V, 2N)`` action values at the end of the level.
      visits: ``(B, V)`` visits per vertex.
      episodes: ``(B,)`` episodes learned.
      success: ``(B,)`` last Monte-Carlo success.
      policy_change: ``(B,)`` last policy change.
      stopped_by: one ``"criteria"`` or ``"budget"`` per run.
      history_episodes: ``(P, B)`` episodes at each pause (``-1`` after the run stopped).
      history_success, history_policy_change: ``(P, B)`` at each pause (NaN after stopping).
      max_steps: the step limit of an episode and a rollout here.
      q_approx: ``(B, V, 2N)`` the action values the final controller uses with the GA on:
        the fits', with the table's greedy action kept where theirs differs (corrections) or
        the table where the region kept it.
      q_fits: ``(B, V, 2N)`` the GA's fits alone at the vertices.
    """

    level: int
    index: int
    parent: int | None
    grid: Grid
    goal: np.ndarray
    q: np.ndarray
    visits: np.ndarray
    episodes: np.ndarray
    success: np.ndarray
    policy_change: np.ndarray
    stopped_by: list[str]
    history_episodes: np.ndarray
    history_success: np.ndarray
    history_policy_change: np.ndarray
    max_steps: int
    q_approx: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    q_fits: np.ndarray | None = None  # (B, V, 2N) the GA's fits alone (no kept tables)
    q_snapshots: np.ndarray | None = None  # (S, B, V, 2N) at ``snapshot_episodes``
    snapshot_episodes: tuple[int, ...] = ()


@dataclass
class LevelRecord:
    """One level: its regions and, with the GA on, the approximations it ended with
    (:class:`mgap_jax.core.ga_policy.LevelFit`)."""

    level: int
    spacing: tuple[float, ...]
    goal_range: float
    regions: list[RegionRecord]
    approximation: Any = None


@dataclass
class Result:
    """A finished run (a batch of seeds)."""

    config: config_module.Config
    problem: dict[str, Any]
    seeds: list[int]
    levels: list[LevelRecord]
    final_success: np.ndarray
    wall_seconds: float
    components: list[str]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def regions(self) -> list[RegionRecord]:
        return [region for level in self.levels for region in level.regions]

    @property
    def n_runs(self) -> int:
        return len(self.seeds)


def counts(result: Result) -> dict[str, int]:
    """States and pairs: multi-resolution (Eq. 3.9-3.10 over the region tree), single (3.11-3.12).

    The multi-resolution count adds the vertices of every region and subtracts, for every region
    below level 1, the vertices it shares with its parent (``prod(L^{j+1} / h^j + 1)``).
    """
    ndim = len(result.problem["lower"])
    multi = 0
    for level in result.levels:
        for region in level.regions:
            multi += region.grid.size
            if region.parent is not None:
                parent = result.levels[level.level - 2].regions[region.parent]
                lengths = np.subtract(region.grid.upper, region.grid.lower)
                multi -= vertex_count(lengths, parent.grid.spacing)
    lengths = np.subtract(result.problem["upper"], result.problem["lower"])
    finest = result.extra.get("finest_spacing", result.problem["spacing"])
    single = single_resolution_vertex_count(lengths, finest)
    return {
        "states_multi": int(multi),
        "states_single": int(single),
        "pairs_multi": int(2 * ndim * multi),
        "pairs_single": int(2 * ndim * single),
    }


def _run_summary(result: Result, b: int, shared: dict[str, Any]) -> dict[str, Any]:
    levels = []
    used = 0
    allowed = 0
    stored = 0
    agreeing, judged, corrections = 0.0, 0, 0
    budget = result.config.budget.episodes
    for level in result.levels:
        rois = []
        for region in level.regions:
            used += int(region.episodes[b])
            allowed += budget
            rois.append(
                {
                    "lower": list(region.grid.lower),
                    "upper": list(region.grid.upper),
                    "vertices": region.grid.size,
                    "pseudo_goals": int(region.goal.sum()),
                    "parent": region.parent,
                    "episodes": int(region.episodes[b]),
                    "success": float(region.success[b]),
                    "policy_change": float(region.policy_change[b]),
                    "stopped_by": region.stopped_by[b],
                    "max_steps": region.max_steps,
                    **{k: v[b] if isinstance(v, list) else v for k, v in region.extra.items()},
                }
            )
        entry = {
            "level": level.level,
            "spacing": list(level.spacing),
            "goal_range": level.goal_range,
            "episodes": sum(r["episodes"] for r in rois),
            "rois": rois,
        }
        fit = level.approximation
        if fit is not None:
            ndim = len(level.spacing)
            entry["genomes"] = fit.bit_strings(b)
            entry["genome_descriptions"] = [
                basis.describe(int(g), ndim) for g in fit.genomes[b].reshape(-1)
            ]
            entry["approximation_fitness"] = [float(v) for v in fit.fitness[b].reshape(-1)]
            entry["approximation_fitness_kind"] = result.config.ga.fitness
            if fit.training_mse is not None:
                entry["training_mse"] = [float(v) for v in fit.training_mse[b].reshape(-1)]
            if len(fit.groups) > 1 or len(rois) == 1:  # each region has fits of its own
                for g, served in enumerate(fit.groups):
                    for r in served:
                        rois[r]["genomes"] = [basis.genome_bits(int(i))
                                              for i in fit.genomes[b, g]]
                        rois[r]["kept_table"] = bool(fit.kept_tables is not None
                                                     and fit.kept_tables[b, r])
            entry["stored_numbers"] = int(fit.stored_numbers[b])
            entry["pairs"] = int(2 * ndim * sum(r["vertices"] for r in rois))
            entry["storage_reduction_percent"] = 100.0 * (1.0 - entry["stored_numbers"]
                                                          / entry["pairs"])
            entry["approximation_points"] = int(fit.data_points)
            if fit.kept_tables is not None:
                entry["kept_tables"] = [int(r) for r in np.flatnonzero(fit.kept_tables[b])]
            if fit.corrections is not None:
                entry["corrections"] = int(fit.corrections[b])
                corrections += entry["corrections"]
            learnable = sum(r["vertices"] - r["pseudo_goals"] for r in rois)
            if fit.greedy_agreement is not None:
                entry["greedy_agreement"] = float(fit.greedy_agreement[b])
                agreeing += entry["greedy_agreement"] * learnable
                judged += learnable
            stored += int(fit.stored_numbers[b])
        levels.append(entry)
    return {
        "problem": result.problem["name"],
        "components": list(result.components),
        "seed": result.seeds[b],
        "episodes_used": used,
        "episodes_allowed": allowed,
        "episode_reduction": 1.0 - used / allowed if allowed else 0.0,
        "final_success": float(result.final_success[b]),
        **shared,
        **(_storage(stored, shared["pairs_multi"], agreeing, judged, corrections)
           if any(lv.approximation is not None for lv in result.levels) else {}),
        **{k: float(v[b]) for k, v in result.extra.get("per_run", {}).items()},
        "wall_seconds": result.wall_seconds,
        "levels": levels,
    }


def _storage(stored: int, pairs: int, agreeing: float, judged: int,
             corrections: int) -> dict[str, Any]:
    """The GA's storage against the tables' (Tables XXXI, XLIII), the corrections it holds and
    the fits' greedy agreement over every level's learnable vertices."""
    out = {"stored_numbers": stored, "pairs": pairs,
           "storage_reduction_percent": 100.0 * (1.0 - stored / pairs) if pairs else 0.0,
           "corrections": corrections}
    if judged:
        out["greedy_agreement"] = agreeing / judged
    return out


def summary(result: Result) -> dict[str, Any]:
    """The machine-readable summary (the ``summary.json`` contract).

    One run: ``problem``, ``components``, ``seed``, ``episodes_used``, ``episodes_allowed``,
    ``final_success``, ``states_multi``, ``states_single``, ``pairs_multi``, ``pairs_single``,
    ``wall_seconds`` and ``levels`` (``spacing``, ``goal_range``, ``rois`` with ``lower``,
    ``upper``, ``episodes``, ``success``, ``policy_change``, ``stopped_by``). A batch of seeds adds
    ``runs`` (one such object per seed) and ``median`` of the numeric figures; its top level
    repeats the first run's fields so that a reader of single runs reads batches too.
    """
    shared = counts(result)
    runs = [_run_summary(result, b, shared) for b in range(result.n_runs)]
    out = dict(runs[0])
    out["problem_details"] = result.problem
    out["name"] = result.config.name
    out["n_levels_configured"] = result.config.aag.levels if result.config.aag.enabled else 1
    out.update(result.extra.get("summary", {}))
    if result.n_runs > 1:
        out["seeds"] = list(result.seeds)
        out["runs"] = runs
        keys = ("episodes_used", "episodes_allowed", "episode_reduction", "final_success")
        keys += tuple(k for k in ("stored_numbers", "storage_reduction_percent",
                                  "greedy_agreement", "corrections",
                                  *result.extra.get("per_run", {}))
                      if k in runs[0])
        out["median"] = {k: float(np.median([r[k] for r in runs])) for k in keys}
        out["range"] = {k: [float(min(r[k] for r in runs)), float(max(r[k] for r in runs))]
                        for k in keys}
    comparison = reference.compare(out)
    if comparison is not None:
        if "regions" in comparison:  # where the regions came from: the pseudo-goals
            comparison["pseudo_goals"] = _pseudo_goal_spans(result)
        out["dissertation"] = comparison
    return out


def _pseudo_goal_spans(result: Result) -> dict[str, dict[str, list[list[float]]]]:
    """Per level that was refined, the intervals of each state where its pseudo-goals lie."""
    names = result.problem.get("state_names") or [f"x{i}" for i in range(len(
        result.levels[0].spacing))]
    out = {}
    for level in result.levels[:-1]:
        per_axis: dict[str, list[list[float]]] = {}
        for axis, name in enumerate(names):
            values, mask = [], []
            for region in level.regions:
                points = region.grid.vertices()[:, axis]
                values.extend(points.tolist())
                mask.extend(np.asarray(region.goal).tolist())
            per_axis[name] = reference.spans(values, mask, level.spacing[axis])
        out[str(level.level)] = per_axis
    return out


def _arrays(result: Result) -> dict[str, np.ndarray]:
    out = {"final_success": result.final_success, "seeds": np.asarray(result.seeds)}
    for region in result.regions:
        tag = f"level{region.level}_roi{region.index}"
        out[f"{tag}_q"] = region.q
        out[f"{tag}_visits"] = region.visits
        out[f"{tag}_goal"] = region.goal
        out[f"{tag}_episodes"] = region.episodes
        out[f"{tag}_success"] = region.success
        out[f"{tag}_policy_change"] = region.policy_change
        out[f"{tag}_history_episodes"] = region.history_episodes
        out[f"{tag}_history_success"] = region.history_success
        out[f"{tag}_history_policy_change"] = region.history_policy_change
        if region.q_approx is not None:
            out[f"{tag}_q_approx"] = region.q_approx
        if region.q_fits is not None:
            out[f"{tag}_q_fits"] = region.q_fits
        if region.q_snapshots is not None:
            out[f"{tag}_q_snapshots"] = region.q_snapshots
            out[f"{tag}_snapshot_episodes"] = np.asarray(region.snapshot_episodes)
    for level in result.levels:
        fit = level.approximation
        if fit is None:
            continue
        tag = f"level{level.level}"
        out[f"{tag}_genomes"] = fit.genomes
        out[f"{tag}_approximation_fitness"] = fit.fitness
        out[f"{tag}_stored_numbers"] = fit.stored_numbers
        out[f"{tag}_groups"] = _group_matrix(fit.groups, len(level.regions))
        for name in ("kept_tables", "greedy_agreement", "training_mse", "fit_numbers",
                     "corrections"):
            if getattr(fit, name) is not None:
                out[f"{tag}_{name}"] = getattr(fit, name)
        for b, run_fits in enumerate(fit.fits):
            for g, group_fits in enumerate(run_fits):
                for a, one in enumerate(group_fits):
                    name = f"{tag}_run{b}_group{g}_action{a}"
                    out[f"{name}_lo"] = np.asarray(one.lo)
                    out[f"{name}_hi"] = np.asarray(one.hi)
                    out[f"{name}_coef"] = np.asarray(one.coef)
    return out


def _json_default(value):
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def dumps_json(data: Any) -> str:
    return json.dumps(data, indent=2, default=_json_default, allow_nan=True) + "\n"


def check_target(directory: Path, force: bool) -> None:
    """Refuse an output directory that exists and is not empty, unless ``force``."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise FileExistsError(f"--out: {directory} exists and is not a directory")
    if directory.is_dir() and any(directory.iterdir()) and not force:
        raise FileExistsError(
            f"--out: {directory} exists and is not empty (use --force to replace it)"
        )


def check_writable(path: str | Path, flag: str = "--out") -> None:
    """Refuse, before any work, an output ``path`` that cannot be written: create and remove a
    probe directory in its nearest existing parent (where the staging directory will go).

    Raises:
      FileExistsError: one line naming ``flag``: a parent is a file, or the parent cannot be
        written (a read-only file system, ``/proc``, no permission).
    """
    path = Path(path)
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise FileExistsError(f"{flag}: cannot write {path}: {parent} is not a directory")
    try:
        probe = tempfile.mkdtemp(prefix=".mgap-probe.", dir=parent)
        os.rmdir(probe)
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise FileExistsError(f"{flag}: cannot write {path} ({parent}: {reason})") from None


# --------------------------------------------------------------------------- staging, modes

#: Staging entries of another host's processes are taken as abandoned only when untouched for
#: this long (their owner cannot be asked).
STALE_SECONDS = 24 * 3600
_HOST = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:32] or "host"


def staging_prefix(name: str) -> str:
    """The prefix of this process's staging entries for the target ``name``:
    ``.NAME.HOST-PID.`` (``tempfile.mkdtemp``/``mkstemp`` add 8 random characters)."""
    return f".{name}.{_HOST}-{os.getpid()}."


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _stale(entry: Path, owner: str) -> bool:
    """Whether a staging entry was abandoned: written by a process of this host that has
    ended, or (another host's) untouched for :data:`STALE_SECONDS`."""
    host, _, pid = owner.rpartition("-")
    if host == _HOST:
        return int(pid) != os.getpid() and not _alive(int(pid))
    try:
        age = time.time() - entry.lstat().st_mtime
    except OSError:
        return False
    return age > STALE_SECONDS


def remove_stale(parent: str | Path, name: str) -> list[Path]:
    """Remove the staging entries that killed writers of the target ``parent / name`` left:
    ``.NAME.HOST-PID.XXXXXXXX`` (a staging directory), ``.NAME.old.HOST-PID.XXXXXXXX`` (the
    previous directory being replaced) and ``.NAME.HOST-PID.XXXXXXXX.tmp`` (a file). An entry
    is removed when its owner is a process of this host that has ended (a live process, or a
    new one under the same pid, keeps it), or, another host's, when it was untouched for
    :data:`STALE_SECONDS`. Names without ``HOST-PID`` (written before owners were recorded, or
    the user's own) are never touched. A previous directory whose replacement never arrived
    (the kill fell between the two renames) is put back at the target. Returns what was
    removed or restored."""
    parent = Path(parent)
    owner = r"(?P<owner>[A-Za-z0-9_]+-[0-9]+)\."
    pattern = re.compile(rf"\.{re.escape(name)}\.(?P<old>old\.)?{owner}[A-Za-z0-9_]{{8}}"
                         r"(?P<tmp>\.tmp)?")
    done = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return done
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None or not _stale(entry, match.group("owner")):
            continue
        target = parent / name
        try:
            if match.group("tmp"):
                if entry.is_file() and not entry.is_symlink():
                    entry.unlink()
                    done.append(entry)
                continue
            if not entry.is_dir() or entry.is_symlink():
                continue
            previous = entry / "previous"
            if (match.group("old") and [p.name for p in entry.iterdir()] == ["previous"]
                    and not target.exists() and not target.is_symlink()):
                os.replace(previous, target)  # the only copy of the previous run
            shutil.rmtree(entry)
            done.append(entry)
        except OSError:
            continue  # another process's, or not ours to remove: leave it
    return done


def umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def apply_umask(path: str | Path) -> None:
    """Give ``path`` and, for a directory, everything under it the modes a plain ``mkdir`` and
    ``open`` would have: ``0o777 & ~umask`` and ``0o666 & ~umask`` (the temporary directory's
    0o700 and a temporary file's 0o600 would otherwise survive the rename)."""
    mask = umask()
    path = Path(path)
    if not path.is_dir():
        os.chmod(path, 0o666 & ~mask)
        return
    for root, _dirs, files in os.walk(path):
        os.chmod(root, 0o777 & ~mask)
        for name in files:
            file = Path(root) / name
            if not file.is_symlink():
                os.chmod(file, 0o666 & ~mask)


def write_file_atomically(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file renamed into place, with the
    umask's mode; stale temporary files of ``path`` (killed writers') are removed first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path.parent, path.name)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=staging_prefix(path.name),
                                     suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~umask())
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w") as stream:
            stream.write(data)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def write_atomically(directory: Path, fill, force: bool = False) -> Path:
    """Create ``directory`` by ``fill(temporary_directory)``, then rename it into place.

    Nothing appears at ``directory`` unless ``fill`` returns; an existing directory is replaced
    only with ``force`` and only after the new one is complete. Staging directories that killed
    writers of the same target left are removed first (:func:`remove_stale`), and the directory
    and its files get the umask's modes (:func:`apply_umask`) before the rename.
    """
    directory = Path(directory).resolve()
    remove_stale(directory.parent, directory.name)
    check_target(directory, force)
    directory.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=staging_prefix(directory.name), dir=directory.parent))
    try:
        fill(staging)
        apply_umask(staging)
        if directory.exists():
            old = Path(tempfile.mkdtemp(prefix=staging_prefix(f"{directory.name}.old"),
                                        dir=directory.parent))
            os.replace(directory, old / "previous")
            os.replace(staging, directory)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, directory)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return directory


def save(result: Result, directory: str | Path, *, force: bool = False, figures: bool = True,
         quiet: bool = True) -> Path:
    """Write a run directory for ``result`` atomically; returns its path."""

    def fill(staging: Path) -> None:
        (staging / "config.toml").write_text(config_module.dumps(result.config))
        (staging / "summary.json").write_text(dumps_json(summary(result)))
        np.savez_compressed(staging / "arrays.npz", **_arrays(result))
        names = []
        if figures:
            from mgap_jax.report import plots

            names = plots.draw_all(result, staging)
        from mgap_jax.report import markdown as report

        (staging / "report.md").write_text(report.markdown(result, names))

    return write_atomically(Path(directory), fill, force=force)


def _group_matrix(groups: list[list[int]], n_regions: int) -> np.ndarray:
    """(G, R) bool: which regions each fit group serves."""
    out = np.zeros((len(groups), n_regions), bool)
    for g, regions in enumerate(groups):
        out[g, regions] = True
    return out


def _load_fits(arrays, level_data: dict, regions: list[RegionRecord]):
    tag = f"level{level_data['level']}"
    if f"{tag}_genomes" not in arrays:
        return None
    from mgap_jax.core.ga_policy import LevelFit

    genomes = arrays[f"{tag}_genomes"]
    fitness = arrays[f"{tag}_approximation_fitness"]
    if genomes.ndim == 2:  # written before fits had groups: one group, the whole level
        genomes, fitness = genomes[:, None], fitness[:, None]

        def name(b, g, a):
            return f"{tag}_run{b}_action{a}"
    else:
        def name(b, g, a):
            return f"{tag}_run{b}_group{g}_action{a}"
    fits = [
        [
            [
                basis.Fit(
                    lo=arrays[f"{name(b, g, a)}_lo"],
                    hi=arrays[f"{name(b, g, a)}_hi"],
                    coef=arrays[f"{name(b, g, a)}_coef"],
                    mse=fitness[b, g, a],
                    index=int(genomes[b, g, a]),
                )
                for a in range(genomes.shape[2])
            ]
            for g in range(genomes.shape[1])
        ]
        for b in range(genomes.shape[0])
    ]
    groups = arrays.get(f"{tag}_groups")
    groups = ([list(range(len(regions)))] if groups is None
              else [[int(r) for r in np.flatnonzero(row)] for row in groups])
    return LevelFit(
        genomes=genomes,
        fitness=fitness,
        stored_numbers=arrays[f"{tag}_stored_numbers"],
        data_points=int(level_data.get("approximation_points", 0)),
        q_regions=[r.q_approx for r in regions],
        fits=fits,
        groups=groups,
        q_fits=[r.q_fits for r in regions] if all(r.q_fits is not None for r in regions)
        else None,
        **{name: arrays[f"{tag}_{name}"]
           for name in ("kept_tables", "greedy_agreement", "training_mse", "fit_numbers",
                     "corrections")
           if f"{tag}_{name}" in arrays},
    )


def load(directory: str | Path) -> Result:
    """Read a run directory back into a :class:`Result` (for plotting without rerunning)."""
    directory = Path(directory)
    if not (directory / "summary.json").is_file():
        raise FileNotFoundError(f"run directory: {directory} has no summary.json")
    cfg = config_module.load(directory / "config.toml")
    data = json.loads((directory / "summary.json").read_text())
    arrays = np.load(directory / "arrays.npz")
    runs = data.get("runs", [data])
    levels = []
    for level_data in data["levels"]:
        regions = []
        for index, roi in enumerate(level_data["rois"]):
            tag = f"level{level_data['level']}_roi{index}"
            grid = Grid.make(roi["lower"], roi["upper"], level_data["spacing"])
            regions.append(
                RegionRecord(
                    level=level_data["level"],
                    index=index,
                    parent=roi.get("parent"),
                    grid=grid,
                    goal=arrays[f"{tag}_goal"],
                    q=arrays[f"{tag}_q"],
                    visits=arrays[f"{tag}_visits"],
                    episodes=arrays[f"{tag}_episodes"],
                    success=arrays[f"{tag}_success"],
                    policy_change=arrays[f"{tag}_policy_change"],
                    stopped_by=[
                        r["levels"][level_data["level"] - 1]["rois"][index]["stopped_by"]
                        for r in runs
                    ],
                    history_episodes=arrays[f"{tag}_history_episodes"],
                    history_success=arrays[f"{tag}_history_success"],
                    history_policy_change=arrays[f"{tag}_history_policy_change"],
                    max_steps=int(roi.get("max_steps", 0)),
                    q_approx=arrays[f"{tag}_q_approx"] if f"{tag}_q_approx" in arrays else None,
                    q_fits=arrays[f"{tag}_q_fits"] if f"{tag}_q_fits" in arrays else None,
                    q_snapshots=arrays.get(f"{tag}_q_snapshots"),
                    snapshot_episodes=tuple(int(c) for c in arrays.get(
                        f"{tag}_snapshot_episodes", ())),
                )
            )
        levels.append(
            LevelRecord(
                level=level_data["level"],
                spacing=tuple(level_data["spacing"]),
                goal_range=level_data["goal_range"],
                regions=regions,
                approximation=_load_fits(arrays, level_data, regions),
            )
        )
    problem = data["problem_details"]
    return Result(
        config=cfg,
        problem=problem,
        seeds=[int(s) for s in arrays["seeds"]],
        levels=levels,
        final_success=arrays["final_success"],
        wall_seconds=float(data["wall_seconds"]),
        components=list(data["components"]),
        extra={
            "finest_spacing": data.get("finest_spacing", problem["spacing"]),
            "per_run": {
                k: np.asarray([r[k] for r in runs], np.float64)
                for k in ("final_success_approximation", "final_success_tables",
                          "final_success_fits")
                if k in runs[0]
            },
        },
    )
