"""Where the panel methods' answers hold: the learning config's ranges, and checks of an answer.

Two things for the ``mgap airfoil`` and ``mgap wing`` commands:

* :func:`config_range`: the range a learning config's dataclass field accepts (its ``check``
  metadata, the same test :func:`mgap_jax.config.from_mapping` applies), so that the commands
  refuse, without ``--any-section``/``--any-shape``, what a config would refuse, from the same
  source and without a second copy of the numbers.
* :func:`airfoil` and :func:`wing`: checks of a computed answer against what the model can give
  (``{"ok": bool, "reasons": [...]}``, the ``"validity"`` object of the ``--json`` output, as
  NeuralFoil's ``analysis_confidence`` says how far to trust an answer). Each threshold is
  justified where it is defined, against the spread of the checked quantity over the learning
  envelope (Table XV, Table XXXIII) at the default panel counts, float64: a normal configuration
  passes with a margin, and each of the broken answers reported in issue 19 fails at least one
  check.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mgap_jax.runtime import float64

from . import wing as wing_problem
from . import wingmesh

# --------------------------------------------------------------------------- config ranges


def config_range(config_class: type, name: str, value: Any) -> str | None:
    """``None`` when the field ``name`` of ``config_class`` accepts ``value``, else the text of
    what it expects (its ``check`` metadata, e.g. ``"a dihedral in -30..30 deg"``); a field
    without a check accepts anything."""
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    metadata = fields[name].metadata
    predicate = metadata.get("check")
    if predicate is None:
        return None
    try:
        accepted = bool(predicate(value))
    except (TypeError, ValueError):
        accepted = False
    return None if accepted else str(metadata.get("expected", "a valid value"))


def _verdict(reasons: Sequence[str]) -> dict[str, Any]:
    return {"ok": not reasons, "reasons": list(reasons)}


def summary(validity: Mapping[str, Any]) -> str:
    """The one warning line of a verdict that is not ok."""
    return "outside the model's validity: " + "; ".join(validity["reasons"])


# --------------------------------------------------------------------------- the airfoil

# An inviscid section has no drag (d'Alembert); the pressure-integrated cd of the panel method
# is its discretisation error, which on these sections is positive: over Table XV (thickness
# 10-18 %, camber 0-5 %, location 0.2-0.8, alpha -5..5 deg) it is 0.0012-0.0029 with the open
# trailing edge (the missing base force) and 0.00035-0.0007 with the closed one at 160 panels,
# and still 5e-5 or more closed at 400 to 2,000 panels. A cd below -1e-4 (a fifth of the
# smallest closed-edge value at 160 panels) is not that error: the solution is wrong.
AIRFOIL_MIN_CD = -1e-4
# The lift of the pressure integration and the Kutta-Joukowski lift of the circulation
# (cl_kj = -2 mu_w) are two readings of one solution. Over Table XV at 160 panels they agree
# within 0.5 % (relative to max(|cl_kj|, 0.1), the floor keeping sections near zero lift from
# a relative test of two small numbers); 2 % is four times that. Coarse meshes (20-40 panels)
# differ by 5-12 % and are flagged: their cl is that uncertain.
AIRFOIL_KJ_TOLERANCE = 0.02
AIRFOIL_KJ_FLOOR = 0.1
# The NACA 4-digit family defines the location of maximum camber by one digit, p = 0.1..0.9:
# closer to the leading edge the mean line's leading-edge slope 2 m / p exceeds that of every
# section of the family (and at p = 0.001 a 9.5 % camber line turns through 89 deg within
# 0.1 % of the chord, which 160 cosine-spaced panels do not resolve: cd -0.0026, cl 7 % off
# its circulation); symmetrically at the trailing edge.
AIRFOIL_LOCATION = (0.1, 0.9)
# The model is inviscid: it has no stall. NACA 4-digit sections of 10-18 % thickness stall at
# about 12-16 deg (Abbott & von Doenhoff); beyond 15 deg the cl is not a section's.
AIRFOIL_MAX_ALPHA = 15.0


def airfoil(values: Mapping[str, float], *, thickness: float, camber: float, location: float,
            alpha: float) -> dict[str, Any]:
    """The validity of one section's answer (``values``: cl, cd and cl_kj of panel2d)."""
    reasons = []
    cl, cd, kj = float(values["cl"]), float(values["cd"]), float(values["cl_kj"])
    if not all(math.isfinite(v) for v in (cl, cd, kj)):
        reasons.append("non-finite coefficients")
    else:
        if cd < AIRFOIL_MIN_CD:
            reasons.append(f"negative pressure drag cd {cd:.3g} (an inviscid section's cd is "
                           f"its discretisation error, >= 0)")
        off = abs(cl - kj) / max(abs(kj), AIRFOIL_KJ_FLOOR)
        if off > AIRFOIL_KJ_TOLERANCE:
            reasons.append(f"the pressure-integrated cl {cl:.4g} and the Kutta-Joukowski cl "
                           f"{kj:.4g} differ by {100 * off:.3g} % (more than "
                           f"{100 * AIRFOIL_KJ_TOLERANCE:g} %)")
    lo, hi = AIRFOIL_LOCATION
    if camber > 0 and not lo <= location <= hi:
        reasons.append(f"location of maximum camber {location:g} outside {lo:g}..{hi:g} (the "
                       f"NACA 4-digit family)")
    if abs(alpha) > AIRFOIL_MAX_ALPHA:
        reasons.append(f"|alpha| {abs(alpha):g} deg beyond {AIRFOIL_MAX_ALPHA:g} deg, where "
                       f"real sections stall (the model is inviscid)")
    return _verdict(reasons)


