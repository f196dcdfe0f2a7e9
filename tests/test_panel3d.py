"""Tests of envs/panel3d.py (3-D constant-strength source-doublet panel method) against
independent references: symmetry, the exact potential flow about a sphere, Helmbold's lift-curve
slope, the Oswald factor of lifting-line theory, the exact Trefftz drag of the elliptic load, a
full-span mesh without the mirror, and an independent NumPy implementation (the benchmark's
``reference_solve``).

The compiled variants are few and shared (module fixtures), because each costs seconds to
compile: the default mesh in float32, and small meshes in float64 through ``solve``."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax import float64
from mgap_jax.envs import panel3d, wingmesh

SMALL = dict(n_chord=8, n_span=4)
NACA0006, NACA0012, NACA2412 = (6.0, 0.0, 0.4), (12.0, 0.0, 0.4), (12.0, 2.0, 0.4)


def _benchmark():
    """benchmarks/panel3d.py as a module (its NumPy reference implementation)."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "panel3d.py"
    spec = importlib.util.spec_from_file_location("panel3d_benchmark", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def helmbold(aspect: float, half_chord_sweep: float = 0.0) -> float:
    """``CL_alpha = 2 pi A / (2 + sqrt(A^2 (1 + tan^2 Lambda_c/2) + 4))`` per radian."""
    return 2 * math.pi * aspect / (
        2 + math.sqrt(aspect**2 * (1 + math.tan(half_chord_sweep) ** 2) + 4))


@pytest.fixture(scope="module")
def rectangular():
    """Untwisted rectangular wings of chord 1 at the default mesh (float32), one call: aspect
    ratios 4, 6 and 10 with NACA 0006 and aspect ratio 6 with NACA 0012, at -2 and +2 deg."""
    aspect = np.array([4.0, 6.0, 10.0, 6.0])[:, None]
    thickness = np.array([6.0, 6.0, 6.0, 12.0])[:, None]
    section = (thickness, 0.0, 0.4)
    out = panel3d.coefficients(aspect, 1.0, 1.0, 0.0, root=section, tip=section,
                               alpha_deg=np.array([-2.0, 2.0]), chunk=8)
    return aspect[:, 0], out


@pytest.fixture(scope="module")
def small_half():
    """Two tapered, swept, twisted wings with dihedral on the small mesh, float64."""
    with float64():  # the arrays stay float64 afterwards
        mesh = wingmesh.mesh(np.array([8.0, 12.0]), np.array([3.0, 2.0]), np.array([1.0, 0.5]),
                             np.array([15.0, 25.0]), dihedral_deg=4.0, twist_deg=-2.0, **SMALL)
        return mesh, panel3d.solve(mesh, 3.0, with_cp=True)


# --------------------------------------------------------------------------- symmetry


@pytest.mark.slow  # about 6 s here (2 cores)
def test_symmetric_section_at_zero_incidence_has_no_lift(rectangular):
    out = panel3d.coefficients(np.array([6.0, 10.0, 8.0]), np.array([1.0, 2.0, 3.0]),
                               np.array([1.0, 1.0, 1.0]), np.array([0.0, 10.0, 25.0]),
                               root=NACA0012, tip=NACA0012, alpha_deg=0.0, chunk=8)
    assert np.all(np.abs(np.asarray(out.CL)) < 1e-4)  # float32 round-off
    assert np.all(np.abs(np.asarray(out.CL_kj)) < 1e-4)
    assert np.all(np.abs(np.asarray(out.Cm)) < 1e-4)
    assert np.all(np.asarray(out.CDi) < 1e-7)
    # and odd in alpha: the rectangular wings at -2 and +2 deg
    _, r = rectangular
    cl = np.asarray(r.CL)
    assert np.allclose(cl[:, 0], -cl[:, 1], atol=1e-4)


@pytest.mark.slow  # about 5 s here (2 cores)
def test_symmetric_section_at_zero_incidence_float64(x64, small_half):
    mesh = wingmesh.mesh(np.array([8.0, 12.0]), np.array([3.0, 2.0]), np.array([1.0, 0.5]),
                         np.array([15.0, 25.0]), root=NACA0012, tip=NACA0012,
                         **SMALL)  # the compiled shape of small_half
    out = panel3d.solve(mesh, 0.0, with_cp=True)
    assert out.CL.dtype == jnp.float64
    assert np.all(np.abs(np.asarray(out.CL)) < 1e-11)
    cp = np.asarray(out.cp)  # the upper surface mirrors the lower one
    assert np.allclose(cp, cp[..., ::-1], atol=1e-9)


# --------------------------------------------------------------------------- lifting theory


@pytest.mark.slow  # about 12 s here (2 cores) with the module's default-mesh fixture
def test_lift_slope_within_8_percent_of_helmbold(rectangular):
    aspect, out = rectangular
    cl = np.asarray(out.CL, np.float64)
    slope = (cl[:, 1] - cl[:, 0]) / math.radians(4.0)
    for a, s in zip(aspect[:3], slope[:3], strict=True):
        assert s / helmbold(a) == pytest.approx(1.0, abs=0.08), (a, s, helmbold(a))
    # the slope rises with the aspect ratio
    assert slope[0] < slope[1] < slope[2]


@pytest.mark.slow  # shares the default-mesh fixture (about 12 s to build here)
def test_thicker_section_raises_the_lift_slope_slightly(rectangular):
    _, out = rectangular
    cl = np.asarray(out.CL, np.float64)
    thin, thick = cl[1, 1] - cl[1, 0], cl[3, 1] - cl[3, 0]  # NACA 0006 and 0012 at A = 6
    assert 1.0 < thick / thin < 1.10


@pytest.mark.slow  # shares the default-mesh fixture (about 12 s to build here)
def test_oswald_factor_of_the_rectangular_wing(rectangular):
    aspect, out = rectangular
    cl, cdi = np.asarray(out.CL, np.float64), np.asarray(out.CDi, np.float64)
    e = cl[:, 1] ** 2 / (math.pi * aspect * cdi[:, 1])
    assert 0.90 <= e[2] <= 1.02  # A = 10 (lifting-line theory: 0.92-0.93)
    # a planar wing cannot beat the elliptic load (e < 1); the Trefftz drag of the default 10
    # strips is about 1 % low (A = 4: e = 1.0001 here, 0.989 with 20 strips)
    assert np.all(e[:3] < 1.005)
    assert e[0] > e[1] > e[2]  # the rectangular load departs from elliptic with the span


def test_trefftz_drag_of_the_elliptic_load_is_exact(x64):
    # Gamma = sqrt(1 - (2y/b)^2) at the strip centres: e = 1 (Trefftz-plane integral only)
    trefftz = jax.jit(panel3d._trefftz, static_argnums=2)
    for spacing in ("cosine", "uniform"):
        eta = np.asarray(wingmesh.span_stations(10, spacing, jnp.float64))
        b = 8.0
        te = np.stack([np.zeros(11), 0.5 * b * eta, np.zeros(11)], axis=1)[None]
        centre = 0.5 * (eta[1:] + eta[:-1])
        gamma = np.sqrt(1 - centre**2)[None]
        drag = float(trefftz(jnp.asarray(te), jnp.asarray(gamma), True)[0])
        knots = np.concatenate([[-1.0], -centre[::-1], centre, [1.0]]) * 0.5 * b
        values = np.concatenate([[0.0], gamma[0, ::-1], gamma[0], [0.0]])
        lift = np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(knots))  # int Gamma dy
        area = b * 1.0
        cl, cdi = 2 * lift / area, 2 * drag / area
        e = cl**2 / (math.pi * b**2 / area * cdi)
        # the piecewise-linear load misses the square root at the tips a little
        assert e == pytest.approx(1.0, abs=3e-3 if spacing == "cosine" else 2e-2)


