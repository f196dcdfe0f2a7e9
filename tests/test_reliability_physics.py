"""Reliability of the physics (issue 19): table cache entries checked against what they are for,
the panel methods' validity outside the learning ranges, and their memory estimates."""

from __future__ import annotations

import dataclasses
import json
import warnings
import zipfile

import numpy as np
import pytest

from mgap_jax import cli
from mgap_jax.config import ConfigError
from mgap_jax.core import limits
from mgap_jax.envs import airfoil, panel2d, panel3d, wing

# a cheap airfoil table: 3 x 3 sections of 20 panels
RAW = {"name": "airfoil", "states": ["thickness", "camber"], "spacing": [4.0, 2.5],
       "n_panels": 20, "goal": ["cl >= 0.2"]}


# (the category by name, so that the tests exercise the cache of a version without it too)
CACHE_WARNING = getattr(airfoil, "CacheWarning", Warning)


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _airfoil(**keys):
    return airfoil.build({**RAW, **keys})


def _points(problem):
    from mgap_jax.core.grids import Grid

    return Grid.make(problem.lower, problem.upper, problem.spacing).vertices()


def _clean(problem, points):
    """The table computed without the cache, and the path its entry is filed under."""
    table = problem._compute(np.asarray(points, np.float64))
    return table, problem._cache_path(np.asarray(points, np.float64))


def _cached_once(problem, points):
    """Fill the cache with the clean entry; the table and the entry's path."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", CACHE_WARNING)
        table = problem.coefficients(points)
    path = problem._cache_path(np.asarray(points, np.float64))
    assert path.is_file()
    return table, path


def _one_warning_naming(caught, path):
    cache = [w for w in caught if issubclass(w.category, CACHE_WARNING)]
    assert len(cache) == 1, [str(w.message) for w in cache]
    assert str(path) in str(cache[0].message)
    assert "\n" not in str(cache[0].message)


def _assert_same(table, clean):
    assert set(table) >= set(airfoil.COEFFICIENTS)
    for key in airfoil.COEFFICIENTS:
        np.testing.assert_array_equal(table[key], clean[key])


def _forge(problem, points, path, table):
    """Write ``table`` at ``path`` with a record that says it is for ``points`` and a checksum of
    its own values: an entry of the right format whose arrays are wrong."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not hasattr(problem, "_record"):  # a version without records: the arrays alone
        np.savez(path, **table)
        return
    record = {**problem._record(np.asarray(points, np.float64)),
              "table_sha256": problem._table_digest(table)}
    with open(path, "wb") as stream:
        np.savez(stream, **table, __entry__=np.array(json.dumps(record)))


def _damage_truncated(path, problem, points, clean):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _damage_emptied(path, problem, points, clean):
    path.write_bytes(b"")


def _damage_bit_flipped(path, problem, points, clean):
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:  # a bit in the values of the first coefficient
        info = archive.getinfo(f"{airfoil.COEFFICIENTS[0]}.npy")
    header = info.header_offset  # the local header: 30 bytes, the name, the extra field
    start = header + 30 + int.from_bytes(data[header + 26:header + 28], "little") \
        + int.from_bytes(data[header + 28:header + 30], "little")
    data[start + info.file_size - 3] ^= 0x10
    path.write_bytes(bytes(data))


def _damage_directory(path, problem, points, clean):
    path.unlink()
    path.mkdir()


def _damage_wrong_length(path, problem, points, clean):
    _forge(problem, points, path, {k: v[:-2] for k, v in clean.items()})


def _damage_wrong_values(path, problem, points, clean):
    """The right shape, other values (the checksum of the record does not match them)."""
    with np.load(path) as stored:
        entry = {k: stored[k] for k in stored.files}
    entry["cl"] = entry["cl"] * 2.0
    with open(path, "wb") as stream:
        np.savez(stream, **entry)


def _damage_nonfinite(path, problem, points, clean):
    """The right shape and a matching checksum, but a value the computation never gives."""
    bad = {k: v.copy() for k, v in clean.items()}
    bad["cd"][3] = np.nan
    _forge(problem, points, path, bad)


def _damage_other_points(path, problem, points, clean):
    """The (verified) entry of other points copied over this one."""
    other = points[::-1]
    problem.coefficients(other)
    path.write_bytes(problem._cache_path(np.asarray(other, np.float64)).read_bytes())


def _damage_old_format(path, problem, points, clean):
    """An older version's entry (the arrays only) holding other numbers: unverifiable."""
    with open(path, "wb") as stream:
        np.savez(stream, **{k: v[::-1].copy() for k, v in clean.items()})


