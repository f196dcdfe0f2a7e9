"""Batched 2-D constant-strength doublet panel method (Dirichlet condition) in JAX.

The aerodynamic model of the morphing-airfoil problem (Lampton, A., 2009, Ch. VIII, Sec. A) is
an inviscid, incompressible, constant-strength doublet panel method with the Dirichlet boundary
condition, Katz & Plotkin, *Low-Speed Aerodynamics* (2nd ed., 2001), Sec. 11.3.2 and their
Program 8. This module solves it for many airfoils at once: the influence matrices of a chunk of
airfoils are built with array operations and solved together (a batched ``jnp.linalg.solve``, or
by refinement around one inverse per group of similar sections), the chunks split over every
local device.
:func:`solve` takes arbitrary node sets; :func:`coefficients` builds NACA 4-digit sections
(:mod:`naca`) inside the compiled core.

Method
------
The airfoil is a closed polygon of ``n`` straight panels between ``n + 1`` nodes that run
clockwise, from the trailing edge along the lower surface to the leading edge and back along the
upper surface (first and last node at the trailing edge; they may differ, an open edge). Panel
``j`` runs from node ``j`` to node ``j + 1``, has length ``l_j`` and carries a constant doublet
strength ``mu_j``; its collocation point is its midpoint ``c_j``.

Influence of a unit doublet panel at a point, in the panel's own coordinates (``x`` along the
panel from its first node, ``z`` normal, panel length ``x2``; Program 8)::

    phi = -(1/2pi) [atan2(z, x - x2) - atan2(z, x)]

The bracket is the signed angle the panel subtends at the point, computed here without the
rotation into panel coordinates as ``atan2(r1 x r2, r1 . r2)`` with ``r1``, ``r2`` the vectors
from the panel's two nodes to the point (the same number; one ``atan2`` instead of two). A panel's
influence at its own midpoint is ``1/2`` (the limit from inside the body).

Wake: one semi-infinite doublet panel from the trailing edge downstream along ``+x`` (the chord
direction, as in Program 8), with influence ``-(1/2pi) atan2(z_w, -x_w)``, ``(x_w, z_w)`` the
point relative to the edge (Program 8's ``-0.15916 * DTHW`` with ``DTHW = -atan(z_w/x_w)``, the
same number upstream of the edge; ``atan2`` stays right at the few midpoints a cambered open edge
puts just downstream of it). The Kutta condition ``mu_w = mu_upper_TE - mu_lower_TE =
mu_{n-1} - mu_0`` removes the wake unknown: its influence column is added to the last column and
subtracted from the first (Program 8 keeps ``mu_w`` as an extra unknown with the row
``-mu_1 + mu_M - mu_w = 0``; the solutions are the same).

Open trailing edge (the NACA standard, C = 0.1015): Program 8 assumes a closed contour. Here the
wake starts at the middle of the gap between the first and last node, and the two halves of the
gap (from the last node to the middle, from the middle to the first node) are doublet panels
carrying the strength of the panel next to them, ``mu_{n-1}`` and ``mu_0``: the contour is closed,
the potential jumps by ``mu_w`` exactly where the wake leaves, no unknown is added, and a
symmetric section stays exactly symmetric (a wake from the last node, as in Program 8, would not
be). A closed edge has zero-length halves and is Program 8's case. Without the halves, the gap,
which is several times longer than the cosine-spaced panels next to it, would leave the interior
open and the solution wrong near the edge. The gap's own pressures are not integrated (Eq.
8.6-8.7 integrate the two surfaces), so the open edge keeps a pressure drag of about 0.001 that
does not fall with the panel count (the missing base force); with ``closed_te`` it tends to zero.

Dirichlet condition (the total potential inside the body is constant): at every collocation
point ``sum_j A_ij mu_j = -phi_inf(c_i)`` with ``phi_inf = x cos(alpha) + z sin(alpha)``
(freestream speed 1), the potential measured from the trailing edge (``x``, ``z`` relative to the
middle of the gap). The rows of ``A`` sum to 1 (the closed contour subtends a full turn at a
point inside it: 1/2 from the panel under the point, 1/2 from the others; the wake adds and
subtracts), so the choice of origin only shifts every ``mu`` by one constant and changes no
velocity. It matters in float32: the systems have condition numbers of about 500-600, the
smallest singular value belongs to the circulation (lift) and its left singular vector sits on
the equations of the few panels at the trailing edge, where ``x`` is close to 1 and its rounding
(half an ulp of 1) would move cl by about 2e-5; measured from the edge the right-hand side is
small and exact there, and float32 cl agrees with float64 to a few 1e-6 (160 panels). Because
the matrix does not depend on ``alpha``, an airfoil with several angles is solved once for the
two right-hand sides of the freestream along ``x`` and along ``z``, and ``mu(alpha) =
cos(alpha) mu_x + sin(alpha) mu_z``: many angles of one airfoil cost one factorisation; an
airfoil with one angle is solved for that freestream alone. Two solvers: ``"direct"`` solves
each system with ``jnp.linalg.solve`` (LAPACK ``getrf``/``trsm`` on the CPU, with partial
pivoting, which picks no row exchanges for these diagonally heavy matrices); ``"refine"`` (the
default of :func:`coefficients`) sorts the sections so that neighbours are alike, inverts one
matrix in 128 (Gauss-Jordan elimination with partial pivoting in XLA operations, no LAPACK call)
and refines the others' solutions around it (``mu <- mu + M (rhs - A mu)``, matrix products
only), which settles to round-off in two or three steps for neighbouring grid sections, and
hands any section that does not settle to the direct solver.

Outside the body the total potential is ``-mu`` (plus a constant), so the tangential velocity
is the derivative of the doublet strength along the surface. As in Program 8, ``(mu_{j+1} -
mu_j) / ((l_j + l_{j+1}) / 2)`` is the derivative between neighbouring midpoints; at a midpoint
the two neighbouring differences are combined with the second-order weights of the unequal
spacing (one-sided at the first and last panel), and ``Cp = 1 - q_t^2``.

Forces (dissertation Eq. 8.6-8.9), as panel sums of the midpoint pressures (``dx_j``, ``dz_j``
the panel's node-to-node components; on the clockwise contour this is exactly the midpoint rule
of the integrals)::

    Cn = (1/c) int (Cp_lower - Cp_upper) dx               = -sum_j Cp_j dx_j
    Ca = (1/c) int (Cp_upper dy_u/dx - Cp_lower dy_l/dx) dx =  sum_j Cp_j dz_j
    cl = Cn cos(alpha) - Ca sin(alpha)
    cd = Cn sin(alpha) + Ca cos(alpha)

The pressure-integrated ``cd`` of an inviscid method is close to zero (d'Alembert); it is
reported as computed, discretisation error included. Pitching moment, **nose-up positive**
(the usual convention), about a point ``(x_r, 0)`` on the chord line::

    cm = sum_j Cp_j [(x_j - x_r) dx_j + z_j dz_j]           (x_j, z_j: the panel midpoint)

reported about the leading edge (``cm_le``, ``x_r = 0``, the dissertation's ``cm_le``) and the
quarter chord (``cm_c4``, ``x_r = 1/4``). A lifting section has ``cm_le`` close to ``-cl/4``. The
circulation gives the Kutta-Joukowski lift ``cl_kj = -2 mu_w`` as an independent check of the
pressure integration (not in the dissertation).

Conventions
-----------
* Coordinates and coefficients use a reference length of 1 (the NACA chord): for other node
  sets, scale the nodes to unit chord (or divide the forces by the chord, and the moments by its
  square). The moment reference points are ``(0, 0)`` and ``(0.25, 0)``. ``alpha`` is in
  degrees, measured from the ``x`` axis; the freestream is ``(cos alpha, sin alpha)``.
* Dtypes follow the inputs (:func:`batched.float_dtype`): float32 by default; with
  ``jax_enable_x64`` on, float64 for float64 inputs and for Python numbers alone (float32
  arrays keep float32).
* Differentiable: :func:`coefficients` and :func:`solve` accept tracers (``jax.jit``,
  ``jax.grad``, ``jax.vmap``). Traced values skip the host-side checks (the concrete inputs
  are still checked), the default solver is then the direct one (the refinement's
  ``while_loop`` cannot be reverse-differentiated, and a traced call cannot hand an unsettled
  system on), and a small traced batch is not padded. Reverse mode is the adjoint of the
  solve: ``jnp.linalg.solve`` is a ``jax.lax.custom_linear_solve`` that reuses the LU factors
  for the transposed system, so the factorisation itself is never differentiated; the
  influence coefficients' ``atan2`` has a derivative of 0 where a panel meets its own
  collocation point (:func:`linalg.atan2`). Concrete calls compute what they did before.
* ``atan2`` of the influence coefficients is, in float32, a polynomial after reduction to
  ``[0, 1]`` (:func:`linalg.atan2`; XLA's CPU ``atan2`` took most of the matrix build); float64
  uses ``jnp.arctan2``. Node-to-midpoint vectors are formed from node differences, so that no
  rounded midpoint coordinate enters the short trailing-edge panels' geometry.
* float32 round-off: cl within about 1e-5 of float64 (a few 1e-6 typically); cp within a few
  1e-4 at the shortest panels (the differences of ``mu`` over the leading-edge panels).
* The batch is processed in chunks of ``chunk`` airfoils by the executor of :mod:`batched`: a
  Python loop calls one compiled core per chunk (the last chunk is padded with copies of its
  first airfoil), so memory stays bounded by the chunk (about ``chunk * n^2`` matrix entries)
  whatever the batch size and the compiled core is reused for every batch of the same panel
  count. Batches smaller than ``chunk`` use the next power of two (at least 8), which bounds
  the number of compilations.
* Devices: the refinement's chunks are split over every local device (``devices`` of
  :func:`coefficients` and :func:`solve`), one chunk per device per call (``jax.shard_map``;
  the sharded program has no LAPACK custom call). A single CPU device runs the chunks one
  after the other (XLA spreads only its largest loops over the other cores), so the airfoil
  tables use every core fully only when JAX has one CPU device per core:
  ``XLA_FLAGS=--xla_force_host_platform_device_count=N``, set by the user before JAX starts (as
  for the learner; the package does not set it). The chunks, their padding and the results do
  not depend on the device count. The direct solves stay on the default device, one chunk at
  a time: two of jaxlib's batched LAPACK factorisations running at once can deadlock on XLA's
  intra-op thread pool, and several CPU devices run programs asynchronously. Up to
  :data:`batched.IN_FLIGHT` refinement calls are dispatched ahead of the one read back.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from . import batched, linalg, naca

__all__ = [
    "Coefficients",
    "coefficients",
    "influence_matrix",
    "memory_bytes",
    "solve",
]

_INV_2PI = 1.0 / (2.0 * math.pi)
# The refinement solver (_solve_refined_inverse): systems per shared inverse, most steps, the
# relative error estimate at which a system counts as converged, and the bounds on the
# contraction in that estimate.
_GROUP = 128
_REFINE_STEPS = 12
_REFINE_TOL = {"float32": 3e-6, "float64": 1e-13}
_RHO = (0.05, 0.5)
SOLVERS = ("refine", "direct")


class Coefficients(NamedTuple):
    """Results of :func:`solve` / :func:`coefficients`, each of the broadcast batch shape ``S``.

    ``cp`` is ``S + (n_panels,)`` (at the panel midpoints, in node order) or ``None`` when it was
    not asked for. Coefficients per unit reference length (the chord of a NACA section).
    """

    cl: jax.Array  # lift coefficient (pressure integration, Eq. 8.8)
    cd: jax.Array  # pressure drag coefficient (Eq. 8.9), close to zero
    cm_le: jax.Array  # pitching moment about the leading edge, nose-up positive
    cm_c4: jax.Array  # pitching moment about the quarter chord, nose-up positive
    cl_kj: jax.Array  # Kutta-Joukowski lift from the wake doublet (circulation), a check
    cp: jax.Array | None  # pressure coefficients at the panel midpoints


# --------------------------------------------------------------------------- the method


def _influence(nodes: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(..., n, n)`` doublet influence matrix with the wake folded in by the Kutta condition.

    Also returns the ``x`` and ``z`` offsets ``(..., n)`` of the collocation points from the
    trailing edge (for the right-hand side).
    """
    x, z = nodes[..., 0], nodes[..., 1]
    n = x.shape[-1] - 1
    # vector from the first node j of every panel to every collocation point i, (..., n, n),
    # formed from node differences: a rounded midpoint near x = 1 would move by half an ulp of
    # 1, a sizeable fraction of the short trailing-edge panels in float32; the vector from the
    # second node is that minus the panel (the collocation points stay at least half a panel
    # from every node, so the difference does not cancel)
    x1 = _from_nodes(_midpoints_exact(x), x[..., None, :-1])
    z1 = 0.5 * (z[..., :-1, None] + z[..., 1:, None]) - z[..., None, :-1]
    px = jnp.diff(x, axis=-1)[..., None, :]
    pz = jnp.diff(z, axis=-1)[..., None, :]
    # the trailing edge: the middle of the (possibly open) gap between the first and last node
    x0, xn = x[..., :1], x[..., -1:]
    z0, zn = z[..., :1], z[..., -1:]
    dx0, dz0 = _to_midpoints(x0, x), _to_midpoints(z0, z)  # from node 0, (..., n)
    dxn, dzn = _to_midpoints(xn, x), _to_midpoints(zn, z)  # from node n
    dxt, dzt = 0.5 * (dx0 + dxn), 0.5 * (dz0 + dzn)  # from the trailing edge
    # semi-infinite wake doublet from the trailing edge along +x
    aw = linalg.atan2(dzt, -dxt, scale=-_INV_2PI, fused=True)
    # an open edge: the two halves of the gap carry the strengths of the panels next to them
    # (no influence when the edge is closed)
    gap_upper = _subtended(dxn, dzn, dxt, dzt)
    gap_lower = _subtended(dxt, dzt, dx0, dz0)
    # angle subtended by panel j (nodes j, j + 1) at point i, 1/2 on the diagonal: one
    # elementwise expression, so that XLA writes the matrix in a single pass (the cross
    # product of the two node vectors is that of the first with the panel)
    row = jnp.arange(n)[:, None]
    col = jnp.arange(n)[None, :]
    a = _subtended(x1, z1, x1 - px, z1 - pz, diagonal=row == col, cross=z1 * px - x1 * pz)
    # the Kutta condition mu_w = mu_{n-1} - mu_0: the wake column added to the last column
    # and subtracted from the first, with the gap halves; as updates of the two columns in
    # place (folded into the expression above, these per-row terms were evaluated for every
    # entry, a third of the build)
    a = a.at[..., 0].add(gap_lower - aw).at[..., n - 1].add(gap_upper + aw)
    return a, dxt, dzt


