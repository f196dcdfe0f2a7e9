"""Surface meshes of a morphing wing with NACA 4-digit sections, as pure JAX functions of arrays.

The morphing-wing problem of the dissertation (Lampton, A., 2009, Ch. IX) describes a straight
tapered wing by 13 inputs: root and tip thickness (% chord), camber (% chord) and location of
maximum camber (fraction of chord), span, root and tip chord (or taper ratio and aspect ratio),
leading-edge sweep, dihedral, twist and angle of attack. This module turns all but the angle of
attack (which belongs to the free stream, :mod:`panel3d`) into quadrilateral panels on the upper
and lower surfaces of the starboard half-wing, for the source-doublet panel method of
:mod:`panel3d` (Katz & Plotkin, *Low-Speed Aerodynamics*, 2nd ed., Sec. 12.5, Program 14).

Conventions
-----------
Axes: ``x`` downstream (along the root chord), ``y`` spanwise to starboard, ``z`` up. Lengths in
metres, angles in degrees. The origin is the leading edge of the root section.

* ``span`` ``b`` is the full tip-to-tip span projected on the ``y`` axis; the mesh covers the half
  span ``0 <= y <= b/2`` and the solver adds its mirror image across ``y = 0``.
* The section at the spanwise station ``eta = 2 y / b`` (0 at the root, 1 at the tip) has chord
  ``c(eta) = c_r + (c_t - c_r) eta`` and its leading edge at
  ``(eta b/2 tan(sweep), eta b/2, eta b/2 tan(dihedral))``: sweep shears the sections
  downstream, dihedral shears them up; the sections stay in planes ``y = const``, parallel to the
  root, so the planform (the projection on ``z = 0``) is the trapezoid of the span and chords
  whatever the dihedral.
* The section parameters (thickness, camber, location of maximum camber) are interpolated
  linearly between root and tip, ``q(eta) = q_r + (q_t - q_r) eta``, and each station is an
  exact NACA 4-digit section of the interpolated parameters (:func:`naca.coordinates`). Where one
  end is symmetric (camber 0, its location unused) the other end's location is used at both, so
  that a section with a little camber never has its maximum at a location near 0.
* Twist is linear along the span, ``theta(eta) = twist eta`` (the tip's incidence relative to
  the root), a rotation of the section about its **quarter-chord** point, positive nose up
  (negative twist is washout). The quarter-chord line stays straight, and the root is untwisted.
* The trailing edge is **closed** (the thickness form with ``C = 0.1036``,
  :data:`naca.C_CLOSED`): the upper and lower trailing-edge nodes coincide, so the body is closed
  where the wake leaves and the Kutta condition applies at one line (an open edge would leave a
  base area that the panels do not cover); both trailing-edge nodes are set to exactly
  ``(1, 0)`` in section coordinates (the closed form's value, there only up to round-off).

Panels
------
Chordwise, ``n_chord`` panels per surface between cosine-spaced stations (clustered at the
leading and trailing edges). Spanwise, ``n_span`` strips on the half span between stations
``eta_j``: ``"full-cosine"`` (the default) ``eta_j = (1 - cos(pi j / n_span)) / 2``, clustered at
the tip, where the load falls fastest, and at the root, where a swept wing kinks into its image;
``"cosine"`` ``eta_j = sin(pi j / (2 n_span))`` (half-cosine, clustered toward the tip only); or
``"uniform"`` ``eta_j = j / n_span``. The mesh carries each strip's collocation fraction, the
middle of the strip in the spacing's parameter (:func:`span_fractions`, used by
:mod:`panel3d`).

The nodes form a structured grid ``nodes[..., j, k, :]``: station ``j = 0..n_span`` (root to
tip) and chordwise node ``k = 0..2 n_chord``, running as in :func:`naca.coordinates` from the
trailing edge along the lower surface to the leading edge (``k = n_chord``) and back along the
upper surface (``k = 0`` and ``k = 2 n_chord`` are the same trailing-edge point). Panel ``(s, i)``
of strip ``s`` has the corners::

    nodes[s, i], nodes[s, i + 1], nodes[s + 1, i + 1], nodes[s + 1, i]

ordered so that ``(c3 - c1) x (c4 - c2)`` points out of the wing. In the flat panel index
``p = s (2 n_chord) + i`` the strips follow each other; in each strip panel ``i = 0`` is the lower
trailing-edge panel and ``i = 2 n_chord - 1`` the upper one (the pair of the Kutta condition,
:meth:`Mesh.trailing_edge_panels`). After the ``n_span * 2 n_chord`` surface panels come the
``n_chord`` panels of the flat tip cap, which closes the body at ``y = b/2`` (from the leading
edge to the trailing edge; its first and last panels are triangles, a quadrilateral with two
coincident corners). A mesh that is not mirrored (``mirror=False``, e.g. a full-span mesh) is
closed at its first station too, by a second cap after the first.

Functions
---------
:func:`mesh` builds a batch of half-wing meshes (a :class:`Mesh`: the node grid, the reference
area and the mean aerodynamic chord; ``Mesh.corners`` the panels ``B + (N, 4, 3)``);
:func:`full_span` joins a half mesh and its image into one unmirrored mesh; :func:`panel_corners`
gives the panels of any node grid; :func:`reference_area`, :func:`aspect_ratio`,
:func:`mean_aerodynamic_chord` and :func:`chords` (root and tip chord from the taper ratio,
aspect ratio and span) are the planform's formulas. Dtypes follow the inputs: float32 by
default, float64 when an input is float64 and ``jax_enable_x64`` is on. The geometry functions
do not check their inputs (they must trace); :func:`validate` does, on the host, with a
one-line ``ValueError`` naming the parameter (at least :data:`MIN_N_CHORD` = 4 panels per
surface and :data:`MIN_N_SPAN` = 2 strips).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from . import naca

__all__ = [
    "MIN_N_CHORD",
    "MIN_N_SPAN",
    "SPACINGS",
    "Mesh",
    "aspect_ratio",
    "chords",
    "full_span",
    "mean_aerodynamic_chord",
    "mesh",
    "panel_corners",
    "reference_area",
    "span_fractions",
    "span_stations",
    "validate",
]

#: Smallest chordwise panel count per surface :func:`validate` accepts.
MIN_N_CHORD = 4
#: Smallest spanwise strip count on the half span :func:`validate` accepts.
MIN_N_SPAN = 2
#: Spanwise spacings of :func:`span_stations`.
SPACINGS = ("cosine", "uniform", "full-cosine")
# Largest sweep, dihedral and twist magnitude (deg): at 90 the tangent is infinite.
_MAX_ANGLE = 90.0


@partial(jax.tree_util.register_dataclass, data_fields=["nodes", "area", "chord", "collocation"],
         meta_fields=["mirror"])
@dataclass(frozen=True)
class Mesh:
    """A batch of wing surface meshes (a JAX pytree; ``mirror`` is static).

    ``nodes`` ``B + (n_span + 1, 2 n_chord + 1, 3)`` is the structured node grid of the module
    docstring, ``area`` ``B`` the reference area (the full planform area, both halves, m^2) and
    ``chord`` ``B`` the reference length (the mean aerodynamic chord, m). ``mirror``: the mesh is
    one half of a wing symmetric about ``y = 0``, whose other half the solver adds as an image
    (the default); ``False`` for a mesh that is the whole body (closed at both ends).
    """

    nodes: jax.Array
    area: jax.Array
    chord: jax.Array
    mirror: bool = field(default=True)
    #: ``B + (n_span,)``: where in each strip (0 inboard, 1 outboard) its collocation points
    #: lie, the middle of the strip in its spacing's parameter (:func:`span_fractions`);
    #: ``None``: the middle of the strip
    collocation: jax.Array | None = field(default=None)

    @property
    def n_span(self) -> int:
        """Spanwise strips of the mesh."""
        return self.nodes.shape[-3] - 1

    @property
    def n_chord(self) -> int:
        """Chordwise panels per surface."""
        return (self.nodes.shape[-2] - 1) // 2

    @property
    def n_surface(self) -> int:
        """Panels on the upper and lower surfaces (the strips, caps excluded)."""
        return self.n_span * 2 * self.n_chord

    @property
    def n_panels(self) -> int:
        """All panels: the surfaces and the end cap(s)."""
        return self.n_surface + self.n_chord * (1 if self.mirror else 2)

    @property
    def corners(self) -> jax.Array:
        """Panel corners ``B + (n_panels, 4, 3)``, surfaces first, then the cap(s)."""
        return panel_corners(self.nodes, self.mirror)

    def trailing_edge_panels(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices ``(lower, upper)`` ``(n_span,)`` of each strip's trailing-edge panels."""
        strip = np.arange(self.n_span) * 2 * self.n_chord
        return strip, strip + 2 * self.n_chord - 1


