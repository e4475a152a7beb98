"""fuser_node: the distributed relative localization fuser of one robot (thesis ch. 5-6).

Thin ROS glue around :class:`relloc_fuser.core.fuser.Fuser`.

Subscribes (namespace /robotN):
  relloc/range_bearing  relloc_msgs/RangeBearing      own identified measurements (best effort)
  relloc/detections     relloc_msgs/RangeBearingArray own anonymous scans (best effort)
  odom                  nav_msgs/Odometry             own velocities (best effort)
  relloc/self_pose      nav_msgs/Odometry             optional self-localization pose
                                                      (selfloc_node): in robotN/odom (SLAM)
                                                      or a ``shared_frames`` one (e.g. map)
  imu/data              sensor_msgs/Imu               attitude, to level body-frame measurements
                                                      (older than ``attitude_timeout``: not used,
                                                      counted ``unlevelled_attitude_*``, WARN)
  /tf_static            tf2_msgs/TFMessage            sensor mounting robotN/relloc_sensor →
                                                      robotN/base_link (else ``sensor_mount``)
  /relloc/tracks        relloc_msgs/TrackList         the team's lists (reliable, depth 10)
Publishes:
  /relloc/tracks        its own list at ``broadcast_rate``
  relloc/estimates      relloc_msgs/RelativePoseArray the most likely track per robot, at
                        ``publish_rate`` (0: on update, once per executor callback whose
                        inputs applied an own measurement; no timer wait)
  relloc/markers        visualization_msgs/MarkerArray
  relloc/neighbours/robotM/odom  nav_msgs/Odometry per neighbour M (``neighbour_odom_topic``):
                        header robotN/base_stabilized, child robotN/relloc/robotM
                        (``neighbour_frame``), pose and twist with covariance
  /tf                   with ``publish_tf``: robotN/base_stabilized → robotN/relloc/robotM
                        (:mod:`relloc_filters.node_frames`)
  /diagnostics          diagnostic_msgs/DiagnosticArray at 1 Hz

Time: the fuser runs on message stamps. Every own input's stamp is first judged
against the node clock (issue 20, :func:`relloc_fuser.core.guard.check_stamp`:
unset, invalid, more than ``max_input_future`` ahead or ``max_input_age`` behind
are rejected and counted), after its magnitudes (:class:`~relloc_fuser.core.guard.
Plausibility`). Inputs stamped up to ``reorder_tolerance`` seconds before the
fuser's time are applied at the fuser's time (counted as ``late_clamped``), except
identified fixes, which the fuser applies as out-of-sequence measurements at their
own stamp (counted as ``measurement_late``); older ones are rejected and counted.
Peer lists never move the fuser's time.

Robustness (issue 20): every callback and timer runs under
:func:`relloc_filters.rosutil.guarded` (an exception no check foresaw rejects
that message, is counted as ``rejected_<source>_exception_<Type>`` and the node
carries on); each input topic has a rate limit (``max_input_rate``); outputs are
published only when finite (:func:`relloc_filters.rosutil.publish_finite`).
``/relloc/tracks`` is taken serialized and checked cheaply before it is
deserialized (:mod:`relloc_fuser.core.intake`, :mod:`relloc_fuser.core.peek`).

Latency: an estimate (or track list) published at a timer tick includes every input
the node had received before the tick. rclpy's executor runs a ready timer before the
ready subscriptions of the same wait, and takes one message per subscription per wait,
so on its own a tick that finds inputs queued (the node was busy or descheduled, or a
burst of fixes arrived) publishes without them and they wait a whole period. The tick
therefore first takes every queued input message and runs its callback, in stamp
order, then publishes; the count is ``inputs_applied_at_tick`` in diagnostics.

Inputs (issue 15): every subscription is a :class:`relloc_filters.rosinputs.InputStreams`
one: queue depth = the stream's rate × 2 s (``STREAM_RATE_HZ``), so a node stalled that
long loses no sample; the messages waiting on all inputs are applied together in header
stamp order (a backlog after a stall is not interleaved by the executor's subscription
order); received, lost (publication-sequence gaps, middleware message_lost events) and
lag p50/p99 per topic are the ``<node>: inputs`` entry of ``/diagnostics``.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import replace
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu
from visualization_msgs.msg import Marker, MarkerArray

from relloc_filters import validation
from relloc_filters.geometry import leveling_rotation, quat_wxyz_yaw, skew
from relloc_filters.node_frames import (
    FUSER_NEIGHBOUR_FRAME,
    FUSER_NEIGHBOUR_ODOM,
    NeighbourOutputs,
    SensorMountFromTf,
    declare_frame_parameters,
)
from relloc_filters.rangebearing import (
    ATTITUDE_IMU,
    ATTITUDE_STALE,
    DEFAULT_ALTITUDE_TIMEOUT,
    DEFAULT_ALTITUDE_VARIANCE,
    DEFAULT_AZIMUTH_VARIANCE,
    DEFAULT_ELEVATION_VARIANCE,
    DEFAULT_GROUND_HEIGHT_VARIANCE,
    DEFAULT_RANGE_VARIANCE,
    ELEVATION_UNMEASURED_VARIANCE,
    AltitudeBook,
    AttitudeLevel,
    UnknownVariances,
    orientation_covariance,
    tilt_covariance,
)
from relloc_filters.rosinputs import STREAM_RATE_HZ, InputStreams
from relloc_filters.rosutil import (
    callback_guard,
    declare_read_only,
    guarded,
    publish_diagnostics,
    publish_finite,
    spin,
)
from relloc_filters.validation import RateLimiter, Rejected
from relloc_fuser.auth import TeamKey
from relloc_fuser.core.encoding import DeltaEncoder
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.guard import Plausibility, check_stamp
from relloc_fuser.core.intake import ENCODINGS, TrackListIntake, seal
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.peek import peek_track_list
from relloc_fuser.core.relay import bearing_bias_covariance
from relloc_fuser.core.schedule import ListScheduler
from relloc_fuser.core.tracks import TrackList
from relloc_fuser.latency import LatencyQueue
from relloc_fuser.msg_conv import (
    estimates_to_msg,
    increments_from_msg,
    increments_to_msg,
    sec_to_stamp,
    signed_list_from_msg,
    signed_list_to_msg,
    stamp_to_sec,
)
from relloc_fuser.node_config import FUSER_FIELDS, SHARED_FIELDS, fuser_params, shared_params
from relloc_msgs.msg import RangeBearing, RangeBearingArray, RelativePose, RelativePoseArray
from relloc_msgs.msg import RelayIncrements as RelayIncrementsMsg
from relloc_msgs.msg import TrackList as TrackListMsg

_PROB = FloatingPointRange(from_value=0.0, to_value=1.0, step=0.0)


_RATE = FloatingPointRange(from_value=0.01, to_value=50.0, step=0.0)
_POS = FloatingPointRange(from_value=0.0, to_value=1e9, step=0.0)
_ID = IntegerRange(from_value=1, to_value=65535, step=1)
_COUNT = IntegerRange(from_value=1, to_value=100000, step=1)
#: [s] on update (``publish_rate`` 0) relloc/markers go out at most this often (wall
#: time): visualization, and two thirds of the cost of an on-update publish
MARKER_PERIOD_S = 0.1

_RATE0 = FloatingPointRange(from_value=0.0, to_value=50.0, step=0.0)
_RATE_IN = FloatingPointRange(from_value=1.0, to_value=1e5, step=0.0)

#: library defaults: the single source of the estimator parameters' defaults
_LIB = FuserParams()

#: (name, default, description, range) of every parameter; all read-only
#: (changing them while tracks exist would make the mixtures inconsistent).
#: Estimator defaults come from FuserParams (the figures behind every published
#: result), with one deliberate exception: ``consistency_check`` is on in the node
#: (a robot in a team must quarantine a peer that sends bad lists) and off in the
#: library (studies of the fusion itself).
_PARAMETERS: list[tuple[str, object, str, object]] = [
    ("robot_id", 1, "id l of this robot (1..65535)", _ID),
    ("p_d", _LIB.p_d, "detection probability P_D (eq. 5.6/5.7)", _PROB),
    ("p_g", _LIB.p_g, "gate probability P_G", _PROB),
    ("p_b", _LIB.p_b, "track birth probability P_B (§5.3.1)", _PROB),
    ("p_k", _LIB.p_k, "track kill probability P_K (§5.3.4)", _PROB),
    ("clutter_density", _LIB.clutter_density, "clutter density λ [1/m^3] (eq. 5.7)", _POS),
    ("broadcast_rate", 1.0, "rate [Hz] of the track list on /relloc/tracks", _RATE),
    (
        "publish_rate",
        10.0,
        "rate [Hz] of relloc/estimates and relloc/markers; 0 = on update: from the "
        "callback whose inputs applied an own measurement (no timer wait)",
        _RATE0,
    ),
    (
        "fusion",
        "relay",  # the node's default (measured over DDS, README); the library's is CI
        "fusion of peer tracks: 'ci' (eq. 5.10), 'sd' (eq. 5.9), 'ici' (inverse CI) or "
        "'relay' (CI plus the measurement relay on /relloc/increments, issue 16)",
        None,
    ),
    (
        "relay_rate",
        10.0,
        "rate [Hz] of the increment packets on /relloc/increments (fusion 'relay')",
        _RATE,
    ),
    (
        "relay_window",
        _LIB.relay_window,
        "[s] log the relay filter keeps for replays; increments older than the newest "
        "stamp minus this are dropped (increment_late); 0.5-60",
        FloatingPointRange(from_value=0.5, to_value=60.0, step=0.0),
    ),
    (
        "relay_max_delay",
        _LIB.relay_max_delay,
        "[s] replay bound of the relay filter: increments stamped more than this before "
        "the newest one are dropped (increment_too_late), not replayed; 0.1-relay_window",
        FloatingPointRange(from_value=0.1, to_value=60.0, step=0.0),
    ),
    (
        "local_update",
        _LIB.local_update,
        "local correction: 'ekf' (eq. 5.4) or 'iekf' (thesis §4.3.2)",
        None,
    ),
    (
        "heading_init_var",
        _LIB.heading_init_var,
        "heading variance [rad^2] under which a track is "
        "initialized; above it global registration runs (§5.3.5)",
        _POS,
    ),
    (
        "consider_heading",
        _LIB.consider_heading,
        "local fixes leave heading/velocity alone until the neighbour tells its velocity",
        None,
    ),
    (
        "ci_partial",
        _LIB.ci_partial,
        "CI of velocity-only lists on the velocity rows only (sparse sightings: on)",
        None,
    ),
    (
        "nonholonomic_var",
        _LIB.nonholonomic_var,
        "[m^2/s^2] v_y = v_z = 0 prior on neighbours; 0 = off",
        _POS,
    ),
    ("accel_psd", _LIB.accel_psd, "neighbour acceleration noise PSD [m^2/s^3] (eq. 5.5)", _POS),
    (
        "turn_accel_psd",
        _LIB.turn_accel_psd,
        "neighbour turn-rate noise PSD [rad^2/s^3] (eq. 5.5)",
        _POS,
    ),
    ("nav_register", True, "use the navigation frame register (§6.2.1)", None),
    ("max_list_age", _LIB.max_list_age, "reject peer lists older than this [s]", _POS),
    ("reorder_tolerance", 0.2, "inputs up to this late [s] are applied at the fuser time", _POS),
    (
        "max_input_future",
        0.1,
        "own inputs stamped more than this [s] ahead of the node clock are rejected",
        _POS,
    ),
    (
        "max_input_age",
        60.0,
        "own inputs stamped more than this [s] behind the node clock are rejected",
        _POS,
    ),
    (
        "max_input_rate",
        500.0,
        "[Hz] most messages per second taken from each own input topic (imu/data: twice)",
        _RATE_IN,
    ),
    ("max_scan_size", 64, "anonymous scans with more measurements are rejected", _COUNT),
    (
        "default_range_variance",
        DEFAULT_RANGE_VARIANCE,
        "[m^2] used when a fix says 0 (unknown); relloc_filters.rangebearing",
        _POS,
    ),
    (
        "default_azimuth_variance",
        DEFAULT_AZIMUTH_VARIANCE,
        "[rad^2] used when a fix says 0 (unknown)",
        _POS,
    ),
    (
        "default_elevation_variance",
        DEFAULT_ELEVATION_VARIANCE,
        "[rad^2] used when a fix says 0 (unknown)",
        _POS,
    ),
    (
        "attitude_timeout",
        1.0,
        "[s] imu/data older than this does not level fixes (counted, WARN)",
        _POS,
    ),
    (
        "bearing_bias_sigma",
        math.radians(0.1),
        "[rad] σ of the bearing error an observer's fixes share for seconds (calibration "
        "residual, rotation during the measurement instant's uncertainty): in each fix's "
        "covariance, bounded by the relay filter like the levelling error; 0 = none",
        _POS,
    ),
    ("seed", 0, "seed of the random birth headings and RANSAC sampling", None),
    ("consistency_check", True, "quarantine peers whose lists keep failing the χ² check", None),
    (
        "consistency_p",
        _LIB.consistency_p,
        "probability of the χ² gate of the peer consistency check",
        _PROB,
    ),
    (
        "quarantine_after",
        _LIB.quarantine_after,
        "consecutive failing lists that quarantine a peer",
        _COUNT,
    ),
    (
        "quarantine_time",
        _LIB.quarantine_time,
        "quarantine length [s]; also ended by release_after good lists",
        _POS,
    ),
    (
        "release_after",
        _LIB.release_after,
        "consecutive agreeing lists that end a quarantine",
        _COUNT,
    ),
    (
        "blame_window",
        _LIB.blame_window,
        "[s] two peers failing within it: blame the local estimate",
        _POS,
    ),
    (
        "consistency_warmup",
        _LIB.consistency_warmup,
        "[s] local tracks younger than this are not used by the check",
        _POS,
    ),
    ("max_tracks", 512, "received lists with more tracks are rejected (too_many)", _COUNT),
    (
        "neighbourhood_k",
        8,
        "track and fuse only the k nearest robots (+ neighbourhood_keep); 0 = all",
        IntegerRange(from_value=0, to_value=65535, step=1),
    ),
    ("neighbourhood_range", 0.0, "[m] only robots within this distance; 0 = any", _POS),
    ("neighbourhood_keep", [0], "robot ids always tracked and fused ([0] = none)", None),
    (
        "altitude_ids",
        [0],
        "ids whose odometry pose z is their altitude above the ground (own odom): a fix "
        "without measured elevation is placed at the relative height ([0] = none)",
        None,
    ),
    ("ground_ids", [0], "ids of robots on flat ground at ground_height ([0] = none)", None),
    ("ground_height", 0.0, "[m] body origin height above the ground of ground_ids", None),
    (
        "ground_height_variance",
        DEFAULT_GROUND_HEIGHT_VARIANCE,
        "[m^2] variance of ground_height",
        _POS,
    ),
    (
        "altitude_variance",
        DEFAULT_ALTITUDE_VARIANCE,
        "[m^2] variance of an altitude (odometry pose z) whose covariance is 0",
        _POS,
    ),
    (
        "altitude_timeout",
        DEFAULT_ALTITUDE_TIMEOUT,
        "[s] an altitude farther than this from a fix's time is not used",
        _POS,
    ),
    (
        "neighbourhood_slack",
        0,
        "a member is dropped when it ranks beyond k + slack",
        IntegerRange(from_value=0, to_value=65535, step=1),
    ),
    (
        "list_budget",
        16.0,
        "[lists/s] peer lists fused per second, fair over senders; 0 = all",
        _POS,
    ),
    ("list_encoding", "float32", "sent lists: 'float32' (CompactTrack) or 'float64' (Track)", None),
    (
        "delta_threshold",
        0.0,
        "[sigma] delta lists: resend a robot's tracks when they moved this far; 0 = off",
        _POS,
    ),
    ("full_list_every", 5, "with delta lists: a complete list every this many", _COUNT),
    (
        "session_echo",
        True,
        "confirm a peer's new session only by a list echoing ours (replays across restarts)",
        None,
    ),
    ("peer_rate", 10.0, "[Hz] authentic lists fused per sender at most (burst 5)", _RATE_IN),
    ("max_list_rate", 200.0, "[Hz] lists deserialized from /relloc/tracks at most", _RATE_IN),
    ("team_key_file", "", "team HMAC key file: >= 64 hex digits, mode 600; '' = unsigned", None),
    (
        "odom_latency",
        0.0,
        "[s] odometry describes the motion this much later (as selfloc_node)",
        _POS,
    ),
    (
        "self_pose_mode",
        "replace",
        "relloc/self_pose: 'replace' the navigation track's pose (§6.2.1) or 'fuse' it (KF update)",
        None,
    ),
    (
        "shared_frames",
        ["map"],
        "self_pose frames the team shares (neighbours localized in them: shared_frame fusion)",
        None,
    ),
    (
        "await_self_pose",
        False,
        "send track lists without the navigation track until the first self_pose",
        None,
    ),
    (
        "selfloc_correlation_time",
        10.0,
        "[s] correlation time of the self-localization errors (shared_frame fusion)",
        _POS,
    ),
    (
        "shared_inflate_after",
        2,
        "gated sightings of a pair within that time that inflate its self-pose prior",
        _COUNT,
    ),
]


class FuserNode(Node):
    """One fuser F^l on robot ``robot_id``; all estimation happens in the core Fuser."""

    def __init__(self, tracks_qos: QoSProfile | None = None, **kwargs: Any) -> None:
        super().__init__("fuser_node", **kwargs)
        declare_read_only(self, _PARAMETERS)
        g = self.get_parameter
        self.robot_id = int(g("robot_id").value)
        #: the estimator settings, built as the offline evaluations build them from the
        #: shipped YAML (relloc_fuser.node_config: the product path is the evaluated path)
        values = {name: g(name).value for name in (*FUSER_FIELDS, "neighbourhood_keep")}
        self.params = fuser_params(values)
        self.odom_queue: LatencyQueue[tuple[np.ndarray, float, float, float]] = LatencyQueue(
            float(g("odom_latency").value)
        )
        self.self_pose_mode = str(g("self_pose_mode").value)
        if self.self_pose_mode not in ("replace", "fuse"):
            raise ValueError("self_pose_mode must be 'replace' or 'fuse'")
        self.shared_frames = {str(f) for f in g("shared_frames").value if str(f)}
        self.fuser = Fuser(
            self.robot_id,
            self.params,
            seed=int(g("seed").value),
            nav_register=bool(g("nav_register").value),
            shared=shared_params({name: g(name).value for name in SHARED_FIELDS}),
        )
        self.fuser.await_navigation_pose = bool(g("await_self_pose").value)
        self.tol = float(g("reorder_tolerance").value)
        self.max_input_future = float(g("max_input_future").value)
        self.max_input_age = float(g("max_input_age").value)
        #: physical bounds of every numeric input (issue 20: 1e308 is finite)
        self.plausible = Plausibility()
        rate = float(g("max_input_rate").value)
        #: per-topic rate limits (token buckets on the monotonic clock, burst 0.2 s worth)
        self._limits = {
            topic: RateLimiter(r, burst=max(5.0, 0.2 * r))
            for topic, r in (
                ("measurement", rate),
                ("scan", rate),
                ("odom", rate),
                ("pose", rate),
                ("imu", 2.0 * rate),
            )
        }
        list_rate = float(g("max_list_rate").value)
        self._limits["tracks"] = RateLimiter(list_rate, burst=max(5.0, 0.25 * list_rate))
        self.max_scan_size = int(g("max_scan_size").value)
        self.unknown_variances = UnknownVariances(
            float(g("default_range_variance").value),
            float(g("default_azimuth_variance").value),
            float(g("default_elevation_variance").value),
        )
        self.attitude_timeout = float(g("attitude_timeout").value)
        self.bearing_bias_sigma = float(g("bearing_bias_sigma").value)
        self.frames = declare_frame_parameters(
            self, self.robot_id, FUSER_NEIGHBOUR_FRAME, FUSER_NEIGHBOUR_ODOM
        )
        self.converter = self.frames.converter()
        #: altitudes for fixes without a measured elevation (own odometry pose z)
        self.altitudes = AltitudeBook(
            [int(i) for i in g("altitude_ids").value],
            [int(i) for i in g("ground_ids").value],
            float(g("ground_height").value),
            float(g("ground_height_variance").value),
            float(g("altitude_timeout").value),
        )
        self.altitude_variance = float(g("altitude_variance").value) or DEFAULT_ALTITUDE_VARIANCE
        self.frame = self.frames.names.stabilized
        self.attitude = AttitudeLevel()
        self.rejected: Counter = Counter()
        #: fixes used without levelling, by reason (``attitude_none``, ``attitude_stale``)
        self.unlevelled: Counter = Counter()
        self._stale_logged = False
        self.lists_sent = 0
        self.bytes_sent = 0
        key_file = str(g("team_key_file").value)
        self.key = TeamKey.from_file(key_file) if key_file else None
        self.intake = TrackListIntake(
            self.fuser,
            self.key,
            max_age=self.params.max_list_age,
            max_tracks=int(g("max_tracks").value),
            require_echo=bool(g("session_echo").value),
            peer_rate=float(g("peer_rate").value),
        )
        self.encoding = str(g("list_encoding").value)
        if self.encoding not in ENCODINGS:
            raise ValueError(f"list_encoding must be one of {ENCODINGS}")
        #: delta lists (issue 19; threshold 0 = every list complete)
        self.delta = DeltaEncoder(
            float(g("delta_threshold").value),
            full_every=int(g("full_list_every").value),
            compact=self.encoding == "float32",
        )
        #: received lists waiting for the list budget (newest per sender, fair order)
        self.schedule: ListScheduler[TrackList] = ListScheduler(self.params.list_budget)
        self.lists_waiting_max_age = 0.0

        tq = tracks_qos or QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        #: every input: monitored, rate × 2 s deep, waiting messages in stamp order;
        #: drained at each publishing tick (:meth:`_drain_inputs`)
        self.inputs = InputStreams(self)
        sub = self.inputs.subscribe
        hz = STREAM_RATE_HZ
        sub(RangeBearing, "relloc/range_bearing", self._on_rb, rate_hz=hz["range_bearing"])
        sub(RangeBearingArray, "relloc/detections", self._on_scan, rate_hz=hz["detections"])
        sub(Odometry, "odom", self._on_odom, rate_hz=hz["odom"])
        sub(Odometry, "relloc/self_pose", self._on_self_pose, rate_hz=hz["self_pose"])
        sub(Imu, "imu/data", self._on_imu, rate_hz=hz["imu"])
        # raw: the cheap checks run on the serialized list (core/peek.py); no stamp
        # read (lists never move the fuser's time); reliable, KEEP_LAST 10: a newer
        # list of a sender supersedes an older one anyway
        sub(TrackListMsg, "/relloc/tracks", self._on_tracks, tq, stamp=None, raw=True)
        self.inputs_applied_at_tick = 0
        self.tracks_pub = self.create_publisher(TrackListMsg, "/relloc/tracks", tq)
        self.est_pub = self.create_publisher(RelativePoseArray, "relloc/estimates", 10)
        #: nav_msgs/Odometry per neighbour and (publish_tf) /tf, from relloc/estimates
        self.outputs = NeighbourOutputs(self, self.frames, RelativePose.STATUS_LOST)
        self.mount_tf = SensorMountFromTf(
            self, self.frames.names, lambda m: setattr(self.converter, "mount", m)
        )
        self.marker_pub = self.create_publisher(MarkerArray, "relloc/markers", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        #: lists are sent on a grid of data time k / broadcast_rate, from the input
        #: batches (a starved node's ROS timers fire late or rarely: at load 15 a fuser
        #: sent 1-4 lists in 12 s from its 1 Hz timer); the timer only covers a data
        #: time that stopped (:meth:`_on_broadcast_timer`)
        self.broadcast_period = 1.0 / float(g("broadcast_rate").value)
        self._next_list_t = -math.inf  # data time at which the next list is due
        self._sent_at = -math.inf  # monotonic time of the last list sent
        self.create_timer(self.broadcast_period, self._on_broadcast_timer)
        rate = float(g("publish_rate").value)
        self._updated = False  # an own measurement was applied since the last publish
        self._publish_on_update = rate <= 0.0
        if rate > 0.0:
            self.create_timer(1.0 / rate, self._publish_estimates)
        self.inputs.after_batch = self._after_batch
        self._markers_at = -math.inf  # wall time of the last markers published on update
        #: fusion="relay": increment packets on /relloc/increments (core/relay.py, issue 16)
        self.increments_sent = 0
        if self.params.fusion == "relay":
            relay_rate = float(g("relay_rate").value)
            self._limits["increments"] = RateLimiter(
                relay_rate * 16.0, burst=max(10.0, 2.0 * relay_rate)
            )
            self.inc_pub = self.create_publisher(RelayIncrementsMsg, "/relloc/increments", tq)
            # increments never move the fuser's time: no stamp (as the lists)
            sub(RelayIncrementsMsg, "/relloc/increments", self._on_increments, tq, stamp=None)
            self.create_timer(1.0 / relay_rate, self._send_increments)
        self.create_timer(1.0, self._diagnostics)

    # -- time ---------------------------------------------------------------
    def _time(self, stamp: Any, what: str, late_ok: bool = False) -> float | None:
        """The input time [s] to apply, or None (counted as ``<what>_<reason>``).

        Checked against the node clock first (:func:`relloc_fuser.core.guard.check_stamp`:
        unset, invalid, future, far past), then against the fuser's time: up to
        ``reorder_tolerance`` behind it, ``late_ok`` inputs (identified fixes: the
        fuser's out-of-sequence update) keep their stamp, others are clamped to it.
        """
        reason = check_stamp(
            stamp.sec, stamp.nanosec, self._now(), self.max_input_future, self.max_input_age
        )
        if reason is not None:
            self.rejected[f"{what}_{reason}"] += 1
            return None
        t = stamp_to_sec(stamp)
        if self.fuser.check_clock(t):  # time jumped back (bag loop, sim reset)
            self.intake.forget_peers()
            self.odom_queue.clear()
            self.get_logger().warning(
                f"time jumped back to {t:.3f} s: fuser reset ({self.fuser.resets} so far)"
            )
        ft = self.fuser.t
        if ft is not None and t < ft:
            if t < ft - self.tol:
                self.rejected[f"{what}_stale"] += 1
                return None
            if late_ok:
                return t
            self.rejected["late_clamped"] += 1
            return ft
        return t

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _budget(self, topic: str) -> None:
        """Per-topic rate limit; raises Rejected("rate_exceeded"), counted by the guard."""
        self._limits[topic].check(time.monotonic())

    # -- inputs ---------------------------------------------------------------
    def _measurement(self, m: RangeBearing, t: float) -> Measurement | None:
        """A fix at fuser time ``t`` in {L*} with the conversion relative_pose_node uses
        (:class:`~relloc_filters.rangebearing.RangeBearingConverter`); None if rejected.

        A fix in the base or sensor frame is levelled with the last ``imu/data`` while
        it is at most ``attitude_timeout`` old; otherwise it is used as if the body were
        level (exact for a UGV on flat ground) and counted in ``unlevelled_<reason>``
        (diagnostics WARN while the attitude is stale).
        """
        reason = self.plausible.measurement(
            m.range, m.azimuth, m.elevation, m.range_variance, m.azimuth_variance,
            m.elevation_variance,
        )  # fmt: skip
        if reason is not None:
            self.rejected["measurement_invalid"] += 1
            self.rejected[f"measurement_{reason}"] += 1
            return None
        try:
            if self.converter.needs_attitude(m.header.frame_id):
                state = self.attitude.state(t, self.attitude_timeout)
                if state != ATTITUDE_IMU:
                    self.unlevelled[f"attitude_{state}"] += 1
                if state == ATTITUDE_STALE and not self._stale_logged:
                    self.get_logger().warning(
                        f"imu/data older than attitude_timeout {self.attitude_timeout:g} s: "
                        "fixes used as if the body were level"
                    )
                self._stale_logged = state == ATTITUDE_STALE
            tilt = self.attitude.tilt(t, self.attitude_timeout)
            z, R = self.converter.to_stabilized(
                m.header.frame_id,
                m.range,
                m.azimuth,
                m.elevation,
                m.range_variance,
                m.azimuth_variance,
                m.elevation_variance,
                self.unknown_variances,
                self.attitude.rotation(t, self.attitude_timeout),
                tilt,
                self._predicted(int(m.target_id)),
                self._relative_height(int(m.target_id), t),
            )
        except validation.Rejected as exc:
            self.rejected[f"measurement_{exc.reason}"] += 1
            return None
        # the levelling error's share of R (to_stabilized: [y*]x Σ_tilt [y*]x^T) and the
        # bearing bias (added to R here) are the same in this robot's fixes for seconds:
        # the relay filter bounds them (relay.SharedErrorBound); the local filters take R
        Rc = None
        if np.any(tilt) and self.converter.needs_attitude(m.header.frame_id):
            Y = skew(z)
            Rc = Y @ tilt @ Y.T
        if self.bearing_bias_sigma > 0.0 and math.isfinite(m.azimuth_variance):
            var_el = m.elevation_variance or self.unknown_variances.elevation_variance
            B = bearing_bias_covariance(
                z, self.bearing_bias_sigma, var_el < ELEVATION_UNMEASURED_VARIANCE
            )
            R = R + B
            Rc = B if Rc is None else Rc + B
        return Measurement(int(m.target_id), z, R, Rc)

    def _relative_height(self, target_id: int, t: float) -> tuple[float, float] | None:
        """(Δz [m], var [m²]) of an identified target above this robot at ``t``, or None."""
        if target_id <= 0 or not self.altitudes.active:
            return None
        return self.altitudes.relative_height(self.robot_id, target_id, t)

    def _predicted(self, target_id: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Position (3,) in {L*} and covariance (3x3) of the heaviest component tracking
        ``target_id`` (None: anonymous or not tracked), for a fix without elevation
        (:meth:`RangeBearingConverter.to_stabilized`)."""
        mix = self.fuser.mixtures.get(target_id) if target_id > 0 else None
        if not mix:
            return None
        best = max(mix, key=lambda tr: tr.w)
        return best.x[:3], best.P[:3, :3]

    @guarded("range_bearing")
    def _on_rb(self, m: RangeBearing) -> None:
        self._budget("measurement")
        if m.observer_id not in (0, self.robot_id):
            self.rejected["measurement_foreign"] += 1
            return
        t = self._time(m.header.stamp, "measurement", late_ok=True)
        if t is None:
            return
        meas = self._measurement(m, t)
        if meas is not None:
            self._release_odometry(t)
            self.fuser.correct(t, [meas])
            self._updated = True

    @guarded("detections")
    def _on_scan(self, msg: RangeBearingArray) -> None:
        self._budget("scan")
        if len(msg.measurements) > self.max_scan_size:
            self.rejected["scan_too_many"] += 1
            return
        t = self._time(msg.header.stamp, "measurement")
        if t is None:
            return
        for m in msg.measurements:  # a detection without a frame is in the scan's frame
            m.header.frame_id = m.header.frame_id or msg.header.frame_id
        ms = [x for x in (self._measurement(m, t) for m in msg.measurements) if x is not None]
        for m in ms:
            m.target_id = 0
        self.fuser.correct_anonymous(t, ms)
        self._updated = self._updated or bool(ms)

    @guarded("odom")
    def _on_odom(self, msg: Odometry) -> None:
        self._budget("odom")
        tw = msg.twist.twist
        v = np.array([tw.linear.x, tw.linear.y, tw.linear.z], dtype=float)
        reason = self.plausible.odometry(v, tw.angular.z, msg.twist.covariance)
        if reason is not None:
            self.rejected[f"odom_{reason}"] += 1
            return
        t = self._time(msg.header.stamp, "odom")
        if t is None:
            return
        if self.robot_id in self.altitudes.altitude_ids:  # own altitude: pose z
            var_z = float(msg.pose.covariance[14])
            z = float(msg.pose.pose.position.z)
            if math.isfinite(var_z) and 0.0 <= var_z < 1e6 and abs(z) < 1e4:
                self.altitudes.update(self.robot_id, t, z, var_z or self.altitude_variance)
        C = np.asarray(msg.twist.covariance, dtype=float).reshape(6, 6)
        var_v = float(np.mean(np.diag(C)[:3])) if np.all(np.diag(C)[:3] > 0) else 0.0
        var_w = float(C[5, 5]) if C[5, 5] > 0 else 0.0
        # the motion time is stamp + odom_latency (like selfloc_node's self_pose stamps),
        # applied once the data time gets there (relloc_fuser.latency)
        self.odom_queue.push(t, (v, float(tw.angular.z), var_v, var_w))
        self._release_odometry(t)

    def _release_odometry(self, now: float) -> None:
        for tm, (v, w, var_v, var_w) in self.odom_queue.release(now):
            self.fuser.odometry(tm, v, w, var_v, var_w)

    @guarded("self_pose")
    def _on_self_pose(self, msg: Odometry) -> None:
        self._budget("pose")
        p = msg.pose.pose.position
        q = msg.pose.pose.orientation
        reason = self.plausible.pose([p.x, p.y, p.z], [q.w, q.x, q.y, q.z], msg.pose.covariance)
        if reason is not None:
            self.rejected[f"pose_{reason}"] += 1
            return
        t = self._time(msg.header.stamp, "pose")
        if t is None:
            return
        self._release_odometry(t)
        try:
            yaw = quat_wxyz_yaw([q.w, q.x, q.y, q.z])
        except ValueError:
            self.rejected["pose_bad_quaternion"] += 1
            return
        C = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        if self.self_pose_mode == "replace":
            frame = msg.header.frame_id if msg.header.frame_id in self.shared_frames else ""
            P3 = C[np.ix_([0, 1, 5], [0, 1, 5])]
            self.fuser.set_navigation_pose(t, np.array([p.x, p.y, yaw]), P3, frame)
            return
        idx = [0, 1, 2, 5]
        P = C[np.ix_(idx, idx)]
        self.fuser.self_pose(t, np.array([p.x, p.y, p.z, yaw]), P)

    @guarded("imu")
    def _on_imu(self, msg: Imu) -> None:
        self._budget("imu")
        q = msg.orientation
        qv = np.array([q.w, q.x, q.y, q.z], dtype=float)
        if self.plausible.quaternion(qv) is not None:
            self.rejected["imu_bad_quaternion"] += 1
            return
        t = stamp_to_sec(msg.header.stamp)
        if not math.isfinite(t):
            self.rejected["imu_bad_stamp"] += 1
            return
        try:
            C = orientation_covariance(msg.orientation_covariance)
        except Rejected as e:
            self.rejected[f"imu_covariance_{e.reason}"] += 1
            return
        qv = qv / np.linalg.norm(qv)
        # thesis §3.3.4, with the tilt error's covariance (rangebearing.tilt_covariance)
        self.attitude.update(t, leveling_rotation(qv), tilt_covariance(qv, C))

    @guarded("tracks")
    def _on_tracks(self, data: bytes | TrackListMsg) -> None:
        """A received list, serialized (the subscription is raw) or as a message.

        Serialized: the leading fields are read without deserializing
        (:func:`~relloc_fuser.core.peek.peek_track_list`) and the intake's cheap
        checks run on them; only a list that passes is deserialized, admitted
        (authenticated, decoded) and queued for the list budget. A flood of large
        forged lists thus costs a few microseconds a list instead of ~60 µs a track.
        """
        now = self._now()
        prechecked = False
        if isinstance(data, TrackListMsg) and data.sender_id == self.robot_id:
            return  # own list, echoed by DDS
        if isinstance(data, bytes | bytearray | memoryview):
            head = peek_track_list(bytes(data))
            if head is not None:
                reason = self.intake.precheck(
                    head.sender_id, head.sequence, head.stamp_sec, head.stamp_nanosec,
                    head.n_tracks, now, len(data),
                )  # fmt: skip
                if reason is not None:
                    self.intake.count(reason)  # "own" (DDS echo) is not counted
                    return
                prechecked = True
        # what passed the cheap checks costs deserialization and an HMAC: topic budget
        try:
            self._budget("tracks")
        except Rejected:
            self.intake.count("rate_exceeded_topic")
            return
        if not isinstance(data, TrackListMsg):
            try:
                msg = deserialize_message(bytes(data), TrackListMsg)
            except Exception:  # rclpy raises several types for bad CDR
                self.intake.count("malformed")
                return
        else:
            msg = data
        if msg.sender_id == self.robot_id:
            return  # own list, echoed by DDS
        try:
            env = signed_list_from_msg(msg)
        except (ValueError, TypeError, OverflowError):
            self.intake.count("malformed")
            return
        f = self.fuser
        # sender outside the neighbourhood: dropped before authentication and decoding
        # (only asks; the neighbourhood changes only with authenticated lists)
        if not f.hood.admit_sender(
            env.sender_id, env.tracks or env.compact, f.mixtures, f.t or 0.0, commit=False
        ):
            return
        got = self.intake.admit(env, now, prechecked)  # authenticated and decoded, or counted
        if isinstance(got, TrackList):
            self.schedule.offer(env.sender_id, got, now)
        self._fuse_due(now)

    def _fuse_due(self, now: float | None = None) -> None:
        """Fuse the queued lists the budget allows now (oldest-waiting sender first)."""
        now = self._now() if now is None else now
        self.lists_waiting_max_age = max(self.lists_waiting_max_age, self.schedule.waiting_age(now))
        for _, lst in self.schedule.due(now):
            self.intake.fuse(lst)  # counts the fuser's rejections by reason

    # -- outputs --------------------------------------------------------------
    def _drain_inputs(self) -> int:
        """Apply every input message already received, in stamp order; their number.

        Called at the start of each publishing tick. rclpy's executor handles a
        ready timer before the ready subscriptions of the same wait and takes one
        message per subscription per wait, so without this a tick that finds inputs
        queued publishes without them and they wait a whole period (bench/latency_dds.py
        set-up, 5 fuser_node processes on 2 loaded cores, 50 Hz: this drain applied
        20-50 % of the fixes). The messages go through the same callbacks as from the
        executor (same checks, counters, clock-jump watch):
        :meth:`relloc_filters.rosinputs.InputStreams.drain`.
        """
        n = self.inputs.drain()
        self.inputs_applied_at_tick += n
        return n

    @guarded("broadcast")
    def _after_batch(self) -> None:
        """After each batch of inputs: the list if its grid time passed, and with
        ``publish_rate`` 0 the estimates if an own measurement was applied."""
        t = self.fuser.t
        if t is not None and t >= self._next_list_t:
            self._fuse_due()
            self._send_list()
        if self._publish_on_update:
            self._publish_if_updated()

    @guarded("broadcast")
    def _on_broadcast_timer(self) -> None:
        """A list only when none left for 1.5 periods (the data time stopped, e.g. no
        odometry: peers still hear us, for the session echo too)."""
        if time.monotonic() - self._sent_at > 1.5 * self.broadcast_period:
            self._broadcast()

    @guarded("broadcast")
    def _broadcast(self) -> None:
        """Apply what is waiting, fuse the due lists, send our list now."""
        self._drain_inputs()
        self._fuse_due()
        self._send_list()

    def _send_list(self) -> None:
        """Seal and publish the list of the current state; the next is due one
        ``broadcast_period`` of data time later, on the grid k / broadcast_rate."""
        t = self.fuser.t
        if t is None:
            return
        self._sent_at = time.monotonic()
        self._next_list_t = (math.floor(t / self.broadcast_period) + 1.0) * self.broadcast_period
        lst = self.fuser.track_list(increments=False)  # fusion=relay: in RelayIncrements
        tracks, base = self.delta.encode(lst)
        if tracks is not lst.tracks:
            lst = replace(lst, tracks=tracks)
        heard = self.intake.heard(self._now())
        env = seal(lst, self.key, self.encoding, base, self.intake.session, heard)
        msg = signed_list_to_msg(env, self.frame)
        if not publish_finite(self, self.tracks_pub, msg, "tracks_out"):
            return
        self.lists_sent += 1
        self.bytes_sent += len(serialize_message(msg))

    @guarded("increments")
    def _on_increments(self, msg: RelayIncrementsMsg) -> None:
        """A peer's increment packet (fusion="relay"): authenticated, unpacked, logged.

        Refusals are counted with the list intake's (``increments_<reason>``);
        duplicates and late increments are the relay filter's counters.
        """
        if msg.sender_id == self.robot_id:
            return  # own packet, echoed by DDS
        try:
            self._budget("increments")
        except Rejected:
            self.intake.count("increments_rate_exceeded")
            return
        k = self.key
        got = increments_from_msg(
            msg, k.secret if k else None, k.key_id if k else 0, self.fuser.increment_known
        )
        if isinstance(got, str):
            self.intake.count(f"increments_{got}")
            return
        self.fuser.receive_increments(got)

    @guarded("increments")
    def _send_increments(self) -> None:
        self._drain_inputs()
        pkt = self.fuser.increment_packet()
        if pkt is None or not pkt.increments:
            return
        k = self.key
        msg = increments_to_msg(pkt, self.frame, k.secret if k else None, k.key_id if k else 0)
        if publish_finite(self, self.inc_pub, msg, "increments_out"):
            self.increments_sent += len(pkt.increments)

    @guarded("publish")
    def _publish_if_updated(self) -> None:
        """After a batch of inputs (``publish_rate`` 0): publish if it applied an own
        measurement (the batch itself was everything waiting: no drain)."""
        if self._updated:
            now = time.monotonic()
            markers = now - self._markers_at >= MARKER_PERIOD_S
            self._emit_estimates(markers)
            if markers:
                self._markers_at = now

    @guarded("publish")
    def _publish_estimates(self) -> None:
        """Publishing tick: apply what is waiting, fuse due lists, publish."""
        self._drain_inputs()
        self._fuse_due()
        self._emit_estimates()

    def _emit_estimates(self, markers: bool = True) -> None:
        """relloc/estimates and the neighbour outputs; relloc/markers if ``markers``."""
        self._updated = False
        if self.fuser.t is None:
            return
        est = self.fuser.estimates()
        t = self.fuser.t
        est_msg = estimates_to_msg(est, self.robot_id, self.frame, t)
        if not publish_finite(self, self.est_pub, est_msg, "estimates"):
            return
        self.outputs.publish(est_msg)
        if not markers:
            return
        ma = MarkerArray()
        for rid, e in sorted(est.items()):
            for k, typ in enumerate((Marker.ARROW, Marker.SPHERE)):
                mk = Marker()
                mk.header.frame_id = self.frame
                mk.header.stamp = sec_to_stamp(t)
                mk.ns = "relloc_tracks" if k == 0 else "relloc_covariance"
                mk.id = rid
                mk.type = typ
                mk.action = Marker.ADD
                mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = map(float, e.x[:3])
                mk.pose.orientation.z = math.sin(0.5 * e.x[3])
                mk.pose.orientation.w = math.cos(0.5 * e.x[3])
                if k == 0:
                    mk.scale.x, mk.scale.y, mk.scale.z = 0.4, 0.08, 0.08
                    mk.color.g, mk.color.a = 1.0 if e.heading_initialized else 0.4, 1.0
                    mk.color.r = 0.0 if e.heading_initialized else 1.0
                else:
                    s = [float(3.0 * math.sqrt(max(e.P[j, j], 1e-12))) * 2.0 for j in range(3)]
                    mk.scale.x, mk.scale.y, mk.scale.z = s[0], s[1], max(s[2], 0.01)
                    mk.color.b, mk.color.a = 1.0, 0.3
                mk.lifetime.sec = 2
                ma.markers.append(mk)
        publish_finite(self, self.marker_pub, ma, "markers")

    @guarded("diagnostics")
    def _diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = f"relloc_fuser: robot{self.robot_id}"
        st.hardware_id = f"robot{self.robot_id}"
        now = self.fuser.t
        kv = [
            KeyValue(key="tracks", value=str(self.fuser.n_tracks())),
            KeyValue(key="lists_sent", value=str(self.lists_sent)),
            KeyValue(key="bytes_sent", value=str(self.bytes_sent)),
            KeyValue(key="inputs_applied_at_tick", value=str(self.inputs_applied_at_tick)),
            KeyValue(key="cpu_s", value=f"{time.process_time():.3f}"),
            KeyValue(
                key="neighbourhood", value=",".join(map(str, sorted(self.fuser.hood.members)))
            ),
            KeyValue(key="lists_waiting", value=str(len(self.schedule))),
            KeyValue(key="lists_waiting_max_age_s", value=f"{self.lists_waiting_max_age:.3f}"),
            KeyValue(key="lists_superseded", value=str(self.schedule.superseded)),
            KeyValue(key="deltas_sent", value=str(self.delta.stats["delta"])),
            KeyValue(key="pd_repaired", value=str(self.intake.decoding["pd_repaired"])),
            KeyValue(key="navigation_frame", value=self.fuser.shared.frame),
            KeyValue(
                key="shared_frame_peers",
                value=",".join(str(r) for r in sorted(self.fuser.shared.peers)),
            ),
        ]
        for what, n in sorted(self.fuser.hood.skipped.items()):
            kv.append(KeyValue(key=f"outside_neighbourhood_{what}", value=str(n)))
        for rid, mix in sorted(self.fuser.mixtures.items()):
            kv.append(KeyValue(key=f"tracks_robot{rid}", value=str(len(mix))))
        q = self.fuser.quarantined_peers()
        kv.append(KeyValue(key="quarantined_peers", value=",".join(str(r) for r in q)))
        for name, n in sorted(self.fuser.shared.counters.items()):
            kv.append(KeyValue(key=f"shared_frame_{name}", value=str(n)))
        if self.fuser.relay is not None:  # increments fused, late (replayed), too late
            for name, n in sorted(self.fuser.relay.counters.items()):  # (dropped), ...
                kv.append(KeyValue(key=f"relay_{name}", value=str(n)))
        for rid, n in sorted(self.fuser.quarantines.items()):
            kv.append(KeyValue(key=f"quarantines_robot{rid}", value=str(n)))
        for rid, n in sorted(self.intake.accepted.items()):
            kv.append(KeyValue(key=f"lists_received_robot{rid}", value=str(n)))
        for rid, lead in sorted(self.intake.offsets.items()):
            if lead > 0.0:
                kv.append(KeyValue(key=f"clock_lead_robot{rid}_s", value=f"{lead:.3f}"))
        kv.append(KeyValue(key="peers_evicted", value=str(self.intake.verifier.evicted)))
        for rid, t in sorted(self.fuser.last_exchange.items()):
            age = (now - t) if now is not None else float("nan")
            kv.append(KeyValue(key=f"last_exchange_robot{rid}_age_s", value=f"{age:.2f}"))
        rej = self.rejected + self.fuser.rejected
        for reason, n in sorted(rej.items()):
            kv.append(KeyValue(key=f"rejected_{reason}", value=str(n)))
        for reason, n in sorted(self.intake.rejected.items()):
            kv.append(KeyValue(key=f"rejected_peer_{reason}", value=str(n)))
        for key, value in callback_guard(self).diagnostic_values().items():
            kv.append(KeyValue(key=key, value=value))
        attitude = self.attitude.state(now, self.attitude_timeout) if now is not None else "none"
        kv.append(KeyValue(key="attitude_source", value=attitude))
        kv.append(KeyValue(key="sensor_mount_source", value=self.converter.mount.source))
        for reason, n in sorted(self.unlevelled.items()):
            kv.append(KeyValue(key=f"unlevelled_{reason}", value=str(n)))
        st.values = kv
        stale = attitude != ATTITUDE_IMU and bool(self.unlevelled)
        ok = bool(self.fuser.mixtures) and not stale
        st.level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        st.message = f"{len(self.fuser.mixtures)} robots tracked" + (
            f"; fixes not levelled (attitude {attitude})" if stale else ""
        )
        publish_diagnostics(self, self.diag_pub, st, self.inputs.status())


def main(args: list[str] | None = None) -> None:
    spin(FuserNode, args)


_ = Parameter  # re-exported type for launch files that set parameters programmatically

if __name__ == "__main__":
    main()
