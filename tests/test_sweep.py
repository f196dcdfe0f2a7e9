"""Sweeps: a grid times seeds equals the single runs it stands for, resumes, refuses bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import BowlProblem, bowl_config

from mgap_jax import cli
from mgap_jax.config import ConfigError
from mgap_jax.envs import PROBLEMS
from mgap_jax.runs import driver, sweep


@pytest.fixture(autouse=True)
def bowl_registered(monkeypatch):
    monkeypatch.setitem(PROBLEMS, "bowl", lambda raw: BowlProblem())


def _config():
    return bowl_config(budget={"episodes": 200}, pc={"every": 100, "rollouts": 100})


GRID = {"learning.alpha": [0.01, 0.2], "aag.gf": [0.5, 0.25]}


@pytest.mark.slow  # about 24 s on 2 cores
def test_grid_times_seeds_equals_the_single_runs():
    result = sweep.sweep(_config(), GRID, 4)
    assert result.groups == 2  # alpha is batched; gf changes the grids
    assert len(result.rows) == 16
    for row in result.rows:
        single = _config().replace(learning={"alpha": row["learning.alpha"]},
                                   aag={"gf": row["aag.gf"]}, run={"seed": row["seed"]})
        alone = driver.run(single)
        assert row["episodes_per_level"] == [int(sum(r.episodes[0] for r in lv.regions))
                                             for lv in alone.levels]
        assert row["final_success"] == pytest.approx(float(alone.final_success[0]), abs=1e-12)
    assert len({r["states_multi"] for r in result.rows}) == 2  # gf changes the regions


@pytest.mark.slow  # about 8 s on 2 cores
def test_runs_of_one_batch_take_their_own_learning_values():
    config = _config()
    slow = config.learning
    fast = config.replace(learning={"alpha": 0.2, "epsilon_end": 0.5}).learning
    batch = driver.run(config, seeds=[3, 3], learning=[slow, fast])
    for b, learning in enumerate((slow, fast)):
        alone = driver.run(config.replace(learning={"alpha": learning.alpha,
                                                    "epsilon_end": learning.epsilon_end},
                                          run={"seed": 3}))
        for mine, theirs in zip(batch.regions, alone.regions, strict=True):
            np.testing.assert_array_equal(mine.q[b], theirs.q[0])
    assert not np.array_equal(batch.regions[0].q[0], batch.regions[0].q[1])
    with pytest.raises(ConfigError, match="learning.max_steps: cannot differ"):
        driver.run(config, seeds=[0, 1],
                   learning=[slow, config.replace(learning={"max_steps": 9}).learning])


@pytest.mark.slow  # about 17 s on 2 cores
def test_an_interrupted_sweep_resumes_from_its_finished_groups(tmp_path):
    whole = sweep.sweep(_config(), GRID, 2)

    class Stop(Exception):
        pass

    def stop_after_first(done, total):
        if done == 1:
            raise Stop

    with pytest.raises(Stop):
        sweep.sweep(_config(), GRID, 2, out=tmp_path / "s", on_group=stop_after_first)
    assert sorted(p.name for p in (tmp_path / "s" / "groups").iterdir()) == ["0000.json"]
    calls = []
    resumed = sweep.sweep(_config(), GRID, 2, out=tmp_path / "s",
                          on_group=lambda done, total: calls.append(done))
    assert calls == [1, 2]
    def timeless(rows):
        return [{k: v for k, v in r.items() if k != "wall_seconds"} for r in rows]

    assert timeless(resumed.rows) == timeless(whole.rows)
    with pytest.raises(FileExistsError, match="holds a different sweep"):
        sweep.sweep(_config(), {"learning.alpha": [0.5]}, 2, out=tmp_path / "s")


@pytest.mark.slow  # about 8 s on 2 cores
def test_the_command_writes_tables_and_figures(tmp_path, capsys):
    out = tmp_path / "sw"
    config = tmp_path / "bowl.toml"
    config.write_text('[problem]\nname = "bowl"\n[aag]\nlevels = 2\ngf = 0.5\n'
                      "[pc]\nevery = 100\nrollouts = 100\n[budget]\nepisodes = 200\n")
    assert cli.main(["sweep", str(config), "--grid", "alpha=0.01,0.1", "--grid",
                     "gamma=0.5,0.7", "--seeds", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "learning.alpha" in printed and "sweep directory" in printed
    rows = json.loads((out / "runs.json").read_text())
    assert len(rows) == 8 and {r["learning.gamma"] for r in rows} == {0.5, 0.7}
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["point", "learning.alpha", "learning.gamma"]
    data = json.loads((out / "summary.json").read_text())
    assert data["groups"] == 1 and len(data["points"]) == 4
    point = data["points"][0]
    mine = [r["episodes_used"] for r in rows if r["point"] == 0]
    assert point["episodes_used"]["median"] == pytest.approx(float(np.median(mine)))
    for name in ("success.png", "episodes.png", "episodes_heatmap.png", "report.md"):
        assert (out / name).is_file(), name


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--grid", "alpah=0.1"], "--grid alpah: unknown key"),
        (["--grid", "learning.alpah=0.1"], "--grid learning.alpah: unknown key"),
        (["--grid", "alpha=fast"], "learning.alpha: expected a number"),
        (["--grid", "alpha"], "--grid: expected KEY=V1,V2"),
        ([], "--grid: expected at least one"),
        (["--grid", "alpha=0.1,0.2", "--seeds", "6", "--max-runs", "10"],
         "12 runs exceed --max-runs 10"),
        (["--grid", "alpha=0.1", "--coordinator", "localhost:1234"],
         "--coordinator: expected --coordinator HOST:PORT, --num-processes N and --process-id"),
        (["--grid", "alpha=0.1", "--coordinator", "localhost", "--num-processes", "2",
          "--process-id", "0"], "--coordinator: expected HOST:PORT"),
        (["--grid", "alpha=0.1", "--coordinator", "localhost:1234", "--num-processes", "2",
          "--process-id", "2"], "--process-id: expected 0 to 1, got 2"),
        (["--grid", "alpha=0.1", "--coordinator", "localhost:1234", "--num-processes", "0",
          "--process-id", "0"], "--num-processes: expected a positive number"),
        (["--grid", "alpha=0.1", "--distributed", "--process-id", "0"],
         "--distributed: detects the cluster itself"),
    ],
)
def test_bad_sweeps_are_refused_before_anything_runs(tmp_path, capsys, argv, expected):
    config = tmp_path / "bowl.toml"
    config.write_text('[problem]\nname = "bowl"\n')
    out = tmp_path / "never"
    code = cli.main(["sweep", str(config), "--out", str(out), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and expected in err[0], err
    assert not out.exists()


def test_bad_grid_values_raise_config_errors():
    with pytest.raises(ConfigError, match="an empty value"):
        sweep.parse_grid(["alpha=0.1,,0.2"])
    assert sweep.parse_grid(["problem.spacing=[1.0, 1.0],[0.5, 0.5]", "gf=0.5"]) == {
        "problem.spacing": [[1.0, 1.0], [0.5, 0.5]], "aag.gf": [0.5]}
    with pytest.raises(ConfigError, match="--grid spacing: unknown key"):
        sweep.parse_grid(["spacing=[1.0, 1.0]"])
