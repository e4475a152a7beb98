"""Host side of the sensor network without ROS: serial link, coordinator, parser, models.

:class:`SerialLink` owns the port and reconnects with exponential back-off
when it disappears (USB adapter pulled, pty closed) and reappears.
:class:`DriverCore` runs the TDMA coordinator (:mod:`.tdma`) on the link,
parses what comes back (:mod:`.protocol`), applies the calibrated models
(:mod:`.calibration`) and hands results to callbacks; the ROS node only turns
those into messages. One thread calls :meth:`DriverCore.run` (or
:meth:`DriverCore.step` in tests).
"""

from __future__ import annotations

import select
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from relloc_filters.validation import sanitize_text

from .calibration import Measurement, MeasurementModel
from .protocol import (
    MAX_PAYLOAD,
    CycleSync,
    ErrorReport,
    Frame,
    FrameParser,
    Heartbeat,
    MeasurementReport,
    ParserStats,
    encode,
)
from .tdma import Slot, TdmaScheduler
from .xbee import ApiDecoder, encode_api, parse_receive_packet, transmit_request

XBEE_MODES = ("transparent", "api", "api_escaped")
ERROR_TEXT_MAX = 120  # [characters] of a node's ERROR text kept for logs and diagnostics

Clock = Callable[[], float]


class SerialLink:
    """A serial port (pyserial) that survives unplugging.

    Args:
        port: device path or pyserial URL (``/dev/ttyUSB0``, a pty symlink,
            ``socket://host:port`` for a networked radio, ``loop://``).
        baud: bit rate (XBee transparent mode: the radio's configured UART rate).
        min_backoff, max_backoff: [s] reconnect delay, doubled after each failure.
    """

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        min_backoff: float = 0.1,
        max_backoff: float = 2.0,
        clock: Clock = time.monotonic,
    ) -> None:
        self.port_name = port
        self.baud = baud
        self.min_backoff = min_backoff
        self.max_backoff = max_backoff
        self._clock = clock
        self._port: Any = None
        self._backoff = min_backoff
        self._next_try = 0.0
        self.connects = 0
        self.disconnects = 0
        self.open_failures = 0
        self.bytes_rx = 0
        self.bytes_tx = 0
        self.last_error = ""
        self.connected_since: float | None = None
        self.down_since: float | None = clock()

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def try_open(self) -> bool:
        """Open the port if the back-off allows; True when the link is up."""
        if self._port is not None:
            return True
        now = self._clock()
        if now < self._next_try:
            return False
        import serial  # pyserial

        try:
            port = serial.serial_for_url(
                self.port_name, baudrate=self.baud, timeout=0, write_timeout=0.1
            )
        except (serial.SerialException, OSError, ValueError) as e:
            self.open_failures += 1
            self.last_error = f"open: {e}"
            self._next_try = now + self._backoff
            self._backoff = min(self._backoff * 2, self.max_backoff)
            return False
        self._port = port
        self._backoff = self.min_backoff
        self.connects += 1
        self.connected_since = now
        self.down_since = None
        return True

    def time_to_retry(self) -> float:
        return max(0.0, self._next_try - self._clock())

    def _lost(self, e: Exception) -> None:
        self.last_error = f"{type(e).__name__}: {e}"
        self.close()
        self.disconnects += 1
        self.down_since = self._clock()
        self._next_try = self._clock() + self._backoff

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except Exception:
                pass
        self._port = None
        self.connected_since = None

    def read(self, timeout: float) -> bytes:
        """Bytes available within ``timeout`` [s]; b"" on timeout or loss."""
        import serial

        p = self._port
        if p is None:
            return b""
        try:
            fd = p.fileno()
        except (AttributeError, OSError, serial.SerialException):
            fd = None
        try:
            if fd is not None:
                ready, _, _ = select.select([fd], [], [], max(0.0, timeout))
                if not ready:
                    return b""
                n = p.in_waiting
                data = p.read(n if n > 0 else 1)
                if not data:
                    raise serial.SerialException("readable but no data (device disconnected)")
            else:  # URL handlers without a file descriptor
                p.timeout = max(0.0, timeout)
                data = p.read(max(1, p.in_waiting))
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return b""
        self.bytes_rx += len(data)
        return bytes(data)

    def write(self, data: bytes) -> bool:
        import serial

        if self._port is None:
            return False
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return False
        self.bytes_tx += len(data)
        return True


@dataclass
class NodeHealth:
    """What the host knows about one node from its heartbeats and reports."""

    last_heard: float | None = None  # [s] monotonic
    status: int = 0
    supply_mv: int = 0
    firmware: int = 0
    uptime_ms: int = 0
    reports: int = 0
    errors: int = 0
    last_error: str = ""


