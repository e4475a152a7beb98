"""Events ↔ ROS messages, the only place where the simulator meets message types.

Event → message (:func:`to_msg`, :func:`topic_of`) imports the rclpy message
classes lazily, so importing this module needs no ROS. Message → event
(:func:`from_msg`) is duck-typed on attribute names, so it works equally on
rclpy messages and on objects deserialized by ``rosbags``.

Topics and frames (DESIGN.md §2; per robot namespace ``/robotN``):

============================  ==============================  =====================================
event                         topic                           message, frame
============================  ==============================  =====================================
RangeBearingEvent             /robotN/relloc/range_bearing    relloc_msgs/RangeBearing,
                                                              ``robotN/base_link`` (observer N)
ScanEvent                     /robotN/relloc/detections       relloc_msgs/RangeBearingArray,
                                                              ``robotN/base_link``
ImuEvent                      /robotN/imu/data_raw            sensor_msgs/Imu (no orientation:
                                                              orientation_covariance[0] = −1),
                                                              ``robotN/base_link``
MagEvent                      /robotN/imu/mag                 sensor_msgs/MagneticField [T]
OdomEvent                     /robotN/odom                    nav_msgs/Odometry: header
                                                              ``robotN/odom``, child
                                                              ``robotN/base_link``; twist = body
                                                              velocity; pose = dead reckoning
TruthEvent                    /truth/robotN                   nav_msgs/Odometry in ``world``,
                                                              child ``robotN/base_link``, twist
                                                              in the body frame
RelativeTruthEvent            /truth/robotN/relative_poses    relloc_msgs/RelativePoseArray in
                                                              ``robotN/base_stabilized``
============================  ==============================  =====================================

Stamps: ``stamp = t + stamp_offset`` [s]; :func:`from_msg` subtracts the same
offset. Covariances are row-major; 0 means unknown (sensor_msgs convention).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from relloc_sim.core.events import (
    FRAME_BODY,
    FRAME_STABILIZED,
    Event,
    ImuEvent,
    MagEvent,
    OdomEvent,
    RangeBearingEvent,
    RelativeTruthEvent,
    ScanEvent,
    TruthEvent,
)

WORLD_FRAME = "world"
_ROBOT_RE = re.compile(r"^/?robot(\d+)(?:/|$)")


def robot_frame(robot_id: int, frame: str) -> str:
    """``robot<id>/<frame>``, e.g. ``robot2/base_link``."""
    return f"robot{robot_id}/{frame}"


def robot_id_of_frame(frame_id: str) -> int:
    """Robot id parsed from ``robotN/...`` (0 if the frame names no robot)."""
    m = _ROBOT_RE.match(frame_id)
    return int(m.group(1)) if m else 0


def topic_of(event: Event) -> str:
    """Absolute topic name an event is published on (see the module table)."""
    if isinstance(event, RangeBearingEvent):
        return f"/robot{event.observer_id}/relloc/range_bearing"
    if isinstance(event, ScanEvent):
        return f"/robot{event.observer_id}/relloc/detections"
    if isinstance(event, ImuEvent):
        return f"/robot{event.robot_id}/imu/data_raw"
    if isinstance(event, MagEvent):
        return f"/robot{event.robot_id}/imu/mag"
    if isinstance(event, OdomEvent):
        return f"/robot{event.robot_id}/odom"
    if isinstance(event, TruthEvent):
        return f"/truth/robot{event.robot_id}"
    if isinstance(event, RelativeTruthEvent):
        return f"/truth/robot{event.observer_id}/relative_poses"
    raise TypeError(f"not an event: {type(event).__name__}")


def msg_type_of(event: Event) -> str:
    """ROS type name (``pkg/msg/Name``) of the message an event converts to."""
    return {
        RangeBearingEvent: "relloc_msgs/msg/RangeBearing",
        ScanEvent: "relloc_msgs/msg/RangeBearingArray",
        ImuEvent: "sensor_msgs/msg/Imu",
        MagEvent: "sensor_msgs/msg/MagneticField",
        OdomEvent: "nav_msgs/msg/Odometry",
        TruthEvent: "nav_msgs/msg/Odometry",
        RelativeTruthEvent: "relloc_msgs/msg/RelativePoseArray",
    }[type(event)]


# ----------------------------------------------------------------------------
# time
# ----------------------------------------------------------------------------


def split_stamp(t: float) -> tuple[int, int]:
    """(sec, nanosec) of a time t ≥ 0 [s], nanosecond-rounded."""
    if not math.isfinite(t) or t < 0.0:
        raise ValueError(f"stamp time must be finite and >= 0, got {t}")
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def stamp_to_sec(stamp: Any) -> float:
    """Seconds of a builtin_interfaces/Time-like object (``sec``, ``nanosec``)."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def _set_header(msg: Any, t: float, frame_id: str, stamp_offset: float) -> None:
    sec, nsec = split_stamp(t + stamp_offset)
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = nsec
    msg.header.frame_id = frame_id


