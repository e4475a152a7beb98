"""emulator_bridge: the byte-level node emulator driven by a simulator's ground truth.

For hardware-in-the-loop style runs without hardware (``scripts/demo.sh
--hardware-emulation``): this node subscribes to the true world poses the
simulator publishes (``/truth/robotN``, nav_msgs/Odometry), and runs the
sensor-node emulator (:mod:`relloc_sensor_driver.core.emulator`) on a
pseudo-terminal at ``link``; a real ``sensor_node`` opens that path as its
serial port, acts as TDMA coordinator and publishes what the emulated nodes
measured. The measurements therefore go through the wire protocol, the
parser and the calibrated models exactly as on the real system.

The emulator runs on the node clock (sim time under ``use_sim_time``, as in the
demo): it measures the true poses interpolated at the node-clock time it handles
a sync (position linearly, attitude by normalised quaternion interpolation, from the
``/truth`` stamps; the array is the body frame, so a tilted MAV's array tilts with it
and ``sensor_node``'s ``base_link`` fixes are levelled downstream), and ``sensor_node``
schedules its TDMA slots and stamps its measurements on the same clock. So a simulator
that runs slower than real time on a loaded machine (it slows its ``/clock`` rather
than drop samples) gives the same measurements as one in real time, up to the /clock
delay between the two processes.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import deque
from typing import Any

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from relloc_filters import validation
from relloc_filters.rosutil import callback_guard, guarded, spin
from relloc_sensor_driver.core.calibration import (
    NodeCalibration,
    default_calibration_path,
    load_calibration_files,
)
from relloc_sensor_driver.core.emulator import Faults, Noise, PtyLink, build_emulator, pump

Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]
MAX_WORLD_COORDINATE = 1e6  # [m] a true position beyond this is rejected (implausible)
#: [s] of /truth kept per robot for the interpolation
TRUTH_HISTORY_S = 2.0


class EmulatorBridge(Node):
    """Feeds the emulator's geometry callback from /truth topics; owns the pty."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("emulator_bridge", **kwargs)
        ro = {"read_only": True}
        self.declare_parameter(
            "node_ids", [1, 2, 3], ParameterDescriptor(description="Robot ids emulated.", **ro)
        )
        self.declare_parameter(
            "link",
            "/tmp/relloc/ttyRELLOC0",
            ParameterDescriptor(description="Path of the pty symlink sensor_node opens.", **ro),
        )
        self.declare_parameter(
            "truth_topic_format",
            "/truth/robot{id}",
            ParameterDescriptor(description="nav_msgs/Odometry world pose per robot.", **ro),
        )
        self.declare_parameter(
            "seed", 0, ParameterDescriptor(description="Seed of the measurement noise.", **ro)
        )
        self.declare_parameter(
            "calibration_files",
            [""],
            ParameterDescriptor(
                description="per-node calibration YAML files as 'id=path' (as sensor_node's: "
                "the emulated node's camera and arrays are the ones the driver inverts); "
                "others get the package's config/calibration_default.yaml",
                **ro,
            ),
        )
        self.node_ids = [int(n) for n in self.get_parameter("node_ids").value]
        if len(self.node_ids) < 2:
            raise ValueError("node_ids needs at least two robots")
        self.poses: dict[int, Pose] = {}
        #: per robot: (stamp [s], xyz, q_wxyz) of the last TRUTH_HISTORY_S of /truth
        self.history: dict[
            int, deque[tuple[float, tuple[float, float, float], tuple[float, float, float, float]]]
        ] = {}
        fmt = str(self.get_parameter("truth_topic_format").value)
        for rid in self.node_ids:
            self.create_subscription(Odometry, fmt.format(id=rid), self._truth_callback(rid), 10)
        default_path = default_calibration_path()
        cal = NodeCalibration.load(default_path) if default_path else NodeCalibration()
        own = load_calibration_files(
            [str(e) for e in self.get_parameter("calibration_files").value]
        )
        self.emu = build_emulator(
            self.node_ids,
            self._geometry,
            {n: own.get(n, cal) for n in self.node_ids},
            Noise(),
            Faults(),
            seed=int(self.get_parameter("seed").value),
        )
        self.link = PtyLink(str(self.get_parameter("link").value))
        self.get_logger().info(f"emulated nodes {self.node_ids} on {self.link.plug()}")
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run, name="emulator", daemon=True)
        self._worker.start()

    def _truth_callback(self, rid: int) -> Any:
        return lambda msg: self._on_truth(rid, msg)

    @guarded("truth")
    def _on_truth(self, rid: int, msg: Odometry) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        values = (p.x, p.y, p.z, q.w, q.x, q.y, q.z)
        if not all(math.isfinite(v) for v in values):
            return
        validation.bounded_array(values[:3], "truth position", MAX_WORLD_COORDINATE)
        n = math.sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z)
        if not n > 0.0:
            return
        pose = ((p.x, p.y, p.z), (q.w / n, q.x / n, q.y / n, q.z / n))
        self.poses[rid] = pose
        t = float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)
        h = self.history.setdefault(rid, deque())
        if h and t <= h[-1][0]:
            if t < h[-1][0] - 1.0:  # time jumped back (simulator restart)
                h.clear()
            else:
                return
        h.append((t, pose[0], pose[1]))
        while h and h[0][0] < t - TRUTH_HISTORY_S:
            h.popleft()

    def _now(self) -> float:
        return 1e-9 * float(self.get_clock().now().nanoseconds)

    def _geometry(self, t: float) -> dict[int, Pose]:
        """True poses at node-clock time ``t`` [s]: interpolated between the /truth
        samples around it (the newest one when ``t`` is past them)."""
        out: dict[int, Pose] = {}
        for rid, h in list(self.history.items()):
            samples = list(h)
            if not samples:
                continue
            k = bisect.bisect_left([s[0] for s in samples], t)
            if k <= 0 or k >= len(samples):
                _, xyz_end, yaw_end = samples[0 if k <= 0 else -1]
                out[rid] = (xyz_end, yaw_end)
                continue
            (t0, p0, q0), (t1, p1, q1) = samples[k - 1], samples[k]
            a = (t - t0) / (t1 - t0)
            x, y, z = (u + a * (v - u) for u, v in zip(p0, p1, strict=True))
            sign = 1.0 if sum(u * v for u, v in zip(q0, q1, strict=True)) >= 0.0 else -1.0
            qi = [u + a * (sign * v - u) for u, v in zip(q0, q1, strict=True)]
            nq = math.sqrt(sum(c * c for c in qi))
            out[rid] = ((x, y, z), (qi[0] / nq, qi[1] / nq, qi[2] / nq, qi[3] / nq))
        return out

    def _run(self) -> None:
        # measure only once every robot's pose is known
        while not self._stop.is_set() and len(self.poses) < len(self.node_ids):
            self._stop.wait(0.05)
        self.emu.t0 = 0.0  # geometry(t) gets the node-clock time itself
        while not self._stop.is_set():
            try:
                if not pump(self.emu, self.link, 0.01, self._now):
                    self._stop.wait(0.01)
            except Exception as exc:  # the worker must not die silently
                if not callback_guard(self).context_ok():
                    return
                callback_guard(self).reject(
                    "emulator_worker",
                    validation.Rejected(f"exception_{type(exc).__name__}", str(exc)),
                )
                self._stop.wait(0.01)
            self.emu.truth.clear()  # the emulator's own truth log is not needed here

    def close(self) -> None:
        self._stop.set()
        self._worker.join(timeout=2.0)
        self.link.close()


def main(args: Any = None) -> None:
    spin(EmulatorBridge, args, on_exit=EmulatorBridge.close)


if __name__ == "__main__":
    main()
