"""A fuzz test of the config reader and `mgap run`: random keys, types and values in every
section of a small thermal config, written as TOML by a plain emitter of this test. The
property: exit 0 with a complete run directory, or exit 2 with one line on stderr and nothing
written; never a traceback, never another status. 200 cases here, 2,000 in the slow suite."""

from __future__ import annotations

import dataclasses
import math
import random
import typing
import warnings

import pytest

from mgap_jax import cli
from mgap_jax import config as config_module

_BASE = {
    "problem": {"name": "thermal", "dims": 2, "height": 300.0, "spacing": [100.0, 100.0],
                "centres": [[400.0, 500.0]], "wgain": [1.2]},
    "learning": {"alpha": 0.1, "gamma": 0.7, "epsilon_start": 1.0, "epsilon_end": 0.1,
                 "epsilon_episodes": 20},
    "aag": {"enabled": False},
    "pc": {"enabled": False},
    "ga": {"enabled": False},
    "budget": {"episodes": 20},
    "run": {"seeds": 1, "final_rollouts": 10},
}

# values that must be refused or survive, of every type TOML has
_SPECIAL = [0, -1, 1, 2, 3, 7, 2**31, 2**32, 2**63 - 1, -(2**31) - 1, 10**20, 0.0, -0.5, 0.5,
            1.0, 1e-4, 25.0, 50.0, 200.0, 1e300, float("nan"), float("inf"), float("-inf"),
            True, False, "", "peak", "float64", "float32", "x" * 40, "\u00e9\u00e8", [], [0],
            [1.0, 2.0], [[0.0, 1.0]], ["a"], {}, {"a": 1}]


def _sections() -> dict[str, list[str]]:
    """Every section's keys, from the config's own dataclasses (the problem's from the
    thermal problem's), plus one unknown key each."""
    from mgap_jax.envs.thermal import ThermalConfig

    hints = typing.get_type_hints(config_module.Config)
    out = {name: [f.name for f in dataclasses.fields(kind)] for name, kind in hints.items()
           if dataclasses.is_dataclass(kind)}
    out["problem"] = [f.name for f in dataclasses.fields(ThermalConfig)]
    for keys in out.values():
        keys.append("not_a_key")
    return out


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def _toml(data: dict) -> str:
    lines = []
    for section, table in data.items():
        if not isinstance(table, dict):
            lines.append(f"{section} = {_toml_value(table)}")
    for section, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _case(seed: int, sections: dict[str, list[str]]) -> dict:
    rng = random.Random(seed)
    data = {k: dict(v) for k, v in _BASE.items()}
    for _ in range(rng.randint(1, 3)):
        roll = rng.random()
        if roll < 0.05:  # a section of the wrong type, or an unknown section
            data[rng.choice([*sections, "nonsense"])] = rng.choice(_SPECIAL)
            continue
        section = rng.choice(list(sections))
        key = rng.choice(sections[section])
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            continue
        if roll < 0.15:
            table.pop(key, None)
        elif roll < 0.5 and isinstance(table.get(key), int | float) and not isinstance(
                table.get(key), bool):
            table[key] = type(table[key])(table[key] * rng.choice([0, -1, 0.5, 2, 10]))
        else:
            table[key] = rng.choice(_SPECIAL)
    return data


def _check(seed: int, tmp_path, capsys, sections) -> str:
    data = _case(seed, sections)
    path = tmp_path / f"case{seed}.toml"
    path.write_text(_toml(data))
    out = tmp_path / f"out{seed}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = cli.main(["run", str(path), "--out", str(out), "--quiet", "--no-figures"])
    # a floating-point warning is a value gone inf or nan: a silent wrong result (a reward of
    # 1e300 was inf in the float32 tables, and the run exited 0)
    numeric = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not numeric, (seed, numeric, data)
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if not line.startswith("mgap: warning:")]
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(f".out{seed}")]
    assert not leftovers, (seed, leftovers)
    if code == 0:
        assert all((out / name).is_file() for name in ("config.toml", "summary.json",
                                                       "arrays.npz", "report.md")), seed
        return "ran"
    assert code == 2, (seed, code, data)
    assert len(err) == 1 and err[0].startswith("mgap: error: "), (seed, err, data)
    assert not out.exists(), (seed, data)
    return "refused"


def _fuzz(n: int, start: int, tmp_path, capsys) -> None:
    sections = _sections()
    outcomes = [_check(seed, tmp_path, capsys, sections) for seed in range(start, start + n)]
    with capsys.disabled():  # the counts a closing note quotes (pytest -s shows them)
        print(f"\nfuzz: {n} cases, {outcomes.count('refused')} refused, "
              f"{outcomes.count('ran')} ran")
    # the generator reaches both outcomes (a fuzz that only ever refuses tests nothing)
    assert outcomes.count("ran") >= n // 20 and outcomes.count("refused") >= n // 4, outcomes


@pytest.mark.slow  # about 8 s here (2 cores)
def test_fuzz_200_configs(tmp_path, capsys):
    _fuzz(200, 0, tmp_path, capsys)


@pytest.mark.slow  # about 2,000 runs of a small config
def test_fuzz_2000_configs(tmp_path, capsys):
    _fuzz(2000, 10_000, tmp_path, capsys)
