"""Thermal updraft field of Allen (2006) in JAX.

This module implements the statistical updraft model of

    Allen, M. J., *Updraft model for development of autonomous soaring
    uninhabited air vehicles*, AIAA 2006-1510 (44th AIAA Aerospace Sciences
    Meeting, Reno, NV, 2006),

as it is used for the soaring learning problem of the dissertation (Lampton,
A., 2009, Ch. X). A field is a set of ``N`` convective updrafts ("thermals")
scattered over a rectangular area ``A = X * Y``. The vertical air velocity at a
point depends only on the height ``z`` above ground and on the horizontal
distance ``r`` to the *nearest* updraft centre.

Model
-----
With the convective velocity scale ``w*`` (m/s) and the mixing-layer thickness
``zi`` (m), ``zz = z / zi`` and, for updraft ``i`` with gains ``wgain_i`` and
``rgain_i``::

    wbar  = w* zz^(1/3) (1 - 1.1 zz)                  mean updraft velocity, m/s
    rbar  = 0.102 zz^(1/3) (1 - 0.25 zz) zi           mean outer radius, m
    r2    = max(10, rbar rgain_i)                     outer radius, m
    r1/r2 = 0.0011 r2 + 0.14  (r2 < 600 m), else 0.8  inner / outer radius
    wt    = wbar wgain_i                              updraft velocity, m/s
    wc    = 3 wt (r2^3 - r2^2 r1) / (r2^3 - r1^3)     peak velocity, m/s

Bell-shaped profile, applied only for ``0 < z < zi`` (zero elsewhere), with the
shape constants ``(k1, k2, k3, k4)`` of the tabulated ``r1/r2`` nearest to the
updraft's ratio (:data:`K_TABLE`)::

    ws = max(1 / (1 + (k1 |r/r2 + k3|)^k2) + k4 r/r2, 0)

Downdraft ring and environment sink::

    w1  = (pi/6) sin(pi r/r2)  if r > r1 and r/r2 < 2, else 0
    swd = 2.5 (zz - 0.5)       if 0.5 < zz <= 0.9,     else 0
    wd  = min(swd w1, 0)
    w2  = ws wc + wd wt
    At  = N pi rbar^2                                 area covered by updrafts, m^2
    we  = min(-At wbar (1 - swd) / (A - At), 0)       if the sink is on, else 0

Final vertical velocity (m/s, positive upwards)::

    w = w2 (1 - we/wc) + we   if r > r1
    w = w2                    otherwise

The factor ``(1 - we/wc)`` scales the profile outside the core so that the
updraft still peaks at ``wc`` while the surrounding air sinks at ``we``; mass
continuity of the mean updraft flux ``At wbar`` against the area ``A - At``
fixes ``we``.

Conventions
-----------
* Units: metres, metres per second. ``points`` are ``(..., 3)`` arrays of
  ``x, y, z`` with ``z`` the height above ground.
* Only the nearest centre counts (horizontal distance; the first index wins a
  tie), exactly as in Allen's reference implementation.
* Dtypes follow the inputs: float32 under JAX's default configuration, float64
  when the points and field are float64 (``jax.enable_x64``). No dtype is
  forced anywhere.
* ``wc = 0`` (at ``z = 0``) is guarded: every output is finite for every real
  height, including ``z = 0`` and ``z >= zi`` (where the updraft part is zero
  and, because ``wbar <= 0`` above ``zi / 1.1``, ``w = 0``).
* ``At > A`` makes the sink undefined. The field builders raise a
  ``ValueError`` on the host (at the field's reference height, see
  :func:`random_field` and :func:`given_field`). Should a traced evaluation
  meet ``At >= A`` at some other height anyway, the sink is set to zero there
  instead of producing ``inf``/``NaN``.

All evaluation functions are pure and vectorised over any leading shape of
``points``. They are already wrapped in :func:`jax.jit` (compiled once per
input shape and dtype; op-by-op dispatch of the model would cost seconds for
every new shape) and compose with further ``jit``, ``vmap`` and ``grad``.
:class:`UpdraftField` is a pytree (``sink`` is static), so a field can be
passed to jitted functions or mapped over with :func:`jax.vmap`.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = [
    "K_TABLE",
    "UpdraftField",
    "UpdraftGeometry",
    "allen_updraft_count",
    "given_field",
    "in_sink",
    "nearest_updraft",
    "peak_velocity",
    "random_field",
    "updraft_geometry",
    "vertical_velocity",
]

#: Allen's shape constants: columns r1/r2, k1, k2, k3, k4 (AIAA 2006-1510, Table 1).
K_TABLE = np.array(
    [
        [0.14, 1.5352, 2.5826, -0.0113, -0.1950],
        [0.25, 1.5265, 3.6054, -0.0176, -0.1265],
        [0.36, 1.4866, 4.8356, -0.0320, -0.0818],
        [0.47, 1.2042, 7.7904, 0.0848, -0.0445],
        [0.58, 0.8816, 13.9720, 0.3404, -0.0216],
        [0.69, 0.7067, 23.9940, 0.5689, -0.0099],
        [0.80, 0.6189, 42.7965, 0.7157, -0.0033],
    ]
)
# Row boundaries (midpoints between tabulated ratios): a ratio below the first
# boundary takes row 0, a ratio at or above boundary j takes row j + 1.
_K_BOUNDS = np.array([0.195, 0.305, 0.415, 0.525, 0.635, 0.745])

_MIN_R2 = 10.0  # m, smallest outer radius
_R2_SAT = 600.0  # m, r1/r2 saturates at 0.8 from here on
_RBAR_PEAK = 0.102 * 0.75  # rbar / zi at zz = 1, the largest mean radius of the layer


# --------------------------------------------------------------------------- field


@dataclasses.dataclass(frozen=True, eq=False)
class UpdraftField:
    """Parameters of one updraft field (a JAX pytree; ``sink`` is static).

    Attributes
    ----------
    centres : jax.Array
        ``(n_updrafts, 2)`` horizontal positions ``x, y`` of the updraft
        centres, m.
    wgain : jax.Array
        ``(n_updrafts,)`` velocity gains, ``wt = wbar * wgain``.
    rgain : jax.Array
        ``(n_updrafts,)`` radius gains, ``r2 = max(10, rbar * rgain)``.
    w_star : float or jax.Array
        Convective velocity scale ``w*``, m/s.
    zi : float or jax.Array
        Mixing-layer thickness (convective boundary-layer depth), m.
    area : float or jax.Array
        Area ``A = X * Y`` of the field in the sink formula, m^2.
    sink : bool
        Whether the environment sink ``we`` is applied (static under ``jit``).

    Notes
    -----
    Build fields with :func:`random_field` or :func:`given_field`, which
    validate their arguments; the constructor itself does no checking so that
    JAX can rebuild the pytree from traced leaves.
    """

    centres: jax.Array
    wgain: jax.Array
    rgain: jax.Array
    w_star: float | jax.Array
    zi: float | jax.Array
    area: float | jax.Array
    sink: bool = True

    @property
    def n_updrafts(self) -> int:
        """Number of updrafts ``N`` (static: the leading dimension of ``centres``)."""
        return self.centres.shape[-2]


jax.tree_util.register_dataclass(
    UpdraftField,
    data_fields=["centres", "wgain", "rgain", "w_star", "zi", "area"],
    meta_fields=["sink"],
)


class UpdraftGeometry(NamedTuple):
    """Updraft parameters at a height (see :func:`updraft_geometry`).

    ``wbar``, ``rbar``, ``swd`` and ``we`` have the shape of ``z``; the
    per-updraft entries ``r2``, ``r1``, ``r1_r2``, ``wt`` and ``wc`` have shape
    ``z.shape + (n_updrafts,)``. Lengths in m, velocities in m/s.
    """

    wbar: jax.Array  # mean updraft velocity
    rbar: jax.Array  # mean outer radius
    r2: jax.Array  # outer radius per updraft
    r1: jax.Array  # inner radius per updraft
    r1_r2: jax.Array  # r1 / r2 per updraft
    wt: jax.Array  # updraft velocity per updraft
    wc: jax.Array  # peak velocity per updraft
    swd: jax.Array  # downdraft scale
    we: jax.Array  # environment sink velocity (0 when the sink is off)


# --------------------------------------------------------------------------- host-side checks


def _positive_scalar(name: str, value: object, what: str) -> float:
    """Return ``value`` as a finite positive Python float or raise naming ``name``."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {what}, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return v


