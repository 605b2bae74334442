"""Controller rankings with a margin: the thesis's ordering of controllers on a metric beside the
simulation's, where a difference smaller than the repeats' spread is a tie.

Every metric is "lower is better" (overshoot, settling time, |steady-state error|, deviations, RMSE).
A controller's ``Score`` is the mean over its repeats and their spread (the population standard
deviation (7.4) of the same quantity; 0 where only one number exists, such as a printed deviation).
Two controllers tie when their means differ by no more than the larger of their two spreads. A run
that never settled or diverged scores ``inf`` (worse than any number; two of them tie).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from reproduce.report import table

__all__ = ["MetricRanking", "Score", "compare", "markdown", "ordering", "relation", "summary", "tally"]


@dataclass(frozen=True)
class Score:
    """A controller's mean on one metric and the spread of its repeats (same unit; ``mean`` may be inf)."""

    mean: float
    spread: float = 0.0


def relation(a: Score, b: Score) -> int:
    """-1 if ``a`` is better (lower) than ``b`` by more than the margin, +1 if worse, 0 for a tie.

    The margin is the larger of the two spreads."""
    if math.isinf(a.mean) or math.isinf(b.mean):
        return 0 if math.isinf(a.mean) and math.isinf(b.mean) else (1 if math.isinf(a.mean) else -1)
    if abs(a.mean - b.mean) <= max(a.spread, b.spread):
        return 0
    return -1 if a.mean < b.mean else 1


def ordering(scores: Mapping[str, Score]) -> str:
    """The controllers from best to worst, ``<`` between neighbours that differ beyond the margin and
    ``≈`` between those that tie."""
    names = sorted(scores, key=lambda k: scores[k].mean)
    if not names:
        return ""
    text = names[0]
    for prev, name in itertools.pairwise(names):
        text += (" ≈ " if relation(scores[prev], scores[name]) == 0 else " < ") + name
    return text


def compare(thesis: Mapping[str, Score], sim: Mapping[str, Score]) -> tuple[int, int]:
    """How many of the thesis's pairwise relations (better, worse or tie) the simulation reproduces, of
    how many pairs (controllers present in both)."""
    names = [k for k in thesis if k in sim]
    pairs = list(itertools.combinations(names, 2))
    same = sum(relation(thesis[a], thesis[b]) == relation(sim[a], sim[b]) for a, b in pairs)
    return same, len(pairs)


@dataclass(frozen=True)
class MetricRanking:
    """One metric of one table (at one rate or set point): both orderings and the pairs reproduced."""

    table: str
    case: str  # e.g. "500 Hz" or "1 µm"
    metric: str
    thesis: dict[str, Score]
    sim: dict[str, Score]

    @property
    def reproduced(self) -> tuple[int, int]:
        """(pairs reproduced, pairs)."""
        return compare(self.thesis, self.sim)


def tally(rankings: Sequence[MetricRanking]) -> tuple[int, int]:
    """Pairs reproduced and pairs, summed over ``rankings``."""
    counts = [r.reproduced for r in rankings]
    return sum(c[0] for c in counts), sum(c[1] for c in counts)


def summary(rankings: Sequence[MetricRanking], label: str) -> str:
    """The one-line ordering summary: x of y pairwise orderings reproduced, with its label."""
    same, total = tally(rankings)
    share = f" ({same / total * 100:.0f} %)" if total else ""
    return f"{same} of {total} pairwise orderings of the thesis reproduced{share}, {label}"


def markdown(rankings: Sequence[MetricRanking]) -> str:
    """The rankings as a markdown table, one row per table, case and metric."""
    rows = []
    for r in rankings:
        same, total = r.reproduced
        rows.append([r.table, r.case, r.metric, ordering(r.thesis), ordering(r.sim), f"{same}/{total}"])
    return table(["table", "case", "metric", "thesis", "simulation", "pairs reproduced"], rows)
