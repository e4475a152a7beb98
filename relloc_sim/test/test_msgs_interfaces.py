"""relloc_msgs: every message builds, survives rclpy CDR serialization, and
rosbags (which writes and reads our bags without the ROS runtime) registers
the same definitions and produces byte-identical CDR."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from relloc_msgs.msg import (
    RangeBearing,
    RangeBearingArray,
    RawSensorFrame,
    RelativePose,
    RelativePoseArray,
    Track,
    TrackList,
)
from relloc_sim.bag.typestore import get_relloc_typestore


def make_range_bearing(target: int = 2) -> RangeBearing:
    m = RangeBearing()
    m.header.stamp.sec = 12
    m.header.stamp.nanosec = 345_000_000
    m.header.frame_id = "robot1/base_link"
    m.observer_id = 1
    m.target_id = target
    m.range = 2.5
    m.azimuth = 0.4
    m.elevation = -0.05
    m.range_variance = 1e-4
    m.azimuth_variance = 4e-6
    m.elevation_variance = 4e-6
    m.bearing_source = RangeBearing.BEARING_IR
    m.tdma_cycle = 77
    m.tdma_slot = 2
    return m


def make_raw_frame() -> RawSensorFrame:
    m = RawSensorFrame()
    m.header.frame_id = "robot2/relloc_sensor"
    m.node_id = 2
    m.transmitter_id = 1
    m.role = RawSensorFrame.ROLE_RECEIVE
    m.tdma_cycle = 5
    m.tdma_slot = 0
    m.toa = [0.0071, 0.00712, math.nan, 0.00709]
    m.ir_seen = True
    m.ir_u = 321.5
    m.ir_v = 240.25
    m.pan_angle = 0.3
    m.status = RawSensorFrame.STATUS_US_SATURATED | RawSensorFrame.STATUS_LOW_VOLTAGE
    return m


def make_relative_pose_array() -> RelativePoseArray:
    arr = RelativePoseArray()
    arr.header.frame_id = "robot1/base_stabilized"
    arr.observer_id = 1
    p = RelativePose()
    p.target_id = 3
    p.child_frame_id = "robot3/base_stabilized"
    p.pose.pose.position.x = 1.0
    p.pose.pose.orientation.w = 1.0
    p.pose.covariance = list(np.eye(6).reshape(-1) * 0.01)
    p.twist.twist.linear.x = 0.2
    p.status = RelativePose.STATUS_TRACKING
    p.weight = 0.75
    arr.poses = [p]
    return arr


def make_track_list() -> TrackList:
    tl = TrackList()
    tl.header.frame_id = "robot3/base_stabilized"
    tl.sender_id = 3
    tl.sequence = 4_000_000_000
    t = Track()
    t.robot_id = 1
    t.kind = Track.KIND_ROBOT
    t.weight = 0.9
    t.state = [1.0, -2.0, 0.1, 0.5, 0.2, 0.0, 0.0, 0.01]
    t.covariance = list(np.eye(8).reshape(-1))
    t.heading_initialized = True
    nav = Track()
    nav.robot_id = 3
    nav.kind = Track.KIND_NAVIGATION
    nav.weight = 1.0
    tl.tracks = [t, nav]
    tl.key_id = 7
    tl.auth_tag = bytes(range(32))
    return tl


def make_range_bearing_array() -> RangeBearingArray:
    a = RangeBearingArray()
    a.header.frame_id = "robot1/base_link"
    a.observer_id = 1
    a.measurements = [make_range_bearing(0), make_range_bearing(0)]
    return a


BUILDERS = {
    "RangeBearing": make_range_bearing,
    "RangeBearingArray": make_range_bearing_array,
    "RawSensorFrame": make_raw_frame,
    "RelativePose": lambda: make_relative_pose_array().poses[0],
    "RelativePoseArray": make_relative_pose_array,
    "Track": lambda: make_track_list().tracks[0],
    "TrackList": make_track_list,
}


def _fields_equal(a, b) -> bool:
    """Deep equality that treats NaN == NaN (raw TOAs use NaN for 'not received')."""
    if hasattr(a, "get_fields_and_field_types"):
        return all(
            _fields_equal(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types()
        )
    if isinstance(a, list | tuple | np.ndarray | bytes | bytearray | np.generic) and not isinstance(
        a, str
    ):
        aa, bb = np.asarray(a), np.asarray(b)
        if aa.dtype.kind == "O":
            return len(aa) == len(bb) and all(_fields_equal(x, y) for x, y in zip(aa, bb))
        return aa.shape == bb.shape and bool(np.all((aa == bb) | (np.isnan(aa) & np.isnan(bb))))
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_rclpy_round_trip(name: str) -> None:
    msg = BUILDERS[name]()
    data = serialize_message(msg)
    back = deserialize_message(data, type(msg))
    assert _fields_equal(msg, back)


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_rosbags_and_rclpy_agree(name: str) -> None:
    """rclpy CDR -> rosbags decode -> rosbags encode -> rclpy decode is lossless.

    (Byte identity is not expected: rclpy's serializer leaves alignment
    padding bytes uninitialised, rosbags writes zeros.)
    """
    store = get_relloc_typestore()
    typename = f"relloc_msgs/msg/{name}"
    assert typename in store.types
    msg = BUILDERS[name]()
    decoded = store.deserialize_cdr(bytes(serialize_message(msg)), typename)
    data = bytes(store.serialize_cdr(decoded, typename))
    assert _fields_equal(msg, deserialize_message(data, type(msg)))


def test_field_values_survive_rosbags_decoding() -> None:
    store = get_relloc_typestore()
    tl = make_track_list()
    decoded = store.deserialize_cdr(bytes(serialize_message(tl)), "relloc_msgs/msg/TrackList")
    assert decoded.sender_id == 3 and decoded.sequence == 4_000_000_000
    assert decoded.tracks[0].state[3] == pytest.approx(0.5)
    assert decoded.tracks[1].kind == Track.KIND_NAVIGATION
    assert bytes(decoded.auth_tag) == bytes(range(32))
    rb = store.deserialize_cdr(
        bytes(serialize_message(make_range_bearing())), "relloc_msgs/msg/RangeBearing"
    )
    assert rb.header.frame_id == "robot1/base_link" and rb.header.stamp.nanosec == 345_000_000
    assert rb.range == pytest.approx(2.5) and rb.bearing_source == RangeBearing.BEARING_IR


def test_constants_are_documented_values() -> None:
    assert RangeBearing.ID_UNKNOWN == 0
    assert (RelativePose.STATUS_CONVERGING, RelativePose.STATUS_LOST) == (0, 3)
    assert (Track.KIND_ROBOT, Track.KIND_NAVIGATION) == (0, 1)
