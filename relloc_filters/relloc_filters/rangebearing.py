"""One conversion of ``relloc_msgs/RangeBearing`` fixes to the levelled frame (no rclpy).

relative_pose_node (through :class:`~relloc_filters.core.relpose.tracker.RelPoseTracker`)
and fuser_node both turn a polar fix into a Cartesian position with covariance in the
observer's zero-roll-pitch frame {L*} with :class:`RangeBearingConverter`, so that the
same message means the same thing to both estimators.

Frames (REP 103 axes, REP 105 naming; every name is a node parameter with ``{id}``
replaced by the robot id, see :func:`frame_name`):

========================  =====  ==========================================================
``sensor_frame``          {S}    the ultrasonic array (relloc_sensor_driver docs/calibration.md),
                                 default ``robot{id}/relloc_sensor``
``base_frame``            {L}    the body, default ``robot{id}/base_link``
``stabilized_frame``      {L*}   {L} with roll and pitch removed (thesis §3.3.4), same origin,
                                 default ``robot{id}/base_stabilized``
========================  =====  ==========================================================

A fix in ``sensor_frame`` is first moved to {L} with the sensor mounting
(:class:`SensorMount`, from ``/tf_static`` or from parameters), a fix in
``base_frame`` (or with an empty ``frame_id``: the message's "observer body frame")
is levelled with the attitude, y* = R_{l*,l} y, R* = R_{l*,l} R R_{l*,l}ᵀ (thesis
§3.3.4), and a fix already in ``stabilized_frame`` is used as it is. Any other frame
is rejected (reason ``unknown_frame``): a fix in a frame we cannot place must not be
used as if it were in the body.

Variance 0 means "unknown" in the message; :class:`UnknownVariances` then gives the
value. Default figures (the sensor's measured figures, relloc_sensor_driver
docs/calibration.md and config/calibration_default.yaml, thesis §2.3.3):

* range: σ_r = 9.7 mm (eq. 2.1) → 1e-4 m² (10 mm);
* azimuth: σ_AOA = 5.8° → (5.8°)² = 1.02e-2 rad². An unknown variance does not say
  which bearing source produced the fix; the IR bearing (σ_α = 0.3°) would make an
  ultrasonic fix 370× over-confident and gate out good fixes, while assuming the
  ultrasonic figure for an IR fix only wastes information;
* elevation: 25° → 0.19 rad², the driver's figure for a bearing without elevation
  (the planar array does not observe it), for the same reason.

A fix without a measured elevation (the ultrasonic array's azimuth only: the IR marker
outside the camera's image, e.g. a MAV looking down at a ground robot) is placed with the
target's *relative height* when the caller knows it (``height`` of
:meth:`RangeBearingConverter.to_stabilized`, from :class:`AltitudeBook`: the robots'
exchanged altitudes, thesis §2.3.2's height sensors of the aerial robots, and ground robots
at a known height), otherwise at the elevation of the caller's prediction.

Before this module relative_pose_node used 9e-4 m² / 3e-4 rad² and fuser_node
1e-4 m² / 4e-6 rad² for the same message (issue 17).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from relloc_filters import validation
from relloc_filters.geometry import (
    polar_to_cartesian_cov,
    quat_wxyz_from_rpy,
    quat_wxyz_to_rotmat,
    rot_z,
    skew,
)

FloatArray = NDArray[np.float64]

#: [m²] range variance used when a fix reports 0 (σ_r = 9.7 mm, eq. 2.1, rounded to 10 mm)
DEFAULT_RANGE_VARIANCE = 1e-4
#: [rad²] azimuth variance used when a fix reports 0 (ultrasonic AOA σ = 5.8°, eq. 2.3)
DEFAULT_AZIMUTH_VARIANCE = math.radians(5.8) ** 2
#: [rad²] elevation variance used when a fix reports 0 (25°, not observed by the array)
DEFAULT_ELEVATION_VARIANCE = math.radians(25.0) ** 2

#: [rad²] a fix with at least this elevation variance has no measured elevation (the
#: planar ultrasonic array without an IR sighting: the driver reports (25°)²)
ELEVATION_UNMEASURED_VARIANCE = math.radians(20.0) ** 2
#: [rad²] elevation variance of such a fix once placed at a predicted elevation: no
#: information (r × 1 rad of spread across the line of sight), so that it does not
#: confirm the prediction's own height at every fix
ELEVATION_FREE_VARIANCE = 1.0

#: [m²] floor of a relative height's variance (two ground robots at exactly known heights)
MIN_HEIGHT_VARIANCE = 1e-6
#: defaults of the altitude inputs (both nodes' parameters, :class:`AltitudeBook`):
#: [m²] variance of a ground robot's height (1 cm: floor and suspension), [m²] of an
#: altitude whose message gives none (1 cm, a sonar height sensor), [s] farthest an
#: altitude sample may be from a fix's time
DEFAULT_GROUND_HEIGHT_VARIANCE = 1e-4
DEFAULT_ALTITUDE_VARIANCE = 1e-4
DEFAULT_ALTITUDE_TIMEOUT = 0.5

#: default frame names; ``{id}`` is the robot id (:func:`frame_name`)
DEFAULT_BASE_FRAME = "robot{id}/base_link"
DEFAULT_STABILIZED_FRAME = "robot{id}/base_stabilized"
DEFAULT_SENSOR_FRAME = "robot{id}/relloc_sensor"

FRAME_SENSOR = "sensor"
FRAME_BASE = "base"
FRAME_STABILIZED = "stabilized"

ATTITUDE_IMU = "imu/data"
ATTITUDE_NONE = "none"
ATTITUDE_STALE = "stale"


def frame_name(pattern: str, robot_id: int) -> str:
    """``pattern`` with ``{id}`` replaced by ``robot_id`` (``robot{id}/base_link``)."""
    return pattern.replace("{id}", str(int(robot_id)))


@dataclass(frozen=True)
class UnknownVariances:
    """Variances [m², rad², rad²] used for a fix whose message says 0 (unknown)."""

    range_variance: float = DEFAULT_RANGE_VARIANCE
    azimuth_variance: float = DEFAULT_AZIMUTH_VARIANCE
    elevation_variance: float = DEFAULT_ELEVATION_VARIANCE

    def __post_init__(self) -> None:
        for name in ("range_variance", "azimuth_variance", "elevation_variance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"default {name} must be positive and finite, got {v}")


@dataclass(frozen=True)
class FrameNames:
    """The three frames a fix may come in (full names, e.g. ``robot1/base_link``)."""

    base: str = "base_link"
    stabilized: str = "base_stabilized"
    sensor: str = "relloc_sensor"

    @classmethod
    def for_robot(
        cls,
        robot_id: int,
        base: str = DEFAULT_BASE_FRAME,
        stabilized: str = DEFAULT_STABILIZED_FRAME,
        sensor: str = DEFAULT_SENSOR_FRAME,
    ) -> FrameNames:
        """Names of robot ``robot_id`` from ``{id}`` patterns."""
        return cls(
            frame_name(base, robot_id),
            frame_name(stabilized, robot_id),
            frame_name(sensor, robot_id),
        )

    def kind(self, frame_id: str) -> str:
        """FRAME_SENSOR, FRAME_BASE or FRAME_STABILIZED; raises ``Rejected("unknown_frame")``.

        An empty ``frame_id`` is the base frame (the message's "observer body frame").
        """
        f = frame_id.lstrip("/")
        if f in ("", self.base):
            return FRAME_BASE
        if f == self.stabilized:
            return FRAME_STABILIZED
        if f == self.sensor:
            return FRAME_SENSOR
        raise validation.Rejected(
            "unknown_frame",
            f"fix in frame {frame_id!r}; expected {self.sensor!r}, {self.base!r} or "
            f"{self.stabilized!r}",
        )


@dataclass(frozen=True)
class SensorMount:
    """Pose of the sensor frame {S} in the base frame {L}: p_L = R p_S + t.

    ``source`` says where it came from (``"tf"`` or ``"parameters"``), for diagnostics:
    a mounting is never silently assumed.
    """

    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))
    source: str = "parameters"

    @classmethod
    def from_xyz_rpy(
        cls,
        x: float,
        y: float,
        z: float,
        roll: float,
        pitch: float,
        yaw: float,
        source: str = "parameters",
    ) -> SensorMount:
        """Mount from a translation [m] and Z-Y-X Euler angles [rad] (R = Rz Ry Rx)."""
        R = quat_wxyz_to_rotmat(quat_wxyz_from_rpy(roll, pitch, yaw))
        return cls(R, np.array([x, y, z], dtype=float), source)

    @classmethod
    def from_quaternion(
        cls, translation: ArrayLike, q_wxyz: ArrayLike, source: str = "tf"
    ) -> SensorMount:
        """Mount from a translation [m] and a unit quaternion (w, x, y, z)."""
        q = validation.quaternion_wxyz(q_wxyz, "sensor mount rotation", tol=1e-3)
        t = validation.finite_array(translation, "sensor mount translation", (3,))
        return cls(quat_wxyz_to_rotmat(q), t, source)

    def apply(self, y: FloatArray, R: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Position (3,) and covariance (3x3) in {S} → in {L}."""
        return self.rotation @ y + self.translation, self.rotation @ R @ self.rotation.T


def orientation_covariance(value: ArrayLike) -> FloatArray:
    """A sensor_msgs/Imu ``orientation_covariance`` (9 or 3x3 [rad²]) checked for levelling.

    All zeros = unknown (returned as is); first element −1 = "no orientation" (REP 145,
    ``Rejected("bad_value")``); otherwise bounded, symmetric and positive definite
    (``Rejected`` with the reason of :mod:`relloc_filters.validation`).
    """
    C = validation.bounded_array(
        value, "orientation covariance", validation.MAX_COVARIANCE_ENTRY, (3, 3)
    )
    if C[0, 0] == -1.0:
        raise validation.Rejected("bad_value", "imu/data carries no orientation")
    if np.any(C != 0.0):
        C = validation.covariance(C, "orientation covariance", 3, sym_tol=1e-6)
    return C


def tilt_covariance(q_wxyz: ArrayLike, covariance: ArrayLike) -> FloatArray:
    """Covariance (3x3) [rad²] of the levelling error in {L*}, from an attitude's.

    ``covariance``: sensor_msgs/Imu ``orientation_covariance`` as attitude_node
    publishes it, the rotation-vector error δφ about the earth x, y, z axes
    (R̂ = Exp(δφ) R). A body vector y is levelled as ŷ* = R_z(ψ̂)ᵀ R̂ y, with the
    heading ψ = atan2(R₁₀, R₀₀) of the body x axis r₀ = (a, b, c). To first order
    δψ = gᵀδφ, g = (−ca/h², −cb/h², 1), h² = a² + b², so
    δy* = R_z(ψ)ᵀ (δφ − δψ e_z) × y_w = δϑ × y* with δϑ = R_z(ψ)ᵀ (I − e_z gᵀ) δφ:
    the heading error cancels (it turns {L*} with the body) except for the part a
    tilted body's heading picks up from roll and pitch errors. Returns cov(δϑ) = J C Jᵀ.
    An all-zero covariance (unknown) gives zeros: the attitude is then taken as exact,
    as thesis §3.3.4 does.
    """
    C = np.asarray(covariance, dtype=float).reshape(3, 3)
    if not np.any(C):
        return np.zeros((3, 3))
    R = quat_wxyz_to_rotmat(q_wxyz)
    a, b, c = R[:, 0]
    h2 = max(a * a + b * b, 1e-12)  # body x vertical: heading undefined, g bounded
    g = np.array([-c * a / h2, -c * b / h2, 1.0])
    J = rot_z(math.atan2(b, a)).T @ (np.eye(3) - np.outer([0.0, 0.0, 1.0], g))
    S = J @ C @ J.T
    return 0.5 * (S + S.T)


class AttitudeLevel:
    """The last attitude, its levelling rotation R_{l*,l} and tilt covariance, with an age limit.

    :meth:`rotation` gives the rotation to use for data at time ``t``: the last
    attitude's while it is at most ``timeout`` older than ``t``, else identity
    (assumed level: exact for a UGV on flat ground) together with the reason;
    :meth:`tilt` the covariance of its levelling error (:func:`tilt_covariance`).
    """

    def __init__(self) -> None:
        self.R_level: FloatArray = np.eye(3)
        self.tilt_cov: FloatArray = np.zeros((3, 3))
        self.t = -math.inf

    def update(self, t: float, R_level: FloatArray, tilt_cov: FloatArray | None = None) -> None:
        """A new attitude at time ``t`` (the newest one wins): R_{l*,l} and, when known,
        the covariance (3x3) [rad²] of its tilt error in {L*}."""
        if t >= self.t:
            self.R_level = R_level
            self.tilt_cov = np.zeros((3, 3)) if tilt_cov is None else tilt_cov
            self.t = float(t)

    def state(self, t: float, timeout: float) -> str:
        """ATTITUDE_IMU, ATTITUDE_NONE (never received) or ATTITUDE_STALE at time ``t``."""
        if not math.isfinite(self.t):
            return ATTITUDE_NONE
        return ATTITUDE_IMU if t - self.t <= timeout else ATTITUDE_STALE

    def rotation(self, t: float, timeout: float) -> FloatArray:
        """R_{l*,l} for data at ``t`` (identity unless :meth:`state` is ATTITUDE_IMU)."""
        return self.R_level if self.state(t, timeout) == ATTITUDE_IMU else np.eye(3)

    def tilt(self, t: float, timeout: float) -> FloatArray:
        """Tilt error covariance for data at ``t`` (zeros unless ATTITUDE_IMU)."""
        return self.tilt_cov if self.state(t, timeout) == ATTITUDE_IMU else np.zeros((3, 3))


@dataclass
class RangeBearingConverter:
    """Polar fix in one of :class:`FrameNames` → position and covariance in {L*}."""

    frames: FrameNames = field(default_factory=FrameNames)
    mount: SensorMount = field(default_factory=SensorMount)

    def to_stabilized(
        self,
        frame_id: str,
        r: float,
        azimuth: float,
        elevation: float,
        var_r: float,
        var_az: float,
        var_el: float,
        unknown: UnknownVariances,
        R_level: FloatArray,
        tilt_cov: FloatArray | None = None,
        predicted: tuple[FloatArray, FloatArray] | None = None,
        height: tuple[float, float] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """(y (3,) [m], R (3x3) [m²]) in {L*} of a fix (eq. 3.11 → 3.12, §3.3.4).

        Variances 0 are replaced by ``unknown``; ``R_level`` is R_{l*,l} (identity
        when the body is taken as level). ``tilt_cov`` (3x3 [rad²], from
        :func:`tilt_covariance`) adds the levelling error of a levelled fix,
        [y*]× Σ_tilt [y*]×ᵀ: thesis §3.3.4 takes the attitude as exact, but a tilt error
        of 0.4° (a simulated robot's first seconds) moves a fix at 5 m by 3.5 cm
        against a range σ of 1 cm, and both estimators were over-confident by that
        much (issue 15).

        ``predicted``: the target's predicted position (3,) [m] in {L*} and its
        covariance (3x3) [m²], if the caller tracks it. A fix without a measured
        elevation (variance at least :data:`ELEVATION_UNMEASURED_VARIANCE`) is then
        placed at the elevation of that prediction, seen from the sensor, instead of at
        its reported one (0): a slant
        range at elevation 0 puts the target r(1 − cos el) too far horizontally (0.2 m
        at 9 m, el = −11°, a MAV seeing a ground robot), a bias the linearised
        covariance does not cover (hardware-emulation demo: ANEES 270–1600 on the
        pairs seen from the MAV). Its elevation variance becomes at least
        :data:`ELEVATION_FREE_VARIANCE`: kept at (25°)², each fix would confirm the
        prediction's height and the filter's z would collapse on whatever it was. This
        is the converted measurement of a (range, azimuth) sensor linearised at the
        prediction, as an EKF would use it. What linearising leaves out is added: the
        prediction's own elevation error δ (variance σ² from its covariance) splits the
        slant range wrongly by r(1 − cos δ) ≈ rδ²/2 along the line of sight, so that
        direction gets (r σ²/√2)² more variance (a robot whose height is unknown is not
        placed to centimetres by a slant range).

        ``height``: the target's height above the observer in {L*}, (Δz [m], variance
        [m²]), when the caller knows it (:class:`AltitudeBook`). A fix without a measured
        elevation is then a (range, azimuth, relative height) measurement and is placed
        exactly: its elevation is the one at which the slant range reaches Δz
        (:func:`elevation_for_height`), and R = J diag(σ_r², σ_az², σ_Δz²) Jᵀ with J the
        Jacobian of the levelled point in (r, az, Δz). This takes precedence over
        ``predicted``: a prediction's height is only as good as the fixes before it (a MAV
        observing ground robots by ultrasound alone: 1.0-1.7 m RMSE in the
        hardware-emulation demo), the exchanged altitudes are measured.

        Raises ``Rejected`` (``unknown_frame``, ``non_finite``) for a fix that cannot be
        placed.
        """
        kind = self.frames.kind(frame_id)
        var_el = var_el or unknown.elevation_variance
        if height is not None and var_el >= ELEVATION_UNMEASURED_VARIANCE:
            dz, var_dz = float(height[0]), max(float(height[1]), MIN_HEIGHT_VARIANCE)
            if math.isfinite(dz) and math.isfinite(var_dz):
                A, b = self._from_stabilized(kind, R_level)
                y, R = fix_with_height(
                    r,
                    azimuth,
                    dz,
                    var_r or unknown.range_variance,
                    var_az or unknown.azimuth_variance,
                    var_dz,
                    A,
                    b,
                )
                if kind != FRAME_STABILIZED and tilt_cov is not None and np.any(tilt_cov):
                    Y = skew(y)
                    R = R + Y @ tilt_cov @ Y.T
                if not (np.all(np.isfinite(y)) and np.all(np.isfinite(R))):
                    raise validation.Rejected("non_finite", "fix overflows in Cartesian form")
                return y, R
        split_var = 0.0  # [m²] along the line of sight, from the prediction's elevation
        if predicted is not None and var_el >= ELEVATION_UNMEASURED_VARIANCE:
            # the prediction in the fix's frame: q = A p + b
            A, b = self._from_stabilized(kind, R_level)
            q = A @ np.asarray(predicted[0], dtype=float) + b
            P = np.asarray(predicted[1], dtype=float)
            h2 = q[0] * q[0] + q[1] * q[1]
            if np.all(np.isfinite(q)) and np.all(np.isfinite(P)) and h2 > 0.0:
                elevation = math.atan2(q[2], math.sqrt(h2))
                var_el = max(var_el, ELEVATION_FREE_VARIANCE)
                n2 = h2 + q[2] * q[2]  # gradient of the elevation w.r.t. q
                g = np.array([-q[0] * q[2], -q[1] * q[2], h2]) / (n2 * math.sqrt(h2))
                s2 = float(g @ (A @ P @ A.T) @ g)
                split_var = 0.5 * (r * s2) ** 2
        y, R = polar_to_cartesian_cov(
            r,
            azimuth,
            elevation,
            var_r or unknown.range_variance,
            var_az or unknown.azimuth_variance,
            var_el,
        )
        if split_var > 0.0:
            u = y / max(float(np.linalg.norm(y)), 1e-12)
            R = R + split_var * np.outer(u, u)
        if kind == FRAME_SENSOR:
            y, R = self.mount.apply(y, R)
        if kind != FRAME_STABILIZED:
            y, R = R_level @ y, R_level @ R @ R_level.T
            if tilt_cov is not None and np.any(tilt_cov):
                Y = skew(y)
                R = R + Y @ tilt_cov @ Y.T
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(R))):
            raise validation.Rejected("non_finite", "fix overflows in Cartesian form")
        return y, R

    def _from_stabilized(self, kind: str, R_level: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(A (3x3), b (3,)): a point p in {L*} is q = A p + b in the fix's frame ``kind``."""
        A, b = np.eye(3), np.zeros(3)
        if kind != FRAME_STABILIZED:
            A = np.asarray(R_level, dtype=float).T
        if kind == FRAME_SENSOR:
            A, b = self.mount.rotation.T @ A, -self.mount.rotation.T @ self.mount.translation
        return A, b

    def needs_attitude(self, frame_id: str) -> bool:
        """True when a fix in ``frame_id`` is levelled with the attitude."""
        return self.frames.kind(frame_id) != FRAME_STABILIZED


def elevation_for_height(
    r: float, azimuth: float, dz: float, A: FloatArray, b: FloatArray
) -> float:
    """[rad] elevation in the fix's frame at which the point (r, azimuth, el) lies ``dz`` [m]
    above {L*}'s origin, where a point p in {L*} is q = A p + b in the fix's frame.

    p_z = aᵀ(q − b) with a = A e_z (the up axis in the fix's frame), q = r u(az, el):
    m cos el + a_z sin el = s with m = a_x cos az + a_y sin az and s = (dz + aᵀb) / r, so
    el = φ − acos(s / ρ), ρ = hypot(m, a_z), φ = atan2(a_z, m): the root that is
    asin(dz / r) for a level frame. |s| > ρ (a relative height larger than the range,
    e.g. range noise under a robot straight above) is clipped to the nearest elevation.
    """
    a = np.asarray(A, dtype=float) @ np.array([0.0, 0.0, 1.0])
    m = a[0] * math.cos(azimuth) + a[1] * math.sin(azimuth)
    rho = math.hypot(m, a[2])
    s = (dz + float(a @ np.asarray(b, dtype=float))) / max(r, 1e-12)
    return math.atan2(a[2], m) - math.acos(max(-1.0, min(1.0, s / max(rho, 1e-12))))


def fix_with_height(
    r: float,
    azimuth: float,
    dz: float,
    var_r: float,
    var_az: float,
    var_dz: float,
    A: FloatArray,
    b: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Position (3,) [m] in {L*} and covariance (3x3) [m²] of a (range, azimuth, relative
    height) fix: the point at ``r``, ``azimuth`` and :func:`elevation_for_height` in the fix's
    frame (q = A p + b), moved to {L*}; R = J diag(var_r, var_az, var_dz) Jᵀ with J the
    Jacobian of that point in (r, az, Δz) (central differences: the elevation is implicit)."""
    At = np.asarray(A, dtype=float).T
    bb = np.asarray(b, dtype=float)

    def point(rr: float, az: float, h: float) -> FloatArray:
        el = elevation_for_height(rr, az, h, A, bb)
        ce = math.cos(el)
        q = rr * np.array([ce * math.cos(az), ce * math.sin(az), math.sin(el)])
        return At @ (q - bb)

    y = point(r, azimuth, dz)
    steps = (1e-6 * max(r, 1.0), 1e-6, 1e-6 * max(r, 1.0))
    J = np.empty((3, 3))
    for k, hk in enumerate(steps):
        d = np.zeros(3)
        d[k] = hk
        J[:, k] = (
            point(r + d[0], azimuth + d[1], dz + d[2]) - point(r - d[0], azimuth - d[1], dz - d[2])
        ) / (2 * hk)
    R = J @ np.diag([var_r, var_az, var_dz]) @ J.T
    return y, 0.5 * (R + R.T)


class AltitudeBook:
    """Altitudes of the team's robots, for the relative height of a fix (no rclpy).

    A robot in ``altitude_ids`` reports its altitude [m] (the height of its body origin
    above the ground, in a gravity-aligned frame: an aerial robot's height sensor,
    thesis §2.3.2) with :meth:`update`, its own or, communicated, a neighbour's; a robot
    in ``ground_ids`` stands on flat ground with its body origin at ``ground_height``
    (variance ``ground_variance``). :meth:`relative_height` gives the target's height
    above the observer, Δz = h_target − h_observer, both at the fix's time (linear
    interpolation between the samples around it, the nearest one up to ``timeout`` [s]
    away), or None when either is unknown. Samples older than ``history`` [s] behind a
    robot's newest are forgotten.
    """

    def __init__(
        self,
        altitude_ids: Iterable[int] = (),
        ground_ids: Iterable[int] = (),
        ground_height: float = 0.0,
        ground_variance: float = DEFAULT_GROUND_HEIGHT_VARIANCE,
        timeout: float = DEFAULT_ALTITUDE_TIMEOUT,
        history: float = 2.0,
    ) -> None:
        self.altitude_ids = frozenset(int(i) for i in altitude_ids if int(i) > 0)
        self.ground_ids = frozenset(int(i) for i in ground_ids if int(i) > 0)
        both = self.altitude_ids & self.ground_ids
        if both:
            raise ValueError(f"robots {sorted(both)} are in both altitude_ids and ground_ids")
        if not (math.isfinite(ground_height) and math.isfinite(ground_variance)):
            raise ValueError("ground_height and ground_variance must be finite")
        if ground_variance < 0.0 or not timeout >= 0.0 or not history > 0.0:
            raise ValueError("ground_variance, timeout must be >= 0 and history > 0")
        self.ground_height = float(ground_height)
        self.ground_variance = float(ground_variance)
        self.timeout = float(timeout)
        self.history = float(history)
        self._samples: dict[int, deque[tuple[float, float, float]]] = {}

    @property
    def active(self) -> bool:
        """True when some robot's altitude can be known."""
        return bool(self.altitude_ids or self.ground_ids)

    def clear(self) -> None:
        self._samples.clear()

    def update(self, robot_id: int, t: float, z: float, var: float) -> bool:
        """Altitude ``z`` [m] (variance ``var`` [m²] ≥ 0) of ``robot_id`` at ``t`` [s];
        False (ignored) for a robot not in ``altitude_ids`` or a non-finite value."""
        rid = int(robot_id)
        if rid not in self.altitude_ids:
            return False
        if not (math.isfinite(t) and math.isfinite(z) and math.isfinite(var) and var >= 0.0):
            return False
        h = self._samples.setdefault(rid, deque())
        if h and t <= h[-1][0]:
            if t < h[-1][0] - self.history:  # time jumped back (bag loop): start again
                h.clear()
            elif t < h[-1][0]:
                return False  # out of order: the samples around it are kept
            else:
                h.pop()  # same stamp: the newer value wins
        h.append((float(t), float(z), float(var)))
        while h and h[0][0] < t - self.history:
            h.popleft()
        return True

    def altitude(self, robot_id: int, t: float) -> tuple[float, float] | None:
        """(h [m], variance [m²]) of ``robot_id`` at ``t`` [s], or None if unknown."""
        rid = int(robot_id)
        if rid in self.ground_ids:
            return self.ground_height, self.ground_variance
        h = self._samples.get(rid)
        if not h:
            return None
        ts = [s[0] for s in h]
        k = bisect.bisect_left(ts, t)
        if 0 < k < len(h):
            (t0, z0, v0), (t1, z1, v1) = h[k - 1], h[k]
            if t1 - t0 <= 2.0 * self.timeout:
                a = (t - t0) / (t1 - t0)
                return z0 + a * (z1 - z0), max(v0, v1)
        near = min((h[max(k - 1, 0)], h[min(k, len(h) - 1)]), key=lambda s: abs(s[0] - t))
        if abs(near[0] - t) > self.timeout:
            return None
        return near[1], near[2]

    def relative_height(
        self, observer_id: int, target_id: int, t: float
    ) -> tuple[float, float] | None:
        """(Δz = h_target − h_observer [m], variance [m²]) at ``t`` [s], or None."""
        own = self.altitude(observer_id, t)
        other = self.altitude(target_id, t) if own is not None else None
        if own is None or other is None:
            return None
        return other[0] - own[0], max(own[1] + other[1], MIN_HEIGHT_VARIANCE)
