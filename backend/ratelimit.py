"""A token bucket per client: how many requests without a token the service answers per second."""

from __future__ import annotations

import math
import threading
import time

IDLE = 60.0
"""s after which a client's full bucket is forgotten."""


class RateLimiter:
    """``rate`` requests per second per key, bursts of ``2 * rate``; :meth:`take` says when to retry."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.burst = 2.0 * rate
        self._buckets: dict[str, tuple[float, float]] = {}  # key: (tokens, time.monotonic() s)
        self._lock = threading.Lock()
        self._pruned = time.monotonic()

    def take(self, key: str) -> float | None:
        """Spend one request of ``key``: None when allowed, else the s until one is."""
        now = time.monotonic()
        with self._lock:
            tokens, then = self._buckets.get(key, (self.burst, now))
            tokens = min(self.burst, tokens + (now - then) * self.rate)
            if tokens < 1.0:
                self._buckets[key] = (tokens, now)
                return (1.0 - tokens) / self.rate
            self._buckets[key] = (tokens - 1.0, now)
            if now - self._pruned > IDLE:
                self._pruned = now
                self._buckets = {k: v for k, v in self._buckets.items() if now - v[1] < IDLE}
        return None


def retry_after(seconds: float) -> str:
    """The Retry-After header's value: whole seconds, at least 1."""
    return str(max(1, math.ceil(seconds)))
