"""Memory ceilings: refuse, before allocating, what would not fit in the machine's memory.

Every command that can be asked for more memory than the machine has (``mgap run``, ``sweep``,
``fit``, ``airfoil``, ``wing``) estimates the largest arrays it will hold before it allocates
them, and refuses with one line naming the key and the estimate when the estimate exceeds the
ceiling: the environment variable ``MGAP_MEMORY_LIMIT`` (bytes, or with a unit: ``512M``,
``2G``, ``1.5GiB``) when it is set, else the memory available now (``MemAvailable`` of
``/proc/meminfo``; the physical memory where that is not readable).

:func:`check_run` estimates a run's first level from its configuration alone (the grid from the
spacing and bounds, read by :func:`mgap_jax.runs.driver.problem_box`, the runs, the rollouts, the
GA's design matrices) before the problem is built; :func:`estimate_fit` the GA's largest
design matrix of ``mgap fit``. The pseudo-goals'
clustering needs no such bound: past a quarter of the ceiling it runs without the quadratic
distance matrix (:func:`mgap_jax.core.regions.single_linkage`).
"""

from __future__ import annotations

import os
import re

from mgap_jax.core import basis

ENV = "MGAP_MEMORY_LIMIT"
_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


class MemoryLimitError(ValueError):
    """An estimate over the ceiling; its message is one line naming the key."""


class LevelMemoryWarning(UserWarning):
    """A later level would not fit under the ceiling: the run keeps the levels it learned."""


def parse_size(text: str) -> int:
    """``"512M"``, ``"2G"``, ``"1.5GiB"``, ``"1000000"`` -> bytes.

    Raises:
      ValueError: not a size (naming the environment variable).
    """
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", str(text))
    if not match:
        raise ValueError(f"{ENV}: expected a size in bytes (e.g. 2G, 512M), got {text!r}")
    return int(float(match.group(1)) * _UNITS[match.group(2).lower()])


def available_bytes() -> int:
    """The memory available now (``MemAvailable``), or the physical memory."""
    try:
        with open("/proc/meminfo") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def ceiling() -> int:
    """The ceiling in bytes: ``MGAP_MEMORY_LIMIT`` when set, else :func:`available_bytes`."""
    text = os.environ.get(ENV)
    return parse_size(text) if text else available_bytes()


def human(nbytes: float) -> str:
    """``3.1 TB``-style text for a byte count."""
    value = float(nbytes)
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(value) < 1000 or unit == "PB":
            return f"{value:.3g} {unit}" if unit != "B" else f"{value:.0f} B"
        value /= 1000
    return f"{value:.3g} PB"


def check(estimate: float, key: str, what: str) -> None:
    """Refuse ``estimate`` bytes for ``what`` (set by ``key``) when it exceeds :func:`ceiling`.

    Raises:
      MemoryLimitError: one line, ``"{key}: {what} needs about {estimate}, more than the {limit}
        available (MGAP_MEMORY_LIMIT ...)"``.
    """
    limit = ceiling()
    if estimate > limit:
        source = f"{ENV}={os.environ[ENV]}" if os.environ.get(ENV) else "available now"
        raise MemoryLimitError(f"{key}: {what} needs about {human(estimate)}, more than the "
                               f"{human(limit)} {source}")


# ------------------------------------------------------------------------------ estimates

#: Integers that enter the compiled learner as 32-bit (budgets, steps, counts, seeds' count).
INT32_MAX = 2**31 - 1
#: Seeds are 32-bit keys (``jax.random.key`` of a uint32).
SEED_MAX = 2**32 - 1

# Bytes per vertex and action of one run on one level (measured on the thermal problem: about
# 22 at float32): the float64 initial values, the learner's state and its next state, and the
# host's copy of the tables at the end; plus 16 per vertex and run for the visits, the goal
# distances and two policies.
_HOST_Q_BYTES = 8
_DEVICE_COPIES = 3
_PER_VERTEX_RUN = 16
# Bytes per vertex shared by the runs: coordinates (meshgrid, stack), the physics, the region
# tables (measured about 270 for a 2-D thermal).
_PER_VERTEX = 128
_PER_VERTEX_AXIS = 64
_PER_ROLLOUT = 64
# ``mgap fit`` / the GA: the largest design matrix is held about this many times at once
# (measured 16 for 200 points in 4-D: 2.2 GB over a 134 MB design).
_DESIGN_COPIES = 16


