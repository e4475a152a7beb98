"""Odometry latency without running ahead of the data (used by selfloc_node and fuser_node).

MRCLAM's odometry is the commanded velocity: a sample stamped t describes
the motion at t + latency (calibrated, ≈ 0.2 s). Applying it at t + latency
at once moves a filter's time ahead of the other inputs, and every sighting
stamped in (t, t + latency] is then rejected as stale (on MRCLAM: almost all
landmark sightings of selfloc_node, issue 14). :class:`LatencyQueue` holds
the samples and releases them only when the data time (the latest stamp of
any input) has reached t + latency — the order in which the evaluation
(relloc_sim.mrclam_eval) applies them.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

T = TypeVar("T")


class LatencyQueue(Generic[T]):
    """Samples pushed at stamp t, released at t + ``latency`` [s] in time order."""

    def __init__(self, latency: float) -> None:
        if not latency >= 0.0:
            raise ValueError("latency must be >= 0")
        self.latency = float(latency)
        self._q: deque[tuple[float, T]] = deque()

    def push(self, t: float, item: T) -> None:
        """Queue ``item`` stamped t (stamps of one stream increase)."""
        self._q.append((t + self.latency, item))

    def release(self, now: float) -> list[tuple[float, T]]:
        """The queued (t + latency, item) with t + latency ≤ now, oldest first."""
        out = []
        while self._q and self._q[0][0] <= now + 1e-12:
            out.append(self._q.popleft())
        return out

    def clear(self) -> None:
        self._q.clear()

    def __len__(self) -> int:
        return len(self._q)
