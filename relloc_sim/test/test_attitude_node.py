"""attitude_node as a real process: fed by a publisher of simulated raw IMU and
magnetometer messages (with malformed ones interleaved), it publishes imu/data with a
sensible orientation, reports rejections by reason on /diagnostics, keeps running and
exits cleanly. Also the message-free AttitudeService directly."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import pytest

from relloc_filters.core.attitude.model import mag_reference
from relloc_filters.core.attitude.service import AttitudeService, AttitudeServiceConfig
from relloc_filters.geometry import (
    quat_wxyz_conjugate,
    quat_wxyz_from_rpy,
    quat_wxyz_multiply,
    quat_wxyz_to_rotmat,
    quat_xyzw_to_wxyz,
)

DOMAIN = 90 + os.getpid() % 20  # 90..109 are ours
Q_TRUE = quat_wxyz_from_rpy(0.2, -0.1, 0.7)
B_UT = 50.0 * mag_reference(math.radians(60.0))
G = 9.81


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    e = quat_wxyz_multiply(a, quat_wxyz_conjugate(b))
    return math.degrees(2.0 * math.acos(min(1.0, abs(e[0]))))


def _samples(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = quat_wxyz_to_rotmat(Q_TRUE)
    gyro = 0.005 * rng.standard_normal((n, 3))
    acc = R.T @ [0.0, 0.0, G] + 0.05 * rng.standard_normal((n, 3))
    mag = R.T @ B_UT + 0.5 * rng.standard_normal((n, 3))
    return gyro, acc, mag


@pytest.mark.parametrize("filter_type", ["rincf", "ncf", "ekf"])
def test_service_counts_rejections_and_tracks(filter_type: str) -> None:
    svc = AttitudeService(AttitudeServiceConfig(filter_type=filter_type))
    gyro, acc, mag = _samples(300, 1)
    for k in range(300):
        t = 0.01 * k
        svc.on_mag(t, mag[k] if k != 40 else [math.nan, 0.0, 0.0])
        g = gyro[k] if k != 50 else np.array([math.nan, 0.0, 0.0])
        a = acc[k] if k != 60 else np.zeros(3)
        svc.on_imu(t if k != 70 else t - 0.5, g, a)
    assert svc.rejected == {
        "imu_non_finite": 1,
        "imu_zero_vector": 1,
        "imu_time_backwards": 1,
        "mag_non_finite": 1,
    }
    assert svc.accepted == 297
    assert svc.last is not None and _angle_deg(svc.last.q_wxyz, Q_TRUE) < 3.0
    assert svc.rate_hz == pytest.approx(100.0, rel=0.05)
    st = svc.status()
    assert st["filter"] == filter_type and st["rejected_imu_zero_vector"] == "1"


def test_service_rejects_bad_config() -> None:
    with pytest.raises(ValueError):
        AttitudeServiceConfig(filter_type="madgwick")
    with pytest.raises(ValueError):
        AttitudeServiceConfig(rincf_extensions="magic")


@pytest.mark.slow
def test_attitude_node_process_publishes_and_survives_malformed_input() -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, MagneticField

    from relloc_sim.procs import ProcessGroup, ros_context, spin_until

    n = 400
    gyro, acc, mag = _samples(n, 2)
    bad = {50: "nan_gyro", 60: "zero_acc", 70: "old_stamp", 80: "nan_mag", 90: "zero_mag"}
    with ProcessGroup(domain_id=DOMAIN) as group:
        proc = group.start(
            "relloc_filters",
            "attitude_node",
            namespace="/robot7",
            params={"check_stamps_against_clock": False},  # synthetic data times
        )
        with ros_context(DOMAIN) as ctx:
            node = rclpy.create_node("attitude_probe", context=ctx)
            got: dict[str, list[Any]] = {"imu": [], "diag": []}
            node.create_subscription(
                Imu, "/robot7/imu/data", got["imu"].append, qos_profile_sensor_data
            )
            node.create_subscription(
                DiagnosticArray,
                "/diagnostics",
                lambda m: got["diag"].extend(
                    s for s in m.status if s.name.endswith(": attitude") and "robot7" in s.name
                ),
                10,
            )
            imu_pub = node.create_publisher(Imu, "/robot7/imu/data_raw", 50)
            mag_pub = node.create_publisher(MagneticField, "/robot7/imu/mag", 50)

            def connected() -> bool:
                return imu_pub.get_subscription_count() > 0 and mag_pub.get_subscription_count() > 0

            assert spin_until(node, connected, timeout=20.0), proc.output()

            k = 0

            def publish_next() -> None:
                nonlocal k
                if k >= n:
                    return
                t = 1000.0 + 0.01 * k - (0.5 if bad.get(k) == "old_stamp" else 0.0)
                stamp = rclpy.time.Time(seconds=t).to_msg()
                m = MagneticField()
                m.header.stamp, m.header.frame_id = stamp, "robot7/imu_link"
                b = mag[k] * 1e-6
                if bad.get(k) == "nan_mag":
                    b = np.array([math.nan, 0.0, 0.0])
                if bad.get(k) == "zero_mag":
                    b = np.zeros(3)
                m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = (float(v) for v in b)
                mag_pub.publish(m)
                msg = Imu()
                msg.header.stamp, msg.header.frame_id = stamp, "robot7/imu_link"
                w = gyro[k] if bad.get(k) != "nan_gyro" else np.array([math.nan, 0.0, 0.0])
                a = acc[k] if bad.get(k) != "zero_acc" else np.zeros(3)
                msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (
                    float(v) for v in w
                )
                msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (
                    float(v) for v in a
                )
                imu_pub.publish(msg)
                k += 1

            node.create_timer(0.005, publish_next)

            def done() -> bool:
                if k < n or len(got["imu"]) < 0.8 * (n - 3):
                    return False
                keys = {kv.key: kv.value for kv in got["diag"][-1].values} if got["diag"] else {}
                return int(keys.get("samples_accepted", 0)) >= 0.8 * (n - 3)

            assert spin_until(node, done, timeout=40.0), (len(got["imu"]), proc.output())
            assert proc.alive, proc.output()
            node.destroy_node()
        rc = proc.stop()
    assert rc == 0, proc.output()

    last = got["imu"][-1]
    assert last.header.frame_id == "robot7/imu_link"
    o = last.orientation
    q = quat_xyzw_to_wxyz([o.x, o.y, o.z, o.w])
    assert _angle_deg(q, Q_TRUE) < 3.0
    cov = np.array(last.orientation_covariance).reshape(3, 3)
    assert np.all(np.linalg.eigvalsh(cov) > 0.0)
    # No output for a rejected input: no NaN ever leaves the node.
    assert all(
        np.all(np.isfinite([m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w]))
        for m in got["imu"]
    )
    values = {kv.key: kv.value for kv in got["diag"][-1].values}
    for reason in (
        "imu_non_finite",
        "imu_zero_vector",
        "imu_time_backwards",
        "mag_non_finite",
        "mag_zero_vector",
    ):
        assert int(values.get(f"rejected_{reason}", 0)) >= 1, values
    assert float(values["rate_hz"]) == pytest.approx(100.0, rel=0.2)


def test_service_waits_for_first_magnetometer_before_initialising() -> None:
    svc = AttitudeService(AttitudeServiceConfig(filter_type="rincf"))
    gyro, acc, mag = _samples(100, 3)
    for k in range(100):
        t = 0.01 * k
        if k >= 20:  # magnetometer starts late
            svc.on_mag(t, mag[k])
        est = svc.on_imu(t, gyro[k], acc[k])
        assert (est is None) == (k < 20)
    assert svc.waiting_for_mag == 20
    assert svc.last is not None and _angle_deg(svc.last.q_wxyz, Q_TRUE) < 3.0
