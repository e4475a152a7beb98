"""selfloc_node in separate processes, fed by this test's publisher over DDS.

Two installed ``selfloc_node`` executables: /robot1 with a known landmark map
(from a YAML params file) and /robot2 in SLAM mode. The test publishes a
seeded synthetic run (odometry and landmark sightings, stamps 3x faster than
real time, with the matching ``/clock``: the nodes run on sim time and judge
every stamp against it) to both, then checks that

1. ``relloc/self_pose`` arrives in ``map`` (robot1) and ``robot2/odom``
   (robot2) with a positive-definite covariance and the pose of the truth
   (robot2: in its start frame);
2. malformed input (NaN, non-positive range, missing id, NaN odometry) is
   rejected, counted by reason in /diagnostics, and the nodes keep publishing.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from relloc_fuser.msg_conv import sec_to_stamp
from relloc_fuser.selfloc.synthetic import make_scenario
from relloc_msgs.msg import RangeBearing

procs = pytest.importorskip("relloc_sim.procs")

DOMAIN = 173
T0 = 1000.0  # stamp of the scenario's start [s]


def _yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def test_selfloc_node_publishes_pose_and_survives_malformed_input(tmp_path):
    sc = make_scenario(seed=4, duration=20.0, dt=0.02, q_v=1e-4, q_omega=1e-4)
    ids = sorted(sc.landmarks)
    mapfile = tmp_path / "map.yaml"
    mapfile.write_text(
        "/**:\n  ros__parameters:\n"
        f"    landmark_ids: {ids}\n"
        f"    landmark_x: {[sc.landmarks[i][0] for i in ids]}\n"
        f"    landmark_y: {[sc.landmarks[i][1] for i in ids]}\n"
        "    landmark_std: [0.001]\n"
    )
    noise = {
        "q_v": 1e-4,
        "q_omega": 1e-4,
        "sigma_range": 0.05,
        "range_sigma_per_m": 0.0,
        "sigma_bearing": 0.01,
        "range_bias": [0.0, 0.0, 0.0],  # the synthetic camera reads ranges unbiased
        "odom_latency": 0.0,
        "scale_prior_std": 0.05,
        "use_sim_time": True,
        "max_input_future": 1.0,  # this test's /clock is published per event, not per 0.01 s
    }
    with procs.ProcessGroup(domain_id=DOMAIN) as group:
        n1 = group.start(
            "relloc_fuser",
            "selfloc_node",
            namespace="/robot1",
            params_file=mapfile,
            params={"robot_id": 1, **noise},
        )
        n2 = group.start(
            "relloc_fuser", "selfloc_node", namespace="/robot2", params={"robot_id": 2, **noise}
        )
        with procs.ros_context(DOMAIN) as ctx:
            import rclpy

            node = rclpy.create_node("selfloc_test", context=ctx)
            poses: dict[int, list[Odometry]] = {1: [], 2: []}
            diag: dict[str, dict[str, str]] = {}

            def on_diag(m: DiagnosticArray) -> None:
                for st in m.status:
                    if st.name.startswith("relloc_selfloc"):
                        diag[st.hardware_id] = {kv.key: kv.value for kv in st.values}

            clock_pub = node.create_publisher(Clock, "/clock", 10)

            sim = {"t": 0.0, "run": False}

            def clock(t: float) -> None:
                sim["t"] = t
                clock_pub.publish(Clock(clock=sec_to_stamp(T0 + t)))

            def tick() -> None:  # after the feed: sim time goes on at 3x real time
                if sim["run"]:
                    clock(sim["t"] + 0.03)

            node.create_timer(0.01, tick)

            pubs = {}
            for r in (1, 2):
                node.create_subscription(
                    Odometry, f"/robot{r}/relloc/self_pose", lambda m, r=r: poses[r].append(m), 50
                )
                pubs[r] = (
                    node.create_publisher(Odometry, f"/robot{r}/odom", qos_profile_sensor_data),
                    node.create_publisher(
                        RangeBearing, f"/robot{r}/relloc/landmarks", qos_profile_sensor_data
                    ),
                )
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

            def matched() -> bool:
                return all(p.get_subscription_count() > 0 for pair in pubs.values() for p in pair)

            assert procs.spin_until(node, matched, 30.0), n1.output() + n2.output()

            def odom(t: float, v: float, w: float) -> Odometry:
                m = Odometry()
                m.header.stamp = sec_to_stamp(T0 + t)
                m.header.frame_id = "robot/odom"
                m.twist.twist.linear.x = v
                m.twist.twist.angular.z = w
                return m

            def sighting(r: int, t: float, j: int, rng: float, a: float) -> RangeBearing:
                m = RangeBearing()
                m.header.stamp = sec_to_stamp(T0 + t)
                m.header.frame_id = f"robot{r}/base_link"
                m.observer_id = r
                m.target_id = j
                m.range = rng
                m.azimuth = a
                return m

            from rclpy.executors import SingleThreadedExecutor

            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            wall0 = time.monotonic()
            for t, kind, k in sc.events():
                while time.monotonic() - wall0 < t / 3.0:
                    ex.spin_once(timeout_sec=0.002)
                clock(t)
                for r in (1, 2):
                    if kind == 0:
                        pubs[r][0].publish(odom(t, sc.odom_v[k], sc.odom_w[k]))
                    else:
                        pubs[r][1].publish(
                            sighting(r, t, int(sc.sight_id[k]), sc.sight_r[k], sc.sight_a[k])
                        )
            t_end = float(sc.odom_t[-1])
            sim["run"] = True

            def caught_up() -> bool:
                return all(
                    poses[r]
                    and abs(
                        poses[r][-1].header.stamp.sec
                        + 1e-9 * poses[r][-1].header.stamp.nanosec
                        - (T0 + t_end)
                    )
                    < 0.05
                    for r in (1, 2)
                )

            assert procs.spin_until(node, caught_up, 10.0, ex), (n1.output(), n2.output())
            g_end = sc.truth[-1]
            # robot1: known map, pose in map
            m1 = poses[1][-1]
            assert m1.header.frame_id == "map" and m1.child_frame_id == "robot1/base_link"
            e1 = math.hypot(m1.pose.pose.position.x - g_end[0], m1.pose.pose.position.y - g_end[1])
            assert e1 < 0.15
            assert (
                abs(math.remainder(_yaw(m1.pose.pose.orientation) - g_end[2], 2 * math.pi)) < 0.05
            )
            C = np.array(m1.pose.covariance).reshape(6, 6)
            assert np.all(np.linalg.eigvalsh(C) > 0.0)
            # robot2: SLAM in robot2/odom, the pose where its first message found it (a
            # message lost at the start moves that frame, so compare what is invariant:
            # the distance travelled between two late stamps, and the turn)
            m2 = poses[2][-1]
            assert m2.header.frame_id == "robot2/odom"

            def stamp(m: Odometry) -> float:
                return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - T0

            t_a = t_end - 8.0
            ma = min(poses[2], key=lambda m: abs(stamp(m) - t_a))
            ka = round(stamp(ma) / 0.02)
            d_est = math.hypot(
                m2.pose.pose.position.x - ma.pose.pose.position.x,
                m2.pose.pose.position.y - ma.pose.pose.position.y,
            )
            d_true = float(np.hypot(*(g_end[:2] - sc.truth[ka, :2])))
            assert abs(d_est - d_true) < 0.15, (d_est, d_true)
            turn_est = _yaw(m2.pose.pose.orientation) - _yaw(ma.pose.pose.orientation)
            turn_true = g_end[2] - sc.truth[ka, 2]
            assert abs(math.remainder(turn_est - turn_true, 2 * math.pi)) < 0.05

            # malformed input: rejected and counted, the nodes carry on
            bad_t = sim["t"]
            for r in (1, 2):
                pubs[r][1].publish(sighting(r, bad_t, ids[0], math.nan, 0.0))
                pubs[r][1].publish(sighting(r, bad_t, ids[0], -1.0, 0.0))
                pubs[r][1].publish(sighting(r, bad_t, 0, 2.0, 0.0))
                pubs[r][0].publish(odom(bad_t, math.nan, 0.0))
                ex.spin_once(timeout_sec=0.01)
            for _ in range(1, 20):
                for r in (1, 2):
                    pubs[r][0].publish(odom(sim["t"], 0.0, 0.0))
                ex.spin_once(timeout_sec=0.02)

            def counted() -> bool:
                d1 = diag.get("robot1", {})
                d2 = diag.get("robot2", {})
                keys = (
                    "rejected_landmark_non_finite",
                    "rejected_sighting_bad_range",
                    "rejected_landmark_no_id",
                    "rejected_odom_non_finite",
                )
                return all(int(d.get(k, "0")) >= 1 for d in (d1, d2) for k in keys)

            assert procs.spin_until(node, counted, 10.0, ex), diag
            assert diag["robot1"]["mode"] == "map" and diag["robot2"]["mode"] == "slam"
            assert diag["robot1"]["initialized"] == "true"
            assert int(diag["robot1"]["landmarks_seen"]) >= 4
            n_before = len(poses[1])
            assert procs.spin_until(node, lambda: len(poses[1]) > n_before + 3, 5.0, ex)
            last = poses[1][-1]
            assert math.isfinite(last.pose.pose.position.x)
            assert n1.alive and n2.alive
            ex.remove_node(node)
            ex.shutdown()
            node.destroy_node()
        codes = group.stop_all()
    assert all(c == 0 for c in codes.values()), codes
