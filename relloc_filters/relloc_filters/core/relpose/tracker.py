"""Per-target bookkeeping behind ``relative_pose_node`` (no rclpy).

:class:`RelPoseTracker` owns one filter per target id, created on the first
detection and dropped after ``drop_after`` seconds without a fix. It

* validates every input with :mod:`relloc_filters.validation` (finite
  numbers, positive range, non-negative variances, unit quaternions,
  symmetric positive-definite covariances where one is given, stamps in
  order and, when the caller passes its clock as ``now``, neither in the
  future nor too old) and counts rejections as ``<stream>_<reason>`` in
  :attr:`RelPoseTracker.rejected` — a rejected input never reaches a filter;
* resets cleanly when time jumps back (bag loop, simulator restart): a stream
  whose stamps fall more than ``reset_backwards`` behind its last accepted one,
  confirmed by ``reset_confirm`` consecutive samples, drops every target,
  the own-motion history and the attitude (:attr:`RelPoseTracker.resets`);
* levels body-frame quantities with the attitude (thesis §3.3.4):
  y* = R_{l*,l} y, R* = R_{l*,l} R R_{l*,l}ᵀ, v_l* = R_{l*,l} v_l,
  ω_l* = (R_{l*,l} ω_l)_z; with no attitude received it assumes the body is
  level and says so (:attr:`RelPoseTracker.attitude_source`);
* converts polar fixes with the conversion shared with fuser_node,
  :class:`relloc_filters.rangebearing.RangeBearingConverter` (eq. 3.11 → 3.12; the
  fix's frame decides: sensor frame → mounting then levelling, base frame →
  levelling, stabilized frame → as is; variance 0 meaning "use the configured
  default", whose defaults are the sensor's measured figures); a fix without a measured
  elevation (ultrasonic azimuth only) is placed with the target's height relative to the
  observer when both altitudes are known (``altitude_ids``: :meth:`RelPoseTracker.on_altitude`,
  the robot's own or a neighbour's exchanged altitude; ``ground_ids``: on the ground at
  ``ground_height``), else at the elevation of the target's prediction;
* applies the non-holonomic pseudo-measurement v_iy = 0 with every fix when
  configured (Table 3.3 note 1) and communicated target velocities when they
  arrive;
* has a motion model per target: targets in ``holonomic_target_ids`` (MAVs,
  which move sideways) get no v_iy = 0 pseudo-measurement and no forward-motion
  initialisation; their heading is observable only with communicated target
  velocities (S1/S3, Table 3.3), which then also initialise it (velocity of the
  line fit in the observer frame against the communicated body velocity);
* bounds its state against floods (issue 20): every value is checked against the
  plausibility bounds of :mod:`relloc_filters.validation` beside finiteness; at most
  ``max_targets`` filters (a new id evicts the longest-silent target once it is
  LOST, else it is rejected as ``range_bearing_too_many_targets``) and
  ``max_pending`` initialisation windows (the one with the fewest sightings is
  evicted); first sightings
  older than the own-motion history window (or than its oldest odometry) expire, so
  a start only uses sightings that the observer's own motion history covers; no
  filter is predicted over more than ``max_prediction_gap`` (its target is dropped);
* classifies observability per target (:mod:`relloc_filters.core.observability`,
  ``Availability.nonholonomic`` per target) and derives the published status:
  TRACKING needs the heading σ below ``converged_heading_std`` *and* Table 3.3's
  condition met, read on the estimate with its uncertainty (without a communicated
  velocity, S2-Star needs the forward speed beyond twice its σ);
* starts a target's heading only from motion its fixes show (issue 14): a Lemma-3
  line fit gives a heading only when the fitted speed is significant (twice its σ,
  which comes from the fixes' covariances as well as the residuals); otherwise the
  track starts at θ̂ = 0 with the uniform variance π²/3 as a *consider* state (no
  correction changes it, so its variance cannot collapse on linearisation artefacts;
  communicated velocities are held), and the heading comes from a fit over the
  fixes that follow (``heading_reinitialisations``) once the target moves.

All times are data times [s] (message stamps). Events may arrive out of
order within ``buffer_horizon`` (rewind and replay,
:class:`~relloc_filters.core.relpose.buffer.TimeOrderedFilter`); older ones
are rejected and counted.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from relloc_filters import validation
from relloc_filters.core.observability import Availability, ObservabilityReport, classify
from relloc_filters.core.relpose.base import NoiseModel, RelPoseFilter, initial_state
from relloc_filters.core.relpose.buffer import TimeOrderedFilter
from relloc_filters.geometry import (
    leveling_rotation,
    rot_z,
    wrap_angle,
)
from relloc_filters.rangebearing import (
    ATTITUDE_IMU,
    ATTITUDE_NONE,
    DEFAULT_ALTITUDE_TIMEOUT,
    DEFAULT_ALTITUDE_VARIANCE,
    DEFAULT_AZIMUTH_VARIANCE,
    DEFAULT_ELEVATION_VARIANCE,
    DEFAULT_GROUND_HEIGHT_VARIANCE,
    DEFAULT_RANGE_VARIANCE,
    AltitudeBook,
    AttitudeLevel,
    RangeBearingConverter,
    UnknownVariances,
    orientation_covariance,
    tilt_covariance,
)

FloatArray = NDArray[np.float64]

STATUS_CONVERGING = 0
STATUS_TRACKING = 1
STATUS_UNOBSERVABLE = 2
STATUS_LOST = 3
FILTER_TYPES = ("iekf", "ekf", "ssiekf", "se3")
#: TrackerConfig fields that :meth:`RelPoseTracker.reconfigure` may change while tracking
#: (read at every input/output, or pushed to the filters); the others shape state that
#: exists (filter type, process noise, buffers, windows) and are fixed at start-up.
LIVE_FIELDS = (
    "default_range_variance",
    "default_azimuth_variance",
    "default_elevation_variance",
    "nonholonomic",
    "nonholonomic_variance",
    "initial_speed",
    "initial_speed_variance",
    "init_min_speed",
    "lost_after",
    "drop_after",
    "gate_chi2",
    "reinit_after_gated",
    "converged_heading_std",
    "converged_position_std",
    "odom_timeout",
    "attitude_timeout",
    "target_velocity_timeout",
)


@dataclass
class TrackerConfig:
    """Parameters of the tracker (the node's parameters, same names and units)."""

    filter_type: str = "iekf"
    process_noise: tuple[float, ...] = (1e-3, 1e-3, 1e-3, 1e-4, 0.02, 0.02, 2e-3, 0.05)
    # variance 0 in a fix = unknown: the sensor's measured figures (relloc_filters.rangebearing)
    default_range_variance: float = DEFAULT_RANGE_VARIANCE
    default_azimuth_variance: float = DEFAULT_AZIMUTH_VARIANCE
    default_elevation_variance: float = DEFAULT_ELEVATION_VARIANCE
    nonholonomic: bool = True
    nonholonomic_variance: float = 1e-4
    # Targets that move holonomically (MAVs): v_iy = 0 is not applied to them and
    # they get no forward-motion initialisation, whatever ``nonholonomic`` says.
    # Ids <= 0 are ignored (the node's [0] = none).
    holonomic_target_ids: tuple[int, ...] = ()
    # Relative height of a fix without measured elevation (relloc_filters.rangebearing
    # AltitudeBook): robots whose altitude [m] above the ground arrives (own odometry or a
    # neighbour's, pose z in a gravity-aligned frame whose origin is on the ground), and
    # robots standing on flat ground with their body origin at ground_height [m]
    # (variance ground_height_variance [m²]). Ids <= 0 are ignored.
    altitude_ids: tuple[int, ...] = ()
    ground_ids: tuple[int, ...] = ()
    ground_height: float = 0.0
    ground_height_variance: float = DEFAULT_GROUND_HEIGHT_VARIANCE
    altitude_variance: float = DEFAULT_ALTITUDE_VARIANCE  # [m²] of an altitude given as 0
    altitude_timeout: float = DEFAULT_ALTITUDE_TIMEOUT  # [s] farther from a fix: not used
    initial_speed: float = 0.0
    initial_speed_variance: float = 1.0
    init_window: float = 1.0
    init_min_speed: float = 0.1
    buffer_horizon: float = 0.5
    lost_after: float = 2.0
    drop_after: float = 10.0
    # Gross-outlier gate on the position NIS (3 dof): identified clutter and multipath
    # must not reach the filter. 100 = a 10σ innovation. A statistical 99.9 % gate
    # (16.3) rejects true fixes whenever a target manoeuvres faster than the
    # constant-velocity model predicts (thesis §4.4.1 case 3: 40 of 314 true fixes
    # gated, and the filter lost the target); manoeuvre errors stay below ~50 there
    # while clutter in demo_3robots is metres off (NIS in the thousands).
    gate_chi2: float = 100.0
    reinit_after_gated: int = 5  # consecutive gated fixes after which a target restarts; 0 = never
    converged_heading_std: float = 0.35
    converged_position_std: float = 0.5
    odom_timeout: float = 0.5
    attitude_timeout: float = 1.0
    target_velocity_timeout: float = 2.0
    speed_eps: float = 0.05
    distance_eps: float = 0.1
    ssiekf_parameters: tuple[float, ...] = (0.135, 25.44, 0.092, 7.888, 0.114)
    ssiekf_dt: float = 0.05
    max_stamp_future: float = 0.5
    max_stamp_age: float = 5.0
    reset_backwards: float = 2.0
    reset_confirm: int = 3
    # flood bounds (issue 20): filters, pending initialisation windows, fixes per window,
    # longest prediction [s] (a longer silence drops the target, whatever drop_after says)
    max_targets: int = 64
    max_pending: int = 64
    max_pending_fixes: int = 256
    max_prediction_gap: float = 30.0

    def __post_init__(self) -> None:
        if self.filter_type not in FILTER_TYPES:
            raise ValueError(f"filter_type must be one of {FILTER_TYPES}, got {self.filter_type!r}")
        if len(self.process_noise) != 8 or min(self.process_noise) < 0.0:
            raise ValueError("process_noise needs 8 non-negative PSDs")
        for name in (
            "default_range_variance",
            "default_azimuth_variance",
            "default_elevation_variance",
            "nonholonomic_variance",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive")
        ids = tuple(sorted({int(i) for i in self.holonomic_target_ids if int(i) > 0}))
        if any(i > 65535 for i in ids):
            raise ValueError("holonomic_target_ids must be robot ids 1..65535 (0 = none)")
        self.holonomic_target_ids = ids
        for name in ("altitude_ids", "ground_ids"):
            got = tuple(sorted({int(i) for i in getattr(self, name) if int(i) > 0}))
            if any(i > 65535 for i in got):
                raise ValueError(f"{name} must be robot ids 1..65535 (0 = none)")
            setattr(self, name, got)
        if set(self.altitude_ids) & set(self.ground_ids):
            raise ValueError("a robot cannot be in both altitude_ids and ground_ids")
        if not (self.ground_height_variance >= 0.0 and self.altitude_variance > 0.0):
            raise ValueError("ground_height_variance must be >= 0, altitude_variance > 0")
        if not (math.isfinite(self.ground_height) and self.altitude_timeout >= 0.0):
            raise ValueError("ground_height must be finite, altitude_timeout >= 0")
        for name in ("max_targets", "max_pending", "max_pending_fixes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1")
        if not self.max_prediction_gap > 0.0:
            raise ValueError("max_prediction_gap must be > 0")

    @property
    def history_window(self) -> float:
        """[s] own-motion (odometry) history kept for initialisation windows; pending
        first sightings older than this (behind the newest fix) expire."""
        return 2.0 * self.init_window + 1.0

    @property
    def drop_limit(self) -> float:
        """[s] silence after which a target's filter is dropped before it is predicted."""
        return min(self.drop_after, self.max_prediction_gap)

    def nonholonomic_for(self, target_id: int) -> bool:
        """True if v_iy = 0 holds for ``target_id`` (constraint on, target not holonomic)."""
        return self.nonholonomic and int(target_id) not in self.holonomic_target_ids


@dataclass
class TargetEstimate:
    """One row of the output (a RelativePose message before translation).

    Attributes:
        target_id: robot id; x: (8,) (p, θ, v_i, ω_i); P: (8, 8) Euclidean covariance;
        pose_cov6: (6, 6) over (x, y, z, roll, pitch, yaw), 0 where not estimated;
        twist_cov6: (6, 6) over (vx, vy, vz, wx, wy, wz); q_wxyz: orientation of
        {I*} (or {I} for se3) in {L*}; status: STATUS_*; report: observability.
    """

    target_id: int
    x: FloatArray
    P: FloatArray
    pose_cov6: FloatArray
    twist_cov6: FloatArray
    q_wxyz: FloatArray
    status: int
    report: ObservabilityReport


@dataclass
class _Track:
    buf: TimeOrderedFilter
    last_fix: float
    last_velocity: float = -math.inf
    gated_in_row: int = 0


_IDX6 = [0, 1, 2, 5]
# own-motion history entries kept at most (odometry at 200 Hz over a 3 s window is 600;
# under an odometry flood only the newest are kept and pending sightings older than the
# oldest kept entry expire)
_MAX_U_HIST = 4096


#: a window's fitted speed must exceed this many of its standard deviations to give a
#: heading (Lemma 3 needs v_ix ≠ 0; a speed within the fit noise gives a random chord
#: direction), and the target's estimated forward speed must exceed its σ this many times
#: for S2-Star to count as observable when the status is derived
_SPEED_SIGMAS = 2.0
#: [rad²/s²] prior variance of a new target's turn rate (initial_state's default)
_VAR_OMEGA0 = 0.25


def _position_of(f: TimeOrderedFilter) -> tuple[FloatArray, FloatArray]:
    """Relative position (3,) and its covariance (3x3) of a filter's current state."""
    return f.filter.state()[:3], f.filter.covariance()[:3, :3]


def _line_fit(
    ts: FloatArray,
    q: FloatArray,
    Rs: list[FloatArray],
    poses: list[tuple[FloatArray, float]],
) -> tuple[FloatArray, FloatArray, float]:
    """Least-squares velocity ``w`` (3,) [m/s] of fixes ``q`` (n, 3) at ``ts`` (n,), all in
    {L*}(ts[0]); its horizontal covariance Σ_w (2, 2) [m²/s²]; horizontal speed [m/s].

    Σ_w = Σ_k tc_k² R_k / (Σ_k tc_k²)² from the fixes' own covariances ``Rs`` (3, 3), rotated
    into {L*}(ts[0]) with the observer yaw of ``poses`` (a camera's range and bearing
    errors differ by an order of magnitude: a target crossing the line of sight shows its
    direction far better than one moving along it), scaled up by the variance of unit
    weight of the residuals (χ² / 2(n − 2)) when they scatter more than the R_k say.
    """
    tc = ts - ts.mean()
    stt = float(tc @ tc)
    w = (tc @ (q - q.mean(axis=0))) / stt  # least-squares slope [m/s]
    res = q - q.mean(axis=0) - np.outer(tc, w)
    # R_k in {L*}(ts[0]): horizontal block of rot_z(ψ_k) R_k rot_z(ψ_k)ᵀ, all k at once
    psi = np.array([pose[1] for pose in poses], dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    rot = np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)
    Rl = rot @ np.asarray(Rs, dtype=float)[:, :2, :2] @ rot.transpose(0, 2, 1)
    Sigma = np.einsum("k,kij->ij", tc**2, Rl)
    r2 = res[:, :2]
    chi2 = float(np.sum(r2 * np.linalg.solve(Rl, r2[..., None])[..., 0]))
    Sigma /= stt**2
    if len(ts) > 2:
        Sigma *= max(1.0, chi2 / (2.0 * (len(ts) - 2)))
    return w, Sigma, math.hypot(float(w[0]), float(w[1]))


def _cap_unknown_heading(f: RelPoseFilter) -> None:
    """Bound the variance of a consider heading (``f.consider_heading``) at π²/3.

    Nothing corrects a consider heading, so the process noise and the turn-rate
    uncertainty make its variance grow without bound (5–6 rad σ on MRCLAM after a
    minute), while the error of a wrapped angle about which nothing is known has the
    second moment of the uniform distribution on (−π, π], π²/3. Row and column θ of the
    covariance are scaled by √(π²/3 / P_θθ) (a congruence: P stays positive
    semi-definite, correlations are kept); in the filters' native coordinates the θ row
    is the same as in the Euclidean ones (``model.euclidean_from_invariant``).
    """
    P = getattr(f, "P", None)
    if not f.consider_heading or P is None:
        return
    cap = math.pi**2 / 3.0
    if P[3, 3] > cap:
        s = math.sqrt(cap / P[3, 3])
        P[3, :] *= s
        P[:, 3] *= s


def make_filter(cfg: TrackerConfig, t: float, x0: FloatArray, P0: FloatArray) -> RelPoseFilter:
    """The filter selected by ``cfg.filter_type`` initialised at (x0, P0)."""
    noise = NoiseModel(q=np.array(cfg.process_noise))
    gate = cfg.gate_chi2 if cfg.gate_chi2 > 0.0 else None
    if cfg.filter_type == "iekf":
        from relloc_filters.core.relpose.iekf import Iekf25

        return Iekf25(t, x0, P0, noise, gate)
    if cfg.filter_type == "ekf":
        from relloc_filters.core.relpose.ekf import Ekf25

        return Ekf25(t, x0, P0, noise, gate)
    if cfg.filter_type == "ssiekf":
        from relloc_filters.core.relpose.ssiekf import GainParameters, SsIekf25

        return SsIekf25(
            t,
            x0,
            P0,
            GainParameters.from_sequence(cfg.ssiekf_parameters),
            dt=cfg.ssiekf_dt,
            q=noise.q,
        )
    from relloc_filters.core.relpose.se3 import Se3Iekf

    return Se3Iekf.from_planar(t, x0, P0, noise, gate)


class RelPoseTracker:
    """One filter per target id; see the module docstring."""

    def __init__(
        self,
        config: TrackerConfig | None = None,
        converter: RangeBearingConverter | None = None,
        observer_id: int = 0,
    ) -> None:
        """``observer_id``: this robot's id, for the relative height of fixes without a
        measured elevation (0: unknown, not used)."""
        self.cfg = config or TrackerConfig()
        self.observer_id = int(observer_id)
        #: frames and sensor mounting of the fixes (default: every fix in the base frame)
        self.converter = converter or RangeBearingConverter()
        self.rejected: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self.resets = 0
        c = self.cfg
        self.guards = {
            name: validation.StampGuard(
                max_future=c.max_stamp_future,
                max_age=c.max_stamp_age,
                reset_backwards=c.reset_backwards,
                reset_confirm=c.reset_confirm,
                # fixes and velocities may come out of order (the buffer replays them)
                allow_out_of_order=name in ("range_bearing", "target_velocity"),
            )
            for name in ("attitude", "odom", "range_bearing", "target_velocity")
        }
        self._start()

    def _start(self) -> None:
        """(Re)initialise all estimation state; counters survive."""
        self.tracks: dict[int, _Track] = {}
        self.attitude = AttitudeLevel()
        self._last_odom_t = -math.inf
        self.u = np.zeros(4)
        self.w_l3 = np.zeros(3)
        self.latest_t = -math.inf
        self._pending: dict[int, list[tuple[float, FloatArray, FloatArray]]] = {}
        # fixes of tracks started without a heading, for its later fit (_reinit_heading)
        self._heading_windows: dict[int, list[tuple[float, FloatArray, FloatArray]]] = {}
        #: own-motion history (t, u from t on, observer position (3,) and yaw at t in
        #: the frame it had at the first sample): the pose at each sample is integrated
        #: once, when the sample arrives, so an own pose at any time is one step from
        #: its sample (:meth:`_own_poses`)
        self._u_hist: deque[tuple[float, FloatArray, FloatArray, float]] = deque(maxlen=_MAX_U_HIST)
        # communicated velocities (t, v (3) in {I*}, ω, var of v along x, y) of
        # holonomic targets, kept for their initialisation (also before their first fix)
        self._v_hist: dict[int, deque[tuple[float, FloatArray, float, float]]] = {}
        c = self.cfg
        self.altitudes = AltitudeBook(
            c.altitude_ids,
            c.ground_ids,
            c.ground_height,
            c.ground_height_variance,
            c.altitude_timeout,
            history=max(2.0, 2.0 * c.buffer_horizon),
        )

    def reconfigure(self, **changes: object) -> TrackerConfig:
        """Change :data:`LIVE_FIELDS` of the configuration while tracking.

        The new configuration is validated as a whole (``TrackerConfig.__post_init__``,
        ValueError on a bad value, nothing changed); a new ``gate_chi2`` also applies to
        the filters of existing targets (and to their replay snapshots). The other live
        fields are read at every input or output. Returns the new configuration.
        """
        fixed = sorted(set(changes) - set(LIVE_FIELDS))
        if fixed:
            raise ValueError(f"not changeable while tracking: {', '.join(fixed)}")
        new = dataclasses.replace(self.cfg, **changes)  # type: ignore[arg-type]
        if "gate_chi2" in changes:
            gate = new.gate_chi2 if new.gate_chi2 > 0.0 else None
            for tr in self.tracks.values():
                tr.buf.filter.gate = gate
                for entry in tr.buf._entries:
                    entry.snapshot.gate = gate
        self.cfg = new
        return new

    def reset(self, stream: str | None = None) -> None:
        """Drop every target and own-motion input (time jumped back on ``stream``)."""
        for name, g in self.guards.items():
            if name != stream:
                g.forget()
        self._start()
        self.resets += 1

    # -------------------------------------------------------------- inputs
    def _reject(self, reason: str) -> bool:
        self.rejected[reason] += 1
        return False

    def _stamp(self, stream: str, t: float, now: float | None) -> bool:
        """Time checks of ``stream`` (after its values passed); False if rejected."""
        try:
            if self.guards[stream].check(t, now) == "reset":
                self.reset(stream)
        except validation.Rejected as e:
            return self._reject(f"{stream}_{e.reason}")
        return True

    def on_attitude(
        self,
        t: float,
        q_wxyz: ArrayLike,
        covariance: ArrayLike | None = None,
        now: float | None = None,
    ) -> bool:
        """Own attitude (body {L} in a level frame) for levelling; returns False if rejected.

        ``covariance``: optional 3x3 [rad²] (sensor_msgs/Imu orientation_covariance);
        all zeros = unknown (accepted), first element −1 = "no orientation" (rejected),
        otherwise it must be symmetric positive definite.
        """
        try:
            q = validation.quaternion_wxyz(q_wxyz, "attitude quaternion", tol=1e-2)
            C = None if covariance is None else orientation_covariance(covariance)
        except validation.Rejected as e:
            return self._reject(f"attitude_{e.reason}")
        if not self._stamp("attitude", t, now):
            return False
        tilt = None if C is None else tilt_covariance(q, C)
        self.attitude.update(float(t), leveling_rotation(q), tilt)
        self.accepted["attitude"] += 1
        return True

    def _leveling(self, t: float) -> FloatArray:
        """R_{l*,l} to use at data time ``t``: the last attitude while it is younger than
        ``attitude_timeout``, else identity (IMU silent: assumed level, thesis §3.3.4 with
        roll = pitch = 0, which is exact for a UGV on flat ground)."""
        return self.attitude.rotation(t, self.cfg.attitude_timeout)

    @property
    def attitude_source(self) -> str:
        """What levels the fixes at the newest data time (reported in diagnostics)."""
        state = self.attitude.state(self.latest_t, self.cfg.attitude_timeout)
        if state == ATTITUDE_NONE:
            return "assumed level (no imu/data received)"
        if state != ATTITUDE_IMU:
            age = self.latest_t - self.attitude.t
            return f"stale imu/data (last {age:.1f} s ago): assumed level"
        return "imu/data"

    def on_odom(
        self,
        t: float,
        v_body: ArrayLike,
        w_body: ArrayLike,
        covariance: ArrayLike | None = None,
        now: float | None = None,
    ) -> bool:
        """Own body velocity [m/s] and angular rate [rad/s] (odometry twist).

        ``covariance``: optional 6x6 twist covariance (vx, vy, vz, wx, wy, wz) row-major;
        all-zero rows mean "not measured" (planar wheel odometry), the rest must be
        symmetric positive definite. Not used by the filters (own inputs are exact in
        the thesis' model), only checked.
        """
        try:
            v = validation.bounded_array(v_body, "odometry velocity", validation.MAX_SPEED, (3,))
            w = validation.bounded_array(
                w_body, "odometry angular velocity", validation.MAX_ANGULAR_RATE, (3,)
            )
            if covariance is not None:
                C = validation.bounded_array(
                    covariance, "twist covariance", validation.MAX_COVARIANCE_ENTRY, (6, 6)
                )
                validation.covariance(C, "twist covariance", 6, allow_zero_rows=True, sym_tol=1e-6)
        except validation.Rejected as e:
            return self._reject(f"odom_{e.reason}")
        if not self._stamp("odom", t, now):
            return False
        t = float(t)
        if t < self._last_odom_t:  # equal stamps pass the guard; keep the input monotone
            return self._reject("odom_time_backwards")
        self._last_odom_t = t
        L = self._leveling(t)
        v_s = L @ v
        w_s = L @ w
        self.u = np.array([v_s[0], v_s[1], v_s[2], w_s[2]])
        self.w_l3 = w_s
        if self._u_hist:
            t0, u0, p0, psi0 = self._u_hist[-1]
            p, psi = self._advance_own(p0, psi0, u0, t - t0)
        else:
            p, psi = np.zeros(3), 0.0
        self._u_hist.append((t, self.u.copy(), p, psi))
        while self._u_hist and self._u_hist[0][0] < t - self.cfg.history_window:
            self._u_hist.popleft()
        self.latest_t = max(self.latest_t, t)
        self._expire(t)
        for tr in self.tracks.values():
            if not tr.buf.set_input(t, self._input()):
                self.rejected["odom_too_old"] += 1
        self.accepted["odom"] += 1
        return True

    def _expire(self, t: float) -> None:
        """Drop targets silent for more than ``drop_after`` at data time ``t`` before an
        input at ``t`` would predict them over the gap (after a jump forward of the
        stamps, e.g. a garbage stamp, that prediction would take gap/max_step steps)."""
        limit = self.cfg.drop_limit
        for tid in [k for k, tr in self.tracks.items() if t - tr.last_fix > limit]:
            del self.tracks[tid]
            self.accepted["dropped_silent"] += 1
        self._expire_pending(t)

    def _expire_pending(self, t: float) -> None:
        """Forget initialisation windows whose newest sighting is older than the
        own-motion history window at data time ``t`` (``pending_expired``)."""
        horizon = t - self.cfg.history_window
        for tid in [k for k, pend in self._pending.items() if pend and pend[-1][0] < horizon]:
            del self._pending[tid]
            self.accepted["pending_expired"] += 1
        for tid in [k for k in self._heading_windows if k not in self.tracks]:
            del self._heading_windows[tid]

    def _room_for_target(self, t: float) -> bool:
        """True if a new target may get a filter (or a pending window): below
        ``max_targets``, or after evicting the longest-silent target that is LOST
        (silent > ``lost_after``) at data time ``t`` (``targets_evicted``)."""
        if len(self.tracks) < self.cfg.max_targets:
            return True
        oldest = min(self.tracks, key=lambda k: self.tracks[k].last_fix, default=None)
        if oldest is not None and t - self.tracks[oldest].last_fix > self.cfg.lost_after:
            del self.tracks[oldest]
            self.accepted["targets_evicted"] += 1
            return True
        return False

    def _input(self) -> FloatArray:
        """(v_l, ω_l) for the 2.5D filters; (v_l, ω_l (3)) for the SE(3) IEKF."""
        if self.cfg.filter_type == "se3":
            return np.concatenate([self.u[:3], self.w_l3])
        return self.u.copy()

    def on_range_bearing(
        self,
        t: float,
        target_id: int,
        r: float,
        azimuth: float,
        elevation: float,
        var_r: float,
        var_az: float,
        var_el: float,
        now: float | None = None,
        frame_id: str = "",
    ) -> bool:
        """A polar fix of ``target_id`` in the observer's frame ``frame_id``.

        Range [m] > 0, angles [rad], variances ≥ 0 (0 = configured default).
        ``frame_id`` is one of :attr:`converter`'s frames ("" = the base frame);
        another frame is rejected (``range_bearing_unknown_frame``).
        """
        try:
            validation.bounded_scalar(r, "range", -validation.MAX_RANGE, validation.MAX_RANGE)
            for name, v in (("azimuth", azimuth), ("elevation", elevation)):
                validation.bounded_scalar(v, name, -4.0 * math.pi, 4.0 * math.pi)
            for name, v in (("range", var_r), ("azimuth", var_az), ("elevation", var_el)):
                v = validation.finite_scalar(v, f"{name} variance")
                if (v != 0.0 and abs(v) < validation.MIN_VARIANCE) or v > validation.MAX_VARIANCE:
                    raise validation.Rejected("implausible", f"{name} variance {v:g}")
        except validation.Rejected as e:
            return self._reject(f"range_bearing_{e.reason}")
        try:
            target_id = int(target_id)
        except (TypeError, ValueError, OverflowError):
            return self._reject("range_bearing_bad_value")
        if target_id <= 0:
            return self._reject("anonymous_target")
        try:
            validation.robot_id(target_id, "target_id")
        except validation.Rejected as e:
            return self._reject(f"range_bearing_{e.reason}")
        if r <= 0.0:
            return self._reject("non_positive_range")
        if min(var_r, var_az, var_el) < 0.0:
            return self._reject("negative_variance")
        if not self._stamp("range_bearing", t, now):
            return False
        t = float(t)
        c = self.cfg
        unknown = UnknownVariances(
            c.default_range_variance, c.default_azimuth_variance, c.default_elevation_variance
        )
        tr = self.tracks.get(target_id)
        try:
            y, R = self.converter.to_stabilized(
                frame_id,
                r,
                azimuth,
                elevation,
                var_r,
                var_az,
                var_el,
                unknown,
                self._leveling(t),
                self.attitude.tilt(t, self.cfg.attitude_timeout),
                None if tr is None else _position_of(tr.buf),
                self._relative_height(target_id, t),
            )
        except validation.Rejected as e:  # unknown frame, huge values overflowing
            return self._reject(f"range_bearing_{e.reason}")
        self.latest_t = max(self.latest_t, t)
        self._expire(t)
        tr = self.tracks.get(target_id)  # _expire may have dropped it
        if tr is None:
            if not self._room_for_target(t):
                return self._reject("range_bearing_too_many_targets")
            self._start_track(t, target_id, y, R)
            self.accepted["range_bearing"] += 1
            return True
        before = tr.buf.rejected_too_old
        ok = tr.buf.add_position(t, y, R)
        if not ok:
            if tr.buf.rejected_too_old > before:
                return self._reject("range_bearing_too_old")
            # A gate protects the filter from clutter, but a filter that has lost its
            # target would gate out every true fix from then on: after
            # reinit_after_gated rejections in a row the target starts again
            # (initialisation window, Lemma 3) from the fixes that follow.
            tr.gated_in_row += 1
            if 0 < self.cfg.reinit_after_gated <= tr.gated_in_row:
                del self.tracks[target_id]
                self.accepted["reinitialisations_after_gate"] += 1
            return self._reject("gate")
        tr.gated_in_row = 0
        if self.cfg.nonholonomic_for(target_id):
            tr.buf.add_nonholonomic(t, self.cfg.nonholonomic_variance)
        tr.last_fix = max(tr.last_fix, t)
        self.accepted["range_bearing"] += 1
        _cap_unknown_heading(tr.buf.filter)
        if target_id in self._heading_windows:
            self._reinit_heading(t, target_id, y, R)
        return True

    def _relative_height(self, target_id: int, t: float) -> tuple[float, float] | None:
        """(Δz [m], var [m²]) of ``target_id`` above this robot at ``t``, or None."""
        if self.observer_id <= 0 or not self.altitudes.active:
            return None
        return self.altitudes.relative_height(self.observer_id, target_id, t)

    def on_altitude(
        self, t: float, robot_id: int, z: float, var: float = 0.0, now: float | None = None
    ) -> bool:
        """Altitude ``z`` [m] above the ground of ``robot_id`` (this robot or a neighbour in
        ``altitude_ids``) at ``t`` [s], variance ``var`` [m²] (0: ``altitude_variance``).
        Not a filter input: it places later fixes without a measured elevation."""
        try:
            z = validation.bounded_scalar(z, "altitude", -1e4, 1e4)
            var = validation.finite_scalar(var, "altitude variance")
            validation.finite_scalar(t, "altitude stamp")
        except validation.Rejected as e:
            return self._reject(f"altitude_{e.reason}")
        if var < 0.0 or var > validation.MAX_VARIANCE:
            return self._reject("altitude_implausible")
        if now is not None and not (
            float(now) - self.cfg.max_stamp_age <= t <= float(now) + self.cfg.max_stamp_future
        ):
            return self._reject("altitude_stamp_out_of_range")
        if not self.altitudes.update(robot_id, float(t), z, var or self.cfg.altitude_variance):
            return self._reject("altitude_not_used")
        self.accepted["altitude"] += 1
        return True

    # ------------------------------------------------------ initialisation
    def _start_track(self, t: float, tid: int, y: FloatArray, R: FloatArray) -> None:
        """Create the filter of a new target, after an initialisation window if configured.

        With ``init_window`` > 0 and the non-holonomic constraint, the first
        fixes of the window are expressed in the observer frame of the window
        start (own motion integrated from odometry), a straight line is fitted,
        and its direction gives the target heading and forward speed: the
        solution of Lemma 3 (thesis §3.3.5) with v_ix > 0, i.e. the target
        drives forwards. This picks one of the two global solutions of
        S2-Star (θ, θ + π) instead of leaving it to chance (the thesis'
        initialisation θ̂ = 0). A target slower than ``init_min_speed`` over
        the window gets the thesis' initialisation.

        A holonomic target (``holonomic_target_ids``) may move sideways, so the
        line's direction says nothing about its heading. If its communicated
        velocity is known when the first fix arrives, the window is collected
        and the heading is the angle between the fitted velocity (in {L*}) and
        the mean communicated body velocity v̄_i (in {I*}) over the window:
        θ = atan2(w) − atan2(v̄_i) (+ ω̄_i times the time from the window's
        mid-point), which is the unique solution of S1/S3-Star for v_i ≠ 0.
        Otherwise (or if either speed is below ``init_min_speed``) it gets the
        thesis' initialisation.
        """
        nonhol = self.cfg.nonholonomic_for(tid)
        windowed = (
            nonhol
            or tid in self._pending
            or (tid in self.cfg.holonomic_target_ids and self._velocity_known(tid, t))
        )
        if self.cfg.init_window <= 0.0 or not windowed:
            self._create(t, tid, y, R, 0.0, math.pi**2 / 3.0, self.cfg.initial_speed, None)
            return
        pend = self._pending_window(tid, t)
        if pend and t < pend[-1][0]:
            self.rejected["range_bearing_out_of_order"] += 1
            return
        pend.append((t, y.copy(), R.copy()))
        if t - pend[0][0] < self.cfg.init_window or len(pend) < 3:
            return
        del self._pending[tid]
        ts = np.array([e[0] for e in pend])
        poses = self._own_poses(ts)
        q = np.array([pl + rot_z(psi) @ yk for (pl, psi), (_, yk, _) in zip(poses, pend)])
        w, Sigma_w, speed = _line_fit(ts, q, [e[2] for e in pend], poses)
        if not nonhol:
            var_w = 0.5 * float(np.trace(Sigma_w))
            self._start_holonomic(t, tid, y, R, ts, poses[-1][1], w, var_w, speed)
            return
        fit = self._forward_heading(ts, w, Sigma_w, speed, poses[-1][1])
        if fit is None:
            # no heading yet: position (and speed) tracked, θ a consider state until the
            # fixes that follow give it (_reinit_heading)
            self._create(t, tid, y, R, 0.0, math.pi**2 / 3.0, self.cfg.initial_speed, None)
            if self.cfg.filter_type in ("iekf", "ekf"):  # the ones that honour it
                self.tracks[tid].buf.filter.consider_heading = True
            self._heading_windows[tid] = []
            return
        theta, var_th = fit
        self._create(t, tid, y, R, theta, var_th, speed, float(w[2]))
        self.accepted["lemma3_initialisations"] += 1

    def _forward_heading(
        self, ts: FloatArray, w: FloatArray, Sigma_w: FloatArray, speed: float, psi_obs: float
    ) -> tuple[float, float] | None:
        """(θ, var θ) at ts[-1] in {L*}(ts[-1]) from a window's fitted velocity ``w`` (3,)
        and its covariance ``Sigma_w`` (2, 2), both in {L*}(ts[0]), assuming forward motion
        (Lemma 3, v_ix > 0); None when the target is slower than ``init_min_speed`` or its
        speed is not significant (below :data:`_SPEED_SIGMAS` standard deviations of the
        fit along its direction)."""
        if speed <= 0.0:
            return None
        d = np.array([w[0], w[1]]) / speed
        n = np.array([-d[1], d[0]])
        if speed < max(self.cfg.init_min_speed, _SPEED_SIGMAS * math.sqrt(float(d @ Sigma_w @ d))):
            return None
        # heading of the chord (≈ mid-window heading) in the observer frame at ts[-1]
        theta = math.atan2(float(w[1]), float(w[0])) - psi_obs
        # variance: the fit's across-track noise, plus the turn over half the window at
        # the new filter's prior turn-rate σ (initial_state's var_omega, 0.5 rad/s)
        span = float(ts[-1] - ts[0])
        return theta, float(n @ Sigma_w @ n) / speed**2 + _VAR_OMEGA0 * (0.5 * span) ** 2

    def _reinit_heading(self, t: float, tid: int, y: FloatArray, R: FloatArray) -> None:
        """Heading of a track started without one (slow over its first window), from
        the fixes that follow (Lemma 3, forward motion, as :meth:`_start_track`).

        While the track's heading σ is above ``converged_heading_std`` its fixes are kept
        (the own-motion history window, like a pending window); once they span
        ``init_window`` and the fitted forward speed is significant, the filter restarts
        at the newest fix with the fitted heading and speed if that heading variance is
        below the track's (``heading_reinitialisations``). The window is dropped once the
        heading has converged. This replaces a start at θ = 0 (a uniform heading that a
        Gaussian filter linearised at 0 does not represent) as soon as the target's motion
        gives its heading.
        """
        win = self._heading_windows.get(tid)
        tr = self.tracks.get(tid)
        if win is None or tr is None:
            return
        P = tr.buf.filter.covariance()
        if math.sqrt(max(P[3, 3], 0.0)) <= self.cfg.converged_heading_std:
            del self._heading_windows[tid]
            return
        cutoff = t - self.cfg.history_window
        if self._u_hist:
            cutoff = max(cutoff, self._u_hist[0][0])
        while win and win[0][0] < cutoff:
            win.pop(0)
        if win and t < win[-1][0]:
            return
        win.append((t, y.copy(), R.copy()))
        if len(win) > self.cfg.max_pending_fixes:
            del win[1::2]
        if t - win[0][0] < self.cfg.init_window or len(win) < 3:
            return
        ts = np.array([e[0] for e in win])
        poses = self._own_poses(ts)
        q = np.array([pl + rot_z(psi) @ yk for (pl, psi), (_, yk, _) in zip(poses, win)])
        w, Sigma_w, speed = _line_fit(ts, q, [e[2] for e in win], poses)
        fit = self._forward_heading(ts, w, Sigma_w, speed, poses[-1][1])
        if fit is None or fit[1] >= P[3, 3]:
            return
        del self.tracks[tid]
        del self._heading_windows[tid]
        self._create(t, tid, y, R, fit[0], fit[1], speed, float(w[2]))
        self.accepted["heading_reinitialisations"] += 1

    def _pending_window(self, tid: int, t: float) -> list[tuple[float, FloatArray, FloatArray]]:
        """The initialisation window of ``tid`` to which a sighting at ``t`` is added.

        Sightings older than the own-motion history window before ``t``, or than the
        oldest own-motion (odometry) sample kept, are dropped from it: the line fit
        needs the observer's motion between them (``pending_fixes_expired``). A new
        window beyond ``max_pending`` evicts the one with the fewest sightings, the one
        seen longest ago among those (``pending_evicted``); a window longer than
        ``max_pending_fixes`` is thinned to every second fix (``pending_thinned``),
        keeping its time span.
        """
        pend = self._pending.get(tid)
        if pend is None:
            if len(self._pending) >= self.cfg.max_pending:
                # the window with the fewest sightings, of those the one seen longest ago:
                # a flood of one-off ids evicts its own kind before a target seen often
                victim = min(
                    self._pending, key=lambda k: (len(self._pending[k]), self._pending[k][-1][0])
                )
                del self._pending[victim]
                self.accepted["pending_evicted"] += 1
            pend = self._pending[tid] = []
            return pend
        cutoff = t - self.cfg.history_window
        if self._u_hist:
            cutoff = max(cutoff, self._u_hist[0][0])
        n_old = 0
        while n_old < len(pend) and pend[n_old][0] < cutoff:
            n_old += 1
        if n_old:
            del pend[:n_old]
            self.accepted["pending_fixes_expired"] += n_old
        if len(pend) >= self.cfg.max_pending_fixes:
            del pend[1::2]
            self.accepted["pending_thinned"] += 1
        return pend

    def _velocity_known(self, tid: int, t: float) -> bool:
        """A communicated velocity of ``tid`` younger than ``target_velocity_timeout`` at t."""
        hist = self._v_hist.get(tid)
        if not hist:
            return False
        return t - hist[-1][0] <= self.cfg.target_velocity_timeout

    def _start_holonomic(
        self,
        t: float,
        tid: int,
        y: FloatArray,
        R: FloatArray,
        ts: FloatArray,
        psi_obs: float,
        w: FloatArray,
        var_w: float,
        speed: float,
    ) -> None:
        """Heading of a holonomic target from the window's fitted velocity ``w`` (3,) in
        {L*}(ts[0]) and its communicated velocities (see :meth:`_start_track`)."""
        hist = self._v_hist.get(tid, deque())
        slack = 0.5 * self.cfg.init_window
        inside = [e for e in hist if ts[0] - slack <= e[0] <= ts[-1] + slack]
        if not inside or speed < self.cfg.init_min_speed:
            self._create(t, tid, y, R, 0.0, math.pi**2 / 3.0, self.cfg.initial_speed, None)
            return
        # body velocities carried to the fit's reference time tm (the target turning at
        # ω_k, a constant velocity in {L*} appears rotated by −ω_k (t − tm) in {I*})
        tm = float(ts.mean())
        v_bar = np.mean([rot_z(e[2] * (e[0] - tm)) @ e[1] for e in inside], axis=0)
        w_bar = float(np.mean([e[2] for e in inside]))
        var_vb = float(np.mean([e[3] for e in inside])) / len(inside)
        s_i = math.hypot(float(v_bar[0]), float(v_bar[1]))
        if s_i < self.cfg.init_min_speed:
            self._create(t, tid, y, R, 0.0, math.pi**2 / 3.0, self.cfg.initial_speed, None)
            return
        # target yaw in {L*}(ts[0]) at tm, carried to t with its yaw rate, then into {L*}(t)
        yaw_tm = math.atan2(float(w[1]), float(w[0])) - math.atan2(float(v_bar[1]), float(v_bar[0]))
        theta = float(wrap_angle(yaw_tm + w_bar * (t - tm) - psi_obs))
        # fit and velocity noise, plus (window/4)^2 for the difference between the chord of a
        # curved path and the mean body velocity (both ≈ the mid-window velocity)
        var_th = var_w / speed**2 + var_vb / s_i**2 + (0.25 * self.cfg.init_window) ** 2
        v_last = hist[-1][1]
        self._create(t, tid, y, R, theta, var_th, 0.0, None, v0=v_last, omega0=float(hist[-1][2]))
        self.accepted["velocity_initialisations"] += 1

    def _create(
        self,
        t: float,
        tid: int,
        y: FloatArray,
        R: FloatArray,
        theta0: float,
        var_theta: float,
        speed: float,
        v_z: float | None,
        v0: FloatArray | None = None,
        omega0: float = 0.0,
    ) -> None:
        vs = self.cfg.initial_speed_variance
        v_init = (
            (speed, 0.0, 0.0 if v_z is None else v_z) if v0 is None else tuple(float(a) for a in v0)
        )
        x0, P0 = initial_state(
            y,
            R + 1e-9 * np.eye(3),
            theta0=theta0,
            var_theta=var_theta,
            v0=v_init,
            var_v=(vs, vs, 0.25),
            omega0=omega0,
        )
        f = make_filter(self.cfg, t, x0, P0)
        f.set_input(self._input())
        self.tracks[tid] = _Track(TimeOrderedFilter(f, self.cfg.buffer_horizon), t)
        self._heading_windows.pop(tid, None)

    def _own_poses(self, ts: FloatArray) -> list[tuple[FloatArray, float]]:
        """Observer (position, yaw) at ``ts`` in its {L*} at ts[0], from the input history.

        The input u_k of sample k holds on [t_k, t_k+1) (before the first sample: the
        first input); the pose at t is the stored pose of the last sample at or before t
        advanced over the rest, and the poses are expressed relative to the one at ts[0]
        (the same arcs composed as integrating from ts[0]: equal up to rounding, one
        step per time instead of one per sample between them).
        """
        hist = self._u_hist
        if not hist:
            return [(np.zeros(3), 0.0) for _ in ts]
        times = [e[0] for e in hist]
        absolute: list[tuple[FloatArray, float]] = []
        for tk in ts:
            t = float(tk)
            k = bisect.bisect_right(times, t) - 1
            if k >= 0:
                tu, u, p, psi = hist[k]
                absolute.append(self._advance_own(p, psi, u, t - tu))
            else:  # before the first sample: the first input's arc back from it
                tu, u, p, psi = hist[0]
                dp, dpsi = self._advance_own(np.zeros(3), 0.0, u, tu - t)
                psi_t = psi - dpsi
                absolute.append((p - rot_z(psi_t) @ dp, psi_t))
        pa, psia = absolute[0]
        Ra = rot_z(psia).T
        return [(Ra @ (p - pa), psi - psia) for p, psi in absolute]

    @staticmethod
    def _advance_own(
        p: FloatArray, psi: float, u: FloatArray, dt: float
    ) -> tuple[FloatArray, float]:
        """Observer pose after ``dt`` [s] of input ``u`` (v (3) in {L*}, ω): p + R_ψ Γ(ω e3,
        dt) v (:func:`~relloc_filters.core.relpose.model.gamma_matrix`, written out for
        a turn about z: this runs for every fix of a target whose heading is not known)."""
        if dt <= 0.0:
            return p, psi
        vx, vy, vz, w = (float(a) for a in u[:4])
        phi = w * dt
        if abs(phi) < 1e-4:  # gamma_matrix's series: t I + t²/2 K + t³/6 K²
            gxx = dt - w * w * dt**3 / 6.0
            gyx = 0.5 * w * dt * dt
        else:
            gxx = math.sin(phi) / w
            gyx = (1.0 - math.cos(phi)) / w
        dx, dy = gxx * vx - gyx * vy, gyx * vx + gxx * vy
        c, s = math.cos(psi), math.sin(psi)
        return p + np.array([c * dx - s * dy, s * dx + c * dy, dt * vz]), psi + phi

    def on_target_velocity(
        self,
        t: float,
        target_id: int,
        v: ArrayLike,
        w: float,
        R_v: ArrayLike,
        var_w: float,
        now: float | None = None,
        q_wxyz: ArrayLike | None = None,
        w_body: ArrayLike | None = None,
    ) -> bool:
        """Communicated target velocity (3,) [m/s] in {I*} and yaw rate [rad/s].

        ``R_v`` (3, 3) [m²/s²] must be symmetric positive definite, ``var_w`` [rad²/s²] > 0.
        With ``q_wxyz`` (the target's attitude in a gravity-aligned frame, e.g. the
        pose of its odometry) ``v`` and ``R_v`` are in its body frame {I} and are
        levelled: v* = R_{i*,i} v, R* = R_{i*,i} R_v R_{i*,i}ᵀ and, when ``w_body``
        (3,) is given, the yaw rate is (R_{i*,i} ω_body)_z (thesis §3.3.4).

        Velocities of a holonomic target that has no filter yet are kept for its
        initialisation (counted ``accepted_target_velocity_held``); of other
        unknown targets they are rejected (``target_velocity_unknown_target``).
        """
        try:
            vv = validation.bounded_array(v, "target velocity", validation.MAX_SPEED, (3,))
            lim_w = validation.MAX_ANGULAR_RATE
            w = validation.bounded_scalar(w, "target turn rate", -lim_w, lim_w)
            Rv = validation.bounded_array(
                R_v, "target velocity covariance", validation.MAX_VARIANCE, (3, 3)
            )
            Rv = validation.covariance(Rv, "target velocity covariance", 3, sym_tol=1e-6)
            if float(np.min(np.diag(Rv))) < validation.MIN_VARIANCE:
                raise validation.Rejected("implausible", "target velocity variance below 1e-12")
            var_w = validation.finite_scalar(var_w, "turn rate variance", strictly_positive=True)
            validation.bounded_scalar(
                var_w, "turn rate variance", validation.MIN_VARIANCE, validation.MAX_VARIANCE
            )
            if q_wxyz is not None:
                L = leveling_rotation(
                    validation.quaternion_wxyz(q_wxyz, "target attitude quaternion", tol=1e-2)
                )
                vv = L @ vv
                Rv = L @ Rv @ L.T
                if w_body is not None:
                    wb = validation.bounded_array(
                        w_body, "target angular velocity", validation.MAX_ANGULAR_RATE, (3,)
                    )
                    w = float((L @ wb)[2])
        except validation.Rejected as e:
            return self._reject(f"target_velocity_{e.reason}")
        if not self._stamp("target_velocity", t, now):
            return False
        t = float(t)
        self._expire(t)
        try:
            target_id = int(target_id)
        except (TypeError, ValueError, OverflowError):
            return self._reject("target_velocity_bad_value")
        if target_id in self.cfg.holonomic_target_ids:
            hist = self._v_hist.setdefault(target_id, deque(maxlen=1000))
            hist.append((t, vv.copy(), float(w), float(Rv[0, 0] + Rv[1, 1]) / 2.0))
            keep = max(2.0 * self.cfg.init_window, self.cfg.target_velocity_timeout) + 1.0
            while hist and hist[0][0] < t - keep:
                hist.popleft()
        tr = self.tracks.get(target_id)
        if tr is None:
            if target_id in self.cfg.holonomic_target_ids:
                self.accepted["target_velocity_held"] += 1
                return True
            return self._reject("target_velocity_unknown_target")
        if tr.buf.filter.consider_heading:
            # heading uninitialised (a consider state): a velocity in {I*} would move the
            # predicted position along a heading that may be π off; held until the
            # heading comes from the fixes (_reinit_heading)
            tr.last_velocity = max(tr.last_velocity, t)
            self.accepted["target_velocity_held_heading_unknown"] += 1
            return True
        if not tr.buf.add_velocity(t, vv, Rv):
            return self._reject("target_velocity_refused")
        tr.buf.add_turn_rate(t, w, var_w)
        tr.last_velocity = max(tr.last_velocity, t)
        self.accepted["target_velocity"] += 1
        return True

    # -------------------------------------------------------------- output
    def estimates(self, t: float | None = None) -> list[TargetEstimate]:
        """Estimates of every target predicted to ``t`` (default the newest data time).

        Targets silent for longer than ``lost_after`` are reported LOST; after
        ``drop_after`` they are removed (and reported LOST one last time).
        """
        if t is None:
            t = self.latest_t
        out: list[TargetEstimate] = []
        for tid in sorted(self.tracks):
            tr = self.tracks[tid]
            silence = t - tr.last_fix
            # a track past drop_after is reported once more at its own time, not
            # predicted over the gap (a stamp far ahead would cost gap/max_step steps)
            f = tr.buf.predicted(t) if silence <= self.cfg.drop_limit else tr.buf.filter.copy()
            _cap_unknown_heading(f)
            x, P = f.state(), f.covariance()
            report = self._observability(tid, tr, x, t, P)
            if silence > self.cfg.lost_after:
                status = STATUS_LOST
            elif not report.observable:
                status = STATUS_UNOBSERVABLE
            elif (
                math.sqrt(max(P[3, 3], 0.0)) > self.cfg.converged_heading_std
                or math.sqrt(max(np.trace(P[:3, :3]), 0.0)) > self.cfg.converged_position_std
            ):
                status = STATUS_CONVERGING
            else:
                status = STATUS_TRACKING
            pose6 = np.zeros((6, 6))
            twist6 = np.zeros((6, 6))
            q = np.array([math.cos(0.5 * x[3]), 0.0, 0.0, math.sin(0.5 * x[3])])
            full = getattr(f, "pose_covariance6", None)
            if full is not None:
                pose6 = full()
                q = f.orientation_wxyz()  # type: ignore[attr-defined]
            else:
                pose6[np.ix_(_IDX6, _IDX6)] = P[:4, :4]
            twist6[np.ix_(_IDX6, _IDX6)] = P[4:, 4:]
            out.append(TargetEstimate(tid, x, P, pose6, twist6, q, status, report))
            if silence > self.cfg.drop_limit:
                del self.tracks[tid]
        return out

    def _observability(
        self, tid: int, tr: _Track, x: FloatArray, t: float, P: FloatArray | None = None
    ) -> ObservabilityReport:
        """Table 3.3 for ``tid`` now. Without a communicated velocity the conditions are
        read on the *estimated* target velocity, so its forward speed counts only beyond
        :data:`_SPEED_SIGMAS` of its standard deviation (from ``P`` (8, 8)): an estimate
        indistinguishable from v_ix = 0 leaves S2-Star unobservable (Lemma 3)."""
        v_i = np.array(x[4:7], dtype=float)
        known = (t - tr.last_velocity) <= self.cfg.target_velocity_timeout
        if P is not None and not known:
            sd = np.sqrt(np.maximum(np.diag(P)[4:7], 0.0))
            v_i = np.sign(v_i) * np.maximum(np.abs(v_i) - _SPEED_SIGMAS * sd, 0.0)
        avail = Availability(
            position=(t - tr.last_fix) <= self.cfg.lost_after,
            mesh=False,
            own_velocity=(t - self._last_odom_t) <= self.cfg.odom_timeout,
            target_velocity=(t - tr.last_velocity) <= self.cfg.target_velocity_timeout,
            nonholonomic=self.cfg.nonholonomic_for(tid),
        )
        if self.cfg.filter_type == "ssiekf" and not avail.target_velocity:
            # the ssIEKF takes v_i, ω_i as inputs (§4.3.3): without them nothing corrects them
            return ObservabilityReport(
                "S2-Star",
                False,
                ("ssIEKF needs communicated target velocities (thesis §4.3.3)",),
                True,
            )
        return classify(
            avail,
            x[:3],
            self.u[:3],
            float(self.u[3]),
            v_i,
            self.cfg.speed_eps,
            self.cfg.distance_eps,
        )

    def counters(self) -> dict[str, int]:
        """Accepted and rejected input counts plus buffer statistics, for diagnostics."""
        out = {f"accepted_{k}": v for k, v in sorted(self.accepted.items())}
        out.update({f"rejected_{k}": v for k, v in sorted(self.rejected.items())})
        out["replays"] = sum(tr.buf.replays for tr in self.tracks.values())
        return out


__all__ = [
    "FILTER_TYPES",
    "STATUS_CONVERGING",
    "STATUS_LOST",
    "STATUS_TRACKING",
    "STATUS_UNOBSERVABLE",
    "RelPoseTracker",
    "TargetEstimate",
    "TrackerConfig",
    "make_filter",
]
