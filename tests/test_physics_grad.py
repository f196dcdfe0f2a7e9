"""The panel methods are differentiable with their default arguments: ``jax.grad``, ``jax.jit``
and ``jax.vmap`` of :func:`panel2d.coefficients` and :func:`panel3d.coefficients` work (the
host-side checks skip traced values, the solver is the direct one when tracing), the gradients
come from the adjoint of the linear solve and agree with central finite differences in float64,
and Python numbers follow ``jax_enable_x64``.

Small meshes keep the compilations short: 40 panels in 2-D, the smallest 3-D mesh (4 panels
per surface, 2 strips) for the finite-difference checks."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mgap_jax.envs import batched, panel2d, panel3d
from mgap_jax.runtime import float64

N_PANELS = 40
MESH = dict(n_chord=4, n_span=2)
#: (thickness % chord, camber % chord, location, alpha deg): five sections
SECTIONS = np.array([[12.0, 2.0, 0.4, 3.0], [9.0, 4.0, 0.3, -2.0], [15.0, 1.0, 0.6, 5.0],
                     [18.0, 3.0, 0.5, 0.0], [10.0, 5.5, 0.45, 7.0]])
#: (span, root chord, tip chord, sweep deg, alpha deg): five wings
WINGS = np.array([[8.0, 2.0, 1.0, 15.0, 3.0], [10.0, 1.5, 1.5, 0.0, 5.0],
                  [6.0, 3.0, 1.0, 30.0, 2.0], [12.0, 2.0, 0.8, 5.0, -2.0],
                  [9.0, 2.5, 2.0, 20.0, 6.0]])
#: central-difference steps per parameter (the 2-D sections, the wings)
STEPS_2D = np.array([1e-4, 1e-4, 1e-5, 1e-4])
STEPS_3D = np.array([1e-5, 1e-5, 1e-5, 1e-4, 1e-4])


def _fields_2d(v):
    out = panel2d.coefficients(v[0], v[1], v[2], v[3], N_PANELS, with_cp=False)
    return jnp.stack([out.cl, out.cd, out.cm_le, out.cm_c4])


def _fields_3d(v):
    out = panel3d.coefficients(v[0], v[1], v[2], v[3], alpha_deg=v[4], **MESH)
    return jnp.stack([out.CL, out.CDi, out.Cm])


def _central(points: np.ndarray, steps: np.ndarray, evaluate) -> np.ndarray:
    """Central differences ``(n, outputs, parameters)`` of ``evaluate``, a batched concrete
    function of parameter rows ``(m, parameters)`` returning ``(m, outputs)``, at ``points``
    ``(n, parameters)``."""
    n, k = points.shape
    shifts = np.eye(k) * steps
    rows = np.concatenate([points[:, None, :] + shifts, points[:, None, :] - shifts], axis=1)
    values = np.asarray(evaluate(rows.reshape(-1, k)), np.float64).reshape(n, 2, k, -1)
    difference = (values[:, 0] - values[:, 1]) / (2.0 * steps)[None, :, None]
    return np.swapaxes(difference, 1, 2)


def _assert_agree(jac: np.ndarray, fd: np.ndarray, rel: float = 1e-4):
    """Every derivative of ``jac`` ``(n, outputs, parameters)`` within ``rel`` of ``fd``,
    relative to itself or, for one nearly zero, to 1e-4 of the largest of its kind (output
    and parameter) over the points."""
    assert np.all(np.isfinite(jac))
    scale = np.maximum(np.abs(fd), 1e-4 * np.max(np.abs(fd), axis=0, keepdims=True))
    error = np.abs(jac - fd) / scale
    assert np.max(error) < rel, (np.max(error), jac, fd)


def test_panel2d_gradients_agree_with_finite_differences():
    # cl, cd, cm_le and cm_c4 with respect to thickness, camber, location and alpha
    with float64():
        jac = np.asarray(jax.jit(jax.vmap(jax.jacrev(_fields_2d)))(jnp.asarray(SECTIONS)))

        def batch(rows):
            out = panel2d.coefficients(*rows.T, N_PANELS, with_cp=False, solver="direct")
            return np.stack([out.cl, out.cd, out.cm_le, out.cm_c4], axis=-1)

        fd = _central(SECTIONS, STEPS_2D, batch)
    assert jac.shape == (5, 4, 4) and jac.dtype == np.float64
    _assert_agree(jac, fd)
    assert np.all(jac[:, 0, 3] > 0.1)  # d cl / d alpha, about 2 pi per radian
    grad = jax.grad(lambda v: _fields_2d(v)[0])  # jax.grad itself, of cl alone
    with float64():
        np.testing.assert_allclose(grad(jnp.asarray(SECTIONS[0])), jac[0, 0], rtol=1e-10)


@pytest.mark.slow  # about 30 s on 2 idle cores (the reverse-mode compilation), 90 s loaded
def test_panel3d_gradients_agree_with_finite_differences():
    # CL, CDi and Cm with respect to span, root chord, tip chord, sweep and alpha; the smallest
    # mesh (the compilation, not the mesh, is the cost)
    with float64():
        jac = np.asarray(jax.jit(jax.vmap(jax.jacrev(_fields_3d)))(jnp.asarray(WINGS)))

        def batch(rows):
            out = panel3d.coefficients(*rows[:, :4].T, alpha_deg=rows[:, 4], **MESH,
                                       solver="direct")
            return np.stack([out.CL, out.CDi, out.Cm], axis=-1)

        fd = _central(WINGS, STEPS_3D, batch)
    assert jac.shape == (5, 3, 5) and jac.dtype == np.float64
    _assert_agree(jac, fd)


def test_the_gradient_is_the_adjoint_of_the_direct_solve():
    # reverse mode goes through custom_linear_solve (jnp.linalg.solve's, which reuses the LU
    # factors for the transposed system), never through a while_loop (the refinement's, GMRES)
    text = str(jax.make_jaxpr(jax.grad(lambda v: _fields_2d(v)[0]))(
        jnp.asarray(SECTIONS[0], jnp.float32)))
    assert "custom_linear_solve" in text
    assert "while" not in text
    assert len(re.findall(r"= lu ", text)) == 1  # one factorisation, of the forward matrix


def test_jit_and_vmap_of_the_default_2d_calls_match_the_concrete_ones():
    thickness = np.array([10.0, 12.0, 15.0])

    def cl(t):
        return panel2d.coefficients(t, 2.0, 0.4, 3.0, N_PANELS).cl

    concrete = panel2d.coefficients(thickness, 2.0, 0.4, 3.0, N_PANELS, solver="direct").cl
    jitted = jax.jit(cl)(thickness)
    mapped = jax.jit(jax.vmap(jax.value_and_grad(cl)))(thickness)
    assert jitted.dtype == jnp.float32 and jitted.shape == (3,)
    np.testing.assert_allclose(jitted, concrete, atol=1e-6)  # float32
    np.testing.assert_allclose(mapped[0], concrete, atol=1e-6)
    assert np.all(np.isfinite(mapped[1]))  # float32, default arguments


@pytest.mark.slow  # about 25 s on 2 idle cores (three compilations of the 3-D core)
def test_jit_vmap_and_grad_of_the_default_3d_calls():
    spans = np.array([6.0, 9.0])

    def cl(b):
        return panel3d.coefficients(b, 2.0, 1.0, 10.0, **MESH).CL

    concrete = cl(spans)
    np.testing.assert_allclose(jax.jit(cl)(spans), concrete, atol=2e-4)  # float32
    values, grads = jax.jit(jax.vmap(jax.value_and_grad(cl)))(spans)
    np.testing.assert_allclose(values, concrete, atol=2e-4)
    assert np.all(np.isfinite(grads)) and np.all(grads > 0)


def test_traced_calls_still_check_their_concrete_inputs():
    with pytest.raises(ValueError, match="^camber:"):
        jax.grad(lambda t: panel2d.coefficients(t, -1.0, 0.4, 0.0, N_PANELS).cl)(12.0)
    with pytest.raises(ValueError, match="^n_panels:"):
        jax.jit(lambda t: panel2d.coefficients(t, 2.0, 0.4, 0.0, 21).cl)(12.0)
    with pytest.raises(ValueError, match="^solver:"):
        jax.jit(lambda t: panel2d.coefficients(t, 2.0, 0.4, 0.0, N_PANELS, solver="lu").cl)(12.0)
    with pytest.raises(ValueError, match="^root_chord:"):
        jax.grad(lambda b: panel3d.coefficients(b, 0.0, 1.0, 0.0, **MESH).CL)(8.0)
    with pytest.raises(ValueError, match="^alpha_deg:"):
        jax.grad(lambda b: panel3d.coefficients(b, 2.0, 1.0, 0.0, alpha_deg=95.0, **MESH).CL)(8.0)
    with pytest.raises(ValueError, match="^tip thickness:"):
        jax.grad(lambda t: panel3d.coefficients(8.0, 2.0, 1.0, 0.0, root=(t, 2.0, 0.4),
                                                tip=(50.0, 2.0, 0.4), **MESH).CL)(12.0)


def test_python_numbers_follow_x64():
    def cl(*args):
        return panel2d.coefficients(*args, N_PANELS, solver="direct").cl

    assert cl(12.0, 2.0, 0.4, 1.0).dtype == jnp.float32
    assert batched.float_dtype(8.0, 2.0, 3) == jnp.float32
    with float64():
        assert cl(12.0, 2.0, 0.4, 1.0).dtype == jnp.float64
        assert cl(np.float32(12.0), 2.0, 0.4, 1.0).dtype == jnp.float32
        # panel3d.coefficients takes its dtype from the same rule
        assert batched.float_dtype(8.0, 2.0, 3) == jnp.float64
        assert batched.float_dtype(np.float32(8.0), 2.0) == jnp.float32
        assert batched.float_dtype(np.float16(8.0)) == jnp.float32
