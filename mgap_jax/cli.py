"""The ``mgap`` command: run presets or config files, list them, redraw a run's figures.

Errors in what the user gave (a config key, a preset name, an output directory) are reported in
one line naming the problem, with exit status 2 and no traceback. Before any work the output
paths are probed for writability and a run's memory is estimated (:mod:`mgap_jax.core.limits`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from mgap_jax import api, runtime
from mgap_jax.atomic import check_target, check_writable
from mgap_jax.config import ConfigError
from mgap_jax.core import approximation, limits
from mgap_jax.envs import DESCRIPTIONS, airfoil, naca, panel2d, panel3d, validity, wing, wingmesh
from mgap_jax.report import (
    documents,
    plots,
    plots_dynamic,
    plots_fit,
    plots_wing,
    quantized_report,
)
from mgap_jax.reproduction import command as reproduction_command
from mgap_jax.runs import driver, dynamic, presets, rundir, study, sweep
from mgap_jax.runs.progress import LevelBar, SweepBar
from mgap_jax.runtime import float64


def _default_out(name: str) -> Path:
    return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def _resolve(name_or_path: str):
    """The configuration of a preset name or a TOML path (a directory is refused by name)."""
    if Path(name_or_path).is_dir():
        raise ConfigError(f"config: {name_or_path} is a directory (expected a preset name or a "
                          "TOML file)")
    return presets.resolve(name_or_path)


def _check_flag(value, flag: str, *, lo=None, hi=None, integer: bool = False) -> None:
    """Refuse a flag's value outside ``lo..hi`` (and, for a number, not finite): one line
    naming the flag. Checked before any work, as the configuration's keys are."""
    if not integer and not math.isfinite(value):
        raise ValueError(f"{flag}: expected a finite number, got {value:g}")
    if (lo is not None and not value >= lo) or (hi is not None and not value <= hi):
        span = (f"{lo}..{hi}" if lo is not None and hi is not None
                else f">= {lo}" if lo is not None else f"<= {hi}")
        raise ValueError(f"{flag}: expected {'an integer' if integer else 'a number'} {span}, "
                         f"got {value}")


def _check_figure_path(target: Path, flag: str) -> None:
    """Refuse, before any work, a figure path that is a directory or cannot be written."""
    if target.is_dir():
        raise FileExistsError(f"{flag}: {target} is a directory (expected a figure file name, "
                              "e.g. figure.png)")
    check_writable(target, flag)


def _flag_values(config, flags):
    """``config`` with the values of ``flags`` (``(flag, section, key, value)``), each checked
    as its key is; a refusal names the flag the user typed, then the key it sets."""
    for flag, section, key, value in flags:
        if value is None:
            continue
        try:
            config = config.replace(**{section: {key: value}})
        except ConfigError as error:
            if error.key == f"{section}.{key}":  # the key the flag sets: name the flag first
                raise ConfigError(f"{flag} ({section}.{key}): {error.reason}") from None
            raise ConfigError(f"{flag}: {error}") from None
    return config


def _run(args) -> int:
    config = _resolve(args.config)
    config = _flag_values(config, [("--seed", "run", "seed", args.seed),
                                         ("--seeds", "run", "seeds", args.seeds),
                                         ("--episodes", "budget", "episodes", args.episodes)])
    out = Path(args.out) if args.out else _default_out(config.name or "run")
    check_target(out, args.force)
    check_writable(out, "--out")  # before any work
    # the first level's arrays, before the problem builds tables
    limits.check_run(config, box=driver.problem_box(config))
    if config.study.enabled:
        return _run_study(config, out, args)
    problem = driver.build_problem(config)

    if dynamic.is_quantized(problem):
        return _run_dynamic(config, problem, out, args)
    bar = LevelBar(args.quiet)
    try:
        result = driver.run(config, problem=problem, progress=bar)
    finally:
        bar.close()
    path = api.save(result, out, problem=problem, figures=not args.no_figures, force=args.force)
    if not args.quiet:
        print(documents.text_table(result))
        print(f"run directory: {path}")
    return 0


