"""`mgap reproduce`: the case table covers SPEC-RESULTS, whose rows read reference.py; report rows
and verdicts; resuming."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from mgap_jax.reproduction import (
    budgets,
    cases,
    command,
    comparison,
    reasons,
    reference,
    report,
    reproduce,
    rules,
    spec,
)
from mgap_jax.runs import presets


def _run_record(name, runs, **shared):
    """A hand-written record of a learning run (the fields of results.summary it reads)."""
    summary = {"name": name, **shared, "runs": runs, **runs[0]}
    return {"case": name, "kind": "run", "preset": name, "seeds": len(runs), "quick": False,
            "summary": summary, "extra": {}, "wall_seconds": 1.0}


def _level(level, episodes, rois=1, success=1.0, boxes=None, **fit):
    boxes = boxes or [([0.0, 0.0], [1.0, 1.0])] * rois
    return {"level": level, "episodes": episodes * rois, **fit,
            "rois": [{"lower": lo, "upper": hi, "episodes": episodes, "success": success,
                      "vertices": 441} for lo, hi in boxes]}


def _thermal_record():
    runs = []
    for seed, (first, second) in enumerate([(400, 400), (600, 400), (800, 600)]):
        used = first + second + 400
        runs.append({"seed": seed, "episodes_used": used, "episodes_allowed": 15000,
                     "episode_reduction": 1 - used / 15000, "final_success": 1.0,
                     "levels": [_level(1, first),
                                _level(2, second, boxes=[([0.0, 500.0], [200.0, 700.0])]),
                                _level(3, 400, boxes=[([40.0, 540.0], [160.0, 640.0])])]})
    return _run_record("thermal-2d", runs, states_multi=3337, states_single=251001,
                       pairs_multi=13348, pairs_single=1004004)


def _row(rows, label):
    (found,) = [r for r in rows if r["label"] == label]
    return (found["dissertation_text"], found["median"], found["range"], found["verdict"],
            found["reason"])


def test_every_spec_results_row_is_answered_by_a_case_with_a_check():
    keys = [row.key for row in spec.SPEC_ROWS]
    assert len(keys) == len(set(keys)) == 34
    answered = {}
    for case in cases.CASES:
        assert case.chapter in cases.CHAPTERS
        for check in case.checks:
            row = check.row or (case.rows[0] if case.rows else None)
            if row is not None:  # cases without a row are run for completeness
                assert row in case.rows, (case.name, check.label)
                answered.setdefault(row, []).append(case.name)
            assert check.rule in rules.RULES
            assert all(k in reasons.REASONS for k in (check.reason or "").split("+") if k)
            if check.ref is None:
                assert check.claim, (case.name, check.label)
            else:  # the dissertation's value comes from reference.py
                assert comparison.dissertation_value(case, check) is not None
    assert sorted(answered) == sorted(keys)
    assert [c.name for c in cases.select(["all"])] == [c.name for c in cases.CASES]


def test_every_preset_is_a_case_or_an_alias_of_one():
    run = {case.preset for case in cases.CASES if case.preset}
    assert set(presets.names()) == run | set(cases.ALIASES)
    assert set(cases.ALIASES.values()) <= run
    names = [case.name for case in cases.CASES]
    assert len(names) == len(set(names))


def test_the_report_of_a_learning_run_lines_its_figures_up_with_the_dissertation():
    case = cases.case_named("thermal-2d")
    rows = comparison.case_rows(case, _thermal_record())
    assert _row(rows, "multi-resolution states") == ("2539", "3337", "one value", "different",
                                                     "one-thermal")
    assert _row(rows, "single-resolution states") == ("251001", "251001", "one value", "within",
                                                      None)
    # 1200, 1400, 1800 episodes: the dissertation's 1600 lies in the range
    assert _row(rows, "episodes used") == ("1600", "1400", "1200 to 1800", "within", None)
    assert _row(rows, "episodes allowed") == ("15000", "15000", "15000 to 15000", "within", None)
    assert _row(rows, "reduction against the episodes allowed") == (
        "89.0 %", "90.7 %", "88.0 % to 92.0 %", "within", None)
    recorded = [r for r in rows if r["verdict"] == "recorded"]
    assert [r["label"] for r in recorded] == ["final success (multi-resolution controller)"]
    # the regions are the one-thermal MGAP case's (X.C.1.c), matched box by box
    rows = comparison.case_rows(cases.case_named("thermal-2d-mgap"), _thermal_record())
    assert _row(rows, "level 2 regions") == (
        "0-200 x 500-700", "0-200 x 500-700", "the same for every seed (1 of 1 matched (IoU "
        "1.00); 0 of ours unmatched, 0 larger than a coarse cell)", "within", None)
    assert _row(rows, "level 3 regions")[3] == "within"  # 40-160 x 540-640: IoU 0.83
    record = _thermal_record()
    for run in record["summary"]["runs"]:
        run["levels"][2]["rois"][0]["upper"] = [300.0, 640.0]  # IoU 100 / 260
    record["summary"]["levels"] = record["summary"]["runs"][0]["levels"]
    rows = comparison.case_rows(cases.case_named("thermal-2d-mgap"), record)
    assert _row(rows, "level 3 regions")[3] == "different"


def test_verdict_rules_at_their_edges():
    judge = rules.judge
    assert judge("fewer", 1600, [1200, 1200]) == "within"  # within 25 %
    assert judge("fewer", 1600, [800, 1000]) == "better"
    assert judge("fewer", 1600, [2400, 2600]) == "different"
    assert judge("fewer", 1600, [None, None]) == "different"  # never reached
    assert judge("count", 927, [3000]) == "different"
    assert judge("count", 927, [800, 1200]) == "within"
    assert judge("more", 0.89, [0.95, 0.96]) == "better"
    assert judge("more", 0.89, [0.86]) == "within"
    assert judge("success", 0.99, [0.975]) == "within"
    assert judge("success", [0.92, 0.96], [1.0, 0.99]) == "better"
    assert judge("success", [0.92, 0.96], [0.85, 0.8]) == "different"
    assert judge("at_most", 0.3, [0.2, 0.25, None]) == "different"  # one of three fell
    assert judge("at_most", 0.3, [0.2, 0.25, 0.3]) == "within"
    assert judge("about", -1.0, [-1.4]) == "within"
    assert judge("about", 8.0, [3.0]) == "different"
    assert judge("fitness", 6.48e-29, [1e-27, 3e-26]) == "within"  # both at round-off
    assert judge("fitness", 9.03e-7, [1.0e-6]) == "within"
    assert judge("fitness", 1.34e-26, [1.0e-6]) == "different"
    assert judge("genome", "0000010", ["0000010", "0000011", "0000010"]) == "within"
    assert judge("family", "linear RBF", [["1001111", "1011111"], ["1001110", "1001111"]]) \
        == "within"  # three linear of four
    assert judge("fails", None, [0.5, 0.7]) == "within"
    assert judge("partial", None, [0.99]) == "better"
    assert judge("ran", None, [0.9]) == "better"
    assert judge("met", None, [4], 10) == "within" and judge("met", None, [None], 10) == \
        "different"


def test_the_report_of_fits_studies_and_pendulum_runs():
    fit_runs = [{"seed": s, "genome": g, "fitness": f, "generations": 51, "parameters": 3}
                for s, (g, f) in enumerate([("0000010", 1.1e-6), ("0000010", 0.9e-6),
                                            ("0000011", 1.0e-6)])]
    noisy = {"case": "ch4-quadratic-noisy", "kind": "fit", "preset": None, "seeds": 3,
             "quick": False, "summary": {"kind": "fit", "runs": fit_runs}, "wall_seconds": 2.0}
    rows = comparison.case_rows(cases.case_named("ch4-quadratic-noisy"), noisy)
    assert _row(rows, "bit string") == ("0000010", "0000010 (2 of 3)", "0000011", "within", None)
    assert _row(rows, "fitness (MSE)") == ("1.34e-26", "1e-06", "9e-07 to 1.1e-06", "different",
                                           "printed")
    assert _row(rows, "generations") == ("51", "51", "51 to 51", "within", None)

    runs = [{"seed": s, "fell_300s": fell, "max_abs_theta_deg_after_5s": theta,
             "max_abs_theta_dot_deg_after_5s": rate}
            for s, (fell, theta, rate) in enumerate([(False, 0.2, 0.4), (True, None, None),
                                                     (False, 0.25, 0.6)])]
    pendulum = {"case": "pendulum-aag", "kind": "dynamic", "preset": "pendulum-aag", "seeds": 3,
                "quick": False, "wall_seconds": 5.0, "extra": {},
                "summary": {"runs": runs, "episodes_per_level": 5000, "levels": [{}, {}, {}]}}
    rows = comparison.case_rows(cases.case_named("pendulum-aag"), pendulum)
    # one of three fell: a bound needs 7 of 8 (here 3 of 3) seeds
    assert _row(rows, "max |theta| after 5 s of 300 s (deg)") == (
        "<= 0.3", "0.25", "0.2 to fell (2 of 3 seeds keep it)", "different", "pendulum")
    assert _row(rows, "max |theta_dot| after 5 s (deg/s)") == (
        "<= 0.5", "0.6", "0.4 to fell (1 of 3 seeds keep it)", "different", "pendulum")
    assert _row(rows, "runs that fell within 300 s") == ("<= 0", "1", "one value", "different",
                                                         "pendulum")
    text = report.markdown(report.report({"pendulum-aag": pendulum},
                                         [cases.case_named("pendulum-aag")], {}))
    assert "| max \\|theta\\| after 5 s of 300 s (deg) | <= 0.3 | 0.25 | 0.2 to fell (2 of 3 " \
        "seeds keep it) | different | The pendulum's" in text

    variants = [{"name": h, "non_goal_states": n} for h, n in
                zip(cases.SPACINGS, (3379, 530, 150, 45), strict=True)]
    schedules = ["100 % exploration", "anneal epsilon", "anneal epsilon and gamma"]
    results = [{"problem": h, "learning": learning, "final_success": [1.0, 0.98],
                "episodes_to_90": [200, 200],
                "episodes_to_95": [{"anneal epsilon": 400}.get(learning, 2000), 600]}
               for h in cases.SPACINGS for learning in schedules]
    study = {"case": "airfoil-spacing", "kind": "study", "preset": "airfoil-spacing", "seeds": 2,
             "quick": False, "wall_seconds": 9.0,
             "summary": {"budget_episodes": 5000, "problem_variants": variants,
                         "learning_variants": [{"name": n} for n in schedules],
                         "results": results, "series": []}}
    rows = comparison.case_rows(cases.case_named("airfoil-spacing"), study)
    assert _row(rows, "non-goal states, h = 0.50") == ("153", "150", "one value", "within", None)
    assert _row(rows, "annealed epsilon, h = 1.00: episodes to 95 % success") == (
        "200", "500", "400 to 600", "different", "goal-region")
    # fewer episodes, but the variants' goal fraction is not known: not comparable
    assert _row(rows, "annealed epsilon: episodes until every spacing reaches 95 %") == (
        "800", "500", "400 to 600", "not comparable", "goal-region")
    assert _row(rows, "the fastest exploration schedule") == (
        "anneal epsilon", "anneal epsilon", "medians over the seeds", "within", None)
    for row in results:  # every schedule at its first pause: a tie, which includes annealing
        row["episodes_to_95"] = [200, 200]
    rows = comparison.case_rows(cases.case_named("airfoil-spacing"), study)
    assert _row(rows, "the fastest exploration schedule")[1:4] == (
        "100 % exploration, anneal epsilon, anneal epsilon and gamma (tied)",
        "medians over the seeds", "different")  # a tie is no match


def test_a_report_and_its_markdown_from_a_fixed_set_of_records():
    chosen = [cases.case_named("thermal-2d"), cases.case_named("thermal-2d-pc")]
    records = {"thermal-2d": _thermal_record()}
    data = report.report(records, chosen, {"arguments": {"chapters": ["ch10"], "seeds": 3,
                                                          "quick": False}},
                         failures={"thermal-2d-pc": "ValueError: boom"})
    first, second = data["cases"]
    assert first["verdicts"] == {"within": 5, "better": 0, "different": 2, "not comparable": 0}
    assert second["verdicts"] == {"within": 0, "better": 0, "different": 0, "not comparable": 0,
                                  "not run": 2}
    rows = {r["key"]: r for r in data["spec_rows"]}
    assert rows["ch10/one-aag-pc"]["cases"][0]["case"] == "thermal-2d"
    assert rows["ch10/one-pc"]["cases"][0]["verdicts"] == {"not run": 2}
    assert "ch4/generations" not in rows  # only the chapters asked
    text = report.markdown(data)
    assert "| episodes used | 1600 | 1400 | 1200 to 1800 | within |  |" in text
    assert "| multi-resolution states | 2539 | 3337 | one value | different | The single " \
        "thermal" in text
    assert "failed: ValueError: boom" in text
    json.dumps(data, allow_nan=False)  # strict JSON


class _Interrupt(BaseException):
    """Stands for Ctrl-C in the middle of a case."""


def _cheap_runner(calls, fail_on=None):
    def runner(case, seeds, quick, directory, *, figures=True, progress=None):
        calls.append(case.name)
        if case.name == fail_on:
            (directory / "partial.txt").write_text("half")
            raise _Interrupt
        (directory / "figure.png").write_bytes(b"png")
        runs = [{"seed": s, "episodes_used": 400 + 200 * s, "episodes_allowed": 5000,
                 "episode_reduction": 1 - (400 + 200 * s) / 5000, "final_success": 1.0,
                 "levels": [_level(1, 400 + 200 * s)]} for s in range(seeds)]
        record = _run_record(case.preset, runs, states_multi=441, states_single=441,
                             pairs_multi=1764, pairs_single=1764)
        record["seeds"] = seeds
        return record
    return runner


def _timeless(data):
    out = {k: v for k, v in data.items() if k not in ("wall_seconds", "machine")}
    return json.loads(json.dumps(out))


def test_an_interrupted_reproduction_reruns_only_the_unfinished_cases(tmp_path):
    chosen = [cases.case_named(n) for n in ("thermal-2d-pc", "thermal-2d-multi-pc",
                                            "thermal-2d")]
    whole = reproduce.reproduce(["ch10"], 2, tmp_path / "whole", runner=_cheap_runner([]),
                                cases=chosen)
    calls = []
    out = tmp_path / "r"
    with pytest.raises(_Interrupt):
        reproduce.reproduce(["ch10"], 2, out, runner=_cheap_runner(calls, "thermal-2d-multi-pc"),
                            cases=chosen)
    assert calls == ["thermal-2d-pc", "thermal-2d-multi-pc"]
    assert sorted(p.name for p in (out / "cases").iterdir()) == ["thermal-2d-pc"]  # no debris
    assert not (out / "report.md").exists()
    calls.clear()
    resumed = reproduce.reproduce(["ch10"], 2, out, runner=_cheap_runner(calls), cases=chosen)
    assert calls == ["thermal-2d-multi-pc", "thermal-2d"]
    assert _timeless(resumed) == _timeless(whole)
    assert resumed["cases"][0]["images"] == ["cases/thermal-2d-pc/figure.png"]
    calls.clear()
    again = reproduce.reproduce(["ch10"], 2, out, runner=_cheap_runner(calls), cases=chosen)
    assert calls == []  # everything finished: nothing is run again
    assert _timeless(again) == _timeless(whole)
    assert json.loads((out / "report.json").read_text())["verdicts"] == whole["verdicts"]


def test_bad_input_is_one_line_with_status_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "r"
    assert command.main(["ch5", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == ("mgap: error: chapter: expected all or one of "
                                               "ch4, ch7, ch8, ch9, ch10, got 'ch5'")
    assert command.main(["ch7", "--seeds", "0", "--out", str(out)]) == 2
    assert "--seeds: expected a positive number" in capsys.readouterr().err
    assert not out.exists()
    out.mkdir()
    (out / "reproduce.json").write_text(json.dumps(
        {"spec": reproduce.asked(["ch7"], 8, False)}))
    assert command.main(["ch8", "--seeds", "8", "--out", str(out), "--quiet"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "holds a different reproduction (ch7, 8 seeds)" in error
    assert sorted(p.name for p in out.iterdir()) == ["reproduce.json"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("x")
    assert command.main(["ch7", "--out", str(other)]) == 2
    assert "is not a reproduction directory" in capsys.readouterr().err


def test_quick_configurations_cut_the_budgets_and_keep_the_preset():
    case = cases.case_named("pendulum-aag")
    config = budgets.case_config(case, 2, quick=True)
    assert config.run.seeds == 2 and config.budget.episodes == budgets.QUICK_EPISODES == 600
    assert config.learning.epsilon_episodes == 480  # annealed over 80 % of the budget
    full = budgets.case_config(case, 8)
    assert full.run.seeds == 8 and full.budget.episodes == 5000
    assert full.learning == presets.load("pendulum-aag").learning
    q = budgets.case_config(cases.case_named("airfoil-q-cl"), 2, quick=True)
    assert q.run.q_snapshots == (200,) and q.pc.rollouts == 200
    ga = budgets.case_config(cases.case_named("wing-mgap"), 2, quick=True).ga
    assert (ga.max_gene, ga.max_basis) == (3, 100)
    assert budgets.case_config(cases.case_named("wing-mgap"), 8).ga.max_gene == 6
    assert reference.REFERENCES["wing-ga-pc"]["episodes_used"] == 800
    assert reference.REFERENCES["wing-ga-pc"]["episodes_allowed"] == 5000


@pytest.mark.slow  # about 4 s here (2 cores)
def test_the_command_is_registered_on_mgap_and_runs_on_its_own():
    top = argparse.ArgumentParser(prog="mgap")
    parser = command.add_parser(top.add_subparsers(dest="command"))
    flags = {a.dest: a.option_strings for a in parser._actions}
    assert flags == {"help": ["-h", "--help"], "chapters": [], "seeds": ["--seeds"],
                     "out": ["--out"], "quick": ["--quick"], "no_figures": ["--no-figures"],
                     "quiet": ["--quiet"]}
    args = top.parse_args(["reproduce", "ch7", "--out", "d", "--quick"])
    assert (args.chapters, args.out, args.quick, args.seeds) == (["ch7"], "d", True, None)
    assert args.handler.__module__ == "mgap_jax.reproduction.command"
    alone = subprocess.run([sys.executable, "-m", "mgap_jax.reproduction", "--help"],
                           capture_output=True, text=True, check=True).stdout
    assert alone == parser.format_help()  # python -m mgap_jax.reproduction: the same command
