"""EKF landmark localization (known map) and EKF SLAM (unknown map) of one robot.

The self-localization filters that propagate the navigation-frame track
x^{l,l*} of the fuser when a robot "implements SLAM" (thesis §6.2.1; §6.3.1
runs "an EKF SLAM filter ... [on] the actual odometer readings and the
relative measurement readings of the landmarks" of the UTIAS dataset).

State: the robot pose g = (x, y, θ) [m, m, rad] in the navigation frame —
``map`` for :class:`LandmarkEKF`, the robot's start frame ``robotN/odom`` for
:class:`EkfSlam` — followed, for SLAM, by the landmark positions
(m_x, m_y) [m] in the same frame. P is the covariance of that stacked state.

Prediction (models.motion, zero-order hold of the odometry input): with
F = ∂g⁺/∂g, G = ∂g⁺/∂u and Q_d from the odometry spectral densities,
P_gg ← F P_gg Fᵀ + Q_d and, for SLAM, P_gm ← F P_gm (landmarks are static).

Correction with a sighting z = (r, α) of landmark j (Kalman eq. as in
thesis eq. 5.4, Joseph form)::

    ν = z − h(g, m_j),  S = H P Hᵀ + R,  K = P Hᵀ S⁻¹

Range bias of the camera (issue 14): every measured range is first divided
by 1 + c₀ + c₁ α + c₂ α² (``SelfLocParams.range_bias``, α the measured
bearing). MRCLAM's cameras read a target at the edge of the image 8-10 %
short and one in its centre 3-4 % long; left in, that error follows the
target across the image for seconds, is shared by the landmarks of one frame
and pulled the known-map pose 0.2-0.4 m off while the filter, averaging it as
noise, reported σ 0.05-0.07 m.

Gating against misread identities: a sighting whose squared Mahalanobis
distance νᵀS⁻¹ν exceeds the χ²₂ quantile at ``gate_probability`` is rejected
(reason ``gate``) and counted, never fused. On MRCLAM this catches a robot's
barcode read as a landmark's, one landmark read as another, and reflections.
For the known map, R also carries the survey uncertainty of the landmark,
H_m Σ_m H_mᵀ.

Health of the known-map filter (our addition, issue 14): a filter whose
estimate is wrong beyond its covariance (a heading jump after a misread, a
re-initialization from a bad fix) shows innovations larger than S predicts.
The mean NIS of the last ``health_window`` sightings (gated ones included,
capped at 4× the gate) is compared with the χ²_{2n}/n quantile at
``health_probability``; above it, the reported pose covariance
(:meth:`LandmarkEKF.pose`, what the fuser and the team receive) is
multiplied by mean NIS / 2 (at most ``health_max_inflation``) — the wrong
pose is down-weighted, not passed on as certain. The filter's own P is left
alone (its gate keeps working as before). :attr:`LandmarkEKF.health_factor`.

SLAM adds a landmark only once two sightings of the same id agree (the
second inside the first's χ²₂ gate): a single misread first sighting would
otherwise plant a wrong landmark that rejects every true sighting after it.
The landmark then enters with the full cross-covariance
(m = g ⊕ p(z), P_mm = J_g P_gg J_gᵀ + J_z R J_zᵀ, P_m· = J_g P_g·).
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from relloc_filters.geometry import wrap_angle

from .init import Sighting, solve_initial_pose
from .models import inverse_range_bearing, motion, motion_jacobians, process_noise, range_bearing

FloatArray = NDArray[np.float64]

#: size of the robot block of the state: pose (x, y, θ), odometry scale errors (δ_v, δ_ω)
NB = 5

#: outcome statuses of :meth:`LandmarkEKF.sighting` / :meth:`EkfSlam.sighting`
FUSED = "fused"
REJECTED = "rejected"
BUFFERED = "buffered"
INITIALIZED = "initialized"
CANDIDATE = "candidate"
ADDED = "added"


@dataclass(frozen=True)
class SelfLocParams:
    """Noise figures and thresholds of the self-localization filters.

    Attributes:
        q_v: spectral density [m²/s] of the white noise on the odometry forward velocity.
        q_omega: spectral density [rad²/s] of the noise on the odometry yaw rate.
        q_v_per_m: growth α_v [m²/m] of the forward-velocity noise PSD with
            speed: the filters use q_v + α_v |v| (the odometry motion model of
            Thrun et al., Probabilistic Robotics §5.4: the error variance of a
            motion grows with the motion; 0 = constant PSD).
        q_omega_per_rad: growth α_ω [rad²/rad] of the yaw-rate noise PSD with
            |ω|: q_ω + α_ω |ω|. On MRCLAM 6 the heading-change error over 1 s
            is 1e-4 rad² at rest and 2e-3 rad² while turning; a constant PSD
            fitted to all windows made the known-map filter over-confident
            after turns without landmarks in view (issue 14).
        sigma_range: range-independent part σ₀ [m] of the range standard deviation.
        range_sigma_per_m: growth k [m/m] of the range standard deviation
            with range: σ_r(r) = sqrt(σ₀² + (k r)²) (a monocular camera's
            range comes from the apparent size of the target, so its error
            grows with distance; on MRCLAM 6 it rises from 7 cm at 1.5 m to
            22 cm at 6.5 m before the bearing-dependent bias ``range_bias`` is
            removed, 2-10 cm after).
        sigma_bearing: standard deviation [rad] of a landmark bearing.
        range_bias: (c₀, c₁ [1/rad], c₂ [1/rad²]) of the camera's relative
            range error as a function of the measured bearing α: a measured
            range r_m reads r (1 + c₀ + c₁ α + c₂ α²); the filters use
            r_m / (1 + c₀ + c₁ α + c₂ α²) (:func:`.calibration.correct_range`).
            On MRCLAM 6 about (0.033, 0.0, −0.46): 8-10 % short at the edge of
            the field of view, 3-4 % long in its centre. (0, 0, 0): none.
        range_bias_max_bearing: [rad] bearings beyond ±this use the bias at it
            (the fitted field of view: MRCLAM's cameras see ±0.6 rad; a wider
            sensor is not extrapolated into a quadratic it was never fit to).
        gate_probability: P_G of the χ²₂ gate against misread identities.
        max_dt: longest prediction step [s]; longer gaps are split.
        max_gap: odometry gaps longer than this [s] are counted (``odom_gap``);
            the last input is held over them, up to ``max_hold``.
        max_hold: [s] bound on the time the last odometry input is held
            (issue 20: bounded prediction cost over any gap). Beyond it the
            robot is taken as stopped: the rest of the gap is one closed-form
            step with u = 0 (exact: the pose stays, the velocity-noise
            covariance grows linearly with the gap), counted ``odom_hold_limit``.
        max_speed: [m/s] bound on |v| of an odometry sample (``odom_implausible``).
        max_turn_rate: [rad/s] bound on |ω| of an odometry sample.
        max_range: [m] longest landmark range accepted (``bad_range``).
        max_landmarks: bound on the SLAM map (the state grows by 2 rows per
            landmark and an update costs O(n²)): a new landmark beyond it evicts
            the one sighted least recently (``landmark_evicted``).
        max_candidates: bound on the SLAM landmark candidates (ids seen once);
            the oldest is evicted (``candidate_evicted``).
        init_window: [s] sightings kept for the initial fix (known map).
        init_inlier_distance: [m] position gate of the initial RANSAC.
        init_min_inliers: sightings that must agree for an initial fix.
        init_min_landmarks: different landmarks among them.
        reinit_after: consecutive gate rejections after which the known-map
            filter re-initializes from sightings (0 disables); a lost filter
            rejects everything, a healthy one never rejects many in a row.
        scale_prior_std: prior standard deviation of the odometry scale
            errors δ_v, δ_ω (v_true = (1 + δ_v) v_odom, ω_true = (1 + δ_ω) ω_odom);
            MRCLAM's odometry is the *commanded* velocity of an iRobot
            Create, off by 10-20 % (0.2: a documented conservative value).
        scale_psd: [1/s] random-walk spectral density of δ_v, δ_ω (slow drift).
        health_window: sightings in the known-map filter's health check (0 disables).
        health_probability: probability of its χ² test of the mean NIS.
        health_max_inflation: cap on its covariance factor.
        seed: seed of the initial RANSAC.
    """

    q_v: float = 1e-3
    q_omega: float = 1e-3
    q_v_per_m: float = 0.0
    q_omega_per_rad: float = 0.0
    sigma_range: float = 0.15
    range_sigma_per_m: float = 0.0
    sigma_bearing: float = 0.02
    range_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    range_bias_max_bearing: float = 0.7
    gate_probability: float = 0.999
    max_dt: float = 0.1
    max_gap: float = 1.0
    max_hold: float = 5.0
    max_speed: float = 50.0
    max_turn_rate: float = 20.0
    max_range: float = 1e3
    max_landmarks: int = 200
    max_candidates: int = 64
    init_window: float = 10.0
    init_inlier_distance: float = 0.5
    init_min_inliers: int = 3
    init_min_landmarks: int = 2
    reinit_after: int = 25
    scale_prior_std: float = 0.2
    scale_psd: float = 1e-6
    health_window: int = 20
    health_probability: float = 0.99
    health_max_inflation: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("q_v", "q_omega", "sigma_range", "sigma_bearing", "max_dt", "init_window"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError("gate_probability must be in (0, 1)")
        for name in ("q_v_per_m", "q_omega_per_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and ≥ 0, got {v}")
        if not (math.isfinite(self.range_sigma_per_m) and self.range_sigma_per_m >= 0.0):
            raise ValueError("range_sigma_per_m must be finite and ≥ 0")
        b = tuple(float(v) for v in self.range_bias)
        if len(b) != 3 or not all(math.isfinite(v) for v in b):
            raise ValueError(f"range_bias must be 3 finite numbers, got {self.range_bias}")
        object.__setattr__(self, "range_bias", b)
        if self.init_min_inliers < 2 or self.init_min_landmarks < 2:
            raise ValueError("init_min_inliers and init_min_landmarks must be ≥ 2")

    def psd(self, v: float, omega: float) -> tuple[float, float]:
        """(q_v [m²/s], q_ω [rad²/s]) of the odometry noise at input (v [m/s], ω [rad/s])."""
        return self.q_v + self.q_v_per_m * abs(v), self.q_omega + self.q_omega_per_rad * abs(omega)

    def corrected_range(self, r: float, alpha: float) -> float:
        """Measured range r [m] at bearing α [rad] with :attr:`range_bias` divided out."""
        c0, c1, c2 = self.range_bias
        a = min(max(alpha, -self.range_bias_max_bearing), self.range_bias_max_bearing)
        f = 1.0 + c0 + c1 * a + c2 * a * a
        return r / f if f > 0.1 else math.nan  # a bias of -90 % or worse: unusable

    def R(self, r: float) -> FloatArray:
        """(2, 2) covariance of one (r, α) sighting at range r [m]."""
        var_r = self.sigma_range**2 + (self.range_sigma_per_m * r) ** 2
        return np.diag([var_r, self.sigma_bearing**2])

    @property
    def gate(self) -> float:
        """χ²₂ quantile at P_G."""
        return float(chi2.ppf(self.gate_probability, 2))

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Outcome:
    """What one sighting did: status (module constants), reason if rejected, d² if gated."""

    status: str
    reason: str = ""
    d2: float = math.nan


def _joseph(
    x: FloatArray, P: FloatArray, nu: FloatArray, H: FloatArray, R: FloatArray, S: FloatArray
) -> tuple[FloatArray, FloatArray]:
    K = np.linalg.solve(S, H @ P).T
    x = x + K @ nu
    x[2] = float(wrap_angle(x[2]))
    IKH = np.eye(len(x)) - K @ H
    P = IKH @ P @ IKH.T + K @ R @ K.T
    return x, 0.5 * (P + P.T)


@dataclass
class _Clock:
    t: float | None = None
    u: tuple[float, float] = (0.0, 0.0)
    stats: Counter = field(default_factory=Counter)


class _PlanarFilter:
    """Shared input handling: time, held odometry input, prediction of the pose block."""

    def __init__(self, params: SelfLocParams) -> None:
        self.params = params
        #: robot block: pose g (3) then the odometry scale errors (δ_v, δ_ω)
        self.x = np.zeros(NB)
        self.P = 1e-12 * np.eye(NB)
        self.P[3, 3] = params.scale_prior_std**2
        self.P[4, 4] = params.scale_prior_std**2
        self.clock = _Clock()
        self.rejected: Counter = Counter()
        self.accepted: Counter = Counter()  # fused sightings per landmark id
        self.n_odometry = 0

    @property
    def t(self) -> float | None:
        return self.clock.t

    # -- prediction ------------------------------------------------------
    def _predict_block(self, dt: float) -> None:
        """Predict the pose rows (and their cross-covariance) by dt with the held input.

        The input is held for at most ``max_hold``; the rest of a longer gap is
        one step with u = 0 (closed form), so the cost is bounded by
        ``max_hold / max_dt + 1`` steps whatever dt.
        """
        v, w = self.clock.u
        p = self.params
        if dt > p.max_gap:
            self.rejected["odom_gap"] += 1  # input held over the gap (zero-order hold)
        held = min(dt, p.max_hold)
        remaining = held
        while remaining > 1e-12:
            h = min(p.max_dt, remaining)
            self._predict_step(h, v, w)
            remaining -= h
        if dt > held:
            self.rejected["odom_hold_limit"] += 1
            self._predict_step(dt - held, 0.0, 0.0)
        self._after_predict(held, v, w)
        if dt > held:
            self._after_predict(dt - held, 0.0, 0.0)

    def _predict_step(self, h: float, v: float, w: float) -> None:
        """One step h [s] of the pose block with input (v, ω) (zero-order hold)."""
        p = self.params
        g = self.x[:3]
        # odometry corrected by the estimated scale errors (1 + δ)
        vc, wc = v * (1.0 + self.x[3]), w * (1.0 + self.x[4])
        F, G = motion_jacobians(g, vc, wc, h)
        F5 = np.eye(NB)
        F5[:3, :3] = F
        F5[:3, 3:5] = G @ np.diag([v, w])  # ∂g⁺/∂δ
        Q = np.zeros((NB, NB))
        Q[:3, :3] = process_noise(G, *p.psd(v, w), h)
        Q[3, 3] = Q[4, 4] = p.scale_psd * h
        self.x[:3] = motion(g, vc, wc, h)
        n = len(self.x)
        P = self.P
        P[:NB, :] = F5 @ P[:NB, :]
        P[:, :NB] = P[:, :NB] @ F5.T
        P[:NB, :NB] += Q
        if n > NB:
            P[NB:, :NB] = P[:NB, NB:].T
        self.P = 0.5 * (P + P.T)

    def _after_predict(self, dt: float, v: float, w: float) -> None:
        """Hook for subclasses (dead reckoning before initialization)."""

    def _advance(self, t: float) -> bool:
        if self.clock.t is None:
            self.clock.t = t
            return True
        if t < self.clock.t - 1e-9:
            return False
        dt = t - self.clock.t
        if dt > 0.0:
            self._predict_block(dt)
        self.clock.t = max(self.clock.t, t)
        return True

    def odometry(self, t: float, v: float, omega: float) -> bool:
        """Odometry sample at t [s]: predict to t with the previous input, then hold (v, ω).

        Returns False (and counts the reason) for non-finite or out-of-order input.
        """
        reason = "odom_non_finite" if not math.isfinite(t) else self.odometry_reason(v, omega)
        if reason is not None:
            self.rejected[reason] += 1
            return False
        if not self._advance(t):
            self.rejected["odom_stale"] += 1
            return False
        self.clock.u = (float(v), float(omega))
        self.n_odometry += 1
        return True

    def odometry_reason(self, v: float, omega: float) -> str | None:
        """Why an odometry input (v [m/s], ω [rad/s]) would be rejected, or None."""
        if not (math.isfinite(v) and math.isfinite(omega)):
            return "odom_non_finite"
        if abs(v) > self.params.max_speed or abs(omega) > self.params.max_turn_rate:
            return "odom_implausible"
        return None

    def _check_sighting(self, t: float, landmark_id: int, r: float, alpha: float) -> str | None:
        if not (math.isfinite(t) and math.isfinite(r) and math.isfinite(alpha)):
            return "non_finite"
        if not 0.0 < r <= self.params.max_range:
            return "bad_range"
        if not math.isfinite(self.params.corrected_range(r, float(wrap_angle(alpha)))):
            return "bad_range"
        if landmark_id <= 0:
            return "bad_id"
        if not self._advance(t):
            return "stale"
        return None

    def _measurement(self, r: float, alpha: float) -> FloatArray:
        """z = (r, α) with the camera's bearing-dependent range bias divided out."""
        a = float(wrap_angle(alpha))
        return np.array([self.params.corrected_range(float(r), a), a])

    # -- output ----------------------------------------------------------
    def pose(self) -> tuple[FloatArray, FloatArray]:
        """(g (3,), P_gg (3, 3)) of the robot in the navigation frame."""
        return self.x[:3].copy(), self.P[:3, :3].copy()

    @property
    def initialized(self) -> bool:
        return True

    def _landmarks(self) -> dict[int, tuple[FloatArray, FloatArray, int | None]]:
        """{id: (m (2,), P_mm (2, 2), state row of m or None)} in the navigation frame."""
        return {}

    def landmarks_in_body(
        self, max_range: float = 10.0
    ) -> dict[int, tuple[FloatArray, FloatArray]]:
        """Landmarks in the robot's body frame: {id: (m_b (2,), covariance (2, 2))}.

        m_b = R_θᵀ (m − p); the covariance uses the joint covariance of pose and
        landmark (for SLAM they are correlated, and their relative position is
        known better than either alone). Only landmarks within ``max_range`` [m].
        """
        out = {}
        g = self.x[:3]
        c, sn = math.cos(g[2]), math.sin(g[2])
        Rt = np.array([[c, sn], [-sn, c]])
        for j, (m, Pm, row) in self._landmarks().items():
            d = m - g[:2]
            if float(d @ d) > max_range**2:
                continue
            mb = Rt @ d
            # J = ∂m_b/∂(x, y, θ) and ∂m_b/∂m
            J_g = np.zeros((2, 3))
            J_g[:, :2] = -Rt
            J_g[:, 2] = [mb[1], -mb[0]]
            if row is None:
                C = J_g @ self.P[:3, :3] @ J_g.T + Rt @ Pm @ Rt.T
            else:
                idx = np.r_[0:3, row : row + 2]
                J = np.hstack([J_g, Rt])
                C = J @ self.P[np.ix_(idx, idx)] @ J.T
            out[j] = (mb, 0.5 * (C + C.T))
        return out

    def landmarks_seen(self) -> int:
        return len(self.accepted)


