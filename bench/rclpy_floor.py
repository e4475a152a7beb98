"""rclpy's own cost per message: the floor under attitude_node's CPU per IMU message.

    python bench/rclpy_floor.py [--rate 1000] [--seconds 10] [--domain-id 194]

Two processes: this one publishes ``sensor_msgs/Imu`` at ``--rate`` Hz (best effort,
as bench/attitude_node_load.py does); a child runs one rclpy node whose subscription
callback does nothing (``empty``) or republishes the message (``publish``), spun by a
``SingleThreadedExecutor`` (what ``rclpy.spin`` in relloc's nodes runs) or by rclpy's
``experimental.EventsExecutor``. Measured in
the child over the last ``--seconds``: process CPU time per message received.
attitude_node cannot cost less than this per IMU message.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

from common import fmt, table, write_result

CHILD = r"""
import json, sys, time, rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
mode, seconds, executor = sys.argv[1], float(sys.argv[2]), sys.argv[3]
rclpy.init()
node = rclpy.create_node("rclpy_floor")
pub = node.create_publisher(Imu, "/floor/out", 10)
count = [0]
def cb(m):
    count[0] += 1
    if mode == "publish":
        pub.publish(m)
node.create_subscription(Imu, "/floor/imu", cb, qos_profile_sensor_data)
if executor == "events":
    from rclpy.experimental.events_executor import EventsExecutor
    ex = EventsExecutor()
else:
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor()
ex.add_node(node)
while count[0] == 0:
    ex.spin_once(timeout_sec=0.1)
t_end = time.monotonic() + 2.0 + seconds
while time.monotonic() < t_end - seconds:
    ex.spin_once(timeout_sec=0.01)
c0, k0, w0 = time.process_time(), count[0], time.monotonic()
while time.monotonic() < t_end:
    ex.spin_once(timeout_sec=0.01)
n = count[0] - k0
print(json.dumps({"mode": mode, "executor": executor, "messages": n,
                  "wall_s": time.monotonic() - w0,
                  "cpu_per_message_us": (time.process_time() - c0) / max(n, 1) * 1e6}))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--domain-id", type=int, default=194)
    ap.add_argument("--quick", action="store_true", help="5 s window")
    ap.add_argument("--seed", type=int, default=0, help="recorded only (no randomness)")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    seconds = 5.0 if a.quick else a.seconds
    import os

    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    env = dict(os.environ, ROS_DOMAIN_ID=str(a.domain_id))
    rows: list[dict[str, Any]] = []
    for executor, mode in (
        ("single", "empty"),
        ("single", "publish"),
        ("events", "empty"),
        ("events", "publish"),
    ):
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, mode, str(seconds), executor],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        rclpy.init(domain_id=a.domain_id)
        node = rclpy.create_node("rclpy_floor_feeder")
        pub = node.create_publisher(Imu, "/floor/imu", qos_profile_sensor_data)
        msg = Imu()
        msg.linear_acceleration.z = 9.81
        t0 = time.time()
        k = 0
        while child.poll() is None and time.time() - t0 < seconds + 60.0:
            now = time.time() - t0
            while k / a.rate <= now:
                st = t0 + k / a.rate
                msg.header.stamp = Time(sec=int(st), nanosec=int((st % 1.0) * 1e9))
                pub.publish(msg)
                k += 1
            time.sleep(0.0005)
        out, _ = child.communicate(timeout=30.0)
        node.destroy_node()
        rclpy.shutdown()
        r = json.loads(out.strip().splitlines()[-1])
        r["messages_per_s"] = r["messages"] / r["wall_s"]
        r["published_per_s"] = k / (time.time() - t0)
        rows.append(r)
    md = "\n".join(
        [
            "# rclpy's own CPU per message (the floor under attitude_node)",
            "",
            table(
                [
                    "executor",
                    "callback",
                    "published [msg/s]",
                    "received [msg/s]",
                    "CPU per message [µs]",
                ],
                [
                    [
                        r.get("executor", "single"),
                        r["mode"],
                        fmt(r["published_per_s"], 0),
                        fmt(r["messages_per_s"], 0),
                        fmt(r["cpu_per_message_us"], 1),
                    ]
                    for r in rows
                ],
            ),
            "",
            "One rclpy node, sensor_msgs/Imu, best-effort QoS; executor ``single`` ="
            " SingleThreadedExecutor.spin_once per message (what rclpy.spin runs), ``events`` ="
            " rclpy.experimental.EventsExecutor (C++ event queue, no wait-set rebuild per"
            " message).",
        ]
    )
    write_result("rclpy_floor", {"rows": rows}, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
