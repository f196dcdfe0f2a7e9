"""Learning steps per second of quantized Q-learning on the inverted pendulum
(mgap_jax.core.quantized).

Usage: ``python benchmarks/pendulum.py [--quick]``; writes ``benchmarks/results/pendulum.json``
(atomically) and prints a short table.

Workload: level 1 of the pendulum (Ch. VII.C: +-15 N, quantization 1 deg and 1 deg/s, goal band 1
of Table XII, outer region ``|theta| <= 12`` deg), Table VIII's ``alpha = 0.01``, ``gamma = 0.7``,
``dt = 0.05`` s with two RK4 sub-steps, 1000-decision episodes, epsilon annealed linearly from 1 to
0 over the first 80 % of the episodes (the package's schedule, shortened with the budget). A
"step" is one decision: an RK4 integration over 0.05 s plus the Q-learning update.

* ``batch``: 64 seeds in one compiled call of
  :func:`mgap_jax.core.quantized.learn_quantized_level`, compilation excluded (warmed up once),
  the median over repetitions of steps / seconds;
* ``baseline``: the same learning written as a sequential NumPy/Python loop (Python floats for
  the physics, a NumPy array for Q, random numbers drawn in blocks with NumPy), one seed, one step
  at a time, timed for a few seconds. Before timing, it is checked against
  :func:`mgap_jax.core.quantized.run_steps` on the same random numbers in float64: visits and
  episode
  lengths must be equal and the action values agree to round-off.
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

import jax
import jax.numpy as jnp
import numpy as np

from mgap_jax import float64
from mgap_jax.core import quantized
from mgap_jax.envs import pendulum

sys.path.insert(0, str(Path(__file__).resolve().parent))
from qlearning_throughput import machine  # noqa: E402

from mgap_jax.atomic import write_json_atomically  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "pendulum.json"
BATCH = 64
LEVEL = 0


def settings_for(episodes: int) -> quantized.QuantizedSettings:
    return quantized.QuantizedSettings(episodes=episodes, epsilon_episodes=int(0.8 * episodes))


# --------------------------------------------------------------------------- compiled learner


def time_batch(problem, settings, batch, repetitions):
    keys = quantized.run_keys(range(batch))
    quantized.learn_quantized_level(problem, LEVEL, keys, settings)  # compiles
    seconds, steps = [], []
    for _ in range(repetitions):
        start = time.perf_counter()
        out = quantized.learn_quantized_level(problem, LEVEL, keys, settings)
        seconds.append(time.perf_counter() - start)
        steps.append(int(out.steps.astype(np.int64).sum()))
    return dict(
        seconds=seconds, steps=steps, mean_episode_length=float(np.mean(out.episode_lengths))
    )


# ----------------------------------------------------------------------------- NumPy baseline


class Baseline:
    """Level 1 of the pendulum, sequential, in Python floats and a NumPy Q table."""

    def __init__(self, config: pendulum.PendulumConfig, settings: quantized.QuantizedSettings,
                 grid):
        self.c = config
        self.s = settings
        self.forces = config.actions[LEVEL]
        self.h = grid.spacing
        self.lower = grid.lower
        self.shape = grid.shape
        self.slope, self.width = config.bands[LEVEL]
        self.q = np.zeros((self.shape[0] * self.shape[1], len(self.forces)))
        self.visits = np.zeros(self.q.shape[0], np.int64)
        self.state = None
        self.step = self.episode = 0
        self.lengths = []

    def derivatives(self, x_dot, theta, theta_dot, force):
        c = self.c
        sin, cos = math.sin(theta), math.cos(theta)
        push = force + c.pole_mass * c.length * theta_dot * theta_dot * sin
        den = c.cart_mass + c.pole_mass * sin * sin
        x_dd = (push - c.pole_mass * c.gravity * sin * cos) / den
        theta_dd = ((c.cart_mass + c.pole_mass) * c.gravity * sin - cos * push) / (c.length * den)
        return x_dot, x_dd, theta_dot, theta_dd

    def rk4(self, state, force):
        h = self.c.dt / self.c.substeps
        for _ in range(self.c.substeps):
            k1 = self.derivatives(state[1], state[2], state[3], force)
            s2 = [v + 0.5 * h * k for v, k in zip(state, k1, strict=True)]
            k2 = self.derivatives(s2[1], s2[2], s2[3], force)
            s3 = [v + 0.5 * h * k for v, k in zip(state, k2, strict=True)]
            k3 = self.derivatives(s3[1], s3[2], s3[3], force)
            s4 = [v + h * k for v, k in zip(state, k3, strict=True)]
            k4 = self.derivatives(s4[1], s4[2], s4[3], force)
            state = [
                v + h / 6.0 * (a + 2.0 * b + 2.0 * cc + d)
                for v, a, b, cc, d in zip(state, k1, k2, k3, k4, strict=True)
            ]
        return state

    def vertex(self, theta, theta_dot):
        i = min(max(int(np.rint((theta - self.lower[0]) / self.h[0])), 0), self.shape[0] - 1)
        k = min(max(int(np.rint((theta_dot - self.lower[1]) / self.h[1])), 0), self.shape[1] - 1)
        return i * self.shape[1] + k

    def epsilon(self):
        s = self.s
        fraction = min(self.episode / s.epsilon_episodes, 1.0) if s.epsilon_episodes else 1.0
        return s.epsilon_start + (s.epsilon_end - s.epsilon_start) * fraction

    def run(self, uniforms, starts):
        c, s, q = self.c, self.s, self.q
        for u, (u0, u1) in zip(uniforms, starts, strict=True):
            if self.episode >= s.episodes:
                return
            if self.step == 0:
                theta = -c.fall_angle + 2 * c.fall_angle * u0
                theta_dot = -c.start_theta_dot + 2 * c.start_theta_dot * u1
                self.state = [0.0, 0.0, math.radians(theta), math.radians(theta_dot)]
            here = self.vertex(math.degrees(self.state[2]), math.degrees(self.state[3]))
            epsilon = self.epsilon()
            if u < epsilon:
                action = min(int(u / epsilon * len(self.forces)), len(self.forces) - 1)
            else:
                action = int(np.argmax(q[here]))
            self.state = self.rk4(self.state, self.forces[action])
            theta, theta_dot = math.degrees(self.state[2]), math.degrees(self.state[3])
            inside = abs(theta) <= c.fall_angle
            if not inside:
                reward = -1.0
            elif abs(theta_dot + self.slope * theta) <= self.width:
                reward = 1.0
            else:
                reward = 0.0
            target = reward + (s.gamma * q[self.vertex(theta, theta_dot)].max() if inside else 0.0)
            q[here, action] += s.alpha * (target - q[here, action])
            self.visits[here] += 1
            self.step += 1
            if not inside or self.step >= c.max_steps:
                self.lengths.append(self.step)
                self.step = 0
                self.episode += 1


def check_baseline(config, settings, n_steps):
    """The baseline against run_steps on the same random numbers, in float64."""
    with float64():
        problem = pendulum.problem(config)
        rng = np.random.default_rng(7)
        uniforms, starts = rng.random(n_steps), rng.random((n_steps, 2))
        learner = quantized.init_state(problem, LEVEL, settings.episodes)
        out = quantized.run_steps(
            problem,
            LEVEL,
            settings,
            settings.hyper(),
            learner,
            jnp.asarray(uniforms),
            jnp.asarray(starts),
        )
        baseline = Baseline(config, settings, problem.grids[LEVEL])
        baseline.run(uniforms, starts)
        lengths = np.asarray(out.lengths)[: int(out.episodes)].tolist()
        return dict(
            steps=n_steps,
            episodes=len(baseline.lengths),
            visits_equal=bool(np.array_equal(baseline.visits, np.asarray(out.visits))),
            lengths_equal=lengths == baseline.lengths,
            q_max_abs_difference=float(np.max(np.abs(baseline.q - np.asarray(out.q)))),
        )


def time_baseline(config, settings, grid, seconds_wanted, block=2000, seed=0):
    rng = np.random.default_rng(seed)
    baseline = Baseline(config, settings, grid)
    seconds, steps = [], []
    while sum(seconds) < seconds_wanted and baseline.episode < settings.episodes:
        uniforms, starts = rng.random(block), rng.random((block, 2))
        done_before = int(baseline.visits.sum())
        start = time.perf_counter()
        baseline.run(uniforms, starts)
        seconds.append(time.perf_counter() - start)
        steps.append(int(baseline.visits.sum()) - done_before)
    return dict(
        seconds=seconds,
        steps=steps,
        episodes=baseline.episode,
        mean_episode_length=float(np.mean(baseline.lengths)) if baseline.lengths else 0,
    )


# ------------------------------------------------------------------------------------- report


def rate(timing):
    return statistics.median(s / t for s, t in zip(timing["steps"], timing["seconds"], strict=True))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smaller workload (under 30 s)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.quick:
        episodes, repetitions, baseline_seconds, check_steps = 150, 3, 2.0, 1500
    else:
        episodes, repetitions, baseline_seconds, check_steps = 1000, 5, 8.0, 5000
    began = time.perf_counter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    load_before = os.getloadavg()
    config = pendulum.PendulumConfig()
    problem = pendulum.problem(config)
    settings = settings_for(episodes)

    batch = time_batch(problem, settings, BATCH, repetitions)
    check = check_baseline(config, settings, check_steps)
    # The baseline learns with the same schedule; its early episodes (mostly random, short)
    # and its later ones (long) cost the same per step, so a few seconds of it are timed.
    baseline = time_baseline(config, settings, problem.grids[LEVEL], baseline_seconds)
    batch_rate = rate(batch)
    baseline_rate = sum(baseline["steps"]) / sum(baseline["seconds"])
    result = {
        "steps_per_second_batch": batch_rate,
        "baseline_steps_per_second": baseline_rate,
        "ratio": batch_rate / baseline_rate,
        "target_ratio": 50,
        "workload": {
            "problem": "pendulum level 1 (+-15 N, 1 deg x 1 deg/s, goal band 1 of Table XII)",
            "grid": list(problem.grids[LEVEL].shape),
            "batch": BATCH,
            "episodes_per_run": episodes,
            "alpha": settings.alpha,
            "gamma": settings.gamma,
            "epsilon": f"{settings.epsilon_start:g} -> {settings.epsilon_end:g} linearly over "
            f"{settings.epsilon_episodes} episodes",
            "dt": config.dt,
            "rk4_substeps": config.substeps,
            "max_steps": config.max_steps,
            "block_steps": settings.block_steps,
            "mean_episode_length_batch": batch["mean_episode_length"],
            "step": "one decision: RK4 over dt and the Q-learning update at the nearest vertex",
        },
        "repetitions": repetitions,
        "timings": {"batch": batch, "baseline": baseline},
        "baseline_check": check,
        "machine": machine(),
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "jax_version": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
        "quick": args.quick,
        "started": started,
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "wall_seconds": time.perf_counter() - began,
    }
    write_json_atomically(args.output, result)
    print(f"\npendulum quantized Q-learning, level 1, {result['devices']}")
    print(f"{'configuration':36s} {'steps/s':>14s} {'x baseline':>11s}")
    print(
        f"{f'compiled, batch of {BATCH} seeds':36s} {batch_rate:14,.0f} "
        f"{batch_rate / baseline_rate:11.1f}"
    )
    print(f"{'NumPy/Python baseline, one seed':36s} {baseline_rate:14,.0f} {1.0:11.1f}")
    print(
        f"baseline check: visits equal {check['visits_equal']}, lengths equal "
        f"{check['lengths_equal']}, max |dQ| {check['q_max_abs_difference']:.1e}; "
        f"{result['wall_seconds']:.0f} s; wrote {args.output}"
    )
    if not (
        check["visits_equal"] and check["lengths_equal"] and check["q_max_abs_difference"] < 1e-9
    ):
        print("WARNING: the NumPy baseline disagrees with run_steps", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
