"""A study from Python: the airfoil's exploration schedules and spacings of Ch. VIII.1.b (the
preset ``airfoil-spacing``), every variant learned side by side in one compiled batch, then the
episodes each needs to reach 90 % and 95 % success.

Usage: ``python scripts/study.py [--episodes N] [--seeds N] [--out DIR]``
"""

from __future__ import annotations

import argparse

import mgap_jax
from mgap_jax.report import documents


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes per variant (default: the preset's)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per variant")
    parser.add_argument("--out", default=None, help="write the study directory here")
    args = parser.parse_args(argv)
    mgap_jax.configure()  # before the first JAX computation

    config = mgap_jax.preset("airfoil-spacing")
    if args.episodes is not None:
        config = config.replace(budget={"episodes": args.episodes})
    if args.seeds is not None:
        config = config.replace(run={"seeds": args.seeds})
    result = mgap_jax.run(config)
    print(documents.text_table(result))
    if args.out:
        print(f"study directory: {mgap_jax.save(result, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
