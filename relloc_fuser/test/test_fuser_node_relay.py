"""fuser_node with fusion:=relay in-process: increment packets out and in (issue 16).

Robot 1's node publishes its own increments on /relloc/increments (captured
here), signed with the team key; a packet of library peer robot 2 is logged
once (a repeated copy is a duplicate); unsigned and forged packets are refused
and counted by reason.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402

from relloc_fuser.auth import TeamKey  # noqa: E402
from relloc_fuser.core.relay import IncrementPacket, RelayFilter  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.msg_conv import increments_from_msg, increments_to_msg, sec_to_stamp  # noqa: E402

SECRET = bytes(range(11, 43))
KEY = TeamKey(SECRET)


@pytest.fixture
def node(tmp_path: Path) -> Iterator[FuserNode]:
    p = tmp_path / "team.key"
    p.write_text(SECRET.hex() + "\n")
    os.chmod(p, 0o600)
    args = ["-p", "robot_id:=1", "-p", f"team_key_file:={p}", "-p", "fusion:=relay"]
    rclpy.init(args=["--ros-args", *args])
    n = FuserNode()
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.try_shutdown()


def test_relay_packets_out_and_in(node: FuserNode) -> None:
    sent: list[Any] = []
    node.inc_pub.publish = sent.append  # type: ignore[method-assign]
    t0 = node.get_clock().now().nanoseconds * 1e-9
    for k in range(4):
        o = Odometry()
        o.header.stamp = sec_to_stamp(t0 + 0.05 * k)
        o.twist.twist.linear.x = 0.2
        node._on_odom(o)
    node._release_odometry(t0 + 10.0)
    node._broadcast()  # the list must not take the queued increments (TrackList has no field)
    node._send_increments()
    assert sent, "no increment packet published"
    out = increments_from_msg(sent[-1], SECRET, KEY.key_id)
    assert isinstance(out, IncrementPacket) and out.sender_id == 1
    assert all(i.origin == 1 for i in out.increments) and len(out.increments) >= 1

    peer = RelayFilter(2)
    t = node.fuser.t or t0
    for k in range(3):
        peer.own_odometry(t - 0.1 + 0.05 * k, np.array([0.1, 0.0, 0.0, 0.0]), np.full(4, 1e-6))
    pkt = IncrementPacket(2, t, peer.take_outgoing(), (1,))
    msg = increments_to_msg(pkt, "robot2/base_stabilized", SECRET, KEY.key_id)
    node._on_increments(msg)
    relay = node.fuser.relay
    assert relay is not None and relay.counters["increment_fused"] == 3
    node._on_increments(msg)  # the same packet again (second path, or a replay)
    assert relay.counters["increment_fused"] == 3 and relay.counters["increment_duplicate"] == 3
    node._on_increments(increments_to_msg(pkt, "robot2/base_stabilized"))
    forged = increments_to_msg(pkt, "robot2/base_stabilized", SECRET, KEY.key_id)
    forged.values[0] = 9.0
    node._on_increments(forged)
    rej = node.intake.rejected
    assert rej["increments_unsigned"] == 1 and rej["increments_forged"] == 1
