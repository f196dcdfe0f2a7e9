"""A sweep of 64 runs of the thermal-2d preset against the two ways a user would run them alone.

Usage: ``python benchmarks/sweep.py [--quick]``; writes ``benchmarks/results/sweep.json``
(atomically).

Workload: ``thermal-2d`` (one thermal, AAG + PC, 5000 episodes per level and region) on a 4 x 4
grid of ``learning.alpha`` x ``learning.gamma`` times 4 seeds: 64 runs. Both keys are batched, so
the sweep is one group: one ``driver.run`` of 64 runs.

* ``seconds``: ``mgap_jax.runs.sweep.sweep`` over the grid, in a fresh process, compilation
included.
* ``seconds_processes``: the same runs as ``mgap run CONFIG`` processes one after another (each
  with a TOML file of its grid point and seed), what a user does without the sweep command;
  ``--processes`` of them are timed and the time is scaled to 64.
* ``seconds_in_process``: the same runs one after another through ``driver.run`` in one process
  (compiled programs shared); ``--in-process`` of them are timed and scaled to 64.

``--quick`` uses 2 x 2 x 2 = 8 runs at 1000 episodes (under two minutes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
from qlearning_throughput import machine  # noqa: E402

from mgap_jax import config as config_module  # noqa: E402
from mgap_jax.atomic import write_json_atomically  # noqa: E402
from mgap_jax.runs import driver, presets, sweep  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "sweep.json"
TARGETS = dict(ratio_processes=8.0, ratio_in_process=1.5)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--processes", type=int, default=8, help="mgap run processes timed")
    parser.add_argument("--in-process", type=int, default=16, help="driver.run calls timed")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    began = time.perf_counter()
    load_before = os.getloadavg()
    config = presets.load("thermal-2d")
    if args.quick:
        config = config.replace(budget={"episodes": 1000})
        grid = {"learning.alpha": [0.01, 0.05], "learning.gamma": [0.5, 0.7]}
        n_seeds = 2
    else:
        grid = {"learning.alpha": [0.005, 0.01, 0.02, 0.05],
                "learning.gamma": [0.5, 0.6, 0.7, 0.8]}
        n_seeds = 4
    points = sweep.points(grid)
    runs = [(p, config.run.seed + s) for p in points for s in range(n_seeds)]

    # the sweep, in a fresh process so that compilation counts as it would for a user
    with tempfile.TemporaryDirectory() as scratch:
        grid_args = [f"--grid={k}={','.join(map(str, v))}" for k, v in grid.items()]
        command = [sys.executable, "-m", "mgap_jax.cli", "sweep", "thermal-2d", *grid_args,
                   "--seeds", str(n_seeds), "--out", f"{scratch}/sweep", "--quiet",
                   "--no-figures"]
        if args.quick:
            command += ["--episodes", "1000"]
        start = time.perf_counter()
        subprocess.run(command, check=True)
        seconds = time.perf_counter() - start
        print(f"sweep: {len(runs)} runs in {seconds:.1f} s", file=sys.stderr)

        # (a) mgap run processes, one per run
        process_seconds = []
        for i, (point, seed) in enumerate(runs[: args.processes]):
            one = sweep.point_config(config, point).replace(run={"seed": seed, "seeds": 1})
            path = Path(scratch) / f"run{i}.toml"
            path.write_text(config_module.dumps(one))
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "mgap_jax.cli", "run", str(path), "--out",
                            f"{scratch}/run{i}", "--quiet", "--no-figures"], check=True)
            process_seconds.append(time.perf_counter() - start)
        seconds_processes = statistics.mean(process_seconds) * len(runs)
        print(f"processes: {statistics.mean(process_seconds):.1f} s each, "
              f"{seconds_processes:.0f} s for {len(runs)}", file=sys.stderr)

    # (b) driver.run one after another in this process
    in_process_seconds = []
    for point, seed in runs[: args.in_process]:
        one = sweep.point_config(config, point).replace(run={"seed": seed, "seeds": 1})
        start = time.perf_counter()
        driver.run(one)
        in_process_seconds.append(time.perf_counter() - start)
    seconds_in_process = statistics.mean(in_process_seconds) * len(runs)
    print(f"in process: {statistics.mean(in_process_seconds):.1f} s each, "
          f"{seconds_in_process:.0f} s for {len(runs)}", file=sys.stderr)

    result = dict(
        runs=len(runs),
        seconds=seconds,
        seconds_processes=seconds_processes,
        seconds_in_process=seconds_in_process,
        ratio_processes=seconds_processes / seconds,
        ratio_in_process=seconds_in_process / seconds,
        targets=TARGETS,
        targets_met=dict(ratio_processes=seconds_processes / seconds >= TARGETS["ratio_processes"],
                         ratio_in_process=seconds_in_process / seconds
                         >= TARGETS["ratio_in_process"]),
        processes=dict(timed=len(process_seconds), seconds_each=process_seconds,
                       note="mgap run of one grid point and seed per process, scaled to all runs"),
        in_process=dict(timed=len(in_process_seconds), seconds_each=in_process_seconds,
                        note="driver.run per run in one process (the first includes "
                             "compilation), scaled to all runs"),
        workload=dict(preset="thermal-2d", grid=grid, seeds=n_seeds,
                      episodes=config.budget.episodes, groups=1),
        quick=args.quick,
        devices=[str(d) for d in jax.devices()],
        jax_version=jax.__version__,
        machine=machine(),
        load_average=dict(before=list(load_before), after=list(os.getloadavg())),
        wall_seconds=time.perf_counter() - began,
        date=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    write_json_atomically(args.output, result)
    print(f"sweep {seconds:.1f} s; processes {seconds_processes:.0f} s "
          f"({result['ratio_processes']:.1f}x); in process {seconds_in_process:.0f} s "
          f"({result['ratio_in_process']:.2f}x); targets met: {result['targets_met']}")
    return result


if __name__ == "__main__":
    main()
