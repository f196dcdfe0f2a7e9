"""Gradient-based airfoil design through the panel method: ``jax.grad`` of
``mgap_jax.envs.panel2d.coefficients`` and an optax optimiser.

The design is a NACA 4-digit section (thickness, camber, location of maximum camber) and its
angle of attack. The objective asks for a target lift coefficient with the smallest pitching
moment about the quarter chord (a section that trims easily)::

    objective = ((cl - target) / 0.01)^2 + weight (cm_c4 / 0.01)^2

Each parameter is kept inside its bounds (the morphing airfoil's ranges) by a sigmoid of an
unconstrained variable, which Adam moves. The panel method is called with its default
arguments: traced, it solves each section directly and its gradient is the adjoint of that
solve. The result is checked with an ordinary (concrete) call at the end.

Usage: ``python scripts/airfoil_gradient.py [--steps N] [--target CL] [--weight W]
[--panels N] [--learning-rate R]``
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mgap_jax.envs import panel2d

NAMES = ("thickness", "camber", "location", "alpha_deg")
LOWER = np.array([10.0, 0.0, 0.2, -5.0])
UPPER = np.array([18.0, 5.0, 0.8, 8.0])
START = np.array([12.0, 2.0, 0.4, 0.0])


def design(z: jax.Array) -> jax.Array:
    """The parameters ``(4,)`` inside their bounds for unconstrained variables ``z``."""
    return LOWER + (UPPER - LOWER) * jax.nn.sigmoid(z)


def unconstrained(x: np.ndarray) -> np.ndarray:
    """The inverse of :func:`design`."""
    u = (x - LOWER) / (UPPER - LOWER)
    return np.log(u / (1.0 - u))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=150, help="optimiser steps (150)")
    parser.add_argument("--target", type=float, default=0.8, help="target cl (0.8)")
    parser.add_argument("--weight", type=float, default=0.1,
                        help="weight of the pitching moment in the objective (0.1)")
    parser.add_argument("--panels", type=int, default=80, help="panels per section (80)")
    parser.add_argument("--learning-rate", type=float, default=0.05, help="Adam's (0.05)")
    args = parser.parse_args(argv)

    def objective(z):
        x = design(z)
        out = panel2d.coefficients(x[0], x[1], x[2], x[3], args.panels, with_cp=False)
        value = ((out.cl - args.target) / 0.01) ** 2 + args.weight * (out.cm_c4 / 0.01) ** 2
        return value, (out.cl, out.cm_c4)

    optimiser = optax.adam(args.learning_rate)

    @jax.jit
    def step(z, state):
        (value, aux), grad = jax.value_and_grad(objective, has_aux=True)(z)
        updates, state = optimiser.update(grad, state, z)
        return optax.apply_updates(z, updates), state, value, aux

    z = jnp.asarray(unconstrained(START), jnp.float32)
    state = optimiser.init(z)
    first = None
    value = float("nan")
    for i in range(args.steps):
        x = np.asarray(design(z))
        z, state, value, (cl, cm) = step(z, state)
        value = float(value)
        if first is None:
            first = value
        if i % max(1, args.steps // 10) == 0 or i == args.steps - 1:
            print(f"step {i:4d}: objective {value:10.4f}  cl {float(cl):.4f}  "
                  f"cm_c4 {float(cm):+.4f}  " + "  ".join(
                      f"{n} {v:.3f}" for n, v in zip(NAMES, x, strict=True)))
    x = np.asarray(design(z), np.float64)
    final = panel2d.coefficients(*x, args.panels, with_cp=False)  # a concrete call, checked
    result = dict(start=dict(zip(NAMES, START.tolist(), strict=True)),
                  design=dict(zip(NAMES, x.tolist(), strict=True)),
                  first_objective=first, objective=value,
                  cl=float(final.cl), cm_c4=float(final.cm_c4), cd=float(final.cd))
    print(f"objective {first:.4f} -> {value:.4f}")
    print("design: " + ", ".join(f"{n} {v:.4f}" for n, v in result["design"].items()))
    print(f"final cl {result['cl']:.4f} (target {args.target:g}), cm_c4 {result['cm_c4']:+.4f}, "
          f"cd {result['cd']:+.5f}")
    return result


if __name__ == "__main__":
    main()
