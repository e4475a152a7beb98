"""SE(3) invariant EKF for full 3-D relative pose, thesis Appendix A (eq. 1-7 there).

State: p (3) [m] target position in the observer frame, R (3x3) target attitude
in the observer frame, v_i (3) [m/s] and ω_i (3) [rad/s] the target's body
velocity and angular rate. Input u = (v_l (3), ω_l (3)) of the observer.
Model (S2-Star of eq. 3.15, Appendix A eq. 2)::

    ṗ = R v_i − v_l − ω_l × p + R w_p,   Ṙ = R [ω_i + w_θ]× − [ω_l]× R,
    v̇_i = w_v,   ω̇_i = w_ω

Measurements: y_p = p + ν_p (ν_p white in the observer frame); the target's
gravity direction y_g = Rᵀ g_l + ν_g (its accelerometer, communicated; g_l the
observer's own gravity direction, an input); y_v, y_ω (communicated).

Error (12,): ζ = (Log_SE(3)(g⁻¹ ĝ), v̂ − v, ω̂ − ω) with g = (p, R), the
SE(3) counterpart of the 2.5D filter's exponential coordinates (the
appendix' η uses I − R̂ᵀR for the rotation part, equal to first order). The
relative pose g = g_l⁻¹ g_i is group affine, so with known velocities ζ
propagates exactly linearly::

    A = [[−[ω̂]×, −[v̂]×, I, 0],
         [0,      −[ω̂]×, 0, I],
         [0,       0,     0, 0],
         [0,       0,     0, 0]]     (= −ad_ξ̂ on the pose block, ξ̂ = (v̂, ω̂))

(the appendix prints the rotation row with "δη_θ × ω_i", the same term).
C rows: y_p → [I 0 0 0] with N = R̂ᵀ; y_g → [0 [R̂ᵀg_l]× 0 0] with
E_g = R̂ᵀg_l − y_g; y_v, y_ω → identity blocks. Correction ĝ ← ĝ Exp(−δ̂_pose),
v̂ ← v̂ − δ̂_v, ω̂ ← ω̂ − δ̂_ω with δ̂ = K E. Prediction: exact mean for
constant inputs, R(t) = exp(−[ω_l]× t) R₀ exp([ω_i]× t), and P by Van Loan
(exact, A is constant over a prediction).

Running it in the observer's zero-roll-pitch frame {L*} (inputs and fixes
levelled as for the 2.5D filters) makes its pose directly comparable with
``robotN/base_stabilized`` outputs; that is what the node does.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from relloc_filters.core.relpose.base import (
    GateRejected,
    NoiseModel,
    RelPoseFilter,
    prediction_steps,
)
from relloc_filters.core.relpose.model import check_covariance, gamma_matrix, van_loan
from relloc_filters.geometry import (
    rot_z,
    rotmat_to_quat_wxyz,
    skew,
    so3_exp,
    so3_log,
    wrap_angle,
)

FloatArray = NDArray[np.float64]
DIM = 12


def se3_exp(xi: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Exp of SE(3): twist (ρ, φ) ↦ (p = V(φ) ρ, R = exp([φ]×)), V(φ) = ∫₀¹ exp(s[φ]×) ds."""
    x = np.asarray(xi, dtype=float).reshape(6)
    return gamma_matrix(x[3:], 1.0) @ x[:3], so3_exp(x[3:])


def se3_log(p: ArrayLike, R: ArrayLike) -> FloatArray:
    """Log of SE(3), inverse of :func:`se3_exp` (|φ| ≤ π)."""
    phi = so3_log(R)
    rho = np.linalg.solve(gamma_matrix(phi, 1.0), np.asarray(p, dtype=float).reshape(3))
    return np.concatenate([rho, phi])