def _set_xyz(obj: Any, v: Any) -> None:
    obj.x, obj.y, obj.z = float(v[0]), float(v[1]), float(v[2])


def _set_quat(obj: Any, q_wxyz: Any) -> None:
    obj.w, obj.x, obj.y, obj.z = (float(c) for c in q_wxyz)


def _diag_cov(var: float, n: int = 3) -> list[float]:
    return [float(var) if i % (n + 1) == 0 else 0.0 for i in range(n * n)]


# ----------------------------------------------------------------------------
# event -> message
# ----------------------------------------------------------------------------


def _range_bearing_msg(e: RangeBearingEvent, stamp_offset: float) -> Any:
    from relloc_msgs.msg import RangeBearing

    m = RangeBearing()
    _set_header(m, e.t, robot_frame(e.observer_id, e.frame), stamp_offset)
    m.observer_id = int(e.observer_id)
    m.target_id = int(e.target_id)
    m.range = float(e.range)
    m.azimuth = float(e.azimuth)
    m.elevation = float(e.elevation)
    m.range_variance = float(e.range_var)
    m.azimuth_variance = float(e.azimuth_var)
    m.elevation_variance = float(e.elevation_var)
    m.bearing_source = int(e.bearing_source)
    m.tdma_cycle = int(e.tdma_cycle)
    m.tdma_slot = int(e.tdma_slot)
    return m


