"""Conversion between the library's TrackList and relloc_msgs/TrackList, and estimates to messages.

Only this module and the node import message types; the fuser core never does.
Stamps: float seconds ↔ builtin_interfaces/Time. Covariances are row-major.
Quaternions leave the math as ROS ``xyzw`` (yaw-only, the 2.5D estimate).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Quaternion

from relloc_fuser.core.fuser import Estimate
from relloc_fuser.core.intake import SignedList, seal, split_stamp
from relloc_fuser.core.relay import IncrementPacket, PackedIncrements, pack, unpack
from relloc_fuser.core.tracks import TrackList
from relloc_msgs.msg import CompactTrack as CompactTrackMsg
from relloc_msgs.msg import RelativePose, RelativePoseArray
from relloc_msgs.msg import RelayIncrements as RelayIncrementsMsg
from relloc_msgs.msg import Track as TrackMsg
from relloc_msgs.msg import TrackList as TrackListMsg


def stamp_to_sec(stamp: Any) -> float:
    """builtin_interfaces/Time → seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def sec_to_stamp(t: float) -> Time:
    """Seconds → builtin_interfaces/Time (t ≥ 0)."""
    sec, nsec = split_stamp(t)
    return Time(sec=sec, nanosec=nsec)


def track_list_to_msg(lst: TrackList, frame_id: str, encoding: str = "float64") -> TrackListMsg:
    """Library list → relloc_msgs/TrackList, unsigned (key_id 0, empty auth_tag).

    ``encoding``: "float64" (Track[]) or "float32" (CompactTrack[], issue 19).
    """
    return signed_list_to_msg(seal(lst, None, encoding), frame_id)


def track_list_from_msg(msg: TrackListMsg) -> TrackList:
    """relloc_msgs/TrackList → library list (validate it with ``TrackList.validate``).

    Compact tracks are decoded (:mod:`relloc_fuser.core.encoding`); a delta list
    (``base_sequence`` > 0) gives only the tracks it carries.
    """
    return signed_list_from_msg(msg).to_track_list()


def increments_to_msg(
    pkt: IncrementPacket, frame_id: str, secret: bytes | None = None, key_id: int = 0
) -> RelayIncrementsMsg:
    """Increment packet (fusion="relay") → relloc_msgs/RelayIncrements, signed with secret."""
    p = pack(pkt)
    msg = RelayIncrementsMsg()
    msg.header.stamp = sec_to_stamp(max(p.stamp, 0.0))
    msg.header.frame_id = frame_id
    msg.sender_id = p.sender_id
    msg.origin, msg.sequence, msg.stamp = p.origin, p.sequence, p.stamps
    msg.kind, msg.target, msg.values, msg.peers = p.kind, p.target, p.values, p.peers
    if secret is not None:
        msg.key_id = key_id
        msg.auth_tag = list(_packed(msg).sign(secret))
    return msg


def _packed(msg: RelayIncrementsMsg) -> PackedIncrements:
    return PackedIncrements(
        int(msg.sender_id),
        stamp_to_sec(msg.header.stamp),
        np.asarray(msg.origin, np.uint16),
        np.asarray(msg.sequence, np.uint32),
        np.asarray(msg.stamp, np.float64),
        np.asarray(msg.kind, np.uint8),
        np.asarray(msg.target, np.uint16),
        np.asarray(msg.values, np.float32),
        np.asarray(msg.peers, np.uint16),
    )


def increments_from_msg(
    msg: RelayIncrementsMsg,
    secret: bytes | None = None,
    key_id: int = 0,
    known: Callable[[int, int], bool] | None = None,
) -> IncrementPacket | str:
    """relloc_msgs/RelayIncrements → IncrementPacket, or the reason it is refused.

    With a team key: ``unsigned``, ``wrong_key`` or ``forged`` unless the tag
    verifies. Replays need no session check: every increment is fused once by
    (origin, sequence), and one older than the relay log is refused as late.
    ``known``: keys already logged, left out unbuilt (:func:`relay.unpack`).
    """
    p = _packed(msg)
    if secret is not None:
        if msg.key_id == 0 or len(msg.auth_tag) == 0:
            return "unsigned"
        if int(msg.key_id) != key_id:
            return "wrong_key"
        if not p.verify(secret, bytes(msg.auth_tag)):
            return "forged"
    return unpack(p, known)


