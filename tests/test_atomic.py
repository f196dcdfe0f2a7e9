"""Run directories are written atomically: all or nothing."""

import pytest

from mgap_jax import atomic


def test_an_interrupted_write_leaves_nothing(tmp_path):
    target = tmp_path / "run"

    def fill(staging):
        (staging / "summary.json").write_text("{}")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic.write_atomically(target, fill)
    assert list(tmp_path.iterdir()) == []


def test_force_replaces_only_after_the_new_directory_is_complete(tmp_path):
    target = tmp_path / "run"
    target.mkdir()
    (target / "old.txt").write_text("old")

    def failing(staging):
        (staging / "new.txt").write_text("new")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic.write_atomically(target, failing, force=True)
    assert [p.name for p in target.iterdir()] == ["old.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]

    atomic.write_atomically(target, lambda s: (s / "new.txt").write_text("new"), force=True)
    assert [p.name for p in target.iterdir()] == ["new.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_a_non_empty_directory_needs_force(tmp_path):
    (tmp_path / "x.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="--force"):
        atomic.check_target(tmp_path, force=False)
    atomic.check_target(tmp_path, force=True)
    atomic.check_target(tmp_path / "new", force=False)
