"""Input subscriptions of a relloc node: monitored, deep enough, applied in stamp order.

:class:`InputStreams` is what every node uses instead of ``create_subscription``
for its inputs (``self.inputs.subscribe(Imu, "imu/data_raw", self._on_imu, rate_hz=100)``):

* **Monitored.** Each message taken goes to a
  :class:`~relloc_filters.core.streams.StreamMonitor` with its header stamp,
  the node clock, the publication sequence number and the source timestamp of
  the middleware's message info; :meth:`InputStreams.status` is the node's
  ``<node>: inputs`` entry in ``/diagnostics`` (received, lost, lag p50/p99 per
  topic; WARN while inputs are being lost).
* **Deep enough.** :func:`input_qos` sizes the KEEP_LAST queue to the stream's
  rate × :data:`MAX_STALL_S`: a node descheduled (or busy) for up to that long
  loses no sample it could still use. Best effort, per REP 2003, so that any
  driver (system-default or sensor-data QoS) connects.
* **Stamp order.** A callback does not run alone: the message that woke the
  executor and every message already waiting on this node's other input
  subscriptions are taken together and handed to their callbacks in header
  stamp order. rclpy's executor takes one message per subscription per wait,
  in subscription order, so after a stall it would interleave a backlog of
  odometry with a backlog of fixes in an order that depends on the scheduling;
  with this, what the estimator sees is the stamp order of everything that has
  arrived (unless the stamps of one batch have a gap of more than
  :data:`MAX_STALL_S`: a time jump, whose messages are kept in the order taken).
  What arrives later than an input it precedes is the estimator's bounded reorder
  window (rewind buffer, reorder buffer) to place.
  :meth:`InputStreams.drain` does the same from a timer (a publishing tick
  first applies everything already received).

The executor may still hold a handler for a subscription drained this way: it
then takes nothing and does nothing.

**Polled** (``poll_period`` > 0, attitude_node at a 1 kHz IMU): the subscriptions
belong to a companion node (``<node>_inputs``, same namespace) that no executor
spins, and a thread of the input layer drains them every ``poll_period`` seconds
(steady clock). rclpy's executor costs ~300-380 µs of CPU per message it wakes up for
(``bench/results/rclpy_floor.md``: a wait-set rebuild and a callback dispatch per
message), and still ~460 µs per wake-up of attitude_node's timer (its wait set: two
timers, six parameter services, publisher events; measured at load 3, 100 wake-ups/s:
47 µs per sample of a 1 kHz IMU); the thread's wake-up is a sleep. Node callbacks
that share state with the drains (diagnostics timers) take :attr:`InputStreams.lock`,
which every drain holds. The price is up to ``poll_period`` of added latency. Losses
are then counted from the publication sequence gaps only (the companion's
``message_lost`` events are not dispatched); a queue overflow is such a gap.

**Parsed once, applied in runs** (:meth:`InputStreams.subscribe` ``parse`` and
``batch``): a raw subscription can name a parser; the parsed object is what the stamp
function and the callback get (a buffer it refuses goes to the callback as it came,
which rejects it). A ``batch`` callback gets every run of consecutive messages of the
inputs that share it (in the stamp order of the drain) in one call, as ``(tag,
message)`` pairs, so a 1 kHz stream can be filtered ten samples at a time; messages of
other inputs between them split the runs.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.subscription import Subscription

from relloc_filters.core.streams import StreamMonitor

#: longest stall [s] of a node (descheduled, busy in a callback) after which it has
#: still lost no input: input queues hold rate × this many messages (README, "Real time")
MAX_STALL_S = 2.0

#: highest rate [Hz] each kind of input stream is sized for (queue depth = rate ×
#: :data:`MAX_STALL_S`, :func:`input_qos`): BROAD's IMU runs at 286 Hz and the
#: simulator's at 100 Hz (``imu`` covers ``imu/data_raw``, ``imu/mag`` and the
#: attitude output ``imu/data``); MRCLAM odometry ~67 Hz, the simulator's 20 Hz;
#: range/bearing fixes: one per neighbour per TDMA slot, 100 Hz covers a 10-robot
#: team at 10 Hz each; scans (``relloc/detections``): one per slot.
STREAM_RATE_HZ: dict[str, float] = {
    "imu": 300.0,
    "odom": 100.0,
    "range_bearing": 100.0,
    "detections": 50.0,
    "self_pose": 100.0,
    "landmarks": 100.0,
}


def _has_time_jump(keys: Any) -> bool:
    """True if the finite stamps of one batch have a gap of more than :data:`MAX_STALL_S`.

    A gap, not the span: a stream that lags the others (imu/data from a busy
    attitude_node, 2-5 s behind in a loaded demo) spreads a batch's stamps over
    seconds without a gap. Left unsorted, such a batch gave the estimators all
    odometry, then fixes 2 s older: the fuser took three of those for a jump back
    in time and reset (twice in a 20 s demo).
    """
    ks = sorted(k for k in keys if math.isfinite(k))
    return any(b - a > MAX_STALL_S for a, b in itertools.pairwise(ks))


#: most messages taken from one subscription by one drain (bounds the work when
#: messages keep arriving while it runs)
DRAIN_MAX = 1024


def input_qos(rate_hz: float, stall_s: float = MAX_STALL_S) -> QoSProfile:
    """Best-effort KEEP_LAST QoS holding ``rate_hz`` × ``stall_s`` messages (at least 10)."""
    depth = max(10, math.ceil(rate_hz * stall_s))
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def header_stamp(msg: Any) -> float:
    """``msg.header.stamp`` in seconds."""
    s = msg.header.stamp
    return float(s.sec) + 1e-9 * float(s.nanosec)


def _arrival(info: Any, n: int) -> tuple[int, int]:
    """(reception time [ns] of the middleware's message info or 0, take order n)."""
    rx = info.get("received_timestamp") if info else None
    return (int(rx) if rx else 0, n)


@dataclass
class _Input:
    sub: Subscription
    topic: str
    callback: Callable[[Any], object]
    stamp: Callable[[Any], float] | None
    parse: Callable[[Any], Any] | None = None
    batch: Callable[[list[tuple[str, Any]]], object] | None = None
    tag: str = ""


#: stands for the parse result of a message its parser refused (no stamp is read)
_UNPARSED = object()

#: a message taken and not yet applied: (stamp key [s], arrival, its input, the message)
_Pending = tuple[float, tuple[int, int], _Input, Any]


class InputStreams:
    """The monitored input subscriptions of one node (module docstring).

    Args:
        node: the node that owns the subscriptions.
        ordered: hand waiting messages of all inputs to their callbacks in stamp order.
        poll_period: [s] > 0: polled (module docstring): the subscriptions live on a
            companion node that no executor spins and a thread drains them every
            ``poll_period`` of steady time (started by :meth:`start_polling`, which the
            first :meth:`subscribe` calls); 0: every message wakes the executor.
    """

    def __init__(self, node: Node, ordered: bool = True, poll_period: float = 0.0) -> None:
        self.node = node
        self.ordered = ordered
        self.poll_period = float(poll_period)
        self._owner: Node = node
        #: held by every drain and application of inputs; node callbacks that read or
        #: change the state the input callbacks change (diagnostics) take it too
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.poll_period > 0.0:
            self._owner = Node(
                f"{node.get_name()}_inputs",
                namespace=node.get_namespace(),
                context=node.context,
                start_parameter_services=False,
            )
        self.monitor = StreamMonitor()
        self._inputs: list[_Input] = []
        self._by_sub: dict[int, _Input] = {}
        self._busy = False
        self._drain_ok = True
        self.drained = 0  # messages applied by drains (not by the executor)
        #: the node clock [s] when the messages being applied were taken (None outside an
        #: application): callbacks may judge stamps against it instead of reading the
        #: clock once per message (~10 µs a reading; one per poll at a 1 kHz IMU)
        self.taken_at: float | None = None
        #: called after every batch of messages applied from one executor callback
        #: (publish-on-update nodes publish there once per batch, not per message)
        self.after_batch: Callable[[], None] | None = None
        self._lost_seen = 0

    def subscribe(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], object],
        qos: QoSProfile | None = None,
        *,
        rate_hz: float = 10.0,
        stamp: Callable[[Any], float] | None = header_stamp,
        raw: bool = False,
        parse: Callable[[Any], Any] | None = None,
        batch: Callable[[list[tuple[str, Any]]], object] | None = None,
        batch_tag: str | None = None,
    ) -> Subscription:
        """Subscribe ``callback`` to ``topic``; QoS from ``rate_hz`` unless ``qos`` is given.

        ``stamp`` gives a message's time [s] (lag and ordering); None: the message
        has no stamp (no lag, applied before stamped ones of the same drain).
        ``raw``: the callback gets the serialized message (bytes; ``stamp`` must
        then read bytes or be None). ``parse``: applied once to every message taken;
        ``stamp`` and the callbacks get its result (a message it raises ValueError for:
        the message itself, without a stamp). ``batch``: called instead of
        ``callback`` with each run of consecutive messages of the inputs subscribed
        with this same callable, as ``(batch_tag, message)`` pairs (tag default: the
        topic; module docstring); ``callback`` stays the one-message entry.
        """
        entry: _Input | None = None

        def on_message(msg: Any, info: Any) -> None:
            assert entry is not None
            self._on_message(entry, msg, info)

        def on_lost(ev: Any) -> None:  # rmw_message_lost_status_t
            self.monitor.message_lost(
                entry.topic if entry is not None else topic, int(ev.total_count_change)
            )

        events = SubscriptionEventCallbacks(message_lost=on_lost)
        sub = self._owner.create_subscription(
            msg_type,
            topic,
            on_message,  # type: ignore[arg-type]  # rclpy passes MessageInfo to 2-arg callbacks
            qos if qos is not None else input_qos(rate_hz),
            event_callbacks=events,
            raw=raw,
        )
        entry = _Input(
            sub, sub.topic_name, callback, stamp, parse, batch, batch_tag or sub.topic_name
        )
        self._inputs.append(entry)
        self.start_polling()
        return sub

    def start_polling(self) -> None:
        """Start the polling thread (polled inputs only; once)."""
        if self.poll_period <= 0.0 or self._thread is not None:
            return
        self._thread = threading.Thread(
            target=self._poll_loop, name=f"{self.node.get_name()}_inputs", daemon=True
        )
        self._thread.start()

    def _poll_loop(self) -> None:
        """Drain every ``poll_period`` (steady time; ticks missed while busy are skipped)."""
        period = self.poll_period
        tick = time.monotonic()
        while not self._stop.is_set():
            tick += period
            now = time.monotonic()
            if tick < now:
                tick = now
            if self._stop.wait(tick - now):
                return
            try:
                if not self.node.context.ok():
                    return
                self.drain()
            except InvalidHandle:  # node being destroyed
                return
            except Exception as exc:  # keep polling; the callbacks have their own guards
                self.node.get_logger().error(f"input drain failed: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------------ taking
    def _now(self) -> float:
        return 1e-9 * float(self.node.get_clock().now().nanoseconds)

    def _record(self, entry: _Input, msg: Any, info: Any, now: float) -> float:
        """Monitor one taken message (``now``: node clock [s]); its ordering key."""
        t: float | None = None
        if entry.stamp is not None and msg is not _UNPARSED:
            try:
                t = entry.stamp(msg)
            except (AttributeError, TypeError, ValueError):
                t = None
        seq = delay = None
        if info:
            seq = info.get("publication_sequence_number")
            src = info.get("source_timestamp")
            if src:
                delay = time.time() - 1e-9 * float(src)
        self.monitor.record(entry.topic, t, now, seq, delay)
        return t if t is not None and math.isfinite(t) else -math.inf

    def _refresh_clock(self) -> None:
        """Under ``use_sim_time``, apply the newest ``/clock`` waiting before taking inputs.

        rclpy's time source updates the node clock from its own ``/clock``
        subscription (depth 1) when the executor gets to it. Taking a backlog of
        inputs here without it judged them against a clock that lagged their
        stamps by the node's own delay: in a 20 s demo at 2x on 2 loaded cores,
        fuser_node refused 50-200 of ~330 odometry messages and 15-60 fixes as
        ``stamp_future`` (more than ``max_input_future`` ahead of the clock), and
        with them went the estimates' accuracy. The clock message is the one the
        executor would have delivered next; it is taken and handed to the time
        source's own callback.
        """
        ts = getattr(self.node, "_time_source", None)
        sub = getattr(ts, "_clock_sub", None)
        if ts is None or sub is None or not self._drain_ok:
            return
        try:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:
            return
        except (AttributeError, TypeError):  # take API of another rclpy: left to the executor
            return
        if got is not None:
            ts.clock_callback(got[0])

    @staticmethod
    def _parsed(entry: _Input, msg: Any) -> tuple[Any, Any]:
        """(what the callback gets, what the stamp is read from: _UNPARSED if refused)."""
        if entry.parse is None:
            return msg, msg
        try:
            p = entry.parse(msg)
        except ValueError:
            return msg, _UNPARSED
        return p, p

    def _on_message(self, entry: _Input, msg: Any, info: Any) -> None:
        with self.lock:
            self._refresh_clock()
            msg, parsed = self._parsed(entry, msg)
            self.taken_at = now = self._now()
            key = self._record(entry, parsed, info, now)
            if self._busy:
                entry.callback(msg)
                return
            if not self.ordered:
                self._apply([(key, _arrival(info, 0), entry, msg)])
                return
            self._apply([(key, _arrival(info, 0), entry, msg), *self._take_waiting(1)])

    def _take_waiting(self, seq0: int) -> list[_Pending]:
        pending: list[_Pending] = []
        if not self._drain_ok:
            return pending
        n = seq0
        # one clock reading per pass (a 1 kHz IMU: ~100 µs a call saved)
        self.taken_at = now = self._now()
        try:
            for entry in self._inputs:
                n = self._take_from(entry, pending, n, now)
        except InvalidHandle:  # node being destroyed
            return pending
        except (AttributeError, TypeError) as exc:  # take API of another rclpy
            self._drain_ok = False
            self.node.get_logger().warning(f"inputs not taken in stamp order (rclpy API: {exc})")
        self.drained += len(pending)
        return pending

    def _take_from(self, entry: _Input, pending: list[_Pending], n: int, now: float) -> int:
        """Take every waiting message of ``entry`` (at most :data:`DRAIN_MAX`) into
        ``pending`` (take order from ``n``; returns the next), as :meth:`_parsed` and
        :meth:`_record` one message at a time would, the monitor fed once
        (:meth:`StreamMonitor.record_many`) and the wall clock of the delays read once
        per subscription (its messages are taken within a fraction of a millisecond)."""
        s = entry.sub
        parse, stamp_of = entry.parse, entry.stamp
        stamps: list[float | None] = []
        seqs: list[int | None] = []
        delays: list[float | None] = []
        wall = time.time()
        isfinite = math.isfinite
        append = pending.append
        try:
            with s.handle:
                take, msg_type, raw = s.handle.take_message, s.msg_type, s.raw
                for _ in range(DRAIN_MAX):
                    got = take(msg_type, raw)
                    if got is None:
                        break
                    msg, info = got
                    parsed = msg
                    if parse is not None:
                        try:
                            msg = parsed = parse(msg)
                        except ValueError:
                            parsed = _UNPARSED
                    t: float | None = None
                    if stamp_of is not None and parsed is not _UNPARSED:
                        try:
                            t = stamp_of(parsed)
                        except (AttributeError, TypeError, ValueError):
                            t = None
                    stamps.append(t)
                    rx = 0
                    if info:
                        seqs.append(info.get("publication_sequence_number"))
                        src = info.get("source_timestamp")
                        delays.append(wall - 1e-9 * float(src) if src else None)
                        rx = info.get("received_timestamp") or 0
                    key = t if t is not None and isfinite(t) else -math.inf
                    append((key, (int(rx), n), entry, msg))
                    n += 1
        finally:
            if stamps:
                self.monitor.record_many(entry.topic, stamps, now, seqs, delays)
        return n

    def _apply(self, pending: list[_Pending]) -> None:
        if not _has_time_jump(p[0] for p in pending):
            pending.sort(key=lambda p: (p[0], p[1]))
        elif all(p[1][0] > 0 for p in pending):
            # two timelines in one batch (bag loop, simulator restart, a garbage stamp):
            # in the order they arrived (the middleware's reception time), so the
            # estimators' time-jump and stale-stamp checks see them as they came. The
            # order taken is per subscription: a 10 ms poll of a bag loop handed
            # attitude_node imu 2003, 1000, then mag 2003, 1000 — two resets for one jump
            pending.sort(key=lambda p: p[1])
        # else (no reception times): kept in the order taken
        self._busy = True
        try:
            # consecutive messages of the inputs that share one batch callback
            run: list[tuple[str, Any]] = []
            run_batch: Callable[[list[tuple[str, Any]]], object] | None = None
            for _, _, entry, msg in pending:
                if run and entry.batch != run_batch:  # bound methods: equal, not identical
                    assert run_batch is not None
                    run_batch(run)
                    run = []
                if entry.batch is not None:
                    run_batch = entry.batch
                    run.append((entry.tag, msg))
                else:
                    entry.callback(msg)
            if run:
                assert run_batch is not None
                run_batch(run)
        finally:
            self._busy = False
            self.taken_at = None
        if pending and self.after_batch is not None:
            self.after_batch()

    def drain(self) -> int:
        """Apply every input message already received, in stamp order; their number."""
        with self.lock:
            if self._busy:
                return 0
            self._refresh_clock()
            pending = self._take_waiting(0)
            self._apply(pending)
            return len(pending)

    def destroy(self) -> None:
        """Stop the polling thread and destroy the companion node of polled inputs (the
        node's own entities are its)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        if self._owner is not self.node:
            self._owner.destroy_node()
            self._owner = self.node

    # ------------------------------------------------------------ report
    def status(self) -> DiagnosticStatus:
        """``<node>: inputs`` diagnostics: per-topic figures of the monitor (WARN while losing)."""
        st = DiagnosticStatus()
        st.name = f"{self.node.get_fully_qualified_name()}: inputs"
        st.hardware_id = self.node.get_fully_qualified_name()
        lost = self.monitor.total_lost()
        new = lost - self._lost_seen
        self._lost_seen = lost
        if new > 0:
            st.level = DiagnosticStatus.WARN
            st.message = f"{new} inputs lost since the last report ({lost} in all)"
        else:
            st.level = DiagnosticStatus.OK
            st.message = f"{lost} inputs lost in all"
        values = {"inputs_lost": str(lost), "inputs_drained": str(self.drained)}
        values.update(self.monitor.values())
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        return st
