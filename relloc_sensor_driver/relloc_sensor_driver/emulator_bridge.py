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
demo): it measures the true poses at the node-clock time it handles a sync,
interpolated between the ``/truth`` samples (position linearly, attitude by normalised
quaternion interpolation) or, past the newest one, extrapolated at its twist (the clock
runs up to a /truth period ahead of the newest sample: holding it put the measurement
up to 20 ms before its stamp). The array is the body frame, so a tilted MAV's array
tilts with it and ``sensor_node``'s ``base_link`` fixes are levelled downstream.
``sensor_node`` schedules its TDMA slots and stamps its measurements on the same clock.
So a simulator that runs slower than real time on a loaded machine (it slows its
``/clock`` rather than drop samples) gives the same measurements as one in real time,
up to the /clock delay between the two processes.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import deque
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from relloc_filters import validation
from relloc_filters.geometry import quat_wxyz_exp, quat_wxyz_multiply, quat_wxyz_rotate
from relloc_filters.rosutil import callback_guard, guarded, spin
from relloc_sensor_driver.core.calibration import (
    NodeCalibration,
    default_calibration_path,
    load_calibration_files,
)
from relloc_sensor_driver.core.emulator import Faults, Noise, PtyLink, build_emulator, pump

Vec3 = tuple[float, float, float]
Pose = tuple[Vec3, tuple[float, float, float, float]]
MAX_WORLD_COORDINATE = 1e6  # [m] a true position beyond this is rejected (implausible)
#: [s] of /truth kept per robot for the interpolation
TRUTH_HISTORY_S = 2.0
#: [s] longest extrapolation past the newest /truth sample (its twist, constant)
MAX_EXTRAPOLATION_S = 0.1


class TruthSample(NamedTuple):
    """One /truth message: stamp [s], world position [m], attitude (w, x, y, z) world ←
    body, body-frame linear velocity [m/s] and angular rate [rad/s] (the twist)."""

    t: float
    xyz: Vec3
    q_wxyz: tuple[float, float, float, float]
    v_body: Vec3
    w_body: Vec3


def extrapolate(s: TruthSample, dt: float) -> Pose:
    """The pose ``dt`` [s] after the sample at its constant twist: p + R(q) v dt and
    q ⊗ exp(ω dt) (first order in dt for the position; exact for a constant body rate)."""
    q = np.asarray(s.q_wxyz)
    xyz = np.asarray(s.xyz) + quat_wxyz_rotate(q, s.v_body) * dt
    w, x, y, z = quat_wxyz_multiply(q, quat_wxyz_exp(np.asarray(s.w_body) * dt))
    return (float(xyz[0]), float(xyz[1]), float(xyz[2])), (float(w), float(x), float(y), float(z))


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
        table_2_2 = Noise()
        sigma: dict[str, float] = {}
        for name, default, what in (
            ("sigma_range", table_2_2.sigma_r, "[m] range noise std of the emulated nodes"),
            ("sigma_azimuth", table_2_2.sigma_az, "[rad] IR azimuth noise std"),
            ("sigma_elevation", table_2_2.sigma_el, "[rad] IR elevation noise std"),
        ):
            self.declare_parameter(
                name,
                default,
                ParameterDescriptor(
                    description=f"{what} (default: thesis Table 2.2; the demo passes its "
                    "scenario's figures, with calibration files that report them)",
                    **ro,
                ),
            )
            sigma[name] = validation.finite_scalar(
                self.get_parameter(name).value, name, strictly_positive=True
            )
        noise = replace(
            table_2_2,
            sigma_r=sigma["sigma_range"],
            sigma_az=sigma["sigma_azimuth"],
            sigma_el=sigma["sigma_elevation"],
        )
        self.node_ids = [int(n) for n in self.get_parameter("node_ids").value]
        if len(self.node_ids) < 2:
            raise ValueError("node_ids needs at least two robots")
        self.poses: dict[int, Pose] = {}
        #: per robot: the last TRUTH_HISTORY_S of /truth, in stamp order
        self.history: dict[int, deque[TruthSample]] = {}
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
            noise,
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
        v, w = msg.twist.twist.linear, msg.twist.twist.angular
        twist = (v.x, v.y, v.z, w.x, w.y, w.z)
        if not all(math.isfinite(c) for c in twist):
            twist = (0.0,) * 6  # a pose without a usable twist is held, not extrapolated
        t = float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)
        h = self.history.setdefault(rid, deque())
        if h and t <= h[-1].t:
            if t < h[-1].t - 1.0:  # time jumped back (simulator restart)
                h.clear()
            else:
                return
        h.append(TruthSample(t, pose[0], pose[1], twist[:3], twist[3:]))
        while h and h[0].t < t - TRUTH_HISTORY_S:
            h.popleft()

    def _now(self) -> float:
        return 1e-9 * float(self.get_clock().now().nanoseconds)

    def _geometry(self, t: float) -> dict[int, Pose]:
        """True poses at node-clock time ``t`` [s]: interpolated between the /truth
        samples around it; past the newest one (the node clock runs ahead of /truth by up
        to its period, 20 ms at the demo's 50 Hz) extrapolated at that sample's twist
        for at most MAX_EXTRAPOLATION_S; before the oldest, the oldest."""
        out: dict[int, Pose] = {}
        for rid, h in list(self.history.items()):
            samples = list(h)
            if not samples:
                continue
            k = bisect.bisect_left([s.t for s in samples], t)
            if k <= 0:
                out[rid] = (samples[0].xyz, samples[0].q_wxyz)
                continue
            if k >= len(samples):
                end = samples[-1]
                out[rid] = extrapolate(end, min(t - end.t, MAX_EXTRAPOLATION_S))
                continue
            s0, s1 = samples[k - 1], samples[k]
            a = (t - s0.t) / (s1.t - s0.t)
            x, y, z = (u + a * (v - u) for u, v in zip(s0.xyz, s1.xyz, strict=True))
            q0, q1 = s0.q_wxyz, s1.q_wxyz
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