@pytest.mark.slow  # shares the default-mesh fixture (about 12 s to build here)
def test_span_load_integrates_to_the_lift(rectangular):
    aspect, out = rectangular
    y = np.asarray(out.y, np.float64)[0, 0]
    b = aspect[0]
    eta = 0.5 * (1.0 - np.cos(np.pi * np.arange(11) / 10))  # the default (full-cosine) stations
    dy = np.diff(0.5 * b * eta)
    assert np.allclose(0.5 * (0.5 * b * eta[1:] + 0.5 * b * eta[:-1]), y, atol=1e-5)
    load = np.asarray(out.span_load, np.float64)[0, 1]
    assert float(out.CL[0, 1]) == pytest.approx(2 * np.sum(load * dy) / b, rel=1e-5)
    # the pressures and the circulation agree on the lift to a few percent
    assert np.allclose(np.asarray(out.CL), np.asarray(out.CL_kj), rtol=0.03, atol=1e-4)


# --------------------------------------------------------------------------- exact solutions


@pytest.mark.slow  # about 2.5 s here (2 cores)
def test_doublet_rows_sum_to_minus_one(x64, small_half):
    # the doublet sheet is watertight: a closed body (the half wing and its image) subtends the
    # full solid angle at every collocation point; the folded wake columns cancel in the sum.
    # Exactly for flat panels (an untwisted wing of one section); a warped panel's own entry is
    # the flat panel's -1/2 (the corner mean is off its two triangles by the warp)
    mesh, _ = small_half
    flat = wingmesh.mesh(np.array([6.0, 9.0]), 1.0, 1.0, 10.0, dihedral_deg=5.0, **SMALL)
    for grid, tolerance in ((flat, 1e-10), (mesh, 2e-4)):
        doublet, source = panel3d.influence(grid)
        n = grid.n_panels
        assert doublet.shape[-2:] == (n, n) and source.shape[-2:] == (n, n)
        np.testing.assert_allclose(np.asarray(doublet).sum(axis=-1), -1.0, atol=tolerance)
        assert np.all(np.asarray(source) < 0)  # -(1/4 pi) int dA / r


