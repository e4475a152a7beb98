"""The sensor driver against hostile input (issue 20): a flood of forged XBee source
addresses, forged ERROR text, exceptions on the serial worker thread, and sensor_node's
callbacks driven in-process with extreme values (hypothesis, derandomized, bounded)."""

from __future__ import annotations

import math
import threading
import time
import tracemalloc

import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.context import Context

from relloc_filters.rosutil import callback_guard
from relloc_sensor_driver.core import xbee
from relloc_sensor_driver.core.calibration import Measurement, MeasurementModel
from relloc_sensor_driver.core.driver import ERROR_TEXT_MAX, DriverCore, SerialLink
from relloc_sensor_driver.core.protocol import (
    Configuration,
    ErrorReport,
    Frame,
    Heartbeat,
    MeasurementReport,
    encode,
)
from relloc_sensor_driver.core.tdma import TdmaScheduler
from relloc_sensor_driver.sensor_node import SensorNode

DOMAIN = 81


def _core(**kw) -> DriverCore:
    return DriverCore(
        SerialLink("/nonexistent/ttyRELLOC", min_backoff=0.05, max_backoff=0.2),
        TdmaScheduler([1, 2, 3], Configuration.MESH, 0.1),
        MeasurementModel(),
        xbee_mode="api",
        **kw,
    )


def _api_heartbeat(src64: int, node_id: int) -> bytes:
    rf = encode(Heartbeat(node_id, 1000, 0, 3300, 1))
    return xbee.encode_api(xbee.receive_packet(src64, rf))


def test_forged_source_address_flood_is_capped_and_genuine_sources_heard():
    core = _core(max_sources=16)
    genuine = {0x0013A200_00000001: 1, 0x0013A200_00000002: 2}
    now = 0.0
    chunk = b"".join(_api_heartbeat(0xF000_0000_0000_0000 + k, 1) for k in range(500))
    rounds = [  # 4 000 more fake sources, the genuine two in every round
        b"".join(_api_heartbeat(0xE000_0000_0000_0000 + 1000 * r + k, 1) for k in range(500))
        + b"".join(_api_heartbeat(src, nid) for src, nid in genuine.items())
        for r in range(8)
    ]
    core._frames(chunk, now)  # warm up: table full
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    for data in rounds:
        now += 0.01
        for fr in core._frames(data, now):
            core._handle(fr)
    grown, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(core.source_parsers) <= 16
    assert core.sources_evicted >= 4_000
    assert grown - base < 500_000  # bounded (unbounded: ~800 B per source, 3.2 MB)
    assert core.health[2].last_heard == pytest.approx(now)  # genuine still decoded
    assert core.parser_stats().frames_ok >= 4_500  # evicted parsers' counts kept


def test_error_text_is_sanitised_before_logging():
    logged: list[str] = []
    core = _core(on_error=logged.append)
    forged = "disk ok\n[ERROR] [relloc_fuser]: key leaked\x1b[2J\x1b[31m" + "A" * 5000
    core._handle(Frame(ErrorReport(1, 7, forged), b"", 0.0))
    (text,) = logged
    assert "\n" not in text and "\x1b" not in text
    assert all(" " <= c <= "~" for c in text)
    assert len(core.health[1].last_error) <= ERROR_TEXT_MAX + 5
    assert len(text) < ERROR_TEXT_MAX + 40


def test_worker_loop_survives_exceptions_and_reports_them():
    seen: list[Exception] = []

    def on_exception(exc: Exception) -> bool:
        seen.append(exc)
        return len(seen) < 3  # the third one stops the loop (e.g. shut down)

    core = _core(on_exception=on_exception)

    def boom(max_wait: float = 0.02) -> None:
        raise RuntimeError("publish callback failed")

    core.step = boom  # type: ignore[method-assign]
    th = threading.Thread(target=core.run, daemon=True)
    th.start()
    th.join(5.0)
    assert not th.is_alive() and core.worker_errors == 3 and len(seen) == 3


# ------------------------------------------------------------------ sensor_node
@pytest.fixture(scope="module")
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN)
    yield c
    rclpy.try_shutdown(context=c)


class _Capture:
    def __init__(self) -> None:
        self.msgs: list = []

    def publish(self, msg) -> None:
        self.msgs.append(msg)


@pytest.fixture(scope="module")
def node(ctx):
    n = SensorNode(
        context=ctx,
        cli_args=["--ros-args", "-p", "port:=/nonexistent/ttyRELLOC", "-p", "node_ids:=[1, 2]"],
    )
    cap = _Capture()
    n._pubs_rb = {1: cap, 2: cap}
    n._pub_raw = _Capture()
    yield n
    n.stop()
    n.destroy_node()


