"""Common interface of the relative pose filters and the shared 2.5D Kalman machinery.

Every filter (IEKF §4.3.2, EKF §3.3.7, ssIEKF §4.3.3, SE(3) IEKF Appendix A)
implements :class:`RelPoseFilter`:

* ``predict(t, u=None)`` — propagate to time ``t`` [s]; ``u`` (4,) =
  (v_l [m/s] in {L*}, ω_l [rad/s]) is held over [t_k, t] and stays the
  current input afterwards (zero-order hold). Without ``u`` the last input
  is used.
* ``update_position(t, y, R)`` — levelled relative position y (3,) [m] in
  {L*}, covariance R (3x3) [m²], white in {L*}.
* ``update_velocity(t, y_v, R_v)``, ``update_turn_rate(t, y_w, var)`` —
  communicated target velocity (3,) [m/s] in {I*} and yaw rate [rad/s].
* ``update_nonholonomic(t, var)`` — the pseudo-measurement v_iy = 0.

Updates at ``t`` > current time first predict with the current input. An
update at ``t`` < current time raises :class:`StaleMeasurementError`; the
:class:`~relloc_filters.core.relpose.buffer.TimeOrderedFilter` wrapper turns
out-of-order streams into in-order calls by rewinding.

Accessors use the common convention (p, θ, v_i, ω_i) of
:mod:`relloc_filters.core.relpose.model`: ``state()`` (8,),
``covariance()`` (8x8, Euclidean coordinates x̂ − x, θ difference wrapped),
``pose_covariance()`` (4x4 over x, y, z, θ). ``native_covariance()`` is the
filter's own P (of the invariant error for the IEKFs).

Every update returns the normalised innovation squared (NIS) of the
innovation it used, or raises :class:`GateRejected` when a χ² gate is
configured and exceeded (the state is then predicted to ``t`` but not corrected).
Invalid arguments (non-finite values, covariances that are not positive
definite) raise ValueError before anything changes.
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from relloc_filters.core.relpose.model import (
    INPUT_DIM,
    IP,
    ITH,
    IV,
    IW,
    STATE_DIM,
    as_input,
    as_state,
    check_covariance,
    propagate_mean,
    van_loan,
)
from relloc_filters.geometry import wrap_angle

FloatArray = NDArray[np.float64]

#: Time tolerance [s] below which a measurement counts as "now".
TIME_EPS = 1e-9


class StaleMeasurementError(ValueError):
    """A measurement or input older than the filter's current time."""


class GateRejected(ValueError):
    """An innovation failed the configured χ² gate (the state is unchanged)."""

    def __init__(self, nis: float, gate: float) -> None:
        super().__init__(f"innovation NIS {nis:.3g} exceeds the gate {gate:.3g}")
        self.nis = nis
        self.gate = gate


@dataclass
class NoiseModel:
    """Process noise of the 2.5D model (power spectral densities, eq. 4.9).

    Attributes:
        q: (8,) PSD of (w_p (3) [m²/s], w_θ [rad²/s], w_v (3) [m²/s³], w_ω [rad²/s³]).
        max_step: longest covariance step [s]; longer predictions are split
            (the EKF's A depends on the state, the IEKF's on v̂, ω̂ only).
    """

    q: FloatArray = field(
        default_factory=lambda: np.array([0.01, 0.01, 0.01, 0.005, 0.05, 0.05, 0.01, 0.02])
    )
    max_step: float = 0.1

    def __post_init__(self) -> None:
        self.q = np.array(self.q, dtype=float).reshape(STATE_DIM)
        if not np.all(np.isfinite(self.q)) or np.any(self.q < 0.0):
            raise ValueError("process noise PSDs must be finite and non-negative")
        if not self.max_step > 0.0:
            raise ValueError("max_step must be positive")


