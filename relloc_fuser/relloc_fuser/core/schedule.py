"""A budget of peer lists fused per second with a fair schedule over senders (issue 19).

A fuser's largest cost is fusing peer lists (87 % of it all-to-all, ≈ 20 ms
a list of 10 tracks on this machine). :class:`ListScheduler` sits between the
reception of a list and :meth:`relloc_fuser.core.fuser.Fuser.fuse` and bounds
how many are fused per second:

* **newest per sender**: a list of a sender that is still waiting is
  replaced by its newer one (``superseded``). A full track list carries the
  sender's whole state, so the newer list makes the older one redundant
  (delta lists are expanded to full lists before they are queued, see
  :mod:`relloc_fuser.core.encoding`). The queue holds at most one list per
  sender, so memory and the age of what is fused stay bounded however fast
  peers send;
* **budget**: a token bucket of ``budget`` lists per second (burst
  ``burst`` lists, default max(1, budget)); 0 = no budget (every queued
  list is due at once);
* **fair order**: when tokens are short, the sender that has waited the
  longest (since its oldest unserved list arrived) goes first. With equal
  rates this is round-robin; a sender that sends ten times faster gets no
  more than its share: its lists replace each other while it waits.

The scheduler only orders and drops; it does not look into the lists.
``fuser_node`` queues only lists that passed the neighbourhood's sender
check and the intake's authentication, freshness and decoding
(:meth:`relloc_fuser.core.intake.TrackListIntake.admit`), so a forged list
under a member's id cannot replace that member's genuine list in the queue;
the fuser's own checks run when a list is taken.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class _Waiting(Generic[T]):
    item: T
    since: float  # arrival time [s] of the oldest list of this sender not yet served
    arrived: float  # arrival time [s] of the list held


class ListScheduler(Generic[T]):
    """Fair, budgeted queue of received lists, one slot per sender (see the module docstring).

    Args:
        budget: lists per second that may be fused (0 = unbounded).
        burst: bucket size [lists]; default max(1, budget).
    """

    def __init__(self, budget: float, burst: float | None = None) -> None:
        if not budget >= 0.0:
            raise ValueError("budget must be >= 0")
        self.budget = float(budget)
        self.burst = float(burst) if burst is not None else max(1.0, self.budget)
        if self.burst < 1.0:
            raise ValueError("burst must be >= 1 list")
        self._tokens = self.burst
        self._t: float | None = None
        self._waiting: dict[int, _Waiting[T]] = {}
        #: lists replaced by a newer one of the same sender before being served
        self.superseded = 0
        #: lists handed out, by sender
        self.served: Counter[int] = Counter()

    def __len__(self) -> int:
        return len(self._waiting)

    def offer(self, sender: int, item: T, now: float) -> None:
        """Queue a received list of ``sender`` at time ``now`` [s]."""
        w = self._waiting.get(sender)
        if w is None:
            self._waiting[sender] = _Waiting(item, now, now)
            return
        self.superseded += 1
        w.item, w.arrived = item, now

    def _refill(self, now: float) -> None:
        if self._t is None:
            self._t = now
        dt = now - self._t
        if dt > 0.0:
            self._tokens = min(self.burst, self._tokens + self.budget * dt)
        self._t = max(self._t, now)

    def due(self, now: float) -> list[tuple[int, T]]:
        """The (sender, list) pairs to fuse now, oldest-waiting sender first."""
        if not self._waiting:
            self._refill(now)
            return []
        order = sorted(self._waiting, key=lambda s: (self._waiting[s].since, s))
        if self.budget <= 0.0:
            n = len(order)
        else:
            self._refill(now)
            n = min(len(order), math.floor(self._tokens + 1e-9))
            self._tokens -= n
        out = []
        for s in order[:n]:
            out.append((s, self._waiting.pop(s).item))
            self.served[s] += 1
        return out

    def waiting_age(self, now: float) -> float:
        """[s] how long the longest-waiting sender has waited (0 when the queue is empty)."""
        if not self._waiting:
            return 0.0
        return max(0.0, now - min(w.since for w in self._waiting.values()))


__all__ = ["ListScheduler"]
