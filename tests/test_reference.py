"""The dissertation's figures beside a run's."""

from mgap_jax.reproduction import reference


def test_spans_join_neighbouring_grid_values_only():
    values = [0.0, 0.5, 1.0, 1.5, 2.0, 0.5]
    mask = [True, True, False, True, True, True]
    assert reference.spans(values, mask, 0.5) == [[0.0, 0.5], [1.5, 2.0]]
    assert reference.spans(values, [False] * 6, 0.5) == []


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
    text = "\n".join(reference.markdown_lines(out, ("% chord", "% chord")))
    assert "| 2 | 10-18 x 2-3 | 10-12 x 2-3; 16.5-18 x 1.5-2.5 |" in text
    assert "| 3 | 10-18 x 2.1-2.5 | none |" in text
    assert reference.compare(_summary("no-such-preset")) is None
    assert reference.markdown_lines(None) == []
