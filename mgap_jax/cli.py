"""The ``mgap`` command: run presets or config files, list them, redraw a run's figures.

Errors in what the user gave (a config key, a preset name, an output directory) are reported in
one line naming the problem, with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


class _Bar:
    """A tqdm progress bar per level: episodes learned, regions, current success."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None

    def level(self, level: int, n_regions: int, total_episodes: int) -> None:
        self.close()
        if self.quiet:
            return
        from tqdm import tqdm

        label = f"level {level} ({n_regions} ROI{'s' if n_regions > 1 else ''})"
        self.bar = tqdm(total=total_episodes, desc=label, unit="ep", leave=True,
                        dynamic_ncols=True, file=sys.stderr)

    def advance(self, episodes: int, success: float) -> None:
        if self.bar is not None:
            self.bar.update(episodes)
            self.bar.set_postfix(success=f"{100 * success:.1f}%")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _default_out(name: str) -> Path:
    return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def _run(args) -> int:
    from mgap_jax import driver, presets, report, results

    config = presets.resolve(args.config)
    changes = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.seeds is not None:
        changes["seeds"] = args.seeds
    if changes:
        config = config.replace(run=changes)
    if args.episodes is not None:
        config = config.replace(budget={"episodes": args.episodes})
    out = Path(args.out) if args.out else _default_out(config.name or "run")
    results.check_target(out, args.force)
    if config.study.enabled:
        return _run_study(config, out, args)
    problem = driver.build_problem(config)
    bar = _Bar(args.quiet)
    try:
        result = driver.run(config, problem=problem, progress=bar)
    finally:
        bar.close()
    path = results.save(result, out, force=args.force, figures=not args.no_figures)
    if not args.quiet:
        print(report.text_table(result))
        print(f"run directory: {path}")
    return 0


def _run_study(config, out: Path, args) -> int:
    from mgap_jax import study

    bar = _Bar(args.quiet)
    try:
        result = study.run(config, progress=bar)
    finally:
        bar.close()
    path = study.save(result, out, force=args.force, figures=not args.no_figures)
    if not args.quiet:
        print(study.text_table(study.summary(result)))
        print(f"study directory: {path}")
    return 0


def _list(args) -> int:
    from mgap_jax import presets
    from mgap_jax.envs import DESCRIPTIONS

    print("problems:")
    for name, text in DESCRIPTIONS.items():
        print(f"  {name:<20} {text}")
    print("presets (mgap run NAME):")
    for name in presets.names():
        print(f"  {name:<20} {presets.describe(name)}")
    return 0


def _plot(args) -> int:
    from mgap_jax import plots, results, study

    out = Path(args.out) if args.out else Path(args.run_dir)
    if study.is_study(args.run_dir):
        data, saved = study.load(args.run_dir)
        out.mkdir(parents=True, exist_ok=True)
        names = study.draw_all(data, saved, out)
    else:
        result = results.load(args.run_dir)
        out.mkdir(parents=True, exist_ok=True)
        names = plots.draw_all(result, out)
    if not args.quiet:
        for name in names:
            print(out / name)
    return 0


def _fit(args) -> int:
    import json

    import jax

    from mgap_jax import approximation

    x, y = approximation.read_data(args.data)
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)  # the fit is in float64
    try:
        result = approximation.fit(x, y, seed=args.seed, max_gene=args.max_gene)
    finally:
        jax.config.update("jax_enable_x64", previous)
    if args.json:
        out = result.as_dict()
        print(json.dumps({k: out[k] for k in ("genome", "family", "size", "fitness",
                                              "parameters")}))
    else:
        print(f"genome {result.genome}: {result.describe()}")
        print(f"fitness (MSE) {result.fitness:.6g}; {result.parameters} stored parameters; "
              f"{result.generations} generations")
    if args.plot:
        target = Path(args.plot_out) if args.plot_out else Path(args.data).with_suffix(".fit.png")
        approximation.draw(result, x, y, target, title=Path(args.data).name)
        if not args.json:
            print(f"figure: {target}")
    return 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(
        prog="mgap",
        description="MGAP: Q-learning with multi-resolution discretization (AAG), GA function "
        "approximation and policy comparison (PC).",
    )
    commands = top.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run a preset or a TOML config file")
    run.add_argument("config", metavar="NAME_OR_CONFIG", help="preset name or path to a .toml")
    run.add_argument("--out", help="run directory to write (default runs/NAME-TIMESTAMP)")
    run.add_argument("--seed", type=int, help="first seed (run.seed)")
    run.add_argument("--seeds", type=int, help="number of seeds, learned as one batch")
    run.add_argument("--episodes", type=int, help="episode budget per level and ROI")
    run.add_argument("--force", action="store_true", help="replace a non-empty --out")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    run.set_defaults(handler=_run)

    listing = commands.add_parser("list", help="list problems and presets")
    listing.set_defaults(handler=_list)

    fitting = commands.add_parser(
        "fit", help="choose and fit a basis to a data file with the GA (float64)"
    )
    fitting.add_argument("data", metavar="DATA", help=".csv or .npz; last column the values")
    fitting.add_argument("--seed", type=int, default=0, help="GA seed")
    fitting.add_argument("--max-gene", type=int, default=15, help="cap on the second gene")
    fitting.add_argument("--json", action="store_true", help="print one JSON object")
    fitting.add_argument("--plot", action="store_true", help="draw the fit and the GA history")
    fitting.add_argument("--plot-out", help="figure path (default DATA.fit.png)")
    fitting.set_defaults(handler=_fit)

    plot = commands.add_parser("plot", help="redraw the figures of a run directory")
    plot.add_argument("run_dir", metavar="RUN_DIR")
    plot.add_argument("--out", help="where to write the figures (default: the run directory)")
    plot.add_argument("--quiet", action="store_true")
    plot.set_defaults(handler=_plot)
    return top


def _enable_compilation_cache() -> None:
    """Keep compiled programs between runs of the command (JAX's persistent compilation cache)
    in ``$MGAP_CACHE_DIR``, by default ``~/.cache/mgap-jax/xla``; an empty ``MGAP_CACHE_DIR``
    turns it off, and a cache directory the user configured for JAX is left as it is."""
    import os

    directory = os.environ.get("MGAP_CACHE_DIR")
    if directory == "":
        return
    if directory is None:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        directory = str(base / "mgap-jax" / "xla")
    import jax

    if jax.config.jax_compilation_cache_dir:
        return
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from mgap_jax.config import ConfigError

    if args.handler is not _list:
        _enable_compilation_cache()

    try:
        return args.handler(args)
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"mgap: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mgap: interrupted; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
