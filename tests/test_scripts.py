"""The example scripts in scripts/ run, as a user runs them, on small budgets, and say what they
did."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str, *args: str) -> str:
    env = {**os.environ, "MGAP_CACHE_DIR": ""}
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_every_script_is_listed_in_the_readme_and_tested():
    listed = (ROOT / "scripts" / "README.md").read_text()
    tested = "\n".join(p.read_text() for p in sorted(Path(__file__).parent.glob("test_*.py")))
    for path in sorted((ROOT / "scripts").glob("*.py")):
        assert f"`{path.name}`" in listed, path.name
        assert f'"{path.name}"' in tested or path.name == "publish_reproduction.py", path.name


@pytest.mark.slow  # about 7 s here (2 cores)
def test_custom_problem(tmp_path):
    out = _script("custom_problem.py", "--episodes", "200", "--seeds", "2", "--out",
                  str(tmp_path / "run"))
    assert "level 1 region 1: box (0.0, 0.0) - (8.0, 6.0)" in out
    assert "final success" in out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["kind"] == "mgap" and summary["problem"] == "design"
    assert summary["seeds"] == [0, 1] or len(summary["runs"]) == 2
    assert (tmp_path / "run" / "success.png").is_file()


@pytest.mark.slow  # about 20 s here: four grid points x two seeds of the thermal problem
def test_sweep_from_python(tmp_path):
    out = _script("sweep_from_python.py", "--episodes", "200", "--seeds", "2", "--out",
                  str(tmp_path / "sweep"))
    assert "best run: alpha" in out
    rows = json.loads((tmp_path / "sweep" / "runs.json").read_text())
    assert len(rows) == 8
    assert {(r["learning.alpha"], r["learning.gamma"]) for r in rows} == {
        (0.05, 0.7), (0.05, 0.9), (0.2, 0.7), (0.2, 0.9)}


@pytest.mark.slow  # about 30 s here: the airfoil's panel-method table and 12 variants
def test_study(tmp_path):
    out = _script("study.py", "--episodes", "400", "--seeds", "1", "--out", str(tmp_path / "s"))
    assert "episodes to 95 %" in out
    data = json.loads((tmp_path / "s" / "study.json").read_text())
    assert data["kind"] == "study" and len(data["results"]) == 12
