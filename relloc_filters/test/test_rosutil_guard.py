"""rosutil's last-resort callback guard, finite-output publishing and stamp helpers
(issue 20), in-process in a private rclpy context."""

from __future__ import annotations

import math

import pytest
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovariance
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import Imu

from relloc_filters import validation
from relloc_filters.rosutil import (
    callback_guard,
    check_finite_message,
    guarded,
    publish_finite,
    stamp_of,
)

DOMAIN = 77


class _Probe(Node):
    def __init__(self, context: Context) -> None:
        super().__init__("guard_probe", context=context)
        self.calls = 0

    @guarded("probe")
    def on_msg(self, value: float) -> float:
        self.calls += 1
        if value < 0:
            raise validation.Rejected("bad_value", "negative")
        return 1.0 / value  # 0 -> ZeroDivisionError: the "unforeseen" case


@pytest.fixture
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN)
    yield c
    rclpy.try_shutdown(context=c)


def test_guard_counts_rejections_and_exceptions_and_keeps_running(ctx):
    node = _Probe(ctx)
    try:
        assert node.on_msg(2.0) == 0.5
        assert node.on_msg(-1.0) is None
        for _ in range(50):  # logged once per period, counted every time
            assert node.on_msg(0.0) is None
        assert node.on_msg(4.0) == 0.25
        g = callback_guard(node)
        assert g.counter.counts[("probe", "bad_value")] == 1
        assert g.counter.counts[("probe", "exception_ZeroDivisionError")] == 50
        assert g._suppressed[("probe", "exception_ZeroDivisionError")] == 49
        vals = g.diagnostic_values()
        assert vals["rejected_probe_exception_ZeroDivisionError"] == "50"
        assert node.calls == 53
    finally:
        node.destroy_node()


def test_guard_is_silent_after_shutdown(ctx):
    node = _Probe(ctx)
    rclpy.try_shutdown(context=ctx)
    assert node.on_msg(0.0) is None
    assert callback_guard(node).counter.counts[("probe", "shutdown")] == 1


def test_publish_finite_refuses_nan_anywhere(ctx):
    node = Node("pub_probe", context=ctx)
    try:
        pub = node.create_publisher(Imu, "imu/data", 1)
        m = Imu()
        m.orientation.w = 1.0
        assert publish_finite(node, pub, m, "imu_out")
        m.orientation_covariance[4] = math.nan
        assert not publish_finite(node, pub, m, "imu_out")
        assert callback_guard(node).counter.counts[("imu_out", "non_finite_output")] == 1
        p = PoseWithCovariance()
        p.pose.position.y = math.inf
        with pytest.raises(validation.Rejected, match=r"pose\.position\.y"):
            check_finite_message(p)
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ("sec", "nsec", "reason"),
    [(0, 0, "stamp_unset"), (5, 1_000_000_000, "bad_stamp"), (-3, 0, "bad_stamp")],
)
def test_stamp_of_rejects_unset_and_malformed(sec, nsec, reason):
    t = Time()
    t.sec = sec
    if nsec < 1_000_000_000:
        t.nanosec = nsec
        with pytest.raises(validation.Rejected) as e:
            stamp_of(t)
    else:
        with pytest.raises(validation.Rejected) as e:
            validation.stamp_seconds(sec, nsec)
    assert e.value.reason == reason
    assert stamp_of(Time(sec=3, nanosec=500_000_000)) == 3.5


def test_sanitize_text_strips_escapes_and_newlines():
    s = validation.sanitize_text("ok\n[ERROR] forged\x1b[31mred" + "x" * 500, max_len=40)
    assert "\n" not in s and "\x1b" not in s and len(s) == 40 and s.endswith("...")
    assert validation.sanitize_text(b"\xffab") == "?ab"