def propagate_se3(
    p: FloatArray, R: FloatArray, v: FloatArray, w: FloatArray, u: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Exact (p, R) after ``dt`` for constant v_i, ω_i and u = (v_l, ω_l)."""
    v_l, w_l = u[:3], u[3:]
    L = so3_exp(w_l * dt)  # attitude change of the observer over dt
    p_w = p + R @ gamma_matrix(w, dt) @ v - gamma_matrix(w_l, dt) @ v_l
    return L.T @ p_w, L.T @ R @ so3_exp(w * dt)


def se3_jacobian(v_hat: ArrayLike, w_hat: ArrayLike) -> FloatArray:
    """A (12x12) of the linearised invariant error dynamics (module docstring)."""
    V = skew(v_hat)
    W = skew(w_hat)
    A = np.zeros((DIM, DIM))
    A[0:3, 0:3] = -W
    A[0:3, 3:6] = -V
    A[0:3, 6:9] = np.eye(3)
    A[3:6, 3:6] = -W
    A[3:6, 9:12] = np.eye(3)
    return A


class Se3Iekf(RelPoseFilter):
    """SE(3) IEKF (thesis Appendix A) with the common relative pose filter interface.

    ``set_input`` takes (v_l (3), ω_l (3)) or the 2.5D (v_l (3), ω_lz).
    ``state()`` / ``covariance()`` give the common 8-vector (p, yaw, v_i*, ω_i*)
    of the target's zero-roll-pitch frame {I*} and its first-order covariance;
    :meth:`pose_covariance6` and :meth:`orientation_wxyz` give the full pose.
    """

    kind = "se3"

    def __init__(
        self,
        t0: float,
        p0: ArrayLike,
        R0: ArrayLike,
        v0: ArrayLike,
        w0: ArrayLike,
        P0: ArrayLike,
        q: ArrayLike,
        gate: float | None = None,
        max_step: float = 0.1,
    ) -> None:
        """``P0`` (12x12) is the covariance of ζ; ``q`` (12,) the PSDs of (w_p, w_θ, w_v, w_ω)."""
        super().__init__(t0)
        self.u = np.zeros(6)
        self.p = np.asarray(p0, dtype=float).reshape(3).copy()
        self.R = np.asarray(R0, dtype=float).reshape(3, 3).copy()
        self.v = np.asarray(v0, dtype=float).reshape(3).copy()
        self.w = np.asarray(w0, dtype=float).reshape(3).copy()
        self.P = check_covariance(P0, DIM, "P0")
        self.q = np.asarray(q, dtype=float).reshape(DIM)
        if np.any(self.q < 0.0) or not np.all(np.isfinite(self.q)):
            raise ValueError("process noise PSDs must be finite and non-negative")
        self.gate = gate
        self.max_step = max_step

    @classmethod
    def from_planar(
        cls,
        t0: float,
        x0: ArrayLike,
        P0: ArrayLike,
        noise: NoiseModel | None = None,
        gate: float | None = None,
        var_tilt: float = 0.05,
        q_tilt: float | None = None,
    ) -> Se3Iekf:
        """Initialise from a 2.5D state x0 (8,) and its Euclidean covariance P0 (8x8).

        The target starts level with roll/pitch (and roll/pitch rate) variance
        ``var_tilt``; ``q_tilt`` is the PSD of their process noise (default: the
        heading's and turn rate's).
        """
        x = np.asarray(x0, dtype=float).reshape(8)
        P8 = np.asarray(P0, dtype=float).reshape(8, 8)
        q8 = (noise or NoiseModel()).q
        R0 = rot_z(x[3])
        P = np.zeros((DIM, DIM))
        Rt = R0.T
        P[0:3, 0:3] = Rt @ P8[0:3, 0:3] @ R0
        P[3:6, 3:6] = np.diag([var_tilt, var_tilt, P8[3, 3]])
        P[6:9, 6:9] = P8[4:7, 4:7]
        P[9:12, 9:12] = np.diag([var_tilt, var_tilt, P8[7, 7]])
        qa = q8[3] if q_tilt is None else q_tilt
        qw = q8[7] if q_tilt is None else q_tilt
        q = np.concatenate([q8[0:3], [qa, qa, q8[3]], q8[4:7], [qw, qw, q8[7]]])
        step = (noise or NoiseModel()).max_step
        return cls(t0, x[:3], R0, x[4:7], [0.0, 0.0, x[7]], P, q, gate, step)

    # ------------------------------------------------------------ prediction
    def set_input(self, u: ArrayLike) -> None:
        a = np.array(u, dtype=float).reshape(-1)
        if a.shape == (4,):
            a = np.array([a[0], a[1], a[2], 0.0, 0.0, a[3]])
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise ValueError("SE(3) input must be finite (v_l, ω_l) with 6 (or 4) entries")
        self.u = a

    def _predict(self, dt: float) -> None:
        n = prediction_steps(dt, self.max_step)
        h = dt / n
        Qc = np.diag(self.q)
        A = se3_jacobian(self.v, self.w)
        F, Qd = van_loan(A, Qc, h)
        for _ in range(n):
            self.p, self.R = propagate_se3(self.p, self.R, self.v, self.w, self.u, h)
            P = F @ self.P @ F.T + Qd
            self.P = 0.5 * (P + P.T)

    # ------------------------------------------------------------ correction
    def _correct(self, z: FloatArray, C: FloatArray, NRNt: FloatArray) -> float:
        S = C @ self.P @ C.T + NRNt
        S = 0.5 * (S + S.T)
        nis = float(z @ np.linalg.solve(S, z))
        if self.gate is not None and nis > self.gate:
            raise GateRejected(nis, self.gate)
        K = np.linalg.solve(S, C @ self.P).T
        d = K @ z
        dp, dR = se3_exp(-d[0:6])
        self.p = self.p + self.R @ dp
        self.R = self.R @ dR
        self.v = self.v - d[6:9]
        self.w = self.w - d[9:12]
        I_KC = np.eye(DIM) - K @ C
        P = I_KC @ self.P @ I_KC.T + K @ NRNt @ K.T
        self.P = 0.5 * (P + P.T)
        return nis

    def _vec(self, y: ArrayLike, name: str) -> FloatArray:
        a = np.array(y, dtype=float).reshape(3)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} has non-finite entries")
        return a

    def update_position(self, t: float, y: ArrayLike, R: ArrayLike) -> float:
        yv = self._vec(y, "position measurement")
        Rm = check_covariance(R, 3, "R")
        self.predict(t)
        C = np.zeros((3, DIM))
        C[:, 0:3] = np.eye(3)
        N = self.R.T
        return self._correct(self.R.T @ (self.p - yv), C, N @ Rm @ N.T)

    def update_gravity(self, t: float, y_g: ArrayLike, R_g: ArrayLike, g_l: ArrayLike) -> float:
        """Target's unit gravity direction y_g (3,) in its frame; g_l (3,) the observer's."""
        yv = self._vec(y_g, "gravity measurement")
        gl = self._vec(g_l, "observer gravity")
        Rm = check_covariance(R_g, 3, "R_g")
        self.predict(t)
        g_hat = self.R.T @ gl
        C = np.zeros((3, DIM))
        C[:, 3:6] = skew(g_hat)
        return self._correct(g_hat - yv, C, Rm)

    def update_velocity(self, t: float, y_v: ArrayLike, R_v: ArrayLike) -> float:
        yv = self._vec(y_v, "velocity measurement")
        Rm = check_covariance(R_v, 3, "R_v")
        self.predict(t)
        C = np.zeros((3, DIM))
        C[:, 6:9] = np.eye(3)
        return self._correct(self.v - yv, C, Rm)

    def update_angular_rate(self, t: float, y_w: ArrayLike, R_w: ArrayLike) -> float:
        yv = self._vec(y_w, "angular-rate measurement")
        Rm = check_covariance(R_w, 3, "R_w")
        self.predict(t)
        C = np.zeros((3, DIM))
        C[:, 9:12] = np.eye(3)
        return self._correct(self.w - yv, C, Rm)

    def update_turn_rate(self, t: float, y_w: float, var: float) -> float:
        if not math.isfinite(y_w):
            raise ValueError("turn-rate measurement is not finite")
        Rm = check_covariance(np.array([[var]]), 1, "var")
        self.predict(t)
        C = np.zeros((1, DIM))
        C[0, 11] = 1.0
        return self._correct(np.array([self.w[2] - y_w]), C, Rm)

    def update_nonholonomic(self, t: float, var: float = 1e-4) -> float:
        Rm = check_covariance(np.array([[var]]), 1, "var")
        self.predict(t)
        C = np.zeros((1, DIM))
        C[0, 7] = 1.0
        return self._correct(np.array([self.v[1]]), C, Rm)

    # ------------------------------------------------------------ accessors
    def _planar(self, p: FloatArray, R: FloatArray, v: FloatArray, w: FloatArray) -> FloatArray:
        yaw = math.atan2(R[1, 0], R[0, 0])
        R_lev = rot_z(yaw).T @ R  # the target's roll/pitch part: {I} -> {I*}
        out = np.empty(8)
        out[:3] = p
        out[3] = yaw
        out[4:7] = R_lev @ v
        out[7] = (R_lev @ w)[2]
        return out

    def state(self) -> FloatArray:
        return self._planar(self.p, self.R, self.v, self.w)

    def _perturbed(self, zeta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        dp, dR = se3_exp(-zeta[0:6])
        return self.p + self.R @ dp, self.R @ dR, self.v - zeta[6:9], self.w - zeta[9:12]

    def covariance(self) -> FloatArray:
        """First-order covariance (8x8) of the common 8-vector (numerical Jacobian of ζ ↦ x)."""
        J = np.zeros((8, DIM))
        eps = 1e-6
        for j in range(DIM):
            d = np.zeros(DIM)
            d[j] = eps
            xp = self._planar(*self._perturbed(d))
            xm = self._planar(*self._perturbed(-d))
            diff = xp - xm
            diff[3] = wrap_angle(diff[3])
            J[:, j] = -diff / (2 * eps)  # x̂ − x = −(x(ζ) − x̂)
        return J @ self.P @ J.T

    def native_covariance(self) -> FloatArray:
        return self.P.copy()

    def orientation_wxyz(self) -> FloatArray:
        """Target attitude in the observer frame as a unit quaternion (w, x, y, z)."""
        return rotmat_to_quat_wxyz(self.R)

    def pose_covariance6(self) -> FloatArray:
        """6x6 over (x, y, z, rotation vector about the parent frame's axes), first order.

        p̂ − p = R̂ ζ_p and R = exp(−[R̂ζ_θ]×) R̂ to first order, so both blocks
        are rotated by R̂ into the parent frame.
        """
        T = np.zeros((6, 6))
        T[0:3, 0:3] = self.R
        T[3:6, 3:6] = self.R
        return T @ self.P[0:6, 0:6] @ T.T