def _sphere_mesh(n_chord: int, n_span: int) -> wingmesh.Mesh:
    """A unit sphere's half ``y >= 0`` in the wing's node layout (sections ``y = const`` up to
    a small flat cap near the pole), mirrored."""
    beta = 0.49 * np.pi * np.arange(n_span + 1) / n_span
    psi = np.pi * np.arange(2 * n_chord + 1) / n_chord  # from +x under the sphere and back
    radius = np.cos(beta)[:, None]
    x, z = radius * np.cos(psi), -radius * np.sin(psi)
    y = np.broadcast_to(np.sin(beta)[:, None], x.shape)
    return wingmesh.Mesh(jnp.asarray(np.stack([x, y, z], axis=-1)[None]),
                         jnp.asarray([math.pi]), jnp.asarray([1.0]), True)


@pytest.mark.slow  # two sphere meshes (the finer one shares the convergence test's program)
def test_sphere_pressures_converge_to_the_exact_flow(x64, small_half):
    # Cp = 1 - (9/4) sin^2(theta) on a sphere in a uniform stream (no lift, no wake strength)
    errors = []
    for n_chord, n_span in ((8, 4), (16, 8)):
        mesh = _sphere_mesh(n_chord, n_span)
        out = panel3d.solve(mesh, 0.0, with_cp=True)
        corners = np.asarray(mesh.corners)[0, :2 * n_chord * n_span]
        centre = corners.mean(axis=1).reshape(n_span, 2 * n_chord, 3)
        cos = centre[..., 0] / np.linalg.norm(centre, axis=-1)
        exact = 1 - 2.25 * (1 - cos**2)
        errors.append(np.sqrt(np.mean((np.asarray(out.cp)[0] - exact) ** 2)))
        assert abs(float(out.CL[0])) < 1e-12
    assert errors[1] < errors[0] / 3 and errors[1] < 0.04


@pytest.mark.slow  # about 10 s on 2 cores
def test_mirror_equals_the_full_span_mesh(x64, small_half):
    # the full-span mesh (both tips capped, no image) solved by the direct LU, the half mesh
    # with its image by GMRES: the same discretisation, so the same numbers to round-off
    mesh, half = small_half
    full = panel3d.solve(wingmesh.full_span(mesh), 3.0, solver="direct")
    for field in ("CL", "CDi", "CD_pressure", "Cm", "CL_kj"):
        np.testing.assert_allclose(np.asarray(getattr(full, field)),
                                   np.asarray(getattr(half, field)), rtol=1e-9, atol=1e-12)
    loads = np.asarray(full.span_load)
    np.testing.assert_allclose(loads[:, 4:], np.asarray(half.span_load), rtol=1e-9)
    np.testing.assert_allclose(loads[:, 3::-1], np.asarray(half.span_load), rtol=1e-9)