# --------------------------------------------------------------------------- the wing

# The Trefftz-plane induced drag is the energy of the wake's cross flow, a positive quadratic
# form of the circulation: below -1e-6 (round-off of float64 is about 1e-15) it is wrong.
WING_MIN_CDI = -1e-6
# The pressure drag of this coarse constant-panel method is its discretisation error plus the
# induced drag, positive: over Table XXXIII (and dihedral +-30, twist +-15, alpha -10..10 deg)
# it is 0.0105-0.064 at the default 20 x 10 mesh. A negative one (-6,372 at dihedral 89 deg)
# means the solution is wrong.
WING_MIN_CD_PRESSURE = 0.0
# CL from the pressures against CL_kj from the wake circulation (two readings of one
# solution): over the envelope at 20 x 10 they differ by up to 5.2 % (relative to
# max(|CL_kj|, 0.05)), at 8 x 4 by up to 9 %; 25 % is several times that (the coarsest mesh,
# 4 x 2, reaches 42 % and is flagged: it does not resolve the load). Sweep 89 deg gives CL
# -4.55 against CL_kj 0.045.
WING_KJ_TOLERANCE = 0.25
WING_KJ_FLOOR = 0.05
# Lifting-line theory bounds the lift of attached flow: CL = a (alpha - alpha_0) with
# a = 2 pi AR / (AR + 2) (sweep and a low aspect ratio only lower it; thickness adds about
# 10 %). Over the envelope CL stays within 1.05 times it (with |alpha| + |twist| +
# |alpha_0| as the angle, an upper bound); three times it is far beyond any attached flow.
WING_LIFT_FACTOR = 3.0
WING_LIFT_MARGIN = 0.05
# Below an aspect ratio of 1 the lift of a wing is mostly the vortex lift of its side and
# leading edges (slender-wing flow), which an attached-flow panel method does not have.
WING_MIN_ASPECT = 1.0
# Panel aspect ratio (the longer of a surface panel's mean spanwise and chordwise sides over
# the shorter): the cosine-spaced default mesh reaches 175 at the leading and trailing edges
# of the envelope's wings; ten times that (sweep or dihedral 89 deg: 4,100) is a mesh whose
# panels are needles.
WING_MAX_PANEL_ASPECT = 2000.0
# A panel edge shorter than 1e-6 of the span (a tip chord of 1e-6 m: 1e-9 of the span) is a
# degenerate panel: its solid angle and source integrals are differences of nearly equal
# numbers (the envelope's shortest edge is 6e-5 of the span at 20 x 10, 2e-6 at 80 x 40).
WING_MIN_EDGE = 1e-6


def zero_lift_angle(camber: float, location: float) -> float:
    """Thin-airfoil zero-lift angle (deg) of a NACA 4-digit mean line (camber % chord):
    ``alpha_0 = (1/pi) int_0^pi dz/dx (cos t - 1) dt``, ``x = (1 - cos t) / 2`` (NACA 2412:
    -2.08 deg)."""
    if camber <= 0:
        return 0.0
    m, p = camber / 100.0, location
    t = (np.arange(4000) + 0.5) * (np.pi / 4000)  # midpoint rule
    x = 0.5 * (1.0 - np.cos(t))
    slope = np.where(x < p, 2 * m / p**2 * (p - x), 2 * m / (1 - p) ** 2 * (p - x))
    return float(np.degrees(np.sum(slope * (np.cos(t) - 1.0)) / 4000))


