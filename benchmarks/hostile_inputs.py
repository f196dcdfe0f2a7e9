"""Hostile and bad inputs to the command, as a new user would try them (issue 19's classes).

Each input runs ``mgap`` in this process (``mgap_jax.cli.main``) in an empty directory and is
classified by what came back, judged against what it should be:

* ``refused``: exit 2, exactly one stderr line ``mgap: error: ...`` naming the flag or key the
  case expects, and nothing written;
* ``flagged``: exit 0 with ``--json`` output whose ``validity.ok`` is false and one warning line
  (physics outside the model's validity, asked for with ``--any-shape`` / ``--any-section``);
* ``traceback``: an exception escaped the command;
* ``wrong``: anything else (exit 0 where a refusal was due, a refusal naming another thing, a
  second line, files left behind): a silent wrong result or a misleading message.

Writes ``benchmarks/results/hostile_inputs.json`` (counts and every case's outcome). The cache
damage, staging, permission and batch-equality classes need a real run or a killed process and
are in ``tests/test_reliability_*.py``, ``tests/test_batch_equality.py`` and the config fuzz
(``tests/test_fuzz.py``: 200 cases in the fast suite, 2,000 in the slow one).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from qlearning_throughput import machine

from mgap_jax import cli
from mgap_jax.atomic import write_json_atomically

THERMAL = """[problem]
name = "thermal"
{extra}
[budget]
episodes = 200
"""


def _cases(work: Path) -> list[tuple[str, list[str], str, str]]:
    """``(name, argv, expected outcome, the text the message must contain)``."""
    garbage = work / "garbage.toml"
    garbage.write_bytes(bytes(range(256)) * 4)
    folder = work / "a-folder.toml"
    folder.mkdir()
    plots = work / "plots"
    plots.mkdir()
    a_file = work / "a-file"
    a_file.write_text("x")
    five = work / "five.csv"
    five.write_text("x1,x2,x3,x4,x5,y\n" + "\n".join(
        ",".join(f"{((i * 7 + j * 13) % 97) / 97:.4f}" for j in range(6)) for i in range(200)))

    def config(name, extra):
        path = work / f"{name}.toml"
        path.write_text(THERMAL.format(extra=extra))
        return str(path)

    out = str(work / "out")
    return [
        # sweep seed keys (the silent wrong results)
        ("sweep seed=0,7", ["sweep", "thermal-2d", "--grid", "seed=0,7", "--seeds", "1",
                            "--out", out], "refused", "seed"),
        ("sweep seeds=1,3", ["sweep", "thermal-2d", "--grid", "seeds=1,3", "--out", out],
         "refused", "seeds"),
        ("sweep run.seed", ["sweep", "thermal-2d", "--grid", "run.seed=0,7", "--out", out],
         "refused", "run.seed"),
        ("sweep run.seeds", ["sweep", "thermal-2d", "--grid", "run.seeds=1,3", "--out", out],
         "refused", "run.seeds"),
        ("sweep unknown key", ["sweep", "thermal-2d", "--grid", "nokey=1,2", "--out", out],
         "refused", "nokey"),
        ("sweep empty grid", ["sweep", "thermal-2d", "--grid", "alpha=", "--out", out],
         "refused", "alpha"),
        # physics outside the model
        ("wing dihedral 89", ["wing", "--json", "--dihedral", "89"], "refused", "--dihedral"),
        ("wing twist 40", ["wing", "--json", "--twist", "40"], "refused", "--twist"),
        ("wing any-shape dihedral 89", ["wing", "--json", "--any-shape", "--dihedral", "89"],
         "flagged", ""),
        ("wing any-shape sweep 89", ["wing", "--json", "--any-shape", "--sweep", "89"],
         "flagged", ""),
        ("wing any-shape span 1e-6", ["wing", "--json", "--any-shape", "--span", "1e-6"],
         "flagged", ""),
        ("wing any-shape tip 1e-6", ["wing", "--json", "--any-shape", "--tip-chord", "1e-6"],
         "flagged", ""),
        ("airfoil camber 9.5 location 0.001",
         ["airfoil", "--json", "--any-section", "--camber", "9.5", "--location", "0.001"],
         "flagged", ""),
        ("airfoil any-section alpha 20", ["airfoil", "--json", "--any-section", "--alpha", "20"],
         "flagged", ""),
        ("airfoil camber 9.5", ["airfoil", "--json", "--camber", "9.5"], "refused", "--camber"),
        ("airfoil alpha nan", ["airfoil", "--json", "--alpha", "nan"], "refused", "--alpha"),
        # sizes, estimated before anything is allocated
        ("run --seeds 1e20", ["run", "thermal-2d", "--seeds", "99999999999999999999", "--out",
                              out], "refused", "--seeds"),
        ("airfoil --panels 20000", ["airfoil", "--panels", "20000"], "refused", "--panels"),
        ("wing --n-chord 5000", ["wing", "--n-chord", "5000"], "refused", "--n-chord"),
        ("wing --n-chord 5000 any-shape", ["wing", "--any-shape", "--n-chord", "5000"],
         "refused", "--n-chord"),
        ("fit 200 points in 5-D", ["fit", str(five)], "refused", "--max-gene"),
        ("thermal spacing 1e-4", ["run", config("fine", "spacing = [1e-4, 1e-4]"), "--out", out],
         "refused", "problem.spacing"),
        ("thermal spacing 0", ["run", config("zero", "spacing = [0.0, 50.0]"), "--out", out],
         "refused", "spacing"),
        # integers past 32 bits and non-finite numbers
        ("run --seed 2^32", ["run", "thermal-2d", "--seed", "4294967296", "--out", out],
         "refused", "--seed"),
        ("run --seed -1", ["run", "thermal-2d", "--seed", "-1", "--out", out], "refused",
         "--seed"),
        ("run --episodes 2^31", ["run", "thermal-2d", "--episodes", "2147483648", "--out", out],
         "refused", "--episodes"),
        ("max_steps 2^31", ["run", config("steps", "[learning]\nmax_steps = 2147483648"),
                            "--out", out], "refused", "learning.max_steps"),
        ("chunk 2^31", ["run", config("chunk", "[learning]\nchunk = 2147483648"), "--out", out],
         "refused", "learning.chunk"),
        ("alpha inf", ["run", config("alpha", "[learning]\nalpha = inf"), "--out", out],
         "refused", "learning.alpha"),
        ("gamma nan", ["run", config("gamma", "[learning]\ngamma = nan"), "--out", out],
         "refused", "learning.gamma"),
        ("goal_reward 1e300", ["run", config("reward", "[learning]\ngoal_reward = 1e300"),
                               "--out", out], "refused", "learning.goal_reward"),
        ("boundary_reward -1e31", ["run", config("boundary",
                                                 "[learning]\nboundary_reward = -1e31"),
                                   "--out", out], "refused", "learning.boundary_reward"),
        ("levels 0", ["run", config("levels", "[aag]\nlevels = 0"), "--out", out], "refused",
         "aag.levels"),
        ("sweep --seeds 0", ["sweep", "thermal-2d", "--grid", "alpha=0.1,0.2", "--seeds", "0",
                             "--out", out], "refused", "--seeds"),
        # paths
        ("config is a directory", ["run", str(folder), "--out", out], "refused", "a-folder"),
        ("config is binary garbage", ["run", str(garbage), "--out", out], "refused",
         "garbage.toml"),
        ("config missing", ["run", str(work / "missing.toml"), "--out", out], "refused",
         "missing.toml"),
        ("--plot-out a directory", ["airfoil", "--plot", "--plot-out", str(plots)], "refused",
         "--plot-out"),
        ("--out under /sys", ["run", "thermal-2d", "--out", "/sys/mgap-out"], "refused", "--out"),
        ("--out under /proc", ["run", "thermal-2d", "--out", "/proc/mgap-out"], "refused",
         "--out"),
        ("sweep --out a file", ["sweep", "thermal-2d", "--grid", "alpha=0.1,0.2", "--out",
                                str(a_file)], "refused", "--out"),
        ("unknown preset", ["run", "no-such-preset", "--out", out], "refused", "no-such-preset"),
    ]


def _classify(argv, expected, words, work: Path) -> tuple[str, str]:
    before = {p for p in work.rglob("*")}
    stdout, stderr = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                code = cli.main(argv)
            except SystemExit as stop:  # argparse's own refusals
                code = stop.code
    except Exception as error:  # noqa: BLE001 - what this script counts
        return "traceback", f"{type(error).__name__}: {str(error).splitlines()[0][:200]}"
    err = [line for line in stderr.getvalue().splitlines() if line.strip()]
    written = sorted(str(p.relative_to(work)) for p in set(work.rglob("*")) - before)
    text = " | ".join(err)[:300]
    if expected == "refused":
        ok = (code == 2 and len(err) == 1 and err[0].startswith(("mgap: error: ", "usage:"))
              and words in err[0] and not written)
        if code == 2 and len(err) == 2 and err[0].startswith("usage:"):  # argparse: usage + one
            ok = words in err[1] and not written
        return ("refused" if ok else "wrong"), text + (f" (wrote {written})" if written else "")
    try:
        data = json.loads(stdout.getvalue())
    except json.JSONDecodeError:
        return "wrong", f"exit {code}, no JSON: {text}"
    ok = code == 0 and data.get("validity", {}).get("ok") is False and len(err) == 1
    return ("flagged" if ok else "wrong"), text


def main() -> int:
    os.environ.setdefault("MGAP_CACHE_DIR", "")
    os.environ.pop("MGAP_MEMORY_LIMIT", None)
    started = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cwd = os.getcwd()
        os.chdir(work)  # a default run directory would land here, and be counted as written
        try:
            for name, argv, expected, words in _cases(work):
                t0 = time.perf_counter()
                outcome, message = _classify(argv, expected, words, work)
                rows.append({"input": name, "argv": argv[:1] + [a.replace(tmp, "$TMP")
                                                                for a in argv[1:]],
                             "expected": expected, "outcome": outcome, "message":
                             message.replace(tmp, "$TMP"),
                             "seconds": round(time.perf_counter() - t0, 2)})
                print(f"{outcome:9s} {name}: {rows[-1]['message'][:110]}", flush=True)
        finally:
            os.chdir(cwd)
    counts = {kind: sum(r["outcome"] == kind for r in rows)
              for kind in ("refused", "flagged", "traceback", "wrong")}
    out = {"inputs": len(rows), **counts, "cases": rows, "machine": machine(),
           "wall_seconds": time.perf_counter() - started}
    path = Path(__file__).parent / "results" / "hostile_inputs.json"
    write_json_atomically(path, out)
    print(f"{len(rows)} inputs: {counts}; wrote {path}")
    return 0 if counts["traceback"] == counts["wrong"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
