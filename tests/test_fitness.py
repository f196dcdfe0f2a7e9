"""The GA's fitness kinds against plain references: leave-one-out refits, exhaustive searches
on fresh points, and the greedy actions of the fits."""

from __future__ import annotations

import numpy as np
import pytest

from mgap_jax import config as config_module
from mgap_jax.core import approximation
from mgap_jax.core import basis as B


def _index(family, b):
    return family * 16 + b


# ------------------------------------------------------------------------------ references


def _loo_polynomial_1d(x, y, degree):
    """Leave-one-out MSE by n refits: monomials on the full data's box (the same space as
    the package's Legendre products), numpy's lstsq on the other n - 1 points."""
    t = (2 * x - (x.min() + x.max())) / (x.max() - x.min())
    phi = np.vander(t, degree + 1)
    errors = []
    for i in range(len(x)):
        rest = np.arange(len(x)) != i
        coef = np.linalg.lstsq(phi[rest], y[rest], rcond=None)[0]
        errors.append(y[i] - phi[i] @ coef)
    return float(np.mean(np.square(errors)))


def _loo_linear_interpolation_1d(x, y, b):
    """Leave-one-out MSE of linear interpolation through b + 2 uniform knots on the data's
    range, each knot the value of the nearest remaining point (np.interp)."""
    knots = np.linspace(x.min(), x.max(), b + 2)
    errors = []
    for i in range(len(x)):
        rest = np.flatnonzero(np.arange(len(x)) != i)
        nearest = rest[np.argmin(np.abs(x[rest][None, :] - knots[:, None]), axis=1)]
        errors.append(y[i] - np.interp(x[i], knots, y[nearest]))
    return float(np.mean(np.square(errors)))


@pytest.mark.slow  # about 6 s on 2 cores
def test_press_of_least_squares_equals_n_refits(x64):
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(-1.0, 2.0, 30))
    y = np.exp(x) * np.sin(3 * x) + 0.05 * rng.normal(size=x.size)
    table = np.asarray(B.fitness_table(x[:, None], y, fitness="press", max_gene=8))
    for degree in (0, 1, 3, 6, 8):
        np.testing.assert_allclose(table[_index(0, degree)], _loo_polynomial_1d(x, y, degree),
                                   rtol=1e-8)


@pytest.mark.slow  # about 8 s on 2 cores
def test_press_of_interpolation_equals_n_refits(x64):
    rng = np.random.default_rng(1)
    x = rng.uniform(0.0, 4.0, 40)
    y = np.cos(2 * x) + 0.1 * x
    table = np.asarray(B.fitness_table(x[:, None], y, fitness="press", max_gene=12))
    for b in (0, 3, 7, 12):
        np.testing.assert_allclose(table[_index(2, b)], _loo_linear_interpolation_1d(x, y, b),
                                   rtol=1e-10)


@pytest.mark.slow  # about 38 s on 2 cores
def test_the_plan_gives_the_compiled_tables(x64):
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (80, 2))
    ys = np.stack([np.sin(2 * x[:, 0] + a) + x[:, 1] ** 2 for a in range(4)])
    for kind in ("press", "policy"):
        options = dict(max_gene=6, fitness=kind, n_actions=4)
        want = np.asarray(B.fitness_tables(x, ys, **options))
        got = np.asarray(B.FitnessPlan(x, **options).tables(ys))
        assert np.array_equal(np.isfinite(want), np.isfinite(got))
        finite = np.isfinite(want)
        np.testing.assert_allclose(got[finite], want[finite], rtol=1e-6, atol=1e-12)


def _loo_min_norm(phi, y):
    """Leave-one-out MSE by n refits of the minimum-norm least-squares fit (numpy's lstsq on
    the other n - 1 rows of the design ``phi``), for a design as wide as the data or wider."""
    errors = []
    for i in range(len(y)):
        rest = np.arange(len(y)) != i
        coef = np.linalg.lstsq(phi[rest], y[rest], rcond=None)[0]
        errors.append(y[i] - phi[i] @ coef)
    return float(np.mean(np.square(errors)))


