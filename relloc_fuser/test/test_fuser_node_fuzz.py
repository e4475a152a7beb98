"""Every fuser_node and selfloc_node callback driven with extreme floats, stamps and ids.

Hypothesis (derandomized, bounded) builds messages whose every numeric field
is drawn from NaN, ±inf, ±1e308, tiny, negative and ordinary values, stamps
from unset, 2^31-1, hours ahead/behind, invalid nanosec and near-now, and ids
from the whole uint16 range. Each goes through the node's callback in this
process. Asserted after every example: nothing escaped to the last-resort
guard (every bad input met an explicit check: no ``exception_*`` count), the
filters' time is unset or finite, and every estimate or pose the node would
publish is finite. After the fuzz, good data makes both nodes estimate again.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from datetime import timedelta
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from relloc_filters.rosutil import callback_guard  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.msg_conv import sec_to_stamp  # noqa: E402
from relloc_fuser.selfloc_node import SelfLocNode  # noqa: E402
from relloc_msgs.msg import RangeBearing, RangeBearingArray  # noqa: E402

SETTINGS = settings(
    max_examples=60,
    deadline=timedelta(seconds=2),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

_float = st.one_of(
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e-308, math.nan, math.inf, -math.inf, 1e150]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10.0, 10.0),
)


@st.composite
def _stamp(draw) -> tuple[int, int]:
    kind = draw(st.sampled_from(["unset", "max", "ahead", "behind", "nsec", "now", "now"]))
    if kind == "unset":
        return 0, 0
    if kind == "max":
        return 2**31 - 1, draw(st.integers(0, 999_999_999))
    if kind == "nsec":
        return 1, 2**32 - 1
    off = {"ahead": 3600.0, "behind": -3600.0, "now": draw(st.floats(-0.5, 0.05))}[kind]
    return -1, int(off * 1e9)  # resolved against the node clock in _set_stamp


def _set_stamp(msg: Any, stamp: tuple[int, int], now: float) -> None:
    sec, nsec = stamp
    if sec == -1:
        t = sec_to_stamp(now + nsec * 1e-9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = t.sec, t.nanosec
    else:
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec


@pytest.fixture(scope="module")
def nodes() -> Iterator[tuple[FuserNode, SelfLocNode]]:
    rclpy.init(args=["--ros-args", "-p", "robot_id:=1"])
    f, s = FuserNode(), SelfLocNode()
    try:
        yield f, s
    finally:
        f.destroy_node()
        s.destroy_node()
        rclpy.try_shutdown()


def _now(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def _no_escapes(node) -> None:
    esc = {k: n for k, n in callback_guard(node).counter.counts.items() if "exception" in k[1]}
    assert not esc, esc


def _fuser_ok(node: FuserNode) -> None:
    _no_escapes(node)
    t = node.fuser.t
    assert t is None or math.isfinite(t)
    for e in node.fuser.estimates().values():
        assert np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P)), e


def _selfloc_ok(node: SelfLocNode) -> None:
    _no_escapes(node)
    f = node.filter
    assert f.t is None or math.isfinite(f.t)
    if f.t is not None:
        assert np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))


def _odom(draw, now: float) -> Odometry:
    m = Odometry()
    _set_stamp(m, draw(_stamp()), now)
    tw = m.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = draw(_float), draw(_float), draw(_float)
    tw.angular.z = draw(_float)
    cov = np.zeros(36)
    for k in draw(st.lists(st.integers(0, 35), max_size=4)):
        cov[k] = draw(_float)
    m.twist.covariance = cov
    p = m.pose.pose
    p.position.x, p.position.y = draw(_float), draw(_float)
    p.orientation.w, p.orientation.z = draw(st.one_of(st.just(1.0), _float)), draw(_float)
    pc = np.zeros(36)
    for k in draw(st.lists(st.integers(0, 35), max_size=4)):
        pc[k] = draw(_float)
    m.pose.covariance = pc
    return m


def _rb(draw, now: float) -> RangeBearing:
    m = RangeBearing()
    _set_stamp(m, draw(_stamp()), now)
    m.header.frame_id = draw(st.sampled_from(["robot1/base_stabilized", "robot1/base_link", ""]))
    m.observer_id = draw(st.sampled_from([0, 1, 2, 65535]))
    m.target_id = draw(st.one_of(st.integers(0, 65535), st.sampled_from([0, 1, 2])))
    m.range, m.azimuth, m.elevation = draw(_float), draw(_float), draw(_float)
    m.range_variance, m.azimuth_variance = draw(_float), draw(_float)
    m.elevation_variance = draw(_float)
    return m


@SETTINGS
@given(data=st.data())
def test_fuzz_fuser_node_callbacks(nodes, data) -> None:
    node, _ = nodes
    now = _now(node)
    which = data.draw(st.sampled_from(["odom", "pose", "rb", "scan", "imu"]))
    if which == "odom":
        node._on_odom(_odom(data.draw, now))
    elif which == "pose":
        node._on_self_pose(_odom(data.draw, now))
    elif which == "rb":
        node._on_rb(_rb(data.draw, now))
    elif which == "scan":
        scan = RangeBearingArray()
        _set_stamp(scan, data.draw(_stamp()), now)
        scan.measurements = [_rb(data.draw, now) for _ in range(data.draw(st.integers(0, 3)))]
        node._on_scan(scan)
    else:
        imu = Imu()
        q = imu.orientation
        q.w, q.x, q.y, q.z = (data.draw(_float) for _ in range(4))
        node._on_imu(imu)
    _fuser_ok(node)


@SETTINGS
@given(data=st.data())
def test_fuzz_selfloc_node_callbacks(nodes, data) -> None:
    _, node = nodes
    now = _now(node)
    if data.draw(st.booleans()):
        node._on_odom(_odom(data.draw, now))
    else:
        node._on_landmark(_rb(data.draw, now))
    node._publish()
    _selfloc_ok(node)


def test_nodes_recover_after_the_fuzz(nodes) -> None:
    fuser, selfloc = nodes
    for _ in range(30):
        t = sec_to_stamp(_now(fuser))
        o = Odometry()
        o.header.stamp = t
        o.twist.twist.linear.x, o.twist.twist.angular.z = 0.2, 0.05
        fuser._on_odom(o)
        selfloc._on_odom(o)
        m = RangeBearing()
        m.header.stamp = t
        m.header.frame_id = "robot1/base_stabilized"
        m.observer_id, m.target_id, m.range, m.azimuth = 1, 2, 2.0, 0.3
        fuser._on_rb(m)
    est = fuser.fuser.estimates()
    assert 2 in est and np.all(np.isfinite(est[2].x))
    assert abs(float(fuser.fuser.t or 0.0) - _now(fuser)) < 2.0
    _fuser_ok(fuser)
    _selfloc_ok(selfloc)
    assert selfloc.filter.t is not None and abs(selfloc.filter.t - _now(selfloc)) < 2.0
