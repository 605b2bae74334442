"""Keeping a loop thread on its wall-clock schedule: a sleep that ends on time."""

from __future__ import annotations

import collections
import ctypes
import os
import sys
import time

SWITCH_INTERVAL = 2e-4
"""s: how long a thread that wants the interpreter waits before its holder must let it go
(``sys.setswitchinterval``; CPython's default, 5 ms, is longer than the lateness a block may have)."""
PR_SET_TIMERSLACK = 29
"""prctl(2) option: how late the kernel may wake this thread's timed sleeps, in ns (50 000 by default)."""


def tighten_timer_slack(slack_ns: int = 1000) -> bool:
    """Let the kernel wake the calling thread's sleeps at most ``slack_ns`` late (Linux; False elsewhere)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False


def realtime_priority(priority: int) -> bool:
    """Run the calling thread under the real-time FIFO scheduler at ``priority`` (1-99; 0: leave it).

    Such a thread runs the moment it wakes, ahead of every normal process, so a busy machine no longer
    delays its blocks (measured with both cores busy: lateness p99 3.6 ms -> 0.07 ms). It needs root or
    CAP_SYS_NICE; without them this returns False and the thread keeps the normal scheduler. The kernel
    still keeps 5 % of every second for normal threads.
    """
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread (Linux)
    except (OSError, ValueError):
        return False
    return True


class Pacer:
    """Waits until absolute ``time.monotonic`` deadlines (s), on time to a few microseconds.

    The kernel wakes a sleeping thread late by a varying amount (about 0.1 ms on these machines, more
    on a busy one). The pacer sleeps until the deadline minus a margin, the ``quantile`` of its recent
    oversleeps (at most ``max_margin``), and spins the little that is left: a block starts late only
    when a wake-up is later than most, and the spinning costs about the margin per deadline.
    """

    def __init__(self, quantile: float = 0.9, max_margin: float = 5e-4, window: int = 256) -> None:
        self.quantile = quantile
        self.max_margin = max_margin
        self.margin = 0.0
        """Seconds before a deadline at which the sleep ends (adapted every ``window // 4`` sleeps)."""
        self._oversleeps: collections.deque[float] = collections.deque(maxlen=window)
        self._until_update = 0

    def wait(self, deadline: float) -> None:
        """Return at ``deadline`` (at once if it has passed)."""
        wake = deadline - self.margin
        now = time.monotonic()
        if now < wake:
            time.sleep(wake - now)
            self._learn(time.monotonic() - wake)
        while time.monotonic() < deadline:
            time.sleep(0)  # spin, but let any other thread that wants the interpreter have it

    def _learn(self, oversleep: float) -> None:
        self._oversleeps.append(max(0.0, oversleep))
        self._until_update -= 1
        if self._until_update <= 0:
            ordered = sorted(self._oversleeps)
            self.margin = min(self.max_margin, ordered[int(self.quantile * (len(ordered) - 1))])
            self._until_update = max(1, (self._oversleeps.maxlen or 4) // 4)