def _run_dynamic(config, problem, out: Path, args) -> int:
    bar = LevelBar(args.quiet)
    try:
        result = dynamic.run(config, problem, progress=bar)
    finally:
        bar.close()
    path = api.save(result, out, problem=problem, figures=not args.no_figures, force=args.force)
    if not args.quiet:
        data = dynamic.summary(result)
        print(_simulation_table(data["runs"]))
        print(f"median of {len(data['runs'])} runs over 300 s: max |theta| after 5 s "
              f"{_deg(data['max_abs_theta_deg_after_5s'])}, max |theta_dot| after 5 s "
              f"{_deg(data['max_abs_theta_dot_deg_after_5s'], '/s')}; "
              f"{data['runs_fell']} fell")
        print(f"run directory: {path}")
    return 0


def _deg(value, unit: str = "") -> str:
    return "fell" if value is None else f"{value:.3f} deg{unit}"


def _simulation_table(runs) -> str:
    lines = ["seed  fell  max|theta|  after 5 s: max|theta|  max|theta_dot|"]
    for r in runs:
        lines.append(f"{r['seed']:<5} {'yes' if r['fell_300s'] else 'no':<5} "
                     f"{_deg(r['max_abs_theta_deg']):<11} "
                     f"{_deg(r['max_abs_theta_deg_after_5s']):<22} "
                     f"{_deg(r['max_abs_theta_dot_deg_after_5s'], '/s')}")
    return "\n".join(lines)


def _simulate(args) -> int:
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ValueError(f"--seconds: expected a positive, finite duration, got "
                         f"{args.seconds:g}")
    try:
        kind = rundir.kind_of(args.run_dir)
    except FileNotFoundError:
        kind = None
    if kind != "quantized":
        raise FileNotFoundError(f"run directory: {args.run_dir} is not a run of a quantized "
                                "problem (no learned.npz)")
    out = Path(args.out) if args.out else Path(args.run_dir)
    check_writable(out / "simulation.png", "--out")
    result = rundir.load(args.run_dir, simulated=False)
    dt = float(getattr(result.problem, "dt", 0.0) or 0.0)
    if dt > 0:
        decisions = round(args.seconds / dt)
        if decisions > limits.INT32_MAX:
            raise ValueError(f"--seconds: expected at most {limits.INT32_MAX * dt:g} s "
                             f"({limits.INT32_MAX} decisions of {dt:g} s), got {args.seconds:g}")
        limits.check(decisions * len(result.seeds) * 64.0, "--seconds",
                     f"the trajectories of {len(result.seeds)} runs over {decisions:,} "
                     "decisions")
    trajectory = dynamic.simulate(result, (args.seconds,))[float(args.seconds)]
    metrics = dynamic.metrics(trajectory)
    if args.seed is None:
        run = dynamic.median_of(trajectory)
    elif args.seed in result.seeds:
        run = result.seeds.index(args.seed)
    else:
        raise ValueError(f"--seed: expected one of the run's seeds "
                         f"{', '.join(map(str, result.seeds))}, got {args.seed}")
    bands, goal_angle = quantized_report.goal_drawing(result)
    paths = plots_dynamic.trajectory_figures(
        out, trajectory, run=run, bands=bands, goal_angle=goal_angle, prefix="simulation",
        title=f"{result.config.name}, seed {result.seeds[run]}, {args.seconds:g} s")
    if args.json:
        print(json.dumps({"seconds": args.seconds, "seeds": result.seeds, **metrics,
                          "figures": [str(p) for p in paths]}))
    elif not args.quiet:
        print(f"{args.seconds:g} s from theta = 0.5 deg (Table IX):")
        print(_simulation_table(dynamic.run_rows(result.seeds, metrics)))
        for path in paths:
            print(f"figure: {path}")
    return 0


def _run_study(config, out: Path, args) -> int:
    bar = LevelBar(args.quiet)
    try:
        result = study.run(config, progress=bar)
    finally:
        bar.close()
    path = api.save(result, out, figures=not args.no_figures, force=args.force)
    if not args.quiet:
        print(documents.text_table(result))
        print(f"study directory: {path}")
    return 0