def _mean_radius_host(z: float, zi: float) -> float:
    """Allen's mean outer radius ``rbar`` (m) at height ``z`` on the host."""
    zz = z / zi
    return float(0.102 * np.cbrt(zz) * (1.0 - 0.25 * zz) * zi)


def _check_coverage(n: int, rbar: float, area: float, where: str) -> None:
    """Raise if the updrafts cover more than the area (``At = N pi rbar^2 > A``)."""
    at = n * math.pi * rbar**2
    if at > area:
        raise ValueError(
            f"area: {n} updrafts of mean radius rbar = {rbar:.4g} m cover "
            f"At = N pi rbar^2 = {at:.4g} m^2 {where}, more than the field area "
            f"A = {area:.4g} m^2; the environment sink we = -At wbar (1 - swd) / (A - At) "
            "is undefined (use fewer updrafts or a larger area)"
        )


def _float_array(x: ArrayLike) -> jax.Array:
    """``jnp.asarray`` that keeps inexact dtypes and turns integers/bools into JAX's float."""
    a = jnp.asarray(x)
    if not jnp.issubdtype(a.dtype, jnp.inexact):
        a = a.astype(jnp.result_type(float))
    return a


def _gain(name: str, value: ArrayLike | None, n: int, like: jax.Array) -> jax.Array:
    """Validate a gain (scalar or ``(n,)``, finite, positive) and broadcast it to ``(n,)``."""
    if value is None:
        return jnp.ones((n,), dtype=like.dtype)
    arr = np.asarray(value)
    if arr.ndim not in (0, 1) or (arr.ndim == 1 and arr.shape[0] != n):
        raise ValueError(
            f"{name}: expected a scalar or an array of shape ({n},) (one gain per "
            f"updraft centre), got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise ValueError(f"{name}: expected finite positive gains, got {arr!r}")
    if arr.ndim == 0:  # a scalar gain takes the centres' dtype
        return jnp.full((n,), float(arr), dtype=like.dtype)
    return _float_array(value)


# --------------------------------------------------------------------------- builders


@partial(jax.jit, static_argnums=1)
def _draw(
    key: jax.Array, n: int, lo: jax.Array, size: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Centres uniform in the rectangle ``lo + [0, size]`` and gains uniform in their ranges."""
    u = jax.random.uniform(key, (n, 4))  # one draw: x, y, wgain, rgain per updraft
    centres = lo + u[:, :2] * size
    wgain = 0.7 + 0.6 * u[:, 2]  # uniform in [0.7, 1.3]
    rgain = 0.8 + 0.4 * u[:, 3]  # uniform in [0.8, 1.2]
    return centres, wgain, rgain


def allen_updraft_count(
    x_size: float = 1000.0, y_size: float = 1000.0, z_ref: float = 300.0, zi: float = 1401.0
) -> int:
    """Allen's number of updrafts for an ``X`` by ``Y`` area at height ``z_ref``.

    ``N = round(0.6 X Y / (zi r2))`` with ``r2 = max(10, rbar(z_ref))`` the
    mean outer radius at the reference height (AIAA 2006-1510),
    rounded half up, at least 1. Lengths in m. The defaults give 5, the
    field of the dissertation (1000 m x 1000 m at 300 m).
    """
    x = _positive_scalar("x_size", x_size, "a positive side length in metres")
    y = _positive_scalar("y_size", y_size, "a positive side length in metres")
    h = _positive_scalar("zi", zi, "a positive mixing-layer thickness in metres")
    zr = _reference_height(z_ref, h)
    r2 = max(_MIN_R2, _mean_radius_host(zr, h))
    return max(1, math.floor(0.6 * x * y / (h * r2) + 0.5))


def _reference_height(z_ref: object, zi: float) -> float:
    """Validate ``0 < z_ref < zi`` and return it as a float."""
    try:
        zr = float(z_ref)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"z_ref: expected a height in metres, got {z_ref!r}") from None
    if not (0.0 < zr < zi):
        raise ValueError(
            "z_ref: expected a reference height inside the mixing layer, "
            f"0 < z_ref < zi = {zi:g} m, got {z_ref!r}"
        )
    return zr


def random_field(
    key: jax.Array,
    *,
    x_size: float = 1000.0,
    y_size: float = 1000.0,
    z_ref: float = 300.0,
    w_star: float = 2.56,
    zi: float = 1401.0,
    n_updrafts: int | None = None,
    sink: bool = True,
    origin: tuple[float, float] = (0.0, 0.0),
) -> UpdraftField:
    """Draw a random updraft field following Allen (2006).

    Parameters
    ----------
    key : jax.Array
        PRNG key (raw ``uint32[2]`` or typed). It is the only argument that may
        be traced, so ``jax.vmap(lambda k: random_field(k, n_updrafts=5))(keys)``
        builds a batch of fields.
    x_size, y_size : float, optional
        Side lengths ``X`` and ``Y`` of the rectangular area, m. ``A = X Y``.
    z_ref : float, optional
        Reference height of the field, m, with ``0 < z_ref < zi``. Allen's
        updraft count and the ``At <= A`` check use the mean radius at this
        height (the field is meant to be flown near ``z_ref``).
    w_star : float, optional
        Convective velocity scale, m/s (default 2.56).
    zi : float, optional
        Mixing-layer thickness, m (default 1401).
    n_updrafts : int, optional
        Number of updrafts. ``None`` applies Allen's rule
        ``N = round(0.6 X Y / (zi r2))`` with ``r2 = max(10, rbar(z_ref))``
        (rounded half up, at least 1; :func:`allen_updraft_count`). With the
        defaults this gives ``N = 5`` in 1000 m x 1000 m at 300 m, as in the
        dissertation.
    sink : bool, optional
        Apply the environment sink (default ``True``).
    origin : tuple of float, optional
        Lower-left corner of the area, m (default ``(0, 0)``).

    Returns
    -------
    UpdraftField
        Centres uniform in ``[x0, x0 + X] x [y0, y0 + Y]``, ``wgain`` uniform in
        ``[0.7, 1.3]`` and ``rgain`` uniform in ``[0.8, 1.2]``, in JAX's
        default float dtype.

    Raises
    ------
    ValueError
        For a non-positive or non-finite size, ``w_star`` or ``zi``, a
        ``z_ref`` outside ``(0, zi)``, a non-positive ``n_updrafts``, or when
        the updrafts cover more than the area at ``z_ref``
        (``At = N pi rbar^2 > A``).
    """
    x = _positive_scalar("x_size", x_size, "a positive side length in metres")
    y = _positive_scalar("y_size", y_size, "a positive side length in metres")
    ws = _positive_scalar("w_star", w_star, "a positive convective velocity scale in m/s")
    h = _positive_scalar("zi", zi, "a positive mixing-layer thickness in metres")
    zr = _reference_height(z_ref, h)
    if not isinstance(sink, bool | np.bool_):
        raise ValueError(f"sink: expected a bool, got {sink!r}")
    try:
        ox, oy = (float(v) for v in origin)
    except (TypeError, ValueError):
        raise ValueError(f"origin: expected a pair (x0, y0) in metres, got {origin!r}") from None
    if not (math.isfinite(ox) and math.isfinite(oy)):
        raise ValueError(f"origin: expected finite coordinates, got {origin!r}")

    area = x * y
    rbar = _mean_radius_host(zr, h)
    if n_updrafts is None:
        n = allen_updraft_count(x, y, zr, h)
    else:
        if isinstance(n_updrafts, bool) or not isinstance(n_updrafts, int | np.integer):
            raise ValueError(f"n_updrafts: expected a positive integer or None, got {n_updrafts!r}")
        n = int(n_updrafts)
        if n < 1:
            raise ValueError(f"n_updrafts: expected a positive integer or None, got {n_updrafts!r}")
    _check_coverage(n, rbar, area, f"at z_ref = {zr:g} m")

    centres, wgain, rgain = _draw(key, n, jnp.asarray([ox, oy]), jnp.asarray([x, y]))
    return UpdraftField(
        centres=centres,
        wgain=wgain,
        rgain=rgain,
        w_star=jnp.asarray(ws),
        zi=jnp.asarray(h),
        area=jnp.asarray(area),
        sink=bool(sink),
    )


def given_field(
    centres: ArrayLike,
    *,
    wgain: ArrayLike | None = None,
    rgain: ArrayLike | None = None,
    x_size: float = 1000.0,
    y_size: float = 1000.0,
    w_star: float = 2.56,
    zi: float = 1401.0,
    sink: bool = True,
    z_ref: float | None = None,
) -> UpdraftField:
    """Build an updraft field with given centres and gains.

    Parameters
    ----------
    centres : array_like
        ``(n_updrafts, 2)`` horizontal positions ``x, y`` of the centres, m,
        ``n_updrafts >= 1``. Integer input becomes JAX's default float; float
        input keeps its dtype (subject to JAX's x64 setting).
    wgain, rgain : array_like, optional
        Velocity and radius gains, a scalar or one per updraft (shape
        ``(n_updrafts,)``), finite and positive. Default 1.
    x_size, y_size : float, optional
        Side lengths of the area, m; only ``A = X Y`` enters the model.
    w_star : float, optional
        Convective velocity scale, m/s (default 2.56).
    zi : float, optional
        Mixing-layer thickness, m (default 1401).
    sink : bool, optional
        Apply the environment sink (default ``True``).
    z_ref : float, optional
        Height at which ``At = N pi rbar^2 <= A`` is checked. ``None`` (the
        default) checks the whole mixing layer: ``rbar`` peaks at ``z = zi``
        (``rbar = 0.0765 zi``), so the sink is then defined at every height.

    Returns
    -------
    UpdraftField

    Raises
    ------
    ValueError
        With a message naming the offending argument: wrong shape or
        non-finite ``centres``, wrong shape or non-positive gains,
        non-positive sizes, ``w_star`` or ``zi``, or ``At > A``.
    """
    c_np = np.asarray(centres)
    if c_np.ndim != 2 or c_np.shape[1] != 2 or c_np.shape[0] < 1:
        raise ValueError(
            "centres: expected an array of shape (n_updrafts, 2) with x, y in metres and "
            f"n_updrafts >= 1, got shape {c_np.shape}"
        )
    if not np.issubdtype(c_np.dtype, np.number) or np.issubdtype(c_np.dtype, np.complexfloating):
        raise ValueError(f"centres: expected real coordinates, got dtype {c_np.dtype}")
    if not np.all(np.isfinite(c_np)):
        raise ValueError("centres: expected finite coordinates, got NaN or inf")
    x = _positive_scalar("x_size", x_size, "a positive side length in metres")
    y = _positive_scalar("y_size", y_size, "a positive side length in metres")
    ws = _positive_scalar("w_star", w_star, "a positive convective velocity scale in m/s")
    h = _positive_scalar("zi", zi, "a positive mixing-layer thickness in metres")
    if not isinstance(sink, bool | np.bool_):
        raise ValueError(f"sink: expected a bool, got {sink!r}")

    c = _float_array(centres)
    n = c.shape[0]
    wg = _gain("wgain", wgain, n, c)
    rg = _gain("rgain", rgain, n, c)

    area = x * y
    if z_ref is None:
        _check_coverage(n, _RBAR_PEAK * h, area, "at the top of the mixing layer (z = zi)")
    else:
        zr = _reference_height(z_ref, h)
        _check_coverage(n, _mean_radius_host(zr, h), area, f"at z_ref = {zr:g} m")

    return UpdraftField(
        centres=c,
        wgain=wg,
        rgain=rg,
        w_star=jnp.asarray(ws),
        zi=jnp.asarray(h),
        area=jnp.asarray(area),
        sink=bool(sink),
    )


# --------------------------------------------------------------------------- model (traceable)


def _mean_profile(field: UpdraftField, z: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``zz``, ``wbar`` and ``rbar`` at heights ``z`` (any shape)."""
    zz = z / field.zi
    c = jnp.cbrt(zz)  # zz^(1/3), real for every z (no NaN below ground)
    wbar = field.w_star * c * (1.0 - 1.1 * zz)
    rbar = 0.102 * c * (1.0 - 0.25 * zz) * field.zi
    return zz, wbar, rbar


def _radii_and_peak(
    wbar: jax.Array, rbar: jax.Array, wgain: jax.Array, rgain: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """``r2``, ``r1/r2``, ``r1``, ``wt`` and ``wc`` (broadcasting all inputs)."""
    r2 = jnp.maximum(_MIN_R2, rbar * rgain)
    ratio = jnp.where(r2 < _R2_SAT, 0.0011 * r2 + 0.14, 0.8)
    r1 = ratio * r2
    wt = wbar * wgain
    # wc = 3 wt (r2^3 - r2^2 r1) / (r2^3 - r1^3), divided through by r2^3
    wc = 3.0 * wt * (1.0 - ratio) / (1.0 - ratio**3)
    return r2, ratio, r1, wt, wc


def _downdraft_scale(zz: jax.Array) -> jax.Array:
    """``swd = 2.5 (zz - 0.5)`` for ``0.5 < zz <= 0.9``, else 0."""
    return jnp.where((zz > 0.5) & (zz <= 0.9), 2.5 * (zz - 0.5), 0.0)


def _sink_velocity(
    field: UpdraftField, wbar: jax.Array, rbar: jax.Array, swd: jax.Array
) -> jax.Array:
    """Environment sink ``we = min(-At wbar (1 - swd) / (A - At), 0)``, 0 if off or At >= A."""
    if not field.sink:
        return jnp.zeros_like(wbar * rbar * swd)
    at = field.n_updrafts * jnp.pi * rbar**2  # At = N pi rbar^2
    free = field.area - at
    ok = free > 0
    we = -at * wbar * (1.0 - swd) / jnp.where(ok, free, 1.0)
    return jnp.where(ok, jnp.minimum(we, 0.0), 0.0)


def _shape_constants(ratio: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """``k1..k4`` of the table row nearest to ``r1/r2`` (boundaries at the midpoints)."""
    bounds = jnp.asarray(_K_BOUNDS, dtype=ratio.dtype)
    row = jnp.sum(ratio[..., None] >= bounds, axis=-1)
    k = jnp.asarray(K_TABLE[:, 1:], dtype=ratio.dtype)[row]  # (..., 4)
    return k[..., 0], k[..., 1], k[..., 2], k[..., 3]


def _nearest(field: UpdraftField, xy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Index of and horizontal distance to the nearest centre (first index on a tie)."""
    d = xy[..., None, :] - field.centres  # (..., N, 2)
    d2 = jnp.sum(d * d, axis=-1)
    idx = jnp.argmin(d2, axis=-1)  # first minimum wins a tie
    dist = jnp.sqrt(jnp.min(d2, axis=-1))
    return idx, dist


class _Point(NamedTuple):
    """All intermediate quantities at a batch of points (internal)."""

    idx: jax.Array
    r: jax.Array
    r1: jax.Array
    r2: jax.Array
    ws: jax.Array
    wd: jax.Array
    we: jax.Array
    w: jax.Array


def _evaluate(field: UpdraftField, points: ArrayLike) -> _Point:
    """Evaluate Allen's model at ``points`` (..., 3); one vectorised pass."""
    p = jnp.asarray(points)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points: expected shape (..., 3) with x, y, z in metres, got {p.shape}")
    z = p[..., 2]
    idx, r = _nearest(field, p[..., :2])

    zz, wbar, rbar = _mean_profile(field, z)
    r2, ratio, r1, wt, wc = _radii_and_peak(wbar, rbar, field.wgain[idx], field.rgain[idx])
    rr = r / r2

    # Bell profile, only inside the mixing layer.
    k1, k2, k3, k4 = _shape_constants(ratio)
    ws = 1.0 / (1.0 + (k1 * jnp.abs(rr + k3)) ** k2) + k4 * rr
    ws = jnp.where((z > 0) & (z < field.zi), jnp.maximum(ws, 0.0), 0.0)

    # Downdraft ring, r1 < r < 2 r2, in the upper mixing layer.
    w1 = jnp.where((r > r1) & (rr < 2.0), (jnp.pi / 6.0) * jnp.sin(jnp.pi * rr), 0.0)
    swd = _downdraft_scale(zz)
    wd = jnp.minimum(swd * w1, 0.0)
    w2 = ws * wc + wd * wt

    # Environment sink and the final blend; we/wc is guarded where wc = 0 (then w2 = 0 too).
    we = _sink_velocity(field, wbar, rbar, swd)
    nz = wc != 0
    we_wc = jnp.where(nz, we / jnp.where(nz, wc, 1.0), 0.0)
    w = jnp.where(r > r1, w2 * (1.0 - we_wc) + we, w2)
    return _Point(idx=idx, r=r, r1=r1, r2=r2, ws=ws, wd=wd, we=we, w=w)


# --------------------------------------------------------------------------- public evaluation


@jax.jit
def vertical_velocity(field: UpdraftField, points: ArrayLike) -> jax.Array:
    """Vertical air velocity of Allen's updraft model.

    Parameters
    ----------
    field : UpdraftField
        The updraft field.
    points : array_like
        ``(..., 3)`` positions ``x, y, z`` in metres (``z`` above ground).

    Returns
    -------
    jax.Array
        ``(...)`` vertical velocity ``w`` in m/s (positive upwards), in the
        promoted dtype of ``points`` and the field. Finite everywhere,
        including ``z = 0`` and ``z >= zi``.

    Notes
    -----
    One vectorised pass: the distances to all ``N`` centres are formed at
    once, the nearest one is selected by ``argmin`` and the per-updraft gains
    are gathered by that index; no Python loop over points or updrafts.
    Jitted (``sink`` is static) and differentiable almost everywhere.
    """
    return _evaluate(field, points).w


@jax.jit
def nearest_updraft(
    field: UpdraftField, points: ArrayLike
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Nearest updraft centre (horizontally) and its outer radius at each point.

    Parameters
    ----------
    field : UpdraftField
        The updraft field.
    points : array_like
        ``(..., 3)`` positions ``x, y, z`` in metres.

    Returns
    -------
    index : jax.Array
        ``(...)`` integer index of the nearest centre (the first on a tie).
    distance : jax.Array
        ``(...)`` horizontal distance ``r`` to it, m.
    r2 : jax.Array
        ``(...)`` its outer radius ``r2 = max(10, rbar(z) rgain)`` at the
        point's height, m. ``distance < r2`` means "inside an updraft".
    """
    p = jnp.asarray(points)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points: expected shape (..., 3) with x, y, z in metres, got {p.shape}")
    idx, r = _nearest(field, p[..., :2])
    _, _, rbar = _mean_profile(field, p[..., 2])
    r2 = jnp.maximum(_MIN_R2, rbar * field.rgain[idx])
    return idx, r, r2


@jax.jit
def in_sink(field: UpdraftField, points: ArrayLike) -> jax.Array:
    """Where the air moves with the uniform environment sink.

    Parameters
    ----------
    field : UpdraftField
        The updraft field.
    points : array_like
        ``(..., 3)`` positions ``x, y, z`` in metres.

    Returns
    -------
    jax.Array
        ``(...)`` bool, ``True`` where ``vertical_velocity == we`` exactly: the
        point is outside the nearest updraft (``distance >= r2``), not in its
        downdraft ring (``w1 == 0`` or ``swd == 0``, i.e. ``wd == 0``) and past
        the tail of its bell profile (``ws == 0``).

    Notes
    -----
    The bell profile does not end at ``r2``: for the tabulated constants
    ``ws`` stays positive up to about ``1.1 r2`` (e.g. ``ws(r2) = 0.06`` for
    ``r1/r2 = 0.25``). The condition ``ws == 0`` removes that thin annulus,
    so that ``in_sink`` really marks the points where ``w == we``. With the
    sink off, ``we = 0`` and these are the points of still air.
    """
    pt = _evaluate(field, points)
    return (pt.r >= pt.r2) & (pt.ws == 0) & (pt.wd == 0)


@jax.jit
def peak_velocity(field: UpdraftField, z: ArrayLike) -> jax.Array:
    """Vertical velocity at each updraft centre at height ``z``.

    Parameters
    ----------
    field : UpdraftField
        The updraft field.
    z : array_like
        Scalar height above ground, m.

    Returns
    -------
    jax.Array
        ``(n_updrafts,)`` ``vertical_velocity`` at ``(x_i, y_i, z)``. Since
        ``r = 0 <= r1`` there, this is ``wc_i * ws(0)`` with
        ``ws(0) = 1 / (1 + (k1 |k3|)^k2)`` inside the mixing layer, and 0
        outside it. (Where two centres coincide, the first one's value is
        returned for both.)
    """
    c = field.centres
    zc = jnp.broadcast_to(jnp.asarray(z, dtype=jnp.result_type(c, z)), c.shape[:-1])
    pts = jnp.concatenate([c.astype(zc.dtype), zc[..., None]], axis=-1)
    return vertical_velocity(field, pts)


@jax.jit
def updraft_geometry(field: UpdraftField, z: ArrayLike) -> UpdraftGeometry:
    """Updraft sizes and strengths of a field at height ``z``.

    Parameters
    ----------
    field : UpdraftField
        The updraft field.
    z : array_like
        Height(s) above ground, m, any shape.

    Returns
    -------
    UpdraftGeometry
        ``wbar`` and ``rbar`` (mean velocity and radius), per updraft ``r2``,
        ``r1``, ``r1_r2``, ``wt`` and ``wc`` (shape ``z.shape + (N,)``), the
        downdraft scale ``swd`` and the environment sink ``we`` at ``z``.
        The formulas are evaluated as written (``wbar < 0`` above
        ``zi / 1.1``); the bell profile itself is only applied for
        ``0 < z < zi``.

    Examples
    --------
    Allen's check case, gains 1, ``z = 280 m``: ``r2 = 79.4 m``,
    ``r1/r2 = 0.227``, ``wbar = 1.168 m/s``, ``wc = 2.739 m/s``.
    """
    zarr = jnp.asarray(z)
    zz, wbar, rbar = _mean_profile(field, zarr)
    r2, ratio, r1, wt, wc = _radii_and_peak(
        wbar[..., None], rbar[..., None], field.wgain, field.rgain
    )
    swd = _downdraft_scale(zz)
    we = _sink_velocity(field, wbar, rbar, swd)
    return UpdraftGeometry(
        wbar=wbar, rbar=rbar, r2=r2, r1=r1, r1_r2=ratio, wt=wt, wc=wc, swd=swd, we=we
    )
