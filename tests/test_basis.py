"""Tests of the basis families (SPEC 4, Table II) against independent facts."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from mgap_jax.core import basis as B


def _index(family, b):
    return family * 16 + b


# ------------------------------------------------------------------------------ genomes


def test_genome_numbering_and_words():
    assert B.genome_bits(_index(3, 9)) == "0111001"
    assert B.parse_genome("0111001") == 57
    assert B.genome_bits(0) == "0000000" and B.genome_bits(127) == "1111111"
    assert B.describe(57, 2) == "cubic spline interpolation, 11 knots per axis (121)"
    assert B.describe(2, 2) == "polynomial of total degree 2 (6 terms)"
    assert B.n_basis(2, 2) == 6  # 2 variables, degree 2: 6 terms
    assert B.n_basis(_index(0, 4), 3) == math.comb(7, 3)
    assert B.n_basis(_index(1, 15), 2) == 481
    assert B.n_basis(_index(6, 15), 2) == 289
    assert B.n_parameters(_index(6, 15), 2) == 289 + 4  # weights and the bounding box
    assert B.n_parameters(_index(0, 2), 2) == 6 + 4
    with pytest.raises(ValueError, match="genome index"):
        B.genome_bits(128)


def test_trig_count_matches_enumeration():
    for ndim, b in [(1, 4), (2, 3), (3, 2)]:
        count = 0
        for k in itertools.product(range(b + 1), repeat=ndim):
            if sum(k) <= b:
                count += 2 ** sum(1 for ka in k if ka)
        assert B.n_basis(_index(1, b), ndim) == count


# ------------------------------------------------------------------------------ reproduction


def test_polynomial_reproduces_polynomials(x64):
    rng = np.random.default_rng(1)
    x = rng.uniform(-3.0, 5.0, 30)
    y = np.polyval(rng.normal(size=6), x)  # degree 5
    f = B.fit(x[:, None], y, _index(0, 5))
    assert float(f.mse) < 1e-20 * np.mean(y**2)
    xn = np.linspace(-3, 5, 17)[:, None]
    np.testing.assert_allclose(
        f.predict(xn), np.polyval(np.polyfit(x, y, 5), xn[:, 0]), rtol=1e-9, atol=1e-9
    )
    x2 = rng.uniform([-1.0, 2.0], [3.0, 7.0], (40, 2))
    y2 = 1 + x2[:, 0] * x2[:, 1] ** 2 - 2 * x2[:, 0] ** 3 + x2[:, 1]
    f2 = B.fit(x2, y2, _index(0, 3))
    assert float(f2.mse) < 1e-20 * np.mean(y2**2)


def test_trigonometric_reproduces_trig_polynomial(x64):
    rng = np.random.default_rng(2)
    x = np.vstack([rng.uniform(-1, 1, (60, 2)), [[-1, -1], [1, 1]]])
    y = (
        1
        + np.cos(np.pi * x[:, 0]) * np.sin(2 * np.pi * x[:, 1])
        + 0.5 * np.sin(3 * np.pi * x[:, 0])
    )
    f = B.fit(x, y, _index(1, 3))
    assert float(f.mse) < 1e-24
    assert float(B.fit(x, y, _index(1, 2)).mse) > 1e-3  # order 2 does not span it


def test_linear_interpolation_reproduces_multilinear(x64):
    rng = np.random.default_rng(3)
    b = 3
    g0, g1 = np.linspace(0, 2, b + 2), np.linspace(1, 4, b + 2)
    knots = np.array(list(itertools.product(g0, g1)))
    x = np.vstack([knots, rng.uniform([0, 1], [2, 4], (50, 2))])

    def f(p):
        return 1 + 2 * p[:, 0] - p[:, 1] + 0.5 * p[:, 0] * p[:, 1]

    fit = B.fit(x, f(x), _index(2, b))
    assert float(fit.mse) < 1e-26
    xn = rng.uniform([0, 1], [2, 4], (30, 2))
    np.testing.assert_allclose(fit.predict(xn), f(xn), rtol=1e-12, atol=1e-12)


def test_spline_reproduces_natural_spline(x64):
    rng = np.random.default_rng(4)
    b = 4
    knots = np.linspace(0.0, 5.0, b + 2)
    values = rng.normal(size=b + 2)
    cs = CubicSpline(knots, values, bc_type="natural")  # independent reference
    x = np.concatenate([knots, rng.uniform(0, 5, 40)])
    fit = B.fit(x[:, None], cs(x), _index(3, b))
    assert float(fit.mse) < 1e-26
    xn = np.linspace(0, 5, 23)
    np.testing.assert_allclose(fit.predict(xn[:, None]), cs(xn), atol=1e-12)
    # 2-D tensor product: spline along axis 0, then along axis 1
    g0, g1 = np.linspace(-1, 1, b + 2), np.linspace(0, 3, b + 2)
    v = rng.normal(size=(b + 2, b + 2))

    def tensor(p):
        along0 = CubicSpline(g0, v, axis=0, bc_type="natural")(p[:, 0])  # (n, K1)
        return np.array(
            [
                CubicSpline(g1, row, bc_type="natural")(q)
                for row, q in zip(along0, p[:, 1], strict=True)
            ]
        )

    grid = np.array(list(itertools.product(g0, g1)))
    x2 = np.vstack([grid, rng.uniform([-1, 0], [1, 3], (30, 2))])
    fit2 = B.fit(x2, tensor(x2), _index(3, b))
    assert float(fit2.mse) < 1e-26
    xn2 = rng.uniform([-1, 0], [1, 3], (20, 2))
    np.testing.assert_allclose(fit2.predict(xn2), tensor(xn2), atol=1e-12)


@pytest.mark.parametrize("family", [4, 5, 6, 7])
def test_rbf_interpolates_with_as_many_centres_as_points(x64, family):
    rng = np.random.default_rng(5)
    x = rng.uniform([0, -2], [3, 1], (16, 2))  # b = 2: 16 centres
    y = np.sin(x[:, 0]) + x[:, 1] ** 2
    fit = B.fit(x, y, _index(family, 2))
    assert float(fit.mse) < 1e-18 * np.mean(y**2)
    np.testing.assert_allclose(fit.predict(x), y, atol=1e-7)


# ------------------------------------------------------------------------------ numpy reference


def _np_design(family, b, x):
    lo, hi = x.min(0), x.max(0)
    ext = hi - lo
    t = (2 * x - (lo + hi)) / np.where(ext > 0, ext, 1)
    n, ndim = x.shape
    if family == 0:  # monomials span the same space as Legendre products
        cols = [
            np.prod(t ** np.array(k), axis=1)
            for k in itertools.product(range(b + 1), repeat=ndim)
            if sum(k) <= b
        ]
        return np.stack(cols, 1)
    if family == 1:

        def g(k, kind, th):
            return np.ones_like(th) if k == 0 else (np.cos if kind else np.sin)(k * th)

        cols = []
        for k in itertools.product(range(b + 1), repeat=ndim):
            if sum(k) > b:
                continue
            for kinds in itertools.product(*[(0,) if ka == 0 else (0, 1) for ka in k]):
                cols.append(
                    np.prod([g(k[a], kinds[a], np.pi * t[:, a]) for a in range(ndim)], axis=0)
                )
        return np.stack(cols, 1)
    axes = [lo[a] + ext[a] * np.linspace(0, 1, b + 2) for a in range(ndim)]
    centres = np.array(list(itertools.product(*axes[::-1])))[:, ::-1]
    w = 2 / np.linalg.norm(ext)
    wr = w * np.linalg.norm(x[:, None, :] - centres[None], axis=2)
    return {4: -wr, 5: wr**3, 6: np.exp(-(wr**2) / 0.25), 7: np.sqrt(wr**2 + 0.25)}[family]


def test_fitness_table_matches_numpy_lstsq(x64):
    rng = np.random.default_rng(6)
    x = rng.uniform([-2, 0], [1, 5], (50, 2))
    y = np.cos(x[:, 0] * 2) * x[:, 1] + rng.normal(0, 0.1, 50)
    table = np.asarray(B.fitness_table(x, y, max_gene=5, fitness="mse"))
    for family in (0, 1, 4, 5, 6, 7):
        for b in range(6):
            phi = _np_design(family, b, x)
            coef = np.linalg.lstsq(phi, y, rcond=None)[0]
            ref = np.mean((y - phi @ coef) ** 2)
            np.testing.assert_allclose(
                table[_index(family, b)],
                ref,
                rtol=1e-6,
                atol=1e-12 * np.mean(y**2),
                err_msg=f"{family} {b}",
            )
    assert np.all(np.isinf(table.reshape(8, 16)[:, 6:]))


@pytest.mark.slow  # about 2.5 s here (2 cores)
def test_nested_families_on_rank_deficient_grid_data_match_numpy_lstsq(x64):
    """Polynomial and trigonometric fits on an 11 x 11 grid (high orders alias on 11 distinct
    values per axis, so the design matrices are rank deficient): every size that the nested
    QR serves agrees with numpy's truncated least squares."""
    axis = np.linspace(-1.0, 2.0, 11)
    x = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    y = np.exp(-x[:, 0] ** 2) * np.sin(2 * x[:, 1])
    table = np.asarray(B.fitness_table(x, y, fitness="mse"))
    for family in (0, 1):
        for b in range(16):
            if B.n_basis(_index(family, b), 2) > len(x):
                continue
            phi = _np_design(family, b, x)
            ref = np.mean((y - phi @ np.linalg.lstsq(phi, y, rcond=None)[0]) ** 2)
            np.testing.assert_allclose(table[_index(family, b)], ref, rtol=1e-6,
                                       atol=1e-13 * np.mean(y**2), err_msg=f"{family} {b}")


