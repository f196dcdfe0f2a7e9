"""A problem of your own, learned by MGAP: subclass ``GridProblem``, give its physics as a batched
function of the grid's vertices, and run it with the package's driver.

The problem here is a smooth two-parameter "design" whose figure of merit peaks at one point:
``metric = 1 - ((a - 3)^2 + (b - 2)^2) / 10`` on ``[0, 8] x [0, 6]``; the goal is ``metric``
within a band of its peak value, which AAG narrows level by level (``gf``).

Usage: ``python scripts/custom_problem.py [--episodes N] [--seeds N] [--out DIR]``
"""

from __future__ import annotations

import argparse

import numpy as np

import mgap_jax
from mgap_jax import config as config_module
from mgap_jax.core.problem import Goal, GridProblem


class Design(GridProblem):
    """Two design parameters ``a`` and ``b`` (no units) and a figure of merit peaking at
    ``(3, 2)``."""

    name = "design"
    reward = "gradient"  # the reward shaped by the metric's change (SPEC 2.3)

    def __init__(self, spacing=(1.0, 1.0)):
        self.state_names = ("a", "b")
        self.state_units = ("-", "-")
        self.lower = (0.0, 0.0)
        self.upper = (8.0, 6.0)
        self.spacing = tuple(spacing)
        self.goal = Goal(value=1.0, range=0.25)  # metric within 0.25 of 1 at level 1
        self.goal_factor = None

    def features(self, points):
        """The physics at a batch of points ``(V, 2)``: ``metric`` ``(V,)`` and ``sink``
        (states that end an episode as failures; none here)."""
        points = np.asarray(points, np.float64)
        metric = 1.0 - ((points[:, 0] - 3.0) ** 2 + (points[:, 1] - 2.0) ** 2) / 10.0
        return {"metric": metric, "sink": np.zeros(len(points), bool)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=600, help="episodes per level")
    parser.add_argument("--seeds", type=int, default=4, help="seeds learned as one batch")
    parser.add_argument("--out", default=None, help="write the run directory here")
    args = parser.parse_args(argv)
    mgap_jax.configure()  # before the first JAX computation

    config = config_module.from_dict({
        "name": "design",
        "problem": {"name": "design"},
        "learning": {"epsilon_start": 1.0, "epsilon_end": 0.2, "epsilon_episodes": 300},
        "aag": {"levels": 2, "gf": 0.5},
        "pc": {"every": 100, "rollouts": 200},
        "budget": {"episodes": args.episodes},
        "run": {"seeds": args.seeds},
    })
    problem = Design()
    result = mgap_jax.run(config, problem=problem)
    for level in result.levels:
        for region in level.regions:
            print(f"level {level.level} region {region.index + 1}: box {region.grid.lower} - "
                  f"{region.grid.upper}, success {np.median(region.success):.3f} (median)")
    print(f"final success {np.median(result.final_success):.3f} (median of {args.seeds} seeds)")
    if args.out:
        print(f"run directory: {mgap_jax.save(result, args.out, problem=problem)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
