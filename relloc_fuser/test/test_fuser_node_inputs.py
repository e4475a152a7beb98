"""fuser_node and selfloc_node callbacks driven in-process with the issue-20 repros.

The nodes are built in this process (rclpy, default context, no DDS traffic
needed) and their subscription callbacks are called directly, as the
middleware would. Asserted for each repro: the callback returns quickly
(no hang), does not raise (no crash), counts the rejection by reason, the
node publishes only finite values, and it recovers when good data returns.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402

from relloc_filters.rosutil import callback_guard  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.msg_conv import sec_to_stamp  # noqa: E402
from relloc_fuser.selfloc_node import SelfLocNode  # noqa: E402
from relloc_msgs.msg import RangeBearing  # noqa: E402


@pytest.fixture
def ros() -> Iterator[None]:
    rclpy.init(args=["--ros-args", "-p", "robot_id:=1"])
    try:
        yield
    finally:
        rclpy.try_shutdown()


def now_of(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def odom(t: float | None, v: float = 0.2, w: float = 0.05) -> Odometry:
    m = Odometry()
    if t is not None:
        m.header.stamp = sec_to_stamp(t)
    m.twist.twist.linear.x = v
    m.twist.twist.angular.z = w
    return m


def rb(t: float | None, target: int = 2, r: float = 2.0, az: float = 0.3) -> RangeBearing:
    m = RangeBearing()
    if t is not None:
        m.header.stamp = sec_to_stamp(t)
    m.header.frame_id = "robot1/base_stabilized"
    m.observer_id = 1
    m.target_id = target
    m.range = r
    m.azimuth = az
    return m


def feed_good(node: FuserNode, n: int = 20) -> None:
    for _ in range(n):
        t = now_of(node)
        node._on_odom(odom(t))
        node._on_rb(rb(t))


def estimates_finite(node: FuserNode) -> bool:
    est = node.fuser.estimates()
    return all(np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P)) for e in est.values())


def timed(fn, *args) -> float:
    c0 = time.monotonic()
    fn(*args)
    return time.monotonic() - c0


def test_fuser_node_stamp_repros(ros) -> None:
    node = FuserNode()
    try:
        # the first input stamped 0 (unset header.stamp) used to hang the node
        assert timed(node._on_odom, odom(None)) < 0.5
        assert node.rejected["odom_stamp_unset"] == 1 and node.fuser.t is None
        # one range_bearing at sec = 2^31-1 used to stop the output for good
        m = rb(None)
        m.header.stamp.sec = 2**31 - 1
        assert timed(node._on_rb, m) < 0.5
        assert node.rejected["measurement_stamp_future"] == 1
        # 1 h ahead, nanosec >= 1e9, far past
        assert timed(node._on_odom, odom(now_of(node) + 3600.0)) < 0.5
        bad = odom(now_of(node))
        bad.header.stamp.nanosec = 1_500_000_000
        node._on_odom(bad)
        node._on_odom(odom(now_of(node) - 3600.0))
        assert node.rejected["odom_stamp_future"] == 1
        assert node.rejected["odom_stamp_bad"] == 1
        assert node.rejected["odom_stamp_too_old"] == 1
        assert node.fuser.t is None  # none of them moved the filter
        feed_good(node)
        assert 2 in node.fuser.estimates() and estimates_finite(node)
        t = node.fuser.t
        assert t is not None and abs(t - now_of(node)) < 1.0
    finally:
        node.destroy_node()


def test_selfloc_node_stamp_repros(ros) -> None:
    node = SelfLocNode()
    try:
        assert timed(node._on_odom, odom(None)) < 0.5
        assert node.rejected["odom_stamp_unset"] == 1 and node.filter.t is None
        for k in range(10):
            node._on_odom(odom(now_of(node) + 0.001 * k))
        t = node.filter.t
        # one old stamp (3 s back, inside the age bound) no longer resets the filter
        node._on_odom(odom(now_of(node) - 3.0))
        assert node.n_resets == 0 and node.filter.t == t
        node._on_odom(odom(now_of(node) + 3600.0))
        assert node.rejected["odom_stamp_future"] == 1
        node._on_odom(odom(now_of(node)))
        assert math.isfinite(float(node.filter.x[0]))
    finally:
        node.destroy_node()


def test_fuser_node_magnitude_repros(ros) -> None:
    node = FuserNode()
    try:
        feed_good(node)
        # one odom with twist.linear.x = 1e308 used to kill the node (LinAlgError)
        node._on_odom(odom(now_of(node), v=1e308))
        bad = odom(now_of(node))
        bad.twist.covariance[0] = math.inf
        node._on_odom(bad)
        assert node.rejected["odom_implausible"] == 1
        assert node.rejected["odom_non_finite"] == 1
        # range_variance = 1e300 gave "Singular matrix"
        m = rb(now_of(node))
        m.range_variance = 1e300
        node._on_rb(m)
        assert node.rejected["measurement_implausible_variance"] == 1
        # a self pose with a huge position, a bad quaternion, an imu quaternion of norm 10
        sp = odom(now_of(node))
        sp.pose.pose.orientation.w = 1.0
        sp.pose.pose.position.x = 1e300
        node._on_self_pose(sp)
        assert node.rejected["pose_implausible"] == 1
        from sensor_msgs.msg import Imu

        imu = Imu()
        imu.orientation.w = 10.0
        node._on_imu(imu)
        assert node.rejected["imu_bad_quaternion"] == 1
        # orientation covariance: REP 145 "no orientation" and a non-PD one are refused
        # (they would level fixes with a made-up tilt uncertainty); a good one levels
        imu.orientation.w = 1.0
        imu.header.stamp = sec_to_stamp(now_of(node))
        imu.orientation_covariance = [-1.0] + [0.0] * 8
        node._on_imu(imu)
        imu.orientation_covariance = [1.0, 0, 0, 0, -1.0, 0, 0, 0, 1.0]
        node._on_imu(imu)
        assert node.rejected["imu_covariance_bad_value"] == 1
        assert node.rejected["imu_covariance_not_positive_definite"] == 1
        imu.orientation_covariance = [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-2]
        node._on_imu(imu)
        assert node.attitude.tilt_cov[0, 0] == pytest.approx(1e-4)
        # the last-resort guard: a callback given something that is not a message
        node._on_odom(None)
        guard = callback_guard(node).counter.counts
        assert guard[("odom", "exception_AttributeError")] == 1
        feed_good(node)
        assert 2 in node.fuser.estimates() and estimates_finite(node)
        node._publish_estimates()
        node._broadcast()
        assert not any(r.startswith("exception") for (_, r) in guard if _ != "odom")
    finally:
        node.destroy_node()


def test_selfloc_node_magnitude_repro_publishes_only_finite(ros) -> None:
    node = SelfLocNode()
    published: list[Odometry] = []
    node.pose_pub.publish = published.append  # type: ignore[method-assign]
    try:
        for _ in range(5):
            node._on_odom(odom(now_of(node), v=0.2, w=0.1))
        # one v = 1e308 odom: before, x = 9.8e306 with NaN covariance, for ever
        node._on_odom(odom(now_of(node), v=1e308))
        assert node.filter.rejected["odom_implausible"] == 1
        for _ in range(5):
            node._on_odom(odom(now_of(node), v=0.2, w=0.1))
            node._publish()
        assert published, "no pose published"
        for msg in published:
            p = msg.pose.pose.position
            assert math.isfinite(p.x) and math.isfinite(p.y)
            assert all(math.isfinite(c) for c in msg.pose.covariance)
            assert abs(p.x) < 10.0
    finally:
        node.destroy_node()


def test_fuser_node_places_an_ultrasonic_fix_at_the_own_altitude() -> None:
    """altitude_ids / ground_ids: a MAV's fuser (robot 3) takes its altitude from its own
    odometry pose z; a fix of a ground robot without measured elevation (ultrasonic
    azimuth only, (25 deg)^2) is then placed at the relative height instead of at
    elevation 0 (there 0.3 m too far horizontally and 1.4 m too high)."""
    rclpy.init(
        args=["--ros-args", "-p", "robot_id:=3", "-p", "altitude_ids:=[3]",
              "-p", "ground_ids:=[1, 2]"]
    )  # fmt: skip
    try:
        node = FuserNode()
        t = now_of(node)
        m = odom(t, v=0.0, w=0.0)
        m.pose.pose.orientation.w = 1.0
        m.pose.pose.position.z = 1.4
        m.pose.covariance = [4e-4 if i == 14 else 0.0 for i in range(36)]
        node._on_odom(m)
        target = np.array([3.0, -1.2, -1.4])
        fix = rb(t, target=1, r=float(np.linalg.norm(target)), az=math.atan2(-1.2, 3.0))
        fix.header.frame_id = "robot3/base_stabilized"
        fix.observer_id = 3
        fix.range_variance, fix.azimuth_variance = 1e-4, math.radians(5.8) ** 2
        fix.elevation_variance = math.radians(25.0) ** 2
        meas = node._measurement(fix, t)
        assert meas is not None
        np.testing.assert_allclose(meas.z, target, atol=1e-6)
        assert meas.R[2, 2] == pytest.approx(5e-4, rel=0.01)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
