"""relloc_filters.cdr against rclpy's own serializer: same fields both ways."""

from __future__ import annotations

import struct

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, MagneticField

from relloc_filters import cdr

# frame ids of every length mod 8 (the padding before the float64 block), and UTF-8
FRAMES = ["", "a", "ab", "abc", "robot1/imu", "robot12/imu_link", "robot1/ímu", "x" * 41]


def _imu(frame: str) -> Imu:
    m = Imu()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 1_798_000_123, 999_999_999
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = 0.1, -0.2, 0.3, 0.9
    m.orientation_covariance = [float(k) for k in range(9)]
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = 0.01, -0.02, 0.03
    m.angular_velocity_covariance = [1e-6 * k for k in range(9)]
    m.linear_acceleration.x, m.linear_acceleration.y = 0.5, -0.25
    m.linear_acceleration.z = 9.81
    m.linear_acceleration_covariance = [1e-3 * k for k in range(9)]
    return m


@pytest.mark.parametrize("frame", FRAMES)
def test_imu_sample_reads_what_rclpy_wrote(frame: str) -> None:
    m = _imu(frame)
    s = cdr.imu_sample(serialize_message(m))
    assert (s.sec, s.nanosec, s.frame_id) == (1_798_000_123, 999_999_999, frame)
    assert s.v1 == (0.01, -0.02, 0.03) and s.v2 == (0.5, -0.25, 9.81)
    assert cdr.imu_sample(m) == s  # a message object gives the same sample


@pytest.mark.parametrize("frame", FRAMES)
def test_mag_sample_reads_what_rclpy_wrote(frame: str) -> None:
    m = MagneticField()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 7, 8
    m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = 1e-6, 20e-6, -40e-6
    s = cdr.mag_sample(serialize_message(m))
    assert (s.sec, s.nanosec, s.frame_id, s.v1) == (7, 8, frame, (1e-6, 20e-6, -40e-6))
    assert cdr.mag_sample(m) == s
    assert cdr.stamp_seconds(cdr.mag_sample)(serialize_message(m)) == pytest.approx(7 + 8e-9)


@pytest.mark.parametrize("frame", FRAMES)
def test_imu_bytes_is_what_rclpy_would_write(frame: str) -> None:
    m = _imu(frame)
    fields = (
        m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w,
        *m.orientation_covariance,
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z,
        *m.angular_velocity_covariance,
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z,
        *m.linear_acceleration_covariance,
    )  # fmt: skip
    out = cdr.imu_bytes(m.header.stamp.sec, m.header.stamp.nanosec, frame, fields)
    ref = serialize_message(m)
    # byte for byte except the alignment padding (rclpy leaves it uninitialised)
    head, doubles = 17 + len(frame.encode()), len(ref) - 37 * 8
    assert len(out) == len(ref) and out[:head] == ref[:head] and out[doubles:] == ref[doubles:]
    assert out[head:doubles] == b"\x00" * (doubles - head)
    assert deserialize_message(out, Imu) == m


def test_other_encodings_go_to_rclpy_and_garbage_is_refused() -> None:
    m = _imu("robot1/imu")
    buf = bytearray(serialize_message(m))
    # big-endian CDR (encapsulation 00 00): not the fast path; rclpy decides
    be = bytes([0, 0, 0, 0]) + bytes(buf[4:])
    try:
        got = cdr.imu_sample(be)
    except ValueError:
        got = None
    assert got is None or got.frame_id != "robot1/imu" or got.v2 != (0.5, -0.25, 9.81)
    with pytest.raises(ValueError, match="not a serialized sensor_msgs/Imu"):
        cdr.imu_sample(bytes(buf[:40]))  # truncated
    bad = bytearray(buf)
    struct.pack_into("<I", bad, 12, 10_000)  # frame_id length beyond the buffer
    with pytest.raises(ValueError):
        cdr.imu_sample(bytes(bad))
    with pytest.raises(ValueError):
        cdr.mag_sample(b"\x00\x01\x00\x00garbage")