DAMAGE = {
    "truncated": _damage_truncated,
    "emptied": _damage_emptied,
    "bit-flipped": _damage_bit_flipped,
    "directory": _damage_directory,
    "wrong-length": _damage_wrong_length,
    "wrong-values": _damage_wrong_values,
    "non-finite": _damage_nonfinite,
    "other-points": _damage_other_points,
    "old-format": _damage_old_format,
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_or_mismatched_cache_entry_is_discarded_and_recomputed(kind, monkeypatch):
    problem = _airfoil()
    points = _points(problem)
    clean, path = _cached_once(problem, points)
    DAMAGE[kind](path, problem, points, clean)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = _airfoil().coefficients(points)
    _one_warning_naming(caught, path)
    _assert_same(table, clean)
    # the entry was rewritten: the next run uses it, silently
    monkeypatch.setattr(panel2d, "coefficients", _refuse)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CACHE_WARNING)
        _assert_same(_airfoil().coefficients(points), clean)


def _refuse(*args, **kwargs):
    raise AssertionError("computed")


def test_a_directory_that_cannot_be_removed_is_left_and_the_table_not_cached():
    problem = _airfoil()
    points = _points(problem)
    clean, path = _clean(problem, points)
    path.mkdir(parents=True)
    (path / "keep").write_text("somebody's file")
    for _ in range(2):  # every run recomputes, and none fails
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _assert_same(_airfoil().coefficients(points), clean)
        _one_warning_naming(caught, path)
    assert (path / "keep").read_text() == "somebody's file"