def _midpoints_exact(c: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The midpoints of ``c`` ``(..., n + 1)`` as ``hi + lo`` exactly: ``(..., n, 1)`` each."""
    s = c[..., :-1] + c[..., 1:]
    b = s - c[..., :-1]
    lo = (c[..., :-1] - (s - b)) + (c[..., 1:] - b)  # the rounding error of the sum
    return 0.5 * s[..., None], 0.5 * lo[..., None]


def _from_nodes(mid: tuple[jax.Array, jax.Array], origin: jax.Array) -> jax.Array:
    """``midpoint_i - origin_j`` from :func:`_midpoints_exact`: the difference of nearby
    values is exact, and the rounding error of the midpoint comes back through ``lo``."""
    hi, lo = mid
    return (hi - origin) + lo


def _to_midpoints(origin: jax.Array, c: jax.Array) -> jax.Array:
    """Coordinate differences ``midpoint_i - origin``: ``(..., n, m)`` for ``origin (..., 1|n, m)``.

    ``c`` holds the node coordinates ``(..., n + 1)``; ``origin`` broadcasts against
    ``(..., n, 1)`` (``(..., 1, m)`` for all nodes, ``(..., 1)`` for one).
    """
    if origin.ndim == c.ndim:  # one origin per batch entry: (..., 1) -> (..., n)
        return 0.5 * ((c[..., :-1] - origin) + (c[..., 1:] - origin))
    return 0.5 * ((c[..., :-1, None] - origin) + (c[..., 1:, None] - origin))


def _subtended(x1: jax.Array, z1: jax.Array, x2: jax.Array, z2: jax.Array,
               diagonal: jax.Array | None = None, cross: jax.Array | None = None
               ) -> jax.Array:
    """Influence ``-(1/2pi) angle`` of a unit doublet panel at a point.

    ``(x1, z1)`` and ``(x2, z2)`` are the vectors from the panel's first and second node to the
    point; the angle from the first to the second is the bracket of Program 8's formula. Where
    ``diagonal`` holds, the point is the panel's own midpoint and the influence is its limit
    from inside, 1/2: the two vectors point in opposite directions, and the cross product is
    set to -0 so that the angle is exactly -pi rather than a sign decided by round-off (inside
    the one elementwise expression, so that the matrix is written in a single pass).
    ``cross``: the cross product ``x1 z2 - z1 x2`` when the caller has a cheaper form of it.
    """
    if cross is None:
        cross = x1 * z2 - z1 * x2
    if diagonal is not None:
        cross = jnp.where(diagonal, jnp.asarray(-0.0, cross.dtype), cross)
    return linalg.atan2(cross, x1 * x2 + z1 * z2, scale=-_INV_2PI, fused=True)


def _solve_direct(a: jax.Array, rhs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """LU with partial pivoting per system (LAPACK ``getrf`` + ``trsm`` on the CPU)."""
    return jnp.linalg.solve(a, rhs), jnp.ones(a.shape[0], bool)


def _solve_refined_inverse(a: jax.Array, rhs: jax.Array, group: int,
                           heads: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """``a mu = rhs`` for a chunk of similar systems: iterative refinement around one inverse.

    The chunk's systems are taken in groups of ``group`` consecutive ones; the inverse ``M`` of
    each group's first matrix preconditions the others: ``mu <- mu + M (rhs - a mu)`` from
    ``mu = M rhs``. For neighbouring sections the error contracts by the spectral radius of
    ``I - M a``, about 1e-3 per 0.3 % of camber and 1e-2 per 0.16 % of thickness at 160
    panels, so a few steps reach round-off: two products per step instead of a factorisation
    per system. A system's error after an update ``dx`` is about
    ``|dx| rho / (1 - rho)`` (relative to the solution) for the contraction ``rho``; it has
    converged once that is below ``_REFINE_TOL``, a tenth of the round-off floor
    ``cond(a) eps`` in float32 (about 3e-5 at 160 panels) that a factorisation has too.
    ``rho`` is the ratio of the last two updates, clipped to ``_RHO``: the first ratios can
    understate the contraction that follows by a factor of four for unlike sections, and the
    upper bound keeps systems at the round-off floor, where the ratio is noise, converged
    (the first update, with no ratio, takes the upper bound). Steps stop when
    every system of the chunk has converged, or after ``_REFINE_STEPS``; systems that do not
    contract well enough to get there (unlike sections in one group) are reported, and the
    caller solves them directly.

    ``M`` is formed explicitly, in XLA operations only: the inverse of each group's first
    matrix comes from :func:`linalg.inverse` (Gauss-Jordan with partial pivoting, no LAPACK
    call) and is applied as a matrix product, so that the program
    can run on several CPU devices at once (two of jaxlib's batched LAPACK calls at once can
    deadlock, see :mod:`batched`), and without OpenBLAS (with its default threads, the
    triangular solves of a 160 x 256 right-hand side took about 16 ms here instead of 0.6 ms).
    Systems that do not settle within ``_REFINE_STEPS`` are reported, for
    the caller to solve directly. ``M``'s own round-off (about ``cond(a) eps``) only slows the
    contraction a little; the accuracy is set by the residual ``rhs - a mu``. ``heads``
    ``(q, n, n)``: the groups' first matrices, when the caller has built them apart (so that
    ``a`` has one consumer, see :func:`_coefficients`); else they are sliced from ``a``.
    """
    c, n = a.shape[0], a.shape[-1]
    if heads is None:
        heads = a.reshape(c // group, group, n, n)[:, 0]
    inverse = jax.vmap(linalg.inverse)(heads)  # (q, n, n)

    def precondition(r):
        return jnp.einsum("qij,qgjk->qgik", inverse, r)

    return _refine(a, rhs, group, precondition)


def _refine(a: jax.Array, rhs: jax.Array, group: int,
            precondition) -> tuple[jax.Array, jax.Array]:
    """The refinement steps of :func:`_solve_refined_inverse` for a preconditioner ``M r``.

    ``precondition`` maps ``(q, group, n, k)`` residuals to ``M`` times them, ``M`` the
    inverse (applied somehow) of each group's first matrix."""
    c, n = a.shape[0], a.shape[-1]
    k = rhs.shape[-1]
    q = c // group
    ga = a.reshape(q, group, n, n)
    gb = rhs.reshape(q, group, n, k)
    tol = _REFINE_TOL[jnp.dtype(a.dtype).name]

    def size(dx, x):
        return (jnp.max(jnp.abs(dx), axis=(-2, -1))
                / jnp.maximum(jnp.max(jnp.abs(x), axis=(-2, -1)), jnp.finfo(a.dtype).tiny))

    def going(state):
        _, error, _, step = state
        return (step < _REFINE_STEPS) & jnp.any(error > tol)

    def refine(state):
        x, _, last, step = state
        dx = precondition(gb - jnp.einsum("qgij,qgjk->qgik", ga, x))
        x = x + dx
        update = size(dx, x)
        # the error left, update * rho / (1 - rho), with the contraction rho taken from the
        # last two updates but at least _RHO[0] (the first ratios can understate it) and at
        # most _RHO[1] (at the round-off floor the ratio is noise)
        rho = jnp.clip(update / jnp.maximum(last, jnp.finfo(a.dtype).tiny), *_RHO)
        return x, update * rho / (1.0 - rho), update, step + 1

    x0 = precondition(gb)
    inf = jnp.full(ga.shape[:2], jnp.inf, a.dtype)
    x, error, _, _ = jax.lax.while_loop(going, refine, (x0, inf, inf, jnp.int32(0)))
    return x.reshape(c, n, k), (error <= tol).reshape(c)


