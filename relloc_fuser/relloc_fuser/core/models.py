"""Process and measurement models of the fuser (thesis §5.3.2-5.3.3).

Prediction, eq. (5.5), thesis §5.3.2. A track x^{l,i} = (p, θ, v^i, ω^i) of
robot i in the zero-roll-pitch frame {L} of the local robot l evolves as::

    ṗ   = R_θ v^i − v^l − ω^l e_z × p  +  ε_vl + ε_ωl e_z × p
    θ̇   = ω^i − ω^l                    +  ε_ωl
    v̇^i = 0                            +  ε_v̇i      (constant velocity)
    ω̇^i = 0                            +  ε_ω̇i      (constant turn rate)

with u^l = (v^l, ω^l) the local robot's odometry (body frame, 2.5D so the
rotation rate is the yaw rate only). The sign of the input-noise terms is
irrelevant for the covariance; we write ε entering like the input it corrupts.
The navigation-frame track x^{l,l*} = (p^{l*,l}, θ^{l*,l}, v^l, ω^l) obeys the
same model with u = 0 (its reference frame {L*} is fixed to the ground),
its velocity rows being corrected by each odometry sample.

Discretisation (our choice; the thesis only says "Kalman prediction"): the
mean is integrated by classical 4th-order Runge-Kutta over the step with the
input held (zero-order hold); the covariance uses Φ = I + F dt + F² dt²/2 and
Van Loan's second-order series for the discrete process noise,
Q_d = Q_c dt + (F Q_c + Q_c Fᵀ) dt²/2 + F Q_c Fᵀ dt³/3 with Q_c = G Q Gᵀ.
Odometry noise given as a per-sample variance Σ_u at sample period T_u is
converted to the spectral density Σ_u T_u, which makes the predicted
covariance independent of how a gap is split into steps. Steps are kept
≤ ``max_dt`` (0.1 s) so the truncated series are accurate (the largest
entries of F dt are |ω| dt and |v| dt ≤ 0.1 for our robots).

Measurement, eq. (5.2) with i = l: z^{l,j} = p^{l,j} + ν in Cartesian form
(the polar reading converted with its first-order covariance, thesis
§3.2.3.1), so H = [I_3 0] is linear. With a linear H the iterated EKF of
§4.3.2 reduces to one EKF step (its first iterate is the EKF update and the
second changes nothing), which is why the IEKF of §5.1's note is the same
update here; :func:`relloc_fuser.core.update.kalman_update` accepts any H.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import rot_z, rot_z_derivative, wrap_angle

FloatArray = NDArray[np.float64]

#: H of the Cartesian relative position measurement (3x8).
H_POSITION = np.hstack([np.eye(3), np.zeros((3, 5))])
#: H selecting the pose rows (4x8) — mutual and indirect frame fusion, eq. (5.8).
H_POSE = np.hstack([np.eye(4), np.zeros((4, 4))])
#: H selecting the velocity rows (4x8) — navigation frame fusion, eq. (5.8).
H_VELOCITY = np.hstack([np.zeros((4, 4)), np.eye(4)])

_EZ_CROSS = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def f_continuous(x: FloatArray, u: FloatArray) -> FloatArray:
    """ẋ = f(x, u) of eq. (5.5), noise-free. x (8,), u = (v^l (3), ω^l) (4,)."""
    p, th, v, om = x[:3], x[3], x[4:7], x[7]
    vl, oml = u[:3], u[3]
    dx = np.zeros(8)
    dx[:3] = rot_z(th) @ v - vl - oml * (_EZ_CROSS @ p)
    dx[3] = om - oml
    return dx


def jacobians(x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(F 8x8, G 8x8) of eq. (5.5): F = ∂f/∂x, G = ∂f/∂(ε_vl, ε_ωl, ε_v̇i, ε_ω̇i)."""
    p, th, v = x[:3], x[3], x[4:7]
    oml = u[3]
    F = np.zeros((8, 8))
    F[:3, :3] = -oml * _EZ_CROSS
    F[:3, 3] = rot_z_derivative(th) @ v
    F[:3, 4:7] = rot_z(th)
    F[3, 7] = 1.0
    G = np.zeros((8, 8))
    G[:3, :3] = np.eye(3)
    G[:3, 3] = _EZ_CROSS @ p
    G[3, 3] = 1.0
    G[4:, 4:] = np.eye(4)
    return F, G


