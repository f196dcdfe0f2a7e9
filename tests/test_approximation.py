"""The GA-chosen approximation of a data set, and `mgap fit`."""

import json

import numpy as np
import pytest

from mgap_jax import cli
from mgap_jax.core import approximation


@pytest.mark.slow  # about 17 s on 2 cores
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


@pytest.mark.slow  # about 12 s on 2 cores
def test_mgap_fit_reads_a_csv_and_prints_json(tmp_path, capsys, x64):
    x = np.linspace(-1.0, 1.0, 41)
    y = 3.0 * x - 0.5
    data = tmp_path / "line.csv"
    np.savetxt(data, np.column_stack([x, y]), delimiter=",", header="x,y", comments="")
    assert cli.main(["fit", str(data), "--json", "--plot"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"genome", "family", "size", "fitness", "parameters", "description", "fitness_kind",
            "training_mse", "held_out_mse"} == set(printed)
    assert printed["fitness_kind"] == "press" and printed["fitness"] < 1e-20
    assert printed["training_mse"] <= printed["held_out_mse"] < 1e-20
    assert (tmp_path / "line.fit.png").stat().st_size > 1000


def test_bad_data_files_are_one_line_errors(tmp_path, capsys):
    one_column = tmp_path / "one.csv"
    one_column.write_text("1\n2\n3\n")
    assert cli.main(["fit", str(one_column)]) == 2
    assert "at least two columns" in capsys.readouterr().err
    assert cli.main(["fit", str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.parametrize("case", [
    pytest.param("quadratic", marks=pytest.mark.slow),  # about 20 s on 2 cores
    # about 2.5 minutes (1,681 points); `mgap reproduce --quick` fits the same data in CI
    pytest.param("rosenbrock", marks=[pytest.mark.slow, pytest.mark.long])])
def test_with_noise_the_best_fitness_is_the_noise_variance(case, x64):
    # Ch. IV.C with N(0, 0.001) noise: no family can fit the noise, so the best mean squared
    # error lies near its variance, 1e-6 (the range: 0.5e-6 to 2e-6).
    rng = np.random.default_rng(7)
    if case == "quadratic":
        x = np.linspace(0.0, 10.0, 101)[:, None]
        y = 2 * x[:, 0] ** 2 + x[:, 0] - 3
    else:
        a = np.linspace(-2.0, 2.0, 41)
        x = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
        y = (1 - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2
    noisy = y + rng.normal(0.0, 0.001, y.shape)
    # Eq. 4.8 on the data, and on the quadratic's 101 points the leave-one-out error too
    for fitness in ("mse", "press") if case == "quadratic" else ("mse",):
        result = approximation.fit(x, noisy, seed=1, fitness=fitness)
        assert 0.5e-6 <= result.fitness <= 2e-6, (fitness, result.genome, result.fitness)
        assert result.training_mse <= result.held_out_mse
