"""Tests of envs/updraft.py (Allen 2006 updraft model) against independent references."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs.updraft import (
    UpdraftField,
    allen_updraft_count,
    given_field,
    in_sink,
    nearest_updraft,
    peak_velocity,
    random_field,
    updraft_geometry,
    vertical_velocity,
)

W_STAR = 2.56
ZI = 1401.0

# Allen's table, typed in again here so that the reference does not use the module.
TABLE = [
    (0.14, 1.5352, 2.5826, -0.0113, -0.1950),
    (0.25, 1.5265, 3.6054, -0.0176, -0.1265),
    (0.36, 1.4866, 4.8356, -0.0320, -0.0818),
    (0.47, 1.2042, 7.7904, 0.0848, -0.0445),
    (0.58, 0.8816, 13.9720, 0.3404, -0.0216),
    (0.69, 0.7067, 23.9940, 0.5689, -0.0099),
    (0.80, 0.6189, 42.7965, 0.7157, -0.0033),
]


# --------------------------------------------------------------------------- NumPy reference


def ref_mean(z, w_star=W_STAR, zi=ZI):
    zz = z / zi
    c = math.copysign(abs(zz) ** (1.0 / 3.0), zz)
    wbar = w_star * c * (1.0 - 1.1 * zz)
    rbar = 0.102 * c * (1.0 - 0.25 * zz) * zi
    return zz, wbar, rbar


def ref_constants(ratio):
    """k1..k4 of the row nearest to ratio, by plain distance to the tabulated ratios."""
    best = min(range(len(TABLE)), key=lambda j: (abs(ratio - TABLE[j][0]), j))
    return TABLE[best][1:]


def ref_point(x, y, z, centres, wgain, rgain, area, sink, w_star=W_STAR, zi=ZI):
    """Allen's w at one point, written from the equations with scalar Python math."""
    n = len(centres)
    best, r = 0, math.inf
    for i in range(n):
        d = math.hypot(x - centres[i][0], y - centres[i][1])
        if d < r:
            best, r = i, d
    zz, wbar, rbar = ref_mean(z, w_star, zi)
    r2 = max(10.0, rbar * rgain[best])
    ratio = 0.0011 * r2 + 0.14 if r2 < 600.0 else 0.8
    r1 = ratio * r2
    wt = wbar * wgain[best]
    wc = 3.0 * wt * (r2**3 - r2**2 * r1) / (r2**3 - r1**3)
    if 0.0 < z < zi:
        k1, k2, k3, k4 = ref_constants(ratio)
        ws = 1.0 / (1.0 + (k1 * abs(r / r2 + k3)) ** k2) + k4 * r / r2
        ws = max(ws, 0.0)
    else:
        ws = 0.0
    w1 = (math.pi / 6.0) * math.sin(math.pi * r / r2) if (r > r1 and r / r2 < 2.0) else 0.0
    swd = 2.5 * (zz - 0.5) if 0.5 < zz <= 0.9 else 0.0
    wd = min(swd * w1, 0.0)
    w2 = ws * wc + wd * wt
    if sink:
        at = n * math.pi * rbar**2
        we = min(-at * wbar * (1.0 - swd) / (area - at), 0.0)
    else:
        we = 0.0
    if r > r1:
        return w2 * (1.0 - we / wc) + we
    return w2


# --------------------------------------------------------------------------- fixtures


CENTRES = [[150.0, 200.0], [700.0, 300.0], [400.0, 800.0], [850.0, 850.0], [300.0, 450.0]]
WGAIN = [1.0, 0.8, 1.25, 0.95, 1.1]
RGAIN = [0.9, 1.15, 1.0, 0.85, 1.05]


def _near_points(rng, centres, n_per, z, spread):
    """Points scattered around the centres (inside, ring, outside) plus uniform ones."""
    pts = []
    for cx, cy in centres:
        rad = rng.uniform(0.0, spread, n_per)
        ang = rng.uniform(0.0, 2 * np.pi, n_per)
        pts.append(np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], -1))
    pts.append(rng.uniform(0.0, 1000.0, (n_per, 2)))
    xy = np.concatenate(pts)
    return np.concatenate([xy, np.full((len(xy), 1), z)], -1)


@pytest.fixture(scope="module")
def default_field():
    """The dissertation's field: 1000 m x 1000 m at 300 m, Allen's count, sink on."""
    return random_field(jax.random.PRNGKey(0))


def _grid(xs, z):
    """(len(xs), len(xs), 3) float32 grid of points at height z (NumPy, no eager JAX ops)."""
    gx, gy = np.meshgrid(xs, xs)
    return np.stack([gx, gy, np.full_like(gx, z)], -1).astype(np.float32)