@pytest.mark.slow  # about 15 s on 2 cores
def test_fitness_plan_matches_numpy_lstsq(x64):
    """The plan's projections (bases factorised once, then one product per batch) against
    numpy's truncated least squares: an 11 x 11 grid (nested families rank deficient at high
    orders, RBFs with up to 289 centres for 121 points) and several data sets at once."""
    axis = np.linspace(-1.0, 2.0, 11)
    x = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    rng = np.random.default_rng(3)
    ys = np.stack([np.exp(-x[:, 0] ** 2) * np.sin(2 * x[:, 1]),
                   x[:, 0] * x[:, 1] + rng.normal(0, 0.05, len(x))])
    plan = B.FitnessPlan(x, max_gene=15, fitness="mse")
    table = np.asarray(plan.tables(ys))
    again = np.asarray(plan.tables(2.0 * ys))  # the same bases serve every batch
    np.testing.assert_allclose(again, 4.0 * table, rtol=1e-9, atol=1e-15)
    for family in (0, 1, 4, 5, 6, 7):
        for b in range(16):
            phi = _np_design(family, b, x)
            for d, y in enumerate(ys):
                ref = np.mean((y - phi @ np.linalg.lstsq(phi, y, rcond=None)[0]) ** 2)
                # near numpy's cut-off (wide Gaussian and multiquadric designs) the two SVDs
                # may keep a different singular value: differences of 1e-9 of the data's power
                np.testing.assert_allclose(table[d, _index(family, b)], ref, rtol=1e-6,
                                           atol=1e-8 * np.mean(y**2),
                                           err_msg=f"{family} {b} {d}")
    one_shot = np.asarray(B.fitness_tables(x, ys, fitness="mse"))
    interpolation = [_index(f, b) for f in (2, 3) for b in range(16)]
    np.testing.assert_array_equal(table[:, interpolation], one_shot[:, interpolation])