def _coefficients(nodes: jax.Array, alpha: jax.Array, with_cp: bool,
                  group: int = 0) -> tuple[Coefficients, jax.Array]:
    """Solve a chunk: ``nodes`` ``(C, n + 1, 2)``, ``alpha`` ``(C, K)`` in radians.

    ``group`` 0 solves every system directly; otherwise by refinement in groups of that many
    (:func:`_solve_refined_inverse`, no LAPACK call). Returns the coefficients and which systems
    converged."""
    x, z = nodes[..., 0], nodes[..., 1]
    xm = 0.5 * (x[..., :-1] + x[..., 1:])
    zm = 0.5 * (z[..., :-1] + z[..., 1:])
    ddx = jnp.diff(x, axis=-1)
    ddz = jnp.diff(z, axis=-1)
    length = jnp.sqrt(ddx**2 + ddz**2)

    a, dxt, dzt = _influence(nodes)
    # the free stream's potential measured from the trailing edge (the closed contour's rows
    # sum to 1, so a constant only shifts mu by that constant) keeps the right-hand side exact
    # where the lift is decided (module docstring); one angle per section: that free stream,
    # one right-hand side; several: the unit free streams along x and along z, combined per
    # angle after the solve
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)  # (C, K)
    single = alpha.shape[-1] == 1
    if single:
        rhs = -(dxt * ca + dzt * sa)[..., None]  # (C, n, 1)
    else:
        rhs = -jnp.stack([dxt, dzt], axis=-1)  # (C, n, 2)
    if group:
        # the groups' first matrices built again from their nodes (1/group of the work): were
        # they sliced from ``a``, ``a`` would have two consumers, and XLA would then keep the
        # divide inside the arctangent out of the fusion that writes ``a`` (a divide is too
        # dear to duplicate), writing and reading back a second matrix per section
        heads = _influence(nodes[::group])[0]
        mu, converged = _solve_refined_inverse(a, rhs, group, heads)  # (C, n, k)
    else:
        mu, converged = _solve_direct(a, rhs)

    # derivative of mu along the surface at the midpoints (Program 8's differences)
    h = 0.5 * (length[..., :-1] + length[..., 1:])  # (C, n - 1) midpoint-to-midpoint arc
    g = jnp.diff(mu, axis=-2) / h[..., None]  # (C, n - 1, k)
    hb, hf = h[..., :-1, None], h[..., 1:, None]
    inner = (hf * g[..., :-1, :] + hb * g[..., 1:, :]) / (hb + hf)
    dmu = jnp.concatenate([g[..., :1, :], inner, g[..., -1:, :]], axis=-2)  # (C, n, k)

    mu_w = mu[:, -1, :] - mu[:, 0, :]  # (C, 1 | 2)
    if single:
        q = dmu[:, None, :, 0]  # (C, 1, n)
        cl_kj = -2.0 * mu_w
    else:
        q = ca[..., None] * dmu[:, None, :, 0] + sa[..., None] * dmu[:, None, :, 1]  # (C, K, n)
        cl_kj = -2.0 * (ca * mu_w[:, None, 0] + sa * mu_w[:, None, 1])
    cp = 1.0 - q**2
    ddx_, ddz_ = ddx[:, None, :], ddz[:, None, :]
    cn = -jnp.sum(cp * ddx_, axis=-1)
    cax = jnp.sum(cp * ddz_, axis=-1)
    cm_le = jnp.sum(cp * (xm[:, None, :] * ddx_ + zm[:, None, :] * ddz_), axis=-1)
    cm_c4 = jnp.sum(cp * ((xm[:, None, :] - 0.25) * ddx_ + zm[:, None, :] * ddz_), axis=-1)
    out = Coefficients(
        cl=cn * ca - cax * sa,
        cd=cn * sa + cax * ca,
        cm_le=cm_le,
        cm_c4=cm_c4,
        cl_kj=cl_kj,
        cp=cp if with_cp else None,
    )
    return out, converged