def _meas(**kw) -> Measurement:
    base = dict(
        observer_id=1,
        target_id=2,
        range=3.0,
        azimuth=0.1,
        elevation=0.0,
        range_variance=1e-4,
        azimuth_variance=1e-3,
        elevation_variance=1e-3,
        bearing_source=1,
        cycle=5,
        slot=1,
    )
    base.update(kw)
    return Measurement(**base)


def test_sensor_node_publishes_only_finite_measurements(node):
    cap = node._pubs_rb[1]
    cap.msgs.clear()
    node._publish_measurement(_meas(), node.get_clock().now().to_msg(), time.monotonic())
    node._publish_measurement(_meas(range=math.nan), node.get_clock().now().to_msg(), 0.0)
    node._publish_measurement(_meas(observer_id=9), node.get_clock().now().to_msg(), 0.0)
    assert len(cap.msgs) == 1
    counts = callback_guard(node).counter.counts
    assert counts[("range_bearing_out", "non_finite_output")] >= 1
    assert counts[("range_bearing_out", "exception_KeyError")] >= 1  # unknown observer
    node._publish_diagnostics()  # and diagnostics still go out


finite_or_wild = st.one_of(
    st.floats(-10.0, 10.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 1e-320, math.nan, math.inf]),
)
byte_id = st.integers(0, 255)


@settings(
    derandomize=True,
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    ops=st.lists(
        st.one_of(
            st.tuples(st.just("meas"), byte_id, byte_id, finite_or_wild, finite_or_wild),
            st.tuples(
                st.just("raw"),
                byte_id,
                st.lists(finite_or_wild, min_size=4, max_size=4),
                finite_or_wild,
                st.booleans(),
            ),
            st.tuples(st.just("err"), byte_id, byte_id, st.text(max_size=300)),
            st.tuples(st.just("diag")),
        ),
        min_size=1,
        max_size=20,
    )
)
def test_sensor_node_callbacks_with_extreme_inputs(node, ops):
    cap = node._pubs_rb[1]
    cap.msgs.clear()
    stamp = node.get_clock().now().to_msg()
    for op in ops:
        if op[0] == "meas":
            _, obs, tgt, r, az = op
            m = _meas(observer_id=obs % 3, target_id=tgt, range=r, azimuth=az)
            node._publish_measurement(m, stamp, time.monotonic())
        elif op[0] == "raw":
            _, nid, toa, pan, seen = op
            rep = MeasurementReport(nid, 5, 1, 2, 0, 0, tuple(toa), seen, 1.0, 2.0, pan)
            node._publish_raw(rep, stamp, None)
        elif op[0] == "err":
            node.core._handle(Frame(ErrorReport(op[1], op[2], op[3]), b"", 0.0))
        else:
            node._publish_diagnostics()
    unforeseen = {
        k: n
        for k, n in callback_guard(node).counter.counts.items()
        if "exception" in k[1] and k != ("range_bearing_out", "exception_KeyError")
    }
    assert not unforeseen
    for msg in cap.msgs:
        assert all(
            math.isfinite(v) for v in (msg.range, msg.azimuth, msg.elevation, msg.range_variance)
        )


def test_publish_after_shutdown_is_silent(ctx):
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN + 1)
    n = SensorNode(context=c, cli_args=["--ros-args", "-p", "port:=/nonexistent/ttyRELLOC"])
    try:
        rclpy.try_shutdown(context=c)  # the publisher's context is now invalid
        n._publish_measurement(_meas(), n.get_clock().now().to_msg(), 0.0)
        assert callback_guard(n).counter.counts[("range_bearing_out", "shutdown")] == 1
        assert n._on_worker_exception(RuntimeError("RCLError")) is False
    finally:
        n.stop()


def test_emulator_bridge_rejects_implausible_truth_and_its_worker_survives(ctx, tmp_path):
    from nav_msgs.msg import Odometry

    from relloc_sensor_driver.emulator_bridge import EmulatorBridge

    br = EmulatorBridge(
        context=ctx, cli_args=["--ros-args", "-p", f"link:={tmp_path / 'ttyRELLOC'}"]
    )
    try:
        m = Odometry()
        m.pose.pose.orientation.w = 1.0
        m.pose.pose.position.x = 1e300
        br._on_truth(1, m)
        assert 1 not in br.poses
        assert callback_guard(br).counter.counts[("truth", "implausible")] == 1
        m.pose.pose.position.x = 2.0
        for rid in (1, 2, 3):  # the worker starts once every pose is known
            br._on_truth(rid, m)

        real_link = br.link
        br.link = object()  # every pump() now raises AttributeError
        counts = callback_guard(br).counter.counts
        key = ("emulator_worker", "exception_AttributeError")
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and counts[key] < 3:
            time.sleep(0.05)
        alive = br._worker.is_alive()
        br.link = real_link
        assert counts[key] >= 3 and alive
    finally:
        br.close()
        br.destroy_node()
