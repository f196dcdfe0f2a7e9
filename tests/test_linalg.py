"""Tests of envs/linalg.py (the panel methods' XLA linear algebra) against NumPy: arctan2 over a
dense grid and its edges, the Gauss-Jordan inverse against numpy.linalg.inv, GMRES against
numpy.linalg.solve and the minimal-residual property of its Krylov space."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs import linalg

# --------------------------------------------------------------------------- atan2


def _grid_points() -> tuple[np.ndarray, np.ndarray]:
    """A dense grid over four decades and every quadrant, with the quadrant edges: the axes,
    the diagonals |y| = |x| (where the reduction switches), signed zeros and extreme ratios."""
    values = np.concatenate([np.linspace(-3.0, 3.0, 241), np.geomspace(1e-6, 1e3, 60),
                             -np.geomspace(1e-6, 1e3, 60), [0.0]])
    # signed zeros of y; a negative zero x is test_float32_atan2_signs_and_zeros's
    y, x = np.meshgrid(np.append(values, -0.0), values)
    y, x = y.ravel(), x.ravel()
    d = np.geomspace(1e-5, 1e4, 40)
    edges_y = np.concatenate([d, -d, d, -d, d, -d, np.zeros(40), np.zeros(40), d * 1e-7,
                              -d * 1e-7, [1e-30, -1e-30, 5.0, -5.0]])
    edges_x = np.concatenate([d, d, -d, -d, np.zeros(40), np.zeros(40), d, -d, -d, -d,
                              [-1.0, -1.0, 0.0, 0.0]])
    return np.concatenate([y, edges_y]), np.concatenate([x, edges_x])


@pytest.mark.parametrize("fused", [False, True])
@pytest.mark.parametrize("scale", [1.0, 2.0, -1.0 / (2.0 * math.pi)])
def test_float32_atan2_matches_numpy_over_a_dense_grid(scale, fused):
    y, x = _grid_points()
    y32, x32 = y.astype(np.float32), x.astype(np.float32)
    f = jax.jit(lambda a, b: linalg.atan2(a, b, scale=scale, fused=fused))
    got = np.asarray(f(jnp.asarray(y32), jnp.asarray(x32)), np.float64)
    want = scale * np.arctan2(y32.astype(np.float64), x32.astype(np.float64))
    assert got.dtype == np.float64 and np.all(np.isfinite(got))
    # float32 round-off of values up to pi |scale|: a few 1e-7 relative to the scale
    assert np.max(np.abs(got - want)) < 3e-7 * abs(scale)


def test_float32_atan2_signs_and_zeros():
    cases = [  # (y, x, atan2): the quadrant edges exactly
        (0.0, 1.0, 0.0), (-0.0, 1.0, -0.0), (0.0, -1.0, math.pi), (-0.0, -1.0, -math.pi),
        (1.0, 0.0, math.pi / 2), (-1.0, 0.0, -math.pi / 2), (0.0, 0.0, 0.0), (-0.0, 0.0, -0.0),
        (1.0, 1.0, math.pi / 4), (-1.0, -1.0, -3 * math.pi / 4), (3.0, -3.0, 3 * math.pi / 4),
    ]
    y = jnp.asarray([c[0] for c in cases], jnp.float32)
    x = jnp.asarray([c[1] for c in cases], jnp.float32)
    got = np.asarray(linalg.atan2(y, x))
    want = np.array([c[2] for c in cases], np.float32)
    np.testing.assert_allclose(got, want, rtol=0, atol=3e-7)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))  # the sign of zero kept
    # a negative zero x counts as a positive one (unlike numpy's atan2(+-0, -0) = +-pi): the
    # panel methods never form one where it matters
    assert float(linalg.atan2(jnp.float32(0.0), jnp.float32(-0.0))) == 0.0
    # the negative scale folds into the sign
    got = np.asarray(linalg.atan2(y, x, scale=-0.5))
    np.testing.assert_allclose(got, -0.5 * want, rtol=0, atol=2e-7)


def test_atan2_of_other_dtypes_is_numpys(x64):
    y, x = _grid_points()
    got = np.asarray(linalg.atan2(jnp.asarray(y), jnp.asarray(x), scale=-0.25, fused=True))
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, -0.25 * np.arctan2(y, x), rtol=1e-15, atol=1e-300)


def test_the_polynomial_alone_is_accurate_on_the_unit_interval():
    t = np.linspace(0.0, 1.0, 20001)
    p = np.polynomial.polynomial.polyval(t * t, np.asarray(linalg.ATAN_COEFFICIENTS)) * t
    assert np.max(np.abs(p - np.arctan(t))) < 1e-8


# --------------------------------------------------------------------------- inverse


def _conditioned(rng, batch: int, n: int, cond: float) -> np.ndarray:
    """Random matrices with singular values spread geometrically from 1 to 1/cond."""
    u, _ = np.linalg.qr(rng.standard_normal((batch, n, n)))
    v, _ = np.linalg.qr(rng.standard_normal((batch, n, n)))
    s = np.geomspace(1.0, 1.0 / cond, n)
    return np.einsum("bij,j,bkj->bik", u, s, v)


@pytest.mark.parametrize("cond", [10.0, 1e6])
def test_inverse_matches_numpy_batched(x64, cond):
    rng = np.random.default_rng(11)
    a = _conditioned(rng, 6, 24, cond)
    got = np.asarray(jax.jit(jax.vmap(linalg.inverse))(jnp.asarray(a)))
    want = np.linalg.inv(a)
    # the forward error of a stable inverse: a modest multiple of cond * eps
    error = np.max(np.abs(got - want), axis=(-2, -1)) / np.max(np.abs(want), axis=(-2, -1))
    assert np.all(error < 50 * cond * np.finfo(np.float64).eps)
    residual = np.einsum("bij,bjk->bik", got, a) - np.eye(24)
    assert np.max(np.abs(residual)) < 50 * cond * np.finfo(np.float64).eps


def test_inverse_needs_and_does_row_exchanges(x64):
    rng = np.random.default_rng(5)
    a = rng.standard_normal((3, 30, 30))
    a[0, 0, 0] = 0.0  # a zero leading entry: without an exchange the first step divides by 0
    a[1] = np.eye(30)[rng.permutation(30)]  # a permutation: its inverse, the transpose, exactly
    a[2] += 10 * np.eye(30)
    got = np.asarray(jax.vmap(linalg.inverse)(jnp.asarray(a)))
    np.testing.assert_allclose(got, np.linalg.inv(a), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(got[1], a[1].T)


def test_inverse_solves_like_numpy_solve_in_float32():
    rng = np.random.default_rng(2)
    a = (rng.standard_normal((4, 40, 40)) / np.sqrt(40) + 2.0 * np.eye(40)).astype(np.float32)
    b = rng.standard_normal((4, 40, 3)).astype(np.float32)
    inverse = np.asarray(jax.vmap(linalg.inverse)(jnp.asarray(a)), np.float64)
    want = np.linalg.solve(a.astype(np.float64), b.astype(np.float64))
    np.testing.assert_allclose(inverse @ b, want, rtol=0, atol=2e-5)


def test_inverse_has_no_lapack_call():
    a = jnp.eye(8)[None] * jnp.ones((3, 1, 1))
    assert "custom_call" not in jax.jit(jax.vmap(linalg.inverse)).lower(a).as_text()


# --------------------------------------------------------------------------- gmres


def _gmres(a, b, precondition=None, steps=40, tol=1e-12):
    return tuple(np.asarray(v) for v in jax.jit(
        lambda a, b: linalg.gmres(a, b, precondition, steps, tol))(jnp.asarray(a),
                                                                   jnp.asarray(b)))


def test_gmres_matches_numpy_solve(x64):
    rng = np.random.default_rng(3)
    n = 30
    a = np.eye(n) + 0.3 * rng.standard_normal((5, n, n)) / np.sqrt(n)
    b = rng.standard_normal((5, n))
    x, converged, taken = _gmres(a, b)
    want = np.linalg.solve(a, b[..., None])[..., 0]
    assert converged.all() and np.all(taken < 40) and np.all(taken > 1)
    np.testing.assert_allclose(x, want, rtol=0, atol=1e-10)
    residual = np.linalg.norm(b - np.einsum("cij,cj->ci", a, x), axis=-1)
    assert np.all(residual <= linalg.GMRES_CHECK * 1e-12 * np.linalg.norm(b, axis=-1))


def test_gmres_solves_k_distinct_eigenvalues_in_k_steps(x64):
    rng = np.random.default_rng(4)
    n = 20
    q = np.linalg.qr(rng.standard_normal((3, n, n)))[0]
    eigenvalues = np.array([1.0, 2.0, 5.0])[rng.integers(0, 3, n)]
    eigenvalues[:3] = (1.0, 2.0, 5.0)  # all three present
    a = np.einsum("cij,j,ckj->cik", q, eigenvalues, q)
    b = rng.standard_normal((3, n))
    x, converged, taken = _gmres(a, b, tol=1e-10)
    assert converged.all()
    np.testing.assert_array_equal(taken, 3)
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], atol=1e-10)


def test_gmres_with_the_exact_inverse_as_preconditioner_takes_one_step(x64):
    rng = np.random.default_rng(6)
    a = _conditioned(rng, 4, 25, 1e3)
    b = rng.standard_normal((4, 25))
    inverse = jnp.asarray(np.linalg.inv(a))
    x, converged, taken = _gmres(
        a, b, precondition=lambda v: jnp.einsum("cij,cj->ci", inverse, v), tol=1e-10)
    assert converged.all()
    np.testing.assert_array_equal(taken, 1)
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], atol=1e-9)


def test_gmres_minimises_the_residual_over_its_krylov_space(x64):
    # stopped after k steps, x is the least-squares solution over span{b, A b, ..., A^(k-1) b}
    rng = np.random.default_rng(8)
    n, k = 30, 4
    a = np.eye(n) + rng.standard_normal((3, n, n)) / np.sqrt(n)
    b = rng.standard_normal((3, n))
    x, converged, taken = _gmres(a, b, steps=k, tol=1e-14)
    assert not converged.any()  # far from solved in four steps
    np.testing.assert_array_equal(taken, k)
    for c in range(3):
        krylov = [b[c]]
        for _ in range(k - 1):
            krylov.append(a[c] @ krylov[-1])
        basis = np.stack(krylov, axis=1)
        y = np.linalg.lstsq(a[c] @ basis, b[c], rcond=None)[0]
        np.testing.assert_allclose(x[c], basis @ y, rtol=0, atol=1e-9)


def test_gmres_freezes_converged_systems_and_handles_a_zero_rhs(x64):
    rng = np.random.default_rng(9)
    n = 24
    easy = np.eye(n) + 1e-3 * rng.standard_normal((n, n))
    hard = np.eye(n) + 0.5 * rng.standard_normal((n, n)) / np.sqrt(n)
    a = np.stack([easy, hard, hard])
    b = rng.standard_normal((3, n))
    b[2] = 0.0
    x, converged, taken = _gmres(a, b, tol=1e-12)
    assert converged.all()
    assert taken[0] < taken[1] and taken[2] == 0
    np.testing.assert_array_equal(x[2], 0.0)
    np.testing.assert_allclose(x[:2], np.linalg.solve(a[:2], b[:2, :, None])[..., 0],
                               atol=1e-10)


@pytest.mark.slow  # about 2 s here (2 cores)
def test_gmres_tolerance_sets_the_steps_and_the_residual(x64):
    rng = np.random.default_rng(10)
    n = 40
    a = np.eye(n) + 0.6 * rng.standard_normal((4, n, n)) / np.sqrt(n)
    b = rng.standard_normal((4, n))
    norm = np.linalg.norm(b, axis=-1)
    results = {tol: _gmres(a, b, steps=n, tol=tol) for tol in (1e-3, 1e-11)}
    for tol, (x, converged, _) in results.items():
        residual = np.linalg.norm(b - np.einsum("cij,cj->ci", a, x), axis=-1)
        assert converged.all() and np.all(residual <= linalg.GMRES_CHECK * tol * norm)
    assert np.all(results[1e-3][2] < results[1e-11][2])
    # a tolerance it does not reach within its steps: every step taken, none reported solved
    _, converged, taken = _gmres(a, b, steps=n // 2, tol=1e-18)
    assert not converged.any() and np.all(taken == n // 2)


def test_gmres_in_float32():
    rng = np.random.default_rng(12)
    n = 30
    a = (np.eye(n) + 0.3 * rng.standard_normal((3, n, n)) / np.sqrt(n)).astype(np.float32)
    b = rng.standard_normal((3, n)).astype(np.float32)
    x, converged, _ = _gmres(a, b, tol=1e-6)
    assert x.dtype == np.float32 and converged.all()
    want = np.linalg.solve(a.astype(np.float64), b.astype(np.float64)[..., None])[..., 0]
    np.testing.assert_allclose(x, want, rtol=0, atol=2e-5)


def test_gmres_has_no_lapack_call():
    a, b = jnp.eye(6)[None] * jnp.ones((2, 1, 1)), jnp.ones((2, 6))
    lowered = jax.jit(lambda a, b: linalg.gmres(a, b, None, 5, 1e-6)).lower(a, b)
    assert "custom_call" not in lowered.as_text()