@partial(jax.jit, static_argnames=("with_cp", "group"))
def _core_nodes(nodes: jax.Array, alpha: jax.Array, with_cp: bool,
                group: int = 0) -> tuple[Coefficients, jax.Array]:
    return _coefficients(nodes, alpha, with_cp, group)


@partial(jax.jit, static_argnames=("n_panels", "closed_te", "with_cp", "group"))
def _core_naca(params: jax.Array, alpha: jax.Array, n_panels: int, closed_te: bool,
               with_cp: bool, group: int = 0) -> tuple[Coefficients, jax.Array]:
    nodes = naca.coordinates(params[:, 0], params[:, 1], params[:, 2], n_panels, closed_te)
    return _coefficients(nodes, alpha, with_cp, group)


# --------------------------------------------------------------------------- batching


class _Plan(NamedTuple):
    shape: tuple[int, ...]  # broadcast result shape S
    perm: tuple[int, ...]  # airfoil axes of S first, then the angle-only axes
    airfoils: int  # number of distinct airfoils (product of the airfoil axes)
    angles: int  # angles per airfoil (product of the angle-only axes)


def _plan(airfoil_shape: tuple[int, ...], alpha_shape: tuple[int, ...]) -> _Plan:
    """Split the broadcast shape into airfoil axes and axes along which only alpha varies."""
    try:
        shape = tuple(np.broadcast_shapes(airfoil_shape, alpha_shape))
    except ValueError:
        raise ValueError(f"alpha_deg: shape {alpha_shape} does not broadcast with the airfoil "
                         f"batch shape {airfoil_shape}") from None
    padded = (1,) * (len(shape) - len(airfoil_shape)) + tuple(airfoil_shape)
    angle_axes = tuple(d for d in range(len(shape)) if padded[d] == 1 and shape[d] != 1)
    airfoil_axes = tuple(d for d in range(len(shape)) if d not in angle_axes)
    return _Plan(shape, airfoil_axes + angle_axes,
                 math.prod(shape[d] for d in airfoil_axes),
                 math.prod(shape[d] for d in angle_axes))