class LandmarkEKF(_PlanarFilter):
    """EKF localization of one robot in ``map`` against a surveyed landmark map.

    Args:
        landmarks: {id: (x, y) or (x, y, σ_x, σ_y)} [m] in ``map``.
        params: :class:`SelfLocParams`.
        initial_pose: optional (g (3,), P (3, 3)) to start from; by default
            the pose is solved from the first sightings (:mod:`.init`).
    """

    def __init__(
        self,
        landmarks: dict[int, Any],
        params: SelfLocParams | None = None,
        initial_pose: tuple[FloatArray, FloatArray] | None = None,
    ) -> None:
        super().__init__(params or SelfLocParams())
        self.map: dict[int, FloatArray] = {}
        self.map_cov: dict[int, FloatArray] = {}
        for k, v in landmarks.items():
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.size not in (2, 4) or not np.all(np.isfinite(a)):
                raise ValueError(f"landmark {k}: expected (x, y[, σx, σy]) finite, got {v}")
            self.map[int(k)] = a[:2].copy()
            s = a[2:4] if a.size == 4 else np.zeros(2)
            self.map_cov[int(k)] = np.diag(s**2)
        self.rng = np.random.default_rng(self.params.seed)
        self._init = initial_pose is not None
        if initial_pose is not None:
            self.x[:3] = np.asarray(initial_pose[0], float).reshape(3)
            self.P[:3, :3] = np.asarray(initial_pose[1], float).reshape(3, 3)
        # dead reckoning in {D} while not initialized
        self._d = np.zeros(3)
        self._Pd = np.zeros((3, 3))
        self._buffer: list[Sighting] = []
        self._consecutive_rejections = 0
        self.n_initializations = 0
        n = max(1, self.params.health_window)
        self._nis: deque[float] = deque(maxlen=n)
        self._nis_limit = float(chi2.ppf(self.params.health_probability, 2 * n)) / n
        #: largest health factor reported so far (diagnostics)
        self.max_health_factor = 1.0

    @property
    def health_factor(self) -> float:
        """Factor (≥ 1) on the reported pose covariance (see the module docstring)."""
        if self.params.health_window <= 0 or len(self._nis) < self._nis.maxlen:  # type: ignore[operator]
            return 1.0
        m = float(np.mean(self._nis))
        if m <= self._nis_limit:
            return 1.0
        return min(self.params.health_max_inflation, 0.5 * m)

    def pose(self) -> tuple[FloatArray, FloatArray]:
        """(g (3,), P_gg (3, 3)) in ``map``; P multiplied by :attr:`health_factor`."""
        f = self.health_factor
        self.max_health_factor = max(self.max_health_factor, f)
        return self.x[:3].copy(), f * self.P[:3, :3]

    @property
    def initialized(self) -> bool:
        return self._init

    def _landmarks(self) -> dict[int, tuple[FloatArray, FloatArray, int | None]]:
        return {j: (m, self.map_cov[j], None) for j, m in self.map.items()}

    def _after_predict(self, dt: float, v: float, w: float) -> None:
        if self._init:
            return
        p = self.params
        remaining = dt
        if v == 0.0 and w == 0.0:
            remaining = 0.0  # stopped (beyond max_hold): one closed-form step
            F, G = motion_jacobians(self._d, v, w, dt)
            self._Pd = F @ self._Pd @ F.T + process_noise(G, *p.psd(v, w), dt)
        while remaining > 1e-12:
            h = min(p.max_dt, remaining)
            F, G = motion_jacobians(self._d, v, w, h)
            self._d = motion(self._d, v, w, h)
            self._Pd = F @ self._Pd @ F.T + process_noise(G, *p.psd(v, w), h)
            remaining -= h

    def sighting(self, t: float, landmark_id: int, r: float, alpha: float) -> Outcome:
        """Range r [m] and bearing α [rad] to landmark ``landmark_id`` at t [s]."""
        reason = self._check_sighting(t, landmark_id, r, alpha)
        if reason is not None:
            self.rejected[reason] += 1
            return Outcome(REJECTED, reason)
        if landmark_id not in self.map:
            self.rejected["unknown_landmark"] += 1
            return Outcome(REJECTED, "unknown_landmark")
        z = self._measurement(r, alpha)
        if not self._init:
            return self._try_initialize(Sighting(float(t), int(landmark_id), z, self._d.copy()))
        return self._update(landmark_id, z)

    def _update(self, landmark_id: int, z: FloatArray) -> Outcome:
        m = self.map[landmark_id]
        try:
            zhat, H_g, H_m = range_bearing(self.x[:3], m)
        except ValueError:
            self.rejected["degenerate"] += 1
            return Outcome(REJECTED, "degenerate")
        R = self.params.R(float(z[0])) + H_m @ self.map_cov[landmark_id] @ H_m.T
        nu = z - zhat
        nu[1] = float(wrap_angle(nu[1]))
        H = np.zeros((2, NB))
        H[:, :3] = H_g
        S = H @ self.P @ H.T + R
        d2 = float(nu @ np.linalg.solve(S, nu))
        self._nis.append(min(d2, 4.0 * self.params.gate))
        if d2 > self.params.gate:
            self.rejected["gate"] += 1
            self._consecutive_rejections += 1
            n = self.params.reinit_after
            if n > 0 and self._consecutive_rejections >= n:
                self._restart()
            return Outcome(REJECTED, "gate", d2)
        self._consecutive_rejections = 0
        self.x, self.P = _joseph(self.x, self.P, nu, H, R, S)
        self.accepted[landmark_id] += 1
        return Outcome(FUSED, "", d2)

    def _restart(self) -> None:
        """Lost: fall back to dead reckoning from the current estimate and re-initialize."""
        self._init = False
        self._d = self.x[:3].copy()
        self._Pd = np.zeros((3, 3))
        self._buffer = []
        self._consecutive_rejections = 0
        self._nis.clear()
        self.rejected["reinitialize"] += 1

    def _try_initialize(self, s: Sighting) -> Outcome:
        p = self.params
        self._buffer = [b for b in self._buffer if s.t - b.t <= p.init_window] + [s]
        fix = solve_initial_pose(
            self._buffer,
            self.map,
            p.R,
            self.rng,
            inlier_distance=p.init_inlier_distance,
            min_inliers=p.init_min_inliers,
            min_landmarks=p.init_min_landmarks,
        )
        if fix is None:
            return Outcome(BUFFERED)
        # pose now = g₀ ⊕ d_now; covariance of g₀ mapped, plus the dead-reckoning
        # uncertainty accumulated since the oldest sighting used (conservative)
        g0 = fix.g0
        c, sn = math.cos(g0[2]), math.sin(g0[2])
        d = self._d
        x = np.array([g0[0] + c * d[0] - sn * d[1], g0[1] + sn * d[0] + c * d[1], 0.0])
        x[2] = float(wrap_angle(g0[2] + d[2]))
        J0 = np.eye(3)
        J0[0, 2] = -sn * d[0] - c * d[1]
        J0[1, 2] = c * d[0] - sn * d[1]
        Rg = np.eye(3)
        Rg[:2, :2] = [[c, -sn], [sn, c]]
        # the scale errors keep their estimate; the pose starts uncorrelated with them
        self.x[:3] = x
        P3 = J0 @ fix.P0 @ J0.T + Rg @ self._Pd @ Rg.T
        self.P[:3, :] = 0.0
        self.P[:, :3] = 0.0
        self.P[:3, :3] = 0.5 * (P3 + P3.T)
        self._init = True
        self.n_initializations += 1
        for k in fix.inliers:
            self.accepted[self._buffer[k].landmark_id] += 1
        self.rejected["init_outlier"] += len(fix.outliers)
        self._buffer = []
        return Outcome(INITIALIZED)


