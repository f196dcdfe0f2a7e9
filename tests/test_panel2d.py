"""Tests of envs/panel2d.py (constant-strength doublet panel method) against independent facts:
symmetry, thin-airfoil theory, the exact Karman-Trefftz solution, and a literal NumPy port of
Katz & Plotkin's Program 8."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from mgap_jax.envs import batched, naca, panel2d

# --------------------------------------------------------------------------- references


def karman_trefftz(n_panels, te_angle_deg=20.0, centre=(-0.1, 0.08), b=1.0):
    """Karman-Trefftz airfoil by the conformal map, nodes in the panel order, unit chord.

    The circle through the singular point ``zeta = b`` with centre ``centre`` maps by
    ``(z - k b) / (z + k b) = ((zeta - b) / (zeta + b))^k``, ``k = 2 - tau / pi``, onto an airfoil
    with trailing-edge angle ``tau``; far away ``z ~ zeta``, so the circulation of the circle
    flow, ``Gamma = 4 pi a sin(alpha + beta)``, is the airfoil's and ``cl = 8 pi a sin(alpha +
    beta) / chord``. Returns ``(nodes, lift(alpha_deg), surface_speed(alpha_deg))``: the nodes
    are scaled to unit chord about the trailing edge (no rotation, so alpha is unchanged).
    """
    k = 2.0 - math.radians(te_angle_deg) / math.pi
    zeta0 = complex(*centre)
    a = abs(b - zeta0)
    beta = -math.atan2((b - zeta0).imag, (b - zeta0).real)

    def mapping(zeta):
        w = np.exp(k * np.log((zeta - b) / (zeta + b)))  # branch cut on [-b, b], inside
        return k * b * (1 + w) / (1 - w)

    def derivative(zeta):
        w = np.exp(k * np.log((zeta - b) / (zeta + b)))
        return 4 * k**2 * b**2 * w / ((1 - w) ** 2 * (zeta**2 - b**2))

    theta_te = -beta
    dense = zeta0 + a * np.exp(1j * (theta_te - np.linspace(1e-9, 2 * np.pi - 1e-9, 400001)))
    z_te = k * b
    chord = np.max(np.abs(mapping(dense) - z_te))
    # clockwise around the circle from the trailing edge: lower surface first
    theta = theta_te - 2 * np.pi * np.arange(n_panels + 1) / n_panels
    z = np.empty(n_panels + 1, complex)
    z[0] = z[-1] = z_te
    z[1:-1] = mapping(zeta0 + a * np.exp(1j * theta[1:-1]))
    z = 1.0 + (z - z_te) / chord
    nodes = np.stack([z.real, z.imag], -1)

    def lift(alpha_deg):
        return 8 * math.pi * a * math.sin(math.radians(alpha_deg) + beta) / chord

    def surface_speed(alpha_deg, th):
        al = math.radians(alpha_deg)
        gamma = 4 * math.pi * a * math.sin(al + beta)
        zeta = zeta0 + a * np.exp(1j * th)
        dw = (np.exp(-1j * al) - a**2 * np.exp(1j * al) / (zeta - zeta0) ** 2
              + 1j * gamma / (2 * math.pi * (zeta - zeta0)))
        return np.abs(dw / derivative(zeta))

    midpoint_theta = 0.5 * (theta[:-1] + theta[1:])
    return nodes, lift, (lambda alpha_deg: surface_speed(alpha_deg, midpoint_theta))


def program8(nodes, alpha_deg):
    """Katz & Plotkin's Program 8 transcribed to NumPy, float64, for a closed trailing edge.

    Local panel coordinates, two ``atan2`` per influence, the wake as an extra unknown starting
    at the last node, and the explicit Kutta row ``-mu_1 + mu_M - mu_w = 0``. Returns the doublet
    strengths and the wake strength. (Program 8 solves ``A mu = +phi_inf``; the sign of ``mu``
    is the opposite of the module's, which does not change any pressure.)
    """
    ep = np.asarray(nodes, np.float64)
    m = len(ep) - 1
    pt1, pt2 = ep[:-1], ep[1:]
    th = np.arctan2(pt2[:, 1] - pt1[:, 1], pt2[:, 0] - pt1[:, 0])
    co = 0.5 * (pt1 + pt2)
    al = math.radians(alpha_deg)
    a = np.zeros((m + 1, m + 1))
    rhs = np.zeros(m + 1)
    c, s = np.cos(th), np.sin(th)
    for i in range(m):
        xt, zt = co[i, 0] - pt1[:, 0], co[i, 1] - pt1[:, 1]
        x2t, z2t = pt2[:, 0] - pt1[:, 0], pt2[:, 1] - pt1[:, 1]
        x = xt * c + zt * s
        z = -xt * s + zt * c
        x2 = x2t * c + z2t * s
        row = -(np.arctan2(z, x - x2) - np.arctan2(z, x)) / (2 * math.pi)
        row[i] = 0.5
        a[i, :m] = row
        xw, zw = co[i, 0] - pt2[m - 1, 0], co[i, 1] - pt2[m - 1, 1]
        dthw = -math.atan(zw / xw)
        a[i, m] = -dthw / (2 * math.pi)
        rhs[i] = co[i, 0] * math.cos(al) + co[i, 1] * math.sin(al)
    a[m, 0], a[m, m - 1], a[m, m] = -1.0, 1.0, -1.0
    g = np.linalg.solve(a, rhs)
    return g[:m], g[m]


def pressure_lift(nodes, mu, alpha_deg):
    """The module's differencing and Eq. 8.6-8.8 in NumPy, for a given doublet distribution."""
    nodes = np.asarray(nodes, np.float64)
    d = np.diff(nodes, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    h = 0.5 * (length[:-1] + length[1:])
    g = np.diff(mu) / h
    hb, hf = h[:-1], h[1:]
    q = np.concatenate([g[:1], (hf * g[:-1] + hb * g[1:]) / (hb + hf), g[-1:]])
    cp = 1 - q**2
    al = math.radians(alpha_deg)
    cn, ca = -np.sum(cp * d[:, 0]), np.sum(cp * d[:, 1])
    return cn * math.cos(al) - ca * math.sin(al), cp


def cl_of(alpha, thickness=12.0, camber=2.0, location=0.4, n_panels=160):
    return float(panel2d.coefficients(thickness, camber, location, alpha, n_panels).cl)


# --------------------------------------------------------------------------- symmetry


@pytest.mark.parametrize("thickness", [10.0, 12.0, 15.0])
def test_symmetric_section_at_zero_incidence(thickness):
    r = panel2d.coefficients(thickness, 0.0, 0.4, 0.0)
    assert abs(float(r.cl)) < 2e-5 and abs(float(r.cm_le)) < 1e-5 and abs(float(r.cm_c4)) < 1e-5
    cp = np.asarray(r.cp)
    assert np.allclose(cp, cp[::-1], atol=2e-4)  # lower and upper surfaces alike (float32)


def test_symmetric_section_at_zero_incidence_float64(x64):
    r = panel2d.coefficients(np.float64(12.0), 0.0, 0.4, 0.0)
    assert r.cl.dtype == jnp.float64
    assert abs(float(r.cl)) < 1e-12 and abs(float(r.cm_le)) < 1e-12


def test_odd_symmetry_in_alpha():
    alpha = np.array([-5.0, -2.5, -1.0, 1.0, 2.5, 5.0])
    r = panel2d.coefficients(12.0, 0.0, 0.4, alpha)
    cl, cm_le, cm_c4 = (np.asarray(v, np.float64) for v in (r.cl, r.cm_le, r.cm_c4))
    assert np.all(cl[3:] > 0)
    assert np.allclose(cl[::-1], -cl, atol=2e-5)
    assert np.allclose(cm_le[::-1], -cm_le, atol=2e-5)
    assert np.allclose(cm_c4[::-1], -cm_c4, atol=2e-5)
    assert np.allclose(np.asarray(r.cd)[::-1], np.asarray(r.cd), atol=2e-6)
    cp = np.asarray(r.cp)
    # the mirrored flow (float32: the differences of mu over the short leading-edge panels
    # carry a few 1e-4 of round-off in cp)
    assert np.allclose(cp[::-1, ::-1], cp, atol=1e-3)
    assert np.sqrt(np.mean((cp[::-1, ::-1] - cp) ** 2)) < 1e-4


# --------------------------------------------------------------------------- thin-airfoil theory


def test_naca2412_zero_lift_angle():
    alpha0 = brentq(cl_of, -4.0, 0.0, xtol=1e-5)
    assert -2.25 < alpha0 < -2.0  # thin-airfoil theory: -2.077 deg


def test_lift_slope_of_naca0012():
    r = panel2d.coefficients(12.0, 0.0, 0.4, np.array([-2.0, 2.0]))
    slope = float(r.cl[1] - r.cl[0]) / math.radians(4.0)
    # thin-airfoil 2 pi, raised about 10 % by 12 % thickness (~ 1 + 0.77 t/c)
    assert 1.05 < slope / (2 * math.pi) < 1.15


@pytest.mark.parametrize("thickness", [10.0, 14.0, 18.0])
def test_camber_for_cl_0p3_at_zero_incidence(thickness):
    camber = brentq(lambda m: cl_of(0.0, thickness, m) - 0.3, 0.5, 4.5, xtol=1e-4)
    assert 2.15 <= camber <= 2.45


def test_quarter_chord_moment_of_naca2412():
    r = panel2d.coefficients(12.0, 2.0, 0.4, np.array([-4.0, 0.0, 4.0]))
    cm_c4 = np.asarray(r.cm_c4)
    # thin-airfoil theory: cm_c/4 = -0.053, independent of alpha (aerodynamic centre at c/4)
    assert np.all((cm_c4 > -0.065) & (cm_c4 < -0.045))
    # nose-up positive: a lifting section pitches nose down about its leading edge
    cl, cm_le = np.asarray(r.cl), np.asarray(r.cm_le)
    assert cl[2] > 0 and cm_le[2] < 0
    assert np.allclose(cm_le, cm_c4 - cl / 4, atol=0.01)


@pytest.mark.slow  # about 12 s on 2 cores
def test_pressure_lift_matches_kutta_joukowski_and_drag_is_small():
    r = panel2d.coefficients(np.array([10.0, 14.0, 18.0]), np.array([0.0, 2.0, 5.0]),
                             np.array([0.3, 0.4, 0.6]), np.array([4.0, 1.0, -3.0]))
    assert np.allclose(np.asarray(r.cl), np.asarray(r.cl_kj), rtol=5e-3, atol=1e-3)
    assert np.all(np.abs(np.asarray(r.cd)) < 3e-3)
    # pressure drag (d'Alembert: zero) falls with the panel count
    cds = [abs(float(panel2d.coefficients(12.0, 2.0, 0.4, 2.0, n, closed_te=True).cd))
           for n in (60, 120, 240)]
    assert cds[0] > cds[1] > cds[2]


# --------------------------------------------------------------------------- exact solution


def test_karman_trefftz_convergence(x64):
    errors = []
    for n in (100, 200, 400):
        nodes, lift, _ = karman_trefftz(n)
        cl = float(panel2d.solve(nodes, np.float64(4.0)).cl)
        errors.append(abs(cl / lift(4.0) - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 5e-3


def test_karman_trefftz_pressure_distribution(x64):
    nodes, lift, speed = karman_trefftz(400, te_angle_deg=25.0, centre=(-0.08, 0.05))
    r = panel2d.solve(nodes, np.float64(3.0))
    cp_exact = 1 - speed(3.0) ** 2
    cp = np.asarray(r.cp)
    inner = slice(5, -5)  # away from the trailing edge, where one-sided differences sit
    assert np.max(np.abs(cp[inner] - cp_exact[inner])) < 0.01
    assert abs(float(r.cl) / lift(3.0) - 1) < 5e-3


# --------------------------------------------------------------------------- Program 8


@pytest.mark.parametrize("alpha", [-3.0, 0.0, 5.0])
def test_matches_a_literal_port_of_program8(x64, alpha):
    for nodes in (np.asarray(naca.coordinates(np.float64(12.0), 2.0, 0.4, 60, closed_te=True)),
                  karman_trefftz(60)[0]):
        mu8, mu_w8 = program8(nodes, alpha)
        r = panel2d.solve(nodes, np.float64(alpha))
        # Program 8's mu is minus ours plus a constant: the same wake, velocities and pressures
        assert float(r.cl_kj) == pytest.approx(2 * mu_w8, abs=1e-10)
        cl8, cp8 = pressure_lift(nodes, -mu8, alpha)
        assert float(r.cl) == pytest.approx(cl8, abs=1e-10)
        assert np.allclose(np.asarray(r.cp), cp8, atol=1e-10)


def test_influence_rows_sum_to_one_and_self_influence_is_half(x64):
    # a closed contour subtends a full turn at a point inside: 1/2 from the panel under the point
    # and 1/2 from all the others, the open edge's gap included; the wake adds and subtracts
    for closed_te in (True, False):
        nodes = naca.coordinates(np.float64(14.0), 4.0, 0.3, 40, closed_te=closed_te)
        a = np.asarray(panel2d.influence_matrix(nodes))
        assert np.allclose(a.sum(axis=1), 1.0, atol=1e-12)
        assert np.allclose(np.diag(a)[1:-1], 0.5)


# --------------------------------------------------------------------------- batching and API


@pytest.mark.slow  # about 2.5 s here (2 cores)
def test_batched_equals_one_at_a_time():
    t = np.array([10.0, 12.5, 18.0, 14.0, 11.0])
    m = np.array([0.0, 2.0, 5.0, 3.3, 1.0])
    p = np.array([0.4, 0.3, 0.8, 0.5, 0.2])
    alpha = np.array([0.0, 2.0, -5.0, 4.5, 1.0])
    # chunks of 2, the last padded; the same factorisation per section as one at a time
    batch = panel2d.coefficients(t, m, p, alpha, 60, chunk=2, solver="direct")
    refined = panel2d.coefficients(t, m, p, alpha, 60, chunk=2)  # the default: refinement
    for i in range(len(t)):
        one = panel2d.coefficients(t[i], m[i], p[i], alpha[i], 60, solver="direct")
        # two float32 solutions, each within ~1e-5 of float64 (condition numbers ~500; the
        # float64 test below holds them to 1e-13)
        assert float(refined.cl[i]) == pytest.approx(float(one.cl), abs=2e-5)
        for field in ("cl", "cd", "cm_le", "cm_c4", "cl_kj", "cp"):
            assert np.allclose(getattr(batch, field)[i], getattr(one, field), rtol=0, atol=1e-6)


@pytest.mark.slow  # about 7 s on 2 cores
def test_batched_equals_one_at_a_time_float64(x64):
    t = np.array([10.0, 18.0, 14.0])
    alpha = np.array([-5.0, 0.0, 5.0])
    batch = panel2d.coefficients(t, 3.0, 0.4, alpha, 40, chunk=2)
    for i in range(3):
        one = panel2d.coefficients(t[i], 3.0, 0.4, alpha[i], 40)
        assert float(batch.cl[i]) == pytest.approx(float(one.cl), abs=1e-13)
        assert np.allclose(batch.cp[i], one.cp, atol=1e-13)


@pytest.mark.slow  # about 13 s on 2 cores
def test_angle_axes_share_one_factorisation_and_shapes(x64):
    # float64: one angle per section is solved with its own free stream, several with the two
    # unit free streams, and the two agree to their round-off (float32's would be ~1e-5)
    t = np.array([10.0, 14.0, 18.0])[:, None]
    alpha = np.array([-2.0, 0.0, 3.0, 5.0])
    r = panel2d.coefficients(t, 2.0, 0.4, alpha, 40)
    assert r.cl.shape == (3, 4) and r.cp.shape == (3, 4, 40)
    full = panel2d.coefficients(np.broadcast_to(t, (3, 4)), 2.0, 0.4,
                                np.broadcast_to(alpha, (3, 4)), 40)
    assert np.allclose(r.cl, full.cl, atol=1e-6) and np.allclose(r.cp, full.cp, atol=1e-5)
    # angle axis first
    r2 = panel2d.coefficients(np.array([10.0, 14.0, 18.0]), 2.0, 0.4, alpha[:, None], 40)
    assert r2.cl.shape == (4, 3)
    assert np.allclose(r2.cl, np.asarray(r.cl).T, atol=1e-6)
    scalar = panel2d.coefficients(12.0, 2.0, 0.4, 1.0, 40, with_cp=False)
    assert scalar.cl.shape == () and scalar.cp is None
    # arbitrary nodes with a batch of angles
    nodes = naca.coordinates(12.0, 2.0, 0.4, 40)
    by_nodes = panel2d.solve(nodes, alpha)
    assert np.allclose(by_nodes.cl, panel2d.coefficients(12.0, 2.0, 0.4, alpha, 40).cl, atol=1e-6)


def test_empty_batch():
    r = panel2d.coefficients(np.zeros((0, 3)) + 12.0, 2.0, 0.4, 0.0, 40)
    assert r.cl.shape == (0, 3) and r.cp.shape == (0, 3, 40)
    r = panel2d.solve(naca.coordinates(12.0, 2.0, 0.4, 40), np.zeros((2, 0)), with_cp=False)
    assert r.cm_c4.shape == (2, 0) and r.cp is None


@pytest.mark.slow  # about 4.5 s here (2 cores)
def test_dtypes(x64):
    # Python floats follow jax_enable_x64, as jnp.asarray does; float32 arrays stay float32
    assert panel2d.coefficients(12.0, 2.0, 0.4, 1.0, 40).cl.dtype == jnp.float64
    assert panel2d.coefficients(np.float32(12.0), 2.0, 0.4, 1.0, 40).cl.dtype == jnp.float32
    r64 = panel2d.coefficients(np.float64(12.0), 2.0, 0.4, 1.0, 40)
    assert r64.cl.dtype == jnp.float64 and r64.cp.dtype == jnp.float64
    r32 = panel2d.coefficients(np.float32(12.0), 2.0, 0.4, 1.0, 40)
    assert float(r32.cl) == pytest.approx(float(r64.cl), abs=2e-5)


@pytest.mark.slow  # about 9 s on 2 cores
def test_float32_lift_agrees_with_float64(x64):
    # the systems are ill conditioned in the direction of the circulation (condition numbers
    # ~500-600); the right-hand side measured from the trailing edge keeps float32 cl close
    rng = np.random.default_rng(3)
    t, m = rng.uniform(10, 18, 40), rng.uniform(0, 5, 40)
    p, alpha = rng.uniform(0.2, 0.8, 40), rng.uniform(-5, 5, 40)
    r64 = panel2d.coefficients(t, m, p, alpha, with_cp=False)
    r32 = panel2d.coefficients(*(v.astype(np.float32) for v in (t, m, p, alpha)), with_cp=False)
    assert r32.cl.dtype == jnp.float32 and r64.cl.dtype == jnp.float64
    # float32 inputs are not the float64 values: compare with float64 on the rounded inputs
    r64r = panel2d.coefficients(*(v.astype(np.float32).astype(np.float64)
                                  for v in (t, m, p, alpha)), with_cp=False)
    assert np.max(np.abs(np.asarray(r32.cl, np.float64) - np.asarray(r64r.cl))) < 1.5e-5
    assert np.max(np.abs(np.asarray(r32.cm_le, np.float64) - np.asarray(r64r.cm_le))) < 1e-5
    assert np.max(np.abs(np.asarray(r64r.cl) - np.asarray(r64.cl))) < 1e-5


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: panel2d.coefficients(-1.0), "thickness"),
        (lambda: panel2d.coefficients(12.0, -2.0), "camber"),
        (lambda: panel2d.coefficients(12.0, 2.0, 0.0), "location"),
        (lambda: panel2d.coefficients(12.0, 2.0, 1.0), "location"),
        (lambda: panel2d.coefficients(12.0, n_panels=19), "n_panels"),
        (lambda: panel2d.coefficients(12.0, n_panels=161), "n_panels"),
        (lambda: panel2d.coefficients(12.0, chunk=0), "chunk"),
        (lambda: panel2d.coefficients(np.ones(3) * 12, alpha_deg=np.zeros(4)), "alpha_deg"),
        (lambda: panel2d.solve(np.zeros((3, 2))), "nodes"),
        (lambda: panel2d.solve(np.zeros((10, 3))), "nodes"),
    ],
)
def test_bad_inputs_name_the_parameter(call, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()


def _direct_reference(t, m, p, alpha, n_panels):
    """One LU per section, each solved alone (an independent path through the direct core)."""
    return np.array([float(panel2d.coefficients(ti, mi, pi, ai, n_panels, solver="direct").cl)
                     for ti, mi, pi, ai in zip(t, m, p, alpha, strict=True)])


@pytest.mark.slow  # about 11 s on 2 cores
def test_refinement_equals_the_direct_solution_on_a_grid(x64):
    t, m = np.meshgrid(np.linspace(10.0, 18.0, 9), np.linspace(0.0, 5.0, 11), indexing="ij")
    t, m = t.ravel(), m.ravel()
    refined = panel2d.coefficients(t, m, 0.4, 1.0, 60, chunk=32, solver="refine")
    direct = panel2d.coefficients(t, m, 0.4, 1.0, 60, chunk=32, solver="direct")
    for field in ("cl", "cd", "cm_le", "cm_c4", "cl_kj"):
        np.testing.assert_allclose(getattr(refined, field), getattr(direct, field), rtol=0,
                                   atol=1e-11)
    np.testing.assert_allclose(refined.cl[::7], _direct_reference(
        t[::7], m[::7], np.full(t.size, 0.4)[::7], np.ones(t.size)[::7], 60), atol=1e-11)


@pytest.mark.slow  # about 7 s on 2 cores
def test_refinement_of_unlike_sections_falls_back_to_the_direct_solve(monkeypatch):
    rng = np.random.default_rng(3)
    t, m = rng.uniform(10, 18, 40), rng.uniform(0, 5, 40)
    p, alpha = rng.uniform(0.2, 0.8, 40), rng.uniform(-5, 5, 40)
    calls = []
    original = batched.pad_rows  # the executor pads the rows it hands to the direct solve
    monkeypatch.setattr(batched, "pad_rows", lambda v: calls.append(len(v)) or original(v))
    monkeypatch.setattr(panel2d, "_REFINE_STEPS", 1)  # too few steps for unlike sections
    refined = panel2d.coefficients(t, m, p, alpha, 60, chunk=16, solver="refine")
    assert calls, "some sections were handed to the direct solve"
    np.testing.assert_allclose(refined.cl, _direct_reference(t, m, p, alpha, 60), atol=2e-5)


def test_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="solver: expected one of refine, direct"):
        panel2d.coefficients(12.0, 2.0, 0.4, 0.0, 40, solver="lu")


def test_refinement_core_has_no_lapack_call():
    # the program that runs on each device (no custom call: LAPACK calls from two CPU devices
    # at once deadlocked); the direct core has them
    params = jnp.tile(jnp.array([[12.0, 2.0, 0.4]]), (16, 1))
    alpha = jnp.zeros((16, 1))
    static = dict(n_panels=40, closed_te=False, with_cp=False)
    assert "custom_call" not in panel2d._core_naca.lower(params, alpha, **static,
                                                         group=16).as_text()
    assert "custom_call" in panel2d._core_naca.lower(params, alpha, **static).as_text()


DEVICES_SCRIPT = textwrap.dedent("""
    import numpy as np
    import jax
    from mgap_jax.envs import batched, naca, panel2d
    t, m = np.meshgrid(np.linspace(10.0, 18.0, 7), np.linspace(0.0, 5.0, 9), indexing="ij")
    alpha = np.array([-2.0, 3.0])[:, None, None]
    # 63 sections in chunks of 16: 4 chunks (the last padded), 2 calls on 2 devices
    grid = panel2d.coefficients(t, m, 0.4, alpha, 40, chunk=16)
    split = len(batched._SHARDED)
    # too few steps: the direct fallback (chunks of 8, a fresh compilation)
    panel2d._REFINE_STEPS = 1
    rng = np.random.default_rng(3)
    unlike = panel2d.coefficients(rng.uniform(10, 18, 20), rng.uniform(0, 5, 20),
                                  rng.uniform(0.2, 0.8, 20), rng.uniform(-5, 5, 20), 40,
                                  chunk=8, with_cp=False)
    # the direct solver (LAPACK) over several chunks, on the host and traced: two batched LAPACK
    # factorisations at once deadlocked (jaxlib's, on XLA's intra-op thread pool)
    direct = panel2d.coefficients(t, m, 0.4, 1.0, 40, chunk=8, solver="direct", with_cp=False)
    nodes = np.asarray(naca.coordinates(np.linspace(10.0, 18.0, 30), 2.0, 0.4, 40))
    traced = jax.jit(lambda n: panel2d.solve(n, 2.0, chunk=8).cl)
    traced = [np.asarray(traced(nodes)) for _ in range(4)]
    fields = ("cl", "cd", "cm_le", "cm_c4", "cl_kj")
    np.savez({out!r}, devices=len(jax.devices()), split=split, direct=np.asarray(direct.cl),
             traced=np.stack(traced),
             cp=np.asarray(grid.cp), **{{f: np.asarray(getattr(grid, f)) for f in fields}},
             **{{"unlike_" + f: np.asarray(getattr(unlike, f)) for f in fields}})
""")


def _start_on_devices(tmp_path, devices: int):
    out = tmp_path / f"devices{devices}.npz"
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "")
                        + f" --xla_force_host_platform_device_count={devices}").strip()
    return out, subprocess.Popen([sys.executable, "-c", DEVICES_SCRIPT.format(out=str(out))],
                                 env=env)


@pytest.mark.slow  # two subprocesses compiling the solver: 30-40 s here
def test_one_and_two_devices_give_identical_coefficients(tmp_path):
    started = [_start_on_devices(tmp_path, d) for d in (1, 2)]  # both at once
    try:
        for _, process in started:
            assert process.wait(timeout=120) == 0
    finally:
        for _, process in started:
            if process.poll() is None:
                process.kill()
    one, two = (np.load(out) for out, _ in started)
    assert int(one["devices"]) == 1 and int(two["devices"]) == 2
    assert int(one["split"]) == 0 and int(two["split"]) == 1  # two devices: the sharded core
    for name in set(one.files) - {"devices", "split"}:
        np.testing.assert_array_equal(one[name], two[name], err_msg=name)
    # and the refinement is the direct solution's to float32 round-off
    t, m = np.meshgrid(np.linspace(10.0, 18.0, 7), np.linspace(0.0, 5.0, 9), indexing="ij")
    direct = panel2d.coefficients(t, m, 0.4, np.array([-2.0, 3.0])[:, None, None], 40,
                                  chunk=16, solver="direct")
    np.testing.assert_allclose(one["cl"], direct.cl, rtol=0, atol=2e-5)
