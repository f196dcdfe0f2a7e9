"""Linear algebra in XLA operations only, shared by the panel methods :mod:`panel2d` and
:mod:`panel3d`.

Everything here is written with array operations and ``lax`` loops, without LAPACK custom calls
and without OpenBLAS, for two reasons the panel methods met:

* jaxlib's batched LAPACK factorisations on the CPU hand parts of their batch to XLA's intra-op
  thread pool and wait for them; two at once (programs running on several CPU devices, or two
  independent custom calls in one program) can hold every thread of the pool and wait for each
  other forever. A program without custom calls can run on every device at once
  (:mod:`batched`).
* The polynomial :func:`atan2` is about ten times faster than XLA's CPU ``atan2`` in float32,
  which took most of the panel methods' matrix builds.

Functions
---------
:func:`atan2`: ``scale * atan2(y, x)``, a polynomial in float32 (accurate to float32
round-off), ``jnp.arctan2`` in other dtypes. :func:`inverse`: the inverse of one ``(n, n)``
matrix by Gauss-Jordan elimination with partial pivoting (``jax.vmap`` it for a batch).
:func:`gmres`: a batch of systems ``a x = b`` by GMRES (no restarts), right-preconditioned,
each system frozen once it has converged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp

__all__ = [
    "ATAN_COEFFICIENTS",
    "GMRES_CHECK",
    "atan2",
    "gmres",
    "inverse",
]

#: ``atan(t) = t P(t^2)`` on ``[0, 1]``: the coefficients of ``P``, lowest first; a weighted
#: least-squares fit of our own (degree 9 in ``t^2``), whose approximation error is below 1e-9,
#: under float32 round-off (about 1e-7 for the evaluation).
ATAN_COEFFICIENTS = (
    9.9999998056e-01, -3.3333180390e-01, 1.9996437036e-01, -1.4247224487e-01, 1.0878018007e-01,
    -8.2137830370e-02, 5.5028442603e-02, -2.8491101110e-02, 9.5675092948e-03, -1.5093401410e-03,
)
#: The factor on GMRES's tolerance that a system's true residual must meet to count as solved
#: (:func:`gmres`): the rotated residual it stops on is an estimate, exact only to round-off.
GMRES_CHECK = 10.0


def atan2(y: jax.Array, x: jax.Array, scale: float = 1.0, fused: bool = False) -> jax.Array:
    """``scale * atan2(y, x)``, elementwise (``y``, ``x`` broadcast; radians).

    Differentiable (``jax.custom_jvp``): the derivative is the exact one, ``scale (x dy - y dx)
    / (x^2 + y^2)``, in every dtype (not the polynomial's), and 0 where ``x^2 + y^2`` is 0 (or
    underflows), where ``atan2`` has none: the panel methods evaluate it at such points (a
    panel at its own collocation point) and replace the value there, and a NaN derivative would
    poison the gradient through the untaken branch of that ``where``. The values are those of
    the function alone.

    float32: a polynomial after reduction to ``[0, 1]`` (:data:`ATAN_COEFFICIENTS`; about ten
    times faster than XLA's CPU ``atan2``, which dominated the panel methods' matrix builds, and
    as accurate to float32 round-off, a few 1e-7), with ``scale`` folded into its coefficients
    and the sign. The quadrants follow ``numpy.arctan2``, signed zeros of ``y`` included
    (``atan2(-0, -1) = -pi``); ``atan2(0, 0) = 0``. Other dtypes: ``jnp.arctan2`` (the
    polynomial's 1e-9 would show in float64).

    ``fused``: written so that XLA:CPU fuses all of it with its inputs and its consumer into one
    loop: the reduction divides through a reciprocal with one use (XLA keeps a divide with
    several uses out of the fusion of its consumer, which then costs another pass over the
    matrix). The reciprocal overflows where ``max(|x|, |y|)`` is subnormal (below 2^-126), so
    this is for arguments that never are: the 2-D influence coefficients, products of
    coordinate differences of at least ~1e-7 (or exact zeros). Else the plain divide.
    """
    return _atan2(y, x, scale, fused)


@partial(jax.custom_jvp, nondiff_argnums=(2, 3))
def _atan2(y: jax.Array, x: jax.Array, scale: float, fused: bool) -> jax.Array:
    """:func:`atan2`'s values."""
    if y.dtype != jnp.float32:
        return scale * jnp.arctan2(y, x)
    k = abs(scale)
    ax, ay = jnp.abs(x), jnp.abs(y)
    hi, lo = jnp.maximum(ax, ay), jnp.minimum(ax, ay)
    hi = jnp.where(hi == 0.0, 1.0, hi)
    t = lo * (1.0 / hi) if fused else lo / hi
    s = t * t
    p = k * ATAN_COEFFICIENTS[-1]
    for c in ATAN_COEFFICIENTS[-2::-1]:
        p = p * s + k * c
    p = p * t
    p = jnp.where(ay > ax, k * 0.5 * math.pi - p, p)
    p = jnp.where(x < 0.0, k * math.pi - p, p)
    return jnp.copysign(p, y if scale > 0 else -y)


@_atan2.defjvp
def _atan2_jvp(scale: float, fused: bool, primals: tuple, tangents: tuple) -> tuple:
    """The exact derivative of :func:`atan2`, 0 where ``x^2 + y^2`` is 0."""
    y, x = primals
    dy, dx = tangents
    squared = x * x + y * y
    zero = squared == 0.0
    slope = (x * dy - y * dx) / jnp.where(zero, jnp.ones((), squared.dtype), squared)
    return _atan2(y, x, scale, fused), jnp.where(zero, jnp.zeros((), slope.dtype), scale * slope)


def inverse(a: jax.Array) -> jax.Array:
    """Inverse of one ``(n, n)`` matrix: Gauss-Jordan elimination in place, partial pivoting.

    ``n`` steps of a ``lax.fori_loop``, each a row exchange (the largest remaining entry of the
    column as pivot), a scaled row and a rank-1 update of the whole matrix (``2 n^3`` flops in
    all, like ``getrf`` + ``getri``), in XLA operations only: no LAPACK custom call. Step ``k``
    replaces column ``k`` by the corresponding column of the inverse of the row-exchanged
    matrix; the exchanges are undone on the columns at the end. Its error is that of an LU
    with partial pivoting, about ``cond(a) eps`` relative; a singular matrix gives infinities
    or NaN (no check). ``jax.vmap`` it for a batch.
    """
    n = a.shape[-1]
    idx = jnp.arange(n)
    one = jnp.ones((), a.dtype)
    zero = jnp.zeros((), a.dtype)

    def step(k, state):
        m, perm = state
        p = jnp.argmax(jnp.where(idx >= k, jnp.abs(m[:, k]), -one))
        m = m.at[k].set(m[p]).at[p].set(m[k])
        perm = perm.at[k].set(perm[p]).at[p].set(perm[k])
        row = m[k]
        scaled = jnp.where(idx == k, one, row) / row[k]  # row k of the result
        col = jnp.where(idx == k, zero, m[:, k])  # the multipliers of the other rows
        m = (jnp.where((idx[:, None] == k) | (idx[None, :] == k), zero, m)
             - col[:, None] * scaled[None, :]
             + jnp.where(idx[:, None] == k, scaled[None, :], zero))
        return m, perm

    m, perm = jax.lax.fori_loop(0, n, step, (a, idx))
    return m[:, jnp.argsort(perm)]


def gmres(a: jax.Array, rhs: jax.Array, precondition: Callable[[jax.Array], jax.Array] | None,
          steps: int, tol: float, check: float = GMRES_CHECK
          ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``a x = rhs`` for a batch of systems by GMRES, right-preconditioned by ``precondition``.

    ``a`` ``(C, n, n)``, ``rhs`` ``(C, n)``; ``precondition`` maps vectors ``(C, n)`` to ``M v``
    for an approximate inverse ``M`` of each system's matrix (``None``: the identity). GMRES
    minimises the residual over the Krylov space of ``a M``: Arnoldi with classical Gram-Schmidt
    done twice, Givens rotations of the Hessenberg matrix, one matrix-vector product per step,
    at most ``steps`` steps (no restart; the basis holds ``steps + 1`` vectors per system). A
    system stops, and is frozen, once its rotated residual (the Arnoldi estimate of ``|rhs - a
    x|``) is at most ``tol`` times ``|rhs|``; the loop stops when every system has, or after
    ``steps``. In exact arithmetic a matrix ``a M`` with ``k`` distinct eigenvalues is solved in
    ``k`` steps. A zero right-hand side gives ``x = 0`` at once.

    Returns ``(x, converged, taken)``: the solutions ``(C, n)``; whether each system's true
    residual ``|rhs - a x|`` is at most ``check * tol * |rhs|`` (the estimate drifts from it by
    round-off), for the caller to solve the others another way; and the steps each system took
    ``(C,)``. XLA operations only (no LAPACK call), so that it runs on several CPU devices at
    once (module docstring).
    """
    c, n = rhs.shape
    m = steps
    dtype = rhs.dtype
    if precondition is None:
        def precondition(v):
            return v
    beta = jnp.sqrt(jnp.sum(rhs * rhs, axis=-1))
    safe_beta = jnp.where(beta > 0.0, beta, 1.0)
    basis = jnp.zeros((c, m + 1, n), dtype).at[:, 0].set(rhs / safe_beta[:, None])
    triangle = jnp.zeros((c, m, m), dtype)  # the rotated Hessenberg matrix, R
    cosines = jnp.zeros((c, m), dtype)
    sines = jnp.zeros((c, m), dtype)
    residual = jnp.zeros((c, m + 1), dtype).at[:, 0].set(beta)  # g
    taken = jnp.zeros((c,), jnp.int32)  # steps taken by each system
    done = beta <= 0.0

    def going(state):
        k, *_, done = state
        return (k < m) & ~jnp.all(done)

    def step(state):
        k, basis, triangle, cosines, sines, residual, taken, done = state
        w = jnp.einsum("cij,cj->ci", a, precondition(basis[:, k]))
        h = jnp.einsum("ckn,cn->ck", basis, w)  # rows beyond k are zero
        w = w - jnp.einsum("ck,ckn->cn", h, basis)
        again = jnp.einsum("ckn,cn->ck", basis, w)
        w = w - jnp.einsum("ck,ckn->cn", again, basis)
        h = h + again
        h_next = jnp.sqrt(jnp.sum(w * w, axis=-1))

        def rotate(i, col):  # the earlier rotations on the new column
            u, v = col[:, i], col[:, i + 1]
            col = col.at[:, i].set(cosines[:, i] * u + sines[:, i] * v)
            return col.at[:, i + 1].set(-sines[:, i] * u + cosines[:, i] * v)

        column = jax.lax.fori_loop(0, k, rotate, h.at[:, k + 1].set(h_next))  # (C, m + 1)
        a_k, b_k = column[:, k], column[:, k + 1]
        radius = jnp.sqrt(a_k * a_k + b_k * b_k)
        safe = jnp.where(radius > 0.0, radius, 1.0)
        cos_k, sin_k = a_k / safe, b_k / safe
        column = column.at[:, k].set(radius).at[:, k + 1].set(0.0)
        g_k = residual[:, k]
        new_residual = residual.at[:, k].set(cos_k * g_k).at[:, k + 1].set(-sin_k * g_k)
        next_vector = w / jnp.where(h_next > 0.0, h_next, 1.0)[:, None]
        keep = done[:, None]
        basis = basis.at[:, k + 1].set(jnp.where(keep, basis[:, k + 1], next_vector))
        triangle = triangle.at[:, :, k].set(jnp.where(keep, triangle[:, :, k], column[:, :m]))
        cosines = cosines.at[:, k].set(jnp.where(done, cosines[:, k], cos_k))
        sines = sines.at[:, k].set(jnp.where(done, sines[:, k], sin_k))
        residual = jnp.where(keep, residual, new_residual)
        taken = jnp.where(done, taken, k + 1)
        done = done | (jnp.abs(residual[:, k + 1]) <= tol * beta)
        return k + 1, basis, triangle, cosines, sines, residual, taken, done

    state = (jnp.int32(0), basis, triangle, cosines, sines, residual, taken, done)
    _, basis, triangle, _, _, residual, taken, _ = jax.lax.while_loop(going, step, state)
    # back substitution R y = g over each system's own steps (identity beyond them)
    used = jnp.arange(m)[None, :] < taken[:, None]
    diagonal = jnp.where(used, jnp.diagonal(triangle, axis1=-2, axis2=-1), 1.0)
    g = jnp.where(used, residual[:, :m], 0.0)

    def back(j, y):
        i = m - 1 - j
        value = (g[:, i] - jnp.sum(triangle[:, i, :] * y, axis=-1)) / diagonal[:, i]
        return y.at[:, i].set(jnp.where(used[:, i], value, 0.0))

    y = jax.lax.fori_loop(0, m, back, jnp.zeros((c, m), dtype))
    x = precondition(jnp.einsum("ck,ckn->cn", y, basis[:, :m]))
    residual_true = rhs - jnp.einsum("cij,cj->ci", a, x)
    converged = jnp.sqrt(jnp.sum(residual_true * residual_true, axis=-1)) <= check * tol * beta
    return x, converged, taken
