"""The eight basis families of Table II (SPEC 4) and their fits on N-D scattered data, in JAX.

A genome is 7 bits: bits 1-3 the family, bits 4-7 the size ``b`` (0..15). Genomes are numbered
``family * 16 + b`` (0..127).

==========  ======  ==========================================================================
family      bits    basis
==========  ======  ==========================================================================
0           000     polynomial of total degree ``b`` (Legendre products, ``C(b+N, N)`` terms)
1           001     trigonometric polynomial of total order ``b`` (see below)
2           010     multilinear interpolation through ``(b+2)^N`` knots
3           011     tensor-product natural cubic spline through ``(b+2)^N`` knots
4           100     linear RBF ``phi = -(w r)``
5           101     cubic RBF ``phi = (w r)^3``
6           110     Gaussian RBF ``phi = exp(-(w r)^2 / sigma^2)``, ``sigma = 0.5``
7           111     multiquadric RBF ``phi = sqrt((w r)^2 + sigma^2)``, ``sigma = 0.5``
==========  ======  ==========================================================================

Conventions
-----------
* Scaling. Each axis is mapped from the data's bounding box ``[lo, hi]`` to ``t`` in
  ``[-1, 1]`` (polynomial, trigonometric) or ``u = (t + 1) / 2`` in ``[0, 1]`` (grids). An axis of
  zero extent maps to ``t = 0`` (``u = 1/2``), never to NaN.
* Polynomial: products of normalized Legendre polynomials ``sqrt(2k+1) P_k(t_a)`` with
  ``sum_a k_a <= b``; they span exactly the monomials of total degree ``<= b`` and are far better
  conditioned on the box than monomials.
* Trigonometric polynomial of order ``b``: products over the axes of ``g(theta_a)`` with
  ``theta_a = pi t_a`` and ``g`` one of ``1, cos(k theta), sin(k theta)`` (``k >= 1``), keeping the
  products whose orders sum to at most ``b`` (total order, as for the polynomials). The bounding
  box is one period (the textbook Fourier basis, orthogonal on a uniform grid); total order keeps
  the column count polynomial in ``b`` in N-D (481 terms for ``b = 15`` in 2-D, against 961 for
  the tensor order) and nests like the polynomial family. Term count:
  ``sum_j C(N, j) 2^j C(b, j)``.
* Grids: ``(b+2)`` uniform knots per axis over the bounding box, edges included (Eq. 4.5).
  Interpolation knots take the value of the nearest data point, nearest in the scaled
  coordinates ``u`` (each axis of the box mapped to ``[0, 1]``); the approximation interpolates
  the knots (no least squares). The natural cubic spline is built axis by axis (tensor product)
  with zero second derivative at the end knots.
* RBF centres are the same grid; ``w = 2 / ||x_max - x_min||`` and ``r`` are in the original
  (unscaled) units (Eq. 4.6); computed as ``w r = 2 ||ext * (u - u_c)|| / ||ext||``.
* Least squares: an SVD of the design matrix with numpy's default cut-off
  (``eps * max(n, m) * s_max``), which gives the minimum-norm solution when there are more
  unknowns than points (the dissertation fitted 289 RBF centres to 187 points).
* Fitness: by default (``"press"``) the leave-one-out mean squared error: for least squares
  ``mean((e_i / (1 - h_ii))^2)`` from the residuals and the hat matrix's diagonal of the same
  factorisation (PRESS, Allen 1974), ``+inf`` where a point's leverage reaches 1 (an
  interpolant predicts nothing it was not given); for the interpolation families the exact
  leave-one-out error (a left-out point's knots take their next nearest point). ``"mse"`` is
  the dissertation's Eq. 4.8 on the fitted points. :func:`penalise` adds
  ``size_penalty * n_parameters`` and ``parsimony`` (the smallest genome within a tolerance of
  the best) when asked for.
* ``n_parameters``: the numbers a fit stores and its evaluation reads: the coefficients,
  weights or knot values (``n_basis``) and the bounding box (``2N``); the knots and centres
  are the uniform grid over the box, so their coordinates follow from it. The dissertation
  counted every distinct centre location once beside the weights (Ch. VIII.4.c); a location
  stored as its coordinates would be ``N`` numbers, which the grid makes unnecessary.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.core.learning import float_dtype

N_FAMILIES = 8
N_SIZES = 16
N_GENOMES = N_FAMILIES * N_SIZES
SIGMA = 0.5
MIN_POINTS = 2
FITNESS_KINDS = ("press", "mse", "policy")
DEFAULT_FITNESS = "press"

POLYNOMIAL, TRIGONOMETRIC, LINEAR_INTERP, SPLINE_INTERP = 0, 1, 2, 3
LINEAR_RBF, CUBIC_RBF, GAUSSIAN_RBF, MULTIQUADRIC_RBF = 4, 5, 6, 7
FAMILY_NAMES = (
    "polynomial",
    "trigonometric polynomial",
    "linear interpolation",
    "cubic spline interpolation",
    "linear RBF",
    "cubic RBF",
    "Gaussian RBF",
    "multiquadric RBF",
)
_LSQ_FAMILIES = (POLYNOMIAL, TRIGONOMETRIC, LINEAR_RBF, CUBIC_RBF, GAUSSIAN_RBF, MULTIQUADRIC_RBF)
_INTERP_FAMILIES = (LINEAR_INTERP, SPLINE_INTERP)
_RBF_FAMILIES = (LINEAR_RBF, CUBIC_RBF, GAUSSIAN_RBF, MULTIQUADRIC_RBF)

# Genomes of one family whose widths lie within this ratio share one padded lax.map.
_GROUP_RATIO = 1.6
_CHEAP_FLOPS = 1e9
# Elements of one (knots x points) distance block in the nearest-knot search.
_NEAREST_BLOCK = 1 << 21


# --------------------------------------------------------------------------------------------
# Genomes
# --------------------------------------------------------------------------------------------


def _check_index(index) -> tuple[int, int]:
    index = int(index)
    if not 0 <= index < N_GENOMES:
        raise ValueError(f"genome index must be in 0..{N_GENOMES - 1}, got {index}")
    return divmod(index, N_SIZES)


def parse_genome(bits: str) -> int:
    """Inverse of :func:`genome_bits`: ``'0111001'`` -> 57."""
    if len(bits) != 7 or set(bits) - {"0", "1"}:
        raise ValueError(f"a genome is 7 bits of 0/1, got {bits!r}")
    return int(bits, 2)


def genome_bits(index) -> str:
    """The 7-bit string of a genome: family in bits 1-3, size in bits 4-7."""
    family, b = _check_index(index)
    return f"{family:03b}{b:04b}"


def n_basis(index, ndim: int) -> int:
    """Number of basis functions (or knots) of a genome in ``ndim`` dimensions."""
    family, b = _check_index(index)
    ndim = int(ndim)
    if family == POLYNOMIAL:
        return math.comb(b + ndim, ndim)
    if family == TRIGONOMETRIC:
        return sum(math.comb(ndim, j) * 2**j * math.comb(b, j) for j in range(ndim + 1))
    return (b + 2) ** ndim


def n_parameters(index, ndim: int) -> int:
    """Stored numbers of a fit, what :class:`Fit` holds: its coefficients, weights or knot
    values (``n_basis``) and its bounding box (``2 ndim``), from which the uniform grid of
    knots or centres follows."""
    _check_index(index)
    return n_basis(index, ndim) + 2 * int(ndim)


def describe(index, ndim: int | None = None) -> str:
    """The genome in words, e.g. ``describe(57, 2)`` ->
    ``'cubic spline interpolation, 11 knots per axis (121)'``."""
    family, b = _check_index(index)
    name = FAMILY_NAMES[family]
    if family in (POLYNOMIAL, TRIGONOMETRIC):
        what = "degree" if family == POLYNOMIAL else "order"
        text = f"{name} of total {what} {b}"
        return text if ndim is None else f"{text} ({n_basis(index, ndim)} terms)"
    unit = "knots" if family in _INTERP_FAMILIES else "centres"
    text = f"{name}, {b + 2} {unit} per axis"
    return text if ndim is None else f"{text} ({n_basis(index, ndim)})"


# --------------------------------------------------------------------------------------------
# Static tables (host side, cached)
# --------------------------------------------------------------------------------------------


@functools.cache
def _multi_indices(ndim: int, degree: int) -> np.ndarray:
    """All ``k`` in N^ndim with ``sum(k) <= degree``, shape (C(degree+ndim, ndim), ndim)."""
    out = [k for k in itertools.product(range(degree + 1), repeat=ndim) if sum(k) <= degree]
    out.sort(key=lambda k: (sum(k), k))
    return np.asarray(out, dtype=np.int32).reshape(-1, ndim)


@functools.cache
def _trig_codes(ndim: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis codes of the trigonometric terms of total order <= ``order`` and their orders.

    Code 0 is the constant, ``2k - 1`` is ``cos(k theta)``, ``2k`` is ``sin(k theta)``."""
    codes = []
    for k in _multi_indices(ndim, order):
        choices = [(0,) if ka == 0 else (2 * ka - 1, 2 * ka) for ka in k]
        codes.extend(itertools.product(*choices))
    codes = np.asarray(codes, dtype=np.int32).reshape(-1, ndim)
    orders = ((codes + 1) // 2).sum(axis=1).astype(np.int32)
    return codes, orders


@functools.cache
def _spline_second_derivative_table() -> np.ndarray:
    """For every ``b``, the (b+2, b+2) matrix mapping knot values to the natural cubic spline's
    second derivatives (in units of ``u``, knot spacing ``h = 1/(b+1)``); padded to
    (16, 17, 17)."""
    table = np.zeros((N_SIZES, N_SIZES + 1, N_SIZES + 1))
    for b in range(N_SIZES):
        k = b + 2
        interior = k - 2
        if interior == 0:
            continue
        h = 1.0 / (b + 1)
        a = 4.0 * np.eye(interior) + np.eye(interior, k=1) + np.eye(interior, k=-1)
        rhs = np.zeros((interior, k))
        for i in range(interior):
            rhs[i, i : i + 3] = np.array([1.0, -2.0, 1.0]) * 6.0 / h**2
        table[b, 1 : k - 1, :k] = np.linalg.solve(a, rhs)
    return table


# --------------------------------------------------------------------------------------------
# Basis evaluation (traceable)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Box:
    lo: jax.Array
    hi: jax.Array

    def t(self, x):
        ext = self.hi - self.lo
        span = jnp.where(ext > 0, ext, jnp.ones_like(ext))
        return (2.0 * x - (self.lo + self.hi)) / span

    def u(self, x):
        return 0.5 * (self.t(x) + 1.0)

    def rbf_scale(self):
        ext = self.hi - self.lo
        norm = jnp.sqrt(jnp.sum(ext * ext))
        return jnp.where(norm > 0, 2.0 * ext / jnp.where(norm > 0, norm, 1.0), 0.0)


def _box_of(x) -> _Box:
    return _Box(jnp.min(x, axis=0), jnp.max(x, axis=0))


def _legendre_columns(t, degree: int, multi: np.ndarray):
    """Products of normalized Legendre polynomials; t (n, N), multi (m, N) -> (n, m)."""
    p = [jnp.ones_like(t)]
    if degree >= 1:
        p.append(t)
    for k in range(1, degree):
        p.append(((2 * k + 1) * t * p[k] - k * p[k - 1]) / (k + 1))
    p = jnp.stack(p, axis=-1)  # (n, N, degree+1)
    p = p * jnp.sqrt(2.0 * jnp.arange(degree + 1, dtype=t.dtype) + 1.0)
    out = jnp.ones((t.shape[0], multi.shape[0]), t.dtype)
    for a in range(t.shape[1]):
        out = out * p[:, a, multi[:, a]]
    return out


def _trig_columns(t, order: int, codes: np.ndarray):
    theta = jnp.pi * t
    g = [jnp.ones_like(t)]
    for k in range(1, order + 1):
        g.extend([jnp.cos(k * theta), jnp.sin(k * theta)])
    g = jnp.stack(g, axis=-1)  # (n, N, 2 order + 1)
    out = jnp.ones((t.shape[0], codes.shape[0]), t.dtype)
    for a in range(t.shape[1]):
        out = out * g[:, a, codes[:, a]]
    return out


def _grid_coords(j, b, ndim: int, dtype):
    """Scaled coordinates (len(j), ndim) of flat grid indices ``j`` on ``(b+2)^ndim`` knots."""
    base = b + 2
    coords = []
    for a in range(ndim):
        digit = (j // base**a) % base
        coords.append(digit.astype(dtype) / (b + 1).astype(dtype))
    return jnp.stack(coords, axis=-1)


def _rbf_columns(family: int, u, scale, b, width: int):
    """RBF design matrix (n, width); columns past ``(b+2)^N`` are zero."""
    ndim = u.shape[1]
    b = jnp.asarray(b, jnp.int32)
    j = jnp.arange(width, dtype=jnp.int32)
    centres = _grid_coords(j, b, ndim, u.dtype)
    wr2 = jnp.zeros((u.shape[0], width), u.dtype)
    for a in range(ndim):
        d = scale[a] * (u[:, a, None] - centres[None, :, a])
        wr2 = wr2 + d * d
    if family == LINEAR_RBF:
        phi = -jnp.sqrt(wr2)
    elif family == CUBIC_RBF:
        phi = wr2 * jnp.sqrt(wr2)
    elif family == GAUSSIAN_RBF:
        phi = jnp.exp(-wr2 / SIGMA**2)
    else:
        phi = jnp.sqrt(wr2 + SIGMA**2)
    valid = j < (b + 2) ** ndim
    return jnp.where(valid[None, :], phi, 0.0)


def _cardinal(ua, b, kpad: int, spline: bool):
    """Cardinal functions of 1-D interpolation through b+2 uniform knots on [0, 1], evaluated
    at ``ua`` (n,) -> (n, kpad); columns past b+1 are zero."""
    b = jnp.asarray(b, jnp.int32)
    bf = (b + 1).astype(ua.dtype)
    pos = ua * bf
    k = jnp.clip(jnp.floor(pos), 0, b).astype(jnp.int32)
    s = (pos - k.astype(ua.dtype))[:, None]
    ek = jax.nn.one_hot(k, kpad, dtype=ua.dtype)
    ek1 = jax.nn.one_hot(k + 1, kpad, dtype=ua.dtype)
    c = (1.0 - s) * ek + s * ek1
    if spline:
        table = jnp.asarray(_spline_second_derivative_table()[:, :kpad, :kpad], ua.dtype)
        mm = table[b]
        r = 1.0 - s
        c = c + ((r**3 - r) * mm[k] + (s**3 - s) * mm[k + 1]) / (6.0 * bf * bf)
    return c


def _tensor_eval(values, cards):
    """sum_J values[..., J] prod_a cards[a][i, J_a]; values (D, K, ..., K) -> (D, n)."""
    out = jnp.einsum("...j,ij->...i", values, cards[-1])
    for c in reversed(cards[:-1]):
        out = jnp.einsum("...ji,ij->...i", out, c)
    return out


def _nearest_knots(u, b, kpad: int, second: bool = False):
    """Index of the data point nearest (in u) to each of the kpad^N padded grid knots; with
    ``second``, also the index of the next nearest (the knot's value when the nearest point is
    left out, for the leave-one-out error)."""
    n, ndim = u.shape
    n_knots = kpad**ndim
    block = max(1, min(n_knots, _NEAREST_BLOCK // max(n, 1)))
    n_blocks = -(-n_knots // block)
    b = jnp.asarray(b, jnp.int32)
    bf = (b + 1).astype(u.dtype)

    rows = jnp.arange(n, dtype=jnp.int32)[:, None]

    def first_of_minimum(d2):
        # first index of the minimum; two plain reductions over the leading axis are several
        # times faster on CPU than one argmin
        closest = jnp.min(d2, axis=0)
        return jnp.min(jnp.where(d2 == closest[None, :], rows, n), axis=0)

    def one(start):
        j = start + jnp.arange(block, dtype=jnp.int32)
        d2 = jnp.zeros((n, block), u.dtype)
        for a in range(ndim):
            digit = (j // kpad**a) % kpad
            diff = u[:, a, None] - (digit.astype(u.dtype) / bf)[None, :]
            d2 = d2 + diff * diff
        nearest = first_of_minimum(d2)
        if not second:
            return nearest
        runner_up = first_of_minimum(jnp.where(rows == nearest[None, :], jnp.inf, d2))
        return jnp.stack([nearest, runner_up])

    starts = jnp.arange(n_blocks, dtype=jnp.int32) * block
    found = jax.lax.map(one, starts)
    if not second:
        return found.reshape(-1)[:n_knots]
    found = jnp.moveaxis(found, 1, 0).reshape(2, -1)[:, :n_knots]
    return found[0], found[1]


def _interp_predict(values, u, b, kpad: int, spline: bool, cards=None):
    if cards is None:
        cards = [_cardinal(u[:, a], b, kpad, spline) for a in range(u.shape[1])]
    ndim = u.shape[1]
    shape = (values.shape[0],) + (kpad,) * ndim
    # flat knot index has axis 0 fastest: reverse the axes of the C-order reshape
    grid = jnp.transpose(values.reshape(shape), (0,) + tuple(range(ndim, 0, -1)))
    return _tensor_eval(grid, cards)


def _interp_errors(ys, u, b, kpad: int, spline: bool, score):
    """The score of the interpolation genome on the data ``ys`` (D, n) (:func:`_score`, or the
    mean squared error on the points when ``score`` is None).

    Leaving point ``i`` out changes only the knots whose nearest point it was: they take their
    next nearest point's value. The prediction is linear in the knot values, so the left-out
    prediction at ``i`` is the full one plus, over those knots ``k``, the knot's cardinal
    function at ``x_i`` times the change of its value: exact, at the cost of a second nearest
    search and one scatter."""
    cards = [_cardinal(u[:, a], b, kpad, spline) for a in range(u.shape[1])]
    if score is None:
        pred = _interp_predict(ys[:, _nearest_knots(u, b, kpad)], u, b, kpad, spline, cards)
        return jnp.mean((ys - pred) ** 2, axis=1)
    nearest, runner_up = _nearest_knots(u, b, kpad, second=True)
    pred = _interp_predict(ys[:, nearest], u, b, kpad, spline, cards)
    knots = jnp.arange(nearest.shape[0], dtype=jnp.int32)
    weight = jnp.ones(nearest.shape, u.dtype)
    for a, card in enumerate(cards):
        weight = weight * card[nearest, (knots // kpad**a) % kpad]
    change = weight[None, :] * (ys[:, runner_up] - ys[:, nearest])
    left_out = pred + jnp.zeros_like(ys).at[:, nearest].add(change)
    return score(ys, pred, left_out, jnp.asarray(True))


@dataclasses.dataclass(frozen=True)
class _Score:
    """How a genome's fitted and left-out values become its fitness (hashable: a static
    argument of the compiled tables).

    ``"press"``: the leave-one-out mean squared error of every data set, (D,). ``"policy"``:
    the data sets are ``n_actions`` action tables per run (run-major), and the fitness of a run
    is ``1 - (a_fit + a_out) / 2``, with ``a_fit`` the fraction of the judged points where the
    greedy action of the fitted values equals the table's, ``a_out`` the same for the
    left-out values, (D / n_actions,). A point is judged where ``weights`` is non-zero and the
    table has one best action (an exact tie has no greedy action to keep). ``valid`` false
    (a point of leverage 1, predicted by nothing but itself) gives +inf."""

    kind: str
    n_actions: int = 1

    def __call__(self, ys, fitted, left_out, valid, weights=None, xp=jnp):
        if self.kind == "press":
            return xp.where(valid, xp.mean((ys - left_out) ** 2, axis=1), xp.inf)
        shape = (-1, self.n_actions, ys.shape[1])
        table = ys.reshape(shape)
        target = xp.argmax(table, axis=1)
        ordered = xp.sort(table, axis=1)
        judged = ordered[:, -1] > ordered[:, -2] if self.n_actions > 1 else xp.ones_like(
            ordered[:, 0], dtype=bool)
        if weights is not None:
            judged = judged & (weights[None, :] > 0)
        count = xp.maximum(xp.sum(judged, axis=1), 1)

        def agreement(values):
            same = xp.argmax(values.reshape(shape), axis=1) == target
            return xp.sum(same & judged, axis=1) / count

        return xp.where(valid, 1.0 - 0.5 * (agreement(fitted) + agreement(left_out)), xp.inf)


def _svd_project(phi, ys, m_true):
    """Least-squares residuals of the rows of ``ys`` (D, n) on the columns of ``phi`` (n, m).

    The SVD is taken of the small triangular factor of a QR decomposition (of ``phi`` when
    n >= m, of ``phi.T`` otherwise), which is both stable and much faster on CPU than a direct
    SVD of a tall matrix. Singular values below ``eps * max(n, m_true) * s_max`` (numpy's
    ``lstsq`` default) are dropped, giving the minimum-norm solution. Returns the residuals
    (D, n) and ``(u, s, vt, keep)`` with ``phi = u diag(s) vt``."""
    n, m = phi.shape
    if n >= m:
        q, r = jnp.linalg.qr(phi)  # q (n, m), r (m, m)
        ur, s, vt = jnp.linalg.svd(r)
        u = q @ ur
    else:
        q, r = jnp.linalg.qr(phi.T)  # q (m, n), r (n, n); phi = r.T q.T
        u, s, vtr = jnp.linalg.svd(r.T)
        vt = vtr @ q.T
    eps = jnp.finfo(phi.dtype).eps
    tol = eps * jnp.maximum(n, m_true).astype(phi.dtype) * s[0]
    keep = s > tol
    coef = (u.T @ ys.T) * keep[:, None]  # (k, D)
    resid = ys - (u @ coef).T
    return resid, (u, s, vt, keep)


def _lsq_mse(phi, ys, m_true):
    """Mean squared least-squares residuals of the rows of ``ys`` (D, n) on the columns of
    ``phi`` (n, m), without forming Q or the coefficients: the triangular factor of
    ``[phi | ys.T]`` holds ``Q1^T ys`` in its top right block and the residuals orthogonal to
    ``phi``'s columns in its bottom right block. The SVD of the top left block applies numpy's
    cut-off (see :func:`_svd_project`); the parts of ``Q1^T ys`` along dropped singular vectors
    are added back to the residual. Every term is a sum of squares, so residuals near round-off
    are computed to round-off."""
    n, m = phi.shape
    eps = jnp.finfo(phi.dtype).eps
    if n < m:
        # phi = R^T Q^T: phi's left singular vectors and values are those of R^T (n, n)
        r = jnp.linalg.qr(phi.T, mode="r")
        u, s, _ = jnp.linalg.svd(r.T)
        tol = eps * jnp.maximum(n, m_true).astype(phi.dtype) * s[0]
        coef = (u.T @ ys.T) * (s > tol)[:, None]
        resid = ys - (u @ coef).T
        # rank n: the fit interpolates every point, its error is 0 (not the round-off of the
        # product above, which would rank exact fits by noise; FitnessPlan gives 0 too)
        return jnp.where(jnp.all(s > tol), 0.0, jnp.mean(resid * resid, axis=1))
    r = jnp.linalg.qr(jnp.concatenate([phi, ys.T], axis=1), mode="r")
    r11, r12, r22 = r[:m, :m], r[:m, m:], r[m:, m:]
    u, s, _ = jnp.linalg.svd(r11)
    tol = eps * jnp.maximum(n, m_true).astype(phi.dtype) * s[0]
    c = u.T @ r12  # (m, D)
    dropped = jnp.sum(jnp.where((s > tol)[:, None], 0.0, c * c), axis=0)
    return (jnp.sum(r22 * r22, axis=0) + dropped) / n


def _leverage_gap(dtype) -> float:
    """Below this ``1 - h_ii`` a point is taken as interpolated: its left-out residual
    ``e_i / (1 - h_ii)`` is round-off over round-off."""
    return float(np.sqrt(np.finfo(dtype).eps))


def _left_out(basis_, ys):
    """Fitted and leave-one-out values of the projection of ``ys`` (D, n) onto the columns of
    ``basis_`` (n, k), orthonormal or zero: ``y_i - e_i / (1 - h_ii)`` with the residual ``e``
    and the hat matrix's diagonal ``h_ii = |row i of basis_|^2`` (PRESS, Allen 1974), and
    whether every point's leverage stays below 1 (else the fit interpolates a point, and left
    out nothing predicts it)."""
    h = jnp.sum(basis_ * basis_, axis=1)
    fitted = (basis_ @ (basis_.T @ ys.T)).T
    gap = 1.0 - h
    valid = jnp.all(gap > _leverage_gap(basis_.dtype))
    safe = jnp.where(gap > 0, gap, 1.0)
    return fitted, ys - (ys - fitted) / safe[None, :], valid


def _interpolant_left_out(u, s, ys, xp=jnp):
    """Fitted and leave-one-out values of a design of rank ``n`` (it interpolates every point):
    with ``K = phi phi^T = U S^2 U^T``, the minimum-norm fit on the other ``n - 1`` points
    predicts point ``i`` as ``y_i - c_i / (K^-1)_ii``, ``c = K^-1 y`` (the kernel-interpolation
    identity of Rippa 1999), so an interpolant is judged by what it does where it was not
    fitted, never by its exactness. Always valid: ``K`` is positive definite."""
    w = 1.0 / (s * s)
    c = ((u * w[None, :]) @ (u.T @ ys.T)).T
    d = xp.sum(u * u * w[None, :], axis=1)
    return ys, ys - c / d[None, :], True


def _lsq_press(phi, ys, m_true, score):
    """``score`` (:class:`_Score`) of the fit on the kept column space of ``phi`` (n, m)
    (numpy's cut-off, as in :func:`_lsq_mse`); a design of rank ``n`` (it interpolates every
    point) is scored by its exact leave-one-out values (:func:`_interpolant_left_out`)."""
    n, m = phi.shape
    eps = jnp.finfo(phi.dtype).eps
    if n < m:
        r = jnp.linalg.qr(phi.T, mode="r")
        u, s, _ = jnp.linalg.svd(r.T)
    else:
        # the left singular vectors as Q U_R (phi V S^-1 would be cheaper, but it divides the
        # round-off of phi V by singular values down to the cut-off)
        q, r = jnp.linalg.qr(phi)
        ur, s, _ = jnp.linalg.svd(r)
        u = q @ ur
    keep = s > eps * jnp.maximum(n, m_true).astype(phi.dtype) * s[0]
    if u.shape[1] < n:
        return score(ys, *_left_out(u * keep[None, :], ys))
    return jax.lax.cond(
        jnp.all(keep),
        lambda: score(ys, *_interpolant_left_out(u, s, ys)),
        lambda: score(ys, *_left_out(u * keep[None, :], ys)))


def _over_prefixes(r, widths, n: int, block_score):
    """``block_score(m, top, inside, u, s, tol)`` for every prefix width ``m`` in ``widths``,
    from the SVD of the leading ``m x m`` block of the triangular factor ``r``: one lax.map per
    group of similar sizes (few compiled SVDs), each block padded with zeros to the group's
    largest size ``top`` (``inside``: the rows of the block), which adds zero singular values
    whose vectors meet only the zeroed rows. ``tol`` is numpy's cut-off. Returns
    (len(widths), ...)."""
    eps = jnp.finfo(r.dtype).eps
    sizes = dict(enumerate(widths))
    out = []
    for group in _groups(list(sizes), sizes, n, cheap=False, ratio=4.0):
        top = sizes[group[-1]]
        rows = jnp.arange(top)

        def one(m, top=top, rows=rows):
            inside = rows < m
            block = jnp.where(inside[:, None] & inside[None, :], r[:top, :top], 0.0)
            u, s, _ = jnp.linalg.svd(block)
            tol = eps * jnp.maximum(n, m).astype(r.dtype) * s[0]
            return block_score(m, top, inside, u, s, tol)

        out.append(jax.lax.map(one, jnp.asarray([sizes[i] for i in group], jnp.int32)))
    return jnp.concatenate(out, axis=0)


def _nested_lsq_press(phi, ys, widths, score):
    """:func:`_lsq_press` on the leading ``m`` columns of ``phi`` (n, M) for every ``m`` in
    ``widths`` (each <= n), from one QR of ``phi``: the first ``m`` columns of ``Q`` span the
    first ``m`` of ``phi`` when its ``m x m`` block of ``R`` keeps every singular value (the
    usual case, read without forming more); otherwise the kept singular vectors of the block
    rotate them. Returns (len(widths), ...) scores."""
    q, r = jnp.linalg.qr(phi)

    def block_score(m, top, inside, u, s, tol):
        keep = (s > tol) & inside
        basis_ = jax.lax.cond(
            jnp.sum(keep) == m,
            lambda: q[:, :top] * inside[None, :],
            lambda: (q[:, :top] @ u) * keep[None, :],
        )
        return score(ys, *_left_out(basis_, ys))

    return _over_prefixes(r, widths, phi.shape[0], block_score)


def _nested_lsq_mse(phi, ys, widths):
    """:func:`_lsq_mse` on the leading ``m`` columns of ``phi`` (n, M) for every ``m`` in
    ``widths`` (each <= n), from one QR of ``[phi | ys.T]``.

    QR without pivoting nests: the triangular factor of the first ``m`` columns is the leading
    ``m x m`` block of the full one, and the residual orthogonal to them is the rest of the
    top right block plus the bottom right block. Each ``m`` then needs only the SVD of its
    ``m x m`` block (numpy's cut-off, as in :func:`_lsq_mse`). Returns (len(widths), D)."""
    n, full = phi.shape
    r = jnp.linalg.qr(jnp.concatenate([phi, ys.T], axis=1), mode="r")
    r12, r22 = r[:full, full:], r[full:, full:]
    rest = jnp.sum(r22 * r22, axis=0)

    def block_score(m, top, inside, u, s, tol):
        c = u.T @ jnp.where(inside[:, None], r12[:top], 0.0)
        dropped = jnp.sum(jnp.where((s > tol)[:, None], 0.0, c * c), axis=0)
        below = jnp.arange(full) >= m
        tail = jnp.sum(jnp.where(below[:, None], r12 * r12, 0.0), axis=0)
        return (rest + tail + dropped) / n

    return _over_prefixes(r[:full, :full], widths, n, block_score)


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _prepare(x, ys, multi: bool):
    x_np = np.asarray(x)
    ys_np = np.asarray(ys)
    if x_np.ndim == 1:
        x_np = x_np[:, None]
    if x_np.ndim != 2:
        raise ValueError(f"x must have shape (n, N), got shape {np.shape(x)}")
    want = 2 if multi else 1
    if ys_np.ndim != want:
        what = "ys must have shape (D, n)" if multi else "y must have shape (n,)"
        raise ValueError(f"{what}, got shape {ys_np.shape}")
    n = x_np.shape[0]
    if ys_np.shape[-1] != n:
        raise ValueError(
            f"mismatched shapes: x has {n} points but the values have shape {ys_np.shape}"
        )
    if n < MIN_POINTS:
        raise ValueError(
            f"too few data points: {n}; the families need at least {MIN_POINTS} "
            "(a bounding box and a constant fit)"
        )
    if x_np.shape[1] < 1:
        raise ValueError("x must have at least one coordinate axis")
    for name, arr in (("x", x_np), ("y", ys_np)):
        if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
            raise ValueError(f"{name} must be real numbers, got dtype {arr.dtype}")
        bad = ~np.isfinite(arr)
        if bad.any():
            kind = "NaN" if np.isnan(arr).any() else "infinite"
            raise ValueError(f"{name} contains {kind} values ({int(bad.sum())} non-finite)")
    dtypes = [a.dtype for a in (x_np, ys_np) if np.issubdtype(a.dtype, np.floating)]
    dtype = np.result_type(*dtypes) if dtypes else float_dtype()
    dtype = jax.dtypes.canonicalize_dtype(dtype)  # float64 -> float32 without x64
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = float_dtype()
    return jnp.asarray(x_np, dtype), jnp.asarray(ys_np, dtype)


# --------------------------------------------------------------------------------------------
# Fitness tables
# --------------------------------------------------------------------------------------------


def _feasible(family, b, n, ndim, max_gene, max_basis, allow_underdetermined) -> bool:
    if b > max_gene:
        return False
    m = n_basis(family * N_SIZES + b, ndim)
    if max_basis is not None and m > max_basis:
        return False
    if not allow_underdetermined and family in _LSQ_FAMILIES and m > n:
        return False
    return True


def _groups(bs, widths, n, cheap=True, ratio=_GROUP_RATIO):
    """Split the (sorted) sizes into runs whose widths lie within _GROUP_RATIO; when even the
    widest matrix is cheap (and ``cheap``), keep one group (one lax.map) to save compile time."""
    if not bs or (cheap and n * widths[max(bs)] ** 2 <= _CHEAP_FLOPS):
        return [list(bs)] if bs else []
    groups, current = [], []
    for b in bs:
        if current and widths[b] > ratio * widths[current[0]]:
            groups.append(current)
            current = []
        current.append(b)
    if current:
        groups.append(current)
    return groups


def feasible_mask(
    n_points: int, ndim: int, *, max_gene=15, max_basis=None, allow_underdetermined=True
) -> np.ndarray:
    """Boolean (128,): which genomes pass the caps (the others get fitness +inf)."""
    return np.array(
        [
            _feasible(
                g // N_SIZES,
                g % N_SIZES,
                n_points,
                ndim,
                max_gene,
                max_basis,
                allow_underdetermined,
            )
            for g in range(N_GENOMES)
        ]
    )


@functools.partial(jax.jit, static_argnames=("max_gene", "max_basis", "allow_underdetermined",
                                             "families", "fitness", "n_actions"))
def _tables_impl(x, ys, weights=None, *, max_gene, max_basis, allow_underdetermined,
                 families=tuple(range(N_FAMILIES)), fitness="mse", n_actions=1):
    """The raw fitness table: (D, 128), or (D / n_actions, 128) for ``"policy"``."""
    n, ndim = x.shape
    score = None if fitness == "mse" else _Score(fitness, n_actions)
    if score is not None and weights is not None:
        score = functools.partial(score, weights=weights)
    n_sets = ys.shape[0] // n_actions if fitness == "policy" else ys.shape[0]
    box = _box_of(x)
    t = box.t(x)
    u = box.u(x)
    scale = box.rbf_scale()
    out = jnp.full((n_sets, N_GENOMES), jnp.inf, x.dtype)
    lsq_errors = _lsq_mse if score is None else functools.partial(_lsq_press, score=score)

    for family in families:
        bs = [
            b
            for b in range(N_SIZES)
            if _feasible(family, b, n, ndim, max_gene, max_basis, allow_underdetermined)
        ]
        widths = {b: n_basis(family * N_SIZES + b, ndim) for b in bs}
        if bs and family in (POLYNOMIAL, TRIGONOMETRIC):
            # columns are ordered by degree (order), so every size's basis is a prefix of the
            # largest one's: build the columns once per family
            if family == POLYNOMIAL:
                multi = _multi_indices(ndim, max(bs))
                family_cols = _legendre_columns(t, max(bs), multi)
                family_tags = multi.sum(axis=1)
            else:
                codes, family_tags = _trig_codes(ndim, max(bs))
                family_cols = _trig_columns(t, max(bs), codes)
            nested = [b for b in bs if widths[b] < n]  # n columns may interpolate: below
            if nested:
                width = widths[max(nested)]
                sizes = [widths[b] for b in nested]
                if score is None:
                    mse = _nested_lsq_mse(family_cols[:, :width], ys, sizes)
                else:
                    mse = _nested_lsq_press(family_cols[:, :width], ys, sizes, score)
                b_arr = jnp.asarray(nested, jnp.int32)
                out = out.at[:, family * N_SIZES + b_arr].set(mse.T)
            bs = [b for b in bs if widths[b] >= n]  # square or underdetermined, if any
        # the left-out error costs a second pass over every design: split the sizes into
        # groups of similar widths so that a small design is not padded to the largest
        for group in _groups(bs, widths, n, cheap=score is None):
            top = max(group)
            width = widths[top]
            b_arr = jnp.asarray(group, jnp.int32)
            m_arr = jnp.asarray([widths[b] for b in group], jnp.int32)

            if family in (POLYNOMIAL, TRIGONOMETRIC):
                full = family_cols[:, :width]
                tags = jnp.asarray(family_tags[:width])

                def body(args, full=full, tags=tags):
                    b, m = args
                    phi = jnp.where(tags[None, :] <= b, full, 0.0)
                    return lsq_errors(phi, ys, m)

            elif family in _RBF_FAMILIES:

                def body(args, family=family, width=width):
                    b, m = args
                    phi = _rbf_columns(family, u, scale, b, width)
                    return lsq_errors(phi, ys, m)

            else:
                kpad = top + 2

                def body(args, kpad=kpad, spline=family == SPLINE_INTERP):
                    b, _ = args
                    return _interp_errors(ys, u, b, kpad, spline, score)

            mse = jax.lax.map(body, (b_arr, m_arr))  # (G, D)
            out = out.at[:, family * N_SIZES + b_arr].set(mse.T)
    return out


def fitness_tables(
    x, ys, *, max_gene=15, max_basis=None, allow_underdetermined=True, size_penalty=0.0,
    fitness: str = DEFAULT_FITNESS, parsimony: float = 0.0, n_actions: int = 1, weights=None,
) -> jax.Array:
    """Fitness of every genome on several data sets ``ys`` (D, n) on the same points x (n, N):
    (D, 128), one compiled call. Genomes past ``max_gene`` or ``max_basis`` (and, with
    ``allow_underdetermined=False``, least-squares genomes with more unknowns than points) get
    +inf and are never built.

    ``fitness``: ``"press"`` (default), the leave-one-out mean squared error, so that a fit is
    judged on points it was not fitted to and an interpolant (leverage 1) gets +inf; ``"mse"``,
    the dissertation's Eq. 4.8 on the fitted points. ``size_penalty`` and ``parsimony``: see
    :func:`penalise`. ``"policy"`` reads the rows of ``ys`` as ``n_actions`` action tables per
    run and scores each run by the greedy actions the fits keep (:class:`_Score`), at the
    points where ``weights`` (n,) is non-zero: (D / n_actions, 128)."""
    check_fitness_options(fitness, size_penalty, parsimony, n_actions=n_actions)
    x, ys = _prepare(x, ys, multi=True)
    if ys.shape[0] % n_actions:
        raise ValueError(f"ys: {ys.shape[0]} data sets are not whole runs of {n_actions} "
                         "action tables")
    weights = None if weights is None else jnp.asarray(weights, x.dtype)
    max_gene = int(max_gene)
    max_basis = None if max_basis is None else int(max_basis)
    table = _tables_impl(
        x,
        ys,
        weights,
        max_gene=max_gene,
        max_basis=max_basis,
        allow_underdetermined=bool(allow_underdetermined),
        fitness=fitness,
        n_actions=int(n_actions) if fitness == "policy" else 1,
    )
    return penalise(table, x.shape[1], size_penalty=size_penalty, parsimony=parsimony)


def check_fitness_options(fitness: str, size_penalty: float = 0.0, parsimony: float = 0.0,
                          section: str = "", n_actions: int = 2) -> None:
    """Raise ``ValueError`` naming the option when one is out of its range."""
    if fitness not in FITNESS_KINDS:
        raise ValueError(f"{section}fitness: expected one of {', '.join(map(repr, FITNESS_KINDS))}"
                         f", got {fitness!r}")
    if fitness == "policy" and not (isinstance(n_actions, int) and n_actions >= 2):
        raise ValueError(f'{section}fitness: "policy" needs the action tables of a run '
                         f"(n_actions >= 2), got n_actions={n_actions!r}")
    for name, value in (("size_penalty", size_penalty), ("parsimony", parsimony)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{section}{name}: expected a finite number >= 0, got {value!r}")


def penalise(table, ndim: int, *, size_penalty: float = 0.0, parsimony: float = 0.0):
    """The table the GA minimises, from raw fitnesses ``table`` (..., 128).

    ``size_penalty`` adds that much per stored number (:func:`n_parameters`). ``parsimony``
    (Ch. XII, items 5-6: prefer the lower order that is as good or only marginally worse) makes
    every genome within ``(1 + parsimony)`` of the row's best fitness as good as the best, less
    a tie-break of at most 1e-3 of it that favours fewer stored numbers: the GA's optimum is then
    the smallest genome within the tolerance. Genomes outside it keep their order. The GA may
    stop on another member of the band; :func:`parsimonious` then takes the smallest."""
    table = jnp.asarray(table)
    params = jnp.asarray([n_parameters(g, ndim) for g in range(N_GENOMES)], table.dtype)
    if size_penalty:
        table = table + float(size_penalty) * params
    if parsimony:
        best = jnp.min(table, axis=-1, keepdims=True)
        floor = best * (1.0 + float(parsimony))
        scale = jnp.maximum(floor, jnp.asarray(1e-30, table.dtype))
        tied = floor + scale * 1e-3 * params / jnp.max(params)
        table = jnp.where(jnp.isfinite(table) & (table <= floor), tied, table)
    return table


def parsimonious(table, found, ndim: int, *, size_penalty: float = 0.0,
                 parsimony: float = 0.0) -> np.ndarray:
    """Parsimony's choice (Ch. XII, items 5-6) after the GA: among the genomes whose fitness
    (``table`` (..., 128), raw, plus ``size_penalty`` per stored number) is within
    ``(1 + parsimony)`` of the genome the GA ``found`` (...), the one storing the fewest numbers
    (:func:`n_parameters`; then the lower fitness, then the lower index). The GA searches,
    this step trims: its result does not depend on whether the GA's population happened to
    meet the smallest genome of the tolerance. ``parsimony = 0`` returns ``found``."""
    found = np.asarray(found, np.int64)
    if not parsimony:
        return found
    table = np.asarray(table, np.float64)
    params = np.asarray([n_parameters(g, ndim) for g in range(N_GENOMES)], np.float64)
    values = table + float(size_penalty) * params if size_penalty else table
    reference = np.take_along_axis(values, found[..., None], axis=-1)
    band = np.isfinite(values) & (values <= reference * (1.0 + float(parsimony)))
    band |= np.arange(N_GENOMES) == found[..., None]  # the GA's own (even when infinite)
    # the fewest numbers, then the lower fitness: a lexicographic key, lowest index on ties
    order = np.lexsort((values, np.broadcast_to(params, values.shape)), axis=-1)
    ranked = np.take_along_axis(band, order, axis=-1)
    return np.take_along_axis(order, np.argmax(ranked, axis=-1)[..., None], axis=-1)[..., 0]


@functools.partial(jax.jit, static_argnames=("family", "width"))
def _rbf_design(u, scale, b, *, family: int, width: int):
    return _rbf_columns(family, u, scale, b, width)


@functools.partial(jax.jit, static_argnums=0)
def _design_of(index: int, lo, hi, x):
    return _design(index, _Box(lo, hi), x)


class FitnessPlan:
    """:func:`fitness_tables` for many batches of data sets on the same points.

    A least-squares genome's fitness depends on the data only through the projection onto the
    column space of its design matrix, and that depends on the points alone. The plan takes each
    least-squares genome's design matrix apart once (QR, then the SVD of the triangular factor
    with numpy's cut-off at the working precision, as :func:`fitness_tables` does; in float64 on
    the host) and keeps an orthonormal basis ``U`` of the kept column space; a batch of data
    sets then costs one matrix product: ``mse = (|y|^2 - |U^T y|^2) / n``, in float64, where the
    difference loses about ``1e-16 |y|^2``. Where the kept columns span every point (rank
    ``n``) the genome fits any data exactly and gets 0 (``"mse"``), or its exact left-out
    values from ``K^-1 = U S^-2 U^T`` (:func:`_interpolant_left_out`; one more product); where
    the rank ``r`` of a wide design (more columns than points) falls short of ``n``, the
    ``n - r`` dropped singular vectors are kept instead (``mse = |W^T y|^2 / n``). The nested
    families (polynomial and trigonometric sizes up to ``n`` columns) share one ``Q``: each
    size of full rank reads a prefix sum of ``|Q^T y|^2``. The interpolation families have
    nothing to factorise and are computed as in :func:`fitness_tables`.

    A pause of the GA with the same points (every pause of a level) then costs a fraction of a
    second instead of the factorisations. Build it with :meth:`build`, which returns ``None``
    when the kept bases would take more than ``max_bytes`` (then use :func:`fitness_tables`).
    Fitnesses agree with :func:`fitness_tables` to its float32 round-off.
    """

    def __init__(self, x, *, max_gene=15, max_basis=None, allow_underdetermined=True,
                 size_penalty=0.0, fitness: str = DEFAULT_FITNESS, parsimony: float = 0.0,
                 n_actions: int = 1, max_bytes: float = 1 << 30):
        check_fitness_options(fitness, size_penalty, parsimony, n_actions=n_actions)
        self.fitness = fitness
        self.parsimony = float(parsimony)
        self.n_actions = int(n_actions)
        x_np = np.asarray(x)
        n_points = x_np.shape[0] if x_np.ndim in (1, 2) else 0
        self.x, _ = _prepare(x, np.zeros((1, n_points)), multi=True)
        self.n, self.ndim = (int(v) for v in self.x.shape)
        self.options = dict(max_gene=int(max_gene),
                            max_basis=None if max_basis is None else int(max_basis),
                            allow_underdetermined=bool(allow_underdetermined))
        self.size_penalty = float(size_penalty)
        self.fits_budget = True
        self._prefix: list[tuple[np.ndarray, list[tuple[int, int]]]] = []
        self._span: list[tuple[int, np.ndarray]] = []
        self._complement: list[tuple[int, np.ndarray]] = []
        self._exact: list[tuple[int, np.ndarray | None]] = []
        self._factorise(max_bytes)
        if self.fits_budget:
            self._join()

    @classmethod
    def build(cls, x, **options) -> FitnessPlan | None:
        plan = cls(x, **options)
        return plan if plan.fits_budget else None

    @property
    def nbytes(self) -> int:
        return int(sum(q.nbytes for q, _ in self._prefix) + self._u.nbytes + self._w.nbytes)

    def _feasible(self, family: int) -> list[int]:
        return [b for b in range(N_SIZES)
                if _feasible(family, b, self.n, self.ndim, **self.options)]

    def _factorise(self, max_bytes: float) -> None:
        n = self.n
        eps = float(jnp.finfo(self.x.dtype).eps)
        box = _box_of(self.x)
        # a wide design's rank from the eigenvalues of phi phi^T (s^2, to about 1e-16 s_max^2:
        # enough to place float32's cut-off, 1e-7 max(n, m) s_max, four times faster than QR
        # and SVD); at float64's cut-off only the SVD can tell
        gram = self.x.dtype == jnp.float32
        used = 0
        widest = {f: n_basis(f * N_SIZES + max(self._feasible(f), default=0), self.ndim)
                  for f in _RBF_FAMILIES}

        def design(index: int) -> np.ndarray:
            family, b = divmod(index, N_SIZES)
            if family in _RBF_FAMILIES:  # one compiled design per family, sliced
                cols = _rbf_design(box.u(self.x), box.rbf_scale(), b, family=family,
                                   width=widest[family])
                return np.asarray(cols, np.float64)[:, :n_basis(index, self.ndim)]
            return np.asarray(_design_of(index, box.lo, box.hi, self.x), np.float64)

        def keep_of(s: np.ndarray, m: int) -> np.ndarray:
            return s > eps * max(n, m) * (s[0] if s.size else 0.0)

        def spend(array: np.ndarray) -> bool:
            nonlocal used
            used += array.nbytes
            self.fits_budget = used <= max_bytes
            return self.fits_budget

        for family in _LSQ_FAMILIES:
            bs = self._feasible(family)
            if family in (POLYNOMIAL, TRIGONOMETRIC):
                nested = [b for b in bs if n_basis(family * N_SIZES + b, self.ndim) < n]
                if nested:
                    q, r = np.linalg.qr(design(family * N_SIZES + max(nested)))
                    if not spend(q):
                        return
                    prefixes = []
                    for b in nested:
                        m = n_basis(family * N_SIZES + b, self.ndim)
                        if keep_of(np.linalg.svd(r[:m, :m], compute_uv=False), m).all():
                            prefixes.append((family * N_SIZES + b, m))
                        else:
                            u, s, _ = np.linalg.svd(r[:m, :m])
                            basis_ = q[:, :m] @ u[:, keep_of(s, m)]
                            if not spend(basis_):
                                return
                            self._span.append((family * N_SIZES + b, basis_))
                    self._prefix.append((q, prefixes))
                bs = [b for b in bs if b not in nested]
            for b in bs:
                index = family * N_SIZES + b
                phi = design(index)
                m = phi.shape[1]
                if m <= n:
                    q, r = np.linalg.qr(phi)
                    if keep_of(np.linalg.svd(r, compute_uv=False), m).all():
                        if m == n:  # square and of full rank: an interpolant
                            u, s, _ = np.linalg.svd(r)
                            u = q @ u
                            inverse = (None if self.fitness == "mse"
                                       else (u / (s * s)[None, :]) @ u.T)
                            if inverse is not None and not spend(inverse):
                                return
                            self._exact.append((index, inverse))
                            continue
                        basis_ = q
                    else:
                        u, s, _ = np.linalg.svd(r)
                        basis_ = q @ u[:, keep_of(s, m)]
                    if not spend(basis_):
                        return
                    self._span.append((index, basis_))
                else:
                    if gram:
                        s2, u = np.linalg.eigh(phi @ phi.T)
                        s, u = np.sqrt(np.maximum(s2[::-1], 0.0)), u[:, ::-1]
                    else:  # phi = R^T Q^T: its left singular vectors are those of R^T (n, n)
                        u, s, _ = np.linalg.svd(np.linalg.qr(phi.T, mode="r").T)
                    keep = keep_of(s, m)
                    if keep.all():  # an interpolant: K^-1 = U S^-2 U^T for its left-out values
                        inverse = None if self.fitness == "mse" else (u / (s * s)[None, :]) @ u.T
                        if inverse is not None and not spend(inverse):
                            return
                        self._exact.append((index, inverse))
                        continue
                    dropped = u[:, ~keep]
                    if not spend(dropped):
                        return
                    self._complement.append((index, dropped))

    def _join(self) -> None:
        def stack(pairs):
            if not pairs:
                return np.zeros((self.n, 0)), np.zeros(0, np.intp), []
            cols = np.concatenate([basis_ for _, basis_ in pairs], axis=1)
            segment = np.repeat(np.arange(len(pairs)), [basis_.shape[1] for _, basis_ in pairs])
            return cols, segment, [index for index, _ in pairs]

        self._u, self._u_segment, self._u_index = stack(self._span)
        self._w, self._w_segment, self._w_index = stack(self._complement)
        self._span, self._complement = [], []

    def tables(self, ys, weights=None) -> jax.Array:
        """Fitness of every genome on the data sets ``ys`` (D, n): (D, 128) ((D / n_actions,
        128) for ``"policy"``), as :func:`fitness_tables` on the plan's points."""
        _, ys_j = _prepare(self.x, ys, multi=True)
        weights_j = None if weights is None else jnp.asarray(weights, self.x.dtype)
        interp = np.array(_tables_impl(self.x, ys_j, weights_j, **self.options,
                                       fitness=self.fitness, n_actions=self.n_actions,
                                       families=_INTERP_FAMILIES), np.float64)
        y = np.asarray(ys, np.float64)
        if self.fitness == "mse":
            table = self._mse(y, interp)
        else:
            table = self._left_out_scores(y, interp, weights)
        out = jnp.asarray(table, self.x.dtype)
        return penalise(out, self.ndim, size_penalty=self.size_penalty,
                        parsimony=self.parsimony)

    def _lsq_indices(self) -> list[int]:
        return [family * N_SIZES + b for family in _LSQ_FAMILIES for b in self._feasible(family)]

    def _mse(self, y: np.ndarray, table: np.ndarray) -> np.ndarray:
        total = np.sum(y * y, axis=1)  # (D,)

        def segment_sums(cols, segment, count):
            c = y @ cols
            out = np.zeros((y.shape[0], count))
            np.add.at(out.T, segment, (c * c).T)
            return out

        for q, prefixes in self._prefix:
            c = y @ q
            cumulative = np.cumsum(c * c, axis=1)
            for index, m in prefixes:
                table[:, index] = total - cumulative[:, m - 1]
        if self._u_index:
            projected = segment_sums(self._u, self._u_segment, len(self._u_index))
            table[:, self._u_index] = total[:, None] - projected
        if self._w_index:
            table[:, self._w_index] = segment_sums(self._w, self._w_segment,
                                                   len(self._w_index))
        table[:, [index for index, _ in self._exact]] = 0.0
        lsq = self._lsq_indices()
        table[:, lsq] = np.maximum(table[:, lsq], 0.0) / self.n
        return table

    def _left_out_scores(self, y: np.ndarray, table: np.ndarray, weights) -> np.ndarray:
        """The least-squares genomes' columns of ``table`` from their fitted and leave-one-out
        values (:func:`_left_out`) on the kept bases: ``y - U U^T y`` and ``1 - h`` from the
        rows of ``U``; for a wide design, the residual ``W W^T y`` and ``1 - h = |row of W|^2``
        with ``W`` its dropped singular vectors. One matrix product per genome."""
        gap_min = _leverage_gap(self.x.dtype)
        score = _Score(self.fitness, self.n_actions)
        weights = None if weights is None else np.asarray(weights, np.float64)

        def put(index, fitted, gap):
            valid = bool(np.all(gap > gap_min))
            left_out = y - (y - fitted) / np.where(gap > 0, gap, 1.0)[None, :]
            table[:, index] = score(y, fitted, left_out, valid, weights, xp=np)

        for q, prefixes in self._prefix:
            c = y @ q
            leverage = np.cumsum(q * q, axis=1)
            for index, m in prefixes:
                put(index, c[:, :m] @ q[:, :m].T, 1.0 - leverage[:, m - 1])
        for cols, segment, indices, spans in ((self._u, self._u_segment, self._u_index, True),
                                              (self._w, self._w_segment, self._w_index, False)):
            if not indices:
                continue
            c = y @ cols
            for g, index in enumerate(indices):
                part = segment == g
                projected = c[:, part] @ cols[:, part].T
                squares = np.sum(cols[:, part] ** 2, axis=1)
                if spans:
                    put(index, projected, 1.0 - squares)
                else:  # the projection onto the dropped vectors is the residual
                    put(index, y - projected, squares)
        for index, inverse in self._exact:  # c_i / (K^-1)_ii: :func:`_interpolant_left_out`
            left_out = y - (y @ inverse) / np.diag(inverse)[None, :]
            table[:, index] = score(y, y, left_out, True, weights, xp=np)
        return table


def fitness_table(x, y, **options) -> jax.Array:
    """Fitness of all 128 genomes on one data set: (128,). Options as for
    :func:`fitness_tables` (by default the leave-one-out error, ``fitness="mse"`` for Eq. 4.8)."""
    y_np = np.asarray(y)
    if y_np.ndim != 1:
        raise ValueError(f"y must have shape (n,), got shape {y_np.shape}")
    return fitness_tables(x, y_np[None, :], **options)[0]


# --------------------------------------------------------------------------------------------
# A single fit
# --------------------------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fit:
    """A fitted approximation: genome, bounding box, and weights (least-squares families) or
    knot values (interpolation families, flat over the (b+2)^N grid, axis 0 fastest)."""

    lo: jax.Array
    hi: jax.Array
    coef: jax.Array
    mse: jax.Array
    index: int = dataclasses.field(metadata=dict(static=True))

    @property
    def family(self) -> int:
        return self.index // N_SIZES

    @property
    def size(self) -> int:
        return self.index % N_SIZES

    @property
    def ndim(self) -> int:
        return int(self.lo.shape[0])

    @property
    def bits(self) -> str:
        return genome_bits(self.index)

    @property
    def n_parameters(self) -> int:
        return n_parameters(self.index, self.ndim)

    def describe(self) -> str:
        return describe(self.index, self.ndim)

    def predict(self, points) -> jax.Array:
        points = jnp.asarray(points, self.coef.dtype)
        if points.ndim == 1 and self.ndim == 1:
            points = points[:, None]
        if points.ndim != 2 or points.shape[1] != self.ndim:
            raise ValueError(f"points must have shape (n, {self.ndim}), got shape {points.shape}")
        return _predict(self, points)


def _design(index: int, box: _Box, x):
    family, b = divmod(index, N_SIZES)
    ndim = x.shape[1]
    if family == POLYNOMIAL:
        return _legendre_columns(box.t(x), b, _multi_indices(ndim, b))
    if family == TRIGONOMETRIC:
        return _trig_columns(box.t(x), b, _trig_codes(ndim, b)[0])
    return _rbf_columns(family, box.u(x), box.rbf_scale(), b, n_basis(index, ndim))


@jax.jit
def _predict(fit: Fit, points):
    """Values at ``points`` (n, N): (n,) for one fit, (D, n) for a fit of several data sets."""
    family, b = divmod(fit.index, N_SIZES)
    box = _Box(fit.lo, fit.hi)
    coef = fit.coef.reshape(-1, fit.coef.shape[-1])
    if family in _INTERP_FAMILIES:
        out = _interp_predict(coef, box.u(points), b, b + 2, family == SPLINE_INTERP)
    else:
        out = coef @ _design(fit.index, box, points).T
    return out.reshape(fit.coef.shape[:-1] + (points.shape[0],))


@functools.partial(jax.jit, static_argnames=("index",))
def _fit_many_impl(x, ys, index: int):
    """Fit genome ``index`` to every row of ``ys`` (D, n): box, coefficients (D, m), MSE (D,)
    and the fitted values at the data points (D, n), with one decomposition for all rows."""
    family, b = divmod(index, N_SIZES)
    box = _box_of(x)
    if family in _INTERP_FAMILIES:
        u = box.u(x)
        values = ys[:, _nearest_knots(u, b, b + 2)]
        pred = _interp_predict(values, u, b, b + 2, family == SPLINE_INTERP)
        return box.lo, box.hi, values, jnp.mean((ys - pred) ** 2, axis=1), pred
    phi = _design(index, box, x)
    resid, (u, s, vt, keep) = _svd_project(phi, ys, phi.shape[1])
    inv_s = jnp.where(keep, 1.0 / jnp.where(keep, s, 1.0), 0.0)
    coef = (vt.T @ (inv_s[:, None] * (u.T @ ys.T))).T
    return box.lo, box.hi, coef, jnp.mean(resid * resid, axis=1), ys - resid


@functools.partial(jax.jit, static_argnames=("index",))
def _held_out_impl(x, ys, index: int):
    family, b = divmod(index, N_SIZES)
    box = _box_of(x)
    score = _Score("press")
    if family in _INTERP_FAMILIES:
        return _interp_errors(ys, box.u(x), b, b + 2, family == SPLINE_INTERP, score)
    phi = _design(index, box, x)
    return _lsq_press(phi, ys, phi.shape[1], score)


def held_out_mse(x, ys, index) -> jax.Array:
    """Leave-one-out mean squared error of genome ``index`` on every data set ``ys`` (D, n):
    (D,), the ``"press"`` entry of :func:`fitness_tables` for that genome alone (``+inf`` where
    the fit interpolates a point)."""
    _check_index(index)
    x, ys = _prepare(x, ys, multi=True)
    return _held_out_impl(x, ys, int(index))


def fit_many(x, ys, index) -> tuple[Fit, jax.Array]:
    """Fit genome ``index`` to several data sets ``ys`` (D, n) on the same points x (n, N).

    Returns a :class:`Fit` whose ``coef`` and ``mse`` have a leading axis ``D`` (its
    ``predict`` returns ``(D, n_points)``) and the fitted values at the data points (D, n)."""
    _check_index(index)
    x, ys = _prepare(x, ys, multi=True)
    lo, hi, coef, mse, pred = _fit_many_impl(x, ys, int(index))
    return Fit(lo=lo, hi=hi, coef=coef, mse=mse, index=int(index)), pred


def fit(x, y, index) -> Fit:
    """Fit genome ``index`` to the data (x (n, N), y (n,)) and return the :class:`Fit`."""
    _check_index(index)
    if np.ndim(y) != 1:
        raise ValueError(f"y must have shape (n,), got shape {np.shape(y)}")
    x, ys = _prepare(x, np.asarray(y)[None, :], multi=True)
    lo, hi, coef, mse, _ = _fit_many_impl(x, ys, int(index))
    return Fit(lo=lo, hi=hi, coef=coef[0], mse=mse[0], index=int(index))
