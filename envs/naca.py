"""NACA 4-digit sections as pure JAX functions of arrays.

The morphing-airfoil problem of the dissertation (Lampton, A., 2009, Ch. VIII) changes the shape
of a NACA 4-digit section through three of its four inputs (the fourth is the angle of attack):

* thickness ``t``, maximum thickness in % chord (the last two digits, ``12`` in NACA 2412);
* camber ``m``, maximum camber in % chord (the first digit, ``2`` in NACA 2412);
* location ``p`` of maximum camber as a fraction of the chord (the second digit / 10, ``0.4``).

The chord is 1; ``x`` runs from the leading edge (0) to the trailing edge (1).

Geometry (Abbott & von Doenhoff, *Theory of Wing Sections*, Sec. 6.4)
---------------------------------------------------------------------
Half-thickness, with ``tau = t / 100``::

    y_t = 5 tau (0.2969 sqrt(x) - 0.1260 x - 0.3516 x^2 + 0.2843 x^3 - C x^4)

``C = 0.1015`` is the standard section, whose trailing edge is open (``y_t(1) = 0.0105 tau``, a
gap of 0.126 % chord at 12 % thickness); ``C = 0.1036`` closes it (``y_t(1) = 0``). The choice is
made in one place: the keyword ``closed_te`` (default ``False``, the standard open edge, the
decision of SPEC-ENVS Sec. 6.2) selects :data:`C_OPEN` or :data:`C_CLOSED`.

Camber line, with ``mm = m / 100`` and ``p`` as fractions of the chord::

    y_c = mm / p^2 (2 p x - x^2)                    0 <= x <= p
    y_c = mm / (1 - p)^2 ((1 - 2 p) + 2 p x - x^2)  p <  x <= 1

and its slope ``dy_c/dx = 2 mm / p^2 (p - x)`` forward, ``2 mm / (1 - p)^2 (p - x)`` aft. The
surfaces are offset normal to the camber line, ``theta = atan(dy_c/dx)``::

    x_u = x - y_t sin(theta),  y_u = y_c + y_t cos(theta)     upper surface
    x_l = x + y_t sin(theta),  y_l = y_c - y_t cos(theta)     lower surface

With ``m = 0`` the section is symmetric whatever ``p`` is (``p`` is not used, so ``p = 0`` is
allowed there; the formulas are guarded so that no ``0 / 0`` appears).

Nodes for the panel method (Katz & Plotkin, *Low-Speed Aerodynamics*, Program 8 convention)
--------------------------------------------------------------------------------------------
``x`` stations are cosine spaced, ``x_k = (1 - cos(pi k / h)) / 2`` for ``k = 0..h`` with
``h = n_panels / 2`` stations per surface, which clusters nodes at both edges. The nodes run
clockwise: from the trailing edge along the **lower** surface to the leading edge and back along
the **upper** surface::

    node 0          lower trailing-edge point (x_l, y_l at x = 1)
    node h          leading edge (0, 0), shared by both surfaces
    node n_panels   upper trailing-edge point

so ``n_panels`` panels have ``n_panels + 1`` nodes, with the first and last at the trailing
edge (they coincide for the closed edge and differ by the gap for the open one). The layout
needs an **even** panel count (equal numbers of panels on both surfaces, the leading edge a
node); :func:`validate` also asks for at least :data:`MIN_PANELS` panels.

Functions
---------
:func:`thickness_distribution`, :func:`camber_line`, :func:`camber_slope`,
:func:`surfaces` and :func:`coordinates` are pure, vectorised and broadcast over any leading
batch shape of their section parameters; :func:`coordinates` is jitted with ``n_panels`` and
``closed_te`` static. They do not check their inputs (they must trace); the host-side
:func:`validate` raises a ``ValueError`` naming the parameter for inputs the geometry does not
represent. :func:`check_limits` / :func:`within_limits` test the learning problem's state limits
(Table XV of the dissertation), a separate and narrower matter.

Dtypes follow the inputs: float32 under JAX's default configuration, float64 when a section
parameter is float64 and ``jax_enable_x64`` is on. Integer inputs become JAX's default float.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = [
    "C_CLOSED",
    "C_OPEN",
    "LIMITS",
    "MAX_CAMBER",
    "MAX_THICKNESS",
    "MIN_PANELS",
    "camber_line",
    "camber_slope",
    "check_limits",
    "coordinates",
    "cosine_stations",
    "designation",
    "first_offender",
    "host_array",
    "surfaces",
    "thickness_distribution",
    "validate",
    "within_limits",
]

#: ``x^4`` coefficient of the standard thickness distribution (open trailing edge).
C_OPEN = 0.1015
#: ``x^4`` coefficient that closes the trailing edge (``y_t(1) = 0``).
C_CLOSED = 0.1036
_THICKNESS_COEFFICIENTS = (0.2969, -0.1260, -0.3516, 0.2843)  # sqrt(x), x, x^2, x^3

#: Smallest panel count :func:`validate` accepts (the node layout also needs it even).
MIN_PANELS = 20
#: Largest thickness (% chord) :func:`validate` accepts. Beyond about 40 % the offset surfaces of
#: a cambered section fold over near the trailing edge (x_l and x_u stop being monotonic) and the
#: formula is far outside the range it was fitted for (NACA tested 6-25 %).
MAX_THICKNESS = 40.0
#: Largest camber (% chord) :func:`validate` accepts: the first digit of the designation, 0-9.
MAX_CAMBER = 9.5

#: State limits of the learning problem (dissertation Table XV): (lower, upper) for thickness
#: (% chord), camber (% chord), location of max camber (fraction of chord), angle of attack (deg).
LIMITS: dict[str, tuple[float, float]] = {
    "thickness": (10.0, 18.0),
    "camber": (0.0, 5.0),
    "location": (0.2, 0.8),
    "alpha_deg": (-5.0, 5.0),
}
_LIMIT_UNITS = {"thickness": "% chord", "camber": "% chord", "location": "of chord",
                "alpha_deg": "deg"}
# Tolerance of the limit checks, relative to the width of the range: grid vertices computed as
# ``lower + k h`` can land a few ulps outside.
_LIMIT_RTOL = 1e-9


# --------------------------------------------------------------------------- pure geometry


def _float(x: ArrayLike, *others: ArrayLike) -> jax.Array:
    """``x`` as a JAX array of the floating dtype the inputs promote to (at least float32)."""
    dtype = jnp.result_type(jnp.float32, x, *others)
    return jnp.asarray(x, dtype=dtype)


def thickness_distribution(x: ArrayLike, thickness: ArrayLike, closed_te: bool = False
                           ) -> jax.Array:
    """Half-thickness ``y_t(x)`` (chord 1) of a section ``thickness`` % chord thick.

    ``x`` and ``thickness`` broadcast. ``closed_te`` picks ``C = 0.1036`` instead of the standard
    ``0.1015``. ``x`` outside ``[0, 1]`` is not meaningful (``sqrt`` of negative ``x`` is NaN).
    """
    x = _float(x, thickness)
    tau = _float(thickness, x) / 100.0
    a0, a1, a2, a3 = _THICKNESS_COEFFICIENTS
    a4 = C_CLOSED if closed_te else C_OPEN
    poly = a0 * jnp.sqrt(x) + x * (a1 + x * (a2 + x * (a3 - a4 * x)))
    return 5.0 * tau * poly


def _camber_parts(x: jax.Array, camber: jax.Array, location: jax.Array
                  ) -> tuple[jax.Array, jax.Array]:
    """``(y_c, dy_c/dx)``, guarded for ``camber = 0`` with any ``location``."""
    mm = camber / 100.0
    flat = mm == 0.0
    # A symmetric section does not use p; any p in (0, 1) keeps the unused branch finite.
    p = jnp.where(flat, 0.5, location)
    fore = x <= p
    scale = jnp.where(fore, mm / p**2, mm / (1.0 - p) ** 2)
    y = scale * jnp.where(fore, 2.0 * p * x - x**2, (1.0 - 2.0 * p) + 2.0 * p * x - x**2)
    slope = 2.0 * scale * (p - x)
    return y, slope


def camber_line(x: ArrayLike, camber: ArrayLike, location: ArrayLike) -> jax.Array:
    """Camber line ``y_c(x)`` (chord 1) for camber ``camber`` % chord at ``location`` (fraction).

    All three broadcast. ``camber = 0`` gives zero whatever ``location`` is.
    """
    x = _float(x, camber, location)
    return _camber_parts(x, _float(camber, x), _float(location, x))[0]


def camber_slope(x: ArrayLike, camber: ArrayLike, location: ArrayLike) -> jax.Array:
    """Slope ``dy_c/dx`` of :func:`camber_line` (continuous at ``x = p``)."""
    x = _float(x, camber, location)
    return _camber_parts(x, _float(camber, x), _float(location, x))[1]


def surfaces(x: ArrayLike, thickness: ArrayLike, camber: ArrayLike, location: ArrayLike,
             closed_te: bool = False) -> tuple[jax.Array, jax.Array]:
    """Upper and lower surface points at the camber-line stations ``x``.

    The section parameters broadcast to a batch shape ``B``; ``x`` has shape ``(k,)`` (or
    broadcasts against ``B + (k,)``). Returns ``(upper, lower)``, each ``B + (k, 2)`` with the
    last axis ``(x, y)``; the surfaces are offset by ``y_t`` normal to the camber line.
    """
    x = _float(x, thickness, camber, location)
    t = _float(thickness, x)[..., None]
    m = _float(camber, x)[..., None]
    p = _float(location, x)[..., None]
    yt = thickness_distribution(x, t, closed_te)
    yc, slope = _camber_parts(x, m, p)
    theta = jnp.arctan(slope)
    s, c = jnp.sin(theta), jnp.cos(theta)
    x_b = jnp.broadcast_to(x, yt.shape)
    upper = jnp.stack([x_b - yt * s, yc + yt * c], axis=-1)
    lower = jnp.stack([x_b + yt * s, yc - yt * c], axis=-1)
    return upper, lower


def cosine_stations(n_per_side: int, dtype: jnp.dtype | type = jnp.float32) -> jax.Array:
    """``n_per_side + 1`` cosine-spaced stations ``(1 - cos(pi k / n)) / 2``, 0 to 1 exactly."""
    k = np.arange(n_per_side + 1, dtype=np.float64)
    x = 0.5 * (1.0 - np.cos(np.pi * k / n_per_side))
    x[0], x[-1] = 0.0, 1.0
    return jnp.asarray(x, dtype=dtype)


@partial(jax.jit, static_argnames=("n_panels", "closed_te"))
def coordinates(thickness: ArrayLike, camber: ArrayLike, location: ArrayLike,
                n_panels: int = 160, closed_te: bool = False) -> jax.Array:
    """Panel nodes of NACA 4-digit sections, ``B + (n_panels + 1, 2)``.

    ``thickness`` (% chord), ``camber`` (% chord) and ``location`` (fraction of chord) broadcast
    to the batch shape ``B``. Nodes run from the lower trailing-edge point along the lower
    surface to the leading edge (node ``n_panels // 2``) and back along the upper surface to the
    upper trailing-edge point (the module docstring has the details). ``n_panels`` must be even
    (static, as is ``closed_te``); inputs are not checked here, see :func:`validate`.
    """
    if n_panels % 2 or n_panels < 2:
        raise ValueError(f"n_panels: expected an even count of at least 2, got {n_panels}")
    t = _float(thickness, camber, location)
    x = cosine_stations(n_panels // 2, t.dtype)
    upper, lower = surfaces(x, t, _float(camber, t), _float(location, t), closed_te)
    # lower surface from the trailing edge (x = 1) to the leading edge, then the upper surface
    # from the station after the leading edge back to the trailing edge
    return jnp.concatenate([lower[..., ::-1, :], upper[..., 1:, :]], axis=-2)


# --------------------------------------------------------------------------- host-side checks


def host_array(name: str, value: ArrayLike) -> np.ndarray:
    """``value`` as a float64 NumPy array, for the host-side checks (:func:`validate`,
    :func:`wingmesh.validate`); a ``ValueError`` naming ``name`` for values that are not real
    numbers or not finite."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected real numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, "
                         f"got {first_offender(arr, ~np.isfinite(arr))}")
    return arr


