"""The reproduction's verdict rules on fixed figures: each strict case the issue names (a wide
range that used to pass, a seed that missed, a split region, a tie, a limit most seeds miss, a
better figure on a problem that is not the dissertation's)."""

from __future__ import annotations

import pytest

from mgap_jax.reproduction import cases, comparison, rules
from mgap_jax.reproduction.rules import judge, judge_detail


def test_a_median_far_from_the_value_is_not_within_however_wide_our_range():
    # thermal-2d-multi-mgap level-3 episodes per region: median 4,100 against 400; the seeds'
    # range 400-5,000 contains 400 and used to pass
    seeds = [400, 3800, 4000, 4100, 4100, 4600, 5000, 5000]
    assert judge("fewer", 400, seeds) == "different"
    assert judge("count", 400, seeds) == "different"
    assert judge("fewer", 400, [300, 400, 450, 480]) == "within"  # within 25 %
    assert judge("fewer", 1600, [800, 1000]) == "better"
    assert judge("count", [1200, 1600], [1500, 1550]) == "within"  # a stated range
    assert judge("count", [1200, 1600], [1100, 1700]) == "within"  # the median, 1400, inside
    assert judge("count", [1200, 1600], [1100, 1700, 1000]) == "different"  # median 1100


def test_a_seed_that_misses_a_milestone_is_a_miss_and_is_counted():
    outcome = judge_detail("fewer", 1600, [1200, None, None, 1300, None, None, 1400, 1500])
    assert outcome.verdict == "different"  # the median is a miss
    assert outcome.detail == "4 of 8 seeds reached it"
    outcome = judge_detail("fewer", 1600, [1200, 1300, 1400, 1500, 1600, 1700, 1800, None])
    assert outcome.verdict == "within" and outcome.detail == "7 of 8 seeds reached it"
    assert judge_detail("fewer", 1600, [1500, 1600]).detail is None


def test_regions_are_matched_box_by_box():
    theirs = [[[10.0, 18.0], [2.0, 3.0]]]
    split = [[[10.0, 12.0], [2.0, 3.0]], [[16.5, 18.0], [2.0, 3.0]]]  # the union is theirs
    assert judge("regions", theirs, [split], 0.5) == "different"
    assert judge("regions", theirs, [[[[10.0, 17.5], [2.0, 3.0]]]], 0.5) == "within"
    # matched, but a second box of ours larger than a coarse cell is left over
    extra = [[[10.0, 17.5], [2.0, 3.0]], [[12.0, 14.0], [0.0, 1.0]]]
    assert judge("regions", theirs, [extra], 0.5) == "different"
    small = [[[10.0, 17.5], [2.0, 3.0]], [[12.0, 12.4], [0.0, 0.4]]]  # within one cell
    assert judge("regions", theirs, [small], 0.5) == "within"
    assert rules.box_iou([[0, 2], [0, 2]], [[1, 3], [0, 2]]) == pytest.approx(1 / 3)


def test_a_tie_is_no_match():
    assert judge("best", "anneal epsilon", [["anneal epsilon", "100 % exploration"]]) == \
        "different"
    assert judge("best", "anneal epsilon", [["anneal epsilon"]]) == "within"
    assert judge("family", "linear RBF", [["1001111", "1011111"]]) == "different"  # 1 vs 1
    assert judge("family", "linear RBF", [["1001111", "1011111"], ["1001110"]]) == "within"
    assert judge("family", ["linear RBF", "cubic RBF"], [["1011111", "1011110"]]) == "within"
    assert judge("genome", "0000010", ["0000010", "0000011"]) == "different"
    assert judge("genome", "0000010", ["0000010", "0000011", "0000010"]) == "within"


def test_a_limit_needs_seven_of_eight_seeds():
    # pendulum-q |theta| <= 2 deg: three of eight seeds at 2.17, 4.71 and 5.24 deg; the median
    # kept it and used to pass
    seeds = [0.9, 1.2, 1.4, 1.6, 1.9, 2.17, 4.71, 5.24]
    outcome = judge_detail("at_most", 2.0, seeds)
    assert outcome.verdict == "different" and outcome.detail == "5 of 8 seeds keep it"
    assert judge("at_most", 2.0, [0.9, 1.2, 1.4, 1.6, 1.9, 1.95, 1.99, 5.24]) == "within"
    assert judge("at_most", 0.3, [0.2, 0.25, None]) == "different"  # one fell of three
    assert judge("at_most", 0, [0]) == "within"  # one count (the runs that fell)


def test_reductions_fitnesses_and_positions_are_judged_on_the_median():
    assert judge("more", 0.89, [0.80, 0.95, 0.96]) == "better"
    assert judge("more", 0.89, [0.80, 0.81, 0.99]) == "different"  # 0.89 in the range only
    assert judge("more", 0.89, [0.86]) == "within"
    assert judge("fitness", 9.03e-7, [1.0e-6]) == "within"
    assert judge("fitness", 9.03e-7, [1e-8, 1e-8, 1e-3]) == "better"  # not the range
    assert judge("fitness", 6.48e-29, [1e-27, 3e-26]) == "within"  # both at round-off
    assert judge("near", 2.4, [2.47], 0.1) == "within"
    assert judge("near", 2.4, [2.55], 0.1) == "different"
    assert judge("success", 0.99, [0.975]) == "within"
    assert judge("success", [0.92, 0.96], [1.0, 0.99]) == "better"