def _axis_counts(lower, upper, spacing) -> list[float]:
    counts = []
    for lo, hi, h in zip(lower, upper, spacing, strict=True):
        try:
            ratio = (float(hi) - float(lo)) / float(h)
        except (ZeroDivisionError, OverflowError):
            ratio = float("inf")
        counts.append(float(round(ratio)) + 1.0 if ratio < float("inf") else float("inf"))
    return counts


def _bucket(n: float) -> float:
    """The driver's padded vertex count: the next power of two, at least 64."""
    if not n < 2.0**1000:
        return float("inf")
    return float(max(64, 1 << (max(int(n), 1) - 1).bit_length()))


def estimate_run(config, *, runs: int | None = None, box=None) -> dict | None:
    """The largest arrays of a run of ``config`` on its first level, before anything is built.

    Level 1 is known from the configuration alone: ``V = prod(L_i / h_i + 1)`` vertices (padded
    to ``Vb``, the next power of two), ``A = 2N`` actions, ``B`` runs (``runs``, else
    ``run.seeds``; a study's learning variants times its seeds) and ``R`` regions (a study's
    problem variants, else 1). Per run: ``R Vb (A (8 + 3 d) + 16)`` bytes of tables (``d``
    the float size), ``R chunk 8`` of step random numbers, ``64 R`` per pause rollout and per
    final rollout, and ``S R Vb A 4`` for ``S`` snapshots; shared: ``R V (128 + 64 N)`` for the
    coordinates, the physics and the region tables. With the GA, the largest design matrix
    (:func:`estimate_fit` on the ``V`` vertices). Later levels' regions come from the
    pseudo-goals, which the physics decides, and are not known before.

    ``box``: ``(lower, upper, spacing)`` of the level-1 grid, from the built problem or read
    from the configuration (:func:`mgap_jax.runs.driver.problem_box`); ``None`` (a problem whose box
    cannot be read before it is built) gives ``None``.
    """
    if box is None:
        return None
    lower, upper, spacing = box
    shape = _axis_counts(lower, upper, spacing)
    ndim = len(shape)
    vertices = 1.0
    for n in shape:
        vertices *= n
    study = config.study
    seeds = config.run.seeds
    if runs is None:
        runs = seeds * (len(study.learning) if study.enabled and study.learning else 1)
    regions = len(study.problem) if study.enabled and study.problem else 1
    size = 8 if config.run.dtype == "float64" else 4
    padded = _bucket(vertices)
    actions = 2 * ndim
    snapshots = len(set(config.run.q_snapshots))
    per_run = {
        "problem.spacing": regions * padded * (actions * (_HOST_Q_BYTES + _DEVICE_COPIES * size)
                                               + _PER_VERTEX_RUN),
        "learning.chunk": regions * config.learning.chunk * 8.0,
        "pc.rollouts": regions * config.pc.rollouts * float(_PER_ROLLOUT),
        "run.final_rollouts": config.run.final_rollouts * float(_PER_ROLLOUT),
        "run.q_snapshots": snapshots * regions * padded * actions * 4.0,
    }
    out = {
        "shape": shape, "vertices": vertices, "actions": actions, "runs": int(runs),
        "regions": regions, "per_run": per_run,
        "shared": regions * vertices * (_PER_VERTEX + _PER_VERTEX_AXIS * ndim),
        "ga": None,
    }
    if config.ga.enabled:
        max_basis = config.ga.max_basis or None
        out["ga"] = estimate_fit(vertices, ndim, max_gene=config.ga.max_gene,
                                 max_basis=max_basis)
    return out


def _count(value: float) -> str:
    return f"{value:,.0f}" if value < 1e15 else f"{value:.3g}"


