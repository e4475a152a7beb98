"""relative_pose_node's per-target motion model parameters, in-process: holonomic_target_ids
reaches the tracker, target_odom_ids subscribes to relloc/target_odom/robot<M> (a name that
rcl can remap; a token starting with a digit cannot be), remapped like the demo does."""

from __future__ import annotations

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from relloc_filters.geometry import quat_wxyz_from_rpy, quat_wxyz_to_rotmat
from relloc_filters.relative_pose_node import RelativePoseNode

DOMAIN = 76


def test_holonomic_ids_and_remapped_target_odom_reach_the_tracker():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    ex = SingleThreadedExecutor(context=ctx)
    try:
        node = RelativePoseNode(
            context=ctx,
            namespace="/robot1",
            cli_args=[
                "--ros-args",
                "-r",
                "relloc/target_odom/robot3:=/robot3/odom",
                "-p",
                "holonomic_target_ids:=[3, 0]",
                "-p",
                "target_odom_ids:=[3]",
                "-p",
                "check_stamps_against_clock:=false",  # synthetic data times
            ],
        )
        assert node.tracker.cfg.holonomic_target_ids == (3,)
        assert "/robot3/odom" in {s.topic_name for s in node.subscriptions}
        src = Node("mav_odom", context=ctx)
        pub = src.create_publisher(Odometry, "/robot3/odom", 10)
        ex.add_node(node)
        ex.add_node(src)
        # a tilted MAV's body-frame twist with its odometry attitude
        q = quat_wxyz_from_rpy(0.1, -0.05, 1.0)
        L = quat_wxyz_to_rotmat(quat_wxyz_from_rpy(0.1, -0.05, 0.0))
        v_body = L.T @ np.array([0.5, 0.3, 0.0])
        m = Odometry()
        m.header.stamp.sec = 5
        m.pose.pose.orientation.w, m.pose.pose.orientation.x = float(q[0]), float(q[1])
        m.pose.pose.orientation.y, m.pose.pose.orientation.z = float(q[2]), float(q[3])
        m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = map(float, v_body)
        m.twist.covariance = [1e-4 if i in (0, 7, 14) else 0.0 for i in range(36)]
        for _ in range(200):
            pub.publish(m)
            ex.spin_once(timeout_sec=0.05)
            if node.tracker.accepted["target_velocity_held"]:
                break
        assert node.tracker.accepted["target_velocity_held"] >= 1
        _, v, _, _ = node.tracker._v_hist[3][-1]
        np.testing.assert_allclose(v, [0.5, 0.3, 0.0], atol=1e-9)  # levelled
    finally:
        ex.shutdown()
        ctx.try_shutdown()
