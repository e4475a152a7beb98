"""sim_node as a real process: topics, types, /clock, diagnostics, clean exit."""

from __future__ import annotations

import collections
import os
import time
from pathlib import Path
from typing import Any

import pytest

from relloc_sim.procs import ProcessGroup, ros_context, spin_until, wait_for

# 30..49 is ours; spread over it by pid so parallel test runs rarely share a domain
DOMAIN = 30 + os.getpid() % 18

EXPECTED_TYPES = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/robot1/relloc/range_bearing": "relloc_msgs/msg/RangeBearing",
    "/robot3/relloc/range_bearing": "relloc_msgs/msg/RangeBearing",
    "/robot1/imu/data_raw": "sensor_msgs/msg/Imu",
    "/robot3/imu/mag": "sensor_msgs/msg/MagneticField",
    "/robot2/odom": "nav_msgs/msg/Odometry",
    "/truth/robot2": "nav_msgs/msg/Odometry",
    "/truth/robot1/relative_poses": "relloc_msgs/msg/RelativePoseArray",
}


def test_sim_node_publishes_expected_topics_and_exits_cleanly() -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock

    from relloc_msgs.msg import RangeBearing

    with ProcessGroup(domain_id=DOMAIN) as group:
        proc = group.start(
            "relloc_sim",
            "sim_node",
            params={
                "scenario": "demo_3robots",
                "seed": 3,
                "rate_factor": 4.0,
                "duration": 8.0,
                "start_delay_s": 3.0,  # discovery before sim time starts
                "linger_s": 1.0,
            },
        )
        with ros_context(DOMAIN) as ctx:
            node = rclpy.create_node("sim_node_probe", context=ctx)
            got: dict[str, list[Any]] = collections.defaultdict(list)

            def keep(topic: str) -> Any:
                return lambda m: got[topic].append(m)

            node.create_subscription(Clock, "/clock", keep("/clock"), 100)
            node.create_subscription(
                RangeBearing, "/robot1/relloc/range_bearing", keep("rb"), qos_profile_sensor_data
            )
            node.create_subscription(Odometry, "/truth/robot2", keep("truth"), 100)
            node.create_subscription(DiagnosticArray, "/diagnostics", keep("diag"), 10)

            def topics_ok() -> bool:
                have = dict(node.get_topic_names_and_types())
                return all(t in have and typ in have[t] for t, typ in EXPECTED_TYPES.items())

            assert spin_until(node, topics_ok, timeout=20.0), dict(node.get_topic_names_and_types())
            assert spin_until(node, lambda: not proc.alive, timeout=30.0), proc.output()
            # drain what is still queued
            spin_until(node, lambda: False, timeout=0.3)
            node.destroy_node()
        assert proc.returncode == 0, proc.output()

    clocks = [c.clock.sec + c.clock.nanosec * 1e-9 for c in got["/clock"]]
    assert clocks and clocks == sorted(clocks) and clocks[-1] == pytest.approx(8.0)
    rb = got["rb"]
    assert len(rb) > 10, len(rb)  # ~48 expected; best effort may drop a few under load
    assert all(m.observer_id == 1 and m.header.frame_id == "robot1/base_link" for m in rb)
    assert {m.target_id for m in rb} <= {2, 3} and all(m.range > 0 for m in rb)
    assert all(m.range_variance == pytest.approx(1e-4) for m in rb)
    truth = got["truth"]
    assert truth and all(m.header.frame_id == "world" for m in truth)
    statuses = [s for a in got["diag"] for s in a.status]
    assert any(s.name == "relloc_sim: sim_node" for s in statuses)
    out = proc.output()
    # quiet: the start and done lines and a progress line per 5 s of sim time (or 10 s
    # of wall time), which the demo reads to tell a slowed simulator from a stalled one
    lines = [ln for ln in out.splitlines() if "[sim_node]" in ln]
    assert "done" in out and sum("progress:" not in ln for ln in lines) <= 3, out
    from relloc_sim.demo import simulated_time

    assert 5.0 <= simulated_time(out) <= 8.0, out


def test_sim_node_rejects_a_bad_scenario(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nrobots:\n  - {id: 1, type: ugv, trajectory: {type: circle, radius: -1,"
        " speed: 1}}\n"
    )
    with ProcessGroup(domain_id=DOMAIN + 1) as group:
        proc = group.start("relloc_sim", "sim_node", params={"scenario": str(bad)})
        assert wait_for(lambda: not proc.alive, timeout=20.0)
        time.sleep(0.1)
        assert proc.returncode == 2
        assert "robots[0].trajectory.radius: must be > 0" in proc.output()


def test_sim_node_accepts_integer_valued_float_parameters() -> None:
    """``rate_factor:=0 duration:=2`` (integers on the command line) work; bad ranges fail."""
    with ProcessGroup(domain_id=DOMAIN + 2) as group:
        ok = group.start(
            "relloc_sim",
            "sim_node",
            params={
                "rate_factor": 0,
                "duration": 2,
                "linger_s": 0,
                "scenario": "thesis_4_4_1_case1",
            },
        )
        bad = group.start("relloc_sim", "sim_node", params={"rate_factor": -1})
        assert wait_for(lambda: not ok.alive and not bad.alive, timeout=30.0)
        assert ok.returncode == 0 and "done" in ok.output(), ok.output()
        assert bad.returncode == 2 and "rate_factor: -1 is outside" in bad.output()


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_sim_node_stops_cleanly_on_signal(sig: str) -> None:
    import signal

    with ProcessGroup(domain_id=DOMAIN + 3) as group:
        proc = group.start("relloc_sim", "sim_node", params={"duration": 1000.0})
        assert wait_for(lambda: "rate_factor" in proc.output(), timeout=20.0), proc.output()
        proc.send_signal(getattr(signal, sig))
        assert wait_for(lambda: not proc.alive, timeout=10.0), proc.output()
        assert proc.returncode == 0, proc.output()
        assert "Traceback" not in proc.output()