class EkfSlam(_PlanarFilter):
    """EKF SLAM of one robot in its start frame ``robotN/odom`` (thesis §6.3.1).

    The start pose defines the frame (g = 0, P_gg = 0). Landmarks are added
    on the second agreeing sighting (see the module docstring).
    ``index[j]`` is the row of landmark j's x coordinate in the state.
    """

    def __init__(self, params: SelfLocParams | None = None) -> None:
        super().__init__(params or SelfLocParams())
        self.index: dict[int, int] = {}
        self._candidates: dict[int, tuple[FloatArray, FloatArray]] = {}
        #: filter time [s] of the last sighting fused or added per landmark (eviction order)
        self._last_seen: dict[int, float] = {}

    def sighting(self, t: float, landmark_id: int, r: float, alpha: float) -> Outcome:
        """Range r [m] and bearing α [rad] to landmark ``landmark_id`` at t [s]."""
        reason = self._check_sighting(t, landmark_id, r, alpha)
        if reason is not None:
            self.rejected[reason] += 1
            return Outcome(REJECTED, reason)
        z = self._measurement(r, alpha)
        R = self.params.R(float(z[0]))
        if landmark_id not in self.index:
            return self._candidate(landmark_id, z, R)
        k = self.index[landmark_id]
        try:
            zhat, H_g, H_m = range_bearing(self.x[:3], self.x[k : k + 2])
        except ValueError:
            self.rejected["degenerate"] += 1
            return Outcome(REJECTED, "degenerate")
        n = len(self.x)
        H = np.zeros((2, n))
        H[:, :3] = H_g
        H[:, k : k + 2] = H_m
        nu = z - zhat
        nu[1] = float(wrap_angle(nu[1]))
        # S = H P Hᵀ + R using only the touched blocks
        idx = np.r_[0:NB, k : k + 2]
        Hs = H[:, idx]
        S = Hs @ self.P[np.ix_(idx, idx)] @ Hs.T + R
        d2 = float(nu @ np.linalg.solve(S, nu))
        if d2 > self.params.gate:
            self.rejected["gate"] += 1
            return Outcome(REJECTED, "gate", d2)
        PHt = self.P[:, idx] @ Hs.T
        K = np.linalg.solve(S, PHt.T).T
        self.x = self.x + K @ nu
        self.x[2] = float(wrap_angle(self.x[2]))
        # Joseph form P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ, with H sparse
        KH = K @ H
        A = np.eye(n) - KH
        self.P = A @ self.P @ A.T + K @ R @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self.accepted[landmark_id] += 1
        self._last_seen[landmark_id] = self.t or 0.0
        return Outcome(FUSED, "", d2)

    def _candidate(self, landmark_id: int, z: FloatArray, R: FloatArray) -> Outcome:
        g = self.x[:3]
        m, J_g, J_z = inverse_range_bearing(g, z)
        P_mm = J_g @ self.P[:3, :3] @ J_g.T + J_z @ R @ J_z.T
        prev = self._candidates.get(landmark_id)
        if prev is None:
            if len(self._candidates) >= self.params.max_candidates:
                del self._candidates[next(iter(self._candidates))]  # the oldest
                self.rejected["candidate_evicted"] += 1
            self._candidates[landmark_id] = (m, P_mm)
            return Outcome(CANDIDATE)
        m0, P0 = prev
        d = m - m0
        d2 = float(d @ np.linalg.solve(P_mm + P0, d))
        if d2 > self.params.gate:
            # the two disagree: one is a misread; keep the newer as the candidate
            self._candidates[landmark_id] = (m, P_mm)
            self.rejected["candidate_replaced"] += 1
            return Outcome(CANDIDATE, "candidate_replaced", d2)
        del self._candidates[landmark_id]
        if len(self.index) >= self.params.max_landmarks:
            # the one sighted least recently; m, P_mm only involve the pose rows
            self._evict(min(self.index, key=lambda j: self._last_seen.get(j, -math.inf)))
        n = len(self.x)
        P = np.zeros((n + 2, n + 2))
        P[:n, :n] = self.P
        P_mx = J_g @ self.P[:3, :]
        P[n:, :n] = P_mx
        P[:n, n:] = P_mx.T
        P[n:, n:] = P_mm
        self.x = np.concatenate([self.x, m])
        self.P = 0.5 * (P + P.T)
        self.index[landmark_id] = n
        self.accepted[landmark_id] += 1
        self._last_seen[landmark_id] = self.t or 0.0
        return Outcome(ADDED, "", d2)

    def _evict(self, landmark_id: int) -> None:
        """Remove landmark ``landmark_id`` (its two state rows) from the map (``max_landmarks``)."""
        k = self.index.pop(landmark_id)
        keep = np.r_[0:k, k + 2 : len(self.x)]
        self.x = self.x[keep]
        self.P = self.P[np.ix_(keep, keep)]
        for j, row in self.index.items():
            if row > k:
                self.index[j] = row - 2
        self._last_seen.pop(landmark_id, None)
        self.accepted.pop(landmark_id, None)
        self.rejected["landmark_evicted"] += 1

    def _landmarks(self) -> dict[int, tuple[FloatArray, FloatArray, int | None]]:
        return {
            j: (self.x[k : k + 2], self.P[k : k + 2, k : k + 2], k) for j, k in self.index.items()
        }

    def map_estimate(self) -> dict[int, tuple[FloatArray, FloatArray]]:
        """{landmark id: (position (2,), covariance (2, 2))} in the start frame."""
        return {
            j: (self.x[k : k + 2].copy(), self.P[k : k + 2, k : k + 2].copy())
            for j, k in self.index.items()
        }
