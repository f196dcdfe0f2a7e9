"""A hyperparameter sweep from Python: the thermal problem's learning rate and discount, every
grid point for several seeds, the points that differ only in learning values learned as one
compiled batch (what ``mgap sweep`` does).

Usage: ``python scripts/sweep_from_python.py [--episodes N] [--seeds N] [--out DIR]``
"""

from __future__ import annotations

import argparse

import numpy as np

import mgap_jax
from mgap_jax.report import documents


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2000, help="episodes per level")
    parser.add_argument("--seeds", type=int, default=4, help="seeds per grid point")
    parser.add_argument("--out", default=None, help="the sweep directory (resumable)")
    args = parser.parse_args(argv)
    mgap_jax.configure()  # before the first JAX computation

    config = mgap_jax.preset("thermal-2d").replace(budget={"episodes": args.episodes},
                                                   aag={"levels": 1})
    grid = {"learning.alpha": [0.05, 0.2], "learning.gamma": [0.7, 0.9]}
    result = mgap_jax.sweep(config, grid, args.seeds, out=args.out)
    print(documents.text_table(result))
    best = max(range(len(result.rows)), key=lambda i: result.rows[i]["final_success"])
    row = result.rows[best]
    print(f"best run: alpha {row['learning.alpha']}, gamma {row['learning.gamma']}, seed "
          f"{row['seed']}: final success {row['final_success']:.3f}; median over all runs "
          f"{np.median([r['final_success'] for r in result.rows]):.3f}")
    if args.out:
        print(f"sweep directory: {mgap_jax.save(result, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
