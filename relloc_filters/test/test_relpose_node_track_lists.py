"""relative_pose_node takes its neighbours' velocities from the team's TrackLists (issue 14,
item 5): the navigation track of each sender, in either encoding, reaches the tracker as the
sender's communicated velocity (in-process, DDS in this test's domain)."""

from __future__ import annotations

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from relloc_filters.relative_pose_node import RelativePoseNode, _corr_index, navigation_velocity
from relloc_msgs.msg import CompactTrack, Track, TrackList

DOMAIN = 83


def _covariance() -> np.ndarray:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(8, 8))
    return A @ A.T * 1e-3 + 1e-4 * np.eye(8)


def _list(sender: int, compact: bool) -> TrackList:
    x = np.array([1.0, 2.0, 0.0, 0.3, 0.25, -0.01, 0.0, 0.1])
    P = _covariance()
    m = TrackList()
    m.header.stamp.sec = 5
    m.sender_id = sender
    if compact:
        ct = CompactTrack()
        ct.robot_id, ct.kind, ct.weight = sender, 1, 1.0
        ct.state = [float(a) for a in x]
        sig = np.sqrt(np.diag(P))
        ct.sigma = [float(a) for a in sig]
        C = P / np.outer(sig, sig)
        corr = [0.0] * 28
        for j in range(8):
            for k in range(j + 1, 8):
                corr[_corr_index(j, k)] = float(C[j, k])
        ct.correlation = corr
        m.compact_tracks = [ct]
    else:
        other = Track()  # a robot track of another robot comes first: not the velocity
        other.robot_id, other.kind = 2, 0
        other.covariance = [float(a) for a in np.eye(8).reshape(-1)]
        tr = Track()
        tr.robot_id, tr.kind, tr.weight = sender, 1, 1.0
        tr.state = [float(a) for a in x]
        tr.covariance = [float(a) for a in P.reshape(-1)]
        m.tracks = [other, tr]
    return m


def test_navigation_velocity_of_both_encodings():
    P = _covariance()
    for compact in (False, True):
        v, w, Rv, var_w = navigation_velocity(_list(3, compact))  # type: ignore[misc]
        np.testing.assert_allclose(v, [0.25, -0.01, 0.0], atol=1e-6)
        assert abs(w - 0.1) < 1e-6
        np.testing.assert_allclose(Rv, P[4:7, 4:7], rtol=1e-5, atol=1e-9)
        assert abs(var_w - P[7, 7]) < 1e-6 * P[7, 7]
    m = _list(3, False)
    m.tracks = [m.tracks[0]]  # no navigation track
    assert navigation_velocity(m) is None


def test_track_lists_reach_the_tracker():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    ex = SingleThreadedExecutor(context=ctx)
    try:
        node = RelativePoseNode(
            context=ctx,
            namespace="/robot1",
            cli_args=["--ros-args", "-p", "check_stamps_against_clock:=false"],
        )
        assert "/relloc/tracks" in {s.topic_name for s in node.subscriptions}
        src = Node("fuser3", context=ctx)
        pub = src.create_publisher(TrackList, "/relloc/tracks", 10)
        ex.add_node(node)
        ex.add_node(src)
        own = _list(1, False)  # the node's own robot's list: ignored
        for _ in range(200):
            pub.publish(own)
            pub.publish(_list(3, True))
            ex.spin_once(timeout_sec=0.05)
            if node.tracker.rejected["target_velocity_unknown_target"]:
                break
        # target 3 has no filter yet (no fix): the velocity reached the tracker and was
        # counted there; the own list never did (one count per list of robot 3)
        assert node.tracker.rejected["target_velocity_unknown_target"] >= 1
        assert node.tracker.rejected["target_velocity_no_navigation_track"] == 0
    finally:
        ex.shutdown()
        ctx.try_shutdown()
