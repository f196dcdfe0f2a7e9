"""Compile and run times of the gradients of the panel methods (``jax.grad`` through
``mgap_jax.envs.panel2d`` and ``panel3d`` with their default arguments), and their agreement
with central finite differences.

Usage: ``python benchmarks/physics_grad.py [--quick] [--output PATH]``; writes
``benchmarks/results/physics_grad.json`` (atomically) and prints a short table.

Per function (``panel2d``: ``cl`` of a NACA 4-digit section at 160 panels, the default, with
respect to thickness, camber, location and alpha; ``panel3d``: ``CL`` of a wing at the default
mesh, 20 panels per surface x 10 strips, with respect to span, root chord, tip chord, sweep and
alpha), in float64 (``jax_enable_x64``):

* ``grad_compile_seconds``: lowering and compiling ``jax.jit(jax.grad(f))`` for one point;
* ``grad_seconds`` and ``forward_seconds``: the median of several calls of the compiled
  gradient and of the compiled value ``jax.jit(f)`` (after their compilation);
* ``batched``: the same for ``jax.vmap`` over a batch (64 sections, 8 wings): the compile time of
  the batched gradient, the medians of the batched gradient and value, per batch;
* ``max_relative_fd_error``: the largest ``|grad - fd| / |fd|`` over the parameters at the
  point, ``fd`` the central difference of concrete calls (``solver="direct"``) with steps
  ``FD_STEPS``.

The traced calls solve directly (LAPACK LU; the default solver under tracing), and reverse mode
is the adjoint of that solve (``jnp.linalg.solve``'s ``custom_linear_solve`` reuses the LU
factors for the transposed system). ``--quick``: 40 panels and the 3-D mesh 8 x 4, batches of 16
and 4.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from datetime import UTC, datetime
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax.atomic import write_json_atomically
from mgap_jax.envs import panel2d, panel3d
from mgap_jax.runtime import float64

OUTPUT = Path(__file__).resolve().parent / "results" / "physics_grad.json"
REPEATS = 5
SECTION = (12.0, 2.0, 0.4, 3.0)  # thickness %, camber %, location, alpha deg
WING = (8.0, 2.0, 1.0, 15.0, 3.0)  # span m, root chord m, tip chord m, sweep deg, alpha deg
FD_STEPS = {"panel2d": (1e-4, 1e-4, 1e-5, 1e-4), "panel3d": (1e-5, 1e-5, 1e-5, 1e-4, 1e-4)}


def _seconds(call, *args) -> float:
    start = time.perf_counter()
    jax.block_until_ready(call(*args))
    return time.perf_counter() - start


def _median(call, *args) -> float:
    return statistics.median(_seconds(call, *args) for _ in range(REPEATS))


def _compiled(function, *args):
    start = time.perf_counter()
    compiled = jax.jit(function).lower(*args).compile()
    return compiled, time.perf_counter() - start


def measure(name: str, value, concrete, point: np.ndarray, batch: np.ndarray) -> dict:
    """The timings and the finite-difference check of ``jax.grad(value)`` (module docstring);
    ``concrete(rows)`` evaluates ``value`` on parameter rows ``(m, k)`` without tracing."""
    x = jnp.asarray(point)
    grad, grad_compile = _compiled(jax.grad(value), x)
    forward, forward_compile = _compiled(value, x)
    gradient = np.asarray(grad(x))
    steps = np.asarray(FD_STEPS[name])
    shifts = np.eye(len(point)) * steps
    values = np.asarray(concrete(np.concatenate([point + shifts, point - shifts])), np.float64)
    fd = (values[:len(point)] - values[len(point):]) / (2.0 * steps)
    xs = jnp.asarray(batch)
    batched_grad, batched_compile = _compiled(jax.vmap(jax.grad(value)), xs)
    batched_value, _ = _compiled(jax.vmap(value), xs)
    finite = bool(np.all(np.isfinite(np.asarray(batched_grad(xs)))))
    return dict(
        point=[float(v) for v in point],
        grad=[float(v) for v in gradient],
        finite_differences=[float(v) for v in fd],
        fd_steps=[float(v) for v in steps],
        max_relative_fd_error=float(np.max(np.abs(gradient - fd) / np.abs(fd))),
        grad_compile_seconds=grad_compile,
        forward_compile_seconds=forward_compile,
        grad_seconds=_median(grad, x),
        forward_seconds=_median(forward, x),
        batched=dict(size=len(batch), grad_compile_seconds=batched_compile,
                     grad_seconds=_median(batched_grad, xs),
                     forward_seconds=_median(batched_value, xs), grads_finite=finite),
    )


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="40 panels, the 3-D mesh 8 x 4, smaller batches")
    parser.add_argument("--output", type=Path, default=OUTPUT)
    args = parser.parse_args(argv)
    n_panels = 40 if args.quick else 160
    mesh = dict(n_chord=8, n_span=4) if args.quick else dict(n_chord=20, n_span=10)
    sections, wings = (16, 4) if args.quick else (64, 8)
    began = time.perf_counter()
    load_before = os.getloadavg()
    rng = np.random.default_rng(0)

    def cl(v):
        return panel2d.coefficients(v[0], v[1], v[2], v[3], n_panels, with_cp=False).cl

    def cl_concrete(rows):
        return panel2d.coefficients(*rows.T, n_panels, with_cp=False, solver="direct").cl

    def wing_cl(v):
        return panel3d.coefficients(v[0], v[1], v[2], v[3], alpha_deg=v[4], **mesh).CL

    def wing_concrete(rows):
        return panel3d.coefficients(*rows[:, :4].T, alpha_deg=rows[:, 4], **mesh,
                                    solver="direct").CL

    with float64():
        section_batch = np.stack([rng.uniform(10, 18, sections), rng.uniform(0.5, 5, sections),
                                  rng.uniform(0.2, 0.6, sections), rng.uniform(-4, 6, sections)],
                                 axis=-1)
        wing_batch = np.stack([rng.uniform(6, 12, wings), rng.uniform(1.5, 3, wings),
                               rng.uniform(0.5, 1.5, wings), rng.uniform(0, 30, wings),
                               rng.uniform(-2, 6, wings)], axis=-1)
        result2 = measure("panel2d", cl, cl_concrete, np.asarray(SECTION), section_batch)
        result2.update(function="panel2d.coefficients(...).cl", n_panels=n_panels,
                       parameters=["thickness", "camber", "location", "alpha_deg"])
        result3 = measure("panel3d", wing_cl, wing_concrete, np.asarray(WING), wing_batch)
        result3.update(function="panel3d.coefficients(...).CL", **mesh,
                       parameters=["span", "root_chord", "tip_chord", "sweep_deg", "alpha_deg"])
    result = dict(
        benchmark="physics_grad",
        dtype="float64",
        note="jax.jit(jax.grad(f)) of the default-argument calls (the direct solve under "
             "tracing, its adjoint by custom_linear_solve); compile = lower + compile; run "
             f"times the median of {REPEATS} calls after compilation",
        panel2d_cl=result2,
        panel3d_CL=result3,
        quick=args.quick,
        jax_version=jax.__version__, numpy_version=np.__version__,
        devices=[str(d) for d in jax.local_devices()],
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        cpu_count=os.cpu_count(),
        load_average=dict(before=list(load_before), after=list(os.getloadavg())),
        wall_seconds=time.perf_counter() - began,
        date=datetime.now(UTC).isoformat(timespec="seconds"),
        platform=platform.platform(),
    )
    write_json_atomically(args.output, result)
    print(f"{'':16} {'compile s':>10} {'grad s':>10} {'value s':>10} {'batch grad s':>13} "
          f"{'max rel fd err':>15}")
    for label, r in (("panel2d cl", result2), ("panel3d CL", result3)):
        print(f"{label:16} {r['grad_compile_seconds']:10.2f} {r['grad_seconds']:10.4f} "
              f"{r['forward_seconds']:10.4f} {r['batched']['grad_seconds']:13.4f} "
              f"{r['max_relative_fd_error']:15.2e}")
    return result


if __name__ == "__main__":
    main()