@pytest.mark.slow  # about 30 s on 2 cores
def test_interpolants_are_judged_by_their_left_out_points(x64):
    """As many unknowns as points: exact on the data (Eq. 4.8 would call them perfect), so
    their fitness is the minimum-norm fit's error on each point refitted without it (n numpy
    refits), never 0; and the issue's poor interpolant loses to a fit that generalizes."""
    rng = np.random.default_rng(3)
    x = np.sort(rng.uniform(-1, 1, 12))
    y = np.sin(2 * x) + 0.01 * rng.normal(size=12)
    press = np.asarray(B.fitness_table(x[:, None], y, fitness="press"))
    mse = np.asarray(B.fitness_table(x[:, None], y, fitness="mse"))
    plan = np.asarray(B.FitnessPlan(x[:, None], fitness="press").tables(y[None, :]))[0]
    box = B._box_of(x[:, None])
    checked = 0
    for index in range(128):
        if index // 16 in (2, 3) or not np.isfinite(mse[index]) or mse[index] > 1e-20:
            continue
        phi = np.asarray(B._design_of(index, box.lo, box.hi, x[:, None]), np.float64)
        if np.linalg.matrix_rank(phi) < len(x):
            continue
        want = _loo_min_norm(phi, y)
        np.testing.assert_allclose(press[index], want, rtol=1e-6)
        np.testing.assert_allclose(plan[index], want, rtol=1e-6)
        assert press[index] > 1e-6  # left out, the noise and the wiggles show
        checked += 1
    assert checked >= 10
    best = int(np.argmin(press))
    assert B.n_basis(best, 1) < len(x)  # here a smaller fit predicts the left-out points best


@pytest.mark.slow  # about 7 s on 2 cores
def test_policy_fitness_counts_the_greedy_actions_kept(x64):
    """A reference in numpy: one shared degree-1 polynomial for four action tables; the
    fraction of points whose argmax differs from the table's, fitted and left out."""
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, (60, 2))
    ys = np.stack([np.sin(3 * x[:, 0] + a) * np.cos(2 * x[:, 1]) for a in range(4)])
    table = np.asarray(B.fitness_tables(x, ys, fitness="policy", n_actions=4, max_gene=3))
    assert table.shape == (1, 128)
    lo, hi = x.min(axis=0), x.max(axis=0)
    t = (2 * x - (lo + hi)) / (hi - lo)
    phi = np.column_stack([np.ones(60), t])
    hat = phi @ np.linalg.pinv(phi)
    fitted = ys @ hat.T
    left_out = ys - (ys - fitted) / (1 - np.diag(hat))[None, :]
    target = ys.argmax(axis=0)
    want = 1 - 0.5 * (np.mean(fitted.argmax(axis=0) == target)
                      + np.mean(left_out.argmax(axis=0) == target))
    np.testing.assert_allclose(table[0, _index(0, 1)], want, rtol=1e-12)


def test_parsimony_takes_the_smallest_genome_within_the_tolerance():
    raw = np.full(128, np.inf)
    raw[_index(0, 9)] = 1.00  # 55 terms in 2-D: the best
    raw[_index(0, 5)] = 1.04  # 21 terms, within 5 %
    raw[_index(0, 3)] = 1.20  # 10 terms, outside
    chosen = np.asarray(B.penalise(raw, 2, parsimony=0.05))
    assert int(np.argmin(chosen)) == _index(0, 5)
    assert int(np.argmin(np.asarray(B.penalise(raw, 2)))) == _index(0, 9)
    assert chosen[_index(0, 3)] == 1.20  # outside the band, unchanged


def test_parsimony_after_the_ga_does_not_depend_on_what_the_ga_met():
    """Whatever member of the band the GA found, the choice is the band's smallest genome (a
    plain search here: the fewest stored numbers, then the lower fitness); outside the band
    nothing changes, and without parsimony the GA's genome stands."""
    rng = np.random.default_rng(5)
    raw = np.where(rng.random((6, 128)) < 0.7, rng.uniform(1.0, 3.0, (6, 128)), np.inf)
    found = np.array([int(np.nanargmin(np.where(np.isfinite(r), r, np.nan))) for r in raw])
    found[1] = int(np.flatnonzero(np.isfinite(raw[1]))[0])  # a GA that stopped short
    params = np.array([B.n_parameters(g, 3) for g in range(128)])
    got = B.parsimonious(raw, found, 3, parsimony=0.1)
    for row in range(6):
        band = [g for g in range(128) if raw[row, g] <= 1.1 * raw[row, found[row]]]
        want = min(band, key=lambda g: (params[g], raw[row, g], g))
        assert got[row] == want
        assert params[got[row]] <= params[found[row]]
    assert np.array_equal(B.parsimonious(raw, found, 3), found)


