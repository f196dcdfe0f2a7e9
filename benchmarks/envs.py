"""Environment steps per second of the gymnax-compatible environments (mgap_jax.envs.make).

Usage: ``python benchmarks/envs.py [--quick]``; writes ``benchmarks/results/envs.json``
(atomically) and prints a table.

Each environment runs ``BATCH`` (4,096) environments in one compiled ``jit(vmap(scan))`` block
of ``steps`` steps with auto-reset (``env.step``), the actions and the step keys drawn before
the block (no key splitting in the loop). The batch is split over the CPU devices (one per
core: the script sets ``--xla_force_host_platform_device_count`` unless ``XLA_FLAGS`` sets it)
for the environments without LAPACK calls; the live airfoil and wing (the panel methods' direct
and fallback solves call LAPACK, which deadlocks on two CPU devices at once) run on one device,
the wing on a smaller batch. Side by side, in the same repetitions, a plain per-environment
Python/NumPy loop of the same step (reset where an episode ends) runs for a few seconds; the
ratio is the median rate against the loop's. Medians of ``--repetitions`` repetitions,
compilation excluded.

Targets (steps/s): pendulum and the table environments 10 M, thermal live 1 M, airfoil live
10,000, wing live none. The load of the shared machine is recorded (``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from _devices import force_cpu_devices, machine

force_cpu_devices()  # before JAX starts: one CPU device per core

if "OPENBLAS_NUM_THREADS" not in os.environ:  # the NumPy loop's 160 x 160 solves: one thread
    os.environ["OPENBLAS_NUM_THREADS"] = "1"

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402
from panel2d import influence_single_atan2, nodes_numpy, solve_numpy  # noqa: E402

from mgap_jax.atomic import write_json_atomically  # noqa: E402
from mgap_jax.envs import make  # noqa: E402
from mgap_jax.envs.updraft import K_TABLE  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "envs.json"
BATCH = 4096

#: label: (name, overrides, target steps/s or None, steps per block, batch, sharded)
CASES = {
    "pendulum": ("pendulum", {}, 1e7, 500, BATCH, True),
    "thermal-2d table": ("thermal-2d", {"physics": "table"}, 1e7, 500, BATCH, True),
    "thermal-2d live": ("thermal-2d", {"physics": "live"}, 1e6, 200, BATCH, True),
    "thermal-3d table": ("thermal-3d", {"physics": "table"}, 1e7, 500, BATCH, True),
    "airfoil table": ("airfoil", {"physics": "table"}, 1e7, 500, BATCH, True),
    "wing table": ("wing", {"physics": "table"}, 1e7, 500, BATCH, True),
    "airfoil live": ("airfoil", {"physics": "live"}, 1e4, 2, BATCH, False),
    "wing live": ("wing", {"physics": "live"}, None, 1, 64, False),
}
#: Variants timed alongside (not targets): the thermal table without its found-goal memory.
VARIANTS = {
    "thermal-2d table, goal_memory=0": ("thermal-2d", {"physics": "table", "goal_memory": 0},
                                        None, 500, BATCH, True),
}


# --------------------------------------------------------------------------- the JAX block


def jax_block(env, params, steps: int, batch: int, sharded: bool):
    """A function running ``steps`` steps of ``batch`` environments, and its inputs."""

    def one(state, actions, keys):
        def body(s, inputs):
            a, k = inputs
            _, s, r, _, _ = env.step(k, s, a, params)
            return s, r

        s, rewards = jax.lax.scan(body, state, (actions, keys))
        return s, jnp.sum(rewards)

    run = jax.jit(jax.vmap(one, in_axes=(0, 1, 1)))
    keys = jax.random.split(jax.random.key(0), batch)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    actions = jax.random.randint(jax.random.key(1), (steps, batch), 0, env.num_actions)
    step_keys = jax.random.split(jax.random.key(2), steps * batch).reshape(steps, batch)
    devices = jax.local_devices()
    if sharded and len(devices) > 1 and batch % len(devices) == 0:
        mesh = Mesh(np.array(devices), ("env",))
        states = jax.device_put(states, NamedSharding(mesh, P("env")))
        actions = jax.device_put(actions, NamedSharding(mesh, P(None, "env")))
        step_keys = jax.device_put(step_keys, NamedSharding(mesh, P(None, "env")))
    return run, (states, actions, step_keys)


def time_jax(run, inputs) -> float:
    start = time.perf_counter()
    jax.block_until_ready(run(*inputs))
    return time.perf_counter() - start


# --------------------------------------------------------------------------- the NumPy loops


def pendulum_loop(params, seconds: float, rng) -> tuple[int, float]:
    """The pendulum's step (RK4, Table VII's reward, reset) for one environment in Python."""
    p = params.physics
    big_m, m, length, g = (float(p.cart_mass), float(p.pole_mass), float(p.length),
                           float(p.gravity))
    dt, sub, fall, goal = float(p.dt), int(p.substeps), float(p.fall_angle), float(p.goal_angle)
    start_rate, max_steps = float(p.start_theta_dot), int(p.max_steps)
    forces = np.asarray(params.forces, np.float64)

    def deriv(s, force):
        _, xd, th, thd = s
        sn, cs = math.sin(th), math.cos(th)
        push = force + m * length * thd * thd * sn
        den = big_m + m * sn * sn
        return np.array([xd, (push - m * g * sn * cs) / den, thd,
                         ((big_m + m) * g * sn - cs * push) / (length * den)])

    def reset():
        u = rng.uniform(-1.0, 1.0, 2)
        return np.array([0.0, 0.0, u[0] * fall, u[1] * start_rate]), 0

    state, t = reset()
    h = dt / sub
    steps, total = 0, 0.0
    began = time.perf_counter()
    while time.perf_counter() - began < seconds:
        for _ in range(200):
            force = forces[rng.integers(len(forces))]
            for _ in range(sub):
                k1 = deriv(state, force)
                k2 = deriv(state + 0.5 * h * k1, force)
                k3 = deriv(state + 0.5 * h * k2, force)
                k4 = deriv(state + h * k3, force)
                state = state + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t += 1
            angle = abs(state[2])
            total += -1.0 if angle > fall else (1.0 if angle <= goal else 0.0)
            if angle > fall or t >= max_steps:
                state, t = reset()
            steps += 1
    return steps, time.perf_counter() - began


def updraft_numpy(field, point) -> tuple[float, bool]:
    """Allen's vertical velocity and the sink flag at one point ``(x, y, z)`` (plain NumPy,
    the formulas of :mod:`mgap_jax.envs.updraft`)."""
    centres, wgain, rgain = field["centres"], field["wgain"], field["rgain"]
    d2 = np.sum((centres - point[:2]) ** 2, axis=1)
    i = int(np.argmin(d2))
    r = math.sqrt(d2[i])
    z = point[2]
    zz = z / field["zi"]
    c = np.cbrt(zz)
    wbar = field["w_star"] * c * (1.0 - 1.1 * zz)
    rbar = 0.102 * c * (1.0 - 0.25 * zz) * field["zi"]
    r2 = max(10.0, rbar * rgain[i])
    ratio = 0.0011 * r2 + 0.14 if r2 < 600.0 else 0.8
    r1 = ratio * r2
    wt = wbar * wgain[i]
    wc = 3.0 * wt * (1.0 - ratio) / (1.0 - ratio**3)
    rr = r / r2
    row = int(np.sum(ratio >= np.array([0.195, 0.305, 0.415, 0.525, 0.635, 0.745])))
    k1, k2, k3, k4 = K_TABLE[row, 1:]
    ws = 1.0 / (1.0 + (k1 * abs(rr + k3)) ** k2) + k4 * rr
    ws = max(ws, 0.0) if 0.0 < z < field["zi"] else 0.0
    w1 = (math.pi / 6.0) * math.sin(math.pi * rr) if (r > r1 and rr < 2.0) else 0.0
    swd = 2.5 * (zz - 0.5) if 0.5 < zz <= 0.9 else 0.0
    wd = min(swd * w1, 0.0)
    w2 = ws * wc + wd * wt
    we = 0.0
    if field["sink"]:
        at = len(wgain) * math.pi * rbar**2
        free = field["area"] - at
        we = min(-at * wbar * (1.0 - swd) / free, 0.0) if free > 0 else 0.0
    w = w2 * (1.0 - (we / wc if wc != 0 else 0.0)) + we if r > r1 else w2
    return w, (r >= r2) and ws == 0 and wd == 0


def grid_loop(env, params, seconds: float, rng, features=None) -> tuple[int, float]:
    """A grid environment's step for one environment in Python/NumPy: the move, the refused
    move, the features (the table's, or ``features(cell)`` computed live), the learner's reward
    (gradient, sparse or thermal with the found-goal memory), the reset."""
    shape = np.asarray(params.shape)
    n = len(shape)
    strides = np.cumprod((1,) + tuple(shape[:0:-1]))[::-1]
    lower, spacing = np.asarray(params.lower, np.float64), np.asarray(params.spacing, np.float64)
    g, boundary = float(params.goal_values[0]), float(params.boundary_reward)
    goal_reward, scale = float(params.goal_reward), float(params.sink_scale)
    kind, max_steps, k_memory = env.spec.reward, params.max_steps, params.goal_memory
    if features is None:
        table = params.table
        metric, goal, sink = (np.asarray(table.metric, np.float64), np.asarray(table.goal),
                              np.asarray(table.sink))
        starts = np.asarray(table.starts)[: int(table.n_starts)]

        def features(cell):
            i = int(cell @ strides)
            return metric[i], bool(goal[i]), bool(sink[i])

        def reset():
            cell = np.array(np.unravel_index(starts[rng.integers(len(starts))], shape))
            return cell, features(cell)
    else:
        def reset():
            for _ in range(64):
                cell = rng.integers(0, shape)
                f = features(cell)
                if not f[1]:
                    break
            return cell, f

    memory: list[np.ndarray] = []

    def distance(point):
        if not memory:
            return math.inf
        return min(math.dist(point, q) for q in memory)

    cell, here = reset()
    t, steps, total = 0, 0, 0.0
    began = time.perf_counter()
    while time.perf_counter() - began < seconds:
        for _ in range(50):
            axis, up = divmod(int(rng.integers(2 * n)), 2)
            moved = cell.copy()
            moved[axis] += 2 * up - 1
            hit = not 0 <= moved[axis] < shape[axis]
            there_cell = cell if hit else moved
            there = features(there_cell)
            reached = there[1] and not hit
            if hit:
                r = boundary
            elif kind == "sparse":
                r = goal_reward if reached else 0.0
            elif kind == "thermal" and here[2] and there[2]:
                d_here = distance(lower + cell * spacing)
                r = (scale * (d_here - distance(lower + there_cell * spacing))
                     if math.isfinite(d_here) else 0.0)
            else:
                r = abs(g - here[0]) - abs(g - there[0])
            total += r
            if kind == "thermal" and reached and k_memory:
                q = lower + there_cell * spacing
                if distance(q) > 0:
                    memory.append(q)
                    del memory[:-k_memory]
            t += 1
            cell, here = there_cell, there
            if reached or t >= max_steps:
                (cell, here), t = reset(), 0
            steps += 1
    return steps, time.perf_counter() - began


def numpy_loop(label, env, params):
    """``loop(seconds, rng) -> (steps, seconds)`` for one environment, or None."""
    name = env.name
    if name == "pendulum":
        return lambda s, rng: pendulum_loop(params, s, rng)
    if label.endswith("table") or "table," in label:
        return lambda s, rng: grid_loop(env, params, s, rng)
    if name.startswith("thermal"):
        f = params.physics.field
        field = dict(centres=np.asarray(f.centres, np.float64),
                     wgain=np.asarray(f.wgain, np.float64), rgain=np.asarray(f.rgain, np.float64),
                     w_star=float(f.w_star), zi=float(f.zi), area=float(f.area), sink=f.sink)
        height = float(params.physics.height)
        lower, spacing = np.asarray(params.lower, np.float64), np.asarray(params.spacing)
        g, width = float(params.goal_values[0]), float(params.goal_ranges[0])

        def features(cell):
            point = lower + cell * spacing
            if len(point) == 2:
                point = np.append(point, height)
            w, sink = updraft_numpy(field, point)
            return w, abs(w - g) <= width, sink

        return lambda s, rng: grid_loop(env, params, s, rng, features)
    if name == "airfoil":
        ph = params.physics
        fixed = dict(thickness=float(ph.thickness), camber=float(ph.camber),
                     location=float(ph.location), alpha=float(ph.alpha))
        lower, spacing = np.asarray(params.lower, np.float64), np.asarray(params.spacing)
        values, ranges = np.asarray(params.goal_values), np.asarray(params.goal_ranges)

        def features(cell):
            point = lower + cell * spacing
            p = {**fixed, **dict(zip(ph.states, point, strict=True))}
            c = solve_numpy(nodes_numpy(p["thickness"], p["camber"], p["location"], ph.n_panels),
                            p["alpha"], influence_single_atan2)
            ok = True
            for (coef, kind), v, w in zip(env.conditions, values, ranges, strict=True):
                ok &= (abs(c[coef] - v) <= w if kind == "band" else
                       (c[coef] >= v if kind == "at_least" else c[coef] <= v))
            return c[env.metric], bool(ok), False

        return lambda s, rng: grid_loop(env, params, s, rng, features)
    return None  # the wing: no NumPy panel method


# --------------------------------------------------------------------------- the run




def measure(label, case, repetitions: int, seconds: float, quick: bool) -> dict:
    name, overrides, target, steps, batch, sharded = case
    if quick:
        steps = max(1, steps // 5)
    made = time.perf_counter()
    env, params = make(name, **overrides)
    made = time.perf_counter() - made
    run, inputs = jax_block(env, params, steps, batch, sharded)
    first = time_jax(run, inputs)
    loop = numpy_loop(label, env, params)
    rng = np.random.default_rng(0)
    rates, base_rates, base_steps = [], [], []
    for _ in range(repetitions):
        rates.append(batch * steps / time_jax(run, inputs))
        if loop is not None:
            n, s = loop(seconds, rng)
            base_rates.append(n / s)
            base_steps.append(n)
    rate = statistics.median(rates)
    base = statistics.median(base_rates) if base_rates else None
    out = dict(
        environment=name, overrides=overrides, grid_shape=list(getattr(params, "shape", ())),
        batch=batch, steps_per_block=steps, sharded_over_devices=sharded,
        make_seconds=made, first_call_seconds=first, steps_per_second_all=rates,
        steps_per_second=rate,
        numpy=None if base is None else dict(steps_per_second_all=base_rates,
                                             steps_per_second=base, steps=base_steps,
                                             seconds_per_repetition=seconds),
        ratio=None if base is None else rate / base,
        target_steps_per_second=target,
        passed=None if target is None else bool(rate >= target))
    ratio = "" if base is None else f", numpy {base:,.0f}/s, ratio {rate / base:,.0f}"
    verdict = ("" if target is None else
               f", target {target:,.0f}: {'pass' if out['passed'] else 'FAIL'}")
    print(f"{label}: {rate:,.0f} steps/s{ratio}{verdict}", file=sys.stderr)
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter blocks and loops")
    parser.add_argument("--repetitions", type=int, default=None)
    parser.add_argument("--only", action="append", default=None,
                        help="a case label to run (repeatable; default all)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--devices", type=int, default=None,
                        help="CPU devices (default: one per core; read before JAX starts)")
    args = parser.parse_args(argv)
    repetitions = args.repetitions or (2 if args.quick else 3)
    seconds = 1.0 if args.quick else 3.0
    began = time.perf_counter()
    load_before = os.getloadavg()
    cases = {**CASES, **VARIANTS}
    if args.only:
        cases = {k: v for k, v in cases.items() if k in args.only}
    results = {label: measure(label, case, repetitions, seconds, args.quick)
               for label, case in cases.items()}
    report = {
        "benchmark": "envs",
        "description": __doc__.splitlines()[0],
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "quick": args.quick,
        "repetitions": repetitions,
        "batch": BATCH,
        "devices": [str(d) for d in jax.local_devices()],
        "machine": machine(),
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "jax_version": jax.__version__,
        "numpy_version": np.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "seconds": time.perf_counter() - began,
        "environments": {k: v for k, v in results.items() if k in CASES},
        "variants": {k: v for k, v in results.items() if k in VARIANTS},
        "passed": all(v["passed"] is not False for k, v in results.items() if k in CASES),
    }
    write_json_atomically(args.output, report)
    print(f"wrote {args.output}", file=sys.stderr)
    return report


if __name__ == "__main__":
    main()
