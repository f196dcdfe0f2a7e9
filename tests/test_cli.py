"""The command line: listing, bad input (one line, exit status 2, nothing written), a real run."""

import json
import subprocess
import sys

import pytest

from mgap_jax import cli, runtime
from mgap_jax import config as config_module
from mgap_jax.config import ConfigError


def _error(capsys, argv):
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("mgap: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def _write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


BASE = '[problem]\nname = "thermal"\n'


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (BASE + "[learning]\nalpah = 0.1\n", "learning.alpah: unknown key"),
        (BASE + '[learning]\nalpha = "fast"\n', "learning.alpha: expected a number"),
        (BASE + "[learning]\nalpha = 2.0\n", "learning.alpha: expected a number in (0, 1]"),
        (BASE + "spacing = [30.0, 50.0]\n", "problem.spacing[0]: spacing 30 does not divide"),
        (BASE + "[aag]\ngf = 0.3\n", "aag.gf: expected a factor gf in (0, 1) with 1/gf an integer"),
        (BASE + "[aag]\nlevels = 0\n", "aag.levels: expected an integer M >= 1"),
        (BASE + "goal_range = -1.0\n", "problem.goal_range: expected a positive number"),
        (BASE + "[budget]\nepisodes = 0\n", "budget.episodes: expected a positive budget"),
        (BASE + "colour = 3\n", "problem.colour: unknown key"),
        ('[problem]\nname = "kite"\n', "problem.name: unknown problem 'kite'"),
        ("[problem]\n", "problem.name: missing"),
        (BASE + "[extra]\na = 1\n", "extra: unknown section"),
        (BASE + "[run]\nseeds = true\n", "run.seeds: expected an integer"),
    ],
)
def test_bad_config_is_one_line_naming_the_key(tmp_path, capsys, text, expected):
    out = tmp_path / "out"
    message = _error(capsys, ["run", _write(tmp_path, text), "--out", str(out), "--quiet"])
    assert expected in message
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["case.toml"]


def test_unknown_preset_and_bad_flags(tmp_path, capsys):
    assert "unknown preset 'thermal-9d'" in _error(capsys, ["run", "thermal-9d", "--quiet"])
    message = _error(capsys, ["run", "thermal-2d", "--episodes", "-5", "--quiet",
                              "--out", str(tmp_path / "x")])
    assert "budget.episodes" in message
    assert "run.seeds" in _error(capsys, ["run", "thermal-2d", "--seeds", "0", "--quiet"])


