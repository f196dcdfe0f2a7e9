"""Batched 3-D constant-strength source-doublet panel method (Dirichlet condition) in JAX.

The aerodynamic model of the morphing-wing problem (Lampton, A., 2009, Ch. IX; SPEC-ENVS Sec.
6.3) is the inviscid, incompressible panel method of Katz & Plotkin, *Low-Speed Aerodynamics*
(2nd ed., 2001), Sec. 12.5 and their Program 14: source and doublet quadrilaterals on both
surfaces of the thick wing, the Dirichlet condition, one wake panel per spanwise strip with the
Kutta condition, and the mirror image of the half-wing; beyond Program 14, the doublet strength
is reconstructed linearly along the chord of each panel, and the collocation points sit at the
middle of their strips in the spanwise spacing's parameter, which makes CL converge to within
1 % at 420 panels (Discretisation, below). This module
solves it for many wings at once: the influence matrices of a chunk of configurations are built
with array operations and the chunk's systems are solved together. :func:`solve` takes any
:class:`wingmesh.Mesh`; :func:`coefficients` builds the wing of :func:`wingmesh.mesh` from its
parameters inside the compiled core.

Conventions
-----------
Axes ``x`` downstream, ``y`` to starboard, ``z`` up (:mod:`wingmesh`); free stream of unit speed
``Q = (cos alpha, 0, sin alpha)``: the angle of attack turns the free stream, not the mesh.
Panel normals ``n`` point out of the wing. Reference area ``S``: the planform area of the whole
wing; reference length ``c_ref``: the mean aerodynamic chord; moments about the root leading
edge (the origin), nose up positive.

Method
------
The perturbation potential ``phi`` outside the wing is represented by sources ``sigma`` and
doublets ``mu`` on the surface (Green's identity, Katz & Plotkin Sec. 9.2)::

    phi(P) = sum_j mu_j D_j(P) + sum_j sigma_j S_j(P) + sum_w mu_w D_w(P)
    D_j(P) = (1/4pi) int_j d/dn (1/r) dA = Omega_j(P) / 4pi,    S_j(P) = -(1/4pi) int_j dA / r

``Omega_j`` is the solid angle the panel subtends at ``P``, positive on the side its normal
points to, so ``phi`` jumps by ``mu`` through a doublet panel (``+mu/2`` just outside, ``-mu/2``
just inside). The **Dirichlet condition** makes the perturbation potential zero inside the body,
so that ``mu = phi`` on the surface and ``sigma = d phi/dn = -n . Q`` (no flow through the
surface; Katz & Plotkin write ``sigma = n . Q`` with the opposite signs of ``S`` and ``mu``). At
the collocation point ``P_i`` of every panel, approached from inside::

    sum_j (D_ij mu_j + M_ij mu'_j) + sum_w D_iw mu_w = sum_j S_ij (n_j . Q),      D_ii = -1/2

**Collocation points**: a surface panel's lies on the line from the midpoint of its inboard edge
to that of its outboard edge, at its strip's fraction ``f_s`` (0 inboard, 1 outboard): the
middle of the strip in the parameter of the spanwise spacing (:func:`wingmesh.span_fractions`;
for the default ``"full-cosine"`` strips ``eta = (1 - cos(pi t)) / 2``, the middle in ``t``),
where the load, smooth in that parameter, is best sampled; a cap panel's is the mean of its
corners, and so is every panel's of a mesh without fractions.

**Chordwise reconstruction**: on surface panel ``j`` the doublet strength is ``mu_j + mu'_j
dual_j . (Q - P_j)``, with ``mu'_j`` the derivative along the strip's line of collocation points
(second-order differences of the unknowns, the distances along the surface through the points
where the line crosses the shared edges; one-sided over three points at the two trailing-edge
panels) and ``dual_j`` the vector of the panel's tangent plane with a unit component along that
line and none along the span, so that the strength is constant along the panel's span. Its
influence adds the moment ``M_ij = (1/4pi) int_j dual_j . (Q - P_j) d/dn (1/r) dA = ((P_i - P_j)
. dual_j) D_ij + (z / 4pi) dual_j . grad_P int_j dA / r``, the in-plane gradient being ``sum_e
ln((r_a + r_b + d_e) / (r_a + r_b - d_e)) (n x t_e)`` (the source's edge logarithms); its
columns go onto the unknowns of ``mu'_j``. Constant strength on the caps; the sources are
constant (``n . Q`` is constant on a flat panel). With constant strengths the chordwise error is
first order (Discretisation).

Influence of a panel, from its four true corners ``c_1..c_4`` (no projection; ``R_k = P -
c_k``):

* doublet: the solid angle of the two triangles ``(1, 2, 3)`` and ``(1, 3, 4)`` by van Oosterom &
  Strackee, ``tan(Omega/2) = R_a . (R_b x R_c) / (r_a r_b r_c + (R_a . R_b) r_c + (R_a . R_c) r_b
  + (R_b . R_c) r_a)``, the two half-angles summed through the product of the complex numbers
  ``den + i num`` (one ``atan2`` per coefficient; ``|Omega| < 2 pi`` away from the panel itself).
  Panels that share an edge share its corners exactly, so the doublet sheet is watertight: the
  doublet coefficients of the closed body sum to ``-1`` at every point inside. For a point and a
  panel of the same strip the same solid angle is summed edge by edge instead
  (:func:`_doublet_by_edges`) in coordinates about the strip's trailing-edge node: near the
  trailing edge the two surfaces are a few 1e-4 chords apart and the panels long and thin, where
  the triangle formula loses float32 accuracy to cancellation and the lift would move by 1e-4.
* source (Hess & Smith; Katz & Plotkin Eq. 10.89): ``int dA / r = sum_edges s_e L_e - z Omega``
  with ``L_e = ln((r_a + r_b + d_e) / (r_a + r_b - d_e))`` the integral of ``1/r`` along the edge
  of length ``d_e``, ``s_e = R_a . (n x t_e)`` the distance of the foot of ``P`` from the edge's
  line in the panel's mean plane (positive inside), ``z = (P - centre) . n`` the height over the
  plane. Exact for a flat panel; for a slightly warped one the in-plane distances are measured in
  the mean plane.

No far-field approximation is used: every coefficient is evaluated exactly. In a vectorised
array program an approximation for distant panels saves nothing unless the near pairs are
gathered apart, and at this mesh's proportions (strips up to a metre wide on wings of 5-12 m)
few pairs are far by Program 14's measure; the exact form also stays accurate in float32 at
these distances (the cancellation of the edge terms costs ``eps r / d`` of a coefficient that is
itself of order ``d / r``). The pairs are computed 32 collocation points at a time, so that the
intermediate arrays stay in the cache (:func:`_pairs`).

**Mirror image**: the half-wing ``y >= 0`` and its image ``y <= 0`` carry the same ``mu`` and
``sigma`` (the flow is symmetric), so every coefficient is the panel's influence at the point
plus its influence at the point's image ``(x, -y, z)`` (reflection maps the panel onto its image
and its outward normal onto the image's). The root section has no panels (the two halves meet
there) and no cap; the tip is closed by a flat cap (:mod:`wingmesh`).

**Wake**: strip ``s`` sheds one flat doublet panel from its trailing-edge segment straight
downstream along ``+x`` (the root chord, as Program 14), semi-infinite: its solid angle is that
of the spherical triangle of the directions to the segment's two ends and to ``+x``
(:func:`_wake_influence`; a finite panel of 20-50 spans adds a starting vortex whose effect is
``(1 / length)^2`` small, and its far corners' large coordinates cost float32 its accuracy near
the trailing edge). Its strength is fixed by the **Kutta condition**: ``mu_w`` is the jump of the
reconstructed strength at the point ``T`` of the strip's trailing edge at its fraction ``f_s``,
``[mu + mu' dual . (T - P)]_upper - [...]_lower``, which removes the unknown: its influence
column goes onto the six unknowns of that expression.

**Solvers**: the matrix does not depend on ``alpha``; each configuration has its own ``alpha``
and one right-hand side (the source matrix is contracted with ``n . Q`` row block by row block,
never stored). ``"gmres"`` (the default): GMRES right-preconditioned by the inverses of the
strip blocks, 10-20 matrix-vector products to a residual of 1e-6 (float32; 1e-12 float64)
instead of an LU's ``2 N^3 / 3`` flops, in XLA operations only, so that chunks run on several
CPU devices at once (:func:`_solve_gmres`); a system it does not settle is solved again
directly. ``"direct"``: LU with partial pivoting per configuration (LAPACK ``getrf`` on the
default device; LAPACK calls on two CPU devices at once deadlock, as :mod:`batched` explains).

Velocities and forces
---------------------
On the surface ``phi = mu``, and the total potential at the collocation points is ``Phi = mu + Q
. r``. The surface velocity at the collocation points is the surface gradient of ``Phi``, taken
by differences along the
chordwise line of panels (around the leading edge from the lower to the upper surface) and along
the spanwise line, as in Program 14: the derivative at a panel combines the two neighbouring
differences with the second-order weights of unequal spacing, the neighbours' distance measured
along the surface (through the midpoint of the edge they share); one-sided at the trailing edge
(the upper and lower panels there are not neighbours) and at the tip; at the root the neighbour
is the image panel (same ``Phi``, twice the distance to the root edge). The two directional
derivatives (along the panel's chordwise line at ``f_s`` and its spanwise midline, not
orthogonal on a swept or tapered mesh) give the gradient in the tangent plane, and ``Cp = 1 -
|grad Phi|^2``, moved along the span to the panel's centre by its derivative along the strips'
line of points (second order, also at the tip). (Program
14 differences ``mu`` and adds the free stream's tangential part, the same in the limit; but
``d mu / dn = sigma`` is not zero, so a difference across the curved leading edge, where the
line of collocation points cuts through the nose, picks it up, and with 20 panels per surface
it made the leading-edge ``Cp`` of a 6 % section -8 instead of -0.8. The total potential's
normal derivative is zero.)

Panel forces ``dF = -Cp A n`` (per dynamic pressure; ``A n = (c_3 - c_1) x (c_4 - c_2) / 2``)
summed over the surface panels and doubled for the image (the cap's force is along ``y``, which
the image cancels, so its pressure is not integrated)::

    CL = (F_z cos alpha - F_x sin alpha) / S,   CD_pressure = (F_x cos alpha + F_z sin alpha) / S
    Cm = sum (z dF_x - x dF_z) / (S c_ref)

``span_load`` is each strip's section lift over the reference chord, ``c cl / c_ref`` (the
strip's lift per unit span ``dy``), so that ``CL = (2 c_ref / S) sum_s span_load_s dy_s``.

**Induced drag** (Trefftz plane; SPEC-ENVS decision: a coarse constant-panel code's pressure
drag is unreliable, CD = CDi): far downstream the wake is the trace of the trailing edge in the
``y-z`` plane carrying the potential jump ``Gamma(s)``, the circulation, with ``Gamma_s =
mu_w,s`` at the point ``T`` of strip ``s``'s trailing edge; its trailing vortices form a sheet of
strength ``gamma = -dGamma/ds`` along the trace. ``Gamma`` is taken piecewise linear between the
strips' values (and their images), zero at the tips, so that ``gamma`` is constant on each
interval ``k`` between knots, and the drag is the energy of the sheet's cross flow::

    CDi = (2 / S) D / rho,   D / rho = -(1 / 4 pi) sum_k sum_l gamma_k gamma_l I_kl,
    I_kl = int_k int_l ln|P - Q| ds dt

equivalently ``D = -(rho / 2) int Gamma w_n ds`` with ``w_n`` the normal velocity the sheet
induces on itself. ``I_kk = l^2 (ln l - 3/2)`` and, for neighbouring intervals (collinear, or
nearly), ``G(l_k + l_l) - G(l_k) - G(l_l)`` with ``G(u) = u^2 ln(u) / 2 - 3 u^2 / 4``; the other
pairs by 6 x 6 Gauss-Legendre points on the true geometry (dihedral included). For the elliptic
load this gives ``e = 1`` to 5e-4 with 10 cosine-spaced strips; placing concentrated trailing
vortices at the strip edges and evaluating ``w`` at the strip centres instead (the common
vortex-lattice Trefftz sum) overestimates ``e`` by 6 % there. The same circulation gives the
Kutta-Joukowski lift ``CL_kj = (4 / S) sum_s Gamma_s dy_s`` (a check of the pressure
integration) and the load ``span_load_kj = 2 Gamma / c_ref``. ``CL_CD = CL / CDi`` is the
learning metric.

Accuracy and dtypes
-------------------
float32 by default, float64 when ``jax_enable_x64`` is on and an input is float64 or the inputs
are Python numbers (:func:`batched.float_dtype`). Differentiable: traced inputs (``jax.jit``,
``jax.grad``, ``jax.vmap``) skip the host-side checks, solve directly by default (GMRES's
``while_loop`` cannot be reverse-differentiated) and take the adjoint of that solve
(``jnp.linalg.solve``'s ``custom_linear_solve``, the LU factors reused for the transposed
system); the lengths of collapsed edges and panels and of a Trefftz point paired with itself
have a derivative of 0 (:func:`_length`), as has ``atan2`` at a panel's own point
(:func:`linalg.atan2`), so that the ``where`` that replaces those values passes no NaN on.
Concrete calls compute what they did before. ``atan2`` of
the float32 influence coefficients is the polynomial of :func:`linalg.atan2`. float32 CL agrees
with float64 (same inputs) to about 2e-4 on the level-1 grid (3e-5 before the chordwise
reconstruction, whose moments add round-off); the systems' sensitive equations are the
trailing-edge panels' (see the doublet above). The Trefftz ``e`` of rectangular wings is within
a few per cent of lifting-line theory.

Discretisation (``benchmarks/panel3d_convergence.py``): halving every panel of the default mesh
(20 x 10 to 40 x 20) moves CL by 0.45-0.94 % on the five test wings (NACA 0012 and 2412,
aspect ratios 1.7-9.6, sweeps up to 25 deg), and the next halving by 0.03-0.69 %. Each of the
three departures from constant strengths at the panel centres is needed: with constant
strengths the method converges at about first order in both directions (the perturbation
potential the doublets carry has a slope of about ``-1`` along the chord at the trailing edge;
in 2-D the doublet-only formulation of :mod:`panel2d`, which carries the total potential, is
second order on the same panels), and with half-cosine strips the pressure load at the swept
root, where the wing kinks into its image, converges slowly. A doublet-only formulation is no
way out in 3-D: it carries the free stream's potential ``x cos(alpha)``, which changes along the
span wherever the trailing edge is swept, as strips of constant strength (10 strips put its CL
up to 16 % above this one's).

Batching (:mod:`batched`, the executor :mod:`panel2d` uses too): the batch is processed in
chunks of ``chunk`` configurations (the last padded with copies of its first, sliced on the
host, so that one compiled program serves every chunk); with several devices each GMRES call
runs one chunk per device, up to :data:`batched.IN_FLIGHT` calls dispatched ahead of the one
read back; the direct (LAPACK) chunks run one at a time on the default device. Memory is about
``12 chunk N^2`` bytes (float32) per chunk running at once, ``N`` the panel count.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from . import batched, linalg, wingmesh

__all__ = [
    "SOLVERS",
    "Coefficients",
    "coefficients",
    "influence",
    "memory_bytes",
    "solve",
]

_INV_4PI = 1.0 / (4.0 * math.pi)
_TRIANGLES = ((0, 1, 2), (0, 2, 3))  # the two triangles of a panel's solid angle
# their edges: (start corner, end corner, triangle), triangle by triangle
_EDGES = np.array([(a, b, t) for t, tri in enumerate(_TRIANGLES)
                   for a, b in zip(tri, tri[1:] + tri[:1], strict=True)])
# Collocation points per block of the influence computation (:func:`_pairs`).
_ROW_BLOCK = 32
# GMRES (:func:`_solve_gmres`): most steps, and the residual it stops at (relative to the
# right-hand side; the true residual must meet linalg.GMRES_CHECK times it to count as solved).
_GMRES_STEPS = 60
_GMRES_TOL = {"float32": 1e-6, "float64": 1e-12}
SOLVERS = ("gmres", "direct")


class Coefficients(NamedTuple):
    """Results of :func:`solve` / :func:`coefficients`, each with the broadcast batch shape ``S``.

    Per strip ``S + (n_span,)``; ``cp`` ``S + (n_span, 2 n_chord)`` (the surface panels in the
    mesh's layout, the cap excluded) or ``None``.
    """

    CL: jax.Array  # lift coefficient, pressure integration, both halves, S the planform area
    CDi: jax.Array  # induced drag coefficient, Trefftz plane
    CD_pressure: jax.Array  # pressure-integrated drag, for reference
    CL_CD: jax.Array  # CL / CDi, the learning metric
    Cm: jax.Array  # pitching moment about the root leading edge, nose up positive, c_ref = MAC
    CL_kj: jax.Array  # Kutta-Joukowski lift from the wake circulation (a check of CL)
    span_load: jax.Array  # c cl / c_ref per strip, from the panel pressures
    span_load_kj: jax.Array  # 2 Gamma / c_ref per strip, from the wake circulation
    y: jax.Array  # spanwise centre of each strip (m)
    cp: jax.Array | None  # pressure coefficient per surface panel


# --------------------------------------------------------------------------- influence


def _length(squared: jax.Array) -> jax.Array:
    """``sqrt(squared)`` of sums of squares, with the derivative 0 (not infinite) where they
    are 0 (a collapsed edge or panel, a point paired with itself), where the callers replace
    the value: an infinite derivative there would make the gradient through that ``where``
    NaN. The same values as ``jnp.sqrt``."""
    positive = squared > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _components(v: jax.Array):
    return v[..., 0], v[..., 1], v[..., 2]


class _Panels(NamedTuple):
    """Per-panel constants, each a tuple of ``(x, y, z)`` arrays ``(..., N)`` (or an array)."""

    corners: tuple  # 4 corners
    normal: tuple
    v123: tuple  # (c2 - c1) x (c3 - c1): triple product of the first triangle
    v134: tuple  # (c3 - c1) x (c4 - c1)
    inward: tuple  # 4 in-plane unit normals n x t_e of the edges (zero for a collapsed edge)
    length: tuple  # 4 edge lengths
    height: jax.Array  # (centre - c1) . n, so that z = (P - c1) . n - height


def _panels(corners: jax.Array) -> _Panels:
    """The constants of panels with corners ``(..., N, 4, 3)``."""
    c = [_components(corners[..., k, :]) for k in range(4)]
    area_vector = _cross(_sub(c[2], c[0]), _sub(c[3], c[1]))
    norm = _length(_dot(area_vector, area_vector))
    norm = jnp.where(norm > 0.0, norm, 1.0)  # a collapsed panel (a cap of zero size): no normal
    normal = tuple(v / norm for v in area_vector)
    inward, length = [], []
    for k in range(4):
        edge = _sub(c[(k + 1) % 4], c[k])
        d = _length(_dot(edge, edge))
        safe = jnp.where(d > 0.0, d, 1.0)
        inward.append(_cross(normal, tuple(v / safe for v in edge)))
        length.append(d)
    centre = tuple(0.25 * (c[0][i] + c[1][i] + c[2][i] + c[3][i]) for i in range(3))
    return _Panels(tuple(c), normal, _cross(_sub(c[1], c[0]), _sub(c[2], c[0])),
                   _cross(_sub(c[2], c[0]), _sub(c[3], c[0])), tuple(inward), tuple(length),
                   _dot(_sub(centre, c[0]), normal))


def _expand(panels):
    """Insert the point axis: panel constants ``(..., N)`` -> ``(..., 1, N)`` (any pytree)."""
    return jax.tree_util.tree_map(lambda v: v[..., None, :], panels)


def _influence(point: tuple, panels: _Panels, with_source: bool, linear: tuple | None = None):
    """Doublet (and source) influence ``(..., M, N)`` of unit panels at points ``(..., M, 1)``.

    ``point`` holds the ``(x, y, z)`` arrays ``(..., M, 1)``, ``panels`` the constants
    ``(..., 1, N)``. Returns ``(D, S)`` of the module docstring (``S`` is ``None`` without
    ``with_source``); with ``linear`` (the panels' collocation points, chordwise dual
    directions and the dual's components along the four edges' inward normals, expanded like
    ``panels``; it needs ``with_source``) also the two parts ``(arm, zterm)`` of the doublet's
    chordwise moment, ``M = arm D + zterm`` (module docstring)."""
    r_vec = [tuple(p - c for p, c in zip(point, corner, strict=True))
             for corner in panels.corners]
    r = [jnp.sqrt(_dot(v, v)) for v in r_vec]
    d12, d13, d23 = _dot(r_vec[0], r_vec[1]), _dot(r_vec[0], r_vec[2]), _dot(r_vec[1], r_vec[2])
    d14, d34 = _dot(r_vec[0], r_vec[3]), _dot(r_vec[2], r_vec[3])
    num1 = _dot(r_vec[0], panels.v123)
    num2 = _dot(r_vec[0], panels.v134)
    den1 = r[0] * r[1] * r[2] + d12 * r[2] + d13 * r[1] + d23 * r[0]
    den2 = r[0] * r[2] * r[3] + d13 * r[3] + d14 * r[2] + d34 * r[0]
    omega = 2.0 * linalg.atan2(num1 * den2 + num2 * den1, den1 * den2 - num1 * num2)
    doublet = _INV_4PI * omega
    if not with_source:
        return doublet, None
    edges = 0.0
    slope = 0.0  # the in-plane gradient of int dA / r along the dual direction
    for k in range(4):
        rs = r[k] + r[(k + 1) % 4]
        d = panels.length[k]
        line = jnp.log1p(2.0 * d / (rs - d))
        edges = edges + _dot(r_vec[k], panels.inward[k]) * line
        if linear is not None:
            slope = slope + linear[2][k] * line
    z = _dot(r_vec[0], panels.normal) - panels.height
    source = -_INV_4PI * (edges - z * omega)
    if linear is None:
        return doublet, source
    arm = _dot(_sub(point, linear[0]), linear[1])
    return doublet, source, (arm, _INV_4PI * z * slope)


def _doublet_by_edges(r_vec: list, triangles: list) -> jax.Array:
    """Doublet influence ``Omega / 4 pi`` of panels, summed edge by edge (robust close by).

    The same solid angle as :func:`_influence`'s (the two triangles ``(1, 2, 3)`` and
    ``(1, 3, 4)``), computed for each flat triangle from its edges. With ``s`` the distance of
    the foot ``F`` of ``P`` on the triangle's plane from an edge's line (positive inside),
    ``xi`` the position of a corner along the edge from the foot of the perpendicular and ``z``
    the height of ``P`` over the plane, the right triangle from ``F`` to the perpendicular's
    foot and out to the corner subtends (by integrating ``|z| / r^3`` in polar coordinates
    about ``F``)::

        atan(xi / s) - atan(xi |z| / (s r)) = arg[(s^2 r + xi^2 |z|)(r + |z|) + i xi s rho^2]

    (``rho^2 = xi^2 + s^2``, ``r`` the distance to the corner), and the triangle's solid angle is
    ``sign(z)`` times the sum over its edges of the difference between their two corners. Every
    factor is a product of well-conditioned lengths, so that a point close to a long thin panel
    (the upper trailing-edge panel seen from the lower one) keeps float32 accuracy, where the
    triangle formula of :func:`_influence` loses it to cancellation (its numerator and
    denominator are then both small against their terms). Costs six ``atan2`` per pair.

    ``r_vec`` holds the vectors ``P - c_k`` from the four corners to the points as ``(x, y, z)``
    arrays, ``triangles`` the panels' :func:`_triangle_constants`, broadcasting against them.
    """
    stacked = tuple(jnp.stack([v[i] for v in r_vec]) for i in range(3))  # (4, ...) each
    r = jnp.sqrt(_dot(stacked, stacked))
    normal, tangent, inward, length = triangles
    first = np.array([t[0] for t in _TRIANGLES])
    z = _dot(tuple(v[first] for v in stacked), normal)  # (2, ...): height over each plane
    sign, height = jnp.sign(z), jnp.abs(z)
    edges = jnp.asarray(_EDGES)

    def edge(k, omega):  # one edge at a time: one copy of the arithmetic to compile
        start, stop, triangle = edges[k, 0], edges[k, 1], edges[k, 2]
        to_start = tuple(v[start] for v in stacked)
        s = _dot(to_start, tuple(v[k] for v in inward))
        xi = -_dot(to_start, tuple(v[k] for v in tangent))
        re_a, im_a = _edge_corner(xi, s, r[start], height[triangle])
        re_b, im_b = _edge_corner(xi + length[k], s, r[stop], height[triangle])
        # arg(b) - arg(a) = arg(b conj(a)); each in [-pi/2, pi/2], the difference in (-pi, pi)
        return omega + sign[triangle] * linalg.atan2(im_b * re_a - re_b * im_a,
                                                     re_b * re_a + im_b * im_a)

    omega = jax.lax.fori_loop(0, len(_EDGES), edge, jnp.zeros_like(r[0]))
    return _INV_4PI * omega


def _triangle_constants(corners: list) -> tuple:
    """Per panel, for its triangles ``(1, 2, 3)`` and ``(1, 3, 4)`` (:data:`_EDGES`): the unit
    normals ``(2, ...)`` and, for the six edges, the unit directions, in-plane inward normals
    (``(x, y, z)`` tuples of ``(6, ...)`` arrays) and lengths ``(6, ...)``, zeros where
    collapsed; ``corners`` the four corners as ``(x, y, z)`` arrays."""
    c = tuple(jnp.stack([corner[i] for corner in corners]) for i in range(3))  # (4, ...)
    a, b, d = (tuple(v[np.array(k)] for v in c) for k in zip(*_TRIANGLES, strict=True))
    normal = _cross(_sub(b, a), _sub(d, a))
    size = _length(_dot(normal, normal))
    normal = tuple(v / jnp.where(size > 0.0, size, 1.0) for v in normal)
    edge = _sub(tuple(v[_EDGES[:, 1]] for v in c), tuple(v[_EDGES[:, 0]] for v in c))
    length = _length(_dot(edge, edge))
    tangent = tuple(v / jnp.where(length > 0.0, length, 1.0) for v in edge)
    inward = _cross(tuple(v[_EDGES[:, 2]] for v in normal), tangent)
    return normal, tangent, inward, length


def _near_blocks(points: jax.Array, corners: jax.Array) -> jax.Array:
    """:func:`_doublet_by_edges` of each strip's panels at its own points, ``(C, n_span, strip,
    strip)`` (the self entries 0), for points ``(C, n_span, strip, 3)`` and corners ``(C, n_span,
    strip, 4, 3)`` in coordinates about each strip's origin. All strips at once (a ``lax.map``
    over them was slower: the blocks are small); the panel constants are computed once, before
    (the optimisation barrier keeps XLA from recomputing them for every pair)."""
    size = points.shape[2]
    triangles = _triangle_constants([_components(corners[..., k, :]) for k in range(4)])
    triangles = jax.lax.optimization_barrier(
        jax.tree_util.tree_map(lambda v: v[..., None, :], triangles))
    r_vec = [_components(points[..., :, None, :] - corners[..., None, :, k, :])
             for k in range(4)]
    return jnp.where(np.eye(size, dtype=bool), 0.0, _doublet_by_edges(r_vec, triangles))


def _sub(a: tuple, b: tuple) -> tuple:
    return tuple(x - y for x, y in zip(a, b, strict=True))


def _edge_corner(xi: jax.Array, s: jax.Array, r: jax.Array, height: jax.Array):
    """Real and imaginary parts of ``(s^2 r + xi^2 |z|)(r + |z|) + i xi s (xi^2 + s^2)``."""
    return (s * s * r + xi * xi * height) * (r + height), xi * s * (xi * xi + s * s)


def _wake_influence(to_inner: tuple, to_outer: tuple) -> jax.Array:
    """Doublet influence of semi-infinite wake panels at points.

    Panel ``k`` is the strip ``inner_k + s (outer_k - inner_k) + t x``, ``0 <= s <= 1``,
    ``t >= 0``, normal up for ``outer_y > inner_y``; ``to_inner`` and ``to_outer`` are the
    vectors ``P - inner_k`` and ``P - outer_k`` as ``(x, y, z)`` arrays. Seen from ``P`` its two
    rays end at the same point of the unit sphere, the direction ``+x``, so its solid angle is
    that of the spherical triangle of the directions to ``inner``, ``+x`` and ``outer``: van
    Oosterom & Strackee with unit vectors (no far corner, whose large coordinates would cost
    float32 its accuracy near the trailing edge).
    """
    def unit(v):
        r = jnp.sqrt(_dot(v, v))
        return tuple(x / r for x in v)

    a, b = unit(to_inner), unit(to_outer)  # normalised; the far vertex's is -x
    num = a[1] * b[2] - a[2] * b[1]  # the triple product a . ((-x) cross b)
    den = 1.0 + _dot(a, b) - a[0] - b[0]
    return _INV_4PI * 2.0 * linalg.atan2(num, den)


def _mirrored(point: tuple) -> tuple:
    return point[0], -point[1], point[2]


class _Layout(NamedTuple):
    """What :func:`_system` hands on to the forces besides the matrices."""

    points: jax.Array  # (C, N, 3) collocation points
    fraction: jax.Array  # (C, n_span): where in its strip each strip's points lie (spanwise)
    kutta: jax.Array  # (C, n_span, 6): each wake strength's coefficients on the unknowns ...
    kutta_columns: np.ndarray  # (n_span, 6): ... of these panels


def _collocation(corners: jax.Array, fraction: jax.Array, n_surface: int) -> jax.Array:
    """Collocation points ``(C, N, 3)`` of panels ``(C, N, 4, 3)``: a surface panel's on the
    line from the midpoint of its inboard edge to that of its outboard edge, at its strip's
    ``fraction`` ``(C, n_span)``; a cap panel's at the mean of its corners."""
    c, n_span = fraction.shape
    surface = corners[:, :n_surface].reshape(c, n_span, -1, 4, 3)
    inner = 0.5 * (surface[..., 0, :] + surface[..., 1, :])
    outer = 0.5 * (surface[..., 3, :] + surface[..., 2, :])
    points = inner + fraction[:, :, None, None] * (outer - inner)
    return jnp.concatenate([points.reshape(c, n_surface, 3),
                            jnp.mean(corners[:, n_surface:], axis=-2)], axis=1)


