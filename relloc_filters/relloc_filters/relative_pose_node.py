"""relative_pose_node: relative pose of every neighbour from range/bearing fixes (thesis ch. 4).

In namespace ``/robotN``:

Subscribes (best-effort, REP 2003; :class:`relloc_filters.rosinputs.InputStreams`:
queues of rate × 2 s, messages waiting together applied in stamp order, lag and
losses per topic in the ``<node>: inputs`` diagnostics entry)
    ``relloc/range_bearing`` (relloc_msgs/RangeBearing) — polar fixes in the
    body frame; ``odom`` (nav_msgs/Odometry) — own body velocity and angular
    rate in ``twist``; ``imu/data`` (sensor_msgs/Imu) — own attitude for
    levelling (absent: assumed level, reported in diagnostics);
    ``relloc/target_odom/robot<id>`` (nav_msgs/Odometry) for every id in the
    ``target_odom_ids`` parameter — communicated target velocity in its own
    body frame (twist.linear [m/s], twist.angular [rad/s], covariance 0 =
    default), levelled with pose.orientation when that is a unit quaternion
    (an odometry pose in a gravity-aligned frame, REP 105; all zeros = the
    body is level); ``/tf_static`` — the sensor mounting ``robotN/relloc_sensor →
    robotN/base_link`` for fixes in the sensor frame (else the ``sensor_mount``
    parameter; fixes in other frames than sensor/base/stabilized are rejected).
    A neighbour's ``/robotM/odom`` is not reachable in general, so communicated
    velocities come in on this relay topic (a
    simulated team may remap it to ``/robotM/odom``); [0] = none. (A name
    token may not start with a digit, hence ``robot<id>``, not ``<id>``.)
    ``/relloc/tracks`` (relloc_msgs/TrackList, ``track_lists_topic``; "" = off) —
    the lists the team's fusers exchange (issue 14): the navigation track of
    each sender M ≠ N carries M's own body velocity and turn rate (rows 4-7,
    with their covariance), taken as M's communicated velocity, so a team that
    runs the fusers needs no target-odometry wiring. Both encodings (Track and
    CompactTrack) are read; the lists' signatures are not checked here (a
    velocity only shapes the heading estimate; the fuser verifies lists).
    Senders listed in ``target_odom_ids`` are skipped (their odometry already
    comes directly; the same information twice would be over-confident).

Per-target motion model: targets in ``holonomic_target_ids`` (MAVs) get no
v_iy = 0 pseudo-measurement and no forward-motion initialisation even with
``nonholonomic``; their relative heading is observable only with their
communicated velocity (Table 3.3: S1/S3), so list them in ``target_odom_ids``
too. [0] = none (every target a differential drive, the previous behaviour).
Publishes
    ``relloc/relative_poses`` (relloc_msgs/RelativePoseArray) at
    ``publish_rate`` (0: on update, from the executor callback whose batch of inputs
    accepted a fix, no timer wait) in ``robotN/base_stabilized``, stamped with the newest
    data time, one RelativePose per target (status from the observability
    monitor); beside it ``relloc/relative_poses/robot<M>/odom`` (nav_msgs/Odometry per
    target, child frame ``robotN/relloc_iekf/robotM``) and, with ``publish_tf``, ``/tf``
    ``robotN/base_stabilized → robotN/relloc_iekf/robotM``
    (:mod:`relloc_filters.node_frames`; names are parameters); ``/diagnostics`` at 1 Hz
    with the input/rejection counters
    (``rejected_<stream>_<reason>``, reasons of :mod:`relloc_filters.validation`),
    the attitude source (``imu/data``, or "assumed level" when none was received or
    the last is older than ``attitude_timeout``: WARN) and ``resets_time_jump``.

Levelling does not depend on which process ran first: fixes, own and target
odometry wait (:class:`relloc_filters.core.streams.WaitForStream`, at most
``attitude_timeout`` of data time) until ``imu/data`` (from attitude_node, another
process) has reached their stamp, so each is levelled with the attitude at its time;
while no ``imu/data`` is live they pass at once.

Stamps jumping back by more than ``reset_backwards`` (bag loop, simulator restart)
reset the tracker (logged). Unset (zero) and malformed stamps (nanosec ≥ 1e9) are
rejected. With ``check_stamps_against_clock`` (default on) stamps more than
``max_stamp_future`` ahead of or ``max_stamp_age`` behind the node clock are rejected,
and inputs while the clock reads 0 (sim time before /clock) as ``clock_unset``; set it
false to replay a bag without ``/clock`` (its stamps are of another time).

Every callback runs under :func:`relloc_filters.rosutil.guarded` (an unforeseen
exception rejects that message, counted ``rejected_<stream>_exception_<Type>``, logged
rate-limited; the node keeps running); each input topic has a rate budget
(``max_input_rate``, ``rejected_<stream>_rate_exceeded``); a target whose estimate is
not finite is left out of ``relloc/relative_poses`` and restarted
(``rejected_relative_poses_non_finite_output``). The tracker's tables are capped
(``max_targets``, ``max_pending``) and no prediction spans more than
``max_prediction_gap``.

All estimation is in :mod:`relloc_filters.core.relpose.tracker`; this file
only translates messages and parameters.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from relloc_filters import validation
from relloc_filters.core.relpose.tracker import (
    FILTER_TYPES,
    LIVE_FIELDS,
    RelPoseTracker,
    TrackerConfig,
)
from relloc_filters.core.streams import WaitForStream
from relloc_filters.geometry import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz
from relloc_filters.node_frames import (
    RELPOSE_NEIGHBOUR_FRAME,
    RELPOSE_NEIGHBOUR_ODOM,
    NeighbourOutputs,
    SensorMountFromTf,
    declare_frame_parameters,
)
from relloc_filters.rangebearing import SensorMount
from relloc_filters.rosinputs import STREAM_RATE_HZ, InputStreams, header_stamp
from relloc_filters.rosutil import (
    InputBudget,
    callback_guard,
    check_finite_message,
    guarded,
    publish_diagnostics,
    publish_finite,
    spin,
    stamp_of,
    stamp_reference,
)
from relloc_msgs.msg import RangeBearing, RelativePose, RelativePoseArray, TrackList

_D = ParameterType.PARAMETER_DOUBLE
_B = ParameterType.PARAMETER_BOOL
_S = ParameterType.PARAMETER_STRING
_DA = ParameterType.PARAMETER_DOUBLE_ARRAY
_IA = ParameterType.PARAMETER_INTEGER_ARRAY

# name: (type, description, (lo, hi) or None, read_only); defaults come from TrackerConfig
# (config/relative_pose_node.yaml repeats them, a test compares). The writable ones are
# TrackerConfig's LIVE_FIELDS, applied by RelativePoseNode._on_set_parameters.
_TRACKER_PARAMS: dict[str, tuple[int, str, tuple[float, float] | None, bool]] = {
    "filter_type": (
        _S,
        "iekf | ekf | ssiekf | se3 (thesis §4.3.2, §3.3.7, §4.3.3, App. A)",
        None,
        True,
    ),
    "process_noise": (
        _DA,
        "PSDs of (w_p x3 [m^2/s], w_theta [rad^2/s], w_v x3 [m^2/s^3], w_omega [rad^2/s^3])",
        None,
        True,
    ),
    "default_range_variance": (
        _D,
        "[m^2] used when a fix reports variance 0",
        (1e-12, 100.0),
        False,
    ),
    "default_azimuth_variance": (
        _D,
        "[rad^2] used when a fix reports variance 0",
        (1e-12, 10.0),
        False,
    ),
    "default_elevation_variance": (
        _D,
        "[rad^2] used when a fix reports variance 0",
        (1e-12, 10.0),
        False,
    ),
    "nonholonomic": (
        _B,
        "apply the pseudo-measurement v_iy = 0 (differential-drive targets, Table 3.3)",
        None,
        False,
    ),
    "nonholonomic_variance": (
        _D,
        "[m^2/s^2] variance of the v_iy = 0 pseudo-measurement",
        (1e-12, 10.0),
        False,
    ),
    "ground_height": (
        _D,
        "[m] height of the body origin above the ground of the robots in ground_ids",
        (-100.0, 100.0),
        True,
    ),
    "ground_height_variance": (_D, "[m^2] variance of ground_height", (0.0, 100.0), True),
    "altitude_variance": (
        _D,
        "[m^2] variance of an altitude (odometry pose z) whose covariance is 0",
        (1e-12, 100.0),
        True,
    ),
    "altitude_timeout": (
        _D,
        "[s] an altitude farther than this from a fix's time is not used",
        (0.0, 10.0),
        True,
    ),
    "initial_speed": (
        _D,
        "[m/s] prior forward speed of a new target (0 = unknown)",
        (-50.0, 50.0),
        False,
    ),
    "initial_speed_variance": (_D, "[m^2/s^2] prior variance of v_ix, v_iy", (1e-6, 1e4), False),
    "init_window": (
        _D,
        "[s] window of fixes giving a new target heading and speed (Lemma 3); 0 = thesis",
        (0.0, 30.0),
        True,
    ),
    "init_min_speed": (_D, "[m/s] below this the window gives no heading", (0.0, 50.0), False),
    "buffer_horizon": (
        _D,
        "[s] out-of-order events up to this age are replayed, older ones rejected",
        (0.0, 10.0),
        True,
    ),
    "lost_after": (_D, "[s] silence after which a target is reported LOST", (0.01, 1e4), False),
    "drop_after": (_D, "[s] silence after which a target's filter is dropped", (0.01, 1e5), False),
    "gate_chi2": (
        _D,
        "chi-square gate on position innovations (3 dof); 0 = off",
        (0.0, 1e6),
        False,
    ),
    "reinit_after_gated": (
        ParameterType.PARAMETER_INTEGER,
        "consecutive gated fixes after which a target's filter restarts; 0 = never",
        None,
        False,
    ),
    "converged_heading_std": (
        _D,
        "[rad] heading std below which a target counts as TRACKING",
        (1e-6, 10.0),
        False,
    ),
    "converged_position_std": (
        _D,
        "[m] position std below which a target counts as TRACKING",
        (1e-6, 1e3),
        False,
    ),
    "odom_timeout": (_D, "[s] own velocity counts as known if odom is younger", (0.0, 60.0), False),
    "attitude_timeout": (
        _D,
        "[s] imu/data older than this is not used: fixes levelled assuming level",
        (0.0, 600.0),
        False,
    ),
    "max_stamp_future": (_D, "[s] with check_stamps_against_clock", (1e-3, 1e6), True),
    "max_stamp_age": (_D, "[s] with check_stamps_against_clock", (1e-3, 1e6), True),
    "reset_backwards": (
        _D,
        "[s] stamps this far behind the last ones reset the tracker (bag loop)",
        (1e-3, 1e6),
        True,
    ),
    "target_velocity_timeout": (
        _D,
        "[s] target velocity counts as known if younger",
        (0.0, 600.0),
        False,
    ),
    "ssiekf_parameters": (
        _DA,
        "ssIEKF gain parameters a0..a4 (or a0..a7), from the tune CLI",
        None,
        True,
    ),
    "ssiekf_dt": (
        _D,
        "[s] sampling time the ssIEKF parameters were fitted for",
        (1e-4, 10.0),
        True,
    ),
    "max_targets": (
        ParameterType.PARAMETER_INTEGER,
        "filters kept at most; a new id evicts a LOST target, else it is rejected",
        None,
        True,
    ),
    "max_pending": (
        ParameterType.PARAMETER_INTEGER,
        "initialisation windows kept at most (the one with the fewest fixes is evicted)",
        None,
        True,
    ),
    "max_prediction_gap": (
        _D,
        "[s] a target silent longer is dropped before it would be predicted",
        (0.1, 1e4),
        True,
    ),
}


def target_odom_topic(target_id: int) -> str:
    """Relative topic of target ``target_id``'s communicated odometry."""
    return f"relloc/target_odom/robot{int(target_id)}"


