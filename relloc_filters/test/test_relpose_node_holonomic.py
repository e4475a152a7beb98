"""relative_pose_node's per-target motion model parameters, in-process: holonomic_target_ids
reaches the tracker, target_odom_ids subscribes to relloc/target_odom/robot<M> (a name that
rcl can remap; a token starting with a digit cannot be), remapped like the demo does."""

from __future__ import annotations

import numpy as np
import pytest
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


def test_altitudes_from_own_and_target_odometry_reach_the_tracker():
    """altitude_ids / ground_ids: the pose z of the own odometry (a MAV, robot 3) and of a
    target's (relloc/target_odom/robot3 at robot 1) is that robot's altitude, with the pose
    covariance's z variance; ground robots are at ground_height. Without these parameters
    nothing is recorded (a UGV's odometry z says nothing about its height)."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    try:
        m = Odometry()
        m.header.stamp.sec = 5
        m.pose.pose.orientation.w = 1.0
        m.pose.pose.position.z = 1.5
        m.pose.covariance = [4e-4 if i == 14 else 0.0 for i in range(36)]
        common = ["-p", "ground_ids:=[1, 2]", "-p", "check_stamps_against_clock:=false"]
        mav = RelativePoseNode(
            context=ctx,
            namespace="/robot3",
            cli_args=["--ros-args", "-p", "robot_id:=3", "-p", "altitude_ids:=[3]", *common],
        )
        mav._on_odom(m)
        assert mav.tracker.accepted["altitude"] == 1
        assert mav.tracker._relative_height(1, 5.0) == pytest.approx((-1.5, 5e-4))
        ugv = RelativePoseNode(
            context=ctx,
            namespace="/robot1",
            cli_args=[
                "--ros-args",
                "-p",
                "target_odom_ids:=[3]",
                "-p",
                "altitude_ids:=[3, 0]",
                *common,
            ],
        )
        ugv._on_target_odom(3, m)
        assert ugv.tracker._relative_height(3, 5.0) == pytest.approx((1.5, 5e-4))
        plain = RelativePoseNode(context=ctx, namespace="/robot4", cli_args=["--ros-args"])
        plain._on_odom(m)
        assert plain.tracker.accepted["altitude"] == 0
        assert plain.tracker._relative_height(1, 5.0) is None
        for n in (mav, ugv, plain):
            n.destroy_node()
    finally:
        ctx.try_shutdown()