# --------------------------------------------------------------------------- tests


def test_check_case_280m():
    field = given_field([[500.0, 500.0]])
    g = updraft_geometry(field, 280.0)
    assert round(float(g.r2[0]), 1) == 79.4
    assert round(float(g.r1_r2[0]), 3) == 0.227
    assert round(float(g.r1[0] / g.r2[0]), 3) == 0.227
    assert round(float(g.wbar), 3) == 1.168
    assert round(float(g.wc[0]), 3) == 2.739
    assert g.wc.dtype == jnp.float32  # JAX's default float
    # r2 is rbar with gain 1 (above the 10 m floor)
    assert float(g.rbar) == pytest.approx(float(g.r2[0]))


@pytest.mark.parametrize("sink", [True, False])
def test_matches_numpy_reference_float64(sink):
    rng = np.random.default_rng(7)
    with jax.enable_x64(True):
        field = given_field(
            np.array(CENTRES), wgain=np.array(WGAIN), rgain=np.array(RGAIN), sink=sink
        )
        assert field.centres.dtype == jnp.float64
        # heights: low, check case, downdraft band (0.5 < zz <= 0.9), boundary zz = 0.9, above
        for z in [40.0, 280.0, 760.0, 1000.0, 1200.0, 0.9 * ZI, 1300.0]:
            pts = _near_points(rng, CENTRES, 40, z, spread=250.0)
            got = np.asarray(vertical_velocity(field, jnp.asarray(pts)))
            assert got.dtype == np.float64
            want = np.array(
                [ref_point(x, y, zp, CENTRES, WGAIN, RGAIN, 1e6, sink) for x, y, zp in pts]
            )
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13, err_msg=f"z = {z}")
            if z in (760.0, 1000.0, 1200.0):  # 0.5 < zz < 0.9, ring strong enough to see
                assert want.min() < -0.03, "downdraft ring should be exercised"


def test_downdraft_ring_present_only_in_band():
    field = given_field([[500.0, 500.0]])
    # (above zi / 1.1 = 1273.6 m, wbar < 0 and the whole profile turns negative, so the
    # band's upper side is probed at 1260 m, zz = 0.899, and just above at 1262 m, zz = 0.901)
    for z, expect_ring in [(280.0, False), (600.0, False), (1000.0, True), (1262.0, False)]:
        r2 = float(updraft_geometry(field, z).r2[0])
        r = np.linspace(1.05 * r2, 1.95 * r2, 50)
        pts = np.asarray(np.stack([500.0 + r, np.full_like(r, 500.0), np.full_like(r, z)], -1))
        w = np.asarray(vertical_velocity(field, pts))
        we = float(updraft_geometry(field, z).we)
        assert (w.min() < we - 1e-3) == expect_ring


@pytest.mark.parametrize("sink", [True, False])
def test_finite_at_ground_and_above_mixing_layer(sink, default_field):
    field = dataclasses.replace(default_field, sink=sink)
    xs = np.linspace(-200.0, 1200.0, 71)
    for z in [0.0, ZI, ZI + 1e-3, 1.5 * ZI, 4.0 * ZI, 10.0 * ZI]:
        pts = _grid(xs, z)
        w = np.asarray(vertical_velocity(field, pts))
        assert np.all(np.isfinite(w)), z
        # the updraft part vanishes and wbar <= 0 there, so the sink is 0 as well
        np.testing.assert_array_equal(w, 0.0)
        if sink:
            assert np.all(np.isfinite(np.asarray(peak_velocity(field, z))))
            for v in updraft_geometry(field, z):
                assert np.all(np.isfinite(np.asarray(v)))
    # just inside the layer and below ground: finite
    for z in [1e-3, ZI - 1e-3, -10.0]:
        pts = _grid(xs, z)
        assert np.all(np.isfinite(np.asarray(vertical_velocity(field, pts))))