def _corr_index(j: int, k: int) -> int:
    """Index of C_jk (j < k) in CompactTrack.correlation (upper triangle of 8 × 8, by rows)."""
    return j * 8 - j * (j + 1) // 2 + (k - j - 1)


def navigation_velocity(m: Any) -> tuple[list[float], float, Any, float] | None:
    """(v (3,) [m/s], ω [rad/s], R_v (3, 3), var_ω) of the sender's navigation track
    (kind KIND_NAVIGATION, robot_id == sender) in a TrackList, either encoding, or
    None without one (or with a non-positive variance)."""
    sender = int(m.sender_id)
    for tr in m.tracks:
        if int(tr.kind) == 1 and int(tr.robot_id) == sender:
            x = np.asarray(tr.state, dtype=float)
            P = np.asarray(tr.covariance, dtype=float).reshape(8, 8)
            break
    else:
        for ct in m.compact_tracks:
            if int(ct.kind) == 1 and int(ct.robot_id) == sender:
                x = np.asarray(ct.state, dtype=float)
                sig = np.asarray(ct.sigma, dtype=float)
                c = np.asarray(ct.correlation, dtype=float)
                P = np.diag(sig**2)
                for j in range(4, 8):
                    for k in range(j + 1, 8):
                        P[j, k] = P[k, j] = c[_corr_index(j, k)] * sig[j] * sig[k]
                break
        else:
            return None
    Rv = 0.5 * (P[4:7, 4:7] + P[4:7, 4:7].T)
    var_w = float(P[7, 7])
    if not (np.all(np.isfinite(x[4:8])) and var_w > 0.0 and np.all(np.diag(Rv) > 0.0)):
        return None
    return [float(a) for a in x[4:7]], float(x[7]), Rv, var_w


