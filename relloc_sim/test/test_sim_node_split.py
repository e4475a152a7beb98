"""sim_node split over several instances: ``robots`` and ``start_wall_time``.

Two sim_node processes run the same scenario and seed, one publishing robot
1 only and one robots 1 and 2, sharing a system-clock start time. The test
checks that each publishes only its robots' topics, that both stamp the same
instants (``start_wall_time + t``) with identical truth (one deterministic
world), that they run at real time against the system clock, and that bad
combinations are refused.
"""

from __future__ import annotations

import collections
import time
from typing import Any

import pytest

from relloc_sim.procs import ProcessGroup, ros_context, spin_until, wait_for

DOMAIN = 180  # 180..189: multi-host / split-simulation tests


def _stamp(m: Any) -> float:
    return float(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)


def test_two_instances_share_one_world_and_time_base() -> None:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile

    start = round(time.time() + 6.0, 3)
    common = {
        "scenario": "demo_3robots",
        "seed": 5,
        "duration": 3.0,
        "start_wall_time": start,
        "publish_clock": False,
        "linger_s": 1.0,
    }
    with ProcessGroup(domain_id=DOMAIN) as group, ros_context(DOMAIN) as ctx:
        node = rclpy.create_node("sim_split_probe", context=ctx)
        got: dict[str, list[tuple[float, Any]]] = collections.defaultdict(list)
        for topic in ("/truth/robot1", "/truth/robot2", "/robot1/odom", "/robot2/odom"):
            node.create_subscription(
                Odometry,
                topic,
                lambda m, topic=topic: got[topic].append((time.time(), m)),
                QoSProfile(depth=1000),
            )
        a = group.start("relloc_sim", "sim_node", params={**common, "robots": [1]}, name="sim_a")
        b = group.start("relloc_sim", "sim_node", params={**common, "robots": [1, 2]}, name="sim_b")

        def graph_ready() -> bool:
            pubs = {
                t: len(node.get_publishers_info_by_topic(t))
                for t in ("/truth/robot1", "/truth/robot2", "/robot3/odom", "/truth/robot3")
            }
            return pubs == {
                "/truth/robot1": 2,
                "/truth/robot2": 1,
                "/robot3/odom": 0,
                "/truth/robot3": 0,
            }

        # two processes starting on a loaded 2-core machine (load 15-20) can take > 6 s
        assert spin_until(node, graph_ready, timeout=20.0), node.get_topic_names_and_types()
        assert spin_until(node, lambda: not a.alive and not b.alive, timeout=20.0), (
            a.output() + b.output()
        )
        spin_until(node, lambda: False, timeout=0.3)
        node.destroy_node()
    assert a.returncode == 0 and b.returncode == 0, a.output() + b.output()
    # nothing of robot 3, nothing published before the shared start
    truth1 = got["/truth/robot1"]
    assert len(truth1) > 200, len(truth1)  # 50 Hz x 3 s from each of the two instances
    stamps = [_stamp(m) for _, m in truth1]
    assert min(stamps) >= start - 1e-6 and max(stamps) <= start + 3.0 + 1e-6
    # real time against the system clock: received shortly after its stamp, never before
    lags = [rx - _stamp(m) for rx, m in truth1]
    assert min(lags) > -0.01 and sorted(lags)[len(lags) // 2] < 0.1, (min(lags), max(lags))
    # both instances stamp the same instants with the same truth: one world
    by_stamp: dict[float, list[tuple[float, float, float]]] = collections.defaultdict(list)
    for _, m in truth1:
        p = m.pose.pose.position
        by_stamp[round(_stamp(m), 6)].append((p.x, p.y, p.z))
    pairs = [v for v in by_stamp.values() if len(v) == 2]
    assert len(pairs) > 0.8 * len(by_stamp), (len(pairs), len(by_stamp))
    assert all(v[0] == pytest.approx(v[1], abs=1e-12) for v in pairs)
    # robot 2's topics come from instance b only (one copy per stamp)
    per2 = collections.Counter(round(_stamp(m), 6) for _, m in got["/truth/robot2"])
    assert per2 and max(per2.values()) == 1
    odom1 = collections.Counter(round(_stamp(m), 6) for _, m in got["/robot1/odom"])
    assert odom1 and max(odom1.values()) == 2  # robot 1's sensors from both
    assert got["/robot2/odom"]


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"robots": [7]}, "parameter robots: [7] not in the scenario"),
        (
            {"start_wall_time": 1.0e9, "rate_factor": 2.0},
            "start_wall_time needs rate_factor 1 and stamp_offset 0",
        ),
    ],
)
def test_split_parameters_are_validated(params: dict[str, Any], message: str) -> None:
    with ProcessGroup(domain_id=DOMAIN + 1) as group:
        proc = group.start("relloc_sim", "sim_node", params=params)
        assert wait_for(lambda: not proc.alive, timeout=20.0), proc.output()
        time.sleep(0.1)
        assert proc.returncode == 2 and message in proc.output(), proc.output()