@pytest.mark.slow  # about 8 s on 2 cores
def test_fitness_plan_float32_agrees_with_fitness_tables():
    """float32 data on a 3-D grid with wide RBF designs (more centres than points, some of
    full rank and some not at float32's cut-off), caps and a size penalty: the same table as
    the one-shot path to its round-off, the same infinite entries, the same best genome."""
    axes = [np.linspace(0.0, 1.0, 6), np.linspace(0.0, 2.0, 5), np.linspace(0.0, 1.0, 4)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)
    rng = np.random.default_rng(4)
    ys = (np.sin(2 * x[:, 0] + x[:, 1])[None] * rng.uniform(0.5, 2.0, (5, 1))
          + rng.normal(0, 0.01, (5, len(x)))).astype(np.float32)
    options = dict(max_gene=6, max_basis=200, size_penalty=1e-6, fitness="mse")
    plan = B.FitnessPlan.build(x, **options)
    assert plan is not None and plan.nbytes > 0
    got = np.asarray(plan.tables(ys))
    want = np.asarray(B.fitness_tables(x, ys, **options))
    assert got.dtype == want.dtype == np.float32
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    finite = np.isfinite(want)
    scale = np.mean(ys.astype(np.float64) ** 2, axis=1, keepdims=True) * np.ones_like(want)
    error = np.abs(got[finite].astype(np.float64) - want[finite])
    assert np.all(error <= 2e-3 * np.abs(want[finite]) + 1e-5 * scale[finite]), error.max()
    np.testing.assert_array_equal(got.argmin(axis=1), want.argmin(axis=1))
    assert B.FitnessPlan.build(x, max_gene=6, max_bytes=1000) is None  # over the budget


