"""The dissertation's figures: the SPEC-RESULTS rows read them from reference.py; a run's
figures beside them."""

from mgap_jax.report.markdown import dissertation_lines
from mgap_jax.reproduction import cases, reference, spec


def _summary(name):
    rois = [{"lower": [10.0, 2.0], "upper": [12.0, 3.0]},
            {"lower": [16.5, 1.5], "upper": [18.0, 2.5]}]
    return {"name": name, "states_multi": 1935, "states_single": 100651,
            "median": {"episodes_used": 9600.0},
            "levels": [{"level": 1, "rois": [{"lower": [10, 0], "upper": [18, 5]}]},
                       {"level": 2, "rois": rois}]}


def test_compare_lines_the_regions_up_per_level():
    out = reference.compare(_summary("airfoil-aag-pc"))
    assert out["regions"]["2"]["dissertation"] == [[[10.0, 18.0], [2.0, 3.0]]]
    assert out["regions"]["2"]["this_run"] == [[[10.0, 12.0], [2.0, 3.0]],
                                               [[16.5, 18.0], [1.5, 2.5]]]
    assert out["regions"]["3"]["this_run"] == []  # the dissertation's level 3, none here
    assert out["states_single"] == {"dissertation": 100651, "this_run": 100651}
    assert out["episodes_used"] == {"dissertation": 10800, "this_run": 9600.0}
    text = "\n".join(dissertation_lines(out, ("% chord", "% chord")))
    assert "| 2 | 10-18 x 2-3 | 10-12 x 2-3; 16.5-18 x 1.5-2.5 |" in text
    assert "| 3 | 10-18 x 2.1-2.5 | none |" in text
    assert reference.compare(_summary("no-such-preset")) is None
    assert dissertation_lines(None) == []


def test_every_spec_row_reads_its_figures_from_reference(monkeypatch):
    for row in spec.SPEC_ROWS:
        assert row.chapter in cases.CHAPTERS, row.key
        assert row.reference in reference.REFERENCES, row.key
        read = row.references()
        assert read, row.key  # every row states at least one of the dissertation's figures
        for entry, figure in read:
            assert figure in reference.REFERENCES[entry], (row.key, entry, figure)
        assert "{" not in row.text and "}" not in row.text, row.key
    (row,) = [r for r in spec.SPEC_ROWS if r.key == "ch8/aag-pc"]
    assert row.text == ("AAG + PC: 8129 / 100651 states; 10800 / 15000 episodes (28 % fewer); "
                        "level 1 at 100 % within 200 but dpi kept it to 5000")
    # the number lives in reference.py only: the row follows it
    monkeypatch.setitem(reference.REFERENCES["airfoil-aag-pc"], "states_multi", 1234)
    assert row.text.startswith("AAG + PC: 1234 / 100651 states")
    (row,) = [r for r in spec.SPEC_ROWS if r.key == "ch10/thermals"]
    assert {entry for entry, _ in row.references()} == {"thermal-2d-multi",
                                                         "thermal-2d-multi-mgap", "thermal-3d"}
    assert "(a), (b), (d) of five (XLV)" in row.text
    (row,) = [r for r in spec.SPEC_ROWS if r.key == "ch4/rosenbrock-noisy"]
    assert row.text.endswith("0001111 (polynomial, degree 15), fitness 9.03e-7")
