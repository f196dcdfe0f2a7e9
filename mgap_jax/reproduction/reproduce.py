"""A reproduction: every case of the chapters asked, run into one directory, and its report.

``mgap reproduce [all|ch4|ch7|ch8|ch9|ch10] --seeds N --out DIR [--quick]``
(:mod:`mgap_jax.reproduction.command`) calls :func:`reproduce`, which runs the cases of
:data:`mgap_jax.reproduction.cases.CASES` for the chapters asked, each as one batch of ``N``
seeds (:func:`mgap_jax.reproduction.runner.run_case`), and writes the report
(:mod:`mgap_jax.reproduction.report`) that lines every figure of SPEC-RESULTS up against the
dissertation's value.

The directory:

=======================  =========================================================================
``reproduce.json``        what was asked (chapters, seeds, ``--quick``) and the machine; a rerun
                          with other arguments into the same directory is refused
``cases/NAME/``           one finished case: its run, study or fit directory (``summary.json`` or
                          ``study.json``, the arrays, the figures, ``report.md``) and
                          ``case.json`` (the record the report is made from). It is written into a
                          temporary directory and renamed into place, so a case is there whole or
                          not at all; a rerun skips it
``report.md``             the summary table, the SPEC-RESULTS rows, per case its figures beside
                          the dissertation's with the verdicts, and the run's figures
``report.json``           the same, machine-readable
=======================  =========================================================================

A case that fails is reported with its error and the others go on; a rerun tries it again. The
physics tables come from the problems' on-disk caches (the airfoil's and the wing's coefficient
tables) and the compiled programs from the command's compilation cache, so a rerun computes
neither again. ``--quick`` runs two seeds with reduced budgets
(:func:`mgap_jax.reproduction.runner.case_config`): a smoke test of the whole chain, whose
verdicts are not a reproduction.

(This module keeps the name of the single module the package was split from; it now holds only
the directory and the loop over its cases.)
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax

from mgap_jax.atomic import (
    dumps_json,
    write_atomically,
    write_file_atomically,
)
from mgap_jax.reproduction.cases import CHAPTERS, Case, select
from mgap_jax.reproduction.report import markdown, report
from mgap_jax.reproduction.runner import run_case

VERSION = 1  # of reproduce.json's spec: a directory of another version is not continued


def asked(chapters: Sequence[str], seeds: int, quick: bool) -> dict[str, Any]:
    """The reproduction's spec (``reproduce.json``): the chapters in the table's order, the
    seeds, ``--quick``."""
    order = [c for c in CHAPTERS if c in set(chapters) or "all" in chapters]
    return {"version": VERSION, "chapters": order, "seeds": seeds, "quick": bool(quick)}


def check_arguments(chapters: Sequence[str], seeds: int, out: Path, quick: bool) -> dict:
    """Validate what was asked before anything is written; returns the reproduction's spec.

    Raises:
      ValueError: an unknown chapter or fewer than one seed.
      FileExistsError: ``out`` holds something other than this reproduction.
    """
    select(chapters)
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"--seeds: expected a positive number of seeds, got {seeds}")
    spec = asked(chapters, seeds, quick)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out: {out} exists and is not a directory")
    stored = out / "reproduce.json"
    if stored.is_file():
        try:
            previous = json.loads(stored.read_text()).get("spec")
        except (OSError, ValueError):
            previous = None
        if previous != spec:
            what = _spec_text(previous)
            raise FileExistsError(f"--out: {out} holds a different reproduction ({what}); use "
                                  "another directory")
    elif out.is_dir() and any(out.iterdir()):
        raise FileExistsError(f"--out: {out} exists and is not a reproduction directory")
    return spec


def _spec_text(spec: Mapping[str, Any] | None) -> str:
    if not isinstance(spec, Mapping):
        return "unreadable reproduce.json"
    return (f"{' '.join(spec.get('chapters', []))}, {spec.get('seeds')} seeds"
            f"{', quick' if spec.get('quick') else ''}")


def load_record(directory: Path) -> dict[str, Any] | None:
    """A finished case's record (``case.json``), or ``None`` when it is not finished."""
    path = Path(directory) / "case.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _images(directory: Path) -> list[str]:
    """The figures a finished case's directory holds (the report links them)."""
    return sorted(p.name for p in Path(directory).glob("*.png"))


