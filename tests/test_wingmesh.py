"""Tests of envs/wingmesh.py: the wing's geometry, its panels and the host-side checks."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs import naca, wingmesh


def _area_vectors(corners):
    c = np.asarray(corners, np.float64)
    return 0.5 * np.cross(c[..., 2, :] - c[..., 0, :], c[..., 3, :] - c[..., 1, :])


def test_planform_formulas():
    assert float(wingmesh.reference_area(10.0, 3.0, 1.0)) == pytest.approx(20.0)
    assert float(wingmesh.aspect_ratio(10.0, 3.0, 1.0)) == pytest.approx(5.0)
    assert float(wingmesh.mean_aerodynamic_chord(2.0, 2.0)) == pytest.approx(2.0)
    # (2/3) c_r (1 + l + l^2) / (1 + l) for taper 0.5: 0.7778 c_r
    assert float(wingmesh.mean_aerodynamic_chord(3.0, 1.5)) == pytest.approx(3.0 * 7.0 / 9.0)
    root, tip = wingmesh.chords(0.5, 8.0, 12.0)
    assert float(tip) / float(root) == pytest.approx(0.5)
    assert float(wingmesh.aspect_ratio(12.0, root, tip)) == pytest.approx(8.0)


def test_mesh_layout_and_planform():
    span, cr, ct, sweep, dihedral = 8.0, 3.0, 1.0, 20.0, 5.0
    m = wingmesh.mesh(np.float32(span), cr, ct, sweep, dihedral_deg=dihedral, n_chord=6,
                      n_span=4)
    nodes = np.asarray(m.nodes, np.float64)
    assert nodes.shape == (5, 13, 3) and m.n_span == 4 and m.n_chord == 6
    assert m.n_panels == 2 * 6 * 4 + 6 and m.corners.shape == (54, 4, 3)
    assert np.allclose(nodes[0, 6], 0.0, atol=1e-6)  # root leading edge at the origin
    tip_le = [0.5 * span * math.tan(math.radians(sweep)), 0.5 * span,
              0.5 * span * math.tan(math.radians(dihedral))]
    assert np.allclose(nodes[-1, 6], tip_le, atol=1e-5)
    assert np.allclose(nodes[:, 0], nodes[:, -1], atol=1e-7)  # closed trailing edge
    assert np.allclose(nodes[0, 0, 0], cr) and np.allclose(nodes[-1, 0, 0] - tip_le[0], ct)
    assert np.all(nodes[..., 1] == nodes[..., :1, 1])  # sections in planes y = const
    assert float(m.area) == pytest.approx(16.0) and float(m.chord) == pytest.approx(
        float(wingmesh.mean_aerodynamic_chord(cr, ct)))
    lower, upper = m.trailing_edge_panels()
    assert list(lower) == [0, 12, 24, 36] and list(upper) == [11, 23, 35, 47]
    # half-cosine stations cluster at the tip
    eta = np.asarray(wingmesh.span_stations(4, "cosine"))
    assert np.allclose(eta, np.sin(np.pi * np.arange(5) / 8)) and np.all(np.diff(eta[::-1]) < 0)
    assert np.allclose(np.asarray(wingmesh.span_stations(4, "uniform")), np.arange(5) / 4)


def test_sections_are_naca_sections_scaled_and_twisted(x64):
    m = wingmesh.mesh(np.float64(10.0), 2.0, 1.0, 0.0, root=(12.0, 2.0, 0.4),
                      tip=(10.0, 4.0, 0.5), twist_deg=-4.0, n_chord=8, n_span=2)
    nodes = np.asarray(m.nodes)
    root = np.asarray(naca.coordinates(np.float64(12.0), 2.0, 0.4, 16, closed_te=True))
    assert np.allclose(nodes[0][:, [0, 2]], 2.0 * root, atol=1e-12)
    tip = np.asarray(naca.coordinates(np.float64(10.0), 4.0, 0.5, 16, closed_te=True))
    theta = math.radians(-4.0)  # nose up positive about the quarter chord
    x, z = tip[:, 0] - 0.25, tip[:, 1]
    rotated = np.stack([0.25 + x * math.cos(theta) + z * math.sin(theta),
                        -x * math.sin(theta) + z * math.cos(theta)], axis=1)
    assert np.allclose(nodes[-1][:, [0, 2]], 1.0 * rotated, atol=1e-12)
    # washout: the tip's leading edge is lower than its trailing edge
    assert nodes[-1, 8, 2] < nodes[-1, 0, 2]


def test_panels_close_the_body_with_outward_normals(x64):
    half = wingmesh.mesh(np.float64(6.0), 2.0, 1.0, 10.0, twist_deg=-2.0, dihedral_deg=3.0,
                         n_chord=6, n_span=4)
    full = wingmesh.full_span(half)
    assert full.nodes.shape == (9, 13, 3) and not full.mirror and full.n_panels == 2 * 48 + 12
    vectors = _area_vectors(full.corners)
    assert np.allclose(vectors.sum(axis=0), 0.0, atol=1e-12)  # a closed surface
    centres = np.asarray(full.corners).mean(axis=1)
    volume = np.sum(centres * vectors) / 3.0  # divergence theorem: > 0 for outward normals
    assert volume > 0
    # the half mesh is open only at the root, where its image joins it
    assert np.allclose(_area_vectors(half.corners).sum(axis=0)[[0, 2]], 0.0, atol=1e-12)
    # upper-surface normals point up, lower ones down
    grid = vectors[:48].reshape(4, 12, 3)
    assert np.all(grid[:, 6:, 2] > 0) and np.all(grid[:, :6, 2] < 0)


def test_symmetric_end_uses_the_other_location(x64):
    # root symmetric (its location 0 is unused), tip cambered: the location stays at the tip's
    m = wingmesh.mesh(np.float64(6.0), 1.0, 1.0, 0.0, root=(12.0, 0.0, 0.0),
                      tip=(12.0, 4.0, 0.4), n_chord=8, n_span=4, span_spacing="cosine")
    assert np.all(np.isfinite(np.asarray(m.nodes)))
    middle = np.asarray(m.nodes)[2][:, [0, 2]]
    eta = math.sin(math.pi / 4)
    want = np.asarray(naca.coordinates(np.float64(12.0), 4.0 * eta, 0.4, 16, closed_te=True))
    assert np.allclose(middle, want, atol=1e-12)


def test_dtypes(x64):
    assert wingmesh.mesh(10.0, 2.0, 1.0, 0.0, n_chord=4, n_span=2).nodes.dtype == jnp.float32
    m = wingmesh.mesh(np.float64(10.0), 2.0, 1.0, 0.0, n_chord=4, n_span=2)
    assert m.nodes.dtype == jnp.float64


def test_batch_shape():
    m = wingmesh.mesh(np.array([6.0, 8.0, 10.0])[:, None], np.array([2.0, 3.0]), 1.0, 5.0,
                      n_chord=4, n_span=2)
    assert m.nodes.shape == (3, 2, 3, 9, 3) and m.area.shape == (3, 2)
    assert m.corners.shape == (3, 2, 2 * 4 * 2 + 4, 4, 3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(span=-1.0), r"^span: expected > 0 m, got -1$"),
        (dict(root_chord=0.0), r"^root_chord: expected > 0 m, got 0$"),
        (dict(tip_chord=np.array([1.0, -0.5])), r"^tip_chord: expected > 0 m, got -0.5$"),
        (dict(sweep_deg=90.0), r"^sweep_deg: expected a magnitude below 90 deg"),
        (dict(dihedral_deg=-95.0), r"^dihedral_deg: expected a magnitude below 90 deg"),
        (dict(twist_deg=np.nan), r"^twist_deg: expected finite values"),
        (dict(root=(0.0, 2.0, 0.4)), r"^root thickness: expected 0 < thickness"),
        (dict(tip=(12.0, -1.0, 0.4)), r"^tip camber: expected camber >= 0"),
        (dict(tip=(12.0, 2.0, 1.0)), r"^tip location: expected 0 < location < 1"),
        (dict(root=(12.0, 2.0)), r"^root: expected \(thickness"),
        (dict(n_chord=3), r"^n_chord: expected at least 4, got 3$"),
        (dict(n_span=1), r"^n_span: expected at least 2, got 1$"),
        (dict(n_span=2.5), r"^n_span: expected an integer"),
        (dict(span_spacing="linear"), r"^span_spacing: expected one of cosine, uniform"),
        (dict(span=np.ones(3), sweep_deg=np.ones(2)), r"shapes do not broadcast"),
    ],
)
def test_validate_names_the_parameter(kwargs, message):
    args = dict(span=10.0, root_chord=2.0, tip_chord=1.0, sweep_deg=0.0)
    positional = {k: kwargs.pop(k) for k in list(kwargs) if k in args}
    args.update(positional)
    with pytest.raises(ValueError, match=message):
        wingmesh.validate(args["span"], args["root_chord"], args["tip_chord"],
                          args["sweep_deg"], **kwargs)


def test_validate_accepts_the_problem_ranges():
    span, cr, ct, sweep = np.meshgrid(np.arange(5.0, 13.0), np.arange(2.0, 4.5, 0.5),
                                      np.arange(0.5, 2.5, 0.5), np.arange(0.0, 30.0, 5.0))
    wingmesh.validate(span, cr, ct, sweep, n_chord=20, n_span=10, span_spacing="cosine")