# ------------------------------------------------------------------------------ held out


def _functions(ndim):
    return {
        "product of sines": lambda p: np.prod(np.sin(1.5 * p + 0.3), axis=1),
        "Gaussian bump": lambda p: np.exp(-np.sum((p - 0.2) ** 2, axis=1) / 0.3),
        "Rosenbrock": lambda p: np.sum(100 * (p[:, 1:] - p[:, :-1] ** 2) ** 2
                                       + (1 - p[:, :-1]) ** 2, axis=1) if ndim > 1
        else (1 - p[:, 0]) ** 2,
        "quadratic": lambda p: 2 * np.sum(p**2, axis=1) + p[:, 0] - 3,
    }


def _held_out_check(ndim, n, max_gene, seed=0):
    """For every function, with and without noise: the default choice's MSE on fresh points
    against the best over every feasible genome (each fitted, in one batch of data sets)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, ndim))
    fresh = rng.uniform(-0.95, 0.95, (2000, ndim))
    names, ys, truth = [], [], []
    for name, f in _functions(ndim).items():
        clean = f(x)
        scale = np.std(clean)
        for noise in (0.0, 0.01):
            names.append(f"{name}, noise {noise}")
            ys.append(clean + noise * scale * rng.normal(size=n))
            truth.append(f(fresh))
    ys, truth = np.stack(ys), np.stack(truth)
    feasible = B.feasible_mask(n, ndim, max_gene=max_gene)
    fresh_mse = np.full((len(names), 128), np.inf)
    for index in np.flatnonzero(feasible):
        fit, _ = B.fit_many(x, ys, int(index))
        fresh_mse[:, index] = np.mean((np.asarray(fit.predict(fresh)) - truth) ** 2, axis=1)
    best = fresh_mse.min(axis=1)
    out = []
    for row, name in enumerate(names):
        chosen = approximation.fit(x, ys[row], max_gene=max_gene)
        index = B.parse_genome(chosen.genome)
        out.append((name, chosen.describe(), fresh_mse[row, index], best[row],
                    B.n_basis(index, ndim) >= n, 1e-9 * np.var(truth[row])))
    return out


def _assert_generalizes(rows):
    """Every case at once: the default's MSE on fresh points within 10x of the best (plus a
    floor: noiseless data fitted to round-off by several genomes, 1e-9 of the function's
    variance, far below any error that matters). A design as wide as the data may be chosen
    only where it predicts fresh points that well (an interpolant poor off the data fails)."""
    poor = [f"{name}: {what}{' (an interpolant)' if wide else ''} {chosen:.3g} vs best {best:.3g}"
            for name, what, chosen, best, wide, floor in rows if chosen > 10 * best + floor]
    assert not poor, "; ".join(poor)


def _total_degree_columns(t, order, trigonometric):
    """Plain numpy columns of the 2-D polynomial (Legendre) or trigonometric family of total
    degree (order) ``order``: the same spaces as the package's, built independently."""
    out = []
    for i in range(order + 1):
        for j in range(order + 1 - i):
            if trigonometric:
                gx = [np.ones_like(t[:, 0])] if i == 0 else [np.cos(i * np.pi * t[:, 0]),
                                                             np.sin(i * np.pi * t[:, 0])]
                gy = [np.ones_like(t[:, 1])] if j == 0 else [np.cos(j * np.pi * t[:, 1]),
                                                             np.sin(j * np.pi * t[:, 1])]
                out.extend(a * b for a in gx for b in gy)
            else:
                out.append(np.polynomial.legendre.legval(t[:, 0], np.eye(order + 1)[i])
                           * np.polynomial.legendre.legval(t[:, 1], np.eye(order + 1)[j]))
    return np.column_stack(out)