#: ``runner(case, seeds, quick, directory, *, figures, progress) -> record``
Runner = Callable[..., dict]


def reproduce(chapters: Sequence[str], seeds: int, out: str | Path, *, quick: bool = False,
              figures: bool = True, progress: Any = None, runner: Runner = run_case,
              cases: Sequence[Case] | None = None) -> dict[str, Any]:
    """Run every case of ``chapters`` with ``seeds`` seeds into ``out`` and write the report.

    A case already finished in ``out`` (``cases/NAME/case.json``) is not run again; a case that
    fails is reported with its error and the others go on (a rerun tries it again).

    Args:
      chapters: ``["all"]`` or chapters of :data:`CHAPTERS`.
      seeds: seeds per case, learned as one batch.
      out: the reproduction directory.
      quick: reduced budgets (:func:`mgap_jax.reproduction.runner.case_config`).
      figures: draw the runs' figures.
      progress: a :class:`mgap_jax.runs.progress.CaseBar` (or ``None``).
      runner: runs one case (:func:`mgap_jax.reproduction.runner.run_case`; tests pass a
        cheaper one).
      cases: the cases to run (default: :func:`mgap_jax.reproduction.cases.select` of
        ``chapters``).

    Returns:
      The report (as ``report.json``).
    """
    began = time.perf_counter()
    out = Path(out)
    spec = check_arguments(chapters, seeds, out, quick)
    cases = list(cases) if cases is not None else select(chapters)
    info = machine()
    stored = out / "reproduce.json"
    if not stored.is_file():
        write_file_atomically(stored, dumps_json({
            "spec": spec, "cases": [c.name for c in cases], "machine": info,
            "started": time.strftime("%Y-%m-%d %H:%M:%S")}))
    (out / "cases").mkdir(exist_ok=True)
    records: dict[str, dict] = {}
    failures: dict[str, str] = {}
    images: dict[str, list[str]] = {}
    if progress is not None:
        progress.start(len(cases))
    for case in cases:
        target = out / "cases" / case.name
        record = load_record(target)
        if record is None:
            if target.exists():  # not finished (cannot happen through the rename; be safe)
                shutil.rmtree(target)
            if progress is not None:
                progress.case(case.name)
            kept: dict[str, Any] = {}

            def fill(staging: Path, case=case, kept=kept) -> None:
                kept["record"] = runner(case, seeds, quick, staging, figures=figures,
                                        progress=progress)
                (staging / "case.json").write_text(dumps_json(kept["record"]))

            try:
                write_atomically(target, fill)  # renamed into place once complete
                record = kept["record"]
            except Exception as error:  # noqa: BLE001 - one failed case must not stop the rest
                first = str(error).splitlines()[0] if str(error) else ""
                failures[case.name] = f"{type(error).__name__}: {first}"
                record = None
        if record is not None:
            records[case.name] = record
            images[case.name] = _images(target)
        if progress is not None:
            progress.done(case.name, failed=case.name in failures)
    meta = {"arguments": {"chapters": spec["chapters"], "seeds": seeds, "quick": quick},
            "machine": info, "wall_seconds": time.perf_counter() - began,
            "cases_seconds": sum(r["wall_seconds"] for r in records.values()),
            "failed": failures}
    data = report(records, cases, meta, failures, images)
    write_file_atomically(out / "report.json", dumps_json(data))
    write_file_atomically(out / "report.md", markdown(data))
    return data


def machine() -> dict[str, Any]:
    """Where the reproduction ran: platform, CPUs, Python, JAX and its devices."""
    return {"platform": platform.platform(), "processor": platform.processor() or
            platform.machine(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "jax": jax.__version__, "devices": [str(d) for d in jax.devices()]}