def initial_state(
    y_p: ArrayLike,
    R_p: ArrayLike,
    theta0: float = 0.0,
    var_theta: float = (math.pi**2) / 3.0,
    v0: ArrayLike = (0.0, 0.0, 0.0),
    var_v: ArrayLike = (1.0, 1.0, 0.25),
    omega0: float = 0.0,
    var_omega: float = 0.25,
) -> tuple[FloatArray, FloatArray]:
    """(x0 (8,), P0 (8x8) Euclidean) from a first position fix (thesis filter summary).

    The thesis initialises x̂ = (y_p, 0, 0) with P = I; here the position block
    takes the measurement covariance and the heading the variance of a
    uniform heading on (−π, π] (π²/3) unless a prior is known.
    """
    x0 = np.zeros(STATE_DIM)
    x0[IP] = np.asarray(y_p, dtype=float).reshape(3)
    x0[ITH] = wrap_angle(theta0)
    x0[IV] = np.asarray(v0, dtype=float).reshape(3)
    x0[IW] = omega0
    P0 = np.zeros((STATE_DIM, STATE_DIM))
    P0[IP, IP] = check_covariance(R_p, 3, "R_p")
    P0[ITH, ITH] = var_theta
    P0[IV, IV] = np.diag(np.asarray(var_v, dtype=float).reshape(3))
    P0[IW, IW] = var_omega
    return as_state(x0), P0


#: attribute types a filter copy shares with its original: immutable, and the noise
#: model (set at construction, never changed by a filter)
_SHARED_ON_COPY = (bool, int, float, complex, str, bytes, type(None), NoiseModel)


class RelPoseFilter(ABC):
    """Protocol of a relative pose filter (see the module docstring)."""

    #: short name used by the node's ``filter_type`` parameter.
    kind: str = ""
    #: Schmidt (consider) update of the heading: while True no correction changes θ̂
    #: (its row of the gain is zero), so θ keeps its prior and the process noise. Set by
    #: the tracker while a target's heading is uninitialised (started at θ̂ = 0 with the
    #: uniform variance π²/3): linearised at a heading that may be π off, a correction
    #: reads heading information from velocity estimates that are themselves
    #: insignificant, and the variance collapses without the heading being known
    #: (a still target of the §4.4.1 simulation started at θ̂ = 0, 2.45 rad off: σ_θ
    #: 1.8 → 0.8 rad within 0.25 s of its fixes).
    #: Honoured by the 2.5D EKF/IEKF (:class:`Kalman25Filter`); the ssIEKF and the SE(3)
    #: IEKF ignore it.
    consider_heading: bool = False

    def __init__(self, t0: float) -> None:
        self.t = float(t0)
        self.u = np.zeros(INPUT_DIM)
        self.gate: float | None = None

    # ------------------------------------------------------------------ time
    def _check_time(self, t: float) -> float:
        t = float(t)
        if not math.isfinite(t):
            raise ValueError("time must be finite")
        if t < self.t - TIME_EPS:
            raise StaleMeasurementError(f"time {t:.6f} is older than the filter time {self.t:.6f}")
        return t

    def set_input(self, u: ArrayLike) -> None:
        """Set the zero-order-hold input (v_l (3) [m/s] in {L*}, ω_l [rad/s])."""
        self.u = as_input(u)

    def predict(self, t: float, u: ArrayLike | None = None) -> None:
        """Propagate to ``t`` [s] with ``u`` (or the current input) held constant."""
        t = self._check_time(t)
        if u is not None:
            self.set_input(u)
        dt = t - self.t
        if dt > TIME_EPS:
            self._predict(dt)
        self.t = max(self.t, t)

    @abstractmethod
    def _predict(self, dt: float) -> None: ...

    # ------------------------------------------------------------ updates
    @abstractmethod
    def update_position(self, t: float, y: ArrayLike, R: ArrayLike) -> float: ...

    @abstractmethod
    def update_velocity(self, t: float, y_v: ArrayLike, R_v: ArrayLike) -> float: ...

    @abstractmethod
    def update_turn_rate(self, t: float, y_w: float, var: float) -> float: ...

    @abstractmethod
    def update_nonholonomic(self, t: float, var: float = 1e-4) -> float: ...

    # ----------------------------------------------------------- accessors
    @abstractmethod
    def state(self) -> FloatArray:
        """x̂ (8,) = (p, θ, v_i, ω_i) in the common convention."""

    @abstractmethod
    def covariance(self) -> FloatArray:
        """Covariance (8x8) of x̂ − x in Euclidean coordinates (θ wrapped)."""

    @abstractmethod
    def native_covariance(self) -> FloatArray:
        """The filter's own P (for the IEKF: of the invariant error η)."""

    def pose_covariance(self) -> FloatArray:
        """Covariance (4x4) of (x, y, z, θ) [m, rad]."""
        return self.covariance()[:4, :4]

    def copy(self) -> RelPoseFilter:
        """Independent deep copy (used for look-ahead and rewinding: every event the
        time-ordered buffer applies and every estimate published takes one).

        Numbers, strings, None and the noise model are shared, arrays copied, anything
        else deep-copied (``copy.deepcopy`` of the whole filter cost ~4x more, 25 calls a
        filter)."""
        c = copy.copy(self)
        d = c.__dict__
        for k, v in d.items():
            if isinstance(v, np.ndarray):
                d[k] = v.copy()
            elif not isinstance(v, _SHARED_ON_COPY):
                d[k] = copy.deepcopy(v)
        return c

    def predicted(self, t: float) -> RelPoseFilter:
        """A copy predicted to ``t`` (``self`` is unchanged); ``t`` may not be in the past."""
        c = self.copy()
        c.predict(t)
        return c


