"""Feeder for the multi-process fuser test: simulated odometry and range/bearing per robot.

Runs in its own process (started by the test with relloc_sim.procs). Robots
move on circles (radius, speed and phase per robot, deterministic in wall
time since start); every robot publishes, in namespace /robotN:

* ``odom`` (nav_msgs/Odometry, body twist with noise σ_v, σ_ω) at 20 Hz,
* ``relloc/range_bearing`` (relloc_msgs/RangeBearing, σ_r, σ_α) of every other
  robot at 10 Hz,
* ``truth`` (nav_msgs/Odometry, world pose, for the test's checks) at 10 Hz.

Usage: python fuser_feeder.py N [seed]
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node

from relloc_msgs.msg import RangeBearing

SIG_V, SIG_W, SIG_R, SIG_A = 0.01, 0.001, 0.01, 0.002


class Feeder(Node):
    def __init__(self, n: int, seed: int) -> None:
        super().__init__("fuser_feeder")
        self.n = n
        self.rng = np.random.default_rng(seed)
        self.t0 = self.get_clock().now().nanoseconds * 1e-9
        self.odom = {}
        self.rb = {}
        self.truth = {}
        for r in range(1, n + 1):
            self.odom[r] = self.create_publisher(Odometry, f"/robot{r}/odom", 10)
            self.rb[r] = self.create_publisher(RangeBearing, f"/robot{r}/relloc/range_bearing", 50)
            self.truth[r] = self.create_publisher(Odometry, f"/robot{r}/truth", 10)
        self.k = 0
        self.create_timer(0.05, self._tick)

    def state(self, r: int, t: float) -> tuple[np.ndarray, float, float]:
        """World (x, y, θ), forward speed, turn rate of robot r at time t [s]."""
        c = 2.5 * np.array([math.cos(2 * math.pi * r / self.n), math.sin(2 * math.pi * r / self.n)])
        rad, w = 1.0 + 0.2 * r, 0.15 + 0.03 * r
        ph = w * t + r
        x = c + rad * np.array([math.cos(ph), math.sin(ph)])
        return np.array([x[0], x[1], ph + math.pi / 2]), rad * w, w

    def _tick(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9 - self.t0
        stamp = now.to_msg()
        self.k += 1
        states = {r: self.state(r, t) for r in range(1, self.n + 1)}
        for r, (g, v, w) in states.items():
            o = Odometry()
            o.header.stamp = stamp
            o.header.frame_id = f"robot{r}/odom"
            o.child_frame_id = f"robot{r}/base_link"
            o.twist.twist.linear.x = v + float(self.rng.normal(0, SIG_V))
            o.twist.twist.linear.y = float(self.rng.normal(0, SIG_V))
            o.twist.twist.angular.z = w + float(self.rng.normal(0, SIG_W))
            cov = np.zeros(36)
            cov[0] = cov[7] = cov[14] = SIG_V**2
            cov[35] = SIG_W**2
            o.twist.covariance = cov
            self.odom[r].publish(o)
            if self.k % 2 == 0:
                tr = Odometry()
                tr.header.stamp = stamp
                tr.header.frame_id = "world"
                tr.pose.pose.position.x, tr.pose.pose.position.y = float(g[0]), float(g[1])
                tr.pose.pose.orientation.z = math.sin(0.5 * g[2])
                tr.pose.pose.orientation.w = math.cos(0.5 * g[2])
                self.truth[r].publish(tr)
        if self.k % 2:
            return
        for r, (g, _, _) in states.items():
            for j, (gj, _, _) in states.items():
                if j == r:
                    continue
                d = gj[:2] - g[:2]
                c, s = math.cos(g[2]), math.sin(g[2])
                p = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
                m = RangeBearing()
                m.header.stamp = stamp
                m.header.frame_id = f"robot{r}/base_stabilized"
                m.observer_id, m.target_id = r, j
                m.range = float(np.linalg.norm(p) + self.rng.normal(0, SIG_R))
                m.azimuth = float(math.atan2(p[1], p[0]) + self.rng.normal(0, SIG_A))
                m.elevation = float(self.rng.normal(0, SIG_A))
                m.range_variance = SIG_R**2
                m.azimuth_variance = m.elevation_variance = SIG_A**2
                self.rb[r].publish(m)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    rclpy.init()
    node = Feeder(n, seed)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