def to_msg(
    event: Event,
    stamp_offset: float = 0.0,
    gyro_var: float = 0.0,
    accel_var: float = 0.0,
    mag_var: float = 0.0,
) -> Any:
    """The ROS message of an event (types and frames in the module table).

    ``gyro_var`` [rad²/s²], ``accel_var`` [m²/s⁴], ``mag_var`` [T²] fill the
    diagonal covariances of Imu/MagneticField (0 = unknown).
    """
    if isinstance(event, RangeBearingEvent):
        return _range_bearing_msg(event, stamp_offset)
    if isinstance(event, ScanEvent):
        from relloc_msgs.msg import RangeBearingArray

        a = RangeBearingArray()
        _set_header(a, event.t, robot_frame(event.observer_id, event.frame), stamp_offset)
        a.observer_id = int(event.observer_id)
        a.measurements = [_range_bearing_msg(d, stamp_offset) for d in event.detections]
        return a
    if isinstance(event, ImuEvent):
        from sensor_msgs.msg import Imu

        m = Imu()
        _set_header(m, event.t, robot_frame(event.robot_id, FRAME_BODY), stamp_offset)
        m.orientation.w = 1.0
        m.orientation_covariance[0] = -1.0  # REP 145: no orientation estimate
        _set_xyz(m.angular_velocity, event.gyro)
        _set_xyz(m.linear_acceleration, event.accel)
        m.angular_velocity_covariance = _diag_cov(gyro_var)
        m.linear_acceleration_covariance = _diag_cov(accel_var)
        return m
    if isinstance(event, MagEvent):
        from sensor_msgs.msg import MagneticField

        m = MagneticField()
        _set_header(m, event.t, robot_frame(event.robot_id, FRAME_BODY), stamp_offset)
        _set_xyz(m.magnetic_field, event.field)
        m.magnetic_field_covariance = _diag_cov(mag_var)
        return m
    if isinstance(event, OdomEvent):
        from nav_msgs.msg import Odometry

        m = Odometry()
        _set_header(m, event.t, robot_frame(event.robot_id, "odom"), stamp_offset)
        m.child_frame_id = robot_frame(event.robot_id, FRAME_BODY)
        if event.p_odom is not None and event.q_odom_wxyz is not None:
            _set_xyz(m.pose.pose.position, event.p_odom)
            _set_quat(m.pose.pose.orientation, event.q_odom_wxyz)
        else:
            m.pose.pose.orientation.w = 1.0
        _set_xyz(m.twist.twist.linear, event.v_body)
        _set_xyz(m.twist.twist.angular, event.omega_body)
        cov = [0.0] * 36
        for i in range(3):
            cov[7 * i] = float(event.v_var)
            cov[7 * (i + 3)] = float(event.omega_var)
        m.twist.covariance = cov
        if event.z_var > 0.0:  # z measured by a height sensor (altitude above the ground)
            pose_cov = [0.0] * 36
            pose_cov[14] = float(event.z_var)
            m.pose.covariance = pose_cov
        return m
    if isinstance(event, TruthEvent):
        from nav_msgs.msg import Odometry

        m = Odometry()
        _set_header(m, event.t, WORLD_FRAME, stamp_offset)
        m.child_frame_id = robot_frame(event.robot_id, FRAME_BODY)
        _set_xyz(m.pose.pose.position, event.p_world)
        _set_quat(m.pose.pose.orientation, event.q_wxyz)
        _set_xyz(m.twist.twist.linear, event.v_body)
        _set_xyz(m.twist.twist.angular, event.omega_body)
        return m
    if isinstance(event, RelativeTruthEvent):
        from relloc_msgs.msg import RelativePose, RelativePoseArray

        a = RelativePoseArray()
        _set_header(a, event.t, robot_frame(event.observer_id, FRAME_STABILIZED), stamp_offset)
        a.observer_id = int(event.observer_id)
        poses = []
        for tid, x in zip(event.target_ids, event.x):
            p = RelativePose()
            p.target_id = int(tid)
            p.child_frame_id = robot_frame(tid, FRAME_STABILIZED)
            _set_xyz(p.pose.pose.position, x[:3])
            p.pose.pose.orientation.w = math.cos(0.5 * x[3])
            p.pose.pose.orientation.z = math.sin(0.5 * x[3])
            _set_xyz(p.twist.twist.linear, x[4:7])
            p.twist.twist.angular.z = float(x[7])
            p.status = RelativePose.STATUS_TRACKING
            p.weight = 1.0
            poses.append(p)
        a.poses = poses
        return a
    raise TypeError(f"not an event: {type(event).__name__}")


# ----------------------------------------------------------------------------
# message -> event (duck-typed)
# ----------------------------------------------------------------------------


def _xyz(v: Any) -> np.ndarray:
    return np.array([float(v.x), float(v.y), float(v.z)])


def _wxyz(q: Any) -> np.ndarray:
    return np.array([float(q.w), float(q.x), float(q.y), float(q.z)])


def _frame_kind(frame_id: str) -> str:
    return FRAME_STABILIZED if frame_id.endswith("/" + FRAME_STABILIZED) else FRAME_BODY


