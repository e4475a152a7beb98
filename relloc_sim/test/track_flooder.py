"""Flooder for the fuser flood test: forged 512-track lists on /relloc/tracks at a fixed rate.

Runs in its own process without the team key. Every 1/RATE s it publishes
one TrackList of 512 tracks (the receivers' ``max_tracks``) with a fresh
stamp, a rising sequence, the team's key id (learnt from a genuine list) and
a random tag, cycling its claimed sender over the team's ids and ids nobody
uses: the kind of list that used to cost a receiver 12-55 ms before any
check (issue 20). Prints the number sent on exit.

Usage: python track_flooder.py RATE_HZ N_ROBOTS
"""

from __future__ import annotations

import os
import struct
import sys

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from relloc_fuser.core.intake import SignedList, split_stamp
from relloc_fuser.core.tracks import KIND_ROBOT, TrackData
from relloc_fuser.msg_conv import signed_list_to_msg
from relloc_msgs.msg import TrackList as TrackListMsg


class Flooder(Node):
    def __init__(self, rate: float, n: int) -> None:
        super().__init__("track_flooder")
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(TrackListMsg, "/relloc/tracks", qos)
        self.create_subscription(TrackListMsg, "/relloc/tracks", self._on_tracks, qos)
        self.senders = [*range(1, n + 1), 40, 41, 42]
        P = tuple(float(v) for v in (np.eye(8) * 1e-3).reshape(-1))
        self.tracks = tuple(
            TrackData(100 + k, KIND_ROBOT, 1.0, (1.0,) * 8, P, True) for k in range(512)
        )
        self.key_id = 0
        self.seq = 10**6
        self.sent = 0
        self.raw: bytearray | None = None
        # frame_id "robot2/base_stabilized": 22 characters + NUL after the 12-byte stamp/length
        self.off_sender = 4 + 12 + 23 + 1  # aligned to 2
        self.off_seq = self.off_sender + 4  # uint16, then aligned to 4
        self.create_timer(1.0 / rate, self._flood)

    def _on_tracks(self, msg: TrackListMsg) -> None:
        if msg.key_id and not self.key_id:
            self.key_id = int(msg.key_id)

    def _flood(self) -> None:
        if self.raw is None:
            env = SignedList(self.key_id, os.urandom(32), 2, 0, 1, 0, self.tracks, session=7)
            msg = signed_list_to_msg(env, "robot2/base_stabilized")
            self.raw = bytearray(serialize_message(msg))
        # patch the leading fields in place (layout: relloc_fuser/core/peek.py): serializing
        # 512 tracks each time would cost this process more than the receivers
        sec, nsec = split_stamp(self.get_clock().now().nanoseconds * 1e-9)
        struct.pack_into("<iI", self.raw, 4, sec, nsec)
        self.seq += 1
        sender = self.senders[self.sent % len(self.senders)]
        struct.pack_into("<H", self.raw, self.off_sender, sender)
        struct.pack_into("<I", self.raw, self.off_seq, self.seq % (1 << 32))
        self.pub.publish(bytes(self.raw))
        self.sent += 1


def main() -> None:
    rclpy.init()
    node = Flooder(float(sys.argv[1]), int(sys.argv[2]))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        print(f"flooder sent {node.sent}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