def test_an_unreadable_cache_entry_is_discarded(monkeypatch):
    problem = _airfoil()
    points = _points(problem)
    clean, path = _cached_once(problem, points)
    real = np.load

    def denied(file, *args, **kwargs):
        if str(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real(file, *args, **kwargs)

    monkeypatch.setattr(np, "load", denied)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _assert_same(_airfoil().coefficients(points), clean)
    _one_warning_naming(caught, path)


@pytest.mark.slow  # about 14 s on 2 cores
def test_the_wing_cache_verifies_its_entries_too():
    raw = {"name": "wing", "n_chord": 4, "n_span": 2, "states": ["span"], "spacing": [7.0],
           "goal": ["CL >= 0.2"]}
    problem = wing.build(raw)
    points = _points(problem)
    clean, path = _cached_once(problem, points)
    _forge(problem, points, path, {k: v[:1] for k, v in clean.items()})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = wing.build(raw).coefficients(points)
    _one_warning_naming(caught, path)
    for key in wing.COEFFICIENTS:
        np.testing.assert_array_equal(table[key], clean[key])


# --------------------------------------------------------------------------- validity


def _json(capsys, argv):
    assert cli.main([*argv, "--json"]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err.strip().splitlines()


def _expected(config_class, name):
    return {f.name: f for f in dataclasses.fields(config_class)}[name].metadata["expected"]


@pytest.mark.parametrize(
    ("argv", "flag", "config_class", "field"),
    [
        (["wing", "--dihedral", "89"], "--dihedral", wing.WingConfig, "dihedral"),
        (["wing", "--twist", "20"], "--twist", wing.WingConfig, "twist"),
        (["wing", "--alpha", "12"], "--alpha", wing.WingConfig, "alpha"),
        (["wing", "--n-chord", "161"], "--n-chord", wing.WingConfig, "n_chord"),
        (["wing", "--n-span", "81"], "--n-span", wing.WingConfig, "n_span"),
        (["airfoil", "--panels", "2002"], "--panels", airfoil.AirfoilConfig, "n_panels"),
    ],
)
def test_values_outside_the_learning_config_are_refused_without_any(
        capsys, monkeypatch, argv, flag, config_class, field):
    monkeypatch.setattr(panel3d, "coefficients", _refuse)
    monkeypatch.setattr(panel2d, "coefficients", _refuse)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"mgap: error: {flag}: "), err
    assert _expected(config_class, field) in err[0]  # the config's own range, not a copy


WING_EXAMPLES = {  # issue 19: CL 1105.8, -4.55, -32,390 and a degenerate tip at alpha 3 deg
    "dihedral 89": ["--dihedral", "89"],
    "sweep 89": ["--sweep", "89"],
    "span 1e-6": ["--span", "1e-6"],
    "tip chord 1e-6": ["--tip-chord", "1e-6"],
}


@pytest.mark.slow  # about 20 s on 2 cores
@pytest.mark.parametrize("example", list(WING_EXAMPLES))
def test_a_wing_outside_the_model_is_flagged(capsys, example):
    data, err = _json(capsys, ["wing", "--any-shape", *WING_EXAMPLES[example]])
    assert data["validity"]["ok"] is False and data["validity"]["reasons"]
    assert len(err) == 1 and err[0].startswith("mgap: warning: outside the model's validity")


@pytest.mark.slow  # about 20 s on 2 cores
def test_the_wing_physics_checks_flag_the_broken_answers(capsys):
    data, _ = _json(capsys, ["wing", "--any-shape", "--dihedral", "89"])
    reasons = " | ".join(data["validity"]["reasons"])
    for what in ("negative pressure drag", "Kutta-Joukowski", "lifting-line", "panel aspect"):
        assert what in reasons, reasons


@pytest.mark.slow  # about 5 s here (2 cores)
def test_the_default_wing_and_section_are_valid(capsys):
    for argv in (["wing"], ["wing", "--any-shape"], ["airfoil"], ["airfoil", "--any-section"]):
        data, err = _json(capsys, argv)
        assert data["validity"] == {"ok": True, "reasons": []} and err == [], (argv, err)


def test_a_section_outside_the_model_is_flagged(capsys):
    data, err = _json(capsys, ["airfoil", "--any-section", "--camber", "9.5", "--location",
                               "0.001"])
    reasons = " | ".join(data["validity"]["reasons"])
    assert data["validity"]["ok"] is False
    for what in ("negative pressure drag", "Kutta-Joukowski", "location of maximum camber"):
        assert what in reasons, reasons
    assert len(err) == 1 and err[0].startswith("mgap: warning: ")
    data, _ = _json(capsys, ["airfoil", "--any-section", "--alpha", "20"])
    assert "stall" in " | ".join(data["validity"]["reasons"])


# --------------------------------------------------------------------------- memory


@pytest.mark.parametrize(
    ("argv", "key", "estimate"),
    [
        (["airfoil", "--any-section", "--panels", "2000"], "--panels",
         lambda: panel2d.memory_bytes(2000)),
        (["airfoil", "--any-section", "--panels", "20000"], "--panels",
         lambda: panel2d.memory_bytes(20000)),
        (["wing", "--n-chord", "40", "--n-span", "10"], "--n-chord",
         lambda: panel3d.memory_bytes(40, 10)),
        (["wing", "--n-chord", "20", "--n-span", "40"], "--n-span",
         lambda: panel3d.memory_bytes(20, 40)),
        (["wing", "--any-shape", "--n-chord", "5000"], "--n-chord",
         lambda: panel3d.memory_bytes(5000, 10)),
    ],
)
def test_a_panel_count_beyond_the_memory_ceiling_is_refused_before_computing(
        capsys, monkeypatch, argv, key, estimate):
    monkeypatch.setenv(limits.ENV, "100M")
    monkeypatch.setattr(panel3d, "coefficients", _refuse)
    monkeypatch.setattr(panel2d, "coefficients", _refuse)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"mgap: error: {key}: "), err
    assert limits.human(estimate()) in err[0] and limits.ENV in err[0]


def test_the_estimates_match_what_xla_asked_for():
    # issue 19: --panels 20000 asked XLA for 54 GB, --n-chord 5000 for 3.1 TB (float64)
    assert 50e9 < panel2d.memory_bytes(20000) < 60e9
    assert 2.8e12 < panel3d.memory_bytes(5000, 10) < 3.5e12


def test_a_table_beyond_the_memory_ceiling_is_refused_by_the_problem(monkeypatch):
    problem = _airfoil(n_panels=160, cache=False)
    monkeypatch.setenv(limits.ENV, "1M")
    monkeypatch.setattr(panel2d, "coefficients", _refuse)
    with pytest.raises(limits.MemoryLimitError, match=r"^problem\.n_panels: .* needs about"):
        problem.coefficients(_points(problem))


def test_a_wing_config_beyond_the_finest_mesh_is_refused():
    with pytest.raises(ConfigError, match="problem.n_chord: expected at most"):
        wing.build({"name": "wing", "n_chord": wing.MAX_MESH[0] + 1, "goal": ["CL >= 0.2"]})


def test_validity_reads_the_config_ranges():
    from mgap_jax.envs import validity

    assert validity.config_range(wing.WingConfig, "dihedral", 30.0) is None
    assert validity.config_range(wing.WingConfig, "dihedral", 31.0) == _expected(
        wing.WingConfig, "dihedral")
    assert validity.config_range(wing.WingConfig, "span", 1e9) is None  # no check: any
