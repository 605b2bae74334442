"""The loop threads' pacer: never early, and its sleep margin stays within its bounds."""

from __future__ import annotations

import time

from backend.rigs.pacing import Pacer, tighten_timer_slack


def test_pacer_never_returns_before_the_deadline_and_bounds_its_margin() -> None:
    tighten_timer_slack()
    pacer = Pacer(max_margin=5e-4, window=16)
    start = time.monotonic()
    for k in range(1, 60):
        deadline = start + k * 2e-3
        pacer.wait(deadline)
        assert time.monotonic() >= deadline
        assert 0.0 <= pacer.margin <= 5e-4
    pacer.wait(start)  # a deadline in the past returns at once
    assert time.monotonic() - start < 1.0
