"""selfloc_node: landmark self-localization of one robot, the SLAM input of thesis §6.2.1.

Thin ROS glue around :mod:`relloc_fuser.selfloc.ekf`: a known-map EKF when
the parameter ``landmark_ids`` is non-empty, EKF SLAM otherwise.

Subscribes (namespace /robotN):
  odom              nav_msgs/Odometry        own forward velocity twist.linear.x [m/s]
                                             and yaw rate twist.angular.z [rad/s] (best effort)
  relloc/landmarks  relloc_msgs/RangeBearing range [m] / azimuth [rad] to landmark
                                             target_id (best effort)
Publishes:
  relloc/self_pose  nav_msgs/Odometry        pose of robotN/base_link in the navigation
                                             frame (``map`` for the known map, robotN/odom
                                             for SLAM) with covariance (row-major 6x6 over
                                             x, y, z, roll, pitch, yaw; z/roll/pitch are
                                             not estimated: variance 1e-6); twist = the
                                             odometry corrected by the estimated scale.
                                             This is fuser_node's ``relloc/self_pose`` input.
  /diagnostics      diagnostic_msgs/DiagnosticArray at 1 Hz: mode, initialized,
                                             landmarks seen, sightings fused, rejected
                                             sightings and messages by reason.

Time runs on message stamps. Malformed input (NaN, non-positive range,
target id 0, stamps going backwards) is rejected and counted, never applied;
a stamp jump back by more than 2 s (a bag loop) restarts the filter.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange
from rclpy.node import Node

from relloc_filters.rosinputs import STREAM_RATE_HZ, InputStreams
from relloc_filters.rosutil import (
    callback_guard,
    declare_read_only,
    guarded,
    publish_diagnostics,
    publish_finite,
    spin,
)
from relloc_filters.validation import RateLimiter, Rejected, StampGuard
from relloc_fuser.core.guard import all_finite, check_stamp
from relloc_fuser.latency import LatencyQueue
from relloc_fuser.msg_conv import sec_to_stamp, stamp_to_sec
from relloc_fuser.selfloc.ekf import FUSED, EkfSlam, LandmarkEKF, SelfLocParams
from relloc_msgs.msg import RangeBearing

_POS = FloatingPointRange(from_value=1e-12, to_value=1e6, step=0.0)
_NONNEG = FloatingPointRange(from_value=0.0, to_value=1e6, step=0.0)
_PROB = FloatingPointRange(from_value=0.5, to_value=0.999999, step=0.0)
_ID = IntegerRange(from_value=1, to_value=65535, step=1)
_RATE = FloatingPointRange(from_value=0.1, to_value=200.0, step=0.0)
_RATE_IN = FloatingPointRange(from_value=1.0, to_value=1e5, step=0.0)

#: (name, default, description, range); all read-only (the filter is built once)
_PARAMETERS: list[tuple[str, Any, str, Any]] = [
    ("robot_id", 1, "id N of this robot (namespace /robotN)", _ID),
    ("landmark_ids", [0], "known map: landmark ids; [0] or [] = unknown map (EKF SLAM)", None),
    ("landmark_x", [0.0], "known map: landmark x [m] in map, same order as landmark_ids", None),
    ("landmark_y", [0.0], "known map: landmark y [m] in map", None),
    ("landmark_std", [0.0], "known map: survey standard deviation [m] per landmark", None),
    ("map_frame", "map", "frame of the known map", None),
    ("q_v", 1e-6, "odometry forward-velocity noise PSD at rest [m^2/s]", _POS),
    ("q_omega", 2.4e-4, "odometry yaw-rate noise PSD at rest [rad^2/s]", _POS),
    ("q_v_per_m", 6.4e-3, "growth of the q_v PSD with |v| [m^2/m]: q_v + k |v|", _NONNEG),
    ("q_omega_per_rad", 7.1e-3, "growth of the q_omega PSD with |omega| [rad^2/rad]", _NONNEG),
    ("sigma_range", 0.00053, "range noise sigma_0 [m] (sigma_r^2 = s0^2 + (k r)^2)", _POS),
    ("range_sigma_per_m", 0.078, "range noise growth k [m/m]", _NONNEG),
    ("sigma_bearing", 0.031, "bearing noise [rad]", _POS),
    (
        "range_bias",
        [0.034, -0.0034, -0.46],
        "camera range bias over the measured bearing a: r_meas = r (1 + c0 + c1 a + c2 a^2); "
        "[c0, c1 [1/rad], c2 [1/rad^2]], divided out of every range ([0, 0, 0]: none)",
        None,
    ),
    ("gate_probability", 0.999, "P_G of the chi^2_2 gate against misread identities", _PROB),
    ("odom_latency", 0.2, "[s] odometry describes the motion this much later", _NONNEG),
    ("scale_prior_std", 0.2, "prior sigma of the odometry scale errors", _NONNEG),
    ("publish_rate", 20.0, "[Hz] relloc/self_pose", _RATE),
    ("max_input_rate", 500.0, "[Hz] most messages per second taken per input topic", _RATE_IN),
    (
        "max_input_future",
        0.1,
        "inputs stamped more than this [s] ahead of the node clock are rejected",
        _NONNEG,
    ),
    (
        "max_input_age",
        60.0,
        "inputs stamped more than this [s] behind the node clock are rejected",
        _NONNEG,
    ),
    ("seed", 0, "seed of the initial RANSAC", None),
]


class SelfLocNode(Node):
    """Self-localization of one robot; all estimation happens in relloc_fuser.selfloc."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("selfloc_node", **kwargs)
        declare_read_only(self, _PARAMETERS)
        g = self.get_parameter
        self.robot_id = int(g("robot_id").value)
        params = SelfLocParams(
            q_v=float(g("q_v").value),
            q_omega=float(g("q_omega").value),
            q_v_per_m=float(g("q_v_per_m").value),
            q_omega_per_rad=float(g("q_omega_per_rad").value),
            sigma_range=float(g("sigma_range").value),
            range_sigma_per_m=float(g("range_sigma_per_m").value),
            sigma_bearing=float(g("sigma_bearing").value),
            range_bias=tuple(float(v) for v in g("range_bias").value),  # type: ignore[arg-type]
            gate_probability=float(g("gate_probability").value),
            scale_prior_std=float(g("scale_prior_std").value),
            seed=int(g("seed").value),
        )
        self.latency = float(g("odom_latency").value)
        self.odom_queue: LatencyQueue[tuple[float, float]] = LatencyQueue(self.latency)
        ids = [int(v) for v in g("landmark_ids").value]
        xs = [float(v) for v in g("landmark_x").value]
        ys = [float(v) for v in g("landmark_y").value]
        ss = [float(v) for v in g("landmark_std").value]
        known = [i for i in ids if i != 0]
        if known:
            if not (len(ids) == len(xs) == len(ys)) or len(ss) not in (1, len(ids)):
                raise ValueError("landmark_ids, landmark_x, landmark_y (and landmark_std) differ")
            if len(ss) == 1:
                ss = ss * len(ids)
            lm = {i: (x, y, s, s) for i, x, y, s in zip(ids, xs, ys, ss, strict=True)}
            self.mode = "map"
            self.frame = str(g("map_frame").value)
        else:
            lm = {}
            self.mode = "slam"
            self.frame = f"robot{self.robot_id}/odom"
        self.landmark_map = lm
        self.params = params
        self.filter: LandmarkEKF | EkfSlam = self._new_filter()
        self.child = f"robot{self.robot_id}/base_link"
        self.rejected: Counter = Counter()
        self.max_input_future = float(g("max_input_future").value)
        self.max_input_age = float(g("max_input_age").value)
        # a jump back must be confirmed by 3 consecutive stamps: one old stamp never resets
        self.guard_odom = StampGuard(reset_backwards=2.0, reset_confirm=3)
        self.guard_lm = StampGuard(reset_backwards=2.0, allow_out_of_order=True, reset_confirm=3)
        self.n_published = 0
        rate = float(g("max_input_rate").value)
        #: per-topic rate limits (monotonic clock); excess is counted as rate_exceeded
        self._limits = {k: RateLimiter(rate, burst=max(5.0, 0.2 * rate)) for k in ("odom", "lm")}
        self.n_resets = 0
        self._last_twist = (0.0, 0.0)

        #: monitored inputs, queues of rate × MAX_STALL_S, waiting messages in stamp order
        self.inputs = InputStreams(self)
        hz = STREAM_RATE_HZ
        self.inputs.subscribe(Odometry, "odom", self._on_odom, rate_hz=hz["odom"])
        self.inputs.subscribe(
            RangeBearing, "relloc/landmarks", self._on_landmark, rate_hz=hz["landmarks"]
        )
        self.pose_pub = self.create_publisher(Odometry, "relloc/self_pose", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0 / float(g("publish_rate").value), self._publish)
        self.create_timer(1.0, self._diagnostics)

    def _new_filter(self) -> LandmarkEKF | EkfSlam:
        if self.mode == "map":
            return LandmarkEKF(self.landmark_map, self.params)
        return EkfSlam(self.params)

    def _reset(self) -> None:
        self.filter = self._new_filter()
        self.odom_queue.clear()
        self.n_resets += 1

    def _stamp_ok(self, stamp: Any, what: str) -> bool:
        """Input stamp judged against the node clock (:func:`.core.guard.check_stamp`)."""
        now = self.get_clock().now().nanoseconds * 1e-9
        reason = check_stamp(
            stamp.sec, stamp.nanosec, now, self.max_input_future, self.max_input_age
        )
        if reason is not None:
            self.rejected[f"{what}_{reason}"] += 1
            return False
        return True

    def _release_odometry(self, now: float) -> None:
        """Apply the odometry samples whose motion time (stamp + latency) has come."""
        for tm, (v, w) in self.odom_queue.release(now):
            if not self.filter.odometry(tm, v, w):
                self.rejected["odom_stale"] += 1
                continue
            self._last_twist = (v, w)

    # -- inputs ---------------------------------------------------------------
    @guarded("odom")
    def _on_odom(self, msg: Odometry) -> None:
        self._limits["odom"].check(time.monotonic())
        if not self._stamp_ok(msg.header.stamp, "odom"):
            return
        t = stamp_to_sec(msg.header.stamp)
        v, w = float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z)
        if not (math.isfinite(t) and math.isfinite(v) and math.isfinite(w)):
            self.rejected["odom_non_finite"] += 1
            return
        try:
            if self.guard_odom.check(t) == "reset":
                self._reset()
        except Rejected as exc:
            self.rejected[f"odom_{exc.reason}"] += 1
            return
        # a sample describes the motion ``latency`` later (calibrated): applied when the
        # data time gets there, so sightings stamped in between are not stale (the
        # first one at once: it starts the filter's time). Checked on arrival.
        reason = self.filter.odometry_reason(v, w)
        if reason is not None:
            self.filter.rejected[reason] += 1
            return
        self.odom_queue.push(t, (v, w))
        self._release_odometry(t if self.filter.t is not None else t + self.latency)

    @guarded("landmarks")
    def _on_landmark(self, m: RangeBearing) -> None:
        self._limits["lm"].check(time.monotonic())
        if not self._stamp_ok(m.header.stamp, "landmark"):
            return
        t = stamp_to_sec(m.header.stamp)
        if m.observer_id not in (0, self.robot_id):
            self.rejected["landmark_foreign_observer"] += 1
            return
        if m.target_id == RangeBearing.ID_UNKNOWN:
            self.rejected["landmark_no_id"] += 1
            return
        if not all(math.isfinite(v) for v in (t, m.range, m.azimuth)):
            self.rejected["landmark_non_finite"] += 1
            return
        try:
            if self.guard_lm.check(t) == "reset":
                self._reset()
        except Rejected as exc:
            self.rejected[f"landmark_{exc.reason}"] += 1
            return
        self._release_odometry(t)
        out = self.filter.sighting(t, int(m.target_id), float(m.range), float(m.azimuth))
        if out.status != FUSED and out.reason:
            self.rejected[f"sighting_{out.reason}"] += 1

    # -- outputs --------------------------------------------------------------
    @guarded("publish")
    def _publish(self) -> None:
        f = self.filter
        if f.t is None or not f.initialized:
            return
        if not all_finite(f.x, f.P):
            # last resort (inputs are bounded, so this should not happen): restart, never publish
            self.rejected["filter_non_finite"] += 1
            self._reset()
            return
        gpose, P = f.pose()
        msg = Odometry()
        msg.header.stamp = sec_to_stamp(f.t)
        msg.header.frame_id = self.frame
        msg.child_frame_id = self.child
        msg.pose.pose.position.x = float(gpose[0])
        msg.pose.pose.position.y = float(gpose[1])
        msg.pose.pose.orientation.z = math.sin(0.5 * gpose[2])
        msg.pose.pose.orientation.w = math.cos(0.5 * gpose[2])
        C = [0.0] * 36
        idx = (0, 1, 5)  # x, y, yaw rows of the 6x6 (x, y, z, roll, pitch, yaw)
        for a in range(3):
            for b in range(3):
                C[6 * idx[a] + idx[b]] = float(P[a, b])
        for k in (2, 3, 4):
            C[6 * k + k] = 1e-6
        msg.pose.covariance = C
        v, w = self._last_twist
        msg.twist.twist.linear.x = v * (1.0 + float(f.x[3]))
        msg.twist.twist.angular.z = w * (1.0 + float(f.x[4]))
        if publish_finite(self, self.pose_pub, msg, "self_pose"):
            self.n_published += 1

    @guarded("diagnostics")
    def _diagnostics(self) -> None:
        f = self.filter
        st = DiagnosticStatus()
        st.name = f"relloc_selfloc: robot{self.robot_id}"
        st.hardware_id = f"robot{self.robot_id}"
        rej = self.rejected + Counter({f"filter_{k}": v for k, v in f.rejected.items()})
        kv = [
            KeyValue(key="mode", value=self.mode),
            KeyValue(key="frame", value=self.frame),
            KeyValue(key="initialized", value=str(bool(f.initialized)).lower()),
            KeyValue(key="landmarks_seen", value=str(f.landmarks_seen())),
            KeyValue(key="sightings_fused", value=str(int(sum(f.accepted.values())))),
            KeyValue(key="poses_published", value=str(self.n_published)),
            KeyValue(key="resets", value=str(self.n_resets)),
        ]
        kv += [KeyValue(key=f"rejected_{k}", value=str(n)) for k, n in sorted(rej.items())]
        guard = callback_guard(self).diagnostic_values()
        kv += [KeyValue(key=k, value=v) for k, v in guard.items()]
        st.values = kv
        st.level = DiagnosticStatus.OK if f.initialized else DiagnosticStatus.WARN
        st.message = f"{self.mode}: " + ("localized" if f.initialized else "not localized yet")
        publish_diagnostics(self, self.diag_pub, st, self.inputs.status())


def main(args: list[str] | None = None) -> None:
    spin(SelfLocNode, args)


if __name__ == "__main__":
    main()
