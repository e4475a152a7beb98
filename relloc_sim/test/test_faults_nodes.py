"""Faults through real node processes (expected behaviour: see test_faults_library.py).

relative_pose_node, one process, four phases of simulated input (thesis case 1, paced
at twice real time): all inputs; IMU silent (diagnostics report the attitude as
stale, poses keep coming and stay right); odometry stalled (poses reported
UNOBSERVABLE); clock jumped back to the start (the tracker resets, counted in
diagnostics, and tracks again). attitude_node, one process: clock jump back (reset,
then output at the new stamps) and odometry stall (compensation reported stale).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Imu, MagneticField  # noqa: E402

from relloc_filters.core.attitude.compensation import STATE_STALE  # noqa: E402
from relloc_filters.core.attitude.model import mag_reference  # noqa: E402
from relloc_filters.core.relpose.scenarios import generate_case  # noqa: E402
from relloc_filters.geometry import cartesian_to_polar  # noqa: E402
from relloc_msgs.msg import RangeBearing, RelativePose, RelativePoseArray  # noqa: E402
from relloc_sim.procs import ProcessGroup, executable_path, ros_context, spin_until  # noqa: E402

DOMAIN = 140 + os.getpid() % 10  # 140..149 are ours


def _stamp(msg: Any, t: float) -> None:
    msg.header.stamp.sec = math.floor(t)
    msg.header.stamp.nanosec = min(round((t - math.floor(t)) * 1e9), 999_999_999)


def _t(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _diag_collector(node: Any, name: str, out: list[dict[str, str]]) -> None:
    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if name in st.name and not st.name.endswith(": inputs"):  # not the inputs entry
                out.append({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)


def _skip_without(exe: str) -> None:
    try:
        executable_path("relloc_filters", exe)
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


@pytest.mark.slow
def test_relative_pose_node_imu_silent_odom_stall_clock_jump() -> None:
    _skip_without("relative_pose_node")
    data = generate_case(1, 18.0)
    rng = np.random.default_rng(5)
    t0 = 100.0
    imu_off, odom_off = 6.0, 12.0  # data times [s] after t0
    with ProcessGroup(domain_id=DOMAIN) as group, ros_context(DOMAIN) as ctx:
        proc = group.start(
            "relloc_filters",
            "relative_pose_node",
            namespace="/robot1",
            params={
                "robot_id": 1,
                "publish_rate": 20.0,
                "initial_speed": 0.5,
                # synthetic data times (a clock jump is the point), not the wall clock
                "check_stamps_against_clock": False,
            },
        )
        node = rclpy.create_node("fault_feeder", context=ctx)
        sd = qos_profile_sensor_data
        pub_rb = node.create_publisher(RangeBearing, "/robot1/relloc/range_bearing", sd)
        pub_odom = node.create_publisher(Odometry, "/robot1/odom", sd)
        pub_imu = node.create_publisher(Imu, "/robot1/imu/data", sd)
        got: list[RelativePoseArray] = []
        diags: list[dict[str, str]] = []
        node.create_subscription(RelativePoseArray, "/robot1/relloc/relative_poses", got.append, 50)
        _diag_collector(node, "relative_pose_node", diags)
        assert spin_until(
            node,
            lambda: all(p.get_subscription_count() > 0 for p in (pub_rb, pub_odom, pub_imu)),
            30.0,
        ), proc.output()
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def feed(k_range: range, imu_until: float, odom_until: float, wall_offset: float) -> None:
            wall0 = time.monotonic() - wall_offset
            for k in k_range:
                td = float(data.t[k])
                t = t0 + td
                if td < imu_until:
                    m = Imu()
                    _stamp(m, t)
                    m.orientation.w = 1.0
                    m.orientation_covariance = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]
                    pub_imu.publish(m)
                if td < odom_until:
                    o = Odometry()
                    _stamp(o, t)
                    o.twist.twist.linear.x, o.twist.twist.linear.y = data.u[k, 0], data.u[k, 1]
                    o.twist.twist.angular.z = float(data.u[k, 3])
                    pub_odom.publish(o)
                rb = RangeBearing()
                _stamp(rb, t)
                rb.observer_id, rb.target_id = 1, 2
                y = data.x[k, :3] + rng.normal(0.0, 0.02, 3)
                rb.range, rb.azimuth, rb.elevation = (float(v) for v in cartesian_to_polar(y))
                rb.range_variance, rb.azimuth_variance, rb.elevation_variance = 1e-4, 3e-4, 3e-4
                pub_rb.publish(rb)
                while time.monotonic() < wall0 + 0.5 * td:
                    ex.spin_once(timeout_sec=0.005)

        n = len(data.t)
        feed(range(n), imu_off, odom_off, 0.0)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
        n_first = len(got)
        # bag loop: the first 8 s again, all inputs
        k_loop = range(round(8.0 / 0.05) + 1)
        feed(k_loop, 1e9, 1e9, 0.0)

        def final() -> bool:
            return (
                bool(diags)
                and diags[-1].get("resets_time_jump") == "1"
                and any(abs(_t(m) - (t0 + 8.0)) < 1e-6 for m in got[n_first:])
            )

        assert _spin(ex, final, 15.0), (
            diags[-1:],
            proc.output()[-2000:],
        )
        assert proc.alive
        ex.remove_node(node)
        ex.shutdown()
        node.destroy_node()
        codes = group.stop_all()
    assert codes[proc.name] == 0, proc.output()[-2000:]

    def poses_between(a: float, b: float, msgs: list[RelativePoseArray]) -> list[RelativePose]:
        return [m.poses[0] for m in msgs if a < _t(m) - t0 < b and m.poses]

    first, loop = got[:n_first], got[n_first:]
    # phase 1 (all inputs) and 2 (IMU silent): tracking, position right
    for a, b in ((4.0, imu_off), (imu_off + 1.5, odom_off)):
        ps = poses_between(a, b, first)
        assert len(ps) > 10, (a, b, len(ps))
        assert all(p.status == RelativePose.STATUS_TRACKING for p in ps), [p.status for p in ps]
    assert any(d.get("attitude_source", "").startswith("stale imu/data") for d in diags), diags
    # phase 3 (odometry stalled beyond odom_timeout): unobservable, never TRACKING
    ps = poses_between(odom_off + 0.7, 18.0, first)
    assert len(ps) > 10
    assert all(p.status == RelativePose.STATUS_UNOBSERVABLE for p in ps), [p.status for p in ps]
    # phase 4 (after the jump back): reset once, tracking again, position right
    assert diags[-1]["resets_time_jump"] == "1"
    assert int(diags[-1].get("rejected_range_bearing_time_backwards", "0")) <= 3
    last = [m for m in loop if abs(_t(m) - (t0 + 8.0)) < 1e-6][-1]
    rp = last.poses[0]
    pos = np.array([rp.pose.pose.position.x, rp.pose.pose.position.y, rp.pose.pose.position.z])
    k8 = round(8.0 / 0.05)
    assert np.linalg.norm(pos - data.x[k8, :3]) < 0.1
    assert rp.status == RelativePose.STATUS_TRACKING


def _spin(ex: SingleThreadedExecutor, cond: Any, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        if cond():
            return True
    return False


@pytest.mark.slow
def test_attitude_node_clock_jump_and_odometry_stall() -> None:
    _skip_without("attitude_node")
    rng = np.random.default_rng(6)
    b_t = 50e-6 * mag_reference(math.radians(60.0))
    with ProcessGroup(domain_id=DOMAIN) as group, ros_context(DOMAIN) as ctx:
        proc = group.start(
            "relloc_filters",
            "attitude_node",
            namespace="/robot4",
            params={"check_stamps_against_clock": False},  # synthetic data times
        )
        node = rclpy.create_node("attitude_fault_feeder", context=ctx)
        sd = qos_profile_sensor_data
        pub_imu = node.create_publisher(Imu, "/robot4/imu/data_raw", 50)
        pub_mag = node.create_publisher(MagneticField, "/robot4/imu/mag", 50)
        pub_odom = node.create_publisher(Odometry, "/robot4/odom", 50)
        out: list[Imu] = []
        diags: list[dict[str, str]] = []
        node.create_subscription(Imu, "/robot4/imu/data", out.append, sd)
        _diag_collector(node, "robot4", diags)
        assert spin_until(
            node,
            lambda: all(p.get_subscription_count() > 0 for p in (pub_imu, pub_mag, pub_odom)),
            30.0,
        ), proc.output()
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def feed(t0: float, n: int, odom_until: float) -> None:
            wall0 = time.monotonic()
            for k in range(n):
                t = t0 + 0.01 * k
                m = MagneticField()
                _stamp(m, t)
                f = b_t + 5e-7 * rng.standard_normal(3)
                m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = (float(v) for v in f)
                pub_mag.publish(m)
                if k % 5 == 0 and t < odom_until:
                    o = Odometry()
                    _stamp(o, t)
                    pub_odom.publish(o)
                msg = Imu()
                _stamp(msg, t)
                a = np.array([0.0, 0.0, 9.81]) + 0.05 * rng.standard_normal(3)
                w = 0.005 * rng.standard_normal(3)
                msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (
                    float(v) for v in w
                )
                msg.linear_acceleration.x, msg.linear_acceleration.y = float(a[0]), float(a[1])
                msg.linear_acceleration.z = float(a[2])
                pub_imu.publish(msg)
                while time.monotonic() < wall0 + 0.005 * k:  # twice real time
                    ex.spin_once(timeout_sec=0.002)

        feed(2000.0, 300, 1e9)
        n_before = len(out)
        feed(1000.0, 600, 1003.0)  # jumped back 1000 s; odometry stops at 1003 s

        def done() -> bool:
            d = diags[-1] if diags else {}
            return (
                d.get("resets_time_jump") == "1"
                and d.get("odom_compensation_state") == STATE_STALE
                and bool(out)
                and _t(out[-1]) > 1005.0
            )

        assert _spin(ex, done, 15.0), (diags[-1:], proc.output()[-2000:])
        assert proc.alive
        ex.remove_node(node)
        ex.shutdown()
        node.destroy_node()
        codes = group.stop_all()
    assert codes[proc.name] == 0, proc.output()[-2000:]
    # Outputs of the first feed may still be in flight when the jump starts (a loaded
    # machine queues more than a few): score from the first output on the new time base.
    after = out[n_before:]
    first_new = next((i for i, m in enumerate(after) if _t(m) < 1500.0), None)
    assert first_new is not None, [_t(m) for m in after[:10]]
    assert all(999.9 < _t(m) < 1006.1 for m in after[first_new:])
    assert int(diags[-1].get("rejected_imu_time_backwards", "0")) <= 3
    assert int(diags[-1]["odom_compensated_samples"]) > 100
    o = out[-1].orientation
    tilt = math.degrees(2.0 * math.asin(min(1.0, math.hypot(o.x, o.y))))
    assert tilt < 2.0