# Most steps of one prediction (issue 20: cost bounded whatever the gap): a gap longer
# than MAX_PREDICTION_STEPS * max_step (6.4 s at 0.1 s) is covered in this many equal
# steps. The tracker drops targets silent beyond its max_prediction_gap anyway.
MAX_PREDICTION_STEPS = 64


def prediction_steps(dt: float, max_step: float) -> int:
    """Number of equal steps for a prediction over ``dt`` [s]: ⌈dt / max_step⌉, at
    least 1, at most :data:`MAX_PREDICTION_STEPS`."""
    if not math.isfinite(dt):
        return MAX_PREDICTION_STEPS
    return min(MAX_PREDICTION_STEPS, max(1, math.ceil(dt / max_step - 1e-9)))


class Kalman25Filter(RelPoseFilter):
    """Shared machinery of the 8-state 2.5D IEKF and EKF.

    Both filters define their error δ so that the innovation z ≈ C δ + noise
    (δ = x̂ − x for the EKF, δ = η for the IEKF), estimate δ̂ = K z and remove
    it from x̂ (:meth:`_inject`). Prediction: exact mean
    (:func:`~relloc_filters.core.relpose.model.propagate_mean`) and Van Loan
    discretisation of Ṗ = AP + PAᵀ + MQMᵀ (thesis §3.3.7 and the filter
    summary of §4.3.2) with A, M frozen over steps of at most
    ``noise.max_step``. Updates use the Joseph form
    P⁺ = (I − KC) P (I − KC)ᵀ + K NRNᵀ Kᵀ.
    """

    def __init__(
        self,
        t0: float,
        x0: ArrayLike,
        P0: ArrayLike,
        noise: NoiseModel | None = None,
        gate: float | None = None,
    ) -> None:
        """``P0`` is the Euclidean covariance of x̂₀ − x (8x8) in the common convention."""
        super().__init__(t0)
        self.noise = noise or NoiseModel()
        self.x = as_state(x0)
        self.x[ITH] = wrap_angle(self.x[ITH])
        self.P = self._native_from_euclidean(check_covariance(P0, STATE_DIM, "P0"))
        self.gate = gate

    # hooks ------------------------------------------------------------
    @abstractmethod
    def _process_jacobians(self) -> tuple[FloatArray, FloatArray]:
        """(A, M) at the current estimate and input."""

    @abstractmethod
    def _position_innovation(self, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(z (3,), C (3x8), N (3x3)) for a position measurement."""

    @abstractmethod
    def _inject(self, delta: FloatArray) -> None:
        """Remove the estimated error δ̂ (8,) from x̂."""

    @abstractmethod
    def _native_from_euclidean(self, P_e: FloatArray) -> FloatArray: ...

    @abstractmethod
    def _euclidean_from_native(self, P_n: FloatArray) -> FloatArray: ...

    # prediction ---------------------------------------------------------
    def _predict(self, dt: float) -> None:
        n = prediction_steps(dt, self.noise.max_step)
        h = dt / n
        Qc = np.diag(self.noise.q)
        for _ in range(n):
            A, M = self._process_jacobians()
            F, Qd = van_loan(A, M @ Qc @ M.T, h)
            self.x = propagate_mean(self.x, self.u, h)
            P = F @ self.P @ F.T + Qd
            self.P = 0.5 * (P + P.T)

    # generic correction -------------------------------------------------
    def _correct(self, z: FloatArray, C: FloatArray, NRNt: FloatArray) -> float:
        S = C @ self.P @ C.T + NRNt
        S = 0.5 * (S + S.T)
        S_inv_z = np.linalg.solve(S, z)
        nis = float(z @ S_inv_z)
        if self.gate is not None and nis > self.gate:
            raise GateRejected(nis, self.gate)
        # K = P Cᵀ (C P Cᵀ + N R Nᵀ)⁻¹  (thesis §3.3.7 / §4.3.2 filter summary)
        K = np.linalg.solve(S, C @ self.P).T
        if self.consider_heading:
            # Schmidt (consider) update: θ is not corrected; the Joseph form below is
            # the exact covariance for any gain, so P stays that of this estimator
            K[ITH, :] = 0.0
        self._inject(K @ z)
        I_KC = np.eye(STATE_DIM) - K @ C
        P = I_KC @ self.P @ I_KC.T + K @ NRNt @ K.T
        self.P = 0.5 * (P + P.T)
        self.x[ITH] = wrap_angle(self.x[ITH])
        return nis

    def update_position(self, t: float, y: ArrayLike, R: ArrayLike) -> float:
        """Levelled relative position y (3,) [m] in {L*}, R (3x3) [m²]; returns the NIS."""
        yv = np.array(y, dtype=float).reshape(3)
        if not np.all(np.isfinite(yv)):
            raise ValueError("position measurement has non-finite entries")
        Rm = check_covariance(R, 3, "R")
        self.predict(t)
        z, C, N = self._position_innovation(yv)
        return self._correct(z, C, N @ Rm @ N.T)

    def update_velocity(self, t: float, y_v: ArrayLike, R_v: ArrayLike) -> float:
        """Target velocity y_v (3,) [m/s] in {I*}: E = v̂ − y_v (eq. 4.3, N = I)."""
        yv = np.array(y_v, dtype=float).reshape(3)
        if not np.all(np.isfinite(yv)):
            raise ValueError("velocity measurement has non-finite entries")
        Rm = check_covariance(R_v, 3, "R_v")
        self.predict(t)
        C = np.zeros((3, STATE_DIM))
        C[:, IV] = np.eye(3)
        return self._correct(self.x[IV] - yv, C, Rm)

    def update_turn_rate(self, t: float, y_w: float, var: float) -> float:
        """Target yaw rate y_ω [rad/s], variance [rad²/s²]: E = ω̂ − y_ω."""
        if not math.isfinite(y_w):
            raise ValueError("turn-rate measurement is not finite")
        Rm = check_covariance(np.array([[var]]), 1, "var")
        self.predict(t)
        C = np.zeros((1, STATE_DIM))
        C[0, IW] = 1.0
        return self._correct(np.array([self.x[IW] - y_w]), C, Rm)

    def update_nonholonomic(self, t: float, var: float = 1e-4) -> float:
        """Pseudo-measurement v_iy = 0 (Table 3.3 note 1; thesis §4.3.2, §4.4.1)."""
        Rm = check_covariance(np.array([[var]]), 1, "var")
        self.predict(t)
        C = np.zeros((1, STATE_DIM))
        C[0, IV.start + 1] = 1.0
        return self._correct(np.array([self.x[IV.start + 1]]), C, Rm)

    # accessors ------------------------------------------------------------
    def state(self) -> FloatArray:
        return self.x.copy()

    def native_covariance(self) -> FloatArray:
        return self.P.copy()

    def covariance(self) -> FloatArray:
        return self._euclidean_from_native(self.P)
