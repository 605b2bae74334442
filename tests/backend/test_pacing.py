"""The loop threads' pacing: never early, a bounded sleep margin, the real-time scheduler where allowed."""

from __future__ import annotations

import os
import threading
import time

from backend.rigs.pacing import Pacer, realtime_priority, tighten_timer_slack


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


def test_realtime_priority_reports_what_the_thread_got() -> None:
    """Where the process may (root here) the thread runs SCHED_FIFO; where not, it says so, unchanged."""
    seen: list[tuple[bool, int, int]] = []

    def probe() -> None:
        before = os.sched_getscheduler(0)
        ok = realtime_priority(10)
        seen.append((ok, before, os.sched_getscheduler(0)))

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    ok, before, after = seen[0]
    assert after == (os.SCHED_FIFO if ok else before)
    assert realtime_priority(0) is False
    assert os.sched_getscheduler(0) != os.SCHED_FIFO  # the test's own thread was never touched