def test_numpy_reference_agrees(x64, small_half):
    reference = _benchmark().reference_solve
    mesh, out = small_half
    spans, roots, tips, sweeps = (8.0, 12.0), (3.0, 2.0), (1.0, 0.5), (15.0, 25.0)
    for i in range(2):
        want = reference(spans[i], roots[i], tips[i], sweeps[i], alpha_deg=3.0,
                         dihedral_deg=4.0, twist_deg=-2.0, **SMALL)
        for field, value in want.items():
            assert float(getattr(out, field)[i]) == pytest.approx(value, rel=1e-9, abs=1e-12)


def test_float32_default_mesh_agrees_with_the_numpy_reference():
    reference = _benchmark().reference_solve
    spans, roots, tips, sweeps = (np.array([8.0, 5.0]), np.array([3.0, 4.0]),
                                  np.array([1.0, 2.0]), np.array([15.0, 0.0]))
    out = panel3d.coefficients(spans, roots, tips, sweeps, chunk=8)  # NACA 2412, alpha 3
    assert out.CL.dtype == jnp.float32
    for i in range(2):
        want = reference(spans[i], roots[i], tips[i], sweeps[i])
        assert float(out.CL[i]) == pytest.approx(want["CL"], abs=5e-5)
        assert float(out.CDi[i]) == pytest.approx(want["CDi"], rel=1e-3)
        assert float(out.CL_CD[i]) == pytest.approx(want["CL_CD"], rel=1e-3)
        assert float(out.Cm[i]) == pytest.approx(want["Cm"], abs=1e-4)


# --------------------------------------------------------------------------- the discretisation


@pytest.mark.slow  # about 11 s on 2 cores
def test_lift_converges_with_the_panel_count(small_half, rectangular):
    mesh, coarse = small_half  # 8 x 4 panels, float64
    with float64():
        fine_mesh = wingmesh.mesh(np.array([8.0, 12.0]), np.array([3.0, 2.0]),
                                  np.array([1.0, 0.5]), np.array([15.0, 25.0]),
                                  dihedral_deg=4.0, twist_deg=-2.0, n_chord=16, n_span=8)
        fine = panel3d.solve(fine_mesh, 3.0, with_cp=True)  # the sphere test's compiled shape
    default = panel3d.coefficients(np.array([8.0, 12.0]), np.array([3.0, 2.0]),
                                   np.array([1.0, 0.5]), np.array([15.0, 25.0]),
                                   dihedral_deg=4.0, twist_deg=-2.0, chunk=8)  # 20 x 10
    cl = [np.asarray(r.CL, np.float64) for r in (coarse, fine, default)]
    first, second = np.abs(cl[1] / cl[0] - 1), np.abs(cl[2] / cl[1] - 1)
    assert np.all(first < 0.08)  # from 8 x 4 to 16 x 8 (measured 5.2 and 6.3 %)
    assert np.all(second < first / 3)  # from 16 x 8 to 20 x 10


@pytest.mark.slow
def test_halving_the_panel_size_at_the_default_mesh(x64):
    spans, roots, tips, sweeps = (np.array([6.0, 8.0, 12.0, 5.0]), np.array([1.0, 3.0, 2.0, 4.0]),
                                  np.array([1.0, 1.0, 0.5, 2.0]), np.array([0.0, 15.0, 25.0, 0.0]))
    section = (np.array([12.0, 12.0, 12.0, 12.0]), np.array([0.0, 2.0, 2.0, 2.0]), 0.4)
    default = panel3d.coefficients(spans, roots, tips, sweeps, root=section, tip=section)
    fine = panel3d.coefficients(spans, roots, tips, sweeps, root=section, tip=section,
                                n_chord=40, n_span=20)
    change = np.abs(np.asarray(fine.CL) / np.asarray(default.CL) - 1)
    # the item (measured 0.45 / 0.61 / 0.46 / 0.94 %; with constant strengths and
    # half-cosine strips 0.4-1.8 %: benchmarks/panel3d_convergence.py)
    assert np.all(change < 0.01)


# --------------------------------------------------------------------------- batching


