"""relative_pose_node in its own process, fed by a publisher of simulated input (thesis case 1)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from relloc_filters.core.relpose.scenarios import generate_case  # noqa: E402
from relloc_filters.geometry import cartesian_to_polar  # noqa: E402
from relloc_msgs.msg import RangeBearing, RelativePose, RelativePoseArray  # noqa: E402
from relloc_sim.procs import ProcessGroup, executable_path, ros_context, spin_until  # noqa: E402

DOMAIN = 71


def _stamp(msg, t):
    msg.header.stamp.sec = math.floor(t)
    msg.header.stamp.nanosec = min(round((t - math.floor(t)) * 1e9), 999_999_999)


def _rb(t, target, polar, var=(1e-4, 3e-4, 3e-4)):
    m = RangeBearing()
    _stamp(m, t)
    m.header.frame_id = "robot1/base_link"
    m.observer_id, m.target_id = 1, target
    m.range, m.azimuth, m.elevation = (float(v) for v in polar)
    m.range_variance, m.azimuth_variance, m.elevation_variance = var
    return m


def _odom(t, u):
    m = Odometry()
    _stamp(m, t)
    m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = (
        float(v) for v in u[:3]
    )
    m.twist.twist.angular.z = float(u[3])
    return m


def test_node_publishes_poses_and_survives_malformed_input():
    try:
        executable_path("relloc_filters", "relative_pose_node")
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    data = generate_case(1, 12.0)
    rng = np.random.default_rng(3)
    t0 = 100.0
    with (
        ProcessGroup(domain_id=DOMAIN) as group,
        ros_context(DOMAIN) as ctx,
    ):
        proc = group.start(
            "relloc_filters",
            "relative_pose_node",
            namespace="/robot1",
            params={
                "robot_id": 1,
                "publish_rate": 20.0,
                "initial_speed": 0.5,
                # synthetic data times, not the wall clock
                "check_stamps_against_clock": False,
            },
        )
        node = rclpy.create_node("feeder", context=ctx)
        pub_rb = node.create_publisher(
            RangeBearing, "/robot1/relloc/range_bearing", qos_profile_sensor_data
        )
        pub_odom = node.create_publisher(Odometry, "/robot1/odom", qos_profile_sensor_data)
        pub_imu = node.create_publisher(Imu, "/robot1/imu/data", qos_profile_sensor_data)
        got: list[RelativePoseArray] = []
        diags: list[dict[str, str]] = []
        node.create_subscription(RelativePoseArray, "/robot1/relloc/relative_poses", got.append, 10)

        def on_diag(msg):
            for st in msg.status:
                if "relative_pose_node" in st.name and not st.name.endswith(": inputs"):
                    diags.append({kv.key: kv.value for kv in st.values})

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        assert spin_until(
            node,
            lambda: pub_rb.get_subscription_count() > 0 and pub_odom.get_subscription_count() > 0,
            30.0,
        ), proc.output()
        # --- simulated input: 12 s of case 1 at 20 Hz, stamps t0 + t ---
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        # Paced at twice real time: the node's replay horizon (0.5 s of data time) then
        # covers 0.25 s of delivery jitter between the odom and range/bearing streams.
        wall0 = time.monotonic()
        for k, t in enumerate(data.t):
            pub_odom.publish(_odom(t0 + t, data.u[k]))
            y = data.x[k, :3] + rng.normal(0.0, 0.02, 3)
            pub_rb.publish(_rb(t0 + t, 2, cartesian_to_polar(y)))
            while time.monotonic() < wall0 + 0.5 * t:
                ex.spin_once(timeout_sec=0.005)
        t_end = t0 + float(data.t[-1])

        def latest_ok():
            return any(
                abs((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) - t_end) < 1e-6
                for m in got
            )

        deadline_ok = False
        for _ in range(200):
            ex.spin_once(timeout_sec=0.05)
            if latest_ok():
                deadline_ok = True
                break
        assert deadline_ok, proc.output()[-2000:]
        last = [
            m for m in got if abs(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - t_end) < 1e-6
        ][-1]
        assert last.header.frame_id == "robot1/base_stabilized"
        assert last.observer_id == 1
        assert len(last.poses) == 1
        rp = last.poses[0]
        assert rp.target_id == 2 and rp.child_frame_id == "robot2/base_stabilized"
        pos = np.array([rp.pose.pose.position.x, rp.pose.pose.position.y, rp.pose.pose.position.z])
        assert np.linalg.norm(pos - data.x[-1, :3]) < 0.1
        o = rp.pose.pose.orientation
        yaw = 2.0 * math.atan2(o.z, o.w)
        assert abs(math.remainder(yaw - data.x[-1, 3], 2 * math.pi)) < 0.2, diags[-1:]
        assert int(diags[-1].get("rejected_odom_too_old", "0")) == 0 if diags else True
        cov = np.array(rp.pose.covariance).reshape(6, 6)
        assert cov[0, 0] > 0.0 and cov[5, 5] > 0.0 and cov[3, 3] == 0.0 and cov[4, 4] == 0.0
        assert rp.status in (RelativePose.STATUS_TRACKING, RelativePose.STATUS_CONVERGING)
        assert abs(rp.twist.twist.linear.x - 0.5) < 0.15

        # --- malformed input: NaN, negative variance, too old, zero quaternion ---
        t_bad = t_end + 0.05
        pub_rb.publish(_rb(t_bad, 2, (float("nan"), 0.1, 0.0)))
        pub_rb.publish(_rb(t_bad, 2, (3.0, 0.1, 0.0), var=(-1.0, 1e-4, 1e-4)))
        pub_rb.publish(_rb(t_end - 5.0, 2, (3.0, 0.1, 0.0)))
        imu = Imu()
        _stamp(imu, t_bad)
        imu.orientation.w = 0.0
        pub_imu.publish(imu)
        # then good data again: the node must keep tracking
        for j in range(1, 11):
            t = t_end + 0.1 * j
            pub_odom.publish(_odom(t, data.u[-1]))
            pub_rb.publish(_rb(t, 2, cartesian_to_polar(data.x[-1, :3])))
            ex.spin_once(timeout_sec=0.01)
        t_after = t_end + 1.0

        def recovered():
            if not diags:
                return False
            d = diags[-1]
            counts_ok = all(
                int(d.get(k, "0")) >= 1
                for k in (
                    "rejected_range_bearing_non_finite",
                    "rejected_negative_variance",
                    "rejected_range_bearing_time_backwards",
                    "rejected_attitude_zero_quaternion",
                )
            )
            fresh = any(
                m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec > t_after - 1e-6 for m in got
            )
            return counts_ok and fresh

        ok = False
        for _ in range(300):
            ex.spin_once(timeout_sec=0.05)
            if recovered():
                ok = True
                break
        assert ok, (diags[-1:] if diags else "no diagnostics", proc.output()[-2000:])
        assert proc.alive
        assert diags[-1]["attitude_source"].startswith("assumed level")
        ex.remove_node(node)
        ex.shutdown()
        node.destroy_node()
        codes = group.stop_all()
    assert codes[proc.name] == 0, proc.output()[-2000:]


def test_publish_rate_zero_publishes_once_per_accepted_fix_and_reports_inputs():
    """publish_rate 0: relloc/relative_poses from the callback whose inputs accepted a
    fix (none for odometry alone, no timer); the ``inputs`` diagnostics entry counts
    what was received per topic."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from relloc_filters.relative_pose_node import RelativePoseNode

    rclpy.init(domain_id=DOMAIN + 1)
    try:
        node = RelativePoseNode(
            parameter_overrides=[
                Parameter("publish_rate", Parameter.Type.DOUBLE, 0.0),
                Parameter("check_stamps_against_clock", Parameter.Type.BOOL, False),
                Parameter("init_window", Parameter.Type.DOUBLE, 0.0),
            ]
        )
        probe = rclpy.create_node("probe")
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        ex.add_node(probe)
        q = qos_profile_sensor_data
        pub_rb = probe.create_publisher(RangeBearing, "relloc/range_bearing", q)
        pub_odom = probe.create_publisher(Odometry, "odom", q)
        got: list[RelativePoseArray] = []
        probe.create_subscription(RelativePoseArray, "relloc/relative_poses", got.append, 50)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (
            pub_rb.get_subscription_count() and pub_odom.get_subscription_count()
        ):
            ex.spin_once(timeout_sec=0.05)
        t0 = 100.0
        for k in range(5):  # odometry alone: no estimate
            pub_odom.publish(_odom(t0 + 0.05 * k, [0.3, 0.0, 0.0, 0.0]))
            ex.spin_once(timeout_sec=0.02)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        assert not got
        n_fix = 10
        for k in range(n_fix):
            t = t0 + 0.3 + 0.1 * k
            pub_odom.publish(_odom(t - 0.01, [0.3, 0.0, 0.0, 0.0]))
            pub_rb.publish(_rb(t, 2, (3.0, 0.2 + 0.001 * k, 0.0)))
            end = time.monotonic() + 3.0
            while time.monotonic() < end and len(got) < k + 1:
                ex.spin_once(timeout_sec=0.02)
            # one estimate per accepted fix, carrying that fix's data time
            assert len(got) == k + 1
            stamp = got[-1].header.stamp.sec + 1e-9 * got[-1].header.stamp.nanosec
            assert abs(stamp - t) < 1e-6
        st = node.inputs.status()
        values = {kv.key: kv.value for kv in st.values}
        assert st.name.endswith("relative_pose_node: inputs")
        assert int(values["/relloc/range_bearing/received"]) == n_fix
        assert int(values["/odom/received"]) == n_fix + 5
        assert float(values["/odom/lag_p99_s"]) == float(values["/odom/lag_p99_s"])  # finite
        ex.shutdown()
        probe.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