def check_run(config, *, runs: int | None = None, box=None, seeds_key: str = "run.seeds"
              ) -> dict | None:
    """Refuse, before anything is built, a run of ``config`` whose first level's arrays
    (:func:`estimate_run`) exceed :func:`ceiling`, naming the key that drives it: the spacing
    (or ``learning.chunk``, ``pc.rollouts``, ...) when one run does not fit, ``seeds_key``
    when one run fits and ``B`` of them do not, ``ga.max_gene`` when the tables fit and the
    GA's design matrices do not. Returns the estimate (``None`` where there is none).

    Raises:
      MemoryLimitError: one line naming the key and the estimate.
    """
    estimate = estimate_run(config, runs=runs, box=box)
    if estimate is None:
        return None
    limit = ceiling()
    per_run = estimate["per_run"]
    one = estimate["shared"] + sum(per_run.values())
    total = estimate["shared"] + estimate["runs"] * sum(per_run.values())
    grid = (f"{_count(estimate['vertices'])} vertices "
            f"({' x '.join(_count(n) for n in estimate['shape'])}) x {estimate['actions']} "
            "actions")
    if one > limit:
        parts = dict(per_run)
        parts["problem.spacing"] += estimate["shared"]
        key = max(parts, key=parts.get)
        what = {
            "problem.spacing": f"the level-1 grid of {grid}",
            "learning.chunk": f"the random numbers of chunks of {config.learning.chunk} steps",
            "pc.rollouts": f"{config.pc.rollouts} rollouts per region at every pause",
            "run.final_rollouts": f"{config.run.final_rollouts} final rollouts",
            "run.q_snapshots": f"{len(set(config.run.q_snapshots))} snapshots of the tables "
                               f"({grid})",
        }[key]
        check(one, key, f"{what} (one run)")
    check(total, seeds_key, f"{estimate['runs']:,} runs of the level-1 grid of {grid}")
    if estimate["ga"] is not None:
        ga_bytes, widest = estimate["ga"]
        check(total + ga_bytes, "ga.max_gene",
              f"the GA's design matrices ({_count(estimate['vertices'])} points x "
              f"{_count(widest)} basis functions) beside the tables")
    return estimate


def estimate_fit(n_points: float, ndim: int, *, max_gene: int = 15,
                 max_basis: int | None = None) -> tuple[float, float]:
    """``(bytes, widest)``: the GA's largest design matrix over the feasible genomes
    (:func:`mgap_jax.core.basis.feasible_mask`; ``widest`` the most basis functions), held about
    16 times at once in float64: ``16 * 8 * n * widest`` (a wide design's ``n x n`` factors
    are smaller than it)."""
    n = float(n_points)
    feasible = basis.feasible_mask(int(min(n, 2**62)), int(ndim), max_gene=int(max_gene),
                                   max_basis=max_basis)
    widest = max((float(basis.n_basis(g, int(ndim))) for g in range(len(feasible))
                  if feasible[g]), default=0.0)
    return _DESIGN_COPIES * 8.0 * n * widest, widest


def pdist_bytes(m: float) -> float:
    """The condensed distance matrix of ``m`` points: ``8 m (m - 1) / 2`` bytes."""
    return 4.0 * float(m) * (float(m) - 1.0)


def estimate_level(config, sizes, *, runs: int, ndim: int) -> float:
    """Bytes of a later level whose regions have ``sizes`` vertices, for ``runs`` runs: the
    regions share one padded vertex count (the next power of two of the largest), so each run
    holds ``R Vb (A (8 + 3 d) + 16)`` bytes of tables beside ``R (chunk 8 + 64 rollouts)`` of
    random numbers and rollouts; shared, ``(128 + 64 N)`` bytes per vertex; with the GA, the
    largest region's design matrices (:func:`estimate_fit`)."""
    sizes = [float(s) for s in sizes]
    if not sizes:
        return 0.0
    regions = len(sizes)
    padded = _bucket(max(sizes))
    actions = 2 * ndim
    size = 8 if config.run.dtype == "float64" else 4
    per_run = regions * (padded * (actions * (_HOST_Q_BYTES + _DEVICE_COPIES * size)
                                   + _PER_VERTEX_RUN)
                         + config.learning.chunk * 8.0 + config.pc.rollouts * _PER_ROLLOUT)
    total = runs * per_run + sum(sizes) * (_PER_VERTEX + _PER_VERTEX_AXIS * ndim)
    if config.ga.enabled:
        total += estimate_fit(max(sizes), ndim, max_gene=config.ga.max_gene,
                              max_basis=config.ga.max_basis or None)[0]
    return total


def level_fits(config, level: int, sizes, *, runs: int, ndim: int) -> str | None:
    """``None`` when level ``level``'s regions (``sizes`` vertices each) fit under
    :func:`ceiling`, else one line saying why the run stops before it (the levels learned so
    far are kept: a later level's regions come from the pseudo-goals and cannot be estimated
    before the run)."""
    estimate = estimate_level(config, sizes, runs=runs, ndim=ndim)
    limit = ceiling()
    if estimate <= limit:
        return None
    source = f"{ENV}={os.environ[ENV]}" if os.environ.get(ENV) else "available now"
    return (f"aag.levels: level {level}'s {len(sizes)} regions ({_count(sum(sizes))} vertices) "
            f"need about {human(estimate)}, more than the {human(limit)} {source}; the run "
            f"stops after level {level - 1} and keeps it")
