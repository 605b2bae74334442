"""A lone paced loop in a process of its own: what this machine itself does to a loop's timing.

It waits for the same block deadlines as a rig (:class:`backend.rigs.pacing.Pacer`, real-time
priority where allowed) and does nothing else, so its lateness is the machine's: the scheduler, the
hypervisor, interrupts. The hypervisor takes one virtual CPU at a time, so the streaming benchmark runs
one pinned to each CPU beside the server during the soak.

``python -m benchmarks.reference_pacer PERIOD CPU OUT``: pinned to CPU; SIGUSR1 starts the counting
afresh, SIGTERM writes ``{"blocks", "overruns", "lateness_max", "lateness_p99", "realtime"}`` (s) to OUT
and exits.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from backend.rigs.pacing import Pacer, realtime_priority, tighten_timer_slack


def main() -> None:
    period, cpu, out = float(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
    os.sched_setaffinity(0, {cpu})
    tighten_timer_slack()
    realtime = realtime_priority(10)
    lateness: list[float] = []
    stopping = False

    def reset(*_: Any) -> None:
        lateness.clear()

    def stop(*_: Any) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGUSR1, reset)
    signal.signal(signal.SIGTERM, stop)
    pacer, t0, k = Pacer(), time.monotonic(), 0
    while not stopping:
        deadline = t0 + k * period
        pacer.wait(deadline)
        lateness.append(time.monotonic() - deadline)
        k += 1
        if time.monotonic() > t0 + (k + 10) * period:  # far behind: start afresh, as a rig's loop does
            t0, k = time.monotonic(), 0
    late = np.array(lateness or [0.0])
    result = {
        "blocks": len(lateness),
        "overruns": int(np.count_nonzero(late > period)),
        "lateness_max": float(late.max()),
        "lateness_p99": float(np.percentile(late, 99)),
        "realtime": realtime,
    }
    out.write_text(json.dumps(result))


if __name__ == "__main__":
    main()