@pytest.mark.parametrize("z", [100.0, 280.0, 1000.0])
def test_centre_value_is_wc_times_bell_at_zero(z):
    centres = [[200.0, 300.0], [700.0, 650.0]]
    wg, rg = [1.2, 0.75], [0.9, 1.1]
    field = given_field(centres, wgain=wg, rgain=rg)
    at_centre, off_centre, pts = [], [], [c + [z] for c in centres]
    for i in range(2):
        zz, wbar, rbar = ref_mean(z)
        r2 = max(10.0, rbar * rg[i])
        ratio = 0.0011 * r2 + 0.14
        r1 = ratio * r2
        wc = 3 * wbar * wg[i] * (r2**3 - r2**2 * r1) / (r2**3 - r1**3)
        k1, k2, k3, k4 = ref_constants(ratio)
        at_centre.append(wc / (1.0 + (k1 * abs(k3)) ** k2))
        # a point inside r1 but off-centre also takes the branch w = w2 (no sink blend)
        pts.append([centres[i][0] + 0.5 * r1, centres[i][1], z])
        ws = 1.0 / (1.0 + (k1 * abs(0.5 * ratio + k3)) ** k2) + k4 * 0.5 * ratio
        off_centre.append(wc * ws)
    got = np.asarray(vertical_velocity(field, np.asarray(pts)))
    np.testing.assert_allclose(got, at_centre + off_centre, rtol=2e-6)
    np.testing.assert_allclose(np.asarray(peak_velocity(field, z)), got[:2], rtol=1e-6)


@pytest.mark.parametrize("z", [280.0, 1000.0])
def test_far_from_updrafts_is_the_sink(z):
    field = given_field([[100.0, 100.0]])
    w = float(vertical_velocity(field, np.asarray([900.0, 900.0, z])))
    zz, wbar, rbar = ref_mean(z)
    swd = 2.5 * (zz - 0.5) if 0.5 < zz <= 0.9 else 0.0
    at = 1 * math.pi * rbar**2
    we = -at * wbar * (1 - swd) / (1e6 - at)
    assert we < 0
    assert w == pytest.approx(we, rel=1e-5)
    assert bool(in_sink(field, np.asarray([900.0, 900.0, z])))
    off = given_field([[100.0, 100.0]], sink=False)
    assert float(vertical_velocity(off, np.asarray([900.0, 900.0, z]))) == 0.0


def test_in_sink_marks_exactly_the_sink_points():
    field = given_field(CENTRES, wgain=WGAIN, rgain=RGAIN)
    rng = np.random.default_rng(11)
    geom = {z: updraft_geometry(field, z) for z in [280.0, 1000.0]}
    for z in [280.0, 1000.0]:
        # the bell tail reaches past r2: at r = r2 the air still rises relative to the sink
        i = int(np.argmax(np.asarray(geom[z].r2)))
        edge = [CENTRES[i][0] + float(geom[z].r2[i]), CENTRES[i][1], z]
        pts = np.concatenate([_near_points(rng, CENTRES, 840, z, spread=300.0), [edge]])
        # (71, 71, 3) like the grids of the other tests, so compiled code is shared
        grid = pts.reshape(71, 71, 3).astype(np.float32)
        mask = np.asarray(in_sink(field, grid)).ravel()
        w = np.asarray(vertical_velocity(field, grid)).ravel()
        _, dist, r2 = (np.asarray(a).ravel() for a in nearest_updraft(field, grid))
        we = float(geom[z].we)
        assert mask.any() and (~mask).any()
        # the sink is uniform (bit-identical) and equals the geometry's we
        np.testing.assert_array_equal(w[mask], w[mask][0])
        assert float(w[mask][0]) == pytest.approx(we, rel=1e-6)
        assert np.all(dist[mask] >= r2[mask])
        assert not mask[-1] and w[-1] > we + 1e-3
        if z == 1000.0:  # downdraft ring (r2 < r < 2 r2) is not sink
            ring = (dist > 1.2 * r2) & (dist < 1.8 * r2)
            assert ring.any() and not mask[ring].any()


def test_allen_rule_gives_five_updrafts_at_300m(default_field):
    zz = 300.0 / ZI
    rbar = 0.102 * zz ** (1 / 3) * (1 - 0.25 * zz) * ZI
    expected = round(0.6 * 1000.0 * 1000.0 / (ZI * max(10.0, rbar)))
    assert expected == 5
    field = default_field
    assert allen_updraft_count() == 5
    assert field.centres.shape == (5, 2)
    assert field.wgain.shape == (5,) and field.rgain.shape == (5,)
    c, wg, rg = (np.asarray(a) for a in (field.centres, field.wgain, field.rgain))
    assert np.all((c >= 0) & (c <= 1000))
    assert np.all((wg >= 0.7) & (wg <= 1.3)) and np.all((rg >= 0.8) & (rg <= 1.2))
    assert float(field.area) == 1e6 and field.sink is True
    # a larger area at the same height scales N
    assert allen_updraft_count(2000.0, 2000.0) == round(0.6 * 4e6 / (ZI * rbar)) == 21
    assert allen_updraft_count(1000.0, 1000.0, z_ref=1000.0) == round(
        0.6e6 / (ZI * ref_mean(1000.0)[2])
    )
    # the 10 m floor on r2 near the ground, and at least one updraft in a tiny area
    assert allen_updraft_count(1000.0, 1000.0, z_ref=0.01) == round(0.6e6 / (ZI * 10.0))
    assert allen_updraft_count(200.0, 200.0) == 1


