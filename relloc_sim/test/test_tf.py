"""TF (REP 105) and the standard outputs of the estimator nodes (issue 17), in-process.

* tf2_msgs (the system's, or compat/tf2_msgs built by scripts/setup.sh when the system
  has none) has upstream Jazzy's RIHS01 type hash, in its generated type description
  and on the wire (what a publisher of /tf announces), so RViz/Foxglove/tf2_ros on
  another machine match our /tf;
* attitude_node's base_link → base_stabilized rotation removes exactly roll and pitch;
* relative_pose_node takes the sensor mounting from /tf_static (a fix in the sensor
  frame lands where the mounting puts it), broadcasts base_stabilized → its neighbour
  frame on /tf and publishes nav_msgs/Odometry per neighbour;
* fuser_node levels with a fresh attitude only (stale: counted, unlevelled) and by frame.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
tf2_msgs = pytest.importorskip("tf2_msgs.msg", reason="scripts/setup.sh builds tf2_msgs")

from ament_index_python.packages import get_package_share_directory  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from relloc_filters.attitude_node import AttitudeNode  # noqa: E402
from relloc_filters.geometry import (  # noqa: E402
    quat_wxyz_from_rpy,
    quat_wxyz_to_rotmat,
    quat_wxyz_to_rpy,
    rot_z,
)
from relloc_filters.node_frames import TF_STATIC_QOS, transform_stamped  # noqa: E402
from relloc_filters.relative_pose_node import RelativePoseNode  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.msg_conv import sec_to_stamp  # noqa: E402
from relloc_msgs.msg import RangeBearing  # noqa: E402
from relloc_sim.procs import ros_context, spin_until  # noqa: E402

DOMAIN = 59

#: tf2_msgs/msg/TFMessage in ROS 2 Jazzy (``ros2 topic info -v /tf`` on a full install;
#: the same constant appears in several public ROS 2 client implementations)
UPSTREAM_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def test_tf2_msgs_type_hash_equals_upstream_jazzy():
    share = Path(get_package_share_directory("tf2_msgs"))
    desc = json.loads((share / "msg" / "TFMessage.json").read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in desc["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == UPSTREAM_TFMESSAGE_HASH
    fields = desc["type_description_msg"]["type_description"]["fields"]
    assert [(f["name"], f["type"]["nested_type_name"]) for f in fields] == [
        ("transforms", "geometry_msgs/msg/TransformStamped")
    ]
    with ros_context(DOMAIN) as ctx:
        node = rclpy.create_node("tf_hash", context=ctx)
        try:
            node.create_publisher(tf2_msgs.TFMessage, "/tf", 10)
            (info,) = node.get_publishers_info_by_topic("/tf")
            assert str(info.topic_type_hash) == UPSTREAM_TFMESSAGE_HASH
        finally:
            node.destroy_node()


def test_attitude_transform_removes_roll_and_pitch_only():
    with ros_context(DOMAIN) as ctx:
        node = AttitudeNode(
            context=ctx,
            parameter_overrides=[
                Parameter("robot_id", value=4),
                Parameter("publish_tf", value=True),
            ],
        )
        try:
            q = quat_wxyz_from_rpy(0.3, -0.2, 2.5)
            ts = node._stabilized_transform(12.25, q)
            assert (ts.header.frame_id, ts.child_frame_id) == (
                "robot4/base_link",
                "robot4/base_stabilized",
            )
            assert (ts.header.stamp.sec, ts.header.stamp.nanosec) == (12, 250_000_000)
            r = ts.transform.rotation
            R_tf = quat_wxyz_to_rotmat([r.w, r.x, r.y, r.z])
            # orientation of base_stabilized in the world = R(q) R_tf: the yaw alone
            np.testing.assert_allclose(quat_wxyz_to_rotmat(q) @ R_tf, rot_z(2.5), atol=1e-12)
            t = ts.transform.translation
            assert (t.x, t.y, t.z) == (0.0, 0.0, 0.0)
        finally:
            node.destroy_node()


def test_relpose_mount_from_tf_static_and_neighbour_tf_and_odometry():
    with ros_context(DOMAIN + 1) as ctx:
        node = RelativePoseNode(
            context=ctx,
            namespace="/robot1",
            parameter_overrides=[
                Parameter("init_window", value=0.0),
                Parameter("publish_tf", value=True),
                Parameter("publish_rate", value=20.0),
            ],
        )
        peer = rclpy.create_node("tf_peer", context=ctx)
        static = peer.create_publisher(tf2_msgs.TFMessage, "/tf_static", TF_STATIC_QOS)
        q_mount = quat_wxyz_from_rpy(0.0, 0.0, math.pi / 2)  # sensor turned left by 90°
        static.publish(
            tf2_msgs.TFMessage(
                transforms=[
                    transform_stamped(
                        0.0, "robot1/base_link", "robot1/relloc_sensor", [0.3, 0.0, 0.2], q_mount
                    )
                ]
            )
        )
        tfs: list = []
        odoms: list[Odometry] = []
        peer.create_subscription(tf2_msgs.TFMessage, "/tf", tfs.append, 100)
        peer.create_subscription(
            Odometry, "/robot1/relloc/relative_poses/robot2/odom", odoms.append, 10
        )
        fixes = peer.create_publisher(RangeBearing, "/robot1/relloc/range_bearing", 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(peer)
        try:
            mount = node.tracker.converter.mount
            assert spin_until(
                peer, lambda: node.tracker.converter.mount.source == "tf", 10.0, executor=ex
            ), mount
            for _ in range(200):
                m = RangeBearing()
                m.header.stamp = peer.get_clock().now().to_msg()  # checked against the clock
                m.header.frame_id = "robot1/relloc_sensor"
                m.observer_id, m.target_id = 1, 2
                m.range, m.azimuth = 2.0, 0.0  # straight ahead of the sensor
                m.range_variance = 1e-4
                m.azimuth_variance = m.elevation_variance = 1e-4
                fixes.publish(m)
                ex.spin_once(timeout_sec=0.02)
                if odoms and tfs and node.tracker.accepted["range_bearing"] >= 3:
                    break
            assert spin_until(peer, lambda: bool(odoms) and bool(tfs), 5.0, executor=ex)
            # 2 m along the sensor's x = base_link's y, from the sensor origin (0.3, 0, 0.2)
            od = odoms[-1]
            p = od.pose.pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], [0.3, 2.0, 0.2], atol=0.05)
            assert od.header.frame_id == "robot1/base_stabilized"
            assert od.child_frame_id == "robot1/relloc_iekf/robot2"
            assert len(od.pose.covariance) == 36 and od.pose.covariance[0] > 0.0
            ts = [t for msg in tfs for t in msg.transforms]
            assert {(t.header.frame_id, t.child_frame_id) for t in ts} == {
                ("robot1/base_stabilized", "robot1/relloc_iekf/robot2")
            }
            last = ts[-1].transform
            assert last.translation.y == pytest.approx(2.0, abs=0.05)
            roll, pitch, _ = quat_wxyz_to_rpy(
                [last.rotation.w, last.rotation.x, last.rotation.y, last.rotation.z]
            )
            assert abs(roll) < 1e-9 and abs(pitch) < 1e-9
        finally:
            for n in (peer, node):
                ex.remove_node(n)
                n.destroy_node()
            ex.shutdown()


def test_fuser_levels_with_fresh_attitude_only_and_counts_stale():
    """fuser_node levels a base_link fix with imu/data younger than attitude_timeout, uses a
    stabilized-frame fix as is, and counts (diagnostics) fixes left unlevelled when stale."""
    with ros_context(DOMAIN + 2) as ctx:
        node = FuserNode(context=ctx, namespace="/robot1")
        try:
            now = node.get_clock().now().nanoseconds * 1e-9
            q = quat_wxyz_from_rpy(0.0, 0.3, 0.0)  # pitched 0.3 rad

            imu = Imu()
            imu.header.stamp = sec_to_stamp(now - 0.5)
            imu.orientation.w, imu.orientation.x = float(q[0]), float(q[1])
            imu.orientation.y, imu.orientation.z = float(q[2]), float(q[3])
            node._on_imu(imu)

            def fix(frame: str) -> RangeBearing:
                m = RangeBearing()
                m.header.stamp = sec_to_stamp(now)
                m.header.frame_id = frame
                m.observer_id, m.target_id, m.range = 1, 2, 2.0
                m.range_variance = m.azimuth_variance = m.elevation_variance = 1e-4
                return m

            meas = node._measurement(fix("robot1/base_link"), now)
            # 2 m straight ahead of a body pitched nose-down by 0.3 rad: below the horizon
            np.testing.assert_allclose(
                meas.z, [2.0 * math.cos(0.3), 0.0, -2.0 * math.sin(0.3)], atol=1e-9
            )
            level = node._measurement(fix("robot1/base_stabilized"), now)
            np.testing.assert_allclose(level.z, [2.0, 0.0, 0.0], atol=1e-12)
            assert not node.unlevelled
            stale = node._measurement(fix("robot1/base_link"), now + 1.0)  # imu 1.5 s old
            np.testing.assert_allclose(stale.z, [2.0, 0.0, 0.0], atol=1e-12)
            assert node.unlevelled["attitude_stale"] == 1
            assert node._measurement(fix("robot2/base_link"), now) is None
            assert node.rejected["measurement_unknown_frame"] == 1
        finally:
            node.destroy_node()