# --------------------------------------------------------------------------- planform


def reference_area(span: ArrayLike, root_chord: ArrayLike, tip_chord: ArrayLike) -> jax.Array:
    """Planform area of the whole wing, ``S = b (c_r + c_t) / 2`` (m^2)."""
    b, cr, ct = _floats(span, root_chord, tip_chord)
    return 0.5 * b * (cr + ct)


def aspect_ratio(span: ArrayLike, root_chord: ArrayLike, tip_chord: ArrayLike) -> jax.Array:
    """``A = b^2 / S = 2 b / (c_r + c_t)``."""
    b, cr, ct = _floats(span, root_chord, tip_chord)
    return 2.0 * b / (cr + ct)


def mean_aerodynamic_chord(root_chord: ArrayLike, tip_chord: ArrayLike) -> jax.Array:
    """Mean aerodynamic chord of a trapezoidal half-wing, ``(2/3) c_r (1 + l + l^2) / (1 + l)``,
    ``l = c_t / c_r`` (the chord-weighted mean chord, ``(2/S) int c^2 dy``)."""
    cr, ct = _floats(root_chord, tip_chord)
    return (2.0 / 3.0) * (cr * cr + cr * ct + ct * ct) / (cr + ct)


def chords(taper_ratio: ArrayLike, aspect: ArrayLike, span: ArrayLike
           ) -> tuple[jax.Array, jax.Array]:
    """Root and tip chord of a trapezoidal wing of taper ratio ``c_t / c_r``, aspect ratio and
    span: ``c_r = 2 b / (A (1 + l))``, ``c_t = l c_r``."""
    taper, a, b = _floats(taper_ratio, aspect, span)
    root = 2.0 * b / (a * (1.0 + taper))
    return root, taper * root


