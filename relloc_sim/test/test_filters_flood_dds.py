"""attitude_node and relative_pose_node as processes under an attack over DDS (issue 20):
a flood of forged target ids, extreme values and broken stamps. Both nodes stay alive,
publish only finite values, keep their memory bounded, and track again when good data
returns."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
psutil = pytest.importorskip("psutil")

from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Imu, MagneticField  # noqa: E402

from relloc_filters.rosutil import check_finite_message  # noqa: E402
from relloc_msgs.msg import RangeBearing, RelativePoseArray  # noqa: E402
from relloc_sim.procs import ProcessGroup, ros_context, spin_until  # noqa: E402

DOMAIN = 97
G = 9.81


def _stamp(msg, t):
    msg.header.stamp.sec = math.floor(t)
    msg.header.stamp.nanosec = min(round((t - math.floor(t)) * 1e9), 999_999_999)
    return msg


def _finite(msg) -> bool:
    try:
        check_finite_message(msg)
    except ValueError:
        return False
    return True


@pytest.mark.timeout(180)
def test_filter_nodes_survive_an_id_and_value_flood_over_dds():
    rng = np.random.default_rng(20)
    with ProcessGroup(domain_id=DOMAIN) as group, ros_context(DOMAIN) as ctx:
        rel = group.start(
            "relloc_filters", "relative_pose_node", namespace="/robot1", params={"robot_id": 1}
        )
        att = group.start("relloc_filters", "attitude_node", namespace="/robot1")
        node = rclpy.create_node("flood_attacker", context=ctx)
        got: dict[str, list] = {"poses": [], "imu": []}
        node.create_subscription(
            RelativePoseArray, "/robot1/relloc/relative_poses", got["poses"].append, 50
        )
        node.create_subscription(Imu, "/robot1/imu/data", got["imu"].append, 50)
        qos = qos_profile_sensor_data
        pub_rb = node.create_publisher(RangeBearing, "/robot1/relloc/range_bearing", qos)
        pub_odom = node.create_publisher(Odometry, "/robot1/odom", qos)
        pub_raw = node.create_publisher(Imu, "/robot1/imu/data_raw", qos)
        pub_mag = node.create_publisher(MagneticField, "/robot1/imu/mag", qos)

        def connected() -> bool:
            return all(p.get_subscription_count() > 0 for p in (pub_rb, pub_odom, pub_raw))

        assert spin_until(node, connected, 30.0), rel.output() + att.output()

        def good(seconds: float) -> None:
            end = time.time() + seconds
            k = 0
            while time.time() < end:
                t = time.time()
                o = _stamp(Odometry(), t)
                o.twist.twist.linear.x, o.twist.twist.angular.z = 0.3, 0.1
                pub_odom.publish(o)
                rb = _stamp(RangeBearing(), t)
                rb.observer_id, rb.target_id = 1, 2
                rb.range, rb.azimuth = 3.0 + 0.2 * math.sin(0.5 * t), 0.3
                pub_rb.publish(rb)
                for _ in range(2):
                    m = _stamp(MagneticField(), time.time())
                    m.magnetic_field.y, m.magnetic_field.z = 25e-6, -43e-6
                    pub_mag.publish(m)
                    i = _stamp(Imu(), time.time())
                    i.linear_acceleration.z = G
                    pub_raw.publish(i)
                    spin_until(node, lambda: False, 0.01)
                k += 1

        good(4.0)
        assert spin_until(node, lambda: any(a.poses for a in got["poses"]), 10.0)
        procs = {p.name: psutil.Process(p.pid) for p in (rel, att)}
        rss0 = {n: p.memory_info().rss for n, p in procs.items()}

        wild = [0.0, 1e150, -1e308, 1e308, math.nan, math.inf, 1e-300]
        stamps = [(0, 0), (2**31 - 1, 0), (5, 999_999_999), (int(time.time()) + 3600, 0)]
        end = time.time() + 6.0
        n_sent = 0
        while time.time() < end:
            t = time.time()
            for _ in range(50):  # a forged id (mostly new ones) with a current stamp
                rb = _stamp(RangeBearing(), t)
                rb.observer_id, rb.target_id = 1, int(rng.integers(1, 65536))
                rb.range, rb.azimuth = float(rng.uniform(0.5, 8.0)), float(rng.uniform(-3, 3))
                pub_rb.publish(rb)
                n_sent += 1
            o = _stamp(Odometry(), t)
            o.twist.twist.angular.z = float(rng.choice(wild))
            o.twist.twist.linear.x = float(rng.choice(wild))
            o.twist.covariance[0] = float(rng.choice(wild))
            pub_odom.publish(o)
            i = _stamp(Imu(), t)
            i.linear_acceleration.z = float(rng.choice([*wild, G]))
            i.angular_velocity.x = float(rng.choice(wild))
            pub_raw.publish(i)
            m = _stamp(MagneticField(), t)
            m.magnetic_field.z = float(rng.choice([-50e-6, 1e300, math.nan]))  # degenerate
            pub_mag.publish(m)
            bad = _stamp(RangeBearing(), t)
            bad.header.stamp.sec, bad.header.stamp.nanosec = stamps[n_sent % len(stamps)]
            bad.target_id, bad.range = 2, 3.0
            pub_rb.publish(bad)
            spin_until(node, lambda: False, 0.002)
        assert rel.alive and att.alive, rel.output()[-3000:] + att.output()[-3000:]
        rss1 = {n: p.memory_info().rss for n, p in procs.items()}

        n_before = len(got["poses"]), len(got["imu"])
        good(6.0)
        spin_until(node, lambda: False, 1.0)
        assert rel.alive and att.alive
        after_poses = got["poses"][n_before[0] :]
        after_imu = got["imu"][n_before[1] :]
        node.destroy_node()

    assert n_sent > 2000  # forged ids, most of them new (~700/s from Python on a busy machine)
    growth = {n: (rss1[n] - rss0[n]) / 1e6 for n in rss0}
    print(f"forged fixes {n_sent}, RSS growth [MB] {growth}")
    assert all(g < 40.0 for g in growth.values()), growth  # [MB]
    assert all(_finite(m) for m in got["poses"]) and all(_finite(m) for m in got["imu"])
    assert after_imu, "attitude_node did not recover"
    assert any(2 in [p.target_id for p in a.poses] for a in after_poses), "target 2 lost"
    assert max(len(a.poses) for a in after_poses) <= 64