def signed_list_to_msg(env: SignedList, frame_id: str) -> TrackListMsg:
    """Sealed list (:func:`~relloc_fuser.core.intake.seal`) → relloc_msgs/TrackList, as is."""
    msg = TrackListMsg()
    msg.header.stamp = Time(sec=env.stamp_sec, nanosec=env.stamp_nanosec)
    msg.header.frame_id = frame_id
    msg.sender_id = env.sender_id
    msg.sequence = env.sequence
    out = []
    for t in env.tracks:
        m = TrackMsg()
        m.robot_id = t.robot_id
        m.kind = t.kind
        m.weight = float(t.weight)
        m.state = np.asarray(t.state, dtype=float)
        m.covariance = np.asarray(t.covariance, dtype=float)
        m.heading_initialized = bool(t.heading_initialized)
        out.append(m)
    msg.tracks = out
    comp = []
    for c in env.compact:
        m = CompactTrackMsg()
        m.robot_id = c.robot_id
        m.kind = c.kind
        m.weight = float(c.weight)
        m.state = np.asarray(c.state, dtype=np.float32)
        m.sigma = np.asarray(c.sigma, dtype=np.float32)
        m.correlation = np.asarray(c.correlation, dtype=np.float32)
        m.heading_initialized = bool(c.heading_initialized)
        comp.append(m)
    msg.compact_tracks = comp
    msg.base_sequence = int(env.base_sequence)
    msg.key_id = env.key_id
    msg.auth_tag = list(env.tag)
    msg.session = int(env.session)
    msg.heard_sessions = [int(h) for h in env.heard]
    msg.navigation_frame = env.navigation_frame
    return msg


def signed_list_from_msg(msg: TrackListMsg) -> SignedList:
    """relloc_msgs/TrackList → :class:`SignedList` for :class:`TrackListIntake`.

    The tracks and compact tracks stay the received messages (converted only once
    the list has passed the checks, :meth:`SignedList.to_track_list`); this rclpy
    does not check fixed array lengths, the intake rejects wrong ones.
    """
    return SignedList(
        int(msg.key_id),
        bytes(msg.auth_tag),
        int(msg.sender_id),
        int(msg.sequence),
        int(msg.header.stamp.sec),
        int(msg.header.stamp.nanosec),
        tuple(msg.tracks),
        tuple(msg.compact_tracks),
        int(msg.base_sequence),
        int(msg.session),
        tuple(int(h) for h in msg.heard_sessions),
        str(msg.navigation_frame),
    )


def estimate_to_msg(e: Estimate, child_frame: str) -> RelativePose:
    """Most likely track of a robot → relloc_msgs/RelativePose (6x6 covariances row-major)."""
    m = RelativePose()
    m.target_id = e.robot_id
    m.child_frame_id = child_frame
    m.pose.pose.position = Point(x=float(e.x[0]), y=float(e.x[1]), z=float(e.x[2]))
    half = 0.5 * float(e.x[3])
    m.pose.pose.orientation = Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))
    C = np.zeros((6, 6))
    idx = [0, 1, 2, 5]  # (x, y, z, yaw) of the 6-D (x, y, z, roll, pitch, yaw)
    for a, ia in enumerate(idx):
        for b, ib in enumerate(idx):
            C[ia, ib] = e.P[a, b]
    m.pose.covariance = C.reshape(-1)
    m.twist.twist.linear.x = float(e.x[4])
    m.twist.twist.linear.y = float(e.x[5])
    m.twist.twist.linear.z = float(e.x[6])
    m.twist.twist.angular.z = float(e.x[7])
    Ct = np.zeros((6, 6))
    for a, ia in enumerate(idx):
        for b, ib in enumerate(idx):
            Ct[ia, ib] = e.P[4 + a, 4 + b]
    m.twist.covariance = Ct.reshape(-1)
    m.status = (
        RelativePose.STATUS_TRACKING if e.heading_initialized else RelativePose.STATUS_CONVERGING
    )
    m.weight = float(min(max(e.w, 0.0), 1.0))
    return m


def estimates_to_msg(
    estimates: dict[int, Estimate], observer: int, frame_id: str, t: float
) -> RelativePoseArray:
    """All estimates of one fuser → relloc_msgs/RelativePoseArray."""
    msg = RelativePoseArray()
    msg.header.stamp = sec_to_stamp(t)
    msg.header.frame_id = frame_id
    msg.observer_id = observer
    msg.poses = [
        estimate_to_msg(e, f"robot{r}/base_stabilized") for r, e in sorted(estimates.items())
    ]
    return msg