def _floats(*values: ArrayLike) -> list[jax.Array]:
    dtype = jnp.result_type(jnp.float32, *values)
    return [jnp.asarray(v, dtype=dtype) for v in values]


# --------------------------------------------------------------------------- the mesh


def span_stations(n_span: int, spacing: str = "cosine", dtype=jnp.float32) -> jax.Array:
    """``n_span + 1`` stations ``eta`` from 0 (root) to 1 (tip), exactly at both ends."""
    if spacing not in SPACINGS:
        raise ValueError(f"span_spacing: expected one of {', '.join(SPACINGS)}, "
                         f"got {spacing!r}")
    eta = _stations(np.arange(n_span + 1, dtype=np.float64) / n_span, spacing)
    eta[0], eta[-1] = 0.0, 1.0
    return jnp.asarray(eta, dtype=dtype)


def _stations(t: np.ndarray, spacing: str) -> np.ndarray:
    """The station ``eta`` at the spacing's parameter ``t`` (0 root, 1 tip)."""
    if spacing == "cosine":
        return np.sin(0.5 * np.pi * t)
    if spacing == "full-cosine":
        return 0.5 * (1.0 - np.cos(np.pi * t))
    return t.copy()


def span_fractions(n_span: int, spacing: str = "cosine", dtype=jnp.float32) -> jax.Array:
    """Where the collocation points of each strip lie ``(n_span,)``, 0 at its inboard and 1 at
    its outboard station: at the middle of the strip in the spacing's parameter, where the
    load, smooth in that parameter (the lifting-line angle for ``"cosine"``), is best
    sampled."""
    if spacing not in SPACINGS:
        raise ValueError(f"span_spacing: expected one of {', '.join(SPACINGS)}, "
                         f"got {spacing!r}")
    j = np.arange(n_span, dtype=np.float64)
    inner, middle, outer = (_stations((j + k) / n_span, spacing) for k in (0.0, 0.5, 1.0))
    return jnp.asarray((middle - inner) / (outer - inner), dtype=dtype)