def first_offender(arr: np.ndarray, bad: np.ndarray) -> str:
    """The first offending value of ``arr`` where the mask ``bad`` is set, as text for a
    ``ValueError``, with the count of the others (``bad`` may have the broadcast shape of
    several inputs)."""
    values = np.broadcast_to(arr, np.shape(bad))[np.asarray(bad)]
    text = f"{float(values.flat[0]):g}" if values.size else "?"
    return text if values.size <= 1 else f"{text} (and {values.size - 1} more)"


def validate(thickness: ArrayLike, camber: ArrayLike = 0.0, location: ArrayLike = 0.4,
             n_panels: int | None = None) -> None:
    """Raise ``ValueError`` naming the parameter if the inputs are not a NACA 4-digit section.

    Accepted: ``0 < thickness <= MAX_THICKNESS`` (% chord), ``0 <= camber <= MAX_CAMBER``
    (% chord), ``0 < location < 1`` wherever ``camber > 0`` (any ``location`` where
    ``camber = 0``), all finite and broadcastable; ``n_panels`` (if given) an even integer
    ``>= MIN_PANELS``. Arrays are checked element by element; this runs on the host (NumPy), so
    call it outside ``jit``. These are the limits of the geometry, not the learning problem's
    state limits (:func:`check_limits`).
    """
    t = host_array("thickness", thickness)
    m = host_array("camber", camber)
    p = host_array("location", location)
    try:
        t, m, p = np.broadcast_arrays(t, m, p)
    except ValueError:
        raise ValueError(
            f"thickness, camber, location: shapes {np.shape(t)}, {np.shape(m)}, {np.shape(p)} "
            "do not broadcast") from None
    bad = ~((t > 0.0) & (t <= MAX_THICKNESS))
    if bad.any():
        raise ValueError(f"thickness: expected 0 < thickness <= {MAX_THICKNESS:g} (% chord), "
                         f"got {first_offender(t, bad)}")
    bad = m < 0.0
    if bad.any():
        raise ValueError(f"camber: expected camber >= 0 (% chord; a negative camber is the "
                         f"mirrored section at -alpha), got {first_offender(m, bad)}")
    bad = m > MAX_CAMBER
    if bad.any():
        raise ValueError(f"camber: expected camber <= {MAX_CAMBER:g} (% chord), "
                         f"got {first_offender(m, bad)}")
    bad = (m > 0.0) & ~((p > 0.0) & (p < 1.0))
    if bad.any():
        raise ValueError("location: expected 0 < location < 1 (fraction of chord) for a "
                         f"cambered section, got {first_offender(p, bad)}")
    if n_panels is not None:
        if isinstance(n_panels, bool) or not isinstance(n_panels, int | np.integer):
            raise ValueError(f"n_panels: expected an integer, got {n_panels!r}")
        if n_panels < MIN_PANELS:
            raise ValueError(f"n_panels: expected at least {MIN_PANELS} panels, got {n_panels}")
        if n_panels % 2:
            raise ValueError(f"n_panels: expected an even count (as many panels on the lower "
                             f"as on the upper surface), got {n_panels}")