def test_a_non_empty_output_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    message = _error(capsys, ["run", "thermal-2d", "--out", str(out), "--quiet"])
    assert "exists and is not empty" in message and "--force" in message
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_list_names_the_presets(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("thermal", "thermal-2d", "thermal-2d-multi", "thermal-3d"):
        assert name in out


@pytest.mark.slow  # about 7 s here (2 cores)
def test_the_installed_command_runs_and_writes_a_run_directory(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "mgap_jax.cli", "run", "thermal-2d-pc", "--episodes", "200",
         "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "final success" in done.stdout
    names = {p.name for p in out.iterdir()}
    assert {"config.toml", "summary.json", "arrays.npz", "report.md", "success.png"} <= names
    summary = json.loads((out / "summary.json").read_text())
    assert summary["components"] == ["PC"] and summary["episodes_used"] <= 200
    # Errors from the real command: exit status 2, one line, no traceback.
    bad = subprocess.run(
        [sys.executable, "-m", "mgap_jax.cli", "run", "thermal-2d", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "Traceback" not in bad.stderr


def test_the_command_keeps_a_persistent_compilation_cache(tmp_path, monkeypatch):
    import jax

    previous = jax.config.jax_compilation_cache_dir  # the suite's own (conftest)
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        monkeypatch.setenv("MGAP_CACHE_DIR", "")
        runtime.enable_compilation_cache()
        assert jax.config.jax_compilation_cache_dir is None  # empty: off
        monkeypatch.setenv("MGAP_CACHE_DIR", str(tmp_path / "xla"))
        runtime.enable_compilation_cache()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "xla")
        monkeypatch.setenv("MGAP_CACHE_DIR", str(tmp_path / "other"))
        runtime.enable_compilation_cache()  # an existing setting is left as it is
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "xla")
    finally:
        jax.config.update("jax_compilation_cache_dir", previous)


STUDY = BASE + """spacing = [50.0, 50.0]
[aag]
enabled = false
[pc]
enabled = false
every = 100
rollouts = 100
[budget]
episodes = 200
[study]
problem = [{name = "h = 50", spacing = [50.0, 50.0]}, {name = "h = 100", spacing = [100.0, 100.0]}]
learning = [{name = "random"}, {name = "annealed", epsilon_end = 0.1}]
"""


@pytest.mark.slow  # about 10 s on 2 cores
def test_a_study_runs_as_one_command_and_replots(tmp_path, capsys):
    out = tmp_path / "study"
    assert cli.main(["run", _write(tmp_path, STUDY), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "h = 100" in printed and "annealed" in printed
    data = json.loads((out / "study.json").read_text())
    assert [v["name"] for v in data["problem_variants"]] == ["h = 50", "h = 100"]
    assert len(data["results"]) == 4
    assert {"success_by_problem.png", "success_by_learning.png", "values.png"} <= {
        p.name for p in out.iterdir()}
    (out / "values.png").unlink()
    assert cli.main(["plot", str(out), "--quiet"]) == 0
    assert (out / "values.png").is_file()
    bad = STUDY.replace('{name = "random"}', '{name = "random", epsilon_episodes = 5}')
    assert "study.learning[0].epsilon_episodes" in _error(
        capsys, ["run", _write(tmp_path, bad, "bad.toml"), "--out", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()


@pytest.mark.slow  # about 2.5 s here (2 cores)
def test_airfoil_prints_the_panel_coefficients_of_one_section(capsys, tmp_path, x64):
    import numpy as np

    from mgap_jax.envs import panel2d

    assert cli.main(["airfoil", "--thickness", "12", "--camber", "2", "--location", "0.4",
                     "--alpha", "2", "--json", "--panels", "120"]) == 0
    out = json.loads(capsys.readouterr().out)
    direct = panel2d.coefficients(np.float64(12), np.float64(2), np.float64(0.4),
                                  np.float64(2), n_panels=120, with_cp=False)
    for key in ("cl", "cd", "cm_le", "cm_c4"):
        assert out[key] == pytest.approx(float(getattr(direct, key)), abs=1e-12)
    assert out["section"] == "NACA 2412" and out["n_panels"] == 120
    # thin-airfoil theory: 2 pi (alpha - alpha_0) with alpha_0 = -2.077 deg; 12 % thickness
    # adds about 10 %
    assert 1.0 < out["cl"] / (2 * np.pi * np.radians(2 + 2.077)) < 1.2
    figure = tmp_path / "s.png"
    assert cli.main(["airfoil", "--plot", "--plot-out", str(figure)]) == 0
    assert "cl 0.2" in capsys.readouterr().out and figure.stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--thickness", "25"], "--thickness: outside the state limits 10 to 18"),
        (["--alpha", "7"], "--alpha: outside the state limits -5 to 5 deg"),
        (["--location", "1.0", "--any-section"], "--location: expected 0 < location < 1"),
        (["--thickness", "-1", "--any-section"], "--thickness: expected 0 < thickness"),
        (["--panels", "10"], "--panels: expected at least 20 panels"),
    ],
)
def test_airfoil_refuses_bad_sections(capsys, argv, expected):
    assert expected in _error(capsys, ["airfoil", *argv])


def test_a_config_error_keeps_the_key_it_is_about():
    with pytest.raises(ConfigError) as info:
        config_module.from_dict({"problem": {"name": "thermal"}, "learning": {"alpha": "fast"}})
    assert info.value.key == "learning.alpha"
    assert info.value.reason == "expected a number, got 'fast'"
    assert str(info.value) == "learning.alpha: expected a number, got 'fast'"
    assert ConfigError("config: no such file").key is None


def test_the_goal_factor_is_the_problems_and_aag_gw_is_refused():
    """``[aag] gw`` was once checked and then never read (the goal factor is the problem's)."""
    with pytest.raises(ConfigError, match=r"^aag.gw: is the problem's goal factor: set "
                                          r"\[problem\] goal_factor"):
        config_module.from_dict({"problem": {"name": "thermal"}, "aag": {"gw": 0.5}})