@partial(jax.jit, static_argnames=("n_chord", "n_span", "span_spacing"))
def mesh(span: ArrayLike, root_chord: ArrayLike, tip_chord: ArrayLike, sweep_deg: ArrayLike,
         *, root: tuple[ArrayLike, ArrayLike, ArrayLike] = (12.0, 2.0, 0.4),
         tip: tuple[ArrayLike, ArrayLike, ArrayLike] = (12.0, 2.0, 0.4),
         dihedral_deg: ArrayLike = 0.0, twist_deg: ArrayLike = 0.0, n_chord: int = 20,
         n_span: int = 10, span_spacing: str = "full-cosine") -> Mesh:
    """The starboard half-wing mesh of the module docstring, for a batch of wings.

    Parameters
    ----------
    span, root_chord, tip_chord : array
        Full span ``b`` (m, tip to tip) and the root and tip chords (m).
    sweep_deg : array
        Leading-edge sweep (deg, positive aft).
    root, tip : (thickness, camber, location)
        NACA 4-digit parameters of the root and tip sections: thickness and camber in % chord,
        location of maximum camber as a fraction of chord (NACA 2412 is ``(12, 2, 0.4)``).
    dihedral_deg : array
        Dihedral (deg, tips up).
    twist_deg : array
        Incidence of the tip relative to the root (deg, nose up positive), linear along the
        span, about the quarter chord.
    n_chord, n_span : int
        Panels per surface chordwise, strips on the half span (static).
    span_spacing : str
        ``"full-cosine"`` (clustered at root and tip), ``"cosine"`` (half-cosine, clustered at
        the tip) or ``"uniform"`` (static).

    All array inputs broadcast to a batch shape ``B``; the mesh's ``nodes`` are
    ``B + (n_span + 1, 2 n_chord + 1, 3)``. The inputs are not checked (see :func:`validate`).
    """
    values = (span, root_chord, tip_chord, sweep_deg, *root, *tip, dihedral_deg, twist_deg)
    dtype = jnp.result_type(jnp.float32, *values)
    arrays = jnp.broadcast_arrays(*(jnp.asarray(v, dtype=dtype) for v in values))
    b, cr, ct, sweep, tr, mr, pr, tt, mt, pt, dihedral, twist = arrays
    eta = span_stations(n_span, span_spacing, dtype)  # (n_span + 1,)

    def along(q_root, q_tip):  # linear in eta: B + (n_span + 1,)
        return q_root[..., None] + (q_tip - q_root)[..., None] * eta

    # a symmetric end does not use its location: take the other end's, so that the location
    # stays away from 0 where the interpolated camber is small
    pr = jnp.where(mr == 0.0, pt, pr)
    pt = jnp.where(mt == 0.0, pr, pt)
    section = naca.coordinates(along(tr, tt), along(mr, mt), along(pr, pt), 2 * n_chord,
                               closed_te=True)  # B + (n_span + 1, 2 n_chord + 1, 2), chord 1
    # the closed thickness form has y_t(1) = 0 and the camber line y_c(1) = 0, up to round-off:
    # both trailing-edge nodes exactly (1, 0), so that the surfaces share them
    edge = jnp.asarray([1.0, 0.0], dtype)
    section = section.at[..., 0, :].set(edge).at[..., -1, :].set(edge)
    xs, zs = section[..., 0] - 0.25, section[..., 1]  # about the quarter chord
    theta = jnp.deg2rad(twist)[..., None, None] * eta[:, None]
    cos_t, sin_t = jnp.cos(theta), jnp.sin(theta)
    x_rot = 0.25 + xs * cos_t + zs * sin_t  # nose up for theta > 0
    z_rot = -xs * sin_t + zs * cos_t
    chord = along(cr, ct)[..., None]
    y = (0.5 * b)[..., None] * eta  # B + (n_span + 1,)
    x_le = (y * jnp.tan(jnp.deg2rad(sweep))[..., None])[..., None]
    z_le = (y * jnp.tan(jnp.deg2rad(dihedral))[..., None])[..., None]
    nodes = jnp.stack([x_le + chord * x_rot, jnp.broadcast_to(y[..., None], x_rot.shape),
                       z_le + chord * z_rot], axis=-1)
    fraction = jnp.broadcast_to(span_fractions(n_span, span_spacing, dtype), b.shape + (n_span,))
    return Mesh(nodes, reference_area(b, cr, ct), mean_aerodynamic_chord(cr, ct), True, fraction)


