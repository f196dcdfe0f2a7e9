"""The GA-chosen approximation of a data set, and `mgap fit`."""

import json

import jax
import numpy as np
import pytest

from mgap_jax import approximation, cli


@pytest.fixture
def x64():
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", previous)


def test_the_quadratic_illustration_is_fitted_to_round_off(x64):
    # Ch. IV.C: y = 2x^2 + x - 3 on 101 points in [0, 10].
    x = np.linspace(0.0, 10.0, 101)
    y = 2 * x**2 + x - 3
    result = approximation.fit(x, y, seed=0)
    assert result.fitness < 1e-18
    np.testing.assert_allclose(result.predict(x[:, None]), y, atol=1e-7)
    assert len(result.genome) == 7 and set(result.genome) <= {"0", "1"}
    assert result.best_history.size == result.generations + 1
    assert np.all(np.diff(result.best_history) <= 0)  # elitism: the best never gets worse
    assert result.parameters > 0


def test_mgap_fit_reads_a_csv_and_prints_json(tmp_path, capsys, x64):
    x = np.linspace(-1.0, 1.0, 41)
    y = 3.0 * x - 0.5
    data = tmp_path / "line.csv"
    np.savetxt(data, np.column_stack([x, y]), delimiter=",", header="x,y", comments="")
    assert cli.main(["fit", str(data), "--json", "--plot"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(printed) == {"genome", "family", "size", "fitness", "parameters"}
    assert printed["fitness"] < 1e-20
    assert (tmp_path / "line.fit.png").stat().st_size > 1000


def test_bad_data_files_are_one_line_errors(tmp_path, capsys):
    one_column = tmp_path / "one.csv"
    one_column.write_text("1\n2\n3\n")
    assert cli.main(["fit", str(one_column)]) == 2
    assert "at least two columns" in capsys.readouterr().err
    assert cli.main(["fit", str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