def _start_processes(args) -> bool:
    """Join the sweep's other processes (``jax.distributed.initialize``) before JAX computes
    anything; the flags are checked first. Returns whether a distributed runtime was started."""
    given = [args.coordinator is not None, args.num_processes is not None,
             args.process_id is not None]
    if args.distributed and any(given):
        raise ValueError("--distributed: detects the cluster itself; give it without "
                         "--coordinator, --num-processes and --process-id")
    if not args.distributed and not any(given):
        return False
    if not args.distributed:
        if not all(given):
            raise ValueError("--coordinator: expected --coordinator HOST:PORT, --num-processes N "
                             "and --process-id K together")
        host, sep, port = args.coordinator.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"--coordinator: expected HOST:PORT (e.g. node0:12345), got "
                             f"{args.coordinator!r}")
        if args.num_processes < 1:
            raise ValueError(f"--num-processes: expected a positive number of processes, got "
                             f"{args.num_processes}")
        if not 0 <= args.process_id < args.num_processes:
            raise ValueError(f"--process-id: expected 0 to {args.num_processes - 1}, got "
                             f"{args.process_id}")

    if args.distributed:
        jax.distributed.initialize()
    else:
        jax.distributed.initialize(coordinator_address=args.coordinator,
                                   num_processes=args.num_processes, process_id=args.process_id)
    return True


def _sweep(args) -> int:
    distributed = _start_processes(args)
    try:
        return _sweep_here(args)
    finally:
        if distributed:
            jax.distributed.shutdown()


def _sweep_here(args) -> int:
    _check_flag(args.max_runs, "--max-runs", lo=1, integer=True)

    leader = jax.process_index() == 0
    config = _resolve(args.config)
    config = _flag_values(config, [("--episodes", "budget", "episodes", args.episodes)])
    grid = sweep.parse_grid(args.grid or [])
    out = Path(args.out) if args.out else _default_out(f"{config.name or 'sweep'}-sweep")
    bar = SweepBar(args.quiet or not leader)
    try:
        result = sweep.sweep(config, grid, args.seeds, out=out, max_runs=args.max_runs,
                             force=args.force, progress=bar, on_group=bar.groups_done,
                             on_start=bar.start)
    finally:
        bar.close()
    if not leader:
        return 0
    api.save(result, out, figures=not args.no_figures)
    if not args.quiet:
        print(documents.text_table(result))
        print(f"sweep directory: {out}")
    return 0


def _list(args) -> int:
    print("problems:")
    for name, text in DESCRIPTIONS.items():
        print(f"  {name:<20} {text}")
    print("presets (mgap run NAME):")
    for name in presets.names():
        print(f"  {name:<20} {presets.describe(name)}")
    return 0


def _plot(args) -> int:
    out = Path(args.out) if args.out else Path(args.run_dir)
    check_writable(out / "figure.png", "--out")
    result = rundir.load(args.run_dir)
    problem = result.problem if result.kind == "quantized" else driver.build_problem(
        result.config) if result.kind == "mgap" else None
    names = documents.redraw(result, out, problem=problem)
    if not args.quiet:
        for name in names:
            print(out / name)
    return 0


def _fit(args) -> int:
    _check_flag(args.seed, "--seed", lo=0, hi=limits.SEED_MAX, integer=True)
    _check_flag(args.max_gene, "--max-gene", lo=0, hi=15, integer=True)
    _check_flag(args.parsimony, "--parsimony")  # the ranges: approximation.fit's
    _check_flag(args.size_penalty, "--size-penalty")
    target = Path(args.plot_out) if args.plot_out else Path(args.data).with_suffix(".fit.png")
    if args.plot:
        _check_figure_path(target, "--plot-out")
    x, y = approximation.read_data(args.data)
    estimate, widest = limits.estimate_fit(x.shape[0], x.shape[1], max_gene=args.max_gene)
    limits.check(estimate, "--max-gene", f"the GA's largest design matrix ({x.shape[0]} points "
                 f"x {widest:,.0f} basis functions in {x.shape[1]}-D; a smaller --max-gene "
                 "caps it)")
    with float64():  # the fit is in float64
        result = approximation.fit(x, y, seed=args.seed, max_gene=args.max_gene,
                                   fitness=args.fitness, parsimony=args.parsimony,
                                   size_penalty=args.size_penalty)
    if args.json:
        out = result.as_dict()
        print(json.dumps({k: out[k] for k in ("genome", "family", "size", "description",
                                              "fitness", "fitness_kind", "training_mse",
                                              "held_out_mse", "parameters")}))
    else:
        print(f"genome {result.genome}: {result.describe()}")
        print(f"fitness ({result.fitness_kind}) {result.fitness:.6g}; MSE on the data "
              f"{result.training_mse:.6g}, left out {result.held_out_mse:.6g}; "
              f"{result.parameters} stored numbers; {result.generations} generations")
    if args.plot:
        plots_fit.draw_fit(result, x, y, target, title=Path(args.data).name)
        if not args.json:
            print(f"figure: {target}")
    return 0


