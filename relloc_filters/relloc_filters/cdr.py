"""sensor_msgs/Imu and MagneticField as serialized bytes: the attitude node's fast path.

At a 1 kHz IMU the Python message objects themselves are most of a node's cost:
taking one ``Imu`` builds eight nested message objects in Python
(``Imu.__init__``, Header, Time, Quaternion, three Vector3 …) and publishing
one converts them back. attitude_node therefore subscribes raw
(``raw=True``: the serialized bytes) and publishes raw, and this module reads and
writes the few fields it needs with :mod:`struct`.

Layout (OMG CDR version 1, little-endian, what rmw_fastrtps and rmw_cyclonedds
send): a 4-byte encapsulation header ``00 01 00 00``, then, aligned to their size
counted from the end of that header, ``header.stamp.sec`` (int32),
``header.stamp.nanosec`` (uint32), ``header.frame_id`` (uint32 length including the
terminating NUL, the bytes, the NUL), padding to 8, then the float64 fields in
message order: Imu — orientation (x, y, z, w), its covariance (9), angular_velocity
(3), covariance (9), linear_acceleration (3), covariance (9); MagneticField —
magnetic_field (3), covariance (9). Anything else (big-endian, XCDR2, a short or
inconsistent buffer) is left to rclpy's own deserializer
(:func:`rclpy.serialization.deserialize_message`), which rejects what is not a
message; tests compare both ways with rclpy's serializer.
"""

from __future__ import annotations

import struct
from typing import Any, NamedTuple

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_HEAD = struct.Struct("<iII")  # stamp.sec, stamp.nanosec, frame_id length
_V3 = struct.Struct("<3d")
_IMU_DOUBLES = struct.Struct("<37d")
#: byte offsets in an Imu's float64 block (from its 8-aligned start)
_IMU_GYRO, _IMU_ACC = 13 * 8, 25 * 8


class Sample(NamedTuple):
    """The fields of one Imu or MagneticField message that the attitude node uses (a
    named tuple: built at the IMU rate, ~4x cheaper than a frozen dataclass).

    Attributes:
        sec, nanosec: ``header.stamp`` as sent (validated by the caller).
        frame_id: ``header.frame_id``.
        v1: Imu: angular_velocity (3,) [rad/s]; MagneticField: magnetic_field (3,) [T].
        v2: Imu: linear_acceleration (3,) [m/s²]; MagneticField: ().
    """

    sec: int
    nanosec: int
    frame_id: str
    v1: tuple[float, float, float]
    v2: tuple[float, ...] = ()


#: angular_velocity (3 float64), its covariance skipped (9), linear_acceleration (3)
_IMU_GYRO_ACC = struct.Struct("<3d72x3d")
#: decoded frame_id bytes (a node sees one or a few frame names)
_FRAMES: dict[bytes, str] = {}


def _frame_name(raw: bytes) -> str | None:
    """``raw`` decoded (and remembered, up to 64 names), None if it is not UTF-8."""
    try:
        frame = raw.decode()
    except UnicodeDecodeError:
        return None
    if len(_FRAMES) < 64:
        _FRAMES[raw] = frame
    return frame


def _doubles_start(buf: bytes) -> tuple[int, int, int, str] | None:
    """(sec, nanosec, offset of the float64 block, frame_id) of a CDR-LE buffer, or None."""
    if len(buf) < 16 or buf[:4] != _ENCAPSULATION_LE:
        return None
    sec, nsec, n = _HEAD.unpack_from(buf, 4)
    end = 16 + n
    if n < 1 or end > len(buf) or buf[end - 1] != 0:
        return None
    try:
        frame = buf[16 : end - 1].decode()
    except UnicodeDecodeError:
        return None
    return sec, nsec, 4 + ((end - 4 + 7) & ~7), frame