def test_the_refined_thermals_are_those_inside_our_finest_regions():
    value = {"refined": ["a", "c"], "positions": {"a": [[100, 100]], "b": [[500, 500]],
                                                   "c": [[800, 200], [900, 900]]}}
    boxes = [[[50.0, 150.0], [50.0, 150.0]], [[850.0, 950.0], [850.0, 950.0]]]
    outcome = judge_detail("thermals", value, [boxes])
    assert outcome.verdict == "within" and outcome.detail == "here a, c; there a, c"
    assert judge("thermals", value, [boxes[:1]]) == "different"


def test_every_rule_prints_its_docstring_and_unknown_rules_are_refused():
    texts = rules.rule_texts()
    assert list(texts) == list(rules.RULES)  # the report lists them in the table's order
    for name, text in texts.items():
        assert text and "\n" not in text, name
    assert "7 of 8" in texts["at_most"]
    with pytest.raises(ValueError, match="rule: unknown rule 'nearly'"):
        judge("nearly", 1, [1])
    with pytest.raises(ValueError, match="rule: unknown rule 'nearly'"):
        judge_detail("nearly", 1, [1])


@pytest.mark.parametrize("name", list(rules.RULES))
def test_judge_chooses_each_rule_function_by_its_name(name, monkeypatch):
    assert rules.RULES[name].__name__ == name  # the table names each rule's own function
    calls = []

    def spy(value, values, param=None):
        calls.append((value, values, param))
        return rules.Verdict("spied", name)

    monkeypatch.setitem(rules.RULES, name, spy)
    assert judge_detail(name, 7, (1, None), 0.5) == rules.Verdict("spied", name)
    assert judge(name, 7, [2]) == "spied"
    assert calls == [(7, [1, None], 0.5), (7, [2], None)]  # the values as a list


def test_every_check_of_the_case_table_names_a_rule_of_the_table():
    used = {check.rule for case in cases.CASES for check in case.checks}
    assert used <= set(rules.RULES)


def _airfoil_record(goal_states: int, vertices: int = 4131) -> dict:
    rois = [{"lower": [10.0, 0.0], "upper": [18.0, 5.0], "vertices": vertices,
             "pseudo_goals": goal_states, "episodes": 5000, "success": 1.0}]
    run = {"episodes_used": 5000, "episodes_allowed": 5000, "final_success": 1.0,
           "levels": [{"level": 1, "episodes": 5000, "rois": rois}]}
    summary = {"states_multi": vertices, "states_single": vertices, "levels":
               [{"level": 1, "rois": rois}], "runs": [run, run],
               "problem_details": {"state_names": ["thickness", "camber"]}}
    extra = {"episodes_to": {"1": {"90": [300, 400], "95": [500, 600], "98": [700, 800],
                                   "99": [900, 1000]}}, "goal_regions": 1}
    return {"case": "airfoil-q-cl", "kind": "run", "preset": "airfoil-q-cl", "seeds": 2,
            "quick": False, "summary": summary, "extra": extra, "wall_seconds": 1.0}


def test_a_better_figure_on_a_larger_goal_region_is_not_comparable():
    case = cases.case_named("airfoil-q-cl")
    rows = {r["label"]: r for r in comparison.case_rows(case, _airfoil_record(3149))}
    row = rows["episodes to 90 % success"]
    assert row["verdict"] == "not comparable"  # 350 against 1600, but 76 % goal against 18 %
    assert "76 % here against 18 % there" in row["reason_text"]
    assert "76 %" in row["reason_text"].split("Not comparable")[1]  # the measured fact
    # the same figures on a goal region of the dissertation's size: better
    rows = {r["label"]: r for r in comparison.case_rows(case, _airfoil_record(800))}
    assert rows["episodes to 90 % success"]["verdict"] == "better"


def test_reasons_quote_what_was_measured_and_chance_only_where_seeds_disagree():
    runs = [{"seed": s, "genome": "0000011", "fitness": 1e-6, "generations": 51,
             "parameters": 4} for s in range(3)]
    record = {"case": "ch4-quadratic-noisy", "kind": "fit", "preset": None, "seeds": 3,
              "quick": False, "summary": {"kind": "fit", "runs": runs}, "wall_seconds": 1.0}
    rows = comparison.case_rows(cases.case_named("ch4-quadratic-noisy"), record)
    (genome,) = [r for r in rows if r["label"] == "bit string"]
    assert genome["verdict"] == "different"
    assert "ga-ranked" in genome["reason"] and "ga-chance" not in genome["reason"]
    assert "all 3 the same" in genome["reason_text"]
    runs[1]["genome"] = "0000100"
    rows = comparison.case_rows(cases.case_named("ch4-quadratic-noisy"), record)
    (genome,) = [r for r in rows if r["label"] == "bit string"]
    assert "ga-chance" in genome["reason"] and "2 of 3" in genome["reason_text"]
