"""Sensor models: exact truth in, noisy events out (no ROS).

Each model is a pure function of the robots' true :class:`KinematicState` at
the sample time and of a numpy ``Generator`` owned by the caller (one stream
per robot and sensor, see :mod:`relloc_sim.core.world`), plus the model's own
internal state where the physics has one (gyro bias random walk).

Relative sensors (thesis §2.3, §5.4, §6.2.2) measure in the observer's
**body frame** {L} (``robotN/base_link``): the true target position is
y_p = R_{w,l}ᵀ (p_i − p_l) (eq. 3.12), converted to polar (r, α, β) and
perturbed with independent Gaussian noise (the polar form of eq. 3.11).
Gating (field of view, range limits) uses the true polar coordinates — what
is physically in view — so a noisy value may lie marginally outside the
limits. Clutter is Poisson per scan, uniform in measurement space.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import (
    cartesian_to_polar,
    quat_wxyz_from_rpy,
    quat_wxyz_to_rpy,
    rot_z,
    wrap_angle,
)
from relloc_sim.core.events import (
    BEARING_UNKNOWN,
    FRAME_BODY,
    ID_UNKNOWN,
    ImuEvent,
    MagEvent,
    OdomEvent,
    RangeBearingEvent,
    ScanEvent,
    TruthEvent,
)
from relloc_sim.core.scenario import ImuConfig, MagConfig, OdomConfig, PolarSensorConfig
from relloc_sim.core.trajectories import KinematicState
from relloc_sim.core.truth import body_frame_position

FloatArray = NDArray[np.float64]


def in_view(cfg: PolarSensorConfig, polar: FloatArray) -> bool:
    """True when (r, α, β) lies inside the range limits and field of view of ``cfg``."""
    r, az, el = polar
    return bool(
        cfg.range_min <= r <= cfg.range_max
        and cfg.azimuth_min <= az <= cfg.azimuth_max
        and cfg.elevation_min <= el <= cfg.elevation_max
    )


def _noisy(
    cfg: PolarSensorConfig, polar: FloatArray, rng: np.random.Generator
) -> tuple[float, float, float]:
    n = rng.standard_normal(3)
    r = abs(polar[0] + cfg.sigma_range * n[0])
    az = float(wrap_angle(polar[1] + cfg.sigma_azimuth * n[1]))
    el = float(np.clip(polar[2] + cfg.sigma_elevation * n[2], -math.pi / 2, math.pi / 2))
    return float(r), az, el


def _clutter(cfg: PolarSensorConfig, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """Poisson(λ) false detections, uniform over [r_min, r_max] × az FOV × el FOV."""
    n = int(rng.poisson(cfg.clutter_rate)) if cfg.clutter_rate > 0.0 else 0
    if n == 0:
        return []
    u = rng.random((n, 3))
    r = cfg.range_min + u[:, 0] * (cfg.range_max - cfg.range_min)
    az = cfg.azimuth_min + u[:, 1] * (cfg.azimuth_max - cfg.azimuth_min)
    el = cfg.elevation_min + u[:, 2] * (cfg.elevation_max - cfg.elevation_min)
    return [(float(a), float(b), float(c)) for a, b, c in zip(r, az, el)]


def observe(
    cfg: PolarSensorConfig,
    t: float,
    observer_id: int,
    observer: KinematicState,
    targets: Mapping[int, KinematicState],
    rng: np.random.Generator,
    clutter_ids: Sequence[int] | None = None,
    report_ids: bool = True,
    tdma_cycle: int = 0,
    tdma_slot: int = 0,
) -> list[RangeBearingEvent]:
    """One scan of observer l over ``targets`` (ids ascending), with P_D, gating and clutter.

    Args:
        cfg: sensor parameters.
        t: scan time [s] (stamp of every detection).
        observer_id, observer: id and true state of l.
        targets: true states of the candidate targets (l excluded by the caller).
        rng: the sensor's random stream.
        clutter_ids: ids to attribute clutter to (one drawn uniformly per false
            detection); ``None`` gives ``ID_UNKNOWN``. A TDMA slot passes the
            slot's transmitter: its receivers attribute whatever they hear to it.
        report_ids: False for an anonymous sensor (target_id = 0 for all).
        tdma_cycle, tdma_slot: TDMA counters to stamp.

    Returns:
        Detections (true and false) in a random order, so the position in the
        list carries no information about the origin. Frame: observer body.
    """
    var = (cfg.sigma_range**2, cfg.sigma_azimuth**2, cfg.sigma_elevation**2)
    if cfg.range_only:
        var = (var[0], math.inf, math.inf)
    raw: list[tuple[int, tuple[float, float, float]]] = []
    for tid in sorted(targets):
        polar = cartesian_to_polar(body_frame_position(observer, targets[tid]))
        if not in_view(cfg, polar):
            continue
        if rng.random() >= cfg.p_detect:
            continue
        raw.append((tid if report_ids else ID_UNKNOWN, _noisy(cfg, polar, rng)))
    for c in _clutter(cfg, rng):
        if clutter_ids and report_ids:
            cid = int(clutter_ids[int(rng.integers(len(clutter_ids)))])
        else:
            cid = ID_UNKNOWN
        raw.append((cid, c))
    if len(raw) > 1:
        raw = [raw[j] for j in rng.permutation(len(raw))]
    if cfg.range_only:
        raw = [(tid, (m[0], 0.0, 0.0)) for tid, m in raw]
    return [
        RangeBearingEvent(
            t=t,
            observer_id=observer_id,
            target_id=tid,
            range=m[0],
            azimuth=m[1],
            elevation=m[2],
            range_var=var[0],
            azimuth_var=var[1],
            elevation_var=var[2],
            tdma_cycle=tdma_cycle,
            tdma_slot=tdma_slot,
            frame=FRAME_BODY,
            bearing_source=BEARING_UNKNOWN if cfg.range_only else cfg.bearing_source,
        )
        for tid, m in raw
    ]


def scan(
    cfg: PolarSensorConfig,
    t: float,
    observer_id: int,
    observer: KinematicState,
    targets: Mapping[int, KinematicState],
    rng: np.random.Generator,
) -> ScanEvent:
    """Anonymous laser-like scan (thesis §6.2.2): all detections target_id 0, grouped."""
    dets = observe(cfg, t, observer_id, observer, targets, rng, None, report_ids=False)
    return ScanEvent(t=t, observer_id=observer_id, detections=tuple(dets), frame=FRAME_BODY)


class ImuModel:
    """Gyro with random-walk bias and accelerometer with gravity (``imu/data_raw``).

    ω̃_k = ω(t_k) + b_k + σ_g n,  b_k = b_{k−1} + σ_w √Δt n  (b_0 ~ N(0, σ_b0² I)),
    f̃_k = Rᵀ(a − g) + b_a + σ_a n  (b_a ~ N(0, accel_bias² I), constant).
    """

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.gyro_bias = cfg.gyro_bias_init * rng.standard_normal(3)
        self.accel_bias = cfg.accel_bias * rng.standard_normal(3)
        self._t_last: float | None = None

    def sample(self, t: float, robot_id: int, s: KinematicState) -> ImuEvent:
        if self._t_last is not None:
            dt = t - self._t_last
            self.gyro_bias = self.gyro_bias + self.cfg.gyro_bias_walk * math.sqrt(
                max(dt, 0.0)
            ) * self.rng.standard_normal(3)
        self._t_last = t
        n = self.rng.standard_normal(6)
        gyro = s.omega_body + self.gyro_bias + self.cfg.sigma_gyro * n[:3]
        accel = s.specific_force_body + self.accel_bias + self.cfg.sigma_accel * n[3:]
        return ImuEvent(t=t, robot_id=robot_id, gyro=gyro, accel=accel)


def mag_field_world(cfg: MagConfig, p_world: FloatArray) -> FloatArray:
    """Magnetic field (3,) [T] in world at ``p_world``: Earth field plus local bumps."""
    b = np.asarray(cfg.field_world, dtype=float).copy()
    for d in cfg.disturbances:
        dp = p_world - np.asarray(d.center)
        b += np.asarray(d.field) * math.exp(-float(dp @ dp) / (2.0 * d.radius**2))
    return b


def mag_sample(
    cfg: MagConfig, t: float, robot_id: int, s: KinematicState, rng: np.random.Generator
) -> MagEvent:
    """B̃ = Rᵀ B_world(p) + b_hard + σ n, body frame [T]."""
    b = s.R_world_body.T @ mag_field_world(cfg, s.p_world) + np.asarray(cfg.hard_iron)
    return MagEvent(t=t, robot_id=robot_id, field=b + cfg.sigma * rng.standard_normal(3))


class OdomModel:
    """Own body velocities with white noise, and the pose dead-reckoned from them.

    ṽ = v_body + σ_v n, ω̃ = ω_body + σ_ω n per axis (thesis §5.4: σ_vx = 0.01 m/s,
    σ_ω = 0.001 rad/s). The navigation-frame pose (``robotN/odom``, the robot's
    zero-roll-pitch frame at t = 0, thesis §6.2.1) integrates the noisy
    velocities in 2.5D: ψ̂ += (R_{l*,l} ω̃)_z Δt, p̂ += R_z(ψ̂) R_{l*,l} ṽ Δt, with
    the levelling R_{l*,l} from the robot's attitude (exact here); the
    reported attitude is (true roll, true pitch, ψ̂). It drifts without bound.

    ``planar`` (UGV wheel odometry) measures only v_x and ω_z; the other axes
    are reported as exactly 0, which is what a differential drive constrains.
    Otherwise, with ``altimeter_sigma`` > 0, the pose z is the height sensor's altitude
    above the ground (true z + σ n, its own stream of draws after the velocities'), with
    variance σ² in ``z_var``.
    """

    def __init__(self, cfg: OdomConfig, rng: np.random.Generator, planar: bool = False) -> None:
        self.cfg = cfg
        self.rng = rng
        self._mask_v = np.array([1.0, 0.0, 0.0]) if planar else np.ones(3)
        self._mask_w = np.array([0.0, 0.0, 1.0]) if planar else np.ones(3)
        self._altimeter = 0.0 if planar else float(cfg.altimeter_sigma)
        self._t_last: float | None = None
        self._p = np.zeros(3)
        self._yaw = 0.0
        self._last: tuple[FloatArray, FloatArray] | None = None

    def sample(self, t: float, robot_id: int, s: KinematicState) -> OdomEvent:
        n = self.rng.standard_normal(6)
        v = self._mask_v * (s.v_body + self.cfg.sigma_v * n[:3])
        w = self._mask_w * (s.omega_body + self.cfg.sigma_omega * n[3:])
        L = s.R_stab_body
        if self._t_last is not None:
            dt = t - self._t_last
            v_prev, w_prev = self._last  # type: ignore[misc]
            self._p = self._p + rot_z(self._yaw) @ v_prev * dt
            self._yaw = float(wrap_angle(self._yaw + float(w_prev[2]) * dt))
        self._t_last = t
        # velocities levelled with this sample's attitude, used over the next interval
        self._last = (L @ v, L @ w)
        roll, pitch, _ = quat_wxyz_to_rpy(s.q_wxyz)
        p_odom = self._p.copy()
        if self._altimeter > 0.0:
            p_odom[2] = float(s.p_world[2]) + self._altimeter * float(self.rng.standard_normal())
        return OdomEvent(
            t=t,
            robot_id=robot_id,
            v_body=v,
            omega_body=w,
            v_var=self.cfg.sigma_v**2,
            omega_var=self.cfg.sigma_omega**2,
            p_odom=p_odom,
            q_odom_wxyz=quat_wxyz_from_rpy(roll, pitch, self._yaw),
            z_var=self._altimeter**2,
        )


def truth_sample(t: float, robot_id: int, s: KinematicState) -> TruthEvent:
    """Exact state of one robot in world."""
    return TruthEvent(
        t=t,
        robot_id=robot_id,
        p_world=s.p_world,
        q_wxyz=s.q_wxyz,
        v_body=s.v_body,
        omega_body=s.omega_body,
    )
