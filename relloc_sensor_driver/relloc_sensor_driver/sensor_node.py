"""``sensor_node``: ROS 2 glue of the relloc sensor network driver (thesis ch. 2).

Opens the coordinator's serial port, runs the TDMA coordinator and parser
(:class:`~relloc_sensor_driver.core.driver.DriverCore`, in a worker thread),
and publishes

* ``relloc/range_bearing`` (relloc_msgs/RangeBearing): calibrated range,
  azimuth, elevation with variances in the observer's array frame
  (``frame_id_format``, default ``robot{id}/relloc_sensor``);
* ``relloc/raw_frames`` (relloc_msgs/RawSensorFrame): every report as received;
* ``/diagnostics``: link state, frame rate, rejected frames by reason, TDMA
  slot statistics, measurement rejections, latency, per-node health.

Parameters (defaults in ``config/sensor_node.yaml``) are declared once below.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_system_default

from relloc_filters import validation
from relloc_filters.core.streams import StreamMonitor
from relloc_filters.rosutil import (
    callback_guard,
    guarded,
    publish_diagnostics,
    publish_finite,
    spin,
)
from relloc_msgs.msg import RangeBearing, RawSensorFrame

from .core.calibration import (
    Measurement,
    MeasurementModel,
    NodeCalibration,
    default_calibration_path,
    load_calibration_files,
)
from .core.driver import DriverCore, SerialLink
from .core.protocol import Configuration, MeasurementReport
from .core.tdma import Slot, TdmaScheduler

_RO = True  # read-only: changing these at run time would need a restart of the network


def _desc(
    text: str,
    ptype: int,
    read_only: bool = False,
    frange: tuple[float, float] | None = None,
    irange: tuple[int, int] | None = None,
) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, type=ptype, read_only=read_only)
    if frange is not None:
        d.floating_point_range = [FloatingPointRange(from_value=frange[0], to_value=frange[1])]
    if irange is not None:
        d.integer_range = [IntegerRange(from_value=irange[0], to_value=irange[1], step=1)]
    return d


PARAMS: list[tuple[str, Any, ParameterDescriptor]] = [
    (
        "port",
        "/dev/ttyUSB0",
        _desc(
            "serial device of the coordinator radio (XBee transparent mode) or a pyserial URL",
            ParameterType.PARAMETER_STRING,
            _RO,
        ),
    ),
    (
        "baud",
        115200,
        _desc("UART bit rate", ParameterType.PARAMETER_INTEGER, _RO, irange=(1200, 4000000)),
    ),
    (
        "max_xbee_sources",
        64,
        _desc(
            "API mode: source radios with a frame parser of their own, at most (the least "
            "recently heard is evicted: a flood of forged 64-bit source addresses stays bounded)",
            ParameterType.PARAMETER_INTEGER,
            _RO,
            irange=(1, 4096),
        ),
    ),
    (
        "xbee_mode",
        "transparent",
        _desc(
            "coordinator radio mode: 'transparent' (ATAP 0), 'api' (ATAP 1) or "
            "'api_escaped' (ATAP 2); see docs/protocol.md",
            ParameterType.PARAMETER_STRING,
            _RO,
        ),
    ),
    (
        "node_ids",
        [1, 2, 3],
        _desc(
            "robot ids of the sensor nodes; Mesh transmit order",
            ParameterType.PARAMETER_INTEGER_ARRAY,
            _RO,
        ),
    ),
    (
        "configuration",
        "star",
        _desc(
            "TDMA measurement configuration, thesis §2.3.4: 'star' or 'mesh'",
            ParameterType.PARAMETER_STRING,
            _RO,
        ),
    ),
    (
        "star_transmitter",
        0,
        _desc(
            "Star's fixed transmitter (robot id); 0 = first of node_ids",
            ParameterType.PARAMETER_INTEGER,
            _RO,
            irange=(0, 65535),
        ),
    ),
    (
        "slot_period",
        0.1,
        _desc(
            "[s] TDMA slot T (Star cycle T, Mesh cycle nT); thesis T = 100 ms",
            ParameterType.PARAMETER_DOUBLE,
            _RO,
            frange=(0.01, 10.0),
        ),
    ),
    (
        "late_tolerance",
        0.01,
        _desc(
            "[s] a sync sent later than this after its slot start is counted late",
            ParameterType.PARAMETER_DOUBLE,
            _RO,
            frange=(0.0, 10.0),
        ),
    ),
    (
        "calibration_default",
        "",
        _desc(
            "calibration YAML for nodes without their own; '' = the package's "
            "config/calibration_default.yaml (thesis §2.3.3 parameters)",
            ParameterType.PARAMETER_STRING,
            _RO,
        ),
    ),
    (
        "calibration_files",
        [""],
        _desc(
            "per-node calibration YAML files as 'id=path' (e.g. '2=/calib/node2.yaml')",
            ParameterType.PARAMETER_STRING_ARRAY,
            _RO,
        ),
    ),
    (
        "frame_id_format",
        "robot{id}/relloc_sensor",
        _desc(
            "header.frame_id of a measurement; {id} = observer robot id",
            ParameterType.PARAMETER_STRING,
            _RO,
        ),
    ),
    (
        "range_bearing_topic_format",
        "relloc/range_bearing",
        _desc(
            "topic of the measurements; with {id} one topic per observer, e.g. "
            "'/robot{id}/relloc/range_bearing' when one coordinator serves a whole team",
            ParameterType.PARAMETER_STRING,
            _RO,
        ),
    ),
    (
        "reconnect_min_backoff",
        0.1,
        _desc(
            "[s] first reconnect delay after the port disappeared",
            ParameterType.PARAMETER_DOUBLE,
            _RO,
            frange=(0.01, 60.0),
        ),
    ),
    (
        "reconnect_max_backoff",
        2.0,
        _desc(
            "[s] reconnect delay cap (doubles per failed attempt)",
            ParameterType.PARAMETER_DOUBLE,
            _RO,
            frange=(0.01, 600.0),
        ),
    ),
    (
        "diagnostics_period",
        1.0,
        _desc("[s] /diagnostics period", ParameterType.PARAMETER_DOUBLE, _RO, frange=(0.05, 60.0)),
    ),
    (
        "node_timeout",
        3.0,
        _desc(
            "[s] a node not heard for this long is reported stale",
            ParameterType.PARAMETER_DOUBLE,
            _RO,
            frange=(0.1, 600.0),
        ),
    ),
]


class SensorNode(Node):
    """One driver for one coordinator radio (all nodes of its network).

    Args:
        qos: publisher QoS (REP 2003: drivers publish with system defaults).
        clock: monotonic clock of the driver core (tests may inject one).
    """

    def __init__(
        self,
        qos: QoSProfile = qos_profile_system_default,
        clock: Any = time.monotonic,
        **kwargs: Any,
    ) -> None:
        super().__init__("relloc_sensor_driver", **kwargs)
        for name, default, desc in PARAMS:
            self.declare_parameter(name, default, desc)
        p = {name: self.get_parameter(name).value for name, _, _ in PARAMS}
        conf = str(p["configuration"]).strip().lower()
        if conf not in ("star", "mesh"):
            raise ValueError(f"configuration must be 'star' or 'mesh', got {conf!r}")
        node_ids = [int(n) for n in p["node_ids"]]
        self._frame_fmt = str(p["frame_id_format"])
        self._node_timeout = float(p["node_timeout"])
        self._clock_mono = clock

        default_cal = self._load_default(str(p["calibration_default"]))
        cals = self._load_per_node(list(p["calibration_files"]), node_ids)
        # TDMA slots on the clock in use: under use_sim_time (emulated sensor nodes fed
        # by a simulator that may run slower than real time) a slot is T of sim time, so
        # the measurement rate and the stamps (the slot's sync time) follow the simulation
        sim_time = bool(self.get_parameter("use_sim_time").value)
        slot_clock = self._node_seconds if sim_time and clock is time.monotonic else clock
        self.scheduler = TdmaScheduler(
            node_ids,
            Configuration.STAR if conf == "star" else Configuration.MESH,
            float(p["slot_period"]),
            clock=slot_clock,
            star_transmitter=int(p["star_transmitter"]) or None,
            late_tolerance=float(p["late_tolerance"]),
        )
        self.link = SerialLink(
            str(p["port"]),
            int(p["baud"]),
            float(p["reconnect_min_backoff"]),
            float(p["reconnect_max_backoff"]),
            clock=clock,
        )
        self.core = DriverCore(
            self.link,
            self.scheduler,
            MeasurementModel(cals, default_cal),
            stamp=lambda: self.get_clock().now().to_msg(),
            on_measurement=self._publish_measurement,
            on_raw=self._publish_raw,
            on_error=self._on_link_text,
            clock=clock,
            xbee_mode=str(p["xbee_mode"]),
            max_sources=int(p["max_xbee_sources"]),
            on_exception=self._on_worker_exception,
        )
        # one topic for all observers, or one per observer when the format has {id}
        rb_fmt = str(p["range_bearing_topic_format"])
        shared = None if "{id}" in rb_fmt else self.create_publisher(RangeBearing, rb_fmt, qos)
        self._pubs_rb = {
            n: shared or self.create_publisher(RangeBearing, rb_fmt.format(id=n), qos)
            for n in node_ids
        }
        self._pub_raw = self.create_publisher(RawSensorFrame, "relloc/raw_frames", qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        #: the input stream of this node is the serial link: per published measurement
        #: topic, lag = node clock at publish − slot stamp, delay = publish − frame arrival
        self.monitor = StreamMonitor()
        self._last_diag: dict[str, float] = {"t": clock()}
        self._last_counts: dict[str, int] = {}
        self.create_timer(float(p["diagnostics_period"]), self._publish_diagnostics)
        self._worker = threading.Thread(target=self.core.run, name="relloc_serial", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"relloc sensor driver: {conf} over {p['port']} @ {p['baud']} baud, nodes "
            f"{node_ids}, T = {p['slot_period']} s"
        )

    def _node_seconds(self) -> float:
        """The node clock [s] (sim time under ``use_sim_time``)."""
        return 1e-9 * float(self.get_clock().now().nanoseconds)

    # -- setup ---------------------------------------------------------------------
    def _load_default(self, path: str) -> NodeCalibration:
        cand = Path(path) if path else default_calibration_path()
        if cand is None:
            self.get_logger().warn("no calibration_default.yaml found; built-in thesis values")
            return NodeCalibration()
        return NodeCalibration.load(cand)

    def _load_per_node(self, entries: list[str], node_ids: list[int]) -> dict[int, NodeCalibration]:
        out = load_calibration_files(entries)
        for nid in sorted(set(out) - set(node_ids)):
            self.get_logger().warn(f"calibration for node {nid} which is not in node_ids")
        return out

    def stop(self) -> None:
        self.core.stop()
        self._worker.join(timeout=2.0)
        self.link.close()

    # -- worker thread events ------------------------------------------------------
    def _on_link_text(self, text: str) -> None:
        """Link events and node ERROR frames (already sanitised by the core): logged,
        at most once per period per kind (a flood of ERROR frames is not a log flood);
        "link lost" and node ERROR frames at ERROR, "link up" at WARN."""
        kind = "link" if text.startswith("link ") else "node_error"
        error = not text.startswith("link up")
        callback_guard(self).log_limited(("sensor_link", kind), text, error=error)

    def _on_worker_exception(self, exc: Exception) -> bool:
        """An exception escaped one serial loop iteration: counted (diagnostics
        ``rejected_serial_worker_exception_<Type>``), logged rate-limited; the worker
        goes on. After shutdown (``RCLError: publisher's context is invalid``) it
        stops quietly."""
        guard = callback_guard(self)
        if not guard.context_ok():
            return False
        detail = f"{type(exc).__name__}: {exc}"
        guard.reject(
            "serial_worker", validation.Rejected(f"exception_{type(exc).__name__}", detail)
        )
        return True

    # -- publishing (worker thread) ------------------------------------------------
    @guarded("range_bearing_out")
    def _publish_measurement(self, m: Measurement, stamp: Any, t_arrival: float) -> None:
        msg = RangeBearing()
        msg.header.stamp = stamp
        msg.header.frame_id = self._frame_fmt.format(id=m.observer_id)
        msg.observer_id = m.observer_id
        msg.target_id = m.target_id
        msg.range = m.range
        msg.azimuth = m.azimuth
        msg.elevation = m.elevation
        msg.range_variance = m.range_variance
        msg.azimuth_variance = m.azimuth_variance
        msg.elevation_variance = m.elevation_variance
        msg.bearing_source = m.bearing_source
        msg.tdma_cycle = m.cycle & 0xFFFFFFFF
        msg.tdma_slot = m.slot
        if publish_finite(self, self._pubs_rb[m.observer_id], msg, "range_bearing_out"):
            delay = self._clock_mono() - t_arrival
            self.core.latency.add(delay)
            try:  # lag of the published measurement (stamp = its slot's sync time)
                t_stamp: float | None = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
            except (AttributeError, TypeError, ValueError):
                t_stamp = None
            topic = getattr(self._pubs_rb[m.observer_id], "topic_name", "relloc/range_bearing")
            self.monitor.record(topic, t_stamp, self._node_seconds(), None, delay)

    @guarded("raw_frames_out")
    def _publish_raw(self, rep: MeasurementReport, stamp: Any, slot: Slot | None) -> None:
        msg = RawSensorFrame()
        msg.header.stamp = stamp
        msg.header.frame_id = self._frame_fmt.format(id=rep.node_id)
        msg.node_id = rep.node_id
        msg.transmitter_id = rep.transmitter_id
        msg.role = int(rep.role)
        msg.tdma_cycle = rep.cycle & 0xFFFFFFFF
        msg.tdma_slot = rep.slot
        msg.toa = [float(t) for t in rep.toa]
        msg.ir_seen = bool(rep.ir_seen)
        msg.ir_u = float(rep.ir_u) if rep.ir_seen else math.nan
        msg.ir_v = float(rep.ir_v) if rep.ir_seen else math.nan
        msg.pan_angle = float(rep.pan_angle)
        msg.status = int(rep.status)
        self._pub_raw.publish(msg)

    # -- diagnostics (executor thread) ---------------------------------------------
    @guarded("diagnostics")
    def _publish_diagnostics(self) -> None:
        now = self._clock_mono()
        dt = max(1e-6, now - self._last_diag["t"])
        self._last_diag["t"] = now
        core, link, ps, ts = self.core, self.link, self.core.parser_stats(), self.scheduler.stats
        counts = {
            "frames_ok": ps.frames_ok,
            "rejected": ps.rejected_total,
            "measurements": core.measurements,
            "missing": sum(ts.missing_reports.values()),
            "expected": ts.reports_ok + sum(ts.missing_reports.values()),
            "evicted": core.sources_evicted,
        }
        delta = {k: v - self._last_counts.get(k, 0) for k, v in counts.items()}
        self._last_counts = counts
        name = self.get_fully_qualified_name()

        def kv(d: dict[str, Any]) -> list[KeyValue]:
            return [KeyValue(key=str(k), value=str(v)) for k, v in d.items()]

        statuses = []
        # link
        up = link.is_open
        lvl = DiagnosticStatus.OK
        msg = "connected"
        if not up:
            lvl, msg = DiagnosticStatus.ERROR, "link lost, reconnecting"
        elif delta["frames_ok"] == 0:
            lvl, msg = DiagnosticStatus.WARN, "connected, no frames"
        elif delta["evicted"]:
            lvl = DiagnosticStatus.WARN
            msg = f"xbee source table full: {delta['evicted']} sources evicted (forged addresses?)"
        statuses.append(
            DiagnosticStatus(
                level=lvl,
                name=f"{name}: link",
                message=msg,
                hardware_id=link.port_name,
                values=kv(
                    {
                        "link_state": "up" if up else "down",
                        "port": link.port_name,
                        "baud": link.baud,
                        "connects": link.connects,
                        "disconnects": link.disconnects,
                        "open_failures": link.open_failures,
                        "down_for_s": f"{now - link.down_since:.2f}" if link.down_since else "0",
                        "last_error": link.last_error,
                        "bytes_rx": link.bytes_rx,
                        "bytes_tx": link.bytes_tx,
                        "xbee_mode": core.xbee_mode,
                        "worker_errors": core.worker_errors,
                        **callback_guard(self).diagnostic_values(),
                        **(
                            {
                                "xbee_frames_ok": core.api.stats.frames_ok,
                                "xbee_bad_checksum": core.api.stats.bad_checksum,
                                "xbee_bad_length": core.api.stats.bad_length,
                                "xbee_sources": len(core.source_parsers),
                                "xbee_sources_evicted": core.sources_evicted,
                            }
                            if core.api is not None
                            else {}
                        ),
                    }
                ),
            )
        )
        # parser
        rej_rate = delta["rejected"] / max(1, delta["rejected"] + delta["frames_ok"])
        statuses.append(
            DiagnosticStatus(
                level=DiagnosticStatus.WARN if rej_rate > 0.05 else DiagnosticStatus.OK,
                name=f"{name}: parser",
                message=f"{delta['frames_ok'] / dt:.1f} frames/s, {rej_rate:.1%} rejected",
                hardware_id=link.port_name,
                values=kv(
                    {
                        "frame_rate_hz": f"{delta['frames_ok'] / dt:.2f}",
                        "frames_ok": ps.frames_ok,
                        "garbage_bytes": ps.garbage_bytes,
                        **{f"frames_{k.lower()}": v for k, v in ps.frames_by_type.items()},
                        **{f"rejected_{k}": v for k, v in ps.rejected.items()},
                    }
                ),
            )
        )
        # tdma
        miss_rate = delta["missing"] / max(1, delta["expected"])
        sched = self.scheduler
        statuses.append(
            DiagnosticStatus(
                level=DiagnosticStatus.WARN if miss_rate > 0.2 else DiagnosticStatus.OK,
                name=f"{name}: tdma",
                message=f"{sched.configuration.name.lower()}, {miss_rate:.0%} reports missing",
                hardware_id=link.port_name,
                values=kv(
                    {
                        "configuration": sched.configuration.name.lower(),
                        "slot_period_s": sched.slot_period,
                        "cycle_period_s": sched.cycle_period,
                        "slots_sent": ts.slots_sent,
                        "late_syncs": ts.late_syncs,
                        "missed_slots": ts.missed_slots,
                        "max_sync_lateness_s": f"{ts.max_lateness:.4f}",
                        "reports_ok": ts.reports_ok,
                        "late_reports": ts.late_reports,
                        "unexpected_reports": ts.unexpected_reports,
                        "foreign_syncs": core.foreign_syncs,
                        "unknown_node_frames": core.unknown_nodes,
                        **{f"missing_reports_node{k}": v for k, v in ts.missing_reports.items()},
                    }
                ),
            )
        )
        # measurements
        lat = core.latency.summary()
        statuses.append(
            DiagnosticStatus(
                level=DiagnosticStatus.OK,
                name=f"{name}: measurements",
                message=f"{delta['measurements'] / dt:.1f} measurements/s",
                hardware_id=link.port_name,
                values=kv(
                    {
                        "measurement_rate_hz": f"{delta['measurements'] / dt:.2f}",
                        "published": core.measurements,
                        "raw_reports": core.raw_reports,
                        **{f"rejected_{k}": v for k, v in core.model.rejected.items()},
                        **{f"ir_dropped_{k}": v for k, v in core.model.ir_dropped.items()},
                        **{
                            f"latency_{k}_s": (f"{v:.6f}" if k != "n" else v)
                            for k, v in lat.items()
                        },
                    }
                ),
            )
        )
        # nodes
        for nid, h in core.health.items():
            age = None if h.last_heard is None else now - h.last_heard
            stale = age is None or age > self._node_timeout
            statuses.append(
                DiagnosticStatus(
                    level=DiagnosticStatus.WARN if stale or h.status else DiagnosticStatus.OK,
                    name=f"{name}: node {nid}",
                    message="not heard" if stale else ("status bits set" if h.status else "ok"),
                    hardware_id=f"relloc_node_{nid}",
                    values=kv(
                        {
                            "last_heard_s": "never" if age is None else f"{age:.2f}",
                            "status": h.status,
                            "supply_mv": h.supply_mv,
                            "firmware": h.firmware,
                            "reports": h.reports,
                            "errors": h.errors,
                            "last_error": h.last_error,
                        }
                    ),
                )
            )
        # inputs: the serial link's reports (lost = expected TDMA reports not received)
        lost = sum(ts.missing_reports.values())
        statuses.insert(
            0,
            DiagnosticStatus(
                level=DiagnosticStatus.WARN if delta["missing"] else DiagnosticStatus.OK,
                name=f"{name}: inputs",
                message=f"{lost} reports lost in all",
                hardware_id=name,
                values=kv({"inputs_lost": lost, **self.monitor.values()}),
            ),
        )
        publish_diagnostics(self, self._pub_diag, *statuses)


def main(args: list[str] | None = None) -> None:
    spin(SensorNode, args, on_exit=SensorNode.stop)


if __name__ == "__main__":
    main()