def _chordwise(corners: jax.Array, points: jax.Array, fraction: jax.Array,
               normal: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The chordwise reconstruction of the doublet strength on surface panels ``(C, n_span,
    strip, 4, 3)`` with collocation points ``(C, n_span, strip, 3)`` and normals (same).

    Returns the weights ``(C, n_span, strip, 5)`` of the derivative along the strip's line of
    collocation points on the unknowns at offsets ``-2..2`` (second order; one-sided at the two
    trailing-edge panels), the distances measured along the surface through the point where
    the line crosses the shared edge; and the dual direction ``(C, n_span, strip, 3)`` of each
    panel, the vector of its tangent plane with a unit component along the line and none along
    the spanwise direction, so that the reconstruction ``mu_j + dmu/dl (dual . (Q - P_j))`` is
    constant along the span of the panel."""
    f = fraction[:, :, None, None]
    c1, c2, c3, c4 = (corners[..., k, :] for k in range(4))
    back, front = c1 + f * (c4 - c1), c2 + f * (c3 - c2)

    def distance(a, b):
        return jnp.sqrt(jnp.sum((a - b) ** 2, axis=-1))

    h = distance(points[..., :-1, :], front[..., :-1, :]) + distance(back[..., 1:, :],
                                                                     points[..., 1:, :])
    hm, hp = h[..., :-1], h[..., 1:]
    zero = jnp.zeros_like(hm)
    inner = jnp.stack([zero, -hp / (hm * (hm + hp)), (hp - hm) / (hm * hp),
                       hm / (hp * (hm + hp)), zero], axis=-1)
    zero = jnp.zeros_like(h[..., 0])
    first = jnp.stack([zero, zero, *_one_sided(h[..., 0], h[..., 0] + h[..., 1])], axis=-1)
    w0, w1, w2 = _one_sided(h[..., -1], h[..., -1] + h[..., -2])
    last = jnp.stack([-w2, -w1, -w0, zero, zero], axis=-1)
    weights = jnp.concatenate([first[..., None, :], inner, last[..., None, :]], axis=-2)
    along = _tangential(front - back, normal)
    span = _tangential(0.5 * (c3 + c4) - 0.5 * (c1 + c2), normal)
    across = jnp.cross(span, normal)
    dual = across / jnp.sum(across * along, axis=-1, keepdims=True)
    return weights, dual


def _shifted(v: jax.Array, offset: int) -> jax.Array:
    """``v[..., i - offset]`` at ``i`` along the last axis, zero where out of range."""
    if offset == 0:
        return v
    pad = [(0, 0)] * (v.ndim - 1)
    if offset > 0:
        return jnp.pad(v[..., :-offset], pad + [(offset, 0)])
    return jnp.pad(v[..., -offset:], pad + [(0, -offset)])


def _system(nodes: jax.Array, mirror: bool, weights: jax.Array | None = None,
            fraction: jax.Array | None = None):
    """The system of a chunk of node grids ``(C, n_span + 1, 2 n_chord + 1, 3)``.

    Returns the system matrix ``(C, N, N)`` (the doublets with their chordwise reconstruction
    and the Kutta-folded wake); the source matrix ``(C, N, N)``, or with ``weights`` ``(C, N)``
    only its product with them, ``(C, N)`` (the right-hand side, without forming the matrix);
    the panel constants; the corners ``(C, N, 4, 3)``; and the :class:`_Layout`.
    """
    n_span, n_nodes = nodes.shape[-3] - 1, nodes.shape[-2]
    n_chord = (n_nodes - 1) // 2
    corners = wingmesh.panel_corners(nodes, mirror)
    panels = _panels(corners)
    strip_size = 2 * n_chord
    n_surface = n_span * strip_size
    c, n = corners.shape[0], corners.shape[1]
    if fraction is None:
        fraction = jnp.full((c, n_span), 0.5, nodes.dtype)
    points = _collocation(corners, fraction, n_surface)  # (C, N, 3)

    # the chordwise reconstruction, in coordinates about each strip's trailing-edge node (its
    # distances near the trailing edge are a few 1e-4 chords; see below)
    origin = nodes[:, :-1, 0, :]  # (C, n_span, 3)
    caps = [np.full(n_chord, n_span - 1)] + ([] if mirror else [np.zeros(n_chord, int)])
    point_strip = np.concatenate([np.arange(n_surface) // strip_size, *caps])
    local = _collocation(corners - origin[:, point_strip, None, :], fraction, n_surface)
    strips = (corners[:, :n_surface].reshape(c, n_span, strip_size, 4, 3)
              - origin[:, :, None, None, :])
    local_points = local[:, :n_surface].reshape(c, n_span, strip_size, 3)
    normal = jnp.stack(panels.normal, axis=-1)
    derivative, dual = _chordwise(strips, local_points, fraction,
                                  normal[:, :n_surface].reshape(c, n_span, strip_size, 3))
    dual_all = jnp.concatenate([dual.reshape(c, n_surface, 3),
                                jnp.zeros((c, n - n_surface, 3), dual.dtype)], axis=1)
    linear = (_components(points), _components(dual_all),
              tuple(_dot(inward, _components(dual_all)) for inward in panels.inward))

    # within a strip, panels of the two surfaces face each other closely near the trailing
    # edge: the edge formula there instead of the triangles' (see _doublet_by_edges); _pairs
    # leaves those entries out
    strip_of = np.full(n, -1)
    strip_of[:n_surface] = np.arange(n_surface) // strip_size
    doublet, source, moment = _pairs(points, panels, mirror, weights, strip_of, linear)

    # the near pairs and the wake in coordinates about each strip's trailing-edge node: near
    # the trailing edge the two surfaces are a few 1e-4 chords apart, where a collocation point
    # rounded to float32 in the wing's coordinates (metres from the root) would move the lift by
    # 1e-4; differences of nearby corners are exact
    near = _near_blocks(local_points, strips)
    first = (np.arange(n_span) * strip_size)[:, None, None]
    rows = first + np.arange(strip_size)[None, :, None]
    cols = first + np.arange(strip_size)[None, None, :]
    doublet = doublet.at[..., rows, cols].add(near)
    arm = (jnp.einsum("csik,csjk->csij", local_points, dual)
           - jnp.sum(local_points * dual, axis=-1)[:, :, None, :])  # (P_i - P_j) . dual_j
    moment = moment.at[..., rows, cols].add(arm * near)

    # the reconstruction: the moments' columns onto the unknowns of each panel's derivative
    moments = moment[..., :n_surface].reshape(c, n, n_span, strip_size)
    spread = sum(_shifted(moments * derivative[:, None, :, :, k], k - 2) for k in range(5))
    doublet = doublet.at[..., :n_surface].add(spread.reshape(c, n, n_surface))

    # semi-infinite wake panels from the trailing-edge segments of the strips along +x, and the
    # Kutta condition: the wake strength is the jump of the reconstructed doublet strength at
    # the trailing edge, mu_w = [mu + dmu/dl dual . (T - P)]_upper - [...]_lower at the point T
    # of the edge at the strip's fraction; its columns onto those unknowns
    te = 0.5 * (nodes[..., :, 0, :] + nodes[..., :, -1, :])  # (C, n_span + 1, 3)
    to_te = local[:, :, None, :] - (te[:, None, :, :] - origin[:, :, None, :])[:, point_strip]
    w = _wake_influence(_components(to_te[:, :, :-1]), _components(to_te[:, :, 1:]))
    if mirror:  # the image point minus the edge: (local + origin) reflected, minus the edge
        flip = jnp.asarray([1.0, -1.0, 1.0], te.dtype)
        to_te = ((local * flip)[:, :, None, :]
                 + (origin[:, :, None, :] * flip - te[:, None, :, :])[:, point_strip])
        w = w + _wake_influence(_components(to_te[:, :, :-1]), _components(to_te[:, :, 1:]))
    edge_inner, edge_outer = te[:, :-1] - origin, te[:, 1:] - origin
    edge_point = edge_inner + fraction[..., None] * (edge_outer - edge_inner)  # (C, n_span, 3)
    reach_u = jnp.sum((edge_point - local_points[:, :, -1]) * dual[:, :, -1], axis=-1)
    reach_l = jnp.sum((edge_point - local_points[:, :, 0]) * dual[:, :, 0], axis=-1)
    d_u, d_l = derivative[:, :, -1], derivative[:, :, 0]  # (C, n_span, 5)
    kutta = jnp.stack([1.0 + reach_u * d_u[..., 2], reach_u * d_u[..., 1],
                       reach_u * d_u[..., 0], -1.0 - reach_l * d_l[..., 2],
                       -reach_l * d_l[..., 3], -reach_l * d_l[..., 4]], axis=-1)
    start = np.arange(n_span)[:, None] * strip_size
    kutta_columns = start + np.array([strip_size - 1, strip_size - 2, strip_size - 3, 0, 1, 2])
    doublet = doublet.at[..., kutta_columns.ravel()].add(
        (w[..., :, None] * kutta[:, None, :, :]).reshape(c, n, 6 * n_span))
    return doublet, source, panels, corners, _Layout(points, fraction, kutta, kutta_columns)


def _pairs(centre: jax.Array, panels: _Panels, mirror: bool, weights: jax.Array | None,
           strip_of: np.ndarray, linear: tuple) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Doublet and source influence and the doublet's chordwise moment (``linear`` as
    :func:`_influence` takes it, unexpanded) of every panel at every collocation point (and
    its image).

    The rows are computed :data:`_ROW_BLOCK` at a time (``lax.map``), so that the dozens of
    intermediate arrays of a block stay in the cache (one pass over whole ``(C, N, N)`` arrays
    was four times slower); the panel constants are computed once, before (an optimisation
    barrier keeps XLA from recomputing them inside the pair loop). The doublet's own-panel
    entries are the inside limit ``-1/2``; the direct (not the image) doublet entries of a
    point and a panel of the same strip (``strip_of``: each panel's strip, -1 for the caps)
    are left 0, for the caller's edge formula, and so are their moments' ``arm D`` parts. With
    ``weights`` the source rows are contracted with them at once (module docstring: the
    right-hand side).
    """
    c, n = centre.shape[0], centre.shape[1]
    wide, wide_linear = jax.lax.optimization_barrier((_expand(panels), _expand(linear)))
    blocks = -(-n // _ROW_BLOCK)
    pad = blocks * _ROW_BLOCK - n
    padded = jnp.concatenate([centre, jnp.repeat(centre[:, :1], pad, axis=1)], axis=1)
    rows = np.arange(blocks * _ROW_BLOCK).reshape(blocks, _ROW_BLOCK)
    row_strip = np.concatenate([strip_of, np.full(pad, -2)]).reshape(blocks, _ROW_BLOCK)
    col_strip = jnp.asarray(strip_of)

    def block(args):
        points, row, strip = args  # (C, block, 3), (block,), (block,)
        point = tuple(points[..., k][..., None] for k in range(3))
        doublet, source, (arm, zterm) = _influence(point, wide, True, wide_linear)
        zero = jnp.zeros((), centre.dtype)
        doublet = jnp.where((strip[:, None] == col_strip[None, :]) & (strip[:, None] >= 0),
                            zero, doublet)
        doublet = jnp.where(row[:, None] == jnp.arange(n)[None, :],
                            jnp.asarray(-0.5, centre.dtype), doublet)
        moment = arm * doublet + zterm
        if mirror:
            image_d, image_s, (arm, zterm) = _influence(_mirrored(point), wide, True,
                                                        wide_linear)
            doublet, source = doublet + image_d, source + image_s
            moment = moment + arm * image_d + zterm
        if weights is not None:
            source = jnp.einsum("cij,cj->ci", source, weights)
        return doublet, source, moment

    points = padded.reshape(c, blocks, _ROW_BLOCK, 3).transpose(1, 0, 2, 3)
    doublet, source, moment = jax.lax.map(block, (points, jnp.asarray(rows),
                                                  jnp.asarray(row_strip)))

    def rows_back(v):  # (blocks, C, block, ...) -> (C, N, ...)
        v = jnp.moveaxis(v, 0, 1)
        return v.reshape((c, blocks * _ROW_BLOCK) + v.shape[3:])[:, :n]

    return rows_back(doublet), rows_back(source), rows_back(moment)


# --------------------------------------------------------------------------- solvers


def _block_inverses(doublet: jax.Array, n_span: int, strip_size: int) -> tuple:
    """Inverses of the diagonal blocks of the doublet matrix: one per strip ``(C, n_span,
    2 n_chord, 2 n_chord)`` (the strip's own panels, its wake folded in) and one of the caps
    ``(C, n_cap, n_cap)``; Gauss-Jordan in XLA operations (:func:`linalg.inverse`)."""
    c, n = doublet.shape[0], doublet.shape[-1]
    n_surface = n_span * strip_size
    strips = doublet[:, :n_surface, :n_surface].reshape(c, n_span, strip_size, n_span,
                                                        strip_size)
    index = np.arange(n_span)
    blocks = strips[:, index, :, index, :]  # (n_span, C, strip, strip)
    inverse = jax.vmap(jax.vmap(linalg.inverse))(blocks).transpose(1, 0, 2, 3)
    cap = jax.vmap(linalg.inverse)(doublet[:, n_surface:, n_surface:]) if n > n_surface else None
    return inverse, cap


def _apply_blocks(blocks: tuple, v: jax.Array) -> jax.Array:
    """The block-diagonal preconditioner ``M^-1 v`` for ``v`` ``(C, N)``."""
    strips, cap = blocks
    c, n_span, size = strips.shape[:3]
    n_surface = n_span * size
    out = jnp.einsum("csij,csj->csi", strips, v[:, :n_surface].reshape(c, n_span, size))
    out = out.reshape(c, n_surface)
    if cap is not None:
        out = jnp.concatenate([out, jnp.einsum("cij,cj->ci", cap, v[:, n_surface:])], axis=-1)
    return out


def _solve_gmres(doublet: jax.Array, rhs: jax.Array, n_span: int, strip_size: int
                 ) -> tuple[jax.Array, jax.Array]:
    """``doublet mu = rhs`` for a chunk by GMRES, right-preconditioned by the strip blocks.

    The strip blocks hold the strong interactions (the two surfaces of a thin section facing
    each other, the trailing-edge panels with their wake); what is left, the coupling between
    strips, is smooth, and GMRES (:func:`linalg.gmres`: Arnoldi with classical Gram-Schmidt
    done twice, Givens rotations) reaches a residual of :data:`_GMRES_TOL` of the right-hand
    side in 10-20 steps (of a matrix-vector product each) where an LU costs ``2 N^3 / 3``
    flops. XLA operations only, no LAPACK call, so that chunks can run on several CPU devices
    at once. Steps stop when every system of the chunk has converged (a system that has is
    frozen) or after :data:`_GMRES_STEPS`; returns the solutions and which systems reached the
    tolerance (checked on the true residual), for the caller to solve the others directly.
    """
    blocks = _block_inverses(doublet, n_span, strip_size)
    mu, converged, _ = linalg.gmres(doublet, rhs, partial(_apply_blocks, blocks),
                                    steps=_GMRES_STEPS, tol=_GMRES_TOL[jnp.dtype(rhs.dtype).name])
    return mu, converged


# --------------------------------------------------------------------------- post-processing


def _line_derivative(f: jax.Array, back: jax.Array, front: jax.Array, image_start: bool
                     ) -> jax.Array:
    """Derivative of ``f (..., n)`` along a line of panels, by differences along the surface.

    ``back`` and ``front`` ``(..., n)`` are the distances from each collocation point to the
    midpoints of the panel's edges towards the previous and the next panel, so that two
    neighbours are ``front_i + back_{i+1}`` apart along the surface. Interior points combine the
    two neighbouring differences with the second-order weights of unequal spacing; the ends are
    one-sided, except that with ``image_start`` the first panel's neighbour is its own image
    across its back edge (same ``f``, ``2 back_0`` away).
    """
    h = front[..., :-1] + back[..., 1:]
    g = jnp.diff(f, axis=-1) / h
    inner = (h[..., 1:] * g[..., :-1] + h[..., :-1] * g[..., 1:]) / (h[..., :-1] + h[..., 1:])
    if image_start:
        h_image = 2.0 * back[..., :1]
        first = h_image * g[..., :1] / (h_image + h[..., :1])
    else:
        first = g[..., :1]
    return jnp.concatenate([first, inner, g[..., -1:]], axis=-1)


def _one_sided(h1: jax.Array, h2: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Weights on ``f_0, f_1, f_2`` of the second-order derivative at point 0 from two points
    ahead of it, ``h1 < h2`` away (behind it: the negated weights)."""
    return -(h1 + h2) / (h1 * h2), h2 / (h1 * (h2 - h1)), -h1 / (h2 * (h2 - h1))


def _line_derivative_second(f: jax.Array, back: jax.Array, front: jax.Array,
                            image_start: bool) -> jax.Array:
    """:func:`_line_derivative` with second-order one-sided ends (three points)."""
    inner = _line_derivative(f, back, front, image_start)
    h = front[..., :-1] + back[..., 1:]
    w0, w1, w2 = _one_sided(h[..., -1], h[..., -1] + h[..., -2])
    out = inner.at[..., -1].set(-w0 * f[..., -1] - w1 * f[..., -2] - w2 * f[..., -3])
    if not image_start:
        w0, w1, w2 = _one_sided(h[..., 0], h[..., 0] + h[..., 1])
        out = out.at[..., 0].set(w0 * f[..., 0] + w1 * f[..., 1] + w2 * f[..., 2])
    return out


def _surface_gradient(f: jax.Array, corners: jax.Array, normal: jax.Array, mirror: bool,
                      fraction: jax.Array | None = None) -> jax.Array:
    """Surface gradient ``(C, n_span, 2 n_chord, 3)`` of ``f (C, n_span, 2 n_chord)``.

    ``corners`` ``(C, n_span, 2 n_chord, 4, 3)`` and ``normal`` ``(C, n_span, 2 n_chord, 3)``
    are the surface panels'. The chordwise derivative is taken along the direction from the
    midpoint of the panel's edge ``c1 c4`` (shared with the previous chordwise panel) to that of
    ``c2 c3``, the spanwise one from the edge ``c1 c2`` to ``c4 c3``; both directions lie in the
    panel, and the gradient is the vector of the tangent plane with these two components.
    """
    c1, c2, c3, c4 = (corners[..., k, :] for k in range(4))
    span_back, span_front = 0.5 * (c1 + c2), 0.5 * (c4 + c3)
    if fraction is None:
        centre = 0.25 * (c1 + c2 + c3 + c4)
        chord_back, chord_front = 0.5 * (c1 + c4), 0.5 * (c2 + c3)
    else:
        t = fraction[:, :, None, None]
        centre = span_back + t * (span_front - span_back)
        chord_back, chord_front = c1 + t * (c4 - c1), c2 + t * (c3 - c2)

    def distance(a, b):
        return jnp.sqrt(jnp.sum((a - b) ** 2, axis=-1))

    d_c = _line_derivative(f, distance(centre, chord_back), distance(centre, chord_front),
                           False)
    d_s = jnp.swapaxes(_line_derivative(  # spanwise lines last; the root's image neighbour
        jnp.swapaxes(f, -1, -2), jnp.swapaxes(distance(centre, span_back), -1, -2),
        jnp.swapaxes(distance(centre, span_front), -1, -2), mirror), -1, -2)
    # g = a l + b m with l the chordwise direction, m = n x l: g . l = d_c, g . s = d_s
    l_dir = _tangential(chord_front - chord_back, normal)
    s_dir = _tangential(span_front - span_back, normal)
    m_dir = jnp.cross(normal, l_dir)
    b = (d_s - jnp.sum(s_dir * l_dir, axis=-1) * d_c) / jnp.sum(s_dir * m_dir, axis=-1)
    return d_c[..., None] * l_dir + b[..., None] * m_dir


def _tangential(t: jax.Array, normal: jax.Array) -> jax.Array:
    """The unit projection of directions ``t`` on the tangent planes of normals ``normal``."""
    along = t - jnp.sum(t * normal, axis=-1, keepdims=True) * normal
    return along / jnp.sqrt(jnp.sum(along * along, axis=-1, keepdims=True))


# Gauss-Legendre nodes and weights on [0, 1] for the Trefftz-plane integrals of distant pairs
_GAUSS_NODES, _GAUSS_WEIGHTS = (0.5 * (v + 1.0) if i == 0 else 0.5 * v
                                for i, v in enumerate(np.polynomial.legendre.leggauss(6)))


def _log_moment(u: jax.Array) -> jax.Array:
    """``G(u) = u^2 ln|u| / 2 - 3 u^2 / 4`` (``G'' = ln|u|``, ``G(0) = 0``)."""
    a = jnp.abs(u)
    return jnp.where(a > 0.0, 0.5 * u * u * jnp.log(jnp.where(a > 0.0, a, 1.0)) - 0.75 * u * u,
                     0.0)


def _trefftz(te: jax.Array, gamma: jax.Array, mirror: bool, at: jax.Array | None = None
             ) -> jax.Array:
    """Induced drag ``D / rho`` of the wake's trace in the Trefftz plane (module docstring).

    ``te`` ``(C, n_span + 1, 3)`` are the trailing-edge nodes, ``gamma`` ``(C, n_span)`` the
    strips' circulations (the wake strengths), placed at the points ``at`` ``(C, n_span, 3)``
    of the strips' trailing edges (default: their midpoints) in the ``y-z`` plane; with
    ``mirror`` the image strips are added across ``y = 0``.
    """
    yz = te[..., 1:]
    if at is None:
        centres = 0.5 * (yz[..., :-1, :] + yz[..., 1:, :])  # (C, n_span, 2)
    else:
        centres = at[..., 1:]
    zero = jnp.zeros_like(gamma[..., :1])
    if mirror:
        flip = jnp.asarray([-1.0, 1.0], te.dtype)
        knots = jnp.concatenate([yz[..., -1:, :] * flip, centres[..., ::-1, :] * flip,
                                 centres, yz[..., -1:, :]], axis=-2)
        values = jnp.concatenate([zero, gamma[..., ::-1], gamma, zero], axis=-1)
    else:
        knots = jnp.concatenate([yz[..., :1, :], centres, yz[..., -1:, :]], axis=-2)
        values = jnp.concatenate([zero, gamma, zero], axis=-1)
    step = jnp.diff(knots, axis=-2)  # (C, M, 2): the intervals between knots
    length = jnp.sqrt(jnp.sum(step * step, axis=-1))
    density = -jnp.diff(values, axis=-1) / length  # the trailing vortex sheet's strength
    m = length.shape[-1]
    # I_kl = int_k int_l ln|P - Q|: closed forms along the trace for an interval with itself and
    # its neighbours (collinear, or nearly), Gauss-Legendre for the others
    lk, ll = length[..., :, None], length[..., None, :]
    near = 2.0 * _log_moment(length)
    adjacent = _log_moment(lk + ll) - _log_moment(lk) - _log_moment(ll)
    nodes = jnp.asarray(_GAUSS_NODES, te.dtype)
    weights = jnp.asarray(_GAUSS_WEIGHTS, te.dtype)
    points = knots[..., :-1, None, :] + nodes[:, None] * step[..., :, None, :]  # (C, M, g, 2)
    apart = points[..., :, :, None, None, :] - points[..., None, None, :, :, :]
    separation = _length(jnp.sum(apart * apart, axis=-1))  # (C, M, g, M, g)
    row, col = np.arange(m)[:, None], np.arange(m)[None, :]
    far = np.abs(row - col) >= 2
    safe = jnp.where(far[:, None, :, None], separation, 1.0)
    quadrature = jnp.einsum("...kilj,i,j->...kl", jnp.log(safe), weights, weights) * lk * ll
    integral = jnp.where(far, quadrature,
                         jnp.where(np.abs(row - col) == 1, adjacent,
                                   jnp.where(row == col, near[..., :, None], 0.0)))
    return -jnp.einsum("...k,...kl,...l->...", density, integral, density) / (4.0 * math.pi)


def _solve_chunk(nodes: jax.Array, area: jax.Array, chord: jax.Array, alpha: jax.Array,
                 fraction: jax.Array, mirror: bool, with_cp: bool, solver: str
                 ) -> tuple[Coefficients, jax.Array]:
    """Solve a chunk: ``nodes (C, n_span + 1, 2 n_chord + 1, 3)``, ``alpha (C,)`` radians,
    ``fraction (C, n_span)`` the strips' collocation fractions (:class:`wingmesh.Mesh`).

    Returns the coefficients and which systems the solver settled (all for ``"direct"``)."""
    n_span, n_chord = nodes.shape[-3] - 1, (nodes.shape[-2] - 1) // 2
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    corners = wingmesh.panel_corners(nodes, mirror)
    normal = _panels(corners).normal
    q_dot_n = ca[:, None] * normal[0] + sa[:, None] * normal[2]  # (C, N): -sigma
    doublet, rhs, panels, corners, layout = _system(nodes, mirror, q_dot_n, fraction)
    if solver == "gmres":
        mu, converged = _solve_gmres(doublet, rhs, n_span, 2 * n_chord)
    else:
        mu = jnp.linalg.solve(doublet, rhs[..., None])[..., 0]
        converged = jnp.ones(mu.shape[0], bool)
    return (_forces(nodes, corners, panels, layout, mu, area, chord, alpha, mirror, with_cp),
            converged)


def _forces(nodes: jax.Array, corners: jax.Array, panels: _Panels, layout: _Layout,
            mu: jax.Array, area: jax.Array, chord: jax.Array, alpha: jax.Array, mirror: bool,
            with_cp: bool) -> Coefficients:
    """The coefficients of a chunk's solution ``mu (C, N)`` (module docstring)."""
    n_span, n_chord = nodes.shape[-3] - 1, (nodes.shape[-2] - 1) // 2
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    surface = n_span * 2 * n_chord
    grid = (nodes.shape[0], n_span, 2 * n_chord)
    mu_s = mu[:, :surface].reshape(grid)
    centre = jnp.mean(corners[:, :surface], axis=-2).reshape(grid + (3,))
    point = layout.points[:, :surface].reshape(grid + (3,))
    normal = jnp.stack(panels.normal, axis=-1)[:, :surface].reshape(grid + (3,))
    surface_corners = corners[:, :surface].reshape(grid + (4, 3))
    c1, c2, c3, c4 = (surface_corners[..., k, :] for k in range(4))
    area_vector = 0.5 * jnp.cross(c3 - c1, c4 - c2)
    # the total potential mu + Q . r at the collocation points, whose normal derivative is zero
    # on the surface, moved along the span to the panels' centres (by its derivative along the
    # strips' lines of points), where the surface gradient takes its differences
    total = mu_s + ca[:, None, None] * point[..., 0] + sa[:, None, None] * point[..., 2]
    inner, outer = 0.5 * (c1 + c2), 0.5 * (c4 + c3)

    def distance(a, b):
        return jnp.sqrt(jnp.sum((a - b) ** 2, axis=-1))

    v = _surface_gradient(total, surface_corners, normal, mirror, layout.fraction)
    cp = 1.0 - jnp.sum(v * v, axis=-1)  # (C, n_span, 2 n_chord), at the collocation points
    along_span = jnp.swapaxes(_line_derivative_second(
        jnp.swapaxes(cp, -1, -2), jnp.swapaxes(distance(point, inner), -1, -2),
        jnp.swapaxes(distance(point, outer), -1, -2), mirror), -1, -2)
    span_dir = _tangential(outer - inner, normal)
    cp = cp + along_span * jnp.sum((centre - point) * span_dir, axis=-1)  # at the centres

    halves = 2.0 if mirror else 1.0
    force = -cp[..., None] * area_vector  # per dynamic pressure
    fx, fz = force[..., 0], force[..., 2]
    lift = fz * ca[:, None, None] - fx * sa[:, None, None]
    drag = fx * ca[:, None, None] + fz * sa[:, None, None]
    moment = centre[..., 2] * fx - centre[..., 0] * fz
    cl = halves * jnp.sum(lift, axis=(-2, -1)) / area
    cd_p = halves * jnp.sum(drag, axis=(-2, -1)) / area
    cm = halves * jnp.sum(moment, axis=(-2, -1)) / (area * chord)

    te = 0.5 * (nodes[:, :, 0, :] + nodes[:, :, -1, :])
    y_nodes = te[..., 1]
    dy = jnp.diff(y_nodes, axis=-1)
    gamma = jnp.sum(layout.kutta * mu[:, layout.kutta_columns], axis=-1)  # the wake strengths
    at = te[:, :-1] + layout.fraction[..., None] * (te[:, 1:] - te[:, :-1])
    cdi = 2.0 * _trefftz(te, gamma, mirror, at) / area
    cl_kj = 2.0 * halves * jnp.sum(gamma * dy, axis=-1) / area
    return Coefficients(
        CL=cl, CDi=cdi, CD_pressure=cd_p, CL_CD=cl / cdi, Cm=cm, CL_kj=cl_kj,
        span_load=jnp.sum(lift, axis=-1) / dy / chord[:, None],
        span_load_kj=2.0 * gamma / chord[:, None],
        y=0.5 * (y_nodes[..., 1:] + y_nodes[..., :-1]),
        cp=cp if with_cp else None)


def influence(mesh: wingmesh.Mesh) -> tuple[jax.Array, jax.Array]:
    """The system matrices of a mesh: the doublet matrix with the wake folded in by the Kutta
    condition and the source matrix, each ``B + (n_panels, n_panels)`` (rows: collocation
    points, columns: panels, images included). Not chunked; for inspection and tests."""
    nodes = mesh.nodes
    batch = nodes.shape[:-3]
    flat = nodes.reshape((-1,) + nodes.shape[-3:])
    fraction = None
    if mesh.collocation is not None:
        fraction = jnp.broadcast_to(mesh.collocation, batch + (nodes.shape[-3] - 1,)).reshape(
            flat.shape[0], -1)
    doublet, source = _matrices(flat, mesh.mirror, fraction)
    n = doublet.shape[-1]
    return doublet.reshape(batch + (n, n)), source.reshape(batch + (n, n))


@partial(jax.jit, static_argnames=("mirror",))
def _matrices(nodes: jax.Array, mirror: bool, fraction: jax.Array | None
              ) -> tuple[jax.Array, jax.Array]:
    return _system(nodes, mirror, None, fraction)[:2]


# --------------------------------------------------------------------------- batching


@partial(jax.jit, static_argnames=("n_chord", "n_span", "span_spacing", "with_cp", "solver"))
def _core_parameters(params: jax.Array, n_chord: int, n_span: int, span_spacing: str,
                     with_cp: bool, solver: str) -> tuple[Coefficients, jax.Array]:
    p = [params[:, k] for k in range(params.shape[1])]
    mesh = wingmesh.mesh(p[0], p[1], p[2], p[3], root=(p[4], p[5], p[6]),
                         tip=(p[7], p[8], p[9]), dihedral_deg=p[10], twist_deg=p[11],
                         n_chord=n_chord, n_span=n_span, span_spacing=span_spacing)
    return _solve_chunk(mesh.nodes, mesh.area, mesh.chord, jnp.deg2rad(p[12]),
                        mesh.collocation, True, with_cp, solver)


@partial(jax.jit, static_argnames=("mirror", "with_cp", "solver"))
def _core_mesh(nodes: jax.Array, area: jax.Array, chord: jax.Array, alpha: jax.Array,
               fraction: jax.Array, mirror: bool, with_cp: bool, solver: str
               ) -> tuple[Coefficients, jax.Array]:
    return _solve_chunk(nodes, area, chord, jnp.deg2rad(alpha), fraction, mirror, with_cp,
                        solver)


def _run(core, direct, inputs: tuple, size: int, shape: tuple[int, ...], devices
         ) -> Coefficients:
    """Call ``core(*chunk)`` chunk by chunk over the leading axis of ``inputs``
    (:func:`batched.run`) and reshape the results to ``shape``.

    A GMRES core (no LAPACK call) runs one chunk per device of ``devices``, and the systems it
    did not settle are solved again by ``direct``; a direct core (LAPACK) runs one chunk at a
    time on the default device (LAPACK custom calls on two CPU devices at once deadlock,
    :mod:`batched`)."""
    gmres = core.keywords.get("solver") == "gmres"
    joined = batched.run(core, inputs, size, fallback=direct if gmres else None,
                         concurrent=gmres, devices=devices)
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v.reshape(shape + v.shape[1:])),
                                  joined)


def _pick_solver(solver: str | None, traced: bool) -> str:
    """``solver``, checked; ``None``: ``"gmres"`` for concrete inputs, ``"direct"`` for traced
    ones (GMRES's ``while_loop`` cannot be reverse-differentiated, and a traced call cannot hand
    an unsettled system to the direct solve)."""
    if solver is None:
        return "direct" if traced else "gmres"
    if solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
    return solver


# --------------------------------------------------------------------------- public API


def solve(mesh: wingmesh.Mesh, alpha_deg: ArrayLike = 3.0, *, chunk: int = 32,
          with_cp: bool = False, solver: str | None = None, devices=None) -> Coefficients:
    """Panel solution of arbitrary wing meshes (:class:`wingmesh.Mesh`).

    Parameters
    ----------
    mesh : Mesh
        Node grids ``B + (n_span + 1, 2 n_chord + 1, 3)`` with their reference areas and chords;
        ``mesh.mirror`` says whether the mesh is a half-wing with an image across ``y = 0``.
    alpha_deg : array broadcastable with ``B``
        Angle of attack (deg) of the free stream.
    chunk : int
        Configurations per compiled call (bounds the memory: about ``chunk * N^2 * 12`` bytes
        for ``N`` panels).
    with_cp : bool
        Also return the surface pressure coefficients.
    solver : str
        ``None`` (the default): ``"gmres"`` for concrete inputs, ``"direct"`` for traced ones
        (module docstring). ``"gmres"`` (block-preconditioned GMRES, :func:`_solve_gmres`,
        falling back to the
        direct solve for any system it does not settle; runs on every device) or ``"direct"``
        (LU per configuration, LAPACK, on the default device). Both trace under ``jax.jit``
        (with ``check=False`` for :func:`coefficients`), but a traced call cannot hand an
        unsettled GMRES system to the direct solve (none did in the level-1 grid), so
        ``"direct"`` is the safe choice there.
    devices : sequence of devices, optional
        Where the ``"gmres"`` chunks run, one per device at a time (default: every local device;
        one CPU device uses one core, so set ``XLA_FLAGS=--xla_force_host_platform_device_count``
        before JAX starts to use more). The results do not depend on them.

    Returns
    -------
    Coefficients
        Arrays of the broadcast shape ``S`` of ``B`` and ``alpha_deg`` (module docstring).
    """
    traced = batched.is_traced(mesh.nodes, mesh.area, mesh.chord, mesh.collocation, alpha_deg)
    solver = _pick_solver(solver, traced)
    nodes = jnp.asarray(mesh.nodes)
    if nodes.ndim < 3 or nodes.shape[-1] != 3 or nodes.shape[-2] < 5 or nodes.shape[-2] % 2 == 0 \
            or nodes.shape[-3] < 2:
        raise ValueError(f"mesh: expected nodes of shape (..., n_span + 1, 2 n_chord + 1, 3) "
                         f"with n_span >= 1 and n_chord >= 2, got {nodes.shape}")
    dtype = batched.float_dtype(nodes, mesh.area, mesh.chord, alpha_deg)
    batch = nodes.shape[:-3]
    try:
        shape = tuple(np.broadcast_shapes(batch, np.shape(mesh.area), np.shape(mesh.chord),
                                          np.shape(alpha_deg)))
    except ValueError:
        raise ValueError(f"alpha_deg: shape {np.shape(alpha_deg)} does not broadcast with the "
                         f"mesh batch shape {batch}") from None
    total = math.prod(shape)
    grid = nodes.shape[-3:]
    flat_nodes = jnp.broadcast_to(nodes.astype(dtype), shape + grid).reshape((total,) + grid)
    flat = [jnp.broadcast_to(jnp.asarray(v, dtype), shape).reshape(total)
            for v in (mesh.area, mesh.chord, alpha_deg)]
    n_span = grid[0] - 1
    fraction = 0.5 if mesh.collocation is None else jnp.asarray(mesh.collocation, dtype)
    fraction = jnp.broadcast_to(fraction, shape + (n_span,)).reshape(total, n_span)
    core = partial(_core_mesh, mirror=mesh.mirror, with_cp=with_cp, solver=solver)
    direct = partial(_core_mesh, mirror=mesh.mirror, with_cp=with_cp, solver="direct")
    return _run(core, direct, (flat_nodes, *flat[:3], fraction),
                batched.chunk_size(chunk, total, traced), shape, devices)


def memory_bytes(n_chord: int, n_span: int, configurations: int = 1, *, chunk: int = 32,
                 itemsize: int = 8, devices: int = 1) -> float:
    """An estimate of the peak memory of :func:`coefficients` for ``configurations`` wings of
    the ``n_chord x n_span`` mesh (``N = 2 n_chord n_span + n_chord`` panels, the tip cap
    included), before anything is allocated.

    A compiled chunk of ``C`` configurations (:func:`batched.chunk_size`: at least 8, the
    padding of a small batch) holds about 4.5 dense ``(N, N)`` matrices per configuration: the
    doublet matrix, the moment matrix of the chordwise reconstruction, the assembled system and
    XLA's work copies while they are combined. XLA's own memory analysis of the compiled core gave
    9.1, 5.3 and 4.9 matrices per configuration at 110, 420 and 840 panels (``C = 8``,
    float64; the vectors' share falls with ``N``); ``--n-chord 5000`` asked XLA for 3.1 TB,
    this gives 3.2 TB. Times the chunks running at once (one per device).
    """
    n = 2 * int(n_chord) * int(n_span) + int(n_chord)
    size = batched.chunk_size(int(chunk), max(int(configurations), 1))
    running = min(math.ceil(max(int(configurations), 1) / size), max(int(devices), 1))
    return float(running * 4.5 * size * n * n * int(itemsize))


def coefficients(span: ArrayLike, root_chord: ArrayLike, tip_chord: ArrayLike,
                 sweep_deg: ArrayLike, *, root=(12.0, 2.0, 0.4), tip=(12.0, 2.0, 0.4),
                 dihedral_deg: ArrayLike = 0.0, twist_deg: ArrayLike = 0.0,
                 alpha_deg: ArrayLike = 3.0, n_chord: int = 20, n_span: int = 10,
                 span_spacing: str = "full-cosine", chunk: int = 32, with_cp: bool = False,
                 check: bool = True, solver: str | None = None, devices=None) -> Coefficients:
    """Panel solution of the morphing wing of :func:`wingmesh.mesh` (module docstring).

    ``span`` (m, tip to tip), ``root_chord``, ``tip_chord`` (m), ``sweep_deg`` (leading edge), the
    ``root`` and ``tip`` sections (thickness % chord, camber % chord, location of max camber;
    default NACA 2412), ``dihedral_deg``, ``twist_deg`` (tip relative to root, about the quarter
    chord) and ``alpha_deg`` all broadcast to the result shape ``S``; each configuration is one
    solve. The default mesh, ``n_chord = 20`` panels per surface and ``n_span = 10`` strips
    clustered at the root and the tip (``"full-cosine"``; ``span_spacing`` as :func:`wingmesh.mesh`
    takes it), has 420 panels on the half wing (400 on the surfaces, 20 on the tip cap). The mesh is
    built inside the compiled core, chunk by chunk. ``check`` validates the inputs on the host first
    (:func:`wingmesh.validate`; traced values are skipped, the concrete ones checked).
    ``chunk``, ``with_cp``, ``solver`` and ``devices`` as in :func:`solve`.
    """
    values = (span, root_chord, tip_chord, sweep_deg, *root, *tip, dihedral_deg, twist_deg,
              alpha_deg)
    traced = batched.is_traced(*values)
    solver = _pick_solver(solver, traced)
    if check:  # traced values are not known on the host: a value the check accepts for them
        section = (12.0, 2.0, 0.4)
        wingmesh.validate(
            *(batched.concrete(v, ok) for v, ok in zip((span, root_chord, tip_chord, sweep_deg),
                                                        (10.0, 2.0, 1.0, 0.0), strict=True)),
            root=_concrete_section(root, section), tip=_concrete_section(tip, section),
            dihedral_deg=batched.concrete(dihedral_deg, 0.0),
            twist_deg=batched.concrete(twist_deg, 0.0), n_chord=n_chord, n_span=n_span,
            span_spacing=span_spacing)
        alpha = np.asarray(batched.concrete(alpha_deg, 0.0), dtype=np.float64)
        bad = ~(np.abs(alpha) < 90.0)
        if bad.any():
            raise ValueError(f"alpha_deg: expected a magnitude below 90 deg, got "
                             f"{np.broadcast_to(alpha, bad.shape)[bad].flat[0]:g}")
    if span_spacing not in wingmesh.SPACINGS:
        raise ValueError(f"span_spacing: expected one of {', '.join(wingmesh.SPACINGS)}, "
                         f"got {span_spacing!r}")
    dtype = batched.float_dtype(*values)
    try:
        shape = tuple(np.broadcast_shapes(*(np.shape(v) for v in values)))
    except ValueError:
        raise ValueError("span, root_chord, tip_chord, sweep_deg, ...: shapes "
                         f"{[np.shape(v) for v in values]} do not broadcast") from None
    total = math.prod(shape)
    params = jnp.stack([jnp.broadcast_to(jnp.asarray(v, dtype), shape).reshape(total)
                        for v in values], axis=-1)
    options = dict(n_chord=n_chord, n_span=n_span, span_spacing=span_spacing, with_cp=with_cp)
    core = partial(_core_parameters, **options, solver=solver)
    direct = partial(_core_parameters, **options, solver="direct")
    return _run(core, direct, (params,), batched.chunk_size(chunk, total, traced), shape,
                devices)


def _concrete_section(section, placeholder: tuple):
    """A ``root`` / ``tip`` section for the host-side check, its traced entries replaced by
    the entries of ``placeholder`` (:func:`batched.concrete`); anything but a 3-tuple or list
    as it is, for the check to refuse."""
    if not isinstance(section, tuple | list) or len(section) != 3:
        return section
    return tuple(batched.concrete(v, ok) for v, ok in zip(section, placeholder, strict=True))