@dataclass
class LatencyStats:
    """Byte arrival (end of the read that completed the frame) → publish [s]."""

    samples: deque[float] = field(default_factory=lambda: deque(maxlen=2000))

    def add(self, dt: float) -> None:
        self.samples.append(dt)

    def summary(self) -> dict[str, float]:
        if not self.samples:
            return {"n": 0}
        s = sorted(self.samples)
        n = len(s)
        return {
            "n": n,
            "mean": sum(s) / n,
            "p50": s[n // 2],
            "p95": s[min(n - 1, int(0.95 * n))],
            "max": s[-1],
        }


MeasurementCallback = Callable[[Measurement, Any, float], None]
RawCallback = Callable[[MeasurementReport, Any, Slot | None], None]


class DriverCore:
    """Coordinator + parser + models on one :class:`SerialLink`.

    Args:
        link: the serial link.
        scheduler: TDMA coordinator.
        model: calibrated measurement models.
        stamp: returns the time stamp to attach to a slot (e.g. a ROS Time) when
            its sync is sent; opaque to the core.
        on_measurement(meas, stamp, t_arrival): a calibrated measurement.
        on_raw(report, stamp, slot): every measurement report (for recording).
        on_error(text): node ERROR frames and link events, for logging (node text is
            sanitised: printable ASCII, at most ERROR_TEXT_MAX characters).
        clock: monotonic clock [s].
        max_sources: API mode: source radios with a parser of their own, at most
            (least recently heard evicted, ``sources_evicted``).
        on_exception(exc): an exception escaping one loop iteration (a bug, or a
            callback that raised); counted in ``worker_errors``; the loop goes on
            while it returns True (default: always, the exception is lost).
    """

    def __init__(
        self,
        link: SerialLink,
        scheduler: TdmaScheduler,
        model: MeasurementModel,
        stamp: Callable[[], Any] = time.time,
        on_measurement: MeasurementCallback | None = None,
        on_raw: RawCallback | None = None,
        on_error: Callable[[str], None] | None = None,
        clock: Clock = time.monotonic,
        xbee_mode: str = "transparent",
        max_sources: int = 64,
        on_exception: Callable[[Exception], bool] | None = None,
    ) -> None:
        if xbee_mode not in XBEE_MODES:
            raise ValueError(f"xbee_mode must be one of {XBEE_MODES}, got {xbee_mode!r}")
        self.xbee_mode = xbee_mode
        self.api = (
            ApiDecoder(escaped=xbee_mode == "api_escaped") if xbee_mode != "transparent" else None
        )
        self.link = link
        self.scheduler = scheduler
        self.model = model
        self._stamp = stamp
        self.on_measurement = on_measurement
        self.on_raw = on_raw
        self.on_error = on_error
        self._clock = clock
        # a frame must arrive within its transmission time (10 bits/byte) plus slack
        stall = (MAX_PAYLOAD + 10) * 10 / max(link.baud, 1) + 0.02
        self._stall = stall
        self.parser = FrameParser(stall_timeout=stall)
        # API mode: one parser per source radio, least recently heard first; at most
        # max_sources (the 64-bit source address is chosen by whoever transmits: a flood
        # of fake sources evicts fake sources, counted in sources_evicted)
        self.source_parsers: OrderedDict[int, FrameParser] = OrderedDict()
        self.max_sources = int(max_sources)
        self.sources_evicted = 0
        self._evicted_stats = ParserStats()
        self.worker_errors = 0
        self.on_exception = on_exception
        self.stamps: dict[tuple[int, int], Any] = {}
        self.health: dict[int, NodeHealth] = {n: NodeHealth() for n in scheduler.node_ids}
        self.latency = LatencyStats()
        self.foreign_syncs = 0
        self.unknown_nodes = 0
        self.measurements = 0
        self.raw_reports = 0
        self._stop = threading.Event()
        self._was_open = False

    # -- loop ----------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        """Loop until :meth:`stop`; never raises (link trouble is handled in
        :meth:`step`; any other exception goes to ``on_exception``, see the class)."""
        while not self._stop.is_set():
            try:
                self.step(max_wait=0.02)
            except Exception as exc:  # the serial worker must not die silently
                self.worker_errors += 1
                if self.on_exception is not None and not self.on_exception(exc):
                    return
                self._stop.wait(0.001)  # an exception on every step must not spin hot

    def step(self, max_wait: float = 0.02) -> None:
        """One iteration: (re)connect, send a due sync, read and handle frames."""
        link = self.link
        if not link.is_open:
            if self._was_open:
                self._link_lost()
            if not link.try_open():
                self._stop.wait(min(max_wait * 5, max(0.005, link.time_to_retry())))
                return
            self._link_up()
        slot = self.scheduler.poll()
        if slot is not None:
            self.stamps[(slot.cycle, slot.slot)] = self._stamp()
            if len(self.stamps) > 64:
                self.stamps.pop(next(iter(self.stamps)))
            msg = slot.sync_message(
                self.scheduler.configuration, self.scheduler.slot_period, self.scheduler.node_ids
            )
            raw = encode(msg)
            if self.api is not None:
                raw = encode_api(transmit_request(raw), escaped=self.api.escaped)
            link.write(raw)
        timeout = min(max_wait, self.scheduler.time_to_next())
        data = link.read(timeout)
        now = self._clock()
        for fr in self._frames(data, now):
            self._handle(fr)

    def _frames(self, data: bytes, now: float) -> list[Frame]:
        if self.api is None:
            return self.parser.feed(data, now) if data else self.parser.poll(now)
        frames: list[Frame] = []
        for fd in self.api.feed(data) if data else ():
            pkt = parse_receive_packet(fd)
            if pkt is None:
                continue  # transmit / modem status: counted by the decoder
            src, rf = pkt
            frames += self._source_parser(src).feed(rf, now)
        for parser in self.source_parsers.values():
            frames += parser.poll(now)
        return frames

    def _source_parser(self, src: int) -> FrameParser:
        """The parser of source radio ``src`` (created, and the least recently heard
        one evicted beyond ``max_sources``)."""
        parser = self.source_parsers.get(src)
        if parser is not None:
            self.source_parsers.move_to_end(src)
            return parser
        while len(self.source_parsers) >= self.max_sources:
            _, old = self.source_parsers.popitem(last=False)
            _add_stats(self._evicted_stats, old.stats)
            self.sources_evicted += 1
        parser = self.source_parsers[src] = FrameParser(stall_timeout=self._stall)
        return parser

    def parser_stats(self) -> ParserStats:
        """Counters of all relloc parsers (one, or one per source radio in API mode,
        including those of evicted sources)."""
        parsers = [self.parser, *self.source_parsers.values()]
        total = ParserStats()
        _add_stats(total, self._evicted_stats)
        for p in parsers:
            _add_stats(total, p.stats)
        return total

    def _reset_parsers(self) -> None:
        self.parser.reset()
        for p in self.source_parsers.values():
            p.reset()
        if self.api is not None:
            self.api.reset()

    def _link_up(self) -> None:
        self._was_open = True
        self._reset_parsers()
        # slots that passed while the link was down were not "missed" by the
        # coordinator's timing; jump to the present without counting them
        self.scheduler.skip_to_now()
        if self.on_error:
            self.on_error(f"link up: {self.link.port_name}")

    def _link_lost(self) -> None:
        self._was_open = False
        self._reset_parsers()
        if self.on_error:
            self.on_error(f"link lost: {self.link.port_name}: {self.link.last_error}")

    # -- frames --------------------------------------------------------------------
    def _handle(self, fr: Frame) -> None:
        msg = fr.msg
        if isinstance(msg, MeasurementReport):
            self._on_report(msg, fr.t_arrival)
        elif isinstance(msg, Heartbeat):
            h = self.health.get(msg.node_id)
            if h is None:
                self.unknown_nodes += 1
                return
            h.last_heard = fr.t_arrival
            h.status, h.supply_mv, h.firmware, h.uptime_ms = (
                msg.status,
                msg.supply_mv,
                msg.firmware,
                msg.uptime_ms,
            )
        elif isinstance(msg, ErrorReport):
            # the text comes from the radio channel: never log it raw (forged log
            # lines, terminal escape sequences)
            text = sanitize_text(msg.text, ERROR_TEXT_MAX)
            h = self.health.get(msg.node_id)
            if h is not None:
                h.errors += 1
                h.last_error = f"{msg.code}: {text}"
            if self.on_error:
                self.on_error(f"node {msg.node_id} error {msg.code}: {text}")
        elif isinstance(msg, CycleSync):
            # another coordinator on the channel (or an echo): worth a diagnostic
            self.foreign_syncs += 1

    def _on_report(self, rep: MeasurementReport, t_arrival: float) -> None:
        h = self.health.get(rep.node_id)
        if h is None:
            self.unknown_nodes += 1
            return
        h.last_heard = t_arrival
        h.reports += 1
        h.status = rep.status
        slot = self.scheduler.report(rep.node_id, rep.cycle, rep.slot)
        stamp = self.stamps.get((rep.cycle, rep.slot)) if slot is not None else None
        if stamp is None:
            stamp = self._stamp()
        self.raw_reports += 1
        if self.on_raw:
            self.on_raw(rep, stamp, slot)
        if slot is None:
            return  # not a slot we scheduled: raw only, never a measurement
        if rep.transmitter_id != slot.transmitter_id:
            self.model.rejected["wrong_transmitter"] += 1
            return
        meas, _ = self.model.process(rep, slot.t_nominal)
        if meas is None:
            return
        self.measurements += 1
        if self.on_measurement:
            self.on_measurement(meas, stamp, t_arrival)


def _add_stats(total: ParserStats, st: ParserStats) -> None:
    """Add the counters of ``st`` to ``total`` (in place)."""
    total.bytes_in += st.bytes_in
    total.garbage_bytes += st.garbage_bytes
    total.frames_ok += st.frames_ok
    for k, v in st.frames_by_type.items():
        total.frames_by_type[k] = total.frames_by_type.get(k, 0) + v
    for k, v in st.rejected.items():
        total.rejected[k] += v