def _chunk_size(chunk: int, airfoils: int, angles: int, n_panels: int,
                traced: bool = False) -> int:
    """Airfoils per compiled call (:func:`batched.chunk_size`; ``traced``: a small traced batch
    unpadded), fewer when each has more angles than panels, so that the per-angle arrays
    ``(chunk, angles, n)`` stay below the matrices."""
    batched.check_chunk(chunk)
    if angles > n_panels:
        chunk = max(1, chunk * n_panels // angles)
    return batched.chunk_size(chunk, airfoils, traced)


def _run(core, inputs: jax.Array, alpha: jax.Array, size: int, plan: _Plan, n_panels: int,
         with_cp: bool, direct_core=None, order: np.ndarray | None = None,
         devices=None) -> Coefficients:
    """Call ``core(inputs[chunk], alpha[chunk])`` chunk by chunk (:func:`batched.run`) and
    reassemble shape ``S``.

    ``core`` returns the coefficients and which systems converged; those that did not are
    recomputed with ``direct_core`` (``None``: ``core`` is a direct core, with LAPACK calls,
    nothing to check; its chunks run one at a time on the default device). A refinement core
    (no LAPACK call) runs one chunk per device of ``devices``. ``order`` permutes the airfoils
    for the solve and is undone afterwards."""
    if inputs.shape[0] == 0 or plan.angles == 0:  # an empty batch
        empty = jnp.zeros(plan.shape, alpha.dtype)
        cp = jnp.zeros(plan.shape + (n_panels,), alpha.dtype) if with_cp else None
        return Coefficients(empty, empty, empty, empty, empty, cp)
    joined = batched.run(core, (inputs, alpha), size, fallback=direct_core,
                         concurrent=direct_core is not None, devices=devices, order=order)
    shape, perm = plan.shape, plan.perm
    inverse = tuple(int(i) for i in np.argsort(perm))
    permuted = tuple(shape[d] for d in perm)

    def back(v: jax.Array) -> jax.Array:
        extra = v.shape[2:]
        v = v.reshape(permuted + extra)
        return jnp.asarray(v.transpose(inverse + tuple(range(len(shape), len(shape) + len(extra)))))

    return jax.tree_util.tree_map(back, joined)


def _alpha_radians(alpha_deg: ArrayLike, plan: _Plan, dtype: jnp.dtype) -> jax.Array:
    a = jnp.broadcast_to(jnp.asarray(alpha_deg, dtype=dtype), plan.shape)
    a = a.transpose(plan.perm).reshape(plan.airfoils, plan.angles)
    return jnp.deg2rad(a)


# --------------------------------------------------------------------------- public API


def influence_matrix(nodes: ArrayLike) -> jax.Array:
    """The ``(..., n, n)`` system matrix of node sets ``(..., n + 1, 2)`` (wake folded in).

    Row ``i`` is the potential at collocation point ``i`` (inside limit) of unit doublets on
    each panel, the wake's influence added to column ``n - 1`` and subtracted from column 0 (the
    Kutta condition). Not chunked; for inspection and tests.
    """
    nodes = jnp.asarray(nodes)
    if not jnp.issubdtype(nodes.dtype, jnp.inexact):
        nodes = nodes.astype(jnp.result_type(float))
    return _influence(nodes)[0]


def solve(nodes: ArrayLike, alpha_deg: ArrayLike = 0.0, *, chunk: int = 128,
          with_cp: bool = True, solver: str = "direct", devices=None) -> Coefficients:
    """Panel solution of arbitrary airfoils given by their nodes.

    Parameters
    ----------
    nodes : array ``B + (n + 1, 2)``
        Panel nodes ``(x, z)`` of each airfoil, clockwise from the lower trailing-edge point to
        the upper one (module docstring), reference length 1. ``n >= 3``.
    alpha_deg : array broadcastable with ``B``
        Angle of attack in degrees. Where ``alpha_deg`` has axes along which the nodes do not
        vary, each airfoil is factorised once for all its angles.
    chunk : int
        Airfoils per compiled call (bounds the memory; see the module docstring).
    with_cp : bool
        Whether to return the midpoint pressure coefficients (``False`` saves
        ``S * n`` entries of memory).
    solver : str
        ``"direct"`` (an LU per airfoil; the default here, where nothing is known about how
        alike the airfoils are, and traceable under ``jax.jit``) or ``"refine"`` (refinement
        around one inverse per group of consecutive airfoils, for batches of similar ones; see
        :func:`coefficients`; a traced call cannot hand a system the refinement did not settle
        to the direct solve, :mod:`batched`, so ``"direct"`` is the choice under ``jax.jit``).
    devices : sequence of devices, optional
        Where the ``"refine"`` solver's chunks run, one chunk per device at a time (default:
        every local device; see :func:`coefficients`). The result does not depend on them.

    Returns
    -------
    Coefficients
        Arrays of the broadcast shape ``S`` of ``B`` and ``alpha_deg`` (``cp``: ``S + (n,)``).
    """
    nodes = jnp.asarray(nodes)
    if nodes.ndim < 2 or nodes.shape[-1] != 2 or nodes.shape[-2] < 4:
        raise ValueError(f"nodes: expected shape (..., n + 1, 2) with n >= 3 panels, "
                         f"got {nodes.shape}")
    dtype = batched.float_dtype(nodes, alpha_deg)
    plan = _plan(nodes.shape[:-2], np.shape(alpha_deg))
    n = nodes.shape[-2] - 1
    flat = nodes.astype(dtype).reshape((plan.airfoils,) + nodes.shape[-2:])
    size = _chunk_size(chunk, plan.airfoils, plan.angles, n, batched.is_traced(nodes, alpha_deg))
    group = _group(solver, size)
    core = partial(_core_nodes, with_cp=with_cp, group=group)
    direct = partial(_core_nodes, with_cp=with_cp) if group else None
    return _run(core, flat, _alpha_radians(alpha_deg, plan, dtype), size, plan, n, with_cp,
                direct, devices=devices)


def _group(solver: str, size: int) -> int:
    if solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
    return math.gcd(size, _GROUP) if solver == "refine" and size > 1 else 0


def memory_bytes(n_panels: int, sections: int = 1, *, angles: int = 1, chunk: int = 128,
                 itemsize: int = 8, devices: int = 1) -> float:
    """An estimate of the peak memory of :func:`coefficients` for ``sections`` sections of
    ``n_panels`` panels (``angles`` angles each), before anything is allocated.

    A compiled chunk of ``C`` sections (:func:`_chunk_size`: at least 8, the padding of a small
    batch) holds two dense ``(n, n)`` matrices per section, the influence matrix and the
    solve's working copy (the direct solve's LU factors, or the refinement's residual
    products), and one per group of the refinement (the group's inverse): ``(2 C + 1) n^2``
    numbers of ``itemsize`` bytes, for each chunk running at once (one per device). XLA's own
    memory analysis of the compiled core gave 2.14 matrices per section at ``C = 8``, 200 to
    800 panels, float64 (``(2 C + 1) / C = 2.125``); ``--panels 20000`` asked XLA for 54 GB,
    this gives 54.4 GB. The vectors (``O(C n)``) are left out.
    """
    n = int(n_panels)
    size = _chunk_size(int(chunk), max(int(sections), 1), max(int(angles), 1), n)
    running = min(math.ceil(max(int(sections), 1) / size), max(int(devices), 1))
    return float(running * (2 * size + 1) * n * n * int(itemsize))


def coefficients(thickness: ArrayLike, camber: ArrayLike = 0.0, location: ArrayLike = 0.4,
                 alpha_deg: ArrayLike = 0.0, n_panels: int = 160, *, chunk: int = 128,
                 closed_te: bool = False, with_cp: bool = True, check: bool = True,
                 solver: str | None = None, devices=None) -> Coefficients:
    """Panel solution of NACA 4-digit sections (:mod:`naca`) at angles of attack.

    ``thickness`` (% chord), ``camber`` (% chord), ``location`` of maximum camber (fraction of
    chord) and ``alpha_deg`` (degrees) broadcast to the result shape ``S``; each section is
    factorised once for all the angles along axes where only ``alpha_deg`` varies. ``n_panels``
    (even, >= 20) cosine-spaced panels, ``closed_te`` the thickness form (standard open edge by
    default). The geometry is generated inside the compiled core, chunk by chunk. ``check``
    validates the section parameters on the host first (:func:`naca.validate`; it needs
    concrete values). The learning problem's state limits are :func:`naca.check_limits`.

    ``solver=None`` (the default) is ``"refine"`` for concrete inputs and ``"direct"`` for traced
    ones (under ``jax.jit``, ``jax.grad``, ``jax.vmap``; module docstring: the gradient is the
    adjoint of the direct solve); traced inputs skip ``check``, the concrete ones are checked.
    ``solver="refine"`` sorts the sections by thickness, location and camber and
    solves each group of 128 neighbours by iterative refinement around the inverse of the
    group's first matrix (:func:`_solve_refined_inverse`; the inverse by Gauss-Jordan
    elimination in XLA operations): neighbouring sections have nearly the same matrix, so a few
    matrix products replace a factorisation per section. A section whose refinement does not
    settle to round-off within the step limit is solved directly, so the result is the direct
    solution's to round-off either way. ``solver="direct"`` factorises every section (and,
    without ``check``, can be traced under ``jax.jit``).

    The refinement's chunks are split over ``devices`` (default: every local device of the
    default backend, ``jax.local_devices()``), one chunk per device at a time
    (``jax.shard_map``): on a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` set
    before JAX starts gives ``N`` devices, one per core, and the airfoil tables then use every
    core (a single CPU device runs the program on one core). The chunks and their padding do
    not depend on the device count, and neither do the results (each device runs the
    one-device program on its chunk). The direct solves (``solver="direct"`` and the
    refinement's fallback) run on the default device.
    """
    traced = batched.is_traced(thickness, camber, location, alpha_deg)
    if check:  # traced values are not known on the host: a value the check accepts for them
        naca.validate(batched.concrete(thickness, 12.0), batched.concrete(camber, 0.0),
                      batched.concrete(location, 0.4), n_panels)
    if solver is None:
        solver = "direct" if traced else "refine"
    dtype = batched.float_dtype(thickness, camber, location, alpha_deg)
    t, m, p = jnp.broadcast_arrays(*(jnp.asarray(v, dtype=dtype)
                                     for v in (thickness, camber, location)))
    plan = _plan(t.shape, np.shape(alpha_deg))
    params = jnp.stack([t, m, p], axis=-1).reshape(plan.airfoils, 3)
    size = _chunk_size(chunk, plan.airfoils, plan.angles, n_panels, traced)
    group = _group(solver, size)
    core = partial(_core_naca, n_panels=n_panels, closed_te=closed_te, with_cp=with_cp,
                   group=group)
    direct, order = None, None
    if group:
        direct = partial(_core_naca, n_panels=n_panels, closed_te=closed_te, with_cp=with_cp)
        host = np.asarray(params)
        order = np.lexsort((host[:, 1], host[:, 2], host[:, 0]))  # thickness, location, camber
    return _run(core, params, _alpha_radians(alpha_deg, plan, dtype), size, plan, n_panels,
                with_cp, direct, order, devices)
