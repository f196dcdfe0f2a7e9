"""Reliability of the command (issue 19): bad or hostile input is refused in one line, with exit
status 2 and nothing written, before any work; writers clean up after killed writers and follow
the umask.

One test per class: seed keys of a sweep, integer overflow and non-finite numbers, paths, memory
before allocation, staging leftovers, permissions.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mgap_jax import atomic, cli
from mgap_jax.config import ConfigError
from mgap_jax.core import regions
from mgap_jax.runs import driver, results, sweep


def _refused(capsys, argv) -> str:
    """Run the command; it must exit 2 with one line ``mgap: error: ...``; returns the line."""
    try:
        code = cli.main(argv)
    except SystemExit as stop:  # argparse's own refusals
        code = stop.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(err) == 1 and err[0].startswith("mgap: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def _files(tmp_path: Path) -> list[str]:
    return sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))


def _no_work(monkeypatch):
    """Fail the test if a refused command got as far as building the problem or learning."""

    def work(*args, **kwargs):
        raise AssertionError("the command started work before refusing")

    monkeypatch.setattr(driver, "build_problem", work)
    monkeypatch.setattr(driver, "run", work)


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


# ------------------------------------------------------------------------- 1. sweep seed keys


@pytest.mark.parametrize("item", ["seed=0,7", "seeds=1,3", "run.seed=0,7", "run.seeds=1,3"])
def test_seed_keys_are_refused_as_grid_keys(tmp_path, capsys, monkeypatch, item):
    _no_work(monkeypatch)
    out = tmp_path / "d"
    message = _refused(capsys, ["sweep", "thermal-2d", "--grid", item, "--seeds", "1",
                                "--episodes", "400", "--out", str(out), "--quiet"])
    key = item.partition("=")[0]
    assert f"--grid {key}" in message and "--seeds" in message, message
    assert _files(tmp_path) == []
    full = key if key.startswith("run.") else f"run.{key}"
    from mgap_jax.runs import presets

    with pytest.raises(ConfigError, match="cannot be a grid key"):
        sweep.sweep(presets.resolve("thermal-2d"), {full: [0, 7]}, 1)


# --------------------------------------------------------------- 2. overflow and non-finite


@pytest.mark.parametrize(
    ("argv", "toml", "key"),
    [
        # a flag's refusal names the flag typed, then the key it sets
        (["run", "thermal-2d", "--seed", str(2**32)], None, "--seed (run.seed)"),
        (["run", "thermal-2d", "--seed", "-1"], None, "--seed (run.seed)"),
        (["run", "thermal-2d", "--seeds", "99999999999999999999"], None, "--seeds (run.seeds)"),
        (["run", "thermal-2d", "--episodes", str(2**31)], None, "--episodes (budget.episodes)"),
        (["sweep", "thermal-2d", "--grid", "alpha=0.1", "--episodes", str(2**31)], None,
         "--episodes (budget.episodes)"),
        (["run", "CONFIG"], "[learning]\nmax_steps = 2147483648\n", "learning.max_steps"),
        (["run", "CONFIG"], "[learning]\nchunk = 2147483648\n", "learning.chunk"),
        (["run", "CONFIG"], "[budget]\nepisodes = 2147483648\n", "budget.episodes"),
        (["run", "CONFIG"], "[pc]\nevery = 2147483648\n", "pc.every"),
        # a float32 run would hold these as inf (a reward of 1e300 ran and exited 0)
        (["run", "CONFIG"], "[learning]\ngoal_reward = 1e300\n", "learning.goal_reward"),
        (["run", "CONFIG"], "[learning]\nboundary_reward = -1e31\n", "learning.boundary_reward"),
        (["run", "CONFIG"], "[learning]\nalpha = 1e39\n", "learning.alpha"),
        (["run", "CONFIG"], "[run]\nseed = 4294967296\n", "run.seed"),
        (["run", "CONFIG"], "[run]\nseed = 4294967295\nseeds = 2\n", "run.seed"),
        (["run", "CONFIG"], "[run]\nq_snapshots = [4294967296]\n", "run.q_snapshots"),
        (["sweep", "thermal-2d", "--grid", "alpha=0.1", "--seeds", "99999999999999999999"],
         None, "--seeds"),
        (["sweep", "thermal-2d", "--grid", f"max_steps={2**31}"], None, "learning.max_steps"),
        (["fit", "DATA", "--seed", str(2**32)], None, "--seed"),
        (["fit", "DATA", "--size-penalty", "inf"], None, "--size-penalty"),
        (["simulate", "RUN", "--seconds", "inf"], None, "--seconds"),
        (["simulate", "RUN", "--seconds", "nan"], None, "--seconds"),
        (["simulate", "RUN", "--seconds", "-1"], None, "--seconds"),
    ],
)
def test_integer_overflow_and_non_finite_numbers_are_refused(tmp_path, capsys, monkeypatch,
                                                              argv, toml, key):
    _no_work(monkeypatch)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    config = inputs / "case.toml"
    config.write_text('[problem]\nname = "thermal"\n' + (toml or ""))
    data = inputs / "d.csv"
    data.write_text("0,0\n1,1\n2,4\n3,9\n")
    mapping = {"CONFIG": str(config), "DATA": str(data), "RUN": str(tmp_path / "run")}
    argv = [mapping.get(a, a) for a in argv]
    if argv[0] in ("run", "sweep"):
        argv += ["--out", str(tmp_path / "out"), "--quiet"]
    before = _files(tmp_path)
    message = _refused(capsys, argv)
    assert message.startswith(f"mgap: error: {key}: "), message
    assert _files(tmp_path) == before


# ------------------------------------------------------------------------------------ 3. paths


def test_paths_are_refused_before_any_work(tmp_path, capsys, monkeypatch):
    from mgap_jax.envs import panel2d, panel3d

    _no_work(monkeypatch)
    for module in (panel2d, panel3d):  # the panel methods are work too
        monkeypatch.setattr(module, "coefficients", lambda *a, **k: pytest.fail("computed"))
    inputs = tmp_path / "inputs"
    (inputs / "folder.toml").mkdir(parents=True)
    garbage = inputs / "garbage.toml"
    garbage.write_bytes(bytes(range(256)) * 4)
    existing = inputs / "existing.txt"
    existing.write_text("mine")
    data = inputs / "d.csv"
    data.write_text("0,0\n1,1\n2,4\n3,9\n")
    out = str(tmp_path / "out")
    cases = [
        (["run", str(inputs / "folder.toml"), "--out", out], "config:", "is a directory"),
        (["run", str(inputs), "--out", out], "config:", "is a directory"),
        (["run", str(garbage), "--out", out], "config:", str(garbage)),
        (["sweep", "thermal-2d", "--grid", "alpha=0.1", "--out", str(existing)], "--out:",
         "not a directory"),
        (["run", "thermal-2d", "--out", str(existing / "below")], "--out:", "not a directory"),
        (["fit", str(data), "--plot", "--plot-out", str(inputs)], "--plot-out:",
         "is a directory"),
        (["airfoil", "--plot", "--plot-out", str(inputs)], "--plot-out:", "is a directory"),
        (["wing", "--plot", "--plot-out", str(inputs)], "--plot-out:", "is a directory"),
    ]
    for system in ("/proc", "/sys"):  # file systems that take no new directory
        if _unwritable(system):
            cases.append((["run", "thermal-2d", "--out", f"{system}/mgap-x"], "--out:", system))
            cases.append((["sweep", "thermal-2d", "--grid", "alpha=0.1", "--out",
                           f"{system}/mgap-x"], "--out:", system))
    before = _files(tmp_path)
    for argv, flag, words in cases:
        message = _refused(capsys, [*argv, "--quiet"] if argv[0] in ("run", "sweep") else argv)
        assert message.startswith(f"mgap: error: {flag}") and words in message, (argv, message)
        assert _files(tmp_path) == before, argv
    assert existing.read_text() == "mine"


def _unwritable(directory: str) -> bool:
    import tempfile

    if not os.path.isdir(directory):
        return False
    try:
        os.rmdir(tempfile.mkdtemp(dir=directory))
    except OSError:
        return True
    return False


# ----------------------------------------------------------------- 4. memory before allocation


def test_memory_is_estimated_before_anything_is_allocated(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch)
    from mgap_jax.core import approximation

    monkeypatch.setattr(approximation, "fit", lambda *a, **k: pytest.fail("the fit started"))
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    fine = inputs / "fine.toml"
    fine.write_text('[problem]\nname = "thermal"\nspacing = [1e-4, 1e-4]\n')
    airfoil = inputs / "airfoil.toml"
    airfoil.write_text('[problem]\nname = "airfoil"\nspacing = [0.001, 0.001]\n')
    ga = inputs / "ga.toml"
    ga.write_text('[problem]\nname = "thermal"\nspacing = [10.0, 10.0]\n[ga]\nenabled = true\n')
    points = np.random.default_rng(0).uniform(size=(200, 6))
    five = inputs / "five.csv"
    np.savetxt(five, points, delimiter=",")
    out = str(tmp_path / "out")
    cases = [
        ("64M", ["run", str(fine), "--out", out, "--quiet"], "problem.spacing", "PB"),
        ("1G", ["run", str(airfoil), "--out", out, "--quiet"], "problem.spacing", "GB"),
        ("64M", ["run", "thermal-2d", "--seeds", "100000", "--out", out, "--quiet"],
         "run.seeds", "100,000 runs"),
        ("64M", ["sweep", "thermal-2d", "--grid", "alpha=0.1,0.2", "--seeds", "100000",
                 "--force", "--out", out, "--quiet"], "--seeds", "200,000 runs"),
        ("64M", ["sweep", "thermal-2d", "--grid", "problem.spacing=[1e-4,1e-4],[50.0,50.0]",
                 "--out", out, "--quiet"], "problem.spacing", "PB"),
        ("64M", ["run", str(ga), "--out", out, "--quiet"], "ga.max_gene", "basis functions"),
        ("8G", ["fit", str(five)], "--max-gene", "1,419,857 basis functions"),
    ]
    before = _files(tmp_path)
    for limit, argv, key, words in cases:
        monkeypatch.setenv("MGAP_MEMORY_LIMIT", limit)
        message = _refused(capsys, argv)
        assert message.startswith(f"mgap: error: {key}: ") and words in message, (argv, message)
        assert "needs about" in message and f"MGAP_MEMORY_LIMIT={limit}" in message
        assert _files(tmp_path) == before, argv


def test_clustering_needs_no_quadratic_memory(monkeypatch):
    """Past a quarter of the ceiling the pseudo-goals' single linkage is computed without the
    condensed distance matrix, and is the same linkage."""
    from scipy.cluster.hierarchy import linkage
    from scipy.spatial.distance import pdist

    rng = np.random.default_rng(3)
    sets = [rng.integers(0, 5, size=(300, 2)).astype(float),  # duplicates and ties
            np.unique(rng.integers(0, 40, size=(5000, 3)), axis=0).astype(float),
            rng.normal(size=(400, 3))]
    expected = [linkage(pdist(x), method="single") for x in sets]
    monkeypatch.setenv("MGAP_MEMORY_LIMIT", "1M")
    monkeypatch.setattr(regions, "pdist", lambda *a, **k: pytest.fail("pdist was called"))
    for x, z in zip(sets, expected, strict=True):
        assert np.array_equal(regions.single_linkage(x), z)
    labels = regions.cluster_pseudo_goals(sets[1])
    assert labels.shape == (len(sets[1]),)


# ---------------------------------------------------------------------- 5. staging leftovers


@pytest.mark.slow  # about 11 s on 2 cores
def test_a_later_level_over_the_ceiling_stops_the_run_and_keeps_what_was_learned(monkeypatch):
    """Level 2's regions come from the pseudo-goals, so they are estimated when they are known:
    a level that would not fit ends the run after the previous one, with one warning and the
    reason in the summary, and the levels learned are those of the unbounded run (bitwise)."""
    from conftest import BowlProblem, bowl_config

    from mgap_jax.core import limits

    config = bowl_config(aag={"levels": 2, "gf": 0.25})
    problem = BowlProblem()
    full = driver.run(config, problem=problem)
    assert len(full.levels) == 2
    first = limits.estimate_run(config, box=(problem.lower, problem.upper, problem.spacing))
    first = first["shared"] + first["runs"] * sum(first["per_run"].values())
    second = limits.estimate_level(config, [r.grid.size for r in full.levels[1].regions],
                                   runs=config.run.seeds, ndim=2)
    assert first < second  # a ceiling between the two lets level 1 run and refuses level 2
    monkeypatch.setenv("MGAP_MEMORY_LIMIT", str(int((first + second) / 2)))
    with pytest.warns(limits.LevelMemoryWarning, match=r"^aag.levels: level 2's 1 regions"):
        cut = driver.run(config, problem=problem)
    assert len(cut.levels) == 1
    assert "stops after level 1" in results.summary(cut)["stopped_early"]
    kept, reference = cut.levels[0].regions[0], full.levels[0].regions[0]
    assert np.array_equal(kept.q, reference.q) and np.array_equal(kept.visits, reference.visits)


def test_a_rerun_removes_the_staging_that_killed_writers_left(tmp_path):
    host = atomic.staging_prefix("x")[3:].rsplit("-", 1)[0]  # .x.HOST-PID.
    dead = _dead_pid()
    alive = os.getppid()
    stale = [tmp_path / f".run.{host}-{dead}.abcdefgh",
             tmp_path / f".run.old.{host}-{dead}.abcdefg1"]
    for path in stale:
        (path / "previous" if "old" in path.name else path).mkdir(parents=True)
    (stale[0] / "summary.json").write_text("{}")
    kept = [tmp_path / f".run.{host}-{alive}.abcdefg2",  # a live writer's
            tmp_path / ".run.abcdefgh",  # no owner in the name: never touched
            tmp_path / f".run.otherhost-{dead}.abcdefg3",  # another host's, recent
            tmp_path / f".other.{host}-{dead}.abcdefg4"]  # another target's
    for path in kept:
        path.mkdir()
    target = tmp_path / "run"
    target.mkdir()
    (target / "old.txt").write_text("old")
    atomic.write_atomically(target, lambda s: (s / "new.txt").write_text("new"), force=True)
    assert [p.name for p in target.iterdir()] == ["new.txt"]
    assert not any(p.exists() for p in stale)
    assert all(p.is_dir() for p in kept)

    # a kill between the two renames of a replacement: the previous run is put back
    lost = tmp_path / "lost"
    old = tmp_path / f".lost.old.{host}-{dead}.abcdefg5"
    (old / "previous").mkdir(parents=True)
    (old / "previous" / "summary.json").write_text("previous run")
    with pytest.raises(FileExistsError, match="exists and is not empty"):
        atomic.write_atomically(lost, lambda s: None)
    assert (lost / "summary.json").read_text() == "previous run" and not old.exists()

    # a sweep's temporary files of its own files
    groups = tmp_path / "sweep" / "groups"
    groups.mkdir(parents=True)
    leftover = groups / f".0000.json.{host}-{dead}.abcdefgh.tmp"
    leftover.write_text("{")
    mine = groups / f".0000.json.{host}-{alive}.abcdefgh.tmp"
    mine.write_text("{")
    atomic.write_json_atomically(groups / "0000.json", {"rows": []})
    assert not leftover.exists() and mine.exists()


# ---------------------------------------------------------------------------- 6. permissions


@pytest.mark.parametrize("mask", [0o022, 0o027], ids=["umask-022", "umask-027"])
def test_written_files_follow_the_umask(tmp_path, mask):
    import tempfile

    previous = os.umask(mask)
    try:
        def fill(staging):
            (staging / "summary.json").write_text("{}")
            fd, name = tempfile.mkstemp(dir=staging)  # 0o600, as np.savez's temporaries
            os.close(fd)
            os.replace(name, staging / "arrays.npz")
            (staging / "figures").mkdir()

        target = atomic.write_atomically(tmp_path / "run", fill)
        atomic.write_atomically(target, fill, force=True)  # a replacement too
        atomic.write_json_atomically(tmp_path / "sweep" / "sweep.json", {"a": 1})
    finally:
        os.umask(previous)

    def mode(path):
        return stat.S_IMODE(path.stat().st_mode)

    assert mode(target) == 0o777 & ~mask
    assert mode(target / "figures") == 0o777 & ~mask
    assert mode(target / "summary.json") == 0o666 & ~mask
    assert mode(target / "arrays.npz") == 0o666 & ~mask
    assert mode(tmp_path / "sweep" / "sweep.json") == 0o666 & ~mask
