"""Input monitor (core) and InputStreams (rclpy): lag, losses, stamp order."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from relloc_filters.core.streams import StreamMonitor


def test_sequence_gaps_counted_per_publisher_without_false_losses() -> None:
    mon = StreamMonitor()
    # two publishers interleaved, nothing lost
    for k in range(1, 6):
        mon.record("a", None, None, sequence=k)
        mon.record("a", None, None, sequence=k)
    assert mon.stream("a").lost == 0
    # one of them skips 3 numbers
    mon.record("a", None, None, sequence=9)
    mon.record("a", None, None, sequence=6)
    assert mon.stream("a").lost == 3
    # a restarted publisher starts again at 1: not a loss
    mon.record("a", None, None, sequence=1)
    assert mon.stream("a").lost == 3
    assert mon.total_lost() == 3 and mon.stream("a").received == 13


def test_lag_percentiles_and_values() -> None:
    mon = StreamMonitor(window=100)
    for k in range(200):
        mon.record("/r/odom", 10.0 + 0.01 * k, 10.0 + 0.01 * k + 0.001 * (k % 100), k + 1, 0.002)
    p = mon.stream("/r/odom").percentiles()
    assert p["lag_p50_s"] == pytest.approx(0.0495, abs=1e-3)
    assert p["lag_p99_s"] == pytest.approx(0.098, abs=1e-3)
    assert p["delay_p99_s"] == pytest.approx(0.002)
    v = mon.values()
    assert v["/r/odom/received"] == "200" and v["/r/odom/lost"] == "0"
    assert float(v["/r/odom/lag_max_s"]) == pytest.approx(0.099, abs=1e-6)
    assert math.isnan(StreamMonitor().stream("x").percentiles()["lag_p99_s"])


def test_input_streams_take_waiting_messages_in_stamp_order_and_count_overflow() -> None:
    rclpy = pytest.importorskip("rclpy")
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu

    from relloc_filters.rosinputs import InputStreams, input_qos

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=171)
    try:
        node = rclpy.create_node("streams_under_test", context=ctx)
        probe = rclpy.create_node("streams_probe", context=ctx)
        seen: list[tuple[str, float]] = []
        inputs = InputStreams(node)
        inputs.subscribe(Odometry, "odom", lambda m: seen.append(("odom", _t(m))), rate_hz=5.0)
        inputs.subscribe(Imu, "imu", lambda m: seen.append(("imu", _t(m))), rate_hz=5.0)
        assert input_qos(5.0).depth == 10 and input_qos(100.0).depth == 200
        po = probe.create_publisher(Odometry, "odom", 100)
        pi = probe.create_publisher(Imu, "imu", 100)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (
            po.get_subscription_count() and pi.get_subscription_count()
        ):
            time.sleep(0.05)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        m = Odometry()
        m.header.stamp.sec = 99
        po.publish(m)  # the first of a publisher: its sequence number starts the count
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not seen:
            ex.spin_once(timeout_sec=0.1)
        seen.clear()
        # a stalled node: 15 odometry messages (queue depth 10) and 3 IMU messages wait
        for k in range(15):
            m = Odometry()
            m.header.stamp.sec, m.header.stamp.nanosec = 100, 10_000_000 * (2 * k)
            po.publish(m)
        for k in range(3):
            m = Imu()
            m.header.stamp.sec, m.header.stamp.nanosec = 100, 10_000_000 * (2 * k + 11)
            pi.publish(m)
        time.sleep(0.5)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and len(seen) < 13:
            ex.spin_once(timeout_sec=0.1)
        ts = [t for _, t in seen]
        assert len(seen) == 13 and ts == sorted(ts), seen
        assert [k for k, _ in seen].count("imu") == 3
        st = inputs.status()
        kv = {v.key: v.value for v in st.values}
        # the 5 oldest odometry messages were pushed out of the queue: counted, not hidden
        assert kv["/odom/lost"] == "5" and kv["/odom/received"] == "11"
        assert kv["/imu/lost"] == "0" and kv["inputs_lost"] == "5"
        assert st.level == st.WARN
        assert inputs.status().level == st.OK  # nothing new lost since
        ex.shutdown()
        node.destroy_node()
        probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def _t(m: object) -> float:
    s = m.header.stamp  # type: ignore[attr-defined]
    return float(s.sec) + 1e-9 * float(s.nanosec)


def test_wait_for_stream_holds_until_the_reference_reaches_the_stamp() -> None:
    from relloc_filters.core.streams import WaitForStream

    g = WaitForStream(max_wait=0.5, live_within=1.0)
    assert g.offer(1.0, "a") == ["a"]  # no reference yet: not live, at once
    assert g.reference(1.0) == []
    assert g.offer(1.0, "b") == ["b"]  # the reference is there
    assert g.offer(1.05, "c") == [] and g.offer(1.02, "d") == []  # wait
    assert g.reference(1.03) == ["d"]  # before the sample at 1.03, in stamp order
    assert g.reference(1.06) == ["c"]
    # the reference stops: held until 0.5 s of later inputs, then in order
    assert g.offer(1.1, "e") == [] and g.offer(1.5, "f") == []
    assert g.offer(1.61, "g") == ["e"] and g.released_by_timeout == 1
    # a reference more than live_within behind: not live, nothing waits
    assert g.offer(3.0, "h") == ["f", "g", "h"]
    assert g.flush() == [] and g.held_total == 6


def test_drain_applies_the_waiting_clock_before_judging_inputs() -> None:
    """Under use_sim_time the node clock comes from /clock; a drain that took inputs
    without the /clock message waiting beside them judged them against a clock that
    lagged their stamps (fuser_node refused 50-200 of 330 odometry messages in a
    loaded demo as stamp_future). The drain applies the newest /clock first."""
    rclpy = pytest.importorskip("rclpy")
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from relloc_filters.rosinputs import InputStreams

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=172)
    try:
        node = rclpy.create_node(
            "clock_under_test",
            context=ctx,
            parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
        )
        probe = rclpy.create_node("clock_probe", context=ctx)
        clock_at: list[float] = []
        inputs = InputStreams(node)
        inputs.subscribe(
            Odometry,
            "odom",
            lambda m: clock_at.append(node.get_clock().now().nanoseconds * 1e-9),
            rate_hz=5.0,
        )
        pc = probe.create_publisher(
            Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
        po = probe.create_publisher(Odometry, "odom", 10)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (
            po.get_subscription_count() and pc.get_subscription_count()
        ):
            time.sleep(0.05)
        c = Clock()
        c.clock.sec = 42
        pc.publish(c)
        po.publish(Odometry())
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not clock_at:
            time.sleep(0.05)
            inputs.drain()  # no executor: only the drain takes anything
        assert clock_at == [42.0]
        node.destroy_node()
        probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_a_lagging_stream_is_no_time_jump_but_two_timelines_are() -> None:
    """A batch is sorted by stamp unless its stamps have a gap of more than MAX_STALL_S:
    imu/data 2-5 s behind the odometry (a busy attitude_node) is one timeline and
    must be sorted (unsorted, the fuser saw fixes 2 s older after all odometry and
    reset itself); a bag loop (stamps 100.x then 0.x) is two and is kept as taken."""
    pytest.importorskip("rclpy")
    from relloc_filters.rosinputs import MAX_STALL_S, _has_time_jump

    lagging = [1.3 + 0.01 * k for k in range(500)] + [6.0, 6.05, 6.1]
    assert max(lagging) - min(lagging) > MAX_STALL_S
    assert not _has_time_jump(lagging)
    assert _has_time_jump([100.0, 100.1, 0.0, 0.1])
    assert not _has_time_jump([5.0, -math.inf, 5.1])  # unstamped inputs do not count


def test_record_many_equals_record_one_at_a_time() -> None:
    """StreamMonitor.record_many (the input layer's drain) keeps what record() per message
    keeps: counts, lags, delays, losses over two interleaved publishers and a restart."""
    rng = np.random.default_rng(5)
    a, b = StreamMonitor(window=50), StreamMonitor(window=50)
    seq_a, seq_b = 0, 100
    for _ in range(40):
        stamps: list[float | None] = []
        seqs: list[int | None] = []
        delays: list[float | None] = []
        for _ in range(int(rng.integers(0, 12))):
            if rng.random() < 0.5:
                seq_a += int(rng.integers(1, 3))
                seqs.append(seq_a)
            else:
                seq_b += 1
                seqs.append(seq_b if rng.random() < 0.95 else 1)
            stamps.append(None if rng.random() < 0.1 else float(rng.uniform(0.0, 1.0)))
            delays.append(None if rng.random() < 0.1 else float(rng.uniform(0.0, 0.01)))
        now = float(rng.uniform(0.5, 1.5))
        for t, q, d in zip(stamps, seqs, delays, strict=True):
            a.record("x", t, now, q, d)
        b.record_many("x", stamps, now, seqs, delays)
    sa, sb = a.stream("x"), b.stream("x")
    assert (sa.received, sa.lost, sa.lag_max, sa.delay_max, sa.tails) == (
        sb.received,
        sb.lost,
        sb.lag_max,
        sb.delay_max,
        sb.tails,
    )
    assert list(sa.lags) == list(sb.lags) and list(sa.delays) == list(sb.delays)
    assert a.values() == b.values()