@pytest.mark.slow  # shares the default-mesh fixture (about 12 s to build here)
def test_batched_equals_one_at_a_time(rectangular):
    rng = np.random.default_rng(5)
    spans, roots = rng.uniform(5, 12, 11), rng.uniform(2, 4, 11)
    tips, sweeps = rng.uniform(0.5, 2, 11), rng.uniform(0, 25, 11)
    batch = panel3d.coefficients(spans, roots, tips, sweeps, chunk=8)  # two chunks, one padded
    for i in (0, 4, 9):
        one = panel3d.coefficients(spans[i], roots[i], tips[i], sweeps[i], chunk=8)
        assert one.CL.shape == ()
        for field in ("CL", "CDi", "CL_CD", "Cm"):
            assert float(getattr(one, field)) == pytest.approx(float(getattr(batch, field)[i]),
                                                               rel=1e-5, abs=1e-6)


@pytest.mark.slow  # shares the default-mesh fixture (about 12 s to build here)
def test_broadcast_shapes_and_fields(rectangular):
    _, out = rectangular
    assert out.CL.shape == (4, 2) and out.span_load.shape == (4, 2, 10)
    assert out.y.shape == (4, 2, 10) and out.cp is None


def test_an_empty_batch_gives_empty_fields():
    # nothing to solve: the fields' shapes and dtypes from the core's, without running it
    out = panel3d.coefficients(np.zeros((0, 3)) + 8.0, 3.0, 1.0, 10.0, n_chord=4, n_span=2,
                               with_cp=True)
    assert out.CL.shape == (0, 3) and out.CL.dtype == jnp.float32
    assert out.span_load.shape == (0, 3, 2) and out.cp.shape == (0, 3, 2, 8)


# --------------------------------------------------------------------------- inputs


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(span=-1.0), "span"),
        (dict(root_chord=0.0), "root_chord"),
        (dict(tip_chord=-0.5), "tip_chord"),
        (dict(sweep_deg=90.0), "sweep_deg"),
        (dict(dihedral_deg=95.0), "dihedral_deg"),
        (dict(twist_deg=-90.0), "twist_deg"),
        (dict(alpha_deg=90.0), "alpha_deg"),
        (dict(root=(45.0, 2.0, 0.4)), "root thickness"),
        (dict(tip=(12.0, 12.0, 0.4)), "tip camber"),
        (dict(root=(12.0, 2.0, 0.0)), "root location"),
        (dict(n_chord=3), "n_chord"),
        (dict(n_span=1), "n_span"),
        (dict(span_spacing="sine"), "span_spacing"),
        (dict(chunk=0), "chunk"),
        (dict(solver="lu"), "solver"),
    ],
)
def test_bad_inputs_name_the_parameter(kwargs, name):
    args = dict(span=10.0, root_chord=2.0, tip_chord=1.0, sweep_deg=0.0)
    args.update({k: kwargs.pop(k) for k in list(kwargs) if k in args})
    with pytest.raises(ValueError, match=rf"^{name}:"):
        panel3d.coefficients(args["span"], args["root_chord"], args["tip_chord"],
                             args["sweep_deg"], **kwargs)


def test_bad_mesh_is_refused():
    with pytest.raises(ValueError, match=r"^mesh:"):
        panel3d.solve(wingmesh.Mesh(jnp.zeros((3, 4, 3)), jnp.ones(()), jnp.ones(())))
    with pytest.raises(ValueError, match=r"^half:"):
        wingmesh.full_span(wingmesh.Mesh(jnp.zeros((3, 5, 3)), jnp.ones(()), jnp.ones(()),
                                         False))


# --------------------------------------------------------------------------- the figure


def test_draw_wing_writes_a_png(tmp_path, x64, small_half):
    from mgap_jax.report import plots_wing

    mesh = wingmesh.mesh(np.array([8.0, 12.0]), np.array([3.0, 2.0]), np.array([1.0, 0.5]),
                         np.array([15.0, 25.0]), dihedral_deg=4.0, twist_deg=-2.0, **SMALL)
    out = panel3d.solve(mesh, 3.0, with_cp=True)
    one = jax.tree_util.tree_map(lambda v: v[0], out)
    path = plots_wing.draw_wing(one, tmp_path / "wing.png", span=8.0, root_chord=3.0,
                                tip_chord=1.0, sweep_deg=15.0, dihedral_deg=4.0, twist_deg=-2.0,
                                **SMALL)
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match=r"^result:"):
        plots_wing.draw_wing(one._replace(cp=None), tmp_path / "no.png", span=8.0,
                             root_chord=3.0, tip_chord=1.0, sweep_deg=15.0, **SMALL)