def test_nearest_centre_tie_picks_first():
    pts = np.asarray([[1.0, 0.0, 300.0], [1.0, 5.0, 300.0]])
    for centres in ([[0.0, 0.0], [2.0, 0.0]], [[2.0, 0.0], [0.0, 0.0]]):
        field = given_field(centres, rgain=[1.0, 1.2])
        idx, dist, r2 = nearest_updraft(field, pts)
        np.testing.assert_array_equal(np.asarray(idx), [0, 0])
        np.testing.assert_allclose(np.asarray(dist), [1.0, math.sqrt(26.0)], rtol=1e-6)
        rbar = ref_mean(300.0)[2]
        np.testing.assert_allclose(np.asarray(r2), [rbar, rbar], rtol=1e-5)
    field = given_field([[0.0, 0.0], [2.0, 0.0]], wgain=[1.0, 1.3])
    first = given_field([[0.0, 0.0], [2.0, 0.0]], wgain=[1.0, 1.0])
    p = np.asarray([1.0, 0.0, 300.0])
    assert float(vertical_velocity(field, p)) == float(vertical_velocity(first, p))


def test_nearest_updraft_matches_brute_force(default_field):
    field = default_field
    rng = np.random.default_rng(2)
    pts = np.concatenate([rng.uniform(0, 1000, (300, 2)), np.full((300, 1), 500.0)], -1)
    idx, dist, r2 = (np.asarray(a) for a in nearest_updraft(field, pts))
    c = np.asarray(field.centres, dtype=np.float64)
    d = np.hypot(pts[:, None, 0] - c[None, :, 0], pts[:, None, 1] - c[None, :, 1])
    np.testing.assert_array_equal(idx, d.argmin(1))
    np.testing.assert_allclose(dist, d.min(1), rtol=1e-5)
    rbar = ref_mean(500.0)[2]
    np.testing.assert_allclose(r2, rbar * np.asarray(field.rgain)[idx], rtol=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"centres": [1.0, 2.0]}, "centres"),
        ({"centres": np.zeros((3, 3))}, "centres"),
        ({"centres": np.zeros((0, 2))}, "centres"),
        ({"centres": [[0.0, np.nan]]}, "centres"),
        ({"centres": [[0.0, 0.0], [1.0, 1.0]], "wgain": [1.0, 1.0, 1.0]}, "wgain"),
        ({"centres": [[0.0, 0.0], [1.0, 1.0]], "wgain": np.ones((2, 1))}, "wgain"),
        ({"centres": [[0.0, 0.0], [1.0, 1.0]], "rgain": [1.0, -1.0]}, "rgain"),
        ({"centres": [[0.0, 0.0]], "rgain": [1.0, 1.0]}, "rgain"),
        ({"centres": [[0.0, 0.0]], "zi": -3.0}, "zi"),
        ({"centres": [[0.0, 0.0]], "w_star": 0.0}, "w_star"),
        ({"centres": [[0.0, 0.0]], "x_size": -1.0}, "x_size"),
        ({"centres": [[0.0, 0.0]], "y_size": float("inf")}, "y_size"),
        ({"centres": [[0.0, 0.0]], "z_ref": 2000.0}, "z_ref"),
    ],
)
def test_given_field_validation_names_argument(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        given_field(**kwargs)


def test_zi_message():
    with pytest.raises(ValueError, match="zi: expected a positive mixing-layer thickness"):
        given_field([[0.0, 0.0]], zi=-3)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_updrafts": 0}, "n_updrafts"),
        ({"n_updrafts": 2.5}, "n_updrafts"),
        ({"zi": 0.0}, "zi"),
        ({"z_ref": 0.0}, "z_ref"),
        ({"z_ref": 1500.0}, "z_ref"),
        ({"w_star": -1.0}, "w_star"),
        ({"x_size": 0.0}, "x_size"),
    ],
)
def test_random_field_validation_names_argument(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        random_field(jax.random.PRNGKey(0), **kwargs)


def test_coverage_larger_than_area_raises():
    # 200 updrafts of rbar = 80.9 m at 300 m cover 4.1e6 m^2 > 1e6 m^2
    with pytest.raises(ValueError, match="At = N pi rbar"):
        random_field(jax.random.PRNGKey(0), n_updrafts=200)
    with pytest.raises(ValueError, match="At = N pi rbar"):
        given_field(np.zeros((10, 2)), x_size=200.0, y_size=200.0, z_ref=300.0)
    # whole-layer check (z_ref None): rbar(zi) = 0.0765 zi = 107.2 m, 36 100 m^2 each
    with pytest.raises(ValueError, match="At = N pi rbar"):
        given_field(np.zeros((28, 2)))
    assert given_field(np.zeros((27, 2))).n_updrafts == 27
    # the same 10 updrafts fit a larger area
    assert given_field(np.zeros((10, 2)), x_size=2000.0, y_size=2000.0).n_updrafts == 10


def test_jit_matches_eager_and_sink_is_static(default_field):
    field = default_field
    off = UpdraftField(
        field.centres, field.wgain, field.rgain, field.w_star, field.zi, field.area, sink=False
    )
    f = jax.jit(vertical_velocity)
    xs = np.linspace(-200.0, 1200.0, 71)
    for z in [280.0, 1000.0]:
        pts = _grid(xs, z)
        eager = np.asarray(vertical_velocity(field, pts))
        jitted = np.asarray(f(field, pts))
        np.testing.assert_allclose(jitted, eager, rtol=1e-6, atol=1e-6)
        # sink is static: the sink-off field is traced separately and gives w >= w(sink on)
        a, b = jitted, np.asarray(f(off, pts))
        assert np.all(b >= a - 1e-6) and np.any(b > a + 1e-3)


def test_vmap_over_points_and_fields(default_field):
    field = default_field
    pts = _grid(np.linspace(-200.0, 1200.0, 71), 500.0)
    batched = jax.vmap(lambda p: vertical_velocity(field, p))(pts)  # over the 71 rows
    np.testing.assert_allclose(
        np.asarray(batched), np.asarray(vertical_velocity(field, pts)), rtol=1e-6, atol=1e-6
    )
    # a batch of fields (stacked pytrees) under vmap + jit
    rng = np.random.default_rng(4)
    singles = [
        given_field(
            rng.uniform(0, 1000, (5, 2)),
            wgain=rng.uniform(0.7, 1.3, 5),
            rgain=rng.uniform(0.8, 1.2, 5),
            z_ref=300.0,
        )
        for _ in range(3)
    ]
    fields = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *singles)
    assert fields.centres.shape == (3, 5, 2) and fields.sink is True
    w = jax.jit(jax.vmap(vertical_velocity, in_axes=(0, None)))(fields, pts)
    assert w.shape == (3, 71, 71)
    for j in range(3):
        np.testing.assert_allclose(
            np.asarray(w[j]), np.asarray(vertical_velocity(singles[j], pts)), rtol=1e-6, atol=1e-6
        )


