"""The ``mgap reproduce`` command: :func:`add_parser` registers it on the ``mgap`` command
(:mod:`mgap_jax.cli`); :func:`main` runs it on its own (``python -m mgap_jax.reproduction ARGS``)
with the same flags and the command's one-line errors (status 2).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from mgap_jax import runtime
from mgap_jax.config import ConfigError
from mgap_jax.reproduction.budgets import DEFAULT_SEEDS, QUICK_SEEDS
from mgap_jax.reproduction.cases import CHAPTERS
from mgap_jax.reproduction.report import verdict_text
from mgap_jax.reproduction.reproduce import check_arguments, reproduce
from mgap_jax.runs.progress import CaseBar


def _handle(args) -> int:
    """Run the reproduction the parsed ``args`` ask for; returns the exit status."""
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick
                                                       else DEFAULT_SEEDS)
    chapters = args.chapters or ["all"]
    out = Path(args.out)
    check_arguments(chapters, seeds, out, args.quick)  # before anything is written
    bar = CaseBar(args.quiet)
    try:
        data = reproduce(chapters, seeds, out, quick=args.quick, figures=not args.no_figures,
                         progress=bar)
    except KeyboardInterrupt:
        bar.close()
        print(f"mgap: interrupted; the finished cases are kept in {out / 'cases'}; rerun the "
              "same command to go on", file=sys.stderr)
        return 130
    finally:
        bar.close()
    if not args.quiet:
        print(f"{len(data['cases'])} cases, {verdict_text(data['verdicts'])}; "
              f"{data['wall_seconds']:.0f} s")
        print(f"report: {out / 'report.md'}")
    if data["failed"]:
        for name, error in data["failed"].items():
            print(f"mgap: case {name} failed: {error}", file=sys.stderr)
        return 1
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``mgap reproduce`` on the ``mgap`` command's subparsers; returns its parser."""
    parser = subparsers.add_parser(
        "reproduce", help="run every case of the dissertation's chapters with several seeds and "
        "write a report against its tables",
        description="Run the cases of Ch. IV and VII-X (every preset), each as one batch of "
        "seeds, and write DIR/report.md and report.json: each figure of SPEC-RESULTS beside the "
        "dissertation's, with a verdict. Rerun the same command to continue an interrupted "
        "reproduction.")
    parser.add_argument("chapters", nargs="*", metavar="CHAPTER",
                        help=f"all (default) or one or more of {', '.join(CHAPTERS)}")
    parser.add_argument("--seeds", type=int, help=f"seeds per case (default {DEFAULT_SEEDS}; "
                        f"{QUICK_SEEDS} with --quick)")
    parser.add_argument("--out", required=True, help="the reproduction directory")
    parser.add_argument("--quick", action="store_true",
                        help="two seeds and reduced budgets: a smoke test, not a reproduction")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    parser.set_defaults(handler=_handle)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``mgap reproduce ...`` on its own (``python -m mgap_jax.reproduction ARGS``), with the
    command's one-line errors; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "reproduce":
        argv.insert(0, "reproduce")
    top = argparse.ArgumentParser(prog="mgap")
    add_parser(top.add_subparsers(dest="command", required=True))
    args = top.parse_args(argv)
    runtime.configure()
    runtime.enable_compilation_cache()
    try:
        return args.handler(args)
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"mgap: error: {message}", file=sys.stderr)
        return 2