@pytest.mark.parametrize("index", [_index(0, 4), _index(1, 3), _index(3, 5), _index(6, 4)])
def test_fit_many_equals_one_fit_per_data_set(x64, index):
    rng = np.random.default_rng(13)
    x = rng.uniform(0, 1, (80, 2))
    ys = np.stack([np.sin(3 * x[:, 0] + k) * x[:, 1] for k in range(3)])
    many, fitted = B.fit_many(x, ys, index)
    points = rng.uniform(0, 1, (9, 2))
    predicted = np.asarray(many.predict(points))
    assert predicted.shape == (3, 9)
    for d in range(3):
        one = B.fit(x, ys[d], index)
        np.testing.assert_allclose(np.asarray(many.coef[d]), np.asarray(one.coef), atol=1e-9)
        np.testing.assert_allclose(predicted[d], one.predict(points), atol=1e-9)
        np.testing.assert_allclose(np.asarray(fitted[d]), one.predict(x), atol=1e-9)
        np.testing.assert_allclose(float(many.mse[d]), float(one.mse), rtol=1e-9)


def test_underdetermined_fit_is_minimum_norm(x64):
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 1, (12, 2))
    y = rng.normal(size=12)
    for family in (4, 7):
        fit = B.fit(x, y, _index(family, 3))  # 25 centres on 12 points
        phi = _np_design(family, 3, x)
        np.testing.assert_allclose(fit.coef, np.linalg.pinv(phi) @ y, rtol=1e-6, atol=1e-8)
        assert float(fit.mse) < 1e-20


# ------------------------------------------------------------------------------ Ch. IV


def test_chapter_iv_quadratic(x64):
    x = np.linspace(0, 10, 101)
    y = 2 * x**2 + x - 3
    table = np.asarray(B.fitness_table(x[:, None], y, fitness="mse"))
    assert table.dtype == np.float64
    assert table.min() < 1e-18
    assert table[B.parse_genome("0000010")] < 1e-18
    assert table[B.parse_genome("0000001")] > 1.0