def test_dtypes_follow_inputs():
    field = given_field(CENTRES)
    w32 = vertical_velocity(field, np.asarray([[100.0, 100.0, 300.0]]))
    assert w32.dtype == jnp.float32
    with jax.enable_x64(True):
        f64 = given_field(np.array(CENTRES, dtype=np.float64))
        p64 = jnp.asarray([[100.0, 100.0, 300.0]], dtype=jnp.float64)
        assert vertical_velocity(f64, p64).dtype == jnp.float64
        assert updraft_geometry(f64, p64[0, 2]).wc.dtype == jnp.float64
        # float32 field and points stay float32 even with x64 on
        f32 = given_field(np.array(CENTRES, dtype=np.float32))
        p32 = jnp.asarray([[100.0, 100.0, 300.0]], dtype=jnp.float32)
        assert vertical_velocity(f32, p32).dtype == jnp.float32
    assert jnp.asarray(1.0).dtype == jnp.float32  # x64 restored


def test_grid_501_single_call(default_field):
    field = default_field
    pts = _grid(np.linspace(0.0, 1000.0, 501), 300.0)
    w = jax.jit(vertical_velocity)(field, pts)
    assert w.shape == (501, 501)
    assert np.all(np.isfinite(np.asarray(w)))
    # the grid's maximum is close to the strongest peak
    assert float(w.max()) <= float(peak_velocity(field, 300.0).max()) + 1e-5
    assert float(w.max()) > 0.9 * float(peak_velocity(field, 300.0).max())
    # leading shape (..., 3) of any rank
    assert vertical_velocity(field, pts[None, :3, :4]).shape == (1, 3, 4)
    with pytest.raises(ValueError, match="points"):
        vertical_velocity(field, np.zeros((4, 2)))