def _mesh_shape(nodes: np.ndarray, span: float) -> tuple[float, float]:
    """The largest surface-panel aspect ratio and the shortest panel edge over the span of a
    half-wing node grid ``(n_span + 1, 2 n_chord + 1, 3)``."""
    chordwise = np.linalg.norm(np.diff(nodes, axis=1), axis=-1)  # (n_span + 1, 2 n_chord)
    spanwise = np.linalg.norm(np.diff(nodes, axis=0), axis=-1)  # (n_span, 2 n_chord + 1)
    c = 0.5 * (chordwise[1:] + chordwise[:-1])
    s = 0.5 * (spanwise[:, 1:] + spanwise[:, :-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        aspect = np.maximum(s / c, c / s)
    aspect = np.where(np.isfinite(aspect), aspect, np.inf)
    edge = min(float(chordwise.min()), float(spanwise.min()))
    return float(aspect.max()), edge / span


def wing(values: Mapping[str, float], *, span: float, root_chord: float, tip_chord: float,
         sweep: float, dihedral: float, twist: float, alpha: float,
         root: Sequence[float], tip: Sequence[float], n_chord: int, n_span: int
         ) -> dict[str, Any]:
    """The validity of one wing's answer (``values``: CL, CDi, CD_pressure and CL_kj of
    panel3d) for its planform, angles and mesh."""
    reasons = []
    cl, cdi, cdp, kj = (float(values[k]) for k in ("CL", "CDi", "CD_pressure", "CL_kj"))
    area = span * 0.5 * (root_chord + tip_chord)
    aspect = span * span / area
    if not all(math.isfinite(v) for v in (cl, cdi, cdp, kj)):
        reasons.append("non-finite coefficients")
    else:
        if cdi < WING_MIN_CDI:
            reasons.append(f"negative induced drag CDi {cdi:.3g}")
        if cdp < WING_MIN_CD_PRESSURE:
            reasons.append(f"negative pressure drag CD_pressure {cdp:.4g}")
        off = abs(cl - kj) / max(abs(kj), WING_KJ_FLOOR)
        if off > WING_KJ_TOLERANCE:
            reasons.append(f"the pressure-integrated CL {cl:.4g} and the Kutta-Joukowski CL "
                           f"{kj:.4g} differ by {100 * off:.3g} % (more than "
                           f"{100 * WING_KJ_TOLERANCE:g} %)")
        angle = abs(alpha) + abs(twist) + max(abs(zero_lift_angle(root[1], root[2])),
                                              abs(zero_lift_angle(tip[1], tip[2])))
        bound = WING_LIFT_FACTOR * 2 * math.pi * aspect / (aspect + 2) * math.radians(angle)
        if abs(cl) > bound + WING_LIFT_MARGIN:
            reasons.append(f"|CL| {abs(cl):.4g} beyond {WING_LIFT_FACTOR:g} times the "
                           f"lifting-line lift of aspect ratio {aspect:.3g} ({bound:.3g})")
    if aspect < WING_MIN_ASPECT:
        reasons.append(f"aspect ratio {aspect:.3g} below {WING_MIN_ASPECT:g} (slender-wing "
                       "vortex lift, not modelled)")
    with float64():
        nodes = np.asarray(wingmesh.mesh(
            np.float64(span), np.float64(root_chord), np.float64(tip_chord), np.float64(sweep),
            root=tuple(np.float64(v) for v in root), tip=tuple(np.float64(v) for v in tip),
            dihedral_deg=np.float64(dihedral), twist_deg=np.float64(twist), n_chord=n_chord,
            n_span=n_span).nodes)
    panel_aspect, edge = _mesh_shape(nodes, span)
    if panel_aspect > WING_MAX_PANEL_ASPECT:
        reasons.append(f"panel aspect ratio {panel_aspect:.3g} beyond "
                       f"{WING_MAX_PANEL_ASPECT:g}")
    if edge < WING_MIN_EDGE:
        reasons.append(f"degenerate panels (an edge of {edge:.2g} of the span)")
    # the range the method was verified on: the learning config's (Table XXXIII and the
    # config's angles; benchmarks/panel3d_convergence.py and tests/test_panel3d.py)
    shape = {"span": span, "root_chord": root_chord, "tip_chord": tip_chord, "sweep": sweep}
    for name, value in shape.items():
        lo, hi = wing_problem.LIMITS[name]
        if not lo <= value <= hi:
            reasons.append(f"{name} {value:g} {wing_problem.UNITS[name]} outside the verified "
                           f"range {lo:g}..{hi:g} (Table XXXIII)")
    for name, value in (("dihedral", dihedral), ("twist", twist), ("alpha", alpha)):
        expected = config_range(wing_problem.WingConfig, name, value)
        if expected is not None:
            reasons.append(f"{name} {value:g} deg outside the verified range ({expected})")
    return _verdict(reasons)