@pytest.mark.slow  # about 26 s on 2 cores
def test_the_default_generalizes_in_2d(x64):
    """The issue's example and three more functions, with and without noise, 200 points: the
    default choice against every polynomial and trigonometric genome fitted in plain numpy
    (the full search over all 128 genomes is the slow test below)."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (200, 2))
    fresh = rng.uniform(-0.95, 0.95, (2000, 2))
    lo, hi = x.min(axis=0), x.max(axis=0)
    t, t_fresh = (2 * x - (lo + hi)) / (hi - lo), (2 * fresh - (lo + hi)) / (hi - lo)
    functions = {"sin(2 x) + y^2": lambda p: np.sin(2 * p[:, 0]) + p[:, 1] ** 2,
                 **_functions(2)}
    rows = []
    for name, f in functions.items():
        # the example with and without noise, the others noiseless (the slow test
        # below has every function both ways)
        for noise in (0.0, 0.01) if name.startswith("sin") else (0.0,):
            y = f(x) + noise * np.std(f(x)) * rng.normal(size=200)
            best = np.inf
            for trigonometric in (False, True):
                for order in range(16):
                    phi = _total_degree_columns(t, order, trigonometric)
                    if phi.shape[1] >= 200:
                        break
                    coef = np.linalg.lstsq(phi, y, rcond=None)[0]
                    pred = _total_degree_columns(t_fresh, order, trigonometric) @ coef
                    best = min(best, np.mean((pred - f(fresh)) ** 2))
            chosen = approximation.fit(x, y)
            error = np.mean((chosen.predict(fresh) - f(fresh)) ** 2)
            wide = B.n_basis(B.parse_genome(chosen.genome), 2) >= 200
            rows.append((f"{name}, noise {noise}", chosen.describe(), error, best, wide,
                         1e-9 * np.var(f(fresh))))
    _assert_generalizes(rows)


@pytest.mark.slow
@pytest.mark.long  # about 10 minutes: every genome fitted on 1-4-D data sets of 50-2,000 points
@pytest.mark.parametrize("ndim,n,max_gene", [
    (1, 50, 15), (1, 2000, 15), (2, 600, 15), (3, 400, 8), (4, 800, 6)])
def test_the_default_generalizes_in_1_to_4_dimensions(x64, ndim, n, max_gene):
    _assert_generalizes(_held_out_check(ndim, n, max_gene))


@pytest.mark.slow  # about 30 s on 2 cores
def test_eq_4_8_picks_an_interpolant_that_is_poor_off_the_data(x64):
    """The check above can fail: the dissertation's fitness loses it on the same data."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (200, 2))
    y = np.sin(2 * x[:, 0]) + x[:, 1] ** 2
    fresh = rng.uniform(-1, 1, (2000, 2))
    truth = np.sin(2 * fresh[:, 0]) + fresh[:, 1] ** 2
    old = approximation.fit(x, y, fitness="mse", parsimony=0.0)
    new = approximation.fit(x, y)
    old_error = np.mean((old.predict(fresh) - truth) ** 2)
    new_error = np.mean((new.predict(fresh) - truth) ** 2)
    assert B.n_basis(B.parse_genome(old.genome), 2) > 200 and old_error > 1.0
    assert new_error < 1e-12 and np.isfinite(new.held_out_mse)
    assert new.training_mse <= new.held_out_mse


# ------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize("ga,key", [
    ({"fitness": "r2"}, "ga.fitness"),
    ({"parsimony": -0.1}, "ga.parsimony"),
    ({"size_penalty": -1.0}, "ga.size_penalty"),
    ({"fallback_tolerance": 2.0}, "ga.fallback_tolerance"),
    ({"data": "everything"}, "ga.data"),
])
def test_bad_ga_keys_are_refused_by_name(ga, key):
    with pytest.raises(config_module.ConfigError, match=key.replace(".", r"\.")) as error:
        config_module.from_dict({"problem": {"name": "thermal"}, "ga": ga})
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("flags,words", [
    (["--parsimony", "-1"], "parsimony"),
    (["--size-penalty", "-0.5"], "size_penalty"),
])
def test_mgap_fit_refuses_bad_options_in_one_line(tmp_path, capsys, flags, words):
    from mgap_jax import cli

    data = tmp_path / "d.csv"
    data.write_text("\n".join(f"{v},{v * v}" for v in np.linspace(0, 1, 20)))
    assert cli.main(["fit", str(data), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mgap: error: ") and words in err and "\n" not in err


def test_mgap_fit_refuses_an_unknown_fitness(tmp_path, capsys):
    from mgap_jax import cli

    data = tmp_path / "d.csv"
    data.write_text("0,0\n1,1\n2,4\n")
    with pytest.raises(SystemExit) as stop:
        cli.main(["fit", str(data), "--fitness", "r2"])
    assert stop.value.code == 2
    assert "--fitness" in capsys.readouterr().err