def _rb_event(m: Any, stamp_offset: float) -> RangeBearingEvent:
    return RangeBearingEvent(
        t=stamp_to_sec(m.header.stamp) - stamp_offset,
        observer_id=int(m.observer_id),
        target_id=int(m.target_id),
        range=float(m.range),
        azimuth=float(m.azimuth),
        elevation=float(m.elevation),
        range_var=float(m.range_variance),
        azimuth_var=float(m.azimuth_variance),
        elevation_var=float(m.elevation_variance),
        tdma_cycle=int(m.tdma_cycle),
        tdma_slot=int(m.tdma_slot),
        frame=_frame_kind(str(m.header.frame_id)),
        bearing_source=int(m.bearing_source),
    )


def from_msg(msg: Any, topic: str = "", stamp_offset: float = 0.0) -> Event:
    """The event of a message (rclpy or rosbags object), recognised by its fields.

    Robot ids of Imu/MagneticField/Odometry come from ``header.frame_id`` /
    ``child_frame_id`` (``robotN/...``), falling back to a ``/robotN/`` or
    ``/truth/robotN`` prefix of ``topic``. An Odometry whose header frame is
    ``world`` (or whose topic starts with ``/truth/``) is ground truth.
    Raises TypeError for a message that maps to no event.
    """
    t = stamp_to_sec(msg.header.stamp) - stamp_offset
    frame = str(msg.header.frame_id)
    if hasattr(msg, "measurements") and hasattr(msg, "observer_id"):
        dets = tuple(_rb_event(d, stamp_offset) for d in msg.measurements)
        return ScanEvent(t, int(msg.observer_id), dets, _frame_kind(frame))
    if hasattr(msg, "azimuth") and hasattr(msg, "target_id"):
        return _rb_event(msg, stamp_offset)
    if hasattr(msg, "poses") and hasattr(msg, "observer_id"):
        ids, rows = [], []
        for p in msg.poses:
            q = p.pose.pose.orientation
            theta = 2.0 * math.atan2(float(q.z), float(q.w))
            theta = math.atan2(math.sin(theta), math.cos(theta))
            tw = p.twist.twist
            ids.append(int(p.target_id))
            rows.append([*_xyz(p.pose.pose.position), theta, *_xyz(tw.linear), float(tw.angular.z)])
        x = np.array(rows, dtype=float).reshape(len(ids), 8)
        return RelativeTruthEvent(t, int(msg.observer_id), tuple(ids), x)

    def rid(*frames: str) -> int:
        for f in (*frames, topic.removeprefix("/truth")):
            n = robot_id_of_frame(f)
            if n:
                return n
        raise TypeError(f"cannot tell the robot id of a message in frame {frame!r} on {topic!r}")

    if hasattr(msg, "angular_velocity") and hasattr(msg, "linear_acceleration"):
        return ImuEvent(t, rid(frame), _xyz(msg.angular_velocity), _xyz(msg.linear_acceleration))
    if hasattr(msg, "magnetic_field"):
        return MagEvent(t, rid(frame), _xyz(msg.magnetic_field))
    if hasattr(msg, "twist") and hasattr(msg, "pose") and hasattr(msg, "child_frame_id"):
        child = str(msg.child_frame_id)
        v, w = _xyz(msg.twist.twist.linear), _xyz(msg.twist.twist.angular)
        if frame == WORLD_FRAME or topic.startswith("/truth/"):
            q = _wxyz(msg.pose.pose.orientation)
            return TruthEvent(
                t, rid(child), _xyz(msg.pose.pose.position), q / np.linalg.norm(q), v, w
            )
        cov = list(msg.twist.covariance)
        pose_cov = list(getattr(msg.pose, "covariance", ()))  # z_var: height sensor
        q = _wxyz(msg.pose.pose.orientation)
        return OdomEvent(
            t,
            rid(child, frame),
            v,
            w,
            v_var=float(cov[0]),
            omega_var=float(cov[35]),
            p_odom=_xyz(msg.pose.pose.position),
            q_odom_wxyz=q / np.linalg.norm(q),
            z_var=float(pose_cov[14]) if len(pose_cov) == 36 else 0.0,
        )
    raise TypeError(f"no event for a message of type {type(msg).__name__}")
