"""Environment steps per second of the compiled Q-learning block (mgap_jax.core.qlearning).

Usage: ``python benchmarks/qlearning_throughput.py [--quick]``; writes
``benchmarks/results/qlearning.json`` (atomically) and prints a short table.

Setup: a 401 x 251 grid (spacing 1 over [0, 400] x [0, 250]) with the gradient reward on a smooth
metric, ``0.5 (cos(2 pi x / 25) + cos(2 pi y / 25))``, whose goal ``metric >= 0.8`` is a lattice
of small disks; a purely random walk (epsilon = 1, the dissertation's "constant random" schedule)
then takes about 320 steps to reach one, so episodes mostly end at a goal rather than at the step
limit ``4 * sum(shape)``. ``alpha = 0.01``, ``gamma = 0.7``.

Measured, compilation excluded (each configuration is warmed up once with a target of one
episode), as the median of several repetitions of identical work:

* ``single``: one run (B = 1, R = 1) through ``learn_batch``, exact sequential semantics;
* ``batch``: 64 seeds (B = 64, R = 1) through ``learn_runs``, the runs split over the local
  devices (on a CPU one device per core: the script sets
  ``--xla_force_host_platform_device_count`` to the core count unless ``XLA_FLAGS`` already
  sets it; ``--devices 1`` keeps one);
* ``baseline``: a straightforward sequential NumPy/Python loop of the same update (NumPy arrays
  for Q, random numbers drawn in blocks with NumPy), timed for about 5 s. Before timing, it is
  checked against ``run_steps`` on the same random numbers.

The single run and the baseline are timed in alternating rounds (``ROUNDS``; each a share of the
single run's repetitions, then a share of the baseline's seconds), so that a change of the
shared machine's load reaches both sides of the ratio; ``ratio_per_round`` pairs each round's
median single-run rate with the baseline's rate in the same round.

Steps are counted with the ``steps`` field of ``GridState`` (steps a block runs after an item
has met its target are executed but not counted). Two further single-run configurations are
timed briefly under ``variants``: an annealed epsilon schedule and the thermal reward.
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

force_cpu_devices()  # before JAX starts: one CPU device per core, so that the batch can
# use every core

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mgap_jax.atomic import write_json_atomically  # noqa: E402
from mgap_jax.core import qlearning as ql  # noqa: E402
from mgap_jax.core.grids import Grid  # noqa: E402
from mgap_jax.core.learning import make_hyper  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "qlearning.json"

UPPER = (400.0, 250.0)
PERIOD = 25.0
GOAL_AT = 0.8
ALPHA, GAMMA = 0.01, 0.7
BOUNDARY_REWARD = -0.01
BATCH = 64
ROUNDS = 5  # alternating rounds of the single run and the baseline
F = np.float32


# --------------------------------------------------------------------------- the problem


def make_problem():
    grid = Grid.make([0.0, 0.0], UPPER, [1.0, 1.0])
    xy = grid.vertices()
    metric = 0.5 * (np.cos(2 * np.pi * xy[:, 0] / PERIOD) + np.cos(2 * np.pi * xy[:, 1] / PERIOD))
    metric = metric.astype(F)
    goal = metric >= GOAL_AT
    sink = metric <= -0.5  # only read by the thermal variant
    starts = np.flatnonzero(~goal)
    return dict(grid=grid, metric=metric, goal=goal, sink=sink, coords=xy.astype(F),
                starts=starts, shape=grid.shape, strides=grid.strides,
                max_steps=4 * sum(grid.shape))


def region_tables(problem) -> ql.RegionTables:
    """The tables of the one region, leading axis R = 1."""
    v = problem["grid"].size
    starts = np.zeros(v, np.int32)
    starts[: problem["starts"].size] = problem["starts"]
    tables = ql.RegionTables(
        metric=jnp.asarray(problem["metric"]),
        goal=jnp.asarray(problem["goal"]),
        sink=jnp.asarray(problem["sink"]),
        coords=jnp.asarray(problem["coords"]),
        starts=jnp.asarray(starts),
        n_starts=jnp.int32(problem["starts"].size),
        shape=jnp.asarray(np.array(problem["shape"], np.int32)),
        strides=jnp.asarray(np.array(problem["strides"], np.int32)),
    )
    return tables


def learn_params(problem, epsilon_start=1.0, epsilon_end=1.0) -> ql.GridParams:
    return ql.GridParams(
        hyper=make_hyper(ALPHA, GAMMA, epsilon_start, epsilon_end, dtype=jnp.float32),
        goal_value=jnp.float32(1.0),
        boundary_reward=jnp.float32(BOUNDARY_REWARD),
        goal_reward=jnp.float32(1.0),
        sink_scale=jnp.float32(1.0),
        max_steps=jnp.int32(problem["max_steps"]),
    )


def batched(tree, *lead):
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, lead + jnp.shape(a)), tree)


def fresh_states(problem, batch):
    state = ql.init_state(problem["grid"].size, 2 * problem["grid"].ndim)
    # a real copy per item (the state is donated to learn_batch)
    state = jax.tree_util.tree_map(lambda a: jnp.array(jnp.broadcast_to(a, (batch, 1) + a.shape)),
                                   state)
    return jax.block_until_ready(state)


# --------------------------------------------------------------------------- compiled block


def learn_batch_timer(spec, problem, params, batch, target, seed=0):
    """A function that runs ``repetitions`` identical calls of learn_runs (compiled first) and
    appends their seconds and counted steps to a timing dict."""
    tables = batched(region_tables(problem), 1)
    params = batched(params, batch, 1)
    keys = jax.random.split(jax.random.key(seed), batch).reshape(batch, 1)
    warm = ql.learn_runs(spec, tables, params, fresh_states(problem, batch), keys,
                         jnp.ones((batch, 1), jnp.int32))  # compiles
    jax.block_until_ready(warm)
    targets = jnp.full((batch, 1), target, jnp.int32)
    timing = dict(seconds=[], steps=[], episodes=[])

    def run(repetitions):
        for _ in range(repetitions):
            state = fresh_states(problem, batch)
            start = time.perf_counter()
            out = jax.block_until_ready(ql.learn_runs(spec, tables, params, state, keys,
                                                      targets))
            timing["seconds"].append(time.perf_counter() - start)
            timing["steps"].append(int(np.asarray(out.steps, np.int64).sum()))
            timing["episodes"].append(int(np.asarray(out.episodes, np.int64).sum()))
        return timing

    return run


def time_learn_batch(spec, problem, params, batch, target, repetitions, seed=0):
    """Seconds and counted steps of ``repetitions`` identical calls of learn_runs."""
    return learn_batch_timer(spec, problem, params, batch, target, seed)(repetitions)


def time_run_steps(spec, problem, params, n_steps, repetitions):
    """Seconds of run_steps over ``n_steps`` given uniforms (a single run, no target, so
    every step is counted)."""
    run = jax.jit(ql.run_steps, static_argnums=0)
    tables = region_tables(problem)
    key = jax.random.key(1)
    uniforms = ql.chunk_uniforms(key, 0, n_steps)
    start_uniforms = ql.start_uniforms(key, n_steps)
    state = ql.init_state(problem["grid"].size, 4)
    never = jnp.int32(2**30)
    jax.block_until_ready(run(spec, tables, params, state, uniforms, start_uniforms, never))
    seconds = []
    for _ in range(repetitions):
        start = time.perf_counter()
        out = jax.block_until_ready(run(spec, tables, params, state, uniforms, start_uniforms,
                                        never))
        seconds.append(time.perf_counter() - start)
    assert int(out.steps) == n_steps
    return dict(seconds=seconds, steps=[n_steps] * repetitions)


# --------------------------------------------------------------------------- NumPy baseline


def numpy_steps(problem, q, visits, carry, uniforms, start_uniforms, epsilon=1.0):
    """The same update loop, sequential Python over NumPy arrays (gradient reward).

    ``carry`` is ``[position, step, episodes]`` (updated in place); the k-th episode begun in
    this call starts from ``starts[floor(start_uniforms[k] * n_starts)]``.
    """
    metric, goal, starts = problem["metric"], problem["goal"], problem["starts"]
    shape, strides = problem["shape"], problem["strides"]
    max_steps = problem["max_steps"]
    n_starts, n_actions = starts.size, 2 * len(shape)
    alpha, gamma, goal_value, epsilon = F(ALPHA), F(GAMMA), F(1.0), F(epsilon)
    boundary = F(BOUNDARY_REWARD)
    position, step, episodes = carry
    begun = 0
    for u in uniforms:
        if position < 0:
            position = int(starts[min(int(start_uniforms[begun] * F(n_starts)), n_starts - 1)])
            begun += 1
        if u < epsilon:
            action = min(int(u / epsilon * F(n_actions)), n_actions - 1)
        else:
            action = int(np.argmax(q[position]))
        axis = action // 2
        direction = 1 if action % 2 else -1
        coordinate = (position // strides[axis]) % shape[axis] + direction
        hit = coordinate < 0 or coordinate >= shape[axis]
        following = position if hit else position + direction * strides[axis]
        done = (not hit) and bool(goal[following])
        if hit:
            r = boundary
        else:
            r = abs(goal_value - metric[position]) - abs(goal_value - metric[following])
        value = r if done else r + gamma * q[following].max()
        q[position, action] += alpha * (value - q[position, action])
        visits[position] += 1
        step += 1
        if done or step >= max_steps:
            episodes += 1
            position, step = -1, 0
        else:
            position = following
    carry[:] = [position, step, episodes]


def check_baseline(problem, n_steps):
    """The baseline against run_steps on the same random numbers."""
    key = jax.random.key(2)
    uniforms = ql.chunk_uniforms(key, 0, n_steps)
    start_uniforms = ql.start_uniforms(key, n_steps)
    spec = ql.GridSpec(reward="gradient")
    v = problem["grid"].size
    out = jax.jit(ql.run_steps, static_argnums=0)(
        spec, region_tables(problem), learn_params(problem), ql.init_state(v, 4), uniforms,
        start_uniforms, jnp.int32(2**30))
    q, visits, carry = np.zeros((v, 4), F), np.zeros(v, np.int64), [-1, 0, 0]
    numpy_steps(problem, q, visits, carry, np.asarray(uniforms), np.asarray(start_uniforms))
    return dict(
        steps=n_steps,
        visits_equal=bool(np.array_equal(visits, np.asarray(out.visits))),
        counters_equal=carry == [int(out.position), int(out.step), int(out.episodes)],
        q_max_abs_difference=float(np.max(np.abs(q - np.asarray(out.q)))),
    )


def baseline_timer(problem, block=20_000, seed=0):
    """A function that runs the NumPy baseline in blocks of ``block`` steps for at least the
    given seconds, continuing the same learning run from call to call, and appends the blocks'
    seconds and steps to a timing dict."""
    rng = np.random.default_rng(seed)
    v = problem["grid"].size
    q, visits, carry = np.zeros((v, 4), F), np.zeros(v, np.int64), [-1, 0, 0]
    timing = dict(seconds=[], steps=[], episodes=0)

    def run(seconds_wanted):
        spent = 0.0
        while spent < seconds_wanted:
            start = time.perf_counter()
            uniforms = rng.random(block, dtype=F)
            start_uniforms = rng.random(block, dtype=F)  # at most one episode a step
            numpy_steps(problem, q, visits, carry, uniforms, start_uniforms)
            elapsed = time.perf_counter() - start
            spent += elapsed
            timing["seconds"].append(elapsed)
            timing["steps"].append(block)
        timing["episodes"] = carry[2]
        return timing

    return run


def time_baseline(problem, seconds_wanted, block=20_000, seed=0):
    return baseline_timer(problem, block, seed)(seconds_wanted)


# --------------------------------------------------------------------------- report


def rate(timing):
    """Median over repetitions of steps / seconds."""
    return statistics.median(s / t for s, t in zip(timing["steps"], timing["seconds"],
                                                   strict=True))




def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller targets (under 30 s)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--devices", type=int, default=None,
                        help="CPU devices for the batch (default: one per core; read before "
                        "JAX starts)")
    args = parser.parse_args(argv)

    if args.quick:
        episodes, reps_single, reps_batch = 100, 5, 3
        baseline_seconds, check_steps, variant_steps, thermal_steps = 1.5, 5_000, 20_000, 300
    else:
        episodes, reps_single, reps_batch = 1500, 11, 5
        baseline_seconds, check_steps, variant_steps, thermal_steps = 5.0, 20_000, 100_000, 1500
    began = time.perf_counter()
    load_before = os.getloadavg()
    problem = make_problem()
    print(f"grid {problem['shape']}, {problem['starts'].size} start vertices, "
          f"{int(problem['goal'].sum())} goal vertices, max_steps {problem['max_steps']}",
          file=sys.stderr)

    params = learn_params(problem)
    spec = ql.GridSpec(reward="gradient", block_episodes=episodes)
    check = check_baseline(problem, check_steps)
    # The single run and the baseline are timed in alternating rounds, so that the shared
    # machine's changing load reaches both sides of the ratio alike (ratio_per_round).
    run_single = learn_batch_timer(spec, problem, params, 1, episodes)
    run_baseline = baseline_timer(problem)
    per_round = []
    for r in range(ROUNDS):
        first_single, first_base = len(run_single(0)["seconds"]), len(run_baseline(0)["seconds"])
        single = run_single(reps_single // ROUNDS + (r < reps_single % ROUNDS))
        baseline = run_baseline(baseline_seconds / ROUNDS)
        part = {key: single[key][first_single:] for key in ("seconds", "steps")}
        base_steps = sum(baseline["steps"][first_base:])
        per_round.append(rate(part) / (base_steps / sum(baseline["seconds"][first_base:])))
    batch = time_learn_batch(spec, problem, params, BATCH, episodes, reps_batch)

    # Variants, single run through run_steps on a fixed number of steps: constant epsilon
    # (control), epsilon annealed from 1 to 0.1 over 50 episodes, and the thermal reward.
    variant_reps = 3
    constant = time_run_steps(ql.GridSpec(reward="gradient"), problem, params, variant_steps,
                              variant_reps)
    annealed = time_run_steps(ql.GridSpec(reward="gradient", epsilon_episodes=50), problem,
                              learn_params(problem, epsilon_end=0.1), variant_steps,
                              variant_reps)
    thermal = time_run_steps(ql.GridSpec(reward="thermal"), problem, params, thermal_steps,
                             variant_reps)

    single_rate, batch_rate = rate(single), rate(batch)
    baseline_rate = sum(baseline["steps"]) / sum(baseline["seconds"])
    devices = jax.devices()
    result = {
        "steps_per_second_single": single_rate,
        "steps_per_second_batch": batch_rate,
        "steps_per_second_baseline": baseline_rate,
        "ratio_single_vs_baseline": single_rate / baseline_rate,
        "ratio_batch_vs_single": batch_rate / single_rate,
        "ratio_per_round": per_round,
        "ratio_median_of_rounds": statistics.median(per_round),
        "grid": list(problem["shape"]),
        "batch": BATCH,
        "repetitions": {"single": reps_single, "batch": reps_batch,
                        "baseline_blocks": len(baseline["seconds"]), "rounds": ROUNDS},
        "timings": {
            "single": single,
            "batch": batch,
            "baseline": baseline,
        },
        "setup": {
            "reward": "gradient",
            "metric": f"0.5 * (cos(2 pi x / {PERIOD:g}) + cos(2 pi y / {PERIOD:g}))",
            "goal": f"metric >= {GOAL_AT:g} (goal_value 1.0)",
            "goal_vertices": int(problem["goal"].sum()),
            "epsilon": 1.0,
            "alpha": ALPHA,
            "gamma": GAMMA,
            "boundary_reward": BOUNDARY_REWARD,
            "max_steps": problem["max_steps"],
            "chunk": spec.chunk,
            "block_episodes": spec.block_episodes,
            "episodes_per_run": episodes,
            "mean_steps_per_episode": sum(single["steps"]) / sum(single["episodes"]),
        },
        "baseline_check": check,
        "variants": {
            "note": "single run (run_steps, jitted) over a fixed number of given uniforms; "
                    f"steps/s, median of {variant_reps}",
            "gradient_constant_epsilon": {"steps_per_second": rate(constant),
                                          "timings": constant},
            "gradient_annealed_epsilon": {"steps_per_second": rate(annealed),
                                          "epsilon": "1 -> 0.1 over 50 episodes",
                                          "timings": annealed},
            "thermal_constant_epsilon": {"steps_per_second": rate(thermal), "timings": thermal},
        },
        "single_device": jax.device_count() == 1,
        "machine": machine(),
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "jax_version": jax.__version__,
        "devices": [str(d) for d in devices],
        "device_count": jax.device_count(),
        "quick": args.quick,
        "wall_seconds": time.perf_counter() - began,
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if result["single_device"]:
        result["single_device_note"] = (
            "jax.device_count() == 1: the batch runs its items one after another on one device "
            "(lax.map); with one device per core (the default of this script) learn_runs "
            "splits the runs over the cores.")
    write_json_atomically(args.output, result)

    rows = [
        ("compiled, single run (B=1)", single_rate, single_rate / baseline_rate),
        (f"compiled, batch (B={BATCH})", batch_rate, batch_rate / baseline_rate),
        ("NumPy/Python baseline", baseline_rate, 1.0),
        ("variant: run_steps, constant epsilon", rate(constant), rate(constant) / baseline_rate),
        ("variant: run_steps, annealed epsilon", rate(annealed), rate(annealed) / baseline_rate),
        ("variant: run_steps, thermal reward", rate(thermal), rate(thermal) / baseline_rate),
    ]
    print(f"\nQ-learning throughput, grid {problem['shape'][0]} x {problem['shape'][1]}, "
          f"{result['devices']}{' (single device)' if result['single_device'] else ''}")
    print(f"{'configuration':40s} {'steps/s':>14s} {'x baseline':>11s}")
    for name, value, ratio in rows:
        print(f"{name:40s} {value:14,.0f} {ratio:11.1f}")
    print(f"batch / single: {result['ratio_batch_vs_single']:.2f}; "
          f"mean steps/episode {result['setup']['mean_steps_per_episode']:.0f}; "
          f"baseline check: visits equal {check['visits_equal']}, "
          f"max |dQ| {check['q_max_abs_difference']:.1e}; "
          f"{result['wall_seconds']:.0f} s; wrote {args.output}")
    if not (check["visits_equal"] and check["counters_equal"]
            and math.isfinite(check["q_max_abs_difference"])
            and check["q_max_abs_difference"] < 1e-5):
        print("WARNING: the NumPy baseline disagrees with run_steps", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