def imu_sample(msg: Any) -> Sample:
    """The :class:`Sample` of a sensor_msgs/Imu: serialized bytes or a message object."""
    if type(msg) is bytes:  # what a raw subscription takes: the checks below, fewer calls
        n = len(msg)
        if n >= 16 and msg[:4] == _ENCAPSULATION_LE:
            sec, nsec, k = _HEAD.unpack_from(msg, 4)
            end = 16 + k
            at = 4 + ((end - 4 + 7) & ~7)
            if k >= 1 and at + _IMU_DOUBLES.size <= n and msg[end - 1] == 0:
                raw = msg[16 : end - 1]
                frame = _FRAMES.get(raw)
                if frame is None:
                    frame = _frame_name(raw)
                if frame is not None:
                    v = _IMU_GYRO_ACC.unpack_from(msg, at + _IMU_GYRO)
                    return Sample(sec, nsec, frame, v[:3], v[3:])
    if isinstance(msg, bytes | bytearray | memoryview):
        buf = bytes(msg)
        got = _doubles_start(buf)
        if got is not None and got[2] + _IMU_DOUBLES.size <= len(buf):
            sec, nsec, at, frame = got
            return Sample(
                sec, nsec, frame, _V3.unpack_from(buf, at + _IMU_GYRO),
                _V3.unpack_from(buf, at + _IMU_ACC),
            )  # fmt: skip
        msg = _deserialize(buf, "Imu")
    w, a, st = msg.angular_velocity, msg.linear_acceleration, msg.header.stamp
    return Sample(st.sec, st.nanosec, msg.header.frame_id, (w.x, w.y, w.z), (a.x, a.y, a.z))


def mag_sample(msg: Any) -> Sample:
    """The :class:`Sample` of a sensor_msgs/MagneticField: bytes or a message object."""
    if isinstance(msg, bytes | bytearray | memoryview):
        buf = bytes(msg)
        got = _doubles_start(buf)
        if got is not None and got[2] + 12 * 8 <= len(buf):
            sec, nsec, at, frame = got
            return Sample(sec, nsec, frame, _V3.unpack_from(buf, at))
        msg = _deserialize(buf, "MagneticField")
    f, st = msg.magnetic_field, msg.header.stamp
    return Sample(st.sec, st.nanosec, msg.header.frame_id, (f.x, f.y, f.z))


def sample_seconds(s: Sample) -> float:
    """``header.stamp`` of a :class:`Sample` in seconds (the parsed-input stamp of
    :class:`relloc_filters.rosinputs.InputStreams`)."""
    return float(s.sec) + 1e-9 * float(s.nanosec)


def stamp_seconds(sample_of: Any) -> Any:
    """A stamp function for :class:`relloc_filters.rosinputs.InputStreams` (seconds)."""

    def stamp(msg: Any) -> float:
        s = sample_of(msg)
        return float(s.sec) + 1e-9 * float(s.nanosec)

    return stamp


def _deserialize(buf: bytes, name: str) -> Any:
    from rclpy.serialization import deserialize_message
    from sensor_msgs import msg as sensor_msgs

    try:
        return deserialize_message(buf, getattr(sensor_msgs, name))
    except Exception as exc:  # rclpy raises its own types for bad buffers
        raise ValueError(f"not a serialized sensor_msgs/{name} ({len(buf)} bytes): {exc}") from exc


def imu_bytes(
    sec: int,
    nanosec: int,
    frame_id: str,
    fields: tuple[float, ...] | list[float],
) -> bytes:
    """A serialized sensor_msgs/Imu (CDR-LE) from its header and its 37 float64 fields
    in message order (orientation x, y, z, w; its covariance 9; angular_velocity 3; its
    covariance 9; linear_acceleration 3; its covariance 9)."""
    return imu_head(sec, nanosec, frame_id) + _IMU_DOUBLES.pack(*fields)


def imu_head(sec: int, nanosec: int, frame_id: str) -> bytes:
    """The bytes of a serialized sensor_msgs/Imu before its 37 float64 fields
    (encapsulation, header, padding to 8): :func:`imu_bytes` is this + the fields
    (little-endian float64, e.g. a row of a ``<f8`` array's ``tobytes()``)."""
    tail = _FRAME_TAILS.get(frame_id)
    if tail is None:
        frame = frame_id.encode() + b"\x00"
        # the frame bytes and the padding to 8 after them (the header before is 12 bytes)
        tail = len(frame), frame + b"\x00" * ((-(12 + len(frame))) % 8)
        if len(_FRAME_TAILS) < 64:
            _FRAME_TAILS[frame_id] = tail
    return _ENCAPSULATION_LE + _HEAD.pack(sec, nanosec, tail[0]) + tail[1]


#: frame_id -> (its CDR length, its bytes and padding) for :func:`imu_head` (a node sees
#: one or a few frame names)
_FRAME_TAILS: dict[str, tuple[int, bytes]] = {}
