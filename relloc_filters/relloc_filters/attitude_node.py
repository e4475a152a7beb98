"""attitude_node: AHRS for one robot, RINCF of thesis §4.3.5 (NCF and EKF selectable).

In namespace ``/robotN``:

Subscribes (best-effort, REP 2003; :class:`relloc_filters.rosinputs.InputStreams`:
queues of rate × 2 s, messages waiting together applied in stamp order, lag and
losses per topic in the ``<node>: inputs`` diagnostics entry; polled every
``input_poll_period`` by a thread from a companion node ``attitude_node_inputs``, so a
1 kHz IMU costs no executor wake-up at all; each buffer parsed once, the IMU samples of
one poll filtered together: :meth:`AttitudeService.on_imu_batch`, the compiled RINCF in
one loop, the messages built from one array; results identical to one sample at a time)
    ``imu/data_raw`` (sensor_msgs/Imu) — gyro [rad/s] and accelerometer [m/s²] in the
    IMU frame (its orientation field is ignored); ``imu/mag`` (sensor_msgs/MagneticField)
    — magnetometer [T], same frame. The freshest magnetometer sample within
    ``mag_timeout`` of an IMU stamp is fused with it. Optional ``odom``
    (nav_msgs/Odometry): own body velocity in ``twist.twist.linear`` [m/s] (child frame
    = base_link, assumed to coincide with the IMU frame); with ``odom_compensation``
    the platform acceleration ω × v (+ v̇) is removed from the accelerometer before the
    correction (:mod:`relloc_filters.core.attitude.compensation`). Odometry older than
    ``odom_timeout`` is not used (diagnostics: ``odom_compensation_state``, WARN).
Publishes
    ``imu/data`` (sensor_msgs/Imu, system-default QoS) once per accepted IMU message,
    same header: orientation (x, y, z, w) of the IMU frame in the ENU earth frame
    (x east, y magnetic north, z up); ``orientation_covariance`` row-major 3x3 [rad²] of
    the rotation-vector error about the earth x, y, z axes (all 0 = unknown, for the
    NCF; for the RINCF the error covariance propagated with the applied gain from the
    start-up uncertainty, heading growing while the magnetometer is disturbed,
    :mod:`relloc_filters.core.attitude.covariance`); ``angular_velocity`` = gyro −
    estimated bias; ``linear_acceleration`` = raw.
    With ``publish_tf``: ``/tf`` (tf2_msgs/TFMessage) once per estimate, ``base_frame →
    stabilized_frame`` (``robot{id}/base_link → robot{id}/base_stabilized``, REP 105
    naming; ``{id}`` = ``robot_id``): zero translation and the rotation that removes
    roll and pitch, R_{l,l*} = R_{l*,l}ᵀ of thesis §3.3.4 (the IMU frame is taken as
    base_frame, as for odometry above).
    ``/diagnostics`` at 1 Hz: rate, bias estimate, magnetic disturbance flag, rejection
    counters by reason (``rejected_<imu|mag|odom>_<reason>``, reasons of
    :mod:`relloc_filters.validation`), odometry compensation state, time-jump resets.

Stamps are checked for order on every stream; a jump back by more than
``reset_backwards`` (bag loop, simulator restart) resets the filter (logged, counted
in ``resets_time_jump``). Unset (zero) and malformed stamps (nanosec ≥ 1e9) are
rejected. With ``check_stamps_against_clock`` (default on) stamps more than
``max_stamp_future`` ahead of or ``max_stamp_age`` behind the node clock are rejected,
and inputs while the clock reads 0 (sim time before /clock) are rejected as
``clock_unset``; set it false to replay a bag without ``/clock`` (its stamps are of
another time).

Every callback runs under :func:`relloc_filters.rosutil.guarded` (an unforeseen
exception rejects that message, is counted as ``rejected_<stream>_exception_<Type>``
and logged rate-limited; the node keeps running); each input topic has a rate budget
(``max_input_rate``, ``rejected_<stream>_rate_exceeded``); ``imu/data`` is published
only when all its values are finite (``rejected_imu_data_non_finite_output``).

Gains are computed at start-up from the noise parameters; all logic is in
:mod:`relloc_filters.core.attitude.service`.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from sensor_msgs.msg import Imu, MagneticField

from relloc_filters import cdr, validation
from relloc_filters.core.attitude.compensation import COMPENSATION_MODES, STATE_STALE
from relloc_filters.core.attitude.model import AttitudeNoise
from relloc_filters.core.attitude.service import (
    EXTENSION_PRESETS,
    FILTER_TYPES,
    AttitudeService,
    AttitudeServiceConfig,
    ImuOne,
    ImuRun,
)
from relloc_filters.geometry import (
    quat_wxyz_conjugate,
    quat_wxyz_multiply,
    quat_wxyz_to_xyzw,
    quat_wxyz_yaw,
)
from relloc_filters.node_frames import TfBroadcaster, transform_stamped
from relloc_filters.rangebearing import DEFAULT_BASE_FRAME, DEFAULT_STABILIZED_FRAME, frame_name
from relloc_filters.rosinputs import STREAM_RATE_HZ, InputStreams
from relloc_filters.rosutil import (
    InputBudget,
    callback_guard,
    guarded,
    publish_diagnostics,
    spin,
    stamp_of,
    stamp_reference,
)

_D = ParameterType.PARAMETER_DOUBLE
_B = ParameterType.PARAMETER_BOOL
_S = ParameterType.PARAMETER_STRING
_I = ParameterType.PARAMETER_INTEGER
TESLA_TO_MICROTESLA = 1e6

# noise figures of config/attitude_node.yaml (chosen by cross-validation on BROAD,
# relloc_filters.cv_attitude; test_attitude_fast checks that both agree)
_DEF = AttitudeNoise(
    gyro_noise_density=1.2e-4,
    gyro_bias_random_walk=5e-6,
    acc_noise_density=0.006,
    mag_noise_density=0.05,
    sample_rate=100.0,
    mag_field_norm=50.0,
)
_CFG = AttitudeServiceConfig()
# name: (type, default, description, (lo, hi) or None). All read-only: the gains are
# designed once at start-up. Defaults mirror config/attitude_node.yaml.
PARAMS: dict[str, tuple[int, Any, str, tuple[float, float] | None]] = {
    "filter_type": (_S, _CFG.filter_type, f"one of {FILTER_TYPES}", None),
    "use_mag": (_B, True, "fuse imu/mag (9D); false = 6D", None),
    "mag_timeout": (_D, _CFG.mag_timeout, "[s] max stamp gap IMU-magnetometer", (1e-3, 10.0)),
    "sample_rate": (_D, _DEF.sample_rate, "[Hz] nominal IMU rate of the gain design", (1.0, 1e4)),
    "gyro_noise_density": (_D, _DEF.gyro_noise_density, "[rad/s/sqrt(Hz)]", (1e-7, 1.0)),
    "gyro_bias_random_walk": (_D, _DEF.gyro_bias_random_walk, "[rad/s^2/sqrt(Hz)]", (1e-9, 1.0)),
    "acc_noise_density": (_D, _DEF.acc_noise_density, "[m/s^2/sqrt(Hz)] effective", (1e-6, 10.0)),
    "mag_noise_density": (_D, _DEF.mag_noise_density, "[uT/sqrt(Hz)] effective", (1e-6, 100.0)),
    "mag_field_norm": (_D, _DEF.mag_field_norm, "[uT] earth field for the design", (1.0, 100.0)),
    "mag_dip_deg": (_D, 60.0, "[deg] dip for the design (re-measured at start)", (-89.0, 89.0)),
    "rincf_selective": (_B, _CFG.rincf_selective, "thesis §4.4.4 selective update", None),
    "rincf_high_rate": (_B, _CFG.rincf_high_rate, "p1/p2 high-rate terms (§4.3.5)", None),
    "rincf_acc_heading_compensation": (
        _B,
        _CFG.rincf_acc_heading_compensation,
        "keep accelerometer columns of the heading rows under selective update",
        None,
    ),
    "rincf_extensions": (_S, _CFG.rincf_extensions, f"one of {EXTENSION_PRESETS}", None),
    "odom_compensation": (
        _S,
        _CFG.odom_compensation,
        f"one of {COMPENSATION_MODES}: remove w x v (+ dv/dt) of odom from the accelerometer",
        None,
    ),
    "odom_timeout": (_D, _CFG.odom_timeout, "[s] older odometry is not used", (1e-3, 10.0)),
    "initial_gyro_bias_std": (
        _D,
        _CFG.initial_gyro_bias_std,
        "[rad/s] gyro bias std at start-up (initial covariance of the RINCF)",
        (0.0, 1.0),
    ),
    "check_stamps_against_clock": (
        _B,
        True,
        "reject stamps too far ahead of / behind the node clock (needs a clock matching stamps)",
        None,
    ),
    "max_stamp_future": (_D, _CFG.max_stamp_future, "[s] with the clock check", (1e-3, 1e6)),
    "max_stamp_age": (_D, _CFG.max_stamp_age, "[s] with the clock check", (1e-3, 1e6)),
    "reset_backwards": (
        _D,
        _CFG.reset_backwards,
        "[s] a stamp this far behind the last one resets the filter (bag loop)",
        (1e-3, 1e6),
    ),
    "max_input_rate": (
        _D,
        2000.0,
        "[Hz] per input topic; messages beyond it are rejected (flood protection)",
        (1.0, 1e6),
    ),
    "robot_id": (_I, 1, "id N of this robot ({id} in the frame names)", None),
    "base_frame": (_S, DEFAULT_BASE_FRAME, "body frame (parent of the /tf transform)", None),
    "stabilized_frame": (
        _S,
        DEFAULT_STABILIZED_FRAME,
        "zero-roll-pitch frame (child of the /tf transform, thesis §3.3.4)",
        None,
    ),
    "publish_tf": (_B, False, "broadcast base_frame -> stabilized_frame on /tf", None),
    # 20 ms: a 1 kHz IMU then costs 6.8-9.2 % of a core on the loaded 2-core bench machine
    # (bench/results/attitude_node_load_interleaved.md: 10 ms 12.0 %, 40 ms 7.2 %); the
    # estimates do not depend on it (every sample filtered, stamps kept), only imu/data's
    # delay does
    "input_poll_period": (
        _D,
        0.02,
        "[s] inputs taken (by a thread) and filtered together every this long: adds up to "
        "this much delay to imu/data (0: one executor wake-up per message)",
        (0.0, 0.1),
    ),
}


def _sample(parse: Any, msg: Any) -> cdr.Sample:
    """``parse(msg)`` with a buffer that is no such message rejected as ``malformed``
    (a :class:`cdr.Sample` already parsed by the input layer as it is)."""
    if type(msg) is cdr.Sample:
        return msg
    try:
        return parse(msg)  # type: ignore[no-any-return]
    except (ValueError, struct.error) as exc:
        raise validation.Rejected("malformed", str(exc)) from None


class AttitudeNode(Node):
    """Translates Imu/MagneticField messages to AttitudeService calls and back."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("attitude_node", **kwargs)
        for name, (ptype, default, desc, rng) in PARAMS.items():
            d = ParameterDescriptor(type=ptype, description=desc, read_only=True)
            if rng is not None:
                d.floating_point_range = [FloatingPointRange(from_value=rng[0], to_value=rng[1])]
            self.declare_parameter(name, default, d)
        p = {name: self.get_parameter(name).value for name in PARAMS}
        noise = AttitudeNoise(
            gyro_noise_density=p["gyro_noise_density"],
            gyro_bias_random_walk=p["gyro_bias_random_walk"],
            acc_noise_density=p["acc_noise_density"],
            mag_noise_density=p["mag_noise_density"],
            sample_rate=p["sample_rate"],
            mag_field_norm=p["mag_field_norm"],
            mag_dip=float(np.radians(p["mag_dip_deg"])),
        )
        self.service = AttitudeService(
            AttitudeServiceConfig(
                filter_type=p["filter_type"],
                noise=noise,
                use_mag=p["use_mag"],
                mag_timeout=p["mag_timeout"],
                rincf_selective=p["rincf_selective"],
                rincf_high_rate=p["rincf_high_rate"],
                rincf_acc_heading_compensation=p["rincf_acc_heading_compensation"],
                rincf_extensions=p["rincf_extensions"],
                odom_compensation=p["odom_compensation"],
                odom_timeout=p["odom_timeout"],
                initial_gyro_bias_std=p["initial_gyro_bias_std"],
                max_stamp_future=p["max_stamp_future"],
                max_stamp_age=p["max_stamp_age"],
                reset_backwards=p["reset_backwards"],
            )
        )
        self._clock_check = bool(p["check_stamps_against_clock"])
        rate = float(p["max_input_rate"])
        self._budget = InputBudget({"imu": rate, "mag": rate, "odom": rate})
        self._resets_logged = 0
        fs = noise.sample_rate
        self._gyro_var = noise.gyro_noise_density**2 * fs
        self._acc_var = noise.acc_noise_density**2 * fs
        # constant covariances of the published message, converted once (1 kHz IMUs)
        self._gyro_cov = tuple(float(v) for v in np.eye(3).reshape(9) * self._gyro_var)
        self._acc_cov = tuple(float(v) for v in np.eye(3).reshape(9) * self._acc_var)
        self._q_cov_src: Any = object()  # the covariance array last converted
        self._q_cov: tuple[float, ...] = (0.0,) * 9
        self._q_cov_finite = True
        self._const = np.array([*self._gyro_cov, *self._acc_cov])
        self.pub = self.create_publisher(Imu, "imu/data", 10)
        rid = int(p["robot_id"])
        self.base_frame = frame_name(str(p["base_frame"]), rid)
        self.stabilized_frame = frame_name(str(p["stabilized_frame"]), rid)
        self.tf = TfBroadcaster(self) if p["publish_tf"] else None
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        #: monitored inputs, queues of rate × MAX_STALL_S, waiting messages in stamp order
        self.inputs = InputStreams(self, poll_period=float(p["input_poll_period"]))
        imu_hz = max(fs, STREAM_RATE_HZ["imu"])
        # raw: the serialized bytes (relloc_filters.cdr), parsed once by the input layer
        # (no Python message objects); IMU runs of one poll to _on_imu_batch
        stamp = cdr.sample_seconds
        self.inputs.subscribe(
            Imu,
            "imu/data_raw",
            self._on_imu,
            rate_hz=imu_hz,
            stamp=stamp,
            raw=True,
            parse=cdr.imu_sample,
            batch=self._on_imu_batch,
            batch_tag="imu",
        )
        self.inputs.subscribe(
            MagneticField,
            "imu/mag",
            self._on_mag,
            rate_hz=imu_hz,
            stamp=stamp,
            raw=True,
            parse=cdr.mag_sample,
            batch=self._on_imu_batch,
            batch_tag="mag",
        )
        self.inputs.subscribe(Odometry, "odom", self._on_odom, rate_hz=STREAM_RATE_HZ["odom"])
        self.create_timer(1.0, self._diagnostics)
        self.get_logger().info(
            f"attitude_node: {p['filter_type']} filter, gains designed for {fs:g} Hz"
        )

    def _admit(self, stream: str, msg: Any) -> tuple[float, float | None]:  # odometry
        """Rate budget and stamp form of one input; returns (stamp, reference time)."""
        self._budget.check(stream)
        return stamp_of(msg.header.stamp), self._reference()

    def _reference(self) -> float | None:
        """:func:`stamp_reference`: the node clock (None without the clock check), read
        when the input layer took the messages being applied (one reading per poll),
        else now."""
        if not self._clock_check:
            return None
        now = self.inputs.taken_at
        if now is None:
            return stamp_reference(self, True)
        if now <= 0.0:
            raise validation.Rejected("clock_unset", "node clock not set (use_sim_time, no /clock)")
        return now

    def _log_reset(self) -> None:
        if self.service.resets > self._resets_logged:
            self._resets_logged = self.service.resets
            self.get_logger().warning(
                f"time jumped back (bag loop / sim restart): filter reset #{self.service.resets}"
            )

    @guarded("mag")
    def _on_mag(self, msg: MagneticField | bytes) -> None:
        """One magnetometer sample: a message, or its serialized bytes (the subscription
        is raw, :mod:`relloc_filters.cdr`)."""
        m = _sample(cdr.mag_sample, msg)
        self._budget.check("mag")
        self.service.on_mag(
            validation.stamp_seconds(m.sec, m.nanosec, "stamp"),
            TESLA_TO_MICROTESLA * np.array(m.v1, dtype=float),
            self._reference(),
        )
        self._log_reset()

    @guarded("odom")
    def _on_odom(self, msg: Odometry) -> None:
        t, now = self._admit("odom", msg)
        lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
        self.service.on_odom(t, [lin.x, lin.y, lin.z], [ang.x, ang.y, ang.z], now)
        self._log_reset()

    @guarded("imu")
    def _on_imu(self, msg: Imu | bytes) -> None:
        """One IMU sample (a message or its serialized bytes) in, one imu/data out.

        The output is serialized here (:func:`relloc_filters.cdr.imu_bytes`): same
        header, the estimate, the constant gyro/accelerometer covariances converted
        once; its computed fields are checked for NaN/inf here (header and
        acceleration are the validated input, the orientation covariance is checked
        when it changes).
        """
        m = _sample(cdr.imu_sample, msg)
        self._budget.check("imu")
        t = validation.stamp_seconds(m.sec, m.nanosec, "stamp")
        gyro = np.array(m.v1, dtype=float)
        est = self.service.on_imu(t, gyro, np.array(m.v2, dtype=float), self._reference())
        self._log_reset()
        if est is None:
            return
        self._publish_one(t, m, gyro, est)

    @guarded("imu")
    def _on_imu_batch(self, msgs: list[tuple[str, Any]]) -> None:
        """The IMU and magnetometer messages of one poll (consecutive in stamp order, tag
        ``imu`` or ``mag``): each checked as in :meth:`_on_imu` / :meth:`_on_mag` (a
        rejection counted per message), the clock read once, the accepted samples through
        :meth:`AttitudeService.on_imu_batch`, the messages of a compiled run built from
        one array. Publishes exactly what one :meth:`_on_imu` / :meth:`_on_mag` call per
        message would (``test_attitude_batch``)."""
        guard = callback_guard(self)
        parsed: list[tuple[str, cdr.Sample]] = []
        n_kind = {"imu": 0, "mag": 0}
        Sample = cdr.Sample
        for tag, msg in msgs:
            if type(msg) is Sample:  # parsed by the input layer (as _sample returns it)
                parsed.append((tag, msg))
                n_kind[tag] += 1
                continue
            try:
                parsed.append(
                    (tag, _sample(cdr.imu_sample if tag == "imu" else cdr.mag_sample, msg))
                )
                n_kind[tag] += 1
            except validation.Rejected as exc:
                guard.reject(tag, exc)
        # the rate budgets, as one check per message (the first ones pass)
        n_ok = {tag: self._budget.take(tag, n) for tag, n in n_kind.items()}
        for tag, n in n_kind.items():
            if n_ok[tag] < n:
                rate = self._budget.limiters[tag].max_rate
                over = validation.Rejected("rate_exceeded", f"more than {rate:g} Hz")
                for _ in range(n - n_ok[tag]):
                    guard.reject(tag, over)
        kept: list[tuple[float, cdr.Sample]] = []
        items: list[tuple[Any, ...]] = []
        stamp_seconds = validation.stamp_seconds
        seen = {"imu": 0, "mag": 0}
        for tag, m in parsed:
            seen[tag] += 1
            if seen[tag] > n_ok[tag]:
                continue
            sec, ns = m.sec, m.nanosec
            if type(sec) is int and type(ns) is int and sec > 0 and 0 <= ns < 1_000_000_000:
                t = float(sec) + 1e-9 * float(ns)  # stamp_seconds of a well-formed stamp
            else:
                try:
                    t = stamp_seconds(sec, ns, "stamp")
                except validation.Rejected as exc:
                    guard.reject(tag, exc)
                    continue
            kept.append((t, m))
            if tag == "imu":
                items.append((t, m.v1, m.v2))
            else:
                items.append((t, TESLA_TO_MICROTESLA * np.array(m.v1, dtype=float)))
        if not kept:
            return
        try:
            now = self._reference()
        except validation.Rejected as exc:
            for it in items:
                guard.reject("imu" if len(it) == 3 else "mag", exc)
            return
        for out in self.service.on_imu_batch(items, now):
            if type(out) is ImuRun:
                self._publish_run(out, kept)
            else:
                assert isinstance(out, ImuOne)
                self._log_reset()
                if out.estimate is None:
                    continue
                t, m = kept[out.item]
                try:
                    self._publish_one(t, m, np.array(m.v1, dtype=float), out.estimate)
                except validation.Rejected as exc:  # non-finite state (reset): as _on_imu
                    guard.reject("imu", exc)

    def _publish_run(self, run: ImuRun, kept: list[tuple[float, cdr.Sample]]) -> None:
        """imu/data for every sample of a compiled run: the 37 fields of all of them in
        one array (the same values as :meth:`_publish_one`: finite, checked by the
        service), each message its header bytes + one row."""
        n = len(run.indices)
        F = np.empty((n, 37), dtype="<f8")
        q = run.q_wxyz
        F[:, 0:3] = q[:, 1:4]
        F[:, 3] = q[:, 0]
        covs = run.covariance
        j0 = 0
        while j0 < n:  # rows sharing one covariance array
            c = covs[j0]
            j1 = j0 + 1
            while j1 < n and covs[j1] is c:
                j1 += 1
            F[j0:j1, 4:13] = c.reshape(9)
            j0 = j1
        self._q_cov_src = object()  # the per-message cache: converted afresh next time
        F[:, 13:16] = run.rate
        F[:, 16:25] = self._const[:9]
        F[:, 28:37] = self._const[9:]
        F[:, 25:28] = run.acc  # the samples' own values (validated floats of m.v2)
        tf = self.tf
        head = cdr.imu_head
        handle: Any = getattr(self.pub, "handle", None)
        publish_raw = getattr(handle, "publish_raw", None)
        if publish_raw is None or tf is not None:  # rclpy's Publisher.publish per message
            publish = self.pub.publish
            for j, i in enumerate(run.indices):
                t, m = kept[i]
                publish(head(m.sec, m.nanosec, m.frame_id) + F[j].tobytes())
                if tf is not None:
                    tf.send([self._stabilized_transform(t, q[j])])
            return
        # what Publisher.publish does with bytes (publish_raw under the handle), the
        # handle taken once for the run
        rows = F.tobytes()
        with handle:
            for j, i in enumerate(run.indices):
                m = kept[i][1]
                publish_raw(head(m.sec, m.nanosec, m.frame_id) + rows[296 * j : 296 * j + 296])

    def _publish_one(self, t: float, m: cdr.Sample, gyro: Any, est: Any) -> None:
        """imu/data for one estimate (checked finite here; a non-finite state resets)."""
        x, y, z, qw = quat_wxyz_to_xyzw(est.q_wxyz).tolist()
        cov = est.covariance
        if cov is not self._q_cov_src:  # converted (and checked) when it changes
            self._q_cov_src = cov
            self._q_cov = (0.0,) * 9 if cov is None else tuple(cov.reshape(9).tolist())
            self._q_cov_finite = all(map(math.isfinite, self._q_cov))
        wc = (gyro - est.gyro_bias).tolist()
        if not (self._q_cov_finite and all(map(math.isfinite, (x, y, z, qw, *wc)))):
            # the filter state itself went non-finite: start afresh (counted, logged)
            callback_guard(self).reject(
                "imu_data", validation.Rejected("non_finite_output", "estimate is NaN or inf")
            )
            self._q_cov_src = object()
            self.service.reset()
            self._resets_logged = self.service.resets
            raise validation.Rejected("non_finite_state", "filter state reset")
        fields = (x, y, z, qw, *self._q_cov, *wc, *self._gyro_cov, *m.v2, *self._acc_cov)
        self.pub.publish(cdr.imu_bytes(m.sec, m.nanosec, m.frame_id, fields))
        if self.tf is not None:
            self.tf.send([self._stabilized_transform(t, est.q_wxyz)])

    def destroy_node(self) -> None:
        self.inputs.destroy()  # stops the polling thread first
        super().destroy_node()

    def _stabilized_transform(self, t: float, q_wxyz: Any) -> Any:
        """TransformStamped base_frame → stabilized_frame: the pose of {L*} in {L},
        rotation R_{l,l*} = R_{l*,l}ᵀ = (R_z(ψ)ᵀ R(q))ᵀ, i.e. q̄ ⊗ q_z(ψ) (§3.3.4)."""
        half = 0.5 * quat_wxyz_yaw(q_wxyz)
        q_yaw = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])
        q_tf = quat_wxyz_multiply(quat_wxyz_conjugate(q_wxyz), q_yaw)
        return transform_stamped(t, self.base_frame, self.stabilized_frame, np.zeros(3), q_tf)

    @guarded("diagnostics")
    def _diagnostics(self) -> None:
        with self.inputs.lock:  # the polling thread changes what is read here
            self._diagnostics_locked()

    def _diagnostics_locked(self) -> None:
        s = self.service
        st = DiagnosticStatus()
        st.name = f"{self.get_fully_qualified_name()}: attitude"
        st.hardware_id = "imu"
        values = s.status()
        if s.accepted == 0:
            st.level, st.message = DiagnosticStatus.WARN, "no valid IMU data yet"
        elif s.last is not None and s.last.mag_disturbed:
            st.level, st.message = DiagnosticStatus.WARN, "magnetic disturbance: heading on gyro"
        elif s.compensator.state == STATE_STALE:
            st.level = DiagnosticStatus.WARN
            st.message = "odometry stale: accelerometer uncompensated"
        else:
            st.level, st.message = DiagnosticStatus.OK, "ok"
        callback_guard(self).merge_into(values)
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        publish_diagnostics(self, self.diag_pub, st, self.inputs.status())


def main(args: list[str] | None = None) -> None:
    spin(AttitudeNode, args)


if __name__ == "__main__":
    main()
