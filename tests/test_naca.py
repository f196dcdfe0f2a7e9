"""Tests of envs/naca.py (NACA 4-digit sections) against independent geometric facts."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs import naca


def shoelace(nodes):
    x, y = np.asarray(nodes, np.float64).T
    return 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])


# --------------------------------------------------------------------------- thickness, camber


def test_thickness_distribution_known_values():
    x = np.linspace(0.0, 1.0, 20001)
    yt = np.asarray(naca.thickness_distribution(x, 12.0), np.float64)
    # the maximum thickness is the designation's, at about 30 % chord (Abbott & von Doenhoff)
    assert 2 * yt.max() == pytest.approx(0.12, rel=2e-3)
    assert x[np.argmax(yt)] == pytest.approx(0.30, abs=0.01)
    # leading-edge radius 1.1019 (t/c)^2: y_t^2 / (2 x) -> r as x -> 0
    xs = np.array([1e-7, 1e-6])
    r = np.asarray(naca.thickness_distribution(xs, 12.0), np.float64) ** 2 / (2 * xs)
    assert r[0] == pytest.approx(1.1019 * 0.12**2, rel=1e-3)


def test_trailing_edge_open_by_default_and_closed_as_option():
    open_te = float(naca.thickness_distribution(1.0, 12.0))
    closed_te = float(naca.thickness_distribution(1.0, 12.0, closed_te=True))
    # 5 tau (0.2969 - 0.1260 - 0.3516 + 0.2843 - 0.1015) = 5 tau 0.0021
    assert open_te == pytest.approx(5 * 0.12 * 0.0021, rel=1e-4)
    assert abs(closed_te) < 1e-7
    assert naca.C_OPEN == 0.1015 and naca.C_CLOSED == 0.1036


def test_camber_line_maximum_at_location_and_ends_on_chord():
    x = np.linspace(0.0, 1.0, 10001)
    for m, p in [(2.0, 0.4), (5.0, 0.2), (3.0, 0.8)]:
        yc = np.asarray(naca.camber_line(x, m, p), np.float64)
        assert yc.max() == pytest.approx(m / 100, rel=1e-5)
        assert x[np.argmax(yc)] == pytest.approx(p, abs=2e-4)
        assert abs(yc[0]) < 1e-8 and abs(yc[-1]) < 1e-7


def test_camber_slope_is_the_derivative_and_continuous():
    x = np.linspace(0.01, 0.99, 99)
    h = 1e-3
    for m, p in [(2.0, 0.4), (4.0, 0.3)]:
        numeric = (np.asarray(naca.camber_line(x + h, m, p), np.float64)
                   - np.asarray(naca.camber_line(x - h, m, p), np.float64)) / (2 * h)
        slope = np.asarray(naca.camber_slope(x, m, p), np.float64)
        assert np.max(np.abs(numeric - slope)) < 2e-4
        # zero slope at the maximum, from both sides
        left, right = naca.camber_slope(np.array([p - 1e-6, p + 1e-6]), m, p)
        assert abs(float(left)) < 1e-6 and abs(float(right)) < 1e-6


def test_surfaces_are_offset_normal_to_the_camber_line():
    x = np.linspace(0.0, 1.0, 41)
    upper, lower = naca.surfaces(x, 12.0, 4.0, 0.3)
    upper, lower = np.asarray(upper, np.float64), np.asarray(lower, np.float64)
    yc = np.asarray(naca.camber_line(x, 4.0, 0.3), np.float64)
    yt = np.asarray(naca.thickness_distribution(x, 12.0), np.float64)
    slope = np.asarray(naca.camber_slope(x, 4.0, 0.3), np.float64)
    tangent = np.stack([np.ones_like(x), slope], -1)
    camber = np.stack([x, yc], -1)
    for surface in (upper, lower):
        offset = surface - camber
        assert np.allclose(np.linalg.norm(offset, axis=-1), yt, atol=1e-6)
        assert np.allclose(np.sum(offset * tangent, axis=-1), 0.0, atol=1e-6)
    # the upper surface is the one above the camber line
    assert np.all(upper[1:, 1] > yc[1:] - 1e-7) and np.all(lower[1:, 1] < yc[1:] + 1e-7)


# --------------------------------------------------------------------------- panel nodes


def test_node_layout_for_the_panel_method():
    n = 40
    nodes = np.asarray(naca.coordinates(12.0, 2.0, 0.4, n), np.float64)
    assert nodes.shape == (n + 1, 2)
    # trailing edge first and last, leading edge (0, 0) in the middle
    assert nodes[0, 0] == pytest.approx(1.0, abs=2e-3)
    assert nodes[-1, 0] == pytest.approx(1.0, abs=2e-3)
    assert np.allclose(nodes[n // 2], 0.0, atol=1e-7)
    # lower surface first: below the upper surface, and the contour runs clockwise
    assert nodes[0, 1] < nodes[-1, 1]
    assert np.all(nodes[1 : n // 2, 1] < nodes[-2 : n // 2 : -1, 1])
    assert shoelace(nodes) < 0
    # the enclosed area of a NACA 4-digit section is 0.685 t c (Abbott & von Doenhoff)
    assert -shoelace(nodes) == pytest.approx(0.685 * 0.12, rel=0.02)


def test_cosine_spacing_of_the_stations():
    n = 40
    x = np.asarray(naca.cosine_stations(n // 2), np.float64)
    k = np.arange(n // 2 + 1)
    assert np.allclose(x, 0.5 * (1 - np.cos(np.pi * k / (n // 2))), atol=1e-7)
    nodes = np.asarray(naca.coordinates(12.0, 0.0, 0.4, n, closed_te=True), np.float64)
    # a symmetric section has its nodes exactly at the stations
    assert np.allclose(nodes[n // 2 :, 0], x, atol=1e-7)
    assert np.allclose(nodes[: n // 2 + 1, 0], x[::-1], atol=1e-7)


def test_open_and_closed_trailing_edge_nodes():
    closed = np.asarray(naca.coordinates(12.0, 2.0, 0.4, 40, closed_te=True), np.float64)
    opened = np.asarray(naca.coordinates(12.0, 2.0, 0.4, 40), np.float64)
    assert np.allclose(closed[0], closed[-1], atol=1e-7)
    assert np.linalg.norm(opened[-1] - opened[0]) == pytest.approx(2 * 5 * 0.12 * 0.0021, rel=1e-3)


@pytest.mark.parametrize("p", [0.0, 0.4, 1.0])
def test_symmetric_section_with_any_location(p):
    nodes = np.asarray(naca.coordinates(12.0, 0.0, p, 40), np.float64)
    assert np.all(np.isfinite(nodes))
    mirrored = nodes[::-1] * np.array([1.0, -1.0])
    assert np.allclose(nodes, mirrored, atol=1e-7)


def test_broadcasting_jit_vmap_and_grad():
    t = jnp.array([10.0, 12.0, 14.0])[:, None]
    m = jnp.array([0.0, 1.0, 2.0, 3.0])
    nodes = naca.coordinates(t, m, 0.4, 20)
    assert nodes.shape == (3, 4, 21, 2)
    single = naca.coordinates(14.0, 2.0, 0.4, 20)
    assert np.allclose(nodes[2, 2], single, atol=1e-7)
    vm = jax.vmap(lambda tt: naca.coordinates(tt, 2.0, 0.4, 20))(jnp.array([10.0, 14.0]))
    assert np.allclose(vm[1], single, atol=1e-7)
    jit = jax.jit(lambda tt, mm: naca.coordinates(tt, mm, 0.4, 20))
    assert np.allclose(jit(14.0, 2.0), single, atol=1e-7)
    # d(upper y at max thickness)/d(thickness) is finite and positive
    g = jax.grad(lambda tt: naca.coordinates(tt, 2.0, 0.4, 20)[15, 1])(12.0)
    assert np.isfinite(g) and g > 0


def test_dtypes(x64):
    assert naca.coordinates(12.0, 2.0, 0.4, 20).dtype == jnp.float32
    assert naca.coordinates(np.float64(12.0), 2.0, 0.4, 20).dtype == jnp.float64
    assert naca.coordinates(np.float32(12.0), 2, 0.4, 20).dtype == jnp.float32


def test_odd_panel_count_rejected_by_coordinates():
    with pytest.raises(ValueError, match="n_panels"):
        naca.coordinates(12.0, 2.0, 0.4, 21)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(thickness=0.0), "thickness"),
        (dict(thickness=-3.0), "thickness"),
        (dict(thickness=55.0), "thickness"),
        (dict(thickness=float("nan")), "thickness"),
        (dict(thickness=[12.0, 0.0]), "thickness"),
        (dict(thickness=12.0, camber=-0.5), "camber"),
        (dict(thickness=12.0, camber=12.0), "camber"),
        (dict(thickness=12.0, camber=2.0, location=0.0), "location"),
        (dict(thickness=12.0, camber=2.0, location=1.0), "location"),
        (dict(thickness=12.0, camber=[0.0, 2.0], location=1.2), "location"),
        (dict(thickness=12.0, n_panels=18), "n_panels"),
        (dict(thickness=12.0, n_panels=41), "n_panels"),
        (dict(thickness=12.0, n_panels=40.0), "n_panels"),
        (dict(thickness=12.0, n_panels=True), "n_panels"),
    ],
)
def test_validate_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}:") as info:
        naca.validate(**kwargs)
    assert "\n" not in str(info.value)


def test_validate_accepts_sections():
    naca.validate(12.0, 2.0, 0.4, 160)
    naca.validate(np.linspace(10, 18, 5), np.linspace(0, 5, 5)[:, None], 0.4, 20)
    naca.validate(12.0, 0.0, 0.0)  # p is irrelevant without camber
    naca.validate(12.0, [0.0, 0.0], [0.0, 1.0])


def test_check_limits_table_xv():
    naca.check_limits(thickness=[10.0, 18.0], camber=[0.0, 5.0], location=[0.2, 0.8],
                      alpha_deg=[-5.0, 5.0])
    naca.check_limits(thickness=10.0 + 400 * 0.02)  # grid round-off just above 18
    naca.check_limits()  # nothing given, nothing checked
    for name, value in [("thickness", 9.9), ("thickness", 18.1), ("camber", -0.01),
                        ("camber", 5.1), ("location", 0.1), ("location", 0.85),
                        ("alpha_deg", -6.0), ("alpha_deg", 5.5)]:
        with pytest.raises(ValueError, match=rf"^{name}: outside the state limits"):
            naca.check_limits(**{name: value})
    mask = naca.within_limits(thickness=[9.0, 12.0, 19.0], alpha_deg=[0.0, 0.0, 0.0])
    assert mask.tolist() == [False, True, False]
    assert bool(naca.within_limits(camber=float("nan"))) is False
    assert naca.LIMITS["alpha_deg"] == (-5.0, 5.0)


def test_designation():
    assert naca.designation(12, 2, 0.4) == "NACA 2412"
    assert naca.designation(12, 0, 0.4) == "NACA 0012"
    assert naca.designation(9, 4, 0.4) == "NACA 4409"
    assert "2.15" in naca.designation(12, 2.15, 0.4)
    assert math.isfinite(float(naca.thickness_distribution(0.5, 12)))
