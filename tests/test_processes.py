"""A sweep run as two processes coordinated by ``jax.distributed`` equals the one-process sweep,
and a two-process sweep resumes from the groups it finished."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap

import pytest
from conftest import BowlProblem, bowl_config

from mgap_jax import config as config_module
from mgap_jax.envs import PROBLEMS
from mgap_jax.runs import sweep

SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from conftest import BowlProblem
    from mgap_jax import cli
    from mgap_jax.envs import PROBLEMS
    PROBLEMS["bowl"] = lambda raw: BowlProblem()
    sys.exit(cli.main(sys.argv[1:]))
""")
GRID = ["--grid", "alpha=0.01,0.1,0.2", "--grid", "gf=0.5,0.25"]
SEEDS = 3  # 9 runs per group: shares of 4 and 5


def _config():
    return bowl_config(budget={"episodes": 200}, pc={"every": 100, "rollouts": 100})


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _two_processes(tmp_path, out):
    path = tmp_path / "bowl.toml"
    path.write_text(config_module.dumps(_config()))
    script = SCRIPT.format(tests=os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, MGAP_CACHE_DIR="")
    port = _free_port()
    workers = [subprocess.Popen(
        [sys.executable, "-c", script, "sweep", str(path), *GRID, "--seeds", str(SEEDS),
         "--out", str(out), "--quiet", "--no-figures", "--coordinator", f"localhost:{port}",
         "--num-processes", "2", "--process-id", str(k)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for k in range(2)]
    try:
        logs = [w.communicate(timeout=240)[0] for w in workers]
    finally:
        for w in workers:
            w.kill()
    assert [w.returncode for w in workers] == [0, 0], logs


def _rows(data):
    return [{k: v for k, v in row.items() if k != "wall_seconds"} for row in data]


@pytest.fixture
def one_process(monkeypatch):
    monkeypatch.setitem(PROBLEMS, "bowl", lambda raw: BowlProblem())
    grid = sweep.parse_grid([GRID[1], GRID[3]])
    return sweep.sweep(_config(), grid, SEEDS)


@pytest.mark.slow  # 40 s: a sweep in one process, then in two, then resumed
def test_two_processes_equal_one_and_resume(tmp_path, one_process):
    out = tmp_path / "sweep"
    _two_processes(tmp_path, out)
    rows = json.loads((out / "runs.json").read_text())
    assert len(rows) == 18 and one_process.groups == 2
    assert _rows(rows) == _rows(json.loads(json.dumps(one_process.rows)))
    assert sorted(p.name for p in (out / "groups").iterdir()) == ["0000.json", "0001.json"]
    first = json.loads((out / "groups" / "0000.json").read_text())
    curves = {int(k): v for k, v in first["curves"].items()}
    for point, runs in curves.items():
        assert runs == json.loads(json.dumps(one_process.curves[point]))

    # interrupted after the first group: the rerun recomputes only the second
    (out / "groups" / "0001.json").unlink()
    for name in ("runs.json", "runs.csv", "summary.json", "report.md"):
        (out / name).unlink()
    kept = (out / "groups" / "0000.json").stat().st_mtime_ns
    _two_processes(tmp_path, out)
    assert (out / "groups" / "0000.json").stat().st_mtime_ns == kept
    assert _rows(json.loads((out / "runs.json").read_text())) == _rows(rows)
