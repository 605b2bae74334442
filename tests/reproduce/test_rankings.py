"""The ordering-with-a-margin logic of the Chapter 7 rankings, on hand-made numbers."""

from __future__ import annotations

import math

from reproduce.rankings import MetricRanking, Score, compare, ordering, relation, summary, tally


def test_relation_ties_within_the_larger_spread() -> None:
    assert relation(Score(1.0, 0.1), Score(2.0, 0.1)) == -1
    assert relation(Score(2.0, 0.1), Score(1.0, 0.1)) == 1
    assert relation(Score(1.0, 0.6), Score(1.5, 0.1)) == 0  # 0.5 apart, spread 0.6: a tie
    assert relation(Score(1.0, 0.5), Score(1.5)) == 0  # exactly the margin still ties
    assert relation(Score(1.0), Score(1.0)) == 0 and relation(Score(1.0), Score(1.0 + 1e-9)) == -1


def test_relation_never_settled_is_worst() -> None:
    assert relation(Score(math.inf), Score(5.0, 10.0)) == 1
    assert relation(Score(5.0), Score(math.inf)) == -1
    assert relation(Score(math.inf), Score(math.inf)) == 0


def test_ordering_text() -> None:
    scores = {"Balance": Score(0.5), "ZVB": Score(0.039, 0.009), "MRZVB": Score(0.031, 0.001)}
    assert ordering(scores) == "MRZVB ≈ ZVB < Balance"
    assert ordering({"a": Score(2.0), "b": Score(math.inf), "c": Score(1.0)}) == "c < a < b"


def test_compare_counts_the_thesis_pairs_reproduced() -> None:
    thesis = {"A": Score(1.0), "B": Score(2.0), "C": Score(3.0)}  # A < B < C: 3 strict pairs
    assert compare(thesis, {"A": Score(1.0), "B": Score(2.0), "C": Score(3.0)}) == (3, 3)
    assert compare(thesis, {"A": Score(3.0), "B": Score(2.0), "C": Score(1.0)}) == (0, 3)
    # B and C tie in the simulation: A < B and A < C reproduced, B < C not
    assert compare(thesis, {"A": Score(1.0), "B": Score(2.5, 0.6), "C": Score(3.0)}) == (2, 3)
    # a tie in the thesis is reproduced only by a tie
    tied = {"A": Score(1.0, 1.0), "B": Score(1.5)}
    assert compare(tied, {"A": Score(1.0, 1.0), "B": Score(1.2)}) == (1, 1)
    assert compare(tied, {"A": Score(1.0), "B": Score(1.2)}) == (0, 1)
    assert compare(thesis, {"A": Score(1.0), "B": Score(2.0)}) == (1, 1)  # only controllers in both


def test_tally_and_summary_line() -> None:
    one = MetricRanking(
        "7.3", "500 Hz", "m", {"A": Score(1.0), "B": Score(2.0)}, {"A": Score(1), "B": Score(2)}
    )
    two = MetricRanking(
        "7.3", "500 Hz", "n", {"A": Score(1.0), "B": Score(2.0)}, {"A": Score(3), "B": Score(2)}
    )
    assert tally([one, two]) == (1, 2)
    assert summary([one, two], "uncalibrated") == (
        "1 of 2 pairwise orderings of the thesis reproduced (50 %), uncalibrated"
    )


def test_calibration_residuals_in_units_of_the_thesis_spread() -> None:
    from reproduce.calibration import FLOORS, Target, cost, residuals

    target = Target(
        "ZVB", "zvb", {}, 0.02, {"overshoot": 0.5, "settling": 0.04, "steady": 0.02}, dict(FLOORS)
    )
    res = residuals(target, {"overshoot": 1.5, "settling": 0.03, "steady": 0.03})  # floors 1 %, 5 ms, 5 µm
    expected = {"overshoot": 1.0, "settling": -2.0, "steady": 2.0}
    assert all(abs(res[k] - v) < 1e-9 for k, v in expected.items())
    assert abs(cost([target], [{"overshoot": 1.5, "settling": 0.03, "steady": 0.03}]) - 9.0) < 1e-9
    assert residuals(target, None) == dict.fromkeys(FLOORS, 100.0)  # a diverged controller
