"""Per-stream input monitor: how late inputs arrive and how many never arrive (no rclpy).

Every relloc node feeds each message it takes to :meth:`StreamMonitor.record`
(``relloc_filters.rosinputs.InputStreams`` does this for every subscription); the
node's diagnostics report, per input stream (topic),

* ``received`` — messages taken;
* ``lost`` — messages a publisher sent that this node never got: gaps in the
  DDS publication sequence numbers of the middleware's message info (a sample
  dropped by best-effort transport, or pushed out of the subscription's
  KEEP_LAST queue while the node was stalled, both show as a gap);
* ``lost_reported`` — samples the middleware itself reported lost (the
  ``message_lost`` QoS event);
* ``lag_p50_s`` / ``lag_p99_s`` / ``lag_max_s`` — receive time − header stamp
  [s] on the node clock (sim time under ``use_sim_time``) over the last
  ``window`` messages (max over the whole run): how old an input is when the
  estimator sees it;
* ``delay_p99_s`` / ``delay_max_s`` — wall time at the callback − the
  publisher's source timestamp [s]: queueing in the middleware and the
  executor, independent of which clock stamps the data (under sim time a
  starved node also sees ``/clock`` late, so stamp lag alone can look small).

Sequence numbers are per publisher, and the message info carries no publisher
identity, so several publishers on one topic are told apart by continuity:
a number continues the tail (last number seen) it extends by one; otherwise
it is charged to the largest tail below it (a gap), or opens a new tail (a
new or restarted publisher). With interleaved publishers that each lose
nothing, no gap is counted; a loss is counted once (possibly on the wrong
publisher, which does not matter for a per-topic total). At most
``max_publishers`` tails are kept (least recently used dropped).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass
class StreamStats:
    """Counters and recent lags of one input stream (see module docstring)."""

    received: int = 0
    lost: int = 0
    lost_reported: int = 0
    lag_max: float = 0.0
    delay_max: float = 0.0
    lags: deque[float] = field(default_factory=deque)
    delays: deque[float] = field(default_factory=deque)
    tails: list[int] = field(default_factory=list)

    def percentiles(self) -> dict[str, float]:
        """Lag and delay p50/p99 [s] over the window (nan: no samples)."""
        out: dict[str, float] = {}
        for name, values in (("lag", self.lags), ("delay", self.delays)):
            a = np.fromiter(values, dtype=float)
            for q in (50, 99):
                out[f"{name}_p{q}_s"] = float(np.percentile(a, q)) if a.size else math.nan
        return out


class StreamMonitor:
    """Input lag and loss per stream name.

    Args:
        window: number of recent messages per stream the percentiles are taken over.
        max_publishers: sequence tails kept per stream (publishers told apart).
    """

    def __init__(self, window: int = 1000, max_publishers: int = 32) -> None:
        if window < 1 or max_publishers < 1:
            raise ValueError("window and max_publishers must be >= 1")
        self.window = int(window)
        self.max_publishers = int(max_publishers)
        self.streams: dict[str, StreamStats] = {}

    def stream(self, name: str) -> StreamStats:
        """The stats of ``name`` (created empty on first use)."""
        s = self.streams.get(name)
        if s is None:
            s = StreamStats(lags=deque(maxlen=self.window), delays=deque(maxlen=self.window))
            self.streams[name] = s
        return s

    def record(
        self,
        name: str,
        stamp: float | None,
        receive_time: float | None,
        sequence: int | None = None,
        delay: float | None = None,
    ) -> None:
        """One message of stream ``name`` was taken.

        Args:
            stamp: its header stamp [s] (None: no stamp, no lag).
            receive_time: the node clock when it was taken [s] (None: no lag).
            sequence: the publication sequence number (None or <= 0: unknown).
            delay: wall time at the callback − source timestamp [s] (None: unknown).
        """
        s = self.stream(name)
        s.received += 1
        if stamp is not None and receive_time is not None:
            lag = receive_time - stamp
            if math.isfinite(lag):
                s.lags.append(lag)
                s.lag_max = max(s.lag_max, lag)
        if delay is not None and math.isfinite(delay):
            s.delays.append(delay)
            s.delay_max = max(s.delay_max, delay)
        if sequence is not None and sequence > 0:
            s.lost += self._sequence(s, int(sequence))

    def record_many(
        self,
        name: str,
        stamps: list[float | None],
        receive_time: float | None,
        sequences: list[int | None],
        delays: list[float | None],
    ) -> None:
        """:meth:`record` for messages of stream ``name`` taken together (one receive
        time), in order: the same counters, lags and sequence bookkeeping, one call."""
        s = self.stream(name)
        s.received += len(stamps)
        isfinite = math.isfinite
        lags, lag_max = s.lags, s.lag_max
        if receive_time is not None:
            for stamp in stamps:
                if stamp is not None:
                    lag = receive_time - stamp
                    if isfinite(lag):
                        lags.append(lag)
                        if lag > lag_max:
                            lag_max = lag
        s.lag_max = lag_max
        ds, delay_max = s.delays, s.delay_max
        for delay in delays:
            if delay is not None and isfinite(delay):
                ds.append(delay)
                if delay > delay_max:
                    delay_max = delay
        s.delay_max = delay_max
        tails = s.tails
        for seq in sequences:
            if seq is not None and seq > 0:
                seq = int(seq)
                if seq - 1 in tails:  # _sequence's first case, inline
                    tails.remove(seq - 1)
                    tails.append(seq)
                else:
                    s.lost += self._sequence(s, seq)

    def _sequence(self, s: StreamStats, seq: int) -> int:
        """Charge ``seq`` to a publisher tail; the number of messages it skipped."""
        tails = s.tails
        if seq - 1 in tails:
            tails.remove(seq - 1)
            tails.append(seq)  # most recently used last
            return 0
        below = [t for t in tails if t < seq]
        if not below:  # a new publisher, or one that restarted its numbering
            tails.append(seq)
            if len(tails) > self.max_publishers:
                tails.pop(0)
            return 0
        t = max(below)
        tails.remove(t)
        tails.append(seq)
        return seq - t - 1

    def message_lost(self, name: str, count: int) -> None:
        """The middleware reported ``count`` samples of ``name`` lost (QoS event)."""
        self.stream(name).lost_reported += int(count)

    def total_lost(self) -> int:
        """Messages lost over all streams (per stream the larger of gaps and reported losses)."""
        return sum(max(s.lost, s.lost_reported) for s in self.streams.values())

    def values(self) -> dict[str, str]:
        """Diagnostic key/values: ``<stream>/<figure>`` for every stream, sorted by stream."""
        out: dict[str, str] = {}
        for name in sorted(self.streams):
            s = self.streams[name]
            out[f"{name}/received"] = str(s.received)
            out[f"{name}/lost"] = str(s.lost)
            out[f"{name}/lost_reported"] = str(s.lost_reported)
            for k, v in s.percentiles().items():
                out[f"{name}/{k}"] = f"{v:.4f}"
            out[f"{name}/lag_max_s"] = f"{s.lag_max:.4f}"
            out[f"{name}/delay_max_s"] = f"{s.delay_max:.4f}"
        return out


class WaitForStream:
    """Holds stamped inputs until a reference stream has reached their stamp (bounded).

    An input levelled with the newest attitude (``imu/data``, from another process)
    gets a different attitude depending on which of the two arrived first. Held
    here, an input stamped t is applied once the reference stream has delivered a
    sample stamped at or after t (just before that sample is applied: the input
    then sees the reference sample before t, as in stamp order), or once inputs
    stamped ``max_wait`` seconds later have been offered (the reference is late
    or has stopped), or at once when the reference is not live (its newest
    sample more than ``live_within`` before t, or none yet). Held inputs are
    released in stamp order.

    Args:
        max_wait: [s] of data time an input waits at most.
        live_within: [s] the reference counts as live while its newest stamp is
            at most this far behind an input.
    """

    def __init__(self, max_wait: float = 1.0, live_within: float = 1.0) -> None:
        if not (max_wait >= 0.0 and live_within >= 0.0):
            raise ValueError("max_wait and live_within must be >= 0")
        self.max_wait = float(max_wait)
        self.live_within = float(live_within)
        self.ref_t = -math.inf
        self.newest = -math.inf
        self._held: list[tuple[float, int, object]] = []
        self._n = 0
        self.held_total = 0  # inputs that had to wait
        self.released_by_timeout = 0  # of those, released without the reference

    def offer(self, t: float, item: object) -> list[object]:
        """Offer ``item`` stamped ``t``; the items to apply now, in stamp order."""
        self.newest = max(self.newest, t)
        if not self._held and (t <= self.ref_t or not self._live(t)):
            return [item]
        self._n += 1
        self._held.append((t, self._n, item))
        self._held.sort(key=lambda h: (h[0], h[1]))
        self.held_total += 1
        return self._release(self.ref_t)

    def reference(self, t: float) -> list[object]:
        """A reference sample stamped ``t`` arrived: the items to apply before it."""
        out = self._release(t)
        self.ref_t = max(self.ref_t, t)
        return out

    def flush(self) -> list[object]:
        """Every held item, in stamp order (e.g. at shutdown or a reset)."""
        out = [h[2] for h in self._held]
        self._held.clear()
        return out

    def _live(self, t: float) -> bool:
        return math.isfinite(self.ref_t) and t - self.ref_t <= self.live_within

    def _release(self, ref: float) -> list[object]:
        out: list[object] = []
        while self._held:
            t, _, item = self._held[0]
            late = self.newest - t > self.max_wait
            if t <= ref or late or not (math.isfinite(ref) and t - ref <= self.live_within):
                self.released_by_timeout += int(late and t > ref)
                out.append(item)
                self._held.pop(0)
            else:
                break
        return out