def panel_corners(nodes: jax.Array, mirror: bool = True) -> jax.Array:
    """Corners ``B + (n_panels, 4, 3)`` of a node grid ``B + (n_span + 1, 2 n_chord + 1, 3)``.

    The surface panels strip by strip, then the cap closing the last station (the tip) and,
    unless ``mirror``, the cap closing the first station; corners ordered so that
    ``(c3 - c1) x (c4 - c2)`` is the outward normal (module docstring).
    """
    a = nodes[..., :-1, :-1, :]
    b = nodes[..., :-1, 1:, :]
    c = nodes[..., 1:, 1:, :]
    d = nodes[..., 1:, :-1, :]
    surface = jnp.stack([a, b, c, d], axis=-2)
    surface = surface.reshape(surface.shape[:-4] + (-1, 4, 3))
    parts = [surface, _cap(nodes[..., -1, :, :], outward_positive=True)]
    if not mirror:
        parts.append(_cap(nodes[..., 0, :, :], outward_positive=False))
    return jnp.concatenate(parts, axis=-3)


def _cap(section: jax.Array, outward_positive: bool) -> jax.Array:
    """Flat cap panels ``(..., n_chord, 4, 3)`` closing a section ``(..., 2 n_chord + 1, 3)``.

    Panel ``s`` joins the lower and upper nodes at the chordwise stations ``s`` and ``s + 1``
    from the leading edge (the first and last are triangles); its normal points to ``+y`` for
    the outer end of the mesh (``outward_positive``), to ``-y`` for the inner one.
    """
    n = (section.shape[-2] - 1) // 2
    lower = section[..., n::-1, :]  # leading edge to trailing edge
    upper = section[..., n:, :]
    l0, l1, u0, u1 = lower[..., :-1, :], lower[..., 1:, :], upper[..., :-1, :], upper[..., 1:, :]
    order = [l0, u0, u1, l1] if outward_positive else [l0, l1, u1, u0]
    return jnp.stack(order, axis=-2)


def full_span(half: Mesh) -> Mesh:
    """The whole wing as one mesh without a mirror: the half mesh and its image across
    ``y = 0`` joined at the root (``2 n_span`` strips from the port tip to the starboard tip,
    both ends capped). Solving it with ``mirror=False`` is the mirrored solve done the long way
    (for tests)."""
    if not half.mirror:
        raise ValueError("half: expected a mirrored half-span mesh (mirror=True)")
    image = half.nodes[..., :0:-1, :, :] * jnp.asarray([1.0, -1.0, 1.0], half.nodes.dtype)
    nodes = jnp.concatenate([image, half.nodes], axis=-3)
    fraction = None
    if half.collocation is not None:
        fraction = jnp.concatenate([1.0 - half.collocation[..., ::-1], half.collocation], axis=-1)
    return Mesh(nodes, half.area, half.chord, False, fraction)