class RelativePoseNode(Node):
    """Translates messages to :class:`RelPoseTracker` calls and its estimates to messages."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("relative_pose_node", **kwargs)
        self.declare_parameter(
            "robot_id",
            1,
            ParameterDescriptor(
                type=ParameterType.PARAMETER_INTEGER,
                read_only=True,
                description="id N of this robot (namespace /robotN)",
                integer_range=[IntegerRange(from_value=1, to_value=65535, step=1)],
            ),
        )
        self.declare_parameter(
            "publish_rate",
            10.0,
            ParameterDescriptor(
                type=_D,
                description="[Hz] rate of relloc/relative_poses; 0 = on update: published "
                "from the callback whose inputs accepted a fix (no timer wait)",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=200.0)],
            ),
        )
        self.declare_parameter(
            "target_odom_ids",
            [0],
            ParameterDescriptor(
                type=_IA,
                read_only=True,
                description="ids M with velocities on relloc/target_odom/robot<M>; [0] = none",
            ),
        )
        self.declare_parameter(
            "track_lists_topic",
            "/relloc/tracks",
            ParameterDescriptor(
                type=_S,
                read_only=True,
                description="team TrackLists: the senders' navigation-track velocities are "
                "taken as their communicated velocities; '' = off",
            ),
        )
        self.declare_parameter(
            "holonomic_target_ids",
            [0],
            ParameterDescriptor(
                type=_IA,
                read_only=True,
                description="ids M of holonomic targets (MAVs): no v_iy = 0 pseudo-measurement, "
                "no forward-motion initialisation (Table 3.3); [0] = none",
            ),
        )
        self.declare_parameter(
            "max_input_rate",
            1000.0,
            ParameterDescriptor(
                type=_D,
                read_only=True,
                description="[Hz] per input topic; messages beyond it are rejected (flood)",
                floating_point_range=[FloatingPointRange(from_value=1.0, to_value=1e6)],
            ),
        )
        rate = float(self.get_parameter("max_input_rate").value)
        self._budget = InputBudget(
            {k: rate for k in ("range_bearing", "odom", "attitude", "target_velocity")}
        )
        self.declare_parameter(
            "check_stamps_against_clock",
            True,
            ParameterDescriptor(
                type=_B,
                read_only=True,
                description="reject stamps too far ahead of / behind the node clock",
            ),
        )
        self._clock_check = bool(self.get_parameter("check_stamps_against_clock").value)
        self._resets_logged = 0
        defaults = TrackerConfig()
        for name, (ptype, desc, rng, ro) in _TRACKER_PARAMS.items():
            d = ParameterDescriptor(type=ptype, description=desc, read_only=ro)
            if rng is not None:
                d.floating_point_range = [FloatingPointRange(from_value=rng[0], to_value=rng[1])]
            value = getattr(defaults, name)
            if isinstance(value, tuple):
                value = [float(v) for v in value]
            self.declare_parameter(name, value, d)
        cfg: dict[str, Any] = {}
        for name in _TRACKER_PARAMS:
            v = self.get_parameter(name).value
            cfg[name] = tuple(float(a) for a in v) if isinstance(v, list | tuple) else v
        if cfg["filter_type"] not in FILTER_TYPES:
            raise ValueError(f"filter_type must be one of {FILTER_TYPES}")
        cfg["holonomic_target_ids"] = tuple(
            int(i) for i in self.get_parameter("holonomic_target_ids").value if int(i) > 0
        )
        for name, desc in (
            (
                "altitude_ids",
                "ids whose altitude above the ground is their odometry pose z (own odom, or "
                "relloc/target_odom/robot<M>): a fix without measured elevation is placed at "
                "the relative height; [0] = none",
            ),
            ("ground_ids", "ids of robots on flat ground at ground_height; [0] = none"),
        ):
            self.declare_parameter(
                name, [0], ParameterDescriptor(type=_IA, read_only=True, description=desc)
            )
            cfg[name] = tuple(int(i) for i in self.get_parameter(name).value if int(i) > 0)
        self.robot_id = int(self.get_parameter("robot_id").value)
        self.frames = declare_frame_parameters(
            self, self.robot_id, RELPOSE_NEIGHBOUR_FRAME, RELPOSE_NEIGHBOUR_ODOM
        )
        self.tracker = RelPoseTracker(
            TrackerConfig(**cfg), self.frames.converter(), observer_id=self.robot_id
        )
        self.frame_id = self.frames.names.stabilized

        #: monitored inputs, queues of rate × MAX_STALL_S, waiting messages in stamp order
        self.inputs = InputStreams(self)
        #: fixes and odometry wait for imu/data at their stamp (module docstring)
        self._attitude_gate = self._new_attitude_gate()
        sub = self.inputs.subscribe
        odom_hz = STREAM_RATE_HZ["odom"]
        sub(
            RangeBearing,
            "relloc/range_bearing",
            self._levelled(self._on_rb),
            rate_hz=STREAM_RATE_HZ["range_bearing"],
        )
        sub(Odometry, "odom", self._levelled(self._on_odom), rate_hz=odom_hz)
        sub(Imu, "imu/data", self._on_imu_reference, rate_hz=STREAM_RATE_HZ["imu"])
        for tid in self.get_parameter("target_odom_ids").value:
            if int(tid) > 0:
                sub(
                    Odometry,
                    target_odom_topic(int(tid)),
                    self._levelled(functools.partial(self._on_target_odom, int(tid))),
                    rate_hz=odom_hz,
                )
        #: senders whose velocity comes on relloc/target_odom (the lists' copy is not
        #: fused as well: it is the same odometry, counted twice it would be over-confident)
        self._direct_velocity = {
            int(i) for i in self.get_parameter("target_odom_ids").value if int(i) > 0
        }
        lists_topic = str(self.get_parameter("track_lists_topic").value)
        if lists_topic:
            sub(TrackList, lists_topic, self._levelled(self._on_track_list), rate_hz=odom_hz)
        self.pub = self.create_publisher(RelativePoseArray, "relloc/relative_poses", 10)
        self.outputs = NeighbourOutputs(self, self.frames, RelativePose.STATUS_LOST)
        self.mount_tf = SensorMountFromTf(self, self.frames.names, self._set_mount)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._updated = False  # a fix was accepted since the last publish
        self._publish_timer: Any = None
        self._set_publish_rate(float(self.get_parameter("publish_rate").value))
        self.create_timer(1.0, self._diagnostics)
        # every parameter is read-only except publish_rate and the tracker's LIVE_FIELDS
        self.add_on_set_parameters_callback(self._on_set_parameters)

        def ids(v: Any) -> str:
            return ",".join(str(i) for i in v) or "none"

        c = self.tracker.cfg
        self.get_logger().info(
            f"relative_pose_node: filter {cfg['filter_type']}, frame {self.frame_id}, "
            f"holonomic targets {ids(cfg['holonomic_target_ids'])}, "
            f"altitude ids {ids(c.altitude_ids)}, ground ids {ids(c.ground_ids)}"
        )

    # ----------------------------------------------------------- parameters
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate and apply live parameters (rclpy already refused read-only ones).

        Tracker fields go through :meth:`RelPoseTracker.reconfigure` (the whole new
        configuration is validated; nothing changes on failure); ``publish_rate``
        restarts the publishing timer.
        """
        changes: dict[str, Any] = {}
        rate: float | None = None
        for p in params:
            if p.name in LIVE_FIELDS:
                changes[p.name] = p.value
            elif p.name == "publish_rate":
                rate = float(p.value)
        try:
            self.tracker.reconfigure(**changes)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if "attitude_timeout" in changes:
            timeout = float(self.tracker.cfg.attitude_timeout)
            self._attitude_gate.max_wait = self._attitude_gate.live_within = timeout
        if rate is not None:
            self._set_publish_rate(rate)
        if changes or rate is not None:
            text = ", ".join(f"{p.name}={p.value}" for p in params)
            self.get_logger().info(f"parameters changed: {text}")
        return SetParametersResult(successful=True)

    def _set_publish_rate(self, rate: float) -> None:
        """A ``publish_rate`` timer, or (0) publishing once per batch of inputs that
        accepted a fix (:attr:`InputStreams.after_batch`)."""
        if self._publish_timer is not None:
            self.destroy_timer(self._publish_timer)
            self._publish_timer = None
        if rate > 0.0:
            self.inputs.after_batch = None
            self._publish_timer = self.create_timer(1.0 / rate, self._publish)
        else:
            self.inputs.after_batch = self._publish_if_updated

    def _set_mount(self, mount: SensorMount) -> None:
        """Sensor mounting found on /tf_static: it replaces the parameter one."""
        self.tracker.converter.mount = mount

    # ---------------------------------------------------------------- input
    def _admit(self, stream: str, msg: Any) -> tuple[float, float | None]:
        """Rate budget and stamp form of one input; returns (stamp, reference time)."""
        self._budget.check(stream)
        return stamp_of(msg.header.stamp), stamp_reference(self, self._clock_check)

    def _log_reset(self) -> None:
        if self.tracker.resets > self._resets_logged:
            self._resets_logged = self.tracker.resets
            self.get_logger().warning(
                f"time jumped back (bag loop / sim restart): tracker reset #{self.tracker.resets}"
            )

    def _new_attitude_gate(self) -> WaitForStream:
        timeout = float(self.tracker.cfg.attitude_timeout)
        return WaitForStream(max_wait=timeout, live_within=timeout)

    def _levelled(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """``callback`` behind the attitude gate (:class:`WaitForStream`, module docstring)."""

        def held(m: Any) -> None:
            try:
                t = header_stamp(m)
            except (AttributeError, TypeError, ValueError):
                t = math.nan
            gate = self._attitude_gate
            if not math.isfinite(t) or t < gate.newest - self.tracker.cfg.reset_backwards:
                # no usable stamp (the callback rejects it), or time jumped back (bag
                # loop): what is held goes first, the gate starts afresh
                for item in gate.flush():
                    item()  # type: ignore[operator]
                if math.isfinite(t):
                    self._attitude_gate = self._new_attitude_gate()
                callback(m)
                return
            for item in gate.offer(t, functools.partial(callback, m)):
                item()  # type: ignore[operator]

        return held

    def _on_imu_reference(self, m: Imu) -> None:
        """imu/data: release what waited for an attitude at or before its stamp, then apply it."""
        o = m.orientation
        n = math.sqrt(o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w)
        if math.isfinite(n) and abs(n - 1.0) < 1e-2:  # an attitude the tracker can use
            try:
                t = header_stamp(m)
            except (AttributeError, TypeError, ValueError):
                t = math.nan
            gate = self._attitude_gate
            if math.isfinite(t) and t >= gate.newest - self.tracker.cfg.reset_backwards:
                for item in gate.reference(t):
                    item()  # type: ignore[operator]
        self._on_imu(m)

    @guarded("range_bearing")
    def _on_rb(self, m: RangeBearing) -> None:
        t, now = self._admit("range_bearing", m)
        ok = self.tracker.on_range_bearing(
            t,
            int(m.target_id),
            float(m.range),
            float(m.azimuth),
            float(m.elevation),
            float(m.range_variance),
            float(m.azimuth_variance),
            float(m.elevation_variance),
            now,
            frame_id=m.header.frame_id,
        )
        self._log_reset()
        self._updated = self._updated or bool(ok)

    @guarded("odom")
    def _on_odom(self, m: Odometry) -> None:
        t, now = self._admit("odom", m)
        self._altitude(t, self.robot_id, m, now)
        tw = m.twist.twist
        self.tracker.on_odom(
            t,
            [tw.linear.x, tw.linear.y, tw.linear.z],
            [tw.angular.x, tw.angular.y, tw.angular.z],
            np.array(m.twist.covariance, dtype=float),
            now,
        )
        self._log_reset()

    @guarded("attitude")
    def _on_imu(self, m: Imu) -> None:
        t, now = self._admit("attitude", m)
        o = m.orientation
        self.tracker.on_attitude(
            t,
            quat_xyzw_to_wxyz([o.x, o.y, o.z, o.w]),
            np.array(m.orientation_covariance, dtype=float),
            now,
        )
        self._log_reset()

    @guarded("target_velocity")
    def _on_target_odom(self, tid: int, m: Odometry) -> None:
        t, now = self._admit("target_velocity", m)
        self._altitude(t, tid, m, now)
        tw = m.twist.twist
        C = np.array(m.twist.covariance, dtype=float).reshape(6, 6)
        Rv = C[:3, :3].copy()
        if not np.any(Rv):
            Rv = 0.05**2 * np.eye(3)
        var_w = float(C[5, 5]) or 0.02**2
        o = m.pose.pose.orientation
        q = quat_xyzw_to_wxyz([o.x, o.y, o.z, o.w])
        has_q = bool(np.any(q != 0.0))  # all zeros: no pose, the twist is taken as level
        self.tracker.on_target_velocity(
            t,
            tid,
            [tw.linear.x, tw.linear.y, tw.linear.z],
            float(tw.angular.z),
            Rv,
            var_w,
            now,
            q_wxyz=q if has_q else None,
            w_body=[tw.angular.x, tw.angular.y, tw.angular.z] if has_q else None,
        )
        self._log_reset()

    def _altitude(self, t: float, rid: int, m: Odometry, now: float | None) -> None:
        """A robot in ``altitude_ids``: its odometry's pose z (gravity-aligned frame, origin
        on the ground) is its altitude, variance from the pose covariance (0: default)."""
        if rid in self.tracker.cfg.altitude_ids:
            var = float(m.pose.covariance[14])
            self.tracker.on_altitude(t, rid, float(m.pose.pose.position.z), var, now)

    @guarded("target_velocity")
    def _on_track_list(self, m: TrackList) -> None:
        sender = int(m.sender_id)
        if sender == self.robot_id or sender <= 0 or sender in self._direct_velocity:
            return
        block = navigation_velocity(m)
        if block is None:
            self.tracker.rejected["target_velocity_no_navigation_track"] += 1
            return
        t, now = self._admit("target_velocity", m)
        v, w, Rv, var_w = block
        self.tracker.on_target_velocity(t, sender, v, w, Rv, var_w, now)
        self._log_reset()

    # --------------------------------------------------------------- output
    def _publish_if_updated(self) -> None:
        if self._updated:
            self._publish()

    @guarded("publish")
    def _publish(self) -> None:
        self._updated = False
        t = self.tracker.latest_t
        if not self.tracker.tracks or not math.isfinite(t):
            return
        msg = RelativePoseArray()
        msg.header.frame_id = self.frame_id
        sec = math.floor(t)
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = min(round((t - sec) * 1e9), 999_999_999)
        msg.observer_id = self.robot_id
        for e in self.tracker.estimates(t):
            rp = RelativePose()
            rp.target_id = e.target_id
            rp.child_frame_id = f"robot{e.target_id}/base_stabilized"
            p = rp.pose.pose.position
            p.x, p.y, p.z = (float(v) for v in e.x[:3])
            q = quat_wxyz_to_xyzw(e.q_wxyz)
            o = rp.pose.pose.orientation
            o.x, o.y, o.z, o.w = (float(v) for v in q)
            rp.pose.covariance = [float(v) for v in e.pose_cov6.reshape(-1)]
            lin = rp.twist.twist.linear
            lin.x, lin.y, lin.z = (float(v) for v in e.x[4:7])
            rp.twist.twist.angular.z = float(e.x[7])
            rp.twist.covariance = [float(v) for v in e.twist_cov6.reshape(-1)]
            rp.status = e.status
            rp.weight = 1.0
            self._append_finite(msg, rp)
        if publish_finite(self, self.pub, msg, "relative_poses"):
            self.outputs.publish(msg)

    def _append_finite(self, msg: RelativePoseArray, rp: RelativePose) -> None:
        """Append ``rp`` if all its values are finite; else drop that target's filter
        (it restarts from its next fixes) and count it."""
        try:
            check_finite_message(rp, f"target {rp.target_id}")
        except validation.Rejected as exc:
            self.tracker.tracks.pop(int(rp.target_id), None)
            callback_guard(self).reject("relative_poses", exc)
            return
        msg.poses.append(rp)

    @guarded("diagnostics")
    def _diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = f"{self.get_name()}: relative pose ({self.get_namespace()})"
        st.hardware_id = self.frame_id
        counters = self.tracker.counters()
        rejected = sum(v for k, v in counters.items() if k.startswith("rejected_"))
        rejected += callback_guard(self).total()
        attitude = self.tracker.attitude_source
        ok = not rejected and attitude == "imu/data"
        st.level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        st.message = (
            f"{len(self.tracker.tracks)} targets, {rejected} inputs rejected; attitude: {attitude}"
        )
        evicted = sum(
            counters.get(f"accepted_{k}", 0) for k in ("pending_evicted", "targets_evicted")
        ) + counters.get("rejected_range_bearing_too_many_targets", 0)
        if evicted:
            st.level = DiagnosticStatus.WARN
            st.message += f"; id tables full: {evicted} evicted/refused (forged ids?)"
        values = {
            "filter_type": self.tracker.cfg.filter_type,
            "attitude_source": attitude,
            "sensor_mount_source": self.tracker.converter.mount.source,
            "resets_time_jump": str(self.tracker.resets),
            "targets": ",".join(str(t) for t in sorted(self.tracker.tracks)),
            "holonomic_targets": ",".join(str(t) for t in self.tracker.cfg.holonomic_target_ids),
            **{k: str(v) for k, v in counters.items()},
        }
        callback_guard(self).merge_into(values)
        values["attitude_gate_held"] = str(self._attitude_gate.held_total)
        values["attitude_gate_timeouts"] = str(self._attitude_gate.released_by_timeout)
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        publish_diagnostics(self, self.diag_pub, st, self.inputs.status())


def main(args: list[str] | None = None) -> None:
    spin(RelativePoseNode, args)


if __name__ == "__main__":
    main()
