"""Acceptance of the inverted pendulum (issue 5): the median controllers of 8 seeds.

Usage: ``python benchmarks/pendulum_acceptance.py [--seeds 8] [--episodes 5000] [--figures DIR]
[--save DIR] [--quick]``; writes ``benchmarks/results/pendulum_acceptance.json`` (atomically).

Both cases of Ch. VII.C learn for a batch of seeds in one compiled call per level, with Table
VIII's ``alpha = 0.01``, ``gamma = 0.7``, ``dt = 0.05`` s and 50 s episodes, ``episodes`` per level
and the package's exploration schedule (epsilon from 1 to 0 over the first 80 % of a level's
episodes, :class:`mgap_jax.core.quantized.QuantizedSettings`):

* Case 1, ``pendulum-q``: Q-learning on one level, +-15 N, 1 deg x 1 deg/s, goal
  ``|theta| <= 2`` deg;
* Case 2, ``pendulum``: AAG with the three levels of Tables XI and XII.

Each run's greedy controller is simulated from Table IX (``x = 0``, ``x_d = 0``,
``theta = 0.5`` deg, ``theta_d = 0``) for 10 s and 300 s. The criteria (on the medians over the
seeds): the AAG controller keeps the pendulum up for the full 300 s and holds ``|theta| <= 0.5``
deg after 5 s; the Case-1 controller keeps it up within ``|theta| <= 2`` deg.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import jax
import numpy as np

from mgap_jax.core import quantized
from mgap_jax.envs import pendulum
from mgap_jax.report import plots_dynamic

sys.path.insert(0, str(Path(__file__).resolve().parent))
from qlearning_throughput import machine  # noqa: E402

from mgap_jax.atomic import write_json_atomically  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "pendulum_acceptance.json"
SECONDS = (10.0, 300.0)


def finite(values) -> list:
    """JSON-ready: infinities and NaN as None."""
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values, np.float64)]


def median(values) -> float | None:
    value = float(np.median(np.asarray(values, np.float64)))
    return value if math.isfinite(value) else None


def evaluate(problem, result) -> dict:
    out = {}
    for seconds in SECONDS:
        trajectory = quantized.simulate(problem, result, pendulum.table_ix_state(), seconds)
        theta_all = quantized.max_abs_after(trajectory, "theta", 0.0)
        theta = quantized.max_abs_after(trajectory, "theta", 5.0)
        rate = quantized.max_abs_after(trajectory, "theta_dot", 5.0)
        levels = trajectory.level[~np.isnan(trajectory.action)]
        out[f"{seconds:g}s"] = {
            "fell": trajectory.fell.tolist(),
            "fall_time": finite(trajectory.fall_time),
            "max_abs_theta_deg": finite(theta_all),
            "max_abs_theta_deg_after_5s": finite(theta),
            "max_abs_theta_dot_deg_after_5s": finite(rate),
            "median_fell": bool(np.median(trajectory.fell.astype(float)) > 0.5),
            "runs_fell": int(trajectory.fell.sum()),
            "median_max_abs_theta_deg": median(theta_all),
            "median_max_abs_theta_deg_after_5s": median(theta),
            "median_max_abs_theta_dot_deg_after_5s": median(rate),
            "decisions_per_level": np.bincount(levels, minlength=len(problem.levels) + 1)[
                1:
            ].tolist(),
        }
        out[f"{seconds:g}s"]["_trajectory"] = trajectory
    return out


def run_case(name: str, seeds, settings, figures: Path | None, save: Path | None) -> dict:
    problem = pendulum.build({"name": name})
    began = time.perf_counter()
    result = quantized.learn(problem, seeds, settings)
    learn_seconds = time.perf_counter() - began
    evaluation = evaluate(problem, result)
    order = np.argsort(
        np.nan_to_num(
            np.asarray(evaluation["300s"]["max_abs_theta_deg_after_5s"], np.float64), nan=np.inf
        )
    )
    median_run = int(order[len(order) // 2])
    if save is not None:
        result.save(save / f"{name}.npz")
    if figures is not None:
        config = pendulum.config_from({"name": name})
        for seconds in SECONDS:
            plots_dynamic.trajectory_figures(
                figures,
                evaluation[f"{seconds:g}s"]["_trajectory"],
                run=median_run,
                bands=config.bands,
                goal_angle=None if config.bands else config.goal_angle,
                prefix=name,
                title=f"{name}, seed {result.seeds[median_run]}",
            )
        plots_dynamic.value_policy_maps(
            figures / f"{name}_value_policy.png",
            plots_dynamic.layers_from_result(problem, result, median_run),
            title=f"{name}, seed {result.seeds[median_run]}",
        )
    for record in evaluation.values():
        record.pop("_trajectory")
    return {
        "levels": len(problem.levels),
        "learn_seconds": learn_seconds,
        "steps_per_level": [level.steps.astype(np.int64).tolist() for level in result.levels],
        "mean_episode_length_last_500": [
            float(level.episode_lengths[:, -500:].mean()) for level in result.levels
        ],
        "median_run_seed": result.seeds[median_run],
        **evaluation,
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=5000, help="episodes per level")
    parser.add_argument("--quick", action="store_true", help="1000 episodes a level")
    parser.add_argument("--figures", type=Path, default=None, help="write PNGs here")
    parser.add_argument("--save", type=Path, default=None, help="write the results (npz) here")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    episodes = 1000 if args.quick else args.episodes
    settings = quantized.QuantizedSettings(
        episodes=episodes, epsilon_episodes=int(round(0.8 * episodes))
    )
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    began = time.perf_counter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    cases = {
        name: run_case(name, seeds, settings, args.figures, args.save)
        for name in ("pendulum", "pendulum-q")
    }
    aag, case1 = cases["pendulum"]["300s"], cases["pendulum-q"]["300s"]
    criteria = {
        "aag_median_stays_up_300s": not aag["median_fell"],
        "aag_median_max_abs_theta_after_5s_le_0.5_deg": aag["median_max_abs_theta_deg_after_5s"]
        is not None
        and aag["median_max_abs_theta_deg_after_5s"] <= 0.5,
        "case1_median_stays_up_300s": not case1["median_fell"],
        "case1_median_max_abs_theta_le_2_deg": case1["median_max_abs_theta_deg"] is not None
        and case1["median_max_abs_theta_deg"] <= 2.0,
    }
    result = {
        "passed": all(criteria.values()),
        "criteria": criteria,
        "seeds": seeds,
        "settings": quantized.settings_dict(settings),
        "cases": cases,
        "machine": machine(),
        "jax_version": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
        "started": started,
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "wall_seconds": time.perf_counter() - began,
    }
    write_json_atomically(args.output, result)
    for name, case in cases.items():
        for seconds in SECONDS:
            record = case[f"{seconds:g}s"]
            print(
                f"{name:11s} {seconds:5g} s: fell {record['runs_fell']}/{len(seeds)}, median "
                f"max|theta| {record['median_max_abs_theta_deg']} deg (after 5 s "
                f"{record['median_max_abs_theta_deg_after_5s']}), median max|theta_dot| after "
                f"5 s {record['median_max_abs_theta_dot_deg_after_5s']} deg/s"
            )
        print(f"{name:11s} learned in {case['learn_seconds']:.1f} s")
    print(f"criteria: {criteria}; passed: {result['passed']}; wrote {args.output}")
    return result


if __name__ == "__main__":
    main()