def rk4(x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    """Mean propagation of eq. (5.5) over dt [s] (RK4, input held)."""
    k1 = f_continuous(x, u)
    k2 = f_continuous(x + 0.5 * dt * k1, u)
    k3 = f_continuous(x + 0.5 * dt * k2, u)
    k4 = f_continuous(x + dt * k3, u)
    out = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out[3] = wrap_angle(out[3])
    return out


def noise_psd(q_input: FloatArray, accel_psd: float, turn_accel_psd: float) -> FloatArray:
    """Q (8x8) = diag(q_vl (3), q_ωl, q_a (3), q_α) spectral densities of eq. (5.5)'s ε."""
    return np.diag(np.concatenate([q_input, [accel_psd] * 3, [turn_accel_psd]]))


def predict(
    x: FloatArray, P: FloatArray, u: FloatArray, Q: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """One Kalman prediction step of eq. (5.5).

    Args:
        x: (8,) state at t.  P: (8, 8) covariance at t.
        u: (4,) local input (v^l [m/s] body frame, ω^l [rad/s]), held over the step.
        Q: (8, 8) spectral densities of the noise ε (see :func:`noise_psd`).
        dt: step [s], ≥ 0 (a negative step returns copies; see :func:`retrodict`).

    Returns:
        (x, P) at t + dt.
    """
    if dt <= 0.0:
        return x.copy(), P.copy()
    return _propagate(x, P, u, Q, dt)


def retrodict(
    x: FloatArray, P: FloatArray, u: FloatArray, Q: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """(x, P) at t − dt (dt ≥ 0): a state stamped ahead of the receiver's time, brought back.

    Our addition (issue 20): a peer list stamped after the receiver's own latest
    input is predicted *back* to the receiver's time instead of moving the
    receiver's clock forward. The mean runs eq. (5.5) backwards (RK4 with −dt);
    the covariance is propagated with Φ(−dt) and the process noise of the
    interval is *added*, Q_d = ∫₀^dt Φ(−s) Q_c Φ(−s)ᵀ ds (conservative: going
    back in time loses no uncertainty the model put in on the way forward).
    """
    if dt <= 0.0:
        return x.copy(), P.copy()
    return _propagate(x, P, u, Q, -dt)


def _step_terms(
    x: FloatArray, u: FloatArray, Q: FloatArray, h: float
) -> tuple[FloatArray, FloatArray]:
    """(Φ, Q_d) of one step of signed length h [s] linearised at x:
    Φ = I + F h + F² h²/2, Q_d = Q_c|h| + (F Q_c + Q_c Fᵀ) h|h|/2 + F Q_c Fᵀ |h|³/3."""
    F, G = jacobians(x, u)
    Fh = F * h
    Phi = np.eye(8) + Fh + 0.5 * Fh @ Fh
    Qc = G @ Q @ G.T
    FQ = F @ Qc
    a = abs(h)
    return Phi, Qc * a + 0.5 * (FQ + FQ.T) * h * a + (F @ Qc @ F.T) * a**3 / 3.0


def retrodiction(
    x: FloatArray, u: FloatArray, Q: FloatArray, dt: float, max_dt: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(x_d, Φ, Q_d): the state dt ≥ 0 seconds back from x, the Jacobian Φ = ∂x_d/∂x
    and the process noise Q_d of the interval, for an out-of-sequence measurement.

    Steps of at most ``max_dt`` of :func:`_propagate`'s discretisation backwards; with
    these, x_d ≈ x̂_d + Φ (x − x̂) + w, w ~ N(0, Q_d) (Bar-Shalom, "Update with
    out-of-sequence measurements in tracking: exact solution", IEEE TAES 38(3), 2002:
    the retrodiction of its algorithm B1, with the noise of the interval kept as an
    independent term, which is conservative).
    """
    n = max(1, math.ceil(dt / max_dt))
    h = -dt / n
    x_d = np.array(x, dtype=float)
    Phi = np.eye(8)
    Qd = np.zeros((8, 8))
    for _ in range(n):
        Phi_k, Qk = _step_terms(x_d, u, Q, h)
        x_d = rk4(x_d, u, h)
        Phi = Phi_k @ Phi
        Qd = Phi_k @ Qd @ Phi_k.T + Qk
    return x_d, Phi, 0.5 * (Qd + Qd.T)


def _propagate(
    x: FloatArray, P: FloatArray, u: FloatArray, Q: FloatArray, h: float
) -> tuple[FloatArray, FloatArray]:
    """One step of signed length h [s] (h < 0: backwards)."""
    Phi, Qd = _step_terms(x, u, Q, h)
    x_new = rk4(x, u, h)
    P_new = Phi @ P @ Phi.T + Qd
    return x_new, 0.5 * (P_new + P_new.T)


def _f_batch(X: FloatArray, u: FloatArray) -> FloatArray:
    """:func:`f_continuous` of n states at once: X (n, 8) -> Ẋ (n, 8)."""
    c, s = np.cos(X[:, 3]), np.sin(X[:, 3])
    v, oml = X[:, 4:7], u[3]
    dX = np.zeros_like(X)
    dX[:, 0] = c * v[:, 0] - s * v[:, 1] - u[0] + oml * X[:, 1]
    dX[:, 1] = s * v[:, 0] + c * v[:, 1] - u[1] - oml * X[:, 0]
    dX[:, 2] = v[:, 2] - u[2]
    dX[:, 3] = X[:, 7] - oml
    return dX


def predict_batch(
    X: FloatArray, P: FloatArray, u: FloatArray, Q: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`predict` of n tracks at once (same model and discretisation, vectorised).

    The fuser predicts all its tracks with the same input u and noise Q at every
    odometry sample (20 Hz); one call per track cost ≈ 0.4 ms of Python overhead each,
    which made prediction the largest part of a bounded fuser's work (issue 19).

    Args:
        X: (n, 8) states.  P: (n, 8, 8) covariances.  u, Q, dt: as :func:`predict`.

    Returns:
        (X, P) at t + dt, new arrays.
    """
    if dt <= 0.0 or X.shape[0] == 0:
        return X.copy(), P.copy()
    n = X.shape[0]
    c, s = np.cos(X[:, 3]), np.sin(X[:, 3])
    v, oml = X[:, 4:7], float(u[3])
    F = np.zeros((n, 8, 8))
    F[:, 0, 1], F[:, 1, 0] = oml, -oml  # -ω^l [e_z]×
    F[:, 0, 3] = -s * v[:, 0] - c * v[:, 1]  # dR_θ/dθ v
    F[:, 1, 3] = c * v[:, 0] - s * v[:, 1]
    F[:, 0, 4], F[:, 0, 5], F[:, 1, 4], F[:, 1, 5] = c, -s, s, c
    F[:, 2, 6] = 1.0
    F[:, 3, 7] = 1.0
    G = np.zeros((n, 8, 8))
    G[:, 0, 0] = G[:, 1, 1] = G[:, 2, 2] = G[:, 3, 3] = 1.0
    G[:, 0, 3], G[:, 1, 3] = -X[:, 1], X[:, 0]  # [e_z]× p
    G[:, 4:, 4:] = np.eye(4)
    Fdt = F * dt
    Phi = np.eye(8) + Fdt + 0.5 * Fdt @ Fdt
    Qc = G @ Q @ G.transpose(0, 2, 1)
    FQ = F @ Qc
    Qd = (
        Qc * dt
        + 0.5 * (FQ + FQ.transpose(0, 2, 1)) * dt**2
        + (FQ @ F.transpose(0, 2, 1)) * dt**3 / 3.0
    )
    k1 = _f_batch(X, u)
    k2 = _f_batch(X + 0.5 * dt * k1, u)
    k3 = _f_batch(X + 0.5 * dt * k2, u)
    k4 = _f_batch(X + dt * k3, u)
    X_new = X + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    X_new[:, 3] = wrap_angle(X_new[:, 3])
    P_new = Phi @ P @ Phi.transpose(0, 2, 1) + Qd
    return X_new, 0.5 * (P_new + P_new.transpose(0, 2, 1))