def _airfoil(args) -> int:
    if args.plot and args.plot_out:  # before any work
        _check_figure_path(Path(args.plot_out), "--plot-out")

    t, m, p, alpha = args.thickness, args.camber, args.location, args.alpha
    try:
        naca.validate(t, m, p, args.panels)  # what the geometry can represent, the panel count
        if not args.any_section:  # the learning config's ranges: Table XV, its panel counts
            naca.check_limits(t, m, p, alpha)
            expected = validity.config_range(airfoil.AirfoilConfig, "n_panels", args.panels)
            if expected is not None:
                raise ValueError(f"n_panels: expected {expected} (problem.n_panels; "
                                 f"--any-section allows more), got {args.panels}")
        elif not -25.0 <= alpha <= 25.0:
            raise ValueError(f"alpha_deg: expected -25 to 25 deg, got {alpha:g}")
    except ValueError as error:  # name the option the user typed
        name, _, rest = str(error).partition(": ")
        flag = {"alpha_deg": "alpha", "n_panels": "panels"}.get(name, name)
        raise ValueError(f"--{flag}: {rest}") from None
    limits.check(panel2d.memory_bytes(args.panels), "--panels",
                 f"the panel method on {args.panels} panels")
    with float64():  # one section: float64 costs nothing
        out = panel2d.coefficients(np.float64(t), np.float64(m), np.float64(p),
                                   np.float64(alpha), n_panels=args.panels,
                                   closed_te=args.closed_te, with_cp=bool(args.plot))
        nodes = np.asarray(naca.coordinates(np.float64(t), np.float64(m), np.float64(p),
                                            n_panels=args.panels, closed_te=args.closed_te))
    values = {k: float(getattr(out, k)) for k in ("cl", "cd", "cm_le", "cm_c4", "cl_kj")}
    verdict = validity.airfoil(values, thickness=t, camber=m, location=p, alpha=alpha)
    if not verdict["ok"]:
        print(f"mgap: warning: {validity.summary(verdict)}", file=sys.stderr)
    name = naca.designation(t, m, p)
    edge = "closed" if args.closed_te else "open"
    if args.json:
        print(json.dumps({"section": name, "thickness": t, "camber": m, "location": p,
                          "alpha": alpha, "n_panels": args.panels, "trailing_edge": edge,
                          **values, "validity": verdict}))
    else:
        print(f"{name} (thickness {t:g} %, camber {m:g} %, location {p:g}) at alpha "
              f"{alpha:g} deg, {args.panels} panels, {edge} trailing edge:")
        print(f"  cl {values['cl']:.5f} (Kutta-Joukowski {values['cl_kj']:.5f}), cd "
              f"{values['cd']:.6f} (pressure), cm_le {values['cm_le']:.5f}, cm_c4 "
              f"{values['cm_c4']:.5f} (nose-up positive)")
    if args.plot:
        default = f"{name.replace(' ', '_').lower()}_alpha{alpha:g}.png"
        target = Path(args.plot_out) if args.plot_out else Path(default)
        plots.draw_section(nodes, np.asarray(out.cp), values, target,
                           title=f"{name}, alpha = {alpha:g} deg, {args.panels} panels")
        if not args.json:
            print(f"figure: {target}")
    return 0


def _naca_digits(text: str, flag: str) -> tuple[float, float, float]:
    """``"2412"`` as (thickness % chord, camber % chord, location of maximum camber)."""
    if len(text) != 4 or not text.isdigit():
        raise ValueError(f"--{flag}: expected a NACA 4-digit designation such as 2412, got "
                         f"{text!r}")
    return float(text[2:]), float(text[0]), float(text[1]) / 10.0