@pytest.mark.slow  # about 7 s on 2 cores
def test_chapter_iv_rosenbrock(x64):
    g = np.linspace(-2, 2, 41)
    p = np.array(list(itertools.product(g, g)))
    z = (1 - p[:, 0]) ** 2 + 100 * (p[:, 1] - p[:, 0] ** 2) ** 2
    tables = np.asarray(B.fitness_tables(p, np.stack([z, 2 * z]), fitness="mse"))
    assert tables.shape == (2, 128)
    assert tables[0].min() < 1e-16
    assert tables[0][B.parse_genome("0000100")] < 1e-16
    assert tables[0][B.parse_genome("0000011")] > 1.0
    np.testing.assert_allclose(tables[1], 4 * tables[0], rtol=1e-6, atol=1e-15)
    assert np.all(np.isfinite(tables))


# ------------------------------------------------------------------------------ caps and options


@pytest.mark.slow  # about 5 s here (2 cores)
def test_caps_give_inf_not_errors():
    rng = np.random.default_rng(8)
    x = rng.uniform(0, 1, (12, 2)).astype(np.float32)
    y = (x[:, 0] + x[:, 1] ** 2).astype(np.float32)
    table = np.asarray(B.fitness_table(x, y, max_gene=4, max_basis=20, fitness="mse"))
    assert table.dtype == np.float32
    for g in range(128):
        over = g % 16 > 4 or B.n_basis(g, 2) > 20
        assert np.isinf(table[g]) == over, g
    strict = np.asarray(
        B.fitness_table(x, y, max_gene=4, max_basis=20, allow_underdetermined=False,
                         fitness="mse")
    )
    for g in range(128):
        ls = g // 16 not in (2, 3)
        if np.isfinite(table[g]):
            assert np.isinf(strict[g]) == (ls and B.n_basis(g, 2) > 12), g
    penal = np.asarray(B.fitness_table(x, y, max_gene=4, max_basis=20, size_penalty=1e-3,
                                           fitness="mse"))
    params = np.array([B.n_parameters(g, 2) for g in range(128)])
    fin = np.isfinite(table)
    np.testing.assert_allclose(penal[fin] - table[fin], 1e-3 * params[fin], rtol=1e-3)


@pytest.mark.slow  # about 4 s here (2 cores)
def test_large_genomes_capped_without_building():
    rng = np.random.default_rng(9)
    x = rng.uniform(0, 1, (40, 4)).astype(np.float32)
    y = np.sin(x).sum(1).astype(np.float32)
    table = np.asarray(B.fitness_table(x, y, max_basis=300, fitness="mse"))  # 17^4 never built
    mask = B.feasible_mask(40, 4, max_basis=300)
    assert np.array_equal(np.isfinite(table), mask)
    assert np.isinf(table[_index(6, 15)])


@pytest.mark.slow  # about 7 s on 2 cores
def test_zero_extent_axis_gives_no_nan():
    rng = np.random.default_rng(10)
    x = np.c_[rng.uniform(0, 1, 30), np.full(30, 2.5)].astype(np.float32)
    y = x[:, 0] ** 2
    table = np.asarray(B.fitness_table(x, y, max_gene=3))
    assert not np.any(np.isnan(table))
    assert np.isfinite(table.reshape(8, 16)[:, :4]).all()


def test_bad_input_errors_name_the_cause():
    x = np.random.default_rng(11).uniform(size=(10, 2))
    y = x.sum(1)
    with pytest.raises(ValueError, match="NaN"):
        B.fitness_table(np.where(x > 0.9, np.nan, x), y)
    with pytest.raises(ValueError, match="infinite"):
        B.fitness_table(x, np.where(y > 1, np.inf, y))
    with pytest.raises(ValueError, match="mismatched"):
        B.fitness_table(x, y[:-1])
    with pytest.raises(ValueError, match="too few"):
        B.fitness_table(x[:1], y[:1])
    with pytest.raises(ValueError, match=r"shape \(n,\)"):
        B.fitness_table(x, np.stack([y, y]))
    with pytest.raises(ValueError, match=r"\(D, n\)"):
        B.fitness_tables(x, y)
    with pytest.raises(ValueError, match="genome index"):
        B.fit(x, y, 200)
    with pytest.raises(ValueError, match="points must have shape"):
        B.fit(x, y, 3).predict(np.zeros((4, 3)))
