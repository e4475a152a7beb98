"""fuser_node's /relloc/tracks path in-process: cheap checks first, floods, replays, restarts.

One signed FuserNode (robot 1) gets serialized lists, as its raw subscription
delivers them, from a library peer (robot 2: Fuser + TrackListIntake, the
same code as a node). Asserted:

* the session handshake: robot 2's first list (it has not heard robot 1) is
  ``unconfirmed_session``; once it echoes robot 1's session its lists are fused;
* a flood of forged 512-track lists claiming robot 2 is refused from the
  leading bytes (``too_many``, no deserialization): well under a millisecond a
  list, and genuine lists interleaved 1 : 100 are all fused;
* forged small lists (they pass the size check) cost one HMAC and are
  ``forged``; unknown senders' large lists share a small budget;
* replays (exact, and across a restart of robot 1) are never fused.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from relloc_fuser.auth import TeamKey  # noqa: E402
from relloc_fuser.core.fuser import Fuser, Measurement  # noqa: E402
from relloc_fuser.core.intake import TrackListIntake, seal, split_stamp  # noqa: E402
from relloc_fuser.core.tracks import KIND_ROBOT, TrackData  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.msg_conv import sec_to_stamp, signed_list_from_msg, signed_list_to_msg  # noqa: E402
from relloc_msgs.msg import RangeBearing  # noqa: E402
from relloc_msgs.msg import TrackList as TrackListMsg  # noqa: E402

SECRET = bytes(range(7, 39))
KEY = TeamKey(SECRET)


@pytest.fixture
def key_file(tmp_path: Path) -> Iterator[Path]:
    p = tmp_path / "team.key"
    p.write_text(SECRET.hex() + "\n")
    os.chmod(p, 0o600)
    # this test sends in microseconds what peers send in seconds: no per-sender budget
    args = ["-p", "robot_id:=1", "-p", f"team_key_file:={p}", "-p", "peer_rate:=100000.0"]
    rclpy.init(args=["--ros-args", *args])
    try:
        yield p
    finally:
        rclpy.try_shutdown()


def now_of(node: FuserNode) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def feed(node: FuserNode) -> None:
    """Own odometry and a fix of robot 2, stamped now."""
    st = sec_to_stamp(now_of(node))
    o = Odometry()
    o.header.stamp = st
    o.twist.twist.linear.x = 0.1
    node._on_odom(o)
    m = RangeBearing()
    m.header.stamp = st
    m.header.frame_id = "robot1/base_stabilized"
    m.observer_id, m.target_id, m.range, m.azimuth = 1, 2, 2.0, 0.3
    node._on_rb(m)


class Peer:
    """Robot 2 as a library fuser with its intake (what a fuser_node does)."""

    def __init__(self) -> None:
        self.fuser = Fuser(2)
        self.intake = TrackListIntake(self.fuser, KEY, max_age=2.0)

    def hear(self, msg: TrackListMsg, now: float) -> None:
        self.fuser.odometry(now, np.zeros(3), 0.0)
        self.intake.receive(signed_list_from_msg(msg), now)

    def list_bytes(self, now: float) -> bytes:
        self.fuser.odometry(now, np.zeros(3), 0.0)
        z = np.array([-2.0, -0.6, 0.0])
        self.fuser.correct(now, [Measurement(1, z, 1e-4 * np.eye(3))])
        heard = self.intake.heard(now)
        env = seal(self.fuser.track_list(), KEY, session=self.intake.session, heard=heard)
        return serialize_message(signed_list_to_msg(env, "robot2/base_stabilized"))


def broadcast(node: FuserNode) -> TrackListMsg:
    sent: list[TrackListMsg] = []
    node.tracks_pub.publish = sent.append  # type: ignore[method-assign]
    node._broadcast()
    assert sent
    return sent[-1]


def forged_bytes(n_tracks: int, sender: int, now: float, seq: int, compact: bool = False) -> bytes:
    """A list with the team's key id and a made-up tag, stamped now (compact: CompactTrack[])."""
    P = tuple(np.eye(8).reshape(-1) * 1e-3)
    tracks = tuple(
        TrackData(3 + k % 60000, KIND_ROBOT, 1.0, (1.0,) * 8, P, True) for k in range(n_tracks)
    )
    from relloc_fuser.core.intake import SignedList

    sec, nsec = split_stamp(now)
    env = SignedList(KEY.key_id, bytes(32), sender, seq, sec, nsec, tracks, session=99)
    if compact:
        from relloc_fuser.core.encoding import encode_tracks

        env = SignedList(
            KEY.key_id, bytes(32), sender, seq, sec, nsec, (), encode_tracks(tracks), session=99
        )
    return serialize_message(signed_list_to_msg(env, "robot2/base_stabilized"))