def _wing(args) -> int:
    if args.plot and args.plot_out:  # before any work
        _check_figure_path(Path(args.plot_out), "--plot-out")

    root = _naca_digits(args.root, "root")
    tip = _naca_digits(args.tip, "tip")
    shape = {"span": args.span, "root_chord": args.root_chord, "tip_chord": args.tip_chord,
             "sweep": args.sweep}
    flags = {"sweep_deg": "sweep", "dihedral_deg": "dihedral", "twist_deg": "twist",
             "n_chord": "n-chord", "n_span": "n-span", "alpha_deg": "alpha"}
    try:
        wingmesh.validate(args.span, args.root_chord, args.tip_chord, args.sweep, root=root,
                          tip=tip, dihedral_deg=args.dihedral, twist_deg=args.twist,
                          n_chord=args.n_chord, n_span=args.n_span)
        if not args.any_shape:  # the learning config's ranges (WingConfig, Table XXXIII)
            for name, value in shape.items():
                lo, hi = wing.LIMITS[name]
                if not lo <= value <= hi:
                    raise ValueError(f"{name}: expected {lo:g} to {hi:g} {wing.UNITS[name]} "
                                     f"(Table XXXIII; --any-shape allows more), got {value:g}")
            for name in ("dihedral", "twist", "alpha", "n_chord", "n_span"):
                value = getattr(args, name)
                expected = validity.config_range(wing.WingConfig, name, value)
                if expected is not None:
                    raise ValueError(f"{name}: expected {expected} (problem.{name}; "
                                     f"--any-shape allows more), got {value:g}")
        if not -15.0 <= args.alpha <= 15.0:
            raise ValueError(f"alpha_deg: expected -15 to 15 deg, got {args.alpha:g}")
    except ValueError as error:  # name the option the user typed
        name, _, rest = str(error).partition(": ")
        flag = flags.get(name, name.replace("_", "-"))
        raise ValueError(f"--{flag}: {rest}") from None
    # the flag that makes the mesh large: the one furthest above its default
    key = ("--n-span" if args.n_span * wing.DEFAULT_MESH[0] > args.n_chord * wing.DEFAULT_MESH[1]
           else "--n-chord")
    limits.check(panel3d.memory_bytes(args.n_chord, args.n_span), key,
                 f"the panel method on a {args.n_chord} x {args.n_span} mesh")
    with float64():  # one wing: float64 costs little
        out = panel3d.coefficients(
            np.float64(args.span), np.float64(args.root_chord), np.float64(args.tip_chord),
            np.float64(args.sweep), root=root, tip=tip, dihedral_deg=np.float64(args.dihedral),
            twist_deg=np.float64(args.twist), alpha_deg=np.float64(args.alpha),
            n_chord=args.n_chord, n_span=args.n_span, with_cp=bool(args.plot))
        area = float(wingmesh.reference_area(np.float64(args.span), np.float64(args.root_chord),
                                             np.float64(args.tip_chord)))
        aspect = float(wingmesh.aspect_ratio(np.float64(args.span), np.float64(args.root_chord),
                                             np.float64(args.tip_chord)))
    values = {k: float(getattr(out, k))
              for k in ("CL", "CDi", "CD_pressure", "CL_CD", "Cm", "CL_kj")}
    verdict = validity.wing(values, **shape, dihedral=args.dihedral, twist=args.twist,
                            alpha=args.alpha, root=root, tip=tip, n_chord=args.n_chord,
                            n_span=args.n_span)
    if not verdict["ok"]:
        print(f"mgap: warning: {validity.summary(verdict)}", file=sys.stderr)
    panels = 2 * args.n_chord * args.n_span
    if args.json:
        print(json.dumps({**shape, "root": args.root, "tip": args.tip, "dihedral": args.dihedral,
                          "twist": args.twist, "alpha": args.alpha, "area": area,
                          "aspect_ratio": aspect, "n_chord": args.n_chord,
                          "n_span": args.n_span, **values, "validity": verdict}))
    else:
        print(f"wing: span {args.span:g} m, chords {args.root_chord:g} / {args.tip_chord:g} m, "
              f"LE sweep {args.sweep:g} deg, NACA {args.root} / {args.tip}, alpha "
              f"{args.alpha:g} deg (area {area:.4g} m^2, aspect ratio {aspect:.4g}; "
              f"{panels} surface panels on the half wing):")
        print(f"  CL {values['CL']:.5f}, CD {values['CDi']:.6f} (induced, Trefftz plane; "
              f"pressure-integrated {values['CD_pressure']:.6f}), CL/CD {values['CL_CD']:.3f}, "
              f"Cm {values['Cm']:.5f} (about the root leading edge, nose-up positive)")
    if args.plot:
        default = (f"wing_b{args.span:g}_cr{args.root_chord:g}_ct{args.tip_chord:g}_"
                   f"sweep{args.sweep:g}_alpha{args.alpha:g}.png")
        target = Path(args.plot_out) if args.plot_out else Path(default)
        plots_wing.draw_wing(out, target, span=args.span, root_chord=args.root_chord,
                             tip_chord=args.tip_chord, sweep_deg=args.sweep, root=root, tip=tip,
                             dihedral_deg=args.dihedral, twist_deg=args.twist,
                             n_chord=args.n_chord, n_span=args.n_span)
        if not args.json:
            print(f"figure: {target}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in the command's style: one line, ``mgap: error: ...``,
    exit status 2 (the usage is one ``--help`` away)."""

    def error(self, message: str):
        command = self.prog.split()[-1] if " " in self.prog else ""
        hint = f" (see mgap {command} --help)" if command else " (see mgap --help)"
        self.exit(2, f"mgap: error: {message.splitlines()[0] if message else ''}{hint}\n")


def parser() -> argparse.ArgumentParser:
    top = _Parser(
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

    sweeping = commands.add_parser(
        "sweep", help="a grid of configuration values x seeds, batched where the values allow"
    )
    sweeping.add_argument("config", metavar="NAME_OR_CONFIG", help="preset name or .toml path")
    sweeping.add_argument("--grid", action="append", metavar="KEY=V1,V2,...",
                          help="a grid axis, e.g. alpha=0.01,0.05 or aag.gf=0.2,0.5 "
                          "(repeatable; the product of all axes is run)")
    sweeping.add_argument("--seeds", type=int, default=4, help="seeds per grid point")
    sweeping.add_argument("--episodes", type=int, help="episode budget per level and ROI")
    sweeping.add_argument("--out", help="sweep directory (default runs/NAME-sweep-TIMESTAMP); "
                          "rerun with the same arguments to continue an interrupted sweep")
    sweeping.add_argument("--max-runs", type=int, default=10_000,
                          help="refuse larger sweeps unless --force (default 10000)")
    sweeping.add_argument("--force", action="store_true", help="allow more than --max-runs")
    sweeping.add_argument("--no-figures", action="store_true")
    sweeping.add_argument("--quiet", action="store_true")
    several = sweeping.add_argument_group(
        "several processes", "run the sweep as several processes (e.g. one per cluster node), "
        "coordinated by jax.distributed; start the same command in every process; process 0 "
        "writes the sweep directory (see docs/cluster.md)")
    several.add_argument("--coordinator", metavar="HOST:PORT",
                         help="address of process 0's coordinator service")
    several.add_argument("--num-processes", type=int, metavar="N", help="number of processes")
    several.add_argument("--process-id", type=int, metavar="K", help="this process, 0 to N-1")
    several.add_argument("--distributed", action="store_true",
                         help="take the coordinator, count and id from the cluster's "
                         "environment (SLURM, Open MPI, ...; jax.distributed.initialize())")
    sweeping.set_defaults(handler=_sweep)

    listing = commands.add_parser("list", help="list problems and presets")
    listing.set_defaults(handler=_list)

    fitting = commands.add_parser(
        "fit", help="choose and fit a basis to a data file with the GA (float64)"
    )
    fitting.add_argument("data", metavar="DATA", help=".csv or .npz; last column the values")
    fitting.add_argument("--seed", type=int, default=0, help="GA seed (0 to 2^32 - 1)")
    fitting.add_argument("--max-gene", type=int, default=15,
                         help="cap on the second gene (0 to 15)")
    fitting.add_argument("--fitness", choices=("press", "mse"), default="press",
                         help="what the GA minimises: the leave-one-out error (press, default) "
                              "or the error on the data (mse, Eq. 4.8)")
    fitting.add_argument("--parsimony", type=float, default=0.05,
                         help="the smallest genome within 1 + this of the best fitness wins "
                              "(default 0.05; 0: the best alone)")
    fitting.add_argument("--size-penalty", type=float, default=0.0,
                         help="added to the fitness per stored number (default 0)")
    fitting.add_argument("--json", action="store_true", help="print one JSON object")
    fitting.add_argument("--plot", action="store_true", help="draw the fit and the GA history")
    fitting.add_argument("--plot-out", help="figure path (default DATA.fit.png)")
    fitting.set_defaults(handler=_fit)

    section = commands.add_parser(
        "airfoil", help="the panel method's coefficients of one NACA 4-digit section"
    )
    section.add_argument("--thickness", type=float, default=12.0, help="%% chord (default 12)")
    section.add_argument("--camber", type=float, default=2.0, help="%% chord (default 2)")
    section.add_argument("--location", type=float, default=0.4,
                         help="location of maximum camber, fraction of chord (default 0.4)")
    section.add_argument("--alpha", type=float, default=0.0, help="angle of attack, deg")
    section.add_argument("--panels", type=int, default=160, help="panel count (even, >= 20)")
    section.add_argument("--closed-te", action="store_true",
                         help="the closed trailing edge (C = 0.1036) instead of the open one")
    section.add_argument("--any-section", action="store_true",
                         help="allow sections outside Table XV's limits (any the geometry "
                         "represents)")
    section.add_argument("--json", action="store_true",
                         help="print one JSON object with cl, cd, cm_le, cm_c4")
    section.add_argument("--plot", action="store_true", help="draw the section and its Cp")
    section.add_argument("--plot-out", help="figure path (default: the designation and "
                         "angle, e.g. naca_2412_alpha2.png)")
    section.set_defaults(handler=_airfoil)

    planform = commands.add_parser(
        "wing", help="the 3-D panel method's coefficients of one wing"
    )
    planform.add_argument("--span", type=float, default=10.0, help="m, tip to tip (default 10)")
    planform.add_argument("--root-chord", type=float, default=3.0, help="m (default 3)")
    planform.add_argument("--tip-chord", type=float, default=1.0, help="m (default 1)")
    planform.add_argument("--sweep", type=float, default=10.0,
                          help="leading-edge sweep, deg (default 10)")
    planform.add_argument("--alpha", type=float, default=3.0,
                          help="angle of attack, deg (default 3)")
    planform.add_argument("--root", default="2412", help="root section, NACA 4-digit (2412)")
    planform.add_argument("--tip", default="2412", help="tip section, NACA 4-digit (2412)")
    planform.add_argument("--dihedral", type=float, default=0.0, help="deg (default 0)")
    planform.add_argument("--twist", type=float, default=0.0,
                          help="tip relative to root, deg (default 0)")
    planform.add_argument("--n-chord", type=int, default=20,
                          help="panels per surface along the chord (default 20)")
    planform.add_argument("--n-span", type=int, default=10,
                          help="strips on the half span (default 10)")
    planform.add_argument("--any-shape", action="store_true",
                          help="allow planforms outside Table XXXIII's limits")
    planform.add_argument("--json", action="store_true",
                          help="print one JSON object with CL, CDi, CD_pressure, CL_CD, Cm")
    planform.add_argument("--plot", action="store_true",
                          help="draw the panels coloured by Cp and the span load")
    planform.add_argument("--plot-out", help="figure path (default: from the planform, e.g. "
                          "wing_b10_cr3_ct1_sweep10_alpha3.png)")
    planform.set_defaults(handler=_wing)

    simulation = commands.add_parser(
        "simulate", help="simulate the learned controllers of a pendulum run directory"
    )
    simulation.add_argument("run_dir", metavar="RUN_DIR")
    simulation.add_argument("--seconds", type=float, default=300.0,
                            help="simulated time in s (default 300)")
    simulation.add_argument("--seed", type=int, help="the run to draw (default: the median)")
    simulation.add_argument("--out", help="where to write the figures (default: RUN_DIR)")
    simulation.add_argument("--json", action="store_true", help="print one JSON object")
    simulation.add_argument("--quiet", action="store_true")
    simulation.set_defaults(handler=_simulate)

    reproduction_command.add_parser(commands)

    plot = commands.add_parser("plot", help="redraw the figures of a run directory")
    plot.add_argument("run_dir", metavar="RUN_DIR")
    plot.add_argument("--out", help="where to write the figures (default: the run directory)")
    plot.add_argument("--quiet", action="store_true")
    plot.set_defaults(handler=_plot)
    return top


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    """A warning as one line, ``mgap: warning: ...`` (no source line)."""
    text = str(message).splitlines()[0] if str(message) else category.__name__
    return f"mgap: warning: {text}\n"


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)

    if args.handler is not _list:
        runtime.configure()  # before the first JAX computation: the small-loop kernels
        runtime.enable_compilation_cache()

    try:
        with warnings.catch_warnings():
            warnings.formatwarning = _one_line_warning
            return args.handler(args)
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"mgap: error: {message}", file=sys.stderr)
        return 2
    except MemoryError:
        print("mgap: error: out of memory beyond the estimate checked before the run (lower "
              "run.seeds, aag.levels or refine problem.spacing less)", file=sys.stderr)
        return 2
    except OSError as error:  # the file system refused a write or a read
        text = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"mgap: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mgap: interrupted; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
