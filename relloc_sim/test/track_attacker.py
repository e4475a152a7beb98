"""Attacker for the DDS authentication test: forges and replays lists on /relloc/tracks.

Runs in its own process without the team key. At 5 Hz it publishes, as
robots 2 and 3 (sender ids it sniffed):

* lists signed with its own key (``wrong_key`` at the victims),
* lists with the team's key id (sniffed) and a made-up tag (``forged``),
* unsigned lists (``unsigned``),

all claiming the sender sees robot 9 and the victims at FALSE_POS; and it
re-publishes genuine lists it captured 2 s earlier, unchanged (``replayed``).

Usage: python track_attacker.py
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from relloc_fuser.auth import TeamKey
from relloc_fuser.core.intake import seal
from relloc_fuser.core.tracks import KIND_NAVIGATION, KIND_ROBOT, TrackData, TrackList
from relloc_fuser.msg_conv import signed_list_to_msg
from relloc_msgs.msg import TrackList as TrackListMsg

FALSE_POS = (7.5, -6.0, 0.0)
WRONG = TeamKey(b"the-attackers-own-key-0123456789")


def _track(robot_id: int, kind: int = KIND_ROBOT) -> TrackData:
    x = np.array([*FALSE_POS, 0.3, 0.0, 0.0, 0.0, 0.0]) if kind == KIND_ROBOT else np.zeros(8)
    P = np.diag([1e-3] * 4 + [1e-2] * 3 + [1e-3])
    return TrackData(robot_id, kind, 1.0, tuple(x), tuple(P.reshape(-1)), True)


class Attacker(Node):
    def __init__(self) -> None:
        super().__init__("track_attacker")
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(TrackListMsg, "/relloc/tracks", qos)
        self.create_subscription(TrackListMsg, "/relloc/tracks", self._on_tracks, qos)
        self.captured: list[tuple[float, TrackListMsg]] = []
        self.own_tags: set[bytes] = set()
        self.team_key_id = 0
        self.seq = 1_000_000
        self.sent = 0
        self.create_timer(0.2, self._attack)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_tracks(self, msg: TrackListMsg) -> None:
        tag = bytes(msg.auth_tag)
        if not tag or tag in self.own_tags or msg.key_id in (0, WRONG.key_id):
            return
        self.team_key_id = int(msg.key_id)
        self.captured.append((self._now(), msg))

    def _attack(self) -> None:
        now = self._now()
        # replays: genuine lists captured 2-3 s ago, re-published unchanged
        while self.captured and now - self.captured[0][0] > 2.0:
            _, old = self.captured.pop(0)
            self.pub.publish(old)
            self.sent += 1
        for sender in (2, 3):
            self.seq += 1
            victims = [r for r in (1, 2, 3) if r != sender]
            tracks = (_track(sender, KIND_NAVIGATION), _track(9), *(_track(v) for v in victims))
            lst = TrackList(sender, self.seq, now, tracks)
            envs = [seal(lst, WRONG), seal(lst, None)]
            if self.team_key_id:
                bad = seal(lst, WRONG)
                envs.append(replace(bad, key_id=self.team_key_id, tag=os.urandom(32)))
            for env in envs:
                self.own_tags.add(env.tag)
                self.pub.publish(signed_list_to_msg(env, f"robot{sender}/base_stabilized"))
                self.sent += 1


def main() -> None:
    rclpy.init()
    node = Attacker()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