def within_limits(thickness: ArrayLike | None = None, camber: ArrayLike | None = None,
                  location: ArrayLike | None = None, alpha_deg: ArrayLike | None = None
                  ) -> np.ndarray:
    """Boolean mask: every given parameter inside its Table XV range (:data:`LIMITS`).

    Parameters left as ``None`` are not tested (they are held fixed by the problem). The given
    ones broadcast; the ends of the ranges are inside (with a tolerance of ``1e-9`` of the range
    width for grid round-off). NaN is outside.
    """
    given = {k: v for k, v in (("thickness", thickness), ("camber", camber),
                               ("location", location), ("alpha_deg", alpha_deg))
             if v is not None}
    mask = np.asarray(True)
    for name, value in given.items():
        mask = mask & _inside(name, np.asarray(value, dtype=np.float64))
    return mask


def _inside(name: str, value: np.ndarray) -> np.ndarray:
    lo, hi = LIMITS[name]
    tol = _LIMIT_RTOL * (hi - lo)
    return (value >= lo - tol) & (value <= hi + tol)


def check_limits(thickness: ArrayLike | None = None, camber: ArrayLike | None = None,
                 location: ArrayLike | None = None, alpha_deg: ArrayLike | None = None) -> None:
    """Raise ``ValueError`` naming the first parameter outside its Table XV range.

    Thickness 10-18 % chord, camber 0-5 % chord, location of max camber 0.2-0.8 of the chord,
    angle of attack -5 to 5 deg (:data:`LIMITS`). ``None`` skips a parameter.
    """
    for name, value in (("thickness", thickness), ("camber", camber), ("location", location),
                        ("alpha_deg", alpha_deg)):
        if value is None:
            continue
        arr = np.asarray(value, dtype=np.float64)
        bad = ~_inside(name, arr)
        if bad.any():
            lo, hi = LIMITS[name]
            raise ValueError(f"{name}: outside the state limits {lo:g} to {hi:g} "
                             f"{_LIMIT_UNITS[name]} (Table XV), got {first_offender(arr, bad)}")


def designation(thickness: float, camber: float, location: float) -> str:
    """The NACA designation of integral parameters, e.g. ``(12, 2, 0.4) -> 'NACA 2412'``.

    Non-integral parameters give a descriptive string instead, e.g. ``'NACA m2.15 p0.4 t12'``.
    """
    digits = (camber, location * 10.0, thickness)
    if all(math.isclose(d, round(d), abs_tol=1e-9) for d in digits) and camber < 10 \
            and location * 10 < 10 and thickness < 100:
        m, p, t = (int(round(d)) for d in digits)
        return f"NACA {m}{p if m else 0}{t:02d}"
    return f"NACA m{camber:g} p{location:g} t{thickness:g}"