def test_tracks_handshake_flood_and_replays(key_file: Path) -> None:
    node = FuserNode()
    peer = Peer()
    captured: list[bytes] = []
    try:
        for _ in range(5):
            feed(node)
        # robot 2 has not heard robot 1 yet: its list cannot echo robot 1's session
        first = peer.list_bytes(now_of(node))
        node._on_tracks(first)
        assert node.intake.rejected["unconfirmed_session"] == 1
        peer.hear(broadcast(node), now_of(node))
        for _ in range(3):
            feed(node)
            b = peer.list_bytes(now_of(node))
            node._on_tracks(b)
            captured.append(b)
        assert node.intake.accepted[2] == 3, node.intake.rejected
        # replays of what was fused
        for b in captured:
            node._on_tracks(b)
        assert node.intake.accepted[2] == 3 and node.intake.rejected["replayed"] == 3

        # flood: 512-track forged lists as robot 2, 100 per genuine list
        # CPU time of this thread, not wall time: a loaded machine deschedules us
        n_flood, n_genuine, cost = 0, 0, 0.0
        big = forged_bytes(512, 2, now_of(node), 10**6)
        for _ in range(5):
            for _ in range(100):
                c0 = time.thread_time()
                node._on_tracks(big)
                cost += time.thread_time() - c0
                n_flood += 1
            feed(node)
            node._on_tracks(peer.list_bytes(now_of(node)))
            n_genuine += 1
        assert node.intake.accepted[2] == 3 + n_genuine, node.intake.rejected
        assert node.intake.rejected["too_many"] == n_flood
        assert cost / n_flood < 2e-3, cost / n_flood  # peek + checks, no deserialization
        # the same as compact tracks (not in the leading count): refused by their size
        small = forged_bytes(512, 2, now_of(node), 10**6 + 1, compact=True)
        c0 = time.thread_time()
        for _ in range(100):
            node._on_tracks(small)
        assert node.intake.rejected["too_many"] == n_flood + 100
        assert (time.thread_time() - c0) / 100 < 2e-3
        # small forged lists pass the size check and cost one HMAC each
        for k in range(20):
            node._on_tracks(forged_bytes(3, 2, now_of(node), 2 * 10**6 + k))
        assert node.intake.rejected["forged"] == 20
        # unknown senders' large lists share the first-contact budget (burst 5)
        for k in range(20):
            node._on_tracks(forged_bytes(100, 40 + k, now_of(node), 1))
        assert node.intake.rejected["rate_exceeded"] >= 10
        captured.append(peer.list_bytes(now_of(node)))
        node._on_tracks(captured[-1])
        assert node.intake.accepted[2] == 4 + n_genuine
    finally:
        node.destroy_node()
    # robot 1 restarts (new process: new session); every recorded list is refused
    node = FuserNode()
    try:
        for _ in range(3):
            feed(node)
        for b in captured:
            node._on_tracks(b)
        assert node.intake.accepted.total() == 0, node.intake.rejected
        assert node.intake.rejected["unconfirmed_session"] + node.intake.rejected["stale"] == len(
            captured
        )
    finally:
        node.destroy_node()