# --------------------------------------------------------------------------- host-side checks


def validate(span: ArrayLike, root_chord: ArrayLike, tip_chord: ArrayLike,
             sweep_deg: ArrayLike, *, root=(12.0, 2.0, 0.4), tip=(12.0, 2.0, 0.4),
             dihedral_deg: ArrayLike = 0.0, twist_deg: ArrayLike = 0.0,
             n_chord: int | None = None, n_span: int | None = None,
             span_spacing: str | None = None) -> None:
    """Raise a one-line ``ValueError`` naming the first parameter that :func:`mesh` cannot use.

    Accepted: ``span``, ``root_chord`` and ``tip_chord`` finite and ``> 0`` (m); ``sweep_deg``,
    ``dihedral_deg`` and ``twist_deg`` finite with magnitude below 90 deg; ``root`` and ``tip``
    NACA 4-digit sections (:func:`naca.validate`: thickness in (0, 40] % chord, camber in [0, 9.5]
    % chord, location in (0, 1) where the camber is not 0), the message prefixed with ``root`` or
    ``tip``; all broadcastable; ``n_chord >= MIN_N_CHORD`` (4) and ``n_span >= MIN_N_SPAN`` (2)
    integers, ``span_spacing`` one of :data:`SPACINGS`. Host-side (NumPy): call outside ``jit``.
    """
    named = {"span": span, "root_chord": root_chord, "tip_chord": tip_chord,
             "sweep_deg": sweep_deg, "dihedral_deg": dihedral_deg, "twist_deg": twist_deg}
    arrays = {name: naca.host_array(name, value) for name, value in named.items()}
    for name, part in (("root", root), ("tip", tip)):
        if not isinstance(part, tuple | list) or len(part) != 3:
            raise ValueError(f"{name}: expected (thickness % chord, camber % chord, location "
                             f"of max camber), got {part!r}")
        try:
            naca.validate(*part)
        except ValueError as error:
            raise ValueError(f"{name} {error}") from None
        for label, value in zip(("thickness", "camber", "location"), part, strict=True):
            arrays[f"{name} {label}"] = np.asarray(value, dtype=np.float64)
    try:
        np.broadcast_shapes(*(a.shape for a in arrays.values()))
    except ValueError:
        shapes = ", ".join(f"{k} {a.shape}" for k, a in arrays.items())
        raise ValueError(f"span, root_chord, ...: shapes do not broadcast ({shapes})") from None
    for name, unit in (("span", "m"), ("root_chord", "m"), ("tip_chord", "m")):
        bad = ~(arrays[name] > 0.0)
        if bad.any():
            raise ValueError(f"{name}: expected > 0 {unit}, "
                             f"got {naca.first_offender(arrays[name], bad)}")
    for name in ("sweep_deg", "dihedral_deg", "twist_deg"):
        bad = ~(np.abs(arrays[name]) < _MAX_ANGLE)
        if bad.any():
            raise ValueError(f"{name}: expected a magnitude below {_MAX_ANGLE:g} deg, "
                             f"got {naca.first_offender(arrays[name], bad)}")
    for name, count, least in (("n_chord", n_chord, MIN_N_CHORD),
                               ("n_span", n_span, MIN_N_SPAN)):
        if count is None:
            continue
        if isinstance(count, bool) or not isinstance(count, int | np.integer):
            raise ValueError(f"{name}: expected an integer, got {count!r}")
        if count < least:
            raise ValueError(f"{name}: expected at least {least}, got {count}")
    if span_spacing is not None and span_spacing not in SPACINGS:
        raise ValueError(f"span_spacing: expected one of {', '.join(SPACINGS)}, "
                         f"got {span_spacing!r}")
